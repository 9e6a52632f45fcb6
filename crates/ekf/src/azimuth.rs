//! The array's angle error as a function of the angle, estimated online from the Doppler of static points
//! while the robot drives straight.
//!
//! The out-of-box demo's angle FFT reports `Wx = sin(azimuth)` (times the cosine of the elevation) on a
//! grid of 64 bins, and an array whose per-channel phases are off (`compRangeBiasAndRxChanPhase` left at
//! unity, as the shipped `.cfg` has it) moves the FFT's peak by an amount that depends on where the target
//! is: on the simulator's ensemble from 0.05° near the boresight to 1.7° at 60-70° on the same board. A
//! single boresight yaw ([`crate::BoresightEstimator`]) cannot correct both ends, and the map's walls are
//! drawn from both.
//!
//! The Doppler FFT measures each static point's radial velocity independently of its angle. A
//! differential drive does not slide sideways, so while it drives straight the radar's velocity points along
//! a known direction `ê` (the configured mount, the lever arm's `ω × r`), and a static point at true
//! `Wx_true` reads `d = -s·(ê · u(Wx_true))`. This estimator models
//!
//! ```text
//! Wx_true = Wx + g(Wx),   g(w) = a0 + a1·w + … + an·wⁿ
//! ```
//!
//! and fits the coefficients by Gauss-Newton least squares over every inlier of every straight frame, with
//! each frame's speed `s` a nuisance parameter marginalised out (its fitted speed is only the
//! linearisation point), and a zero-mean Gaussian prior on the coefficients. The sensitivity of the
//! Doppler to `Wx` is `s·tan(azimuth)`: the wide angles carry the fit, and near the boresight the
//! polynomial's continuity carries it over. What `g` absorbs is every rotation between the reported angle
//! and the body's forward axis, a mount turned on the robot included.
//!
//! Pure and deterministic: the same frames give the same coefficients.
//!
//! ```
//! use ekf::{AzimuthCalibrationConfig, AzimuthCalibrator, PointClass, RadarPoint};
//!
//! let mut cal = AzimuthCalibrator::new(AzimuthCalibrationConfig::default()).unwrap();
//! // A board that reports every angle 0.02 too far right in sin(azimuth) (about 1.1° at the boresight),
//! // driving straight ahead at 0.3 m/s past static points at -60°..60°.
//! let (speed, shift) = (0.3, 0.02);
//! let mut points = Vec::new();
//! for k in 0..=24 {
//!     let w_true = -0.85 + 1.7 * f64::from(k) / 24.0;
//!     let (x, y) = (3.0 * w_true, 3.0 * (1.0 - w_true * w_true).sqrt());
//!     let doppler = -speed * y / 3.0;
//!     points.push(RadarPoint {
//!         x_m: (x + 3.0 * shift) as f32,
//!         y_m: (9.0f64 - (x + 3.0 * shift).powi(2)).sqrt() as f32,
//!         z_m: 0.0,
//!         doppler_mps: doppler as f32,
//!         snr_db: 20.0,
//!     });
//! }
//! let classes = vec![PointClass::Inlier; points.len()];
//! for _ in 0..200 {
//!     cal.observe(&points, &classes, speed, [1.0, 0.0], 0.0, 0.06);
//! }
//! // It takes the shift back out: the reported 0.02 reads as 0.0.
//! assert!(cal.correct(0.02).abs() < 0.002);
//! ```

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::ego::PointClass;
use crate::frames::RadarPoint;

/// The largest polynomial degree [`AzimuthCalibrator`] takes.
pub const MAX_AZIMUTH_DEGREE: usize = 5;

/// Parameters of [`AzimuthCalibrator`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AzimuthCalibrationConfig {
    /// Estimate the angle error and correct every detection by it. Default true (the thesis preset: false).
    pub enabled: bool,
    /// Degree of the polynomial `g(Wx)`, 0 (a constant shift in `Wx`) to 5. Default 0: a constant shift
    /// in `Wx` is what a phase gradient across the array gives (twice the boresight's error at 60°), and on
    /// the simulator's sensor-model ensemble it beat 2 (its `Wx²` term) on the mean and the worst models
    /// (crates/daemon/NOTES.md, session 15). With `pair_sides` only the even powers are measured.
    pub degree: usize,
    /// Frames slower than this are left out (the Doppler's angle sensitivity is `s·tan(az)`), m/s. Default
    /// 0.1.
    pub min_speed_mps: f64,
    /// Frames turning faster than this are left out (wheel scrub moves the velocity's direction), rad/s.
    /// Default 0.05.
    pub max_yaw_rate_rps: f64,
    /// A point whose Doppler is farther than this many Doppler bins from the model's is left out (a
    /// multipath image the ego-velocity fit let through, a mover at a static point's speed). Default 1.
    pub max_residual_bins: f64,
    /// Points with `|Wx|` beyond this are left out (the grid's last bins fold). Default 0.95.
    pub max_abs_wx: f64,
    /// Points nearer than this are left out (the lever arm is not in the point's line of sight), m. Default
    /// 0.3.
    pub min_range_m: f64,
    /// Standard deviation of the zero-mean prior on each coefficient (in `Wx`). Default 0.03 (about 1.7° at
    /// the boresight).
    pub prior_sigma: f64,
    /// The correction never goes farther than this from the reported `Wx`. Default 0.06 (3.4° at the
    /// boresight; the ensemble's worst board is within 2°).
    pub max_correction: f64,
    /// Fewer inliers than this in a frame: the frame is left out. Default 8.
    pub min_points: usize,
    /// One frame's shift at the boresight is never trusted more than this (standard deviation, in `Wx`): its
    /// points' errors are not independent (the Doppler grid's rounding at a steady speed, one wall's
    /// elevation), and a frame of 300 points would otherwise outweigh the prior at once. 0: as the points
    /// say. Default 0: 0.1 (with the prior at 0.03 or 0.015) took less of the first seconds' scene on the
    /// nominal radar and lost on the sensor-model ensemble's mean and worst models (crates/daemon/NOTES.md).
    pub min_frame_sigma: f64,
    /// Apply the polynomial's odd powers of `Wx` too. They turn the two sides of the boresight opposite
    /// ways, which changes the Doppler the same way on both sides, as a speed error, the Doppler grid's
    /// rounding at a steady speed and a target's elevation do: the fit keeps them to soak those up, and by
    /// default does not apply them. Default false.
    pub apply_odd: bool,
    /// Compare the two sides of the boresight only: each frame's points are grouped by `|Wx|` (the angle
    /// FFT's bins) and each group's mean Doppler is taken out, so only a left-right difference at the same
    /// reported angle counts. A scene seen more on one side then does not turn the even errors into a
    /// rotation. The odd powers cannot be measured this way (they stay at 0). Default true.
    pub pair_sides: bool,
    /// A saved estimate ([`AzimuthCalibrationState`], the last run's) is never trusted more than this
    /// (standard deviation of the shift at the boresight, in `Wx`): its information is scaled down to it,
    /// so that a board turned on its mount since is followed within a run. Default 0.01 (0.6°): on the
    /// simulator's sensor-model ensemble, runs started from a calibration learnt in another world scored
    /// best with it (0.0025, 0.005, 0.015, 0.02 lost on the mean or the worst models; crates/daemon/NOTES.md).
    pub carried_min_sigma: f64,
    /// How long the map remembers the correction it was drawn with, s: a scan matched against cells drawn
    /// before the correction moved is turned back by the difference with the correction low-passed over
    /// this time (the caller's job; the calibrator only validates it). The correction moves most in a run's
    /// first seconds, from nothing to the board's error; without the memory a scan match reads that move as
    /// the robot's heading, and in a corridor nothing takes it out again. 0: the map is taken as drawn with
    /// the correction in use. Default 10: on the simulator's sensor-model ensemble 10 s raised the mean
    /// and the worst models over 0, 4, 7, 15 and 25 (crates/daemon/NOTES.md, issue 19). The daemon uses it
    /// only in a run that starts from nothing: one that starts from a saved estimate
    /// ([`AzimuthCalibrator::start_from`]) moves by noise alone, and the ensemble and a turned board's
    /// second run did as well or better without it.
    pub map_memory_s: f64,
}

impl Default for AzimuthCalibrationConfig {
    fn default() -> Self {
        AzimuthCalibrationConfig {
            enabled: true,
            degree: 0,
            min_speed_mps: 0.1,
            max_yaw_rate_rps: 0.05,
            max_residual_bins: 1.0,
            max_abs_wx: 0.95,
            min_range_m: 0.3,
            prior_sigma: 0.03,
            max_correction: 0.06,
            min_points: 8,
            min_frame_sigma: 0.0,
            apply_odd: false,
            pair_sides: true,
            carried_min_sigma: 0.01,
            map_memory_s: 10.0,
        }
    }
}

impl AzimuthCalibrationConfig {
    /// The thesis preset: no estimate (the thesis used the angles as reported).
    pub fn thesis() -> Self {
        AzimuthCalibrationConfig {
            enabled: false,
            ..AzimuthCalibrationConfig::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), AzimuthCalibrationError> {
        if self.degree > MAX_AZIMUTH_DEGREE {
            return Err(AzimuthCalibrationError::InvalidConfig {
                field: "degree",
                reason: "must be at most 5",
            });
        }
        for (field, v) in [
            ("min_speed_mps", self.min_speed_mps),
            ("max_yaw_rate_rps", self.max_yaw_rate_rps),
            ("max_residual_bins", self.max_residual_bins),
            ("prior_sigma", self.prior_sigma),
            ("max_correction", self.max_correction),
            ("carried_min_sigma", self.carried_min_sigma),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(AzimuthCalibrationError::InvalidConfig {
                    field,
                    reason: "must be finite and > 0",
                });
            }
        }
        if !(self.max_abs_wx.is_finite() && self.max_abs_wx > 0.0 && self.max_abs_wx < 1.0) {
            return Err(AzimuthCalibrationError::InvalidConfig {
                field: "max_abs_wx",
                reason: "must be in (0, 1)",
            });
        }
        if !(self.min_frame_sigma.is_finite() && self.min_frame_sigma >= 0.0) {
            return Err(AzimuthCalibrationError::InvalidConfig {
                field: "min_frame_sigma",
                reason: "must be finite and >= 0",
            });
        }
        if !(self.map_memory_s.is_finite() && (0.0..=600.0).contains(&self.map_memory_s)) {
            return Err(AzimuthCalibrationError::InvalidConfig {
                field: "map_memory_s",
                reason: "must be in [0, 600]",
            });
        }
        if !(self.min_range_m.is_finite() && self.min_range_m >= 0.0) {
            return Err(AzimuthCalibrationError::InvalidConfig {
                field: "min_range_m",
                reason: "must be finite and >= 0",
            });
        }
        Ok(())
    }
}

/// Why an [`AzimuthCalibrator`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AzimuthCalibrationError {
    /// A parameter is out of range.
    #[error("{field}: {reason}")]
    InvalidConfig {
        field: &'static str,
        reason: &'static str,
    },
    /// A saved estimate does not fit this configuration or is not a number.
    #[error("saved estimate: {0}")]
    BadState(String),
}

/// The estimate as it is saved between runs and recorded with a log ([`AzimuthCalibrator::state`],
/// [`AzimuthCalibrator::start_from`]): the accumulated least-squares information, so that the next run goes
/// on from it as if its frames had come first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AzimuthCalibrationState {
    /// The polynomial's degree it was fitted with.
    pub degree: usize,
    /// The coefficients `a0..an` of `g` (in `Wx`) the information gave with the prior; `a0` is the shift at
    /// the boresight. For reading: [`AzimuthCalibrator::start_from`] solves the information again.
    pub coefficients: Vec<f64>,
    /// The information matrix, row by row (`(degree+1)²` values; the prior's not included).
    pub information: Vec<f64>,
    /// The information vector (`degree+1` values).
    pub vector: Vec<f64>,
    /// Frames that went into it, over every run.
    pub frames_used: u64,
    /// Points those frames gave.
    pub points_used: u64,
}

impl AzimuthCalibrationState {
    /// The correction at the boresight, degrees (TI sign: positive turns a detection to the right), for
    /// people reading a summary.
    pub fn correction_at_boresight_deg(&self) -> f64 {
        self.coefficients
            .first()
            .copied()
            .unwrap_or(0.0)
            .clamp(-1.0, 1.0)
            .asin()
            .to_degrees()
    }
}

/// What one frame did to the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AzimuthOutcome {
    /// Used, with this many points.
    Used { points: usize },
    /// The estimate is off.
    Disabled,
    /// Slower than `min_speed_mps`.
    TooSlow,
    /// Turning faster than `max_yaw_rate_rps`.
    Turning,
    /// Fewer than `min_points` points passed.
    TooFewPoints,
}

/// Counters of [`AzimuthCalibrator`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AzimuthStats {
    /// Frames that updated the estimate.
    pub frames_used: u64,
    /// Points those frames gave.
    pub points_used: u64,
    /// Frames left out: too slow.
    pub too_slow: u64,
    /// Frames left out: turning.
    pub turning: u64,
    /// Frames left out: too few points.
    pub too_few_points: u64,
    /// Points left out because their Doppler was farther than `max_residual_bins` from the model's.
    pub points_gated: u64,
}

/// The online angle-error estimate (see the module docs).
#[derive(Debug, Clone)]
pub struct AzimuthCalibrator {
    cfg: AzimuthCalibrationConfig,
    /// Information matrix of the coefficients (the prior's not included).
    info: DMatrix<f64>,
    /// Information vector (in absolute coefficients).
    vector: DVector<f64>,
    coeffs: Vec<f64>,
    stats: AzimuthStats,
    /// The frame's points, reused.
    rows: Vec<Row>,
    /// Frames and points of the saved estimate it started from.
    frames_before: u64,
    points_before: u64,
}

/// Bins per unit of `|Wx|` that pair the two sides: the demo's 64-point angle FFT reports `Wx = k/32`.
const PAIR_BINS_PER_UNIT_WX: f64 = 32.0;

/// One point of a frame, linearised.
#[derive(Debug, Clone, Copy)]
struct Row {
    /// Its `|Wx|` bin.
    pair: i32,
    /// Right of the boresight.
    right: bool,
    /// Doppler residual, m/s.
    r: f64,
    /// ∂Doppler/∂speed.
    d_ds: f64,
    /// ∂Doppler/∂coefficients.
    h: [f64; MAX_AZIMUTH_DEGREE + 1],
}

impl AzimuthCalibrator {
    /// A calibrator with no frames yet (`g = 0`).
    pub fn new(cfg: AzimuthCalibrationConfig) -> Result<Self, AzimuthCalibrationError> {
        cfg.validate()?;
        let n = cfg.degree + 1;
        Ok(AzimuthCalibrator {
            info: DMatrix::zeros(n, n),
            vector: DVector::zeros(n),
            coeffs: vec![0.0; n],
            cfg,
            stats: AzimuthStats::default(),
            rows: Vec::new(),
            frames_before: 0,
            points_before: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AzimuthCalibrationConfig {
        &self.cfg
    }

    /// The estimate so far, to save and to start the next run from.
    pub fn state(&self) -> AzimuthCalibrationState {
        AzimuthCalibrationState {
            degree: self.cfg.degree,
            coefficients: self.coeffs.clone(),
            information: self.info.transpose().iter().copied().collect(),
            vector: self.vector.iter().copied().collect(),
            frames_used: self.frames_before + self.stats.frames_used,
            points_used: self.points_before + self.stats.points_used,
        }
    }

    /// Starts from a saved estimate (before the first frame; it replaces whatever was accumulated). Its
    /// information is scaled down so that the shift at the boresight is trusted no more than
    /// `carried_min_sigma`. A state of another degree, or one that is not finite, is refused and the
    /// estimate left as it was.
    pub fn start_from(&mut self, state: &AzimuthCalibrationState) -> Result<(), AzimuthCalibrationError> {
        let n = self.cfg.degree + 1;
        if state.degree != self.cfg.degree {
            return Err(AzimuthCalibrationError::BadState(format!(
                "fitted with degree {}, configured {}",
                state.degree, self.cfg.degree
            )));
        }
        if state.information.len() != n * n || state.vector.len() != n {
            return Err(AzimuthCalibrationError::BadState(format!(
                "{} information values and {} vector values for degree {} (need {} and {n})",
                state.information.len(),
                state.vector.len(),
                state.degree,
                n * n
            )));
        }
        if !state
            .information
            .iter()
            .chain(&state.vector)
            .all(|x| x.is_finite())
        {
            return Err(AzimuthCalibrationError::BadState("a value is not finite".into()));
        }
        let info = DMatrix::from_row_slice(n, n, &state.information);
        if (0..n).any(|i| info[(i, i)] < 0.0)
            || (&info - info.transpose()).abs().max() > 1e-6 * info.abs().max().max(1.0)
        {
            return Err(AzimuthCalibrationError::BadState(
                "the information matrix is not symmetric with a non-negative diagonal".into(),
            ));
        }
        let cap = 1.0 / (self.cfg.carried_min_sigma * self.cfg.carried_min_sigma);
        let k = if info[(0, 0)] > cap {
            cap / info[(0, 0)]
        } else {
            1.0
        };
        let previous = (self.info.clone(), self.vector.clone(), self.coeffs.clone());
        self.info = info * k;
        self.vector = DVector::from_column_slice(&state.vector) * k;
        if !self.solve() {
            (self.info, self.vector, self.coeffs) = previous;
            return Err(AzimuthCalibrationError::BadState(
                "the information matrix is not positive definite".into(),
            ));
        }
        self.frames_before = state.frames_used;
        self.points_before = state.points_used;
        Ok(())
    }

    /// The coefficients from the information so far and the prior; false (and the coefficients kept) when
    /// the system cannot be solved.
    fn solve(&mut self) -> bool {
        let n = self.coeffs.len();
        let prior = 1.0 / (self.cfg.prior_sigma * self.cfg.prior_sigma);
        let mut a = self.info.clone();
        for i in 0..n {
            a[(i, i)] += prior;
        }
        if let Some(chol) = a.cholesky() {
            let sol = chol.solve(&self.vector);
            if sol.iter().all(|x| x.is_finite()) {
                self.coeffs = sol.iter().copied().collect();
                return true;
            }
        }
        false
    }

    /// The counters.
    pub fn stats(&self) -> AzimuthStats {
        self.stats
    }

    /// The posterior standard deviation of `a0` (the shift at the boresight, in `Wx`).
    pub fn sigma0(&self) -> f64 {
        let n = self.coeffs.len();
        let prior = 1.0 / (self.cfg.prior_sigma * self.cfg.prior_sigma);
        let mut a = self.info.clone();
        for i in 0..n {
            a[(i, i)] += prior;
        }
        a.try_inverse()
            .map(|inv| inv[(0, 0)].max(0.0).sqrt())
            .unwrap_or(self.cfg.prior_sigma)
    }

    /// The coefficients `a0..an` of `g`.
    pub fn coefficients(&self) -> &[f64] {
        &self.coeffs
    }

    /// `g(wx)` as applied (the odd powers only with `apply_odd`), clamped to `±max_correction`.
    pub fn offset(&self, wx: f64) -> f64 {
        self.polynomial(wx, self.cfg.apply_odd)
    }

    fn polynomial(&self, wx: f64, odd: bool) -> f64 {
        let mut acc = 0.0;
        for (j, a) in self.coeffs.iter().enumerate().rev() {
            acc = acc * wx + if odd || j % 2 == 0 { *a } else { 0.0 };
        }
        acc.clamp(-self.cfg.max_correction, self.cfg.max_correction)
    }

    /// The true `Wx` of a reported one: `wx + g(wx)`, within ±1.
    pub fn correct(&self, wx: f64) -> f64 {
        (wx + self.offset(wx)).clamp(-1.0, 1.0)
    }

    /// The correction in angle at a reported azimuth (radians, TI sign: positive to the right), for
    /// summaries: `asin(correct(sin az)) - az`.
    pub fn correction_at_rad(&self, azimuth_rad: f64) -> f64 {
        let w = azimuth_rad.sin();
        self.correct(w).asin() - w.asin()
    }

    fn basis(&self, wx: f64, out: &mut [f64]) {
        let mut p = 1.0;
        for slot in out.iter_mut() {
            *slot = p;
            p *= wx;
        }
    }

    /// One frame: its points as reported (before any correction), the ego-velocity fit's classes for them,
    /// the fitted speed (the linearisation point; each frame's speed is estimated with the coefficients),
    /// the direction the radar moves in by the no-slip constraint (radar frame, `[0]` along the boresight,
    /// `[1]` left; normalised here), the yaw rate, and the Doppler bin (m/s).
    pub fn observe(
        &mut self,
        points: &[RadarPoint],
        classes: &[PointClass],
        speed_mps: f64,
        direction_radar: [f64; 2],
        yaw_rate_rps: f64,
        doppler_bin_mps: f64,
    ) -> AzimuthOutcome {
        if !self.cfg.enabled {
            return AzimuthOutcome::Disabled;
        }
        if !(speed_mps.is_finite() && speed_mps >= self.cfg.min_speed_mps) {
            self.stats.too_slow += 1;
            return AzimuthOutcome::TooSlow;
        }
        if !(yaw_rate_rps.is_finite() && yaw_rate_rps.abs() <= self.cfg.max_yaw_rate_rps) {
            self.stats.turning += 1;
            return AzimuthOutcome::Turning;
        }
        let norm = direction_radar[0].hypot(direction_radar[1]);
        if !(norm.is_finite() && norm > 0.0) {
            self.stats.too_slow += 1;
            return AzimuthOutcome::TooSlow;
        }
        let e = [direction_radar[0] / norm, direction_radar[1] / norm];
        let bin = if doppler_bin_mps.is_finite() && doppler_bin_mps > 0.0 {
            doppler_bin_mps
        } else {
            0.06
        };
        let gate = self.cfg.max_residual_bins * bin;
        let n = self.coeffs.len();
        let mut phi = [0.0; MAX_AZIMUTH_DEGREE + 1];
        self.rows.clear();
        for (p, class) in points.iter().zip(classes) {
            if *class != PointClass::Inlier {
                continue;
            }
            let [_, left, up] = p.position_radar_m();
            let fwd_rep = f64::from(p.y_m);
            let range = (fwd_rep * fwd_rep + left * left + up * up).sqrt();
            let d = f64::from(p.doppler_mps);
            if !(range.is_finite() && range >= self.cfg.min_range_m.max(1e-6) && d.is_finite()) {
                continue;
            }
            let wx = -left / range;
            if wx.abs() > self.cfg.max_abs_wx {
                continue;
            }
            let w_true = (wx + self.polynomial(wx, true)).clamp(-1.0, 1.0);
            let l = -w_true * range;
            let f2 = range * range - l * l - up * up;
            if f2 <= 0.0 {
                continue;
            }
            let f = f2.sqrt();
            let los = (f * e[0] + l * e[1]) / range;
            let predicted = -speed_mps * los;
            let r = d - predicted;
            if r.abs() > gate {
                self.stats.points_gated += 1;
                continue;
            }
            self.basis(wx, &mut phi[..n]);
            let mut h = [0.0; MAX_AZIMUTH_DEGREE + 1];
            // ∂d/∂Wx_true (∂l/∂w = -range, ∂f/∂w = l·range/f).
            let d_dw = -speed_mps * (l / f * e[0] - e[1]);
            for j in 0..n {
                h[j] = d_dw * phi[j];
            }
            self.rows.push(Row {
                pair: (wx.abs() * PAIR_BINS_PER_UNIT_WX).round() as i32,
                right: wx > 0.0,
                r,
                d_ds: -los,
                h,
            });
        }
        let used = self.rows.len();
        if used < self.cfg.min_points.max(n + 1) {
            self.stats.too_few_points += 1;
            return AzimuthOutcome::TooFewPoints;
        }
        let mut info_f = DMatrix::<f64>::zeros(n, n);
        let mut vec_f = DVector::<f64>::zeros(n);
        if self.cfg.pair_sides {
            // One offset per |Wx| bin and frame, marginalised: only the difference between the two sides at
            // the same |Wx| is left, which no even error (speed, rounding, elevation) reaches.
            self.rows.sort_by_key(|row| row.pair);
            let mut pairs = 0usize;

            for group in self.rows.chunk_by(|a, b| a.pair == b.pair) {
                let (left, right) =
                    group.iter().fold(
                        (0, 0),
                        |(l, r), row| {
                            if row.right { (l, r + 1) } else { (l + 1, r) }
                        },
                    );
                if left == 0 || right == 0 {
                    continue;
                }
                pairs += 1;
                let cnt = group.len() as f64;
                let mut sum_h = [0.0; MAX_AZIMUTH_DEGREE + 1];
                let mut sum_r = 0.0;
                for row in group {
                    sum_r += row.r;
                    for a in 0..n {
                        sum_h[a] += row.h[a];
                        vec_f[a] += row.h[a] * row.r;
                        for b in 0..n {
                            info_f[(a, b)] += row.h[a] * row.h[b];
                        }
                    }
                }
                for a in 0..n {
                    vec_f[a] -= sum_h[a] * sum_r / cnt;
                    for b in 0..n {
                        info_f[(a, b)] -= sum_h[a] * sum_h[b] / cnt;
                    }
                }
            }
            if pairs == 0 {
                self.stats.too_few_points += 1;
                return AzimuthOutcome::TooFewPoints;
            }
        } else {
            // The frame's speed, marginalised (Schur complement of [δs, δa]).
            let (mut mss, mut msa, mut ms) = (0.0, [0.0; MAX_AZIMUTH_DEGREE + 1], 0.0);
            for row in &self.rows {
                mss += row.d_ds * row.d_ds;
                ms += row.d_ds * row.r;
                for a in 0..n {
                    msa[a] += row.d_ds * row.h[a];
                    vec_f[a] += row.h[a] * row.r;
                    for b in 0..n {
                        info_f[(a, b)] += row.h[a] * row.h[b];
                    }
                }
            }
            if mss <= 0.0 {
                self.stats.too_few_points += 1;
                return AzimuthOutcome::TooFewPoints;
            }
            for a in 0..n {
                vec_f[a] -= msa[a] * ms / mss;
                for b in 0..n {
                    info_f[(a, b)] -= msa[a] * msa[b] / mss;
                }
            }
        }
        // Per-point variance: the Doppler grid's rounding (uniform over a bin) and a floor.
        let var = bin * bin / 12.0 + 1e-6;
        // The frame's information on a0, capped (`min_frame_sigma`).
        let cap = if self.cfg.min_frame_sigma > 0.0 {
            1.0 / (self.cfg.min_frame_sigma * self.cfg.min_frame_sigma)
        } else {
            f64::INFINITY
        };
        let info00 = info_f[(0, 0)] / var;
        if info00 > cap {
            let k = cap / info00;
            info_f *= k;
            vec_f *= k;
        }
        let a_cur = DVector::from_column_slice(&self.coeffs);
        // Into absolute coefficients: the frame's residuals were taken at `a_cur`.
        let abs_f = &vec_f + &info_f * &a_cur;
        self.info += info_f / var;
        self.vector += abs_f / var;
        self.solve();
        self.stats.frames_used += 1;
        self.stats.points_used += used as u64;
        AzimuthOutcome::Used { points: used }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Static points seen by a board whose reported Wx is `w_true + shift(w_true)`, driving at `speed`.
    fn frame(speed: f64, shift: &dyn Fn(f64) -> f64, offset: f64) -> Vec<RadarPoint> {
        (0..=40)
            .map(|k| {
                let w_true = -0.9 + 1.8 * f64::from(k) / 40.0 + offset;
                let r = 2.0 + 0.05 * f64::from(k);
                let y_true = r * (1.0 - w_true * w_true).sqrt();
                let doppler = -speed * y_true / r;
                let w_rep = w_true + shift(w_true);
                RadarPoint {
                    x_m: (r * w_rep) as f32,
                    y_m: (r * (1.0 - w_rep * w_rep).sqrt()) as f32,
                    z_m: 0.0,
                    doppler_mps: doppler as f32,
                    snr_db: 20.0,
                }
            })
            .collect()
    }

    #[test]
    fn recovers_an_angle_dependent_error() {
        let cfg = AzimuthCalibrationConfig {
            enabled: true,
            degree: 3,
            apply_odd: true,
            pair_sides: false,
            ..Default::default()
        };
        let mut cal = AzimuthCalibrator::new(cfg).unwrap();
        // 0.01 at the boresight, growing to 0.03 at the right edge and to -0.01 at the left.
        let shift = |w: f64| 0.01 + 0.02 * w;
        for i in 0..400 {
            let pts = frame(0.25, &shift, 0.001 * f64::from(i % 7));
            let classes = vec![PointClass::Inlier; pts.len()];
            cal.observe(&pts, &classes, 0.25, [1.0, 0.0], 0.0, 0.06);
        }
        for w_true in [-0.8, -0.4, 0.0, 0.4, 0.8] {
            let w_rep = w_true + shift(w_true);
            assert!(
                (cal.correct(w_rep) - w_true).abs() < 0.002,
                "at {w_true}: {} (coefficients {:?})",
                cal.correct(w_rep),
                cal.coefficients()
            );
        }
    }

    /// A wall close on the left, a few points on the right, and the Doppler rounded to the demo's grid at
    /// a nearly steady speed (the out-of-box demo reports bin index × resolution): the rounding's error is
    /// the same on both sides at the same angle, but there are six times as many points on the left.
    fn one_sided_rounded(pair_sides: bool, shift: f64) -> f64 {
        let bin = 0.059;
        let mut cal = AzimuthCalibrator::new(AzimuthCalibrationConfig {
            enabled: true,
            degree: 0,
            pair_sides,
            ..Default::default()
        })
        .unwrap();
        for i in 0..600u32 {
            let speed = 0.16 + 0.004 * f64::from(i % 5);
            let mut pts = Vec::new();
            for k in -29i32..=29 {
                // reported Wx on the FFT grid; the true one is `shift` to the left of it
                let w_rep = f64::from(k) / 32.0;
                let w_true = w_rep - shift;
                for c in 0..if k < 0 { 6 } else { 1 } {
                    let r = 1.0 + 0.4 * f64::from(c);
                    let true_doppler = -speed * (1.0 - w_true * w_true).sqrt();
                    pts.push(RadarPoint {
                        x_m: (r * w_rep) as f32,
                        y_m: (r * (1.0 - w_rep * w_rep).sqrt()) as f32,
                        z_m: 0.0,
                        doppler_mps: ((true_doppler / bin).round() * bin) as f32,
                        snr_db: 20.0,
                    });
                }
            }
            let classes = vec![PointClass::Inlier; pts.len()];
            cal.observe(&pts, &classes, speed, [1.0, 0.0], 0.0, bin);
        }
        -cal.offset(0.0)
    }

    #[test]
    fn a_one_sided_scene_with_a_rounded_doppler_reads_the_shift_that_is_there() {
        let shift = 0.015; // Wx: 0.86° at the boresight
        let paired = one_sided_rounded(true, shift);
        assert!((paired - shift).abs() < 0.003, "paired: {paired:.4} for {shift}");
        // Without the pairing the rounding, weighed six to one, reads as a turn.
        let unpaired = one_sided_rounded(false, shift);
        assert!(
            (unpaired - shift).abs() > 0.01,
            "unpaired: {unpaired:.4} for {shift}"
        );
    }

    /// The first two seconds look like a 1.7° error (a scene whose errors do not cancel), then the scene
    /// is clean: with each frame's information capped, the start does not swing the correction to the
    /// first scene's error, and the clean kilometre after it takes the estimate back.
    #[test]
    fn the_first_frames_do_not_swing_the_correction() {
        let run = |min_frame_sigma: f64| {
            let mut cal = AzimuthCalibrator::new(AzimuthCalibrationConfig {
                enabled: true,
                min_frame_sigma,
                prior_sigma: 0.015,
                ..Default::default()
            })
            .unwrap();
            let mut early_max: f64 = 0.0;
            for i in 0..1500 {
                let shift = if i < 30 { 0.03 } else { 0.0 };
                let pts = frame(0.25, &|_| shift, 0.0);
                let classes = vec![PointClass::Inlier; pts.len()];
                cal.observe(&pts, &classes, 0.25, [1.0, 0.0], 0.0, 0.06);
                if i < 30 {
                    early_max = early_max.max(cal.offset(0.0).abs());
                }
            }
            (early_max, cal.offset(0.0).abs())
        };
        let (capped_early, capped_end) = run(0.1);
        let (free_early, _) = run(0.0);
        assert!(
            capped_early < 0.015,
            "capped: {capped_early:.4} in the first frames"
        );
        assert!(capped_end < 0.002, "capped: {capped_end:.4} at the end");
        assert!(
            free_early > 0.025,
            "uncapped: {free_early:.4} in the first frames"
        );
    }

    #[test]
    fn a_wrong_speed_does_not_bend_the_angles() {
        let cfg = AzimuthCalibrationConfig {
            enabled: true,
            ..Default::default()
        };
        let mut cal = AzimuthCalibrator::new(cfg).unwrap();
        for _ in 0..200 {
            let pts = frame(0.25, &|_| 0.0, 0.0);
            let classes = vec![PointClass::Inlier; pts.len()];
            // The fit's speed 4 % low: the frame's speed is estimated with the coefficients.
            cal.observe(&pts, &classes, 0.24, [1.0, 0.0], 0.0, 0.06);
        }
        for w in [-0.8, 0.0, 0.8] {
            assert!((cal.correct(w) - w).abs() < 0.002, "{w}: {}", cal.correct(w));
        }
    }

    #[test]
    fn turning_and_slow_frames_and_movers_are_left_out() {
        let cfg = AzimuthCalibrationConfig {
            enabled: true,
            ..Default::default()
        };
        let mut cal = AzimuthCalibrator::new(cfg).unwrap();
        let pts = frame(0.25, &|_| 0.03, 0.0);
        let inliers = vec![PointClass::Inlier; pts.len()];
        assert_eq!(
            cal.observe(&pts, &inliers, 0.25, [1.0, 0.0], 0.2, 0.06),
            AzimuthOutcome::Turning
        );
        assert_eq!(
            cal.observe(&pts, &inliers, 0.05, [1.0, 0.0], 0.0, 0.06),
            AzimuthOutcome::TooSlow
        );
        let movers = vec![PointClass::Moving; pts.len()];
        assert_eq!(
            cal.observe(&pts, &movers, 0.25, [1.0, 0.0], 0.0, 0.06),
            AzimuthOutcome::TooFewPoints
        );
        assert_eq!(cal.coefficients().iter().map(|c| c.abs()).sum::<f64>(), 0.0);
        let s = cal.stats();
        assert_eq!(
            (s.turning, s.too_slow, s.too_few_points, s.frames_used),
            (1, 1, 1, 0)
        );
    }

    #[test]
    fn the_correction_is_bounded_and_the_config_checked() {
        let cfg = AzimuthCalibrationConfig {
            enabled: true,
            max_correction: 0.01,
            ..Default::default()
        };
        let mut cal = AzimuthCalibrator::new(cfg).unwrap();
        for _ in 0..200 {
            let pts = frame(0.25, &|_| 0.05, 0.0);
            let classes = vec![PointClass::Inlier; pts.len()];
            cal.observe(&pts, &classes, 0.25, [1.0, 0.0], 0.0, 0.06);
        }
        assert!(cal.offset(0.0).abs() <= 0.01 + 1e-12);
        let bad = AzimuthCalibrationConfig {
            degree: 6,
            ..Default::default()
        };
        assert!(matches!(
            AzimuthCalibrator::new(bad),
            Err(AzimuthCalibrationError::InvalidConfig { field: "degree", .. })
        ));
    }

    /// A board whose shift is 0.02: `frames` frames of it.
    fn calibrated(frames: usize, cfg: AzimuthCalibrationConfig) -> AzimuthCalibrator {
        let mut cal = AzimuthCalibrator::new(cfg).unwrap();
        for i in 0..frames {
            let pts = frame(0.25, &|_| 0.02, 0.001 * (i % 7) as f64);
            let classes = vec![PointClass::Inlier; pts.len()];
            cal.observe(&pts, &classes, 0.25, [1.0, 0.0], 0.0, 0.06);
        }
        cal
    }

    #[test]
    fn a_saved_estimate_starts_the_next_run_where_the_last_one_ended() {
        // Unbounded trust in the saved estimate: the next run is the last one's continuation.
        let cfg = AzimuthCalibrationConfig {
            carried_min_sigma: 1e-9,
            ..Default::default()
        };
        let first = calibrated(5, cfg.clone());
        assert!(first.offset(0.0) < -0.005, "{}", first.offset(0.0));
        let state = first.state();
        let text = toml::to_string(&state).unwrap();
        let back: AzimuthCalibrationState = toml::from_str(&text).unwrap();
        assert_eq!(back, state);
        let mut next = AzimuthCalibrator::new(cfg.clone()).unwrap();
        assert_eq!(next.offset(0.0), 0.0);
        next.start_from(&back).unwrap();
        assert!((next.offset(0.0) - first.offset(0.0)).abs() < 1e-12);
        assert!((next.sigma0() - first.sigma0()).abs() < 1e-12);
        // Five more frames on top of the five saved give what ten frames in one run give.
        let mut more = next;
        for i in 5..10 {
            let pts = frame(0.25, &|_| 0.02, 0.001 * (i % 7) as f64);
            let classes = vec![PointClass::Inlier; pts.len()];
            more.observe(&pts, &classes, 0.25, [1.0, 0.0], 0.0, 0.06);
        }
        let ten = calibrated(10, cfg);
        assert!(
            (more.offset(0.0) - ten.offset(0.0)).abs() < 1e-6,
            "{} vs {}",
            more.offset(0.0),
            ten.offset(0.0)
        );
        assert_eq!(more.state().frames_used, 10);
    }

    #[test]
    fn a_saved_estimate_is_trusted_no_more_than_the_floor_and_a_board_turned_since_is_followed() {
        let cfg = AzimuthCalibrationConfig::default();
        let long = calibrated(3000, cfg.clone());
        assert!(long.sigma0() < 0.002, "{}", long.sigma0());
        let turned_since = |min_sigma: f64| {
            let mut next = AzimuthCalibrator::new(AzimuthCalibrationConfig {
                carried_min_sigma: min_sigma,
                ..cfg.clone()
            })
            .unwrap();
            next.start_from(&long.state()).unwrap();
            let start = (next.offset(0.0), next.sigma0());
            // The board has since been turned the other way (a shift of -0.02).
            for i in 0..600 {
                let pts = frame(0.25, &|_| -0.02, 0.001 * (i % 7) as f64);
                let classes = vec![PointClass::Inlier; pts.len()];
                next.observe(&pts, &classes, 0.25, [1.0, 0.0], 0.0, 0.06);
            }
            (start, next.offset(0.0))
        };
        let ((offset0, sigma0), followed) = turned_since(0.005);
        assert!((sigma0 - 0.005).abs() < 0.0005, "{sigma0}");
        assert!((offset0 - long.offset(0.0)).abs() < 0.002);
        // 600 frames follow the new angle most of the way ...
        assert!(followed > 0.015, "{followed}");
        // ... where the saved 3000 frames at full weight hold the estimate on the old side.
        let (_, held) = turned_since(1e-9);
        assert!(held < 0.0, "{held}");
    }

    #[test]
    fn a_saved_estimate_that_does_not_fit_is_refused_and_changes_nothing() {
        let cal = calibrated(50, AzimuthCalibrationConfig::default());
        let good = cal.state();
        let mut other = AzimuthCalibrator::new(AzimuthCalibrationConfig {
            degree: 2,
            ..Default::default()
        })
        .unwrap();
        assert!(matches!(
            other.start_from(&good),
            Err(AzimuthCalibrationError::BadState(_))
        ));
        let mut same = AzimuthCalibrator::new(AzimuthCalibrationConfig::default()).unwrap();
        for bad in [
            AzimuthCalibrationState {
                vector: vec![f64::NAN],
                ..good.clone()
            },
            AzimuthCalibrationState {
                information: vec![],
                ..good.clone()
            },
            AzimuthCalibrationState {
                information: vec![-1.0],
                ..good.clone()
            },
        ] {
            let e = same.start_from(&bad).unwrap_err();
            assert!(e.to_string().starts_with("saved estimate: "), "{e}");
            assert_eq!(same.offset(0.0), 0.0);
        }
    }
}
