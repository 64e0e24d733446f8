//! A simulated SICK LMS291-S05 that speaks the telegram protocol as the real one does.
//!
//! # Pieces
//! - [`Lms291`] (device logic, sans I/O): settings, and the answer to every request — ACK
//!   before each reply, 92h for logically invalid requests, installation mode with the
//!   password `SICK_LMS`, the five variants (180°/0.25° refused, as the firmware does), cm and
//!   mm units via the configuration block, measuring mode 00h by default, the 152-byte B1
//!   status with the §4.4 offsets, the 34-byte F4 configuration, type string `LMS291;S05…`,
//!   status byte 0x10, 66h refused.
//! - [`Measurer`]: each beam is cast into the world along [`Calibration::ray`], with 10 mm
//!   Gaussian noise, the no-echo code when nothing is within the sensing range, "above
//!   maximum" past the coding's range, and mixed pixels: 3 sub-rays across a 0.25° footprint,
//!   and when their depths differ by more than 0.15 m the value lies between them.
//! - [`run`]: the task that owns a [`DevicePort`] and applies the logic with the real timing.
//! - [`Fault`]: scripted faults, at a time or after a number of scans, seeded.
//! - [`pty`]: serving the device on a pseudo-terminal.
//!
//! # Timing (what [`run`] does)
//! - Power-on: silence for [`Lms291Config::power_on_delay`], then the 90h power-on string at
//!   9600 Bd; requests before that are ignored.
//! - Requests: a telegram must not have gaps over 6 ms between its bytes (else it is dropped);
//!   a good request to this address cuts off whatever the device is sending, then gets `06`
//!   and its reply; a bad CRC gets a lone `15`; other addresses get silence. Baud changes are
//!   answered at the old rate, and the device switches once the reply has left. 77h replies
//!   after [`Lms291Config::eeprom_write_time`]. The `06` (or `15`) leaves
//!   [`Lms291Config::ack_delay`] after the request (0 by default; TL allows 60 ms).
//! - [`Quirks`]: firmware that differs from the listing (a unit that stores and echoes mode 0Dh
//!   for 00h; another active-rate word at 500 kBd). The [`TruthLog`] counts the requests the
//!   device received and its EEPROM writes.
//! - The mirror turns every 13.32 ms from power-on. Each turn measures one 1° raster at the
//!   hinge pitch of the moment the turn ends ([`PitchSource::pitch_at`]); 0.5° and 0.25° scans
//!   merge 2 and 4 consecutive turns, full degrees first (so the scan is complete, and is
//!   stamped, at the end of its last turn). Interlaced output (20 2Ah, 30 08h) sends each
//!   turn's raster on its own over 180°: x.00° only at 1°, x.00°/x.50° at 0.5°, all four at
//!   0.25°.
//! - Streaming output is paced by the line: a scan is sent only if the line was free both when
//!   its measurement began and when it completed; otherwise it is skipped. This reproduces the
//!   manual's table of scans lost between two sent ones (0.5°: 29/15/8 at 9600/19200/38400 Bd,
//!   0.25°: 16/8/4, 1° (180°): 30/15/8; none at 500 kBd). The first scan after the A0 that
//!   confirms 20 24h is the first whose measurement began after that A0 left the line.
//! - Real-time indices (config block C bit 1): the scan counter counts every completed scan,
//!   sent or not, the telegram counter every sent B0.
//!
//! # Ground truth
//! Every B0 the device sends is logged in the [`TruthLog`] with its raw values, the object and
//! true distance behind each value, whether it was a mixed pixel, and the end time and pitch of
//! each mirror turn. Capture tests find the truth of a received scan by its exact values.

mod device;
mod fault;
mod measure;
pub mod pty;
mod run;

use std::collections::VecDeque;
use std::future::Future;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tiltscan_daemon::transport::RxChunk;
use tiltscan_protocol::scene::geometry::{Calibration, ScanField};
use tokio::task::JoinHandle;
use tokio::time::Instant;

pub use device::{Action, DEFAULT_VARIANT, Lms291, MODE_0D, Mode, Quirks, TYPE_STRING};
pub use fault::{Fault, FaultKind, FaultSpecError, Trigger};
pub use measure::{BeamTruth, Measurer, Optics, sensing_range_m, supports_mode};
pub use run::run;

use crate::line::SimDevicePort;
use crate::pitch::PitchSource;
use crate::world::Scene;

/// Mirror period of the LMS2xx: 75 turns a second.
pub const MIRROR_PERIOD: Duration = Duration::from_micros(13_320);

/// Longest gap between two bytes of one request before the LMS drops it (TL §4.3).
pub const MAX_REQUEST_GAP: Duration = Duration::from_millis(6);

/// The device's end of a serial line, as the device task needs it.
pub trait DevicePort: Send {
    /// Queues bytes for the host at the device's current rate, to start leaving at `at` (or
    /// when the line is free, if later); returns at once.
    fn send(&mut self, bytes: &[u8], at: Instant);
    /// The next bytes from the host, as the device's UART framed them; `None` when the line
    /// is gone.
    fn recv(&mut self) -> impl Future<Output = Option<RxChunk>> + Send;
    /// Changes the device's rate (the caller waits for its output to drain first).
    fn set_baud(&mut self, baud: u32);
    /// The moment everything queued will have left the line.
    fn tx_idle_at(&self) -> Instant;
    /// Stops transmitting at `at`: the byte on the wire completes, the rest is dropped.
    fn abort_tx(&mut self, at: Instant);
}

impl DevicePort for SimDevicePort {
    fn send(&mut self, bytes: &[u8], at: Instant) {
        SimDevicePort::send_at(self, bytes, at);
    }
    async fn recv(&mut self) -> Option<RxChunk> {
        Some(SimDevicePort::recv(self).await)
    }
    fn set_baud(&mut self, baud: u32) {
        SimDevicePort::set_baud(self, baud);
    }
    fn tx_idle_at(&self) -> Instant {
        SimDevicePort::tx_idle_at(self)
    }
    fn abort_tx(&mut self, at: Instant) {
        SimDevicePort::abort_tx_at(self, at);
    }
}

/// How the simulated scanner is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct Lms291Config {
    /// LMS address (0..=0x7F).
    pub address: u8,
    /// Silence after power-up before the power-on string (a real unit takes up to 60 s).
    pub power_on_delay: Duration,
    /// Time a 77h configuration write takes before its F7h reply.
    pub eeprom_write_time: Duration,
    /// Mounting geometry, shared with the learner.
    pub calibration: Calibration,
    /// Beam model.
    pub optics: Optics,
    /// Seeds the noise, mixed-pixel and fault generators.
    pub seed: u64,
    /// Scripted faults.
    pub faults: Vec<Fault>,
    /// Most scans kept in the truth log (the oldest are dropped).
    pub truth_capacity: usize,
    /// `Some(rate)`: the unit was powered up long ago and an earlier session left it at this
    /// rate (a real LMS keeps its rate until power-off), so it starts there, already booted,
    /// without a power-on string. `None`: it powers up now, at 9600 Bd.
    pub left_at_baud: Option<tiltscan_protocol::sick::BaudRate>,
    /// Time from a request's last byte to its ACK (and reply): the LMS may take up to 60 ms
    /// (TL §4.3). The request still cuts off the output in flight at once.
    pub ack_delay: Duration,
    /// Firmware quirks (none by default).
    pub quirks: Quirks,
}

impl Default for Lms291Config {
    fn default() -> Self {
        Self {
            address: 0,
            power_on_delay: Duration::from_millis(200),
            eeprom_write_time: Duration::from_millis(800),
            calibration: Calibration::default(),
            optics: Optics::default(),
            seed: 0,
            faults: Vec::new(),
            truth_capacity: 100_000,
            left_at_baud: None,
            ack_delay: Duration::ZERO,
            quirks: Quirks::default(),
        }
    }
}

/// One mirror turn of a scan, for the truth log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TurnTruth {
    /// When the turn ended, seconds after the device task started.
    pub end_s: f64,
    /// Hinge pitch it was measured at, radians.
    pub pitch_rad: f64,
}

/// The truth of one B0 telegram the device sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanTruth {
    /// Index among the B0 telegrams sent since the task started (0 = first).
    pub telegram: u64,
    /// Index among all scans completed since the last power-on, sent or skipped.
    pub scan: u64,
    /// When the scan was complete (end of its last turn), seconds after the task started.
    pub completed_s: f64,
    /// The beam angles of the values.
    pub field: ScanField,
    /// Interlaced raster 0..=3, `None` for a complete scan.
    pub partial: Option<u8>,
    /// Unit code of the values: 0 cm, 1 mm.
    pub units: u8,
    /// Measuring-mode code of the values.
    pub measuring_mode: u8,
    /// The mirror turns, oldest first; value `i` was measured by turn `field.turn_of(i)`.
    pub turns: Vec<TurnTruth>,
    /// The raw value words as sent.
    pub values: Vec<u16>,
    /// What each value saw.
    pub beams: Vec<BeamTruth>,
}

#[derive(Debug)]
struct TruthInner {
    scans: VecDeque<ScanTruth>,
    capacity: usize,
    /// Command codes of the good requests addressed to the device, in order.
    requests: Vec<u8>,
    /// Accepted 77h configuration writes.
    eeprom_writes: u64,
}

/// The ground truth of every scan the device sent, shared with tests.
#[derive(Debug, Clone)]
pub struct TruthLog {
    inner: Arc<Mutex<TruthInner>>,
    epoch: Instant,
}

impl TruthLog {
    fn new(epoch: Instant, capacity: usize) -> Self {
        Self {
            inner: Arc::new(Mutex::new(TruthInner {
                scans: VecDeque::new(),
                capacity,
                requests: Vec::new(),
                eeprom_writes: 0,
            })),
            epoch,
        }
    }

    fn lock(&self) -> MutexGuard<'_, TruthInner> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn push(&self, scan: ScanTruth) {
        let mut g = self.lock();
        if g.scans.len() >= g.capacity {
            g.scans.pop_front();
        }
        g.scans.push_back(scan);
    }

    fn note_request(&self, code: u8, eeprom_writes: u64) {
        let mut g = self.lock();
        g.requests.push(code);
        g.eeprom_writes = eeprom_writes;
    }

    /// The command codes of the requests the device received intact and addressed to it
    /// (bad-CRC telegrams excluded), in order.
    #[must_use]
    pub fn requests(&self) -> Vec<u8> {
        self.lock().requests.clone()
    }

    /// How many requests with this command code the device received intact.
    #[must_use]
    pub fn request_count(&self, code: u8) -> usize {
        self.lock().requests.iter().filter(|c| **c == code).count()
    }

    /// Configuration writes (77h) the device accepted: EEPROM cycles.
    #[must_use]
    pub fn eeprom_writes(&self) -> u64 {
        self.lock().eeprom_writes
    }

    /// The moment the times of the log count from (the device task's start).
    #[must_use]
    pub fn epoch(&self) -> Instant {
        self.epoch
    }

    /// Seconds from the epoch to `t`.
    #[must_use]
    pub fn seconds(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.epoch).as_secs_f64()
    }

    /// A copy of every logged scan, oldest first.
    #[must_use]
    pub fn scans(&self) -> Vec<ScanTruth> {
        self.lock().scans.iter().cloned().collect()
    }

    /// Number of logged scans.
    #[must_use]
    pub fn len(&self) -> usize {
        self.lock().scans.len()
    }

    /// True when nothing was sent yet.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The truth of the sent scan with exactly these raw values (noise makes them unique).
    #[must_use]
    pub fn find_by_values(&self, values: &[u16]) -> Option<ScanTruth> {
        self.lock()
            .scans
            .iter()
            .rev()
            .find(|s| s.values == values)
            .cloned()
    }
}

/// A running simulated LMS291.
#[derive(Debug)]
pub struct Lms291Handle {
    /// Ground truth of the scans it sends.
    pub truth: TruthLog,
    task: JoinHandle<()>,
}

impl Lms291Handle {
    /// Starts the device task on `port` in the current tokio runtime.
    pub fn spawn<P: DevicePort + 'static>(
        port: P,
        scene: Arc<Scene>,
        pitch: Arc<dyn PitchSource>,
        config: Lms291Config,
    ) -> Self {
        let truth = TruthLog::new(Instant::now(), config.truth_capacity);
        let task = tokio::spawn(run(port, scene, pitch, config, truth.clone()));
        Self { truth, task }
    }

    /// True once the task has ended (its line closed).
    #[must_use]
    pub fn is_finished(&self) -> bool {
        self.task.is_finished()
    }
}

impl Drop for Lms291Handle {
    fn drop(&mut self) {
        self.task.abort();
    }
}
