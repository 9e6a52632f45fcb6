//! The channels of a radarmap log, their schemas, and how each [`RecordEvent`] becomes message bytes (and
//! how the raw inputs and the grid come back).
//!
//! | topic | schema | encoding | content |
//! |---|---|---|---|
//! | `/radarmap/config` | `radarmap.Config` | json | the config TOML and the radar `.cfg`, once per segment |
//! | `/radar/raw` | `radarmap.RadarRaw` | json | one data-port packet (base64), seq, frame number, CPU cycles |
//! | `/radar/cli` | `radarmap.CliExchange` | json | one CLI line and the board's answer |
//! | `/imu/raw` | `radarmap.ImuRaw` | json | one `bno055::Sample`, every field, bit-exact, seq |
//! | `/radar/points` | `foxglove.PointCloud` | protobuf | detections in the `radar` frame (REP 103) |
//! | `/radar/ego_velocity` | `radarmap.EgoVelocity` | json | estimate, covariance, inlier flags, or why none |
//! | `/pose` | `foxglove.PoseInFrame` | protobuf | EKF pose in `map` |
//! | `/pose/state` | `radarmap.PoseState` | json | pose, velocities and covariance |
//! | `/tf` | `foxglove.FrameTransform` | protobuf | `map`→`base_link` (each pose), `base_link`→`radar` (mount) |
//! | `/map` | `foxglove.Grid` | protobuf | occupancy grid, one INT8 field `occupancy` (-1 unknown, 0..100) |
//! | `/control` | `radarmap.DriveCommand` | json | one control tick |
//! | `/diagnostics` | `radarmap.Diagnostics` | json | counters, rates, device states |
//! | `/log` | `foxglove.Log` | protobuf | log lines |
//!
//! Floats of the raw IMU samples are written as the `f64` widening of the `f32` (shortest round-trip form),
//! so reading them back as `f64` and narrowing gives the same bits; non-finite values are written as the
//! strings `"NaN"`, `"inf"`, `"-inf"`.

use std::fmt;

use foxglove::messages::{
    FrameTransform, Grid, Log, PackedElementField, Pose, PoseInFrame, Quaternion, Timestamp, Vector2,
    Vector3, log::Level, packed_element_field::NumericType,
};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{LogLevel, PoseRecord, RecordEvent};
use crate::core::MountConfig;

/// Topic of the recorded configuration.
pub const TOPIC_CONFIG: &str = "/radarmap/config";
/// Topic of the raw radar packets.
pub const TOPIC_RADAR_RAW: &str = "/radar/raw";
/// Topic of the raw CLI exchange.
pub const TOPIC_RADAR_CLI: &str = "/radar/cli";
/// Topic of the raw IMU samples.
pub const TOPIC_IMU_RAW: &str = "/imu/raw";
/// Topic of the detections.
pub const TOPIC_POINTS: &str = "/radar/points";
/// Topic of the ego-velocity estimates.
pub const TOPIC_EGO: &str = "/radar/ego_velocity";
/// Topic of the pose.
pub const TOPIC_POSE: &str = "/pose";
/// Topic of the full filter state.
pub const TOPIC_POSE_STATE: &str = "/pose/state";
/// Topic of the transforms.
pub const TOPIC_TF: &str = "/tf";
/// Topic of the grid.
pub const TOPIC_MAP: &str = "/map";
/// Topic of the control ticks.
pub const TOPIC_CONTROL: &str = "/control";
/// Topic of the diagnostics.
pub const TOPIC_DIAGNOSTICS: &str = "/diagnostics";
/// Topic of the log lines.
pub const TOPIC_LOG: &str = "/log";

/// Frame of the map.
pub const FRAME_MAP: &str = "map";
/// Frame of the robot body.
pub const FRAME_BASE: &str = "base_link";
/// Frame of the radar (REP 103: x along the boresight, y left, z up).
pub const FRAME_RADAR: &str = "radar";

/// One channel of the log: index into [`CHANNELS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Ch {
    Config = 0,
    RadarRaw,
    RadarCli,
    ImuRaw,
    Points,
    Ego,
    Pose,
    PoseState,
    Tf,
    Map,
    Control,
    Diagnostics,
    Log,
}

/// Every channel, in [`Ch`] order.
pub const CHANNELS: [Ch; 13] = [
    Ch::Config,
    Ch::RadarRaw,
    Ch::RadarCli,
    Ch::ImuRaw,
    Ch::Points,
    Ch::Ego,
    Ch::Pose,
    Ch::PoseState,
    Ch::Tf,
    Ch::Map,
    Ch::Control,
    Ch::Diagnostics,
    Ch::Log,
];

/// A schema as written into the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaDef {
    /// Schema name (`foxglove.Grid`, `radarmap.ImuRaw`, ...).
    pub name: String,
    /// `protobuf` or `jsonschema`.
    pub encoding: String,
    /// FileDescriptorSet or JSON schema text.
    pub data: Vec<u8>,
    /// `protobuf` or `json`.
    pub message_encoding: String,
}

fn foxglove_schema<T: foxglove::Encode>() -> SchemaDef {
    let (name, encoding, data) = match T::get_schema() {
        Some(s) => (s.name, s.encoding, s.data.into_owned()),
        None => (String::new(), String::new(), Vec::new()),
    };
    SchemaDef {
        name,
        encoding,
        data,
        message_encoding: T::get_message_encoding(),
    }
}

fn json_schema(name: &str, properties: serde_json::Value) -> SchemaDef {
    let doc = serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": name,
        "type": "object",
        "properties": properties,
    });
    SchemaDef {
        name: name.to_string(),
        encoding: "jsonschema".into(),
        data: doc.to_string().into_bytes(),
        message_encoding: "json".into(),
    }
}

impl Ch {
    /// The topic.
    pub fn topic(self) -> &'static str {
        match self {
            Ch::Config => TOPIC_CONFIG,
            Ch::RadarRaw => TOPIC_RADAR_RAW,
            Ch::RadarCli => TOPIC_RADAR_CLI,
            Ch::ImuRaw => TOPIC_IMU_RAW,
            Ch::Points => TOPIC_POINTS,
            Ch::Ego => TOPIC_EGO,
            Ch::Pose => TOPIC_POSE,
            Ch::PoseState => TOPIC_POSE_STATE,
            Ch::Tf => TOPIC_TF,
            Ch::Map => TOPIC_MAP,
            Ch::Control => TOPIC_CONTROL,
            Ch::Diagnostics => TOPIC_DIAGNOSTICS,
            Ch::Log => TOPIC_LOG,
        }
    }

    /// The schema.
    pub fn schema(self) -> SchemaDef {
        use serde_json::json;
        let num = json!({"type": "number"});
        let int = json!({"type": "integer"});
        let s = json!({"type": "string"});
        let f = json!({"type": ["number", "string"]});
        let v3 = json!({"type": "array", "items": f, "minItems": 3, "maxItems": 3});
        match self {
            Ch::Config => json_schema(
                "radarmap.Config",
                json!({"run_id": s, "segment_index": int, "config_toml": s, "radar_cfg": s,
                       "version": s, "azimuth_start": s}),
            ),
            Ch::RadarRaw => json_schema(
                "radarmap.RadarRaw",
                json!({"seq": int, "stamp_ns": int, "frame_number": int, "time_cpu_cycles": int,
                       "len": int, "data": {"type": "string", "contentEncoding": "base64"}}),
            ),
            Ch::RadarCli => json_schema(
                "radarmap.CliExchange",
                json!({"stamp_ns": int, "sent": s, "reply": s, "ok": {"type": "boolean"}}),
            ),
            Ch::ImuRaw => json_schema(
                "radarmap.ImuRaw",
                json!({"seq": int, "stamp_ns": int, "gyro_rps": v3, "euler_rad": v3,
                       "quat_wxyz": {"type": "array", "items": f, "minItems": 4, "maxItems": 4},
                       "lin_accel_mps2": v3, "gravity_mps2": v3, "temp_c": int,
                       "calib": {"type": "object", "properties": {"sys": int, "gyro": int, "accel": int, "mag": int}},
                       "yaw_rad": f, "yaw_rate_rps": f}),
            ),
            Ch::Points => foxglove_schema::<foxglove::messages::PointCloud>(),
            Ch::Ego => json_schema(
                "radarmap.EgoVelocity",
                json!({"stamp_ns": int, "frame_number": int, "ok": {"type": "boolean"},
                       "error": s, "velocity_radar_mps": {"type": "array", "items": num},
                       "covariance_radar_m2ps2": {"type": "array", "items": num},
                       "valid_count": int, "inlier_count": int, "zero_velocity": {"type": "boolean"},
                       "condition_number": num, "rms_residual_mps": num, "method": s,
                       "classes": {"type": "array", "items": int}}),
            ),
            Ch::Pose => foxglove_schema::<PoseInFrame>(),
            Ch::PoseState => json_schema(
                "radarmap.PoseState",
                json!({"stamp_ns": int, "x_m": num, "y_m": num, "yaw_rad": num, "v_forward_mps": num,
                       "v_lateral_mps": num, "yaw_rate_rps": num,
                       "covariance": {"type": "array", "items": num}}),
            ),
            Ch::Tf => foxglove_schema::<FrameTransform>(),
            Ch::Map => foxglove_schema::<Grid>(),
            Ch::Control => json_schema("radarmap.DriveCommand", json!({"stamp_ns": int})),
            Ch::Diagnostics => json_schema(
                "radarmap.Diagnostics",
                json!({"stamp_ns": int, "radar_state": s, "imu_state": s, "radar_hz": num, "imu_hz": num}),
            ),
            Ch::Log => foxglove_schema::<Log>(),
        }
    }

    /// The channel of a topic.
    pub fn from_topic(topic: &str) -> Option<Ch> {
        CHANNELS.iter().copied().find(|c| c.topic() == topic)
    }
}

// ------------------------------------------------------------------------------------------- floats

/// An `f32` that survives JSON bit for bit (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ExactF32(pub f32);

impl Serialize for ExactF32 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(f64::from(v))
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

struct ExactF32Visitor;

impl serde::de::Visitor<'_> for ExactF32Visitor {
    type Value = ExactF32;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a number or \"NaN\", \"inf\", \"-inf\"")
    }
    fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<ExactF32, E> {
        Ok(ExactF32(v as f32))
    }
    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ExactF32, E> {
        Ok(ExactF32(v as f32))
    }
    fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ExactF32, E> {
        Ok(ExactF32(v as f32))
    }
    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ExactF32, E> {
        match v {
            "NaN" => Ok(ExactF32(f32::NAN)),
            "inf" => Ok(ExactF32(f32::INFINITY)),
            "-inf" => Ok(ExactF32(f32::NEG_INFINITY)),
            other => Err(E::invalid_value(serde::de::Unexpected::Str(other), &self)),
        }
    }
    fn visit_unit<E: serde::de::Error>(self) -> Result<ExactF32, E> {
        Ok(ExactF32(f32::NAN))
    }
}

impl<'de> Deserialize<'de> for ExactF32 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<ExactF32, D::Error> {
        d.deserialize_any(ExactF32Visitor)
    }
}

fn ex3(v: [f32; 3]) -> [ExactF32; 3] {
    v.map(ExactF32)
}

fn un3(v: [ExactF32; 3]) -> [f32; 3] {
    v.map(|x| x.0)
}

// ------------------------------------------------------------------------------------------- base64

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with padding.
pub fn base64_encode(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk.first().copied().unwrap_or(0),
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        let sym = |shift: u32| char::from(B64[((n >> shift) & 63) as usize]);
        out.push(sym(18));
        out.push(sym(12));
        out.push(if chunk.len() > 1 { sym(6) } else { '=' });
        out.push(if chunk.len() > 2 { sym(0) } else { '=' });
    }
    out
}

/// Symbol values of standard base64 (`INVALID` for anything else).
const B64_INVALID: u8 = 0xff;
const B64_VALUES: [u8; 256] = {
    let mut t = [B64_INVALID; 256];
    let mut i = 0;
    while i < 64 {
        t[B64[i] as usize] = i as u8;
        i += 1;
    }
    t
};

/// Decodes standard base64 (padding optional); `None` on a bad symbol.
pub fn base64_decode(text: &str) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    base64_decode_into(text.as_bytes(), &mut out).then_some(out)
}

/// Decodes standard base64 (padding optional) into `out` (cleared first); false on a bad symbol or length.
/// Table-driven, four symbols at a time: the replay decodes every radar packet with it.
pub fn base64_decode_into(text: &[u8], out: &mut Vec<u8>) -> bool {
    out.clear();
    let mut t = text;
    while let Some((&b'=', rest)) = t.split_last() {
        t = rest;
    }
    out.reserve(t.len() / 4 * 3 + 2);
    let mut quads = t.chunks_exact(4);
    for q in &mut quads {
        let v = [
            B64_VALUES[q[0] as usize],
            B64_VALUES[q[1] as usize],
            B64_VALUES[q[2] as usize],
            B64_VALUES[q[3] as usize],
        ];
        if (v[0] | v[1] | v[2] | v[3]) & 0xc0 != 0 {
            return false;
        }
        let n = (u32::from(v[0]) << 18) | (u32::from(v[1]) << 12) | (u32::from(v[2]) << 6) | u32::from(v[3]);
        out.extend_from_slice(&[(n >> 16) as u8, (n >> 8) as u8, n as u8]);
    }
    let rest = quads.remainder();
    let mut n = 0u32;
    for (i, &c) in rest.iter().enumerate() {
        let v = B64_VALUES[c as usize];
        if v & 0xc0 != 0 {
            return false;
        }
        n |= u32::from(v) << (18 - 6 * i as u32);
    }
    match rest.len() {
        0 => {}
        2 => out.push((n >> 16) as u8),
        3 => out.extend_from_slice(&[(n >> 16) as u8, (n >> 8) as u8]),
        _ => return false,
    }
    true
}

// ------------------------------------------------------------------------------------------- messages

/// `/radarmap/config`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigMsg {
    /// Identifies one recorder run (all its segments share it).
    pub run_id: String,
    /// Segment number within the run, from 0.
    pub segment_index: u32,
    /// The radarmap config file's text.
    pub config_toml: String,
    /// The radar `.cfg` text.
    pub radar_cfg: String,
    /// radarmap version that wrote the log.
    pub version: String,
    /// The angle calibration the run started from (`radar.calibration_file`, TOML); empty: from nothing.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub azimuth_start: String,
}

/// `/radar/raw`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadarRawMsg {
    /// Order in which the core consumed the input.
    pub seq: u64,
    /// Host monotonic stamp of the packet's last byte, ns.
    pub stamp_ns: u64,
    /// The radar's frame number (from the packet header; absent if the header is unreadable).
    pub frame_number: Option<u32>,
    /// The radar's CPU cycle counter at the frame (200 MHz).
    pub time_cpu_cycles: Option<u32>,
    /// Packet length, bytes.
    pub len: u32,
    /// The packet, base64.
    pub data: String,
}

/// The fields of `/radar/raw` that replay needs, borrowed from the message bytes (the base64 text is not
/// copied; the other fields are skipped).
#[derive(Debug, Deserialize)]
pub struct RadarRawView<'a> {
    /// Order in which the core consumed the input.
    pub seq: u64,
    /// Host monotonic stamp, ns.
    pub stamp_ns: u64,
    /// The packet, base64 (borrowed unless the writer escaped characters).
    #[serde(borrow)]
    pub data: std::borrow::Cow<'a, str>,
}

/// The calibration status of an IMU sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibMsg {
    pub sys: u8,
    pub gyro: u8,
    pub accel: u8,
    pub mag: u8,
}

/// `/imu/raw`: every field of a `bno055::Sample`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuRawMsg {
    pub seq: u64,
    pub stamp_ns: u64,
    pub gyro_rps: [ExactF32; 3],
    pub euler_rad: [ExactF32; 3],
    pub quat_wxyz: [ExactF32; 4],
    pub lin_accel_mps2: [ExactF32; 3],
    pub gravity_mps2: [ExactF32; 3],
    pub temp_c: i8,
    pub calib: CalibMsg,
    pub yaw_rad: ExactF32,
    pub yaw_rate_rps: ExactF32,
}

impl ImuRawMsg {
    /// From a sample.
    pub fn new(seq: u64, s: &bno055::Sample) -> Self {
        ImuRawMsg {
            seq,
            stamp_ns: s.stamp_ns,
            gyro_rps: ex3(s.gyro_rps),
            euler_rad: ex3(s.euler_rad),
            quat_wxyz: s.quat_wxyz.map(ExactF32),
            lin_accel_mps2: ex3(s.lin_accel_mps2),
            gravity_mps2: ex3(s.gravity_mps2),
            temp_c: s.temp_c,
            calib: CalibMsg {
                sys: s.calib.sys,
                gyro: s.calib.gyro,
                accel: s.calib.accel,
                mag: s.calib.mag,
            },
            yaw_rad: ExactF32(s.yaw_rad),
            yaw_rate_rps: ExactF32(s.yaw_rate_rps),
        }
    }

    /// Back to the sample.
    pub fn to_sample(&self) -> bno055::Sample {
        bno055::Sample {
            stamp_ns: self.stamp_ns,
            gyro_rps: un3(self.gyro_rps),
            euler_rad: un3(self.euler_rad),
            quat_wxyz: self.quat_wxyz.map(|x| x.0),
            lin_accel_mps2: un3(self.lin_accel_mps2),
            gravity_mps2: un3(self.gravity_mps2),
            temp_c: self.temp_c,
            calib: bno055::CalibStatus {
                sys: self.calib.sys,
                gyro: self.calib.gyro,
                accel: self.calib.accel,
                mag: self.calib.mag,
            },
            yaw_rad: self.yaw_rad.0,
            yaw_rate_rps: self.yaw_rate_rps.0,
        }
    }
}

/// Stamp as a Foxglove timestamp (seconds and nanoseconds of the monotonic clock).
pub fn timestamp(stamp_ns: u64) -> Timestamp {
    let sec = u32::try_from(stamp_ns / 1_000_000_000).unwrap_or(u32::MAX);
    let nsec = (stamp_ns % 1_000_000_000) as u32;
    Timestamp::new_checked(sec, nsec).unwrap_or(Timestamp::MAX)
}

fn yaw_quat(yaw_rad: f64) -> Quaternion {
    let h = 0.5 * yaw_rad;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: h.sin(),
        w: h.cos(),
    }
}

fn field(name: &str, offset: u32, t: NumericType) -> PackedElementField {
    PackedElementField {
        name: name.into(),
        offset,
        r#type: t as i32,
    }
}

/// Bytes per point on `/radar/points`: x y z doppler snr noise (f32), class, mapped (u8), 2 pad.
pub const POINT_STRIDE: u32 = 28;

fn class_code(c: ekf::PointClass) -> u8 {
    match c {
        ekf::PointClass::Filtered => 0,
        ekf::PointClass::Inlier => 1,
        ekf::PointClass::Moving => 2,
        ekf::PointClass::Unclassified => 3,
    }
}

/// The transform `base_link`→`radar`.
pub fn mount_transform(stamp_ns: u64, mount: &MountConfig) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(stamp_ns)),
        parent_frame_id: FRAME_BASE.into(),
        child_frame_id: FRAME_RADAR.into(),
        translation: Some(Vector3 {
            x: mount.x_m,
            y: mount.y_m,
            z: mount.z_m,
        }),
        rotation: Some(yaw_quat(mount.yaw_rad)),
    }
}

/// The transform `map`→`base_link` of a pose.
pub fn pose_transform(p: &PoseRecord) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(p.stamp_ns)),
        parent_frame_id: FRAME_MAP.into(),
        child_frame_id: FRAME_BASE.into(),
        translation: Some(Vector3 {
            x: p.x_m,
            y: p.y_m,
            z: 0.0,
        }),
        rotation: Some(yaw_quat(p.yaw_rad)),
    }
}

/// A grid as `foxglove.Grid` in `map`.
pub fn grid_message(stamp_ns: u64, map: &ogm::OccupancyArray) -> Grid {
    Grid {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: FRAME_MAP.into(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: map.origin_x_m,
                y: map.origin_y_m,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        column_count: map.width,
        cell_size: Some(Vector2 {
            x: map.resolution_m,
            y: map.resolution_m,
        }),
        row_stride: map.width,
        cell_stride: 1,
        fields: vec![field("occupancy", 0, NumericType::Int8)],
        data: foxglove::bytes::Bytes::from(map.data.iter().map(|&v| v as u8).collect::<Vec<u8>>()),
    }
}

/// Why a `/map` message is not a radarmap grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridDecodeError {
    #[error("not a foxglove.Grid protobuf: {0}")]
    Protobuf(String),
    #[error("field `{0}` is missing")]
    Missing(&'static str),
    #[error(
        "layout is not one INT8 cell per byte (row_stride {row_stride}, cell_stride {cell_stride}, columns {columns})"
    )]
    Layout {
        row_stride: u32,
        cell_stride: u32,
        columns: u32,
    },
    #[error("data length {len} is not a multiple of row_stride {row_stride}")]
    Length { len: usize, row_stride: u32 },
}

/// A `/map` message back to the array (the inverse of [`grid_message`]).
pub fn decode_grid(bytes: &[u8]) -> Result<ogm::OccupancyArray, GridDecodeError> {
    use foxglove::Decode as _;
    let g = Grid::decode(bytes).map_err(|e| GridDecodeError::Protobuf(e.to_string()))?;
    let pos = g
        .pose
        .and_then(|p| p.position)
        .ok_or(GridDecodeError::Missing("pose.position"))?;
    let cell = g.cell_size.ok_or(GridDecodeError::Missing("cell_size"))?;
    if g.cell_stride != 1 || g.row_stride != g.column_count {
        return Err(GridDecodeError::Layout {
            row_stride: g.row_stride,
            cell_stride: g.cell_stride,
            columns: g.column_count,
        });
    }
    let height = if g.row_stride == 0 {
        0
    } else {
        if g.data.len() % g.row_stride as usize != 0 {
            return Err(GridDecodeError::Length {
                len: g.data.len(),
                row_stride: g.row_stride,
            });
        }
        (g.data.len() / g.row_stride as usize) as u32
    };
    Ok(ogm::OccupancyArray {
        width: g.column_count,
        height,
        resolution_m: cell.x,
        origin_x_m: pos.x,
        origin_y_m: pos.y,
        data: g.data.iter().map(|&b| b as i8).collect(),
    })
}

fn level(l: LogLevel) -> Level {
    match l {
        LogLevel::Debug => Level::Debug,
        LogLevel::Info => Level::Info,
        LogLevel::Warning => Level::Warning,
        LogLevel::Error => Level::Error,
        LogLevel::Fatal => Level::Fatal,
    }
}

/// Why an event could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error("{topic}: JSON: {source}")]
    Json {
        topic: &'static str,
        source: serde_json::Error,
    },
    #[error("{topic}: protobuf: {message}")]
    Protobuf { topic: &'static str, message: String },
}

fn json<T: Serialize>(ch: Ch, v: &T, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    serde_json::to_writer(out, v).map_err(|source| EncodeError::Json {
        topic: ch.topic(),
        source,
    })
}

fn proto<T: foxglove::Encode>(ch: Ch, v: &T, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    v.encode(out).map_err(|e| EncodeError::Protobuf {
        topic: ch.topic(),
        message: e.to_string(),
    })
}

/// Reads the frame number and CPU cycle counter from a packet header, if it has one.
pub fn packet_header_stamps(packet: &[u8]) -> (Option<u32>, Option<u32>) {
    use awr1843::wire::{MAGIC, field};
    let word = |r: std::ops::Range<usize>| {
        packet
            .get(r)
            .and_then(|b| <[u8; 4]>::try_from(b).ok())
            .map(u32::from_le_bytes)
    };
    if packet.get(field::MAGIC) != Some(&MAGIC[..]) {
        return (None, None);
    }
    (word(field::FRAME_NUMBER), word(field::TIME_CPU_CYCLES))
}

/// One message to write: channel, log time, bytes.
pub struct Encoded {
    /// The channel.
    pub ch: Ch,
    /// Log time (host monotonic), ns.
    pub log_time_ns: u64,
}

/// Encodes an event into `out` (cleared first) and says where it goes. `Pose` events give two messages:
/// call [`encode_pose_state`] and [`encode_transform`] for the `/pose/state` and `/tf` ones.
pub fn encode_event(ev: &RecordEvent, out: &mut Vec<u8>) -> Result<Encoded, EncodeError> {
    out.clear();
    let (ch, t) = match ev {
        RecordEvent::RadarRaw {
            seq,
            stamp_ns,
            packet,
        } => {
            let (frame_number, time_cpu_cycles) = packet_header_stamps(packet);
            let m = RadarRawMsg {
                seq: *seq,
                stamp_ns: *stamp_ns,
                frame_number,
                time_cpu_cycles,
                len: packet.len() as u32,
                data: base64_encode(packet),
            };
            json(Ch::RadarRaw, &m, out)?;
            (Ch::RadarRaw, *stamp_ns)
        }
        RecordEvent::ImuRaw { seq, sample } => {
            json(Ch::ImuRaw, &ImuRawMsg::new(*seq, sample), out)?;
            (Ch::ImuRaw, sample.stamp_ns)
        }
        RecordEvent::CliExchange {
            stamp_ns,
            sent,
            reply,
            ok,
        } => {
            let m = serde_json::json!({"stamp_ns": stamp_ns, "sent": sent, "reply": reply, "ok": ok});
            json(Ch::RadarCli, &m, out)?;
            (Ch::RadarCli, *stamp_ns)
        }
        RecordEvent::Detections {
            stamp_ns,
            frame_number: _,
            detections,
            classes,
            mapped,
        } => {
            let mut data = Vec::with_capacity(detections.len() * POINT_STRIDE as usize);
            for (i, d) in detections.iter().enumerate() {
                // TI sensor frame (x right, y boresight) to REP 103 (x boresight, y left).
                for v in [d.y_m, -d.x_m, d.z_m, d.doppler_mps, d.snr_db, d.noise_db] {
                    data.extend_from_slice(&v.to_le_bytes());
                }
                data.push(classes.get(i).copied().map_or(255, class_code));
                data.push(u8::from(mapped.get(i).copied().unwrap_or(false)));
                data.extend_from_slice(&[0, 0]);
            }
            let m = foxglove::messages::PointCloud {
                timestamp: Some(timestamp(*stamp_ns)),
                frame_id: FRAME_RADAR.into(),
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                    }),
                    orientation: Some(Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                        w: 1.0,
                    }),
                }),
                point_stride: POINT_STRIDE,
                fields: vec![
                    field("x", 0, NumericType::Float32),
                    field("y", 4, NumericType::Float32),
                    field("z", 8, NumericType::Float32),
                    field("doppler", 12, NumericType::Float32),
                    field("snr", 16, NumericType::Float32),
                    field("noise", 20, NumericType::Float32),
                    field("class", 24, NumericType::Uint8),
                    field("mapped", 25, NumericType::Uint8),
                ],
                data: foxglove::bytes::Bytes::from(data),
            };
            proto(Ch::Points, &m, out)?;
            (Ch::Points, *stamp_ns)
        }
        RecordEvent::EgoVelocity {
            stamp_ns,
            frame_number,
            result,
        } => {
            let m = match result {
                Ok(v) => serde_json::json!({
                    "stamp_ns": stamp_ns, "frame_number": frame_number, "ok": true,
                    "velocity_radar_mps": v.velocity_radar_mps,
                    "covariance_radar_m2ps2": [v.covariance_radar_m2ps2[0][0], v.covariance_radar_m2ps2[0][1],
                                               v.covariance_radar_m2ps2[1][0], v.covariance_radar_m2ps2[1][1]],
                    "valid_count": v.valid_count, "inlier_count": v.inlier_count,
                    "zero_velocity": v.zero_velocity, "condition_number": v.condition_number,
                    "rms_residual_mps": v.rms_residual_mps, "method": v.method,
                    "classes": v.classes.iter().map(|&c| class_code(c)).collect::<Vec<u8>>(),
                }),
                Err(e) => serde_json::json!({
                    "stamp_ns": stamp_ns, "frame_number": frame_number, "ok": false, "error": e,
                }),
            };
            json(Ch::Ego, &m, out)?;
            (Ch::Ego, *stamp_ns)
        }
        RecordEvent::Pose(p) => {
            let m = PoseInFrame {
                timestamp: Some(timestamp(p.stamp_ns)),
                frame_id: FRAME_MAP.into(),
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: p.x_m,
                        y: p.y_m,
                        z: 0.0,
                    }),
                    orientation: Some(yaw_quat(p.yaw_rad)),
                }),
            };
            proto(Ch::Pose, &m, out)?;
            (Ch::Pose, p.stamp_ns)
        }
        RecordEvent::Grid { stamp_ns, map } => {
            proto(Ch::Map, &grid_message(*stamp_ns, map), out)?;
            (Ch::Map, *stamp_ns)
        }
        RecordEvent::Control(cmd) => {
            json(Ch::Control, cmd, out)?;
            (Ch::Control, cmd.stamp_ns)
        }
        RecordEvent::Diagnostics { stamp_ns, status } => {
            let mut v = serde_json::to_value(status).map_err(|source| EncodeError::Json {
                topic: Ch::Diagnostics.topic(),
                source,
            })?;
            if let Some(o) = v.as_object_mut() {
                o.insert("stamp_ns".into(), serde_json::Value::from(*stamp_ns));
            }
            json(Ch::Diagnostics, &v, out)?;
            (Ch::Diagnostics, *stamp_ns)
        }
        RecordEvent::Log {
            stamp_ns,
            level: l,
            target,
            message,
        } => {
            let m = Log {
                timestamp: Some(timestamp(*stamp_ns)),
                level: level(*l) as i32,
                message: message.clone(),
                name: target.clone(),
                file: String::new(),
                line: 0,
            };
            proto(Ch::Log, &m, out)?;
            (Ch::Log, *stamp_ns)
        }
    };
    Ok(Encoded { ch, log_time_ns: t })
}

/// The `/pose/state` JSON of a pose.
pub fn encode_pose_state(p: &PoseRecord, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    out.clear();
    json(Ch::PoseState, p, out)
}

/// A transform as `/tf` bytes.
pub fn encode_transform(t: &FrameTransform, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    out.clear();
    proto(Ch::Tf, t, out)
}

/// A grid as `/map` bytes.
pub fn encode_grid(stamp_ns: u64, map: &ogm::OccupancyArray, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    out.clear();
    proto(Ch::Map, &grid_message(stamp_ns, map), out)
}

/// The `/radarmap/config` JSON.
pub fn encode_config(m: &ConfigMsg, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    out.clear();
    json(Ch::Config, m, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trips_every_length() {
        for n in 0..70u8 {
            let v: Vec<u8> = (0..n).map(|i| i.wrapping_mul(37).wrapping_add(n)).collect();
            let e = base64_encode(&v);
            assert_eq!(base64_decode(&e).as_deref(), Some(&v[..]), "len {n}: {e}");
        }
        assert_eq!(base64_encode(b"Man"), "TWFu");
        assert_eq!(base64_encode(b"Ma"), "TWE=");
        assert_eq!(base64_decode("TWE*"), None);
        assert_eq!(base64_decode("TWFuT"), None, "one symbol left over");
        assert_eq!(base64_decode("TW").as_deref(), Some(&b"M"[..]));
        assert_eq!(base64_decode("").as_deref(), Some(&b""[..]));
        let m: RadarRawView =
            serde_json::from_str(r#"{"seq":3,"stamp_ns":9,"frame_number":null,"len":3,"data":"TWFu"}"#)
                .unwrap();
        assert!(matches!(m.data, std::borrow::Cow::Borrowed("TWFu")));
    }

    #[test]
    fn exact_f32_round_trips_awkward_values() {
        let mut vals = vec![
            0.1f32,
            -0.0,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            1e-45,
            16777217.0,
            3.4e38,
        ];
        let mut s = 0x1234_5678u32;
        for _ in 0..20000 {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            let f = f32::from_bits(s);
            if f.is_finite() {
                vals.push(f);
            }
        }
        for v in vals {
            let text = serde_json::to_string(&ExactF32(v)).unwrap();
            let back: ExactF32 = serde_json::from_str(&text).unwrap();
            assert_eq!(back.0.to_bits(), v.to_bits(), "{v:e} -> {text}");
        }
        for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let back: ExactF32 = serde_json::from_str(&serde_json::to_string(&ExactF32(v)).unwrap()).unwrap();
            assert_eq!(back.0.is_nan(), v.is_nan());
            if !v.is_nan() {
                assert_eq!(back.0, v);
            }
        }
    }

    #[test]
    fn grid_round_trips() {
        let map = ogm::OccupancyArray {
            width: 3,
            height: 2,
            resolution_m: 0.05,
            origin_x_m: -1.25,
            origin_y_m: 0.35,
            data: vec![-1, 0, 100, 42, -1, 0],
        };
        let mut out = Vec::new();
        proto(Ch::Map, &grid_message(7, &map), &mut out).unwrap();
        assert_eq!(decode_grid(&out).unwrap(), map);
    }

    #[test]
    fn header_stamps_come_from_the_packet() {
        let f = awr1843::Frame::from_detections(77, &[], &[]).with_time_cpu_cycles(123_456);
        assert_eq!(packet_header_stamps(&f.to_bytes()), (Some(77), Some(123_456)));
        assert_eq!(packet_header_stamps(&[1, 2, 3]), (None, None));
    }

    #[test]
    fn schemas_are_named_as_promised() {
        for ch in CHANNELS {
            let s = ch.schema();
            match ch {
                Ch::Points | Ch::Pose | Ch::Tf | Ch::Map | Ch::Log => {
                    assert!(s.name.starts_with("foxglove."), "{}", s.name);
                    assert_eq!(s.encoding, "protobuf");
                    assert!(!s.data.is_empty());
                }
                _ => {
                    assert!(s.name.starts_with("radarmap."));
                    assert_eq!(s.message_encoding, "json");
                }
            }
            assert_eq!(Ch::from_topic(ch.topic()), Some(ch));
        }
    }
}
