//! The control task: at the drive rate, run the plan executor + heading PID on the newest IMU heading and the
//! estimator's travelled distance, and drive the servos. Every exit path stops the wheels (the stop pulse,
//! then PWM off): the output lives in a `DriveGuard`.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use servo_pid::{ControlInput, Controller, DriveGuard, DriveOutput, StopReason};

use super::Shared;
use crate::clock::monotonic_ns;
use crate::record::RecordEvent;

/// What the control task ended with.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Why the controller stopped, if it did.
    pub stop_reason: Option<StopReason>,
    /// Output errors seen.
    pub output_errors: u64,
}

/// Runs the control loop until shutdown. Sets `shared.plan_done` when the plan completes.
pub fn run(
    mut controller: Controller,
    output: Box<dyn DriveOutput + Send>,
    period: Duration,
    shared: Arc<Shared>,
) -> ControlSummary {
    let mut guard = DriveGuard::new(output);
    let mut ticks = 0u64;
    let mut output_errors = 0u64;
    let mut last_mode = None;
    // The plan starts once both devices deliver: before that the wheels hold still (stop pulses), and the
    // controller's stale-heading guard is not armed by a bring-up that takes a second.
    let mut waiting_logged = false;
    let devices_up = |s: &Shared| s.heading().is_some() && s.radar_state() == super::DeviceState::Streaming;
    while !(shared.shutdown.load(Ordering::SeqCst) || devices_up(&shared)) {
        if !waiting_logged {
            shared.log_info(
                "control",
                "waiting for the IMU heading and the radar before starting the plan".into(),
            );
            waiting_logged = true;
        }
        if let Err(e) = guard.apply(servo_pid::OutputAction::Stop) {
            output_errors += 1;
            shared.log_warn("control", format!("drive output: {e}"));
        }
        std::thread::sleep(period);
    }
    let mut next = Instant::now();
    while !shared.shutdown.load(Ordering::SeqCst) {
        let input = ControlInput {
            stamp_ns: monotonic_ns(),
            heading: shared.heading(),
            distance_travelled_m: shared.distance(),
        };
        let cmd = controller.step(&input);
        ticks += 1;
        if let Err(e) = guard.apply(cmd.action) {
            output_errors += 1;
            shared.log_warn("control", format!("drive output: {e}"));
            controller.request_stop(format!("drive output failed: {e}"));
        }
        if last_mode != Some(cmd.status.mode) {
            shared.log_info(
                "control",
                format!(
                    "controller {:?} (step {:?})",
                    cmd.status.mode, cmd.status.step_index
                ),
            );
            last_mode = Some(cmd.status.mode);
        }
        if matches!(controller.stop_reason(), Some(StopReason::PlanComplete)) {
            shared.plan_done.store(true, Ordering::SeqCst);
        }
        shared.record(RecordEvent::Control(cmd));
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    controller.request_stop("shutdown");
    let cmd = controller.step(&ControlInput {
        stamp_ns: monotonic_ns(),
        heading: shared.heading(),
        distance_travelled_m: shared.distance(),
    });
    shared.record(RecordEvent::Control(cmd));
    if let Err(e) = guard.shutdown() {
        output_errors += 1;
        shared.log_warn("control", format!("stopping the wheels: {e}"));
    }
    ControlSummary {
        ticks,
        stop_reason: controller.stop_reason().cloned(),
        output_errors,
    }
}
