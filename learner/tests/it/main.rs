//! Integration tests of tiltscan-learner: one test binary, one module per area.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::ffi::OsStr;
use std::process::{Command, Output};

mod cli;
mod examples;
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
