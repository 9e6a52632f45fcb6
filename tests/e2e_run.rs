//! End to end on pseudo-terminals with the real daemon command, `radarmap run` (not the demo): a config
//! file, the simulated world's ports on the command line, the wheels driven by the heading PID through the
//! simulated output into the simulated robot (`--drive sim --sim-drive-socket`), a short run, and the saved
//! map scored against the truth of the path the robot really drove. And `radarmap score`.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use radarmap::config::Preset;
use radarmap::demo::demo_config;
use radarmap::live::sim_link;
use sim::pty::{SimOptions, SimWorld};
use sim::score::ScoreOptions;
use sim::world::World;

mod daemon_common;

/// The simulated world runs in real time: one at a time.
static REAL_TIME: Mutex<()> = Mutex::new(());

/// Seconds of each run: the plan's first straight (the hallway) or most of it (the L's first leg).
const RUN_S: f64 = 40.0;

/// F1 bars, under what the runs reached (thesis_hallway 0.593, l_corridor 0.427, one 40 s run each on a
/// loaded 2-core machine, 5 cm cells, tolerance 1 cell; see NOTES.md), with room for run-to-run variation
/// of the real-time simulation.
const HALLWAY_F1_BAR: f64 = 0.50;
const L_CORRIDOR_F1_BAR: f64 = 0.35;

/// Extra arguments and environment of a run, and what to wrap it in.
#[derive(Default)]
struct RunExtras {
    /// Publish over shared memory (with a private iceoryx2 root and prefix).
    share: bool,
    /// Run the daemon under this program (e.g. `/usr/bin/time -v`).
    wrapper: Vec<String>,
    duration_s: Option<f64>,
    /// What `radar.calibration_file` holds before the run (none: no file).
    calibration_before: Option<String>,
}

struct RunResult {
    scores: sim::score::Scores,
    drove_m: f64,
    stderr: String,
    /// What `radar.calibration_file` holds after the run.
    calibration_after: Option<String>,
}

impl RunResult {
    /// The frames behind the calibration the run saved (it must have saved one that reads back).
    fn saved_frames(&self) -> u64 {
        let after = self.calibration_after.as_deref().expect("the calibration file");
        radarmap::calibration::from_toml(after, &ekf::AzimuthCalibrationConfig::default())
            .expect(after)
            .frames_used
    }
}

fn run_world_with(name: &str, extras: &RunExtras) -> RunResult {
    let dir = tempfile::tempdir().expect("tempdir");
    let world = World::builtin(name).expect("world");
    let h = SimWorld::start(
        world.clone(),
        SimOptions {
            link_dir: Some(dir.path().join("dev")),
            firmware: awr1843::emulator::Firmware::SDK_3_5,
            ..SimOptions::default()
        },
    )
    .expect("sim");
    // The config file: the world's robot and plan; the ports come from the command line.
    let mut cfg = demo_config(&world, Preset::Default, 0.05);
    cfg.share.enabled = extras.share;
    if extras.share {
        cfg.share.root_path = Some(dir.path().join("iox2"));
        cfg.share.prefix = Some(format!("rme{}_", std::process::id()));
    }
    let calibration_file = dir.path().join("radar_angle.toml");
    cfg.radar.calibration_file = Some(calibration_file.clone());
    if let Some(text) = &extras.calibration_before {
        std::fs::write(&calibration_file, text).expect("calibration file");
    }
    let config = daemon_common::write_config(&cfg, dir.path());
    let socket = dir.path().join("drive.sock");
    let stop = Arc::new(AtomicBool::new(false));
    let server = sim_link::serve(&socket, h.drive_sink(), stop.clone()).expect("drive socket");
    let stem = dir.path().join("map");
    let t0 = Instant::now();
    let duration_s = extras.duration_s.unwrap_or(RUN_S);
    let mut cmd = match extras.wrapper.split_first() {
        Some((w, rest)) => {
            let mut c = Command::new(w);
            c.args(rest).arg(radarmap_tests::radarmap_bin());
            c
        }
        None => Command::new(radarmap_tests::radarmap_bin()),
    };
    let out = cmd
        .arg("run")
        .arg("--config")
        .arg(&config)
        .arg("--radar-cli")
        .arg(&h.radar_cli_path)
        .arg("--radar-data")
        .arg(&h.radar_data_path)
        .arg("--imu")
        .arg(&h.imu_path)
        .args(["--drive", "sim", "--sim-drive-socket"])
        .arg(&socket)
        .arg("--log-dir")
        .arg(dir.path().join("log"))
        .args(["--duration-s", &duration_s.to_string(), "--save-map"])
        .arg(&stem)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .expect("radarmap run");
    let took = t0.elapsed();
    stop.store(true, Ordering::SeqCst);
    let _ = server.join();
    let truth = h.truth();
    h.stop();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{name}: exit {:?}: {stderr}", out.status);
    assert!(stderr.contains("stopping: time limit"), "{stderr}");
    let drove_m = sim::score::path_length(&truth);
    let scores = sim::score::score_map_files(
        &stem.with_extension("yaml"),
        &world,
        Some(&truth),
        &ScoreOptions::default(),
    )
    .expect("score");
    eprintln!(
        "{name}: {took:?}, drove {drove_m:.2} m; F1 {:.3} precision {:.3} recall {:.3} ghost {:.3} free-on-wall {:.3} \
         ({} occupied cells, {} observable wall cells)",
        scores.f1,
        scores.precision,
        scores.recall,
        scores.ghost_ratio,
        scores.free_on_wall_ratio,
        scores.occupied_cells,
        scores.observable_wall_cells
    );
    RunResult {
        scores,
        drove_m,
        stderr,
        calibration_after: std::fs::read_to_string(&calibration_file).ok(),
    }
}

#[test]
fn radarmap_run_maps_the_thesis_hallway() {
    let _rt = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // A run before this one saved the board's angle calibration (a shift of 0.002, 777 frames).
    let saved = radarmap_tests::saved_calibration(0.002, 0.002, 777);
    let r = run_world_with(
        "thesis_hallway",
        &RunExtras {
            calibration_before: Some(radarmap::calibration::to_toml(&saved)),
            ..RunExtras::default()
        },
    );
    assert!(
        r.stderr.contains("angle calibration: starting from") && r.stderr.contains("777 frames"),
        "{}",
        r.stderr
    );
    // The run went on from it and saved what it added.
    assert!(r.saved_frames() > 777, "{:?}", r.calibration_after);
    assert!(r.stderr.contains("angle calibration saved to"), "{}", r.stderr);
    // The PID drove the robot: at ~0.13 m/s for most of the run.
    assert!(r.drove_m > 2.0, "drove {:.2} m: {}", r.drove_m, r.stderr);
    assert!(
        r.scores.f1 >= HALLWAY_F1_BAR,
        "F1 {:.3} < {HALLWAY_F1_BAR}",
        r.scores.f1
    );
}

#[test]
fn radarmap_run_maps_the_l_corridor() {
    let _rt = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // A calibration file that is not one (a half-written file from another program): said, not fatal, and
    // replaced by the run's own.
    let r = run_world_with(
        "l_corridor",
        &RunExtras {
            calibration_before: Some("degree = [\n".into()),
            ..RunExtras::default()
        },
    );
    assert!(
        r.stderr.contains("not a saved angle calibration") && r.stderr.contains("starts from nothing"),
        "{}",
        r.stderr
    );
    assert!(r.saved_frames() > 0, "{:?}", r.calibration_after);
    assert!(r.drove_m > 2.0, "drove {:.2} m: {}", r.drove_m, r.stderr);
    assert!(
        r.scores.f1 >= L_CORRIDOR_F1_BAR,
        "F1 {:.3} < {L_CORRIDOR_F1_BAR}",
        r.scores.f1
    );
}

fn score_cmd(yaml: &Path, world: &str) -> serde_json::Value {
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("score")
        .arg(yaml)
        .args(["--world", world, "--json"])
        .output()
        .expect("radarmap score");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn radarmap_score_rates_the_true_map_perfect_and_an_empty_one_zero() {
    let dir = tempfile::tempdir().expect("tempdir");
    let world = World::builtin("thesis_box").expect("world");
    let planned = sim::score::planned_trajectory(&world);
    let truth = sim::score::truth_array(&world, &planned, 0.05, &ScoreOptions::default().visibility);
    let stem = dir.path().join("truth");
    radarmap::demo::write_map(&truth, &stem).expect("write");
    let v = score_cmd(&stem.with_extension("yaml"), "thesis_box");
    let f1 = v["scores"]["f1"].as_f64().expect("f1");
    assert!(f1 > 0.99, "{v}");
    assert_eq!(v["world"], "thesis_box");
    assert_eq!(v["trajectory"], "planned");

    // All free: nothing occupied, nothing recalled, every wall called free.
    let mut empty = truth.clone();
    empty.data.iter_mut().for_each(|c| *c = 0);
    let stem = dir.path().join("empty");
    radarmap::demo::write_map(&empty, &stem).expect("write");
    let v = score_cmd(&stem.with_extension("yaml"), "thesis_box");
    assert_eq!(v["scores"]["f1"].as_f64(), Some(0.0), "{v}");
    assert_eq!(v["scores"]["recall"].as_f64(), Some(0.0), "{v}");
    assert!(
        v["scores"]["free_on_wall_ratio"].as_f64().expect("ratio") > 0.99,
        "{v}"
    );

    // The table form, and a useful error for a missing map.
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("score")
        .arg(dir.path().join("truth.yaml"))
        .args(["--world", "thesis_box"])
        .output()
        .expect("radarmap score");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("| F1 |"), "{text}");
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("score")
        .arg(dir.path().join("missing.yaml"))
        .args(["--world", "thesis_box"])
        .output()
        .expect("radarmap score");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("missing.yaml"), "{err}");
}

/// Counts the pixels of each colour of an RGB PNG.
fn colour_counts(path: &Path) -> std::collections::HashMap<[u8; 3], usize> {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).expect("open png"),
    ));
    let mut reader = decoder.read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("png frame");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let mut counts = std::collections::HashMap::new();
    for px in buf[..info.buffer_size()].chunks_exact(3) {
        *counts.entry([px[0], px[1], px[2]]).or_insert(0) += 1;
    }
    counts
}

#[test]
fn radarmap_score_draws_what_it_counted() {
    const MATCHED: [u8; 3] = [0, 0, 0];
    const MISSED: [u8; 3] = [30, 80, 255];
    const CALLED_FREE: [u8; 3] = [255, 140, 0];
    const UNMATCHED: [u8; 3] = [230, 30, 30];
    let dir = tempfile::tempdir().expect("tempdir");
    let world = World::builtin("thesis_box").expect("world");
    let planned = sim::score::planned_trajectory(&world);
    let truth = sim::score::truth_array(&world, &planned, 0.05, &ScoreOptions::default().visibility);
    let picture = |map: &ogm::OccupancyArray, name: &str| {
        let stem = dir.path().join(name);
        radarmap::demo::write_map(map, &stem).expect("write");
        let png = dir.path().join(format!("{name}.score.png"));
        let out = Command::new(radarmap_tests::radarmap_bin())
            .arg("score")
            .arg(stem.with_extension("yaml"))
            .args(["--world", "thesis_box", "--json", "--picture"])
            .arg(&png)
            .output()
            .expect("radarmap score");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        (v, colour_counts(&png))
    };
    // The true map: every wall matched, nothing missed.
    let (v, c) = picture(&truth, "truth");
    assert!(v["scores"]["f1"].as_f64().expect("f1") > 0.99, "{v}");
    assert!(c.get(&MATCHED).copied().unwrap_or(0) > 100, "{c:?}");
    assert_eq!(c.get(&MISSED), None, "{c:?}");
    assert_eq!(c.get(&UNMATCHED), None, "{c:?}");
    // All free: every observable wall is drawn as called free, none as matched.
    let mut empty = truth.clone();
    empty.data.iter_mut().for_each(|v| *v = 0);
    let (_, c) = picture(&empty, "empty");
    assert_eq!(c.get(&MATCHED), None, "{c:?}");
    assert!(c.get(&CALLED_FREE).copied().unwrap_or(0) > 100, "{c:?}");
    // The true map moved by 20 cm: its walls are unmatched occupied cells, and the true ones missed.
    let mut moved = truth.clone();
    moved.origin_x_m += 0.2;
    moved.data.iter_mut().for_each(|v| {
        if *v == 0 {
            *v = -1
        }
    });
    let (_, c) = picture(&moved, "moved");
    assert!(c.get(&UNMATCHED).copied().unwrap_or(0) > 100, "{c:?}");
    assert!(c.get(&MISSED).copied().unwrap_or(0) > 100, "{c:?}");
}

/// Measurements, not a check (`cargo test -p radarmap --test e2e_run -- --ignored --nocapture`): a 60 s
/// `radarmap run` on thesis_hallway with shared memory on, under `/usr/bin/time -v`. Prints the daemon's
/// `measurements` line (CPU per radar frame and IMU sample, frame-to-published-map latency), its peak RSS
/// and the load average.
#[test]
#[ignore]
fn measure_radarmap_run_on_the_sim() {
    let _rt = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let load = || std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    eprintln!("load before: {}", load());
    let r = run_world_with(
        "thesis_hallway",
        &RunExtras {
            share: true,
            wrapper: vec!["/usr/bin/time".into(), "-v".into()],
            duration_s: Some(60.0),
            ..RunExtras::default()
        },
    );
    for line in r.stderr.lines() {
        if line.contains("measurements")
            || line.contains("Maximum resident")
            || line.contains("User time")
            || line.contains("System time")
            || line.contains("radarmap stopped")
        {
            eprintln!("{}", line.trim());
        }
    }
    eprintln!("load after: {}", load());
}
