//! What `tiltscan-learn run`, `sweep` and `classify` tell a user about their inputs and output
//! folders: damaged scene files are warned about and recorded; an output folder holding a
//! sweep or run of another corpus is refused.
//!
//! These run the learner, so they hold [`crate::REAL_TIME`] like the tests in `learn.rs`.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use tiltscan_protocol::scene::{SceneOutcome, SceneWriter, Tail, read_scene};
use tiltscan_sim::capture::SimCaptureOptions;

use crate::learn::{capture_in_virtual_time, captured, corpus_one, learn, sub_corpus, trained};

/// Scenes 1 to `n` of corpus one captured again into `corpus` with another scanner-noise seed
/// than [`captured`]'s: the same room, another corpus.
fn recapture(n: usize, corpus: &Path) {
    let worlds: Vec<PathBuf> = (1..=n).map(corpus_one).collect();
    let options = SimCaptureOptions {
        seed: 107,
        ..SimCaptureOptions::default()
    };
    capture_in_virtual_time(&worlds, corpus, &options);
}

/// A grid of one feature setting and one prior pair, without the linkages.
const TINY_GRID: &str = "types = [2]\nsupports = [0.2]\nrasters = [3]\nlevels = [9]\n\
                         alphas = [0.05]\nbetas = [0.05]\nlinkages = false\n";
/// Short Gibbs chains for sweeps.
const FAST_LDA: &str = "[lda]\niterations = 60\nburn_in = 30\n";

/// Writes `text` to `dir/name` and returns the path.
fn file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// The `tiltscan-learn` command line of `args`.
fn cli(args: &[&dyn AsRef<OsStr>]) -> std::process::Output {
    let args: Vec<&OsStr> = args.iter().map(|a| a.as_ref()).collect();
    learn(&args)
}

/// `tiltscan-learn sweep CORPUS --classes 2 --grid GRID --config CONFIG --out OUT`.
fn sweep_into(corpus: &Path, grid: &Path, config: &Path, out: &Path) -> std::process::Output {
    cli(&[
        &"sweep",
        &corpus,
        &"--classes",
        &"2",
        &"--grid",
        &grid,
        &"--config",
        &config,
        &"--out",
        &out,
    ])
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// A damaged scene as the outputs record it: (scene, byte offset, scans used).
type Damage = (String, u64, usize);

/// The `damaged_scenes` of a JSON output.
fn recorded(v: &serde_json::Value) -> Vec<Damage> {
    v["damaged_scenes"]
        .as_array()
        .unwrap_or_else(|| panic!("no damaged_scenes in {v}"))
        .iter()
        .map(|d| {
            (
                d["scene"].as_str().unwrap().to_owned(),
                d["offset"].as_u64().unwrap(),
                d["scans"].as_u64().unwrap() as usize,
            )
        })
        .collect()
}

/// Each damaged file is warned about exactly once, with its offset and the scans used, each
/// file without an intact header once as passed over, and nothing else is.
fn assert_warned(stderr: &str, damaged: &[(PathBuf, u64, usize)], passed_over: &[&Path]) {
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect();
    assert_eq!(
        warnings.len(),
        damaged.len() + passed_over.len(),
        "{stderr}"
    );
    for path in passed_over {
        let about: Vec<&&str> = warnings
            .iter()
            .filter(|w| w.contains(&path.display().to_string()))
            .collect();
        assert_eq!(about.len(), 1, "{path:?} in {stderr}");
        assert!(
            about[0].contains("passed over: damaged at byte 0: the file is empty"),
            "{}",
            about[0]
        );
    }
    for (path, offset, scans) in damaged {
        let about: Vec<&&str> = warnings
            .iter()
            .filter(|w| w.contains(&path.display().to_string()))
            .collect();
        assert_eq!(about.len(), 1, "{path:?} in {stderr}");
        assert!(
            about[0].contains(&format!("byte {offset}"))
                && about[0].contains(&format!("{scans} intact scans")),
            "{}",
            about[0]
        );
    }
}

/// A cut-off scene file and one with a corrupt record mid-file are used up to the damage,
/// warned about once each (file, byte offset, scans used) and recorded in run.json, in the
/// sweep's sweep.json and in classify's output; a scene closed as interrupted is not damage.
/// The empty `.partial` a crash as a scene starts leaves is passed over by `run` and `sweep`,
/// warned about once and recorded with no scans used.
#[test]
fn learn_cli_damaged_scenes_are_warned_once_and_recorded() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    let model = trained().run.join("model.tslda");
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("damaged");
    let files = sub_corpus(&captured.corpus, &corpus, &captured.scenes[..4]);

    // Cut off inside a record, as a full disk or a copy interrupted would leave it.
    let bytes = std::fs::read(&files[0]).unwrap();
    std::fs::write(&files[0], &bytes[..bytes.len() * 3 / 5]).unwrap();
    // One flipped byte mid-file: that record's checksum fails.
    let mut bytes = std::fs::read(&files[1]).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&files[1], &bytes).unwrap();
    // Closed as interrupted after half its scans: a normal file.
    let scene = read_scene(std::fs::read(&files[2]).unwrap().as_slice()).unwrap();
    let mut w = SceneWriter::new(Vec::new(), &scene.header).unwrap();
    for s in &scene.scans[..scene.scans.len() / 2] {
        w.write_scan(s).unwrap();
    }
    let interrupted = SceneOutcome::Interrupted {
        reason: "test: the hinge stopped".into(),
    };
    std::fs::write(&files[2], w.finish(1, interrupted).unwrap()).unwrap();

    let damaged: Vec<(PathBuf, u64, usize)> = files[..2]
        .iter()
        .map(|f| {
            let scene = read_scene(std::fs::read(f).unwrap().as_slice()).unwrap();
            let Tail::Truncated { offset, .. } = scene.tail else {
                panic!("{f:?} is not damaged");
            };
            (f.clone(), offset, scene.scans.len())
        })
        .collect();
    let by_name: Vec<Damage> = damaged
        .iter()
        .map(|(f, offset, scans)| {
            let name = f.file_name().unwrap().to_string_lossy().into_owned();
            (name, *offset, *scans)
        })
        .collect();
    // What a full disk or a crash as the next scene started leaves: no header, no scans.
    let empty = corpus.join("scenes/000999.scan.partial");
    std::fs::write(&empty, b"").unwrap();
    let in_corpus: Vec<Damage> = by_name
        .iter()
        .cloned()
        .chain([("000999.scan.partial".to_owned(), 0, 0)])
        .collect();

    let run_out = dir.path().join("run");
    let o = cli(&[&"run", &corpus, &"--classes", &"2", &"--out", &run_out]);
    assert!(o.status.success());
    assert_warned(&stderr(&o), &damaged, &[&empty]);
    assert_eq!(recorded(&json(&run_out.join("run.json"))), in_corpus);

    let grid = file(dir.path(), "grid.toml", TINY_GRID);
    let fast = file(dir.path(), "fast.toml", FAST_LDA);
    let sweep_out = dir.path().join("sweep");
    let o = sweep_into(&corpus, &grid, &fast, &sweep_out);
    assert!(o.status.success());
    // Once each, although the sweep also writes its default run.
    assert_warned(&stderr(&o), &damaged, &[&empty]);
    assert_eq!(
        recorded(&json(&sweep_out.join("sweep/sweep.json"))),
        in_corpus
    );
    assert_eq!(recorded(&json(&sweep_out.join("run.json"))), in_corpus);

    let mut args: Vec<&dyn AsRef<OsStr>> = vec![&"classify", &"--json", &"--model", &model];
    args.extend(files.iter().map(|f| f as &dyn AsRef<OsStr>));
    let o = cli(&args);
    assert!(o.status.success());
    assert_warned(&stderr(&o), &damaged, &[]);
    let output: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let by_path: Vec<Damage> = damaged
        .iter()
        .map(|(f, offset, scans)| (f.display().to_string(), *offset, *scans))
        .collect();
    assert_eq!(recorded(&output), by_path);
}

/// The number N of "prepared S scenes into N segments" in a sweep's stderr.
fn prepared_segments(stderr: &str) -> usize {
    let line = stderr
        .lines()
        .find(|l| l.starts_with("prepared "))
        .unwrap_or_else(|| panic!("{stderr}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    words[4].parse().unwrap()
}

/// `sweep` into a folder that holds a sweep or a run of another corpus — here the same room
/// captured again, with as many segments — is refused before anything is written, and so is
/// `run` into a folder holding a sweep of another corpus; the same corpus resumes.
#[test]
fn learn_cli_sweep_refuses_a_folder_of_another_corpus() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    sub_corpus(&captured.corpus, &a, &captured.scenes[..3]);
    let b = dir.path().join("b");
    recapture(3, &b);
    let grid = file(dir.path(), "grid.toml", TINY_GRID);
    let fast = file(dir.path(), "fast.toml", FAST_LDA);
    let sweep = |corpus: &Path, out: &Path| sweep_into(corpus, &grid, &fast, out);
    let refused = |o: &std::process::Output, file: &str, what: &str| {
        assert_eq!(o.status.code(), Some(1));
        let e = stderr(o);
        assert!(e.contains(file) && e.contains(what), "{e}");
    };

    let swept = dir.path().join("swept");
    let o = sweep(&a, &swept);
    assert!(o.status.success());
    let a_segments = prepared_segments(&stderr(&o));
    let files = |out: &Path| {
        ["run.json", "sweep/sweep.json", "sweep/results.jsonl"]
            .map(|f| std::fs::read(out.join(f)).unwrap_or_default())
    };
    let before = files(&swept);

    // The old check compared the segment count only: this corpus has as many.
    let o = sweep(&b, &swept);
    assert_eq!(prepared_segments(&stderr(&o)), a_segments);
    refused(&o, "sweep.json", "holds another sweep (of the corpus");
    assert!(
        stderr(&o).contains(&a.display().to_string()),
        "{}",
        stderr(&o)
    );
    assert_eq!(files(&swept), before, "the refused sweep wrote");
    // `run` of the other corpus into the sweep's folder.
    let o = cli(&[&"run", &b, &"--classes", &"2", &"--out", &swept]);
    refused(&o, "sweep.json", "holds another sweep (of the corpus");
    assert_eq!(files(&swept), before, "the refused run wrote");
    // `run` of the same corpus with other segments: written there, it would stop the sweep
    // from resuming (a sweep checks the run beside it by its segments).
    let fewer = file(dir.path(), "fewer.toml", "[segment]\nmin_points = 400\n");
    let o = cli(&[
        &"run",
        &a,
        &"--classes",
        &"2",
        &"--config",
        &fewer,
        &"--out",
        &swept,
    ]);
    refused(&o, "sweep.json", "holds a sweep of other segments (it has");
    assert_eq!(files(&swept), before, "the refused run wrote");
    let o = sweep(&a, &swept);
    assert!(o.status.success(), "{}", stderr(&o));

    // A folder with a `run` of corpus a, swept with corpus b.
    let ran = dir.path().join("ran");
    let o = cli(&[&"run", &a, &"--classes", &"2", &"--out", &ran]);
    assert!(o.status.success());
    let run_json = std::fs::read(ran.join("run.json")).unwrap();
    let o = sweep(&b, &ran);
    refused(&o, "run.json", "holds a run of another corpus");
    assert!(!ran.join("sweep").exists());
    assert_eq!(std::fs::read(ran.join("run.json")).unwrap(), run_json);
    // The same corpus: the sweep goes beside the run.
    let o = sweep(&a, &ran);
    assert!(o.status.success());
    assert!(ran.join("sweep/results.jsonl").is_file());
}

/// The names of the files in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `run` again into a folder of an earlier run replaces it: the labelled PLY files and report
/// scene files of scenes it no longer has, and the topic classes of a corpus with truth, are
/// gone; files a run does not write stay.
#[test]
fn learn_cli_run_again_replaces_the_earlier_runs_files_only() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    sub_corpus(&captured.corpus, &a, &captured.scenes[..3]);
    // Two other scenes, without truth.
    let b = dir.path().join("b");
    sub_corpus(&captured.corpus, &b, &captured.scenes[3..5]);
    std::fs::remove_dir_all(b.join("truth")).unwrap();

    let out = dir.path().join("out");
    let o = cli(&[&"run", &a, &"--classes", &"2", &"--out", &out]);
    assert!(o.status.success());
    assert!(out.join("topic_classes.tsv").is_file());
    assert!(out.join("report/scene_000000.png").is_file());
    // The user's own files, beside the run's.
    let mine = [
        out.join("notes.txt"),
        out.join("ply/mine.ply"),
        out.join("report/mine.png"),
    ];
    for f in &mine {
        std::fs::write(f, "mine").unwrap();
    }
    // An edited run.json naming scenes outside ply/: nothing there is removed.
    let outside = [out.join("victim.ply"), dir.path().join("absolute.ply")];
    for f in &outside {
        std::fs::write(f, "mine").unwrap();
    }
    let run_json = out.join("run.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&run_json).unwrap()).unwrap();
    for name in [
        "../victim.scan".to_owned(),
        dir.path().join("absolute.scan").display().to_string(),
    ] {
        let mut extra = v["scenes"][0].clone();
        extra["scene"] = name.into();
        v["scenes"].as_array_mut().unwrap().push(extra);
    }
    std::fs::write(&run_json, serde_json::to_string(&v).unwrap()).unwrap();

    let o = cli(&[&"run", &b, &"--classes", &"2", &"--out", &out]);
    assert!(o.status.success());
    assert_eq!(
        names(&out.join("ply")),
        ["000003.ply", "000004.ply", "mine.ply"]
    );
    let report = names(&out.join("report"));
    let scene_files: Vec<&String> = report.iter().filter(|n| n.starts_with("scene_")).collect();
    for n in &scene_files {
        assert!(
            n.starts_with("scene_000003.") || n.starts_with("scene_000004."),
            "stale {n} in {report:?}"
        );
    }
    assert_eq!(scene_files.len(), 6, "{report:?}");
    // Without truth there are no topic classes: the old ones would name the new topics.
    assert!(!out.join("topic_classes.tsv").exists());
    for f in mine.iter().chain(&outside) {
        assert_eq!(std::fs::read_to_string(f).unwrap(), "mine", "{f:?}");
    }
}

/// `[features] max_document_frequency` above 1 (which read as "keep every word") is refused
/// by every command that takes a `--config`, and in a sweep grid's `max_document_frequencies`;
/// `[background] room_axes` is refused outside what its message says it accepts, and 0 (which
/// it accepts) is not refused.
#[test]
fn learn_cli_config_values_out_of_range_are_refused_by_every_command() {
    let _cores = crate::real_time_blocking();
    let model = trained().run.join("model.tslda");
    let scan = &trained().unseen[0];
    let dir = tempfile::tempdir().unwrap();
    // Settings are checked before the corpus is read: none is needed.
    let corpus = dir.path().join("no-corpus");
    let out = dir.path().join("out");
    let with_config = |config: &Path| {
        [
            cli(&[
                &"run",
                &corpus,
                &"--classes",
                &"2",
                &"--config",
                &config,
                &"--out",
                &out,
            ]),
            cli(&[&"sweep", &corpus, &"--config", &config, &"--out", &out]),
            cli(&[&"classify", &"--model", &model, &"--config", &config, &scan]),
        ]
    };
    for (text, message) in [
        (
            "[features]\nmax_document_frequency = 1.5\n",
            "[features]: max_document_frequency 1.5: must be in (0, 1]",
        ),
        (
            "[background]\nroom_axes = 50\n",
            "[background]: room_axes 50: must be 0 (remove planes of any orientation) or an \
             angle in degrees above 0 and below 45",
        ),
        (
            "[background]\nroom_axes = -5\n",
            "[background]: room_axes -5: must be 0",
        ),
    ] {
        let config = file(dir.path(), "config.toml", text);
        for o in with_config(&config) {
            assert_eq!(o.status.code(), Some(1), "{text}");
            assert!(stderr(&o).contains(message), "{text}: {}", stderr(&o));
        }
    }
    let grid = file(
        dir.path(),
        "grid.toml",
        "max_document_frequencies = [1.5]\n",
    );
    let o = cli(&[&"sweep", &corpus, &"--grid", &grid, &"--out", &out]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("max_document_frequencies: 1.5 is not in (0, 1]"),
        "{e}"
    );

    // 0 turns the room axes off: accepted, so run and sweep go on to the missing corpus.
    let config = file(dir.path(), "config.toml", "[background]\nroom_axes = 0\n");
    let [run, sweep, _] = with_config(&config);
    for o in [run, sweep] {
        let e = stderr(&o);
        assert!(!e.contains("room_axes") && e.contains("no-corpus"), "{e}");
    }
}

/// `--classes K` above the number of segments is refused by `run` and `sweep` before any
/// training, naming K and the segment count (without a warning about the topics first), and
/// nothing is written; `--classes 1` is refused before the corpus is read.
#[test]
fn learn_cli_more_classes_than_segments_are_refused() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("c");
    sub_corpus(&captured.corpus, &corpus, &captured.scenes[..3]);
    let grid = file(dir.path(), "grid.toml", TINY_GRID);
    let out = dir.path().join("out");
    let o = cli(&[
        &"sweep",
        &corpus,
        &"--classes",
        &"40",
        &"--grid",
        &grid,
        &"--out",
        &out,
    ]);
    assert_eq!(o.status.code(), Some(1));
    let segments = prepared_segments(&stderr(&o));
    assert!(segments < 40);
    let message = format!("--classes 40: the corpus has only {segments} segments");
    assert!(stderr(&o).contains(&message), "{}", stderr(&o));
    assert!(!out.exists(), "the refused sweep wrote into {out:?}");
    let o = cli(&[&"run", &corpus, &"--classes", &"40", &"--out", &out]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains(&message), "{}", stderr(&o));
    // Only the refusal: not first a warning about 40 topics for fewer segments.
    assert!(!stderr(&o).contains("warning:"), "{}", stderr(&o));
    assert!(!out.exists(), "the refused run wrote into {out:?}");
    // One class is refused too, before the corpus is read.
    for (k, corpus) in [("1", &corpus), ("1", &dir.path().join("no-corpus"))] {
        let o = cli(&[&"run", corpus, &"--classes", &k, &"--out", &out]);
        assert_eq!(o.status.code(), Some(1));
        assert_eq!(
            stderr(&o).trim_end(),
            "tiltscan-learn: --classes 1: give at least 2 (with one class every segment gets \
             it, and there is nothing to tell apart)"
        );
        assert!(!out.exists(), "the refused run wrote into {out:?}");
    }
    // As many classes as segments is fine.
    let k = segments.to_string();
    let o = cli(&[&"run", &corpus, &"--classes", &k, &"--out", &out]);
    assert!(o.status.success());
}

/// `[lda] iterations = 100` alone is a valid config: the default burn-in follows it (60, the
/// thesis's 300 of 500 in proportion) instead of staying at 300 and failing.
#[test]
fn learn_cli_iterations_alone_take_a_burn_in_that_fits() {
    let _cores = crate::real_time_blocking();
    let captured = captured();
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("c");
    sub_corpus(&captured.corpus, &corpus, &captured.scenes[..3]);
    let grid = file(dir.path(), "grid.toml", TINY_GRID);
    let config = file(dir.path(), "config.toml", "[lda]\niterations = 100\n");
    let out = dir.path().join("out");
    let o = sweep_into(&corpus, &grid, &config, &out);
    assert!(o.status.success());
    let spec = json(&out.join("sweep/sweep.json"));
    assert_eq!(
        (&spec["iterations"], &spec["burn_in"]),
        (&100.into(), &60.into())
    );
}

/// A folder where a scene file is wanted, or a corpus's `scenes/` folder where the corpus is,
/// is named once with what to give instead: `classify DIR` said only "Is a directory", `run`
/// and `sweep` of `scenes/` named `scenes/scenes`, and `sweep` of a folder that is not a corpus
/// said its name twice (`prepare X: X: not a corpus folder`).
#[test]
fn learn_cli_a_folder_for_a_file_or_a_scenes_folder_for_a_corpus_says_what_to_give() {
    let _cores = crate::real_time_blocking();
    let trained = trained();
    let model = trained.run.join("model.tslda");
    let scenes = trained.train.join("scenes");
    let out = trained.dir.path().join("not-written");
    let o = cli(&[&"classify", &"--model", &model, &scenes]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        stderr(&o).trim_end(),
        format!(
            "tiltscan-learn: classify: {}: a folder, not a file: give the files in it (e.g. \
             {}/*.scan)",
            scenes.display(),
            scenes.display()
        )
    );
    let wanted = format!(
        "tiltscan-learn: {}: not a corpus folder (no scenes/ folder in it); it is a corpus's \
         scenes/ folder: give the corpus folder, {}",
        scenes.display(),
        trained.train.display()
    );
    let run = cli(&[&"run", &scenes, &"--classes", &"2", &"--out", &out]);
    let sweep = cli(&[&"sweep", &scenes, &"--out", &out]);
    let features = cli(&[
        &"features",
        &scenes,
        &"--type",
        &"2",
        &"--support",
        &"0.2",
        &"--raster",
        &"3",
        &"--levels",
        &"13",
        &"--out",
        &out,
    ]);
    for o in [run, sweep, features] {
        assert_eq!(o.status.code(), Some(1));
        assert_eq!(stderr(&o).trim_end(), wanted);
    }
    // A folder of scans that is not a corpus's scenes/ folder is told where a corpus keeps them.
    let loose = trained.dir.path().join("loose");
    std::fs::create_dir_all(&loose).unwrap();
    std::fs::copy(&trained.unseen[0], loose.join("000000.scan")).unwrap();
    let o = cli(&[&"sweep", &loose, &"--out", &out]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        stderr(&o).trim_end(),
        format!(
            "tiltscan-learn: {}: not a corpus folder (no scenes/ folder in it); it holds scene \
             files, which a corpus folder holds in its scenes/ folder",
            loose.display()
        )
    );
    assert!(!out.exists());
}
