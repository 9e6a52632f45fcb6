//! `radarmap demo --fleet 2` end to end on a short fleet (two robots 4 m each in fleet_floor's corridor,
//! facing each other): two daemons on their own emulated devices publish over Zenoh on loopback, the base
//! station aligns and fuses. The merged map is written and scored against the truth; robot2's start is
//! found by map matching near a rough start, and an alignment the station accepts is right (within 25 cm and
//! 3°; a wrong match is metres or tens of degrees off): a refused match is allowed, a wrong one is not. The
//! short fleet overlaps little (robot2 sees 1.5 m of corridor), so it is less precise than the full fleet of
//! `demo --fleet 3` (measured 4.6 cm and 1.3° here, against 0.3 to 3.5 cm and 0.16 to 0.42° there).

use std::process::Command;

#[test]
fn a_fleet_of_two_merges_and_never_accepts_a_wrong_alignment() {
    let out = tempfile::tempdir().unwrap();
    let fleet_file = concat!(env!("CARGO_MANIFEST_DIR"), "/data/fleet_short.fleet.toml");
    let status = Command::new(radarmap_tests::radarmap_bin())
        .args([
            "demo",
            "--fleet",
            "2",
            "--max-s",
            "90",
            "--fleet-file",
            fleet_file,
            "--out",
        ])
        .arg(out.path())
        .env("RUST_LOG", "warn")
        .status()
        .unwrap();
    assert!(status.success());
    let (_meta, merged) = ogm::load_map(&out.path().join("merged.yaml")).unwrap();
    assert!(
        merged.data.iter().filter(|&&v| v >= 65).count() > 50,
        "the merged map has walls"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("fleet_scores.json")).unwrap())
            .unwrap();
    let robots = r["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    assert_eq!(robots[0]["known_start"], true);
    assert!(r["merged"]["f1"].as_f64().unwrap() > 0.3, "{}", r["merged"]);
    for rb in robots {
        assert!(rb["bytes_per_s"].as_f64().unwrap() > 1000.0, "{rb}");
        assert!(rb["scores"]["f1"].as_f64().unwrap() > 0.3, "{rb}");
    }
    let r2 = &robots[1];
    if let (Some(m), Some(d)) = (
        r2["alignment_error_m"].as_f64(),
        r2["alignment_error_deg"].as_f64(),
    ) {
        assert!(
            m < 0.25 && d < 3.0,
            "robot2 accepted with an error of {m} m, {d} deg"
        );
    }
    assert_eq!(
        r["station"]["refused"].as_object().map_or(0, |o| o.len()),
        0,
        "{}",
        r["station"]
    );
}
