//! `radarmap inspect` on real captures from `../shared` (skipped, saying so, when absent).

use std::path::PathBuf;
use std::process::Command;

fn fixtures() -> Option<PathBuf> {
    radarmap_tests::shared_dir("fixtures/awr1843")
}

fn inspect(args: &[&std::ffi::OsStr]) -> (bool, String, String) {
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("inspect")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn inspect_json_prints_one_object_per_frame_and_a_summary() {
    let Some(dir) = fixtures() else { return };
    let capture = dir.join("xwr18xx_processed_stream_2023_03_07T13_00_32_465_officeTest.dat");
    let (ok, stdout, stderr) = inspect(&[capture.as_os_str(), "--json".as_ref()]);
    assert!(ok, "{stderr}");
    let lines: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 31, "30 frames + summary");
    let first = &lines[0];
    assert_eq!(first["frame_number"], 143);
    assert_eq!(first["subframe"], 0);
    assert_eq!(first["tlv_types"], serde_json::json!([1, 7, 2, 6, 9]));
    let n = first["num_points"].as_u64().unwrap() as usize;
    assert_eq!(first["points"].as_array().unwrap().len(), n);
    let p = &first["points"][0];
    for key in ["x", "y", "z", "v", "snr_db", "noise_db"] {
        assert!(p[key].is_number(), "{key} in {p}");
    }
    assert!(p["snr_db"].as_f64().unwrap() > 0.0);
    let s = &lines[30]["summary"];
    assert_eq!(s["frames"], 30);
    assert_eq!(s["gaps"], 0);
    // Only the cut last frame is dropped.
    assert_eq!(s["rejected"], 1);
    assert_eq!(s["truncated_at_end"], 1);
    assert!(s["dropped_bytes"].as_u64().unwrap() > 0);
}

#[test]
fn inspect_summary_names_tlvs_and_radar_parameters() {
    let Some(dir) = fixtures() else { return };
    let capture = dir.join("dynmer1.dat");
    let cfg = dir.join("dynmer1.cfg");
    let (ok, stdout, stderr) = inspect(&[capture.as_os_str(), "--cfg".as_ref(), cfg.as_os_str()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("frames: 199"), "{stdout}");
    assert!(stdout.contains("max 178"), "{stdout}");
    assert!(stdout.contains("side info"), "{stdout}");
    assert!(stdout.contains("dropped bytes: "), "{stdout}");
    assert!(stdout.contains("frame gaps: 0"), "{stdout}");
    assert!(stdout.contains("range: 256 bins"), "{stdout}");
}

#[test]
fn inspect_reports_people_counting_packets_as_rejected() {
    let Some(dir) = fixtures() else { return };
    let capture = dir.join("people_counting_xwr68xx.dat");
    let (ok, stdout, _) = inspect(&[capture.as_os_str()]);
    assert!(ok);
    assert!(stdout.contains("frames: 0"), "{stdout}");
    assert!(stdout.contains("382 people-counting lab packet"), "{stdout}");
}

#[test]
fn inspect_fails_on_a_bad_cfg_naming_the_line() {
    let Some(dir) = fixtures() else { return };
    let capture = dir.join("dynmer1.dat");
    let tmp = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(tmp.path(), "sensorStop\nchannelCfg 15 x 0\n").unwrap();
    let (ok, _, stderr) = inspect(&[capture.as_os_str(), "--cfg".as_ref(), tmp.path().as_os_str()]);
    assert!(!ok);
    assert!(
        stderr.contains("line 2") && stderr.contains("txChannelEn"),
        "{stderr}"
    );
}

/// Issue 18: with `--cfg`, every frame's integrity result and reason: the board's own `.cfg` passes every
/// frame; the 3-TX `.cfg` (not the board's) fails them, naming the check and the likely cause.
#[test]
fn inspect_with_a_cfg_reports_each_frames_integrity_result() {
    let Some(dir) = fixtures() else { return };
    let capture = dir.join("xwr18xx_processed_stream_2023_03_07T13_00_32_465_officeTest.dat");
    let own = dir.join("xwr18xx_profile_2023_03_07T13_00_35_471.cfg");
    let (ok, stdout, stderr) = inspect(&[capture.as_os_str(), "--cfg".as_ref(), own.as_os_str()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("integrity: 30 of 30 frames pass"), "{stdout}");
    assert!(stdout.contains("  frames 143..172: ok (30 frames)"), "{stdout}");
    assert!(stdout.contains("elevation: z exactly 0"), "{stdout}");
    let other = radarmap_tests::config_dir().join("radar_3tx.cfg");
    let (ok, stdout, stderr) = inspect(&[capture.as_os_str(), "--cfg".as_ref(), other.as_os_str()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("REJECTED (range)"), "{stdout}");
    assert!(
        stdout.contains("likely cause: the radar .cfg is not the one the board runs"),
        "{stdout}"
    );
    let (ok, stdout, stderr) = inspect(&[
        capture.as_os_str(),
        "--cfg".as_ref(),
        other.as_os_str(),
        "--json".as_ref(),
    ]);
    assert!(ok, "{stderr}");
    let lines: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let rejected = lines
        .iter()
        .filter(|l| l["integrity"]["ok"] == false)
        .inspect(|l| assert_eq!(l["integrity"]["check"], "range", "{l}"))
        .count();
    assert!(rejected > 0);
    let summary = &lines[lines.len() - 1]["summary"]["integrity"];
    assert_eq!(summary["checked"], 30);
    assert_eq!(summary["failed"], rejected);
    assert!(summary["checks"].as_array().is_some_and(|c| !c.is_empty()));
}
