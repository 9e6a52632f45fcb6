//! Shared synthetic-data helpers for the integration tests.
#![allow(dead_code)]

use ekf::RadarPoint;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Quantise a Doppler to its bin, as the mmw demo does (no interpolation).
pub fn quantise(v: f64, res: f64) -> f64 {
    (v / res).round() * res
}

/// A static point's Doppler for a radar moving at `v_radar` (radar frame: x boresight, y left).
pub fn static_doppler(p: &RadarPoint, v_radar: [f64; 2]) -> f64 {
    let [x, y, z] = p.position_radar_m();
    let r = (x * x + y * y + z * z).sqrt();
    -(x / r * v_radar[0] + y / r * v_radar[1])
}

/// One synthetic frame: `n` points, a fraction of them on 1-3 moving "walkers" (clusters sharing a velocity),
/// the rest static at random azimuths within ±60° and ranges 0.5-8 m. Doppler gets Gaussian noise of
/// `noise_mps` and is quantised to `res_mps`. Returns the points and a per-point "really moving" flag.
pub fn synth_frame(
    rng: &mut ChaCha8Rng,
    v_radar: [f64; 2],
    n: usize,
    outlier_fraction: f64,
    res_mps: f64,
    noise_mps: f64,
) -> (Vec<RadarPoint>, Vec<bool>) {
    let noise = Normal::new(0.0, noise_mps).unwrap();
    let n_moving = (n as f64 * outlier_fraction).round() as usize;
    let walkers = if n_moving == 0 {
        0
    } else {
        rng.random_range(1..=3usize).min(n_moving)
    };
    // Each walker: a position and a velocity over ground (radar frame).
    let walker: Vec<([f64; 2], [f64; 2])> = (0..walkers)
        .map(|_| {
            let az: f64 = rng.random_range(-0.9..0.9);
            let range: f64 = rng.random_range(1.0..6.0);
            let speed: f64 = rng.random_range(0.6..1.5);
            let heading: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            (
                [range * az.cos(), range * az.sin()],
                [speed * heading.cos(), speed * heading.sin()],
            )
        })
        .collect();
    let mut pts = Vec::with_capacity(n);
    let mut moving = Vec::with_capacity(n);
    for i in 0..n {
        let is_moving = i < n_moving;
        let (xr, yr, v_target) = if is_moving {
            let (c, v) = walker[i % walkers];
            (
                c[0] + rng.random_range(-0.3..0.3),
                c[1] + rng.random_range(-0.3..0.3),
                v,
            )
        } else {
            let az: f64 = rng.random_range(-1.0..1.0);
            let range: f64 = rng.random_range(0.5..8.0);
            (range * az.cos(), range * az.sin(), [0.0, 0.0])
        };
        let z: f64 = rng.random_range(-0.3..0.3);
        let p = RadarPoint {
            x_m: -yr as f32,
            y_m: xr as f32,
            z_m: z as f32,
            doppler_mps: 0.0,
            snr_db: 12.0,
        };
        let rel = [v_radar[0] - v_target[0], v_radar[1] - v_target[1]];
        let d = quantise(static_doppler(&p, rel) + noise.sample(rng), res_mps);
        pts.push(RadarPoint {
            doppler_mps: d as f32,
            ..p
        });
        moving.push(is_moving);
    }
    (pts, moving)
}

/// Two-sided 95 % bounds of a chi-square variable with `k` degrees of freedom (Wilson-Hilferty).
pub fn chi2_95_bounds(k: f64) -> (f64, f64) {
    let z = 1.959_963_984_540_054;
    let f = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
    (f(-z), f(z))
}
