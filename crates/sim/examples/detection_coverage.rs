//! The recall any map could reach on a world: the share of observable wall cells (the scorer's line of
//! sight) that the simulated radar's direct surface detections, projected by the *true* pose, come within
//! one cell of: with at least 1, 2, 3 or 5 detections in a cell. A mapper cannot recall a wall that never
//! returned a detection; a grid needs a few hits per cell to tell a wall from a false alarm.
//!
//! `cargo run --release -p sim --example detection_coverage -- office 0.05 [SEEDS] [RADAR_CFG]`
use sim::radar::{RadarConfig, RadarSim, Source};
use sim::robot::{ScriptOptions, interpolate, scripted_trajectory};
use sim::truth::{Mask, Visibility, observable, trajectory_in_map, truth_mask, world_geometry};
use sim::world::World;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map(String::as_str).unwrap_or("office");
    let res: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0.05);
    let seeds: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(3);
    let cfg_path = args.get(4).map(String::as_str).unwrap_or("config/radar.cfg");
    let cfg = RadarConfig::from_cfg_str(&std::fs::read_to_string(cfg_path)?)?;
    let w = World::load_named(name)?;
    let body = scripted_trajectory(&w.plan, &w.robot, w.start, &ScriptOptions::default());
    let traj = trajectory_in_map(&w, &body);
    let g = world_geometry(&w, res);
    let truth = truth_mask(&w, g);
    let obs = observable(&w, &traj, g, &Visibility::default());
    let walls: Vec<usize> = (0..truth.cells.len())
        .filter(|&i| truth.cells[i] && obs.line_of_sight.cells[i])
        .collect();
    let t_end = body.last().map(|b| b.t_s).unwrap_or(0.0);
    for seed in 1..=seeds {
        let sim = RadarSim::new(cfg.clone(), seed);
        // Direct surface detections in each cell.
        let mut hits_in = vec![0u32; truth.cells.len()];
        let mut frame = 0u32;
        let mut t = 0.0;
        while t <= t_end {
            let st = interpolate(&body, t).radar_state(&w.robot);
            for d in sim.frame(&w, &st, frame) {
                if d.source != Source::Surface {
                    continue;
                }
                // TI sensor frame (x right, y forward) to the world, then to the map frame.
                let pm = w.start.inverse_apply(st.pose.apply([d.y_m, -d.x_m]));
                if let Some((cx, cy)) = g.cell_of(pm)
                    && let Some(n) = hits_in.get_mut(cy * g.width + cx)
                {
                    *n += 1;
                }
            }
            frame += 1;
            t += sim.config.frame_period_s;
        }
        let mut line = format!(
            "{name} seed {seed} at {res} m, {} observable wall cells:",
            walls.len()
        );
        for min_hits in [1u32, 2, 3, 5] {
            let mut hit = Mask::new(g);
            for (slot, n) in hit.cells.iter_mut().zip(&hits_in) {
                *slot = *n >= min_hits;
            }
            let near = hit.dilate(1);
            let reached = walls.iter().filter(|&&i| near.cells[i]).count();
            line.push_str(&format!(
                " >={min_hits} hits {:.3}",
                reached as f64 / walls.len().max(1) as f64
            ));
        }
        println!("{line}");
    }
    Ok(())
}
