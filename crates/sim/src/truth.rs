//! Ground truth: the true trajectory in the map frame, the true occupancy grid of a world at any
//! resolution, and the region the radar could have observed.
//!
//! The **map frame** is the robot's start pose: origin at the start position of the axle midpoint, x along
//! the start heading, y to the left. Grids are row-major with row 0 at the lowest y (map_server's
//! internal order; the PGM flips it).

use crate::robot::BodyState;
use crate::world::{Pose2, RobotGeometry, Segment, World, bounds_of, wrap_angle};

/// A time-stamped 2D pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TimedPose {
    /// seconds since the start of the run
    pub t_s: f64,
    /// metres
    pub x_m: f64,
    /// metres
    pub y_m: f64,
    /// radians
    pub yaw_rad: f64,
}

impl TimedPose {
    /// As a [`Pose2`].
    pub fn pose(&self) -> Pose2 {
        Pose2 {
            x_m: self.x_m,
            y_m: self.y_m,
            yaw_rad: self.yaw_rad,
        }
    }
}

/// Body trajectory (world frame) → map-frame poses.
pub fn trajectory_in_map(world: &World, body: &[BodyState]) -> Vec<TimedPose> {
    body.iter()
        .map(|b| {
            let p = world.start.inverse_apply([b.pose.x_m, b.pose.y_m]);
            TimedPose {
                t_s: b.t_s,
                x_m: p[0],
                y_m: p[1],
                yaw_rad: wrap_angle(b.pose.yaw_rad - world.start.yaw_rad),
            }
        })
        .collect()
}

/// Geometry of a grid: resolution, lower-left corner of cell (0, 0) in the map frame, size.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GridGeometry {
    /// metres per cell
    pub resolution_m: f64,
    /// map-frame x of the left edge of column 0
    pub origin_x_m: f64,
    /// map-frame y of the bottom edge of row 0
    pub origin_y_m: f64,
    /// columns
    pub width: usize,
    /// rows
    pub height: usize,
}

impl GridGeometry {
    /// A grid covering `lo..hi` (map frame) plus `margin_m`, with cell edges on multiples of the resolution.
    pub fn covering(lo: [f64; 2], hi: [f64; 2], resolution_m: f64, margin_m: f64) -> GridGeometry {
        let r = resolution_m.max(1e-4);
        let x0 = ((lo[0] - margin_m) / r).floor() * r;
        let y0 = ((lo[1] - margin_m) / r).floor() * r;
        let width = (((hi[0] + margin_m - x0) / r).ceil().max(1.0)) as usize;
        let height = (((hi[1] + margin_m - y0) / r).ceil().max(1.0)) as usize;
        GridGeometry {
            resolution_m: r,
            origin_x_m: x0,
            origin_y_m: y0,
            width,
            height,
        }
    }

    /// Cell index of a map-frame point, if inside.
    pub fn cell_of(&self, p: [f64; 2]) -> Option<(usize, usize)> {
        let cx = ((p[0] - self.origin_x_m) / self.resolution_m).floor();
        let cy = ((p[1] - self.origin_y_m) / self.resolution_m).floor();
        if cx < 0.0 || cy < 0.0 || cx >= self.width as f64 || cy >= self.height as f64 {
            return None;
        }
        Some((cx as usize, cy as usize))
    }

    /// Centre of a cell in the map frame.
    pub fn center(&self, cx: usize, cy: usize) -> [f64; 2] {
        [
            self.origin_x_m + (cx as f64 + 0.5) * self.resolution_m,
            self.origin_y_m + (cy as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// True for a grid without cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A boolean layer over a [`GridGeometry`].
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// geometry
    pub geometry: GridGeometry,
    /// row-major, row 0 at the lowest y
    pub cells: Vec<bool>,
}

impl Mask {
    /// All false.
    pub fn new(geometry: GridGeometry) -> Mask {
        Mask {
            geometry,
            cells: vec![false; geometry.len()],
        }
    }
    /// Value at (cx, cy); false outside.
    pub fn get(&self, cx: i64, cy: i64) -> bool {
        if cx < 0 || cy < 0 || cx >= self.geometry.width as i64 || cy >= self.geometry.height as i64 {
            return false;
        }
        self.cells
            .get(cy as usize * self.geometry.width + cx as usize)
            .copied()
            .unwrap_or(false)
    }
    /// Set (cx, cy) if inside.
    pub fn set(&mut self, cx: usize, cy: usize, v: bool) {
        if cx < self.geometry.width
            && let Some(c) = self.cells.get_mut(cy * self.geometry.width + cx)
        {
            *c = v;
        }
    }
    /// Number of true cells.
    pub fn count(&self) -> usize {
        self.cells.iter().filter(|c| **c).count()
    }
    /// Chebyshev dilation by `r` cells.
    pub fn dilate(&self, r: usize) -> Mask {
        if r == 0 {
            return self.clone();
        }
        let (w, h) = (self.geometry.width as i64, self.geometry.height as i64);
        let r = r as i64;
        // separable: rows then columns
        let mut tmp = vec![false; self.cells.len()];
        for y in 0..h {
            for x in 0..w {
                if self.get(x, y) {
                    for xx in (x - r).max(0)..=(x + r).min(w - 1) {
                        if let Some(c) = tmp.get_mut((y * w + xx) as usize) {
                            *c = true;
                        }
                    }
                }
            }
        }
        let mut out = vec![false; self.cells.len()];
        for y in 0..h {
            for x in 0..w {
                if tmp.get((y * w + x) as usize).copied().unwrap_or(false) {
                    for yy in (y - r).max(0)..=(y + r).min(h - 1) {
                        if let Some(c) = out.get_mut((yy * w + x) as usize) {
                            *c = true;
                        }
                    }
                }
            }
        }
        Mask {
            geometry: self.geometry,
            cells: out,
        }
    }
}

/// Mark the cells a segment passes through (Amanatides–Woo traversal).
pub fn rasterize_segment(mask: &mut Mask, a: [f64; 2], b: [f64; 2]) {
    let g = mask.geometry;
    let to_cell = |p: [f64; 2]| {
        (
            (p[0] - g.origin_x_m) / g.resolution_m,
            (p[1] - g.origin_y_m) / g.resolution_m,
        )
    };
    let (ax, ay) = to_cell(a);
    let (bx, by) = to_cell(b);
    let (mut cx, mut cy) = (ax.floor() as i64, ay.floor() as i64);
    let (ex, ey) = (bx.floor() as i64, by.floor() as i64);
    let (dx, dy) = (bx - ax, by - ay);
    let sx = if dx > 0.0 { 1 } else { -1 };
    let sy = if dy > 0.0 { 1 } else { -1 };
    let t_dx = if dx != 0.0 {
        (1.0 / dx).abs()
    } else {
        f64::INFINITY
    };
    let t_dy = if dy != 0.0 {
        (1.0 / dy).abs()
    } else {
        f64::INFINITY
    };
    let mut t_mx = if dx > 0.0 {
        (ax.floor() + 1.0 - ax) * t_dx
    } else if dx < 0.0 {
        (ax - ax.floor()) * t_dx
    } else {
        f64::INFINITY
    };
    let mut t_my = if dy > 0.0 {
        (ay.floor() + 1.0 - ay) * t_dy
    } else if dy < 0.0 {
        (ay - ay.floor()) * t_dy
    } else {
        f64::INFINITY
    };
    let max_steps = (ex - cx).abs() + (ey - cy).abs() + 2;
    for _ in 0..=max_steps {
        if cx >= 0 && cy >= 0 {
            mask.set(cx as usize, cy as usize, true);
        }
        if cx == ex && cy == ey {
            break;
        }
        if t_mx < t_my {
            t_mx += t_dx;
            cx += sx;
        } else {
            t_my += t_dy;
            cy += sy;
        }
    }
}

/// The true occupancy of `world` on `geometry` (map frame): every cell a wall or obstacle side passes.
pub fn truth_mask(world: &World, geometry: GridGeometry) -> Mask {
    let mut m = Mask::new(geometry);
    for s in world.segments_in_map() {
        rasterize_segment(&mut m, s.a_m, s.b_m);
    }
    m
}

/// A grid geometry covering the whole world (map frame) with a 0.5 m margin.
pub fn world_geometry(world: &World, resolution_m: f64) -> GridGeometry {
    let (lo, hi) = bounds_of(&world.segments_in_map());
    GridGeometry::covering(lo, hi, resolution_m, 0.5)
}

/// What the sensor could have seen.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Visibility {
    /// maximum range considered, metres
    pub max_range_m: f64,
    /// half field of view, degrees
    pub fov_deg: f64,
    /// rays continue through surfaces while the two-way loss stays above this, dB
    pub max_two_way_loss_db: f64,
    /// poses are taken every this many metres or …
    pub pose_step_m: f64,
    /// … this many degrees of rotation
    pub pose_step_deg: f64,
}

impl Default for Visibility {
    fn default() -> Self {
        Visibility {
            max_range_m: 5.0,
            fov_deg: 50.0,
            max_two_way_loss_db: -20.0,
            pose_step_m: 0.1,
            pose_step_deg: 5.0,
        }
    }
}

/// The observable masks along a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Observable {
    /// cells on a line of sight (through transmissive surfaces) within range and FOV, including the
    /// surface cells that end or attenuate the rays
    pub line_of_sight: Mask,
    /// cells within range and FOV regardless of walls (where ghosts can appear)
    pub reach: Mask,
}

fn radar_poses(traj: &[TimedPose], geom: &RobotGeometry, vis: &Visibility) -> Vec<Pose2> {
    let mount = Pose2 {
        x_m: geom.radar_forward_m,
        y_m: geom.radar_left_m,
        yaw_rad: geom.radar_yaw_deg.to_radians(),
    };
    let mut out: Vec<Pose2> = Vec::new();
    let mut last: Option<Pose2> = None;
    for p in traj {
        let body = p.pose();
        let take = match last {
            None => true,
            Some(l) => {
                (l.x_m - body.x_m).hypot(l.y_m - body.y_m) >= vis.pose_step_m
                    || wrap_angle(l.yaw_rad - body.yaw_rad).abs() >= vis.pose_step_deg.to_radians()
            }
        };
        if take {
            out.push(body.compose(&mount));
            last = Some(body);
        }
    }
    if let Some(p) = traj.last() {
        out.push(p.pose().compose(&mount));
    }
    out
}

/// Cast the visibility rays along the trajectory (map frame).
pub fn observable(world: &World, traj: &[TimedPose], geometry: GridGeometry, vis: &Visibility) -> Observable {
    let segs: Vec<Segment> = world.segments_in_map();
    let mut los = Mask::new(geometry);
    let mut reach = Mask::new(geometry);
    let res = geometry.resolution_m;
    let dtheta = (res / vis.max_range_m.max(res)).max(1e-4);
    let n_rays = (2.0 * vis.fov_deg.to_radians() / dtheta).ceil() as i64;
    for pose in radar_poses(traj, &world.robot, vis) {
        for i in 0..=n_rays {
            let a = pose.yaw_rad - vis.fov_deg.to_radians() + i as f64 * dtheta;
            let d = [a.cos(), a.sin()];
            let o = [pose.x_m, pose.y_m];
            let mut hits: Vec<(f64, usize)> = segs
                .iter()
                .enumerate()
                .filter_map(|(k, s)| crate::world::ray_segment(o, d, s).map(|t| (t, k)))
                .filter(|(t, _)| *t <= vis.max_range_m)
                .collect();
            hits.sort_by(|x, y| x.0.total_cmp(&y.0));
            let mut end = vis.max_range_m;
            let mut loss = 0.0;
            for (t, k) in &hits {
                let Some(s) = segs.get(*k) else { continue };
                let m = world.material_of(s);
                // the surface cell itself is observable (nudge into the cell the ray enters)
                let p = [o[0] + (t + 1e-6) * d[0], o[1] + (t + 1e-6) * d[1]];
                if let Some((cx, cy)) = geometry.cell_of(p) {
                    los.set(cx, cy, true);
                }
                loss += 2.0 * m.transmission_db;
                if m.is_opaque() || loss < vis.max_two_way_loss_db {
                    end = *t;
                    break;
                }
            }
            let far = [o[0] + vis.max_range_m * d[0], o[1] + vis.max_range_m * d[1]];
            let stop = [o[0] + end * d[0], o[1] + end * d[1]];
            rasterize_segment(&mut reach, o, far);
            rasterize_segment(&mut los, o, stop);
        }
    }
    Observable {
        line_of_sight: los,
        reach,
    }
}

/// Distance from a map-frame point to the nearest true surface.
pub fn distance_to_walls(segs_map: &[Segment], p: [f64; 2]) -> f64 {
    segs_map
        .iter()
        .map(|s| crate::world::point_segment_distance(p, s))
        .fold(f64::INFINITY, f64::min)
}

/// Where a point lies across the true wall it is on ([`offset_from_wall`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallOffset {
    /// Signed distance from the wall's line along `normal`, m.
    pub offset_m: f64,
    /// The wall's unit normal (its direction turned left).
    pub normal: [f64; 2],
    /// How far behind the wall the point lies as the observer sees it (negative: in front), m.
    pub depth_m: f64,
}

/// The wall of `segs` (at least 0.5 m long) that `p` lies on: the nearest whose middle 80 % it projects onto
/// within `max_off_m`, with the point's offset across it and its depth as seen from `observer` (developer
/// tools: how far from their walls detections or map cells lie).
pub fn offset_from_wall(
    segs: &[Segment],
    p: [f64; 2],
    observer: [f64; 2],
    max_off_m: f64,
) -> Option<WallOffset> {
    let mut best: Option<WallOffset> = None;
    for s in segs {
        let e = [s.b_m[0] - s.a_m[0], s.b_m[1] - s.a_m[1]];
        let l = e[0].hypot(e[1]);
        if l < 0.5 {
            continue;
        }
        let t = ((p[0] - s.a_m[0]) * e[0] + (p[1] - s.a_m[1]) * e[1]) / (l * l);
        if !(0.1..=0.9).contains(&t) {
            continue;
        }
        let normal = [-e[1] / l, e[0] / l];
        let offset_m = (p[0] - s.a_m[0]) * normal[0] + (p[1] - s.a_m[1]) * normal[1];
        if offset_m.abs() > max_off_m || best.is_some_and(|b| b.offset_m.abs() <= offset_m.abs()) {
            continue;
        }
        let observer_side = (observer[0] - s.a_m[0]) * normal[0] + (observer[1] - s.a_m[1]) * normal[1];
        let depth_m = if observer_side >= 0.0 { -offset_m } else { offset_m };
        best = Some(WallOffset {
            offset_m,
            normal,
            depth_m,
        });
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{ScriptOptions, scripted_trajectory};

    /// A point 3 cm beyond a wall 2 m ahead of the observer is 3 cm deep; one in front of it is negative;
    /// one past the wall's middle 80 % or too far off belongs to no wall.
    #[test]
    fn offset_from_wall_measures_depth_from_the_observer() {
        let wall = Segment {
            a_m: [2.0, -1.0],
            b_m: [2.0, 1.0],
            material: 0,
            height_m: 2.0,
        };
        let segs = [wall];
        let behind = offset_from_wall(&segs, [2.03, 0.0], [0.0, 0.0], 0.15).unwrap();
        assert!((behind.depth_m - 0.03).abs() < 1e-12, "{behind:?}");
        let front = offset_from_wall(&segs, [1.96, 0.5], [0.0, 0.0], 0.15).unwrap();
        assert!((front.depth_m + 0.04).abs() < 1e-12, "{front:?}");
        // seen from the other side, the same point is in front
        let other = offset_from_wall(&segs, [2.03, 0.0], [4.0, 0.0], 0.15).unwrap();
        assert!((other.depth_m + 0.03).abs() < 1e-12, "{other:?}");
        assert!(offset_from_wall(&segs, [2.0, 0.95], [0.0, 0.0], 0.15).is_none());
        assert!(offset_from_wall(&segs, [2.2, 0.0], [0.0, 0.0], 0.15).is_none());
    }

    #[test]
    fn truth_grid_has_the_walls_in_the_map_frame() {
        let w = World::builtin("thesis_hallway").unwrap();
        let g = world_geometry(&w, 0.05);
        let m = truth_mask(&w, g);
        // the top divider is 0.5 m to the left of the start (map y = +0.5) along x in -0.8..2.86
        let (cx, cy) = g.cell_of([1.0, 0.5 + 1e-3]).unwrap();
        assert!(m.get(cx as i64, cy as i64) || m.get(cx as i64, cy as i64 - 1));
        // free corridor centre
        let (cx, cy) = g.cell_of([1.0, 0.0]).unwrap();
        assert!(!m.get(cx as i64, cy as i64));
        // right concrete wall at world x 7.5 → map x 7.5
        let (cx, cy) = g.cell_of([7.5 + 1e-3, -0.5]).unwrap();
        assert!(m.get(cx as i64, cy as i64) || m.get(cx as i64 - 1, cy as i64));
    }

    #[test]
    fn observable_is_inside_reach_and_sees_the_end_wall() {
        let w = World::builtin("thesis_hallway").unwrap();
        let body = scripted_trajectory(&w.plan, &w.robot, w.start, &ScriptOptions::default());
        let traj = trajectory_in_map(&w, &body);
        let g = world_geometry(&w, 0.05);
        let obs = observable(&w, &traj, g, &Visibility::default());
        assert!(
            obs.line_of_sight
                .cells
                .iter()
                .zip(&obs.reach.cells)
                .all(|(l, r)| !*l || *r)
        );
        let truth = truth_mask(&w, g);
        let seen_wall = truth
            .cells
            .iter()
            .zip(&obs.line_of_sight.cells)
            .filter(|(t, o)| **t && **o)
            .count();
        assert!(seen_wall > 100, "{seen_wall}");
        // the left end wall (map x = -3) is behind the robot: never observed
        let (cx, cy) = g.cell_of([-3.0 + 1e-3, -0.5]).unwrap();
        assert!(!obs.line_of_sight.get(cx as i64, cy as i64));
    }
}
