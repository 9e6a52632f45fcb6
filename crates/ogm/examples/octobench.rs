//! octobench contract binary (`../shared/bench/octobench/README.md`):
//!
//! `cargo run --release -p ogm --example octobench -- LOG RES MAXRANGE PGM_OUT [--model octomap|radar]
//! [--threads N]`
//!
//! Reads a `gen_scans.py` log, inserts every scan (only the insertion loop is timed, as in the C++
//! harnesses), writes the PGM with octobench's header (so `cmp` against OctoMap's PGM works), and prints
//! one `RESULT {json}` line. `--model radar` feeds the same detections through the radar model (sensor
//! frame range / azimuth, a fixed 20 dB SNR since the workload has none, max range = MAXRANGE).
//! `--threads N` (octomap model; default 2): N >= 2 inserts all scans with
//! `OccupancyGrid::insert_scans_octomap` and a walker thread, 1 with `insert_scan_octomap` scan by scan
//! (the same map either way; the RESULT's impl is then `radarmap-serial`). `insert_cpu_s` is the CPU time
//! of the inserting thread only (with 2 threads the walker's is not in it).

use std::process::ExitCode;
use std::time::Instant;

use ogm::scanlog::ScanLog;
use ogm::{CellValues, GridConfig, OccupancyGrid, Pose2, RadarHit, RadarModelConfig, SensorModel};

/// CPU time this thread has run, from `/proc/thread-self/schedstat` (ns resolution; the machine may be
/// shared, so wall time alone over-states the cost). `None` where unavailable.
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut pos = Vec::new();
    let mut model = SensorModel::Octomap;
    let mut threads = 2usize;
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--threads" {
            threads = match args.get(i + 1).map(|t| t.parse::<usize>()) {
                Some(Ok(n)) if n >= 1 => n,
                other => return Err(format!("--threads: expected a count >= 1, got {other:?}")),
            };
            i += 2;
        } else if args[i] == "--model" {
            model = match args.get(i + 1).map(String::as_str) {
                Some("octomap") => SensorModel::Octomap,
                Some("radar") => SensorModel::Radar,
                other => return Err(format!("--model: expected octomap|radar, got {other:?}")),
            };
            i += 2;
        } else {
            pos.push(args[i].clone());
            i += 1;
        }
    }
    let [log_path, res, maxrange, pgm_out] = &pos[..] else {
        return Err("usage: octobench LOG RES MAXRANGE PGM_OUT [--model octomap|radar] [--threads N]".into());
    };
    let res: f64 = res.parse().map_err(|_| format!("RES: `{res}` is not a number"))?;
    let maxrange: f64 = maxrange
        .parse()
        .map_err(|_| format!("MAXRANGE: `{maxrange}` is not a number"))?;
    let text = std::fs::read_to_string(log_path).map_err(|e| format!("{log_path}: {e}"))?;
    let log = ScanLog::parse(&text).map_err(|e| format!("{log_path}: {e}"))?;
    drop(text);
    let mut grid = OccupancyGrid::new(GridConfig::with_resolution(res)).map_err(|e| e.to_string())?;
    let radar_cfg = RadarModelConfig {
        max_range_m: maxrange as f32,
        ..RadarModelConfig::default()
    };
    let hits: Vec<Vec<RadarHit>> = match model {
        SensorModel::Radar => log
            .scans
            .iter()
            .map(|s| {
                s.sensor_xy
                    .iter()
                    .map(|p| RadarHit {
                        range_m: p[0].hypot(p[1]) as f32,
                        azimuth_rad: p[1].atan2(p[0]) as f32,
                        snr_db: 20.0,
                    })
                    .collect()
            })
            .collect(),
        SensorModel::Octomap => Vec::new(),
    };
    let octo_scans = log.octomap_scans();

    let c0 = thread_cpu_s();
    let t0 = Instant::now();
    match model {
        SensorModel::Octomap if threads >= 2 => {
            grid.insert_scans_octomap(&octo_scans, Some(maxrange), threads);
        }
        SensorModel::Octomap => {
            for s in &octo_scans {
                grid.insert_scan_octomap(s.origin_xy, s.points_xy, Some(maxrange));
            }
        }
        SensorModel::Radar => {
            for (s, h) in log.scans.iter().zip(&hits) {
                let pose = Pose2 {
                    x_m: s.x_m,
                    y_m: s.y_m,
                    yaw_rad: s.yaw_rad,
                };
                grid.insert_radar_scan(pose, h, &radar_cfg);
            }
        }
    }
    let insert_s = t0.elapsed().as_secs_f64();
    let insert_cpu_s = match (c0, thread_cpu_s()) {
        (Some(a), Some(b)) => b - a,
        _ => -1.0,
    };

    let tp0 = Instant::now();
    // The laser model is compared with OctoMap's projection (100 / 0 / -1); the radar map is exported
    // with probabilities so map_saver's 65 / 25 thresholds show weak evidence as unknown.
    let values = match model {
        SensorModel::Octomap => CellValues::Trinary,
        SensorModel::Radar => CellValues::Probability,
    };
    let map = grid.to_occupancy_array(values);
    let pix = ogm::map_saver_pixels(&map, ogm::MapSaverFlavor::Ros1);
    let project_s = tp0.elapsed().as_secs_f64();
    let tw0 = Instant::now();
    let mut pgm = format!(
        "P5\n# CREATOR: octobench {:.3} m/pix origin {:.4} {:.4}\n{} {}\n255\n",
        res, map.origin_x_m, map.origin_y_m, map.width, map.height
    )
    .into_bytes();
    pgm.extend_from_slice(&pix);
    std::fs::write(pgm_out, &pgm).map_err(|e| format!("{pgm_out}: {e}"))?;
    let pgm_write_s = tw0.elapsed().as_secs_f64();

    let points = log.points();
    let scans = log.scans.len();
    let pix_occ = pix.iter().filter(|&&p| p == 0).count();
    let pix_free = pix.iter().filter(|&&p| p == 254).count();
    // `run_bench.py` groups results by impl: the serial path gets a name of its own.
    let impl_name = if threads >= 2 || model == SensorModel::Radar {
        "radarmap"
    } else {
        "radarmap-serial"
    };
    let model_name = match model {
        SensorModel::Octomap => "octomap",
        SensorModel::Radar => "radar",
    };
    println!(
        "RESULT {{\"impl\":\"{impl_name}\",\"model\":\"{model_name}\",\"log\":\"{log_path}\",\"res\":{res:.3},\"maxrange\":{maxrange:.2},\
\"scans\":{scans},\"points\":{points},\"insert_s\":{insert_s:.6},\"insert_cpu_s\":{insert_cpu_s:.6},\"threads\":{threads},\"points_per_s\":{:.1},\"scans_per_s\":{:.2},\
\"mem_bytes\":{},\"tiles\":{},\"known_cells\":{},\"occ_cells\":{},\"project_s\":{project_s:.6},\"pgm_write_s\":{pgm_write_s:.6},\
\"img_w\":{},\"img_h\":{},\"pix_occ\":{pix_occ},\"pix_free\":{pix_free},\"lo_sum\":{:.4}}}",
        points as f64 / insert_s,
        scans as f64 / insert_s,
        grid.memory_bytes(),
        grid.tile_count(),
        grid.known_cell_count(),
        grid.occupied_cell_count(),
        map.width,
        map.height,
        grid.logodds_sum(),
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("octobench: {e}");
            ExitCode::FAILURE
        }
    }
}
