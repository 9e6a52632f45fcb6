//! # bno055: the Bosch BNO055 IMU over its UART register protocol
//!
//! This crate models the BNO055 as radarmap uses it: a 9-axis IMU on a 115200 8N1 UART, running the on-chip
//! NDOF fusion, read once per cycle in a single burst. It has five parts:
//!
//! - [`protocol`]: the wire format (`0xAA 0x00/0x01 reg len ...` requests, `0xBB len data` and `0xEE status`
//!   responses, every status code, the 128-byte limit, pages), as pure functions over bytes;
//! - [`Bno055`], the driver, generic over any `Read + Write` transport and an injected [`Clock`]: paced writes,
//!   bounded retries on `0xEE` errors, flush-and-resync on lost sync, [`Error::NoResponse`] when the chip is
//!   silent; the bring-up sequence ([`Bno055::bring_up`], each failure naming its [`Step`]); samples
//!   ([`Sample`]: gyro, Euler, quaternion, linear acceleration, gravity, temperature, calibration status, and
//!   a REP 103 yaw from the quaternion); calibration save/restore ([`calibration`]);
//! - [`registers`]: the register map, modes, axis placements P0..P7 and unit scales;
//! - [`emulator`]: a register-level model of the chip behind the same protocol, with noise, a yaw offset,
//!   boot delays, calibration that improves over time and fault injection, deterministic from a seed and
//!   explicit time; [`emulator::PtyEmulator`] serves it on a pseudo-terminal for the simulator and for
//!   Adafruit's Python driver, [`emulator::Loopback`] connects it to the driver in memory;
//! - [`clock`]: [`MonotonicClock`] for the real thing, [`ManualClock`] for deterministic tests.
//!
//! ## Sign convention
//! radarmap's body frame is ROS REP 103 (x forward, y left, z up). [`Sample::yaw_rad`] is derived from the
//! quaternion and is **counter-clockwise positive** (REP 103); the chip's own Euler heading
//! ([`Sample::euler_rad`]`[0]`) is a compass heading, clockwise positive, kept as the chip reports it.
//! [`Sample::yaw_rate_rps`] is the gyro's z rate, counter-clockwise positive. See [`sample`].
//!
//! ## Example
//! Against the emulator in memory (on the robot, pass a `serialport` port and [`MonotonicClock`]):
//! ```
//! use bno055::{Bno055, Config, ManualClock};
//! use bno055::emulator::{Emulator, EmulatorConfig, Loopback, Truth};
//!
//! let clock = ManualClock::new(0);
//! let mut chip = Emulator::new(EmulatorConfig { seed: 1, ..EmulatorConfig::default() });
//! chip.set_truth(Truth { yaw_rad: 0.5, ..Truth::default() });
//! let mut imu = Bno055::new(Loopback::new(chip, clock.clone()), clock);
//! imu.bring_up(&Config::default()).expect("bring-up");
//! let s = imu.read_sample().expect("sample");
//! assert!((s.yaw_rad - 0.5).abs() < 0.05);
//! ```
//! On a Pi: `let port = serialport::new("/dev/serial0", 115200).timeout(Duration::from_millis(5))
//! .open_native()?; let mut imu = Bno055::new(port, MonotonicClock::new());`.

pub mod calibration;
pub mod clock;
pub mod driver;
pub mod emulator;
pub mod protocol;
pub mod registers;
pub mod sample;

pub use calibration::{CalibFileError, CalibrationOffsets};
pub use clock::{Clock, ManualClock, MonotonicClock};
pub use driver::{
    Bno055, BringUpError, BringUpReport, CalibrationRestore, Config, Error, Op, Stats, Step, Transient,
};
pub use protocol::{Page, Status};
pub use registers::{AxisPlacement, FusionMode, OprMode};
pub use sample::{CalibStatus, Sample};
