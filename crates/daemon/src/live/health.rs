//! systemd integration: READY once the devices are up, WATCHDOG pings from the pipeline, STATUS lines.
//! Outside systemd (no `NOTIFY_SOCKET`) every call is a no-op.

use sd_notify::NotifyState;

use crate::record::Diagnostics;

/// Tells systemd the daemon is up.
pub fn ready() {
    let _ = sd_notify::notify(&[NotifyState::Ready]);
}

/// Pings the watchdog.
pub fn watchdog() {
    let _ = sd_notify::notify(&[NotifyState::Watchdog]);
}

/// Tells systemd the daemon is stopping.
pub fn stopping() {
    let _ = sd_notify::notify(&[NotifyState::Stopping]);
}

/// The STATUS= line for `systemctl status`.
pub fn status_line(d: &Diagnostics) -> String {
    let drops: u64 = d.drops.iter().map(|(_, n)| n).sum();
    format!(
        "radar {} {:.1} Hz, imu {} {:.1} Hz, map {} cells ({} KiB), {} bytes skipped, {} frames rejected{}, {} drops",
        d.radar_state,
        d.radar_hz,
        d.imu_state,
        d.imu_hz,
        d.map_known_cells,
        d.map_bytes / 1024,
        d.decoder_bytes_skipped,
        d.decoder_frames_rejected + d.core_frames_rejected,
        rejected_detail(d),
        drops
    )
}

/// ` (decoder 2, range 1076)`: who rejected the frames, by reason (empty when none were).
fn rejected_detail(d: &Diagnostics) -> String {
    if d.decoder_frames_rejected + d.core_frames_rejected == 0 {
        return String::new();
    }
    let mut parts = Vec::new();
    if d.decoder_frames_rejected > 0 {
        parts.push(format!("decoder {}", d.decoder_frames_rejected));
    }
    for (reason, n) in &d.core_rejected_by {
        parts.push(format!("{reason} {n}"));
    }
    format!(" ({})", parts.join(", "))
}

/// Sends a STATUS= line.
pub fn status(d: &Diagnostics) {
    let line = status_line(d);
    tracing::info!(target: "radarmap::health", "{line}");
    let _ = sd_notify::notify(&[NotifyState::Status(&line)]);
}
