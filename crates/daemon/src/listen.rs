//! `radarmap listen`: a client of the shared-memory services, and the example of one.
//!
//! It subscribes to `radarmap/map` (and `radarmap/pose` with `--pose`), prints what it receives (map size,
//! rate, latency from the stamp, a checksum of the cells) and writes the latest map as PGM + YAML + PNG.
//!
//! With no option it uses iceoryx2's built-in defaults, as `radarmap run` and `radarmap demo` do when their
//! config does not override them ([`share::ShareConfig`]); `--config` reads the `[share]` section of the
//! daemon's config file, so whatever the daemon overrides, `listen` overrides the same way.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use radarmap::clock::monotonic_ns;
use radarmap::share::{self, ShareConfig, ShareError};

/// Arguments of `radarmap listen`.
#[derive(Debug, clap::Args)]
pub struct ListenArgs {
    /// Write the latest map here (PGM; the YAML and PNG go beside it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Exit after the first map.
    #[arg(long)]
    pub once: bool,
    /// Also print the poses.
    #[arg(long)]
    pub pose: bool,
    /// Give up after this many seconds without a map (0 = wait forever).
    #[arg(long, default_value_t = 0.0)]
    pub timeout_s: f64,
    /// The daemon's config file: its `[share]` section (iceoryx2 config file, root path, prefix) is used.
    /// Without it, iceoryx2's built-in defaults, as the daemon's.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// An iceoryx2 config file (overrides the `[share]` section's; default: iceoryx2's built-in defaults).
    #[arg(long)]
    pub iceoryx2_config: Option<PathBuf>,
    /// Override iceoryx2's root path (must match the daemon's).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// Override iceoryx2's shared-memory file prefix (must match the daemon's).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
}

/// Errors of `radarmap listen`.
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error(transparent)]
    Share(#[from] ShareError),
    #[error(transparent)]
    Config(#[from] radarmap::config::ConfigError),
    #[error("no map received within {0:.1} s")]
    Timeout(f64),
    #[error("cannot write the map to {path}: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// Runs `radarmap listen`.
pub fn run(args: &ListenArgs) -> Result<(), ListenError> {
    let mut cfg = match &args.config {
        Some(file) => radarmap::config::load(file, None)?.config.share.share_config(),
        None => ShareConfig::default(),
    };
    if let Some(f) = &args.iceoryx2_config {
        cfg.iceoryx2_config = Some(f.clone());
    }
    if let Some(r) = &args.iceoryx2_root {
        cfg.root_path = Some(r.clone());
    }
    if let Some(p) = &args.iceoryx2_prefix {
        cfg.prefix = Some(p.clone());
    }
    let (root, prefix) = share::effective_paths(&cfg)?;
    eprintln!("radarmap listen: iceoryx2 root {root}, prefix {prefix}");
    let sub = share::Subscriber::new(&format!("radarmap-listen-{}", std::process::id()), &cfg)?;
    let started = Instant::now();
    let mut last_map_at = Instant::now();
    let mut maps = 0u64;
    let mut last_seq = 0u64;
    loop {
        // The history sample arrives without an event: look before waiting.
        if let Some(map) = sub.latest_map()? {
            let latency_ms = monotonic_ns().saturating_sub(map.header.stamp_ns) as f64 / 1e6;
            maps += 1;
            let missed = if last_seq > 0 {
                map.header.seq.saturating_sub(last_seq + 1)
            } else {
                0
            };
            last_seq = map.header.seq;
            let rate_hz = maps as f64 / started.elapsed().as_secs_f64().max(1e-9);
            println!(
                "map seq {} {}x{} cells at {:.3} m, origin ({:.2}, {:.2}) in {}, stamp_ns {}, cells_fnv1a {:016x}, \
                 latency {:.2} ms, {:.2} maps/s{}",
                map.header.seq,
                map.header.width,
                map.header.height,
                map.header.resolution_m,
                map.header.origin_x_m,
                map.header.origin_y_m,
                share::frame_name(&map.header.frame_id),
                map.header.stamp_ns,
                share::cells_fnv1a(&map.cells),
                latency_ms,
                rate_hz,
                if missed > 0 {
                    format!(", {missed} skipped")
                } else {
                    String::new()
                }
            );
            if let Some(out) = &args.out {
                write_map(out, &map)?;
            }
            last_map_at = Instant::now();
            if args.once {
                return Ok(());
            }
        }
        if args.pose
            && let Some(p) = sub.latest_pose()?
        {
            println!(
                "pose seq {} x {:.3} m y {:.3} m yaw {:.3} rad, latency {:.2} ms",
                p.seq,
                p.x_m,
                p.y_m,
                p.yaw_rad,
                monotonic_ns().saturating_sub(p.stamp_ns) as f64 / 1e6
            );
        }
        if args.timeout_s > 0.0 && last_map_at.elapsed().as_secs_f64() > args.timeout_s {
            return Err(ListenError::Timeout(args.timeout_s));
        }
        sub.wait_map_event(Duration::from_millis(if args.pose { 20 } else { 100 }))?;
    }
}

/// Writes a received map as PGM + YAML (map_saver) + PNG, exactly as `radarmap replay` writes a map.
fn write_map(out: &std::path::Path, map: &share::ReceivedMap) -> Result<(), ListenError> {
    let array = share::to_occupancy_array(map);
    radarmap::record::write_map_files(&array, out)
        .map(|_| ())
        .map_err(|e| ListenError::Write {
            path: out.to_path_buf(),
            reason: e.to_string(),
        })
}
