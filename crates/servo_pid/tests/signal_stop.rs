//! Issue 6: a signal stop of the whole control loop. Starts `examples/control_loop.rs` (built by `cargo test`),
//! waits until it drives, sends SIGTERM (and, in a second run, SIGINT), and checks that the last pulse commands
//! are the stop pulse and then "PWM disabled", and that it exited 0.

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn example_binary() -> PathBuf {
    // The test binary lives in target/<profile>/deps; cargo puts examples in target/<profile>/examples.
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(|deps| deps.parent()).unwrap();
    let path = profile_dir.join("examples").join("control_loop");
    assert!(
        path.exists(),
        "{} not found: run via `cargo test -p servo_pid` (which builds the examples)",
        path.display()
    );
    path
}

fn lines(path: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(str::to_string)
        .collect()
}

fn signal_stop(signal: Signal) {
    let dir = tempfile::tempdir().unwrap();
    let pulses = dir.path().join("pulses.txt");
    let mut child = Command::new(example_binary())
        .arg("--pulses")
        .arg(&pulses)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it is driving (a real pulse that is not the stop pulse), at most 30 s.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let driving = lines(&pulses)
            .iter()
            .filter(|l| !l.ends_with(" 1500 1500"))
            .count();
        if driving >= 10 {
            break;
        }
        assert!(Instant::now() < deadline, "control_loop never started driving");
        assert!(child.try_wait().unwrap().is_none(), "control_loop exited early");
        std::thread::sleep(Duration::from_millis(20));
    }
    kill(Pid::from_raw(child.id() as i32), signal).unwrap();
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "exit status {:?}, stderr:\n{stderr}",
        output.status
    );
    assert!(stderr.contains("stopping"), "{stderr}");

    let all = lines(&pulses);
    assert!(all.len() >= 12, "{all:?}");
    let fields = |l: &str| l.split(' ').skip(1).map(str::to_string).collect::<Vec<_>>();
    // Before the signal it was driving forward: left longer than 1500, right shorter (mirror mounting).
    let driving = fields(&all[all.len() - 4]);
    let (left, right): (u16, u16) = (driving[0].parse().unwrap(), driving[1].parse().unwrap());
    assert!(left > 1500 && right < 1500, "{driving:?}");
    assert_eq!(
        fields(&all[all.len() - 2]),
        ["1500", "1500"],
        "second-to-last must be the stop pulse: {all:?}"
    );
    assert_eq!(
        fields(&all[all.len() - 1]),
        ["off", "off"],
        "last must be PWM disabled: {all:?}"
    );
}

#[test]
fn sigterm_stops_then_disables_and_exits_zero() {
    signal_stop(Signal::SIGTERM);
}

#[test]
fn sigint_stops_then_disables_and_exits_zero() {
    signal_stop(Signal::SIGINT);
}
