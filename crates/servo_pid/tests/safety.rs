//! Issue 6 safety: stale-IMU stop, end-of-plan stop, bad inputs, manual mode, latching.

use servo_pid::{
    ControlInput, Controller, ControllerConfig, ControllerMode, HeadingSample, OutputAction, Plan, StopReason,
};

const TICK_NS: u64 = 20_000_000;

fn straight(duration_s: f64) -> Controller {
    let plan = Plan::from_toml_str(&format!(
        "[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"straight\"\nduration_s = {duration_s}\nspeed = 0.6\n"
    ))
    .unwrap();
    Controller::new(plan, ControllerConfig::default()).unwrap()
}

fn input(stamp_ns: u64, heading_ns: Option<u64>) -> ControlInput {
    ControlInput {
        stamp_ns,
        heading: heading_ns.map(|s| HeadingSample {
            stamp_ns: s,
            yaw_rad: 0.0,
            yaw_rate_rps: 0.0,
        }),
        distance_travelled_m: 0.0,
    }
}

#[test]
fn stale_imu_stops_after_200_ms_and_stays_stopped() {
    let mut c = straight(60.0);
    let mut stopped_at = None;
    for tick in 0..100u64 {
        let now = tick * TICK_NS;
        // Samples until t = 1 s, then the IMU goes silent (the last sample is repeated), back at t = 1.6 s.
        let sample = if (1_000_000_000..1_600_000_000).contains(&now) {
            Some(1_000_000_000)
        } else {
            Some(now)
        };
        let cmd = c.step(&input(now, sample));
        if now <= 1_200_000_000 {
            assert!(
                matches!(cmd.action, OutputAction::Pulses { .. }),
                "t {now}: {:?}",
                cmd.status
            );
        }
        if cmd.status.mode == ControllerMode::Stopped && stopped_at.is_none() {
            stopped_at = Some(now);
            assert!(
                matches!(
                    cmd.status.stop_reason,
                    Some(StopReason::HeadingStale {
                        ever_received: true,
                        ..
                    })
                ),
                "{:?}",
                cmd.status.stop_reason
            );
        }
        if stopped_at.is_some() {
            // Latched: fresh samples after 1.6 s do not restart the wheels.
            assert_eq!(cmd.action, OutputAction::Stop);
            assert_eq!((cmd.left_us, cmd.right_us), (Some(1500), Some(1500)));
        }
    }
    // 200 ms is allowed; the first tick beyond it (1.22 s) stops.
    assert_eq!(stopped_at, Some(1_220_000_000));
}

#[test]
fn no_heading_at_all_waits_with_stop_pulses_then_stops() {
    let mut c = straight(60.0);
    let first = c.step(&input(5_000_000_000, None));
    assert_eq!(first.status.mode, ControllerMode::WaitingForHeading);
    assert_eq!(first.action, OutputAction::Stop);
    let at_limit = c.step(&input(5_200_000_000, None));
    assert_eq!(at_limit.status.mode, ControllerMode::WaitingForHeading);
    let after = c.step(&input(5_220_000_000, None));
    assert!(matches!(
        after.status.stop_reason,
        Some(StopReason::HeadingStale {
            ever_received: false,
            ..
        })
    ));
}

#[test]
fn end_of_plan_stops_and_keeps_stopping() {
    let mut c = straight(0.5);
    let mut actions = Vec::new();
    for tick in 0..60u64 {
        actions.push(c.step(&input(tick * TICK_NS, Some(tick * TICK_NS))).action);
    }
    assert!(
        actions[..25]
            .iter()
            .all(|a| matches!(a, OutputAction::Pulses { .. }))
    );
    assert!(actions[25..].iter().all(|a| *a == OutputAction::Stop));
    assert_eq!(c.stop_reason(), Some(&StopReason::PlanComplete));
}

#[test]
fn nan_inputs_stop() {
    for (yaw, rate, dist, field) in [
        (f64::NAN, 0.0, 0.0, "heading.yaw_rad"),
        (0.0, f64::INFINITY, 0.0, "heading.yaw_rate_rps"),
        (0.0, 0.0, f64::NAN, "distance_travelled_m"),
    ] {
        let mut c = straight(60.0);
        c.step(&input(0, Some(0)));
        let cmd = c.step(&ControlInput {
            stamp_ns: TICK_NS,
            heading: Some(HeadingSample {
                stamp_ns: TICK_NS,
                yaw_rad: yaw,
                yaw_rate_rps: rate,
            }),
            distance_travelled_m: dist,
        });
        assert_eq!(cmd.action, OutputAction::Stop);
        match cmd.status.stop_reason {
            Some(StopReason::NonFiniteInput { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn time_going_backwards_beyond_tolerance_stops_within_tolerance_does_not() {
    let mut c = straight(60.0);
    c.step(&input(1_000_000_000, Some(1_000_000_000)));
    // 3 ms back: jitter within the 5 ms tolerance.
    let jitter = c.step(&input(997_000_000, Some(997_000_000)));
    assert!(
        matches!(jitter.action, OutputAction::Pulses { .. }),
        "{:?}",
        jitter.status
    );
    let back = c.step(&input(900_000_000, Some(1_000_000_000)));
    assert!(
        matches!(
            back.status.stop_reason,
            Some(StopReason::TimeWentBackwards { .. })
        ),
        "{:?}",
        back.status
    );
}

#[test]
fn heading_from_the_future_or_going_backwards_stops() {
    let mut c = straight(60.0);
    let cmd = c.step(&input(1_000_000_000, Some(1_100_000_000)));
    assert!(matches!(
        cmd.status.stop_reason,
        Some(StopReason::HeadingFromFuture { .. })
    ));
    let mut c = straight(60.0);
    c.step(&input(1_000_000_000, Some(1_000_000_000)));
    let cmd = c.step(&input(1_020_000_000, Some(900_000_000)));
    assert!(matches!(
        cmd.status.stop_reason,
        Some(StopReason::HeadingWentBackwards { .. })
    ));
}

#[test]
fn requested_stop_latches_and_first_reason_wins() {
    let mut c = straight(60.0);
    c.step(&input(0, Some(0)));
    c.request_stop("operator");
    c.request_stop("second");
    let cmd = c.step(&input(TICK_NS, Some(TICK_NS)));
    assert_eq!(cmd.action, OutputAction::Stop);
    assert_eq!(
        cmd.status.stop_reason,
        Some(StopReason::Requested {
            why: "operator".into()
        })
    );
    assert!(cmd.status.stop_reason.unwrap().to_string().contains("operator"));
}

#[test]
fn manual_mode_never_moves_and_disables_pwm() {
    let plan =
        Plan::from_toml_str("[plan]\nmode = \"manual\"\n[[plan.steps]]\nkind = \"turn\"\nangle_deg = 90.0\n")
            .unwrap();
    let mut c = Controller::new(plan, ControllerConfig::default()).unwrap();
    for tick in 0..50u64 {
        // Even with no heading at all: manual needs none.
        let cmd = c.step(&input(tick * TICK_NS, None));
        assert_eq!(cmd.action, OutputAction::Disable);
        assert_eq!((cmd.left_us, cmd.right_us), (None, None));
        assert_eq!(cmd.status.mode, ControllerMode::Manual);
    }
}

#[test]
fn stop_reason_messages_say_what_happened() {
    let r = StopReason::HeadingStale {
        age_ms: 240.0,
        limit_ms: 200.0,
        ever_received: false,
    };
    assert_eq!(
        r.to_string(),
        "heading stale: newest sample 240.0 ms old (limit 200 ms), none received yet"
    );
}

#[test]
fn invalid_config_is_rejected_naming_the_key() {
    let config = ControllerConfig {
        heading_stale_ms: 0.0,
        ..ControllerConfig::default()
    };
    let e = Controller::new(Plan::manual(), config).unwrap_err();
    assert!(e.to_string().contains("heading_stale_ms"), "{e}");
    let mut config = ControllerConfig::default();
    config.calibration.right.full_speed_us = -5.0;
    let e = Controller::new(Plan::manual(), config).unwrap_err();
    assert!(e.to_string().contains("right.full_speed_us"), "{e}");
}

#[test]
fn controller_config_reads_from_toml_with_defaults_and_rejects_unknown_keys() {
    let config: ControllerConfig = toml::from_str(
        "heading_stale_ms = 150.0\n[pid]\nkp = 8.0\nderivative = \"measurement\"\n[calibration.left]\ntrim_us = 4.0\n",
    )
    .unwrap();
    assert_eq!(config.heading_stale_ms, 150.0);
    assert_eq!(config.pid.kp, 8.0);
    assert_eq!(config.pid.ki, 1.5, "unset gains keep the thesis defaults");
    assert_eq!(
        config.pid.derivative,
        servo_pid::pid::DerivativeSource::Measurement
    );
    assert_eq!(config.calibration.left.trim_us, 4.0);
    assert!(
        config.calibration.right.inverted,
        "right servo stays inverted by default"
    );
    let e = toml::from_str::<ControllerConfig>("[pid]\nkp = 8.0\nk_p = 1.0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("k_p") && e.contains("line 3"), "{e}");
}
