//! The radar's boresight yaw, estimated online from its own Doppler velocity while the robot drives.
//!
//! A differential drive does not slide sideways, so over ground its body velocity is `(v, 0)` plus the lever
//! arm's `ω × r`. The radar's Doppler ego-velocity fit measures the velocity in the radar's own frame, and the
//! angles of its detections carry the boresight's error: a mount turned by δ, or an array whose
//! channel-phase calibration is off (`compRangeBiasAndRxChanPhase` left at unity, as the out-of-box `.cfg`
//! ships), turns every detection and, through them, the fitted velocity by the same δ. The Doppler itself is
//! measured by the Doppler FFT, independently of the angle, so the direction of the fitted velocity against
//! the no-slip direction measures δ directly:
//!
//! ```text
//! Rz(yaw_mount) · v_radar = (v - ω·y_m, ω·x_m)      (body velocity (v, 0) plus the lever arm)
//! yaw_mount = angle(v - ω·y_m, ω·x_m) - angle(v_radar)
//! ```
//!
//! Left uncorrected, δ = 1° puts 0.26 m of sideways drift into 15 m of straight corridor (the velocity is
//! turned by δ) and draws every wall turned by δ about the radar, so a corridor driven out and back is drawn
//! twice. [`BoresightEstimator`] takes the frames where the robot drives (speed above
//! [`BoresightConfig::min_speed_mps`], yaw rate below [`BoresightConfig::max_yaw_rate_rps`]), weighs each
//! frame's yaw by the inverse variance of the fitted velocity's direction, and keeps a weighted mean shrunk
//! towards the configured mount yaw by a prior ([`BoresightConfig::prior_sigma_rad`]). Frames whose yaw is
//! farther than [`BoresightConfig::max_correction_rad`] from the configured one (a fit taken by a moving
//! target, a wheel slipping) are counted and left out.
//!
//! Pure and deterministic, like the rest of the crate.
//!
//! ```
//! use ekf::{BoresightConfig, BoresightEstimator, Mount};
//!
//! let mount = Mount { x_m: 0.1, y_m: 0.0, yaw_rad: 0.0 };
//! let cfg = BoresightConfig { enabled: true, ..BoresightConfig::default() };
//! let mut est = BoresightEstimator::new(cfg).unwrap();
//! // Driving straight at 0.3 m/s with the radar turned 1° to the left of where the config says: it sees
//! // its velocity 1° to its right.
//! let delta = 1f64.to_radians();
//! for _ in 0..300 {
//!     let v = [0.3 * (-delta).cos(), 0.3 * (-delta).sin()];
//!     est.observe(v, [[1e-4, 0.0], [0.0, 1e-4]], 0.0, &mount, [12, 9]);
//! }
//! // The mount's yaw is corrected by +1° (the 300 frames outweigh the 1° prior 75 to 1).
//! assert!((est.correction_rad() - delta).abs() < 0.05f64.to_radians());
//! ```

use serde::{Deserialize, Serialize};

use crate::frames::{Mount, wrap_angle_rad};

/// Parameters of [`BoresightEstimator`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoresightConfig {
    /// Estimate the boresight yaw and correct the detections and the velocity by it. Default false: the
    /// angle calibration ([`crate::AzimuthCalibrator`]) measures the same turn from the two sides'
    /// Doppler, without the bias a one-sided scene and the Doppler grid's rounding give this estimate, and
    /// as a shift in `sin(azimuth)` that also fits the wide angles (crates/daemon/NOTES.md, session 15).
    pub enabled: bool,
    /// Frames slower than this are left out (the direction of a small velocity is noise), m/s. Default 0.1.
    pub min_speed_mps: f64,
    /// Frames turning faster than this are left out (wheel scrub, the lever arm's share), rad/s. Default 0.1.
    pub max_yaw_rate_rps: f64,
    /// A frame's yaw farther than this from the configured mount yaw is left out, and the estimate never goes
    /// farther either, rad. Default 0.0873 (5°: a board mounted by hand is within 2°, an uncalibrated array
    /// within 1-2°).
    pub max_correction_rad: f64,
    /// Standard deviation of the prior on the correction (zero mean), rad: how far the configured mount yaw
    /// is trusted. Default 0.0175 (1°).
    pub prior_sigma_rad: f64,
    /// The direction of one frame's velocity is never trusted more than this, rad (its fit's covariance is
    /// optimistic: the per-target angle errors are not in it). Default 0.0349 (2°).
    pub min_frame_sigma_rad: f64,
    /// A frame is used only when each side of the boresight holds at least this fraction of its
    /// off-boresight inliers (azimuth beyond ±10°). The lateral velocity is measured by exactly those points,
    /// and an angle error that depends on the azimuth (the angle FFT's bins widen off boresight) does not
    /// cancel when they are all on one side: a wall close on one side read 0.9° of bias that was not there.
    /// 0 uses every frame. Default 0.25.
    pub min_side_fraction: f64,
    /// How long the map remembers the mount yaw it was drawn with, s (for the caller: a scan matched
    /// against cells drawn before the correction moved gives the sensor's yaw in their frame, and the
    /// robot's yaw is that less *their* mount yaw, not the corrected one; radarmap low-passes the mount yaw
    /// over this time). 0: the corrected mount at once. Default 0: 10 s (about the time a cell stays within
    /// 4 m of a robot driving by it) gained 0.03 on the L corridor and the lab and lost as much on the glass
    /// room and the hallway's worst models, on the sensor-model ensemble (crates/daemon/NOTES.md).
    pub map_memory_s: f64,
}

impl Default for BoresightConfig {
    fn default() -> Self {
        BoresightConfig {
            enabled: false,
            min_speed_mps: 0.1,
            max_yaw_rate_rps: 0.1,
            // 5°, 1° and 2°, rounded as config/radarmap.toml writes them.
            max_correction_rad: 0.0873,
            prior_sigma_rad: 0.0175,
            min_frame_sigma_rad: 0.0349,
            min_side_fraction: 0.25,
            map_memory_s: 0.0,
        }
    }
}

impl BoresightConfig {
    /// The thesis preset: no estimate (the thesis fused no lateral velocity).
    pub fn thesis() -> Self {
        BoresightConfig {
            enabled: false,
            ..BoresightConfig::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), BoresightError> {
        for (field, v) in [
            ("min_speed_mps", self.min_speed_mps),
            ("max_yaw_rate_rps", self.max_yaw_rate_rps),
            ("max_correction_rad", self.max_correction_rad),
            ("prior_sigma_rad", self.prior_sigma_rad),
            ("min_frame_sigma_rad", self.min_frame_sigma_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(BoresightError::InvalidConfig {
                    field,
                    reason: "must be finite and > 0",
                });
            }
        }
        if !(self.map_memory_s.is_finite() && (0.0..=600.0).contains(&self.map_memory_s)) {
            return Err(BoresightError::InvalidConfig {
                field: "map_memory_s",
                reason: "must be in [0, 600]",
            });
        }
        if !(0.0..=0.5).contains(&self.min_side_fraction) {
            return Err(BoresightError::InvalidConfig {
                field: "min_side_fraction",
                reason: "must be in [0, 0.5]",
            });
        }
        if self.max_correction_rad > std::f64::consts::FRAC_PI_4 {
            return Err(BoresightError::InvalidConfig {
                field: "max_correction_rad",
                reason: "must be at most π/4 (45°): a larger error is a wrong mount yaw, set it",
            });
        }
        Ok(())
    }
}

/// A configuration error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoresightError {
    /// A field is out of range.
    #[error("boresight config: `{field}` {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// What became of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoresightOutcome {
    /// Estimation is off.
    Disabled,
    /// Slower than `min_speed_mps`.
    TooSlow,
    /// Turning faster than `max_yaw_rate_rps`.
    Turning,
    /// The off-boresight inliers were (nearly) all on one side (`min_side_fraction`).
    OneSided,
    /// The frame's yaw was farther than `max_correction_rad` from the configured one.
    OutOfRange {
        /// The frame's yaw correction, rad.
        correction_rad: f64,
    },
    /// Not finite (a degenerate covariance).
    Invalid,
    /// Averaged in.
    Used {
        /// The frame's yaw correction, rad.
        correction_rad: f64,
        /// Its standard deviation, rad.
        sigma_rad: f64,
    },
}

/// Counts of [`BoresightOutcome`]s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoresightStats {
    /// Frames averaged in.
    pub used: u64,
    /// Frames too slow.
    pub too_slow: u64,
    /// Frames turning.
    pub turning: u64,
    /// Frames whose off-boresight inliers were on one side.
    pub one_sided: u64,
    /// Frames out of range.
    pub out_of_range: u64,
    /// Frames with a non-finite velocity or covariance.
    pub invalid: u64,
}

/// The online estimate of the radar's boresight yaw (see the module docs).
#[derive(Debug, Clone)]
pub struct BoresightEstimator {
    cfg: BoresightConfig,
    /// Σ w·c over the frames used (c: the frame's correction), with the prior's weight in `weight`.
    weighted_sum_rad: f64,
    /// Σ w, plus the prior's 1/σ².
    weight: f64,
    stats: BoresightStats,
}

impl BoresightEstimator {
    /// An estimator with no frames yet (correction 0); validates the config.
    pub fn new(cfg: BoresightConfig) -> Result<Self, BoresightError> {
        cfg.validate()?;
        let weight = 1.0 / (cfg.prior_sigma_rad * cfg.prior_sigma_rad);
        Ok(BoresightEstimator {
            cfg,
            weighted_sum_rad: 0.0,
            weight,
            stats: BoresightStats::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BoresightConfig {
        &self.cfg
    }

    /// The correction to add to the configured mount yaw, rad (0 when disabled or before any frame).
    pub fn correction_rad(&self) -> f64 {
        if !self.cfg.enabled {
            return 0.0;
        }
        (self.weighted_sum_rad / self.weight).clamp(-self.cfg.max_correction_rad, self.cfg.max_correction_rad)
    }

    /// Standard deviation of [`Self::correction_rad`], rad (the prior's before any frame).
    pub fn sigma_rad(&self) -> f64 {
        self.weight.recip().sqrt()
    }

    /// What became of the frames so far.
    pub fn stats(&self) -> BoresightStats {
        self.stats
    }

    /// One frame: the radar's velocity over ground in the radar frame (`EgoVelocity::velocity_radar_mps`,
    /// fitted from the uncorrected detections) with its covariance, the body's yaw rate (rad/s, CCW) and the
    /// configured mount (its yaw is the reference the correction is relative to), and the fit's inliers
    /// beyond ±10° of the boresight on its left and on its right ([`side_counts`]).
    pub fn observe(
        &mut self,
        velocity_radar_mps: [f64; 2],
        covariance_radar_m2ps2: [[f64; 2]; 2],
        yaw_rate_rps: f64,
        mount: &Mount,
        inliers_left_right: [usize; 2],
    ) -> BoresightOutcome {
        let outcome = self.judge(velocity_radar_mps, covariance_radar_m2ps2, yaw_rate_rps, mount);
        let outcome = match outcome {
            BoresightOutcome::Used { .. } if !self.balanced(inliers_left_right) => BoresightOutcome::OneSided,
            o => o,
        };
        match outcome {
            BoresightOutcome::Used {
                correction_rad,
                sigma_rad,
            } => {
                let w = 1.0 / (sigma_rad * sigma_rad);
                self.weighted_sum_rad += w * correction_rad;
                self.weight += w;
                self.stats.used += 1;
            }
            BoresightOutcome::TooSlow => self.stats.too_slow += 1,
            BoresightOutcome::Turning => self.stats.turning += 1,
            BoresightOutcome::OneSided => self.stats.one_sided += 1,
            BoresightOutcome::OutOfRange { .. } => self.stats.out_of_range += 1,
            BoresightOutcome::Invalid => self.stats.invalid += 1,
            BoresightOutcome::Disabled => {}
        }
        outcome
    }

    fn balanced(&self, [left, right]: [usize; 2]) -> bool {
        if self.cfg.min_side_fraction <= 0.0 {
            return true;
        }
        let total = left + right;
        total > 0 && (left.min(right) as f64) >= self.cfg.min_side_fraction * total as f64
    }

    fn judge(&self, v: [f64; 2], p: [[f64; 2]; 2], yaw_rate_rps: f64, mount: &Mount) -> BoresightOutcome {
        if !self.cfg.enabled {
            return BoresightOutcome::Disabled;
        }
        if !(v.iter().chain(p.iter().flatten()).all(|x| x.is_finite()) && yaw_rate_rps.is_finite()) {
            return BoresightOutcome::Invalid;
        }
        let speed = v[0].hypot(v[1]);
        if speed < self.cfg.min_speed_mps {
            return BoresightOutcome::TooSlow;
        }
        if yaw_rate_rps.abs() > self.cfg.max_yaw_rate_rps {
            return BoresightOutcome::Turning;
        }
        // The body velocity of a robot that does not slide: (u, 0) + ω × r, with |.| = the radar's speed.
        let lateral = yaw_rate_rps * mount.x_m;
        let forward_sq = speed * speed - lateral * lateral;
        if forward_sq <= 0.0 {
            return BoresightOutcome::Turning;
        }
        // The radar's forward speed over ground, `v - ω·y_m`, forward or reverse: the one nearer the measured
        // direction through the configured mount.
        let measured_body = mount.radar_to_body_vector(v);
        let expected = [forward_sq.sqrt().copysign(measured_body[0]), lateral];
        let mount_yaw = wrap_angle_rad(expected[1].atan2(expected[0]) - v[1].atan2(v[0]));
        let correction_rad = wrap_angle_rad(mount_yaw - mount.yaw_rad);
        if correction_rad.abs() > self.cfg.max_correction_rad {
            return BoresightOutcome::OutOfRange { correction_rad };
        }
        // Variance of the direction: the covariance across the velocity, over the speed squared.
        let n = [-v[1] / speed, v[0] / speed];
        let across = n[0] * (p[0][0] * n[0] + p[0][1] * n[1]) + n[1] * (p[1][0] * n[0] + p[1][1] * n[1]);
        if !(across.is_finite() && across >= 0.0) {
            return BoresightOutcome::Invalid;
        }
        let sigma_rad = (across.sqrt() / speed).max(self.cfg.min_frame_sigma_rad);
        BoresightOutcome::Used {
            correction_rad,
            sigma_rad,
        }
    }
}

/// The points of `points` marked `Inlier` in `classes` (the same order, as `EgoVelocity::classes`) that lie
/// beyond ±10° of the boresight, on its left and on its right: the last argument of
/// [`BoresightEstimator::observe`].
pub fn side_counts(points: &[crate::RadarPoint], classes: &[crate::PointClass]) -> [usize; 2] {
    // sin 10°
    const SIN_OFF_BORESIGHT: f32 = 0.173_648_18;
    let mut counts = [0usize; 2];
    for (p, c) in points.iter().zip(classes) {
        if *c != crate::PointClass::Inlier {
            continue;
        }
        let r = p.x_m.hypot(p.y_m);
        if !r.is_finite() || r <= 0.0 {
            continue;
        }
        // TI x is to the right of the boresight.
        let s = p.x_m / r;
        if s <= -SIN_OFF_BORESIGHT {
            counts[0] += 1;
        } else if s >= SIN_OFF_BORESIGHT {
            counts[1] += 1;
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The estimate switched on (the default is off).
    fn on() -> BoresightConfig {
        BoresightConfig {
            enabled: true,
            ..BoresightConfig::default()
        }
    }

    const COV: [[f64; 2]; 2] = [[1e-4, 0.0], [0.0, 1e-4]];
    const BAL: [usize; 2] = [10, 10];

    fn turned(v: [f64; 2], by_rad: f64) -> [f64; 2] {
        let (s, c) = by_rad.sin_cos();
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }

    /// The radar's velocity of a body velocity (u, 0) and yaw rate ω through a mount whose true yaw is
    /// `true_yaw`: Rz(-true_yaw)·((u, 0) + ω × r).
    fn radar_velocity(u: f64, w: f64, mount: &Mount, true_yaw: f64) -> [f64; 2] {
        let body = [u - w * mount.y_m, w * mount.x_m];
        turned(body, -true_yaw)
    }

    #[test]
    fn a_turned_mount_is_found_driving_forward_and_in_reverse_and_in_arcs() {
        let mount = Mount {
            x_m: 0.15,
            y_m: -0.05,
            yaw_rad: 0.3,
        };
        for (u, w) in [(0.3, 0.0), (-0.25, 0.0), (0.3, 0.08), (0.2, -0.09)] {
            let mut est = BoresightEstimator::new(on()).unwrap();
            let truth = 0.3 + 1.5f64.to_radians();
            for _ in 0..2000 {
                let out = est.observe(radar_velocity(u, w, &mount, truth), COV, w, &mount, BAL);
                assert!(matches!(out, BoresightOutcome::Used { .. }), "{u} {w}: {out:?}");
            }
            let err = est.correction_rad() - 1.5f64.to_radians();
            assert!(err.abs() < 0.02f64.to_radians(), "u {u} w {w}: error {err}");
        }
    }

    #[test]
    fn standing_turning_and_wild_frames_are_left_out_and_counted() {
        let mount = Mount::default();
        let mut est = BoresightEstimator::new(on()).unwrap();
        assert_eq!(
            est.observe([0.05, 0.0], COV, 0.0, &mount, BAL),
            BoresightOutcome::TooSlow
        );
        assert_eq!(
            est.observe([0.3, 0.0], COV, 0.5, &mount, BAL),
            BoresightOutcome::Turning
        );
        // A fit taken by a person walking across: 30° off.
        let wild = est.observe(turned([0.3, 0.0], 0.5), COV, 0.0, &mount, BAL);
        assert!(matches!(wild, BoresightOutcome::OutOfRange { .. }), "{wild:?}");
        assert_eq!(
            est.observe([f64::NAN, 0.0], COV, 0.0, &mount, BAL),
            BoresightOutcome::Invalid
        );
        let s = est.stats();
        assert_eq!(
            (s.used, s.too_slow, s.turning, s.out_of_range, s.invalid),
            (0, 1, 1, 1, 1)
        );
        assert_eq!(est.correction_rad(), 0.0);
    }

    #[test]
    fn the_prior_holds_the_estimate_until_frames_outweigh_it() {
        let mount = Mount::default();
        let mut est = BoresightEstimator::new(on()).unwrap();
        // One frame of 2° sigma against a 1° prior: a fifth of the way (the defaults are rounded).
        let cfg = est.config().clone();
        let w_frame = cfg.min_frame_sigma_rad.powi(-2);
        let expected = 2f64.to_radians() * w_frame / (w_frame + cfg.prior_sigma_rad.powi(-2));
        est.observe(turned([0.3, 0.0], -2f64.to_radians()), COV, 0.0, &mount, BAL);
        let c = est.correction_rad();
        assert!((c - expected).abs() < 1e-9, "{}", c.to_degrees());
        assert!(
            (c - 0.4f64.to_radians()).abs() < 0.01f64.to_radians(),
            "{}",
            c.to_degrees()
        );
        assert!(est.sigma_rad() < 1f64.to_radians());
    }

    #[test]
    fn noisy_frames_average_to_the_bias() {
        // Each frame's velocity direction scattered by ±4° (uniform, a deterministic sequence).
        let mount = Mount::default();
        let mut est = BoresightEstimator::new(on()).unwrap();
        let bias = -0.7f64.to_radians();
        let mut state = 12345u64;
        for _ in 0..1500 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 8f64.to_radians();
            est.observe(
                turned([0.3, 0.0], bias + r),
                [[4e-4, 0.0], [0.0, 4e-4]],
                0.0,
                &mount,
                BAL,
            );
        }
        // The velocity seen turned by `bias` (its detections are too): the mount is corrected by -bias.
        let err = est.correction_rad() + bias;
        assert!(err.abs() < 0.2f64.to_radians(), "error {}°", err.to_degrees());
    }

    #[test]
    fn frames_whose_inliers_sit_on_one_side_are_left_out_and_counted() {
        let mount = Mount::default();
        let mut est = BoresightEstimator::new(on()).unwrap();
        let v = turned([0.3, 0.0], -1f64.to_radians());
        // 2 of 12 on the left: below a quarter.
        assert_eq!(
            est.observe(v, COV, 0.0, &mount, [2, 10]),
            BoresightOutcome::OneSided
        );
        assert_eq!(
            est.observe(v, COV, 0.0, &mount, [0, 0]),
            BoresightOutcome::OneSided
        );
        assert!(matches!(
            est.observe(v, COV, 0.0, &mount, [3, 9]),
            BoresightOutcome::Used { .. }
        ));
        assert_eq!((est.stats().one_sided, est.stats().used), (2, 1));
        // 0 takes every frame.
        let mut all = BoresightEstimator::new(BoresightConfig {
            enabled: true,
            min_side_fraction: 0.0,
            ..BoresightConfig::default()
        })
        .unwrap();
        assert!(matches!(
            all.observe(v, COV, 0.0, &mount, [0, 0]),
            BoresightOutcome::Used { .. }
        ));
    }

    #[test]
    fn side_counts_takes_inliers_beyond_ten_degrees_by_side() {
        use crate::{PointClass, RadarPoint};
        let at = |az_deg: f32| RadarPoint {
            x_m: 3.0 * az_deg.to_radians().sin(),
            y_m: 3.0 * az_deg.to_radians().cos(),
            z_m: 0.0,
            doppler_mps: 0.0,
            snr_db: 20.0,
        };
        // TI azimuth is positive to the right.
        let points = [at(-30.0), at(-12.0), at(-5.0), at(5.0), at(40.0), at(-50.0)];
        let classes = [
            PointClass::Inlier,
            PointClass::Inlier,
            PointClass::Inlier,
            PointClass::Inlier,
            PointClass::Inlier,
            PointClass::Moving,
        ];
        assert_eq!(side_counts(&points, &classes), [2, 1]);
    }

    #[test]
    fn disabled_corrects_nothing_and_bad_config_is_named() {
        let mut est = BoresightEstimator::new(BoresightConfig::thesis()).unwrap();
        let out = est.observe(turned([0.3, 0.0], 0.03), COV, 0.0, &Mount::default(), BAL);
        assert_eq!(out, BoresightOutcome::Disabled);
        assert_eq!(est.correction_rad(), 0.0);
        let bad = BoresightConfig {
            prior_sigma_rad: 0.0,
            ..BoresightConfig::default()
        };
        assert_eq!(
            BoresightEstimator::new(bad).unwrap_err(),
            BoresightError::InvalidConfig {
                field: "prior_sigma_rad",
                reason: "must be finite and > 0"
            }
        );
    }
}
