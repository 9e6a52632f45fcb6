//! MCAP recording of every raw input and every estimate, and reading it back for replay.
//!
//! The pipeline sends [`RecordEvent`]s to the recorder thread ([`spawn_recorder`]) over a bounded channel; the
//! recorder owns the one `mcap::Writer`, writes zstd chunks, closes and flushes the open chunk every
//! `log.flush_interval_ms` (a crash loses about that much), and rotates segments
//! (`radarmap-YYYYmmddTHHMMSSZ-NNNN.mcap.part`, renamed to `.mcap` when finished) by size and age, each with
//! its own schemas, channels, config and last map. [`recover_leftovers`] turns the `.part` files of a crash
//! into valid files. The channels and their schemas are listed in [`channels`].
//!
//! Reading: [`read_inputs`] merges the raw inputs of many segments in `seq` order, streaming and tolerant of
//! crashed files; [`replay_to_map`] feeds them to a new [`crate::core::Core`], which rebuilds the live map
//! bit for bit.
//!
//! ```no_run
//! use radarmap::record::{self, RecordEvent, Recorder, RecorderConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let log = radarmap::config::LogSection { dir: "/tmp/logs".into(), ..Default::default() };
//! let cfg = RecorderConfig::from_log_section(&log, "", "", Default::default());
//! let mut rec = Recorder::create(&cfg)?;
//! rec.record(&RecordEvent::RadarRaw { seq: 0, stamp_ns: 1, packet: vec![0; 32] })?;
//! let summary = rec.finish()?;
//! let config = radarmap::config::Config::default();
//! let (map, stats) = record::replay_to_map(&[summary.segments[0].path.clone()], &config)?;
//! # Ok(()) }
//! ```

pub mod channels;
pub mod reader;
pub mod recover;
pub mod replay;
pub mod writer;

use std::path::PathBuf;

use serde::Serialize;

pub use reader::{
    Damage, Inputs, ReadError, ReadStats, RecordedConfig, SegmentReader, last_recorded_grid, read_inputs,
    recorded_config,
};
pub use recover::{RecoveryReport, recover_file, recover_leftovers};
pub use replay::{
    ConfigSource, Progress, ReplayError, ReplayStats, replay_config, replay_core, replay_core_config,
    replay_to_map, write_map_files,
};
pub use writer::{
    Recorder, RecorderConfig, RecorderStats, SegmentInfo, Summary, enforce_quota, spawn_recorder,
};

/// Why recording failed: which file and which step.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file operation failed.
    #[error("{path}: {step}: {source}")]
    Io {
        path: PathBuf,
        step: &'static str,
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: {step}: {message}")]
    Mcap {
        path: PathBuf,
        step: &'static str,
        message: String,
    },
    /// An event could not be encoded.
    #[error("encoding: {0}")]
    Encode(#[from] channels::EncodeError),
    /// Reading a leftover failed.
    #[error("{0}")]
    Read(Box<ReadError>),
    /// No segment is open (a previous error closed it; the next tick opens a new one).
    #[error("no segment is open")]
    Closed,
}

/// Everything the pipeline records. `seq` on the two raw inputs is the order in which the core consumed
/// them: replay feeds the core in `seq` order and so rebuilds the same map bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordEvent {
    /// One radar packet exactly as the data port delivered it (a core input).
    RadarRaw {
        seq: u64,
        stamp_ns: u64,
        packet: Vec<u8>,
    },
    /// One IMU sample exactly as the driver returned it (a core input).
    ImuRaw { seq: u64, sample: bno055::Sample },
    /// One line sent on the radar's CLI port and the board's raw answer.
    CliExchange {
        stamp_ns: u64,
        sent: String,
        reply: String,
        ok: bool,
    },
    /// The detections of one frame (TI sensor frame) with what the estimator made of them.
    Detections {
        stamp_ns: u64,
        frame_number: u32,
        detections: Vec<awr1843::Detection>,
        classes: Vec<ekf::PointClass>,
        mapped: Vec<bool>,
    },
    /// One frame's ego-velocity estimate, or why there is none.
    EgoVelocity {
        stamp_ns: u64,
        frame_number: u32,
        result: Result<ekf::EgoVelocity, String>,
    },
    /// The EKF pose.
    Pose(PoseRecord),
    /// The occupancy grid (at `log.grid_rate_hz`).
    Grid { stamp_ns: u64, map: ogm::OccupancyArray },
    /// One control tick.
    Control(servo_pid::DriveCommand),
    /// Counters, rates and device states.
    Diagnostics { stamp_ns: u64, status: Diagnostics },
    /// A log line.
    Log {
        stamp_ns: u64,
        level: LogLevel,
        target: String,
        message: String,
    },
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
    /// Frames the core rejected (they decoded into packets but failed the integrity check, or did not
    /// decode in the core), all reasons.
    pub core_frames_rejected: u64,
    /// The core's rejections by reason (`range`, `angle`, `elevation`, `doppler`, ...), non-zero only.
    pub core_rejected_by: Vec<(String, u64)>,
    /// Gaps in the radar's frame numbers.
    pub frame_gaps: u64,
    /// Messages dropped because a bounded channel was full, by channel.
    pub drops: Vec<(String, u64)>,
    /// Known cells in the map.
    pub map_known_cells: u64,
    /// Memory of the map, bytes.
    pub map_bytes: u64,
}
