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

#[test]
fn disturbance_criterion_can_fail_without_damping() {
    // The check above is not vacuous: without D and with a slow servo the same loop overshoots.
    let mut config = ControllerConfig::default();
    config.pid.kd = 0.0;
    let mut robot = Robot {
        lag_s: 0.25,
        ..Robot::thesis()
    };
    let (_, overshoot_deg) = disturbance(&mut robot, config, 0.0, 20.0);
    println!("kd = 0: overshoot {overshoot_deg:.2} deg");
    assert!(overshoot_deg > 5.0, "overshoot {overshoot_deg}");
}

#[test]
fn step_across_pi_takes_the_short_way() {
    // Start at 170°; a +20° kick puts the heading at -170° (wrapped). The short way back is 20° CW.
    let start = 170.0_f64.to_radians();
    for kick_deg in [20.0_f64, -20.0] {
        let mut robot = Robot {
            yaw_rad: if kick_deg > 0.0 { start } else { -start },
            ..Robot::thesis()
        };
        let origin = robot.yaw_rad;
        let mut c = Controller::new(
            plan("[[plan.steps]]\nkind = \"straight\"\nduration_s = 30.0\nspeed = 0.5\n"),
            ControllerConfig::default(),
        )
        .unwrap();
        let trace = run(&mut c, &mut robot, 250, |tick, r| {
            if tick == 50 {
                r.yaw_rad += kick_deg.to_radians();
            }
        });
        let max_dev = trace
            .yaw_rad
            .iter()
            .map(|y| (y - origin).abs())
            .fold(0.0, f64::max);
        assert!(
            max_dev < 21.0_f64.to_radians(),
            "went the long way: max deviation {} deg",
            max_dev.to_degrees()
        );
        assert!(
            (robot.yaw_rad - origin).abs() <= 0.05,
            "final {} deg",
            robot.yaw_rad.to_degrees()
        );
    }
    // A 90° turn from 135° crosses ±π and ends at 225° (= -135°), CCW all the way.
    let mut robot = Robot {
        yaw_rad: 135.0_f64.to_radians(),
        ..Robot::thesis()
    };
    let mut c = Controller::new(
        plan("[[plan.steps]]\nkind = \"turn\"\nangle_deg = 90.0\n"),
        ControllerConfig::default(),
    )
    .unwrap();
    let trace = run(&mut c, &mut robot, 400, |_, _| {});
    assert!(
        trace.yaw_rad.windows(2).all(|w| w[1] >= w[0] - 1e-3),
        "turned CW at some point"
    );
    assert!(
        (robot.yaw_rad.to_degrees() - 225.0).abs() < 3.0,
        "ended at {}",
        robot.yaw_rad.to_degrees()
    );
    assert_eq!(c.stop_reason(), Some(&StopReason::PlanComplete));
}

#[test]
fn saturation_does_not_wind_up() {
    // Held for 5 s with a 60° error (output saturated throughout), then released.
    let mut robot = Robot::thesis();
    let mut c = Controller::new(
        plan("[[plan.steps]]\nkind = \"straight\"\nduration_s = 30.0\nspeed = 0.0\n"),
        ControllerConfig::default(),
    )
    .unwrap();
    let trace = run(&mut c, &mut robot, 600, |tick, r| {
        if tick == 10 {
            r.yaw_rad = 60.0_f64.to_radians();
            r.stuck = true;
        }
        if tick == 260 {
            r.stuck = false;
        }
    });
    // While held, the integral did not grow: the I term stays at (numerically) zero.
    let held: Vec<_> = trace.cmds[20..260].iter().collect();
    assert!(
        held.iter()
            .all(|c| c.status.pid.saturated && c.status.pid.i.abs() < 1e-9)
    );
    // After release: back into the deadband within 3 s, no overshoot beyond 5°.
    let after = &trace.yaw_rad[260..];
    let overshoot_deg = after.iter().map(|y| -y).fold(0.0, f64::max).to_degrees();
    let last_out = after.iter().rposition(|y| y.abs() > 0.05).unwrap();
    assert!(overshoot_deg < 5.0, "overshoot {overshoot_deg}");
    assert!(
        (last_out + 1) as f64 * 0.02 < 3.0,
        "settle {} s",
        (last_out + 1) as f64 * 0.02
    );
}

#[test]
fn integral_stays_bounded_when_error_persists_below_saturation() {
    // A mismatched right servo (70 %) on a slow run: a steady error the integral must correct, within its bound.
    let mut robot = Robot {
        right_gain: 0.7,
        ..Robot::thesis()
    };
    let config = ControllerConfig::default();
    let mut c = Controller::new(
        plan("[[plan.steps]]\nkind = \"straight\"\ndistance_m = 2.0\nspeed = 0.5\n"),
        config,
    )
    .unwrap();
    let trace = run(&mut c, &mut robot, 2000, |_, _| {});
    assert!(
        trace
            .cmds
            .iter()
            .all(|c| c.status.pid.i.abs() <= config.pid.integral_limit + 1e-12)
    );
    assert!(
        trace.yaw_rad.iter().all(|y| y.abs() < 0.1),
        "heading escaped: {}",
        trace.yaw_rad.iter().fold(0.0_f64, |a, y| a.max(y.abs()))
    );
    assert!((robot.distance_m - 2.0).abs() < 0.02, "{}", robot.distance_m);
    assert!(robot.y_m.abs() < 0.1, "lateral drift {}", robot.y_m);
}

#[test]
fn straight_by_distance_turn_and_pause_then_end_of_plan_stop() {
    let mut robot = Robot::thesis();
    let mut c = Controller::new(
        plan(concat!(
            "[[plan.steps]]\nkind = \"straight\"\ndistance_m = 1.0\nspeed = 1.0\n",
            "[[plan.steps]]\nkind = \"turn\"\nangle_deg = -90.0\n",
            "[[plan.steps]]\nkind = \"pause\"\nduration_s = 0.5\n",
        )),
        ControllerConfig::default(),
    )
    .unwrap();
    let trace = run(&mut c, &mut robot, 1500, |_, _| {});
    let modes: Vec<ControllerMode> = trace
        .cmds
        .iter()
        .map(|c| c.status.mode)
        .fold(Vec::new(), |mut v, m| {
            if v.last() != Some(&m) {
                v.push(m);
            }
            v
        });
    assert_eq!(
        modes,
        [
            ControllerMode::Straight,
            ControllerMode::Turn,
            ControllerMode::Pause,
            ControllerMode::Stopped
        ]
    );
    assert!((robot.x_m - 1.0).abs() < 0.03, "x {}", robot.x_m);
    assert!(
        (robot.yaw_rad.to_degrees() + 90.0).abs() < 3.0,
        "yaw {}",
        robot.yaw_rad.to_degrees()
    );
    let last = trace.cmds.last().unwrap();
    assert_eq!(last.status.stop_reason, Some(StopReason::PlanComplete));
    assert_eq!((last.left_us, last.right_us), (Some(1500), Some(1500)));
    assert_eq!(last.action, servo_pid::OutputAction::Stop);
    // Pause held the wheels at the stop pulse.
    assert!(
        trace
            .cmds
            .iter()
            .filter(|c| c.status.mode == ControllerMode::Pause)
            .all(|c| c.left_us == Some(1500))
    );
}

#[test]
fn two_full_turns_in_the_box_plan() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/plans/thesis_box.toml");
    let plan = Plan::load(&path).unwrap();
    let mut robot = Robot::thesis();
    let mut c = Controller::new(plan, ControllerConfig::default()).unwrap();
    run(&mut c, &mut robot, 3000, |_, _| {});
    assert_eq!(c.stop_reason(), Some(&StopReason::PlanComplete));
    assert!(
        (robot.yaw_rad.to_degrees() - 720.0).abs() < 3.0,
        "turned {}",
        robot.yaw_rad.to_degrees()
    );
}

#[test]
fn hallway_plan_runs_6_2_m_straight() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/plans/thesis_hallway.toml");
    let plan = Plan::load(&path).unwrap();
    let mut robot = Robot {
        right_gain: 0.95,
        ..Robot::thesis()
    };
    let mut c = Controller::new(plan, ControllerConfig::default()).unwrap();
    run(&mut c, &mut robot, 3000, |_, _| {});
    assert_eq!(c.stop_reason(), Some(&StopReason::PlanComplete));
    assert!((robot.x_m - 6.2).abs() < 0.05, "x {}", robot.x_m);
    assert!(robot.y_m.abs() < 0.3, "y {}", robot.y_m);
}

#[test]
fn stuck_turn_times_out() {
    let mut robot = Robot {
        stuck: true,
        ..Robot::thesis()
    };
    let mut c = Controller::new(
        plan("[[plan.steps]]\nkind = \"turn\"\nangle_deg = 90.0\n"),
        ControllerConfig::default(),
    )
    .unwrap();
    // Limit = 10 s + 3 × (π/2 / 1.5 rad/s) ≈ 13.1 s.
    let trace = run(&mut c, &mut robot, 1000, |_, _| {});
    let stop = trace
        .cmds
        .iter()
        .position(|c| c.status.mode == ControllerMode::Stopped)
        .unwrap();
    assert!(
        matches!(c.stop_reason(), Some(StopReason::StepTimeout { step: 0, .. })),
        "{:?}",
        c.stop_reason()
    );
    assert!(
        (trace.t_s[stop] - 13.14).abs() < 0.1,
        "stopped at {}",
        trace.t_s[stop]
    );
}

#[test]
fn disturbance_settles_with_the_measurement_derivative_too() {
    let mut config = ControllerConfig::default();
    config.pid.derivative = servo_pid::pid::DerivativeSource::Measurement;
    let mut robot = Robot::thesis();
    let (settle_s, overshoot_deg) = disturbance(&mut robot, config, 0.8, 20.0);
    println!("measurement derivative: settle {settle_s:.2} s, overshoot {overshoot_deg:.2} deg");
    assert!(
        settle_s < 3.0 && overshoot_deg < 5.0,
        "settle {settle_s} overshoot {overshoot_deg}"
    );
}
