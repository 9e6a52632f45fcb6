//! Remakes `fixtures/`: the frames, logs and traces the project records itself, and their golden outputs.
//!
//! ```text
//! cargo run -p radarmap-tests --bin make_fixtures --release          # everything
//! cargo run -p radarmap-tests --bin make_fixtures --release -- --no-demo   # all but the demo log
//! cargo run -p radarmap-tests --bin make_fixtures --release -- --goldens   # only the golden outputs
//! ```
//!
//! `--goldens` keeps every recording and recomputes what is derived from them (after a change of
//! `radarmap inspect`'s output or of the mapping pipeline, which `tests/fixtures.rs` then catches).
//!
//! * `radar/<name>.dat` with `radar/<name>.cfg`: for each supported `.cfg` (listed in [`RADAR_CFGS`]), the
//!   simulated board's data-port stream for the first [`DAT_FRAMES`] frames of `thesis_hallway` (seed 1),
//!   written to the master of a real pseudo-terminal and read back from its slave through the daemon's own
//!   data-port opener (`awr1843::port::open_data_port`, 921600 baud). The bytes come from the seeded offline
//!   simulation, so a remake gives the same files byte for byte. Golden: `radar/<name>.inspect.golden.jsonl`, what
//!   `radarmap inspect --json` prints of it without the points (a line per frame with its integrity
//!   result, the summary), and the SHA-256 of the whole output.
//! * `cli/session.txt`: the CLI session that configures the board with `config/radar.cfg`, the real
//!   `awr1843::CliSession` against the CLI emulator over a pty: every line sent and the board's reply.
//! * `imu/bno055_trace.txt`: the real bno055 driver's UART traffic with the register-level emulator (a
//!   manual clock, so it is deterministic): bring-up, then [`IMU_SAMPLES`] sample reads, one line per
//!   transfer: `> hex` host to chip, `< hex` chip to host.
//! * `demo/log/*.mcap`: `radarmap demo --world fixtures/worlds/short_corridor.toml`, a run of the real daemon
//!   on ptys (real time: a remake gives another log). Goldens: `demo/replay.json`, the SHA-256 of the map
//!   `radarmap replay` makes of it and its scores against the world's truth.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use radarmap_tests::{config_dir, fixtures_dir, inspect_golden, radarmap_bin, replay_golden};

/// Where a fixture's `.cfg` comes from.
enum CfgSource {
    /// A file of `config/`.
    File(&'static str),
    /// `config/radar.cfg` with the line of one command replaced.
    Edit(&'static str, &'static str),
}

/// The `.cfg` files the fixtures record, by fixture name: the shipped ones and every supported variant.
const RADAR_CFGS: &[(&str, CfgSource)] = &[
    ("radar", CfgSource::File("radar.cfg")),
    ("radar_3tx", CfgSource::File("radar_3tx.cfg")),
    (
        "radar_range_bias",
        CfgSource::Edit(
            "compRangeBiasAndRxChanPhase",
            "compRangeBiasAndRxChanPhase 0.05 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0",
        ),
    ),
    (
        "radar_extended_velocity",
        CfgSource::Edit("extendedMaxVelocity", "extendedMaxVelocity -1 1"),
    ),
];

/// The text of a fixture's `.cfg`.
fn cfg_text(src: &CfgSource) -> Result<String, String> {
    let read = |name: &str| {
        let p = config_dir().join(name);
        std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))
    };
    match src {
        CfgSource::File(name) => read(name),
        CfgSource::Edit(command, line) => awr1843::cfg::replace_command(&read("radar.cfg")?, command, line)
            .ok_or_else(|| format!("config/radar.cfg has no {command} line to replace")),
    }
}
/// Frames per `.dat` capture (10 s at the shipped 15 Hz).
pub const DAT_FRAMES: usize = 150;
/// IMU samples read in the trace after bring-up.
pub const IMU_SAMPLES: usize = 20;

/// One part of the fixtures: writes its files under the fixtures folder.
type Step = Box<dyn Fn(&Path) -> Result<(), String>>;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let demo = !args.iter().any(|a| a == "--no-demo");
    let out = fixtures_dir();
    if args.iter().any(|a| a == "--goldens") {
        return match make_goldens(&out) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("make_fixtures: goldens: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let steps: Vec<(&str, Step)> = vec![
        ("radar captures", Box::new(make_radar)),
        ("cli session", Box::new(make_cli)),
        ("imu trace", Box::new(make_imu)),
    ];
    for (name, f) in &steps {
        eprintln!("make_fixtures: {name}");
        if let Err(e) = f(&out) {
            eprintln!("make_fixtures: {name}: {e}");
            return ExitCode::FAILURE;
        }
    }
    if demo {
        eprintln!("make_fixtures: demo log (real time, about 20 s)");
        if let Err(e) = make_demo(&out) {
            eprintln!("make_fixtures: demo: {e}");
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// The radar captures: offline frames through a real pty into the daemon's data-port opener.
fn make_radar(out: &Path) -> Result<(), String> {
    let world = sim::world::World::builtin("thesis_hallway").map_err(|e| e.to_string())?;
    for (name, src) in RADAR_CFGS {
        let cfg_text = cfg_text(src)?;
        let opts = sim::offline::OfflineOptions {
            seed: 1,
            cfg_text: cfg_text.clone(),
            imu: false,
            ..sim::offline::OfflineOptions::default()
        };
        let run = sim::offline::generate(&world, &opts).map_err(|e| e.to_string())?;
        let sent: Vec<u8> = run
            .events
            .iter()
            .filter_map(|e| match e {
                sim::offline::Event::Radar { bytes, .. } => Some(bytes.as_slice()),
                sim::offline::Event::Imu { .. } => None,
            })
            .take(DAT_FRAMES)
            .flatten()
            .copied()
            .collect();
        let got = through_pty(&sent)?;
        if got != sent {
            return Err(format!(
                "{name}: the pty delivered {} bytes of {} sent, or other bytes",
                got.len(),
                sent.len()
            ));
        }
        let dat = out.join("radar").join(format!("{name}.dat"));
        write(&dat, &got)?;
        let cfg_copy = out.join("radar").join(format!("{name}.cfg"));
        write(&cfg_copy, cfg_text.as_bytes())?;
        let json = inspect_golden(&dat, &cfg_copy)?;
        write(
            &out.join("radar").join(format!("{name}.inspect.golden.jsonl")),
            json.as_bytes(),
        )?;
        eprintln!("  {name}: {} bytes, {DAT_FRAMES} frames", got.len());
    }
    Ok(())
}

/// Recomputes the goldens from the recordings in `out`.
fn make_goldens(out: &Path) -> Result<(), String> {
    for (name, _) in RADAR_CFGS {
        let dir = out.join("radar");
        let json = inspect_golden(&dir.join(format!("{name}.dat")), &dir.join(format!("{name}.cfg")))?;
        write(&dir.join(format!("{name}.inspect.golden.jsonl")), json.as_bytes())?;
    }
    let golden = replay_golden(out)?;
    write(
        &out.join("demo").join("replay.json"),
        format!("{golden}\n").as_bytes(),
    )
}

/// Writes `bytes` to a pty's master and reads them from its slave through `awr1843::port`.
fn through_pty(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let pty = sim::pty::Pty::open().map_err(|e| format!("pty: {e}"))?;
    let slave = pty.slave_path.to_string_lossy().to_string();
    let mut port =
        awr1843::port::open_data_port(&slave, awr1843::port::DATA_BAUD).map_err(|e| e.to_string())?;
    let mut got = Vec::with_capacity(bytes.len());
    let mut buf = [0u8; 4096];
    for chunk in bytes.chunks(1024) {
        pty.write_within(chunk, Duration::from_secs(2))
            .map_err(|e| format!("pty write: {e}"))?;
        let want = got.len() + chunk.len();
        let t0 = Instant::now();
        while got.len() < want && t0.elapsed() < Duration::from_secs(2) {
            match port.read(&mut buf) {
                Ok(n) => got.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => return Err(format!("data port read: {e}")),
            }
        }
    }
    Ok(got)
}

/// The CLI session: `CliSession` against the emulator on a pty.
fn make_cli(out: &Path) -> Result<(), String> {
    let cfg_text = std::fs::read_to_string(config_dir().join("radar.cfg")).map_err(|e| e.to_string())?;
    let pty = sim::pty::Pty::open().map_err(|e| format!("pty: {e}"))?;
    let slave = pty.slave_path.to_string_lossy().to_string();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let transcript = std::thread::scope(|s| {
        s.spawn(|| {
            let mut emu = awr1843::emulator::CliEmulator::new();
            let mut buf = [0u8; 512];
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                match pty.read_timeout(&mut buf, Duration::from_millis(20)) {
                    Ok(0) | Err(_) => {}
                    Ok(n) => {
                        let reply = emu.feed(&buf[..n]);
                        let _ = pty.write_within(&reply, Duration::from_secs(1));
                    }
                }
            }
        });
        let result = (|| {
            let port =
                awr1843::port::open_cli_port(&slave, awr1843::port::CLI_BAUD).map_err(|e| e.to_string())?;
            let mut session = awr1843::CliSession::new(port, Duration::from_secs(2));
            session.sync().map_err(|e| e.to_string())?;
            session.sensor_stop().map_err(|e| e.to_string())?;
            session.send_config(&cfg_text).map_err(|e| e.to_string())?;
            session.sensor_start().map_err(|e| e.to_string())?;
            session.sensor_stop().map_err(|e| e.to_string())?;
            Ok::<_, String>(session.take_transcript())
        })();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        result
    })?;
    let mut text = String::from(
        "# The CLI session that configures the board with config/radar.cfg (fixtures/README.md).\n\
         # '> ' the line the host sent; '< ' each line of the board's reply (echo and prompt stripped).\n",
    );
    for e in &transcript {
        text.push_str(&format!("> {}\n", e.sent));
        for l in awr1843::cli::reply_lines(&e.sent, &e.reply) {
            text.push_str(&format!("< {l}\n"));
        }
    }
    write(&out.join("cli").join("session.txt"), text.as_bytes())?;
    write(&out.join("cli").join("radar.cfg"), cfg_text.as_bytes())?;
    eprintln!("  {} exchanges", transcript.len());
    Ok(())
}

/// A transport that records every transfer.
struct Tee<T> {
    inner: T,
    log: Vec<(bool, Vec<u8>)>,
}

impl<T: Write> Write for Tee<T> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.log.push((true, buf[..n].to_vec()));
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<T: Read> Read for Tee<T> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n > 0 {
            self.log.push((false, buf[..n].to_vec()));
        }
        Ok(n)
    }
}

/// The bno055 register trace: the real driver against the emulator with a manual clock.
fn make_imu(out: &Path) -> Result<(), String> {
    use bno055::Clock;
    let clock = bno055::ManualClock::new(0);
    let emu = bno055::emulator::Emulator::new(bno055::emulator::EmulatorConfig {
        seed: 1,
        ..bno055::emulator::EmulatorConfig::default()
    });
    let tee = Tee {
        inner: bno055::emulator::Loopback::new(emu, clock.clone()),
        log: Vec::new(),
    };
    let mut drv = bno055::Bno055::new(tee, clock.clone());
    drv.bring_up(&bno055::Config::default())
        .map_err(|e| format!("bring-up: {e}"))?;
    let boot_ns = clock.now_ns();
    let mut samples = 0;
    for k in 0..IMU_SAMPLES {
        clock.advance_to(boot_ns + (k as u64 + 1) * 20_000_000);
        if drv.read_sample().is_ok() {
            samples += 1;
        }
    }
    let log = std::mem::take(&mut drv.transport_mut().log);
    let mut text = String::from(
        "# The bno055 driver's UART traffic with the register-level emulator (fixtures/README.md):\n\
         # bring-up in NDOF, then sample reads 20 ms apart. '> ' host to chip, '< ' chip to host, hex.\n",
    );
    for (to_chip, bytes) in &log {
        let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02x}")).collect();
        text.push_str(if *to_chip { "> " } else { "< " });
        text.push_str(&hex.join(" "));
        text.push('\n');
    }
    write(&out.join("imu").join("bno055_trace.txt"), text.as_bytes())?;
    eprintln!("  {} transfers, {samples} samples", log.len());
    Ok(())
}

/// The demo log and its replay goldens.
fn make_demo(out: &Path) -> Result<(), String> {
    let world = out.join("worlds").join("short_corridor.toml");
    let tmp = tempfile::tempdir().map_err(|e| e.to_string())?;
    let o = Command::new(radarmap_bin())
        .arg("demo")
        .arg("--world")
        .arg(&world)
        .arg("--out")
        .arg(tmp.path())
        .output()
        .map_err(|e| e.to_string())?;
    if !o.status.success() {
        return Err(format!("radarmap demo: {}", String::from_utf8_lossy(&o.stderr)));
    }
    let log_dir = out.join("demo").join("log");
    let _ = std::fs::remove_dir_all(&log_dir);
    std::fs::create_dir_all(&log_dir).map_err(|e| e.to_string())?;
    let mut logs: Vec<PathBuf> = std::fs::read_dir(tmp.path().join("log"))
        .map_err(|e| e.to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    logs.sort();
    for l in &logs {
        let name = l.file_name().ok_or("log name")?;
        std::fs::copy(l, log_dir.join(name)).map_err(|e| e.to_string())?;
    }
    let golden = replay_golden(out)?;
    write(
        &out.join("demo").join("replay.json"),
        format!("{golden}\n").as_bytes(),
    )?;
    eprintln!("  {} segments; {golden}", logs.len());
    Ok(())
}
