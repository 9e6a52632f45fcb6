//! `[fleet]`: publishing this robot's map over Zenoh, and the base station's settings (`radarmap fleet`).
//!
//! ```toml
//! [fleet]
//! enabled = true            # off by default
//! robot_id = "robot1"       # [A-Za-z0-9_-], 1..64
//! map_rate_hz = 1.0         # changed tiles at most this often
//! pose_rate_hz = 5.0
//! [fleet.zenoh]
//! mode = "peer"             # or "client" (through a zenohd router)
//! connect = ["tcp/192.168.1.10:7447"]
//! listen = []
//! multicast_scouting = false
//! [fleet.station]           # radarmap fleet
//! robots = []               # accept only these ids; empty: any
//! fuse_interval_s = 1.0
//! [fleet.station.start_poses.robot1]  # a start pose the user knows, building frame
//! x_m = 0.0
//! y_m = 0.0
//! yaw_deg = 0.0
//! ```

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// `[fleet]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FleetSection {
    /// Publish this robot's map, pose and diagnostics. Default false.
    pub enabled: bool,
    /// This robot's id (the `<robot>` in `radarmap/<robot>/map`). Default "robot1".
    pub robot_id: String,
    /// Highest rate of map tile updates, Hz (only changed tiles go out). Default 1.
    pub map_rate_hz: f64,
    /// Pose rate, Hz. Default 5.
    pub pose_rate_hz: f64,
    /// Diagnostics period, s. Default 5.
    pub diagnostics_interval_s: f64,
    /// How to join the Zenoh network.
    pub zenoh: fleet::transport::ZenohSettings,
    /// The base station (`radarmap fleet`).
    pub station: StationSection,
}

impl Default for FleetSection {
    fn default() -> Self {
        Self {
            enabled: false,
            robot_id: "robot1".into(),
            map_rate_hz: 1.0,
            pose_rate_hz: 5.0,
            diagnostics_interval_s: 5.0,
            zenoh: fleet::transport::ZenohSettings::default(),
            station: StationSection::default(),
        }
    }
}

/// A start pose in the building frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// x, m
    pub x_m: f64,
    /// y, m
    pub y_m: f64,
    /// heading, degrees counter-clockwise from +x
    #[serde(default)]
    pub yaw_deg: f64,
}

/// `[fleet.station]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StationSection {
    /// Accept only these robot ids; empty: any valid id.
    pub robots: Vec<String>,
    /// Align and fuse at most this often, s. Default 1.
    pub fuse_interval_s: f64,
    /// Ask a robot whose updates had a gap for a snapshot at most this often, s. Default 2.
    pub snapshot_retry_s: f64,
    /// Start poses the user knows (robot id → pose); the others are aligned by map matching.
    pub start_poses: BTreeMap<String, StartPose>,
    /// Rough starts (robot id → pose and window): map matching searches only within the window.
    pub start_hints: BTreeMap<String, StartHintSection>,
    /// Map matching.
    pub align: fleet::AlignConfig,
}

/// A rough start: matching searches within `window_m` and `window_deg` of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartHintSection {
    /// x, m
    pub x_m: f64,
    /// y, m
    pub y_m: f64,
    /// heading, degrees
    #[serde(default)]
    pub yaw_deg: f64,
    /// translation window, m (default 1)
    #[serde(default = "default_window_m")]
    pub window_m: f64,
    /// heading window, degrees (default 20)
    #[serde(default = "default_window_deg")]
    pub window_deg: f64,
}

fn default_window_m() -> f64 {
    1.0
}

fn default_window_deg() -> f64 {
    20.0
}

impl Default for StationSection {
    fn default() -> Self {
        Self {
            robots: Vec::new(),
            fuse_interval_s: 1.0,
            snapshot_retry_s: 2.0,
            start_poses: BTreeMap::new(),
            start_hints: BTreeMap::new(),
            align: fleet::AlignConfig::default(),
        }
    }
}

/// Checks `[fleet]`; the error names the key.
pub fn validate(f: &FleetSection) -> Result<(), (String, String)> {
    if !fleet::wire::valid_robot_id(&f.robot_id) {
        return Err((
            "fleet.robot_id".into(),
            format!("{:?} must be 1 to 64 of [A-Za-z0-9_-]", f.robot_id),
        ));
    }
    for (key, v) in [
        ("fleet.map_rate_hz", f.map_rate_hz),
        ("fleet.pose_rate_hz", f.pose_rate_hz),
        ("fleet.diagnostics_interval_s", f.diagnostics_interval_s),
        ("fleet.station.fuse_interval_s", f.station.fuse_interval_s),
        ("fleet.station.snapshot_retry_s", f.station.snapshot_retry_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err((key.into(), format!("must be finite and > 0, got {v}")));
        }
    }
    if !matches!(f.zenoh.mode.as_str(), "peer" | "client") {
        return Err((
            "fleet.zenoh.mode".into(),
            format!("{:?} is not \"peer\" or \"client\"", f.zenoh.mode),
        ));
    }
    for (i, e) in f.zenoh.connect.iter().chain(&f.zenoh.listen).enumerate() {
        if !e.contains('/') {
            let key = if i < f.zenoh.connect.len() {
                "fleet.zenoh.connect"
            } else {
                "fleet.zenoh.listen"
            };
            return Err((
                key.into(),
                format!("{e:?} is not a Zenoh endpoint like tcp/127.0.0.1:7447"),
            ));
        }
    }
    for id in f.station.robots.iter().chain(f.station.start_poses.keys()) {
        if !fleet::wire::valid_robot_id(id) {
            return Err((
                "fleet.station.robots".into(),
                format!("{id:?} must be 1 to 64 of [A-Za-z0-9_-]"),
            ));
        }
    }
    for (id, p) in &f.station.start_poses {
        if ![p.x_m, p.y_m, p.yaw_deg].iter().all(|v| v.is_finite()) {
            return Err((format!("fleet.station.start_poses.{id}"), "must be finite".into()));
        }
    }
    for (id, h) in &f.station.start_hints {
        let finite = [h.x_m, h.y_m, h.yaw_deg].iter().all(|v| v.is_finite());
        let windows =
            h.window_m.is_finite() && h.window_m > 0.0 && h.window_deg.is_finite() && h.window_deg > 0.0;
        if !(finite && windows) {
            return Err((
                format!("fleet.station.start_hints.{id}"),
                "must be finite, with windows > 0".into(),
            ));
        }
    }
    let a = &f.station.align;
    if !(a.coarse_resolution_m.is_finite() && (0.02..=1.0).contains(&a.coarse_resolution_m)) {
        return Err((
            "fleet.station.align.coarse_resolution_m".into(),
            "must be within 0.02..=1.0".into(),
        ));
    }
    if !(a.min_score.is_finite() && (0.0..=1.0).contains(&a.min_score)) {
        return Err((
            "fleet.station.align.min_score".into(),
            "must be within 0..=1".into(),
        ));
    }
    if !(a.occupied_probability > 0.5 && a.occupied_probability < 1.0) {
        return Err((
            "fleet.station.align.occupied_probability".into(),
            "must be within (0.5, 1)".into(),
        ));
    }
    if !(a.max_ambiguity.is_finite() && a.max_ambiguity > 0.0 && a.max_ambiguity <= 1.0) {
        return Err((
            "fleet.station.align.max_ambiguity".into(),
            "must be within (0, 1]".into(),
        ));
    }
    if !(a.fine_step_m.is_finite() && a.fine_step_m > 0.0) {
        return Err(("fleet.station.align.fine_step_m".into(), "must be > 0".into()));
    }
    if !(a.free_probability > 0.0 && a.free_probability <= 0.5) {
        return Err((
            "fleet.station.align.free_probability".into(),
            "must be within (0, 0.5]".into(),
        ));
    }
    if !(a.polish_sigma_cells.is_finite() && (0.0..=5.0).contains(&a.polish_sigma_cells)) {
        return Err((
            "fleet.station.align.polish_sigma_cells".into(),
            "must be within 0..=5 (0: no polish)".into(),
        ));
    }
    if !(a.polish_weight_exponent.is_finite() && (0.0..=16.0).contains(&a.polish_weight_exponent)) {
        return Err((
            "fleet.station.align.polish_weight_exponent".into(),
            "must be within 0..=16".into(),
        ));
    }
    Ok(())
}
