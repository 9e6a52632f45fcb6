//! The estimation-and-mapping core: a pure, deterministic step function over time-ordered inputs.
//!
//! ```text
//!  CoreInput::Radar { stamp_ns, packet }  ──► decode (awr1843) ──► ego-velocity (ekf, RANSAC or thesis)
//!                                                                  │ inlier flags          │ body velocity
//!                                                                  ▼                       ▼
//!  CoreInput::Imu(bno055::Sample) ───────────────────────────► EKF (pose) ──► grid insertion (ogm)
//! ```
//!
//! The live daemon feeds it from the devices and `radarmap replay` feeds it from an MCAP log; both call
//! [`Core::step`] with the same inputs in the same order and so build the same map, bit for bit. Nothing in
//! here reads a clock, a file or a global random source: RANSAC is seeded with the radar's frame number.
//!
//! Radar packets go in raw (the bytes of one frame as the data port delivered them, already delimited by the
//! streaming decoder), so the recorded log holds exactly what the board sent and replay re-decodes it with
//! the same code.

use awr1843::{Detection, FrameView};
use ekf::{
    EgoVelocity, EgoVelocityConfig, EgoVelocityEstimator, Ekf, EkfConfig, Mount, PointClass, RadarPoint,
};
use ogm::{GridConfig, OccupancyGrid, RadarHit, RadarModelConfig, SensorModel};
use serde::{Deserialize, Serialize};

/// How the IMU enters the filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuFusionConfig {
    /// Fuse the absolute yaw from the quaternion. Default true.
    pub use_yaw: bool,
    /// Variance of the absolute yaw, rad². Default 3e-4 (σ ≈ 1°, the BNO055's NDOF heading noise).
    pub yaw_var_rad2: f64,
    /// Fuse the gyro's yaw rate. Default true.
    pub use_yaw_rate: bool,
    /// Variance of the gyro yaw rate, (rad/s)². Default 1e-4 (σ ≈ 0.6 °/s).
    pub yaw_rate_var_rad2ps2: f64,
    /// Samples whose system calibration status is below this are fused for yaw rate only. Default 0: the
    /// NDOF heading is relative to the start anyway (the map frame is the start pose).
    pub min_sys_calibration: u8,
}

impl Default for ImuFusionConfig {
    fn default() -> Self {
        Self {
            use_yaw: true,
            yaw_var_rad2: 3e-4,
            use_yaw_rate: true,
            yaw_rate_var_rad2ps2: 1e-4,
            min_sys_calibration: 0,
        }
    }
}

/// How detections become map updates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MappingConfig {
    /// Inverse sensor model: `radar` (default) or `octomap` (the laser model the thesis used).
    pub sensor_model: SensorModel,
    /// The grid: cell size and log-odds parameters.
    pub grid: GridConfig,
    /// The radar inverse sensor model's parameters (with `sensor_model = "radar"`).
    pub radar_model: RadarModelConfig,
    /// Max range of the OctoMap model, metres; the thesis used 1.0. Default 1.0.
    pub octomap_max_range_m: f64,
    /// Map only the detections the ego-velocity estimator classed static. Default true; the thesis mapped
    /// every detection (false).
    pub only_static: bool,
    /// Map while the ego-velocity estimate is refused (the pose then comes from prediction alone). Default
    /// false: a frame without a velocity estimate adds nothing to the map.
    pub map_without_velocity: bool,
    /// Detections below this SNR are not mapped, dB (0 = no filter). Default 0 (the radar model weighs SNR
    /// itself).
    pub min_snr_db: f32,
    /// Height band of detections that are mapped, metres in the sensor frame (z up): walls show at every
    /// height, floor and ceiling clutter at the edges. Default -0.5..=2.2 (with 2 TX z is always 0; with 3 TX
    /// a 2.5 m wall seen from a radar 0.15 m up reaches z = 2.35 m, and a 1.5 m top cut 18 % of the wall
    /// points beyond 4 m in the simulated l_corridor: F1 0.929 against 0.948 with 2.2).
    pub min_z_m: f32,
    /// See `min_z_m`.
    pub max_z_m: f32,
    /// With a radar `.cfg` that uses the elevation antenna (3 TX: the points carry a measured z),
    /// detections at or below this z (sensor frame, metres) are floor clutter and not mapped. Default
    /// -0.12: the floor lies at minus the radar's mounting height (0.15 m on the thesis robot, z = -0.15);
    /// set it about 3 cm above that. Higher values also drop the foot of every wall (the beam sees a wall
    /// from the floor up): -0.08 cost 0.04-0.06 F1 on the simulated corridors (crates/daemon/NOTES.md).
    /// Without elevation (2 TX, z always 0) it does nothing. The thesis preset: off (`f32::MIN`).
    pub floor_z_m: f32,
    /// Radius of the robot's footprint around the axle midpoint, metres (0 = off; the thesis preset: off).
    /// The cells within it of every pose the robot passed are marked free, and detections that fall in
    /// them are not mapped: the robot drove there, so nothing stands there. This is what keeps the floor
    /// clutter ahead of a low radar (static, within 1.5 m, no elevation with 2 TX) from becoming a wall
    /// down the middle of a corridor the robot drives twice. Default 0.1 m: half the track of the thesis
    /// robot, so it stays inside the body with a few centimetres of pose error. Use half your robot's
    /// width, less the pose error you expect.
    pub footprint_radius_m: f64,
    /// Frame-to-frame confirmation: a detection is mapped only when one of the previous frames had a
    /// detection within its gate in the map frame (a CFAR false alarm is not there again, and its ray would
    /// clear cells through the walls). Default: the two frames before, gate 0.15 m + 6 % of the range; the
    /// thesis preset: off.
    pub confirm: ogm::ConfirmConfig,
    /// Scan-to-map matching of each frame's static detections, fused as a pose into the filter (off in
    /// the thesis preset).
    pub scan_match: ogm::ScanMatchConfig,
    /// Straight walls fitted to the exported map (off in the thesis preset).
    pub walls: ogm::WallConfig,
    /// The walls' directions as a heading reference (`ogm::WallHeading`): the mapped detections' sharpest
    /// direction, against the one of the first walls seen (modulo 90°), is fused into the filter as a
    /// map yaw, so a drifting IMU does not bend a long corridor. Off in the thesis preset.
    pub wall_heading: ogm::WallHeadingConfig,
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            sensor_model: SensorModel::Radar,
            grid: GridConfig::default(),
            radar_model: RadarModelConfig::default(),
            octomap_max_range_m: 1.0,
            only_static: true,
            map_without_velocity: false,
            min_snr_db: 0.0,
            min_z_m: -0.5,
            max_z_m: 2.2,
            floor_z_m: -0.12,
            footprint_radius_m: 0.1,
            confirm: ogm::ConfirmConfig::default(),
            scan_match: ogm::ScanMatchConfig::default(),
            walls: ogm::WallConfig::default(),
            wall_heading: ogm::WallHeadingConfig::default(),
        }
    }
}

/// Everything the core needs: the pure part of the daemon's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoreConfig {
    /// The radar on the body: x, y (metres, REP 103) and yaw (radians, CCW) of its boresight.
    pub mount: MountConfig,
    /// Time from the middle of a radar frame's chirps to the last byte of its packet on the host, ns. The
    /// frame's measurements are applied at `stamp_ns - radar_latency_ns`. Default 40 ms (processing plus the
    /// UART transfer of a typical packet at 921600 baud).
    pub radar_latency_ns: u64,
    /// Largest packet accepted, bytes.
    pub max_packet_len: usize,
    /// Radar ego-velocity.
    pub ego_velocity: EgoVelocityConfig,
    /// The online estimate of the radar's boresight yaw (added to `mount.yaw_rad`).
    pub boresight: ekf::BoresightConfig,
    /// The 2D EKF.
    pub ekf: EkfConfig,
    /// IMU fusion.
    pub imu: ImuFusionConfig,
    /// Mapping.
    pub mapping: MappingConfig,
    /// Drop frames that fail `awr1843::integrity` (corrupted payload bytes: points off the radar's range,
    /// angle and Doppler grids, side info out of band, a wrong TLV layout, a header that does not follow the
    /// previous accepted frame's) and snap accepted points to the grids. Default true.
    pub check_integrity: bool,
    /// The array's angle calibration: `[reported sin(azimuth), true sin(azimuth)]` pairs, ascending in the
    /// first, linearly interpolated between them and held beyond them. Each detection is turned about the
    /// radar (range and height kept) before anything reads it. Empty (default): as reported.
    pub azimuth_table: Vec<[f64; 2]>,
    /// Without the elevation antenna (2 TX): how far a return's slant range reads beyond its horizontal
    /// distance, in range bins of the `.cfg`.
    ///
    /// The firmware reports `z = 0` and `y = sqrt(range² − x²)` whatever a return's height (the AoA DPU's
    /// `AoAProcHWA_XYZestimation`), while the angle FFT's `x = range·Wx` is the horizontal one. A spot `dz`
    /// above or below the radar comes back at its slant range `sqrt(t² + dz²)`, so its `y` reads long by
    /// about `dz² / (2·y)`: most where the angle is wide and the wall close (a corridor's side walls, a
    /// door's edge), and a static point's Doppler, which carries `cos(elevation)`, then reads slower than
    /// the direction it is given says. An extended surface's echo in one direction comes mostly from the
    /// heights whose slant range shares the nearest range bin with the radar's own height (the stationary
    /// point of the slant range), so the range reads long by up to one bin (`crates/daemon/NOTES.md`, issue
    /// 19, session 20). Each detection's horizontal range is taken as its range less this many bins: `x`
    /// kept, `y = sqrt((range − excess)² − x²)`, and the ego-velocity reads its direction with the slant
    /// range (the height that makes up the difference). A point whose `|x|` is beyond the reduced range is
    /// left as reported. Nothing with the elevation antenna, whose firmware measures z and takes it out of
    /// y. Default 0 (as reported). On the sensor family, whose members draw how much of the nearest bin a
    /// wall's heights span (`sim::ensemble`), 0.25 bins made the maps drawn from the true pose better (ten
    /// worlds, mean F1 / mean of the worst members 0.867 / 0.821 -> 0.873 / 0.824) but not the maps drawn
    /// from the estimate (0.819 / 0.701 -> 0.810 / 0.711, within the members' spread), and cost the
    /// flat-wall family 0.847 / 0.776 -> 0.837 / 0.758; a whole bin cost 0.035 of the mean.
    pub two_tx_range_excess_bins: f64,
    /// The online estimate of the array's angle error by angle, from the Doppler of static points.
    pub azimuth: ekf::AzimuthCalibrationConfig,
    /// The angle estimate to start from: the last run's, saved in `radar.calibration_file` (set by the
    /// daemon from that file and by a replay from the log, not by the config file). None: from nothing.
    #[serde(skip)]
    pub azimuth_start: Option<ekf::AzimuthCalibrationState>,
    /// The grids, from the radar `.cfg` (set by the config loader, not by the file).
    #[serde(skip)]
    pub quantisation: Option<awr1843::Quantisation>,
}

impl Default for CoreConfig {
    fn default() -> Self {
        Self {
            mount: MountConfig::default(),
            radar_latency_ns: 40_000_000,
            max_packet_len: awr1843::DecoderConfig::default().max_packet_len,
            ego_velocity: EgoVelocityConfig::default(),
            boresight: ekf::BoresightConfig::default(),
            ekf: EkfConfig::default(),
            imu: ImuFusionConfig::default(),
            mapping: MappingConfig::default(),
            check_integrity: true,
            azimuth_table: Vec::new(),
            two_tx_range_excess_bins: 0.0,
            azimuth: ekf::AzimuthCalibrationConfig::default(),
            azimuth_start: None,
            quantisation: None,
        }
    }
}

/// The radar mount (serde form of [`ekf::Mount`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MountConfig {
    /// Ahead of the body origin, metres. Default 0.1.
    pub x_m: f64,
    /// Left of the body origin, metres. Default 0.
    pub y_m: f64,
    /// Height of the radar above the floor, metres (documentation for the simulator; the 2D map ignores it).
    /// Default 0.15.
    pub z_m: f64,
    /// Boresight yaw relative to body x, radians, CCW positive. Default 0.
    pub yaw_rad: f64,
}

impl Default for MountConfig {
    fn default() -> Self {
        Self {
            x_m: 0.1,
            y_m: 0.0,
            z_m: 0.15,
            yaw_rad: 0.0,
        }
    }
}

impl MountConfig {
    /// As the estimator's type.
    pub fn to_mount(self) -> Mount {
        Mount {
            x_m: self.x_m,
            y_m: self.y_m,
            yaw_rad: self.yaw_rad,
        }
    }
}

/// One input of the core.
#[derive(Debug, Clone, PartialEq)]
pub enum CoreInput {
    /// One radar packet (header, TLVs, padding) as the data port delivered it, stamped at its last byte.
    Radar { stamp_ns: u64, packet: Vec<u8> },
    /// One IMU sample.
    Imu(bno055::Sample),
}

impl CoreInput {
    /// Host stamp of the input.
    pub fn stamp_ns(&self) -> u64 {
        match self {
            CoreInput::Radar { stamp_ns, .. } => *stamp_ns,
            CoreInput::Imu(s) => s.stamp_ns,
        }
    }
}

/// Why the core could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    #[error("ego_velocity: {0}")]
    EgoVelocity(#[from] ekf::EgoVelocityError),
    #[error("ekf: {0}")]
    Ekf(#[from] ekf::EkfError),
    #[error("boresight: {0}")]
    Boresight(#[from] ekf::BoresightError),
    #[error("azimuth_calibration: {0}")]
    Azimuth(#[from] ekf::AzimuthCalibrationError),
    #[error("mapping.grid: {0}")]
    Grid(#[from] ogm::ConfigError),
    #[error("mapping.grid: {0}")]
    Centroids(#[from] ogm::CentroidsError),
    #[error("mapping.confirm: {0}")]
    Confirm(#[from] ogm::ConfirmConfigError),
    #[error("mapping.wall_heading: {0}")]
    WallHeading(#[from] ogm::WallHeadingConfigError),
}

/// `table`'s true `sin(azimuth)` for a reported one (see [`CoreConfig::azimuth_table`]; public for
/// developer tools).
#[doc(hidden)]
pub fn table_wx(table: &[[f64; 2]], wx: f64) -> f64 {
    let (Some(first), Some(last)) = (table.first(), table.last()) else {
        return wx;
    };
    if wx <= first[0] {
        wx + first[1] - first[0]
    } else if wx >= last[0] {
        wx + last[1] - last[0]
    } else {
        let i = table.partition_point(|p| p[0] <= wx).clamp(1, table.len() - 1);
        let (a, b) = (table[i - 1], table[i]);
        let f = if b[0] > a[0] {
            (wx - a[0]) / (b[0] - a[0])
        } else {
            0.0
        };
        a[1] + f * (b[1] - a[1])
    }
}

/// A decoded detection as the estimators read it.
fn radar_point(d: &Detection) -> RadarPoint {
    RadarPoint {
        x_m: d.x_m,
        y_m: d.y_m,
        z_m: d.z_m,
        doppler_mps: d.doppler_mps,
        snr_db: d.snr_db,
    }
}

/// Turns a detection about the radar to the `sin(azimuth)` that `true_wx` gives for its reported one;
/// range and height are kept.
fn turn_detection(d: &mut Detection, true_wx: impl Fn(f64) -> f64) {
    let range = f64::from(d.range_m);
    if !(range.is_finite() && range > 0.0) {
        return;
    }
    let x = range * true_wx(f64::from(d.x_m) / range);
    let z = f64::from(d.z_m);
    let y2 = range * range - x * x - z * z;
    if !(y2 > 0.0 && x.is_finite()) {
        return;
    }
    let y = y2.sqrt();
    d.x_m = x as f32;
    d.y_m = y as f32;
    d.azimuth_rad = x.atan2(y) as f32;
}

/// A 2-TX detection's horizontal range taken as its (slant) range less `excess_m`
/// ([`CoreConfig::two_tx_range_excess_bins`]): `x` and the range kept, `y = sqrt((range − excess)² − x²)`.
/// Returns whether it was changed (not when `|x|` is beyond the reduced range, or with a height).
fn level_detection(d: &mut Detection, excess_m: f64) -> bool {
    let range = f64::from(d.range_m);
    let x = f64::from(d.x_m);
    let t = range - excess_m;
    let y2 = t * t - x * x;
    if !(d.z_m == 0.0 && range.is_finite() && t > 0.0 && y2 > 0.0) {
        return false;
    }
    let y = y2.sqrt();
    d.y_m = y as f32;
    d.azimuth_rad = x.atan2(y) as f32;
    true
}

/// [`radar_point`] of a detection [`level_detection`] changed: its height is what makes up its slant
/// range, so that the ego-velocity reads its direction (and its Doppler's `cos(elevation)`) with it.
fn levelled_point(d: &Detection) -> RadarPoint {
    let (r, x, y) = (f64::from(d.range_m), f64::from(d.x_m), f64::from(d.y_m));
    RadarPoint {
        z_m: (r * r - x * x - y * y).max(0.0).sqrt() as f32,
        ..radar_point(d)
    }
}

/// What one radar frame did.
#[derive(Debug, Clone, PartialEq)]
pub struct RadarReport {
    /// Host stamp of the packet.
    pub stamp_ns: u64,
    /// The radar's frame number.
    pub frame_number: u32,
    /// The radar's CPU cycle counter at the frame (200 MHz on the R4F), for jitter-free frame timing.
    pub time_cpu_cycles: u32,
    /// Decoded detections (TI sensor frame).
    pub detections: Vec<Detection>,
    /// Ego-velocity result: the estimate, or why there is none.
    pub ego: Result<EgoVelocity, ekf::EgoVelocityError>,
    /// Body velocity fused into the EKF (forward, left), m/s, and its covariance.
    pub body_velocity: Option<ekf::BodyVelocity>,
    /// The EKF's verdict on the velocity update.
    pub ekf_outcome: Option<Result<ekf::UpdateOutcome, ekf::EkfError>>,
    /// Per detection: was it put into the map.
    pub mapped: Vec<bool>,
    /// Per detection: did it clear the cells around it as a confirmed mover.
    pub cleared_as_mover: Vec<bool>,
    /// Pose of the radar in the map frame used for the insertion.
    pub sensor_pose: Option<ogm::Pose2>,
    /// What the grid insertion did.
    pub insert: Option<ogm::InsertStats>,
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq)]
pub enum StepReport {
    /// A radar frame was processed.
    Radar(Box<RadarReport>),
    /// A radar packet could not be decoded (counted; nothing reaches the map).
    RadarRejected { stamp_ns: u64, reason: String },
    /// An IMU sample was fused.
    Imu {
        stamp_ns: u64,
        yaw_outcome: Option<Result<ekf::UpdateOutcome, ekf::EkfError>>,
        yaw_rate_outcome: Option<Result<ekf::UpdateOutcome, ekf::EkfError>>,
    },
}

/// Why the core rejected a radar packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RejectReason {
    /// The packet did not decode (framing, lengths, header).
    Decode,
    /// The frame failed this integrity check (`awr1843::integrity`).
    Integrity(awr1843::IntegrityCheck),
}

impl RejectReason {
    /// Every reason, in counter order.
    pub fn all() -> impl Iterator<Item = RejectReason> {
        std::iter::once(RejectReason::Decode).chain(
            awr1843::IntegrityCheck::ALL
                .into_iter()
                .map(RejectReason::Integrity),
        )
    }

    fn index(self) -> usize {
        match self {
            RejectReason::Decode => 0,
            RejectReason::Integrity(c) => {
                1 + awr1843::IntegrityCheck::ALL
                    .iter()
                    .position(|x| *x == c)
                    .unwrap_or(0)
            }
        }
    }

    /// Short name: `decode`, `range`, `angle`, `elevation`, ... (STATUS, `/diagnostics`, summaries).
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::Decode => "decode",
            RejectReason::Integrity(c) => c.name(),
        }
    }

    /// What most likely makes many packets fail so.
    pub fn likely_cause(self) -> &'static str {
        match self {
            RejectReason::Decode => {
                "corrupted bytes on the data UART, or a board that is not running the SDK 3.x out-of-box demo"
            }
            RejectReason::Integrity(c) => c.likely_cause(),
        }
    }
}

/// Rejected radar packets by [`RejectReason`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    counts: [u64; 1 + awr1843::IntegrityCheck::ALL.len()],
}

impl RejectCounts {
    /// Counts one.
    pub fn add(&mut self, r: RejectReason) {
        if let Some(c) = self.counts.get_mut(r.index()) {
            *c += 1;
        }
    }

    /// The count of one reason.
    pub fn get(&self, r: RejectReason) -> u64 {
        self.counts.get(r.index()).copied().unwrap_or(0)
    }

    /// All of them.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The non-zero counts, by name, in counter order.
    pub fn nonzero(&self) -> Vec<(&'static str, u64)> {
        RejectReason::all()
            .map(|r| (r.name(), self.get(r)))
            .filter(|(_, n)| *n > 0)
            .collect()
    }

    /// `range 12, angle 3` (empty when none).
    pub fn summary(&self) -> String {
        self.nonzero()
            .iter()
            .map(|(n, c)| format!("{n} {c}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Length of the window over which the rejected fraction is watched, ns of packet stamps.
pub const REJECT_WINDOW_NS: u64 = 5_000_000_000;
/// A window in which more than this fraction of the radar packets were rejected logs a WARN.
pub const REJECT_WARN_FRACTION: f64 = 0.1;

/// The radar packets of the current window (by packet stamp) and its first rejection.
#[derive(Debug, Clone, Default)]
struct RejectWindow {
    start_ns: Option<u64>,
    packets: u64,
    rejected: u64,
    first: Option<(RejectReason, String)>,
}

/// A window of radar packets of which over [`REJECT_WARN_FRACTION`] were rejected.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectWarning {
    /// Packets in the window.
    pub packets: u64,
    /// Of those, rejected.
    pub rejected: u64,
    /// The first rejection's reason.
    pub reason: RejectReason,
    /// The first rejection's message (with the offending value).
    pub detail: String,
}

impl std::fmt::Display for RejectWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} radar frames in the last {} s were rejected; first: {} ({}); likely cause: {}",
            self.rejected,
            self.packets,
            REJECT_WINDOW_NS / 1_000_000_000,
            self.reason.name(),
            self.detail,
            self.reason.likely_cause()
        )
    }
}

/// Counters of the core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoreStats {
    /// Radar packets processed.
    pub radar_frames: u64,
    /// Radar packets that did not decode, or failed the integrity check.
    pub radar_rejected: u64,
    /// Of those, packets that decoded but failed the integrity check (corrupted bytes, or a `.cfg` that is
    /// not the board's): by check in `rejected_by`.
    pub radar_corrupt: u64,
    /// Rejected packets by reason (decoding, and each integrity check).
    pub rejected_by: RejectCounts,
    /// Detections not mapped because their measured z put them on the floor (`floor_z_m`, 3 TX only).
    pub detections_floor: u64,
    /// Frames without an ego-velocity estimate.
    pub ego_refused: u64,
    /// Detections mapped.
    pub detections_mapped: u64,
    /// Detections not mapped because they were moving (or unclassified).
    pub detections_moving: u64,
    /// Detections not mapped because they fell where the robot's body had been (`footprint_radius_m`).
    pub detections_in_footprint: u64,
    /// Detections not mapped because no detection of the frames before lay near them (`mapping.confirm`:
    /// CFAR false alarms).
    pub detections_unconfirmed: u64,
    /// Moving detections that cleared nothing because no moving detection of the frames before lay near
    /// them (`mapping.confirm`; CFAR false alarms, whose Doppler is noise).
    pub movers_unconfirmed: u64,
    /// Detections the frame's velocity fit called moving whose Doppler is a static point's under the filter's
    /// velocity before the frame (the fit was wrong, as on a hot board): mapped as static (they still need
    /// `mapping.confirm`), and they clear nothing.
    pub movers_static_to_filter: u64,
    /// IMU samples fused.
    pub imu_samples: u64,
    /// Inputs older than the previous one (applied anyway; the EKF re-runs its short history).
    pub out_of_order: u64,
    /// Map cells changed since the start (occupied + free updates).
    pub cell_updates: u64,
    /// Frames whose scan-to-map match was fused into the filter.
    pub scan_match_fused: u64,
    /// Frames with a velocity whose match found nothing (too few detections, an empty map) or was gated out.
    pub scan_match_skipped: u64,
    /// Heading measurements from the walls' directions fused into the filter (`mapping.wall_heading`).
    pub wall_heading_fused: u64,
    /// Heading measurements from the walls' directions the filter's gate refused.
    pub wall_heading_rejected: u64,
}

/// The core: estimator, filter and grid.
pub struct Core {
    cfg: CoreConfig,
    /// The mount in use: the configured one with the boresight correction added to its yaw.
    mount: Mount,
    /// The online boresight-yaw estimate.
    boresight: ekf::BoresightEstimator,
    /// The online estimate of the angle error by angle.
    azimuth: ekf::AzimuthCalibrator,
    /// The frame's points as reported, before the online angle correction (its input).
    reported_points: Vec<RadarPoint>,
    ego: EgoVelocityEstimator,
    ekf: Ekf,
    grid: OccupancyGrid,
    stats: CoreStats,
    last_stamp_ns: u64,
    map_version: u64,
    points: Vec<RadarPoint>,
    hits: Vec<RadarHit>,
    /// The frame's moving detections (they clear the cells around them, see `mover_clear_radius_m`).
    movers: Vec<RadarHit>,
    /// The last frames' moving detections (`mapping.confirm`): a mover clears only when one of them lay
    /// near it, so a CFAR false alarm (its Doppler is noise, so it is classed moving) clears nothing.
    mover_confirmer: ogm::FrameConfirmer,
    /// This frame's movers in the map frame, (xy, range), and the verdicts.
    mover_candidates: Vec<([f64; 2], f64)>,
    /// (the detection index of each of `mover_candidates`)
    mover_index: Vec<usize>,
    mover_confirmed: Vec<bool>,
    points_xy: Vec<[f32; 2]>,
    /// Where the robot's body has been (`footprint_radius_m`).
    swept: ogm::SweptArea,
    /// The last frames' mapped candidates (`mapping.confirm`).
    confirmer: ogm::FrameConfirmer,
    /// This frame's candidates for mapping: their detections' indices, (map xy, range), and the verdicts.
    candidate_index: Vec<usize>,
    candidates: Vec<([f64; 2], f64)>,
    confirmed: Vec<bool>,
    /// The walls' directions as a heading reference (`mapping.wall_heading`), and this frame's confirmed
    /// candidates for it.
    wall_heading: ogm::WallHeading,
    heading_points: Vec<([f64; 2], f64)>,
    /// Frame number and cycle counter of the previous accepted radar frame (integrity).
    headers: awr1843::integrity::HeaderContinuity,
    /// Where the radar mapped from: a position every `OBSERVER_STEP_M` (the wall fit tells mirror ghosts
    /// by it).
    observers: Vec<[f64; 2]>,
    /// Measurement time of the last scan-to-map match.
    last_match_ns: Option<u64>,
    /// The mount yaw the map around the robot was drawn with: the mount in use, low-passed over
    /// `boresight.map_memory_s` (and when it was last updated). A scan matched against cells drawn before a
    /// boresight correction gives the sensor's yaw in their frame; the robot's is that less their mount.
    map_mount: Option<(u64, f64)>,
    /// The angle calibration's turn at the boresight (counter-clockwise, rad) the map around the robot was
    /// drawn with: the one in use, low-passed over `calibration_memory_s`, and when it was last updated. A
    /// scan turned by the calibration in use and matched against cells drawn with another gives the sensor's
    /// yaw turned by the difference, which is not the robot's.
    map_turn: Option<(u64, f64)>,
    /// `azimuth_calibration.map_memory_s` as this run uses it: 0 for a run that starts from a saved
    /// calibration (it moves by noise only, and a map drawn through a noisy move holds the pose better
    /// than a pose held through it).
    calibration_memory_s: f64,
    /// A robot pose to map the next radar frame from instead of the estimate's (developer tools: the map a
    /// perfect pose would give, [`Core::map_next_frame_from`]).
    mapping_pose_override: Option<ekf::Pose2>,
    /// Where in their cells the mapped detections fell (sub-cell wall fits).
    centroids: ogm::HitCentroids,
    /// The rejection watch (a WARN when over 10 % of a 5 s window is rejected).
    reject_window: RejectWindow,
    /// Warnings issued, newest last (at most [`MAX_REJECT_WARNINGS`] kept).
    reject_warnings: Vec<RejectWarning>,
}

/// Warnings kept by [`Core::reject_warnings`].
const MAX_REJECT_WARNINGS: usize = 64;

/// A detection as the radar model's hit, at its horizontal range `range_xy`. TI azimuth is positive to the
/// right; the grid's is counter-clockwise (to the left).
fn radar_hit(d: &Detection, range_xy: f32) -> RadarHit {
    RadarHit {
        range_m: range_xy,
        azimuth_rad: (-d.x_m).atan2(d.y_m),
        snr_db: d.snr_db,
    }
}

/// Spacing of the remembered sensor positions, m.
const OBSERVER_STEP_M: f64 = 0.1;
/// At most this many are kept (every other one is dropped when full: about 2 km at 10 cm).
const MAX_OBSERVERS: usize = 20_000;

/// `target` low-passed over `memory_s` from `prev` (value and when it was set) to time `t`, ns: the value a
/// map drawn over the last `memory_s` was drawn with. No memory, no previous value or a time that went back
/// gives `target` itself.
fn low_passed(prev: Option<(u64, f64)>, t: u64, target: f64, memory_s: f64) -> (u64, f64) {
    match prev {
        Some((t0, v)) if t >= t0 && memory_s > 0.0 => {
            let a = (((t - t0) as f64 * 1e-9) / memory_s).min(1.0);
            (t, v + a * (target - v))
        }
        _ => (t, target),
    }
}

impl Core {
    /// Builds the core; validates every parameter.
    pub fn new(cfg: CoreConfig) -> Result<Self, CoreError> {
        let ego = EgoVelocityEstimator::new(cfg.ego_velocity.clone())?;
        let boresight = ekf::BoresightEstimator::new(cfg.boresight.clone())?;
        let mut azimuth = ekf::AzimuthCalibrator::new(cfg.azimuth.clone())?;
        if let (Some(start), true) = (&cfg.azimuth_start, cfg.azimuth.enabled) {
            azimuth.start_from(start)?;
        }
        let calibration_memory_s = if cfg.azimuth_start.is_some() {
            0.0
        } else {
            cfg.azimuth.map_memory_s
        };
        let ekf = Ekf::new(cfg.ekf.clone())?;
        let grid = OccupancyGrid::new(cfg.mapping.grid.clone())?;
        let centroids = ogm::HitCentroids::new(grid.resolution_m())?;
        let swept = ogm::SweptArea::new(grid.resolution_m());
        let confirmer = ogm::FrameConfirmer::new(cfg.mapping.confirm)?;
        let mover_confirmer = ogm::FrameConfirmer::new(cfg.mapping.confirm)?;
        let wall_heading = ogm::WallHeading::new(cfg.mapping.wall_heading)?;
        let headers =
            awr1843::integrity::HeaderContinuity::new(cfg.quantisation.map_or(0.0, |q| q.frame_period_s));
        Ok(Self {
            mount: cfg.mount.to_mount(),
            boresight,
            azimuth,
            reported_points: Vec::new(),
            cfg,
            ego,
            ekf,
            grid,
            stats: CoreStats::default(),
            last_stamp_ns: 0,
            map_version: 0,
            points: Vec::new(),
            hits: Vec::new(),
            movers: Vec::new(),
            mover_confirmer,
            mover_candidates: Vec::new(),
            mover_index: Vec::new(),
            mover_confirmed: Vec::new(),
            points_xy: Vec::new(),
            swept,
            confirmer,
            candidate_index: Vec::new(),
            candidates: Vec::new(),
            confirmed: Vec::new(),
            wall_heading,
            heading_points: Vec::new(),
            headers,
            observers: Vec::new(),
            last_match_ns: None,
            map_mount: None,
            map_turn: None,
            calibration_memory_s,
            mapping_pose_override: None,
            centroids,
            reject_window: RejectWindow::default(),
            reject_warnings: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CoreConfig {
        &self.cfg
    }

    /// The grid.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }

    /// The map as it is saved (map_server files, replay, eval): the grid exported with
    /// [`crate::MAP_CELL_VALUES`], with straight walls fitted and drawn in when `mapping.walls.enabled`
    /// (their offsets fitted through where the detections fell inside the cells, [`ogm::HitCentroids`]).
    /// Deterministic: the same grid gives the same array. The live shared-memory map is the grid itself
    /// (`grid().to_occupancy_array`), since fitting walls at the publish rate would cost a Pi too much.
    pub fn map_array(&self) -> ogm::OccupancyArray {
        let array = self.grid.to_occupancy_array(crate::MAP_CELL_VALUES);
        if self.cfg.mapping.walls.enabled {
            ogm::extract_walls_with(
                &array,
                &self.cfg.mapping.walls,
                &self.observers,
                Some(&self.centroids),
            )
            .map
        } else {
            array
        }
    }

    /// The filter.
    pub fn ekf(&self) -> &Ekf {
        &self.ekf
    }

    /// Counters.
    pub fn stats(&self) -> CoreStats {
        self.stats
    }

    /// The walls' directions as a heading reference: its anchors and what its windows did.
    pub fn wall_heading(&self) -> &ogm::WallHeading {
        &self.wall_heading
    }

    /// The online boresight-yaw estimate (its correction is added to the configured mount's yaw).
    pub fn boresight(&self) -> &ekf::BoresightEstimator {
        &self.boresight
    }

    /// The online angle-error estimate (its correction turns every detection before anything reads it).
    pub fn azimuth_calibration(&self) -> &ekf::AzimuthCalibrator {
        &self.azimuth
    }

    /// A warning when most of the detections that would have been mapped were seen in one frame only
    /// (`mapping.confirm`): false alarms are a few per frame, so this says the gate does not fit the board or
    /// the robot (points that jump between frames, a pose that does), not that the room is noisy.
    pub fn confirm_warning(&self) -> Option<String> {
        let (dropped, mapped) = (self.stats.detections_unconfirmed, self.stats.detections_mapped);
        (self.cfg.mapping.confirm.frames > 0 && dropped > 100 && dropped > mapped).then(|| {
            format!(
                "{dropped} of {} detections were not mapped because no detection of the {} frames before lay \
                 within {:.2} m + {:.0} % of their range (mapping.confirm): the points or the pose jump more \
                 than that between frames; widen mapping.confirm.gate_m, or set frames = 0",
                dropped + mapped,
                self.cfg.mapping.confirm.frames,
                self.cfg.mapping.confirm.gate_m,
                100.0 * self.cfg.mapping.confirm.gate_per_m
            )
        })
    }

    /// Every warning a run's end should log (none in a healthy run): [`Core::confirm_warning`];
    /// most movers overruled by the filter's velocity (the velocity fit is often wrong); the angle
    /// calibration held at its bound.
    pub fn summary_warnings(&self) -> Vec<String> {
        let mut out: Vec<String> = self.confirm_warning().into_iter().collect();
        let (overruled, moving) = (self.stats.movers_static_to_filter, self.stats.detections_moving);
        if overruled > 100 && overruled > moving {
            out.push(format!(
                "{overruled} detections the frame's velocity fit called moving were static under the filter's \
                 velocity and were mapped as static ({moving} stayed movers): the fit often finds its consensus \
                 among points that are not the walls, as on a board whose CFAR threshold is too low for the \
                 room (more false alarms than static points; raise cfarCfg's threshold in the radar .cfg)"
            ));
        }
        let a = &self.azimuth;
        let bound = a.config().max_correction;
        if a.config().enabled && a.stats().frames_used > 0 && a.offset(0.0).abs() >= bound - 1e-9 {
            out.push(format!(
                "the angle calibration is held at its bound ({:+.2}° at the boresight, \
                 azimuth_calibration.max_correction {bound}): the radar is turned farther than that from \
                 radar.mount.yaw_rad, or the robot slides sideways; measure the mount",
                a.correction_at_rad(0.0).to_degrees()
            ));
        }
        out
    }

    /// One line on the walls' directions as a heading reference, for summaries: the measurements fused and
    /// refused, and why the other windows measured nothing.
    pub fn wall_heading_summary(&self) -> String {
        let h = &self.wall_heading;
        if !h.config().enabled {
            return "wall heading off".into();
        }
        let s = h.stats();
        format!(
            "wall heading: {} fused, {} refused by the filter, from {} windows ({} with too few detections, {} \
             without a straight wall, {} settling a new direction; {} direction(s) held)",
            self.stats.wall_heading_fused,
            self.stats.wall_heading_rejected,
            s.windows,
            s.too_few_points,
            s.no_wall,
            s.settling,
            h.anchors_rad().len()
        )
    }

    /// One line on the boresight estimate, for summaries: the correction, its σ and the frames it used, or
    /// why there is none.
    pub fn boresight_summary(&self) -> String {
        let b = &self.boresight;
        let a = &self.azimuth;
        let angles = if a.config().enabled {
            let s = a.stats();
            format!(
                "; angle calibration {:+.2}° at the boresight, {:+.2}° / {:+.2}° at 45° left / right (σ {:.2}°) \
                 from {} frames driving, {} points ({} too slow, {} turning, {} too few points; {} points off \
                 the model)",
                a.correction_at_rad(0.0).to_degrees(),
                a.correction_at_rad(-std::f64::consts::FRAC_PI_4).to_degrees(),
                a.correction_at_rad(std::f64::consts::FRAC_PI_4).to_degrees(),
                a.sigma0().asin().to_degrees(),
                s.frames_used,
                s.points_used,
                s.too_slow,
                s.turning,
                s.too_few_points,
                s.points_gated
            )
        } else {
            String::new()
        };
        if !b.config().enabled {
            return format!("boresight estimate off{angles}");
        }
        let s = b.stats();
        format!(
            "boresight correction {:+.2}° (σ {:.2}°) from {} frames driving ({} too slow, {} turning, {} one-sided, \
             {} out of range){angles}",
            b.correction_rad().to_degrees(),
            b.sigma_rad().to_degrees(),
            s.used,
            s.too_slow,
            s.turning,
            s.one_sided,
            s.out_of_range + s.invalid
        )
    }

    /// The rejection warnings issued so far (each was also logged at WARN), oldest first, at most 64.
    pub fn reject_warnings(&self) -> &[RejectWarning] {
        &self.reject_warnings
    }

    /// Counts a radar packet in the rejection window; at the end of a window with over 10 % rejected, logs a
    /// WARN naming the first reason, its value and the likely cause. Driven by packet stamps, so replay
    /// warns where the live run did.
    fn watch_rejections(&mut self, stamp_ns: u64, rejected: Option<(RejectReason, &dyn Fn() -> String)>) {
        let w = &mut self.reject_window;
        let start = *w.start_ns.get_or_insert(stamp_ns);
        if stamp_ns.saturating_sub(start) >= REJECT_WINDOW_NS {
            self.close_reject_window();
            self.reject_window.start_ns = Some(stamp_ns);
        }
        let w = &mut self.reject_window;
        w.packets += 1;
        if let Some((reason, detail)) = rejected {
            w.rejected += 1;
            if w.first.is_none() {
                w.first = Some((reason, detail()));
            }
        }
    }

    /// Ends the current rejection window (warning if it must). [`Core::finish`] calls it for the last one.
    fn close_reject_window(&mut self) {
        let w = std::mem::take(&mut self.reject_window);
        if w.packets > 0
            && (w.rejected as f64) > REJECT_WARN_FRACTION * w.packets as f64
            && let Some((reason, detail)) = w.first
        {
            let warning = RejectWarning {
                packets: w.packets,
                rejected: w.rejected,
                reason,
                detail,
            };
            tracing::warn!(target: "radarmap::core", "{warning}");
            if self.reject_warnings.len() >= MAX_REJECT_WARNINGS {
                self.reject_warnings.remove(0);
            }
            self.reject_warnings.push(warning);
        }
    }

    /// End of input (replay, the end of a run): the last, possibly short, rejection window is judged too.
    pub fn finish(&mut self) {
        self.close_reject_window();
    }

    /// Increases whenever the map changes.
    pub fn map_version(&self) -> u64 {
        self.map_version
    }

    /// Applies one input.
    pub fn step(&mut self, input: &CoreInput) -> StepReport {
        let stamp = input.stamp_ns();
        if stamp < self.last_stamp_ns {
            self.stats.out_of_order += 1;
        }
        self.last_stamp_ns = self.last_stamp_ns.max(stamp);
        match input {
            CoreInput::Imu(sample) => self.step_imu(sample),
            CoreInput::Radar { stamp_ns, packet } => self.step_radar(*stamp_ns, packet),
        }
    }

    fn step_imu(&mut self, s: &bno055::Sample) -> StepReport {
        self.stats.imu_samples += 1;
        let t = s.stamp_ns;
        self.ekf.predict_to(t);
        let imu = &self.cfg.imu;
        // Outcomes stay typed: no formatting on the 100 Hz path.
        let yaw_outcome = (imu.use_yaw && s.calib.sys >= imu.min_sys_calibration)
            .then(|| self.ekf.update_yaw(t, f64::from(s.yaw_rad), imu.yaw_var_rad2));
        let yaw_rate_outcome = imu.use_yaw_rate.then(|| {
            self.ekf
                .update_yaw_rate(t, f64::from(s.yaw_rate_rps), imu.yaw_rate_var_rad2ps2)
        });
        StepReport::Imu {
            stamp_ns: t,
            yaw_outcome,
            yaw_rate_outcome,
        }
    }

    /// The integrity checks (`awr1843::integrity`, with `check_integrity` and the `.cfg`'s grids): the
    /// frame's layout and grids, and its header against the previous accepted frame's (frame number and
    /// cycle counter); the accepted frame's detections snapped to the grids, so that a corruption below the
    /// check's tolerance gives the same core input as the clean frame.
    fn admit(&mut self, frame: &FrameView<'_>) -> Result<Vec<Detection>, awr1843::IntegrityError> {
        let Some(q) = self.cfg.quantisation.filter(|_| self.cfg.check_integrity) else {
            return Ok(frame.detections().collect());
        };
        match frame
            .check_integrity(&q)
            .and_then(|()| self.headers.check(frame.header()))
        {
            Ok(_) => {
                self.headers.accept(frame.header());
                Ok(frame.canonical_detections(&q).collect())
            }
            Err(e) => {
                self.headers.reject(frame.header());
                Err(e)
            }
        }
    }

    /// Maps the next radar frame from `pose` (the robot's, map frame) rather than from the estimate (that
    /// frame only, whether it is mapped or not); the filter is not told. For developer tools that separate the mapper's errors from the pose's (the map
    /// the true trajectory gives); the daemon never calls it.
    #[doc(hidden)]
    pub fn map_next_frame_from(&mut self, pose: ekf::Pose2) {
        self.mapping_pose_override = Some(pose);
    }

    /// The sensor pose of a robot pose (the mount's lever arm and yaw).
    fn sensor_pose_of(&self, pose: ekf::Pose2) -> ogm::Pose2 {
        let (c, s) = (pose.yaw_rad.cos(), pose.yaw_rad.sin());
        ogm::Pose2 {
            x_m: pose.x_m + c * self.mount.x_m - s * self.mount.y_m,
            y_m: pose.y_m + s * self.mount.x_m + c * self.mount.y_m,
            yaw_rad: ekf::wrap_angle_rad(pose.yaw_rad + self.mount.yaw_rad),
        }
    }

    /// Whether a detection's Doppler is not a static point's under the filter's velocity before its frame
    /// (`velocity_radar_mps`), by more than the ego-velocity fit's inlier threshold. A frame's fit is wrong now
    /// and then (a hot board: three CFAR false alarms for every wall detection, and RANSAC's consensus can be
    /// among them), and the wall detections it then calls moving are where they were the frame before: they
    /// confirmed each other as movers and cleared the wall they lie on (thesis_box's hot member: 54 wall
    /// detections in 15 s). A walking person's Doppler is their own, and a standing one's is a static
    /// point's under either velocity.
    fn moves_against(&self, point: &RadarPoint, velocity_radar_mps: [f64; 2]) -> bool {
        let e = &self.cfg.ego_velocity;
        point
            .static_doppler_mps(velocity_radar_mps)
            .is_none_or(|expected| {
                (f64::from(point.doppler_mps) - expected).abs()
                    > e.inlier_threshold_bins * e.velocity_resolution_mps
            })
    }

    /// What the angle calibration in use turns the detections by at the boresight, counter-clockwise, rad
    /// (a negative shift in the TI's `Wx` turns them to the left); 0 with it off.
    fn calibration_turn_rad(&self) -> f64 {
        if self.azimuth.config().enabled {
            -self.azimuth.offset(0.0).asin()
        } else {
            0.0
        }
    }

    /// Scan-to-map matching of the frame's static detections (those the ego-velocity fit kept), fused into
    /// the filter as a robot pose at the frame's measurement time `t`.
    fn match_and_fuse(
        &mut self,
        t: u64,
        detections: &[Detection],
        ego: &Result<ekf::EgoVelocity, ekf::EgoVelocityError>,
    ) {
        let m = &self.cfg.mapping;
        let Ok(v) = ego else { return };
        let interval_ns = (m.scan_match.min_interval_s * 1e9) as u64;
        if self
            .last_match_ns
            .is_some_and(|last| t.saturating_sub(last) < interval_ns && t >= last)
        {
            return;
        }
        self.hits.clear();
        for (d, class) in detections.iter().zip(&v.classes) {
            if *class != PointClass::Inlier || !(d.z_m >= m.min_z_m && d.z_m <= m.max_z_m) {
                continue;
            }
            let range_xy = (d.x_m * d.x_m + d.y_m * d.y_m).sqrt();
            if range_xy.is_finite() && range_xy >= m.radar_model.min_range_m {
                self.hits.push(radar_hit(d, range_xy));
            }
        }
        let prior = self.sensor_pose_of(self.ekf.pose());
        self.last_match_ns = Some(t);
        let Some(found) = self.grid.match_scan(prior, &self.hits, &m.scan_match) else {
            self.stats.scan_match_skipped += 1;
            return;
        };
        // Back from the sensor to the robot: yaw first (less the mount the map was drawn with, and less what
        // the angle calibration in use turns the scan by beyond the one the map was drawn with), then the
        // lever arm.
        let map_mount_yaw = self.map_mount.map_or(self.mount.yaw_rad, |(_, m)| m);
        let turn_now = self.calibration_turn_rad();
        let map_turn = match self.map_turn {
            Some((_, c)) if self.calibration_memory_s > 0.0 => c,
            _ => turn_now,
        };
        let yaw = ekf::wrap_angle_rad(found.pose.yaw_rad - map_mount_yaw - (map_turn - turn_now));
        let (c, s) = (yaw.cos(), yaw.sin());
        let robot = [
            found.pose.x_m - (c * self.mount.x_m - s * self.mount.y_m),
            found.pose.y_m - (s * self.mount.x_m + c * self.mount.y_m),
            yaw,
        ];
        match self.ekf.update_pose(t, robot, found.covariance) {
            Ok(ekf::UpdateOutcome::Applied { .. } | ekf::UpdateOutcome::Forced { .. }) => {
                self.stats.scan_match_fused += 1
            }
            _ => self.stats.scan_match_skipped += 1,
        }
    }

    fn step_radar(&mut self, stamp_ns: u64, packet: &[u8]) -> StepReport {
        // (for this frame only, mapped or not)
        let pose_override = self.mapping_pose_override.take();
        let frame = match FrameView::parse(packet, self.cfg.max_packet_len) {
            Ok(f) => f,
            Err(e) => {
                self.stats.radar_rejected += 1;
                self.stats.rejected_by.add(RejectReason::Decode);
                let reason = e.to_string();
                self.watch_rejections(stamp_ns, Some((RejectReason::Decode, &|| reason.clone())));
                return StepReport::RadarRejected { stamp_ns, reason };
            }
        };
        let detections = match self.admit(&frame) {
            Ok(d) => d,
            Err(e) => {
                self.stats.radar_rejected += 1;
                self.stats.radar_corrupt += 1;
                let why = RejectReason::Integrity(e.check());
                self.stats.rejected_by.add(why);
                let reason = format!("integrity: {e}");
                self.watch_rejections(stamp_ns, Some((why, &|| reason.clone())));
                return StepReport::RadarRejected { stamp_ns, reason };
            }
        };
        self.watch_rejections(stamp_ns, None);
        self.stats.radar_frames += 1;
        let mut detections = detections;
        if !self.cfg.azimuth_table.is_empty() {
            for d in &mut detections {
                turn_detection(d, |w| table_wx(&self.cfg.azimuth_table, w));
            }
        }
        // The online angle calibration reads the angles as the board (and the table) gave them.
        self.reported_points.clear();
        if self.azimuth.config().enabled {
            self.reported_points.extend(detections.iter().map(radar_point));
            for d in &mut detections {
                turn_detection(d, |w| self.azimuth.correct(w));
            }
        }
        // Without the elevation antenna: the heights that make the slant range long (after the angle's
        // corrections, which keep the range).
        let excess_m = match self.cfg.quantisation {
            Some(q) if !q.elevation => self.cfg.two_tx_range_excess_bins * q.range_step_m,
            _ => 0.0,
        };
        self.points.clear();
        for d in &mut detections {
            let p = if excess_m > 0.0 && level_detection(d, excess_m) {
                levelled_point(d)
            } else {
                radar_point(d)
            };
            self.points.push(p);
        }
        let t = stamp_ns.saturating_sub(self.cfg.radar_latency_ns);
        let ego = self.ego.estimate(&self.points, u64::from(frame.frame_number()));
        let mut report = RadarReport {
            stamp_ns,
            frame_number: frame.frame_number(),
            time_cpu_cycles: frame.header().time_cpu_cycles,
            detections: Vec::new(),
            ego: Err(ekf::EgoVelocityError::TooFewPoints {
                valid: 0,
                required: 0,
            }),
            body_velocity: None,
            ekf_outcome: None,
            mapped: vec![false; detections.len()],
            cleared_as_mover: vec![false; detections.len()],
            sensor_pose: None,
            insert: None,
        };

        // Velocity into the filter, at the frame's measurement time.
        self.ekf.predict_to(t);
        // The radar's velocity by the filter before this frame: what tells a mover from a static point when
        // the frame's own fit is wrong (see `moves_against`).
        let prior = self.ekf.state();
        let prior_radar_velocity = self
            .mount
            .body_to_radar_velocity([prior.v_forward_mps, prior.v_lateral_mps], prior.yaw_rate_rps);
        let have_velocity = match &ego {
            Ok(v) => {
                let yaw_rate = prior.yaw_rate_rps;
                if !v.zero_velocity && v.method == ekf::EgoVelocityMethod::Ransac {
                    let configured = self.cfg.mount.to_mount();
                    self.boresight.observe(
                        v.velocity_radar_mps,
                        v.covariance_radar_m2ps2,
                        yaw_rate,
                        &configured,
                        ekf::side_counts(&self.points, &v.classes),
                    );
                    self.mount.yaw_rad =
                        ekf::wrap_angle_rad(configured.yaw_rad + self.boresight.correction_rad());
                }
                if !v.zero_velocity
                    && v.method == ekf::EgoVelocityMethod::Ransac
                    && self.azimuth.config().enabled
                {
                    let configured = self.cfg.mount.to_mount();
                    let speed = v.velocity_radar_mps[0].hypot(v.velocity_radar_mps[1]);
                    let direction = configured.body_to_radar_velocity([speed, 0.0], yaw_rate);
                    self.azimuth.observe(
                        &self.reported_points,
                        &v.classes,
                        speed,
                        direction,
                        yaw_rate,
                        self.cfg.ego_velocity.velocity_resolution_mps,
                    );
                }
                let body = v.to_body(yaw_rate, &self.mount);
                let outcome = self
                    .ekf
                    .update_body_velocity(t, body.velocity_mps, body.covariance_m2ps2);
                report.body_velocity = Some(body);
                report.ekf_outcome = Some(outcome);
                true
            }
            Err(_) => {
                self.stats.ego_refused += 1;
                false
            }
        };

        // Match the static detections against the map; the matched pose goes into the filter.
        if have_velocity && self.cfg.mapping.scan_match.enabled {
            self.match_and_fuse(t, &detections, &ego);
        }

        // Map the frame from the pose at its measurement time.
        let m = &self.cfg.mapping;
        let elevation = self.cfg.quantisation.is_some_and(|q| q.elevation);
        if have_velocity || m.map_without_velocity {
            let body = pose_override.unwrap_or_else(|| self.ekf.pose());
            let sensor_pose = self.sensor_pose_of(body);
            let footprint = (m.footprint_radius_m > 0.0).then(|| {
                self.swept.sweep(body.x_m, body.y_m, m.footprint_radius_m);
                self.grid
                    .clear_footprint(body.x_m, body.y_m, m.footprint_radius_m)
                    .free_updates
            });
            let classes = ego.as_ref().map(|v| v.classes.as_slice()).unwrap_or(&[]);
            self.hits.clear();
            self.movers.clear();
            self.mover_candidates.clear();
            self.mover_index.clear();
            self.points_xy.clear();
            self.candidate_index.clear();
            self.candidates.clear();
            let (cs, ss) = (sensor_pose.yaw_rad.cos(), sensor_pose.yaw_rad.sin());
            for (i, d) in detections.iter().enumerate() {
                let mut class = classes.get(i).copied().unwrap_or(PointClass::Unclassified);
                if m.only_static
                    && class == PointClass::Moving
                    && self
                        .points
                        .get(i)
                        .is_some_and(|p| !self.moves_against(p, prior_radar_velocity))
                {
                    // The frame's fit was wrong about this one: the filter's velocity says it is static.
                    self.stats.movers_static_to_filter += 1;
                    class = PointClass::Inlier;
                }
                let range_xy = (d.x_m * d.x_m + d.y_m * d.y_m).sqrt();
                let usable = d.z_m >= m.min_z_m
                    && d.z_m <= m.max_z_m
                    // (not "below": an SNR that does not compare passes, as it always has)
                    && d.snr_db.partial_cmp(&m.min_snr_db) != Some(std::cmp::Ordering::Less)
                    && range_xy.is_finite();
                // Sensor frame (x forward = TI y, y left = -TI x) to map.
                let (fx, fy) = (f64::from(d.y_m), f64::from(-d.x_m));
                let (px, py) = (
                    sensor_pose.x_m + cs * fx - ss * fy,
                    sensor_pose.y_m + ss * fx + cs * fy,
                );
                if m.only_static && class != PointClass::Inlier {
                    if matches!(class, PointClass::Moving | PointClass::Unclassified) {
                        self.stats.detections_moving += 1;
                    }
                    if class == PointClass::Moving && usable {
                        self.movers.push(radar_hit(d, range_xy));
                        self.mover_candidates.push(([px, py], f64::from(range_xy)));
                        self.mover_index.push(i);
                    }
                    continue;
                }
                if !usable {
                    continue;
                }
                // With the elevation antenna z is measured: what lies on the floor is floor clutter.
                if elevation && d.z_m <= m.floor_z_m {
                    self.stats.detections_floor += 1;
                    continue;
                }
                if footprint.is_some() && self.swept.contains(px, py) {
                    self.stats.detections_in_footprint += 1;
                    continue;
                }
                self.candidate_index.push(i);
                self.candidates.push(([px, py], f64::from(range_xy)));
            }
            self.confirmer.confirm(t, &self.candidates, &mut self.confirmed);
            // A mover clears only when a mover of the frames before lay near it: a CFAR false alarm's
            // Doppler is noise, so it is classed moving, and a hot board's dozen a frame, clearing around
            // themselves, erased the walls they fell near (the box's F1 on such a board 0.58 -> 0.96,
            // tests/quality.rs).
            self.mover_confirmer
                .confirm(t, &self.mover_candidates, &mut self.mover_confirmed);
            let before = self.movers.len();
            for (&i, &ok) in self.mover_index.iter().zip(&self.mover_confirmed) {
                if let Some(flag) = report.cleared_as_mover.get_mut(i) {
                    *flag = ok;
                }
            }
            let mut verdicts = self.mover_confirmed.iter();
            self.movers.retain(|_| verdicts.next().copied().unwrap_or(false));
            self.stats.movers_unconfirmed += (before - self.movers.len()) as u64;
            self.heading_points.clear();
            for ((&i, &([px, py], range_xy)), &ok) in self
                .candidate_index
                .iter()
                .zip(&self.candidates)
                .zip(&self.confirmed)
            {
                if !ok {
                    self.stats.detections_unconfirmed += 1;
                    continue;
                }
                let Some(d) = detections.get(i) else {
                    continue;
                };
                self.heading_points.push(([px, py], range_xy));
                if let Some(flag) = report.mapped.get_mut(i) {
                    *flag = true;
                }
                match m.sensor_model {
                    // (f32 -> f64 -> f32 is exact)
                    SensorModel::Radar => self.hits.push(radar_hit(d, range_xy as f32)),
                    SensorModel::Octomap => self.points_xy.push([px as f32, py as f32]),
                }
            }
            let stats = match m.sensor_model {
                SensorModel::Radar => {
                    // Movers first, so that the scan's own hits win over them (occupied wins, as
                    // within a scan).
                    let cleared = self
                        .grid
                        .clear_around_movers(sensor_pose, &self.movers, &m.radar_model);
                    let mut stats = self.grid.insert_radar_scan_with_centroids(
                        sensor_pose,
                        &self.hits,
                        &m.radar_model,
                        m.walls.enabled.then_some(&mut self.centroids),
                    );
                    stats.free_updates += cleared.free_updates;
                    stats
                }
                SensorModel::Octomap => self.grid.insert_scan_octomap(
                    [sensor_pose.x_m as f32, sensor_pose.y_m as f32],
                    &self.points_xy,
                    Some(m.octomap_max_range_m),
                ),
            };
            self.stats.detections_mapped += report.mapped.iter().filter(|&&b| b).count() as u64;
            let changed = (stats.occupied_updates + stats.free_updates + footprint.unwrap_or(0)) as u64;
            if changed > 0 {
                self.map_version += 1;
                self.stats.cell_updates += changed;
            }
            let here = [sensor_pose.x_m, sensor_pose.y_m];
            let moved = self
                .observers
                .last()
                .is_none_or(|p| (p[0] - here[0]).hypot(p[1] - here[1]) >= OBSERVER_STEP_M);
            if moved && here.iter().all(|v| v.is_finite()) {
                if self.observers.len() >= MAX_OBSERVERS {
                    let mut keep = false;
                    self.observers.retain(|_| {
                        keep = !keep;
                        keep
                    });
                }
                self.observers.push(here);
            }
            report.sensor_pose = Some(sensor_pose);
            report.insert = Some(stats);
            self.map_mount = Some(low_passed(
                self.map_mount,
                t,
                self.mount.yaw_rad,
                self.cfg.boresight.map_memory_s,
            ));
            let turn_now = self.calibration_turn_rad();
            self.map_turn = Some(low_passed(self.map_turn, t, turn_now, self.calibration_memory_s));
            // The walls' direction against the first walls': a yaw in the map frame, for the filter. What
            // turns the detections besides the heading: the mount, and the angle calibration's turn.
            let turn_rad = self.mount.yaw_rad + turn_now;
            if let Some(fix) = self.wall_heading.observe(t, &self.heading_points, turn_rad) {
                let yaw = ekf::wrap_angle_rad(body.yaw_rad + fix.correction_rad);
                match self.ekf.update_map_yaw(t, yaw, fix.sigma_rad * fix.sigma_rad) {
                    Ok(ekf::UpdateOutcome::Applied { .. } | ekf::UpdateOutcome::Forced { .. }) => {
                        self.stats.wall_heading_fused += 1
                    }
                    _ => self.stats.wall_heading_rejected += 1,
                }
            }
        }
        report.detections = detections;
        report.ego = ego;
        StepReport::Radar(Box::new(report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detection(x_m: f32, y_m: f32) -> Detection {
        let range_m = x_m.hypot(y_m);
        Detection {
            x_m,
            y_m,
            z_m: 0.0,
            doppler_mps: -0.1,
            snr_db: 20.0,
            noise_db: 60.0,
            range_m,
            azimuth_rad: x_m.atan2(y_m),
            elevation_rad: 0.0,
        }
    }

    /// A spot 0.3 m above a radar, on a side wall 0.8 m to its right and 0.5 m ahead: the 2-TX firmware's
    /// `y` puts it 8 cm further ahead; taking out its range excess brings it back, keeps `x` and the
    /// range, and gives the ego-velocity the height that makes up the slant range.
    #[test]
    fn levelling_takes_a_heights_range_excess_out_of_y_only() {
        let (x, y_true, dz) = (0.8f64, 0.5f64, 0.3f64);
        let slant = (x * x + y_true * y_true + dz * dz).sqrt();
        let y_reported = (slant * slant - x * x).sqrt();
        assert!(y_reported - y_true > 0.07, "{y_reported}");
        let mut d = detection(x as f32, y_reported as f32);
        let excess = slant - x.hypot(y_true);
        assert!(level_detection(&mut d, excess));
        assert!((f64::from(d.y_m) - y_true).abs() < 1e-5, "{d:?}");
        assert_eq!(d.x_m, x as f32);
        assert_eq!(d.z_m, 0.0);
        assert!((f64::from(d.range_m) - slant).abs() < 1e-5);
        assert!((f64::from(d.azimuth_rad) - x.atan2(y_true)).abs() < 1e-5);
        let p = levelled_point(&d);
        assert!((f64::from(p.z_m) - dz).abs() < 1e-3, "{p:?}");
        // The ego-velocity's direction: the horizontal components over the slant range, so a static
        // point's Doppler, which carries cos(elevation), is what the direction predicts.
        let [ahead_m, left_m, up_m] = p.position_radar_m();
        let r = (ahead_m * ahead_m + left_m * left_m + up_m * up_m).sqrt();
        assert!((r - slant).abs() < 1e-5);
        assert!((ahead_m / r - y_true / slant).abs() < 1e-5);
    }

    /// What no height can explain is left as reported: a point at the edge of the field of view whose
    /// `|x|` is beyond the reduced range, and a point with a measured height; a point on the boresight
    /// loses exactly the excess.
    #[test]
    fn levelling_leaves_what_it_cannot_explain() {
        let mut edge = detection(0.99, 0.05);
        let before = edge;
        assert!(!level_detection(&mut edge, 0.02));
        assert_eq!(edge, before);
        let mut high = detection(0.5, 1.0);
        high.z_m = 0.2;
        let before = high;
        assert!(!level_detection(&mut high, 0.02));
        assert_eq!(high, before);
        let mut ahead = detection(0.0, 2.0);
        assert!(level_detection(&mut ahead, 0.02));
        assert!((ahead.y_m - 1.98).abs() < 1e-6);
    }
}
