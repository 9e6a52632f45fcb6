//! Pose estimation for radarmap: radar Doppler ego-velocity and a 2D extended Kalman filter.
//!
//! The robot has no wheel encoders. Its motion comes from two sources:
//!
//! 1. **Radar ego-velocity** ([`EgoVelocityEstimator`], [`estimate_ego_velocity`]): every static detection at
//!    unit direction `u` has Doppler `v_d = -u·v`, so one frame's detections give the radar's 2D velocity over
//!    ground by RANSAC + least squares (near points, mostly floor clutter, weighted down), with a covariance,
//!    and flag the moving ones ([`PointClass::Moving`]: do not map them). The 2019 thesis's method (mean
//!    -Doppler near boresight) is kept as [`EgoVelocityMethod::Thesis`].
//! 2. **IMU** heading and yaw rate, fused with the body velocity in [`Ekf`] (state x, y, yaw, forward and
//!    lateral velocity, yaw rate, gyro bias, the IMU heading's drift; prediction at the IMU rate; chi-square
//!    gating; Joseph-form updates; a differential drive's "no sideways slip" prior fused with each body
//!    velocity; out-of-order measurements within a short window applied in time order, older ones refused or,
//!    as robot_localization does, applied correct-only).
//! 3. **Map pose** ([`Ekf::update_pose`]): an `[x, y, yaw]` with its covariance, e.g. from matching a radar
//!    scan against the map built so far (`ogm::OccupancyGrid::match_scan`); it keeps the odometry's drift from
//!    growing where the radar sees the same landmarks for metres.
//! 4. **Angle calibration** ([`AzimuthCalibrator`]): the radar's angle error (a mount turned by hand, an
//!    array's uncalibrated channel phases, which shift every reported `sin(azimuth)`) estimated online from
//!    the Doppler of static points while the robot drives, by the no-slip constraint, comparing the two sides
//!    of the boresight at the same reported angle; the caller turns every detection by
//!    [`AzimuthCalibrator::correct`] before anything reads it. Its [`AzimuthCalibrationState`] is what a
//!    caller saves between runs ([`AzimuthCalibrator::state`], [`AzimuthCalibrator::start_from`]): the
//!    board's error does not change, and a run's first seconds read the scene against the Doppler grid as
//!    much as the board. [`BoresightEstimator`], the older estimate of
//!    one mount yaw from the direction of the fitted velocity, is kept (off by default).
//!
//! The crate is pure and deterministic: no clocks, no I/O, no global RNG. RANSAC draws from a SplitMix64
//! seeded by the caller (the daemon passes the radar frame number), so live and replayed runs agree bit for bit.
//!
//! # Frames and conventions
//!
//! * **TI sensor frame** — how the AWR1843 reports detections ([`RadarPoint`]): x right of the boresight,
//!   y along the boresight, z up; azimuth θ = atan2(x, y), positive to the right; positive Doppler = moving
//!   away.
//! * **Radar frame** — the same axes renamed to REP 103: `x_radar = y_ti` (boresight), `y_radar = -x_ti`
//!   (left), `z_radar = z_ti`. [`EgoVelocity::velocity_radar_mps`] is the radar's velocity over ground in it.
//! * **Body frame** — REP 103: x forward, y left, z up, origin at the rotation centre. The radar sits at
//!   [`Mount`] `{ x_m, y_m, yaw_rad }` (yaw of the boresight from body x, counter-clockwise positive). A TI point
//!   maps to the body as `p_body = (x_m, y_m, 0) + Rz(yaw_rad)·(y_ti, -x_ti, z_ti)`, so with yaw 0 the boresight
//!   is body x and TI x (right) is body -y ([`Mount::ti_to_body_m`]).
//! * **Map frame** — the robot's pose at start: origin at the start position, x along the start heading,
//!   whatever absolute yaw the IMU reports then. The first [`Ekf::update_yaw`] stores the offset between the
//!   IMU's yaw and the map yaw; all later yaws are fused relative to it.
//! * Body velocity from radar velocity, with the lever arm: `v_body = Rz(yaw_rad)·v_radar - ω × (x_m, y_m)`
//!   ([`radar_to_body_velocity`]).
//! * Stamps are `u64` nanoseconds on the caller's clock; angles are radians wrapped to (-π, π].
//!
//! # Example
//!
//! ```
//! use ekf::{Ekf, EkfConfig, EgoVelocityConfig, EgoVelocityEstimator, Mount, RadarPoint};
//!
//! // A radar frame: static walls seen while driving forward at 0.3 m/s (Doppler = -0.3·cos θ).
//! let points: Vec<RadarPoint> = (0..20)
//!     .map(|i| {
//!         let az = -0.8 + 0.08 * i as f32;
//!         RadarPoint { x_m: 2.0 * az.sin(), y_m: 2.0 * az.cos(), z_m: 0.0, doppler_mps: -0.3 * az.cos(), snr_db: 15.0 }
//!     })
//!     .collect();
//! let mut ego = EgoVelocityEstimator::new(EgoVelocityConfig::default()).unwrap();
//! let v = ego.estimate(&points, 7).unwrap();
//! assert!((v.velocity_radar_mps[0] - 0.3).abs() < 1e-6);
//!
//! let mount = Mount { x_m: 0.1, y_m: 0.0, yaw_rad: 0.0 };
//! let body = v.to_body(0.0, &mount);
//! let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
//! ekf.update_yaw(0, 1.2, 1e-4).unwrap(); // the first yaw defines map x
//! for k in 1..=10u64 {
//!     let t = k * 10_000_000; // 100 Hz IMU
//!     ekf.predict_to(t);
//!     ekf.update_yaw_rate(t, 0.0, 1e-4).unwrap();
//!     ekf.update_yaw(t, 1.2, 1e-4).unwrap();
//! }
//! ekf.update_body_velocity(100_000_000, body.velocity_mps, body.covariance_m2ps2).unwrap();
//! assert!(ekf.pose().yaw_rad.abs() < 1e-9);
//! assert!((ekf.state().v_forward_mps - 0.3).abs() < 0.05);
//! ```

mod azimuth;
mod boresight;
mod ego;
mod filter;
mod frames;
mod rng;

pub use azimuth::{
    AzimuthCalibrationConfig, AzimuthCalibrationError, AzimuthCalibrationState, AzimuthCalibrator,
    AzimuthOutcome, AzimuthStats, MAX_AZIMUTH_DEGREE,
};
pub use boresight::{
    BoresightConfig, BoresightError, BoresightEstimator, BoresightOutcome, BoresightStats, side_counts,
};
pub use ego::{
    EgoVelocity, EgoVelocityConfig, EgoVelocityError, EgoVelocityEstimator, EgoVelocityMethod, PointClass,
    THESIS_LATERAL_VARIANCE_M2PS2, estimate_ego_velocity,
};
pub use filter::{
    Ekf, EkfConfig, EkfError, EkfState, EkfStats, IBG, IDR, IVF, IVL, IWZ, IX, IY, IYAW, IYD, STATE_DIM,
    SourceStats, UpdateOutcome,
};
pub use frames::{BodyVelocity, Mount, Pose2, RadarPoint, radar_to_body_velocity, wrap_angle_rad};
