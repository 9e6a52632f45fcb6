//! The base station (`radarmap fleet`): subscribes to every robot over Zenoh, aligns each robot's map into
//! the building frame, fuses them, serves the fused map over iceoryx2 (the `map` service, as the daemon
//! does) and saves it as map_saver PGM + YAML.
//!
//! The work is [`fleet::transport::StationLoop`] (ingest, snapshot catch-up, align, fuse); this module adds
//! the outputs, the stop conditions and the report.
//!
//! With a live view (`[live]`, `radarmap fleet --live`) the station serves the daemon's Foxglove WebSocket
//! server ([`crate::foxglove_live::LiveServer`], same topics and schemas): the fused map on `/map` (frame
//! `map` = the building frame), every aligned robot's pose as a `/tf` transform `map`→`<robot id>`, its
//! status on [`TOPIC_FLEET_STATUS`] (per robot: how it was aligned, the transform, score, the last refusal;
//! refused messages by reason; snapshot queries), and a `/log` line whenever a robot is aligned or its match
//! is refused.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::fleet::FleetSection;
use crate::share::{self, MapHeader, MapMsg, ShareConfig, ShareMsg};

/// How to run the station.
#[derive(Debug, Clone)]
pub struct StationOptions {
    /// `[fleet]` (Zenoh, accepted robots, start poses, alignment).
    pub fleet: FleetSection,
    /// The grid the robots map with.
    pub grid: ogm::GridConfig,
    /// Serve the fused map over iceoryx2.
    pub share: Option<ShareConfig>,
    /// At the stop (and every `save_interval`), write the fused map as STEM.pgm + STEM.yaml.
    pub save_map: Option<PathBuf>,
    /// How often to save while running (`None`: only at the stop).
    pub save_interval: Option<Duration>,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Stop when this is set.
    pub shutdown: Arc<AtomicBool>,
    /// Fit straight walls into the saved map, as the daemon does (`[mapping.walls]`).
    pub walls: Option<ogm::WallConfig>,
    /// Serve the Foxglove live view (`[live]`).
    pub live: Option<crate::foxglove_live::LiveConfig>,
}

/// Topic of the station's status in the live view (JSON, schema `radarmap.FleetStatus`).
pub const TOPIC_FLEET_STATUS: &str = "/fleet/status";

/// How often the live view gets the robots' poses and the status.
const LIVE_POSE_PERIOD: Duration = Duration::from_millis(200);
/// See [`LIVE_POSE_PERIOD`].
const LIVE_STATUS_PERIOD: Duration = Duration::from_secs(1);

/// The status channel's schema.
fn fleet_status_schema() -> crate::record::channels::SchemaDef {
    let doc = serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "radarmap.FleetStatus",
        "type": "object",
        "properties": {
            "stamp_ns": {"type": "integer"},
            "robots": {"type": "array", "items": {"type": "object", "properties": {
                "robot": {"type": "string"}, "aligned_by": {"type": ["string", "null"]},
                "x_m": {"type": ["number", "null"]}, "y_m": {"type": ["number", "null"]},
                "yaw_deg": {"type": ["number", "null"]}, "score": {"type": ["number", "null"]},
                "matched": {"type": "integer"}, "overlap": {"type": "integer"},
                "refused_alignments": {"type": "integer"}, "last_refusal": {"type": ["string", "null"]},
                "map_seq": {"type": "integer"}, "known_cells": {"type": "integer"},
                "messages": {"type": "integer"}, "gaps": {"type": "integer"},
                "silent_s": {"type": "number"}}}},
            "refused": {"type": "object"},
            "refused_total": {"type": "integer"},
            "snapshot_queries": {"type": "integer"},
            "snapshot_replies": {"type": "integer"},
            "fused_known_cells": {"type": "integer"},
        },
    });
    crate::record::channels::SchemaDef {
        name: "radarmap.FleetStatus".into(),
        encoding: "jsonschema".into(),
        data: doc.to_string().into_bytes(),
        message_encoding: "json".into(),
    }
}

/// The station's state as the status message.
pub fn fleet_status_json(sl: &fleet::transport::StationLoop, stamp_ns: u64) -> serde_json::Value {
    let now_ns = sl
        .station
        .robots()
        .values()
        .map(|r| r.last_heard_ns)
        .max()
        .unwrap_or(0);
    let robots: Vec<serde_json::Value> = sl
        .station
        .robots()
        .iter()
        .map(|(id, r)| {
            let a = r.alignment.map(|(a, _)| a);
            serde_json::json!({
                "robot": id,
                "aligned_by": r.alignment.map(|(_, s)| match s {
                    fleet::AlignSource::Configured => "start_pose",
                    fleet::AlignSource::Reference => "reference",
                    fleet::AlignSource::Matched => "map_matching",
                }),
                "x_m": a.map(|a| a.x_m),
                "y_m": a.map(|a| a.y_m),
                "yaw_deg": a.map(|a| a.yaw_rad.to_degrees()),
                "score": a.and_then(|a| a.score.is_finite().then_some(a.score)),
                "matched": a.map_or(0, |a| a.matched),
                "overlap": a.map_or(0, |a| a.overlap),
                "refused_alignments": r.refused_alignments,
                "last_refusal": r.last_refusal,
                "map_seq": r.map.seq(),
                "known_cells": r.map.grid().known_cell_count(),
                "messages": r.messages,
                "gaps": r.gaps,
                "silent_s": now_ns.saturating_sub(r.last_heard_ns) as f64 / 1e9,
            })
        })
        .collect();
    serde_json::json!({
        "stamp_ns": stamp_ns,
        "robots": robots,
        "refused": sl.station.refused(),
        "refused_total": sl.station.refused_total(),
        "snapshot_queries": sl.snapshot_queries,
        "snapshot_replies": sl.snapshot_replies,
        "fused_known_cells": sl.station.fused().known_cell_count(),
    })
}

/// The station's live view: the daemon's server, fed from the station's loop.
struct StationLive {
    server: crate::foxglove_live::LiveServer,
    last_pose: Option<Instant>,
    last_status: Option<Instant>,
    /// per robot: the alignment and refusal last told on `/log`
    told: BTreeMap<String, (Option<fleet::Alignment>, Option<String>)>,
}

impl StationLive {
    fn start(cfg: &crate::foxglove_live::LiveConfig) -> Result<StationLive, StationError> {
        let server = crate::foxglove_live::LiveServer::start_with(
            cfg,
            &[crate::foxglove_live::ExtraChannel {
                topic: TOPIC_FLEET_STATUS.into(),
                schema: fleet_status_schema(),
            }],
        )
        .map_err(|e| StationError::Live(e.to_string()))?;
        tracing::info!(
            target: "radarmap",
            "live view: Foxglove WebSocket server on ws://{}:{} (Foxglove: Open connection)",
            cfg.bind,
            server.port()
        );
        Ok(StationLive {
            server,
            last_pose: None,
            last_status: None,
            told: BTreeMap::new(),
        })
    }

    /// The fused map, when it was rebuilt.
    fn map(&self, sl: &fleet::transport::StationLoop) {
        let array = sl.station.fused().to_occupancy_array(crate::MAP_CELL_VALUES);
        self.server.publish_map_owned(crate::clock::monotonic_ns(), array);
    }

    /// Poses, status and news, at their rates.
    fn tick(&mut self, sl: &fleet::transport::StationLoop) {
        self.server.tick();
        let now_ns = crate::clock::monotonic_ns();
        if self.last_pose.is_none_or(|t| t.elapsed() >= LIVE_POSE_PERIOD) {
            self.last_pose = Some(Instant::now());
            for (id, r) in sl.station.robots() {
                let (Some((a, _)), Some(p)) = (r.alignment, r.pose) else {
                    continue;
                };
                let q = fleet::align::transform(a.pose(), [p.x_m, p.y_m]);
                let rec = crate::record::PoseRecord {
                    stamp_ns: now_ns,
                    x_m: q[0],
                    y_m: q[1],
                    yaw_rad: a.yaw_rad + p.yaw_rad,
                    v_forward_mps: 0.0,
                    v_lateral_mps: 0.0,
                    yaw_rate_rps: 0.0,
                    covariance: [0.0; 9],
                };
                let mut t = crate::record::channels::pose_transform(&rec);
                t.child_frame_id = id.clone();
                self.server.publish_transform(now_ns, &t);
            }
        }
        if self.last_status.is_none_or(|t| t.elapsed() >= LIVE_STATUS_PERIOD) {
            self.last_status = Some(Instant::now());
            let json = fleet_status_json(sl, now_ns).to_string();
            self.server
                .publish_raw(TOPIC_FLEET_STATUS, now_ns, json.as_bytes());
        }
        for (id, r) in sl.station.robots() {
            let now = (r.alignment.map(|(a, _)| a), r.last_refusal.clone());
            let told = self.told.get(id);
            let (aligned_changed, refusal_changed) = match told {
                None => (now.0.is_some(), now.1.is_some()),
                Some(t) => (
                    now.0.map(|a| (a.x_m, a.y_m, a.yaw_rad)) != t.0.map(|a| (a.x_m, a.y_m, a.yaw_rad)),
                    now.1.is_some() && now.1 != t.1,
                ),
            };
            let say = |level: crate::record::LogLevel, message: String| {
                self.server.publish_event(&crate::record::RecordEvent::Log {
                    stamp_ns: now_ns,
                    level,
                    target: "radarmap::fleet".into(),
                    message,
                });
            };
            if aligned_changed && let Some(a) = now.0 {
                let score = if a.score.is_finite() {
                    format!("score {:.2}", a.score)
                } else {
                    "no score yet".into()
                };
                say(
                    crate::record::LogLevel::Info,
                    format!(
                        "{id} aligned at ({:.3}, {:.3}, {:.2}°), {score}",
                        a.x_m,
                        a.y_m,
                        a.yaw_rad.to_degrees()
                    ),
                );
            }
            if refusal_changed && let Some(why) = &now.1 {
                say(crate::record::LogLevel::Warning, format!("{id}: {why}"));
            }
            self.told.insert(id.clone(), now);
        }
    }
}

/// Errors of the station.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// Zenoh.
    #[error("fleet transport: {0}")]
    Transport(#[from] fleet::transport::TransportError),
    /// The grid config.
    #[error("grid: {0}")]
    Grid(#[from] ogm::ConfigError),
    /// The live view did not start.
    #[error("live view: {0}")]
    Live(String),
    /// Writing the map.
    #[error("writing {path}: {reason}")]
    Write {
        /// the file
        path: PathBuf,
        /// why
        reason: String,
    },
}

/// One robot in the report.
#[derive(Debug, Clone, Serialize)]
pub struct RobotReport {
    /// id
    pub robot: String,
    /// its alignment (robot frame → building frame), if accepted
    pub alignment: Option<fleet::Alignment>,
    /// how it was found
    pub source: Option<fleet::AlignSource>,
    /// why the last attempt was refused
    pub last_refusal: Option<String>,
    /// alignment attempts refused as poor matches
    pub refused_alignments: u64,
    /// accepted bytes from it
    pub bytes: u64,
    /// accepted messages
    pub messages: u64,
    /// bytes per second over the run
    pub bytes_per_s: f64,
    /// map updates after a gap
    pub gaps: u64,
    /// the newest map update applied
    pub map_seq: u64,
    /// observed cells of its map
    pub known_cells: usize,
}

/// What the station did.
#[derive(Debug, Clone, Serialize)]
pub struct StationReport {
    /// wall time, s
    pub run_s: f64,
    /// CPU time of the station's thread (ingest, align, fuse, outputs), s
    pub station_cpu_s: f64,
    /// the same as a share of one core
    pub station_cpu_percent: f64,
    /// per robot
    pub robots: Vec<RobotReport>,
    /// refused messages by reason
    pub refused: BTreeMap<String, u64>,
    /// snapshot queries made / replies received
    pub snapshot_queries: u64,
    /// see `snapshot_queries`
    pub snapshot_replies: u64,
    /// received messages dropped because the station's queue was full
    pub queue_drops: u64,
    /// fused map rebuilds
    pub fusions: u64,
    /// observed cells of the fused map
    pub fused_known_cells: usize,
    /// maps served over iceoryx2
    pub shared_maps: u64,
}

/// The report of a station's state.
pub fn report(
    sl: &fleet::transport::StationLoop,
    run_s: f64,
    cpu_s: f64,
    fusions: u64,
    shared_maps: u64,
) -> StationReport {
    let robots = sl
        .station
        .robots()
        .iter()
        .map(|(id, r)| RobotReport {
            robot: id.clone(),
            alignment: r.alignment.map(|(a, _)| a),
            source: r.alignment.map(|(_, s)| s),
            last_refusal: r.last_refusal.clone(),
            refused_alignments: r.refused_alignments,
            bytes: r.bytes,
            messages: r.messages,
            bytes_per_s: r.bytes as f64 / run_s.max(1e-3),
            gaps: r.gaps,
            map_seq: r.map.seq(),
            known_cells: r.map.grid().known_cell_count(),
        })
        .collect();
    StationReport {
        run_s,
        station_cpu_s: cpu_s,
        station_cpu_percent: 100.0 * cpu_s / run_s.max(1e-3),
        robots,
        refused: sl
            .station
            .refused()
            .iter()
            .map(|(k, v)| ((*k).to_string(), *v))
            .collect(),
        snapshot_queries: sl.snapshot_queries,
        snapshot_replies: sl.snapshot_replies,
        queue_drops: sl.link.dropped.load(Ordering::Relaxed),
        fusions,
        fused_known_cells: sl.station.fused().known_cell_count(),
        shared_maps,
    }
}

/// The station's config for the fleet crate.
pub fn station_config(fleet_cfg: &FleetSection, grid: &ogm::GridConfig) -> fleet::StationConfig {
    fleet::StationConfig {
        grid: grid.clone(),
        align: fleet_cfg.station.align.clone(),
        robots: (!fleet_cfg.station.robots.is_empty()).then(|| fleet_cfg.station.robots.clone()),
        start_poses: fleet_cfg
            .station
            .start_poses
            .iter()
            .map(|(k, p)| {
                (
                    k.clone(),
                    ogm::Pose2 {
                        x_m: p.x_m,
                        y_m: p.y_m,
                        yaw_rad: p.yaw_deg.to_radians(),
                    },
                )
            })
            .collect(),
        start_hints: fleet_cfg
            .station
            .start_hints
            .iter()
            .map(|(k, h)| {
                (
                    k.clone(),
                    fleet::StartHint {
                        pose: ogm::Pose2 {
                            x_m: h.x_m,
                            y_m: h.y_m,
                            yaw_rad: h.yaw_deg.to_radians(),
                        },
                        window_m: h.window_m,
                        window_rad: h.window_deg.to_radians(),
                    },
                )
            })
            .collect(),
    }
}

/// The fused map as it is saved: exported with [`crate::MAP_CELL_VALUES`], straight walls fitted when
/// configured. The wall fitter's mirror-ghost test is not applied (`observers` false): it compares a wall's
/// offset with the mean distance of the sensor positions in front of it, and the positions of several robots
/// in several rooms average into distances no single robot had (in the fleet demo it removed a true
/// corridor wall: merged F1 0.68-0.72 with it, 0.79 without, see NOTES.md); each robot's own exports keep it. `observers` true
/// applies it with every robot's aligned trail, for comparison.
pub fn fused_array(
    station: &fleet::Station,
    walls: Option<&ogm::WallConfig>,
    observers: bool,
) -> ogm::OccupancyArray {
    let array = station.fused().to_occupancy_array(crate::MAP_CELL_VALUES);
    let seen_from = if observers {
        station.observers()
    } else {
        Vec::new()
    };
    match walls {
        Some(w) if w.enabled => ogm::extract_walls_seen_from(&array, w, &seen_from).map,
        _ => array,
    }
}

fn save(map: &ogm::OccupancyArray, stem: &std::path::Path) -> Result<(), StationError> {
    ogm::save_map(map, stem, ogm::MapSaverFlavor::Ros1).map_err(|e| StationError::Write {
        path: stem.into(),
        reason: e.to_string(),
    })?;
    Ok(())
}

/// Runs the station until the duration or the shutdown flag; returns the report and the final state.
pub fn run(opts: &StationOptions) -> Result<(StationReport, fleet::transport::StationLoop), StationError> {
    let link = fleet::transport::StationLink::open(&opts.fleet.zenoh)?;
    let station = fleet::Station::new(station_config(&opts.fleet, &opts.grid))?;
    let mut sl = fleet::transport::StationLoop::new(
        link,
        station,
        Duration::from_secs_f64(opts.fleet.station.fuse_interval_s),
        Duration::from_secs_f64(opts.fleet.station.snapshot_retry_s),
    );
    tracing::info!("fleet station: listening on radarmap/**");
    // iceoryx2 ports are !Send: the publisher lives on its own thread, fed by a channel.
    let (share_tx, share_thread) = match &opts.share {
        Some(cfg) => {
            let (tx, rx) = std::sync::mpsc::sync_channel::<ShareMsg>(4);
            let cfg = cfg.clone();
            let t = std::thread::Builder::new()
                .name("fleet-share".into())
                .spawn(move || match share::run_publisher(&cfg, rx, |_, _| {}) {
                    Ok(s) => s.maps,
                    Err(e) => {
                        tracing::warn!("fleet station: iceoryx2 outputs off: {e}");
                        0
                    }
                })
                .ok();
            (Some(tx), t)
        }
        None => (None, None),
    };
    let mut live = opts.live.as_ref().map(StationLive::start).transpose()?;
    let started = Instant::now();
    let cpu0 = crate::live::metrics::thread_cpu_ns();
    let mut fusions = 0u64;
    let mut last_save = Instant::now();
    let mut last_log = Instant::now();
    loop {
        if opts.shutdown.load(Ordering::SeqCst) || opts.duration.is_some_and(|d| started.elapsed() >= d) {
            break;
        }
        if sl.run_for(Duration::from_millis(100)) {
            fusions += 1;
            if let Some(l) = &live {
                l.map(&sl);
            }
            if let Some(tx) = &share_tx {
                let array = sl.station.fused().to_occupancy_array(crate::MAP_CELL_VALUES);
                let header = MapHeader::for_array(&array, crate::clock::monotonic_ns(), "building");
                let _ = tx.try_send(ShareMsg::Map(MapMsg {
                    header,
                    cells: array.data,
                }));
            }
        }
        if let Some(l) = &mut live {
            l.tick(&sl);
        }
        if let (Some(stem), Some(every)) = (&opts.save_map, opts.save_interval)
            && last_save.elapsed() >= every
        {
            save(&fused_array(&sl.station, opts.walls.as_ref(), false), stem)?;
            last_save = Instant::now();
        }
        if last_log.elapsed() >= Duration::from_secs(10) {
            last_log = Instant::now();
            let s = &sl.station;
            let aligned = s.robots().values().filter(|r| r.alignment.is_some()).count();
            tracing::info!(
                robots = s.robots().len(),
                aligned,
                refused = s.refused_total(),
                fused_cells = s.fused().known_cell_count(),
                "fleet station"
            );
            let total: u64 = s.robots().values().map(|r| r.messages).sum();
            if s.refused_total() > total && s.refused_total() > 10 {
                tracing::warn!(
                    "fleet station: most messages refused ({:?}): check robot ids, [fleet.station] robots and \
                     the grid resolution",
                    s.refused()
                );
            }
        }
    }
    // Last word: align and fuse what arrived.
    sl.run_for(Duration::from_millis(300));
    if sl.update_now() {
        fusions += 1;
        if let Some(l) = &live {
            l.map(&sl);
        }
    }
    if let Some(mut l) = live {
        l.tick(&sl);
        l.server.stop();
    }
    let cpu_s = crate::live::metrics::thread_cpu_ns().saturating_sub(cpu0) as f64 / 1e9;
    let run_s = started.elapsed().as_secs_f64();
    if let Some(stem) = &opts.save_map {
        save(&fused_array(&sl.station, opts.walls.as_ref(), false), stem)?;
    }
    drop(share_tx);
    let shared_maps = share_thread.and_then(|t| t.join().ok()).unwrap_or(0);
    Ok((report(&sl, run_s, cpu_s, fusions, shared_maps), sl))
}

/// The report as a table.
pub fn report_markdown(r: &StationReport) -> String {
    let mut s = String::from(
        "| robot | aligned by | x (m) | y (m) | yaw (deg) | score | bytes/s | map seq | gaps |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for rb in &r.robots {
        let (x, y, yaw, score) = rb
            .alignment
            .map_or(("-".into(), "-".into(), "-".into(), "-".into()), |a| {
                (
                    format!("{:.3}", a.x_m),
                    format!("{:.3}", a.y_m),
                    format!("{:.2}", a.yaw_rad.to_degrees()),
                    if a.score.is_finite() {
                        format!("{:.2}", a.score)
                    } else {
                        "-".into()
                    },
                )
            });
        let by = match rb.source {
            Some(fleet::AlignSource::Configured) => "start pose".to_string(),
            Some(fleet::AlignSource::Reference) => "reference".to_string(),
            Some(fleet::AlignSource::Matched) => "map matching".to_string(),
            None => format!("refused: {}", rb.last_refusal.as_deref().unwrap_or("-")),
        };
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {:.0} | {} | {} |\n",
            rb.robot, by, x, y, yaw, score, rb.bytes_per_s, rb.map_seq, rb.gaps
        );
    }
    s += &format!(
        "\nrefused messages: {:?}; snapshot queries {} (replies {}); station CPU {:.1} % of a core over {:.0} s\n",
        r.refused, r.snapshot_queries, r.snapshot_replies, r.station_cpu_percent, r.run_s
    );
    s
}
