//! The files shipped in `config/`: the documented config loads, every key in it is documented, the systemd
//! unit passes `systemd-analyze verify`, the radar `.cfg` parses.

use std::path::{Path, PathBuf};
use std::process::Command;

fn config_dir() -> PathBuf {
    radarmap_tests::config_dir()
}

#[test]
fn shipped_config_loads_and_matches_the_default_preset_where_it_sets_defaults() {
    let loaded = radarmap::config::load(&config_dir().join("radarmap.toml"), None)
        .expect("config/radarmap.toml loads");
    assert_eq!(loaded.config.preset, radarmap::config::Preset::Default);
    // The file documents the defaults; only deployment choices differ from the built-in ones.
    // Sharing needs no file: the shipped config leaves iceoryx2 on its built-in defaults.
    let expected = radarmap::config::Config::default();
    assert_eq!(
        loaded.config, expected,
        "config/radarmap.toml drifted from the built-in defaults"
    );
    assert_eq!(loaded.radar_params.num_tx, 2);
}

#[test]
fn every_key_line_of_the_shipped_config_has_a_comment_above_it() {
    let text = std::fs::read_to_string(config_dir().join("radarmap.toml")).expect("read");
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') || t.starts_with('[') {
            continue;
        }
        let above = lines.get(i.wrapping_sub(1)).map(|l| l.trim()).unwrap_or("");
        assert!(
            above.starts_with('#'),
            "config/radarmap.toml line {}: `{t}` is not documented",
            i + 1
        );
    }
}

#[test]
fn both_presets_of_the_shipped_config_check() {
    let out = Command::new(radarmap_tests::radarmap_bin())
        .args(["check-config", "--preset", "thesis"])
        .arg(config_dir().join("radarmap.toml"))
        .output()
        .expect("run radarmap check-config");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("sensor_model = \"octomap\""), "{stdout}");
    // The shared-memory story: no file, iceoryx2's defaults, the same as listen's.
    assert!(
        stdout.contains(
            "# shared memory: on, iceoryx2 root /tmp/iceoryx2/, prefix iox2_ (iceoryx2's built-in defaults"
        ),
        "{stdout}"
    );
    assert!(stdout.contains("# live view: off"), "{stdout}");
    assert!(stdout.contains("azimuth resolution 14."), "{stdout}");
}

/// `radarmap check-config PATH`: whether it succeeded, its stdout and its stderr.
fn check_config(path: &Path) -> (bool, String, String) {
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("check-config")
        .arg(path)
        .output()
        .expect("run radarmap check-config");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn check_config_names_file_key_and_line_of_a_bad_value() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(config_dir().join("radar.cfg"), dir.path().join("radar.cfg")).expect("copy cfg");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "preset = \"default\"\n\n[imu]\nrate_hz = -5.0\n").expect("write");
    let (ok, _, stderr) = check_config(&bad);
    assert!(!ok);
    assert!(stderr.contains("bad.toml:4"), "{stderr}");
    assert!(stderr.contains("imu.rate_hz"), "{stderr}");
}

/// `radar.calibration_file`: check-config says what the saved angle calibration holds (the next run starts
/// from it), that there is none yet, or that it is unreadable; `calibration_save_s` below 1 s is refused with
/// file, key and line.
#[test]
fn check_config_says_what_the_saved_angle_calibration_holds() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(config_dir().join("radar.cfg"), dir.path().join("radar.cfg")).expect("copy cfg");
    let cal = dir.path().join("radar_angle.toml");
    let cfg = dir.path().join("cal.toml");
    std::fs::write(
        &cfg,
        format!("[radar]\ncalibration_file = \"{}\"\n", cal.display()),
    )
    .expect("write");
    let (ok, stdout, stderr) = check_config(&cfg);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("no file yet: the next run starts from nothing"),
        "{stdout}"
    );
    let state = radarmap_tests::saved_calibration(0.0151, 0.002, 1200);
    radarmap::calibration::save(&cal, &state).expect("save");
    let (_, stdout, _) = check_config(&cfg);
    assert!(
        stdout.contains("holds -0.87 deg at the boresight from 1200 frames; the next run starts from it"),
        "{stdout}"
    );
    std::fs::write(&cal, "not = [toml").expect("write");
    let (ok, stdout, _) = check_config(&cfg);
    assert!(ok, "a bad calibration file does not make the config bad");
    assert!(
        stdout.contains("not a saved angle calibration") && stdout.contains("replaces it"),
        "{stdout}"
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[radar]\ncalibration_save_s = 0.1\n").expect("write");
    let (ok, _, stderr) = check_config(&bad);
    assert!(!ok);
    assert!(
        stderr.contains("bad.toml:2") && stderr.contains("radar.calibration_save_s"),
        "{stderr}"
    );
}

/// `radar.two_tx_range_excess_bins` beyond what a height in the nearest range bin can give is refused with
/// file, key and line; so is a nan (which the merge with the preset once turned into a null without a key).
#[test]
fn check_config_refuses_a_range_excess_no_height_gives() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(config_dir().join("radar.cfg"), dir.path().join("radar.cfg")).expect("copy cfg");
    for (value, ok) in [
        ("0.25", true),
        ("1.0", true),
        ("-0.1", false),
        ("1.5", false),
        ("nan", false),
    ] {
        let path = dir.path().join("excess.toml");
        std::fs::write(&path, format!("[radar]\ntwo_tx_range_excess_bins = {value}\n")).expect("write");
        let (success, _, stderr) = check_config(&path);
        assert_eq!(success, ok, "{value}: {stderr}");
        if !ok {
            assert!(
                stderr.contains("excess.toml:2") && stderr.contains("radar.two_tx_range_excess_bins"),
                "{value}: {stderr}"
            );
        }
    }
}

/// `[live]`: a map rate above 2 Hz is refused with file, key and line; an enabled live view on a LAN address
/// is checked and check-config says it is reachable from the network.
#[test]
fn check_config_checks_the_live_section() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(config_dir().join("radar.cfg"), dir.path().join("radar.cfg")).expect("copy cfg");
    let bad = dir.path().join("live.toml");
    std::fs::write(
        &bad,
        "preset = \"default\"\n\n[live]\nenabled = true\nmap_rate_hz = 5.0\n",
    )
    .expect("write");
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("check-config")
        .arg(&bad)
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("live.toml:5"), "{stderr}");
    assert!(stderr.contains("live.map_rate_hz"), "{stderr}");
    let lan = dir.path().join("lan.toml");
    std::fs::write(&lan, "[live]\nenabled = true\nbind = \"0.0.0.0\"\n").expect("write");
    let out = Command::new(radarmap_tests::radarmap_bin())
        .arg("check-config")
        .arg(&lan)
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        stdout
            .contains("# live view: on, Foxglove WebSocket on ws://0.0.0.0:8765, reachable from the network"),
        "{stdout}"
    );
}

#[test]
fn systemd_unit_passes_systemd_analyze_verify() {
    let Ok(probe) = Command::new("systemd-analyze").arg("--version").output() else {
        if std::env::var_os("RADARMAP_REQUIRE_INTEROP").is_some() {
            panic!("systemd-analyze is required (RADARMAP_REQUIRE_INTEROP is set)");
        }
        eprintln!("SKIPPED: systemd-analyze not installed");
        return;
    };
    assert!(probe.status.success());
    let unit = std::fs::read_to_string(config_dir().join("radarmap.service")).expect("read unit");
    // verify checks that ExecStart's binary exists: point it at the one cargo built.
    let unit = unit.replace(
        "/usr/local/bin/radarmap",
        &radarmap_tests::radarmap_bin().to_string_lossy(),
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("radarmap.service");
    std::fs::write(&path, &unit).expect("write unit");
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .expect("run verify");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && !stderr.contains("radarmap.service:"),
        "systemd-analyze verify: {stderr}"
    );

    // With the live view's drop-in, found where systemd looks for drop-ins (SYSTEMD_UNIT_PATH).
    let dropin_dir = dir.path().join("radarmap.service.d");
    std::fs::create_dir_all(&dropin_dir).expect("drop-in dir");
    let dropin = std::fs::read_to_string(config_dir().join("radarmap-live.conf")).expect("read drop-in");
    assert!(dropin.contains("PrivateNetwork=no") && dropin.contains("IPAddressAllow=localhost"));
    std::fs::write(dropin_dir.join("live.conf"), &dropin).expect("write drop-in");
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .env("SYSTEMD_UNIT_PATH", format!("{}:", dir.path().display()))
        .output()
        .expect("run verify");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && !stderr.contains("radarmap.service") && !stderr.contains("live.conf"),
        "systemd-analyze verify with the live drop-in: {stderr}"
    );
    // The same directives appended to the unit (a second [Service] section): verify parses every one of
    // them even where drop-ins are not looked up.
    let merged = dir.path().join("radarmap-live.service");
    std::fs::write(&merged, format!("{unit}\n{dropin}")).expect("write merged unit");
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&merged)
        .output()
        .expect("run verify");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && !stderr.contains("radarmap-live.service:"),
        "systemd-analyze verify of the unit with the drop-in's directives: {stderr}"
    );
}

/// The shipped Foxglove layout shows only topics that the live view serves (and the log has).
#[test]
fn foxglove_layout_uses_the_live_topics() {
    let text =
        std::fs::read_to_string(config_dir().join("foxglove/radarmap_layout.json")).expect("read layout");
    let layout: serde_json::Value = serde_json::from_str(&text).expect("layout is JSON");
    fn walk(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) if s.starts_with('/') => out.push(s.clone()),
            serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            serde_json::Value::Object(o) => o.iter().for_each(|(k, x)| {
                if k.starts_with('/') {
                    out.push(k.clone());
                }
                walk(x, out)
            }),
            _ => {}
        }
    }
    let mut refs = Vec::new();
    walk(&layout, &mut refs);
    let live: Vec<&str> = radarmap::foxglove_live::LIVE_CHANNELS
        .iter()
        .map(|c| c.topic())
        .collect();
    for r in &refs {
        // "/diagnostics.radar_hz" is topic + message path; the topic is the longest live topic it starts with.
        let topic = live
            .iter()
            .filter(|t| r == *t || r.starts_with(&format!("{t}.")))
            .max_by_key(|t| t.len());
        assert!(
            topic.is_some(),
            "the layout refers to {r}, which the live view does not serve"
        );
    }
    for needed in [
        "/map",
        "/pose/state.x_m",
        "/radar/points",
        "/diagnostics.radar_hz",
    ] {
        assert!(
            refs.iter().any(|r| r == needed),
            "the layout does not show {needed}"
        );
    }
    assert!(layout["configById"].as_object().is_some_and(|o| o.len() >= 4));
}

/// The tmpfiles entry creates iceoryx2's built-in root, the one the unit makes writable.
#[test]
fn tmpfiles_entry_makes_the_root_the_unit_allows() {
    let tmpfiles = std::fs::read_to_string(config_dir().join("radarmap-tmpfiles.conf")).expect("read");
    let unit = std::fs::read_to_string(config_dir().join("radarmap.service")).expect("read unit");
    let line = tmpfiles.lines().find(|l| l.starts_with("d ")).expect("a d line");
    let root = radarmap::share::DEFAULT_ROOT_PATH.trim_end_matches('/');
    assert_eq!(line.split_whitespace().nth(1), Some(root), "{line}");
    assert!(
        unit.contains(&format!("ReadWritePaths=-{root} /dev/shm")),
        "the unit allows {root}"
    );
    let (r, p) = radarmap::share::effective_paths(&Default::default()).expect("defaults");
    assert_eq!(
        (r.as_str(), p.as_str()),
        (
            radarmap::share::DEFAULT_ROOT_PATH,
            radarmap::share::DEFAULT_PREFIX
        )
    );
}

/// A Doppler bin wider than half the robot's full speed is valid but drifts the map: `check-config` says so
/// (and `run` logs it). The shipped pair (0.059 m/s bins, 0.157 m/s robot) is quiet.
#[test]
fn check_config_warns_of_a_doppler_bin_too_coarse_for_the_robot() {
    let check = |dir: &Path| {
        let out = Command::new(radarmap_tests::radarmap_bin())
            .arg("check-config")
            .arg(dir.join("radarmap.toml"))
            .output()
            .expect("run radarmap check-config");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let shipped = check(&config_dir());
    assert!(!shipped.contains("# warning"), "{shipped}");
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(config_dir().join("radarmap.toml")).unwrap();
    let slow = text.replace("full_speed_mps = 0.157", "full_speed_mps = 0.08");
    assert_ne!(slow, text);
    std::fs::write(tmp.path().join("radarmap.toml"), slow).unwrap();
    std::fs::copy(config_dir().join("radar.cfg"), tmp.path().join("radar.cfg")).unwrap();
    let warned = check(tmp.path());
    assert!(
        warned.contains("# warning:") && warned.contains("Doppler bin is 0.059 m/s"),
        "{warned}"
    );
    assert!(warned.contains("control.full_speed_mps"), "{warned}");
}
