//! One radar scan insertion at 2 cm (and one OctoMap-model scan beside it), in a warmed-up corridor map.

use criterion::{Criterion, criterion_group, criterion_main};
use ogm::{GridConfig, OccupancyGrid, Pose2, RadarHit, RadarModelConfig};

/// 32 detections over +-50 degrees of a 2 m wide corridor (walls at y = +-1) seen from (x, 0).
fn corridor_hits() -> Vec<RadarHit> {
    (0..32)
        .map(|i| {
            let az = (-50.0 + 100.0 * i as f32 / 31.0).to_radians();
            let range = (1.0 / az.sin().abs().max(0.05)).min(8.0);
            RadarHit {
                range_m: range,
                azimuth_rad: az,
                snr_db: 10.0 + (i % 7) as f32 * 3.0,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let hits = corridor_hits();
    let model = RadarModelConfig::default();
    let mut grid = OccupancyGrid::new(GridConfig::with_resolution(0.02)).unwrap();
    for k in 0..200 {
        grid.insert_radar_scan(
            Pose2 {
                x_m: k as f64 * 0.01,
                y_m: 0.0,
                yaw_rad: 0.0,
            },
            &hits,
            &model,
        );
    }
    let pose = Pose2 {
        x_m: 2.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };
    c.bench_function("radar_scan_32_hits_2cm", |b| {
        b.iter(|| grid.insert_radar_scan(pose, &hits, &model))
    });

    let pts: Vec<[f32; 2]> = hits
        .iter()
        .map(|h| {
            [
                2.0 + h.range_m * h.azimuth_rad.cos(),
                h.range_m * h.azimuth_rad.sin(),
            ]
        })
        .collect();
    let mut og = OccupancyGrid::new(GridConfig::with_resolution(0.02)).unwrap();
    c.bench_function("octomap_scan_32_points_2cm", |b| {
        b.iter(|| og.insert_scan_octomap([2.0, 0.0], &pts, Some(16.0)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
