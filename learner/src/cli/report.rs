//! `tiltscan-learn report`: the HTML report, figures and summary of a run folder.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use tiltscan_learner::report;
use tiltscan_protocol::{errln, outln};

use super::args::plural;

/// Arguments of `report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The run folder: `run.json` from `tiltscan-learn run`, and `sweep/results.jsonl` if a
    /// sweep wrote one (a line of an unknown method, or a second line for one run, is refused
    /// with its line number; a last line cut off by a kill or a full disk is left out with a
    /// warning), with `sweep/sweep.json`, whose grid says how many runs the sweep has in all:
    /// the report of an unfinished one says "N of M runs". Of a sharded sweep only shard 1/N's
    /// folder has the run (the default run): the report of another shard's folder is of its
    /// sweep results alone (the sweep's figures and tables, no run's figures); one without
    /// results yet is refused, naming where the run is (shard 1's folder, or the merged one).
    dir: PathBuf,
    /// Where to write the report [default: DIR/report]. Written again into the same folder,
    /// the report removes the figures and point clouds (NAME.svg, NAME.png, scene_NAME.ply)
    /// the earlier report there wrote, as its summary.json records them, and this one does not
    /// draw: those of scenes no longer in the run, or of a sweep no longer there. Nothing else
    /// in the folder is removed.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `report`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if args.dir.is_file() {
        anyhow::bail!(
            "{}: is a file; give the run folder (run.json, as `run` writes it, and \
             sweep/results.jsonl after a sweep)",
            args.dir.display()
        );
    }
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("report"));
    // A file given as --out, or a folder that cannot be written, said before the drawing.
    tiltscan_learner::run::check_writable(&out).context("--out")?;
    let written = report::write(&args.dir, &out)?;
    if let Some((results, line)) = &written.dropped_line {
        errln!(
            "warning: {}: line {line} is cut off (the sweep was stopped while writing it): left \
             out; starting the sweep again does its run again",
            results.display()
        );
    }
    // What was read before the sweep's runs: the run, or of shard 2..N nothing (no run).
    let run_and = if written.has_run {
        format!("{} and ", args.dir.join("run.json").display())
    } else {
        outln!(
            "{}: no run.json: of a sharded sweep only shard 1/N writes the default run, so this \
             is a report of the shard's sweep results alone",
            args.dir.display()
        );
        String::new()
    };
    let (of, all) = match written.sweep_shard {
        Some(shard) => (
            format!("of shard {shard}'s"),
            format!("all of shard {shard}"),
        ),
        None => ("of".to_owned(), "the whole grid".to_owned()),
    };
    let runs = |m: usize| if m == 1 { "sweep run" } else { "sweep runs" };
    match (written.sweep_rows, written.sweep_grid_runs) {
        (Some(n), Some(m)) if n < m => outln!(
            "read {run_and}{n} {of} {m} {}: the sweep is unfinished, so its figures and \
             statistics cover only the runs done (run the sweep again to resume it)",
            runs(m)
        ),
        (Some(n), Some(m)) => outln!("read {run_and}{n} {of} {m} {} ({all})", runs(m)),
        (Some(n), None) => outln!(
            "read {run_and}{} (no sweep/sweep.json: the size of the grid is unknown)",
            plural(n, "sweep run", "sweep runs")
        ),
        (None, _) => outln!(
            "read {} (no sweep/results.jsonl: no sweep figures)",
            args.dir.join("run.json").display()
        ),
    }
    outln!("wrote {}", written.html.display());
    outln!("wrote {}", written.summary.display());
    outln!(
        "wrote {} as SVG and PNG in {}",
        plural(written.figures.len(), "figure", "figures"),
        written.dir.display()
    );
    if !written.removed.is_empty() {
        let names: Vec<String> = written
            .removed
            .iter()
            .filter_map(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .collect();
        outln!(
            "removed {} of the earlier report in {} that this one does not draw (scenes no \
             longer in the run, or a sweep no longer there): {}",
            plural(names.len(), "file", "files"),
            written.dir.display(),
            names.join(", ")
        );
    }
    if !written.clouds.is_empty() {
        outln!(
            "wrote {} (scene_*.ply, label = topic) in {}",
            plural(
                written.clouds.len(),
                "labelled point cloud",
                "labelled point clouds"
            ),
            written.dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
