//! Which true sources the default pipeline maps (developer tool): `mapped_sources WORLD [MEMBERS] [JSON]`.
//!
//! Replays each sensor-model member's run (family 1, members 1..=8 or the comma list) through the core and
//! counts, by the simulator's true source of each detection, how many the core mapped and how many of those
//! land farther than 0.3 m from every true surface (placed with the true radar pose): what makes the ghost
//! cells; and how many cleared the cells around them as confirmed movers (and how many of those lay within
//! 0.3 m of a true surface, where their clearing can take a wall). An optional JSON override is merged into
//! the config, as in `tune`.
use radarmap::config::{Config, Preset};
use radarmap::core::{Core, CoreInput, StepReport};
use radarmap::demo::{DEMO_RADAR_CFG, demo_config, loaded_with_cfg};
use sim::radar::Source;
use sim::robot::interpolate;
use sim::truth::distance_to_walls;
use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map(String::as_str).unwrap_or("thesis_box");
    let members: Vec<u64> = match args.get(1) {
        Some(s) => s.split(',').filter_map(|t| t.parse().ok()).collect(),
        None => (1..=8).collect(),
    };
    let over: serde_json::Value = serde_json::from_str(args.get(2).map(String::as_str).unwrap_or("{}"))?;
    let world = sim::world::World::load_named(name)?;
    let family = sim::ensemble::SensorFamily::new(1);
    for k in members {
        let m = family.member(k);
        let varied = m.world(&world);
        let run = sim::offline::generate(&varied, &m.offline_options(1, DEMO_RADAR_CFG))?;
        let mut v = serde_json::to_value(demo_config(&world, Preset::Default, 0.05))?;
        radarmap::config::merge_json(&mut v, over.clone());
        let config: Config = serde_json::from_value(v)?;
        let loaded = loaded_with_cfg(config, "mapped_sources", DEMO_RADAR_CFG)?;
        let mut core = Core::new(loaded.core_config())?;
        let period_s = run.radar.frame_period_s.max(1e-3);
        let (mut frame, mut mapped, mut far) = (
            0usize,
            BTreeMap::<Source, usize>::new(),
            BTreeMap::<Source, usize>::new(),
        );
        let mut all = BTreeMap::<Source, usize>::new();
        let (mut cleared, mut cleared_near) =
            (BTreeMap::<Source, usize>::new(), BTreeMap::<Source, usize>::new());
        for ev in &run.events {
            match ev {
                sim::offline::Event::Radar { stamp_ns, bytes, .. } => {
                    let rep = core.step(&CoreInput::Radar {
                        stamp_ns: *stamp_ns,
                        packet: bytes.clone(),
                    });
                    let dets = run.detections.get(frame).cloned().unwrap_or_default();
                    let st = interpolate(&run.truth_body, frame as f64 * period_s).radar_state(&world.robot);
                    let (s, c) = st.pose.yaw_rad.sin_cos();
                    // A detection placed with the true radar pose (TI frame: y forward, x right).
                    let place = |d: &sim::radar::SimDetection| {
                        [
                            st.pose.x_m + d.y_m * c + d.x_m * s,
                            st.pose.y_m + d.y_m * s - d.x_m * c,
                        ]
                    };
                    frame += 1;
                    let StepReport::Radar(r) = rep else { continue };
                    if let Ok(w) = std::env::var("WATCH") {
                        // WATCH=x,y: the cell's log-odds after each frame, and what the frame did.
                        let v: Vec<f64> = w.split(',').filter_map(|t| t.parse().ok()).collect();
                        if v.len() == 2 {
                            let nearest = dets
                                .iter()
                                .enumerate()
                                .map(|(i, d)| {
                                    let p = place(d);
                                    (i, (p[0] - v[0]).hypot(p[1] - v[1]), d)
                                })
                                .min_by(|a, b| a.1.total_cmp(&b.1));
                            println!(
                                "  f{} yaw {:+.0}° est ({:+.3},{:+.3},{:+.1}°) cell {:?} nearest det {:?} insert {:?} ego {:?}",
                                frame - 1,
                                st.pose.yaw_rad.to_degrees(),
                                r.sensor_pose.map_or(f64::NAN, |p| p.x_m),
                                r.sensor_pose.map_or(f64::NAN, |p| p.y_m),
                                r.sensor_pose.map_or(f64::NAN, |p| p.yaw_rad.to_degrees()),
                                core.grid().logodds_at(v[0], v[1]),
                                nearest.map(|(i, dist, d)| (
                                    format!("{:.2}m {:?} {:.0}dB", dist, d.source, d.snr_db),
                                    r.mapped.get(i).copied()
                                )),
                                r.insert.map(|s| (s.points_used, s.ghosts, s.weak)),
                                r.ego.as_ref().map(|e| e.zero_velocity).map_err(|e| e.to_string()),
                            );
                        }
                    }
                    for (i, d) in dets.iter().enumerate() {
                        *all.entry(d.source).or_default() += 1;
                        let wall_m = distance_to_walls(&world.segments, place(d));
                        if r.cleared_as_mover.get(i).copied().unwrap_or(false) {
                            *cleared.entry(d.source).or_default() += 1;
                            if wall_m <= 0.3 {
                                *cleared_near.entry(d.source).or_default() += 1;
                            }
                        }
                        if !r.mapped.get(i).copied().unwrap_or(false) {
                            continue;
                        }
                        *mapped.entry(d.source).or_default() += 1;
                        if wall_m > 0.3 {
                            *far.entry(d.source).or_default() += 1;
                        }
                    }
                }
                sim::offline::Event::Imu { sample } => {
                    core.step(&CoreInput::Imu(*sample));
                }
            }
        }
        let list: Vec<String> = all
            .iter()
            .map(|(src, n)| {
                format!(
                    "{src:?} {n} -> {} mapped ({} far)",
                    mapped.get(src).unwrap_or(&0),
                    far.get(src).unwrap_or(&0)
                )
            })
            .collect();
        println!("m{k}: {}", list.join(", "));
        let list: Vec<String> = cleared
            .iter()
            .map(|(src, n)| {
                format!(
                    "{src:?} {n} ({} near a wall)",
                    cleared_near.get(src).unwrap_or(&0)
                )
            })
            .collect();
        println!("    cleared as movers: {}", list.join(", "));
    }
    Ok(())
}
