//! Integration tests of `report`: a synthetic run and sweep (seeded) rendered to HTML, SVG, PNG
//! and summary.json; self-containment, parseable figures, PNG sizes, determinism, and clear
//! errors for bad input, through the library and the command.

use crate::learn;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_learner::report::data::{
    Accuracy, ClassPairs, ClassSimilarityRow, DamagedScene, RunData, RunSettings, ScenePoints,
    SegmentRow, SweepRow,
};
use tiltscan_learner::report::{self, PNG_SCALE, ReportError};
use tiltscan_learner::sweep::{Grid, Shard, SweepSpec};

const CLASSES: [&str; 3] = ["balloon", "box", "chair"];
const LINKAGES: [&str; 3] = ["single", "average", "complete"];

/// A corpus of `scenes` scenes with 2–4 objects each; LDA gets most segments right.
pub(crate) fn synthetic_run(scenes: usize, seed: u64, truth: bool) -> RunData {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let topics = CLASSES.len();
    let mut segments = Vec::new();
    let mut points_of = Vec::new();
    for s in 0..scenes {
        let scene = format!("{s:06}.scan");
        let mut pts: Vec<[f32; 3]> = Vec::new();
        let mut tps: Vec<Option<u16>> = Vec::new();
        // Floor and a back wall: background.
        for _ in 0..800 {
            let (x, y) = (
                rng.random_range(0.5..5.0f32),
                rng.random_range(-2.5..2.5f32),
            );
            pts.push([x, y, 0.0]);
            tps.push(None);
            pts.push([5.0, y, rng.random_range(0.0..2.0f32)]);
            tps.push(None);
        }
        let objects = rng.random_range(2..5usize);
        for index in 0..objects {
            let class = rng.random_range(0..CLASSES.len());
            let lda = if rng.random::<f64>() < 0.85 {
                class
            } else {
                rng.random_range(0..topics)
            };
            let mut theta: Vec<f64> = (0..topics).map(|_| rng.random::<f64>() * 0.1).collect();
            theta[lda] += 1.0;
            let sum: f64 = theta.iter().sum();
            theta.iter_mut().for_each(|t| *t /= sum);
            let (cx, cy) = (rng.random_range(1.0..4.5f32), -2.0 + index as f32 * 1.2);
            let n = rng.random_range(150..400usize);
            for _ in 0..n {
                let (dy, dz) = (
                    rng.random_range(-0.3..0.3f32),
                    rng.random_range(0.0..0.6f32),
                );
                let size = match class {
                    0 => 0.3,
                    1 => 0.6,
                    _ => 0.9,
                };
                pts.push([cx - 0.2, cy + dy, dz * size / 0.6]);
                tps.push(Some(lda as u16));
            }
            let hclust = LINKAGES
                .iter()
                .map(|l| (l.to_string(), rng.random_range(0..topics)))
                .collect();
            segments.push((
                class,
                SegmentRow {
                    scene: scene.clone(),
                    index,
                    points: n,
                    truth: truth.then(|| CLASSES[class].to_string()),
                    lda,
                    theta,
                    hclust,
                },
            ));
        }
        points_of.push(ScenePoints {
            scene,
            points: pts,
            topic: tps,
        });
    }
    let n = segments.len();
    let mut similarity = vec![vec![0.0; n]; n];
    for i in 0..n {
        similarity[i][i] = 1.0;
        for j in 0..i {
            let same = segments[i].0 == segments[j].0;
            let v = if same {
                rng.random_range(0.55..0.9)
            } else {
                rng.random_range(0.05..0.35)
            };
            similarity[i][j] = v;
            similarity[j][i] = v;
        }
    }
    let class_pairs = truth.then(|| {
        let classes: Vec<usize> = segments.iter().map(|(c, _)| *c).collect();
        class_pairs_of(&classes, &similarity)
    });
    RunData {
        corpus: "synthetic".into(),
        classes: CLASSES.len(),
        settings: RunSettings {
            kind: 2,
            support: 0.2,
            raster: 3,
            levels: 13,
            alpha: 0.025,
            beta: 0.05,
            topics,
            iterations: 200,
            seed,
            chains: 1,
            burn_in: Some(300),
            max_document_frequency: Some(0.7),
        },
        segments: segments.into_iter().map(|(_, s)| s).collect(),
        similarity,
        class_similarity: truth.then_some(ClassSimilarityRow {
            intra: 0.72,
            inter: 0.21,
            ratio: 0.21 / 0.72,
        }),
        class_pairs,
        accuracy: truth.then(|| Accuracy {
            lda: 0.875,
            hclust: LINKAGES
                .iter()
                .zip([0.5, 0.625, 0.75])
                .map(|(l, a)| (l.to_string(), a))
                .collect(),
            scores: Default::default(),
        }),
        scenes: points_of,
        damaged_scenes: Vec::new(),
    }
}

/// The class × class means of `similarity` (segments of class `classes[i]`, an index into
/// [`CLASSES`]), as `run` records them: intra over pairs of distinct segments.
fn class_pairs_of(classes: &[usize], similarity: &[Vec<f64>]) -> ClassPairs {
    let k = CLASSES.len();
    let pairs = (0..k)
        .map(|a| {
            (0..k)
                .map(|b| {
                    let mut values = Vec::new();
                    for (i, &ci) in classes.iter().enumerate() {
                        for (j, &cj) in classes.iter().enumerate() {
                            if ci == a && cj == b && i != j {
                                values.push(similarity[i][j]);
                            }
                        }
                    }
                    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
                })
                .collect()
        })
        .collect();
    ClassPairs {
        classes: CLASSES.iter().map(|c| c.to_string()).collect(),
        pairs,
    }
}

/// The thesis's grid in small: 2 types × 3 supports × 2 rasters × 2 levels, three linkages and
/// 4 × 3 (alpha, beta) per feature setting.
fn synthetic_sweep(seed: u64) -> Vec<SweepRow> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut rows = Vec::new();
    for kind in [1u8, 2] {
        for support in [0.1, 0.2, 0.3] {
            for raster in [3usize, 5] {
                for levels in [5usize, 13] {
                    let intra: f64 = rng.random_range(0.4..0.9);
                    let inter: f64 = rng.random_range(0.1..0.4);
                    let base = if kind == 2 { 0.8 } else { 0.6 };
                    let row = |method: &str, alpha, beta, accuracy: f64| SweepRow {
                        kind,
                        support,
                        raster,
                        levels,
                        method: method.into(),
                        alpha,
                        beta,
                        accuracy: accuracy.clamp(0.0, 1.0),
                        max_document_frequency: None,
                        seed: None,
                        purity: None,
                        intra: Some(intra),
                        inter: Some(inter),
                        ratio: Some(inter / intra),
                        seconds: 0.5,
                    };
                    for l in LINKAGES {
                        rows.push(row(l, None, None, rng.random_range(0.3..0.9)));
                    }
                    for alpha in [0.012, 0.025, 0.05, 0.1] {
                        for beta in [0.05, 0.1, 0.2] {
                            let acc = base + rng.random_range(-0.2..0.25) - alpha;
                            rows.push(row("lda", Some(alpha), Some(beta), acc));
                        }
                    }
                }
            }
        }
    }
    rows
}

fn write_inputs(dir: &Path, run: &RunData, sweep: Option<&[SweepRow]>) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("run.json"), serde_json::to_string(run).unwrap()).unwrap();
    if let Some(rows) = sweep {
        std::fs::create_dir_all(dir.join("sweep")).unwrap();
        let text: String = rows
            .iter()
            .map(|r| serde_json::to_string(r).unwrap() + "\n")
            .collect();
        std::fs::write(dir.join("sweep/results.jsonl"), text).unwrap();
    }
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect()
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    // Not a blank canvas: some pixel differs from the first.
    let px = info.line_size / info.width as usize;
    let first = &buf[..px];
    assert!(buf[..info.buffer_size()].chunks(px).any(|p| p != first));
    (info.width, info.height)
}

/// The sweep's figures a report always draws, in order; `alpha_beta_selected` follows them
/// when the thesis's cut keeps some of the sweep's feature settings but not all.
const SWEEP_FIGURES: [&str; 4] = [
    "class_similarity",
    "accuracy_histograms",
    "accuracy_by_setting",
    "alpha_beta",
];

/// The feature settings (type, support, raster, levels) whose LDA runs average 70 % or more,
/// counted here from the rows, and the number of settings with LDA runs.
fn kept_settings(rows: &[SweepRow]) -> (usize, usize) {
    let mut sums: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.method == "lda") {
        let key = format!("{} {} {} {}", r.kind, r.support, r.raster, r.levels);
        let e = sums.entry(key).or_default();
        e.0 += r.accuracy;
        e.1 += 1;
    }
    let kept = sums.values().filter(|(s, n)| s / *n as f64 >= 0.7).count();
    (kept, sums.len())
}

/// A sweep of one feature setting and one LDA run is reported in the singular ("its 1
/// setting", "Their 1 run average"; it said "all 1 settings", "Their 1 runs").
#[test]
fn a_sweep_of_one_run_is_reported_in_the_singular() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synthetic_run(6, 7, true);
    let one: Vec<SweepRow> = synthetic_sweep(8)
        .into_iter()
        .filter(|r| r.method == "lda")
        .take(1)
        .map(|r| SweepRow { accuracy: 0.8, ..r })
        .collect();
    write_inputs(tmp.path(), &run, Some(&one));
    let out = tmp.path().join("report");
    report::write(tmp.path(), &out).unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("its 1 setting."), "{html}");
    assert!(html.contains("Their 1 run average"), "{html}");
    for plural in ["1 runs", "1 settings"] {
        assert!(!html.contains(plural), "{plural}: {html}");
    }
}

#[test]
fn a_full_report_is_self_contained_and_every_figure_parses() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synthetic_run(6, 7, true);
    let sweep = synthetic_sweep(8);
    write_inputs(tmp.path(), &run, Some(&sweep));
    let out = tmp.path().join("report");
    let written = report::write(tmp.path(), &out).unwrap();
    assert_eq!(written.sweep_rows, Some(sweep.len()));
    assert_eq!(written.html, out.join("report.html"));

    // Type 2's settings average about 0.8, type 1's about 0.6: the cut keeps some.
    let (kept, of) = kept_settings(&sweep);
    assert!(0 < kept && kept < of, "{kept} of {of}");
    let mut names: Vec<String> = ["similarity", "class_pairs", "topics"]
        .iter()
        .chain(SWEEP_FIGURES.iter())
        .chain(&["alpha_beta_selected"])
        .map(|s| s.to_string())
        .collect();
    names.extend((0..6).map(|s| format!("scene_{s:06}")));
    let got: Vec<String> = written
        .figures
        .iter()
        .map(|(svg, _)| svg.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(got, names);

    let html = std::fs::read_to_string(&written.html).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    for bad in [
        "src=\"http",
        "href=\"http",
        "<script",
        "<img",
        "<link",
        "url(",
    ] {
        assert!(!html.contains(bad), "report.html contains {bad}");
    }
    assert_eq!(html.matches("<svg ").count(), names.len());
    for name in &names {
        assert!(html.contains(&format!("<figure id=\"{name}\">")), "{name}");
    }
    // The best feature settings and the thesis's choice of them, in the page and the summary.
    assert!(
        html.contains("LDA per feature setting"),
        "no table of settings"
    );
    assert!(
        html.contains(&format!(
            "The thesis keeps the feature settings whose mean is 70 % or more (§5.3.2): here \
             {kept} of {of}."
        )),
        "no choice of {kept} of {of} settings"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&written.summary).unwrap()).unwrap();
    assert_eq!(summary["sweep_lda_selected"]["settings"], kept);
    assert_eq!(summary["sweep_lda_settings"].as_array().unwrap().len(), of);
    // The headline table and the confusion of topics and classes.
    assert!(html.contains("87.5 %"));
    assert!(html.contains("LDA topics against true classes"));
    for class in CLASSES {
        assert!(html.contains(&format!("<th class=\"l\">{class}</th>")));
    }

    let options = resvg::usvg::Options::default();
    for (svg_path, png_path) in &written.figures {
        let text = std::fs::read_to_string(svg_path).unwrap();
        let tree = resvg::usvg::Tree::from_str(&text, &options)
            .unwrap_or_else(|e| panic!("{}: {e}", svg_path.display()));
        let size = tree.size();
        let (w, h) = png_size(&std::fs::read(png_path).unwrap());
        assert_eq!(w, size.width() as u32 * PNG_SCALE, "{}", png_path.display());
        assert_eq!(
            h,
            size.height() as u32 * PNG_SCALE,
            "{}",
            png_path.display()
        );
        // The HTML inlines exactly the file's SVG.
        assert!(html.contains(&text), "{}", svg_path.display());
    }
}

#[test]
fn each_scene_is_a_labelled_point_cloud() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synthetic_run(3, 21, true);
    write_inputs(tmp.path(), &run, None);
    let written = report::write(tmp.path(), &tmp.path().join("r")).unwrap();
    assert_eq!(written.clouds.len(), 3);
    for (path, scene) in written.clouds.iter().zip(&run.scenes) {
        assert_eq!(
            path.file_name().unwrap().to_string_lossy(),
            format!("scene_{}.ply", scene.scene.trim_end_matches(".scan"))
        );
        let import = tiltscan_learner::io::read(path).unwrap();
        assert_eq!(import.dropped, 0);
        let cloud = import.cloud;
        assert_eq!(cloud.len(), scene.points.len());
        let labels = cloud.labels().unwrap();
        let colours = cloud.colours().unwrap();
        for (i, (p, t)) in scene.points.iter().zip(&scene.topic).enumerate() {
            let got = cloud.positions()[i];
            for k in 0..3 {
                assert!((got[k] - f64::from(p[k])).abs() < 1e-6);
            }
            assert_eq!(labels[i], t.map(u32::from));
            // Background grey, topics in colour: the same as the scene's figure.
            assert_eq!(colours[i] == [0xc8, 0xc8, 0xc8], t.is_none());
        }
    }
}

/// A class has one colour in the point clouds (and the figures, which share it) whichever
/// topic LDA gave it: the same run with its topics renumbered colours every point as before
/// (the colours followed the topic's number, and changed from run to run).
#[test]
fn a_class_keeps_its_point_cloud_colour_when_its_topic_changes() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synthetic_run(3, 21, true);
    let topics = run.settings.topics;
    let turn = |t: usize| (t + 1) % topics;
    let mut turned = run.clone();
    for s in &mut turned.segments {
        s.lda = turn(s.lda);
        s.theta.rotate_right(1);
    }
    for sc in &mut turned.scenes {
        for t in sc.topic.iter_mut().flatten() {
            *t = turn(usize::from(*t)) as u16;
        }
    }
    let colours = |run: &RunData, name: &str| -> Vec<Vec<[u8; 3]>> {
        let dir = tmp.path().join(name);
        write_inputs(&dir, run, None);
        let written = report::write(&dir, &dir.join("r")).unwrap();
        written
            .clouds
            .iter()
            .map(|path| {
                let cloud = tiltscan_learner::io::read(path).unwrap().cloud;
                cloud.colours().unwrap().to_vec()
            })
            .collect()
    };
    let (a, b) = (colours(&run, "a"), colours(&turned, "b"));
    assert_eq!(a.len(), 3);
    assert!(a == b, "the colours changed with the topics' numbers");
    // And they are the figures' colours of each point's topic.
    let classes = report::stats::topic_classes(&run);
    for (scene, cloud) in run.scenes.iter().zip(&a) {
        for (t, rgb) in scene.topic.iter().zip(cloud) {
            if let Some(t) = t {
                let hex = report::figures::topic_colour(&classes, usize::from(*t));
                assert_eq!(format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2]), hex);
            }
        }
    }
}

#[test]
fn summary_has_the_contract_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let mut run = synthetic_run(3, 1, true);
    // The chair's segments are more like the boxes' than like each other.
    run.class_pairs = Some(ClassPairs {
        classes: CLASSES.iter().map(|c| c.to_string()).collect(),
        pairs: vec![
            vec![Some(0.8), Some(0.1), Some(0.2)],
            vec![Some(0.1), Some(0.6), Some(0.45)],
            vec![Some(0.2), Some(0.45), Some(0.36)],
        ],
    });
    let sweep = synthetic_sweep(2);
    write_inputs(tmp.path(), &run, Some(&sweep));
    let written = report::write(tmp.path(), &tmp.path().join("r")).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&written.summary).unwrap()).unwrap();
    for (class, ratio) in [("balloon", 0.25), ("box", 0.75), ("chair", 1.25)] {
        let got = v["class_ratios"][class].as_f64().unwrap();
        assert!((got - ratio).abs() < 1e-12, "{class}: {got}");
    }
    assert_eq!(v["class_ratios"].as_object().unwrap().len(), 3);
    assert_eq!(v["corpus"], "synthetic");
    assert_eq!(v["segments"], run.segments.len());
    assert_eq!(v["classes"], 3);
    assert_eq!(v["lda_accuracy"], 0.875);
    assert_eq!(v["hclust_accuracy"]["single"], 0.5);
    assert_eq!(v["hclust_accuracy"]["average"], 0.625);
    assert_eq!(v["hclust_accuracy"]["complete"], 0.75);
    assert_eq!(v["intra"], 0.72);
    let lda = &v["sweep"]["lda"];
    let lda_rows: Vec<&SweepRow> = sweep.iter().filter(|r| r.method == "lda").collect();
    assert_eq!(lda["runs"], lda_rows.len());
    let best = lda_rows.iter().map(|r| r.accuracy).fold(0.0, f64::max);
    assert_eq!(lda["best"], best);
    let mean = lda_rows.iter().map(|r| r.accuracy).sum::<f64>() / lda_rows.len() as f64;
    assert!((lda["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
    for m in ["single", "average", "complete"] {
        assert_eq!(v["sweep"][m]["runs"], 24);
        assert_eq!(v["sweep_by_type"][m]["1"]["runs"], 12);
        assert_eq!(v["sweep_by_type"][m]["2"]["runs"], 12);
    }
    let type2: Vec<f64> = lda_rows
        .iter()
        .filter(|r| r.kind == 2)
        .map(|r| r.accuracy)
        .collect();
    let mean2 = type2.iter().sum::<f64>() / type2.len() as f64;
    assert!((v["sweep_by_type"]["lda"]["2"]["mean"].as_f64().unwrap() - mean2).abs() < 1e-12);
}

#[test]
fn same_input_gives_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    write_inputs(
        tmp.path(),
        &synthetic_run(4, 3, true),
        Some(&synthetic_sweep(4)),
    );
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    report::write(tmp.path(), &a).unwrap();
    report::write(tmp.path(), &b).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (name, bytes) in &fa {
        assert!(bytes == &fb[name], "{name} differs between two runs");
    }
    // The same rows in another order (a sweep appends them as its parallel runs end; a merge
    // writes them in grid order) give the same report.
    let shuffled = tempfile::tempdir().unwrap();
    let mut rows = synthetic_sweep(4);
    rows.reverse();
    rows.rotate_left(7);
    write_inputs(shuffled.path(), &synthetic_run(4, 3, true), Some(&rows));
    let d = shuffled.path().join("d");
    report::write(shuffled.path(), &d).unwrap();
    let fd = files(&d);
    assert_eq!(fa.keys().collect::<Vec<_>>(), fd.keys().collect::<Vec<_>>());
    for (name, bytes) in &fa {
        assert!(
            bytes == &fd[name],
            "{name} depends on the order of the rows"
        );
    }
    // Different data gives a different picture: the comparison can fail.
    let other = tempfile::tempdir().unwrap();
    write_inputs(other.path(), &synthetic_run(4, 4, true), None);
    let c = other.path().join("c");
    report::write(other.path(), &c).unwrap();
    assert_ne!(fa["similarity.png"], files(&c)["similarity.png"]);
}

#[test]
fn without_a_sweep_or_truth_the_report_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    write_inputs(tmp.path(), &synthetic_run(2, 5, false), None);
    let written = report::write(tmp.path(), &tmp.path().join("r")).unwrap();
    assert_eq!(written.sweep_rows, None);
    assert_eq!(written.figures.len(), 2 + 2);
    // No class × class figure without classes.
    assert!(!tmp.path().join("r/class_pairs.svg").exists());
    let html = std::fs::read_to_string(&written.html).unwrap();
    assert!(html.contains("No sweep"));
    assert!(html.contains("no ground truth"));
    for f in SWEEP_FIGURES {
        assert!(!tmp.path().join("r").join(format!("{f}.svg")).exists());
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&written.summary).unwrap()).unwrap();
    assert!(v["lda_accuracy"].is_null());
    assert!(v.get("class_ratios").is_none(), "{v}");
    for l in LINKAGES {
        assert!(v["hclust_accuracy"][l].is_null(), "{l}");
    }
    assert!(v["sweep"].is_null());

    // Nor of a run.json written before the classes' means were: the page says why.
    let tmp = tempfile::tempdir().unwrap();
    let mut old = synthetic_run(2, 5, true);
    old.class_pairs = None;
    write_inputs(tmp.path(), &old, None);
    let written = report::write(tmp.path(), &tmp.path().join("r")).unwrap();
    assert_eq!(written.figures.len(), 2 + 2);
    assert!(!tmp.path().join("r/class_pairs.svg").exists());
    let page = std::fs::read_to_string(&written.html).unwrap();
    assert!(page.contains("written before it recorded the classes"));
}

#[test]
fn an_empty_run_still_renders() {
    let mut run = synthetic_run(1, 9, true);
    run.segments.clear();
    run.similarity.clear();
    run.scenes[0].points.clear();
    run.scenes[0].topic.clear();
    let tmp = tempfile::tempdir().unwrap();
    write_inputs(tmp.path(), &run, Some(&[]));
    let written = report::write(tmp.path(), &tmp.path().join("r")).unwrap();
    assert_eq!(written.sweep_rows, Some(0));
    assert!(
        std::fs::read_to_string(&written.html)
            .unwrap()
            .contains("No figure of")
    );
}

fn error_of(dir: &Path) -> ReportError {
    report::write(dir, &dir.join("r")).unwrap_err()
}

#[test]
fn bad_input_is_named_with_file_field_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    // No run.json at all.
    let e = error_of(tmp.path());
    assert!(matches!(e, ReportError::Read { .. }), "{e:?}");
    assert!(e.to_string().contains("run.json"), "{e}");

    // Not JSON.
    std::fs::write(tmp.path().join("run.json"), "{\"corpus\": ").unwrap();
    let e = error_of(tmp.path());
    assert!(matches!(e, ReportError::RunJson { .. }), "{e:?}");
    assert!(e.to_string().contains("run.json"), "{e}");

    // Parts that disagree.
    let mut run = synthetic_run(2, 1, true);
    run.similarity.pop();
    write_inputs(tmp.path(), &run, None);
    let e = error_of(tmp.path());
    assert!(e.to_string().contains("similarity"), "{e}");
    let mut run = synthetic_run(2, 1, true);
    run.segments[1].theta.push(0.0);
    write_inputs(tmp.path(), &run, None);
    assert!(
        error_of(tmp.path())
            .to_string()
            .contains("segments[1].theta")
    );
    let mut run = synthetic_run(2, 1, true);
    run.scenes[1].topic.pop();
    write_inputs(tmp.path(), &run, None);
    assert!(error_of(tmp.path()).to_string().contains("scenes[1].topic"));
    let mut run = synthetic_run(2, 1, true);
    if let Some(c) = &mut run.class_pairs {
        c.pairs[2].pop();
    }
    write_inputs(tmp.path(), &run, None);
    let e = error_of(tmp.path()).to_string();
    assert!(
        e.contains("class_pairs.pairs[2]: 2 values for 3 classes"),
        "{e}"
    );
    let mut run = synthetic_run(2, 1, true);
    run.segments[0].lda = 3;
    write_inputs(tmp.path(), &run, None);
    let e = error_of(tmp.path()).to_string();
    assert!(e.contains("segments[0].lda: topic 3 of 3 topics"), "{e}");
    let mut run = synthetic_run(2, 1, true);
    let last = run.scenes[1].topic.len() - 1;
    run.scenes[1].topic[last] = Some(3);
    write_inputs(tmp.path(), &run, None);
    let e = error_of(tmp.path()).to_string();
    assert!(e.contains("scenes[1].topic: topic 3 of 3 topics"), "{e}");
    // JSON has no NaN, but a coordinate can overflow f32.
    let mut run = synthetic_run(2, 1, true);
    run.scenes[0].points[5] = [1.0, 0.0, 0.0];
    let text = serde_json::to_string(&run)
        .unwrap()
        .replacen("[1.0,0.0,0.0]", "[1e60,0.0,0.0]", 1);
    std::fs::write(tmp.path().join("run.json"), text).unwrap();
    // serde_json (float_roundtrip) refuses it while parsing, naming the column.
    let e = error_of(tmp.path()).to_string();
    assert!(
        e.contains("run.json") && e.contains("number out of range at line 1 column"),
        "{e}"
    );

    // A sweep with a bad third line (a blank line in between is no data and not counted).
    let run = synthetic_run(2, 1, true);
    let rows = synthetic_sweep(1);
    write_inputs(tmp.path(), &run, Some(&rows[..2]));
    let sweep = tmp.path().join("sweep/results.jsonl");
    let mut text = std::fs::read_to_string(&sweep).unwrap();
    text.push_str("\n{\"kind\": 2, \"support\": 0.2}\n");
    std::fs::write(&sweep, &text).unwrap();
    let e = error_of(tmp.path());
    match &e {
        ReportError::SweepLine { path, line, .. } => {
            assert_eq!(path, &sweep);
            assert_eq!(*line, 4);
        }
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("results.jsonl line 4"), "{e}");

    // An accuracy that is not a fraction (a percentage, say).
    let mut bad = rows[0].clone();
    bad.accuracy = 87.5;
    write_inputs(tmp.path(), &run, Some(&[rows[0].clone(), bad]));
    let e = error_of(tmp.path());
    assert!(e.to_string().contains("line 2"), "{e}");
    assert!(e.to_string().contains("87.5"), "{e}");

    // A method no sweep runs, and two rows of one run, are refused with the file and the line,
    // not counted.
    let mut other = rows[0].clone();
    other.method = "ward".into();
    write_inputs(
        tmp.path(),
        &run,
        Some(&[rows[0].clone(), rows[1].clone(), other]),
    );
    let e = error_of(tmp.path()).to_string();
    assert!(
        e.contains("results.jsonl line 3") && e.contains("unknown method \"ward\""),
        "{e}"
    );
    let lda = rows.iter().find(|r| r.method == "lda").unwrap();
    let mut again = lda.clone();
    again.accuracy = 0.1;
    write_inputs(
        tmp.path(),
        &run,
        Some(&[lda.clone(), rows[0].clone(), rows[1].clone(), again]),
    );
    let e = error_of(tmp.path());
    assert!(matches!(e, ReportError::SweepLine { line: 4, .. }), "{e:?}");
    let e = e.to_string();
    assert!(
        e.contains(&sweep.display().to_string()) && e.contains("the run of line 1"),
        "{e}"
    );
    // The same feature setting and priors with another seed is another run.
    let mut seeded = lda.clone();
    seeded.seed = Some(9);
    write_inputs(tmp.path(), &run, Some(&[lda.clone(), seeded]));
    report::load(tmp.path()).unwrap();
    // An lda row without its priors, or a linkage with them, is no run of a sweep.
    let mut bare = lda.clone();
    bare.beta = None;
    write_inputs(tmp.path(), &run, Some(&[bare]));
    let e = error_of(tmp.path()).to_string();
    assert!(e.contains("line 1") && e.contains("alpha and beta"), "{e}");
    let mut linkage = rows[0].clone();
    linkage.alpha = Some(0.1);
    write_inputs(tmp.path(), &run, Some(&[linkage]));
    let e = error_of(tmp.path()).to_string();
    assert!(e.contains("line 1") && e.contains("linkage row"), "{e}");
}

/// The `sweep/sweep.json` of [`synthetic_sweep`]'s grid (360 runs), or of one of its shards.
fn synthetic_spec(shard: Option<Shard>) -> SweepSpec {
    SweepSpec {
        corpus: "synthetic".into(),
        grid: Grid {
            types: vec![1, 2],
            supports: vec![0.1, 0.2, 0.3],
            rasters: vec![3, 5],
            levels: vec![5, 13],
            alphas: vec![0.012, 0.025, 0.05, 0.1],
            betas: vec![0.05, 0.1, 0.2],
            linkages: true,
            max_document_frequencies: vec![],
            seeds: vec![],
        },
        classes: 3,
        iterations: 200,
        burn_in: 100,
        seed: 1,
        chains: 1,
        max_document_frequency: Some(0.7),
        segments: 20,
        shard,
        corpus_fingerprint: None,
        damaged_scenes: Vec::new(),
        fixed: Default::default(),
        truth_fingerprint: None,
    }
}

fn write_spec(dir: &Path, spec: &SweepSpec) {
    std::fs::write(
        dir.join("sweep/sweep.json"),
        serde_json::to_string_pretty(spec).unwrap(),
    )
    .unwrap();
}

/// A report of an unfinished sweep says "N of M runs" (from the grid in sweep/sweep.json) in
/// report.html, the sweep figures' captions, summary.json and the command's output, so that no
/// one takes its histograms for the whole grid's.
#[test]
fn an_unfinished_sweep_is_reported_as_n_of_m_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synthetic_run(2, 3, true);
    let rows = synthetic_sweep(4);
    assert_eq!(rows.len(), 360);
    assert_eq!(synthetic_spec(None).runs(), 360);
    write_inputs(tmp.path(), &run, Some(&rows[..100]));
    write_spec(tmp.path(), &synthetic_spec(None));
    let out = learn(&["report".as_ref(), tmp.path().as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("100 of 360 sweep runs: the sweep is unfinished"),
        "{stdout}"
    );
    let dir = tmp.path().join("report");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(
        html.contains("Unfinished sweep: 100 of 360 runs."),
        "no N of M in the page"
    );
    for name in SWEEP_FIGURES {
        let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        let at = html.find(&svg).unwrap() + svg.len();
        let caption = &html[at..at + html[at..].find("</figcaption>").unwrap()];
        assert!(
            caption.contains("Unfinished sweep: 100 of 360 runs"),
            "{name}: {caption}"
        );
    }
    let histograms = std::fs::read_to_string(dir.join("accuracy_histograms.svg")).unwrap();
    assert!(
        histograms.contains("100 of 360 runs"),
        "the figure itself says so"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        (v["sweep_runs"].as_u64(), v["sweep_grid_runs"].as_u64()),
        (Some(100), Some(360))
    );

    // Finished: "360 of 360", no warning.
    write_inputs(tmp.path(), &run, Some(&rows));
    let out = learn(&["report".as_ref(), tmp.path().as_os_str()]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("360 of 360 sweep runs (the whole grid)"),
        "{stdout}"
    );
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("360 of 360 runs: the sweep is complete"));
    assert!(!html.contains("Unfinished"));
    let histograms = std::fs::read_to_string(dir.join("accuracy_histograms.svg")).unwrap();
    assert!(!histograms.contains("unfinished"));

    // A shard's folder counts the shard's runs (12 of the 24 feature settings, 15 runs each).
    let shard = Shard { index: 1, count: 2 };
    let spec = synthetic_spec(Some(shard));
    assert_eq!(spec.runs(), 180);
    write_inputs(tmp.path(), &run, Some(&rows[..15]));
    write_spec(tmp.path(), &spec);
    let inputs = report::load(tmp.path()).unwrap();
    assert_eq!(
        inputs.grid.map(|g| (g.runs, g.shard)),
        Some((180, Some(shard)))
    );
    let html = report::render(&inputs).unwrap().html;
    assert!(html.contains("Unfinished sweep: 15 of the 180 runs of shard 1/2."));
    let out = learn(&["report".as_ref(), tmp.path().as_os_str()]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("and 15 of shard 1/2's 180 sweep runs: the sweep is unfinished"),
        "{stdout}"
    );

    // A row the grid does not have is refused with its line; so is a sweep.json that is none.
    write_spec(tmp.path(), &synthetic_spec(None));
    let mut stray = rows[3].clone();
    stray.alpha = Some(0.4);
    write_inputs(tmp.path(), &run, Some(&[rows[0].clone(), stray]));
    let e = error_of(tmp.path()).to_string();
    assert!(
        e.contains("results.jsonl line 2") && e.contains("alpha 0.4"),
        "{e}"
    );
    assert!(e.contains("grid (in sweep.json) does not have"), "{e}");
    std::fs::write(tmp.path().join("sweep/sweep.json"), "{\"corpus\": 1}").unwrap();
    let e = error_of(tmp.path());
    assert!(matches!(e, ReportError::SweepSpec { .. }), "{e:?}");
    assert!(e.to_string().contains("sweep.json"), "{e}");

    // Without sweep.json the size of the grid is unknown, and the report says that.
    std::fs::remove_file(tmp.path().join("sweep/sweep.json")).unwrap();
    write_inputs(tmp.path(), &run, Some(&rows[..100]));
    let out = learn(&["report".as_ref(), tmp.path().as_os_str()]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("100 sweep runs (no sweep/sweep.json"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v["sweep_runs"], 100);
    assert!(v["sweep_grid_runs"].is_null());
}

/// A sweep stopped while writing a row (a kill, a full disk) leaves its last line cut off: the
/// report leaves it out with a warning naming the file and line, as a resumed sweep does; the
/// same cut line with a line break after it is damage, refused with its line.
#[test]
fn a_sweep_stopped_mid_line_is_reported_without_that_line() {
    let tmp = tempfile::tempdir().unwrap();
    let run = synthetic_run(2, 3, true);
    let rows = synthetic_sweep(4);
    write_inputs(tmp.path(), &run, Some(&rows[..100]));
    write_spec(tmp.path(), &synthetic_spec(None));
    let results = tmp.path().join("sweep/results.jsonl");
    let row = serde_json::to_string(&rows[100]).unwrap();
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(&results)
        .unwrap();
    std::io::Write::write_all(&mut file, &row.as_bytes()[..row.len() / 2]).unwrap();
    drop(file);
    let out = learn(&["report".as_ref(), tmp.path().as_os_str()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(
        stderr.trim_end(),
        format!(
            "warning: {}: line 101 is cut off (the sweep was stopped while writing it): left \
             out; starting the sweep again does its run again",
            results.display()
        )
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(stdout.contains("100 of 360 sweep runs"), "{stdout}");

    let mut text = std::fs::read_to_string(&results).unwrap();
    text.push('\n');
    std::fs::write(&results, text).unwrap();
    let e = error_of(tmp.path());
    assert!(
        matches!(e, ReportError::SweepLine { line: 101, .. }),
        "{e:?}"
    );
}

/// Of a sharded sweep only shard 1/N writes the default run: the report of another shard's
/// folder (no run.json) is of its sweep results alone, through the library and the command:
/// the sweep's figures and tables, none of a run, and a summary.json with the sweep's corpus,
/// segments and classes and no run's numbers. Without results yet it says so and where the run
/// is, and writes nothing; a folder of shard 1 (or of no sweep) without run.json is named as
/// missing its run.json.
#[test]
fn a_shard_folder_without_the_default_run_reports_its_sweep_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let rows = synthetic_sweep(4);
    let dir = tmp.path().join("shard-2");
    std::fs::create_dir_all(dir.join("sweep")).unwrap();
    let sets = synthetic_spec(None).grid.feature_sets();
    let shard = Shard { index: 2, count: 3 };
    let mine: Vec<&SweepRow> = rows
        .iter()
        .filter(|r| {
            sets.iter()
                .position(|s| {
                    s.kind == r.kind
                        && s.support == r.support
                        && s.raster == r.raster
                        && s.levels == r.levels
                })
                .is_some_and(|i| shard.takes(i))
        })
        .collect();
    assert!(!mine.is_empty());
    write_spec(&dir, &synthetic_spec(Some(shard)));

    // No results yet: nothing to report.
    let e = error_of(&dir);
    assert!(
        matches!(e, ReportError::ShardWithoutRun { shard: s, .. } if s == shard),
        "{e:?}"
    );
    let message = format!(
        "{}: no run.json and no sweep/results.jsonl: this folder holds shard 2/3 of a sweep \
         that has no results yet, and of a sharded sweep only shard 1/3 writes the default run; \
         report it once the shard has results, shard 1/3's folder, or the whole sweep once \
         every shard is done (tiltscan-learn sweep merge --out DIR SHARD_DIRS..., which writes \
         DIR/report)",
        dir.display()
    );
    assert_eq!(e.to_string(), message);
    let out = learn(&["report".as_ref(), dir.as_os_str()]);
    assert!(!out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim_end(),
        format!("tiltscan-learn: {message}")
    );
    assert!(!dir.join("report").exists());

    // With results: a report of the sweep alone.
    let text: String = mine
        .iter()
        .map(|r| serde_json::to_string(r).unwrap() + "\n")
        .collect();
    std::fs::write(dir.join("sweep/results.jsonl"), text).unwrap();
    let inputs = report::load(&dir).unwrap();
    assert!(inputs.run.is_none());
    assert_eq!(
        (inputs.corpus.as_str(), inputs.segments, inputs.classes),
        ("synthetic", 20, 3)
    );
    let written = report::write(&dir, &dir.join("r")).unwrap();
    assert!(!written.has_run);
    assert!(written.clouds.is_empty());
    let names: Vec<String> = written
        .figures
        .iter()
        .map(|(svg, _)| svg.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.contains(&"accuracy_histograms.svg".to_string()),
        "{names:?}"
    );
    assert!(
        names.contains(&"class_similarity.svg".to_string()),
        "{names:?}"
    );
    for run_figure in ["similarity.svg", "topics.svg"] {
        assert!(!names.contains(&run_figure.to_string()), "{names:?}");
    }
    assert!(names.iter().all(|n| !n.starts_with("scene_")), "{names:?}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("r/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["corpus"], "synthetic");
    assert_eq!(summary["segments"], 20);
    assert_eq!(summary["classes"], 3);
    assert_eq!(summary["lda_accuracy"], serde_json::Value::Null);
    assert_eq!(summary["settings"], serde_json::Value::Null);
    assert_eq!(summary["hclust_accuracy"], serde_json::json!({}));
    assert_eq!(summary["sweep_runs"], mine.len());
    // It reads back as a summary.
    let _: report::data::Summary = serde_json::from_value(summary.clone()).expect("a summary");
    let page = std::fs::read_to_string(dir.join("r/report.html")).unwrap();
    assert!(page.contains("This folder holds shard 2/3 of a sweep and no run.json"));
    assert!(!page.contains("Headline numbers") && !page.contains("Scenes by topic"));
    assert!(page.contains("Parameter sweep"));
    let out = learn(&["report".as_ref(), dir.as_os_str()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(&format!(
            "{}: no run.json: of a sharded sweep only shard 1/N writes the default run, so \
             this is a report of the shard's sweep results alone",
            dir.display()
        )),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("read {} of shard 2/3's ", mine.len())),
        "{stdout}"
    );
    assert!(dir.join("report/report.html").is_file());

    // Shard 1 writes the run: without it, its folder is missing its run.json.
    write_spec(&dir, &synthetic_spec(Some(Shard { index: 1, count: 3 })));
    let e = error_of(&dir);
    assert!(matches!(e, ReportError::Read { .. }), "{e:?}");
    assert!(e.to_string().contains("run.json"), "{e}");
    // With the run (a folder of shard 2 written by an earlier version has one), the report is
    // the shard's.
    write_spec(&dir, &synthetic_spec(Some(shard)));
    std::fs::write(
        dir.join("run.json"),
        serde_json::to_string(&synthetic_run(2, 3, true)).unwrap(),
    )
    .unwrap();
    let inputs = report::load(&dir).unwrap();
    assert_eq!(inputs.grid.and_then(|g| g.shard), Some(shard));
    assert!(inputs.run.is_some());
}

/// With a run every field of summary.json is there, `settings` an object, as before they
/// could be absent, and it reads back (one of a sweep alone reads back too: see
/// `a_shard_folder_without_the_default_run_reports_its_sweep_alone`).
#[test]
fn a_summary_with_a_run_has_every_field_and_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    write_inputs(tmp.path(), &synthetic_run(2, 5, true), None);
    report::write(tmp.path(), &tmp.path().join("r")).unwrap();
    let text = std::fs::read_to_string(tmp.path().join("r/summary.json")).unwrap();
    let summary: report::data::Summary = serde_json::from_str(&text).unwrap();
    assert_eq!(summary.settings.as_ref().map(|s| s.kind), Some(2));
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    for field in [
        "corpus",
        "segments",
        "lda_accuracy",
        "hclust_accuracy",
        "settings",
    ] {
        assert!(!json[field].is_null(), "{field}: {text}");
    }
}

#[test]
fn the_command_writes_the_report_and_names_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    write_inputs(tmp.path(), &synthetic_run(2, 11, true), None);
    let out = learn(&["report".as_ref(), tmp.path().as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let html: PathBuf = tmp.path().join("report").join("report.html");
    assert!(stdout.contains(&html.display().to_string()), "{stdout}");
    assert!(stdout.contains("summary.json"), "{stdout}");
    assert!(html.exists());

    let other = tmp.path().join("elsewhere");
    let out = learn(&[
        "report".as_ref(),
        tmp.path().as_os_str(),
        "--out".as_ref(),
        other.as_os_str(),
    ]);
    assert!(out.status.success());
    assert!(other.join("similarity.png").exists());

    let empty = tempfile::tempdir().unwrap();
    let out = learn(&["report".as_ref(), empty.path().as_os_str()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("run.json"), "{stderr}");
}

/// A run that used damaged scene files says so on the page, by file, offset and scans kept.
#[test]
fn a_run_on_damaged_scene_files_names_them_on_the_page() {
    let tmp = tempfile::tempdir().unwrap();
    let mut run = synthetic_run(3, 7, true);
    run.damaged_scenes = vec![DamagedScene {
        scene: "000002.scan".into(),
        offset: 18_432,
        scans: 41,
        reason: "record checksum mismatch <scan 42>".into(),
    }];
    write_inputs(tmp.path(), &run, None);
    let out = tmp.path().join("report");
    let written = report::write(tmp.path(), &out).unwrap();
    let html = std::fs::read_to_string(&written.html).unwrap();
    assert!(
        html.contains("1 scene file was damaged or cut off"),
        "{html}"
    );
    assert!(
        html.contains("000002.scan: at byte 18432, 41 intact scans used (record checksum mismatch &lt;scan 42&gt;)"),
        "{html}"
    );
    // And a run without damage says nothing of it.
    let clean = tmp.path().join("clean");
    std::fs::create_dir(&clean).unwrap();
    write_inputs(&clean, &synthetic_run(3, 7, true), None);
    let written = report::write(&clean, &clean.join("report")).unwrap();
    let html = std::fs::read_to_string(&written.html).unwrap();
    assert!(!html.contains("damaged"), "{html}");
}

/// `report` again on a run folder whose run lost a scene and whose sweep is gone: the earlier
/// report's figures and point cloud of that scene and its sweep figures are removed, the
/// others are there; a file the report did not write stays, even named like a figure, and so
/// does anything an edited summary.json names outside the report's own names.
#[test]
fn a_report_again_removes_the_figures_the_earlier_one_wrote_and_it_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    write_inputs(&dir, &synthetic_run(3, 7, true), Some(&synthetic_sweep(3)));
    let report_dir = dir.join("report");
    let report = || {
        let o = learn(&["report".as_ref(), dir.as_os_str()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let first = report();
    assert!(!first.contains("removed"), "{first}");
    let scene_files = |scene: &str| ["svg", "png", "ply"].map(|e| format!("scene_{scene}.{e}"));
    let sweep_files: Vec<String> = SWEEP_FIGURES
        .iter()
        .chain(&["alpha_beta_selected"])
        .flat_map(|f| [format!("{f}.svg"), format!("{f}.png")])
        .collect();
    for name in ["000000", "000001", "000002"]
        .iter()
        .flat_map(|s| scene_files(s))
        .chain(sweep_files.clone())
    {
        assert!(report_dir.join(&name).is_file(), "{name}");
    }
    // A file of the user's in the report folder, named like a figure but not the report's.
    std::fs::write(report_dir.join("scene_mine.png"), "mine").unwrap();

    // The run again on two scenes, without the sweep.
    write_inputs(&dir, &synthetic_run(2, 8, true), None);
    std::fs::remove_dir_all(dir.join("sweep")).unwrap();
    let again = report();
    assert!(
        again.contains(&format!(
            "removed 13 files of the earlier report in {}",
            report_dir.display()
        )) && again.contains("scene_000002.svg"),
        "{again}"
    );
    for name in scene_files("000002").iter().chain(&sweep_files) {
        assert!(!report_dir.join(name).exists(), "{name} stayed");
    }
    for name in ["000000", "000001"].iter().flat_map(|s| scene_files(s)) {
        assert!(report_dir.join(&name).is_file(), "{name}");
    }
    assert_eq!(
        std::fs::read_to_string(report_dir.join("scene_mine.png")).unwrap(),
        "mine"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report_dir.join("summary.json")).unwrap())
            .unwrap();
    let files: Vec<&str> = summary["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    // similarity, class_pairs, topics and two scenes as SVG and PNG, and the scenes' PLYs.
    assert_eq!(files.len(), 3 * 2 + 2 * 2 + 2, "{files:?}");
    assert!(files.contains(&"scene_000001.ply"), "{files:?}");

    // An edited summary.json naming files that are not the report's: none is removed.
    let outside = tmp.path().join("outside.png");
    std::fs::write(&outside, "x").unwrap();
    std::fs::create_dir_all(report_dir.join("sub")).unwrap();
    std::fs::write(report_dir.join("sub/x.png"), "x").unwrap();
    std::fs::write(report_dir.join("notes.txt"), "x").unwrap();
    let mut edited = summary.clone();
    edited["files"] = serde_json::json!([
        "../../outside.png",
        outside.display().to_string(),
        "sub/x.png",
        "sub",
        "notes.txt",
        "report.html",
        "summary.json",
        ".png"
    ]);
    std::fs::write(
        report_dir.join("summary.json"),
        serde_json::to_string(&edited).unwrap(),
    )
    .unwrap();
    let third = report();
    assert!(!third.contains("removed"), "{third}");
    assert!(outside.is_file() && report_dir.join("sub/x.png").is_file());
    assert!(report_dir.join("notes.txt").is_file() && report_dir.join("report.html").is_file());
}
