//! Fold-in: topics of unseen documents sampled against a trained model's fixed word-topic counts.
//!
//! Only the new document's topic counts change: p(z_i = j | rest) ∝ phi_wj · (n_dj + α) with
//! phi_wj = (n_wj + β)/(n_j + Wβ) of the trained state. Documents are independent, each with its
//! own random stream derived from (seed, document index), so the result does not depend on the
//! number of threads.

use rayon::prelude::*;

use super::sampler::{BLOCK, draw, stride};
use super::{DOMAIN_FOLD_IN, Layout, LdaError, LdaModel, argmax, below, stream, uniform};
use crate::ldac::Document;

/// Parameters of fold-in.
#[derive(Debug, Clone, PartialEq)]
pub struct InferParams {
    /// Total sweeps per document, burn-in included.
    pub iterations: usize,
    /// Sweeps before theta is averaged.
    pub burn_in: usize,
    /// After burn-in, every `sample_lag`-th state is averaged.
    pub sample_lag: usize,
}

impl Default for InferParams {
    /// 100 sweeps, 50 of them burn-in, every state after burn-in averaged.
    fn default() -> Self {
        Self {
            iterations: 100,
            burn_in: 50,
            sample_lag: 1,
        }
    }
}

impl InferParams {
    /// Checks the parameters before any work.
    pub fn validate(&self) -> Result<(), LdaError> {
        if self.iterations == 0 {
            return Err(LdaError::ZeroParameter("iterations"));
        }
        if self.burn_in >= self.iterations {
            return Err(LdaError::BurnIn {
                burn_in: self.burn_in,
                iterations: self.iterations,
            });
        }
        if self.sample_lag == 0 {
            return Err(LdaError::ZeroParameter("sample_lag"));
        }
        Ok(())
    }
}

/// Fold-in results: theta and the final per-token topics of each document.
#[derive(Debug, Clone, PartialEq)]
pub struct Inference {
    topics: usize,
    theta: Vec<f64>,
    layout: Layout,
    assignments: Vec<u16>,
}

impl Inference {
    /// Number of documents.
    pub fn documents(&self) -> usize {
        self.layout.documents()
    }

    /// The averaged theta of document `doc`.
    pub fn theta_row(&self, doc: usize) -> &[f64] {
        &self.theta[doc * self.topics..(doc + 1) * self.topics]
    }

    /// The most probable topic of each document (lowest index on ties).
    pub fn doc_topic(&self) -> Vec<usize> {
        self.theta.chunks_exact(self.topics).map(argmax).collect()
    }

    /// The final topic of each token of `doc`, in the order of its (word, count) entries.
    pub fn assignments(&self, doc: usize) -> &[u16] {
        &self.assignments[self.layout.token_range(doc)]
    }

    /// (word, topic) for each token of `doc`.
    pub fn token_topics(&self, doc: usize) -> impl Iterator<Item = (u32, u16)> + '_ {
        self.layout
            .doc_words(doc)
            .zip(self.assignments(doc).iter().copied())
    }
}

impl LdaModel {
    /// Folds `docs` in against this model; deterministic for a given `seed`.
    pub fn infer(
        &self,
        docs: &[Document],
        params: &InferParams,
        seed: u64,
    ) -> Result<Inference, LdaError> {
        params.validate()?;
        let layout = Layout::new(docs, self.vocabulary)?;
        let t = self.topics;
        let w_beta = self.vocabulary as f64 * self.beta;
        let inv: Vec<f64> = self
            .topic_totals
            .iter()
            .map(|&n| 1.0 / (f64::from(n) + w_beta))
            .collect();
        // phi in f32, word-major and padded with zeros to whole blocks, as `draw` needs.
        let stride = stride(t);
        let phi: Vec<f32> = self
            .word_topic
            .chunks_exact(t)
            .flat_map(|row| {
                row.iter()
                    .zip(&inv)
                    .map(|(&n, &i)| ((f64::from(n) + self.beta) * i) as f32)
                    .chain(std::iter::repeat_n(0.0, stride - t))
            })
            .collect();
        let per_doc: Vec<(Vec<f64>, Vec<u16>)> = (0..layout.documents())
            .into_par_iter()
            .map(|doc| fold_in(self, &layout, &phi, doc, params, seed))
            .collect();
        let mut theta = Vec::with_capacity(layout.documents() * t);
        let mut assignments = Vec::with_capacity(layout.tokens());
        for (th, z) in per_doc {
            theta.extend_from_slice(&th);
            assignments.extend_from_slice(&z);
        }
        Ok(Inference {
            topics: t,
            theta,
            layout,
            assignments,
        })
    }
}

fn fold_in(
    model: &LdaModel,
    layout: &Layout,
    phi: &[f32],
    doc: usize,
    params: &InferParams,
    seed: u64,
) -> (Vec<f64>, Vec<u16>) {
    let t = model.topics;
    let alpha = model.alpha as f32;
    let mut rng = stream(seed, DOMAIN_FOLD_IN, doc as u64, 0);
    let words: Vec<u32> = layout.doc_words(doc).collect();
    let mut z: Vec<u16> = words.iter().map(|_| below(&mut rng, t) as u16).collect();
    // Padded like phi; the padding stays zero.
    let mut nd = vec![0u32; stride(t)];
    for &k in &z {
        nd[usize::from(k)] += 1;
    }
    let mut theta = vec![0.0f64; t];
    let mut samples = 0usize;
    let mut bsum = vec![0.0f32; t.div_ceil(BLOCK)];
    let t_alpha = t as f64 * model.alpha;
    let len = words.len() as f64;
    for it in 0..params.iterations {
        for (zt, &w) in z.iter_mut().zip(&words) {
            let old = usize::from(*zt);
            nd[old] -= 1;
            let row = &phi[w as usize * nd.len()..(w as usize + 1) * nd.len()];
            let nd_now = &nd;
            let new = draw::<0>(&mut bsum, t, uniform(&mut rng), |j| {
                row[j] * (nd_now[j] as f32 + alpha)
            });
            nd[new] += 1;
            *zt = new as u16;
        }
        if it >= params.burn_in && (it - params.burn_in).is_multiple_of(params.sample_lag) {
            for j in 0..t {
                theta[j] += (f64::from(nd[j]) + model.alpha) / (len + t_alpha);
            }
            samples += 1;
        }
    }
    let inv = 1.0 / samples as f64;
    theta.iter_mut().for_each(|x| *x *= inv);
    (theta, z)
}
