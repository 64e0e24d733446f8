//! Lawicel serial-line CAN ("slcan"): the ASCII protocol USB-CAN adapters such as CANable,
//! USBtin and Lawicel CANUSB speak, and python-can's `slcan` interface and Linux `slcand` drive.
//!
//! Every message is one line ended by CR (`\r`); an adapter reports an error with a lone BEL
//! (`\a`) instead. Identifiers and data are hex (upper case written, either case read).
//!
//! * The host encodes [`Command`]s and decodes the adapter's output with a [`HostDecoder`] into
//!   [`Response`]s: received frames (optionally time-stamped), OK (`\r`), error (`\a`),
//!   transmit confirmations (`z`/`Z`), version, serial number and status flags.
//! * The adapter side (the simulator) decodes the host's bytes with an [`AdapterDecoder`] into
//!   [`Command`]s and encodes [`Response`]s.
//!
//! Both decoders take bytes in any split, keep at most [`MAX_LINE`] bytes of a pending line, and
//! report a malformed line with its stream offset, then carry on at the next CR.

use std::fmt;

use crate::can::{CanFrame, CanId, MAX_DATA_LEN, MAX_EXTENDED_ID, MAX_STANDARD_ID, hex_digit};

/// Line terminator, and on its own the adapter's OK.
pub const CR: u8 = b'\r';
/// The adapter's error response (BEL).
pub const BEL: u8 = 0x07;
/// Longest line a decoder buffers, terminator excluded. The longest valid one, an extended
/// frame with 8 bytes and a timestamp, is 30 bytes; the rest is slack for long serial numbers.
pub const MAX_LINE: usize = 40;
/// Longest serial number accepted (Lawicel's is 4 characters; some adapters send more).
pub const MAX_SERIAL_LEN: usize = 16;

/// Standard CAN bit rates, `S0`..`S8`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bitrate {
    /// `S0`: 10 kbit/s.
    K10,
    /// `S1`: 20 kbit/s.
    K20,
    /// `S2`: 50 kbit/s.
    K50,
    /// `S3`: 100 kbit/s.
    K100,
    /// `S4`: 125 kbit/s.
    K125,
    /// `S5`: 250 kbit/s.
    K250,
    /// `S6`: 500 kbit/s.
    K500,
    /// `S7`: 800 kbit/s in Lawicel's and CANable's tables (python-can maps 750 kbit/s to it).
    K800,
    /// `S8`: 1 Mbit/s.
    M1,
}

impl Bitrate {
    /// Every rate, `S0` first.
    pub const ALL: &'static [Bitrate] = &[
        Self::K10,
        Self::K20,
        Self::K50,
        Self::K100,
        Self::K125,
        Self::K250,
        Self::K500,
        Self::K800,
        Self::M1,
    ];

    /// The digit after `S`.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The rate for a digit 0..=8.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// The rate in bit/s.
    pub fn bits_per_second(self) -> u32 {
        match self {
            Self::K10 => 10_000,
            Self::K20 => 20_000,
            Self::K50 => 50_000,
            Self::K100 => 100_000,
            Self::K125 => 125_000,
            Self::K250 => 250_000,
            Self::K500 => 500_000,
            Self::K800 => 800_000,
            Self::M1 => 1_000_000,
        }
    }

    /// The rate with exactly this many bit/s, if it is one of the nine.
    pub fn from_bits_per_second(bps: u32) -> Option<Self> {
        Self::ALL
            .iter()
            .copied()
            .find(|b| b.bits_per_second() == bps)
    }
}

/// An adapter's serial number: 1 to [`MAX_SERIAL_LEN`] ASCII letters and digits.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SerialNumber(String);

impl SerialNumber {
    /// A serial number, or `None` if empty, too long, or not alphanumeric ASCII.
    pub fn new(text: &str) -> Option<Self> {
        let ok = (1..=MAX_SERIAL_LEN).contains(&text.len())
            && text.bytes().all(|b| b.is_ascii_alphanumeric());
        ok.then(|| Self(text.to_owned()))
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// The status register returned by `F` (Lawicel CAN232/CANUSB bit meanings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct StatusFlags(pub u8);

impl StatusFlags {
    /// Receive FIFO full.
    pub const RX_FIFO_FULL: u8 = 0x01;
    /// Transmit FIFO full.
    pub const TX_FIFO_FULL: u8 = 0x02;
    /// Error warning.
    pub const ERROR_WARNING: u8 = 0x04;
    /// Data overrun.
    pub const DATA_OVERRUN: u8 = 0x08;
    /// Error passive.
    pub const ERROR_PASSIVE: u8 = 0x20;
    /// Arbitration lost.
    pub const ARBITRATION_LOST: u8 = 0x40;
    /// Bus error.
    pub const BUS_ERROR: u8 = 0x80;

    /// Whether all bits of `mask` are set.
    pub fn contains(self, mask: u8) -> bool {
        self.0 & mask == mask
    }
}

/// A command from the host to the adapter.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// `O`: open the channel (send and receive).
    Open,
    /// `L`: open the channel listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `Sn`: set a standard bit rate (channel closed).
    Bitrate(Bitrate),
    /// `sxxyy`: set the SJA1000 bit-timing registers BTR0 and BTR1.
    Btr {
        /// BTR0.
        btr0: u8,
        /// BTR1.
        btr1: u8,
    },
    /// `t`/`T`/`r`/`R`: transmit a frame.
    Transmit(CanFrame),
    /// `V`: ask for the hardware and software version.
    Version,
    /// `N`: ask for the serial number.
    SerialNumber,
    /// `F`: ask for the status flags.
    StatusFlags,
    /// `Zn`: time-stamp received frames (`Z1`) or not (`Z0`).
    Timestamps(bool),
    /// A bare CR; hosts such as `slcand` send a few to flush the adapter's line buffer.
    Empty,
}

/// A message from the adapter to the host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Response {
    /// A lone CR: the last command succeeded.
    Ok,
    /// A lone BEL: the last command failed.
    Error,
    /// A frame received from the bus.
    Frame {
        /// The frame.
        frame: CanFrame,
        /// Milliseconds 0..60000 (rolling) when time stamps are on (`Z1`).
        timestamp_ms: Option<u16>,
    },
    /// `z`/`Z`: a standard/extended frame was queued for transmission.
    Transmitted {
        /// `Z` (extended) rather than `z`.
        extended: bool,
    },
    /// `Vhhss`: versions, two hex digits each (conventionally major and minor nibble).
    Version {
        /// Hardware version.
        hardware: u8,
        /// Software version.
        software: u8,
    },
    /// `N...`: serial number.
    SerialNumber(SerialNumber),
    /// `Fxx`: status flags.
    StatusFlags(StatusFlags),
}

/// Why one line is not a valid command or response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    /// The first character names no command or response this side understands.
    #[error("unknown message kind {0:?}")]
    UnknownKind(char),
    /// The line has the wrong length for its kind.
    #[error("line has {found} characters, expected {expected}")]
    BadLength {
        /// Characters expected (for frames: without a timestamp).
        expected: usize,
        /// Characters present.
        found: usize,
    },
    /// A character that should be a hex digit is not.
    #[error("column {0}: expected a hex digit")]
    NotHex(usize),
    /// A data length code that is not 0..=8.
    #[error("data length code {0:?} is not 0..=8")]
    BadDlc(char),
    /// An identifier too large for its format (`t800`, `T20000000`).
    #[error("identifier 0x{0:X} out of range for its format")]
    IdOutOfRange(u32),
    /// `S` with a digit other than 0..=8.
    #[error("bit rate code {0:?} is not 0..=8")]
    BadBitrate(char),
    /// Another argument out of range (the `Z` flag, a serial number character).
    #[error("column {0}: invalid argument")]
    BadArgument(usize),
    /// More than [`MAX_LINE`] bytes without a CR; the rest up to the next CR is skipped.
    #[error("line longer than {MAX_LINE} bytes")]
    LineTooLong,
    /// A partial line cut short by a BEL (host side).
    #[error("line cut off by an error (BEL) response")]
    CutOff,
}

/// A line that could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Malformed {
    /// Stream offset of the line's first byte.
    pub offset: u64,
    /// Bytes of the line seen (terminator excluded; for [`LineError::LineTooLong`], up to the
    /// point the decoder gave up).
    pub len: usize,
    /// What is wrong.
    pub error: LineError,
}

/// One decoder output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event<T> {
    /// A valid message.
    Decoded(T),
    /// A line that was not, skipped.
    Malformed(Malformed),
}

fn hex(line: &[u8], start: usize, n: usize) -> Result<u32, LineError> {
    let mut v = 0u32;
    for i in start..start + n {
        let d = line
            .get(i)
            .copied()
            .and_then(hex_digit)
            .ok_or(LineError::NotHex(i))?;
        v = (v << 4) | u32::from(d);
    }
    Ok(v)
}

fn exact(line: &[u8], expected: usize) -> Result<(), LineError> {
    if line.len() == expected {
        Ok(())
    } else {
        Err(LineError::BadLength {
            expected,
            found: line.len(),
        })
    }
}

/// Parses `t`/`T`/`r`/`R` lines; a 4-hex-digit timestamp may follow when `timestamps` is true.
fn parse_frame(line: &[u8], timestamps: bool) -> Result<(CanFrame, Option<u16>), LineError> {
    let (id_len, remote) = match line.first() {
        Some(b't') => (3, false),
        Some(b'T') => (8, false),
        Some(b'r') => (3, true),
        Some(b'R') => (8, true),
        Some(&k) => return Err(LineError::UnknownKind(char::from(k))),
        None => {
            return Err(LineError::BadLength {
                expected: 5,
                found: 0,
            });
        }
    };
    let header = 2 + id_len;
    if line.len() < header {
        return Err(LineError::BadLength {
            expected: header,
            found: line.len(),
        });
    }
    let raw = hex(line, 1, id_len)?;
    let id = if id_len == 3 {
        if raw > u32::from(MAX_STANDARD_ID) {
            return Err(LineError::IdOutOfRange(raw));
        }
        CanId::standard(raw as u16)
    } else {
        if raw > MAX_EXTENDED_ID {
            return Err(LineError::IdOutOfRange(raw));
        }
        CanId::extended(raw)
    }
    .map_err(|_| LineError::IdOutOfRange(raw))?;
    let dlc_char = line[1 + id_len];
    let dlc = match dlc_char {
        b'0'..=b'8' => dlc_char - b'0',
        _ => return Err(LineError::BadDlc(char::from(dlc_char))),
    };
    let body = header + if remote { 0 } else { 2 * usize::from(dlc) };
    let timestamp = if line.len() == body {
        None
    } else if timestamps && line.len() == body + 4 {
        Some(hex(line, body, 4)? as u16)
    } else {
        return Err(LineError::BadLength {
            expected: body,
            found: line.len(),
        });
    };
    let frame = if remote {
        CanFrame::remote(id, dlc)
    } else {
        let mut data = [0u8; MAX_DATA_LEN];
        for (i, byte) in data.iter_mut().take(usize::from(dlc)).enumerate() {
            *byte = hex(line, header + 2 * i, 2)? as u8;
        }
        CanFrame::new(id, &data[..usize::from(dlc)])
    }
    .map_err(|_| LineError::BadDlc(char::from(dlc_char)))?;
    Ok((frame, timestamp))
}

fn write_frame(frame: &CanFrame, out: &mut Vec<u8>) {
    use std::io::Write as _;
    // Writing into a Vec cannot fail.
    let _ = match (frame.id(), frame.is_remote()) {
        (CanId::Standard(id), false) => write!(out, "t{:03X}", id.get()),
        (CanId::Extended(id), false) => write!(out, "T{:08X}", id.get()),
        (CanId::Standard(id), true) => write!(out, "r{:03X}", id.get()),
        (CanId::Extended(id), true) => write!(out, "R{:08X}", id.get()),
    };
    out.push(b'0' + frame.dlc());
    for b in frame.data() {
        push_hex_byte(out, *b);
    }
}

fn push_hex_byte(out: &mut Vec<u8>, b: u8) {
    const DIGITS: &[u8; 16] = b"0123456789ABCDEF";
    out.push(DIGITS[usize::from(b >> 4)]);
    out.push(DIGITS[usize::from(b & 0xF)]);
}

impl Command {
    /// Appends the command's bytes, CR included.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Self::Open => out.push(b'O'),
            Self::ListenOnly => out.push(b'L'),
            Self::Close => out.push(b'C'),
            Self::Bitrate(b) => out.extend_from_slice(&[b'S', b'0' + b.code()]),
            Self::Btr { btr0, btr1 } => {
                out.push(b's');
                push_hex_byte(out, *btr0);
                push_hex_byte(out, *btr1);
            }
            Self::Transmit(frame) => write_frame(frame, out),
            Self::Version => out.push(b'V'),
            Self::SerialNumber => out.push(b'N'),
            Self::StatusFlags => out.push(b'F'),
            Self::Timestamps(on) => out.extend_from_slice(if *on { b"Z1" } else { b"Z0" }),
            Self::Empty => {}
        }
        out.push(CR);
    }

    /// The command's bytes, CR included.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(32);
        self.encode(&mut out);
        out
    }

    /// Parses one line (without its CR) as the adapter receives it.
    pub fn parse(line: &[u8]) -> Result<Self, LineError> {
        let Some(&kind) = line.first() else {
            return Ok(Self::Empty);
        };
        let single = |cmd: Self| exact(line, 1).map(|()| cmd);
        match kind {
            b'O' => single(Self::Open),
            b'L' => single(Self::ListenOnly),
            b'C' => single(Self::Close),
            b'V' => single(Self::Version),
            b'N' => single(Self::SerialNumber),
            b'F' => single(Self::StatusFlags),
            b'S' => {
                exact(line, 2)?;
                let c = line[1];
                c.checked_sub(b'0')
                    .and_then(Bitrate::from_code)
                    .map(Self::Bitrate)
                    .ok_or(LineError::BadBitrate(char::from(c)))
            }
            b's' => {
                exact(line, 5)?;
                Ok(Self::Btr {
                    btr0: hex(line, 1, 2)? as u8,
                    btr1: hex(line, 3, 2)? as u8,
                })
            }
            b'Z' => {
                exact(line, 2)?;
                match line[1] {
                    b'0' => Ok(Self::Timestamps(false)),
                    b'1' => Ok(Self::Timestamps(true)),
                    _ => Err(LineError::BadArgument(1)),
                }
            }
            b't' | b'T' | b'r' | b'R' => parse_frame(line, false).map(|(f, _)| Self::Transmit(f)),
            k => Err(LineError::UnknownKind(char::from(k))),
        }
    }
}

impl Response {
    /// Appends the response's bytes: a line ended by CR, or a lone BEL for [`Response::Error`].
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Self::Ok => {}
            Self::Error => {
                out.push(BEL);
                return;
            }
            Self::Frame {
                frame,
                timestamp_ms,
            } => {
                write_frame(frame, out);
                if let Some(t) = timestamp_ms {
                    push_hex_byte(out, (t >> 8) as u8);
                    push_hex_byte(out, (t & 0xFF) as u8);
                }
            }
            Self::Transmitted { extended } => out.push(if *extended { b'Z' } else { b'z' }),
            Self::Version { hardware, software } => {
                out.push(b'V');
                push_hex_byte(out, *hardware);
                push_hex_byte(out, *software);
            }
            Self::SerialNumber(s) => {
                out.push(b'N');
                out.extend_from_slice(s.as_str().as_bytes());
            }
            Self::StatusFlags(f) => {
                out.push(b'F');
                push_hex_byte(out, f.0);
            }
        }
        out.push(CR);
    }

    /// The response's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(32);
        self.encode(&mut out);
        out
    }

    /// Parses one CR-terminated line (without its CR) as the host receives it; an empty line is
    /// [`Response::Ok`]. BEL is not a line: [`HostDecoder`] reports it as [`Response::Error`].
    pub fn parse(line: &[u8]) -> Result<Self, LineError> {
        let Some(&kind) = line.first() else {
            return Ok(Self::Ok);
        };
        match kind {
            b't' | b'T' | b'r' | b'R' => {
                parse_frame(line, true).map(|(frame, timestamp_ms)| Self::Frame {
                    frame,
                    timestamp_ms,
                })
            }
            b'z' | b'Z' => exact(line, 1).map(|()| Self::Transmitted {
                extended: kind == b'Z',
            }),
            b'V' => {
                exact(line, 5)?;
                Ok(Self::Version {
                    hardware: hex(line, 1, 2)? as u8,
                    software: hex(line, 3, 2)? as u8,
                })
            }
            b'N' => {
                if let Some(i) = line[1..].iter().position(|b| !b.is_ascii_alphanumeric()) {
                    return Err(LineError::BadArgument(i + 1));
                }
                let expected = line.len().clamp(2, 1 + MAX_SERIAL_LEN);
                // Alphanumeric ASCII is valid UTF-8, so only the length can make this fail.
                std::str::from_utf8(&line[1..])
                    .ok()
                    .and_then(SerialNumber::new)
                    .map(Self::SerialNumber)
                    .ok_or(LineError::BadLength {
                        expected,
                        found: line.len(),
                    })
            }
            b'F' => {
                exact(line, 3)?;
                Ok(Self::StatusFlags(StatusFlags(hex(line, 1, 2)? as u8)))
            }
            k => Err(LineError::UnknownKind(char::from(k))),
        }
    }
}

impl fmt::Display for Command {
    /// The command as text, with the CR shown as `\r`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.to_bytes().escape_ascii())
    }
}

impl fmt::Display for Response {
    /// The response as text, with CR and BEL shown as `\r` and `\x07`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.to_bytes().escape_ascii())
    }
}

/// What the line splitter hands to a side's parser.
enum Piece<'a> {
    /// A line ended by CR, or on the host side by BEL (`bell`), which is a message of its own.
    Line {
        offset: u64,
        bytes: &'a [u8],
        bell: bool,
    },
    Fault(Malformed),
}

/// Splits a byte stream into CR-terminated lines with bounded buffering.
#[derive(Debug, Clone)]
struct Lines {
    buf: [u8; MAX_LINE],
    len: usize,
    /// Skipping an overlong line up to its CR.
    skipping: bool,
    /// BEL is a message of its own (host side) rather than a line byte (adapter side).
    bell_is_message: bool,
    /// Stream offset of `buf[0]`.
    start: u64,
    /// Stream offset of the next byte.
    pos: u64,
}

impl Lines {
    fn new(bell_is_message: bool) -> Self {
        Self {
            buf: [0; MAX_LINE],
            len: 0,
            skipping: false,
            bell_is_message,
            start: 0,
            pos: 0,
        }
    }

    fn feed(&mut self, bytes: &[u8], mut emit: impl FnMut(Piece<'_>)) {
        for &b in bytes {
            self.pos += 1;
            if self.skipping {
                if b == CR {
                    self.skipping = false;
                    self.len = 0;
                    self.start = self.pos;
                }
                continue;
            }
            match b {
                CR | BEL if b == CR || self.bell_is_message => {
                    emit(Piece::Line {
                        offset: self.start,
                        bytes: &self.buf[..self.len],
                        bell: b == BEL,
                    });
                    self.len = 0;
                    self.start = self.pos;
                }
                // A LF after a CR (CRLF line ends) belongs to no line.
                b'\n' if self.len == 0 => self.start = self.pos,
                _ if self.len == MAX_LINE => {
                    emit(Piece::Fault(Malformed {
                        offset: self.start,
                        len: MAX_LINE + 1,
                        error: LineError::LineTooLong,
                    }));
                    self.skipping = true;
                }
                _ => {
                    self.buf[self.len] = b;
                    self.len += 1;
                }
            }
        }
    }

    fn pending(&self) -> usize {
        self.len
    }

    fn discard_partial(&mut self) {
        self.len = 0;
        self.skipping = false;
        self.start = self.pos;
    }
}

/// Decodes an adapter's output as the host (daemon) receives it.
#[derive(Debug, Clone)]
pub struct HostDecoder {
    lines: Lines,
}

impl Default for HostDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl HostDecoder {
    /// A decoder at stream offset 0.
    pub fn new() -> Self {
        Self {
            lines: Lines::new(true),
        }
    }

    /// Feeds bytes in any split; appends the events they complete to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<Event<Response>>) {
        self.lines.feed(bytes, |piece| match piece {
            Piece::Line {
                offset,
                bytes,
                bell: true,
            } => {
                if !bytes.is_empty() {
                    out.push(Event::Malformed(Malformed {
                        offset,
                        len: bytes.len(),
                        error: LineError::CutOff,
                    }));
                }
                out.push(Event::Decoded(Response::Error));
            }
            Piece::Line { offset, bytes, .. } => out.push(match Response::parse(bytes) {
                Ok(r) => Event::Decoded(r),
                Err(error) => Event::Malformed(Malformed {
                    offset,
                    len: bytes.len(),
                    error,
                }),
            }),
            Piece::Fault(m) => out.push(Event::Malformed(m)),
        });
    }

    /// Bytes of an unfinished line held back (at most [`MAX_LINE`]).
    pub fn pending(&self) -> usize {
        self.lines.pending()
    }

    /// Total bytes fed so far.
    pub fn position(&self) -> u64 {
        self.lines.pos
    }

    /// Drops an unfinished line, for a host that has just thrown away the input that would
    /// have finished it (a serial port's buffer cleared before a command): the next bytes
    /// start a line of their own instead of ending an unrelated one, which would make the
    /// adapter's answer to the command unreadable. Offsets go on counting from where they were.
    pub fn discard_partial(&mut self) {
        self.lines.discard_partial();
    }
}

/// Decodes the host's commands as an adapter (the simulator) receives them.
#[derive(Debug, Clone)]
pub struct AdapterDecoder {
    lines: Lines,
}

impl Default for AdapterDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl AdapterDecoder {
    /// A decoder at stream offset 0.
    pub fn new() -> Self {
        Self {
            lines: Lines::new(false),
        }
    }

    /// Feeds bytes in any split; appends the events they complete to `out`.
    ///
    /// A real adapter answers a malformed line with BEL; so should a simulated one.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<Event<Command>>) {
        // BEL is an ordinary line byte here (bell_is_message is false), so every line ends in CR.
        self.lines.feed(bytes, |piece| {
            out.push(match piece {
                Piece::Line { offset, bytes, .. } => match Command::parse(bytes) {
                    Ok(c) => Event::Decoded(c),
                    Err(error) => Event::Malformed(Malformed {
                        offset,
                        len: bytes.len(),
                        error,
                    }),
                },
                Piece::Fault(m) => Event::Malformed(m),
            })
        });
    }

    /// Bytes of an unfinished line held back (at most [`MAX_LINE`]).
    pub fn pending(&self) -> usize {
        self.lines.pending()
    }

    /// Total bytes fed so far.
    pub fn position(&self) -> u64 {
        self.lines.pos
    }
}
