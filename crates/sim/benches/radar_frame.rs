//! Cost of one simulated radar frame (thesis cfg) and of scoring a 5 cm map.
use criterion::{Criterion, criterion_group, criterion_main};
use sim::radar::{RadarConfig, RadarSim};
use sim::robot::BodyState;
use sim::score::{ScoreOptions, planned_trajectory, score_map, truth_array};
use sim::truth::Visibility;
use sim::world::World;

fn bench(c: &mut Criterion) {
    for name in ["thesis_hallway", "office"] {
        let w = World::builtin(name).unwrap();
        let sim = RadarSim::new(RadarConfig::thesis(), 1);
        let body = BodyState {
            pose: w.start,
            v_mps: 0.157,
            ..BodyState::default()
        };
        let st = body.radar_state(&w.robot);
        let mut k = 0u32;
        c.bench_function(&format!("radar_frame_{name}"), |b| {
            b.iter(|| {
                k = k.wrapping_add(1);
                sim.frame(&w, &st, k)
            })
        });
    }
    let w = World::builtin("thesis_hallway").unwrap();
    let traj = planned_trajectory(&w);
    let map = truth_array(&w, &traj, 0.05, &Visibility::default());
    c.bench_function("score_map_hallway_5cm", |b| {
        b.iter(|| score_map(&map, &w, &traj, &ScoreOptions::default()).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
