//! `tiltscan-demo`: the whole system on one machine, without a robot.
//!
//! 1. Captures one of the thesis's corpora from its world files with the daemon's own drivers,
//!    capture engine and crash-safe store, talking to the simulated LMS291 (at 500000 Bd after
//!    baud detection) and PowerCube (over an in-process CAN bus), in virtual time — a 12 s
//!    sweep costs only the CPU time of simulating it. The simulator writes the truth.
//! 2. Runs the learner's whole method (`tiltscan-learn run`) with the thesis's settings, for as
//!    many classes as the captured truth has (2 for corpus one, 5 for corpus two, those of the
//!    objects of `--worlds`).
//! 3. Prints the accuracy of LDA and of each linkage, and writes `demo-out/` with the corpus,
//!    the run (`run/`: model, vocabulary, bags, labelled PLY) and the report
//!    (`report/report.html` + `report/summary.json`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use tiltscan_learner::{method, report, run};
use tiltscan_protocol::corpus::SCENES_DIR;
use tiltscan_protocol::{errln, out, outln};
use tiltscan_sim::capture::{SimCaptureOptions, capture_worlds};

/// Which of the thesis's corpora to capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Corpus {
    /// 12 scenes, 31 objects: boxes and balloons (two classes).
    One,
    /// 39 scenes, 82 objects: balloons, boxes, humans, chairs, swivel chairs (five classes).
    Two,
}

impl Corpus {
    fn folder(self) -> &'static str {
        match self {
            Corpus::One => "corpus_one",
            Corpus::Two => "corpus_two",
        }
    }
}

/// Captures a simulated corpus with the daemon's code, learns its object classes without
/// labels and prints the accuracy of LDA and of the hierarchical baseline.
#[derive(Parser, Debug)]
#[command(name = "tiltscan-demo", version)]
struct Cli {
    /// The corpus to capture (not with --worlds).
    #[arg(long, value_enum, default_value = "two", conflicts_with = "worlds")]
    corpus: Corpus,
    /// The output folder: corpus/, run/ and report/ (checked before the capture: a file there
    /// is refused at once).
    #[arg(long, default_value = "demo-out")]
    out: PathBuf,
    /// A folder of world files (*.toml) to capture instead of one of the thesis's corpora (so
    /// not with --corpus): the classes learned are those of their objects, as many as the
    /// truth the simulator writes has [default: fixtures/worlds/corpus_one or corpus_two of
    /// this checkout].
    #[arg(long)]
    worlds: Option<PathBuf>,
    /// Capture again even if OUT/corpus already holds a capture.
    #[arg(long)]
    recapture: bool,
    /// Seeds the scanner noise and LDA.
    #[arg(
        long,
        default_value_t = 1,
        allow_negative_numbers = true,
        value_parser = tiltscan_sim::whole_number::<u64>
    )]
    seed: u64,
}

/// `n` and the noun for it: `1 scene`, `2 scenes`.
fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

fn world_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for entry in
        std::fs::read_dir(dir).with_context(|| format!("cannot read worlds {}", dir.display()))?
    {
        let path = entry
            .with_context(|| format!("cannot read worlds {}", dir.display()))?
            .path();
        if path.extension().is_some_and(|e| e == "toml") {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        bail!("{}: no world files (*.toml)", dir.display());
    }
    Ok(files)
}

/// The folder of world files the capture uses.
fn worlds_dir(cli: &Cli) -> PathBuf {
    cli.worlds.clone().unwrap_or_else(|| {
        // The workspace root is this crate's parent: no `tests/..` in what the demo prints.
        let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
        crate_dir
            .parent()
            .unwrap_or(crate_dir)
            .join("fixtures/worlds")
            .join(cli.corpus.folder())
    })
}

/// What a capture depends on: this build of the demo (the simulator and the daemon's code are
/// compiled into it), the corpus, the seed and the world files' names and contents. A capture
/// whose stamp differs is stale: a user who pulls new world code or asks for the other corpus
/// must not be shown results of the old capture.
fn capture_key(cli: &Cli, dir: &Path, worlds: &[PathBuf]) -> anyhow::Result<String> {
    use std::hash::{Hash, Hasher};
    let exe = std::env::current_exe()
        .and_then(std::fs::metadata)
        .map(|m| {
            let modified = m
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos());
            format!("{} bytes, modified {modified}", m.len())
        })
        .unwrap_or_else(|_| "unknown".into());
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    for path in worlds {
        let text =
            std::fs::read(path).with_context(|| format!("cannot read world {}", path.display()))?;
        path.file_name().hash(&mut hasher);
        text.hash(&mut hasher);
    }
    Ok(format!(
        "tiltscan-demo {}\nbinary: {exe}\ncorpus: {}\nseed: {}\nworlds: {} ({} files, {:016x})\n",
        env!("CARGO_PKG_VERSION"),
        cli.corpus.folder(),
        cli.seed,
        dir.display(),
        worlds.len(),
        hasher.finish()
    ))
}

/// The stamp beside the capture: the key it was made with.
fn stamp_path(cli: &Cli) -> PathBuf {
    cli.out.join("capture-stamp.txt")
}

fn capture(
    cli: &Cli,
    corpus: &Path,
    dir: &Path,
    worlds: &[PathBuf],
    key: &str,
) -> anyhow::Result<()> {
    let stamp = stamp_path(cli);
    if stamp.exists() {
        std::fs::remove_file(&stamp)
            .with_context(|| format!("cannot remove {}", stamp.display()))?;
    }
    if corpus.exists() {
        std::fs::remove_dir_all(corpus)
            .with_context(|| format!("cannot remove the old capture {}", corpus.display()))?;
    }
    outln!(
        "capturing {} from {} (LMS291 at 500000 Bd, PowerCube over CAN, virtual time)",
        plural(worlds.len(), "scene", "scenes"),
        dir.display()
    );
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .context("cannot start the simulation runtime")?;
    let description = match &cli.worlds {
        Some(worlds) => format!("the world files of {} in simulation", worlds.display()),
        None => format!("the thesis's {} in simulation", cli.corpus.folder()),
    };
    let options = SimCaptureOptions {
        seed: cli.seed,
        description,
        name: corpus_name(cli, dir),
        ..SimCaptureOptions::default()
    };
    let start = Instant::now();
    let scenes = runtime.block_on(capture_worlds(worlds, corpus, &options, &mut |_, _| {}))?;
    let scans: u32 = scenes.iter().map(|s| s.report.scans).sum();
    let robot: f64 = scenes.iter().map(|s| s.report.duration.as_secs_f64()).sum();
    outln!(
        "captured {}, {scans} scans in {:.1} s ({robot:.0} s on the robot)",
        plural(scenes.len(), "scene", "scenes"),
        start.elapsed().as_secs_f64()
    );
    // Written last, so an interrupted capture is never taken for a complete one.
    std::fs::write(&stamp, key).with_context(|| format!("cannot write {}", stamp.display()))?;
    Ok(())
}

/// The name the capture records in `corpus.toml`, which titles its reports (the folder is
/// `OUT/corpus` whatever was captured): the thesis's corpus (`corpus_two`), or the name of the
/// folder of `--worlds`.
fn corpus_name(cli: &Cli, worlds: &Path) -> String {
    match &cli.worlds {
        Some(_) => worlds.file_name().map_or_else(
            || worlds.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        None => cli.corpus.folder().to_owned(),
    }
}

fn has_capture(corpus: &Path) -> bool {
    std::fs::read_dir(corpus.join(SCENES_DIR))
        .map(|mut d| d.next().is_some())
        .unwrap_or(false)
}

fn main_inner() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    let start = Instant::now();
    // A file given as --out, or a folder that cannot be written, fails now, said plainly.
    run::check_writable(&cli.out).context("--out")?;
    // One demo at a time per --out: a second would remove the first's capture under it.
    let _lock = run::RunLock::acquire(&cli.out).map_err(|e| match e {
        run::RunError::Busy { dir, pid } => anyhow::anyhow!(
            "{}: another tiltscan-demo{} is using this folder; let it finish, or use another --out",
            dir.display(),
            pid.map_or_else(String::new, |p| format!(" (pid {p})"))
        ),
        e => e.into(),
    })?;
    let corpus = cli.out.join("corpus");
    let dir = worlds_dir(&cli);
    let worlds = world_files(&dir)?;
    let key = capture_key(&cli, &dir, &worlds)?;
    let stamp = std::fs::read_to_string(stamp_path(&cli)).ok();
    if cli.recapture || !has_capture(&corpus) {
        capture(&cli, &corpus, &dir, &worlds, &key)?;
    } else if stamp.as_deref() != Some(key.as_str()) {
        outln!(
            "the capture in {} is from another build, corpus, seed or world set: capturing again",
            corpus.display()
        );
        capture(&cli, &corpus, &dir, &worlds, &key)?;
    } else {
        outln!(
            "using the capture in {} (--recapture to capture again)",
            corpus.display()
        );
    }

    let learn = Instant::now();
    // As many classes as the captured truth has: the corpus's, or those of --worlds' objects.
    let prepared = method::prepare(&corpus, &run::RunConfig::thesis(1)?.prepare)?;
    let classes = prepared.classes().len();
    if classes == 0 {
        bail!(
            "{}: {}, so there is nothing to learn",
            dir.display(),
            prepared.unscored_reason()
        );
    }
    if classes == 1 {
        bail!(
            "{}: the objects captured are all of one class ({}): there is nothing to tell \
             apart; give worlds of two classes or more",
            dir.display(),
            prepared.classes().join(", ")
        );
    }
    let mut config = run::RunConfig::thesis(classes)?;
    config.seed = cli.seed;
    config.validate()?;
    let outcome = run::run_prepared(prepared, &config)?;
    let out = cli.out.join("run");
    // The run's own folder, as `tiltscan-learn run` locks it: not while one writes there.
    let _run_lock = run::RunLock::acquire(&out)?;
    run::write(&out, &outcome)?;
    let written = report::write(&out, &cli.out.join("report"))?;
    outln!(
        "learned {classes} classes from {} in {:.1} s",
        plural(outcome.prepared.segments.len(), "segment", "segments"),
        learn.elapsed().as_secs_f64()
    );
    outln!();
    out!("{}", run::accuracy_table(&outcome));
    outln!();
    outln!("report:  {}", written.html.display());
    outln!("summary: {}", written.summary.display());
    outln!("total {:.1} s", start.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    match main_inner() {
        Ok(code) => code,
        Err(err) => {
            errln!(
                "tiltscan-demo: {}",
                tiltscan_protocol::error_line(err.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}
