//! CAN buses: one small trait, three backends.
//!
//! - [`InProcessBus`]: a bus inside the process, for tests under tokio's virtual clock; the
//!   simulated PowerCube attaches to it as one more node.
//! - [`SlcanBus`]: a Lawicel serial-line adapter (CANable, USBtin, CAN232) on a serial port —
//!   also how a simulated module in another process is reached, over a pseudo-terminal.
//! - [`SocketCanBus`] (Linux): a kernel CAN interface through the `socketcan` crate.
//!
//! [`open`] picks one from a URL-like string: `socketcan:can0` or `slcan:/dev/ttyACM0[@500k]`.

use std::future::Future;
use std::sync::{Arc, Mutex};

use tiltscan_protocol::can::CanFrame;
use tiltscan_protocol::slcan::{Bitrate, Command, Event, HostDecoder, Response};
use tokio::sync::mpsc;
use tokio::time::{Duration, Instant};

use super::{SerialError, SerialLink, SerialPortLink};

/// A frame received from the bus, with its arrival time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanRx {
    /// The frame.
    pub frame: CanFrame,
    /// When it arrived, on tokio's clock.
    pub at: Instant,
}

/// A CAN bus error, naming the bus.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CanBusError {
    /// The bus argument is not `socketcan:IFACE` or `slcan:PATH[@RATE]`.
    #[error(
        "bad CAN bus {0:?}: expected `socketcan:can0` or `slcan:/dev/ttyACM0[@500k]` \
         (rates 10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M)"
    )]
    BadUrl(String),
    /// The serial line of an slcan adapter failed.
    #[error(transparent)]
    Serial(#[from] SerialError),
    /// The slcan adapter answered a set-up command with an error, or not at all.
    #[error(
        "{bus}: the slcan adapter {what} (is it an slcan/Lawicel adapter? is it set to slcan firmware?)"
    )]
    Adapter {
        /// The bus.
        bus: String,
        /// What went wrong.
        what: String,
    },
    /// A SocketCAN interface failed.
    #[error(
        "{bus}: {source} (is the interface up? `ip link set {bus} up txqueuelen 100 type can \
         bitrate RATE restart-ms 100`, at the module's rate)"
    )]
    SocketCan {
        /// The interface.
        bus: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A SocketCAN interface's transmit queue stayed full for [`TX_QUEUE_WAIT`].
    #[error(
        "{bus}: the transmit queue stayed full for {} ms: no node acknowledges the frames (is \
         the module powered, the bus terminated at both ends, its bit rate the module's?), or \
         the queue is too short for the traffic (`ip link set {bus} txqueuelen 100`)",
        TX_QUEUE_WAIT.as_millis()
    )]
    TxQueueFull {
        /// The interface.
        bus: String,
    },
    /// A SocketCAN controller reported that it went bus-off: it stopped taking part in the bus
    /// after too many transmit errors, and stays off until the interface is restarted.
    #[error(
        "{bus}: the CAN controller went bus-off ({detail}): nothing acknowledged its frames, or \
         the wiring is faulty; check that the module is powered, the bus terminated at both ends \
         and at the module's bit rate, then restart the interface (`ip link set {bus} down && ip \
         link set {bus} up txqueuelen 100 type can bitrate RATE restart-ms 100`)"
    )]
    BusOff {
        /// The interface.
        bus: String,
        /// The error frame, decoded.
        detail: String,
    },
    /// The bus was closed.
    #[error("{0}: the bus is closed")]
    Closed(String),
}

/// A CAN bus as the drivers see it.
///
/// `recv` must be cancel-safe: drivers race it against timeouts.
pub trait CanBus: Send {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> impl Future<Output = Result<(), CanBusError>> + Send;
    /// Waits for the next frame from another node.
    fn recv(&mut self) -> impl Future<Output = Result<CanRx, CanBusError>> + Send;
    /// The bus name, for messages.
    fn name(&self) -> &str;
}

// ---------------------------------------------------------------------------------------------
// In-process bus

type Subscribers = Arc<Mutex<Vec<(usize, mpsc::UnboundedSender<CanRx>)>>>;

/// A CAN bus inside the process: every frame a node sends reaches every other node, in order.
#[derive(Debug, Clone, Default)]
pub struct InProcessBus {
    nodes: Subscribers,
    next: Arc<Mutex<usize>>,
}

impl InProcessBus {
    /// A bus with no nodes.
    pub fn new() -> Self {
        Self::default()
    }

    /// Attaches a new node.
    pub fn node(&self, name: &str) -> BusNode {
        let (tx, rx) = mpsc::unbounded_channel();
        let id = {
            let mut next = self.next.lock().unwrap_or_else(|e| e.into_inner());
            *next += 1;
            *next
        };
        self.nodes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((id, tx));
        BusNode {
            id,
            name: name.to_string(),
            nodes: Arc::clone(&self.nodes),
            rx,
        }
    }
}

/// One node of an [`InProcessBus`].
#[derive(Debug)]
pub struct BusNode {
    id: usize,
    name: String,
    nodes: Subscribers,
    rx: mpsc::UnboundedReceiver<CanRx>,
}

impl Drop for BusNode {
    fn drop(&mut self) {
        self.nodes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|(id, _)| *id != self.id);
    }
}

impl CanBus for BusNode {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        let rx = CanRx {
            frame: *frame,
            at: Instant::now(),
        };
        let nodes = self.nodes.lock().unwrap_or_else(|e| e.into_inner());
        for (id, tx) in nodes.iter() {
            if *id != self.id {
                // A node that went away is simply no longer on the bus.
                let _ = tx.send(rx);
            }
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanRx, CanBusError> {
        self.rx
            .recv()
            .await
            .ok_or_else(|| CanBusError::Closed(self.name.clone()))
    }

    fn name(&self) -> &str {
        &self.name
    }
}

// ---------------------------------------------------------------------------------------------
// slcan

/// The serial line rate used for slcan adapters. USB CDC adapters (CANable, USBtin) ignore it;
/// serial ones (Lawicel CAN232) default to it.
pub const SLCAN_SERIAL_BAUD: u32 = 115_200;
/// How long an adapter may take to answer a set-up command.
const SLCAN_REPLY_TIMEOUT: Duration = Duration::from_millis(500);

/// An slcan (Lawicel) adapter on a serial line.
#[derive(Debug)]
pub struct SlcanBus<L> {
    link: L,
    decoder: HostDecoder,
    pending: std::collections::VecDeque<CanRx>,
    events: Vec<Event<Response>>,
    buf: Vec<u8>,
    /// Transmit requests the adapter refused (BEL after a `t` line): frames lost on the way out.
    refused: u64,
}

impl<L: SerialLink> SlcanBus<L> {
    /// Sets the adapter up: a `C` line first (never an empty line, which a CANable takes as
    /// its last command again), then closes the channel, sets the bit rate and opens the
    /// channel, checking each answer.
    pub async fn open(link: L, bitrate: Bitrate) -> Result<Self, CanBusError> {
        let mut bus = Self {
            link,
            decoder: HostDecoder::new(),
            pending: Default::default(),
            events: Vec::new(),
            buf: Vec::new(),
            refused: 0,
        };
        // A `C` line closes the channel. Not empty lines, the usual flush: on a CANable an
        // empty line runs the previous command again (its firmware hands the old line buffer
        // to the parser), so after a session that died with the channel open they would send
        // its last frame, a move, say, onto the bus once each. A line half typed by a session
        // that died mid-write is run by whatever CR ends it, this one's or an empty line's (the
        // firmware has no way to drop a line); then this `C` is part of it, and the `Close`
        // below closes the channel. `C` may fail if the channel was closed already.
        bus.link.send(&Command::Close.to_bytes()).await?;
        // Let the answer arrive, so the next command's clear drops it rather than mistaking it
        // for its own answer.
        tokio::time::sleep(Duration::from_millis(30)).await;
        bus.command(&Command::Close, false).await?;
        bus.command(&Command::Bitrate(bitrate), true).await?;
        bus.command(&Command::Open, true).await?;
        Ok(bus)
    }

    async fn command(&mut self, cmd: &Command, must_succeed: bool) -> Result<(), CanBusError> {
        self.link.clear_input().await?;
        // A line half read before the clear would swallow the answer's CR.
        self.decoder.discard_partial();
        self.link.send(&cmd.to_bytes()).await?;
        let deadline = Instant::now() + SLCAN_REPLY_TIMEOUT;
        loop {
            let chunk = match tokio::time::timeout_at(deadline, self.link.recv()).await {
                Ok(chunk) => chunk?,
                Err(_) if !must_succeed => return Ok(()),
                Err(_) => {
                    return Err(CanBusError::Adapter {
                        bus: self.link.name().to_string(),
                        what: format!("did not answer `{cmd}`"),
                    });
                }
            };
            self.decoder.feed(&chunk.bytes, &mut self.events);
            // Frames may share a chunk with the answer: keep every one of them.
            let mut answer = None;
            for ev in self.events.drain(..) {
                match ev {
                    Event::Decoded(Response::Ok) => answer = answer.or(Some(true)),
                    Event::Decoded(Response::Error) => answer = answer.or(Some(false)),
                    Event::Decoded(Response::Frame { frame, .. }) => {
                        self.pending.push_back(CanRx {
                            frame,
                            at: chunk.at,
                        });
                    }
                    Event::Decoded(_) | Event::Malformed(_) => {}
                }
            }
            match answer {
                Some(false) if must_succeed => {
                    return Err(CanBusError::Adapter {
                        bus: self.link.name().to_string(),
                        what: format!("refused `{cmd}`"),
                    });
                }
                Some(_) => return Ok(()),
                None => {}
            }
        }
    }

    /// Transmit requests the adapter refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }
}

impl SlcanBus<SerialPortLink> {
    /// Opens an slcan adapter on the serial device `path`.
    pub async fn open_path(path: &str, bitrate: Bitrate) -> Result<Self, CanBusError> {
        Self::open(SerialPortLink::open(path, SLCAN_SERIAL_BAUD)?, bitrate).await
    }
}

impl<L: SerialLink> CanBus for SlcanBus<L> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        self.buf.clear();
        Command::Transmit(*frame).encode(&mut self.buf);
        self.link.send(&self.buf).await?;
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanRx, CanBusError> {
        loop {
            if let Some(rx) = self.pending.pop_front() {
                return Ok(rx);
            }
            // Cancel-safe: a chunk is decoded into `pending` before anything can be lost.
            let chunk = self.link.recv().await?;
            self.decoder.feed(&chunk.bytes, &mut self.events);
            for ev in self.events.drain(..) {
                match ev {
                    Event::Decoded(Response::Frame { frame, .. }) => {
                        self.pending.push_back(CanRx {
                            frame,
                            at: chunk.at,
                        });
                    }
                    Event::Decoded(Response::Error) => self.refused += 1,
                    Event::Decoded(_) | Event::Malformed(_) => {}
                }
            }
        }
    }

    fn name(&self) -> &str {
        self.link.name()
    }
}

// ---------------------------------------------------------------------------------------------
// SocketCAN

/// A Linux SocketCAN interface (`can0`, `vcan0`). The bit rate is set on the interface
/// (`ip link`), not here.
#[derive(Debug)]
pub struct SocketCanBus {
    name: String,
    socket: socketcan::tokio::CanSocket,
    /// Error frames since the last warning, and when that was.
    errors: ErrorFrameLog,
}

impl SocketCanBus {
    /// Opens interface `iface`, subscribed to the controller's error frames. Must be called
    /// inside a tokio runtime.
    pub fn open(iface: &str) -> Result<Self, CanBusError> {
        use socketcan::SocketOptions;
        let failed = |source| CanBusError::SocketCan {
            bus: iface.to_string(),
            source,
        };
        let socket = socketcan::tokio::CanSocket::open(iface).map_err(failed)?;
        // Without this the kernel delivers no error frames, and a bus-off controller looks
        // like a module that stopped answering.
        socket.set_error_filter_accept_all().map_err(failed)?;
        Ok(Self {
            name: iface.to_string(),
            socket,
            errors: ErrorFrameLog::default(),
        })
    }
}

/// What an error frame from the controller means for the driver.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ErrorFrameVerdict {
    /// The controller is off the bus until the interface restarts: the bus is unusable.
    BusOff(String),
    /// The controller came back (restarted): worth saying, nothing to do.
    Restarted,
    /// Errors the controller survives (no ACK, warning or passive levels, protocol errors):
    /// the driver's timeouts and retries deal with their effect.
    Transient(String),
}

/// Decodes an error frame into what it means for the driver.
pub fn error_frame_verdict(frame: socketcan::CanErrorFrame) -> ErrorFrameVerdict {
    use socketcan::ErrorCause;
    let error = frame.into_error();
    let text = error.to_string();
    if error.causes().any(|c| matches!(c, ErrorCause::BusOff)) {
        ErrorFrameVerdict::BusOff(text)
    } else if error.causes().all(|c| matches!(c, ErrorCause::Restarted)) {
        ErrorFrameVerdict::Restarted
    } else {
        ErrorFrameVerdict::Transient(text)
    }
}

/// Error frames come in floods (one per unacknowledged frame): one warning a second at most,
/// with the count since the last.
type ErrorFrameLog = crate::throttle::Throttle<1000>;

/// The least time between two warnings about error frames (named for the tests).
#[cfg(test)]
const ERROR_FRAME_WARNING_EVERY: Duration = ErrorFrameLog::EVERY;

impl ErrorFrameLog {
    fn transient(&mut self, bus: &str, detail: &str, now: Instant) {
        if let Some(frames) = self.count(now) {
            tracing::warn!(bus, error = detail, frames, "CAN controller reports errors");
        }
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    use socketcan::EmbeddedFrame;
    use tiltscan_protocol::can::CanId;
    let id: socketcan::Id = match frame.id() {
        CanId::Standard(id) => socketcan::StandardId::new(id.get())?.into(),
        CanId::Extended(id) => socketcan::ExtendedId::new(id.get())?.into(),
    };
    if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, usize::from(frame.dlc()))
    } else {
        socketcan::CanFrame::new(id, frame.data())
    }
}

fn from_socketcan(frame: &socketcan::CanFrame) -> Option<CanFrame> {
    use socketcan::EmbeddedFrame;
    use tiltscan_protocol::can::CanId;
    let id = match frame.id() {
        socketcan::Id::Standard(id) => CanId::standard(id.as_raw()).ok()?,
        socketcan::Id::Extended(id) => CanId::extended(id.as_raw()).ok()?,
    };
    if frame.is_remote_frame() {
        CanFrame::remote(id, u8::try_from(frame.dlc()).ok()?).ok()
    } else {
        CanFrame::new(id, frame.data()).ok()
    }
}

/// How long a SocketCAN send waits for room in the interface's transmit queue. The queue
/// (`txqueuelen`, 10 frames by default) fills when frames go out slower than they are sent, for
/// a moment under load or for good when no node acknowledges them, and the kernel then answers
/// `ENOBUFS` at once instead of blocking (a socket that polls writable can still get it).
pub const TX_QUEUE_WAIT: Duration = Duration::from_millis(100);
/// The pause between two tries while the queue is full: about two frames' time at 500 kbit/s
/// times ten, short against the hinge's reply timeouts.
const TX_QUEUE_RETRY: Duration = Duration::from_millis(1);

/// Runs `attempt` until it succeeds, fails for another reason than `full`, or [`TX_QUEUE_WAIT`]
/// has passed since the first try; returns the last result, and whether the queue was full.
async fn retry_while_full<F, Fut>(
    mut attempt: F,
    full: impl Fn(&std::io::Error) -> bool,
) -> Result<(), (std::io::Error, bool)>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = std::io::Result<()>>,
{
    let give_up = Instant::now() + TX_QUEUE_WAIT;
    loop {
        match attempt().await {
            Ok(()) => return Ok(()),
            Err(e) if full(&e) => {
                if Instant::now() >= give_up {
                    return Err((e, true));
                }
                tokio::time::sleep(TX_QUEUE_RETRY).await;
            }
            Err(e) => return Err((e, false)),
        }
    }
}

/// Whether a send failed because the interface's transmit queue is full.
fn queue_full(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(libc::ENOBUFS)
}

impl CanBus for SocketCanBus {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        let Some(out) = to_socketcan(frame) else {
            // Both frame types enforce the same limits, so this cannot happen; refuse rather
            // than send something else.
            return Err(CanBusError::Closed(self.name.clone()));
        };
        let socket = &self.socket;
        retry_while_full(|| socket.write_frame(out), queue_full)
            .await
            .map_err(|(source, full)| {
                if full {
                    CanBusError::TxQueueFull {
                        bus: self.name.clone(),
                    }
                } else {
                    CanBusError::SocketCan {
                        bus: self.name.clone(),
                        source,
                    }
                }
            })
    }

    async fn recv(&mut self) -> Result<CanRx, CanBusError> {
        loop {
            let frame =
                self.socket
                    .read_frame()
                    .await
                    .map_err(|source| CanBusError::SocketCan {
                        bus: self.name.clone(),
                        source,
                    })?;
            // Error frames are the controller's reports, not traffic from a node.
            if let socketcan::CanFrame::Error(e) = frame {
                match error_frame_verdict(e) {
                    ErrorFrameVerdict::BusOff(detail) => {
                        return Err(CanBusError::BusOff {
                            bus: self.name.clone(),
                            detail,
                        });
                    }
                    ErrorFrameVerdict::Restarted => {
                        tracing::info!(bus = %self.name, "CAN controller restarted");
                    }
                    ErrorFrameVerdict::Transient(detail) => {
                        self.errors.transient(&self.name, &detail, Instant::now());
                    }
                }
                continue;
            }
            if let Some(frame) = from_socketcan(&frame) {
                return Ok(CanRx {
                    frame,
                    at: Instant::now(),
                });
            }
        }
    }

    fn name(&self) -> &str {
        &self.name
    }
}

// ---------------------------------------------------------------------------------------------
// Selection

/// Where a CAN bus is, parsed from `socketcan:IFACE` or `slcan:PATH[@RATE]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanUrl {
    /// A SocketCAN interface.
    SocketCan(String),
    /// An slcan adapter on a serial device, at a CAN bit rate.
    Slcan {
        /// The serial device.
        path: String,
        /// The CAN bit rate; `None` when the URL gives none, for the hinge driver to find
        /// ([`crate::hinge::open_bus`]; [`open`] alone takes [`SLCAN_DEFAULT_BITRATE`]).
        bitrate: Option<Bitrate>,
    },
}

/// The slcan bit rate [`open`] takes when a URL names none: 250 kbit/s, m5api's default (and
/// the rate the PowerCube set-ups in the reference use).
pub const SLCAN_DEFAULT_BITRATE: Bitrate = Bitrate::K250;

/// A bit rate as URLs write it: `250k`, `1M`.
pub fn bitrate_text(b: Bitrate) -> String {
    let bps = b.bits_per_second();
    if bps.is_multiple_of(1_000_000) {
        format!("{}M", bps / 1_000_000)
    } else {
        format!("{}k", bps / 1000)
    }
}

impl std::fmt::Display for CanUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::SocketCan(iface) => write!(f, "socketcan:{iface}"),
            Self::Slcan {
                path,
                bitrate: None,
            } => write!(f, "slcan:{path}"),
            Self::Slcan {
                path,
                bitrate: Some(b),
            } => write!(f, "slcan:{path}@{}", bitrate_text(*b)),
        }
    }
}

impl std::str::FromStr for CanUrl {
    type Err = CanBusError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || CanBusError::BadUrl(s.to_string());
        let (scheme, rest) = s.split_once(':').ok_or_else(bad)?;
        match scheme {
            "socketcan" if !rest.is_empty() && !rest.contains('/') => {
                Ok(Self::SocketCan(rest.to_string()))
            }
            "slcan" => {
                let (path, rate) = match rest.rsplit_once('@') {
                    Some((path, rate)) => (path, Some(parse_bitrate(rate).ok_or_else(bad)?)),
                    None => (rest, None),
                };
                if path.is_empty() {
                    return Err(bad());
                }
                Ok(Self::Slcan {
                    path: path.to_string(),
                    bitrate: rate,
                })
            }
            _ => Err(bad()),
        }
    }
}

fn parse_bitrate(text: &str) -> Option<Bitrate> {
    let lower = text.to_ascii_lowercase();
    let bps: u32 = if let Some(k) = lower.strip_suffix('k') {
        k.parse::<u32>().ok()?.checked_mul(1000)?
    } else if let Some(m) = lower.strip_suffix('m') {
        m.parse::<u32>().ok()?.checked_mul(1_000_000)?
    } else {
        lower.parse().ok()?
    };
    Bitrate::from_bits_per_second(bps)
}

/// A bus opened from a [`CanUrl`].
#[derive(Debug)]
pub enum AnyCanBus {
    /// SocketCAN.
    SocketCan(SocketCanBus),
    /// slcan.
    Slcan(Box<SlcanBus<SerialPortLink>>),
}

/// Opens the bus a URL names (an slcan URL without a rate at [`SLCAN_DEFAULT_BITRATE`]).
pub async fn open(url: &CanUrl) -> Result<AnyCanBus, CanBusError> {
    match url {
        CanUrl::SocketCan(iface) => SocketCanBus::open(iface).map(AnyCanBus::SocketCan),
        CanUrl::Slcan { path, bitrate } => {
            SlcanBus::open_path(path, bitrate.unwrap_or(SLCAN_DEFAULT_BITRATE))
                .await
                .map(|b| AnyCanBus::Slcan(Box::new(b)))
        }
    }
}

impl CanBus for AnyCanBus {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        match self {
            Self::SocketCan(b) => b.send(frame).await,
            Self::Slcan(b) => b.send(frame).await,
        }
    }

    async fn recv(&mut self) -> Result<CanRx, CanBusError> {
        match self {
            Self::SocketCan(b) => b.recv().await,
            Self::Slcan(b) => b.recv().await,
        }
    }

    fn name(&self) -> &str {
        match self {
            Self::SocketCan(b) => b.name(),
            Self::Slcan(b) => b.name(),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io;

    use super::*;

    fn error_frame(bits: u32, data: &[u8]) -> socketcan::CanErrorFrame {
        socketcan::CanErrorFrame::new_error(bits, data).unwrap()
    }

    #[test]
    fn error_frames_bus_off_ends_the_bus_the_rest_are_survived() {
        use socketcan::errors::{CAN_ERR_ACK, CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_RESTARTED};
        let v = error_frame_verdict(error_frame(CAN_ERR_BUSOFF, &[]));
        assert!(
            matches!(&v, ErrorFrameVerdict::BusOff(d) if d.contains("bus off")),
            "{v:?}"
        );
        // Bus-off with other causes in the same frame is still bus-off.
        let v = error_frame_verdict(error_frame(CAN_ERR_ACK | CAN_ERR_BUSOFF, &[]));
        assert!(matches!(v, ErrorFrameVerdict::BusOff(_)), "{v:?}");
        assert_eq!(
            error_frame_verdict(error_frame(CAN_ERR_RESTARTED, &[])),
            ErrorFrameVerdict::Restarted
        );
        // No ACK (the module unpowered) and a controller gone error-passive (data[1] 0x20:
        // TX passive) are survived: the hinge driver's timeouts deal with them.
        for (bits, data) in [(CAN_ERR_ACK, [0u8; 2]), (CAN_ERR_CRTL, [0, 0x20])] {
            let v = error_frame_verdict(error_frame(bits, &data));
            assert!(
                matches!(v, ErrorFrameVerdict::Transient(_)),
                "{bits:#x}: {v:?}"
            );
        }
        let e = CanBusError::BusOff {
            bus: "can0".into(),
            detail: "bus off".into(),
        };
        let msg = e.to_string();
        assert!(
            msg.starts_with("can0: the CAN controller went bus-off (bus off)"),
            "{msg}"
        );
        assert!(msg.contains("restart-ms"), "{msg}");
    }

    #[test]
    fn error_frame_floods_are_warned_about_once_a_second() {
        let mut log = ErrorFrameLog::default();
        let t0 = Instant::now();
        log.transient("can0", "no ack", t0);
        assert_eq!((log.since_warning, log.warned_at), (0, Some(t0)));
        for i in 1..=100 {
            log.transient("can0", "no ack", t0 + Duration::from_millis(i * 5));
        }
        assert_eq!((log.since_warning, log.warned_at), (100, Some(t0)));
        let t1 = t0 + ERROR_FRAME_WARNING_EVERY;
        log.transient("can0", "no ack", t1);
        assert_eq!((log.since_warning, log.warned_at), (0, Some(t1)));
    }

    fn enobufs() -> io::Error {
        io::Error::from_raw_os_error(libc::ENOBUFS)
    }

    #[tokio::test(start_paused = true)]
    async fn a_send_waits_for_room_in_a_full_transmit_queue() {
        let start = Instant::now();
        let mut tries = 0;
        let sent = retry_while_full(
            || {
                tries += 1;
                let t = tries;
                async move { if t <= 5 { Err(enobufs()) } else { Ok(()) } }
            },
            queue_full,
        )
        .await;
        assert!(sent.is_ok());
        assert_eq!(tries, 6);
        assert!(start.elapsed() >= TX_QUEUE_RETRY * 5);
        assert!(start.elapsed() < TX_QUEUE_WAIT);
    }

    #[tokio::test(start_paused = true)]
    async fn a_queue_that_stays_full_gives_up_after_the_wait_and_other_errors_at_once() {
        let start = Instant::now();
        let (e, full) = retry_while_full(|| async { Err(enobufs()) }, queue_full)
            .await
            .unwrap_err();
        assert!(full && queue_full(&e));
        assert!(start.elapsed() >= TX_QUEUE_WAIT);
        assert!(start.elapsed() < TX_QUEUE_WAIT + TX_QUEUE_RETRY * 2);
        let message = CanBusError::TxQueueFull { bus: "can0".into() }.to_string();
        assert!(
            message.starts_with("can0: the transmit queue stayed full for 100 ms")
                && message.contains("ip link set can0 txqueuelen"),
            "{message}"
        );

        let start = Instant::now();
        let mut tries = 0;
        let (e, full) = retry_while_full(
            || {
                tries += 1;
                async { Err(io::Error::from_raw_os_error(libc::ENETDOWN)) }
            },
            queue_full,
        )
        .await
        .unwrap_err();
        assert!(!full && e.raw_os_error() == Some(libc::ENETDOWN));
        assert_eq!((tries, start.elapsed()), (1, Duration::ZERO), "not retried");
    }

    #[test]
    fn the_interface_hints_give_the_transmit_queue_the_readme_asks_for() {
        let down = CanBusError::SocketCan {
            bus: "can0".into(),
            source: io::Error::from_raw_os_error(libc::ENETDOWN),
        }
        .to_string();
        let off = CanBusError::BusOff {
            bus: "can0".into(),
            detail: "error frame".into(),
        }
        .to_string();
        for message in [down, off] {
            assert!(
                message.contains(
                    "ip link set can0 up txqueuelen 100 type can bitrate RATE restart-ms 100"
                ),
                "{message}"
            );
        }
    }
}
