//! The pipeline task: orders the device inputs in time, steps the core, and fans the results out to the
//! recorder, the shared-memory publisher and the controller. It owns the systemd watchdog: if this loop
//! hangs, systemd restarts the service.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use super::metrics::{Histogram, thread_cpu_ns};
use super::{Input, Shared};
use crate::clock::monotonic_ns;
use crate::core::{Core, CoreInput, StepReport};
use crate::record::{PoseRecord, RecordEvent};
use crate::share::{self, MapHeader, MapMsg, PoseMsg, ShareMsg};

/// The merge of the two device streams: an input is stepped once no input with an earlier stamp can still
/// arrive. Each device thread delivers in stamp order and marks the moments it holds a stamped input it has
/// not handed over yet ([`Shared::watermark_ns`]); so a radar frame waits at most for an IMU read in flight
/// (3.5 ms at 115200 baud), not for a fixed window. An input is never held longer than this, whatever a
/// device thread claims: an IMU read that times out and retries on a loaded machine would otherwise hold
/// radar frames for tens of ms (measured: p99 45 ms with a 30 ms cap). What arrives later than this is
/// applied out of order (the EKF re-runs its short history; counted in `CoreStats::out_of_order`).
pub const REORDER_WINDOW_NS: u64 = 6_000_000;

/// Burst allowance of the map publisher's rate limit, maps: frames arrive at about the publish rate with
/// jitter, and a strict minimum interval would hold every early frame's map back by up to a loop period.
const MAP_BURST: f64 = 2.0;

/// Pipeline settings.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// Most maps per second published over shared memory.
    pub map_rate_hz: f64,
    /// Grid snapshots per second into the log.
    pub grid_rate_hz: f64,
    /// STATUS= period.
    pub status_interval: Duration,
    /// Keep the pose after every radar frame in [`PipelineStats::trajectory`] (the demo scores it; a daemon
    /// that runs for days leaves it off).
    pub collect_trajectory: bool,
    /// The fleet publisher, when `[fleet]` is enabled.
    pub fleet: Option<std::sync::Arc<std::sync::Mutex<super::fleet_link::FleetTap>>>,
    /// Where the angle calibration is saved (`radar.calibration_file`; none: not saved).
    pub calibration_file: Option<std::path::PathBuf>,
    /// How often it is saved while running.
    pub calibration_save: Duration,
}

/// What the pipeline measured.
#[derive(Debug, Clone, Default)]
pub struct PipelineStats {
    /// Inputs stepped.
    pub inputs: u64,
    /// CPU time of the pipeline thread in `Core::step` for radar frames, ns (sum; thread CPU clock).
    pub radar_step_ns: u64,
    /// Radar frames stepped.
    pub radar_steps: u64,
    /// CPU time in `Core::step` for IMU samples, ns (sum).
    pub imu_step_ns: u64,
    /// IMU samples stepped.
    pub imu_steps: u64,
    /// CPU time per radar frame in `Core::step`, ns.
    pub radar_cpu: Histogram,
    /// CPU time per IMU sample in `Core::step`, ns.
    pub imu_cpu: Histogram,
    /// CPU time of the pipeline thread per radar frame, all included (merge, step, records, map export
    /// and hand-off), ns: the loop iterations that stepped a radar frame.
    pub radar_iteration_cpu: Histogram,
    /// Frame last byte to the map handed to the publisher's channel, ns, one per published map.
    pub handoff_latency: Histogram,
    /// Frame last byte to the frame stepped by the core (merge wait), ns.
    pub merge_wait: Histogram,
    /// Maps published.
    pub maps_published: u64,
    /// The pose after every radar frame, when collected.
    pub trajectory: Vec<PoseRecord>,
}

#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct Pending {
    stamp_ns: u64,
    arrival: u64,
}

/// Runs the pipeline until the input channel closes (all device tasks ended) or shutdown.
pub fn run(
    mut core: Core,
    cfg: PipelineConfig,
    shared: Arc<Shared>,
    inputs: Receiver<Input>,
    share_tx: Option<super::SyncSenderAdapter>,
) -> (Core, PipelineStats) {
    let mut stats = PipelineStats::default();
    let mut heap: BinaryHeap<Reverse<(Pending, usize)>> = BinaryHeap::new();
    let mut slots: Vec<Option<Input>> = Vec::new();
    let mut free: Vec<usize> = Vec::new();
    let mut arrival = 0u64;
    let mut seq = 0u64;
    let mut last_grid_rec = Instant::now() - Duration::from_secs(3600);
    let mut published_version = u64::MAX;
    let mut recorded_version = u64::MAX;
    let mut newest_radar_stamp = 0u64;
    let mut last_status = Instant::now();
    let mut last_watchdog = Instant::now();
    let mut prev_pose: Option<(f64, f64)> = None;
    let mut distance_m = 0.0f64;
    let grid_period = Duration::from_secs_f64(1.0 / cfg.grid_rate_hz.max(1e-3));
    let mut closed = false;
    let mut map_tokens = MAP_BURST;
    let mut last_refill = Instant::now();
    let map_rate_hz = cfg.map_rate_hz.max(1e-3);
    let mut last_status_json = String::from("{}");
    let mut calibration = CalibrationSaver::new(cfg.calibration_file.clone(), &core, &shared);
    let mut last_calibration_save = Instant::now();
    loop {
        let iteration_cpu0 = thread_cpu_ns();
        let mut stepped_radar = false;
        // Poll quickly while inputs wait for their release.
        let wait = if heap.is_empty() {
            Duration::from_millis(10)
        } else {
            Duration::from_millis(1)
        };
        // Take what arrived.
        let mut push = |input: Input| {
            let p = Pending {
                stamp_ns: input_stamp(&input),
                arrival,
            };
            arrival += 1;
            let slot = match free.pop() {
                Some(i) => {
                    slots[i] = Some(input);
                    i
                }
                None => {
                    slots.push(Some(input));
                    slots.len() - 1
                }
            };
            heap.push(Reverse((p, slot)));
        };
        let received = inputs.recv_timeout(wait);
        // The watermark is read before the channel is drained: whatever a device thread handed over before
        // it went idle is then in the drain.
        let now_ns = monotonic_ns();
        let watermark_ns = shared.watermark_ns(now_ns);
        match received {
            Ok(input) => {
                push(input);
                while let Ok(input) = inputs.try_recv() {
                    push(input);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => closed = true,
        }
        let release_before = if closed {
            u64::MAX
        } else {
            watermark_ns.max(now_ns.saturating_sub(REORDER_WINDOW_NS))
        };
        while let Some(Reverse((p, _))) = heap.peek() {
            if p.stamp_ns > release_before {
                break;
            }
            let Some(Reverse((_, slot))) = heap.pop() else {
                break;
            };
            let Some(input) = slots.get_mut(slot).and_then(Option::take) else {
                continue;
            };
            free.push(slot);
            seq += 1;
            stats.inputs += 1;
            let core_input = match input {
                Input::Radar { stamp_ns, packet } => {
                    newest_radar_stamp = stamp_ns;
                    stepped_radar = true;
                    stats.merge_wait.record(monotonic_ns().saturating_sub(stamp_ns));
                    shared.record(RecordEvent::RadarRaw {
                        seq,
                        stamp_ns,
                        packet: packet.clone(),
                    });
                    CoreInput::Radar { stamp_ns, packet }
                }
                Input::Imu(sample) => {
                    shared.record(RecordEvent::ImuRaw { seq, sample });
                    CoreInput::Imu(sample)
                }
            };
            let t0 = thread_cpu_ns();
            let report = core.step(&core_input);
            let dt = thread_cpu_ns().saturating_sub(t0);
            let pose = pose_record(&core, core_input.stamp_ns());
            match &report {
                StepReport::Radar(r) => {
                    stats.radar_step_ns += dt;
                    stats.radar_steps += 1;
                    stats.radar_cpu.record(dt);
                    shared.record(RecordEvent::Detections {
                        stamp_ns: r.stamp_ns,
                        frame_number: r.frame_number,
                        detections: r.detections.clone(),
                        classes: r.ego.as_ref().map(|e| e.classes.clone()).unwrap_or_default(),
                        mapped: r.mapped.clone(),
                    });
                    shared.record(RecordEvent::EgoVelocity {
                        stamp_ns: r.stamp_ns,
                        frame_number: r.frame_number,
                        result: r.ego.clone().map_err(|e| e.to_string()),
                    });
                    shared.record(RecordEvent::Pose(pose));
                    if cfg.collect_trajectory {
                        stats.trajectory.push(pose);
                    }
                }
                StepReport::RadarRejected { .. } => {
                    shared.update_core_rejections(&core.stats().rejected_by);
                }
                StepReport::Imu { .. } => {
                    stats.imu_step_ns += dt;
                    stats.imu_steps += 1;
                    stats.imu_cpu.record(dt);
                    shared.record(RecordEvent::Pose(pose));
                    if let Some(tx) = &share_tx {
                        let msg = ShareMsg::Pose(pose_msg(&pose));
                        if tx.try_send(msg).is_err() {
                            shared.drops_share.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
            if let Some((px, py)) = prev_pose {
                distance_m += (pose.x_m - px).hypot(pose.y_m - py);
            }
            prev_pose = Some((pose.x_m, pose.y_m));
            shared.set_distance(distance_m);
        }

        // Map out: over shared memory when it changed, into the log at the grid rate.
        let version = core.map_version();
        let refill_s = last_refill.elapsed().as_secs_f64();
        last_refill = Instant::now();
        map_tokens = (map_tokens + refill_s * map_rate_hz).min(MAP_BURST);
        // Nothing to publish before the first radar frame (the empty map would carry no frame stamp).
        let want_pub = (share_tx.is_some() || shared.live_enabled())
            && newest_radar_stamp > 0
            && version != published_version
            && map_tokens >= 1.0;
        let want_rec = version != recorded_version && last_grid_rec.elapsed() >= grid_period;
        if want_pub || want_rec {
            let array = core.grid().to_occupancy_array(crate::MAP_CELL_VALUES);
            shared
                .map_known_cells
                .store(core.grid().known_cell_count() as u64, Ordering::Relaxed);
            shared
                .map_bytes
                .store(core.grid().memory_bytes() as u64, Ordering::Relaxed);
            if want_pub {
                // The live view gets the very map (and stamp) that shared memory gets.
                shared.live_map(newest_radar_stamp, &array);
            }
            if want_pub && let Some(tx) = &share_tx {
                let header = MapHeader::for_array(&array, newest_radar_stamp, "map");
                let msg = ShareMsg::Map(MapMsg {
                    header,
                    cells: array.data.clone(),
                });
                match tx.try_send(msg) {
                    Ok(()) => {
                        stats.maps_published += 1;
                        stats
                            .handoff_latency
                            .record(monotonic_ns().saturating_sub(newest_radar_stamp));
                    }
                    Err(_) => {
                        shared.drops_share.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            if want_pub {
                map_tokens -= 1.0;
                published_version = version;
            }
            if want_rec {
                shared.record(RecordEvent::Grid {
                    stamp_ns: newest_radar_stamp,
                    map: array,
                });
                recorded_version = version;
                last_grid_rec = Instant::now();
            }
        }

        // Fleet: changed tiles, pose and the last status over Zenoh, at their own rates.
        if let Some(f) = &cfg.fleet
            && newest_radar_stamp > 0
            && let Ok(mut f) = f.lock()
        {
            f.tick(&core, newest_radar_stamp, || last_status_json.clone());
        }

        // Health: the watchdog is pinged from here, so a stuck pipeline gets the service restarted.
        if last_watchdog.elapsed() >= Duration::from_millis(500) {
            super::health::watchdog();
            last_watchdog = Instant::now();
        }
        if last_status.elapsed() >= cfg.status_interval {
            let status = shared.diagnostics(last_status.elapsed());
            super::health::status(&status);
            if cfg.fleet.is_some() {
                last_status_json = serde_json::to_string(&status).unwrap_or_default();
            }
            shared.record(RecordEvent::Diagnostics {
                stamp_ns: monotonic_ns(),
                status,
            });
            last_status = Instant::now();
        }
        if last_calibration_save.elapsed() >= cfg.calibration_save {
            calibration.save_if_changed(&core);
            last_calibration_save = Instant::now();
        }
        if stepped_radar {
            stats
                .radar_iteration_cpu
                .record(thread_cpu_ns().saturating_sub(iteration_cpu0));
        }
        if closed && heap.is_empty() {
            break;
        }
        if shared.pipeline_stop.load(Ordering::SeqCst) && heap.is_empty() {
            break;
        }
    }
    // The last rejection window is judged too.
    core.finish();
    if calibration.finish(&core)
        && let Some(path) = &cfg.calibration_file
    {
        shared.log_info("radar", format!("angle calibration saved to {}", path.display()));
    }
    shared.update_core_rejections(&core.stats().rejected_by);
    if let Some(f) = &cfg.fleet
        && let Ok(mut f) = f.lock()
    {
        f.flush(&core, newest_radar_stamp);
    }
    (core, stats)
}

fn input_stamp(i: &Input) -> u64 {
    match i {
        Input::Radar { stamp_ns, .. } => *stamp_ns,
        Input::Imu(s) => s.stamp_ns,
    }
}

/// The EKF's pose as a log record.
pub fn pose_record(core: &Core, stamp_ns: u64) -> PoseRecord {
    let s = core.ekf().state();
    let p = core.ekf().covariance();
    let mut covariance = [0.0; 9];
    for r in 0..3 {
        for c in 0..3 {
            covariance[r * 3 + c] = p[r][c];
        }
    }
    PoseRecord {
        stamp_ns,
        x_m: s.x_m,
        y_m: s.y_m,
        yaw_rad: s.yaw_rad,
        v_forward_mps: s.v_forward_mps,
        v_lateral_mps: s.v_lateral_mps,
        yaw_rate_rps: s.yaw_rate_rps,
        covariance,
    }
}

fn pose_msg(p: &PoseRecord) -> PoseMsg {
    PoseMsg {
        seq: 0,
        stamp_ns: p.stamp_ns,
        x_m: p.x_m,
        y_m: p.y_m,
        yaw_rad: p.yaw_rad,
        v_forward_mps: p.v_forward_mps,
        v_lateral_mps: p.v_lateral_mps,
        yaw_rate_rps: p.yaw_rate_rps,
        covariance: p.covariance,
        frame_id: share::frame_id("map"),
    }
}

/// Saves the core's angle calibration when it has taken frames since the last save (or since the start).
/// The file is written on a thread of its own: an SD card's sync can take longer than a radar frame.
struct CalibrationSaver {
    writer: Option<(
        std::sync::mpsc::SyncSender<ekf::AzimuthCalibrationState>,
        std::thread::JoinHandle<bool>,
    )>,
    handed_frames: u64,
}

impl CalibrationSaver {
    fn new(path: Option<std::path::PathBuf>, core: &Core, shared: &Arc<Shared>) -> Self {
        let writer = path.and_then(|path| {
            let (tx, rx) = std::sync::mpsc::sync_channel::<ekf::AzimuthCalibrationState>(1);
            let sh = shared.clone();
            std::thread::Builder::new()
                .name("calibration".into())
                .spawn(move || write_calibrations(&path, &rx, &sh))
                .map_err(|e| shared.log_warn("radar", format!("angle calibration not saved: {e}")))
                .ok()
                .map(|t| (tx, t))
        });
        CalibrationSaver {
            writer,
            handed_frames: core.azimuth_calibration().state().frames_used,
        }
    }

    /// Hands the state to the writer when frames were added; a writer still busy with the last one skips
    /// this one (the next save has it).
    fn save_if_changed(&mut self, core: &Core) {
        let Some((tx, _)) = &self.writer else {
            return;
        };
        let state = core.azimuth_calibration().state();
        if state.frames_used != self.handed_frames {
            let frames = state.frames_used;
            if tx.try_send(state).is_ok() {
                self.handed_frames = frames;
            }
        }
    }

    /// The last state, waited for: true when the file holds it.
    fn finish(self, core: &Core) -> bool {
        let Some((tx, thread)) = self.writer else {
            return false;
        };
        let state = core.azimuth_calibration().state();
        let changed = state.frames_used != self.handed_frames;
        if changed {
            let _ = tx.send(state);
        }
        drop(tx);
        thread.join().unwrap_or(false) && changed
    }
}

/// The writer thread: every state it is handed, until the channel closes. True when the last write worked.
fn write_calibrations(
    path: &std::path::Path,
    rx: &std::sync::mpsc::Receiver<ekf::AzimuthCalibrationState>,
    shared: &Shared,
) -> bool {
    let (mut failures, mut ok) = (0u64, false);
    for state in rx {
        match crate::calibration::save(path, &state) {
            Ok(()) => {
                if failures > 0 {
                    shared.log_info(
                        "radar",
                        format!("angle calibration saved to {} again", path.display()),
                    );
                }
                failures = 0;
                ok = true;
            }
            Err(e) => {
                // The first failure says why; a later success says it works again.
                if failures == 0 {
                    shared.log_warn(
                        "radar",
                        format!("{e} (the next run starts from the last saved one)"),
                    );
                }
                failures += 1;
                ok = false;
            }
        }
    }
    ok
}
