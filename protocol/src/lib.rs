//! Wire and file formats of tiltscan, with no I/O at all.
//!
//! Everything here is a pure function or a state machine over bytes (and, where timing matters,
//! a caller-supplied `now`), in the style of `quinn-proto`: the daemon and the simulator own the
//! threads, clocks and devices, this crate owns the bytes. Decoders never panic on any input;
//! their errors are typed, `#[non_exhaustive]` enums.
#![forbid(unsafe_code)]

/// Classical CAN frames and identifiers shared by every CAN transport, plus candump text forms.
pub mod can;
/// The layout of a corpus directory and its `corpus.toml`.
pub mod corpus;
/// One line for an error and its causes.
pub mod error_line;
pub use error_line::error_line;
/// The Amtec/Schunk PowerCube CAN protocol: ids, commands, parameters, state words, both directions.
pub mod powercube;
/// Scene files and the sensor geometry that turns ranges into points.
pub mod scene;
/// SICK LMS2xx serial telegrams: CRC, framing, streaming deframer, typed requests and replies.
pub mod sick;
/// The Lawicel serial-line CAN (slcan) ASCII framing, host and adapter sides, with a stream decoder.
pub mod slcan;
/// Ground truth of simulated captures (`truth/NNNNNN.json`): the object every value hit.
pub mod truth;
