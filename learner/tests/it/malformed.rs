//! Every reader, through `io::read` as the commands call it, fed truncated and corrupted copies
//! of real files: one error naming the file and where it went wrong (a line, a byte offset, the
//! header or the end), or — for scene files, which are append-only — the intact scans and the
//! byte offset where reading stopped.

use std::path::{Path, PathBuf};

use tiltscan_learner::io::{self, Location, ReadError, scene};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(rel)
}

/// A new folder for every call: tests run in parallel and write files of the same names.
fn temp_dir() -> PathBuf {
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir =
        std::env::temp_dir().join(format!("tiltscan-malformed-{}-{call}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `bytes` as `name` and reads it back; the error must name that file and a place.
fn read_error(name: &str, bytes: &[u8]) -> (Location, String) {
    let dir = temp_dir();
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let read = io::read(&path);
    let _ = std::fs::remove_dir_all(&dir);
    let err = match read {
        Ok(imp) => panic!(
            "{name}: read {} points from a damaged file",
            imp.cloud.len()
        ),
        Err(e) => e,
    };
    let text = err.to_string();
    assert!(
        text.starts_with(&format!("{}: ", path.display())),
        "{name}: the message names the file: {text}"
    );
    match err {
        ReadError::Malformed { location, .. } => (location, text),
        other => panic!("{name}: expected a malformed-file error, got {other}"),
    }
}

/// The byte offset where line `line` (1-based) starts.
fn line_start(bytes: &[u8], line: usize) -> usize {
    if line == 1 {
        return 0;
    }
    bytes
        .iter()
        .enumerate()
        .filter(|&(_, &b)| b == b'\n')
        .nth(line - 2)
        .unwrap()
        .0
        + 1
}

/// `bytes` with the first digit at or after `line`'s start turned into a letter.
fn letter_in_line(bytes: &[u8], line: usize) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let at = line_start(bytes, line);
    let digit = at + bytes[at..].iter().position(u8::is_ascii_digit).unwrap();
    out[digit] = b'x';
    out
}

#[test]
fn text_readers_name_the_line_of_a_corrupted_number() {
    // The real table scene (ascii PCD, 11 header lines), the real 3DTK scan, and XYZ and ascii
    // PLY copies of the table's points.
    let pcd = std::fs::read(fixture(
        "pcl_table_scene_lms400/table_scene_lms400_downsampled.pcd",
    ))
    .unwrap();
    let uos = std::fs::read(fixture("uos_3dtk_kurt3d/scan000.3d")).unwrap();
    let table = io::read(&fixture(
        "pcl_table_scene_lms400/table_scene_lms400_downsampled.pcd",
    ))
    .unwrap()
    .cloud;
    let xyz: String = table
        .positions()
        .iter()
        .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
        .collect();
    let ply_path = temp_dir().join("source.ply");
    io::ply::write(&ply_path, &table, io::ply::PlyEncoding::Ascii).unwrap();
    let ply = std::fs::read(&ply_path).unwrap();
    let ply_header_lines = ply
        .windows(11)
        .position(|w| w == b"end_header\n")
        .map(|at| ply[..at].iter().filter(|&&b| b == b'\n').count() + 1)
        .unwrap();
    for (name, bytes, line) in [
        ("table.pcd", &pcd[..], 4_321),
        ("scan000.3d", &uos[..], 20_000),
        ("table.xyz", xyz.as_bytes(), 777),
        ("table.ply", &ply[..], ply_header_lines + 1_000),
    ] {
        let (loc, msg) = read_error(name, &letter_in_line(bytes, line));
        assert_eq!(loc, Location::Line(line), "{msg}");
        assert!(msg.contains(&format!("line {line}")), "{msg}");
    }
}

#[test]
fn every_reader_reports_a_truncated_real_file() {
    let table_path = fixture("pcl_table_scene_lms400/table_scene_lms400_downsampled.pcd");
    let table = io::read(&table_path).unwrap().cloud;
    let dir = temp_dir();
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        ("table.pcd", std::fs::read(&table_path).unwrap()),
        (
            "scan000.3d",
            std::fs::read(fixture("uos_3dtk_kurt3d/scan000.3d")).unwrap(),
        ),
    ];
    for (name, enc) in [
        ("binary.pcd", io::pcd::PcdEncoding::Binary),
        ("compressed.pcd", io::pcd::PcdEncoding::BinaryCompressed),
    ] {
        let p = dir.join(format!("src-{name}"));
        io::pcd::write(&p, &table, enc).unwrap();
        files.push((name, std::fs::read(&p).unwrap()));
    }
    for (name, enc) in [
        ("ascii.ply", io::ply::PlyEncoding::Ascii),
        ("binary.ply", io::ply::PlyEncoding::BinaryLittleEndian),
    ] {
        let p = dir.join(format!("src-{name}"));
        io::ply::write(&p, &table, enc).unwrap();
        files.push((name, std::fs::read(&p).unwrap()));
    }
    for (name, bytes) in &files {
        // Cut in the header, and at a third, a half and two thirds of the file, each cut moved
        // into the middle of a number (a cut exactly at a line end of a text format without a
        // point count cannot be told from a shorter file).
        for frac in [0.0, 0.33, 0.5, 0.67] {
            let mut cut = ((bytes.len() as f64 * frac) as usize).max(20);
            while !bytes[cut - 1].is_ascii_digit() || !bytes[cut].is_ascii_digit() {
                cut += 1;
            }
            if name.starts_with("binary") || name.starts_with("compressed") {
                cut = ((bytes.len() as f64 * frac) as usize).max(20);
            }
            let (loc, msg) = read_error(name, &bytes[..cut]);
            assert!(
                matches!(
                    loc,
                    Location::Line(_) | Location::Byte(_) | Location::End | Location::Header
                ),
                "{msg}"
            );
        }
    }
}

/// The byte offsets where the golden scene's records end: the cuts at which one more scan
/// becomes readable.
fn record_ends(bytes: &[u8]) -> Vec<usize> {
    let mut ends = Vec::new();
    let mut scans = 0;
    for cut in 1..=bytes.len() {
        if let Ok(s) = tiltscan_protocol::scene::read_scene(&bytes[..cut])
            && s.scans.len() > scans
        {
            scans = s.scans.len();
            ends.push(cut);
        }
    }
    ends
}

#[test]
fn damaged_scene_files_give_their_intact_scans_and_where_reading_stopped() {
    let bytes = std::fs::read(fixture("scenes/golden-v1.scan")).unwrap();
    let whole = scene::read(&fixture("scenes/golden-v1.scan")).unwrap();
    assert!(whole.complete && whole.stopped.is_none());
    let ends = record_ends(&bytes);
    assert_eq!(ends.len(), whole.scans, "one record per scan");
    let dir = temp_dir();
    let path = dir.join("golden.scan");
    // Not a scene at all, and a damaged header: errors naming the file and the byte.
    let mut bad = bytes.clone();
    bad[0] ^= 0xFF;
    let (loc, msg) = read_error("golden.scan", &bad);
    assert_eq!(loc, Location::Byte(0), "{msg}");
    let header_end = (1..=bytes.len())
        .find(|&c| tiltscan_protocol::scene::read_scene(&bytes[..c]).is_ok())
        .unwrap();
    let mut bad = bytes.clone();
    bad[header_end - 4] ^= 0xFF;
    let (loc, msg) = read_error("golden.scan", &bad);
    assert!(matches!(loc, Location::Byte(_)), "{msg}");
    // Cut inside the header: an error naming the file and the byte. Cut anywhere after it:
    // the scans before the cut, and where reading stopped.
    for cut in (1..header_end).step_by(5) {
        let (loc, msg) = read_error("golden.scan", &bytes[..cut]);
        assert!(matches!(loc, Location::Byte(_)), "cut at {cut}: {msg}");
    }
    for cut in (header_end..bytes.len()).step_by(7) {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let s = scene::read(&path).unwrap();
        let intact = ends.iter().filter(|&&e| e <= cut).count();
        assert_eq!(s.scans, intact, "cut at {cut}");
        assert!(!s.complete, "cut at {cut}");
        match s.stopped {
            Some((offset, reason)) => {
                assert!(offset as usize <= cut, "cut at {cut}: stopped at {offset}");
                assert!(reason.contains("torn"), "cut at {cut}: {reason}");
            }
            // A cut exactly between records leaves a clean, unfinished file.
            None => assert!(cut == header_end || ends.contains(&cut), "cut at {cut}"),
        }
    }
    // A flipped byte inside the second scan record: the first scan, and the record's offset.
    let mut bad = bytes.clone();
    bad[(ends[0] + ends[1]) / 2] ^= 0x55;
    std::fs::write(&path, &bad).unwrap();
    let s = scene::read(&path).unwrap();
    assert_eq!(s.scans, 1);
    assert!(!s.complete);
    let (offset, reason) = s.stopped.unwrap();
    assert_eq!(offset as usize, ends[0], "{reason}");
    // inspect shows it.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
        .args(["inspect", path.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!("intact up to byte {}", ends[0])),
        "{text}"
    );
}

/// In a corpus, a scene file without an intact header (empty, cut anywhere inside its magic,
/// version or header record, only zero bytes, or a damaged header record) is passed over with
/// where and why, while read on its own it stays an error; a file with its header, however
/// little follows, and a file of other content (no scene file at all) are not passed over, so
/// reading them says what they are.
#[test]
fn scene_files_without_an_intact_header_are_passed_over_in_a_corpus() {
    let bytes = std::fs::read(fixture("scenes/golden-v1.scan")).unwrap();
    let header_end = (1..=bytes.len())
        .find(|&c| tiltscan_protocol::scene::read_scene(&bytes[..c]).is_ok())
        .unwrap();
    let dir = temp_dir();
    let path = dir.join("000001.scan.partial");
    for cut in 0..header_end {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let damage = scene::headerless(&path).unwrap_or_else(|| panic!("cut at {cut}"));
        let (offset, why) = match cut {
            0 => (0, "empty"),
            1..8 => (0, "inside its magic bytes"),
            8..12 => (8, "torn write"),
            _ => (
                12,
                "no valid header record: the file ends inside a record (torn write)",
            ),
        };
        assert_eq!(damage.offset, offset, "cut at {cut}: {damage:?}");
        assert!(damage.reason.contains(why), "cut at {cut}: {damage:?}");
        assert!(scene::read(&path).is_err(), "cut at {cut}: read on its own");
    }
    for cut in [header_end, header_end + 3, bytes.len()] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        assert_eq!(scene::headerless(&path), None, "cut at {cut}");
    }
    // A damaged header record, however much follows it.
    let mut bad = bytes.clone();
    bad[header_end - 4] ^= 0xFF;
    std::fs::write(&path, &bad).unwrap();
    let damage = scene::headerless(&path).unwrap();
    assert_eq!(damage.offset, 12);
    assert!(damage.reason.contains("checksum"), "{damage:?}");
    // A header record whose checksum holds but which does not decode is no crash's doing
    // (another writer, another format): left to the read, which names it.
    let kind = bytes[16];
    let mut record = 4u32.to_le_bytes().to_vec();
    record.extend_from_slice(&[kind, 0xFF, 0xFF, 0xFF]);
    let crc = crc32fast::hash(&record);
    record.extend_from_slice(&crc.to_le_bytes());
    let mut foreign = bytes[..12].to_vec();
    foreign.extend_from_slice(&record);
    std::fs::write(&path, &foreign).unwrap();
    assert_eq!(scene::headerless(&path), None);
    let e = scene::read(&path).unwrap_err().to_string();
    assert!(e.contains("does not decode"), "{e}");
    // What a crash can leave where the file system had reserved the first writes' blocks.
    std::fs::write(&path, vec![0u8; 200_000]).unwrap();
    let damage = scene::headerless(&path).unwrap();
    assert_eq!(damage.offset, 0);
    assert!(damage.reason.contains("only zero bytes"), "{damage:?}");
    // Not a scene file: real content of another kind, or a zero byte then other content.
    let mut other = b"ply\nformat ascii 1.0\n".repeat(500);
    std::fs::write(&path, &other).unwrap();
    assert_eq!(scene::headerless(&path), None);
    other.insert(0, 0);
    std::fs::write(&path, &other).unwrap();
    assert_eq!(scene::headerless(&path), None);
    // A file that cannot be opened is left to the read, which names it.
    assert_eq!(scene::headerless(&dir.join("missing.scan")), None);

    // In a corpus: the empty and the cut-off files are passed over, in scene order, with a
    // warning each naming the file, the byte and why.
    let corpus = dir.join("corpus");
    let scenes = corpus.join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    std::fs::write(scenes.join("000000.scan"), &bytes).unwrap();
    std::fs::write(scenes.join("000001.scan.partial"), b"").unwrap();
    std::fs::write(scenes.join("000002.scan"), &bytes[..40]).unwrap();
    let found = scene::corpus_scenes(&corpus).unwrap();
    assert_eq!(found.files, [scenes.join("000000.scan")]);
    assert_eq!(
        found.warnings(),
        [
            format!(
                "{}: passed over: damaged at byte 0: {}; without an intact header it has no \
                 scans to use",
                scenes.join("000001.scan.partial").display(),
                scene::EMPTY_FILE
            ),
            format!(
                "{}: passed over: damaged at byte 12: no valid header record: the file ends \
                 inside a record (torn write); without an intact header it has no scans to use",
                scenes.join("000002.scan").display()
            ),
        ]
    );
    // With nothing left to read, an error naming each file.
    std::fs::remove_file(scenes.join("000000.scan")).unwrap();
    let err = scene::corpus_scenes(&corpus).unwrap_err();
    assert!(matches!(err, ReadError::NoSceneLeft { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.starts_with(&format!("{}: no scene to read: ", scenes.display())),
        "{text}"
    );
    for name in [
        "000001.scan.partial: damaged at byte 0",
        "000002.scan: damaged at byte 12",
    ] {
        assert!(text.contains(name), "{name}: {text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
