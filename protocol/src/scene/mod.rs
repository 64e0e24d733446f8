//! Scene files: one sweep of the hinge, every scan exactly as the scanner sent it.
//!
//! ```text
//! file   = magic version record*
//! magic  = 89 'T' 'S' 'C' 'N' 0D 0A 1A          (8 bytes; catches text-mode and 7-bit damage)
//! version= major:u16le minor:u16le
//! record = len:u32le kind:u8 payload[len-1] crc:u32le
//! ```
//!
//! `len` counts the kind byte and the payload; `crc` is CRC-32 (IEEE) over `len`, `kind` and
//! the payload, so a damaged length field is caught as surely as a damaged payload. Payloads are
//! [postcard](https://docs.rs/postcard)-encoded serde structs: one [`SceneHeader`] first, one
//! [`ScanRecord`] per scan, and one [`SceneFooter`] when the scene was closed. A file without a
//! footer, or whose footer says it was interrupted, is incomplete.
//!
//! Versioning: a reader refuses a file of a newer *major* version. A newer *minor* version may add
//! record kinds, which this reader skips after checking their CRC.
//!
//! The writer appends whole records and nothing else, so a file cut at any byte reads back as
//! the records before the cut plus a [`Tail::Truncated`] naming the offset. A file cut inside
//! its header, or whose first blocks a power cut lost, is told from a file of other content by
//! [`SceneReader::open`] ([`HeaderDamage`]). The policy that makes files crash-safe on disk
//! (write `.partial`, fsync, rename, fsync the directory) is the daemon's; this module only
//! defines the bytes.

pub mod geometry;

use std::collections::BTreeMap;
use std::fmt;
use std::io::{self, Read, Write};

use serde::{Deserialize, Serialize};

pub use geometry::{Calibration, Ray, ScanField};

/// The 8 bytes every scene file starts with.
pub const MAGIC: [u8; 8] = [0x89, b'T', b'S', b'C', b'N', 0x0D, 0x0A, 0x1A];
/// The major format version this crate writes; readers refuse newer ones.
pub const VERSION_MAJOR: u16 = 1;
/// The minor format version this crate writes.
pub const VERSION_MINOR: u16 = 0;
/// The largest record accepted (kind byte plus payload). A scan of 401 values is about 1 KiB;
/// the bound keeps a corrupt length from allocating gigabytes.
pub const MAX_RECORD_LEN: u32 = 1 << 22;

const KIND_HEADER: u8 = 1;
const KIND_SCAN: u8 = 2;
const KIND_FOOTER: u8 = 3;
const PREAMBLE_LEN: u64 = 12;

/// The unit of the scanner's range values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RangeUnit {
    /// Centimetres (the LMS291's default).
    Centimetre,
    /// Millimetres.
    Millimetre,
}

impl RangeUnit {
    /// Metres per raw unit.
    pub fn metres(self) -> f64 {
        match self {
            Self::Centimetre => 0.01,
            Self::Millimetre => 0.001,
        }
    }
}

/// How the hinge moved during the capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Strategy {
    /// Move to each pitch, wait until still, take the next complete scan.
    StepAndScan,
    /// Sweep at constant velocity; each scan's pitch is interpolated from polled hinge samples.
    ContinuousSweep,
}

/// What the scanner said about itself when the scene began.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScannerInfo {
    /// The type string of the scanner (reply BA), e.g. `LMS291;S05...`.
    pub type_string: String,
    /// The configured variant's field (angle and resolution).
    pub field: ScanField,
    /// The configured range unit.
    pub units: RangeUnit,
    /// The measuring mode (configuration block D code, e.g. `0x00`), which says how to split a
    /// raw value into distance and flag bits.
    pub measuring_mode: u8,
    /// The serial line rate used, in baud.
    pub baud: u32,
    /// Whether the scanner streamed interlaced partial scans.
    pub interlaced: bool,
    /// The period of one mirror turn, in nanoseconds (13.32 ms on the LMS2xx).
    pub mirror_turn_ns: u64,
}

/// What the hinge module said about itself when the scene began.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HingeInfo {
    /// The module's CAN id (1..=31).
    pub module_id: u8,
    /// Firmware or type description, as far as the module reports it.
    pub description: String,
    /// The module's lower soft limit, in radians.
    pub min_rad: f64,
    /// The module's upper soft limit, in radians.
    pub max_rad: f64,
}

/// The capture settings that produced the scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CaptureSettings {
    /// Step-and-scan or continuous sweep.
    pub strategy: Strategy,
    /// The first pitch of the sweep, in radians.
    pub pitch_from_rad: f64,
    /// The last pitch of the sweep, in radians.
    pub pitch_to_rad: f64,
    /// The pitch between consecutive scans, in radians.
    pub pitch_step_rad: f64,
}

/// The first record: everything needed to turn the scans into points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneHeader {
    /// The scene's number within its corpus.
    pub scene: u64,
    /// Wall-clock start, nanoseconds since the Unix epoch.
    pub started_wall_ns: u64,
    /// Monotonic-clock start, nanoseconds, on the same clock as the scan timestamps.
    pub started_monotonic_ns: u64,
    /// The scanner.
    pub scanner: ScannerInfo,
    /// The hinge.
    pub hinge: HingeInfo,
    /// The capture settings.
    pub capture: CaptureSettings,
    /// The rig geometry the points are computed with.
    pub calibration: Calibration,
    /// The program that wrote the file, e.g. `tiltscand 0.1.0`.
    pub software: String,
    /// Free-form notes (host name, operator, world file of a simulated capture, ...).
    pub notes: BTreeMap<String, String>,
}

/// One hinge position reading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PitchSample {
    /// When the reading arrived, monotonic nanoseconds.
    pub monotonic_ns: u64,
    /// The hinge position, radians (before [`Calibration::pitch_offset_rad`]).
    pub pitch_rad: f64,
}

/// One scan: the values of one measured-value telegram, exactly as sent, and its pitch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanRecord {
    /// The scan's index within the scene, from 0.
    pub sequence: u32,
    /// When the telegram's last byte arrived, monotonic nanoseconds.
    pub received_monotonic_ns: u64,
    /// When the last mirror turn of the scan ended (arrival minus transmission time),
    /// monotonic nanoseconds: the time the pitch is assigned for.
    pub acquired_monotonic_ns: u64,
    /// Wall-clock arrival, nanoseconds since the Unix epoch.
    pub wall_ns: u64,
    /// The pitch assigned to the scan, radians: the settled reading (step-and-scan) or the
    /// interpolation at `acquired_monotonic_ns` (continuous sweep).
    pub pitch_rad: f64,
    /// The hinge readings the pitch was derived from; a reader can re-interpolate per mirror
    /// turn with them.
    pub pitch_samples: Vec<PitchSample>,
    /// The angles the values belong to.
    pub field: ScanField,
    /// The range unit of the values.
    pub units: RangeUnit,
    /// The interlaced raster (0..=3) of a partial scan, `None` for a complete scan.
    pub partial: Option<u8>,
    /// The telegram's status byte.
    pub status: u8,
    /// The scanner's own scan and telegram counters, when real-time indices were enabled.
    pub scanner_counters: Option<[u8; 2]>,
    /// The raw 16-bit value words, distance and flag bits together, as the scanner sent them.
    pub ranges: Vec<u16>,
}

impl ScanRecord {
    /// The monotonic time at which value `index` was measured, to the resolution of mirror
    /// turns: merged scans (0.5°, 0.25°) hold values of 2 or 4 consecutive turns.
    pub fn value_time_ns(&self, index: u16, mirror_turn_ns: u64) -> u64 {
        let turns = u64::from(self.field.turns());
        let turn = u64::from(self.field.turn_of(index));
        let age = (turns - 1 - turn).saturating_mul(mirror_turn_ns);
        self.acquired_monotonic_ns.saturating_sub(age)
    }
}

/// How a scene ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum SceneOutcome {
    /// The sweep covered its whole pitch range.
    Complete,
    /// The sweep stopped early; the scans before it are valid.
    Interrupted {
        /// Why, in one line.
        reason: String,
    },
}

/// The last record, written when a scene is closed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneFooter {
    /// The number of scan records written.
    pub scans: u32,
    /// Wall-clock end, nanoseconds since the Unix epoch.
    pub ended_wall_ns: u64,
    /// Complete, or why not.
    pub outcome: SceneOutcome,
}

/// An error that makes a scene file unreadable as a whole.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The stream could not be read.
    #[error("read error at byte {offset}: {source}")]
    Io {
        /// Byte offset of the failed read.
        offset: u64,
        /// The underlying error.
        source: io::Error,
    },
    /// The file does not start with the scene magic.
    #[error("not a tiltscan scene file (it does not start with the scene file's magic bytes)")]
    BadMagic,
    /// The file is of a newer major version than this reader knows.
    #[error(
        "scene format version {major}.{minor} is newer than this reader ({VERSION_MAJOR}.x); \
         upgrade tiltscan"
    )]
    UnsupportedVersion {
        /// The file's major version.
        major: u16,
        /// The file's minor version.
        minor: u16,
    },
    /// The header record is missing, damaged, or not the first record.
    #[error("no valid header record at byte {offset}: {reason}")]
    BadHeader {
        /// Byte offset of the header record.
        offset: u64,
        /// What is wrong with it.
        reason: Truncation,
    },
}

/// Why reading stopped before the end of the stream.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Truncation {
    /// The stream ended inside a record.
    #[error("the file ends inside a record (torn write)")]
    Torn,
    /// A record's length field exceeds [`MAX_RECORD_LEN`] or is zero.
    #[error("record length {0} is out of range")]
    BadLength(u32),
    /// A record's CRC does not match.
    #[error("record checksum mismatch")]
    BadCrc,
    /// A record passed its CRC but its payload does not decode.
    #[error("record of kind {kind} does not decode: {detail}")]
    BadPayload {
        /// The record kind.
        kind: u8,
        /// The decoder's message.
        detail: String,
    },
    /// A record appears where the format does not allow it (a second header, a scan after
    /// the footer, ...).
    #[error("unexpected record of kind {0} here")]
    OutOfOrder(u8),
    /// The stream could not be read past this point.
    #[error("read error: {0}")]
    Io(String),
}

/// How the stream ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tail {
    /// At a record boundary.
    Clean,
    /// Reading stopped at `offset`: everything before it is intact, nothing after is used.
    Truncated {
        /// Byte offset of the first record that could not be used.
        offset: u64,
        /// Why.
        reason: Truncation,
    },
}

/// A scene read back from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The header.
    pub header: SceneHeader,
    /// The file's format version (major, minor).
    pub version: (u16, u16),
    /// Every intact scan, in order.
    pub scans: Vec<ScanRecord>,
    /// The footer, if the scene was closed.
    pub footer: Option<SceneFooter>,
    /// Whether the file ended cleanly.
    pub tail: Tail,
}

impl Scene {
    /// Whether the scene is whole: closed as complete, with every scan it says it has, and
    /// nothing damaged.
    pub fn is_complete(&self) -> bool {
        self.tail == Tail::Clean
            && self.footer.as_ref().is_some_and(|f| {
                f.outcome == SceneOutcome::Complete && f.scans as usize == self.scans.len()
            })
    }
}

/// A record of a scene file.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A scan.
    Scan(ScanRecord),
    /// The footer.
    Footer(SceneFooter),
}

/// Reads a scene file record by record, so a long scene need not be held in memory.
#[derive(Debug)]
pub struct SceneReader<R> {
    inner: R,
    offset: u64,
    header: SceneHeader,
    version: (u16, u16),
    footer_seen: bool,
    stopped: Option<Tail>,
}

/// Outcome of reading one raw record.
enum Raw {
    Record {
        kind: u8,
        payload: Vec<u8>,
        len: u64,
    },
    End,
}

fn read_exact_or_eof<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match r.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

fn read_raw<R: Read>(r: &mut R) -> Result<Raw, Truncation> {
    let io = |e: io::Error| Truncation::Io(e.to_string());
    let mut len_bytes = [0u8; 4];
    match read_exact_or_eof(r, &mut len_bytes).map_err(io)? {
        0 => return Ok(Raw::End),
        4 => {}
        _ => return Err(Truncation::Torn),
    }
    let len = u32::from_le_bytes(len_bytes);
    if len == 0 || len > MAX_RECORD_LEN {
        return Err(Truncation::BadLength(len));
    }
    // Read what is there, up to the record's end, rather than reserve `len` bytes first: a
    // damaged length word in a short file must not cost megabytes per record.
    let want = u64::from(len) + 4;
    // A scan record (under 2 KiB) in one allocation; a damaged word gets at most 16 KiB.
    let mut body = Vec::with_capacity(want.min(1 << 14) as usize);
    r.take(want).read_to_end(&mut body).map_err(io)?;
    if body.len() as u64 != want {
        return Err(Truncation::Torn);
    }
    let (content, crc_bytes) = body.split_at(len as usize);
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&len_bytes);
    hasher.update(content);
    let mut crc = [0u8; 4];
    crc.copy_from_slice(crc_bytes);
    if hasher.finalize() != u32::from_le_bytes(crc) {
        return Err(Truncation::BadCrc);
    }
    let kind = content[0];
    body.truncate(len as usize);
    body.remove(0);
    Ok(Raw::Record {
        kind,
        payload: body,
        len: 8 + u64::from(len),
    })
}

fn decode<'a, T: Deserialize<'a>>(kind: u8, payload: &'a [u8]) -> Result<T, Truncation> {
    match postcard::take_from_bytes::<T>(payload) {
        Ok((value, [])) => Ok(value),
        Ok((_, rest)) => Err(Truncation::BadPayload {
            kind,
            detail: format!("{} trailing bytes", rest.len()),
        }),
        Err(e) => Err(Truncation::BadPayload {
            kind,
            detail: e.to_string(),
        }),
    }
}

/// What kind of damage the start of a scene file shows when it holds no usable header, for the
/// kinds a crash or a full disk can leave there ([`SceneReader::open`] finds it). A start that
/// shows none of them (the file is of other content, of a newer version, or its header record
/// passes its checksum but does not decode or is of another kind, or it cannot be read) is no
/// crash's doing: [`HeaderError::damage`] is `None` for it.
///
/// Two families, which callers may treat differently:
///
/// - *Cut off* ([`HeaderDamage::is_cut_off`]): [`Empty`](HeaderDamage::Empty),
///   [`TornMagic`](HeaderDamage::TornMagic), [`TornVersion`](HeaderDamage::TornVersion),
///   [`TornRecord`](HeaderDamage::TornRecord). The file ends before its header does and holds
///   the first bytes of a header and nothing else: what a writer of this format leaves when it
///   is killed, or its disk fills up, as its scene starts ([`SceneWriter`] appends, one whole
///   record per write, so a file it wrote is always a prefix of what it meant to write).
/// - *Lost blocks*: [`Zeros`](HeaderDamage::Zeros), [`BadCrc`](HeaderDamage::BadCrc),
///   [`BadLength`](HeaderDamage::BadLength). The file is long enough but its first bytes are not
///   the ones written: what a power cut or a system crash can leave on a file system that kept
///   the file's size but not (all of) its data, which reads back as zero bytes or as stale
///   content. The same bytes can have other causes, too (a damaged card, another writer).
///
/// Deliberately not `#[non_exhaustive]`: every caller decides for each kind, and a new kind
/// must make each of them decide again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HeaderDamage {
    /// The file is empty: none of its writes reached the file.
    Empty,
    /// The file ends inside the magic bytes: it holds their first 1 to 7 bytes.
    TornMagic,
    /// The file ends inside the format version, after the whole magic.
    TornVersion,
    /// The file ends inside the header record (its length field, its payload or its checksum),
    /// after the whole preamble; the reader's [`Truncation::Torn`].
    TornRecord,
    /// The file holds only zero bytes (one or more): its first writes never reached the disk,
    /// where the file system had reserved blocks for them.
    Zeros,
    /// The header record does not match its checksum; the reader's [`Truncation::BadCrc`].
    BadCrc,
    /// The header record's length field is zero or above [`MAX_RECORD_LEN`] (a zeroed or stale
    /// block); the reader's [`Truncation::BadLength`], with the length found.
    BadLength(u32),
}

impl HeaderDamage {
    /// The kind of damage a header record shows when the reader stopped at it for `reason`,
    /// if it is one a crash can leave.
    fn of_record(reason: &Truncation) -> Option<Self> {
        match reason {
            Truncation::Torn => Some(Self::TornRecord),
            Truncation::BadCrc => Some(Self::BadCrc),
            Truncation::BadLength(len) => Some(Self::BadLength(*len)),
            Truncation::BadPayload { .. } | Truncation::OutOfOrder(_) | Truncation::Io(_) => None,
        }
    }

    /// Whether the file is cut off before the end of its header, holding the first bytes of
    /// one and nothing else: what a writer killed, or stopped by a full disk, as its scene
    /// starts leaves (the first family in [`HeaderDamage`]'s description).
    pub fn is_cut_off(self) -> bool {
        match self {
            Self::Empty | Self::TornMagic | Self::TornVersion | Self::TornRecord => true,
            Self::Zeros | Self::BadCrc | Self::BadLength(_) => false,
        }
    }

    /// The byte offset the damage is at: 0 for the kinds found at the magic, 8 for the version
    /// and 12 for the header record. The [`SceneError::BadHeader`] offset, for the kinds it
    /// reports.
    pub fn offset(self) -> u64 {
        match self {
            Self::Empty | Self::TornMagic | Self::Zeros => 0,
            Self::TornVersion => MAGIC.len() as u64,
            Self::TornRecord | Self::BadCrc | Self::BadLength(_) => PREAMBLE_LEN,
        }
    }
}

/// For the kinds found after the magic, the reader's reason, as in [`SceneError::BadHeader`]
/// ([`Truncation::Torn`]'s for the version, too).
impl fmt::Display for HeaderDamage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => f.write_str("the file is empty"),
            Self::TornMagic => f.write_str("the file ends inside its magic bytes (torn write)"),
            Self::Zeros => f.write_str("the file holds only zero bytes"),
            Self::TornVersion | Self::TornRecord => Truncation::Torn.fmt(f),
            Self::BadCrc => Truncation::BadCrc.fmt(f),
            Self::BadLength(len) => Truncation::BadLength(*len).fmt(f),
        }
    }
}

/// Why [`SceneReader::open`] found no usable header: the reader's error, and the kind of
/// damage the start of the file shows.
#[derive(Debug, thiserror::Error)]
#[error("{error}")]
#[non_exhaustive]
pub struct HeaderError {
    /// The error [`SceneReader::new`] returns for the same bytes.
    pub error: SceneError,
    /// The kind of damage, when it is one a crash or a full disk can leave; `None` for a file
    /// of other content, a newer version, a header record that passes its checksum but does
    /// not decode or is of another kind, or a read error.
    pub damage: Option<HeaderDamage>,
}

/// The magic, version and header record at the start of a stream.
struct Start {
    header: SceneHeader,
    version: (u16, u16),
    /// The header record's length in the file.
    len: u64,
}

/// Why a stream's start holds no usable header, as far as its preamble and header record tell.
enum NoStart {
    /// Damage a crash can leave, of this kind.
    Damaged(SceneError, HeaderDamage),
    /// Only zero bytes where the magic should be ([`SceneError::BadMagic`]):
    /// [`HeaderDamage::Zeros`] if the rest of the stream is zero bytes too, other content if not.
    ZeroMagic,
    /// Not a crash's doing.
    Other(SceneError),
}

/// Reads the magic, the version and the header record from the start of `inner`.
fn read_start<R: Read>(inner: &mut R) -> Result<Start, NoStart> {
    let mut pre = [0u8; PREAMBLE_LEN as usize];
    let got = read_exact_or_eof(inner, &mut pre)
        .map_err(|source| NoStart::Other(SceneError::Io { offset: 0, source }))?;
    let start = &pre[..got];
    if got < MAGIC.len() || pre[..8] != MAGIC {
        let damaged = |kind| NoStart::Damaged(SceneError::BadMagic, kind);
        return Err(if start.is_empty() {
            damaged(HeaderDamage::Empty)
        } else if got < MAGIC.len() && MAGIC.starts_with(start) {
            damaged(HeaderDamage::TornMagic)
        } else if start.iter().all(|&b| b == 0) {
            NoStart::ZeroMagic
        } else {
            NoStart::Other(SceneError::BadMagic)
        });
    }
    if got < pre.len() {
        return Err(NoStart::Damaged(
            SceneError::BadHeader {
                offset: 8,
                reason: Truncation::Torn,
            },
            HeaderDamage::TornVersion,
        ));
    }
    let major = u16::from_le_bytes([pre[8], pre[9]]);
    let minor = u16::from_le_bytes([pre[10], pre[11]]);
    if major > VERSION_MAJOR || major == 0 {
        return Err(NoStart::Other(SceneError::UnsupportedVersion {
            major,
            minor,
        }));
    }
    let bad = |reason: Truncation| {
        let damage = HeaderDamage::of_record(&reason);
        let error = SceneError::BadHeader {
            offset: PREAMBLE_LEN,
            reason,
        };
        match damage {
            Some(kind) => NoStart::Damaged(error, kind),
            None => NoStart::Other(error),
        }
    };
    let (header, len) = match read_raw(inner).map_err(bad)? {
        Raw::End => return Err(bad(Truncation::Torn)),
        Raw::Record { kind, payload, len } if kind == KIND_HEADER => {
            (decode::<SceneHeader>(kind, &payload).map_err(bad)?, len)
        }
        Raw::Record { kind, .. } => return Err(bad(Truncation::OutOfOrder(kind))),
    };
    Ok(Start {
        header,
        version: (major, minor),
        len,
    })
}

/// Whether the rest of `inner` is zero bytes only (or nothing); `false` when it cannot be read.
fn only_zeros<R: Read>(inner: &mut R) -> bool {
    let mut chunk = vec![0u8; 1 << 16];
    loop {
        match inner.read(&mut chunk) {
            Ok(0) => return true,
            Ok(n) if chunk[..n].iter().all(|&b| b == 0) => {}
            Ok(_) => return false,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(_) => return false,
        }
    }
}

impl<R: Read> SceneReader<R> {
    /// Reads the magic, version and header; fails only if there is no usable header.
    pub fn new(mut inner: R) -> Result<Self, SceneError> {
        match read_start(&mut inner) {
            Ok(start) => Ok(Self::started(inner, start)),
            Err(NoStart::Damaged(error, _) | NoStart::Other(error)) => Err(error),
            Err(NoStart::ZeroMagic) => Err(SceneError::BadMagic),
        }
    }

    /// [`SceneReader::new`], and when there is no usable header, also the kind of damage the
    /// start of the stream shows, if it is damage a crash or a full disk can leave
    /// ([`HeaderDamage`]; [`HeaderError::damage`]). The error is the one
    /// [`SceneReader::new`] returns.
    ///
    /// Reads what [`SceneReader::new`] reads (the preamble and the header record), and only
    /// when zero bytes stand where the magic should be, on until a byte that is not zero (or the
    /// end, for [`HeaderDamage::Zeros`]).
    pub fn open(mut inner: R) -> Result<Self, HeaderError> {
        match read_start(&mut inner) {
            Ok(start) => Ok(Self::started(inner, start)),
            Err(NoStart::Damaged(error, damage)) => Err(HeaderError {
                error,
                damage: Some(damage),
            }),
            Err(NoStart::ZeroMagic) => Err(HeaderError {
                error: SceneError::BadMagic,
                damage: only_zeros(&mut inner).then_some(HeaderDamage::Zeros),
            }),
            Err(NoStart::Other(error)) => Err(HeaderError {
                error,
                damage: None,
            }),
        }
    }

    fn started(inner: R, start: Start) -> Self {
        Self {
            inner,
            offset: PREAMBLE_LEN + start.len,
            header: start.header,
            version: start.version,
            footer_seen: false,
            stopped: None,
        }
    }

    /// The header.
    pub fn header(&self) -> &SceneHeader {
        &self.header
    }

    /// The file's format version (major, minor).
    pub fn version(&self) -> (u16, u16) {
        self.version
    }

    /// The next record, or `None` at the end; after the first damaged record it returns `None`
    /// and [`SceneReader::tail`] says where and why.
    pub fn next_record(&mut self) -> Option<Record> {
        while self.stopped.is_none() {
            let start = self.offset;
            let stop = |reason| Tail::Truncated {
                offset: start,
                reason,
            };
            let (kind, payload, len) = match read_raw(&mut self.inner) {
                Ok(Raw::End) => {
                    self.stopped = Some(Tail::Clean);
                    break;
                }
                Ok(Raw::Record { kind, payload, len }) => (kind, payload, len),
                Err(reason) => {
                    self.stopped = Some(stop(reason));
                    break;
                }
            };
            let record = match kind {
                KIND_HEADER => Err(Truncation::OutOfOrder(kind)),
                KIND_SCAN | KIND_FOOTER if self.footer_seen => Err(Truncation::OutOfOrder(kind)),
                KIND_SCAN => decode(kind, &payload).map(|s| Some(Record::Scan(s))),
                KIND_FOOTER => decode(kind, &payload).map(|f| Some(Record::Footer(f))),
                // A newer minor version's record kind: intact (its CRC held), so skip it.
                _ => Ok(None),
            };
            match record {
                Ok(found) => {
                    self.offset += len;
                    if let Some(rec) = found {
                        self.footer_seen |= matches!(rec, Record::Footer(_));
                        return Some(rec);
                    }
                }
                Err(reason) => self.stopped = Some(stop(reason)),
            }
        }
        None
    }

    /// How reading ended; `None` while records remain to be read.
    pub fn tail(&self) -> Option<&Tail> {
        self.stopped.as_ref()
    }

    /// The byte offset just past the last intact record.
    pub fn offset(&self) -> u64 {
        self.offset
    }
}

/// Reads a whole scene, keeping every intact scan even when the tail is torn or corrupt.
pub fn read_scene<R: Read>(inner: R) -> Result<Scene, SceneError> {
    let mut reader = SceneReader::new(inner)?;
    let mut scans = Vec::new();
    let mut footer = None;
    while let Some(record) = reader.next_record() {
        match record {
            Record::Scan(s) => scans.push(s),
            Record::Footer(f) => footer = Some(f),
        }
    }
    let tail = reader.tail().cloned().unwrap_or(Tail::Clean);
    Ok(Scene {
        header: reader.header,
        version: reader.version,
        scans,
        footer,
        tail,
    })
}

/// An error writing a scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneWriteError {
    /// The sink failed.
    #[error("write failed: {0}")]
    Io(#[from] io::Error),
    /// A record could not be encoded (it exceeded [`MAX_RECORD_LEN`], or serde failed).
    #[error("record does not encode: {0}")]
    Encode(String),
}

/// Appends a scene's records to any [`Write`]; each call writes whole records only.
///
/// The writer does not buffer: give it a `BufWriter` if records are small and frequent, and
/// flush/fsync the sink at the points the storage policy demands.
#[derive(Debug)]
pub struct SceneWriter<W: Write> {
    inner: W,
    scans: u32,
    buf: Vec<u8>,
}

impl<W: Write> SceneWriter<W> {
    /// Writes the magic, the version and the header.
    pub fn new(mut inner: W, header: &SceneHeader) -> Result<Self, SceneWriteError> {
        let mut pre = Vec::with_capacity(PREAMBLE_LEN as usize);
        pre.extend_from_slice(&MAGIC);
        pre.extend_from_slice(&VERSION_MAJOR.to_le_bytes());
        pre.extend_from_slice(&VERSION_MINOR.to_le_bytes());
        inner.write_all(&pre)?;
        let mut w = Self {
            inner,
            scans: 0,
            buf: Vec::new(),
        };
        w.record(KIND_HEADER, header)?;
        Ok(w)
    }

    /// Continues a scene whose first `scans` scan records are already in `inner`, which must be
    /// positioned at the record boundary after them (e.g. a file cut back to
    /// [`SceneReader::offset`]). Used to close a scene a crash left open.
    pub fn resume(inner: W, scans: u32) -> Self {
        Self {
            inner,
            scans,
            buf: Vec::new(),
        }
    }

    fn record<T: Serialize>(&mut self, kind: u8, value: &T) -> Result<(), SceneWriteError> {
        self.buf.clear();
        self.buf.extend_from_slice(&[0, 0, 0, 0, kind]);
        self.buf = postcard::to_extend(value, std::mem::take(&mut self.buf))
            .map_err(|e| SceneWriteError::Encode(e.to_string()))?;
        let len = u32::try_from(self.buf.len() - 4)
            .ok()
            .filter(|&l| l <= MAX_RECORD_LEN)
            .ok_or_else(|| {
                SceneWriteError::Encode(format!(
                    "record of {} bytes exceeds {MAX_RECORD_LEN}",
                    self.buf.len() - 4
                ))
            })?;
        self.buf[..4].copy_from_slice(&len.to_le_bytes());
        let crc = crc32fast::hash(&self.buf);
        self.buf.extend_from_slice(&crc.to_le_bytes());
        // One write_all per record: on a file opened for appending, a crash leaves at most
        // one torn record at the end, which the reader reports.
        self.inner.write_all(&self.buf)?;
        Ok(())
    }

    /// Appends one scan.
    pub fn write_scan(&mut self, scan: &ScanRecord) -> Result<(), SceneWriteError> {
        self.record(KIND_SCAN, scan)?;
        self.scans += 1;
        Ok(())
    }

    /// The number of scans written so far.
    pub fn scans(&self) -> u32 {
        self.scans
    }

    /// The sink, e.g. to flush or fsync it between records.
    pub fn get_mut(&mut self) -> &mut W {
        &mut self.inner
    }

    /// Writes the footer and flushes; returns the sink for the caller to sync and close.
    pub fn finish(
        mut self,
        ended_wall_ns: u64,
        outcome: SceneOutcome,
    ) -> Result<W, SceneWriteError> {
        let footer = SceneFooter {
            scans: self.scans,
            ended_wall_ns,
            outcome,
        };
        self.record(KIND_FOOTER, &footer)?;
        self.inner.flush()?;
        Ok(self.inner)
    }
}
