//! The Zenoh transport: a robot's publisher and the base station's link.
//!
//! Key expressions: `radarmap/<robot>/map` (tile updates), `radarmap/<robot>/pose`,
//! `radarmap/<robot>/diagnostics`, and the queryable `radarmap/<robot>/map/snapshot` that answers with every
//! tile sent so far (the catch-up path for a late or lossy link). Messages are [`crate::wire`] encoded.
//!
//! Sessions are Zenoh peers or clients ([`ZenohSettings`]): listen and connect endpoints from the config,
//! multicast scouting off unless asked for (tests use `tcp/127.0.0.1:<port>` only, so nothing leaves the
//! machine).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use zenoh::Wait;

use crate::tiles::TileTracker;
use crate::wire::{self, Message, Payload, PoseReport};

/// How to join the Zenoh network.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// `peer` or `client` (a client talks through a `zenohd` router)
    pub mode: String,
    /// endpoints to connect to, e.g. `tcp/192.168.1.10:7447`
    pub connect: Vec<String>,
    /// endpoints to listen on, e.g. `tcp/0.0.0.0:7447`
    pub listen: Vec<String>,
    /// find peers by UDP multicast (off: only the endpoints above)
    pub multicast_scouting: bool,
}

impl Default for ZenohSettings {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
        }
    }
}

/// Transport failures.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The settings did not make a Zenoh config.
    #[error("zenoh config {key}: {reason}")]
    Config {
        /// the key
        key: &'static str,
        /// why
        reason: String,
    },
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A bad robot id.
    #[error("robot id {0:?} must be 1 to 64 of [A-Za-z0-9_-]")]
    RobotId(String),
}

fn zerr(e: impl std::fmt::Display) -> TransportError {
    TransportError::Zenoh(e.to_string())
}

impl ZenohSettings {
    /// The Zenoh config.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, TransportError> {
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, key: &'static str, value: String| {
            c.insert_json5(key, &value).map_err(|e| TransportError::Config {
                key,
                reason: e.to_string(),
            })
        };
        if !matches!(self.mode.as_str(), "peer" | "client") {
            return Err(TransportError::Config {
                key: "mode",
                reason: format!("{:?} is not peer or client", self.mode),
            });
        }
        set(&mut c, "mode", json(self.mode.as_str()))?;
        set(&mut c, "connect/endpoints", json(&self.connect))?;
        set(&mut c, "listen/endpoints", json(&self.listen))?;
        set(
            &mut c,
            "scouting/multicast/enabled",
            json(&self.multicast_scouting),
        )?;
        Ok(c)
    }
}

fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    // Strings, string lists and booleans always serialise.
    serde_json::to_string(v).unwrap_or_default()
}

/// The key of a robot's topic.
pub fn key(robot: &str, topic: &str) -> String {
    format!("radarmap/{robot}/{topic}")
}

/// Bytes and messages a link has put on the wire.
#[derive(Debug, Default)]
pub struct WireCounters {
    /// payload bytes sent (map, pose, diagnostics, snapshot replies)
    pub bytes: AtomicU64,
    /// map payload bytes
    pub map_bytes: AtomicU64,
    /// messages sent
    pub messages: AtomicU64,
    /// snapshot queries answered
    pub snapshots: AtomicU64,
}

/// A robot's side: publishes its map tiles, pose and diagnostics, and answers snapshot queries.
pub struct RobotLink {
    robot: String,
    session: zenoh::Session,
    map_pub: zenoh::pubsub::Publisher<'static>,
    pose_pub: zenoh::pubsub::Publisher<'static>,
    diag_pub: zenoh::pubsub::Publisher<'static>,
    _queryable: zenoh::query::Queryable<()>,
    tracker: Arc<Mutex<TileTracker>>,
    resolution_m: f64,
    pose_seq: u64,
    counters: Arc<WireCounters>,
}

impl RobotLink {
    /// Opens a session and declares the robot's publishers and snapshot queryable.
    pub fn open(
        robot: &str,
        resolution_m: f64,
        settings: &ZenohSettings,
    ) -> Result<RobotLink, TransportError> {
        if !wire::valid_robot_id(robot) {
            return Err(TransportError::RobotId(robot.into()));
        }
        let session = zenoh::open(settings.to_zenoh()?).wait().map_err(zerr)?;
        let map_pub = session
            .declare_publisher(key(robot, "map"))
            .wait()
            .map_err(zerr)?;
        let pose_pub = session
            .declare_publisher(key(robot, "pose"))
            .wait()
            .map_err(zerr)?;
        let diag_pub = session
            .declare_publisher(key(robot, "diagnostics"))
            .wait()
            .map_err(zerr)?;
        let tracker = Arc::new(Mutex::new(TileTracker::new()));
        let counters = Arc::new(WireCounters::default());
        let (t, c, id) = (tracker.clone(), counters.clone(), robot.to_string());
        let _queryable = session
            .declare_queryable(key(robot, "map/snapshot"))
            .callback(move |query| {
                let snap = match t.lock() {
                    Ok(tr) => tr.snapshot(resolution_m),
                    Err(p) => p.into_inner().snapshot(resolution_m),
                };
                let bytes = wire::encode(&Message {
                    robot: id.clone(),
                    seq: snap.seq,
                    stamp_ns: 0,
                    payload: Payload::Map(snap),
                });
                c.bytes.fetch_add(bytes.len() as u64, Ordering::Relaxed);
                c.map_bytes.fetch_add(bytes.len() as u64, Ordering::Relaxed);
                c.snapshots.fetch_add(1, Ordering::Relaxed);
                if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                    tracing::warn!("fleet: snapshot reply failed: {e}");
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(RobotLink {
            robot: robot.into(),
            session,
            map_pub,
            pose_pub,
            diag_pub,
            _queryable,
            tracker,
            resolution_m,
            pose_seq: 0,
            counters,
        })
    }

    /// The robot id.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// What this link has sent.
    pub fn counters(&self) -> Arc<WireCounters> {
        self.counters.clone()
    }

    /// The sequence number of the newest map update.
    pub fn map_seq(&self) -> u64 {
        self.tracker.lock().map(|t| t.seq()).unwrap_or(0)
    }

    /// Publishes the tiles of `grid` that changed since the last call (nothing when none did). Returns
    /// the bytes put on the wire.
    pub fn publish_map(&self, grid: &ogm::OccupancyGrid, stamp_ns: u64) -> Result<usize, TransportError> {
        let update = {
            let mut tr = match self.tracker.lock() {
                Ok(t) => t,
                Err(p) => p.into_inner(),
            };
            tr.update(grid)
        };
        let Some(u) = update else {
            return Ok(0);
        };
        debug_assert!((u.resolution_m - self.resolution_m).abs() < 1e-9);
        let bytes = wire::encode(&Message {
            robot: self.robot.clone(),
            seq: u.seq,
            stamp_ns,
            payload: Payload::Map(u),
        });
        self.put(&self.map_pub, bytes, true)
    }

    /// Publishes the robot's pose (its map frame). Its sequence number is the newest map update's, so a
    /// station that missed updates while the map stood still still learns that it is behind.
    pub fn publish_pose(&mut self, pose: PoseReport, stamp_ns: u64) -> Result<usize, TransportError> {
        self.pose_seq += 1;
        let bytes = wire::encode(&Message {
            robot: self.robot.clone(),
            seq: self.map_seq(),
            stamp_ns,
            payload: Payload::Pose(pose),
        });
        self.put(&self.pose_pub, bytes, false)
    }

    /// Publishes the daemon's diagnostics (JSON).
    pub fn publish_diagnostics(&self, json: String, stamp_ns: u64) -> Result<usize, TransportError> {
        let bytes = wire::encode(&Message {
            robot: self.robot.clone(),
            seq: 0,
            stamp_ns,
            payload: Payload::Diagnostics(json),
        });
        self.put(&self.diag_pub, bytes, false)
    }

    /// Raw bytes on one of this robot's keys (tests: garbled messages go through the real wire).
    pub fn publish_raw(&self, topic: &str, bytes: Vec<u8>) -> Result<usize, TransportError> {
        let n = bytes.len();
        self.session
            .put(key(&self.robot, topic), bytes)
            .wait()
            .map_err(zerr)?;
        Ok(n)
    }

    fn put(
        &self,
        p: &zenoh::pubsub::Publisher<'static>,
        bytes: Vec<u8>,
        map: bool,
    ) -> Result<usize, TransportError> {
        let n = bytes.len();
        p.put(bytes).wait().map_err(zerr)?;
        self.counters.bytes.fetch_add(n as u64, Ordering::Relaxed);
        self.counters.messages.fetch_add(1, Ordering::Relaxed);
        if map {
            self.counters.map_bytes.fetch_add(n as u64, Ordering::Relaxed);
        }
        Ok(n)
    }

    /// Closes the session.
    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

/// One message as received: its key and bytes.
#[derive(Debug, Clone)]
pub struct Received {
    /// the key expression it came on
    pub key: String,
    /// the payload
    pub bytes: Vec<u8>,
}

/// The base station's side: every robot's messages into a channel, and snapshot queries.
pub struct StationLink {
    session: zenoh::Session,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    rx: crossbeam_channel::Receiver<Received>,
    /// received payload bytes
    pub bytes: Arc<AtomicU64>,
    /// received messages dropped because the channel was full
    pub dropped: Arc<AtomicU64>,
}

/// Messages waiting in the station's channel at most.
const STATION_CHANNEL: usize = 4096;

impl StationLink {
    /// Opens a session and subscribes to `radarmap/**`.
    pub fn open(settings: &ZenohSettings) -> Result<StationLink, TransportError> {
        let session = zenoh::open(settings.to_zenoh()?).wait().map_err(zerr)?;
        let (tx, rx) = crossbeam_channel::bounded(STATION_CHANNEL);
        let bytes = Arc::new(AtomicU64::new(0));
        let dropped = Arc::new(AtomicU64::new(0));
        let (b, d) = (bytes.clone(), dropped.clone());
        let _subscriber = session
            .declare_subscriber("radarmap/**")
            .callback(move |sample| {
                let payload = sample.payload().to_bytes().into_owned();
                b.fetch_add(payload.len() as u64, Ordering::Relaxed);
                let r = Received {
                    key: sample.key_expr().as_str().to_string(),
                    bytes: payload,
                };
                if tx.try_send(r).is_err() {
                    d.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(StationLink {
            session,
            _subscriber,
            rx,
            bytes,
            dropped,
        })
    }

    /// The next message, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Received> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// Asks a robot for its snapshot; the replies (normally one), waiting at most `timeout`.
    pub fn request_snapshot(&self, robot: &str, timeout: Duration) -> Result<Vec<Received>, TransportError> {
        if !wire::valid_robot_id(robot) {
            return Err(TransportError::RobotId(robot.into()));
        }
        let replies = self
            .session
            .get(key(robot, "map/snapshot"))
            .timeout(timeout)
            .wait()
            .map_err(zerr)?;
        let mut out = Vec::new();
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let payload = sample.payload().to_bytes().into_owned();
                self.bytes.fetch_add(payload.len() as u64, Ordering::Relaxed);
                out.push(Received {
                    key: sample.key_expr().as_str().to_string(),
                    bytes: payload,
                });
            }
        }
        Ok(out)
    }

    /// Closes the session.
    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

/// The base station's loop around a [`StationLink`] and a [`crate::Station`]: ingest everything that
/// arrives, align and fuse at most every `fuse_interval`, and ask robots that are behind for a snapshot (at
/// most every `snapshot_retry` per robot).
pub struct StationLoop {
    /// the link
    pub link: StationLink,
    /// the state
    pub station: crate::Station,
    /// align and fuse at most this often
    pub fuse_interval: Duration,
    /// ask one robot for a snapshot at most this often
    pub snapshot_retry: Duration,
    /// how long a snapshot query waits for its reply
    pub snapshot_timeout: Duration,
    /// snapshot queries made
    pub snapshot_queries: u64,
    /// snapshot replies received
    pub snapshot_replies: u64,
    last_fuse: Option<std::time::Instant>,
    last_query: std::collections::BTreeMap<String, std::time::Instant>,
    started: std::time::Instant,
}

impl StationLoop {
    /// A loop with the given intervals.
    pub fn new(
        link: StationLink,
        station: crate::Station,
        fuse_interval: Duration,
        snapshot_retry: Duration,
    ) -> Self {
        Self {
            link,
            station,
            fuse_interval,
            snapshot_retry,
            snapshot_timeout: Duration::from_secs(2),
            snapshot_queries: 0,
            snapshot_replies: 0,
            last_fuse: None,
            last_query: Default::default(),
            started: std::time::Instant::now(),
        }
    }

    fn now_ns(&self) -> u64 {
        self.started.elapsed().as_nanos() as u64
    }

    fn ingest(&mut self, r: &Received) {
        let now = self.now_ns();
        if let Err(e) = self.station.ingest(&r.key, &r.bytes, now) {
            // Counted always; said for the first of each reason and then every 100th.
            let n = self.station.refused().get(e.reason()).copied().unwrap_or(0);
            if n == 1 || n % 100 == 0 {
                tracing::warn!(
                    "fleet: refused a message on {} ({n} {} so far): {e}",
                    r.key,
                    e.reason()
                );
            }
        }
    }

    /// Runs for `budget`: returns `true` if the fused map was rebuilt.
    pub fn run_for(&mut self, budget: Duration) -> bool {
        let end = std::time::Instant::now() + budget;
        let mut rebuilt = false;
        loop {
            let now = std::time::Instant::now();
            if now >= end {
                break;
            }
            let wait = (end - now).min(Duration::from_millis(20));
            if let Some(r) = self.link.recv_timeout(wait) {
                self.ingest(&r);
                // Drain what is queued.
                while let Some(r) = self.link.recv_timeout(Duration::ZERO) {
                    self.ingest(&r);
                }
            }
            for robot in self.station.needing_snapshot() {
                let due = self
                    .last_query
                    .get(&robot)
                    .is_none_or(|t| t.elapsed() >= self.snapshot_retry);
                if !due {
                    continue;
                }
                self.last_query.insert(robot.clone(), std::time::Instant::now());
                self.snapshot_queries += 1;
                match self.link.request_snapshot(&robot, self.snapshot_timeout) {
                    Ok(replies) => {
                        for r in replies {
                            self.snapshot_replies += 1;
                            let key = key(&robot, "map");
                            let now = self.now_ns();
                            if let Err(e) = self.station.ingest(&key, &r.bytes, now) {
                                tracing::warn!("fleet: refused {robot}'s snapshot: {e}");
                            }
                        }
                    }
                    Err(e) => tracing::warn!("fleet: snapshot query to {robot} failed: {e}"),
                }
            }
            if self.last_fuse.is_none_or(|t| t.elapsed() >= self.fuse_interval) {
                self.last_fuse = Some(std::time::Instant::now());
                rebuilt |= self.station.update();
            }
        }
        rebuilt
    }

    /// Aligns and fuses now, whatever the interval.
    pub fn update_now(&mut self) -> bool {
        self.last_fuse = Some(std::time::Instant::now());
        self.station.update()
    }
}
