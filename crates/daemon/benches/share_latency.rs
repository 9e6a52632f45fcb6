//! Publish-to-receive latency of `radarmap/map` between two processes: 1000 maps of 400 x 400 cells, one
//! every 5 ms, stamped with CLOCK_MONOTONIC just before `send`; the subscriber (this binary re-executed) takes
//! the time after the event wake-up and `receive`, and prints p50 / p99 / max.
//!
//! `cargo bench -p radarmap --bench share_latency`

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use radarmap::clock::monotonic_ns;
use radarmap::share::{self, MapHeader, ShareConfig};

const MAPS: usize = 1000;
const SIDE: u32 = 400;

fn cfg() -> ShareConfig {
    ShareConfig {
        iceoryx2_config: None,
        root_path: std::env::var_os("RADARMAP_BENCH_ROOT").map(Into::into),
        prefix: std::env::var("RADARMAP_BENCH_PREFIX").ok(),
    }
}

fn subscriber() {
    let sub = share::Subscriber::new("bench-sub", &cfg()).expect("subscriber");
    println!("READY");
    let mut lat = Vec::with_capacity(MAPS);
    let t0 = Instant::now();
    while lat.len() < MAPS && t0.elapsed() < Duration::from_secs(60) {
        let _ = sub.wait_map_event(Duration::from_millis(50));
        while let Ok(Some(m)) = sub.latest_map() {
            lat.push(monotonic_ns().saturating_sub(m.header.stamp_ns));
        }
    }
    lat.sort_unstable();
    let q = |f: f64| {
        lat.get(((lat.len() as f64 * f) as usize).min(lat.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0)
    };
    println!(
        "received {} of {MAPS} maps of {SIDE}x{SIDE}: latency p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        lat.len(),
        q(0.5) as f64 / 1e3,
        q(0.99) as f64 / 1e3,
        lat.last().copied().unwrap_or(0) as f64 / 1e3
    );
}

fn main() {
    if std::env::var_os("RADARMAP_BENCH_CHILD").is_some() {
        subscriber();
        return;
    }
    let root = tempfile::tempdir().expect("tempdir");
    let prefix = format!("rmb{}_", std::process::id());
    let cfg = ShareConfig {
        iceoryx2_config: None,
        root_path: Some(root.path().into()),
        prefix: Some(prefix.clone()),
    };
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .env("RADARMAP_BENCH_CHILD", "1")
        .env("RADARMAP_BENCH_ROOT", root.path())
        .env("RADARMAP_BENCH_PREFIX", &prefix)
        .stdout(Stdio::inherit())
        .spawn()
        .expect("spawn subscriber");
    std::thread::sleep(Duration::from_millis(500));
    let cells = vec![50i8; (SIDE * SIDE) as usize];
    for _ in 0..MAPS {
        let h = MapHeader {
            seq: 0,
            stamp_ns: monotonic_ns(),
            width: SIDE,
            height: SIDE,
            resolution_m: 0.05,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            origin_yaw_rad: 0.0,
            frame_id: share::frame_id("map"),
        };
        publisher.publish_map(h, &cells).expect("publish");
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.wait();
}
