//! End to end on pseudo-terminals: the real daemon against the simulated thesis hallway, the wheels driven by
//! the PID through the simulated servos. It must map the walls, finish its plan, write a log that replays into
//! the very same map, and stop cleanly on SIGTERM.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use radarmap::demo::{self, DemoOptions};

mod daemon_common;

/// F1 of the default preset on thesis_hallway below which the end-to-end run fails (see issue 11 for the
/// targets; this bar only guards the pipeline end to end).
const HALLWAY_F1_FLOOR: f64 = 0.25;

/// The simulated world runs in real time: one at a time, or two sims on a 2-core machine miss their deadlines.
static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn file_bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn daemon_maps_the_simulated_hallway_and_its_log_replays_to_the_same_map() {
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().expect("tempdir");
    let mut opts = DemoOptions::new("thesis_hallway", out.path());
    opts.max_duration = Duration::from_secs(150);
    let report = demo::run(&opts).expect("demo runs");
    assert_eq!(report.stop_reason.as_deref(), Some("plan complete"), "{report:?}");
    assert!(report.radar_frames > 300, "{report:?}");
    let default = &report.results[0];
    assert_eq!(default.preset, "default");
    assert!(
        default.scores.f1 >= HALLWAY_F1_FLOOR,
        "default F1 {} below {HALLWAY_F1_FLOOR}",
        default.scores.f1
    );
    let thesis = report
        .results
        .get(1)
        .expect("the thesis preset re-mapped the recorded run");
    eprintln!(
        "default F1 {:.3}, thesis F1 {:.3}",
        default.scores.f1, thesis.scores.f1
    );

    // The recorded log replays, with the recorded config, into the live map, byte for byte.
    let log = out.path().join("log");
    let paths = vec![log.clone()];
    let (cfg, _) = radarmap::record::replay_config(&paths, None, None).expect("recorded config");
    let (map, stats) = radarmap::record::replay_to_map(&paths, &cfg).expect("replay");
    assert!(stats.read.damage.is_empty(), "{:?}", stats.read.damage);
    let replayed = out.path().join("replayed");
    demo::write_map(&map, &replayed).expect("write");
    assert_eq!(
        file_bytes(&replayed.with_extension("pgm")),
        file_bytes(&out.path().join("map_default.pgm")),
        "live and replayed maps differ"
    );
    let segments: Vec<_> = std::fs::read_dir(&log)
        .expect("log dir")
        .filter_map(Result::ok)
        .collect();
    assert!(
        segments
            .iter()
            .all(|e| !e.path().to_string_lossy().ends_with(".part")),
        "a segment was not finished"
    );
}

#[test]
fn sigterm_stops_the_daemon_with_exit_0_and_a_finished_log() {
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().expect("tempdir");
    let mut child = Command::new(radarmap_tests::radarmap_bin())
        .args(["demo", "--world", "thesis_hallway", "--out"])
        .arg(out.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn radarmap demo");
    // Let it come up and map for a while.
    std::thread::sleep(Duration::from_secs(8));
    let (status, _) = daemon_common::signal_and_wait(
        &mut child,
        nix::sys::signal::Signal::SIGTERM,
        Duration::from_secs(20),
    );
    let stderr = child
        .wait_with_output()
        .map(|o| String::from_utf8_lossy(&o.stderr).into_owned())
        .unwrap_or_default();
    assert!(status.success(), "exit {status:?}: {stderr}");
    assert!(stderr.contains("stopping: SIGTERM"), "{stderr}");
    let log = out.path().join("log");
    let names: Vec<String> = std::fs::read_dir(&log)
        .expect("log dir")
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().any(|n| n.ends_with(".mcap")), "{names:?}");
    assert!(!names.iter().any(|n| n.ends_with(".part")), "{names:?}");
}
