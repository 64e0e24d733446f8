//! `sweep` over a small simulated corpus: shards merged equal one unsharded sweep, and an
//! interrupted sweep resumes to the same rows.

use std::path::{Path, PathBuf};

use tiltscan_learner::method::{self, PrepareParams, Prepared};
use tiltscan_learner::report::data::SweepRow;
use tiltscan_learner::run::RunConfig;
use tiltscan_learner::sweep::{self, Grid, Shard};
use tiltscan_sim::capture::{SimCaptureOptions, capture_worlds};

/// Four scenes of corpus one (boxes and balloons) at a 1° pitch step.
fn prepared_corpus(dir: &Path) -> Prepared {
    let worlds: Vec<PathBuf> = (1..=4)
        .map(|i| {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../fixtures/worlds/corpus_one")
                .join(format!("scene{i:02}.toml"))
        })
        .collect();
    let corpus = dir.join("corpus");
    let options = SimCaptureOptions {
        pitch_step_deg: 1.0,
        seed: 5,
        ..SimCaptureOptions::default()
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    runtime
        .block_on(capture_worlds(&worlds, &corpus, &options, &mut |_, _| {}))
        .unwrap();
    method::prepare(&corpus, &PrepareParams::for_rooms().unwrap()).unwrap()
}

fn small_grid() -> Grid {
    Grid {
        types: vec![1, 2],
        supports: vec![0.2],
        rasters: vec![3],
        levels: vec![5, 13],
        alphas: vec![0.025, 0.2],
        betas: vec![0.05],
        linkages: true,
    }
}

/// The rows of a results file without their timings, in grid order.
fn rows(dir: &Path) -> Vec<SweepRow> {
    let path = dir.join(sweep::SWEEP_DIR).join(sweep::RESULTS_FILE);
    let (mut rows, _) = sweep::read_results(&path).unwrap();
    for r in &mut rows {
        r.seconds = 0.0;
    }
    sweep::sort_rows(&mut rows);
    rows
}

#[test]
fn two_shards_merged_equal_one_unsharded_sweep_and_a_cut_sweep_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared_corpus(tmp.path());
    assert!(!prepared.scored().is_empty(), "the capture has truth");
    let mut base = RunConfig::thesis(2).unwrap();
    base.lda.iterations = 60;
    base.lda.burn_in = 30;
    let grid = small_grid();
    let run = |out: &Path, shard: Option<Shard>| {
        sweep::sweep("corpus", &prepared, &base, &grid, shard, out, &|_| {}).unwrap()
    };

    let whole = tmp.path().join("whole");
    let outcome = run(&whole, None);
    // 4 feature settings × (2 LDA runs + 3 linkages).
    assert_eq!(outcome.added, 20);
    assert_eq!(outcome.features_computed, 4);
    let expected = rows(&whole);
    assert_eq!(expected.len(), 20);
    assert!(expected.iter().all(|r| (0.0..=1.0).contains(&r.accuracy)));
    // Boxes and balloons are told apart by some run: a broken pipeline scores ~50 %.
    assert!(expected.iter().any(|r| r.accuracy > 0.8), "{expected:?}");

    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    run(&one, Some(Shard { index: 1, count: 2 }));
    // Merging before every shard is done names what is missing.
    let merged = tmp.path().join("merged");
    let e = sweep::merge(std::slice::from_ref(&one), &merged)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shards missing: 2/2"), "{e}");
    run(&two, Some(Shard { index: 2, count: 2 }));
    let m = sweep::merge(&[two.clone(), one.clone()], &merged).unwrap();
    assert_eq!((m.rows, m.shards), (20, 2));
    assert_eq!(rows(&merged), expected);
    // The merged file is written in grid order.
    let (file_order, _) = sweep::read_results(&m.results).unwrap();
    let mut sorted = file_order.clone();
    sweep::sort_rows(&mut sorted);
    assert_eq!(file_order, sorted);
    let e = sweep::merge(&[one.clone(), one.clone()], &merged)
        .unwrap_err()
        .to_string();
    assert!(e.contains("given twice"), "{e}");

    // A kill in the middle of a line: the cut row is redone, none is doubled, and the cached
    // features are not computed again.
    let results = whole.join(sweep::SWEEP_DIR).join(sweep::RESULTS_FILE);
    let text = std::fs::read_to_string(&results).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let cut = format!(
        "{}\n{}",
        lines[..12].join("\n"),
        &lines[12][..lines[12].len() / 2]
    );
    std::fs::write(&results, cut).unwrap();
    let again = run(&whole, None);
    assert_eq!(
        (again.resumed, again.added, again.features_computed),
        (12, 8, 0)
    );
    assert_eq!(rows(&whole), expected);

    // Another grid in the same folder is refused.
    let other = Grid {
        levels: vec![5],
        ..small_grid()
    };
    let e = sweep::sweep("corpus", &prepared, &base, &other, None, &whole, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("another sweep") && e.contains("grid"), "{e}");
}
