//! One radar scan insertion at 2 cm (and one OctoMap-model scan beside it), in a warmed-up corridor map;
//! and a batch of 64 OctoMap-model scans at 2 cm, 16 m, serial and with the walker thread.

use criterion::{Criterion, criterion_group, criterion_main};
use ogm::{
    GridConfig, OccupancyArray, OccupancyGrid, OctomapScan, Pose2, RadarHit, RadarModelConfig,
    ScanMatchConfig, WallConfig,
};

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

    // Scan-to-map matching of the same 32 detections, from a prior 4 cm and 0.01 rad off, at 5 cm (the
    // daemon's default cell) and 2 cm.
    for res in [0.05, 0.02] {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap();
        for k in 0..200 {
            let p = Pose2 {
                x_m: k as f64 * 0.01,
                y_m: 0.0,
                yaw_rad: 0.0,
            };
            g.insert_radar_scan(p, &hits, &model);
        }
        let prior = Pose2 {
            x_m: 1.04,
            y_m: 0.0,
            yaw_rad: 0.01,
        };
        let cfg = ScanMatchConfig::default();
        c.bench_function(&format!("match_scan_32_hits_{}cm", (res * 100.0) as u32), |b| {
            b.iter(|| g.match_scan(prior, &hits, &cfg))
        });
    }

    // Wall extraction on a 12 m x 8 m room map at 5 cm: four dashed walls and clutter.
    let (w, h) = (240u32, 160u32);
    let mut data = vec![0i8; (w * h) as usize];
    for x in 0..w {
        if x % 9 < 3 {
            data[(10 * w + x) as usize] = 90;
            data[(150 * w + x) as usize] = 90;
        }
    }
    for y in 0..h {
        if y % 11 < 3 {
            data[(y * w + 10) as usize] = 90;
            data[(y * w + 230) as usize] = 90;
        }
    }
    for k in 0..300u32 {
        data[((37 * k % 140 + 10) * w + (53 * k % 220 + 10)) as usize] = 70;
    }
    let room = OccupancyArray {
        width: w,
        height: h,
        resolution_m: 0.05,
        origin_x_m: 0.0,
        origin_y_m: 0.0,
        data,
    };
    let wall_cfg = WallConfig::default();
    c.bench_function("extract_walls_12x8m_5cm", |b| {
        b.iter(|| ogm::extract_walls(&room, &wall_cfg))
    });
    // The same with hit centroids: three detections in every occupied cell and one in every tenth other
    // cell (about 4 000 cells with hits).
    let mut centroids = ogm::HitCentroids::new(0.05).expect("resolution");
    for (i, v) in room.data.iter().enumerate() {
        let (x, y) = ((i as u32 % w) as f64 * 0.05, (i as u32 / w) as f64 * 0.05);
        let n = if *v >= 65 { 3 } else { u32::from(i % 10 == 0) };
        for k in 0..n {
            centroids.add(x + 0.01 + 0.01 * f64::from(k), y + 0.02, 1.0);
        }
    }
    c.bench_function("extract_walls_with_centroids_12x8m_5cm", |b| {
        b.iter(|| ogm::extract_walls_with(&room, &wall_cfg, &[], Some(&centroids)))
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

    // 64 scans of 32 points, the sensor moving 1 cm a scan down a 2 m corridor with 12 m of free space
    // ahead (rays of up to 12 m, as in octobench's hallway).
    let walk: Vec<([f32; 2], Vec<[f32; 2]>)> = (0..64)
        .map(|k| {
            let x0 = k as f32 * 0.01;
            let pts = (0..32)
                .map(|i| {
                    let az = (-50.0 + 100.0 * i as f32 / 31.0).to_radians();
                    let r = (1.0 / az.sin().abs().max(0.083)).min(12.0);
                    [x0 + r * az.cos(), r * az.sin()]
                })
                .collect();
            ([x0, 0.0], pts)
        })
        .collect();
    let scans: Vec<OctomapScan<'_>> = walk
        .iter()
        .map(|(o, p)| OctomapScan {
            origin_xy: *o,
            points_xy: p,
        })
        .collect();
    for threads in [1usize, 2] {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.02)).unwrap();
        g.insert_scans_octomap(&scans, Some(16.0), threads);
        c.bench_function(&format!("octomap_64_scans_2cm_threads_{threads}"), |b| {
            b.iter(|| g.insert_scans_octomap(&scans, Some(16.0), threads))
        });
    }
}

/// One wall-heading window (1.5 s at 15 Hz, 40 detections a frame on a corridor's two walls and 8 of clutter)
/// evaluated against a settled anchor: what the core pays every 1.5 s.
fn bench_wall_heading(c: &mut Criterion) {
    let frame = |k: u32| -> Vec<([f64; 2], f64)> {
        (0..48u32)
            .map(|i| {
                let h = (k.wrapping_mul(2_654_435_761) ^ i.wrapping_mul(40_503)) % 1000;
                let u = f64::from(h) / 1000.0;
                if i < 40 {
                    let y = if i % 2 == 0 { 1.0 } else { -1.0 };
                    ([0.02 * f64::from(k) + 4.0 * u, y + 0.04 * (u - 0.5)], 3.0)
                } else {
                    ([4.0 * u, 2.0 * u - 1.0], 2.0)
                }
            })
            .collect()
    };
    let mut h = ogm::WallHeading::new(ogm::WallHeadingConfig {
        settle_s: 0.0,
        ..ogm::WallHeadingConfig::default()
    })
    .expect("config");
    // open and settle the anchor
    for k in 0..30u32 {
        h.observe(u64::from(k) * 66_666_667, &frame(k), 0.0);
    }
    let frames: Vec<_> = (0..23u32).map(frame).collect();
    let mut t_ns = 30 * 66_666_667u64;
    c.bench_function("wall_heading_window_1104_points", |b| {
        b.iter(|| {
            let mut fix = None;
            for f in &frames {
                t_ns += 66_666_667;
                fix = fix.or(h.observe(t_ns, f, 0.0));
            }
            fix
        })
    });
}

criterion_group!(benches, bench, bench_wall_heading);
criterion_main!(benches);
