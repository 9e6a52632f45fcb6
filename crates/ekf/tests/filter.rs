//! The 2D EKF: analytic motions, wrap, gating, out-of-order handling, covariance health, NEES.

mod common;

use std::f64::consts::{PI, TAU};

use ekf::{Ekf, EkfConfig, EkfError, STATE_DIM, UpdateOutcome, wrap_angle_rad};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const IMU_DT_NS: u64 = 10_000_000; // 100 Hz
const RADAR_EVERY: u64 = 7; // ≈ 14.3 Hz

/// Feed a noise-free constant-twist motion for `duration_s`; returns the filter. The IMU yaw is reported as
/// `yaw0_abs + ω t` (wrapped), the gyro reads ω, the radar reads the body velocity.
fn drive(
    cfg: EkfConfig,
    v_forward: f64,
    v_lateral: f64,
    yaw_rate: f64,
    yaw0_abs: f64,
    duration_s: f64,
) -> Ekf {
    let mut ekf = Ekf::new(cfg).unwrap();
    let steps = (duration_s * 100.0).round() as u64;
    // Inside the frame window (default 0.5 s) the yaws are averaged into the offset, not fused.
    assert!(matches!(
        ekf.update_yaw(0, yaw0_abs, 1e-6).unwrap(),
        UpdateOutcome::FrameDefined { .. } | UpdateOutcome::FrameAveraging { samples: 1 }
    ));
    for k in 1..=steps {
        let t = k * IMU_DT_NS;
        let ts = t as f64 * 1e-9;
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, yaw_rate, 1e-6).unwrap();
        ekf.update_yaw(t, wrap_angle_rad(yaw0_abs + yaw_rate * ts), 1e-6)
            .unwrap();
        if k % RADAR_EVERY == 0 {
            ekf.update_body_velocity(t, [v_forward, v_lateral], [[1e-4, 0.0], [0.0, 1e-4]])
                .unwrap();
        }
    }
    ekf
}

fn assert_covariance_healthy(ekf: &Ekf) {
    let c = ekf.covariance();
    let m = SMatrix::<f64, STATE_DIM, STATE_DIM>::from_fn(|i, j| c[i][j]);
    assert_eq!(m, m.transpose(), "covariance not symmetric");
    let eig = m.symmetric_eigen().eigenvalues;
    assert!(eig.iter().all(|e| *e >= -1e-12), "covariance not PSD: {eig:?}");
}

#[test]
fn standing_still_stays_at_the_origin() {
    let ekf = drive(EkfConfig::default(), 0.0, 0.0, 0.0, 2.0, 20.0);
    let p = ekf.pose();
    assert!(
        p.x_m.abs() < 1e-9 && p.y_m.abs() < 1e-9 && p.yaw_rad.abs() < 1e-9,
        "{p:?}"
    );
    assert!((ekf.yaw_offset_rad().unwrap() - 2.0).abs() < 1e-12);
    let s = ekf.stats();
    assert_eq!(s.yaw.rejected + s.yaw_rate.rejected + s.body_velocity.rejected, 0);
    assert_covariance_healthy(&ekf);
}

#[test]
fn straight_run_along_the_start_heading_near_the_wrap() {
    // The IMU says -3.1 rad (just short of -π): the map's x is still the start heading.
    let ekf = drive(EkfConfig::default(), 0.5, 0.0, 0.0, -3.1, 10.0);
    let p = ekf.pose();
    // The first radar velocity arrives after 70 ms; the position-velocity correlation built up by then lets
    // that update correct x as well.
    assert!((p.x_m - 5.0).abs() < 0.01, "{p:?}");
    assert!(p.y_m.abs() < 1e-6 && p.yaw_rad.abs() < 1e-9, "{p:?}");
    assert!((ekf.state().v_forward_mps - 0.5).abs() < 1e-3);
    assert_covariance_healthy(&ekf);
}

#[test]
fn turn_in_place_crosses_the_wrap_and_returns() {
    // 0.5 rad/s for 2 full turns from an IMU yaw of 3.0: the IMU yaw wraps four times.
    let duration = 2.0 * TAU / 0.5;
    let ekf = drive(EkfConfig::default(), 0.0, 0.0, 0.5, 3.0, duration);
    let p = ekf.pose();
    assert!(p.x_m.abs() < 1e-6 && p.y_m.abs() < 1e-6, "{p:?}");
    let expected = wrap_angle_rad(0.5 * (duration * 100.0).round() / 100.0);
    assert!(
        wrap_angle_rad(p.yaw_rad - expected).abs() < 1e-4,
        "{p:?} vs {expected}"
    );
    assert!((ekf.state().yaw_rate_rps - 0.5).abs() < 1e-3);
    let s = ekf.stats();
    assert_eq!(s.yaw.rejected, 0, "wrap must not look like an outlier");
    assert_covariance_healthy(&ekf);
}

#[test]
fn constant_curvature_arc_lands_on_the_circle() {
    // v 0.4 m/s, ω 0.2 rad/s: radius 2 m; after 10 s, (R sin ωt, R (1 - cos ωt)).
    let (v, w, t) = (0.4, 0.2, 10.0);
    let r = v / w;
    let ekf = drive(EkfConfig::default(), v, 0.0, w, 0.7, t);
    let p = ekf.pose();
    let (ex, ey) = (r * (w * t).sin(), r * (1.0 - (w * t).cos()));
    // The first radar velocity arrives after 70 ms: the filter starts at rest, so it lags by ≈ v·70 ms.
    assert!(
        ((p.x_m - ex).powi(2) + (p.y_m - ey).powi(2)).sqrt() < 0.04,
        "{p:?} vs ({ex}, {ey})"
    );
    assert!((p.yaw_rad - w * t).abs() < 1e-4);
    assert_covariance_healthy(&ekf);
}

#[test]
fn arc_is_integrated_exactly_by_the_motion_model() {
    // With the state known exactly (tiny covariance, measurements fused from t = 0), pure prediction along the
    // arc must match the circle to integration round-off, however long the step.
    let cfg = EkfConfig {
        max_predict_step_s: 10.0,
        // One 5 s step: a gap the default would bridge without integrating.
        max_motion_gap_s: 0.0,
        ..EkfConfig::default()
    };
    let mut ekf = Ekf::new(cfg).unwrap();
    ekf.update_yaw(0, 0.0, 1e-9).unwrap();
    for _ in 0..50 {
        ekf.update_body_velocity(0, [0.4, 0.0], [[1e-9, 0.0], [0.0, 1e-9]])
            .unwrap();
        ekf.update_yaw_rate(0, 0.2, 1e-9).unwrap();
    }
    ekf.predict_to(5_000_000_000);
    let p = ekf.pose();
    let (ex, ey) = (2.0 * 1.0f64.sin(), 2.0 * (1.0 - 1.0f64.cos()));
    assert!((p.x_m - ex).abs() < 1e-4 && (p.y_m - ey).abs() < 1e-4, "{p:?}");
}

#[test]
fn gyro_bias_is_learnt_from_the_absolute_yaw() {
    // The first yaw defines the frame: an averaging window would integrate this large bias uncorrected.
    // With the IMU heading taken as drift-free: a heading that may drift says less of the gyro's bias.
    let mut ekf = Ekf::new(EkfConfig {
        yaw_frame_window_s: 0.0,
        imu_yaw_drift_noise_rad2ps: 0.0,
        initial_imu_yaw_drift_rate_var_rad2ps2: 0.0,
        imu_yaw_drift_rate_noise_rad2ps3: 0.0,
        ..EkfConfig::default()
    })
    .unwrap();
    let bias = 0.01; // rad/s, within the initial σ
    ekf.update_yaw(0, 1.0, 1e-4).unwrap();
    for k in 1..=6000u64 {
        let t = k * IMU_DT_NS;
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, 0.0 + bias, 1e-4).unwrap();
        ekf.update_yaw(t, 1.0, 1e-4).unwrap();
    }
    let s = ekf.state();
    assert!((s.gyro_bias_rps - bias).abs() < 1e-3, "{s:?}");
    assert!(s.yaw_rate_rps.abs() < 1e-3 && s.yaw_rad.abs() < 1e-3, "{s:?}");
}

#[test]
fn gating_rejects_a_yaw_jump_counts_it_and_forces_after_the_lockout() {
    let mut ekf = drive(EkfConfig::default(), 0.0, 0.0, 0.0, 0.0, 1.0);
    let before = ekf.state();
    let t0 = 1_000_000_000;
    let out = ekf.update_yaw(t0 + IMU_DT_NS, 1.0, 1e-4).unwrap();
    assert!(matches!(out, UpdateOutcome::Rejected { mahalanobis_sq } if mahalanobis_sq > 10.83));
    assert_eq!(ekf.state().yaw_rad, before.yaw_rad);
    assert_eq!(ekf.stats().yaw.rejected, 1);
    // A persistent offset is accepted once the lockout (1 s) has passed.
    let mut forced_at = None;
    for k in 2..=150u64 {
        let t = t0 + k * IMU_DT_NS;
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, 0.0, 1e-4).unwrap();
        if let UpdateOutcome::Forced { .. } = ekf.update_yaw(t, 1.0, 1e-4).unwrap() {
            forced_at = Some(k);
            break;
        }
    }
    assert_eq!(
        forced_at,
        Some(101),
        "forced exactly when 1 s of rejections has passed"
    );
    assert_eq!(ekf.stats().yaw.forced, 1);
    assert!(ekf.pose().yaw_rad > 0.95, "{:?}", ekf.pose());
    // ...and the next one passes the gate.
    let t = t0 + 102 * IMU_DT_NS;
    ekf.predict_to(t);
    assert!(matches!(
        ekf.update_yaw(t, 1.0, 1e-4).unwrap(),
        UpdateOutcome::Applied { .. }
    ));
    // With the gate off nothing is rejected.
    let cfg = EkfConfig {
        gating: false,
        ..EkfConfig::default()
    };
    let mut ekf = drive(cfg, 0.0, 0.0, 0.0, 0.0, 1.0);
    assert!(matches!(
        ekf.update_yaw(t0 + IMU_DT_NS, 1.0, 1e-4).unwrap(),
        UpdateOutcome::Applied { .. }
    ));
}

#[test]
fn bad_measurements_are_refused_with_the_field_named() {
    let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
    let e = ekf.update_yaw(0, f64::NAN, 1e-4).unwrap_err();
    assert!(e.to_string().contains("yaw_rad"), "{e}");
    let e = ekf
        .update_body_velocity(0, [0.1, 0.0], [[1.0, 2.0], [2.0, 1.0]])
        .unwrap_err();
    assert!(e.to_string().contains("positive definite"), "{e}");
    let e = ekf
        .update_body_velocity(0, [0.1, 0.0], [[1.0, 0.5], [0.0, 1.0]])
        .unwrap_err();
    assert!(e.to_string().contains("symmetric"), "{e}");
    let e = ekf.update_yaw_rate(0, 0.1, f64::INFINITY).unwrap_err();
    assert!(e.to_string().contains("var_rad2ps2"), "{e}");
    assert_eq!(ekf.time_ns(), None, "a refused measurement changes nothing");
    let e = Ekf::new(EkfConfig {
        min_variance: 0.0,
        ..EkfConfig::default()
    })
    .unwrap_err();
    assert!(e.to_string().contains("min_variance"), "{e}");
}

/// The calls of one simulated second, as (stamp, kind) so the same set can be fed in different orders.
#[derive(Clone, Copy, Debug)]
enum Call {
    Predict(u64),
    Rate(u64, f64),
    Yaw(u64, f64),
    Body(u64, [f64; 2]),
}

fn calls(seconds: u64) -> Vec<Call> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = Normal::new(0.0, 1.0).unwrap();
    let mut out = vec![Call::Yaw(0, 0.3)];
    for k in 1..=seconds * 100 {
        let t = k * IMU_DT_NS;
        let ts = t as f64 * 1e-9;
        let w = 0.3 * (0.5 * ts).sin();
        let yaw = 0.3 + 0.6 * (1.0 - (0.5 * ts).cos());
        out.push(Call::Predict(t));
        out.push(Call::Rate(t, w + 0.01 * n.sample(&mut rng)));
        out.push(Call::Yaw(t, wrap_angle_rad(yaw + 0.01 * n.sample(&mut rng))));
        if k % RADAR_EVERY == 0 {
            out.push(Call::Body(
                t,
                [0.3 + 0.03 * n.sample(&mut rng), 0.03 * n.sample(&mut rng)],
            ));
        }
    }
    out
}

fn feed(ekf: &mut Ekf, c: Call) -> Result<(), EkfError> {
    let cov = [[9e-4, 0.0], [0.0, 9e-4]];
    match c {
        Call::Predict(t) => ekf.predict_to(t),
        Call::Rate(t, w) => drop(ekf.update_yaw_rate(t, w, 1e-4)?),
        Call::Yaw(t, y) => drop(ekf.update_yaw(t, y, 1e-4)?),
        Call::Body(t, v) => drop(ekf.update_body_velocity(t, v, cov)?),
    }
    Ok(())
}

#[test]
fn late_radar_velocities_within_the_window_give_the_in_order_result_bit_for_bit() {
    let all = calls(10);
    let mut in_order = Ekf::new(EkfConfig::default()).unwrap();
    for c in &all {
        feed(&mut in_order, *c).unwrap();
    }
    // Deliver every radar velocity 120 ms late (after 12 later IMU samples).
    let mut late = Ekf::new(EkfConfig::default()).unwrap();
    let mut pending: Vec<(u64, Call)> = Vec::new();
    for c in &all {
        match c {
            Call::Body(t, _) => pending.push((*t + 120_000_000, *c)),
            Call::Predict(t) => {
                feed(&mut late, *c).unwrap();
                let (due, keep): (Vec<_>, Vec<_>) = pending.into_iter().partition(|(d, _)| *d <= *t);
                pending = keep;
                for (_, b) in due {
                    feed(&mut late, b).unwrap();
                }
            }
            _ => feed(&mut late, *c).unwrap(),
        }
    }
    for (_, b) in pending {
        feed(&mut late, b).unwrap();
    }
    assert!(late.stats().out_of_order > 100);
    assert_eq!(late.state_vector(), in_order.state_vector());
    assert_eq!(late.covariance(), in_order.covariance());
    assert_eq!(late.stats().body_velocity, in_order.stats().body_velocity);
}

#[test]
fn too_old_measurements_are_refused_and_change_nothing() {
    let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
    for c in calls(2) {
        feed(&mut ekf, c).unwrap();
    }
    let before = (ekf.state_vector(), ekf.covariance());
    let now = ekf.time_ns().unwrap();
    let e = ekf
        .update_body_velocity(now - 300_000_000, [0.3, 0.0], [[1e-3, 0.0], [0.0, 1e-3]])
        .unwrap_err();
    assert!(
        matches!(
            e,
            EkfError::TooOld {
                late_ns: 300_000_000,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!((ekf.state_vector(), ekf.covariance()), before);
    assert_eq!(ekf.stats().too_old, 1);
    // An old predict is ignored and counted.
    ekf.predict_to(now - 5);
    assert_eq!(ekf.stats().late_predictions, 1);
}

/// The thesis preset keeps no history (robot_localization's `history_length` 0) and, like
/// robot_localization without `smooth_lagged_data`, applies a late measurement correct-only: at the filter
/// time, without a prediction, instead of refusing it.
#[test]
fn thesis_applies_late_measurements_correct_only() {
    let mut thesis = Ekf::new(EkfConfig::thesis()).unwrap();
    for c in calls(1) {
        feed(&mut thesis, c).unwrap();
    }
    let now = thesis.time_ns().unwrap();
    let v_before = thesis.state().v_forward_mps;
    let outcome = thesis
        .update_body_velocity(now - 40_000_000, [v_before + 0.2, 0.0], [[1e-9, 0.0], [0.0, 1e6]])
        .unwrap();
    assert!(matches!(outcome, UpdateOutcome::Applied { .. }), "{outcome:?}");
    assert_eq!(thesis.time_ns(), Some(now), "no prediction, no rewind");
    assert!((thesis.state().v_forward_mps - (v_before + 0.2)).abs() < 1e-3);
    assert_eq!(thesis.stats().late_corrections, 1);
    assert_eq!(thesis.stats().too_old, 0);
}

/// A differential drive does not slide sideways: with the nonholonomic prior a noisy radar lateral velocity
/// is pulled to ~0, without it the filter follows the radar.
#[test]
fn nonholonomic_prior_pulls_lateral_velocity_to_zero() {
    let run = |sigma: f64| {
        let cfg = EkfConfig {
            nonholonomic_lateral_sigma_mps: sigma,
            ..EkfConfig::default()
        };
        let mut ekf = Ekf::new(cfg).unwrap();
        ekf.update_yaw(0, 0.0, 1e-6).unwrap();
        for k in 1..=200u64 {
            let t = k * IMU_DT_NS;
            ekf.predict_to(t);
            ekf.update_yaw_rate(t, 0.0, 1e-6).unwrap();
            if k % RADAR_EVERY == 0 {
                // A radar whose lateral component is biased by 4 cm/s (sigma 3 cm/s).
                ekf.update_body_velocity(t, [0.15, 0.04], [[1e-4, 0.0], [0.0, 9e-4]])
                    .unwrap();
            }
        }
        ekf.state()
    };
    let with = run(0.01);
    let without = run(0.0);
    assert!(without.v_lateral_mps > 0.035, "{without:?}");
    assert!(with.v_lateral_mps.abs() < 0.01, "{with:?}");
    assert!((with.v_forward_mps - 0.15).abs() < 0.005, "{with:?}");
    assert!(with.y_m.abs() < 0.3 * without.y_m.abs(), "{with:?} {without:?}");
    // A negative sigma is a config error naming the field.
    let bad = EkfConfig {
        nonholonomic_lateral_sigma_mps: -1.0,
        ..EkfConfig::default()
    };
    assert!(matches!(
        Ekf::new(bad),
        Err(EkfError::InvalidConfig {
            field: "nonholonomic_lateral_sigma_mps",
            ..
        })
    ));
}

#[test]
fn configs_round_trip_through_toml() {
    for cfg in [EkfConfig::default(), EkfConfig::thesis()] {
        let text = toml::to_string(&cfg).unwrap();
        let back: EkfConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
    }
    let partial: EkfConfig = toml::from_str("out_of_order_window_ns = 100000000").unwrap();
    assert_eq!(partial.yaw_gate_chi2, 10.83);
    assert!(!toml::from_str::<EkfConfig>("gating = false").unwrap().gating);
    assert!(toml::from_str::<EkfConfig>("yaw_gate = 3.0").is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]
    /// Any sequence of valid (even wild) measurements keeps P symmetric PSD and the yaw wrapped.
    #[test]
    fn covariance_stays_symmetric_psd(ops in prop::collection::vec((0u8..4, -10.0f64..10.0, -9.0f64..1.0), 1..200)) {
        let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
        let mut t = 0u64;
        for (kind, value, log_var) in ops {
            let var = 10f64.powf(log_var);
            t += 7_000_000;
            match kind {
                0 => ekf.predict_to(t),
                1 => { ekf.update_yaw(t, value, var).unwrap(); }
                2 => { ekf.update_yaw_rate(t, value, var).unwrap(); }
                _ => { ekf.update_body_velocity(t, [value, -value * 0.3], [[var, 0.0], [0.0, 2.0 * var]]).unwrap(); }
            }
            let yaw = ekf.pose().yaw_rad;
            prop_assert!(yaw > -PI - 1e-12 && yaw <= PI + 1e-12);
        }
        let c = ekf.covariance();
        let m = SMatrix::<f64, STATE_DIM, STATE_DIM>::from_fn(|i, j| c[i][j]);
        prop_assert_eq!(m, m.transpose());
        let eig = m.symmetric_eigen().eigenvalues;
        let scale = eig.iter().fold(1.0f64, |a, e| a.max(e.abs()));
        prop_assert!(eig.iter().all(|e| *e >= -1e-9 * scale), "{:?}", eig);
    }
}

/// Monte-Carlo consistency: truth drawn from the filter's own process model (default config), noisy
/// measurements at 100 Hz (yaw, gyro) and 14 Hz (radar body velocity). The average NEES over the runs must sit
/// inside its two-sided 95 % chi-square bounds at nearly every sample time.
#[test]
fn nees_is_within_its_95_percent_bounds() {
    // The truth here follows the process model, lateral velocity random walk included, so the
    // nonholonomic prior (a differential drive's "no sideways slip") does not hold and is off.
    // The first yaw defines the frame, so the filter's yaw variance starts at that measurement's.
    // The truth draws the turn's drift at every step, as the process model does; the filter's default gives
    // it when the turn ends (a deliberate delay, tested on its own), so here it is given at every step too.
    // The truth's drift has a rate from the start; the default lets the rate drive the drift only from the
    // first walls' heading on (tested on its own), and no walls' heading is fused here.
    let cfg = EkfConfig {
        nonholonomic_lateral_sigma_mps: 0.0,
        yaw_frame_window_s: 0.0,
        imu_turn_end_rate_rps: 0.0,
        imu_drift_rate_waits_for_walls: false,
        ..EkfConfig::default()
    };
    nees_run(cfg.clone());
    nees_run(EkfConfig { gating: false, ..cfg });
}

fn nees_run(cfg: EkfConfig) {
    // 15 s per run so the test stays quick in debug builds.
    let runs = 50;
    let seconds = 15u64;
    let rate_hz = 100u64;
    let imu_dt_ns = 1_000_000_000 / rate_hz;
    let sample_every = 10u64; // 10 Hz NEES samples
    let radar_every = RADAR_EVERY; // ≈ 14 Hz
    let (sigma_yaw, sigma_rate, sigma_vf, sigma_vl) = (0.01, 0.02, 0.03, 0.05);
    let n = Normal::new(0.0, 1.0).unwrap();
    let samples = (seconds * rate_hz / sample_every) as usize;
    let mut nees_sum = vec![0.0; samples];
    let mut nees_pose_sum = vec![0.0; samples];
    let mut per_state = [0.0; STATE_DIM];
    let q = [
        cfg.position_noise_m2ps,
        cfg.position_noise_m2ps,
        cfg.yaw_noise_rad2ps,
        cfg.forward_velocity_noise_m2ps3,
        cfg.lateral_velocity_noise_m2ps3,
        cfg.yaw_rate_noise_rad2ps3,
        cfg.gyro_bias_noise_rad2ps3,
        cfg.imu_yaw_drift_noise_rad2ps,
        cfg.imu_yaw_drift_rate_noise_rad2ps3,
    ];
    let p0 = [
        cfg.initial_position_var_m2,
        cfg.initial_position_var_m2,
        0.0,
        cfg.initial_velocity_var_m2ps2,
        cfg.initial_velocity_var_m2ps2,
        cfg.initial_yaw_rate_var_rad2ps2,
        cfg.initial_gyro_bias_var_rad2ps2,
        cfg.initial_imu_yaw_drift_var_rad2,
        cfg.initial_imu_yaw_drift_rate_var_rad2ps2,
    ];
    for run in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + run);
        // Truth in the IMU's absolute frame; body velocities; start heading 2.5 rad so yaw wraps.
        let mut x: [f64; STATE_DIM] = std::array::from_fn(|i| p0[i].sqrt() * n.sample(&mut rng));
        x[2] = 2.5;
        let mut ekf = Ekf::new(cfg.clone()).unwrap();
        ekf.update_yaw(
            0,
            wrap_angle_rad(x[2] + sigma_yaw * n.sample(&mut rng)),
            sigma_yaw.powi(2),
        )
        .unwrap();
        let offset = ekf.yaw_offset_rad().unwrap();
        let dt = 1.0 / rate_hz as f64;
        for k in 1..=seconds * rate_hz {
            // Truth step: the same exact-arc model, then white noise of covariance Q·dt.
            let half = 0.5 * x[5] * dt;
            let sinc = if half.abs() < 1e-6 { 1.0 } else { half.sin() / half };
            let (s, c) = (x[2] + half).sin_cos();
            x[0] += sinc * (x[3] * c - x[4] * s) * dt;
            x[1] += sinc * (x[3] * s + x[4] * c) * dt;
            x[2] += x[5] * dt;
            x[7] += x[8] * dt;
            for i in 0..STATE_DIM {
                x[i] += (q[i] * dt).sqrt() * n.sample(&mut rng);
            }
            // The drift's share of every turn (a gyro's scale error), as the filter models it.
            x[7] += (cfg.imu_yaw_drift_per_turn_rad2prad * (x[5] * dt).abs()).sqrt() * n.sample(&mut rng);
            let t = k * imu_dt_ns;
            ekf.predict_to(t);
            ekf.update_yaw_rate(
                t,
                x[5] + x[6] + sigma_rate * n.sample(&mut rng),
                sigma_rate.powi(2),
            )
            .unwrap();
            // The IMU's heading carries its drift.
            ekf.update_yaw(
                t,
                wrap_angle_rad(x[2] + x[7] + sigma_yaw * n.sample(&mut rng)),
                sigma_yaw.powi(2),
            )
            .unwrap();
            if k % radar_every == 0 {
                let v = [
                    x[3] + sigma_vf * n.sample(&mut rng),
                    x[4] + sigma_vl * n.sample(&mut rng),
                ];
                ekf.update_body_velocity(t, v, [[sigma_vf.powi(2), 0.0], [0.0, sigma_vl.powi(2)]])
                    .unwrap();
            }
            if k % sample_every == 0 {
                // Truth in the filter's map frame: rotate by the offset the filter chose.
                let (so, co) = offset.sin_cos();
                let truth = [
                    co * x[0] + so * x[1],
                    -so * x[0] + co * x[1],
                    wrap_angle_rad(x[2] - offset),
                    x[3],
                    x[4],
                    x[5],
                    x[6],
                    x[7],
                    x[8],
                ];
                let est = ekf.state_vector();
                let mut e = SVector::<f64, STATE_DIM>::from_fn(|i, _| est[i] - truth[i]);
                e[2] = wrap_angle_rad(e[2]);
                let c = ekf.covariance();
                let p = SMatrix::<f64, STATE_DIM, STATE_DIM>::from_fn(|i, j| c[i][j]);
                let nees = (e.transpose() * p.try_inverse().unwrap() * e)[(0, 0)];
                let ep = e.fixed_rows::<3>(0).into_owned();
                let pp = p.fixed_view::<3, 3>(0, 0).into_owned();
                let nees_pose = (ep.transpose() * pp.try_inverse().unwrap() * ep)[(0, 0)];
                let idx = (k / sample_every - 1) as usize;
                nees_sum[idx] += nees;
                if k == seconds * rate_hz {
                    for (i, acc) in per_state.iter_mut().enumerate() {
                        *acc += e[i] * e[i] / p[(i, i)];
                    }
                }
                nees_pose_sum[idx] += nees_pose;
            }
        }
    }
    let report = |name: &str, sums: &[f64], dim: f64| -> f64 {
        let (lo, hi) = common::chi2_95_bounds(dim * runs as f64);
        let (lo, hi) = (lo / runs as f64, hi / runs as f64);
        let avg: Vec<f64> = sums.iter().map(|s| s / runs as f64).collect();
        let inside = avg.iter().filter(|a| **a >= lo && **a <= hi).count() as f64 / avg.len() as f64;
        let mean = avg.iter().sum::<f64>() / avg.len() as f64;
        let max = avg.iter().cloned().fold(0.0, f64::max);
        println!(
            "NEES {name}: {runs} runs x {} samples, mean {mean:.3} (dim {dim}), max {max:.3}, 95 % bounds \
             [{lo:.3}, {hi:.3}], inside {:.1} %",
            avg.len(),
            inside * 100.0
        );
        inside
    };
    println!(
        "gating {}: per-state e²/σ² at the end (ideal 1): {:.2?}",
        cfg.gating,
        per_state.map(|v| v / runs as f64)
    );
    let inside_full = report("full-state", &nees_sum, STATE_DIM as f64);
    let inside_pose = report("pose x,y,yaw", &nees_pose_sum, 3.0);
    assert!(
        inside_full >= 0.9,
        "full-state NEES inside its bounds only {inside_full}"
    );
    assert!(
        inside_pose >= 0.9,
        "pose NEES inside its bounds only {inside_pose}"
    );
}

#[test]
fn a_huge_time_gap_stays_finite_and_bounded_in_work() {
    let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
    ekf.update_yaw(0, 0.0, 1e-4).unwrap();
    ekf.update_body_velocity(0, [0.2, 0.0], [[1e-4, 0.0], [0.0, 1e-4]])
        .unwrap();
    ekf.predict_to(3_600_000_000_000); // one hour without data
    assert!(ekf.state_vector().iter().all(|v| v.is_finite()));
    assert!(ekf.covariance().iter().flatten().all(|v| v.is_finite()));
    assert_covariance_healthy(&ekf);
    // The filter still takes measurements afterwards.
    let t = 3_600_010_000_000;
    assert!(
        ekf.update_body_velocity(t, [0.2, 0.0], [[1e-4, 0.0], [0.0, 1e-4]])
            .is_ok()
    );
}

#[test]
fn a_map_pose_pulls_the_position_and_yaw_and_shrinks_their_variance() {
    // Drive 10 s at 0.5 m/s with the radar reading 4 % fast: the position runs 0.2 m ahead.
    let mut ekf = drive(EkfConfig::default(), 0.52, 0.0, 0.0, 0.0, 10.0);
    let before = ekf.pose();
    let var_before = ekf.covariance()[0][0];
    assert!((before.x_m - 5.2).abs() < 0.05, "{before:?}");
    let t = 1000 * IMU_DT_NS + 1;
    let cov = [
        [0.02f64.powi(2), 0.0, 0.0],
        [0.0, 0.02f64.powi(2), 0.0],
        [0.0, 0.0, 1e-4],
    ];
    let outcome = ekf.update_pose(t, [before.x_m - 0.05, 0.01, 0.005], cov).unwrap();
    assert!(matches!(outcome, UpdateOutcome::Applied { .. }), "{outcome:?}");
    let after = ekf.pose();
    assert!(after.x_m < before.x_m - 0.01, "{after:?}");
    assert!(after.y_m > 0.0 && after.yaw_rad > 0.0, "{after:?}");
    assert!(ekf.covariance()[0][0] < var_before);
    assert_eq!(ekf.stats().pose.applied, 1);
    assert_covariance_healthy(&ekf);
    // A yaw across ±π is an innovation of a few milliradians, not of 2π.
    let mut e2 = drive(EkfConfig::default(), 0.0, 0.0, 0.0, 0.0, 1.0);
    let p = e2.pose();
    let outcome = e2
        .update_pose(101 * IMU_DT_NS, [p.x_m, p.y_m, p.yaw_rad - TAU + 0.002], cov)
        .unwrap();
    assert!(matches!(outcome, UpdateOutcome::Applied { .. }), "{outcome:?}");
    assert!(e2.pose().yaw_rad.abs() < 0.003, "{:?}", e2.pose());
}

#[test]
fn a_bad_map_pose_is_refused_or_gated() {
    let mut ekf = drive(EkfConfig::default(), 0.3, 0.0, 0.0, 0.0, 2.0);
    let t = 201 * IMU_DT_NS;
    let cov = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]];
    assert!(matches!(
        ekf.update_pose(t, [f64::NAN, 0.0, 0.0], cov),
        Err(EkfError::InvalidMeasurement { field: "pose", .. })
    ));
    let asym = [[1e-4, 1e-5, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]];
    assert!(matches!(
        ekf.update_pose(t, [0.0, 0.0, 0.0], asym),
        Err(EkfError::InvalidMeasurement {
            reason: "not symmetric",
            ..
        })
    ));
    let indefinite = [[1e-4, 1.0, 0.0], [1.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]];
    assert!(matches!(
        ekf.update_pose(t, [0.0, 0.0, 0.0], indefinite),
        Err(EkfError::InvalidMeasurement {
            reason: "not positive definite",
            ..
        })
    ));
    // 5 m away with a 1 cm sigma: far outside the 3-DOF gate.
    let p = ekf.pose();
    let outcome = ekf.update_pose(t, [p.x_m + 5.0, p.y_m, p.yaw_rad], cov).unwrap();
    assert!(matches!(outcome, UpdateOutcome::Rejected { .. }), "{outcome:?}");
    assert_eq!(ekf.stats().pose.rejected, 1);
}

/// Two recorded runs replayed back to back, or a daemon restarted: hours without an input. The first
/// `max_motion_gap_s` of the gap are dead-reckoned; after that the motion is unknown, so the filter holds the
/// pose instead of integrating a stale twist over hours.
#[test]
fn a_long_gap_is_dead_reckoned_briefly_then_the_pose_is_held() {
    let t5 = 5 * 1_000_000_000;
    let run = |max_motion_gap_s: f64, gap_s: u64| {
        let cfg = EkfConfig {
            max_motion_gap_s,
            ..EkfConfig::default()
        };
        // 5 s at 0.1 m/s turning at 0.02 rad/s, then nothing.
        let mut ekf = drive(cfg, 0.1, 0.0, 0.02, 0.0, 5.0);
        ekf.predict_to(t5 + gap_s * 1_000_000_000);
        ekf
    };
    // What 2 s of dead reckoning gives.
    let reckoned = run(0.0, 2);
    let (r, p_r) = (reckoned.pose(), reckoned.covariance());
    let ekf = run(2.0, 7200);
    let after = ekf.pose();
    assert!(
        (after.x_m - r.x_m).abs() < 1e-9
            && (after.y_m - r.y_m).abs() < 1e-9
            && (after.yaw_rad - r.yaw_rad).abs() < 1e-9,
        "{after:?} vs {r:?}"
    );
    let st = ekf.state();
    assert_eq!(
        (st.v_forward_mps, st.v_lateral_mps, st.yaw_rate_rps),
        (0.0, 0.0, 0.0)
    );
    let p = ekf.covariance();
    // The pose's variance grew by the process noise of the rest of the gap (1e-4 m²/s, 1e-5 rad²/s).
    assert!((p[0][0] - p_r[0][0] - 1e-4 * 7198.0).abs() < 1e-6, "{}", p[0][0]);
    assert!((p[2][2] - p_r[2][2] - 1e-5 * 7198.0).abs() < 1e-6, "{}", p[2][2]);
    assert_eq!(ekf.stats().gaps, 1);
    assert_covariance_healthy(&ekf);
    // Integrating the whole gap instead: 0.02 rad/s for two hours is 144 rad of turning, and the pose runs off.
    let ekf = run(0.0, 7200);
    assert!(
        (ekf.pose().x_m - r.x_m).abs() > 1.0 || (ekf.pose().y_m - r.y_m).abs() > 1.0,
        "{:?}",
        ekf.pose()
    );
    assert_eq!(ekf.stats().gaps, 0);
    // A 1 s pause is integrated as usual.
    let short = run(2.0, 1);
    assert_eq!(short.stats().gaps, 0);
    assert_eq!(short.pose(), run(0.0, 1).pose());
}

/// `Ekf::new` refuses each bad value of one field, naming it.
fn assert_refused(field: &str, set: impl Fn(&mut EkfConfig, f64), bad: &[f64]) {
    for &v in bad {
        let mut cfg = EkfConfig::default();
        set(&mut cfg, v);
        assert!(
            matches!(Ekf::new(cfg), Err(EkfError::InvalidConfig { field: f, .. }) if f == field),
            "{field} = {v}"
        );
    }
}

#[test]
fn the_gap_and_frame_window_durations_must_be_finite_and_not_negative() {
    let bad = [-0.1, f64::NAN, f64::INFINITY];
    assert_refused("max_motion_gap_s", |c, v| c.max_motion_gap_s = v, &bad);
    assert_refused("yaw_frame_window_s", |c, v| c.yaw_frame_window_s = v, &bad);
}

#[test]
fn the_frame_offset_is_the_mean_of_the_window_and_nothing_is_fused_inside_it() {
    let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
    let yaw_abs = 2.0;
    // Alternating ±0.01 rad about 2.0 rad: the first sample alone would be 0.01 rad off.
    let noise = |k: u64| if k.is_multiple_of(2) { 0.01 } else { -0.01 };
    let mut last = None;
    for k in 0..=50u64 {
        let t = k * IMU_DT_NS;
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, 0.0, 1e-6).unwrap();
        let out = ekf.update_yaw(t, yaw_abs + noise(k), 1e-4).unwrap();
        if k < 50 {
            assert_eq!(
                out,
                UpdateOutcome::FrameAveraging {
                    samples: k as u32 + 1
                },
                "k {k}"
            );
            assert_eq!(ekf.yaw_offset_rad(), None);
            assert_eq!(ekf.state().yaw_rad, 0.0, "k {k}: nothing fused inside the window");
        }
        last = Some(out);
    }
    // 51 samples (the 50 of the window and the one that closed it): the mean is off by 0.01/51.
    let Some(UpdateOutcome::FrameDefined { yaw_offset_rad }) = last else {
        panic!("{last:?}");
    };
    assert!((yaw_offset_rad - yaw_abs).abs() < 3e-4, "{yaw_offset_rad}");
    assert_eq!(ekf.yaw_offset_rad(), Some(yaw_offset_rad));
    assert_eq!(ekf.stats().yaw.applied, 0);
    // From then on the yaws are fused.
    ekf.predict_to(51 * IMU_DT_NS);
    let out = ekf.update_yaw(51 * IMU_DT_NS, yaw_abs, 1e-4).unwrap();
    assert!(matches!(out, UpdateOutcome::Applied { .. }), "{out:?}");
}

#[test]
fn the_frame_window_cuts_the_heading_error_left_by_the_first_yaw() {
    // Standing still for 3 s, IMU yaw with the BNO055's 0.2° of white noise: the map's heading error at the
    // end is what the frame's offset got wrong. Over 40 seeds, the RMS error with the 0.5 s window must be
    // well under the first-sample one.
    let sigma = 0.2f64.to_radians();
    let rms = |window_s: f64| {
        let mut sum_sq = 0.0;
        for seed in 0..40u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let n = Normal::new(0.0, sigma).unwrap();
            let mut ekf = Ekf::new(EkfConfig {
                yaw_frame_window_s: window_s,
                ..EkfConfig::default()
            })
            .unwrap();
            for k in 0..=300u64 {
                let t = k * IMU_DT_NS;
                ekf.predict_to(t);
                ekf.update_yaw_rate(t, 0.0, 1e-5).unwrap();
                ekf.update_yaw(t, 0.7 + n.sample(&mut rng), 3e-4).unwrap();
            }
            sum_sq += ekf.state().yaw_rad.powi(2);
        }
        (sum_sq / 40.0).sqrt()
    };
    let (first, window) = (rms(0.0), rms(0.5));
    assert!(first > 0.5 * sigma, "first-sample RMS {first} rad");
    assert!(
        window < 0.4 * first,
        "window RMS {window} rad vs first-sample {first} rad"
    );
}

#[test]
fn a_map_pose_inside_the_frame_window_does_not_move_the_frame() {
    // Standing still, IMU yaw exactly 1.0 rad; a map pose 0.01 rad off arrives inside the window. The
    // offset is measured against the state's yaw less that shift, so it stays 1.0, and the yaws fused
    // after the window pull the state back to 0.
    let mut ekf = Ekf::new(EkfConfig::default()).unwrap();
    let mut offset = None;
    for k in 0..=300u64 {
        let t = k * IMU_DT_NS;
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, 0.0, 1e-6).unwrap();
        if k == 20 {
            let cov = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-6]];
            ekf.update_pose(t, [0.0, 0.0, 0.01], cov).unwrap();
            assert!(ekf.state().yaw_rad > 0.005, "{:?}", ekf.state());
        }
        if let UpdateOutcome::FrameDefined { yaw_offset_rad } = ekf.update_yaw(t, 1.0, 1e-4).unwrap() {
            offset = Some(yaw_offset_rad);
        }
    }
    let offset = offset.expect("the window closed");
    // Against the state's yaw, the 31 samples after the shift would put the offset 0.006 rad off.
    assert!((offset - 1.0).abs() < 1e-3, "offset {offset}");
    assert!(ekf.state().yaw_rad.abs() < 1e-3, "{:?}", ekf.state());
}

/// Fuses a map pose (a scan match) at the filter's position and `yaw_rad`, σ 1 cm and 0.5°: the answer is
/// the filter's to gate.
fn map_pose_at_yaw(ekf: &mut Ekf, t: u64, yaw_rad: f64) -> Result<UpdateOutcome, EkfError> {
    let p = ekf.pose();
    let var = 0.5f64.to_radians().powi(2);
    ekf.update_pose(
        t,
        [p.x_m, p.y_m, yaw_rad],
        [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, var]],
    )
}

/// Two minutes at the IMU rate (100 Hz) of a robot standing still whose IMU heading drifts by `drift_rps`
/// (its yaw and its gyro both), with `each(ekf, k, t)` after every sample.
fn drifting_imu(cfg: EkfConfig, drift_rps: f64, mut each: impl FnMut(&mut Ekf, u64, u64)) -> Ekf {
    let mut ekf = Ekf::new(EkfConfig {
        yaw_frame_window_s: 0.0,
        ..cfg
    })
    .unwrap();
    ekf.update_yaw(0, 0.0, 3e-4).unwrap();
    for k in 1..=12_000u64 {
        let t = k * IMU_DT_NS;
        let t_s = t as f64 * 1e-9;
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, drift_rps, 1e-4).unwrap();
        ekf.update_yaw(t, drift_rps * t_s, 3e-4).unwrap();
        each(&mut ekf, k, t);
    }
    ekf
}

/// The IMU's heading drifts by 2°/min while a map-pose source (a scan match, σ 0.5°, 2 Hz) sees the true
/// heading: after two minutes the filter's yaw follows the map pose and the drift state holds the IMU's
/// drift; with the drift state off the yaw is pulled along by the IMU. A 90° turn in place over 3 s with no
/// map pose is still carried by the IMU (drift on).
#[test]
fn the_imu_heading_drift_is_taken_out_by_map_poses_and_turns_stay_with_the_imu() {
    let drift_rps = (2.0f64 / 60.0).to_radians();
    let run = |cfg: EkfConfig| {
        drifting_imu(cfg, drift_rps, |ekf, k, t| {
            if k % 50 == 0 {
                map_pose_at_yaw(ekf, t, 0.0).unwrap();
            }
        })
    };
    let with = run(EkfConfig::default());
    let without = run(EkfConfig {
        imu_yaw_drift_noise_rad2ps: 0.0,
        imu_yaw_drift_per_turn_rad2prad: 0.0,
        initial_imu_yaw_drift_rate_var_rad2ps2: 0.0,
        imu_yaw_drift_rate_noise_rad2ps3: 0.0,
        ..EkfConfig::default()
    });
    let imu_drift_rad = drift_rps * 120.0; // 4°
    let (yaw_with, yaw_without) = (with.state().yaw_rad, without.state().yaw_rad);
    assert!(
        yaw_with.abs() < 0.25 * imu_drift_rad,
        "with the drift state the yaw is {:.2}° off the map's",
        yaw_with.to_degrees()
    );
    assert!(
        yaw_without.abs() > 0.5 * imu_drift_rad,
        "without it the IMU pulls the yaw: {:.2}°",
        yaw_without.to_degrees()
    );
    assert!(
        (with.state().imu_yaw_drift_rad - imu_drift_rad).abs() < 0.25 * imu_drift_rad,
        "{:?}",
        with.state()
    );
    // The turn in place: 90° in 3 s, IMU only.
    let mut ekf = with;
    let t0 = 12_000 * IMU_DT_NS;
    let rate = std::f64::consts::FRAC_PI_2 / 3.0;
    for k in 1..=300u64 {
        let t = t0 + k * IMU_DT_NS;
        let turned = rate * (k as f64 * IMU_DT_NS as f64 * 1e-9);
        ekf.predict_to(t);
        ekf.update_yaw_rate(t, rate + drift_rps, 1e-4).unwrap();
        ekf.update_yaw(t, imu_drift_rad + turned, 3e-4).unwrap();
    }
    let err = wrap_angle_rad(ekf.state().yaw_rad - std::f64::consts::FRAC_PI_2);
    assert!(
        err.abs() < 0.5f64.to_radians(),
        "after the turn: {:.2}°",
        err.to_degrees()
    );
}

/// A map yaw (the walls' direction, σ 0.5° every 1.5 s) takes out a 2°/min IMU drift as the map pose does,
/// leaves the position alone, and counts as its own source; a non-finite one is refused by name.
#[test]
fn a_map_yaw_takes_out_the_imu_drift_and_leaves_the_position() {
    let drift_rps = (2.0f64 / 60.0).to_radians();
    let mut ekf = drifting_imu(EkfConfig::default(), drift_rps, |ekf, k, t| {
        if k % 150 == 0 {
            let before = ekf.pose();
            ekf.update_map_yaw(t, 0.0, 0.5f64.to_radians().powi(2)).unwrap();
            let after = ekf.pose();
            assert_eq!((before.x_m, before.y_m), (after.x_m, after.y_m));
        }
    });
    let imu_drift_rad = drift_rps * 120.0;
    let yaw = ekf.state().yaw_rad;
    assert!(
        yaw.abs() < 0.25 * imu_drift_rad,
        "the yaw is {:.2}° off the walls'",
        yaw.to_degrees()
    );
    assert!((ekf.state().imu_yaw_drift_rad - imu_drift_rad).abs() < 0.25 * imu_drift_rad);
    let stats = ekf.stats();
    assert_eq!(
        stats.map_yaw.applied + stats.map_yaw.forced + stats.map_yaw.rejected,
        80
    );
    assert_eq!(stats.pose.applied, 0);
    let e = ekf
        .update_map_yaw(12_001 * IMU_DT_NS, f64::NAN, 1e-4)
        .unwrap_err();
    assert!(e.to_string().contains("yaw_rad"), "{e}");
}

/// A 90° turn in place whose IMU reads 1 % more (a gyro scale error: 0.9° too far), then 3 s standing with
/// a map pose (σ 0.5°, 2 Hz) that sees the true heading. With the drift's noise per radian turned the filter
/// puts the IMU's 0.9° in the drift state and its yaw goes to the map's; without it, the drift's random walk
/// allows a tenth of a degree in those seconds and the IMU holds the yaw more than half of it off.
#[test]
fn a_gyro_scale_error_in_a_turn_goes_into_the_drift_and_map_poses_take_it_out() {
    let scale_error = 0.01;
    let target = std::f64::consts::FRAC_PI_2;
    let run = |cfg: EkfConfig| {
        let mut ekf = Ekf::new(EkfConfig {
            yaw_frame_window_s: 0.0,
            ..cfg
        })
        .unwrap();
        ekf.update_yaw(0, 0.0, 3e-4).unwrap();
        let rate = target / 3.0;
        let mut t = 0;
        for k in 1..=300u64 {
            t = k * IMU_DT_NS;
            let turned = rate * (t as f64 * 1e-9);
            ekf.predict_to(t);
            ekf.update_yaw_rate(t, rate * (1.0 + scale_error), 1e-4).unwrap();
            ekf.update_yaw(t, turned * (1.0 + scale_error), 3e-4).unwrap();
        }
        let t0 = t;
        for k in 1..=300u64 {
            t = t0 + k * IMU_DT_NS;
            ekf.predict_to(t);
            ekf.update_yaw_rate(t, 0.0, 1e-4).unwrap();
            ekf.update_yaw(t, target * (1.0 + scale_error), 3e-4).unwrap();
            if k % 50 == 0 {
                let _ = map_pose_at_yaw(&mut ekf, t, target);
            }
        }
        wrap_angle_rad(ekf.state().yaw_rad - target)
    };
    let with = run(EkfConfig {
        imu_yaw_drift_per_turn_rad2prad: 1e-4,
        ..EkfConfig::default()
    });
    let without = run(EkfConfig {
        imu_yaw_drift_per_turn_rad2prad: 0.0,
        ..EkfConfig::default()
    });
    let imu_error_rad = target * scale_error;
    eprintln!(
        "after the turn: {:.2}° with the noise per turn, {:.2}° without (the IMU's {:.2}°)",
        with.to_degrees(),
        without.to_degrees(),
        imu_error_rad.to_degrees()
    );
    assert!(
        with.abs() < 0.3 * imu_error_rad,
        "with: {:.2}°",
        with.to_degrees()
    );
    assert!(
        without.abs() > 0.4 * imu_error_rad,
        "without: {:.2}°",
        without.to_degrees()
    );
}

/// While the robot turns in place (0.5 rad/s, over the end rate), the turn's drift variance is held back:
/// map poses taken during the turn that read 0.5° off (a scan match while the walls sweep past) move the
/// drift by less than when the variance is given at every step. When the turn ends, the whole turn's
/// variance reaches the drift at once.
#[test]
fn the_turns_drift_variance_is_given_when_the_turn_ends() {
    let target = std::f64::consts::FRAC_PI_2;
    let rate = target / 3.0;
    let run = |end_rps: f64| {
        let mut ekf = Ekf::new(EkfConfig {
            yaw_frame_window_s: 0.0,
            imu_turn_end_rate_rps: end_rps,
            ..EkfConfig::default()
        })
        .unwrap();
        ekf.update_yaw(0, 0.0, 3e-4).unwrap();
        let mut t = 0;
        let mut drift_var_mid_turn = 0.0;
        for k in 1..=300u64 {
            t = k * IMU_DT_NS;
            let turned = rate * (t as f64 * 1e-9);
            ekf.predict_to(t);
            ekf.update_yaw_rate(t, rate, 1e-4).unwrap();
            ekf.update_yaw(t, turned, 3e-4).unwrap();
            if k % 50 == 0 {
                let _ = map_pose_at_yaw(&mut ekf, t, turned + 0.5f64.to_radians());
            }
            if k == 290 {
                drift_var_mid_turn = ekf.covariance()[7][7];
            }
        }
        let drift_after_turn_rad = ekf.state().imu_yaw_drift_rad;
        // Standing: the rate falls under the end rate within a few samples.
        for k in 1..=50u64 {
            let t = t + k * IMU_DT_NS;
            ekf.predict_to(t);
            ekf.update_yaw_rate(t, 0.0, 1e-4).unwrap();
            ekf.update_yaw(t, target, 3e-4).unwrap();
        }
        (drift_after_turn_rad, drift_var_mid_turn, ekf.covariance()[7][7])
    };
    let (held_drift, held_mid, held_end) = run(0.1);
    let (each_drift, each_mid, _) = run(0.0);
    eprintln!(
        "drift after the turn {:.3}° held, {:.3}° at every step; variance mid-turn {held_mid:.2e} / \
         {each_mid:.2e}, after {held_end:.2e}",
        held_drift.to_degrees(),
        each_drift.to_degrees()
    );
    assert!(
        held_drift.abs() < 0.5 * each_drift.abs(),
        "held {held_drift}, each step {each_drift}"
    );
    let turn_var = EkfConfig::default().imu_yaw_drift_per_turn_rad2prad * target;
    assert!(held_mid < 0.2 * turn_var, "mid-turn {held_mid:.2e}");
    assert!(held_end > 0.5 * turn_var, "after the turn {held_end:.2e}");
}

#[test]
fn the_turn_end_rate_must_be_finite_and_not_negative() {
    assert_refused(
        "imu_turn_end_rate_rps",
        |c, v| c.imu_turn_end_rate_rps = v,
        &[-0.1, f64::NAN, f64::INFINITY],
    );
}

/// The IMU's heading drifts steadily at 2°/min (a BNO055's left-over gyro bias) while the walls' heading
/// (σ 0.5° every 1.5 s) sees the true heading for the first minute and then nothing for a minute, as down a
/// corridor with no walls the map knows yet. With the drift's rate the filter has learnt the 2°/min and
/// carries on taking it out; with the rate off the drift stands still and the IMU pulls the yaw along.
/// Map poses (the scan match, which matches against a map drawn with the drifting heading) leave the rate
/// alone, exactly.
#[test]
fn the_drift_rate_is_learnt_from_the_walls_and_carries_on_without_them() {
    let drift_rps = (2.0f64 / 60.0).to_radians();
    let walls_for_s = 60.0;
    let run = |cfg: EkfConfig| {
        drifting_imu(cfg, drift_rps, |ekf, k, t| {
            if k % 150 == 0 && (t as f64) * 1e-9 <= walls_for_s {
                let _ = ekf.update_map_yaw(t, 0.0, 0.5f64.to_radians().powi(2));
            }
        })
    };
    let with = run(EkfConfig::default());
    let without = run(EkfConfig {
        initial_imu_yaw_drift_rate_var_rad2ps2: 0.0,
        imu_yaw_drift_rate_noise_rad2ps3: 0.0,
        ..EkfConfig::default()
    });
    let (yaw_with, yaw_without) = (with.state().yaw_rad, without.state().yaw_rad);
    eprintln!(
        "a minute after the last wall: yaw {:.3}° with the rate ({:.2}°/min learnt), {:.3}° without; the \
         IMU drifted {:.2}° since",
        yaw_with.to_degrees(),
        (with.state().imu_yaw_drift_rate_rps * 60.0).to_degrees(),
        yaw_without.to_degrees(),
        (drift_rps * 60.0).to_degrees()
    );
    assert!(
        (with.state().imu_yaw_drift_rate_rps - drift_rps).abs() < 0.3 * drift_rps,
        "{:?}",
        with.state()
    );
    assert!(
        yaw_with.abs() < 0.4 * yaw_without.abs(),
        "with {:.3}°, without {:.3}°",
        yaw_with.to_degrees(),
        yaw_without.to_degrees()
    );
    // Map poses alone: the rate's gain is zero, so it stays 0 bit for bit.
    let posed = drifting_imu(EkfConfig::default(), drift_rps, |ekf, k, t| {
        if k % 50 == 0 {
            let _ = map_pose_at_yaw(ekf, t, 0.0);
        }
    });
    assert_eq!(posed.state().imu_yaw_drift_rate_rps, 0.0);
    assert!(posed.stats().pose.applied > 0);
}

#[test]
fn the_drifts_noises_must_be_finite_and_not_negative() {
    type Set = fn(&mut EkfConfig, f64);
    let fields: [(&str, Set); 3] = [
        ("imu_yaw_drift_per_turn_rad2prad", |c, v| {
            c.imu_yaw_drift_per_turn_rad2prad = v
        }),
        ("initial_imu_yaw_drift_rate_var_rad2ps2", |c, v| {
            c.initial_imu_yaw_drift_rate_var_rad2ps2 = v
        }),
        ("imu_yaw_drift_rate_noise_rad2ps3", |c, v| {
            c.imu_yaw_drift_rate_noise_rad2ps3 = v
        }),
    ];
    for (field, set) in fields {
        assert_refused(field, set, &[-1e-4, f64::NAN, f64::INFINITY]);
    }
}

/// Until a walls' heading has been fused the drift's rate is left out of the model: a run with map poses
/// only (the scan match) gives the same state, bit for bit, as the filter without the rate. The first walls'
/// heading makes it live; from then on a drifting IMU moves the rate.
#[test]
fn the_drift_rate_waits_for_the_first_walls_heading() {
    let drift_rps = (2.0f64 / 60.0).to_radians();
    let posed = |cfg: EkfConfig, walls_at_k: Option<u64>| {
        drifting_imu(cfg, drift_rps, |ekf, k, t| {
            if k % 50 == 0 {
                let _ = map_pose_at_yaw(ekf, t, 0.0);
            }
            if walls_at_k.is_some_and(|w| k >= w && k % 150 == 0) {
                let _ = ekf.update_map_yaw(t, 0.0, 0.5f64.to_radians().powi(2));
            }
        })
    };
    let rate_off = EkfConfig {
        initial_imu_yaw_drift_rate_var_rad2ps2: 0.0,
        imu_yaw_drift_rate_noise_rad2ps3: 0.0,
        ..EkfConfig::default()
    };
    let waiting = posed(EkfConfig::default(), None);
    let off = posed(rate_off.clone(), None);
    let (w, o) = (waiting.state_vector(), off.state_vector());
    assert_eq!(w, o, "no walls' heading: the rate changes nothing");
    let (cw, co) = (waiting.covariance(), off.covariance());
    for i in 0..ekf::IDR {
        for j in 0..ekf::IDR {
            assert_eq!(cw[i][j], co[i][j], "P[{i}][{j}]");
        }
    }
    // Live from the start, the rate's prior loosens the IMU's heading even without walls.
    let live = posed(
        EkfConfig {
            imu_drift_rate_waits_for_walls: false,
            ..EkfConfig::default()
        },
        None,
    );
    assert!(live.covariance()[ekf::IYD][ekf::IYD] > co[ekf::IYD][ekf::IYD]);
    // Walls' headings from the second minute on: the rate is learnt.
    let walled = posed(EkfConfig::default(), Some(6_000));
    assert!(
        walled.state().imu_yaw_drift_rate_rps > 0.3 * drift_rps,
        "{:?}",
        walled.state()
    );
}
