//! Shared memory between real processes: a late `radarmap listen` gets the current map at once, and a
//! subscriber that lives through a SIGKILL of the publisher receives the restarted publisher's maps.
//!
//! The publisher child is this test binary re-executed in "child mode" (`RADARMAP_SHARE_CHILD=1`, or
//! `RADARMAP_SHARE_DAEMON=1` for the daemon on the simulated world), so both sides are separate processes
//! talking through `/dev/shm`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use radarmap::clock::monotonic_ns;
use radarmap::share::{self, MapHeader, ShareConfig};

fn unique_cfg(tag: &str) -> (tempfile::TempDir, ShareConfig) {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = ShareConfig {
        iceoryx2_config: None,
        root_path: Some(dir.path().to_path_buf()),
        prefix: Some(format!("rmt{}{}_", tag, std::process::id())),
    };
    (dir, cfg)
}

fn pattern(generation: u8, seq: u64, width: u32, height: u32) -> Vec<i8> {
    (0..width * height)
        .map(|i| match (i as u64 + seq + generation as u64) % 3 {
            0 => -1,
            1 => 0,
            _ => 100,
        })
        .collect()
}

fn header(seq_hint: u64, width: u32, height: u32) -> MapHeader {
    MapHeader {
        seq: seq_hint,
        stamp_ns: monotonic_ns(),
        width,
        height,
        resolution_m: 0.05,
        origin_x_m: -1.0,
        origin_y_m: -2.0,
        origin_yaw_rad: 0.0,
        frame_id: share::frame_id("map"),
    }
}

/// Child mode: publish maps of generation `RADARMAP_SHARE_GEN` until killed.
#[test]
fn child_publisher() {
    if std::env::var_os("RADARMAP_SHARE_CHILD").is_none() {
        return;
    }
    let generation: u8 = std::env::var("RADARMAP_SHARE_GEN")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let cfg = ShareConfig {
        iceoryx2_config: None,
        root_path: std::env::var_os("RADARMAP_SHARE_ROOT").map(PathBuf::from),
        prefix: std::env::var("RADARMAP_SHARE_PREFIX").ok(),
    };
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let mut seq = 0;
    loop {
        seq += 1;
        let mut h = header(0, 40, 30);
        // The generation travels in the origin so the subscriber can tell who sent it.
        h.origin_yaw_rad = generation as f32;
        publisher
            .publish_map(h, &pattern(generation, seq, 40, 30))
            .expect("publish");
        for _ in 0..4 {
            publisher.update_connections();
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

fn spawn_child(cfg: &ShareConfig, generation: u8) -> Child {
    Command::new(std::env::current_exe().expect("current exe"))
        .args(["--exact", "child_publisher", "--nocapture", "--test-threads=1"])
        .env("RADARMAP_SHARE_CHILD", "1")
        .env("RADARMAP_SHARE_GEN", generation.to_string())
        .env(
            "RADARMAP_SHARE_ROOT",
            cfg.root_path.as_deref().unwrap_or(Path::new("/")),
        )
        .env("RADARMAP_SHARE_PREFIX", cfg.prefix.as_deref().unwrap_or("iox2_"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn child publisher")
}

fn receive_generation(
    sub: &share::Subscriber,
    generation: u8,
    within: Duration,
) -> Option<share::ReceivedMap> {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        if let Some(m) = sub.latest_map().expect("receive")
            && m.header.origin_yaw_rad == generation as f32
        {
            return Some(m);
        }
        let _ = sub.wait_map_event(Duration::from_millis(20));
    }
    None
}

/// `radarmap listen --config radarmap.toml` meets a publisher whose `[share]` section overrides the root path
/// and the prefix (the daemon's side reads the same section: `ShareSection::share_config`); without the
/// file, on the built-in defaults, it does not find that publisher.
#[test]
fn listen_with_the_daemons_config_meets_its_overrides() {
    let (dir, cfg) = unique_cfg("cfg");
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let (w, h) = (20, 10);
    let cells = pattern(5, 1, w, h);
    let seq = publisher.publish_map(header(0, w, h), &cells).expect("publish");
    let conf_dir = tempfile::tempdir().expect("tempdir");
    std::fs::copy(
        radarmap_tests::config_dir().join("radar.cfg"),
        conf_dir.path().join("radar.cfg"),
    )
    .expect("copy radar.cfg");
    let conf = conf_dir.path().join("radarmap.toml");
    std::fs::write(
        &conf,
        format!(
            "[share]\nroot_path = \"{}\"\nprefix = \"{}\"\n",
            dir.path().display(),
            cfg.prefix.as_deref().expect("prefix")
        ),
    )
    .expect("write config");
    let loaded = radarmap::config::load(&conf, None).expect("config loads");
    assert_eq!(
        loaded.config.share.share_config(),
        cfg,
        "the daemon's side of the section"
    );
    let listen = |with_config: bool| {
        let mut c = Command::new(radarmap_tests::radarmap_bin());
        c.args(["listen", "--once", "--timeout-s", "3"]);
        if with_config {
            c.arg("--config").arg(&conf);
        }
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn listen")
    };
    let child = listen(true);
    let t0 = Instant::now();
    let mut child = child;
    let status = loop {
        publisher.update_connections();
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "listen did not finish");
        std::thread::sleep(Duration::from_millis(10));
    };
    let out = child.wait_with_output().expect("output");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains(&format!("map seq {seq} {w}x{h} cells")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("cells_fnv1a {:016x}", share::cells_fnv1a(&cells))),
        "{stdout}"
    );
    assert!(
        stderr.contains(&format!("prefix {}", cfg.prefix.as_deref().expect("prefix"))),
        "{stderr}"
    );
    // The same listen on the defaults is elsewhere: it times out (our publisher is not on the defaults).
    let mut child = listen(false);
    let t0 = Instant::now();
    let status = loop {
        publisher.update_connections();
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "listen did not finish");
        std::thread::sleep(Duration::from_millis(10));
    };
    let out = child.wait_with_output().expect("output");
    let stdout = String::from_utf8_lossy(&out.stdout);
    // Another demo on this machine may be publishing on the defaults; it is not ours if it is not our map.
    assert!(
        !status.success() || !stdout.contains(&format!("cells_fnv1a {:016x}", share::cells_fnv1a(&cells))),
        "listen on the defaults found the overridden publisher: {stdout}"
    );
}

/// The map event wakes listeners for every map, also past sequence number 255 (the event service's largest
/// event id: the id is the sequence number modulo 256).
#[test]
fn map_events_keep_coming_after_256_maps() {
    let (_dir, cfg) = unique_cfg("ev");
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let sub = share::Subscriber::new("event-subscriber", &cfg).expect("subscriber");
    let cells = pattern(3, 0, 8, 4);
    for _ in 0..300 {
        publisher.publish_map(header(0, 8, 4), &cells).expect("publish");
    }
    assert_eq!(publisher.stats().errors, 0, "a notify failed");
    while sub.wait_map_event(Duration::from_millis(1)).expect("wait") {}
    let seq = publisher.publish_map(header(0, 8, 4), &cells).expect("publish");
    assert_eq!(seq, 301);
    assert!(
        sub.wait_map_event(Duration::from_secs(5)).expect("wait"),
        "no event for map 301"
    );
    assert_eq!(
        sub.latest_map().expect("receive").map(|m| m.header.seq),
        Some(301)
    );
}

#[test]
fn late_listen_process_gets_the_current_map_at_once() {
    let (_dir, cfg) = unique_cfg("late");
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let (w, h) = (64, 48);
    let mut last = (0, Vec::new());
    for i in 1..=3 {
        let cells = pattern(7, i, w, h);
        let seq = publisher.publish_map(header(0, w, h), &cells).expect("publish");
        last = (seq, cells);
    }
    // The publisher now idles, as the daemon does between map updates; only update_connections runs.
    let out_dir = tempfile::tempdir().expect("tempdir");
    let out = out_dir.path().join("live.pgm");
    let child = Command::new(radarmap_tests::radarmap_bin())
        .arg("listen")
        .arg("--once")
        .arg("--out")
        .arg(&out)
        .args(["--timeout-s", "10"])
        .arg("--iceoryx2-root")
        .arg(cfg.root_path.as_ref().expect("root"))
        .args(["--iceoryx2-prefix", cfg.prefix.as_deref().expect("prefix")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn radarmap listen");
    check_client_saved_map(
        child,
        &mut publisher,
        Duration::from_secs(20),
        "radarmap listen",
        (&last, w, h),
        &out,
    );
}

/// Keeps the (idle) publisher's connections updated until the client `child` exits (killing it after
/// `timeout`), then checks that it succeeded, reported the latest map `last` (seq, cells) of `w` x `h`, and
/// saved exactly that map at `out` as `radarmap replay` writes maps.
fn check_client_saved_map(
    mut child: Child,
    publisher: &mut share::Publisher,
    timeout: Duration,
    what: &str,
    (last, w, h): (&(u64, Vec<i8>), u32, u32),
    out: &Path,
) {
    let t0 = Instant::now();
    let status = loop {
        publisher.update_connections();
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if t0.elapsed() > timeout {
            let _ = child.kill();
            panic!("{what} did not finish");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let output = child.wait_with_output().expect("output");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        status.success(),
        "{what} failed: {stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains(&format!("map seq {} {w}x{h} cells", last.0)),
        "{what} did not report the latest map (seq {}): {stdout}",
        last.0
    );
    let expected_dir = tempfile::tempdir().expect("tempdir");
    let expected = expected_dir.path().join("expected.pgm");
    let received = share::ReceivedMap {
        header: header(last.0, w, h),
        cells: last.1.clone(),
    };
    radarmap::record::write_map_files(&share::to_occupancy_array(&received), &expected)
        .expect("write expected");
    assert_eq!(
        std::fs::read(out).expect("the client wrote its PGM"),
        std::fs::read(&expected).expect("expected")
    );
}

#[test]
fn subscriber_survives_publisher_sigkill_and_receives_the_restarted_one() {
    let (_dir, cfg) = unique_cfg("kill");
    let mut first = spawn_child(&cfg, 1);
    // Give the child time to create the services before we open them (either order works; this is the
    // order of a daemon that is up before its clients).
    std::thread::sleep(Duration::from_millis(300));
    let sub = share::Subscriber::new("test-subscriber", &cfg).expect("subscriber");
    let m1 = receive_generation(&sub, 1, Duration::from_secs(10));
    assert!(m1.is_some(), "no map from the first publisher");

    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(first.id() as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill");
    let _ = first.wait();

    let mut second = spawn_child(&cfg, 2);
    let m2 = receive_generation(&sub, 2, Duration::from_secs(15));
    let _ = second.kill();
    let _ = second.wait();
    let m2 = m2
        .expect("the subscriber that lived through the crash received nothing from the restarted publisher");
    assert_eq!(m2.cells, pattern(2, m2.header.seq, 40, 30), "payload corrupted");
}

fn env_cfg() -> ShareConfig {
    ShareConfig {
        iceoryx2_config: None,
        root_path: std::env::var_os("RADARMAP_SHARE_ROOT").map(PathBuf::from),
        prefix: std::env::var("RADARMAP_SHARE_PREFIX").ok(),
    }
}

/// Child mode: the daemon against the simulated thesis hallway on pseudo-terminals, publishing over
/// iceoryx2 with the config from the environment, until SIGTERM (or 60 s). `RADARMAP_SHARE_DUMP_DIR` (set by
/// the parent) makes its share thread write every map it publishes.
#[test]
fn child_daemon() {
    let Some(out) = std::env::var_os("RADARMAP_SHARE_DAEMON").map(PathBuf::from) else {
        return;
    };
    let mut opts = radarmap::demo::DemoOptions::new("thesis_hallway", &out);
    opts.share = Some(env_cfg());
    opts.record = false;
    opts.max_duration = Duration::from_secs(60);
    radarmap::demo::run(&opts).expect("the daemon on the simulated world");
}

fn dumped_seqs(dir: &Path) -> Vec<u64> {
    let mut seqs: Vec<u64> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    name.strip_prefix("map-")?.strip_suffix(".pgm")?.parse().ok()
                })
                .collect()
        })
        .unwrap_or_default();
    seqs.sort_unstable();
    seqs
}

/// Issue 10: the daemon on the simulated world publishes; `radarmap listen --once` started 2 s later gets the
/// current map and its PGM equals the map the daemon published with that sequence number (the daemon's share
/// thread dumps each one, see `share::DUMP_DIR_ENV`). That a late subscriber gets the map without waiting
/// for the next one (history) is `late_listen_process_gets_the_current_map_at_once` above, with an idle
/// publisher.
#[test]
fn listen_started_late_gets_the_daemons_current_map() {
    let (_dir, cfg) = unique_cfg("dmn");
    let work = tempfile::tempdir().expect("tempdir");
    let dump = work.path().join("dump");
    let daemon_log = work.path().join("daemon.log");
    let log_file = std::fs::File::create(&daemon_log).expect("daemon log");
    let mut daemon = Command::new(std::env::current_exe().expect("current exe"))
        .args(["--exact", "child_daemon", "--nocapture", "--test-threads=1"])
        .env("RADARMAP_SHARE_DAEMON", work.path().join("out"))
        .env(share::DUMP_DIR_ENV, &dump)
        .env(
            "RADARMAP_SHARE_ROOT",
            cfg.root_path.as_deref().unwrap_or(Path::new("/")),
        )
        .env("RADARMAP_SHARE_PREFIX", cfg.prefix.as_deref().unwrap_or("iox2_"))
        .stdout(log_file.try_clone().expect("log"))
        .stderr(log_file)
        .spawn()
        .expect("spawn the daemon");
    let log = || std::fs::read_to_string(&daemon_log).unwrap_or_default();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    // On a loaded machine the sim and the daemon may take longer than 2 s to come up: wait for a first map.
    while dumped_seqs(&dump).is_empty() {
        if t0.elapsed() > Duration::from_secs(40) || daemon.try_wait().expect("wait").is_some() {
            let _ = daemon.kill();
            let _ = daemon.wait();
            panic!("the daemon published no map: {}", log());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let published_before = dumped_seqs(&dump).last().copied().expect("a map");

    let out = work.path().join("live.pgm");
    let listen = Command::new(radarmap_tests::radarmap_bin())
        .arg("listen")
        .arg("--once")
        .arg("--out")
        .arg(&out)
        .args(["--timeout-s", "10"])
        .arg("--iceoryx2-root")
        .arg(cfg.root_path.as_ref().expect("root"))
        .args(["--iceoryx2-prefix", cfg.prefix.as_deref().expect("prefix")])
        .output()
        .expect("run radarmap listen");
    let stdout = String::from_utf8_lossy(&listen.stdout).into_owned();

    // Stop the daemon cleanly (SIGTERM), so that its iceoryx2 resources go away with it.
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(daemon.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .expect("SIGTERM");
    let t1 = Instant::now();
    let status = loop {
        if let Some(s) = daemon.try_wait().expect("wait") {
            break s;
        }
        if t1.elapsed() > Duration::from_secs(30) {
            let _ = daemon.kill();
            let _ = daemon.wait();
            panic!("the daemon did not stop on SIGTERM: {}", log());
        }
        std::thread::sleep(Duration::from_millis(50));
    };

    assert!(
        listen.status.success(),
        "listen failed: {stdout}\n{}",
        String::from_utf8_lossy(&listen.stderr)
    );
    assert!(status.success(), "the daemon failed: {}", log());
    let seq: u64 = stdout
        .lines()
        .find_map(|l| {
            l.strip_prefix("map seq ")?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("listen printed no map: {stdout}"));
    assert!(
        seq >= published_before,
        "listen got map {seq}, older than map {published_before} the daemon had already published"
    );
    let daemons = std::fs::read(share::dump_path(&dump, seq)).unwrap_or_else(|e| {
        panic!(
            "the daemon wrote no map {seq}: {e}; it wrote {:?}",
            dumped_seqs(&dump)
        )
    });
    let received = std::fs::read(&out).expect("listen wrote its PGM");
    assert!(daemons.len() > 100, "an empty map");
    assert_eq!(received, daemons, "listen's map {seq} differs from the daemon's");
}

/// The Python client `examples/listen_map.py` (iceoryx2's Python bindings, `pip install iceoryx2==0.10.0`)
/// opens the services with radarmap's QoS and types, gets the current map of an idle publisher at once and
/// writes the PGM `radarmap listen` writes. Skips with "SKIPPED:" when python3 or its iceoryx2 package is
/// missing, unless `RADARMAP_REQUIRE_INTEROP=1` (as `.ci/run` sets).
#[test]
fn python_example_client_gets_the_published_map() {
    let require = std::env::var("RADARMAP_REQUIRE_INTEROP").is_ok_and(|v| v == "1");
    let python = std::env::var("RADARMAP_PYTHON").unwrap_or_else(|_| "python3".into());
    let probe = Command::new(&python)
        .args(["-c", "import iceoryx2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    if !matches!(probe, Ok(s) if s.success()) {
        let msg = format!("SKIPPED: {python} cannot import iceoryx2 (pip install iceoryx2==0.10.0)");
        assert!(!require, "RADARMAP_REQUIRE_INTEROP=1 but {msg}");
        println!("{msg}");
        return;
    }
    let example = radarmap_tests::workspace_root().join("examples/listen_map.py");
    let (_dir, cfg) = unique_cfg("py");
    let mut publisher = share::Publisher::new(&cfg).expect("publisher");
    let (w, h) = (57, 33);
    let mut last = (0, Vec::new());
    for i in 1..=3 {
        let cells = pattern(5, i, w, h);
        let seq = publisher.publish_map(header(0, w, h), &cells).expect("publish");
        last = (seq, cells);
    }
    let out_dir = tempfile::tempdir().expect("tempdir");
    let out = out_dir.path().join("py.pgm");
    let child = Command::new(&python)
        .arg(&example)
        .arg("--once")
        .arg("--out")
        .arg(&out)
        .args(["--timeout-s", "20"])
        .arg("--root")
        .arg(cfg.root_path.as_ref().expect("root"))
        .args(["--prefix", cfg.prefix.as_deref().expect("prefix")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the Python example");
    check_client_saved_map(
        child,
        &mut publisher,
        Duration::from_secs(40),
        "the Python example",
        (&last, w, h),
        &out,
    );
}
