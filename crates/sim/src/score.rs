//! Scores of a produced map and trajectory against the ground truth.
//!
//! Map scores are computed on the produced map's own cells (its resolution and origin), extended to cover
//! the world, so a map that misses part of the world is not excused:
//!
//! - **precision**: occupied map cells within `tolerance_cells` (Chebyshev) of a true wall cell, over the
//!   occupied map cells inside the sensor's *reach* (range and FOV along the true trajectory, walls
//!   ignored: that is where multipath ghosts land);
//! - **recall**: true wall cells on a *line of sight* within range and FOV that have an occupied map cell
//!   within the tolerance, over those wall cells;
//! - **F1** = 2PR / (P + R);
//! - **ghost ratio**: occupied map cells in reach whose centre is more than `ghost_distance_m` from any
//!   true surface, over occupied map cells in reach;
//! - **free-on-wall ratio**: observable true wall cells that the map calls free, over observable wall
//!   cells;
//! - **ATE RMSE** of positions (estimate vs truth interpolated at the estimate's stamps, both in the map
//!   frame, no alignment: the map frame is fixed by the start pose) and **final drift** = final position
//!   error / distance travelled.
//!
//! A map value is occupied when ≥ 65, free when 0..=25, unknown otherwise (map_saver's thresholds).
//!
//! [`score_picture`] draws what these counted, cell by cell (`radarmap score --picture`): where a map loses
//! precision and where recall.

use std::path::Path;

use crate::robot::{ScriptOptions, scripted_trajectory};
use crate::truth::{
    GridGeometry, Mask, Observable, TimedPose, Visibility, distance_to_walls, observable, trajectory_in_map,
    truth_mask,
};
use crate::world::{World, bounds_of, wrap_angle};

/// Scoring options.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScoreOptions {
    /// match tolerance, cells (1 = the 8 neighbours count)
    pub tolerance_cells: usize,
    /// an occupied cell farther than this from every true surface is a ghost, metres
    pub ghost_distance_m: f64,
    /// what the robot could observe
    pub visibility: Visibility,
}

impl Default for ScoreOptions {
    fn default() -> Self {
        ScoreOptions {
            tolerance_cells: 1,
            ghost_distance_m: 0.3,
            visibility: Visibility::default(),
        }
    }
}

/// Map and trajectory scores.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Scores {
    /// see module docs
    pub precision: f64,
    /// see module docs
    pub recall: f64,
    /// see module docs
    pub f1: f64,
    /// see module docs
    pub ghost_ratio: f64,
    /// see module docs
    pub free_on_wall_ratio: f64,
    /// occupied map cells inside reach
    pub occupied_cells: usize,
    /// observable true wall cells
    pub observable_wall_cells: usize,
    /// map resolution, metres
    pub resolution_m: f64,
    /// ATE RMSE of positions, metres (when an estimated trajectory was given)
    pub ate_rmse_m: Option<f64>,
    /// final position error / distance travelled (when an estimated trajectory was given)
    pub final_drift_ratio: Option<f64>,
    /// true distance travelled, metres
    pub distance_m: f64,
}

/// Scoring failures.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    /// The map files could not be loaded.
    #[error("loading map: {0}")]
    Load(#[from] ogm::LoadError),
    /// The map's data does not match its size.
    #[error("map has {got} cells, expected {width}×{height}")]
    Size {
        /// cells present
        got: usize,
        /// columns
        width: u32,
        /// rows
        height: u32,
    },
    /// The map is rotated (map_server origin yaw ≠ 0), which the scorer does not support.
    #[error("map origin yaw {0} rad is not supported (must be 0)")]
    Rotated(f64),
    /// The scoring picture could not be encoded.
    #[error("scoring picture: {0}")]
    Picture(String),
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Cell {
    Unknown,
    Free,
    Occupied,
}

fn classify(v: i8) -> Cell {
    if v >= 65 {
        Cell::Occupied
    } else if (0..=25).contains(&v) {
        Cell::Free
    } else {
        Cell::Unknown
    }
}

/// The world's true trajectory in the map frame from its plan (scripted kinematics).
pub fn planned_trajectory(world: &World) -> Vec<TimedPose> {
    let body = scripted_trajectory(&world.plan, &world.robot, world.start, &ScriptOptions::default());
    trajectory_in_map(world, &body)
}

/// The map's cells on the scoring grid (the map's cells extended to cover the world), the true wall mask
/// and what was observable.
fn scoring_cells(
    map: &ogm::OccupancyArray,
    world: &World,
    truth: &[TimedPose],
    opts: &ScoreOptions,
) -> Result<(Vec<Cell>, Mask, Observable), ScoreError> {
    let (w, h) = (map.width as usize, map.height as usize);
    if map.data.len() != w * h {
        return Err(ScoreError::Size {
            got: map.data.len(),
            width: map.width,
            height: map.height,
        });
    }
    let res = map.resolution_m;
    // Scoring grid: the map's cells, extended on whole cells to cover the world.
    let segs = world.segments_in_map();
    let (lo, hi) = bounds_of(&segs);
    let ext = |lo_w: f64, origin: f64| ((origin - (lo_w - 0.5)) / res).ceil().max(0.0) as usize;
    let pad_x0 = ext(lo[0], map.origin_x_m);
    let pad_y0 = ext(lo[1], map.origin_y_m);
    let origin_x = map.origin_x_m - pad_x0 as f64 * res;
    let origin_y = map.origin_y_m - pad_y0 as f64 * res;
    let far_x = (map.origin_x_m + w as f64 * res).max(hi[0] + 0.5);
    let far_y = (map.origin_y_m + h as f64 * res).max(hi[1] + 0.5);
    let geometry = GridGeometry {
        resolution_m: res,
        origin_x_m: origin_x,
        origin_y_m: origin_y,
        width: ((far_x - origin_x) / res).ceil().max(1.0) as usize,
        height: ((far_y - origin_y) / res).ceil().max(1.0) as usize,
    };
    let mut cells = vec![Cell::Unknown; geometry.len()];
    for y in 0..h {
        for x in 0..w {
            let v = map.data.get(y * w + x).copied().unwrap_or(-1);
            if let Some(c) = cells.get_mut((y + pad_y0) * geometry.width + x + pad_x0) {
                *c = classify(v);
            }
        }
    }
    let truth_occ = truth_mask(world, geometry);
    let obs = observable(world, truth, geometry, &opts.visibility);
    Ok((cells, truth_occ, obs))
}

/// Scores an occupancy array (map frame) against `world` observed along `truth` (map frame).
pub fn score_map(
    map: &ogm::OccupancyArray,
    world: &World,
    truth: &[TimedPose],
    opts: &ScoreOptions,
) -> Result<Scores, ScoreError> {
    let (cells, truth_occ, obs) = scoring_cells(map, world, truth, opts)?;
    Ok(score_cells(&cells, &truth_occ, &obs, world, truth, opts))
}

/// What [`score_map`] counted, as an RGB PNG on the scoring grid (`scale` pixels a cell, first row = max
/// y): occupied cells matched to a true wall in black, occupied cells in reach that match none (they cost
/// precision) in red, ghosts among them (beyond `ghost_distance_m`) in magenta, occupied cells out of reach
/// (not counted) dark red; observable wall cells with no occupied cell near (they cost recall) in blue, those
/// the map calls free in orange, those recalled by an occupied neighbour dark grey; other cells light grey
/// when free, mid grey when unknown, darker out of reach.
pub fn score_picture(
    map: &ogm::OccupancyArray,
    world: &World,
    truth: &[TimedPose],
    opts: &ScoreOptions,
    scale: u32,
) -> Result<Vec<u8>, ScoreError> {
    let (cells, truth_occ, obs) = scoring_cells(map, world, truth, opts)?;
    picture_of(&cells, &truth_occ, &obs, world, opts, scale)
}

fn picture_of(
    cells: &[Cell],
    truth_occ: &Mask,
    obs: &Observable,
    world: &World,
    opts: &ScoreOptions,
    scale: u32,
) -> Result<Vec<u8>, ScoreError> {
    let g = truth_occ.geometry;
    let segs = world.segments_in_map();
    let mut occ = Mask::new(g);
    for (slot, c) in occ.cells.iter_mut().zip(cells) {
        *slot = *c == Cell::Occupied;
    }
    let truth_dil = truth_occ.dilate(opts.tolerance_cells);
    let occ_dil = occ.dilate(opts.tolerance_cells);
    let s = scale.clamp(1, 16) as usize;
    let (w, h) = (g.width, g.height);
    let mut img = Vec::with_capacity(w * h * s * s * 3);
    for row in (0..h).rev() {
        let mut line = Vec::with_capacity(w * s * 3);
        for cx in 0..w {
            let i = row * w + cx;
            let at = |m: &Mask| m.cells.get(i).copied().unwrap_or(false);
            let cell = cells.get(i).copied().unwrap_or(Cell::Unknown);
            let in_reach = at(&obs.reach);
            let rgb: [u8; 3] = if cell == Cell::Occupied {
                if at(&truth_dil) {
                    [0, 0, 0]
                } else if !in_reach {
                    [120, 60, 60]
                } else if distance_to_walls(&segs, g.center(cx, row)) > opts.ghost_distance_m {
                    [230, 0, 230]
                } else {
                    [230, 30, 30]
                }
            } else if at(truth_occ) && at(&obs.line_of_sight) {
                if cell == Cell::Free {
                    [255, 140, 0]
                } else if at(&occ_dil) {
                    [90, 90, 90]
                } else {
                    [30, 80, 255]
                }
            } else {
                let base: u8 = match cell {
                    Cell::Free => 235,
                    Cell::Unknown => 185,
                    Cell::Occupied => 0,
                };
                let v = if in_reach { base } else { base.saturating_sub(40) };
                [v, v, v]
            };
            for _ in 0..s {
                line.extend_from_slice(&rgb);
            }
        }
        for _ in 0..s {
            img.extend_from_slice(&line);
        }
    }
    crate::render::encode_rgb(&img, w * s, h * s).map_err(|e| ScoreError::Picture(e.to_string()))
}

fn score_cells(
    cells: &[Cell],
    truth_occ: &Mask,
    obs: &Observable,
    world: &World,
    truth: &[TimedPose],
    opts: &ScoreOptions,
) -> Scores {
    let g = truth_occ.geometry;
    let segs = world.segments_in_map();
    let mut occ = Mask::new(g);
    for (i, c) in cells.iter().enumerate() {
        if *c == Cell::Occupied
            && let Some(slot) = occ.cells.get_mut(i)
        {
            *slot = true;
        }
    }
    let truth_dil = truth_occ.dilate(opts.tolerance_cells);
    let occ_dil = occ.dilate(opts.tolerance_cells);
    let (mut n_occ, mut tp_occ, mut ghosts) = (0usize, 0usize, 0usize);
    let (mut n_wall, mut tp_wall, mut free_wall) = (0usize, 0usize, 0usize);
    for i in 0..g.len() {
        let (cx, cy) = (i % g.width, i / g.width);
        if occ.cells[i] && obs.reach.cells[i] {
            n_occ += 1;
            if truth_dil.cells[i] {
                tp_occ += 1;
            }
            if distance_to_walls(&segs, g.center(cx, cy)) > opts.ghost_distance_m {
                ghosts += 1;
            }
        }
        if truth_occ.cells[i] && obs.line_of_sight.cells[i] {
            n_wall += 1;
            if occ_dil.cells[i] {
                tp_wall += 1;
            }
            if cells.get(i) == Some(&Cell::Free) {
                free_wall += 1;
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let precision = ratio(tp_occ, n_occ);
    let recall = ratio(tp_wall, n_wall);
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    Scores {
        precision,
        recall,
        f1,
        ghost_ratio: ratio(ghosts, n_occ),
        free_on_wall_ratio: ratio(free_wall, n_wall),
        occupied_cells: n_occ,
        observable_wall_cells: n_wall,
        resolution_m: g.resolution_m,
        ate_rmse_m: None,
        final_drift_ratio: None,
        distance_m: path_length(truth),
    }
}

/// Length of a trajectory's path, metres.
pub fn path_length(traj: &[TimedPose]) -> f64 {
    traj.windows(2)
        .map(|w| (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m))
        .sum()
}

/// The true pose at `t_s`, interpolated (the first before the start, the last after the end).
pub fn truth_at(truth: &[TimedPose], t_s: f64) -> Option<TimedPose> {
    let first = truth.first()?;
    if t_s <= first.t_s {
        return Some(*first);
    }
    let i = truth.partition_point(|p| p.t_s <= t_s);
    match (truth.get(i.wrapping_sub(1)), truth.get(i)) {
        (Some(a), Some(b)) => {
            let f = if b.t_s > a.t_s {
                (t_s - a.t_s) / (b.t_s - a.t_s)
            } else {
                0.0
            };
            Some(TimedPose {
                t_s,
                x_m: a.x_m + f * (b.x_m - a.x_m),
                y_m: a.y_m + f * (b.y_m - a.y_m),
                yaw_rad: wrap_angle(a.yaw_rad + f * wrap_angle(b.yaw_rad - a.yaw_rad)),
            })
        }
        _ => truth.last().copied(),
    }
}

/// ATE RMSE (m) and final drift ratio of `estimate` against `truth` (both map frame, same clock).
pub fn score_trajectory(estimate: &[TimedPose], truth: &[TimedPose]) -> (f64, f64) {
    let mut se = 0.0;
    let mut n = 0usize;
    let mut last_err = 0.0;
    for e in estimate {
        if let Some(t) = truth_at(truth, e.t_s) {
            let d2 = (e.x_m - t.x_m).powi(2) + (e.y_m - t.y_m).powi(2);
            se += d2;
            n += 1;
            last_err = d2.sqrt();
        }
    }
    let ate = if n > 0 { (se / n as f64).sqrt() } else { 0.0 };
    let dist = path_length(truth);
    (ate, if dist > 0.0 { last_err / dist } else { 0.0 })
}

/// Scores a map and, optionally, an estimated trajectory.
pub fn score_run(
    map: &ogm::OccupancyArray,
    world: &World,
    truth: &[TimedPose],
    estimate: Option<&[TimedPose]>,
    opts: &ScoreOptions,
) -> Result<Scores, ScoreError> {
    let mut s = score_map(map, world, truth, opts)?;
    if let Some(est) = estimate {
        let (ate, drift) = score_trajectory(est, truth);
        s.ate_rmse_m = Some(ate);
        s.final_drift_ratio = Some(drift);
    }
    Ok(s)
}

/// A saved map (unrotated) and the trajectory to score it along: `truth`, or the world's planned one.
fn load_for_scoring(
    yaml: &Path,
    world: &World,
    truth: Option<&[TimedPose]>,
) -> Result<(ogm::OccupancyArray, Vec<TimedPose>), ScoreError> {
    let (meta, map) = ogm::load_map(yaml)?;
    if meta.origin[2].abs() > 1e-9 {
        return Err(ScoreError::Rotated(meta.origin[2]));
    }
    let truth = truth.map_or_else(|| planned_trajectory(world), <[TimedPose]>::to_vec);
    Ok((map, truth))
}

/// Scores a map_server map (YAML + PGM/PNG) against `world`, observed along `truth` (map frame) or,
/// when `None`, along the world's planned trajectory. For `radarmap score MAP.yaml --world NAME`.
pub fn score_map_files(
    yaml: &Path,
    world: &World,
    truth: Option<&[TimedPose]>,
    opts: &ScoreOptions,
) -> Result<Scores, ScoreError> {
    let (map, truth) = load_for_scoring(yaml, world, truth)?;
    score_map(&map, world, &truth, opts)
}

/// [`score_map_files`] and [`score_picture`] of the same map: its scores and the picture of what they counted.
pub fn score_map_files_with_picture(
    yaml: &Path,
    world: &World,
    truth: Option<&[TimedPose]>,
    opts: &ScoreOptions,
    scale: u32,
) -> Result<(Scores, Vec<u8>), ScoreError> {
    let (map, truth) = load_for_scoring(yaml, world, truth)?;
    let (cells, truth_occ, obs) = scoring_cells(&map, world, &truth, opts)?;
    Ok((
        score_cells(&cells, &truth_occ, &obs, world, &truth, opts),
        picture_of(&cells, &truth_occ, &obs, world, opts, scale)?,
    ))
}

/// The ground-truth map as an occupancy array: 100 on surfaces, 0 where observable and free, −1 elsewhere.
pub fn truth_array(
    world: &World,
    truth: &[TimedPose],
    resolution_m: f64,
    vis: &Visibility,
) -> ogm::OccupancyArray {
    let g = crate::truth::world_geometry(world, resolution_m);
    let occ = truth_mask(world, g);
    let obs = observable(world, truth, g, vis);
    let data = (0..g.len())
        .map(|i| {
            if occ.cells[i] {
                100
            } else if obs.line_of_sight.cells[i] {
                0
            } else {
                -1
            }
        })
        .collect();
    ogm::OccupancyArray {
        width: g.width as u32,
        height: g.height as u32,
        resolution_m: g.resolution_m,
        origin_x_m: g.origin_x_m,
        origin_y_m: g.origin_y_m,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_map_scores_f1_one_against_itself() {
        for name in ["thesis_hallway", "l_corridor", "office", "thesis_box"] {
            let w = World::builtin(name).unwrap();
            let traj = planned_trajectory(&w);
            for res in [0.05, 0.02] {
                let map = truth_array(&w, &traj, res, &Visibility::default());
                let s = score_map(&map, &w, &traj, &ScoreOptions::default()).unwrap();
                assert!(
                    s.f1 > 0.999 && s.precision > 0.999 && s.recall > 0.999,
                    "{name} {res}: {s:?}"
                );
                assert_eq!(s.ghost_ratio, 0.0, "{name}");
                assert_eq!(s.free_on_wall_ratio, 0.0, "{name}");
                assert!(s.observable_wall_cells > 50, "{name}: {s:?}");
            }
        }
    }

    #[test]
    fn map_server_files_round_trip_through_the_scorer() {
        let w = World::builtin("l_corridor").unwrap();
        let traj = planned_trajectory(&w);
        let map = truth_array(&w, &traj, 0.05, &Visibility::default());
        let dir = tempfile::tempdir().unwrap();
        let files = ogm::save_map(&map, &dir.path().join("truth"), ogm::MapSaverFlavor::Ros1).unwrap();
        let s = score_map_files(&files.yaml, &w, None, &ScoreOptions::default()).unwrap();
        assert!(s.f1 > 0.999, "{s:?}");
        let missing = score_map_files(&dir.path().join("nope.yaml"), &w, None, &ScoreOptions::default());
        assert!(missing.is_err());
    }

    #[test]
    fn ghosts_and_missing_walls_lower_the_scores() {
        let w = World::builtin("thesis_hallway").unwrap();
        let traj = planned_trajectory(&w);
        let mut map = truth_array(&w, &traj, 0.05, &Visibility::default());
        let wdt = map.width as usize;
        // a ghost blob in the corridor 1 m ahead of the start, and erase half the walls
        let gx = ((1.0 - map.origin_x_m) / 0.05) as usize;
        let gy = ((0.0 - map.origin_y_m) / 0.05) as usize;
        for dy in 0..3 {
            for dx in 0..10 {
                map.data[(gy + dy) * wdt + gx + dx] = 100;
            }
        }
        let mut k = 0;
        for v in map.data.iter_mut() {
            if *v == 100 {
                k += 1;
                if k % 2 == 0 {
                    *v = 0;
                }
            }
        }
        let s = score_map(&map, &w, &traj, &ScoreOptions::default()).unwrap();
        assert!(s.ghost_ratio > 0.0 && s.precision < 1.0, "{s:?}");
        assert!(s.free_on_wall_ratio > 0.1, "{s:?}");
        assert!(s.f1 < 0.999);
    }

    #[test]
    fn trajectory_scores() {
        let truth: Vec<TimedPose> = (0..=10)
            .map(|i| TimedPose {
                t_s: i as f64,
                x_m: i as f64 * 0.1,
                y_m: 0.0,
                yaw_rad: 0.0,
            })
            .collect();
        let est: Vec<TimedPose> = truth
            .iter()
            .map(|p| TimedPose {
                y_m: 0.01 * p.t_s,
                ..*p
            })
            .collect();
        let (ate, drift) = score_trajectory(&est, &truth);
        assert!(ate > 0.05 && ate < 0.07, "{ate}");
        assert!((drift - 0.1).abs() < 1e-9, "{drift}");
        assert_eq!(score_trajectory(&truth, &truth), (0.0, 0.0));
    }

    #[test]
    fn scores_serialise_to_json() {
        let s = Scores {
            f1: 0.5,
            ate_rmse_m: Some(0.1),
            ..Scores::default()
        };
        let j = serde_json::to_string(&s).unwrap();
        assert!(j.contains("\"f1\":0.5"));
    }
}
