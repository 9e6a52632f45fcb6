//! MCAP recording of every raw input and every estimate, and reading it back for replay.
//!
//! (Being built: see `issues show 9`.) The pipeline sends [`RecordEvent`]s to the recorder thread over a
//! bounded channel; the recorder owns the one `mcap::Writer`.

use serde::Serialize;

/// Everything the pipeline records. `seq` on the two raw inputs is the order in which the core consumed
/// them: replay feeds the core in `seq` order and so rebuilds the same map bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordEvent {
    /// One radar packet exactly as the data port delivered it (a core input).
    RadarRaw { seq: u64, stamp_ns: u64, packet: Vec<u8> },
    /// One IMU sample exactly as the driver returned it (a core input).
    ImuRaw { seq: u64, sample: bno055::Sample },
    /// One line sent on the radar's CLI port and the board's raw answer.
    CliExchange { stamp_ns: u64, sent: String, reply: String, ok: bool },
    /// The detections of one frame (TI sensor frame) with what the estimator made of them.
    Detections {
        stamp_ns: u64,
        frame_number: u32,
        detections: Vec<awr1843::Detection>,
        classes: Vec<ekf::PointClass>,
        mapped: Vec<bool>,
    },
    /// One frame's ego-velocity estimate, or why there is none.
    EgoVelocity { stamp_ns: u64, frame_number: u32, result: Result<ekf::EgoVelocity, String> },
    /// The EKF pose.
    Pose(PoseRecord),
    /// The occupancy grid (at `log.grid_rate_hz`).
    Grid { stamp_ns: u64, map: ogm::OccupancyArray },
    /// One control tick.
    Control(servo_pid::DriveCommand),
    /// Counters, rates and device states.
    Diagnostics { stamp_ns: u64, status: Diagnostics },
    /// A log line.
    Log { stamp_ns: u64, level: LogLevel, target: String, message: String },
}

/// The EKF's pose and velocity at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PoseRecord {
    /// Host stamp, ns.
    pub stamp_ns: u64,
    /// Map-frame position, m.
    pub x_m: f64,
    /// Map-frame position, m.
    pub y_m: f64,
    /// Map-frame heading, rad.
    pub yaw_rad: f64,
    /// Forward velocity, m/s.
    pub v_forward_mps: f64,
    /// Lateral velocity, m/s.
    pub v_lateral_mps: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rps: f64,
    /// Row-major covariance of (x, y, yaw).
    pub covariance: [f64; 9],
}

/// Levels of [`RecordEvent::Log`] (Foxglove's `foxglove.Log` levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum LogLevel {
    Debug,
    Info,
    Warning,
    Error,
    Fatal,
}

/// The daemon's health at one instant.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Diagnostics {
    /// Radar state (`configuring`, `streaming`, `lost`, ...).
    pub radar_state: String,
    /// IMU state.
    pub imu_state: String,
    /// Radar frames per second over the last interval.
    pub radar_hz: f64,
    /// IMU samples per second over the last interval.
    pub imu_hz: f64,
    /// Bytes the frame decoder skipped (noise, cut frames).
    pub decoder_bytes_skipped: u64,
    /// Frames the decoder rejected.
    pub decoder_frames_rejected: u64,
    /// Gaps in the radar's frame numbers.
    pub frame_gaps: u64,
    /// Messages dropped because a bounded channel was full, by channel.
    pub drops: Vec<(String, u64)>,
    /// Known cells in the map.
    pub map_known_cells: u64,
    /// Memory of the map, bytes.
    pub map_bytes: u64,
}
