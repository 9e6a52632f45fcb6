//! The robot's own footprint: where its body has been, no static obstacle stands.
//!
//! A low-mounted radar sees the floor ahead of it (0.2–1.5 m) as weak static clutter that passes the
//! ego-velocity test, and a 2-TX configuration reports no elevation to reject it by. Seen once, the clutter
//! is a speck; a robot that drives the same line twice (out and back, a loop, a patrol) maps it twice along
//! the same line, and the wall fit draws it as a wall down the middle of the corridor. The robot drove
//! there, so nothing stands there: [`SweptArea`] remembers the cells within `radius_m` of every pose the
//! robot passed, [`OccupancyGrid::clear_footprint`] marks them free, and the mapper drops detections that
//! fall in them ([`SweptArea::contains`]).
//!
//! ```
//! use ogm::{GridConfig, OccupancyGrid, SweptArea};
//!
//! let mut swept = SweptArea::new(0.05);
//! swept.sweep(1.0, 0.0, 0.1);
//! assert!(swept.contains(1.05, 0.0));
//! assert!(!swept.contains(1.3, 0.0));
//! let mut grid = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
//! grid.clear_footprint(1.0, 0.0, 0.1);
//! assert!(grid.is_free(1.0, 0.0));
//! ```

use std::collections::BTreeMap;

use crate::dda::key;
use crate::grid::{InsertStats, OccupancyGrid, coord_ok};

/// Tiles of 32 x 32 cells, one bit a cell.
const TILE_BITS: i32 = 5;
const TILE_MASK: i32 = (1 << TILE_BITS) - 1;

/// The cells the robot's body has covered, at one cell size: a sparse bitset (128 bytes a tile of
/// 32 x 32 cells, created on first touch), so a long run costs little (a 0.2 m wide swath over 500 m is
/// a few hundred kilobytes at 2 cm).
///
/// Where the robot drove, nothing stands. A low radar sees the floor ahead as weak static clutter (no
/// elevation with 2 TX to reject it by); a robot that drives the same line twice maps it twice along
/// that line, and a wall fit draws a wall down the corridor. So a mapper drops detections that fall in
/// swept cells ([`SweptArea::contains`]) and marks the footprint free
/// ([`OccupancyGrid::clear_footprint`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SweptArea {
    res: f64,
    inv_res: f64,
    tiles: BTreeMap<(i32, i32), [u32; 32]>,
    cells: usize,
}

impl SweptArea {
    /// An empty area with cells of `resolution_m` (the grid's).
    pub fn new(resolution_m: f64) -> Self {
        let res = if resolution_m.is_finite() && resolution_m > 0.0 {
            resolution_m
        } else {
            1.0
        };
        SweptArea {
            res,
            inv_res: 1.0 / res,
            tiles: BTreeMap::new(),
            cells: 0,
        }
    }

    /// Adds the cells whose centres lie within `radius_m` of `(x_m, y_m)`; returns how many were new. A
    /// position that is not finite, too far from the origin, or a radius that is not positive adds nothing.
    pub fn sweep(&mut self, x_m: f64, y_m: f64, radius_m: f64) -> usize {
        let mut added = 0;
        for (kx, ky) in disc_cells(self.res, self.inv_res, x_m, y_m, radius_m) {
            let bits = self
                .tiles
                .entry((kx >> TILE_BITS, ky >> TILE_BITS))
                .or_insert([0; 32]);
            let (row, bit) = ((ky & TILE_MASK) as usize, 1u32 << (kx & TILE_MASK));
            if let Some(r) = bits.get_mut(row)
                && *r & bit == 0
            {
                *r |= bit;
                added += 1;
            }
        }
        self.cells += added;
        added
    }

    /// Whether the cell holding `(x_m, y_m)` was swept.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        if !(coord_ok(x_m as f32) && coord_ok(y_m as f32)) {
            return false;
        }
        let (kx, ky) = (key(self.inv_res, x_m), key(self.inv_res, y_m));
        self.tiles
            .get(&(kx >> TILE_BITS, ky >> TILE_BITS))
            .and_then(|bits| bits.get((ky & TILE_MASK) as usize))
            .is_some_and(|r| r & (1u32 << (kx & TILE_MASK)) != 0)
    }

    /// Number of swept cells.
    pub fn len(&self) -> usize {
        self.cells
    }

    /// Whether nothing was swept yet.
    pub fn is_empty(&self) -> bool {
        self.cells == 0
    }

    /// Heap bytes held (the tiles).
    pub fn memory_bytes(&self) -> usize {
        self.tiles.len() * (std::mem::size_of::<[u32; 32]>() + 2 * std::mem::size_of::<(i32, i32)>())
    }
}

/// The cells (keys) whose centres lie within `radius_m` of `(x_m, y_m)`, rows from the bottom; nothing for
/// a position that is not finite or too far out, or a radius that is not positive (at most 10 m).
pub(crate) fn disc_cells(
    res: f64,
    inv_res: f64,
    x_m: f64,
    y_m: f64,
    radius_m: f64,
) -> impl Iterator<Item = (i32, i32)> {
    let ok = coord_ok(x_m as f32) && coord_ok(y_m as f32) && radius_m.is_finite() && radius_m > 0.0;
    let radius_m = if ok { radius_m.min(10.0) } else { 0.0 };
    let (kx, ky) = if ok {
        (key(inv_res, x_m), key(inv_res, y_m))
    } else {
        (0, 0)
    };
    let reach = if ok {
        (radius_m * inv_res).ceil() as i32
    } else {
        -1
    };
    (-reach..=reach).flat_map(move |dy| {
        (-reach..=reach).filter_map(move |dx| {
            let (cx, cy) = (kx + dx, ky + dy);
            let d = ((f64::from(cx) + 0.5) * res - x_m).hypot((f64::from(cy) + 0.5) * res - y_m);
            (d <= radius_m).then_some((cx, cy))
        })
    })
}

impl OccupancyGrid {
    /// Marks the cells whose centres lie within `radius_m` of `(x_m, y_m)` free, at the lower clamp: the
    /// robot's body is there (see [`SweptArea`]). Returns the cells set in
    /// `free_updates`; an invalid position or radius changes nothing.
    pub fn clear_footprint(&mut self, x_m: f64, y_m: f64, radius_m: f64) -> InsertStats {
        let mut stats = InsertStats::default();
        let res = self.resolution_m();
        let clamp_min = self.params().clamp_min;
        let tag = self.next_stamp();
        for (cx, cy) in disc_cells(res, 1.0 / res, x_m, y_m, radius_m) {
            let c = self.cell_mut(cx, cy);
            // A stamp makes the cell known (0 is never a scan's).
            c.stamp = tag;
            if c.lo != clamp_min {
                c.lo = clamp_min;
                stats.free_updates += 1;
            }
        }
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CellState, GridConfig};

    #[test]
    fn a_disc_is_swept_once_and_found_again() {
        let mut s = SweptArea::new(0.05);
        let n = s.sweep(0.0, 0.0, 0.1);
        // cells whose centres lie within 0.1 m of the origin: the four around it and their ring
        assert!((8..=16).contains(&n), "{n}");
        assert_eq!(s.sweep(0.0, 0.0, 0.1), 0, "nothing new the second time");
        assert_eq!(s.len(), n);
        assert!(s.contains(0.02, -0.02) && s.contains(-0.07, 0.02));
        assert!(!s.contains(0.2, 0.0) && !s.contains(0.0, -0.2));
        // across tile borders (32 cells = 1.6 m) and at negative keys
        s.sweep(-1.6, 1.6, 0.1);
        assert!(s.contains(-1.58, 1.62) && s.contains(-1.62, 1.58));
        // nothing for a bad position or radius
        assert_eq!(s.sweep(f64::NAN, 0.0, 0.1), 0);
        assert_eq!(s.sweep(0.0, 1e9, 0.1), 0);
        assert_eq!(s.sweep(5.0, 5.0, 0.0), 0);
        assert_eq!(s.sweep(5.0, 5.0, f64::INFINITY), 0);
        assert!(!s.contains(f64::NAN, 0.0));
    }

    #[test]
    fn the_footprint_is_free_in_the_grid() {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        let pose = crate::Pose2 {
            x_m: -1.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let model = crate::RadarModelConfig::default();
        for _ in 0..5 {
            g.insert_radar_scan(
                pose,
                &[crate::RadarHit {
                    range_m: 1.0,
                    azimuth_rad: 0.0,
                    snr_db: 30.0,
                }],
                &model,
            );
        }
        assert!(g.is_occupied(0.0, 0.0));
        // the known cells outside the disc, before
        let outside = |g: &OccupancyGrid| -> Vec<(i32, i32, f32)> {
            g.known_cells()
                .filter(|c| !(-1..=0).contains(&c.kx) || !(-1..=0).contains(&c.ky))
                .map(|c| (c.kx, c.ky, c.logodds))
                .collect()
        };
        let aside = outside(&g);
        assert!(aside.len() > 10, "{aside:?}");
        // the four cells whose centres lie within 5 cm of the origin
        let s = g.clear_footprint(0.0, 0.0, 0.05);
        assert_eq!(s.free_updates, 4, "{s:?}");
        assert_eq!(g.state_at(0.0, 0.0), CellState::Free);
        assert_eq!(g.logodds_at(0.0, 0.0), Some(g.params().clamp_min));
        // outside the disc the hit's spread stays as it was
        assert_eq!(outside(&g), aside);
        assert_eq!(
            g.clear_footprint(0.0, 0.0, 0.05).free_updates,
            0,
            "already at the clamp"
        );
        assert_eq!(g.clear_footprint(f64::NAN, 0.0, 0.1).free_updates, 0);
    }
}
