use sim::radar::*;
use sim::world::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let world = args.get(1).map(|s| s.as_str()).unwrap_or("thesis_hallway");
    let v: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.157);
    let w = World::builtin(world).unwrap();
    let mut sim = RadarSim::new(RadarConfig::thesis(), 1);
    if args.get(3).map(|s| s == "nocr").unwrap_or(false) {
        sim.config.clutter_removal = false;
    }
    let (s, c) = w.start.yaw_rad.sin_cos();
    let st = RadarState {
        pose: w.start.compose(&Pose2 {
            x_m: 0.1,
            y_m: 0.0,
            yaw_rad: 0.0,
        }),
        velocity_mps: [v * c, v * s],
        height_m: 0.15,
        t_s: 3.0,
    };
    let d = sim.frame(&w, &st, 3);
    println!("{} detections", d.len());
    for x in d {
        println!(
            "r={:6.2} az={:6.1} x={:6.2} y={:6.2} v={:6.3} snr={:5.1} {:?}",
            x.range_m,
            x.azimuth_rad.to_degrees(),
            x.x_m,
            x.y_m,
            x.doppler_mps,
            x.snr_db,
            x.source
        );
    }
}
