//! Surface normals by PCA over all neighbours within a radius (thesis §4.3: a 15 cm patch).
//!
//! The neighbourhood of `p` is every point `x` of the cloud with `|x − p| ≤ radius`, `p` itself
//! included. Its covariance's eigenvector of the smallest eigenvalue is the normal, flipped to
//! point toward the sensor origin `p` was seen from (`n · (o − p) ≥ 0`): a scanner only sees
//! surfaces facing it. A point gets no normal, counted in the report, when its neighbourhood
//! has fewer than 3 points or is degenerate (all points on one line or at one spot: the
//! second-largest eigenvalue is ≤ 1e-10 × the largest), so no arbitrary or NaN normal escapes.
//!
//! Neighbourhoods are streamed: each radius query's points are folded into running sums
//! (relative to `p`, which keeps the sums small) and never stored, so memory does not grow with
//! the neighbourhood size. The points are sorted into pencils (the crate's private `pencils` module) so that a
//! neighbourhood is read as a few contiguous runs; queries run in parallel with rayon, in that
//! sorted order. The smallest eigenvector comes in closed form where that is accurate, else from
//! nalgebra's iterative solver.

use nalgebra::{Matrix3, SymmetricEigen};
use rayon::prelude::*;

use std::ops::Range;

use crate::cloud::Cloud;
use crate::pencils::{self, Pencils};

/// The radius the thesis uses.
pub const DEFAULT_RADIUS: f64 = 0.15;

/// Errors of normal estimation.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum NormalError {
    /// The radius is not a positive finite distance.
    #[error("normal radius must be positive and finite, got {0}")]
    Radius(f64),
    /// The cloud is too large for the k-d tree's 32-bit indices.
    #[error("{0} points exceed the k-d tree's 32-bit index")]
    TooManyPoints(usize),
}

/// Validated normal-estimation parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    radius: f64,
}

impl NormalParams {
    /// PCA over all neighbours within `radius` metres.
    pub fn new(radius: f64) -> Result<Self, NormalError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(NormalError::Radius(radius));
        }
        Ok(Self { radius })
    }

    /// The neighbourhood radius in metres.
    pub fn radius(&self) -> f64 {
        self.radius
    }
}

impl Default for NormalParams {
    fn default() -> Self {
        Self {
            radius: DEFAULT_RADIUS,
        }
    }
}

/// Normals of a cloud, and which points have none.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Normals {
    /// One entry per point: a unit normal toward the sensor, or `None`.
    pub normals: Vec<Option<[f64; 3]>>,
    /// Points whose neighbourhood had fewer than 3 points.
    pub too_few: usize,
    /// Points whose neighbourhood was collinear or coincident.
    pub degenerate: usize,
}

/// Pencil cross-section as a fraction of the radius: smaller cells fit the ball closer but cost
/// more pencils per query (on 3DTK scan000, 0.3–0.8 measured within a few per cent).
const CELL_FRACTION: f64 = 0.4;

/// The coordinate pairs of the upper triangle, in the order of [`Moments::ss`].
const PAIRS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// Running sums of a neighbourhood, relative to the query point.
#[derive(Clone, Copy, Default)]
struct Moments {
    n: f64,
    s: [f64; 3],
    /// xx, xy, xz, yy, yz, zz.
    ss: [f64; 6],
}

impl Moments {
    /// Adds the points of sorted run `run` within `r2` of `p`. Points outside are added with
    /// weight 0, which leaves every sum unchanged, so the loop has no branch.
    fn add_run(&mut self, xyz: &[Vec<f64>; 3], run: Range<usize>, p: &[f64; 3], r2: f64) {
        let (xs, ys, zs) = (&xyz[0][run.clone()], &xyz[1][run.clone()], &xyz[2][run]);
        // Two lanes of sums, for even and odd points, so the loop runs on vector registers;
        // they are added up at the end.
        let mut n = [0.0f64; 2];
        let mut s = [[0.0f64; 2]; 3];
        let mut ss = [[0.0f64; 2]; 6];
        let mut pairs = xs
            .chunks_exact(2)
            .zip(ys.chunks_exact(2))
            .zip(zs.chunks_exact(2));
        for ((x, y), z) in &mut pairs {
            for l in 0..2 {
                let d = [x[l] - p[0], y[l] - p[1], z[l] - p[2]];
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let m = if d2 <= r2 { 1.0 } else { 0.0 };
                let w = [m * d[0], m * d[1], m * d[2]];
                n[l] += m;
                s[0][l] += w[0];
                s[1][l] += w[1];
                s[2][l] += w[2];
                ss[0][l] += w[0] * d[0];
                ss[1][l] += w[0] * d[1];
                ss[2][l] += w[0] * d[2];
                ss[3][l] += w[1] * d[1];
                ss[4][l] += w[1] * d[2];
                ss[5][l] += w[2] * d[2];
            }
        }
        if xs.len() % 2 == 1 {
            let k = xs.len() - 1;
            let d = [xs[k] - p[0], ys[k] - p[1], zs[k] - p[2]];
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2 {
                n[0] += 1.0;
                for a in 0..3 {
                    s[a][0] += d[a];
                }
                for (k, (a, b)) in PAIRS.into_iter().enumerate() {
                    ss[k][0] += d[a] * d[b];
                }
            }
        }
        self.n += n[0] + n[1];
        for (total, lanes) in self.s.iter_mut().zip(&s) {
            *total += lanes[0] + lanes[1];
        }
        for (total, lanes) in self.ss.iter_mut().zip(&ss) {
            *total += lanes[0] + lanes[1];
        }
    }

    /// The number of points added.
    fn count(&self) -> usize {
        // n counts whole points exactly (far below 2^53).
        self.n as usize
    }

    /// The covariance (divided by n; the scale does not move the eigenvectors), upper triangle
    /// in the order of `ss`.
    fn covariance(&self) -> [f64; 6] {
        let n = self.n;
        let m = self.s.map(|v| v / n);
        let mut c = [0.0; 6];
        for (k, (r, col)) in PAIRS.into_iter().enumerate() {
            c[k] = self.ss[k] / n - m[r] * m[col];
        }
        c
    }
}

/// What a neighbourhood yields.
enum Estimate {
    Normal([f64; 3]),
    TooFew,
    Degenerate,
}

fn full(c: &[f64; 6]) -> Matrix3<f64> {
    Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5])
}

/// The unit eigenvector of the smallest eigenvalue and the two larger eigenvalues, in closed
/// form (Smith 1961: the eigenvalues from the trace, the deviator's norm and its determinant;
/// the eigenvector as the longest cross product of two rows of `C − λI`). `None` where that is
/// not accurate to far better than 1e-9 — eigenvalues within 1e-3 of the largest of each
/// other, or a nearly degenerate matrix — and nalgebra's iterative solver decides instead.
fn closed_form(c: &[f64; 6]) -> Option<([f64; 3], f64, f64)> {
    let q = (c[0] + c[3] + c[5]) / 3.0;
    let (a, d, f) = (c[0] - q, c[3] - q, c[5] - q);
    let off = c[1] * c[1] + c[2] * c[2] + c[4] * c[4];
    let p2 = (a * a + d * d + f * f + 2.0 * off) / 6.0;
    if p2.is_nan() || p2 <= 0.0 {
        return None;
    }
    let p = p2.sqrt();
    // det((C − qI) / p) / 2, clamped against rounding.
    let det = a * (d * f - c[4] * c[4]) - c[1] * (c[1] * f - c[4] * c[2])
        + c[2] * (c[1] * c[4] - d * c[2]);
    let half = (det / (2.0 * p * p2)).clamp(-1.0, 1.0);
    let phi = half.acos() / 3.0;
    let l_max = q + 2.0 * p * phi.cos();
    let l_min = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let l_mid = 3.0 * q - l_max - l_min;
    if !(l_max > 0.0 && l_mid > 1e-6 * l_max && l_mid - l_min > 1e-3 * l_max) {
        return None;
    }
    let rows = [
        [c[0] - l_min, c[1], c[2]],
        [c[1], c[3] - l_min, c[4]],
        [c[2], c[4], c[5] - l_min],
    ];
    let cross = |u: &[f64; 3], v: &[f64; 3]| {
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    };
    let norm2 = |v: &[f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let best = [
        cross(&rows[0], &rows[1]),
        cross(&rows[0], &rows[2]),
        cross(&rows[1], &rows[2]),
    ]
    .into_iter()
    .max_by(|u, v| norm2(u).total_cmp(&norm2(v)))?;
    let len = norm2(&best).sqrt();
    // The rows span the plane of the two larger eigenvectors, so the longest cross product has
    // a length of the order of the gaps; far shorter means the rows were nearly parallel.
    if len.is_nan() || len <= 1e-3 * (l_mid - l_min) * (l_max - l_min) {
        return None;
    }
    Some((best.map(|v| v / len), l_mid, l_max))
}

/// The oriented normal of a covariance, or why there is none.
fn normal_from_covariance(cov: &[f64; 6], count: usize, toward: [f64; 3]) -> Estimate {
    if count < 3 {
        return Estimate::TooFew;
    }
    let mut n = match closed_form(cov) {
        Some((v, _, _)) => v,
        None => {
            let eig = SymmetricEigen::new(full(cov));
            let mut order = [0usize, 1, 2];
            order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
            let (l1, l2) = (eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]);
            if !(l2 > 0.0 && l1 > 1e-10 * l2) {
                return Estimate::Degenerate;
            }
            let v = eig.eigenvectors.column(order[0]);
            let len = v.norm();
            if !(len.is_finite() && len > 0.0) {
                return Estimate::Degenerate;
            }
            [v[0] / len, v[1] / len, v[2] / len]
        }
    };
    if n[0] * toward[0] + n[1] * toward[1] + n[2] * toward[2] < 0.0 {
        n = n.map(|c| -c);
    }
    Estimate::Normal(n)
}

/// Estimates the normal of every point of `cloud` from its neighbours in `cloud`.
pub fn estimate(cloud: &Cloud, params: &NormalParams) -> Result<Normals, NormalError> {
    let points = cloud.positions();
    if u32::try_from(points.len()).is_err() {
        return Err(NormalError::TooManyPoints(points.len()));
    }
    if points.is_empty() {
        return Ok(Normals::default());
    }
    let r = params.radius;
    let grid =
        Pencils::new(points, r * CELL_FRACTION).ok_or(NormalError::TooManyPoints(points.len()))?;
    let r2 = r * r;
    // Queries in sorted order, so consecutive ones read the same pencils.
    let sorted: Vec<Estimate> = (0..grid.len())
        .into_par_iter()
        .map(|k| {
            let p = grid.point(k);
            let mut m = Moments::default();
            grid.query(&p, r, pencils::ball, |run| {
                m.add_run(&grid.xyz, run, &p, r2)
            });
            let o = cloud.origin_of(grid.index[k] as usize);
            normal_from_covariance(
                &m.covariance(),
                m.count(),
                [o[0] - p[0], o[1] - p[1], o[2] - p[2]],
            )
        })
        .collect();
    let mut out = Normals {
        normals: vec![None; points.len()],
        ..Normals::default()
    };
    for (e, &i) in sorted.into_iter().zip(&grid.index) {
        match e {
            Estimate::Normal(n) => out.normals[i as usize] = Some(n),
            Estimate::TooFew => out.too_few += 1,
            Estimate::Degenerate => out.degenerate += 1,
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_radius() {
        assert_eq!(NormalParams::new(0.0), Err(NormalError::Radius(0.0)));
        assert!(NormalParams::new(f64::INFINITY).is_err());
        assert_eq!(NormalParams::default().radius(), 0.15);
    }

    #[test]
    fn closed_form_agrees_with_nalgebra_or_declines() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(8);
        let mut used = 0;
        for case in 0..2000 {
            // Point sets from flat patches to blobs: spreads along three random axes.
            let spread = [1.0, rng.random_range(0.01..1.0), rng.random_range(0.0..0.3)];
            let mut m = Moments::default();
            let pts: Vec<[f64; 3]> = (0..50)
                .map(|_| spread.map(|s| s * rng.random_range(-1.0..1.0)))
                .collect();
            let (ca, cb) = (
                rng.random_range(-3.0..3.0f64),
                rng.random_range(-3.0..3.0f64),
            );
            let rot = |p: &[f64; 3]| {
                let (x, y) = (
                    ca.cos() * p[0] - ca.sin() * p[1],
                    ca.sin() * p[0] + ca.cos() * p[1],
                );
                [
                    x,
                    cb.cos() * y - cb.sin() * p[2],
                    cb.sin() * y + cb.cos() * p[2],
                ]
            };
            let xyz = [0, 1, 2].map(|k| pts.iter().map(|p| rot(p)[k]).collect::<Vec<f64>>());
            m.add_run(&xyz, 0..pts.len(), &[0.0; 3], f64::INFINITY);
            let c = m.covariance();
            let eig = SymmetricEigen::new(full(&c));
            let v = eig.eigenvectors.column(eig.eigenvalues.imin());
            if let Some((n, _, _)) = closed_form(&c) {
                used += 1;
                let dot = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]).abs();
                assert!(dot > 1.0 - 1e-12, "case {case}: {n:?} vs {v:?}");
            }
        }
        assert!(used > 1500, "the closed form decides most cases: {used}");
        // A line and a single spot: declined, and nalgebra calls them degenerate.
        for c in [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0; 6]] {
            assert!(closed_form(&c).is_none());
            assert!(matches!(
                normal_from_covariance(&c, 5, [0.0, 0.0, 1.0]),
                Estimate::Degenerate
            ));
        }
    }

    #[test]
    fn hand_computed_plane_line_and_sparse_points() {
        // A 5 × 5 grid in z = 1 seen from above the origin, a 4-point line, one lone point.
        let mut pts = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                pts.push([f64::from(i) * 0.05, f64::from(j) * 0.05, 1.0]);
            }
        }
        for i in 0..4 {
            pts.push([5.0 + f64::from(i) * 0.05, 0.0, 0.0]);
        }
        pts.push([-5.0, 0.0, 0.0]);
        let cloud = Cloud::new(pts, [0.0, 0.0, 3.0]).unwrap();
        let n = estimate(&cloud, &NormalParams::new(0.15).unwrap()).unwrap();
        for k in 0..25 {
            let v = n.normals[k].unwrap();
            assert!(
                v[0].abs() < 1e-12 && v[1].abs() < 1e-12 && (v[2] - 1.0).abs() < 1e-12,
                "point {k}: {v:?}"
            );
        }
        assert!(n.normals[25..].iter().all(Option::is_none));
        assert_eq!((n.too_few, n.degenerate), (1, 4));
    }
}
