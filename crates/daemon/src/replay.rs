//! `radarmap replay`: re-map recorded logs with the same core as the live daemon. The work is in
//! [`radarmap::record::replay`]; this adds the arguments, the progress line and the summary.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use radarmap::record::{self, ReplayError as LibError};

/// Arguments of `radarmap replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// MCAP segments, or directories of them.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Output map (PGM); the YAML and PNG are written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Config file (default: the config recorded in the log).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Preset, overriding the config's.
    #[arg(long, value_enum)]
    pub preset: Option<radarmap::config::Preset>,
    /// Write the last recorded grid instead of re-mapping.
    #[arg(long)]
    pub from_snapshots: bool,
}

/// Errors of `radarmap replay`.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("replay: {0}")]
    Lib(#[from] LibError),
}

fn print_damage(stats: &record::ReadStats) {
    for d in &stats.damage {
        eprintln!("radarmap replay: {d}");
    }
}

/// Runs `radarmap replay`.
pub fn run(args: &ReplayArgs) -> Result<(), ReplayError> {
    let started = Instant::now();
    if args.from_snapshots {
        let (stamp_ns, map) = record::last_recorded_grid(&args.logs)
            .map_err(LibError::from)?
            .ok_or(LibError::NoSnapshot)?;
        let files = record::write_map_files(&map, &args.out)?;
        println!(
            "replay: wrote the grid recorded at {:.3} s ({} x {} cells at {} m) to {}",
            stamp_ns as f64 * 1e-9,
            map.width,
            map.height,
            map.resolution_m,
            files
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(());
    }
    let (config, source) = record::replay_config(&args.logs, args.config.as_deref(), args.preset)?;
    let tty = std::io::stderr().is_terminal();
    let mut last_print = Instant::now();
    let core_config = record::replay_core_config(&args.logs, &config)?;
    let started_from = match &core_config.azimuth_start {
        Some(st) => format!(
            "the angle calibration the run started from, as the log recorded it ({:+.2}° at the boresight, {} \
             frames)",
            st.correction_at_boresight_deg(),
            st.frames_used
        ),
        None => "no saved angle calibration (the run started from nothing)".into(),
    };
    let (core, stats) = record::replay_core(&args.logs, core_config, |p| {
        if tty && last_print.elapsed() >= Duration::from_millis(200) {
            last_print = Instant::now();
            let pct = if p.bytes_total > 0 {
                100.0 * p.bytes_done as f64 / p.bytes_total as f64
            } else {
                100.0
            };
            eprint!(
                "\rreplay: {pct:5.1}%  {} radar frames, {} IMU samples",
                p.radar_packets, p.imu_samples
            );
            let _ = std::io::stderr().flush();
        }
    })?;
    if tty {
        eprint!("\r\x1b[2K");
    }
    print_damage(&stats.read);
    if stats.read.runs > 1 {
        eprintln!(
            "radarmap replay: the logs hold {} recorder runs; they were chained in time order",
            stats.read.runs
        );
    }
    let map = core.map_array();
    let files = record::write_map_files(&map, &args.out)?;
    let c = &stats.core;
    if c.radar_rejected > 0 {
        eprintln!(
            "radarmap replay: {} of {} radar frames rejected ({})",
            c.radar_rejected,
            c.radar_frames + c.radar_rejected,
            c.rejected_by.summary()
        );
    }
    if map.width == 0 || map.height == 0 {
        eprintln!(
            "radarmap replay: no frame was mapped: the map is empty (written as one unknown cell){}",
            match core.reject_warnings().first() {
                Some(w) => format!("; {w}"),
                None => String::new(),
            }
        );
    }
    println!(
        "replay: {} segments, {} radar frames ({} rejected, {} without velocity), {} IMU samples, \
         {} detections mapped ({} seen in one frame only, {} movers that cleared nothing, {} called moving by a wrong fit); config: {} (preset {}); map {} x {} cells at {} m; {} bytes skipped; \
         {:.2} s; wrote {}",
        stats.read.segments,
        c.radar_frames,
        c.radar_rejected,
        c.ego_refused,
        c.imu_samples,
        c.detections_mapped,
        c.detections_unconfirmed,
        c.movers_unconfirmed,
        c.movers_static_to_filter,
        source,
        config.preset,
        map.width,
        map.height,
        map.resolution_m,
        stats.read.bytes_skipped(),
        started.elapsed().as_secs_f64(),
        files
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("replay: started from {started_from}");
    println!("replay: {}", core.boresight_summary());
    println!("replay: {}", core.wall_heading_summary());
    for w in core.summary_warnings() {
        eprintln!("radarmap replay: WARN {w}");
    }
    Ok(())
}
