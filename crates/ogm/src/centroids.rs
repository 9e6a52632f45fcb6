//! Where in its cell the detections fell: per-cell hit centroids, for sub-cell wall fits.
//!
//! A log-odds cell knows *that* it was hit, not *where*: every detection inside a 5 cm cell counts the
//! same. A radar's range is precise to a few centimetres, so the mean position of the detections that
//! fell in a cell is a better estimate of the surface than the cell's centre, and at 2 cm cells that is the
//! difference between a wall on the right row and one a cell beside it. [`HitCentroids`] keeps, per cell
//! of the grid's indexing, the weighted sum of the hit positions (relative to the cell's corner, so f32
//! keeps micrometres anywhere in the map) and hands [`crate::extract_walls_with`] the centroids of the cells
//! of an exported [`OccupancyArray`].
//!
//! Which cells are occupied is still the grid's call (free space, ghost rejection, decay); the centroids
//! only say where inside those cells the surface is. Pure and deterministic: the same hits in the same
//! order give the same sums, bit for bit; memory is 20 bytes per cell that was ever hit, plus the map's
//! overhead.
//!
//! ```
//! use ogm::{HitCentroids, OccupancyArray};
//!
//! let mut c = HitCentroids::new(0.05).unwrap();
//! c.add(1.012, 0.530, 1.0);
//! c.add(1.018, 0.540, 1.0);
//! // An array whose cell (0, 0) is the grid cell with corner (1.0, 0.5).
//! let array = OccupancyArray { width: 1, height: 1, resolution_m: 0.05, origin_x_m: 1.0, origin_y_m: 0.5, data: vec![100] };
//! let cells = c.in_array(&array);
//! let (index, p) = cells[0];
//! assert_eq!(index, 0);
//! assert!((p.x_m - 1.015).abs() < 1e-6 && (p.y_m - 0.535).abs() < 1e-6 && p.weight == 2.0);
//! ```

use std::collections::HashMap;
use std::hash::BuildHasherDefault;

use crate::config::{MAX_RESOLUTION_M, MIN_RESOLUTION_M};
use crate::dda::key;
use crate::export::OccupancyArray;
use crate::grid::{FxHasher, MAX_ABS_COORD_M};

/// Why a [`HitCentroids`] could not be built.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CentroidsError {
    /// The cell size is outside the grid's range.
    #[error("resolution_m must be within {MIN_RESOLUTION_M}..={MAX_RESOLUTION_M} m, got {0}")]
    Resolution(f64),
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Moments {
    weight: f32,
    /// Σ weight · (x − cell corner), m
    sx: f32,
    /// Σ weight · (y − cell corner), m
    sy: f32,
}

/// The hits that fell in one cell: their weighted mean position and total weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellCentroid {
    /// weighted mean position, map frame, m (inside the cell)
    pub x_m: f64,
    /// see `x_m`
    pub y_m: f64,
    /// sum of the hits' weights
    pub weight: f32,
}

/// Per-cell weighted sums of hit positions (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct HitCentroids {
    res: f64,
    inv_res: f64,
    cells: HashMap<u64, Moments, BuildHasherDefault<FxHasher>>,
}

fn pack(kx: i32, ky: i32) -> u64 {
    (u64::from(kx as u32) << 32) | u64::from(ky as u32)
}

impl HitCentroids {
    /// Centroids on cells of `resolution_m` (the grid's, so the keys agree with its exports).
    pub fn new(resolution_m: f64) -> Result<Self, CentroidsError> {
        if !(MIN_RESOLUTION_M..=MAX_RESOLUTION_M).contains(&resolution_m) {
            return Err(CentroidsError::Resolution(resolution_m));
        }
        Ok(Self {
            res: resolution_m,
            inv_res: 1.0 / resolution_m,
            cells: HashMap::default(),
        })
    }

    /// The cell size, m.
    pub fn resolution_m(&self) -> f64 {
        self.res
    }

    /// Cells that were hit.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True when nothing was added.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Adds a hit at map-frame `(x_m, y_m)` with `weight` (> 0). Non-finite or out-of-range positions and
    /// weights that are not positive are ignored.
    pub fn add(&mut self, x_m: f64, y_m: f64, weight: f32) {
        if !(x_m.is_finite() && y_m.is_finite() && weight.is_finite() && weight > 0.0) {
            return;
        }
        if x_m.abs() > f64::from(MAX_ABS_COORD_M) || y_m.abs() > f64::from(MAX_ABS_COORD_M) {
            return;
        }
        let (kx, ky) = (key(self.inv_res, x_m), key(self.inv_res, y_m));
        let (dx, dy) = (x_m - f64::from(kx) * self.res, y_m - f64::from(ky) * self.res);
        let m = self.cells.entry(pack(kx, ky)).or_default();
        m.weight += weight;
        m.sx += weight * dx as f32;
        m.sy += weight * dy as f32;
    }

    /// The centroid of the hits in the cell with keys `(kx, ky)`.
    pub fn centroid(&self, kx: i32, ky: i32) -> Option<CellCentroid> {
        let m = self.cells.get(&pack(kx, ky))?;
        if m.weight <= 0.0 {
            return None;
        }
        // Clamped into the cell: rounding must not move a centroid to a neighbour.
        let inside = |s: f32| (f64::from(s / m.weight)).clamp(0.0, self.res * (1.0 - 1e-6));
        Some(CellCentroid {
            x_m: f64::from(kx) * self.res + inside(m.sx),
            y_m: f64::from(ky) * self.res + inside(m.sy),
            weight: m.weight,
        })
    }

    /// The cells of `array` that were hit, as `(index into array.data, centroid)` in index order; empty when
    /// the array's cells are not this grid's (another resolution, or an origin off the cell lattice). Sparse:
    /// the work and memory follow the cells that were hit, not the array's size.
    pub fn in_array(&self, array: &OccupancyArray) -> Vec<(usize, CellCentroid)> {
        let (w, h) = (i64::from(array.width), i64::from(array.height));
        if (array.resolution_m - self.res).abs() > 1e-9 * self.res {
            return Vec::new();
        }
        let (ox, oy) = (array.origin_x_m * self.inv_res, array.origin_y_m * self.inv_res);
        if (ox - ox.round()).abs() > 1e-6 || (oy - oy.round()).abs() > 1e-6 {
            return Vec::new();
        }
        let (kx0, ky0) = (ox.round() as i64, oy.round() as i64);
        let mut out: Vec<(usize, CellCentroid)> = self
            .cells
            .keys()
            .filter_map(|&k| {
                let (kx, ky) = ((k >> 32) as u32 as i32, k as u32 as i32);
                let (x, y) = (i64::from(kx) - kx0, i64::from(ky) - ky0);
                if !(0..w).contains(&x) || !(0..h).contains(&y) {
                    return None;
                }
                Some(((y * w + x) as usize, self.centroid(kx, ky)?))
            })
            .collect();
        out.sort_unstable_by_key(|(i, _)| *i);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroid_is_the_weighted_mean_and_stays_in_its_cell() {
        let mut c = HitCentroids::new(0.02).unwrap();
        c.add(-0.031, 0.005, 1.0);
        c.add(-0.025, 0.015, 3.0);
        let (kx, ky) = (key(50.0, -0.031), key(50.0, 0.005));
        assert_eq!((kx, ky), (-2, 0));
        let p = c.centroid(kx, ky).unwrap();
        assert!((p.x_m - (-0.031 - 0.075) / 4.0).abs() < 1e-6, "{p:?}");
        assert!((p.y_m - (0.005 + 0.045) / 4.0).abs() < 1e-6, "{p:?}");
        assert!(p.x_m >= -0.04 && p.x_m < -0.02);
        assert_eq!(p.weight, 4.0);
        assert_eq!(c.centroid(0, 0), None);
    }

    #[test]
    fn bad_input_is_ignored() {
        let mut c = HitCentroids::new(0.05).unwrap();
        c.add(f64::NAN, 0.0, 1.0);
        c.add(0.0, f64::INFINITY, 1.0);
        c.add(1e9, 0.0, 1.0);
        c.add(0.0, 0.0, 0.0);
        c.add(0.0, 0.0, -1.0);
        c.add(0.0, 0.0, f32::NAN);
        assert!(c.is_empty());
        assert!(HitCentroids::new(0.0).is_err());
        assert!(HitCentroids::new(f64::NAN).is_err());
    }

    #[test]
    fn arrays_on_another_lattice_get_no_centroids() {
        let mut c = HitCentroids::new(0.05).unwrap();
        c.add(0.01, 0.01, 1.0);
        c.add(-0.04, 0.06, 2.0);
        // Outside the array below: ignored.
        c.add(5.0, 5.0, 1.0);
        let on = OccupancyArray {
            width: 2,
            height: 2,
            resolution_m: 0.05,
            origin_x_m: -0.05,
            origin_y_m: 0.0,
            data: vec![0, 100, 0, 0],
        };
        let got = c.in_array(&on);
        assert_eq!(got.iter().map(|(i, _)| *i).collect::<Vec<_>>(), vec![1, 2]);
        assert!((got[0].1.x_m - 0.01).abs() < 1e-6 && got[0].1.weight == 1.0);
        assert!((got[1].1.y_m - 0.06).abs() < 1e-6 && got[1].1.weight == 2.0);
        let shifted = OccupancyArray {
            origin_x_m: -0.045,
            ..on.clone()
        };
        assert!(c.in_array(&shifted).is_empty());
        let finer = OccupancyArray {
            resolution_m: 0.02,
            ..on
        };
        assert!(c.in_array(&finer).is_empty());
    }
}
