//! `tiltscan-learn report`: the HTML report, figures and summary of a run folder.

use std::path::PathBuf;
use std::process::ExitCode;

use tiltscan_learner::report;

/// Arguments of `report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The run folder: `run.json` from `tiltscan-learn run`, and `sweep/results.jsonl` if a
    /// sweep wrote one (a line of an unknown method, or a second line for one run, is refused
    /// with its line number).
    dir: PathBuf,
    /// Where to write the report [default: DIR/report].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `report`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("report"));
    let written = report::write(&args.dir, &out)?;
    match written.sweep_rows {
        Some(n) => println!(
            "read {} and {n} sweep runs",
            args.dir.join("run.json").display()
        ),
        None => println!(
            "read {} (no sweep/results.jsonl: no sweep figures)",
            args.dir.join("run.json").display()
        ),
    }
    println!("wrote {}", written.html.display());
    println!("wrote {}", written.summary.display());
    println!(
        "wrote {} figures as SVG and PNG in {}",
        written.figures.len(),
        written.dir.display()
    );
    if !written.clouds.is_empty() {
        println!(
            "wrote {} labelled point clouds (scene_*.ply, label = topic) in {}",
            written.clouds.len(),
            written.dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
