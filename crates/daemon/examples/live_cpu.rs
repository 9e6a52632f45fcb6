//! What the Foxglove live view costs the pipeline: the demo (simulated hallway on pseudo-terminals, real
//! time, shared memory on) run three times, live view off, on with no client, on with one client subscribed
//! to every channel and reading; for each the pipeline thread's CPU per radar frame (`Core::step` alone, and the whole loop
//! iteration with the hand-offs) and the process's CPU per radar frame (all threads: sim, devices, recorder,
//! share, live view and its server).
//!
//! ```sh
//! cargo run --release -p radarmap --example live_cpu [-- SECONDS]    # default 40 s per run
//! ```
//!
//! The numbers are in crates/daemon/NOTES.md ("Live view: CPU").

use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use radarmap::demo::{self, DemoOptions};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

/// utime + stime of this process, ns (from /proc/self/stat, in clock ticks of 10 ms).
fn process_cpu_ns() -> u64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0);
    ticks * 10_000_000
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(8765)
}

/// A reading client: subscribes to every advertised channel, counts bytes until `stop`.
fn client(port: u16, stop: Arc<AtomicBool>, bytes: Arc<AtomicU64>) {
    let t0 = std::time::Instant::now();
    let stream = loop {
        match TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => break s,
            Err(_) if t0.elapsed() < Duration::from_secs(60) => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => {
                eprintln!("client: {e}");
                return;
            }
        }
    };
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    let Ok(mut req) = format!("ws://127.0.0.1:{port}/").into_client_request() else {
        return;
    };
    if let Ok(v) = "foxglove.sdk.v1".parse() {
        req.headers_mut().insert("Sec-WebSocket-Protocol", v);
    }
    let Ok((mut ws, _)) = tungstenite::client(req, stream) else {
        eprintln!("client: handshake failed");
        return;
    };
    let mut next_id = 1u32;
    while !stop.load(Ordering::Relaxed) {
        match ws.read() {
            Ok(Message::Text(t)) => {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&t) else {
                    continue;
                };
                if v["op"] == "advertise" {
                    let subs: Vec<serde_json::Value> = v["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|c| {
                            next_id += 1;
                            serde_json::json!({"id": next_id, "channelId": c["id"]})
                        })
                        .collect();
                    let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                    let _ = ws.send(Message::Text(msg.to_string().into()));
                }
            }
            Ok(Message::Binary(b)) => {
                bytes.fetch_add(b.len() as u64, Ordering::Relaxed);
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => break,
        }
    }
}

fn main() {
    let secs: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(40.0);
    println!(
        "| live view | radar frames | Core::step µs/frame | pipeline iteration µs/frame (mean, p50, p99) | process CPU ms/frame | client KiB/s | live drops |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (label, live, with_client) in [
        ("off", false, false),
        ("on, no client", true, false),
        ("on, 1 client (all channels)", true, true),
    ] {
        let out = tempfile::tempdir().expect("tempdir");
        let mut opts = DemoOptions::new("thesis_hallway", out.path());
        opts.max_duration = Duration::from_secs_f64(secs);
        // No log: the demo would then re-map it with the thesis preset, CPU that is not the live view's.
        opts.record = false;
        // Shared memory on in every run, as `radarmap demo` and `run` have it: its map export (every frame)
        // is then common to all three.
        let iox_root = tempfile::tempdir().expect("tempdir");
        opts.share = Some(radarmap::share::ShareConfig {
            iceoryx2_config: None,
            root_path: Some(iox_root.path().to_path_buf()),
            prefix: Some(format!("rmcpu{}_", std::process::id())),
        });
        let port = free_port();
        if live {
            opts.live = Some(radarmap::config::LiveSection {
                enabled: true,
                port,
                ..Default::default()
            });
        }
        let stop = Arc::new(AtomicBool::new(false));
        let bytes = Arc::new(AtomicU64::new(0));
        let reader = with_client.then(|| {
            let (stop, bytes) = (stop.clone(), bytes.clone());
            std::thread::spawn(move || client(port, stop, bytes))
        });
        let cpu0 = process_cpu_ns();
        let report = demo::run(&opts).expect("demo");
        let cpu = process_cpu_ns().saturating_sub(cpu0);
        stop.store(true, Ordering::Relaxed);
        if let Some(r) = reader {
            let _ = r.join();
        }
        let frames = report.radar_frames.max(1);
        println!(
            "| {label} | {} | {:.1} | {:.1}, {:.1}, {:.1} | {:.2} | {:.0} | {} |",
            report.radar_frames,
            report.radar_step_us,
            report.radar_iteration_us[0],
            report.radar_iteration_us[1],
            report.radar_iteration_us[2],
            cpu as f64 / frames as f64 / 1e6,
            bytes.load(Ordering::Relaxed) as f64 / 1024.0 / report.run_s.max(1e-3),
            report.live_drops,
        );
    }
}
