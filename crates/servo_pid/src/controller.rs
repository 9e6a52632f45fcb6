//! The controller: plan executor + heading PID + mixer + safety, as one pure step function.
//!
//! Each tick the caller passes a [`ControlInput`] (its own `stamp_ns`, the latest IMU heading sample if any,
//! and the estimator's travelled distance) and gets a [`DriveCommand`] to apply to a
//! [`crate::output::DriveOutput`] (via [`crate::output::DriveGuard::apply`]). No clocks inside: the same inputs
//! give the same commands.
//!
//! # Safety
//! The controller **latches** into [`ControllerMode::Stopped`] and commands the stop pulse on every later tick
//! when: the plan ends; the newest heading sample is older than `heading_stale_ms` (or none arrived within that
//! time of the first tick); an input is NaN/infinite; time goes backwards by more than `time_tolerance_ms`; a
//! heading sample is stamped in the future or older than the previous one beyond that tolerance; a step
//! overruns its timeout (robot stuck, estimator dead); or [`Controller::request_stop`] is called (signal,
//! shutdown). The first reason is kept in [`ControllerStatus::stop_reason`]. A new `Controller` is needed to
//! move again. [`crate::output::DriveGuard`] adds stop-then-disable on drop, for paths that leave the loop.
//!
//! # Steps
//! * straight: the setpoint is the yaw of the first sample of the step; forward = `speed`, turn = PID output,
//!   mixed so steering wins on saturation. Ends on distance (`distance_travelled_m` grew by `distance_m`) or time.
//! * turn: the rotation is accumulated from wrapped yaw differences (so 720° works); the PID drives the
//!   remaining angle (clamped to ±3 rad) to zero with forward = 0 and output limit `speed`; the step ends once
//!   the remaining angle has stayed inside the deadband for `turn_settle_s`.
//! * pause: stop pulses for `duration_s`.
//!
//! The PID is reset on every step change (bumpless). Manual mode sends "PWM disabled" and never moves.

use crate::mixer::{DriveCalibration, DriveMixer, WheelSpeeds};
use crate::output::OutputAction;
use crate::pid::{HeadingPid, PidConfig, PidOutput, wrap_angle_rad};
use crate::plan::{Plan, PlanMode, Step, StraightExtent};
use serde::{Deserialize, Serialize};

/// One IMU heading sample (REP 103: yaw CCW positive, rad; rate CCW positive, rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeadingSample {
    /// When the sample was taken (same clock as [`ControlInput::stamp_ns`]).
    pub stamp_ns: u64,
    /// Yaw, rad (any range; the controller wraps).
    pub yaw_rad: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rps: f64,
}

/// Everything the controller reads in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlInput {
    /// Now, ns (monotonic clock shared with the heading samples).
    pub stamp_ns: u64,
    /// The newest heading sample, if any (may repeat the previous one).
    pub heading: Option<HeadingSample>,
    /// Path length travelled so far according to the estimator, m.
    pub distance_travelled_m: f64,
}

/// Controller settings. `#[serde(default)]`: omitted keys take their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Heading PID.
    pub pid: PidConfig,
    /// Servo pulse mapping.
    pub calibration: DriveCalibration,
    /// A heading sample older than this stops the wheels, ms. Default 200.
    pub heading_stale_ms: f64,
    /// Backwards jitter of stamps tolerated (treated as "no time passed"), ms. Default 5.
    pub time_tolerance_ms: f64,
    /// A turn ends after the remaining angle stayed in the deadband this long, s. Default 0.3.
    pub turn_settle_s: f64,
    /// Nominal robot speed at forward = 1, m/s (only for step timeouts). Default 0.157 (thesis).
    pub full_speed_mps: f64,
    /// Nominal spin rate at turn = 1, rad/s (only for step timeouts). Default 1.5.
    pub full_turn_rate_rps: f64,
    /// Step timeout = `timeout_base_s + timeout_factor × nominal duration`. Default 3.
    pub timeout_factor: f64,
    /// See `timeout_factor`, s. Default 10.
    pub timeout_base_s: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            pid: PidConfig::default(),
            calibration: DriveCalibration::default(),
            heading_stale_ms: 200.0,
            time_tolerance_ms: 5.0,
            turn_settle_s: 0.3,
            full_speed_mps: 0.157,
            full_turn_rate_rps: 1.5,
            timeout_factor: 3.0,
            timeout_base_s: 10.0,
        }
    }
}

/// A controller config that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerConfigError {
    /// PID section.
    #[error(transparent)]
    Pid(#[from] crate::pid::PidConfigError),
    /// Calibration section.
    #[error("calibration.{0}")]
    Calibration(#[from] crate::mixer::CalibrationError),
    /// Another field.
    #[error("{field} = {value}: must be finite and > 0")]
    Field {
        /// The key.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

impl ControllerConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<(), ControllerConfigError> {
        self.pid.validate()?;
        self.calibration.validate()?;
        for (field, value, may_be_zero) in [
            ("heading_stale_ms", self.heading_stale_ms, false),
            ("time_tolerance_ms", self.time_tolerance_ms, true),
            ("turn_settle_s", self.turn_settle_s, true),
            ("full_speed_mps", self.full_speed_mps, false),
            ("full_turn_rate_rps", self.full_turn_rate_rps, false),
            ("timeout_factor", self.timeout_factor, false),
            ("timeout_base_s", self.timeout_base_s, true),
        ] {
            if !value.is_finite() || value < 0.0 || (value == 0.0 && !may_be_zero) {
                return Err(ControllerConfigError::Field { field, value });
            }
        }
        Ok(())
    }
}

/// Why the wheels were stopped.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum StopReason {
    /// All steps done.
    #[error("plan complete")]
    PlanComplete,
    /// No fresh heading.
    #[error("heading stale: newest sample {age_ms:.1} ms old (limit {limit_ms} ms){}", if *.ever_received { "" } else { ", none received yet" })]
    HeadingStale {
        /// Age of the newest sample (or time since the first tick if none), ms.
        age_ms: f64,
        /// The limit, ms.
        limit_ms: f64,
        /// Whether any sample had arrived.
        ever_received: bool,
    },
    /// NaN or infinity in an input.
    #[error("input {field} is not finite ({value})")]
    NonFiniteInput {
        /// Which input.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// `ControlInput::stamp_ns` went backwards beyond the tolerance.
    #[error("time went backwards: tick at {stamp_ns} ns after {previous_ns} ns")]
    TimeWentBackwards {
        /// This tick.
        stamp_ns: u64,
        /// The previous tick.
        previous_ns: u64,
    },
    /// A heading sample is stamped later than the tick beyond the tolerance.
    #[error("heading sample from the future: sample at {sample_ns} ns, tick at {stamp_ns} ns")]
    HeadingFromFuture {
        /// Sample stamp.
        sample_ns: u64,
        /// Tick stamp.
        stamp_ns: u64,
    },
    /// A heading sample is older than the previous one beyond the tolerance.
    #[error("heading samples went backwards: {sample_ns} ns after {previous_ns} ns")]
    HeadingWentBackwards {
        /// New sample stamp.
        sample_ns: u64,
        /// Previous sample stamp.
        previous_ns: u64,
    },
    /// A step took far longer than it should (stuck robot, dead estimator).
    #[error("step {step} timed out after {elapsed_s:.1} s (limit {limit_s:.1} s)")]
    StepTimeout {
        /// Step index.
        step: usize,
        /// Time spent, s.
        elapsed_s: f64,
        /// The limit, s.
        limit_s: f64,
    },
    /// The PID refused an input the controller had passed (should not happen).
    #[error("internal controller error: {detail}")]
    Internal {
        /// What happened.
        detail: String,
    },
    /// Stop requested from outside (signal, shutdown, operator).
    #[error("stop requested: {why}")]
    Requested {
        /// Who or why, for the log.
        why: String,
    },
}

/// What the controller is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerMode {
    /// Manual plan: PWM disabled.
    Manual,
    /// Sequence started, no heading sample yet: stop pulses.
    WaitingForHeading,
    /// Straight step.
    Straight,
    /// Turn step.
    Turn,
    /// Pause step.
    Pause,
    /// Latched stop.
    Stopped,
}

/// Controller state for logs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerStatus {
    /// Mode.
    pub mode: ControllerMode,
    /// Current step, if running a sequence.
    pub step_index: Option<usize>,
    /// Heading setpoint, rad (straight: held heading; turn: yaw + remaining angle, unwrapped).
    pub setpoint_rad: Option<f64>,
    /// PID terms of this tick (zero when the PID did not run).
    pub pid: PidOutput,
    /// Remaining turn angle, rad (turn steps).
    pub remaining_rad: Option<f64>,
    /// Forward command requested by the step, in [0, 1] (the mixer may lower it to keep steering).
    pub forward: f64,
    /// Why stopped, once stopped.
    pub stop_reason: Option<StopReason>,
}

/// The controller's output for one tick.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveCommand {
    /// The tick's stamp.
    pub stamp_ns: u64,
    /// What the output must do.
    pub action: OutputAction,
    /// Normalised wheel speeds (zero unless moving).
    pub wheels: WheelSpeeds,
    /// Left pulse, µs (None = PWM disabled).
    pub left_us: Option<u16>,
    /// Right pulse, µs (None = PWM disabled).
    pub right_us: Option<u16>,
    /// State for logs.
    pub status: ControllerStatus,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Manual,
    Running { index: usize },
    Stopped(StopReason),
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct StepState {
    entered: bool,
    started_ns: u64,
    start_distance_m: f64,
    setpoint_rad: f64,
    turned_rad: f64,
    prev_yaw_rad: f64,
    settled_since_ns: Option<u64>,
}

enum Outcome {
    Drive {
        forward: f64,
        pid: PidOutput,
        setpoint_rad: f64,
        remaining_rad: Option<f64>,
        mode: ControllerMode,
    },
    Hold,
    Done,
    Fail(StopReason),
}

/// Plan executor + PID + mixer + safety.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    plan: Plan,
    pid: HeadingPid,
    phase: Phase,
    first_stamp_ns: Option<u64>,
    last_stamp_ns: Option<u64>,
    last_heading: Option<HeadingSample>,
    step: StepState,
}

fn ms_to_ns(ms: f64) -> u64 {
    // Validated finite and >= 0; `as` saturates for huge values.
    (ms * 1e6) as u64
}

impl Controller {
    /// A controller for `plan` (validated config).
    pub fn new(plan: Plan, config: ControllerConfig) -> Result<Self, ControllerConfigError> {
        config.validate()?;
        let phase = match plan.mode {
            PlanMode::Manual => Phase::Manual,
            PlanMode::Sequence => Phase::Running { index: 0 },
        };
        Ok(Self {
            pid: HeadingPid::new(config.pid)?,
            config,
            plan,
            phase,
            first_stamp_ns: None,
            last_stamp_ns: None,
            last_heading: None,
            step: StepState::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The latched stop reason, if stopped.
    pub fn stop_reason(&self) -> Option<&StopReason> {
        match &self.phase {
            Phase::Stopped(r) => Some(r),
            _ => None,
        }
    }

    /// Latch a stop (keeps an earlier reason). The next `step` commands the stop pulse.
    pub fn request_stop(&mut self, why: impl Into<String>) {
        self.latch(StopReason::Requested { why: why.into() });
    }

    fn latch(&mut self, reason: StopReason) {
        if !matches!(self.phase, Phase::Stopped(_)) {
            self.phase = Phase::Stopped(reason);
            self.pid.reset();
        }
    }

    fn check_input(&self, input: &ControlInput) -> Result<(), StopReason> {
        let tol_ns = ms_to_ns(self.config.time_tolerance_ms);
        if !input.distance_travelled_m.is_finite() {
            return Err(StopReason::NonFiniteInput {
                field: "distance_travelled_m",
                value: input.distance_travelled_m,
            });
        }
        if let Some(previous_ns) = self.last_stamp_ns
            && input.stamp_ns.saturating_add(tol_ns) < previous_ns
        {
            return Err(StopReason::TimeWentBackwards {
                stamp_ns: input.stamp_ns,
                previous_ns,
            });
        }
        if let Some(h) = input.heading {
            for (field, value) in [
                ("heading.yaw_rad", h.yaw_rad),
                ("heading.yaw_rate_rps", h.yaw_rate_rps),
            ] {
                if !value.is_finite() {
                    return Err(StopReason::NonFiniteInput { field, value });
                }
            }
            if h.stamp_ns > input.stamp_ns.saturating_add(tol_ns) {
                return Err(StopReason::HeadingFromFuture {
                    sample_ns: h.stamp_ns,
                    stamp_ns: input.stamp_ns,
                });
            }
            if let Some(last) = self.last_heading
                && h.stamp_ns.saturating_add(tol_ns) < last.stamp_ns
            {
                return Err(StopReason::HeadingWentBackwards {
                    sample_ns: h.stamp_ns,
                    previous_ns: last.stamp_ns,
                });
            }
        }
        Ok(())
    }

    /// One tick. Never fails: problems become a latched stop, reported in the command's status.
    pub fn step(&mut self, input: &ControlInput) -> DriveCommand {
        if let Err(reason) = self.check_input(input) {
            self.latch(reason);
        } else {
            // Within tolerance, a slightly earlier stamp counts as "no time passed".
            let now = self
                .last_stamp_ns
                .map_or(input.stamp_ns, |p| p.max(input.stamp_ns));
            self.last_stamp_ns = Some(now);
            self.first_stamp_ns.get_or_insert(now);
            if let Some(h) = input.heading
                && self.last_heading.is_none_or(|last| h.stamp_ns >= last.stamp_ns)
            {
                self.last_heading = Some(h);
            }
        }
        let now = self.last_stamp_ns.unwrap_or(input.stamp_ns);
        match self.phase.clone() {
            Phase::Stopped(reason) => self.stop_command(now, ControllerMode::Stopped, None, Some(reason)),
            Phase::Manual => self.command(
                now,
                OutputAction::Disable,
                WheelSpeeds::default(),
                ControllerMode::Manual,
            ),
            Phase::Running { index } => self.run(now, index, input.distance_travelled_m),
        }
    }

    fn stale_check(&self, now: u64) -> Result<(), StopReason> {
        let limit_ns = ms_to_ns(self.config.heading_stale_ms);
        let reference = self
            .last_heading
            .map(|h| h.stamp_ns)
            .or(self.first_stamp_ns)
            .unwrap_or(now);
        let age_ns = now.saturating_sub(reference);
        if age_ns > limit_ns {
            return Err(StopReason::HeadingStale {
                age_ms: age_ns as f64 * 1e-6,
                limit_ms: self.config.heading_stale_ms,
                ever_received: self.last_heading.is_some(),
            });
        }
        Ok(())
    }

    fn run(&mut self, now: u64, mut index: usize, distance_m: f64) -> DriveCommand {
        if let Err(reason) = self.stale_check(now) {
            self.latch(reason.clone());
            return self.stop_command(now, ControllerMode::Stopped, None, Some(reason));
        }
        let Some(heading) = self.last_heading else {
            return self.stop_command(now, ControllerMode::WaitingForHeading, Some(index), None);
        };
        // Each iteration either returns or advances `index`; bounded by the number of steps.
        for _ in 0..=self.plan.steps.len() {
            let Some(step) = self.plan.steps.get(index).copied() else {
                break;
            };
            if !self.step.entered {
                self.enter_step(now, distance_m, heading);
            }
            match self.execute(step, index, now, distance_m, heading) {
                Outcome::Done => {
                    index += 1;
                    self.phase = Phase::Running { index };
                    self.step.entered = false;
                }
                Outcome::Fail(reason) => {
                    self.latch(reason.clone());
                    return self.stop_command(now, ControllerMode::Stopped, Some(index), Some(reason));
                }
                Outcome::Hold => return self.stop_command(now, ControllerMode::Pause, Some(index), None),
                Outcome::Drive {
                    forward,
                    pid,
                    setpoint_rad,
                    remaining_rad,
                    mode,
                } => {
                    let wheels = DriveMixer::mix(forward, pid.output);
                    let (left_us, right_us) = self.config.calibration.pulses_us(wheels);
                    let mut cmd = self.command(now, OutputAction::Pulses { left_us, right_us }, wheels, mode);
                    cmd.status.step_index = Some(index);
                    cmd.status.setpoint_rad = Some(setpoint_rad);
                    cmd.status.pid = pid;
                    cmd.status.remaining_rad = remaining_rad;
                    cmd.status.forward = forward;
                    return cmd;
                }
            }
        }
        self.latch(StopReason::PlanComplete);
        self.stop_command(now, ControllerMode::Stopped, None, Some(StopReason::PlanComplete))
    }

    fn enter_step(&mut self, now: u64, distance_m: f64, heading: HeadingSample) {
        self.pid.reset();
        self.step = StepState {
            entered: true,
            started_ns: now,
            start_distance_m: distance_m,
            setpoint_rad: heading.yaw_rad,
            turned_rad: 0.0,
            prev_yaw_rad: heading.yaw_rad,
            settled_since_ns: None,
        };
    }

    fn timeout(&self, index: usize, elapsed_s: f64, nominal_s: f64) -> Option<StopReason> {
        let limit_s = self.config.timeout_base_s + self.config.timeout_factor * nominal_s;
        (elapsed_s > limit_s).then_some(StopReason::StepTimeout {
            step: index,
            elapsed_s,
            limit_s,
        })
    }

    fn execute(&mut self, step: Step, index: usize, now: u64, distance_m: f64, h: HeadingSample) -> Outcome {
        let elapsed_s = now.saturating_sub(self.step.started_ns) as f64 * 1e-9;
        let pid_result = |r: Result<PidOutput, crate::pid::PidError>| {
            r.map_err(|e| StopReason::Internal {
                detail: e.to_string(),
            })
        };
        match step {
            Step::Pause { duration_s } => {
                if elapsed_s >= duration_s {
                    Outcome::Done
                } else {
                    Outcome::Hold
                }
            }
            Step::Straight { extent, speed } => {
                match extent {
                    StraightExtent::DistanceM(d) => {
                        if distance_m - self.step.start_distance_m >= d {
                            return Outcome::Done;
                        }
                        let nominal_s = d / (speed * self.config.full_speed_mps);
                        if let Some(reason) = self.timeout(index, elapsed_s, nominal_s) {
                            return Outcome::Fail(reason);
                        }
                    }
                    StraightExtent::DurationS(t) => {
                        if elapsed_s >= t {
                            return Outcome::Done;
                        }
                    }
                }
                let setpoint_rad = self.step.setpoint_rad;
                match pid_result(self.pid.update(now, setpoint_rad, h.yaw_rad, h.yaw_rate_rps)) {
                    Ok(pid) => Outcome::Drive {
                        forward: speed,
                        pid,
                        setpoint_rad,
                        remaining_rad: None,
                        mode: ControllerMode::Straight,
                    },
                    Err(reason) => Outcome::Fail(reason),
                }
            }
            Step::Turn { angle_deg, speed } => {
                self.step.turned_rad += wrap_angle_rad(h.yaw_rad - self.step.prev_yaw_rad);
                self.step.prev_yaw_rad = h.yaw_rad;
                let angle_rad = angle_deg.to_radians();
                let remaining_rad = angle_rad - self.step.turned_rad;
                let setpoint_rad = h.yaw_rad + remaining_rad;
                let command_rad = remaining_rad.clamp(-3.0, 3.0);
                let limit = speed * self.config.pid.output_limit;
                let pid = match pid_result(self.pid.update_limited(
                    now,
                    h.yaw_rad + command_rad,
                    h.yaw_rad,
                    h.yaw_rate_rps,
                    limit,
                )) {
                    Ok(pid) => pid,
                    Err(reason) => return Outcome::Fail(reason),
                };
                if remaining_rad.abs() <= self.config.pid.deadband_rad {
                    let since = *self.step.settled_since_ns.get_or_insert(now);
                    if now.saturating_sub(since) as f64 * 1e-9 >= self.config.turn_settle_s {
                        return Outcome::Done;
                    }
                } else {
                    self.step.settled_since_ns = None;
                }
                let nominal_s = angle_rad.abs() / (speed * self.config.full_turn_rate_rps);
                if let Some(reason) = self.timeout(index, elapsed_s, nominal_s) {
                    return Outcome::Fail(reason);
                }
                Outcome::Drive {
                    forward: 0.0,
                    pid,
                    setpoint_rad,
                    remaining_rad: Some(remaining_rad),
                    mode: ControllerMode::Turn,
                }
            }
        }
    }

    fn command(
        &self,
        now: u64,
        action: OutputAction,
        wheels: WheelSpeeds,
        mode: ControllerMode,
    ) -> DriveCommand {
        let (left_us, right_us) = match action {
            OutputAction::Pulses { left_us, right_us } => (Some(left_us), Some(right_us)),
            OutputAction::Stop => {
                let (l, r) = self.config.calibration.stop_pulses_us();
                (Some(l), Some(r))
            }
            OutputAction::Disable => (None, None),
        };
        DriveCommand {
            stamp_ns: now,
            action,
            wheels,
            left_us,
            right_us,
            status: ControllerStatus {
                mode,
                step_index: None,
                setpoint_rad: None,
                pid: PidOutput::default(),
                remaining_rad: None,
                forward: 0.0,
                stop_reason: None,
            },
        }
    }

    fn stop_command(
        &self,
        now: u64,
        mode: ControllerMode,
        step_index: Option<usize>,
        reason: Option<StopReason>,
    ) -> DriveCommand {
        let mut cmd = self.command(now, OutputAction::Stop, WheelSpeeds::default(), mode);
        cmd.status.step_index = step_index;
        cmd.status.stop_reason = reason;
        cmd
    }
}
