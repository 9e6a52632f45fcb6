//! Where a world's detections come from (developer tool): `source_counts WORLD [MEMBERS]`.
//!
//! For each sensor-model member (1..=8 of family 1 by default, or the comma list given), generates the
//! world's run and counts the detections by true source, and how many of each land farther than 0.3 m
//! from every true surface (where they would make a ghost cell), placed with the true radar pose.
use sim::ensemble::SensorFamily;
use sim::radar::{Source, THESIS_CFG};
use sim::robot::interpolate;
use sim::truth::distance_to_walls;
use sim::world::World;
use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map(String::as_str).unwrap_or("thesis_box");
    let members: Vec<u64> = match args.get(1) {
        Some(s) => s.split(',').filter_map(|t| t.parse().ok()).collect(),
        None => (1..=8).collect(),
    };
    let cfg = std::fs::read_to_string("config/radar.cfg").unwrap_or_else(|_| THESIS_CFG.to_string());
    let world = World::load_named(name)?;
    let family = SensorFamily::new(1);
    for k in members {
        let m = family.member(k);
        let varied = m.world(&world);
        let run = sim::offline::generate(&varied, &m.offline_options(1, &cfg))?;
        let period_s = run.radar.frame_period_s.max(1e-3);
        let mut all: BTreeMap<Source, usize> = BTreeMap::new();
        let mut far: BTreeMap<Source, usize> = BTreeMap::new();
        let mut frames = 0usize;
        // Same-frame second-trip rule: a detection at twice the range of a detection at least 6 dB
        // stronger, within 3.6° of its azimuth: caught by source.
        let mut trip: BTreeMap<Source, usize> = BTreeMap::new();
        for (i, dets) in run.detections.iter().enumerate() {
            frames += 1;
            let st = interpolate(&run.truth_body, i as f64 * period_s).radar_state(&world.robot);
            let (s, c) = st.pose.yaw_rad.sin_cos();
            if std::env::var("DUMP").is_ok() && i % 5 == 0 {
                let pts: Vec<String> = dets
                    .iter()
                    .map(|d| {
                        format!(
                            "{:?}@{:.2}m/{:+.0}°/{:.0}dB",
                            d.source,
                            d.range_m,
                            d.azimuth_rad.to_degrees(),
                            d.snr_db
                        )
                    })
                    .collect();
                println!(
                    "  f{i} yaw {:+.0}°: {}",
                    st.pose.yaw_rad.to_degrees(),
                    pts.join(" ")
                );
            }
            for d in dets {
                if dets.iter().any(|q| {
                    (d.range_m - 2.0 * q.range_m).abs()
                        <= std::env::var("TOL")
                            .ok()
                            .and_then(|v| v.parse().ok())
                            .unwrap_or(0.12)
                        && (d.azimuth_rad - q.azimuth_rad).abs()
                            <= std::env::var("AZ")
                                .ok()
                                .and_then(|v| v.parse::<f64>().ok())
                                .unwrap_or(3.6)
                                .to_radians()
                        && q.snr_db
                            >= d.snr_db
                                + std::env::var("DROP")
                                    .ok()
                                    .and_then(|v| v.parse().ok())
                                    .unwrap_or(6.0)
                }) {
                    *trip.entry(d.source).or_default() += 1;
                }
                *all.entry(d.source).or_default() += 1;
                // TI frame: y along boresight, x to the right.
                let p = [
                    st.pose.x_m + d.y_m * c + d.x_m * s,
                    st.pose.y_m + d.y_m * s - d.x_m * c,
                ];
                if distance_to_walls(&world.segments, p) > 0.3 {
                    *far.entry(d.source).or_default() += 1;
                }
            }
        }
        let list: Vec<String> = all
            .iter()
            .map(|(src, n)| {
                format!(
                    "{src:?} {:.1}/f ({:.1} far, {:.2} 2nd-trip rule)",
                    *n as f64 / frames as f64,
                    *far.get(src).unwrap_or(&0) as f64 / frames as f64,
                    *trip.get(src).unwrap_or(&0) as f64 / frames as f64
                )
            })
            .collect();
        println!(
            "m{k}: angle σ {:.2}° bias {:.2}° fa×{:.2} cfar {:+.1} dB cap {} mirror {:+.1} dB floor {:?} | {}",
            m.radar.angle_noise_deg,
            m.radar.azimuth_bias_deg,
            m.radar.false_alarm_scale,
            m.radar.cfar_offset_db,
            m.radar.max_points,
            m.radar.mirror_gain_db,
            m.radar.floor_sigma0_db,
            list.join(", ")
        );
    }
    Ok(())
}
