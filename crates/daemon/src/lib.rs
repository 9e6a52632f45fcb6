//! The `radarmap` daemon as a library: the pieces the binary composes, and the ones that other programs on
//! the robot reuse (the shared-memory service definitions in [`share`], the Foxglove live-view server in
//! [`foxglove_live`]).
//!
//! The binary (`src/main.rs`) is thin: it parses arguments and calls into these modules.

/// How the daemon turns its grid into published and saved maps: `round(100·p)` with -1 unknown, so that
/// map_saver's thresholds (0.65 / 0.25) decide occupied and free, and a single weak hit stays unknown.
pub const MAP_CELL_VALUES: ogm::CellValues = ogm::CellValues::Probability;

pub mod calibration;
pub mod clock;
pub mod config;
pub mod core;
pub mod demo;
pub mod eval;
pub mod fleet_demo;
pub mod fleet_station;
pub mod foxglove_live;
pub mod live;
pub mod record;
pub mod share;
