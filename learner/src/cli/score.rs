//! `tiltscan-learn score`: predicted labels against the truth.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use serde::Serialize;
use tiltscan_learner::evaluate::{
    self, Label, PREDICTED_COLUMNS, Score, TRUE_COLUMNS, read_label_column,
};
use tiltscan_protocol::outln;

/// Arguments of `score`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Predicted labels: one per line (as `lda --labels` and `hclust --labels` write them), or
    /// CSV with a header naming its columns, `doc` and `label` (or `lda_topic`, as in the
    /// segments.csv `run` writes).
    #[arg(long)]
    pred: PathBuf,
    /// True labels, in the same forms; in CSV the `label` or the `truth` column, so the
    /// segments.csv `run` writes gives its segments' truth (its empty cells, segments mostly
    /// background, are left out of the score, and the count said).
    #[arg(long)]
    truth: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// `score --json`: the scores, and the documents left out for want of a true label.
#[derive(Serialize)]
struct Report<'a> {
    #[serde(flatten)]
    score: &'a Score<Label>,
    /// Documents whose true label is empty, not scored.
    unlabelled: usize,
}

/// Runs `score`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let pred = read_label_column(&args.pred, PREDICTED_COLUMNS)?;
    let truth = read_label_column(&args.truth, TRUE_COLUMNS)?;
    let against = || format!("{} against {}", args.pred.display(), args.truth.display());
    if pred.len() != truth.len() {
        return Err(anyhow::Error::from(evaluate::ScoreError::Lengths {
            predicted: pred.len(),
            truth: truth.len(),
        })
        .context(against()));
    }
    // Documents without a true label (a segment mostly background) are not scored.
    let unlabelled = truth.iter().filter(|t| t.is_none()).count();
    let mut scored = (Vec::new(), Vec::new());
    for (doc, (p, t)) in pred.into_iter().zip(truth).enumerate() {
        let Some(t) = t else { continue };
        let p = p.with_context(|| {
            format!(
                "{}: document {doc} has an empty label (every document with a true label \
                 needs a predicted one)",
                args.pred.display()
            )
        })?;
        scored.0.push(p);
        scored.1.push(t);
    }
    let s = evaluate::score(&scored.0, &scored.1).with_context(against)?;
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&Report {
                score: &s,
                unlabelled
            })?
        );
        return Ok(ExitCode::SUCCESS);
    }
    if unlabelled > 0 {
        outln!(
            "{unlabelled} {} without a true label in {} (an empty cell: a segment mostly \
             background) left out",
            if unlabelled == 1 {
                "document"
            } else {
                "documents"
            },
            args.truth.display()
        );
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
