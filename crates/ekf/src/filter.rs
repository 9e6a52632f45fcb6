//! The 2D pose filter: an extended Kalman filter over pose, body velocity, yaw rate and gyro bias.
//!
//! State (map frame for the pose, body frame for the velocities), index order of [`Ekf::state_vector`]:
//!
//! | i | name | unit |
//! |---|---|---|
//! | 0 | x | m |
//! | 1 | y | m |
//! | 2 | yaw, wrapped to (-π, π] | rad |
//! | 3 | v_forward (body x) | m/s |
//! | 4 | v_lateral (body y) | m/s |
//! | 5 | yaw_rate | rad/s |
//! | 6 | gyro_bias (gyro reads yaw_rate + gyro_bias) | rad/s |
//! | 7 | imu_yaw_drift (the IMU's absolute yaw reads map yaw + frame offset + this) | rad |
//! | 8 | imu_yaw_drift_rate (the drift's rate: `drift += rate·dt`) | rad/s |
//!
//! **Motion model**: constant body velocity and yaw rate over a step, integrated exactly along the arc:
//! with ψm = ψ + ω·dt/2 and k = sinc(ω·dt/2), `x += k·(v_f cos ψm - v_l sin ψm)·dt`,
//! `y += k·(v_f sin ψm + v_l cos ψm)·dt`, `ψ += ω·dt`. The covariance step is `P = F P Fᵀ + Q·dt` with a
//! diagonal Q (continuous white noise densities, like robot_localization). Steps longer than
//! `max_predict_step_s` are split.
//!
//! **Updates**: body velocity (2D, from the radar), absolute yaw (the first one defines the map frame, see
//! [`Ekf::update_yaw`]; later ones measure yaw + imu_yaw_drift), gyro yaw rate (measures yaw_rate +
//! gyro_bias), map pose (measures x, y, yaw), map yaw (the walls' heading: measures yaw).
//!
//! **The IMU's heading drifts** (a BNO055's fused heading moves by up to 2°/min indoors, and its gyro's scale
//! error adds up to 1 % of every turn), and fused at 100 Hz as white noise it outweighs everything else that
//! knows the heading. The drift state is a random walk (`imu_yaw_drift_noise_rad2ps`): over a second the
//! IMU's heading still carries the yaw (turns in place, where nothing else sees it), over a minute the map-pose
//! updates (the scan match) take the drift out. A turn adds to it (`imu_yaw_drift_per_turn_rad2prad`, per
//! radian turned): a gyro's scale error moves the IMU's heading by a fraction of every turn at once. That
//! variance is held until the turn ends (`imu_turn_end_rate_rps`) and then given to the yaw and the drift,
//! anti-correlated, so the first map pose after the turn takes the scale error out. The drift also has a
//! rate (state 8: a BNO055's heading drifts steadily for minutes), learnt from the walls' heading alone
//! ([`Ekf::update_map_yaw`]); every other update leaves it where it is. With all the drift's noises and
//! initial variances at 0 both states stay 0 and the filter is the 7-state one, bit for bit.
//!
//! Each update is gated on its Mahalanobis
//! distance against a chi-square threshold (on by default; rejections are counted); a source rejected without a
//! break for `gate_lockout_s` is force-accepted once, with the covariance of the states it measures inflated
//! until its innovation sits on the gate, so a filter that has drifted cannot lock itself out.
//! The covariance update is the Joseph form followed by symmetrisation, which keeps P symmetric positive
//! semi-definite for any gain.
//!
//! **Out-of-order measurements** (buffer and re-run): every call is kept in a short history together with the
//! state before it. A measurement stamped earlier than the filter time but within `out_of_order_window_ns` is
//! inserted at its place, the state is restored to just before it and every later call is re-run, so the result
//! equals what in-order arrival would have given. Older ones are refused ([`EkfError::TooOld`]). A
//! `predict_to` earlier than the filter time is a no-op (counted). The filter never reads a clock; the same call
//! sequence gives the same state bit for bit.

use std::collections::VecDeque;

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::frames::{Pose2, wrap_angle_rad};

/// Number of states.
pub const STATE_DIM: usize = 9;
/// Index of x in the state vector.
pub const IX: usize = 0;
/// Index of y.
pub const IY: usize = 1;
/// Index of yaw.
pub const IYAW: usize = 2;
/// Index of the forward velocity.
pub const IVF: usize = 3;
/// Index of the lateral velocity.
pub const IVL: usize = 4;
/// Index of the yaw rate.
pub const IWZ: usize = 5;
/// Index of the gyro bias.
pub const IBG: usize = 6;
/// Index of the IMU heading's drift.
pub const IYD: usize = 7;
/// Index of the IMU heading drift's rate.
pub const IDR: usize = 8;

type VecS = SVector<f64, STATE_DIM>;
type MatS = SMatrix<f64, STATE_DIM, STATE_DIM>;

/// All parameters of the filter. Units are in the names; variances of densities are per second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfConfig {
    /// Process noise density on x and y (unmodelled slip), m²/s. Default 1e-4.
    pub position_noise_m2ps: f64,
    /// Process noise density on yaw, rad²/s. Default 1e-5.
    pub yaw_noise_rad2ps: f64,
    /// Process noise density on the forward velocity (acceleration noise), (m/s)²/s. Default 0.1.
    pub forward_velocity_noise_m2ps3: f64,
    /// Process noise density on the lateral velocity, (m/s)²/s. Default 0.01 (a differential drive barely
    /// slides sideways).
    pub lateral_velocity_noise_m2ps3: f64,
    /// Process noise density on the yaw rate (angular acceleration noise), (rad/s)²/s. Default 0.5.
    pub yaw_rate_noise_rad2ps3: f64,
    /// Process noise density on the gyro bias (bias random walk), (rad/s)²/s. Default 1e-8. Set it and
    /// `initial_gyro_bias_var_rad2ps2` to 0 to switch the bias state off.
    pub gyro_bias_noise_rad2ps3: f64,
    /// Process noise density on the IMU heading's drift (a random walk), rad²/s. Default 1e-6 (σ 0.45° after
    /// a minute, 1° after five; chosen on the sensor ensemble over 1e-5 and 1e-4, crates/daemon/NOTES.md).
    /// 0, with `initial_imu_yaw_drift_var_rad2` and `imu_yaw_drift_per_turn_rad2prad` 0, switches the drift
    /// state off: the IMU's heading is then taken as drift-free (the thesis preset).
    pub imu_yaw_drift_noise_rad2ps: f64,
    /// More process noise on the IMU heading's drift for every radian the robot turns, rad²/rad: a gyro's
    /// scale error (up to 1 % on a BNO055) moves the IMU's heading by that fraction of each turn, 0.9° in a
    /// turn of 90°, far more than the drift's random walk allows in the seconds a turn takes; with this the
    /// filter may put it in the drift, where the scan match and the walls take it out. Default 2e-4 (σ 1.0°
    /// more after a 90° turn, given when the turn ends, `imu_turn_end_rate_rps`; on the simulator's
    /// sensor-model ensemble it raised the mean and the worst models over 3e-5, 1e-4 and 4e-4; given at
    /// every step of the turn instead, 3e-5 was best and 1e-4 doubled the metal box's ghosts;
    /// crates/daemon/NOTES.md).
    /// 0: the drift's random walk alone (the thesis preset).
    pub imu_yaw_drift_per_turn_rad2prad: f64,
    /// The yaw rate under which a turn has ended, rad/s: the turn's variance (`imu_yaw_drift_per_turn_rad2prad`)
    /// is summed while the estimated yaw rate is at or over it and given when it falls under it, to the yaw
    /// and the drift together, anti-correlated (the IMU's heading, yaw + drift, is as good as it was; how it
    /// splits into the two is not, and the next map pose tells them apart). Under the end rate (the heading
    /// hold's small corrections on a straight run) it is given at once, the same way. Scan matches taken
    /// while the robot turns in place see the walls sweep past and would move a drift freed during the turn
    /// the wrong way. Default 0.1 (about 6°/s; the thesis robot turns in place at 0.5 rad/s). 0: given at
    /// every step to the drift alone (the filter's process model exactly, as the NEES test draws it).
    pub imu_turn_end_rate_rps: f64,
    /// Initial variance of the IMU heading drift's rate, (rad/s)². A BNO055's fused heading drifts at a
    /// steady rate for minutes (its gyro's bias left over after its own calibration, up to 2°/min indoors),
    /// and a random walk alone lets the drift lag that rate all the way down a long corridor. The rate is
    /// learnt from the walls' heading only ([`Ekf::update_map_yaw`]): it is the one source that knows the
    /// map's yaw apart from the heading the map was drawn with; the scan match, which matches against a map
    /// drawn with the drifting heading, would teach it its own error back. Every other update leaves the
    /// rate where it is and keeps the covariance right (its gain row is zero; the Joseph form holds for any
    /// gain). Default 1e-7 (σ 1.1°/min; on the simulator's sensor-model ensemble the one setting that raised
    /// both the mean and the worst models from nothing and from a saved calibration; 3.4e-7, σ 2°/min, had
    /// the higher mean but lost the worst models from a saved calibration and raised the box's ghosts to
    /// 4.8 %, crates/daemon/NOTES.md). 0, with
    /// `imu_yaw_drift_rate_noise_rad2ps3` 0, switches the rate off (the thesis preset).
    pub initial_imu_yaw_drift_rate_var_rad2ps2: f64,
    /// Process noise density on the IMU heading drift's rate (a random walk), (rad/s)²/s. Default 1e-11
    /// (σ 0.1°/min more after 100 s: the bias a BNO055 leaves moves with its temperature, slowly).
    pub imu_yaw_drift_rate_noise_rad2ps3: f64,
    /// The drift's rate drives the drift only from the first walls' heading fused on. Before it the rate
    /// cannot be learnt (nothing else may teach it), and all its prior would do is loosen the IMU's
    /// heading by σ·t: in a run whose walls never give a fix that freedom went to the scan match, which
    /// turned the heading (hallway_people's worst sensor model lost 0.055 of F1 with the rate live from the
    /// start). Default true; false: live from the start (the filter's process model exactly, as the NEES
    /// test draws it).
    pub imu_drift_rate_waits_for_walls: bool,
    /// Initial variance of x and y, m². Default 1e-6 (the map origin is the start position by definition).
    pub initial_position_var_m2: f64,
    /// Initial variance of yaw, rad². Default 1e-4 (replaced by the first absolute yaw's variance).
    pub initial_yaw_var_rad2: f64,
    /// Initial variance of both velocities, (m/s)². Default 0.25 (σ 0.5 m/s: the robot may already be moving,
    /// and a tight prior would gate out its first radar velocities).
    pub initial_velocity_var_m2ps2: f64,
    /// Initial variance of the yaw rate, (rad/s)². Default 1.0 (σ 1 rad/s, for the same reason).
    pub initial_yaw_rate_var_rad2ps2: f64,
    /// Initial variance of the gyro bias, (rad/s)². Default 1e-4 (σ 0.01 rad/s ≈ 0.6 °/s).
    pub initial_gyro_bias_var_rad2ps2: f64,
    /// Initial variance of the IMU heading's drift, rad². Default 0 (the first yaws define the map frame, so
    /// the drift is zero there).
    pub initial_imu_yaw_drift_var_rad2: f64,
    /// Mahalanobis (chi-square) gating of every update. Default true.
    pub gating: bool,
    /// Chi-square gate (2 DOF) of body-velocity updates. Default 13.82 (99.9 %).
    pub body_velocity_gate_chi2: f64,
    /// Chi-square gate (1 DOF) of yaw updates. Default 10.83 (99.9 %).
    pub yaw_gate_chi2: f64,
    /// Chi-square gate (1 DOF) of yaw-rate updates. Default 10.83 (99.9 %).
    pub yaw_rate_gate_chi2: f64,
    /// Chi-square gate (3 DOF) of map-pose updates. Default 16.27 (99.9 %).
    pub pose_gate_chi2: f64,
    /// Chi-square gate (1 DOF) of map-yaw updates. Default 10.83 (99.9 %).
    pub map_yaw_gate_chi2: f64,
    /// A source gated out without a break for this long is force-accepted once, seconds; 0 never forces.
    /// Default 1.0.
    pub gate_lockout_s: f64,
    /// Measurements up to this much older than the filter time are applied in time order by re-running the
    /// history, nanoseconds; 0 refuses every late measurement. Default 200 000 000 (200 ms: a radar frame's
    /// processing and UART transfer latency plus margin).
    pub out_of_order_window_ns: u64,
    /// What happens to a measurement older than `out_of_order_window_ns`: refused ([`EkfError::TooOld`],
    /// default false) or, with true, applied at the filter time without a prediction ("correct-only", what
    /// robot_localization does without `smooth_lagged_data`, so the thesis preset behaves as the thesis did).
    pub late_correct_only: bool,
    /// A differential drive does not slide sideways: each body-velocity update also fuses "lateral velocity =
    /// 0" with this standard deviation, m/s (0 = off). Default 0.01 (wheel scrub in turns). The thesis fused no
    /// such prior (0).
    pub nonholonomic_lateral_sigma_mps: f64,
    /// Most calls kept in the re-run history (bounds memory and the cost of one re-run). Default 512
    /// (200 ms at 100 Hz IMU with predict + yaw + yaw rate plus 15 Hz radar is about 65).
    pub history_capacity: usize,
    /// Measurement variances below this are raised to it (robot_localization uses 1e-9). Default 1e-9.
    pub min_variance: f64,
    /// Longest single prediction step, seconds; longer gaps are split into equal steps. Default 0.02.
    pub max_predict_step_s: f64,
    /// A gap between inputs longer than this, seconds, is dead-reckoned for this long only: nothing is known
    /// of the motion after that (a daemon restarted, sensors that stalled, two recorded runs replayed back
    /// to back), so for the rest of the gap the pose is held, the velocities and the yaw rate return to zero
    /// with their initial variances, and the pose's variance grows by the process noise. Integrating the
    /// whole gap instead turns a stale yaw rate of 0.02 °/s into a full turn over two hours. 0 = always
    /// integrate. Default 2.0.
    pub max_motion_gap_s: f64,
    /// The map frame's yaw offset (IMU yaw − map yaw) is the circular mean of `yaw − state yaw` (less what
    /// map-pose updates moved the state's yaw by meanwhile) over the absolute yaws of this long from the
    /// first one, seconds; they are not fused (the gyro carries the yaw meanwhile), and the first yaw after
    /// the window closes it. 0 takes the first yaw alone. Default 0.5: one sample leaves its noise (σ 0.2°
    /// on a BNO055) as a permanent heading error of the whole map, 24 mm per 7 m of corridor at 1σ; the
    /// mean of 50 leaves a seventh of it.
    pub yaw_frame_window_s: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            position_noise_m2ps: 1e-4,
            yaw_noise_rad2ps: 1e-5,
            forward_velocity_noise_m2ps3: 0.1,
            lateral_velocity_noise_m2ps3: 0.01,
            yaw_rate_noise_rad2ps3: 0.5,
            gyro_bias_noise_rad2ps3: 1e-8,
            imu_yaw_drift_noise_rad2ps: 1e-6,
            imu_yaw_drift_per_turn_rad2prad: 2e-4,
            imu_turn_end_rate_rps: 0.1,
            initial_imu_yaw_drift_rate_var_rad2ps2: 1e-7,
            imu_yaw_drift_rate_noise_rad2ps3: 1e-11,
            imu_drift_rate_waits_for_walls: true,
            initial_position_var_m2: 1e-6,
            initial_yaw_var_rad2: 1e-4,
            initial_velocity_var_m2ps2: 0.25,
            initial_yaw_rate_var_rad2ps2: 1.0,
            initial_gyro_bias_var_rad2ps2: 1e-4,
            initial_imu_yaw_drift_var_rad2: 0.0,
            gating: true,
            body_velocity_gate_chi2: 13.82,
            yaw_gate_chi2: 10.83,
            yaw_rate_gate_chi2: 10.83,
            pose_gate_chi2: 16.27,
            map_yaw_gate_chi2: 10.83,
            gate_lockout_s: 1.0,
            out_of_order_window_ns: 200_000_000,
            late_correct_only: false,
            nonholonomic_lateral_sigma_mps: 0.01,
            history_capacity: 512,
            min_variance: 1e-9,
            max_predict_step_s: 0.02,
            max_motion_gap_s: 2.0,
            yaw_frame_window_s: 0.5,
        }
    }
}

impl EkfConfig {
    /// robot_localization's `ekf_localization_node` in `two_d_mode` with its default parameters, as the thesis
    /// ran it (spec mapping.md §3, §6): process noise diag x 0.05, y 0.05, yaw 0.06, vx 0.025, vy 0.025,
    /// vyaw 0.02 (scaled by dt); initial P 1e-9; no Mahalanobis gating (its thresholds default to off); no lagged
    /// data smoothing (`history_length` 0: late data are applied correct-only, `late_correct_only`); no gyro
    /// bias state; measurement variances floored at 1e-9 (the thesis published its
    /// radar twist with an all-zero covariance, which becomes 1e-9). Differences that remain: robot_localization
    /// runs a constant-acceleration model with acceleration states; the thesis fused no acceleration, so its
    /// accelerations stayed near zero and the constant-velocity model here is the same to first order.
    pub fn thesis() -> Self {
        Self {
            position_noise_m2ps: 0.05,
            yaw_noise_rad2ps: 0.06,
            forward_velocity_noise_m2ps3: 0.025,
            lateral_velocity_noise_m2ps3: 0.025,
            yaw_rate_noise_rad2ps3: 0.02,
            gyro_bias_noise_rad2ps3: 0.0,
            imu_yaw_drift_noise_rad2ps: 0.0,
            imu_yaw_drift_per_turn_rad2prad: 0.0,
            imu_turn_end_rate_rps: 0.1,
            initial_imu_yaw_drift_rate_var_rad2ps2: 0.0,
            imu_yaw_drift_rate_noise_rad2ps3: 0.0,
            imu_drift_rate_waits_for_walls: false,
            initial_position_var_m2: 1e-9,
            initial_yaw_var_rad2: 1e-9,
            initial_velocity_var_m2ps2: 1e-9,
            initial_yaw_rate_var_rad2ps2: 1e-9,
            initial_gyro_bias_var_rad2ps2: 0.0,
            initial_imu_yaw_drift_var_rad2: 0.0,
            gating: false,
            body_velocity_gate_chi2: 13.82,
            yaw_gate_chi2: 10.83,
            yaw_rate_gate_chi2: 10.83,
            pose_gate_chi2: 16.27,
            map_yaw_gate_chi2: 10.83,
            gate_lockout_s: 0.0,
            out_of_order_window_ns: 0,
            late_correct_only: true,
            nonholonomic_lateral_sigma_mps: 0.0,
            history_capacity: 512,
            min_variance: 1e-9,
            max_predict_step_s: 0.02,
            max_motion_gap_s: 2.0,
            yaw_frame_window_s: 0.0,
        }
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), EkfError> {
        let non_negative = [
            ("position_noise_m2ps", self.position_noise_m2ps),
            ("yaw_noise_rad2ps", self.yaw_noise_rad2ps),
            ("forward_velocity_noise_m2ps3", self.forward_velocity_noise_m2ps3),
            ("lateral_velocity_noise_m2ps3", self.lateral_velocity_noise_m2ps3),
            ("yaw_rate_noise_rad2ps3", self.yaw_rate_noise_rad2ps3),
            ("gyro_bias_noise_rad2ps3", self.gyro_bias_noise_rad2ps3),
            ("imu_yaw_drift_noise_rad2ps", self.imu_yaw_drift_noise_rad2ps),
            (
                "imu_yaw_drift_per_turn_rad2prad",
                self.imu_yaw_drift_per_turn_rad2prad,
            ),
            (
                "initial_imu_yaw_drift_rate_var_rad2ps2",
                self.initial_imu_yaw_drift_rate_var_rad2ps2,
            ),
            (
                "imu_yaw_drift_rate_noise_rad2ps3",
                self.imu_yaw_drift_rate_noise_rad2ps3,
            ),
            ("initial_position_var_m2", self.initial_position_var_m2),
            ("initial_yaw_var_rad2", self.initial_yaw_var_rad2),
            ("initial_velocity_var_m2ps2", self.initial_velocity_var_m2ps2),
            ("initial_yaw_rate_var_rad2ps2", self.initial_yaw_rate_var_rad2ps2),
            (
                "initial_gyro_bias_var_rad2ps2",
                self.initial_gyro_bias_var_rad2ps2,
            ),
            (
                "initial_imu_yaw_drift_var_rad2",
                self.initial_imu_yaw_drift_var_rad2,
            ),
        ];
        for (field, v) in non_negative.into_iter().chain([
            ("yaw_frame_window_s", self.yaw_frame_window_s),
            ("imu_turn_end_rate_rps", self.imu_turn_end_rate_rps),
        ]) {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EkfError::InvalidConfig {
                    field,
                    reason: "must be finite and >= 0",
                });
            }
        }
        let gates = [
            ("body_velocity_gate_chi2", self.body_velocity_gate_chi2),
            ("yaw_gate_chi2", self.yaw_gate_chi2),
            ("yaw_rate_gate_chi2", self.yaw_rate_gate_chi2),
            ("pose_gate_chi2", self.pose_gate_chi2),
            ("map_yaw_gate_chi2", self.map_yaw_gate_chi2),
        ];
        for (field, v) in gates {
            if !(v.is_finite() && v > 0.0) {
                return Err(EkfError::InvalidConfig {
                    field,
                    reason: "must be finite and > 0",
                });
            }
        }
        if !(self.gate_lockout_s.is_finite() && self.gate_lockout_s >= 0.0) {
            return Err(EkfError::InvalidConfig {
                field: "gate_lockout_s",
                reason: "must be finite and >= 0",
            });
        }
        if !(self.min_variance.is_finite() && self.min_variance > 0.0) {
            return Err(EkfError::InvalidConfig {
                field: "min_variance",
                reason: "must be finite and > 0",
            });
        }
        if !(self.max_motion_gap_s.is_finite() && self.max_motion_gap_s >= 0.0) {
            return Err(EkfError::InvalidConfig {
                field: "max_motion_gap_s",
                reason: "must be finite and >= 0",
            });
        }
        if !(self.max_predict_step_s.is_finite() && self.max_predict_step_s > 0.0) {
            return Err(EkfError::InvalidConfig {
                field: "max_predict_step_s",
                reason: "must be finite and > 0",
            });
        }
        if !(self.nonholonomic_lateral_sigma_mps.is_finite() && self.nonholonomic_lateral_sigma_mps >= 0.0) {
            return Err(EkfError::InvalidConfig {
                field: "nonholonomic_lateral_sigma_mps",
                reason: "must be finite and >= 0",
            });
        }
        if self.history_capacity == 0 {
            return Err(EkfError::InvalidConfig {
                field: "history_capacity",
                reason: "must be >= 1",
            });
        }
        Ok(())
    }

    fn process_noise(&self) -> [f64; STATE_DIM] {
        [
            self.position_noise_m2ps,
            self.position_noise_m2ps,
            self.yaw_noise_rad2ps,
            self.forward_velocity_noise_m2ps3,
            self.lateral_velocity_noise_m2ps3,
            self.yaw_rate_noise_rad2ps3,
            self.gyro_bias_noise_rad2ps3,
            self.imu_yaw_drift_noise_rad2ps,
            self.imu_yaw_drift_rate_noise_rad2ps3,
        ]
    }
}

/// Errors of the filter. A refused measurement leaves the filter unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EkfError {
    /// A configuration field is out of range.
    #[error("ekf config: `{field}` {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: &'static str,
    },
    /// A measurement value or variance is not finite, or a covariance is not symmetric positive definite.
    #[error("ekf {update}: `{field}` is invalid ({reason})")]
    InvalidMeasurement {
        /// The update (`body_velocity`, `yaw`, `yaw_rate`).
        update: &'static str,
        /// The argument.
        field: &'static str,
        /// What is wrong.
        reason: &'static str,
    },
    /// The measurement is older than the out-of-order window allows.
    #[error(
        "ekf {update}: stamp {stamp_ns} ns is {late_ns} ns behind the filter time, window {window_ns} ns"
    )]
    TooOld {
        /// The update.
        update: &'static str,
        /// Its stamp.
        stamp_ns: u64,
        /// How far behind the filter time it is.
        late_ns: u64,
        /// The configured window.
        window_ns: u64,
    },
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// Fused. `mahalanobis_sq` is yᵀS⁻¹y before the update.
    Applied {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis_sq: f64,
    },
    /// Fused although the gate rejected it, because the source had been gated out for `gate_lockout_s`.
    Forced {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis_sq: f64,
    },
    /// Rejected by the chi-square gate.
    Rejected {
        /// Squared Mahalanobis distance of the innovation.
        mahalanobis_sq: f64,
    },
    /// The first absolute yaw after [`EkfConfig::yaw_frame_window_s`]: it fixed the map frame (the offset
    /// is the mean over the window, this one included; see there) and set the yaw variance.
    FrameDefined {
        /// The offset between the IMU's yaw and the map yaw, radians.
        yaw_offset_rad: f64,
    },
    /// An absolute yaw inside the frame window: it went into the offset's mean and was not fused.
    FrameAveraging {
        /// Yaws averaged so far, this one included.
        samples: u32,
    },
}

/// Counters of one measurement source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct SourceStats {
    /// Fused normally.
    pub applied: u64,
    /// Rejected by the gate.
    pub rejected: u64,
    /// Force-accepted after a lockout.
    pub forced: u64,
}

/// Filter counters (for diagnostics and the log). Counters of calls that a re-run repeats count once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct EkfStats {
    /// Prediction calls that moved the filter forward.
    pub predictions: u64,
    /// Body-velocity updates.
    pub body_velocity: SourceStats,
    /// Absolute yaw updates (the frame-defining first one is not counted here).
    pub yaw: SourceStats,
    /// Yaw-rate updates.
    pub yaw_rate: SourceStats,
    /// Map-pose updates (scan matching).
    #[serde(default)]
    pub pose: SourceStats,
    /// Map-yaw updates (the walls' directions).
    #[serde(default)]
    pub map_yaw: SourceStats,
    /// Late measurements applied by re-running the history.
    pub out_of_order: u64,
    /// Measurements refused as older than the window.
    pub too_old: u64,
    /// Measurements older than the window applied correct-only (`late_correct_only`).
    pub late_corrections: u64,
    /// `predict_to` calls earlier than the filter time (ignored).
    pub late_predictions: u64,
    /// Gaps longer than `max_motion_gap_s`, dead-reckoned for that long and bridged without motion after.
    #[serde(default)]
    pub gaps: u64,
}

/// The filter state, named.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EkfState {
    /// Map x, m.
    pub x_m: f64,
    /// Map y, m.
    pub y_m: f64,
    /// Map yaw, rad, wrapped to (-π, π].
    pub yaw_rad: f64,
    /// Body forward velocity, m/s.
    pub v_forward_mps: f64,
    /// Body lateral (left) velocity, m/s.
    pub v_lateral_mps: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub yaw_rate_rps: f64,
    /// Gyro bias, rad/s (gyro reading = yaw rate + bias).
    pub gyro_bias_rps: f64,
    /// The IMU heading's drift since the map frame was defined, rad (IMU yaw = map yaw + offset + this).
    pub imu_yaw_drift_rad: f64,
    /// The IMU heading drift's rate, rad/s.
    pub imu_yaw_drift_rate_rps: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Event {
    Predict,
    BodyVelocity { v_mps: [f64; 2], cov: [[f64; 2]; 2] },
    Yaw { yaw_rad: f64, var: f64 },
    YawRate { rate_rps: f64, var: f64 },
    Pose { pose: [f64; 3], cov: [[f64; 3]; 3] },
    MapYaw { yaw_rad: f64, var: f64 },
}

#[derive(Debug, Clone, Copy, Default)]
struct Counters {
    predictions: u64,
    gaps: u64,
    body_velocity: SourceStats,
    yaw: SourceStats,
    yaw_rate: SourceStats,
    pose: SourceStats,
    map_yaw: SourceStats,
}

/// Everything a re-run must restore.
#[derive(Debug, Clone, Copy)]
struct Snapshot {
    x: VecS,
    p: MatS,
    time_ns: Option<u64>,
    yaw_offset_rad: Option<f64>,
    frame: FrameWindow,
    counters: Counters,
    /// Start of the current run of gate rejections per source (body velocity, yaw, yaw rate).
    reject_since_ns: [Option<u64>; 5],
    /// The drift variance of the turn under way, rad², given to P when the turn ends.
    turn_drift_var_rad2: f64,
}

/// The absolute yaws averaged into the map frame's offset so far, each against the state's yaw without
/// what map-pose updates moved it by before the frame was fixed (a scan match against the map being built
/// says nothing of the IMU's offset).
#[derive(Debug, Clone, Copy, Default)]
struct FrameWindow {
    first_ns: Option<u64>,
    /// The yaw that map-pose updates added to the state before the frame was fixed, rad.
    pose_shift_rad: f64,
    sin_sum: f64,
    cos_sum: f64,
    samples: u32,
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    stamp_ns: u64,
    event: Event,
    before: Snapshot,
}

/// The 2D EKF. See the module docs for the model.
#[derive(Debug, Clone)]
pub struct Ekf {
    cfg: EkfConfig,
    q: [f64; STATE_DIM],
    s: Snapshot,
    history: VecDeque<Entry>,
    out_of_order: u64,
    too_old: u64,
    late_corrections: u64,
    late_predictions: u64,
}

/// Upper bound on the sub-steps of one prediction (see `predict_internal`).
const MAX_PREDICT_SUBSTEPS: f64 = 10_000.0;

const SRC_BODY: usize = 0;
const SRC_YAW: usize = 1;
const SRC_RATE: usize = 2;
const SRC_POSE: usize = 3;
const SRC_MAP_YAW: usize = 4;

impl Ekf {
    /// A filter at the map origin, at rest, with the initial covariance of `cfg`. Its time starts at the first
    /// call's stamp.
    pub fn new(cfg: EkfConfig) -> Result<Self, EkfError> {
        cfg.validate()?;
        let p = MatS::from_diagonal(&VecS::from([
            cfg.initial_position_var_m2,
            cfg.initial_position_var_m2,
            cfg.initial_yaw_var_rad2,
            cfg.initial_velocity_var_m2ps2,
            cfg.initial_velocity_var_m2ps2,
            cfg.initial_yaw_rate_var_rad2ps2,
            cfg.initial_gyro_bias_var_rad2ps2,
            cfg.initial_imu_yaw_drift_var_rad2,
            cfg.initial_imu_yaw_drift_rate_var_rad2ps2,
        ]));
        let history = VecDeque::with_capacity(cfg.history_capacity.min(4096));
        Ok(Self {
            q: cfg.process_noise(),
            cfg,
            s: Snapshot {
                x: VecS::zeros(),
                p,
                time_ns: None,
                yaw_offset_rad: None,
                frame: FrameWindow::default(),
                counters: Counters::default(),
                reject_since_ns: [None; 5],
                turn_drift_var_rad2: 0.0,
            },
            history,
            out_of_order: 0,
            too_old: 0,
            late_corrections: 0,
            late_predictions: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// Time of the state, ns (`None` before the first call).
    pub fn time_ns(&self) -> Option<u64> {
        self.s.time_ns
    }

    /// IMU yaw minus map yaw, radians (`None` before the first absolute yaw).
    pub fn yaw_offset_rad(&self) -> Option<f64> {
        self.s.yaw_offset_rad
    }

    /// The pose in the map frame.
    pub fn pose(&self) -> Pose2 {
        Pose2 {
            x_m: self.s.x[IX],
            y_m: self.s.x[IY],
            yaw_rad: self.s.x[IYAW],
        }
    }

    /// The full state, named.
    pub fn state(&self) -> EkfState {
        let x = &self.s.x;
        EkfState {
            x_m: x[IX],
            y_m: x[IY],
            yaw_rad: x[IYAW],
            v_forward_mps: x[IVF],
            v_lateral_mps: x[IVL],
            yaw_rate_rps: x[IWZ],
            gyro_bias_rps: x[IBG],
            imu_yaw_drift_rad: x[IYD],
            imu_yaw_drift_rate_rps: x[IDR],
        }
    }

    /// The state vector in the order of the module docs.
    pub fn state_vector(&self) -> [f64; STATE_DIM] {
        self.s.x.into()
    }

    /// The covariance, row-major, in the order of the module docs.
    pub fn covariance(&self) -> [[f64; STATE_DIM]; STATE_DIM] {
        let mut out = [[0.0; STATE_DIM]; STATE_DIM];
        for (i, row) in out.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = self.s.p[(i, j)];
            }
        }
        out
    }

    /// The counters.
    pub fn stats(&self) -> EkfStats {
        let c = &self.s.counters;
        EkfStats {
            predictions: c.predictions,
            gaps: c.gaps,
            body_velocity: c.body_velocity,
            yaw: c.yaw,
            yaw_rate: c.yaw_rate,
            pose: c.pose,
            map_yaw: c.map_yaw,
            out_of_order: self.out_of_order,
            too_old: self.too_old,
            late_corrections: self.late_corrections,
            late_predictions: self.late_predictions,
        }
    }

    /// Predict the state forward to `stamp_ns` (call it at the IMU rate). A stamp at or before the filter time
    /// is a no-op; the very first call only sets the filter time.
    pub fn predict_to(&mut self, stamp_ns: u64) {
        match self.s.time_ns {
            Some(t) if stamp_ns < t => self.late_predictions += 1,
            Some(t) if stamp_ns == t => {}
            _ => {
                // In order: cannot fail.
                let _ = self.submit("predict", stamp_ns, Event::Predict);
            }
        }
    }

    /// Fuse a body-frame velocity `[forward, left]` (m/s) with its 2x2 covariance ((m/s)², symmetric positive
    /// definite), e.g. from [`crate::EgoVelocity::to_body`].
    pub fn update_body_velocity(
        &mut self,
        stamp_ns: u64,
        velocity_body_mps: [f64; 2],
        covariance_m2ps2: [[f64; 2]; 2],
    ) -> Result<UpdateOutcome, EkfError> {
        const U: &str = "body_velocity";
        if !velocity_body_mps.iter().all(|v| v.is_finite()) {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "velocity_body_mps",
                reason: "not finite",
            });
        }
        let c = covariance_m2ps2;
        let floor = self.cfg.min_variance;
        if !c.iter().flatten().all(|v| v.is_finite()) {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "covariance_m2ps2",
                reason: "not finite",
            });
        }
        if (c[0][1] - c[1][0]).abs() > 1e-9 * (c[0][0].abs() + c[1][1].abs()).max(1e-12) {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "covariance_m2ps2",
                reason: "not symmetric",
            });
        }
        // Negative variances are taken by absolute value (as robot_localization does), then floored.
        let a = c[0][0].abs().max(floor);
        let d = c[1][1].abs().max(floor);
        let b = c[0][1];
        if a * d - b * b <= 0.0 {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "covariance_m2ps2",
                reason: "not positive definite",
            });
        }
        let (v_mps, cov) = self.with_nonholonomic_prior(velocity_body_mps, [[a, b], [b, d]]);
        self.submit(U, stamp_ns, Event::BodyVelocity { v_mps, cov })
    }

    /// Fuses the "no sideways slip" prior of a differential drive (lateral velocity 0 with
    /// `nonholonomic_lateral_sigma_mps`) into a body-velocity measurement, in information form. The prior is
    /// independent of the radar's measurement, so the fused pair is one measurement with the summed information.
    fn with_nonholonomic_prior(&self, v: [f64; 2], c: [[f64; 2]; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
        let sigma = self.cfg.nonholonomic_lateral_sigma_mps;
        if sigma.is_nan() || sigma <= 0.0 {
            return (v, c);
        }
        let r = SMatrix::<f64, 2, 2>::new(c[0][0], c[0][1], c[1][0], c[1][1]);
        // The caller checked `r` positive definite, so both inverses exist; if not, fuse the radar alone.
        let Some(r_inv) = r.try_inverse() else {
            return (v, c);
        };
        let info = r_inv + SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, 1.0 / (sigma * sigma));
        let Some(cov) = info.try_inverse() else {
            return (v, c);
        };
        // The prior's mean is 0: it adds information, not to the information vector R⁻¹ v.
        let fused = cov * (r_inv * SVector::<f64, 2>::new(v[0], v[1]));
        (
            [fused[0], fused[1]],
            [[cov[(0, 0)], cov[(0, 1)]], [cov[(1, 0)], cov[(1, 1)]]],
        )
    }

    /// Fuse an absolute yaw from the IMU (any frame, radians, wrapped or not) with its variance (rad²).
    ///
    /// The first ones define the map frame: those within [`EkfConfig::yaw_frame_window_s`] of the first are
    /// averaged (`yaw_rad - state yaw`, less the map-pose updates' shift of the state's yaw, a circular
    /// mean) and not fused ([`UpdateOutcome::FrameAveraging`]);
    /// the first one after the window is averaged in too, the mean becomes the offset, the state's yaw is kept
    /// and its variance becomes `var_rad2` ([`UpdateOutcome::FrameDefined`]). Later ones are fused as
    /// `wrap(yaw_rad - offset)` with the innovation wrapped across ±π.
    pub fn update_yaw(
        &mut self,
        stamp_ns: u64,
        yaw_rad: f64,
        var_rad2: f64,
    ) -> Result<UpdateOutcome, EkfError> {
        const U: &str = "yaw";
        let var = self.checked_yaw(U, yaw_rad, var_rad2)?;
        self.submit(U, stamp_ns, Event::Yaw { yaw_rad, var })
    }

    /// Fuse a pose in the map frame (`[x_m, y_m, yaw_rad]`, e.g. from matching a radar scan against the map)
    /// with its 3x3 covariance (m², m·rad, rad²; symmetric positive definite). The yaw innovation is wrapped
    /// across ±π. It is gated with `pose_gate_chi2` (3 degrees of freedom).
    pub fn update_pose(
        &mut self,
        stamp_ns: u64,
        pose: [f64; 3],
        covariance: [[f64; 3]; 3],
    ) -> Result<UpdateOutcome, EkfError> {
        const U: &str = "pose";
        if !pose.iter().all(|v| v.is_finite()) {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "pose",
                reason: "not finite",
            });
        }
        if !covariance.iter().flatten().all(|v| v.is_finite()) {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "covariance",
                reason: "not finite",
            });
        }
        let floor = self.cfg.min_variance;
        let mut cov = covariance;
        for (i, row) in covariance.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                if (v - covariance[j][i]).abs()
                    > 1e-9 * (covariance[i][i].abs() + covariance[j][j].abs()).max(1e-12)
                {
                    return Err(EkfError::InvalidMeasurement {
                        update: U,
                        field: "covariance",
                        reason: "not symmetric",
                    });
                }
            }
            cov[i][i] = covariance[i][i].abs().max(floor);
        }
        let m = SMatrix::<f64, 3, 3>::from_fn(|i, j| cov[i][j]);
        if m.cholesky().is_none() {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "covariance",
                reason: "not positive definite",
            });
        }
        self.submit(U, stamp_ns, Event::Pose { pose, cov })
    }

    /// Fuse a yaw in the map frame (radians, e.g. from the walls' directions against those mapped before)
    /// with its variance (rad²). Unlike [`Ekf::update_yaw`] it measures the state's yaw itself, not the IMU's
    /// (no offset, no drift), so it corrects the IMU's drift. The innovation is wrapped across ±π; it is gated
    /// with `map_yaw_gate_chi2` (1 degree of freedom).
    pub fn update_map_yaw(
        &mut self,
        stamp_ns: u64,
        yaw_rad: f64,
        var_rad2: f64,
    ) -> Result<UpdateOutcome, EkfError> {
        const U: &str = "map_yaw";
        let var = self.checked_yaw(U, yaw_rad, var_rad2)?;
        self.submit(U, stamp_ns, Event::MapYaw { yaw_rad, var })
    }

    /// A yaw measurement's checks (both finite) and its variance, by absolute value, floored.
    fn checked_yaw(&self, update: &'static str, yaw_rad: f64, var_rad2: f64) -> Result<f64, EkfError> {
        for (field, v) in [("yaw_rad", yaw_rad), ("var_rad2", var_rad2)] {
            if !v.is_finite() {
                return Err(EkfError::InvalidMeasurement {
                    update,
                    field,
                    reason: "not finite",
                });
            }
        }
        Ok(var_rad2.abs().max(self.cfg.min_variance))
    }

    /// Fuse a gyro yaw rate (rad/s, counter-clockwise positive, body z) with its variance ((rad/s)²). It
    /// measures yaw rate + gyro bias.
    pub fn update_yaw_rate(
        &mut self,
        stamp_ns: u64,
        yaw_rate_rps: f64,
        var_rad2ps2: f64,
    ) -> Result<UpdateOutcome, EkfError> {
        const U: &str = "yaw_rate";
        if !yaw_rate_rps.is_finite() {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "yaw_rate_rps",
                reason: "not finite",
            });
        }
        if !var_rad2ps2.is_finite() {
            return Err(EkfError::InvalidMeasurement {
                update: U,
                field: "var_rad2ps2",
                reason: "not finite",
            });
        }
        let var = var_rad2ps2.abs().max(self.cfg.min_variance);
        self.submit(
            U,
            stamp_ns,
            Event::YawRate {
                rate_rps: yaw_rate_rps,
                var,
            },
        )
    }

    /// Apply an event in time order, re-running the history for a late one.
    fn submit(
        &mut self,
        update: &'static str,
        stamp_ns: u64,
        event: Event,
    ) -> Result<UpdateOutcome, EkfError> {
        let late_beyond_window = self
            .s
            .time_ns
            .is_some_and(|t| t.saturating_sub(stamp_ns) > self.cfg.out_of_order_window_ns);
        let stamp_ns = match self.s.time_ns {
            // Correct-only: applied at the filter time (a zero prediction), as if it had arrived in order.
            Some(now) if late_beyond_window && self.cfg.late_correct_only => {
                self.late_corrections += 1;
                now
            }
            _ => stamp_ns,
        };
        let in_order = self.s.time_ns.is_none_or(|t| stamp_ns >= t);
        if in_order {
            let before = self.s;
            let outcome = self.apply(stamp_ns, event);
            self.push_history(Entry {
                stamp_ns,
                event,
                before,
            });
            return Ok(outcome);
        }
        let now = self.s.time_ns.unwrap_or(stamp_ns);
        let late_ns = now - stamp_ns;
        let too_old = EkfError::TooOld {
            update,
            stamp_ns,
            late_ns,
            window_ns: self.cfg.out_of_order_window_ns,
        };
        if late_beyond_window {
            self.too_old += 1;
            return Err(too_old);
        }
        // First entry strictly after the stamp: the new event goes before it (after equal stamps).
        let k = self.history.partition_point(|e| e.stamp_ns <= stamp_ns);
        let Some(restore) = self.history.get(k).map(|e| e.before) else {
            // Cannot happen (the stamp is before the filter time, so some entry is after it); refuse safely.
            self.too_old += 1;
            return Err(too_old);
        };
        if restore.time_ns.is_some_and(|t| t > stamp_ns) {
            // The history no longer reaches back that far.
            self.too_old += 1;
            return Err(too_old);
        }
        self.s = restore;
        let before = self.s;
        let outcome = self.apply(stamp_ns, event);
        self.history.insert(
            k,
            Entry {
                stamp_ns,
                event,
                before,
            },
        );
        for i in (k + 1)..self.history.len() {
            if let Some(e) = self.history.get(i).copied() {
                let before = self.s;
                self.apply(e.stamp_ns, e.event);
                if let Some(slot) = self.history.get_mut(i) {
                    slot.before = before;
                }
            }
        }
        self.out_of_order += 1;
        self.trim_history();
        Ok(outcome)
    }

    fn push_history(&mut self, entry: Entry) {
        if self.cfg.out_of_order_window_ns == 0 {
            return;
        }
        self.history.push_back(entry);
        self.trim_history();
    }

    fn trim_history(&mut self) {
        while self.history.len() > self.cfg.history_capacity {
            self.history.pop_front();
        }
        let Some(now) = self.s.time_ns else { return };
        let horizon = now.saturating_sub(self.cfg.out_of_order_window_ns);
        // Keep the first entry after the horizon's predecessor: an entry is needed while its successor's
        // `before` (the state a late measurement would restore) could be at or before the horizon.
        while self.history.len() >= 2 && self.history.get(1).is_some_and(|e| e.stamp_ns < horizon) {
            self.history.pop_front();
        }
    }

    /// Predict to the stamp and apply the event. Never fails: inputs were validated.
    fn apply(&mut self, stamp_ns: u64, event: Event) -> UpdateOutcome {
        self.predict_internal(stamp_ns);
        match event {
            Event::Predict => UpdateOutcome::Applied { mahalanobis_sq: 0.0 },
            Event::BodyVelocity { v_mps, cov } => {
                let mut h = SMatrix::<f64, 2, STATE_DIM>::zeros();
                h[(0, IVF)] = 1.0;
                h[(1, IVL)] = 1.0;
                let y = SVector::<f64, 2>::new(v_mps[0] - self.s.x[IVF], v_mps[1] - self.s.x[IVL]);
                let r = SMatrix::<f64, 2, 2>::new(cov[0][0], cov[0][1], cov[1][0], cov[1][1]);
                self.gated_update(SRC_BODY, stamp_ns, &h, &y, &r, self.cfg.body_velocity_gate_chi2)
            }
            Event::Yaw { yaw_rad, var } => {
                let Some(offset) = self.s.yaw_offset_rad else {
                    return self.define_frame(stamp_ns, yaw_rad, var);
                };
                let z_map = wrap_angle_rad(yaw_rad - offset);
                let mut h = SMatrix::<f64, 1, STATE_DIM>::zeros();
                h[(0, IYAW)] = 1.0;
                h[(0, IYD)] = 1.0;
                let y = SVector::<f64, 1>::new(wrap_angle_rad(z_map - self.s.x[IYAW] - self.s.x[IYD]));
                let r = SMatrix::<f64, 1, 1>::new(var);
                self.gated_update(SRC_YAW, stamp_ns, &h, &y, &r, self.cfg.yaw_gate_chi2)
            }
            Event::YawRate { rate_rps, var } => {
                let mut h = SMatrix::<f64, 1, STATE_DIM>::zeros();
                h[(0, IWZ)] = 1.0;
                h[(0, IBG)] = 1.0;
                let y = SVector::<f64, 1>::new(rate_rps - self.s.x[IWZ] - self.s.x[IBG]);
                let r = SMatrix::<f64, 1, 1>::new(var);
                self.gated_update(SRC_RATE, stamp_ns, &h, &y, &r, self.cfg.yaw_rate_gate_chi2)
            }
            Event::Pose { pose, cov } => {
                let mut h = SMatrix::<f64, 3, STATE_DIM>::zeros();
                h[(0, IX)] = 1.0;
                h[(1, IY)] = 1.0;
                h[(2, IYAW)] = 1.0;
                let y = SVector::<f64, 3>::new(
                    pose[0] - self.s.x[IX],
                    pose[1] - self.s.x[IY],
                    wrap_angle_rad(pose[2] - self.s.x[IYAW]),
                );
                let r = SMatrix::<f64, 3, 3>::from_fn(|i, j| cov[i][j]);
                let yaw_before = self.s.x[IYAW];
                let out = self.gated_update(SRC_POSE, stamp_ns, &h, &y, &r, self.cfg.pose_gate_chi2);
                if self.s.yaw_offset_rad.is_none() {
                    self.s.frame.pose_shift_rad += wrap_angle_rad(self.s.x[IYAW] - yaw_before);
                }
                out
            }
            Event::MapYaw { yaw_rad, var } => {
                let mut h = SMatrix::<f64, 1, STATE_DIM>::zeros();
                h[(0, IYAW)] = 1.0;
                let y = SVector::<f64, 1>::new(wrap_angle_rad(yaw_rad - self.s.x[IYAW]));
                let r = SMatrix::<f64, 1, 1>::new(var);
                let yaw_before = self.s.x[IYAW];
                let out = self.gated_update(SRC_MAP_YAW, stamp_ns, &h, &y, &r, self.cfg.map_yaw_gate_chi2);
                if self.s.yaw_offset_rad.is_none() {
                    self.s.frame.pose_shift_rad += wrap_angle_rad(self.s.x[IYAW] - yaw_before);
                }
                out
            }
        }
    }

    fn predict_internal(&mut self, stamp_ns: u64) {
        let Some(t0) = self.s.time_ns else {
            self.s.time_ns = Some(stamp_ns);
            return;
        };
        if stamp_ns <= t0 {
            return;
        }
        let dt_total = (stamp_ns - t0) as f64 * 1e-9;
        // A gap longer than `max_motion_gap_s`: its first `max_motion_gap_s` are dead-reckoned, the rest
        // bridged without motion.
        let gap = self.cfg.max_motion_gap_s > 0.0 && dt_total > self.cfg.max_motion_gap_s;
        let dt_motion = if gap { self.cfg.max_motion_gap_s } else { dt_total };
        // At most MAX_PREDICT_SUBSTEPS sub-steps: a gap longer than that many `max_predict_step_s` (a stalled
        // sensor, a bogus stamp) is integrated in coarser steps rather than stalling the caller.
        let steps = (dt_motion / self.cfg.max_predict_step_s)
            .ceil()
            .clamp(1.0, MAX_PREDICT_SUBSTEPS) as u32;
        let dt = dt_motion / f64::from(steps);
        for _ in 0..steps {
            self.predict_step(dt);
        }
        if gap {
            self.bridge_gap(dt_total - dt_motion);
            self.s.counters.gaps += 1;
        }
        self.s.time_ns = Some(stamp_ns);
        self.s.counters.predictions += 1;
    }

    /// An absolute yaw before the map frame's offset is fixed: averaged in while inside the window from the
    /// first one, else it closes the window (with itself included) and defines the frame.
    fn define_frame(&mut self, stamp_ns: u64, yaw_rad: f64, var: f64) -> UpdateOutcome {
        let w = &mut self.s.frame;
        let first_ns = *w.first_ns.get_or_insert(stamp_ns);
        let (sin, cos) = wrap_angle_rad(yaw_rad - (self.s.x[IYAW] - w.pose_shift_rad)).sin_cos();
        w.sin_sum += sin;
        w.cos_sum += cos;
        w.samples = w.samples.saturating_add(1);
        let window_ns = (self.cfg.yaw_frame_window_s * 1e9) as u64;
        if stamp_ns.saturating_sub(first_ns) < window_ns {
            return UpdateOutcome::FrameAveraging { samples: w.samples };
        }
        let offset = w.sin_sum.atan2(w.cos_sum);
        self.s.yaw_offset_rad = Some(offset);
        for i in 0..STATE_DIM {
            self.s.p[(IYAW, i)] = 0.0;
            self.s.p[(i, IYAW)] = 0.0;
        }
        self.s.p[(IYAW, IYAW)] = var;
        UpdateOutcome::FrameDefined {
            yaw_offset_rad: offset,
        }
    }

    /// The part of a gap beyond [`EkfConfig::max_motion_gap_s`], `dt` seconds: hold the pose, forget the
    /// motion, grow the pose's uncertainty by the process noise.
    fn bridge_gap(&mut self, dt: f64) {
        let motion = [
            (IVF, self.cfg.initial_velocity_var_m2ps2),
            (IVL, self.cfg.initial_velocity_var_m2ps2),
            (IWZ, self.cfg.initial_yaw_rate_var_rad2ps2),
        ];
        for (i, q) in self.q.iter().enumerate() {
            match motion.iter().find(|(m, _)| *m == i) {
                Some(&(_, var)) => {
                    self.s.x[i] = 0.0;
                    for j in 0..STATE_DIM {
                        self.s.p[(i, j)] = 0.0;
                        self.s.p[(j, i)] = 0.0;
                    }
                    self.s.p[(i, i)] = var;
                }
                None => self.s.p[(i, i)] += q * dt,
            }
        }
    }

    fn predict_step(&mut self, dt: f64) {
        let x = &mut self.s.x;
        let (yaw, vf, vl, wz) = (x[IYAW], x[IVF], x[IVL], x[IWZ]);
        let half = 0.5 * wz * dt;
        let k = if half.abs() < 1e-6 {
            1.0 - half * half / 6.0
        } else {
            half.sin() / half
        };
        let (s, c) = (yaw + half).sin_cos();
        let dx = k * (vf * c - vl * s) * dt;
        let dy = k * (vf * s + vl * c) * dt;
        x[IX] += dx;
        x[IY] += dy;
        x[IYAW] = wrap_angle_rad(yaw + wz * dt);
        // The rate drives the drift once a walls' heading has been fused (or from the start, see
        // `EkfConfig::imu_drift_rate_waits_for_walls`).
        let walls = self.s.counters.map_yaw;
        let rate_live = !self.cfg.imu_drift_rate_waits_for_walls || walls.applied + walls.forced > 0;
        if rate_live {
            x[IYD] += x[IDR] * dt;
        }

        let mut f = MatS::identity();
        // d/dyaw
        f[(IX, IYAW)] = -dy;
        f[(IY, IYAW)] = dx;
        f[(IX, IVF)] = k * c * dt;
        f[(IX, IVL)] = -k * s * dt;
        f[(IY, IVF)] = k * s * dt;
        f[(IY, IVL)] = k * c * dt;
        // d/dwz through the midpoint heading (the sinc factor's derivative is O(dt³) and left out).
        f[(IX, IWZ)] = -dy * 0.5 * dt;
        f[(IY, IWZ)] = dx * 0.5 * dt;
        f[(IYAW, IWZ)] = dt;
        if rate_live {
            f[(IYD, IDR)] = dt;
        }
        let mut p = f * self.s.p * f.transpose();
        for (i, q) in self.q.iter().enumerate() {
            p[(i, i)] += q * dt;
        }
        // The turn's share of the drift, given when the turn ends (or at once with no end rate).
        self.s.turn_drift_var_rad2 += self.cfg.imu_yaw_drift_per_turn_rad2prad * (wz * dt).abs();
        let end_rps = self.cfg.imu_turn_end_rate_rps;
        if end_rps <= 0.0 || wz.abs() < end_rps {
            let v = self.s.turn_drift_var_rad2;
            self.s.turn_drift_var_rad2 = 0.0;
            if end_rps <= 0.0 {
                p[(IYD, IYD)] += v;
            } else {
                // The IMU's heading (yaw + drift) is as good as it was; how it splits into the two is not:
                // the turn's variance goes to both, anti-correlated, as the heading updates during the turn
                // would have spread it, and a map pose after the turn tells the two apart.
                p[(IYD, IYD)] += v;
                p[(IYAW, IYAW)] += v;
                p[(IYAW, IYD)] -= v;
                p[(IYD, IYAW)] -= v;
            }
        }
        self.s.p = 0.5 * (p + p.transpose());
    }

    fn gated_update<const M: usize>(
        &mut self,
        source: usize,
        stamp_ns: u64,
        h: &SMatrix<f64, M, STATE_DIM>,
        y: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        gate_chi2: f64,
    ) -> UpdateOutcome {
        let mut p = self.s.p;
        let mut ph_t = p * h.transpose();
        let s_mat = h * ph_t + r;
        let Some(mut s_inv) = s_mat.try_inverse() else {
            // S = HPHᵀ + R with R floored positive is invertible; treat failure as a rejection.
            return self.reject(source, stamp_ns, f64::INFINITY);
        };
        let d2 = (y.transpose() * s_inv * y)[(0, 0)];
        let mut forced = false;
        if self.cfg.gating && (d2.is_nan() || d2 > gate_chi2) {
            let since = self.s.reject_since_ns.get(source).copied().flatten();
            let lockout_ns = (self.cfg.gate_lockout_s * 1e9) as u64;
            match since {
                Some(t) if lockout_ns > 0 && stamp_ns.saturating_sub(t) >= lockout_ns => forced = true,
                _ => return self.reject(source, stamp_ns, d2),
            }
        }
        if let Some(slot) = self.s.reject_since_ns.get_mut(source) {
            *slot = None;
        }
        if forced {
            // The filter has been contradicted for a whole lockout: its belief in the measured states is too
            // tight. Inflate P in their rows and columns (P' = D P D, which stays PSD) by the factor that brings
            // the innovation back to the gate, so this update actually moves the state.
            let f = (d2 / gate_chi2).sqrt();
            let mut d = VecS::repeat(1.0);
            for j in 0..STATE_DIM {
                if h.column(j).iter().any(|v| *v != 0.0) {
                    d[j] = f;
                }
            }
            let dm = MatS::from_diagonal(&d);
            p = dm * p * dm;
            ph_t = p * h.transpose();
            match (h * ph_t + r).try_inverse() {
                Some(inv) => s_inv = inv,
                None => return self.reject(source, stamp_ns, d2),
            }
        }
        let mut k = ph_t * s_inv;
        if source != SRC_MAP_YAW {
            // The drift's rate is learnt from the walls' heading alone (see
            // `EkfConfig::initial_imu_yaw_drift_rate_var_rad2ps2`); the Joseph form below keeps P right.
            k.row_mut(IDR).fill(0.0);
        }
        self.s.x += k * y;
        self.s.x[IYAW] = wrap_angle_rad(self.s.x[IYAW]);
        let i_kh = MatS::identity() - k * h;
        let p_new = i_kh * p * i_kh.transpose() + k * r * k.transpose();
        self.s.p = 0.5 * (p_new + p_new.transpose());
        let stats = self.source_stats(source);
        if forced {
            stats.forced += 1;
            UpdateOutcome::Forced { mahalanobis_sq: d2 }
        } else {
            stats.applied += 1;
            UpdateOutcome::Applied { mahalanobis_sq: d2 }
        }
    }

    fn reject(&mut self, source: usize, stamp_ns: u64, d2: f64) -> UpdateOutcome {
        if let Some(slot) = self.s.reject_since_ns.get_mut(source)
            && slot.is_none()
        {
            *slot = Some(stamp_ns);
        }
        self.source_stats(source).rejected += 1;
        UpdateOutcome::Rejected { mahalanobis_sq: d2 }
    }

    fn source_stats(&mut self, source: usize) -> &mut SourceStats {
        match source {
            SRC_BODY => &mut self.s.counters.body_velocity,
            SRC_YAW => &mut self.s.counters.yaw,
            SRC_POSE => &mut self.s.counters.pose,
            SRC_MAP_YAW => &mut self.s.counters.map_yaw,
            _ => &mut self.s.counters.yaw_rate,
        }
    }
}
