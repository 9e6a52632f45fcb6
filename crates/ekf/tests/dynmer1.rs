//! Real capture: `dynmer1.dat` (AWR1843, SDK 3.6, a static radar and a person walking). The ego-velocity must
//! stay near zero and the walker's detections must be flagged moving.

use std::path::Path;

use ekf::{EgoVelocityConfig, EgoVelocityEstimator, PointClass, RadarPoint};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1]
}

#[test]
fn static_radar_with_a_walker_stays_near_zero_and_flags_the_walker() {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if !shared.exists() {
        println!("SKIPPED: ../shared not found");
        return;
    }
    let dir = shared.join("fixtures/awr1843");
    let bytes = std::fs::read(dir.join("dynmer1.dat")).unwrap();
    let cfg_text = std::fs::read_to_string(dir.join("dynmer1.cfg")).unwrap();
    let params = awr1843::cfg::parse(&cfg_text).unwrap().params().unwrap();
    let cfg = EgoVelocityConfig {
        velocity_resolution_mps: params.velocity_resolution_mps,
        ..EgoVelocityConfig::default()
    };
    println!(
        "velocity resolution from dynmer1.cfg: {:.4} m/s",
        params.velocity_resolution_mps
    );

    let mut frames: Vec<(u32, Vec<RadarPoint>)> = Vec::new();
    let mut decoder = awr1843::FrameDecoder::new(awr1843::DecoderConfig::default());
    decoder.decode_all(&bytes, |f| {
        if let Ok(f) = f {
            let pts = f
                .detections()
                .map(|d| RadarPoint {
                    x_m: d.x_m,
                    y_m: d.y_m,
                    z_m: d.z_m,
                    doppler_mps: d.doppler_mps,
                    snr_db: d.snr_db,
                })
                .collect();
            frames.push((f.frame_number(), pts));
        }
    });
    assert!(frames.len() >= 190, "decoded only {} frames", frames.len());

    // Doppler histogram in bins: this board's static clutter leaks into the ±1 bins about as often as it
    // lands in bin 0 (16 chirps), which is why the inlier threshold is 1.5 bins.
    let mut hist = std::collections::BTreeMap::<i64, usize>::new();
    for (_, pts) in &frames {
        for p in pts {
            let bin = (f64::from(p.doppler_mps) / params.velocity_resolution_mps).round() as i64;
            *hist.entry(bin).or_default() += 1;
        }
    }
    println!("Doppler histogram (bin: count): {hist:?}");
    let mut est = EgoVelocityEstimator::new(cfg.clone()).unwrap();
    let mut speeds = Vec::new();
    let (mut zero, mut refused, mut total_points) = (0usize, 0usize, 0usize);
    let (mut inlier, mut moving, mut filtered, mut unclassified) = (0usize, 0usize, 0usize, 0usize);
    // "Clearly walker": a Doppler of at least two bins on a radar that does not move.
    let (mut fast, mut fast_flagged) = (0usize, 0usize);
    let mut refusals = std::collections::BTreeMap::<String, usize>::new();
    for (number, pts) in &frames {
        total_points += pts.len();
        match est.estimate(pts, u64::from(*number)) {
            Ok(e) => {
                let v = e.velocity_radar_mps;
                speeds.push((v[0] * v[0] + v[1] * v[1]).sqrt());
                zero += usize::from(e.zero_velocity);
                for (p, c) in pts.iter().zip(&e.classes) {
                    match c {
                        PointClass::Inlier => inlier += 1,
                        PointClass::Moving => moving += 1,
                        PointClass::Filtered => filtered += 1,
                        PointClass::Unclassified => unclassified += 1,
                    }
                    if *c != PointClass::Filtered
                        && f64::from(p.doppler_mps).abs() >= 2.0 * cfg.velocity_resolution_mps - 1e-3
                    {
                        fast += 1;
                        fast_flagged += usize::from(*c == PointClass::Moving);
                    }
                }
            }
            Err(err) => {
                refused += 1;
                let kind = format!("{err:?}");
                let kind = kind.split([' ', '{']).next().unwrap_or("?").to_string();
                *refusals.entry(kind).or_default() += 1;
            }
        }
    }
    let n = speeds.len();
    let mean = speeds.iter().sum::<f64>() / n as f64;
    let p50 = percentile(&mut speeds, 0.5);
    let p90 = percentile(&mut speeds, 0.9);
    let p99 = percentile(&mut speeds, 0.99);
    let max = speeds.iter().cloned().fold(0.0, f64::max);
    println!(
        "dynmer1: {} frames, {} points; estimates {n} (zero-velocity test {zero}), refused {refused} {refusals:?}",
        frames.len(),
        total_points
    );
    println!("|v| m/s: mean {mean:.4}, p50 {p50:.4}, p90 {p90:.4}, p99 {p99:.4}, max {max:.4}");
    println!(
        "points in estimated frames: inlier {inlier}, moving {moving}, filtered {filtered}, unclassified \
         {unclassified}; |Doppler| >= 2 bins: {fast}, flagged moving {fast_flagged}"
    );
    assert!(n as f64 >= 0.9 * frames.len() as f64, "too many refusals");
    assert!(p90 <= 0.05, "p90 speed {p90}");
    assert!(max <= 0.15, "max speed {max}");
    assert!(fast > 100, "the walker should give many fast detections ({fast})");
    assert!(
        fast_flagged as f64 >= 0.97 * fast as f64,
        "{fast_flagged} of {fast} walker detections flagged"
    );
}
