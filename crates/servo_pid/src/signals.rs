//! SIGINT/SIGTERM → a flag the control loop checks, so the loop ends normally and the stop pulse is sent.
//!
//! rppal's `Drop` (and [`crate::output::DriveGuard`]'s) never runs when a signal kills the process with the
//! default action. Install the handler before opening the output, check [`ShutdownSignal::requested`] every
//! tick, and on `true` leave the loop and call [`crate::output::DriveGuard::shutdown`] (or just drop the guard):
//!
//! ```no_run
//! use servo_pid::output::{DriveGuard, NullOutput};
//! use servo_pid::signals::ShutdownSignal;
//! let shutdown = ShutdownSignal::install().expect("signal handlers");
//! let mut guard = DriveGuard::new(NullOutput);
//! while !shutdown.requested() {
//!     // read inputs, controller.step(..), guard.apply(cmd.action) ...
//!     # break;
//! }
//! guard.shutdown().ok(); // stop pulse, then PWM off
//! ```
//!
//! The daemon can share the flag with other tasks via [`ShutdownSignal::flag`]. A second signal does not
//! kill the process either (so the stop is never skipped); make the loop's blocking reads time out.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

pub use signal_hook::consts::{SIGINT, SIGTERM};

/// Registered SIGINT/SIGTERM handlers and the flag they set. Dropping it unregisters the handlers.
#[derive(Debug)]
pub struct ShutdownSignal {
    flag: Arc<AtomicBool>,
    signal: Arc<AtomicUsize>,
    ids: Vec<signal_hook::SigId>,
}

impl ShutdownSignal {
    /// Install handlers for SIGINT and SIGTERM.
    pub fn install() -> std::io::Result<Self> {
        Self::install_with_flag(Arc::new(AtomicBool::new(false)))
    }

    /// Install handlers that set an existing `flag` (shared with other parts of the program).
    pub fn install_with_flag(flag: Arc<AtomicBool>) -> std::io::Result<Self> {
        let signal = Arc::new(AtomicUsize::new(0));
        let mut ids = Vec::new();
        for sig in [SIGINT, SIGTERM] {
            // Record which signal first (so `signal()` is set by the time the flag is seen).
            ids.push(signal_hook::flag::register_usize(
                sig,
                Arc::clone(&signal),
                sig as usize,
            )?);
            ids.push(signal_hook::flag::register(sig, Arc::clone(&flag))?);
        }
        Ok(Self { flag, signal, ids })
    }

    /// True once SIGINT or SIGTERM arrived (or [`Self::trigger`] was called).
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// The flag itself, for other threads.
    pub fn flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.flag)
    }

    /// The last signal received (`SIGINT`/`SIGTERM`), if any.
    pub fn signal(&self) -> Option<i32> {
        match self.signal.load(Ordering::SeqCst) {
            0 => None,
            s => i32::try_from(s).ok(),
        }
    }

    /// Request shutdown from inside the program.
    pub fn trigger(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }
}

impl Drop for ShutdownSignal {
    fn drop(&mut self) {
        for id in self.ids.drain(..) {
            signal_hook::low_level::unregister(id);
        }
    }
}
