//! The per-scene pipeline over a corpus directory: scenes written with the protocol crate's
//! `SceneWriter`, read back, segmented scene by scene, one document per segment over all
//! scenes, and the segment table that maps documents to scenes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tiltscan_learner::background::{Crop, PlaneParams};
use tiltscan_learner::io;
use tiltscan_learner::normals::NormalParams;
use tiltscan_learner::pipeline::{
    self, CorpusBuilder, FeatureParams, SEGMENTS_FILE, SceneParams, scene_rng, scene_segments,
};
use tiltscan_learner::segment::SegmentParams;
use tiltscan_learner::spin::{SpinKind, SpinParams};
use tiltscan_protocol::corpus::scene_file_name;
use tiltscan_protocol::scene::{
    Calibration, CaptureSettings, HingeInfo, RangeUnit, ScanField, ScanRecord, ScannerInfo,
    SceneHeader, SceneOutcome, SceneWriter, Strategy,
};

const NO_ECHO: u16 = 0x1FFF;

fn header(scene: u64, field: ScanField) -> SceneHeader {
    SceneHeader {
        scene,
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
            strategy: Strategy::StepAndScan,
            pitch_from_rad: -0.45,
            pitch_to_rad: 0.05,
            pitch_step_rad: 0.01,
        },
        calibration: Calibration {
            hinge_height_m: 0.6,
            mirror_offset_m: [0.05, 0.0, 0.12],
            pitch_offset_rad: 0.0,
        },
        software: "test".into(),
        notes: BTreeMap::new(),
    }
}

/// The distance along a ray to the floor (z = 0) or to the nearest sphere, whichever is hit first.
fn cast(origin: [f64; 3], dir: [f64; 3], spheres: &[([f64; 3], f64)]) -> Option<f64> {
    let mut best = (dir[2] < -1e-9).then(|| -origin[2] / dir[2]);
    for &(c, r) in spheres {
        let oc = [origin[0] - c[0], origin[1] - c[1], origin[2] - c[2]];
        let b: f64 = (0..3).map(|k| oc[k] * dir[k]).sum();
        let cc: f64 = (0..3).map(|k| oc[k] * oc[k]).sum::<f64>() - r * r;
        let disc = b * b - cc;
        if disc >= 0.0 {
            let t = -b - disc.sqrt();
            if t > 0.0 && best.is_none_or(|d| t < d) {
                best = Some(t);
            }
        }
    }
    best
}

/// A step-and-scan scene of balls on a floor, ranges in millimetres.
fn ball_scene(scene: u64, spheres: &[([f64; 3], f64)]) -> Vec<u8> {
    let field = ScanField::variant(100, 50).unwrap();
    let h = header(scene, field);
    let cal = h.calibration;
    let mut w = SceneWriter::new(Vec::new(), &h).unwrap();
    for seq in 0..51u32 {
        let pitch = -0.45 + f64::from(seq) * 0.01;
        let t0 = 1_000_000_000 + u64::from(seq) * 60_000_000;
        let ranges = (0..field.count)
            .map(|i| {
                let ray = cal.ray(pitch, field.angle_rad(i));
                match cast(ray.origin, ray.direction, spheres) {
                    Some(d) if d < 8.0 => (d * 1000.0).round() as u16,
                    _ => NO_ECHO,
                }
            })
            .collect();
        w.write_scan(&ScanRecord {
            sequence: seq,
            received_monotonic_ns: t0 + 1_000_000,
            acquired_monotonic_ns: t0,
            wall_ns: 0,
            pitch_rad: pitch,
            pitch_samples: Vec::new(),
            field,
            units: RangeUnit::Millimetre,
            partial: None,
            status: 0,
            scanner_counters: None,
            ranges,
        })
        .unwrap();
    }
    w.finish(1, SceneOutcome::Complete).unwrap()
}

/// Scene 0: one ball; scene 1: two balls and a third far off to the side.
fn scenes() -> Vec<Vec<([f64; 3], f64)>> {
    vec![
        vec![([2.0, 0.3, 0.3], 0.3)],
        vec![
            ([2.2, -0.6, 0.25], 0.25),
            ([2.6, 0.7, 0.3], 0.3),
            ([1.8, 0.0, 0.2], 0.2),
        ],
    ]
}

fn write_corpus(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tiltscan-pipeline-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("scenes")).unwrap();
    for (k, balls) in scenes().iter().enumerate() {
        std::fs::write(
            dir.join("scenes").join(scene_file_name(k as u64)),
            ball_scene(k as u64, balls),
        )
        .unwrap();
    }
    dir
}

fn params() -> FeatureParams {
    FeatureParams {
        scene: SceneParams {
            crop: Crop::none(),
            planes: PlaneParams::new(1, 0.02, 200).unwrap(),
            segments: SegmentParams::new(0.08, 40, 20_000).unwrap(),
        },
        normals: NormalParams::new(0.1).unwrap(),
        spin: SpinParams::new(SpinKind::Angles, 0.15, 3, 5).unwrap(),
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn corpus_scenes_are_segmented_one_by_one_into_documents_in_scene_order() {
    let dir = write_corpus("lib");
    let files = pipeline::input_files(&dir).unwrap();
    assert_eq!(files.len(), 2);
    assert!(files[0].ends_with("scenes/000000.scan"), "{files:?}");
    let params = params();
    let mut builder = CorpusBuilder::new(params);
    let mut outputs = Vec::new();
    for (k, file) in files.iter().enumerate() {
        let cloud = io::read(file).unwrap().cloud;
        let out = builder
            .add_scene(file, &cloud, &mut scene_rng(5, k))
            .unwrap();
        // The builder's segments are exactly what the scene alone gives with its own stream.
        let alone = scene_segments(&cloud, &params.scene, &mut scene_rng(5, k)).unwrap();
        assert_eq!(out.segments, alone, "scene {k}");
        // The floor is the one plane removed.
        assert_eq!(out.segments.planes.len(), 1);
        assert!(out.segments.planes[0].normal[2].abs() > 0.999);
        outputs.push((cloud, out));
    }
    let feats = builder.finish();
    let balls = scenes();
    // One document per ball, scene 0's first.
    assert_eq!(feats.corpus.documents.len(), 1 + 3);
    assert_eq!(
        feats.segments.iter().map(|r| r.scene).collect::<Vec<_>>(),
        [0, 1, 1, 1]
    );
    assert_eq!(outputs[1].1.first_document, 1);
    for row in &feats.segments {
        let (cloud, out) = &outputs[row.scene];
        assert_eq!(row.file, files[row.scene]);
        let members = &out.segments.segmentation.segments[row.segment];
        assert_eq!(row.points, members.len());
        assert_eq!(
            feats.corpus.documents[row.document].tokens(),
            row.words as u64
        );
        // The visible half of a ball: its centroid lies within the radius of the centre, and
        // every point on the ball's surface.
        let (c, r) = balls[row.scene]
            .iter()
            .copied()
            .min_by(|a, b| dist(a.0, row.centroid).total_cmp(&dist(b.0, row.centroid)))
            .unwrap();
        assert!(dist(c, row.centroid) < r, "{row:?}");
        for &i in members {
            let d = dist(cloud.positions()[i], c);
            assert!((d - r).abs() < 0.01, "{row:?}: point {i} at {d}");
        }
        assert!(row.words > row.points * 9 / 10, "{row:?}");
    }
    // Each ball is found once.
    for (s, scene) in balls.iter().enumerate() {
        for &(c, r) in scene {
            let hits = feats
                .segments
                .iter()
                .filter(|row| row.scene == s && dist(row.centroid, c) < r)
                .count();
            assert_eq!(hits, 1, "scene {s} ball at {c:?}");
        }
    }
    // Point words refer to their documents, in document order.
    let docs: Vec<u32> = feats.corpus.point_words.iter().map(|w| w.0).collect();
    assert!(docs.windows(2).all(|w| w[0] <= w[1]));
    assert_eq!(
        docs.len(),
        feats.segments.iter().map(|r| r.words).sum::<usize>()
    );

    feats.write(&dir.join("out")).unwrap();
    let table = std::fs::read_to_string(dir.join("out").join(SEGMENTS_FILE)).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 1 + 4);
    assert!(lines[0].starts_with("document\tscene\tfile\tsegment\tpoints"));
    for (row, line) in feats.segments.iter().zip(&lines[1..]) {
        let f: Vec<&str> = line.split('\t').collect();
        assert_eq!(f.len(), 9, "{line}");
        assert_eq!(f[0].parse::<usize>().unwrap(), row.document);
        assert_eq!(f[1].parse::<usize>().unwrap(), row.scene);
        assert_eq!(Path::new(f[2]), row.file);
        assert_eq!(f[4].parse::<usize>().unwrap(), row.points);
        assert_eq!(f[6].parse::<f64>().unwrap(), row.centroid[0]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn features_and_segment_commands_read_a_corpus_directory() {
    let dir = write_corpus("cli");
    let out = dir.join("bags");
    let common = [
        "--planes",
        "1",
        "--plane-threshold",
        "0.02",
        "--plane-iterations",
        "200",
        "--gap",
        "0.08",
        "--min-points",
        "40",
        "--seed",
        "5",
    ];
    let run = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o.stdout
    };
    let mut args = vec![
        "features",
        dir.to_str().unwrap(),
        "--type",
        "2",
        "--support",
        "0.15",
        "--raster",
        "3",
        "--levels",
        "5",
        "--normal-radius",
        "0.1",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend(common);
    let summary: serde_json::Value = serde_json::from_slice(&run(&args)).unwrap();
    assert_eq!(summary["scenes"], 2);
    assert_eq!(summary["segments"], 4);
    let bags = std::fs::read_to_string(out.join("bags.ldac")).unwrap();
    assert_eq!(bags.lines().count(), 4);
    let table = std::fs::read_to_string(out.join(SEGMENTS_FILE)).unwrap();
    let scenes: Vec<&str> = table
        .lines()
        .skip(1)
        .map(|l| l.split('\t').nth(2).unwrap())
        .collect();
    assert!(scenes[0].ends_with("000000.scan") && scenes[3].ends_with("000001.scan"));
    // The same result as the library (the builder test checks that against each scene alone).
    let params = params();
    let mut builder = CorpusBuilder::new(params);
    for (k, f) in pipeline::input_files(&dir).unwrap().iter().enumerate() {
        let cloud = io::read(f).unwrap().cloud;
        builder.add_scene(f, &cloud, &mut scene_rng(5, k)).unwrap();
    }
    let lib = builder.finish();
    let docs: Vec<String> = lib.corpus.documents.iter().map(|d| d.to_string()).collect();
    assert_eq!(bags.lines().collect::<Vec<_>>(), docs);

    let mut args = vec!["segment", dir.to_str().unwrap(), "--json"];
    args.extend(common);
    let seg: serde_json::Value = serde_json::from_slice(&run(&args)).unwrap();
    assert_eq!(seg["scenes"].as_array().unwrap().len(), 2);
    let planes = seg["planes"].as_array().unwrap();
    assert_eq!(planes.len(), 2, "one floor per scene");
    assert_eq!(planes[1]["scene"], 1);
    let segs = seg["segments"].as_array().unwrap();
    assert_eq!(
        segs.iter()
            .map(|s| s["scene"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [0, 1, 1, 1]
    );
    assert_eq!(segs[3]["id"], 2, "ids count within their scene");
    for (s, row) in segs.iter().zip(&lib.segments) {
        assert_eq!(s["points"].as_u64(), Some(row.points as u64));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `segment CORPUS` and `features CORPUS --out OUT` with the small settings these tests use:
/// `(segment's flags, features' whole argument list)`.
fn segment_and_features<'a>(corpus: &'a str, out: &'a str) -> ([&'a str; 5], Vec<&'a str>) {
    let segment = ["--gap", "0.08", "--min-points", "40", "--json"];
    let spin = [
        "--type",
        "2",
        "--support",
        "0.15",
        "--raster",
        "3",
        "--levels",
        "5",
    ];
    let features = [
        &["features", corpus, "--out", out][..],
        &spin[..],
        &segment[..],
    ]
    .concat();
    (segment, features)
}

/// A partial file beside the closed file of its scene (a crash after the rename was written but
/// before the partial's removal reached the disk) is passed over by every command that reads a
/// corpus, and each says so, as `run` does.
#[test]
fn inspect_segment_and_features_say_which_partial_file_they_pass_over() {
    let dir = write_corpus("superseded");
    let closed = dir.join("scenes/000001.scan");
    let partial = dir.join("scenes/000001.scan.partial");
    std::fs::copy(&closed, &partial).unwrap();
    let warning = format!(
        "warning: {}: passed over: the closed file of the same scene, {}, is read instead",
        partial.display(),
        closed.display()
    );
    let out = dir.join("bags");
    let (d, o) = (dir.to_str().unwrap(), out.to_str().unwrap());
    let (segment, features) = segment_and_features(d, o);
    for args in [
        vec!["inspect", d, "--json"],
        [&["segment", d][..], &segment[..]].concat(),
        features,
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{args:?}: {stderr}");
        assert!(stderr.contains(&warning), "{args:?}: {stderr}");
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let scenes = v["scenes"]
            .as_u64()
            .or(v["scenes"].as_array().map(|a| a.len() as u64));
        assert_eq!(scenes, Some(2), "{args:?}: the closed file only");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Of several scene files the learner cannot use, `prepare` (and so `run` and `sweep`) names
/// the first in scene order, whichever a worker thread failed on first: here scene 0 fails
/// late (on its truth, after its scans are read) and the later ones at once.
#[test]
fn the_first_broken_scene_in_scene_order_is_the_one_named() {
    use tiltscan_learner::method::{self, PrepareParams};
    let dir = write_corpus("broken-order");
    std::fs::create_dir_all(dir.join("truth")).unwrap();
    std::fs::write(dir.join("truth/000000.json"), "not json").unwrap();
    for k in 1..8u64 {
        std::fs::write(dir.join("scenes").join(scene_file_name(k)), b"not a scene").unwrap();
    }
    for _ in 0..5 {
        let e = method::prepare(&dir, &PrepareParams::for_rooms().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("000000.json"), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The empty `.partial` a full disk or a crash as a scene starts leaves, and a `.scan` cut off
/// inside its header, are passed over by every command that reads a corpus, each with a
/// warning (file, byte, why), and the other scenes read; `prepare` (so `run` and `sweep`)
/// records them with the damaged scenes, no scans used. A corpus with no scene left is an
/// error naming the files.
#[test]
fn scene_files_without_a_header_are_passed_over_and_recorded_as_damaged() {
    use tiltscan_learner::io::scene::EMPTY_FILE;
    use tiltscan_learner::method::{self, PrepareParams};
    let dir = write_corpus("headerless");
    let scenes = dir.join("scenes");
    let whole = std::fs::read(scenes.join("000001.scan")).unwrap();
    let empty = scenes.join("000002.scan.partial");
    std::fs::write(&empty, b"").unwrap();
    let torn = scenes.join("000003.scan");
    std::fs::write(&torn, &whole[..40]).unwrap();
    let warnings = [
        format!(
            "warning: {}: passed over: damaged at byte 0: {EMPTY_FILE}; without an intact header \
             it has no scans to use",
            empty.display()
        ),
        format!(
            "warning: {}: passed over: damaged at byte 12: no valid header record: the file ends \
             inside a record (torn write); without an intact header it has no scans to use",
            torn.display()
        ),
    ];
    let out = dir.join("bags");
    let (d, o) = (dir.to_str().unwrap(), out.to_str().unwrap());
    let (segment, features) = segment_and_features(d, o);
    for args in [[&["segment", d][..], &segment[..]].concat(), features] {
        let o = crate::learn(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{args:?}: {stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines, warnings, "{args:?}");
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let scenes = v["scenes"]
            .as_u64()
            .or(v["scenes"].as_array().map(|a| a.len() as u64));
        assert_eq!(scenes, Some(2), "{args:?}: the scenes with a header");
    }

    let mut params = PrepareParams::for_rooms().unwrap();
    params.planes = PlaneParams::new(1, 0.02, 200).unwrap();
    params.crop = Crop::none();
    params.segment = SegmentParams::new(0.08, 40, 20_000).unwrap();
    let prepared = method::prepare(&dir, &params).unwrap();
    assert_eq!(prepared.scenes.len(), 2);
    let recorded: Vec<(String, u64, usize)> = prepared
        .damaged_scenes()
        .into_iter()
        .map(|d| (d.scene, d.offset, d.scans))
        .collect();
    assert_eq!(
        recorded,
        [
            ("000002.scan.partial".to_owned(), 0, 0),
            ("000003.scan".to_owned(), 12, 0)
        ]
    );
    let from_prepare: Vec<String> = prepared
        .warnings()
        .iter()
        .map(|w| format!("warning: {w}"))
        .collect();
    assert_eq!(from_prepare, warnings);

    // Nothing left: an error, not an empty corpus.
    for k in 0..2u64 {
        std::fs::remove_file(scenes.join(scene_file_name(k))).unwrap();
    }
    let e = method::prepare(&dir, &params).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!(
            "{}: no scene to read: no scene file in it has an intact header",
            scenes.display()
        )),
        "{e}"
    );
    let o = crate::learn(&["segment", d]);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("no scene to read"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A closed stderr (`2>&1 | head -2` once head has its lines) is no reason to stop: `features`
/// and `segment` with a warning to give (an empty `.partial` passed over) finish, exit 0 and
/// write their outputs, instead of a panic at the warning (exit 101).
#[test]
fn a_closed_stderr_does_not_stop_a_command() {
    let dir = write_corpus("closed-stderr");
    std::fs::write(dir.join("scenes/000002.scan.partial"), b"").unwrap();
    let (bags, clouds) = (dir.join("bags"), dir.join("clouds"));
    let d = dir.to_str().unwrap();
    let segment = ["--gap", "0.08", "--min-points", "40"];
    let features = [
        &[
            "features",
            d,
            "--type",
            "2",
            "--support",
            "0.15",
            "--raster",
            "3",
            "--levels",
            "5",
            "--out",
            bags.to_str().unwrap(),
        ][..],
        &segment[..],
    ]
    .concat();
    let segment = [
        &["segment", d, "--out", clouds.to_str().unwrap()][..],
        &segment[..],
    ]
    .concat();
    for args in [features, segment] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
            .args(&args)
            .stderr(crate::closed_pipe())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(0), "{args:?}");
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("segments"), "{args:?}: {stdout}");
    }
    let documents = std::fs::read_to_string(bags.join("bags.ldac")).unwrap();
    assert!(documents.lines().count() >= 4, "{documents}");
    assert!(clouds.join("000000.ply").is_file() && clouds.join("000001.ply").is_file());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `features` and `segment` check where their results go before any work, as `run` does: a
/// `--cloud-out` inside the `--out` not there yet is written (its folder created), and a file
/// given for an output folder, or an export name that is not .ply or .pcd, is refused at once,
/// naming the flag, with nothing computed or exported.
#[test]
fn features_and_segment_check_their_outputs_before_any_work() {
    use std::ffi::OsString;
    let dir = write_corpus("outputs");
    let scene = dir.join("scenes/000000.scan");
    let afile = dir.join("afile.txt");
    std::fs::write(&afile, "").unwrap();
    let spin = "--type 2 --support 0.15 --raster 3 --levels 5";
    // `words` split at spaces, then the paths.
    let args = |words: &str, paths: &[&Path]| -> Vec<OsString> {
        words
            .split(' ')
            .map(OsString::from)
            .chain(paths.iter().map(|p| p.as_os_str().to_owned()))
            .collect()
    };
    let learn = |args: Vec<OsString>| {
        let o = crate::learn(&args);
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };

    // --cloud-out inside an --out not there yet.
    let feat = dir.join("feat");
    let cloud = feat.join("cloud.ply");
    let mut a = args("features", &[&scene]);
    a.extend(args(&format!("{spin} --out"), &[&feat]));
    a.extend(args("--cloud-out", &[&cloud]));
    let (ok, err) = learn(a);
    assert!(ok, "{err}");
    assert!(cloud.is_file() && feat.join("bags.ldac").is_file());

    // A file as --out: refused before the clouds are exported.
    let clouds = dir.join("clouds");
    let mut a = args("features", &[&dir]);
    a.extend(args(&format!("{spin} --out"), &[&afile]));
    a.extend(args("--cloud-out", &[&clouds]));
    let (ok, err) = learn(a);
    assert!(!ok);
    assert!(
        err.trim_end().ends_with(&format!(
            "--out: {}: is a file, not a folder",
            afile.display()
        )),
        "{err}"
    );
    assert!(!clouds.exists(), "nothing is computed");

    // segment: a file for a corpus's folder, a name that is neither .ply nor .pcd.
    let mut a = args("segment", &[&dir]);
    a.extend(args("--out", &[&afile]));
    let (ok, err) = learn(a);
    assert!(!ok);
    assert!(
        err.contains(&format!(
            "--out {}: is a file; for a corpus --out is the folder that gets one PLY per scene",
            afile.display()
        )),
        "{err}"
    );
    let txt = dir.join("labelled.txt");
    let mut a = args("segment", &[&scene]);
    a.extend(args("--out", &[&txt]));
    let (ok, err) = learn(a);
    assert!(!ok);
    assert!(
        err.contains(&format!(
            "--out {}: give a file name ending in .ply or .pcd",
            txt.display()
        )),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
