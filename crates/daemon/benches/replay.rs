//! Replay speed on a synthetic one-hour log (54,000 radar frames at 15 Hz, 360,000 IMU samples at 100 Hz;
//! six 10-minute segments), generated once into `$TMPDIR/radarmap-hour-log`: reading the raw inputs alone,
//! and the whole replay into a 5 cm map.
//!
//! Peak memory is measured on
//! the binary: `/usr/bin/time -v radarmap replay $TMPDIR/radarmap-hour-log --out /tmp/hour.pgm`.

#[path = "../../../tests/record_common/mod.rs"]
mod record_common;

use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group};

fn hour_log() -> PathBuf {
    let dir = std::env::temp_dir().join("radarmap-hour-log");
    let done = dir.join("complete");
    if !done.exists() {
        let _ = std::fs::remove_dir_all(&dir);
        let summary = record_common::write_raw_log(&dir, 3600.0, 1);
        assert_eq!(summary.messages["/radar/raw"], 54_000);
        assert_eq!(summary.messages["/imu/raw"], 360_000);
        std::fs::write(&done, b"").expect("marker");
    }
    dir
}

fn bench_replay(c: &mut Criterion) {
    let dir = hour_log();
    let paths = vec![dir];
    let config = radarmap::config::parse(std::path::Path::new("bench.toml"), "preset = \"default\"\n", None)
        .expect("config");
    assert!(
        (config.mapping.grid.resolution_m - 0.05).abs() < 1e-12,
        "the bench maps at 5 cm"
    );
    let mut g = c.benchmark_group("replay_one_hour");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(60))
        .warm_up_time(Duration::from_secs(1));
    g.bench_function("read_inputs", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for r in radarmap::record::read_inputs(&paths).expect("open") {
                r.expect("input");
                n += 1;
            }
            assert_eq!(n, 414_000);
        })
    });
    g.bench_function("replay_to_map_5cm", |b| {
        b.iter(|| {
            let (map, stats) = radarmap::record::replay_to_map(&paths, &config).expect("replay");
            assert_eq!(stats.core.radar_frames, 54_000);
            map
        })
    });
    g.finish();
}

criterion_group!(benches, bench_replay);

criterion::criterion_main!(benches);
