//! Requests: the host encodes [`Request`]; a device decodes [`DeviceRequest`].
//!
//! # Why the host cannot send 66h
//!
//! Command 66h makes a baud rate permanent, which can leave a unit unreachable at 9600 after
//! power-up (reference §8 item 6). [`Request`], the only type with a request encoder, has no
//! variant for it, and the crate has no public way to frame arbitrary command bytes (the raw
//! frame writer is crate-private; [`UnknownReply`](super::UnknownReply) can only hold codes of
//! 80h and above). 66h exists only as [`DeviceRequest::PermanentBaud`], on the decoding side, so
//! a simulator can recognise it. [`DeviceRequest`] has no encoder, so this does not compile:
//!
//! ```compile_fail,E0599
//! use tiltscan_protocol::sick::{DeviceRequest, PermanentBaud};
//! let mut wire = Vec::new();
//! DeviceRequest::PermanentBaud(PermanentBaud::KeepConfigured).encode(0x00, &mut wire);
//! ```
//!
//! and neither does this, since `Request` has no such variant:
//!
//! ```compile_fail,E0599
//! use tiltscan_protocol::sick::{PermanentBaud, Request};
//! let r = Request::PermanentBaud(PermanentBaud::KeepConfigured);
//! ```
//!
//! while the ordinary path does:
//!
//! ```
//! use tiltscan_protocol::sick::Request;
//! let mut wire = Vec::new();
//! Request::RequestStatus.encode(0x00, &mut wire).unwrap();
//! assert_eq!(wire, [0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12]);
//! ```

use super::frame::{Frame, REPLY_ADDRESS_BIT, write_frame};
use super::{ConfigBlock, SickError};

/// The password for installation mode (8 ASCII bytes; factory value `SICK_LMS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Password(pub [u8; 8]);

impl Password {
    /// The factory password `SICK_LMS`.
    pub const FACTORY: Self = Self(*b"SICK_LMS");
}

/// Serial line rates of the LMS2xx.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BaudRate {
    /// 9600 Bd (power-on default).
    B9600,
    /// 19200 Bd.
    B19200,
    /// 38400 Bd.
    B38400,
    /// 500000 Bd (RS-422 only).
    B500k,
}

impl BaudRate {
    /// All rates, slowest first.
    pub const ALL: [Self; 4] = [Self::B9600, Self::B19200, Self::B38400, Self::B500k];

    /// Bits per second.
    #[must_use]
    pub fn bits_per_second(self) -> u32 {
        match self {
            Self::B9600 => 9600,
            Self::B19200 => 19_200,
            Self::B38400 => 38_400,
            Self::B500k => 500_000,
        }
    }

    /// The rate of exactly this many bit/s, if the LMS2xx has it.
    #[must_use]
    pub fn from_bits_per_second(bps: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.bits_per_second() == bps)
    }

    /// The 20h sub-mode that selects this rate.
    #[must_use]
    pub fn mode_code(self) -> u8 {
        match self {
            Self::B9600 => 0x42,
            Self::B19200 => 0x41,
            Self::B38400 => 0x40,
            Self::B500k => 0x48,
        }
    }

    /// The rate a 20h sub-mode selects.
    #[must_use]
    pub fn from_mode_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.mode_code() == code)
    }

    /// The rate word of a B1 status reply (bytes 116-117).
    #[must_use]
    pub fn status_word(self) -> u16 {
        match self {
            Self::B9600 => 0x8067,
            Self::B19200 => 0x8033,
            Self::B38400 => 0x8019,
            Self::B500k => 0x8001,
        }
    }

    /// The rate a B1 rate word names.
    #[must_use]
    pub fn from_status_word(word: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.status_word() == word)
    }
}

/// Operating modes of command 20h (other than the baud sub-modes, see [`Request::SetBaud`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OperatingMode {
    /// 00h + password: installation mode (needed before 77h).
    Installation(Password),
    /// 10h: diagnostic mode.
    Diagnostic,
    /// 24h: continuous output of all values (B0 stream).
    Continuous,
    /// 25h: values on request only (default; stops streaming).
    OnRequest,
    /// 2Ah: continuous interlaced partial scans.
    ContinuousPartial,
    /// 30h + password: test the installation password.
    TestPassword(Password),
}

impl OperatingMode {
    /// The mode byte after 20h.
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Self::Installation(_) => 0x00,
            Self::Diagnostic => 0x10,
            Self::Continuous => 0x24,
            Self::OnRequest => 0x25,
            Self::ContinuousPartial => 0x2A,
            Self::TestPassword(_) => 0x30,
        }
    }
}

/// What command 30h asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ValuesRequest {
    /// 01h: one scan, all values (same record as mode 24h).
    All,
    /// 08h: one interlaced partial scan (same record as mode 2Ah).
    Partial,
}

/// Scan angle of the variant (3Bh).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScanAngle {
    /// 100° (40°..140° of the 180° frame).
    Deg100,
    /// 180°.
    Deg180,
}

impl ScanAngle {
    /// Degrees.
    #[must_use]
    pub fn degrees(self) -> u16 {
        match self {
            Self::Deg100 => 100,
            Self::Deg180 => 180,
        }
    }

    /// From degrees (100 or 180).
    #[must_use]
    pub fn from_degrees(d: u16) -> Option<Self> {
        match d {
            100 => Some(Self::Deg100),
            180 => Some(Self::Deg180),
            _ => None,
        }
    }
}

/// Angular resolution of the variant (3Bh).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Resolution {
    /// 1°.
    Deg1,
    /// 0.5°.
    Deg0_5,
    /// 0.25°.
    Deg0_25,
}

impl Resolution {
    /// Hundredths of a degree (100, 50, 25).
    #[must_use]
    pub fn centidegrees(self) -> u16 {
        match self {
            Self::Deg1 => 100,
            Self::Deg0_5 => 50,
            Self::Deg0_25 => 25,
        }
    }

    /// From hundredths of a degree.
    #[must_use]
    pub fn from_centidegrees(c: u16) -> Option<Self> {
        match c {
            100 => Some(Self::Deg1),
            50 => Some(Self::Deg0_5),
            25 => Some(Self::Deg0_25),
            _ => None,
        }
    }
}

/// A scan variant: angle and resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Variant {
    /// Scan angle.
    pub angle: ScanAngle,
    /// Angular resolution.
    pub resolution: Resolution,
}

impl Variant {
    /// Values per complete (non-interlaced) scan, or `None` for 180°/0.25°, which the LMS
    /// only delivers as interlaced partial scans.
    #[must_use]
    pub fn value_count(self) -> Option<u16> {
        let count =
            u32::from(self.angle.degrees()) * 100 / u32::from(self.resolution.centidegrees()) + 1;
        (count <= 401).then_some(count as u16)
    }
}

/// A request the host may send. Encoding is the only way this crate puts a request on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Request {
    /// 10h: software reset (answered by 91h, then the 90h power-on string).
    Reset,
    /// 20h: change operating mode.
    SetMode(OperatingMode),
    /// 20h 40h/41h/42h/48h: change the baud rate (until power-off; the A0 comes at the old rate).
    SetBaud(BaudRate),
    /// 30h: request measured values.
    RequestValues(ValuesRequest),
    /// 31h: request the B1 status block.
    RequestStatus,
    /// 32h: request the B2 error list.
    RequestErrors,
    /// 3Ah: request the BA type string.
    RequestType,
    /// 3Bh: switch scan variant.
    SetVariant(Variant),
    /// 74h: read the configuration block.
    ReadConfig,
    /// 77h: write the configuration block (installation mode only; an EEPROM cycle).
    WriteConfig(ConfigBlock),
}

impl Request {
    /// The command byte.
    #[must_use]
    pub fn code(&self) -> u8 {
        match self {
            Self::Reset => 0x10,
            Self::SetMode(_) | Self::SetBaud(_) => 0x20,
            Self::RequestValues(_) => 0x30,
            Self::RequestStatus => 0x31,
            Self::RequestErrors => 0x32,
            Self::RequestType => 0x3A,
            Self::SetVariant(_) => 0x3B,
            Self::ReadConfig => 0x74,
            Self::WriteConfig(_) => 0x77,
        }
    }

    /// The reply code a successful request gets (91h for reset, then 90h follows).
    #[must_use]
    pub fn reply_code(&self) -> u8 {
        match self {
            Self::Reset => 0x91,
            other => other.code() | 0x80,
        }
    }

    /// The payload: command byte and data.
    #[must_use]
    pub fn payload(&self) -> Vec<u8> {
        let mut p = vec![self.code()];
        match self {
            Self::Reset
            | Self::RequestStatus
            | Self::RequestErrors
            | Self::RequestType
            | Self::ReadConfig => {}
            Self::SetMode(mode) => {
                p.push(mode.code());
                if let OperatingMode::Installation(pw) | OperatingMode::TestPassword(pw) = mode {
                    p.extend_from_slice(&pw.0);
                }
            }
            Self::SetBaud(b) => p.push(b.mode_code()),
            Self::RequestValues(ValuesRequest::All) => p.push(0x01),
            Self::RequestValues(ValuesRequest::Partial) => p.push(0x08),
            Self::SetVariant(v) => {
                p.extend_from_slice(&v.angle.degrees().to_le_bytes());
                p.extend_from_slice(&v.resolution.centidegrees().to_le_bytes());
            }
            Self::WriteConfig(c) => c.encode(&mut p),
        }
        p
    }

    /// Appends the framed request for the LMS at `address` (0x00 broadcast, 0x01..=0x7F).
    pub fn encode(&self, address: u8, out: &mut Vec<u8>) -> Result<(), SickError> {
        if address & REPLY_ADDRESS_BIT != 0 {
            return Err(SickError::BadAddress {
                address,
                direction: "request",
            });
        }
        write_frame(address, &self.payload(), out)
    }

    /// The framed request as a new buffer.
    pub fn to_bytes(&self, address: u8) -> Result<Vec<u8>, SickError> {
        let mut out = Vec::new();
        self.encode(address, &mut out)?;
        Ok(out)
    }

    /// Short human name of the request.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Reset => "reset",
            Self::SetMode(OperatingMode::Installation(_)) => "installation mode",
            Self::SetMode(OperatingMode::Diagnostic) => "diagnostic mode",
            Self::SetMode(OperatingMode::Continuous) => "continuous output",
            Self::SetMode(OperatingMode::OnRequest) => "values on request",
            Self::SetMode(OperatingMode::ContinuousPartial) => "continuous partial scans",
            Self::SetMode(OperatingMode::TestPassword(_)) => "test password",
            Self::SetBaud(_) => "set baud rate",
            Self::RequestValues(_) => "request measured values",
            Self::RequestStatus => "request status",
            Self::RequestErrors => "request errors",
            Self::RequestType => "request type",
            Self::SetVariant(_) => "set variant",
            Self::ReadConfig => "read configuration",
            Self::WriteConfig(_) => "write configuration",
        }
    }
}

/// Settings of command 66h (permanent baud rate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PermanentBaud {
    /// 00h: back to 9600 Bd at power-on.
    PowerOn9600,
    /// 01h: keep the configured rate across power cycles.
    KeepConfigured,
    /// 02h: "keep type" (listing wording).
    KeepType,
}

impl PermanentBaud {
    /// The data byte after 66h.
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Self::PowerOn9600 => 0,
            Self::KeepConfigured => 1,
            Self::KeepType => 2,
        }
    }

    /// From the data byte.
    #[must_use]
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::PowerOn9600),
            1 => Some(Self::KeepConfigured),
            2 => Some(Self::KeepType),
            _ => None,
        }
    }
}

/// A request as a device (the simulator) receives it: any host [`Request`], or 66h.
///
/// Decode-only on purpose; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceRequest {
    /// A request the host API can send.
    Host(Request),
    /// 66h: make a baud rate permanent. The host API cannot send this.
    PermanentBaud(PermanentBaud),
}

impl DeviceRequest {
    /// Decodes a request frame (the address is the frame's; check it against your own).
    pub fn from_frame(frame: &Frame<'_>) -> Result<Self, SickError> {
        if frame.is_reply() {
            return Err(SickError::BadAddress {
                address: frame.address(),
                direction: "request",
            });
        }
        Self::decode(frame.payload())
    }

    /// Decodes a request payload (command byte and data).
    pub fn decode(payload: &[u8]) -> Result<Self, SickError> {
        let Some((&code, data)) = payload.split_first() else {
            return Err(SickError::EmptyPayload);
        };
        let bad_len = |expected| SickError::BadDataLength {
            code,
            len: data.len(),
            expected,
        };
        let none = |r: Request| {
            if data.is_empty() {
                Ok(Self::Host(r))
            } else {
                Err(bad_len("none"))
            }
        };
        let one = || match data {
            [b] => Ok(*b),
            _ => Err(bad_len("1")),
        };
        let field = |field: &'static str, value: u32| SickError::BadField { code, field, value };
        match code {
            0x10 => none(Request::Reset),
            0x31 => none(Request::RequestStatus),
            0x32 => none(Request::RequestErrors),
            0x3A => none(Request::RequestType),
            0x74 => none(Request::ReadConfig),
            0x20 => {
                let Some((&mode, rest)) = data.split_first() else {
                    return Err(bad_len("mode byte (+ 8-byte password)"));
                };
                let password = || -> Result<Password, SickError> {
                    rest.try_into()
                        .map(Password)
                        .map_err(|_| bad_len("mode byte + 8-byte password"))
                };
                let no_more = |m: Request| {
                    if rest.is_empty() {
                        Ok(Self::Host(m))
                    } else {
                        Err(bad_len("1"))
                    }
                };
                match mode {
                    0x00 => Ok(Self::Host(Request::SetMode(OperatingMode::Installation(
                        password()?,
                    )))),
                    0x30 => Ok(Self::Host(Request::SetMode(OperatingMode::TestPassword(
                        password()?,
                    )))),
                    0x10 => no_more(Request::SetMode(OperatingMode::Diagnostic)),
                    0x24 => no_more(Request::SetMode(OperatingMode::Continuous)),
                    0x25 => no_more(Request::SetMode(OperatingMode::OnRequest)),
                    0x2A => no_more(Request::SetMode(OperatingMode::ContinuousPartial)),
                    m => match BaudRate::from_mode_code(m) {
                        Some(b) => no_more(Request::SetBaud(b)),
                        None => Err(field("operating mode", m.into())),
                    },
                }
            }
            0x30 => match one()? {
                0x01 => Ok(Self::Host(Request::RequestValues(ValuesRequest::All))),
                0x08 => Ok(Self::Host(Request::RequestValues(ValuesRequest::Partial))),
                m => Err(field("values mode", m.into())),
            },
            0x3B => {
                let [a0, a1, r0, r1] = data else {
                    return Err(bad_len("4"));
                };
                let angle = u16::from_le_bytes([*a0, *a1]);
                let res = u16::from_le_bytes([*r0, *r1]);
                Ok(Self::Host(Request::SetVariant(Variant {
                    angle: ScanAngle::from_degrees(angle).ok_or(field("angle", angle.into()))?,
                    resolution: Resolution::from_centidegrees(res)
                        .ok_or(field("resolution", res.into()))?,
                })))
            }
            0x77 => Ok(Self::Host(Request::WriteConfig(ConfigBlock::decode(
                code, data,
            )?))),
            0x66 => {
                let x = one()?;
                PermanentBaud::from_code(x)
                    .map(Self::PermanentBaud)
                    .ok_or(field("permanent baud", x.into()))
            }
            _ => Err(SickError::UnknownRequest { code }),
        }
    }

    /// The command byte.
    #[must_use]
    pub fn code(&self) -> u8 {
        match self {
            Self::Host(r) => r.code(),
            Self::PermanentBaud(_) => 0x66,
        }
    }
}
