//! Shared by the `record_*` tests: a synthetic run (a robot driving down a corridor), the events the live
//! pipeline would record for it, and the Python reader.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use radarmap::core::{Core, CoreConfig, CoreInput, StepReport};
use radarmap::record::{Diagnostics, LogLevel, PoseRecord, RecordEvent, RecorderConfig};

/// First stamp of the synthetic run, ns.
pub const T0_NS: u64 = 5_000_000_000;
/// IMU period, ns (100 Hz).
pub const IMU_PERIOD_NS: u64 = 10_000_000;
/// Radar period, ns (15 Hz).
pub const RADAR_PERIOD_NS: u64 = 66_666_667;
/// Forward speed, m/s.
pub const SPEED_MPS: f64 = 0.2;

struct Lcg(u64);

impl Lcg {
    fn next_f32(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// Static wall points of a 3 m wide corridor closed at x = 12 m.
fn walls() -> Vec<[f64; 2]> {
    let mut v = Vec::new();
    let mut x = -1.0;
    while x <= 12.0 {
        v.push([x, 1.5]);
        v.push([x, -1.5]);
        x += 0.2;
    }
    let mut y = -1.5;
    while y <= 1.5 {
        v.push([12.0, y]);
        y += 0.2;
    }
    v
}

/// Seconds of one leg down (or back up) the corridor.
pub const LEG_S: f64 = 50.0;

/// Robot x and forward velocity at `t_s`: SPEED down the corridor for LEG_S, then back (reversing, yaw 0).
pub fn robot_x(t_s: f64) -> (f64, f64) {
    let leg = (t_s / LEG_S).floor();
    let into = t_s - leg * LEG_S;
    if (leg as i64) % 2 == 0 {
        (SPEED_MPS * into, SPEED_MPS)
    } else {
        (SPEED_MPS * (LEG_S - into), -SPEED_MPS)
    }
}

/// One radar packet at time `t_s` into the run (robot at x = [`robot_x`], y = 0, yaw 0; radar 0.1 m ahead).
pub fn radar_packet(frame_number: u32, t_s: f64, rng_seed: u64) -> Vec<u8> {
    let mut rng = Lcg(rng_seed ^ u64::from(frame_number).wrapping_mul(0x9E37_79B9));
    let (x, v) = robot_x(t_s);
    let p = [x + 0.1, 0.0];
    let mut points = Vec::new();
    let mut side = Vec::new();
    for (i, w) in walls().iter().enumerate() {
        if !(i + frame_number as usize).is_multiple_of(3) {
            continue;
        }
        let (dx, dy) = (w[0] - p[0], w[1] - p[1]);
        let r = (dx * dx + dy * dy).sqrt();
        if !(0.3..=6.0).contains(&r) || dx <= 0.0 || dy.abs() > dx * 1.7 {
            continue;
        }
        // Static: range rate = -v . r_hat (positive = moving away).
        let doppler = -(v * dx / r);
        points.push(awr1843::Point {
            x_m: (-dy) as f32 + 0.01 * rng.next_f32(),
            y_m: dx as f32 + 0.01 * rng.next_f32(),
            z_m: 0.05 * rng.next_f32(),
            doppler_mps: doppler as f32 + 0.005 * rng.next_f32(),
        });
        side.push(awr1843::SideInfo {
            snr_centi_db: 150 + (100.0 * rng.next_f32()) as i16,
            noise_centi_db: 40,
        });
    }
    // A walker: wrong Doppler for a static point.
    points.push(awr1843::Point {
        x_m: 0.3,
        y_m: 2.0,
        z_m: 0.0,
        doppler_mps: 0.8,
    });
    side.push(awr1843::SideInfo {
        snr_centi_db: 120,
        noise_centi_db: 40,
    });
    awr1843::Frame::from_detections(frame_number, &points, &side).to_bytes()
}

/// One IMU sample (yaw about 0 with noise; every float field set to something awkward).
pub fn imu_sample(stamp_ns: u64, rng: &mut u64) -> bno055::Sample {
    let mut g = Lcg(*rng);
    let mut n = || g.next_f32();
    let s = bno055::Sample {
        stamp_ns,
        gyro_rps: [0.01 * n(), 0.01 * n(), 0.002 * n()],
        euler_rad: [0.001 * n(), 0.01 * n(), 0.01 * n()],
        quat_wxyz: [1.0 - 1e-6 * n().abs(), 1e-4 * n(), 1e-4 * n(), 5e-4 * n()],
        lin_accel_mps2: [0.1 * n(), 0.1 * n(), 0.1 * n()],
        gravity_mps2: [0.01 * n(), 0.01 * n(), 9.80665 + 0.01 * n()],
        temp_c: 31,
        calib: bno055::CalibStatus {
            sys: 3,
            gyro: 3,
            accel: 2,
            mag: 1,
        },
        yaw_rad: 0.001 * n(),
        yaw_rate_rps: 0.002 * n(),
    };
    *rng = g.0;
    s
}

/// The raw inputs of `seconds` of driving, in time order, numbered by `seq`.
pub fn synthetic_inputs(seconds: f64, seed: u64) -> Vec<(u64, CoreInput)> {
    synthetic_stream(seconds, seed).collect()
}

/// As [`synthetic_inputs`], generated as they are consumed.
pub fn synthetic_stream(seconds: f64, seed: u64) -> impl Iterator<Item = (u64, CoreInput)> {
    let end = T0_NS + (seconds * 1e9) as u64;
    let (mut t_imu, mut t_radar) = (T0_NS, T0_NS + 3_000_000);
    let mut frame = 1u32;
    let mut rng = seed;
    let mut seq = 0u64;
    std::iter::from_fn(move || {
        if t_imu >= end && t_radar >= end {
            return None;
        }
        let input = if t_imu <= t_radar {
            let s = CoreInput::Imu(imu_sample(t_imu, &mut rng));
            t_imu += IMU_PERIOD_NS;
            s
        } else {
            let t_s = (t_radar - T0_NS) as f64 * 1e-9;
            let r = CoreInput::Radar {
                stamp_ns: t_radar,
                packet: radar_packet(frame, t_s, seed),
            };
            frame += 1;
            t_radar += RADAR_PERIOD_NS;
            r
        };
        seq += 1;
        Some((seq - 1, input))
    })
}

/// Writes a log of the raw inputs of `seconds` of driving into `dir` (rotating every 10 minutes, as the
/// daemon does by default) and returns the recorder's summary.
pub fn write_raw_log(dir: &Path, seconds: f64, seed: u64) -> radarmap::record::Summary {
    let mut cfg = recorder_config(dir, CONFIG_TOML);
    cfg.segment_max_ns = 600_000_000_000;
    let mut rec = radarmap::record::Recorder::create_at(&cfg, T0_NS).expect("recorder");
    for (seq, input) in synthetic_stream(seconds, seed) {
        let t = input.stamp_ns();
        let ev = match input {
            CoreInput::Radar { stamp_ns, packet } => RecordEvent::RadarRaw {
                seq,
                stamp_ns,
                packet,
            },
            CoreInput::Imu(sample) => RecordEvent::ImuRaw { seq, sample },
        };
        rec.record(&ev).expect("record");
        rec.tick(t).expect("tick");
    }
    rec.finish().expect("finish")
}

/// A control tick.
pub fn drive_command(stamp_ns: u64) -> servo_pid::DriveCommand {
    servo_pid::DriveCommand {
        stamp_ns,
        action: servo_pid::OutputAction::Pulses {
            left_us: 1550,
            right_us: 1450,
        },
        wheels: servo_pid::WheelSpeeds {
            left: 0.5,
            right: 0.5,
        },
        left_us: Some(1550),
        right_us: Some(1450),
        status: servo_pid::ControllerStatus {
            mode: servo_pid::ControllerMode::Straight,
            step_index: Some(0),
            setpoint_rad: Some(0.0),
            pid: Default::default(),
            remaining_rad: None,
            forward: 0.5,
            stop_reason: None,
        },
    }
}

/// What the live pipeline does with `inputs`: steps a core and turns every step into record events (the
/// raw input first), plus a grid every `grid_every_s`, control at 10 Hz, diagnostics and a log line at
/// 1 Hz. Returns the events and the core.
pub fn live_run(inputs: &[(u64, CoreInput)], cfg: CoreConfig, grid_every_s: f64) -> (Vec<RecordEvent>, Core) {
    let mut core = Core::new(cfg).expect("core");
    let mut events = vec![RecordEvent::CliExchange {
        stamp_ns: T0_NS - 1_000_000,
        sent: "sensorStart".into(),
        reply: "sensorStart\nDone\nmmwDemo:/>".into(),
        ok: true,
    }];
    let grid_period = (grid_every_s * 1e9) as u64;
    let (mut next_grid, mut next_ctl, mut next_diag) = (T0_NS + grid_period, T0_NS, T0_NS);
    for (seq, input) in inputs {
        let t = input.stamp_ns();
        events.push(match input {
            CoreInput::Radar { stamp_ns, packet } => RecordEvent::RadarRaw {
                seq: *seq,
                stamp_ns: *stamp_ns,
                packet: packet.clone(),
            },
            CoreInput::Imu(s) => RecordEvent::ImuRaw {
                seq: *seq,
                sample: *s,
            },
        });
        let report = core.step(input);
        if let StepReport::Radar(r) = &report {
            events.push(RecordEvent::Detections {
                stamp_ns: r.stamp_ns,
                frame_number: r.frame_number,
                detections: r.detections.clone(),
                classes: r.ego.as_ref().map(|e| e.classes.clone()).unwrap_or_default(),
                mapped: r.mapped.clone(),
            });
            events.push(RecordEvent::EgoVelocity {
                stamp_ns: r.stamp_ns,
                frame_number: r.frame_number,
                result: r.ego.clone().map_err(|e| e.to_string()),
            });
        }
        let st = core.ekf().state();
        let pose = core.ekf().pose();
        events.push(RecordEvent::Pose(PoseRecord {
            stamp_ns: t,
            x_m: pose.x_m,
            y_m: pose.y_m,
            yaw_rad: pose.yaw_rad,
            v_forward_mps: st.v_forward_mps,
            v_lateral_mps: 0.0,
            yaw_rate_rps: st.yaw_rate_rps,
            covariance: [0.0; 9],
        }));
        if t >= next_ctl {
            events.push(RecordEvent::Control(drive_command(t)));
            next_ctl += 100_000_000;
        }
        if t >= next_grid {
            events.push(RecordEvent::Grid {
                stamp_ns: t,
                map: core.grid().to_occupancy_array(radarmap::MAP_CELL_VALUES),
            });
            next_grid += grid_period;
        }
        if t >= next_diag {
            events.push(RecordEvent::Diagnostics {
                stamp_ns: t,
                status: Diagnostics {
                    radar_state: "streaming".into(),
                    imu_state: "ok".into(),
                    radar_hz: 15.0,
                    imu_hz: 100.0,
                    drops: vec![("record".into(), 0)],
                    ..Default::default()
                },
            });
            events.push(RecordEvent::Log {
                stamp_ns: t,
                level: LogLevel::Info,
                target: "radarmap::test".into(),
                message: format!("tick at {t}"),
            });
            next_diag += 1_000_000_000;
        }
    }
    (events, core)
}

/// A recorder config in `dir` with the default config text.
pub fn recorder_config(dir: &Path, config_toml: &str) -> RecorderConfig {
    let log = radarmap::config::LogSection {
        dir: dir.to_path_buf(),
        ..Default::default()
    };
    RecorderConfig::from_log_section(&log, config_toml, "sensorStop\nsensorStart\n", Default::default())
}

/// The config text the tests record (lead's defaults, small cells, no devices).
pub const CONFIG_TOML: &str = "preset = \"default\"\n";

/// Runs `crates/daemon/tests/py/check_mcap.py` with `args`. `None` = skipped (python or its packages
/// missing, and RADARMAP_REQUIRE_INTEROP is not set); panics on a failed check.
pub fn python_check(args: &[String]) -> Option<serde_json::Value> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("py/check_mcap.py");
    let require = std::env::var("RADARMAP_REQUIRE_INTEROP").is_ok_and(|v| v == "1");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = Command::new(&python)
        .args(["-c", "import mcap, mcap_protobuf, google.protobuf"])
        .output();
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            let msg = format!(
                "SKIPPED: {python} lacks the mcap / mcap-protobuf-support packages \
                 (pip install mcap mcap-protobuf-support): {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
            assert!(!require, "RADARMAP_REQUIRE_INTEROP=1 but {msg}");
            eprintln!("{msg}");
            return None;
        }
        Err(e) => {
            let msg = format!("SKIPPED: cannot run {python}: {e}");
            assert!(!require, "RADARMAP_REQUIRE_INTEROP=1 but {msg}");
            eprintln!("{msg}");
            return None;
        }
    }
    let out = Command::new(&python)
        .arg(&script)
        .args(args)
        .output()
        .expect("run check_mcap.py");
    assert!(
        out.status.success(),
        "check_mcap.py {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).expect("check_mcap.py prints JSON"))
}
