//! Issue 6: mixing and pulse mapping at the limits, trims and inverted servos.

use proptest::prelude::*;
use servo_pid::{DriveCalibration, DriveMixer, ServoCalibration, WheelSpeeds};

#[test]
fn pure_forward_turn_and_spin() {
    assert_eq!(
        DriveMixer::mix(1.0, 0.0),
        WheelSpeeds {
            left: 1.0,
            right: 1.0
        }
    );
    assert_eq!(
        DriveMixer::mix(0.0, 1.0),
        WheelSpeeds {
            left: -1.0,
            right: 1.0
        }
    ); // CCW spin
    assert_eq!(
        DriveMixer::mix(0.0, -0.5),
        WheelSpeeds {
            left: 0.5,
            right: -0.5
        }
    );
    assert_eq!(
        DriveMixer::mix(-0.5, 0.25),
        WheelSpeeds {
            left: -0.75,
            right: -0.25
        }
    );
}

#[test]
fn forward_gives_way_to_steering_at_saturation() {
    // 1.0 forward + 0.4 turn would need 1.4 on the right wheel: forward drops to 0.6.
    let w = DriveMixer::mix(1.0, 0.4);
    assert!(
        (w.left - 0.2).abs() < 1e-12 && (w.right - 1.0).abs() < 1e-12,
        "{w:?}"
    );
    let w = DriveMixer::mix(-1.0, -0.4);
    assert!(
        (w.left + 0.2).abs() < 1e-12 && (w.right + 1.0).abs() < 1e-12,
        "{w:?}"
    );
    // Full turn: no forward left at all, a pure spin.
    assert_eq!(
        DriveMixer::mix(1.0, 1.0),
        WheelSpeeds {
            left: -1.0,
            right: 1.0
        }
    );
    // Out-of-range and NaN inputs are clamped / zeroed.
    assert_eq!(
        DriveMixer::mix(3.0, 0.0),
        WheelSpeeds {
            left: 1.0,
            right: 1.0
        }
    );
    assert_eq!(
        DriveMixer::mix(f64::NAN, 0.5),
        WheelSpeeds {
            left: -0.5,
            right: 0.5
        }
    );
}

#[test]
fn default_pulses_follow_the_mirror_mounting() {
    let cal = DriveCalibration::default();
    // Boe-Bot: forward = left 1700, right 1300; backward = left 1300, right 1700.
    assert_eq!(cal.pulses_us(DriveMixer::mix(1.0, 0.0)), (1700, 1300));
    assert_eq!(cal.pulses_us(DriveMixer::mix(-1.0, 0.0)), (1300, 1700));
    // CCW spin (left backward, right forward) = both 1300; CW = both 1700.
    assert_eq!(cal.pulses_us(DriveMixer::mix(0.0, 1.0)), (1300, 1300));
    assert_eq!(cal.pulses_us(DriveMixer::mix(0.0, -1.0)), (1700, 1700));
    assert_eq!(cal.stop_pulses_us(), (1500, 1500));
    assert_eq!(
        cal.pulses_us(WheelSpeeds {
            left: 0.5,
            right: 0.25
        }),
        (1600, 1450)
    );
}

#[test]
fn trims_shift_stop_and_clamp_at_limits() {
    let left = ServoCalibration {
        trim_us: 12.0,
        ..ServoCalibration::default()
    };
    assert_eq!(left.stop_pulse_us(), 1512);
    assert_eq!(left.pulse_us(0.0), 1512);
    assert_eq!(left.pulse_us(0.5), 1612);
    assert_eq!(left.pulse_us(1.0), 1700, "clamped at max_us");
    assert_eq!(left.pulse_us(-1.0), 1312);
    let narrow = ServoCalibration {
        min_us: 1400.0,
        max_us: 1600.0,
        ..ServoCalibration::default()
    };
    assert_eq!((narrow.pulse_us(1.0), narrow.pulse_us(-1.0)), (1600, 1400));
}

#[test]
fn inverted_servo_mirrors_and_deadband_offset_applies() {
    let normal = ServoCalibration {
        deadband_us: 20.0,
        ..ServoCalibration::default()
    };
    let inverted = ServoCalibration {
        inverted: true,
        ..normal
    };
    assert_eq!(normal.pulse_us(0.0), 1500);
    assert_eq!(normal.pulse_us(0.01), 1522); // 20 µs deadband + 1.8 µs
    assert_eq!(inverted.pulse_us(0.01), 1478);
    assert_eq!(normal.pulse_us(1.0), 1700);
    assert_eq!(inverted.pulse_us(1.0), 1300);
    assert_eq!(normal.speed_from_pulse(1510), 0.0, "inside the deadband");
    assert_eq!(inverted.speed_from_pulse(1300), 1.0);
}

#[test]
fn calibration_validation_names_servo_and_key() {
    let mut cal = DriveCalibration::default();
    cal.left.trim_us = 300.0;
    let e = cal.validate().unwrap_err();
    assert_eq!((e.servo, e.field), ("left", "trim_us"));
    cal.left.trim_us = 0.0;
    cal.right.max_us = 1200.0;
    let e = cal.validate().unwrap_err();
    assert_eq!((e.servo, e.field), ("right", "max_us"));
}

#[test]
fn calibration_reads_from_toml_with_defaults() {
    let cal: DriveCalibration =
        toml::from_str("[left]\ntrim_us = -6.0\n[right]\ninverted = true\nfull_speed_us = 180.0\n").unwrap();
    assert_eq!(cal.left.trim_us, -6.0);
    assert_eq!(cal.right.full_speed_us, 180.0);
    assert_eq!(cal.left.stop_us, 1500.0);
    let e = toml::from_str::<DriveCalibration>("[left]\ntrim = 1.0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("trim"), "{e}");
}

proptest! {
    #[test]
    fn mixed_speeds_stay_in_range_and_keep_the_steering(forward in -2.0f64..2.0, turn in -1.0f64..1.0) {
        let w = DriveMixer::mix(forward, turn);
        prop_assert!(w.left.abs() <= 1.0 && w.right.abs() <= 1.0);
        // The difference (steering) is exactly what was asked, whatever the forward command.
        prop_assert!((w.right - w.left - 2.0 * turn).abs() < 1e-9);
        // Forward only ever shrinks, never changes sign.
        let f = 0.5 * (w.left + w.right);
        prop_assert!(f.abs() <= forward.abs().min(1.0) + 1e-12 && f * forward >= 0.0);
    }

    #[test]
    fn pulses_stay_within_limits_and_decode_back(speed in -1.5f64..1.5, trim in -30.0f64..30.0, inverted: bool, deadband in 0.0f64..40.0) {
        let cal = ServoCalibration { trim_us: trim, inverted, deadband_us: deadband, ..ServoCalibration::default() };
        cal.validate("left").unwrap();
        let us = cal.pulse_us(speed);
        prop_assert!((1300..=1700).contains(&us));
        let back = cal.speed_from_pulse(us);
        let s = speed.clamp(-1.0, 1.0);
        let centre = 1500.0 + trim;
        let unclamped = centre + (if inverted { -s } else { s }).signum() * (deadband + (200.0 - deadband) * s.abs());
        if s != 0.0 && (1300.0..=1700.0).contains(&unclamped) {
            // Rounding to whole µs costs at most 0.5 µs (+0.5 µs of trim rounding) of speed resolution.
            prop_assert!((back - s).abs() <= 1.0 / (200.0 - deadband) + 1e-9, "speed {} back {} us {}", s, back, us);
        }
    }
}
