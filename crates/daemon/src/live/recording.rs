//! Glue between the pipeline and the MCAP recorder thread.

use std::thread::JoinHandle;

use crossbeam_channel::Receiver;

use crate::config::Loaded;
use crate::record::RecordEvent;

/// The recorder thread.
pub struct RecorderHandle {
    thread: JoinHandle<u64>,
}

/// Starts the recorder on its own thread.
pub fn start(_loaded: &Loaded, rx: Receiver<RecordEvent>) -> Result<RecorderHandle, String> {
    let thread = std::thread::Builder::new()
        .name("recorder".into())
        .spawn(move || rx.iter().count() as u64)
        .map_err(|e| e.to_string())?;
    Ok(RecorderHandle { thread })
}

/// Waits for the recorder to finish (its channel must be closed).
pub fn finish(h: RecorderHandle) -> Result<String, String> {
    let n = h.thread.join().map_err(|_| "the recorder thread panicked".to_string())?;
    Ok(format!("{n} events"))
}
