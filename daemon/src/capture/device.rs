//! What the capture engine needs from the two drivers, as two small traits.
//!
//! The engine is generic over these so it runs the same against the real drivers, the
//! simulated robot and test doubles; the `lms` and `hinge` drivers satisfy them through thin
//! adapters.

use std::future::Future;
use std::time::Duration;

use tiltscan_protocol::scene::{HingeInfo, RangeUnit, ScanField, ScannerInfo};
use tokio::time::Instant;

use super::plan;

/// A device problem as the engine sees it: did the driver get the device back?
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DeviceFault {
    /// The driver recovered the device (re-initialised the scanner; reset the hinge, homing it
    /// if it lost its home); it is usable, but what it was doing (a stream, a move) was lost.
    #[error("{0} (recovered)")]
    Recovered(String),
    /// The device cannot be used until a person acts (E-stop, power fault, unplugged, ...).
    #[error("{0}")]
    Fatal(String),
}

/// One complete scan (or interlaced partial scan) from the scanner.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// When the telegram's last byte arrived.
    pub received: Instant,
    /// When the scan's last mirror turn ended (arrival minus transmission time).
    pub acquired: Instant,
    /// The angles of the values.
    pub field: ScanField,
    /// The range unit.
    pub units: RangeUnit,
    /// The interlaced raster of a partial scan, `None` for a complete scan.
    pub partial: Option<u8>,
    /// The telegram's status byte.
    pub status: u8,
    /// The scanner's scan and telegram counters, when enabled.
    pub counters: Option<[u8; 2]>,
    /// The raw value words as sent.
    pub ranges: Vec<u16>,
}

/// What the scanner stream delivers.
#[derive(Debug, Clone, PartialEq)]
pub enum ScannerEvent {
    /// A scan.
    Scan(Scan),
    /// The driver re-initialised the scanner (power-on string, long silence): scans between
    /// the last one delivered and the next one are lost.
    Reinitialised {
        /// Why, in one line.
        reason: String,
    },
}

/// The scanner, initialised and configured by its driver.
pub trait ScannerDevice: Send {
    /// The scanner as configured.
    fn info(&self) -> ScannerInfo;
    /// The time between consecutive complete scans as they reach the host. The scan period
    /// ([`plan::scan_period_ns`]) when the line carries every scan; longer when it cannot:
    /// the LMS then sends only every n-th scan (TL Table 10-17; at 38,400 Bd and 0.25°, one in
    /// five). Sweeps are paced by it, so consecutive scans stay a pitch step apart.
    fn scan_interval(&self) -> Duration {
        let info = self.info();
        Duration::from_nanos(plan::scan_period_ns(&info.field, info.mirror_turn_ns))
    }
    /// Drops the events queued since the last scene: between scenes a streaming scanner's
    /// scans, re-initialisations and faults belong to no scene, and a stale "re-initialised"
    /// would otherwise end the next scene before it began. A fault that still stands shows
    /// again when the stream is started.
    fn discard_queued(&mut self) {}
    /// Makes the scanner stream complete scans (idempotent).
    fn start_streaming(&mut self) -> impl Future<Output = Result<(), DeviceFault>> + Send;
    /// Waits for the next event of the stream. Must be cancel-safe: the engine races it against
    /// its polling clock, and an event is either returned or stays queued.
    fn next_event(&mut self) -> impl Future<Output = Result<ScannerEvent, DeviceFault>> + Send;
    /// Stops the stream.
    fn stop_streaming(&mut self) -> impl Future<Output = Result<(), DeviceFault>> + Send;
}

/// One position-and-state reading of the hinge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeReading {
    /// When the reading was taken (midway between request and reply, or the reply's arrival).
    pub at: Instant,
    /// The actual position, radians.
    pub position_rad: f64,
    /// Whether the last commanded move has finished by the robust rule of the protocol
    /// reference (§1.10): at rest, at the ramp's end, not in error or halted, on target.
    pub settled: bool,
}

/// The hinge module, reset and homed by its driver.
pub trait HingeDevice: Send {
    /// The module and its limits.
    fn info(&self) -> HingeInfo;
    /// Starts a ramp move to `target_rad`, at most `velocity_rad_s` (the configured ramp
    /// velocity when `None`). Returns once the module accepted the move.
    fn move_to(
        &mut self,
        target_rad: f64,
        velocity_rad_s: Option<f64>,
    ) -> impl Future<Output = Result<(), DeviceFault>> + Send;
    /// Reads position and state in one exchange where the firmware allows. A module found in
    /// ERROR or HALTED is an error here, after the driver's recovery attempt.
    fn poll(&mut self) -> impl Future<Output = Result<HingeReading, DeviceFault>> + Send;
    /// The ramp velocity and acceleration moves use when not told otherwise, rad/s and rad/s².
    fn ramp_limits(&self) -> (f64, f64);
    /// The fastest the module moves, rad/s: a move asked to go faster goes at this speed
    /// instead. Infinite when not known.
    fn max_velocity(&self) -> f64 {
        f64::INFINITY
    }
    /// Stops the module at once, wherever it is; a later move needs the driver's recovery.
    fn halt(&mut self) -> impl Future<Output = Result<(), DeviceFault>> + Send;
}
