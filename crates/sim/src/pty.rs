//! The simulated robot on real pseudo-terminals, in real time: the radar's CLI port (awr1843's
//! `CliEmulator`), its data port (frames at the configured period, only between `sensorStart` and
//! `sensorStop`) and the IMU (bno055's register-level emulator), plus a physics loop driving the robot
//! from servo pulses (or the world's scripted plan).
//!
//! Every port is a pty pair with a raw slave. Because a pty slave cannot come back under the same
//! `/dev/pts/N` name, each port is also served on a **stable symlink** in a directory the simulator owns
//! (`radar_cli`, `radar_data`, `imu`): unplugging the radar closes both of its ptys (the daemon's reads
//! fail, its writes vanish) and removes the links; plugging it back creates new ptys (a freshly booted
//! board that needs its configuration again) and re-points the links. The daemon opens by path.
//!
//! ```no_run
//! use sim::pty::{SimOptions, SimWorld};
//! let world = sim::world::World::builtin("thesis_hallway").unwrap();
//! let h = SimWorld::start(world, SimOptions::default()).unwrap();
//! println!("cli {} data {} imu {}", h.radar_cli_path.display(), h.radar_data_path.display(), h.imu_path.display());
//! h.stop();
//! ```

use std::io::{self, Read, Write};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::offline::{GuiMonitor, encode_frame, uart_time_ns};
use crate::radar::{RadarConfig, RadarModel, RadarSim};
use crate::robot::{
    BodyState, DiffDrive, ImuErrors, ImuTruth, ScriptOptions, interpolate, scripted_trajectory,
};
use crate::truth::TimedPose;
use crate::world::World;

/// A pseudo-terminal pair: we keep the master, and hold the slave open so the master never sees EIO
/// while the daemon has the port closed.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    _slave: OwnedFd,
    /// `/dev/pts/N`
    pub slave_path: PathBuf,
}

impl Pty {
    /// A new pair with a raw slave and a non-blocking master.
    pub fn open() -> io::Result<Pty> {
        let r = nix::pty::openpty(None, None).map_err(io::Error::from)?;
        let mut t = tcgetattr(&r.slave).map_err(io::Error::from)?;
        cfmakeraw(&mut t);
        tcsetattr(&r.slave, SetArg::TCSANOW, &t).map_err(io::Error::from)?;
        let mut tm = tcgetattr(&r.master).map_err(io::Error::from)?;
        cfmakeraw(&mut tm);
        tcsetattr(&r.master, SetArg::TCSANOW, &tm).map_err(io::Error::from)?;
        let flags = fcntl(&r.master, FcntlArg::F_GETFL).map_err(io::Error::from)?;
        fcntl(
            &r.master,
            FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
        )
        .map_err(io::Error::from)?;
        let slave_path = nix::unistd::ttyname(&r.slave).map_err(io::Error::from)?;
        Ok(Pty {
            master: r.master,
            _slave: r.slave,
            slave_path,
        })
    }

    /// Wait up to `timeout` for input, then read what is there (0 on timeout).
    pub fn read_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
        let ms = u16::try_from(timeout.as_millis()).unwrap_or(u16::MAX);
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(0) => return Ok(0),
            Ok(_) => {}
            Err(nix::errno::Errno::EINTR) => return Ok(0),
            Err(e) => return Err(e.into()),
        }
        match nix::unistd::read(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(nix::errno::Errno::EAGAIN) => Ok(0),
            Err(e) => Err(e.into()),
        }
    }

    /// Write as much as the pty takes within `timeout`; the rest is dropped (like a UART nobody reads).
    /// Returns the bytes written.
    pub fn write_within(&self, mut data: &[u8], timeout: Duration) -> io::Result<usize> {
        let deadline = Instant::now() + timeout;
        let mut written = 0;
        while !data.is_empty() {
            match nix::unistd::write(&self.master, data) {
                Ok(n) => {
                    written += n;
                    data = data.get(n..).unwrap_or(&[]);
                }
                Err(nix::errno::Errno::EAGAIN) => {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        break;
                    }
                    let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLOUT)];
                    let ms = u16::try_from(left.as_millis().max(1)).unwrap_or(u16::MAX);
                    let _ = poll(&mut fds, PollTimeout::from(ms));
                }
                Err(nix::errno::Errno::EINTR) => {}
                Err(e) => return Err(e.into()),
            }
        }
        Ok(written)
    }

    /// Raw fd of the master (diagnostics).
    pub fn master_fd(&self) -> i32 {
        self.master.as_raw_fd()
    }
}

/// `Read + Write` over a pty master with a short read timeout, for bno055's `serve`.
struct MasterPort<'a> {
    pty: &'a Pty,
    faults: &'a Mutex<PortFaults>,
    rng: ChaCha8Rng,
}

impl Read for MasterPort<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.pty.read_timeout(buf, Duration::from_millis(1))
    }
}

impl Write for MasterPort<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let f = *self.faults.lock().unwrap_or_else(|p| p.into_inner());
        let out = f.apply(buf, &mut self.rng);
        self.pty.write_within(&out, Duration::from_millis(50))?;
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Byte faults on what a port sends to the host.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PortFaults {
    /// probability that a byte is lost
    pub drop_rate: f64,
    /// probability that a byte is replaced by a random one
    pub corrupt_rate: f64,
}

impl PortFaults {
    fn apply(&self, data: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
        if self.drop_rate <= 0.0 && self.corrupt_rate <= 0.0 {
            return data.to_vec();
        }
        let mut out = Vec::with_capacity(data.len());
        for &b in data {
            if rng.random::<f64>() < self.drop_rate {
                continue;
            }
            if rng.random::<f64>() < self.corrupt_rate {
                out.push(rng.random());
            } else {
                out.push(b);
            }
        }
        out
    }
}

/// Faults of the whole simulated robot (changeable while it runs, see [`SimHandle::set_faults`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Faults {
    /// radar CLI port (board → host)
    pub radar_cli: PortFaults,
    /// radar data port
    pub radar_data: PortFaults,
    /// IMU port (chip → host)
    pub imu: PortFaults,
    /// the IMU ignores the line and sends nothing
    pub imu_unresponsive: bool,
}

/// How the robot moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Drive {
    /// From servo pulses sent to [`SimHandle::drive_sink`] (servo_pid's `SimOutput`).
    #[default]
    Pulses,
    /// Follow the world's plan (scripted kinematics) in real time, from the moment the radar starts
    /// streaming.
    Scripted,
}

/// Options of a live simulation.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// seed of everything random
    pub seed: u64,
    /// real time (the only mode on ptys; offline generation is `crate::offline`)
    pub realtime: bool,
    /// initial faults
    pub faults: Faults,
    /// how the robot moves
    pub drive: Drive,
    /// directory for the stable symlinks (created; default: a fresh one under the temp dir)
    pub link_dir: Option<PathBuf>,
    /// radar physics
    pub model: RadarModel,
    /// IMU errors
    pub imu_errors: ImuErrors,
    /// radar firmware to emulate
    pub firmware: awr1843::emulator::Firmware,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            seed: 1,
            realtime: true,
            faults: Faults::default(),
            drive: Drive::Pulses,
            link_dir: None,
            model: RadarModel::default(),
            imu_errors: ImuErrors::default(),
            firmware: awr1843::emulator::Firmware::SDK_3_1,
        }
    }
}

/// One servo pulse pair for the simulated robot (mirrors servo_pid's `PulseCommand`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DrivePulse {
    /// stamp, ns (informational)
    pub stamp_ns: u64,
    /// left pulse, µs (None = no PWM)
    pub left_us: Option<u16>,
    /// right pulse, µs
    pub right_us: Option<u16>,
}

impl From<servo_pid::PulseCommand> for DrivePulse {
    fn from(c: servo_pid::PulseCommand) -> Self {
        DrivePulse {
            stamp_ns: c.stamp_ns,
            left_us: c.left_us,
            right_us: c.right_us,
        }
    }
}

struct Shared {
    stop: AtomicBool,
    radar_present: AtomicBool,
    faults: Mutex<Faults>,
    cli_faults: Mutex<PortFaults>,
    data_faults: Mutex<PortFaults>,
    imu_faults: Mutex<PortFaults>,
    body: Mutex<BodyState>,
    truth: Mutex<Vec<TimedPose>>,
    streaming: Mutex<Option<(RadarConfig, GuiMonitor, u32)>>,
    cli_pts: Mutex<PathBuf>,
    data_pts: Mutex<PathBuf>,
    frames_sent: AtomicU64,
    started: Instant,
    stream_started_ns: AtomicU64,
}

/// A running simulation. Dropping it stops it.
pub struct SimHandle {
    /// stable path of the radar CLI port (symlink)
    pub radar_cli_path: PathBuf,
    /// stable path of the radar data port (symlink)
    pub radar_data_path: PathBuf,
    /// stable path of the IMU port (symlink)
    pub imu_path: PathBuf,
    /// `/dev/pts/N` of the IMU
    pub imu_pts: PathBuf,
    /// where the links live
    pub link_dir: PathBuf,
    shared: Arc<Shared>,
    imu_emulator: Arc<Mutex<bno055::emulator::Emulator>>,
    pulses: mpsc::Sender<DrivePulse>,
    threads: Vec<JoinHandle<()>>,
    world: World,
}

/// Entry point of the live simulation.
pub struct SimWorld;

fn link(dir: &Path, name: &str, target: &Path) -> io::Result<PathBuf> {
    let p = dir.join(name);
    let tmp = dir.join(format!(".{name}.tmp"));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, &p)?;
    Ok(p)
}

impl SimWorld {
    /// Start the ports and the physics loop.
    pub fn start(world: World, opts: SimOptions) -> io::Result<SimHandle> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let link_dir = match &opts.link_dir {
            Some(d) => d.clone(),
            None => std::env::temp_dir().join(format!(
                "radarmap-sim-{}-{}",
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::Relaxed)
            )),
        };
        std::fs::create_dir_all(&link_dir)?;
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            radar_present: AtomicBool::new(true),
            faults: Mutex::new(opts.faults),
            cli_faults: Mutex::new(opts.faults.radar_cli),
            data_faults: Mutex::new(opts.faults.radar_data),
            imu_faults: Mutex::new(opts.faults.imu),
            body: Mutex::new(BodyState {
                pose: world.start,
                ..BodyState::default()
            }),
            truth: Mutex::new(Vec::new()),
            streaming: Mutex::new(None),
            cli_pts: Mutex::new(PathBuf::new()),
            data_pts: Mutex::new(PathBuf::new()),
            frames_sent: AtomicU64::new(0),
            started: Instant::now(),
            stream_started_ns: AtomicU64::new(u64::MAX),
        });
        // Radar ports: created here so the paths exist when start returns.
        let cli = Pty::open()?;
        let data = Pty::open()?;
        let radar_cli_path = link(&link_dir, "radar_cli", &cli.slave_path)?;
        let radar_data_path = link(&link_dir, "radar_data", &data.slave_path)?;
        *shared.cli_pts.lock().unwrap_or_else(|p| p.into_inner()) = cli.slave_path.clone();
        *shared.data_pts.lock().unwrap_or_else(|p| p.into_inner()) = data.slave_path.clone();
        let imu = Pty::open()?;
        let imu_path = link(&link_dir, "imu", &imu.slave_path)?;
        let imu_pts = imu.slave_path.clone();
        let imu_emulator = Arc::new(Mutex::new(bno055::emulator::Emulator::new(
            bno055::emulator::EmulatorConfig {
                seed: opts.seed ^ 0xB0055,
                yaw_offset_rad: opts.imu_errors.yaw_offset_rad,
                noise: bno055::emulator::Noise {
                    angle_rad: opts.imu_errors.heading_noise_rad,
                    gyro_rps: opts.imu_errors.gyro_noise_rps,
                    ..Default::default()
                },
                faults: bno055::emulator::Faults {
                    unresponsive: opts.faults.imu_unresponsive,
                    ..Default::default()
                },
                ..Default::default()
            },
        )));
        let (tx, rx) = mpsc::channel::<DrivePulse>();
        let mut threads = Vec::new();
        {
            let sh = shared.clone();
            let dir = link_dir.clone();
            let fw = opts.firmware;
            threads.push(std::thread::spawn(move || cli_thread(sh, cli, dir, fw)));
        }
        {
            let sh = shared.clone();
            let dir = link_dir.clone();
            let w = world.clone();
            let o = opts.clone();
            threads.push(std::thread::spawn(move || data_thread(sh, data, dir, w, o)));
        }
        {
            let sh = shared.clone();
            let emu = imu_emulator.clone();
            let seed = opts.seed;
            threads.push(std::thread::spawn(move || imu_thread(sh, imu, emu, seed)));
        }
        {
            let sh = shared.clone();
            let emu = imu_emulator.clone();
            let w = world.clone();
            let o = opts.clone();
            threads.push(std::thread::spawn(move || physics_thread(sh, emu, w, o, rx)));
        }
        Ok(SimHandle {
            radar_cli_path,
            radar_data_path,
            imu_path,
            imu_pts,
            link_dir,
            shared,
            imu_emulator,
            pulses: tx,
            threads,
            world,
        })
    }
}

impl SimHandle {
    /// `/dev/pts/N` of the radar CLI port right now (changes after an unplug).
    pub fn radar_cli_pts(&self) -> PathBuf {
        self.shared
            .cli_pts
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
    /// `/dev/pts/N` of the radar data port right now.
    pub fn radar_data_pts(&self) -> PathBuf {
        self.shared
            .data_pts
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
    /// A sink for servo_pid's `SimOutput`.
    pub fn drive_sink(&self) -> Box<dyn FnMut(servo_pid::PulseCommand) + Send> {
        let tx = self.pulses.clone();
        Box::new(move |c: servo_pid::PulseCommand| {
            let _ = tx.send(c.into());
        })
    }
    /// Send one pulse pair directly.
    pub fn send_pulse(&self, p: DrivePulse) {
        let _ = self.pulses.send(p);
    }
    /// The true trajectory so far (map frame, 10 ms steps).
    pub fn truth(&self) -> Vec<TimedPose> {
        self.shared
            .truth
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
    /// The current true body state (world frame).
    pub fn body(&self) -> BodyState {
        *self.shared.body.lock().unwrap_or_else(|p| p.into_inner())
    }
    /// The world being simulated.
    pub fn world(&self) -> &World {
        &self.world
    }
    /// Frames written to the data port so far.
    pub fn frames_sent(&self) -> u64 {
        self.shared.frames_sent.load(Ordering::Relaxed)
    }
    /// Change the faults while running.
    pub fn set_faults(&self, f: Faults) {
        *self.shared.faults.lock().unwrap_or_else(|p| p.into_inner()) = f;
        *self.shared.cli_faults.lock().unwrap_or_else(|p| p.into_inner()) = f.radar_cli;
        *self.shared.data_faults.lock().unwrap_or_else(|p| p.into_inner()) = f.radar_data;
        *self.shared.imu_faults.lock().unwrap_or_else(|p| p.into_inner()) = f.imu;
        self.imu_emulator
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .set_unresponsive(f.imu_unresponsive);
    }
    /// Unplug (false) or plug back (true) the radar's USB: both ports disappear / come back on new ptys
    /// behind the same symlinks, as a freshly booted board.
    pub fn set_radar_present(&self, present: bool) {
        self.shared.radar_present.store(present, Ordering::SeqCst);
    }
    /// Stop every thread and remove the links.
    pub fn stop(mut self) {
        self.shutdown();
    }
    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        for n in ["radar_cli", "radar_data", "imu"] {
            let _ = std::fs::remove_file(self.link_dir.join(n));
        }
        let _ = std::fs::remove_dir(&self.link_dir);
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn now_ns(sh: &Shared) -> u64 {
    sh.started.elapsed().as_nanos() as u64
}

fn cli_thread(sh: Arc<Shared>, first: Pty, dir: PathBuf, fw: awr1843::emulator::Firmware) {
    let mut rng = ChaCha8Rng::seed_from_u64(0xC11);
    let mut pty = Some(first);
    let mut emu = awr1843::CliEmulator::with_firmware(fw);
    let mut boot_pending = true;
    let mut buf = [0u8; 512];
    while !sh.stop.load(Ordering::Relaxed) {
        let present = sh.radar_present.load(Ordering::SeqCst);
        if !present {
            if pty.take().is_some() {
                let _ = std::fs::remove_file(dir.join("radar_cli"));
                *sh.streaming.lock().unwrap_or_else(|p| p.into_inner()) = None;
            }
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        let Some(p) = pty.as_ref() else {
            // plugged back: a new pty and a freshly booted board
            match Pty::open() {
                Ok(p) => {
                    let _ = link(&dir, "radar_cli", &p.slave_path);
                    *sh.cli_pts.lock().unwrap_or_else(|e| e.into_inner()) = p.slave_path.clone();
                    pty = Some(p);
                    emu = awr1843::CliEmulator::with_firmware(fw);
                    boot_pending = true;
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
            continue;
        };
        if boot_pending {
            boot_pending = false;
            let out = emu.take_boot_output();
            let f = *sh.cli_faults.lock().unwrap_or_else(|e| e.into_inner());
            let _ = p.write_within(&f.apply(&out, &mut rng), Duration::from_millis(100));
        }
        let n = match p.read_timeout(&mut buf, Duration::from_millis(20)) {
            Ok(n) => n,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(20));
                0
            }
        };
        let Some(input) = buf.get(..n).filter(|s| !s.is_empty()) else {
            continue;
        };
        let was = emu.is_streaming();
        let out = emu.feed(input);
        let f = *sh.cli_faults.lock().unwrap_or_else(|e| e.into_inner());
        let _ = p.write_within(&f.apply(&out, &mut rng), Duration::from_millis(100));
        let now = emu.is_streaming();
        if now != was {
            let mut s = sh.streaming.lock().unwrap_or_else(|e| e.into_inner());
            if now {
                let text: String = emu
                    .config()
                    .lines
                    .iter()
                    .map(|l| format!("{}\n", l.text))
                    .collect();
                let cfg = RadarConfig::from_cfg_str(&text).unwrap_or_else(|_| RadarConfig::thesis());
                let gui = GuiMonitor::from_cfg_str(&text);
                *s = Some((cfg, gui, emu.data_port_baud()));
                sh.stream_started_ns
                    .compare_exchange(u64::MAX, now_ns(&sh), Ordering::SeqCst, Ordering::SeqCst)
                    .ok();
            } else {
                *s = None;
            }
        }
    }
}

fn data_thread(sh: Arc<Shared>, first: Pty, dir: PathBuf, world: World, opts: SimOptions) {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0xDA7A);
    let mut pty = Some(first);
    let mut frame_number: u32 = 0;
    let mut next = Instant::now();
    let version = opts.firmware.header_version();
    let mut drain = [0u8; 256];
    while !sh.stop.load(Ordering::Relaxed) {
        if !sh.radar_present.load(Ordering::SeqCst) {
            if pty.take().is_some() {
                let _ = std::fs::remove_file(dir.join("radar_data"));
            }
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        let Some(p) = pty.as_ref() else {
            match Pty::open() {
                Ok(p) => {
                    let _ = link(&dir, "radar_data", &p.slave_path);
                    *sh.data_pts.lock().unwrap_or_else(|e| e.into_inner()) = p.slave_path.clone();
                    pty = Some(p);
                    frame_number = 0;
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
            continue;
        };
        // anything the host writes to the data port is ignored
        let _ = p.read_timeout(&mut drain, Duration::ZERO);
        let streaming = sh.streaming.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let Some((cfg, gui, baud)) = streaming else {
            std::thread::sleep(Duration::from_millis(5));
            next = Instant::now();
            continue;
        };
        let now = Instant::now();
        if now < next {
            std::thread::sleep((next - now).min(Duration::from_millis(5)));
            continue;
        }
        next += Duration::from_secs_f64(cfg.frame_period_s.max(1e-3));
        let body = *sh.body.lock().unwrap_or_else(|e| e.into_inner());
        let mut radar = RadarSim::new(cfg.clone(), opts.seed);
        radar.model = opts.model.clone();
        let dets = radar.frame(&world, &body.radar_state(&world.robot), frame_number);
        let bytes = encode_frame(frame_number, &dets, &cfg, &gui, version);
        if sh.streaming.lock().unwrap_or_else(|e| e.into_inner()).is_none() {
            continue; // sensorStop arrived while the frame was being computed
        }
        frame_number = frame_number.wrapping_add(1);
        let f = *sh.data_faults.lock().unwrap_or_else(|e| e.into_inner());
        let out = f.apply(&bytes, &mut rng);
        // pace like the UART: the packet takes len·10/baud to arrive
        let _ = p.write_within(
            &out,
            Duration::from_nanos(uart_time_ns(out.len(), baud)).max(Duration::from_millis(20)),
        );
        sh.frames_sent.fetch_add(1, Ordering::Relaxed);
    }
}

fn imu_thread(sh: Arc<Shared>, pty: Pty, emu: Arc<Mutex<bno055::emulator::Emulator>>, seed: u64) {
    let clock = bno055::MonotonicClock::new();
    let stop = AtomicBool::new(false);
    let mut port = MasterPort {
        pty: &pty,
        faults: &sh.imu_faults,
        rng: ChaCha8Rng::seed_from_u64(seed ^ 0x1A1),
    };
    std::thread::scope(|s| {
        s.spawn(|| {
            while !sh.stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(10));
            }
            stop.store(true, Ordering::SeqCst);
        });
        let _ = bno055::emulator::serve(&emu, &mut port, &clock, &stop);
        stop.store(true, Ordering::SeqCst);
    });
}

fn physics_thread(
    sh: Arc<Shared>,
    emu: Arc<Mutex<bno055::emulator::Emulator>>,
    world: World,
    opts: SimOptions,
    rx: mpsc::Receiver<DrivePulse>,
) {
    let dt = 0.01;
    let mut drive = DiffDrive::new(world.robot, world.start, opts.seed);
    let script = scripted_trajectory(&world.plan, &world.robot, world.start, &ScriptOptions::default());
    let mut imu = ImuTruth::new(opts.imu_errors, opts.seed);
    let mut cmd = DrivePulse {
        stamp_ns: 0,
        left_us: None,
        right_us: None,
    };
    let t0 = Instant::now();
    let mut k: u64 = 0;
    while !sh.stop.load(Ordering::Relaxed) {
        while let Ok(c) = rx.try_recv() {
            cmd = c;
        }
        let t_s = k as f64 * dt;
        let body = match opts.drive {
            Drive::Pulses => {
                let mut b = drive.step(dt, cmd.left_us, cmd.right_us);
                b.t_s = t_s;
                b
            }
            Drive::Scripted => {
                let s0 = sh.stream_started_ns.load(Ordering::SeqCst);
                let ts = if s0 == u64::MAX {
                    0.0
                } else {
                    (now_ns(&sh).saturating_sub(s0)) as f64 * 1e-9
                };
                let mut b = interpolate(&script, ts);
                b.t_s = t_s;
                b
            }
        };
        *sh.body.lock().unwrap_or_else(|e| e.into_inner()) = body;
        {
            let p = world.start.inverse_apply([body.pose.x_m, body.pose.y_m]);
            sh.truth
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(TimedPose {
                    t_s,
                    x_m: p[0],
                    y_m: p[1],
                    yaw_rad: crate::world::wrap_angle(body.pose.yaw_rad - world.start.yaw_rad),
                });
        }
        let (yaw, rate) = imu.at(&body);
        emu.lock()
            .unwrap_or_else(|e| e.into_inner())
            .set_truth(bno055::emulator::Truth {
                yaw_rad: yaw,
                yaw_rate_rps: rate,
                ..Default::default()
            });
        k += 1;
        let target = t0 + Duration::from_secs_f64(k as f64 * dt);
        let now = Instant::now();
        if target > now {
            std::thread::sleep(target - now);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use awr1843::{DecoderConfig, FrameDecoder};

    fn shared_dir() -> Option<PathBuf> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
        if p.exists() { Some(p) } else { None }
    }

    fn open(path: &Path) -> std::fs::File {
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .unwrap();
        let mut t = tcgetattr(&f).unwrap();
        cfmakeraw(&mut t);
        tcsetattr(&f, SetArg::TCSANOW, &t).unwrap();
        let flags = fcntl(&f, FcntlArg::F_GETFL).unwrap();
        fcntl(
            &f,
            FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
        )
        .unwrap();
        f
    }

    fn read_until(f: &mut std::fs::File, pat: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        let mut acc = Vec::new();
        let mut buf = [0u8; 4096];
        while Instant::now() < deadline {
            match f.read(&mut buf) {
                Ok(n) if n > 0 => acc.extend_from_slice(&buf[..n]),
                _ => std::thread::sleep(Duration::from_millis(5)),
            }
            if String::from_utf8_lossy(&acc).contains(pat) {
                break;
            }
        }
        String::from_utf8_lossy(&acc).into_owned()
    }

    fn send_cfg(cli: &mut std::fs::File, text: &str) -> Vec<String> {
        let mut replies = Vec::new();
        for line in text.lines() {
            let l = line.trim();
            if l.is_empty() {
                continue;
            }
            cli.write_all(format!("{l}\n").as_bytes()).unwrap();
            replies.push(read_until(cli, "mmwDemo:/>", Duration::from_secs(5)));
        }
        replies
    }

    #[test]
    fn thesis_cfg_over_the_pty_streams_frames_that_decode() {
        let Some(shared) = shared_dir() else {
            println!("SKIPPED: ../shared not found");
            return;
        };
        let w = World::builtin("thesis_hallway").unwrap();
        let h = SimWorld::start(
            w,
            SimOptions {
                drive: Drive::Scripted,
                ..SimOptions::default()
            },
        )
        .unwrap();
        assert!(h.radar_cli_pts().starts_with("/dev/pts/"));
        let mut cli = open(&h.radar_cli_path);
        let mut data = open(&h.radar_data_path);
        let banner = read_until(&mut cli, "mmwDemo:/>", Duration::from_secs(5));
        assert!(banner.contains("xWR18xx MMW Demo"), "{banner:?}");
        for cfg in ["1843_3d.cfg", "6843_3d.cfg"] {
            let text = std::fs::read_to_string(shared.join("fixtures/thesis").join(cfg)).unwrap();
            let replies = send_cfg(&mut cli, &text);
            for (line, r) in text.lines().filter(|l| !l.trim().is_empty()).zip(&replies) {
                let ok = r.contains("Done") || r.contains("Skipped") || r.contains("Ignored");
                assert!(ok, "{cfg}: `{line}` → {r:?}");
            }
        }
        // frames flow only while started
        let mut dec = FrameDecoder::new(DecoderConfig::default());
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut buf = [0u8; 8192];
        let mut ranges = Vec::new();
        let mut frames = 0;
        while Instant::now() < deadline && frames < 10 {
            if let Ok(n) = data.read(&mut buf)
                && n > 0
            {
                dec.push(&buf[..n]);
                while let Some(f) = dec.next_frame() {
                    if let Ok(f) = f {
                        frames += 1;
                        ranges.extend(f.detections().map(|d| d.range_m));
                    }
                }
            } else {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        assert!(frames >= 5, "{frames}");
        // the robot stands still at first and clutter removal is on: only stray points
        cli.write_all(b"sensorStop\n").unwrap();
        let r = read_until(&mut cli, "mmwDemo:/>", Duration::from_secs(5));
        assert!(r.contains("Done"), "{r:?}");
        std::thread::sleep(Duration::from_millis(1000));
        let _ = data.read(&mut buf);
        let before = h.frames_sent();
        std::thread::sleep(Duration::from_millis(1000));
        assert_eq!(h.frames_sent(), before, "no frames after sensorStop");
        // a malformed line is rejected the way the board does
        cli.write_all(b"profileCfg 0 77 banana\n").unwrap();
        let r = read_until(&mut cli, "mmwDemo:/>", Duration::from_secs(5));
        assert!(r.contains("Error"), "{r:?}");
        cli.write_all(b"frobnicate 1 2\n").unwrap();
        let r = read_until(&mut cli, "mmwDemo:/>", Duration::from_secs(5));
        assert!(r.contains("is not recognized as a CLI command"), "{r:?}");
        h.stop();
    }

    #[test]
    fn unplugged_radar_comes_back_behind_the_same_path() {
        let w = World::builtin("thesis_box").unwrap();
        let h = SimWorld::start(w, SimOptions::default()).unwrap();
        let first = h.radar_cli_pts();
        let mut cli = open(&h.radar_cli_path);
        let _ = read_until(&mut cli, "mmwDemo:/>", Duration::from_secs(5));
        h.set_radar_present(false);
        std::thread::sleep(Duration::from_millis(200));
        assert!(!h.radar_cli_path.exists(), "link removed while unplugged");
        h.set_radar_present(true);
        let deadline = Instant::now() + Duration::from_secs(3);
        while !h.radar_cli_path.exists() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_ne!(h.radar_cli_pts(), first);
        let mut cli2 = open(&h.radar_cli_path);
        let banner = read_until(&mut cli2, "mmwDemo:/>", Duration::from_secs(5));
        assert!(banner.contains("MMW Demo"), "a freshly booted board: {banner:?}");
        h.stop();
    }

    #[test]
    fn imu_answers_the_bno055_driver_over_its_pty_and_can_go_silent() {
        let w = World::builtin("thesis_box").unwrap();
        let h = SimWorld::start(w, SimOptions::default()).unwrap();
        let port = serialport::new(h.imu_path.to_string_lossy(), 115_200)
            .timeout(Duration::from_millis(100))
            .open_native()
            .unwrap();
        let mut drv = bno055::Bno055::new(port, bno055::MonotonicClock::new());
        drv.bring_up(&bno055::Config {
            mode: bno055::FusionMode::Imu,
            ..Default::default()
        })
        .unwrap();
        let s = drv.read_sample().unwrap();
        assert!(s.yaw_rad.is_finite());
        h.set_faults(Faults {
            imu_unresponsive: true,
            ..Faults::default()
        });
        assert!(drv.read_sample().is_err());
        h.stop();
    }

    #[test]
    fn pulses_move_the_robot() {
        let w = World::builtin("thesis_hallway").unwrap();
        let h = SimWorld::start(w, SimOptions::default()).unwrap();
        let mut sink = h.drive_sink();
        sink(servo_pid::PulseCommand {
            stamp_ns: 0,
            left_us: Some(1700),
            right_us: Some(1300),
        });
        std::thread::sleep(Duration::from_millis(600));
        let t = h.truth();
        let last = t.last().unwrap();
        assert!(last.x_m > 0.03, "{last:?}");
        h.stop();
    }
}
