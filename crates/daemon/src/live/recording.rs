//! Glue between the pipeline and the MCAP recorder thread ([`crate::record`]).

use std::thread::JoinHandle;

use crossbeam_channel::Receiver;

use crate::config::Loaded;
use crate::record::{self, RecordError, RecordEvent, RecorderConfig, RecorderStats};

/// The recorder thread.
pub struct RecorderHandle {
    thread: JoinHandle<Result<RecorderStats, RecordError>>,
}

/// Starts the recorder on its own thread: it first recovers `.part` files a crash left, then records until
/// every sender of `rx` is dropped, then finishes and renames the open segment.
/// `azimuth_start_toml` is the angle calibration the run starts from (empty: from nothing), recorded so
/// that a replay starts from it too.
pub fn start(
    loaded: &Loaded,
    azimuth_start_toml: String,
    rx: Receiver<RecordEvent>,
) -> Result<RecorderHandle, String> {
    let cfg = RecorderConfig {
        azimuth_start_toml,
        ..RecorderConfig::from_loaded(loaded)
    };
    let thread = record::spawn_recorder(cfg, rx).map_err(|e| e.to_string())?;
    Ok(RecorderHandle { thread })
}

/// Waits for the recorder to finish (its channel must be closed) and summarises what it wrote.
pub fn finish(h: RecorderHandle) -> Result<String, String> {
    let stats = h
        .thread
        .join()
        .map_err(|_| "the recorder thread panicked".to_string())?
        .map_err(|e| e.to_string())?;
    for r in &stats.recovered {
        tracing::info!(target: "radarmap::record", "{r}");
    }
    let segments: Vec<String> = stats
        .summary
        .segments
        .iter()
        .map(|s| s.path.display().to_string())
        .collect();
    Ok(format!(
        "{} events, {} not written, {} messages in {}",
        stats.events,
        stats.failed_events,
        stats.summary.total_messages(),
        segments.join(", ")
    ))
}
