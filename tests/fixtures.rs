//! The recorded fixtures (`fixtures/`, made by `make_fixtures`): every clone has them, so these run
//! without `../shared`. Each recording is checked against its golden output, and each trace drives the
//! real code it was recorded from.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::path::PathBuf;
use std::time::Duration;

use radarmap_tests::{fixtures_dir, inspect_golden, inspect_json, replay_golden};

/// The `.dat` captures with their `.cfg`, by name.
fn captures() -> Vec<(String, PathBuf, PathBuf)> {
    let dir = fixtures_dir().join("radar");
    let mut out = Vec::new();
    for e in std::fs::read_dir(&dir).expect("fixtures/radar") {
        let p = e.expect("entry").path();
        if p.extension().is_some_and(|x| x == "dat") {
            let name = p.file_stem().expect("stem").to_string_lossy().to_string();
            out.push((name, p.clone(), p.with_extension("cfg")));
        }
    }
    out.sort();
    assert!(!out.is_empty(), "no .dat fixtures in {}", dir.display());
    out
}

#[test]
fn every_capture_inspects_as_its_golden_with_no_frame_rejected() {
    for (name, dat, cfg) in captures() {
        assert!(
            cfg.is_file(),
            "{name}: the .cfg it ran, {}, is missing",
            cfg.display()
        );
        let got = inspect_golden(&dat, &cfg).expect("inspect");
        let golden_path = dat.with_extension("inspect.golden.jsonl");
        let golden = std::fs::read_to_string(&golden_path).expect("golden inspect output");
        assert_eq!(
            got,
            golden,
            "{name}: `radarmap inspect --json` differs from {} (remake the goldens with \
             `cargo run -p radarmap-tests --bin make_fixtures -- --goldens` if the change is meant)",
            golden_path.display()
        );
        let summary: serde_json::Value =
            serde_json::from_str(got.lines().rev().nth(1).expect("a summary line")).expect("summary JSON");
        let s = &summary["summary"];
        assert!(s["frames"].as_u64().unwrap_or(0) >= 100, "{name}: {s}");
        assert_eq!(s["rejected"].as_u64(), Some(0), "{name}: {s}");
        assert_eq!(s["integrity"]["failed"].as_u64(), Some(0), "{name}: {s}");
        assert_eq!(
            s["integrity"]["checked"].as_u64(),
            s["frames"].as_u64(),
            "{name}: every frame was checked against its .cfg: {s}"
        );
        assert_eq!(s["dropped_bytes"].as_u64(), Some(0), "{name}: {s}");
    }
}

#[test]
fn a_capture_with_one_corrupted_point_is_caught() {
    // The golden capture passes; the same bytes with one point's x mantissa flipped must not.
    let (name, dat, cfg) = captures().remove(0);
    let mut bytes = std::fs::read(&dat).expect("dat");
    let tmp = tempfile::tempdir().expect("tempdir");
    // The first frame's header is 40 bytes, then TLV 1's 8-byte header, then the first point's x (f32 LE).
    let x_byte = 40 + 8 + 2;
    bytes[x_byte] ^= 0x10;
    let bad = tmp.path().join("bad.dat");
    std::fs::write(&bad, &bytes).expect("write");
    let got = inspect_json(&bad, &cfg).expect("inspect");
    let summary: serde_json::Value =
        serde_json::from_str(got.lines().last().expect("summary")).expect("summary JSON");
    let integrity = &summary["summary"]["integrity"];
    assert_eq!(
        integrity["failed"].as_u64(),
        Some(1),
        "{name}: a flipped x mantissa bit in frame 0 was not caught: {summary}"
    );
    assert_eq!(
        integrity["failed_by_check"]["range"].as_u64(),
        Some(1),
        "{name}: the moved point is off the range grid: {summary}"
    );
}

#[test]
fn the_demo_log_replays_to_its_golden_map_and_scores() {
    let fx = fixtures_dir();
    let golden = std::fs::read_to_string(fx.join("demo/replay.json")).expect("fixtures/demo/replay.json");
    let got = replay_golden(&fx).expect("replay the fixture log");
    assert_eq!(
        got.trim(),
        golden.trim(),
        "replaying fixtures/demo/log no longer gives the recorded map (remake the goldens with \
         `cargo run -p radarmap-tests --bin make_fixtures -- --goldens` if the change is meant)"
    );
    let g: serde_json::Value = serde_json::from_str(&golden).expect("golden JSON");
    let f1 = g["scores"]["f1"].as_f64().expect("f1");
    assert!(f1 > 0.8, "the fixture run maps its corridor: F1 {f1}");
}

/// One recorded transfer of the CLI session: the line sent and the reply lines.
fn cli_session() -> Vec<(String, Vec<String>)> {
    let text = std::fs::read_to_string(fixtures_dir().join("cli/session.txt")).expect("cli/session.txt");
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for l in text.lines() {
        if let Some(sent) = l.strip_prefix("> ").or(if l == ">" { Some("") } else { None }) {
            out.push((sent.to_string(), Vec::new()));
        } else if let Some(reply) = l.strip_prefix("< ") {
            out.last_mut()
                .expect("a reply after a line")
                .1
                .push(reply.to_string());
        }
    }
    out
}

#[test]
fn the_recorded_cli_session_is_what_the_board_emulator_answers() {
    let session = cli_session();
    assert!(session.len() > 20, "the session sends the whole .cfg");
    let mut emu = awr1843::emulator::CliEmulator::new();
    let _ = emu.take_boot_output();
    for (sent, recorded) in &session {
        let reply = emu.feed(format!("{sent}\n").as_bytes());
        let got = awr1843::cli::reply_lines(sent, &reply);
        assert_eq!(&got, recorded, "reply to '{sent}'");
    }
    assert!(
        session
            .iter()
            .any(|(s, r)| s == "sensorStart" && r.iter().any(|l| l == "Done")),
        "the recorded board started"
    );
}

/// A transport that plays a recorded bno055 trace: each host write must be the recorded one, and the
/// chip's recorded answers become readable after it.
struct TracePlayer {
    script: VecDeque<(bool, Vec<u8>)>,
    readable: VecDeque<u8>,
    writes: usize,
}

impl TracePlayer {
    fn release_answers(&mut self) {
        while let Some((false, _)) = self.script.front() {
            if let Some((_, bytes)) = self.script.pop_front() {
                self.readable.extend(bytes);
            }
        }
    }
}

impl Write for TracePlayer {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let Some((true, want)) = self.script.pop_front() else {
            panic!(
                "write {} of {buf:02x?}: the trace has no more host writes",
                self.writes
            );
        };
        assert_eq!(
            buf,
            want.as_slice(),
            "host write {} differs from the trace",
            self.writes
        );
        self.writes += 1;
        self.release_answers();
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Read for TracePlayer {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.readable.is_empty() {
            return Err(io::Error::new(io::ErrorKind::TimedOut, "no answer in the trace"));
        }
        let n = buf.len().min(self.readable.len());
        for b in buf.iter_mut().take(n) {
            *b = self.readable.pop_front().unwrap_or(0);
        }
        Ok(n)
    }
}

#[test]
fn the_recorded_bno055_trace_drives_the_real_driver_to_the_same_bytes() {
    let text =
        std::fs::read_to_string(fixtures_dir().join("imu/bno055_trace.txt")).expect("imu/bno055_trace.txt");
    let mut script = VecDeque::new();
    for l in text.lines().filter(|l| !l.starts_with('#')) {
        let (to_chip, hex) = match l.split_at_checked(2) {
            Some(("> ", h)) => (true, h),
            Some(("< ", h)) => (false, h),
            _ => panic!("bad trace line '{l}'"),
        };
        let bytes: Vec<u8> = hex
            .split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).expect("hex byte"))
            .collect();
        script.push_back((to_chip, bytes));
    }
    let total_writes = script.iter().filter(|(w, _)| *w).count();
    let mut player = TracePlayer {
        script,
        readable: VecDeque::new(),
        writes: 0,
    };
    player.release_answers();
    use bno055::Clock;
    let clock = bno055::ManualClock::new(0);
    let mut drv = bno055::Bno055::new(player, clock.clone());
    drv.bring_up(&bno055::Config::default())
        .expect("bring-up from the trace");
    let boot_ns = clock.now_ns();
    let mut samples = Vec::new();
    for k in 0..20u64 {
        clock.advance_to(boot_ns + (k + 1) * 20_000_000);
        samples.push(drv.read_sample().expect("a sample from the trace"));
    }
    let player = drv.transport_mut();
    assert_eq!(
        player.writes, total_writes,
        "the driver made every recorded write"
    );
    assert!(
        player.script.is_empty() && player.readable.is_empty(),
        "and read every answer"
    );
    assert!(samples.iter().all(|s| s.yaw_rad.is_finite()));
    let _ = Duration::ZERO;
}
