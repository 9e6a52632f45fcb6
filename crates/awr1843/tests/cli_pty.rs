//! The CLI session against the board emulator through a real pseudo-terminal pair.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use awr1843::cli::{CliError, CliSession};
use awr1843::emulator::{CliEmulator, Firmware};
use serialport::{SerialPort, TTYPort};

struct Board {
    emulator: Arc<Mutex<CliEmulator>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Board {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

/// Starts an emulated board on the master side; returns it and the slave side (the "serial port").
fn board(firmware: Firmware) -> (Board, TTYPort) {
    let (mut master, mut slave) = TTYPort::pair().unwrap();
    master.set_timeout(Duration::from_millis(10)).unwrap();
    slave.set_timeout(Duration::from_millis(20)).unwrap();
    let emulator = Arc::new(Mutex::new(CliEmulator::with_firmware(firmware)));
    let stop = Arc::new(AtomicBool::new(false));
    let (e, s) = (emulator.clone(), stop.clone());
    let thread = std::thread::spawn(move || {
        let boot = e.lock().unwrap().take_boot_output();
        master.write_all(&boot).unwrap();
        let mut buf = [0u8; 512];
        while !s.load(Ordering::SeqCst) {
            match master.read(&mut buf) {
                Ok(n) if n > 0 => {
                    let out = e.lock().unwrap().feed(&buf[..n]);
                    master.write_all(&out).unwrap();
                }
                _ => {}
            }
        }
    });
    (
        Board {
            emulator,
            stop,
            thread: Some(thread),
        },
        slave,
    )
}

fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures");
    if p.is_dir() {
        Some(p)
    } else {
        println!("SKIPPED: ../shared not found");
        None
    }
}

#[test]
fn session_reads_the_boot_banner_and_queries_version() {
    let (_board, port) = board(Firmware::SDK_3_5);
    let mut s = CliSession::new(port, Duration::from_secs(2));
    let banner = s.sync().unwrap();
    assert!(banner.contains("xWR18xx MMW Demo 03.05.00.04"), "{banner:?}");
    let v = s.version().unwrap();
    assert_eq!(v.platform.as_deref(), Some("xWR18xx"));
    assert_eq!(v.sdk_version.as_deref(), Some("03.05.00.04"));
    // A second sync finds no banner and elicits a prompt with an empty line.
    s.sync().unwrap();
}

#[test]
fn thesis_cfg_configures_an_sdk31_board_and_starts_streaming() {
    let Some(dir) = shared() else { return };
    let cfg = std::fs::read_to_string(dir.join("thesis/1843_3d.cfg")).unwrap();
    let (board, port) = board(Firmware::SDK_3_1);
    let mut s = CliSession::new(port, Duration::from_secs(2));
    let logged = Arc::new(Mutex::new(Vec::new()));
    let l = logged.clone();
    s.set_observer(move |e| l.lock().unwrap().push(e.sent.clone()));
    s.sync().unwrap();
    let sent = s.send_config(&cfg).unwrap();
    assert_eq!(sent, 23);
    let e = board.emulator.lock().unwrap();
    assert!(e.is_streaming());
    let p = e.params().unwrap();
    assert_eq!((p.num_tx, p.num_range_bins, p.num_doppler_bins), (2, 512, 32));
    drop(e);
    // Transcript: one exchange per line, raw replies with echo, \n\r and prompt.
    let t = s.transcript();
    assert_eq!(t.len(), 1 + 23);
    let first = t.iter().find(|x| x.sent == "sensorStop").unwrap();
    assert_eq!(
        first.reply,
        b"sensorStop\nIgnored: Sensor is already stopped\n\rDone\n\rmmwDemo:/>".to_vec()
    );
    assert!(t.iter().all(|x| x.ok));
    assert_eq!(logged.lock().unwrap().len(), 24);
    s.sensor_stop().unwrap();
    assert!(!board.emulator.lock().unwrap().is_streaming());
    s.sensor_start().unwrap();
    assert!(board.emulator.lock().unwrap().is_streaming());
}

#[test]
fn thesis_cfg_from_sdk31_is_refused_by_sdk35_firmware_at_sensor_start() {
    let Some(dir) = shared() else { return };
    let cfg = std::fs::read_to_string(dir.join("thesis/6843_3d.cfg")).unwrap();
    let (board, port) = board(Firmware::SDK_3_5);
    let mut s = CliSession::new(port, Duration::from_secs(2));
    s.sync().unwrap();
    match s.send_config(&cfg) {
        Err(CliError::Rejected { line, reply }) => {
            assert_eq!(line, "sensorStart");
            assert!(reply.contains("Full configuration must be provided"), "{reply}");
            assert!(reply.contains("Error -1"), "{reply}");
        }
        other => panic!("expected a rejection, got {other:?}"),
    }
    assert!(!board.emulator.lock().unwrap().is_streaming());
}

#[test]
fn sdk36_visualizer_cfg_configures_an_sdk35_board() {
    let Some(dir) = shared() else { return };
    let cfg = std::fs::read_to_string(dir.join("awr1843/dynmer1.cfg")).unwrap();
    let (board, port) = board(Firmware::SDK_3_5);
    let mut s = CliSession::new(port, Duration::from_secs(2));
    s.sync().unwrap();
    s.send_config(&cfg).unwrap();
    assert!(board.emulator.lock().unwrap().is_streaming());
    assert_eq!(
        board.emulator.lock().unwrap().params().unwrap().num_range_bins,
        256
    );
}

#[test]
fn unknown_command_fails_with_the_boards_words_and_the_line() {
    let (_board, port) = board(Firmware::SDK_3_5);
    let mut s = CliSession::new(port, Duration::from_secs(2));
    s.sync().unwrap();
    match s.send_config("sensorStop\nsensorStrat\nflushCfg\n") {
        Err(CliError::UnknownCommand { line, reply }) => {
            assert_eq!(line, "sensorStrat");
            assert_eq!(reply, "'sensorStrat' is not recognized as a CLI command");
        }
        other => panic!("{other:?}"),
    }
    match s.send_line("frameCfg 0 1 32") {
        Err(CliError::Rejected { line, reply }) => {
            assert_eq!(line, "frameCfg 0 1 32");
            assert_eq!(reply, "Error: Invalid usage of the CLI command\nError -1");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn silent_board_times_out_cleanly() {
    let (_master, mut slave) = TTYPort::pair().unwrap();
    slave.set_timeout(Duration::from_millis(20)).unwrap();
    let mut s = CliSession::new(slave, Duration::from_millis(300));
    let t0 = Instant::now();
    match s.send_line("sensorStop") {
        Err(CliError::Timeout { line, .. }) => assert_eq!(line, "sensorStop"),
        other => panic!("{other:?}"),
    }
    assert!(t0.elapsed() >= Duration::from_millis(300));
    assert!(!s.transcript()[0].ok);
}

/// A port that returns `WouldBlock` a few times per byte, and delivers the board's reply one byte at a time.
struct Dribble {
    emulator: CliEmulator,
    pending: Vec<u8>,
    tick: u32,
}

impl Read for Dribble {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.tick += 1;
        if !self.tick.is_multiple_of(3) || self.pending.is_empty() || buf.is_empty() {
            return Err(std::io::ErrorKind::WouldBlock.into());
        }
        buf[0] = self.pending.remove(0);
        Ok(1)
    }
}

impl Write for Dribble {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let out = self.emulator.feed(buf);
        self.pending.extend(out);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn would_block_ports_and_byte_at_a_time_replies_work() {
    let mut emulator = CliEmulator::new();
    let pending = emulator.take_boot_output();
    let mut s = CliSession::new(
        Dribble {
            emulator,
            pending,
            tick: 0,
        },
        Duration::from_secs(2),
    );
    assert!(s.sync().unwrap().contains("MMW Demo"));
    assert_eq!(s.send_line("channelCfg 15 5 0").unwrap(), vec!["Done"]);
    s.sensor_stop().unwrap();
}

#[test]
fn open_cli_port_opens_a_tty_by_path_and_talks_to_the_board() {
    let (mut master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    let port = awr1843::port::open_cli_port(&path, awr1843::port::CLI_BAUD).unwrap();
    master.set_timeout(Duration::from_millis(10)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let t = std::thread::spawn(move || {
        let mut e = CliEmulator::new();
        let mut buf = [0u8; 256];
        while !s2.load(Ordering::SeqCst) {
            if let Ok(n @ 1..) = master.read(&mut buf) {
                let out = e.feed(&buf[..n]);
                master.write_all(&out).unwrap();
            }
        }
    });
    let mut s = CliSession::new(port, Duration::from_secs(2));
    s.sync().unwrap();
    assert_eq!(s.version().unwrap().sdk_version.as_deref(), Some("03.05.00.04"));
    stop.store(true, Ordering::SeqCst);
    t.join().unwrap();
    drop(slave);
    let err = awr1843::port::open_data_port("/dev/does-not-exist", awr1843::port::DATA_BAUD).unwrap_err();
    assert!(
        err.to_string()
            .contains("data port /dev/does-not-exist at 921600 baud"),
        "{err}"
    );
}
