//! Radar ego-velocity: the radar's 2D velocity over ground from one frame's Doppler velocities.
//!
//! A static target seen along the unit direction `u` (radar frame) has the Doppler
//! `v_doppler = -(u_x·v_x + u_y·v_y)`, where `v = (v_x, v_y)` is the radar's velocity over ground in the radar
//! frame (x boresight, y left). In the TI azimuth θ (positive right) and for a target in the radar's plane this is
//! `v_doppler = -(v_x cos θ - v_y sin θ)`. `u` is the full 3D unit vector, so a target above or below the plane
//! counts with its `cos(elevation)`; the radar is assumed to have no vertical velocity.
//!
//! [`EgoVelocityMethod::Ransac`] (default, after REVE and Kellner 2013): filters on range, azimuth, elevation and
//! SNR; a zero-velocity test (a quantile of |Doppler| below a threshold gives v = 0); RANSAC over 2-point minimal
//! sets scored with MSAC (all pairs when there are fewer pairs than iterations); least squares on the inliers,
//! refined twice; a covariance from the residuals; refusals when the geometry is degenerate, too few inliers
//! remain or the result is too uncertain. Every point gets a [`PointClass`] the caller reads back by index:
//! a `Moving` point is not static and must not be mapped.
//!
//! [`EgoVelocityMethod::Thesis`]: the 2019 thesis's estimator, the mean of -Doppler over the points within
//! ±0.1 rad of boresight, forward speed only, no outlier handling.
//!
//! Doppler aliasing (targets faster than the chirp's maximum radial velocity wrap around) is not unwrapped: an
//! aliased static point is an outlier like a moving one.

use serde::{Deserialize, Serialize};

use crate::frames::{BodyVelocity, Mount, RadarPoint, radar_to_body_velocity};
use crate::rng::SplitMix64;

/// Which ego-velocity estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EgoVelocityMethod {
    /// RANSAC + least squares over all static detections (default).
    #[default]
    Ransac,
    /// The thesis: mean of -Doppler within ±`thesis_max_azimuth_rad` of boresight, forward speed only.
    Thesis,
}

/// Variance reported for the lateral component by the thesis method, which does not observe it, (m/s)².
/// Large enough that a filter fusing it learns nothing laterally, small enough to keep the algebra well scaled.
pub const THESIS_LATERAL_VARIANCE_M2PS2: f64 = 1.0e6;

/// Parameters of the ego-velocity estimators. Defaults follow REVE where it applies, scaled to the thesis's
/// radar configuration (velocity resolution 0.15 m/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EgoVelocityConfig {
    /// Estimator. Default `ransac`.
    pub method: EgoVelocityMethod,
    /// Doppler bin width of the radar configuration, m/s; the caller takes it from the radar `.cfg`
    /// (the Visualizer header "Radial velocity resolution", or computed from `profileCfg`/`frameCfg`).
    /// Default 0.15 (the thesis's `6843_3d.cfg`).
    pub velocity_resolution_mps: f64,
    /// Inlier threshold on |Doppler residual|, in units of `velocity_resolution_mps`. A static point's Doppler is
    /// quantised to a bin, and on the real AWR1843 (capture `dynmer1.dat`, 16 chirps, static radar) static
    /// clutter lands in the ±1 bins about as often as in bin 0 (FFT leakage picked by the Doppler CFAR), so
    /// the threshold must take in ±1 bin and reject ±2. Default 1.5.
    pub inlier_threshold_bins: f64,
    /// Points closer than this are dropped, metres. Default 0.25.
    pub min_range_m: f64,
    /// Points farther than this are dropped, metres. Default 20.0.
    pub max_range_m: f64,
    /// Points with |azimuth| above this are dropped, radians. Default 1.047 (60°, where the AWR1843BOOST
    /// antenna gain and angle accuracy fall off).
    pub max_azimuth_rad: f64,
    /// Points with |elevation| above this are dropped, radians. Default 0.524 (30°).
    pub max_elevation_rad: f64,
    /// Points with SNR below this are dropped, dB. Default 5.0 (REVE `min_db`).
    pub min_snr_db: f64,
    /// RANSAC iterations (2-point minimal sets). Default 50: with 50 % outliers the chance of never drawing an
    /// all-inlier pair is 0.75⁵⁰ ≈ 6e-7. When a frame has fewer distinct pairs than this, all pairs are tried.
    pub ransac_iterations: usize,
    /// RANSAC scores each point with the weight 1 / (points in its azimuth sector of this width), radians, so a
    /// dense cluster of movers (a walker close to the radar gives dozens of detections within a few degrees)
    /// cannot outvote static points spread over the field of view; 0 scores every point 1. Default 0.1
    /// (about the AWR1843BOOST's azimuth resolution with 8 virtual antennas).
    pub ransac_sector_width_rad: f64,
    /// Fewest points passing the filters to attempt an estimate. Default 4.
    pub min_points: usize,
    /// Fewest inliers to accept an estimate (at least 3, so the residual variance has a degree of freedom).
    /// Default 4.
    pub min_inliers: usize,
    /// The zero-velocity test takes this quantile of |Doppler| over the filtered points. Default 0.6, i.e. it
    /// tolerates 40 % movers in view (REVE uses 0.75, i.e. 25 %).
    pub zero_velocity_quantile: f64,
    /// The zero-velocity test fires when that quantile is below this, m/s. Default 0.05 (REVE
    /// `thresh_zero_velocity`); below one Doppler bin, so it means "that many points sit in the zero bin".
    pub zero_velocity_threshold_mps: f64,
    /// Standard deviation reported per axis when the zero-velocity test fires, m/s. Default 0.025 (REVE).
    pub zero_velocity_sigma_mps: f64,
    /// Added in quadrature to each axis' standard deviation of a RANSAC estimate, m/s (model errors the
    /// residuals do not show: azimuth bias, mount error). Default 0.02.
    pub sigma_offset_mps: f64,
    /// Largest condition number of HᵀH over the inliers before the geometry counts as degenerate. Default 1000.
    pub max_condition_number: f64,
    /// Largest standard deviation on either axis before the estimate is refused, m/s. Default 0.25.
    pub max_sigma_mps: f64,
    /// Thesis method: points with |azimuth| at most this are averaged, radians. Default 0.1.
    pub thesis_max_azimuth_rad: f64,
    /// Thesis method: points closer than this are dropped, metres. Default 0.01.
    pub thesis_min_range_m: f64,
    /// Thesis method: report a zero forward variance, as the thesis did (its covariance was never set).
    /// Default false (the variance of the mean); `EgoVelocityConfig::thesis()` sets it.
    pub thesis_zero_covariance: bool,
    /// Points nearer than this count less in the least-squares fit, by (range / this)², metres (0 = all
    /// alike). Near the robot the static points are mostly floor clutter, whose elevation a 2-TX
    /// (azimuth-only) configuration reports as 0: their Doppler is `v cos(az) cos(el)` with el up to 30° at
    /// 0.3 m from a radar 0.15 m above the floor, which reads the speed up to 13 % low. Default 0.8
    /// (measured, 5 cm cells, `examples/tune.rs`: F1 0.47 -> 0.60 on l_corridor, 0.59 -> 0.66 on office,
    /// 0.62 -> 0.68 on the live demo's hallway log; 0.72 -> 0.66 on the offline hallway). The thesis method
    /// does not use it.
    pub near_weight_range_m: f64,
}

impl Default for EgoVelocityConfig {
    fn default() -> Self {
        Self {
            method: EgoVelocityMethod::Ransac,
            velocity_resolution_mps: 0.15,
            inlier_threshold_bins: 1.5,
            min_range_m: 0.25,
            max_range_m: 20.0,
            max_azimuth_rad: 60f64.to_radians(),
            max_elevation_rad: 30f64.to_radians(),
            min_snr_db: 5.0,
            ransac_iterations: 50,
            ransac_sector_width_rad: 0.1,
            min_points: 4,
            min_inliers: 4,
            zero_velocity_quantile: 0.6,
            zero_velocity_threshold_mps: 0.05,
            zero_velocity_sigma_mps: 0.025,
            sigma_offset_mps: 0.02,
            max_condition_number: 1000.0,
            max_sigma_mps: 0.25,
            thesis_max_azimuth_rad: 0.1,
            thesis_min_range_m: 0.01,
            thesis_zero_covariance: false,
            near_weight_range_m: 0.8,
        }
    }
}

impl EgoVelocityConfig {
    /// The thesis estimator with otherwise default settings.
    pub fn thesis() -> Self {
        Self {
            method: EgoVelocityMethod::Thesis,
            thesis_zero_covariance: true,
            ..Self::default()
        }
    }

    /// The inlier threshold, m/s.
    pub fn inlier_threshold_mps(&self) -> f64 {
        self.inlier_threshold_bins * self.velocity_resolution_mps
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), EgoVelocityError> {
        let positive = [
            ("velocity_resolution_mps", self.velocity_resolution_mps),
            ("inlier_threshold_bins", self.inlier_threshold_bins),
            ("max_range_m", self.max_range_m),
            ("max_azimuth_rad", self.max_azimuth_rad),
            ("max_elevation_rad", self.max_elevation_rad),
            ("zero_velocity_sigma_mps", self.zero_velocity_sigma_mps),
            ("max_condition_number", self.max_condition_number),
            ("max_sigma_mps", self.max_sigma_mps),
            ("thesis_max_azimuth_rad", self.thesis_max_azimuth_rad),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(EgoVelocityError::InvalidConfig {
                    field,
                    reason: "must be finite and > 0",
                });
            }
        }
        let non_negative = [
            ("min_range_m", self.min_range_m),
            ("zero_velocity_threshold_mps", self.zero_velocity_threshold_mps),
            ("sigma_offset_mps", self.sigma_offset_mps),
            ("ransac_sector_width_rad", self.ransac_sector_width_rad),
            ("thesis_min_range_m", self.thesis_min_range_m),
            ("near_weight_range_m", self.near_weight_range_m),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EgoVelocityError::InvalidConfig {
                    field,
                    reason: "must be finite and >= 0",
                });
            }
        }
        if self.min_snr_db.is_nan() {
            return Err(EgoVelocityError::InvalidConfig {
                field: "min_snr_db",
                reason: "must not be NaN",
            });
        }
        if self.min_range_m >= self.max_range_m {
            return Err(EgoVelocityError::InvalidConfig {
                field: "min_range_m",
                reason: "must be < max_range_m",
            });
        }
        if !(0.0..=1.0).contains(&self.zero_velocity_quantile) {
            return Err(EgoVelocityError::InvalidConfig {
                field: "zero_velocity_quantile",
                reason: "must be within [0, 1]",
            });
        }
        if self.ransac_iterations == 0 {
            return Err(EgoVelocityError::InvalidConfig {
                field: "ransac_iterations",
                reason: "must be >= 1",
            });
        }
        if self.min_inliers < 3 {
            return Err(EgoVelocityError::InvalidConfig {
                field: "min_inliers",
                reason: "must be >= 3",
            });
        }
        if self.min_points < 2 {
            return Err(EgoVelocityError::InvalidConfig {
                field: "min_points",
                reason: "must be >= 2",
            });
        }
        Ok(())
    }
}

/// What the estimator made of one detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointClass {
    /// Dropped by a filter (range, azimuth, elevation, SNR, non-finite value): no opinion on its motion.
    #[default]
    Filtered,
    /// Consistent with the estimated ego-velocity: static, safe to map.
    Inlier,
    /// Inconsistent with the estimated ego-velocity: a moving target (or an aliased / ghost Doppler); do not map.
    Moving,
    /// Passed the filters but the estimate was refused, so its motion is unknown.
    Unclassified,
}

/// One frame's ego-velocity estimate.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EgoVelocity {
    /// Velocity of the radar over ground in the radar frame, m/s: `[0]` along the boresight (TI +y), `[1]` to the
    /// left of it (TI -x). The thesis method sets `[1]` to 0.
    pub velocity_radar_mps: [f64; 2],
    /// 2x2 covariance of `velocity_radar_mps`, (m/s)². The thesis method reports
    /// [`THESIS_LATERAL_VARIANCE_M2PS2`] on the lateral axis.
    pub covariance_radar_m2ps2: [[f64; 2]; 2],
    /// One class per input point, same order as the input.
    pub classes: Vec<PointClass>,
    /// Points that passed the filters.
    pub valid_count: usize,
    /// Points classed [`PointClass::Inlier`] (for the thesis method: the points averaged).
    pub inlier_count: usize,
    /// Whether the zero-velocity test fired (velocity is then exactly 0).
    pub zero_velocity: bool,
    /// Condition number of HᵀH over the inliers (1 for the zero-velocity and thesis cases).
    pub condition_number: f64,
    /// Root mean square Doppler residual over the inliers, m/s.
    pub rms_residual_mps: f64,
    /// The estimator that produced this.
    pub method: EgoVelocityMethod,
}

impl EgoVelocity {
    /// The body origin's velocity, given the gyro's yaw rate and the radar mount (see
    /// [`radar_to_body_velocity`]).
    pub fn to_body(&self, yaw_rate_rps: f64, mount: &Mount) -> BodyVelocity {
        radar_to_body_velocity(
            self.velocity_radar_mps,
            self.covariance_radar_m2ps2,
            yaw_rate_rps,
            mount,
        )
    }
}

/// Why no estimate was produced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EgoVelocityError {
    /// A configuration field is out of range.
    #[error("ego-velocity config: `{field}` {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Too few points passed the filters.
    #[error("ego-velocity: only {valid} points passed the filters, {required} required")]
    TooFewPoints {
        /// Points that passed.
        valid: usize,
        /// Required by the config.
        required: usize,
    },
    /// The points do not constrain both velocity components (all at nearly the same azimuth).
    #[error("ego-velocity: degenerate geometry (condition number {condition_number:.3e})")]
    DegenerateGeometry {
        /// Condition number of HᵀH (infinite when no pair of points was usable).
        condition_number: f64,
    },
    /// The best consensus set is too small.
    #[error("ego-velocity: only {inliers} inliers of {valid} points, {required} required")]
    TooFewInliers {
        /// Size of the best consensus set.
        inliers: usize,
        /// Points that passed the filters.
        valid: usize,
        /// Required by the config.
        required: usize,
    },
    /// The estimate's standard deviation exceeds `max_sigma_mps`.
    #[error("ego-velocity: standard deviation {sigma_mps:.3} m/s exceeds the limit {limit_mps:.3} m/s")]
    TooUncertain {
        /// The larger axis' standard deviation.
        sigma_mps: f64,
        /// The configured limit.
        limit_mps: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct Row {
    ux: f64,
    uy: f64,
    doppler_mps: f64,
    index: usize,
    /// RANSAC score weight (1 / points in the azimuth sector).
    weight: f64,
    sector: usize,
    /// Least-squares weight (see `EgoVelocityConfig::near_weight_range_m`).
    ls_weight: f64,
}

/// Normal equations of a 2-unknown least squares problem.
#[derive(Debug, Clone, Copy, Default)]
struct Normal {
    a00: f64,
    a01: f64,
    a11: f64,
    b0: f64,
    b1: f64,
    n: usize,
}

impl Normal {
    fn add(&mut self, r: &Row) {
        let (y, w) = (-r.doppler_mps, r.ls_weight);
        self.a00 += w * r.ux * r.ux;
        self.a01 += w * r.ux * r.uy;
        self.a11 += w * r.uy * r.uy;
        self.b0 += w * r.ux * y;
        self.b1 += w * r.uy * y;
        self.n += 1;
    }

    /// Condition number of the symmetric 2x2 matrix (ratio of eigenvalues).
    fn condition_number(&self) -> f64 {
        let tr = self.a00 + self.a11;
        let det = self.a00 * self.a11 - self.a01 * self.a01;
        let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
        let (hi, lo) = (0.5 * tr + disc, 0.5 * tr - disc);
        if lo <= 0.0 { f64::INFINITY } else { hi / lo }
    }

    /// `(solution, inverse of HᵀH)`.
    fn solve(&self) -> Option<([f64; 2], [[f64; 2]; 2])> {
        let det = self.a00 * self.a11 - self.a01 * self.a01;
        if !(det.is_finite() && det > 0.0) {
            return None;
        }
        let inv = [
            [self.a11 / det, -self.a01 / det],
            [-self.a01 / det, self.a00 / det],
        ];
        let v = [
            inv[0][0] * self.b0 + inv[0][1] * self.b1,
            inv[1][0] * self.b0 + inv[1][1] * self.b1,
        ];
        Some((v, inv))
    }
}

fn residual(r: &Row, v: [f64; 2]) -> f64 {
    // measured Doppler - predicted Doppler
    r.doppler_mps + (r.ux * v[0] + r.uy * v[1])
}

/// Smallest |det| of a 2-point minimal set (= |sin| of the angle between the two directions); closer pairs
/// amplify Doppler noise by more than 1/0.05 = 20 and are skipped.
const MIN_PAIR_DET: f64 = 0.05;

/// Reusable ego-velocity estimator: holds its config and scratch buffers, so a frame costs no allocation once
/// the buffers have grown to the largest frame seen.
#[derive(Debug, Clone)]
pub struct EgoVelocityEstimator {
    cfg: EgoVelocityConfig,
    rows: Vec<Row>,
    scratch: Vec<f64>,
    sector_counts: Vec<u32>,
}

impl EgoVelocityEstimator {
    /// An estimator for `cfg` (validated).
    pub fn new(cfg: EgoVelocityConfig) -> Result<Self, EgoVelocityError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            rows: Vec::new(),
            scratch: Vec::new(),
            sector_counts: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EgoVelocityConfig {
        &self.cfg
    }

    /// Estimate one frame. `seed` seeds RANSAC's PRNG (pass the frame number so live and replay agree).
    pub fn estimate(&mut self, points: &[RadarPoint], seed: u64) -> Result<EgoVelocity, EgoVelocityError> {
        let mut out = EgoVelocity::default();
        self.estimate_into(points, seed, &mut out)?;
        Ok(out)
    }

    /// Like [`estimate`](Self::estimate) but reuses `out` (its `classes` buffer in particular). On error,
    /// `out.classes` still says which points were filtered (the rest are `Unclassified`) and the other fields
    /// are reset to their defaults.
    pub fn estimate_into(
        &mut self,
        points: &[RadarPoint],
        seed: u64,
        out: &mut EgoVelocity,
    ) -> Result<(), EgoVelocityError> {
        let mut classes = std::mem::take(&mut out.classes);
        classes.clear();
        classes.resize(points.len(), PointClass::Filtered);
        *out = EgoVelocity {
            method: self.cfg.method,
            ..EgoVelocity::default()
        };
        let result = match self.cfg.method {
            EgoVelocityMethod::Ransac => self.ransac(points, seed, &mut classes, out),
            EgoVelocityMethod::Thesis => self.thesis(points, &mut classes, out),
        };
        if result.is_err() {
            *out = EgoVelocity {
                method: self.cfg.method,
                ..EgoVelocity::default()
            };
            for c in classes.iter_mut() {
                if *c != PointClass::Filtered {
                    *c = PointClass::Unclassified;
                }
            }
        }
        out.classes = classes;
        result
    }

    fn passes_filters(&self, p: &RadarPoint) -> bool {
        let finite = [p.x_m, p.y_m, p.z_m, p.doppler_mps, p.snr_db]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return false;
        }
        let range = p.range_m();
        range >= self.cfg.min_range_m
            && range <= self.cfg.max_range_m
            && p.azimuth_rad().abs() <= self.cfg.max_azimuth_rad
            && p.elevation_rad().abs() <= self.cfg.max_elevation_rad
            && f64::from(p.snr_db) >= self.cfg.min_snr_db
    }

    fn ransac(
        &mut self,
        points: &[RadarPoint],
        seed: u64,
        classes: &mut [PointClass],
        out: &mut EgoVelocity,
    ) -> Result<(), EgoVelocityError> {
        let cfg = &self.cfg;
        self.rows.clear();
        for (index, p) in points.iter().enumerate() {
            if !self.passes_filters(p) {
                continue;
            }
            let [x, y, z] = p.position_radar_m();
            let range = (x * x + y * y + z * z).sqrt();
            let sector = if cfg.ransac_sector_width_rad > 0.0 {
                // |azimuth| <= max_azimuth_rad, so this stays below the sector count computed below.
                ((p.azimuth_rad() + cfg.max_azimuth_rad) / cfg.ransac_sector_width_rad)
                    .floor()
                    .max(0.0) as usize
            } else {
                0
            };
            self.rows.push(Row {
                ux: x / range,
                uy: y / range,
                doppler_mps: f64::from(p.doppler_mps),
                index,
                weight: 1.0,
                sector,
                ls_weight: if cfg.near_weight_range_m > 0.0 {
                    (range / cfg.near_weight_range_m).min(1.0).powi(2)
                } else {
                    1.0
                },
            });
            if let Some(c) = classes.get_mut(index) {
                *c = PointClass::Unclassified;
            }
        }
        let n = self.rows.len();
        out.valid_count = n;
        if n < cfg.min_points {
            return Err(EgoVelocityError::TooFewPoints {
                valid: n,
                required: cfg.min_points,
            });
        }
        let thr = cfg.inlier_threshold_mps();
        if cfg.ransac_sector_width_rad > 0.0 {
            let sectors = (2.0 * cfg.max_azimuth_rad / cfg.ransac_sector_width_rad).ceil() as usize + 1;
            self.sector_counts.clear();
            self.sector_counts.resize(sectors.min(1 << 16), 0);
            let last = self.sector_counts.len() - 1;
            for r in self.rows.iter_mut() {
                r.sector = r.sector.min(last);
                if let Some(c) = self.sector_counts.get_mut(r.sector) {
                    *c += 1;
                }
            }
            for r in self.rows.iter_mut() {
                r.weight = 1.0 / f64::from(self.sector_counts.get(r.sector).copied().unwrap_or(1).max(1));
            }
        }

        // Zero-velocity test.
        self.scratch.clear();
        self.scratch.extend(self.rows.iter().map(|r| r.doppler_mps.abs()));
        let k = ((cfg.zero_velocity_quantile * (n - 1) as f64).round() as usize).min(n - 1);
        let (_, q, _) = self.scratch.select_nth_unstable_by(k, f64::total_cmp);
        if *q < cfg.zero_velocity_threshold_mps {
            let mut inliers = 0;
            let mut sum_sq = 0.0;
            for r in &self.rows {
                let is_inlier = r.doppler_mps.abs() < thr;
                if is_inlier {
                    inliers += 1;
                    sum_sq += r.doppler_mps * r.doppler_mps;
                }
                set_class(classes, r.index, is_inlier);
            }
            let var = cfg.zero_velocity_sigma_mps * cfg.zero_velocity_sigma_mps;
            out.velocity_radar_mps = [0.0, 0.0];
            out.covariance_radar_m2ps2 = [[var, 0.0], [0.0, var]];
            out.inlier_count = inliers;
            out.zero_velocity = true;
            out.condition_number = 1.0;
            out.rms_residual_mps = if inliers > 0 {
                (sum_sq / inliers as f64).sqrt()
            } else {
                0.0
            };
            return Ok(());
        }

        // RANSAC over 2-point minimal sets, MSAC score.
        let thr_sq = thr * thr;
        let rows = &self.rows;
        let score = |v: [f64; 2]| -> f64 {
            rows.iter()
                .map(|r| {
                    let e = residual(r, v);
                    r.weight * (e * e).min(thr_sq)
                })
                .sum()
        };
        let pair_solution = |i: usize, j: usize| -> Option<[f64; 2]> {
            let (a, b) = (rows.get(i)?, rows.get(j)?);
            let det = a.ux * b.uy - a.uy * b.ux;
            if det.abs() < MIN_PAIR_DET {
                return None;
            }
            let vx = (-a.doppler_mps * b.uy + b.doppler_mps * a.uy) / det;
            let vy = (-a.ux * b.doppler_mps + b.ux * a.doppler_mps) / det;
            Some([vx, vy])
        };
        let mut best: Option<([f64; 2], f64)> = None;
        let mut consider = |v: [f64; 2]| {
            let s = score(v);
            if best.is_none_or(|(_, bs)| s < bs) {
                best = Some((v, s));
            }
        };
        let pairs = n.saturating_mul(n - 1) / 2;
        if pairs <= cfg.ransac_iterations {
            for i in 0..n {
                for j in (i + 1)..n {
                    if let Some(v) = pair_solution(i, j) {
                        consider(v);
                    }
                }
            }
        } else {
            let mut rng = SplitMix64::new(seed);
            for _ in 0..cfg.ransac_iterations {
                let i = rng.below(n);
                let mut j = rng.below(n - 1);
                if j >= i {
                    j += 1;
                }
                if let Some(v) = pair_solution(i, j) {
                    consider(v);
                }
            }
        }
        let Some((mut v, _)) = best else {
            return Err(EgoVelocityError::DegenerateGeometry {
                condition_number: f64::INFINITY,
            });
        };

        // Least squares on the inliers, refined: re-select the inliers with the new solution and solve again.
        let mut normal = Normal::default();
        let mut inv = [[0.0; 2]; 2];
        for _ in 0..3 {
            let mut next = Normal::default();
            for r in rows.iter().filter(|r| residual(r, v).abs() < thr) {
                next.add(r);
            }
            if next.n < cfg.min_inliers {
                return Err(EgoVelocityError::TooFewInliers {
                    inliers: next.n,
                    valid: n,
                    required: cfg.min_inliers,
                });
            }
            let cond = next.condition_number();
            if cond > cfg.max_condition_number {
                return Err(EgoVelocityError::DegenerateGeometry {
                    condition_number: cond,
                });
            }
            let Some((sol, i)) = next.solve() else {
                return Err(EgoVelocityError::DegenerateGeometry {
                    condition_number: cond,
                });
            };
            let same_set = next.n == normal.n;
            v = sol;
            inv = i;
            normal = next;
            if same_set {
                break;
            }
        }

        let mut sum_sq = 0.0;
        let mut inliers = 0usize;
        for r in rows {
            let e = residual(r, v);
            let is_inlier = e.abs() < thr;
            if is_inlier {
                sum_sq += e * e;
                inliers += 1;
            }
            set_class(classes, r.index, is_inlier);
        }
        // Residual variance, floored at the Doppler quantisation noise (a uniform bin: res²/12), so frames whose
        // inliers all fall in the same bins do not claim a perfect fit.
        let dof = inliers.saturating_sub(2).max(1) as f64;
        let quant_var = cfg.velocity_resolution_mps * cfg.velocity_resolution_mps / 12.0;
        let sigma2 = (sum_sq / dof).max(quant_var);
        let off2 = cfg.sigma_offset_mps * cfg.sigma_offset_mps;
        let cov = [
            [sigma2 * inv[0][0] + off2, sigma2 * inv[0][1]],
            [sigma2 * inv[1][0], sigma2 * inv[1][1] + off2],
        ];
        let sigma_max = cov[0][0].max(cov[1][1]).sqrt();
        if sigma_max.is_nan() || sigma_max > cfg.max_sigma_mps {
            return Err(EgoVelocityError::TooUncertain {
                sigma_mps: sigma_max,
                limit_mps: cfg.max_sigma_mps,
            });
        }
        out.velocity_radar_mps = v;
        out.covariance_radar_m2ps2 = cov;
        out.inlier_count = inliers;
        out.zero_velocity = false;
        out.condition_number = normal.condition_number();
        out.rms_residual_mps = (sum_sq / inliers.max(1) as f64).sqrt();
        Ok(())
    }

    fn thesis(
        &mut self,
        points: &[RadarPoint],
        classes: &mut [PointClass],
        out: &mut EgoVelocity,
    ) -> Result<(), EgoVelocityError> {
        let cfg = &self.cfg;
        let (mut n, mut sum, mut sum_sq) = (0usize, 0.0f64, 0.0f64);
        for (index, p) in points.iter().enumerate() {
            let finite = [p.x_m, p.y_m, p.doppler_mps].iter().all(|v| v.is_finite());
            // The thesis used the 2D range and azimuth (gtrack_cartesian2spherical in 2D mode).
            let (x, y) = (f64::from(p.x_m), f64::from(p.y_m));
            let range_2d = (x * x + y * y).sqrt();
            if !finite
                || range_2d <= cfg.thesis_min_range_m
                || p.azimuth_rad().abs() > cfg.thesis_max_azimuth_rad
            {
                continue;
            }
            let v = -f64::from(p.doppler_mps);
            n += 1;
            sum += v;
            sum_sq += v * v;
            if let Some(c) = classes.get_mut(index) {
                *c = PointClass::Inlier;
            }
        }
        out.valid_count = n;
        if n == 0 {
            return Err(EgoVelocityError::TooFewPoints {
                valid: 0,
                required: 1,
            });
        }
        let mean = sum / n as f64;
        let sample_var = if n > 1 {
            ((sum_sq - n as f64 * mean * mean) / (n - 1) as f64).max(0.0)
        } else {
            0.0
        };
        let quant_var = cfg.velocity_resolution_mps * cfg.velocity_resolution_mps / 12.0;
        let var_mean = sample_var.max(quant_var) / n as f64 + cfg.sigma_offset_mps * cfg.sigma_offset_mps;
        // The thesis published its twist with the covariance never set (all zero; robot_localization then
        // floors it at 1e-9 and trusts every frame's mean): `thesis_zero_covariance` reproduces that.
        let var_forward = if cfg.thesis_zero_covariance { 0.0 } else { var_mean };
        out.velocity_radar_mps = [mean, 0.0];
        out.covariance_radar_m2ps2 = [[var_forward, 0.0], [0.0, THESIS_LATERAL_VARIANCE_M2PS2]];
        out.inlier_count = n;
        out.zero_velocity = false;
        out.condition_number = 1.0;
        out.rms_residual_mps = sample_var.sqrt();
        Ok(())
    }
}

fn set_class(classes: &mut [PointClass], index: usize, inlier: bool) {
    if let Some(c) = classes.get_mut(index) {
        *c = if inlier {
            PointClass::Inlier
        } else {
            PointClass::Moving
        };
    }
}

/// One-shot convenience: validate `cfg`, build an [`EgoVelocityEstimator`] and estimate one frame.
/// `seed` seeds RANSAC (pass the frame number). Allocates; a loop should keep an estimator instead.
pub fn estimate_ego_velocity(
    points: &[RadarPoint],
    cfg: &EgoVelocityConfig,
    seed: u64,
) -> Result<EgoVelocity, EgoVelocityError> {
    EgoVelocityEstimator::new(cfg.clone())?.estimate(points, seed)
}
