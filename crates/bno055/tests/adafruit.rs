//! The emulator checked by a driver nobody here wrote: Adafruit's Python driver (`adafruit-bno055`, with
//! `pyserial`) runs `begin()` in NDOF mode and reads the quaternion over a pseudo-terminal served by the
//! emulator in this process. See `tests/adafruit/check_emulator.py`.
//!
//! Skips, saying why, when python3 or the two packages are missing, unless `BNO055_REQUIRE_ADAFRUIT=1`
//! (set it in CI after `pip install --no-deps adafruit-bno055 pyserial`), which turns the skip into a failure.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bno055::MonotonicClock;
use bno055::emulator::{self, Emulator, EmulatorConfig, Truth};
use serialport::{SerialPort, TTYPort};

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

fn skip(why: &str) {
    if std::env::var("BNO055_REQUIRE_ADAFRUIT").is_ok_and(|v| v == "1") {
        panic!("BNO055_REQUIRE_ADAFRUIT=1 but {why}");
    }
    println!("SKIPPED: {why} (pip install --no-deps adafruit-bno055 pyserial)");
}

#[test]
fn adafruit_python_driver_reads_the_emulated_orientation() {
    let probe = Command::new(python())
        .args(["-c", "import serial, Adafruit_BNO055.BNO055"])
        .output();
    match probe {
        Err(e) => return skip(&format!("cannot run {}: {e}", python())),
        Ok(o) if !o.status.success() => {
            return skip(&format!(
                "{} lacks pyserial or adafruit-bno055: {}",
                python(),
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
        Ok(_) => {}
    }

    let (yaw, pitch, roll) = (0.6, 0.1, -0.2);
    let (mut master, mut slave) = TTYPort::pair().expect("pseudo-terminal pair");
    master.set_timeout(Duration::from_millis(1)).unwrap();
    slave.set_timeout(Duration::from_millis(1)).unwrap();
    let path = slave.name().expect("slave path");
    let mut emu = Emulator::new(EmulatorConfig {
        seed: 3,
        ..EmulatorConfig::default()
    });
    emu.set_truth(Truth {
        yaw_rad: yaw,
        pitch_rad: pitch,
        roll_rad: roll,
        ..Truth::default()
    });
    let emu = Arc::new(Mutex::new(emu));
    let stop = Arc::new(AtomicBool::new(false));
    let (e, s) = (emu.clone(), stop.clone());
    let server = std::thread::spawn(move || emulator::serve(&e, &mut master, &MonotonicClock::new(), &s));
    // Adafruit's begin() assumes a chip that has long been powered: wait out the emulated power-on boot.
    let t0 = Instant::now();
    while emu.lock().unwrap().is_booting() && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(10));
    }

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/adafruit/check_emulator.py");
    let out = Command::new(python())
        .arg(&script)
        .args(["--port", &path])
        .args(["--yaw-rad", &yaw.to_string()])
        .args(["--pitch-rad", &pitch.to_string()])
        .args(["--roll-rad", &roll.to_string()])
        .output()
        .expect("run check_emulator.py");
    stop.store(true, Ordering::Relaxed);
    let _ = server.join();
    drop(slave);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "check_emulator.py failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("PASS"), "{stdout}");
    let stats = emu.lock().unwrap().stats();
    assert!(stats.resets >= 1, "Adafruit's begin() resets the chip: {stats:?}");
}
