//! The sparse tiled log-odds grid and its OctoMap-compatible insertion.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::config::{ConfigError, GridConfig, logodds};
use crate::dda::{Dda, Runs, key};

/// Tiles are `TILE_SIZE x TILE_SIZE` cells (64 x 64: 1.28 m at 2 cm, 3.2 m at 5 cm).
pub(crate) const TILE_BITS: u32 = 6;
pub(crate) const TILE_SIZE: i32 = 1 << TILE_BITS;
/// Cells along one side of a tile (the unit of [`OccupancyGrid::tile_logodds`]).
pub const TILE_SIDE_CELLS: i32 = TILE_SIZE;
pub(crate) const TILE_MASK: i32 = TILE_SIZE - 1;
pub(crate) const TILE_CELLS: usize = 1 << (2 * TILE_BITS);
const NO_TILE: u32 = u32::MAX;
/// Stamp of a cell observed in an earlier scan (after a stamp wrap-around reset).
const STAMP_OLD: u32 = 1;

/// Points and origins farther than this from the map origin (or not finite) are rejected, so a corrupt
/// coordinate cannot make a ray allocate unbounded memory. 10 km.
pub const MAX_ABS_COORD_M: f32 = 10_000.0;

/// One cell: log-odds and the number of the last scan that updated it (0 = never observed).
#[derive(Debug, Clone, Copy, Default)]
#[repr(C)]
pub(crate) struct Cell {
    pub lo: f32,
    pub stamp: u32,
}

impl Cell {
    /// One ray's clamped miss, once per scan: a cell not yet updated in scan `tag` gets
    /// `max(lo + miss, clamp_min)` and the stamp; returns 1 if it was fresh. A stale cell gets
    /// `max(lo + 0, clamp_min) == lo` (lo >= clamp_min always), so the update needs no branch that
    /// mispredicts where a ray leaves the cells earlier rays of the scan already updated. `miss_bits` comes
    /// in as bits so that LLVM keeps the select an integer `cmov` (an f32 select becomes a branch).
    #[inline(always)]
    pub(crate) fn apply_miss(&mut self, tag: u32, miss_bits: u32, clamp_min: f32) -> usize {
        let fresh = self.stamp != tag;
        let add = f32::from_bits(std::hint::select_unpredictable(fresh, miss_bits, 0));
        let v = self.lo + add;
        self.lo = if v < clamp_min { clamp_min } else { v };
        self.stamp = tag;
        usize::from(fresh)
    }
}

pub(crate) struct Tile {
    pub tx: i32,
    pub ty: i32,
    pub cells: Box<[Cell; TILE_CELLS]>,
    /// Indices of the +x, -x, +y, -y neighbour tiles, `NO_TILE` until first needed.
    pub links: [u32; 4],
}

/// A fixed (non-random) hasher: FxHash's multiply-rotate on the packed tile key, so iteration and
/// layout never depend on a random seed.
#[derive(Default, Clone, Copy)]
pub(crate) struct FxHasher(u64);

impl Hasher for FxHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

type TileIndex = HashMap<u64, u32, BuildHasherDefault<FxHasher>>;

#[inline(always)]
fn pack(tx: i32, ty: i32) -> u64 {
    (u64::from(tx as u32) << 32) | u64::from(ty as u32)
}

#[inline(always)]
pub(crate) fn local(kx: i32, ky: i32) -> usize {
    (((ky & TILE_MASK) << TILE_BITS) | (kx & TILE_MASK)) as usize
}

/// Log-odds constants derived from a [`GridConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogOddsParams {
    /// Increment of a hit.
    pub hit: f32,
    /// Increment of a miss (negative).
    pub miss: f32,
    /// Lower clamp.
    pub clamp_min: f32,
    /// Upper clamp.
    pub clamp_max: f32,
    /// Occupied iff log-odds >= this.
    pub occupied: f32,
}

/// Occupancy of one cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// Never observed.
    Unknown,
    /// Observed, log-odds below the occupancy threshold.
    Free,
    /// Observed, log-odds at or above the occupancy threshold.
    Occupied,
}

/// One observed cell, as yielded by [`OccupancyGrid::known_cells`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownCell {
    /// Cell index along x: the cell spans `[kx * res, (kx + 1) * res)`.
    pub kx: i32,
    /// Cell index along y.
    pub ky: i32,
    /// Log-odds of the cell.
    pub logodds: f32,
}

/// Inclusive cell-index bounds of the known cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellBounds {
    /// Smallest known kx.
    pub min_kx: i32,
    /// Smallest known ky.
    pub min_ky: i32,
    /// Largest known kx.
    pub max_kx: i32,
    /// Largest known ky.
    pub max_ky: i32,
}

impl CellBounds {
    /// Width in cells.
    pub fn width(&self) -> u32 {
        (i64::from(self.max_kx) - i64::from(self.min_kx) + 1) as u32
    }
    /// Height in cells.
    pub fn height(&self) -> u32 {
        (i64::from(self.max_ky) - i64::from(self.min_ky) + 1) as u32
    }
}

/// What one scan insertion did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InsertStats {
    /// Points (or detections) used.
    pub points_used: usize,
    /// Points rejected: not finite, or farther than [`MAX_ABS_COORD_M`] from the map origin.
    pub points_rejected: usize,
    /// Points beyond the max range (their truncated ray cleared, nothing marked occupied).
    pub points_beyond_range: usize,
    /// Radar detections dropped as multipath ghosts (behind a confidently occupied cell).
    pub ghosts: usize,
    /// Of `ghosts`, those found by the mirror-image test (`RadarModelConfig::mirror_depth_m`).
    pub mirror_images: usize,
    /// Radar detections dropped for low SNR or too short a range.
    pub weak: usize,
    /// Cells marked occupied (each at most once per scan).
    pub occupied_updates: usize,
    /// Cells marked free (each at most once per scan, never one marked occupied in the same scan).
    pub free_updates: usize,
    /// `true` if the sensor origin was rejected (not finite or too far), in which case nothing was inserted.
    pub origin_rejected: bool,
}

#[inline(always)]
pub(crate) fn coord_ok(v: f32) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS_COORD_M
}

/// A sparse, unbounded 2D log-odds occupancy grid.
///
/// Storage is 64 x 64-cell tiles created on first touch and indexed by a fixed-hasher hash map (plus
/// neighbour links so rays cross tile borders without hashing): memory follows the observed area, 8 bytes
/// per cell of a touched tile. Everything that reaches output iterates tiles in sorted (ty, tx) order.
pub struct OccupancyGrid {
    config: GridConfig,
    params: LogOddsParams,
    res: f64,
    inv_res: f64,
    pub(crate) tiles: Vec<Tile>,
    index: TileIndex,
    /// Stamp of the last scan; the next scan uses `stamp + 1`.
    stamp: u32,
    occ_scratch: Vec<(u32, u32)>,
}

impl std::fmt::Debug for OccupancyGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyGrid")
            .field("config", &self.config)
            .field("tiles", &self.tiles.len())
            .field("stamp", &self.stamp)
            .finish()
    }
}

impl OccupancyGrid {
    /// An empty grid; fails if the configuration is invalid (the error names the field).
    pub fn new(config: GridConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let params = LogOddsParams {
            hit: logodds(config.prob_hit),
            miss: logodds(config.prob_miss),
            clamp_min: logodds(config.clamp_min),
            clamp_max: logodds(config.clamp_max),
            occupied: logodds(config.occupied_thresh),
        };
        Ok(Self {
            res: config.resolution_m,
            inv_res: 1.0 / config.resolution_m,
            config,
            params,
            tiles: Vec::new(),
            index: TileIndex::default(),
            stamp: STAMP_OLD,
            occ_scratch: Vec::new(),
        })
    }

    /// The configuration this grid was built with.
    pub fn config(&self) -> &GridConfig {
        &self.config
    }

    /// The log-odds constants in use.
    pub fn params(&self) -> LogOddsParams {
        self.params
    }

    /// Cell edge length in metres.
    pub fn resolution_m(&self) -> f64 {
        self.res
    }

    /// Cell index of a coordinate (`floor(coord / res)`, OctoMap's `coordToKey` without the offset).
    pub fn key_of(&self, coord_m: f64) -> i32 {
        key(self.inv_res, coord_m)
    }

    /// Number of allocated tiles.
    pub fn tile_count(&self) -> usize {
        self.tiles.len()
    }

    /// Bytes held by the map: tiles, their cells and the tile index (the scan scratch is not counted).
    pub fn memory_bytes(&self) -> usize {
        self.tiles.capacity() * std::mem::size_of::<Tile>()
            + self.tiles.len() * std::mem::size_of::<[Cell; TILE_CELLS]>()
            + self.index.capacity() * (std::mem::size_of::<(u64, u32)>() + 1)
    }

    pub(crate) fn next_stamp(&mut self) -> u32 {
        if self.stamp >= u32::MAX - 1 {
            // Wrap-around after 4e9 scans: keep "known", forget "which scan".
            for t in &mut self.tiles {
                for c in t.cells.iter_mut() {
                    if c.stamp != 0 {
                        c.stamp = STAMP_OLD;
                    }
                }
            }
            self.stamp = STAMP_OLD;
        }
        self.stamp += 1;
        self.stamp
    }

    pub(crate) fn tile_lookup(&self, tx: i32, ty: i32) -> Option<u32> {
        self.index.get(&pack(tx, ty)).copied()
    }

    pub(crate) fn tile_or_create(&mut self, tx: i32, ty: i32) -> u32 {
        if let Some(i) = self.tile_lookup(tx, ty) {
            return i;
        }
        let i = self.tiles.len() as u32;
        self.tiles.push(Tile {
            tx,
            ty,
            cells: Box::new([Cell::default(); TILE_CELLS]),
            links: [NO_TILE; 4],
        });
        self.index.insert(pack(tx, ty), i);
        i
    }

    #[cold]
    fn link_slow(&mut self, ti: u32, dir: usize) -> u32 {
        let (tx, ty) = {
            let t = &self.tiles[ti as usize];
            (t.tx, t.ty)
        };
        let (nx, ny) = match dir {
            0 => (tx + 1, ty),
            1 => (tx - 1, ty),
            2 => (tx, ty + 1),
            _ => (tx, ty - 1),
        };
        let n = self.tile_or_create(nx, ny);
        self.tiles[ti as usize].links[dir] = n;
        self.tiles[n as usize].links[dir ^ 1] = ti;
        n
    }

    #[inline(always)]
    fn link(&mut self, ti: u32, dir: usize) -> u32 {
        let n = self.tiles[ti as usize].links[dir];
        if n != NO_TILE { n } else { self.link_slow(ti, dir) }
    }

    /// The cell at a key, creating its tile.
    #[inline]
    pub(crate) fn cell_mut(&mut self, kx: i32, ky: i32) -> &mut Cell {
        let ti = self.tile_or_create(kx >> TILE_BITS, ky >> TILE_BITS);
        &mut self.tiles[ti as usize].cells[local(kx, ky)]
    }

    /// The cell at a key, if its tile exists.
    #[inline]
    pub(crate) fn cell(&self, kx: i32, ky: i32) -> Option<&Cell> {
        let ti = self.tile_lookup(kx >> TILE_BITS, ky >> TILE_BITS)?;
        Some(&self.tiles[ti as usize].cells[local(kx, ky)])
    }

    /// Log-odds of the cell with index `(kx, ky)`, `None` if it was never observed.
    pub fn logodds_at_key(&self, kx: i32, ky: i32) -> Option<f32> {
        self.cell(kx, ky).filter(|c| c.stamp != 0).map(|c| c.lo)
    }

    /// Log-odds of the cell containing `(x_m, y_m)`, `None` if it was never observed.
    pub fn logodds_at(&self, x_m: f64, y_m: f64) -> Option<f32> {
        self.logodds_at_key(self.key_of(x_m), self.key_of(y_m))
    }

    /// Occupancy of the cell with index `(kx, ky)`.
    pub fn state_at_key(&self, kx: i32, ky: i32) -> CellState {
        match self.logodds_at_key(kx, ky) {
            None => CellState::Unknown,
            Some(l) if l >= self.params.occupied => CellState::Occupied,
            Some(_) => CellState::Free,
        }
    }

    /// Occupancy of the cell containing `(x_m, y_m)`.
    pub fn state_at(&self, x_m: f64, y_m: f64) -> CellState {
        self.state_at_key(self.key_of(x_m), self.key_of(y_m))
    }

    /// `true` if the cell containing the point is known and occupied.
    pub fn is_occupied(&self, x_m: f64, y_m: f64) -> bool {
        self.state_at(x_m, y_m) == CellState::Occupied
    }

    /// `true` if the cell containing the point is known and free.
    pub fn is_free(&self, x_m: f64, y_m: f64) -> bool {
        self.state_at(x_m, y_m) == CellState::Free
    }

    /// The allocated tiles' indices `(tx, ty)` (cell keys `tx * 64 ..`, `ty * 64 ..`), in (ty, tx) order. For
    /// map exchange by tiles (the fleet crate sends changed tiles).
    pub fn tile_keys(&self) -> Vec<(i32, i32)> {
        self.sorted_tiles()
            .into_iter()
            .map(|i| (self.tiles[i as usize].tx, self.tiles[i as usize].ty))
            .collect()
    }

    /// The log-odds of tile `(tx, ty)`'s cells, row-major (`ly * 64 + lx`, cell key `(tx * 64 + lx, ty * 64 +
    /// ly)`), `None` for a cell never observed; `None` if the tile was never allocated.
    pub fn tile_logodds(&self, tx: i32, ty: i32) -> Option<Vec<Option<f32>>> {
        let ti = self.tile_lookup(tx, ty)?;
        Some(
            self.tiles[ti as usize]
                .cells
                .iter()
                .map(|c| (c.stamp != 0).then_some(c.lo))
                .collect(),
        )
    }

    /// Sets the cell with index `(kx, ky)` to log-odds `lo` (clamped to the grid's clamping bounds) and marks it
    /// observed, creating its tile; `None` makes it unknown again. For maps assembled from other maps (fusion,
    /// received tiles), not for sensor updates. Non-finite values and keys beyond [`MAX_ABS_COORD_M`] are
    /// ignored (returns `false`).
    pub fn set_logodds_at_key(&mut self, kx: i32, ky: i32, lo: Option<f32>) -> bool {
        let lim = (f64::from(MAX_ABS_COORD_M) * self.inv_res) as i64;
        if i64::from(kx).abs() > lim || i64::from(ky).abs() > lim {
            return false;
        }
        match lo {
            Some(v) if v.is_finite() => {
                let v = v.clamp(self.params.clamp_min, self.params.clamp_max);
                let c = self.cell_mut(kx, ky);
                c.lo = v;
                c.stamp = STAMP_OLD;
                true
            }
            Some(_) => false,
            None => {
                if self.tile_lookup(kx >> TILE_BITS, ky >> TILE_BITS).is_some() {
                    let c = self.cell_mut(kx, ky);
                    *c = Cell::default();
                }
                true
            }
        }
    }

    /// Tile indices in (ty, tx) order.
    pub(crate) fn sorted_tiles(&self) -> Vec<u32> {
        let mut v: Vec<u32> = (0..self.tiles.len() as u32).collect();
        v.sort_unstable_by_key(|&i| {
            let t = &self.tiles[i as usize];
            (t.ty, t.tx)
        });
        v
    }

    /// Every observed cell, in a fixed order (tiles by (ty, tx), row-major inside a tile).
    pub fn known_cells(&self) -> impl Iterator<Item = KnownCell> + '_ {
        self.sorted_tiles().into_iter().flat_map(move |ti| {
            let t = &self.tiles[ti as usize];
            let (bx, by) = (t.tx << TILE_BITS, t.ty << TILE_BITS);
            t.cells
                .iter()
                .enumerate()
                .filter(|(_, c)| c.stamp != 0)
                .map(move |(i, c)| KnownCell {
                    kx: bx + (i as i32 & TILE_MASK),
                    ky: by + (i as i32 >> TILE_BITS),
                    logodds: c.lo,
                })
        })
    }

    /// Number of observed cells.
    pub fn known_cell_count(&self) -> usize {
        self.tiles
            .iter()
            .map(|t| t.cells.iter().filter(|c| c.stamp != 0).count())
            .sum()
    }

    /// Number of observed cells that are occupied.
    pub fn occupied_cell_count(&self) -> usize {
        let occ = self.params.occupied;
        self.tiles
            .iter()
            .map(|t| t.cells.iter().filter(|c| c.stamp != 0 && c.lo >= occ).count())
            .sum()
    }

    /// Sum of the log-odds of all observed cells (a checksum, compensated summation in a fixed order).
    pub fn logodds_sum(&self) -> f64 {
        let (mut sum, mut comp) = (0.0f64, 0.0f64);
        for ti in self.sorted_tiles() {
            for c in self.tiles[ti as usize].cells.iter().filter(|c| c.stamp != 0) {
                let v = f64::from(c.lo);
                let t = sum + v;
                comp += if sum.abs() >= v.abs() {
                    (sum - t) + v
                } else {
                    (v - t) + sum
                };
                sum = t;
            }
        }
        sum + comp
    }

    /// Cell-index bounds of what is known, `None` for an empty map.
    pub fn known_bounds(&self) -> Option<CellBounds> {
        let mut b: Option<CellBounds> = None;
        for t in &self.tiles {
            let (bx, by) = (t.tx << TILE_BITS, t.ty << TILE_BITS);
            if let Some(bb) = b {
                // Skip tiles entirely inside the current bounds.
                if bx >= bb.min_kx
                    && by >= bb.min_ky
                    && bx + TILE_MASK <= bb.max_kx
                    && by + TILE_MASK <= bb.max_ky
                {
                    continue;
                }
            }
            for (i, c) in t.cells.iter().enumerate() {
                if c.stamp == 0 {
                    continue;
                }
                let kx = bx + (i as i32 & TILE_MASK);
                let ky = by + (i as i32 >> TILE_BITS);
                b = Some(match b {
                    None => CellBounds {
                        min_kx: kx,
                        min_ky: ky,
                        max_kx: kx,
                        max_ky: ky,
                    },
                    Some(bb) => CellBounds {
                        min_kx: bb.min_kx.min(kx),
                        min_ky: bb.min_ky.min(ky),
                        max_kx: bb.max_kx.max(kx),
                        max_ky: bb.max_ky.max(ky),
                    },
                });
            }
        }
        b
    }

    /// Metric bounds of what is known: `(min_x_m, min_y_m, max_x_m, max_y_m)` of the cell edges.
    pub fn known_bounds_m(&self) -> Option<(f64, f64, f64, f64)> {
        self.known_bounds().map(|b| {
            (
                f64::from(b.min_kx) * self.res,
                f64::from(b.min_ky) * self.res,
                f64::from(b.max_kx + 1) * self.res,
                f64::from(b.max_ky + 1) * self.res,
            )
        })
    }

    /// [`Self::clear_ray`] with the number of cells to visit known in advance ([`Runs::visits`]): the loop
    /// keeps only the step-axis branch and a counter, without the per-step end-cell and length tests.
    /// Rays whose count cannot be had safely in closed form (a near tie) take `clear_ray`.
    #[inline(never)]
    pub(crate) fn clear_ray_counted(
        &mut self,
        dda: &Dda,
        origin_tile: u32,
        tag: u32,
        miss_bits: u32,
        clamp_min: f32,
    ) -> usize {
        let Some(runs) = Runs::new(dda) else {
            return self.clear_ray(dda, origin_tile, tag, f32::from_bits(miss_bits), clamp_min);
        };
        let Dda {
            cx,
            cy,
            stx,
            sty,
            mut tmx,
            mut tmy,
            tdx,
            tdy,
            ..
        } = *dda;
        let (mut lx, mut ly) = (cx & TILE_MASK, cy & TILE_MASK);
        let mut ti = origin_tile;
        let mut updated = 0usize;
        let mut left = runs.visits;
        let mut cells = &mut *self.tiles[ti as usize].cells;
        loop {
            updated += cells[((ly << TILE_BITS) | lx) as usize & (TILE_CELLS - 1)]
                .apply_miss(tag, miss_bits, clamp_min);
            left -= 1;
            if left == 0 {
                break;
            }
            if tmx < tmy {
                tmx += tdx;
                lx += stx;
                if lx as u32 >= TILE_SIZE as u32 {
                    lx &= TILE_MASK;
                    ti = self.link(ti, usize::from(stx < 0));
                    cells = &mut *self.tiles[ti as usize].cells;
                }
            } else {
                tmy += tdy;
                ly += sty;
                if ly as u32 >= TILE_SIZE as u32 {
                    ly &= TILE_MASK;
                    ti = self.link(ti, 2 + usize::from(sty < 0));
                    cells = &mut *self.tiles[ti as usize].cells;
                }
            }
        }
        updated
    }

    /// Walks one ray from the origin cell (in tile `origin_tile`), applying one clamped miss to every cell
    /// not yet updated in scan `tag` and stamping it; returns the number of cells updated. The exact walk
    /// with OctoMap's per-step end-cell and length tests, used for rays [`Self::clear_ray_counted`] cannot
    /// count in closed form: the step direction is a predicted branch (as in OctoMap), and tile borders
    /// are crossed through neighbour links.
    #[inline(never)]
    fn clear_ray(&mut self, dda: &Dda, origin_tile: u32, tag: u32, miss: f32, clamp_min: f32) -> usize {
        let Dda {
            cx,
            cy,
            stx,
            sty,
            mut tmx,
            mut tmy,
            tdx,
            tdy,
            kex,
            key_,
            length,
        } = *dda;
        // Steps left to the end cell along each axis; the end cell is reached when both are 0.
        let (mut rx, mut ry) = ((kex - cx) * stx, (key_ - cy) * sty);
        let (mut lx, mut ly) = (cx & TILE_MASK, cy & TILE_MASK);
        let mut ti = origin_tile;
        let mut updated = 0usize;
        let miss_bits = miss.to_bits();
        let mut cells = &mut *self.tiles[ti as usize].cells;
        loop {
            updated += cells[((ly << TILE_BITS) | lx) as usize & (TILE_CELLS - 1)]
                .apply_miss(tag, miss_bits, clamp_min);
            if tmx < tmy {
                tmx += tdx;
                rx -= 1;
                lx += stx;
                let dist = if tmy < tmx { tmy } else { tmx };
                if ((rx | ry) == 0) | (dist > length) {
                    break;
                }
                if lx as u32 >= TILE_SIZE as u32 {
                    lx &= TILE_MASK;
                    ti = self.link(ti, usize::from(stx < 0));
                    cells = &mut *self.tiles[ti as usize].cells;
                }
            } else {
                tmy += tdy;
                ry -= 1;
                ly += sty;
                let dist = if tmy < tmx { tmy } else { tmx };
                if ((rx | ry) == 0) | (dist > length) {
                    break;
                }
                if ly as u32 >= TILE_SIZE as u32 {
                    ly &= TILE_MASK;
                    ti = self.link(ti, 2 + usize::from(sty < 0));
                    cells = &mut *self.tiles[ti as usize].cells;
                }
            }
        }
        updated
    }

    /// Inserts one scan with OctoMap's `insertPointCloud(cloud, origin, maxrange)` semantics
    /// (lazy_eval = false, discretize = false), in 2D:
    ///
    /// * every point within `max_range_m` marks its end cell occupied and the cells on its ray free;
    /// * a point beyond `max_range_m` clears its ray truncated at `max_range_m` (the truncated end cell
    ///   excluded) and marks nothing occupied;
    /// * rays are cast with the Amanatides-Woo DDA of `computeRayKeys`: origin cell included (free), end cell
    ///   excluded;
    /// * each cell is updated at most once per scan, and occupied wins over free.
    ///
    /// `origin_xy` and `points_xy` are in the map frame (metres, f32 like `octomap::point3d`); z is dropped
    /// by the caller (the map is the z = 0 layer of OctoMap's tree). `max_range_m`: `None` (or a negative or
    /// NaN value, as in OctoMap) means unlimited. Points that are not finite or lie farther than
    /// [`MAX_ABS_COORD_M`] are skipped and counted.
    pub fn insert_scan_octomap(
        &mut self,
        origin_xy: [f32; 2],
        points_xy: &[[f32; 2]],
        max_range_m: Option<f64>,
    ) -> InsertStats {
        let maxrange = max_range_m.filter(|m| *m >= 0.0);
        let Some(mut scan) = self.scan_begin(origin_xy, points_xy, maxrange) else {
            return rejected_origin(points_xy.len());
        };
        scan.free_updates += self.clear_rays(&scan, origin_xy, points_xy, maxrange, 0);
        self.scan_finish(scan)
    }

    /// Step 1 of an OctoMap-model scan: a new stamp, the occupied end cells (within max range) stamped and
    /// queued, and the origin tile. `None` (nothing done) if the origin is rejected.
    pub(crate) fn scan_begin(
        &mut self,
        origin_xy: [f32; 2],
        points_xy: &[[f32; 2]],
        maxrange: Option<f64>,
    ) -> Option<ScanState> {
        let [ox, oy] = origin_xy;
        if !(coord_ok(ox) && coord_ok(oy)) {
            return None;
        }
        let mut stats = InsertStats::default();
        let tag = self.next_stamp();
        let inv_res = self.inv_res;
        let mut occ = std::mem::take(&mut self.occ_scratch);
        occ.clear();
        for &[px, py] in points_xy {
            if !(coord_ok(px) && coord_ok(py)) {
                stats.points_rejected += 1;
                continue;
            }
            stats.points_used += 1;
            let (dx, dy) = (px - ox, py - oy);
            let len = f64::from(dx * dx + dy * dy).sqrt();
            if let Some(m) = maxrange
                && len > m
            {
                stats.points_beyond_range += 1;
                continue;
            }
            let (kx, ky) = (key(inv_res, f64::from(px)), key(inv_res, f64::from(py)));
            let ti = self.tile_or_create(kx >> TILE_BITS, ky >> TILE_BITS);
            let li = local(kx, ky);
            let c = &mut self.tiles[ti as usize].cells[li];
            if c.stamp != tag {
                c.stamp = tag;
                occ.push((ti, li as u32));
            }
        }
        let (kox, koy) = (key(inv_res, f64::from(ox)), key(inv_res, f64::from(oy)));
        let origin_tile = self.tile_or_create(kox >> TILE_BITS, koy >> TILE_BITS);
        Some(ScanState {
            stats,
            tag,
            origin_tile,
            occ,
            free_updates: 0,
        })
    }

    /// Step 2: the free cells along every ray the walker thread does not take (`worker_share` in 1/64, see
    /// [`worker_takes`]; 0 = all rays), skipping cells already updated in this scan. Returns the number of
    /// cells updated.
    pub(crate) fn clear_rays(
        &mut self,
        scan: &ScanState,
        origin_xy: [f32; 2],
        points_xy: &[[f32; 2]],
        maxrange: Option<f64>,
        worker_share: u32,
    ) -> usize {
        let [ox, oy] = origin_xy;
        let (res, inv_res) = (self.res, self.inv_res);
        let LogOddsParams { miss, clamp_min, .. } = self.params;
        let miss_bits = miss.to_bits();
        let mut free_updates = 0usize;
        for (i, &p) in points_xy.iter().enumerate() {
            if worker_takes(i, worker_share) {
                continue;
            }
            let Some([ex, ey]) = ray_end(origin_xy, p, maxrange) else {
                continue;
            };
            let Some(dda) = Dda::new(ox, oy, ex, ey, res, inv_res) else {
                continue;
            };
            free_updates += self.clear_ray_counted(&dda, scan.origin_tile, scan.tag, miss_bits, clamp_min);
        }
        free_updates
    }

    /// Step 3: the occupied updates; returns the scan's statistics.
    pub(crate) fn scan_finish(&mut self, scan: ScanState) -> InsertStats {
        let ScanState {
            mut stats,
            occ,
            free_updates,
            ..
        } = scan;
        let LogOddsParams { hit, clamp_max, .. } = self.params;
        for &(ti, li) in &occ {
            let c = &mut self.tiles[ti as usize].cells[li as usize & (TILE_CELLS - 1)];
            let v = c.lo + hit;
            c.lo = if v > clamp_max { clamp_max } else { v };
        }
        stats.occupied_updates = occ.len();
        stats.free_updates = free_updates;
        self.occ_scratch = occ;
        stats
    }

    /// Applies a walker thread's cell stream (see `crate::batch`) to scan `scan`: one clamped miss to
    /// every cell not yet updated in this scan. Returns the number of cells updated.
    pub(crate) fn apply_stream(&mut self, scan: &ScanState, stream: &[u16]) -> usize {
        let LogOddsParams { miss, clamp_min, .. } = self.params;
        self.apply_stream_bits(scan.origin_tile, scan.tag, stream, miss.to_bits(), clamp_min)
    }

    /// [`Self::apply_stream`]'s loop. `miss_bits` comes in as bits, in a function of its own, so that
    /// LLVM keeps the "fresh cell" select as an integer `cmov` (an f32 select becomes a branch, which
    /// mispredicts where a ray leaves the cells earlier rays already updated).
    #[inline(never)]
    fn apply_stream_bits(
        &mut self,
        origin_tile: u32,
        tag: u32,
        stream: &[u16],
        miss_bits: u32,
        clamp_min: f32,
    ) -> usize {
        let mut ti = origin_tile;
        let mut updated = 0usize;
        let mut rest = stream;
        while let [head, count, tail @ ..] = rest {
            ti = if *head == STREAM_RAY {
                origin_tile
            } else {
                self.link(ti, usize::from(head & 3))
            };
            let (seg, after) = tail.split_at(usize::from(*count).min(tail.len()));
            rest = after;
            let cells = &mut *self.tiles[ti as usize].cells;
            for &e in seg {
                updated += cells[usize::from(e) & (TILE_CELLS - 1)].apply_miss(tag, miss_bits, clamp_min);
            }
        }
        updated
    }
}

/// A walker's stream is a list of segments, each the cells of one ray in one tile: a header (this bit
/// set: [`STREAM_RAY`], a new ray from the origin cell's tile, or `STREAM_MARK | dir`, the ray crosses
/// into the neighbour tile `dir`: 0 = +x, 1 = -x, 2 = +y, 3 = -y), the number of cells, and the cells as
/// tile-local indices `(ly << 6) | lx`. So the applying loop has no marker test per cell.
pub(crate) const STREAM_MARK: u16 = 0x8000;
/// A new ray (see [`STREAM_MARK`]).
pub(crate) const STREAM_RAY: u16 = STREAM_MARK | 0x4000;

/// One OctoMap-model scan in progress (between [`OccupancyGrid::scan_begin`] and `scan_finish`).
pub(crate) struct ScanState {
    stats: InsertStats,
    tag: u32,
    origin_tile: u32,
    occ: Vec<(u32, u32)>,
    pub free_updates: usize,
}

/// The statistics of a scan whose origin was rejected.
pub(crate) fn rejected_origin(points: usize) -> InsertStats {
    InsertStats {
        origin_rejected: true,
        points_rejected: points,
        ..InsertStats::default()
    }
}

/// Whether ray `i` of a scan goes to the walker thread when it takes `share` / 64 of the rays (spread
/// evenly: ray i is the walker's iff `floor((i + 1) share / 64) > floor(i share / 64)`).
#[inline(always)]
pub(crate) fn worker_takes(i: usize, share: u32) -> bool {
    let (i, s) = (i as u64, u64::from(share));
    ((i + 1) * s) >> 6 > (i * s) >> 6
}

/// The end of the ray to point `p` from `origin` (both checked by the caller's `coord_ok` for the origin):
/// `None` for a rejected point; a point beyond `maxrange` gives its ray truncated at `maxrange`, computed
/// as OctoMap does (f32 direction, f32 scale).
#[inline(always)]
pub(crate) fn ray_end(origin: [f32; 2], p: [f32; 2], maxrange: Option<f64>) -> Option<[f32; 2]> {
    let [ox, oy] = origin;
    let [px, py] = p;
    if !(coord_ok(px) && coord_ok(py)) {
        return None;
    }
    let (dx, dy) = (px - ox, py - oy);
    let len0 = f64::from(dx * dx + dy * dy).sqrt();
    if let Some(m) = maxrange
        && len0 > m
    {
        let inv = len0 as f32;
        let (ux, uy) = (dx / inv, dy / inv);
        return Some([ox + ux * (m as f32), oy + uy * (m as f32)]);
    }
    Some([px, py])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(res: f64) -> OccupancyGrid {
        OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap()
    }

    #[test]
    fn one_ray_marks_free_then_occupied() {
        let mut g = grid(0.05);
        let s = g.insert_scan_octomap([0.01, 0.01], &[[0.26, 0.01]], None);
        assert_eq!(s.occupied_updates, 1);
        assert_eq!(s.free_updates, 5);
        for kx in 0..5 {
            assert_eq!(g.state_at_key(kx, 0), CellState::Free, "cell {kx}");
            assert_eq!(g.logodds_at_key(kx, 0), Some(logodds(0.4)));
        }
        assert_eq!(g.state_at_key(5, 0), CellState::Occupied);
        assert_eq!(g.logodds_at_key(5, 0), Some(logodds(0.7)));
        assert_eq!(g.state_at_key(6, 0), CellState::Unknown);
        assert_eq!(g.known_cell_count(), 6);
        assert_eq!(
            g.known_bounds(),
            Some(CellBounds {
                min_kx: 0,
                min_ky: 0,
                max_kx: 5,
                max_ky: 0
            })
        );
    }

    #[test]
    fn clamping_holds_at_both_ends() {
        let mut g = grid(0.05);
        let p = g.params();
        for _ in 0..50 {
            g.insert_scan_octomap([0.01, 0.01], &[[0.26, 0.01]], None);
        }
        assert_eq!(g.logodds_at_key(5, 0), Some(p.clamp_max));
        assert_eq!(g.logodds_at_key(2, 0), Some(p.clamp_min));
        // 9 misses bring a clamped-occupied cell below 0 (mapping.md 1.1): it needs exactly that many.
        for i in 0..9 {
            assert_eq!(g.state_at_key(5, 0), CellState::Occupied, "after {i} misses");
            g.insert_scan_octomap([0.01, 0.01], &[[0.51, 0.01]], None);
        }
        assert_eq!(g.state_at_key(5, 0), CellState::Free);
    }

    #[test]
    fn occupied_wins_and_one_update_per_scan() {
        let mut g = grid(0.05);
        // Two rays: the first ends in cell (3,0); the second passes through it. Within the scan the cell
        // gets exactly one hit and no miss; cells crossed by both rays get one miss.
        let s = g.insert_scan_octomap([0.01, 0.01], &[[0.16, 0.01], [0.31, 0.01]], None);
        assert_eq!(s.occupied_updates, 2);
        assert_eq!(g.logodds_at_key(3, 0), Some(logodds(0.7)));
        assert_eq!(g.logodds_at_key(1, 0), Some(logodds(0.4)));
        assert_eq!(g.logodds_at_key(4, 0), Some(logodds(0.4)));
        assert_eq!(g.logodds_at_key(6, 0), Some(logodds(0.7)));
        // Duplicate points hit once.
        let mut g = grid(0.05);
        g.insert_scan_octomap([0.01, 0.01], &[[0.16, 0.01], [0.17, 0.02], [0.16, 0.01]], None);
        assert_eq!(g.logodds_at_key(3, 0), Some(logodds(0.7)));
    }

    #[test]
    fn beyond_max_range_clears_truncated_ray_only() {
        let mut g = grid(0.05);
        let s = g.insert_scan_octomap([0.01, 0.01], &[[1.01, 0.01]], Some(0.5));
        assert_eq!(s.points_beyond_range, 1);
        assert_eq!(s.occupied_updates, 0);
        // truncated end at x = 0.51 -> cell 10, excluded; cells 0..=9 free
        for kx in 0..10 {
            assert_eq!(g.state_at_key(kx, 0), CellState::Free);
        }
        assert_eq!(g.state_at_key(10, 0), CellState::Unknown);
        assert_eq!(g.state_at_key(20, 0), CellState::Unknown);
        // exactly at max range counts as within
        let mut g = grid(0.05);
        let s = g.insert_scan_octomap([0.0, 0.0], &[[0.5, 0.0]], Some(0.5));
        assert_eq!(s.occupied_updates, 1);
        // negative max range = unlimited
        let mut g = grid(0.05);
        let s = g.insert_scan_octomap([0.01, 0.01], &[[1.01, 0.01]], Some(-1.0));
        assert_eq!(s.occupied_updates, 1);
    }

    #[test]
    fn rays_cross_tiles_in_every_direction() {
        let mut g = grid(0.02);
        let pts: Vec<[f32; 2]> = (0..64)
            .map(|i| {
                let a = i as f32 * std::f32::consts::TAU / 64.0;
                [5.0 * a.cos(), 5.0 * a.sin()]
            })
            .collect();
        g.insert_scan_octomap([0.003, -0.007], &pts, None);
        for p in &pts {
            assert!(g.is_occupied(f64::from(p[0]), f64::from(p[1])));
            let mid = (f64::from(p[0] + 0.003) * 0.5, f64::from(p[1] - 0.007) * 0.5);
            assert!(g.is_free(mid.0, mid.1));
        }
        assert!(g.tile_count() > 20);
    }

    #[test]
    fn bad_points_are_rejected_not_inserted() {
        let mut g = grid(0.05);
        let s = g.insert_scan_octomap(
            [0.0, 0.0],
            &[[f32::NAN, 1.0], [1e9, 0.0], [f32::INFINITY, 0.0]],
            None,
        );
        assert_eq!(s.points_rejected, 3);
        assert_eq!(g.known_cell_count(), 0);
        let s = g.insert_scan_octomap([f32::NAN, 0.0], &[[1.0, 1.0]], None);
        assert!(s.origin_rejected);
        assert_eq!(g.known_cell_count(), 0);
    }

    #[test]
    fn known_cells_iterate_in_fixed_order() {
        let mut g = grid(0.05);
        g.insert_scan_octomap([0.0, 0.0], &[[-4.0, 3.0], [4.0, -3.0], [0.3, 7.0]], None);
        let a: Vec<_> = g.known_cells().collect();
        assert_eq!(a.len(), g.known_cell_count());
        let mut h = grid(0.05);
        h.insert_scan_octomap([0.0, 0.0], &[[0.3, 7.0], [4.0, -3.0], [-4.0, 3.0]], None);
        let b: Vec<_> = h.known_cells().collect();
        assert_eq!(a, b, "same cells in the same order whatever the insertion order");
        let sum: f64 = a.iter().map(|c| f64::from(c.logodds)).sum();
        assert!((sum - g.logodds_sum()).abs() < 1e-9);
    }
}
