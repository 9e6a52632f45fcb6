//! Motion plans: the `[plan]` TOML table shared by the daemon config and the simulated worlds.
//!
//! ```toml
//! [plan]
//! mode = "sequence"            # or "manual" (no motion, PWM off; map while carried/pushed)
//! [[plan.steps]]
//! kind = "straight"            # hold the heading the step started with
//! distance_m = 6.0             # or duration_s = 30.0 (exactly one of the two)
//! speed = 0.8                  # fraction of full forward speed, 0..1 (> 0 with distance_m)
//! [[plan.steps]]
//! kind = "turn"                # in place, by an angle, CCW positive; may exceed 360
//! angle_deg = 90.0
//! # speed = 0.5                # optional: fraction of the full turn command (default 1)
//! [[plan.steps]]
//! kind = "pause"               # wheels stopped
//! duration_s = 2.0
//! ```
//!
//! Embed [`Plan`] as the `plan` field of a larger config (it is `deny_unknown_fields` and validates while
//! deserialising, so toml's error carries the line), or read a file holding only `[plan]` with
//! [`Plan::from_toml_str`] / [`Plan::load`]. In manual mode `steps` may be present and is ignored.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How the controller uses the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanMode {
    /// Run `steps` in order, then stop.
    Sequence,
    /// No motion at all: PWM disabled so the wheels roll freely; for mapping while carried or pushed.
    Manual,
}

/// How long a straight run lasts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StraightExtent {
    /// Until the estimator's travelled distance grew by this much, m.
    DistanceM(f64),
    /// For this long, s.
    DurationS(f64),
}

/// One step of a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawStep", into = "RawStep")]
pub enum Step {
    /// Drive forward holding the heading measured when the step starts.
    Straight {
        /// Distance or duration.
        extent: StraightExtent,
        /// Fraction of full forward speed, in [0, 1].
        speed: f64,
    },
    /// Turn in place by `angle_deg` (CCW positive; multiple turns allowed).
    Turn {
        /// Angle, degrees.
        angle_deg: f64,
        /// Fraction of the full turn command, in (0, 1].
        speed: f64,
    },
    /// Stand still (stop pulses) for `duration_s`.
    Pause {
        /// Duration, s.
        duration_s: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum StepKind {
    Straight,
    Turn,
    Pause,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStep {
    kind: StepKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    distance_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    duration_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    speed: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    angle_deg: Option<f64>,
}

fn positive(field: &str, value: f64) -> Result<f64, String> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!("{field} = {value} must be a finite number > 0"))
    }
}

fn not_allowed(kind: &str, field: &str, present: bool) -> Result<(), String> {
    if present {
        Err(format!("`{field}` is not a key of a {kind} step"))
    } else {
        Ok(())
    }
}

impl TryFrom<RawStep> for Step {
    type Error = String;

    fn try_from(raw: RawStep) -> Result<Self, String> {
        match raw.kind {
            StepKind::Straight => {
                not_allowed("straight", "angle_deg", raw.angle_deg.is_some())?;
                let extent = match (raw.distance_m, raw.duration_s) {
                    (Some(d), None) => StraightExtent::DistanceM(positive("distance_m", d)?),
                    (None, Some(t)) => StraightExtent::DurationS(positive("duration_s", t)?),
                    _ => return Err("a straight step needs exactly one of distance_m and duration_s".into()),
                };
                let speed = raw
                    .speed
                    .ok_or("a straight step needs `speed` (fraction of full speed, 0..1)")?;
                if !(0.0..=1.0).contains(&speed) {
                    return Err(format!("speed = {speed} must be in [0, 1]"));
                }
                if speed == 0.0 && matches!(extent, StraightExtent::DistanceM(_)) {
                    return Err(
                        "speed = 0 with distance_m would never arrive; use duration_s or a pause".into(),
                    );
                }
                Ok(Step::Straight { extent, speed })
            }
            StepKind::Turn => {
                not_allowed("turn", "distance_m", raw.distance_m.is_some())?;
                not_allowed("turn", "duration_s", raw.duration_s.is_some())?;
                let angle_deg = raw
                    .angle_deg
                    .ok_or("a turn step needs `angle_deg` (CCW positive)")?;
                if !angle_deg.is_finite() {
                    return Err(format!("angle_deg = {angle_deg} must be finite"));
                }
                let speed = raw.speed.unwrap_or(1.0);
                if !(speed > 0.0 && speed <= 1.0) {
                    return Err(format!("speed = {speed} must be in (0, 1]"));
                }
                Ok(Step::Turn { angle_deg, speed })
            }
            StepKind::Pause => {
                not_allowed("pause", "distance_m", raw.distance_m.is_some())?;
                not_allowed("pause", "angle_deg", raw.angle_deg.is_some())?;
                not_allowed("pause", "speed", raw.speed.is_some())?;
                let duration_s = raw.duration_s.ok_or("a pause step needs `duration_s`")?;
                Ok(Step::Pause {
                    duration_s: positive("duration_s", duration_s)?,
                })
            }
        }
    }
}

impl From<Step> for RawStep {
    fn from(step: Step) -> Self {
        let mut raw = RawStep {
            kind: StepKind::Pause,
            distance_m: None,
            duration_s: None,
            speed: None,
            angle_deg: None,
        };
        match step {
            Step::Straight { extent, speed } => {
                raw.kind = StepKind::Straight;
                raw.speed = Some(speed);
                match extent {
                    StraightExtent::DistanceM(d) => raw.distance_m = Some(d),
                    StraightExtent::DurationS(t) => raw.duration_s = Some(t),
                }
            }
            Step::Turn { angle_deg, speed } => {
                raw.kind = StepKind::Turn;
                raw.angle_deg = Some(angle_deg);
                raw.speed = Some(speed);
            }
            Step::Pause { duration_s } => raw.duration_s = Some(duration_s),
        }
        raw
    }
}

/// A motion plan (the contents of the `[plan]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawPlan", into = "RawPlan")]
pub struct Plan {
    /// Sequence or manual.
    pub mode: PlanMode,
    /// Steps, in order (non-empty for a sequence; ignored in manual mode).
    pub steps: Vec<Step>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlan {
    mode: PlanMode,
    #[serde(default)]
    steps: Vec<Step>,
}

impl TryFrom<RawPlan> for Plan {
    type Error = String;

    fn try_from(raw: RawPlan) -> Result<Self, String> {
        if raw.mode == PlanMode::Sequence && raw.steps.is_empty() {
            return Err("mode = \"sequence\" needs at least one [[plan.steps]]".into());
        }
        Ok(Plan {
            mode: raw.mode,
            steps: raw.steps,
        })
    }
}

impl From<Plan> for RawPlan {
    fn from(plan: Plan) -> Self {
        RawPlan {
            mode: plan.mode,
            steps: plan.steps,
        }
    }
}

/// A file or string holding only the `[plan]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanDocument {
    /// The plan.
    pub plan: Plan,
}

/// Errors reading a plan. The message of `Parse` includes toml's line and column.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The file could not be read.
    #[error("cannot read plan file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The TOML was malformed or a key was wrong.
    #[error("{origin}: {message}")]
    Parse {
        /// The file name, or `<string>`.
        origin: String,
        /// toml's message, with line and column.
        message: String,
    },
}

impl Plan {
    /// A manual (no motion) plan.
    pub fn manual() -> Self {
        Plan {
            mode: PlanMode::Manual,
            steps: Vec::new(),
        }
    }

    /// Parse a TOML document that holds a `[plan]` table (and nothing else).
    pub fn from_toml_str(text: &str) -> Result<Self, PlanError> {
        Self::parse(text, "<string>")
    }

    fn parse(text: &str, origin: &str) -> Result<Self, PlanError> {
        toml::from_str::<PlanDocument>(text)
            .map(|doc| doc.plan)
            .map_err(|e| PlanError::Parse {
                origin: origin.to_string(),
                message: e.to_string(),
            })
    }

    /// Read a plan file (a `[plan]` table).
    pub fn load(path: &Path) -> Result<Self, PlanError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlanError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Serialise as a `[plan]` document.
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(&PlanDocument { plan: self.clone() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
[plan]
mode = "sequence"            # or "manual"
[[plan.steps]]
kind = "straight"
distance_m = 6.0
speed = 0.8
[[plan.steps]]
kind = "turn"
angle_deg = 90.0
[[plan.steps]]
kind = "pause"
duration_s = 2.0
"#;

    #[test]
    fn parses_the_shared_shape() {
        let plan = Plan::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(plan.mode, PlanMode::Sequence);
        assert_eq!(
            plan.steps,
            vec![
                Step::Straight {
                    extent: StraightExtent::DistanceM(6.0),
                    speed: 0.8
                },
                Step::Turn {
                    angle_deg: 90.0,
                    speed: 1.0
                },
                Step::Pause { duration_s: 2.0 },
            ]
        );
        let again = Plan::from_toml_str(&plan.to_toml_string().unwrap()).unwrap();
        assert_eq!(again, plan);
    }

    #[test]
    fn both_distance_and_duration_is_an_error_with_line() {
        let text = EXAMPLE.replace("distance_m = 6.0", "distance_m = 6.0\nduration_s = 3.0");
        let e = Plan::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains("exactly one of distance_m and duration_s"), "{e}");
        assert!(e.contains("line 4"), "{e}");
    }

    #[test]
    fn unknown_key_is_named() {
        let text = EXAMPLE.replace("angle_deg = 90.0", "angle = 90.0");
        let e = Plan::from_toml_str(&text).unwrap_err().to_string();
        assert!(e.contains("angle"), "{e}");
        let e = Plan::from_toml_str("[plan]\nmode = \"manual\"\nspeed = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("speed"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_rejected() {
        for (from, to, needle) in [
            ("speed = 0.8", "speed = 1.5", "speed = 1.5"),
            ("speed = 0.8", "speed = 0.0", "never arrive"),
            ("distance_m = 6.0", "distance_m = -1.0", "distance_m = -1"),
            ("duration_s = 2.0", "duration_s = nan", "duration_s = NaN"),
            ("kind = \"pause\"", "kind = \"hover\"", "hover"),
        ] {
            let e = Plan::from_toml_str(&EXAMPLE.replace(from, to))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{to}: {e}");
        }
        let e = Plan::from_toml_str("[plan]\nmode = \"sequence\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least one"), "{e}");
    }

    #[test]
    fn manual_mode_needs_no_steps() {
        let plan = Plan::from_toml_str("[plan]\nmode = \"manual\"\n").unwrap();
        assert_eq!(plan, Plan::manual());
    }
}
