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
    /// Ticks the wheels were held (a source missing).
    pub hold_ticks: u64,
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
    let mut holds = 0u64;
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
    // While a source is missing the wheels hold still and the plan pauses (the controller is not stepped),
    // and it resumes when the source is back. The hold starts two ticks before the controller's own
    // stale-heading latch would fire, so a silent IMU stops the wheels within `heading_stale_ms` of its last
    // sample without ending the plan; the latch stays as the backstop for a stalled control thread.
    let hold_after_ns = ms_to_ns(controller.config().heading_stale_ms)
        .saturating_sub(2 * period.as_nanos() as u64)
        .max(period.as_nanos() as u64);
    let mut holding: Option<Hold> = None;
    let mut next = Instant::now();
    while !shared.shutdown.load(Ordering::SeqCst) {
        let now_ns = monotonic_ns();
        let heading = shared.heading();
        let hold = hold_reason(&shared, heading, now_ns, hold_after_ns);
        if hold != holding {
            match hold {
                Some(h) => shared.log_warn("control", format!("wheels stopped, plan paused: {}", h.name())),
                None => shared.log_info("control", "sources back, plan resumed".into()),
            }
            holding = hold;
        }
        if holding.is_some() {
            holds += 1;
            if let Err(e) = guard.apply(servo_pid::OutputAction::Stop) {
                output_errors += 1;
                shared.log_warn("control", format!("drive output: {e}"));
            }
            sleep_until_next_tick(&mut next, period);
            continue;
        }
        let input = ControlInput {
            stamp_ns: now_ns,
            heading,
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
        sleep_until_next_tick(&mut next, period);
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
        hold_ticks: holds,
        stop_reason: controller.stop_reason().cloned(),
        output_errors,
    }
}

/// Why the wheels are held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hold {
    /// The radar is not streaming (no velocity, no travelled distance).
    Radar,
    /// The newest IMU heading is too old.
    Imu,
}

impl Hold {
    fn name(self) -> &'static str {
        match self {
            Hold::Radar => "radar not streaming",
            Hold::Imu => "IMU heading stale",
        }
    }
}

fn hold_reason(
    shared: &Shared,
    heading: Option<servo_pid::HeadingSample>,
    now_ns: u64,
    hold_after_ns: u64,
) -> Option<Hold> {
    let imu_stale = heading.is_none_or(|h| now_ns.saturating_sub(h.stamp_ns) > hold_after_ns);
    if imu_stale {
        Some(Hold::Imu)
    } else if shared.radar_state() != super::DeviceState::Streaming {
        Some(Hold::Radar)
    } else {
        None
    }
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms.max(0.0) * 1e6) as u64
}

/// Fixed-rate ticks: sleeps until `next + period`; after an overrun the schedule restarts from now (no burst
/// of catch-up ticks).
fn sleep_until_next_tick(next: &mut Instant, period: Duration) {
    *next += period;
    let now = Instant::now();
    if *next > now {
        std::thread::sleep(*next - now);
    } else {
        *next = now;
    }
}
