//! The driver against the emulator in memory, on a virtual clock: deterministic and fast. Each test is a
//! quirk of the chip or a failure the driver must report.

use std::f64::consts::PI;
use std::io::{self, Read, Write};

use bno055::calibration::{self, CalibFileError, FILE_LEN};
use bno055::emulator::{Emulator, EmulatorConfig, Faults, Loopback, Truth};
use bno055::registers::page0;
use bno055::sample::wrap_pi;
use bno055::{
    AxisPlacement, Bno055, CalibrationRestore, Clock, Config, Error, ManualClock, OprMode, Page, Status,
    Step, Transient,
};

fn emulator(seed: u64, faults: Faults) -> Emulator {
    Emulator::new(EmulatorConfig {
        seed,
        faults,
        ..EmulatorConfig::default()
    })
}

fn imu(emu: Emulator) -> (Bno055<Loopback<ManualClock>, ManualClock>, ManualClock) {
    let clock = ManualClock::new(0);
    (
        Bno055::new(Loopback::new(emu, clock.clone()), clock.clone()),
        clock,
    )
}

#[test]
fn bring_up_writes_every_configuration_register() {
    let (mut imu, _clock) = imu(emulator(1, Faults::default()));
    let report = imu
        .bring_up(&Config {
            placement: AxisPlacement::P7,
            external_crystal: true,
            ..Config::default()
        })
        .unwrap();
    assert_eq!(report.sw_rev, 0x0311);
    assert_eq!(report.sys_status, 5);
    assert!(matches!(report.calibration, CalibrationRestore::NotConfigured));
    assert_eq!(imu.mode(), Some(OprMode::Ndof));
    let emu = imu.into_inner().emulator;
    assert_eq!(emu.mode(), OprMode::Ndof);
    assert_eq!(emu.register(Page::Zero, page0::UNIT_SEL), 0x06);
    assert_eq!(emu.register(Page::Zero, page0::AXIS_MAP_CONFIG), 0x24);
    assert_eq!(emu.register(Page::Zero, page0::AXIS_MAP_SIGN), 0x05);
    assert_eq!(emu.register(Page::Zero, page0::SYS_TRIGGER), 0x80);
    assert_eq!(emu.stats().resets, 1, "bring-up resets the chip once");
}

#[test]
fn bring_up_waits_out_the_power_on_boot() {
    // The chip is silent for its 500 ms boot; the driver keeps asking for CHIP_ID.
    let (mut imu, clock) = imu(emulator(2, Faults::default()));
    imu.bring_up(&Config::default()).unwrap();
    assert!(clock.now_ns() > 500_000_000 + 650_000_000);
    assert!(imu.stats().no_responses >= 1);
}

#[test]
fn unresponsive_chip_fails_the_first_step_with_no_response() {
    let (mut imu, _clock) = imu(emulator(
        3,
        Faults {
            unresponsive: true,
            ..Faults::default()
        },
    ));
    let e = imu.bring_up(&Config::default()).unwrap_err();
    assert_eq!(e.step, Step::WaitForChip);
    assert!(matches!(e.source, Error::NoResponse { .. }), "{e}");
    assert!(e.to_string().contains("wait for chip"), "{e}");
}

/// A transport that makes the chip go silent at the `nth` request whose second paced piece is `[reg, len]`
/// after `[0xAA, op]`, so each bring-up step can be made to fail.
struct KillAt {
    inner: Loopback<ManualClock>,
    op: u8,
    reg: u8,
    nth: usize,
    seen: usize,
    prev_head: Option<u8>,
}

impl Write for KillAt {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if buf.len() == 2 && buf[0] == 0xAA {
            self.prev_head = Some(buf[1]);
        } else if buf.len() == 2 && self.prev_head == Some(self.op) && buf[0] == self.reg {
            self.seen += 1;
            if self.seen == self.nth {
                self.inner.emulator.set_unresponsive(true);
            }
            self.prev_head = None;
        } else {
            self.prev_head = None;
        }
        self.inner.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Read for KillAt {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.inner.read(buf)
    }
}

#[test]
fn each_bring_up_step_names_itself_when_it_fails() {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("imu.cal");
    let mut offsets = [0u8; 22];
    offsets[18..20].copy_from_slice(&1000i16.to_le_bytes());
    offsets[20..22].copy_from_slice(&500i16.to_le_bytes());
    calibration::save(&cal, &bno055::CalibrationOffsets(offsets)).unwrap();
    let cases = [
        (0x01, page0::CHIP_ID, 1, Step::WaitForChip),
        (0x00, page0::OPR_MODE, 1, Step::ConfigMode),
        (0x01, page0::CHIP_ID, 2, Step::BootWait),
        (0x00, page0::PWR_MODE, 1, Step::PowerMode),
        (0x00, page0::UNIT_SEL, 1, Step::UnitSelect),
        (0x00, page0::AXIS_MAP_CONFIG, 1, Step::AxisRemap),
        (0x00, page0::SYS_TRIGGER, 2, Step::ClockSource),
        (0x00, page0::CALIB_DATA, 1, Step::RestoreCalibration),
        (0x00, page0::OPR_MODE, 2, Step::FusionMode),
        (0x01, page0::SYS_STATUS, 1, Step::CheckStatus),
    ];
    for (op, reg, nth, step) in cases {
        let clock = ManualClock::new(0);
        let port = KillAt {
            inner: Loopback::new(emulator(4, Faults::default()), clock.clone()),
            op,
            reg,
            nth,
            seen: 0,
            prev_head: None,
        };
        let mut imu = Bno055::new(port, clock);
        let e = imu
            .bring_up(&Config {
                calibration_file: Some(cal.clone()),
                ..Config::default()
            })
            .unwrap_err();
        assert_eq!(e.step, step, "{e}");
        assert!(e.to_string().contains(&step.to_string()), "{e}");
    }
}

fn brought_up(seed: u64, faults: Faults) -> (Bno055<Loopback<ManualClock>, ManualClock>, ManualClock) {
    let (mut imu, clock) = imu(emulator(seed, Faults::default()));
    imu.bring_up(&Config::default()).unwrap();
    imu.transport_mut().emulator.set_faults(faults);
    (imu, clock)
}

#[test]
fn yaw_follows_the_truth_with_the_magnetometer_offset() {
    let offset = 0.4;
    let clock = ManualClock::new(0);
    let emu = Emulator::new(EmulatorConfig {
        seed: 5,
        yaw_offset_rad: offset,
        ..EmulatorConfig::default()
    });
    let mut imu = Bno055::new(Loopback::new(emu, clock.clone()), clock.clone());
    imu.bring_up(&Config::default()).unwrap();
    for i in 0..200 {
        let yaw = wrap_pi(i as f64 * 0.05);
        imu.transport_mut().emulator.set_truth(Truth {
            yaw_rad: yaw,
            yaw_rate_rps: 0.5,
            pitch_rad: 0.05,
            ..Truth::default()
        });
        let s = imu.read_sample().unwrap();
        let err = wrap_pi(f64::from(s.yaw_rad) - (yaw + offset));
        assert!(err.abs() < 0.02, "sample {i}: yaw {} truth {yaw}", s.yaw_rad);
        assert!((s.yaw_rate_rps - 0.5).abs() < 0.02);
        // The Euler heading is the clockwise compass heading: yaw ≈ −heading.
        let h = wrap_pi(-f64::from(s.euler_rad[0]));
        assert!(
            wrap_pi(h - (yaw + offset)).abs() < 0.02,
            "heading {}",
            s.euler_rad[0]
        );
        assert!((s.gravity_mps2[2] - 9.8).abs() < 0.1);
        assert!(
            s.gravity_mps2[0] < -0.3,
            "nose-up pitch puts gravity on -x: {:?}",
            s.gravity_mps2
        );
        clock.sleep(std::time::Duration::from_millis(10));
    }
}

#[test]
fn thousand_samples_with_overruns_and_dropped_bytes_none_lost_silently() {
    let seeds: u64 = std::env::var("BNO055_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    for seed in 0..seeds {
        thousand_samples(seed);
    }
}

fn thousand_samples(seed: u64) {
    let faults = Faults {
        overrun_rate: 0.05,
        drop_rx_rate: 0.001,
        drop_tx_rate: 0.001,
        ..Faults::default()
    };
    let (mut imu, clock) = brought_up(100 + seed, faults);
    let (mut ok, mut reported) = (0, 0);
    for i in 0..1000 {
        let yaw = wrap_pi(i as f64 * 0.01);
        imu.transport_mut().emulator.set_truth(Truth {
            yaw_rad: yaw,
            ..Truth::default()
        });
        match imu.read_sample() {
            Ok(s) => {
                ok += 1;
                let err = wrap_pi(f64::from(s.yaw_rad) - yaw);
                assert!(
                    err.abs() < 0.02,
                    "seed {seed} sample {i}: wrong yaw {} vs {yaw}",
                    s.yaw_rad
                );
            }
            Err(e) => {
                reported += 1;
                assert!(e.is_transient(), "seed {seed}: {e}");
            }
        }
        clock.sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(ok + reported, 1000);
    assert!(ok >= 990, "{ok} good samples");
    let es = imu.transport_mut().emulator.stats();
    let ds = imu.stats();
    assert!(es.overruns_injected >= 25, "{es:?}");
    assert!(es.rx_dropped + es.tx_dropped >= 5, "{es:?}");
    // Every injected over-run reply that reached the driver was retried and counted.
    assert!(ds.overrun_retries <= es.overruns_injected);
    assert!(
        ds.overrun_retries + es.tx_dropped >= es.overruns_injected,
        "{ds:?} {es:?}"
    );
    assert!(ds.resyncs >= 1);
}

#[test]
fn persistent_overrun_exhausts_five_attempts() {
    let (mut imu, _clock) = brought_up(
        7,
        Faults {
            overrun_rate: 1.0,
            ..Faults::default()
        },
    );
    let before = imu.stats().attempts;
    match imu.read_sample() {
        Err(Error::RetriesExhausted {
            attempts: 5,
            last: Transient::Status(Status::BusOverRun),
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    assert_eq!(imu.stats().attempts - before, 5);
}

#[test]
fn refusals_are_not_retried() {
    let (mut imu, _clock) = brought_up(8, Faults::default());
    let before = imu.stats().attempts;
    match imu.write_registers(page0::CHIP_ID, &[0]) {
        Err(Error::Refused {
            status: Status::WriteDisabled,
            reg: 0x00,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    match imu.read_registers(page0::RESERVED_3C, &mut [0]) {
        Err(Error::Refused {
            status: Status::InvalidAddress,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    assert_eq!(imu.stats().attempts - before, 2);
    // A configuration register in NDOF mode: WRITE_FAIL is retried, then reported.
    assert!(matches!(
        imu.write_registers(page0::UNIT_SEL, &[0]),
        Err(Error::RetriesExhausted { .. })
    ));
}

#[test]
fn silent_chip_is_reported_and_recovers() {
    let (mut imu, clock) = brought_up(9, Faults::default());
    imu.transport_mut().emulator.set_unresponsive(true);
    let t0 = clock.now_ns();
    let e = imu.read_sample().unwrap_err();
    assert!(matches!(e, Error::NoResponse { waited_ms: 100, .. }), "{e}");
    assert!(e.is_transient());
    assert!(clock.now_ns() - t0 < 200_000_000, "gave up after one timeout");
    imu.transport_mut().emulator.set_unresponsive(false);
    imu.read_sample().unwrap();
}

#[test]
fn a_reply_later_than_the_timeout_is_flushed_not_taken_for_the_next() {
    let (mut imu, _clock) = brought_up(
        10,
        Faults {
            late_rate: 1.0,
            late_ns: 120_000_000,
            ..Faults::default()
        },
    );
    imu.transport_mut().emulator.set_truth(Truth {
        yaw_rad: 1.0,
        ..Truth::default()
    });
    assert!(matches!(imu.read_sample(), Err(Error::NoResponse { .. })));
    // Now replies are on time; the stale one must not be returned as this sample.
    imu.transport_mut().emulator.set_faults(Faults::default());
    imu.transport_mut().emulator.set_truth(Truth {
        yaw_rad: -1.0,
        ..Truth::default()
    });
    let s = imu.read_sample().unwrap();
    assert!((s.yaw_rad + 1.0).abs() < 0.02, "{}", s.yaw_rad);
    // Slightly late replies (inside the 100 ms timeout) are simply waited for.
    imu.transport_mut().emulator.set_faults(Faults {
        late_rate: 1.0,
        late_ns: 40_000_000,
        ..Faults::default()
    });
    let s = imu.read_sample().unwrap();
    assert!((s.yaw_rad + 1.0).abs() < 0.02);
}

#[test]
fn calibration_save_restore_and_corrupt_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bno055.cal");
    let (mut imu, clock) = brought_up(11, Faults::default());
    // Not yet calibrated: refused, nothing written.
    assert!(matches!(
        imu.save_calibration(&path),
        Err(Error::NotCalibrated(_))
    ));
    assert!(!path.exists());
    clock.sleep(std::time::Duration::from_secs(10));
    let saved = imu.save_calibration(&path).unwrap();
    assert_eq!(
        imu.mode(),
        Some(OprMode::Ndof),
        "back in fusion after reading the offsets"
    );
    assert_eq!(std::fs::read(&path).unwrap().len(), FILE_LEN);
    assert_eq!(calibration::load(&path).unwrap(), Some(saved));
    assert_ne!(saved.mag_radius(), 0);

    // Next start: a fresh chip gets the offsets back.
    let (mut imu, _clock) = imu_fresh(12);
    let cfg = Config {
        calibration_file: Some(path.clone()),
        ..Config::default()
    };
    let report = imu.bring_up(&cfg).unwrap();
    assert!(matches!(report.calibration, CalibrationRestore::Restored(o) if o == saved));
    let emu = imu.into_inner().emulator;
    let o = usize::from(page0::CALIB_DATA);
    let on_chip: Vec<u8> = (0..22).map(|k| emu.register(Page::Zero, (o + k) as u8)).collect();
    assert_eq!(on_chip, saved.0);

    // A corrupt file is reported and never written to the chip.
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[10] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let (mut imu, _clock) = imu_fresh(13);
    let report = imu.bring_up(&cfg).unwrap();
    assert!(
        matches!(
            report.calibration,
            CalibrationRestore::Ignored(CalibFileError::BadChecksum { .. })
        ),
        "{:?}",
        report.calibration
    );
    let emu = imu.into_inner().emulator;
    assert!((0..22).all(|k| emu.register(Page::Zero, (o + k) as u8) == 0));

    // A truncated one likewise.
    std::fs::write(&path, &bytes[..FILE_LEN - 5]).unwrap();
    let (mut imu, _clock) = imu_fresh(14);
    let report = imu.bring_up(&cfg).unwrap();
    assert!(matches!(
        report.calibration,
        CalibrationRestore::Ignored(CalibFileError::WrongSize { found, .. }) if found == FILE_LEN - 5
    ));

    // No file at all: first run.
    std::fs::remove_file(&path).unwrap();
    let (mut imu, _clock) = imu_fresh(15);
    assert!(matches!(
        imu.bring_up(&cfg).unwrap().calibration,
        CalibrationRestore::NoFile
    ));
}

fn imu_fresh(seed: u64) -> (Bno055<Loopback<ManualClock>, ManualClock>, ManualClock) {
    imu(emulator(seed, Faults::default()))
}

#[test]
fn imu_mode_heading_starts_at_zero() {
    let clock = ManualClock::new(0);
    let mut emu = Emulator::new(EmulatorConfig {
        seed: 16,
        yaw_offset_rad: 1.0,
        ..EmulatorConfig::default()
    });
    emu.set_truth(Truth {
        yaw_rad: PI / 4.0,
        ..Truth::default()
    });
    let mut imu = Bno055::new(Loopback::new(emu, clock.clone()), clock);
    imu.bring_up(&Config {
        mode: bno055::FusionMode::Imu,
        ..Config::default()
    })
    .unwrap();
    let s = imu.read_sample().unwrap();
    assert!(s.yaw_rad.abs() < 0.02, "{}", s.yaw_rad);
    assert_eq!(s.calib.mag, 0);
}

#[test]
fn config_deserialises_from_the_daemon_toml() {
    let cfg: Config = toml::from_str(
        "placement = \"P5\"\nexternal_crystal = true\ncalibration_file = \"/var/lib/radarmap/bno055.cal\"\nmode = \"IMU\"\n",
    )
    .unwrap();
    assert_eq!(cfg.placement, AxisPlacement::P5);
    assert!(cfg.external_crystal);
    assert_eq!(cfg.mode, bno055::FusionMode::Imu);
    assert_eq!(
        cfg.calibration_file.as_deref(),
        Some(std::path::Path::new("/var/lib/radarmap/bno055.cal"))
    );
    // Defaults: P1, internal oscillator, no file, NDOF.
    assert_eq!(toml::from_str::<Config>("").unwrap(), Config::default());
    // A misspelt key is an error naming it.
    let e = toml::from_str::<Config>("placment = \"P1\"").unwrap_err();
    assert!(e.to_string().contains("placment"), "{e}");
}
