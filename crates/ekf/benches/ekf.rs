//! Cost of one radar frame's ego-velocity (100 detections, 30 % movers) and one EKF predict + update.
//! A 15 Hz radar and a 100 Hz IMU cost per second: 15 × ego-velocity + 15 × body-velocity update
//! + 100 × (predict + yaw update + yaw-rate update).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ekf::{EgoVelocityConfig, EgoVelocityEstimator, Ekf, EkfConfig, RadarPoint};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn frame(rng: &mut ChaCha8Rng) -> Vec<RadarPoint> {
    let v = [0.3, 0.02];
    (0..100)
        .map(|i| {
            let az: f64 = rng.random_range(-1.0..1.0);
            let r: f64 = rng.random_range(0.5..8.0);
            let (x, y) = (r * az.cos(), r * az.sin()); // radar frame
            let mut d = -(az.cos() * v[0] + az.sin() * v[1]);
            if i % 10 < 3 {
                d += rng.random_range(-1.0..1.0); // movers
            }
            let d = (d / 0.15).round() * 0.15;
            RadarPoint {
                x_m: -y as f32,
                y_m: x as f32,
                z_m: 0.0,
                doppler_mps: d as f32,
                snr_db: 15.0,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let frames: Vec<Vec<RadarPoint>> = (0..16).map(|_| frame(&mut rng)).collect();
    let mut est = EgoVelocityEstimator::new(EgoVelocityConfig::default()).unwrap();
    let mut out = ekf::EgoVelocity::default();
    let mut k = 0u64;
    c.bench_function("ego_velocity_ransac_100_detections", |b| {
        b.iter(|| {
            k += 1;
            let f = &frames[(k % 16) as usize];
            let _ = black_box(est.estimate_into(black_box(f), k, &mut out));
        })
    });
    let mut thesis = EgoVelocityEstimator::new(EgoVelocityConfig::thesis()).unwrap();
    c.bench_function("ego_velocity_thesis_100_detections", |b| {
        b.iter(|| {
            k += 1;
            let f = &frames[(k % 16) as usize];
            let _ = black_box(thesis.estimate_into(black_box(f), k, &mut out));
        })
    });

    let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
    ekf.update_yaw(0, 0.5, 1e-4).unwrap();
    let mut t = 0u64;
    c.bench_function("ekf_predict_yaw_and_yaw_rate_updates_100hz_step", |b| {
        b.iter(|| {
            t += 10_000_000;
            ekf.predict_to(t);
            let _ = black_box(ekf.update_yaw_rate(t, 0.1, 1e-4));
            let _ = black_box(ekf.update_yaw(t, 0.5 + 0.1 * t as f64 * 1e-9, 1e-4));
        })
    });
    c.bench_function("ekf_predict_and_body_velocity_update", |b| {
        b.iter(|| {
            t += 10_000_000;
            ekf.predict_to(t);
            let _ = black_box(ekf.update_body_velocity(t, [0.3, 0.0], [[1e-3, 0.0], [0.0, 2e-3]]));
        })
    });
    // A radar velocity 100 ms late: re-runs about 30 history entries.
    c.bench_function("ekf_late_body_velocity_100ms_rerun", |b| {
        b.iter(|| {
            t += 10_000_000;
            ekf.predict_to(t);
            let _ = ekf.update_yaw_rate(t, 0.1, 1e-4);
            let _ = ekf.update_yaw(t, 0.5 + 0.1 * t as f64 * 1e-9, 1e-4);
            let _ =
                black_box(ekf.update_body_velocity(t - 100_000_000, [0.3, 0.0], [[1e-3, 0.0], [0.0, 2e-3]]));
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
