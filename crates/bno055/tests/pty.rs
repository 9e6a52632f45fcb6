//! The driver against the emulator over a real pseudo-terminal pair (`serialport::TTYPort::pair()`), the
//! emulator serving the master end on a thread in real time, the driver on the slave end like on a Pi.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::Duration;

use bno055::emulator::{self, Emulator, EmulatorConfig, Faults, Truth};
use bno055::sample::wrap_pi;
use bno055::{Bno055, Config, Error, MonotonicClock, OprMode};
use serialport::{SerialPort, TTYPort};

struct Served {
    emu: Arc<Mutex<Emulator>>,
    stop: Arc<AtomicBool>,
    thread: Option<thread::JoinHandle<std::io::Result<()>>>,
}

impl Drop for Served {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(cfg: EmulatorConfig) -> (Served, TTYPort) {
    let (mut master, mut slave) = TTYPort::pair().expect("pseudo-terminal pair");
    master.set_timeout(Duration::from_millis(1)).unwrap();
    slave.set_timeout(Duration::from_millis(5)).unwrap();
    let emu = Arc::new(Mutex::new(Emulator::new(cfg)));
    let stop = Arc::new(AtomicBool::new(false));
    let (e, s) = (emu.clone(), stop.clone());
    let thread = thread::spawn(move || emulator::serve(&e, &mut master, &MonotonicClock::new(), &s));
    (
        Served {
            emu,
            stop,
            thread: Some(thread),
        },
        slave,
    )
}

#[test]
fn bring_up_and_1000_samples_over_a_pty_with_overruns_and_dropped_bytes() {
    let (served, slave) = serve(EmulatorConfig {
        seed: 42,
        yaw_offset_rad: -0.3,
        ..EmulatorConfig::default()
    });
    let mut imu = Bno055::new(slave, MonotonicClock::new());
    let report = imu.bring_up(&Config::default()).expect("bring-up over the pty");
    assert_eq!(report.sw_rev, 0x0311);
    assert_eq!(imu.mode(), Some(OprMode::Ndof));

    served.emu.lock().unwrap().set_faults(Faults {
        overrun_rate: 0.05,
        drop_rx_rate: 0.001,
        drop_tx_rate: 0.001,
        ..Faults::default()
    });
    let (mut ok, mut reported) = (0u32, 0u32);
    for i in 0..1000 {
        let yaw = wrap_pi(i as f64 * 0.007);
        served.emu.lock().unwrap().set_truth(Truth {
            yaw_rad: yaw,
            yaw_rate_rps: 0.7,
            ..Truth::default()
        });
        match imu.read_sample() {
            Ok(s) => {
                ok += 1;
                let err = wrap_pi(f64::from(s.yaw_rad) - (yaw - 0.3));
                assert!(
                    err.abs() < 0.02,
                    "sample {i}: yaw {} but truth {yaw} - 0.3",
                    s.yaw_rad
                );
                assert!(
                    (s.yaw_rate_rps - 0.7).abs() < 0.02,
                    "sample {i}: rate {}",
                    s.yaw_rate_rps
                );
            }
            Err(e) => {
                reported += 1;
                assert!(e.is_transient(), "sample {i}: {e}");
            }
        }
    }
    assert_eq!(ok + reported, 1000);
    // Real time on a shared machine: a starved emulator thread shows up as reported timeouts, never as
    // wrong samples (asserted above), so the floor here is looser than in the deterministic loopback test.
    assert!(ok >= 950, "{ok} good samples, {reported} reported");
    let es = served.emu.lock().unwrap().stats();
    let ds = imu.stats();
    eprintln!("driver {ds:?}\nemulator {es:?}");
    assert!(es.overruns_injected >= 25, "{es:?}");
    assert!(ds.overrun_retries >= 1);
    assert!(ds.overrun_retries <= es.overruns_injected);
}

#[test]
fn an_imu_that_stops_answering_gives_no_response_over_the_pty() {
    let (served, slave) = serve(EmulatorConfig {
        seed: 43,
        ..EmulatorConfig::default()
    });
    let mut imu = Bno055::new(slave, MonotonicClock::new());
    imu.bring_up(&Config::default()).unwrap();
    imu.read_sample().unwrap();
    served.emu.lock().unwrap().set_unresponsive(true);
    assert!(matches!(imu.read_sample(), Err(Error::NoResponse { .. })));
    served.emu.lock().unwrap().set_unresponsive(false);
    imu.read_sample().unwrap();
}

#[test]
fn pty_emulator_opened_by_path_like_a_device() {
    let pty = emulator::PtyEmulator::spawn(EmulatorConfig {
        seed: 44,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let port = serialport::new(pty.path(), 115_200)
        .timeout(Duration::from_millis(5))
        .open_native()
        .expect("open the pty slave by path");
    let mut imu = Bno055::new(port, MonotonicClock::new());
    imu.bring_up(&Config::default()).unwrap();
    pty.emulator().lock().unwrap().set_truth(Truth {
        yaw_rad: -2.0,
        ..Truth::default()
    });
    let t0 = std::time::Instant::now();
    for _ in 0..200 {
        let s = imu.read_sample().unwrap();
        assert!(wrap_pi(f64::from(s.yaw_rad) + 2.0).abs() < 0.02, "{}", s.yaw_rad);
    }
    // Reported, not asserted: a pty has no baud limit, so this is the driver's own pacing overhead.
    eprintln!(
        "200 samples over a pty in {:?}: {:.0} samples/s",
        t0.elapsed(),
        200.0 / t0.elapsed().as_secs_f64()
    );
    drop(imu);
    pty.stop().unwrap();
}
