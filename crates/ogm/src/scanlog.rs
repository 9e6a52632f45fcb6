//! The octobench scan-log format (`../shared/bench/octobench/gen_scans.py`), parsed from text.
//!
//! Lines starting with `#` are comments; every other line is one scan `x y yaw n px1 py1 ... pxn pyn`
//! (pose in the world frame, points in the sensor frame). [`ScanLog::parse`] transforms the points to the
//! world frame in f64 and stores them as f32, exactly like the C++ harnesses' `load_log`.

/// One scan of the log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogScan {
    /// Sensor x, world frame, metres.
    pub x_m: f64,
    /// Sensor y, world frame, metres.
    pub y_m: f64,
    /// Sensor yaw, radians.
    pub yaw_rad: f64,
    /// Points in the sensor frame, metres.
    pub sensor_xy: Vec<[f64; 2]>,
    /// The same points in the world frame, f32 (as octobench stores them).
    pub world_xy: Vec<[f32; 2]>,
}

/// A parsed scan log.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScanLog {
    /// The scans in file order.
    pub scans: Vec<LogScan>,
}

/// A malformed scan-log line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scan log line {line}: {msg}")]
pub struct ScanLogError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub msg: String,
}

impl ScanLog {
    /// The scans as [`crate::OctomapScan`]s (origin and world points), for
    /// [`crate::OccupancyGrid::insert_scans_octomap`].
    pub fn octomap_scans(&self) -> Vec<crate::OctomapScan<'_>> {
        self.scans
            .iter()
            .map(|s| crate::OctomapScan {
                origin_xy: [s.x_m as f32, s.y_m as f32],
                points_xy: &s.world_xy,
            })
            .collect()
    }

    /// Parses the whole text.
    pub fn parse(text: &str) -> Result<ScanLog, ScanLogError> {
        let mut scans = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let n = i + 1;
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let err = |msg: String| ScanLogError { line: n, msg };
            let mut it = line.split_ascii_whitespace();
            let mut num = |what: &str| -> Result<f64, ScanLogError> {
                let tok = it.next().ok_or_else(|| err(format!("missing {what}")))?;
                tok.parse::<f64>()
                    .map_err(|_| err(format!("{what}: `{tok}` is not a number")))
            };
            let (x, y, yaw) = (num("x")?, num("y")?, num("yaw")?);
            let count = num("n")?;
            if !(count >= 0.0 && count.fract() == 0.0 && count < 1e6) {
                return Err(err(format!("bad point count {count}")));
            }
            let count = count as usize;
            let (c, s) = (yaw.cos(), yaw.sin());
            let mut sensor_xy = Vec::with_capacity(count);
            let mut world_xy = Vec::with_capacity(count);
            for j in 0..count {
                let px = num(&format!("px{}", j + 1))?;
                let py = num(&format!("py{}", j + 1))?;
                sensor_xy.push([px, py]);
                world_xy.push([(x + c * px - s * py) as f32, (y + s * px + c * py) as f32]);
            }
            scans.push(LogScan {
                x_m: x,
                y_m: y,
                yaw_rad: yaw,
                sensor_xy,
                world_xy,
            });
        }
        Ok(ScanLog { scans })
    }

    /// Total number of points.
    pub fn points(&self) -> usize {
        self.scans.iter().map(|s| s.world_xy.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_transforms() {
        let log = ScanLog::parse("# header\n1 2 1.5707963267948966 2 1 0 0 1\n\n0 0 0 0\n").unwrap();
        assert_eq!(log.scans.len(), 2);
        assert_eq!(log.points(), 2);
        let w = &log.scans[0].world_xy;
        assert!((w[0][0] - 1.0).abs() < 1e-6 && (w[0][1] - 3.0).abs() < 1e-6);
        assert!((w[1][0] - 0.0).abs() < 1e-6 && (w[1][1] - 2.0).abs() < 1e-6);
    }

    #[test]
    fn errors_name_the_line() {
        let e = ScanLog::parse("# h\n0 0 0 2 1 1 1\n").unwrap_err();
        assert_eq!(e.line, 2);
        let e = ScanLog::parse("0 0 x 0\n").unwrap_err();
        assert_eq!(e.line, 1);
        assert!(e.msg.contains("yaw"));
    }
}
