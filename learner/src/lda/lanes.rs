//! The block operations of the sampler, once in plain Rust and once in AVX2 intrinsics, with
//! the same floating-point operations in the same order, so both draw the same topics.
//!
//! A block is [`BLOCK`] topics. The compiler vectorises the plain versions where their results
//! stay in vectors, but not where the lanes are read one by one (the search, a single block at
//! T ≤ 8): there it emitted scalar code, 29 instructions per token for the search's compare
//! alone (callgrind). The AVX2 versions are what the plain ones are meant to compile to.

use super::sampler::BLOCK;

/// Lane numbers of a block.
const LANE: [u32; BLOCK] = [0, 1, 2, 3, 4, 5, 6, 7];

/// The operations on one block of weights.
pub(crate) trait Lanes: Copy {
    /// The weights (n_wj + β)·coef_j of a block.
    fn weights(self, row: &[u32; BLOCK], coef: &[f32; BLOCK], beta: f32) -> [f32; BLOCK];

    /// [`Lanes::weights`] with lane `skip` taken as the token's own topic without the token:
    /// its count one less and its coefficient the bits `less_bits`.
    fn own_weights(
        self,
        row: &[u32; BLOCK],
        coef: &[f32; BLOCK],
        skip: u32,
        less_bits: u32,
        beta: f32,
    ) -> [f32; BLOCK];

    /// The sum of a block's weights as the tree ((w0 + w1) + (w2 + w3)) + ((w4 + w5) + (w6 + w7)).
    fn sum(self, w: &[f32; BLOCK]) -> f32;

    /// The block sums of up to eight blocks, in lanes 0 to `NB` − 1 (zero above): each block's
    /// [`Lanes::sum`].
    fn sums<const NB: usize>(self, w: &[[f32; BLOCK]; NB]) -> [f32; BLOCK];

    /// The running sums of eight values, as a vector computes them: three steps, each adding
    /// the lanes 1, 2, then 4 places below (Hillis and Steele), rather than eight dependent
    /// adds. The last lane equals [`Lanes::sum`] bit for bit (the same pairs summed in the
    /// same tree; float addition is commutative), so the search and the block sums agree on
    /// each block's total.
    fn prefix(self, x: &[f32; BLOCK]) -> [f32; BLOCK];

    /// What is left of `target` in each block, given the blocks' running sums `cum`: lane b
    /// holds `target − cum[b − 1]`, lane 0 `target − 0`, which is `target`.
    fn rest(self, cum: &[f32; BLOCK], target: f32) -> [f32; BLOCK];

    /// The first lane of the running sums `p` that exceeds `u`, or the last lane if none does.
    fn above(self, p: &[f32; BLOCK], u: f32) -> usize;

    /// The first lane whose running sum ([`Lanes::prefix`]) exceeds `u`, or the last lane.
    #[inline(always)]
    fn first_above(self, w: &[f32; BLOCK], u: f32) -> usize {
        self.above(&self.prefix(w), u)
    }
}

/// The plain Rust block operations (any processor).
#[derive(Clone, Copy)]
pub(crate) struct Portable;

impl Lanes for Portable {
    #[inline(always)]
    fn weights(self, row: &[u32; BLOCK], coef: &[f32; BLOCK], beta: f32) -> [f32; BLOCK] {
        // Counts fit i32 (the corpus has fewer than 2^31 tokens), and i32 converts to f32 in
        // one vector instruction where u32 needs several.
        std::array::from_fn(|l| (row[l] as i32 as f32 + beta) * coef[l])
    }

    /// The lane select is a bit mask (all ones at `skip`), so the block stays vector code:
    /// compare, and, or; no branch per lane.
    #[inline(always)]
    fn own_weights(
        self,
        row: &[u32; BLOCK],
        coef: &[f32; BLOCK],
        skip: u32,
        less_bits: u32,
        beta: f32,
    ) -> [f32; BLOCK] {
        let mask: [u32; BLOCK] =
            std::array::from_fn(|l| 0u32.wrapping_sub(u32::from(LANE[l] == skip)));
        std::array::from_fn(|l| {
            let n = row[l].wrapping_add(mask[l]);
            let c = (coef[l].to_bits() & !mask[l]) | (less_bits & mask[l]);
            (n as i32 as f32 + beta) * f32::from_bits(c)
        })
    }

    #[inline(always)]
    fn sum(self, w: &[f32; BLOCK]) -> f32 {
        ((w[0] + w[1]) + (w[2] + w[3])) + ((w[4] + w[5]) + (w[6] + w[7]))
    }

    #[inline(always)]
    fn sums<const NB: usize>(self, w: &[[f32; BLOCK]; NB]) -> [f32; BLOCK] {
        std::array::from_fn(|b| if b < NB { self.sum(&w[b]) } else { 0.0 })
    }

    /// Adding the zeros a vector shifts in would change nothing: weights are never −0.
    #[inline(always)]
    fn prefix(self, x: &[f32; BLOCK]) -> [f32; BLOCK] {
        let step = |x: [f32; BLOCK], by: usize| -> [f32; BLOCK] {
            std::array::from_fn(|l| if l >= by { x[l] + x[l - by] } else { x[l] })
        };
        step(step(step(*x, 1), 2), 4)
    }

    #[inline(always)]
    fn rest(self, cum: &[f32; BLOCK], target: f32) -> [f32; BLOCK] {
        std::array::from_fn(|b| target - if b == 0 { 0.0 } else { cum[b - 1] })
    }

    #[inline(always)]
    fn above(self, p: &[f32; BLOCK], u: f32) -> usize {
        let mut above = 0u32;
        for (l, &x) in p.iter().enumerate() {
            above |= u32::from(x > u) << l;
        }
        (above | 1 << (BLOCK - 1)).trailing_zeros() as usize
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{BLOCK, LANE, Lanes};

    /// The AVX2 block operations. Only [`Avx2::new`] makes one, and only where the processor
    /// has AVX2, so holding one is the proof that the intrinsics below may run.
    #[derive(Clone, Copy)]
    pub(crate) struct Avx2(());

    impl Avx2 {
        /// `Some` where the processor has AVX2.
        pub(crate) fn new() -> Option<Self> {
            std::arch::is_x86_feature_detected!("avx2").then_some(Self(()))
        }
    }

    /// Proof that the processor has AVX2 and AVX-512 F, VL, BW and DQ (every AVX-512 processor
    /// since Skylake-SP): only [`Avx512::new`] makes one. The block operations stay
    /// [`Avx2`]'s; code built with these features may use the wider instruction set.
    #[derive(Clone, Copy)]
    pub(crate) struct Avx512(Avx2);

    impl Avx512 {
        /// `Some` where the processor has AVX2 and AVX-512 F, VL, BW and DQ.
        pub(crate) fn new() -> Option<Self> {
            let avx2 = Avx2::new()?;
            (std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512dq"))
            .then_some(Self(avx2))
        }

        /// The AVX2 block operations, which the processor has too.
        pub(crate) fn avx2(self) -> Avx2 {
            self.0
        }
    }

    // SAFETY (every block below): an `Avx2` exists only where the processor has AVX2
    // (`Avx2::new`), which is all the intrinsics require; the loads and stores are unaligned
    // ones of whole `[_; BLOCK]` arrays (32 bytes) through references to them.
    impl Lanes for Avx2 {
        #[inline(always)]
        fn weights(self, row: &[u32; BLOCK], coef: &[f32; BLOCK], beta: f32) -> [f32; BLOCK] {
            unsafe {
                let n = _mm256_loadu_si256(row.as_ptr().cast());
                let c = _mm256_loadu_ps(coef.as_ptr());
                let w = _mm256_mul_ps(
                    _mm256_add_ps(_mm256_cvtepi32_ps(n), _mm256_set1_ps(beta)),
                    c,
                );
                store(w)
            }
        }

        #[inline(always)]
        fn own_weights(
            self,
            row: &[u32; BLOCK],
            coef: &[f32; BLOCK],
            skip: u32,
            less_bits: u32,
            beta: f32,
        ) -> [f32; BLOCK] {
            unsafe {
                let lanes = _mm256_loadu_si256(LANE.as_ptr().cast());
                let mask = _mm256_cmpeq_epi32(lanes, _mm256_set1_epi32(skip as i32));
                // All ones at `skip`: adding it takes one off that count.
                let n = _mm256_add_epi32(_mm256_loadu_si256(row.as_ptr().cast()), mask);
                let c = _mm256_blendv_ps(
                    _mm256_loadu_ps(coef.as_ptr()),
                    _mm256_castsi256_ps(_mm256_set1_epi32(less_bits as i32)),
                    _mm256_castsi256_ps(mask),
                );
                let w = _mm256_mul_ps(
                    _mm256_add_ps(_mm256_cvtepi32_ps(n), _mm256_set1_ps(beta)),
                    c,
                );
                store(w)
            }
        }

        #[inline(always)]
        fn sum(self, w: &[f32; BLOCK]) -> f32 {
            unsafe {
                let v = _mm256_loadu_ps(w.as_ptr());
                // [w0+w1, w2+w3, .. | w4+w5, w6+w7, ..], then [(w0+w1)+(w2+w3), .. | (w4+w5)+(w6+w7), ..].
                let h = _mm256_hadd_ps(v, v);
                let h = _mm256_hadd_ps(h, h);
                _mm_cvtss_f32(_mm_add_ss(
                    _mm256_castps256_ps128(h),
                    _mm256_extractf128_ps::<1>(h),
                ))
            }
        }

        #[inline(always)]
        fn sums<const NB: usize>(self, w: &[[f32; BLOCK]; NB]) -> [f32; BLOCK] {
            const { assert!(NB <= BLOCK) };
            unsafe {
                let v: [__m256; BLOCK] = std::array::from_fn(|b| {
                    if b < NB {
                        _mm256_loadu_ps(w[b].as_ptr())
                    } else {
                        _mm256_setzero_ps()
                    }
                });
                // Pairs, then pairs of pairs, of four blocks at a time: q0 holds
                // [(a0+a1)+(a2+a3), (b0+b1)+(b2+b3), (c..), (d..) | (a4+a5)+(a6+a7), (b..), ..].
                let q0 = _mm256_hadd_ps(_mm256_hadd_ps(v[0], v[1]), _mm256_hadd_ps(v[2], v[3]));
                let q1 = _mm256_hadd_ps(_mm256_hadd_ps(v[4], v[5]), _mm256_hadd_ps(v[6], v[7]));
                // Low halves plus high halves: block b's sum in lane b.
                let lo = _mm256_permute2f128_ps::<0x20>(q0, q1);
                let hi = _mm256_permute2f128_ps::<0x31>(q0, q1);
                store(_mm256_add_ps(lo, hi))
            }
        }

        #[inline(always)]
        fn prefix(self, x: &[f32; BLOCK]) -> [f32; BLOCK] {
            unsafe {
                let zero = _mm256_setzero_ps();
                let x = _mm256_loadu_ps(x.as_ptr());
                // Each step adds the lanes `by` places below, zeros shifted in at the bottom.
                let by1 = _mm256_permutevar8x32_ps(x, _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6));
                let x = _mm256_add_ps(x, _mm256_blend_ps::<0b0000_0001>(by1, zero));
                let by2 = _mm256_permutevar8x32_ps(x, _mm256_setr_epi32(0, 0, 0, 1, 2, 3, 4, 5));
                let x = _mm256_add_ps(x, _mm256_blend_ps::<0b0000_0011>(by2, zero));
                let by4 = _mm256_permute2f128_ps::<0x08>(x, x);
                store(_mm256_add_ps(x, by4))
            }
        }

        #[inline(always)]
        fn rest(self, cum: &[f32; BLOCK], target: f32) -> [f32; BLOCK] {
            unsafe {
                let c = _mm256_loadu_ps(cum.as_ptr());
                let below = _mm256_permutevar8x32_ps(c, _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6));
                let below = _mm256_blend_ps::<0b0000_0001>(below, _mm256_setzero_ps());
                store(_mm256_sub_ps(_mm256_set1_ps(target), below))
            }
        }

        #[inline(always)]
        fn above(self, p: &[f32; BLOCK], u: f32) -> usize {
            unsafe {
                let p = _mm256_loadu_ps(p.as_ptr());
                let above = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(p, _mm256_set1_ps(u)));
                ((above as u32) | 1 << (BLOCK - 1)).trailing_zeros() as usize
            }
        }
    }

    #[inline(always)]
    unsafe fn store(v: __m256) -> [f32; BLOCK] {
        let mut out = [0.0f32; BLOCK];
        // SAFETY: `out` is 32 writable bytes; the caller has AVX2.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Blocks with the values the sampler meets: zeros (padding), tiny and large weights.
    fn blocks() -> Vec<[f32; BLOCK]> {
        let mut out = vec![[0.0; BLOCK], [1.0; BLOCK]];
        let mut x = 0x2545_f491_u32;
        for _ in 0..2000 {
            out.push(std::array::from_fn(|l| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                if l >= (x % 9) as usize && x.is_multiple_of(3) {
                    0.0
                } else {
                    f32::from_bits(0x3000_0000 + x % 0x1800_0000)
                }
            }));
        }
        out
    }

    #[test]
    fn the_running_sums_end_in_the_block_sum() {
        for w in blocks() {
            let p = Portable.prefix(&w);
            assert_eq!(p[BLOCK - 1].to_bits(), Portable.sum(&w).to_bits(), "{w:?}");
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_computes_what_the_portable_code_computes() {
        let Some(v) = Avx2::new() else {
            eprintln!("no AVX2 here: nothing to compare");
            return;
        };
        for (i, w) in blocks().into_iter().enumerate() {
            let row: [u32; BLOCK] =
                std::array::from_fn(|l| (w[l].to_bits() >> (i % 20)) % 5000 + 1);
            let coef = w;
            let same = |a: [f32; BLOCK], b: [f32; BLOCK]| {
                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "{w:?}")
            };
            same(
                v.weights(&row, &coef, 0.05),
                Portable.weights(&row, &coef, 0.05),
            );
            for skip in 0..=BLOCK as u32 {
                same(
                    v.own_weights(&row, &coef, skip, 0.75f32.to_bits(), 0.05),
                    Portable.own_weights(&row, &coef, skip, 0.75f32.to_bits(), 0.05),
                );
            }
            assert_eq!(v.sum(&w).to_bits(), Portable.sum(&w).to_bits());
            for target in [0.0, w[3], w[7] * 3.0] {
                let cum = Portable.prefix(&w);
                same(v.rest(&cum, target), Portable.rest(&cum, target));
                assert_eq!(Portable.rest(&cum, target)[0].to_bits(), target.to_bits());
            }
            if i % 8 == 0 {
                let all = blocks();
                let eight: [[f32; BLOCK]; 8] =
                    std::array::from_fn(|b| all[(i + b * 37) % all.len()]);
                macro_rules! sums_of {
                    ($($nb:literal)*) => {$(
                        let first: [[f32; BLOCK]; $nb] = std::array::from_fn(|b| eight[b]);
                        same(v.sums(&first), Portable.sums(&first));
                    )*};
                }
                sums_of!(1 2 3 4 5 6 7 8);
            }
            let p = Portable.prefix(&w);
            same(v.prefix(&w), p);
            for u in p
                .iter()
                .flat_map(|&x| [x, f32::from_bits(x.to_bits().saturating_sub(1)), x * 0.5])
            {
                assert_eq!(
                    v.first_above(&w, u),
                    Portable.first_above(&w, u),
                    "{w:?} {u}"
                );
            }
        }
    }
}
