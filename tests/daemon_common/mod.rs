//! Helpers shared by the tests that run the `radarmap` binary as a child process.
#![allow(dead_code)] // each test binary uses a part

use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use radarmap::config::Config;
use radarmap::demo::DEMO_RADAR_CFG;

/// Writes the config file `radarmap run` reads into `dir`: `cfg` with the shipped radar `.cfg` beside it.
pub fn write_config(cfg: &Config, dir: &Path) -> PathBuf {
    let radar_cfg = dir.join("radar.cfg");
    std::fs::write(&radar_cfg, DEMO_RADAR_CFG).expect("write radar.cfg");
    let mut cfg = cfg.clone();
    cfg.radar.cfg_file = radar_cfg;
    let path = dir.join("radarmap.toml");
    std::fs::write(&path, cfg.to_toml().expect("toml")).expect("write config");
    path
}

/// Sends `signal` to `child` and waits for it to exit, failing the test after `timeout`. Returns the exit
/// status and how long the child took to stop.
pub fn signal_and_wait(
    child: &mut Child,
    signal: nix::sys::signal::Signal,
    timeout: Duration,
) -> (ExitStatus, Duration) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), signal).expect("signal");
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return (s, t0.elapsed());
        }
        assert!(t0.elapsed() < timeout, "no exit within {timeout:?} of {signal}");
        std::thread::sleep(Duration::from_millis(20));
    }
}
