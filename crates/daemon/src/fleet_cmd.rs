//! `radarmap fleet`: the base station of a fleet of robots (see `radarmap::fleet_station`).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use radarmap::config;
use radarmap::fleet_station::{self, StationOptions};

/// Arguments of `radarmap fleet`.
#[derive(Debug, clap::Args)]
pub struct FleetArgs {
    /// The config file: `[fleet]` (Zenoh endpoints, accepted robots, start poses, alignment), `[mapping.grid]`
    /// (the robots' grid) and `[share]` (iceoryx2). Without it: defaults, a Zenoh peer listening on
    /// --listen.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Listen on this Zenoh endpoint (added to fleet.zenoh.listen), e.g. tcp/0.0.0.0:7447.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Connect to this Zenoh endpoint (added to fleet.zenoh.connect), e.g. a zenohd router.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Write the fused map as STEM.pgm + STEM.yaml (map_saver) at the stop and every --save-interval-s.
    #[arg(long, value_name = "STEM")]
    pub save_map: Option<PathBuf>,
    /// Save period while running, s.
    #[arg(long, default_value_t = 10.0)]
    pub save_interval_s: f64,
    /// Stop by itself after this many seconds (0 = until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub duration_s: f64,
    /// Do not serve the fused map over iceoryx2.
    #[arg(long)]
    pub no_share: bool,
    /// Write the final report (per robot: alignment, score, bytes/s; refusals; CPU) as JSON here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Serve the Foxglove live view (the daemon's `[live]`, which turns it on too): the fused map on `/map`,
    /// each robot's aligned pose on `/tf` (`map`→`<robot>`), the alignments and refusals on `/fleet/status`.
    #[arg(long)]
    pub live: bool,
    /// Address the live view binds (default: `[live] bind`).
    #[arg(long)]
    pub live_bind: Option<String>,
    /// Port of the live view (0 = any free one; the log says which; default: `[live] port`).
    #[arg(long)]
    pub live_port: Option<u16>,
}

/// Errors of `radarmap fleet`.
#[derive(Debug, thiserror::Error)]
pub enum FleetCmdError {
    #[error("{0}")]
    Config(#[from] config::ConfigError),
    #[error("{0}")]
    Station(#[from] fleet_station::StationError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("signals: {0}")]
    Signals(std::io::Error),
}

/// Runs `radarmap fleet`.
pub fn run(args: &FleetArgs) -> Result<(), FleetCmdError> {
    let mut cfg = match &args.config {
        Some(path) => {
            let source = std::fs::read_to_string(path).map_err(|source| FleetCmdError::Io {
                path: path.clone(),
                source,
            })?;
            config::parse(path, &source, None)?
        }
        None => config::Config::default(),
    };
    cfg.fleet.zenoh.listen.extend(args.listen.iter().cloned());
    cfg.fleet.zenoh.connect.extend(args.connect.iter().cloned());
    let shutdown = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, shutdown.clone()).map_err(FleetCmdError::Signals)?;
    }
    let share = (!args.no_share && cfg.share.enabled).then(|| radarmap::share::ShareConfig {
        iceoryx2_config: cfg.share.iceoryx2_config.clone(),
        root_path: cfg.share.root_path.clone(),
        prefix: cfg.share.prefix.clone(),
    });
    let mut live = cfg.live.clone();
    live.enabled |= args.live;
    if let Some(b) = &args.live_bind {
        live.bind = b.clone();
    }
    if let Some(p) = args.live_port {
        live.port = p;
    }
    let opts = StationOptions {
        fleet: cfg.fleet.clone(),
        grid: cfg.mapping.grid.clone(),
        share,
        save_map: args.save_map.clone(),
        save_interval: Some(Duration::from_secs_f64(args.save_interval_s.max(0.5))),
        duration: (args.duration_s > 0.0).then(|| Duration::from_secs_f64(args.duration_s)),
        shutdown,
        walls: Some(cfg.mapping.walls.clone()),
        live: live
            .enabled
            .then(|| radarmap::foxglove_live::LiveConfig::from_section(&live)),
    };
    let (report, _state) = fleet_station::run(&opts)?;
    println!("{}", fleet_station::report_markdown(&report));
    if let Some(path) = &args.report {
        let json = serde_json::to_string_pretty(&report).unwrap_or_default();
        std::fs::write(path, json).map_err(|source| FleetCmdError::Io {
            path: path.clone(),
            source,
        })?;
    }
    if let Some(stem) = &args.save_map {
        println!("wrote {}.{{pgm,yaml}}", stem.display());
    }
    Ok(())
}
