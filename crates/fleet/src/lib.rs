//! fleet: many robots, one building map.
//!
//! Each robot maps in its own frame (its start pose). This crate carries the maps to a base station and
//! merges them:
//!
//! * [`tiles`]: the map as the grid's own 64 x 64-cell tiles with sequence numbers. A robot's
//!   [`TileTracker`] sends only the tiles that changed since its last update; the station's [`RemoteMap`]
//!   applies them, sees a gap in the sequence, and is made whole by a snapshot (every tile).
//! * [`wire`]: the message format (map tiles, pose, diagnostics; robot id, sequence number, CRC-32) and its
//!   validation: a garbled message is refused whole.
//! * [`align`]: a robot map's transform into the building frame, by global map-to-map matching (branch and
//!   bound, then a fine likelihood-field search) with a score, refusing poor matches; or scoring a
//!   configured start pose.
//! * [`fuse`]: the aligned maps summed in log-odds into one grid.
//! * [`station`]: the base station's state: ingest (refusals counted by reason), align, fuse. Pure.
//! * [`transport`] (feature `zenoh`, on by default): the Zenoh publisher of a robot (`radarmap/<robot>/map`,
//!   `/pose`, `/diagnostics`, a snapshot queryable `radarmap/<robot>/map/snapshot`) and the station's
//!   subscriber and snapshot queries.
//!
//! Everything but the transport is pure and deterministic.
//!
//! ```
//! use fleet::{RemoteMap, TileTracker};
//! use ogm::{GridConfig, OccupancyGrid};
//!
//! let mut grid = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
//! grid.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.5]], Some(16.0));
//! let mut tracker = TileTracker::new();
//! let update = tracker.update(&grid).unwrap(); // the changed tiles, seq 1
//! let bytes = fleet::wire::encode(&fleet::wire::Message {
//!     robot: "r1".into(), seq: update.seq, stamp_ns: 0, payload: fleet::wire::Payload::Map(update),
//! });
//! let mut station = fleet::Station::new(fleet::StationConfig {
//!     grid: GridConfig::with_resolution(0.05),
//!     align: Default::default(),
//!     robots: None,
//!     start_poses: Default::default(),
//!     start_hints: Default::default(),
//! }).unwrap();
//! station.ingest("radarmap/r1/map", &bytes, 0).unwrap();
//! station.update();
//! assert!(station.fused().is_occupied(2.0, 0.5));
//! # let _ = RemoteMap::new(GridConfig::default());
//! ```

pub mod align;
pub mod fuse;
pub mod station;
pub mod tiles;
#[cfg(feature = "zenoh")]
pub mod transport;
pub mod wire;

pub use align::{
    AlignConfig, AlignError, Alignment, Reference, StartHint, align_maps, align_maps_near, score_alignment,
};
pub use station::{AlignSource, Ingested, Refusal, RobotState, Station, StationConfig};
pub use tiles::{Applied, MapUpdate, RemoteMap, TileData, TileTracker};
