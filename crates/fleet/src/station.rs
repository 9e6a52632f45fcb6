//! The base station's state, transport-free: every robot's map as received, its alignment into the building
//! frame, the fused map, and the count of refused messages by reason.
//!
//! [`Station::ingest`] takes one message as it came off the wire, with the key expression it came on
//! (`radarmap/<robot>/map`, `/pose`, `/diagnostics`). It is refused, counted and never merged when it does
//! not decode ([`crate::wire::decode`]), when the id inside is not the id in the key (a robot publishing
//! under another's name), when the robot is not one the station was told to accept, when the key names no
//! known topic or the payload is not of the key's kind, or when its cell size is not the station's.
//!
//! [`Station::update`] aligns every robot not yet aligned (a configured start pose first, else by matching
//! its map against the fused map of those aligned; when no start pose is configured at all, the frame of
//! the robot with the smallest id defines the building frame; when one is, the others wait for that robot)
//! and fuses. A robot that stops sending keeps its last map in the fusion; one
//! that returns resumes from where its sequence numbers say (a gap asks for a snapshot).

use std::collections::BTreeMap;

use ogm::{GridConfig, OccupancyGrid, Pose2};

use crate::align::{AlignConfig, AlignError, Alignment, Reference, score_alignment};
use crate::tiles::{Applied, RemoteMap};
use crate::wire::{self, DecodeError, Payload, PoseReport};

/// Spacing of a robot's remembered trail, m.
const TRAIL_STEP_M: f64 = 0.1;
/// Most trail points kept per robot (100 km at 10 cm).
const MAX_TRAIL: usize = 1_000_000;

/// What the station accepts and how it aligns.
#[derive(Debug, Clone)]
pub struct StationConfig {
    /// the grid every robot maps with (resolution and clamps)
    pub grid: GridConfig,
    /// alignment parameters
    pub align: AlignConfig,
    /// accept only these robots (`None`: any valid id)
    pub robots: Option<Vec<String>>,
    /// known start poses in the building frame
    pub start_poses: BTreeMap<String, Pose2>,
    /// rough starts: matching searches only near them
    pub start_hints: BTreeMap<String, crate::align::StartHint>,
}

/// How a robot's alignment was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlignSource {
    /// from the configured start pose
    Configured,
    /// the first robot: its frame is the building frame
    Reference,
    /// by matching its map against the fused map
    Matched,
}

/// One robot as the station knows it.
#[derive(Debug)]
pub struct RobotState {
    /// its map, its own frame
    pub map: RemoteMap,
    /// its alignment, once accepted
    pub alignment: Option<(Alignment, AlignSource)>,
    /// why the last alignment attempt failed
    pub last_refusal: Option<String>,
    /// alignment attempts refused
    pub refused_alignments: u64,
    /// the last pose it reported (its frame)
    pub pose: Option<PoseReport>,
    /// where it has been (its frame, a point every 10 cm of its reported poses)
    pub trail: Vec<[f64; 2]>,
    /// its last diagnostics JSON
    pub diagnostics: Option<String>,
    /// bytes of accepted messages
    pub bytes: u64,
    /// accepted messages
    pub messages: u64,
    /// map updates applied after a gap
    pub gaps: u64,
    /// stale map updates ignored
    pub stale: u64,
    /// station clock of the last accepted message, ns
    pub last_heard_ns: u64,
    /// occupied cells of its map when it was last aligned by matching
    pub aligned_points: usize,
    /// a pose said the robot's map is newer than ours (updates were missed while its map stood still)
    pub behind: bool,
    /// the map version last aligned/fused
    fused_version: u64,
}

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// the key is not `radarmap/<robot>/<topic>`
    #[error("key {0:?} is not radarmap/<robot>/(map|pose|diagnostics)")]
    BadKey(String),
    /// did not decode
    #[error("garbled: {0}")]
    Garbled(#[from] DecodeError),
    /// the id inside is not the key's
    #[error("robot id {inside:?} on {key_robot:?}'s key")]
    WrongRobot {
        /// the id in the message
        inside: String,
        /// the id in the key
        key_robot: String,
    },
    /// not in the accepted list
    #[error("robot {0:?} is not accepted")]
    UnknownRobot(String),
    /// the payload is not of the key's kind
    #[error("a {payload} message on the {topic} key")]
    WrongTopic {
        /// the key's topic
        topic: String,
        /// what came
        payload: &'static str,
    },
    /// another cell size
    #[error("cell size {got} m, the station maps at {want} m")]
    Resolution {
        /// sent
        got: f64,
        /// ours
        want: f64,
    },
}

impl Refusal {
    /// The counter this refusal goes to.
    pub fn reason(&self) -> &'static str {
        match self {
            Refusal::BadKey(_) => "bad_key",
            Refusal::Garbled(_) => "garbled",
            Refusal::WrongRobot { .. } => "wrong_robot",
            Refusal::UnknownRobot(_) => "unknown_robot",
            Refusal::WrongTopic { .. } => "wrong_topic",
            Refusal::Resolution { .. } => "resolution",
        }
    }
}

/// What an accepted message did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ingested {
    /// map tiles applied
    Map {
        /// the robot
        robot: String,
        /// in order, after a gap, or stale
        applied: Applied,
    },
    /// a pose
    Pose(String),
    /// diagnostics
    Diagnostics(String),
}

/// The base station.
#[derive(Debug)]
pub struct Station {
    cfg: StationConfig,
    robots: BTreeMap<String, RobotState>,
    refused: BTreeMap<&'static str, u64>,
    fused: OccupancyGrid,
    fused_version: u64,
}

/// Splits `radarmap/<robot>/<topic>`.
pub fn parse_key(key: &str) -> Option<(&str, &str)> {
    let mut it = key.split('/');
    let (Some("radarmap"), Some(robot), Some(topic)) = (it.next(), it.next(), it.next()) else {
        return None;
    };
    // The snapshot reply comes on radarmap/<robot>/map/snapshot.
    match (topic, it.next(), it.next()) {
        (_, None, _) | ("map", Some("snapshot"), None) => Some((robot, topic)),
        _ => None,
    }
}

impl Station {
    /// An empty station.
    pub fn new(cfg: StationConfig) -> Result<Station, ogm::ConfigError> {
        let fused = OccupancyGrid::new(cfg.grid.clone())?;
        Ok(Station {
            cfg,
            robots: BTreeMap::new(),
            refused: BTreeMap::new(),
            fused,
            fused_version: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &StationConfig {
        &self.cfg
    }

    /// The robots heard from, by id.
    pub fn robots(&self) -> &BTreeMap<String, RobotState> {
        &self.robots
    }

    /// Refused messages by reason.
    pub fn refused(&self) -> &BTreeMap<&'static str, u64> {
        &self.refused
    }

    /// All refused messages.
    pub fn refused_total(&self) -> u64 {
        self.refused.values().sum()
    }

    /// The fused map (building frame), as of the last [`Station::update`].
    pub fn fused(&self) -> &OccupancyGrid {
        &self.fused
    }

    /// Bumped whenever the fused map is rebuilt.
    pub fn fused_version(&self) -> u64 {
        self.fused_version
    }

    /// Where the aligned robots have been, building frame (for wall extraction's ghost test).
    pub fn observers(&self) -> Vec<[f64; 2]> {
        self.robots
            .values()
            .filter_map(|r| r.alignment.map(|(a, _)| (r, a.pose())))
            .flat_map(|(r, t)| r.trail.iter().map(move |p| crate::align::transform(t, *p)))
            .collect()
    }

    /// Robots whose maps had a gap: ask them for a snapshot.
    pub fn needing_snapshot(&self) -> Vec<String> {
        self.robots
            .iter()
            .filter(|(_, r)| r.map.needs_snapshot() || r.behind)
            .map(|(k, _)| k.clone())
            .collect()
    }

    /// Takes one message off the wire; refusals are counted by reason.
    pub fn ingest(&mut self, key: &str, bytes: &[u8], now_ns: u64) -> Result<Ingested, Refusal> {
        let r = self.ingest_inner(key, bytes, now_ns);
        if let Err(e) = &r {
            *self.refused.entry(e.reason()).or_default() += 1;
        }
        r
    }

    fn ingest_inner(&mut self, key: &str, bytes: &[u8], now_ns: u64) -> Result<Ingested, Refusal> {
        let (key_robot, topic) = parse_key(key).ok_or_else(|| Refusal::BadKey(key.into()))?;
        if !matches!(topic, "map" | "pose" | "diagnostics") {
            return Err(Refusal::BadKey(key.into()));
        }
        let m = wire::decode(bytes)?;
        if m.robot != key_robot {
            return Err(Refusal::WrongRobot {
                inside: m.robot,
                key_robot: key_robot.into(),
            });
        }
        if let Some(list) = &self.cfg.robots
            && !list.contains(&m.robot)
        {
            return Err(Refusal::UnknownRobot(m.robot));
        }
        let kind = match m.payload {
            Payload::Map(_) => "map",
            Payload::Pose(_) => "pose",
            Payload::Diagnostics(_) => "diagnostics",
        };
        if kind != topic {
            return Err(Refusal::WrongTopic {
                topic: topic.into(),
                payload: kind,
            });
        }
        if let Payload::Map(u) = &m.payload {
            let want = self.cfg.grid.resolution_m;
            if (u.resolution_m - want).abs() > 1e-6 {
                return Err(Refusal::Resolution {
                    got: u.resolution_m,
                    want,
                });
            }
        }
        if !self.robots.contains_key(&m.robot) {
            let map = RemoteMap::new(self.cfg.grid.clone()).map_err(|e| {
                Refusal::Garbled(DecodeError::Invalid {
                    field: "grid",
                    reason: e.to_string(),
                })
            })?;
            self.robots.insert(
                m.robot.clone(),
                RobotState {
                    map,
                    alignment: None,
                    last_refusal: None,
                    refused_alignments: 0,
                    pose: None,
                    trail: Vec::new(),
                    diagnostics: None,
                    bytes: 0,
                    messages: 0,
                    gaps: 0,
                    stale: 0,
                    last_heard_ns: 0,
                    behind: false,
                    aligned_points: 0,
                    fused_version: u64::MAX,
                },
            );
        }
        let Some(r) = self.robots.get_mut(&m.robot) else {
            return Err(Refusal::UnknownRobot(m.robot));
        };
        r.bytes += bytes.len() as u64;
        r.messages += 1;
        r.last_heard_ns = now_ns;
        Ok(match m.payload {
            Payload::Map(u) => {
                let applied = r.map.apply(&u);
                if applied != Applied::Stale {
                    r.behind = false;
                }
                match applied {
                    Applied::AfterGap { .. } => r.gaps += 1,
                    Applied::Stale => r.stale += 1,
                    Applied::InOrder => {}
                }
                Ingested::Map {
                    robot: m.robot,
                    applied,
                }
            }
            Payload::Pose(p) => {
                // A pose carries the robot's newest map sequence number.
                if m.seq > r.map.seq() {
                    r.behind = true;
                }
                r.pose = Some(p);
                let moved = r
                    .trail
                    .last()
                    .is_none_or(|q| (q[0] - p.x_m).hypot(q[1] - p.y_m) >= TRAIL_STEP_M);
                if moved && r.trail.len() < MAX_TRAIL {
                    r.trail.push([p.x_m, p.y_m]);
                }
                Ingested::Pose(m.robot)
            }
            Payload::Diagnostics(d) => {
                r.diagnostics = Some(d);
                Ingested::Diagnostics(m.robot)
            }
        })
    }

    /// Aligns the robots not yet aligned and rebuilds the fused map if any map changed. Returns `true` when
    /// the fused map was rebuilt.
    pub fn update(&mut self) -> bool {
        // Configured poses, or the first robot as the reference frame. Whether any pose is configured is
        // the configuration's, not the robots heard so far: a robot whose map arrives before the
        // configured robot's must wait for it, not define the building frame itself (it did in one
        // `demo --fleet 2` run: robot2 at the origin, 15.7 m and 179° from its start, merged F1 0.573).
        let any_configured = !self.cfg.start_poses.is_empty();
        let mut have_reference = self.robots.values().any(|r| r.alignment.is_some());
        for (id, r) in self.robots.iter_mut() {
            if r.alignment.is_some() {
                continue;
            }
            if let Some(p) = self.cfg.start_poses.get(id) {
                let a = Alignment {
                    x_m: p.x_m,
                    y_m: p.y_m,
                    yaw_rad: p.yaw_rad,
                    score: f64::NAN,
                    matched: 0,
                    overlap: 0,
                    points: 0,
                };
                r.alignment = Some((a, AlignSource::Configured));
                have_reference = true;
            } else if !any_configured && !have_reference && r.map.grid().known_cell_count() > 0 {
                r.alignment = Some((
                    Alignment {
                        x_m: 0.0,
                        y_m: 0.0,
                        yaw_rad: 0.0,
                        score: f64::NAN,
                        matched: 0,
                        overlap: 0,
                        points: 0,
                    },
                    AlignSource::Reference,
                ));
                have_reference = true;
            }
        }
        let changed = self
            .robots
            .values()
            .any(|r| r.alignment.is_some() && r.fused_version != r.map.version());
        let pending: Vec<String> = self
            .robots
            .iter()
            .filter(|(_, r)| r.alignment.is_none())
            .map(|(k, _)| k.clone())
            .collect();
        if changed {
            self.rebuild_fused();
        }
        // Match the others against the fused map, one at a time (each accepted map joins the reference).
        let mut rebuilt = changed;
        for id in pending {
            let Some(reference) = Reference::new(&self.fused, &self.cfg.align) else {
                break;
            };
            let Some(r) = self.robots.get_mut(&id) else {
                continue;
            };
            match crate::align::align_maps_near(
                &reference,
                r.map.grid(),
                &self.cfg.align,
                self.cfg.start_hints.get(&id[..]).copied(),
            ) {
                Ok(a) => {
                    tracing::info!(
                        robot = %id,
                        x_m = a.x_m, y_m = a.y_m, yaw_deg = a.yaw_rad.to_degrees(), score = a.score,
                        "aligned by map matching"
                    );
                    r.aligned_points = a.points;
                    r.alignment = Some((a, AlignSource::Matched));
                    r.last_refusal = None;
                    self.rebuild_fused();
                    rebuilt = true;
                }
                Err(e) => {
                    if matches!(e, AlignError::PoorMatch { .. } | AlignError::Ambiguous { .. }) {
                        r.refused_alignments += 1;
                    }
                    r.last_refusal = Some(e.to_string());
                }
            }
        }
        // Maps that grew by a quarter since they were matched are matched again against the others (an early
        // match rests on little overlap).
        let grown: Vec<String> = self
            .robots
            .iter()
            .filter(|(_, r)| {
                matches!(r.alignment, Some((_, AlignSource::Matched)))
                    && r.map.grid().known_cell_count() > 0
                    && crate::align::occupied_points(r.map.grid(), self.cfg.align.occupied_probability).len()
                        * 4
                        > r.aligned_points * 5
            })
            .map(|(k, _)| k.clone())
            .collect();
        for id in grown {
            rebuilt |= self.rematch(&id);
        }
        // Scores of configured alignments against the others, for the report.
        if rebuilt {
            self.score_configured();
        }
        rebuilt
    }

    /// Matches every robot aligned by matching again, against the fusion of the others (at the end of a run,
    /// with all the overlap there will be). Returns `true` if any alignment changed.
    pub fn rematch_all(&mut self) -> bool {
        let ids: Vec<String> = self
            .robots
            .iter()
            .filter(|(_, r)| matches!(r.alignment, Some((_, AlignSource::Matched))))
            .map(|(k, _)| k.clone())
            .collect();
        let mut changed = false;
        for id in ids {
            changed |= self.rematch(&id);
        }
        if changed {
            self.score_configured();
        }
        changed
    }

    /// The fusion of every aligned robot but `id`.
    fn fuse_others(&self, id: &str) -> Option<OccupancyGrid> {
        let others: Vec<(&OccupancyGrid, Pose2)> = self
            .robots
            .iter()
            .filter(|(k, _)| k.as_str() != id)
            .filter_map(|(_, r)| r.alignment.map(|(a, _)| (r.map.grid(), a.pose())))
            .collect();
        if others.is_empty() {
            return None;
        }
        crate::fuse::fuse(&self.cfg.grid, &others).ok()
    }

    /// Matches robot `id` again against the others; keeps the old alignment if the new match is refused.
    fn rematch(&mut self, id: &str) -> bool {
        let Some(g) = self.fuse_others(id) else {
            return false;
        };
        let Some(reference) = Reference::new(&g, &self.cfg.align) else {
            return false;
        };
        let Some(r) = self.robots.get_mut(id) else {
            return false;
        };
        let points = crate::align::occupied_points(r.map.grid(), self.cfg.align.occupied_probability).len();
        match crate::align::align_maps_near(
            &reference,
            r.map.grid(),
            &self.cfg.align,
            self.cfg.start_hints.get(id).copied(),
        ) {
            Ok(a) => {
                r.aligned_points = points;
                r.alignment = Some((a, AlignSource::Matched));
                self.rebuild_fused();
                true
            }
            Err(e) => {
                // Not again until it grows once more.
                r.aligned_points = points;
                r.last_refusal = Some(e.to_string());
                false
            }
        }
    }

    fn rebuild_fused(&mut self) {
        let maps: Vec<(&OccupancyGrid, Pose2)> = self
            .robots
            .values()
            .filter_map(|r| r.alignment.map(|(a, _)| (r.map.grid(), a.pose())))
            .collect();
        if let Ok(g) = crate::fuse::fuse(&self.cfg.grid, &maps) {
            self.fused = g;
            self.fused_version += 1;
        }
        for r in self.robots.values_mut() {
            if r.alignment.is_some() {
                r.fused_version = r.map.version();
            }
        }
    }

    /// A configured robot's score: its map against the fusion of the other robots (NaN while alone).
    fn score_configured(&mut self) {
        let ids: Vec<String> = self
            .robots
            .iter()
            .filter(|(_, r)| {
                matches!(
                    r.alignment,
                    Some((_, AlignSource::Configured | AlignSource::Reference))
                )
            })
            .map(|(k, _)| k.clone())
            .collect();
        for id in ids {
            let others: Vec<(&OccupancyGrid, Pose2)> = self
                .robots
                .iter()
                .filter(|(k, r)| **k != id && r.alignment.is_some())
                .filter_map(|(_, r)| r.alignment.map(|(a, _)| (r.map.grid(), a.pose())))
                .collect();
            if others.is_empty() {
                continue;
            }
            let Ok(g) = crate::fuse::fuse(&self.cfg.grid, &others) else {
                continue;
            };
            let Some(reference) = Reference::new(&g, &self.cfg.align) else {
                continue;
            };
            if let Some(r) = self.robots.get_mut(&id)
                && let Some((a, src)) = r.alignment
            {
                let s = score_alignment(&reference, r.map.grid(), a.pose(), &self.cfg.align);
                r.alignment = Some((s, src));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tiles::TileTracker;
    use crate::wire::{Message, encode};

    fn station() -> Station {
        let mut start_poses = BTreeMap::new();
        start_poses.insert("a".to_string(), Pose2::default());
        Station::new(StationConfig {
            grid: GridConfig::with_resolution(0.05),
            align: AlignConfig::default(),
            robots: Some(vec!["a".into(), "b".into()]),
            start_poses,
            start_hints: BTreeMap::new(),
        })
        .unwrap()
    }

    fn map_msg(robot: &str, g: &OccupancyGrid, tr: &mut TileTracker) -> Vec<u8> {
        let u = tr.update(g).unwrap();
        encode(&Message {
            robot: robot.into(),
            seq: u.seq,
            stamp_ns: 0,
            payload: Payload::Map(u),
        })
    }

    #[test]
    fn refusals_are_counted_by_reason_and_merge_nothing() {
        let mut s = station();
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        g.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.0]], Some(16.0));
        let good = map_msg("a", &g, &mut TileTracker::new());
        assert!(s.ingest("radarmap/a/map", &good, 1).is_ok());
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            ("radarmap/b/map", good.clone(), "wrong_robot"),
            ("radarmap/a/pose", good.clone(), "wrong_topic"),
            ("radarmap/a/map", good[..good.len() - 1].to_vec(), "garbled"),
            (
                "radarmap/c/map",
                map_msg("c", &g, &mut TileTracker::new()),
                "unknown_robot",
            ),
            ("other/a/map", good.clone(), "bad_key"),
        ];
        for (key, bytes, reason) in &cases {
            let e = s.ingest(key, bytes, 2).unwrap_err();
            assert_eq!(e.reason(), *reason, "{key}: {e}");
        }
        let mut coarse = OccupancyGrid::new(GridConfig::with_resolution(0.1)).unwrap();
        coarse.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.0]], Some(16.0));
        let e = s
            .ingest(
                "radarmap/b/map",
                &map_msg("b", &coarse, &mut TileTracker::new()),
                3,
            )
            .unwrap_err();
        assert_eq!(e.reason(), "resolution");
        assert_eq!(s.refused_total(), 6);
        assert_eq!(s.robots().len(), 1, "only a was accepted");
        assert!(s.update());
        assert!(s.fused().is_occupied(2.0, 0.0));
    }

    #[test]
    fn a_robot_heard_before_the_configured_one_waits_for_it() {
        // Robot "b"'s map arrives first; "a" has the configured start. "b" must not become the
        // building frame's reference at the origin.
        let mut s = station();
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        g.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.0]], Some(16.0));
        s.ingest("radarmap/b/map", &map_msg("b", &g, &mut TileTracker::new()), 1)
            .unwrap();
        s.update();
        assert!(
            s.robots()["b"].alignment.is_none(),
            "{:?}",
            s.robots()["b"].alignment
        );
        assert_eq!(s.fused().known_cell_count(), 0);
        s.ingest("radarmap/a/map", &map_msg("a", &g, &mut TileTracker::new()), 2)
            .unwrap();
        s.update();
        assert!(matches!(
            s.robots()["a"].alignment,
            Some((_, AlignSource::Configured))
        ));
        assert!(!matches!(
            s.robots()["b"].alignment,
            Some((_, AlignSource::Reference))
        ));
    }

    #[test]
    fn a_pose_newer_than_the_map_asks_for_a_snapshot() {
        let mut s = station();
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
        g.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.0]], Some(16.0));
        let mut tr = TileTracker::new();
        s.ingest("radarmap/a/map", &map_msg("a", &g, &mut tr), 1).unwrap();
        assert!(s.needing_snapshot().is_empty());
        let pose = encode(&Message {
            robot: "a".into(),
            seq: 3,
            stamp_ns: 0,
            payload: Payload::Pose(PoseReport::default()),
        });
        s.ingest("radarmap/a/pose", &pose, 2).unwrap();
        assert_eq!(s.needing_snapshot(), vec!["a".to_string()]);
        // A robot that goes silent keeps its map in the fusion.
        s.update();
        assert!(s.fused().is_occupied(2.0, 0.0));
        assert!(!s.update(), "nothing changed: no rebuild");
        assert!(s.fused().is_occupied(2.0, 0.0));
    }
}
