//! `radarmap eval`: map quality against ground truth, faster than real time.
//!
//! For every (world, seed) the simulated sensors generate the raw log offline ([`sim::offline::generate`]:
//! byte-exact radar packets from the awr1843 encoder and IMU samples from the real bno055 driver); the log is
//! then replayed into one fresh [`Core`] per (preset, resolution), exactly as the live daemon would step it.
//! Every map is scored against the truth ([`sim::score::score_run`]) and the scores are averaged over seeds.
//!
//! ```no_run
//! let opts = radarmap::eval::EvalOptions::new(std::path::Path::new("out/eval"));
//! let report = radarmap::eval::run(&opts).unwrap();
//! println!("{}", radarmap::eval::table_markdown(&report));
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sim::world::World;

use crate::config::{self, Preset};
use crate::core::{Core, CoreInput, StepReport};
use crate::demo::{DEMO_RADAR_CFG, demo_config};

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Built-in world names or world `.toml` files.
    pub worlds: Vec<String>,
    /// Presets to map with.
    pub presets: Vec<Preset>,
    /// Cell sizes, m.
    pub resolutions_m: Vec<f64>,
    /// Seeds 1..=seeds.
    pub seeds: u64,
    /// Output directory (None: write nothing, only return the report).
    pub out: Option<PathBuf>,
    /// The radar `.cfg` text the simulated board runs and the daemon is given (None: the shipped
    /// `config/radar.cfg`).
    pub radar_cfg_text: Option<String>,
    /// Sensor models: 0 maps with the nominal simulated sensors only; N > 0 maps every (world, seed)
    /// under members 1..=N of [`sim::ensemble::SensorFamily`] and reports mean, worst and spread
    /// ([`EvalReport::ensemble`]).
    pub ensemble: u64,
    /// Seed of the sensor family (members are a pure function of it and their index).
    pub family_seed: u64,
    /// With an ensemble: every member first drives this world once (seed 1, each preset and cell size),
    /// and every run then starts from the angle calibration that run saved, as the daemon does from
    /// `radar.calibration_file` on every run after a board's first. None: every run starts from nothing
    /// (a board's first run).
    pub calibrated_on: Option<String>,
    /// Map every frame from the true robot pose instead of the estimate (`--from-true-pose`): the same
    /// detections, the same mapper, a perfect pose. What is left is what the mapper and the radar lose,
    /// the ceiling a better pose could reach; the ATE columns still score the filter's estimate.
    pub from_true_pose: bool,
}

impl EvalOptions {
    /// Every built-in world, both presets, 5 cm and 2 cm, 5 seeds, written to `out`.
    pub fn new(out: &Path) -> Self {
        Self {
            worlds: World::builtin_names().into_iter().map(String::from).collect(),
            presets: vec![Preset::Default, Preset::Thesis],
            resolutions_m: vec![0.05, 0.02],
            seeds: 5,
            out: Some(out.to_path_buf()),
            radar_cfg_text: None,
            ensemble: 0,
            family_seed: 1,
            calibrated_on: None,
            from_true_pose: false,
        }
    }
}

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("world {world}: {source}")]
    World {
        world: String,
        source: sim::world::WorldError,
    },
    #[error("world {world}, seed {seed}: offline generation: {source}")]
    Generate {
        world: String,
        seed: u64,
        source: sim::offline::OfflineError,
    },
    #[error("config: {0}")]
    Config(#[from] config::ConfigError),
    #[error("core: {0}")]
    Core(#[from] crate::core::CoreError),
    #[error("world {world}: scoring: {source}")]
    Score {
        world: String,
        source: sim::score::ScoreError,
    },
    #[error("writing {path}: {reason}")]
    Write { path: PathBuf, reason: String },
    #[error("radar .cfg {path}: {reason}")]
    RadarCfg { path: PathBuf, reason: String },
    #[error("nothing to evaluate: {0} is empty")]
    Empty(&'static str),
    #[error("--calibrated-on needs --ensemble N (N > 0)")]
    CalibratedOnNeedsEnsemble,
}

/// The mean scores of one (world, preset, resolution) over the seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRow {
    /// World name.
    pub world: String,
    /// Preset name (`default`, `thesis`).
    pub preset: String,
    /// Cell size, m.
    pub resolution_m: f64,
    /// Seeds averaged.
    pub seeds: u64,
    /// F1 of occupied cells.
    pub f1: f64,
    /// Precision of occupied cells.
    pub precision: f64,
    /// Recall of observable wall cells.
    pub recall: f64,
    /// Occupied cells more than 0.3 m from any wall, over occupied cells.
    pub ghost_ratio: f64,
    /// True wall cells mapped free, over observable wall cells.
    pub free_on_wall_ratio: f64,
    /// Trajectory ATE (RMSE), m.
    pub ate_rmse_m: f64,
    /// ATE over the distance travelled.
    pub ate_ratio: f64,
    /// Final drift over the distance travelled.
    pub final_drift_ratio: f64,
    /// Mean CPU time of one radar frame in the core (thread CPU clock), µs.
    pub radar_step_us: f64,
    /// Radar frame period, ms (CPU per frame over this is the real-time load).
    pub frame_period_ms: f64,
    /// Radar frames per run (mean over the seeds).
    pub radar_frames: f64,
    /// Radar frames the core rejected per run (mean over the seeds): decoding or integrity.
    pub radar_rejected: f64,
}

/// What the evaluation produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    /// One row per (world, preset, resolution).
    pub rows: Vec<EvalRow>,
    /// The side-by-side pictures written, one per world.
    pub pictures: Vec<PathBuf>,
    /// With an ensemble: per (world, preset, resolution), the spread over the sensor models.
    pub ensemble: Vec<EnsembleRow>,
    /// With an ensemble: the sensor models used.
    pub members: Vec<sim::ensemble::SensorModel>,
    /// With an ensemble: the world each member's angle calibration was learnt on before the runs
    /// ([`EvalOptions::calibrated_on`]); none: every run started from nothing.
    #[serde(default)]
    pub calibrated_on: Option<String>,
    /// The maps were drawn from the true pose ([`EvalOptions::from_true_pose`]), not the estimate.
    #[serde(default)]
    pub from_true_pose: bool,
}

/// One score over the members of an ensemble (each member's value is its mean over the seeds).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Spread {
    /// Mean over the members.
    pub mean: f64,
    /// Worst member (lowest F1/precision/recall, highest ghosts/free-on-wall/ATE).
    pub worst: f64,
    /// Best member.
    pub best: f64,
    /// Standard deviation over the members.
    pub std: f64,
}

impl Spread {
    /// The spread of `v`; `higher_is_better` says which end is the worst.
    pub fn of(v: &[f64], higher_is_better: bool) -> Spread {
        if v.is_empty() {
            return Spread::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (worst, best) = if higher_is_better { (lo, hi) } else { (hi, lo) };
        Spread {
            mean,
            worst,
            best,
            std: var.sqrt(),
        }
    }
}

/// The scores of one (world, preset, resolution) over the members of the ensemble.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnsembleRow {
    /// World name.
    pub world: String,
    /// Preset name.
    pub preset: String,
    /// Cell size, m.
    pub resolution_m: f64,
    /// Members (sensor models).
    pub members: u64,
    /// Seeds per member.
    pub seeds: u64,
    /// F1 of occupied cells.
    pub f1: Spread,
    /// Precision.
    pub precision: Spread,
    /// Recall.
    pub recall: Spread,
    /// Ghost ratio.
    pub ghost_ratio: Spread,
    /// Free-on-wall ratio.
    pub free_on_wall_ratio: Spread,
    /// ATE RMSE, m.
    pub ate_rmse_m: Spread,
    /// ATE over the distance travelled.
    pub ate_ratio: Spread,
    /// Index of the member with the lowest F1.
    pub worst_member: u64,
    /// Each member's F1 (mean over seeds), in member order.
    pub member_f1: Vec<f64>,
}

/// CPU time of this thread, ns (the eval's own measurement; never used by the mapping code).
fn thread_cpu_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID) {
        Ok(t) => (t.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(t.tv_nsec() as u64),
        Err(_) => 0,
    }
}

/// The result of replaying one offline run through one preset.
#[derive(Debug, Clone)]
pub struct MapRun {
    /// The map.
    pub map: ogm::OccupancyArray,
    /// The estimated trajectory on the sim clock.
    pub estimate: Vec<sim::truth::TimedPose>,
    /// Radar frames stepped (of those, `stats.radar_rejected` were rejected: decoding or integrity).
    pub radar_frames: u64,
    /// Total thread CPU time of the radar steps, ns.
    pub radar_cpu_ns: u64,
    /// The boresight-yaw correction the core ended with, rad (0 when its estimate is off).
    pub boresight_correction_rad: f64,
    /// The online angle calibration at the end, as the daemon saves it for the next run (its
    /// `coefficients` are `g(Wx)`'s; zeros when it is off).
    pub azimuth_state: ekf::AzimuthCalibrationState,
    /// The warnings the daemon would log at the run's end ([`Core::summary_warnings`]).
    pub summary_warnings: Vec<String>,
    /// The core's counters at the end.
    pub stats: crate::core::CoreStats,
    /// What the wall-direction heading reference's windows did.
    pub wall_heading: ogm::WallHeadingStats,
}

/// Replays an offline run into a fresh core built for `world`, `preset` and `resolution_m`.
pub fn map_run(
    world: &World,
    run: &sim::offline::OfflineRun,
    preset: Preset,
    resolution_m: f64,
) -> Result<MapRun, EvalError> {
    map_run_with(run, demo_config(world, preset, resolution_m), DEMO_RADAR_CFG)
}

/// [`map_run`] with the daemon given the radar `.cfg` `radar_cfg_text` (the one the run was generated with).
pub fn map_run_cfg(
    world: &World,
    run: &sim::offline::OfflineRun,
    preset: Preset,
    resolution_m: f64,
    radar_cfg_text: &str,
) -> Result<MapRun, EvalError> {
    map_run_with(run, demo_config(world, preset, resolution_m), radar_cfg_text)
}

/// [`map_run`] with a config built by the caller (parameter sweeps: start from
/// [`demo_config`] and change what is tuned).
pub fn map_run_with(
    run: &sim::offline::OfflineRun,
    config: crate::config::Config,
    radar_cfg_text: &str,
) -> Result<MapRun, EvalError> {
    map_run_inner(run, config, radar_cfg_text, None, false)
}

/// [`map_run_with`] on a board whose angle calibration a earlier run saved (`start`: its
/// [`MapRun::azimuth_state`]), as the daemon starts from `radar.calibration_file`.
pub fn map_run_from_saved(
    run: &sim::offline::OfflineRun,
    config: crate::config::Config,
    radar_cfg_text: &str,
    start: &ekf::AzimuthCalibrationState,
) -> Result<MapRun, EvalError> {
    map_run_inner(run, config, radar_cfg_text, Some(start), false)
}

/// [`map_run_with`], but every frame is mapped from the true robot pose (the filter still runs, and its
/// estimate is what `estimate` holds): the map a perfect pose would give with this radar, which tells the
/// mapper's errors from the pose's (developer tools).
pub fn map_run_from_truth(
    run: &sim::offline::OfflineRun,
    config: crate::config::Config,
    radar_cfg_text: &str,
) -> Result<MapRun, EvalError> {
    map_run_inner(run, config, radar_cfg_text, None, true)
}

/// `run` mapped for `world` with `preset` at `resolution_m` as `opts` asks: from the estimate or, with
/// [`EvalOptions::from_true_pose`], the true pose; from `start`'s angle calibration when one is given.
fn map_as_asked(
    opts: &EvalOptions,
    world: &World,
    run: &sim::offline::OfflineRun,
    preset: Preset,
    resolution_m: f64,
    start: Option<&ekf::AzimuthCalibrationState>,
) -> Result<MapRun, EvalError> {
    let cfg_text = opts.radar_cfg_text.as_deref().unwrap_or(DEMO_RADAR_CFG);
    map_run_inner(
        run,
        demo_config(world, preset, resolution_m),
        cfg_text,
        start,
        opts.from_true_pose,
    )
}

fn map_run_inner(
    run: &sim::offline::OfflineRun,
    config: crate::config::Config,
    radar_cfg_text: &str,
    start: Option<&ekf::AzimuthCalibrationState>,
    from_truth: bool,
) -> Result<MapRun, EvalError> {
    let loaded = crate::demo::loaded_with_cfg(config, "eval", radar_cfg_text)?;
    let mut core_config = loaded.core_config();
    core_config.azimuth_start = start.cloned();
    let latency_ns = core_config.radar_latency_ns;
    let mut core = Core::new(core_config)?;
    let mut estimate = Vec::new();
    let (mut radar_frames, mut radar_cpu_ns) = (0u64, 0u64);
    for ev in &run.events {
        match ev {
            sim::offline::Event::Radar { stamp_ns, bytes, .. } => {
                if from_truth {
                    let t_s = stamp_ns.saturating_sub(latency_ns) as f64 / 1e9;
                    if let Some(p) = sim::score::truth_at(&run.truth, t_s) {
                        core.map_next_frame_from(ekf::Pose2 {
                            x_m: p.x_m,
                            y_m: p.y_m,
                            yaw_rad: p.yaw_rad,
                        });
                    }
                }
                let input = CoreInput::Radar {
                    stamp_ns: *stamp_ns,
                    packet: bytes.clone(),
                };
                let t0 = thread_cpu_ns();
                let rep = core.step(&input);
                radar_cpu_ns += thread_cpu_ns().saturating_sub(t0);
                radar_frames += 1;
                if let StepReport::Radar(_) = rep {
                    let p = crate::live::pipeline::pose_record(&core, *stamp_ns);
                    // Offline stamps are sim time in ns.
                    estimate.push(sim::truth::TimedPose {
                        t_s: *stamp_ns as f64 / 1e9,
                        x_m: p.x_m,
                        y_m: p.y_m,
                        yaw_rad: p.yaw_rad,
                    });
                }
            }
            sim::offline::Event::Imu { sample } => {
                core.step(&CoreInput::Imu(*sample));
            }
        }
    }
    core.finish();
    Ok(MapRun {
        map: core.map_array(),
        estimate,
        radar_frames,
        radar_cpu_ns,
        boresight_correction_rad: core.boresight().correction_rad(),
        azimuth_state: core.azimuth_calibration().state(),
        summary_warnings: core.summary_warnings(),
        stats: core.stats(),
        wall_heading: core.wall_heading().stats(),
    })
}

/// Generates the offline run of `world` with `seed`, with the radar `.cfg` the daemon ships.
pub fn generate(world: &World, seed: u64) -> Result<sim::offline::OfflineRun, EvalError> {
    generate_with_cfg(world, seed, DEMO_RADAR_CFG)
}

/// [`generate`] with another radar `.cfg` (the simulated radar follows it as the board would).
pub fn generate_with_cfg(
    world: &World,
    seed: u64,
    cfg_text: &str,
) -> Result<sim::offline::OfflineRun, EvalError> {
    let opts = sim::offline::OfflineOptions {
        seed,
        cfg_text: cfg_text.to_string(),
        ..sim::offline::OfflineOptions::default()
    };
    sim::offline::generate(world, &opts).map_err(|source| EvalError::Generate {
        world: world.name.clone(),
        seed,
        source,
    })
}

fn preset_name(p: Preset) -> &'static str {
    match p {
        Preset::Default => "default",
        Preset::Thesis => "thesis",
    }
}

fn write_err(path: &Path) -> impl Fn(String) -> EvalError + '_ {
    move |reason| EvalError::Write {
        path: path.to_path_buf(),
        reason,
    }
}

#[derive(Default, Clone, Copy)]
struct Acc {
    n: f64,
    f1: f64,
    precision: f64,
    recall: f64,
    ghost: f64,
    free_on_wall: f64,
    ate: f64,
    ate_ratio: f64,
    drift: f64,
    cpu_ns: f64,
    frames: f64,
    rejected: f64,
}

impl Acc {
    fn add(&mut self, sc: &sim::score::Scores, m: &MapRun) {
        let ate = sc.ate_rmse_m.unwrap_or(0.0);
        self.n += 1.0;
        self.f1 += sc.f1;
        self.precision += sc.precision;
        self.recall += sc.recall;
        self.ghost += sc.ghost_ratio;
        self.free_on_wall += sc.free_on_wall_ratio;
        self.ate += ate;
        self.ate_ratio += if sc.distance_m > 0.0 {
            ate / sc.distance_m
        } else {
            0.0
        };
        self.drift += sc.final_drift_ratio.unwrap_or(0.0);
        self.cpu_ns += m.radar_cpu_ns as f64;
        self.frames += m.radar_frames as f64;
        self.rejected += m.stats.radar_rejected as f64;
    }

    fn merge(&mut self, o: &Acc) {
        self.n += o.n;
        self.f1 += o.f1;
        self.precision += o.precision;
        self.recall += o.recall;
        self.ghost += o.ghost;
        self.free_on_wall += o.free_on_wall;
        self.ate += o.ate;
        self.ate_ratio += o.ate_ratio;
        self.drift += o.drift;
        self.cpu_ns += o.cpu_ns;
        self.frames += o.frames;
        self.rejected += o.rejected;
    }

    fn row(&self, world: &str, preset: Preset, res: f64, seeds: u64, frame_period_ms: f64) -> EvalRow {
        let n = self.n.max(1.0);
        EvalRow {
            world: world.to_string(),
            preset: preset_name(preset).into(),
            resolution_m: res,
            seeds,
            f1: self.f1 / n,
            precision: self.precision / n,
            recall: self.recall / n,
            ghost_ratio: self.ghost / n,
            free_on_wall_ratio: self.free_on_wall / n,
            ate_rmse_m: self.ate / n,
            ate_ratio: self.ate_ratio / n,
            final_drift_ratio: self.drift / n,
            radar_step_us: self.cpu_ns / self.frames.max(1.0) / 1e3,
            frame_period_ms,
            radar_frames: self.frames / n,
            radar_rejected: self.rejected / n,
        }
    }
}

/// The ensemble evaluation: every (world, member, seed) generated with the member's sensors and the
/// member's materials, mapped by every (preset, resolution), scored against the world's true geometry.
fn run_ensemble(opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    let seeds = opts.seeds.max(1);
    let cfg_text = opts.radar_cfg_text.as_deref().unwrap_or(DEMO_RADAR_CFG);
    let family = sim::ensemble::SensorFamily::new(opts.family_seed);
    let members = family.members(opts.ensemble);
    let score_opts = sim::score::ScoreOptions::default();
    let nk = opts.presets.len() * opts.resolutions_m.len();
    let (mut rows, mut ensemble, mut pictures) = (Vec::new(), Vec::new(), Vec::new());
    // Per member, per (preset, resolution): the angle calibration a first run saved.
    let mut starts: Vec<Vec<Option<ekf::AzimuthCalibrationState>>> = vec![vec![None; nk]; members.len()];
    if let Some(name) = &opts.calibrated_on {
        let world = World::load_named(name).map_err(|source| EvalError::World {
            world: name.clone(),
            source,
        })?;
        for (im, member) in members.iter().enumerate() {
            let run = sim::offline::generate(&member.world(&world), &member.offline_options(1, cfg_text))
                .map_err(|source| EvalError::Generate {
                    world: world.name.clone(),
                    seed: 1,
                    source,
                })?;
            for (ip, &preset) in opts.presets.iter().enumerate() {
                for (ir, &res) in opts.resolutions_m.iter().enumerate() {
                    let first = map_as_asked(opts, &world, &run, preset, res, None)?;
                    if let Some(slot) = starts
                        .get_mut(im)
                        .and_then(|v| v.get_mut(ip * opts.resolutions_m.len() + ir))
                    {
                        *slot = Some(first.azimuth_state);
                    }
                }
            }
        }
    }
    for name in &opts.worlds {
        let world = World::load_named(name).map_err(|source| EvalError::World {
            world: name.clone(),
            source,
        })?;
        // per member, per (preset, resolution)
        let mut acc = vec![vec![Acc::default(); nk]; members.len()];
        let mut picture_maps: Vec<(u64, ogm::OccupancyArray)> = Vec::new();
        let mut picture_truth = None;
        let mut frame_period_ms = 0.0;
        for (im, member) in members.iter().enumerate() {
            let varied = member.world(&world);
            for seed in 1..=seeds {
                let run = sim::offline::generate(&varied, &member.offline_options(seed, cfg_text)).map_err(
                    |source| EvalError::Generate {
                        world: world.name.clone(),
                        seed,
                        source,
                    },
                )?;
                frame_period_ms = run.radar.frame_period_s * 1e3;
                for (ip, &preset) in opts.presets.iter().enumerate() {
                    for (ir, &res) in opts.resolutions_m.iter().enumerate() {
                        let start = starts
                            .get(im)
                            .and_then(|v| v.get(ip * opts.resolutions_m.len() + ir))
                            .and_then(Option::as_ref);
                        let m = map_as_asked(opts, &world, &run, preset, res, start)?;
                        let sc =
                            sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &score_opts)
                                .map_err(|source| EvalError::Score {
                                    world: world.name.clone(),
                                    source,
                                })?;
                        if let Some(a) = acc
                            .get_mut(im)
                            .and_then(|v| v.get_mut(ip * opts.resolutions_m.len() + ir))
                        {
                            a.add(&sc, &m);
                        }
                        if seed == 1 && ir == 0 && ip == 0 {
                            if picture_truth.is_none() {
                                picture_truth = Some(sim::score::truth_array(
                                    &world,
                                    &run.truth,
                                    res,
                                    &score_opts.visibility,
                                ));
                            }
                            picture_maps.push((member.index, m.map));
                        }
                    }
                }
            }
        }
        let mut first_f1: Vec<f64> = Vec::new();
        for (ip, &preset) in opts.presets.iter().enumerate() {
            for (ir, &res) in opts.resolutions_m.iter().enumerate() {
                let k = ip * opts.resolutions_m.len() + ir;
                let per: Vec<Acc> = acc
                    .iter()
                    .map(|v| v.get(k).copied().unwrap_or_default())
                    .collect();
                let mut all = Acc::default();
                for a in &per {
                    all.merge(a);
                }
                rows.push(all.row(
                    &world.name,
                    preset,
                    res,
                    seeds * members.len() as u64,
                    frame_period_ms,
                ));
                let mean_of = |f: &dyn Fn(&Acc) -> f64| -> Vec<f64> {
                    per.iter().map(|a| f(a) / a.n.max(1.0)).collect()
                };
                let f1 = mean_of(&|a| a.f1);
                let worst_member = f1
                    .iter()
                    .enumerate()
                    .min_by(|a, b| a.1.total_cmp(b.1))
                    .and_then(|(i, _)| members.get(i))
                    .map(|m| m.index)
                    .unwrap_or(0);
                if k == 0 {
                    first_f1 = f1.clone();
                }
                ensemble.push(EnsembleRow {
                    world: world.name.clone(),
                    preset: preset_name(preset).into(),
                    resolution_m: res,
                    members: members.len() as u64,
                    seeds,
                    f1: Spread::of(&f1, true),
                    precision: Spread::of(&mean_of(&|a| a.precision), true),
                    recall: Spread::of(&mean_of(&|a| a.recall), true),
                    ghost_ratio: Spread::of(&mean_of(&|a| a.ghost), false),
                    free_on_wall_ratio: Spread::of(&mean_of(&|a| a.free_on_wall), false),
                    ate_rmse_m: Spread::of(&mean_of(&|a| a.ate), false),
                    ate_ratio: Spread::of(&mean_of(&|a| a.ate_ratio), false),
                    worst_member,
                    member_f1: f1,
                });
            }
        }
        if let (Some(out), Some(truth)) = (&opts.out, picture_truth) {
            // truth | the first preset on the worst member | on the median member (seed 1, first cell size)
            let mut order: Vec<usize> = (0..first_f1.len()).collect();
            order.sort_by(|a, b| first_f1[*a].total_cmp(&first_f1[*b]));
            let mut panels = vec![&truth];
            for pick in [order.first(), order.get(order.len() / 2)].into_iter().flatten() {
                if let Some((_, m)) = picture_maps.get(*pick) {
                    panels.push(m);
                }
            }
            let path = out.join(format!("{}_ensemble.png", world.name));
            write_side_by_side(&panels, &path)?;
            pictures.push(path);
        }
    }
    let report = EvalReport {
        rows,
        pictures,
        ensemble,
        members,
        calibrated_on: opts.calibrated_on.clone(),
        from_true_pose: opts.from_true_pose,
    };
    if let Some(out) = &opts.out {
        write_json_and_markdown(out, "ensemble", &report, &ensemble_markdown(&report))?;
        let path = out.join("ensemble.png");
        write_ensemble_chart(&report, &path)?;
    }
    Ok(report)
}

/// Writes `STEM.json` (the report) and `STEM.md` (its table) into `out`.
pub fn write_json_and_markdown(
    out: &Path,
    stem: &str,
    report: &EvalReport,
    markdown: &str,
) -> Result<(), EvalError> {
    let path = out.join(format!("{stem}.json"));
    let json = serde_json::to_string_pretty(report).map_err(|e| write_err(&path)(e.to_string()))?;
    std::fs::write(&path, json).map_err(|e| write_err(&path)(e.to_string()))?;
    let path = out.join(format!("{stem}.md"));
    std::fs::write(&path, markdown).map_err(|e| write_err(&path)(e.to_string()))
}

/// The line that says a report's maps were drawn from the true pose (empty when they were not).
fn true_pose_line(r: &EvalReport) -> &'static str {
    if r.from_true_pose {
        "Every map was drawn from the true pose (`--from-true-pose`): the mapper's and the radar's losses \
         alone; the ATE columns score the filter's estimate, which drew nothing.\n\n"
    } else {
        ""
    }
}

/// The ensemble table (markdown): per (world, preset, cell) the mean, worst and spread (σ over members).
pub fn ensemble_markdown(r: &EvalReport) -> String {
    let mut s = match &r.calibrated_on {
        Some(w) => format!(
            "Every run started from the angle calibration its board saved on a first run in {w} \
             (`radar.calibration_file`).\n\n"
        ),
        None => String::new(),
    };
    s += true_pose_line(r);
    s += "| world | preset | cell (cm) | members x seeds | F1 mean | F1 worst | F1 σ | ghosts mean | ghosts worst | free on wall mean | free on wall worst | ATE mean (m) | ATE worst (m) | worst member |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for e in &r.ensemble {
        s += &format!(
            "| {} | {} | {:.0} | {} x {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} |\n",
            e.world,
            e.preset,
            e.resolution_m * 100.0,
            e.members,
            e.seeds,
            e.f1.mean,
            e.f1.worst,
            e.f1.std,
            e.ghost_ratio.mean,
            e.ghost_ratio.worst,
            e.free_on_wall_ratio.mean,
            e.free_on_wall_ratio.worst,
            e.ate_rmse_m.mean,
            e.ate_rmse_m.worst,
            e.worst_member,
        );
    }
    s
}

/// One picture of the ensemble: per world (left to right in table order), per preset (default dark,
/// thesis light), per cell size (narrower bars for the later ones), a bar to the mean F1 and a whisker from
/// the worst to the best member. Guide lines at F1 0.80 and 0.85; the frame spans F1 0 to 1.
pub fn write_ensemble_chart(r: &EvalReport, path: &Path) -> Result<(), EvalError> {
    const H: usize = 240;
    const MARGIN: usize = 10;
    const BAR: usize = 8;
    let mut worlds: Vec<&str> = Vec::new();
    for e in &r.ensemble {
        if !worlds.contains(&e.world.as_str()) {
            worlds.push(&e.world);
        }
    }
    let per_world = r
        .ensemble
        .iter()
        .filter(|e| Some(&e.world.as_str()) == worlds.first())
        .count()
        .max(1);
    let group = per_world * (BAR + 3) + 14;
    let width = 2 * MARGIN + group * worlds.len().max(1);
    let height = H + 2 * MARGIN;
    let mut img = vec![255u8; width * height];
    let y_of = |f1: f64| MARGIN + H - ((f1.clamp(0.0, 1.0) * H as f64).round() as usize).min(H);
    let put = |img: &mut [u8], x: usize, y: usize, v: u8| {
        if let Some(p) = img.get_mut(y * width + x) {
            *p = v;
        }
    };
    for x in MARGIN..width - MARGIN {
        for (f, dash) in [(0.0, 1), (1.0, 1), (0.8, 4), (0.85, 2)] {
            if x % dash == 0 || dash == 1 {
                put(&mut img, x, y_of(f), 150);
            }
        }
    }
    for (iw, w) in worlds.iter().enumerate() {
        let x0 = MARGIN + iw * group + 7;
        for (j, e) in r.ensemble.iter().filter(|e| e.world == *w).enumerate() {
            let shade = if e.preset == "default" { 40 } else { 170 };
            let bx = x0 + j * (BAR + 3);
            for y in y_of(e.f1.mean)..=y_of(0.0) {
                for x in bx..bx + BAR {
                    put(&mut img, x, y, shade);
                }
            }
            let cx = bx + BAR / 2;
            for y in y_of(e.f1.best)..=y_of(e.f1.worst) {
                put(&mut img, cx, y, 0);
                put(&mut img, cx + 1, y, 0);
            }
            for x in bx + 1..bx + BAR - 1 {
                put(&mut img, x, y_of(e.f1.worst), 0);
                put(&mut img, x, y_of(e.f1.best), 0);
            }
        }
    }
    let file = std::fs::File::create(path).map_err(|e| write_err(path)(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| write_err(path)(e.to_string()))?;
    wr.write_image_data(&img)
        .map_err(|e| write_err(path)(e.to_string()))?;
    wr.finish().map_err(|e| write_err(path)(e.to_string()))
}

/// Runs the evaluation.
pub fn run(opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    if opts.worlds.is_empty() {
        return Err(EvalError::Empty("worlds"));
    }
    if opts.presets.is_empty() {
        return Err(EvalError::Empty("presets"));
    }
    if opts.resolutions_m.is_empty() {
        return Err(EvalError::Empty("resolutions"));
    }
    if let Some(out) = &opts.out {
        std::fs::create_dir_all(out).map_err(|e| write_err(out)(e.to_string()))?;
    }
    if opts.ensemble > 0 {
        return run_ensemble(opts);
    }
    if opts.calibrated_on.is_some() {
        return Err(EvalError::CalibratedOnNeedsEnsemble);
    }
    let seeds = opts.seeds.max(1);
    let score_opts = sim::score::ScoreOptions::default();
    let mut rows = Vec::new();
    let mut pictures = Vec::new();
    for name in &opts.worlds {
        let world = World::load_named(name).map_err(|source| EvalError::World {
            world: name.clone(),
            source,
        })?;
        let mut acc = vec![Acc::default(); opts.presets.len() * opts.resolutions_m.len()];
        let mut picture_maps: Vec<(Preset, ogm::OccupancyArray)> = Vec::new();
        let mut picture_truth = None;
        let mut frame_period_ms = 0.0;
        for seed in 1..=seeds {
            let cfg_text = opts.radar_cfg_text.as_deref().unwrap_or(DEMO_RADAR_CFG);
            let run = generate_with_cfg(&world, seed, cfg_text)?;
            frame_period_ms = run.radar.frame_period_s * 1e3;
            for (ip, &preset) in opts.presets.iter().enumerate() {
                for (ir, &res) in opts.resolutions_m.iter().enumerate() {
                    let m = map_as_asked(opts, &world, &run, preset, res, None)?;
                    let sc =
                        sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &score_opts)
                            .map_err(|source| EvalError::Score {
                                world: world.name.clone(),
                                source,
                            })?;
                    if let Some(a) = acc.get_mut(ip * opts.resolutions_m.len() + ir) {
                        a.add(&sc, &m);
                    }
                    if seed == 1 && ir == 0 {
                        if picture_truth.is_none() {
                            picture_truth = Some(sim::score::truth_array(
                                &world,
                                &run.truth,
                                res,
                                &score_opts.visibility,
                            ));
                        }
                        picture_maps.push((preset, m.map));
                    }
                }
            }
        }
        for (ip, &preset) in opts.presets.iter().enumerate() {
            for (ir, &res) in opts.resolutions_m.iter().enumerate() {
                let a = acc
                    .get(ip * opts.resolutions_m.len() + ir)
                    .copied()
                    .unwrap_or_default();
                rows.push(a.row(&world.name, preset, res, seeds, frame_period_ms));
            }
        }
        if let (Some(out), Some(truth)) = (&opts.out, picture_truth) {
            // truth | thesis | default (whichever of them were evaluated)
            let mut panels = vec![&truth];
            for want in [Preset::Thesis, Preset::Default] {
                if let Some((_, m)) = picture_maps.iter().find(|(p, _)| *p == want) {
                    panels.push(m);
                }
            }
            let path = out.join(format!("{}.png", world.name));
            write_side_by_side(&panels, &path)?;
            pictures.push(path);
        }
    }
    let report = EvalReport {
        rows,
        pictures,
        ensemble: Vec::new(),
        members: Vec::new(),
        calibrated_on: None,
        from_true_pose: opts.from_true_pose,
    };
    if let Some(out) = &opts.out {
        write_json_and_markdown(out, "eval", &report, &table_markdown(&report))?;
    }
    Ok(report)
}

/// The report as a markdown table.
pub fn table_markdown(r: &EvalReport) -> String {
    let mut s = String::from(true_pose_line(r));
    s.push_str(
        "| world | preset | cell (cm) | seeds | F1 | precision | recall | ghost ratio | free on wall | ATE (m) | ATE / distance | CPU / frame (µs) | frames rejected |\n",
    );
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for row in &r.rows {
        s += &format!(
            "| {} | {} | {:.0} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} % | {:.0} | {:.0} of {:.0} |\n",
            row.world,
            row.preset,
            row.resolution_m * 100.0,
            row.seeds,
            row.f1,
            row.precision,
            row.recall,
            row.ghost_ratio,
            row.free_on_wall_ratio,
            row.ate_rmse_m,
            row.ate_ratio * 100.0,
            row.radar_step_us,
            row.radar_rejected,
            row.radar_frames,
        );
    }
    s
}

/// Gray level of a map value as nav2 `map_saver` writes it in trinary mode with its default thresholds
/// (occupied at 65 and above: 0; free at 25 and below: 254; else unknown: 205), i.e. what the saved PGM
/// holds and what the scorer counts. A cell a clearing ray crossed once (value about 49) is unknown to
/// both, so the picture does not draw it as the faint streak a probability shading would.
fn gray(v: i8) -> u8 {
    ogm::map_saver_pixel(v, ogm::MapSaverFlavor::nav2_default())
}

/// Pixels per metre of the picture.
const PICTURE_PX_PER_M: f64 = 80.0;
/// Gap between panels, px.
const PICTURE_GAP_PX: usize = 8;

/// Writes the maps side by side, all resampled onto one common metric window and pixel size (the union of
/// their extents), as one grayscale PNG.
pub fn write_side_by_side(maps: &[&ogm::OccupancyArray], path: &Path) -> Result<(), EvalError> {
    let nonempty: Vec<&&ogm::OccupancyArray> = maps.iter().filter(|m| m.width > 0 && m.height > 0).collect();
    let (mut x0, mut y0, mut x1, mut y1) =
        (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for m in &nonempty {
        x0 = x0.min(m.origin_x_m);
        y0 = y0.min(m.origin_y_m);
        x1 = x1.max(m.origin_x_m + f64::from(m.width) * m.resolution_m);
        y1 = y1.max(m.origin_y_m + f64::from(m.height) * m.resolution_m);
    }
    if !(x1 > x0 && y1 > y0) {
        (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
    }
    let pw = (((x1 - x0) * PICTURE_PX_PER_M).ceil() as usize).clamp(1, 4000);
    let ph = (((y1 - y0) * PICTURE_PX_PER_M).ceil() as usize).clamp(1, 4000);
    let n = maps.len().max(1);
    let width = pw * n + PICTURE_GAP_PX * (n - 1);
    let mut img = vec![255u8; width * ph];
    for (k, m) in maps.iter().enumerate() {
        let left = k * (pw + PICTURE_GAP_PX);
        for py in 0..ph {
            // row 0 of the image is max y
            let y = y1 - (py as f64 + 0.5) / PICTURE_PX_PER_M;
            for px in 0..pw {
                let x = x0 + (px as f64 + 0.5) / PICTURE_PX_PER_M;
                let v = cell_at(m, x, y);
                if let Some(p) = img.get_mut(py * width + left + px) {
                    *p = gray(v);
                }
            }
        }
    }
    let file = std::fs::File::create(path).map_err(|e| write_err(path)(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width as u32, ph as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| write_err(path)(e.to_string()))?;
    w.write_image_data(&img)
        .map_err(|e| write_err(path)(e.to_string()))?;
    w.finish().map_err(|e| write_err(path)(e.to_string()))
}

/// The map's value at a metric point (-1 outside).
fn cell_at(m: &ogm::OccupancyArray, x_m: f64, y_m: f64) -> i8 {
    if m.resolution_m <= 0.0 {
        return -1;
    }
    let cx = ((x_m - m.origin_x_m) / m.resolution_m).floor();
    let cy = ((y_m - m.origin_y_m) / m.resolution_m).floor();
    if cx < 0.0 || cy < 0.0 || cx >= f64::from(m.width) || cy >= f64::from(m.height) {
        return -1;
    }
    m.data
        .get(cy as usize * m.width as usize + cx as usize)
        .copied()
        .unwrap_or(-1)
}
