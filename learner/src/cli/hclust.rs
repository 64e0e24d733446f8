//! `tiltscan-learn hclust`: the hierarchical-clustering baseline.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use serde::Serialize;
use tiltscan_learner::evaluate::{Label, write_labels};
use tiltscan_learner::hclust::{self, Linkage};
use tiltscan_learner::ldac;
use tiltscan_protocol::outln;

use super::args::plural;

/// The linkage names on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum LinkageArg {
    /// The closest pair of documents.
    Single,
    /// The mean over all pairs.
    Average,
    /// The farthest pair.
    Complete,
}

/// Arguments of `hclust`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The corpus, one LDA-C document per line.
    #[arg(long)]
    input: PathBuf,
    /// How cluster distances follow from document distances.
    #[arg(long, value_enum)]
    linkage: LinkageArg,
    /// Number of clusters K to cut the dendrogram into.
    #[arg(long)]
    clusters: usize,
    /// Write each document's cluster here, one per line.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Report<'a> {
    documents: usize,
    clusters: usize,
    linkage: &'a str,
    labels: &'a [usize],
}

/// Runs `hclust`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let docs = ldac::read_file(&args.input)?;
    let (linkage, name) = match args.linkage {
        LinkageArg::Single => (Linkage::Single, "single"),
        LinkageArg::Average => (Linkage::Average, "average"),
        LinkageArg::Complete => (Linkage::Complete, "complete"),
    };
    let labels = hclust::cluster(&docs, linkage, args.clusters)
        .with_context(|| format!("{}", args.input.display()))?;
    if let Some(path) = &args.labels {
        let l: Vec<Label> = labels.iter().map(|&c| Label::from(c)).collect();
        write_labels(path, &l)?;
    }
    if args.json {
        let report = Report {
            documents: docs.len(),
            clusters: args.clusters,
            linkage: name,
            labels: &labels,
        };
        outln!("{}", serde_json::to_string(&report)?);
    } else {
        outln!(
            "{} in {} ({name} linkage)",
            plural(docs.len(), "document", "documents"),
            plural(args.clusters, "cluster", "clusters")
        );
        let l: Vec<String> = labels.iter().map(usize::to_string).collect();
        outln!("labels {}", l.join(" "));
    }
    Ok(ExitCode::SUCCESS)
}
