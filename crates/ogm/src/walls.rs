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
//!    squares (weighted by how far each cell is above the occupied threshold; three times, on the cells
//!    near the fitted line), and is cut where consecutive cells are more than [`WallConfig::max_gap_m`]
//!    apart (doors, ends of walls); stray end clusters go. With the grid's hit centroids
//!    ([`extract_walls_with`], [`HitCentroids`]) the cells vote at the centroid of the detections that fell
//!    in them, and each piece's final line is fitted on every detection around it, occupied cell or not:
//!    clearing removes the beam's spread in front of a wall but not behind it, so the occupied cells alone
//!    put the wall a centimetre or two behind the surface, which is a whole cell at 2 cm;
//! 3. a piece with at least [`WallConfig::min_support_m`] of occupied cells over at least
//!    [`WallConfig::min_length_m`] is a wall (3x the support off the main axes, the strongest walls'
//!    direction mod 90°); its cells and the spread beside it leave the vote (within
//!    [`WallConfig::absorb_m`] of its ends only the cells on its line: a short wall meeting it at a corner
//!    keeps its first cells for its own fit), and the next line follows;
//! 4. with the sensor positions ([`extract_walls_seen_from`]), a wall parallel behind another at once or
//!    twice the sensor's distance in front of it is a mirror ghost: it and its cells are removed; so is a
//!    wall, or a cluster of cells touching no wall, that the sensor saw mostly behind an occupied cell that
//!    mirrors an occupied cell onto it ([`WallConfig::image_ratio`]: the image of a glint too short to fit
//!    as a wall, such as a metal box's short plate);
//! 5. the walls are drawn into the map one cell thick; occupied cells beside a wall (projecting onto it, or
//!    within [`WallConfig::tolerance_m`] of an end) within [`WallConfig::absorb_m`] of it but more than
//!    [`WallConfig::keep_cells`] off its line (the beam's spread) become unknown, and so
//!    do free cells within [`WallConfig::guard_band_m`] of it;
//! 6. small clusters that touch no wall ([`WallConfig::speck_max_area_m2`]: floor clutter, false alarms)
//!    become unknown;
//! 7. with the hit centroids, free cells in which a detection fell become unknown
//!    ([`WallConfig::hit_cells_not_free`]: a thin wall that rays cross but that echoes now and then).
//!
//! Other occupied cells (a pillar, a box too small to fit) are left as they are.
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

use crate::centroids::{CellCentroid, HitCentroids};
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
    /// Occupied cells this close to a wall, but farther than `keep_cells` from its line, become unknown,
    /// m (0 keeps them): the wall is drawn thin, not as the beam's spread around its spots. Only cells
    /// beside the wall count (projecting onto it, or within `tolerance_m` of an end), so a short wall
    /// meeting it at a corner keeps its cells.
    pub absorb_m: f64,
    /// Occupied cells within this many cells of a wall's line are kept (1: the line and its neighbours).
    pub keep_cells: f64,
    /// A wall's support over its length in cells (occupied cells per cell of length) is at least this.
    pub min_density: f64,
    /// Clusters of occupied cells at a wall's ends with less than this much of cells (cells × cell size)
    /// are dropped (a stray cell does not stretch a wall by a gap), m: 0.15 is 3 cells at 5 cm, 8 at 2 cm,
    /// where clutter of 3 cells had stretched a corridor wall 1.6 m across an opening.
    pub min_end_cluster_m: f64,
    /// Walls within this angle of the main axes (the strongest walls' direction, mod 90°) are ordinary, rad.
    pub axis_tolerance_rad: f64,
    /// Walls at other angles need this many times the support (0 = no axis prior).
    pub off_axis_support_factor: f64,
    /// Free cells (value at most `free_value`) within this distance of a wall become unknown: a wall's
    /// position is known to about a cell, so the cells beside its line are not known free, m.
    pub guard_band_m: f64,
    /// See `guard_band_m` (map_server's free threshold 0.25 is 25).
    pub free_value: i8,
    /// With the grid's hit centroids ([`extract_walls_with`]): a free cell (at most `free_value`) in which a
    /// mapped detection fell becomes unknown. Clearing rays cross thin walls (drywall, cardboard) that give
    /// an echo now and then; the echoes say the cell is not empty.
    pub hit_cells_not_free: bool,
    /// A wall parallel behind another at the sensor's distance in front of it, within this fraction of
    /// that distance (at least 0.5 m), is a mirror ghost (0 keeps mirror images). See also `image_ratio`.
    pub mirror_tolerance: f64,
    /// A wall or a cluster touching no wall is a mirror image too (0 = off) when the observers see it behind
    /// an occupied cell whose reflection of it (normal to the line of sight) lands on an occupied cell at least
    /// this many times as often as directly or behind something that mirrors nothing: the image of a glint
    /// too short to be a wall, such as a metal box's short plate.
    pub image_ratio: f64,
    /// For that test: how far from the reflected position the occupied cell may lie along the line of sight,
    /// as a fraction of the point's depth behind the cell in front (at least 0.1 m).
    pub image_tolerance: f64,
    /// Clusters of occupied cells of at most this area that touch no wall, and whose strongest cell is at
    /// most `speck_max_value`, are removed (0 keeps them): floor clutter and false alarms seen a few times,
    /// m² (an area, so a speck is the same speck at any cell size: 0.03, about 17 cm x 17 cm, is 12 cells
    /// at 5 cm and 75 at 2 cm). Multipath blobs of a metal room and what a person left are mostly this
    /// small. So is a chair leg: the saved map is not where a robot should look for obstacles that small
    /// (the live grid keeps them).
    pub speck_max_area_m2: f64,
    /// See `speck_max_area_m2`.
    pub speck_max_value: i8,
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
            keep_cells: 1.0,
            min_density: 0.3,
            min_end_cluster_m: 0.15,
            axis_tolerance_rad: 0.09,
            off_axis_support_factor: 3.0,
            guard_band_m: 0.1,
            mirror_tolerance: 0.35,
            image_ratio: 2.0,
            image_tolerance: 0.25,
            speck_max_area_m2: 0.03,
            speck_max_value: 100,
            free_value: 25,
            hit_cells_not_free: true,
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
            ("keep_cells", self.keep_cells),
            ("min_density", self.min_density),
            ("axis_tolerance_rad", self.axis_tolerance_rad),
            ("off_axis_support_factor", self.off_axis_support_factor),
            ("guard_band_m", self.guard_band_m),
            ("mirror_tolerance", self.mirror_tolerance),
            ("image_ratio", self.image_ratio),
            ("image_tolerance", self.image_tolerance),
            ("min_end_cluster_m", self.min_end_cluster_m),
            ("speck_max_area_m2", self.speck_max_area_m2),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(WallConfigError::Length { field, value });
            }
        }
        for (field, value) in [
            ("occupied_value", self.occupied_value),
            ("wall_value", self.wall_value),
            ("speck_max_value", self.speck_max_value),
            ("free_value", self.free_value),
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

/// Fits straight walls to `map`'s occupied cells and draws them back (see the module docs). With
/// `cfg.enabled == false` (or an invalid config, or an empty map) the map is returned unchanged.
pub fn extract_walls(map: &OccupancyArray, cfg: &WallConfig) -> WallMap {
    extract_walls_seen_from(map, cfg, &[])
}

/// [`extract_walls`] knowing where the sensor was (map frame, m; e.g. a position every 10 cm of the
/// trajectory): a wall that lies parallel behind another, overlapping it, at about once or twice the
/// sensor's distance in front of it is that wall's mirror image (a multipath ghost of a specular surface:
/// the first-order image, or the echo that crossed the room and back first), and it and its cells are
/// removed instead of drawn.
pub fn extract_walls_seen_from(map: &OccupancyArray, cfg: &WallConfig, observers_m: &[[f64; 2]]) -> WallMap {
    extract_walls_with(map, cfg, observers_m, None)
}

/// [`extract_walls_seen_from`] knowing where in each cell the detections fell: the lines are fitted
/// through the hit centroids of the occupied cells ([`HitCentroids`], kept beside the grid) instead of
/// the cell centres, so a wall lands on the right row of small cells. Cells without a centroid vote at
/// their centre; which cells are occupied is still the map's call.
pub fn extract_walls_with(
    map: &OccupancyArray,
    cfg: &WallConfig,
    observers_m: &[[f64; 2]],
    centroids: Option<&HitCentroids>,
) -> WallMap {
    let unchanged = || WallMap {
        map: map.clone(),
        walls: Vec::new(),
    };
    let (w, h) = (map.width as usize, map.height as usize);
    let res = map.resolution_m;
    if !cfg.enabled || cfg.validate().is_err() || map.data.len() != w * h || res.is_nan() || res <= 0.0 {
        return unchanged();
    }
    // Occupied cell centres, in cells, and their fit weights: how far above the occupied threshold a
    // cell is (the spots' centres weigh most).
    let occupied = |v: &&i8| **v >= cfg.occupied_value;
    // Every hit cell's centroid (cell units) and weight, in cell order.
    let to_cells = |i: usize, c: &CellCentroid| {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        [
            ((c.x_m - map.origin_x_m) / res).clamp(x, x + 0.999_999),
            ((c.y_m - map.origin_y_m) / res).clamp(y, y + 0.999_999),
        ]
    };
    let sub: Vec<(usize, CellCentroid)> = centroids.map(|c| c.in_array(map)).unwrap_or_default();
    let mut next = sub.iter().peekable();
    let pts: Vec<[f64; 2]> = map
        .data
        .iter()
        .enumerate()
        .filter(|(_, v)| occupied(v))
        .map(|(i, _)| {
            while next.next_if(|(j, _)| *j < i).is_some() {}
            match next.peek() {
                Some((j, c)) if *j == i => to_cells(i, c),
                _ => [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5],
            }
        })
        .collect();
    // Every cell's hits, occupied or not (cell units, weights): the final offset of a wall is fitted on
    // these, since the beam's spread is cleared on the sensor's side of a wall and kept behind it, so the
    // occupied cells alone lie a little behind the surface.
    let hits: Vec<Weighted> = sub
        .iter()
        .map(|(i, c)| (to_cells(*i, c), f64::from(c.weight)))
        .collect();
    let wts: Vec<f64> = map
        .data
        .iter()
        .filter(occupied)
        .map(|v| f64::from(*v - cfg.occupied_value) + 1.0)
        .collect();
    let cloud = Cloud {
        pts: &pts,
        wts: &wts,
        hits: &hits,
    };
    let segs = find_walls(&cloud, w, h, res, cfg);
    if segs.is_empty() {
        return unchanged();
    }
    let to_m = |p: [f64; 2]| [map.origin_x_m + p[0] * res, map.origin_y_m + p[1] * res];
    let all: Vec<Wall> = segs
        .iter()
        .map(|sg| Wall {
            a_m: to_m(sg.a),
            b_m: to_m(sg.b),
            support_cells: sg.support,
        })
        .collect();
    let mut ghosts = mirror_ghosts(&all, observers_m, cfg);
    let mirrors = if observers_m.is_empty() || cfg.mirror_tolerance <= 0.0 || cfg.image_ratio <= 0.0 {
        MirrorMask {
            mask: Vec::new(),
            grow_m: 0.0,
            w: 0,
            h: 0,
            res,
            origin_m: [0.0, 0.0],
        }
    } else {
        MirrorMask::new(map, cfg)
    };
    for (g, wall) in ghosts.iter_mut().zip(&all) {
        let on_wall = |f: f64| {
            [
                wall.a_m[0] + f * (wall.b_m[0] - wall.a_m[0]),
                wall.a_m[1] + f * (wall.b_m[1] - wall.a_m[1]),
            ]
        };
        if !*g
            && seen_only_as_an_image(
                &mirrors,
                &[on_wall(0.25), on_wall(0.5), on_wall(0.75)],
                observers_m,
                cfg,
                None,
            )
        {
            *g = true;
        }
    }
    let mut out = map.clone();
    // Ghost walls: their cells go, and they are not drawn.
    let absorb = cfg.absorb_m / res;
    for (sg, _) in segs.iter().zip(&ghosts).filter(|(_, g)| **g) {
        for p in &pts {
            if dist_to_segment(*p, sg.a, sg.b) <= absorb.max(cfg.tolerance_m / res) {
                let (x, y) = (p[0] as usize, p[1] as usize);
                if let Some(v) = out.data.get_mut(y * w + x) {
                    *v = -1;
                }
            }
        }
    }
    let (segs, walls): (Vec<Seg>, Vec<Wall>) = segs
        .into_iter()
        .zip(all)
        .zip(&ghosts)
        .filter(|(_, g)| !**g)
        .map(|(pair, _)| pair)
        .unzip();
    // The spread around the walls: occupied cells near a wall that are on none.
    if absorb > 0.0 {
        let end_cap = cfg.tolerance_m / res;
        for p in &pts {
            let d = segs
                .iter()
                .map(|sg| dist_beside_segment(*p, sg.a, sg.b, end_cap))
                .fold(f64::INFINITY, f64::min);
            if d > cfg.keep_cells && d <= absorb {
                let (x, y) = (p[0] as usize, p[1] as usize);
                if let Some(v) = out.data.get_mut(y * w + x) {
                    *v = -1;
                }
            }
        }
    }
    // The guard band: free cells beside a wall are not known free.
    let band = cfg.guard_band_m / res;
    if band > 0.0 {
        for sg in &segs {
            let (lo_x, hi_x) = (sg.a[0].min(sg.b[0]) - band, sg.a[0].max(sg.b[0]) + band);
            let (lo_y, hi_y) = (sg.a[1].min(sg.b[1]) - band, sg.a[1].max(sg.b[1]) + band);
            let (x0, x1) = (
                lo_x.floor().max(0.0) as usize,
                (hi_x.ceil().max(0.0) as usize).min(w),
            );
            let (y0, y1) = (
                lo_y.floor().max(0.0) as usize,
                (hi_y.ceil().max(0.0) as usize).min(h),
            );
            for y in y0..y1 {
                for x in x0..x1 {
                    let c = [x as f64 + 0.5, y as f64 + 0.5];
                    if dist_to_segment(c, sg.a, sg.b) <= band + 0.5
                        && let Some(v) = out.data.get_mut(y * w + x)
                        && (0..=cfg.free_value).contains(v)
                    {
                        *v = -1;
                    }
                }
            }
        }
    }
    // Specks: small clusters of occupied cells away from every wall (floor clutter, multipath blobs, a
    // false alarm seen twice) go, as strong as `speck_max_value` allows (by default any).
    if cfg.speck_max_area_m2 > 0.0 {
        remove_specks(&mut out, &mirrors, observers_m, cfg, &segs);
    }
    // Draw the walls.
    for sg in &segs {
        let (a, b) = (sg.a, sg.b);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        for st in 0..=steps {
            let f = st as f64 / steps as f64;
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
    // A cell the radar saw a reflection in is not known free: rays through a thin wall (drywall, a
    // cardboard box) clear it, but its own echoes say something is there.
    if cfg.hit_cells_not_free {
        for (i, _) in &sub {
            if let Some(v) = out.data.get_mut(*i)
                && (0..=cfg.free_value).contains(v)
            {
                *v = -1;
            }
        }
    }
    WallMap { map: out, walls }
}

/// What the walls are fitted to, in cell units.
struct Cloud<'a> {
    /// the occupied cells: their hit centroids, or their centres
    pts: &'a [[f64; 2]],
    /// the occupied cells' fit weights
    wts: &'a [f64],
    /// every hit cell's centroid and hit weight (empty without centroids)
    hits: &'a [Weighted],
}

/// The walls through `cloud` in a `w` x `h` map with cells of `res` metres: the fitting half of
/// [`extract_walls_with`].
fn find_walls(cloud: &Cloud<'_>, w: usize, h: usize, res: f64, cfg: &WallConfig) -> Vec<Seg> {
    let pts = cloud.pts;
    if pts.len() < 2 {
        return Vec::new();
    }
    let hough = Hough::new(w, h);
    // The main axes: the direction (mod 90°) of the walls that are strong without any prior.
    let axis = if cfg.off_axis_support_factor > 0.0 {
        let strong = extract(
            cloud,
            &hough,
            cfg,
            res,
            None,
            cfg.off_axis_support_factor.max(1.0),
        );
        let (mut sx, mut sy) = (0.0, 0.0);
        for seg in &strong {
            let ang = (seg.b[1] - seg.a[1]).atan2(seg.b[0] - seg.a[0]);
            let wgt = seg.support as f64;
            sx += wgt * (4.0 * ang).cos();
            sy += wgt * (4.0 * ang).sin();
        }
        (sx != 0.0 || sy != 0.0).then(|| 0.25 * sy.atan2(sx))
    } else {
        None
    };
    extract(cloud, &hough, cfg, res, axis, 1.0)
}

/// Removes 8-connected clusters of occupied cells of at most `speck_max_area_m2` whose strongest cell is at
/// most `speck_max_value` and that touch no wall (they become unknown), and larger clusters touching no wall
/// that the observers see mostly as a mirror image behind an occupied cell of `before` (the map before the
/// walls were drawn; see [`seen_only_as_an_image`]). A speck that such an image was seen behind, or that it
/// is the image of, stays: it is a glint of a real plate.
fn remove_specks(
    map: &mut OccupancyArray,
    before: &MirrorMask,
    observers_m: &[[f64; 2]],
    cfg: &WallConfig,
    walls: &[Seg],
) {
    // The rounding guard keeps 0.01 m² at 5 cm at 4 cells.
    let max_cells = (cfg.speck_max_area_m2 / (map.resolution_m * map.resolution_m) + 1e-6).floor() as usize;
    let near_wall = (cfg.absorb_m / map.resolution_m).max(cfg.keep_cells);
    let (w, h) = (map.width as usize, map.height as usize);
    let res = map.resolution_m;
    let to_m = |i: usize| {
        [
            map.origin_x_m + ((i % w) as f64 + 0.5) * res,
            map.origin_y_m + ((i / w) as f64 + 0.5) * res,
        ]
    };
    let mut seen = vec![false; w * h];
    let mut stack = Vec::new();
    let mut clusters: Vec<Vec<usize>> = Vec::new();
    for start in 0..w * h {
        if seen[start] || map.data.get(start).is_none_or(|v| *v < cfg.occupied_value) {
            continue;
        }
        let mut cluster = Vec::new();
        stack.push(start);
        seen[start] = true;
        while let Some(i) = stack.pop() {
            cluster.push(i);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if !seen[j] && map.data.get(j).is_some_and(|v| *v >= cfg.occupied_value) {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        clusters.push(cluster);
    }
    let on_a_wall = |cluster: &[usize]| {
        cluster.iter().any(|&i| {
            let c = [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5];
            walls.iter().any(|sg| dist_to_segment(c, sg.a, sg.b) <= near_wall)
        })
    };
    // Images first: what they are images of, and the plates they are seen behind, are real reflectors, and
    // a speck that is one stays.
    let mut reflectors: Vec<[f64; 2]> = Vec::new();
    let mut remove = vec![false; clusters.len()];
    for (cluster, gone) in clusters.iter().zip(remove.iter_mut()) {
        if cluster.len() <= max_cells || on_a_wall(cluster) {
            continue;
        }
        let n = cluster.len() as f64;
        let mean = cluster.iter().fold([0.0, 0.0], |acc, &i| {
            let p = to_m(i);
            [acc[0] + p[0] / n, acc[1] + p[1] / n]
        });
        let mut pts = vec![mean];
        if let (Some(&first), Some(&last)) = (cluster.first(), cluster.iter().max()) {
            pts.push(to_m(first));
            pts.push(to_m(last));
        }
        *gone = seen_only_as_an_image(before, &pts, observers_m, cfg, Some(&mut reflectors));
    }
    let reflector_m = before.grow_m + res;
    for (cluster, gone) in clusters.iter().zip(remove.iter_mut()) {
        if *gone || cluster.len() > max_cells || on_a_wall(cluster) {
            continue;
        }
        let strongest = cluster
            .iter()
            .filter_map(|&i| map.data.get(i))
            .max()
            .copied()
            .unwrap_or(0);
        let reflector = || {
            cluster.iter().any(|&i| {
                let c = to_m(i);
                reflectors
                    .iter()
                    .any(|r| (r[0] - c[0]).hypot(r[1] - c[1]) <= reflector_m)
            })
        };
        *gone = strongest <= cfg.speck_max_value && !reflector();
    }
    for (cluster, _) in clusters.iter().zip(&remove).filter(|(_, g)| **g) {
        for &i in cluster {
            if let Some(v) = map.data.get_mut(i) {
                *v = -1;
            }
        }
    }
}

/// Which of `walls` are mirror images of another wall as seen from `observers_m` (see
/// [`extract_walls_seen_from`]). Without observers, none.
fn mirror_ghosts(walls: &[Wall], observers_m: &[[f64; 2]], cfg: &WallConfig) -> Vec<bool> {
    let mut ghost = vec![false; walls.len()];
    if observers_m.is_empty() || cfg.mirror_tolerance <= 0.0 {
        return ghost;
    }
    for (j, b) in walls.iter().enumerate() {
        let mid_b = [(b.a_m[0] + b.b_m[0]) / 2.0, (b.a_m[1] + b.b_m[1]) / 2.0];
        for (i, a) in walls.iter().enumerate() {
            if i == j || a.support_cells < b.support_cells {
                continue;
            }
            let d = [a.b_m[0] - a.a_m[0], a.b_m[1] - a.a_m[1]];
            let len = d[0].hypot(d[1]);
            if len <= 0.0 {
                continue;
            }
            let (u, n) = ([d[0] / len, d[1] / len], [-d[1] / len, d[0] / len]);
            let e = [b.b_m[0] - b.a_m[0], b.b_m[1] - b.a_m[1]];
            let el = e[0].hypot(e[1]);
            // Parallel within the axis tolerance.
            if el <= 0.0 || ((u[0] * e[1] - u[1] * e[0]) / el).abs() > cfg.axis_tolerance_rad.sin() {
                continue;
            }
            // B's extent overlaps A's along A.
            let along = |p: [f64; 2]| (p[0] - a.a_m[0]) * u[0] + (p[1] - a.a_m[1]) * u[1];
            let (t0, t1) = (along(b.a_m).min(along(b.b_m)), along(b.a_m).max(along(b.b_m)));
            if t1 < 0.0 || t0 > len {
                continue;
            }
            let offset = |p: [f64; 2]| (p[0] - a.a_m[0]) * n[0] + (p[1] - a.a_m[1]) * n[1];
            let s_b = offset(mid_b);
            // The observers in front of A's extent, on the other side from B.
            let (mut sum, mut count) = (0.0, 0usize);
            for o in observers_m {
                let t = along(*o);
                let s_o = offset(*o);
                if (-0.5..=len + 0.5).contains(&t) && s_o * s_b < 0.0 {
                    sum += s_o.abs();
                    count += 1;
                }
            }
            if count == 0 {
                continue;
            }
            let d_obs = sum / count as f64;
            // First- and second-order images: one sensor distance behind the wall, or two (the echo that
            // crossed the room to the opposite wall and back first).
            let image = |k: f64| (s_b.abs() - k * d_obs).abs() <= cfg.mirror_tolerance * (k * d_obs).max(0.5);
            if image(1.0) || image(2.0) {
                ghost[j] = true;
                break;
            }
        }
    }
    ghost
}

/// Observers farther than this from a wall are not asked whether they see it, m (the radar model's
/// default range).
const IMAGE_MAX_RANGE_M: f64 = 10.0;
/// At most this many observers are asked per wall (evenly spread over the trajectory).
const IMAGE_MAX_OBSERVERS: usize = 64;

/// The occupied cells of the map before the walls were drawn, grown by about 5 cm (a plate seen as a few
/// glints is wider than its glints), for [`seen_only_as_an_image`].
struct MirrorMask {
    mask: Vec<bool>,
    /// How far the cells were grown, m.
    grow_m: f64,
    w: usize,
    h: usize,
    res: f64,
    origin_m: [f64; 2],
}

impl MirrorMask {
    fn new(map: &OccupancyArray, cfg: &WallConfig) -> Self {
        let (w, h) = (map.width as usize, map.height as usize);
        let res = map.resolution_m;
        let r = ((0.05 / res).round() as usize).max(1);
        let occ: Vec<bool> = map.data.iter().map(|v| *v >= cfg.occupied_value).collect();
        // Separable dilation: along rows, then along columns.
        let mut rows = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r).min(w.saturating_sub(1)));
                rows[y * w + x] = (x0..=x1).any(|k| occ.get(y * w + k).copied().unwrap_or(false));
            }
        }
        let mut mask = vec![false; w * h];
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r).min(h.saturating_sub(1)));
            for x in 0..w {
                mask[y * w + x] = (y0..=y1).any(|k| rows.get(k * w + x).copied().unwrap_or(false));
            }
        }
        MirrorMask {
            mask,
            grow_m: r as f64 * res,
            w,
            h,
            res,
            origin_m: [map.origin_x_m, map.origin_y_m],
        }
    }

    fn at(&self, x_m: f64, y_m: f64) -> bool {
        let (fx, fy) = (
            (x_m - self.origin_m[0]) / self.res,
            (y_m - self.origin_m[1]) / self.res,
        );
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.w as f64 && fy < self.h as f64) {
            return false;
        }
        self.mask
            .get(fy as usize * self.w + fx as usize)
            .copied()
            .unwrap_or(false)
    }
}

/// Whether the points (of a wall or a cluster) are seen from the observers mostly as a mirror image: behind
/// an occupied cell of `mirrors` whose reflection of the point (across a plate through that cell, normal to
/// the line of sight: a glint is where a plate is normal to it) lands on an occupied cell, within
/// `image_tolerance` of the point's depth behind it, at least `image_ratio` times as often as the point is
/// seen directly or behind something that mirrors nothing there. That is the image of a surface in front of
/// a plate that the wall fit did not keep as a wall: a robot turning in place in a metal box sees each short
/// plate only at normal incidence (a glint of two or three cells, which the speck rule removes) and the far
/// plate's image behind the near one as a line. A real wall behind a door frame or a partition is kept: what
/// mirrors it in front of the partition is free space.
fn seen_only_as_an_image(
    mirrors: &MirrorMask,
    points_m: &[[f64; 2]],
    observers_m: &[[f64; 2]],
    cfg: &WallConfig,
    reflectors_m: Option<&mut Vec<[f64; 2]>>,
) -> bool {
    let mut found: Vec<[f64; 2]> = Vec::new();
    if observers_m.is_empty() || cfg.mirror_tolerance <= 0.0 || mirrors.mask.is_empty() {
        return false;
    }
    let res = mirrors.res;
    let occupied_at = |x: f64, y: f64| mirrors.at(x, y);
    let near: Vec<&[f64; 2]> = observers_m
        .iter()
        .filter(|o| {
            points_m
                .iter()
                .any(|p| (p[0] - o[0]).hypot(p[1] - o[1]) <= IMAGE_MAX_RANGE_M)
        })
        .collect();
    let stride = near.len().div_ceil(IMAGE_MAX_OBSERVERS).max(1);
    let (mut direct, mut image, mut other) = (0usize, 0usize, 0usize);
    for o in near.iter().step_by(stride) {
        for p in points_m {
            let dist = (p[0] - o[0]).hypot(p[1] - o[1]);
            // The wall's own cells and their spread end the ray; what stands a ghost's distance in front
            // of it is looked for.
            let end = dist - MIRROR_CLEARANCE_M;
            if end <= MIRROR_SKIP_M {
                continue;
            }
            let (ux, uy) = ((p[0] - o[0]) / dist, (p[1] - o[1]) / dist);
            let step = 0.5 * res;
            let mut t = MIRROR_SKIP_M;
            let mut blocker = None;
            while t < end {
                if occupied_at(o[0] + ux * t, o[1] + uy * t) {
                    blocker = Some(t);
                    break;
                }
                t += step;
            }
            match blocker {
                None => direct += 1,
                Some(d_a) => {
                    // The plate in front, seen at normal incidence (a glint is where it is normal to the line
                    // of sight), mirrors the point to the same line, as far in front of the plate as the point
                    // is behind it: is anything there (the surface the image is of)?
                    let plate = d_a + mirrors.grow_m;
                    let mirrored = 2.0 * plate - dist;
                    let tol = (cfg.image_tolerance * (dist - plate)).max(IMAGE_MIN_TOLERANCE_M);
                    let n = (tol / step).ceil() as i32;
                    let hit = (-n..=n)
                        .map(|k| mirrored + f64::from(k) * step)
                        .find(|t| occupied_at(o[0] + ux * t, o[1] + uy * t));
                    if let Some(t) = hit {
                        // The plate and the surface it mirrors are real reflectors.
                        found.push([o[0] + ux * plate, o[1] + uy * plate]);
                        found.push([o[0] + ux * t, o[1] + uy * t]);
                        image += 1;
                    } else {
                        other += 1;
                    }
                }
            }
        }
    }
    let is = image > 0 && image as f64 >= cfg.image_ratio * (direct + other) as f64;
    if is && let Some(out) = reflectors_m {
        out.extend(found);
    }
    is
}

/// The image test's tolerance is never below this, m (range bins, the glint's depth).
const IMAGE_MIN_TOLERANCE_M: f64 = 0.1;
/// How far in front of a wall the search for its mirror stops (the wall's spread), m.
const MIRROR_CLEARANCE_M: f64 = 0.3;
/// Cells this close to an observer are not mirrors (the robot's own clutter), m.
const MIRROR_SKIP_M: f64 = 0.15;

/// Refits of a line on the cells near it, and of a wall's line on the hits around it (either settles in
/// two or three).
const LINE_REFITS: usize = 3;
const HIT_REFITS: usize = 3;

const N_THETA: usize = 180;

/// The Hough accumulator's geometry: 1° × one cell.
struct Hough {
    cos_t: Vec<f64>,
    sin_t: Vec<f64>,
    diag: usize,
    n_rho: usize,
}

impl Hough {
    fn new(w: usize, h: usize) -> Self {
        let (cos_t, sin_t) = (0..N_THETA)
            .map(|k| {
                let t = k as f64 * std::f64::consts::PI / N_THETA as f64;
                (t.cos(), t.sin())
            })
            .unzip();
        let diag = ((w * w + h * h) as f64).sqrt().ceil() as usize + 2;
        Hough {
            cos_t,
            sin_t,
            diag,
            n_rho: 2 * diag + 1,
        }
    }

    fn bin(&self, k: usize, p: &[f64; 2]) -> usize {
        let r = p[0] * self.cos_t[k] + p[1] * self.sin_t[k];
        k * self.n_rho + (r.round() as i64 + self.diag as i64).clamp(0, self.n_rho as i64 - 1) as usize
    }

    fn vote(&self, acc: &mut [u32], p: &[f64; 2], add: bool) {
        for k in 0..N_THETA {
            if let Some(c) = acc.get_mut(self.bin(k, p)) {
                *c = if add {
                    c.saturating_add(1)
                } else {
                    c.saturating_sub(1)
                };
            }
        }
    }
}

/// A wall in cell units.
struct Seg {
    a: [f64; 2],
    b: [f64; 2],
    support: usize,
}

/// One extraction pass. Support thresholds are multiplied by `factor`, and by
/// `cfg.off_axis_support_factor` for walls more than `cfg.axis_tolerance_rad` off `axis` (mod 90°).
fn extract(
    cloud: &Cloud<'_>,
    hough: &Hough,
    cfg: &WallConfig,
    res: f64,
    axis: Option<f64>,
    factor: f64,
) -> Vec<Seg> {
    let Cloud { pts, wts, hits } = *cloud;
    let tol = cfg.tolerance_m / res;
    let max_gap = cfg.max_gap_m / res;
    // Rounded: 0.15 m is 3 cells at 5 cm and 8 (7.5) at 2 cm.
    let min_end_cells = (cfg.min_end_cluster_m / res).round() as usize;
    let min_support = ((cfg.min_support_m / res).ceil().max(2.0) * factor).ceil() as usize;
    let min_len = cfg.min_length_m / res;
    let absorb = cfg.absorb_m / res;
    let off_axis = |dir: [f64; 2]| -> bool {
        let Some(ax) = axis else { return false };
        let ang = dir[1].atan2(dir[0]) - ax;
        // Distance to the nearest multiple of 90°.
        let q = std::f64::consts::FRAC_PI_2;
        let d = ang - q * (ang / q).round();
        d.abs() > cfg.axis_tolerance_rad
    };
    let mut acc = vec![0u32; N_THETA * hough.n_rho];
    for p in pts {
        hough.vote(&mut acc, p, true);
    }
    let mut alive = vec![true; pts.len()];
    let mut dead_bins = vec![false; acc.len()];
    let mut segs: Vec<Seg> = Vec::new();
    let mut guard = 0usize;
    while segs.len() < cfg.max_walls && guard < 4 * cfg.max_walls + 64 {
        guard += 1;
        // Strongest live bin (first on ties: deterministic).
        let mut best = (0u32, 0usize);
        for (i, &c) in acc.iter().enumerate() {
            if c > best.0 && !dead_bins.get(i).copied().unwrap_or(true) {
                best = (c, i);
            }
        }
        if (best.0 as usize) < min_support {
            break;
        }
        let (k, rb) = (best.1 / hough.n_rho, best.1 % hough.n_rho);
        let rho = rb as f64 - hough.diag as f64;
        // Cells near the Hough line, then a total-least-squares refit.
        let near: Vec<usize> = (0..pts.len())
            .filter(|&i| {
                alive[i] && (pts[i][0] * hough.cos_t[k] + pts[i][1] * hough.sin_t[k] - rho).abs() <= tol + 0.5
            })
            .collect();
        let Some(first) = fit_line(pts, wts, &near) else {
            dead_bins[best.1] = true;
            continue;
        };
        // Refit on the cells near the fitted line rather than near the Hough line (1° x one cell).
        let cell = |i: usize| (pts[i], wts.get(i).copied().unwrap_or(1.0));
        let (c, dir) = refit_near(near.iter().map(|&i| cell(i)), first, tol, None, LINE_REFITS);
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
        let need = if off_axis(dir) {
            (min_support as f64 * cfg.off_axis_support_factor.max(1.0)).ceil() as usize
        } else {
            min_support
        };
        let mut accepted_any = false;
        let mut start = 0usize;
        for j in 1..=along.len() {
            if j < along.len() && along[j].0 - along[j - 1].0 <= max_gap {
                continue;
            }
            let run = trim_ends(&along[start..j], min_end_cells);
            start = j;
            let (Some(first), Some(last)) = (run.first(), run.last()) else {
                continue;
            };
            let length = last.0 - first.0;
            if run.len() < need || length < min_len || (run.len() as f64) < cfg.min_density * (length + 1.0) {
                continue;
            }
            // Refit on the run alone; ends are the extreme projections.
            let idx: Vec<usize> = run.iter().map(|r| r.1).collect();
            let Some(line) = fit_line(pts, wts, &idx) else {
                continue;
            };
            // The offset and direction from every hit along the run (see `extract_walls_with`).
            let (rc, rdir) = if hits.is_empty() {
                line
            } else {
                let (c0, d0) = line;
                let extent = idx
                    .iter()
                    .map(|&i| (pts[i][0] - c0[0]) * d0[0] + (pts[i][1] - c0[1]) * d0[1])
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                        (a.min(t), b.max(t))
                    });
                refit_near(hits.iter().copied(), line, tol, Some(extent), HIT_REFITS)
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
                hough.vote(&mut acc, &pts[i], false);
            }
            // The spread around the wall leaves the vote too: beside it, and within `absorb` of its ends
            // only what is on its line, so a short wall meeting this one at a corner (whose first cells lie
            // beside this wall's end, or past it) keeps its cells for its own fit.
            let end_cap = cfg.tolerance_m / res;
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            for i in 0..pts.len() {
                let t = (pts[i][0] - a[0]) * rdir[0] + (pts[i][1] - a[1]) * rdir[1];
                let band = if t < absorb || t > len - absorb {
                    end_cap
                } else {
                    absorb
                };
                if alive[i] && dist_beside_segment(pts[i], a, b, end_cap) <= band {
                    alive[i] = false;
                    hough.vote(&mut acc, &pts[i], false);
                }
            }
            segs.push(Seg {
                a,
                b,
                support: idx.len(),
            });
            accepted_any = true;
        }
        if !accepted_any && let Some(d) = dead_bins.get_mut(best.1) {
            *d = true;
        }
    }
    segs
}

/// Drops clusters (cells within 1.5 cells of each other along the line) of fewer than `min_cells` cells
/// from both ends of a run sorted by position along the line.
fn trim_ends(run: &[(f64, usize)], min_cells: usize) -> &[(f64, usize)] {
    let mut r = run;
    loop {
        let n = r.len();
        let head = (1..n).find(|&j| r[j].0 - r[j - 1].0 > 1.5).unwrap_or(n);
        if head < min_cells && head < n {
            r = &r[head..];
            continue;
        }
        let tail = (1..n)
            .rev()
            .find(|&j| r[j].0 - r[j - 1].0 > 1.5)
            .map_or(n, |j| n - j);
        if tail < min_cells && tail < n {
            r = &r[..n - tail];
            continue;
        }
        return r;
    }
}

/// A point (cell units) and its weight in a fit.
type Weighted = ([f64; 2], f64);

/// Total least squares through `pts[idx]` (weights `wts`, 1 where missing): centroid and unit direction.
fn fit_line(pts: &[[f64; 2]], wts: &[f64], idx: &[usize]) -> Option<([f64; 2], [f64; 2])> {
    fit_weighted(idx.iter().map(|&i| (pts[i], wts.get(i).copied().unwrap_or(1.0))))
}

/// Weighted total least squares through `items` (at least two): centroid and unit direction, the direction
/// with a non-negative x component.
fn fit_weighted(items: impl Iterator<Item = Weighted> + Clone) -> Option<([f64; 2], [f64; 2])> {
    let (mut count, mut n, mut mx, mut my) = (0usize, 0.0, 0.0, 0.0);
    for (p, w) in items.clone() {
        count += 1;
        n += w;
        mx += w * p[0];
        my += w * p[1];
    }
    if count < 2 || n.is_nan() || n <= 0.0 {
        return None;
    }
    mx /= n;
    my /= n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (p, w) in items {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        sxx += w * dx * dx;
        syy += w * dy * dy;
        sxy += w * dx * dy;
    }
    if sxx + syy <= 0.0 {
        return None;
    }
    // Principal axis angle of the scatter matrix.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(([mx, my], [theta.cos(), theta.sin()]))
}

/// Refits `line` (centroid, direction) up to `times` times on the `items` within `tol` of the current
/// line and, with `extent` `(lo, hi)`, whose projection from the current centroid lies within
/// `lo - 0.5 ..= hi + 0.5` (the direction then keeps its orientation from fit to fit). Stops early when
/// too few items are left.
fn refit_near(
    items: impl Iterator<Item = Weighted> + Clone,
    mut line: ([f64; 2], [f64; 2]),
    tol: f64,
    extent: Option<(f64, f64)>,
    times: usize,
) -> ([f64; 2], [f64; 2]) {
    let (lo, hi) = extent.map_or((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi)| {
        (lo - 0.5, hi + 0.5)
    });
    for _ in 0..times {
        let (c, dir) = line;
        let band = items.clone().filter(move |(p, _)| {
            let d = [p[0] - c[0], p[1] - c[1]];
            let t = d[0] * dir[0] + d[1] * dir[1];
            (d[0] * -dir[1] + d[1] * dir[0]).abs() <= tol && t >= lo && t <= hi
        });
        match fit_weighted(band) {
            Some((c2, d2)) => {
                let flip = extent.is_some() && d2[0] * dir[0] + d2[1] * dir[1] < 0.0;
                line = (c2, if flip { [-d2[0], -d2[1]] } else { d2 });
            }
            None => break,
        }
    }
    line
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

/// The distance from `p` to the segment measured beside it: the perpendicular distance where `p` projects
/// onto the segment, the distance to the nearer end where that is at most `end_cap`, and infinity past that.
/// The spread removal uses it so that a wall's spread band does not reach round its ends: a short wall meeting
/// a long one at a corner lies within the long one's band of its end, but not beside it.
fn dist_beside_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2], end_cap: f64) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2
    } else {
        0.0
    };
    if (0.0..=1.0).contains(&t) {
        ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
    } else {
        let d = dist_to_segment(p, a, b);
        if d <= end_cap { d } else { f64::INFINITY }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blank(w: u32, h: u32, v: i8) -> OccupancyArray {
        OccupancyArray {
            width: w,
            height: h,
            resolution_m: 0.05,
            origin_x_m: -1.0,
            origin_y_m: 2.0,
            data: vec![v; (w * h) as usize],
        }
    }

    fn set(m: &mut OccupancyArray, x: u32, y: u32, v: i8) {
        let i = (y * m.width + x) as usize;
        m.data[i] = v;
    }

    fn get(m: &OccupancyArray, x: u32, y: u32) -> i8 {
        m.data[(y * m.width + x) as usize]
    }

    #[test]
    fn dashed_perpendicular_walls_are_joined_and_a_door_stays_open() {
        let mut m = blank(100, 80, 0);
        // Bottom wall y = 10, spots of 3 cells every 8, with a 1.5 m door at x 40..70.
        for x in (5..95).filter(|x| x % 8 < 3 && !(40..70).contains(x)) {
            set(&mut m, x, 10, 100);
        }
        // Left wall x = 5, spots along y.
        for y in (12..70).filter(|y| y % 9 < 3) {
            set(&mut m, 5, y, 90);
        }
        let out = extract_walls(&m, &WallConfig::default());
        assert_eq!(out.walls.len(), 3, "{:?}", out.walls);
        // Both pieces of the bottom wall are filled between their spots; the door is not.
        assert!((8..35).all(|x| get(&out.map, x, 10) >= 65));
        assert!((72..90).all(|x| get(&out.map, x, 10) >= 65));
        assert!((45..64).all(|x| get(&out.map, x, 10) == 0));
        assert!((18..65).all(|y| get(&out.map, 5, y) >= 65));
        // Walls are reported in metres (origin -1, 2; cell centres).
        let bottom = out
            .walls
            .iter()
            .find(|w| (w.a_m[1] - w.b_m[1]).abs() < 1e-6)
            .copied();
        let b = bottom.map(|w| w.a_m[1]).unwrap_or(f64::NAN);
        assert!((b - (2.0 + 10.5 * 0.05)).abs() < 1e-6, "{b}");
    }

    /// A 2 cm map of a wall at y = 0.505 m seen from below: the occupied cells are the beam's spread that
    /// survived clearing, i.e. the wall's row and two rows behind it, while the detections themselves
    /// (centroids) scatter evenly about the true surface, some in the cleared cells in front.
    fn wall_seen_from_below() -> (OccupancyArray, HitCentroids) {
        let res = 0.02;
        let (w, h) = (150u32, 50u32);
        let mut m = OccupancyArray {
            width: w,
            height: h,
            resolution_m: res,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            data: vec![0; (w * h) as usize],
        };
        // y = 0.505 is in row 25.
        for x in 10..140 {
            for y in 25..28 {
                m.data[(y * w + x) as usize] = 100;
            }
        }
        let mut c = HitCentroids::new(res).unwrap();
        for (k, x) in (10..140).enumerate() {
            // Offsets -3..+3 cm about the wall, symmetric.
            let off = [-0.03, -0.015, 0.0, 0.015, 0.03][k % 5];
            c.add((f64::from(x) + 0.5) * res, 0.505 + off, 1.0);
        }
        (m, c)
    }

    #[test]
    fn a_free_cell_with_a_hit_is_not_exported_free() {
        let (m, mut c) = wall_seen_from_below();
        // A thin wall the rays cleared (rows 10..12 are free), with one echo in cell (70, 10); another echo
        // in the free row 40 far from the wall.
        c.add(70.5 * 0.02, 10.5 * 0.02, 1.0);
        c.add(30.5 * 0.02, 40.5 * 0.02, 1.0);
        let on = extract_walls_with(&m, &WallConfig::default(), &[], Some(&c)).map;
        assert_eq!(get(&on, 70, 10), -1);
        assert_eq!(get(&on, 30, 40), -1);
        assert_eq!(get(&on, 71, 10), 0, "a cell without an echo stays free");
        let off = WallConfig {
            hit_cells_not_free: false,
            ..WallConfig::default()
        };
        let off = extract_walls_with(&m, &off, &[], Some(&c)).map;
        assert_eq!((get(&off, 70, 10), get(&off, 30, 40)), (0, 0));
    }

    #[test]
    fn hit_centroids_put_the_wall_on_the_surface_not_behind_it() {
        let (m, c) = wall_seen_from_below();
        let cfg = WallConfig::default();
        let plain = extract_walls(&m, &cfg);
        let with = extract_walls_with(&m, &cfg, &[], Some(&c));
        assert_eq!(plain.walls.len(), 1, "{:?}", plain.walls);
        assert_eq!(with.walls.len(), 1, "{:?}", with.walls);
        let y = |wl: &Wall| (wl.a_m[1] + wl.b_m[1]) / 2.0;
        // The cell centres of rows 25..27 put the wall 2.5 cm behind the surface; the hits put it on it.
        assert!((y(&plain.walls[0]) - 0.53).abs() < 0.003, "{:?}", plain.walls);
        assert!((y(&with.walls[0]) - 0.505).abs() < 0.003, "{:?}", with.walls);
        // Drawn on the surface's row (25), with the spread behind it gone.
        assert!(get(&with.map, 70, 25) >= 65);
        assert!(get(&with.map, 70, 27) < 65);
        // Centroids of another lattice are ignored: the plain fit.
        let other = HitCentroids::new(0.05).unwrap();
        assert_eq!(extract_walls_with(&m, &cfg, &[], Some(&other)), plain);
    }

    #[test]
    fn scattered_clutter_gives_no_wall_and_changes_nothing() {
        let mut m = blank(120, 120, 0);
        let mut seed = 12345u64;
        for _ in 0..150 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let x = ((seed >> 33) % 120) as u32;
            let y = ((seed >> 13) % 120) as u32;
            set(&mut m, x, y, 100);
        }
        let out = extract_walls(&m, &WallConfig::default());
        assert!(out.walls.is_empty(), "{:?}", out.walls);
        assert_eq!(out.map, m);
    }

    #[test]
    fn a_stray_cluster_does_not_stretch_a_wall_at_small_cells() {
        // 2 cm cells: a wall of 3.8 m, then 0.5 m of nothing (within max_gap_m), then 4 stray cells (8 cm,
        // less than min_end_cluster_m): the wall ends where it ends.
        let mut m = OccupancyArray {
            resolution_m: 0.02,
            ..blank(260, 100, 0)
        };
        for x in 10..200 {
            set(&mut m, x, 50, 100);
        }
        for x in 225..229 {
            set(&mut m, x, 50, 100);
        }
        let out = extract_walls(&m, &WallConfig::default());
        assert_eq!(out.walls.len(), 1, "{:?}", out.walls);
        let end_x = out.walls[0].a_m[0].max(out.walls[0].b_m[0]);
        assert!(end_x < m.origin_x_m + 201.0 * 0.02, "{:?}", out.walls[0]);
        assert!(get(&out.map, 212, 50) < 65, "the opening stays open");
    }

    #[test]
    fn a_speck_is_an_area_so_it_goes_at_any_cell_size() {
        // A 15 cm x 15 cm blob far from the wall, and a 20 cm x 20 cm one: at 5 cm they are 9 and 16 cells,
        // at 2 cm 64 and 100 (the two sizes around the default 0.03 m²: 12 and 75 cells).
        for res in [0.05, 0.02] {
            let n = (4.0 / res) as u32;
            let mut m = OccupancyArray {
                resolution_m: res,
                ..blank(n, n, 0)
            };
            let cells = |side_m: f64| (side_m / res).round() as u32;
            let (small, big) = (cells(0.15), cells(0.2));
            let (x0, x1, y0) = (cells(0.5), cells(2.5), cells(2.0));
            // A wall along y = 0.3 m (with no wall at all the map is left as it is).
            for x in 0..n {
                set(&mut m, x, cells(0.3), 100);
            }
            for (x, side) in [(x0, small), (x1, big)] {
                for dy in 0..side {
                    for dx in 0..side {
                        set(&mut m, x + dx, y0 + dy, 80);
                    }
                }
            }
            let out = extract_walls(&m, &WallConfig::default());
            assert_eq!(out.walls.len(), 1, "res {res}: {:?}", out.walls);
            assert_eq!(get(&out.map, x0, y0), -1, "res {res}: the 0.0225 m² speck goes");
            assert_eq!(get(&out.map, x1, y0), 80, "res {res}: the 0.04 m² blob stays");
        }
    }

    #[test]
    fn the_spread_around_a_wall_is_removed() {
        let mut m = blank(80, 40, 0);
        for x in 5..75 {
            set(&mut m, x, 20, 100);
        }
        // Teeth: 3 cells perpendicular to the wall every 10 cells.
        for x in (10..70).step_by(10) {
            for dy in 2..5 {
                set(&mut m, x, 20 + dy, 80);
            }
        }
        // A pillar well away from the wall stays (20 cm x 20 cm, 0.04 m²: more than a speck); a lone weak
        // cell goes.
        for y in 33..37 {
            for x in 40..44 {
                set(&mut m, x, y, 100);
            }
        }
        set(&mut m, 60, 36, 70);
        let out = extract_walls(&m, &WallConfig::default());
        assert_eq!(out.walls.len(), 1);
        for x in (10..70).step_by(10) {
            for dy in 2..5 {
                assert_eq!(get(&out.map, x, 20 + dy), -1, "tooth at {x}, {}", 20 + dy);
            }
        }
        assert_eq!(get(&out.map, 40, 35), 100);
        assert_eq!(get(&out.map, 60, 36), -1);
    }

    #[test]
    fn a_short_wall_meeting_a_long_one_at_a_corner_survives_its_spread_band() {
        // A 3.5 m wall along y = 10 ending at `long_end` and a 0.5 m wall up from it at x = `short_x`: the
        // corner of a box. Both walls are found and the short one is drawn whole.
        let corner = |long_end: u32, short_x: u32| {
            let mut m = blank(90, 40, 0);
            for x in 5..long_end {
                set(&mut m, x, 10, 100);
            }
            for y in 11..21 {
                set(&mut m, short_x, y, 100);
            }
            let out = extract_walls(&m, &WallConfig::default());
            assert_eq!(out.walls.len(), 2, "{long_end} {short_x}: {:?}", out.walls);
            for y in 11..21 {
                assert!(get(&out.map, short_x, y) >= 65, "short wall at {short_x}, {y}");
            }
            m
        };
        // Just past the long wall's end: the short wall's first cells lie within absorb_m (4 cells) of that
        // end, but not beside the wall.
        let m = corner(75, 75);
        // The long wall running two cells past the corner (its spread, or a lip): the short wall's first
        // cells lie beside the long wall, within absorb_m of its end, and stay in the vote for their own fit.
        corner(77, 74);
        // Spread beside the long wall still goes, right up to its end.
        let mut m2 = m.clone();
        set(&mut m2, 70, 13, 80);
        let out = extract_walls(&m2, &WallConfig::default());
        assert_eq!(get(&out.map, 70, 13), -1);
    }

    #[test]
    fn off_axis_lines_need_more_support_than_axis_walls() {
        let mut m = blank(120, 120, 0);
        // A strong axis-aligned wall.
        for x in 5..115 {
            set(&mut m, x, 5, 100);
        }
        // Two spots 0.5 m apart on a 45° diagonal: fits a line, but only 8 cells support it.
        for d in 0..4 {
            set(&mut m, 50 + d, 50 + d, 100);
            set(&mut m, 60 + d, 60 + d, 100);
        }
        let out = extract_walls(&m, &WallConfig::default());
        assert_eq!(out.walls.len(), 1, "{:?}", out.walls);
        // The same spots next to an axis-aligned pair form a wall when aligned with the axes.
        let mut m2 = blank(120, 120, 0);
        for x in 5..115 {
            set(&mut m2, x, 5, 100);
        }
        for d in 0..4 {
            set(&mut m2, 50 + d, 50, 100);
            set(&mut m2, 60 + d, 50, 100);
        }
        assert_eq!(extract_walls(&m2, &WallConfig::default()).walls.len(), 2);
    }

    #[test]
    fn a_lone_diagonal_wall_sets_the_axes_itself() {
        let mut m = blank(100, 100, 0);
        for d in (5..90).filter(|d| d % 6 < 3) {
            set(&mut m, d, d, 100);
        }
        let out = extract_walls(&m, &WallConfig::default());
        assert_eq!(out.walls.len(), 1, "{:?}", out.walls);
    }

    #[test]
    fn disabled_or_invalid_returns_the_map_unchanged_and_validate_names_the_field() {
        let mut m = blank(40, 40, 0);
        for x in 2..38 {
            set(&mut m, x, 20, 100);
        }
        let off = WallConfig {
            enabled: false,
            ..WallConfig::default()
        };
        assert_eq!(extract_walls(&m, &off).map, m);
        let bad = WallConfig {
            max_gap_m: -1.0,
            ..WallConfig::default()
        };
        assert!(
            bad.validate()
                .is_err_and(|e| e.to_string().starts_with("max_gap_m"))
        );
        assert_eq!(extract_walls(&m, &bad).map, m);
        let bad_value = WallConfig {
            wall_value: 101,
            ..WallConfig::default()
        };
        assert!(
            bad_value
                .validate()
                .is_err_and(|e| e.to_string().starts_with("wall_value"))
        );
        // Empty and mis-sized maps do not panic.
        let empty = blank(0, 0, 0);
        assert!(extract_walls(&empty, &WallConfig::default()).walls.is_empty());
        let mut wrong = blank(10, 10, 100);
        wrong.data.truncate(7);
        assert_eq!(extract_walls(&wrong, &WallConfig::default()).map, wrong);
    }

    #[test]
    fn a_mirror_image_behind_a_wall_is_removed_when_the_observers_are_known() {
        // A wall at y = 1 m (row 20), the sensor 0.5 m in front of it (y = 0.5 m), and its mirror image
        // 0.5 m behind it (row 30), weaker. Origin (0, 0) here.
        let mut m = blank(100, 60, 0);
        m.origin_y_m = 0.0;
        m.origin_x_m = 0.0;
        for x in 10..90 {
            set(&mut m, x, 20, 100);
            if x % 4 != 3 {
                set(&mut m, x, 30, 90);
            }
        }
        let observers: Vec<[f64; 2]> = (0..10).map(|i| [1.0 + 0.25 * i as f64, 0.5]).collect();
        let blind = extract_walls(&m, &WallConfig::default());
        assert_eq!(blind.walls.len(), 2);
        let seen = extract_walls_seen_from(&m, &WallConfig::default(), &observers);
        assert_eq!(seen.walls.len(), 1, "{:?}", seen.walls);
        assert!((10..90).all(|x| get(&seen.map, x, 30) < 65));
        assert!((10..90).all(|x| get(&seen.map, x, 20) >= 65));
        // Seen from behind the image instead, nothing is a mirror of anything.
        let behind: Vec<[f64; 2]> = (0..10).map(|i| [1.0 + 0.25 * i as f64, 2.5]).collect();
        assert_eq!(
            extract_walls_seen_from(&m, &WallConfig::default(), &behind)
                .walls
                .len(),
            2
        );
    }

    #[test]
    fn the_image_behind_a_glint_too_short_to_be_a_wall_is_removed() {
        // A robot turning in place at (0, 0) in a metal box: the short plate at x = -0.8 m maps as a glint of
        // three cells, the far plate's image behind it (at twice its distance) as a short line of cells that
        // is no wall (0.3 m x 0.15 m), too big for a speck. 5 cm cells, origin (-3, -1).
        let mut m = blank(80, 40, 0);
        m.origin_x_m = -3.0;
        m.origin_y_m = -1.0;
        let cx = |x: f64| ((x + 3.0) / 0.05).round() as u32;
        let cy = |y: f64| ((y + 1.0) / 0.05).round() as u32;
        // The long plates at y = +-0.5 m are walls (a map without walls is left as it is).
        for x in cx(-0.8)..=cx(0.8) {
            set(&mut m, x, cy(0.5), 100);
            set(&mut m, x, cy(-0.5), 100);
        }
        // The near plate's glint (three cells), and the far plate's, which the image is of.
        for y in cy(0.0) - 1..=cy(0.0) + 1 {
            set(&mut m, cx(-0.8), y, 100);
            set(&mut m, cx(0.8), y, 100);
        }
        for y in cy(-0.1)..cy(0.2) {
            for x in cx(-2.4)..cx(-2.25) {
                set(&mut m, x, y, 90);
            }
        }
        let turning: Vec<[f64; 2]> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::PI / 3.0;
                [0.1 * a.cos(), 0.1 * a.sin()]
            })
            .collect();
        let cfg = WallConfig::default();
        let image_left = |out: &WallMap| (cy(-0.1)..cy(0.2)).any(|y| get(&out.map, cx(-2.3), y) >= 65);
        // Without observers it stays (nothing says where it was seen from).
        assert!(image_left(&extract_walls(&m, &cfg)));
        assert!(!image_left(&extract_walls_seen_from(&m, &cfg, &turning)));
        // Without the far plate there is nothing the cells could be the image of: they stay.
        let mut lone = m.clone();
        for y in cy(0.0) - 1..=cy(0.0) + 1 {
            set(&mut lone, cx(0.8), y, 0);
        }
        assert!(image_left(&extract_walls_seen_from(&lone, &cfg, &turning)));
        // A robot that drove past sees them directly from beside the glint: they stay.
        let passing: Vec<[f64; 2]> = (0..20).map(|k| [-2.5 + 0.2 * k as f64, 0.6]).collect();
        assert!(image_left(&extract_walls_seen_from(&m, &cfg, &passing)));
    }

    #[test]
    fn deterministic() {
        let mut m = blank(90, 70, 0);
        for x in (3..85).filter(|x| x % 7 < 3) {
            set(&mut m, x, 8, 100);
            set(&mut m, x, 60, 100);
        }
        for y in (12..57).filter(|y| y % 6 < 3) {
            set(&mut m, 3, y, 100);
        }
        let a = extract_walls(&m, &WallConfig::default());
        let b = extract_walls(&m, &WallConfig::default());
        assert_eq!(a, b);
        assert_eq!(a.walls.len(), 3);
    }
}
