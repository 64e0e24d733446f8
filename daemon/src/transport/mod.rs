//! Byte and frame transports between the daemon and its devices.
//!
//! One small trait per kind of link, so the drivers are generic over the real device, a
//! pseudo-terminal and an in-process simulation alike.

pub mod can;
pub mod serial;

use std::future::Future;

use tokio::time::Instant;

pub use can::{CanBus, CanBusError, CanRx, CanUrl, InProcessBus};
pub use serial::{SerialError, SerialPortLink};

/// Bytes that arrived together, with the moment they arrived.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RxChunk {
    /// The bytes, in arrival order.
    pub bytes: Vec<u8>,
    /// When they were read, on tokio's clock (virtual under a paused test runtime).
    pub at: Instant,
}

/// A serial line to a device.
///
/// `recv` must be cancel-safe (drivers race it against timeouts): a chunk is either returned
/// or stays queued.
pub trait SerialLink: Send {
    /// Sends the bytes at the current line rate, with no gap the device would take for the
    /// telegram's end (a real port spaces them at 500000 baud, see [`serial`]); returns once
    /// they are written.
    fn send(&mut self, bytes: &[u8]) -> impl Future<Output = Result<(), SerialError>> + Send;
    /// Waits for the next received bytes.
    fn recv(&mut self) -> impl Future<Output = Result<RxChunk, SerialError>> + Send;
    /// Changes the host side's line rate and checks that it took effect.
    fn set_baud(&mut self, baud: u32) -> impl Future<Output = Result<(), SerialError>> + Send;
    /// The host side's line rate.
    fn baud(&self) -> u32;
    /// Throws away whatever was received and not yet read (stale bytes after a rate change).
    fn clear_input(&mut self) -> impl Future<Output = Result<(), SerialError>> + Send;
    /// The device name, for messages.
    fn name(&self) -> &str;
}
