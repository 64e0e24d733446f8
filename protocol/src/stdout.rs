//! What the command-line tools print on stdout: through [`emit`] (and the [`outln!`](crate::outln)
//! and [`out!`](crate::out) macros), so that a closed pipe (`| head`) ends the output quietly
//! instead of a panic, as `println!` gives ("failed printing to stdout: Broken pipe").

use std::io::{self, Write};

/// Writes `text` to stdout and flushes it; a closed pipe (`| head`) is not an error, and what
/// is printed after it goes nowhere.
pub fn emit(text: &str) -> io::Result<()> {
    let mut stdout = io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(e) if e.kind() != io::ErrorKind::BrokenPipe => Err(e),
        _ => Ok(()),
    }
}

/// `println!` through [`emit`]: returns from the enclosing function (with `?`) on a write
/// error other than a closed pipe.
#[macro_export]
macro_rules! outln {
    () => {
        $crate::stdout::emit("\n")?
    };
    ($($arg:tt)*) => {
        $crate::stdout::emit(&format!("{}\n", format_args!($($arg)*)))?
    };
}

/// `print!` through [`emit`]; see [`outln!`](crate::outln).
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout::emit(&format!($($arg)*))?
    };
}
