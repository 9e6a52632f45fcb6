//! Radar ego-velocity on synthetic frames.

mod common;

use common::synth_frame;
use ekf::{
    EgoVelocityConfig, EgoVelocityError, EgoVelocityEstimator, EgoVelocityMethod, PointClass, RadarPoint,
    estimate_ego_velocity,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const RES: f64 = 0.15;

fn error_norm(est: [f64; 2], truth: [f64; 2]) -> f64 {
    ((est[0] - truth[0]).powi(2) + (est[1] - truth[1]).powi(2)).sqrt()
}

/// Statistics of one outlier fraction over many frames.
#[derive(Debug)]
struct Stats {
    rms_norm: f64,
    p95_norm: f64,
    max_norm: f64,
    rms_forward: f64,
    p95_forward: f64,
    rms_lateral: f64,
    refused: usize,
    movers_flagged: f64,
    inliers_static: f64,
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1]
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

/// 400 frames of 100 detections, speeds 0.1-0.55 m/s forward and ±0.1 m/s lateral, Doppler noise σ 0.05 m/s
/// (a third of a bin: the spread of real extended targets) before quantisation to 0.15 m/s bins.
fn run_outlier_fraction(fraction: f64) -> Stats {
    let frames = 400;
    let mut rng = ChaCha8Rng::seed_from_u64(4242);
    let mut est = EgoVelocityEstimator::new(EgoVelocityConfig::default()).unwrap();
    let (mut norm, mut fwd, mut lat) = (Vec::new(), Vec::new(), Vec::new());
    let mut refused = 0;
    let (mut moving_total, mut moving_flagged, mut inliers, mut inliers_static) = (0, 0, 0, 0);
    for f in 0..frames {
        let speed = 0.1 + 0.5 * (f % 10) as f64 / 10.0;
        let v = [speed, 0.1 * ((f % 7) as f64 - 3.0) / 3.0];
        let (pts, moving) = synth_frame(&mut rng, v, 100, fraction, RES, 0.05);
        match est.estimate(&pts, f as u64) {
            Ok(e) => {
                norm.push(error_norm(e.velocity_radar_mps, v));
                fwd.push(e.velocity_radar_mps[0] - v[0]);
                lat.push(e.velocity_radar_mps[1] - v[1]);
                for (c, m) in e.classes.iter().zip(&moving) {
                    if *m {
                        moving_total += 1;
                        moving_flagged += usize::from(*c == PointClass::Moving);
                    }
                    if *c == PointClass::Inlier {
                        inliers += 1;
                        inliers_static += usize::from(!*m);
                    }
                }
            }
            Err(_) => refused += 1,
        }
    }
    let mut abs_fwd: Vec<f64> = fwd.iter().map(|e| e.abs()).collect();
    Stats {
        rms_norm: rms(&norm),
        p95_norm: percentile(&mut norm, 0.95),
        max_norm: norm.iter().cloned().fold(0.0, f64::max),
        rms_forward: rms(&fwd),
        p95_forward: percentile(&mut abs_fwd, 0.95),
        rms_lateral: rms(&lat),
        refused,
        movers_flagged: if moving_total > 0 {
            moving_flagged as f64 / moving_total as f64
        } else {
            1.0
        },
        inliers_static: inliers_static as f64 / inliers as f64,
    }
}

#[test]
fn ransac_error_at_0_30_50_percent_moving_outliers() {
    for (fraction, rms_limit, fwd_limit) in [(0.0, 0.03, 0.02), (0.3, 0.03, 0.02), (0.5, 0.05, 0.03)] {
        let s = run_outlier_fraction(fraction);
        println!(
            "outliers {:>2.0} %: |error| rms {:.4} p95 {:.4} max {:.4} m/s; forward rms {:.4} p95 {:.4}; \
             lateral rms {:.4}; refused {}/400; movers flagged {:.1} %; inliers static {:.1} %",
            fraction * 100.0,
            s.rms_norm,
            s.p95_norm,
            s.max_norm,
            s.rms_forward,
            s.p95_forward,
            s.rms_lateral,
            s.refused,
            s.movers_flagged * 100.0,
            s.inliers_static * 100.0
        );
        assert!(s.rms_norm <= rms_limit, "{s:?} at {fraction}");
        assert!(s.rms_forward <= fwd_limit, "{s:?} at {fraction}");
        assert!(s.refused <= 4, "{s:?} at {fraction}");
        if fraction > 0.0 {
            // Movers whose radial speed differs from a static point's by less than a bin cannot be told apart.
            assert!(s.movers_flagged > 0.8, "{s:?} at {fraction}");
            assert!(s.inliers_static > 0.85, "{s:?} at {fraction}");
        }
    }
}

#[test]
fn same_seed_gives_the_same_result_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (pts, _) = synth_frame(&mut rng, [0.4, 0.05], 100, 0.3, RES, 0.02);
    let cfg = EgoVelocityConfig::default();
    let a = estimate_ego_velocity(&pts, &cfg, 99).unwrap();
    let b = estimate_ego_velocity(&pts, &cfg, 99).unwrap();
    assert_eq!(a, b);
    assert_eq!(
        a.velocity_radar_mps[0].to_bits(),
        b.velocity_radar_mps[0].to_bits()
    );
}

#[test]
fn zero_velocity_test_fires_on_a_still_radar_with_a_walker() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (pts, moving) = synth_frame(&mut rng, [0.0, 0.0], 60, 0.3, RES, 0.0);
    let e = estimate_ego_velocity(&pts, &EgoVelocityConfig::default(), 0).unwrap();
    assert!(e.zero_velocity);
    assert_eq!(e.velocity_radar_mps, [0.0, 0.0]);
    // Walker points with a radial speed of at least two bins are flagged moving; none of the static ones is.
    for ((p, c), m) in pts.iter().zip(&e.classes).zip(&moving) {
        if !*m {
            assert_eq!(*c, PointClass::Inlier);
        } else if f64::from(p.doppler_mps).abs() >= 2.0 * RES - 1e-6 {
            assert_eq!(*c, PointClass::Moving);
        }
    }
}

#[test]
fn filters_drop_points_and_say_so() {
    let good = |az: f32| RadarPoint {
        x_m: 3.0 * az.sin(),
        y_m: 3.0 * az.cos(),
        z_m: 0.0,
        doppler_mps: -0.3 * az.cos(),
        snr_db: 20.0,
    };
    let mut pts: Vec<RadarPoint> = (0..10).map(|i| good(-0.6 + 0.12 * i as f32)).collect();
    pts.push(RadarPoint {
        snr_db: 1.0,
        ..good(0.1)
    }); // low SNR
    pts.push(RadarPoint {
        x_m: 0.05,
        y_m: 0.1,
        ..good(0.1)
    }); // too close
    pts.push(RadarPoint {
        x_m: 3.0,
        y_m: 0.1,
        ..good(0.1)
    }); // azimuth ~88°
    pts.push(RadarPoint {
        z_m: 3.0,
        ..good(0.1)
    }); // elevation 45°
    pts.push(RadarPoint {
        doppler_mps: f32::NAN,
        ..good(0.1)
    }); // non-finite
    let e = estimate_ego_velocity(&pts, &EgoVelocityConfig::default(), 0).unwrap();
    assert_eq!(e.valid_count, 10);
    assert!(e.classes[10..].iter().all(|c| *c == PointClass::Filtered));
    assert!(e.classes[..10].iter().all(|c| *c == PointClass::Inlier));
    assert!((e.velocity_radar_mps[0] - 0.3).abs() < 1e-5 && e.velocity_radar_mps[1].abs() < 1e-5);
    // Covariance: positive, floored by quantisation noise and the offset, symmetric.
    let c = e.covariance_radar_m2ps2;
    assert!(c[0][0] > 0.02 * 0.02 && c[1][1] > c[0][0]);
    assert_eq!(c[0][1], c[1][0]);
}

#[test]
fn refusals_are_errors_with_reasons() {
    let cfg = EgoVelocityConfig::default();
    // Too few points.
    let p = RadarPoint {
        x_m: 0.0,
        y_m: 2.0,
        z_m: 0.0,
        doppler_mps: -0.3,
        snr_db: 20.0,
    };
    assert!(matches!(
        estimate_ego_velocity(&[p, p, p], &cfg, 0),
        Err(EgoVelocityError::TooFewPoints {
            valid: 3,
            required: 4
        })
    ));
    // All points at one azimuth: the lateral velocity is unobservable.
    let same: Vec<RadarPoint> = (0..10)
        .map(|i| RadarPoint {
            y_m: 1.0 + i as f32,
            ..p
        })
        .collect();
    assert!(matches!(
        estimate_ego_velocity(&same, &cfg, 0),
        Err(EgoVelocityError::DegenerateGeometry { .. })
    ));
    // Scattered Dopplers with no consensus: too few inliers.
    let noise: Vec<RadarPoint> = (0..12)
        .map(|i| {
            let az = -0.9 + 0.15 * i as f32;
            RadarPoint {
                x_m: 2.0 * az.sin(),
                y_m: 2.0 * az.cos(),
                doppler_mps: [-1.9, 0.8, 1.5, -0.7][i % 4],
                ..p
            }
        })
        .collect();
    let mut est = EgoVelocityEstimator::new(cfg.clone()).unwrap();
    let mut out = ekf::EgoVelocity::default();
    let err = est.estimate_into(&noise, 0, &mut out).unwrap_err();
    assert!(
        matches!(
            err,
            EgoVelocityError::TooFewInliers { .. } | EgoVelocityError::TooUncertain { .. }
        ),
        "{err}"
    );
    assert!(out.classes.iter().all(|c| *c == PointClass::Unclassified));
    // Bad config names its field.
    let bad = EgoVelocityConfig {
        min_inliers: 2,
        ..cfg
    };
    let err = estimate_ego_velocity(&same, &bad, 0).unwrap_err();
    assert!(err.to_string().contains("min_inliers"), "{err}");
}

#[test]
fn thesis_method_averages_near_boresight_only() {
    let cfg = EgoVelocityConfig::thesis();
    assert_eq!(cfg.method, EgoVelocityMethod::Thesis);
    let p = |az: f32, d: f32| RadarPoint {
        x_m: 2.0 * az.sin(),
        y_m: 2.0 * az.cos(),
        z_m: 0.0,
        doppler_mps: d,
        snr_db: 20.0,
    };
    // Two near-boresight points (-0.3 and -0.5 m/s) and one wide one that is ignored.
    let pts = [p(0.05, -0.3), p(-0.09, -0.5), p(0.5, 3.0)];
    let e = estimate_ego_velocity(&pts, &cfg, 0).unwrap();
    assert!((e.velocity_radar_mps[0] - 0.4).abs() < 1e-6);
    assert_eq!(e.velocity_radar_mps[1], 0.0);
    assert_eq!(e.inlier_count, 2);
    assert_eq!(
        e.classes,
        vec![PointClass::Inlier, PointClass::Inlier, PointClass::Filtered]
    );
    assert!(e.covariance_radar_m2ps2[1][1] >= 1e5);
    // No point near boresight: no estimate (the thesis published nothing).
    assert!(matches!(
        estimate_ego_velocity(&[p(0.5, 0.1)], &cfg, 0),
        Err(EgoVelocityError::TooFewPoints { valid: 0, .. })
    ));
}

#[test]
fn config_round_trips_through_toml_and_rejects_unknown_keys() {
    let cfg = EgoVelocityConfig::default();
    cfg.validate().unwrap();
    assert!((cfg.inlier_threshold_mps() - 0.225).abs() < 1e-12);
    let text = toml::to_string(&cfg).unwrap();
    let back: EgoVelocityConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, cfg);
    // Missing keys take their defaults; the method is snake_case.
    let partial: EgoVelocityConfig =
        toml::from_str("method = \"thesis\"\nvelocity_resolution_mps = 0.13").unwrap();
    assert_eq!(partial.method, EgoVelocityMethod::Thesis);
    assert_eq!(partial.min_snr_db, cfg.min_snr_db);
    let err = toml::from_str::<EgoVelocityConfig>("velocity_resolution = 0.13").unwrap_err();
    assert!(err.to_string().contains("velocity_resolution"), "{err}");
    let bad = EgoVelocityConfig {
        zero_velocity_quantile: 1.5,
        ..cfg
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("zero_velocity_quantile")
    );
}

/// Floor clutter near the robot: the 2-TX radar reports it at elevation 0, but its Doppler carries the
/// cos(elevation) of a point 0.15 m below the antenna, so it reads the speed low. Weighting near points down
/// (`near_weight_range_m`) keeps the estimate on the walls' speed.
#[test]
fn near_floor_clutter_is_weighted_down() {
    let v: f32 = 0.16;
    let wall = |az: f32, r: f32| RadarPoint {
        x_m: r * az.sin(),
        y_m: r * az.cos(),
        z_m: 0.0,
        doppler_mps: -v * az.cos(),
        snr_db: 30.0,
    };
    let floor = |az: f32, r: f32| {
        let el = (0.15 / r).asin();
        RadarPoint {
            doppler_mps: -v * az.cos() * el.cos(),
            snr_db: 12.0,
            ..wall(az, r)
        }
    };
    let mut pts: Vec<RadarPoint> = (0..6).map(|i| wall(-0.5 + 0.2 * i as f32, 2.5)).collect();
    pts.extend((0..12).map(|i| floor(-0.55 + 0.1 * i as f32, 0.28 + 0.02 * (i % 3) as f32)));
    let run = |near_weight_range_m: f64| {
        let cfg = EgoVelocityConfig {
            near_weight_range_m,
            // no quantisation in this frame: a tight threshold would split walls and floor anyway
            inlier_threshold_bins: 3.0,
            ..EgoVelocityConfig::default()
        };
        estimate_ego_velocity(&pts, &cfg, 1).unwrap().velocity_radar_mps[0]
    };
    let (plain, weighted, v) = (run(0.0), run(0.8), f64::from(v));
    assert!(plain < v - 0.01, "the floor pulls the plain fit low: {plain}");
    assert!(
        (weighted - v).abs() < 0.5 * (plain - v).abs(),
        "{weighted} vs {plain}"
    );
}
