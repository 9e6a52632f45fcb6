//! `radarmap demo`: the main job on a machine with no robot.

use std::path::PathBuf;

use radarmap::demo::{self, DemoOptions};

/// Arguments of `radarmap demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// The simulated world: a built-in name (thesis_hallway, thesis_box, l_corridor, office, hallway_people)
    /// or a world .toml file.
    #[arg(long, default_value = "thesis_hallway")]
    pub world: String,
    /// Output directory (map, true map, trajectories, scores, the MCAP log).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Cell size, m.
    #[arg(long, default_value_t = 0.05)]
    pub resolution_m: f64,
    /// Give up after this many seconds if the plan has not completed.
    #[arg(long, default_value_t = 180.0)]
    pub max_s: f64,
    /// Do not record an MCAP log (then the thesis preset cannot re-map the run).
    #[arg(long)]
    pub no_log: bool,
    /// Do not publish over iceoryx2 shared memory (on by default, with iceoryx2's built-in defaults, which
    /// `radarmap listen` uses too).
    #[arg(long)]
    pub no_share: bool,
    /// Override iceoryx2's root path (then `listen --iceoryx2-root` must say the same).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// Override iceoryx2's shared-memory prefix (then `listen --iceoryx2-prefix` must say the same).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
    /// Serve the Foxglove live view (WebSocket, `ws://127.0.0.1:8765`); with --fleet, the base station's.
    #[arg(long)]
    pub live: bool,
    /// Address the live view binds.
    #[arg(long, default_value = "127.0.0.1")]
    pub live_bind: String,
    /// Port of the live view (0 = any free one; the log says which).
    #[arg(long, default_value_t = 8765)]
    pub live_port: u16,
    /// Seconds to stay up after the plan completed (with --live, the final map stays on screen).
    #[arg(long)]
    pub linger_s: Option<f64>,
    /// Run a fleet of N robots instead (each its own daemon and emulated devices, publishing over Zenoh on
    /// loopback) with the base station aligning and fusing their maps; the world is the fleet file's.
    #[arg(long, value_name = "N")]
    pub fleet: Option<usize>,
    /// With --fleet: the fleet description (default: the built-in config/worlds/fleet_floor.fleet.toml).
    #[arg(long)]
    pub fleet_file: Option<PathBuf>,
}

/// Runs `radarmap demo`.
pub fn run(args: &DemoArgs) -> Result<(), demo::DemoError> {
    if let Some(n) = args.fleet {
        return run_fleet(args, n);
    }
    let mut opts = DemoOptions::new(&args.world, &args.out);
    opts.seed = args.seed;
    opts.resolution_m = args.resolution_m;
    opts.max_duration = std::time::Duration::from_secs_f64(args.max_s.max(1.0));
    opts.record = !args.no_log;
    if !args.no_share {
        opts.share = Some(radarmap::share::ShareConfig {
            iceoryx2_config: None,
            root_path: args.iceoryx2_root.clone(),
            prefix: args.iceoryx2_prefix.clone(),
        });
    }
    if args.live {
        opts.live = Some(radarmap::config::LiveSection {
            enabled: true,
            bind: args.live_bind.clone(),
            port: args.live_port,
            ..Default::default()
        });
        eprintln!(
            "radarmap demo: live view on ws://{}:{} (Foxglove: Open connection; layout config/foxglove/radarmap_layout.json)",
            args.live_bind, args.live_port
        );
    }
    let default_linger = if args.live { 10.0 } else { 0.5 };
    opts.linger_after_plan =
        std::time::Duration::from_secs_f64(args.linger_s.unwrap_or(default_linger).max(0.0));
    eprintln!(
        "radarmap demo: simulating {} on pseudo-terminals (real time)...",
        args.world
    );
    let report = demo::run(&opts)?;
    println!("{}", demo::scores_markdown(&report));
    println!(
        "radar: {} frames mapped, {} rejected{}",
        report.radar_frames,
        report.radar_rejected,
        if report.rejected_by.is_empty() {
            String::new()
        } else {
            format!(" ({})", report.rejected_by)
        }
    );
    println!(
        "core CPU: {:.1} µs per radar frame, {:.1} µs per IMU sample; controller: {}",
        report.radar_step_us,
        report.imu_step_us,
        report.stop_reason.as_deref().unwrap_or("running")
    );
    println!(
        "wrote {}/: map_default.{{pgm,yaml,png}}, truth.*, trajectory.csv, scores.{{md,json}}",
        args.out.display()
    );
    Ok(())
}

fn run_fleet(args: &DemoArgs, n: usize) -> Result<(), demo::DemoError> {
    let opts = radarmap::fleet_demo::FleetDemoOptions {
        robots: n,
        fleet_file: args.fleet_file.clone(),
        out: args.out.clone(),
        seed: args.seed,
        resolution_m: args.resolution_m,
        max_duration: std::time::Duration::from_secs_f64(args.max_s.max(1.0)),
        live: args.live.then(|| {
            radarmap::foxglove_live::LiveConfig::from_section(&radarmap::config::LiveSection {
                enabled: true,
                bind: args.live_bind.clone(),
                port: args.live_port,
                ..Default::default()
            })
        }),
    };
    eprintln!(
        "radarmap demo --fleet {n}: {n} simulated robots and the base station on loopback (real time)..."
    );
    let report = radarmap::fleet_demo::run(&opts)?;
    println!("{}", radarmap::fleet_demo::report_markdown(&report));
    println!(
        "wrote {}/: merged.{{pgm,yaml,png}}, truth.*, <robot>/map.*, <robot>/station_map.bin (for align_replay), fleet_scores.{{md,json}}",
        args.out.display()
    );
    Ok(())
}
