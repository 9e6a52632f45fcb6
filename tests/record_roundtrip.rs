//! A log written by the recorder from a synthetic run: read back by the independent Python reader, replayed
//! into the live map bit for bit, deterministically, across rotated segments and a disk quota.

mod record_common;

use std::collections::BTreeMap;
use std::path::PathBuf;

use radarmap::config::Config;
use radarmap::core::CoreInput;
use radarmap::record::{self, RecordEvent, Recorder};
use record_common::*;

fn write_log(
    dir: &std::path::Path,
    events: &[RecordEvent],
    tweak: impl FnOnce(&mut record::RecorderConfig),
) -> record::Summary {
    let mut cfg = recorder_config(dir, CONFIG_TOML);
    tweak(&mut cfg);
    let mut rec = Recorder::create_at(&cfg, T0_NS).unwrap();
    for ev in events {
        rec.record(ev).unwrap();
        // Log time as the clock: flushes and rotation follow the synthetic run.
        match ev {
            RecordEvent::ImuRaw { sample, .. } => rec.tick(sample.stamp_ns).unwrap(),
            RecordEvent::RadarRaw { stamp_ns, .. } => rec.tick(*stamp_ns).unwrap(),
            _ => {}
        }
    }
    rec.finish().unwrap()
}

fn config() -> Config {
    radarmap::config::parse(std::path::Path::new("test.toml"), CONFIG_TOML, None).unwrap()
}

fn segment_paths(s: &record::Summary) -> Vec<PathBuf> {
    s.segments.iter().map(|g| g.path.clone()).collect()
}

#[test]
fn recorded_inputs_come_back_bit_for_bit_and_replay_rebuilds_the_live_map() {
    let inputs = synthetic_inputs(12.0, 7);
    let (events, live) = live_run(&inputs, config().core_config(), 1.0);
    let dir = tempfile::tempdir().unwrap();
    let summary = write_log(dir.path(), &events, |_| {});
    assert_eq!(summary.segments.len(), 1);
    assert!(
        summary.segments[0].path.extension().is_some_and(|e| e == "mcap"),
        "renamed from .part"
    );
    assert_eq!(summary.messages["/radar/raw"], 180);
    assert_eq!(summary.messages["/imu/raw"], 1200);

    // The inputs, in seq order, exactly.
    let got: Vec<(u64, CoreInput)> = record::read_inputs(&segment_paths(&summary))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(got.len(), inputs.len());
    for ((sa, a), (sb, b)) in got.iter().zip(&inputs) {
        assert_eq!(sa, sb);
        // Debug shows -0.0 and every digit: equal text = equal bits for these finite values.
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "seq {sa}");
    }

    // The recorded config is found and replay gives the live map, cell for cell.
    let rc = record::recorded_config(&segment_paths(&summary))
        .unwrap()
        .unwrap();
    assert_eq!(rc.config_toml, CONFIG_TOML);
    let (cfg, source) = record::replay_config(&segment_paths(&summary), None, None).unwrap();
    assert!(matches!(source, record::ConfigSource::Recorded(_)));
    let (map, stats) = record::replay_to_map(&segment_paths(&summary), &cfg).unwrap();
    let live_map = live.map_array();
    assert!(
        live.stats().detections_mapped > 1000,
        "the synthetic run maps walls: {:?}",
        live.stats()
    );
    assert_eq!(map, live_map);
    assert_eq!(stats.core, live.stats());
    assert!(stats.read.damage.is_empty(), "{:?}", stats.read.damage);

    // And the map files twice: identical bytes.
    let out = tempfile::tempdir().unwrap();
    let a = record::write_map_files(&map, &out.path().join("a.pgm")).unwrap();
    let (map2, _) = record::replay_to_map(&segment_paths(&summary), &cfg).unwrap();
    let b = record::write_map_files(&map2, &out.path().join("b.pgm")).unwrap();
    assert_eq!(std::fs::read(&a[0]).unwrap(), std::fs::read(&b[0]).unwrap());
    assert_eq!(std::fs::read(&a[2]).unwrap(), std::fs::read(&b[2]).unwrap());

    // --from-snapshots: the last grid event.
    let last_grid = events
        .iter()
        .rev()
        .find_map(|e| match e {
            RecordEvent::Grid { map, .. } => Some(map.clone()),
            _ => None,
        })
        .unwrap();
    let (_, snap) = record::last_recorded_grid(&segment_paths(&summary))
        .unwrap()
        .unwrap();
    assert_eq!(snap, last_grid);
}

#[test]
fn a_run_started_from_a_saved_angle_calibration_replays_from_the_same_one() {
    // The board's shift as a run before this one saved it (radar.calibration_file): 0.02 in sin(azimuth).
    let start = radarmap_tests::saved_calibration(0.02, 0.001, 5000);
    let inputs = synthetic_inputs(12.0, 7);
    let mut core_cfg = config().core_config();
    core_cfg.azimuth_start = Some(start.clone());
    let (events, live) = live_run(&inputs, core_cfg, 1.0);
    let (_, fresh) = live_run(&inputs, config().core_config(), 1.0);
    // The start turns every detection from the first frame: another map than a run from nothing.
    assert_ne!(live.map_array(), fresh.map_array());
    // It goes on from the saved shift (trusted to carried_min_sigma; this run's own frames see none).
    let (live_shift, fresh_shift) = (
        live.azimuth_calibration().offset(0.0),
        fresh.azimuth_calibration().offset(0.0),
    );
    assert!(
        live_shift < -0.01 && fresh_shift.abs() < 0.005,
        "{live_shift} from the saved, {fresh_shift} from nothing"
    );
    assert!(live.azimuth_calibration().state().frames_used >= 5000);

    let dir = tempfile::tempdir().unwrap();
    let summary = write_log(dir.path(), &events, |c| {
        c.azimuth_start_toml = radarmap::calibration::to_toml(&start);
    });
    let rc = record::recorded_config(&segment_paths(&summary))
        .unwrap()
        .unwrap();
    assert!(
        rc.azimuth_start.contains("frames_used = 5000"),
        "{}",
        rc.azimuth_start
    );
    let (cfg, _) = record::replay_config(&segment_paths(&summary), None, None).unwrap();
    let (map, stats) = record::replay_to_map(&segment_paths(&summary), &cfg).unwrap();
    assert_eq!(map, live.map_array());
    assert_eq!(stats.core, live.stats());
    // `radarmap replay` says where it started from.
    let out = tempfile::tempdir().unwrap();
    let run = std::process::Command::new(radarmap_tests::radarmap_bin())
        .arg("replay")
        .arg(dir.path())
        .arg("--out")
        .arg(out.path().join("map.pgm"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(
        stdout.contains("replay: started from the angle calibration the run started from")
            && stdout.contains("5000 frames"),
        "{stdout}"
    );

    // A log recorded before the calibration file existed replays from nothing, as it ran.
    let dir2 = tempfile::tempdir().unwrap();
    let (events2, _) = live_run(&inputs, config().core_config(), 1.0);
    let summary2 = write_log(dir2.path(), &events2, |_| {});
    let (map2, _) = record::replay_to_map(&segment_paths(&summary2), &cfg).unwrap();
    assert_eq!(map2, fresh.map_array());
}

#[test]
fn python_reader_decodes_every_channel_with_the_promised_schemas() {
    let inputs = synthetic_inputs(6.0, 3);
    let (events, _) = live_run(&inputs, config().core_config(), 1.0);
    let dir = tempfile::tempdir().unwrap();
    let summary = write_log(dir.path(), &events, |_| {});
    let files: Vec<String> = segment_paths(&summary)
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    let Some(report) = python_check(&files) else {
        return;
    };
    let totals: BTreeMap<String, u64> = serde_json::from_value(report["totals"].clone()).unwrap();
    assert_eq!(
        totals, summary.messages,
        "python counts vs the recorder's summary"
    );
    for topic in [
        "/radarmap/config",
        "/radar/raw",
        "/radar/cli",
        "/imu/raw",
        "/radar/points",
        "/radar/ego_velocity",
        "/pose",
        "/pose/state",
        "/tf",
        "/map",
        "/control",
        "/diagnostics",
        "/log",
    ] {
        assert!(
            totals.get(topic).is_some_and(|&n| n > 0),
            "{topic} missing: {totals:?}"
        );
    }
    let f = &report["files"][&files[0]];
    assert_eq!(f["topics"]["/map"]["schema"], "foxglove.Grid");
    assert_eq!(f["topics"]["/radar/points"]["schema"], "foxglove.PointCloud");
    assert_eq!(f["topics"]["/pose"]["schema"], "foxglove.PoseInFrame");
    assert_eq!(f["topics"]["/tf"]["schema"], "foxglove.FrameTransform");
    assert_eq!(f["topics"]["/log"]["schema"], "foxglove.Log");
    assert_eq!(f["metadata"], serde_json::json!(["radarmap"]));
    let summary_counts: BTreeMap<String, u64> = serde_json::from_value(f["summary_counts"].clone()).unwrap();
    assert_eq!(summary_counts, summary.messages, "the file's own statistics");
}

#[test]
fn rotated_segments_stand_alone_and_replay_as_one() {
    let inputs = synthetic_inputs(24.0, 11);
    let (events, live) = live_run(&inputs, config().core_config(), 1.0);
    let dir = tempfile::tempdir().unwrap();
    // Rotate by age every 6 s of log time.
    let summary = write_log(dir.path(), &events, |c| c.segment_max_ns = 6_000_000_000);
    assert!(summary.segments.len() >= 4, "{} segments", summary.segments.len());
    let mut seen_raw = 0;
    for (i, seg) in summary.segments.iter().enumerate() {
        let name = seg.path.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with("radarmap-") && name.ends_with(&format!("-{i:04}.mcap")),
            "{name}"
        );
        // Each segment carries the config and the mount, and from the second on the last map.
        assert_eq!(seg.messages.get("/radarmap/config"), Some(&1), "{name}");
        if i > 0 {
            assert!(
                seg.messages.get("/map").is_some_and(|&n| n >= 1),
                "{name} has no map snapshot"
            );
        }
        seen_raw += seg.messages.get("/radar/raw").copied().unwrap_or(0);
        let rc = record::recorded_config(std::slice::from_ref(&seg.path))
            .unwrap()
            .unwrap();
        assert_eq!(rc.segment_index as usize, i);
    }
    assert_eq!(seen_raw, 360);
    // The directory, and the segments given in reverse order, replay to the live map.
    let live_map = live.map_array();
    let (map, stats) = record::replay_to_map(&[dir.path().to_path_buf()], &config()).unwrap();
    assert_eq!(stats.read.segments, summary.segments.len());
    assert_eq!(stats.read.runs, 1);
    assert_eq!(map, live_map);
    let mut rev = segment_paths(&summary);
    rev.reverse();
    let (map_rev, _) = record::replay_to_map(&rev, &config()).unwrap();
    assert_eq!(map_rev, live_map);
    // Python reads every segment on its own.
    let files: Vec<String> = segment_paths(&summary)
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    if let Some(report) = python_check(&files) {
        let totals: BTreeMap<String, u64> = serde_json::from_value(report["totals"].clone()).unwrap();
        assert_eq!(totals, summary.messages);
    }
}

#[test]
fn rotation_by_size_and_the_quota_delete_the_oldest() {
    let inputs = synthetic_inputs(20.0, 5);
    let (events, _) = live_run(&inputs, config().core_config(), 1.0);
    let dir = tempfile::tempdir().unwrap();
    let summary = write_log(dir.path(), &events, |c| {
        c.segment_max_bytes = 60_000;
        c.flush_interval_ns = 500_000_000;
    });
    assert!(summary.segments.len() >= 4, "{} segments", summary.segments.len());
    for s in &summary.segments[..summary.segments.len() - 1] {
        // Rotation is checked on ticks against an upper bound of the size (the open chunk counted
        // uncompressed), so a segment ends near the limit, never far above it.
        assert!(s.bytes >= 20_000 && s.bytes < 120_000, "{} bytes", s.bytes);
    }
    let total: u64 = summary.segments.iter().map(|s| s.bytes).sum();
    let quota = total / 2;
    let deleted = record::enforce_quota(dir.path(), quota).unwrap();
    assert!(!deleted.is_empty());
    let kept: Vec<PathBuf> = {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    };
    let kept_bytes: u64 = kept.iter().map(|p| std::fs::metadata(p).unwrap().len()).sum();
    assert!(kept_bytes <= quota, "{kept_bytes} > {quota}");
    // The oldest went first: what is left is a suffix of the segments.
    let all = segment_paths(&summary);
    assert_eq!(kept, all[all.len() - kept.len()..].to_vec());
    assert_eq!(deleted, all[..deleted.len()].to_vec());
    // A quota in the recorder does the same as it goes.
    let dir2 = tempfile::tempdir().unwrap();
    let s2 = write_log(dir2.path(), &events, |c| {
        c.segment_max_bytes = 60_000;
        c.quota_bytes = 150_000;
    });
    assert!(!s2.deleted_by_quota.is_empty());
    let left: u64 = std::fs::read_dir(dir2.path())
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(left <= 150_000, "{left}");
    // The remaining tail still replays (from its own recorded config and map snapshot).
    let (map, stats) = record::replay_to_map(&[dir2.path().to_path_buf()], &config()).unwrap();
    assert!(stats.read.radar_packets > 0 && stats.read.radar_packets < 300);
    assert!(map.width > 0);
}

#[test]
fn the_replay_command_writes_pgm_yaml_png() {
    let inputs = synthetic_inputs(8.0, 9);
    let (events, live) = live_run(&inputs, config().core_config(), 1.0);
    let dir = tempfile::tempdir().unwrap();
    write_log(dir.path(), &events, |_| {});
    let out = tempfile::tempdir().unwrap();
    let pgm = out.path().join("map.pgm");
    let run = std::process::Command::new(radarmap_tests::radarmap_bin())
        .arg("replay")
        .arg(dir.path())
        .arg("--out")
        .arg(&pgm)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("120 radar frames"), "{stdout}");
    assert!(stdout.contains("replay: wall heading: "), "{stdout}");
    assert!(
        stdout.contains("replay: started from no saved angle calibration"),
        "{stdout}"
    );
    let expect = tempfile::tempdir().unwrap();
    let files = record::write_map_files(&live.map_array(), &expect.path().join("map.pgm")).unwrap();
    for (f, ext) in files.iter().zip(["pgm", "yaml", "png"]) {
        assert_eq!(
            std::fs::read(f).unwrap(),
            std::fs::read(pgm.with_extension(ext)).unwrap(),
            "{ext}"
        );
    }
    // Another preset re-maps the same data differently.
    let thesis = out.path().join("thesis.pgm");
    let run = std::process::Command::new(radarmap_tests::radarmap_bin())
        .arg("replay")
        .arg(dir.path())
        .args(["--preset", "thesis", "--out"])
        .arg(&thesis)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_ne!(std::fs::read(&thesis).unwrap(), std::fs::read(&pgm).unwrap());
    assert!(String::from_utf8_lossy(&run.stdout).contains("replay: wall heading off"));
    // --from-snapshots writes the last recorded grid.
    let snap = out.path().join("snap.pgm");
    let run = std::process::Command::new(radarmap_tests::radarmap_bin())
        .arg("replay")
        .arg(dir.path())
        .arg("--from-snapshots")
        .arg("--out")
        .arg(&snap)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(snap.with_extension("yaml").exists() && snap.with_extension("png").exists());
    // A path that is not a log is a clear error.
    let bad = out.path().join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file at all").unwrap();
    let run = std::process::Command::new(radarmap_tests::radarmap_bin())
        .arg("replay")
        .arg(&bad)
        .arg("--out")
        .arg(out.path().join("x.pgm"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("bad.mcap") && err.contains("not an MCAP file"),
        "{err}"
    );
}
