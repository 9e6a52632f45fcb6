//! A recorder killed with SIGKILL: the `.part` it leaves is readable up to the damage, replays, is recovered
//! into a valid file at the next start, and loses at most about the last second (the flush interval).
//!
//! The recorder child is this test binary re-executed in "child mode" (`RADARMAP_REC_CHILD_DIR`), fed in
//! real time through `spawn_recorder`, as the daemon does.

mod record_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use radarmap::core::{Core, CoreInput};
use radarmap::record::{self, RecordEvent};
use record_common::*;

const SEED: u64 = 21;

/// Child mode: record synthetic raw inputs in real time until killed, writing the last seq handed to the
/// recorder into `progress`.
#[test]
fn child_recorder() {
    let Some(dir) = std::env::var_os("RADARMAP_REC_CHILD_DIR").map(PathBuf::from) else {
        return;
    };
    let progress = dir.join("progress");
    let log_dir = dir.join("logs");
    let cfg = recorder_config(&log_dir, CONFIG_TOML);
    let (tx, rx) = crossbeam_channel::bounded(1024);
    let _handle = record::spawn_recorder(cfg, rx).unwrap();
    let inputs = synthetic_inputs(60.0, SEED);
    let start = Instant::now();
    for (seq, input) in inputs {
        let due = Duration::from_nanos(input.stamp_ns() - T0_NS);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        let ev = match input {
            CoreInput::Radar { stamp_ns, packet } => RecordEvent::RadarRaw {
                seq,
                stamp_ns,
                packet,
            },
            CoreInput::Imu(sample) => RecordEvent::ImuRaw { seq, sample },
        };
        tx.send(ev).unwrap();
        // Write then rename, so that a kill between the truncate and the write of a plain
        // `fs::write` never leaves the parent an empty progress file.
        let staged = dir.join("progress.tmp");
        std::fs::write(&staged, seq.to_string()).unwrap();
        std::fs::rename(&staged, &progress).unwrap();
    }
    std::thread::sleep(Duration::from_secs(60));
}

fn only_part(dir: &Path) -> PathBuf {
    let parts: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".mcap.part"))
        .collect();
    assert_eq!(parts.len(), 1, "{parts:?}");
    parts[0].clone()
}

#[test]
fn sigkill_leaves_a_readable_part_that_is_recovered_and_loses_at_most_a_second() {
    let tmp = tempfile::tempdir().unwrap();
    let progress = tmp.path().join("progress");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_recorder", "--nocapture", "--test-threads=1"])
        .env("RADARMAP_REC_CHILD_DIR", tmp.path())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // About 3.5 s of data (115 inputs per second), then SIGKILL.
    let deadline = Instant::now() + Duration::from_secs(60);
    let last_sent = loop {
        let seq: u64 = std::fs::read_to_string(&progress)
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0);
        if seq >= 400 {
            break seq;
        }
        assert!(Instant::now() < deadline, "the child recorder did not get going");
        std::thread::sleep(Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    let last_sent = last_sent.max(
        std::fs::read_to_string(&progress)
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0),
    );
    let log_dir = tmp.path().join("logs");
    let part = only_part(&log_dir);

    // The crashed file reads up to the damage, and says so.
    let mut inputs = record::read_inputs(std::slice::from_ref(&part)).unwrap();
    let got: Vec<(u64, CoreInput)> = inputs.by_ref().map(Result::unwrap).collect();
    let stats = inputs.stats().clone();
    assert!(!stats.damage.is_empty(), "a killed file has no footer: {stats:?}");
    let last_got = got.last().map(|(s, _)| *s).unwrap_or(0);
    eprintln!(
        "sent up to seq {last_sent}, read back up to {last_got}; {:?}",
        stats.damage
    );
    // 1 s flush interval at 115 inputs/s, plus scheduling slack.
    assert!(
        last_got + 170 >= last_sent,
        "lost too much: recovered up to seq {last_got}, sent {last_sent}"
    );
    let expected = synthetic_inputs(60.0, SEED);
    assert_eq!(got.len() as u64, last_got + 1, "a gap-free prefix");
    for ((sa, a), (sb, b)) in got.iter().zip(&expected) {
        assert_eq!((sa, format!("{a:?}")), (sb, format!("{b:?}")));
    }

    // The independent reader agrees on the crashed file (streaming, no summary).
    if let Some(report) = python_check(&["--stream".to_string(), part.display().to_string()]) {
        let n_imu = report["totals"]["/imu/raw"].as_u64().unwrap_or(0);
        let n_radar = report["totals"]["/radar/raw"].as_u64().unwrap_or(0);
        assert_eq!(n_imu, stats.imu_samples);
        assert_eq!(n_radar, stats.radar_packets);
    }

    // Replaying the crashed file is stepping the core with what it holds.
    let cfg = radarmap::config::parse(Path::new("t.toml"), CONFIG_TOML, None).unwrap();
    let (map, _) = record::replay_to_map(std::slice::from_ref(&part), &cfg).unwrap();
    let mut core = Core::new(cfg.core_config()).unwrap();
    for (_, i) in &got {
        core.step(i);
    }
    assert_eq!(map, core.map_array());

    // Next start: the leftover becomes a valid .mcap with the same messages.
    let reports = record::recover_leftovers(&log_dir).unwrap();
    assert_eq!(reports.len(), 1);
    let r = &reports[0];
    let to = r.to.clone().unwrap();
    assert!(!part.exists() && to.exists() && to.extension().is_some_and(|e| e == "mcap"));
    assert!(r.to_string().starts_with("Recovered "), "{r}");
    assert_eq!(r.by_topic.get("/imu/raw").copied(), Some(stats.imu_samples));
    assert_eq!(r.by_topic.get("/radar/raw").copied(), Some(stats.radar_packets));
    assert_eq!(r.by_topic.get("/radarmap/config").copied(), Some(1));
    let again: Vec<(u64, CoreInput)> = record::read_inputs(std::slice::from_ref(&to))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(again, got);
    let mut check = record::read_inputs(std::slice::from_ref(&to)).unwrap();
    check.by_ref().for_each(drop);
    assert!(check.stats().damage.is_empty(), "{:?}", check.stats().damage);
    if let Some(report) = python_check(&[to.display().to_string()]) {
        let f = &report["files"][to.display().to_string()];
        assert_eq!(f["summary_counts"]["/imu/raw"].as_u64(), Some(stats.imu_samples));
        assert_eq!(f["metadata"], serde_json::json!(["radarmap"]));
    }
    // Nothing left to recover.
    assert!(record::recover_leftovers(&log_dir).unwrap().is_empty());
}

#[test]
fn a_log_cut_anywhere_reads_a_prefix_and_reports_the_cut() {
    let inputs = synthetic_inputs(4.0, 2);
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = recorder_config(dir.path(), CONFIG_TOML);
    cfg.chunk_size_bytes = 16 * 1024;
    let mut rec = record::Recorder::create_at(&cfg, T0_NS).unwrap();
    for (seq, input) in &inputs {
        let ev = match input {
            CoreInput::Radar { stamp_ns, packet } => RecordEvent::RadarRaw {
                seq: *seq,
                stamp_ns: *stamp_ns,
                packet: packet.clone(),
            },
            CoreInput::Imu(sample) => RecordEvent::ImuRaw {
                seq: *seq,
                sample: *sample,
            },
        };
        rec.record(&ev).unwrap();
    }
    let summary = rec.finish().unwrap();
    let bytes = std::fs::read(&summary.segments[0].path).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut previous = 0;
    for cut in (0..bytes.len()).step_by(1499).chain([bytes.len() - 1]) {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let opened = record::read_inputs(std::slice::from_ref(&cut_path));
        let Ok(mut it) = opened else {
            // Only a file too short to hold the magic is refused outright.
            assert!(cut < 8, "cut at {cut}: {:?}", opened.err());
            continue;
        };
        let got: Vec<(u64, CoreInput)> = it.by_ref().map(Result::unwrap).collect();
        assert!(
            got.len() >= previous || cut == bytes.len() - 1,
            "cut at {cut}: fewer inputs than a shorter cut"
        );
        previous = got.len();
        for ((sa, a), (sb, b)) in got.iter().zip(&inputs) {
            assert_eq!((sa, a), (sb, b), "cut at {cut}");
        }
        if cut < bytes.len() - 1 && got.len() < inputs.len() {
            let d = &it.stats().damage;
            assert!(!d.is_empty(), "cut at {cut}: no damage reported");
            assert!(
                d.iter().all(|d| d.offset + d.bytes_skipped <= cut as u64),
                "{d:?}"
            );
        }
    }
    // The last cut only loses the footer's tail: every input is there.
    assert_eq!(previous, inputs.len());
}

#[test]
fn garbage_in_a_chunk_skips_the_chunk_and_reads_on() {
    let inputs = synthetic_inputs(3.0, 4);
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = recorder_config(dir.path(), CONFIG_TOML);
    cfg.chunk_size_bytes = 8 * 1024;
    let mut rec = record::Recorder::create_at(&cfg, T0_NS).unwrap();
    for (seq, input) in &inputs {
        if let CoreInput::Imu(sample) = input {
            rec.record(&RecordEvent::ImuRaw {
                seq: *seq,
                sample: *sample,
            })
            .unwrap();
        }
    }
    let summary = rec.finish().unwrap();
    let path = summary.segments[0].path.clone();
    let mut bytes = std::fs::read(&path).unwrap();
    // Overwrite the middle of the file (inside some chunk's compressed data) with noise.
    let mid = bytes.len() / 2;
    for (i, b) in bytes[mid..mid + 64].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(97) ^ 0x5A;
    }
    std::fs::write(&path, &bytes).unwrap();
    let mut it = record::read_inputs(std::slice::from_ref(&path)).unwrap();
    let got: Vec<(u64, CoreInput)> = it.by_ref().map(Result::unwrap).collect();
    let imu_total = inputs
        .iter()
        .filter(|(_, i)| matches!(i, CoreInput::Imu(_)))
        .count();
    assert!(got.len() < imu_total, "the damaged chunk's samples are gone");
    assert!(
        got.len() > imu_total / 2,
        "but the chunks after it are read: {} of {imu_total}",
        got.len()
    );
    assert!(!it.stats().damage.is_empty());
}
