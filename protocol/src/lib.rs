//! Wire and file formats of tiltscan, with no I/O at all.
//!
//! Everything here is a pure function or a state machine over bytes (and, where timing matters,
//! a caller-supplied `now`), in the style of `quinn-proto`: the daemon and the simulator own the
//! threads, clocks and devices, this crate owns the bytes. Decoders never panic on any input;
//! their errors are typed, `#[non_exhaustive]` enums.
#![forbid(unsafe_code)]

pub mod can;
pub mod corpus;
pub mod error_line;
pub use error_line::error_line;
pub mod powercube;
pub mod scene;
pub mod sick;
pub mod slcan;
pub mod stderr;
pub mod stdout;
pub mod truth;
