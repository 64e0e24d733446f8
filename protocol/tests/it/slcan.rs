//! slcan (Lawicel ASCII) framing: hand-written lines, both directions, malformed input with
//! offsets, resynchronisation, property tests of identity, no panics and split independence.
// Helpers and strategies outside #[test] fns unwrap too; clippy.toml only covers the fns.

use proptest::prelude::*;
use tiltscan_protocol::can::{CanFrame, CanId};
use tiltscan_protocol::powercube::{self, ModuleId, Param, Reply, Request, Value};
use tiltscan_protocol::slcan::*;

fn frame(text: &str) -> CanFrame {
    text.parse().unwrap()
}

fn host_events(bytes: &[u8]) -> Vec<Event<Response>> {
    let mut d = HostDecoder::new();
    let mut out = Vec::new();
    d.feed(bytes, &mut out);
    out
}

fn adapter_events(bytes: &[u8]) -> Vec<Event<Command>> {
    let mut d = AdapterDecoder::new();
    let mut out = Vec::new();
    d.feed(bytes, &mut out);
    out
}

fn rx(text: &str) -> Event<Response> {
    Event::Decoded(Response::Frame {
        frame: frame(text),
        timestamp_ms: None,
    })
}

fn bad(offset: u64, len: usize, error: LineError) -> Malformed {
    Malformed { offset, len, error }
}

// ---------------------------------------------------------------- hand-written lines

#[test]
fn commands_encode_as_lawicel_lines() {
    let cases: &[(Command, &[u8])] = &[
        (Command::Open, b"O\r"),
        (Command::ListenOnly, b"L\r"),
        (Command::Close, b"C\r"),
        (Command::Bitrate(Bitrate::K10), b"S0\r"),
        (Command::Bitrate(Bitrate::K500), b"S6\r"),
        (Command::Bitrate(Bitrate::M1), b"S8\r"),
        (
            Command::Btr {
                btr0: 0x03,
                btr1: 0x1C,
            },
            b"s031C\r",
        ),
        (Command::Transmit(frame("0CB#0A3C")), b"t0CB20A3C\r"),
        (
            Command::Transmit(frame("12345678#DEAD")),
            b"T123456782DEAD\r",
        ),
        (Command::Transmit(frame("7FF#")), b"t7FF0\r"),
        (Command::Transmit(frame("123#R4")), b"r1234\r"),
        (Command::Transmit(frame("00000123#R")), b"R000001230\r"),
        (Command::Version, b"V\r"),
        (Command::SerialNumber, b"N\r"),
        (Command::StatusFlags, b"F\r"),
        (Command::Timestamps(true), b"Z1\r"),
        (Command::Timestamps(false), b"Z0\r"),
        (Command::Empty, b"\r"),
    ];
    for (cmd, bytes) in cases {
        assert_eq!(cmd.to_bytes(), *bytes, "{cmd:?}");
        assert_eq!(
            adapter_events(bytes),
            [Event::Decoded(cmd.clone())],
            "{cmd:?}"
        );
    }
}

#[test]
fn responses_encode_as_lawicel_lines() {
    let sn = SerialNumber::new("A123").unwrap();
    let cases: &[(Response, &[u8])] = &[
        (Response::Ok, b"\r"),
        (Response::Error, b"\x07"),
        (
            Response::Frame {
                frame: frame("0AB#0A3C24B9FC3D"),
                timestamp_ms: None,
            },
            b"t0AB60A3C24B9FC3D\r",
        ),
        (
            Response::Frame {
                frame: frame("0AB#0A3C24B9FC3D"),
                timestamp_ms: Some(0xEA5F),
            },
            b"t0AB60A3C24B9FC3DEA5F\r",
        ),
        (
            Response::Frame {
                frame: frame("1FFFFFFF#R8"),
                timestamp_ms: Some(1),
            },
            b"R1FFFFFFF80001\r",
        ),
        (Response::Transmitted { extended: false }, b"z\r"),
        (Response::Transmitted { extended: true }, b"Z\r"),
        (
            Response::Version {
                hardware: 0x10,
                software: 0x13,
            },
            b"V1013\r",
        ),
        (Response::SerialNumber(sn), b"NA123\r"),
        (Response::StatusFlags(StatusFlags(0x25)), b"F25\r"),
    ];
    for (resp, bytes) in cases {
        assert_eq!(resp.to_bytes(), *bytes, "{resp:?}");
        assert_eq!(
            host_events(bytes),
            [Event::Decoded(resp.clone())],
            "{resp:?}"
        );
    }
    let flags = StatusFlags(0x25);
    assert!(flags.contains(StatusFlags::RX_FIFO_FULL | StatusFlags::ERROR_WARNING));
    assert!(flags.contains(StatusFlags::ERROR_PASSIVE) && !flags.contains(StatusFlags::BUS_ERROR));
}

#[test]
fn lower_case_hex_and_crlf_are_accepted() {
    assert_eq!(host_events(b"t0ab20a3c\r"), [rx("0AB#0A3C")]);
    assert_eq!(
        adapter_events(b"O\r\nt0cb20a3c\r\n"),
        [
            Event::Decoded(Command::Open),
            Event::Decoded(Command::Transmit(frame("0CB#0A3C")))
        ]
    );
    assert_eq!(host_events(b"\r\n"), [Event::Decoded(Response::Ok)]);
}

#[test]
fn python_can_and_slcand_start_up_sequences_decode() {
    // python-can's slcanBus(bitrate=500000): close, bitrate, open; slcand first flushes with CRs.
    assert_eq!(
        adapter_events(b"\r\r\rC\rS6\rO\r"),
        [
            Event::Decoded(Command::Empty),
            Event::Decoded(Command::Empty),
            Event::Decoded(Command::Empty),
            Event::Decoded(Command::Close),
            Event::Decoded(Command::Bitrate(Bitrate::K500)),
            Event::Decoded(Command::Open),
        ]
    );
    assert_eq!(Bitrate::from_bits_per_second(500_000), Some(Bitrate::K500));
    assert_eq!(Bitrate::from_bits_per_second(83_300), None);
}

#[test]
fn malformed_lines_are_typed_with_offsets() {
    let host_bad = |bytes: &[u8]| match host_events(bytes).as_slice() {
        [Event::Malformed(m)] => m.error,
        other => panic!("{other:?}"),
    };
    let adapter_bad = |bytes: &[u8]| match adapter_events(bytes).as_slice() {
        [Event::Malformed(m)] => m.error,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        host_bad(b"t12\r"),
        LineError::BadLength {
            expected: 5,
            found: 3
        }
    );
    assert_eq!(host_bad(b"t8002AABB\r"), LineError::IdOutOfRange(0x800));
    assert_eq!(
        host_bad(b"T200000000\r"),
        LineError::IdOutOfRange(0x2000_0000)
    );
    assert_eq!(host_bad(b"t1239\r"), LineError::BadDlc('9'));
    assert_eq!(host_bad(b"tXYZ0\r"), LineError::NotHex(1));
    assert_eq!(host_bad(b"t12320A3G\r"), LineError::NotHex(8));
    assert_eq!(
        host_bad(b"t1232AABBCC\r"),
        LineError::BadLength {
            expected: 9,
            found: 11
        }
    );
    assert_eq!(
        host_bad(b"V10\r"),
        LineError::BadLength {
            expected: 5,
            found: 3
        }
    );
    assert_eq!(host_bad(b"NA-1\r"), LineError::BadArgument(2));
    assert_eq!(
        host_bad(b"N\r"),
        LineError::BadLength {
            expected: 2,
            found: 1
        }
    );
    assert_eq!(
        host_bad(b"N0123456789ABCDEFG\r"),
        LineError::BadLength {
            expected: 17,
            found: 18
        }
    );
    assert_eq!(host_bad(b"Q\r"), LineError::UnknownKind('Q'));
    assert_eq!(adapter_bad(b"S9\r"), LineError::BadBitrate('9'));
    assert_eq!(adapter_bad(b"Z2\r"), LineError::BadArgument(1));
    assert_eq!(
        adapter_bad(b"Ox\r"),
        LineError::BadLength {
            expected: 1,
            found: 2
        }
    );
    assert_eq!(adapter_bad(b"z\r"), LineError::UnknownKind('z'));
    // The adapter side never accepts a timestamp on a transmit request.
    assert_eq!(
        adapter_bad(b"t0AB10A0001\r"),
        LineError::BadLength {
            expected: 7,
            found: 11
        }
    );
    // Offsets point at the first byte of the bad line.
    assert_eq!(
        host_events(b"z\rt0AB\rz\r"),
        [
            Event::Decoded(Response::Transmitted { extended: false }),
            Event::Malformed(bad(
                2,
                4,
                LineError::BadLength {
                    expected: 5,
                    found: 4
                }
            )),
            Event::Decoded(Response::Transmitted { extended: false }),
        ]
    );
}

#[test]
fn decoders_resynchronise_after_garbage() {
    // Short garbage ended by CR costs one line.
    assert_eq!(
        host_events(b"xx\x00\xff\rt0AB10A\r"),
        [
            Event::Malformed(bad(0, 4, LineError::UnknownKind('x'))),
            rx("0AB#0A")
        ]
    );
    // Long garbage is reported once, as soon as it exceeds the bound, then skipped to its CR.
    let mut bytes = vec![b'G'; 100];
    bytes.extend_from_slice(b"\rt0AB10A\r");
    assert_eq!(
        host_events(&bytes),
        [
            Event::Malformed(bad(0, MAX_LINE + 1, LineError::LineTooLong)),
            rx("0AB#0A")
        ]
    );
    let mut d = HostDecoder::new();
    let mut out = Vec::new();
    d.feed(&[b'G'; 10_000], &mut out);
    assert!(d.pending() <= MAX_LINE);
    assert_eq!(out.len(), 1);
    // A BEL cuts a partial line (the host side reads BEL as the adapter's error answer).
    assert_eq!(
        host_events(b"t0A\x07t0AB10A\r"),
        [
            Event::Malformed(bad(0, 3, LineError::CutOff)),
            Event::Decoded(Response::Error),
            rx("0AB#0A"),
        ]
    );
    // Input thrown away mid-line: the half line is dropped, so the answer that follows reads
    // as an answer rather than as the end of a malformed frame line.
    let mut d = HostDecoder::new();
    let mut out = Vec::new();
    d.feed(b"t0AB80102", &mut out);
    assert!(out.is_empty());
    d.discard_partial();
    assert_eq!(d.pending(), 0);
    d.feed(b"\rt0AB10A\r", &mut out);
    assert_eq!(out, [Event::Decoded(Response::Ok), rx("0AB#0A")]);
    // Offsets go on counting from the bytes fed before.
    d.feed(b"x\r", &mut out);
    assert_eq!(
        out[2],
        Event::Malformed(bad(18, 1, LineError::UnknownKind('x')))
    );
    // On the adapter side a BEL is just a bad byte in a line.
    assert_eq!(
        adapter_events(b"\x07\rO\r"),
        [
            Event::Malformed(bad(0, 1, LineError::UnknownKind('\x07'))),
            Event::Decoded(Command::Open)
        ]
    );
}

#[test]
fn fixture_session_carries_the_powercube_exchange() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/candump/");
    let host_bytes = std::fs::read(format!("{dir}reference_session.host.slcan")).unwrap();
    let adapter_bytes = std::fs::read(format!("{dir}reference_session.adapter.slcan")).unwrap();
    let module = ModuleId::new(11).unwrap();
    let request = Request::Get(Param::ActPos);
    let get = powercube::encode_request(module, &request).unwrap();
    assert_eq!(
        adapter_events(&host_bytes),
        [
            Event::Decoded(Command::Close),
            Event::Decoded(Command::Bitrate(Bitrate::K500)),
            Event::Decoded(Command::Open),
            Event::Decoded(Command::Transmit(get)),
        ]
    );
    let events = host_events(&adapter_bytes);
    assert_eq!(events.len(), 5);
    assert_eq!(
        &events[..3],
        &[
            Event::Decoded(Response::Ok),
            Event::Decoded(Response::Ok),
            Event::Decoded(Response::Ok)
        ]
    );
    assert_eq!(
        events[3],
        Event::Decoded(Response::Transmitted { extended: false })
    );
    let Event::Decoded(Response::Frame { frame, .. }) = &events[4] else {
        panic!("{:?}", events[4]);
    };
    let (from, reply) = powercube::decode_reply(frame).unwrap();
    assert_eq!(from, module);
    assert!(reply.answers(&request));
    assert_eq!(reply, Reply::Param(Param::ActPos, Value::F32(0.1234)));
}

// ---------------------------------------------------------------- properties

fn any_frame() -> impl Strategy<Value = CanFrame> {
    let id = prop_oneof![
        (0u16..=0x7FF).prop_map(|r| CanId::standard(r).unwrap()),
        (0u32..=0x1FFF_FFFF).prop_map(|r| CanId::extended(r).unwrap()),
    ];
    (
        id,
        prop::collection::vec(any::<u8>(), 0..=8),
        any::<bool>(),
        0u8..=8,
    )
        .prop_map(|(id, data, remote, dlc)| {
            if remote {
                CanFrame::remote(id, dlc).unwrap()
            } else {
                CanFrame::new(id, &data).unwrap()
            }
        })
}

fn any_command() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::Open),
        Just(Command::ListenOnly),
        Just(Command::Close),
        prop::sample::select(Bitrate::ALL).prop_map(Command::Bitrate),
        any::<(u8, u8)>().prop_map(|(btr0, btr1)| Command::Btr { btr0, btr1 }),
        any_frame().prop_map(Command::Transmit),
        Just(Command::Version),
        Just(Command::SerialNumber),
        Just(Command::StatusFlags),
        any::<bool>().prop_map(Command::Timestamps),
        Just(Command::Empty),
    ]
}

fn any_response() -> impl Strategy<Value = Response> {
    prop_oneof![
        Just(Response::Ok),
        Just(Response::Error),
        (any_frame(), prop::option::of(any::<u16>())).prop_map(|(frame, timestamp_ms)| {
            Response::Frame {
                frame,
                timestamp_ms,
            }
        }),
        any::<bool>().prop_map(|extended| Response::Transmitted { extended }),
        any::<(u8, u8)>().prop_map(|(hardware, software)| Response::Version { hardware, software }),
        "[A-Za-z0-9]{1,16}".prop_map(|s| Response::SerialNumber(SerialNumber::new(&s).unwrap())),
        any::<u8>().prop_map(|f| Response::StatusFlags(StatusFlags(f))),
    ]
}

/// Feeds `bytes` cut at the given points (taken modulo the length) and collects the events.
fn split_feed<T>(
    bytes: &[u8],
    cuts: &[usize],
    mut feed: impl FnMut(&[u8], &mut Vec<Event<T>>),
) -> Vec<Event<T>> {
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    points.push(0);
    points.push(bytes.len());
    points.sort_unstable();
    let mut out = Vec::new();
    for w in points.windows(2) {
        feed(&bytes[w[0]..w[1]], &mut out);
    }
    out
}

proptest! {
    #[test]
    fn command_encode_decode_is_identity(cmd in any_command()) {
        let bytes = cmd.to_bytes();
        prop_assert!(bytes.len() <= MAX_LINE + 1);
        prop_assert_eq!(Command::parse(&bytes[..bytes.len() - 1]), Ok(cmd.clone()));
        prop_assert_eq!(adapter_events(&bytes), vec![Event::Decoded(cmd)]);
    }

    #[test]
    fn response_encode_decode_is_identity(resp in any_response()) {
        let bytes = resp.to_bytes();
        prop_assert!(bytes.len() <= MAX_LINE + 1);
        prop_assert_eq!(host_events(&bytes), vec![Event::Decoded(resp)]);
    }

    #[test]
    fn response_streams_decode_in_any_split(
        resps in prop::collection::vec(any_response(), 0..20),
        cuts in prop::collection::vec(any::<usize>(), 0..30),
    ) {
        let bytes: Vec<u8> = resps.iter().flat_map(Response::to_bytes).collect();
        let expected: Vec<_> = resps.into_iter().map(Event::Decoded).collect();
        let mut d = HostDecoder::new();
        let got = split_feed(&bytes, &cuts, |b, out| d.feed(b, out));
        prop_assert_eq!(got, expected);
        prop_assert_eq!(d.pending(), 0);
        prop_assert_eq!(d.position(), bytes.len() as u64);
    }

    #[test]
    fn command_streams_decode_in_any_split(
        cmds in prop::collection::vec(any_command(), 0..20),
        cuts in prop::collection::vec(any::<usize>(), 0..30),
    ) {
        let bytes: Vec<u8> = cmds.iter().flat_map(Command::to_bytes).collect();
        let expected: Vec<_> = cmds.into_iter().map(Event::Decoded).collect();
        let mut d = AdapterDecoder::new();
        prop_assert_eq!(split_feed(&bytes, &cuts, |b, out| d.feed(b, out)), expected);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_split_does_not_matter(
        bytes in prop::collection::vec(any::<u8>(), 0..400),
        cuts in prop::collection::vec(any::<usize>(), 0..20),
    ) {
        let whole_host = host_events(&bytes);
        let mut d = HostDecoder::new();
        prop_assert_eq!(split_feed(&bytes, &cuts, |b, out| d.feed(b, out)), whole_host);
        prop_assert!(d.pending() <= MAX_LINE);
        let whole_adapter = adapter_events(&bytes);
        let mut d = AdapterDecoder::new();
        prop_assert_eq!(split_feed(&bytes, &cuts, |b, out| d.feed(b, out)), whole_adapter);
        prop_assert!(d.pending() <= MAX_LINE);
    }

    #[test]
    fn slcan_like_noise_never_panics(text in "[tTrRzZVNFOSLCs0-9A-Fa-f\r\x07\n]{0,200}") {
        let _ = host_events(text.as_bytes());
        let _ = adapter_events(text.as_bytes());
    }

    #[test]
    fn valid_output_survives_after_garbage(
        garbage in prop::collection::vec(any::<u8>(), 0..200),
        resps in prop::collection::vec(any_response(), 1..10),
        cuts in prop::collection::vec(any::<usize>(), 0..10),
    ) {
        // After any garbage, one CR puts the decoder back in step.
        let mut bytes = garbage;
        bytes.push(CR);
        let skip = host_events(&bytes).len();
        let clean: Vec<u8> = resps.iter().flat_map(Response::to_bytes).collect();
        bytes.extend_from_slice(&clean);
        let mut d = HostDecoder::new();
        let got = split_feed(&bytes, &cuts, |b, out| d.feed(b, out));
        let expected: Vec<_> = resps.into_iter().map(Event::Decoded).collect();
        prop_assert_eq!(&got[skip..], &expected[..]);
    }
}
