//! Latent Dirichlet allocation by collapsed Gibbs sampling (Griffiths & Steyvers 2004), with
//! fold-in for unseen documents.
//!
//! The conditional distribution of one token's topic, all counts excluding that token
//! (DESIGN.md §5, thesis eq. 3.6):
//!
//! p(z_i = j | rest) ∝ (n_wj + β) / (n_j + Wβ) · (n_dj + α)
//!
//! (the document's own normaliser n_d + Tα is the same for every j and is dropped). The
//! estimates are phi_wj = (n_wj + β)/(n_j + Wβ) and theta_dj = (n_dj + α)/(n_d + Tα), averaged
//! over the states kept after burn-in, one every `sample_lag` sweeps.
//!
//! # Parallelism and reproducibility
//! The documents are cut into `chunks` runs of about equal token count; the cut depends on the
//! corpus and `chunks` only, never on the number of threads. In each sweep every chunk samples
//! against a snapshot of the word-topic counts taken at the start of the sweep plus its own
//! changes (approximate distributed LDA, Newman et al. 2009), with its own random stream derived
//! from (seed, sweep, chunk). The chunks' changes are integer deltas, so summing them is exact in
//! any order. The result is therefore a function of (corpus, parameters, seed) alone: bit-identical
//! on 1 thread, 2 threads or 64, and on every run. With `chunks = 1` the sampler is exact
//! sequential Gibbs; with more chunks a chunk does not see the other chunks' changes of the same
//! sweep, which Newman et al. found not to hurt perplexity when chunks are large, while it lets
//! `chunks` threads work at once. The first sweep ([`WARMUP_SWEEPS`]) always runs as one chunk,
//! so that the topics' symmetry is broken once rather than differently in every chunk. The
//! default ([`auto_chunks`]) keeps small corpora exact and gives large ones 16 chunks, enough
//! for 2–16 cores with balanced load.
//!
//! # Layout and sampler
//! A document's tokens are grouped by word (the LDA-C entries), so the word's row of the
//! word-major count table (T counts, padded to a multiple of eight) stays in cache over the
//! group. The sampler sums the T weights in blocks of eight, vectorised, and searches block,
//! then topic: a cumulative-sum sampler, whose running sums are computed as a vector computes
//! them (Hillis–Steele), so that for up to 64 topics the whole draw is a few vector
//! instructions with no branch (AVX2 intrinsics where the processor has them, the same floats
//! in plain Rust elsewhere: `lanes.rs`). The token is not taken out of the counts before its
//! draw: its own topic's weight is computed as it would be without it (one masked lane), and
//! the counts are written only when the token moves, so the many tokens that keep their topic
//! once the chain has settled write nothing and do not hold up the next token. For up to 64
//! topics a document's counts, the topic totals and the reciprocals 1/(n_j + Wβ) are fixed-size
//! arrays for the whole chunk (an AVX2 build of that code runs where the processor has it,
//! with bit-identical draws, so a seed gives the same model on every x86-64 machine);
//! reciprocals are kept for n_j and n_j − 1, so a token costs no division unless it moves.
//! A SparseLDA bucket kernel (Yao et al. 2009) was built and
//! measured no faster at T = 50 on the benchmark corpora — their word rows are not sparse
//! enough to repay the bookkeeping — so it was dropped.

mod infer;
mod lanes;
mod likelihood;
mod sampler;

pub use infer::{InferParams, Inference};
pub use likelihood::ln_gamma;

use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ldac::Document;

/// The largest number of topics: assignments are stored as `u16`.
pub const MAX_TOPICS: usize = u16::MAX as usize;
/// The most word × topic cells training allocates its tables for (2^28: the count table, the
/// averaged and final phi and each worker's tables come to well over 6 GiB at this size).
pub const MAX_TABLE_CELLS: usize = 1 << 28;

/// Parameters of LDA training.
#[derive(Debug, Clone, PartialEq)]
pub struct LdaParams {
    /// Number of topics T.
    pub topics: usize,
    /// Symmetric Dirichlet prior of the document-topic distributions.
    pub alpha: f64,
    /// Symmetric Dirichlet prior of the topic-word distributions.
    pub beta: f64,
    /// Total number of Gibbs sweeps, burn-in included.
    pub iterations: usize,
    /// Sweeps before the first state is kept for the estimates.
    pub burn_in: usize,
    /// After burn-in, every `sample_lag`-th state is kept.
    pub sample_lag: usize,
    /// Number of document chunks sampled in parallel (see the module documentation); `None`
    /// picks [`auto_chunks`] of the corpus's token count.
    pub chunks: Option<usize>,
    /// The log-likelihood is traced every `trace_every` sweeps (and after the last one).
    pub trace_every: usize,
    /// Vocabulary size W; `None` takes the largest word id in the corpus plus one.
    pub vocabulary: Option<usize>,
    /// Independent Gibbs chains; the one whose final state has the highest collapsed
    /// log-likelihood is kept (unsupervised model selection, see [`train`]).
    pub chains: usize,
}

impl LdaParams {
    /// Defaults for `topics` topics: alpha = beta = 0.05 (the thesis's good region), 1000
    /// sweeps of which 500 burn-in, lag 10, automatic chunks, the log-likelihood every 10
    /// sweeps, one chain.
    pub fn new(topics: usize) -> Self {
        Self {
            topics,
            alpha: 0.05,
            beta: 0.05,
            iterations: 1000,
            burn_in: 500,
            sample_lag: 10,
            chunks: None,
            trace_every: 10,
            vocabulary: None,
            chains: 1,
        }
    }

    /// Checks the parameters before any work.
    pub fn validate(&self) -> Result<(), LdaError> {
        if self.topics == 0 || self.topics > MAX_TOPICS {
            return Err(LdaError::Topics(self.topics));
        }
        check_prior("alpha", self.alpha)?;
        check_prior("beta", self.beta)?;
        if self.iterations == 0 {
            return Err(LdaError::ZeroParameter("iterations"));
        }
        if self.burn_in >= self.iterations {
            return Err(LdaError::BurnIn {
                burn_in: self.burn_in,
                iterations: self.iterations,
            });
        }
        for (name, v) in [
            ("sample_lag", self.sample_lag),
            ("chunks", self.chunks.unwrap_or(1)),
            ("trace_every", self.trace_every),
            ("chains", self.chains),
        ] {
            if v == 0 {
                return Err(LdaError::ZeroParameter(name));
            }
        }
        if self.vocabulary == Some(0) {
            return Err(LdaError::ZeroParameter("vocabulary"));
        }
        Ok(())
    }
}

/// Sweeps at the start of training that run as one chunk (exact Gibbs), whatever `chunks` is.
pub const WARMUP_SWEEPS: usize = 1;

/// Tokens per chunk below which splitting further costs more accuracy than it gains speed.
pub const TOKENS_PER_CHUNK: usize = 1 << 16;
/// The most chunks [`auto_chunks`] picks.
pub const MAX_AUTO_CHUNKS: usize = 16;

/// The automatic chunk count: one per [`TOKENS_PER_CHUNK`] tokens, rounded down to a power of
/// two (so that 2, 4, 8 or 16 threads get equal shares), between 1 and [`MAX_AUTO_CHUNKS`].
///
/// Small corpora get one chunk, i.e. exact Gibbs sampling: with few tokens per chunk the chunks
/// cannot agree on which topic is which early on, and the chain converges far more slowly
/// (measured: 120 documents of 300 tokens in 16 chunks reach 85 % recovery after 200 sweeps
/// where one chunk reaches 100 % after 60); small corpora are fast on one thread anyway.
pub fn auto_chunks(tokens: usize) -> usize {
    let per = (tokens / TOKENS_PER_CHUNK).clamp(1, MAX_AUTO_CHUNKS);
    1 << per.ilog2()
}

fn check_prior(name: &'static str, value: f64) -> Result<(), LdaError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(LdaError::Prior { name, value })
    }
}

/// An error of LDA training or fold-in.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LdaError {
    /// The number of topics is 0 or above [`MAX_TOPICS`].
    #[error("the number of topics must be between 1 and {MAX_TOPICS}, not {0}")]
    Topics(usize),
    /// A Dirichlet prior is not a positive finite number.
    #[error("{name} must be a positive finite number, not {value}")]
    Prior {
        /// `alpha` or `beta`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A count parameter that must be positive is 0.
    #[error("{0} must be at least 1")]
    ZeroParameter(&'static str),
    /// Burn-in leaves no sweep to keep.
    #[error("burn-in ({burn_in}) must be shorter than the iterations ({iterations})")]
    BurnIn {
        /// The burn-in given.
        burn_in: usize,
        /// The iterations given.
        iterations: usize,
    },
    /// The corpus has no tokens.
    #[error("the corpus has no tokens")]
    EmptyCorpus,
    /// A word id is outside the vocabulary.
    #[error("document {document} holds word {word}, outside the vocabulary of {vocabulary} words")]
    WordOutOfVocabulary {
        /// 0-based document index.
        document: usize,
        /// The word id.
        word: u32,
        /// The vocabulary size.
        vocabulary: usize,
    },
    /// The corpus has more tokens than the 32-bit counts hold.
    #[error("the corpus has {0} tokens; at most 2^31 - 1 are supported")]
    TooManyTokens(u64),
    /// The vocabulary and the topics need larger tables than [`MAX_TABLE_CELLS`]. Without a
    /// vocabulary size given, the size is the largest word id plus one, so a damaged id in the
    /// corpus is where this comes from; `largest_word` says where it is.
    #[error(
        "{vocabulary} words × {topics} topics need more than {MAX_TABLE_CELLS} table cells{}",
        largest_word.map_or(String::new(), |(d, w)| format!(
            " (the vocabulary size is taken from word {w} of document {d}, 0-based: give the \
             vocabulary size if that id is right)"
        ))
    )]
    TablesTooLarge {
        /// The vocabulary size.
        vocabulary: usize,
        /// The number of topics.
        topics: usize,
        /// When the size was taken from the corpus: the document (0-based) and the word id.
        largest_word: Option<(usize, u32)>,
    },
}

/// A trained model: what fold-in needs and what the model file stores.
#[derive(Debug, Clone, PartialEq)]
pub struct LdaModel {
    topics: usize,
    vocabulary: usize,
    alpha: f64,
    beta: f64,
    /// Word-major counts n_wj: row w holds the T counts of word w.
    word_topic: Vec<u32>,
    /// n_j, the number of tokens assigned to each topic.
    topic_totals: Vec<u32>,
}

/// Why a set of counts cannot form a model.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelShapeError {
    /// The topic or vocabulary count is zero or too large.
    #[error("{topics} topics over {vocabulary} words is not a valid shape")]
    Shape {
        /// Topics.
        topics: usize,
        /// Vocabulary size.
        vocabulary: usize,
    },
    /// A prior is not a positive finite number.
    #[error("the prior {0} is not a positive finite number")]
    Prior(&'static str),
    /// The count table has the wrong length.
    #[error("the word-topic table holds {found} counts, expected {expected}")]
    TableLength {
        /// Expected V·T.
        expected: usize,
        /// Found.
        found: usize,
    },
    /// The topic totals disagree with the word-topic table.
    #[error("topic {0}'s total disagrees with its word counts")]
    Totals(usize),
}

impl LdaModel {
    /// Builds a model from its parts, checking that they fit together.
    pub fn from_parts(
        topics: usize,
        vocabulary: usize,
        alpha: f64,
        beta: f64,
        word_topic: Vec<u32>,
        topic_totals: Vec<u32>,
    ) -> Result<Self, ModelShapeError> {
        if topics == 0 || topics > MAX_TOPICS || vocabulary == 0 {
            return Err(ModelShapeError::Shape { topics, vocabulary });
        }
        if !(alpha.is_finite() && alpha > 0.0) {
            return Err(ModelShapeError::Prior("alpha"));
        }
        if !(beta.is_finite() && beta > 0.0) {
            return Err(ModelShapeError::Prior("beta"));
        }
        let expected = vocabulary.checked_mul(topics);
        if expected != Some(word_topic.len()) || topic_totals.len() != topics {
            return Err(ModelShapeError::TableLength {
                expected: expected.unwrap_or(usize::MAX),
                found: word_topic.len(),
            });
        }
        let mut sums = vec![0u64; topics];
        for row in word_topic.chunks_exact(topics) {
            for (s, &n) in sums.iter_mut().zip(row) {
                *s += u64::from(n);
            }
        }
        if let Some(j) = (0..topics).find(|&j| sums[j] != u64::from(topic_totals[j])) {
            return Err(ModelShapeError::Totals(j));
        }
        Ok(Self {
            topics,
            vocabulary,
            alpha,
            beta,
            word_topic,
            topic_totals,
        })
    }

    /// Number of topics T.
    pub fn topics(&self) -> usize {
        self.topics
    }

    /// Vocabulary size W.
    pub fn vocabulary(&self) -> usize {
        self.vocabulary
    }

    /// The document-topic prior alpha.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The topic-word prior beta.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The word-major count table n_wj (row w holds T counts).
    pub fn word_topic(&self) -> &[u32] {
        &self.word_topic
    }

    /// The tokens per topic n_j.
    pub fn topic_totals(&self) -> &[u32] {
        &self.topic_totals
    }

    /// phi_wj = (n_wj + β)/(n_j + Wβ) of the stored state.
    pub fn phi(&self, word: usize, topic: usize) -> f64 {
        let n = f64::from(self.word_topic[word * self.topics + topic]);
        let nj = f64::from(self.topic_totals[topic]);
        (n + self.beta) / (nj + self.vocabulary as f64 * self.beta)
    }
}

/// One point of the log-likelihood trace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TracePoint {
    /// Sweeps done (0 is the initial state).
    pub iteration: usize,
    /// The collapsed log p(w, z) divided by the number of tokens (tomotopy's `ll_per_word`).
    pub log_likelihood_per_token: f64,
}

/// The result of training: the model, the per-document estimates and per-token topics.
#[derive(Debug, Clone, PartialEq)]
pub struct LdaFit {
    model: LdaModel,
    /// T×W, topic-major: row j is topic j's word distribution.
    phi: Vec<f64>,
    /// D×T.
    theta: Vec<f64>,
    layout: Layout,
    assignments: Vec<u16>,
    trace: Vec<TracePoint>,
    samples: usize,
    chunks: usize,
}

impl LdaFit {
    /// The number of chunks the documents were sampled in.
    pub fn chunks(&self) -> usize {
        self.chunks
    }

    /// The trained model (final state counts and hyper-parameters).
    pub fn model(&self) -> &LdaModel {
        &self.model
    }

    /// Consumes the fit, keeping the model.
    pub fn into_model(self) -> LdaModel {
        self.model
    }

    /// Number of documents.
    pub fn documents(&self) -> usize {
        self.layout.documents()
    }

    /// Number of tokens.
    pub fn tokens(&self) -> u64 {
        self.assignments.len() as u64
    }

    /// The averaged phi of topic `topic`: W probabilities summing to one.
    pub fn phi_row(&self, topic: usize) -> &[f64] {
        let w = self.model.vocabulary;
        &self.phi[topic * w..(topic + 1) * w]
    }

    /// The averaged theta of document `doc`: T probabilities summing to one.
    pub fn theta_row(&self, doc: usize) -> &[f64] {
        let t = self.model.topics;
        &self.theta[doc * t..(doc + 1) * t]
    }

    /// The whole averaged phi, topic-major (T rows of W).
    pub fn phi(&self) -> &[f64] {
        &self.phi
    }

    /// The whole averaged theta, document-major (D rows of T).
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// The most probable topic of each document (lowest index on ties).
    pub fn doc_topic(&self) -> Vec<usize> {
        self.theta
            .chunks_exact(self.model.topics)
            .map(argmax)
            .collect()
    }

    /// The final topic of each token of document `doc`, in the order of its (word, count)
    /// entries: `count` consecutive topics per entry.
    pub fn assignments(&self, doc: usize) -> &[u16] {
        &self.assignments[self.layout.token_range(doc)]
    }

    /// The final topic of every token, documents in order.
    pub fn all_assignments(&self) -> &[u16] {
        &self.assignments
    }

    /// (word, topic) for each token of document `doc`.
    pub fn token_topics(&self, doc: usize) -> impl Iterator<Item = (u32, u16)> + '_ {
        self.layout
            .doc_words(doc)
            .zip(self.assignments(doc).iter().copied())
    }

    /// The log-likelihood trace.
    pub fn trace(&self) -> &[TracePoint] {
        &self.trace
    }

    /// The collapsed log-likelihood per token of the final state.
    pub fn log_likelihood_per_token(&self) -> f64 {
        self.trace
            .last()
            .map_or(f64::NAN, |p| p.log_likelihood_per_token)
    }

    /// How many states were averaged into phi and theta.
    pub fn samples(&self) -> usize {
        self.samples
    }
}

/// Index of the largest value, the first on ties.
pub(crate) fn argmax(row: &[f64]) -> usize {
    let mut best = 0;
    for (j, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = j;
        }
    }
    best
}

/// The tokens of a corpus grouped by document and word.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Layout {
    /// Offsets into `words`/`counts` per document (D + 1).
    group_start: Vec<usize>,
    words: Vec<u32>,
    counts: Vec<u32>,
    /// Offsets into the token arrays per document (D + 1).
    token_start: Vec<usize>,
}

impl Layout {
    /// Lays out `docs`, checking every word against the vocabulary.
    pub(crate) fn new(docs: &[Document], vocabulary: usize) -> Result<Self, LdaError> {
        let groups: usize = docs.iter().map(Document::distinct_words).sum();
        let mut layout = Self {
            group_start: Vec::with_capacity(docs.len() + 1),
            words: Vec::with_capacity(groups),
            counts: Vec::with_capacity(groups),
            token_start: Vec::with_capacity(docs.len() + 1),
        };
        let mut tokens: u64 = 0;
        layout.group_start.push(0);
        layout.token_start.push(0);
        for (d, doc) in docs.iter().enumerate() {
            for &(w, c) in doc.entries() {
                if w as usize >= vocabulary {
                    return Err(LdaError::WordOutOfVocabulary {
                        document: d,
                        word: w,
                        vocabulary,
                    });
                }
                layout.words.push(w);
                layout.counts.push(c);
                tokens += u64::from(c);
            }
            if tokens > i32::MAX as u64 {
                return Err(LdaError::TooManyTokens(tokens));
            }
            layout.group_start.push(layout.words.len());
            layout.token_start.push(tokens as usize);
        }
        Ok(layout)
    }

    pub(crate) fn documents(&self) -> usize {
        self.token_start.len() - 1
    }

    pub(crate) fn tokens(&self) -> usize {
        self.token_start.last().copied().unwrap_or(0)
    }

    pub(crate) fn token_range(&self, doc: usize) -> std::ops::Range<usize> {
        self.token_start[doc]..self.token_start[doc + 1]
    }

    pub(crate) fn doc_length(&self, doc: usize) -> u32 {
        (self.token_start[doc + 1] - self.token_start[doc]) as u32
    }

    /// The (word, count) groups of a document.
    pub(crate) fn groups(&self, doc: usize) -> impl Iterator<Item = (u32, u32)> + '_ {
        let r = self.group_start[doc]..self.group_start[doc + 1];
        self.words[r.clone()]
            .iter()
            .copied()
            .zip(self.counts[r].iter().copied())
    }

    /// The word of each token of a document.
    pub(crate) fn doc_words(&self, doc: usize) -> impl Iterator<Item = u32> + '_ {
        self.groups(doc)
            .flat_map(|(w, c)| std::iter::repeat_n(w, c as usize))
    }

    /// Cuts the documents into at most `chunks` runs of about equal token count; returns the
    /// first document of each run and the end (`documents()`).
    pub(crate) fn chunk_bounds(&self, chunks: usize) -> Vec<usize> {
        let d = self.documents();
        let total = self.tokens() as u128;
        let chunks = chunks.min(d).max(1) as u128;
        let mut bounds = vec![0];
        let mut doc = 0;
        for c in 1..chunks {
            let target = total * c / chunks;
            while doc < d && (self.token_start[doc] as u128) < target {
                doc += 1;
            }
            if doc > *bounds.last().unwrap_or(&0) && doc < d {
                bounds.push(doc);
            }
        }
        bounds.push(d);
        bounds
    }
}

/// A 64-bit mixer (the SplitMix64 finaliser) used to derive independent stream seeds.
fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The random stream of (seed, domain, a, b): independent of thread scheduling by construction.
pub(crate) fn stream(seed: u64, domain: u64, a: u64, b: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(mix(mix(mix(mix(seed) ^ domain) ^ a) ^ b))
}

/// A uniform f32 in [0, 1) from the top 24 bits of a 64-bit draw.
#[inline]
pub(crate) fn uniform(rng: &mut Xoshiro256PlusPlus) -> f32 {
    (rng.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
}

/// A uniform index below `n` (n ≤ 2^32) by Lemire's multiply-shift; the bias is below 2^-32.
#[inline]
pub(crate) fn below(rng: &mut Xoshiro256PlusPlus, n: usize) -> usize {
    ((u64::from(rng.next_u32()) * n as u64) >> 32) as usize
}

const DOMAIN_INIT: u64 = 1;
const DOMAIN_SWEEP: u64 = 2;
pub(crate) const DOMAIN_FOLD_IN: u64 = 3;
const DOMAIN_CHAIN: u64 = 4;

/// The seed of chain `chain` of a run seeded with `seed`: chain 0 is the run's own seed, so one
/// chain gives what a single-chain run gives.
pub fn chain_seed(seed: u64, chain: usize) -> u64 {
    if chain == 0 {
        seed
    } else {
        mix(mix(seed ^ DOMAIN_CHAIN) ^ chain as u64)
    }
}

/// Trains LDA on `docs` by collapsed Gibbs sampling on the current rayon thread pool. The
/// result depends only on `docs`, `params` and `seed` (see the module documentation).
///
/// With `params.chains` > 1, that many independent chains run (chain `c` seeded with
/// [`chain_seed`]`(seed, c)`) and the one whose final state has the highest collapsed
/// log-likelihood log p(w, z) is returned (ties to the lower chain). This uses no labels. On
/// the simulated corpus two (82 segments, thesis defaults, 20 seeds) the final log-likelihood
/// per token correlates with the accuracy at r = 0.94, and keeping the best of 4 chains raised
/// the mean accuracy over seeds 1–5 from 83.2 % to 87.1 % (learner/RESULTS.md).
pub fn train(docs: &[Document], params: &LdaParams, seed: u64) -> Result<LdaFit, LdaError> {
    params.validate()?;
    if params.chains == 1 {
        return train_chain(docs, params, seed);
    }
    // Reduced as the chains finish, so no more fits are held at once than the pool runs
    // (not all of them); the pick is a maximum over a total order, so the result does not
    // depend on the order rayon combines them in.
    let best = (0..params.chains)
        .into_par_iter()
        .map(|c| train_chain(docs, params, chain_seed(seed, c)).map(|fit| (c, fit)))
        .try_reduce_with(|a, b| Ok(if beats(&b, &a) { b } else { a }))
        .transpose()?;
    best.map(|(_, fit)| fit)
        .ok_or(LdaError::ZeroParameter("chains"))
}

/// Whether chain `a` is more likely than chain `b`: a higher final log-likelihood, a number
/// over a NaN, and on a tie the lower chain.
fn beats(a: &(usize, LdaFit), b: &(usize, LdaFit)) -> bool {
    let (la, lb) = (
        a.1.log_likelihood_per_token(),
        b.1.log_likelihood_per_token(),
    );
    match (la.is_nan(), lb.is_nan()) {
        (false, true) => true,
        (true, false) => false,
        (true, true) => a.0 < b.0,
        (false, false) => la > lb || (la == lb && a.0 < b.0),
    }
}

/// One Gibbs chain of [`train`].
fn train_chain(docs: &[Document], params: &LdaParams, seed: u64) -> Result<LdaFit, LdaError> {
    let vocabulary = params.vocabulary.unwrap_or_else(|| {
        docs.iter()
            .map(Document::vocabulary_bound)
            .max()
            .unwrap_or(0)
            .max(1)
    });
    let cells = vocabulary.checked_mul(sampler::stride(params.topics));
    if cells.is_none_or(|c| c > MAX_TABLE_CELLS) {
        let largest_word = params.vocabulary.is_none().then(|| {
            docs.iter()
                .enumerate()
                .filter_map(|(d, doc)| doc.entries().last().map(|&(w, _)| (d, w)))
                .max_by_key(|&(d, w)| (w, std::cmp::Reverse(d)))
                .unwrap_or((0, 0))
        });
        return Err(LdaError::TablesTooLarge {
            vocabulary,
            topics: params.topics,
            largest_word,
        });
    }
    let layout = Layout::new(docs, vocabulary)?;
    if layout.tokens() == 0 {
        return Err(LdaError::EmptyCorpus);
    }
    let t = params.topics;
    let d = layout.documents();
    let mut state = sampler::State::new(&layout, vocabulary, t, params);

    // Uniformly random topics from one stream, so the start does not depend on the chunks.
    // (Drawing each token from the conditional given the tokens before it, as tomotopy starts,
    // was measured worse: 72 % dominant-topic recovery after 20 sweeps at T = 5 against 99.5 %,
    // both with one chunk.)
    let mut rng = stream(seed, DOMAIN_INIT, 0, 0);
    state.initialise(&layout, |n| below(&mut rng, n));

    let bounds = layout.chunk_bounds(
        params
            .chunks
            .unwrap_or_else(|| auto_chunks(layout.tokens())),
    );
    let mut workers = sampler::Workers::new(rayon::current_num_threads(), vocabulary, t);
    let mut trace = vec![TracePoint {
        iteration: 0,
        log_likelihood_per_token: state.log_likelihood_per_token(&layout),
    }];
    let mut phi_sum = vec![0.0f64; vocabulary * t];
    let mut theta_sum = vec![0.0f64; d * t];
    let mut samples = 0;
    let sequential = [0, d];
    for it in 0..params.iterations {
        // The first sweep runs as one chunk: from the random start, chunks sampled apart each
        // break the topics' symmetry their own way, and the chain can settle with topics
        // merged and split. Measured at T = 5, 100 sweeps, seeds 1-20 of the benchmark corpus:
        // 3 chains stuck in such a mode with 16 chunks from the start, 1 with this sweep (one
        // chunk throughout: 0 of seeds 1-20, 2 of seeds 21-40; tomotopy: 1 of seeds 1-20).
        let bounds = if it < WARMUP_SWEEPS {
            &sequential[..]
        } else {
            &bounds[..]
        };
        state.sweep(&layout, bounds, &mut workers, |chunk| {
            stream(seed, DOMAIN_SWEEP, it as u64, chunk as u64)
        });
        let done = it + 1;
        if it >= params.burn_in && (it - params.burn_in).is_multiple_of(params.sample_lag) {
            state.accumulate(&layout, &mut phi_sum, &mut theta_sum);
            samples += 1;
        }
        if done.is_multiple_of(params.trace_every) || done == params.iterations {
            trace.push(TracePoint {
                iteration: done,
                log_likelihood_per_token: state.log_likelihood_per_token(&layout),
            });
        }
    }

    let inv = 1.0 / samples as f64;
    // phi_sum is word-major like the counts; the fit exposes phi topic-major.
    let mut phi = vec![0.0f64; vocabulary * t];
    phi.par_chunks_mut(vocabulary)
        .enumerate()
        .for_each(|(j, row)| {
            for (w, p) in row.iter_mut().enumerate() {
                *p = phi_sum[w * t + j] * inv;
            }
        });
    theta_sum.iter_mut().for_each(|x| *x *= inv);
    let (word_topic, topic_totals, assignments) = state.into_parts();
    let model = LdaModel {
        topics: t,
        vocabulary,
        alpha: params.alpha,
        beta: params.beta,
        word_topic,
        topic_totals,
    };
    Ok(LdaFit {
        model,
        phi,
        theta: theta_sum,
        layout,
        assignments,
        trace,
        samples,
        chunks: bounds.len() - 1,
    })
}
