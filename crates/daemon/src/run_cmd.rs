//! `radarmap run` and `radarmap check-config`.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use radarmap::config::{self, DriveKind, Preset};
use radarmap::live::{self, RunOptions};

/// Arguments of `radarmap run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The config file (see config/radarmap.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// The radar's CLI port (overrides radar.cli_port).
    #[arg(long)]
    pub radar_cli: Option<PathBuf>,
    /// The radar's data port (overrides radar.data_port).
    #[arg(long)]
    pub radar_data: Option<PathBuf>,
    /// The IMU's serial port (overrides imu.port).
    #[arg(long)]
    pub imu: Option<PathBuf>,
    /// The wheel output (overrides drive.output).
    #[arg(long, value_enum)]
    pub drive: Option<DriveKind>,
    /// Where the MCAP segments go (overrides log.dir).
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
    /// The pipeline preset (overrides the config's `preset`).
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Stop by itself after this many seconds (0 = run until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub duration_s: f64,
    /// Stop by itself this many seconds after the motion plan completes.
    #[arg(long)]
    pub exit_after_plan_s: Option<f64>,
    /// With `--drive sim`: send the pulses to the simulated robot served on this Unix datagram socket
    /// (`radarmap::live::sim_link`); without it the simulated output goes nowhere.
    #[arg(long)]
    pub sim_drive_socket: Option<PathBuf>,
    /// At the stop, write the final map as STEM.pgm + STEM.yaml (map_server) and STEM.png.
    #[arg(long, value_name = "STEM")]
    pub save_map: Option<PathBuf>,
}

/// Errors of `radarmap run` and `check-config`.
#[derive(Debug, thiserror::Error)]
pub enum RunCmdError {
    #[error("{0}")]
    Config(#[from] config::ConfigError),
    #[error("{0}")]
    Run(#[from] live::RunError),
    #[error("--sim-drive-socket {path}: {source}")]
    SimDrive { path: PathBuf, source: std::io::Error },
    #[error("{0}")]
    SaveMap(#[from] radarmap::demo::DemoError),
}

/// Loads the config and applies the command-line overrides.
pub fn load_with_overrides(args: &RunArgs) -> Result<config::Loaded, RunCmdError> {
    let mut loaded = config::load(&args.config, args.preset)?;
    let c = &mut loaded.config;
    if let Some(p) = &args.radar_cli {
        c.radar.cli_port = p.clone();
    }
    if let Some(p) = &args.radar_data {
        c.radar.data_port = p.clone();
    }
    if let Some(p) = &args.imu {
        c.imu.port = p.clone();
    }
    if let Some(d) = args.drive {
        c.drive.output = d.to_output();
    }
    if let Some(d) = &args.log_dir {
        c.log.dir = d.clone();
    }
    Ok(loaded)
}

/// Runs `radarmap run`.
pub fn run(args: &RunArgs) -> Result<(), RunCmdError> {
    let loaded = load_with_overrides(args)?;
    tracing::info!(
        config = %loaded.path.display(),
        preset = %loaded.config.preset,
        radar_cfg = %loaded.radar_cfg_path.display(),
        "radarmap starting"
    );
    for w in loaded.warnings() {
        tracing::warn!("{w}");
    }
    let sim_sink = match &args.sim_drive_socket {
        Some(path) => Some(
            live::sim_link::socket_sink(path).map_err(|source| RunCmdError::SimDrive {
                path: path.clone(),
                source,
            })?,
        ),
        None => None,
    };
    let summary = live::run(RunOptions {
        loaded,
        sim_sink,
        stop_after_plan: args.exit_after_plan_s.map(std::time::Duration::from_secs_f64),
        max_duration: (args.duration_s > 0.0).then(|| std::time::Duration::from_secs_f64(args.duration_s)),
        shutdown: Arc::new(AtomicBool::new(false)),
        handle_signals: true,
        collect_trajectory: false,
    })?;
    let s = summary.core.stats();
    for w in summary.core.summary_warnings() {
        tracing::warn!("{w}");
    }
    let p = &summary.pipeline;
    tracing::info!(
        radar_frames = s.radar_frames,
        radar_rejected = s.radar_rejected,
        rejected_by = %s.rejected_by.summary(),
        detections_floor = s.detections_floor,
        detections_unconfirmed = s.detections_unconfirmed,
        movers_unconfirmed = s.movers_unconfirmed,
        movers_static_to_filter = s.movers_static_to_filter,
        imu_samples = s.imu_samples,
        known_cells = summary.core.grid().known_cell_count(),
        recording = summary.recording.as_deref().unwrap_or("off"),
        boresight = %summary.core.boresight_summary(),
        wall_heading = %summary.core.wall_heading_summary(),
        "radarmap stopped"
    );
    tracing::info!(
        radar_frame_cpu = %p.radar_cpu.summary_us(),
        radar_iteration_cpu = %p.radar_iteration_cpu.summary_us(),
        imu_sample_cpu = %p.imu_cpu.summary_us(),
        merge_wait = %p.merge_wait.summary_us(),
        handoff_latency = %p.handoff_latency.summary_us(),
        publish_latency = %summary.publish_latency.summary_us(),
        "measurements"
    );
    if let Some(stem) = &args.save_map {
        let map = summary.core.map_array();
        let pgm = radarmap::demo::write_map(&map, stem)?;
        tracing::info!(map = %pgm.display(), "map saved");
    }
    Ok(())
}

/// What `check-config` says of the saved angle calibration: where it is kept and what it holds now.
fn calibration_story(c: &config::Config) -> String {
    let a = &c.azimuth_calibration;
    let Some(path) = c.radar.calibration_file.as_ref().filter(|_| a.enabled) else {
        return "# angle calibration: not kept between runs (every run starts from nothing)\n".into();
    };
    let held = match radarmap::calibration::load(path, a) {
        Ok(Some(st)) => format!(
            "holds {:+.2} deg at the boresight from {} frames; the next run starts from it",
            st.correction_at_boresight_deg(),
            st.frames_used
        ),
        Ok(None) => "no file yet: the next run starts from nothing and writes it".into(),
        Err(e) => format!("{e}: the next run starts from nothing and replaces it"),
    };
    format!("# angle calibration kept in {}: {held}\n", path.display())
}

/// What `check-config` says of the shared-memory outputs and the live view (the README's story).
fn share_story(c: &config::Config) -> String {
    let mut t = String::new();
    if c.share.enabled {
        let source =
            if c.share.iceoryx2_config.is_none() && c.share.root_path.is_none() && c.share.prefix.is_none() {
                "iceoryx2's built-in defaults; `radarmap listen` with no option uses the same"
            } else {
                "overridden in [share]; start `radarmap listen --config` with this file"
            };
        match radarmap::share::effective_paths(&c.share.share_config()) {
            Ok((root, prefix)) => {
                t += &format!("\n# shared memory: on, iceoryx2 root {root}, prefix {prefix} ({source})")
            }
            Err(e) => {
                t += &format!("\n# warning: share.iceoryx2_config: {e}; run would start with sharing off")
            }
        }
    } else {
        t += "\n# shared memory: off ([share] enabled = false)";
    }
    if c.live.enabled {
        t += &format!(
            "\n# live view: on, Foxglove WebSocket on ws://{}:{}{} (under systemd install config/radarmap-live.conf)",
            c.live.bind,
            c.live.port,
            if c.live.bind == "127.0.0.1" || c.live.bind == "localhost" || c.live.bind == "::1" {
                format!(
                    ", localhost only: ssh -L {p}:localhost:{p} pi@robot",
                    p = c.live.port
                )
            } else {
                ", reachable from the network: unencrypted and unauthenticated".to_string()
            }
        );
    } else {
        t += "\n# live view: off ([live] enabled = false; `radarmap demo --live` turns it on)";
    }
    t
}

/// Runs `radarmap check-config FILE`: validates it and prints the effective config.
pub fn check_config(file: &std::path::Path, preset: Option<Preset>) -> Result<(), RunCmdError> {
    let loaded = config::load(file, preset)?;
    let p = &loaded.radar_params;
    let mut text = format!("# {}: OK (preset {})\n", file.display(), loaded.config.preset);
    for w in loaded.warnings() {
        text += &format!("# warning: {w}\n");
    }
    text += &format!(
        "# radar .cfg {}: {} TX x {} RX, range resolution {:.3} m, max range {:.2} m, velocity resolution {:.3} m/s, \
         max velocity {:.2} m/s, frame period {:.1} ms, azimuth resolution {:.1} deg",
        loaded.radar_cfg_path.display(),
        p.num_tx,
        p.num_rx,
        p.range_resolution_m,
        p.max_range_m,
        p.velocity_resolution_mps,
        p.max_velocity_mps,
        p.frame_period_s * 1e3,
        p.azimuth_resolution_rad.to_degrees()
    );
    text += &share_story(&loaded.config);
    text += "\n# integrity checks the core applies to every radar frame with this .cfg (a frame that fails one is \
             dropped and counted by reason):\n";
    for c in awr1843::Quantisation::from_params(p).checks() {
        text += &format!("#   {c}\n");
    }
    text += &calibration_story(&loaded.config);
    if p.has_elevation {
        text += &format!(
            "# elevation antenna: detections with z <= mapping.floor_z_m ({} m) are floor clutter, not mapped\n",
            loaded.config.mapping.floor_z_m
        );
    }
    text += &format!(
        "# keys that define the {} preset (`--preset` forces them over the file): {}\n",
        loaded.config.preset,
        config::preset_defining_keys(loaded.config.preset).join(", ")
    );
    text += &loaded.config.to_toml()?;
    use std::io::Write;
    // A closed pipe (`| head`) is not an error of ours.
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
    Ok(())
}
