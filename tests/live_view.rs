//! Issue 20: sharing works out of the box, and the Foxglove live view serves real WebSocket clients.
//!
//! - `radarmap demo` with no config and no iceoryx2 file anywhere, beside `radarmap listen --once`: listen
//!   gets the live map (within its own 2 s timeout) — two processes, real shared memory.
//! - `radarmap demo --live`: a WebSocket client (tungstenite, not the server's code) with the subprotocol
//!   `foxglove.sdk.v1` finds the log's topics and schemas, subscribes to `/map` and decodes the
//!   `foxglove.Grid` with the schema the server advertised (a FileDescriptorSet, read by the small protobuf
//!   reader below); the maps it gets equal those `radarmap listen` gets at the same stamp (cells hash, size,
//!   origin).
//! - A second client that subscribes to everything and never reads (a 4 KiB receive buffer): the other
//!   client keeps getting maps, the pipeline drops no input, the radar rate stays the sensor's, and the live
//!   map replays from the log bit for bit.
//!
//! The simulated world runs in real time: the tests take turns.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use radarmap::record::channels::Ch;
use radarmap::share::cells_fnv1a;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn bin() -> &'static Path {
    radarmap_tests::radarmap_bin()
}

struct Demo {
    child: Child,
    log: PathBuf,
}

impl Demo {
    /// `radarmap demo` in `work`, stderr to a file; `extra` are more arguments.
    fn start(work: &Path, extra: &[&str]) -> Demo {
        let out = work.join("out");
        let log = work.join("demo.log");
        let file = std::fs::File::create(&log).expect("demo log");
        let child = Command::new(bin())
            .arg("demo")
            .arg("--out")
            .arg(&out)
            .args(extra)
            .current_dir(work)
            .env("HOME", work)
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdout(file.try_clone().expect("log"))
            .stderr(file)
            .spawn()
            .expect("spawn radarmap demo");
        Demo { child, log }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The port the live view bound (from its log line).
    fn live_port(&mut self) -> u16 {
        let t0 = Instant::now();
        loop {
            let text = self.log();
            if let Some(rest) = text.split("WebSocket server on ws://").nth(1) {
                let port = rest
                    .split(':')
                    .nth(1)
                    .map(|p| p.chars().take_while(char::is_ascii_digit).collect::<String>());
                if let Some(Ok(port)) = port.map(|p| p.parse::<u16>()) {
                    return port;
                }
            }
            if t0.elapsed() > Duration::from_secs(60) || self.child.try_wait().expect("wait").is_some() {
                let _ = self.child.kill();
                panic!("the demo started no live view:\n{text}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn wait(mut self) -> (std::process::ExitStatus, String) {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("wait") {
                return (s, self.log());
            }
            if t0.elapsed() > Duration::from_secs(120) {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("the demo did not end:\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn unique_share_args(tag: &str, root: &Path) -> Vec<String> {
    vec![
        "--iceoryx2-root".into(),
        root.display().to_string(),
        "--iceoryx2-prefix".into(),
        format!("rmlv{tag}{}_", std::process::id()),
    ]
}

// ------------------------------------------------------------------------------ a minimal protobuf reader

#[derive(Debug, Clone, Copy)]
enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

fn varint(buf: &[u8], pos: &mut usize) -> u64 {
    let mut v = 0u64;
    let mut shift = 0;
    loop {
        let b = buf[*pos];
        *pos += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return v;
        }
        shift += 7;
    }
}

/// Every (field number, value) of one message, in order.
fn wire_fields(buf: &[u8]) -> Vec<(u32, Wire<'_>)> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let key = varint(buf, &mut pos);
        let field = (key >> 3) as u32;
        let v = match key & 7 {
            0 => Wire::Varint(varint(buf, &mut pos)),
            1 => {
                let v = u64::from_le_bytes(buf[pos..pos + 8].try_into().unwrap());
                pos += 8;
                Wire::Fixed64(v)
            }
            2 => {
                let len = varint(buf, &mut pos) as usize;
                let v = &buf[pos..pos + len];
                pos += len;
                Wire::Bytes(v)
            }
            5 => {
                let v = u32::from_le_bytes(buf[pos..pos + 4].try_into().unwrap());
                pos += 4;
                Wire::Fixed32(v)
            }
            t => panic!("wire type {t} at {pos}"),
        };
        out.push((field, v));
    }
    out
}

fn bytes_of<'a>(fields: &[(u32, Wire<'a>)], n: u32) -> Vec<&'a [u8]> {
    fields
        .iter()
        .filter(|(f, _)| *f == n)
        .filter_map(|(_, v)| match v {
            Wire::Bytes(b) => Some(*b),
            _ => None,
        })
        .collect()
}

fn string_of(fields: &[(u32, Wire<'_>)], n: u32) -> String {
    bytes_of(fields, n)
        .first()
        .map(|b| String::from_utf8_lossy(b).into_owned())
        .unwrap_or_default()
}

/// An integer field, whichever of varint (uint32, int64, enum) and fixed32 (foxglove's `fixed32` counts)
/// the schema gave it.
fn varint_of(fields: &[(u32, Wire<'_>)], n: u32) -> Option<u64> {
    fields.iter().find_map(|(f, v)| match v {
        Wire::Varint(x) if *f == n => Some(*x),
        Wire::Fixed32(x) if *f == n => Some(u64::from(*x)),
        _ => None,
    })
}

/// A field of a message type, from the descriptor.
#[derive(Debug, Clone)]
struct FieldDef {
    number: u32,
    /// `.foxglove.Vector2` for message fields.
    type_name: String,
}

/// Message and enum definitions of a FileDescriptorSet, by full name (`foxglove.Grid`).
#[derive(Debug, Default)]
struct Descriptors {
    messages: HashMap<String, HashMap<String, FieldDef>>,
    enums: HashMap<String, HashMap<String, u64>>,
}

impl Descriptors {
    /// FileDescriptorSet { 1: FileDescriptorProto { 2: package, 4: DescriptorProto, 5: EnumDescriptorProto } }.
    fn parse(set: &[u8]) -> Descriptors {
        let mut d = Descriptors::default();
        for file in bytes_of(&wire_fields(set), 1) {
            let ff = wire_fields(file);
            let package = string_of(&ff, 2);
            for m in bytes_of(&ff, 4) {
                d.message(&package, m);
            }
            for e in bytes_of(&ff, 5) {
                d.enumeration(&package, e);
            }
        }
        d
    }

    /// DescriptorProto { 1: name, 2: FieldDescriptorProto { 1: name, 3: number, 6: type_name },
    /// 3: nested DescriptorProto, 4: EnumDescriptorProto }.
    fn message(&mut self, scope: &str, m: &[u8]) {
        let mf = wire_fields(m);
        let name = format!("{scope}.{}", string_of(&mf, 1));
        let mut fields = HashMap::new();
        for f in bytes_of(&mf, 2) {
            let ff = wire_fields(f);
            fields.insert(
                string_of(&ff, 1),
                FieldDef {
                    number: varint_of(&ff, 3).expect("field number") as u32,
                    type_name: string_of(&ff, 6),
                },
            );
        }
        for nested in bytes_of(&mf, 3) {
            self.message(&name, nested);
        }
        for e in bytes_of(&mf, 4) {
            self.enumeration(&name, e);
        }
        self.messages.insert(name, fields);
    }

    /// EnumDescriptorProto { 1: name, 2: EnumValueDescriptorProto { 1: name, 2: number } }.
    fn enumeration(&mut self, scope: &str, e: &[u8]) {
        let ef = wire_fields(e);
        let name = format!("{scope}.{}", string_of(&ef, 1));
        let values = bytes_of(&ef, 2)
            .into_iter()
            .map(|v| {
                let vf = wire_fields(v);
                (string_of(&vf, 1), varint_of(&vf, 2).unwrap_or(0))
            })
            .collect();
        self.enums.insert(name, values);
    }

    fn field(&self, message: &str, field: &str) -> &FieldDef {
        self.messages
            .get(message)
            .unwrap_or_else(|| panic!("schema has no message {message}: {:?}", self.messages.keys()))
            .get(field)
            .unwrap_or_else(|| panic!("{message} has no field {field}"))
    }
}

/// A decoded `foxglove.Grid`.
#[derive(Debug, Clone, PartialEq)]
struct GridMsg {
    stamp_ns: u64,
    frame_id: String,
    width: u32,
    height: u32,
    resolution_m: f64,
    origin_x_m: f64,
    origin_y_m: f64,
    cells: Vec<i8>,
}

fn f64_of(d: &Descriptors, msg: &str, fields: &[(u32, Wire<'_>)], name: &str) -> f64 {
    let n = d.field(msg, name).number;
    fields
        .iter()
        .find_map(|(f, v)| match v {
            Wire::Fixed64(x) if *f == n => Some(f64::from_bits(*x)),
            _ => None,
        })
        .unwrap_or(0.0)
}

fn sub<'a>(
    d: &Descriptors,
    msg: &str,
    fields: &[(u32, Wire<'a>)],
    name: &str,
) -> (String, Vec<(u32, Wire<'a>)>) {
    let def = d.field(msg, name);
    let b = bytes_of(fields, def.number).first().copied().unwrap_or(&[]);
    (def.type_name.trim_start_matches('.').to_string(), wire_fields(b))
}

/// Decodes a Grid message with the advertised descriptors (field numbers and types looked up by name).
fn decode_grid(d: &Descriptors, payload: &[u8]) -> GridMsg {
    let g = "foxglove.Grid";
    let f = wire_fields(payload);
    let num = |name: &str| varint_of(&f, d.field(g, name).number).unwrap_or(0);
    let (ts_type, ts) = sub(d, g, &f, "timestamp");
    let secs = varint_of(&ts, d.field(&ts_type, "seconds").number).unwrap_or(0);
    let nanos = varint_of(&ts, d.field(&ts_type, "nanos").number).unwrap_or(0);
    let (pose_type, pose) = sub(d, g, &f, "pose");
    let (pos_type, pos) = sub(d, &pose_type, &pose, "position");
    let (cell_type, cell) = sub(d, g, &f, "cell_size");
    let width = num("column_count") as u32;
    let row_stride = num("row_stride") as u32;
    let cell_stride = num("cell_stride") as u32;
    assert_eq!((row_stride, cell_stride), (width, 1), "one byte per cell");
    // One field, `occupancy`, INT8 (its enum value from the schema).
    let field_def = d.field(g, "fields");
    let packed = field_def.type_name.trim_start_matches('.').to_string();
    let fields = bytes_of(&f, field_def.number);
    assert_eq!(fields.len(), 1, "one packed field");
    let pf = wire_fields(fields[0]);
    assert_eq!(string_of(&pf, d.field(&packed, "name").number), "occupancy");
    let type_enum = d
        .field(&packed, "type")
        .type_name
        .trim_start_matches('.')
        .to_string();
    let int8 = d.enums.get(&type_enum).and_then(|e| e.get("INT8")).copied();
    assert_eq!(
        varint_of(&pf, d.field(&packed, "type").number),
        int8,
        "INT8 cells"
    );
    let data = bytes_of(&f, d.field(g, "data").number)
        .first()
        .copied()
        .unwrap_or(&[]);
    let height = if width == 0 {
        0
    } else {
        (data.len() / width as usize) as u32
    };
    GridMsg {
        stamp_ns: secs * 1_000_000_000 + nanos,
        frame_id: string_of(&f, d.field(g, "frame_id").number),
        width,
        height,
        resolution_m: f64_of(d, &cell_type, &cell, "x"),
        origin_x_m: f64_of(d, &pos_type, &pos, "x"),
        origin_y_m: f64_of(d, &pos_type, &pos, "y"),
        cells: data.iter().map(|&b| b as i8).collect(),
    }
}

// ------------------------------------------------------------------------------ the WebSocket client

const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// An advertised channel.
#[derive(Debug, Clone)]
struct Advertised {
    id: u64,
    encoding: String,
    schema_name: String,
    schema_encoding: String,
    schema: String,
}

struct FoxgloveClient {
    ws: WebSocket<TcpStream>,
    channels: HashMap<String, Advertised>,
    /// subscription id -> topic
    subscriptions: HashMap<u32, String>,
    /// The server closed the connection.
    closed: bool,
}

fn base64_decode(s: &str) -> Vec<u8> {
    radarmap::record::channels::base64_decode(s).expect("base64")
}

impl FoxgloveClient {
    fn connect_on(stream: TcpStream, port: u16) -> FoxgloveClient {
        let mut req = format!("ws://127.0.0.1:{port}/")
            .into_client_request()
            .expect("request");
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().expect("header"));
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .expect("timeout");
        let (ws, resp) = tungstenite::client(req, stream).expect("WebSocket handshake");
        let proto = resp
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .map(str::to_string);
        assert_eq!(proto.as_deref(), Some(SUBPROTOCOL), "the server's subprotocol");
        FoxgloveClient {
            ws,
            channels: HashMap::new(),
            subscriptions: HashMap::new(),
            closed: false,
        }
    }

    fn connect(port: u16) -> FoxgloveClient {
        let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect");
        Self::connect_on(stream, port)
    }

    /// Reads one message (None on a read timeout).
    fn read(&mut self) -> Option<Message> {
        match self.ws.read() {
            Ok(m) => Some(m),
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                None
            }
            // The demo ended and its server said goodbye.
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                self.closed = true;
                None
            }
            Err(e) => panic!("WebSocket read: {e}"),
        }
    }

    fn handle_text(&mut self, text: &str) {
        let v: serde_json::Value = serde_json::from_str(text).expect("JSON");
        if v["op"] == "advertise" {
            for c in v["channels"].as_array().expect("channels") {
                let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
                self.channels.insert(
                    s("topic"),
                    Advertised {
                        id: c["id"].as_u64().expect("id"),
                        encoding: s("encoding"),
                        schema_name: s("schemaName"),
                        schema_encoding: s("schemaEncoding"),
                        schema: s("schema"),
                    },
                );
            }
        }
    }

    /// Reads until every topic is advertised.
    fn wait_advertised(&mut self, topics: &[&str]) {
        let t0 = Instant::now();
        while !topics.iter().all(|t| self.channels.contains_key(*t)) {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "not advertised: {topics:?}; got {:?}",
                self.channels.keys()
            );
            if let Some(Message::Text(t)) = self.read() {
                self.handle_text(&t);
            }
        }
    }

    fn subscribe(&mut self, topics: &[&str]) {
        let subs: Vec<serde_json::Value> = topics
            .iter()
            .map(|t| {
                let id = self.subscriptions.len() as u32 + 1;
                self.subscriptions.insert(id, t.to_string());
                serde_json::json!({"id": id, "channelId": self.channels[*t].id})
            })
            .collect();
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        self.ws
            .send(Message::Text(msg.to_string().into()))
            .expect("subscribe");
    }

    /// One message data frame: (topic, log time, payload).
    fn next_data(&mut self) -> Option<(String, u64, Vec<u8>)> {
        match self.read()? {
            Message::Text(t) => {
                self.handle_text(&t);
                None
            }
            Message::Binary(b) => {
                // opcode 1 = message data: u32 subscription id, u64 log time, payload.
                if b.first() != Some(&1) || b.len() < 13 {
                    return None;
                }
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                let topic = self.subscriptions.get(&sub).cloned()?;
                Some((topic, t, b[13..].to_vec()))
            }
            _ => None,
        }
    }
}

/// A map line of `radarmap listen` (`map seq 12 126x165 cells at 0.050 m, origin (-0.10, -4.55) in map,
/// stamp_ns 1037062009202, cells_fnv1a 7520558937844a66, ...`): (stamp_ns, width, height, origin x, origin
/// y, cells hash).
fn listen_line(l: &str) -> Option<(u64, u32, u32, f64, f64, u64)> {
    let rest = l.strip_prefix("map seq ")?;
    let w: Vec<&str> = rest.split_whitespace().collect();
    let (width, height) = w.get(1)?.split_once('x')?;
    let stamp = rest.split("stamp_ns ").nth(1)?.split(',').next()?.parse().ok()?;
    let origin = rest.split("origin (").nth(1)?.split(')').next()?;
    let (ox, oy) = origin.split_once(", ")?;
    let hash = rest.split("cells_fnv1a ").nth(1)?.split(',').next()?;
    Some((
        stamp,
        width.parse().ok()?,
        height.parse().ok()?,
        ox.parse().ok()?,
        oy.parse().ok()?,
        u64::from_str_radix(hash, 16).ok()?,
    ))
}

const LIVE_TOPICS: [&str; 8] = [
    "/map",
    "/pose",
    "/pose/state",
    "/tf",
    "/radar/points",
    "/radar/ego_velocity",
    "/diagnostics",
    "/log",
];

/// The live channels carry the log's topics and schemas.
fn check_schemas_are_the_logs(c: &FoxgloveClient) {
    for topic in LIVE_TOPICS {
        let ch = Ch::from_topic(topic).expect("a log topic");
        let def = ch.schema();
        let adv = &c.channels[topic];
        assert_eq!(adv.schema_name, def.name, "{topic}");
        assert_eq!(adv.encoding, def.message_encoding, "{topic}");
        assert_eq!(adv.schema_encoding, def.encoding, "{topic}");
        let data = if def.encoding == "protobuf" {
            base64_decode(&adv.schema)
        } else {
            adv.schema.clone().into_bytes()
        };
        assert_eq!(data, def.data, "{topic}: the schema differs from the log's");
    }
    for log_only in [
        "/radar/raw",
        "/imu/raw",
        "/radar/cli",
        "/control",
        "/radarmap/config",
    ] {
        assert!(!c.channels.contains_key(log_only), "{log_only} is log-only");
    }
}

/// On a fresh machine state (no config file, no iceoryx2 file, another HOME and working directory),
/// `radarmap demo` publishes and `radarmap listen --once` (no options) gets the live map within its 2 s
/// timeout.
#[test]
fn demo_and_listen_agree_with_no_config_file() {
    let _turn = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let work = tempfile::tempdir().expect("tempdir");
    let mut demo = Demo::start(work.path(), &["--max-s", "12", "--no-log"]);
    // Wait for the first map: the demo logs its first published map through its STATUS lines; simpler,
    // retry listen until the sim has produced one (each try is bounded by listen's own 2 s timeout).
    let t0 = Instant::now();
    let out = work.path().join("listen.pgm");
    let mut tries = Vec::new();
    let got = loop {
        let listen = Command::new(bin())
            .args(["listen", "--once", "--timeout-s", "2", "--out"])
            .arg(&out)
            .current_dir(work.path())
            .env("HOME", work.path())
            .output()
            .expect("run radarmap listen");
        let stdout = String::from_utf8_lossy(&listen.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&listen.stderr).into_owned();
        // The first maps hold only the robot's footprint (a detection is mapped from its second frame on,
        // `mapping.confirm`): wait for one with walls in it.
        let grown = stdout
            .lines()
            .find_map(listen_line)
            .is_some_and(|(_, w, h, ..)| w > 10 && h > 10);
        if listen.status.success() && grown {
            break (stdout, stderr);
        }
        tries.push(format!("{stdout}{stderr}"));
        if t0.elapsed() > Duration::from_secs(40) || demo.child.try_wait().expect("wait").is_some() {
            panic!("listen got no map: {tries:?}\ndemo:\n{}", demo.log());
        }
    };
    let (stdout, stderr) = got;
    assert!(
        stderr.contains("iceoryx2 root /tmp/iceoryx2/, prefix iox2_"),
        "listen uses iceoryx2's defaults: {stderr}"
    );
    let (_, w, h, ..) = stdout.lines().find_map(listen_line).expect("a map line");
    assert!(w > 10 && h > 10, "{stdout}");
    assert!(std::fs::metadata(&out).expect("listen wrote the map").len() > 100);
    // Once a map has been published, a new listen gets it at once (history), well inside its 2 s.
    let listen = Command::new(bin())
        .args(["listen", "--once", "--timeout-s", "2"])
        .current_dir(work.path())
        .output()
        .expect("run radarmap listen");
    assert!(
        listen.status.success(),
        "{}",
        String::from_utf8_lossy(&listen.stderr)
    );
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(demo.child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let (status, log) = demo.wait();
    assert!(status.success(), "{log}");
    assert!(!log.contains("shared-memory outputs off"), "{log}");
}

/// A Foxglove client decodes the live `/map` with the advertised schema, and gets the maps that `radarmap
/// listen` gets.
#[test]
fn foxglove_client_gets_the_map_that_listen_gets() {
    let _turn = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let work = tempfile::tempdir().expect("tempdir");
    let root = work.path().join("iox2");
    let share = unique_share_args("m", &root);
    let mut args: Vec<&str> = vec![
        "--live",
        "--live-port",
        "0",
        "--max-s",
        "20",
        "--no-log",
        "--linger-s",
        "0",
    ];
    args.extend(share.iter().map(String::as_str));
    let mut demo = Demo::start(work.path(), &args);
    let port = demo.live_port();
    let mut client = FoxgloveClient::connect(port);
    client.wait_advertised(&LIVE_TOPICS);
    check_schemas_are_the_logs(&client);
    let grid = &client.channels["/map"];
    assert_eq!(
        (grid.schema_name.as_str(), grid.schema_encoding.as_str()),
        ("foxglove.Grid", "protobuf")
    );
    let descriptors = Descriptors::parse(&base64_decode(&grid.schema));
    client.subscribe(&["/map", "/pose", "/diagnostics"]);

    // listen, the whole time, printing every map it gets.
    let mut listen = Command::new(bin())
        .args(["listen", "--timeout-s", "30"])
        .args(&share)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn radarmap listen");
    let listen_out = listen.stdout.take().expect("stdout");
    let reader = std::thread::spawn(move || {
        BufReader::new(listen_out)
            .lines()
            .map_while(Result::ok)
            .filter_map(|l| listen_line(&l))
            .collect::<Vec<_>>()
    });

    let mut grids: Vec<(u64, GridMsg)> = Vec::new();
    let mut poses = 0;
    let mut diagnostics = 0;
    let t0 = Instant::now();
    while !client.closed && t0.elapsed() < Duration::from_secs(10) {
        if let Some((topic, log_time, payload)) = client.next_data() {
            match topic.as_str() {
                "/map" => grids.push((log_time, decode_grid(&descriptors, &payload))),
                "/pose" => poses += 1,
                "/diagnostics" => {
                    let v: serde_json::Value = serde_json::from_slice(&payload).expect("diagnostics JSON");
                    assert!(v["drops"].is_array(), "{v}");
                    diagnostics += 1;
                }
                _ => {}
            }
        }
    }
    let _ = listen.kill();
    let _ = listen.wait();
    let from_listen = reader.join().expect("listen reader");
    drop(client);
    let (status, log) = demo.wait();
    assert!(status.success(), "{log}");

    assert!(grids.len() >= 5, "{} maps in 10 s", grids.len());
    assert!(poses > 100, "{poses} poses");
    assert!(diagnostics >= 1, "no diagnostics");
    // At most 2 maps a second (the first one may be the newest map again, sent on subscription).
    let span_s = (grids.last().unwrap().1.stamp_ns - grids[1].1.stamp_ns) as f64 / 1e9;
    assert!(
        (grids.len() - 2) as f64 <= span_s * 2.0 + 1.0,
        "{} maps in {span_s:.1} s",
        grids.len()
    );
    let by_stamp: HashMap<u64, &(u64, u32, u32, f64, f64, u64)> =
        from_listen.iter().map(|m| (m.0, m)).collect();
    let mut matched = 0;
    for (log_time, g) in &grids {
        assert_eq!(
            *log_time, g.stamp_ns,
            "log time is the map's stamp, as in the MCAP log"
        );
        assert_eq!(g.frame_id, "map");
        assert_eq!(g.cells.len(), (g.width * g.height) as usize);
        assert!((g.resolution_m - 0.05).abs() < 1e-9);
        if let Some(&&(_, w, h, ox, oy, hash)) = by_stamp.get(&g.stamp_ns) {
            assert_eq!((g.width, g.height), (w, h), "map at {}", g.stamp_ns);
            assert!((g.origin_x_m - ox).abs() < 0.006 && (g.origin_y_m - oy).abs() < 0.006);
            assert_eq!(
                cells_fnv1a(&g.cells),
                hash,
                "the cells of the map at {} differ",
                g.stamp_ns
            );
            matched += 1;
        }
    }
    eprintln!(
        "{} live maps, {} listen maps, {matched} at the same stamp",
        grids.len(),
        from_listen.len()
    );
    assert!(matched >= 3, "only {matched} maps at the same stamp");
}

/// A client with a 4 KiB receive buffer that subscribes to everything and never reads (its queue on the
/// server overflows: the server logs it) does not slow the pipeline or change the map.
#[test]
fn a_client_that_never_reads_changes_neither_rate_nor_map() {
    use nix::sys::socket::{
        AddressFamily, SockFlag, SockType, SockaddrIn, connect, setsockopt, socket, sockopt,
    };
    let _turn = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let work = tempfile::tempdir().expect("tempdir");
    let root = work.path().join("iox2");
    let share = unique_share_args("s", &root);
    // The server's kernel send buffer towards the stuck client grows to about 4 MB, which the live channels
    // (about 140 KB/s on this world) fill in about 28 s: run long enough for the client to be stuck for a
    // while.
    let mut args: Vec<&str> = vec!["--live", "--live-port", "0", "--max-s", "40", "--linger-s", "0"];
    args.extend(share.iter().map(String::as_str));
    let mut demo = Demo::start(work.path(), &args);
    let port = demo.live_port();

    // The stuck client.
    let fd = socket(AddressFamily::Inet, SockType::Stream, SockFlag::empty(), None).expect("socket");
    setsockopt(&fd, sockopt::RcvBuf, &4096).expect("SO_RCVBUF");
    connect(
        std::os::fd::AsRawFd::as_raw_fd(&fd),
        &SockaddrIn::new(127, 0, 0, 1, port),
    )
    .expect("connect");
    let mut stuck = FoxgloveClient::connect_on(TcpStream::from(fd), port);
    stuck.wait_advertised(&LIVE_TOPICS);
    stuck.subscribe(&LIVE_TOPICS);

    let mut client = FoxgloveClient::connect(port);
    client.wait_advertised(&LIVE_TOPICS);
    client.subscribe(&LIVE_TOPICS);
    let mut maps = Vec::new();
    let mut last_diag: Option<serde_json::Value> = None;
    let mut radar_hz = Vec::new();
    let mut points = 0;
    let t0 = Instant::now();
    while !client.closed
        && demo.child.try_wait().expect("wait").is_none()
        && t0.elapsed() < Duration::from_secs(60)
    {
        if let Some((topic, _, payload)) = client.next_data() {
            match topic.as_str() {
                "/map" => maps.push(Instant::now()),
                "/radar/points" => points += 1,
                "/diagnostics" => {
                    let v: serde_json::Value = serde_json::from_slice(&payload).expect("JSON");
                    if v["radar_state"] == "streaming" {
                        radar_hz.push(v["radar_hz"].as_f64().unwrap_or(0.0));
                    }
                    last_diag = Some(v);
                }
                _ => {}
            }
        }
    }
    drop(stuck);
    let (status, log) = demo.wait();
    assert!(status.success(), "{log}");
    // The stuck client's queue overflowed (the foxglove server says so, throttled): it really was stuck.
    assert!(
        log.contains("outbox for client"),
        "the stuck client never fell behind:\n{log}"
    );

    // The reading client got maps all along, at the live rate.
    assert!(maps.len() >= 10, "{} maps", maps.len());
    let longest_gap = maps.windows(2).map(|w| w[1] - w[0]).max().unwrap_or_default();
    eprintln!(
        "{} maps, {points} point clouds, longest map gap {longest_gap:?}, radar Hz {radar_hz:?}",
        maps.len()
    );
    assert!(
        longest_gap < Duration::from_secs(3),
        "maps stalled for {longest_gap:?}"
    );
    // The pipeline dropped no input and kept the sensor's frame rate (the demo's .cfg: 15 frames/s).
    let diag = last_diag.expect("diagnostics");
    let drops: HashMap<String, u64> = serde_json::from_value::<Vec<(String, u64)>>(diag["drops"].clone())
        .expect("drops")
        .into_iter()
        .collect();
    assert_eq!(drops.get("input"), Some(&0), "{diag}");
    // The live view's own queue never filled: the server takes every message without waiting for clients.
    assert_eq!(drops.get("live"), Some(&0), "{diag}");
    assert!(!radar_hz.is_empty(), "{diag}");
    for hz in &radar_hz {
        assert!(
            (hz - 15.0).abs() < 1.5,
            "radar rate {hz} Hz with a stuck client: {radar_hz:?}"
        );
    }
    // The map: the run's log replays to the live map bit for bit (every input was stepped, in order).
    let replayed = work.path().join("replayed.pgm");
    let out = Command::new(bin())
        .arg("replay")
        .arg(work.path().join("out/log"))
        .arg("--out")
        .arg(&replayed)
        .output()
        .expect("radarmap replay");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(
        std::fs::read(&replayed).expect("replayed map"),
        std::fs::read(work.path().join("out/map_default.pgm")).expect("live map"),
        "the live map and the replayed one differ"
    );
}
