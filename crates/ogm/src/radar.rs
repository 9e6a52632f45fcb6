//! Radar inverse sensor model.

use crate::config::RadarModelConfig;
use crate::grid::{InsertStats, OccupancyGrid};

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
    /// Azimuth, radians, counter-clockwise positive from boresight.
    pub azimuth_rad: f32,
    /// Signal-to-noise ratio, dB.
    pub snr_db: f32,
}

impl OccupancyGrid {
    /// Inserts one radar scan.
    pub fn insert_radar_scan(&mut self, _pose: Pose2, _hits: &[RadarHit], _model: &RadarModelConfig) -> InsertStats {
        InsertStats::default()
    }
}
