//! `tiltscan-learn run`: the whole method on a corpus in one command.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use tiltscan_learner::run::{self, RunConfig, RunConfigFile};
use tiltscan_learner::{method, report, sweep};
use tiltscan_protocol::{errln, out, outln};

use super::args::{self, plural};

/// Arguments of `run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A corpus folder (corpus.toml, scenes/, optional truth/). A damaged or cut-off scene
    /// file is used up to the damage, with a warning; run.json lists it in damaged_scenes. One
    /// without an intact header (an empty .partial a crash left as its scene started) has no
    /// scans to use: it is passed over, with a warning, and listed there with 0 scans.
    pub corpus: PathBuf,
    /// The number of object classes K (LDA topics and baseline clusters): at least 2 and at
    /// most the number of segments, else refused before any training.
    #[arg(long)]
    pub classes: usize,
    /// A TOML file changing the defaults ([background], [segment], [normals], [features],
    /// [lda]); see learner/examples/run.toml. Without [lda] burn_in, the burn-in is 300 of
    /// the 500 iterations, or 3/5 of [lda] iterations when fewer.
    // The brackets are TOML section names in `--help`, not links.
    #[allow(rustdoc::broken_intra_doc_links)]
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The output folder (run.json, model, labelled PLY, report/). Running again into it
    /// replaces the earlier run: the files it wrote for scenes this run does not have
    /// (ply/NAME.ply, report/scene_NAME.*, named by the old run.json) and topic_classes.tsv
    /// are removed first; files a run does not write are left alone. A folder holding a sweep
    /// of another corpus, or of other segments (other background or segment settings: the
    /// sweep could not resume beside this run), is refused, and so is one another run or a
    /// sweep is writing into (DIR/run.lock, DIR/sweep/lock), naming its pid.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `run`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    method::check_class_count(args.classes)?;
    let mut config = RunConfig::thesis(args.classes)?;
    if let Some(path) = &args.config {
        config
            .apply(&RunConfigFile::read(path)?)
            .with_context(|| path.display().to_string())?;
    }
    config.validate()?;
    // A read-only or mistyped --out is found now, not after the computing.
    run::check_writable(&args.out)?;
    // Another run into --out (a `run`, or a sweep or merge writing its run): refused now when
    // its lock file is there, else once the run is computed, before anything is written. Run
    // lock first, then the sweep's, everywhere.
    let early_run_lock = run::RunLock::acquire_if_present(&args.out)?;
    // A sweep (or merge) writing into --out would report this run beside its own: refused at
    // once, before the corpus is read; held to the end, so none starts meanwhile.
    let _sweep_lock = sweep::SweepLock::acquire_if_present(&args.out)?;
    let start = Instant::now();
    let prepared = method::prepare(&args.corpus, &config.prepare)
        .map_err(|e| args::on_corpus("run on", &args.corpus, e))?;
    // Too many classes is refused before the warning about too many topics, which it implies.
    method::check_classes(&prepared, config.classes)
        .map_err(|e| args::on_corpus("run on", &args.corpus, e))?;
    for warning in prepared
        .warnings()
        .into_iter()
        .chain(method::topics_warning(&prepared, config.lda.topics))
    {
        errln!("warning: {warning}");
    }
    // A sweep of another corpus in --out would mix into the report.
    sweep::check_corpus(&prepared, &args.out)?;
    let outcome = run::run_prepared(prepared, &config)
        .map_err(|e| args::on_corpus("run on", &args.corpus, e))?;
    // Held to the end: the run files and the report are this process's alone.
    let _run_lock = match early_run_lock {
        Some(lock) => lock,
        None => {
            let lock = run::RunLock::acquire(&args.out)?;
            // A sweep of another corpus may have been started into --out meanwhile.
            sweep::check_corpus(&outcome.prepared, &args.out)?;
            lock
        }
    };
    let files = run::write(&args.out, &outcome)?;
    let written = report::write(&args.out, &args.out.join("report"))?;
    if args.json {
        let summary = std::fs::read_to_string(&written.summary)
            .with_context(|| format!("cannot read {}", written.summary.display()))?;
        outln!("{}", summary.trim_end());
    } else {
        out!("{}", run::accuracy_table(&outcome));
        outln!(
            "{}, {} in {:.1} s; wrote {}, {}, {} and {}",
            plural(outcome.prepared.scenes.len(), "scene", "scenes"),
            plural(outcome.prepared.segments.len(), "segment", "segments"),
            start.elapsed().as_secs_f64(),
            files.run_json.display(),
            files.model.display(),
            plural(files.ply.len(), "PLY file", "PLY files"),
            written.html.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
