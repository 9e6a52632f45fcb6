//! `radarmap demo --fleet 2 --live` end to end on a short fleet (robot1 4 m along fleet_floor's corridor,
//! told its start; robot2 from the south-west room through its doorway into the corridor, matched near a
//! rough start): two daemons on their own emulated devices publish over Zenoh on loopback, the base station
//! aligns and fuses, and serves the Foxglove live view, which a WebSocket client (tungstenite, not the
//! server's code) reads the whole run.
//!
//! - The merged map is written and scored against the truth; robot2's alignment is accepted and within
//!   10 cm and 1° of its true start (a wrong match is metres or tens of degrees off). This short fleet
//!   overlaps over 1.5 m of corridor only: 1.3 to 2.6 cm and 0.29° to 0.55° in two runs and four replays
//!   (crates/fleet/NOTES.md).
//! - The live view: the fused map on `/map` in frame `map` with walls; every robot's aligned pose on `/tf`
//!   (`map`→`robot1`, `map`→`robot2`), robot1's along its corridor; `/fleet/status` says how each robot was
//!   aligned, with robot2's score; `/log` says when robot2 was aligned.

use std::collections::{BTreeMap, HashMap};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

// ------------------------------------------------------------------ a minimal protobuf and Foxglove client

/// (field number, wire type, varint or fixed value, bytes) of each field of one protobuf message.
fn fields(buf: &[u8]) -> Vec<(u32, u64, &[u8])> {
    fn varint(buf: &[u8], pos: &mut usize) -> u64 {
        let mut v = 0u64;
        let mut shift = 0;
        while *pos < buf.len() {
            let b = buf[*pos];
            *pos += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                break;
            }
            shift += 7;
        }
        v
    }
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let key = varint(buf, &mut pos);
        let n = (key >> 3) as u32;
        match key & 7 {
            0 => out.push((n, varint(buf, &mut pos), &buf[0..0])),
            1 => {
                out.push((
                    n,
                    u64::from_le_bytes(buf[pos..pos + 8].try_into().unwrap()),
                    &buf[0..0],
                ));
                pos += 8;
            }
            2 => {
                let len = varint(buf, &mut pos) as usize;
                out.push((n, 0, &buf[pos..pos + len]));
                pos += len;
            }
            5 => {
                out.push((
                    n,
                    u64::from(u32::from_le_bytes(buf[pos..pos + 4].try_into().unwrap())),
                    &buf[0..0],
                ));
                pos += 4;
            }
            t => panic!("wire type {t}"),
        }
    }
    out
}

fn text_field(buf: &[u8], n: u32) -> String {
    fields(buf)
        .iter()
        .find(|f| f.0 == n)
        .map(|f| String::from_utf8_lossy(f.2).into_owned())
        .unwrap_or_default()
}

fn f64_field(buf: &[u8], n: u32) -> f64 {
    fields(buf)
        .iter()
        .find(|f| f.0 == n)
        .map_or(0.0, |f| f64::from_bits(f.1))
}

struct Client {
    ws: WebSocket<TcpStream>,
    /// topic → channel id
    channels: HashMap<String, u64>,
    /// subscription id → topic
    subs: HashMap<u32, String>,
    closed: bool,
}

impl Client {
    fn connect(port: u16) -> Client {
        let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect");
        stream.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
        let mut req = format!("ws://127.0.0.1:{port}/").into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        let (ws, _) = tungstenite::client(req, stream).expect("WebSocket handshake");
        Client {
            ws,
            channels: HashMap::new(),
            subs: HashMap::new(),
            closed: false,
        }
    }

    /// The next data message (topic, payload), handling advertisements on the way.
    fn next(&mut self) -> Option<(String, Vec<u8>)> {
        match self.ws.read() {
            Ok(Message::Text(t)) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().unwrap() {
                        self.channels
                            .insert(c["topic"].as_str().unwrap().into(), c["id"].as_u64().unwrap());
                    }
                }
                None
            }
            Ok(Message::Binary(b)) if b.first() == Some(&1) && b.len() >= 13 => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                Some((self.subs.get(&sub)?.clone(), b[13..].to_vec()))
            }
            Ok(_) => None,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                None
            }
            Err(_) => {
                self.closed = true;
                None
            }
        }
    }

    fn subscribe(&mut self, topics: &[&str]) {
        let t0 = Instant::now();
        while !topics.iter().all(|t| self.channels.contains_key(*t)) {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "advertised: {:?}",
                self.channels.keys()
            );
            self.next();
        }
        let subs: Vec<serde_json::Value> = topics
            .iter()
            .enumerate()
            .map(|(i, t)| {
                self.subs.insert(i as u32 + 1, t.to_string());
                serde_json::json!({"id": i + 1, "channelId": self.channels[*t]})
            })
            .collect();
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        self.ws.send(Message::Text(msg.to_string().into())).unwrap();
    }
}

// ------------------------------------------------------------------------------------------- the test

#[test]
fn a_fleet_of_two_merges_aligns_within_10_cm_and_1_degree_and_serves_the_live_view() {
    let out = tempfile::tempdir().unwrap();
    let fleet_file = concat!(env!("CARGO_MANIFEST_DIR"), "/data/fleet_short.fleet.toml");
    let log_path = out.path().join("demo.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let mut child = Command::new(radarmap_tests::radarmap_bin())
        .args([
            "demo",
            "--fleet",
            "2",
            "--max-s",
            "90",
            "--live",
            "--live-port",
            "0",
            "--fleet-file",
            fleet_file,
        ])
        .arg("--out")
        .arg(out.path().join("out"))
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    // The station's live view port, from its log line.
    let t0 = Instant::now();
    let port = loop {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        let port = text
            .split("WebSocket server on ws://")
            .nth(1)
            .and_then(|r| r.split(':').nth(1))
            .map(|p| p.chars().take_while(char::is_ascii_digit).collect::<String>())
            .and_then(|p| p.parse::<u16>().ok());
        if let Some(p) = port {
            break p;
        }
        if t0.elapsed() > Duration::from_secs(60) || child.try_wait().unwrap().is_some() {
            let _ = child.kill();
            panic!("no live view:\n{text}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut c = Client::connect(port);
    c.subscribe(&["/map", "/tf", "/fleet/status", "/log"]);
    let mut maps = Vec::new();
    let mut tf: BTreeMap<String, Vec<(String, f64, f64)>> = BTreeMap::new();
    let mut status = Vec::new();
    let mut logs = Vec::new();
    let t0 = Instant::now();
    let status_code = loop {
        assert!(t0.elapsed() < Duration::from_secs(240), "the demo did not end");
        if c.closed {
            // The station stopped its server; the demo ends.
            match child.try_wait().unwrap() {
                Some(s) => break s,
                None => std::thread::sleep(Duration::from_millis(100)),
            }
            continue;
        }
        let Some((topic, payload)) = c.next() else {
            continue;
        };
        match topic.as_str() {
            "/map" => maps.push((
                text_field(&payload, 2),
                radarmap::record::channels::decode_grid(&payload).expect("a foxglove.Grid"),
            )),
            "/tf" => {
                let tr = fields(&payload)
                    .into_iter()
                    .find(|f| f.0 == 4)
                    .map_or(&[][..], |f| f.2);
                tf.entry(text_field(&payload, 3)).or_default().push((
                    text_field(&payload, 2),
                    f64_field(tr, 1),
                    f64_field(tr, 2),
                ));
            }
            "/fleet/status" => status.push(serde_json::from_slice::<serde_json::Value>(&payload).unwrap()),
            "/log" => logs.push(text_field(&payload, 3)),
            _ => {}
        }
    };
    let text = std::fs::read_to_string(&log_path).unwrap_or_default();
    assert!(status_code.success(), "{text}");

    // The files and the scores.
    let dir = out.path().join("out");
    let (_meta, merged) = ogm::load_map(&dir.join("merged.yaml")).unwrap();
    assert!(
        merged.data.iter().filter(|&&v| v >= 65).count() > 50,
        "the merged map has walls"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("fleet_scores.json")).unwrap()).unwrap();
    let robots = r["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    assert_eq!(robots[0]["known_start"], true);
    assert!(r["merged"]["f1"].as_f64().unwrap() > 0.3, "{}", r["merged"]);
    for rb in robots {
        assert!(rb["bytes_per_s"].as_f64().unwrap() > 1000.0, "{rb}");
        assert!(rb["scores"]["f1"].as_f64().unwrap() > 0.3, "{rb}");
    }
    let r2 = &robots[1];
    let (Some(m), Some(d)) = (
        r2["alignment_error_m"].as_f64(),
        r2["alignment_error_deg"].as_f64(),
    ) else {
        panic!("robot2 was not aligned: {}", r["station"]);
    };
    assert!(
        m < 0.10 && d < 1.0,
        "robot2 aligned with an error of {m} m, {d} deg: {r2}"
    );
    assert_eq!(
        r["station"]["refused"].as_object().map_or(0, |o| o.len()),
        0,
        "{}",
        r["station"]
    );

    // The live view.
    let (frame, last) = maps.last().expect("maps on /map");
    assert_eq!(frame, "map");
    assert!(
        last.data.iter().filter(|&&v| v >= 65).count() > 50,
        "the live map has walls"
    );
    let r1_tf = tf.get("robot1").expect("robot1 on /tf");
    assert!(r1_tf.iter().all(|(parent, _, _)| parent == "map"));
    // robot1 drives 4 m east from (0.8, 4.0) along the corridor: its aligned poses stay on that line.
    assert!(
        r1_tf
            .iter()
            .all(|&(_, x, y)| (0.3..5.5).contains(&x) && (y - 4.0).abs() < 0.5),
        "{r1_tf:?}"
    );
    assert!(
        tf.contains_key("robot2"),
        "robot2 on /tf once aligned: {:?}",
        tf.keys()
    );
    let last_status = status.last().expect("/fleet/status");
    let by: BTreeMap<String, serde_json::Value> = last_status["robots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v["robot"].as_str().unwrap().to_string(), v.clone()))
        .collect();
    assert_eq!(by["robot1"]["aligned_by"], "start_pose", "{last_status}");
    assert_eq!(by["robot2"]["aligned_by"], "map_matching", "{last_status}");
    let score = by["robot2"]["score"].as_f64().unwrap();
    assert!(score > 0.0 && score <= 1.0, "{last_status}");
    assert_eq!(last_status["refused_total"], 0, "{last_status}");
    assert!(
        logs.iter().any(|l| l.starts_with("robot2 aligned at")),
        "{logs:?}"
    );
}
