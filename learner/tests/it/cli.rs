//! The command line as a user meets it: how `tiltscan-learn` words its errors.

use crate::learn;

/// A bad `--grid` or `--config` file is printed as the toml crate writes it, on several lines
/// (the quoted line with a caret under the mistake), after the file's name; the corpus is not
/// read first.
#[test]
fn toml_errors_keep_their_lines_after_the_file_name() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = tmp.path().join("grid.toml");
    std::fs::write(&grid, "types = [2]\nsuport = [0.2]\n").unwrap();
    let config = tmp.path().join("run.toml");
    std::fs::write(&config, "[lda]\niterations = \"x\"\n").unwrap();
    let corpus = tmp.path().join("no-corpus");
    let out = tmp.path().join("out");
    for (args, file, quoted) in [
        (
            vec![
                "sweep".as_ref(),
                corpus.as_os_str(),
                "--grid".as_ref(),
                grid.as_os_str(),
            ],
            &grid,
            "suport = [0.2]",
        ),
        (
            vec![
                "run".as_ref(),
                corpus.as_os_str(),
                "--classes".as_ref(),
                "2".as_ref(),
                "--config".as_ref(),
                config.as_os_str(),
            ],
            &config,
            "iterations = \"x\"",
        ),
    ] {
        let mut args = args;
        args.extend(["--out".as_ref(), out.as_os_str()]);
        let o = learn(&args);
        assert!(!o.status.success());
        let err = String::from_utf8(o.stderr).unwrap();
        let lines: Vec<&str> = err.lines().collect();
        assert!(
            lines[0].starts_with(&format!("tiltscan-learn: {}: ", file.display()))
                && lines[0].contains("line 2"),
            "{err}"
        );
        let q = lines.iter().position(|l| l.ends_with(quoted));
        assert!(
            q.is_some_and(|q| lines.get(q + 1).is_some_and(|l| l.contains('^'))),
            "{err}"
        );
    }
}

/// A one-shard sweep folder `dir` with a run and its results file of `rows` (JSON lines).
fn shard_folder(dir: &std::path::Path, rows: &[String]) {
    use tiltscan_learner::sweep::{self, Grid, Shard, SweepSpec};
    let spec = SweepSpec {
        corpus: "c".into(),
        corpus_fingerprint: None,
        grid: Grid {
            types: vec![2],
            supports: vec![0.2],
            rasters: vec![3],
            levels: vec![5],
            alphas: vec![0.1, 0.2],
            betas: vec![0.05],
            linkages: false,
            max_document_frequencies: Vec::new(),
            seeds: Vec::new(),
        },
        classes: 3,
        iterations: 10,
        burn_in: 5,
        seed: 1,
        chains: 1,
        max_document_frequency: None,
        segments: 3,
        shard: Some(Shard { index: 1, count: 1 }),
        damaged_scenes: Vec::new(),
        fixed: Default::default(),
        truth_fingerprint: None,
    };
    let sweep_dir = dir.join(sweep::SWEEP_DIR);
    std::fs::create_dir_all(&sweep_dir).unwrap();
    let run = crate::report::synthetic_run(1, 3, true);
    std::fs::write(dir.join("run.json"), serde_json::to_string(&run).unwrap()).unwrap();
    std::fs::write(
        sweep_dir.join(sweep::SPEC_FILE),
        serde_json::to_string(&spec).unwrap(),
    )
    .unwrap();
    std::fs::write(sweep_dir.join(sweep::RESULTS_FILE), rows.join("\n") + "\n").unwrap();
}

/// The JSON line of the LDA row of `alpha` in [`shard_folder`]'s grid.
fn lda_row(alpha: f64, accuracy: f64, seconds: f64) -> String {
    format!(
        "{{\"kind\":2,\"support\":0.2,\"raster\":3,\"levels\":5,\"method\":\"lda\",\
         \"alpha\":{alpha},\"beta\":0.05,\"accuracy\":{accuracy},\"intra\":null,\"inter\":null,\
         \"ratio\":null,\"seconds\":{seconds}}}"
    )
}

/// `run`, `sweep` and `sweep merge` of `corpus` (and `shard`) into one `out`.
struct Commands<'a> {
    corpus: &'a std::path::Path,
    out: &'a std::path::Path,
    shard: &'a std::path::Path,
}

impl Commands<'_> {
    fn run(&self) -> std::process::Output {
        learn(&[
            "run".as_ref(),
            self.corpus.as_os_str(),
            "--classes".as_ref(),
            "2".as_ref(),
            "--out".as_ref(),
            self.out.as_os_str(),
        ])
    }

    fn sweep(&self) -> std::process::Output {
        learn(&[
            "sweep".as_ref(),
            self.corpus.as_os_str(),
            "--out".as_ref(),
            self.out.as_os_str(),
        ])
    }

    fn merge(&self) -> std::process::Output {
        learn(&[
            "sweep".as_ref(),
            "merge".as_ref(),
            "--out".as_ref(),
            self.out.as_os_str(),
            self.shard.as_os_str(),
        ])
    }
}

/// While a run holds a folder (another `run` computing into it, or a sweep writing its default
/// run), a `run`, a `sweep` or a `sweep merge` into it is refused at once (before the corpus is
/// read), naming the folder and the holder's pid, and a refused merge creates nothing; once it
/// is released, they run.
#[test]
fn a_second_run_into_a_folder_being_written_is_refused() {
    use tiltscan_learner::run::{RUN_LOCK_FILE, RunLock};
    use tiltscan_learner::sweep::SWEEP_DIR;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let shard = tmp.path().join("shard");
    shard_folder(&shard, &[lda_row(0.1, 0.75, 2.0), lda_row(0.2, 0.5, 2.0)]);
    let corpus = tmp.path().join("no-corpus");
    let into = Commands {
        corpus: &corpus,
        out: &out,
        shard: &shard,
    };
    let busy = format!(
        "tiltscan-learn: {}: another run, sweep or sweep merge (pid {}) is writing a run into this \
         folder; let it finish or stop it, or use another --out",
        out.display(),
        std::process::id()
    );

    let held = RunLock::acquire(&out).unwrap();
    assert_eq!(
        std::fs::read_to_string(out.join(RUN_LOCK_FILE)).unwrap(),
        format!("{}\n", std::process::id())
    );
    for o in [into.run(), into.sweep(), into.merge()] {
        assert!(!o.status.success());
        let err = String::from_utf8(o.stderr).unwrap();
        assert!(err.starts_with(&busy), "{err}");
    }
    let left: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        [RUN_LOCK_FILE],
        "a refused command wrote into the folder"
    );
    drop(held);

    // Released: run and sweep get as far as the (missing) corpus, and the merge runs (a lock
    // file the shard's own run left does not stand in its way), releasing the lock at the end.
    for o in [
        crate::once_released("another run", || into.run()),
        into.sweep(),
    ] {
        let err = String::from_utf8(o.stderr).unwrap();
        assert!(
            !o.status.success() && !err.contains("another run") && err.contains("no-corpus"),
            "{err}"
        );
    }
    std::fs::write(shard.join(RUN_LOCK_FILE), "4194999\n").unwrap();
    // A command refused for another reason leaves no lock file in a folder that had none.
    let plain = tmp.path().join("plain");
    std::fs::create_dir(&plain).unwrap();
    let into_plain = Commands {
        corpus: &corpus,
        out: &plain,
        shard: &shard,
    };
    for o in [into_plain.run(), into_plain.sweep()] {
        let err = String::from_utf8(o.stderr).unwrap();
        assert!(!o.status.success() && err.contains("no-corpus"), "{err}");
    }
    assert_eq!(
        std::fs::read_dir(&plain).unwrap().count(),
        0,
        "wrote into it"
    );
    let o = into.merge();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join(SWEEP_DIR).join("results.jsonl").is_file());
    assert_eq!(
        std::fs::read_to_string(out.join(RUN_LOCK_FILE)).unwrap(),
        ""
    );
}

/// While a sweep holds a folder, a second `sweep`, a `sweep merge` or a `run` into it is
/// refused at once (before the corpus is read), naming the folder and the holder's pid; once it
/// is released, they run.
#[test]
fn a_second_sweep_or_merge_into_a_folder_being_swept_is_refused() {
    use tiltscan_learner::sweep::{SWEEP_DIR, SweepLock};
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let shard = tmp.path().join("shard");
    shard_folder(
        &shard,
        &[
            lda_row(0.1, 0.75, 2.0),
            lda_row(0.2, 0.5, 2.0),
            lda_row(0.2, 0.5, 3.5),
        ],
    );
    let corpus = tmp.path().join("no-corpus");
    let into = Commands {
        corpus: &corpus,
        out: &out,
        shard: &shard,
    };
    let busy = format!(
        "tiltscan-learn: {}: another sweep or sweep merge (pid {}) is writing into this folder",
        out.join(SWEEP_DIR).display(),
        std::process::id()
    );

    let held = SweepLock::acquire(&out).unwrap();
    for o in [into.sweep(), into.merge(), into.run()] {
        assert!(!o.status.success());
        let err = String::from_utf8(o.stderr).unwrap();
        assert!(err.starts_with(&busy), "{err}");
    }
    assert!(!out.join("run.json").exists(), "a refused merge wrote");
    drop(held);

    // Released: the sweep gets as far as the (missing) corpus, and the merge runs, saying it
    // dropped the duplicate row.
    let o = crate::once_released("another sweep", || into.sweep());
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(
        !o.status.success() && !err.contains("another sweep"),
        "{err}"
    );
    assert!(err.contains("no-corpus"), "{err}");
    let o = into.run();
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(
        !o.status.success() && !err.contains("another sweep") && err.contains("no-corpus"),
        "{err}"
    );
    let o = into.merge();
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("merged 1 shard: 2 rows in ")
            && stdout.contains("(1 identical duplicate row dropped)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("1 second row for a run already there, with the same results"),
        "{stdout}"
    );
}

/// `sweep merge --out` follows `sweep`'s rule for its folder: a folder holding another sweep or
/// a run of other segments is refused and left as it was, and so is one of the shards being
/// merged; merging the same shards again into the same folder runs.
#[test]
fn sweep_merge_refuses_an_out_of_another_sweep_or_run_and_its_own_shards() {
    let tmp = tempfile::tempdir().unwrap();
    let shard = tmp.path().join("shard");
    shard_folder(&shard, &[lda_row(0.1, 0.75, 2.0), lda_row(0.2, 0.5, 2.0)]);
    let merge = |out: &std::path::Path| {
        learn(&[
            "sweep".as_ref(),
            "merge".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
            shard.as_os_str(),
        ])
    };
    let good = tmp.path().join("good");
    for again in [false, true] {
        let o = merge(&good);
        assert!(
            o.status.success(),
            "again {again}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }

    // Another sweep's folder: the same sweep but for its iterations.
    let victim = tmp.path().join("victim");
    std::fs::create_dir_all(victim.join("sweep")).unwrap();
    let mut spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(good.join("sweep/sweep.json")).unwrap())
            .unwrap();
    spec["iterations"] = 99.into();
    let victim_files = [
        ("sweep/sweep.json", spec.to_string()),
        ("sweep/results.jsonl", lda_row(0.4, 0.25, 1.0) + "\n"),
    ];
    // A run of other segments (another corpus) with nothing of a sweep.
    let other_run = tmp.path().join("other-run");
    std::fs::create_dir_all(&other_run).unwrap();
    let run = serde_json::to_string(&crate::report::synthetic_run(2, 9, true)).unwrap();
    let run_files = [("run.json", run)];
    // The shard's own files.
    let shard_files: Vec<(&str, String)> = ["sweep/sweep.json", "sweep/results.jsonl", "run.json"]
        .into_iter()
        .map(|f| (f, std::fs::read_to_string(shard.join(f)).unwrap()))
        .collect();
    for (out, files, expected) in [
        (
            &victim,
            &victim_files[..],
            "this folder holds another sweep",
        ),
        (
            &other_run,
            &run_files[..],
            "this folder holds a run of another corpus",
        ),
        (&shard, &shard_files[..], "is the shard folder"),
    ] {
        for (name, text) in files {
            std::fs::write(out.join(name), text).unwrap();
        }
        let o = merge(out);
        let err = String::from_utf8(o.stderr).unwrap();
        assert!(!o.status.success(), "{}: merged", out.display());
        assert!(err.contains(expected), "{err}");
        for (name, text) in files {
            assert_eq!(
                &std::fs::read_to_string(out.join(name)).unwrap(),
                text,
                "{}: {name} changed",
                out.display()
            );
        }
        assert!(!out.join("report").exists(), "{}: report", out.display());
    }
}

/// An `--out` that cannot be a folder is refused by `run`, `sweep` and `classify` before any
/// work: before the corpus (here missing) or the model (here missing) is even read. An `--out`
/// that does not exist yet passes the check and is not created by it.
#[test]
fn an_out_that_cannot_be_a_folder_is_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("nonexist");
    let file = tmp.path().join("afile");
    std::fs::write(&file, b"not a folder").unwrap();
    let under = file.join("sub");
    let model = tmp.path().join("no-model.tslda");
    for (out, wanted) in [
        (
            &file,
            format!("{}: is a file, not a folder", file.display()),
        ),
        (
            &under,
            format!(
                "{}: {} is a file, not a folder",
                under.display(),
                file.display()
            ),
        ),
    ] {
        for command in ["run", "sweep", "classify"] {
            let mut args: Vec<&std::ffi::OsStr> = vec![command.as_ref()];
            match command {
                "classify" => {
                    args.extend(["--model".as_ref(), model.as_os_str(), corpus.as_os_str()])
                }
                "run" => args.extend([corpus.as_os_str(), "--classes".as_ref(), "2".as_ref()]),
                _ => args.push(corpus.as_os_str()),
            }
            args.extend(["--out".as_ref(), out.as_os_str()]);
            let o = learn(&args);
            assert!(!o.status.success());
            let err = String::from_utf8(o.stderr).unwrap();
            assert!(err.trim_end().ends_with(&wanted), "{command}: {err}");
        }
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"not a folder");
    // Not there yet: the check passes (the missing corpus is what fails) and creates nothing.
    let fresh = tmp.path().join("fresh");
    let o = learn(&[
        "run".as_ref(),
        corpus.as_os_str(),
        "--classes".as_ref(),
        "2".as_ref(),
        "--out".as_ref(),
        fresh.as_os_str(),
    ]);
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(err.contains("no such file or folder"), "{err}");
    assert!(!fresh.exists());
    let left: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "only afile: {left:?}");
}

/// `run` and `sweep` on a corpus folder that is not there name the folder the user gave, as
/// `inspect` does, not its `scenes/`.
#[test]
fn a_missing_corpus_is_named_as_given() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("nonexist");
    let out = tmp.path().join("out");
    for command in ["run", "sweep", "inspect"] {
        let mut args: Vec<&std::ffi::OsStr> = vec![command.as_ref(), corpus.as_os_str()];
        if command != "inspect" {
            args.extend(["--out".as_ref(), out.as_os_str()]);
        }
        if command == "run" {
            args.extend([std::ffi::OsStr::new("--classes"), std::ffi::OsStr::new("2")]);
        }
        let o = learn(&args);
        assert!(!o.status.success());
        let err = String::from_utf8(o.stderr).unwrap();
        assert!(
            err.trim_end()
                .ends_with(&format!("{}: no such file or folder", corpus.display())),
            "{command}: {err}"
        );
        assert!(!err.contains("scenes"), "{command}: {err}");
    }
}

/// Output into a pipe closed early (`| head`) ends quietly with success, as for any Unix tool,
/// instead of a panic ("failed printing to stdout: Broken pipe", exit 101).
#[test]
fn a_closed_pipe_on_stdout_is_not_a_crash() {
    use std::process::{Command, Stdio};
    let tmp = tempfile::tempdir().unwrap();
    // 400 clusters and classes: the confusion table alone is over 600 kB, far more than a
    // pipe holds, so the command is still writing when the reading end goes away.
    let labels: String = (0..2000).map(|i| format!("{}\n", i % 400)).collect();
    let (pred, truth) = (tmp.path().join("pred.txt"), tmp.path().join("truth.txt"));
    std::fs::write(&pred, &labels).unwrap();
    std::fs::write(&truth, &labels).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_tiltscan-learn"))
        .arg("score")
        .arg("--pred")
        .arg(&pred)
        .arg("--truth")
        .arg(&truth)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read a little, then close the reading end (as `head -c 100` does).
    let mut stdout = child.stdout.take().unwrap();
    let mut first = [0u8; 100];
    std::io::Read::read_exact(&mut stdout, &mut first).unwrap();
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(stderr.is_empty(), "{stderr}");
}

/// The Slurm script gives task I the shard I/N of the N on its command line, whatever the
/// array of that submission (a failed task is run again alone, `--array=7`, where Slurm's own
/// task count is 1), and refuses an array id that is not a shard of 1..N before any work. The
/// learner is stood in for by a script that prints the arguments it is given.
#[cfg(unix)]
#[test]
fn the_slurm_script_runs_the_shard_of_its_task_id_out_of_the_n_it_is_given() {
    use std::os::unix::fs::PermissionsExt;
    use std::process::Command;
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/slurm/sweep.sbatch");
    let tmp = tempfile::tempdir().unwrap();
    let fake = tmp.path().join("fake-learn");
    std::fs::write(&fake, "#!/bin/sh\necho \"args: $*\"\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let sbatch = |id: &str, args: &[&str]| {
        let out = Command::new("bash")
            .arg(&script)
            .args(args)
            .env("SLURM_ARRAY_TASK_ID", id)
            // A task submitted again alone: Slurm's count of this array is 1.
            .env("SLURM_ARRAY_TASK_COUNT", "1")
            .env("SLURM_CPUS_PER_TASK", "4")
            .env("TILTSCAN_LEARN", &fake)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, stdout, _) = sbatch("7", &["/data/c", "/scratch/s", "20"]);
    assert_eq!(code, Some(0));
    assert!(
        stdout.ends_with("args: sweep /data/c --out /scratch/s/shard-7 --shard 7/20 --threads 4\n"),
        "{stdout}"
    );
    let (code, stdout, _) = sbatch("2", &["/data/c", "/scratch/s", "3", "g.toml"]);
    assert_eq!(code, Some(0));
    assert!(
        stdout.ends_with("--shard 2/3 --threads 4 --grid g.toml\n"),
        "{stdout}"
    );
    for id in ["0", "21", "x"] {
        let (code, stdout, stderr) = sbatch(id, &["/data/c", "/scratch/s", "20"]);
        assert_eq!(code, Some(2), "{id}: {stdout}{stderr}");
        assert_eq!(
            stderr,
            format!(
                "sweep.sbatch: array task {id} is not a shard of 1..20: use --array with ids 1 \
                 to 20\n"
            )
        );
        assert!(!stdout.contains("args:"), "{stdout}");
    }
    let (code, _, stderr) = sbatch("1", &["/data/c", "/scratch/s"]);
    assert_ne!(code, Some(0));
    assert!(
        stderr.contains("usage: sbatch --array=1-N sweep.sbatch CORPUS OUT N [GRID]"),
        "{stderr}"
    );
    let (code, _, stderr) = sbatch("1", &["/data/c", "/scratch/s", "g.toml"]);
    assert_eq!(code, Some(2));
    assert!(
        stderr.contains("N must be the number of shards"),
        "{stderr}"
    );
}

/// A shard that takes no feature setting of the grid (more shards than settings) ends at once
/// without failing, before the corpus is read, saying so and how many shards are useful, and
/// writes nothing.
#[test]
fn a_shard_with_no_feature_setting_ends_at_once_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = tmp.path().join("grid.toml");
    std::fs::write(
        &grid,
        "types = [2]\nsupports = [0.2]\nrasters = [3]\nlevels = [5, 13]\n",
    )
    .unwrap();
    let out = tmp.path().join("out");
    let sweep = |shard: &str| {
        learn(&[
            "sweep".as_ref(),
            tmp.path().join("no-corpus").as_os_str(),
            "--grid".as_ref(),
            grid.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--shard".as_ref(),
            shard.as_ref(),
        ])
    };
    let o = sweep("3/3");
    assert!(o.status.success());
    assert_eq!(
        String::from_utf8_lossy(&o.stderr),
        "--shard 3/3: the grid has 2 feature settings, so shard 3 of 3 has none: nothing to do \
         (sweep merge does not need it; at most 2 shards are useful)\n"
    );
    assert!(o.stdout.is_empty());
    assert!(!out.exists());
    // A shard that has one gets as far as the corpus.
    let o = sweep("2/3");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no-corpus"), "{err}");
}

/// Messages said once and plainly: `report` of a file, or into a file, names which and what it
/// wants (it was `cannot read afile/summary.json: Not a directory`); a file that is not a scene
/// file says "byte 0" once (it said "byte 0: ... at offset 0"); `run` on a folder that is not
/// a corpus names it once (`run on X: X: ...`), and so does `sweep` (`prepare X: X: ...`); `infer --tokens` without `--json` is refused
/// (it was ignored).
#[test]
fn messages_say_what_is_wrong_once() {
    let tmp = tempfile::tempdir().unwrap();
    let afile = tmp.path().join("afile.txt");
    std::fs::write(&afile, "").unwrap();
    let err = |o: std::process::Output| {
        assert!(!o.status.success());
        String::from_utf8(o.stderr).unwrap().trim_end().to_owned()
    };
    let run_dir = tmp.path().join("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    assert_eq!(
        err(learn(&[
            "report".as_ref(),
            run_dir.as_os_str(),
            "--out".as_ref(),
            afile.as_os_str()
        ])),
        format!(
            "tiltscan-learn: --out: {}: is a file, not a folder",
            afile.display()
        )
    );
    assert!(
        err(learn(&["report".as_ref(), afile.as_os_str()])).ends_with(&format!(
            "{}: is a file; give the run folder (run.json, as `run` writes it, and \
             sweep/results.jsonl after a sweep)",
            afile.display()
        ))
    );

    let bad = tmp.path().join("bad.scan");
    std::fs::write(&bad, "garbage, not a scene\n").unwrap();
    let e = err(learn(&["segment".as_ref(), bad.as_os_str()]));
    assert_eq!(
        e,
        format!(
            "tiltscan-learn: {}: byte 0: not a tiltscan scene file (it does not start with \
             the scene file's magic bytes)",
            bad.display()
        )
    );

    let not_corpus = tmp.path().join("not-a-corpus");
    std::fs::create_dir_all(&not_corpus).unwrap();
    let out = tmp.path().join("out");
    assert_eq!(
        err(learn(&[
            "run".as_ref(),
            not_corpus.as_os_str(),
            "--classes".as_ref(),
            "2".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ])),
        format!(
            "tiltscan-learn: {}: not a corpus folder (no scenes/ folder in it)",
            not_corpus.display()
        )
    );
    // `sweep` too (it said `prepare X: X: not a corpus folder`).
    assert_eq!(
        err(learn(&[
            "sweep".as_ref(),
            not_corpus.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])),
        format!(
            "tiltscan-learn: {}: not a corpus folder (no scenes/ folder in it)",
            not_corpus.display()
        )
    );

    let e = err(learn(&[
        "infer", "--model", "m", "--input", "b.ldac", "--tokens",
    ]));
    assert!(
        e.contains("the following required arguments were not provided:") && e.contains("--json"),
        "{e}"
    );
}

/// One of anything is singular: `1 thread (1 chunk)`, `1 state`, `1 document`.
#[test]
fn counts_of_one_are_singular() {
    let tmp = tempfile::tempdir().unwrap();
    let bags = tmp.path().join("bags.ldac");
    std::fs::write(&bags, "2 0:3 1:1\n").unwrap();
    let o = learn(&[
        "lda".as_ref(),
        "--input".as_ref(),
        bags.as_os_str(),
        "--topics".as_ref(),
        "2".as_ref(),
        "--iterations".as_ref(),
        "10".as_ref(),
        "--burn-in".as_ref(),
        "9".as_ref(),
        "--threads".as_ref(),
        "1".as_ref(),
        "--chunks".as_ref(),
        "1".as_ref(),
    ]);
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(o.status.success(), "{text}");
    assert!(
        text.starts_with("1 document, 4 tokens, 2 words, 2 topics"),
        "{text}"
    );
    assert!(text.contains(" on 1 thread (1 chunk): "), "{text}");
    assert!(text.contains("; 1 state averaged"), "{text}");
}

/// A grid value that is not a setting is named by its list (`types: 3 ...`), not as a feature
/// setting the user never wrote (`type 3 support 0.1 raster 3 levels 2: type 3: ...`), before
/// the corpus (here missing) is read.
#[test]
fn a_bad_grid_value_is_named_by_its_list() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = tmp.path().join("grid.toml");
    let out = tmp.path().join("out");
    for (text, message) in [
        ("types = [3]", "types: 3 is not a spin-image type (1 or 2)"),
        (
            "supports = [0.2, -0.1]",
            "supports: -0.1: spin-image support must be positive and finite, got -0.1",
        ),
        (
            "rasters = [0]",
            "rasters: 0: spin-image raster must be 1..=255, got 0",
        ),
        (
            "levels = [1]",
            "levels: 1: spin-image levels must be 2..=65534, got 1",
        ),
    ] {
        std::fs::write(&grid, text).unwrap();
        let o = learn(&[
            "sweep".as_ref(),
            tmp.path().join("no-corpus").as_os_str(),
            "--grid".as_ref(),
            grid.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        assert!(!o.status.success());
        let err = String::from_utf8(o.stderr).unwrap();
        assert_eq!(
            err.trim_end(),
            format!("tiltscan-learn: {}: {message}", grid.display()),
            "{text}"
        );
    }
}
