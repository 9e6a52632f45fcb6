//! Scan-to-map matching: where a radar scan fits the map best, near a prior pose.
//!
//! [`OccupancyGrid::match_scan`] is a correlative matcher (Olson's real-time correlative scan matching, as
//! Cartographer's front end uses it): it moves the scan's detections over a window of sensor poses around
//! the prior, scores each pose by the map's positive log-odds under the detections (bilinear between cell
//! centres, so sub-cell steps mean something), coarse to fine (the window at twice the steps, then the steps
//! around its best), and returns the best pose refined by parabolas, with a covariance from the spread of
//! the coarse scores (`exp((s − s_max) / T)` weights over the window). A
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
    /// Detections farther than this are not matched, m (their azimuth spread is too wide). Default 4.0:
    /// chosen on the sensor-model ensemble (issue 19; 8.0 before): a degree or two of angle error moves a
    /// far detection by more than the match resolves (metal box worst member F1 0.34 -> 0.53).
    pub max_range_m: f64,
    /// The caller matches at most this often, s (the daemon: 0.1, every other frame at 15 Hz; drift grows
    /// slowly, and each match costs about a millisecond).
    pub min_interval_s: f64,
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
            max_range_m: 4.0,
            min_interval_s: 0.1,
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
            ("min_interval_s", self.min_interval_s),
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

/// The fine search's half width, in steps on each axis (5 x 5 x 5 poses around the best coarse one).
const FINE_HALF_STEPS: i32 = 2;

/// The lower cell of the bilinear lookup at map coordinate `coord_m` (between cell centres) and the
/// fraction towards the next: `(floor(u), u - floor(u))` with `u = coord / res - 0.5`.
#[inline(always)]
fn bilinear_cell(coord_m: f64, res: f64) -> (i32, f64) {
    let u = coord_m / res - 0.5;
    let f = u.floor();
    (f as i32, u - f)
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
        // Scores of a grid of offsets `centre + (jx, jy, k) * step` for |jx|, |jy| <= n_xy and |k| <= n_yaw,
        // in (yaw, y, x) order.
        let mut rotated = vec![[0.0f64; 2]; pts.len()];
        let mut grid_scores = |centre: [f64; 3], step: [f64; 2], n_xy: i32, n_yaw: i32| {
            let side = (2 * n_xy + 1) as usize;
            let mut out: Vec<(f64, [f64; 3])> = Vec::with_capacity((2 * n_yaw + 1) as usize * side * side);
            for k in -n_yaw..=n_yaw {
                let dyaw = centre[2] + f64::from(k) * step[1];
                let (c, s) = ((prior.yaw_rad + dyaw).cos(), (prior.yaw_rad + dyaw).sin());
                for (r, p) in rotated.iter_mut().zip(&pts) {
                    *r = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
                }
                // Points outer, so each point's row (y) part of the bilinear lookup is computed once per
                // row of offsets; every pose's sum still adds the points in the same order.
                let base = out.len();
                out.extend((0..side * side).map(|i| {
                    let (jx, jy) = ((i % side) as i32 - n_xy, (i / side) as i32 - n_xy);
                    (
                        0.0,
                        [
                            centre[0] + f64::from(jx) * step[0],
                            centre[1] + f64::from(jy) * step[0],
                            dyaw,
                        ],
                    )
                }));
                for (r, patch) in rotated.iter().zip(&patches) {
                    for jy in 0..side {
                        let dy = centre[1] + f64::from(jy as i32 - n_xy) * step[0];
                        let (ky, ay) = bilinear_cell(prior.y_m + dy + r[1], res);
                        for jx in 0..side {
                            let dx = centre[0] + f64::from(jx as i32 - n_xy) * step[0];
                            let (kx, ax) = bilinear_cell(prior.x_m + dx + r[0], res);
                            let v00 = f64::from(patch.at(kx, ky));
                            let v10 = f64::from(patch.at(kx + 1, ky));
                            let v01 = f64::from(patch.at(kx, ky + 1));
                            let v11 = f64::from(patch.at(kx + 1, ky + 1));
                            let f = (v00 * (1.0 - ax) + v10 * ax) * (1.0 - ay)
                                + (v01 * (1.0 - ax) + v11 * ax) * ay;
                            if let Some(slot) = out.get_mut(base + jy * side + jx) {
                                slot.0 += f;
                            }
                        }
                    }
                }
            }
            out
        };
        // Coarse to fine: the whole window at twice the steps (its scores give the covariance), then the
        // steps around the best coarse pose.
        let coarse_step = [2.0 * cfg.step_xy_m, 2.0 * cfg.step_yaw_rad];
        let coarse = grid_scores(
            [0.0; 3],
            coarse_step,
            (f64::from(nxy) / 2.0).ceil() as i32,
            (f64::from(nyaw) / 2.0).ceil() as i32,
        );
        let coarse_best = coarse.iter().fold(
            (f64::NEG_INFINITY, [0.0; 3]),
            |b, s| if s.0 > b.0 { *s } else { b },
        );
        let scores = grid_scores(
            coarse_best.1,
            [cfg.step_xy_m, cfg.step_yaw_rad],
            FINE_HALF_STEPS,
            FINE_HALF_STEPS,
        );
        let side = (2 * FINE_HALF_STEPS + 1) as usize;
        let mut best = f64::NEG_INFINITY;
        let mut best_i = 0usize;
        for (i, (s, _)) in scores.iter().enumerate() {
            if *s > best {
                best = *s;
                best_i = i;
            }
        }
        let prior_score = coarse
            .iter()
            .find(|(_, off)| off.iter().all(|v| *v == 0.0))
            .map_or(0.0, |s| s.0);
        if !(best.is_finite() && best >= cfg.min_score_per_point * pts.len() as f64) {
            return None;
        }
        // The best pose, refined between the window's steps by a parabola through its neighbours on each
        // axis (the scores are ordered yaw, y, x).
        let (ix, rest) = (best_i % side, best_i / side);
        let (iy, iyaw) = (rest % side, rest / side);
        let at = |x: usize, y: usize, k: usize| scores.get((k * side + y) * side + x).map(|s| s.0);
        let refine = |lo: Option<f64>, hi: Option<f64>| -> f64 {
            match (lo, hi) {
                (Some(l), Some(h)) => {
                    let den = l - 2.0 * best + h;
                    if den < 0.0 {
                        (0.5 * (l - h) / den).clamp(-0.5, 0.5)
                    } else {
                        0.0
                    }
                }
                _ => 0.0,
            }
        };
        let fx = refine(
            ix.checked_sub(1).and_then(|x| at(x, iy, iyaw)),
            (ix + 1 < side).then(|| at(ix + 1, iy, iyaw)).flatten(),
        );
        let fy = refine(
            iy.checked_sub(1).and_then(|y| at(ix, y, iyaw)),
            (iy + 1 < side).then(|| at(ix, iy + 1, iyaw)).flatten(),
        );
        let fyaw = refine(
            iyaw.checked_sub(1).and_then(|k| at(ix, iy, k)),
            at(ix, iy, iyaw + 1),
        );
        let base = scores.get(best_i).map_or([0.0; 3], |s| s.1);
        let mean = [
            base[0] + fx * cfg.step_xy_m,
            base[1] + fy * cfg.step_xy_m,
            base[2] + fyaw * cfg.step_yaw_rad,
        ];
        // Covariance of the offsets about the best under exp((s - best) / T) weights.
        let t = (cfg.temperature * best).max(1e-9);
        let wsum: f64 = coarse.iter().map(|(s, _)| ((s - best) / t).exp()).sum();
        if wsum.is_nan() || wsum <= 0.0 {
            return None;
        }
        let mut cov = [[0.0f64; 3]; 3];
        for (s, off) in &coarse {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GridConfig;

    /// Points along the walls of a 4 m x 3 m room with a pillar, map frame, on cell centres across the
    /// walls (so the mapped walls are centred where the points are).
    fn room_points() -> Vec<[f32; 2]> {
        let mut pts = Vec::new();
        for i in 0..80 {
            let f = i as f32 / 80.0;
            pts.push([-1.0 + 4.0 * f, -1.525]);
            pts.push([-1.0 + 4.0 * f, 1.525]);
            pts.push([3.025, -1.5 + 3.0 * f]);
        }
        for i in 0..6 {
            pts.push([1.525 + 0.05 * i as f32, 0.425]);
        }
        pts
    }

    fn mapped_room() -> OccupancyGrid {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        for _ in 0..5 {
            g.insert_scan_octomap([0.0, 0.0], &room_points(), None);
        }
        g
    }

    fn hits_from(pose: Pose2, pts: &[[f32; 2]]) -> Vec<RadarHit> {
        pts.iter()
            .filter_map(|p| {
                let (dx, dy) = (f64::from(p[0]) - pose.x_m, f64::from(p[1]) - pose.y_m);
                let az = dy.atan2(dx) - pose.yaw_rad;
                (az.cos() > 0.5).then(|| RadarHit {
                    range_m: dx.hypot(dy) as f32,
                    azimuth_rad: az as f32,
                    snr_db: 20.0,
                })
            })
            .step_by(7)
            .collect()
    }

    #[test]
    fn an_offset_prior_is_pulled_back_to_the_true_pose() {
        let g = mapped_room();
        let truth = Pose2 {
            x_m: 0.3,
            y_m: 0.1,
            yaw_rad: 0.05,
        };
        let hits = hits_from(truth, &room_points());
        assert!(hits.len() >= 10, "{}", hits.len());
        let prior = Pose2 {
            x_m: truth.x_m - 0.07,
            y_m: truth.y_m + 0.05,
            yaw_rad: truth.yaw_rad - 0.01,
        };
        let m = g.match_scan(prior, &hits, &ScanMatchConfig::default()).unwrap();
        assert!((m.pose.x_m - truth.x_m).abs() < 0.02, "{m:?}");
        assert!((m.pose.y_m - truth.y_m).abs() < 0.02, "{m:?}");
        assert!((m.pose.yaw_rad - truth.yaw_rad).abs() < 0.008, "{m:?}");
        assert!(m.score > m.prior_score);
        // The covariance is a covariance: symmetric, positive diagonal at least the floors.
        for i in 0..3 {
            for j in 0..3 {
                assert!((m.covariance[i][j] - m.covariance[j][i]).abs() < 1e-12);
            }
        }
        assert!(m.covariance[0][0] >= 0.02f64.powi(2) && m.covariance[2][2] >= 0.005f64.powi(2));
    }

    #[test]
    fn no_match_on_an_empty_map_with_too_few_points_or_when_disabled() {
        let empty = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        let pose = Pose2 {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let hits = hits_from(pose, &room_points());
        let cfg = ScanMatchConfig::default();
        assert!(empty.match_scan(pose, &hits, &cfg).is_none());
        let g = mapped_room();
        assert!(g.match_scan(pose, &hits[..3], &cfg).is_none());
        let off = ScanMatchConfig {
            enabled: false,
            ..cfg.clone()
        };
        assert!(g.match_scan(pose, &hits, &off).is_none());
        // Non-finite detections are skipped, not propagated.
        let mut bad = hits.clone();
        bad.push(RadarHit {
            range_m: f32::NAN,
            azimuth_rad: 0.0,
            snr_db: 20.0,
        });
        let m = g.match_scan(pose, &bad, &cfg).unwrap();
        assert!(m.pose.x_m.is_finite() && m.points == hits.len());
    }

    #[test]
    fn validate_names_the_field() {
        let bad = ScanMatchConfig {
            step_xy_m: 0.0,
            ..ScanMatchConfig::default()
        };
        assert!(bad.validate().is_err_and(|e| e.field == "step_xy_m"));
        let huge = ScanMatchConfig {
            window_xy_m: 10.0,
            step_xy_m: 0.0001,
            ..ScanMatchConfig::default()
        };
        assert!(huge.validate().is_err());
        assert!(ScanMatchConfig::default().validate().is_ok());
    }
}
