//! Integration tests of tiltscan-learner: one test binary, one module per area.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::ffi::OsStr;
use std::process::{Command, Output};

mod cli;
mod features;
mod hostile;
mod malformed;
mod models;
mod pipeline;
mod report;

/// Runs the `tiltscan-learn` binary with `args`.
pub(crate) fn learn<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
        .args(args)
        .output()
        .unwrap()
}

/// A stderr (or stdout) for a child whose reading end is closed before the child starts, as
/// `2>&1 | head -2` leaves it once `head` has its lines: every write to it fails with EPIPE.
pub(crate) fn closed_pipe() -> std::process::Stdio {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    writer.into()
}
