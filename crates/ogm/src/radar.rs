//! Radar inverse sensor model.
//!
//! A radar detection is not a laser point: its range is precise (a few cm) but its azimuth is uncertain
//! by about the array's resolution (14.5 degrees on the AWR1843 with 2 TX), and its returns pass through
//! plastic and bounce off metal. Per scan, [`OccupancyGrid::insert_radar_scan`]:
//!
//! 1. treats detections beyond `max_range_m`, or beyond the range where the beam's lateral spread
//!    `range * tan(beam sigma)` exceeds `hit_max_lateral_m`, as clearing-only; drops detections that are not
//!    finite, nearer than `min_range_m`, or weaker than `snr_min_db`; and weights the rest by SNR (0 at
//!    `snr_min_db`, 1 at `snr_full_db`) and, with `hit_range_ref_m`, by `hit_range_ref_m / range` beyond it;
//! 2. walks each detection's central ray through the current map: if a *confidently occupied* cell
//!    (probability >= `ghost_block_prob`, by default `confident_prob`) lies nearer than
//!    `range - ghost_margin_m`, the detection is a likely multipath ghost (a second bounce seen "through" a
//!    known wall) and marks nothing occupied, unless it lies less than `ghost_near_m` behind that cell and
//!    the cell is not at `ghost_near_block_prob` (the far face of a desk, a wall just behind a partition:
//!    returns through a near face come from close behind it, a mirror image from a reflector's distance
//!    behind); so is a detection behind a strong one of the same scan
//!    (`shadow_snr_db`, within a quarter of the azimuth resolution), which catches the mirror images of a
//!    metal plate before the map knows the plate; and, with `mirror_depth_m`, a detection up to that far
//!    behind an occupied cell whose reflection across that wall's local line lands on an occupied cell (the
//!    two-bounce path radar -> wall -> that surface -> back unfolds to it: the corner image that doubles a
//!    corridor's end wall), or one at twice the range of an occupied cell on its ray (a second-trip echo);
//! 3. spreads every other detection over its uncertainty: a patch `+-azimuth_spread_sigmas` sigmas (the
//!    accuracy sigma, `azimuth_sigma_rad`) wide in azimuth and `+-range_spread_sigmas` sigmas deep in range,
//!    each cell weighted by the Gaussians in azimuth and range times the detection's weight, so cells where
//!    repeated hits agree accumulate and the rest wash out. The patch narrows where earlier hits agree: each
//!    cell's weight is also multiplied by `(p_cell / p_max) ^ attribution_exponent`, its current occupancy
//!    probability (0.5 if unknown) relative to the most occupied cell of the patch, so a detection is
//!    attributed to the obstacle the map already knows instead of being smeared sideways over known free
//!    space;
//! 4. clears free space conservatively along the central ray: with the weaker `prob_miss`, only out to
//!    `range - range spread - clear_margin_m - range * sin(sigma)` and never beyond the range where the
//!    beam's lateral spread exceeds `clear_max_lateral_m`, and it stops before the first confidently
//!    occupied cell (it never clears through a known wall);
//! 5. like OctoMap, updates each cell at most once per scan, and occupied wins over free (the hit patch
//!    is applied first, with the largest weight any detection gave the cell).
//!
//! The scan's *moving* detections go to [`OccupancyGrid::clear_around_movers`]: the known cells around a
//! mover (one with another mover nearby, and not behind a known wall) are cleared, so a person who stood
//! still and walks on takes their cells with them. The caller passes only movers it trusts: the daemon
//! confirms them from frame to frame like the static detections ([`crate::FrameConfirmer`], against the
//! movers of the frames before), since a CFAR false alarm's Doppler is noise and it is classed moving; and a
//! detection is a mover only when its Doppler is not a static point's under the filter's velocity either,
//! since a frame's velocity fit is now and then wrong, and then calls the walls moving.

use crate::centroids::HitCentroids;
use crate::config::{RadarModelConfig, logodds, probability};
use crate::dda::{Dda, key};
use crate::footprint::disc_cells;
use crate::grid::{InsertStats, OccupancyGrid, coord_ok};

/// A 2D pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// x, metres.
    pub x_m: f64,
    /// y, metres.
    pub y_m: f64,
    /// Heading, radians, counter-clockwise from +x.
    pub yaw_rad: f64,
}

/// One static radar detection in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadarHit {
    /// Range, metres.
    pub range_m: f32,
    /// Azimuth, radians, counter-clockwise positive from boresight (a target on the sensor's left is
    /// positive). Note that the TI demo's point cloud has x to the right and y along boresight: the
    /// azimuth is `atan2(-x_ti, y_ti)`.
    pub azimuth_rad: f32,
    /// Signal-to-noise ratio, dB.
    pub snr_db: f32,
}

/// A moving detection clears only with another one of the same scan this close, m (a person's size).
const MOVER_COMPANY_M: f64 = 0.3;

/// A clearing ray of the current scan.
struct ClearRay {
    cos: f64,
    sin: f64,
    length_m: f64,
    weight: f32,
}

/// The stats of a scan of `n` detections refused whole: an invalid model or a pose that is not finite or
/// too far out. `None` when it can be inserted.
fn refused(pose: Pose2, model: &RadarModelConfig, n: usize) -> Option<InsertStats> {
    let ok = model.validate().is_ok()
        && pose.yaw_rad.is_finite()
        && coord_ok(pose.x_m as f32)
        && coord_ok(pose.y_m as f32);
    (!ok).then(|| InsertStats {
        origin_rejected: true,
        points_rejected: n,
        ..InsertStats::default()
    })
}

fn gauss(x: f64) -> f64 {
    (-0.5 * x * x).exp()
}

impl OccupancyGrid {
    /// The distance from `o` of the first cell on the segment `o -> e` (beyond `skip_m`) that makes a
    /// detection at `e` a ghost: a cell at log-odds `hi_lo` or above blocks anywhere; a cell at `conf_lo` or
    /// above only when `e` lies more than `near_m` behind it. Read-only (creates no tile).
    fn first_blocker(
        &self,
        o: (f64, f64),
        e: (f64, f64),
        conf_lo: f32,
        hi_lo: f32,
        near_m: f64,
        skip_m: f64,
    ) -> Option<f64> {
        let res = self.resolution_m();
        let range = (e.0 - o.0).hypot(e.1 - o.1);
        let mut dda = Dda::new(o.0 as f32, o.1 as f32, e.0 as f32, e.1 as f32, res, 1.0 / res)?;
        loop {
            let (kx, ky) = (dda.cx, dda.cy);
            if let Some(l) = self.logodds_at_key(kx, ky)
                && l >= conf_lo
            {
                let d = ((f64::from(kx) + 0.5) * res - o.0).hypot((f64::from(ky) + 0.5) * res - o.1);
                if d >= skip_m && (l >= hi_lo || range - d > near_m) {
                    return Some(d);
                }
            }
            dda.advance()?;
        }
    }

    /// The mirror-image test (`RadarModelConfig::mirror_depth_m`): if the detection at `e` seen from `o`
    /// lies `gap_min_m..=gap_max_m` behind the last cell at `wall_lo` or above on its ray (beyond `skip_m`),
    /// and its reflection across that wall's local line lands on a cell at `wall_lo` or above, returns the
    /// wall's distance from `o`. So does a detection at twice the range of an occupied cell on its ray (a
    /// second-trip echo between the board and a plate, at any depth). The local line is the direction through the crossing cell that the most
    /// occupied cells within 0.25 m lie on; with fewer than 3 on it there is no test. Read-only.
    fn mirror_wall(
        &self,
        o: (f64, f64),
        e: (f64, f64),
        wall_lo: f32,
        gap_min_m: f64,
        gap_max_m: f64,
        skip_m: f64,
    ) -> Option<f64> {
        let res = self.resolution_m();
        let range = (e.0 - o.0).hypot(e.1 - o.1);
        let mut dda = Dda::new(o.0 as f32, o.1 as f32, e.0 as f32, e.1 as f32, res, 1.0 / res)?;
        // The wall nearest in front of the detection: the last occupied cell at least `gap_min_m` before it
        // (near a corner the ray first crosses the other wall's spread; the mirror is the wall just in front).
        let mut last: Option<(i32, i32, f64)> = None;
        // A second-trip echo (radar -> wall -> radar board -> wall -> radar) lies at twice the wall's range.
        let trip_tol = gap_min_m.max(2.0 * res);
        let mut second_trip: Option<f64> = None;
        loop {
            let (kx, ky) = (dda.cx, dda.cy);
            let d = ((f64::from(kx) + 0.5) * res - o.0).hypot((f64::from(ky) + 0.5) * res - o.1);
            if d > range - gap_min_m {
                break;
            }
            if d >= skip_m && self.logodds_at_key(kx, ky).is_some_and(|l| l >= wall_lo) {
                last = Some((kx, ky, d));
                if second_trip.is_none() && (range - 2.0 * d).abs() <= trip_tol {
                    second_trip = Some(d);
                }
            }
            if dda.advance().is_none() {
                break;
            }
        }
        if second_trip.is_some() {
            return second_trip;
        }
        let (kx, ky, d) = last?;
        if range - d > gap_max_m {
            return None;
        }
        // The wall's local line: of 36 directions through the crossing cell, the one with the most occupied
        // cells within 0.75 cell of it (an L corner next to the crossing does not tilt it, as a principal
        // axis would), through the mean offset of those cells.
        let k = (0.25 / res).ceil() as i32;
        let mut cells: Vec<(f64, f64)> = Vec::new();
        for dy in -k..=k {
            for dx in -k..=k {
                if self
                    .logodds_at_key(kx + dx, ky + dy)
                    .is_some_and(|l| l >= wall_lo)
                {
                    cells.push((f64::from(dx) * res, f64::from(dy) * res));
                }
            }
        }
        let tol = 0.75 * res;
        let mut best: Option<(usize, f64, f64)> = None;
        for j in 0..36 {
            let a = f64::from(j) * std::f64::consts::PI / 36.0;
            let (nx, ny) = (-a.sin(), a.cos());
            let (mut cnt, mut off) = (0usize, 0.0);
            for (x, y) in &cells {
                let perp = x * nx + y * ny;
                if perp.abs() <= tol {
                    cnt += 1;
                    off += perp;
                }
            }
            if best.is_none_or(|(c, _, _)| cnt > c) {
                best = Some((cnt, a, off / cnt.max(1) as f64));
            }
        }
        let (cnt, ang, off) = best?;
        if cnt < 3 {
            return None;
        }
        let (nx, ny) = (-ang.sin(), ang.cos());
        let px = (f64::from(kx) + 0.5) * res + off * nx;
        let py = (f64::from(ky) + 0.5) * res + off * ny;
        let s = (e.0 - px) * nx + (e.1 - py) * ny;
        let s_o = (o.0 - px) * nx + (o.1 - py) * ny;
        // behind the wall as seen from the sensor, and far enough from it that the reflection cannot land
        // on the wall's own cells
        let off_wall_m = gap_min_m.max(1.5 * res);
        if s * s_o >= 0.0 || s.abs() < off_wall_m {
            return None;
        }
        let (rx, ry) = (e.0 - 2.0 * s * nx, e.1 - 2.0 * s * ny);
        let (qx, qy) = (self.key_of(rx), self.key_of(ry));
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (cx, cy) = ((f64::from(qx + dx) + 0.5) * res, (f64::from(qy + dy) + 0.5) * res);
                let to_line = (cx - px) * nx + (cy - py) * ny;
                if to_line.abs() >= off_wall_m
                    && self
                        .logodds_at_key(qx + dx, qy + dy)
                        .is_some_and(|l| l >= wall_lo)
                {
                    return Some(d);
                }
            }
        }
        None
    }

    /// The distance of the first cell on the ray `o -> e` (beyond `skip_m`) at `conf_lo` or above.
    fn first_confident(&self, o: (f64, f64), e: (f64, f64), conf_lo: f32, skip_m: f64) -> Option<f64> {
        self.first_blocker(o, e, conf_lo, conf_lo, 0.0, skip_m)
    }

    /// Inserts one radar scan: `hits` (static detections, sensor frame) seen from `sensor_pose` (map
    /// frame), through the radar inverse sensor model described in the module docs, with `model`'s
    /// parameters and this grid's clamps. An invalid `model` (see [`RadarModelConfig::validate`]) or a
    /// non-finite pose inserts nothing (`origin_rejected`).
    pub fn insert_radar_scan(
        &mut self,
        sensor_pose: Pose2,
        hits: &[RadarHit],
        model: &RadarModelConfig,
    ) -> InsertStats {
        self.insert_radar_scan_with_centroids(sensor_pose, hits, model, None)
    }

    /// [`Self::insert_radar_scan`] that also adds each detection that marked cells occupied (not a
    /// ghost, not clearing-only) to `centroids`, at its measured position with its SNR and range weight:
    /// where in the cells the surfaces are, for [`crate::extract_walls_with`]. The grid is updated exactly
    /// as by `insert_radar_scan`.
    pub fn insert_radar_scan_with_centroids(
        &mut self,
        sensor_pose: Pose2,
        hits: &[RadarHit],
        model: &RadarModelConfig,
        mut centroids: Option<&mut HitCentroids>,
    ) -> InsertStats {
        let mut stats = InsertStats::default();
        let Pose2 { x_m, y_m, yaw_rad } = sensor_pose;
        if let Some(rejected) = refused(sensor_pose, model, hits.len()) {
            return rejected;
        }
        let tag = self.next_stamp();
        let res = self.resolution_m();
        let inv_res = 1.0 / res;
        let p = self.params();
        let sigma = f64::from(model.azimuth_sigma_rad());
        let conf_lo = logodds(model.confident_prob);
        let ghost_lo = logodds(model.ghost_block_prob.unwrap_or(model.confident_prob));
        let ghost_near_lo = logodds(model.ghost_near_block_prob).max(ghost_lo);
        let mirror_lo = logodds(model.mirror_prob);
        let hit_lo = logodds(model.prob_hit);
        let miss_lo = logodds(model.prob_miss);
        let range_sigma = f64::from(model.range_sigma_m);
        let ang_half = f64::from(model.azimuth_spread_sigmas) * sigma;
        let rng_half = (f64::from(model.range_spread_sigmas) * range_sigma).max(0.5 * res);
        // The range caps follow the beam (which target of several the peak belongs to), not the sharper
        // accuracy of one dominant target's peak: far out, two scatterers a beam apart merge into one point.
        let beam_sigma = f64::from(model.beam_sigma_rad());
        let clear_cap = if beam_sigma > 0.0 {
            f64::from(model.clear_max_lateral_m) / beam_sigma.tan()
        } else {
            f64::INFINITY
        };
        let hit_cap = if beam_sigma > 0.0 {
            f64::from(model.hit_max_lateral_m) / beam_sigma.tan()
        } else {
            f64::INFINITY
        };
        let origin = (x_m, y_m);
        let step = 0.7 * res;

        let mut rays: Vec<ClearRay> = Vec::with_capacity(hits.len());
        let mut scan_cells: Vec<(i64, f32)> = Vec::new();
        let mut arc: Vec<(i64, f32)> = Vec::new();
        let mut dirs: Vec<(f64, f64, f64)> = Vec::new();
        let pack = |kx: i32, ky: i32| (i64::from(ky) << 32) | i64::from(kx as u32);

        // Strong detections of this scan (range, azimuth): each shadows its beam behind it.
        let shadow_half = 0.25 * f64::from(model.azimuth_resolution_rad);
        let shadows: Vec<(f64, f64)> = match model.shadow_snr_db {
            Some(min_snr) => hits
                .iter()
                .filter(|h| {
                    h.snr_db >= min_snr
                        && h.range_m.is_finite()
                        && h.azimuth_rad.is_finite()
                        && h.range_m >= model.min_range_m
                })
                .map(|h| (f64::from(h.range_m), f64::from(h.azimuth_rad)))
                .collect(),
            None => Vec::new(),
        };

        for h in hits {
            let (range, az, snr) = (f64::from(h.range_m), f64::from(h.azimuth_rad), h.snr_db);
            if !(range.is_finite() && az.is_finite() && snr.is_finite())
                || range > f64::from(crate::grid::MAX_ABS_COORD_M)
            {
                stats.points_rejected += 1;
                continue;
            }
            if range < f64::from(model.min_range_m) || snr < model.snr_min_db {
                stats.weak += 1;
                continue;
            }
            stats.points_used += 1;
            let w_snr = ((snr - model.snr_min_db) / (model.snr_full_db - model.snr_min_db)).clamp(0.0, 1.0);
            // A far hit spreads over more cells: its weight per cell falls with range beyond the reference,
            // so one far detection says as much in total as a near one.
            let w_range = if model.hit_range_ref_m > 0.0 && h.range_m > model.hit_range_ref_m {
                model.hit_range_ref_m / h.range_m
            } else {
                1.0
            };
            let theta = yaw_rad + az;
            let (sin, cos) = theta.sin_cos();
            let max_range = f64::from(model.max_range_m);
            let beyond = range > max_range || range > hit_cap;
            let mut clear_len = if range > max_range {
                max_range
            } else {
                range - rng_half - f64::from(model.clear_margin_m) - range * sigma.sin()
            }
            .min(clear_cap);
            if beyond {
                stats.points_beyond_range += 1;
            } else {
                let end = (x_m + cos * range, y_m + sin * range);
                // The nearest blocker: a confidently occupied cell on the ray, or a strong detection of
                // this scan in the same beam.
                let block = self
                    .first_blocker(
                        origin,
                        end,
                        ghost_lo,
                        ghost_near_lo,
                        f64::from(model.ghost_near_m),
                        f64::from(model.min_range_m),
                    )
                    .into_iter()
                    .chain(
                        shadows
                            .iter()
                            .filter(|(_, a2)| (a2 - az).abs() <= shadow_half)
                            .map(|(r2, _)| *r2),
                    )
                    .chain(second_trip_parent(hits, range, az, snr, model, shadow_half))
                    .reduce(f64::min)
                    .filter(|d| *d < range - f64::from(model.ghost_margin_m));
                let mirror = if block.is_none() && model.mirror_depth_m > 0.0 {
                    self.mirror_wall(
                        origin,
                        end,
                        mirror_lo,
                        2.0 * range_sigma,
                        f64::from(model.mirror_depth_m),
                        f64::from(model.min_range_m),
                    )
                } else {
                    None
                };
                if mirror.is_some() {
                    stats.mirror_images += 1;
                }
                if let Some(d) = block.or(mirror) {
                    stats.ghosts += 1;
                    clear_len = clear_len.min(d);
                } else {
                    if let Some(c) = centroids.as_deref_mut() {
                        c.add(x_m + cos * range, y_m + sin * range, w_snr * w_range);
                    }
                    // Spread the hit over its azimuth / range uncertainty.
                    arc.clear();
                    // One angular grid for the whole patch (fine enough at its far edge), with its
                    // directions and azimuth weights computed once.
                    let n_r = (2.0 * rng_half / step).ceil().max(1.0) as i32;
                    let n_a = (2.0 * ang_half * (range + rng_half) / step).ceil().max(1.0) as i32;
                    dirs.clear();
                    dirs.extend((0..=n_a).map(|ia| {
                        let a = -ang_half + 2.0 * ang_half * f64::from(ia) / f64::from(n_a);
                        let (s, c) = (theta + a).sin_cos();
                        (s, c, gauss(a / sigma))
                    }));
                    for ir in 0..=n_r {
                        let r = range - rng_half + 2.0 * rng_half * f64::from(ir) / f64::from(n_r);
                        let w_r = gauss((r - range) / range_sigma);
                        for &(s, c, w_a) in &dirs {
                            let w = (w_r * w_a) as f32 * w_snr * w_range;
                            let k = pack(key(inv_res, x_m + c * r), key(inv_res, y_m + s * r));
                            // Neighbouring samples mostly fall in the same cell: merge runs here, the
                            // sort below removes the rest.
                            match arc.last_mut() {
                                Some(last) if last.0 == k => last.1 = last.1.max(w),
                                _ => arc.push((k, w)),
                            }
                        }
                    }
                    arc.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)));
                    arc.dedup_by_key(|c| c.0);
                    if model.attribution_exponent > 0.0 {
                        // Which cell of the patch reflected? Weight each by how occupied the map already
                        // believes it is (unknown = 0.5), relative to the most occupied one: hits
                        // concentrate on known obstacles and stay off known free space.
                        let p_of = |k: i64| {
                            self.logodds_at_key(k as i32, (k >> 32) as i32)
                                .map_or(0.5, probability) as f32
                        };
                        let p_max = arc.iter().map(|c| p_of(c.0)).fold(0.0f32, f32::max);
                        if p_max > 0.0 {
                            let e = model.attribution_exponent;
                            for c in arc.iter_mut() {
                                let q = p_of(c.0) / p_max;
                                c.1 *= if e == 2.0 { q * q } else { q.powf(e) };
                            }
                        }
                    }
                    scan_cells.extend_from_slice(&arc);
                }
            }
            if clear_len > 0.0 {
                rays.push(ClearRay {
                    cos,
                    sin,
                    length_m: clear_len,
                    weight: w_snr,
                });
            }
        }

        // Hits: each cell once, with the largest weight any detection of this scan gave it.
        scan_cells.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)));
        scan_cells.dedup_by_key(|c| c.0);
        for &(k, w) in &scan_cells {
            if w < model.min_weight {
                continue;
            }
            let c = self.cell_mut(k as i32, (k >> 32) as i32);
            c.stamp = tag;
            let v = c.lo + hit_lo * w;
            c.lo = v.clamp(p.clamp_min, p.clamp_max);
            stats.occupied_updates += 1;
        }

        // Conservative clearing along the central rays.
        let (ox, oy) = (x_m as f32, y_m as f32);
        for ray in &rays {
            let (ex, ey) = (
                (x_m + ray.cos * ray.length_m) as f32,
                (y_m + ray.sin * ray.length_m) as f32,
            );
            let Some(mut dda) = Dda::new(ox, oy, ex, ey, res, inv_res) else {
                continue;
            };
            let inc = miss_lo * ray.weight;
            loop {
                let c = self.cell_mut(dda.cx, dda.cy);
                if c.stamp != tag {
                    if c.stamp != 0 && c.lo >= conf_lo {
                        break; // never clear through a confidently occupied cell
                    }
                    c.stamp = tag;
                    let v = c.lo + inc;
                    c.lo = v.clamp(p.clamp_min, p.clamp_max);
                    stats.free_updates += 1;
                }
                if dda.advance().is_none() {
                    break;
                }
            }
        }
        stats
    }

    /// Clears the known cells within `model.mover_clear_radius_m` of each *moving* detection (`movers`,
    /// sensor frame, seen from `sensor_pose`): a cell where a target is moving now is not a wall, so the
    /// cells a person filled while standing still, or while crossing the beam with a static target's
    /// Doppler, go when they walk on. Each cell is updated once per call, by `logodds(mover_clear_prob)`,
    /// down to the clamp; unknown cells stay unknown (a mover says nothing of the space around it) and
    /// nothing is marked occupied. A mover behind a confidently occupied cell on its ray (as for hits:
    /// nearer than `range - ghost_margin_m`) is a multipath ghost and clears nothing (`ghosts`). Movers are
    /// held to the hit bounds: not finite (`points_rejected`),
    /// nearer than `min_range_m` or weaker than `snr_min_db` (`weak`), farther than `max_range_m` or than
    /// the range where the lateral spread exceeds `hit_max_lateral_m` (`points_beyond_range`), they are
    /// skipped. A zero radius does nothing; an invalid model or a non-finite pose does nothing and says so
    /// (`origin_rejected`). Pure: the same grid and inputs give the same cells.
    pub fn clear_around_movers(
        &mut self,
        sensor_pose: Pose2,
        movers: &[RadarHit],
        model: &RadarModelConfig,
    ) -> InsertStats {
        let mut stats = InsertStats::default();
        let Pose2 { x_m, y_m, yaw_rad } = sensor_pose;
        if model.mover_clear_radius_m <= 0.0 || movers.is_empty() {
            return stats;
        }
        if let Some(rejected) = refused(sensor_pose, model, movers.len()) {
            return rejected;
        }
        let tag = self.next_stamp();
        let res = self.resolution_m();
        let p = self.params();
        let inc = logodds(model.mover_clear_prob);
        let ghost_lo = logodds(model.ghost_block_prob.unwrap_or(model.confident_prob));
        let radius = f64::from(model.mover_clear_radius_m);
        let max_hit_range = f64::from(model.max_range_m)
            .min(f64::from(model.hit_max_lateral_m) / f64::from(model.beam_sigma_rad()).tan());
        // Map-frame positions of the usable movers; one clears only with another within a person's size
        // (a walking person gives several detections a frame; a stray multipath echo with a wrong Doppler
        // is alone).
        let mut pts: Vec<(f64, f64)> = Vec::with_capacity(movers.len());
        for m in movers {
            let (r, az) = (f64::from(m.range_m), f64::from(m.azimuth_rad));
            if !(r.is_finite() && az.is_finite() && m.snr_db.is_finite()) {
                stats.points_rejected += 1;
                continue;
            }
            if r < f64::from(model.min_range_m) || m.snr_db < model.snr_min_db {
                stats.weak += 1;
                continue;
            }
            if r > max_hit_range {
                stats.points_beyond_range += 1;
                continue;
            }
            let (px, py) = (x_m + r * (yaw_rad + az).cos(), y_m + r * (yaw_rad + az).sin());
            if !(coord_ok(px as f32) && coord_ok(py as f32)) {
                stats.points_rejected += 1;
                continue;
            }
            // A mover seen through a known wall is the mirror image of one in front of it: it clears
            // nothing (it would clear the wall it seems to stand behind).
            if self
                .first_confident((x_m, y_m), (px, py), ghost_lo, f64::from(model.min_range_m))
                .is_some_and(|d| d < r - f64::from(model.ghost_margin_m))
            {
                stats.ghosts += 1;
                continue;
            }
            pts.push((px, py));
        }
        for (i, &(px, py)) in pts.iter().enumerate() {
            let company = pts
                .iter()
                .enumerate()
                .any(|(j, &(qx, qy))| j != i && (qx - px).hypot(qy - py) <= MOVER_COMPANY_M);
            if !company {
                continue;
            }
            stats.points_used += 1;
            for (cx, cy) in disc_cells(res, 1.0 / res, px, py, radius) {
                // Known cells only (and no tile is created for an unknown one).
                if self.logodds_at_key(cx, cy).is_none() {
                    continue;
                }
                let c = self.cell_mut(cx, cy);
                if c.stamp == tag {
                    continue;
                }
                c.stamp = tag;
                c.lo = (c.lo + inc).clamp(p.clamp_min, p.clamp_max);
                stats.free_updates += 1;
            }
        }
        stats
    }
}

/// The range of the target whose second-trip echo `(range, az, snr)` is, when the scan holds one
/// (`RadarModelConfig::second_trip_drop_db`).
fn second_trip_parent(
    hits: &[RadarHit],
    range: f64,
    az: f64,
    snr: f32,
    model: &RadarModelConfig,
    az_half: f64,
) -> Option<f64> {
    let drop = model.second_trip_drop_db?;
    let tol = 3.0 * f64::from(model.range_sigma_m);
    hits.iter()
        .filter(|p| {
            let (r, a) = (f64::from(p.range_m), f64::from(p.azimuth_rad));
            r >= f64::from(model.min_range_m)
                && (range - 2.0 * r).abs() <= tol
                && (a - az).abs() <= az_half
                && p.snr_db >= snr + drop
        })
        .map(|p| f64::from(p.range_m))
        .reduce(f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CellState, GridConfig};

    fn grid() -> OccupancyGrid {
        OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap()
    }

    const P0: Pose2 = Pose2 {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };

    fn hit(range_m: f32, azimuth_rad: f32) -> RadarHit {
        RadarHit {
            range_m,
            azimuth_rad,
            snr_db: 30.0,
        }
    }

    #[test]
    fn hit_is_spread_across_azimuth_and_clears_short_of_it() {
        let mut g = grid();
        // the full beam's uncertainty (the default trusts the azimuth estimate 0.3 of it)
        let m = RadarModelConfig {
            azimuth_accuracy_ratio: 1.0,
            ..RadarModelConfig::default()
        };
        let s = g.insert_radar_scan(P0, &[hit(2.0, 0.0)], &m);
        assert_eq!(s.points_used, 1);
        assert!(g.is_occupied(2.0, 0.0));
        // spread sideways: about +-2 sigma (0.215 rad) at 2 m is +-0.43 m; 0.2 m off the ray still occupied
        assert!(g.is_occupied(2.0, 0.2));
        assert!(g.is_occupied(2.0, -0.2));
        // centre weight is larger than off-centre
        assert!(g.logodds_at(2.0, 0.0).unwrap() > g.logodds_at(2.0, 0.3).unwrap());
        // cleared along the ray, but not up to the hit
        assert!(g.is_free(1.0, 0.0));
        assert!(!g.is_free(1.9, 0.0));
        // nothing behind
        assert_eq!(g.state_at(2.5, 0.0), CellState::Unknown);
    }

    #[test]
    fn movers_clear_what_a_standing_target_left_but_a_lone_echo_or_one_behind_a_wall_does_not() {
        let m = RadarModelConfig::default();
        // A target standing 2 m ahead for 20 frames: its cells clamp occupied.
        let standing = || {
            let mut g = grid();
            for _ in 0..20 {
                g.insert_radar_scan(P0, &[hit(2.0, 0.0)], &m);
            }
            assert!(g.is_occupied(2.0, 0.0));
            g
        };
        // It walks off: two detections of it (10 cm apart) at the same spot for 8 frames clear it.
        let mut g = standing();
        for _ in 0..8 {
            let s = g.clear_around_movers(P0, &[hit(2.0, 0.0), hit(2.1, 0.0)], &m);
            assert_eq!(s.points_used, 2);
            assert_eq!(s.occupied_updates, 0);
        }
        assert!(!g.is_occupied(2.0, 0.0), "{:?}", g.logodds_at(2.0, 0.0));
        // Unknown cells within the radius stay unknown: a mover says nothing of the space beside it.
        assert_eq!(standing().logodds_at(2.0, 0.15), None);
        assert_eq!(g.logodds_at(2.0, 0.15), None);

        // A lone moving echo clears nothing.
        let mut g = standing();
        let before = g.logodds_at(2.0, 0.0);
        for _ in 0..8 {
            assert_eq!(g.clear_around_movers(P0, &[hit(2.0, 0.0)], &m).free_updates, 0);
        }
        assert_eq!(g.logodds_at(2.0, 0.0), before);

        // A pair of movers 1 m behind a known wall (the wall's mirror image of someone in front) clears
        // nothing either, and the wall stays.
        let mut g = standing();
        let s = g.clear_around_movers(P0, &[hit(3.0, 0.0), hit(3.1, 0.0)], &m);
        assert_eq!((s.ghosts, s.free_updates), (2, 0));

        // Off: radius 0.
        let mut g = standing();
        let off = RadarModelConfig {
            mover_clear_radius_m: 0.0,
            ..m.clone()
        };
        assert_eq!(
            g.clear_around_movers(P0, &[hit(2.0, 0.0), hit(2.1, 0.0)], &off),
            InsertStats::default()
        );
        assert_eq!(g.logodds_at(2.0, 0.0), before);
    }

    #[test]
    fn azimuth_is_counter_clockwise_and_yaw_rotates() {
        let mut g = grid();
        let m = RadarModelConfig::default();
        g.insert_radar_scan(P0, &[hit(2.0, std::f32::consts::FRAC_PI_2)], &m);
        assert!(g.is_occupied(0.0, 2.0), "positive azimuth = left = +y at yaw 0");
        let mut g = grid();
        let pose = Pose2 {
            x_m: 1.0,
            y_m: 1.0,
            yaw_rad: std::f64::consts::PI,
        };
        g.insert_radar_scan(pose, &[hit(2.0, 0.0)], &m);
        assert!(g.is_occupied(-1.0, 1.0));
    }

    #[test]
    fn snr_weights_and_gates() {
        let m = RadarModelConfig::default();
        let mut strong = grid();
        strong.insert_radar_scan(P0, &[hit(2.0, 0.0)], &m);
        let mut weak = grid();
        weak.insert_radar_scan(
            P0,
            &[RadarHit {
                range_m: 2.0,
                azimuth_rad: 0.0,
                snr_db: 13.0,
            }],
            &m,
        );
        let (a, b) = (
            strong.logodds_at(2.0, 0.0).unwrap(),
            weak.logodds_at(2.0, 0.0).unwrap(),
        );
        assert!(a > b && b > 0.0, "{a} {b}");
        let mut none = grid();
        let s = none.insert_radar_scan(
            P0,
            &[RadarHit {
                range_m: 2.0,
                azimuth_rad: 0.0,
                snr_db: 3.0,
            }],
            &m,
        );
        assert_eq!(s.weak, 1);
        assert_eq!(none.known_cell_count(), 0);
    }

    /// A wall at x = 2 seen many times; then a detection "through" it at 4 m is a ghost and the wall is not
    /// cleared by it.
    /// The end of a corridor: wall A at x = 3 m, side wall B at y = -2 m. The corner's second bounce
    /// (radar -> A -> B -> back) shows B's point (2.8, -2) at its mirror across A, (3.2, -2): 0.24 m
    /// behind A along the ray (the confident-cell rule is put out of reach with a 2 m margin, so only the
    /// mirror test can see it). A point as far behind A whose mirror position is empty is kept (a return
    /// through a thin wall). A point at twice the range of the plate C is its second-trip echo.
    #[test]
    fn a_corner_image_behind_the_end_wall_is_a_mirror_ghost() {
        let walls = |g: &mut OccupancyGrid, m: &RadarModelConfig| {
            let mut pts: Vec<(f32, f32)> = (-40..=20).map(|i| (3.0, i as f32 * 0.05)).collect();
            pts.extend((30..=59).map(|i| (i as f32 * 0.05, -2.0)));
            // a small plate C at x = 1.4 m
            pts.extend((12..=20).map(|i| (1.4, i as f32 * 0.05)));
            let hits: Vec<RadarHit> = pts.iter().map(|(x, y)| hit(x.hypot(*y), y.atan2(*x))).collect();
            for _ in 0..10 {
                g.insert_radar_scan(P0, &hits, m);
            }
        };
        let on = RadarModelConfig {
            mirror_depth_m: 0.5,
            ghost_margin_m: 2.0,
            ..RadarModelConfig::default()
        };
        let polar = |x: f32, y: f32| hit(x.hypot(y), y.atan2(x));
        let mut g = grid();
        walls(&mut g, &on);
        let s = g.insert_radar_scan(P0, &[polar(3.2, -2.0)], &on);
        assert_eq!((s.ghosts, s.mirror_images), (1, 1), "{s:?}");
        let s = g.insert_radar_scan(P0, &[polar(3.2, 0.5)], &on);
        assert_eq!(s.ghosts, 0, "nothing at its mirror position: {s:?}");
        // off: the image is mapped
        let off = RadarModelConfig {
            mirror_depth_m: 0.0,
            ghost_margin_m: 2.0,
            ..RadarModelConfig::default()
        };
        let mut g = grid();
        walls(&mut g, &off);
        let s = g.insert_radar_scan(P0, &[polar(3.2, -2.0)], &off);
        assert_eq!((s.ghosts, s.mirror_images), (0, 0), "{s:?}");
        // a second-trip echo of C at twice its range
        let s = g.insert_radar_scan(P0, &[polar(2.8, 1.6)], &on);
        assert_eq!((s.ghosts, s.mirror_images), (1, 1), "{s:?}");
        // the walls' own detections are never mirror images of themselves
        let mut g = grid();
        walls(&mut g, &on);
        let s = g.insert_radar_scan(P0, &[polar(3.0, 0.3), polar(3.04, -0.2), polar(2.2, -2.0)], &on);
        assert_eq!(s.ghosts, 0, "{s:?}");
    }

    #[test]
    fn ghost_behind_confident_wall_is_rejected_and_wall_not_cleared() {
        let mut g = grid();
        let m = RadarModelConfig::default();
        for _ in 0..10 {
            let hits: Vec<RadarHit> = (-5..=5)
                .map(|i| {
                    let az = i as f32 * 0.05;
                    hit(2.0 / az.cos(), az)
                })
                .collect();
            g.insert_radar_scan(P0, &hits, &m);
        }
        assert!(g.is_occupied(2.0, 0.0));
        let before = g.logodds_at(2.0, 0.0).unwrap();
        let s = g.insert_radar_scan(P0, &[hit(4.0, 0.0)], &m);
        assert_eq!(s.ghosts, 1);
        assert_eq!(g.state_at(4.0, 0.0), CellState::Unknown, "ghost marks nothing");
        assert_eq!(g.logodds_at(2.0, 0.0).unwrap(), before, "wall not cleared");
        assert_eq!(
            g.state_at(3.0, 0.0),
            CellState::Unknown,
            "no free space behind the wall"
        );
    }

    #[test]
    fn a_strong_detection_shadows_its_beam_within_the_scan() {
        let strong = RadarHit {
            snr_db: 45.0,
            ..hit(1.0, 0.0)
        };
        // Behind it on its azimuth (a mirror image), and behind it but 0.2 rad aside (another wall).
        let scan = [strong, hit(2.0, 0.01), hit(2.0, 0.2)];
        let m = RadarModelConfig {
            shadow_snr_db: Some(38.0),
            ..RadarModelConfig::default()
        };
        let mut g = grid();
        let s = g.insert_radar_scan(P0, &scan, &m);
        assert_eq!(s.ghosts, 1);
        assert!(g.is_occupied(1.0, 0.0));
        assert_eq!(
            g.state_at(2.0, 0.02),
            CellState::Unknown,
            "the shadowed hit marks nothing"
        );
        let aside = (2.0 * 0.2f64.cos(), 2.0 * 0.2f64.sin());
        assert!(g.is_occupied(aside.0, aside.1), "outside the shadow");
        // Off, or with a weaker first detection, the hit behind is mapped.
        for (model, first) in [
            (
                RadarModelConfig {
                    shadow_snr_db: None,
                    // (2.0 m is twice 1.0 m: the same-scan second-trip test would take it)
                    second_trip_drop_db: None,
                    ..m.clone()
                },
                strong,
            ),
            (m.clone(), hit(1.0, 0.0)),
        ] {
            let mut g = grid();
            let s = g.insert_radar_scan(P0, &[first, hit(2.0, 0.01)], &model);
            assert_eq!(s.ghosts, 0);
            assert!(g.is_occupied(2.0, 0.02));
        }
        let bad = RadarModelConfig {
            shadow_snr_db: Some(f32::NAN),
            ..m
        };
        assert!(
            bad.validate()
                .is_err_and(|e| e.to_string().contains("shadow_snr_db"))
        );
    }

    #[test]
    fn a_weaker_detection_at_twice_a_targets_range_in_its_beam_is_its_second_trip() {
        let plate = RadarHit {
            snr_db: 40.0,
            ..hit(0.7, 0.0)
        };
        let echo = RadarHit {
            snr_db: 25.0,
            ..hit(1.4, 0.02)
        };
        // Too strong for an echo of the plate (within 6 dB), or at another range: real targets.
        let strong_behind = RadarHit {
            snr_db: 36.0,
            ..hit(1.4, 0.02)
        };
        let beyond = RadarHit {
            snr_db: 25.0,
            ..hit(1.8, 0.02)
        };
        let m = RadarModelConfig {
            shadow_snr_db: None,
            ..RadarModelConfig::default()
        };
        let mut g = grid();
        let s = g.insert_radar_scan(P0, &[plate, echo], &m);
        assert_eq!(s.ghosts, 1);
        assert!(g.is_occupied(0.7, 0.0));
        assert_eq!(
            g.state_at(1.4, 0.03),
            CellState::Unknown,
            "the echo marks nothing"
        );
        assert_eq!(
            g.state_at(1.1, 0.0),
            CellState::Unknown,
            "nor clears behind the plate"
        );
        for other in [strong_behind, beyond] {
            let mut g = grid();
            let s = g.insert_radar_scan(P0, &[plate, other], &m);
            assert_eq!(s.ghosts, 0, "{other:?}");
        }
        let off = RadarModelConfig {
            second_trip_drop_db: None,
            ..m.clone()
        };
        let mut g = grid();
        assert_eq!(g.insert_radar_scan(P0, &[plate, echo], &off).ghosts, 0);
        assert!(g.is_occupied(1.4, 0.03));
        let bad = RadarModelConfig {
            second_trip_drop_db: Some(f32::INFINITY),
            ..m
        };
        assert!(
            bad.validate()
                .is_err_and(|e| e.to_string().contains("second_trip_drop_db"))
        );
    }

    #[test]
    fn centroids_get_the_mapping_hits_and_the_grid_is_unchanged() {
        let m = RadarModelConfig::default();
        let (mut plain, mut with) = (grid(), grid());
        let mut c = HitCentroids::new(plain.resolution_m()).unwrap();
        let wall: Vec<RadarHit> = (-5..=5)
            .map(|i| {
                let az = i as f32 * 0.05;
                hit(2.0 / az.cos(), az)
            })
            .collect();
        for _ in 0..10 {
            plain.insert_radar_scan(P0, &wall, &m);
            with.insert_radar_scan_with_centroids(P0, &wall, &m, Some(&mut c));
        }
        assert!(plain.known_cells().eq(with.known_cells()), "the grid is the same");
        // The hit at boresight: its cell's centroid is where it fell.
        let inv = 1.0 / plain.resolution_m();
        let p = c.centroid(key(inv, 2.0), key(inv, 0.0)).unwrap();
        assert!((p.x_m - 2.0).abs() < 1e-4 && p.y_m.abs() < 1e-4, "{p:?}");
        assert!(p.weight > 0.0);
        let n = c.len();
        // A ghost behind the wall, a weak hit and one beyond the beam's lateral cap add nothing.
        with.insert_radar_scan_with_centroids(P0, &[hit(4.0, 0.0)], &m, Some(&mut c));
        let weak = RadarHit {
            snr_db: 1.0,
            ..hit(1.0, 0.5)
        };
        with.insert_radar_scan_with_centroids(P0, &[weak, hit(9.0, 1.2)], &m, Some(&mut c));
        assert_eq!(c.len(), n);
        assert!(c.centroid(key(inv, 4.0), key(inv, 0.0)).is_none());
    }

    /// A wall seen a few times (occupied, not yet confident) blocks a detection behind it only with a lower
    /// `ghost_block_prob`.
    #[test]
    fn ghost_block_prob_catches_ghosts_behind_a_weakly_known_wall() {
        let wall = |g: &mut OccupancyGrid, m: &RadarModelConfig| {
            for _ in 0..2 {
                g.insert_radar_scan(P0, &[hit(2.0, 0.0)], m);
            }
        };
        let default = RadarModelConfig::default();
        let lower = RadarModelConfig {
            ghost_block_prob: Some(0.6),
            ..RadarModelConfig::default()
        };
        let (mut a, mut b) = (grid(), grid());
        wall(&mut a, &default);
        wall(&mut b, &lower);
        let p = probability(a.logodds_at(2.0, 0.0).unwrap());
        assert!(p > 0.6 && p < default.confident_prob, "{p}");
        assert_eq!(a.insert_radar_scan(P0, &[hit(4.0, 0.0)], &default).ghosts, 0);
        assert_eq!(b.insert_radar_scan(P0, &[hit(4.0, 0.0)], &lower).ghosts, 1);
        assert_eq!(b.state_at(4.0, 0.0), CellState::Unknown);
    }

    /// A wall known confidently but not to the clamp blocks a detection just behind it (the far face of a
    /// desk, a wall behind a partition) only beyond `ghost_near_m`; a wall at the clamp blocks it anyway.
    #[test]
    fn a_detection_just_behind_a_wall_is_a_ghost_only_behind_a_sure_wall() {
        let near = RadarModelConfig {
            ghost_near_m: 0.75,
            ghost_near_block_prob: 0.97,
            ..RadarModelConfig::default()
        };
        let wall = |scans: usize| {
            let mut g = grid();
            for _ in 0..scans {
                g.insert_radar_scan(P0, &[hit(2.0, 0.0)], &near);
            }
            g
        };
        // Scans until the wall's cell is confident, and still below the near threshold.
        let scans = (1..20)
            .find(|&n| probability(wall(n).logodds_at(2.0, 0.0).unwrap()) >= near.confident_prob)
            .unwrap();
        let p = probability(wall(scans).logodds_at(2.0, 0.0).unwrap());
        assert!(p < near.ghost_near_block_prob, "{p} after {scans} scans");
        // 0.5 m behind: mapped; 1.5 m behind: a ghost.
        let mut g = wall(scans);
        assert_eq!(g.insert_radar_scan(P0, &[hit(2.5, 0.0)], &near).ghosts, 0);
        assert!(g.is_occupied(2.5, 0.0));
        let mut g = wall(scans);
        assert_eq!(g.insert_radar_scan(P0, &[hit(3.5, 0.0)], &near).ghosts, 1);
        assert_eq!(g.state_at(3.5, 0.0), CellState::Unknown);
        // Off (0 m), every confident cell blocks.
        let off = RadarModelConfig {
            ghost_near_m: 0.0,
            ..near.clone()
        };
        let mut g = wall(scans);
        assert_eq!(g.insert_radar_scan(P0, &[hit(2.5, 0.0)], &off).ghosts, 1);
        // A wall hit to the clamp blocks even just behind it.
        let mut g = wall(30);
        assert!(probability(g.logodds_at(2.0, 0.0).unwrap()) >= near.ghost_near_block_prob);
        assert_eq!(g.insert_radar_scan(P0, &[hit(2.5, 0.0)], &near).ghosts, 1);
        for (bad, key) in [
            (
                RadarModelConfig {
                    ghost_near_m: -1.0,
                    ..near.clone()
                },
                "ghost_near_m",
            ),
            (
                RadarModelConfig {
                    ghost_near_block_prob: 1.0,
                    ..near.clone()
                },
                "ghost_near_block_prob",
            ),
        ] {
            assert!(
                bad.validate().is_err_and(|e| e.to_string().contains(key)),
                "{key}"
            );
        }
    }

    /// Beyond `hit_range_ref_m` a hit weighs `ref / range`: its peak log-odds gain is scaled, a near one's not.
    #[test]
    fn hit_range_ref_scales_far_hits() {
        let scaled = RadarModelConfig {
            hit_range_ref_m: 1.5,
            ..RadarModelConfig::default()
        };
        let peak = |m: &RadarModelConfig, r: f32| {
            let mut g = grid();
            g.insert_radar_scan(P0, &[hit(r, 0.0)], m);
            g.logodds_at(f64::from(r), 0.0).unwrap()
        };
        let d = RadarModelConfig::default();
        assert_eq!(peak(&scaled, 1.0), peak(&d, 1.0));
        let ratio = peak(&scaled, 3.0) / peak(&d, 3.0);
        assert!((ratio - 0.5).abs() < 0.05, "{ratio}");
    }

    #[test]
    fn clearing_is_bounded_by_angular_uncertainty() {
        let mut g = grid();
        let m = RadarModelConfig::default();
        // The cap follows the beam, not the (sharper) accuracy of one detection's azimuth.
        let cap = f64::from(m.clear_max_lateral_m) / f64::from(m.beam_sigma_rad()).tan();
        assert!(cap < 6.0, "{cap}");
        let s = g.insert_radar_scan(P0, &[hit(9.0, 0.0)], &m);
        assert!(g.is_free(cap - 0.3, 0.0));
        assert_eq!(g.state_at(cap + 0.3, 0.0), CellState::Unknown);
        // too far to localise laterally within hit_max_lateral_m: clearing only
        assert_eq!(s.points_beyond_range, 1);
        assert_eq!(g.occupied_cell_count(), 0);
        let s = g.insert_radar_scan(P0, &[hit(4.0, 0.0)], &m);
        assert_eq!(s.points_beyond_range, 0);
        assert!(g.is_occupied(4.0, 0.0));
    }

    #[test]
    fn beyond_max_range_marks_nothing() {
        let mut g = grid();
        let m = RadarModelConfig {
            max_range_m: 3.0,
            ..RadarModelConfig::default()
        };
        let s = g.insert_radar_scan(P0, &[hit(5.0, 0.0)], &m);
        assert_eq!(s.points_beyond_range, 1);
        assert_eq!(s.occupied_updates, 0);
        assert!(g.is_free(1.0, 0.0));
        assert_eq!(g.occupied_cell_count(), 0);
    }

    #[test]
    fn bad_input_is_rejected() {
        let mut g = grid();
        let m = RadarModelConfig::default();
        let s = g.insert_radar_scan(
            P0,
            &[hit(f32::NAN, 0.0), hit(1.0, f32::INFINITY), hit(1e9, 0.0)],
            &m,
        );
        assert_eq!(s.points_rejected, 3);
        let s = g.insert_radar_scan(Pose2 { x_m: f64::NAN, ..P0 }, &[hit(1.0, 0.0)], &m);
        assert!(s.origin_rejected);
        let bad = RadarModelConfig {
            azimuth_resolution_rad: -1.0,
            ..RadarModelConfig::default()
        };
        assert!(g.insert_radar_scan(P0, &[hit(1.0, 0.0)], &bad).origin_rejected);
        assert_eq!(g.known_cell_count(), 0);
    }
}
