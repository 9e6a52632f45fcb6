//! What the offline fleet examples share: reading a demo's saved `station_map.bin` and its report's poses.

use std::path::Path;

use fleet::RemoteMap;
use fleet::wire::{Payload, decode};
use ogm::{GridConfig, Pose2};

/// The map a robot last sent, as saved by `radarmap demo --fleet` (`<robot>/station_map.bin`).
pub fn load_map(path: &Path, resolution_m: f64) -> Result<RemoteMap, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let m = decode(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    let Payload::Map(u) = m.payload else {
        return Err(format!("{}: not a map", path.display()));
    };
    let mut r = RemoteMap::new(GridConfig::with_resolution(resolution_m)).map_err(|e| e.to_string())?;
    r.apply(&u);
    Ok(r)
}

/// A `[x_m, y_m, yaw_deg]` array of the demo's report as a pose.
pub fn pose3(v: &serde_json::Value) -> Option<Pose2> {
    let a = v.as_array()?;
    Some(Pose2 {
        x_m: a.first()?.as_f64()?,
        y_m: a.get(1)?.as_f64()?,
        yaw_rad: a.get(2)?.as_f64()?.to_radians(),
    })
}
