//! Decoding throughput over the real captures in `../shared/fixtures/awr1843`: MB/s (criterion's
//! throughput) and, from the per-iteration time and the frame count printed here, ns per frame.
//! The data port delivers at most 92 KB/s; the target is >= 500 MB/s.

use std::hint::black_box;
use std::path::Path;

use awr1843::{DecoderConfig, FrameDecoder};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

/// Decodes a whole capture in 1 KiB pushes (UART-sized), touching every detection.
fn decode(bytes: &[u8], dec: &mut FrameDecoder) -> (u64, f32) {
    let mut frames = 0;
    let mut sum = 0.0f32;
    for chunk in bytes.chunks(1024) {
        dec.decode_all(chunk, |r| {
            if let Ok(f) = r {
                frames += 1;
                for d in f.detections() {
                    sum += d.x_m + d.snr_db;
                }
            }
        });
    }
    dec.finish();
    (frames, sum)
}

/// Decodes and validates frames only (header, TLV walk), without building detections.
fn frames_only(bytes: &[u8], dec: &mut FrameDecoder) -> u64 {
    let mut points = 0;
    for chunk in bytes.chunks(1024) {
        dec.decode_all(chunk, |r| {
            if let Ok(f) = r {
                points += f.num_points() as u64;
            }
        });
    }
    dec.finish();
    points
}

fn benches(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/awr1843");
    if !dir.is_dir() {
        println!("SKIPPED: ../shared not found");
        return;
    }
    let mut all = Vec::new();
    let mut group = c.benchmark_group("decode");
    for name in [
        "dynmer1.dat",
        "AWR1843_captured.dat",
        "BROKEN_xwr18xx_processed_stream_2023_03_07T12_33_18_296_DirectWalk15m.dat",
        "xwr18xx_processed_stream_2023_01_28T22_42_35_216.dat",
    ] {
        let bytes = std::fs::read(dir.join(name)).expect("capture");
        all.extend_from_slice(&bytes);
        let (frames, _) = decode(&bytes, &mut FrameDecoder::new(DecoderConfig::default()));
        println!("{name}: {} bytes, {frames} frames", bytes.len());
        group.throughput(Throughput::Bytes(bytes.len() as u64));
        let short = name.split('.').next().unwrap_or(name);
        group.bench_function(short, |b| {
            b.iter(|| {
                decode(
                    black_box(&bytes),
                    &mut FrameDecoder::new(DecoderConfig::default()),
                )
            })
        });
        group.bench_function(format!("{short}/frames_only"), |b| {
            b.iter(|| {
                frames_only(
                    black_box(&bytes),
                    &mut FrameDecoder::new(DecoderConfig::default()),
                )
            })
        });
    }
    let (frames, _) = decode(&all, &mut FrameDecoder::new(DecoderConfig::default()));
    println!("all four concatenated: {} bytes, {frames} frames", all.len());
    group.throughput(Throughput::Bytes(all.len() as u64));
    group.bench_function("all_four", |b| {
        b.iter(|| decode(black_box(&all), &mut FrameDecoder::new(DecoderConfig::default())))
    });
    group.finish();
}

criterion_group!(decode_benches, benches);
criterion_main!(decode_benches);
