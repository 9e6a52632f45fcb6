//! The robot: differential drive from servo pulses, a scripted trajectory from a motion plan, and the
//! IMU truth.
//!
//! # Servo model (Parallax continuous-rotation servo, spec `bno055_servo.md` §3.1)
//!
//! | parameter | default | why |
//! |---|---|---|
//! | stop pulse | 1500 µs (+ per-servo trim) | "1.5 ms = stop"; the trim pot is never perfect |
//! | dead band | ±5 µs | DPRG list: CR servos ±5 µs (no datasheet number) |
//! | transfer | `50 RPM · tanh(1.2·(|Δ|−db)/100 µs)` | ≈ linear 1400–1600 µs, saturating towards 1300/1700 µs at ~50 RPM (thesis: 50 RPM) |
//! | direction | left forward for pulses > stop (CCW), right forward for pulses < stop | mirror-mounted wheels (Boe-Bot) |
//! | lag | first order, τ = 0.1 s | motor + gearbox inertia |
//! | wheel noise | speed × (1 + N(0, 2 %)) per step, plus a 1 % per-wheel gain error | slip, uneven floor, servo spread |
//! | parasitic lateral velocity | `0.01 m · ω` | the thesis saw the robot slide sideways in turns (caster drag, slip) |
//!
//! With no pulse (`None`) a servo coasts to a stop through the same lag.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::radar::RadarState;
use crate::world::{PlanStep, Pose2, RobotGeometry, wrap_angle};

/// One servo's response.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoModel {
    /// Pulse at which the servo stands still, µs.
    pub stop_us: f64,
    /// Half width of the dead band, µs.
    pub deadband_us: f64,
    /// Saturation speed, RPM.
    pub max_rpm: f64,
    /// Pulse offset at which the speed reaches ~80 % of `max_rpm`, µs.
    pub band_us: f64,
    /// First-order lag time constant, s.
    pub tau_s: f64,
}

impl Default for ServoModel {
    fn default() -> Self {
        ServoModel {
            stop_us: 1500.0,
            deadband_us: 5.0,
            max_rpm: 50.0,
            band_us: 100.0,
            tau_s: 0.1,
        }
    }
}

impl ServoModel {
    /// Steady-state speed for a pulse, RPM (positive = counter-clockwise seen from the shaft).
    pub fn rpm(&self, pulse_us: f64) -> f64 {
        let dev = pulse_us - self.stop_us;
        let mag = dev.abs() - self.deadband_us;
        if mag <= 0.0 {
            return 0.0;
        }
        dev.signum() * self.max_rpm * (1.2 * mag / self.band_us).tanh()
    }
}

/// Kinematic state of the robot body (axle midpoint) in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct BodyState {
    /// time, s
    pub t_s: f64,
    /// pose of the axle midpoint, world frame
    pub pose: Pose2,
    /// forward speed, m/s
    pub v_mps: f64,
    /// lateral (left) speed, m/s
    pub v_lat_mps: f64,
    /// yaw rate, rad/s (CCW)
    pub omega_rps: f64,
}

impl BodyState {
    /// Velocity of the axle midpoint in the world frame.
    pub fn velocity_world(&self) -> [f64; 2] {
        let (s, c) = self.pose.yaw_rad.sin_cos();
        [
            c * self.v_mps - s * self.v_lat_mps,
            s * self.v_mps + c * self.v_lat_mps,
        ]
    }

    /// The radar antenna's pose and velocity for this body state.
    pub fn radar_state(&self, geom: &RobotGeometry) -> RadarState {
        let mount = Pose2 {
            x_m: geom.radar_forward_m,
            y_m: geom.radar_left_m,
            yaw_rad: geom.radar_yaw_deg.to_radians(),
        };
        let pose = self.pose.compose(&mount);
        let v = self.velocity_world();
        let r = [pose.x_m - self.pose.x_m, pose.y_m - self.pose.y_m];
        RadarState {
            pose,
            velocity_mps: [v[0] - self.omega_rps * r[1], v[1] + self.omega_rps * r[0]],
            height_m: geom.radar_height_m,
            t_s: self.t_s,
        }
    }
}

/// Differential drive driven by servo pulses.
#[derive(Debug, Clone)]
pub struct DiffDrive {
    /// geometry
    pub geometry: RobotGeometry,
    /// left servo
    pub left: ServoModel,
    /// right servo
    pub right: ServoModel,
    /// relative speed noise per step (1σ)
    pub wheel_noise: f64,
    /// parasitic lateral velocity per yaw rate, m/(rad)
    pub lateral_per_omega_m: f64,
    state: BodyState,
    wheel_mps: [f64; 2],
    gain: [f64; 2],
    rng: ChaCha8Rng,
}

impl DiffDrive {
    /// A robot at `start` (world frame), at rest.
    pub fn new(geometry: RobotGeometry, start: Pose2, seed: u64) -> DiffDrive {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xD1FF_D21E);
        let g0: f64 = rng.sample(StandardNormal);
        let g1: f64 = rng.sample(StandardNormal);
        DiffDrive {
            geometry,
            left: ServoModel {
                stop_us: 1500.0 + rng.random_range(-3.0..3.0),
                ..ServoModel::default()
            },
            right: ServoModel {
                stop_us: 1500.0 + rng.random_range(-3.0..3.0),
                ..ServoModel::default()
            },
            wheel_noise: 0.02,
            lateral_per_omega_m: 0.01,
            state: BodyState {
                pose: start,
                ..BodyState::default()
            },
            wheel_mps: [0.0, 0.0],
            gain: [1.0 + 0.01 * g0, 1.0 + 0.01 * g1],
            rng,
        }
    }

    /// Current state.
    pub fn state(&self) -> BodyState {
        self.state
    }

    /// Advance by `dt_s` with the given pulses (None: no pulse, the servo stops).
    pub fn step(&mut self, dt_s: f64, left_us: Option<u16>, right_us: Option<u16>) -> BodyState {
        let circ = 2.0 * std::f64::consts::PI * self.geometry.wheel_radius_m;
        let target = [
            left_us.map(|p| self.left.rpm(f64::from(p))).unwrap_or(0.0) / 60.0 * circ,
            -right_us.map(|p| self.right.rpm(f64::from(p))).unwrap_or(0.0) / 60.0 * circ,
        ];
        for (k, servo) in [self.left, self.right].iter().enumerate() {
            let a = (dt_s / servo.tau_s.max(1e-3)).min(1.0);
            self.wheel_mps[k] += a * (target[k] - self.wheel_mps[k]);
        }
        let n0: f64 = self.rng.sample(StandardNormal);
        let n1: f64 = self.rng.sample(StandardNormal);
        let wl = self.wheel_mps[0] * self.gain[0] * (1.0 + self.wheel_noise * n0);
        let wr = self.wheel_mps[1] * self.gain[1] * (1.0 + self.wheel_noise * n1);
        let v = 0.5 * (wl + wr);
        let omega = (wr - wl) / self.geometry.track_m.max(1e-3);
        let v_lat = self.lateral_per_omega_m * omega;
        integrate(&mut self.state, dt_s, v, v_lat, omega);
        self.state
    }
}

fn integrate(s: &mut BodyState, dt: f64, v: f64, v_lat: f64, omega: f64) {
    let mid = s.pose.yaw_rad + 0.5 * omega * dt;
    let (sn, c) = mid.sin_cos();
    s.pose.x_m += (c * v - sn * v_lat) * dt;
    s.pose.y_m += (sn * v + c * v_lat) * dt;
    s.pose.yaw_rad = wrap_angle(s.pose.yaw_rad + omega * dt);
    s.t_s += dt;
    s.v_mps = v;
    s.v_lat_mps = v_lat;
    s.omega_rps = omega;
}

/// Scripted-trajectory options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptOptions {
    /// integration step, s
    pub dt_s: f64,
    /// linear acceleration limit, m/s²
    pub accel_mps2: f64,
    /// angular acceleration limit, rad/s²
    pub alpha_rps2: f64,
    /// parasitic lateral velocity per yaw rate, m/rad
    pub lateral_per_omega_m: f64,
}

impl Default for ScriptOptions {
    fn default() -> Self {
        ScriptOptions {
            dt_s: 0.01,
            accel_mps2: 0.5,
            alpha_rps2: 3.0,
            lateral_per_omega_m: 0.01,
        }
    }
}

/// The body trajectory a plan produces, ideal kinematics with acceleration limits (plus the parasitic
/// lateral slide in turns), sampled every `dt_s`, starting at `start` (world frame) at t = 0.
pub fn scripted_trajectory(
    plan: &[PlanStep],
    geom: &RobotGeometry,
    start: Pose2,
    opt: &ScriptOptions,
) -> Vec<BodyState> {
    let dt = opt.dt_s.max(1e-4);
    let mut s = BodyState {
        pose: start,
        ..BodyState::default()
    };
    let mut out = vec![s];
    for step in plan {
        match *step {
            PlanStep::Pause { duration_s } => {
                let n = (duration_s / dt).round() as usize;
                for _ in 0..n {
                    integrate(&mut s, dt, 0.0, 0.0, 0.0);
                    out.push(s);
                }
            }
            PlanStep::Straight {
                distance_m,
                duration_s,
                speed_mps,
            } => {
                let dist = distance_m
                    .map(f64::abs)
                    .unwrap_or_else(|| duration_s.unwrap_or(0.0).abs() * speed_mps.abs());
                let vmax = speed_mps.abs();
                let sign = speed_mps.signum();
                let mut travelled = 0.0;
                let mut v = 0.0f64;
                let mut guard = 0usize;
                while travelled < dist - 1e-9 && guard < 10_000_000 {
                    guard += 1;
                    let remaining = dist - travelled;
                    let v_stop = (2.0 * opt.accel_mps2 * remaining).sqrt();
                    let target = vmax.min(v_stop).max(0.005);
                    v = if v < target {
                        (v + opt.accel_mps2 * dt).min(target)
                    } else {
                        target
                    };
                    let ds = (v * dt).min(remaining);
                    travelled += ds;
                    integrate(&mut s, dt, sign * ds / dt, 0.0, 0.0);
                    out.push(s);
                }
                s.v_mps = 0.0;
            }
            PlanStep::Turn { angle_deg, speed_mps } => {
                let total = angle_deg.to_radians().abs();
                let sign = angle_deg.signum();
                let wmax = 2.0 * speed_mps / geom.track_m.max(1e-3);
                let mut turned = 0.0;
                let mut w = 0.0f64;
                let mut guard = 0usize;
                while turned < total - 1e-9 && guard < 10_000_000 {
                    guard += 1;
                    let remaining = total - turned;
                    let w_stop = (2.0 * opt.alpha_rps2 * remaining).sqrt();
                    let target = wmax.min(w_stop).max(0.01);
                    w = if w < target {
                        (w + opt.alpha_rps2 * dt).min(target)
                    } else {
                        target
                    };
                    let da = (w * dt).min(remaining);
                    turned += da;
                    let omega = sign * da / dt;
                    integrate(&mut s, dt, 0.0, opt.lateral_per_omega_m * omega, omega);
                    out.push(s);
                }
                s.omega_rps = 0.0;
            }
        }
    }
    if let Some(last) = out.last_mut() {
        last.v_mps = 0.0;
        last.v_lat_mps = 0.0;
        last.omega_rps = 0.0;
    }
    out
}

/// Linear interpolation of a time-ordered trajectory at `t_s` (clamped to its ends).
pub fn interpolate(traj: &[BodyState], t_s: f64) -> BodyState {
    let Some(first) = traj.first() else {
        return BodyState::default();
    };
    if t_s <= first.t_s {
        return *first;
    }
    let i = traj.partition_point(|s| s.t_s <= t_s);
    let (Some(a), Some(b)) = (traj.get(i.wrapping_sub(1)), traj.get(i)) else {
        return traj.last().copied().unwrap_or_default();
    };
    let f = if b.t_s > a.t_s {
        (t_s - a.t_s) / (b.t_s - a.t_s)
    } else {
        0.0
    };
    BodyState {
        t_s,
        pose: Pose2 {
            x_m: a.pose.x_m + f * (b.pose.x_m - a.pose.x_m),
            y_m: a.pose.y_m + f * (b.pose.y_m - a.pose.y_m),
            yaw_rad: wrap_angle(a.pose.yaw_rad + f * wrap_angle(b.pose.yaw_rad - a.pose.yaw_rad)),
        },
        v_mps: b.v_mps,
        v_lat_mps: b.v_lat_mps,
        omega_rps: b.omega_rps,
    }
}

/// IMU truth errors on top of the true yaw: the chip's heading drifts slowly (gyro bias left after
/// fusion in IMU mode) and wanders; its constant offset (magnetic reference) and white noise are the
/// bno055 emulator's own (`EmulatorConfig::yaw_offset_rad`, `Noise`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImuErrors {
    /// Constant heading drift, rad/s (default 0.5°/min, typical for BNO055 IMU fusion indoors).
    pub drift_rps: f64,
    /// Random-walk of the heading, rad/√s.
    pub random_walk_rad_per_sqrt_s: f64,
    /// Offset between the chip's heading and the robot's (given to the emulator), rad.
    pub yaw_offset_rad: f64,
    /// Gyro scale error: the fused heading turns `(1 + this)` times the true rotation (0.01 = 1 %).
    pub gyro_scale_error: f64,
    /// Bias instability: the heading drift rate itself random-walks, rad/s per √s.
    pub drift_walk_rps_per_sqrt_s: f64,
    /// White noise on each reported heading (1 σ), rad (the emulator's `Noise::angle_rad`).
    pub heading_noise_rad: f64,
    /// White noise on each reported yaw rate (1 σ), rad/s (the emulator's `Noise::gyro_rps`).
    pub gyro_noise_rps: f64,
}

impl Default for ImuErrors {
    fn default() -> Self {
        ImuErrors {
            drift_rps: (0.5f64 / 60.0).to_radians(),
            random_walk_rad_per_sqrt_s: 0.0005,
            yaw_offset_rad: 0.7,
            gyro_scale_error: 0.0,
            drift_walk_rps_per_sqrt_s: 0.0,
            heading_noise_rad: bno055::emulator::Noise::default().angle_rad,
            gyro_noise_rps: bno055::emulator::Noise::default().gyro_rps,
        }
    }
}

/// The heading the IMU's fusion "believes" (true yaw + drift + random walk), for the emulator's truth.
#[derive(Debug, Clone)]
pub struct ImuTruth {
    errors: ImuErrors,
    walk_rad: f64,
    /// heading accumulated by the drifting part of the bias and the scale error, rad
    extra_rad: f64,
    /// the random-walking part of the drift rate, rad/s
    drift_walk_rps: f64,
    last_t_s: f64,
    rng: ChaCha8Rng,
}

impl ImuTruth {
    /// Seeded.
    pub fn new(errors: ImuErrors, seed: u64) -> ImuTruth {
        ImuTruth {
            errors,
            walk_rad: 0.0,
            extra_rad: 0.0,
            drift_walk_rps: 0.0,
            last_t_s: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x14D_0055),
        }
    }

    /// The error model.
    pub fn errors(&self) -> ImuErrors {
        self.errors
    }

    /// Yaw (rad, CCW) and yaw rate (rad/s) to feed the emulator at `t_s` (call with increasing times).
    pub fn at(&mut self, body: &BodyState) -> (f64, f64) {
        let dt = (body.t_s - self.last_t_s).max(0.0);
        self.last_t_s = body.t_s;
        let n: f64 = self.rng.sample(StandardNormal);
        self.walk_rad += self.errors.random_walk_rad_per_sqrt_s * dt.sqrt() * n;
        if self.errors.drift_walk_rps_per_sqrt_s > 0.0 {
            let nb: f64 = self.rng.sample(StandardNormal);
            self.drift_walk_rps += self.errors.drift_walk_rps_per_sqrt_s * dt.sqrt() * nb;
        }
        let scale_rps = self.errors.gyro_scale_error * body.omega_rps;
        self.extra_rad += (self.drift_walk_rps + scale_rps) * dt;
        let yaw =
            wrap_angle(body.pose.yaw_rad + self.errors.drift_rps * body.t_s + self.walk_rad + self.extra_rad);
        (
            yaw,
            body.omega_rps + self.errors.drift_rps + self.drift_walk_rps + scale_rps,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servo_curve_has_deadband_and_saturates() {
        let s = ServoModel::default();
        assert_eq!(s.rpm(1503.0), 0.0);
        assert!(s.rpm(1600.0) > 35.0 && s.rpm(1600.0) < 45.0);
        assert!(s.rpm(1700.0) > 48.0 && s.rpm(1700.0) <= 50.0);
        assert!(s.rpm(1400.0) < -35.0);
    }

    #[test]
    fn forward_pulses_drive_forward_and_opposite_pulses_turn() {
        let geom = RobotGeometry::default();
        let mut d = DiffDrive::new(geom, Pose2::default(), 1);
        for _ in 0..200 {
            d.step(0.01, Some(1700), Some(1300));
        }
        let s = d.state();
        assert!(s.pose.x_m > 0.2 && s.pose.y_m.abs() < 0.1, "{s:?}");
        let mut d = DiffDrive::new(geom, Pose2::default(), 1);
        for _ in 0..50 {
            d.step(0.01, Some(1300), Some(1300));
        }
        assert!(
            d.state().omega_rps > 0.5,
            "both 1.3 ms rotates left (CCW): {:?}",
            d.state()
        );
    }

    #[test]
    fn scripted_plan_reaches_distance_and_angle() {
        let plan = [
            PlanStep::Straight {
                distance_m: Some(2.0),
                duration_s: None,
                speed_mps: 0.157,
            },
            PlanStep::Turn {
                angle_deg: 90.0,
                speed_mps: 0.05,
            },
            PlanStep::Pause { duration_s: 1.0 },
        ];
        let t = scripted_trajectory(
            &plan,
            &RobotGeometry::default(),
            Pose2::default(),
            &ScriptOptions::default(),
        );
        let last = t.last().unwrap();
        assert!((last.pose.x_m - 2.0).abs() < 0.03, "{last:?}");
        assert!((last.pose.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
        assert!(
            last.pose.y_m.abs() > 0.001,
            "the parasitic slide moves the robot sideways in the turn"
        );
        assert!(t.windows(2).all(|w| w[1].t_s > w[0].t_s));
    }

    #[test]
    fn radar_velocity_includes_lever_arm() {
        let b = BodyState {
            omega_rps: 1.0,
            ..BodyState::default()
        };
        let r = b.radar_state(&RobotGeometry::default());
        assert!((r.velocity_mps[1] - 0.10).abs() < 1e-9, "{r:?}");
    }
}
