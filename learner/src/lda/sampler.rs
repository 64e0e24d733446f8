//! The Gibbs state and the chunked parallel sweep.

use std::sync::{Mutex, PoisonError};

use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
use super::lanes::{Avx2, Avx512};
use super::lanes::{Lanes, Portable};
use super::likelihood::collapsed_log_likelihood;
use super::{Layout, LdaParams, uniform};

/// Weights are summed in blocks of this many topics so that sampling searches blocks first.
pub(crate) const BLOCK: usize = 8;

/// The Gibbs state: per-token topics and the three count tables.
pub(crate) struct State {
    topics: usize,
    /// Row length of the word-topic table: T rounded up to whole blocks, the padding zero.
    stride: usize,
    vocabulary: usize,
    alpha: f64,
    beta: f64,
    z: Vec<u16>,
    /// Document-major n_dj (D rows of T).
    ndk: Vec<u32>,
    /// Word-major n_wj (W rows of `stride`).
    nwk: Vec<u32>,
    nk: Vec<u32>,
    doc_lengths: Vec<u32>,
}

impl State {
    pub(crate) fn new(layout: &Layout, vocabulary: usize, topics: usize, p: &LdaParams) -> Self {
        let d = layout.documents();
        let stride = stride(topics);
        Self {
            topics,
            stride,
            vocabulary,
            alpha: p.alpha,
            beta: p.beta,
            z: vec![0; layout.tokens()],
            ndk: vec![0; d * topics],
            nwk: vec![0; vocabulary * stride],
            nk: vec![0; topics],
            doc_lengths: (0..d).map(|doc| layout.doc_length(doc)).collect(),
        }
    }

    /// Gives every token the topic `draw(T)` and counts.
    pub(crate) fn initialise(&mut self, layout: &Layout, mut draw: impl FnMut(usize) -> usize) {
        let t = self.topics;
        let mut pos = 0;
        for doc in 0..layout.documents() {
            for (w, c) in layout.groups(doc) {
                for _ in 0..c {
                    let k = draw(t);
                    self.z[pos] = k as u16;
                    self.ndk[doc * t + k] += 1;
                    self.nwk[w as usize * self.stride + k] += 1;
                    self.nk[k] += 1;
                    pos += 1;
                }
            }
        }
    }

    /// One sweep over all tokens: the chunks between `bounds` run in parallel, each against the
    /// counts at the start of the sweep plus its own changes, with the stream `rng_for(chunk)`.
    pub(crate) fn sweep(
        &mut self,
        layout: &Layout,
        bounds: &[usize],
        workers: &mut Workers,
        rng_for: impl Fn(usize) -> Xoshiro256PlusPlus + Sync,
    ) {
        let t = self.topics;
        let consts = Consts {
            topics: t,
            stride: self.stride,
            alpha: self.alpha as f32,
            beta: self.beta as f32,
            w_beta: (self.vocabulary as f64 * self.beta) as f32,
        };
        let mut pieces = Vec::with_capacity(bounds.len().saturating_sub(1));
        let mut z_rest: &mut [u16] = &mut self.z;
        let mut nd_rest: &mut [u32] = &mut self.ndk;
        for (c, pair) in bounds.windows(2).enumerate() {
            let (d0, d1) = (pair[0], pair[1]);
            let ntok = layout.token_range(d1 - 1).end - layout.token_range(d0).start;
            let (zc, zr) = std::mem::take(&mut z_rest).split_at_mut(ntok);
            z_rest = zr;
            let (nc, nr) = std::mem::take(&mut nd_rest).split_at_mut((d1 - d0) * t);
            nd_rest = nr;
            pieces.push((c, d0..d1, zc, nc));
        }
        let snapshot = Snapshot {
            nwk: &self.nwk,
            nk: &self.nk,
        };
        let slots = &workers.slots;
        #[cfg(test)]
        let path = workers.path;
        pieces.into_par_iter().for_each(|(c, docs, z, nd)| {
            // A slot per pool thread: uncontended, and which thread takes which chunk does not
            // matter because a chunk's result depends only on the snapshot and its stream.
            let i = rayon::current_thread_index().unwrap_or(0) % slots.len();
            let mut worker = slots[i].lock().unwrap_or_else(PoisonError::into_inner);
            let mut rng = rng_for(c);
            worker.sweep_chunk(
                layout,
                docs,
                z,
                nd,
                snapshot,
                &consts,
                &mut rng,
                #[cfg(test)]
                path,
            );
        });
        for slot in &mut workers.slots {
            let worker = slot.get_mut().unwrap_or_else(PoisonError::into_inner);
            if !worker.dirty {
                continue;
            }
            for (n, d) in self.nwk.iter_mut().zip(worker.delta.iter_mut()) {
                *n = n.wrapping_add_signed(*d);
                *d = 0;
            }
            for (n, d) in self.nk.iter_mut().zip(worker.delta_nk.iter_mut()) {
                *n = n.wrapping_add_signed(*d);
                *d = 0;
            }
            worker.dirty = false;
        }
    }

    /// Adds the current state's phi (word-major) and theta to the running sums.
    pub(crate) fn accumulate(&self, layout: &Layout, phi_sum: &mut [f64], theta_sum: &mut [f64]) {
        let t = self.topics;
        let w_beta = self.vocabulary as f64 * self.beta;
        let inv_nk: Vec<f64> = self
            .nk
            .iter()
            .map(|&n| 1.0 / (f64::from(n) + w_beta))
            .collect();
        let beta = self.beta;
        phi_sum
            .par_chunks_mut(t)
            .zip(self.nwk.par_chunks(self.stride))
            .for_each(|(acc, row)| {
                for j in 0..t {
                    acc[j] += (f64::from(row[j]) + beta) * inv_nk[j];
                }
            });
        let alpha = self.alpha;
        let t_alpha = t as f64 * alpha;
        theta_sum
            .par_chunks_mut(t)
            .zip(self.ndk.par_chunks(t))
            .enumerate()
            .for_each(|(d, (acc, row))| {
                let inv = 1.0 / (f64::from(layout.doc_length(d)) + t_alpha);
                for j in 0..t {
                    acc[j] += (f64::from(row[j]) + alpha) * inv;
                }
            });
    }

    pub(crate) fn log_likelihood_per_token(&self, layout: &Layout) -> f64 {
        collapsed_log_likelihood(
            &self.nwk,
            &self.nk,
            &self.ndk,
            &self.doc_lengths,
            self.vocabulary,
            self.alpha,
            self.beta,
        ) / layout.tokens() as f64
    }

    /// (word-topic counts without padding, topic totals, per-token topics).
    pub(crate) fn into_parts(self) -> (Vec<u32>, Vec<u32>, Vec<u16>) {
        let t = self.topics;
        let nwk = self
            .nwk
            .chunks_exact(self.stride)
            .flat_map(|row| row[..t].iter().copied())
            .collect();
        (nwk, self.nk, self.z)
    }
}

#[derive(Clone, Copy)]
struct Snapshot<'a> {
    nwk: &'a [u32],
    nk: &'a [u32],
}

pub(crate) struct Consts {
    pub(crate) topics: usize,
    pub(crate) stride: usize,
    pub(crate) alpha: f32,
    pub(crate) beta: f32,
    pub(crate) w_beta: f32,
}

/// Scratch space of the pool's threads, reused across sweeps.
pub(crate) struct Workers {
    slots: Vec<Mutex<Worker>>,
    /// Which sampler to use (tests check that they agree).
    #[cfg(test)]
    path: Path,
}

/// The samplers of a sweep: the fixed-block ones in the processor's best build (what training
/// uses), the fixed-block ones in the baseline build, or the general kernel.
#[cfg(test)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Path {
    Best,
    /// The AVX2 build even where AVX-512 is there (the baseline build without AVX2).
    Avx2,
    Portable,
    General,
}

impl Workers {
    pub(crate) fn new(threads: usize, vocabulary: usize, topics: usize) -> Self {
        let slots = (0..threads.max(1))
            .map(|_| Mutex::new(Worker::new(vocabulary * stride(topics), topics)))
            .collect();
        Self {
            slots,
            #[cfg(test)]
            path: Path::Best,
        }
    }
}

struct Worker {
    /// The snapshot plus the current chunk's changes.
    working: Vec<u32>,
    nk: Vec<u32>,
    /// The changes of every chunk this worker sampled in the current sweep.
    delta: Vec<i32>,
    delta_nk: Vec<i32>,
    dirty: bool,
    kernel: Kernel,
}

impl Worker {
    fn new(cells: usize, topics: usize) -> Self {
        Self {
            working: vec![0; cells],
            nk: vec![0; topics],
            delta: vec![0; cells],
            delta_nk: vec![0; topics],
            dirty: false,
            kernel: Kernel::new(topics),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn sweep_chunk(
        &mut self,
        layout: &Layout,
        docs: std::ops::Range<usize>,
        z: &mut [u16],
        nd_all: &mut [u32],
        snapshot: Snapshot<'_>,
        k: &Consts,
        rng: &mut Xoshiro256PlusPlus,
        #[cfg(test)] path: Path,
    ) {
        // After a chunk of this sweep, `record_changes` has already put the snapshot back.
        if !self.dirty {
            self.working.copy_from_slice(snapshot.nwk);
            self.nk.copy_from_slice(snapshot.nk);
        }
        self.dirty = true;
        let Self {
            working,
            nk,
            delta,
            delta_nk,
            kernel,
            ..
        } = self;
        let counts = ChunkCounts {
            snapshot,
            working,
            nk,
            delta,
            delta_nk,
        };
        let args = (kernel, counts, layout, docs, z, nd_all, k, rng);
        #[cfg(test)]
        match path {
            Path::Best => run_chunk_any(args),
            Path::Avx2 => run_chunk_no_avx512(args),
            Path::Portable => run_chunk_portable(args),
            Path::General => run_chunk::<0>(args),
        }
        #[cfg(not(test))]
        run_chunk_any(args);
    }
}

/// A worker's counts while it samples a chunk.
struct ChunkCounts<'a> {
    snapshot: Snapshot<'a>,
    working: &'a mut [u32],
    nk: &'a mut [u32],
    delta: &'a mut [i32],
    delta_nk: &'a mut [i32],
}

/// What [`run_chunk`] works on: the kernel, the counts, the chunk's documents, their topics and
/// topic counts, the constants and the chunk's random stream.
type ChunkArgs<'a, 'b> = (
    &'a mut Kernel,
    ChunkCounts<'b>,
    &'a Layout,
    std::ops::Range<usize>,
    &'a mut [u16],
    &'a mut [u32],
    &'a Consts,
    &'a mut Xoshiro256PlusPlus,
);

/// Samples one chunk; `NB` is the number of blocks per row, or 0 for "read it from the kernel".
#[inline(never)]
fn run_chunk<const NB: usize>(args: ChunkArgs<'_, '_>) {
    let (kernel, c, layout, docs, z, nd_all, k, rng) = args;
    let t = k.topics;
    let blocks = k.stride / BLOCK;
    kernel.begin_chunk(c.nk, k);
    let (rows, _) = c.working.as_chunks_mut::<BLOCK>();
    let mut pos = 0;
    for (local, doc) in docs.enumerate() {
        let nd = &mut nd_all[local * t..(local + 1) * t];
        kernel.begin_doc(nd, k);
        for (w, count) in layout.groups(doc) {
            let base = w as usize * blocks;
            let row = &mut rows[base..base + blocks];
            for zt in &mut z[pos..pos + count as usize] {
                *zt =
                    kernel.resample::<NB>(row, nd, c.nk, usize::from(*zt), k, uniform(rng)) as u16;
            }
            pos += count as usize;
        }
    }
    record_changes(c);
}

/// Samples one chunk with the fixed-block sampler for up to 64 topics, the general kernel
/// above, in the best build of the same code the processor runs. Rust never fuses a multiply
/// and an add on its own, so every build computes the same floats and draws the same topics (a
/// test runs each where it can):
///
/// - with AVX-512: the AVX2 block operations, built with AVX-512 enabled, which gives the
///   compiler 32 vector registers and mask registers (measured 4 % faster at T = 50 and 6 % at
///   T = 5 than the AVX2 build, 100 sweeps);
/// - with AVX2: the AVX2 build (eight lanes per instruction where the baseline has four:
///   measured 15 % faster at T = 50);
/// - otherwise the baseline build.
fn run_chunk_any(args: ChunkArgs<'_, '_>) {
    #[cfg(target_arch = "x86_64")]
    if let Some(lanes) = Avx512::new() {
        #[allow(unsafe_code)]
        // SAFETY: the only requirement of a `target_feature` function is that the processor
        // has the features, which `Avx512::new` checked.
        unsafe {
            return run_chunk_avx512(lanes, args);
        }
    }
    run_chunk_no_avx512(args);
}

/// [`run_chunk_any`] where the processor has no AVX-512.
fn run_chunk_no_avx512(args: ChunkArgs<'_, '_>) {
    #[cfg(target_arch = "x86_64")]
    if let Some(lanes) = Avx2::new() {
        #[allow(unsafe_code)]
        // SAFETY: as above, checked by `Avx2::new`.
        unsafe {
            return run_chunk_avx2(lanes, args);
        }
    }
    run_chunk_portable(args);
}

/// [`run_chunk_any`] in the baseline instruction set.
fn run_chunk_portable(args: ChunkArgs<'_, '_>) {
    dispatch_fixed!(Portable, args, run_chunk_fixed_portable);
}

/// [`run_chunk_any`] with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_chunk_avx2(lanes: Avx2, args: ChunkArgs<'_, '_>) {
    dispatch_fixed!(lanes, args, run_chunk_fixed_avx2);
}

/// [`run_chunk_any`] with AVX-512 enabled (the AVX2 block operations).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512vl,avx512bw,avx512dq")]
fn run_chunk_avx512(lanes: Avx512, args: ChunkArgs<'_, '_>) {
    dispatch_fixed!(lanes.avx2(), args, run_chunk_fixed_avx512);
}

/// Calls the fixed-block sampler `f::<NB>` for the rows' block count, the general kernel for
/// more than 8 blocks.
macro_rules! dispatch_fixed {
    ($lanes:expr, $args:ident, $f:ident) => {
        match $args.6.stride / BLOCK {
            1 => $f::<1>($lanes, $args),
            2 => $f::<2>($lanes, $args),
            3 => $f::<3>($lanes, $args),
            4 => $f::<4>($lanes, $args),
            5 => $f::<5>($lanes, $args),
            6 => $f::<6>($lanes, $args),
            7 => $f::<7>($lanes, $args),
            8 => $f::<8>($lanes, $args),
            _ => run_chunk::<0>($args),
        }
    };
}
use dispatch_fixed;

#[inline(never)]
fn run_chunk_fixed_portable<const NB: usize>(lanes: Portable, args: ChunkArgs<'_, '_>) {
    run_chunk_fixed::<NB, _>(lanes, args);
}

#[cfg(target_arch = "x86_64")]
#[inline(never)]
#[target_feature(enable = "avx2")]
fn run_chunk_fixed_avx2<const NB: usize>(lanes: Avx2, args: ChunkArgs<'_, '_>) {
    run_chunk_fixed::<NB, _>(lanes, args);
}

#[cfg(target_arch = "x86_64")]
#[inline(never)]
#[target_feature(enable = "avx2,avx512f,avx512vl,avx512bw,avx512dq")]
fn run_chunk_fixed_avx512<const NB: usize>(lanes: Avx2, args: ChunkArgs<'_, '_>) {
    run_chunk_fixed::<NB, _>(lanes, args);
}

/// Adds a chunk's changes to its worker's deltas, as one pass over the tables rather than a
/// write per moved token: the delta row of a token's word is rarely in cache, the working row
/// always is. The same pass resets the working counts to the snapshot for the worker's next
/// chunk, which saves that chunk a copy of the whole table.
fn record_changes(c: ChunkCounts<'_>) {
    for ((d, w), &s) in c
        .delta
        .iter_mut()
        .zip(c.working.iter_mut())
        .zip(c.snapshot.nwk)
    {
        *d += *w as i32 - s as i32;
        *w = s;
    }
    for ((d, w), &s) in c
        .delta_nk
        .iter_mut()
        .zip(c.nk.iter_mut())
        .zip(c.snapshot.nk)
    {
        *d += *w as i32 - s as i32;
        *w = s;
    }
}

/// [`run_chunk`] for a fixed number of blocks `NB` (T ≤ 8·NB, the row padded to exactly `NB`
/// blocks): a document's counts, the topic totals, the factors of [`Kernel`] and the token's
/// weights are fixed-size arrays on the stack (in registers, for one block) for the whole chunk
/// or document, instead of behind the kernel's vectors, which the compiler must reload after
/// every store through a row; the loops over blocks have a constant trip count. The arithmetic
/// is [`Kernel::resample`]'s, in the same order, so the draws are the same (a test checks it).
///
/// The draw is branch-free up to the move: the block sums come out of one transposing pass
/// over the blocks as a vector, their running sums out of three vector adds, and both the block
/// and the topic in it are found by a compare and a bit scan (see [`search`] for the rule).
/// A token's work then hangs on the previous token's only through a move, and the processor
/// overlaps consecutive tokens; with a loop over the blocks, each token waited on a chain of
/// dependent adds and a mispredicted exit.
#[inline(always)]
fn run_chunk_fixed<const NB: usize, L: Lanes>(lanes: L, args: ChunkArgs<'_, '_>) {
    let (_, c, layout, docs, z, nd_all, k, rng) = args;
    let t = k.topics;
    debug_assert_eq!(k.stride, NB * BLOCK);
    let mut f = Fixed::<NB>::new(c.nk, k);
    let mut r = rng.clone();
    let (rows, _) = c.working.as_chunks_mut::<BLOCK>();
    let (rows, _) = rows.as_chunks_mut::<NB>();
    let mut pos = 0;
    for (local, doc) in docs.enumerate() {
        let nd_out = &mut nd_all[local * t..(local + 1) * t];
        f.begin_doc(nd_out, k);
        for (w, count) in layout.groups(doc) {
            let row = &mut rows[w as usize];
            for zt in &mut z[pos..pos + count as usize] {
                let old = usize::from(*zt);
                let ob = old / BLOCK;
                let mut weights = [[0.0f32; BLOCK]; NB];
                for b in 0..NB {
                    weights[b] = lanes.weights(&row[b], &f.coef[b], k.beta);
                }
                weights[ob] = f.own_weights(lanes, row, old, k);
                let u01 = uniform(&mut r);
                let (b, rest) = if NB == 1 {
                    (0, u01 * lanes.sum(&weights[0]))
                } else {
                    let cum = lanes.prefix(&lanes.sums(&weights));
                    let target = u01 * cum[NB - 1];
                    let b = lanes.above(&cum, target).min(NB - 1);
                    // As a vector and a lookup: a branch on b = 0 was mispredicted.
                    (b, lanes.rest(&cum, target)[b])
                };
                let new = (b * BLOCK + lanes.first_above(&weights[b], rest)).min(t - 1);
                if new != old {
                    f.move_token(row, old, new, k);
                    *zt = new as u16;
                }
            }
            pos += count as usize;
        }
        nd_out.copy_from_slice(&f.nd.as_flattened()[..t]);
    }
    *rng = r;
    c.nk.copy_from_slice(&f.nk.as_flattened()[..t]);
    record_changes(c);
}

/// The state of [`run_chunk_fixed`]: the current document's topic counts, the topic totals and
/// the factors of [`Kernel`], as fixed-size arrays.
struct Fixed<const NB: usize> {
    nd: [[u32; BLOCK]; NB],
    nk: [[u32; BLOCK]; NB],
    inv: [[f32; BLOCK]; NB],
    inv_less: [[f32; BLOCK]; NB],
    /// Zero on the padding lanes, so they weigh nothing.
    coef: [[f32; BLOCK]; NB],
}

impl<const NB: usize> Fixed<NB> {
    #[inline(always)]
    fn new(nk_in: &[u32], k: &Consts) -> Self {
        let mut nk = [[0u32; BLOCK]; NB];
        nk.as_flattened_mut()[..nk_in.len()].copy_from_slice(nk_in);
        let (mut inv, mut inv_less) = ([[0.0f32; BLOCK]; NB], [[0.0f32; BLOCK]; NB]);
        let t = nk_in.len();
        reciprocals(
            &nk.as_flattened()[..t],
            &mut inv.as_flattened_mut()[..t],
            &mut inv_less.as_flattened_mut()[..t],
            k,
        );
        Self {
            nd: [[0; BLOCK]; NB],
            nk,
            inv,
            inv_less,
            coef: [[0.0; BLOCK]; NB],
        }
    }

    /// Takes a new document's topic counts.
    #[inline(always)]
    fn begin_doc(&mut self, nd: &[u32], k: &Consts) {
        self.nd = [[0; BLOCK]; NB];
        self.nd.as_flattened_mut()[..nd.len()].copy_from_slice(nd);
        self.coef = [[0.0; BLOCK]; NB];
        coefficients(nd, self.inv.as_flattened(), self.coef.as_flattened_mut(), k);
    }

    /// The weights of the block of topic `old` for a token of that topic, its own lane as if
    /// the token were out of the counts.
    #[inline(always)]
    fn own_weights<L: Lanes>(
        &self,
        lanes: L,
        row: &[[u32; BLOCK]; NB],
        old: usize,
        k: &Consts,
    ) -> [f32; BLOCK] {
        let (ob, ol) = (old / BLOCK, old % BLOCK);
        let less = ((self.nd[ob][ol] - 1) as f32 + k.alpha) * self.inv_less[ob][ol];
        lanes.own_weights(&row[ob], &self.coef[ob], ol as u32, less.to_bits(), k.beta)
    }

    /// Moves a token from topic `old` to `new` in the counts and the factors.
    #[inline(always)]
    fn move_token(&mut self, row: &mut [[u32; BLOCK]; NB], old: usize, new: usize, k: &Consts) {
        Factors {
            nd: self.nd.as_flattened_mut(),
            nk: self.nk.as_flattened_mut(),
            inv: self.inv.as_flattened_mut(),
            inv_less: self.inv_less.as_flattened_mut(),
            coef: self.coef.as_flattened_mut(),
        }
        .move_token(row.as_flattened_mut(), old, new, k);
    }
}

/// 1/(n_j + Wβ) and 1/(n_j − 1 + Wβ) of the topic totals `nk`.
#[inline(always)]
fn reciprocals(nk: &[u32], inv: &mut [f32], inv_less: &mut [f32], k: &Consts) {
    for ((inv, less), &n) in inv.iter_mut().zip(inv_less).zip(nk) {
        *inv = Kernel::reciprocal(n as i32, k);
        *less = Kernel::reciprocal(n as i32 - 1, k);
    }
}

/// coef_j = (n_dj + α)·inv_j of a document's topic counts `nd`.
#[inline(always)]
fn coefficients(nd: &[u32], inv: &[f32], coef: &mut [f32], k: &Consts) {
    for ((c, &n), &inv) in coef.iter_mut().zip(nd).zip(inv) {
        *c = (n as f32 + k.alpha) * inv;
    }
}

/// The counts and factors a move changes, flattened (topic j at index j), as both samplers
/// keep them.
struct Factors<'a> {
    nd: &'a mut [u32],
    nk: &'a mut [u32],
    inv: &'a mut [f32],
    inv_less: &'a mut [f32],
    coef: &'a mut [f32],
}

impl Factors<'_> {
    /// Moves a token from topic `old` to `new`: its word's row, its document's counts, the
    /// totals, and the reciprocals and coefficients of the two topics.
    #[inline(always)]
    fn move_token(self, row: &mut [u32], old: usize, new: usize, k: &Consts) {
        row[old] -= 1;
        row[new] += 1;
        self.nd[old] -= 1;
        self.nd[new] += 1;
        self.nk[old] -= 1;
        self.nk[new] += 1;
        self.inv[old] = self.inv_less[old];
        self.inv_less[old] = Kernel::reciprocal(self.nk[old] as i32 - 1, k);
        self.inv_less[new] = self.inv[new];
        self.inv[new] = Kernel::reciprocal(self.nk[new] as i32, k);
        self.coef[old] = (self.nd[old] as f32 + k.alpha) * self.inv[old];
        self.coef[new] = (self.nd[new] as f32 + k.alpha) * self.inv[new];
    }
}

/// The per-token step of collapsed Gibbs sampling, with the factors that change only at the
/// token's old and new topic kept up to date instead of recomputed: `inv_j = 1/(n_j + Wβ)` and
/// `coef_j = (n_dj + α)·inv_j`, so a weight costs one conversion, one add and one multiply.
/// `coef` is padded to whole blocks with zeros, so padded topics weigh nothing.
///
/// The token is not taken out of the counts before its draw: its own topic's weight is
/// computed as it would be without it (one lane of one block masked), and the counts and
/// factors are written only when the token moves. A token that keeps its topic — most of them
/// once the chain has settled — then writes nothing, so the next token's loads do not wait on
/// its stores, and the processor overlaps consecutive tokens (with remove-then-add, every
/// token's weights waited on the previous token's count updates: a chain of about 50 cycles).
/// The arithmetic is the same as removing first, so the draws are the same.
pub(crate) struct Kernel {
    inv: Vec<f32>,
    /// 1/(n_j − 1 + Wβ): what `inv` becomes when topic j loses a token, kept so that the
    /// weight of a token's own topic costs no division.
    inv_less: Vec<f32>,
    coef: Vec<[f32; BLOCK]>,
    /// The current token's weights, block by block.
    weights: Vec<[f32; BLOCK]>,
    bsum: Vec<f32>,
}

/// T rounded up to whole blocks.
pub(crate) fn stride(topics: usize) -> usize {
    topics.div_ceil(BLOCK) * BLOCK
}

impl Kernel {
    pub(crate) fn new(topics: usize) -> Self {
        let blocks = topics.div_ceil(BLOCK);
        Self {
            inv: vec![0.0; topics],
            inv_less: vec![0.0; topics],
            coef: vec![[0.0; BLOCK]; blocks],
            weights: vec![[0.0; BLOCK]; blocks],
            bsum: vec![0.0; blocks],
        }
    }

    /// 1/(n + Wβ), the one formula every reciprocal comes from (so kept and recomputed values
    /// are bit-identical).
    #[inline]
    fn reciprocal(n: i32, k: &Consts) -> f32 {
        1.0 / (n as f32 + k.w_beta)
    }

    /// Takes the topic totals of a new chunk.
    pub(crate) fn begin_chunk(&mut self, nk: &[u32], k: &Consts) {
        reciprocals(nk, &mut self.inv, &mut self.inv_less, k);
    }

    /// Takes the topic counts of a new document.
    pub(crate) fn begin_doc(&mut self, nd: &[u32], k: &Consts) {
        coefficients(nd, &self.inv, self.coef.as_flattened_mut(), k);
    }

    /// Draws a new topic for a token of topic `old` from p(z = j | rest) ∝ (n_wj + β)·(n_dj +
    /// α)/(n_j + Wβ), the counts without the token, with the uniform `u01`; moves the token in
    /// the counts (`row` is its word's n_w·, in blocks) if its topic changed; returns the topic.
    #[inline(always)]
    pub(crate) fn resample<const NB: usize>(
        &mut self,
        row: &mut [[u32; BLOCK]],
        nd: &mut [u32],
        nk: &mut [u32],
        old: usize,
        k: &Consts,
        u01: f32,
    ) -> usize {
        let nb = if NB == 0 { self.bsum.len() } else { NB };
        let (old_block, old_lane) = (old / BLOCK, old % BLOCK);
        // coef_old without the token: n_dj − 1 over n_j − 1.
        let less = ((nd[old] - 1) as f32 + k.alpha) * self.inv_less[old];
        let less_bits = less.to_bits();
        for (b, ((w, s), (r, c))) in self.weights[..nb]
            .iter_mut()
            .zip(&mut self.bsum[..nb])
            .zip(row[..nb].iter().zip(&self.coef[..nb]))
            .enumerate()
        {
            let skip = if b == old_block {
                old_lane as u32
            } else {
                BLOCK as u32
            };
            // Stored whole (a vector store), so the search's lane reads forward from it.
            *w = Portable.own_weights(r, c, skip, less_bits, k.beta);
            *s = Portable.sum(w);
        }
        let new = search(&mut self.bsum[..nb], k.topics, u01, |b| self.weights[b]);
        if new != old {
            Factors {
                nd,
                nk,
                inv: &mut self.inv,
                inv_less: &mut self.inv_less,
                coef: self.coef.as_flattened_mut(),
            }
            .move_token(row.as_flattened_mut(), old, new, k);
        }
        new
    }
}

/// The topic below `t` that the uniform `u01` picks, given the block sums in `cum` (replaced
/// by their running sums) and a way to recompute a block's weights. The rule, which every
/// sampler follows to the bit: the running sums of the block sums ([`running_sums`]); the
/// target `u01` times their last; the first block whose running sum exceeds the target (the
/// last block if rounding leaves none); in it, the first topic whose running sum within the
/// block ([`Lanes::prefix`]) exceeds what is left of the target (the block's last topic if
/// none; never past `t − 1`). The samplers' `weights` hands back a block their first pass
/// stored whole, whose lanes forward from that vector store (storing weights one by one and
/// reloading them as a vector would stall instead); fold-in's recomputes it.
#[inline(always)]
fn search(cum: &mut [f32], t: usize, u01: f32, weights: impl Fn(usize) -> [f32; BLOCK]) -> usize {
    running_sums(cum);
    let last = cum.len() - 1;
    let target = u01 * cum[last];
    let b = cum.iter().position(|&c| c > target).unwrap_or(last);
    let rest = if b == 0 { target } else { target - cum[b - 1] };
    (b * BLOCK + Portable.first_above(&weights(b), rest)).min(t - 1)
}

/// Running sums in place, as [`Lanes::prefix`] computes them for eight values (Hillis and
/// Steele: add the values 1, 2, 4, … places below), for any length; for eight or fewer values
/// the same floats as `prefix` of them padded with zeros.
fn running_sums(x: &mut [f32]) {
    let mut by = 1;
    while by < x.len() {
        // From the top down, so each lane still reads the previous step's value below it.
        for l in (by..x.len()).rev() {
            x[l] += x[l - by];
        }
        by *= 2;
    }
}

/// Draws a topic j < t with probability weight(j) / Σ weight, using the uniform `u01` in [0, 1);
/// `weight` must be defined, and zero, on the padding up to whole blocks.
///
/// Two passes without storing the weights: the first sums whole blocks of [`BLOCK`] in
/// registers (into `bsum`), the second recomputes the chosen block's running sums and finds the
/// first that exceeds the target. Storing weights one by one and reloading them as
/// vectors stalls on store-to-load forwarding (measured: the reload was the hottest instruction),
/// and recomputing eight weights is cheaper than that stall; the lane search is branch-free.
#[inline(always)]
pub(crate) fn draw<const NB: usize>(
    bsum: &mut [f32],
    t: usize,
    u01: f32,
    weight: impl Fn(usize) -> f32,
) -> usize {
    let nb = if NB == 0 { bsum.len() } else { NB };
    let bsum = &mut bsum[..nb];
    // A whole block in registers, summed as a tree: the compiler turns it into vector code.
    let block = |b: usize| -> [f32; BLOCK] { std::array::from_fn(|l| weight(b * BLOCK + l)) };
    for (b, s) in bsum.iter_mut().enumerate() {
        *s = Portable.sum(&block(b));
    }
    search(bsum, t, u01, block)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ldac::Document;

    #[test]
    fn conditional_of_a_tiny_corpus_by_hand() {
        // V = 3, T = 2, alpha = 0.5, beta = 0.1 (W·beta = 0.3).
        // doc 0: w0 w0 w1 with topics 0 0 1; doc 1: w1 w2 with topics 1 1.
        // Resampling doc 0's first token (w0, topic 0), the counts without it are
        //   n_w0 = [1, 0], n_j = [1, 3], n_d0 = [1, 1], so
        //   p(0) ∝ (1 + .1)/(1 + .3)·(1 + .5) = 1.269230769
        //   p(1) ∝ (0 + .1)/(3 + .3)·(1 + .5) = 0.045454545
        //   total 1.314685, normalised: 0.965425..., 0.034574...
        let docs = [
            Document::from_tokens([0, 0, 1]),
            Document::from_tokens([1, 2]),
        ];
        let layout = Layout::new(&docs, 3).unwrap();
        let params = LdaParams {
            alpha: 0.5,
            beta: 0.1,
            ..LdaParams::new(2)
        };
        let mut state = State::new(&layout, 3, 2, &params);
        let mut init = [0, 0, 1, 1, 1].into_iter();
        state.initialise(&layout, |_| init.next().unwrap());
        let k = Consts {
            topics: 2,
            stride: 8,
            alpha: 0.5,
            beta: 0.1,
            w_beta: 0.3,
        };
        let mut kernel = Kernel::new(2);
        let (mut nwk, mut nk, mut ndk) = (state.nwk.clone(), state.nk.clone(), state.ndk.clone());
        kernel.begin_chunk(&nk, &k);
        kernel.begin_doc(&ndk[0..2], &k);
        // u = 0.99 lands in topic 1's share (above 0.9654).
        let new = kernel.resample::<1>(
            nwk[0..8].as_chunks_mut().0,
            &mut ndk[0..2],
            &mut nk,
            0,
            &k,
            0.99,
        );
        // The block sum is the normaliser: p(0) + p(1) = 1.314685.
        assert!((kernel.bsum[0] - 1.314_685_3).abs() < 1e-6);
        assert_eq!(new, 1);
        // Just below and above p(0)'s share of 0.965425 the draw switches topics.
        for (u, want) in [(0.9654, 0), (0.9655, 1)] {
            let (mut nwk, mut nk, mut ndk) =
                (state.nwk.clone(), state.nk.clone(), state.ndk.clone());
            let mut kernel = Kernel::new(2);
            kernel.begin_chunk(&nk, &k);
            kernel.begin_doc(&ndk[0..2], &k);
            assert_eq!(
                kernel.resample::<1>(
                    nwk[0..8].as_chunks_mut().0,
                    &mut ndk[0..2],
                    &mut nk,
                    0,
                    &k,
                    u
                ),
                want
            );
            // The kernel for any block count (the one-block constant unused) agrees.
            let (mut nwk, mut nk, mut ndk) =
                (state.nwk.clone(), state.nk.clone(), state.ndk.clone());
            let mut kernel = Kernel::new(2);
            kernel.begin_chunk(&nk, &k);
            kernel.begin_doc(&ndk[0..2], &k);
            assert_eq!(
                kernel.resample::<0>(
                    nwk[0..8].as_chunks_mut().0,
                    &mut ndk[0..2],
                    &mut nk,
                    0,
                    &k,
                    u
                ),
                want
            );
        }
        // The token moved: counts now say w0 has one token in each topic.
        assert_eq!(
            (&nwk[0..2], &nk[..], &ndk[0..2]),
            (&[1, 1][..], &[1, 4][..], &[1, 2][..])
        );
        // The kept factors match a fresh computation from the updated counts.
        let mut fresh = Kernel::new(2);
        fresh.begin_chunk(&nk, &k);
        fresh.begin_doc(&ndk[0..2], &k);
        assert_eq!(fresh.coef, kernel.coef);
        assert_eq!(fresh.inv, kernel.inv);
        assert_eq!(fresh.inv_less, kernel.inv_less);
    }

    #[test]
    fn fixed_block_samplers_draw_what_the_general_kernel_draws() {
        use rand_xoshiro::rand_core::SeedableRng;
        // Every block count of the fixed samplers, with and without padding, several chunks.
        for t in [1, 2, 5, 8, 9, 16, 23, 30, 40, 47, 50, 64] {
            let p = crate::synth::SynthParams {
                documents: 40,
                vocabulary: 300,
                topics: t,
                alpha: 0.1,
                beta: 0.05,
                length: 200,
                compact: true,
            };
            let mut g = Xoshiro256PlusPlus::seed_from_u64(t as u64);
            let corpus = crate::synth::generate(&p, &mut g).unwrap();
            let w = corpus.vocabulary;
            let layout = Layout::new(&corpus.docs, w).unwrap();
            let params = LdaParams::new(t);
            let bounds = layout.chunk_bounds(3);
            let start = {
                let mut state = State::new(&layout, w, t, &params);
                let mut init = Xoshiro256PlusPlus::seed_from_u64(99);
                state.initialise(&layout, |n| super::super::below(&mut init, n));
                state
            };
            let mut states = [Path::Best, Path::Avx2, Path::Portable, Path::General].map(|path| {
                let mut state = State::new(&layout, w, t, &params);
                state.z.clone_from(&start.z);
                state.nwk.clone_from(&start.nwk);
                state.ndk.clone_from(&start.ndk);
                state.nk.clone_from(&start.nk);
                let mut workers = Workers::new(2, w, t);
                workers.path = path;
                for sweep in 0..4u64 {
                    state.sweep(&layout, &bounds, &mut workers, |c| {
                        Xoshiro256PlusPlus::seed_from_u64(sweep * 100 + c as u64)
                    });
                }
                (
                    state.z.clone(),
                    state.nwk.clone(),
                    state.ndk.clone(),
                    state.nk.clone(),
                )
            });
            let [fixed, avx2, portable, general] = &mut states;
            assert_eq!(fixed, general, "T = {t}");
            assert_eq!(avx2, general, "T = {t}");
            assert_eq!(portable, general, "T = {t}");
            // The chain moved: samplers that never moved a token would agree trivially.
            assert!(t == 1 || fixed.0 != start.z, "T = {t}");
        }
    }

    #[test]
    fn running_sums_of_any_length_agree_with_the_vector_prefix() {
        let mut x = 0x9e37_79b9_u32;
        for len in 1..=BLOCK {
            for _ in 0..200 {
                let mut v: Vec<f32> = (0..len)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 17;
                        x ^= x << 5;
                        f32::from_bits(0x3800_0000 + x % 0x1000_0000)
                    })
                    .collect();
                let mut padded = [0.0f32; BLOCK];
                padded[..len].copy_from_slice(&v);
                let want = Portable.prefix(&padded);
                running_sums(&mut v);
                for l in 0..len {
                    assert_eq!(v[l].to_bits(), want[l].to_bits(), "len {len} lane {l}");
                }
            }
        }
    }

    #[test]
    fn draw_follows_the_weights() {
        // Weights 1, 0, 3: u in [0, .25) → 0, [.25, 1) → 2, never 1.
        let mut p = [0.0f32; 8];
        p[0] = 1.0;
        p[2] = 3.0;
        let mut bsum = vec![0.0; 1];
        assert_eq!(draw::<0>(&mut bsum, 3, 0.0, |j| p[j]), 0);
        assert_eq!(draw::<0>(&mut bsum, 3, 0.249, |j| p[j]), 0);
        assert_eq!(draw::<0>(&mut bsum, 3, 0.25, |j| p[j]), 2);
        assert_eq!(draw::<0>(&mut bsum, 3, 0.999_999, |j| p[j]), 2);
        // Across blocks: 10 topics, all mass on topic 9.
        let mut p = [0.0f32; 16];
        p[9] = 2.0;
        let mut bsum = vec![0.0; 2];
        assert_eq!(draw::<0>(&mut bsum, 10, 0.5, |j| p[j]), 9);
        assert_eq!(draw::<0>(&mut bsum, 10, 0.0, |j| p[j]), 9);
    }

    proptest::proptest! {
        #[test]
        fn draw_agrees_with_a_linear_search(
            w in proptest::collection::vec(0.001f32..10.0, 1..40),
            u in 0.0f32..1.0,
        ) {
            // The reference, written out loop by loop: running sums (Hillis-Steele: add the
            // values 1, 2, 4, ... places below) of the block sums; the first block whose running
            // sum exceeds u times the total; in it, the first topic whose running sum exceeds
            // what is left of the target.
            let t = w.len();
            let mut bsum = vec![0.0; t.div_ceil(BLOCK)];
            let mut padded = w.clone();
            padded.resize(stride(t), 0.0);
            let got = draw::<0>(&mut bsum, t, u, |j| padded[j]);
            let scan = |mut p: Vec<f32>| {
                let mut by = 1;
                while by < p.len() {
                    let before = p.clone();
                    for l in by..p.len() {
                        p[l] = before[l] + before[l - by];
                    }
                    by *= 2;
                }
                p
            };
            let blocks: Vec<f32> = padded
                .chunks(BLOCK)
                .map(|q| ((q[0] + q[1]) + (q[2] + q[3])) + ((q[4] + q[5]) + (q[6] + q[7])))
                .collect();
            let cum = scan(blocks.clone());
            let target = u * cum[cum.len() - 1];
            let mut b = cum.len() - 1;
            for (i, &c) in cum.iter().enumerate() {
                if c > target {
                    b = i;
                    break;
                }
            }
            let rest = if b == 0 { target } else { target - cum[b - 1] };
            let p = scan(padded[b * BLOCK..b * BLOCK + BLOCK].to_vec());
            proptest::prop_assert_eq!(p[BLOCK - 1].to_bits(), blocks[b].to_bits());
            let mut want = (b * BLOCK + BLOCK).min(t) - 1;
            for (l, &x) in p.iter().enumerate() {
                if x > rest {
                    want = (b * BLOCK + l).min(t - 1);
                    break;
                }
            }
            proptest::prop_assert_eq!(got, want);
        }
    }
}
