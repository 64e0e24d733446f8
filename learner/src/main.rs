//! `tiltscan-learn`: the learner's command line.

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use tiltscan_protocol::errln;

/// One module per subcommand; this file only dispatches.
mod cli {
    pub mod args;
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

/// The command line, with negative numbers let through to each flag's own check
/// ([`cli::args::negative_numbers_reach_their_flag`]).
fn command() -> clap::Command {
    cli::args::negative_numbers_reach_their_flag(Cli::command())
}

fn run() -> anyhow::Result<ExitCode> {
    let mut cmd = command();
    let matches = cmd.get_matches_mut();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.format(&mut cmd).exit());
    match cli.command {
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::any::TypeId;

    /// Every subcommand's path of names (`["sweep", "merge"]`) with its command.
    fn subcommands(
        cmd: &clap::Command,
        path: Vec<String>,
        out: &mut Vec<(Vec<String>, clap::Command)>,
    ) {
        for sub in cmd.get_subcommands() {
            let mut p = path.clone();
            p.push(sub.get_name().to_owned());
            out.push((p.clone(), sub.clone()));
            subcommands(sub, p, out);
        }
    }

    /// `--alpha -1`, `--planes -1`, `--crop-box -1,...`: every numeric flag of every subcommand
    /// takes a negative number to its own check (a range message naming the flag), never
    /// "unexpected argument '-1'".
    #[test]
    fn every_numeric_flag_takes_a_negative_number_to_its_check() {
        let numeric = [
            TypeId::of::<usize>(),
            TypeId::of::<u64>(),
            TypeId::of::<u8>(),
            TypeId::of::<f64>(),
            TypeId::of::<tiltscan_learner::sweep::Shard>(),
            TypeId::of::<cli::args::CropBox>(),
        ];
        let mut all = Vec::new();
        subcommands(&command(), Vec::new(), &mut all);
        let mut checked = Vec::new();
        for (path, sub) in &all {
            for arg in sub.get_arguments() {
                let kind = arg.get_value_parser().type_id();
                let Some(long) = arg.get_long() else { continue };
                if !numeric.iter().any(|t| kind == *t) {
                    continue;
                }
                let value = match long {
                    "crop-box" => "-1,-1,-2,1,1,-1",
                    "shard" => "-1/8",
                    _ => "-1",
                };
                let flag = format!("--{long}");
                let mut argv = vec!["tiltscan-learn".to_owned()];
                argv.extend(path.iter().cloned());
                argv.extend([flag.clone(), value.to_owned()]);
                if let Err(e) = command().try_get_matches_from(&argv) {
                    assert_ne!(
                        e.kind(),
                        clap::error::ErrorKind::UnknownArgument,
                        "{argv:?}: {e}"
                    );
                    if e.kind() == clap::error::ErrorKind::ValueValidation {
                        assert!(e.to_string().contains(&flag), "{argv:?}: {e}");
                    }
                }
                checked.push(format!("{} {flag}", path.join(" ")));
            }
        }
        // Not vacuous: the flags of segment, features, lda, infer, hclust, run, sweep, classify.
        assert!(checked.len() >= 40, "{checked:?}");
        for flag in [
            "segment --crop-box",
            "lda --alpha",
            "sweep --shard",
            "features --type",
        ] {
            assert!(checked.iter().any(|c| c == flag), "{flag}: {checked:?}");
        }
    }

    /// The documented `--crop-box xmin,ymin,zmin,xmax,ymax,zmax` with negative values, with or
    /// without `=`; a count given a negative number says it cannot be negative.
    #[test]
    fn the_crop_box_takes_negative_values_and_counts_refuse_them_by_name() {
        for argv in [
            &[
                "tiltscan-learn",
                "segment",
                "x.pcd",
                "--crop-box=-1,-1,-2,1,1,-1",
            ][..],
            &[
                "tiltscan-learn",
                "segment",
                "x.pcd",
                "--crop-box",
                "-1,-1,-2,1,1,-1",
            ],
        ] {
            let cli =
                Cli::from_arg_matches(&command().try_get_matches_from(argv).unwrap()).unwrap();
            let Command::Segment(args) = cli.command else {
                panic!("{argv:?}")
            };
            assert_eq!(
                args.options.crop_box,
                Some(cli::args::CropBox {
                    min: [-1.0, -1.0, -2.0],
                    max: [1.0, 1.0, -1.0]
                }),
                "{argv:?}"
            );
        }
        // --min-range alone: the missing --max-range is not shown as 1.8e308.
        let cli = Cli::from_arg_matches(
            &command()
                .try_get_matches_from(["tiltscan-learn", "segment", "x.pcd", "--min-range", "-1"])
                .unwrap(),
        )
        .unwrap();
        let Command::Segment(args) = cli.command else {
            panic!("segment")
        };
        let e = args.options.scene_params().unwrap_err().to_string();
        assert_eq!(e, "--min-range -1: give a distance of 0 m or more");
        let e = command()
            .try_get_matches_from(["tiltscan-learn", "lda", "--input", "b", "--topics", "-1"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("invalid value '-1' for '--topics <TOPICS>': cannot be negative"),
            "{e}"
        );
    }
}
