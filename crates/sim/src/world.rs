//! Worlds: floor plans as wall segments with 77 GHz materials, obstacles, people and a motion plan.
//!
//! A world is a TOML file (see `config/worlds/*.toml`). Coordinates are in a *world* frame chosen by the
//! author of the file (metres, x right, y up on the floor plan). The *map* frame used by the truth and
//! score modules is the robot's start pose: origin at the start position, x along the start heading.
//!
//! ```toml
//! [world]
//! name = "demo"
//! [start]
//! x_m = 0.0
//! y_m = 0.0
//! yaw_deg = 0.0
//! [[walls]]
//! from = [2.0, -1.0]
//! to = [2.0, 1.0]
//! material = "concrete"
//! [[boxes]]            # an obstacle: 4 segments
//! min = [1.0, 0.5]
//! max = [1.4, 0.9]
//! material = "cardboard"
//! height_m = 0.4
//! [[people]]
//! path = [[3.0, -2.0], [3.0, 2.0]]
//! speed_mps = 1.0
//! dwell_s = 0.0        # stands this long at each end (stop and go)
//! [plan]
//! mode = "sequence"
//! [[plan.steps]]
//! kind = "straight"
//! distance_m = 1.0
//! speed = 1.0         # fraction of full speed (servo_pid's plan format)
//! ```
//!
//! # Materials at 77 GHz
//!
//! | material | σ⁰ diffuse at normal incidence | power reflectance \|Γ\|² | specular fraction | specular lobe | one-way transmission | features (spacing, RCS) | why |
//! |---|---|---|---|---|---|---|---|
//! | concrete | −20 dB | 0.25 | 0.3 | 8° | opaque (−40 dB) | 0.5 m, −14 dBsm | ε_r ≈ 5–6.5 at W band gives \|Γ\|² ≈ 0.2–0.3; mm roughness (≈ λ/4 at 3.9 mm) makes it largely diffuse; 10+ cm attenuate > 40 dB |
//! | drywall | −24 dB | 0.12 | 0.4 | 6° | −4 dB | 0.4 m, −16 dBsm | gypsum ε_r ≈ 2.5–3; a 12.5 mm board loses a few dB one way |
//! | plastic | −28 dB | 0.06 | 0.4 | 6° | −4 dB | 0.6 m, −14 dBsm | office-divider panels (plastic/fabric over foam): weak echo, most power passes, hence "returns through plastic" from the wall behind |
//! | cardboard | −25 dB | 0.04 | 0.2 | 10° | −2 dB | 0.25 m, −16 dBsm | corrugated board ε_r ≈ 1.5–2, rough; nearly transparent, so the box's far side shows too |
//! | wood | −22 dB | 0.10 | 0.5 | 6° | −8 dB | 0.3 m, −14 dBsm | furniture panels (18 mm chipboard) ε_r ≈ 2–3, lossy |
//! | glass | −32 dB | 0.25 | 0.9 | 2° | −6 dB | 1.0 m, −14 dBsm (frame) | smooth (specular, mirror ghosts), ε_r ≈ 6; 6 mm pane loses a few dB |
//! | metal | −30 dB | 1.00 | 0.95 | 2° | opaque | 0.3 m, −12 dBsm (edges, rivets) | aluminium: perfect reflector, optically smooth at 3.9 mm, so almost no diffuse backscatter away from normal incidence and strong mirror-image ghosts |
//!
//! The diffuse σ⁰ (× cos² of the incidence) is the weak rough-surface tail well away from normal incidence;
//! near normal incidence the specular glint (see the radar module) dominates.
//! Real walls are not uniform sheets: panel joints, frames, studs, sockets and the wall–floor corner give
//! discrete point-like echoes that a CFAR detector picks out of the smooth (self-masking) wall return. The
//! *features* columns model them: one feature per spacing on average (jittered, fixed per world position),
//! each with the given mean RCS ±3 dB, isotropic over the half space in front of the surface.
//!
//! These are engineering values from the published W-band literature on building materials (reflection
//! loss of concrete 5–8 dB, glass 5–7 dB, plasterboard 9–12 dB; transmission loss of plasterboard and
//! glass a few dB, concrete tens of dB) rounded to one significant figure; they are not measured on the
//! thesis's corridor. A world file may override any of them in a `[materials.NAME]` table with the same
//! keys as [`Material`].

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::Spanned;

/// 77 GHz properties of a surface material (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Diffuse backscatter coefficient σ⁰ at normal incidence, dB (m² of RCS per m² of surface).
    pub sigma0_db: f64,
    /// Power reflection coefficient |Γ|² of the smooth surface (0..1); weights the mirror (ghost) path.
    pub reflectance: f64,
    /// Share of the reflected power that is specular (0..1): the mirror-path weight and the
    /// near-normal glint; the rest is diffuse.
    pub specular_fraction: f64,
    /// Half-width of the specular backscatter lobe around normal incidence, degrees.
    pub specular_lobe_deg: f64,
    /// One-way power transmission through the surface, dB (≤ 0; ≤ −40 means opaque).
    pub transmission_db: f64,
    /// Mean spacing of discrete point scatterers on the surface (joints, frames, studs, screws, the
    /// wall–floor dihedral's irregularities), metres; 0 = none.
    #[serde(default)]
    pub feature_spacing_m: f64,
    /// Mean RCS of one such feature, dBsm.
    #[serde(default = "default_feature_rcs")]
    pub feature_rcs_dbsm: f64,
}

fn default_feature_rcs() -> f64 {
    -15.0
}

impl Material {
    /// True when practically no power passes (one-way loss of 40 dB or more).
    pub fn is_opaque(&self) -> bool {
        self.transmission_db <= -40.0
    }
}

/// The built-in materials of the module table, by name.
pub fn builtin_materials() -> BTreeMap<String, Material> {
    let m = |sigma0_db,
             reflectance,
             specular_fraction,
             specular_lobe_deg,
             transmission_db,
             feature_spacing_m,
             feature_rcs_dbsm| Material {
        sigma0_db,
        reflectance,
        specular_fraction,
        specular_lobe_deg,
        transmission_db,
        feature_spacing_m,
        feature_rcs_dbsm,
    };
    let mut out = BTreeMap::new();
    out.insert("concrete".into(), m(-20.0, 0.25, 0.3, 8.0, -60.0, 0.5, -14.0));
    out.insert("drywall".into(), m(-24.0, 0.12, 0.4, 6.0, -4.0, 0.4, -16.0));
    out.insert("plastic".into(), m(-28.0, 0.06, 0.4, 6.0, -4.0, 0.6, -14.0));
    out.insert("cardboard".into(), m(-25.0, 0.04, 0.2, 10.0, -2.0, 0.25, -16.0));
    out.insert("wood".into(), m(-22.0, 0.10, 0.5, 6.0, -8.0, 0.3, -14.0));
    out.insert("glass".into(), m(-32.0, 0.25, 0.9, 2.0, -6.0, 1.0, -14.0));
    out.insert("metal".into(), m(-30.0, 1.0, 0.95, 2.0, -80.0, 0.3, -12.0));
    out
}

/// A wall segment in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Start point (x, y), metres.
    pub a_m: [f64; 2],
    /// End point (x, y), metres.
    pub b_m: [f64; 2],
    /// Index into [`World::materials`].
    pub material: usize,
    /// Height of the surface above the floor, metres (limits what the elevation beam sees).
    pub height_m: f64,
}

impl Segment {
    /// Length in metres.
    pub fn length_m(&self) -> f64 {
        (self.b_m[0] - self.a_m[0]).hypot(self.b_m[1] - self.a_m[1])
    }
}

/// A person walking along a polyline, back and forth (ping-pong) forever.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    /// Waypoints in the world frame, metres (at least 2).
    pub path_m: Vec<[f64; 2]>,
    /// Walking speed, m/s.
    pub speed_mps: f64,
    /// Time at which the person starts walking (they stand at the first waypoint before), seconds.
    pub start_s: f64,
    /// Body radius (for occlusion and scattering), metres.
    pub radius_m: f64,
    /// Mean radar cross-section, dBsm (adult ≈ −1 dBsm at 77 GHz).
    pub rcs_dbsm: f64,
    /// Seconds the person stands still at each end of the path before walking back (stop and go); 0 =
    /// turns at once.
    pub dwell_s: f64,
}

impl Person {
    /// Position (x, y) and velocity (vx, vy) at time `t_s`.
    pub fn state_at(&self, t_s: f64) -> ([f64; 2], [f64; 2]) {
        let legs: Vec<f64> = self
            .path_m
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .collect();
        let total: f64 = legs.iter().sum();
        let first = self.path_m.first().copied().unwrap_or([0.0, 0.0]);
        if total <= 1e-9 || self.speed_mps <= 0.0 || t_s < self.start_s {
            return (first, [0.0, 0.0]);
        }
        // One cycle: walk out, stand `dwell_s`, walk back, stand `dwell_s`.
        let walk_s = total / self.speed_mps;
        let dwell = self.dwell_s.max(0.0);
        let tc = (t_s - self.start_s).rem_euclid(2.0 * (walk_s + dwell));
        let (s, dir, standing) = if tc <= walk_s {
            (tc * self.speed_mps, 1.0, false)
        } else if tc <= walk_s + dwell {
            (total, 1.0, true)
        } else if tc <= 2.0 * walk_s + dwell {
            (total - (tc - walk_s - dwell) * self.speed_mps, -1.0, false)
        } else {
            (0.0, -1.0, true)
        };
        let speed = if standing { 0.0 } else { self.speed_mps };
        let mut acc = 0.0;
        for (i, len) in legs.iter().enumerate() {
            if s <= acc + len || i + 1 == legs.len() {
                let (p, q) = (self.path_m[i], self.path_m[i + 1]);
                let f = if *len > 0.0 {
                    ((s - acc) / len).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let pos = [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])];
                let ux = if *len > 0.0 { (q[0] - p[0]) / len } else { 0.0 };
                let uy = if *len > 0.0 { (q[1] - p[1]) / len } else { 0.0 };
                return (pos, [dir * ux * speed, dir * uy * speed]);
            }
            acc += len;
        }
        (first, [0.0, 0.0])
    }
}

/// A 2D pose (x, y, yaw) in some frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// metres
    pub x_m: f64,
    /// metres
    pub y_m: f64,
    /// radians, counter-clockwise from +x
    pub yaw_rad: f64,
}

impl Pose2 {
    /// Transform a point from this pose's local frame to the parent frame.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [self.x_m + c * p[0] - s * p[1], self.y_m + s * p[0] + c * p[1]]
    }
    /// Transform a point from the parent frame into this pose's local frame.
    pub fn inverse_apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let (dx, dy) = (p[0] - self.x_m, p[1] - self.y_m);
        [c * dx + s * dy, -s * dx + c * dy]
    }
    /// Compose: `self ∘ other` (other expressed in self's frame).
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let p = self.apply([other.x_m, other.y_m]);
        Pose2 {
            x_m: p[0],
            y_m: p[1],
            yaw_rad: wrap_angle(self.yaw_rad + other.yaw_rad),
        }
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + 2.0 * std::f64::consts::PI
    } else {
        w
    }
}

/// One step of a motion plan (servo_pid's plan format).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlanStep {
    /// Drive straight for a distance or a duration at `speed_mps` (the plan's `speed` fraction × full speed).
    Straight {
        /// distance to drive, metres (exclusive with `duration_s`)
        distance_m: Option<f64>,
        /// time to drive, seconds
        duration_s: Option<f64>,
        /// forward speed, m/s
        speed_mps: f64,
    },
    /// Turn in place by `angle_deg` (positive: counter-clockwise, ω > 0).
    Turn {
        /// turn angle, degrees
        angle_deg: f64,
        /// wheel rim speed during the turn, m/s (yaw rate = 2·speed/track)
        speed_mps: f64,
    },
    /// Stand still.
    Pause {
        /// seconds
        duration_s: f64,
    },
}

/// Robot geometry (the thesis's robot by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotGeometry {
    /// Distance between the wheel contact points, metres.
    pub track_m: f64,
    /// Wheel radius, metres (thesis: 18.85 cm circumference → 3.0 cm).
    pub wheel_radius_m: f64,
    /// Radar position ahead of the wheel axle midpoint, metres.
    pub radar_forward_m: f64,
    /// Radar lateral offset (left positive), metres.
    pub radar_left_m: f64,
    /// Radar height above the floor, metres.
    pub radar_height_m: f64,
    /// Radar yaw relative to the robot heading, degrees.
    pub radar_yaw_deg: f64,
    /// Wheel rim speed at full servo command (plan `speed = 1`), m/s (thesis: 50 RPM × 18.85 cm).
    pub full_speed_mps: f64,
}

impl Default for RobotGeometry {
    fn default() -> Self {
        RobotGeometry {
            track_m: 0.20,
            wheel_radius_m: 0.03,
            radar_forward_m: 0.10,
            radar_left_m: 0.0,
            radar_height_m: 0.15,
            radar_yaw_deg: 0.0,
            full_speed_mps: 0.157,
        }
    }
}

/// A parsed world.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Short name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Material table; segments index into it.
    pub materials: Vec<(String, Material)>,
    /// All surfaces, walls and obstacle sides alike.
    pub segments: Vec<Segment>,
    /// Walking people.
    pub people: Vec<Person>,
    /// Start pose of the robot in the world frame.
    pub start: Pose2,
    /// Robot geometry.
    pub robot: RobotGeometry,
    /// Motion plan steps.
    pub plan: Vec<PlanStep>,
    /// The `[plan]` table re-serialised as TOML (for servo_pid's plan parser).
    pub plan_toml: String,
}

/// A world file problem, naming the file, the key and the line.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The file could not be read.
    #[error("{file}: cannot read world file: {source}")]
    Io {
        /// path
        file: PathBuf,
        /// cause
        source: std::io::Error,
    },
    /// TOML syntax or schema error.
    #[error("{file}:{line}:{column}: {message}")]
    Parse {
        /// path or name
        file: String,
        /// 1-based line
        line: usize,
        /// 1-based column
        column: usize,
        /// toml's message (names the key)
        message: String,
    },
    /// A value that parses but makes no sense.
    #[error("{file}:{line}: key `{key}`: {message}")]
    Invalid {
        /// path or name
        file: String,
        /// the key
        key: String,
        /// 1-based line
        line: usize,
        /// what is wrong
        message: String,
    },
    /// No built-in world of that name.
    #[error("unknown world `{0}` (built-in: {names})", names = World::builtin_names().join(", "))]
    UnknownWorld(String),
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or("");
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|s| s.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    world: Header,
    start: StartFile,
    #[serde(default)]
    robot: Option<RobotGeometry>,
    #[serde(default)]
    materials: BTreeMap<String, Spanned<Material>>,
    #[serde(default)]
    walls: Vec<WallFile>,
    #[serde(default)]
    boxes: Vec<BoxFile>,
    #[serde(default)]
    people: Vec<PersonFile>,
    plan: Spanned<PlanFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    name: String,
    #[serde(default)]
    description: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StartFile {
    x_m: f64,
    y_m: f64,
    #[serde(default)]
    yaw_deg: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WallFile {
    from: [f64; 2],
    to: [f64; 2],
    material: Spanned<String>,
    #[serde(default = "default_wall_height")]
    height_m: f64,
}

fn default_wall_height() -> f64 {
    2.5
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxFile {
    min: Spanned<[f64; 2]>,
    max: [f64; 2],
    material: Spanned<String>,
    #[serde(default = "default_box_height")]
    height_m: f64,
}

fn default_box_height() -> f64 {
    0.5
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PersonFile {
    path: Spanned<Vec<[f64; 2]>>,
    speed_mps: f64,
    #[serde(default)]
    start_s: f64,
    #[serde(default = "default_person_radius")]
    radius_m: f64,
    #[serde(default = "default_person_rcs")]
    rcs_dbsm: f64,
    #[serde(default)]
    dwell_s: f64,
}

fn default_person_radius() -> f64 {
    0.2
}
fn default_person_rcs() -> f64 {
    -1.0
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct PlanFile {
    mode: String,
    steps: Vec<StepFile>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct StepFile {
    kind: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    distance_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    duration_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    speed: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    angle_deg: Option<f64>,
}

#[derive(Serialize)]
struct PlanWrapper<'a> {
    plan: &'a PlanFile,
}

const BUILTIN: &[(&str, &str)] = &[
    (
        "thesis_hallway",
        include_str!("../../../config/worlds/thesis_hallway.toml"),
    ),
    (
        "thesis_box",
        include_str!("../../../config/worlds/thesis_box.toml"),
    ),
    (
        "l_corridor",
        include_str!("../../../config/worlds/l_corridor.toml"),
    ),
    ("office", include_str!("../../../config/worlds/office.toml")),
    (
        "hallway_people",
        include_str!("../../../config/worlds/hallway_people.toml"),
    ),
    ("lab", include_str!("../../../config/worlds/lab.toml")),
    (
        "corridor_doors",
        include_str!("../../../config/worlds/corridor_doors.toml"),
    ),
    (
        "long_corridor",
        include_str!("../../../config/worlds/long_corridor.toml"),
    ),
    (
        "glass_room",
        include_str!("../../../config/worlds/glass_room.toml"),
    ),
    ("clutter", include_str!("../../../config/worlds/clutter.toml")),
];

impl World {
    /// Names of the worlds compiled into the binary (from `config/worlds/`).
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN.iter().map(|(n, _)| *n).collect()
    }

    /// A world compiled into the binary.
    pub fn builtin(name: &str) -> Result<World, WorldError> {
        let (n, text) = BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| WorldError::UnknownWorld(name.to_string()))?;
        World::from_toml_str(text, &format!("config/worlds/{n}.toml"))
    }

    /// A built-in world by name, or a world file by path (when `name_or_path` ends in `.toml`).
    pub fn load_named(name_or_path: &str) -> Result<World, WorldError> {
        if name_or_path.ends_with(".toml") {
            World::load(Path::new(name_or_path))
        } else {
            World::builtin(name_or_path)
        }
    }

    /// Read a world file.
    pub fn load(path: &Path) -> Result<World, WorldError> {
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        World::from_toml_str(&text, &path.display().to_string())
    }

    /// Parse world TOML; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<World, WorldError> {
        let wf: WorldFile = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map(|s| line_col(text, s.start)).unwrap_or((0, 0));
            WorldError::Parse {
                file: file.to_string(),
                line,
                column,
                message: e.message().to_string(),
            }
        })?;
        let invalid = |key: &str, span: Range<usize>, message: String| WorldError::Invalid {
            file: file.to_string(),
            key: key.to_string(),
            line: line_col(text, span.start).0,
            message,
        };
        let mut materials: Vec<(String, Material)> = builtin_materials().into_iter().collect();
        for (name, m) in &wf.materials {
            let v = m.get_ref();
            if !(0.0..=1.0).contains(&v.reflectance) || !(0.0..=1.0).contains(&v.specular_fraction) {
                return Err(invalid(
                    &format!("materials.{name}"),
                    m.span(),
                    "reflectance and specular_fraction must be within 0..1".into(),
                ));
            }
            if v.transmission_db > 0.0 || v.specular_lobe_deg <= 0.0 {
                return Err(invalid(
                    &format!("materials.{name}"),
                    m.span(),
                    "transmission_db must be ≤ 0 and specular_lobe_deg > 0".into(),
                ));
            }
            match materials.iter_mut().find(|(n, _)| n == name) {
                Some(slot) => slot.1 = *v,
                None => materials.push((name.clone(), *v)),
            }
        }
        let find_mat = |key: &str, s: &Spanned<String>| -> Result<usize, WorldError> {
            materials
                .iter()
                .position(|(n, _)| n == s.get_ref())
                .ok_or_else(|| {
                    let known: Vec<&str> = materials.iter().map(|(n, _)| n.as_str()).collect();
                    invalid(
                        key,
                        s.span(),
                        format!("unknown material `{}` (known: {})", s.get_ref(), known.join(", ")),
                    )
                })
        };
        let mut segments = Vec::new();
        for (i, w) in wf.walls.iter().enumerate() {
            let key = format!("walls[{i}].material");
            let material = find_mat(&key, &w.material)?;
            if w.from == w.to {
                return Err(invalid(
                    &format!("walls[{i}]"),
                    w.material.span(),
                    "wall has zero length".into(),
                ));
            }
            segments.push(Segment {
                a_m: w.from,
                b_m: w.to,
                material,
                height_m: w.height_m,
            });
        }
        for (i, b) in wf.boxes.iter().enumerate() {
            let material = find_mat(&format!("boxes[{i}].material"), &b.material)?;
            let (lo, hi) = (*b.min.get_ref(), b.max);
            if hi[0] <= lo[0] || hi[1] <= lo[1] {
                return Err(invalid(
                    &format!("boxes[{i}].min"),
                    b.min.span(),
                    "min must be below max".into(),
                ));
            }
            let c = [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]];
            for k in 0..4 {
                segments.push(Segment {
                    a_m: c[k],
                    b_m: c[(k + 1) % 4],
                    material,
                    height_m: b.height_m,
                });
            }
        }
        let mut people = Vec::new();
        for (i, p) in wf.people.iter().enumerate() {
            if p.path.get_ref().len() < 2 {
                return Err(invalid(
                    &format!("people[{i}].path"),
                    p.path.span(),
                    "needs at least 2 waypoints".into(),
                ));
            }
            people.push(Person {
                path_m: p.path.get_ref().clone(),
                speed_mps: p.speed_mps,
                start_s: p.start_s,
                radius_m: p.radius_m,
                rcs_dbsm: p.rcs_dbsm,
                dwell_s: p.dwell_s,
            });
        }
        let robot = wf.robot.unwrap_or_default();
        let plan_span = wf.plan.span();
        let pf = wf.plan.get_ref();
        if pf.mode != "sequence" {
            return Err(invalid(
                "plan.mode",
                plan_span,
                format!("unsupported mode `{}` (only \"sequence\")", pf.mode),
            ));
        }
        let mut plan = Vec::new();
        for (i, s) in pf.steps.iter().enumerate() {
            let key = |k: &str| format!("plan.steps[{i}].{k}");
            let step = match s.kind.as_str() {
                "straight" => {
                    if s.distance_m.is_some() == s.duration_s.is_some() {
                        return Err(invalid(
                            &key("distance_m"),
                            plan_span.clone(),
                            "a straight step needs exactly one of distance_m, duration_s".into(),
                        ));
                    }
                    let frac = s.speed.unwrap_or(1.0);
                    if !(frac > 0.0 && frac <= 1.0) {
                        return Err(invalid(
                            &key("speed"),
                            plan_span.clone(),
                            format!("speed = {frac} must be a fraction of full speed in (0, 1]"),
                        ));
                    }
                    let speed_mps = frac * robot.full_speed_mps;
                    PlanStep::Straight {
                        distance_m: s.distance_m,
                        duration_s: s.duration_s,
                        speed_mps,
                    }
                }
                "turn" => {
                    let angle_deg = s.angle_deg.ok_or_else(|| {
                        invalid(
                            &key("angle_deg"),
                            plan_span.clone(),
                            "a turn needs angle_deg".into(),
                        )
                    })?;
                    let frac = s.speed.unwrap_or(1.0);
                    if !(frac > 0.0 && frac <= 1.0) {
                        return Err(invalid(
                            &key("speed"),
                            plan_span.clone(),
                            format!("speed = {frac} must be a fraction of full turn in (0, 1]"),
                        ));
                    }
                    PlanStep::Turn {
                        angle_deg,
                        speed_mps: frac * robot.full_speed_mps,
                    }
                }
                "pause" => PlanStep::Pause {
                    duration_s: s.duration_s.ok_or_else(|| {
                        invalid(
                            &key("duration_s"),
                            plan_span.clone(),
                            "a pause needs duration_s".into(),
                        )
                    })?,
                },
                other => {
                    return Err(invalid(
                        &key("kind"),
                        plan_span.clone(),
                        format!("unknown step kind `{other}` (straight, turn, pause)"),
                    ));
                }
            };
            plan.push(step);
        }
        let plan_toml = toml::to_string(&PlanWrapper { plan: pf }).unwrap_or_default();
        Ok(World {
            name: wf.world.name,
            description: wf.world.description,
            materials,
            segments,
            people,
            start: Pose2 {
                x_m: wf.start.x_m,
                y_m: wf.start.y_m,
                yaw_rad: wf.start.yaw_deg.to_radians(),
            },
            robot,
            plan,
            plan_toml,
        })
    }

    /// The material of a segment.
    pub fn material_of(&self, seg: &Segment) -> Material {
        self.materials
            .get(seg.material)
            .map(|(_, m)| *m)
            .unwrap_or_else(|| builtin_materials()["concrete"])
    }

    /// Name of a segment's material.
    pub fn material_name(&self, seg: &Segment) -> &str {
        self.materials
            .get(seg.material)
            .map(|(n, _)| n.as_str())
            .unwrap_or("?")
    }

    /// Segments transformed into the map frame (start pose = origin).
    pub fn segments_in_map(&self) -> Vec<Segment> {
        self.segments
            .iter()
            .map(|s| Segment {
                a_m: self.start.inverse_apply(s.a_m),
                b_m: self.start.inverse_apply(s.b_m),
                ..s.clone()
            })
            .collect()
    }

    /// Axis-aligned bounds (min, max) of all segments in the world frame.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        bounds_of(&self.segments)
    }
}

/// Axis-aligned bounds (min, max) of segments.
pub fn bounds_of(segs: &[Segment]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for s in segs {
        for p in [s.a_m, s.b_m] {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if !lo[0].is_finite() {
        return ([0.0, 0.0], [0.0, 0.0]);
    }
    (lo, hi)
}

/// Ray–segment intersection: distance `t` along the unit ray from `o` in direction `d`, if it hits.
pub fn ray_segment(o: [f64; 2], d: [f64; 2], s: &Segment) -> Option<f64> {
    let e = [s.b_m[0] - s.a_m[0], s.b_m[1] - s.a_m[1]];
    let denom = d[0] * e[1] - d[1] * e[0];
    if denom.abs() < 1e-12 {
        return None;
    }
    let w = [s.a_m[0] - o[0], s.a_m[1] - o[1]];
    let t = (w[0] * e[1] - w[1] * e[0]) / denom;
    let u = (w[0] * d[1] - w[1] * d[0]) / denom;
    if t > 1e-9 && (0.0..=1.0).contains(&u) {
        Some(t)
    } else {
        None
    }
}

/// Distance from point `p` to segment `s`.
pub fn point_segment_distance(p: [f64; 2], s: &Segment) -> f64 {
    let e = [s.b_m[0] - s.a_m[0], s.b_m[1] - s.a_m[1]];
    let l2 = e[0] * e[0] + e[1] * e[1];
    let t = if l2 > 0.0 {
        (((p[0] - s.a_m[0]) * e[0] + (p[1] - s.a_m[1]) * e[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [s.a_m[0] + t * e[0], s.a_m[1] + t * e[1]];
    (p[0] - q[0]).hypot(p[1] - q[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_builtin_worlds_parse() {
        for n in World::builtin_names() {
            let w = World::builtin(n).unwrap();
            assert!(!w.segments.is_empty(), "{n}");
            assert!(!w.plan.is_empty(), "{n}");
        }
        assert!(!World::builtin("hallway_people").unwrap().people.is_empty());
    }

    /// The planned path keeps the robot clear of every surface (half the track plus 5 cm), so no world
    /// drives the robot through a wall.
    #[test]
    fn planned_paths_keep_clear_of_the_walls() {
        use crate::robot::{ScriptOptions, scripted_trajectory};
        for n in World::builtin_names() {
            let w = World::builtin(n).unwrap();
            let body = scripted_trajectory(&w.plan, &w.robot, w.start, &ScriptOptions::default());
            let clearance = body
                .iter()
                .flat_map(|b| {
                    w.segments
                        .iter()
                        .map(move |s| point_segment_distance([b.pose.x_m, b.pose.y_m], s))
                })
                .fold(f64::INFINITY, f64::min);
            assert!(clearance >= w.robot.track_m / 2.0 + 0.05, "{n}: {clearance:.3} m");
        }
    }

    #[test]
    fn unknown_material_names_file_key_and_line() {
        let text = "[world]\nname = \"x\"\n[start]\nx_m = 0.0\ny_m = 0.0\n[[walls]]\nfrom = [0.0, 0.0]\nto = [1.0, 0.0]\nmaterial = \"unobtainium\"\n[plan]\nmode = \"sequence\"\nsteps = []\n";
        let e = World::from_toml_str(text, "w.toml").unwrap_err().to_string();
        assert!(e.contains("w.toml:9"), "{e}");
        assert!(e.contains("walls[0].material"), "{e}");
        assert!(e.contains("unobtainium"), "{e}");
    }

    #[test]
    fn syntax_error_names_line_and_key() {
        let text = "[world]\nname = \"x\"\n[start]\nx_m = 0.0\ny_m = \"zero\"\n";
        let e = World::from_toml_str(text, "w.toml").unwrap_err().to_string();
        assert!(e.starts_with("w.toml:5:"), "{e}");
    }

    #[test]
    fn plan_round_trips_as_toml() {
        let w = World::builtin("thesis_hallway").unwrap();
        assert!(w.plan_toml.contains("[plan]"), "{}", w.plan_toml);
        assert!(w.plan_toml.contains("straight"));
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
            let _ = World::from_toml_str(&text, "fuzz.toml");
        }

        #[test]
        fn mangled_world_files_give_errors_not_panics(cut in 0usize..3000, byte in proptest::prelude::any::<u8>()) {
            let src = BUILTIN[0].1.as_bytes();
            let mut v = src.to_vec();
            let i = cut % v.len();
            v[i] = byte;
            let text = String::from_utf8_lossy(&v);
            let _ = World::from_toml_str(&text, "fuzz.toml");
        }
    }

    #[test]
    fn plans_parse_with_servo_pid() {
        for n in World::builtin_names() {
            let w = World::builtin(n).unwrap();
            servo_pid::Plan::from_toml_str(&w.plan_toml)
                .unwrap_or_else(|e| panic!("{n}: {e}\n{}", w.plan_toml));
        }
    }

    #[test]
    fn person_walks_back_and_forth() {
        let p = Person {
            path_m: vec![[0.0, 0.0], [2.0, 0.0]],
            speed_mps: 1.0,
            start_s: 1.0,
            radius_m: 0.2,
            rcs_dbsm: 0.0,
            dwell_s: 0.0,
        };
        assert_eq!(p.state_at(0.5).0, [0.0, 0.0]);
        let (pos, vel) = p.state_at(2.0);
        assert!((pos[0] - 1.0).abs() < 1e-9 && vel[0] > 0.0);
        let (pos, vel) = p.state_at(4.0);
        assert!((pos[0] - 1.0).abs() < 1e-9 && vel[0] < 0.0);
    }

    #[test]
    fn person_stops_and_goes() {
        let p = Person {
            path_m: vec![[0.0, 0.0], [2.0, 0.0]],
            speed_mps: 1.0,
            start_s: 0.0,
            radius_m: 0.2,
            rcs_dbsm: 0.0,
            dwell_s: 3.0,
        };
        // walks 0-2 s, stands at the far end 2-5 s, walks back 5-7 s, stands 7-10 s
        let (pos, vel) = p.state_at(3.5);
        assert!(
            (pos[0] - 2.0).abs() < 1e-9 && vel == [0.0, 0.0],
            "{pos:?} {vel:?}"
        );
        let (pos, vel) = p.state_at(6.0);
        assert!((pos[0] - 1.0).abs() < 1e-9 && vel[0] < 0.0);
        let (pos, vel) = p.state_at(8.0);
        assert!(pos[0].abs() < 1e-9 && vel == [0.0, 0.0]);
        let (pos, vel) = p.state_at(10.5);
        assert!((pos[0] - 0.5).abs() < 1e-9 && vel[0] > 0.0);
    }

    #[test]
    fn ray_hits_segment_at_distance() {
        let s = Segment {
            a_m: [2.0, -1.0],
            b_m: [2.0, 1.0],
            material: 0,
            height_m: 1.0,
        };
        assert!((ray_segment([0.0, 0.0], [1.0, 0.0], &s).unwrap() - 2.0).abs() < 1e-12);
        assert!(ray_segment([0.0, 0.0], [-1.0, 0.0], &s).is_none());
    }
}
