//! Cost of one controller tick (plan executor + PID + mixer + pulse mapping) and of one PID update.

use criterion::{Criterion, criterion_group, criterion_main};
use servo_pid::{ControlInput, Controller, ControllerConfig, HeadingPid, HeadingSample, PidConfig, Plan};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let plan = Plan::from_toml_str(
        "[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"straight\"\nduration_s = 1.0e9\nspeed = 0.8\n",
    )
    .unwrap();
    let mut controller = Controller::new(plan, ControllerConfig::default()).unwrap();
    let mut stamp_ns = 0u64;
    c.bench_function("controller_step_straight", |b| {
        b.iter(|| {
            stamp_ns += 20_000_000;
            let yaw_rad = 0.1 * ((stamp_ns / 20_000_000) as f64 * 0.01).sin();
            let input = ControlInput {
                stamp_ns,
                heading: Some(HeadingSample {
                    stamp_ns,
                    yaw_rad,
                    yaw_rate_rps: 0.01,
                }),
                distance_travelled_m: 0.0,
            };
            black_box(controller.step(black_box(&input)))
        })
    });
    let mut pid = HeadingPid::new(PidConfig::default()).unwrap();
    let mut t = 0u64;
    c.bench_function("pid_update", |b| {
        b.iter(|| {
            t += 20_000_000;
            black_box(pid.update(t, black_box(0.3), black_box(0.25), black_box(0.1)))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
