//! Stopping long work on request: a process-wide flag that the fit's step loops (the codes',
//! the refinement's) check once a step. Whoever runs a fit on behalf of someone who can cancel
//! it (the Python package, on Ctrl-C) sets it; the loop then returns an error, and a fitting
//! run stops between two steps with every scan finished before it written and nothing half
//! written (each file is written atomically). Process-wide, as the signal it stands for is.
use imface_run::error::Result;
use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// What an interrupted loop returns.
pub const MESSAGE: &str = "interrupted: the scans finished before were written, the others not";

/// Asks the running loops to stop at their next step.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Withdraws the request (before starting new work).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// An error once a stop was asked for.
pub fn check() -> Result<()> {
    if requested() {
        imface_run::bail!("{MESSAGE}");
    }
    Ok(())
}
