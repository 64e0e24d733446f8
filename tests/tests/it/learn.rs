//! End to end: simulated captures through the learner.
//!
//! The twelve scenes of the thesis's corpus one are captured once per test binary with the
//! daemon's drivers against the simulated LMS291 and PowerCube, in virtual time, with the
//! thesis's sweep (−30°…30°, 0.33°; a coarser one leaves the far balloons below the
//! segmenter's 150 points). The learner then reads them back, segments them, trains on half of
//! them, classifies the other half and reports, as a library and as `tiltscan-learn`.
//!
//! These tests keep both CPU cores busy, so they hold [`crate::REAL_TIME`]: the tests that run
//! against the wall clock never have to share the machine with them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Instant;

use tiltscan_learner::classify::{Classifier, ClassifyError};
use tiltscan_learner::io::{ply, scene as scene_io};
use tiltscan_learner::method::{self, PrepareParams, truth_path};
use tiltscan_learner::report::data::Summary;
use tiltscan_learner::run::{self, RunConfig, RunOutcome};
use tiltscan_protocol::corpus::{SCENES_DIR, TRUTH_DIR};
use tiltscan_protocol::truth::SceneTruth;
use tiltscan_sim::capture::{CapturedScene, SimCaptureOptions, capture_worlds};
use tiltscan_sim::world::{Point3, Ray, Scene, Vector3, World};

/// The simulator's range noise (`Optics::default().noise_sigma_m`), metres.
const SIGMA: f64 = 0.010;
/// The scanner's unit (the daemon asks for centimetres): ranges are rounded to it.
const UNIT: f64 = 0.01;
/// Within the noise: 3 σ and half a unit of rounding.
const WITHIN: f64 = 3.0 * SIGMA + UNIT / 2.0;
/// Corpus one's objects (tests/it/corpora.rs checks the world files).
const CORPUS_ONE_OBJECTS: usize = 31;
/// An object with this many points in its scene must come out as a segment (the segmenter
/// keeps 150 or more; background removal takes a box's bottom rows with the floor).
const VISIBLE: usize = 200;

/// The captured corpus, kept for the whole test binary.
pub(crate) struct Captured {
    _dir: tempfile::TempDir,
    pub(crate) corpus: PathBuf,
    /// The world file of each scene, in scene order.
    worlds: Vec<PathBuf>,
    /// The scene files, in order.
    pub(crate) scenes: Vec<PathBuf>,
}

/// The world file of corpus one's scene `scene` (1 to 12).
pub(crate) fn corpus_one(scene: usize) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/worlds/corpus_one")
        .join(format!("scene{scene:02}.toml"))
}

/// Captures `worlds` into `corpus` on the simulated robot in virtual time.
pub(crate) fn capture_in_virtual_time(
    worlds: &[PathBuf],
    corpus: &Path,
    options: &SimCaptureOptions,
) -> Vec<CapturedScene> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    runtime
        .block_on(capture_worlds(worlds, corpus, options, &mut |_, _| {}))
        .unwrap()
}

/// Captures `worlds` into `corpus` on the simulated robot in virtual time, capture seed 7.
fn capture_seed_7(worlds: &[PathBuf], corpus: &Path) -> Vec<CapturedScene> {
    let options = SimCaptureOptions {
        seed: 7,
        description: "tests/it/learn.rs".to_owned(),
        ..SimCaptureOptions::default()
    };
    capture_in_virtual_time(worlds, corpus, &options)
}

/// Corpus one, captured on first use (each test can run alone).
pub(crate) fn captured() -> &'static Captured {
    static CAPTURED: OnceLock<Captured> = OnceLock::new();
    CAPTURED.get_or_init(|| {
        let worlds: Vec<PathBuf> = (1..=12).map(corpus_one).collect();
        let dir = tempfile::tempdir().unwrap();
        let corpus = dir.path().join("corpus_one");
        let start = Instant::now();
        let scenes = capture_seed_7(&worlds, &corpus);
        eprintln!(
            "captured {} scenes in {:.1} s",
            scenes.len(),
            start.elapsed().as_secs_f64()
        );
        let files = scene_io::corpus_scene_files(&corpus).unwrap();
        assert_eq!(files.len(), worlds.len());
        for (s, f) in scenes.iter().zip(&files) {
            assert_eq!(&s.report.path, f);
        }
        Captured {
            _dir: dir,
            corpus,
            worlds,
            scenes: files,
        }
    })
}

/// The distance from `p` to the nearest surface of the scene.
fn nearest_surface(scene: &Scene, p: &Point3<f64>) -> f64 {
    scene
        .primitives()
        .iter()
        .map(|prim| prim.shape.signed_distance(p).abs())
        .fold(f64::INFINITY, f64::min)
}

/// Whether the beam from `origin` through `p` straddles a depth edge and `p` lies between its
/// near and far surfaces: a mixed pixel, which the scanner reports between the two echoes.
fn is_mixed_pixel(scene: &Scene, origin: &Point3<f64>, p: &Point3<f64>) -> bool {
    let d = (p - origin).normalize();
    let range = (p - origin).norm();
    let u = d.cross(&Vector3::z()).normalize();
    let v = d.cross(&u);
    // Sub-rays over a little more than the beam's 0.25° footprint, densely enough to catch a
    // balloon's 4 mm string, and a little up and down for the reconstructed pitch's error.
    let step = 0.02f64.to_radians();
    let mut near = f64::INFINITY;
    let mut far = f64::NEG_INFINITY;
    for i in -10..=10 {
        for j in -2..=2 {
            let dir = d + u * (f64::from(i) * step) + v * (f64::from(j) * step);
            if let Some(h) = scene.cast(&Ray::new(*origin, dir.normalize())) {
                near = near.min(h.distance);
                far = far.max(h.distance);
            }
        }
    }
    far - near > 0.1 && range >= near - WITHIN && range <= far + WITHIN
}

/// What one scene's points say about the capture.
#[derive(Debug, Default)]
struct PointCheck {
    points: usize,
    /// Range − distance to the surface met by the reconstructed beam, where that is within
    /// [`WITHIN`].
    residuals: Vec<f64>,
    /// Of those, points whose truth label names the object the beam meets.
    labels_agree: usize,
    /// Beyond [`WITHIN`] but a mixed pixel.
    mixed: usize,
    /// Neither within the noise along the beam, nor a mixed pixel, but near some surface.
    near_surface: usize,
    /// Neither: points the world cannot explain.
    off: Vec<(usize, [f64; 3], f64)>,
}

fn check_points(
    sim: &Scene,
    cloud: &tiltscan_learner::cloud::Cloud,
    truth: &SceneTruth,
) -> PointCheck {
    let beams = cloud.scan_beam().unwrap();
    let mut c = PointCheck {
        points: cloud.len(),
        ..PointCheck::default()
    };
    for (i, (p, &[sequence, beam])) in cloud.positions().iter().zip(beams).enumerate() {
        let label = truth.scan(sequence).unwrap().objects[beam as usize];
        let origin = Point3::from(cloud.origin_of(i));
        let p = Point3::from(*p);
        let d = p - origin;
        let hit = sim.cast(&Ray::new(origin, d.normalize()));
        if let Some(h) = hit.filter(|h| (d.norm() - h.distance).abs() <= WITHIN) {
            c.residuals.push(d.norm() - h.distance);
            if label == Some(h.object.0) {
                c.labels_agree += 1;
            }
        } else if is_mixed_pixel(sim, &origin, &p) {
            c.mixed += 1;
        } else {
            let dist = nearest_surface(sim, &p);
            if dist <= 6.0 * SIGMA + UNIT {
                c.near_surface += 1;
            } else {
                c.off.push((i, p.coords.into(), dist));
            }
        }
    }
    c
}

/// Every point the learner reads from a scene file is on the simulated world's surfaces, within
/// the scanner's range noise along its beam, or a mixed pixel at a depth edge; the truth labels
/// name the surface; the residuals are the simulator's noise, unbiased.
#[test]
fn learn_scene_points_lie_on_the_world_within_the_range_noise() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    for (file, world) in captured.scenes.iter().zip(&captured.worlds) {
        let sim = World::load(world).unwrap().scene();
        let read = scene_io::read(file).unwrap();
        assert!(read.complete, "{file:?}");
        let truth = SceneTruth::read(&truth_path(file).unwrap()).unwrap();
        assert_eq!(read.scans, truth.scans.len(), "{file:?}");
        let names: Vec<&str> = truth.objects.iter().map(|o| o.name.as_str()).collect();
        let sim_names: Vec<&str> = sim.objects().iter().map(|o| o.name.as_str()).collect();
        assert_eq!(names, sim_names, "{file:?}: truth objects are the world's");

        let c = check_points(&sim, &read.cloud, &truth);
        let n = c.points;
        let within = c.residuals.len();
        let mean = c.residuals.iter().sum::<f64>() / within as f64;
        let sd =
            (c.residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / within as f64).sqrt();
        let name = file.file_name().unwrap().to_string_lossy();
        eprintln!(
            "{name}: {n} points, {within} within 3σ along the beam (mean {:.2} mm, sd {:.2} mm), \
             {} mixed, {} near a surface, {} off; {} dropped values",
            mean * 1e3,
            sd * 1e3,
            c.mixed,
            c.near_surface,
            c.off.len(),
            read.dropped
        );
        assert!(n > 50_000, "{name}: only {n} points");
        assert!(
            c.off.is_empty(),
            "{name}: points off every surface: {:?}",
            &c.off[..c.off.len().min(5)]
        );
        assert!(
            c.mixed * 100 <= n,
            "{name}: {} mixed pixels of {n}",
            c.mixed
        );
        let explained = n - c.mixed;
        assert!(
            within as f64 >= 0.997 * explained as f64,
            "{name}: {within} of {explained} within 3σ"
        );
        assert!(
            c.labels_agree as f64 >= 0.995 * within as f64,
            "{name}: labels name the surface hit for {} of {within}",
            c.labels_agree
        );
        // Gaussian noise of σ and rounding to the unit, cut at 3σ + half a unit: about 9.9 mm.
        assert!(mean.abs() < 0.001, "{name}: biased by {mean} m");
        assert!((0.008..0.0115).contains(&sd), "{name}: noise sd {sd} m");
    }
}

/// The learner's segments of each scene are the world's objects: one segment per object with
/// enough points, nearly pure, holding most of its points; the learner's own majority truth and
/// purity agree.
#[test]
fn learn_segments_are_the_worlds_objects_one_each() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    let prepared = method::prepare(&captured.corpus, &PrepareParams::for_rooms().unwrap()).unwrap();
    assert_eq!(prepared.scenes.len(), captured.scenes.len());
    let mut object_segments = 0;
    let mut visible_objects = 0;
    for (si, scene) in prepared.scenes.iter().enumerate() {
        let labels = scene.point_objects.as_ref().unwrap();
        let truth = scene.truth.as_ref().unwrap();
        let mut points_of: BTreeMap<u32, usize> = BTreeMap::new();
        for l in labels.iter().flatten() {
            *points_of.entry(*l).or_default() += 1;
        }
        let mut segments_of: BTreeMap<u32, Vec<(usize, f64, usize)>> = BTreeMap::new();
        for s in prepared.segments.iter().filter(|s| s.scene == si) {
            let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
            for &m in &s.members {
                if let Some(o) = labels[m] {
                    *counts.entry(o).or_default() += 1;
                }
            }
            let (&object, &count) = counts
                .iter()
                .max_by_key(|(o, c)| (**c, std::cmp::Reverse(**o)))
                .unwrap();
            let purity = count as f64 / s.members.len() as f64;
            let o = &truth.objects[object as usize];
            assert_eq!(
                s.truth.as_deref(),
                Some(o.class.as_str()),
                "{} segment {}",
                scene.name,
                s.index
            );
            assert_eq!(
                s.background, o.background,
                "{} segment {}",
                scene.name, s.index
            );
            assert!(
                (s.purity.unwrap() - purity).abs() < 1e-12,
                "{} segment {}",
                scene.name,
                s.index
            );
            if !o.background {
                object_segments += 1;
                assert!(
                    purity >= 0.95,
                    "{} segment {}: {purity} of it is {}",
                    scene.name,
                    s.index,
                    o.name
                );
            }
            segments_of
                .entry(object)
                .or_default()
                .push((s.index, purity, count));
        }
        for (&object, &points) in &points_of {
            let o = &truth.objects[object as usize];
            if o.background || points < VISIBLE {
                continue;
            }
            visible_objects += 1;
            let segs = segments_of.get(&object).cloned().unwrap_or_default();
            assert_eq!(
                segs.len(),
                1,
                "{} {} ({points} points): segments {segs:?}",
                scene.name,
                o.name
            );
            let (_, _, count) = segs[0];
            assert!(
                count as f64 >= 0.75 * points as f64,
                "{} {}: its segment holds {count} of its {points} points",
                scene.name,
                o.name
            );
        }
    }
    eprintln!(
        "{} segments: {object_segments} of objects, {} of the room",
        prepared.segments.len(),
        prepared.background_segments
    );
    assert_eq!(visible_objects, CORPUS_ONE_OBJECTS);
    assert_eq!(object_segments, CORPUS_ONE_OBJECTS);
    assert!(
        prepared.background_segments <= 2,
        "{} room segments",
        prepared.background_segments
    );
}

/// A run on half of the corpus, its files, and the other half's scene files.
pub(crate) struct Trained {
    pub(crate) dir: tempfile::TempDir,
    pub(crate) train: PathBuf,
    pub(crate) unseen: Vec<PathBuf>,
    pub(crate) run: PathBuf,
    config: RunConfig,
    outcome: RunOutcome,
}

/// Copies the corpus's `corpus.toml` and the scenes (with their truth) into a new corpus at
/// `to`; returns the copied scene files.
pub(crate) fn sub_corpus(from: &Path, to: &Path, scenes: &[PathBuf]) -> Vec<PathBuf> {
    std::fs::create_dir_all(to.join(SCENES_DIR)).unwrap();
    std::fs::create_dir_all(to.join(TRUTH_DIR)).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
        }
    }
    scenes
        .iter()
        .map(|scan| {
            let copy = to.join(SCENES_DIR).join(scan.file_name().unwrap());
            std::fs::copy(scan, &copy).unwrap();
            let truth = truth_path(scan).unwrap();
            std::fs::copy(&truth, truth_path(&copy).unwrap()).unwrap();
            copy
        })
        .collect()
}

/// `tiltscan-learn run` with the thesis's settings for two classes (seed 1) on scenes 2, 4, …,
/// 12; scenes 1, 3, …, 11 stay unseen.
pub(crate) fn trained() -> &'static Trained {
    static TRAINED: OnceLock<Trained> = OnceLock::new();
    TRAINED.get_or_init(|| {
        let captured = captured();
        let dir = tempfile::tempdir().unwrap();
        let (train_files, unseen_files): (Vec<_>, Vec<_>) = captured
            .scenes
            .iter()
            .enumerate()
            .partition(|(i, _)| i % 2 == 1);
        let strip =
            |v: Vec<(usize, &PathBuf)>| v.into_iter().map(|(_, p)| p.clone()).collect::<Vec<_>>();
        let train = dir.path().join("train");
        sub_corpus(&captured.corpus, &train, &strip(train_files));
        let unseen = sub_corpus(
            &captured.corpus,
            &dir.path().join("unseen"),
            &strip(unseen_files),
        );
        let config = RunConfig::thesis(2).unwrap();
        let start = Instant::now();
        let outcome = run::run(&train, &config).unwrap();
        let run_dir = dir.path().join("run");
        run::write(&run_dir, &outcome).unwrap();
        eprintln!("trained in {:.1} s", start.elapsed().as_secs_f64());
        Trained {
            dir,
            train,
            unseen,
            run: run_dir,
            config,
            outcome,
        }
    })
}

/// Training on six scenes and classifying the six others: the model's files, one class per
/// segment, labelled PLY files that read back, a refused vocabulary, and boxes told from
/// balloons on scans the model never saw.
#[test]
fn learn_run_then_classify_unseen_scans() {
    let _cores = crate::real_time_blocking();
    let t = trained();
    for f in [
        "run.json",
        "model.tslda",
        "vocabulary.txt",
        "topic_classes.tsv",
        "bags.ldac",
        "segments.csv",
    ] {
        assert!(t.run.join(f).is_file(), "{f} missing");
    }
    let training = t.outcome.evaluation.lda_score.as_ref().unwrap();
    eprintln!("training: {}", run::accuracy_table(&t.outcome));
    assert!(
        training.percent_correct >= 80.0,
        "LDA on the training scenes: {}%",
        training.percent_correct
    );

    let classifier = Classifier::load(&t.run.join("model.tslda")).unwrap();
    let mut named: Vec<&str> = classifier
        .topic_classes
        .values()
        .map(String::as_str)
        .collect();
    named.sort_unstable();
    assert_eq!(named, ["balloon", "box"]);

    let start = Instant::now();
    let classified = classifier
        .classify(&t.unseen, &t.config.prepare, 1)
        .unwrap();
    let segments = classified.prepared.segments.len();
    eprintln!(
        "classified {segments} segments in {:.1} s: accuracy {:?}, {} unknown words",
        start.elapsed().as_secs_f64(),
        classified.accuracy,
        classified.unknown_words
    );
    assert_eq!(classified.prepared.scenes.len(), t.unseen.len());
    assert_eq!(classified.classes.len(), segments);
    assert_eq!(classified.documents.len(), segments);
    assert_eq!(classified.inference.doc_topic().len(), segments);
    // Scenes 1, 3, …, 11 hold 16 objects, every one seen well enough to be a segment.
    assert_eq!(classified.prepared.scored().len(), 16);
    for c in &classified.classes {
        assert!(c == "box" || c == "balloon", "class {c}");
    }
    // Measured: 100 % for seeds 1–3 (the training truth names the topics); a model that
    // separates nothing would score about 50 % here.
    let accuracy = classified.accuracy.unwrap();
    assert!(accuracy >= 0.8, "accuracy {accuracy} on unseen scans");
    let per_segment_correct = classified
        .prepared
        .segments
        .iter()
        .zip(&classified.classes)
        .filter(|(s, c)| s.truth.as_deref() == Some(c.as_str()))
        .count();
    assert_eq!(per_segment_correct as f64 / 16.0, accuracy);
    // Labelled PLY: every point of every scan, with the segment and topic it was given.
    let ply_dir = t.dir.path().join("classified");
    let topics = classified.point_topics();
    let palette = run::class_palette(classifier.model.model.topics(), &classifier.topic_classes);
    let written =
        run::write_labelled_ply(&ply_dir, &classified.prepared, &topics, &palette).unwrap();
    assert_eq!(written.len(), t.unseen.len());
    for ((path, scene), topic) in written.iter().zip(&classified.prepared.scenes).zip(&topics) {
        let back = ply::read(path).unwrap();
        assert_eq!(back.cloud.len(), scene.cloud.len(), "{path:?}");
        let labels = back.cloud.labels().unwrap();
        let expected: Vec<Option<u32>> = topic.iter().map(|t| t.map(u32::from)).collect();
        assert_eq!(labels, expected.as_slice(), "{path:?}");
        let in_segments = back
            .cloud
            .segments()
            .unwrap()
            .iter()
            .filter(|s| s.is_some())
            .count();
        let members: usize = classified
            .prepared
            .segments
            .iter()
            .filter(|s| classified.prepared.scenes[s.scene].path == scene.path)
            .map(|s| s.members.len())
            .sum();
        assert_eq!(in_segments, members, "{path:?}");
    }

    // A vocabulary that is not the model's is refused, naming the file.
    let altered = t.dir.path().join("altered");
    std::fs::create_dir_all(&altered).unwrap();
    for f in ["model.tslda", "topic_classes.tsv"] {
        std::fs::copy(t.run.join(f), altered.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(t.run.join("vocabulary.txt")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    // Swap the words of ids 0 and 1: same size, same header, different vocabulary.
    let (w0, w1) = (
        lines[1].split_once('\t').unwrap().1,
        lines[2].split_once('\t').unwrap().1,
    );
    let (l1, l2) = (format!("0\t{w1}"), format!("1\t{w0}"));
    lines[1] = &l1;
    lines[2] = &l2;
    std::fs::write(altered.join("vocabulary.txt"), lines.join("\n") + "\n").unwrap();
    match Classifier::load(&altered.join("model.tslda")) {
        Err(e @ ClassifyError::VocabularyMismatch { .. }) => {
            let message = e.to_string();
            assert!(
                message.contains("vocabulary.txt")
                    && message.contains("not the vocabulary of this model"),
                "{message}"
            );
        }
        other => panic!(
            "an altered vocabulary was accepted: {:?}",
            other.map(|c| c.path)
        ),
    }
}

/// The newest modification time of the files under `dir`.
fn newest(dir: &Path) -> std::time::SystemTime {
    let mut t = std::time::SystemTime::UNIX_EPOCH;
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let m = if e.file_type().unwrap().is_dir() {
            newest(&e.path())
        } else {
            e.metadata().unwrap().modified().unwrap()
        };
        t = t.max(m);
    }
    t
}

/// `tiltscan-learn` as built for this profile. `cargo test --workspace` (the CI) builds it
/// beside this test binary; when it is missing or older than the learner's or the protocol's
/// sources (after `cargo test -p tiltscan-sim`), it is built here. It is not built every time:
/// `cargo build -p tiltscan-learner` unifies the dependencies' features differently from the
/// workspace's tests and would rebuild them.
pub(crate) fn learn_binary() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        // target/<profile>/deps/it-<hash>
        let exe = std::env::current_exe().unwrap();
        let profile_dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
        let bin = profile_dir.join(format!("tiltscan-learn{}", std::env::consts::EXE_SUFFIX));
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let sources = [
            "learner/src",
            "learner/Cargo.toml",
            "protocol/src",
            "Cargo.lock",
        ]
        .iter()
        .map(|p| {
            let p = root.join(p);
            if p.is_dir() {
                newest(&p)
            } else {
                p.metadata().unwrap().modified().unwrap()
            }
        })
        .max()
        .unwrap();
        let fresh = bin
            .metadata()
            .and_then(|m| m.modified())
            .is_ok_and(|built| built >= sources);
        if !fresh {
            let profile = match profile_dir.file_name().unwrap().to_str().unwrap() {
                "debug" => "dev".to_owned(),
                other => other.to_owned(),
            };
            eprintln!("building tiltscan-learn ({profile}): {bin:?} is missing or stale");
            let status = Command::new(env!("CARGO"))
                .args(["build", "--locked", "--quiet", "-p", "tiltscan-learner"])
                .args(["--bin", "tiltscan-learn", "--profile", &profile])
                .current_dir(&root)
                .status()
                .unwrap();
            assert!(status.success(), "cargo build of tiltscan-learn failed");
        }
        assert!(bin.is_file(), "{bin:?}");
        bin
    })
    .clone()
}

pub(crate) fn learn(args: &[&std::ffi::OsStr]) -> std::process::Output {
    let out = Command::new(learn_binary()).args(args).output().unwrap();
    eprintln!(
        "tiltscan-learn {:?}: {}\n{}{}",
        args,
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The command line does what the library does: `run`, `classify` (with labelled PLY files and
/// a refused vocabulary) and `report`, whose summary.json holds accuracies in 0..1.
#[test]
fn learn_cli_run_classify_and_report() {
    let _cores = crate::real_time_blocking();
    let t = trained();
    let out_dir = t.dir.path().join("cli-run");
    let o = learn(&[
        "run".as_ref(),
        t.train.as_os_str(),
        "--classes".as_ref(),
        "2".as_ref(),
        "--out".as_ref(),
        out_dir.as_os_str(),
    ]);
    assert!(o.status.success());
    // The same seed and settings as the library's run: the same segments, words and topics.
    for f in [
        "segments.csv",
        "bags.ldac",
        "vocabulary.txt",
        "topic_classes.tsv",
    ] {
        assert_eq!(
            std::fs::read_to_string(out_dir.join(f)).unwrap(),
            std::fs::read_to_string(t.run.join(f)).unwrap(),
            "{f}"
        );
    }

    let ply_dir = t.dir.path().join("cli-classified");
    let mut args: Vec<&std::ffi::OsStr> =
        vec!["classify".as_ref(), "--json".as_ref(), "--model".as_ref()];
    let model = out_dir.join("model.tslda");
    args.push(model.as_os_str());
    args.push("--out".as_ref());
    args.push(ply_dir.as_os_str());
    args.extend(t.unseen.iter().map(|p| p.as_os_str()));
    let o = learn(&args);
    assert!(o.status.success());
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let segments = json["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 16);
    for s in segments {
        let class = s["class"].as_str().unwrap();
        assert!(class == "box" || class == "balloon", "{s}");
        let theta: Vec<f64> = s["theta"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(theta.len(), 2);
        assert!((theta.iter().sum::<f64>() - 1.0).abs() < 1e-6, "{s}");
    }
    assert_eq!(json["scored"], 16);
    let accuracy = json["accuracy"].as_f64().unwrap();
    assert!(accuracy >= 0.8, "accuracy {accuracy}");
    // As the library classifies with the library's model.
    let library = Classifier::load(&t.run.join("model.tslda"))
        .unwrap()
        .classify(&t.unseen, &t.config.prepare, 1)
        .unwrap();
    let cli_classes: Vec<&str> = segments
        .iter()
        .map(|s| s["class"].as_str().unwrap())
        .collect();
    assert_eq!(cli_classes, library.classes);
    for (path, scene) in t.unseen.iter().zip(&library.prepared.scenes) {
        let ply_path = ply_dir
            .join(path.file_name().unwrap())
            .with_extension("ply");
        assert_eq!(
            ply::read(&ply_path).unwrap().cloud.len(),
            scene.cloud.len(),
            "{ply_path:?}"
        );
    }

    // An altered vocabulary beside the model: a clear error, exit status 1.
    let mut vocab = std::fs::read_to_string(out_dir.join("vocabulary.txt")).unwrap();
    let last = vocab.trim_end().rfind('\n').unwrap();
    vocab.truncate(last + 1);
    std::fs::write(out_dir.join("vocabulary.txt"), vocab).unwrap();
    let o = learn(&[
        "classify".as_ref(),
        "--model".as_ref(),
        model.as_os_str(),
        t.unseen[0].as_os_str(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("not the vocabulary of this model"),
        "{stderr}"
    );
    assert!(o.stdout.is_empty());

    // `report DIR`: summary.json with the corpus, the segments and accuracies in 0..1.
    let report_dir = t.dir.path().join("cli-report");
    let o = learn(&[
        "report".as_ref(),
        t.run.as_os_str(),
        "--out".as_ref(),
        report_dir.as_os_str(),
    ]);
    assert!(o.status.success());
    let text = std::fs::read_to_string(report_dir.join("summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(summary["corpus"], "train");
    assert_eq!(
        summary["segments"].as_u64().unwrap() as usize,
        t.outcome.prepared.segments.len()
    );
    assert_eq!(summary["classes"], 2);
    let unit = |v: &serde_json::Value| {
        let x = v.as_f64().unwrap_or_else(|| panic!("{v} in {text}"));
        assert!((0.0..=1.0).contains(&x), "{x} in {text}");
        x
    };
    let lda = unit(&summary["lda_accuracy"]);
    let expected = t
        .outcome
        .evaluation
        .lda_score
        .as_ref()
        .unwrap()
        .percent_correct
        / 100.0;
    assert!((lda - expected).abs() < 1e-9, "{lda} vs {expected}");
    for linkage in ["single", "average", "complete"] {
        let a = unit(&summary["hclust_accuracy"][linkage]);
        let expected = t.outcome.evaluation.hclust_scores[linkage].percent_correct / 100.0;
        assert!((a - expected).abs() < 1e-9, "{linkage}: {a} vs {expected}");
    }
    // Every score run prints, for each method, and the settings that shaped the words.
    let ev = &t.outcome.evaluation;
    let printed = std::iter::once(("lda", ev.lda_score.as_ref().unwrap()))
        .chain(ev.hclust_scores.iter().map(|(k, v)| (k.as_str(), v)));
    for (method, score) in printed {
        let s = &summary["scores"][method];
        let close = |key: &str, x: f64| {
            let got = s[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{method} {key} in {text}"));
            assert!((got - x).abs() < 1e-9, "{method} {key}: {got} vs {x}");
        };
        close("accuracy", score.percent_correct / 100.0);
        close("purity", score.purity / 100.0);
        close("adjusted_rand_index", score.adjusted_rand_index);
        close(
            "normalized_mutual_information",
            score.normalized_mutual_information,
        );
    }
    assert_eq!(summary["settings"]["burn_in"], 300, "{text}");
    assert_eq!(summary["settings"]["max_document_frequency"], 0.7, "{text}");
    // The typed summary reads it too.
    let typed: Summary = serde_json::from_str(&text).unwrap();
    assert_eq!(typed.segments, t.outcome.prepared.segments.len());
    assert!(report_dir.join("report.html").is_file());
}

/// `classify` tells the training's stop words (`stop_words.txt`, which `run` now writes) from
/// words the training never saw: a training scan, classified with its own model, has no
/// unknown word (all its dropped words were counted as unknown before). Scans of classes the
/// model's training truth lacks (corpus two's human, chair and swivel chair against a model
/// of boxes and balloons) are warned about by name, and the words dropped are given as a
/// share of the tokens. A folder given for the model says which file to give.
#[test]
fn learn_classify_counts_stop_words_apart_and_names_classes_the_model_lacks() {
    let _cores = crate::real_time_blocking();
    let t = trained();
    let dir = t.dir.path().join("stop-words");
    // Stop words at a low threshold, so that there are many.
    let mut config = RunConfig::thesis(2).unwrap();
    config.max_document_frequency = Some(0.3);
    config.lda.iterations = 100;
    config.lda.burn_in = 60;
    config.lda.chains = 1;
    let outcome = run::run(&t.train, &config).unwrap();
    assert!(!outcome.bags.stop_words.is_empty());
    run::write(&dir, &outcome).unwrap();
    let model = dir.join("model.tslda");
    let classifier = Classifier::load(&model).unwrap();
    assert_eq!(
        classifier.stop_words.as_ref().map(|s| s.len()),
        Some(outcome.bags.stop_words.len())
    );
    // The first training scene: the same RANSAC stream (scene 0), so the same words.
    let first = scene_io::corpus_scene_files(&t.train).unwrap()[0].clone();
    let c = classifier.classify(&[first], &config.prepare, 1).unwrap();
    let kept: usize = c.documents.iter().map(|d| d.tokens() as usize).sum();
    assert_eq!(c.unknown_words, 0);
    assert!(c.stop_words.is_some_and(|s| s > 0), "{:?}", c.stop_words);
    assert_eq!(c.tokens, kept + c.stop_words.unwrap());
    assert!(c.unknown_classes.is_empty());

    // Corpus two's scene 2: a human, a chair and a swivel chair.
    let two = t.dir.path().join("corpus-two-scene-2");
    let world = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/worlds/corpus_two/scene02.toml");
    capture_seed_7(&[world], &two);
    let scans = scene_io::corpus_scene_files(&two).unwrap();
    let mut args: Vec<&std::ffi::OsStr> =
        vec!["classify".as_ref(), "--model".as_ref(), model.as_os_str()];
    args.extend(scans.iter().map(|p| p.as_os_str()));
    let o = learn(&args);
    assert!(o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains(
            "warning: the scans' truth has 3 classes that the model's training truth has not: \
             chair, human, swivel_chair (its topics stand for balloon, box: "
        ),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(" %) not in the training vocabulary and ")
            && stdout.contains(" %) of the training's stop words were dropped"),
        "{stdout}"
    );
    args.push("--json".as_ref());
    let o = learn(&args);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        json["unknown_classes"],
        serde_json::json!(["chair", "human", "swivel_chair"])
    );
    let n = |k: &str| json[k].as_u64().unwrap();
    assert!(
        n("tokens") >= n("unknown_words") + n("stop_words"),
        "{json}"
    );

    // A folder for the model: which file to give.
    let o = learn(&[
        "classify".as_ref(),
        "--model".as_ref(),
        dir.as_os_str(),
        scans[0].as_os_str(),
    ]);
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim_end(),
        format!(
            "tiltscan-learn: {}: is a folder; give the model file, {}",
            dir.display(),
            model.display()
        )
    );
}

/// Corpus two (39 scenes, 82 objects) segments into exactly its objects: one segment each,
/// none of the room, each at least 80 % one object's points (the thesis's "39 scenes segmented into
/// 82 documents", §5.1.2).
#[test]
fn learn_corpus_two_segments_into_its_82_objects() {
    let _cores = crate::real_time_blocking();
    let worlds: Vec<PathBuf> = (1..=39)
        .map(|s| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../fixtures/worlds/corpus_two")
                .join(format!("scene{s:02}.toml"))
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("corpus_two");
    capture_seed_7(&worlds, &corpus);
    let prepared = method::prepare(&corpus, &PrepareParams::for_rooms().unwrap()).unwrap();
    let mut seen = BTreeMap::new();
    for (si, scene) in prepared.scenes.iter().enumerate() {
        let labels = scene.point_objects.as_ref().unwrap();
        let truth = scene.truth.as_ref().unwrap();
        for s in prepared.segments.iter().filter(|s| s.scene == si) {
            let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
            for o in s.members.iter().filter_map(|&m| labels[m]) {
                *counts.entry(o).or_default() += 1;
            }
            let (&object, &count) = counts
                .iter()
                .max_by_key(|(o, c)| (**c, std::cmp::Reverse(**o)))
                .unwrap();
            let o = &truth.objects[object as usize];
            let purity = count as f64 / s.members.len() as f64;
            assert!(
                !o.background,
                "{} segment {} is {}",
                scene.name, s.index, o.name
            );
            // Not the 95 % of corpus one: a segment near another object or the floor keeps a
            // few stray points (scene 03's chair, beside a person, is 87 % one object's points
            // with this capture seed).
            assert!(
                purity >= 0.8,
                "{} segment {}: {purity} of it is {}",
                scene.name,
                s.index,
                o.name
            );
            let earlier = seen.insert((si, object), s.index);
            assert_eq!(earlier, None, "{} {}: two segments", scene.name, o.name);
        }
    }
    assert_eq!(prepared.segments.len(), 82);
    assert_eq!(seen.len(), 82);
}

/// `tiltscan-learn sweep` trains one Gibbs chain per LDA run unless its `--config` sets
/// `[lda] chains` (`run` keeps four): the chain count is recorded in `sweep/sweep.json`.
#[test]
fn learn_cli_sweep_trains_one_chain_unless_configured() {
    let _cores = crate::real_time_blocking();
    let t = trained();
    let dir = t.dir.path().join("cli-sweep");
    std::fs::create_dir_all(&dir).unwrap();
    let grid = dir.join("grid.toml");
    std::fs::write(
        &grid,
        "types = [2]\nsupports = [0.2]\nrasters = [3]\nlevels = [9]\nalphas = [0.05]\n\
         betas = [0.05]\nlinkages = false\n",
    )
    .unwrap();
    let config = dir.join("chains.toml");
    std::fs::write(
        &config,
        "[lda]\nchains = 2\niterations = 60\nburn_in = 30\n",
    )
    .unwrap();
    let fast = dir.join("fast.toml");
    std::fs::write(&fast, "[lda]\niterations = 60\nburn_in = 30\n").unwrap();
    for (name, cfg, want) in [("default", &fast, 1), ("two", &config, 2)] {
        let out = dir.join(name);
        let o = learn(&[
            "sweep".as_ref(),
            t.train.as_os_str(),
            "--grid".as_ref(),
            grid.as_os_str(),
            "--config".as_ref(),
            cfg.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        assert!(o.status.success());
        let spec: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("sweep/sweep.json")).unwrap()).unwrap();
        assert_eq!(spec["chains"], want, "{name}: {spec}");
        let rows = std::fs::read_to_string(out.join("sweep/results.jsonl")).unwrap();
        assert_eq!(rows.lines().count(), 1, "{rows}");
    }
}
