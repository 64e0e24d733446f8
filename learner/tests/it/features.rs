//! Integration tests of the learner's front half on real data: import, background removal,
//! segmentation, normals, spin images, vocabulary, similarity.

// Helpers outside #[test] functions unwrap too; clippy.toml only covers the test functions.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_learner::background::{PlaneParams, remove_planes};
use tiltscan_learner::cloud::Cloud;
use tiltscan_learner::io;
use tiltscan_learner::segment::{SegmentParams, euclidean};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(rel)
}

const TABLE: &str = "pcl_table_scene_lms400/table_scene_lms400_downsampled.pcd";
const SCANS: [(&str, usize); 3] = [
    ("uos_3dtk_kurt3d/scan000.3d", 77_987),
    ("uos_3dtk_kurt3d/scan001.3d", 78_320),
    ("uos_3dtk_kurt3d/scan002.3d", 78_118),
];

/// PCL's cluster-extraction tutorial on the same cloud, with its parameters.
fn table_clusters(seed: u64) -> (Vec<usize>, Vec<usize>) {
    let imp = io::read(&fixture(TABLE)).unwrap();
    assert_eq!(imp.cloud.len(), 41_049);
    let params = PlaneParams::new(2, 0.02, 100).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let planes = remove_planes(imp.cloud.positions(), &params, &mut rng);
    let rest = imp.cloud.select(&planes.remaining);
    let seg = euclidean(
        rest.positions(),
        &SegmentParams::new(0.02, 100, 25_000).unwrap(),
    )
    .unwrap();
    (
        planes.planes.iter().map(|p| p.inliers).collect(),
        seg.segments.iter().map(Vec::len).collect(),
    )
}

#[test]
fn table_scene_gives_pcl_tutorial_objects() {
    let expected = [4_883.0, 1_386.0, 320.0, 290.0, 120.0];
    for seed in 0..4 {
        let (planes, sizes) = table_clusters(seed);
        eprintln!("seed {seed}: planes {planes:?} clusters {sizes:?}");
        assert_eq!(sizes.len(), 5, "seed {seed}: {sizes:?}");
        for (got, want) in sizes.iter().zip(expected) {
            let rel = (*got as f64 - want).abs() / want;
            assert!(rel <= 0.10, "seed {seed}: {sizes:?} vs {expected:?}");
        }
    }
}

#[test]
fn kurt3d_scans_import_as_range_images() {
    for (rel, valid) in SCANS {
        let imp = io::read(&fixture(rel)).unwrap();
        assert_eq!(imp.cloud.len(), valid, "{rel}");
        assert_eq!(imp.cloud.len() + imp.dropped, 226 * 360, "{rel}");
        let idx = imp.cloud.scan_beam().unwrap();
        assert!(idx.iter().all(|&[l, b]| l < 226 && b < 360));
        assert_eq!(idx.last().map(|i| i[0]), Some(225));
    }
}

#[test]
fn kurt3d_scan_separates_floor_walls_and_objects() {
    let imp = io::read(&fixture(SCANS[0].0)).unwrap();
    let params = PlaneParams::new(4, 0.04, 300).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let r = remove_planes(imp.cloud.positions(), &params, &mut rng);
    assert_eq!(r.planes.len(), 4);
    // The corridor: two walls (normals along y) and floor and ceiling (normals along z), the
    // floor below the sensor, the ceiling above it.
    let walls: Vec<_> = r
        .planes
        .iter()
        .filter(|p| p.normal[1].abs() > 0.99)
        .collect();
    let flats: Vec<f64> = r
        .planes
        .iter()
        .filter(|p| p.normal[2].abs() > 0.99)
        .map(|p| -p.offset / p.normal[2])
        .collect();
    assert_eq!(walls.len(), 2, "{:?}", r.planes);
    assert!(
        flats.iter().any(|&z| (-0.8..-0.3).contains(&z)),
        "floor: {flats:?}"
    );
    assert!(
        flats.iter().any(|&z| (1.5..2.5).contains(&z)),
        "ceiling: {flats:?}"
    );
    let removed: usize = r.planes.iter().map(|p| p.inliers).sum();
    assert!(
        removed > imp.cloud.len() / 2,
        "planes hold most of a corridor: {removed}"
    );
    let rest = imp.cloud.select(&r.remaining);
    let seg = euclidean(
        rest.positions(),
        &SegmentParams::new(0.1, 50, 20_000).unwrap(),
    )
    .unwrap();
    assert!(
        (5..200).contains(&seg.segments.len()),
        "{}",
        seg.segments.len()
    );
    assert!(seg.oversized.is_empty());
    // Segments are small against the corridor: door frames, wall pieces, objects.
    assert!(seg.segments[0].len() < 10_000);
}

mod normals_and_spin {
    use super::*;
    use nalgebra::{Matrix3, SymmetricEigen};
    use proptest::prelude::*;
    use rand::RngExt;
    use tiltscan_learner::cloud::Cloud;
    use tiltscan_learner::normals::{NormalParams, estimate};
    use tiltscan_learner::spin::{SpinKind, SpinParams, words};

    /// A bumpy noisy surface patch plus a few isolated points, seen from above.
    pub fn surface(seed: u64, n: usize) -> Vec<[f64; 3]> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut pts: Vec<[f64; 3]> = (0..n)
            .map(|_| {
                let x: f64 = rng.random_range(0.0..1.0);
                let y: f64 = rng.random_range(0.0..1.0);
                let z = 0.2 * (3.0 * x).sin() * (2.0 * y).cos() + rng.random_range(-0.005..0.005);
                [x, y, z]
            })
            .collect();
        pts.extend([[5.0, 5.0, 5.0], [5.01, 5.0, 5.0], [-3.0, 0.0, 0.0]]);
        pts
    }

    /// Brute force: every pair, two-pass covariance, nalgebra's eigen-decomposition.
    pub fn reference_normals(pts: &[[f64; 3]], origin: [f64; 3], r: f64) -> Vec<Option<[f64; 3]>> {
        pts.iter()
            .map(|p| {
                let nb: Vec<&[f64; 3]> = pts
                    .iter()
                    .filter(|x| (0..3).map(|k| (x[k] - p[k]).powi(2)).sum::<f64>() <= r * r)
                    .collect();
                if nb.len() < 3 {
                    return None;
                }
                let mut mean = [0.0; 3];
                for x in &nb {
                    for k in 0..3 {
                        mean[k] += x[k] / nb.len() as f64;
                    }
                }
                let mut c = Matrix3::zeros();
                for x in &nb {
                    for a in 0..3 {
                        for b in 0..3 {
                            c[(a, b)] += (x[a] - mean[a]) * (x[b] - mean[b]) / nb.len() as f64;
                        }
                    }
                }
                let e = SymmetricEigen::new(c);
                let v = e.eigenvectors.column(e.eigenvalues.imin());
                let mut n: [f64; 3] = [v[0], v[1], v[2]];
                let to: f64 = (0..3).map(|k| n[k] * (origin[k] - p[k])).sum();
                if to < 0.0 {
                    n = n.map(|c: f64| -c);
                }
                Some(n)
            })
            .collect()
    }

    /// Brute force spin words, straight from the definitions in DESIGN §5.
    pub fn reference_words(
        pts: &[[f64; 3]],
        normals: &[Option<[f64; 3]>],
        kind: SpinKind,
        s: f64,
        k: usize,
        v: usize,
    ) -> Vec<Option<Vec<u16>>> {
        let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        (0..pts.len())
            .map(|i| {
                let n = normals[i]?;
                let mut count = vec![0u32; k * k];
                let mut angles: Vec<Vec<f64>> = vec![Vec::new(); k * k];
                for j in 0..pts.len() {
                    let d = [
                        pts[j][0] - pts[i][0],
                        pts[j][1] - pts[i][1],
                        pts[j][2] - pts[i][2],
                    ];
                    let beta = dot(&n, &d);
                    let alpha = (dot(&d, &d) - beta * beta).max(0.0).sqrt();
                    if alpha >= s || beta.abs() >= s {
                        continue;
                    }
                    let col = ((alpha / s * k as f64) as usize).min(k - 1);
                    let row = (((beta + s) / (2.0 * s) * k as f64) as usize).min(k - 1);
                    count[row * k + col] += 1;
                    if let Some(m) = normals[j] {
                        angles[row * k + col]
                            .push(dot(&n, &m).clamp(-1.0, 1.0).acos().to_degrees());
                    }
                }
                let lv = |x: f64| ((x * v as f64) as usize).min(v - 1) as u16;
                Some(match kind {
                    SpinKind::Counts => {
                        let max = *count.iter().max().unwrap();
                        count
                            .iter()
                            .map(|&c| lv(f64::from(c) / f64::from(max)))
                            .collect()
                    }
                    _ => angles
                        .iter()
                        .map(|a| {
                            if a.is_empty() {
                                v as u16
                            } else {
                                lv(a.iter().sum::<f64>() / a.len() as f64 / 180.0)
                            }
                        })
                        .collect(),
                })
            })
            .collect()
    }

    #[test]
    fn normals_equal_brute_force_reference() {
        for seed in 0..3 {
            let pts = surface(seed, 1500);
            let origin = [0.4, 0.6, 3.0];
            let cloud = Cloud::new(pts.clone(), origin).unwrap();
            let got = estimate(&cloud, &NormalParams::new(0.08).unwrap()).unwrap();
            let want = reference_normals(&pts, origin, 0.08);
            assert_eq!(got.too_few, 3, "the pair at (5, 5, 5) and the lone point");
            assert_eq!(got.degenerate, 0);
            for (i, (g, w)) in got.normals.iter().zip(&want).enumerate() {
                match (g, w) {
                    (Some(g), Some(w)) => {
                        let d: f64 = (0..3).map(|k| g[k] * w[k]).sum();
                        assert!(d > 1.0 - 1e-9, "point {i}: {g:?} vs {w:?}");
                        assert!(g[2] > 0.0, "faces the sensor above");
                    }
                    (None, None) => assert!(i >= 1500, "point {i}"),
                    _ => panic!("point {i}: {g:?} vs {w:?}"),
                }
            }
        }
    }

    #[test]
    fn spin_images_equal_brute_force_reference() {
        let pts = surface(5, 800);
        let normals = reference_normals(&pts, [0.5, 0.5, 3.0], 0.1);
        for (kind, s, k, v) in [
            (SpinKind::Counts, 0.2, 3, 5),
            (SpinKind::Counts, 0.1, 5, 9),
            (SpinKind::Angles, 0.2, 3, 5),
            (SpinKind::Angles, 0.15, 4, 27),
        ] {
            let params = SpinParams::new(kind, s, k, v).unwrap();
            let got = words(&pts, &normals, &params).unwrap();
            let want = reference_words(&pts, &normals, kind, s, k, v);
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.as_deref(),
                    w.as_deref(),
                    "point {i}, {kind:?} s={s} k={k} v={v}"
                );
            }
        }
    }

    fn rotation(a: f64, b: f64, c: f64) -> [[f64; 3]; 3] {
        let (sa, ca, sb, cb, sc, cc) = (a.sin(), a.cos(), b.sin(), b.cos(), c.sin(), c.cos());
        // R = Rz(a) · Ry(b) · Rx(c).
        [
            [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
            [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
            [-sb, cb * sc, cb * cc],
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(12))]
        #[test]
        fn words_are_invariant_under_rigid_motion(
            seed in 0u64..1000,
            a in -3.1f64..3.1, b in -1.5f64..1.5, c in -3.1f64..3.1,
            t in prop::array::uniform3(-20.0f64..20.0),
            angles in any::<bool>(),
        ) {
            let kind = if angles { SpinKind::Angles } else { SpinKind::Counts };
            let params = SpinParams::new(kind, 0.15, 3, 7).unwrap();
            let normal_params = NormalParams::new(0.1).unwrap();
            let cloud = Cloud::new(surface(seed, 400), [0.5, 0.5, 4.0]).unwrap();
            let mut moved = cloud.clone();
            moved.transform(rotation(a, b, c), t);
            let n0 = estimate(&cloud, &normal_params).unwrap().normals;
            let n1 = estimate(&moved, &normal_params).unwrap().normals;
            let w0 = words(cloud.positions(), &n0, &params).unwrap();
            let w1 = words(moved.positions(), &n1, &params).unwrap();
            prop_assert!(w0.iter().filter(|w| w.is_some()).count() > 350);
            prop_assert_eq!(w0, w1);
        }
    }
}

mod readers {
    use super::*;
    use rand::RngExt;
    use tiltscan_learner::cloud::Cloud;
    use tiltscan_learner::io::pcd::{self, PcdEncoding};
    use tiltscan_learner::io::ply::{self, PlyEncoding};
    use tiltscan_learner::io::{Location, ReadError, uos, xyz};

    fn table() -> Cloud {
        io::read(&fixture(TABLE)).unwrap().cloud
    }

    /// The table cloud with normals, segments and labels on some points, as the pipeline
    /// exports it.
    fn decorated(n: usize) -> Cloud {
        let c = table();
        let idx: Vec<usize> = (0..n.min(c.len())).collect();
        let mut c = c.select(&idx);
        let len = c.len();
        c.set_normals(
            (0..len)
                .map(|i| (i % 3 != 0).then_some([0.0, 0.6, 0.8]))
                .collect(),
        )
        .unwrap();
        c.set_segments(
            (0..len)
                .map(|i| (i % 5 != 0).then_some((i % 7) as u32))
                .collect(),
        )
        .unwrap();
        c.set_labels((0..len).map(|i| (i % 2 == 0).then_some(3)).collect())
            .unwrap();
        c
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tiltscan-features-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn f32s(c: &Cloud) -> Vec<[f32; 3]> {
        c.positions().iter().map(|p| p.map(|v| v as f32)).collect()
    }

    /// A cloud without normals (run's and classify's labelled scenes) is written to PLY without
    /// `nx ny nz`: they were all zero, which viewers take for normals.
    #[test]
    fn a_ply_of_a_cloud_without_normals_has_no_normal_properties() {
        let with = decorated(50);
        let mut without = Cloud::new(with.positions().to_vec(), [0.0; 3]).unwrap();
        without
            .set_segments(with.segments().unwrap().to_vec())
            .unwrap();
        for (cloud, has) in [(&with, true), (&without, false)] {
            for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
                let mut bytes = Vec::new();
                ply::write_to(&mut bytes, cloud, enc).unwrap();
                let end = bytes.windows(10).position(|w| w == b"end_header").unwrap();
                let header = String::from_utf8_lossy(&bytes[..end]);
                for n in ["nx", "ny", "nz"] {
                    assert_eq!(
                        header.contains(&format!("property float {n}\n")),
                        has,
                        "{header}"
                    );
                }
                let path = temp(&format!("normals-{has}-{enc:?}.ply"));
                std::fs::write(&path, &bytes).unwrap();
                let back = io::read(&path).unwrap().cloud;
                assert_eq!(back.normals().is_some(), has);
                assert_eq!(f32s(&back), f32s(cloud));
                assert_eq!(back.segments(), cloud.segments());
            }
        }
    }

    #[test]
    fn exports_read_back_with_every_field() {
        let c = decorated(3000);
        type Export<'a> = Box<dyn Fn(&Path) + 'a>;
        let checks: Vec<(PathBuf, Export<'_>)> = vec![
            (
                temp("a.ply"),
                Box::new(|p| ply::write(p, &c, PlyEncoding::Ascii).unwrap()),
            ),
            (
                temp("b.ply"),
                Box::new(|p| ply::write(p, &c, PlyEncoding::BinaryLittleEndian).unwrap()),
            ),
            (
                temp("a.pcd"),
                Box::new(|p| pcd::write(p, &c, PcdEncoding::Ascii).unwrap()),
            ),
            (
                temp("b.pcd"),
                Box::new(|p| pcd::write(p, &c, PcdEncoding::Binary).unwrap()),
            ),
            (
                temp("c.pcd"),
                Box::new(|p| pcd::write(p, &c, PcdEncoding::BinaryCompressed).unwrap()),
            ),
        ];
        for (path, write) in checks {
            write(&path);
            let back = io::read(&path).unwrap().cloud;
            assert_eq!(f32s(&back), f32s(&c), "{}", path.display());
            let normals_back: Vec<Option<[f32; 3]>> = back
                .normals()
                .unwrap()
                .iter()
                .map(|n| n.map(|v| v.map(|x| x as f32)))
                .collect();
            let normals: Vec<Option<[f32; 3]>> = c
                .normals()
                .unwrap()
                .iter()
                .map(|n| n.map(|v| v.map(|x| x as f32)))
                .collect();
            assert_eq!(normals_back, normals, "{}", path.display());
            assert_eq!(back.segments(), c.segments(), "{}", path.display());
            assert_eq!(back.labels(), c.labels(), "{}", path.display());
            let colours = back.colours().unwrap();
            assert_eq!(colours[1], io::segment_colour(1), "{}", path.display());
            assert_eq!(colours[0], [160, 160, 160], "background is grey");
        }
    }

    /// The location and message of a malformed-file error (without dumping a whole cloud).
    fn malformed(r: Result<io::Import, ReadError>) -> (Location, String) {
        match r {
            Err(ReadError::Malformed {
                location, message, ..
            }) => (location, message),
            Err(other) => panic!("expected a malformed-file error, got {other}"),
            Ok(imp) => panic!("expected an error, read {} points", imp.cloud.len()),
        }
    }

    #[test]
    fn truncated_and_corrupted_pcd_files_are_clear_errors() {
        let path = fixture(TABLE);
        let bytes = std::fs::read(&path).unwrap();
        let name = Path::new("table.pcd");
        // Cut in the header, in the middle of a data line, and at a line boundary. (Text cut
        // inside the last number of the last line still parses: that one is undetectable.)
        let e = pcd::parse(name, &bytes[..100]).err().unwrap();
        assert!(e.to_string().starts_with("table.pcd: "), "{e}");
        let mid = bytes.len() / 2;
        let cut_line = mid + bytes[mid..].iter().position(|&b| b == b'\n').unwrap() + 1;
        for cut in [mid, cut_line, bytes.len() - 40] {
            let (loc, msg) = malformed(pcd::parse(name, &bytes[..cut]));
            assert!(
                matches!(loc, Location::Line(_) | Location::End),
                "{loc:?} {msg}"
            );
        }
        // A letter in a number on line 5000 (11 header lines, so point 4989).
        let text = String::from_utf8(bytes.clone()).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        let bad = lines[4999].replacen('.', "x", 1);
        lines[4999] = &bad;
        let (loc, msg) = malformed(pcd::parse(name, lines.join("\n").as_bytes()));
        assert_eq!(loc, Location::Line(5000), "{msg}");
        // Binary and compressed copies: truncated, and a POINTS count the payload cannot hold.
        let c = table();
        for (enc, label) in [
            (PcdEncoding::Binary, "b"),
            (PcdEncoding::BinaryCompressed, "c"),
        ] {
            let p = temp(&format!("t{label}.pcd"));
            pcd::write(&p, &c, enc).unwrap();
            let b = std::fs::read(&p).unwrap();
            let (loc, msg) = malformed(pcd::parse(name, &b[..b.len() - 100]));
            assert!(matches!(loc, Location::Byte(_)), "{loc:?} {msg}");
            let t = String::from_utf8_lossy(&b).replacen("POINTS 41049", "POINTS 99999999", 1);
            let mut grown = b.clone();
            let at = t.find("POINTS 99999999").unwrap();
            grown.splice(at..at + "POINTS 41049".len(), "POINTS 99999999".bytes());
            assert!(pcd::parse(name, &grown).is_err());
        }
    }

    #[test]
    fn truncated_and_corrupted_ply_xyz_and_uos_files_are_clear_errors() {
        let c = decorated(2000);
        let name = Path::new("t.ply");
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let p = temp("t.ply");
            ply::write(&p, &c, enc).unwrap();
            let b = std::fs::read(&p).unwrap();
            assert_eq!(ply::parse(name, &b).unwrap().cloud.len(), 2000);
            let (loc, msg) = malformed(ply::parse(name, &b[..b.len() * 2 / 3]));
            match enc {
                PlyEncoding::Ascii => assert!(matches!(loc, Location::Line(_)), "{loc:?} {msg}"),
                _ => assert!(
                    matches!(loc, Location::Byte(_) | Location::End),
                    "{loc:?} {msg}"
                ),
            }
            assert!(ply::parse(name, &b[..40]).is_err());
        }
        // XYZ text from the table scene.
        let text: String = table()
            .positions()
            .iter()
            .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
            .collect();
        let name = Path::new("t.xyz");
        assert_eq!(
            xyz::parse(name, text.as_bytes()).unwrap().cloud.len(),
            41_049
        );
        let line_start = text.match_indices('\n').nth(99).unwrap().0 + 1;
        let cut = line_start + text[line_start..].find(' ').unwrap();
        let (loc, _) = malformed(xyz::parse(name, &text.as_bytes()[..cut]));
        assert_eq!(loc, Location::Line(101));
        // 3DTK: cut mid-file, and a corrupted number.
        let b = std::fs::read(fixture(SCANS[1].0)).unwrap();
        let name = Path::new("scan001.3d");
        let (loc, msg) = malformed(uos::parse(name, &b[..b.len() / 3], 360));
        assert!(
            matches!(loc, Location::Line(_) | Location::End),
            "{loc:?} {msg}"
        );
        let mut bad = b.clone();
        let at = b
            .iter()
            .enumerate()
            .filter(|&(_, &c)| c == b'\n')
            .nth(41_999)
            .unwrap()
            .0
            + 1;
        bad[at] = b'#';
        bad[at + 1] = b'!';
        // A line turned into a comment drops a reading: the range image no longer closes.
        let (loc, msg) = malformed(uos::parse(name, &bad, 360));
        assert_eq!(loc, Location::End, "{msg}");
        bad[at] = b'q';
        let (loc, _) = malformed(uos::parse(name, &bad, 360));
        assert_eq!(loc, Location::Line(42_001));
    }

    #[test]
    fn readers_never_panic_on_mutated_real_files() {
        let small = decorated(300);
        let mut inputs: Vec<(&str, Vec<u8>)> = Vec::new();
        for (enc, ext) in [
            (PcdEncoding::Ascii, "pcd"),
            (PcdEncoding::Binary, "pcd"),
            (PcdEncoding::BinaryCompressed, "pcd"),
        ] {
            let p = temp(&format!("m{enc:?}.{ext}"));
            pcd::write(&p, &small, enc).unwrap();
            inputs.push(("pcd", std::fs::read(&p).unwrap()));
        }
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let p = temp(&format!("m{enc:?}.ply"));
            ply::write(&p, &small, enc).unwrap();
            inputs.push(("ply", std::fs::read(&p).unwrap()));
        }
        let scan = std::fs::read(fixture(SCANS[2].0)).unwrap();
        let lines_3600 = scan
            .iter()
            .enumerate()
            .filter(|&(_, &c)| c == b'\n')
            .nth(3599)
            .unwrap()
            .0
            + 1;
        inputs.push(("3d", scan[..lines_3600].to_vec()));
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
        for (kind, bytes) in &inputs {
            for round in 0..150 {
                let mut m = bytes.clone();
                match round % 3 {
                    0 => m.truncate(rng.random_range(0..m.len())),
                    1 => {
                        for _ in 0..rng.random_range(1..8) {
                            let at = rng.random_range(0..m.len());
                            m[at] = rng.random();
                        }
                    }
                    _ => {
                        let at = rng.random_range(0..m.len());
                        m.insert(at, rng.random());
                    }
                }
                let name = Path::new("m");
                // Any result is fine; a panic fails the test.
                let _ = match *kind {
                    "pcd" => pcd::parse(name, &m).map(|i| i.cloud.len()),
                    "ply" => ply::parse(name, &m).map(|i| i.cloud.len()),
                    _ => uos::parse(name, &m, 360).map(|i| i.cloud.len()),
                };
            }
        }
    }
}

#[test]
fn segment_cli_prints_the_documented_json() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
        .args([
            "segment",
            fixture(TABLE).to_str().unwrap(),
            "--json",
            "--seed",
            "3",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let planes = v["planes"].as_array().unwrap();
    assert_eq!(planes.len(), 2);
    assert!(planes[0]["inliers"].as_u64().unwrap() > 20_000);
    let segs = v["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 5);
    assert_eq!(segs[1]["points"].as_u64(), Some(1_386));
    assert_eq!(segs[0]["centroid"].as_array().unwrap().len(), 3);

    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
        .args(["segment", fixture(TABLE).to_str().unwrap(), "--gap", "0"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("gap must be positive"));
}

#[test]
fn kurt3d_poses_register_consecutive_scans() {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use tiltscan_learner::io::uos;
    let load = |k: usize, pose: Option<([[f64; 3]; 3], [f64; 3])>| {
        let mut c = io::read(&fixture(SCANS[k].0)).unwrap().cloud;
        if let Some((r, t)) = pose {
            c.transform(r, t);
        }
        c
    };
    let pose = |k: usize| {
        uos::read_pose(&fixture(&SCANS[k].0.replace(".3d", ".pose")))
            .unwrap()
            .robot_motion()
    };
    let base = load(0, Some(pose(0)));
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(base.positions()).unwrap();
    let median_gap = |c: &Cloud| {
        // Points 2–6 m from the sensor, where both scans see the corridor densely.
        let o = c.origin_of(0);
        let mut d: Vec<f64> = c
            .positions()
            .iter()
            .filter(|p| {
                let r2: f64 = (0..3).map(|k| (p[k] - o[k]).powi(2)).sum();
                (4.0..36.0).contains(&r2)
            })
            .step_by(7)
            .map(|p| {
                tree.query(p)
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute()
                    .distance
                    .sqrt()
            })
            .collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    };
    let (r, t) = pose(1);
    let posed = median_gap(&load(1, Some((r, t))));
    let translated = median_gap(&load(
        1,
        Some(([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t)),
    ));
    let rt = [0, 1, 2].map(|i| [0, 1, 2].map(|j| r[j][i]));
    let transposed = median_gap(&load(1, Some((rt, t))));
    let backwards = median_gap(&load(1, Some((r, t.map(|v| -v)))));
    eprintln!(
        "median gap: posed {posed}, translation only {translated}, transposed rotation \
         {transposed}, translated backwards {backwards}"
    );
    // The rotation (a degree or so) is right: without it, or inverted, the scans fit worse.
    assert!(posed < translated && posed < transposed, "{posed}");
    // The translation's direction is right. (Its length along the corridor barely moves this
    // median: walls parallel to the motion fit at any offset along them.)
    assert!(backwards > 3.0 * posed, "{backwards} vs {posed}");
    assert!(posed < 0.06, "{posed}");
}

mod scenes {
    use std::collections::BTreeMap;

    use tiltscan_learner::io::scene;
    use tiltscan_protocol::scene::{
        Calibration, CaptureSettings, HingeInfo, PitchSample, RangeUnit, ScanField, ScanRecord,
        ScannerInfo, SceneHeader, SceneOutcome, SceneWriter, Strategy, read_scene,
    };
    use tiltscan_protocol::sick::Condition;

    fn header(strategy: Strategy, field: ScanField) -> SceneHeader {
        SceneHeader {
            scene: 1,
            started_wall_ns: 0,
            started_monotonic_ns: 0,
            scanner: ScannerInfo {
                type_string: "LMS291;S05".into(),
                field,
                units: RangeUnit::Millimetre,
                measuring_mode: 0,
                baud: 500_000,
                interlaced: false,
                mirror_turn_ns: 13_320_000,
            },
            hinge: HingeInfo {
                module_id: 11,
                description: "test".into(),
                min_rad: -1.0,
                max_rad: 1.0,
            },
            capture: CaptureSettings {
                strategy,
                pitch_from_rad: -0.2,
                pitch_to_rad: 0.2,
                pitch_step_rad: 0.02,
            },
            calibration: Calibration {
                hinge_height_m: 0.5,
                mirror_offset_m: [0.05, 0.0, 0.12],
                pitch_offset_rad: 0.01,
            },
            software: "test".into(),
            notes: BTreeMap::new(),
        }
    }

    /// A scene of a wall at x = 3 m: each value's range is cast along its own beam at the pitch
    /// its mirror turn had, in millimetres; every 10th value is "no echo" (all 13 bits set).
    fn wall_scene(strategy: Strategy, field: ScanField) -> Vec<u8> {
        let h = header(strategy, field);
        let cal = h.calibration;
        let mut w = SceneWriter::new(Vec::new(), &h).unwrap();
        for seq in 0..21u32 {
            let t0 = 1_000_000_000 + u64::from(seq) * 60_000_000;
            let pitch = -0.2 + f64::from(seq) * 0.02;
            // The hinge moves 0.02 rad per 60 ms during a continuous sweep.
            let samples = vec![
                PitchSample {
                    monotonic_ns: t0 - 60_000_000,
                    pitch_rad: pitch - 0.02,
                },
                PitchSample {
                    monotonic_ns: t0 + 60_000_000,
                    pitch_rad: pitch + 0.02,
                },
            ];
            let mut rec = ScanRecord {
                sequence: seq,
                received_monotonic_ns: t0 + 1_000_000,
                acquired_monotonic_ns: t0,
                wall_ns: 0,
                pitch_rad: pitch,
                pitch_samples: samples,
                field,
                units: RangeUnit::Millimetre,
                partial: None,
                status: 0,
                scanner_counters: None,
                ranges: Vec::new(),
            };
            for i in 0..field.count {
                let p = match strategy {
                    Strategy::StepAndScan => pitch,
                    Strategy::ContinuousSweep => {
                        let t = rec.value_time_ns(i, h.scanner.mirror_turn_ns) as f64;
                        pitch + 0.02 * (t - t0 as f64) / 60e6
                    }
                };
                let ray = cal.ray(p, field.angle_rad(i));
                let r = (3.0 - ray.origin[0]) / ray.direction[0];
                let mm = (r * 1000.0).round();
                rec.ranges
                    .push(if i % 10 == 0 || !(0.0..8000.0).contains(&mm) {
                        0x1FFF
                    } else {
                        mm as u16
                    });
            }
            w.write_scan(&rec).unwrap();
        }
        w.finish(1, SceneOutcome::Complete).unwrap()
    }

    #[test]
    fn scene_points_lie_on_the_scanned_wall() {
        let fields = [
            ScanField::variant(100, 25).unwrap(),
            ScanField::variant(180, 50).unwrap(),
        ];
        for strategy in [Strategy::StepAndScan, Strategy::ContinuousSweep] {
            for field in fields {
                let bytes = wall_scene(strategy, field);
                let s = scene::scene_cloud(&read_scene(bytes.as_slice()).unwrap()).unwrap();
                assert!(s.complete);
                assert_eq!(s.scans, 21);
                let c = &s.cloud;
                assert!(c.len() > 21 * usize::from(field.count) / 2, "{}", c.len());
                assert_eq!(c.len() + s.dropped, 21 * usize::from(field.count));
                for (i, p) in c.positions().iter().enumerate() {
                    // Millimetre rounding along a beam at most ~70° off the wall normal.
                    assert!((p[0] - 3.0).abs() < 0.0016, "{strategy:?} point {i}: {p:?}");
                    let o = c.origin_of(i);
                    assert!(o[0] < 0.1 && (o[2] - 0.62).abs() < 0.06, "{o:?}");
                }
                let index = c.scan_beam().unwrap();
                assert!(
                    index.iter().all(|[_, i]| i % 10 != 0),
                    "no-echo values are dropped"
                );
                assert_eq!(index[0][0], 0);
                let (lo, hi) = s.pitch_range_rad.unwrap();
                assert!(lo < -0.18 && hi > 0.2, "{lo} {hi}");
            }
        }
        // Reading the continuous sweep with the scan's single pitch instead would miss the wall.
        let field = fields[0];
        let bytes = wall_scene(Strategy::ContinuousSweep, field);
        let mut sc = read_scene(bytes.as_slice()).unwrap();
        sc.header.capture.strategy = Strategy::StepAndScan;
        let wrong = scene::scene_cloud(&sc).unwrap();
        let worst = wrong
            .cloud
            .positions()
            .iter()
            .map(|p| (p[0] - 3.0).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.005, "per-turn pitches matter: {worst}");
    }

    /// Scans the scanner flagged in their status byte (90h: front screen polluted) are read like
    /// any other; `inspect` names the scene, the condition and how many scans it was on, and
    /// leaves the info level (11h, what real units send while streaming normally) alone.
    #[test]
    fn inspect_names_the_scenes_whose_scans_the_scanner_flagged() {
        let field = ScanField::variant(180, 50).unwrap();
        let clean = wall_scene(Strategy::StepAndScan, field);
        let mut sc = read_scene(clean.as_slice()).unwrap();
        for scan in &mut sc.scans[5..12] {
            scan.status = 0x90;
        }
        sc.scans[0].status = 0x11;
        let mut w = SceneWriter::new(Vec::new(), &sc.header).unwrap();
        for scan in &sc.scans {
            w.write_scan(scan).unwrap();
        }
        let flagged = w.finish(1, SceneOutcome::Complete).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let corpus = tmp.path().join("corpus");
        std::fs::create_dir_all(corpus.join("scenes")).unwrap();
        let path = corpus.join("scenes/000000.scan");
        std::fs::write(&path, flagged).unwrap();
        std::fs::write(corpus.join("scenes/000001.scan"), &clean).unwrap();

        let s = scene::read(&path).unwrap();
        let whole = scene::scene_cloud(&read_scene(clean.as_slice()).unwrap()).unwrap();
        assert_eq!(s.conditions, [(Condition::Pollution, 7)]);
        assert_eq!(whole.conditions, []);
        assert_eq!(
            s.cloud.len(),
            whole.cloud.len(),
            "flagged scans are read all the same"
        );

        let (ok, text, stderr) = inspect(&[corpus.as_os_str()]);
        assert!(ok, "{stderr}");
        let line = format!(
            "{}: the scanner reported front screen polluted in 7 of 21 scans",
            path.display()
        );
        assert!(text.lines().any(|l| l == line), "{line:?} not in {text}");
        assert_eq!(text.matches("the scanner reported").count(), 1, "{text}");
        let v = inspect_json(&corpus);
        assert_eq!(
            v["flagged"],
            serde_json::json!([{
                "file": path,
                "scans": 21,
                "conditions": [{"condition": "front screen polluted", "scans": 7}]
            }])
        );
    }

    #[test]
    fn torn_scene_files_read_their_intact_scans() {
        let field = ScanField::variant(180, 50).unwrap();
        let bytes = wall_scene(Strategy::StepAndScan, field);
        let dir = std::env::temp_dir().join(format!("tiltscan-scene-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("scenes")).unwrap();
        std::fs::write(dir.join("scenes/000000.scan"), &bytes).unwrap();
        std::fs::write(
            dir.join("scenes/000001.scan.partial"),
            &bytes[..bytes.len() / 2],
        )
        .unwrap();
        let whole = scene::read(&dir.join("scenes/000000.scan")).unwrap();
        let torn = scene::read(&dir.join("scenes/000001.scan.partial")).unwrap();
        assert!(whole.complete && !torn.complete);
        assert!(torn.scans < whole.scans && torn.scans > 0);
        assert_eq!(scene::corpus_scene_files(&dir).unwrap().len(), 2);
        let err = scene::read(&dir.join("missing.scan"))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("missing.scan"), "{err}");
        std::fs::write(dir.join("junk.scan"), b"not a scene").unwrap();
        let err = scene::read(&dir.join("junk.scan"))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("junk.scan"), "{err}");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
            .args(["inspect", dir.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["scenes"], 2);
        assert_eq!(v["incomplete"], 1);
        assert_eq!(v["scans"].as_u64(), Some((whole.scans + torn.scans) as u64));
        assert_eq!(
            v["points"].as_u64(),
            Some((whole.cloud.len() + torn.cloud.len()) as u64)
        );
        assert!(v["pitch_min_deg"].as_f64().unwrap() < -10.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn inspect(args: &[&std::ffi::OsStr]) -> (bool, String, String) {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
            .arg("inspect")
            .args(args)
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8(out.stdout).unwrap(),
            String::from_utf8(out.stderr).unwrap(),
        )
    }

    fn inspect_json(path: &std::path::Path) -> serde_json::Value {
        let (ok, stdout, stderr) = inspect(&[path.as_os_str(), "--json".as_ref()]);
        assert!(ok, "{stderr}");
        serde_json::from_str(&stdout).unwrap()
    }

    /// A scene the daemon closed as interrupted is named with its footer's reason, in a corpus
    /// (text and JSON) and on its own, and not called "not closed"; a `.partial` still is. The
    /// empty `.partial` and the cut-off header a crash as a scene starts leaves are passed over
    /// with a warning (file, byte, why) and listed in the JSON, and the other scenes read; a
    /// file of other content in scenes/ stays an error, and so does the empty file read on its
    /// own.
    #[test]
    fn inspect_names_interrupted_scenes_and_passes_over_files_without_a_header() {
        let field = ScanField::variant(180, 50).unwrap();
        let whole = wall_scene(Strategy::StepAndScan, field);
        let sc = read_scene(whole.as_slice()).unwrap();
        let mut w = SceneWriter::new(Vec::new(), &sc.header).unwrap();
        for scan in &sc.scans[..5] {
            w.write_scan(scan).unwrap();
        }
        let stopped = SceneOutcome::Interrupted {
            reason: "stopped by request".into(),
        };
        let interrupted = w.finish(1, stopped).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let corpus = tmp.path().join("corpus");
        let scenes = corpus.join("scenes");
        std::fs::create_dir_all(&scenes).unwrap();
        let whole_path = scenes.join("000000.scan");
        std::fs::write(&whole_path, &whole).unwrap();
        let interrupted_path = scenes.join("000001.scan");
        std::fs::write(&interrupted_path, &interrupted).unwrap();
        let open_path = scenes.join("000002.scan.partial");
        std::fs::write(&open_path, &whole[..whole.len() / 2]).unwrap();
        let empty = scenes.join("000003.scan.partial");
        std::fs::write(&empty, b"").unwrap();
        let torn = scenes.join("000004.scan.partial");
        std::fs::write(&torn, &whole[..40]).unwrap();

        let (ok, text, stderr) = inspect(&[corpus.as_os_str()]);
        assert!(ok, "{stderr}");
        let first = text.lines().next().unwrap();
        assert_eq!(
            first,
            format!(
                "{}: corpus folder, 3 scenes in scenes/ (2 incomplete; 2 files passed over \
                 without an intact header, see the warnings)",
                corpus.display()
            )
        );
        for line in [
            format!(
                "{}: interrupted: stopped by request",
                interrupted_path.display()
            ),
            format!(
                "{}: not closed (its capture stopped early or is still running)",
                open_path.display()
            ),
        ] {
            assert!(text.lines().any(|l| l == line), "{line:?} not in {text}");
        }
        assert_eq!(text.matches("not closed").count(), 1, "{text}");
        let warnings: Vec<&str> = stderr.lines().collect();
        assert_eq!(warnings.len(), 2, "{stderr}");
        assert!(
            warnings[0].starts_with(&format!(
                "warning: {}: passed over: damaged at byte 0: the file is empty",
                empty.display()
            )),
            "{stderr}"
        );
        assert!(
            warnings[1].starts_with(&format!(
                "warning: {}: passed over: damaged at byte 12: no valid header record: the \
                 file ends inside a record (torn write)",
                torn.display()
            )),
            "{stderr}"
        );
        let v = inspect_json(&corpus);
        assert_eq!(v["scenes"], 3);
        assert_eq!(v["incomplete"], 2);
        assert_eq!(
            v["interrupted"],
            serde_json::json!([{"file": interrupted_path, "reason": "stopped by request"}])
        );
        assert_eq!(v["not_closed"], serde_json::json!([open_path]));
        let passed_over: Vec<(String, u64)> = v["passed_over"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                (
                    p["file"].as_str().unwrap().to_owned(),
                    p["offset"].as_u64().unwrap(),
                )
            })
            .collect();
        assert_eq!(
            passed_over,
            [
                (empty.display().to_string(), 0),
                (torn.display().to_string(), 12)
            ]
        );
        // The corpus's scenes/ read as a folder passes over the same files.
        let v = inspect_json(&scenes);
        assert_eq!(v["scenes"], 3);
        assert_eq!(v["passed_over"].as_array().unwrap().len(), 2);

        // On its own: interrupted with its reason; a partial not closed.
        let (ok, text, _) = inspect(&[interrupted_path.as_os_str()]);
        assert!(ok);
        assert_eq!(
            text.lines().next().unwrap(),
            format!(
                "{}: scene file, interrupted: stopped by request",
                interrupted_path.display()
            )
        );
        let (ok, text, _) = inspect(&[open_path.as_os_str()]);
        assert!(ok);
        assert!(
            text.starts_with(&format!(
                "{}: scene file, incomplete (not closed: ",
                open_path.display()
            )),
            "{text}"
        );
        // A file given on its own keeps its error.
        let (ok, _, stderr) = inspect(&[empty.as_os_str()]);
        assert!(!ok);
        assert!(
            stderr.contains(&format!(
                "{}: byte 0: not a tiltscan scene file",
                empty.display()
            )),
            "{stderr}"
        );
        // Real content that is no scene file is an error, not passed over.
        let junk = scenes.join("000005.scan");
        std::fs::write(&junk, "not a scene file at all\n".repeat(400)).unwrap();
        let (ok, _, stderr) = inspect(&[corpus.as_os_str()]);
        assert!(!ok);
        assert!(
            stderr.contains(&format!(
                "{}: byte 0: not a tiltscan scene file",
                junk.display()
            )),
            "{stderr}"
        );
        // Nothing left to read: an error naming the files passed over.
        for f in [&whole_path, &interrupted_path, &open_path, &junk] {
            std::fs::remove_file(f).unwrap();
        }
        let (ok, _, stderr) = inspect(&[corpus.as_os_str()]);
        assert!(!ok);
        assert!(
            stderr.contains(&format!(
                "{}: no scene to read: no scene file in it has an intact header",
                scenes.display()
            )) && stderr.contains("000004.scan.partial: damaged at byte 12"),
            "{stderr}"
        );
    }

    /// `inspect` says what it read (a corpus folder, a folder of scene files, a scene file),
    /// names a path that is not there and a folder that is no corpus, and takes scenes without a
    /// single scan (a capture stopped before its first) without inventing a sensor origin.
    #[test]
    fn inspect_tells_corpus_folder_from_scene_file_and_takes_scenes_without_scans() {
        let field = ScanField::variant(180, 50).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let corpus = tmp.path().join("corpus");
        let scenes = corpus.join("scenes");
        std::fs::create_dir_all(&scenes).unwrap();
        let whole_path = scenes.join("000000.scan");
        std::fs::write(&whole_path, wall_scene(Strategy::StepAndScan, field)).unwrap();
        let h = header(Strategy::StepAndScan, field);
        // Closed as complete before its first scan, and cut after its header.
        let closed = SceneWriter::new(Vec::new(), &h)
            .unwrap()
            .finish(1, SceneOutcome::Complete)
            .unwrap();
        let closed_path = scenes.join("000001.scan");
        std::fs::write(&closed_path, closed).unwrap();
        let mut open = SceneWriter::new(Vec::new(), &h).unwrap();
        let open_path = scenes.join("000002.scan.partial");
        std::fs::write(&open_path, open.get_mut().clone()).unwrap();
        let whole = scene::read(&whole_path).unwrap();

        let (ok, text, stderr) = inspect(&[corpus.as_os_str()]);
        assert!(ok, "{stderr}");
        let first = text.lines().next().unwrap();
        assert_eq!(
            first,
            format!(
                "{}: corpus folder, 3 scenes in scenes/ (1 incomplete)",
                corpus.display()
            )
        );
        assert!(!text.contains("scene file"), "{text}");
        assert!(
            text.contains(&format!(
                "2 scenes without a scan: {}, {}",
                closed_path.display(),
                open_path.display()
            )),
            "{text}"
        );
        assert!(
            text.contains(&format!(
                "sensor origins: {}\n",
                whole.cloud.origins().len()
            )),
            "{text}"
        );
        let v = inspect_json(&corpus);
        assert_eq!(v["kind"], "corpus");
        assert_eq!(
            (v["scenes"].as_u64(), v["incomplete"].as_u64()),
            (Some(3), Some(1))
        );
        assert_eq!(v["scans"].as_u64(), Some(whole.scans as u64));
        assert_eq!(
            v["origins"].as_u64(),
            Some(whole.cloud.origins().len() as u64)
        );
        assert_eq!(v["no_scans"].as_array().unwrap().len(), 2);

        // A corpus's scenes/ folder itself is a folder of scene files, said so.
        let (ok, text, _) = inspect(&[scenes.as_os_str()]);
        assert!(ok);
        assert!(
            text.starts_with(&format!(
                "{}: folder of scene files (not a corpus: no scenes/ in it), 3 scenes",
                scenes.display()
            )),
            "{text}"
        );
        assert_eq!(inspect_json(&scenes)["kind"], "scene folder");

        // One scene file of no scans: no points, no origin, no zeros dressed up as data.
        for (path, state) in [(&closed_path, "complete"), (&open_path, "incomplete")] {
            let (ok, text, stderr) = inspect(&[path.as_os_str()]);
            assert!(ok, "{stderr}");
            assert!(
                text.starts_with(&format!("{}: scene file, {state}", path.display())),
                "{text}"
            );
            assert!(text.contains("no scans, so no points"), "{text}");
            for nonsense in ["sensor origins", "0 scans", "bounding box", "°"] {
                assert!(!text.contains(nonsense), "{nonsense}: {text}");
            }
            let v = inspect_json(path);
            assert_eq!(v["kind"], "scene file");
            assert_eq!(
                (
                    v["scans"].as_u64(),
                    v["points"].as_u64(),
                    v["origins"].as_u64()
                ),
                (Some(0), Some(0), Some(0))
            );
        }
        let (ok, text, _) = inspect(&[whole_path.as_os_str()]);
        assert!(ok);
        assert!(text.starts_with(&format!("{}: scene file, complete\n", whole_path.display())));

        // A path that is not there, with or without an extension, is named as missing.
        for missing in ["nosuch", "nosuch.ply", "nosuch.scan"] {
            let path = tmp.path().join(missing);
            let (ok, _, stderr) = inspect(&[path.as_os_str()]);
            assert!(!ok);
            assert_eq!(
                stderr.trim_end(),
                format!("tiltscan-learn: {}: no such file or folder", path.display())
            );
        }
        // A folder that is no corpus and holds no scene file, and an empty corpus.
        let other = tmp.path().join("other");
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "x").unwrap();
        let (ok, _, stderr) = inspect(&[other.as_os_str()]);
        assert!(!ok);
        assert!(
            stderr.contains(&format!("{}: a folder, but not a corpus", other.display())),
            "{stderr}"
        );
        let empty = tmp.path().join("empty");
        std::fs::create_dir_all(empty.join("scenes")).unwrap();
        let (ok, text, _) = inspect(&[empty.as_os_str()]);
        assert!(ok);
        assert_eq!(
            text,
            format!(
                "{}: corpus folder, 0 scenes in scenes/: nothing to inspect\n",
                empty.display()
            )
        );

        // --help says what it prints.
        let (ok, help, _) = inspect(&["--help".as_ref()]);
        assert!(ok);
        for what in ["corpus folder", "incomplete", "sensor origins", "kind"] {
            assert!(help.contains(what), "{what}: {help}");
        }
    }
}
