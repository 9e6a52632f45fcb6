//! Serves an emulated BNO055 on a pseudo-terminal and prints the slave path, so any driver can open it as a
//! serial port (Adafruit's Python driver: `tests/adafruit/check_emulator.py`).
//!
//! ```text
//! cargo run -p bno055 --example emulator_pty -- [--seed N] [--yaw-rad Y] [--pitch-rad P] [--roll-rad R]
//!     [--yaw-rate-rps W] [--overrun-rate F] [--seconds S]
//! ```
//! Prints `PTY <path>` on the first line once the chip has booted, then serves until `--seconds` have passed
//! (default: forever) or it is killed. With `--yaw-rate-rps` the true yaw turns at that rate.

use std::io::Write;
use std::time::{Duration, Instant};

use bno055::emulator::{EmulatorConfig, Faults, PtyEmulator, Truth};

fn main() {
    if let Err(e) = run() {
        eprintln!("emulator_pty: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let mut seed = 0u64;
    let mut truth = Truth::default();
    let mut overrun_rate = 0.0;
    let mut seconds: Option<f64> = None;
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let value = args.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let num = |v: &str| v.parse::<f64>().map_err(|e| format!("{flag} {v}: {e}"));
        match flag.as_str() {
            "--seed" => seed = value.parse().map_err(|e| format!("--seed {value}: {e}"))?,
            "--yaw-rad" => truth.yaw_rad = num(&value)?,
            "--pitch-rad" => truth.pitch_rad = num(&value)?,
            "--roll-rad" => truth.roll_rad = num(&value)?,
            "--yaw-rate-rps" => truth.yaw_rate_rps = num(&value)?,
            "--overrun-rate" => overrun_rate = num(&value)?,
            "--seconds" => seconds = Some(num(&value)?),
            other => return Err(format!("unknown option {other}")),
        }
    }
    let cfg = EmulatorConfig {
        seed,
        faults: Faults {
            overrun_rate,
            ..Faults::default()
        },
        ..EmulatorConfig::default()
    };
    let boot_ns = cfg.boot_ns;
    let pty = PtyEmulator::spawn(cfg).map_err(|e| format!("pseudo-terminal: {e}"))?;
    pty.emulator()
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .set_truth(truth);
    std::thread::sleep(Duration::from_nanos(boot_ns) + Duration::from_millis(50));
    println!("PTY {}", pty.path());
    std::io::stdout().flush().map_err(|e| e.to_string())?;

    let start = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(10));
        let t = start.elapsed().as_secs_f64();
        if truth.yaw_rate_rps != 0.0 {
            let mut now = truth;
            now.yaw_rad = bno055::sample::wrap_pi(truth.yaw_rad + truth.yaw_rate_rps * t);
            pty.emulator()
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .set_truth(now);
        }
        if pty.is_finished() || seconds.is_some_and(|s| t >= s) {
            break;
        }
    }
    pty.stop().map_err(|e| format!("serving the pty: {e}"))
}
