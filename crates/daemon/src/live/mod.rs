//! The live daemon: one process, a task per concern.
//!
//! ```text
//!  radar thread ──┐ (bounded, drops counted)                    ┌──► recorder thread (mcap::Writer)
//!                 ├──► pipeline thread: order by stamp, Core::step ├──► share thread (iceoryx2, !Send ports)
//!  imu thread ────┘        │ heading, travelled distance          ├──► live thread (Foxglove WebSocket, [live])
//!                          │                                      └──► systemd watchdog, STATUS
//!                          ▼
//!                  control thread (PID, plan, DriveGuard) ──► servos
//! ```
//!
//! Device I/O is blocking (serialport) and lives on dedicated threads; the main thread runs a small tokio
//! runtime for signals and timers. Every channel between tasks is bounded; a full channel drops the message
//! and counts it (the counts are in every STATUS line and in `/diagnostics`). On SIGINT or SIGTERM (or the end
//! of the plan, when asked) the wheels stop first, then the devices, then the pipeline drains, then the log is
//! finished.

pub mod control;
pub mod fleet_link;
pub mod health;
pub mod imu;
pub mod live_view;
pub mod metrics;
pub mod pipeline;
pub mod radar;
pub mod recording;
pub mod sim_link;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Sender, bounded};

use crate::clock::monotonic_ns;
use crate::config::Loaded;
use crate::core::{Core, CoreError};
use crate::record::{Diagnostics, LogLevel, RecordEvent};
use crate::share::{self, ShareConfig};

/// A device input on its way to the pipeline.
#[derive(Debug, Clone)]
pub enum Input {
    /// One radar packet, stamped at its last byte.
    Radar { stamp_ns: u64, packet: Vec<u8> },
    /// One IMU sample.
    Imu(bno055::Sample),
}

/// A device's state, as STATUS and `/diagnostics` report it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceState {
    /// Not started yet.
    Idle,
    /// Opening and configuring.
    Configuring,
    /// Delivering data.
    Streaming,
    /// Gone; retrying with backoff.
    Lost,
    /// Stopped for shutdown.
    Stopped,
}

impl DeviceState {
    fn name(self) -> &'static str {
        match self {
            DeviceState::Idle => "idle",
            DeviceState::Configuring => "configuring",
            DeviceState::Streaming => "streaming",
            DeviceState::Lost => "lost",
            DeviceState::Stopped => "stopped",
        }
    }
}

/// State shared by the tasks.
pub struct Shared {
    /// Devices and control stop.
    pub shutdown: AtomicBool,
    /// The pipeline drains and stops (set after the devices have stopped).
    pub pipeline_stop: AtomicBool,
    /// The controller finished its plan.
    pub plan_done: AtomicBool,
    input_tx: Sender<Input>,
    record_tx: Sender<RecordEvent>,
    heading: Mutex<Option<servo_pid::HeadingSample>>,
    distance_bits: AtomicU64,
    radar_state: Mutex<DeviceState>,
    imu_state: Mutex<DeviceState>,
    decoder: Mutex<awr1843::DecoderStats>,
    core_rejects: Mutex<crate::core::RejectCounts>,
    /// Inputs dropped because the pipeline fell behind.
    pub drops_input: AtomicU64,
    /// Log events dropped because the recorder fell behind.
    pub drops_record: AtomicU64,
    /// Maps/poses dropped because the publisher fell behind.
    pub drops_share: AtomicU64,
    /// Events dropped because the live view's thread fell behind.
    pub drops_live: AtomicU64,
    live_tx: Option<Sender<RecordEvent>>,
    /// Clients of the live view (the live thread updates it; nothing is cloned for it while it is 0).
    live_clients: Arc<AtomicU64>,
    /// Bytes read from the radar's data port.
    pub radar_bytes: AtomicU64,
    /// Radar packets handed to the pipeline.
    pub radar_packets: AtomicU64,
    /// IMU samples handed to the pipeline.
    pub imu_samples: AtomicU64,
    /// IMU samples that failed.
    pub imu_errors: AtomicU64,
    /// Radar sessions that ended in an error.
    pub radar_sessions_failed: AtomicU64,
    /// IMU sessions that ended in an error.
    pub imu_sessions_failed: AtomicU64,
    /// Known cells of the map at the last export.
    pub map_known_cells: AtomicU64,
    /// Map memory at the last export.
    pub map_bytes: AtomicU64,
    rate_marks: Mutex<(u64, u64)>,
    /// Watermarks for the pipeline's merge: while a device thread is between taking a stamp and handing the
    /// input over, the earliest stamp it can still deliver, ns; [`IDLE`] otherwise.
    radar_busy_since_ns: AtomicU64,
    imu_busy_since_ns: AtomicU64,
}

/// A device thread that holds no input back (see [`Shared::watermark_ns`]).
const IDLE: u64 = u64::MAX;

impl Shared {
    fn new(
        input_tx: Sender<Input>,
        record_tx: Sender<RecordEvent>,
        live_tx: Option<Sender<RecordEvent>>,
        live_clients: Arc<AtomicU64>,
    ) -> Self {
        Self {
            shutdown: AtomicBool::new(false),
            pipeline_stop: AtomicBool::new(false),
            plan_done: AtomicBool::new(false),
            input_tx,
            record_tx,
            heading: Mutex::new(None),
            distance_bits: AtomicU64::new(0f64.to_bits()),
            radar_state: Mutex::new(DeviceState::Idle),
            imu_state: Mutex::new(DeviceState::Idle),
            decoder: Mutex::new(awr1843::DecoderStats::default()),
            core_rejects: Mutex::new(crate::core::RejectCounts::default()),
            drops_input: AtomicU64::new(0),
            drops_record: AtomicU64::new(0),
            drops_share: AtomicU64::new(0),
            drops_live: AtomicU64::new(0),
            live_tx,
            live_clients,
            radar_bytes: AtomicU64::new(0),
            radar_packets: AtomicU64::new(0),
            imu_samples: AtomicU64::new(0),
            imu_errors: AtomicU64::new(0),
            radar_sessions_failed: AtomicU64::new(0),
            imu_sessions_failed: AtomicU64::new(0),
            map_known_cells: AtomicU64::new(0),
            map_bytes: AtomicU64::new(0),
            rate_marks: Mutex::new((0, 0)),
            radar_busy_since_ns: AtomicU64::new(IDLE),
            imu_busy_since_ns: AtomicU64::new(IDLE),
        }
    }

    /// Hands an input to the pipeline (dropped and counted when it is full).
    pub fn send_input(&self, input: Input) {
        match &input {
            Input::Radar { .. } => self.radar_packets.fetch_add(1, Ordering::Relaxed),
            Input::Imu(_) => self.imu_samples.fetch_add(1, Ordering::Relaxed),
        };
        if self.input_tx.try_send(input).is_err() {
            self.drops_input.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The radar thread is about to stamp an input: nothing it delivers until [`Shared::radar_idle`] is
    /// older than the returned stamp, which it must use (or a later one).
    pub fn radar_busy(&self) -> u64 {
        let now = monotonic_ns();
        self.radar_busy_since_ns.store(now, Ordering::SeqCst);
        now
    }

    /// The radar thread handed over everything it stamped.
    pub fn radar_idle(&self) {
        self.radar_busy_since_ns.store(IDLE, Ordering::SeqCst);
    }

    /// The IMU thread starts a read: the sample's stamp (taken at its end) will not be older than now.
    pub fn imu_busy(&self) {
        self.imu_busy_since_ns.store(monotonic_ns(), Ordering::SeqCst);
    }

    /// The IMU thread handed its sample over (or the read failed).
    pub fn imu_idle(&self) {
        self.imu_busy_since_ns.store(IDLE, Ordering::SeqCst);
    }

    /// No device input stamped before the returned time can still arrive, once the channel has been drained
    /// *after* this call: `now` if both device threads are idle, else the oldest busy mark. `now_ns` must be
    /// taken before the call.
    pub fn watermark_ns(&self, now_ns: u64) -> u64 {
        let r = self.radar_busy_since_ns.load(Ordering::SeqCst);
        let i = self.imu_busy_since_ns.load(Ordering::SeqCst);
        now_ns.min(r).min(i)
    }

    /// Hands an event to the recorder (dropped and counted when it is full), and a copy to the live view
    /// when it serves the event's channel and a client is connected.
    pub fn record(&self, ev: RecordEvent) {
        if self.live_tx.is_some()
            && self.live_clients.load(Ordering::Relaxed) > 0
            && crate::foxglove_live::is_live_event(&ev)
        {
            self.send_live(ev.clone());
        }
        if self.record_tx.try_send(ev).is_err() {
            self.drops_record.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Whether the live view is on.
    pub fn live_enabled(&self) -> bool {
        self.live_tx.is_some()
    }

    /// Hands the map to the live view (it keeps the newest for clients that subscribe later).
    pub fn live_map(&self, stamp_ns: u64, map: &ogm::OccupancyArray) {
        if self.live_tx.is_some() {
            self.send_live(RecordEvent::Grid {
                stamp_ns,
                map: map.clone(),
            });
        }
    }

    fn send_live(&self, ev: RecordEvent) {
        if let Some(tx) = &self.live_tx
            && tx.try_send(ev).is_err()
        {
            self.drops_live.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn log(&self, level: LogLevel, target: &str, message: String) {
        match level {
            LogLevel::Warning | LogLevel::Error | LogLevel::Fatal => {
                tracing::warn!(target: "radarmap", task = target, "{message}")
            }
            _ => tracing::info!(target: "radarmap", task = target, "{message}"),
        }
        self.record(RecordEvent::Log {
            stamp_ns: monotonic_ns(),
            level,
            target: target.to_string(),
            message,
        });
    }

    /// Logs (tracing and the MCAP `/log` channel).
    pub fn log_info(&self, target: &str, message: String) {
        self.log(LogLevel::Info, target, message);
    }

    /// Logs a warning.
    pub fn log_warn(&self, target: &str, message: String) {
        self.log(LogLevel::Warning, target, message);
    }

    /// Sleeps up to `d`, waking early on shutdown.
    pub fn sleep_unless_shutdown(&self, d: Duration) {
        let until = Instant::now() + d;
        while !self.shutdown.load(Ordering::SeqCst) {
            let now = Instant::now();
            if now >= until {
                break;
            }
            std::thread::sleep((until - now).min(Duration::from_millis(20)));
        }
    }

    fn set_state(&self, which: &Mutex<DeviceState>, name: &str, s: DeviceState) {
        let changed = match which.lock() {
            Ok(mut g) => {
                let changed = *g != s;
                *g = s;
                changed
            }
            Err(_) => false,
        };
        if changed {
            self.log_info(name, format!("{name} {}", s.name()));
        }
    }

    /// Radar state change.
    pub fn set_radar_state(&self, s: DeviceState) {
        self.set_state(&self.radar_state, "radar", s);
    }

    /// IMU state change.
    pub fn set_imu_state(&self, s: DeviceState) {
        self.set_state(&self.imu_state, "imu", s);
    }

    /// Radar state.
    pub fn radar_state(&self) -> DeviceState {
        self.radar_state.lock().map(|g| *g).unwrap_or(DeviceState::Lost)
    }

    /// IMU state.
    pub fn imu_state(&self) -> DeviceState {
        self.imu_state.lock().map(|g| *g).unwrap_or(DeviceState::Lost)
    }

    /// The newest heading, for the controller.
    pub fn set_heading(&self, h: servo_pid::HeadingSample) {
        if let Ok(mut g) = self.heading.lock() {
            *g = Some(h);
        }
    }

    /// The newest heading.
    pub fn heading(&self) -> Option<servo_pid::HeadingSample> {
        self.heading.lock().ok().and_then(|g| *g)
    }

    /// The estimator's travelled distance, for the controller.
    pub fn set_distance(&self, d: f64) {
        self.distance_bits.store(d.to_bits(), Ordering::Relaxed);
    }

    /// The travelled distance.
    pub fn distance(&self) -> f64 {
        f64::from_bits(self.distance_bits.load(Ordering::Relaxed))
    }

    /// The radar decoder's counters.
    pub fn update_decoder_stats(&self, s: &awr1843::DecoderStats) {
        if let Ok(mut g) = self.decoder.lock() {
            *g = *s;
        }
    }

    /// The core's rejection counters (the pipeline sets them at every rejection).
    pub fn update_core_rejections(&self, r: &crate::core::RejectCounts) {
        if let Ok(mut g) = self.core_rejects.lock() {
            *g = *r;
        }
    }

    /// The decoder's counters.
    pub fn decoder_stats(&self) -> awr1843::DecoderStats {
        self.decoder.lock().map(|g| *g).unwrap_or_default()
    }

    /// A snapshot for STATUS and `/diagnostics`; rates over `interval`.
    pub fn diagnostics(&self, interval: Duration) -> Diagnostics {
        let radar = self.radar_packets.load(Ordering::Relaxed);
        let imu = self.imu_samples.load(Ordering::Relaxed);
        let (r0, i0) = self
            .rate_marks
            .lock()
            .map(|mut g| std::mem::replace(&mut *g, (radar, imu)))
            .unwrap_or((0, 0));
        let secs = interval.as_secs_f64().max(1e-3);
        let dec = self.decoder_stats();
        let core_rejects = self.core_rejects.lock().map(|g| *g).unwrap_or_default();
        Diagnostics {
            radar_state: self.radar_state().name().into(),
            imu_state: self.imu_state().name().into(),
            radar_hz: radar.saturating_sub(r0) as f64 / secs,
            imu_hz: imu.saturating_sub(i0) as f64 / secs,
            decoder_bytes_skipped: dec.bytes_skipped,
            decoder_frames_rejected: dec.frames_rejected.total(),
            core_frames_rejected: core_rejects.total(),
            core_rejected_by: core_rejects
                .nonzero()
                .into_iter()
                .map(|(n, c)| (n.to_string(), c))
                .collect(),
            frame_gaps: dec.frame_gaps,
            drops: vec![
                ("input".into(), self.drops_input.load(Ordering::Relaxed)),
                ("record".into(), self.drops_record.load(Ordering::Relaxed)),
                ("share".into(), self.drops_share.load(Ordering::Relaxed)),
                ("live".into(), self.drops_live.load(Ordering::Relaxed)),
            ],
            map_known_cells: self.map_known_cells.load(Ordering::Relaxed),
            map_bytes: self.map_bytes.load(Ordering::Relaxed),
        }
    }
}

/// How `run` is started.
pub struct RunOptions {
    /// The loaded config (with command-line overrides applied).
    pub loaded: Loaded,
    /// Feeds the simulated robot when the drive output is `sim`.
    pub sim_sink: Option<servo_pid::output::PulseSink>,
    /// Stop by itself this long after the plan completed (the demo); `None` runs until a signal.
    pub stop_after_plan: Option<Duration>,
    /// Stop by itself after this long.
    pub max_duration: Option<Duration>,
    /// Set from outside to stop (tests, the demo); signals set it too.
    pub shutdown: Arc<AtomicBool>,
    /// Stop on SIGINT/SIGTERM.
    pub handle_signals: bool,
    /// Keep the estimated trajectory in the summary.
    pub collect_trajectory: bool,
}

/// Why `run` could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Core(#[from] CoreError),
    #[error("control: {0}")]
    Control(String),
    #[error("drive output: {0}")]
    Output(#[from] servo_pid::OutputError),
    #[error("log: {0}")]
    Record(String),
    #[error("cannot start the {0} thread: {1}")]
    Thread(&'static str, std::io::Error),
    #[error("signals: {0}")]
    Signals(std::io::Error),
    #[error("{0}")]
    Live(String),
}

/// What a run ended with.
pub struct RunSummary {
    /// The core at the end (its grid is the final map).
    pub core: Core,
    /// Pipeline measurements.
    pub pipeline: pipeline::PipelineStats,
    /// Control summary.
    pub control: Option<control::ControlSummary>,
    /// Final diagnostics.
    pub diagnostics: Diagnostics,
    /// The recorder's summary line, if recording.
    pub recording: Option<String>,
    /// Maps the share thread published.
    pub shared_maps: u64,
    /// Per published map: from the last byte of the newest radar frame in it (the data port read that
    /// completed the frame) to `publish` returning in the share thread, ns.
    pub publish_latency: metrics::Histogram,
    /// The live view's counters, when it ran.
    pub live: Option<crate::foxglove_live::LiveStats>,
}

/// Capacity of the device-to-pipeline channel: 2 s of IMU samples and radar frames.
const INPUT_CHANNEL: usize = 256;
/// Capacity of the pipeline-to-recorder channel.
const RECORD_CHANNEL: usize = 8192;
/// Capacity of the pipeline-to-publisher channel.
const SHARE_CHANNEL: usize = 8;
/// Capacity of the pipeline-to-live-view channel: about a second of events at 15 radar frames and 100 IMU
/// samples per second.
const LIVE_CHANNEL: usize = 512;
/// READY is sent at the latest this long after start, devices up or not (the daemon keeps retrying and says
/// so in STATUS; without READY systemd would kill it and restart-loop).
const READY_DEADLINE: Duration = Duration::from_secs(20);

fn spawn<T: Send + 'static>(
    name: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<JoinHandle<T>, RunError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|e| RunError::Thread(name, e))
}

/// Runs the daemon until a signal, the external shutdown flag, the end of the plan (if asked) or the time
/// limit.
pub fn run(opts: RunOptions) -> Result<RunSummary, RunError> {
    run_with(opts, |_| {})
}

/// [`run`], handing the tasks' shared state to `on_start` once they are started (tests and measurements
/// watch device states and counters through it while the daemon runs). It is a weak reference: the
/// recorder finishes when the last strong one is gone, so an observer must not keep one.
pub fn run_with(
    opts: RunOptions,
    on_start: impl FnOnce(std::sync::Weak<Shared>),
) -> Result<RunSummary, RunError> {
    let RunOptions {
        loaded,
        sim_sink,
        stop_after_plan,
        max_duration,
        shutdown: external,
        handle_signals,
        collect_trajectory,
    } = opts;
    let cfg = loaded.config.clone();
    let mut core_config = loaded.core_config();
    core_config.azimuth_start = saved_calibration(&cfg, &core_config.azimuth);
    let azimuth_start_toml = core_config
        .azimuth_start
        .as_ref()
        .map(crate::calibration::to_toml)
        .unwrap_or_default();
    let core = Core::new(core_config)?;
    let controller = servo_pid::Controller::new(cfg.plan.clone(), cfg.control)
        .map_err(|e| RunError::Control(e.to_string()))?;
    // Open the wheels first: choosing rppal off a Pi must fail before anything else starts.
    let output = cfg.drive.output.open(&cfg.control.calibration, sim_sink)?;

    let (input_tx, input_rx) = bounded::<Input>(INPUT_CHANNEL);
    let (record_tx, record_rx) = bounded::<RecordEvent>(RECORD_CHANNEL);
    let live_clients = Arc::new(AtomicU64::new(0));
    // The live view: its server binds before anything else starts, so a port in use fails `run` at once.
    let (live_tx, live_thread) = if cfg.live.enabled {
        let server = crate::foxglove_live::LiveServer::start(
            &crate::foxglove_live::LiveConfig::from_section(&cfg.live),
        )
        .map_err(|e| {
            RunError::Live(format!(
                "{e} (under systemd the unit has no network: install config/radarmap-live.conf, README \"Live view\")"
            ))
        })?;
        tracing::info!(
            target: "radarmap",
            "live view: Foxglove WebSocket server on ws://{}:{} (Foxglove: Open connection)",
            cfg.live.bind,
            server.port()
        );
        let (tx, rx) = bounded::<RecordEvent>(LIVE_CHANNEL);
        let clients = live_clients.clone();
        let mount = cfg.radar.mount;
        let t = spawn("live", move || live_view::run(server, rx, clients, mount))?;
        (Some(tx), Some(t))
    } else {
        (None, None)
    };
    let shared = Arc::new(Shared::new(input_tx, record_tx, live_tx, live_clients));

    // Recorder.
    let recorder = if cfg.log.enabled {
        Some(recording::start(&loaded, azimuth_start_toml, record_rx).map_err(RunError::Record)?)
    } else {
        drop(record_rx);
        None
    };

    // Shared memory.
    let (share_tx, share_thread) = if cfg.share.enabled {
        let (tx, rx) = std::sync::mpsc::sync_channel::<share::ShareMsg>(SHARE_CHANNEL);
        let share_cfg = ShareConfig {
            iceoryx2_config: cfg.share.iceoryx2_config.clone(),
            root_path: cfg.share.root_path.clone(),
            prefix: cfg.share.prefix.clone(),
        };
        let sh = shared.clone();
        let t = spawn("share", move || {
            let mut latency = metrics::Histogram::default();
            let r = share::run_publisher(&share_cfg, rx, |_seq, m| {
                if m.header.stamp_ns > 0 {
                    latency.record(monotonic_ns().saturating_sub(m.header.stamp_ns));
                }
            });
            if let Err(e) = &r {
                sh.log_warn("share", format!("shared-memory outputs off: {e}"));
            }
            (r.map(|s| s.maps).unwrap_or(0), latency)
        })?;
        (Some(SyncSenderAdapter(tx)), Some(t))
    } else {
        (None, None)
    };

    // Fleet (Zenoh), when enabled: a failure to open is an error, as for a bad config.
    let fleet_tap = fleet_link::FleetTap::open(&cfg.fleet, cfg.mapping.grid.resolution_m)
        .map_err(|e| RunError::Control(format!("fleet: {e}")))?
        .map(|t| Arc::new(std::sync::Mutex::new(t)));

    // Devices.
    let radar_cfg = radar::RadarTaskConfig {
        cli_port: cfg.radar.cli_port.to_string_lossy().into_owned(),
        data_port: cfg.radar.data_port.to_string_lossy().into_owned(),
        cli_baud: cfg.radar.cli_baud,
        data_baud: cfg.radar.data_baud,
        cfg_text: loaded.radar_cfg_text.clone(),
        max_packet_len: cfg.radar.max_packet_len,
        command_timeout: Duration::from_millis(cfg.radar.command_timeout_ms),
        reconnect_initial: Duration::from_millis(cfg.radar.reconnect_initial_ms),
        reconnect_max: Duration::from_millis(cfg.radar.reconnect_max_ms),
        frame_timeout: Duration::from_millis(cfg.radar.frame_timeout_ms),
    };
    let imu_cfg = imu::ImuTaskConfig {
        port: cfg.imu.port.to_string_lossy().into_owned(),
        baud: cfg.imu.baud,
        period: Duration::from_secs_f64(1.0 / cfg.imu.rate_hz),
        reinit_after_failures: cfg.imu.reinit_after_failures.max(1),
        chip: cfg.imu.chip.clone(),
        reconnect_initial: Duration::from_millis(cfg.radar.reconnect_initial_ms),
        reconnect_max: Duration::from_millis(cfg.radar.reconnect_max_ms),
    };
    let sh = shared.clone();
    let radar_thread = spawn("radar", move || radar::run(radar_cfg, sh))?;
    let sh = shared.clone();
    let imu_thread = spawn("imu", move || imu::run(imu_cfg, sh))?;

    // Pipeline.
    let pcfg = pipeline::PipelineConfig {
        map_rate_hz: cfg.share.map_rate_hz,
        grid_rate_hz: cfg.log.grid_rate_hz,
        status_interval: Duration::from_secs_f64(cfg.health.status_interval_s),
        collect_trajectory,
        fleet: fleet_tap.clone(),
        calibration_file: cfg
            .radar
            .calibration_file
            .clone()
            .filter(|_| cfg.azimuth_calibration.enabled),
        calibration_save: Duration::from_secs_f64(cfg.radar.calibration_save_s.max(1.0)),
    };
    let sh = shared.clone();
    let pipeline_thread = spawn("pipeline", move || {
        pipeline::run(core, pcfg, sh, input_rx, share_tx)
    })?;

    // Control.
    let sh = shared.clone();
    let period = Duration::from_secs_f64(1.0 / cfg.drive.rate_hz);
    let control_thread = spawn("control", move || control::run(controller, output, period, sh))?;
    on_start(Arc::downgrade(&shared));

    // Wait: signals, the plan, the clock. tokio runs this supervision loop (signals and timers); the
    // device and pipeline work stays on its threads.
    let started = Instant::now();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| RunError::Thread("supervisor", e))?;
    let why = runtime.block_on(supervise(Supervise {
        shared: shared.clone(),
        external: external.clone(),
        handle_signals,
        stop_after_plan,
        max_duration,
        started,
    }))?;
    health::stopping();
    shared.log_info("health", format!("stopping: {why}"));

    // Orderly stop: wheels and devices, then the pipeline drains, then the outputs finish.
    shared.shutdown.store(true, Ordering::SeqCst);
    let control = control_thread.join().ok();
    let _ = radar_thread.join();
    let _ = imu_thread.join();
    shared.pipeline_stop.store(true, Ordering::SeqCst);
    let (core, pstats) = match pipeline_thread.join() {
        Ok(r) => r,
        Err(_) => return Err(RunError::Control("the pipeline thread panicked".into())),
    };
    let diagnostics = shared.diagnostics(started.elapsed());
    let (shared_maps, publish_latency) = share_thread.and_then(|t| t.join().ok()).unwrap_or_default();
    // Dropping the last sender closes the recorder's channel; it finishes the segment. The live view's
    // channel closes with it and its server stops.
    drop(shared);
    let live = live_thread.and_then(|t| t.join().ok());
    let recording = match recorder {
        Some(handle) => Some(recording::finish(handle).map_err(RunError::Record)?),
        None => None,
    };
    Ok(RunSummary {
        core,
        pipeline: pstats,
        control,
        diagnostics,
        recording,
        shared_maps,
        publish_latency,
        live,
    })
}

/// The angle calibration this run starts from: `radar.calibration_file`'s, when there is one that fits.
fn saved_calibration(
    cfg: &crate::config::Config,
    azimuth: &ekf::AzimuthCalibrationConfig,
) -> Option<ekf::AzimuthCalibrationState> {
    let path = cfg.radar.calibration_file.as_ref().filter(|_| azimuth.enabled)?;
    match crate::calibration::load(path, azimuth) {
        Ok(Some(state)) => {
            tracing::info!(
                target: "radarmap",
                "angle calibration: starting from {} ({:+.2}° at the boresight, {} frames)",
                path.display(),
                state.correction_at_boresight_deg(),
                state.frames_used
            );
            Some(state)
        }
        Ok(None) => {
            tracing::info!(
                target: "radarmap",
                "angle calibration: no {} yet, this run starts from nothing",
                path.display()
            );
            None
        }
        Err(e) => {
            tracing::warn!(
                target: "radarmap",
                "angle calibration: {e}; this run starts from nothing and replaces the file"
            );
            None
        }
    }
}

/// The pipeline sends to the publisher thread through std's sync channel (the publisher's receiver is a std
/// one); this adapter gives it crossbeam's `try_send` shape.
pub struct SyncSenderAdapter(std::sync::mpsc::SyncSender<share::ShareMsg>);

impl SyncSenderAdapter {
    /// Sends without blocking; `Err` when the publisher is behind (or gone) and the message was dropped.
    pub fn try_send(&self, m: share::ShareMsg) -> Result<(), Dropped> {
        self.0.try_send(m).map_err(|_| Dropped)
    }
}

/// A message a full channel dropped (counted by the sender).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dropped;

struct Supervise {
    shared: Arc<Shared>,
    external: Arc<AtomicBool>,
    handle_signals: bool,
    stop_after_plan: Option<Duration>,
    max_duration: Option<Duration>,
    started: Instant,
}

/// Waits for the reason to stop; sends READY when the devices are up.
async fn supervise(s: Supervise) -> Result<String, RunError> {
    use tokio::signal::unix::{SignalKind, signal};
    let (mut sigterm, mut sigint) = if s.handle_signals {
        (
            Some(signal(SignalKind::terminate()).map_err(RunError::Signals)?),
            Some(signal(SignalKind::interrupt()).map_err(RunError::Signals)?),
        )
    } else {
        (None, None)
    };
    async fn recv(sig: &mut Option<tokio::signal::unix::Signal>) {
        match sig {
            Some(s) => {
                s.recv().await;
            }
            None => std::future::pending::<()>().await,
        }
    }
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    let mut ready = false;
    let mut plan_done_at: Option<Instant> = None;
    loop {
        tokio::select! {
            _ = recv(&mut sigterm) => return Ok("SIGTERM".into()),
            _ = recv(&mut sigint) => return Ok("SIGINT".into()),
            _ = tick.tick() => {}
        }
        if s.external.load(Ordering::SeqCst) {
            return Ok("requested".into());
        }
        if !ready
            && ((s.shared.radar_state() == DeviceState::Streaming
                && s.shared.imu_state() == DeviceState::Streaming)
                || s.started.elapsed() > READY_DEADLINE)
        {
            health::ready();
            s.shared.log_info("health", "ready".into());
            ready = true;
        }
        if let Some(grace) = s.stop_after_plan {
            if plan_done_at.is_none() && s.shared.plan_done.load(Ordering::SeqCst) {
                plan_done_at = Some(Instant::now());
                s.shared.log_info("control", "plan complete".into());
            }
            if plan_done_at.is_some_and(|t| t.elapsed() >= grace) {
                return Ok("plan complete".into());
            }
        }
        if s.max_duration.is_some_and(|d| s.started.elapsed() >= d) {
            return Ok("time limit".into());
        }
    }
}
