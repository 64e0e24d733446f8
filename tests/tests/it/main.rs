//! Integration and hardware-in-the-loop tests of the simulated robot: one test binary, one
//! module per area.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

/// Tests that run in real time (pseudo-terminals, child processes, wall-clock pacing) hold this
/// lock, so they never compete with each other for the two CPU cores a CI machine has.
pub(crate) static REAL_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// [`REAL_TIME`] for a test without an async runtime.
pub(crate) fn real_time_blocking() -> tokio::sync::MutexGuard<'static, ()> {
    REAL_TIME.blocking_lock()
}

mod corpora;
mod daemon;
mod demo;
mod hinge;
mod learn;
mod learn_checks;
mod lms;
mod sweep;
mod world;
