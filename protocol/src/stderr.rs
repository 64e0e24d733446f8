//! What the command-line tools write on stderr (warnings, progress, the final error line):
//! through [`emit`] and the [`errln!`](crate::errln) macro, so that a closed or broken stderr
//! (`2>&1 | head`, a batch log on a full disk, a terminal gone away) never ends the work, as
//! `eprintln!` does with a panic ("failed printing to stderr: Broken pipe", exit 101) at the
//! next progress line of an overnight sweep. What cannot be written is dropped.

use std::io::{self, Write};

/// Writes `text` to stderr, ignoring every error: a message nobody can read is lost, the
/// computation goes on.
pub fn emit(text: &str) {
    let mut stderr = io::stderr().lock();
    let _ = stderr
        .write_all(text.as_bytes())
        .and_then(|()| stderr.flush());
}

/// `eprintln!` through [`emit`]: never panics and never fails.
#[macro_export]
macro_rules! errln {
    () => {
        $crate::stderr::emit("\n")
    };
    ($($arg:tt)*) => {
        $crate::stderr::emit(&format!("{}\n", format_args!($($arg)*)))
    };
}
