//! `radarmap demo --fleet N`: N simulated robots in one building, each the whole daemon against its own
//! emulated radar, IMU and servos on pseudo-terminals, each publishing its map over Zenoh, and the base
//! station aligning and fusing them, all on loopback (`tcp/127.0.0.1:<free port>`, no multicast).
//!
//! The fleet is described by a `.fleet.toml` (default: the built-in `config/worlds/fleet_floor.fleet.toml`):
//! the world, and per robot an id, a start pose in the world's frame, a path, and whether the station is
//! told its start (`known_start`) or must find it by map matching. The world's frame is the building frame.
//!
//! Scores: each robot's own map against the truth it could observe (the single demo's F1), the merged map
//! against the truth all robots together could observe, and each matched robot's alignment error against
//! its true start pose, in metres and degrees.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use sim::world::World;

use crate::config::Preset;
use crate::config::fleet::{FleetSection, StartPose};
use crate::demo::{DemoError, demo_config, loaded_from, write_map};
use crate::fleet_station::{self, StationOptions, StationReport};
use crate::live::{self, RunOptions};

/// How far off the rough starts the demo gives the station for the matched robots are: x m, y m, yaw deg.
pub const HINT_ERROR: (f64, f64, f64) = (0.3, -0.2, 5.0);

/// The built-in fleet.
pub const FLEET_FLOOR: &str = include_str!("../../../config/worlds/fleet_floor.fleet.toml");
/// Its world.
pub const FLEET_FLOOR_WORLD: &str = include_str!("../../../config/worlds/fleet_floor.toml");

/// A fleet description file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetFile {
    /// the world file, relative to the fleet file
    pub world: String,
    /// the robots
    pub robots: Vec<FleetRobot>,
}

/// One robot of a fleet file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetRobot {
    /// its id
    pub id: String,
    /// the station is told its start pose
    #[serde(default)]
    pub known_start: bool,
    /// its start, world frame
    pub start: StartPose,
    /// its plan steps (the world file's `[[plan.steps]]` format)
    pub steps: Vec<toml::Value>,
}

/// How to run the fleet demo.
#[derive(Debug, Clone)]
pub struct FleetDemoOptions {
    /// robots (the first N of the fleet file)
    pub robots: usize,
    /// a `.fleet.toml`, or `None` for the built-in fleet_floor
    pub fleet_file: Option<PathBuf>,
    /// output directory
    pub out: PathBuf,
    /// seed of robot 1's simulation (robot k: seed + k - 1)
    pub seed: u64,
    /// cell size, m
    pub resolution_m: f64,
    /// give up after this long
    pub max_duration: Duration,
    /// the station serves the Foxglove live view (`radarmap demo --fleet N --live`)
    pub live: Option<crate::foxglove_live::LiveConfig>,
}

/// One robot's results.
#[derive(Debug, Clone, Serialize)]
pub struct FleetRobotResult {
    /// id
    pub robot: String,
    /// told the start pose, or matched
    pub known_start: bool,
    /// its own map's scores, against what it could observe
    pub scores: sim::score::Scores,
    /// F1 of its raw grid (no wall fitting)
    pub raw_f1: f64,
    /// the station's alignment, if accepted
    pub alignment: Option<fleet::Alignment>,
    /// alignment error: distance between the aligned and the true start, m
    pub alignment_error_m: Option<f64>,
    /// alignment error: heading, degrees
    pub alignment_error_deg: Option<f64>,
    /// its true start, building frame: x m, y m, yaw deg
    pub true_start: [f64; 3],
    /// the best rigid fit of its own map frame to the truth ([`best_rigid_fit`]): x m, y m, yaw deg. Its own
    /// map is bent by its pose errors; no rigid alignment can be nearer the truth than this on average.
    pub best_fit_start: Option<[f64; 3]>,
    /// RMS distance left after the best rigid fit, m (how bent its own map is)
    pub best_fit_residual_m: Option<f64>,
    /// the alignment against the best rigid fit: distance, m
    pub alignment_error_to_fit_m: Option<f64>,
    /// the alignment against the best rigid fit: heading, degrees
    pub alignment_error_to_fit_deg: Option<f64>,
    /// its own heading error (estimate − truth) at the end of its run, degrees
    pub final_heading_error_deg: Option<f64>,
    /// bytes per second on the wire (accepted at the station) over the robot's run
    pub bytes_per_s: f64,
    /// the robot's live run, s
    pub run_s: f64,
    /// radar frames mapped
    pub radar_frames: u64,
}

/// What the fleet demo produced.
#[derive(Debug, Clone, Serialize)]
pub struct FleetDemoReport {
    /// the world
    pub world: String,
    /// per robot
    pub robots: Vec<FleetRobotResult>,
    /// the merged map against the truth of all robots
    pub merged: sim::score::Scores,
    /// mean of the robots' own F1
    pub mean_single_f1: f64,
    /// the raw fused grid (no wall fitting) against the same truth
    pub merged_raw: sim::score::Scores,
    /// the merged map with the wall fitter's mirror-ghost test applied from every robot's trail
    pub merged_with_ghost_test: sim::score::Scores,
    /// mean of the robots' raw-grid F1
    pub mean_single_raw_f1: f64,
    /// the merged map (walls fitted as `merged`) with every robot's map at its true start instead of its
    /// alignment: what the fusion reaches with a perfect alignment, so a merged F1 below the mean single F1
    /// is the alignment's doing only if this one is above it
    pub merged_at_true_starts: sim::score::Scores,
    /// merged F1 ≥ mean single F1, and every matched robot aligned within 10 cm and 1°
    pub passed: bool,
    /// the station's report
    pub station: StationReport,
}

fn fleet_err(reason: impl Into<String>) -> DemoError {
    DemoError::Write {
        path: PathBuf::from("fleet"),
        reason: reason.into(),
    }
}

/// The world of one robot: the fleet's world with this robot's start and plan.
pub fn robot_world(world_text: &str, world_file: &str, r: &FleetRobot) -> Result<World, DemoError> {
    let mut table: toml::Table = world_text
        .parse()
        .map_err(|e: toml::de::Error| fleet_err(format!("{world_file}: {e}")))?;
    let mut start = toml::Table::new();
    start.insert("x_m".into(), r.start.x_m.into());
    start.insert("y_m".into(), r.start.y_m.into());
    start.insert("yaw_deg".into(), r.start.yaw_deg.into());
    table.insert("start".into(), start.into());
    let mut plan = toml::Table::new();
    plan.insert("mode".into(), "sequence".into());
    plan.insert("steps".into(), toml::Value::Array(r.steps.clone()));
    table.insert("plan".into(), plan.into());
    if let Some(toml::Value::Table(w)) = table.get_mut("world") {
        let name = w
            .get("name")
            .and_then(|v| v.as_str())
            .unwrap_or("fleet")
            .to_string();
        w.insert("name".into(), format!("{name}/{}", r.id).into());
    }
    let text = toml::to_string(&table).map_err(|e| fleet_err(e.to_string()))?;
    Ok(World::from_toml_str(&text, world_file)?)
}

/// The world with its origin as the map frame (the building frame).
fn building_world(w: &World) -> World {
    let mut b = w.clone();
    b.start = sim::world::Pose2 {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };
    b
}

fn free_port() -> Result<u16, DemoError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| fleet_err(format!("no free loopback port: {e}")))
}

fn wrap(a: f64) -> f64 {
    sim::world::wrap_angle(a)
}

/// Points in the body frame standing for where the radar sees walls from a pose (ahead, within its fan):
/// the best rigid fit lays these, carried by the estimated poses, on the same points carried by the true
/// poses, so that heading errors weigh as they displace the map.
const FIT_BODY_POINTS: [[f64; 2]; 6] = [
    [0.0, 0.0],
    [1.5, 1.0],
    [1.5, -1.0],
    [3.0, 0.0],
    [3.0, 2.0],
    [3.0, -2.0],
];

/// `truth` (sorted by time) at `t_s`, linearly interpolated; `None` outside its span.
fn truth_at(truth: &[sim::truth::TimedPose], t_s: f64) -> Option<sim::truth::TimedPose> {
    let i = truth.partition_point(|p| p.t_s <= t_s);
    let (a, b) = (truth.get(i.checked_sub(1)?)?, truth.get(i)?);
    let f = if b.t_s > a.t_s {
        (t_s - a.t_s) / (b.t_s - a.t_s)
    } else {
        0.0
    };
    Some(sim::truth::TimedPose {
        t_s,
        x_m: a.x_m + f * (b.x_m - a.x_m),
        y_m: a.y_m + f * (b.y_m - a.y_m),
        yaw_rad: wrap(a.yaw_rad + f * wrap(b.yaw_rad - a.yaw_rad)),
    })
}

/// The best rigid fit of a robot's own map frame to the building: the transform (least squares, closed form)
/// that lays [`FIT_BODY_POINTS`] seen from its estimated poses (its map frame) on the same points seen from
/// its true poses (`truth_building`, building frame), and the RMS distance left, m. `None` with fewer than
/// two poses in common.
pub fn best_rigid_fit(
    estimate: &[sim::truth::TimedPose],
    truth_building: &[sim::truth::TimedPose],
) -> Option<(sim::world::Pose2, f64)> {
    let mut pairs = Vec::new();
    for e in estimate {
        let Some(g) = truth_at(truth_building, e.t_s) else {
            continue;
        };
        let (pe, pg) = (
            sim::world::Pose2 {
                x_m: e.x_m,
                y_m: e.y_m,
                yaw_rad: e.yaw_rad,
            },
            sim::world::Pose2 {
                x_m: g.x_m,
                y_m: g.y_m,
                yaw_rad: g.yaw_rad,
            },
        );
        for b in FIT_BODY_POINTS {
            pairs.push((pe.apply(b), pg.apply(b)));
        }
    }
    if pairs.len() < 2 * FIT_BODY_POINTS.len() {
        return None;
    }
    let n = pairs.len() as f64;
    let (mut ce, mut cg) = ([0.0; 2], [0.0; 2]);
    for (e, g) in &pairs {
        ce = [ce[0] + e[0] / n, ce[1] + e[1] / n];
        cg = [cg[0] + g[0] / n, cg[1] + g[1] / n];
    }
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (e, g) in &pairs {
        let (ex, ey, gx, gy) = (e[0] - ce[0], e[1] - ce[1], g[0] - cg[0], g[1] - cg[1]);
        sxx += ex * gx + ey * gy;
        sxy += ex * gy - ey * gx;
    }
    let yaw = sxy.atan2(sxx);
    let (s, c) = yaw.sin_cos();
    let t = sim::world::Pose2 {
        x_m: cg[0] - (c * ce[0] - s * ce[1]),
        y_m: cg[1] - (s * ce[0] + c * ce[1]),
        yaw_rad: yaw,
    };
    let se: f64 = pairs
        .iter()
        .map(|(e, g)| {
            let q = t.apply(*e);
            (q[0] - g[0]).powi(2) + (q[1] - g[1]).powi(2)
        })
        .sum();
    Some((t, (se / n).sqrt()))
}

/// One robot's map as the station holds it, as one wire message (a full snapshot), for replaying the
/// alignment offline (`cargo run -p fleet --example align_replay`).
fn map_snapshot_bytes(robot: &str, grid: &ogm::OccupancyGrid) -> Option<Vec<u8>> {
    let mut tracker = fleet::TileTracker::new();
    tracker.update(grid)?;
    let u = tracker.snapshot(grid.resolution_m());
    Some(fleet::wire::encode(&fleet::wire::Message {
        robot: robot.into(),
        seq: u.seq,
        stamp_ns: 0,
        payload: fleet::wire::Payload::Map(u),
    }))
}

/// Runs the fleet demo.
pub fn run(opts: &FleetDemoOptions) -> Result<FleetDemoReport, DemoError> {
    let (fleet_text, world_text, world_file) = match &opts.fleet_file {
        None => (
            FLEET_FLOOR.to_string(),
            FLEET_FLOOR_WORLD.to_string(),
            "config/worlds/fleet_floor.toml".to_string(),
        ),
        Some(p) => {
            let t = std::fs::read_to_string(p).map_err(|e| fleet_err(format!("{}: {e}", p.display())))?;
            let f: FleetFile = toml::from_str(&t).map_err(|e| fleet_err(format!("{}: {e}", p.display())))?;
            let wp = p.parent().unwrap_or(Path::new(".")).join(&f.world);
            let w = std::fs::read_to_string(&wp).map_err(|e| fleet_err(format!("{}: {e}", wp.display())))?;
            (t, w, wp.display().to_string())
        }
    };
    let fleet_file: FleetFile =
        toml::from_str(&fleet_text).map_err(|e| fleet_err(format!("fleet file: {e}")))?;
    if opts.robots == 0 || opts.robots > fleet_file.robots.len() {
        return Err(fleet_err(format!(
            "--fleet {}: the fleet file has {} robots",
            opts.robots,
            fleet_file.robots.len()
        )));
    }
    let robots: Vec<FleetRobot> = fleet_file.robots[..opts.robots].to_vec();
    let worlds: Vec<World> = robots
        .iter()
        .map(|r| robot_world(&world_text, &world_file, r))
        .collect::<Result<_, _>>()?;
    std::fs::create_dir_all(&opts.out).map_err(|e| fleet_err(format!("{}: {e}", opts.out.display())))?;

    // The station: listens on loopback; told the known starts; accepts only the fleet's ids.
    let port = free_port()?;
    let mut station_fleet = FleetSection::default();
    station_fleet.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    station_fleet.station.robots = robots.iter().map(|r| r.id.clone()).collect();
    for r in &robots {
        if r.known_start {
            station_fleet.station.start_poses.insert(r.id.clone(), r.start);
        } else {
            // The others: where a user who put the robot down would say it started, roughly (30 cm and 5°
            // off); matching searches within 1 m and 20° of that.
            station_fleet.station.start_hints.insert(
                r.id.clone(),
                crate::config::fleet::StartHintSection {
                    x_m: r.start.x_m + HINT_ERROR.0,
                    y_m: r.start.y_m + HINT_ERROR.1,
                    yaw_deg: r.start.yaw_deg + HINT_ERROR.2,
                    window_m: 1.0,
                    window_deg: 20.0,
                },
            );
        }
    }
    let mapping = demo_config(&worlds[0], Preset::Default, opts.resolution_m).mapping;
    let grid_cfg = mapping.grid.clone();
    let truth_grid_cfg = grid_cfg.clone();
    let walls = Some(mapping.walls.clone());
    let stop_station = Arc::new(AtomicBool::new(false));
    let station_opts = StationOptions {
        fleet: station_fleet,
        grid: grid_cfg,
        share: None,
        save_map: Some(opts.out.join("merged")),
        save_interval: None,
        duration: Some(opts.max_duration + Duration::from_secs(30)),
        shutdown: stop_station.clone(),
        walls: walls.clone(),
        live: opts.live.clone(),
    };
    let station = std::thread::Builder::new()
        .name("fleet-station".into())
        .spawn(move || fleet_station::run(&station_opts))
        .map_err(|e| fleet_err(e.to_string()))?;

    // The robots, each on its own thread with its own emulated devices.
    let mut handles = Vec::new();
    for (k, (r, world)) in robots.iter().zip(&worlds).enumerate() {
        let dir = opts.out.join(&r.id);
        std::fs::create_dir_all(&dir).map_err(|e| fleet_err(format!("{}: {e}", dir.display())))?;
        let sim_opts = sim::pty::SimOptions {
            seed: opts.seed + k as u64,
            link_dir: Some(dir.join("dev")),
            firmware: awr1843::emulator::Firmware::SDK_3_5,
            ..sim::pty::SimOptions::default()
        };
        let mut cfg = demo_config(world, Preset::Default, opts.resolution_m);
        cfg.log.enabled = true;
        cfg.log.dir = dir.join("log");
        cfg.share.enabled = false;
        cfg.fleet.enabled = true;
        cfg.fleet.robot_id = r.id.clone();
        cfg.fleet.zenoh.connect = vec![format!("tcp/127.0.0.1:{port}")];
        let world = world.clone();
        let max = opts.max_duration;
        let t = std::thread::Builder::new()
            .name(format!("fleet-{}", r.id))
            .spawn(move || -> Result<_, DemoError> {
                let t0 = crate::clock::monotonic_ns();
                let handle = sim::pty::SimWorld::start(world, sim_opts).map_err(DemoError::Sim)?;
                let t_sim_ns = (t0 + crate::clock::monotonic_ns()) / 2;
                cfg.radar.cli_port = handle.radar_cli_path.clone();
                cfg.radar.data_port = handle.radar_data_path.clone();
                cfg.imu.port = handle.imu_path.clone();
                let loaded = loaded_from(cfg, "fleet-demo")?;
                let run = live::run(RunOptions {
                    loaded,
                    sim_sink: Some(handle.drive_sink()),
                    stop_after_plan: Some(Duration::from_millis(500)),
                    max_duration: Some(max),
                    shutdown: Arc::new(AtomicBool::new(false)),
                    handle_signals: false,
                    collect_trajectory: true,
                });
                let truth = handle.truth();
                handle.stop();
                let run = run?;
                let run_s = crate::clock::monotonic_ns().saturating_sub(t0) as f64 / 1e9;
                let est = crate::demo::on_sim_clock(&run.pipeline.trajectory, t_sim_ns);
                let raw = run.core.grid().to_occupancy_array(crate::MAP_CELL_VALUES);
                Ok((
                    run.core.map_array(),
                    truth,
                    est,
                    run_s,
                    run.core.stats().radar_frames,
                    raw,
                ))
            })
            .map_err(|e| fleet_err(e.to_string()))?;
        handles.push(t);
    }
    let mut runs = Vec::new();
    for h in handles {
        runs.push(h.join().map_err(|_| fleet_err("a robot thread panicked"))??);
    }
    // Let the last tiles arrive, then stop the station (it aligns and fuses a last time).
    std::thread::sleep(Duration::from_secs(2));
    stop_station.store(true, Ordering::SeqCst);
    let (mut station_report, mut state) = station
        .join()
        .map_err(|_| fleet_err("the station thread panicked"))?
        .map_err(|e| fleet_err(e.to_string()))?;
    // With all the overlap there is, match once more.
    if state.station.rematch_all() {
        let r2 = fleet_station::report(
            &state,
            station_report.run_s,
            station_report.station_cpu_s,
            station_report.fusions + 1,
            station_report.shared_maps,
        );
        station_report = r2;
    }

    // Scores.
    let score_opts = sim::score::ScoreOptions::default();
    let mut results = Vec::new();
    let mut all_truth = Vec::new();
    for (k, ((r, world), (map, truth, est, run_s, frames, raw))) in
        robots.iter().zip(&worlds).zip(&runs).enumerate()
    {
        let dir = opts.out.join(&r.id);
        write_map(map, &dir.join("map"))?;
        let scores = sim::score::score_run(map, world, truth, Some(est), &score_opts)?;
        let raw_f1 = sim::score::score_map(raw, world, truth, &score_opts)?.f1;
        let start = world.start;
        // Its true poses in the building frame (on its own clock; all_truth puts the robots apart in time).
        let truth_building: Vec<sim::truth::TimedPose> = truth
            .iter()
            .map(|p| {
                let q = start.apply([p.x_m, p.y_m]);
                sim::truth::TimedPose {
                    t_s: p.t_s,
                    x_m: q[0],
                    y_m: q[1],
                    yaw_rad: wrap(p.yaw_rad + start.yaw_rad),
                }
            })
            .collect();
        all_truth.extend(truth_building.iter().map(|p| sim::truth::TimedPose {
            t_s: p.t_s + 1000.0 * k as f64,
            ..*p
        }));
        let st = station_report.robots.iter().find(|s| s.robot == r.id);
        let alignment = st.and_then(|s| s.alignment);
        let (err_m, err_deg) = match alignment {
            Some(a) if !r.known_start => (
                Some((a.x_m - start.x_m).hypot(a.y_m - start.y_m)),
                Some(wrap(a.yaw_rad - start.yaw_rad).abs().to_degrees()),
            ),
            _ => (None, None),
        };
        let fit = best_rigid_fit(est, &truth_building);
        let (fit_err_m, fit_err_deg) = match (alignment, fit) {
            (Some(a), Some((f, _))) if !r.known_start => (
                Some((a.x_m - f.x_m).hypot(a.y_m - f.y_m)),
                Some(wrap(a.yaw_rad - f.yaw_rad).abs().to_degrees()),
            ),
            _ => (None, None),
        };
        let final_heading_error_deg = est
            .last()
            .and_then(|e| truth_at(truth, e.t_s).map(|t| wrap(e.yaw_rad - t.yaw_rad).to_degrees()));
        if let Some(bytes) = state
            .station
            .robots()
            .get(&r.id)
            .and_then(|s| map_snapshot_bytes(&r.id, s.map.grid()))
        {
            std::fs::write(dir.join("station_map.bin"), bytes).map_err(|e| fleet_err(e.to_string()))?;
        }
        results.push(FleetRobotResult {
            robot: r.id.clone(),
            known_start: r.known_start,
            scores,
            raw_f1,
            alignment,
            alignment_error_m: err_m,
            alignment_error_deg: err_deg,
            true_start: [start.x_m, start.y_m, start.yaw_rad.to_degrees()],
            best_fit_start: fit.map(|(f, _)| [f.x_m, f.y_m, f.yaw_rad.to_degrees()]),
            best_fit_residual_m: fit.map(|(_, r)| r),
            alignment_error_to_fit_m: fit_err_m,
            alignment_error_to_fit_deg: fit_err_deg,
            final_heading_error_deg,
            bytes_per_s: st.map_or(0.0, |s| s.bytes as f64 / run_s.max(1e-3)),
            run_s: *run_s,
            radar_frames: *frames,
        });
    }
    // The building frame is the world's: score the merged map against the world with its origin at (0, 0).
    let building = building_world(&worlds[0]);
    let merged_map = fleet_station::fused_array(&state.station, walls.as_ref(), false);
    let merged_with_ghost_test = sim::score::score_map(
        &fleet_station::fused_array(&state.station, walls.as_ref(), true),
        &building_world(&worlds[0]),
        &all_truth,
        &score_opts,
    )?;
    write_map(&merged_map, &opts.out.join("merged"))?;
    // The raw fusion (no wall fitting) against the robots' raw grids, for the record.
    let merged_raw = sim::score::score_map(
        &state.station.fused().to_occupancy_array(crate::MAP_CELL_VALUES),
        &building_world(&worlds[0]),
        &all_truth,
        &score_opts,
    )?;
    let truth_map = sim::score::truth_array(&building, &all_truth, opts.resolution_m, &score_opts.visibility);
    write_map(&truth_map, &opts.out.join("truth"))?;
    let merged = sim::score::score_map(&merged_map, &building, &all_truth, &score_opts)?;
    let at_true: Vec<(&ogm::OccupancyGrid, ogm::Pose2)> = robots
        .iter()
        .zip(&worlds)
        .filter_map(|(r, w)| {
            state.station.robots().get(&r.id).map(|s| {
                (
                    s.map.grid(),
                    ogm::Pose2 {
                        x_m: w.start.x_m,
                        y_m: w.start.y_m,
                        yaw_rad: w.start.yaw_rad,
                    },
                )
            })
        })
        .collect();
    let fused_true = fleet::fuse::fuse(&truth_grid_cfg, &at_true).map_err(|e| fleet_err(e.to_string()))?;
    let fused_true = fused_true.to_occupancy_array(crate::MAP_CELL_VALUES);
    let fused_true = match walls.as_ref() {
        Some(w) if w.enabled => ogm::extract_walls_seen_from(&fused_true, w, &[]).map,
        _ => fused_true,
    };
    let merged_at_true_starts = sim::score::score_map(&fused_true, &building, &all_truth, &score_opts)?;
    let mean_single_f1 = results.iter().map(|r| r.scores.f1).sum::<f64>() / results.len() as f64;
    let aligned_ok = results.iter().all(|r| {
        r.known_start || matches!((r.alignment_error_m, r.alignment_error_deg), (Some(m), Some(d)) if m < 0.10 && d < 1.0)
    });
    let mean_single_raw_f1 = results.iter().map(|r| r.raw_f1).sum::<f64>() / results.len() as f64;
    let report = FleetDemoReport {
        world: worlds[0].name.split('/').next().unwrap_or("fleet").to_string(),
        robots: results,
        merged,
        mean_single_f1,
        merged_raw,
        merged_with_ghost_test,
        mean_single_raw_f1,
        merged_at_true_starts,
        passed: merged.f1 >= mean_single_f1 && aligned_ok,
        station: station_report,
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| fleet_err(e.to_string()))?;
    std::fs::write(opts.out.join("fleet_scores.json"), json).map_err(|e| fleet_err(e.to_string()))?;
    std::fs::write(opts.out.join("fleet_scores.md"), report_markdown(&report))
        .map_err(|e| fleet_err(e.to_string()))?;
    Ok(report)
}

/// The fleet demo's results as a table.
pub fn report_markdown(r: &FleetDemoReport) -> String {
    let mut s = format!("# fleet of {} in {}\n\n", r.robots.len(), r.world);
    s += "| robot | start | own F1 | aligned x, y (m), yaw (deg) | score | alignment error | vs best rigid fit | own map bent (fit RMS, final heading error) | bytes/s |\n";
    s += "|---|---|---|---|---|---|---|---|---|\n";
    for rb in &r.robots {
        let al = rb.alignment.map_or("refused / none".to_string(), |a| {
            format!("{:.3}, {:.3}, {:.2}", a.x_m, a.y_m, a.yaw_rad.to_degrees())
        });
        let score = rb
            .alignment
            .filter(|a| a.score.is_finite())
            .map_or("-".to_string(), |a| format!("{:.2}", a.score));
        let err = match (rb.alignment_error_m, rb.alignment_error_deg) {
            (Some(m), Some(d)) => format!("{:.3} m, {:.2}°", m, d),
            _ if rb.known_start => "(configured)".to_string(),
            _ => "-".to_string(),
        };
        let err_fit = match (rb.alignment_error_to_fit_m, rb.alignment_error_to_fit_deg) {
            (Some(m), Some(d)) => format!("{:.3} m, {:.2}°", m, d),
            _ => "-".to_string(),
        };
        let bent = match (rb.best_fit_residual_m, rb.final_heading_error_deg) {
            (Some(m), Some(d)) => format!("{:.3} m, {:.2}°", m, d),
            _ => "-".to_string(),
        };
        s += &format!(
            "| {} | {} | {:.3} | {} | {} | {} | {} | {} | {:.0} |\n",
            rb.robot,
            if rb.known_start { "known" } else { "matched" },
            rb.scores.f1,
            al,
            score,
            err,
            err_fit,
            bent,
            rb.bytes_per_s
        );
    }
    s += &format!(
        "\nmerged map: F1 {:.3} (precision {:.3}, recall {:.3}) against mean single-robot F1 {:.3}: {}\n",
        r.merged.f1,
        r.merged.precision,
        r.merged.recall,
        r.mean_single_f1,
        if r.passed { "PASS" } else { "FAIL" }
    );
    s += &format!(
        "raw grids (no wall fitting): merged F1 {:.3} against mean single-robot F1 {:.3}\n",
        r.merged_raw.f1, r.mean_single_raw_f1
    );
    s += &format!(
        "merged with the mirror-ghost test from all robots' trails: F1 {:.3} (not used, see fleet_station::fused_array)\n",
        r.merged_with_ghost_test.f1
    );
    s += &format!(
        "merged with every robot at its true start (a perfect alignment): F1 {:.3} (precision {:.3}, recall {:.3})\n",
        r.merged_at_true_starts.f1, r.merged_at_true_starts.precision, r.merged_at_true_starts.recall
    );
    s += &format!(
        "base station: {:.1} % of one core ({:.2} s CPU over {:.0} s), {} fusions, refused messages {:?}, snapshot queries {}\n",
        r.station.station_cpu_percent,
        r.station.station_cpu_s,
        r.station.run_s,
        r.station.fusions,
        r.station.refused,
        r.station.snapshot_queries
    );
    s
}
