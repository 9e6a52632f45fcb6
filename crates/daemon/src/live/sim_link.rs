//! The simulated servo output across processes: `radarmap run --drive sim --sim-drive-socket PATH` sends
//! every pulse command of servo_pid's `SimOutput` as one datagram to a Unix socket that the process hosting
//! the simulated world (`sim::pty::SimWorld`) serves, so the real binary drives the simulated robot through
//! its PID exactly as it would drive the servos.
//!
//! A datagram is 12 bytes, little endian: the command's stamp (u64, ns), then the left and right pulse (u16,
//! µs; 0 = PWM disabled).

use std::io;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use servo_pid::PulseCommand;
use servo_pid::output::PulseSink;

/// Bytes of one datagram.
pub const DATAGRAM_LEN: usize = 12;

/// One command as a datagram.
pub fn encode(c: &PulseCommand) -> [u8; DATAGRAM_LEN] {
    let mut b = [0u8; DATAGRAM_LEN];
    b[..8].copy_from_slice(&c.stamp_ns.to_le_bytes());
    b[8..10].copy_from_slice(&c.left_us.unwrap_or(0).to_le_bytes());
    b[10..12].copy_from_slice(&c.right_us.unwrap_or(0).to_le_bytes());
    b
}

/// A datagram as a command (`None` if it is not [`DATAGRAM_LEN`] bytes).
pub fn decode(b: &[u8]) -> Option<PulseCommand> {
    let b: &[u8; DATAGRAM_LEN] = b.try_into().ok()?;
    let [s0, s1, s2, s3, s4, s5, s6, s7, l0, l1, r0, r1] = *b;
    let pulse = |v: u16| (v != 0).then_some(v);
    Some(PulseCommand {
        stamp_ns: u64::from_le_bytes([s0, s1, s2, s3, s4, s5, s6, s7]),
        left_us: pulse(u16::from_le_bytes([l0, l1])),
        right_us: pulse(u16::from_le_bytes([r0, r1])),
    })
}

/// A sink for `SimOutput` that sends to the socket at `path` (which must exist). A command the receiver
/// cannot take (gone, full) is dropped, like a servo with its cable pulled.
pub fn socket_sink(path: &Path) -> io::Result<PulseSink> {
    let sock = UnixDatagram::unbound()?;
    sock.connect(path)?;
    sock.set_nonblocking(true)?;
    Ok(Box::new(move |c: PulseCommand| {
        let _ = sock.send(&encode(&c));
    }))
}

/// Binds `path` and forwards every command received there to `sink` until `stop` is set.
pub fn serve(path: &Path, mut sink: PulseSink, stop: Arc<AtomicBool>) -> io::Result<JoinHandle<()>> {
    let sock = UnixDatagram::bind(path)?;
    sock.set_read_timeout(Some(Duration::from_millis(20)))?;
    Ok(std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        while !stop.load(Ordering::SeqCst) {
            if let Ok(n) = sock.recv(&mut buf)
                && let Some(c) = buf.get(..n).and_then(decode)
            {
                sink(c);
            }
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_round_trip_and_carry_disabled_pwm() {
        let c = PulseCommand {
            stamp_ns: 123_456_789_012,
            left_us: Some(1700),
            right_us: None,
        };
        assert_eq!(decode(&encode(&c)), Some(c));
        assert_eq!(decode(&[0u8; 5]), None);
    }

    #[test]
    fn commands_cross_the_socket() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("drive.sock");
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let t = serve(
            &path,
            Box::new(move |c| {
                let _ = tx.send(c);
            }),
            stop.clone(),
        )
        .expect("serve");
        let mut sink = socket_sink(&path).expect("sink");
        let c = PulseCommand {
            stamp_ns: 7,
            left_us: Some(1500),
            right_us: Some(1450),
        };
        sink(c);
        assert_eq!(rx.recv_timeout(Duration::from_secs(2)), Ok(c));
        stop.store(true, Ordering::SeqCst);
        t.join().expect("join");
    }
}
