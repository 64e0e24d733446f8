//! The status byte every reply ends with, B2 error entries, and device rejections, each
//! classified as harmless, retryable or fatal.

use std::num::NonZeroU8;

/// What a driver should do about a device condition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Disposition {
    /// Nothing is wrong enough to act on.
    Ok,
    /// Retrying (resending, or re-initialising the device) can succeed.
    Retry,
    /// Retrying the same thing will not help; report it.
    Fatal,
}

/// Error level, status-byte bits 0-2 (TL Table 8-1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ErrorLevel {
    /// 0: no error.
    NoError,
    /// 1: information (real LMS200 units report this while streaming normally).
    Info,
    /// 2: warning.
    Warning,
    /// 3: error.
    Error,
    /// 4: fatal error.
    Fatal,
    /// 5..=7: not defined by the listing.
    Undefined(u8),
}

impl ErrorLevel {
    /// From the 3-bit level.
    #[must_use]
    pub fn from_bits(bits: u8) -> Self {
        match bits & 7 {
            0 => Self::NoError,
            1 => Self::Info,
            2 => Self::Warning,
            3 => Self::Error,
            4 => Self::Fatal,
            b => Self::Undefined(b),
        }
    }

    /// Info and warning do not stop measuring; an error may clear after a reset; a fatal
    /// error or an undefined level (which no documented firmware sends) is not retried.
    #[must_use]
    pub fn disposition(self) -> Disposition {
        match self {
            Self::NoError | Self::Info | Self::Warning => Disposition::Ok,
            Self::Error => Disposition::Retry,
            Self::Fatal | Self::Undefined(_) => Disposition::Fatal,
        }
    }

    /// True when a reset and retry may clear the condition.
    #[must_use]
    pub fn is_retryable(self) -> bool {
        self.disposition() == Disposition::Retry
    }

    /// True when the condition will not clear by retrying.
    #[must_use]
    pub fn is_fatal(self) -> bool {
        self.disposition() == Disposition::Fatal
    }

    /// Lower-case name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::NoError => "no error",
            Self::Info => "info",
            Self::Warning => "warning",
            Self::Error => "error",
            Self::Fatal => "fatal",
            Self::Undefined(_) => "undefined",
        }
    }
}

/// Data source, status-byte bits 3-4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataSource {
    /// 10b: an "LMS type 6" (all LMS2xx standard devices).
    LmsType6,
    /// 11b: a special device.
    SpecialDevice,
    /// 00b or 01b: reserved.
    Reserved(u8),
}

/// The status byte at the end of every reply (TL §8.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StatusByte(pub u8);

impl StatusByte {
    /// The value a healthy LMS2xx sends: type-6 data source, no error.
    pub const OK: Self = Self(0x10);

    /// Error level (bits 0-2).
    #[must_use]
    pub fn error_level(self) -> ErrorLevel {
        ErrorLevel::from_bits(self.0)
    }

    /// Data source (bits 3-4).
    #[must_use]
    pub fn data_source(self) -> DataSource {
        match (self.0 >> 3) & 3 {
            2 => DataSource::LmsType6,
            3 => DataSource::SpecialDevice,
            b => DataSource::Reserved(b),
        }
    }

    /// Level of the RESTART input (bit 5).
    #[must_use]
    pub fn restart_input(self) -> bool {
        self.0 & 0x20 != 0
    }

    /// Implausible measured values (bit 6).
    #[must_use]
    pub fn implausible_values(self) -> bool {
        self.0 & 0x40 != 0
    }

    /// Front screen pollution (bit 7).
    #[must_use]
    pub fn pollution(self) -> bool {
        self.0 & 0x80 != 0
    }

    /// What the error level asks of a driver (see [`ErrorLevel::disposition`]).
    #[must_use]
    pub fn disposition(self) -> Disposition {
        self.error_level().disposition()
    }

    /// What the byte reports beyond normal operation, in bit order: an error level of warning
    /// or worse, implausible measured values, a polluted front screen. Empty for a healthy
    /// unit's 10h, and for 11h (info), which real LMS200 units send while streaming normally.
    #[must_use]
    pub fn conditions(self) -> Vec<Condition> {
        let mut out = Vec::new();
        match self.error_level() {
            ErrorLevel::NoError | ErrorLevel::Info => {}
            level => out.push(Condition::Level(level)),
        }
        if self.implausible_values() {
            out.push(Condition::ImplausibleValues);
        }
        if self.pollution() {
            out.push(Condition::Pollution);
        }
        out
    }
}

/// An abnormal condition a status byte reports ([`StatusByte::conditions`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Condition {
    /// Error level warning, error, fatal or undefined (bits 0-2).
    Level(ErrorLevel),
    /// Implausible measured values (bit 6).
    ImplausibleValues,
    /// Front screen pollution (bit 7): the window needs cleaning; ranges may be short or
    /// missing.
    Pollution,
}

impl std::fmt::Display for Condition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Level(ErrorLevel::Undefined(b)) => write!(f, "undefined error level {b}"),
            Self::Level(level) => write!(f, "error level {}", level.name()),
            Self::ImplausibleValues => f.write_str("implausible measured values"),
            Self::Pollution => f.write_str("front screen polluted"),
        }
    }
}

/// One entry of a B2 error reply: an error type byte and an error number.
///
/// The listing's error-number table is not in our reference, so numbers stay raw. The type's
/// low three bits are read with the status-byte level coding; this matches the real LMS200
/// capture, whose only current entry has type 01h while its status byte says "info".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorEntry {
    /// Error type byte as sent.
    pub error_type: u8,
    /// Error number as sent.
    pub number: u8,
}

impl ErrorEntry {
    /// Level of the entry (type bits 0-2).
    #[must_use]
    pub fn level(self) -> ErrorLevel {
        ErrorLevel::from_bits(self.error_type)
    }

    /// Classification by level.
    #[must_use]
    pub fn disposition(self) -> Disposition {
        self.level().disposition()
    }
}

/// A negative answer from the device to a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// NAK byte: the LMS saw a bad CRC. Resend after at least 30 ms.
    Nak,
    /// 92h: the request was logically invalid (unknown, wrong state or bad parameters).
    InvalidRequest,
    /// A0h with a non-zero code: mode change refused (wrong password or device fault).
    ModeChangeRefused(NonZeroU8),
    /// BBh with 00: variant change aborted, the previous variant stays active.
    VariantRefused,
    /// F7h with 00: configuration not accepted.
    ConfigRefused,
    /// E6h with 00: permanent-baud setting refused.
    PermanentBaudRefused,
}

impl Rejection {
    /// A NAK is a transmission error and is retried; every other rejection is the device's
    /// considered answer to that request, which a resend would only repeat.
    #[must_use]
    pub fn disposition(self) -> Disposition {
        match self {
            Self::Nak => Disposition::Retry,
            _ => Disposition::Fatal,
        }
    }

    /// True for rejections worth a resend.
    #[must_use]
    pub fn is_retryable(self) -> bool {
        self.disposition() == Disposition::Retry
    }

    /// True for rejections a resend would repeat.
    #[must_use]
    pub fn is_fatal(self) -> bool {
        self.disposition() == Disposition::Fatal
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conditions_name_what_is_abnormal_and_leave_info_alone() {
        assert_eq!(StatusByte(0x10).conditions(), []);
        assert_eq!(
            StatusByte(0x11).conditions(),
            [],
            "info is normal streaming"
        );
        assert_eq!(StatusByte(0x90).conditions(), [Condition::Pollution]);
        assert_eq!(
            StatusByte(0xD3).conditions(),
            [
                Condition::Level(ErrorLevel::Error),
                Condition::ImplausibleValues,
                Condition::Pollution
            ]
        );
        let words: Vec<String> = StatusByte(0xD2)
            .conditions()
            .iter()
            .map(ToString::to_string)
            .chain(
                StatusByte(0x17)
                    .conditions()
                    .iter()
                    .map(ToString::to_string),
            )
            .collect();
        assert_eq!(
            words,
            [
                "error level warning",
                "implausible measured values",
                "front screen polluted",
                "undefined error level 7"
            ]
        );
    }

    #[test]
    fn status_bytes_of_the_real_capture() {
        let s = StatusByte(0x10);
        assert_eq!(s.error_level(), ErrorLevel::NoError);
        assert_eq!(s.data_source(), DataSource::LmsType6);
        assert_eq!(s.disposition(), Disposition::Ok);
        let s = StatusByte(0x11);
        assert_eq!(s.error_level(), ErrorLevel::Info);
        assert!(!s.error_level().is_retryable() && !s.error_level().is_fatal());
        let s = StatusByte(0xF3);
        assert_eq!(s.error_level(), ErrorLevel::Error);
        assert!(s.error_level().is_retryable());
        assert!(s.pollution() && s.implausible_values() && s.restart_input());
        assert_eq!(s.data_source(), DataSource::LmsType6);
        assert_eq!(StatusByte(0x00).data_source(), DataSource::Reserved(0));
        assert_eq!(StatusByte(0x18).data_source(), DataSource::SpecialDevice);
        assert!(StatusByte(0x14).error_level().is_fatal());
        assert!(StatusByte(0x17).error_level().is_fatal());
    }

    #[test]
    fn rejections() {
        assert!(Rejection::Nak.is_retryable());
        assert!(Rejection::InvalidRequest.is_fatal());
        assert!(Rejection::VariantRefused.is_fatal());
    }
}
