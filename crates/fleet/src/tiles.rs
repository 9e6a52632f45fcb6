//! Map tiles with sequence numbers: what a robot sends (the tiles that changed since its last update) and
//! how the base station rebuilds the robot's map from them.
//!
//! A tile is the grid's own unit ([`ogm::TILE_SIDE_CELLS`]² cells, 64 x 64): its cells' log-odds, quantised
//! to 1/1000 (i16, so ±32; the grid clamps to about −2 .. +3.5), and which cells were ever observed. Every
//! tile in an update is the tile's whole current state, so applying a newer tile over an older one is always
//! right, and a lost update only leaves the tiles it carried stale until they change again or a snapshot
//! arrives. Updates carry consecutive sequence numbers: the receiver sees a gap and asks for a snapshot
//! (every tile, stamped with the sequence number of the newest update it includes).

use std::collections::BTreeMap;

use ogm::{GridConfig, OccupancyGrid, TILE_SIDE_CELLS};

/// Cells in a tile.
pub const TILE_CELLS: usize = (TILE_SIDE_CELLS * TILE_SIDE_CELLS) as usize;
/// Log-odds quantum on the wire.
pub const LOGODDS_QUANTUM: f32 = 1e-3;

/// One tile's state: `values[i]` for cell `i` (row-major, `ly * 64 + lx`), `None` never observed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TileData {
    /// tile index along x (cell keys `tx * 64 .. tx * 64 + 63`)
    pub tx: i32,
    /// tile index along y
    pub ty: i32,
    /// quantised log-odds (units of [`LOGODDS_QUANTUM`]) of each cell, `None` unknown
    pub values: Vec<Option<i16>>,
}

impl TileData {
    /// The tile `(tx, ty)` of `grid`, quantised; `None` if it has no observed cell.
    pub fn from_grid(grid: &OccupancyGrid, tx: i32, ty: i32) -> Option<TileData> {
        let cells = grid.tile_logodds(tx, ty)?;
        if cells.iter().all(Option::is_none) {
            return None;
        }
        Some(TileData {
            tx,
            ty,
            values: cells.iter().map(|c| c.map(quantise)).collect(),
        })
    }

    /// Observed cells in the tile.
    pub fn known_cells(&self) -> usize {
        self.values.iter().filter(|v| v.is_some()).count()
    }
}

/// Log-odds to the wire's i16 (saturating).
pub fn quantise(lo: f32) -> i16 {
    (lo / LOGODDS_QUANTUM)
        .round()
        .clamp(f32::from(i16::MIN), f32::from(i16::MAX)) as i16
}

/// The wire's i16 back to log-odds.
pub fn dequantise(q: i16) -> f32 {
    f32::from(q) * LOGODDS_QUANTUM
}

/// A map update: changed tiles (or, for a snapshot, all tiles) with a sequence number.
#[derive(Debug, Clone, PartialEq)]
pub struct MapUpdate {
    /// the sequence number: updates count 1, 2, 3 ...; a snapshot has that of the newest update it includes
    pub seq: u64,
    /// every tile of the map (a snapshot) rather than the changed ones
    pub full: bool,
    /// cell size, m
    pub resolution_m: f64,
    /// the tiles, in (ty, tx) order
    pub tiles: Vec<TileData>,
}

/// The robot's side: remembers the tiles as last sent, and turns the grid into updates of what changed.
#[derive(Debug, Clone, Default)]
pub struct TileTracker {
    sent: BTreeMap<(i32, i32), TileData>,
    seq: u64,
}

impl TileTracker {
    /// A tracker that has sent nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// The sequence number of the newest update made.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Tiles sent so far.
    pub fn tile_count(&self) -> usize {
        self.sent.len()
    }

    /// The tiles of `grid` that differ from what was last sent, as the next update (sequence number + 1);
    /// `None` when nothing changed (no sequence number is used).
    pub fn update(&mut self, grid: &OccupancyGrid) -> Option<MapUpdate> {
        let mut tiles = Vec::new();
        for (tx, ty) in grid.tile_keys() {
            let Some(t) = TileData::from_grid(grid, tx, ty) else {
                continue;
            };
            if self.sent.get(&(tx, ty)) != Some(&t) {
                self.sent.insert((tx, ty), t.clone());
                tiles.push(t);
            }
        }
        if tiles.is_empty() {
            return None;
        }
        self.seq += 1;
        Some(MapUpdate {
            seq: self.seq,
            full: false,
            resolution_m: grid.resolution_m(),
            tiles,
        })
    }

    /// Everything sent so far as one snapshot, stamped with the newest update's sequence number.
    pub fn snapshot(&self, resolution_m: f64) -> MapUpdate {
        MapUpdate {
            seq: self.seq,
            full: true,
            resolution_m,
            tiles: self.sent.values().cloned().collect(),
        }
    }
}

/// What [`RemoteMap::apply`] did with an update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    /// the next update in sequence (or a snapshot newer than the map)
    InOrder,
    /// applied, but updates between the last one and this were lost: ask for a snapshot
    AfterGap {
        /// updates missed
        missed: u64,
    },
    /// an update or snapshot not newer than the map: ignored
    Stale,
}

/// The base station's copy of one robot's map, in the robot's own frame, rebuilt from its updates.
#[derive(Debug)]
pub struct RemoteMap {
    grid: OccupancyGrid,
    seq: u64,
    gap: bool,
    version: u64,
}

impl RemoteMap {
    /// An empty map with this grid configuration (resolution and clamps must match the robots').
    pub fn new(config: GridConfig) -> Result<Self, ogm::ConfigError> {
        Ok(Self {
            grid: OccupancyGrid::new(config)?,
            seq: 0,
            gap: false,
            version: 0,
        })
    }

    /// The map so far.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }

    /// The sequence number of the newest update applied.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Bumped whenever a tile changes.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Updates were lost since the last snapshot: the map may lack tiles.
    pub fn needs_snapshot(&self) -> bool {
        self.gap
    }

    /// Applies an update or a snapshot (a snapshot replaces the whole map).
    pub fn apply(&mut self, u: &MapUpdate) -> Applied {
        if u.full {
            if u.seq < self.seq || (u.seq == self.seq && !self.gap && self.seq > 0) {
                return Applied::Stale;
            }
            let config = self.grid.config().clone();
            // The configuration was valid when this map was made.
            if let Ok(g) = OccupancyGrid::new(config) {
                self.grid = g;
            }
            self.write_tiles(&u.tiles);
            self.seq = u.seq;
            self.gap = false;
            return Applied::InOrder;
        }
        if u.seq <= self.seq {
            return Applied::Stale;
        }
        let missed = u.seq - self.seq - 1;
        self.write_tiles(&u.tiles);
        self.seq = u.seq;
        if missed > 0 {
            self.gap = true;
            Applied::AfterGap { missed }
        } else {
            Applied::InOrder
        }
    }

    fn write_tiles(&mut self, tiles: &[TileData]) {
        for t in tiles {
            let (bx, by) = (t.tx * TILE_SIDE_CELLS, t.ty * TILE_SIDE_CELLS);
            for (i, v) in t.values.iter().enumerate() {
                let (lx, ly) = (i as i32 % TILE_SIDE_CELLS, i as i32 / TILE_SIDE_CELLS);
                self.grid.set_logodds_at_key(bx + lx, by + ly, v.map(dequantise));
            }
        }
        self.version += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_with_wall(y_m: f64) -> OccupancyGrid {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        let pts: Vec<[f32; 2]> = (0..40).map(|i| [-1.0 + 0.05 * i as f32, y_m as f32]).collect();
        for _ in 0..3 {
            g.insert_scan_octomap([0.0, 0.0], &pts, Some(16.0));
        }
        g
    }

    fn same_cells(a: &OccupancyGrid, b: &OccupancyGrid) -> bool {
        let ca: Vec<_> = a.known_cells().collect();
        let cb: Vec<_> = b.known_cells().collect();
        ca.len() == cb.len()
            && ca.iter().zip(&cb).all(|(x, y)| {
                x.kx == y.kx && x.ky == y.ky && (x.logodds - y.logodds).abs() <= LOGODDS_QUANTUM
            })
    }

    #[test]
    fn diff_sends_only_changed_tiles_and_apply_rebuilds_the_map() {
        let mut g = grid_with_wall(2.0);
        let mut tr = TileTracker::new();
        let first = tr.update(&g).unwrap();
        assert_eq!(first.seq, 1);
        assert!(!first.tiles.is_empty());
        assert!(tr.update(&g).is_none(), "nothing changed, nothing sent");
        // A scan far away changes only the tiles out there.
        let far: Vec<[f32; 2]> = (0..10).map(|i| [10.0 + 0.05 * i as f32, 10.0]).collect();
        g.insert_scan_octomap([10.0, 9.0], &far, Some(16.0));
        let second = tr.update(&g).unwrap();
        assert_eq!(second.seq, 2);
        assert!(
            second.tiles.iter().all(|t| t.tx >= 2 && t.ty >= 2),
            "{:?}",
            second.tiles.len()
        );

        let mut remote = RemoteMap::new(GridConfig::with_resolution(0.05)).unwrap();
        assert_eq!(remote.apply(&first), Applied::InOrder);
        assert_eq!(remote.apply(&second), Applied::InOrder);
        assert!(same_cells(remote.grid(), &g));
        assert_eq!(remote.apply(&second), Applied::Stale);
    }

    #[test]
    fn a_gap_is_seen_and_a_snapshot_fills_it() {
        let mut g = grid_with_wall(2.0);
        let mut tr = TileTracker::new();
        let mut remote = RemoteMap::new(GridConfig::with_resolution(0.05)).unwrap();
        remote.apply(&tr.update(&g).unwrap());
        // Update 2 is lost.
        let far: Vec<[f32; 2]> = (0..10).map(|i| [6.0, -3.0 + 0.05 * i as f32]).collect();
        g.insert_scan_octomap([0.0, 0.0], &far, Some(16.0));
        let _lost = tr.update(&g).unwrap();
        let far2: Vec<[f32; 2]> = (0..10).map(|i| [-6.0, 5.0 + 0.05 * i as f32]).collect();
        g.insert_scan_octomap([0.0, 0.0], &far2, Some(16.0));
        let third = tr.update(&g).unwrap();
        assert_eq!(remote.apply(&third), Applied::AfterGap { missed: 1 });
        assert!(remote.needs_snapshot());
        assert!(!same_cells(remote.grid(), &g));
        let snap = tr.snapshot(0.05);
        assert_eq!(snap.seq, 3);
        assert_eq!(remote.apply(&snap), Applied::InOrder);
        assert!(!remote.needs_snapshot());
        assert!(same_cells(remote.grid(), &g));
        // The same snapshot again changes nothing.
        assert_eq!(remote.apply(&snap), Applied::Stale);
    }

    #[test]
    fn quantisation_round_trips_within_the_quantum() {
        for lo in [-2.0f32, -0.405, 0.0, 0.847, 3.51] {
            assert!((dequantise(quantise(lo)) - lo).abs() <= LOGODDS_QUANTUM / 2.0 + 1e-6);
        }
        assert_eq!(quantise(1e9), i16::MAX);
    }
}
