//! Scan-to-map matching: where a radar scan fits the map best, near a prior pose.
//!
//! [`OccupancyGrid::match_scan`] is a correlative matcher (Olson's real-time correlative scan matching, the
//! front end of Cartographer and Hector SLAM in its brute-force form): it moves the scan's detections over
//! a window of sensor poses around the prior, scores each pose by the map's positive log-odds under the
//! detections (bilinear between cell centres, so sub-cell steps mean something), and returns the best pose
//! with a covariance from the spread of the scores (`exp((s − s_max) / T)` weights over the window). A
//! forward-looking radar sees the same bright spots (a box corner, a pillar, the end wall) for many metres,
//! so matching against the map built from earlier scans holds the pose to where those spots were first
//! seen, and the drift of Doppler odometry (a few percent of the distance) stops growing.
//!
//! The map is only read. The result is `None` when the scan has too few detections, or the map under the
//! window is too empty to say anything (the first frames).

use crate::grid::OccupancyGrid;
use crate::radar::{Pose2, RadarHit};

/// Parameters of [`OccupancyGrid::match_scan`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanMatchConfig {
    /// Match at all (the thesis pipeline does not).
    pub enabled: bool,
    /// Half-width of the search window in x and y, m.
    pub window_xy_m: f64,
    /// Step of the search in x and y, m.
    pub step_xy_m: f64,
    /// Half-width of the search window in yaw, rad.
    pub window_yaw_rad: f64,
    /// Step of the search in yaw, rad.
    pub step_yaw_rad: f64,
    /// Fewer detections than this: no match.
    pub min_points: usize,
    /// The best pose's score (sum of positive log-odds under the detections) must reach this per detection.
    pub min_score_per_point: f64,
    /// Temperature of the score weights, as a fraction of the best score.
    pub temperature: f64,
    /// Floor of the returned position standard deviation, m.
    pub sigma_floor_xy_m: f64,
    /// Floor of the returned yaw standard deviation, rad.
    pub sigma_floor_yaw_rad: f64,
    /// Detections farther than this are not matched, m (their azimuth spread is too wide).
    pub max_range_m: f64,
}

impl Default for ScanMatchConfig {
    fn default() -> Self {
        ScanMatchConfig {
            enabled: true,
            window_xy_m: 0.12,
            step_xy_m: 0.02,
            window_yaw_rad: 0.02,
            step_yaw_rad: 0.005,
            min_points: 6,
            min_score_per_point: 0.3,
            temperature: 0.1,
            sigma_floor_xy_m: 0.02,
            sigma_floor_yaw_rad: 0.005,
            max_range_m: 8.0,
        }
    }
}

/// Why a [`ScanMatchConfig`] is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} must be {need}, got {value}")]
pub struct ScanMatchConfigError {
    /// the field
    pub field: &'static str,
    /// what it must be
    pub need: &'static str,
    /// its value
    pub value: f64,
}

impl ScanMatchConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ScanMatchConfigError> {
        let positive = [
            ("step_xy_m", self.step_xy_m),
            ("step_yaw_rad", self.step_yaw_rad),
            ("temperature", self.temperature),
            ("sigma_floor_xy_m", self.sigma_floor_xy_m),
            ("sigma_floor_yaw_rad", self.sigma_floor_yaw_rad),
            ("max_range_m", self.max_range_m),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ScanMatchConfigError {
                    field,
                    need: "finite and > 0",
                    value,
                });
            }
        }
        let non_negative = [
            ("window_xy_m", self.window_xy_m),
            ("window_yaw_rad", self.window_yaw_rad),
            ("min_score_per_point", self.min_score_per_point),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ScanMatchConfigError {
                    field,
                    need: "finite and >= 0",
                    value,
                });
            }
        }
        let steps =
            (self.window_xy_m / self.step_xy_m).ceil() * (self.window_yaw_rad / self.step_yaw_rad).ceil();
        if steps > 1e5 {
            return Err(ScanMatchConfigError {
                field: "step_xy_m",
                need: "coarse enough for at most 1e5 window steps",
                value: self.step_xy_m,
            });
        }
        Ok(())
    }
}

/// The outcome of [`OccupancyGrid::match_scan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanMatch {
    /// the best sensor pose, map frame
    pub pose: Pose2,
    /// covariance of `[x_m, y_m, yaw_rad]`
    pub covariance: [[f64; 3]; 3],
    /// the best pose's score
    pub score: f64,
    /// the prior pose's score
    pub prior_score: f64,
    /// detections matched
    pub points: usize,
}

struct Patch {
    kx0: i32,
    ky0: i32,
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Patch {
    fn at(&self, kx: i32, ky: i32) -> f32 {
        let (x, y) = (kx - self.kx0, ky - self.ky0);
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= self.h {
            return 0.0;
        }
        self.v
            .get(y as usize * self.w + x as usize)
            .copied()
            .unwrap_or(0.0)
    }
}

impl OccupancyGrid {
    /// Matches `hits` (sensor frame) against the map around the sensor pose `prior` (see the module docs).
    pub fn match_scan(&self, prior: Pose2, hits: &[RadarHit], cfg: &ScanMatchConfig) -> Option<ScanMatch> {
        if !cfg.enabled || cfg.validate().is_err() {
            return None;
        }
        let res = self.resolution_m();
        let pts: Vec<[f64; 2]> = hits
            .iter()
            .filter(|h| h.range_m.is_finite() && h.azimuth_rad.is_finite())
            .filter(|h| f64::from(h.range_m) <= cfg.max_range_m && h.range_m > 0.0)
            .map(|h| {
                let (r, a) = (f64::from(h.range_m), f64::from(h.azimuth_rad));
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        if pts.len() < cfg.min_points.max(1) {
            return None;
        }
        let nxy = (cfg.window_xy_m / cfg.step_xy_m).round() as i32;
        let nyaw = (cfg.window_yaw_rad / cfg.step_yaw_rad).round() as i32;
        // One patch of positive log-odds per detection, covering everywhere the window can move it.
        let patches: Vec<Patch> = pts
            .iter()
            .map(|p| {
                let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
                let ext = cfg.window_xy_m + r * cfg.window_yaw_rad + 2.0 * res;
                let (c, s) = (prior.yaw_rad.cos(), prior.yaw_rad.sin());
                let wx = prior.x_m + c * p[0] - s * p[1];
                let wy = prior.y_m + s * p[0] + c * p[1];
                let kx0 = self.key_of(wx - ext);
                let ky0 = self.key_of(wy - ext);
                let kx1 = self.key_of(wx + ext) + 1;
                let ky1 = self.key_of(wy + ext) + 1;
                let (w, h) = ((kx1 - kx0 + 1).max(1) as usize, (ky1 - ky0 + 1).max(1) as usize);
                let mut v = Vec::with_capacity(w * h);
                for ky in ky0..=ky1 {
                    for kx in kx0..=kx1 {
                        v.push(self.logodds_at_key(kx, ky).map_or(0.0, |l| l.max(0.0)));
                    }
                }
                Patch { kx0, ky0, w, h, v }
            })
            .collect();
        let field = |patch: &Patch, x: f64, y: f64| -> f64 {
            let (u, v) = (x / res - 0.5, y / res - 0.5);
            let (fu, fv) = (u.floor(), v.floor());
            let (ax, ay) = (u - fu, v - fv);
            let (kx, ky) = (fu as i32, fv as i32);
            let v00 = f64::from(patch.at(kx, ky));
            let v10 = f64::from(patch.at(kx + 1, ky));
            let v01 = f64::from(patch.at(kx, ky + 1));
            let v11 = f64::from(patch.at(kx + 1, ky + 1));
            (v00 * (1.0 - ax) + v10 * ax) * (1.0 - ay) + (v01 * (1.0 - ax) + v11 * ax) * ay
        };
        let side = (2 * nxy + 1) as usize;
        let mut scores: Vec<(f64, [f64; 3])> = Vec::with_capacity((2 * nyaw + 1) as usize * side * side);
        let mut rotated = vec![[0.0f64; 2]; pts.len()];
        for iy in -nyaw..=nyaw {
            let dyaw = f64::from(iy) * cfg.step_yaw_rad;
            let (c, s) = ((prior.yaw_rad + dyaw).cos(), (prior.yaw_rad + dyaw).sin());
            for (r, p) in rotated.iter_mut().zip(&pts) {
                *r = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
            }
            for jy in -nxy..=nxy {
                let oy = prior.y_m + f64::from(jy) * cfg.step_xy_m;
                for jx in -nxy..=nxy {
                    let ox = prior.x_m + f64::from(jx) * cfg.step_xy_m;
                    let score: f64 = rotated
                        .iter()
                        .zip(&patches)
                        .map(|(r, patch)| field(patch, ox + r[0], oy + r[1]))
                        .sum();
                    scores.push((score, [ox - prior.x_m, oy - prior.y_m, dyaw]));
                }
            }
        }
        let mut best = f64::NEG_INFINITY;
        let mut prior_score = 0.0;
        for (s, off) in &scores {
            if *s > best {
                best = *s;
            }
            if off.iter().all(|v| *v == 0.0) {
                prior_score = *s;
            }
        }
        if !(best.is_finite() && best >= cfg.min_score_per_point * pts.len() as f64) {
            return None;
        }
        // Mean and covariance of the offsets under exp((s - best) / T).
        let t = (cfg.temperature * best).max(1e-9);
        let (mut wsum, mut mean) = (0.0, [0.0f64; 3]);
        for (s, off) in &scores {
            let w = ((s - best) / t).exp();
            wsum += w;
            for k in 0..3 {
                mean[k] += w * off[k];
            }
        }
        if wsum.is_nan() || wsum <= 0.0 {
            return None;
        }
        for m in &mut mean {
            *m /= wsum;
        }
        let mut cov = [[0.0f64; 3]; 3];
        for (s, off) in &scores {
            let w = ((s - best) / t).exp() / wsum;
            for i in 0..3 {
                for j in 0..3 {
                    cov[i][j] += w * (off[i] - mean[i]) * (off[j] - mean[j]);
                }
            }
        }
        let floors = [
            cfg.sigma_floor_xy_m,
            cfg.sigma_floor_xy_m,
            cfg.sigma_floor_yaw_rad,
        ];
        for (i, f) in floors.iter().enumerate() {
            cov[i][i] += f * f;
        }
        Some(ScanMatch {
            pose: Pose2 {
                x_m: prior.x_m + mean[0],
                y_m: prior.y_m + mean[1],
                yaw_rad: prior.yaw_rad + mean[2],
            },
            covariance: cov,
            score: best,
            prior_score,
            points: pts.len(),
        })
    }
}
