//! Wall extraction: straight walls fitted to an exported map, drawn back as thin lines.
//!
//! A radar sees a wall as a few bright spots, not as a line: speckle and the range–Doppler peak grouping
//! of the TI demo leave one detection per range–Doppler peak, so a wall seen at a grazing angle maps as
//! blobs 0.3–0.6 m apart, each a few cells thick (the azimuth spread of a 15° beam). Indoors most
//! surfaces are straight, and that prior is what [`extract_walls`] adds, on the exported
//! [`OccupancyArray`]:
//!
//! 1. the occupied cells vote in a Hough accumulator (1° × one cell);
//! 2. the strongest line collects the cells within [`WallConfig::tolerance_m`], is refitted by total least
//!    squares, and is cut where consecutive cells are more than [`WallConfig::max_gap_m`] apart (doors,
//!    ends of walls);
//! 3. a piece with at least [`WallConfig::min_support_m`] of occupied cells over at least
//!    [`WallConfig::min_length_m`] is a wall; its cells leave the vote, and the next strongest line follows;
//! 4. the walls are drawn into the map (their cells become occupied), and occupied cells within
//!    [`WallConfig::absorb_m`] of a wall that lie on no wall (the beam's spread around the spots) become
//!    unknown.
//!
//! Occupied cells that belong to no wall (a post, a chair leg, a box too small to fit) are left as they are.
//! The function is pure and deterministic: the same array gives the same walls, bit for bit.
//!
//! ```
//! use ogm::{OccupancyArray, WallConfig, extract_walls};
//!
//! // A dashed wall along y = 1 m: occupied runs of 3 cells every 8 cells, 5 cm cells.
//! let (w, h) = (80u32, 40u32);
//! let mut data = vec![0i8; (w * h) as usize];
//! for x in 0..w {
//!     if x % 8 < 3 {
//!         data[(20 * w + x) as usize] = 100;
//!     }
//! }
//! let map = OccupancyArray { width: w, height: h, resolution_m: 0.05, origin_x_m: 0.0, origin_y_m: 0.0, data };
//! let out = extract_walls(&map, &WallConfig::default());
//! assert_eq!(out.walls.len(), 1);
//! // The gaps are filled: every cell of row 20 between the first and the last spot is occupied.
//! assert!((0..75).all(|x| out.map.data[(20 * w + x) as usize] >= 65));
//! ```

use crate::export::OccupancyArray;

/// Parameters of [`extract_walls`]. All lengths in metres, so they hold at any cell size.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WallConfig {
    /// Extract walls at all (the thesis pipeline does not).
    pub enabled: bool,
    /// A cell at or above this value (0..100) is occupied and votes.
    pub occupied_value: i8,
    /// Cells within this distance of a line belong to it, m.
    pub tolerance_m: f64,
    /// A line is cut where consecutive cells along it are farther apart than this, m.
    pub max_gap_m: f64,
    /// A wall needs at least this much of occupied cells along it (cells × cell size), m.
    pub min_support_m: f64,
    /// A wall is at least this long, m.
    pub min_length_m: f64,
    /// Occupied cells this close to a wall but on none become unknown, m (0 keeps them).
    pub absorb_m: f64,
    /// A wall's support over its length in cells (occupied cells per cell of length) is at least this.
    pub min_density: f64,
    /// The value walls are drawn with (0..100; at least `occupied_value`).
    pub wall_value: i8,
    /// At most this many walls (bounds the work on a cluttered map).
    pub max_walls: usize,
}

impl Default for WallConfig {
    fn default() -> Self {
        WallConfig {
            enabled: true,
            occupied_value: 65,
            tolerance_m: 0.05,
            max_gap_m: 0.7,
            min_support_m: 0.25,
            min_length_m: 0.4,
            absorb_m: 0.2,
            min_density: 0.3,
            wall_value: 100,
            max_walls: 200,
        }
    }
}

/// Why a [`WallConfig`] is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WallConfigError {
    /// A length is negative or not finite.
    #[error("{field} must be a finite length >= 0, got {value}")]
    Length {
        /// the field
        field: &'static str,
        /// its value
        value: f64,
    },
    /// A value is outside 0..=100.
    #[error("{field} must be within 0..=100, got {value}")]
    Value {
        /// the field
        field: &'static str,
        /// its value
        value: i8,
    },
}

impl WallConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), WallConfigError> {
        for (field, value) in [
            ("tolerance_m", self.tolerance_m),
            ("max_gap_m", self.max_gap_m),
            ("min_support_m", self.min_support_m),
            ("min_length_m", self.min_length_m),
            ("absorb_m", self.absorb_m),
            ("min_density", self.min_density),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(WallConfigError::Length { field, value });
            }
        }
        for (field, value) in [
            ("occupied_value", self.occupied_value),
            ("wall_value", self.wall_value),
        ] {
            if !(0..=100).contains(&value) {
                return Err(WallConfigError::Value { field, value });
            }
        }
        Ok(())
    }
}

/// One extracted wall: a segment in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wall {
    /// one end, map frame, m
    pub a_m: [f64; 2],
    /// the other end, map frame, m
    pub b_m: [f64; 2],
    /// occupied cells that support it
    pub support_cells: usize,
}

/// What [`extract_walls`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct WallMap {
    /// the map with the walls drawn in and the spread around them removed
    pub map: OccupancyArray,
    /// the walls, strongest first
    pub walls: Vec<Wall>,
}

const N_THETA: usize = 180;

/// Fits straight walls to `map`'s occupied cells and draws them back (see the module docs). With
/// `cfg.enabled == false` (or an invalid config, or an empty map) the map is returned unchanged.
pub fn extract_walls(map: &OccupancyArray, cfg: &WallConfig) -> WallMap {
    let unchanged = || WallMap {
        map: map.clone(),
        walls: Vec::new(),
    };
    let (w, h) = (map.width as usize, map.height as usize);
    let res = map.resolution_m;
    if !cfg.enabled || cfg.validate().is_err() || map.data.len() != w * h || res.is_nan() || res <= 0.0 {
        return unchanged();
    }
    // Occupied cell centres, in cells.
    let pts: Vec<[f64; 2]> = map
        .data
        .iter()
        .enumerate()
        .filter(|(_, v)| **v >= cfg.occupied_value)
        .map(|(i, _)| [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5])
        .collect();
    if pts.len() < 2 {
        return unchanged();
    }
    let tol = cfg.tolerance_m / res;
    let max_gap = cfg.max_gap_m / res;
    let min_support = (cfg.min_support_m / res).ceil().max(2.0) as usize;
    let min_len = cfg.min_length_m / res;

    let (cos_t, sin_t): (Vec<f64>, Vec<f64>) = (0..N_THETA)
        .map(|k| {
            let t = k as f64 * std::f64::consts::PI / N_THETA as f64;
            (t.cos(), t.sin())
        })
        .unzip();
    let diag = ((w * w + h * h) as f64).sqrt().ceil() as usize + 2;
    let n_rho = 2 * diag + 1;
    let rho_bin = |k: usize, p: &[f64; 2]| -> usize {
        let r = p[0] * cos_t[k] + p[1] * sin_t[k];
        (r.round() as i64 + diag as i64).clamp(0, n_rho as i64 - 1) as usize
    };
    let mut acc = vec![0u32; N_THETA * n_rho];
    for p in &pts {
        for k in 0..N_THETA {
            acc[k * n_rho + rho_bin(k, p)] += 1;
        }
    }
    let mut alive = vec![true; pts.len()];
    let mut on_wall = vec![false; pts.len()];
    let mut dead_bins = vec![false; acc.len()];
    let mut walls: Vec<Wall> = Vec::new();
    // Segments in cell units, for drawing and absorbing.
    let mut segs: Vec<([f64; 2], [f64; 2])> = Vec::new();
    let remove = |acc: &mut Vec<u32>, p: &[f64; 2]| {
        for k in 0..N_THETA {
            let b = k * n_rho + rho_bin(k, p);
            acc[b] = acc[b].saturating_sub(1);
        }
    };
    let mut guard = 0usize;
    while walls.len() < cfg.max_walls && guard < 4 * cfg.max_walls + 64 {
        guard += 1;
        // Strongest live bin (first on ties: deterministic).
        let mut best = (0u32, 0usize);
        for (i, &c) in acc.iter().enumerate() {
            if c > best.0 && !dead_bins[i] {
                best = (c, i);
            }
        }
        if (best.0 as usize) < min_support {
            break;
        }
        let (k, rb) = (best.1 / n_rho, best.1 % n_rho);
        let rho = rb as f64 - diag as f64;
        // Cells near the Hough line, then a total-least-squares refit.
        let near: Vec<usize> = (0..pts.len())
            .filter(|&i| alive[i] && (pts[i][0] * cos_t[k] + pts[i][1] * sin_t[k] - rho).abs() <= tol + 0.5)
            .collect();
        let Some((c, dir)) = fit_line(&pts, &near) else {
            dead_bins[best.1] = true;
            continue;
        };
        let normal = [-dir[1], dir[0]];
        let mut along: Vec<(f64, usize)> = (0..pts.len())
            .filter(|&i| alive[i])
            .filter_map(|i| {
                let d = [pts[i][0] - c[0], pts[i][1] - c[1]];
                let off = d[0] * normal[0] + d[1] * normal[1];
                (off.abs() <= tol).then_some((d[0] * dir[0] + d[1] * dir[1], i))
            })
            .collect();
        along.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut accepted_any = false;
        let mut start = 0usize;
        for j in 1..=along.len() {
            if j < along.len() && along[j].0 - along[j - 1].0 <= max_gap {
                continue;
            }
            let run = &along[start..j];
            start = j;
            let (Some(first), Some(last)) = (run.first(), run.last()) else {
                continue;
            };
            let length = last.0 - first.0;
            if run.len() < min_support
                || length < min_len
                || (run.len() as f64) < cfg.min_density * (length + 1.0)
            {
                continue;
            }
            // Refit on the run alone; ends are the extreme projections.
            let idx: Vec<usize> = run.iter().map(|r| r.1).collect();
            let Some((rc, rdir)) = fit_line(&pts, &idx) else {
                continue;
            };
            let proj = |i: usize| (pts[i][0] - rc[0]) * rdir[0] + (pts[i][1] - rc[1]) * rdir[1];
            let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
            for &i in &idx {
                let t = proj(i);
                t0 = t0.min(t);
                t1 = t1.max(t);
            }
            let a = [rc[0] + t0 * rdir[0], rc[1] + t0 * rdir[1]];
            let b = [rc[0] + t1 * rdir[0], rc[1] + t1 * rdir[1]];
            for &i in &idx {
                alive[i] = false;
                on_wall[i] = true;
                remove(&mut acc, &pts[i]);
            }
            // The spread around the wall leaves the vote too.
            let absorb = cfg.absorb_m / res;
            for i in 0..pts.len() {
                if alive[i] && dist_to_segment(pts[i], a, b) <= absorb {
                    alive[i] = false;
                    remove(&mut acc, &pts[i]);
                }
            }
            segs.push((a, b));
            let to_m = |p: [f64; 2]| [map.origin_x_m + p[0] * res, map.origin_y_m + p[1] * res];
            walls.push(Wall {
                a_m: to_m(a),
                b_m: to_m(b),
                support_cells: idx.len(),
            });
            accepted_any = true;
        }
        if !accepted_any {
            dead_bins[best.1] = true;
        }
    }

    let mut out = map.clone();
    // The spread around the walls: occupied cells near a wall that are on none.
    let absorb = cfg.absorb_m / res;
    if absorb > 0.0 {
        for (i, p) in pts.iter().enumerate() {
            if on_wall[i] {
                continue;
            }
            if segs.iter().any(|(a, b)| dist_to_segment(*p, *a, *b) <= absorb) {
                let (x, y) = (p[0] as usize, p[1] as usize);
                if let Some(v) = out.data.get_mut(y * w + x) {
                    *v = -1;
                }
            }
        }
    }
    // Draw the walls.
    for (a, b) in &segs {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let f = s as f64 / steps as f64;
            let (x, y) = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]));
            if x < 0.0 || y < 0.0 {
                continue;
            }
            let (xi, yi) = (x as usize, y as usize);
            if xi < w
                && yi < h
                && let Some(v) = out.data.get_mut(yi * w + xi)
            {
                *v = (*v).max(cfg.wall_value);
            }
        }
    }
    WallMap { map: out, walls }
}

/// Total least squares through `pts[idx]`: centroid and unit direction.
fn fit_line(pts: &[[f64; 2]], idx: &[usize]) -> Option<([f64; 2], [f64; 2])> {
    if idx.len() < 2 {
        return None;
    }
    let n = idx.len() as f64;
    let (mut mx, mut my) = (0.0, 0.0);
    for &i in idx {
        mx += pts[i][0];
        my += pts[i][1];
    }
    mx /= n;
    my /= n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for &i in idx {
        let (dx, dy) = (pts[i][0] - mx, pts[i][1] - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    if sxx + syy <= 0.0 {
        return None;
    }
    // Principal axis angle of the scatter matrix.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(([mx, my], [theta.cos(), theta.sin()]))
}

fn dist_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}
