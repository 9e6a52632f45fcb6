//! `radarmap demo`: the whole daemon against the simulated world, on real pseudo-terminals.
//!
//! The simulated radar (its CLI and data port), the BNO055 and the robot's servos are served by
//! [`sim::pty::SimWorld`]; the daemon opens the ports by path exactly as on a Pi, configures the radar, brings
//! the IMU up, runs the world's motion plan through the heading PID into the simulated servos, maps, records,
//! publishes, and stops when the plan is complete. Then it writes the map, the true map and trajectory, and
//! the scores of both presets (the `thesis` preset re-maps the same recorded run).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use serde::Serialize;
use sim::world::{PlanStep, World};

use crate::clock::monotonic_ns;
use crate::config::{self, Config, Loaded, Preset};
use crate::live::{self, RunOptions};

/// The radar configuration the demo sends (the one shipped for the robot).
pub const DEMO_RADAR_CFG: &str = include_str!("../../../config/radar.cfg");

/// How to run the demo.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// A built-in world name or a world `.toml` file.
    pub world: String,
    /// Output directory.
    pub out: PathBuf,
    /// Seed of the simulation.
    pub seed: u64,
    /// Cell size, m.
    pub resolution_m: f64,
    /// Sim faults to inject from the start.
    pub faults: sim::pty::Faults,
    /// Stop after this long even if the plan is not done.
    pub max_duration: Duration,
    /// Publish over iceoryx2 (with this config).
    pub share: Option<crate::share::ShareConfig>,
    /// Record MCAP.
    pub record: bool,
    /// Serve the Foxglove live view (with these settings; `enabled` is forced on).
    pub live: Option<crate::config::LiveSection>,
    /// Stay up this long after the plan completed (a live viewer keeps the final map on screen).
    pub linger_after_plan: Duration,
}

impl DemoOptions {
    /// The defaults for a world.
    pub fn new(world: &str, out: &Path) -> Self {
        Self {
            world: world.into(),
            out: out.into(),
            seed: 1,
            resolution_m: 0.05,
            faults: sim::pty::Faults::default(),
            max_duration: Duration::from_secs(180),
            share: None,
            record: true,
            live: None,
            linger_after_plan: Duration::from_millis(500),
        }
    }
}

/// Errors of the demo.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("world: {0}")]
    World(#[from] sim::world::WorldError),
    #[error("config: {0}")]
    Config(#[from] config::ConfigError),
    #[error("simulation: {0}")]
    Sim(std::io::Error),
    #[error("daemon: {0}")]
    Run(#[from] live::RunError),
    #[error("scoring: {0}")]
    Score(#[from] sim::score::ScoreError),
    #[error("writing {path}: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// One preset's scores.
#[derive(Debug, Clone, Serialize)]
pub struct PresetResult {
    /// Which pipeline.
    pub preset: String,
    /// Map and trajectory scores.
    pub scores: sim::score::Scores,
    /// The map files.
    pub map_pgm: PathBuf,
}

/// What the demo produced.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// World name.
    pub world: String,
    /// Seconds the live run took.
    pub run_s: f64,
    /// Radar frames mapped.
    pub radar_frames: u64,
    /// Radar frames the core rejected.
    pub radar_rejected: u64,
    /// Those by reason (`range 12, angle 1`; empty when none).
    pub rejected_by: String,
    /// IMU samples fused.
    pub imu_samples: u64,
    /// Mean CPU time of one radar frame in the core, µs.
    pub radar_step_us: f64,
    /// Mean CPU time of one IMU sample in the core, µs.
    pub imu_step_us: f64,
    /// CPU time of the pipeline thread per radar frame, all included (merge, step, records, map export, the
    /// hand-offs to shared memory and the live view), µs: mean, p50, p99.
    pub radar_iteration_us: [f64; 3],
    /// The live view's counters, when it ran.
    #[serde(skip)]
    pub live: Option<crate::foxglove_live::LiveStats>,
    /// Events the live view's queue dropped (the pipeline never waits for it).
    pub live_drops: u64,
    /// The controller's stop reason.
    pub stop_reason: Option<String>,
    /// Results per preset (default first).
    pub results: Vec<PresetResult>,
    /// The recorded log, if any.
    pub log_dir: Option<PathBuf>,
}

/// The world's plan in the servo crate's terms.
pub fn world_plan(world: &World) -> servo_pid::Plan {
    let full = world.robot.full_speed_mps.max(1e-6);
    let steps = world
        .plan
        .iter()
        .map(|s| match *s {
            PlanStep::Straight {
                distance_m,
                duration_s,
                speed_mps,
            } => servo_pid::Step::Straight {
                extent: match (distance_m, duration_s) {
                    (Some(d), _) => servo_pid::StraightExtent::DistanceM(d),
                    (None, Some(t)) => servo_pid::StraightExtent::DurationS(t),
                    (None, None) => servo_pid::StraightExtent::DurationS(0.0),
                },
                speed: (speed_mps / full).clamp(0.0, 1.0),
            },
            PlanStep::Turn { angle_deg, speed_mps } => servo_pid::Step::Turn {
                angle_deg,
                speed: (speed_mps / full).clamp(0.05, 1.0),
            },
            PlanStep::Pause { duration_s } => servo_pid::Step::Pause { duration_s },
        })
        .collect::<Vec<_>>();
    if steps.is_empty() {
        servo_pid::Plan {
            mode: servo_pid::PlanMode::Manual,
            steps,
        }
    } else {
        servo_pid::Plan {
            mode: servo_pid::PlanMode::Sequence,
            steps,
        }
    }
}

/// The daemon config for a simulated world: the default preset, the world's robot and plan.
pub fn demo_config(world: &World, preset: Preset, resolution_m: f64) -> Config {
    let mut c = Config::preset(preset);
    c.radar.mount.x_m = world.robot.radar_forward_m;
    c.radar.mount.y_m = world.robot.radar_left_m;
    c.radar.mount.z_m = world.robot.radar_height_m;
    c.radar.mount.yaw_rad = world.robot.radar_yaw_deg.to_radians();
    c.control.full_speed_mps = world.robot.full_speed_mps;
    c.plan = world_plan(world);
    c.mapping.grid.resolution_m = resolution_m;
    c.imu.chip.calibration_file = None;
    c.radar.calibration_file = None;
    c.drive.output = servo_pid::OutputConfig::Sim;
    // The simulated IMU answers through a pseudo-terminal served by a thread of this process: on a loaded
    // 2-core machine a scheduling hiccup can hold a sample back past the robot's 200 ms; give the demo 400.
    c.control.heading_stale_ms = 400.0;
    c
}

/// A `Loaded` for a config built in code, with the demo's radar `.cfg`.
pub fn loaded_from(config: Config, label: &str) -> Result<Loaded, config::ConfigError> {
    loaded_with_cfg(config, label, DEMO_RADAR_CFG)
}

/// [`loaded_from`] with another radar `.cfg` text.
pub fn loaded_with_cfg(config: Config, label: &str, cfg_text: &str) -> Result<Loaded, config::ConfigError> {
    let source = config.to_toml()?;
    let radar_cfg = awr1843::cfg::parse(cfg_text).map_err(|e| config::ConfigError::Referenced {
        file: "config/radar.cfg".into(),
        key: "radar.cfg_file".into(),
        message: e.to_string(),
    })?;
    let radar_params = radar_cfg.params().map_err(|e| config::ConfigError::Referenced {
        file: "config/radar.cfg".into(),
        key: "radar.cfg_file".into(),
        message: e.to_string(),
    })?;
    Ok(Loaded {
        config,
        path: PathBuf::from(label),
        source,
        radar_cfg_path: "config/radar.cfg".into(),
        radar_cfg_text: cfg_text.to_string(),
        radar_cfg,
        radar_params,
    })
}

fn write_err(path: &Path) -> impl Fn(String) -> DemoError + '_ {
    move |reason| DemoError::Write {
        path: path.to_path_buf(),
        reason,
    }
}

/// Writes a map as PGM + YAML + PNG (`stem.pgm`, `stem.yaml`, `stem.png`).
pub fn write_map(map: &ogm::OccupancyArray, stem: &Path) -> Result<PathBuf, DemoError> {
    let files =
        ogm::save_map(map, stem, ogm::MapSaverFlavor::Ros1).map_err(|e| write_err(stem)(e.to_string()))?;
    let png = stem.with_extension("png");
    ogm::save_png(map, &png, 4).map_err(|e| write_err(&png)(e.to_string()))?;
    Ok(files.image)
}

/// Runs the demo.
pub fn run(opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    let world = World::load_named(&opts.world)?;
    std::fs::create_dir_all(&opts.out).map_err(|e| write_err(&opts.out)(e.to_string()))?;
    let sim_opts = sim::pty::SimOptions {
        seed: opts.seed,
        faults: opts.faults,
        link_dir: Some(opts.out.join("dev")),
        // The shipped radar.cfg is complete for SDK 3.5+, the firmware AWR1843BOOST boards ship with.
        firmware: awr1843::emulator::Firmware::SDK_3_5,
        ..sim::pty::SimOptions::default()
    };
    // Segments left in OUT/log by an earlier demo stay where they are, but are not this run's: the thesis
    // re-map reads only the segments this run writes.
    let earlier_segments: Vec<PathBuf> =
        crate::record::reader::expand_paths(&[opts.out.join("log")]).unwrap_or_default();
    let t_start_ns = monotonic_ns();
    let handle = sim::pty::SimWorld::start(world.clone(), sim_opts).map_err(DemoError::Sim)?;
    let t_sim_ns = (t_start_ns + monotonic_ns()) / 2;

    let mut cfg = demo_config(&world, Preset::Default, opts.resolution_m);
    cfg.radar.cli_port = handle.radar_cli_path.clone();
    cfg.radar.data_port = handle.radar_data_path.clone();
    cfg.imu.port = handle.imu_path.clone();
    cfg.log.enabled = opts.record;
    cfg.log.dir = opts.out.join("log");
    match &opts.share {
        Some(s) => {
            cfg.share.enabled = true;
            cfg.share.iceoryx2_config = s.iceoryx2_config.clone();
            cfg.share.root_path = s.root_path.clone();
            cfg.share.prefix = s.prefix.clone();
        }
        None => cfg.share.enabled = false,
    }
    if let Some(live) = &opts.live {
        cfg.live = live.clone();
        cfg.live.enabled = true;
    }
    let loaded = loaded_from(cfg, "demo")?;
    let run = live::run(RunOptions {
        loaded: loaded.clone(),
        sim_sink: Some(handle.drive_sink()),
        stop_after_plan: Some(opts.linger_after_plan),
        max_duration: Some(opts.max_duration),
        shutdown: Arc::new(AtomicBool::new(false)),
        handle_signals: true,
        collect_trajectory: true,
    })?;
    let truth = handle.truth();
    handle.stop();
    let run_s = monotonic_ns().saturating_sub(t_start_ns) as f64 / 1e9;

    // The estimate on the simulation's clock.
    let estimate = on_sim_clock(&run.pipeline.trajectory, t_sim_ns);
    write_trajectories(&opts.out.join("trajectory.csv"), &truth, &estimate)?;

    let score_opts = sim::score::ScoreOptions::default();
    let truth_map = sim::score::truth_array(&world, &truth, opts.resolution_m, &score_opts.visibility);
    write_map(&truth_map, &opts.out.join("truth"))?;

    let map = run.core.map_array();
    let pgm = write_map(&map, &opts.out.join("map_default"))?;
    let scores = sim::score::score_run(&map, &world, &truth, Some(&estimate), &score_opts)?;
    let mut results = vec![PresetResult {
        preset: "default".into(),
        scores,
        map_pgm: pgm,
    }];

    // The thesis pipeline on the same recorded inputs.
    if let Some(thesis) = remap_thesis(&opts.out, &earlier_segments, &world, opts.resolution_m)? {
        let (map, est) = thesis;
        let pgm = write_map(&map, &opts.out.join("map_thesis"))?;
        let est = on_sim_clock(&est, t_sim_ns);
        let scores = sim::score::score_run(&map, &world, &truth, Some(&est), &score_opts)?;
        results.push(PresetResult {
            preset: "thesis".into(),
            scores,
            map_pgm: pgm,
        });
    }

    let s = run.core.stats();
    let p = &run.pipeline;
    let report = DemoReport {
        world: world.name.clone(),
        run_s,
        radar_frames: s.radar_frames,
        radar_rejected: s.radar_rejected,
        rejected_by: s.rejected_by.summary(),
        imu_samples: s.imu_samples,
        radar_step_us: p.radar_step_ns as f64 / p.radar_steps.max(1) as f64 / 1e3,
        imu_step_us: p.imu_step_ns as f64 / p.imu_steps.max(1) as f64 / 1e3,
        radar_iteration_us: [
            p.radar_iteration_cpu.mean_ns() / 1e3,
            p.radar_iteration_cpu.quantile_ns(0.5) as f64 / 1e3,
            p.radar_iteration_cpu.quantile_ns(0.99) as f64 / 1e3,
        ],
        live: run.live,
        live_drops: run
            .diagnostics
            .drops
            .iter()
            .find(|(k, _)| k == "live")
            .map_or(0, |(_, n)| *n),
        stop_reason: run.control.and_then(|c| c.stop_reason).map(|r| r.to_string()),
        results,
        log_dir: opts.record.then(|| opts.out.join("log")),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| write_err(&opts.out)(e.to_string()))?;
    let path = opts.out.join("scores.json");
    std::fs::write(&path, json).map_err(|e| write_err(&path)(e.to_string()))?;
    let path = opts.out.join("scores.md");
    std::fs::write(&path, scores_markdown(&report)).map_err(|e| write_err(&path)(e.to_string()))?;
    Ok(report)
}

/// The thesis preset over the recorded inputs of the run in `out/log` (None when nothing was recorded): the
/// same raw radar packets and IMU samples, in the same order, through the thesis pipeline. Segments in
/// `earlier` (there before the run) are not read.
fn remap_thesis(
    out: &Path,
    earlier: &[PathBuf],
    world: &World,
    resolution_m: f64,
) -> Result<Option<(ogm::OccupancyArray, Vec<crate::record::PoseRecord>)>, DemoError> {
    let log = out.join("log");
    if !log.is_dir() {
        return Ok(None);
    }
    let paths: Vec<PathBuf> = crate::record::reader::expand_paths(std::slice::from_ref(&log))
        .unwrap_or_default()
        .into_iter()
        .filter(|p| !earlier.contains(p))
        .collect();
    if paths.is_empty() {
        return Ok(None);
    }
    let replay_err = |e: crate::record::ReplayError| DemoError::Write {
        path: out.join("log"),
        reason: e.to_string(),
    };
    let cfg = demo_config(world, Preset::Thesis, resolution_m);
    let core_cfg = crate::record::replay_core_config(&paths, &cfg).map_err(replay_err)?;
    let mut core = crate::core::Core::new(core_cfg).map_err(live::RunError::from)?;
    let inputs = crate::record::read_inputs(&paths).map_err(|e| DemoError::Write {
        path: out.join("log"),
        reason: e.to_string(),
    })?;
    let mut trajectory = Vec::new();
    for item in inputs {
        let (_seq, input) = item.map_err(|e| DemoError::Write {
            path: out.join("log"),
            reason: e.to_string(),
        })?;
        if let crate::core::StepReport::Radar(_) = core.step(&input) {
            trajectory.push(crate::live::pipeline::pose_record(&core, input.stamp_ns()));
        }
    }
    Ok(Some((core.map_array(), trajectory)))
}

/// Estimated poses (host monotonic stamps) on the simulation's clock (seconds since it started).
pub(crate) fn on_sim_clock(poses: &[crate::record::PoseRecord], t_sim_ns: u64) -> Vec<sim::truth::TimedPose> {
    poses
        .iter()
        .map(|p| sim::truth::TimedPose {
            t_s: (p.stamp_ns as f64 - t_sim_ns as f64) / 1e9,
            x_m: p.x_m,
            y_m: p.y_m,
            yaw_rad: p.yaw_rad,
        })
        .collect()
}

fn write_trajectories(
    path: &Path,
    truth: &[sim::truth::TimedPose],
    estimate: &[sim::truth::TimedPose],
) -> Result<(), DemoError> {
    let mut s = String::from("source,t_s,x_m,y_m,yaw_rad\n");
    for (name, traj) in [("truth", truth), ("estimate", estimate)] {
        for p in traj {
            s += &format!("{name},{:.4},{:.4},{:.4},{:.5}\n", p.t_s, p.x_m, p.y_m, p.yaw_rad);
        }
    }
    std::fs::write(path, s).map_err(|e| write_err(path)(e.to_string()))
}

/// The scores of every preset side by side.
pub fn scores_markdown(r: &DemoReport) -> String {
    let mut s = format!(
        "# {} ({:.0} s live run, {} radar frames)\n\n",
        r.world, r.run_s, r.radar_frames
    );
    s += "| preset | F1 | precision | recall | ghost ratio | free on wall | ATE (m) | drift / distance |\n";
    s += "|---|---|---|---|---|---|---|---|\n";
    for p in &r.results {
        let sc = &p.scores;
        s += &format!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} |\n",
            p.preset,
            sc.f1,
            sc.precision,
            sc.recall,
            sc.ghost_ratio,
            sc.free_on_wall_ratio,
            sc.ate_rmse_m.map_or("-".into(), |v| format!("{v:.3}")),
            sc.final_drift_ratio
                .map_or("-".into(), |v| format!("{:.2} %", v * 100.0)),
        );
    }
    s
}
