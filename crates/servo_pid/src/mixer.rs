//! Differential-drive mixing and servo pulse mapping.
//!
//! Frames and signs (REP 103): x forward, y left, z up; a positive turn command is CCW (yaw increasing), so it
//! speeds up the **right** wheel: `left = forward − turn`, `right = forward + turn`. Wheel speeds are
//! normalised: +1 = the servo's full speed rolling the robot forward.
//!
//! Saturation: when `|forward| + |turn| > 1` a wheel would exceed full speed; the forward part gives way
//! (`|forward| ← 1 − |turn|`) so the commanded difference between the wheels, i.e. the steering, is kept.
//!
//! Pulses (Parallax continuous-rotation servo, spec §3.1): 1500 µs = stop, about ±200 µs = full speed, a longer
//! pulse turns the horn CCW seen from the horn. The servos are mirror-mounted: to roll forward the left wheel
//! turns CCW (longer pulse) and the right wheel CW (shorter pulse) — Boe-Bot forward is left 1700 µs, right
//! 1300 µs. So by default the **right** servo is `inverted` (positive wheel speed → pulse shorter than stop).
//! If your robot has the servos the other way round, flip both `inverted` flags in the config.

use serde::{Deserialize, Serialize};

/// Normalised wheel speeds, each in [-1, 1]; +1 = full speed forward.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelSpeeds {
    /// Left wheel.
    pub left: f64,
    /// Right wheel.
    pub right: f64,
}

/// Unicycle → wheels mixer for normalised commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveMixer;

fn finite_clamped(x: f64) -> f64 {
    if x.is_finite() { x.clamp(-1.0, 1.0) } else { 0.0 }
}

impl DriveMixer {
    /// Mix `forward` in [-1, 1] and `turn` in [-1, 1] (positive = CCW) into wheel speeds, each in [-1, 1].
    /// Inputs are clamped; a non-finite input counts as 0 (the controller rejects NaN before this point).
    ///
    /// ```
    /// use servo_pid::mixer::DriveMixer;
    /// let w = DriveMixer::mix(0.8, 0.5);
    /// assert_eq!((w.left, w.right), (0.0, 1.0)); // forward gave way: 0.8 → 0.5
    /// ```
    pub fn mix(forward: f64, turn: f64) -> WheelSpeeds {
        let turn = finite_clamped(turn);
        let mut forward = finite_clamped(forward);
        let headroom = 1.0 - turn.abs();
        if forward.abs() > headroom {
            forward = forward.signum() * headroom;
        }
        WheelSpeeds {
            left: (forward - turn).clamp(-1.0, 1.0),
            right: (forward + turn).clamp(-1.0, 1.0),
        }
    }
}

/// One servo's pulse mapping. `#[serde(default)]`: omitted keys take the Parallax defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoCalibration {
    /// Nominal stop pulse, µs. Default 1500.
    pub stop_us: f64,
    /// Measured offset of this servo's true stop from `stop_us`, µs (spec §3.3). Default 0.
    pub trim_us: f64,
    /// Pulse offset from the stop (`stop_us + trim_us`) at full speed, µs. Default 200.
    pub full_speed_us: f64,
    /// Offset added to any non-zero command so small commands leave the servo's dead band, µs. Default 0.
    pub deadband_us: f64,
    /// Positive wheel speed gives a pulse **shorter** than the stop. Default false (left servo); the right
    /// servo's default is true (see [`DriveCalibration::default`]).
    pub inverted: bool,
    /// Lowest pulse ever sent, µs. Default 1300.
    pub min_us: f64,
    /// Highest pulse ever sent, µs. Default 1700.
    pub max_us: f64,
}

impl Default for ServoCalibration {
    fn default() -> Self {
        Self {
            stop_us: 1500.0,
            trim_us: 0.0,
            full_speed_us: 200.0,
            deadband_us: 0.0,
            inverted: false,
            min_us: 1300.0,
            max_us: 1700.0,
        }
    }
}

/// A calibration field out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{servo}.{field} = {value}: {requirement}")]
pub struct CalibrationError {
    /// `left` or `right`.
    pub servo: &'static str,
    /// The offending key.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must satisfy.
    pub requirement: &'static str,
}

impl ServoCalibration {
    /// The stop pulse actually sent, µs (`stop_us + trim_us`, rounded, clamped to the limits).
    pub fn stop_pulse_us(&self) -> u16 {
        self.clamp_round(self.stop_us + self.trim_us)
    }

    fn clamp_round(&self, pulse_us: f64) -> u16 {
        // Validated limits lie in [500, 2500], so the cast cannot truncate.
        pulse_us.clamp(self.min_us, self.max_us).round() as u16
    }

    /// Pulse width for a normalised wheel speed (clamped to [-1, 1]; non-finite → stop), µs.
    ///
    /// ```
    /// use servo_pid::mixer::ServoCalibration;
    /// let left = ServoCalibration::default();
    /// assert_eq!(left.pulse_us(1.0), 1700);
    /// let right = ServoCalibration { inverted: true, trim_us: -4.0, ..ServoCalibration::default() };
    /// assert_eq!(right.pulse_us(0.0), 1496);
    /// assert_eq!(right.pulse_us(0.5), 1396);
    /// ```
    pub fn pulse_us(&self, speed: f64) -> u16 {
        let s = finite_clamped(speed);
        let s = if self.inverted { -s } else { s };
        let centre_us = self.stop_us + self.trim_us;
        if s == 0.0 {
            return self.clamp_round(centre_us);
        }
        let span_us = self.full_speed_us - self.deadband_us;
        self.clamp_round(centre_us + s.signum() * (self.deadband_us + span_us * s.abs()))
    }

    /// The normalised wheel speed this calibration means by `pulse_us` (inverse of [`Self::pulse_us`],
    /// clamped to [-1, 1]); for simulators decoding commanded pulses with the same calibration.
    pub fn speed_from_pulse(&self, pulse_us: u16) -> f64 {
        let offset_us = f64::from(pulse_us) - (self.stop_us + self.trim_us);
        let magnitude_us = offset_us.abs() - self.deadband_us;
        if offset_us.abs() < 0.5 || magnitude_us <= 0.0 {
            return 0.0;
        }
        let speed =
            (offset_us.signum() * magnitude_us / (self.full_speed_us - self.deadband_us)).clamp(-1.0, 1.0);
        if self.inverted { -speed } else { speed }
    }

    /// Check the fields; `servo` names the servo in the error.
    pub fn validate(&self, servo: &'static str) -> Result<(), CalibrationError> {
        let err = |field, value, requirement| {
            Err(CalibrationError {
                servo,
                field,
                value,
                requirement,
            })
        };
        for (field, value) in [
            ("stop_us", self.stop_us),
            ("trim_us", self.trim_us),
            ("full_speed_us", self.full_speed_us),
            ("deadband_us", self.deadband_us),
            ("min_us", self.min_us),
            ("max_us", self.max_us),
        ] {
            if !value.is_finite() {
                return err(field, value, "must be finite");
            }
        }
        if !(500.0..=2500.0).contains(&self.min_us) {
            return err("min_us", self.min_us, "must be in [500, 2500] µs");
        }
        if !(500.0..=2500.0).contains(&self.max_us) || self.max_us <= self.min_us {
            return err(
                "max_us",
                self.max_us,
                "must be in [500, 2500] µs and above min_us",
            );
        }
        let centre = self.stop_us + self.trim_us;
        if centre < self.min_us || centre > self.max_us {
            return err(
                "trim_us",
                self.trim_us,
                "stop_us + trim_us must lie within [min_us, max_us]",
            );
        }
        if self.deadband_us < 0.0 {
            return err("deadband_us", self.deadband_us, "must be >= 0");
        }
        if self.full_speed_us <= self.deadband_us {
            return err("full_speed_us", self.full_speed_us, "must be > deadband_us");
        }
        Ok(())
    }
}

/// Both servos. Default: left not inverted, right inverted (mirror mounting, Boe-Bot convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveCalibration {
    /// Left servo.
    pub left: ServoCalibration,
    /// Right servo.
    pub right: ServoCalibration,
}

impl Default for DriveCalibration {
    fn default() -> Self {
        Self {
            left: ServoCalibration::default(),
            right: ServoCalibration {
                inverted: true,
                ..ServoCalibration::default()
            },
        }
    }
}

impl DriveCalibration {
    /// `(left_us, right_us)` for wheel speeds.
    pub fn pulses_us(&self, wheels: WheelSpeeds) -> (u16, u16) {
        (self.left.pulse_us(wheels.left), self.right.pulse_us(wheels.right))
    }

    /// `(left_us, right_us)` stop pulses (with trims).
    pub fn stop_pulses_us(&self) -> (u16, u16) {
        (self.left.stop_pulse_us(), self.right.stop_pulse_us())
    }

    /// Wheel speeds meant by a pulse pair (inverse mapping, for simulators).
    pub fn wheels_from_pulses(&self, left_us: u16, right_us: u16) -> WheelSpeeds {
        WheelSpeeds {
            left: self.left.speed_from_pulse(left_us),
            right: self.right.speed_from_pulse(right_us),
        }
    }

    /// Validate both servos.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        self.left.validate("left")?;
        self.right.validate("right")
    }
}
