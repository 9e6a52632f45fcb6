//! Shared memory between real processes: a late `radarmap listen` gets the current map at once, and a
//! subscriber that lives through a SIGKILL of the publisher receives the restarted publisher's maps.
//!
//! The publisher child is this test binary re-executed in "child mode" (`RADARMAP_SHARE_CHILD=1`), so both
//! sides are separate processes talking through `/dev/shm`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use radarmap::clock::monotonic_ns;
use radarmap::share::{self, MapHeader, ShareConfig};

fn unique_cfg(tag: &str) -> (tempfile::TempDir, ShareConfig) {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = ShareConfig {
        iceoryx2_config: None,
        root_path: Some(dir.path().to_path_buf()),
        prefix: Some(format!("rmt{}{}_", tag, std::process::id())),
    };
    (dir, cfg)
}

fn pattern(generation: u8, seq: u64, width: u32, height: u32) -> Vec<i8> {
    (0..width * height)
        .map(|i| match (i as u64 + seq + generation as u64) % 3 {
            0 => -1,
            1 => 0,
            _ => 100,
        })
        .collect()
}

fn header(seq_hint: u64, width: u32, height: u32) -> MapHeader {
    MapHeader {
        seq: seq_hint,
        stamp_ns: monotonic_ns(),
        width,
        height,
        resolution_m: 0.05,
        origin_x_m: -1.0,
        origin_y_m: -2.0,
        origin_yaw_rad: 0.0,
        frame_id: share::frame_id("map"),
    }
}

/// Child mode: publish maps of generation `RADARMAP_SHARE_GEN` until killed.
#[test]
fn child_publisher() {
    if std::env::var_os("RADARMAP_SHARE_CHILD").is_none() {
        return;
    }
    let generation: u8 = std::env::var("RADARMAP_SHARE_GEN")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let cfg = ShareConfig {
        iceoryx2_config: None,
        root_path: std::env::var_os("RADARMAP_SHARE_ROOT").map(PathBuf::from),
        prefix: std::env::var("RADARMAP_SHARE_PREFIX").ok(),
    };
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let mut seq = 0;
    loop {
        seq += 1;
        let mut h = header(0, 40, 30);
        // The generation travels in the origin so the subscriber can tell who sent it.
        h.origin_yaw_rad = generation as f32;
        publisher
            .publish_map(h, &pattern(generation, seq, 40, 30))
            .expect("publish");
        for _ in 0..4 {
            publisher.update_connections();
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

fn spawn_child(cfg: &ShareConfig, generation: u8) -> Child {
    Command::new(std::env::current_exe().expect("current exe"))
        .args(["--exact", "child_publisher", "--nocapture", "--test-threads=1"])
        .env("RADARMAP_SHARE_CHILD", "1")
        .env("RADARMAP_SHARE_GEN", generation.to_string())
        .env(
            "RADARMAP_SHARE_ROOT",
            cfg.root_path.as_deref().unwrap_or(Path::new("/")),
        )
        .env("RADARMAP_SHARE_PREFIX", cfg.prefix.as_deref().unwrap_or("iox2_"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn child publisher")
}

fn receive_generation(
    sub: &share::Subscriber,
    generation: u8,
    within: Duration,
) -> Option<share::ReceivedMap> {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        if let Some(m) = sub.latest_map().expect("receive")
            && m.header.origin_yaw_rad == generation as f32
        {
            return Some(m);
        }
        let _ = sub.wait_map_event(Duration::from_millis(20));
    }
    None
}

#[test]
fn late_listen_process_gets_the_current_map_at_once() {
    let (_dir, cfg) = unique_cfg("late");
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let (w, h) = (64, 48);
    let mut last = (0, Vec::new());
    for i in 1..=3 {
        let cells = pattern(7, i, w, h);
        let seq = publisher.publish_map(header(0, w, h), &cells).expect("publish");
        last = (seq, cells);
    }
    // The publisher now idles, as the daemon does between map updates; only update_connections runs.
    let out_dir = tempfile::tempdir().expect("tempdir");
    let out = out_dir.path().join("live.pgm");
    let mut child = Command::new(env!("CARGO_BIN_EXE_radarmap"))
        .arg("listen")
        .arg("--once")
        .arg("--out")
        .arg(&out)
        .args(["--timeout-s", "10"])
        .arg("--iceoryx2-root")
        .arg(cfg.root_path.as_ref().expect("root"))
        .args(["--iceoryx2-prefix", cfg.prefix.as_deref().expect("prefix")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn radarmap listen");
    let t0 = Instant::now();
    let status = loop {
        publisher.update_connections();
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "radarmap listen did not finish"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let output = child.wait_with_output().expect("output");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        status.success(),
        "listen failed: {stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains(&format!("map seq {} {w}x{h} cells", last.0)),
        "listen did not report the latest map (seq {}): {stdout}",
        last.0
    );
    // The PGM it saved is the published map, written as `radarmap replay` writes maps.
    let expected = out_dir.path().join("expected.pgm");
    let received = share::ReceivedMap {
        header: header(last.0, w, h),
        cells: last.1.clone(),
    };
    radarmap::record::write_map_files(&share::to_occupancy_array(&received), &expected)
        .expect("write expected");
    assert_eq!(
        std::fs::read(&out).expect("listen wrote its PGM"),
        std::fs::read(&expected).expect("expected")
    );
}

#[test]
fn subscriber_survives_publisher_sigkill_and_receives_the_restarted_one() {
    let (_dir, cfg) = unique_cfg("kill");
    let mut first = spawn_child(&cfg, 1);
    // Give the child time to create the services before we open them (either order works; this is the
    // order of a daemon that is up before its clients).
    std::thread::sleep(Duration::from_millis(300));
    let sub = share::Subscriber::new("test-subscriber", &cfg).expect("subscriber");
    let m1 = receive_generation(&sub, 1, Duration::from_secs(10));
    assert!(m1.is_some(), "no map from the first publisher");

    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(first.id() as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill");
    let _ = first.wait();

    let mut second = spawn_child(&cfg, 2);
    let m2 = receive_generation(&sub, 2, Duration::from_secs(15));
    let _ = second.kill();
    let _ = second.wait();
    let m2 = m2
        .expect("the subscriber that lived through the crash received nothing from the restarted publisher");
    assert_eq!(m2.cells, pattern(2, m2.header.seq, 40, 30), "payload corrupted");
}
