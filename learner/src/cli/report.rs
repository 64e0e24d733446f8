//! `tiltscan-learn report`: the HTML report, figures and summary of a run folder.

use std::path::PathBuf;
use std::process::ExitCode;

use tiltscan_learner::report;
use tiltscan_protocol::{errln, outln};

/// Arguments of `report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The run folder: `run.json` from `tiltscan-learn run`, and `sweep/results.jsonl` if a
    /// sweep wrote one (a line of an unknown method, or a second line for one run, is refused
    /// with its line number; a last line cut off by a kill or a full disk is left out with a
    /// warning), with `sweep/sweep.json`, whose grid says how many runs the sweep has in all:
    /// the report of an unfinished one says "N of M runs".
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
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("report"));
    let written = report::write(&args.dir, &out)?;
    if let Some((results, line)) = &written.dropped_line {
        errln!(
            "warning: {}: line {line} is cut off (the sweep was stopped while writing it): left \
             out; starting the sweep again does its run again",
            results.display()
        );
    }
    let run_json = args.dir.join("run.json");
    let (of, all) = match written.sweep_shard {
        Some(shard) => (
            format!("of shard {shard}'s"),
            format!("all of shard {shard}"),
        ),
        None => ("of".to_owned(), "the whole grid".to_owned()),
    };
    match (written.sweep_rows, written.sweep_grid_runs) {
        (Some(n), Some(m)) if n < m => outln!(
            "read {} and {n} {of} {m} sweep runs: the sweep is unfinished, so its figures and \
             statistics cover only the runs done (run the sweep again to resume it)",
            run_json.display()
        ),
        (Some(n), Some(m)) => outln!(
            "read {} and {n} {of} {m} sweep runs ({all})",
            run_json.display()
        ),
        (Some(n), None) => outln!(
            "read {} and {n} sweep runs (no sweep/sweep.json: the size of the grid is unknown)",
            run_json.display()
        ),
        (None, _) => outln!(
            "read {} (no sweep/results.jsonl: no sweep figures)",
            args.dir.join("run.json").display()
        ),
    }
    outln!("wrote {}", written.html.display());
    outln!("wrote {}", written.summary.display());
    outln!(
        "wrote {} figures as SVG and PNG in {}",
        written.figures.len(),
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
            "removed {} files of the earlier report in {} that this one does not draw (scenes \
             no longer in the run, or a sweep no longer there): {}",
            names.len(),
            written.dir.display(),
            names.join(", ")
        );
    }
    if !written.clouds.is_empty() {
        outln!(
            "wrote {} labelled point clouds (scene_*.ply, label = topic) in {}",
            written.clouds.len(),
            written.dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
