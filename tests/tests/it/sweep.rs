//! `sweep` over a small simulated corpus: shards merged equal one unsharded sweep, an
//! interrupted sweep resumes to the same rows, and a grid's seeds and stop-word thresholds
//! repeat each run as a sweep with that `--config` would.

use std::path::{Path, PathBuf};

use tiltscan_learner::method::{self, PrepareParams, Prepared};
use tiltscan_learner::report::data::SweepRow;
use tiltscan_learner::run::RunConfig;
use tiltscan_learner::sweep::{self, Grid, Shard};
use tiltscan_sim::capture::SimCaptureOptions;

/// Four scenes of corpus one (boxes and balloons) at a 1° pitch step, captured into
/// `dir/corpus`.
fn captured_corpus(dir: &Path) -> PathBuf {
    let worlds: Vec<PathBuf> = (1..=4).map(crate::learn::corpus_one).collect();
    let corpus = dir.join("corpus");
    let options = SimCaptureOptions {
        pitch_step_deg: 1.0,
        seed: 5,
        ..SimCaptureOptions::default()
    };
    crate::learn::capture_in_virtual_time(&worlds, &corpus, &options);
    corpus
}

/// [`captured_corpus`], prepared.
fn prepared_corpus(dir: &Path) -> Prepared {
    let corpus = captured_corpus(dir);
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
        max_document_frequencies: Vec::new(),
        seeds: Vec::new(),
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
    std::fs::write(&results, &cut).unwrap();
    // While another process holds the folder, a sweep into it is refused before it reads (or
    // cuts) the results file.
    let held = sweep::SweepLock::acquire(&whole).unwrap();
    let e = sweep::sweep("corpus", &prepared, &base, &grid, None, &whole, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with(&whole.join(sweep::SWEEP_DIR).display().to_string())
            && e.contains(&format!("(pid {})", std::process::id())),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&results).unwrap(), cut);
    drop(held);
    // A process another test thread forked while the lock was held shares its open file until
    // it execs, and with it the flock: the first sweep after the release may find it taken for
    // that moment, and is asked again (ten seconds at most).
    let mut tries = 0;
    let again = loop {
        match sweep::sweep("corpus", &prepared, &base, &grid, None, &whole, &|_| {}) {
            Err(e) if e.to_string().contains("another sweep") && tries < 200 => {
                tries += 1;
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            r => break r.unwrap(),
        }
    };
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

#[test]
fn a_grid_with_seeds_repeats_each_lda_run_as_a_sweep_with_that_seed_would() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared_corpus(tmp.path());
    let mut base = RunConfig::thesis(2).unwrap();
    // Chains too short to converge, so that the seed shows in the accuracy.
    base.lda.iterations = 2;
    base.lda.burn_in = 1;
    base.lda.chains = 1;
    let grid = Grid {
        types: vec![2],
        levels: vec![5],
        seeds: vec![1, 7],
        ..small_grid()
    };
    assert_eq!((grid.lda_runs(), grid.runs_per_set()), (4, 7));
    let seeded = tmp.path().join("seeded");
    let outcome = sweep::sweep("corpus", &prepared, &base, &grid, None, &seeded, &|_| {}).unwrap();
    // 2 alphas × 2 seeds, and the linkages once (they use no seed).
    assert_eq!(outcome.added, 7);
    let seeded = rows(&seeded);
    let seeds: Vec<Option<u64>> = seeded.iter().map(|r| r.seed).collect();
    assert_eq!(
        seeds,
        [Some(1), Some(7), Some(1), Some(7), None, None, None],
        "grid order: alpha, then seed; the linkages without one"
    );
    for r in &seeded {
        let purity = r.purity.expect("new rows record purity");
        assert!(purity >= r.accuracy - 1e-12, "{r:?}");
    }
    let accuracies = |seed| -> Vec<f64> {
        seeded
            .iter()
            .filter(|r| r.seed == Some(seed))
            .map(|r| r.accuracy)
            .collect()
    };
    assert_ne!(accuracies(1), accuracies(7), "the seeds gave the same runs");

    // Each seed's rows are what a grid without seeds gives with that seed in --config.
    for seed in [1, 7] {
        let plain = tmp.path().join(format!("plain{seed}"));
        let config = RunConfig {
            seed,
            ..base.clone()
        };
        let grid = Grid {
            seeds: Vec::new(),
            linkages: false,
            ..grid.clone()
        };
        sweep::sweep("corpus", &prepared, &config, &grid, None, &plain, &|_| {}).unwrap();
        let plain = rows(&plain);
        assert!(plain.iter().all(|r| r.seed.is_none()));
        let mine: Vec<SweepRow> = seeded
            .iter()
            .filter(|r| r.seed == Some(seed))
            .map(|r| SweepRow {
                seed: None,
                ..r.clone()
            })
            .collect();
        assert_eq!(mine, plain, "seed {seed}");
    }

    let bad = Grid {
        seeds: vec![3, 3],
        ..grid
    };
    assert!(bad.validate().unwrap_err().contains("seeds"));
}

#[test]
fn a_grid_with_stop_word_thresholds_takes_each_as_a_sweep_with_that_config_would() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared_corpus(tmp.path());
    let mut base = RunConfig::thesis(2).unwrap();
    base.lda.iterations = 60;
    base.lda.burn_in = 30;
    let grid = Grid {
        types: vec![2],
        levels: vec![5],
        alphas: vec![0.025],
        max_document_frequencies: vec![0.3, 1.0],
        ..small_grid()
    };
    assert_eq!(grid.feature_sets().len(), 2);
    let varied = tmp.path().join("varied");
    let outcome = sweep::sweep("corpus", &prepared, &base, &grid, None, &varied, &|_| {}).unwrap();
    // Two thresholds × (1 LDA run + 3 linkages), the words computed once per threshold.
    assert_eq!((outcome.added, outcome.features_computed), (8, 2));
    let cache = |dir: &Path, name: &str| {
        std::fs::read(
            dir.join(sweep::SWEEP_DIR)
                .join(sweep::FEATURES_DIR)
                .join(name),
        )
        .unwrap()
    };
    let (cut, all) = (
        cache(&varied, "t2-s0.2-r3-v5-m0.3.ldac"),
        cache(&varied, "t2-s0.2-r3-v5-m1.ldac"),
    );
    assert!(cut.len() < all.len(), "0.3 dropped no word");
    let varied = rows(&varied);
    assert_eq!(varied.len(), 8);

    // Each threshold's rows are what a grid without thresholds gives with it in --config
    // (1 there means every word kept, as in `run`).
    for (threshold, config) in [(0.3, Some(0.3)), (1.0, None)] {
        let plain = tmp.path().join(format!("plain{threshold}"));
        let config = RunConfig {
            max_document_frequency: config,
            ..base.clone()
        };
        let grid = Grid {
            max_document_frequencies: Vec::new(),
            ..grid.clone()
        };
        sweep::sweep("corpus", &prepared, &config, &grid, None, &plain, &|_| {}).unwrap();
        let plain = rows(&plain);
        assert!(plain.iter().all(|r| r.max_document_frequency.is_none()));
        let mine: Vec<SweepRow> = varied
            .iter()
            .filter(|r| r.max_document_frequency == Some(threshold))
            .map(|r| SweepRow {
                max_document_frequency: None,
                ..r.clone()
            })
            .collect();
        assert_eq!(mine, plain, "threshold {threshold}");
    }

    for (bad, what) in [(vec![0.0], "(0, 1]"), (vec![0.5, 0.5], "repeated")] {
        let e = Grid {
            max_document_frequencies: bad,
            ..grid.clone()
        }
        .validate()
        .unwrap_err();
        assert!(
            e.contains("max_document_frequencies") && e.contains(what),
            "{e}"
        );
    }
}

/// A grid of two short LDA runs (one feature setting, two alphas, no linkages) and a config
/// of short chains, written into `dir`: `(grid, config)`.
fn two_run_grid(dir: &Path) -> (PathBuf, PathBuf) {
    let grid = dir.join("grid.toml");
    std::fs::write(
        &grid,
        "types = [2]\nsupports = [0.2]\nrasters = [3]\nlevels = [5]\nalphas = [0.025, 0.2]\n\
         betas = [0.05]\nlinkages = false\n",
    )
    .unwrap();
    (grid, fast_config(dir))
}

/// A config of short single chains, written into `dir` as `fast.toml`.
fn fast_config(dir: &Path) -> PathBuf {
    let config = dir.join("fast.toml");
    std::fs::write(
        &config,
        "[lda]\niterations = 30\nburn_in = 10\nchains = 1\n",
    )
    .unwrap();
    config
}

/// `sweep CORPUS --grid GRID --config CONFIG --out OUT`, as arguments for `learn`.
fn sweep_args<'a>(
    corpus: &'a Path,
    grid: &'a Path,
    config: &'a Path,
    out: &'a Path,
) -> Vec<&'a std::ffi::OsStr> {
    vec![
        "sweep".as_ref(),
        corpus.as_os_str(),
        "--grid".as_ref(),
        grid.as_os_str(),
        "--config".as_ref(),
        config.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]
}

/// `tiltscan-learn sweep` started again on a finished sweep (in a batch log, not a terminal)
/// says that every run is already done, instead of a progress line of "0/0 runs" with an ETA
/// of NaN seconds.
#[test]
fn a_finished_sweep_started_again_says_nothing_is_left_to_run() {
    let _cores = crate::real_time_blocking();
    let tmp = tempfile::tempdir().unwrap();
    let corpus = captured_corpus(tmp.path());
    let (grid, config) = two_run_grid(tmp.path());
    let out = tmp.path().join("out");
    let sweep = || {
        let o = crate::learn::learn(&sweep_args(&corpus, &grid, &config, &out));
        assert!(o.status.success());
        String::from_utf8(o.stderr).unwrap()
    };
    let first = sweep();
    assert!(first.contains("2/2 runs, "), "{first}");
    // One of a count is singular ("1 feature settings" before).
    assert!(
        first.contains("grid: 1 feature setting × 2 runs (2 LDA); this sweep: 1 feature setting\n"),
        "{first}"
    );
    assert!(
        first.contains("2 runs added (0 were there), 1 feature setting computed"),
        "{first}"
    );
    let again = sweep();
    assert!(
        again.contains("nothing to run: every run of this sweep (2) is already done"),
        "{again}"
    );
    assert!(
        !again.contains("NaN") && !again.contains("0/0 runs"),
        "{again}"
    );
    assert!(again.contains("0 runs added (2 were there)"), "{again}");
}

/// `tiltscan-learn sweep 2>&1 | head -2`: once `head` has its lines, stderr is a pipe with no
/// reader. The sweep's later progress and summary lines to stderr are lost, but the sweep goes
/// on to its end (exit 0, every row written), instead of a panic at the next progress line.
#[test]
fn a_sweep_whose_stderr_is_closed_runs_to_its_end() {
    let _cores = crate::real_time_blocking();
    let tmp = tempfile::tempdir().unwrap();
    let corpus = captured_corpus(tmp.path());
    let (grid, config) = two_run_grid(tmp.path());
    let out = tmp.path().join("out");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = std::process::Command::new(crate::learn::learn_binary())
        .args(sweep_args(&corpus, &grid, &config, &out))
        .stderr(writer)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("report: "), "{stdout}");
    assert_eq!(rows(&out).len(), 2);
    assert!(out.join("report/report.html").is_file());
}

/// Ctrl-C in a sweep (SIGINT): the runs in progress end and are written, no other starts, and
/// the sweep says so and how to resume, exiting 130 as the shell would for the signal; it
/// ended silently before. Started again, it does the rest, to the rows of a sweep never
/// stopped. The feature cache of the one feature setting is a FIFO, so that the signal comes
/// while the sweep waits to read it: before the setting's runs, whatever the machine's speed.
#[test]
fn a_sweep_stopped_by_sigint_says_so_and_resumes() {
    let _cores = crate::real_time_blocking();
    let tmp = tempfile::tempdir().unwrap();
    let corpus = captured_corpus(tmp.path());
    let (grid, config) = two_run_grid(tmp.path());
    let whole = tmp.path().join("whole");
    assert!(
        crate::learn::learn(&sweep_args(&corpus, &grid, &config, &whole))
            .status
            .success()
    );
    let features = whole.join(sweep::SWEEP_DIR).join(sweep::FEATURES_DIR);
    let entries: Vec<PathBuf> = std::fs::read_dir(&features)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let [cache] = entries.as_slice() else {
        panic!("one feature setting, one cache file: {entries:?}")
    };
    let words = std::fs::read(cache).unwrap();

    // A sweep started and stopped before any run: its sweep.json, no results.
    let out = tmp.path().join("out");
    let cache_dir = out.join(sweep::SWEEP_DIR).join(sweep::FEATURES_DIR);
    std::fs::create_dir_all(&cache_dir).unwrap();
    std::fs::copy(
        whole.join(sweep::SWEEP_DIR).join(sweep::SPEC_FILE),
        out.join(sweep::SWEEP_DIR).join(sweep::SPEC_FILE),
    )
    .unwrap();
    let fifo = cache_dir.join(cache.file_name().unwrap());
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let mut child = std::process::Command::new(crate::learn::learn_binary())
        .args(sweep_args(&corpus, &grid, &config, &out))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Opening the FIFO to write waits for its reader: the sweep, about to run the setting.
    let (opened_tx, opened) = std::sync::mpsc::channel();
    let path = fifo.clone();
    std::thread::spawn(move || {
        let _ = opened_tx.send(std::fs::OpenOptions::new().write(true).open(&path));
    });
    let mut writer = opened
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("the sweep did not open its feature cache")
        .unwrap();
    // stderr line by line, as it comes.
    let (line_tx, lines) = std::sync::mpsc::channel();
    let err = std::io::BufReader::new(child.stderr.take().unwrap());
    let reader = std::thread::spawn(move || {
        for line in std::io::BufRead::lines(err).map_while(Result::ok) {
            let _ = line_tx.send(line);
        }
    });
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    // Said at once, while the setting's words are still being read (the FIFO still open).
    let announced = "SIGINT: stopping once the runs in progress are written (again to end at once)";
    let mut seen = Vec::new();
    while seen.last().is_none_or(|l: &String| l != announced) {
        match lines.recv_timeout(std::time::Duration::from_secs(60)) {
            Ok(line) => seen.push(line),
            Err(e) => panic!("{e}: no announcement of the stop: {seen:?}"),
        }
    }
    std::io::Write::write_all(&mut writer, &words).unwrap();
    drop(writer);
    let status = child.wait().unwrap();
    reader.join().unwrap();
    seen.extend(lines.try_iter());
    assert_eq!(status.code(), Some(130), "{seen:?}");
    assert_eq!(
        seen.last().map(String::as_str),
        Some("stopped by SIGINT: the runs done are saved; run the same command again to resume"),
        "{seen:?}"
    );
    assert!(
        seen.iter()
            .any(|l| l.starts_with("0 runs added (0 were there)")),
        "{seen:?}"
    );
    // No summary, no report: the user asked it to stop.
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    assert!(stdout.is_empty(), "{stdout}");

    std::fs::remove_file(&fifo).unwrap();
    let again = crate::learn::learn(&sweep_args(&corpus, &grid, &config, &out));
    assert!(again.status.success());
    assert_eq!(rows(&out), rows(&whole));
}

/// The names of the files in `dir` that end in `.partial`.
fn partials(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".partial"))
        .collect()
}

/// A run or a merge cut short by a full disk leaves no `run.json` (which would make a sweep
/// take the folder's default run for done) and no cut-off file under a real name; written
/// again, it completes. A `run.json` cut off by an earlier version is named as such, not as
/// another corpus's run. /dev/full fails every write with ENOSPC, as a full disk does. Then
/// the shard folder refuses a resumption with another normal radius or relabelled truth.
#[cfg(target_os = "linux")]
#[test]
fn a_run_or_merge_cut_short_by_a_full_disk_leaves_no_run_json_and_is_written_again() {
    use std::os::unix::fs::symlink;
    use tiltscan_learner::{atomic, run};
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared_corpus(tmp.path());
    let mut base = RunConfig::thesis(2).unwrap();
    base.lda.iterations = 60;
    base.lda.burn_in = 30;
    base.lda.chains = 1;
    let outcome = run::run_prepared(prepared.clone(), &base).unwrap();
    let ply = run::ply_names(&prepared);
    let last_ply = ply.last().unwrap();

    // The disk fills while the last labelled PLY file is written.
    let out = tmp.path().join("run");
    std::fs::create_dir_all(out.join("ply")).unwrap();
    let full = atomic::partial_name(&out.join("ply").join(last_ply));
    symlink("/dev/full", &full).unwrap();
    let e = run::write(&out, &outcome).unwrap_err().to_string();
    let named = out.join("ply").join(last_ply).display().to_string();
    assert_eq!(e, format!("{named}: No space left on device (os error 28)"));
    assert!(
        !out.join(sweep::RUN_FILE).exists(),
        "run.json beside a cut run"
    );
    assert!(!out.join("ply").join(last_ply).exists());
    assert!(out.join("model.tslda").is_file());
    // So a sweep into the folder finds no default run there, and writes it.
    let grid = Grid {
        types: vec![2],
        levels: vec![5, 13],
        alphas: vec![0.025],
        linkages: false,
        ..small_grid()
    };
    let spec = sweep::SweepSpec::new("corpus", &grid, &base, &prepared, None);
    sweep::check_out(&spec, &prepared, &out).unwrap();
    // The cut-off copy is gone (here the link to /dev/full), giving its space back.
    assert!(std::fs::symlink_metadata(&full).is_err());
    let files = run::write(&out, &outcome).unwrap();
    assert!(files.run_json.is_file());
    assert_eq!(files.ply.len(), ply.len());
    assert!(partials(&out).is_empty() && partials(&out.join("ply")).is_empty());
    sweep::check_out(&spec, &prepared, &out).unwrap();

    // A run.json an earlier version left cut off.
    let text = std::fs::read(&files.run_json).unwrap();
    let cut = tmp.path().join("cut");
    std::fs::create_dir(&cut).unwrap();
    std::fs::write(cut.join(sweep::RUN_FILE), &text[..text.len() / 2]).unwrap();
    let e = sweep::check_out(&spec, &prepared, &cut)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with(&format!(
            "{}: not a whole run (",
            cut.join(sweep::RUN_FILE).display()
        )) && e.ends_with(
            "cut off or damaged; remove it and the sweep writes the default run again (or use \
             a new --out)"
        ),
        "{e}"
    );

    // Shards, the first with the run beside it; the merge's copy of that run fills the disk.
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    for (dir, index) in [(&one, 1), (&two, 2)] {
        let shard = Some(Shard { index, count: 2 });
        sweep::sweep("corpus", &prepared, &base, &grid, shard, dir, &|_| {}).unwrap();
    }
    run::write(&one, &outcome).unwrap();
    let merged = tmp.path().join("merged");
    std::fs::create_dir_all(merged.join("ply")).unwrap();
    let full = atomic::partial_name(&merged.join("ply").join(last_ply));
    symlink("/dev/full", &full).unwrap();
    let e = sweep::merge(&[one.clone(), two.clone()], &merged)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(
            "No space left on device (os error 28): the disk is full; free space and run the \
             same command again"
        ),
        "{e}"
    );
    assert!(
        !merged.join(sweep::RUN_FILE).exists(),
        "run.json beside a cut copy"
    );
    assert!(std::fs::symlink_metadata(&full).is_err());
    sweep::merge(&[one.clone(), two], &merged).unwrap();
    assert_eq!(
        std::fs::read(merged.join(sweep::RUN_FILE)).unwrap(),
        std::fs::read(one.join(sweep::RUN_FILE)).unwrap()
    );
    assert!(partials(&merged).is_empty() && partials(&merged.join("ply")).is_empty());
    assert_eq!(
        std::fs::read_dir(merged.join("ply")).unwrap().count(),
        ply.len()
    );

    // Resumed with another normal radius, or against relabelled truth: another sweep.
    let mut wider = base.clone();
    wider.prepare.normals = tiltscan_learner::normals::NormalParams::new(0.3).unwrap();
    let shard = Some(Shard { index: 1, count: 2 });
    let e = sweep::sweep("corpus", &prepared, &wider, &grid, shard, &one, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(
            "this folder holds another sweep (its normals.radius is 0.15, this sweep's 0.3)"
        ),
        "{e}"
    );
    let mut relabelled = prepared.clone();
    let first = relabelled.scored()[0];
    relabelled.segments[first].truth = Some("chair".into());
    let e = sweep::sweep("corpus", &relabelled, &base, &grid, shard, &one, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("its rows were scored against other truth"),
        "{e}"
    );
}

/// A row in the results file that is not a run of the grid is refused before the sweep writes
/// its default run, not after computing it: the folder is left as it was.
#[test]
fn a_bad_row_is_refused_before_the_default_run_is_computed() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = captured_corpus(tmp.path());
    let grid = tmp.path().join("grid.toml");
    std::fs::write(
        &grid,
        "types = [2]\nsupports = [0.2]\nrasters = [3]\nlevels = [5]\nalphas = [0.025]\n\
         betas = [0.05]\nlinkages = false\n",
    )
    .unwrap();
    let out = tmp.path().join("out");
    let results = out.join(sweep::SWEEP_DIR).join(sweep::RESULTS_FILE);
    std::fs::create_dir_all(results.parent().unwrap()).unwrap();
    std::fs::write(&results, "{\"not\": \"a row\"}\n").unwrap();
    let o = crate::learn::learn(&[
        "sweep".as_ref(),
        corpus.as_os_str(),
        "--grid".as_ref(),
        grid.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains(&format!("{}: line 1: ", results.display())),
        "{err}"
    );
    assert!(
        !out.join(sweep::RUN_FILE).exists(),
        "the default run was written"
    );
    assert_eq!(
        std::fs::read_to_string(&results).unwrap(),
        "{\"not\": \"a row\"}\n"
    );
}

/// The names in `dir` (files and folders), sorted; none when it is not there.
fn names(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

/// `tiltscan-learn sweep --shard I/N` writes the default run once per sweep: shard 1 writes it,
/// shards 2..N leave no run.json, model or labelled PLY files (a report of their folder is of
/// their sweep results alone, and says so), and `sweep merge` copies shard 1's, so the merged folder has the results
/// and the run of the unsharded sweep. A merge with no run in any shard folder is refused
/// before writing, naming the command that writes it; shard 1 run again writes it (its runs
/// are done) and the merge goes through.
#[test]
fn only_shard_1_writes_the_default_run_and_the_merge_equals_the_unsharded_sweep() {
    let _cores = crate::real_time_blocking();
    let tmp = tempfile::tempdir().unwrap();
    let corpus = captured_corpus(tmp.path());
    let grid = tmp.path().join("grid.toml");
    // Three feature settings: one per shard of three.
    std::fs::write(
        &grid,
        "types = [2]\nsupports = [0.2]\nrasters = [3]\nlevels = [5, 9, 13]\n\
         alphas = [0.025]\nbetas = [0.05]\nlinkages = false\n",
    )
    .unwrap();
    let config = fast_config(tmp.path());
    let sweep = |out: &Path, shard: Option<&str>| {
        let mut args = sweep_args(&corpus, &grid, &config, out);
        if let Some(shard) = shard {
            args.push("--shard".as_ref());
            args.push(shard.as_ref());
        }
        let o = crate::learn::learn(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stderr).unwrap()
    };
    let whole = tmp.path().join("whole");
    sweep(&whole, None);
    assert!(whole.join(sweep::RUN_FILE).is_file() && whole.join("ply").is_dir());

    let shards: Vec<PathBuf> = (1..=3)
        .map(|i| tmp.path().join(format!("shard-{i}")))
        .collect();
    for (i, dir) in shards.iter().enumerate() {
        let said = sweep(dir, Some(&format!("{}/3", i + 1)));
        assert_eq!(
            said.contains("default run: left to shard 1/3"),
            i > 0,
            "shard {}: {said}",
            i + 1
        );
    }
    assert!(shards[0].join(sweep::RUN_FILE).is_file());
    assert!(shards[0].join("model.tslda").is_file() && shards[0].join("ply").is_dir());
    for dir in &shards[1..] {
        // The sweep's folder and the run lock's (empty) file: no run, model or PLY files.
        assert_eq!(names(dir), ["run.lock", "sweep"], "{}", dir.display());
        // The report of the folder is of its sweep alone, and says so.
        let out = dir.with_extension("report");
        let o = crate::learn::learn(&[
            "report".as_ref(),
            dir.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        let said = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            said.contains("no run.json: of a sharded sweep only shard 1/N writes the default run")
                && said.contains("report of the shard's sweep results alone"),
            "{said}"
        );
        assert!(out.join("accuracy_histograms.png").is_file());
        assert!(!out.join("similarity.png").exists());
    }

    let merged = tmp.path().join("merged");
    let merge = || {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "sweep".as_ref(),
            "merge".as_ref(),
            "--out".as_ref(),
            merged.as_os_str(),
        ];
        // The shards in another order than 1, 2, 3.
        args.extend(shards.iter().rev().map(|d| d.as_os_str()));
        crate::learn::learn(&args)
    };

    // Shard 1's run gone (removed to save space, say): the merge is refused, and writes
    // nothing.
    let run_json = shards[0].join(sweep::RUN_FILE);
    let kept = std::fs::read(&run_json).unwrap();
    std::fs::remove_file(&run_json).unwrap();
    let o = merge();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "merge: no default run (run.json) for the merged sweep's report: shard 1/3 ({}) has \
             none",
            shards[0].display()
        )) && err.contains(&format!(
            "--out {} --shard 1/3, with the same --grid and --config",
            shards[0].display()
        )),
        "{err}"
    );
    assert!(!merged.exists(), "a refused merge wrote");
    // Shard 1 run again: nothing left to run, and the default run written again, as before.
    let said = sweep(&shards[0], Some("1/3"));
    assert!(said.contains("0 runs added (1 were there)"), "{said}");
    assert_eq!(std::fs::read(&run_json).unwrap(), kept);

    let o = merge();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.contains(&format!(
            "default run: copied from {} into {}",
            shards[0].display(),
            merged.display()
        )),
        "{out}"
    );
    assert_eq!(rows(&merged), rows(&whole));
    for file in [
        sweep::RUN_FILE,
        "model.tslda",
        "segments.csv",
        "vocabulary.txt",
    ] {
        assert_eq!(
            std::fs::read(merged.join(file)).unwrap(),
            std::fs::read(whole.join(file)).unwrap(),
            "{file}"
        );
    }
    assert_eq!(names(&merged.join("ply")), names(&whole.join("ply")));
    assert!(merged.join("report").join("report.html").is_file());
}
