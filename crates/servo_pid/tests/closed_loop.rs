//! Issue 6: the PID on a simulated differential-drive robot (tests/common: unicycle with servo lag), through
//! the whole controller, pulses and pulse decoding.

mod common;

use common::Robot;
use servo_pid::pid::wrap_angle_rad;
use servo_pid::{
    ControlInput, Controller, ControllerConfig, ControllerMode, DriveCommand, HeadingSample, Plan, StopReason,
};

const TICK_NS: u64 = 20_000_000; // 50 Hz control loop

struct Trace {
    t_s: Vec<f64>,
    yaw_rad: Vec<f64>,
    cmds: Vec<DriveCommand>,
}

/// Run `ticks` control ticks; `kick(tick, robot)` may disturb the robot before each tick.
fn run(
    controller: &mut Controller,
    robot: &mut Robot,
    ticks: u64,
    mut kick: impl FnMut(u64, &mut Robot),
) -> Trace {
    let cal = controller.config().calibration;
    let mut trace = Trace {
        t_s: Vec::new(),
        yaw_rad: Vec::new(),
        cmds: Vec::new(),
    };
    for tick in 0..ticks {
        kick(tick, robot);
        let stamp_ns = tick * TICK_NS;
        let heading = HeadingSample {
            stamp_ns,
            yaw_rad: wrap_angle_rad(robot.yaw_rad),
            yaw_rate_rps: robot.yaw_rate_rps,
        };
        let cmd = controller.step(&ControlInput {
            stamp_ns,
            heading: Some(heading),
            distance_travelled_m: robot.distance_m,
        });
        robot.command_pulses(&cal, cmd.left_us, cmd.right_us);
        robot.advance(TICK_NS as f64 * 1e-9);
        trace.t_s.push(stamp_ns as f64 * 1e-9);
        trace.yaw_rad.push(robot.yaw_rad);
        trace.cmds.push(cmd);
    }
    trace
}

fn plan(text: &str) -> Plan {
    Plan::from_toml_str(&format!("[plan]\nmode = \"sequence\"\n{text}")).unwrap()
}

/// A straight hold (speed `speed`), kicked by `kick_deg` at t = 1 s. Returns (time to settle into the deadband
/// for good, s after the kick; overshoot past the setpoint, deg).
fn disturbance(robot: &mut Robot, config: ControllerConfig, speed: f64, kick_deg: f64) -> (f64, f64) {
    let mut c = Controller::new(
        plan(&format!(
            "[[plan.steps]]\nkind = \"straight\"\nduration_s = 30.0\nspeed = {speed}\n"
        )),
        config,
    )
    .unwrap();
    let kick_tick = 50;
    let trace = run(&mut c, robot, 300, |tick, r| {
        if tick == kick_tick {
            r.yaw_rad += kick_deg.to_radians();
        }
    });
    let deadband = config.pid.deadband_rad;
    let after: Vec<(f64, f64)> = trace
        .t_s
        .iter()
        .zip(&trace.yaw_rad)
        .skip(kick_tick as usize)
        .map(|(t, y)| (*t, *y))
        .collect();
    // Setpoint is 0 (the start heading). Error = -yaw.
    let last_outside = after.iter().rposition(|(_, y)| y.abs() > deadband).unwrap();
    let settle_s = after[last_outside + 1].0 - after[0].0;
    let overshoot_deg = after
        .iter()
        .map(|(_, y)| -y.signum() * kick_deg.signum() * y.abs())
        .fold(0.0, f64::max)
        .to_degrees();
    (settle_s, overshoot_deg)
}

#[test]
fn twenty_degree_disturbance_settles_within_3s_with_small_overshoot_thesis_gains() {
    for (track_m, lag_s, speed) in [
        (0.2, 0.1, 0.0),
        (0.2, 0.1, 0.8),
        (0.105, 0.15, 0.8),
        (0.3, 0.05, 0.5),
    ] {
        for kick in [20.0, -20.0] {
            let mut robot = Robot {
                track_m,
                lag_s,
                ..Robot::thesis()
            };
            let (settle_s, overshoot_deg) = disturbance(&mut robot, ControllerConfig::default(), speed, kick);
            println!(
                "track {track_m} lag {lag_s} speed {speed} kick {kick}: settle {settle_s:.2} s, overshoot {overshoot_deg:.2} deg"
            );
            assert!(settle_s < 3.0, "settle {settle_s}");
            assert!(overshoot_deg < 5.0, "overshoot {overshoot_deg}");
        }
    }
}
