//! A tiny kinematic differential-drive robot for the tests and the control-loop example: a unicycle whose
//! wheels follow the commanded speed through a first-order lag (the servo's response), driven by pulses decoded
//! with the same calibration the controller used.

#![allow(dead_code)]

use servo_pid::{DriveCalibration, WheelSpeeds};

/// Robot parameters and state.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Speed of a wheel at normalised speed 1, m/s (thesis: 0.157).
    pub full_speed_mps: f64,
    /// Distance between the wheels, m.
    pub track_m: f64,
    /// Servo speed response time constant, s.
    pub lag_s: f64,
    /// Multiplicative error of the right wheel (1 = matched servos).
    pub right_gain: f64,
    /// The robot is held: wheels spin (with the lag) but the body does not move.
    pub stuck: bool,
    /// Commanded normalised wheel speeds (None = PWM off: the wheel coasts to a halt with the lag).
    pub command: WheelSpeeds,
    /// Actual normalised wheel speeds.
    pub wheels: WheelSpeeds,
    pub x_m: f64,
    pub y_m: f64,
    /// Yaw, rad, unwrapped.
    pub yaw_rad: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rps: f64,
    /// Path length, m.
    pub distance_m: f64,
}

impl Robot {
    pub fn thesis() -> Self {
        Self {
            full_speed_mps: 0.157,
            track_m: 0.2,
            lag_s: 0.1,
            right_gain: 1.0,
            stuck: false,
            command: WheelSpeeds::default(),
            wheels: WheelSpeeds::default(),
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
            yaw_rate_rps: 0.0,
            distance_m: 0.0,
        }
    }

    /// Apply a pulse command (None = disabled → zero speed).
    pub fn command_pulses(&mut self, cal: &DriveCalibration, left_us: Option<u16>, right_us: Option<u16>) {
        self.command = WheelSpeeds {
            left: left_us.map_or(0.0, |us| cal.left.speed_from_pulse(us)),
            right: right_us.map_or(0.0, |us| cal.right.speed_from_pulse(us)),
        };
    }

    /// Integrate `dt_s` (small steps inside).
    pub fn advance(&mut self, dt_s: f64) {
        let n = (dt_s / 0.001).ceil().max(1.0) as usize;
        let h = dt_s / n as f64;
        for _ in 0..n {
            let a = h / (self.lag_s + h);
            self.wheels.left += a * (self.command.left - self.wheels.left);
            self.wheels.right += a * (self.command.right - self.wheels.right);
            if self.stuck {
                self.yaw_rate_rps = 0.0;
                continue;
            }
            let vl = self.wheels.left * self.full_speed_mps;
            let vr = self.wheels.right * self.full_speed_mps * self.right_gain;
            let v = 0.5 * (vl + vr);
            self.yaw_rate_rps = (vr - vl) / self.track_m;
            self.yaw_rad += self.yaw_rate_rps * h;
            self.x_m += v * self.yaw_rad.cos() * h;
            self.y_m += v * self.yaw_rad.sin() * h;
            self.distance_m += v.abs() * h;
        }
    }
}
