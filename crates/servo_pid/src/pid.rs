//! Heading PID: time-step aware, wrapped error, derivative on the measured yaw rate, anti-windup.
//!
//! # Units
//! The output `u` is a normalised **turn command** in `[-output_limit, output_limit]` (at most `[-1, 1]`):
//! `u = +1` drives the right wheel forward and the left wheel backward at full speed (a CCW spin, REP 103);
//! see [`crate::mixer`]. With the error `e = wrap(setpoint − yaw)` in rad and the yaw rate `ω` in rad/s:
//!
//! | gain | unit | meaning |
//! |------|------|---------|
//! | `kp` | 1/rad | turn command per rad of heading error (10 → saturates at 0.1 rad ≈ 5.7°) |
//! | `ki` | 1/(rad·s) | turn command per rad·s of accumulated error (gains per **second**, not per loop) |
//! | `kd` | s/rad | turn command per rad/s of yaw rate (the D term is `−kd·ω`) |
//!
//! The defaults are the thesis gains (Kp 10, Ki 1.5, Kd 2, deadband 0.05 rad = 2.87°). The thesis did not
//! state units; its deadband of exactly 0.05 rad says they were per radian, and this crate reads them per
//! second. On the lag-limited kinematic robot of the tests they meet the issue's criterion unchanged.
//!
//! # Algorithm (one [`HeadingPid::update`])
//! 1. `dt` = time since the previous update (0 on the first; clamped to `max_dt_s` so a stalled IMU read
//!    cannot integrate a huge step); time going backwards is an error.
//! 2. `e = wrap(setpoint − yaw)` into (−π, π], so 179° → −179° is a 2° step, never 358°.
//! 3. `P = kp·e`, `D = −kd·ω` with ω the gyro yaw rate ([`DerivativeSource::YawRate`], default) or the low-passed
//!    difference of successive yaws ([`DerivativeSource::Measurement`]). Never the derivative of the error, so a
//!    setpoint change gives no kick and the ±π wrap gives no spike.
//! 4. The integral stores `Σ ki·e·dt` (output units, so a gain change does not bump it), bounded to
//!    `±integral_limit`, and is **not** advanced while the output saturates in the direction of the error
//!    (conditional integration).
//! 5. Deadband: while `|e| ≤ deadband_rad` P and D are zero and the integral is frozen; the output is 0 (the
//!    thesis) or the frozen I term (`deadband_hold_integral = true`, which keeps a learned trim bias).
//! 6. `u = clamp(P + I + D, ±output_limit)`.
//!
//! Call [`HeadingPid::reset`] on every mode change (new plan step, manual → auto) for a bumpless start.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Wrap an angle into (−π, π].
///
/// ```
/// use servo_pid::pid::wrap_angle_rad;
/// use std::f64::consts::PI;
/// assert!((wrap_angle_rad(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
/// assert_eq!(wrap_angle_rad(-PI), PI);
/// ```
pub fn wrap_angle_rad(angle_rad: f64) -> f64 {
    if !angle_rad.is_finite() {
        return angle_rad;
    }
    let mut wrapped = angle_rad - TAU * (angle_rad / TAU).round();
    if wrapped <= -PI {
        wrapped += TAU;
    }
    if wrapped > PI {
        wrapped -= TAU;
    }
    wrapped
}

/// Where the derivative term gets its rate from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DerivativeSource {
    /// The measured (gyro) yaw rate passed to `update` (BNO055 gyro Z). Default: no differencing noise.
    #[default]
    YawRate,
    /// Differences of successive yaw measurements, low-passed with `derivative_filter_s`.
    Measurement,
}

/// PID gains and limits. `#[serde(default)]`: any omitted key takes its thesis default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidConfig {
    /// Proportional gain, turn command per rad of heading error. Default 10 (thesis).
    pub kp: f64,
    /// Integral gain, turn command per rad·s. Default 1.5 (thesis).
    pub ki: f64,
    /// Derivative gain, turn command per rad/s of yaw rate. Default 2 (thesis).
    pub kd: f64,
    /// Heading error below which no correction is made, rad. Default 0.05 (thesis, 2.87°).
    pub deadband_rad: f64,
    /// Output limit (turn command), in (0, 1]. Default 1.
    pub output_limit: f64,
    /// Bound on the integral term (turn command units), ≥ 0. Default 0.3.
    pub integral_limit: f64,
    /// Source of the D term. Default [`DerivativeSource::YawRate`].
    pub derivative: DerivativeSource,
    /// Low-pass time constant of the measurement derivative, s (only for `Measurement`). Default 0.05.
    pub derivative_filter_s: f64,
    /// Largest time step used for integration, s (guards dt spikes after IMU retries). Default 0.1.
    pub max_dt_s: f64,
    /// Inside the deadband output the frozen I term instead of 0. Default false (thesis behaviour).
    pub deadband_hold_integral: bool,
}

impl Default for PidConfig {
    fn default() -> Self {
        Self {
            kp: 10.0,
            ki: 1.5,
            kd: 2.0,
            deadband_rad: 0.05,
            output_limit: 1.0,
            integral_limit: 0.3,
            derivative: DerivativeSource::YawRate,
            derivative_filter_s: 0.05,
            max_dt_s: 0.1,
            deadband_hold_integral: false,
        }
    }
}

/// A [`PidConfig`] field that is out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("pid.{field} = {value}: {requirement}")]
pub struct PidConfigError {
    /// The offending key.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must satisfy.
    pub requirement: &'static str,
}

impl PidConfig {
    /// Check every field; the error names the key.
    pub fn validate(&self) -> Result<(), PidConfigError> {
        let check = |field, value: f64, ok: bool, requirement| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(PidConfigError {
                    field,
                    value,
                    requirement,
                })
            }
        };
        check("kp", self.kp, self.kp >= 0.0, "must be finite and >= 0")?;
        check("ki", self.ki, self.ki >= 0.0, "must be finite and >= 0")?;
        check("kd", self.kd, self.kd >= 0.0, "must be finite and >= 0")?;
        check(
            "deadband_rad",
            self.deadband_rad,
            (0.0..PI).contains(&self.deadband_rad),
            "must be in [0, pi)",
        )?;
        check(
            "output_limit",
            self.output_limit,
            self.output_limit > 0.0 && self.output_limit <= 1.0,
            "must be in (0, 1]",
        )?;
        check(
            "integral_limit",
            self.integral_limit,
            self.integral_limit >= 0.0,
            "must be finite and >= 0",
        )?;
        check(
            "derivative_filter_s",
            self.derivative_filter_s,
            self.derivative_filter_s >= 0.0,
            "must be finite and >= 0",
        )?;
        check(
            "max_dt_s",
            self.max_dt_s,
            self.max_dt_s > 0.0,
            "must be finite and > 0",
        )?;
        Ok(())
    }
}

/// Errors of one PID update: the input was unusable, the state is unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PidError {
    /// An input was NaN or infinite.
    #[error("pid input {field} is not finite ({value})")]
    NonFinite {
        /// Which argument.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// `stamp_ns` was earlier than the previous update's.
    #[error("pid time went backwards: {stamp_ns} ns after {previous_ns} ns")]
    TimeWentBackwards {
        /// This update's stamp.
        stamp_ns: u64,
        /// The previous update's stamp.
        previous_ns: u64,
    },
}

/// One update's result, with the terms for logs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PidOutput {
    /// Turn command, in `[-limit, limit]`; positive = CCW.
    pub output: f64,
    /// Wrapped heading error `setpoint − yaw`, rad, in (−π, π].
    pub error_rad: f64,
    /// Proportional term.
    pub p: f64,
    /// Integral term (as applied).
    pub i: f64,
    /// Derivative term.
    pub d: f64,
    /// `P + I + D` exceeded the limit and was clamped.
    pub saturated: bool,
    /// The error was inside the deadband.
    pub in_deadband: bool,
}

/// The heading controller. Pure: time comes in as `stamp_ns`, no clocks inside.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadingPid {
    config: PidConfig,
    integral: f64,
    last_stamp_ns: Option<u64>,
    last_yaw_rad: Option<f64>,
    filtered_rate_rps: f64,
}

impl HeadingPid {
    /// A controller with `config` (validated).
    pub fn new(config: PidConfig) -> Result<Self, PidConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            integral: 0.0,
            last_stamp_ns: None,
            last_yaw_rad: None,
            filtered_rate_rps: 0.0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PidConfig {
        &self.config
    }

    /// The stored integral term (turn command units).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Forget the integral, the previous time and the previous measurement (bumpless restart).
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_stamp_ns = None;
        self.last_yaw_rad = None;
        self.filtered_rate_rps = 0.0;
    }

    /// One step with the configured output limit. See the module docs for the algorithm.
    pub fn update(
        &mut self,
        stamp_ns: u64,
        setpoint_rad: f64,
        yaw_rad: f64,
        yaw_rate_rps: f64,
    ) -> Result<PidOutput, PidError> {
        self.update_limited(
            stamp_ns,
            setpoint_rad,
            yaw_rad,
            yaw_rate_rps,
            self.config.output_limit,
        )
    }

    /// One step with a tighter output limit `limit` (clamped to `(0, output_limit]`), e.g. a slower turn.
    /// Anti-windup acts on this effective limit.
    pub fn update_limited(
        &mut self,
        stamp_ns: u64,
        setpoint_rad: f64,
        yaw_rad: f64,
        yaw_rate_rps: f64,
        limit: f64,
    ) -> Result<PidOutput, PidError> {
        for (field, value) in [
            ("setpoint_rad", setpoint_rad),
            ("yaw_rad", yaw_rad),
            ("yaw_rate_rps", yaw_rate_rps),
            ("limit", limit),
        ] {
            if !value.is_finite() {
                return Err(PidError::NonFinite { field, value });
            }
        }
        let cfg = self.config;
        let limit = limit.clamp(0.0, cfg.output_limit);
        let (dt_s, dt_raw_s) = match self.last_stamp_ns {
            Some(previous_ns) if stamp_ns < previous_ns => {
                return Err(PidError::TimeWentBackwards {
                    stamp_ns,
                    previous_ns,
                });
            }
            Some(previous_ns) => {
                let raw = (stamp_ns - previous_ns) as f64 * 1e-9;
                (raw.min(cfg.max_dt_s), raw)
            }
            None => (0.0, 0.0),
        };

        let rate_rps = match cfg.derivative {
            DerivativeSource::YawRate => yaw_rate_rps,
            DerivativeSource::Measurement => {
                if let (Some(last), true) = (self.last_yaw_rad, dt_raw_s > 0.0) {
                    let raw = wrap_angle_rad(yaw_rad - last) / dt_raw_s;
                    let alpha = dt_raw_s / (cfg.derivative_filter_s + dt_raw_s);
                    self.filtered_rate_rps += alpha * (raw - self.filtered_rate_rps);
                }
                self.filtered_rate_rps
            }
        };
        self.last_stamp_ns = Some(stamp_ns);
        self.last_yaw_rad = Some(yaw_rad);

        let error_rad = wrap_angle_rad(setpoint_rad - yaw_rad);
        let in_deadband = error_rad.abs() <= cfg.deadband_rad;
        if in_deadband {
            let i = if cfg.deadband_hold_integral {
                self.integral
            } else {
                0.0
            };
            let output = i.clamp(-limit, limit);
            return Ok(PidOutput {
                output,
                error_rad,
                p: 0.0,
                i,
                d: 0.0,
                saturated: i.abs() > limit,
                in_deadband,
            });
        }

        let p = cfg.kp * error_rad;
        let d = -cfg.kd * rate_rps;
        // Conditional integration: advance only if the output is not saturated in the error's direction.
        let unsat = p + self.integral + d;
        let pushing_deeper = unsat.abs() >= limit && unsat.signum() == error_rad.signum();
        if dt_s > 0.0 && !pushing_deeper {
            self.integral =
                (self.integral + cfg.ki * error_rad * dt_s).clamp(-cfg.integral_limit, cfg.integral_limit);
        }
        let i = self.integral;
        let total = p + i + d;
        Ok(PidOutput {
            output: total.clamp(-limit, limit),
            error_rad,
            p,
            i,
            d,
            saturated: total.abs() > limit,
            in_deadband,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_is_half_open_at_pi() {
        assert_eq!(wrap_angle_rad(PI), PI);
        assert_eq!(wrap_angle_rad(-PI), PI);
        assert!(
            (wrap_angle_rad(1.0_f64.to_radians() - 359.0_f64.to_radians()) - 2.0_f64.to_radians()).abs()
                < 1e-12
        );
        assert!((wrap_angle_rad(7.0 * TAU + 0.5) - 0.5).abs() < 1e-9);
        assert!((wrap_angle_rad(-7.0 * TAU - 0.5) + 0.5).abs() < 1e-9);
    }

    #[test]
    fn defaults_are_thesis_gains_and_valid() {
        let c = PidConfig::default();
        assert_eq!((c.kp, c.ki, c.kd, c.deadband_rad), (10.0, 1.5, 2.0, 0.05));
        c.validate().unwrap();
    }

    #[test]
    fn validation_names_field() {
        let c = PidConfig {
            output_limit: 1.5,
            ..PidConfig::default()
        };
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "output_limit");
        assert!(e.to_string().contains("pid.output_limit"));
        assert!(
            PidConfig {
                kd: f64::NAN,
                ..PidConfig::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn derivative_uses_rate_not_error_so_setpoint_step_gives_no_kick() {
        let mut pid = HeadingPid::new(PidConfig::default()).unwrap();
        pid.update(0, 0.0, 0.0, 0.0).unwrap();
        let out = pid.update(10_000_000, 0.08, 0.0, 0.0).unwrap();
        assert_eq!(out.d, 0.0);
        assert!((out.p - 0.8).abs() < 1e-12);
        let out = pid.update(20_000_000, 0.08, 0.0, 0.5).unwrap();
        assert!((out.d + 1.0).abs() < 1e-12);
    }

    #[test]
    fn short_way_across_pi() {
        let mut pid = HeadingPid::new(PidConfig::default()).unwrap();
        // At 175°, want −175°: the short way is +10° (CCW), not −350°.
        let out = pid
            .update(0, (-175.0_f64).to_radians(), 175.0_f64.to_radians(), 0.0)
            .unwrap();
        assert!((out.error_rad - 10.0_f64.to_radians()).abs() < 1e-9);
        assert!(out.output > 0.0);
    }

    #[test]
    fn deadband_outputs_zero_and_freezes_integral() {
        let mut pid = HeadingPid::new(PidConfig::default()).unwrap();
        pid.update(0, 0.06, 0.0, 0.0).unwrap();
        pid.update(100_000_000, 0.06, 0.0, 0.0).unwrap();
        let i = pid.integral();
        assert!(i > 0.0);
        let out = pid.update(200_000_000, 0.04, 0.0, 0.3).unwrap();
        assert!(out.in_deadband);
        assert_eq!(out.output, 0.0);
        assert_eq!(pid.integral(), i);
    }

    #[test]
    fn errors_on_nan_and_backwards_time() {
        let mut pid = HeadingPid::new(PidConfig::default()).unwrap();
        assert!(matches!(
            pid.update(0, 0.0, f64::NAN, 0.0),
            Err(PidError::NonFinite { field: "yaw_rad", .. })
        ));
        pid.update(100, 0.0, 0.0, 0.0).unwrap();
        assert!(matches!(
            pid.update(50, 0.0, 0.0, 0.0),
            Err(PidError::TimeWentBackwards { .. })
        ));
    }

    #[test]
    fn measurement_derivative_ignores_wrap() {
        let cfg = PidConfig {
            derivative: DerivativeSource::Measurement,
            derivative_filter_s: 0.0,
            ..PidConfig::default()
        };
        let mut pid = HeadingPid::new(cfg).unwrap();
        pid.update(0, 0.0, PI - 0.01, 0.0).unwrap();
        // Yaw moves +0.02 rad across the ±π seam in 10 ms: rate 2 rad/s, not −626.
        let out = pid.update(10_000_000, 0.0, -PI + 0.01, 0.0).unwrap();
        assert!((out.d + 2.0 * 2.0).abs() < 1e-6, "d = {}", out.d);
    }
}
