//! Heading control and servo drive for radarmap's two-wheeled robot.
//!
//! The robot has two mirror-mounted Parallax continuous-rotation servos on PWM and holds its heading with a PID
//! on the IMU yaw (the thesis: Kp 10, Ki 1.5, Kd 2 per rad, deadband 0.05 rad). Frames are REP 103: x forward,
//! y left, yaw CCW positive; a positive turn command turns the robot CCW.
//!
//! Pulses: 1500 µs stop, ±200 µs full speed, clamped to 1300–1700 µs. The servos are mirror-mounted, so with the
//! default [`DriveCalibration`] forward is left 1700 µs / right 1300 µs (Boe-Bot convention, spec §3.1): the
//! **right** servo is `inverted`. Simulators decode pulses with [`DriveCalibration::wheels_from_pulses`], the
//! exact inverse, so both sides always agree.
//!
//! A daemon loop: install [`ShutdownSignal`], open an output ([`OutputConfig::open`]) inside a [`DriveGuard`],
//! then every tick build a [`ControlInput`], call [`Controller::step`], `guard.apply(cmd.action)` and log
//! `cmd.status`; on a signal leave the loop and `guard.shutdown()` (stop pulse, then PWM off).
//! `examples/control_loop.rs` is exactly that on the simulated output.
//!
//! * [`pid`]: [`HeadingPid`], time-step aware, wrapped error, derivative on the gyro rate, anti-windup.
//! * [`mixer`]: [`DriveMixer`] (forward + turn → wheel speeds, steering wins on saturation) and
//!   [`ServoCalibration`] / [`DriveCalibration`] (wheel speed → pulse µs, trims, directions).
//! * [`plan`]: the `[plan]` TOML (sequence of straight / turn / pause steps, or manual).
//! * [`controller`]: [`Controller`], the pure step function: `ControlInput` → `DriveCommand`, with latched
//!   safety stops (stale heading, plan end, bad input, timeouts, requested).
//! * [`output`]: [`DriveOutput`] with `RppalPwm`, `RppalSoftPwm`, `SimOutput`, `NullOutput`, and the
//!   [`DriveGuard`] that sends stop then disable when dropped.
//! * [`signals`]: SIGINT/SIGTERM → a flag the loop checks.
//!
//! ```
//! use servo_pid::{Controller, ControllerConfig, ControlInput, HeadingSample, Plan, DriveGuard, SimOutput};
//!
//! let plan = Plan::from_toml_str(
//!     "[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"straight\"\nduration_s = 1.0\nspeed = 0.8\n",
//! )?;
//! let config = ControllerConfig::default();
//! let mut controller = Controller::new(plan, config)?;
//! let mut guard = DriveGuard::new(SimOutput::new(&config.calibration, Box::new(|_pulse| {})));
//! for tick in 0..100u64 {
//!     let stamp_ns = tick * 20_000_000; // 50 Hz
//!     let heading = Some(HeadingSample { stamp_ns, yaw_rad: 0.02, yaw_rate_rps: 0.0 });
//!     let cmd = controller.step(&ControlInput { stamp_ns, heading, distance_travelled_m: 0.0 });
//!     guard.apply(cmd.action)?;
//! }
//! // After 1 s the plan is complete and the controller commands the stop pulse.
//! assert!(controller.stop_reason().is_some());
//! guard.shutdown()?; // stop pulse, then PWM disabled (also done by Drop)
//! let last = guard.output().records().last().copied().unwrap();
//! assert_eq!((last.left_us, last.right_us), (None, None));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod controller;
pub mod mixer;
pub mod output;
pub mod pid;
pub mod plan;
pub mod signals;

pub use controller::{
    ControlInput, Controller, ControllerConfig, ControllerMode, ControllerStatus, DriveCommand,
    HeadingSample, StopReason,
};
pub use mixer::{DriveCalibration, DriveMixer, ServoCalibration, WheelSpeeds};
pub use output::{
    DriveGuard, DriveOutput, NullOutput, OutputAction, OutputConfig, OutputError, PulseCommand, RppalPwm,
    RppalSoftPwm, SimOutput,
};
pub use pid::{HeadingPid, PidConfig, PidOutput};
pub use plan::{Plan, PlanMode, Step, StraightExtent};
pub use signals::ShutdownSignal;
