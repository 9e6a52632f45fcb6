//! Properties of the PID for arbitrary finite inputs: output within the limit, integral within its bound,
//! error always wrapped into (-π, π].

use proptest::prelude::*;
use servo_pid::pid::DerivativeSource;
use servo_pid::{HeadingPid, PidConfig};
use std::f64::consts::PI;

proptest! {
    #[test]
    fn outputs_bounded_for_any_finite_sequence(
        samples in prop::collection::vec((0u64..200_000_000, -20.0f64..20.0, -20.0f64..20.0, -10.0f64..10.0), 1..60),
        measurement: bool,
        limit in 0.1f64..1.0,
    ) {
        let config = PidConfig {
            output_limit: limit,
            derivative: if measurement { DerivativeSource::Measurement } else { DerivativeSource::YawRate },
            ..PidConfig::default()
        };
        let mut pid = HeadingPid::new(config).unwrap();
        let mut t = 0u64;
        for (dt, setpoint, yaw, rate) in samples {
            t += dt;
            let out = pid.update(t, setpoint, yaw, rate).unwrap();
            prop_assert!(out.output.is_finite() && out.output.abs() <= limit);
            prop_assert!(out.error_rad > -PI && out.error_rad <= PI);
            prop_assert!(pid.integral().abs() <= config.integral_limit);
            if out.in_deadband {
                prop_assert_eq!(out.output, 0.0);
            }
        }
    }
}
