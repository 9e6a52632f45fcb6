//! Render a world's truth with the radar detections of a scripted run projected by the true pose.
//! `cargo run --release -p sim --example render_world -- thesis_hallway /tmp/out.png`
use sim::radar::{RadarConfig, RadarSim, Source};
use sim::render::{Overlay, truth_png};
use sim::robot::{ScriptOptions, interpolate, scripted_trajectory};
use sim::truth::trajectory_in_map;
use sim::world::World;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map(String::as_str).unwrap_or("thesis_hallway");
    let out = args.get(2).map(String::as_str).unwrap_or("/tmp/world.png");
    let w = World::load_named(name).expect("world");
    let body = scripted_trajectory(&w.plan, &w.robot, w.start, &ScriptOptions::default());
    let traj = trajectory_in_map(&w, &body);
    let sim = RadarSim::new(RadarConfig::thesis(), 1);
    let t_end = body.last().map(|b| b.t_s).unwrap_or(0.0);
    let mut overlay = Overlay::default();
    let mut counts = std::collections::BTreeMap::new();
    let mut frame = 0u32;
    let mut t = 0.0;
    while t <= t_end {
        let b = interpolate(&body, t);
        let st = b.radar_state(&w.robot);
        for d in sim.frame(&w, &st, frame) {
            *counts.entry(format!("{:?}", d.source)).or_insert(0usize) += 1;
            // sensor (x right, y fwd) -> world -> map
            let pw = st.pose.apply([d.y_m, -d.x_m]);
            let pm = w.start.inverse_apply(pw);
            let c = match d.source {
                Source::Surface => [220, 0, 0],
                Source::Mirror | Source::SecondTrip => [255, 0, 255],
                Source::Floor => [255, 160, 160],
                Source::Person => [0, 120, 255],
                Source::FalseAlarm => [255, 200, 0],
            };
            overlay.points.push((pm, c));
        }
        frame += 1;
        t += sim.config.frame_period_s;
    }
    println!("{frame} frames, detections by source: {counts:?}");
    std::fs::write(out, truth_png(&w, &traj, 0.05, &overlay, 3).expect("png")).expect("write");
}
