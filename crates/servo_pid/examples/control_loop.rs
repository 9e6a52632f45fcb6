//! The whole control loop on the simulated output: plan → controller → `SimOutput` → a kinematic robot
//! (tests/common) → heading back to the controller, at 50 Hz in real time, until the plan ends or SIGINT/SIGTERM.
//! Every pulse command is written to a file as `stamp_ns left_us right_us` (`off` = PWM disabled).
//!
//! ```text
//! cargo run -p servo_pid --example control_loop -- --pulses /tmp/pulses.txt \
//!     [--plan crates/servo_pid/examples/plans/thesis_box.toml] [--tick-ms 20] [--no-realtime]
//! ```
//! Without `--plan` it drives straight for an hour (stop it with Ctrl-C: the last lines are the stop pulse
//! and then `off off`). Exit status: 0 on plan end or signal, 2 on a safety stop, 1 on a usage/setup error.

#[path = "../tests/common/mod.rs"]
mod robot;

use servo_pid::{
    ControlInput, Controller, ControllerConfig, DriveGuard, HeadingSample, Plan, PulseCommand,
    ShutdownSignal, SimOutput, StopReason,
};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const DEFAULT_PLAN: &str =
    "[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"straight\"\nduration_s = 3600.0\nspeed = 1.0\n";

struct Args {
    plan: Option<PathBuf>,
    pulses: PathBuf,
    tick_ms: u64,
    realtime: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut plan = None;
    let mut pulses = None;
    let mut tick_ms = 20;
    let mut realtime = true;
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--plan" => plan = Some(PathBuf::from(it.next().ok_or("--plan needs a file")?)),
            "--pulses" => pulses = Some(PathBuf::from(it.next().ok_or("--pulses needs a file")?)),
            "--tick-ms" => {
                let v = it.next().ok_or("--tick-ms needs a number")?;
                tick_ms = v.parse().map_err(|e| format!("--tick-ms {v}: {e}"))?;
                if tick_ms == 0 {
                    return Err("--tick-ms must be > 0".into());
                }
            }
            "--no-realtime" => realtime = false,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(Args {
        plan,
        pulses: pulses.ok_or("--pulses <file> is required")?,
        tick_ms,
        realtime,
    })
}

fn format_pulse(p: &PulseCommand) -> String {
    let us = |v: Option<u16>| v.map_or_else(|| "off".to_string(), |u| u.to_string());
    format!("{} {} {}\n", p.stamp_ns, us(p.left_us), us(p.right_us))
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("control_loop: {e}");
            ExitCode::from(1)
        }
    }
}

fn run() -> Result<ExitCode, Box<dyn std::error::Error>> {
    let args = parse_args()?;
    // Signals first: from here on SIGINT/SIGTERM only set the flag.
    let shutdown = ShutdownSignal::install()?;
    let plan = match &args.plan {
        Some(path) => Plan::load(path)?,
        None => Plan::from_toml_str(DEFAULT_PLAN)?,
    };
    let config = ControllerConfig::default();
    let cal = config.calibration;
    let mut controller = Controller::new(plan, config)?;

    let mut file = std::fs::File::create(&args.pulses)?;
    let latest: Arc<Mutex<Option<PulseCommand>>> = Arc::new(Mutex::new(None));
    let sink_latest = Arc::clone(&latest);
    let sim_now_ns = Arc::new(AtomicU64::new(0));
    let sink = Box::new(move |p: PulseCommand| {
        // One unbuffered write per command: the file is complete up to the last command even if killed.
        if let Err(e) = file.write_all(format_pulse(&p).as_bytes()) {
            eprintln!("control_loop: cannot write pulse: {e}");
        }
        if let Ok(mut slot) = sink_latest.lock() {
            *slot = Some(p);
        }
    });
    let mut guard = DriveGuard::new(SimOutput::with_shared_clock(&cal, Arc::clone(&sim_now_ns), sink));

    let mut robot = robot::Robot::thesis();
    let tick_ns = args.tick_ms * 1_000_000;
    let started = Instant::now();
    let mut exit = ExitCode::SUCCESS;
    for tick in 0u64.. {
        if shutdown.requested() {
            eprintln!("control_loop: signal {:?}: stopping", shutdown.signal());
            controller.request_stop("signal");
            break;
        }
        let stamp_ns = tick * tick_ns;
        sim_now_ns.store(stamp_ns, Ordering::Release);
        let heading = HeadingSample {
            stamp_ns,
            yaw_rad: servo_pid::pid::wrap_angle_rad(robot.yaw_rad),
            yaw_rate_rps: robot.yaw_rate_rps,
        };
        let cmd = controller.step(&ControlInput {
            stamp_ns,
            heading: Some(heading),
            distance_travelled_m: robot.distance_m,
        });
        if let Err(e) = guard.apply(cmd.action) {
            eprintln!("control_loop: output error: {e}");
        }
        if let Some(reason) = &cmd.status.stop_reason {
            eprintln!("control_loop: controller stopped: {reason}");
            if !matches!(reason, StopReason::PlanComplete) {
                exit = ExitCode::from(2);
            }
            break;
        }
        // The simulated robot follows what the output actually received.
        let pulse = latest.lock().ok().and_then(|slot| *slot);
        if let Some(p) = pulse {
            robot.command_pulses(&cal, p.left_us, p.right_us);
        }
        robot.advance(tick_ns as f64 * 1e-9);
        if args.realtime {
            let due = Duration::from_nanos((tick + 1) * tick_ns);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
    }
    sim_now_ns.fetch_add(tick_ns, Ordering::AcqRel);
    guard.shutdown()?; // stop pulse, then PWM disabled
    eprintln!(
        "control_loop: done at x = {:.3} m, y = {:.3} m, yaw = {:.1} deg, {:.3} m travelled",
        robot.x_m,
        robot.y_m,
        robot.yaw_rad.to_degrees(),
        robot.distance_m
    );
    Ok(exit)
}
