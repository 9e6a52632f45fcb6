//! Publish-to-receive latency of `radarmap/map` between two processes: 1000 maps of 400 x 400 cells, one
//! every 5 ms, stamped with CLOCK_MONOTONIC just before `send`. The subscriber (this binary re-executed) waits
//! on the `radarmap/map/updated` event, takes every waiting sample (not only the newest, so that each map
//! gets its own measurement), reads its first and last cell, and prints p50 / p99 / max and how many of
//! the maps it saw (the service buffers [`share::SUBSCRIBER_BUFFER`] samples per subscriber; a subscriber
//! that is not scheduled for longer than that loses the oldest).
//!
//! `cargo bench -p radarmap --bench share_latency`

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use radarmap::clock::monotonic_ns;
use radarmap::share::{self, MapHeader, ShareConfig};

const MAPS: usize = 1000;
const SIDE: u32 = 400;
const PERIOD: Duration = Duration::from_millis(5);

fn cfg() -> ShareConfig {
    ShareConfig {
        iceoryx2_config: None,
        root_path: std::env::var_os("RADARMAP_BENCH_ROOT").map(Into::into),
        prefix: std::env::var("RADARMAP_BENCH_PREFIX").ok(),
    }
}

fn subscriber() {
    let node = share::create_node("bench-sub", &cfg()).expect("node");
    let map_svc = share::map_service(&node).expect("map service");
    let ev_svc = share::map_event_service(&node).expect("event service");
    let sub = map_svc.subscriber_builder().create().expect("subscriber");
    let listener = ev_svc.listener_builder().create().expect("listener");
    println!("READY");
    let mut lat = Vec::with_capacity(MAPS);
    let mut last_seq = 0u64;
    let mut checksum = 0i64;
    let (mut wakeups, mut timeouts, mut gaps) = (0u64, 0u64, 0u64);
    let t0 = Instant::now();
    while last_seq < MAPS as u64 && t0.elapsed() < Duration::from_secs(60) {
        let mut woke = false;
        let _ = listener.timed_wait(|_| woke = true, Duration::from_millis(50));
        if woke {
            wakeups += 1;
        } else {
            timeouts += 1;
        }
        while let Ok(Some(sample)) = sub.receive() {
            let now = monotonic_ns();
            let h = *sample.user_header();
            let cells = sample.payload();
            checksum += i64::from(cells.first().copied().unwrap_or(0))
                + i64::from(cells.last().copied().unwrap_or(0));
            lat.push(now.saturating_sub(h.stamp_ns));
            if h.seq > last_seq + 1 {
                gaps += 1;
            }
            last_seq = h.seq;
        }
    }
    lat.sort_unstable();
    let q = |f: f64| {
        lat.get(((lat.len() as f64 * f) as usize).min(lat.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0)
    };
    println!(
        "received {} of {MAPS} maps of {SIDE}x{SIDE} (one every {PERIOD:?}): latency p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs (checksum {checksum}); {wakeups} wake-ups, {timeouts} timeouts, {gaps} gaps",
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
    publisher.update_connections();
    let cells = vec![50i8; (SIDE * SIDE) as usize];
    let mut next = Instant::now();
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
        next += PERIOD;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    eprintln!("publisher: {:?}", publisher.stats());
    let _ = child.wait();
}
