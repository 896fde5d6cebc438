//! Ctrl-C during `hoi train`: the first SIGINT (or SIGTERM) asks the loop to
//! stop at the next batch, so the run ends on its last saved epoch with a line
//! saying how to continue; a second one ends the process at once, as a user
//! who presses Ctrl-C twice expects.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Starts listening for SIGINT / SIGTERM (once per process). Without it,
/// [`requested`] is always false and a signal ends the process as usual.
pub fn install() {
    REQUESTED.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Registered first, so it sees the flag as it was before this
            // signal: set means a second signal, which exits (status 130).
            let _ = signal_hook::flag::register_conditional_shutdown(signal, 130, flag.clone());
            let _ = signal_hook::flag::register(signal, flag.clone());
        }
        flag
    });
}

/// Whether a stop was asked for since [`install`].
pub fn requested() -> bool {
    REQUESTED.get().is_some_and(|f| f.load(Ordering::Relaxed))
}

/// A training run stopped by a signal after saving `epochs` epochs.
#[derive(Debug)]
pub struct Interrupted {
    pub epochs: usize,
    pub dir: PathBuf,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let done = match self.epochs {
            0 => "before the first epoch was saved".to_string(),
            n => format!("after epoch {n}"),
        };
        write!(
            f,
            "interrupted {done}; continue with `hoi train --resume {}`",
            self.dir.display()
        )
    }
}

impl std::error::Error for Interrupted {}
