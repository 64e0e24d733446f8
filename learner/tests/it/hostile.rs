//! Hostile and damaged input, beyond the real-file cuts of `malformed`: valid files made with
//! the crate's own writers, then flipped, cut, spliced and given huge counts. Every reader must
//! return a cloud or an error naming the file — never panic, never loop over or allocate for a
//! count that the bytes in the file do not back.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use tiltscan_learner::cloud::Cloud;
use tiltscan_learner::io::{self, Location, ReadError};

fn small_cloud() -> Cloud {
    let mut cloud = Cloud::new(
        vec![[1.0, 2.0, 3.0], [4.5, -1.0, 0.25], [0.0, 0.0, 7.0]],
        [0.0; 3],
    )
    .unwrap();
    cloud
        .set_normals(vec![Some([0.0, 0.0, 1.0]), None, Some([1.0, 0.0, 0.0])])
        .unwrap();
    cloud.set_segments(vec![Some(0), None, Some(2)]).unwrap();
    cloud
}

fn ply_bytes(encoding: io::ply::PlyEncoding) -> Vec<u8> {
    let mut out = Vec::new();
    io::ply::write_to(&mut out, &small_cloud(), encoding).unwrap();
    out
}

/// The error of a reader that must refuse its input, checked to name the file.
fn refused<T: std::fmt::Debug>(path: &Path, r: Result<T, ReadError>) -> (Location, String) {
    let err = r.expect_err("a damaged file must be refused");
    let text = err.to_string();
    assert!(
        text.starts_with(&format!("{}: ", path.display())),
        "the message names the file: {text}"
    );
    match err {
        ReadError::Malformed { location, .. } => (location, text),
        other => panic!("expected a malformed-file error, got {other}"),
    }
}

/// A reader's answer to arbitrary bytes: fine either way, but an error names the file.
fn answered<T>(path: &Path, r: Result<T, ReadError>) {
    if let Err(e) = r {
        let text = e.to_string();
        assert!(
            text.starts_with(&format!("{}: ", path.display())),
            "the message names the file: {text}"
        );
    }
}

/// One way to damage a file.
#[derive(Debug, Clone)]
enum Damage {
    /// XOR the byte at this position (modulo the length).
    Flip(usize, u8),
    /// Cut the file here.
    Cut(usize),
    /// Insert bytes here.
    Insert(usize, Vec<u8>),
    /// Remove up to this many bytes here.
    Remove(usize, usize),
    /// Overwrite four bytes here with a little-endian word (a binary length or count).
    Word(usize, u32),
    /// Replace the n-th run of decimal digits with this number (a text header's count).
    Number(usize, u64),
}

fn damage() -> impl Strategy<Value = Damage> {
    let huge = prop_oneof![
        Just(u64::from(u32::MAX)),
        Just(1u64 << 32),
        Just(u64::MAX),
        Just(1u64 << 62),
        0u64..10,
        any::<u64>(),
    ];
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(p, x)| Damage::Flip(p, x)),
        any::<usize>().prop_map(Damage::Cut),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(p, b)| Damage::Insert(p, b)),
        (any::<usize>(), 1usize..32).prop_map(|(p, n)| Damage::Remove(p, n)),
        (
            any::<usize>(),
            prop_oneof![Just(u32::MAX), Just(0x8000_0000), Just(0), any::<u32>()]
        )
            .prop_map(|(p, w)| Damage::Word(p, w)),
        (0usize..40, huge).prop_map(|(n, v)| Damage::Number(n, v)),
    ]
}

fn apply(bytes: &[u8], damages: &[Damage]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for d in damages {
        let at = |p: usize, len: usize| if len == 0 { 0 } else { p % len };
        match d {
            Damage::Flip(p, x) if !out.is_empty() => {
                let i = at(*p, out.len());
                out[i] ^= x;
            }
            Damage::Flip(..) => {}
            Damage::Cut(p) => out.truncate(at(*p, out.len() + 1)),
            Damage::Insert(p, b) => {
                let i = at(*p, out.len() + 1);
                out.splice(i..i, b.iter().copied());
            }
            Damage::Remove(p, n) => {
                let i = at(*p, out.len() + 1);
                let end = (i + n).min(out.len());
                out.drain(i..end);
            }
            Damage::Word(p, w) if out.len() >= 4 => {
                let i = at(*p, out.len() - 3);
                out[i..i + 4].copy_from_slice(&w.to_le_bytes());
            }
            Damage::Word(..) => {}
            Damage::Number(n, v) => {
                let mut runs = Vec::new();
                let mut i = 0;
                while i < out.len() {
                    if out[i].is_ascii_digit() {
                        let start = i;
                        while i < out.len() && out[i].is_ascii_digit() {
                            i += 1;
                        }
                        runs.push(start..i);
                    } else {
                        i += 1;
                    }
                }
                if !runs.is_empty() {
                    let r = runs[n % runs.len()].clone();
                    out.splice(r, v.to_string().into_bytes());
                }
            }
        }
    }
    out
}

fn damages() -> impl Strategy<Value = Vec<Damage>> {
    prop::collection::vec(damage(), 1..4)
}

fn path(name: &str) -> PathBuf {
    PathBuf::from(format!("hostile/{name}"))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(160))]

    #[test]
    fn damaged_ply_files_never_panic(d in damages(), binary in any::<bool>()) {
        let enc = if binary {
            io::ply::PlyEncoding::BinaryLittleEndian
        } else {
            io::ply::PlyEncoding::Ascii
        };
        let p = path("c.ply");
        answered(&p, io::ply::parse(&p, &apply(&ply_bytes(enc), &d)));
    }

    #[test]
    fn damaged_text_clouds_never_panic(d in damages()) {
        let text = b"# x y z\n1 2 3\n4.5,-1,0.25\n0;0;7\n100 0 0\n0 50 0\n";
        let bytes = apply(text, &d);
        let p = path("c.xyz");
        answered(&p, io::xyz::parse(&p, &bytes));
        let p = path("c.3d");
        answered(&p, io::uos::parse(&p, &bytes, 2));
    }
}

#[test]
fn ply_binary_element_without_properties_is_refused_not_looped_over() {
    // Before the check, ply-rs read 10^12 zero-byte `junk` records (and kept each): a hang
    // that ended when memory ran out.
    let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement junk 1000000000000\n\
element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
        .to_vec();
    bytes.extend_from_slice(&[0; 12]);
    let p = path("junk.ply");
    let (loc, msg) = refused(&p, io::ply::parse(&p, &bytes));
    assert_eq!(loc, Location::Header, "{msg}");
    assert!(
        msg.contains("`junk`") && msg.contains("no properties"),
        "{msg}"
    );
}

#[test]
fn ply_binary_count_beyond_the_file_is_refused_before_reading() {
    // 2^32 vertices of 12 bytes in a file of about 150 bytes.
    let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 4294967296\n\
property float x\nproperty float y\nproperty float z\nend_header\n"
        .to_vec();
    bytes.extend_from_slice(&[0; 24]);
    let p = path("many.ply");
    let (loc, msg) = refused(&p, io::ply::parse(&p, &bytes));
    assert_eq!(loc, Location::Byte(bytes.len() as u64), "{msg}");
    assert!(msg.contains("4294967296 `vertex` records"), "{msg}");
    // The same in a `face` element before the vertices, with a list property.
    let mut bytes = b"ply\nformat binary_big_endian 1.0\nelement face 4294967296\n\
property list uchar int vertex_indices\nelement vertex 1\nproperty float x\nproperty float y\n\
property float z\nend_header\n"
        .to_vec();
    bytes.extend_from_slice(&[0; 24]);
    let (_, msg) = refused(&p, io::ply::parse(&p, &bytes));
    assert!(msg.contains("4294967296 `face` records"), "{msg}");
}

// PCD

fn pcd_bytes(encoding: io::pcd::PcdEncoding) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.pcd");
    io::pcd::write(&path, &small_cloud(), encoding).unwrap();
    std::fs::read(path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(160))]

    #[test]
    fn damaged_pcd_files_never_panic(d in damages(), kind in 0usize..3) {
        let enc = [
            io::pcd::PcdEncoding::Ascii,
            io::pcd::PcdEncoding::Binary,
            io::pcd::PcdEncoding::BinaryCompressed,
        ][kind];
        let p = path("c.pcd");
        answered(&p, io::pcd::parse(&p, &apply(&pcd_bytes(enc), &d)));
    }
}

fn pcd_header(count: &str, points: u64, data: &str) -> Vec<u8> {
    format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT {count}\n\
WIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    )
    .into_bytes()
}

#[test]
fn pcd_counts_that_overflow_are_refused() {
    let p = path("count.pcd");
    // 4 bytes × 2^62 overflows the record size (a debug-build panic, a wrapped size in release).
    let mut bytes = pcd_header("4611686018427387904 1 1", 1, "binary");
    bytes.extend_from_slice(&[0; 12]);
    let (loc, msg) = refused(&p, io::pcd::parse(&p, &bytes));
    assert_eq!(loc, Location::Header, "{msg}");
    assert!(
        msg.contains("COUNT 4611686018427387904 of field `x`"),
        "{msg}"
    );
    // In an ascii file the summed COUNTs overflow, and pcd-rs would sum them again per line.
    let mut bytes = pcd_header("18446744073709551615 9223372036854775807 1", 1, "ascii");
    bytes.extend_from_slice(b"1 2 3\n");
    let (loc, msg) = refused(&p, io::pcd::parse(&p, &bytes));
    assert_eq!(loc, Location::Header, "{msg}");
    // A COUNT that fits the arithmetic but not the file.
    let mut bytes = pcd_header("1000000 1 1", 1, "ascii");
    bytes.extend_from_slice(b"1 2 3\n");
    let (_, msg) = refused(&p, io::pcd::parse(&p, &bytes));
    assert!(msg.contains("1000002 values per point"), "{msg}");
}

#[test]
fn pcd_compressed_size_words_are_checked_before_pcd_rs_allocates() {
    // 2^28 points of 12 bytes claim a 3 GiB uncompressed payload, which pcd-rs allocated
    // before decompressing 8 bytes (an abort where memory is not overcommitted).
    let p = path("compressed.pcd");
    let mut bytes = pcd_header("1 1 1", 1 << 28, "binary_compressed");
    let payload_at = bytes.len() as u64;
    bytes.extend_from_slice(&8u32.to_le_bytes());
    bytes.extend_from_slice(&(3u32 << 30).to_le_bytes());
    bytes.extend_from_slice(&[0; 8]);
    let (loc, msg) = refused(&p, io::pcd::parse(&p, &bytes));
    assert_eq!(loc, Location::Byte(payload_at + 4), "{msg}");
    assert!(
        msg.contains("more than 8 compressed bytes can hold"),
        "{msg}"
    );
}

// Scene files

fn golden_scene() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/scenes/golden-v1.scan"))
        .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn damaged_scene_files_never_panic(d in damages()) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("000001.scan");
        std::fs::write(&p, apply(&golden_scene(), &d)).unwrap();
        answered(&p, io::scene::read_file(&p));
    }
}

#[test]
fn a_scene_record_of_many_values_and_hinge_samples_reads_in_one_pass() {
    use tiltscan_protocol::scene::{PitchSample, SceneOutcome, SceneWriter, Strategy, read_scene};
    // One continuous-sweep scan as large as a record may be: 65 536 values and 250 000 hinge
    // samples out of time order. Sorting the samples again for every value took minutes; this
    // test then ran past any CI budget.
    let golden = read_scene(golden_scene().as_slice()).unwrap();
    let mut header = golden.header.clone();
    header.capture.strategy = Strategy::ContinuousSweep;
    let template = &golden.scans[0];
    let mut scan = template.clone();
    scan.ranges = template
        .ranges
        .iter()
        .copied()
        .cycle()
        .take(65_536)
        .collect();
    let n = 250_000u64;
    let t0 = scan.acquired_monotonic_ns.saturating_sub(n);
    scan.pitch_samples = (0..n)
        .rev()
        .map(|k| PitchSample {
            monotonic_ns: t0 + k,
            pitch_rad: 1e-6 * k as f64,
        })
        .collect();
    let mut w = SceneWriter::new(Vec::new(), &header).unwrap();
    w.write_scan(&scan).unwrap();
    let bytes = w.finish(0, SceneOutcome::Complete).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("000001.scan");
    std::fs::write(&p, &bytes).unwrap();
    let read = io::scene::read_file(&p).unwrap();
    assert!(read.damage.is_none());
    assert!(!read.scene.cloud.is_empty());
    let (lo, hi) = read.scene.pitch_range_rad.unwrap();
    let off = header.calibration.pitch_offset_rad;
    assert!(lo >= off - 1e-9 && hi <= off + 1e-6 * n as f64, "{lo} {hi}");
}

// LDA-C bags

#[test]
fn a_damaged_word_id_does_not_size_the_lda_tables() {
    use tiltscan_learner::lda::{LdaParams, train};
    use tiltscan_learner::ldac;
    // One bag whose word id lost its separator to a neighbour's digits: without a vocabulary
    // size, W is the largest id plus one, and training reserved 4·10^9 × 8 count cells.
    let text = "2 0:3 4000000000:1\n1 1:2\n";
    let docs = ldac::read(text.as_bytes(), Path::new("bags.ldac")).unwrap();
    let err = train(&docs, &LdaParams::new(2), 1).unwrap_err().to_string();
    assert!(
        err.starts_with("4000000001 words × 2 topics need more than")
            && err.contains("word 4000000000 of document 0"),
        "{err}"
    );
    // The command names the file.
    let dir = tempfile::tempdir().unwrap();
    let bags = dir.path().join("bags.ldac");
    std::fs::write(&bags, text).unwrap();
    let out = crate::learn(&[
        "lda".as_ref(),
        "--input".as_ref(),
        bags.as_os_str(),
        "--topics".as_ref(),
        "2".as_ref(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains(&bags.display().to_string()) && stderr.contains("word 4000000000"),
        "{stderr}"
    );
}

// LDA-C text

#[test]
fn a_bag_file_that_is_not_text_names_the_line() {
    use tiltscan_learner::ldac;
    let bytes = b"1 0:1\n2 1:1 2:\xff\xfe\n";
    let err = ldac::read(&bytes[..], Path::new("bags.ldac")).unwrap_err();
    assert_eq!(err.to_string(), "bags.ldac:2: not UTF-8 text");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn damaged_bag_files_never_panic(d in damages()) {
        use tiltscan_learner::ldac;
        let text = b"3 0:1 5:2 7:1\n0\n2 1:4 3:1\n";
        let bytes = apply(text, &d);
        if let Err(e) = ldac::read(bytes.as_slice(), Path::new("bags.ldac")) {
            let msg = e.to_string();
            prop_assert!(msg.starts_with("bags.ldac"), "{}", msg);
        }
    }
}
