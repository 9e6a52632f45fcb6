//! The IMU task: bring the BNO055 up, then read one burst per sample at the configured rate.
//!
//! A chip that stops answering is brought up again after `reinit_after_failures` consecutive failed samples;
//! a port that vanishes is reopened with backoff. While there is no heading the controller stops the wheels
//! (its stale-heading guard) and the EKF only predicts.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use bno055::Bno055;

use super::{DeviceState, Input, Shared};
use crate::clock::HostClock;

/// What the IMU task needs.
#[derive(Debug, Clone)]
pub struct ImuTaskConfig {
    pub port: String,
    pub baud: u32,
    pub period: Duration,
    pub reinit_after_failures: u32,
    pub chip: bno055::Config,
    pub reconnect_initial: Duration,
    pub reconnect_max: Duration,
}

/// Read timeout of the IMU port. A sample's response (40 bytes) takes 3.5 ms at 115200 baud.
const IMU_READ_TIMEOUT: Duration = Duration::from_millis(20);

/// Runs the IMU task until shutdown.
pub fn run(cfg: ImuTaskConfig, shared: Arc<Shared>) {
    let mut backoff = cfg.reconnect_initial;
    while !shared.shutdown.load(Ordering::SeqCst) {
        shared.set_imu_state(DeviceState::Configuring);
        match session(&cfg, &shared) {
            Ok(()) => break,
            Err(e) => {
                shared.imu_sessions_failed.fetch_add(1, Ordering::Relaxed);
                shared.set_imu_state(DeviceState::Lost);
                shared.log_warn("imu", format!("IMU: {e}; retrying in {backoff:?}"));
                shared.sleep_unless_shutdown(backoff);
                backoff = (backoff * 2).min(cfg.reconnect_max);
            }
        }
    }
    shared.set_imu_state(DeviceState::Stopped);
}

fn session(cfg: &ImuTaskConfig, shared: &Arc<Shared>) -> Result<(), String> {
    let port = serialport::new(&cfg.port, cfg.baud)
        .timeout(IMU_READ_TIMEOUT)
        .open()
        .map_err(|e| format!("cannot open {} at {} baud: {e}", cfg.port, cfg.baud))?;
    let mut imu = Bno055::new(port, HostClock);
    let report = imu.bring_up(&cfg.chip).map_err(|e| format!("bring-up: {e}"))?;
    shared.log_info(
        "imu",
        format!(
            "BNO055 up (software 0x{:04x}, calibration {:?})",
            report.sw_rev, report.calibration
        ),
    );
    shared.set_imu_state(DeviceState::Streaming);
    let mut failures = 0u32;
    let mut saved_calibration = false;
    let mut next = Instant::now();
    loop {
        if shared.shutdown.load(Ordering::SeqCst) {
            return Ok(());
        }
        shared.imu_busy();
        let read = imu.read_sample();
        if read.is_err() {
            shared.imu_idle();
        }
        match read {
            Ok(sample) => {
                failures = 0;
                shared.set_heading(servo_pid::HeadingSample {
                    stamp_ns: sample.stamp_ns,
                    yaw_rad: f64::from(sample.yaw_rad),
                    yaw_rate_rps: f64::from(sample.yaw_rate_rps),
                });
                let fully = sample.calib.is_fully_calibrated();
                shared.send_input(Input::Imu(sample));
                shared.imu_idle();
                if fully && !saved_calibration {
                    if let Some(path) = &cfg.chip.calibration_file {
                        // Reading the offsets needs CONFIG mode for ~30 ms; the stale guard allows 200 ms.
                        match imu.save_calibration(path) {
                            Ok(_) => {
                                shared.log_info("imu", format!("calibration saved to {}", path.display()))
                            }
                            Err(e) => shared.log_warn("imu", format!("calibration not saved: {e}")),
                        }
                    }
                    saved_calibration = true;
                }
            }
            Err(e) => {
                failures += 1;
                shared.imu_errors.fetch_add(1, Ordering::Relaxed);
                if failures >= cfg.reinit_after_failures {
                    return Err(format!("{failures} samples failed in a row, last: {e}"));
                }
            }
        }
        next += cfg.period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > cfg.period * 5 {
            // Fell behind (a slow retry): do not burst to catch up.
            next = now;
        }
    }
}
