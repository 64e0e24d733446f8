//! `tiltscan-learn sweep`: the thesis's parameter grid over a corpus, and `sweep merge`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use tiltscan_learner::method;
use tiltscan_learner::report::{self, data::SweepRow};
use tiltscan_learner::run::{self, RunConfig, RunConfigFile};
use tiltscan_learner::sweep::{self, Grid, Progress, Shard};
use tiltscan_protocol::{errln, outln};

use super::args;

/// Gibbs chains per LDA run of a sweep without `[lda] chains` in its config.
const SWEEP_CHAINS: usize = 1;

/// Arguments of `sweep`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub merge: Option<MergeCommand>,
    /// A corpus folder with ground truth (corpus.toml, scenes/, truth/). A damaged or cut-off
    /// scene file is used up to the damage, with a warning, and one without an intact header
    /// (an empty .partial a crash or a full disk left) is passed over with a warning;
    /// sweep/sweep.json and run.json list them in damaged_scenes.
    #[arg(required = true)]
    pub corpus: Option<PathBuf>,
    /// The output folder: the default run (run.json, model, ...; of a sharded sweep only shard
    /// 1/N's folder gets it), sweep/results.jsonl, sweep/features/ and report/ (not of a
    /// shard: see `sweep merge`). Running again on it resumes (a finished sweep: nothing to
    /// run, the report is drawn again; a results.jsonl row that is not a run of this grid is
    /// refused with its line before any run, and a last line cut off by a kill is dropped with
    /// a warning and done again; a default run cut short is written again); a folder holding
    /// another sweep (another corpus, truth, grid or fixed settings, the first difference
    /// named) or a run of other segments (another corpus, or other `[background]`/`[segment]`
    /// settings) is refused. One sweep at a time: a second sweep
    /// (or `sweep merge`) into a folder a sweep is writing into is refused, naming the folder
    /// and the running one's pid (a lock on sweep/lock, released when that process ends, even
    /// by a kill: a leftover lock file blocks nothing). Ctrl-C (SIGINT) or SIGTERM while the
    /// grid runs lets the runs in progress finish and be written, then ends with how to
    /// resume (exit 130 or 143); a second signal ends the sweep at once.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// A TOML grid (types, supports, rasters, levels, alphas, betas, linkages,
    /// max_document_frequencies, seeds; each optional, defaulting to the thesis's grid of
    /// 21,560 LDA runs with the --config stop words and seed); see learner/examples/grid.toml.
    #[arg(long)]
    pub grid: Option<PathBuf>,
    /// The number of object classes K (default: the classes in the truth), at most the number
    /// of segments.
    #[arg(long)]
    pub classes: Option<usize>,
    /// The fixed settings ([background], [segment], [normals], [features]
    /// max_document_frequency, [lda] topics/iterations/burn_in/seed/chains), as for `run`,
    /// recorded in sweep/sweep.json; a sweep
    /// trains one Gibbs chain per LDA run unless [lda] chains says otherwise.
    // The brackets are TOML section names in `--help`, not links.
    #[allow(rustdoc::broken_intra_doc_links)]
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run only this deterministic share of the grid, e.g. 3/8 (join with `sweep merge`).
    /// Shard 1/N also writes the default run (once for the whole sweep, before its share);
    /// shards 2..N do not, and `sweep merge` copies shard 1's.
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// `sweep merge`.
#[derive(clap::Subcommand, Debug)]
pub enum MergeCommand {
    /// Joins the output folders of the shards of one sweep into one folder, with its report.
    ///
    /// The default run the report draws is copied from shard 1's folder, the one shard that
    /// writes it (from the lowest shard that has one: shard folders of earlier versions each
    /// have one). With none in any shard folder nor in --out, the merge is refused before
    /// anything is written, naming shard 1's folder and the command that writes its run.
    Merge {
        /// The merged output folder. Refused while a sweep or another merge writes into it,
        /// and, before anything is written, when it holds another sweep or a run of other
        /// segments (as `sweep --out` is) or is one of the shard folders; the same shards
        /// merged again into it replace the earlier merge.
        #[arg(long)]
        out: PathBuf,
        /// The shards' output folders, all of them. A shard's second row for a run with the
        /// same results (but for the time taken) is dropped and counted in the summary line;
        /// one with other results is refused with its file and line (two processes wrote the
        /// shard's results.jsonl, or it was edited).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
    },
}

/// Runs `sweep` or `sweep merge`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if let Some(threads) = args.threads {
        if threads == 0 {
            bail!("--threads 0: give at least one thread");
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("cannot start the worker threads")?;
    }
    if let Some(MergeCommand::Merge { out, shards }) = &args.merge {
        let merged = sweep::merge_with_run(shards, out)?;
        let dropped: usize = merged.duplicates.iter().map(|(_, n)| n).sum();
        outln!(
            "merged {} {}: {} rows in {} ({dropped} identical duplicate {} dropped)",
            merged.shards,
            if merged.shards == 1 {
                "shard"
            } else {
                "shards"
            },
            merged.rows,
            merged.results.display(),
            if dropped == 1 { "row" } else { "rows" }
        );
        for (file, n) in &merged.duplicates {
            outln!(
                "{}: {n} {} for a run already there, with the same results: dropped, the \
                 first kept",
                file.display(),
                if *n == 1 { "second row" } else { "second rows" }
            );
        }
        match &merged.run_from {
            Some(from) => outln!(
                "default run: copied from {} into {}",
                from.display(),
                out.display()
            ),
            None => outln!(
                "default run: no shard folder has one; kept {}",
                out.join(sweep::RUN_FILE).display()
            ),
        }
        let written = report::write(out, &out.join("report"))?;
        print_summary(&sweep::read_results(&merged.results)?.0)?;
        outln!("report: {}", written.html.display());
        return Ok(ExitCode::SUCCESS);
    }
    let (Some(corpus), Some(out)) = (&args.corpus, &args.out) else {
        bail!("sweep needs CORPUS and --out (or `sweep merge`)");
    };
    let grid = match &args.grid {
        Some(path) => Grid::read(path)?,
        None => Grid::thesis(),
    };
    // A shard that takes no feature setting (a Slurm array wider than the grid) has nothing to
    // do: it ends at once, writing nothing, rather than prepare the corpus and write the default
    // run for nothing, and without failing (a merge chained on the array's success still runs,
    // and does not need it).
    if let Some(shard) = args.shard {
        let sets = grid.feature_sets().len();
        if !(0..sets).any(|i| shard.takes(i)) {
            errln!(
                "--shard {shard}: the grid has {sets} feature {}, so shard {} of {} has none: \
                 nothing to do (sweep merge does not need it; at most {sets} shards are useful)",
                if sets == 1 { "setting" } else { "settings" },
                shard.index,
                shard.count
            );
            return Ok(ExitCode::SUCCESS);
        }
    }
    let file = match &args.config {
        Some(path) => Some((path, RunConfigFile::read(path)?)),
        None => None,
    };
    let configure = |classes: usize| -> anyhow::Result<RunConfig> {
        let mut config = RunConfig::thesis(classes)?;
        // One chain per LDA run unless the config asks for more: the thesis ran one, and with
        // `run`'s four the default grid takes about four times as long, past one night.
        config.lda.chains = SWEEP_CHAINS;
        if let Some((path, f)) = &file {
            config
                .apply(f)
                .with_context(|| path.display().to_string())?;
        }
        Ok(config)
    };
    // A read-only or mistyped --out is found now, not after preparing the corpus.
    run::check_writable(out)?;
    // A `run` writing into the folder, which would write its run over the default run or the
    // report, and a sweep (or merge) writing into it: refused before preparing anything. Locks
    // not there yet are taken after the checks below, so that a refused sweep creates nothing.
    let early_run = run::RunLock::acquire_if_present(out)?;
    let early = sweep::SweepLock::acquire_if_present(out)?;
    let start = Instant::now();
    let prepare = configure(1)?.prepare;
    let prepared =
        method::prepare(corpus, &prepare).map_err(|e| args::on_corpus("prepare", corpus, e))?;
    for warning in prepared.warnings() {
        errln!("warning: {warning}");
    }
    let classes = match args.classes {
        Some(k) => k,
        None => {
            let names = prepared.classes();
            if names.is_empty() {
                bail!(
                    "{}: {}, which a sweep scores against",
                    corpus.display(),
                    prepared.unscored_reason()
                );
            }
            names.len()
        }
    };
    let config = configure(classes)?;
    config.validate()?;
    errln!(
        "prepared {} scenes into {} segments in {:.1} s; K = {classes}",
        prepared.scenes.len(),
        prepared.segments.len(),
        start.elapsed().as_secs_f64()
    );
    method::check_classes(&prepared, classes)?;
    if let Some(warning) = method::topics_warning(&prepared, config.lda.topics) {
        errln!("warning: {warning}");
    }

    // Before writing anything: the folder holds nothing of another corpus or sweep.
    let spec = sweep::SweepSpec::new(
        &corpus.display().to_string(),
        &grid,
        &config,
        &prepared,
        args.shard,
    );
    sweep::check_out(&spec, &prepared, out)?;
    // Held to the end: the default run, the sweep and its report are this process's alone.
    // The run lock first: a sweep refused for a run in progress creates no sweep/.
    let _run_lock = match early_run {
        Some(lock) => lock,
        None => run::RunLock::acquire(out)?,
    };
    let lock = match early {
        Some(lock) => lock,
        None => sweep::SweepLock::acquire(out)?,
    };
    // Again under the locks: a run or sweep may have written into the folder since.
    sweep::check_out(&spec, &prepared, out)?;
    // The rows there, before the default run is computed (the sweep checks them again).
    sweep::check_results(&spec, out)?;

    // The default run beside the sweep, so the report has its figures: once per sweep, by a
    // whole sweep or by shard 1/N (the merge takes shard 1's), not by every shard. A folder of
    // shard 2..N written by an earlier version keeps the run it has.
    match args.shard {
        Some(shard) if !sweep::writes_default_run(Some(shard)) => errln!(
            "default run: left to shard 1/{} (sweep merge copies it from there)",
            shard.count
        ),
        _ if !out.join(sweep::RUN_FILE).is_file() => {
            let outcome = run::run_prepared(prepared.clone(), &config)?;
            run::write(out, &outcome)?;
            errln!(
                "default run (thesis settings): written to {}",
                out.display()
            );
        }
        _ => {}
    }

    let sets = grid.feature_sets().len();
    let share = args
        .shard
        .map_or(sets, |s| (0..sets).filter(|&i| s.takes(i)).count());
    let settings = |n| args::plural(n, "feature setting", "feature settings");
    errln!(
        "grid: {} × {} ({} LDA); this {}: {}",
        settings(sets),
        args::plural(grid.runs_per_set(), "run", "runs"),
        grid.lda_runs(),
        args.shard
            .map_or_else(|| "sweep".to_owned(), |s| format!("shard {s}")),
        settings(share)
    );
    let display = ProgressDisplay::new();
    let signals = StopSignals::catch()?;
    let outcome = signals.announced(&|line| display.say(line), || {
        sweep::sweep_locked(
            &lock,
            &corpus.display().to_string(),
            &prepared,
            &config,
            &grid,
            args.shard,
            sweep::Hooks {
                progress: &|p| display.update(p),
                warn: &|warning| errln!("warning: {warning}"),
                stop: &|| signals.caught().is_some(),
            },
        )
    })?;
    signals.release();
    display.finish();
    errln!(
        "{} added ({} were there), {} computed, in {:.1} s; results in {}",
        args::plural(outcome.added, "run", "runs"),
        outcome.resumed,
        settings(outcome.features_computed),
        outcome.seconds,
        outcome.results.display()
    );
    // Also when the last runs were already in progress: the user asked it to stop.
    if let Some(signal) = signals.caught() {
        errln!(
            "stopped by {}: the runs done are saved; run the same command again to resume",
            signal_name(signal)
        );
        // The shell's code for a process a signal ended (130 for SIGINT).
        return Ok(ExitCode::from(128 + signal as u8));
    }
    let rows = sweep::read_results(&outcome.results)?.0;
    print_summary(&rows)?;
    if args.shard.is_none() {
        let written = report::write(out, &out.join("report"))?;
        outln!("report: {}", written.html.display());
    } else {
        outln!("when every shard is done: tiltscan-learn sweep merge --out DIR SHARD_DIRS...");
    }
    Ok(ExitCode::SUCCESS)
}

/// SIGINT and SIGTERM (Ctrl-C, `kill`, Slurm's end of a job) while the sweep runs: the first
/// lets the runs in progress finish and be written and starts no other, so that the sweep
/// ends saying how to resume; a second ends the process at once, as the signal would (the
/// results file stays usable: a cut-off last line is dropped on resume).
struct StopSignals {
    /// The signal caught (0 for none).
    caught: Arc<AtomicUsize>,
    /// Set by the first signal: a second one then ends the process.
    armed: Arc<AtomicBool>,
}

impl StopSignals {
    fn catch() -> anyhow::Result<Self> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        use signal_hook::flag;
        let caught = Arc::new(AtomicUsize::new(0));
        let armed = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            let name = signal_name(signal);
            // The default action first, so that the signal that arms it does not run it.
            flag::register_conditional_default(signal, Arc::clone(&armed))
                .and_then(|_| flag::register(signal, Arc::clone(&armed)))
                .and_then(|_| flag::register_usize(signal, Arc::clone(&caught), signal as usize))
                .with_context(|| format!("cannot catch {name}"))?;
        }
        Ok(Self { caught, armed })
    }

    /// The signal caught, if any.
    fn caught(&self) -> Option<i32> {
        match self.caught.load(Ordering::SeqCst) {
            0 => None,
            n => i32::try_from(n).ok(),
        }
    }

    /// `work`, saying on stderr as soon as a signal is caught that the runs in progress are
    /// being finished (they may take a while) and that a second signal ends the process.
    fn announced<T>(&self, say: &(dyn Fn(&str) + Sync), work: impl FnOnce() -> T) -> T {
        let done = AtomicBool::new(false);
        std::thread::scope(|scope| {
            scope.spawn(|| {
                while !done.load(Ordering::SeqCst) {
                    if let Some(signal) = self.caught() {
                        say(&format!(
                            "{}: stopping once the runs in progress are written (again to end at \
                             once)",
                            signal_name(signal)
                        ));
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            });
            let result = work();
            done.store(true, Ordering::SeqCst);
            result
        })
    }

    /// After the sweep: a signal from now on ends the process, as without [`StopSignals`]
    /// (signal-hook cannot give the default action back, so it emulates it).
    fn release(&self) {
        self.armed.store(true, Ordering::SeqCst);
    }
}

fn signal_name(signal: i32) -> &'static str {
    signal_hook::low_level::signal_name(signal).unwrap_or("a signal")
}

/// A progress bar with an ETA on a terminal; a line a minute (and at the end) otherwise, for
/// batch logs.
struct ProgressDisplay {
    bar: Option<ProgressBar>,
    last: Mutex<(Instant, Instant)>,
}

impl ProgressDisplay {
    fn new() -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(0);
            if let Ok(style) = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} runs, {per_sec}, ETA {eta}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        let now = Instant::now();
        Self {
            bar,
            last: Mutex::new((now, now)),
        }
    }

    fn update(&self, p: Progress) {
        if p.todo == 0 {
            // Nothing to run (a finished sweep started again): no bar, no rate, no ETA.
            if let Some(bar) = &self.bar {
                bar.finish_and_clear();
            }
            errln!("{}", progress_line(p, 0.0));
            return;
        }
        if let Some(bar) = &self.bar {
            bar.set_length(p.todo as u64);
            bar.set_position(p.done as u64);
            return;
        }
        let Ok(mut last) = self.last.lock() else {
            return;
        };
        let (start, printed) = *last;
        if p.done != p.todo && printed.elapsed() < Duration::from_secs(60) {
            return;
        }
        errln!("{}", progress_line(p, start.elapsed().as_secs_f64()));
        last.1 = Instant::now();
    }

    /// A line on stderr, above the bar on a terminal.
    fn say(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.suspend(|| errln!("{line}")),
            None => errln!("{line}"),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// The progress line of a batch log: runs done of those to do, seconds elapsed and the ETA
/// (once a run has finished to estimate it from); when nothing is left to do, says so.
fn progress_line(p: Progress, elapsed: f64) -> String {
    if p.todo == 0 {
        return format!(
            "nothing to run: every run of this sweep ({}) is already done, in its results.jsonl",
            p.resumed
        );
    }
    let eta = if p.done > 0 {
        let left = elapsed / p.done as f64 * p.todo.saturating_sub(p.done) as f64;
        format!("ETA {left:.0} s")
    } else {
        "no ETA before the first run ends".to_owned()
    };
    let resumed = if p.resumed > 0 {
        format!(" ({} were done before)", p.resumed)
    } else {
        String::new()
    };
    format!(
        "{}/{} runs{resumed}, {elapsed:.0} s elapsed, {eta}",
        p.done, p.todo
    )
}

/// Mean and best accuracy per method and feature type.
fn print_summary(rows: &[SweepRow]) -> anyhow::Result<()> {
    for line in summary_lines(rows) {
        outln!("{line}");
    }
    Ok(())
}

/// The lines of [`print_summary`]: a table of mean and best accuracy per method and feature
/// type, then [`settings_lines`]. The same rows in any order give the same lines (a merged
/// sweep holds its rows in another order than one unsharded): among runs of equal accuracy
/// the best is the one of the smallest settings.
fn summary_lines(rows: &[SweepRow]) -> Vec<String> {
    let mut groups: std::collections::BTreeMap<(String, u8), Vec<&SweepRow>> =
        std::collections::BTreeMap::new();
    for r in rows {
        groups
            .entry((r.method.clone(), r.kind))
            .or_default()
            .push(r);
    }
    let mut lines = vec![format!(
        "{:<10} {:>4} {:>7} {:>8} {:>8}  best at",
        "method", "type", "runs", "mean", "best"
    )];
    for ((method, kind), rs) in &groups {
        let mean = rs.iter().map(|r| r.accuracy).sum::<f64>() / rs.len() as f64;
        let Some(best) = rs.iter().max_by(|a, b| {
            a.accuracy
                .total_cmp(&b.accuracy)
                .then_with(|| settings_order(b, a))
        }) else {
            continue;
        };
        let mut priors = match (best.alpha, best.beta) {
            (Some(a), Some(b)) => format!(" alpha {a} beta {b}"),
            _ => String::new(),
        };
        if let Some(m) = best.max_document_frequency {
            priors = format!(" max df {m}{priors}");
        }
        if let Some(seed) = best.seed {
            priors.push_str(&format!(" seed {seed}"));
        }
        lines.push(format!(
            "{method:<10} {kind:>4} {:>7} {:>7.1}% {:>7.1}%  support {} raster {} levels {}{priors}",
            rs.len(),
            100.0 * mean,
            100.0 * best.accuracy,
            best.support,
            best.raster,
            best.levels
        ));
    }
    lines.extend(settings_lines(rows));
    lines
}

/// Orders two rows of one method and type by their settings, smallest first.
fn settings_order(a: &SweepRow, b: &SweepRow) -> std::cmp::Ordering {
    let optional = |x: Option<f64>, y: Option<f64>| match (x, y) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (x, y) => x.is_some().cmp(&y.is_some()),
    };
    a.support
        .total_cmp(&b.support)
        .then(a.raster.cmp(&b.raster))
        .then(a.levels.cmp(&b.levels))
        .then_with(|| optional(a.max_document_frequency, b.max_document_frequency))
        .then_with(|| optional(a.alpha, b.alpha))
        .then_with(|| optional(a.beta, b.beta))
        .then(a.seed.cmp(&b.seed))
}

/// The feature setting LDA does best on (by its mean over its runs, not its luckiest run), and
/// the thesis's choice of settings (§5.3.2) made on these rows; nothing without LDA rows.
fn settings_lines(rows: &[SweepRow]) -> Vec<String> {
    use tiltscan_learner::report::stats;
    let by = stats::lda_by_setting(rows);
    let (Some(best), Some(sel)) = (
        by.first(),
        stats::select_settings(rows, &by, stats::THESIS_SETTING_CUT),
    ) else {
        return Vec::new();
    };
    let threshold = best
        .max_document_frequency
        .map_or_else(String::new, |m| format!(" max df {m}"));
    let mut lines = vec![format!(
        "LDA's best feature setting: type {} support {} raster {} levels {}{threshold}, \
         {:.1}% mean over its {} (of {})",
        best.kind,
        best.support,
        best.raster,
        best.levels,
        100.0 * best.mean,
        args::plural(best.runs, "run", "runs"),
        args::plural(by.len(), "setting", "settings")
    )];
    let cut = 100.0 * sel.cut;
    lines.push(match (sel.mean, sel.best) {
        (Some(mean), Some(top)) => format!(
            "the thesis's cut (settings whose LDA mean is {cut:.0}% or more) keeps {} of {}; \
             their {}: {:.1}% mean, {:.1}% best",
            sel.settings,
            sel.of,
            args::plural(sel.runs, "run", "runs"),
            100.0 * mean,
            100.0 * top
        ),
        _ => format!(
            "the thesis's cut (settings whose LDA mean is {cut:.0}% or more) keeps none of the \
             {}",
            args::plural(sel.of, "setting", "settings")
        ),
    });
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(done: usize, todo: usize, resumed: usize, elapsed: f64) -> String {
        progress_line(
            Progress {
                done,
                todo,
                resumed,
            },
            elapsed,
        )
    }

    #[test]
    fn the_progress_line_never_shows_nan() {
        // A finished sweep started again: nothing to do, said so, and no ETA.
        let done = line(0, 0, 20, 0.0);
        assert_eq!(
            done,
            "nothing to run: every run of this sweep (20) is already done, in its results.jsonl"
        );
        let start = line(0, 8, 12, 0.0);
        assert_eq!(
            start,
            "0/8 runs (12 were done before), 0 s elapsed, no ETA before the first run ends"
        );
        assert_eq!(line(2, 8, 0, 10.0), "2/8 runs, 10 s elapsed, ETA 30 s");
        assert_eq!(line(8, 8, 0, 40.0), "8/8 runs, 40 s elapsed, ETA 0 s");
        for l in [done, start] {
            assert!(!l.contains("NaN") && !l.contains("0/0"), "{l}");
        }
    }

    /// A type 2, 3×3, 13-level row; LDA's with beta 0.05 and `alpha`.
    fn sweep_row(support: f64, method: &str, alpha: f64, accuracy: f64) -> SweepRow {
        SweepRow {
            kind: 2,
            support,
            raster: 3,
            levels: 13,
            max_document_frequency: None,
            method: method.into(),
            alpha: (method == "lda").then_some(alpha),
            beta: (method == "lda").then_some(0.05),
            seed: None,
            accuracy,
            purity: None,
            intra: None,
            inter: None,
            ratio: None,
            seconds: 1.0,
        }
    }

    #[test]
    fn the_summary_names_the_best_setting_by_its_mean_and_the_thesis_cut() {
        let row =
            |support: f64, method: &str, accuracy: f64| sweep_row(support, method, 0.1, accuracy);
        // s 0.1 m has the luckiest run (0.95) but s 0.2 m the better mean.
        let rows = [
            row(0.1, "lda", 0.95),
            row(0.1, "lda", 0.35),
            row(0.2, "lda", 0.8),
            row(0.2, "lda", 0.8),
            row(0.2, "complete", 1.0),
        ];
        assert_eq!(
            settings_lines(&rows),
            [
                "LDA's best feature setting: type 2 support 0.2 raster 3 levels 13, 80.0% mean \
                 over its 2 runs (of 2 settings)",
                "the thesis's cut (settings whose LDA mean is 70% or more) keeps 1 of 2; their 2 \
                 runs: 80.0% mean, 80.0% best"
            ]
        );
        let low = [row(0.1, "lda", 0.5)];
        assert_eq!(
            settings_lines(&low),
            [
                "LDA's best feature setting: type 2 support 0.1 raster 3 levels 13, 50.0% mean \
                 over its 1 run (of 1 setting)",
                "the thesis's cut (settings whose LDA mean is 70% or more) keeps none of the 1 \
                 setting"
            ]
        );
        let one = [row(0.1, "lda", 0.9)];
        assert_eq!(
            settings_lines(&one)[1],
            "the thesis's cut (settings whose LDA mean is 70% or more) keeps 1 of 1; their 1 run: \
             90.0% mean, 90.0% best"
        );
        assert!(settings_lines(&rows[4..]).is_empty());
    }

    #[test]
    fn the_summary_is_the_same_for_the_same_rows_in_any_order() {
        let row =
            |support: f64, alpha: f64, accuracy: f64| sweep_row(support, "lda", alpha, accuracy);
        // Three runs tie for best: the one of the smallest settings is named, whatever the
        // order (an unsharded sweep and a merged one hold their rows in different orders).
        let rows = vec![
            row(0.2, 0.1, 0.9),
            row(0.1, 0.4, 0.9),
            row(0.3, 0.1, 0.5),
            row(0.1, 0.2, 0.9),
        ];
        let lines = summary_lines(&rows);
        assert!(
            lines[1].ends_with("support 0.1 raster 3 levels 13 alpha 0.2 beta 0.05"),
            "{lines:?}"
        );
        let mut reversed = rows.clone();
        reversed.reverse();
        assert_eq!(summary_lines(&reversed), lines);
        let mut rotated = rows.clone();
        rotated.rotate_left(1);
        assert_eq!(summary_lines(&rotated), lines);
    }
}
