//! The end-to-end tests of radarmap: the `radarmap` binary and the crates together, against the recorded
//! frames in `fixtures/` (which every clone has) and, where it is present, the real boards' captures in
//! `../shared` (which skip, saying so, where it is absent).
//!
//! This library holds what every test binary here shares:
//!
//! * [`radarmap_bin`]: the path of an up-to-date `radarmap` executable. A test of another package cannot
//!   use `CARGO_BIN_EXE_radarmap`, so the first call builds it with the `cargo` that runs the tests (the same
//!   profile and target directory) and every later call reuses it;
//! * [`workspace_root`], [`fixtures_dir`], [`config_dir`]: the repository's folders;
//! * [`shared_dir`]: `../shared/<sub>` beside the repository, or `None` with a `SKIPPED` line;
//! * [`sha256_hex`]: the digest the fixtures' golden files hold (the same as `sha256sum`);
//! * [`saved_calibration`]: an angle calibration as a run before would have saved it.
//!
//! ```no_run
//! let out = std::process::Command::new(radarmap_tests::radarmap_bin())
//!     .arg("--version")
//!     .output()
//!     .unwrap();
//! assert!(out.status.success());
//! ```

use std::path::{Path, PathBuf};
use std::process::Command;

use std::sync::OnceLock;

use sha2::{Digest, Sha256};

/// The repository's root (the workspace).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// `fixtures/`: the frames, logs and traces the project recorded itself, with their golden outputs.
pub fn fixtures_dir() -> PathBuf {
    workspace_root().join("fixtures")
}

/// `config/`: the shipped config, radar `.cfg` files, worlds and systemd unit.
pub fn config_dir() -> PathBuf {
    workspace_root().join("config")
}

/// `../shared/<sub>` beside the repository, where the real boards' captures are; `None`, after printing
/// `SKIPPED: <why>`, where it is absent (a plain clone of the repository).
pub fn shared_dir(sub: &str) -> Option<PathBuf> {
    let p = workspace_root().join("../shared").join(sub);
    if p.is_dir() {
        Some(p)
    } else {
        println!(
            "SKIPPED: {} not found (the real captures live beside the repository, not in it)",
            p.display()
        );
        None
    }
}

/// The SHA-256 of `bytes` as lowercase hex, as `sha256sum` prints it.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// The `radarmap` executable, built once per test binary by the `cargo` that runs the tests.
///
/// # Panics
/// When the build fails: the tests cannot run without the binary, and the panic says why.
pub fn radarmap_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(build_radarmap).as_path()
}

fn build_radarmap() -> PathBuf {
    // A test executable lives in <target>/<profile>/deps/, a bin of this package in <target>/<profile>/;
    // the radarmap binary goes to <target>/<profile>/.
    let exe = std::env::current_exe().expect("the test executable's path");
    let mut profile_dir = exe
        .parent()
        .expect("the executable is in <target>/<profile>")
        .to_path_buf();
    if profile_dir.file_name().is_some_and(|n| n == "deps") {
        profile_dir.pop();
    }
    let profile = profile_dir
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or("debug")
        .to_string();
    let target_dir = profile_dir.parent().expect("<target>/<profile>").to_path_buf();
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace_root())
        .args(["build", "--quiet", "-p", "radarmap", "--bin", "radarmap"])
        .arg("--target-dir")
        .arg(&target_dir);
    match profile.as_str() {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    let status = cmd.status().expect("run cargo build for the radarmap binary");
    assert!(status.success(), "cargo build -p radarmap failed: {status}");
    let bin = profile_dir.join(format!("radarmap{}", std::env::consts::EXE_SUFFIX));
    assert!(bin.is_file(), "{} was not built", bin.display());
    bin
}

/// What `radarmap inspect DAT --cfg CFG --json` prints: one object per frame, then the summary.
pub fn inspect_json(dat: &Path, cfg: &Path) -> Result<String, String> {
    let o = Command::new(radarmap_bin())
        .arg("inspect")
        .arg(dat)
        .arg("--cfg")
        .arg(cfg)
        .arg("--json")
        .output()
        .map_err(|e| e.to_string())?;
    if !o.status.success() {
        return Err(format!(
            "radarmap inspect {}: {}",
            dat.display(),
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    String::from_utf8(o.stdout).map_err(|e| format!("radarmap inspect printed non-UTF-8: {e}"))
}

/// The golden of a capture: per frame its number, point count and integrity result, then the summary,
/// and the SHA-256 of the whole `radarmap inspect --json` output (which has every point): small enough to
/// read in a diff, and exact.
pub fn inspect_golden(dat: &Path, cfg: &Path) -> Result<String, String> {
    let full = inspect_json(dat, cfg)?;
    let mut out = String::new();
    for line in full.lines().filter(|l| !l.trim().is_empty()) {
        let mut v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("inspect --json line: {e}: {line}"))?;
        if let Some(o) = v.as_object_mut() {
            o.remove("points");
        }
        out.push_str(&v.to_string());
        out.push('\n');
    }
    out.push_str(&serde_json::json!({ "inspect_json_sha256": sha256_hex(full.as_bytes()) }).to_string());
    out.push('\n');
    Ok(out)
}

/// Replays `fixtures/demo/log` and returns the golden JSON: the map's SHA-256 and its scores.
pub fn replay_golden(fixtures: &Path) -> Result<String, String> {
    let mut logs: Vec<PathBuf> = std::fs::read_dir(fixtures.join("demo").join("log"))
        .map_err(|e| e.to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    logs.sort();
    let tmp = tempfile::tempdir().map_err(|e| e.to_string())?;
    let pgm = tmp.path().join("map.pgm");
    let o = Command::new(radarmap_bin())
        .arg("replay")
        .args(&logs)
        .arg("--out")
        .arg(&pgm)
        .output()
        .map_err(|e| e.to_string())?;
    if !o.status.success() {
        return Err(format!("radarmap replay: {}", String::from_utf8_lossy(&o.stderr)));
    }
    let map = std::fs::read(&pgm).map_err(|e| e.to_string())?;
    let world = fixtures.join("worlds").join("short_corridor.toml");
    let s = Command::new(radarmap_bin())
        .arg("score")
        .arg(pgm.with_extension("yaml"))
        .arg("--world")
        .arg(&world)
        .arg("--json")
        .output()
        .map_err(|e| e.to_string())?;
    if !s.status.success() {
        return Err(format!("radarmap score: {}", String::from_utf8_lossy(&s.stderr)));
    }
    let report: serde_json::Value =
        serde_json::from_slice(&s.stdout).map_err(|e| format!("radarmap score --json: {e}"))?;
    let golden = serde_json::json!({
        "map_pgm_sha256": sha256_hex(&map),
        "scores": report.get("scores").cloned().unwrap_or(serde_json::Value::Null),
    });
    serde_json::to_string_pretty(&golden).map_err(|e| e.to_string())
}

/// An angle calibration as `radar.calibration_file` holds it after earlier runs: a shift of `shift_wx` in
/// `sin(azimuth)` (the board reports every angle that much too far right) from `frames` frames, trusted to
/// `sigma_wx`.
pub fn saved_calibration(shift_wx: f64, sigma_wx: f64, frames: u64) -> ekf::AzimuthCalibrationState {
    let information = 1.0 / (sigma_wx * sigma_wx);
    ekf::AzimuthCalibrationState {
        degree: 0,
        coefficients: vec![-shift_wx],
        information: vec![information],
        vector: vec![-shift_wx * information],
        frames_used: frames,
        points_used: 50 * frames,
    }
}
