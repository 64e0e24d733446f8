//! `tiltscan-learn`: the learner's command line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tiltscan_protocol::errln;

/// One module per subcommand; this file only dispatches.
mod cli {
    pub mod classify;
    pub mod features;
    pub mod hclust;
    pub mod infer;
    pub mod inspect;
    pub mod lda;
    pub mod report;
    pub mod run;
    pub mod score;
    pub mod segment;
    pub mod sweep;
}

/// Learns object classes from saved tiltscan corpora without labels.
#[derive(Parser, Debug)]
#[command(
    name = "tiltscan-learn",
    version,
    about,
    after_help = "Start with `run CORPUS --classes K --out DIR`; `sweep` runs the thesis's \
                  parameter grid overnight; `report DIR` draws a run (and its sweep)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The whole method on a corpus: segments, features, LDA, the baseline, scores, report.
    Run(cli::run::Args),
    /// The thesis's parameter grid over a corpus (resumable, sharded); `sweep merge` joins
    /// shards.
    Sweep(cli::sweep::Args),
    /// Labels unseen scans with a model that `run` trained.
    Classify(cli::classify::Args),
    /// Show what a corpus, scene file or point-cloud file holds.
    ///
    /// For a corpus folder (or a folder of .scan files) or a scene file: how many scenes and
    /// how many of them are incomplete (not closed, or torn: where reading stopped), scans,
    /// points and the values dropped (no echo, dazzled), the pitch range, the bounding box and
    /// the sensor origins; scenes without a single scan are named. For a point-cloud file: its
    /// format, points, fields, scan lines (range images), bounding box and sensor origins.
    /// With --json, the same as one JSON object, whose `kind` says which PATH was.
    Inspect(cli::inspect::Args),
    /// Remove background planes and print the segments.
    Segment(cli::segment::Args),
    /// Write bags of spin-image words for every segment.
    Features(cli::features::Args),
    /// Trains LDA by collapsed Gibbs sampling on an LDA-C corpus.
    Lda(cli::lda::Args),
    /// Folds unseen LDA-C documents into a trained model.
    Infer(cli::infer::Args),
    /// Clusters LDA-C documents hierarchically on 1 − histogram intersection.
    Hclust(cli::hclust::Args),
    /// Scores predicted labels against true labels.
    Score(cli::score::Args),
    /// Writes report.html, summary.json and SVG/PNG figures for a run folder.
    Report(cli::report::Args),
}

fn run() -> anyhow::Result<ExitCode> {
    match Cli::parse().command {
        Command::Run(args) => cli::run::run(&args),
        Command::Sweep(args) => cli::sweep::run(&args),
        Command::Classify(args) => cli::classify::run(&args),
        Command::Inspect(args) => cli::inspect::run(&args),
        Command::Segment(args) => cli::segment::run(&args),
        Command::Features(args) => cli::features::run(&args),
        Command::Lda(args) => cli::lda::run(&args),
        Command::Infer(args) => cli::infer::run(&args),
        Command::Hclust(args) => cli::hclust::run(&args),
        Command::Score(args) => cli::score::run(&args),
        Command::Report(args) => cli::report::run(&args),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(err) => {
            errln!(
                "tiltscan-learn: {}",
                tiltscan_protocol::error_line(err.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}
