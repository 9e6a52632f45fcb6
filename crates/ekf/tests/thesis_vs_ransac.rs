//! The thesis's boresight-mean ego-velocity vs RANSAC on the same simulated run with moving outliers, alone and
//! inside the full pipeline (ego-velocity → body velocity → EKF with the IMU).

mod common;

use common::synth_frame;
use ekf::{EgoVelocityConfig, EgoVelocityEstimator, Ekf, EkfConfig, Mount, wrap_angle_rad};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Body twist (forward m/s, yaw rate rad/s) at time `t_s` of the course: straight, a 90° turn in place,
/// straight, a left arc, straight.
fn twist(t_s: f64) -> (f64, f64) {
    match t_s {
        t if t < 10.0 => (0.25, 0.0),
        t if t < 10.0 + std::f64::consts::PI => (0.0, 0.5),
        t if t < 20.0 + std::f64::consts::PI => (0.25, 0.0),
        t if t < 30.0 + std::f64::consts::PI => (0.2, 0.15),
        _ => (0.25, 0.0),
    }
}

struct Result {
    forward_rms_mps: f64,
    lateral_rms_mps: f64,
    frames_without_estimate: usize,
    final_position_error_m: f64,
    rms_position_error_m: f64,
}

fn run(thesis: bool) -> Result {
    let mount = Mount {
        x_m: 0.1,
        y_m: 0.0,
        yaw_rad: 0.0,
    };
    let (ego_cfg, ekf_cfg) = if thesis {
        (EgoVelocityConfig::thesis(), EkfConfig::thesis())
    } else {
        (EgoVelocityConfig::default(), EkfConfig::default())
    };
    let mut ego = EgoVelocityEstimator::new(ego_cfg).unwrap();
    let mut ekf = Ekf::new(ekf_cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(77); // same world for both methods
    let mut imu_rng = ChaCha8Rng::seed_from_u64(78);
    let n = Normal::new(0.0, 1.0).unwrap();
    let (sigma_yaw, sigma_rate) = (0.01, 0.01);
    let yaw0_abs = -2.0;
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    let (mut fwd_sq, mut lat_sq, mut n_est, mut missing) = (0.0, 0.0, 0usize, 0usize);
    let (mut pos_sq, mut n_pos) = (0.0, 0usize);
    let duration_s = 40.0 + std::f64::consts::PI;
    let steps = (duration_s * 100.0) as u64;
    ekf.update_yaw(0, yaw0_abs, sigma_yaw * sigma_yaw).unwrap();
    for k in 1..=steps {
        let t_ns = k * 10_000_000;
        let t_s = k as f64 * 0.01;
        let (v, w) = twist(t_s);
        // Truth (exact arc).
        let half = 0.5 * w * 0.01;
        let sinc = if half.abs() < 1e-9 { 1.0 } else { half.sin() / half };
        x += sinc * v * (yaw + half).cos() * 0.01;
        y += sinc * v * (yaw + half).sin() * 0.01;
        yaw += w * 0.01;
        let gyro = w + sigma_rate * n.sample(&mut imu_rng);
        let imu_yaw = wrap_angle_rad(yaw0_abs + yaw + sigma_yaw * n.sample(&mut imu_rng));
        ekf.predict_to(t_ns);
        if thesis {
            // The thesis's BNO055 node: about 10 Hz, orientation variance 2 rad², gyro variance 1.
            if k % 10 == 0 {
                ekf.update_yaw_rate(t_ns, gyro, 1.0).unwrap();
                ekf.update_yaw(t_ns, imu_yaw, 2.0).unwrap();
            }
        } else {
            ekf.update_yaw_rate(t_ns, gyro, sigma_rate * sigma_rate).unwrap();
            ekf.update_yaw(t_ns, imu_yaw, sigma_yaw * sigma_yaw).unwrap();
        }
        if k % 7 == 0 {
            // Radar frame: the radar's velocity over ground includes the lever arm ω × l.
            let v_radar = [v - w * mount.y_m, w * mount.x_m];
            let (pts, _) = synth_frame(&mut rng, v_radar, 100, 0.3, 0.15, 0.05);
            match ego.estimate(&pts, k) {
                Ok(e) => {
                    let body = e.to_body(gyro, &mount);
                    fwd_sq += (body.velocity_mps[0] - v).powi(2);
                    lat_sq += body.velocity_mps[1].powi(2);
                    n_est += 1;
                    if thesis {
                        // The thesis published the mean with an all-zero covariance (robot_localization: 1e-9).
                        ekf.update_body_velocity(t_ns, [body.velocity_mps[0], 0.0], [[0.0; 2]; 2])
                            .unwrap();
                    } else {
                        ekf.update_body_velocity(t_ns, body.velocity_mps, body.covariance_m2ps2)
                            .unwrap();
                    }
                }
                Err(_) => missing += 1,
            }
        }
        if k % 10 == 0 {
            let p = ekf.pose();
            pos_sq += (p.x_m - x).powi(2) + (p.y_m - y).powi(2);
            n_pos += 1;
        }
    }
    let p = ekf.pose();
    Result {
        forward_rms_mps: (fwd_sq / n_est as f64).sqrt(),
        lateral_rms_mps: (lat_sq / n_est as f64).sqrt(),
        frames_without_estimate: missing,
        final_position_error_m: ((p.x_m - x).powi(2) + (p.y_m - y).powi(2)).sqrt(),
        rms_position_error_m: (pos_sq / n_pos as f64).sqrt(),
    }
}

#[test]
fn ransac_beats_the_thesis_method_on_a_run_with_30_percent_movers() {
    let ransac = run(false);
    let thesis = run(true);
    for (name, r) in [
        ("ransac + default EKF", &ransac),
        ("thesis + thesis EKF", &thesis),
    ] {
        println!(
            "{name}: body forward rms {:.4} m/s, lateral rms {:.4} m/s, frames without estimate {}, \
             position error rms {:.3} m, final {:.3} m (course 43 s, ≈ 9.5 m)",
            r.forward_rms_mps,
            r.lateral_rms_mps,
            r.frames_without_estimate,
            r.rms_position_error_m,
            r.final_position_error_m
        );
    }
    assert!(
        ransac.forward_rms_mps <= 0.03,
        "ransac forward rms {}",
        ransac.forward_rms_mps
    );
    assert!(ransac.forward_rms_mps < thesis.forward_rms_mps);
    assert!(ransac.final_position_error_m < thesis.final_position_error_m);
    assert!(
        ransac.rms_position_error_m < 0.3,
        "ransac position rms {}",
        ransac.rms_position_error_m
    );
}
