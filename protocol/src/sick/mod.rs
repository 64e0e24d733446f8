//! SICK LMS2xx serial telegrams (LMS291-S05 and family), both directions.
//!
//! - [`crc16`]: the LMS2xx checksum.
//! - [`Frame`]: one checked telegram (STX, address, length, payload, CRC).
//! - [`Deframer`]: sans-IO stream splitter yielding [`Event`]s (frames, ACK/NAK bytes, garbage,
//!   bad-CRC candidates) with stream offsets, independent of how the input is split.
//! - [`Request`]: what the host sends (encode); [`DeviceRequest`]: what a device receives
//!   (decode), the only place command 66h (permanent baud) exists.
//! - [`ReplyTelegram`] / [`Reply`]: what the device sends (encode) and the host decodes.
//! - [`MeasuredValues`], [`MeasuringMode`], [`Range`]: B0 data and per-mode value coding.
//! - [`StatusByte`], [`ErrorLevel`], [`Rejection`]: device conditions with a [`Disposition`].
//!
//! Spec: the project's `sick-lms2xx-protocol.md` notes on SICK's Telegram Listing (TL).

mod config;
mod crc;
mod deframer;
mod error;
mod frame;
mod reply;
mod request;
mod status;
mod values;

pub use config::{Availability, ConfigBlock, Contour};
pub use crc::crc16;
pub use deframer::{Deframer, Event};
pub use error::SickError;
pub use frame::{
    ACK, FRAME_OVERHEAD, Frame, MAX_FRAME_LEN, MAX_FRAME_LEN_WITH_INDICES, NAK, REPLY_ADDRESS_BIT,
    STX,
};
pub use reply::{
    ConfigWritten, DeviceText, ModeChange, PermanentBaudReply, Reply, ReplyTelegram, StatusReport,
    UnknownReply, VariantReply,
};
pub use request::{
    BaudRate, DeviceRequest, OperatingMode, Password, PermanentBaud, Request, Resolution,
    ScanAngle, ValuesRequest, Variant,
};
pub use status::{
    Condition, DataSource, Disposition, ErrorEntry, ErrorLevel, Rejection, StatusByte,
};
pub use values::{
    CountWord, MeasuredValues, Measurement, MeasuringMode, PartialScan, Range, RealTimeIndices,
    ScanInfo, Units, ValueFlags,
};
