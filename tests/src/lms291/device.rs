//! The telegram logic of the simulated LMS291-S05: requests in, replies and actions out.
//! No I/O and no clock; the task in `run` applies the actions with the right timing.

use std::num::NonZeroU8;

use tiltscan_protocol::sick::{
    BaudRate, ConfigBlock, ConfigWritten, DeviceRequest, DeviceText, MeasuringMode, ModeChange,
    OperatingMode, Password, PermanentBaudReply, Reply, ReplyTelegram, Resolution, ScanAngle,
    StatusByte, StatusReport, ValuesRequest, Variant,
};

use super::measure::supports_mode;

/// The type string (BA reply and 90 power-on string); sicktoolbox and April identify the model
/// by its `LMS291;S05` prefix. The tail of a real unit's string is not public (reference §4.5).
pub const TYPE_STRING: &str = "LMS291;S05001;X01.27 ";

/// What the device streams or waits in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// 00h: installation mode (configuration writes allowed).
    Installation,
    /// 10h: diagnostic mode.
    Diagnostic,
    /// 24h: continuous output of complete scans.
    Continuous,
    /// 25h: values on request only (power-on default).
    OnRequest,
    /// 2Ah: continuous interlaced partial scans.
    ContinuousPartial,
}

impl Mode {
    /// The operating-mode byte of the B1 status.
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Self::Installation => 0x00,
            Self::Diagnostic => 0x10,
            Self::Continuous => 0x24,
            Self::OnRequest => 0x25,
            Self::ContinuousPartial => 0x2A,
        }
    }

    /// True in the two streaming modes.
    #[must_use]
    pub fn is_streaming(self) -> bool {
        matches!(self, Self::Continuous | Self::ContinuousPartial)
    }
}

/// The variant an LMS291-S05 boots with.
pub const DEFAULT_VARIANT: Variant = Variant {
    angle: ScanAngle::Deg180,
    resolution: Resolution::Deg0_5,
};

/// Something the task must do besides sending the immediate reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Send this reply (after the ACK).
    Reply(ReplyTelegram),
    /// Send this reply after the EEPROM write time (77h).
    ReplyAfterEepromWrite(ReplyTelegram),
    /// Once the reply has left the line, switch to this rate.
    SwitchBaud(BaudRate),
    /// The operating mode changed (streaming starts or stops).
    ModeChanged(Mode),
    /// Answer with the next complete scan (30h).
    SendOneScan(ValuesRequest),
    /// Software reset: 91h now, then the power-on string at 9600 Bd.
    Reset,
}

/// Measuring mode 0Dh, which a unit with [`Quirks::mode_0d`] stores and echoes for 00h.
pub const MODE_0D: MeasuringMode = MeasuringMode::Undocumented(0x0D);

/// Ways a unit's firmware may differ from the telegram listing, all off by default. They are
/// open points of the reference (§10): nothing here was seen on a real LMS291-S05, but a driver
/// must survive each.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Quirks {
    /// A 77h write of measuring mode 00h (or 0Dh) is stored, echoed in F7h and read back in F4h
    /// as mode 0Dh, while the values stay coded as mode 00h: QM V1.1's F7h replies echo mode
    /// `0D` although its 77h commands send `00` (reference §4.1, §10).
    pub mode_0d: bool,
    /// The status block's active-rate word (B1 bytes 116-117) at 500 kBd, instead of 8001h:
    /// only 8019h (38400 Bd) has been seen from a real unit, 8001h is inferred (reference §4.4).
    pub baud_word_500k: Option<u16>,
}

/// The device's settings and the logic that answers requests.
#[derive(Debug, Clone, PartialEq)]
pub struct Lms291 {
    /// LMS address (replies come from address + 80h).
    pub address: u8,
    /// Installation password.
    pub password: Password,
    /// Operating mode.
    pub mode: Mode,
    /// Active variant.
    pub variant: Variant,
    /// Configuration block (the EEPROM: survives power cycles).
    pub config: ConfigBlock,
    /// Current line rate.
    pub baud: BaudRate,
    /// A stuck unit acknowledges baud changes and ignores them.
    pub baud_stuck: bool,
    /// Status byte of every reply.
    pub status: StatusByte,
    /// Firmware quirks.
    pub quirks: Quirks,
    /// 77h writes accepted so far (each an EEPROM cycle).
    pub eeprom_writes: u64,
}

impl Lms291 {
    /// A freshly booted unit at `address` with the factory configuration.
    #[must_use]
    pub fn new(address: u8) -> Self {
        Self {
            address,
            password: Password::FACTORY,
            mode: Mode::OnRequest,
            variant: DEFAULT_VARIANT,
            config: ConfigBlock::lms291_default(),
            baud: BaudRate::B9600,
            baud_stuck: false,
            status: StatusByte::OK,
            quirks: Quirks::default(),
            eeprom_writes: 0,
        }
    }

    /// The coding of the values the unit sends: its configured measuring mode, except that a
    /// unit with [`Quirks::mode_0d`] codes values as mode 00h while it reports 0Dh.
    #[must_use]
    pub fn value_coding(&self) -> MeasuringMode {
        if self.quirks.mode_0d && self.config.measuring_mode == MODE_0D {
            MeasuringMode::Range8FieldsAbDazzle
        } else {
            self.config.measuring_mode
        }
    }

    /// Power-on defaults (the EEPROM configuration and a stuck rate stay).
    pub fn boot(&mut self) {
        self.mode = Mode::OnRequest;
        self.variant = DEFAULT_VARIANT;
        if !self.baud_stuck {
            self.baud = BaudRate::B9600;
        }
    }

    /// A reply telegram from this device.
    #[must_use]
    pub fn telegram(&self, reply: Reply) -> ReplyTelegram {
        ReplyTelegram {
            address: self.address | 0x80,
            reply,
            status: self.status,
        }
    }

    /// The 90h power-on telegram.
    #[must_use]
    pub fn power_on_telegram(&self) -> ReplyTelegram {
        self.telegram(Reply::PowerOn(DeviceText::from(TYPE_STRING)))
    }

    /// The B1 status block.
    #[must_use]
    pub fn status_report(&self) -> StatusReport {
        StatusReport {
            software_version: *b"X01.27 ",
            operating_mode: self.mode.code(),
            device_status: 0,
            reserved: *b"00000000",
            variant_type: 0,
            pollution: [0; 8],
            reference_pollution: [0; 4],
            calibration_pollution: [0; 8],
            calibration_reference_pollution: [0; 4],
            // 13.32 ms per turn is 148 µs per 1/90 turn.
            motor_revolutions: 148,
            signal_words: [0; 33],
            measuring_mode: self.config.measuring_mode,
            reference_target_single: 0,
            reference_target_mean: 0,
            scan_angle: self.variant.angle.degrees(),
            resolution: self.variant.resolution.centidegrees(),
            restart_mode: self.config.restart,
            restart_time: u16::from(self.config.restart_time),
            multiple_evaluation_offset_field_2: 0,
            byte_115: 0,
            baud_word: match (self.baud, self.quirks.baud_word_500k) {
                (BaudRate::B500k, Some(w)) => w,
                _ => self.baud.status_word(),
            },
            evaluation_number: self.config.multiple_evaluation,
            permanent_baud: u8::from(self.baud_stuck),
            lms_address: self.address,
            field_set: 1,
            units: self.config.units,
            laser: 1,
            boot_version: *b"V02.02 ",
            calibration: [0; 22],
        }
    }

    /// Answers one decoded request addressed to this device.
    pub fn handle(&mut self, request: DeviceRequest) -> Vec<Action> {
        use tiltscan_protocol::sick::Request as R;
        let invalid = |s: &Self| vec![Action::Reply(s.telegram(Reply::InvalidRequest))];
        let mode_reply = |s: &Self, ok: bool| {
            let m = if ok {
                ModeChange::Accepted
            } else {
                ModeChange::Refused(NonZeroU8::MIN)
            };
            Action::Reply(s.telegram(Reply::ModeChange(m)))
        };
        let request = match request {
            DeviceRequest::Host(r) => r,
            // 66h would make a rate permanent; this simulator refuses to be bricked that way.
            DeviceRequest::PermanentBaud(p) => {
                return vec![Action::Reply(self.telegram(Reply::PermanentBaud(
                    PermanentBaudReply {
                        accepted: false,
                        setting: p.code(),
                    },
                )))];
            }
        };
        match request {
            R::Reset => vec![Action::Reset],
            R::SetBaud(b) => {
                let mut out = vec![mode_reply(self, true)];
                if !self.baud_stuck && b != self.baud {
                    out.push(Action::SwitchBaud(b));
                }
                out
            }
            R::SetMode(mode) => {
                let (ok, new) = match mode {
                    OperatingMode::Installation(pw) => {
                        (pw == self.password, Some(Mode::Installation))
                    }
                    OperatingMode::TestPassword(pw) => (pw == self.password, None),
                    OperatingMode::Diagnostic => (true, Some(Mode::Diagnostic)),
                    OperatingMode::Continuous => (true, Some(Mode::Continuous)),
                    OperatingMode::OnRequest => (true, Some(Mode::OnRequest)),
                    OperatingMode::ContinuousPartial => (true, Some(Mode::ContinuousPartial)),
                };
                let mut out = vec![mode_reply(self, ok)];
                if let (true, Some(m)) = (ok, new) {
                    self.mode = m;
                    out.push(Action::ModeChanged(m));
                }
                out
            }
            R::RequestValues(v) => {
                if self.mode == Mode::Installation {
                    invalid(self)
                } else {
                    vec![Action::SendOneScan(v)]
                }
            }
            R::RequestStatus => vec![Action::Reply(
                self.telegram(Reply::Status(Box::new(self.status_report()))),
            )],
            R::RequestErrors => vec![Action::Reply(self.telegram(Reply::Errors(Vec::new())))],
            R::RequestType => vec![Action::Reply(
                self.telegram(Reply::Type(DeviceText::from(TYPE_STRING))),
            )],
            R::SetVariant(v) => {
                // 180° at 0.25° only exists as interlaced output (reference §8 item 8).
                let ok = v.value_count().is_some();
                if ok {
                    self.variant = v;
                }
                let mut out = vec![Action::Reply(self.telegram(Reply::Variant(
                    tiltscan_protocol::sick::VariantReply {
                        accepted: ok,
                        angle: self.variant.angle.degrees(),
                        resolution: self.variant.resolution.centidegrees(),
                    },
                )))];
                // "The Sick stops sending data if the variant is reset midstream" (STB).
                if ok && self.mode.is_streaming() {
                    self.mode = Mode::OnRequest;
                    out.push(Action::ModeChanged(Mode::OnRequest));
                }
                out
            }
            R::ReadConfig => vec![Action::Reply(self.telegram(Reply::Config(self.config)))],
            R::WriteConfig(c) => {
                if self.mode != Mode::Installation {
                    return invalid(self);
                }
                // Newer firmware keeps its own block A4 when an old driver sends 32 bytes.
                let mut new = c;
                if new.multiple_dazzle_evaluation.is_none() {
                    new.multiple_dazzle_evaluation = self.config.multiple_dazzle_evaluation;
                }
                if self.quirks.mode_0d && matches!(new.measuring_mode.code(), 0x00 | 0x0D) {
                    new.measuring_mode = MODE_0D;
                }
                let coding = if new.measuring_mode == MODE_0D && self.quirks.mode_0d {
                    MeasuringMode::Range8FieldsAbDazzle
                } else {
                    new.measuring_mode
                };
                let ok = supports_mode(coding)
                    && matches!(new.units.code(), 0 | 1)
                    && (1..=125).contains(&new.multiple_evaluation);
                if ok {
                    self.config = new;
                    self.eeprom_writes += 1;
                }
                vec![Action::ReplyAfterEepromWrite(self.telegram(
                    Reply::ConfigWritten(ConfigWritten {
                        accepted: ok,
                        config: self.config,
                    }),
                ))]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiltscan_protocol::sick::{PermanentBaud, Request, Units};

    fn reply(actions: &[Action]) -> &Reply {
        match &actions[0] {
            Action::Reply(t) | Action::ReplyAfterEepromWrite(t) => &t.reply,
            other => panic!("no reply first: {other:?}"),
        }
    }

    fn host(r: Request) -> DeviceRequest {
        DeviceRequest::Host(r)
    }

    #[test]
    fn status_and_type_describe_the_unit() {
        let mut d = Lms291::new(0);
        let a = d.handle(host(Request::RequestStatus));
        let Reply::Status(s) = reply(&a) else {
            panic!()
        };
        assert_eq!(s.operating_mode, 0x25);
        assert_eq!((s.scan_angle, s.resolution), (180, 50));
        assert_eq!(s.baud_rate(), Some(BaudRate::B9600));
        assert_eq!(s.units, Units::Centimetres);
        let Reply::Type(t) = reply(&d.handle(host(Request::RequestType))).clone() else {
            panic!()
        };
        assert!(t.to_string_lossy().starts_with("LMS291;S05"));
        // Encoded, the status reply has the 152-byte layout: length field 0x9A.
        let bytes = d.telegram(Reply::Status(s.clone())).to_bytes().unwrap();
        assert_eq!(&bytes[..5], &[0x02, 0x80, 0x9A, 0x00, 0xB1]);
        assert_eq!(bytes[bytes.len() - 3], 0x10);
        let cfg = d.telegram(Reply::Config(d.config)).to_bytes().unwrap();
        assert_eq!(&cfg[2..5], &[0x24, 0x00, 0xF4]);
    }

    #[test]
    fn variants_and_the_refused_one() {
        let mut d = Lms291::new(0);
        for (a, r) in [(100, 100), (100, 50), (100, 25), (180, 100), (180, 50)] {
            let v = Variant {
                angle: ScanAngle::from_degrees(a).unwrap(),
                resolution: Resolution::from_centidegrees(r).unwrap(),
            };
            let Reply::Variant(vr) = reply(&d.handle(host(Request::SetVariant(v)))).clone() else {
                panic!()
            };
            assert!(vr.accepted);
            assert_eq!((vr.angle, vr.resolution), (a, r));
        }
        let bad = Variant {
            angle: ScanAngle::Deg180,
            resolution: Resolution::Deg0_25,
        };
        let Reply::Variant(vr) = reply(&d.handle(host(Request::SetVariant(bad)))).clone() else {
            panic!()
        };
        assert!(!vr.accepted);
        assert_eq!(
            (vr.angle, vr.resolution),
            (180, 50),
            "previous variant stays"
        );
    }

    #[test]
    fn configuration_needs_installation_mode_and_the_password() {
        let mut d = Lms291::new(0);
        let mut c = d.config;
        c.units = Units::Millimetres;
        assert_eq!(
            reply(&d.handle(host(Request::WriteConfig(c)))),
            &Reply::InvalidRequest
        );
        let wrong = Password(*b"SICK_LMX");
        let a = d.handle(host(Request::SetMode(OperatingMode::Installation(wrong))));
        assert!(matches!(
            reply(&a),
            Reply::ModeChange(ModeChange::Refused(_))
        ));
        let a = d.handle(host(Request::SetMode(OperatingMode::Installation(
            Password::FACTORY,
        ))));
        assert_eq!(reply(&a), &Reply::ModeChange(ModeChange::Accepted));
        let a = d.handle(host(Request::WriteConfig(c)));
        let Reply::ConfigWritten(w) = reply(&a) else {
            panic!()
        };
        assert!(w.accepted);
        assert_eq!(d.config.units, Units::Millimetres);
        // Reflectivity output cannot be simulated: refused, configuration unchanged.
        c.measuring_mode = MeasuringMode::Reflectivity;
        let Reply::ConfigWritten(w) = reply(&d.handle(host(Request::WriteConfig(c)))).clone()
        else {
            panic!()
        };
        assert!(!w.accepted);
        assert_eq!(w.config.measuring_mode, MeasuringMode::Range8FieldsAbDazzle);
        // The EEPROM survives a power cycle; mode and variant do not.
        d.variant = Variant {
            angle: ScanAngle::Deg100,
            resolution: Resolution::Deg1,
        };
        d.boot();
        assert_eq!(d.config.units, Units::Millimetres);
        assert_eq!((d.mode, d.variant), (Mode::OnRequest, DEFAULT_VARIANT));
    }

    proptest::proptest! {
        /// Whatever a host sends, the logic answers with at least one action, and every reply
        /// it makes encodes as a valid telegram from address 80h.
        #[test]
        fn any_request_gets_an_encodable_answer(
            payloads in proptest::collection::vec(proptest::collection::vec(0u8..=255, 1..40), 1..20),
        ) {
            let mut d = Lms291::new(0);
            for p in payloads {
                let Ok(req) = DeviceRequest::decode(&p) else { continue };
                let actions = d.handle(req);
                proptest::prop_assert!(!actions.is_empty());
                for a in actions {
                    if let Action::Reply(t) | Action::ReplyAfterEepromWrite(t) = a {
                        let bytes = t.to_bytes().unwrap();
                        let back = ReplyTelegram::from_bytes(&bytes).unwrap();
                        proptest::prop_assert_eq!(back.address, 0x80);
                        proptest::prop_assert_eq!(back.status, StatusByte::OK);
                    }
                }
            }
        }
    }

    #[test]
    fn baud_changes_unless_stuck_and_66h_is_refused() {
        let mut d = Lms291::new(0);
        let a = d.handle(host(Request::SetBaud(BaudRate::B38400)));
        assert_eq!(a[1], Action::SwitchBaud(BaudRate::B38400));
        d.baud_stuck = true;
        let a = d.handle(host(Request::SetBaud(BaudRate::B500k)));
        assert_eq!(a.len(), 1, "acknowledged, ignored");
        let a = d.handle(DeviceRequest::PermanentBaud(PermanentBaud::KeepConfigured));
        assert!(matches!(reply(&a), Reply::PermanentBaud(p) if !p.accepted));
        // Streaming stops when the variant changes.
        d.handle(host(Request::SetMode(OperatingMode::Continuous)));
        assert_eq!(d.mode, Mode::Continuous);
        d.handle(host(Request::SetVariant(DEFAULT_VARIANT)));
        assert_eq!(d.mode, Mode::OnRequest);
    }
}
