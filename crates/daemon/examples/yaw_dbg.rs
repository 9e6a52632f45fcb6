use radarmap::config::Preset;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let world = sim::world::World::load_named(&args[1]).unwrap();
    let family = sim::ensemble::SensorFamily::new(1);
    for k in 1..=8u64 {
        let m = family.member(k);
        let varied = m.world(&world);
        let run =
            sim::offline::generate(&varied, &m.offline_options(1, radarmap::demo::DEMO_RADAR_CFG)).unwrap();
        let config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        let r = radarmap::eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG).unwrap();
        // heading error over time, sampled every 10 s
        let mut j = 0;
        let mut line = String::new();
        let mut maxe: f64 = 0.0;
        let mut maxpos: f64 = 0.0;
        for (i, e) in r.estimate.iter().enumerate() {
            while j + 1 < run.truth.len() && run.truth[j + 1].t_s <= e.t_s {
                j += 1;
            }
            let t = &run.truth[j];
            let de = ekf::wrap_angle_rad(e.yaw_rad - t.yaw_rad).to_degrees();
            let dp = (e.x_m - t.x_m).hypot(e.y_m - t.y_m);
            maxe = maxe.max(de.abs());
            maxpos = maxpos.max(dp);
            if i % 150 == 0 {
                line += &format!(" {:.0}s:{:+.1}°/{:.2}m", e.t_s, de, dp);
            }
        }
        println!(
            "m{k} scale {:+.4} drift {:+.2}°/min bias {:+.2}° bore {:+.2}° maxyaw {:.1}° maxpos {:.2}m |{line}",
            m.imu.gyro_scale_error,
            m.imu.drift_rps.to_degrees() * 60.0,
            m.radar.azimuth_bias_deg,
            r.boresight_correction_rad.to_degrees(),
            maxe,
            maxpos
        );
    }
}
