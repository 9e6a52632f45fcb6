//! The walls' directions as a heading reference: what stops a slowly drifting IMU from bending a long map.
//!
//! Scan-to-map matching holds the pose to what was mapped a few metres back, and that was mapped with the
//! heading of a few seconds before: in a straight corridor a heading that drifts by 2°/min draws a wall
//! that curves by as much, and the match follows it. What does not drift is the building. Indoors, walls are
//! straight and meet at right angles, so the direction of the walls seen now, against the direction of
//! the walls seen at the start, measures the heading's error since.
//!
//! [`WallHeading`] collects the mapped detections of a window (`window_s`, in the map frame, as the mapper
//! placed them) and finds the direction whose projections are sharpest: for a direction θ, the detections are
//! projected onto the normal of θ and onto θ itself (walls at right angles count alike) and binned at
//! `bin_m`; the sum of the squared bin counts peaks where many detections line up. A peak that stands
//! `min_contrast` times above the median over all directions is a wall direction.
//! - The first wall direction found opens an **anchor**. For `settle_s` every window's peak near it (within
//!   `search_rad`) is averaged into it; after that it is fixed.
//! - A settled anchor's window peak is then a heading measurement: the map is turned by the peak's offset
//!   from the anchor, so the heading is corrected by minus that ([`HeadingFix`]), with `sigma_rad`.
//! - A peak farther than twice `search_rad` from every anchor (a building with walls that do not meet at
//!   right angles) opens a new anchor, at most `max_anchors`.
//!
//! Each window is used once: after a measurement the window is emptied, so the detections placed with the
//! uncorrected heading do not measure the same error again.
//!
//! A room without straight walls gives no peak and no measurement. A wall that is 2° off the others would
//! pull the heading by 2° if it were the only one seen for minutes: the measurement is gated in the filter,
//! and `search_rad` (1.5°) bounds what one window can say.
//!
//! ```
//! use ogm::{WallHeading, WallHeadingConfig};
//!
//! let cfg = WallHeadingConfig { settle_s: 1.0, ..WallHeadingConfig::default() };
//! let mut h = WallHeading::new(cfg).unwrap();
//! // A corridor along x: walls at y = ±1 m, seen for 6 s, then the same walls turned by 1° (a drifted heading).
//! let wall = |t: f64, turn_rad: f64| -> Vec<([f64; 2], f64)> {
//!     (0..40u32)
//!         .flat_map(|i| {
//!             // irregularly spaced along the wall, as detections are
//!             let x = t * 0.3 + 0.1 * f64::from(i) + 0.013 * f64::from((i * 7 + (t * 15.0) as u32) % 11);
//!             [[x, 1.0], [x, -1.0]]
//!         })
//!         .map(|[x, y]| {
//!             let (s, c) = turn_rad.sin_cos();
//!             ([c * x - s * y, s * x + c * y], 2.0)
//!         })
//!         .collect()
//! };
//! let mut fix = None;
//! for k in 0..150 {
//!     let t = k as f64 / 15.0;
//!     let turn = if t < 6.0 { 0.0 } else { 1f64.to_radians() };
//!     if let Some(f) = h.observe((t * 1e9) as u64, &wall(t, turn), 0.0) {
//!         fix = Some(f);
//!     }
//! }
//! let fix = fix.unwrap();
//! assert!((fix.correction_rad + 1f64.to_radians()).abs() < 0.1f64.to_radians());
//! ```

use std::f64::consts::FRAC_PI_2;

/// A window holds at most this many detections (about 20 s of a full 1.5 s window at 15 Hz).
const MAX_WINDOW_POINTS: usize = 20_000;

/// Parameters of [`WallHeading`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WallHeadingConfig {
    /// Measure at all (the thesis pipeline does not).
    pub enabled: bool,
    /// Detections of this long are one window, s.
    pub window_s: f64,
    /// Detections farther than this from the radar are left out, m (their angle error spreads them).
    pub max_range_m: f64,
    /// A window with fewer detections says nothing.
    pub min_points: usize,
    /// Bin of the projections, m.
    pub bin_m: f64,
    /// A settled anchor is searched this far either side, rad.
    pub search_rad: f64,
    /// Step of the search, rad (the peak is refined between steps by a parabola).
    pub step_rad: f64,
    /// The peak's sharpness over the median over all directions.
    pub min_contrast: f64,
    /// An anchor averages its windows for this long before it measures, s.
    pub settle_s: f64,
    /// Standard deviation of one window's heading measurement, rad.
    pub sigma_rad: f64,
    /// At most this many wall directions are kept (modulo 90°).
    pub max_anchors: usize,
}

impl Default for WallHeadingConfig {
    fn default() -> Self {
        WallHeadingConfig {
            enabled: true,
            window_s: 1.5,
            max_range_m: 5.0,
            min_points: 80,
            bin_m: 0.05,
            // 1.5°, 0.1° and 0.5°, rounded as config/radarmap.toml writes them.
            search_rad: 0.02618,
            step_rad: 0.001745,
            min_contrast: 2.0,
            settle_s: 10.0,
            sigma_rad: 0.008727,
            max_anchors: 4,
        }
    }
}

impl WallHeadingConfig {
    /// Off (the thesis preset).
    pub fn off() -> Self {
        WallHeadingConfig {
            enabled: false,
            ..WallHeadingConfig::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), WallHeadingConfigError> {
        let positive = [
            ("window_s", self.window_s),
            ("max_range_m", self.max_range_m),
            ("bin_m", self.bin_m),
            ("search_rad", self.search_rad),
            ("step_rad", self.step_rad),
            ("sigma_rad", self.sigma_rad),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(WallHeadingConfigError {
                    field,
                    need: "finite and > 0",
                    value,
                });
            }
        }
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return Err(WallHeadingConfigError {
                field: "settle_s",
                need: "finite and >= 0",
                value: self.settle_s,
            });
        }
        if !(self.min_contrast.is_finite() && self.min_contrast >= 1.0) {
            return Err(WallHeadingConfigError {
                field: "min_contrast",
                need: "finite and >= 1",
                value: self.min_contrast,
            });
        }
        if self.search_rad > 10f64.to_radians() {
            return Err(WallHeadingConfigError {
                field: "search_rad",
                need: "at most 10° (0.1745)",
                value: self.search_rad,
            });
        }
        if self.step_rad > self.search_rad {
            return Err(WallHeadingConfigError {
                field: "step_rad",
                need: "at most search_rad",
                value: self.step_rad,
            });
        }
        if self.max_range_m / self.bin_m > 10_000.0 {
            return Err(WallHeadingConfigError {
                field: "bin_m",
                need: "at least max_range_m / 10000",
                value: self.bin_m,
            });
        }
        if !(1..=16).contains(&self.max_anchors) {
            return Err(WallHeadingConfigError {
                field: "max_anchors",
                need: "1 to 16",
                value: self.max_anchors as f64,
            });
        }
        Ok(())
    }
}

/// Why a [`WallHeadingConfig`] is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} must be {need}, got {value}")]
pub struct WallHeadingConfigError {
    /// the field
    pub field: &'static str,
    /// what it must be
    pub need: &'static str,
    /// its value
    pub value: f64,
}

/// A heading measurement from one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingFix {
    /// Add this to the heading (the map is turned by minus it), rad.
    pub correction_rad: f64,
    /// Its standard deviation, rad.
    pub sigma_rad: f64,
    /// The anchor's direction, rad in [0, π/2).
    pub anchor_rad: f64,
    /// The peak's sharpness over the median.
    pub contrast: f64,
    /// Detections in the window.
    pub points: usize,
}

/// What the windows did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct WallHeadingStats {
    /// Windows closed.
    pub windows: u64,
    /// Windows with fewer than `min_points` detections.
    pub too_few_points: u64,
    /// Windows without a peak of `min_contrast` (no straight walls, or too few on them).
    pub no_wall: u64,
    /// Windows that averaged into an anchor that had not settled.
    pub settling: u64,
    /// Heading measurements made.
    pub fixes: u64,
    /// Anchors opened.
    pub anchors: u64,
}

#[derive(Debug, Clone, Copy)]
struct Anchor {
    /// Direction modulo 90°, rad in [0, π/2).
    dir_rad: f64,
    /// Sum of sin / cos of 4θ of the windows averaged in (a circular mean modulo 90°).
    sin4: f64,
    cos4: f64,
    /// Mean of the windows' `turn_rad` (see [`WallHeading::observe`]).
    turn_sum_rad: f64,
    first_ns: u64,
    windows: u32,
    settled: bool,
}

/// Directions are compared modulo 90°: the difference of two, in [-45°, 45°).
fn diff_mod90(a: f64, b: f64) -> f64 {
    let q = FRAC_PI_2;
    let d = (a - b).rem_euclid(q);
    if d >= q / 2.0 { d - q } else { d }
}

fn norm_mod90(a: f64) -> f64 {
    let r = a.rem_euclid(FRAC_PI_2);
    // (rem_euclid may round up to the modulus itself)
    if r >= FRAC_PI_2 { 0.0 } else { r }
}

/// The wall-direction heading reference (see the module docs).
#[derive(Debug, Clone)]
pub struct WallHeading {
    cfg: WallHeadingConfig,
    points: Vec<[f64; 2]>,
    window_start_ns: Option<u64>,
    anchors: Vec<Anchor>,
    stats: WallHeadingStats,
    bins: Vec<f64>,
}

impl WallHeading {
    /// A reference with no anchors yet.
    pub fn new(cfg: WallHeadingConfig) -> Result<Self, WallHeadingConfigError> {
        cfg.validate()?;
        Ok(WallHeading {
            cfg,
            points: Vec::new(),
            window_start_ns: None,
            anchors: Vec::new(),
            stats: WallHeadingStats::default(),
            bins: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &WallHeadingConfig {
        &self.cfg
    }

    /// What the windows did.
    pub fn stats(&self) -> WallHeadingStats {
        self.stats
    }

    /// The settled anchors' directions, rad in [0, π/2).
    pub fn anchors_rad(&self) -> Vec<f64> {
        self.anchors
            .iter()
            .filter(|a| a.settled)
            .map(|a| a.dir_rad)
            .collect()
    }

    /// Adds one frame's mapped detections (map frame xy, range from the radar in m); when the window is full,
    /// evaluates it, empties it and returns the heading measurement it made, if any.
    ///
    /// `turn_rad` is what turns the detections besides the heading: the radar's mount yaw as the caller
    /// corrects it online. An anchor remembers the mean it was drawn with, and a window drawn with another
    /// turn is not a heading error by the difference (a mount correction that arrives after the first walls
    /// were drawn turns the new walls against them, with the heading right).
    pub fn observe(
        &mut self,
        stamp_ns: u64,
        detections: &[([f64; 2], f64)],
        turn_rad: f64,
    ) -> Option<HeadingFix> {
        if !self.cfg.enabled {
            return None;
        }
        let start = match self.window_start_ns {
            Some(s) if stamp_ns >= s => s,
            // the first frame, or time went backwards (a replayed log restarted): a new window
            _ => {
                self.points.clear();
                self.window_start_ns = Some(stamp_ns);
                stamp_ns
            }
        };
        let max_r = self.cfg.max_range_m;
        self.points.extend(
            detections
                .iter()
                .filter(|(p, r)| *r <= max_r && p[0].is_finite() && p[1].is_finite())
                .map(|(p, _)| *p),
        );
        // (a window also closes when it is full: a stamp that stops advancing must not grow it without bound)
        if (stamp_ns - start) as f64 * 1e-9 < self.cfg.window_s && self.points.len() < MAX_WINDOW_POINTS {
            return None;
        }
        let fix = self.evaluate(stamp_ns, turn_rad);
        self.points.clear();
        self.window_start_ns = Some(stamp_ns);
        fix
    }

    fn evaluate(&mut self, stamp_ns: u64, turn_rad: f64) -> Option<HeadingFix> {
        self.stats.windows += 1;
        let n = self.points.len();
        if n < self.cfg.min_points.max(2) {
            self.stats.too_few_points += 1;
            return None;
        }
        // Centre the points so the projections stay within the window's extent.
        let (sx, sy) = self
            .points
            .iter()
            .fold((0.0, 0.0), |(sx, sy), p| (sx + p[0], sy + p[1]));
        let (cx, cy) = (sx / n as f64, sy / n as f64);
        for p in &mut self.points {
            p[0] -= cx;
            p[1] -= cy;
        }
        let extent = self
            .points
            .iter()
            .fold(0.0f64, |m, p| m.max(p[0].abs()).max(p[1].abs()));
        // |p·n| <= |x| + |y| <= 2 extent (a stray far point is capped by max_range_m and the window's travel)
        let half_bins = ((2.0 * extent / self.cfg.bin_m).ceil() as usize + 2).min(200_000);
        self.bins.clear();
        self.bins.resize(2 * half_bins + 2, 0.0);

        // The isotropic level: the median sharpness over 18 directions 5° apart.
        let mut coarse: Vec<f64> = (0..18)
            .map(|k| self.sharpness((k as f64 + 0.5) * 5f64.to_radians(), half_bins))
            .collect();
        coarse.sort_by(f64::total_cmp);
        let median = 0.5 * (coarse[8] + coarse[9]);
        if median.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            self.stats.no_wall += 1;
            return None;
        }

        // Near an anchor first (the best contrast among them).
        let mut best: Option<(usize, f64, f64)> = None; // (anchor, direction, contrast)
        for i in 0..self.anchors.len() {
            let Some(a) = self.anchors.get(i).copied() else {
                continue;
            };
            if let Some((dir, peak)) = self.peak_near(a.dir_rad, self.cfg.search_rad, half_bins) {
                let contrast = peak / median;
                if contrast >= self.cfg.min_contrast && best.is_none_or(|b| contrast > b.2) {
                    best = Some((i, dir, contrast));
                }
            }
        }
        if let Some((i, dir, contrast)) = best {
            let a = self.anchors.get_mut(i)?;
            if a.settled {
                self.stats.fixes += 1;
                let turned_rad = turn_rad - a.turn_sum_rad / f64::from(a.windows.max(1));
                return Some(HeadingFix {
                    correction_rad: turned_rad - diff_mod90(dir, a.dir_rad),
                    sigma_rad: self.cfg.sigma_rad,
                    anchor_rad: a.dir_rad,
                    contrast,
                    points: n,
                });
            }
            let (s, c) = (4.0 * dir).sin_cos();
            a.sin4 += s;
            a.cos4 += c;
            a.turn_sum_rad += turn_rad;
            a.windows += 1;
            a.dir_rad = norm_mod90(a.sin4.atan2(a.cos4) / 4.0);
            if (stamp_ns.saturating_sub(a.first_ns)) as f64 * 1e-9 >= self.cfg.settle_s && a.windows >= 3 {
                a.settled = true;
            }
            self.stats.settling += 1;
            return None;
        }

        // No anchor fits: the sharpest direction of all, 0.5° apart, then refined.
        if self.anchors.len() >= self.cfg.max_anchors {
            self.stats.no_wall += 1;
            return None;
        }
        let coarse_step = 0.5f64.to_radians();
        let mut top = (0.0, f64::MIN);
        for k in 0..180 {
            let dir = k as f64 * coarse_step;
            let s = self.sharpness(dir, half_bins);
            if s > top.1 {
                top = (dir, s);
            }
        }
        let Some((dir, peak)) = self.peak_near(top.0, coarse_step, half_bins) else {
            self.stats.no_wall += 1;
            return None;
        };
        let far_from_all = self
            .anchors
            .iter()
            .all(|a| diff_mod90(dir, a.dir_rad).abs() > 2.0 * self.cfg.search_rad);
        if peak / median < self.cfg.min_contrast || !far_from_all {
            self.stats.no_wall += 1;
            return None;
        }
        let (s, c) = (4.0 * dir).sin_cos();
        self.anchors.push(Anchor {
            dir_rad: norm_mod90(dir),
            sin4: s,
            cos4: c,
            turn_sum_rad: turn_rad,
            first_ns: stamp_ns,
            windows: 1,
            settled: self.cfg.settle_s == 0.0,
        });
        self.stats.anchors += 1;
        None
    }

    /// The sharpest direction within `half_width` of `centre` (steps of `step_rad`, then a parabola through
    /// the best step and its neighbours) and its sharpness; `None` when the best step is at the edge (the
    /// peak lies outside).
    fn peak_near(&mut self, centre: f64, half_width: f64, half_bins: usize) -> Option<(f64, f64)> {
        let step = self.cfg.step_rad;
        let k = (half_width / step).round().max(1.0) as i64;
        let scores: Vec<f64> = (-k..=k)
            .map(|i| self.sharpness(centre + i as f64 * step, half_bins))
            .collect();
        let (ib, sb) = scores
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        if ib == 0 || ib + 1 == scores.len() {
            return None;
        }
        let (l, r) = (*scores.get(ib - 1)?, *scores.get(ib + 1)?);
        let denom = l - 2.0 * sb + r;
        let off = if denom < 0.0 {
            (0.5 * (l - r) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some((norm_mod90(centre + (ib as f64 - k as f64 + off) * step), sb))
    }

    /// The sum of squared bin counts of the points' projections onto the direction `dir` and onto its normal
    /// (linear binning, so it changes smoothly with the direction), over the points' count squared.
    fn sharpness(&mut self, dir: f64, half_bins: usize) -> f64 {
        let (s, c) = dir.sin_cos();
        let inv = 1.0 / self.cfg.bin_m;
        let mut total = 0.0;
        for axis in [(c, s), (-s, c)] {
            self.bins.iter_mut().for_each(|b| *b = 0.0);
            for p in &self.points {
                let u = (p[0] * axis.0 + p[1] * axis.1) * inv + half_bins as f64;
                let f = u.floor();
                let w = u - f;
                let i = f as usize; // u >= 0 by construction of half_bins
                if let Some(b) = self.bins.get_mut(i) {
                    *b += 1.0 - w;
                }
                if let Some(b) = self.bins.get_mut(i + 1) {
                    *b += w;
                }
            }
            total += self.bins.iter().map(|b| b * b).sum::<f64>();
        }
        let n = self.points.len() as f64;
        total / (n * n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A corridor along `dir`: two walls 2 m apart, 4 m of each, every 5 cm, with a deterministic jitter.
    fn corridor(dir: f64, x0: f64, jitter_m: f64) -> Vec<([f64; 2], f64)> {
        let (s, c) = dir.sin_cos();
        let k0 = (x0 * 1000.0).round() as u64 * 1000;
        (0..80u64)
            .flat_map(|i| {
                let x = x0 + 4.0 * splitmix(k0 + 3 * i);
                let j = jitter_m * (2.0 * splitmix(k0 + 3 * i + 1) - 1.0);
                let side = if splitmix(k0 + 3 * i + 2) < 0.5 { 1.0 } else { -1.0 };
                [[x, side * (1.0 + j)]]
            })
            .map(|[x, y]| ([c * x - s * y, s * x + c * y], 2.5))
            .collect()
    }

    fn run(
        h: &mut WallHeading,
        frames: std::ops::Range<u64>,
        f: impl Fn(f64) -> Vec<([f64; 2], f64)>,
    ) -> Vec<HeadingFix> {
        run_turned(h, frames, 0.0, f)
    }

    fn run_turned(
        h: &mut WallHeading,
        frames: std::ops::Range<u64>,
        turn_rad: f64,
        f: impl Fn(f64) -> Vec<([f64; 2], f64)>,
    ) -> Vec<HeadingFix> {
        frames
            .filter_map(|k| {
                let t = k as f64 / 15.0;
                h.observe((t * 1e9) as u64, &f(t), turn_rad)
            })
            .collect()
    }

    #[test]
    fn a_mount_correction_after_the_anchor_is_not_a_heading_error() {
        let mut h = WallHeading::new(WallHeadingConfig::default()).unwrap();
        run(&mut h, 0..200, |t| corridor(0.0, 0.3 * t, 0.02));
        // The mount's yaw is corrected by +0.6° after the anchor settled: the new walls are drawn turned by
        // 0.6° against the old ones, with the heading right.
        let turn = 0.6f64.to_radians();
        let fixes = run_turned(&mut h, 200..320, turn, |t| corridor(turn, 0.3 * t, 0.02));
        assert!(fixes.len() >= 5);
        for f in &fixes[1..] {
            assert!(f.correction_rad.abs() < 0.1f64.to_radians(), "{f:?}");
        }
        // The same turn without the mount's share is a heading error of -0.6°.
        let mut h = WallHeading::new(WallHeadingConfig::default()).unwrap();
        run(&mut h, 0..200, |t| corridor(0.0, 0.3 * t, 0.02));
        let fixes = run(&mut h, 200..320, |t| corridor(turn, 0.3 * t, 0.02));
        assert!(
            (fixes[2].correction_rad + turn).abs() < 0.1f64.to_radians(),
            "{fixes:?}"
        );
    }

    #[test]
    fn a_turned_corridor_is_measured_after_the_anchor_settles() {
        let mut h = WallHeading::new(WallHeadingConfig::default()).unwrap();
        let base = 20f64.to_radians();
        // 12 s straight: the anchor opens and settles, no fix yet.
        let fixes = run(&mut h, 0..200, |t| corridor(base, 0.3 * t, 0.02));
        assert!(fixes.is_empty());
        assert_eq!(h.anchors_rad().len(), 1, "{:?}", h.stats());
        assert!(diff_mod90(h.anchors_rad()[0], base).abs() < 0.05f64.to_radians());
        // The heading drifted by -0.8°: the map is turned by -0.8°, the correction is +0.8°.
        let fixes = run(&mut h, 200..320, |t| {
            corridor(base - 0.8f64.to_radians(), 0.3 * t, 0.02)
        });
        assert!(fixes.len() >= 5, "{fixes:?}");
        // (the first window holds both headings)
        for f in &fixes[1..] {
            assert!(
                (f.correction_rad - 0.8f64.to_radians()).abs() < 0.1f64.to_radians(),
                "{f:?}"
            );
        }
    }

    #[test]
    fn a_perpendicular_wall_measures_the_same_anchor() {
        let mut h = WallHeading::new(WallHeadingConfig::default()).unwrap();
        run(&mut h, 0..200, |t| corridor(0.0, 0.3 * t, 0.02));
        // After a 90° turn, a corridor along y turned by +0.5°.
        let fixes = run(&mut h, 200..320, |t| {
            corridor(FRAC_PI_2 + 0.5f64.to_radians(), 0.3 * t, 0.02)
        });
        assert!(!fixes.is_empty());
        assert_eq!(h.stats().anchors, 1);
        for f in &fixes {
            assert!(
                (f.correction_rad + 0.5f64.to_radians()).abs() < 0.1f64.to_radians(),
                "{f:?}"
            );
        }
    }

    /// A uniform number in [0, 1) from a counter (splitmix64).
    fn splitmix(i: u64) -> f64 {
        let mut z = i.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / 18_446_744_073_709_551_616.0
    }

    #[test]
    fn scattered_points_give_no_wall_and_no_fix() {
        let mut h = WallHeading::new(WallHeadingConfig {
            settle_s: 0.0,
            ..WallHeadingConfig::default()
        })
        .unwrap();
        // A pseudo-random cloud (no straight structure).
        let cloud = |t: f64| -> Vec<([f64; 2], f64)> {
            let k0 = (t * 15.0).round() as u64;
            (0..60u64)
                .map(|i| {
                    let a = splitmix(k0 * 120 + 2 * i);
                    let b = splitmix(k0 * 120 + 2 * i + 1);
                    ([4.0 * a, 4.0 * b - 2.0], 3.0)
                })
                .collect()
        };
        let fixes = run(&mut h, 0..300, cloud);
        assert!(fixes.is_empty());
        assert_eq!(h.stats().anchors, 0);
        assert!(h.stats().no_wall > 0);
    }

    #[test]
    fn far_and_too_few_points_are_left_out() {
        let mut h = WallHeading::new(WallHeadingConfig::default()).unwrap();
        let far: Vec<([f64; 2], f64)> = corridor(0.0, 0.0, 0.0)
            .into_iter()
            .map(|(p, _)| (p, 9.0))
            .collect();
        for k in 0..60 {
            assert!(h.observe(k * 66_666_667, &far, 0.0).is_none());
        }
        assert!(h.stats().windows > 0);
        assert_eq!(h.stats().too_few_points, h.stats().windows);
    }

    #[test]
    fn a_stamp_that_stops_advancing_closes_full_windows() {
        let mut h = WallHeading::new(WallHeadingConfig::default()).unwrap();
        let frame = corridor(0.0, 0.0, 0.02);
        for _ in 0..1000 {
            h.observe(5_000_000_000, &frame, 0.0);
        }
        assert!(h.points.len() < MAX_WINDOW_POINTS);
        assert_eq!(h.stats().windows, (1000 * frame.len() / MAX_WINDOW_POINTS) as u64);
    }

    #[test]
    fn off_measures_nothing_and_bad_config_is_named() {
        let mut h = WallHeading::new(WallHeadingConfig::off()).unwrap();
        assert!(run(&mut h, 0..300, |t| corridor(0.0, 0.3 * t, 0.0)).is_empty());
        assert_eq!(h.stats().windows, 0);
        let e = WallHeading::new(WallHeadingConfig {
            bin_m: 0.0,
            ..WallHeadingConfig::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "bin_m");
        let e = WallHeading::new(WallHeadingConfig {
            min_contrast: 0.5,
            ..WallHeadingConfig::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "min_contrast");
    }

    #[test]
    fn directions_compare_modulo_90_degrees() {
        let d = 1f64.to_radians();
        assert!((diff_mod90(FRAC_PI_2 - d, 0.0) + d).abs() < 1e-12);
        assert!((diff_mod90(d, FRAC_PI_2 - d) - 2.0 * d).abs() < 1e-12);
        assert!((diff_mod90(std::f64::consts::PI + d, 0.0) - d).abs() < 1e-12);
    }
}
