//! `tiltscan-learn lda`: trains LDA on an LDA-C corpus.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context as _;
use serde::Serialize;
use tiltscan_learner::evaluate::{Label, write_labels};
use tiltscan_learner::lda::{self, LdaParams, TracePoint};
use tiltscan_learner::ldac;
use tiltscan_learner::model::{CorpusReference, ModelFile, TrainingRecord, VocabularyRef};
use tiltscan_protocol::outln;

use super::args::plural;

/// Arguments of `lda`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The corpus, one LDA-C document per line.
    #[arg(long)]
    input: PathBuf,
    /// Number of topics T.
    #[arg(long)]
    topics: usize,
    /// Symmetric document-topic prior.
    #[arg(long, default_value_t = 0.05)]
    alpha: f64,
    /// Symmetric topic-word prior.
    #[arg(long, default_value_t = 0.05)]
    beta: f64,
    /// Gibbs sweeps, burn-in included.
    #[arg(long, default_value_t = 1000)]
    iterations: usize,
    /// Sweeps before states are averaged into phi and theta [default: iterations / 2].
    #[arg(long)]
    burn_in: Option<usize>,
    /// After burn-in, every N-th state is averaged.
    #[arg(long, default_value_t = 10)]
    sample_lag: usize,
    /// Document chunks sampled in parallel; results depend on this, never on --threads
    /// [default: one per 65,536 tokens, rounded down to a power of two, 1 to 16; 1 is exact
    /// sequential Gibbs sampling; the first sweep always runs as one chunk].
    #[arg(long)]
    chunks: Option<usize>,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Independent Gibbs chains; the one whose final state is most likely is kept. The
    /// tokens/s printed counts the tokens sampled by every chain.
    #[arg(long, default_value_t = 1)]
    chains: usize,
    /// Vocabulary size W [default: the size of the vocabulary.txt beside the input, else the
    /// largest word id plus one].
    #[arg(long)]
    vocabulary: Option<usize>,
    /// Trace the log-likelihood every N sweeps.
    #[arg(long, default_value_t = 10)]
    trace_every: usize,
    /// Save the trained model here, with the vocabulary's fingerprint and the feature
    /// parameters when a vocabulary.txt (as `features --out` writes) is beside the input.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write each document's most probable topic here, one per line.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Report<'a> {
    input: &'a std::path::Path,
    documents: usize,
    tokens: u64,
    vocabulary: usize,
    topics: usize,
    alpha: f64,
    beta: f64,
    iterations: usize,
    burn_in: usize,
    sample_lag: usize,
    chunks: usize,
    threads: usize,
    seed: u64,
    samples: usize,
    /// Independent Gibbs chains trained (the most likely kept).
    chains: usize,
    seconds: f64,
    /// Process CPU time (user + system) spent training, where /proc tells it.
    cpu_seconds: Option<f64>,
    /// Tokens sampled per second over all chains: tokens × iterations × chains / seconds.
    tokens_per_second: f64,
    /// The fingerprint of the vocabulary beside the input, when there is one.
    vocabulary_fingerprint: Option<&'a str>,
    /// The collapsed log p(w, z) per token of the final state (tomotopy's `ll_per_word`).
    log_likelihood_per_token: f64,
    trace: &'a [TracePoint],
    doc_topic: &'a [usize],
    peak_rss_bytes: Option<u64>,
}

/// Runs `lda`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let docs = ldac::read_file(&args.input)?;
    let reference = CorpusReference::beside(&args.input)?;
    let vocabulary = match (&reference, args.vocabulary) {
        (Some(r), Some(asked)) if asked != r.vocabulary.size => anyhow::bail!(
            "--vocabulary {asked} disagrees with the {} words of the vocabulary beside {}",
            r.vocabulary.size,
            args.input.display()
        ),
        (Some(r), _) => Some(r.vocabulary.size),
        (None, asked) => asked,
    };
    let params = LdaParams {
        topics: args.topics,
        alpha: args.alpha,
        beta: args.beta,
        iterations: args.iterations,
        burn_in: args.burn_in.unwrap_or(args.iterations / 2),
        sample_lag: args.sample_lag,
        chunks: args.chunks,
        trace_every: args.trace_every,
        vocabulary,
        chains: args.chains,
    };
    params.validate()?;
    let threads = threads(args.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")?;
    let start = Instant::now();
    let cpu_start = cpu_seconds();
    let fit = pool
        .install(|| lda::train(&docs, &params, args.seed))
        .with_context(|| format!("{}", args.input.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(cpu_start).map(|(end, start)| end - start);
    let doc_topic = fit.doc_topic();
    let model = fit.model();
    if let Some(out) = &args.out {
        let (vocabulary, features) = match &reference {
            Some(r) => (r.vocabulary.clone(), r.features.clone()),
            None => (
                VocabularyRef {
                    size: model.vocabulary(),
                    fingerprint: None,
                },
                BTreeMap::new(),
            ),
        };
        let file = ModelFile {
            model: model.clone(),
            vocabulary,
            features,
            training: TrainingRecord {
                iterations: params.iterations,
                burn_in: params.burn_in,
                sample_lag: params.sample_lag,
                chunks: fit.chunks(),
                seed: args.seed,
                documents: fit.documents(),
                tokens: fit.tokens(),
                log_likelihood_per_token: fit.log_likelihood_per_token(),
            },
        };
        file.save(out)?;
    }
    if let Some(path) = &args.labels {
        let labels: Vec<Label> = doc_topic.iter().map(|&t| Label::from(t)).collect();
        write_labels(path, &labels)?;
    }
    let report = Report {
        input: &args.input,
        documents: fit.documents(),
        tokens: fit.tokens(),
        vocabulary: model.vocabulary(),
        topics: model.topics(),
        alpha: params.alpha,
        beta: params.beta,
        iterations: params.iterations,
        burn_in: params.burn_in,
        sample_lag: params.sample_lag,
        chunks: fit.chunks(),
        threads,
        seed: args.seed,
        samples: fit.samples(),
        chains: params.chains,
        seconds,
        cpu_seconds: cpu,
        tokens_per_second: tokens_per_second(
            fit.tokens(),
            params.iterations,
            params.chains,
            seconds,
        ),
        vocabulary_fingerprint: reference
            .as_ref()
            .and_then(|r| r.vocabulary.fingerprint.as_deref()),
        log_likelihood_per_token: fit.log_likelihood_per_token(),
        trace: fit.trace(),
        doc_topic: &doc_topic,
        peak_rss_bytes: peak_rss_bytes(),
    };
    if args.json {
        outln!("{}", serde_json::to_string(&report)?);
    } else {
        outln!(
            "{}, {}, {}, {} (alpha {}, beta {})",
            plural(report.documents, "document", "documents"),
            plural(
                usize::try_from(report.tokens).unwrap_or(usize::MAX),
                "token",
                "tokens"
            ),
            plural(report.vocabulary, "word", "words"),
            plural(report.topics, "topic", "topics"),
            report.alpha,
            report.beta
        );
        outln!(
            "{}{} in {:.2} s on {} ({}): {:.2} M tokens/s",
            plural(report.iterations, "sweep", "sweeps"),
            match report.chains {
                1 => String::new(),
                n => format!(" of {n} chains"),
            },
            seconds,
            plural(threads, "thread", "threads"),
            plural(report.chunks, "chunk", "chunks"),
            report.tokens_per_second / 1e6
        );
        outln!(
            "log-likelihood per token {:.6} (collapsed log p(w, z)); {} averaged",
            report.log_likelihood_per_token,
            plural(report.samples, "state", "states")
        );
        let topics: Vec<String> = doc_topic.iter().map(usize::to_string).collect();
        outln!("doc_topic {}", topics.join(" "));
    }
    Ok(ExitCode::SUCCESS)
}

/// The sampling throughput: every chain sweeps every token `iterations` times.
fn tokens_per_second(tokens: u64, iterations: usize, chains: usize, seconds: f64) -> f64 {
    tokens as f64 * iterations as f64 * chains as f64 / seconds
}

/// The thread count asked for, or every core.
pub fn threads(asked: Option<usize>) -> usize {
    asked
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
        .max(1)
}

/// The process's CPU time so far (user + system, /proc/self/stat fields 14 and 15, in the
/// kernel's USER_HZ ticks, which Linux fixes at 100 per second for user space).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is parenthesised and may hold spaces: count after it.
    let after = stat.rsplit_once(')')?.1;
    let mut fields = after.split_whitespace().skip(11);
    let user: f64 = fields.next()?.parse().ok()?;
    let system: f64 = fields.next()?.parse().ok()?;
    Some((user + system) / 100.0)
}

/// The process's peak resident set (VmHWM), where /proc tells it.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
