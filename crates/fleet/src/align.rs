//! Aligning one robot's map (its own frame: its start pose) into the building frame.
//!
//! [`align_maps`] searches the whole rigid transform (any heading, any offset) that lays the robot map's
//! occupied cells on the reference's (the fused map of the robots already aligned), in two steps:
//!
//! 1. **Global, coarse:** branch and bound over translations (Cartographer's fast correlative scan matcher,
//!    as in Hess et al. 2016) on a coarse grid (`coarse_resolution_m`, 20 cm): for every heading (the step is
//!    the angle that moves the farthest point by one coarse cell), max-pooled copies of the reference give
//!    upper bounds of the score of every translation in a block, so whole blocks are dropped unseen. The
//!    score counts the map's coarse occupied cells that land on reference occupied cells (2) or next to one
//!    (1). Exact: it finds the best coarse pose.
//! 2. **Local, fine:** around it, a grid search shrinking by halves, on the reference's own resolution,
//!    maximising the sum of a Gaussian likelihood field (σ = one cell) under the map's occupied cells,
//!    bilinear, so steps smaller than a cell mean something.
//!
//! 3. **Polish:** Levenberg-Marquardt on a Gaussian blur (σ = 1.5 cells, summed, not max-pooled) of the
//!    reference's occupied cells, which peaks on a thick wall's centre line, to a fraction of a cell; the
//!    cells of both maps weighted by how sure they are ([`AlignConfig::polish_weight_exponent`]).
//!
//! The result's score is the share of the map's occupied cells where the reference has a say that land
//! within 1.5 cells of a reference occupied cell: the others counted are those that land in the
//! reference's clear free space ([`AlignConfig::free_probability`]); cells next to its walls, or where it
//! saw little, count neither way. A match with too few such cells, or too low a score,
//! is refused ([`AlignError::PoorMatch`]), and so is one that another pose (15° or 1 m away) matches
//! nearly as well ([`AlignError::Ambiguous`]): a wrong alignment would write walls across the building map, a
//! refused one only waits for more overlap.
//!
//! [`score_alignment`] scores a given transform (a configured start pose) the same way.

use ogm::{OccupancyGrid, Pose2};

/// Parameters of the alignment.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignConfig {
    /// Cell of the global search, m.
    pub coarse_resolution_m: f64,
    /// A cell is occupied (a point to match) at or above this probability (map_saver's 0.65).
    pub occupied_probability: f64,
    /// Fewer occupied cells than this in the robot's map: too early to align.
    pub min_points: usize,
    /// Fewer matched cells than this: refused.
    pub min_matched: usize,
    /// Lower score (matched / occupied cells in the overlap): refused.
    pub min_score: f64,
    /// Final translation step of the fine search, m.
    pub fine_step_m: f64,
    /// Match the maps with their walls fitted ([`matching_grid`]) rather than the raw grids. Default false:
    /// fitted corridor walls are straight lines, and lose what places a map along the corridor.
    pub fit_walls: bool,
    /// The best match elsewhere (15° or 1 m away) matching this share of the best's cells or more: refused
    /// as ambiguous.
    pub max_ambiguity: f64,
    /// σ of the smooth field the final refinement climbs, cells (0: no final refinement). The fine
    /// search's field saturates on a radar wall's thick blob, so any offset within the blob scores the
    /// same; this one sums the blob's cells and peaks on its centre line.
    pub polish_sigma_cells: f64,
    /// The polish weighs every occupied cell, the reference's and the map's, by `(2 (p − 0.5))` to this
    /// power: the solid walls place the map, the faint cells (ghosts, a wall's fringe) hardly pull. 0: all
    /// alike. Measured on the short fleet's four runs: 0 → 0.59 to 1.18° off, 4 → 0.38 to 0.55° (NOTES.md).
    pub polish_weight_exponent: f64,
    /// The score's overlap: the map's occupied cells that land near a reference wall (matched) or in the
    /// reference's clear free space, a cell whose 3 x 3 neighbourhood is all known and below this
    /// probability (refuted). Cells a cell from its walls, at the edge of what it saw, in what it saw only
    /// faintly (a radar's fan edges), or not at all count neither way: a robot coming the other way maps
    /// walls and space the reference never saw well; only walls drawn across space the reference saw
    /// through tell a wrong match.
    pub free_probability: f64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            coarse_resolution_m: 0.2,
            occupied_probability: 0.65,
            min_points: 150,
            min_matched: 100,
            min_score: 0.5,
            fine_step_m: 0.004,
            fit_walls: false,
            max_ambiguity: 0.85,
            polish_sigma_cells: 1.5,
            polish_weight_exponent: 4.0,
            free_probability: 0.5,
        }
    }
}

/// An accepted (or scored) alignment: the robot's start pose in the building frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Alignment {
    /// robot map frame → building frame: `building = R(yaw) · p + (x, y)`
    pub x_m: f64,
    /// see `x_m`
    pub y_m: f64,
    /// see `x_m`
    pub yaw_rad: f64,
    /// matched / occupied cells in the overlap
    pub score: f64,
    /// occupied cells within 1.5 cells of a reference occupied cell
    pub matched: usize,
    /// occupied cells of the map where the reference has a say: matched, or in its clear free space
    pub overlap: usize,
    /// occupied cells of the map
    pub points: usize,
}

impl Alignment {
    /// The transform as a pose.
    pub fn pose(&self) -> Pose2 {
        Pose2 {
            x_m: self.x_m,
            y_m: self.y_m,
            yaw_rad: self.yaw_rad,
        }
    }
}

/// Where a robot started, roughly: the search stays within `window_m` and `window_rad` of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartHint {
    /// the rough start, building frame
    pub pose: Pose2,
    /// half-width of the translation window, m
    pub window_m: f64,
    /// half-width of the heading window, rad
    pub window_rad: f64,
}

/// Why no alignment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    /// the robot's map has too few occupied cells yet
    #[error("the map has {points} occupied cells, at least {min} needed")]
    TooFewPoints {
        /// occupied cells
        points: usize,
        /// needed
        min: usize,
    },
    /// nothing to align to
    #[error("the reference map is empty")]
    EmptyReference,
    /// another pose matches almost as well
    #[error(
        "ambiguous match refused: {} cells at ({:.2}, {:.2}, {:.1}°), {} at ({:.2}, {:.2}, {:.1}°)",
        best.matched, best.x_m, best.y_m, best.yaw_rad.to_degrees(),
        second.matched, second.x_m, second.y_m, second.yaw_rad.to_degrees()
    )]
    Ambiguous {
        /// the best
        best: Alignment,
        /// the best elsewhere
        second: Alignment,
    },
    /// the best match is not good enough
    #[error(
        "poor match refused: score {score:.2} (min {min_score:.2}), {matched} cells matched (min {min_matched})"
    )]
    PoorMatch {
        /// the best alignment's score
        score: f64,
        /// required
        min_score: f64,
        /// matched cells
        matched: usize,
        /// required
        min_matched: usize,
        /// the best pose found
        best: Alignment,
    },
}

/// Applies `t` to a point.
pub fn transform(t: Pose2, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = t.yaw_rad.sin_cos();
    [t.x_m + c * p[0] - s * p[1], t.y_m + s * p[0] + c * p[1]]
}

/// The grid the matcher sees: with `fit_walls`, the grid's straight walls fitted and drawn thin (ogm's wall
/// extraction, default parameters, as the daemon's saved maps), read back as log-odds; `None`: the grid as
/// it is. A radar grid's walls are dashed blobs and its ghosts are walls too; the fitted walls are what
/// the building looks like, so two robots' maps of it agree far better.
pub fn matching_grid(grid: &OccupancyGrid, cfg: &AlignConfig) -> Option<OccupancyGrid> {
    if !cfg.fit_walls {
        return None;
    }
    let array = grid.to_occupancy_array(ogm::CellValues::Probability);
    let fitted = ogm::extract_walls(&array, &ogm::WallConfig::default()).map;
    let mut out = OccupancyGrid::new(grid.config().clone()).ok()?;
    let (kx0, ky0) = (
        (fitted.origin_x_m / fitted.resolution_m).round() as i32,
        (fitted.origin_y_m / fitted.resolution_m).round() as i32,
    );
    for row in 0..fitted.height as usize {
        for col in 0..fitted.width as usize {
            let v = fitted.data[row * fitted.width as usize + col];
            if v >= 0 {
                let p = (f64::from(v) / 100.0).clamp(0.02, 0.98);
                out.set_logodds_at_key(kx0 + col as i32, ky0 + row as i32, Some(ogm::logodds(p)));
            }
        }
    }
    Some(out)
}

/// Occupied cell centres of a grid, m.
pub fn occupied_points(grid: &OccupancyGrid, probability: f64) -> Vec<[f64; 2]> {
    let thr = ogm::logodds(probability);
    let r = grid.resolution_m();
    grid.known_cells()
        .filter(|c| c.logodds >= thr)
        .map(|c| [(f64::from(c.kx) + 0.5) * r, (f64::from(c.ky) + 0.5) * r])
        .collect()
}

/// The polish's weight of each of [`occupied_points`]'s cells, in the same order: `(2 (p − 0.5))^exponent`,
/// 0 .. 1 (a wall hit again and again weighs 1, a ghost seen once next to nothing).
pub fn occupied_weights(grid: &OccupancyGrid, probability: f64, exponent: f64) -> Vec<f64> {
    let thr = ogm::logodds(probability);
    grid.known_cells()
        .filter(|c| c.logodds >= thr)
        .map(|c| {
            (2.0 * (ogm::probability(c.logodds) - 0.5))
                .clamp(0.0, 1.0)
                .powf(exponent)
        })
        .collect()
}

/// A dense field over a box of cells.
struct Field {
    kx0: i32,
    ky0: i32,
    w: i32,
    h: i32,
    res: f64,
    v: Vec<f32>,
}

impl Field {
    fn new(kx0: i32, ky0: i32, kx1: i32, ky1: i32, res: f64) -> Field {
        let (w, h) = (kx1 - kx0 + 1, ky1 - ky0 + 1);
        Field {
            kx0,
            ky0,
            w,
            h,
            res,
            v: vec![0.0; (w.max(0) * h.max(0)) as usize],
        }
    }
    fn at(&self, kx: i32, ky: i32) -> f32 {
        let (x, y) = (kx - self.kx0, ky - self.ky0);
        if x < 0 || y < 0 || x >= self.w || y >= self.h {
            0.0
        } else {
            self.v[(y * self.w + x) as usize]
        }
    }
    fn max_at(&mut self, kx: i32, ky: i32, v: f32) {
        let (x, y) = (kx - self.kx0, ky - self.ky0);
        if x >= 0 && y >= 0 && x < self.w && y < self.h {
            let c = &mut self.v[(y * self.w + x) as usize];
            *c = c.max(v);
        }
    }
    /// Bilinear between cell centres.
    fn sample(&self, p: [f64; 2]) -> f64 {
        self.sample_grad(p).0
    }
    /// Bilinear value and its gradient (per metre).
    fn sample_grad(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let fx = p[0] / self.res - 0.5;
        let fy = p[1] / self.res - 0.5;
        let (x0, y0) = (fx.floor(), fy.floor());
        let (ax, ay) = (fx - x0, fy - y0);
        let (x0, y0) = (x0 as i32, y0 as i32);
        let v00 = f64::from(self.at(x0, y0));
        let v10 = f64::from(self.at(x0 + 1, y0));
        let v01 = f64::from(self.at(x0, y0 + 1));
        let v11 = f64::from(self.at(x0 + 1, y0 + 1));
        let v = (v00 * (1.0 - ax) + v10 * ax) * (1.0 - ay) + (v01 * (1.0 - ax) + v11 * ax) * ay;
        let gx = ((v10 - v00) * (1.0 - ay) + (v11 - v01) * ay) / self.res;
        let gy = ((v01 - v00) * (1.0 - ax) + (v11 - v10) * ax) / self.res;
        (v, [gx, gy])
    }
}

/// The occupied cells `pts` blurred by a Gaussian of `sigma` cells (a sum, not a max: a thick wall peaks on
/// its centre line), scaled so that a straight one-cell line of occupied cells peaks at 1; over the box
/// `b` padded by three σ.
fn smooth_field(pts: &[[f64; 2]], w: &[f64], b: &ogm::CellBounds, res: f64, sigma: f64) -> Field {
    let r = (3.0 * sigma).ceil().max(1.0) as i32;
    let mut f = Field::new(
        b.min_kx - r - 1,
        b.min_ky - r - 1,
        b.max_kx + r + 1,
        b.max_ky + r + 1,
        res,
    );
    for (p, w) in pts.iter().zip(w) {
        let (kx, ky) = ((p[0] / res).floor() as i32, (p[1] / res).floor() as i32);
        let (x, y) = (kx - f.kx0, ky - f.ky0);
        if x >= 0 && y >= 0 && x < f.w && y < f.h {
            f.v[(y * f.w + x) as usize] = *w as f32;
        }
    }
    let kernel: Vec<f32> = (-r..=r)
        .map(|k| (-0.5 * f64::from(k * k) / (sigma * sigma)).exp() as f32)
        .collect();
    let ksum: f32 = kernel.iter().sum();
    let (w, h) = (f.w as usize, f.h as usize);
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let v = f.v[y * w + x];
            if v == 0.0 {
                continue;
            }
            for (i, k) in kernel.iter().enumerate() {
                let xx = x as i64 + i as i64 - i64::from(r);
                if (0..w as i64).contains(&xx) {
                    tmp[y * w + xx as usize] += v * k;
                }
            }
        }
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let v = tmp[y * w + x];
            if v == 0.0 {
                continue;
            }
            for (i, k) in kernel.iter().enumerate() {
                let yy = y as i64 + i as i64 - i64::from(r);
                if (0..h as i64).contains(&yy) {
                    out[yy as usize * w + x] += v * k / ksum;
                }
            }
        }
    }
    f.v = out;
    f
}

/// The reference, prepared once for several alignments.
pub struct Reference {
    res: f64,
    likelihood: Field,
    /// distance-to-occupied ≤ 1.5 cells
    near: Field,
    /// clear free space (see [`AlignConfig::free_probability`])
    known: Field,
    coarse: Field,
    /// the final refinement's field ([`smooth_field`]), if any
    smooth: Option<Field>,
    occupied: usize,
}

impl Reference {
    /// Prepares `grid` (the building map) for matching.
    pub fn new(grid: &OccupancyGrid, cfg: &AlignConfig) -> Option<Reference> {
        let fitted = matching_grid(grid, cfg);
        let grid = fitted.as_ref().unwrap_or(grid);
        let res = grid.resolution_m();
        let b = grid.known_bounds()?;
        let pts = occupied_points(grid, cfg.occupied_probability);
        if pts.is_empty() {
            return None;
        }
        let pad = 4;
        let mut likelihood = Field::new(
            b.min_kx - pad,
            b.min_ky - pad,
            b.max_kx + pad,
            b.max_ky + pad,
            res,
        );
        let mut near = Field::new(
            b.min_kx - pad,
            b.min_ky - pad,
            b.max_kx + pad,
            b.max_ky + pad,
            res,
        );
        // Clear free space: cells whose 3 x 3 neighbourhood is all known and below `free_probability`.
        let mut free = Field::new(b.min_kx, b.min_ky, b.max_kx, b.max_ky, res);
        let free_lo = ogm::logodds(cfg.free_probability.clamp(1e-3, 0.5));
        for c in grid.known_cells() {
            if c.logodds < free_lo {
                free.max_at(c.kx, c.ky, 1.0);
            }
        }
        let mut known = Field::new(b.min_kx, b.min_ky, b.max_kx, b.max_ky, res);
        for ky in b.min_ky..=b.max_ky {
            for kx in b.min_kx..=b.max_kx {
                if (-1..=1).all(|dy| (-1..=1).all(|dx| free.at(kx + dx, ky + dy) > 0.0)) {
                    known.max_at(kx, ky, 1.0);
                }
            }
        }
        let r = 3;
        for p in &pts {
            let (kx, ky) = ((p[0] / res).floor() as i32, (p[1] / res).floor() as i32);
            for dy in -r..=r {
                for dx in -r..=r {
                    let d2 = f64::from(dx * dx + dy * dy);
                    likelihood.max_at(kx + dx, ky + dy, (-0.5 * d2).exp() as f32);
                    if d2 <= 2.25 {
                        near.max_at(kx + dx, ky + dy, 1.0);
                    }
                }
            }
        }
        let cr = cfg.coarse_resolution_m.max(res);
        let ck = |v: f64| (v / cr).floor() as i32;
        let (x0, y0) = (
            ck(f64::from(b.min_kx) * res) - 1,
            ck(f64::from(b.min_ky) * res) - 1,
        );
        let (x1, y1) = (
            ck(f64::from(b.max_kx + 1) * res) + 1,
            ck(f64::from(b.max_ky + 1) * res) + 1,
        );
        let mut coarse = Field::new(x0, y0, x1, y1, cr);
        for p in &pts {
            let (kx, ky) = (ck(p[0]), ck(p[1]));
            for dy in -1..=1 {
                for dx in -1..=1 {
                    coarse.max_at(kx + dx, ky + dy, if dx == 0 && dy == 0 { 2.0 } else { 1.0 });
                }
            }
        }
        let weights = occupied_weights(grid, cfg.occupied_probability, cfg.polish_weight_exponent);
        let smooth = (cfg.polish_sigma_cells > 0.0)
            .then(|| smooth_field(&pts, &weights, &b, res, cfg.polish_sigma_cells));
        Some(Reference {
            res,
            likelihood,
            near,
            known,
            coarse,
            smooth,
            occupied: pts.len(),
        })
    }

    /// Occupied cells of the reference.
    pub fn occupied(&self) -> usize {
        self.occupied
    }

    fn likelihood_sum(&self, t: Pose2, pts: &[[f64; 2]]) -> f64 {
        let (s, c) = t.yaw_rad.sin_cos();
        pts.iter()
            .map(|p| {
                self.likelihood
                    .sample([t.x_m + c * p[0] - s * p[1], t.y_m + s * p[0] + c * p[1]])
            })
            .sum()
    }

    /// Levenberg-Marquardt on the smooth field from `t`: minimises Σ w (m − S(T p))² over the points (m: the
    /// field's largest value), i.e. lays the map's walls on the centre lines of the reference's, to a
    /// fraction of a cell. Steps are limited to a cell and a cell's worth of heading at the map's extent;
    /// the result stays within `max_m` and `max_rad` of `t` (else `t`).
    fn polish(&self, t: Pose2, pts: &[[f64; 2]], w: &[f64], max_m: f64, max_rad: f64) -> Pose2 {
        let Some(f) = &self.smooth else {
            return t;
        };
        let m = f64::from(f.v.iter().copied().fold(0f32, f32::max));
        if m <= 0.0 || pts.is_empty() {
            return t;
        }
        let cost = |t: Pose2| -> f64 {
            let (s, c) = t.yaw_rad.sin_cos();
            pts.iter()
                .zip(w)
                .map(|(p, w)| {
                    w * (m - f.sample([t.x_m + c * p[0] - s * p[1], t.y_m + s * p[0] + c * p[1]])).powi(2)
                })
                .sum()
        };
        let extent = pts.iter().map(|p| p[0].hypot(p[1])).fold(self.res, f64::max);
        let (step_m, step_rad) = (self.res, self.res / extent);
        let mut cur = t;
        let mut cur_cost = cost(cur);
        let mut lambda = 1e-3;
        for _ in 0..50 {
            let (s, c) = cur.yaw_rad.sin_cos();
            let mut jtj = [[0.0f64; 3]; 3];
            let mut jtr = [0.0f64; 3];
            for (p, w) in pts.iter().zip(w) {
                let q = [cur.x_m + c * p[0] - s * p[1], cur.y_m + s * p[0] + c * p[1]];
                let (v, g) = f.sample_grad(q);
                let r = m - v;
                // d r / d (x, y, yaw) = -∇S · d q / d (x, y, yaw)
                let j = [
                    -g[0],
                    -g[1],
                    -(g[0] * (-s * p[0] - c * p[1]) + g[1] * (c * p[0] - s * p[1])),
                ];
                for a in 0..3 {
                    jtr[a] += w * j[a] * r;
                    for b in 0..3 {
                        jtj[a][b] += w * j[a] * j[b];
                    }
                }
            }
            let mut improved = false;
            for _ in 0..8 {
                let mut a = jtj;
                for (k, row) in a.iter_mut().enumerate() {
                    row[k] += lambda * jtj[k][k].max(1e-9);
                }
                let Some(d) = solve3(a, [-jtr[0], -jtr[1], -jtr[2]]) else {
                    lambda *= 10.0;
                    continue;
                };
                let scale = (d[0].hypot(d[1]) / step_m).max(d[2].abs() / step_rad).max(1.0);
                let next = Pose2 {
                    x_m: cur.x_m + d[0] / scale,
                    y_m: cur.y_m + d[1] / scale,
                    yaw_rad: cur.yaw_rad + d[2] / scale,
                };
                let next_cost = cost(next);
                if next_cost < cur_cost {
                    let moved = (next.x_m - cur.x_m).hypot(next.y_m - cur.y_m) / step_m
                        + (next.yaw_rad - cur.yaw_rad).abs() / step_rad;
                    cur = next;
                    cur_cost = next_cost;
                    lambda = (lambda / 10.0).max(1e-9);
                    improved = moved > 1e-3;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        if (cur.x_m - t.x_m).hypot(cur.y_m - t.y_m) > max_m || wrap(cur.yaw_rad - t.yaw_rad).abs() > max_rad {
            return t;
        }
        cur
    }

    fn evaluate(&self, t: Pose2, pts: &[[f64; 2]]) -> Alignment {
        let (mut matched, mut overlap) = (0, 0);
        for p in pts {
            let q = transform(t, *p);
            let (kx, ky) = ((q[0] / self.res).floor() as i32, (q[1] / self.res).floor() as i32);
            if self.near.at(kx, ky) > 0.0 {
                matched += 1;
                overlap += 1;
            } else if self.known.at(kx, ky) > 0.0 {
                overlap += 1;
            }
        }
        Alignment {
            x_m: t.x_m,
            y_m: t.y_m,
            yaw_rad: wrap(t.yaw_rad),
            score: if overlap > 0 {
                matched as f64 / overlap as f64
            } else {
                0.0
            },
            matched,
            overlap,
            points: pts.len(),
        }
    }
}

fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// Solves the 3 x 3 system `a x = b` (Gaussian elimination with partial pivoting); `None` if singular.
#[allow(clippy::needless_range_loop)] // row and column indices read as the algebra does
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    for col in 0..3 {
        let piv = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..3 {
            let f = a[row][col] / a[col][col];
            for k in col..3 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let mut v = b[row];
        for k in row + 1..3 {
            v -= a[row][k] * x[k];
        }
        x[row] = v / a[row][row];
    }
    Some(x)
}

/// Scores a given transform of `map` onto the reference (no search).
pub fn score_alignment(reference: &Reference, map: &OccupancyGrid, t: Pose2, cfg: &AlignConfig) -> Alignment {
    let fitted = matching_grid(map, cfg);
    reference.evaluate(
        t,
        &occupied_points(fitted.as_ref().unwrap_or(map), cfg.occupied_probability),
    )
}

/// Max-pooled copies of the coarse field: level `h` holds the max over `[x, x + 2^h) x [y, y + 2^h)`,
/// defined from `x0 - 2^H + 1`.
struct Pyramid {
    x0: i32,
    y0: i32,
    w: i32,
    h: i32,
    levels: Vec<Vec<u8>>,
}

impl Pyramid {
    fn new(f: &Field, height: u32) -> Pyramid {
        let pad = 1 << height;
        let (x0, y0, w, h) = (f.kx0 - pad, f.ky0 - pad, f.w + pad, f.h + pad);
        let mut base = vec![0u8; (w * h) as usize];
        for y in 0..f.h {
            for x in 0..f.w {
                base[((y + pad) * w + x + pad) as usize] = f.v[(y * f.w + x) as usize] as u8;
            }
        }
        let mut levels = vec![base];
        for lvl in 1..=height {
            let s = 1i32 << (lvl - 1);
            let prev = &levels[(lvl - 1) as usize];
            let get = |x: i32, y: i32| -> u8 {
                if x < w && y < h {
                    prev[(y * w + x) as usize]
                } else {
                    0
                }
            };
            let mut next = vec![0u8; (w * h) as usize];
            for y in 0..h {
                for x in 0..w {
                    next[(y * w + x) as usize] = get(x, y)
                        .max(get(x + s, y))
                        .max(get(x, y + s))
                        .max(get(x + s, y + s));
                }
            }
            levels.push(next);
        }
        Pyramid { x0, y0, w, h, levels }
    }
    #[inline]
    fn at(&self, level: usize, kx: i32, ky: i32) -> u32 {
        let (x, y) = (kx - self.x0, ky - self.y0);
        if x < 0 || y < 0 || x >= self.w || y >= self.h {
            0
        } else {
            u32::from(self.levels[level][(y * self.w + x) as usize])
        }
    }
}

#[derive(Clone, Copy)]
struct Candidate {
    rot: usize,
    tx: i32,
    ty: i32,
    score: u32,
}

/// Aligns `map` (a robot's own frame) onto `reference` (the building frame) without a prior.
pub fn align_maps(
    reference: &Reference,
    map: &OccupancyGrid,
    cfg: &AlignConfig,
) -> Result<Alignment, AlignError> {
    align_maps_near(reference, map, cfg, None)
}

/// [`align_maps`], searching only near a rough start when one is given.
pub fn align_maps_near(
    reference: &Reference,
    map: &OccupancyGrid,
    cfg: &AlignConfig,
    hint: Option<StartHint>,
) -> Result<Alignment, AlignError> {
    let fitted = matching_grid(map, cfg);
    let pts = occupied_points(fitted.as_ref().unwrap_or(map), cfg.occupied_probability);
    if pts.len() < cfg.min_points {
        return Err(AlignError::TooFewPoints {
            points: pts.len(),
            min: cfg.min_points,
        });
    }
    if reference.occupied == 0 {
        return Err(AlignError::EmptyReference);
    }
    let cr = reference.coarse.res;
    // The map's coarse points (unique coarse cells).
    let mut coarse_pts: Vec<(i32, i32)> = pts
        .iter()
        .map(|p| ((p[0] / cr).floor() as i32, (p[1] / cr).floor() as i32))
        .collect();
    coarse_pts.sort_unstable();
    coarse_pts.dedup();
    let cpts: Vec<[f64; 2]> = coarse_pts
        .iter()
        .map(|&(x, y)| [(f64::from(x) + 0.5) * cr, (f64::from(y) + 0.5) * cr])
        .collect();
    let dmax = cpts.iter().map(|p| p[0].hypot(p[1])).fold(cr, f64::max);
    let dtheta = (1.0 - cr * cr / (2.0 * dmax * dmax))
        .clamp(-1.0, 1.0)
        .acos()
        .max(1e-3);
    let n_rot = (std::f64::consts::TAU / dtheta).ceil() as usize;
    let dtheta = std::f64::consts::TAU / n_rot as f64;

    let height = 5u32;
    let pyr = Pyramid::new(&reference.coarse, height);
    // Rotated points in coarse cells, per heading.
    let rotated: Vec<Vec<(i32, i32)>> = (0..n_rot)
        .map(|i| {
            let (s, c) = (i as f64 * dtheta).sin_cos();
            cpts.iter()
                .map(|p| {
                    (
                        ((c * p[0] - s * p[1]) / cr).floor() as i32,
                        ((s * p[0] + c * p[1]) / cr).floor() as i32,
                    )
                })
                .collect()
        })
        .collect();
    let score = |rot: usize, tx: i32, ty: i32, level: usize| -> u32 {
        rotated[rot]
            .iter()
            .map(|&(x, y)| pyr.at(level, x + tx, y + ty))
            .sum()
    };
    let step = 1i32 << height;
    let (fx0, fy0) = (reference.coarse.kx0, reference.coarse.ky0);
    let (fx1, fy1) = (fx0 + reference.coarse.w, fy0 + reference.coarse.h);
    let in_window_rot = |rot: usize| {
        hint.is_none_or(|h| wrap(rot as f64 * dtheta - h.pose.yaw_rad).abs() <= h.window_rad + dtheta)
    };
    // A leaf (or a block of `size` cells) is inside the window.
    let in_window = move |tx: i32, ty: i32, size: i32| {
        hint.is_none_or(|h| {
            let (x0, x1) = (f64::from(tx) * cr, f64::from(tx + size) * cr);
            let (y0, y1) = (f64::from(ty) * cr, f64::from(ty + size) * cr);
            x1 >= h.pose.x_m - h.window_m
                && x0 <= h.pose.x_m + h.window_m
                && y1 >= h.pose.y_m - h.window_m
                && y0 <= h.pose.y_m + h.window_m
        })
    };
    let mut top = Vec::new();
    for (rot, rp) in rotated.iter().enumerate() {
        if !in_window_rot(rot) {
            continue;
        }
        let (minx, maxx) = rp
            .iter()
            .fold((i32::MAX, i32::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
        let (miny, maxy) = rp
            .iter()
            .fold((i32::MAX, i32::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
        let mut ty = fy0 - maxy - step;
        while ty <= fy1 - miny {
            let mut tx = fx0 - maxx - step;
            while tx <= fx1 - minx {
                let s = score(rot, tx, ty, height as usize);
                if s > 0 && in_window(tx, ty, step) {
                    top.push(Candidate {
                        rot,
                        tx,
                        ty,
                        score: s,
                    });
                }
                tx += step;
            }
            ty += step;
        }
    }
    top.sort_by(|a, b| {
        b.score
            .cmp(&a.score)
            .then((a.rot, a.tx, a.ty).cmp(&(b.rot, b.tx, b.ty)))
    });
    // Depth-first branch and bound; leaves for which `exclude` holds are skipped (their blocks' bounds stay
    // valid upper bounds).
    #[allow(clippy::too_many_arguments)]
    fn descend(
        c: Candidate,
        level: u32,
        best: &mut Candidate,
        found: &mut bool,
        score: &dyn Fn(usize, i32, i32, usize) -> u32,
        exclude: &dyn Fn(&Candidate) -> bool,
    ) {
        if c.score <= best.score && *found || c.score < best.score {
            return;
        }
        if level == 0 {
            if !exclude(&c) {
                *best = c;
                *found = true;
            }
            return;
        }
        let l = level - 1;
        let s = 1i32 << l;
        let mut kids: Vec<Candidate> = [(0, 0), (s, 0), (0, s), (s, s)]
            .iter()
            .map(|&(dx, dy)| Candidate {
                rot: c.rot,
                tx: c.tx + dx,
                ty: c.ty + dy,
                score: score(c.rot, c.tx + dx, c.ty + dy, l as usize),
            })
            .collect();
        kids.sort_by_key(|k| std::cmp::Reverse(k.score));
        for k in kids {
            if k.score <= best.score && *found || k.score < best.score {
                break;
            }
            descend(k, l, best, found, score, exclude);
        }
    }
    let search = |exclude: &dyn Fn(&Candidate) -> bool| -> Option<Candidate> {
        let mut best = Candidate {
            rot: 0,
            tx: 0,
            ty: 0,
            score: (cfg.min_matched as u32 / 2).max(1),
        };
        let mut found = false;
        for c in &top {
            if c.score <= best.score && found || c.score < best.score {
                break;
            }
            descend(*c, height, &mut best, &mut found, &score, exclude);
        }
        found.then_some(best)
    };
    // The coarse pose: cell (x, y) of a rotated point is floor(R p / cr); a translation of t cells moves it t.
    // Fine: a shrinking grid search on the likelihood field.
    let refine = |best: Candidate| -> Pose2 {
        let mut t = Pose2 {
            x_m: f64::from(best.tx) * cr,
            y_m: f64::from(best.ty) * cr,
            yaw_rad: best.rot as f64 * dtheta,
        };
        let (mut sxy, mut syaw) = (cr / 2.0, dtheta / 2.0);
        let mut cur = reference.likelihood_sum(t, &pts);
        while sxy >= cfg.fine_step_m {
            loop {
                let mut improved = false;
                for k in -2..=2 {
                    for j in -2..=2 {
                        for i in -2..=2 {
                            if i == 0 && j == 0 && k == 0 {
                                continue;
                            }
                            let c = Pose2 {
                                x_m: t.x_m + f64::from(i) * sxy,
                                y_m: t.y_m + f64::from(j) * sxy,
                                yaw_rad: t.yaw_rad + f64::from(k) * syaw,
                            };
                            let v = reference.likelihood_sum(c, &pts);
                            if v > cur + 1e-9 {
                                cur = v;
                                t = c;
                                improved = true;
                            }
                        }
                    }
                }
                if !improved {
                    break;
                }
            }
            sxy /= 2.0;
            syaw /= 2.0;
        }
        t
    };
    let outside = |c: &Candidate| !in_window(c.tx, c.ty, 1);
    let Some(first) = search(&outside) else {
        return Err(AlignError::PoorMatch {
            score: 0.0,
            min_score: cfg.min_score,
            matched: 0,
            min_matched: cfg.min_matched,
            best: reference.evaluate(Pose2::default(), &pts),
        });
    };
    // Last, to a fraction of a cell on the smooth field, within a coarse cell and step of the fine result.
    let t = refine(first);
    let map_grid = fitted.as_ref().unwrap_or(map);
    let weights = occupied_weights(map_grid, cfg.occupied_probability, cfg.polish_weight_exponent);
    let t = reference.polish(t, &pts, &weights, cr, dtheta);
    let a = reference.evaluate(t, &pts);
    // The fine search may walk out of a hint's window: then the window holds no match.
    let outside_hint = hint.is_some_and(|h| {
        (a.x_m - h.pose.x_m).abs() > h.window_m + cr
            || (a.y_m - h.pose.y_m).abs() > h.window_m + cr
            || wrap(a.yaw_rad - h.pose.yaw_rad).abs() > h.window_rad + dtheta
    });
    if outside_hint || a.score < cfg.min_score || a.matched < cfg.min_matched {
        return Err(AlignError::PoorMatch {
            score: a.score,
            min_score: cfg.min_score,
            matched: a.matched,
            min_matched: cfg.min_matched,
            best: a,
        });
    }
    // Ambiguity: the best match elsewhere (another heading by 15° or more, or 1 m or more away) must be
    // clearly worse, or the match is refused (a corridor seen from both ends matches itself turned round).
    let n_excl = ((15f64.to_radians() / dtheta).ceil() as usize).max(1);
    let r_excl = (1.0 / cr).ceil() as i32;
    let near_first = |c: &Candidate| {
        let dr = c.rot.abs_diff(first.rot);
        let dr = dr.min(n_rot - dr);
        outside(c) || (dr < n_excl && (c.tx - first.tx).abs() < r_excl && (c.ty - first.ty).abs() < r_excl)
    };
    if let Some(second) = search(&near_first) {
        let b = reference.evaluate(refine(second), &pts);
        // A second start that refines back onto the best is the same match.
        let elsewhere = (b.x_m - a.x_m).hypot(b.y_m - a.y_m) >= 0.5
            || wrap(b.yaw_rad - a.yaw_rad).abs() >= 7.5f64.to_radians();
        if elsewhere && b.matched as f64 >= cfg.max_ambiguity * a.matched as f64 {
            return Err(AlignError::Ambiguous { best: a, second: b });
        }
    }
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ogm::GridConfig;

    /// A room with features, as laser scans from a few poses, in the frame `start` (building → map: the
    /// map frame's origin is `start`).
    fn room_map(start: Pose2, views: &[[f64; 2]]) -> OccupancyGrid {
        // Walls of an irregular room (building frame), a pillar and a notch.
        let walls: Vec<([f64; 2], [f64; 2])> = vec![
            ([0.0, 0.0], [12.0, 0.0]),
            ([12.0, 0.0], [12.0, 5.0]),
            ([12.0, 5.0], [7.0, 5.0]),
            ([7.0, 5.0], [7.0, 8.0]),
            ([7.0, 8.0], [0.0, 8.0]),
            ([0.0, 8.0], [0.0, 0.0]),
            ([3.0, 3.0], [3.6, 3.0]),
            ([3.6, 3.0], [3.6, 3.6]),
            ([9.0, 1.5], [10.5, 2.5]),
        ];
        scan_map(&walls, start, views)
    }

    /// Another building: a corridor with rooms off it, a column and a slanted wall.
    fn other_world_map(start: Pose2, views: &[[f64; 2]]) -> OccupancyGrid {
        let walls: Vec<([f64; 2], [f64; 2])> = vec![
            ([0.0, 2.0], [14.0, 2.0]),
            ([0.0, 4.5], [4.0, 4.5]),
            ([5.2, 4.5], [9.0, 4.5]),
            ([10.0, 4.5], [14.0, 4.5]),
            ([0.0, 2.0], [0.0, 4.5]),
            ([14.0, 2.0], [14.0, 4.5]),
            ([4.0, 4.5], [4.0, 8.0]),
            ([9.0, 4.5], [9.0, 7.0]),
            ([9.0, 7.0], [4.0, 8.0]),
            ([6.0, 6.0], [6.4, 6.0]),
            ([6.4, 6.0], [6.4, 6.4]),
        ];
        scan_map(&walls, start, views)
    }

    /// Laser scans of `walls` from `views` (building frame) into a map in the frame `start`.
    fn scan_map(walls: &[([f64; 2], [f64; 2])], start: Pose2, views: &[[f64; 2]]) -> OccupancyGrid {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        let inv = |p: [f64; 2]| {
            let (s, c) = start.yaw_rad.sin_cos();
            let (dx, dy) = (p[0] - start.x_m, p[1] - start.y_m);
            [c * dx + s * dy, -s * dx + c * dy]
        };
        for v in views {
            let mut pts = Vec::new();
            for i in 0..720 {
                let a = i as f64 * std::f64::consts::TAU / 720.0;
                let d = [a.cos(), a.sin()];
                let mut best = f64::INFINITY;
                for (p, q) in walls {
                    let e = [q[0] - p[0], q[1] - p[1]];
                    let den = d[0] * e[1] - d[1] * e[0];
                    if den.abs() < 1e-12 {
                        continue;
                    }
                    let w = [p[0] - v[0], p[1] - v[1]];
                    let t = (w[0] * e[1] - w[1] * e[0]) / den;
                    let u = (w[0] * d[1] - w[1] * d[0]) / den;
                    if t > 0.0 && (0.0..=1.0).contains(&u) {
                        best = best.min(t);
                    }
                }
                if best.is_finite() && best < 10.0 {
                    pts.push(inv([v[0] + d[0] * best, v[1] + d[1] * best]));
                }
            }
            let pts: Vec<[f32; 2]> = pts.iter().map(|p| [p[0] as f32, p[1] as f32]).collect();
            let o = inv(*v);
            for _ in 0..3 {
                g.insert_scan_octomap([o[0] as f32, o[1] as f32], &pts, Some(16.0));
            }
        }
        g
    }

    #[test]
    fn finds_an_unknown_start_pose_within_centimetres() {
        let reference = room_map(Pose2::default(), &[[2.0, 2.0], [5.0, 6.0], [10.0, 3.0]]);
        let start = Pose2 {
            x_m: 6.3,
            y_m: 2.1,
            yaw_rad: 2.2,
        };
        let map = room_map(start, &[[6.3, 2.1], [9.5, 4.0], [4.0, 5.0]]);
        let cfg = AlignConfig::default();
        let r = Reference::new(&reference, &cfg).unwrap();
        let a = align_maps(&r, &map, &cfg).unwrap();
        let err_m = (a.x_m - start.x_m).hypot(a.y_m - start.y_m);
        let err_deg = wrap(a.yaw_rad - start.yaw_rad).abs().to_degrees();
        assert!(err_m < 0.05 && err_deg < 0.5, "{a:?}: {err_m} m, {err_deg} deg");
        assert!(a.score > 0.8, "{a:?}");
        // The configured pose scores the same.
        let s = score_alignment(&r, &map, start, &cfg);
        assert!(s.score > 0.8, "{s:?}");
    }

    #[test]
    fn a_start_hint_bounds_the_search() {
        let reference = room_map(Pose2::default(), &[[2.0, 2.0], [5.0, 6.0], [10.0, 3.0]]);
        let start = Pose2 {
            x_m: 6.3,
            y_m: 2.1,
            yaw_rad: 2.2,
        };
        let map = room_map(start, &[[6.3, 2.1], [9.5, 4.0], [4.0, 5.0]]);
        let cfg = AlignConfig::default();
        let r = Reference::new(&reference, &cfg).unwrap();
        let near = StartHint {
            pose: Pose2 {
                x_m: 6.6,
                y_m: 1.9,
                yaw_rad: 2.3,
            },
            window_m: 1.0,
            window_rad: 20f64.to_radians(),
        };
        let a = align_maps_near(&r, &map, &cfg, Some(near)).unwrap();
        assert!((a.x_m - start.x_m).hypot(a.y_m - start.y_m) < 0.05, "{a:?}");
        // A window that does not hold the true start finds nothing good there.
        let wrong = StartHint {
            pose: Pose2 {
                x_m: 2.0,
                y_m: 6.0,
                yaw_rad: -0.5,
            },
            ..near
        };
        match align_maps_near(&r, &map, &cfg, Some(wrong)) {
            Ok(a) => panic!("accepted {a:?} from a window away from the start"),
            Err(e) => assert!(
                matches!(e, AlignError::PoorMatch { .. } | AlignError::Ambiguous { .. }),
                "{e}"
            ),
        }
    }

    #[test]
    fn a_map_of_another_place_is_refused() {
        let reference = room_map(Pose2::default(), &[[2.0, 2.0], [5.0, 6.0]]);
        // A long plain corridor that exists nowhere in the reference.
        let mut other = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        for k in 0..30 {
            let x = k as f64 * 0.5;
            let pts: Vec<[f64; 2]> = (0..20)
                .flat_map(|i| {
                    let xi = x - 1.0 + 0.1 * i as f64;
                    [
                        [xi, 0.9 + 0.3 * (xi * 1.7).sin()],
                        [xi, -0.9 - 0.4 * (xi * 0.9).cos()],
                    ]
                })
                .collect();
            let pts: Vec<[f32; 2]> = pts.iter().map(|p| [p[0] as f32, p[1] as f32]).collect();
            for _ in 0..3 {
                other.insert_scan_octomap([x as f32, 0.0], &pts, Some(16.0));
            }
        }
        let cfg = AlignConfig::default();
        let r = Reference::new(&reference, &cfg).unwrap();
        match align_maps(&r, &other, &cfg) {
            Err(AlignError::PoorMatch { score, .. }) => assert!(score < cfg.min_score),
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    /// A corridor 6 m long and 2 m wide seen through (free inside, walls at its sides), as a grid.
    fn corridor_grid(extra_wall_y_m: Option<f64>, walls: bool) -> OccupancyGrid {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        for kx in 0..120 {
            if walls {
                g.set_logodds_at_key(kx, -1, Some(2.0));
                g.set_logodds_at_key(kx, 40, Some(2.0));
            }
            if let Some(y) = extra_wall_y_m {
                g.set_logodds_at_key(kx, (y / 0.05).floor() as i32, Some(2.0));
            }
        }
        g
    }

    #[test]
    fn only_walls_across_seen_free_space_count_against_a_match() {
        let mut reference = corridor_grid(None, true);
        for kx in 0..120 {
            for ky in 0..40 {
                reference.set_logodds_at_key(kx, ky, Some(-1.5));
            }
        }
        let cfg = AlignConfig::default();
        let r = Reference::new(&reference, &cfg).unwrap();
        let at = |g: &OccupancyGrid| score_alignment(&r, g, Pose2::default(), &cfg);
        // The walls alone match.
        let same = at(&corridor_grid(None, true));
        assert!(same.score > 0.99 && same.matched == 240, "{same:?}");
        // A wall 1 m beyond the corridor's side, where the reference saw nothing: no say either way.
        let beyond = at(&corridor_grid(Some(3.0), true));
        assert!(
            (beyond.score - same.score).abs() < 1e-9 && beyond.overlap == same.overlap,
            "{beyond:?}"
        );
        // A wall down the corridor's middle, which the reference saw through: refutes.
        let across = at(&corridor_grid(Some(1.0), true));
        // (its two end cells border space the reference did not see: no say)
        assert_eq!(across.overlap, 240 + 118, "{across:?}");
        assert!((across.score - 240.0 / 358.0).abs() < 1e-9, "{across:?}");
        // A map of nothing but walls across the free space is refused by the score.
        let wrong = at(&corridor_grid(Some(1.0), false));
        assert!(wrong.score < cfg.min_score && wrong.overlap == 118, "{wrong:?}");
    }

    #[test]
    fn a_map_of_another_building_is_refused_in_a_hint_window() {
        let reference = room_map(Pose2::default(), &[[2.0, 2.0], [5.0, 6.0], [10.0, 3.0]]);
        let cfg = AlignConfig::default();
        let r = Reference::new(&reference, &cfg).unwrap();
        // Another building's map, and a hint that puts it where the room is: the window holds no match.
        for (start, view) in [
            (
                Pose2 {
                    x_m: 6.3,
                    y_m: 2.1,
                    yaw_rad: 2.2,
                },
                [[2.0, 3.2], [7.0, 3.2], [6.5, 5.5]],
            ),
            (
                Pose2 {
                    x_m: 3.0,
                    y_m: 4.0,
                    yaw_rad: 0.0,
                },
                [[11.0, 3.2], [2.0, 3.2], [5.0, 7.0]],
            ),
        ] {
            let other = other_world_map(start, &view);
            let hint = StartHint {
                pose: start,
                window_m: 1.0,
                window_rad: 20f64.to_radians(),
            };
            match align_maps_near(&r, &other, &cfg, Some(hint)) {
                Ok(a) => panic!("accepted a map of another building: {a:?}"),
                Err(e) => assert!(
                    matches!(e, AlignError::PoorMatch { .. } | AlignError::Ambiguous { .. }),
                    "{e}"
                ),
            }
        }
    }

    #[test]
    fn too_early_to_align() {
        let reference = room_map(Pose2::default(), &[[2.0, 2.0]]);
        let empty = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        let cfg = AlignConfig::default();
        let r = Reference::new(&reference, &cfg).unwrap();
        assert!(matches!(
            align_maps(&r, &empty, &cfg),
            Err(AlignError::TooFewPoints { .. })
        ));
    }
}
