//! `tiltscan-learn score`: predicted labels against the truth.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use tiltscan_learner::evaluate::{self, read_labels};
use tiltscan_protocol::outln;

/// Arguments of `score`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Predicted labels: one per line, or CSV with the header `doc,label`.
    #[arg(long)]
    pred: PathBuf,
    /// True labels, in the same form.
    #[arg(long)]
    truth: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `score`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let pred = read_labels(&args.pred)?;
    let truth = read_labels(&args.truth)?;
    let s = evaluate::score(&pred, &truth)
        .with_context(|| format!("{} against {}", args.pred.display(), args.truth.display()))?;
    if args.json {
        outln!("{}", serde_json::to_string(&s)?);
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "{:.2} % correct ({} of {}) after matching clusters to classes",
        s.percent_correct,
        s.correct,
        s.total
    );
    outln!(
        "{:.2} % purity (each cluster taken as its most frequent class)",
        s.purity
    );
    outln!("adjusted Rand index {:.4}", s.adjusted_rand_index);
    outln!(
        "normalised mutual information {:.4} (arithmetic mean of the entropies)",
        s.normalized_mutual_information
    );
    for (cluster, class) in &s.matching {
        match class {
            Some(c) => outln!("cluster {cluster} -> class {c}"),
            None => outln!("cluster {cluster} -> unmatched (counted wrong)"),
        }
    }
    let width = s
        .clusters
        .iter()
        .chain(&s.classes)
        .map(|l| l.to_string().len())
        .chain(s.confusion.iter().flatten().map(|n| n.to_string().len()))
        .max()
        .unwrap_or(1)
        .max("cluster".len());
    // One write per table row: a write (and flush) per cell is a system call per cell.
    let row = |first: String, cells: Vec<String>| {
        let mut line = format!("{first:>width$}");
        for cell in cells {
            line.push_str(&format!(" {cell:>width$}"));
        }
        line
    };
    outln!(
        "{}",
        row(
            "cluster".into(),
            s.classes.iter().map(ToString::to_string).collect()
        )
    );
    for (cluster, counts) in s.clusters.iter().zip(&s.confusion) {
        outln!(
            "{}",
            row(
                cluster.to_string(),
                counts.iter().map(ToString::to_string).collect()
            )
        );
    }
    Ok(ExitCode::SUCCESS)
}
