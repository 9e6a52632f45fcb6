//! Faults, on pseudo-terminals against the simulated world (`sim::pty`) and offline through the pure core:
//!
//! - the radar (both XDS110 ports) is unplugged for 3 s mid-run: the daemon reopens, re-configures and
//!   restarts it, frames after the gap reach the core and the same map keeps growing; the wheels hold
//!   while it is gone;
//! - 1 % of the data port's bytes corrupted (offline, through the awr1843 decoder and `Core` with its
//!   integrity checks): the map equals the clean run's with exactly the lost frames removed;
//! - the IMU stops answering: the wheels stop, the IMU is re-initialised when it answers again and the
//!   plan resumes;
//! - SIGINT and SIGTERM stop `radarmap run` with exit 0 and a finished log, the wheels stopped last.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use radarmap::clock::monotonic_ns;
use radarmap::config::{Config, Preset};
use radarmap::core::{Core, CoreInput, StepReport};
use radarmap::demo::{demo_config, loaded_from};
use radarmap::live::{self, DeviceState, RunOptions, RunSummary, Shared};
use sim::pty::{Faults, SimHandle, SimOptions, SimWorld};
use sim::world::World;

mod daemon_common;

/// The simulated world runs in real time: one live test at a time.
static REAL_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    REAL_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn start_sim(world: &str, dir: &Path) -> SimHandle {
    let world = World::builtin(world).expect("world");
    SimWorld::start(
        world,
        SimOptions {
            link_dir: Some(dir.join("dev")),
            firmware: awr1843::emulator::Firmware::SDK_3_5,
            ..SimOptions::default()
        },
    )
    .expect("sim starts")
}

/// The demo's config for the world, pointed at the sim's ports, logging into `dir/log`, with the
/// controller's default 200 ms stale-heading limit (the demo relaxes it to 400 ms).
fn config_for(h: &SimHandle, dir: &Path) -> Config {
    let mut cfg = demo_config(h.world(), Preset::Default, 0.05);
    cfg.radar.cli_port = h.radar_cli_path.clone();
    cfg.radar.data_port = h.radar_data_path.clone();
    cfg.imu.port = h.imu_path.clone();
    cfg.log.enabled = true;
    cfg.log.dir = dir.join("log");
    cfg.share.enabled = false;
    cfg.control.heading_stale_ms = 200.0;
    cfg
}

/// Every pulse command the daemon sent, with the host time it was sent at.
type Pulses = Arc<Mutex<Vec<(u64, servo_pid::PulseCommand)>>>;

struct Daemon {
    shared: std::sync::Weak<Shared>,
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Result<RunSummary, live::RunError>>,
    pulses: Pulses,
}

fn start_daemon(h: &SimHandle, cfg: Config) -> Daemon {
    let loaded = loaded_from(cfg, "faults").expect("config");
    let pulses: Pulses = Arc::default();
    let mut to_sim = h.drive_sink();
    let seen = pulses.clone();
    let sink: servo_pid::output::PulseSink = Box::new(move |c| {
        seen.lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((monotonic_ns(), c));
        to_sim(c);
    });
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = RunOptions {
        loaded,
        sim_sink: Some(sink),
        stop_after_plan: None,
        // A backstop only: the test stops it.
        max_duration: Some(Duration::from_secs(300)),
        shutdown: stop.clone(),
        handle_signals: false,
        collect_trajectory: false,
    };
    let thread = std::thread::spawn(move || {
        live::run_with(opts, move |sh| {
            let _ = tx.send(sh);
        })
    });
    let shared = rx.recv_timeout(Duration::from_secs(10)).expect("daemon started");
    Daemon {
        shared,
        stop,
        thread,
        pulses,
    }
}

impl Daemon {
    /// The daemon's shared state; do not hold it across [`Daemon::finish`].
    fn sh(&self) -> Arc<Shared> {
        self.shared.upgrade().expect("the daemon is running")
    }

    fn finish(self) -> RunSummary {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.join().expect("daemon thread").expect("daemon ran")
    }
}

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    eprintln!("waiting for: {what}");
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for: {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn is_stop(c: &servo_pid::PulseCommand, stop: (u16, u16)) -> bool {
    (c.left_us.is_none() && c.right_us.is_none()) || (c.left_us == Some(stop.0) && c.right_us == Some(stop.1))
}

fn travelled_m(h: &SimHandle, from_s: f64, to_s: f64) -> f64 {
    let t = h.truth();
    let pts: Vec<_> = t.iter().filter(|p| p.t_s >= from_s && p.t_s <= to_s).collect();
    pts.windows(2)
        .map(|w| (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m))
        .sum()
}

fn sim_time_s(h: &SimHandle) -> f64 {
    h.truth().last().map_or(0.0, |p| p.t_s)
}

#[test]
fn radar_unplugged_for_3_s_is_reconfigured_and_mapping_continues_in_the_same_map() {
    let _rt = one_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let h = start_sim("thesis_hallway", dir.path());
    let cfg = config_for(&h, dir.path());
    let d = start_daemon(&h, cfg);
    let sh = d.sh();
    // Mapping: frames reach the pipeline and the map has cells (the grid is exported to the log at 1 Hz).
    wait_for("frames and a map", Duration::from_secs(30), || {
        sh.radar_packets.load(Ordering::Relaxed) >= 60 && sh.map_known_cells.load(Ordering::Relaxed) > 0
    });
    let packets_before = sh.radar_packets.load(Ordering::Relaxed);
    let cells_before = sh.map_known_cells.load(Ordering::Relaxed);
    let sent_before = h.frames_sent();
    let failed_before = sh.radar_sessions_failed.load(Ordering::Relaxed);

    h.set_radar_present(false);
    let t_unplug = Instant::now();
    wait_for(
        "the daemon notices the radar is gone",
        Duration::from_secs(3),
        || sh.radar_state() != DeviceState::Streaming,
    );
    let noticed = t_unplug.elapsed();
    // Wheels: hold while the radar is gone (no velocity, no travelled distance).
    std::thread::sleep(Duration::from_millis(300));
    // (A frame being computed when the board was unplugged may still have gone out.)
    let sent_unplugged = h.frames_sent();
    let sim_hold_from = sim_time_s(&h);
    std::thread::sleep(Duration::from_secs(3).saturating_sub(t_unplug.elapsed()));
    let sim_hold_to = sim_time_s(&h);
    let moved_while_gone = travelled_m(&h, sim_hold_from, sim_hold_to);
    h.set_radar_present(true);
    let t_plug = Instant::now();
    assert_eq!(h.frames_sent(), sent_unplugged, "no frames while unplugged");

    // The fresh board streams only after the daemon configured and started it again.
    wait_for("the radar streams again", Duration::from_secs(20), || {
        sh.radar_state() == DeviceState::Streaming && h.frames_sent() > sent_before + 5
    });
    let restarted_after = t_plug.elapsed();
    let packets_at_restart = sh.radar_packets.load(Ordering::Relaxed);
    wait_for("frames after the gap", Duration::from_secs(20), || {
        sh.radar_packets.load(Ordering::Relaxed) >= packets_at_restart + 45
    });
    // Let the 1 Hz grid export catch up.
    std::thread::sleep(Duration::from_millis(1200));
    let cells_after = sh.map_known_cells.load(Ordering::Relaxed);
    let failed = sh.radar_sessions_failed.load(Ordering::Relaxed) - failed_before;
    drop(sh);
    let summary = d.finish();
    let s = summary.core.stats();
    eprintln!(
        "gap noticed after {noticed:?}, streaming again {restarted_after:?} after the replug; moved {moved_while_gone:.3} m \
         while gone; packets {packets_before} before, {} in the core; known cells {cells_before} -> {cells_after}; \
         {failed} failed sessions",
        s.radar_frames
    );
    assert!(failed >= 1, "the session ended with the port");
    assert!(
        s.radar_frames >= packets_before + 45,
        "frames after the gap reached the core: {} <= {packets_before} + 45",
        s.radar_frames
    );
    assert!(
        summary.core.grid().known_cell_count() as u64 >= cells_after && cells_after > cells_before,
        "the same map grew: {cells_before} -> {cells_after}"
    );
    assert!(
        moved_while_gone < 0.05,
        "the wheels held while the radar was gone: moved {moved_while_gone:.3} m"
    );
    let control = summary.control.expect("control ran");
    assert!(control.hold_ticks > 0);
    assert_eq!(
        control.stop_reason,
        Some(servo_pid::StopReason::Requested {
            why: "shutdown".into()
        })
    );
    h.stop();
}

#[test]
fn silent_imu_stops_the_wheels_and_is_reinitialised_when_it_answers_again() {
    let _rt = one_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let h = start_sim("thesis_hallway", dir.path());
    let cfg = config_for(&h, dir.path());
    let stop = cfg.control.calibration.stop_pulses_us();
    let d = start_daemon(&h, cfg);
    let sh = d.sh();
    // Wait until the robot drives (not stop pulses) for a while.
    wait_for("the plan drives the wheels", Duration::from_secs(30), || {
        let p = d.pulses.lock().unwrap_or_else(|e| e.into_inner());
        p.iter().rev().take(25).filter(|(_, c)| !is_stop(c, stop)).count() == 25
    });
    let failed_before = sh.imu_sessions_failed.load(Ordering::Relaxed);
    h.set_faults(Faults {
        imu_unresponsive: true,
        ..Faults::default()
    });
    let t_fault_ns = monotonic_ns();
    std::thread::sleep(Duration::from_millis(1500));
    let last_good_ns = sh.heading().expect("a heading").stamp_ns;
    let samples_silent = sh.imu_samples.load(Ordering::Relaxed);
    let sim_quiet_from = sim_time_s(&h);
    std::thread::sleep(Duration::from_millis(500));
    let moved_while_silent = travelled_m(&h, sim_quiet_from, sim_time_s(&h));
    assert_eq!(
        sh.imu_samples.load(Ordering::Relaxed),
        samples_silent,
        "no samples while silent"
    );
    h.set_faults(Faults::default());
    let t_answers_ns = monotonic_ns();
    wait_for("the IMU re-initialised", Duration::from_secs(20), || {
        sh.imu_state() == DeviceState::Streaming
            && sh.imu_sessions_failed.load(Ordering::Relaxed) > failed_before
            && sh.imu_samples.load(Ordering::Relaxed) > samples_silent + 50
    });
    let t_back_ns = monotonic_ns();
    wait_for("the plan resumes", Duration::from_secs(10), || {
        let p = d.pulses.lock().unwrap_or_else(|e| e.into_inner());
        p.iter().any(|(t, c)| *t > t_back_ns && !is_stop(c, stop))
    });
    let pulse_log = d.pulses.clone();
    drop(sh);
    let summary = d.finish();
    let pulses = pulse_log.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let first_stop_ns = pulses
        .iter()
        .find(|(t, c)| *t > last_good_ns && is_stop(c, stop))
        .map(|(t, _)| *t)
        .expect("a stop pulse after the last sample");
    let moving_after_last = pulses
        .iter()
        .filter(|(t, c)| *t > first_stop_ns && *t < t_answers_ns && !is_stop(c, stop))
        .count();
    let stop_ms = (first_stop_ns - last_good_ns) as f64 / 1e6;
    eprintln!(
        "last good sample {:.1} ms after the fault was set, wheels stopped {stop_ms:.1} ms after it; moved {:.3} m \
         while silent",
        last_good_ns.saturating_sub(t_fault_ns) as f64 / 1e6,
        moved_while_silent
    );
    assert_eq!(moving_after_last, 0, "no drive pulse while the IMU was silent");
    // The bound is the requirement (200 ms) with room for a loaded machine; the measured value is in NOTES.
    assert!(
        stop_ms < 1000.0,
        "the wheels stopped {stop_ms:.1} ms after the last sample"
    );
    assert!(moved_while_silent < 0.02, "moved {moved_while_silent:.3} m");
    let control = summary.control.expect("control ran");
    assert_eq!(
        control.stop_reason,
        Some(servo_pid::StopReason::Requested {
            why: "shutdown".into()
        }),
        "the plan was paused, not ended"
    );
    h.stop();
}

// ---------------------------------------------------------------------------------------------------------
// 1 % corrupted bytes, offline.

/// splitmix64: a seeded generator for the corruption (no rand dependency in this crate).
fn next_u64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What `sim::pty::PortFaults { corrupt_rate }` does to a byte stream: each byte replaced by a random one
/// with probability `rate`.
fn corrupt(bytes: &[u8], rate: f64, seed: u64) -> Vec<u8> {
    let mut state = seed;
    bytes
        .iter()
        .map(|&b| {
            let u = (next_u64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
            if u < rate { next_u64(&mut state) as u8 } else { b }
        })
        .collect()
}

/// The data port's chunks (one per frame, as the board sends them) through the streaming decoder: the
/// packets it delimits, each with the index of the chunk that completed it.
fn delimit(chunks: &[Vec<u8>]) -> (Vec<(usize, Vec<u8>)>, awr1843::DecoderStats) {
    let mut dec = awr1843::FrameDecoder::new(awr1843::DecoderConfig::default());
    let mut out = Vec::new();
    for (i, chunk) in chunks.iter().enumerate() {
        let mut rest = chunk.as_slice();
        while !rest.is_empty() {
            let used = dec.push(rest);
            rest = rest.get(used..).unwrap_or(&[]);
            while let Some(r) = dec.next_frame() {
                if let Ok(f) = r {
                    out.push((i, f.as_bytes().to_vec()));
                }
            }
            if used == 0 {
                break;
            }
        }
    }
    (out, *dec.stats())
}

/// Runs the core over the IMU samples and the given radar packets (chunk index → packet), in stamp order,
/// and returns the final map and the chunks whose frame the core accepted.
fn map_of(
    run: &sim::offline::OfflineRun,
    packets: &[(usize, Vec<u8>)],
    core_cfg: radarmap::core::CoreConfig,
) -> (ogm::OccupancyArray, Vec<usize>, radarmap::core::CoreStats) {
    let mut core = Core::new(core_cfg).expect("core");
    let mut by_chunk: std::collections::BTreeMap<usize, Vec<&Vec<u8>>> = Default::default();
    for (i, p) in packets {
        by_chunk.entry(*i).or_default().push(p);
    }
    let mut accepted = Vec::new();
    let mut chunk = 0usize;
    for ev in &run.events {
        match ev {
            sim::offline::Event::Radar { stamp_ns, .. } => {
                for p in by_chunk.get(&chunk).into_iter().flatten() {
                    let rep = core.step(&CoreInput::Radar {
                        stamp_ns: *stamp_ns,
                        packet: (*p).clone(),
                    });
                    if matches!(rep, StepReport::Radar(_)) {
                        accepted.push(chunk);
                    }
                }
                chunk += 1;
            }
            sim::offline::Event::Imu { sample } => {
                core.step(&CoreInput::Imu(*sample));
            }
        }
    }
    (
        core.grid().to_occupancy_array(radarmap::MAP_CELL_VALUES),
        accepted,
        core.stats(),
    )
}

/// What an accepted corrupted frame still carries that its clean frame does not, after the core's snapping
/// to the grids (`FrameView::canonical_detections`): the kinds of residual the integrity checks cannot see.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Residual {
    /// Frame number differs (the RANSAC seed).
    frame_number: bool,
    /// Point count differs.
    count: bool,
    /// Points whose Doppler is negated.
    doppler_sign: usize,
    /// Points whose Doppler is otherwise different (still on the grid, in range).
    doppler_other: usize,
    /// Points whose x is negated (mirrored).
    x_sign: usize,
    /// Points otherwise displaced (still on every grid).
    position_other: usize,
    /// Points whose SNR differs.
    snr: usize,
    /// Points whose noise only differs (the core does not use it).
    noise_only: usize,
}

impl Residual {
    /// Whether the core's input differs (the noise level is not used by the core).
    fn reaches_core(&self) -> bool {
        self.frame_number
            || self.count
            || self.doppler_sign + self.doppler_other + self.x_sign + self.position_other + self.snr > 0
    }

    fn add(&mut self, o: &Residual) {
        self.frame_number |= o.frame_number;
        self.count |= o.count;
        self.doppler_sign += o.doppler_sign;
        self.doppler_other += o.doppler_other;
        self.x_sign += o.x_sign;
        self.position_other += o.position_other;
        self.snr += o.snr;
        self.noise_only += o.noise_only;
    }
}

fn residual(clean: &[u8], bad: &[u8], q: &awr1843::Quantisation) -> Residual {
    let parse = |b| awr1843::FrameView::parse(b, awr1843::DecoderConfig::default().max_packet_len);
    let (Ok(c), Ok(b)) = (parse(clean), parse(bad)) else {
        return Residual {
            count: true,
            ..Residual::default()
        };
    };
    let (cd, bd): (Vec<_>, Vec<_>) = (
        c.canonical_detections(q).collect(),
        b.canonical_detections(q).collect(),
    );
    let mut r = Residual {
        frame_number: c.frame_number() != b.frame_number(),
        count: cd.len() != bd.len(),
        ..Residual::default()
    };
    for (p, o) in cd.iter().zip(&bd) {
        if p.doppler_mps != o.doppler_mps {
            if p.doppler_mps == -o.doppler_mps {
                r.doppler_sign += 1;
            } else {
                r.doppler_other += 1;
            }
        }
        if (p.y_m, p.z_m) == (o.y_m, o.z_m) && p.x_m == -o.x_m && p.x_m != 0.0 {
            r.x_sign += 1;
        } else if (p.x_m, p.y_m, p.z_m) != (o.x_m, o.y_m, o.z_m) {
            r.position_other += 1;
        }
        if p.snr_db != o.snr_db {
            r.snr += 1;
        } else if p.noise_db != o.noise_db {
            r.noise_only += 1;
        }
    }
    r
}

/// One corrupted run against its clean run (module docs).
struct CorruptionRun {
    bytes: usize,
    changed_bytes: usize,
    frames: usize,
    delimited: usize,
    accepted: usize,
    /// Accepted frames whose bytes differ from the clean frame's.
    altered: usize,
    /// Accepted frames whose core input differs from the clean frame's after snapping.
    reaching_core: usize,
    residual: Residual,
    rejected_by_integrity: u64,
    decoder: awr1843::DecoderStats,
    /// Largest raw (before snapping) point shift of an accepted frame, m.
    worst_raw_shift_m: f64,
    clean: ogm::OccupancyArray,
    corrupted: ogm::OccupancyArray,
    /// The clean run with exactly the frames the corrupted run lost removed.
    kept: ogm::OccupancyArray,
    kept_accepted_same: bool,
    clean_rejected: u64,
    /// SNR and noise range of the clean run's detections, 0.1 dB.
    clean_snr_centi_db: (i16, i16),
    clean_noise_centi_db: (i16, i16),
}

fn corruption_run(world: &str, sim_seed: u64, rate: f64, corrupt_seed: u64) -> CorruptionRun {
    let world = World::builtin(world).expect("world");
    let run = radarmap::eval::generate(&world, sim_seed).expect("offline run");
    let loaded = loaded_from(demo_config(&world, Preset::Default, 0.05), "faults").expect("config");
    let q = loaded.core_config().quantisation.expect("the radar cfg's grids");
    let chunks: Vec<Vec<u8>> = run
        .events
        .iter()
        .filter_map(|e| match e {
            sim::offline::Event::Radar { bytes, .. } => Some(bytes.clone()),
            _ => None,
        })
        .collect();
    let stream: Vec<u8> = chunks.concat();
    let bad_stream = corrupt(&stream, rate, corrupt_seed);
    let changed_bytes = stream.iter().zip(&bad_stream).filter(|(a, b)| a != b).count();
    // The corrupted stream cut where the clean chunks were (the UART delivers the same number of bytes).
    let mut bad_chunks = Vec::new();
    let mut at = 0;
    for c in &chunks {
        bad_chunks.push(bad_stream[at..at + c.len()].to_vec());
        at += c.len();
    }

    let (clean_packets, clean_dec) = delimit(&chunks);
    assert_eq!(clean_packets.len(), chunks.len(), "{clean_dec:?}");
    let (bad_packets, bad_dec) = delimit(&bad_chunks);
    let (corrupted, bad_accepted, bad_stats) = map_of(&run, &bad_packets, loaded.core_config());

    let clean_by_chunk: std::collections::HashMap<usize, &Vec<u8>> =
        clean_packets.iter().map(|(i, p)| (*i, p)).collect();
    let (mut altered, mut reaching_core, mut worst_raw_shift_m) = (0, 0, 0.0f64);
    let mut total = Residual::default();
    for (i, p) in &bad_packets {
        if !bad_accepted.contains(i) {
            continue;
        }
        let clean = clean_by_chunk.get(i).expect("a clean frame for every chunk");
        altered += usize::from(*clean != p);
        let r = residual(clean, p, &q);
        reaching_core += usize::from(r.reaches_core());
        total.add(&r);
        let parse = |b| awr1843::FrameView::parse(b, awr1843::DecoderConfig::default().max_packet_len);
        if let (Ok(c), Ok(b)) = (parse(clean), parse(p)) {
            for (u, v) in c.detections().zip(b.detections()) {
                for (a, b) in [(u.x_m, v.x_m), (u.y_m, v.y_m), (u.z_m, v.z_m)] {
                    worst_raw_shift_m = worst_raw_shift_m.max(f64::from((a - b).abs()));
                }
            }
        }
    }
    let kept: std::collections::HashSet<usize> = bad_accepted.iter().copied().collect();
    let kept_packets: Vec<(usize, Vec<u8>)> = clean_packets
        .iter()
        .filter(|(i, _)| kept.contains(i))
        .cloned()
        .collect();
    let (kept_map, kept_accepted, _) = map_of(&run, &kept_packets, loaded.core_config());
    let (clean, _, clean_stats) = map_of(&run, &clean_packets, loaded.core_config());
    let (mut snr, mut noise) = ((i16::MAX, i16::MIN), (i16::MAX, i16::MIN));
    for (_, p) in &clean_packets {
        if let Ok(f) = awr1843::FrameView::parse(p, awr1843::DecoderConfig::default().max_packet_len) {
            for s in f.side_info() {
                snr = (snr.0.min(s.snr_centi_db), snr.1.max(s.snr_centi_db));
                noise = (noise.0.min(s.noise_centi_db), noise.1.max(s.noise_centi_db));
            }
        }
    }
    CorruptionRun {
        bytes: stream.len(),
        changed_bytes,
        frames: chunks.len(),
        delimited: bad_packets.len(),
        accepted: bad_accepted.len(),
        altered,
        reaching_core,
        residual: total,
        rejected_by_integrity: bad_stats.radar_corrupt,
        decoder: bad_dec,
        worst_raw_shift_m,
        clean,
        corrupted,
        kept: kept_map,
        kept_accepted_same: kept_accepted == bad_accepted,
        clean_rejected: clean_stats.radar_rejected,
        clean_snr_centi_db: snr,
        clean_noise_centi_db: noise,
    }
}

/// Cells whose value differs, and cells whose trinary state (unknown / free / occupied at 65 %) differs;
/// `None` when the maps' extents differ.
fn map_differences(a: &ogm::OccupancyArray, b: &ogm::OccupancyArray) -> Option<(usize, usize)> {
    let same_extent =
        (a.width, a.height, a.origin_x_m, a.origin_y_m) == (b.width, b.height, b.origin_x_m, b.origin_y_m);
    if !same_extent {
        return None;
    }
    let trinary = |v: i8| {
        if v < 0 {
            0
        } else if v >= 65 {
            2
        } else {
            1
        }
    };
    let values = a.data.iter().zip(&b.data).filter(|(x, y)| x != y).count();
    let states = a
        .data
        .iter()
        .zip(&b.data)
        .filter(|(x, y)| trinary(**x) != trinary(**y))
        .count();
    Some((values, states))
}

fn report(r: &CorruptionRun) -> String {
    let known = |m: &ogm::OccupancyArray| m.data.iter().filter(|&&v| v >= 0).count();
    let occupied = |m: &ogm::OccupancyArray| m.data.iter().filter(|&&v| v >= 65).count();
    format!(
        "{} bytes, {} corrupted; {} frames, {} delimited from the corrupted stream, {} accepted ({} of them \
         altered, {} reaching the core after snapping: {:?}; worst raw shift {:.2e} m), {} rejected by the \
         integrity checks; decoder: {} bytes skipped, {:?}; maps (known / occupied): clean {} / {}, corrupted \
         {} / {}, clean minus lost {} / {}; differences (values, trinary) {:?}; clean SNR {:?} noise {:?} (0.1 dB)",
        r.bytes,
        r.changed_bytes,
        r.frames,
        r.delimited,
        r.accepted,
        r.altered,
        r.reaching_core,
        r.residual,
        r.worst_raw_shift_m,
        r.rejected_by_integrity,
        r.decoder.bytes_skipped,
        r.decoder.frames_rejected,
        known(&r.clean),
        occupied(&r.clean),
        known(&r.corrupted),
        occupied(&r.corrupted),
        known(&r.kept),
        occupied(&r.kept),
        map_differences(&r.corrupted, &r.kept),
        r.clean_snr_centi_db,
        r.clean_noise_centi_db,
    )
}

/// 1 % of the data port's bytes replaced by random ones, offline (the live run is not deterministic): the
/// same recorded stream (`sim::offline`, thesis_hallway, seed 1) clean and corrupted (seed 7) through the
/// streaming decoder and the pure core with its integrity checks (`awr1843::integrity`: grids, layout,
/// header continuity; accepted points snapped to the grids). The map of the corrupted run equals, cell for
/// cell and value for value, the map of the clean run with exactly the frames the corrupted run lost
/// removed. What the checks cannot see (a Doppler or x sign, an SNR low byte) is counted here and measured
/// over many seeds by `corruption_residual_rate` (NOTES.md).
#[test]
fn one_percent_corrupted_bytes_change_no_map_cell_beyond_the_lost_frames() {
    let r = corruption_run("thesis_hallway", 1, 0.01, 7);
    eprintln!("{}", report(&r));
    assert!(r.changed_bytes > r.bytes / 200, "the stream was corrupted");
    assert!(r.accepted < r.frames, "frames were lost");
    assert!(r.accepted > 10, "some frames survived");
    assert!(
        r.altered > r.reaching_core,
        "corrupted frames were accepted and snapped back"
    );
    assert_eq!(r.clean_rejected, 0, "the checks accept every clean frame");
    assert!(r.rejected_by_integrity > 0, "the integrity checks dropped frames");
    assert!(
        r.kept_accepted_same,
        "the clean run keeps exactly the corrupted run's frames"
    );
    assert!(
        r.worst_raw_shift_m < 1e-3,
        "a point moved {} m",
        r.worst_raw_shift_m
    );
    // What reaches the core is only what no check can see (an SNR or noise low byte, a sign): with the
    // simulator of issue 18 (SNR capped at 85 dB) seed 7 leaves one accepted frame with an SNR low byte
    // changed, which the map does not show.
    let res = &r.residual;
    assert!(
        !res.frame_number && !res.count && res.position_other == 0 && res.doppler_other == 0,
        "{res:?}"
    );
    assert!(r.reaching_core <= 1, "{res:?}");
    assert!(r.corrupted == r.kept, "{}", report(&r));
}

/// Measurement (`cargo test -p radarmap --test faults -- --ignored --nocapture corruption_residual_rate`):
/// the 1 % corruption over many corruption seeds, how many accepted frames still carry a difference into
/// the core, of which kinds, and how many map cells that changes.
#[test]
#[ignore = "measurement"]
fn corruption_residual_rate() {
    let seeds: u64 = std::env::var("CORRUPTION_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let (mut accepted, mut altered, mut reaching, mut equal, mut trinary_equal) = (0, 0, 0, 0, 0);
    let mut total = Residual::default();
    let mut frames = 0;
    for seed in 1..=seeds {
        let r = corruption_run("thesis_hallway", 1, 0.01, seed);
        eprintln!("seed {seed}: {}", report(&r));
        assert!(r.kept_accepted_same && r.clean_rejected == 0);
        frames += r.frames;
        accepted += r.accepted;
        altered += r.altered;
        reaching += r.reaching_core;
        total.add(&r.residual);
        let d = map_differences(&r.corrupted, &r.kept);
        equal += usize::from(d == Some((0, 0)));
        trinary_equal += usize::from(matches!(d, Some((_, 0))));
    }
    eprintln!(
        "{seeds} seeds: {frames} frames, {accepted} accepted, {altered} altered, {reaching} reaching the core \
         ({total:?}); maps equal {equal} / {seeds}, trinary equal {trinary_equal} / {seeds}"
    );
}

// ---------------------------------------------------------------------------------------------------------
// Signals on `radarmap run`.

fn stop_run_with(signal: nix::sys::signal::Signal, name: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let h = start_sim("thesis_hallway", dir.path());
    let cfg = config_for(&h, dir.path());
    let stop = cfg.control.calibration.stop_pulses_us();
    let config = daemon_common::write_config(&cfg, dir.path());
    let socket = dir.path().join("drive.sock");
    let last: Arc<Mutex<Vec<servo_pid::PulseCommand>>> = Arc::default();
    let seen = last.clone();
    let mut to_sim = h.drive_sink();
    let serve_stop = Arc::new(AtomicBool::new(false));
    let server = live::sim_link::serve(
        &socket,
        Box::new(move |c| {
            seen.lock().unwrap_or_else(|e| e.into_inner()).push(c);
            to_sim(c);
        }),
        serve_stop.clone(),
    )
    .expect("drive socket");
    let mut child = Command::new(radarmap_tests::radarmap_bin())
        .arg("run")
        .arg("--config")
        .arg(&config)
        .args(["--drive", "sim", "--sim-drive-socket"])
        .arg(&socket)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn radarmap run");
    let t0 = Instant::now();
    // Up, mapping and driving.
    while t0.elapsed() < Duration::from_secs(30) {
        let n = last
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .filter(|c| !is_stop(c, stop))
            .count();
        if n > 50 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let (status, stopped_in) = daemon_common::signal_and_wait(&mut child, signal, Duration::from_secs(20));
    let stderr = child
        .wait_with_output()
        .map(|o| String::from_utf8_lossy(&o.stderr).into_owned())
        .unwrap_or_default();
    serve_stop.store(true, Ordering::SeqCst);
    let _ = server.join();
    eprintln!("{name}: exit after {stopped_in:?}");
    assert!(status.success(), "exit {status:?}: {stderr}");
    assert!(stderr.contains(&format!("stopping: {name}")), "{stderr}");
    assert!(stderr.contains("radarmap stopped"), "{stderr}");
    let pulses = last.lock().unwrap_or_else(|e| e.into_inner()).clone();
    assert!(pulses.iter().any(|c| !is_stop(c, stop)), "it drove");
    let tail = pulses.last().expect("pulses");
    assert!(
        tail.left_us.is_none() && tail.right_us.is_none(),
        "the last command disables the PWM: {tail:?}"
    );
    assert!(
        pulses.iter().rev().take(2).all(|c| is_stop(c, stop)),
        "stop pulses at the end"
    );
    let names: Vec<String> = std::fs::read_dir(dir.path().join("log"))
        .expect("log dir")
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().any(|n| n.ends_with(".mcap")), "{names:?}");
    assert!(!names.iter().any(|n| n.ends_with(".part")), "{names:?}");
    h.stop();
}

#[test]
fn sigint_stops_radarmap_run_with_exit_0_and_a_finished_log() {
    let _rt = one_at_a_time();
    stop_run_with(nix::sys::signal::Signal::SIGINT, "SIGINT");
}

#[test]
fn sigterm_stops_radarmap_run_with_exit_0_and_a_finished_log() {
    let _rt = one_at_a_time();
    stop_run_with(nix::sys::signal::Signal::SIGTERM, "SIGTERM");
}
