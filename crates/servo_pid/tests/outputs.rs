//! Outputs: the guard's stop-then-disable, the simulated output's records and sink, rppal's clear failure off a
//! Raspberry Pi, and the output config.

use servo_pid::output::{OutputConfig, OutputError};
use servo_pid::{
    DriveCalibration, DriveGuard, DriveOutput, NullOutput, OutputAction, PulseCommand, RppalPwm, SimOutput,
};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

fn sim(cal: &DriveCalibration) -> (SimOutput, Arc<Mutex<Vec<PulseCommand>>>, Arc<AtomicU64>) {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let sink_seen = Arc::clone(&seen);
    let now = Arc::new(AtomicU64::new(0));
    let out = SimOutput::with_shared_clock(
        cal,
        Arc::clone(&now),
        Box::new(move |p| sink_seen.lock().unwrap().push(p)),
    );
    (out, seen, now)
}

#[test]
fn sim_output_records_and_forwards_every_command_with_stamps() {
    let mut cal = DriveCalibration::default();
    cal.right.trim_us = -7.0;
    let (mut out, seen, now) = sim(&cal);
    now.store(10, Ordering::Release);
    out.set_pulses(1600, 1400).unwrap();
    now.store(20, Ordering::Release);
    out.stop().unwrap();
    now.store(30, Ordering::Release);
    out.disable().unwrap();
    let expected = vec![
        PulseCommand {
            stamp_ns: 10,
            left_us: Some(1600),
            right_us: Some(1400),
        },
        PulseCommand {
            stamp_ns: 20,
            left_us: Some(1500),
            right_us: Some(1493),
        },
        PulseCommand {
            stamp_ns: 30,
            left_us: None,
            right_us: None,
        },
    ];
    assert_eq!(out.records(), expected.as_slice());
    assert_eq!(*seen.lock().unwrap(), expected);
    assert_eq!(out.take_records().len(), 3);
    assert!(out.records().is_empty());
}

#[test]
fn guard_drop_sends_stop_then_disable() {
    let cal = DriveCalibration::default();
    let (out, seen, _) = sim(&cal);
    {
        let mut guard = DriveGuard::new(out);
        guard
            .apply(OutputAction::Pulses {
                left_us: 1700,
                right_us: 1300,
            })
            .unwrap();
        // Dropped here, e.g. by an early `?` return or a panic unwinding.
    }
    let seen = seen.lock().unwrap();
    let tail: Vec<_> = seen.iter().map(|p| (p.left_us, p.right_us)).collect();
    assert_eq!(
        tail,
        [(Some(1700), Some(1300)), (Some(1500), Some(1500)), (None, None)]
    );
}

#[test]
fn guard_drop_on_panic_still_stops() {
    let cal = DriveCalibration::default();
    let (out, seen, _) = sim(&cal);
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
        let mut guard = DriveGuard::new(out);
        guard
            .apply(OutputAction::Pulses {
                left_us: 1650,
                right_us: 1350,
            })
            .unwrap();
        panic!("some other part failed");
    }));
    assert!(result.is_err());
    let last: Vec<_> = seen
        .lock()
        .unwrap()
        .iter()
        .rev()
        .take(2)
        .map(|p| p.left_us)
        .collect();
    assert_eq!(last, [None, Some(1500)]);
}

#[test]
fn explicit_shutdown_is_not_repeated_by_drop() {
    let cal = DriveCalibration::default();
    let (out, seen, _) = sim(&cal);
    let mut guard = DriveGuard::new(out);
    guard
        .apply(OutputAction::Pulses {
            left_us: 1700,
            right_us: 1300,
        })
        .unwrap();
    guard.shutdown().unwrap();
    drop(guard);
    assert_eq!(seen.lock().unwrap().len(), 3);
}

/// An output whose pulse commands and disable fail; counts stops.
struct Flaky {
    stops: usize,
    disables: usize,
}

impl DriveOutput for Flaky {
    fn set_pulses(&mut self, _l: u16, _r: u16) -> Result<(), OutputError> {
        Err(OutputError::Unsupported("pulse write failed"))
    }
    fn stop(&mut self) -> Result<(), OutputError> {
        self.stops += 1;
        Err(OutputError::Unsupported("stop failed"))
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        self.disables += 1;
        Ok(())
    }
}

#[test]
fn a_failed_command_still_attempts_stop_and_a_failed_stop_still_disables() {
    let mut guard = DriveGuard::new(Flaky {
        stops: 0,
        disables: 0,
    });
    let e = guard
        .apply(OutputAction::Pulses {
            left_us: 1600,
            right_us: 1400,
        })
        .unwrap_err();
    assert!(e.to_string().contains("pulse write failed"));
    assert_eq!(guard.output().stops, 1);
    // Shutdown: stop fails, disable is still attempted, the stop error is reported.
    let e = guard.shutdown().unwrap_err();
    assert!(e.to_string().contains("stop failed"));
    assert_eq!((guard.output().stops, guard.output().disables), (2, 1));
}

#[test]
fn rppal_off_a_pi_fails_with_a_clear_message() {
    if std::path::Path::new("/sys/class/pwm/pwmchip0").exists()
        && std::path::Path::new("/proc/device-tree/model").exists()
    {
        println!("SKIPPED: this machine looks like a Raspberry Pi with PWM; not testing the failure path");
        return;
    }
    let err = match RppalPwm::open(0, 1, &DriveCalibration::default()) {
        Ok(_) => panic!("opened hardware PWM on a machine without it"),
        Err(e) => e,
    };
    assert!(
        matches!(
            err,
            OutputError::NotRaspberryPi { .. } | OutputError::PwmOverlayMissing { .. }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(msg.contains("not a Raspberry Pi / PWM overlay missing"), "{msg}");
    assert!(msg.contains("dtoverlay=pwm-2chan"), "{msg}");
    // Same through the config, and for software PWM.
    let err = OutputConfig::default()
        .open(&DriveCalibration::default(), None)
        .err()
        .unwrap();
    assert!(err.to_string().contains("dtoverlay=pwm-2chan"), "{err}");
    let soft = OutputConfig::RppalSoftPwm {
        left_pin: 12,
        right_pin: 13,
    };
    let err = soft.open(&DriveCalibration::default(), None).err().unwrap();
    assert!(
        matches!(
            err,
            OutputError::NotRaspberryPi { .. } | OutputError::PermissionDenied { .. }
        ),
        "{err:?}"
    );
}

#[test]
fn same_channel_is_rejected_before_touching_hardware() {
    let err = RppalPwm::open(1, 1, &DriveCalibration::default()).err().unwrap();
    assert!(
        matches!(err, OutputError::SameChannel { number: 1, .. }),
        "{err:?}"
    );
}

#[test]
fn output_config_parses_every_kind() {
    #[derive(serde::Deserialize)]
    struct Doc {
        output: OutputConfig,
    }
    let parse = |s: &str| toml::from_str::<Doc>(s).map(|d| d.output);
    assert_eq!(
        parse("[output]\nkind = \"rppal_pwm\"\n").unwrap(),
        OutputConfig::default()
    );
    assert_eq!(
        parse("[output]\nkind = \"rppal_soft_pwm\"\nleft_pin = 12\nright_pin = 13\n").unwrap(),
        OutputConfig::RppalSoftPwm {
            left_pin: 12,
            right_pin: 13
        }
    );
    assert_eq!(parse("[output]\nkind = \"sim\"\n").unwrap(), OutputConfig::Sim);
    assert_eq!(parse("[output]\nkind = \"none\"\n").unwrap(), OutputConfig::None);
    let e = parse("[output]\nkind = \"rppal_pwm\"\nchannel = 3\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("channel"), "{e}");
    let mut out = parse("[output]\nkind = \"none\"\n")
        .unwrap()
        .open(&DriveCalibration::default(), None)
        .unwrap();
    out.set_pulses(1500, 1500).unwrap();
    let mut null = NullOutput;
    null.apply(OutputAction::Disable).unwrap();
}
