//! The one-hour synthetic log of the replay benchmark (54,000 radar frames, 360,000 IMU samples), written
//! on request: `RADARMAP_HOUR_LOG_DIR=/tmp/hour cargo test --release -p radarmap --test record_hour_log -- --ignored`,
//! then `/usr/bin/time -v radarmap replay /tmp/hour --out /tmp/hour.pgm`.

mod record_common;

#[test]
#[ignore = "writes ~100 MB; run by hand for the replay measurement"]
fn write_hour_log() {
    let dir = std::env::var_os("RADARMAP_HOUR_LOG_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("radarmap-hour-log"));
    let summary = record_common::write_raw_log(&dir, 3600.0, 1);
    assert_eq!(summary.messages["/radar/raw"], 54_000);
    assert_eq!(summary.messages["/imu/raw"], 360_000);
    let bytes: u64 = summary.segments.iter().map(|s| s.bytes).sum();
    eprintln!(
        "wrote {} segments, {bytes} bytes, into {}",
        summary.segments.len(),
        dir.display()
    );
}
