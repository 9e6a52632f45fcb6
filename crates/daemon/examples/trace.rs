//! The pose error over time (developer tool): `trace WORLD MEMBER [JSON] [STEP_S]`.
//!
//! Maps the world's run under sensor-model member MEMBER (family 1, noise seed 1; 0 = nominal) with the default
//! preset plus the JSON override (`TUNE_ABLATE` as in `tune`; `TRACE_BIAS_DEG`, `TRACE_PHASE_DEG` turn the
//! board; `TUNE_2TX_ELEVATION=flat|band|nearest_bin` as in `tune`), and prints every STEP_S (default 2 s) the
//! true pose and the estimate's error: along and across the true heading, and in heading.
use radarmap::config::{Config, Preset};
use radarmap::demo::{DEMO_RADAR_CFG, demo_config};
use radarmap::eval::map_run_with;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map(String::as_str).unwrap_or("long_corridor");
    let k: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let over: serde_json::Value = serde_json::from_str(args.get(2).map(String::as_str).unwrap_or("{}"))?;
    let step_s: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let world = sim::world::World::load_named(name)?;
    let mut m = sim::ensemble::SensorFamily::new(1).member(k);
    if let Ok(list) = std::env::var("TUNE_ABLATE") {
        for what in list.split(',') {
            m.remove_error_source(what)?;
        }
    }
    let mut gen_opts = m.offline_options(1, DEMO_RADAR_CFG);
    // A board turned by TRACE_BIAS_DEG with TRACE_PHASE_DEG of phase error per channel (quality.rs's
    // turned board is 1 and 3).
    if let Some(b) = std::env::var("TRACE_BIAS_DEG").ok().and_then(|v| v.parse().ok()) {
        gen_opts.model.azimuth_bias_deg = b;
    }
    if let Some(p) = std::env::var("TRACE_PHASE_DEG")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
    {
        gen_opts.model.channel_phase_error_deg = (0..8).map(|n| p * f64::from(n)).collect();
    }
    if let Ok(name) = std::env::var("TUNE_2TX_ELEVATION") {
        gen_opts.set_two_tx_elevation(&name)?;
    }
    let run = sim::offline::generate(&m.world(&world), &gen_opts)?;
    let mut v = serde_json::to_value(demo_config(&world, Preset::Default, 0.05))?;
    radarmap::config::merge_json(&mut v, over.clone());
    let config: Config = serde_json::from_value(v)?;
    let r = map_run_with(&run, config, DEMO_RADAR_CFG)?;
    println!(
        "member {k}: 2-TX heights {:?} ({:.2} of a bin) angle σ {:.2}° bias {:.2}° gyro scale {:+.2} % drift {:+.2}°/min; boresight correction {:+.2}°",
        gen_opts.model.two_tx_elevation,
        gen_opts.model.two_tx_bin_share,
        m.radar.angle_noise_deg,
        m.radar.azimuth_bias_deg,
        100.0 * m.imu.gyro_scale_error,
        m.imu.drift_rps.to_degrees() * 60.0,
        r.boresight_correction_rad.to_degrees()
    );
    println!(
        "wall heading: {:?}; fused {} rejected {}",
        r.wall_heading, r.stats.wall_heading_fused, r.stats.wall_heading_rejected
    );
    let mut next = 0.0;
    for e in &r.estimate {
        if e.t_s < next {
            continue;
        }
        next = e.t_s + step_s;
        let Some(t) = sim::score::truth_at(&run.truth, e.t_s) else {
            continue;
        };
        let (s, c) = t.yaw_rad.sin_cos();
        let (dx, dy) = (e.x_m - t.x_m, e.y_m - t.y_m);
        println!(
            "t {:6.1} s truth ({:6.2}, {:5.2}, {:7.1}°) err along {:+.3} across {:+.3} m yaw {:+.2}°",
            e.t_s,
            t.x_m,
            t.y_m,
            t.yaw_rad.to_degrees(),
            c * dx + s * dy,
            -s * dx + c * dy,
            sim::world::wrap_angle(e.yaw_rad - t.yaw_rad).to_degrees()
        );
    }
    Ok(())
}
