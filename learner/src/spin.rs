//! Spin images, type 1 (Johnson) and type 2 (the thesis's angle images), discretised to words.
//!
//! For a point `p` with unit normal `n` and a neighbour `x`: `alpha = sqrt(|x−p|² − (n·(x−p))²)`
//! (distance from the normal's axis) and `beta = n·(x−p)` (height along the normal). Neighbours
//! with `alpha < s` and `|beta| < s` fall into a k × k raster: column `c = floor(alpha/s · k)`
//! over `[0, s)`, row `r = floor((beta + s)/(2s) · k)` over `[−s, s)` (row 0 holds the most
//! negative beta), both clamped to `k − 1` against rounding; bin index `r·k + c`.
//!
//! Discretisation to `v` levels of a value `x ∈ [0, 1]`: `level = min(floor(x·v), v − 1)`.
//! - Type 1: `x = count / max count` per bin (the raster is never empty, since `p` is its own
//!   neighbour at `alpha = beta = 0`), so symbols are `0..v`.
//! - Type 2: `x = mean angle / 180°` per bin, the angle between `n` and each neighbour's normal
//!   (`acos` of the clamped dot product, in `[0°, 180°]`); neighbours without a normal do not
//!   count. A bin with no such neighbour is the symbol `v` (its own symbol, not angle 0), so
//!   symbols are `0..=v`.
//!
//! Which points are neighbours: the caller passes the points that may serve, and for documents
//! that are segments (the thesis's setting, §4.2–4.3) that is the point's own segment, so a
//! spin image never mixes two objects. `p` itself is a neighbour. A point without a normal has
//! no spin image.
//!
//! A word is the whole discretised raster, k² symbols in bin order.

use rayon::prelude::*;

use crate::cloud::Cloud;
use crate::normals::{self, NormalError, NormalParams};
use std::ops::Range;

use crate::pencils::Pencils;
use crate::vocab::SegmentWords;

/// Errors of spin-image parameters and computation.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum SpinError {
    /// The support distance is not a positive finite distance.
    #[error("spin-image support must be positive and finite, got {0}")]
    Support(f64),
    /// The raster resolution is 0, or k² symbols do not fit a word.
    #[error("spin-image raster must be 1..=255, got {0}")]
    Raster(usize),
    /// Fewer than 2 levels cannot tell anything apart, and the symbols are 16-bit.
    #[error("spin-image levels must be 2..=65534, got {0}")]
    Levels(usize),
    /// The normals do not match the points.
    #[error("{normals} normals for {points} points")]
    LengthMismatch {
        /// The number of points.
        points: usize,
        /// The number of normals.
        normals: usize,
    },
    /// The points are too many for the k-d tree's 32-bit indices.
    #[error("{0} points exceed the k-d tree's 32-bit index")]
    TooManyPoints(usize),
    /// Normal estimation failed.
    #[error(transparent)]
    Normals(#[from] NormalError),
    /// A segment refers to a point outside the cloud.
    #[error("segment {segment} refers to point {point} of a {points}-point cloud")]
    PointOutOfRange {
        /// The segment.
        segment: usize,
        /// The point index.
        point: usize,
        /// The cloud's size.
        points: usize,
    },
}

/// The two kinds of spin image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum SpinKind {
    /// Johnson's spin image: point counts per bin, normalised by the largest bin.
    Counts,
    /// The thesis's proposal: mean angle between normals per bin; empty bins their own symbol.
    Angles,
}

impl SpinKind {
    /// The thesis's number for the kind (1 or 2).
    pub fn number(self) -> u8 {
        match self {
            SpinKind::Counts => 1,
            SpinKind::Angles => 2,
        }
    }

    /// The kind numbered 1 or 2 by the thesis.
    pub fn from_number(n: u8) -> Option<Self> {
        match n {
            1 => Some(SpinKind::Counts),
            2 => Some(SpinKind::Angles),
            _ => None,
        }
    }
}

/// Validated spin-image parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpinParams {
    kind: SpinKind,
    support: f64,
    raster: usize,
    levels: usize,
}

impl SpinParams {
    /// Spin images of `kind` with support `support` metres, a `raster` × `raster` grid and
    /// `levels` discrete values.
    pub fn new(
        kind: SpinKind,
        support: f64,
        raster: usize,
        levels: usize,
    ) -> Result<Self, SpinError> {
        if !(support.is_finite() && support > 0.0) {
            return Err(SpinError::Support(support));
        }
        if raster == 0 || raster > 255 {
            return Err(SpinError::Raster(raster));
        }
        if !(2..=65_534).contains(&levels) {
            return Err(SpinError::Levels(levels));
        }
        Ok(Self {
            kind,
            support,
            raster,
            levels,
        })
    }

    /// The kind.
    pub fn kind(&self) -> SpinKind {
        self.kind
    }

    /// The support distance in metres.
    pub fn support(&self) -> f64 {
        self.support
    }

    /// The raster resolution k (k × k bins).
    pub fn raster(&self) -> usize {
        self.raster
    }

    /// The number of discrete levels v.
    pub fn levels(&self) -> usize {
        self.levels
    }

    /// The number of distinct symbols a bin can take (`v`, or `v + 1` with type 2's empty bin).
    pub fn symbols(&self) -> usize {
        match self.kind {
            SpinKind::Counts => self.levels,
            SpinKind::Angles => self.levels + 1,
        }
    }
}

/// A discretised spin image: k² symbols in bin order.
pub type Word = Box<[u16]>;

/// `min(floor(x·v), v − 1)` for `x ∈ [0, 1]`.
fn level(x: f64, v: usize) -> u16 {
    // For x ≥ 0 the float-to-int cast truncates, which is floor (and, unlike `f64::floor`
    // without SSE4.1, no library call per bin); the clamp keeps x = 1 in the top level.
    ((x * v as f64) as usize).min(v - 1) as u16
}

/// The bin of a neighbour at `(alpha, beta)`, or `None` outside the support.
#[cfg(test)]
fn bin(alpha: f64, beta: f64, s: f64, k: usize) -> Option<usize> {
    let b = bin_or_outside(alpha, beta, s, k);
    (b < k * k).then_some(b)
}

/// The bin of a neighbour at `(alpha, beta)`, or `k²` outside the support (a spare bin, so that
/// the binning loop needs no branch): DESIGN §5's rule, as the brute-force reference computes it.
fn bin_or_outside(alpha: f64, beta: f64, s: f64, k: usize) -> usize {
    let kf = k as f64;
    // Both arguments are ≥ 0 inside the support, so the truncating casts are floors (a negative
    // rounding artefact would saturate to 0, also the right bin).
    let col = ((alpha / s * kf) as usize).min(k - 1);
    let row = (((beta + s) / (2.0 * s) * kf) as usize).min(k - 1);
    if alpha < s && beta.abs() < s {
        row * k + col
    } else {
        k * k
    }
}

/// [`bin_or_outside`] without its two divisions per neighbour: the scaled coordinates are
/// multiplied by precomputed reciprocals, which differ from the quotients by a few units in the
/// last place, so they can only fall in another bin when within that of a bin edge; those rare
/// neighbours (`p` itself among them, at alpha = beta = 0) take the exact formula. The bins are
/// therefore exactly [`bin_or_outside`]'s.
#[derive(Debug, Clone, Copy)]
struct Binner {
    s: f64,
    k: usize,
    col_scale: f64,
    row_scale: f64,
}

impl Binner {
    /// Distance from a bin edge, in scaled units, inside which the exact formula decides: the
    /// two roundings differ by at most ~4 ulp of a value below 256, about 2e-13.
    const NEAR: f64 = 1e-11;

    fn new(s: f64, k: usize) -> Self {
        let kf = k as f64;
        Self {
            s,
            k,
            col_scale: kf / s,
            row_scale: kf / (2.0 * s),
        }
    }

    /// The bins of the neighbours `xyz` (coordinate slices of equal length) in the image of
    /// `p` with normal `n`, `k²` for those outside the support. The main loop has no branch, so
    /// it runs on vector lanes; the rare neighbours near a bin edge are redone exactly after it.
    fn fill(&self, p: &[f64; 3], n: &[f64; 3], xyz: [&[f64]; 3], out: &mut [u32]) {
        let [xs, ys, zs] = xyz;
        let s = self.s;
        let kf = self.k as f64;
        let last = kf - 1.0;
        let outside = kf * kf;
        let edge = 0.5 - Self::NEAR;
        // Adding 1.5·2^52 rounds a float below 2^51 to an integer (to nearest, ties to even)
        // and leaves that integer in the low bits: float-only arithmetic, unlike a saturating
        // `as` cast, so the loop stays on vector lanes.
        const MAGIC: f64 = 6_755_399_441_055_744.0;
        let round = |x: f64| (x + MAGIC) - MAGIC;
        let min = |a: f64, b: f64| if a < b { a } else { b };
        let mut any_near = false;
        for (((o, &x), &y), &z) in out.iter_mut().zip(xs).zip(ys).zip(zs) {
            let d = [x - p[0], y - p[1], z - p[2]];
            let beta = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let a2 = d2 - beta * beta;
            let alpha = (if a2 > 0.0 { a2 } else { 0.0 }).sqrt();
            let inside = (alpha < s) & (beta.abs() < s);
            let u = alpha * self.col_scale;
            let v = (beta + s) * self.row_scale;
            // floor(x) = round(x − 0.5) unless x is within NEAR of an integer, which is
            // caught below (and x − 0.5 is then within NEAR of a tie).
            let (col, row) = (round(u - 0.5), round(v - 0.5));
            any_near |= inside & (((u - col - 0.5).abs() > edge) | ((v - row - 0.5).abs() > edge));
            let b = if inside {
                min(row, last) * kf + min(col, last)
            } else {
                outside
            };
            *o = (b + MAGIC).to_bits() as u32;
        }
        if any_near {
            for (((o, &x), &y), &z) in out.iter_mut().zip(xs).zip(ys).zip(zs) {
                let (alpha, beta) = Self::alpha_beta(p, n, [x, y, z]);
                *o = bin_or_outside(alpha, beta, s, self.k) as u32;
            }
        }
    }

    /// `(alpha, beta)` of the neighbour at `x`, as DESIGN §5 and the reference compute them.
    #[inline(always)]
    fn alpha_beta(p: &[f64; 3], n: &[f64; 3], x: [f64; 3]) -> (f64, f64) {
        let d = [x[0] - p[0], x[1] - p[1], x[2] - p[2]];
        let beta = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        ((d2 - beta * beta).max(0.0).sqrt(), beta)
    }
}

/// [`Binner`] in `f32`, four neighbours per vector instruction instead of two, for the
/// parameters where its rounding is provably small (see [`Binner32::new`]). Coordinates are
/// `f32` copies relative to the cloud's centre; a neighbour whose scaled coordinates lie
/// within a bound on the rounding of any bin edge (or of the support's bounds) is marked and
/// redone exactly by
/// [`Binner::fill`]'s formula on the `f64` coordinates, so the bins are exactly
/// [`bin_or_outside`]'s.
///
/// With `u = alpha·k/s` and `v = (beta + s)·k/(2s)`, the bin is decided by which integers lie
/// below `u` and `v` and whether `0 < v < k` and `u < k`. If the `f32` value `v'` is farther
/// than the error bound `bv` (< 0.5) from its nearest integer, the exact `v` lies on the same
/// side of every integer. The same holds for `u` with the bound `bu`, which holds where `u ≥
/// 1/2`; below, `u'` stays under 0.9 (so its nearest integer 1 is farther than `bu` and
/// `floor(u') = 0 = floor(u)`), and 0 is no edge, as alpha ≥ 0.
#[derive(Debug, Clone, Copy)]
struct Binner32 {
    k: f32,
    s: f32,
    col_scale: f32,
    row_scale: f32,
    /// Error bounds on `u` (where it matters: see [`Binner32::new`]) and on `v`.
    bu: f32,
    bv: f32,
    /// The processor has AVX2 (detected once, not per call on the hot path).
    avx2: bool,
}

/// The marker of a neighbour to redo exactly (never a bin: at most k² + 1 < 2^17).
const REDO: u32 = u32::MAX;

/// The top bit, which [`REDO`] has and no bin has.
const REDO_BIT: u32 = 1 << 31;

impl Binner32 {
    /// The fast binner for support `s` and raster `k` on coordinates of absolute value at
    /// most `radius` (relative to the `f32` frame's origin), for candidates up to `reach`
    /// from the point (every candidate a pencil query returns lies within its radius plus
    /// √2 cross-sections: see [`Binner32`]'s caller); `None` when the rounding could move a
    /// neighbour by 0.4 bins or more.
    fn new(s: f64, k: usize, radius: f64, reach: f64) -> Option<Self> {
        let e = f64::from(f32::EPSILON); // 2^-23, twice the unit roundoff.
        let kf = k as f64;
        let sq3 = 3f64.sqrt();
        // Per-component error of d' = x' − p' against the exact x − p: two roundings of
        // coordinates up to `radius`, one of the difference (up to `reach`).
        let delta = e * radius + e * reach + 1e-12;
        // a2 = |d|² − (n·d)²; an error ε in d moves it by 2(d − beta·n)·ε + |ε|² − (n·ε)²,
        // at most 2·alpha·√3·δ + 3δ², and the rounding of n' and of the f32 products, squares
        // and sums adds at most `rho` (a few roundings of terms up to reach²).
        let rho = 8.0 * e * reach * reach + 2.0 * sq3 * e * reach * reach;
        let a0 = s / (2.0 * kf);
        // Hence, for alpha ≥ a0 (u ≥ 1/2): |alpha' − alpha| ≤ |Δa2| / alpha ≤ 2√3δ + (3δ² +
        // rho)/a0; below it |alpha' − alpha| ≤ sqrt(|Δa2|). In columns, plus the roundings of
        // the scale and of u itself, and a factor 2 for safety.
        let tail = 3.0 * delta * delta + rho;
        let bu = 2.0 * ((2.0 * sq3 * delta + tail / a0) * kf / s + 4.0 * e * (kf + 1.0));
        let small = (2.0 * a0 * sq3 * delta + tail).sqrt() * kf / s;
        // beta' = n'·d': the error of d (|n|₁ ≤ √3), of n' (2^-24 per component) and of the
        // three products and two sums; v' = (beta' + s')·k/(2s) adds a few roundings of v.
        let dbeta = sq3 * delta + sq3 * e * reach + 3.0 * e * sq3 * reach;
        let bv = 2.0 * (dbeta * kf / (2.0 * s) + 4.0 * e * (kf + 1.0));
        if !(bu < 0.4 && bv < 0.4 && small < 0.4) {
            return None;
        }
        Some(Self {
            k: kf as f32,
            s: s as f32,
            col_scale: (kf / s) as f32,
            row_scale: (kf / (2.0 * s)) as f32,
            bu: bu as f32,
            bv: bv as f32,
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            avx2: false,
        })
    }

    /// The bins of the neighbours `xyz` (`f32` coordinate slices of equal length) in the image
    /// of `p` (in the same frame) with normal `n`, `k²` outside the support and [`REDO`] for
    /// those to redo exactly; returns whether there is any of these.
    fn fill(&self, p: &[f32; 3], n: &[f32; 3], xyz: [&[f32]; 3], out: &mut [u32]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            #[allow(unsafe_code)]
            // SAFETY: the only requirement of a `target_feature` function is that the
            // processor has the feature, which `new` detected.
            return unsafe { self.fill_avx2(p, n, xyz, out) };
        }
        self.fill_lanes(p, n, xyz, out)
    }

    /// [`Binner32::fill`] in an AVX2 build: eight neighbours per instruction instead of
    /// four, and rounding by one instruction each (`vroundps`) instead of the float-only
    /// sequences. The same IEEE operations otherwise (Rust never fuses a multiply and an add
    /// on its own), and both roundings exact, so the same bins; a test compares both builds
    /// where the processor has AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn fill_avx2(&self, p: &[f32; 3], n: &[f32; 3], xyz: [&[f32]; 3], out: &mut [u32]) -> bool {
        self.lanes::<true>(p, n, xyz, out)
    }

    /// The portable build of [`Binner32::fill`] (SSE2 on x86-64).
    #[inline(always)]
    fn fill_lanes(&self, p: &[f32; 3], n: &[f32; 3], xyz: [&[f32]; 3], out: &mut [u32]) -> bool {
        self.lanes::<false>(p, n, xyz, out)
    }

    /// The loop of [`Binner32::fill`]; `NATIVE`: round with `round_ties_even` and `floor`
    /// (single instructions from SSE4.1 on, library calls below it).
    #[inline(always)]
    fn lanes<const NATIVE: bool>(
        &self,
        p: &[f32; 3],
        n: &[f32; 3],
        xyz: [&[f32]; 3],
        out: &mut [u32],
    ) -> bool {
        let [xs, ys, zs] = xyz;
        let k = self.k;
        let outside = k * k;
        // Adding 1.5·2^23 rounds a float below 2^22 to an integer (to nearest) in float-only
        // arithmetic, so the loop stays on vector lanes; the integer is then in the low bits.
        const MAGIC: f32 = 12_582_912.0;
        let round = |x: f32| (x + MAGIC) - MAGIC;
        let mut any = false;
        for (((o, &x), &y), &z) in out.iter_mut().zip(xs).zip(ys).zip(zs) {
            let d = [x - p[0], y - p[1], z - p[2]];
            let beta = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let a2 = d2 - beta * beta;
            let alpha = (if a2 > 0.0 { a2 } else { 0.0 }).sqrt();
            let u = alpha * self.col_scale;
            let v = (beta + self.s) * self.row_scale;
            // The nearest integers (ties to even; exact either way, as |u|, |v| < 2^22) and
            // the floors.
            let (ju, jv, col, row) = if NATIVE {
                (
                    u.round_ties_even(),
                    v.round_ties_even(),
                    u.floor(),
                    v.floor(),
                )
            } else {
                let (ju, jv) = (round(u), round(v));
                let col = if u < ju { ju - 1.0 } else { ju };
                let row = if v < jv { jv - 1.0 } else { jv };
                (ju, jv, col, row)
            };
            let near_u = (ju >= 1.0) & ((u - ju).abs() <= self.bu);
            let near_v = (v - jv).abs() <= self.bv;
            let redo = near_u | near_v;
            any |= redo;
            let inside = (u < k) & (v > 0.0) & (v < k);
            // Inside, u < k and v < k, so both floors are at most k − 1 already.
            let b = if inside { row * k + col } else { outside };
            let bits = (b + MAGIC).to_bits() & 0x3F_FFFF;
            *o = if redo { REDO } else { bits };
        }
        any
    }
}

/// Neighbours binned at a time in the tests of the binners.
#[cfg(test)]
const CHUNK: usize = 64;

/// Pencil cross-section as a fraction of the support (on 3DTK scan000 with shared walks, type
/// 1 at s = 0.2 m: 0.3 fewest instructions, 0.2 and 0.45 6 % and 11 % more).
const CELL_FRACTION: f64 = 0.3;

/// The interval of `u = x_a − p_a` along a pencil (`a` its axis) where a point within `h` of
/// the pencil's centre line (offset `delta` from `p` on the grid axes `b`, `c`) can lie in the
/// cylinder `alpha < sa`, `|beta| < sb` of normal `n` (`[sa, sb]` = `radii`; the support
/// cylinder has both `s`). `alpha` and `beta` move by at most the distance moved, so such a
/// point's foot on the centre line has `alpha < sa + h` and `|beta| < sb + h`: a linear
/// condition on `u` for `beta` and a quadratic one for `alpha`.
fn cylinder(
    n: &[f64; 3],
    axes: [usize; 3],
    radii: [f64; 2],
    delta: [f64; 2],
    h: f64,
) -> Option<(f64, f64)> {
    let [a, b, c] = axes;
    let (sh, sbh) = (radii[0] + h, radii[1] + h);
    let beta0 = n[b] * delta[0] + n[c] * delta[1];
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    if n[a].abs() > 1e-9 {
        let (u1, u2) = ((-sbh - beta0) / n[a], (sbh - beta0) / n[a]);
        (lo, hi) = (u1.min(u2), u1.max(u2));
    } else if beta0.abs() > sbh {
        return None;
    }
    // alpha² = |d|² − beta² = (1 − n_a²)u² − 2 n_a beta0 u + |delta|² − beta0².
    let qa = 1.0 - n[a] * n[a];
    if qa > 1e-6 {
        let qb = -2.0 * n[a] * beta0;
        let qc = delta[0] * delta[0] + delta[1] * delta[1] - beta0 * beta0 - sh * sh;
        let disc = qb * qb - 4.0 * qa * qc;
        if disc < 0.0 {
            return None;
        }
        let root = disc.sqrt();
        // Cancellation in the roots costs at most ~1e-16 · |qb| / qa ≤ 1e-9 m here.
        let slack = 1e-8 * (1.0 + sh);
        lo = lo.max((-qb - root) / (2.0 * qa) - slack);
        hi = hi.min((-qb + root) / (2.0 * qa) + slack);
    }
    (lo <= hi).then_some((lo, hi))
}

/// Per-bin sums of one spin image, each table with the spare outside bin after the k² bins:
/// point counts in two tables (alternate points, summed for the word) for type 1, angle sums
/// and counts for type 2. Type 1's tables have a power-of-two length `slots` ≥ k² + 2, so that
/// a bin masked by `slots − 1` needs no bounds check, and [`REDO`] masked is the last slot.
struct Accumulator {
    bins: usize,
    slots: usize,
    count: Vec<u32>,
    angle_sum: Vec<f64>,
    angle_n: Vec<u32>,
}

impl Accumulator {
    fn new(bins: usize, kind: SpinKind) -> Self {
        let slots = (bins + 2).next_power_of_two();
        let (c, a) = match kind {
            SpinKind::Counts => (2 * slots, 0),
            SpinKind::Angles => (0, bins + 1),
        };
        Self {
            bins,
            slots,
            count: vec![0; c],
            angle_sum: vec![0.0; a],
            angle_n: vec![0; a],
        }
    }

    fn clear(&mut self) {
        self.count.fill(0);
        self.angle_sum.fill(0.0);
        self.angle_n.fill(0);
    }

    /// Adds the gathered candidates `g` to the image of `p` with normal `n` (`fast`: the same
    /// in the `f32` frame, when the `f32` binner applies).
    fn add_gathered(
        &mut self,
        sorted: &Sorted<'_>,
        g: &mut Gathered,
        (p, n): (&[f64; 3], &[f64; 3]),
        fast: Option<(&[f32; 3], &[f32; 3])>,
    ) {
        match (&sorted.fast, fast) {
            (Some((fast, _)), Some((p32, n32))) => {
                let [x, y, z] = &g.xyz32;
                // Marks to redo are caught in the loops below, so the flag is not needed.
                let _ = fast.fill(p32, n32, [x, y, z], &mut g.bins);
            }
            _ => {
                let [x, y, z] = &g.xyz64;
                sorted.binner.fill(p, n, [x, y, z], &mut g.bins);
            }
        }
        let len = g.idx.len();
        let (bins, idx) = (&g.bins[..len], &g.idx[..len]);
        // The bin of candidate `i`, redone exactly where the f32 binner marked it.
        let exact = |i: usize| -> usize { sorted.exact_bin(p, n, idx[i] as usize) };
        let bin = |i: usize| -> usize {
            let b = bins[i];
            if b == REDO { exact(i) } else { b as usize }
        };
        match sorted.params.kind {
            SpinKind::Counts => {
                // Consecutive candidates are close, so they often share a bin; counting
                // alternate ones in two tables keeps each increment from waiting on the
                // previous one's store. Marks to redo land in the last slot, unread by the
                // word; they are found afterwards, [`PAD`] candidates at a time.
                let mask = self.slots - 1;
                let (even, odd) = self.count.split_at_mut(self.slots);
                let (even, odd) = (&mut even[..=mask], &mut odd[..=mask]);
                let mut quads = bins.chunks_exact(4);
                for b in &mut quads {
                    even[b[0] as usize & mask] += 1;
                    odd[b[1] as usize & mask] += 1;
                    even[b[2] as usize & mask] += 1;
                    odd[b[3] as usize & mask] += 1;
                }
                for &b in quads.remainder() {
                    even[b as usize & mask] += 1;
                }
                let mut left = even[mask] + odd[mask];
                for (c, chunk) in bins.chunks(PAD).enumerate() {
                    if left == 0 {
                        break;
                    }
                    // Bins are below 2^22, so only a mark has the top bit (an OR-reduction,
                    // on vector lanes).
                    if chunk.iter().fold(0, |any, &b| any | b) & REDO_BIT != 0 {
                        for (i, &b) in chunk.iter().enumerate() {
                            if b == REDO {
                                even[exact(c * PAD + i) & mask] += 1;
                                left -= 1;
                            }
                        }
                    }
                }
            }
            SpinKind::Angles => {
                for (i, &k) in idx.iter().enumerate() {
                    let b = bin(i);
                    if let (Some(m), true) = (sorted.normals[k as usize], b < self.bins) {
                        let c = (n[0] * m[0] + n[1] * m[1] + n[2] * m[2]).clamp(-1.0, 1.0);
                        self.angle_sum[b] += c.acos().to_degrees();
                        self.angle_n[b] += 1;
                    }
                }
            }
        }
    }

    fn word(&self, params: &SpinParams) -> Word {
        let v = params.levels;
        let bins = params.raster * params.raster;
        match params.kind {
            SpinKind::Counts => {
                let (even, odd) = self.count.split_at(self.slots);
                let count = || even[..bins].iter().zip(&odd[..bins]).map(|(a, b)| a + b);
                let max = count().max().unwrap_or(0).max(1);
                // Empty and fullest bins without the division: 0 / max and max / max are
                // exactly 0 and 1, so `level` would give 0 and v − 1.
                count()
                    .map(|c| match c {
                        0 => 0,
                        c if c == max => (v - 1) as u16,
                        c => level(f64::from(c) / f64::from(max), v),
                    })
                    .collect()
            }
            SpinKind::Angles => self.angle_sum[..bins]
                .iter()
                .zip(&self.angle_n[..bins])
                .map(|(&sum, &n)| {
                    if n == 0 {
                        v as u16
                    } else {
                        level(sum / f64::from(n) / 180.0, v)
                    }
                })
                .collect(),
        }
    }
}

/// The points in pencil order with their normals, for the binning loops.
struct Sorted<'a> {
    grid: Pencils,
    binner: Binner,
    /// The `f32` binner and coordinates (relative to the cloud's centre), when it applies.
    fast: Option<(Binner32, [Vec<f32>; 3])>,
    /// The `f32` frame's origin.
    origin: [f64; 3],
    normals: Vec<Option<[f64; 3]>>,
    params: &'a SpinParams,
}

impl Sorted<'_> {
    /// The bin of sorted point `k` in the image of `p` with normal `n` by the exact formula,
    /// for the rare neighbours the `f32` binner marks (out of line, to keep the loops tight).
    #[cold]
    #[inline(never)]
    fn exact_bin(&self, p: &[f64; 3], n: &[f64; 3], k: usize) -> usize {
        let (alpha, beta) = Binner::alpha_beta(p, n, self.grid.point(k));
        bin_or_outside(alpha, beta, self.binner.s, self.binner.k)
    }
}

/// The gathered candidates are padded to a multiple of this (of AVX2's eight `f32` lanes, with
/// room for a compiler that unrolls the loop four times), so the binning loop has no scalar
/// tail; it is also the block size of the search for marks to redo.
const PAD: usize = 32;

/// The candidate neighbours of a group of points, gathered from the pencil runs into one
/// contiguous structure of arrays, so that every point of the group bins them in one long
/// vector loop: their sorted positions, their `f32` coordinates where the `f32` binner applies
/// (`f64` ones where it does not), and a bin buffer. The coordinates are padded to a multiple
/// of [`PAD`] with copies of the last candidate (binned, never counted).
#[derive(Default)]
struct Gathered {
    idx: Vec<u32>,
    xyz32: [Vec<f32>; 3],
    xyz64: [Vec<f64>; 3],
    bins: Vec<u32>,
}

impl Gathered {
    fn clear(&mut self) {
        self.idx.clear();
        self.xyz32.iter_mut().for_each(Vec::clear);
        self.xyz64.iter_mut().for_each(Vec::clear);
    }

    fn push_run(&mut self, sorted: &Sorted<'_>, run: Range<usize>) {
        self.idx.extend(run.clone().map(|k| k as u32));
        match &sorted.fast {
            Some((_, xyz32)) => {
                for (dst, src) in self.xyz32.iter_mut().zip(xyz32) {
                    dst.extend_from_slice(&src[run.clone()]);
                }
            }
            None => {
                for (dst, src) in self.xyz64.iter_mut().zip(&sorted.grid.xyz) {
                    dst.extend_from_slice(&src[run.clone()]);
                }
            }
        }
    }

    /// Pads the coordinates and sizes the bin buffer.
    fn pad(&mut self) {
        let len = self.idx.len();
        let padded = len.div_ceil(PAD) * PAD;
        fn fill<T: Copy>(v: &mut Vec<T>, padded: usize) {
            if let Some(&last) = v.last() {
                v.resize(padded, last);
            }
        }
        self.xyz32.iter_mut().for_each(|v| fill(v, padded));
        self.xyz64.iter_mut().for_each(|v| fill(v, padded));
        self.bins.resize(padded, 0);
    }
}

/// At most this many consecutive points of a pencil share one pencil walk and one gathered
/// candidate set ...
const GROUP_POINTS: usize = 32;

/// ... and their coordinates along the pencil span at most this many cross-sections ...
const GROUP_LENGTH: f64 = 1.0;

/// ... and their normals differ from the first one's by at most this much (`|n − n₀|`).
const NORMAL_SPREAD: f64 = 0.2;

/// The spin-image word of every point, using the given points as neighbours.
///
/// `normals[i]` is point `i`'s normal; points without one get `None`.
pub fn words(
    points: &[[f64; 3]],
    normals: &[Option<[f64; 3]>],
    params: &SpinParams,
) -> Result<Vec<Option<Word>>, SpinError> {
    if normals.len() != points.len() {
        return Err(SpinError::LengthMismatch {
            points: points.len(),
            normals: normals.len(),
        });
    }
    if u32::try_from(points.len()).is_err() {
        return Err(SpinError::TooManyPoints(points.len()));
    }
    words_in_groups(points, normals, params, GROUP_POINTS, true)
}

/// [`words`] with groups of at most `group_points` points sharing a pencil walk (1: each
/// point walks alone), binning in `f32` where that is exact enough unless `f32_binning` is
/// false (for the tests: the same words either way).
fn words_in_groups(
    points: &[[f64; 3]],
    normals: &[Option<[f64; 3]>],
    params: &SpinParams,
    group_points: usize,
    f32_binning: bool,
) -> Result<Vec<Option<Word>>, SpinError> {
    if points.is_empty() {
        return Ok(Vec::new());
    }
    let s = params.support;
    let grid =
        Pencils::new(points, s * CELL_FRACTION).ok_or(SpinError::TooManyPoints(points.len()))?;
    let sorted_normals: Vec<Option<[f64; 3]>> =
        grid.index.iter().map(|&i| normals[i as usize]).collect();
    // Every neighbour inside the support has alpha² + beta² < 2s²; the ball is widened by a
    // hair so that rounding of √2·s cannot cut one off (candidates are re-checked exactly).
    let ball = std::f64::consts::SQRT_2 * s * (1.0 + 1e-12);
    let groups = groups(&grid, &sorted_normals, s, ball, group_points);
    let (lo, hi) = crate::cloud::bounding_box(points).unwrap_or(([0.0; 3], [0.0; 3]));
    let origin = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let xyz32: [Vec<f32>; 3] = [0, 1, 2].map(|k| {
        grid.xyz[k]
            .iter()
            .map(|&v| (v - origin[k]) as f32)
            .collect()
    });
    let radius = xyz32
        .iter()
        .flatten()
        .fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
    // How far a candidate can lie from a point of its group: a pencil is visited when its
    // cross-section comes within e ≤ r of the group's centre (r the group's ball, `ball` +
    // `spread`), and its run spans ±sqrt(r² − e²) along the axis (plus rounding slack), so
    // |x − centre|² ≤ (e + √2·cell)² + r² − e² ≤ (r + √2·cell)²; each point of the group lies
    // within `spread` of the centre.
    let spread = groups.iter().map(|g| g.spread).fold(0.0f64, f64::max);
    let reach = ball + 2.0 * spread + 2.0 * grid.cell() + 1e-6;
    let fast = Binner32::new(s, params.raster, radius, reach)
        .filter(|_| f32_binning)
        .map(|b| (b, xyz32));
    let sorted = Sorted {
        normals: sorted_normals,
        grid,
        binner: Binner::new(s, params.raster),
        fast,
        origin,
        params,
    };
    let axes = sorted.grid.axes();
    let bins = params.raster * params.raster;
    let in_order: Vec<Vec<Option<Word>>> = groups
        .into_par_iter()
        .map_init(
            || (Accumulator::new(bins, params.kind), Gathered::default()),
            |(acc, gathered), group| {
                let Some(normal) = group.normal else {
                    return vec![None; group.points.len()];
                };
                gathered.clear();
                sorted.grid.query(
                    &group.centre,
                    group.ball,
                    |delta, h| cylinder(&normal, axes, group.radii, delta, h),
                    |run| gathered.push_run(&sorted, run),
                );
                gathered.pad();
                group
                    .points
                    .map(|k| {
                        let n = sorted.normals[k]?;
                        let p = sorted.grid.point(k);
                        acc.clear();
                        let p32 = [0, 1, 2].map(|j| (p[j] - sorted.origin[j]) as f32);
                        let n32 = n.map(|c| c as f32);
                        let fast = sorted.fast.as_ref().map(|_| (&p32, &n32));
                        acc.add_gathered(&sorted, gathered, (&p, &n), fast);
                        Some(acc.word(params))
                    })
                    .collect()
            },
        )
        .collect();
    let mut out = vec![None; points.len()];
    for (w, &i) in in_order.into_iter().flatten().zip(&sorted.grid.index) {
        out[i as usize] = w;
    }
    Ok(out)
}

/// The points in groups of consecutive ones of a pencil ([`Group`]): at most `group_points` of
/// them, spanning at most [`GROUP_LENGTH`] cross-sections along the pencil, with normals
/// within [`NORMAL_SPREAD`] of the first one's.
fn groups(
    grid: &Pencils,
    normals: &[Option<[f64; 3]>],
    s: f64,
    ball: f64,
    group_points: usize,
) -> Vec<Group> {
    let group_length = GROUP_LENGTH * grid.cell();
    let along = &grid.xyz[grid.axes()[0]];
    let mut groups: Vec<Group> = Vec::new();
    for pencil in grid.pencils() {
        let mut start = pencil.start;
        while start < pencil.end {
            let mut first = normals[start];
            let mut end = start + 1;
            while end < pencil.end
                && end - start < group_points
                && along[end] - along[start] <= group_length
            {
                match (first, normals[end]) {
                    (Some(f), Some(n)) if distance(&f, &n) > NORMAL_SPREAD => break,
                    (None, n) => first = n,
                    _ => {}
                }
                end += 1;
            }
            groups.push(Group::new(grid, normals, start..end, s, ball));
            start = end;
        }
    }
    groups
}

/// `|a − b|`.
fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Consecutive sorted points that share one pencil walk, and the region it must cover: every
/// neighbour in the support cylinder of any of its points (with a normal) lies in the ball of
/// radius `ball` around `centre` and in the cylinder of radii `radii` around the line through
/// `centre` along `normal`.
///
/// With `D` = `spread` (the largest distance of such a point `p` from the centre `c`) and `ε`
/// the largest `|n − n̄|` of their normals from the group's `n̄`: a neighbour `x` of `p` has
/// `|x − p|² = alpha² + beta² < 2s²`, so `|x − c| < √2·s + D`; its height `n̄·(x − c) =
/// n·(x − p) + (n̄ − n)·(x − p) + n̄·(p − c)` is below `s + √2·s·ε + D` in absolute value; and
/// its distance from the line `c + t·n̄` is at most its distance `alpha < s` from `p + beta·n`
/// plus that point's from `c + beta·n̄`, `|p − c| + |beta|·|n − n̄| < D + s·ε`. The bounds are
/// widened by a relative 1e-9 for rounding (and normals a rounding off unit length).
struct Group {
    points: Range<usize>,
    centre: [f64; 3],
    normal: Option<[f64; 3]>,
    spread: f64,
    ball: f64,
    radii: [f64; 2],
}

impl Group {
    fn new(
        grid: &Pencils,
        normals: &[Option<[f64; 3]>],
        points: Range<usize>,
        s: f64,
        ball: f64,
    ) -> Self {
        let with_normal = || {
            points
                .clone()
                .filter_map(|k| normals[k].map(|n| (grid.point(k), n)))
        };
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for (p, _) in with_normal() {
            for j in 0..3 {
                lo[j] = lo[j].min(p[j]);
                hi[j] = hi[j].max(p[j]);
            }
        }
        let centre = [0, 1, 2].map(|j| 0.5 * (lo[j] + hi[j]));
        let normal = with_normal().next().map(|(_, n)| n);
        let (mut spread, mut eps) = (0.0f64, 0.0f64);
        if let Some(m) = normal {
            for (p, n) in with_normal() {
                spread = spread.max(distance(&p, &centre));
                eps = eps.max(distance(&n, &m));
            }
        }
        let widen = |x: f64| x * (1.0 + 1e-9) + 1e-12;
        Self {
            centre,
            normal,
            spread: widen(spread),
            ball: widen(ball + spread),
            radii: [
                widen(s + spread + s * eps),
                widen(s + spread + std::f64::consts::SQRT_2 * s * eps),
            ],
            points,
        }
    }
}

/// Words of every segment, with normals and spin images computed within each segment.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SegmentFeatures {
    /// Per segment, `(point index in the cloud, word)` for its points that have a word.
    pub words: Vec<SegmentWords>,
    /// Per point of the cloud, its normal (`None` outside segments or where none was found).
    pub normals: Vec<Option<[f64; 3]>>,
    /// Segment points whose neighbourhood had fewer than 3 points (no normal, no word).
    pub too_few_neighbours: usize,
    /// Segment points whose neighbourhood was collinear or coincident (no normal, no word).
    pub degenerate: usize,
}

/// Normals and spin-image words of every segment of `cloud`, each computed from the points of
/// its own segment only (thesis §4.2–4.3: segments are the documents).
pub fn segment_words(
    cloud: &Cloud,
    segments: &[Vec<usize>],
    normal_params: &NormalParams,
    params: &SpinParams,
) -> Result<SegmentFeatures, SpinError> {
    let mut out = SegmentFeatures {
        normals: vec![None; cloud.len()],
        ..SegmentFeatures::default()
    };
    for (s, members) in segments.iter().enumerate() {
        if let Some(&point) = members.iter().find(|&&i| i >= cloud.len()) {
            return Err(SpinError::PointOutOfRange {
                segment: s,
                point,
                points: cloud.len(),
            });
        }
        let sub = cloud.select(members);
        let n = normals::estimate(&sub, normal_params)?;
        out.too_few_neighbours += n.too_few;
        out.degenerate += n.degenerate;
        let w = words(sub.positions(), &n.normals, params)?;
        for (&i, normal) in members.iter().zip(&n.normals) {
            out.normals[i] = *normal;
        }
        out.words.push(
            members
                .iter()
                .zip(w)
                .filter_map(|(&i, w)| w.map(|w| (i, w)))
                .collect(),
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_parameters() {
        assert_eq!(
            SpinParams::new(SpinKind::Counts, 0.0, 3, 5),
            Err(SpinError::Support(0.0))
        );
        assert_eq!(
            SpinParams::new(SpinKind::Counts, 0.2, 0, 5),
            Err(SpinError::Raster(0))
        );
        assert_eq!(
            SpinParams::new(SpinKind::Angles, 0.2, 3, 1),
            Err(SpinError::Levels(1))
        );
        assert_eq!(
            SpinParams::new(SpinKind::Angles, 0.2, 3, 5)
                .unwrap()
                .symbols(),
            6
        );
    }

    #[test]
    fn discretisation_rule() {
        assert_eq!(level(0.0, 5), 0);
        assert_eq!(level(0.199, 5), 0);
        assert_eq!(level(0.2, 5), 1);
        assert_eq!(level(0.999, 5), 4);
        assert_eq!(level(1.0, 5), 4);
        // alpha in [0, s) over columns, beta in [-s, s) over rows.
        assert_eq!(bin(0.0, 0.0, 1.0, 3), Some(3));
        assert_eq!(bin(0.5, -0.9, 1.0, 3), Some(1));
        assert_eq!(bin(0.99, 0.99, 1.0, 3), Some(8));
        assert_eq!(bin(1.0, 0.0, 1.0, 3), None);
        assert_eq!(bin(0.0, -1.0, 1.0, 3), None);
    }

    #[test]
    fn fast_binning_equals_the_exact_formula() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(4);
        for (s, k) in [(0.2, 8), (0.1, 3), (0.37, 7), (1.0, 2), (0.05, 255)] {
            let b = Binner::new(s, k);
            let kf = k as f64;
            let mut cases: Vec<(f64, f64)> = (0..20_000)
                .map(|_| {
                    (
                        rng.random_range(0.0..1.1 * s),
                        rng.random_range(-1.1 * s..1.1 * s),
                    )
                })
                .collect();
            // Bin edges and their neighbouring floats, where the two roundings could disagree.
            for j in 0..=k {
                let edge_a = j as f64 * s / kf;
                let edge_b = j as f64 * 2.0 * s / kf - s;
                for e in [edge_a, edge_a.next_up(), edge_a.next_down()] {
                    for f in [edge_b, edge_b.next_up(), edge_b.next_down(), 0.0] {
                        cases.push((e.max(0.0), f));
                    }
                }
            }
            // As neighbours of the origin with normal +z, binned CHUNK at a time.
            let n = [0.0, 0.0, 1.0];
            for chunk in cases.chunks(CHUNK) {
                let xs: Vec<f64> = chunk.iter().map(|c| c.0).collect();
                let zs: Vec<f64> = chunk.iter().map(|c| c.1).collect();
                let ys = vec![0.0; chunk.len()];
                let mut got = vec![0; chunk.len()];
                b.fill(&[0.0; 3], &n, [&xs, &ys, &zs], &mut got);
                for (i, &g) in got.iter().enumerate() {
                    let (alpha, beta) = Binner::alpha_beta(&[0.0; 3], &n, [xs[i], 0.0, zs[i]]);
                    assert_eq!(
                        g as usize,
                        bin_or_outside(alpha, beta, s, k),
                        "s {s} k {k} alpha {alpha:e} beta {beta:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn f32_binning_with_redos_equals_the_exact_formula() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(9);
        // Far from the f32 frame's origin, so that the coordinates' rounding matters.
        let origin = [31.7, -18.2, 4.9];
        let radius = 40.0;
        for (s, k) in [(0.2, 8), (0.1, 3), (0.37, 7), (0.2, 2), (0.5, 16)] {
            let reach = std::f64::consts::SQRT_2 * s + 2.0 * 0.3 * s;
            let fast = Binner32::new(s, k, radius, reach).expect("fast path applies");
            let exact = Binner::new(s, k);
            let kf = k as f64;
            for _ in 0..40 {
                let p = [0, 1, 2].map(|j| origin[j] + rng.random_range(-8.0..8.0));
                let n = {
                    let v: [f64; 3] = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
                    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    v.map(|c| c / l)
                };
                // A unit vector perpendicular to n, and a second one.
                let t = {
                    let a = if n[0].abs() < 0.9 {
                        [1.0, 0.0, 0.0]
                    } else {
                        [0.0, 1.0, 0.0]
                    };
                    let c = [
                        n[1] * a[2] - n[2] * a[1],
                        n[2] * a[0] - n[0] * a[2],
                        n[0] * a[1] - n[1] * a[0],
                    ];
                    let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                    c.map(|v| v / l)
                };
                let mut xs = Vec::new();
                for _ in 0..CHUNK {
                    // Random, on a column edge, or on a row edge (give or take an ulp).
                    let mut alpha = rng.random_range(0.0..1.2 * s);
                    let mut beta = rng.random_range(-1.2 * s..1.2 * s);
                    match rng.random_range(0..3) {
                        0 => alpha = f64::from(rng.random_range(0..=k as u32)) * s / kf,
                        1 => beta = f64::from(rng.random_range(0..=k as u32)) * 2.0 * s / kf - s,
                        _ => {}
                    }
                    xs.push([0, 1, 2].map(|j| p[j] + alpha * t[j] + beta * n[j]));
                }
                xs.push(p);
                let col = |j: usize| -> Vec<f64> { xs.iter().map(|x| x[j]).collect() };
                let col32 = |j: usize| -> Vec<f32> {
                    xs.iter().map(|x| (x[j] - origin[j]) as f32).collect()
                };
                let (c64, c32) = ([col(0), col(1), col(2)], [col32(0), col32(1), col32(2)]);
                let p32 = [0, 1, 2].map(|j| (p[j] - origin[j]) as f32);
                let mut got = vec![0; xs.len()];
                fast.fill(
                    &p32,
                    &n.map(|c| c as f32),
                    [&c32[0], &c32[1], &c32[2]],
                    &mut got,
                );
                // The baseline build of the loop agrees with the one `fill` picked (AVX2
                // where the processor has it).
                let mut baseline = vec![0; xs.len()];
                fast.fill_lanes(
                    &p32,
                    &n.map(|c| c as f32),
                    [&c32[0], &c32[1], &c32[2]],
                    &mut baseline,
                );
                assert_eq!(got, baseline);
                let mut want = vec![0; xs.len()];
                exact.fill(&p, &n, [&c64[0], &c64[1], &c64[2]], &mut want);
                for (i, g) in got.iter().enumerate() {
                    let (alpha, beta) = Binner::alpha_beta(&p, &n, xs[i]);
                    let w = bin_or_outside(alpha, beta, s, k) as u32;
                    assert_eq!(want[i], w);
                    assert!(
                        *g == REDO || *g == w,
                        "s {s} k {k} alpha {alpha} beta {beta}"
                    );
                }
            }
        }
    }

    #[test]
    fn shared_walks_give_the_per_point_words() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(11);
        // A roof (two noisy planes meeting at a ridge, where the normals turn, so groups split
        // there), a dense blob and scattered points, 12 m from the origin.
        let mut pts = Vec::new();
        for _ in 0..2500 {
            let (x, y): (f64, f64) = (rng.random_range(-0.6..0.6), rng.random_range(0.0..1.0));
            let z = 1.0 - 0.7 * x.abs() + rng.random_range(-0.004..0.004);
            pts.push([12.0 + x, -3.0 + y, z]);
        }
        for _ in 0..400 {
            pts.push([0, 1, 2].map(|j| [12.3, -2.5, 1.2][j] + rng.random_range(0.0..0.1)));
        }
        for _ in 0..100 {
            pts.push([
                rng.random_range(10.0..14.0),
                rng.random_range(-4.0..-1.0),
                rng.random_range(0.0..2.0),
            ]);
        }
        let cloud = Cloud::new(pts.clone(), [12.0, -2.5, 5.0]).unwrap();
        let mut normals = normals::estimate(&cloud, &NormalParams::new(0.08).unwrap())
            .unwrap()
            .normals;
        // Some points without a normal, so that groups mix both.
        for n in normals.iter_mut().step_by(7) {
            *n = None;
        }
        for (kind, s, k, v) in [
            (SpinKind::Counts, 0.2, 8, 9),
            (SpinKind::Counts, 0.15, 3, 5),
            (SpinKind::Angles, 0.2, 3, 9),
            (SpinKind::Angles, 0.1, 5, 27),
        ] {
            let params = SpinParams::new(kind, s, k, v).unwrap();
            // The groups do share walks here, and some split where the normals turn.
            let grid = Pencils::new(&pts, s * CELL_FRACTION).unwrap();
            let sorted: Vec<_> = grid.index.iter().map(|&i| normals[i as usize]).collect();
            let groups = groups(
                &grid,
                &sorted,
                s,
                std::f64::consts::SQRT_2 * s,
                GROUP_POINTS,
            );
            assert!(groups.len() * 2 < pts.len(), "{} groups", groups.len());
            assert!(groups.iter().any(|g| g.radii[0] > s + g.spread + 0.01));
            let alone = words_in_groups(&pts, &normals, &params, 1, true).unwrap();
            assert!(alone.iter().filter(|w| w.is_some()).count() > 2000);
            for (group, f32_binning) in [(GROUP_POINTS, true), (GROUP_POINTS, false), (1, false)] {
                let shared = words_in_groups(&pts, &normals, &params, group, f32_binning).unwrap();
                assert!(
                    shared == alone,
                    "{kind:?} s {s} k {k}: groups of {group}, f32 {f32_binning}"
                );
            }
            assert_eq!(words(&pts, &normals, &params).unwrap(), alone);
        }
    }

    #[test]
    fn hand_computed_words() {
        // p at the origin, normal +z; s = 1, k = 2, v = 4.
        // Neighbours: (0.5, 0, 0.5) → alpha 0.5, beta 0.5 → row 1 col 1 (bin 3), normal +x (90°);
        //             (0.2, 0, -0.5) → alpha 0.2, beta −0.5 → row 0 col 0 (bin 0), normal −z (180°);
        //             (0.1, 0, -0.6) → bin 0, no normal; (3, 0, 0) outside.
        // p itself: alpha 0, beta 0 → row 1 col 0 (bin 2), angle 0.
        let pts = [
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.5],
            [0.2, 0.0, -0.5],
            [0.1, 0.0, -0.6],
            [3.0, 0.0, 0.0],
        ];
        let normals = [
            Some([0.0, 0.0, 1.0]),
            Some([1.0, 0.0, 0.0]),
            Some([0.0, 0.0, -1.0]),
            None,
            Some([0.0, 0.0, 1.0]),
        ];
        let t1 = SpinParams::new(SpinKind::Counts, 1.0, 2, 4).unwrap();
        let w = words(&pts, &normals, &t1).unwrap();
        // counts [2, 0, 1, 1] / 2 → [1, 0, .5, .5] → levels [3, 0, 2, 2].
        assert_eq!(w[0].as_deref(), Some(&[3, 0, 2, 2][..]));
        assert_eq!(w[3], None);
        let t2 = SpinParams::new(SpinKind::Angles, 1.0, 2, 4).unwrap();
        let w = words(&pts, &normals, &t2).unwrap();
        // bin 0: 180° → level 3; bin 1: empty → 4; bin 2: 0° → 0; bin 3: 90° → 2.
        assert_eq!(w[0].as_deref(), Some(&[3, 4, 0, 2][..]));
    }
}
