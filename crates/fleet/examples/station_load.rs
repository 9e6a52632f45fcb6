//! The base station's CPU and the wire's bytes per robot, measured: a station process and N robot
//! processes (this binary again, `robot` mode) on loopback. Each robot drives along a synthetic corridor
//! with side rooms at 0.157 m/s, inserting a 120°, 10 m ray fan at 15 Hz (as the radar's frames), and
//! publishes its changed tiles at 1 Hz and its pose at 5 Hz, as the daemon's `[fleet]` defaults do.
//!
//! `cargo run --release -p fleet --example station_load -- [robots] [seconds]` (default 3 robots, 30 s).
//! Prints the station process's CPU (user + system, all its threads, Zenoh's included) and the bytes per
//! second each robot put on the wire. Linux only (reads /proc/self/stat).

use std::process::Command;
use std::time::{Duration, Instant};

use fleet::transport::{RobotLink, StationLink, StationLoop, ZenohSettings};
use fleet::{Station, StationConfig};
use ogm::{GridConfig, OccupancyGrid};

fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the ")" of the command name: utime is the 12th, stime the 13th.
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn corridor_hit(o: [f64; 2], a: f64, offset_y: f64) -> Option<[f64; 2]> {
    // Walls y = offset ± 1 with a doorway every 4 m; back walls of rooms at y = offset ± 4.
    let (dx, dy) = (a.cos(), a.sin());
    let mut best: Option<f64> = None;
    for (y, door) in [
        (offset_y + 1.0, true),
        (offset_y - 1.0, true),
        (offset_y + 4.0, false),
        (offset_y - 4.0, false),
    ] {
        if dy.abs() < 1e-9 {
            continue;
        }
        let t = (y - o[1]) / dy;
        if t <= 0.0 || t > 10.0 {
            continue;
        }
        let x = o[0] + t * dx;
        if door && x.rem_euclid(4.0) < 1.0 {
            continue;
        }
        best = Some(best.map_or(t, |b| b.min(t)));
    }
    best.map(|t| [o[0] + t * dx, o[1] + t * dy])
}

fn robot(id: &str, port: u16, secs: f64, lane: f64) {
    let settings = ZenohSettings {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSettings::default()
    };
    let mut link = RobotLink::open(id, 0.05, &settings).expect("robot session");
    let mut grid = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
    let t0 = Instant::now();
    let (mut last_map, mut last_pose) = (Instant::now(), Instant::now());
    let mut frame = 0u64;
    while t0.elapsed().as_secs_f64() < secs {
        let x = 0.157 * t0.elapsed().as_secs_f64();
        let o = [x, lane];
        let pts: Vec<[f32; 2]> = (0..64)
            .filter_map(|i| corridor_hit(o, (i as f64 / 63.0 - 0.5) * 2.0 * 60f64.to_radians(), lane))
            .map(|p| [p[0] as f32, p[1] as f32])
            .collect();
        grid.insert_scan_octomap([o[0] as f32, o[1] as f32], &pts, Some(10.0));
        frame += 1;
        if last_pose.elapsed() >= Duration::from_millis(200) {
            last_pose = Instant::now();
            let _ = link.publish_pose(
                fleet::wire::PoseReport {
                    x_m: x,
                    y_m: lane,
                    yaw_rad: 0.0,
                },
                frame,
            );
        }
        if last_map.elapsed() >= Duration::from_secs(1) {
            last_map = Instant::now();
            let _ = link.publish_map(&grid, frame);
        }
        std::thread::sleep(Duration::from_millis(66));
    }
    link.close();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("robot") {
        let port: u16 = args[3].parse().unwrap();
        let secs: f64 = args[4].parse().unwrap();
        let lane: f64 = args[5].parse().unwrap();
        robot(&args[2], port, secs, lane);
        return;
    }
    let n: usize = args.get(1).and_then(|v| v.parse().ok()).unwrap_or(3);
    let secs: f64 = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(30.0);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let link = StationLink::open(&ZenohSettings {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSettings::default()
    })
    .unwrap();
    let station = Station::new(StationConfig {
        grid: GridConfig::with_resolution(0.05),
        align: Default::default(),
        robots: None,
        start_poses: (0..n)
            .map(|k| {
                (
                    format!("robot{}", k + 1),
                    ogm::Pose2 {
                        x_m: 0.0,
                        y_m: 0.0,
                        yaw_rad: 0.0,
                    },
                )
            })
            .collect(),
        start_hints: Default::default(),
    })
    .unwrap();
    let mut sl = StationLoop::new(link, station, Duration::from_secs(1), Duration::from_secs(2));
    let exe = std::env::current_exe().unwrap();
    let children: Vec<_> = (0..n)
        .map(|k| {
            Command::new(&exe)
                .args([
                    "robot",
                    &format!("robot{}", k + 1),
                    &port.to_string(),
                    &secs.to_string(),
                ])
                .arg(format!("{}", 10.0 * k as f64))
                .spawn()
                .unwrap()
        })
        .collect();
    let (c0, t0) = (cpu_s(), Instant::now());
    sl.run_for(Duration::from_secs_f64(secs + 1.0));
    let (cpu, wall) = (cpu_s() - c0, t0.elapsed().as_secs_f64());
    for mut c in children {
        let _ = c.wait();
    }
    println!(
        "station: {n} robots, {wall:.1} s: CPU {cpu:.2} s = {:.1} % of one core (all threads)",
        100.0 * cpu / wall
    );
    for (id, r) in sl.station.robots() {
        println!(
            "  {id}: {:.0} bytes/s received, {} messages, map seq {}, {} tiles' worth of cells known ({} cells), gaps {}",
            r.bytes as f64 / secs,
            r.messages,
            r.map.seq(),
            r.map.grid().tile_count(),
            r.map.grid().known_cell_count(),
            r.gaps
        );
    }
    println!(
        "fused: {} cells, memory {} KiB; refused {:?}",
        sl.station.fused().known_cell_count(),
        sl.station.fused().memory_bytes() / 1024,
        sl.station.refused()
    );
}
