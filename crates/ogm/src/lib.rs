//! ogm: radarmap's 2D log-odds occupancy grid, its sensor models and its map exports.
//!
//! * [`OccupancyGrid`]: a sparse, unbounded grid of f32 log-odds cells (64 x 64-cell tiles created on first
//!   touch, so memory follows the observed area), cell size 2-20 cm, OctoMap's hit / miss / clamp
//!   parameters ([`GridConfig`]), occupied / free / unknown queries, iteration over known cells and their
//!   bounds. Pure and deterministic: the same scans give the same map, bit for bit (no random hashing,
//!   fixed iteration order, no clocks).
//! * Two inverse sensor models ([`SensorModel`]):
//!   [`OccupancyGrid::insert_scan_octomap`] reproduces OctoMap's `insertPointCloud` exactly (its maps are
//!   pixel-identical to OctoMap's); [`OccupancyGrid::insert_radar_scan`] is the radar model radarmap uses by
//!   default (angular spread, SNR weighting, conservative clearing, multipath-ghost rejection;
//!   [`RadarModelConfig`]).
//! * Scan-to-map matching ([`OccupancyGrid::match_scan`], [`ScanMatchConfig`]): a correlative search of the
//!   sensor pose that puts a scan's detections on the map's occupied cells, with a covariance, for the
//!   estimator to fuse (it holds odometry drift to where landmarks were first seen).
//! * Wall extraction ([`extract_walls`], [`extract_walls_seen_from`], [`WallConfig`]): straight walls fitted to
//!   an exported map (Hough, total least squares, cut at doors) and drawn back thin; the beam's spread around
//!   them, small specks, and mirror-image ghosts behind walls removed; free cells beside a wall made unknown.
//!   A radar sees a wall as a few bright spots, so this is what turns dashed blobs into walls.
//!   [`HitCentroids`] (filled by [`OccupancyGrid::insert_radar_scan_with_centroids`]) remembers where in
//!   each cell the detections fell, and [`extract_walls_with`] fits the walls through them: sub-cell walls.
//! * The robot's footprint ([`SweptArea`], [`OccupancyGrid::clear_footprint`]): cells the robot's body
//!   covered are free, and detections in them (floor clutter ahead of a low radar) are not mapped.
//! * Frame-to-frame confirmation ([`FrameConfirmer`], [`ConfirmConfig`]): a detection is mapped only when
//!   one of the previous frames had one near it (a CFAR false alarm is not there again; its ray would
//!   clear cells through the walls).
//! * The walls' directions as a heading reference ([`WallHeading`], [`WallHeadingConfig`]): the sharpest
//!   direction of a window's mapped detections (modulo 90°) against the one the first walls gave; the
//!   estimator fuses the difference as a map yaw, so a drifting IMU does not bend a long corridor.
//! * Exports: [`OccupancyArray`] (ROS `OccupancyGrid` convention), map_saver PGM + YAML ([`save_map`],
//!   ROS1 exact or nav2), PNG ([`save_png`]), and a loader with map_server semantics ([`load_map`]).
//!
//! Frames: the map frame is right-handed, x east / forward, y north / left, yaw counter-clockwise from +x.
//! A radar azimuth is measured in the sensor frame, counter-clockwise positive from boresight (a target on
//! the sensor's left has a positive azimuth), so a detection lies at
//! `(range cos(yaw + az), range sin(yaw + az))` from the sensor.
//!
//! ```
//! use ogm::{GridConfig, OccupancyGrid, Pose2, RadarHit, RadarModelConfig, CellValues, MapSaverFlavor};
//!
//! let mut grid = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
//! // Laser/OctoMap model: origin and points in the map frame, max range 16 m.
//! grid.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.5], [2.0, -0.5]], Some(16.0));
//! assert!(grid.is_occupied(2.0, 0.5));
//! assert!(grid.is_free(1.0, 0.25));
//!
//! // Radar model: detections in the sensor frame, sensor pose in the map frame.
//! let model = RadarModelConfig::default();
//! let pose = Pose2 { x_m: 0.0, y_m: 0.0, yaw_rad: 0.0 };
//! grid.insert_radar_scan(pose, &[RadarHit { range_m: 3.0, azimuth_rad: 0.1, snr_db: 25.0 }], &model);
//!
//! // Export in the ROS conventions.
//! let map = grid.to_occupancy_array(CellValues::Trinary);
//! let pgm = ogm::map_saver_pgm(&map, MapSaverFlavor::Ros1);
//! assert!(pgm.starts_with(b"P5\n# CREATOR: map_saver.cpp 0.050 m/pix\n"));
//! ```

mod batch;
mod centroids;
mod config;
mod confirm;
mod dda;
mod export;
mod footprint;
mod grid;
mod heading;
mod matching;
mod radar;
pub mod scanlog;
mod walls;

pub use batch::OctomapScan;
pub use centroids::{CellCentroid, CentroidsError, HitCentroids};
pub use config::{
    ConfigError, GridConfig, MAX_RESOLUTION_M, MIN_RESOLUTION_M, RadarModelConfig, SensorModel, logodds,
    probability,
};
pub use confirm::{ConfirmConfig, ConfirmConfigError, FrameConfirmer};
pub use export::{
    CellValues, ExportError, LoadError, LoadMode, MapFiles, MapMetadata, MapSaverFlavor, OccupancyArray,
    load_map, map_png, map_saver_pgm, map_saver_pixel, map_saver_pixels, map_saver_yaml, parse_map_yaml,
    parse_pgm, save_map, save_png,
};
pub use footprint::SweptArea;
pub use grid::{
    CellBounds, CellState, InsertStats, KnownCell, LogOddsParams, MAX_ABS_COORD_M, OccupancyGrid,
    TILE_SIDE_CELLS,
};
pub use heading::{HeadingFix, WallHeading, WallHeadingConfig, WallHeadingConfigError, WallHeadingStats};
pub use matching::{ScanMatch, ScanMatchConfig, ScanMatchConfigError};
pub use radar::{Pose2, RadarHit};
pub use walls::{
    Wall, WallConfig, WallConfigError, WallMap, extract_walls, extract_walls_seen_from, extract_walls_with,
};
