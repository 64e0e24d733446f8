//! Scene files: round trips, torn and corrupt tails, versions.

use std::collections::BTreeMap;

use proptest::prelude::*;
use tiltscan_protocol::scene::{
    Calibration, CaptureSettings, HeaderDamage, HingeInfo, MAGIC, MAX_RECORD_LEN, PitchSample,
    RangeUnit, Record, ScanField, ScanRecord, ScannerInfo, SceneError, SceneHeader, SceneOutcome,
    SceneReader, SceneWriter, Strategy as CaptureStrategy, Tail, Truncation, read_scene,
};

fn header() -> SceneHeader {
    SceneHeader {
        scene: 7,
        started_wall_ns: 1_765_000_000_000_000_000,
        started_monotonic_ns: 5_000_000,
        scanner: ScannerInfo {
            type_string: "LMS291;S05;V01.27 ".into(),
            field: ScanField::variant(100, 25).unwrap(),
            units: RangeUnit::Centimetre,
            measuring_mode: 0,
            baud: 500_000,
            interlaced: false,
            mirror_turn_ns: 13_320_000,
        },
        hinge: HingeInfo {
            module_id: 11,
            description: "PowerCube PR070".into(),
            min_rad: -0.8,
            max_rad: 0.8,
        },
        capture: CaptureSettings {
            strategy: CaptureStrategy::ContinuousSweep,
            pitch_from_rad: -0.3,
            pitch_to_rad: 0.5,
            pitch_step_rad: 0.33f64.to_radians(),
        },
        calibration: Calibration::default(),
        software: "tiltscan test".into(),
        notes: BTreeMap::from([("host".into(), "bench".into())]),
    }
}

fn scan(seq: u32) -> ScanRecord {
    ScanRecord {
        sequence: seq,
        received_monotonic_ns: 10_000_000 + u64::from(seq) * 53_280_000,
        acquired_monotonic_ns: 9_000_000 + u64::from(seq) * 53_280_000,
        wall_ns: 1_765_000_000_000_000_000 + u64::from(seq),
        pitch_rad: -0.3 + f64::from(seq) * 0.005,
        pitch_samples: vec![
            PitchSample {
                monotonic_ns: 8_000_000,
                pitch_rad: -0.3,
            },
            PitchSample {
                monotonic_ns: 14_000_000,
                pitch_rad: -0.29,
            },
        ],
        field: ScanField::variant(100, 25).unwrap(),
        units: RangeUnit::Centimetre,
        partial: None,
        status: 0x10,
        scanner_counters: Some([seq as u8, 3]),
        ranges: (0..401).map(|i| (i * 7 + seq as u16) & 0x1FFF).collect(),
    }
}

fn file(scans: u32, outcome: Option<SceneOutcome>) -> Vec<u8> {
    let mut w = SceneWriter::new(Vec::new(), &header()).unwrap();
    for s in 0..scans {
        w.write_scan(&scan(s)).unwrap();
    }
    match outcome {
        Some(o) => w.finish(42, o).unwrap(),
        None => std::mem::take(w.get_mut()),
    }
}

#[test]
fn round_trip_complete_scene() {
    let bytes = file(5, Some(SceneOutcome::Complete));
    assert_eq!(bytes[..8], MAGIC);
    let s = read_scene(bytes.as_slice()).unwrap();
    assert_eq!(s.header, header());
    assert_eq!(s.version, (1, 0));
    assert_eq!(s.scans, (0..5).map(scan).collect::<Vec<_>>());
    assert_eq!(s.footer.as_ref().unwrap().scans, 5);
    assert_eq!(s.tail, Tail::Clean);
    assert!(s.is_complete());
}

#[test]
fn interrupted_or_unclosed_scenes_are_incomplete() {
    let interrupted = file(
        3,
        Some(SceneOutcome::Interrupted {
            reason: "hinge E-stop".into(),
        }),
    );
    let s = read_scene(interrupted.as_slice()).unwrap();
    assert_eq!(s.scans.len(), 3);
    assert!(!s.is_complete());
    let open = file(3, None);
    let s = read_scene(open.as_slice()).unwrap();
    assert_eq!(
        (s.scans.len(), s.footer.is_none(), &s.tail),
        (3, true, &Tail::Clean)
    );
    assert!(!s.is_complete());
}

/// Record boundaries of a file: offsets where a cut leaves a clean tail.
fn boundaries(bytes: &[u8]) -> Vec<usize> {
    let mut at = 12;
    let mut out = vec![];
    while at < bytes.len() {
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        at += 8 + len;
        out.push(at);
    }
    out
}

#[test]
fn a_cut_at_every_byte_keeps_every_whole_scan() {
    let bytes = file(4, Some(SceneOutcome::Complete));
    let bounds = boundaries(&bytes);
    let header_end = bounds[0];
    for cut in 0..bytes.len() {
        let result = read_scene(&bytes[..cut]);
        if cut < header_end {
            let err = result.unwrap_err();
            assert!(
                matches!(err, SceneError::BadMagic | SceneError::BadHeader { .. }),
                "cut {cut}: {err}"
            );
            continue;
        }
        let s = result.unwrap();
        let whole = bounds.iter().filter(|&&b| b <= cut).count() - 1;
        let scans = whole.min(4);
        assert_eq!(s.scans, (0..scans as u32).map(scan).collect::<Vec<_>>());
        if bounds.contains(&cut) {
            assert_eq!(s.tail, Tail::Clean, "cut {cut}");
        } else {
            let last = *bounds.iter().filter(|&&b| b <= cut).max().unwrap() as u64;
            assert_eq!(
                s.tail,
                Tail::Truncated {
                    offset: last,
                    reason: Truncation::Torn
                },
                "cut {cut}"
            );
        }
        assert_eq!(s.is_complete(), cut == bytes.len());
    }
}

#[test]
fn a_flipped_byte_stops_reading_at_its_record() {
    let bytes = file(4, Some(SceneOutcome::Complete));
    let bounds = boundaries(&bytes);
    for pos in bounds[0]..bytes.len() {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x40;
        let s = read_scene(bad.as_slice()).unwrap();
        let record = bounds.iter().filter(|&&b| b <= pos).count() - 1;
        assert_eq!(s.scans.len(), record.min(4), "flip at {pos}");
        assert!(
            matches!(s.tail, Tail::Truncated { offset, .. } if offset == bounds[record] as u64),
            "flip at {pos}: {:?}",
            s.tail
        );
        assert!(!s.is_complete());
    }
}

#[test]
fn versions_and_magic() {
    let mut newer = file(1, Some(SceneOutcome::Complete));
    newer[8..10].copy_from_slice(&2u16.to_le_bytes());
    let err = read_scene(newer.as_slice()).unwrap_err();
    assert!(matches!(
        err,
        SceneError::UnsupportedVersion { major: 2, minor: 0 }
    ));
    assert!(err.to_string().contains("2.0 is newer"), "{err}");
    assert!(matches!(
        read_scene(&b"ply\nformat ascii 1.0\n"[..]),
        Err(SceneError::BadMagic)
    ));
}

#[test]
fn unknown_record_kinds_of_a_newer_minor_version_are_skipped() {
    let bytes = file(2, Some(SceneOutcome::Complete));
    let bounds = boundaries(&bytes);
    let payload = [9u8, 1, 2, 3];
    let len = (payload.len() as u32).to_le_bytes();
    let mut rec = len.to_vec();
    rec.extend_from_slice(&payload);
    let crc = crc32fast::hash(&rec);
    rec.extend_from_slice(&crc.to_le_bytes());
    let mut out = bytes[..bounds[1]].to_vec();
    out[10..12].copy_from_slice(&7u16.to_le_bytes());
    out.extend_from_slice(&rec);
    out.extend_from_slice(&bytes[bounds[1]..]);
    let s = read_scene(out.as_slice()).unwrap();
    assert_eq!(s.version, (1, 7));
    assert_eq!(s.scans.len(), 2);
    assert!(s.is_complete());
}

#[test]
fn records_after_the_footer_are_refused() {
    let mut bytes = file(1, Some(SceneOutcome::Complete));
    let again = file(1, None);
    let bounds = boundaries(&again);
    let end = bytes.len() as u64;
    bytes.extend_from_slice(&again[bounds[0]..bounds[1]]);
    let s = read_scene(bytes.as_slice()).unwrap();
    assert_eq!(
        s.tail,
        Tail::Truncated {
            offset: end,
            reason: Truncation::OutOfOrder(2)
        }
    );
    assert!(!s.is_complete());
}

#[test]
fn streaming_reader_yields_records_in_order() {
    let bytes = file(3, Some(SceneOutcome::Complete));
    let mut r = SceneReader::new(bytes.as_slice()).unwrap();
    assert_eq!(r.header().scene, 7);
    let kinds: Vec<_> = std::iter::from_fn(|| r.next_record())
        .map(|rec| match rec {
            Record::Scan(s) => s.sequence as i64,
            Record::Footer(_) => -1,
        })
        .collect();
    assert_eq!(kinds, [0, 1, 2, -1]);
    assert_eq!(r.tail(), Some(&Tail::Clean));
    assert_eq!(r.offset(), bytes.len() as u64);
}

#[test]
fn value_times_follow_mirror_turns() {
    let s = scan(10);
    let t = s.acquired_monotonic_ns;
    assert_eq!(s.value_time_ns(0, 13_320_000), t - 3 * 13_320_000);
    assert_eq!(s.value_time_ns(3, 13_320_000), t);
    assert_eq!(s.value_time_ns(5, 13_320_000), t - 2 * 13_320_000);
}

fn arb_scan() -> impl Strategy<Value = ScanRecord> {
    (
        any::<u32>(),
        any::<[u64; 3]>(),
        -3.0f64..3.0,
        proptest::collection::vec((any::<u64>(), -3.0f64..3.0), 0..6),
        prop_oneof![Just(None), (0u8..4).prop_map(Some)],
        any::<u8>(),
        any::<Option<[u8; 2]>>(),
        proptest::collection::vec(any::<u16>(), 0..402),
        any::<bool>(),
    )
        .prop_map(
            |(sequence, t, pitch_rad, samples, partial, status, counters, ranges, mm)| ScanRecord {
                sequence,
                received_monotonic_ns: t[0],
                acquired_monotonic_ns: t[1],
                wall_ns: t[2],
                pitch_rad,
                pitch_samples: samples
                    .into_iter()
                    .map(|(monotonic_ns, pitch_rad)| PitchSample {
                        monotonic_ns,
                        pitch_rad,
                    })
                    .collect(),
                field: partial
                    .and_then(ScanField::interlaced)
                    .unwrap_or(ScanField::variant(180, 50).unwrap()),
                units: if mm {
                    RangeUnit::Millimetre
                } else {
                    RangeUnit::Centimetre
                },
                partial,
                status,
                scanner_counters: counters,
                ranges,
            },
        )
}

proptest! {
    #[test]
    fn scan_records_round_trip(scans in proptest::collection::vec(arb_scan(), 0..8)) {
        let mut w = SceneWriter::new(Vec::new(), &header()).unwrap();
        for s in &scans {
            w.write_scan(s).unwrap();
        }
        let bytes = w.finish(1, SceneOutcome::Complete).unwrap();
        let back = read_scene(bytes.as_slice()).unwrap();
        prop_assert_eq!(&back.scans, &scans);
        prop_assert!(back.is_complete());
    }

    #[test]
    fn reader_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = read_scene(bytes.as_slice());
        let mut with_magic = MAGIC.to_vec();
        with_magic.extend_from_slice(&[1, 0, 0, 0]);
        with_magic.extend_from_slice(&bytes);
        let _ = read_scene(with_magic.as_slice());
    }

    #[test]
    fn random_corruption_never_yields_garbage(pos in 12usize..4000, xor in 1u8..=255) {
        let bytes = file(3, Some(SceneOutcome::Complete));
        // Past the preamble: a flipped minor version is harmless and deliberately unchecked.
        let pos = 12 + pos % (bytes.len() - 12);
        let mut bad = bytes.clone();
        bad[pos] ^= xor;
        if let Ok(s) = read_scene(bad.as_slice()) {
            // Whatever survives is exactly what was written.
            let expected: Vec<ScanRecord> = (0..s.scans.len() as u32).map(scan).collect();
            prop_assert_eq!(&s.scans, &expected);
            prop_assert!(!s.is_complete());
        }
    }
}

/// The format is a promise to every corpus already on disk: the writer's bytes for a fixed
/// scene must not change within a major version. `TILTSCAN_REGENERATE_FIXTURES=1` rewrites
/// the golden file after a deliberate change (which then needs a version bump).
#[test]
fn golden_scene_file_is_stable() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/scenes/golden-v1.scan"
    );
    let bytes = file(3, Some(SceneOutcome::Complete));
    if std::env::var_os("TILTSCAN_REGENERATE_FIXTURES").is_some() {
        std::fs::write(path, &bytes).unwrap();
    }
    let golden = std::fs::read(path).unwrap();
    assert_eq!(golden, bytes, "the v1 encoding changed");
    let s = read_scene(golden.as_slice()).unwrap();
    assert!(s.is_complete());
    assert_eq!(s.scans, (0..3).map(scan).collect::<Vec<_>>());
}

/// A stream that remembers the largest buffer a reader offered it: what the reader allocated
/// for one read.
struct Watched<'a> {
    bytes: &'a [u8],
    largest: usize,
}

impl std::io::Read for Watched<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.largest = self.largest.max(buf.len());
        self.bytes.read(buf)
    }
}

#[test]
fn a_huge_record_length_in_a_short_file_costs_only_the_bytes_there() {
    // A header, then a length word of MAX_RECORD_LEN (4 MiB) and 100 bytes: the reader used to
    // allocate (and zero) the 4 MiB before finding the record torn.
    let mut bytes = file(0, None);
    let header_end = bytes.len() as u64;
    bytes.extend_from_slice(&MAX_RECORD_LEN.to_le_bytes());
    bytes.extend_from_slice(&[7; 100]);
    let mut watched = Watched {
        bytes: &bytes,
        largest: 0,
    };
    let scene = read_scene(&mut watched).unwrap();
    assert_eq!(
        scene.tail,
        Tail::Truncated {
            offset: header_end,
            reason: Truncation::Torn
        }
    );
    assert!(
        watched.largest < 64 * 1024,
        "a read of {} bytes for a 100-byte record",
        watched.largest
    );
}

/// What [`SceneReader::open`] says of `bytes`: `Ok` for an intact header, else the damage.
/// Checks what holds for every input: its error is [`SceneReader::new`]'s, and a kind's
/// [`HeaderDamage::offset`] and, after the magic, its text are what that error says.
fn damage_of(bytes: &[u8]) -> Result<(), Option<HeaderDamage>> {
    match (SceneReader::open(bytes), SceneReader::new(bytes)) {
        (Ok(opened), Ok(new)) => {
            assert_eq!(
                (opened.header(), opened.version(), opened.offset()),
                (new.header(), new.version(), new.offset())
            );
            Ok(())
        }
        (Err(e), Err(new)) => {
            assert_eq!(e.error.to_string(), new.to_string());
            assert_eq!(e.to_string(), new.to_string());
            if let Some(kind) = e.damage {
                match &e.error {
                    SceneError::BadMagic => assert_eq!(kind.offset(), 0, "{kind:?}"),
                    SceneError::BadHeader { offset, reason } => assert_eq!(
                        (*offset, reason.to_string()),
                        (kind.offset(), kind.to_string()),
                        "{kind:?}"
                    ),
                    error => panic!("{kind:?} for {error}"),
                }
            }
            Err(e.damage)
        }
        (opened, new) => panic!("open: {opened:?}, new: {new:?}"),
    }
}

#[test]
fn a_file_cut_off_inside_its_header_is_cut_off_damage_of_where_it_ends() {
    let bytes = file(2, Some(SceneOutcome::Complete));
    let header_end = boundaries(&bytes)[0];
    for cut in 0..header_end {
        let kind = match cut {
            0 => HeaderDamage::Empty,
            1..8 => HeaderDamage::TornMagic,
            8..12 => HeaderDamage::TornVersion,
            _ => HeaderDamage::TornRecord,
        };
        assert_eq!(damage_of(&bytes[..cut]), Err(Some(kind)), "cut at {cut}");
        assert!(kind.is_cut_off(), "{kind:?}");
    }
    for cut in header_end..=bytes.len() {
        assert_eq!(damage_of(&bytes[..cut]), Ok(()), "cut at {cut}");
    }
}

#[test]
fn lost_blocks_in_a_header_are_damage_but_not_cut_off() {
    let bytes = file(2, Some(SceneOutcome::Complete));
    let header_end = boundaries(&bytes)[0];
    // Any byte of the header record after its length field flipped: kind, payload, checksum.
    for pos in 16..header_end {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x40;
        assert_eq!(
            damage_of(&bad),
            Err(Some(HeaderDamage::BadCrc)),
            "flip at {pos}"
        );
    }
    // The header record's block zeroed, or its length field stale.
    let mut zeroed = bytes.clone();
    zeroed[12..header_end].fill(0);
    assert_eq!(damage_of(&zeroed), Err(Some(HeaderDamage::BadLength(0))));
    let mut long = bytes.clone();
    long[12..16].copy_from_slice(&(MAX_RECORD_LEN + 1).to_le_bytes());
    assert_eq!(
        damage_of(&long),
        Err(Some(HeaderDamage::BadLength(MAX_RECORD_LEN + 1)))
    );
    // Only zero bytes: the whole file zeroed, or fewer bytes than the magic has, or more than
    // one read of the check takes.
    let mut zeros = bytes.clone();
    zeros.fill(0);
    for len in [1, 7, 8, 12, bytes.len(), 200_000] {
        zeros.resize(len, 0);
        assert_eq!(damage_of(&zeros), Err(Some(HeaderDamage::Zeros)), "{len}");
    }
    for kind in [
        HeaderDamage::BadCrc,
        HeaderDamage::BadLength(0),
        HeaderDamage::Zeros,
    ] {
        assert!(!kind.is_cut_off(), "{kind:?}");
    }
}

/// A stream of `bytes` whose next read fails.
#[derive(Debug)]
struct Failing<'a>(&'a [u8]);

impl std::io::Read for Failing<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.0.is_empty() {
            return Err(std::io::Error::other("the card is gone"));
        }
        self.0.read(buf)
    }
}

#[test]
fn a_header_no_crash_leaves_is_no_damage() {
    let bytes = file(2, Some(SceneOutcome::Complete));
    let header_end = boundaries(&bytes)[0];
    // Other content: longer or shorter than the magic, part of the magic then other bytes.
    assert_eq!(damage_of(b"ply\nformat ascii 1.0\n"), Err(None));
    assert_eq!(damage_of(b"ply"), Err(None));
    assert_eq!(damage_of(&[MAGIC[0], MAGIC[1], b'x']), Err(None));
    // Zero bytes where the magic should be, then other content, however far on.
    for at in [3, 8, 12, 100_000] {
        let mut zeros = vec![0u8; 150_000];
        zeros[at] = 1;
        assert_eq!(damage_of(&zeros), Err(None), "a 1 at {at}");
    }
    // A newer version, or version 0.
    for major in [0u16, 2] {
        let mut other = bytes.clone();
        other[8..10].copy_from_slice(&major.to_le_bytes());
        assert_eq!(damage_of(&other), Err(None), "version {major}");
    }
    // A header record that passes its checksum but does not decode, and a scan record where
    // the header record should be: another writer's doing.
    let mut record = 4u32.to_le_bytes().to_vec();
    record.extend_from_slice(&[bytes[16], 0xFF, 0xFF, 0xFF]);
    let crc = crc32fast::hash(&record);
    record.extend_from_slice(&crc.to_le_bytes());
    let mut foreign = bytes[..12].to_vec();
    foreign.extend_from_slice(&record);
    assert_eq!(damage_of(&foreign), Err(None));
    let mut scan_first = bytes[..12].to_vec();
    scan_first.extend_from_slice(&bytes[header_end..]);
    assert_eq!(damage_of(&scan_first), Err(None));
    // A read error: at the preamble, at the header record, in the zero bytes.
    for start in [&bytes[..0], &bytes[..12], &[0; 20][..]] {
        let e = SceneReader::open(Failing(start)).unwrap_err();
        assert_eq!(e.damage, None, "after {} bytes: {}", start.len(), e.error);
    }
}

proptest! {
    #[test]
    fn open_agrees_with_new_on_any_damage(
        cut in 0usize..400,
        flips in proptest::collection::vec((0usize..400, any::<u8>()), 0..3),
    ) {
        let mut bytes = file(1, Some(SceneOutcome::Complete));
        for (pos, value) in flips {
            if let Some(b) = bytes.get_mut(pos) {
                *b = value;
            }
        }
        bytes.truncate(cut);
        // `damage_of` checks the agreement.
        let _ = damage_of(&bytes);
    }
}

#[test]
fn deeply_nested_corpus_toml_is_an_error_not_a_stack_overflow() {
    use tiltscan_protocol::corpus::CorpusInfo;
    for depth in [1_000, 100_000] {
        let text = format!("format = {}{}\n", "[".repeat(depth), "]".repeat(depth));
        assert!(CorpusInfo::from_toml(&text).is_err());
        let text = format!("format = {}1{}\n", "{a=".repeat(depth), "}".repeat(depth));
        assert!(CorpusInfo::from_toml(&text).is_err());
    }
}

#[test]
fn deeply_nested_truth_json_is_an_error_not_a_stack_overflow() {
    use tiltscan_protocol::truth::SceneTruth;
    let text = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    let e = SceneTruth::from_json(&text, std::path::Path::new("t.json")).unwrap_err();
    assert!(e.to_string().starts_with("t.json: line 1, column"), "{e}");
}
