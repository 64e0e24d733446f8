//! `tiltscan-learn infer`: folds unseen documents into a trained model.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use serde::Serialize;
use tiltscan_learner::evaluate::{Label, write_labels};
use tiltscan_learner::lda::InferParams;
use tiltscan_learner::ldac;
use tiltscan_learner::model::{CorpusReference, ModelFile};
use tiltscan_protocol::{errln, outln};

use super::args::plural;

/// Arguments of `infer`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A model saved by `lda --out`.
    #[arg(long)]
    model: PathBuf,
    /// The documents, one LDA-C document per line. When a vocabulary.txt is beside them, it
    /// must be the model's (same words under the same ids, same feature parameters).
    #[arg(long)]
    input: PathBuf,
    /// Fold-in sweeps per document, burn-in included.
    #[arg(long, default_value_t = 100)]
    iterations: usize,
    /// Sweeps before theta is averaged [default: iterations / 2].
    #[arg(long)]
    burn_in: Option<usize>,
    /// After burn-in, every N-th state is averaged.
    #[arg(long, default_value_t = 1)]
    sample_lag: usize,
    /// Worker threads [default: all cores]; results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write each document's most probable topic here, one per line.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Include every token's (word, topic) in the JSON output (so only with --json).
    #[arg(long, requires = "json")]
    tokens: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Report {
    documents: usize,
    topics: usize,
    doc_topic: Vec<usize>,
    theta: Vec<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    token_topics: Option<Vec<Vec<(u32, u16)>>>,
}

/// Runs `infer`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let file = ModelFile::load(&args.model)?;
    let docs = ldac::read_file(&args.input)?;
    match CorpusReference::beside(&args.input)? {
        Some(r) => file
            .check_corpus(&r.vocabulary, &r.features)
            .with_context(|| {
                format!(
                    "{} does not fit the model {}",
                    args.input.display(),
                    args.model.display()
                )
            })?,
        None => errln!(
            "note: no vocabulary.txt beside {}: its word ids are taken to be the model's",
            args.input.display()
        ),
    }
    let params = InferParams {
        iterations: args.iterations,
        burn_in: args.burn_in.unwrap_or(args.iterations / 2),
        sample_lag: args.sample_lag,
    };
    params.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(super::lda::threads(args.threads))
        .build()
        .context("cannot start the worker threads")?;
    let inference = pool
        .install(|| file.model.infer(&docs, &params, args.seed))
        .with_context(|| format!("{} against {}", args.input.display(), args.model.display()))?;
    let doc_topic = inference.doc_topic();
    if let Some(path) = &args.labels {
        let labels: Vec<Label> = doc_topic.iter().map(|&t| Label::from(t)).collect();
        write_labels(path, &labels)?;
    }
    let n = inference.documents();
    if args.json {
        let report = Report {
            documents: n,
            topics: file.model.topics(),
            theta: (0..n).map(|d| inference.theta_row(d).to_vec()).collect(),
            token_topics: args.tokens.then(|| {
                (0..n)
                    .map(|d| inference.token_topics(d).collect())
                    .collect()
            }),
            doc_topic,
        };
        outln!("{}", serde_json::to_string(&report)?);
    } else {
        outln!(
            "{} folded into {}",
            plural(n, "document", "documents"),
            plural(file.model.topics(), "topic", "topics")
        );
        let topics: Vec<String> = doc_topic.iter().map(usize::to_string).collect();
        outln!("doc_topic {}", topics.join(" "));
    }
    Ok(ExitCode::SUCCESS)
}
