//! The live thread: feeds the pipeline's events to the Foxglove live view ([`crate::foxglove_live`]).
//!
//! The pipeline hands events over a bounded channel (full: dropped, counted in `drops.live`); nothing is
//! cloned for it while no client is connected, except the map (so a client that connects later gets the
//! newest map at once). Encoding and the WebSocket work happen here and on the server's runtime, never on
//! the pipeline thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use crate::clock::monotonic_ns;
use crate::core::MountConfig;
use crate::foxglove_live::{LiveServer, LiveStats, MOUNT_TF_PERIOD};
use crate::record::RecordEvent;

/// How often the client count is refreshed and the pending map looked at.
const TICK: Duration = Duration::from_millis(100);

/// Runs until every sender of `rx` is gone, then stops the server.
pub fn run(
    server: LiveServer,
    rx: Receiver<RecordEvent>,
    clients: Arc<AtomicU64>,
    mount: MountConfig,
) -> LiveStats {
    let mut last_tick = Instant::now();
    let mut last_mount: Option<Instant> = None;
    let mut known_clients = 0usize;
    loop {
        match rx.recv_timeout(TICK) {
            Ok(RecordEvent::Grid { stamp_ns, map }) => server.publish_map_owned(stamp_ns, map),
            Ok(ev) => server.publish_event(&ev),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if last_tick.elapsed() >= TICK {
            last_tick = Instant::now();
            let n = server.client_count();
            clients.store(n as u64, Ordering::Relaxed);
            if n != known_clients {
                tracing::info!(target: "radarmap::live", clients = n, "live view clients");
                if n > known_clients {
                    // A new client needs the static transform now, not in up to a second.
                    last_mount = None;
                }
                known_clients = n;
            }
            server.tick();
            if n > 0 && last_mount.is_none_or(|t| t.elapsed() >= MOUNT_TF_PERIOD) {
                server.publish_mount(monotonic_ns(), &mount);
                last_mount = Some(Instant::now());
            }
        }
    }
    clients.store(0, Ordering::Relaxed);
    let stats = server.stats();
    server.stop();
    stats
}
