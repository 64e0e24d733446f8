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

/// Runs `command` until its stderr no longer says `busy` (ten seconds at most), for the first
/// command after a test drops a lock it held. A process another test thread forked meanwhile
/// shares the lock's open file until it execs (close-on-exec closes it only then), and the
/// lock is an `flock` on that open file: for that moment the lock is still taken.
pub(crate) fn once_released(busy: &str, command: impl Fn() -> Output) -> Output {
    for _ in 0..200 {
        let o = command();
        if !String::from_utf8_lossy(&o.stderr).contains(busy) {
            return o;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    command()
}

/// A stderr (or stdout) for a child whose reading end is closed before the child starts, as
/// `2>&1 | head -2` leaves it once `head` has its lines: every write to it fails with EPIPE.
pub(crate) fn closed_pipe() -> std::process::Stdio {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    writer.into()
}
