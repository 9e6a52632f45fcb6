//! `[fleet]` and `radarmap fleet`: the config section's errors name the key; the base station as its own
//! process, on loopback, receives a robot's map over Zenoh, refuses a garbled message and counts it, and
//! saves the fused map as map_saver PGM + YAML.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use fleet::transport::{RobotLink, ZenohSettings};
use ogm::{GridConfig, OccupancyGrid};

#[test]
fn fleet_section_is_off_by_default_and_bad_values_name_their_key() {
    let c = radarmap::config::Config::default();
    assert!(!c.fleet.enabled);
    let ok =
        "[fleet]\nenabled = true\nrobot_id = \"r-1\"\n[fleet.zenoh]\nconnect = [\"tcp/127.0.0.1:7447\"]\n";
    let c = radarmap::config::parse(Path::new("f.toml"), ok, None).unwrap();
    assert!(c.fleet.enabled);
    assert_eq!(c.fleet.zenoh.connect, vec!["tcp/127.0.0.1:7447".to_string()]);
    for (text, key) in [
        ("[fleet]\nrobot_id = \"a/b\"\n", "fleet.robot_id"),
        ("[fleet]\nmap_rate_hz = 0.0\n", "fleet.map_rate_hz"),
        ("[fleet.zenoh]\nmode = \"router\"\n", "fleet.zenoh.mode"),
        (
            "[fleet.zenoh]\nconnect = [\"localhost\"]\n",
            "fleet.zenoh.connect",
        ),
        (
            "[fleet.station.align]\nmin_score = 2.0\n",
            "fleet.station.align.min_score",
        ),
        (
            "[fleet.station.align]\nfree_probability = 0.7\n",
            "fleet.station.align.free_probability",
        ),
    ] {
        let e = radarmap::config::parse(Path::new("f.toml"), text, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{text}: {e}");
    }
}

#[test]
fn the_base_station_process_receives_refuses_and_saves() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("building");
    let report = dir.path().join("report.json");
    let mut child = Command::new(radarmap_tests::radarmap_bin())
        .args(["fleet", "--no-share", "--duration-s", "6", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--save-map")
        .arg(&stem)
        .arg("--report")
        .arg(&report)
        .spawn()
        .unwrap();
    let settings = ZenohSettings {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSettings::default()
    };
    let mut grid = OccupancyGrid::new(GridConfig::default()).unwrap();
    let pts: Vec<[f32; 2]> = (0..40).map(|i| [3.0, -1.0 + 0.05 * i as f32]).collect();
    for _ in 0..3 {
        grid.insert_scan_octomap([0.0, 0.0], &pts, Some(16.0));
    }
    let t0 = Instant::now();
    let mut link = None;
    while link.is_none() && t0.elapsed() < Duration::from_secs(5) {
        link = RobotLink::open("robot1", 0.05, &settings).ok();
    }
    let mut link = link.expect("robot session");
    while t0.elapsed() < Duration::from_secs(4) {
        link.publish_map(&grid, 1).unwrap();
        link.publish_pose(fleet::wire::PoseReport::default(), 1).unwrap();
        link.publish_raw("map", b"garbage".to_vec()).unwrap();
        std::thread::sleep(Duration::from_millis(200));
    }
    let status = child.wait().unwrap();
    assert!(status.success());
    link.close();
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(r["refused"]["garbled"].as_u64().unwrap_or(0) >= 1, "{r}");
    let robot = &r["robots"][0];
    assert_eq!(robot["robot"], "robot1");
    assert!(robot["bytes"].as_u64().unwrap_or(0) > 0, "{r}");
    assert_eq!(robot["source"], "reference", "{r}");
    // The saved map loads with map_server semantics and has the wall.
    let (meta, map) = ogm::load_map(&stem.with_extension("yaml")).unwrap();
    assert!((meta.resolution_m - 0.05).abs() < 1e-9);
    let col = ((3.0 - map.origin_x_m) / map.resolution_m) as usize;
    let row = ((0.0 - map.origin_y_m) / map.resolution_m) as usize;
    let v = map.data[row * map.width as usize + col];
    assert!(
        v >= 65 || map.data.iter().filter(|&&c| c >= 65).count() > 10,
        "wall cell {v}"
    );
}
