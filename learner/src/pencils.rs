//! Radius search for the stages with large neighbourhoods (normals, spin images): the points
//! sorted into "pencils", so that a neighbourhood is a few contiguous runs of memory.
//!
//! The two shorter axes of the bounding box carry a dense 2-D grid of square cells; a pencil
//! is the column of space over one cell, running along the longest axis, and holds its points
//! sorted along that axis. A query for the ball of radius `r` around `p` visits the pencils
//! whose cross-section comes within `r` of `p`, and in each one binary-searches the run of
//! points whose long-axis coordinate lies within `sqrt(r² − e²)` of `p`'s, `e` being the
//! distance from `p` to the pencil's cross-section: the union of the runs is the ball rounded
//! out to the cross-sections, much tighter than the cubes of a voxel grid. A caller can narrow
//! each run further (spin images keep only what can fall in their cylinder). Every run is a
//! superset: the caller re-checks each candidate with its exact `f64` condition, so results are
//! those of a brute-force search.
//!
//! Positions are kept in `f64` in the input's own axes (so the caller's arithmetic is the same as
//! a brute-force reference's), structure of arrays, in sorted order; `index` maps back.

use std::ops::Range;

/// Points sorted into pencils.
pub(crate) struct Pencils {
    /// The pencils' axis, then the two grid axes.
    axes: [usize; 3],
    cell: f64,
    origin: [f64; 2],
    dims: [usize; 2],
    /// Pencil `i·dims[1] + j` holds sorted positions `starts[..]..starts[.. + 1]`.
    starts: Vec<u32>,
    /// Sorted positions, one array per axis of the input.
    pub(crate) xyz: [Vec<f64>; 3],
    /// Sorted position → index in the input.
    pub(crate) index: Vec<u32>,
    /// Absolute slack covering the rounding of cell bounds and differences.
    slack: f64,
}

impl Pencils {
    /// Sorts `points` into pencils of cross-section `cell` × `cell` (coarsened if the grid would
    /// hold many more cells than points); `None` for more than `u32::MAX` points or a cell that
    /// is not positive and finite.
    pub(crate) fn new(points: &[[f64; 3]], cell: f64) -> Option<Self> {
        let n = u32::try_from(points.len()).ok()?;
        if !(cell.is_finite() && cell > 0.0) {
            return None;
        }
        let (lo, hi) = crate::cloud::bounding_box(points).unwrap_or(([0.0; 3], [0.0; 3]));
        let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        let mut axes = [0, 1, 2];
        axes.sort_by(|&i, &j| ext[j].total_cmp(&ext[i]));
        let [_, b, c] = axes;
        // A dense grid costs 4 bytes a cell: keep it within a few cells per point.
        let limit = 4.0 * f64::from(n) + 4096.0;
        let mut cell = cell;
        while (ext[b] / cell + 1.0) * (ext[c] / cell + 1.0) > limit {
            cell *= 2.0;
        }
        let dims = [(ext[b] / cell) as usize + 1, (ext[c] / cell) as usize + 1];
        let origin = [lo[b], lo[c]];
        let cell_of = |p: &[f64; 3]| -> usize {
            let i = (((p[b] - origin[0]) / cell) as usize).min(dims[0] - 1);
            let j = (((p[c] - origin[1]) / cell) as usize).min(dims[1] - 1);
            i * dims[1] + j
        };
        let ids: Vec<usize> = points.iter().map(cell_of).collect();
        let mut starts = vec![0u32; dims[0] * dims[1] + 1];
        for &id in &ids {
            starts[id + 1] += 1;
        }
        for k in 1..starts.len() {
            starts[k] += starts[k - 1];
        }
        let mut fill = starts.clone();
        let mut index = vec![0u32; points.len()];
        for (i, &id) in ids.iter().enumerate() {
            index[fill[id] as usize] = i as u32;
            fill[id] += 1;
        }
        let a = axes[0];
        for w in starts.windows(2) {
            index[w[0] as usize..w[1] as usize].sort_unstable_by(|&i, &j| {
                points[i as usize][a]
                    .total_cmp(&points[j as usize][a])
                    .then(i.cmp(&j))
            });
        }
        let xyz = [0, 1, 2].map(|k| index.iter().map(|&i| points[i as usize][k]).collect());
        let extent = lo.iter().chain(&hi).map(|v| v.abs()).fold(0.0f64, f64::max);
        Some(Self {
            axes,
            cell,
            origin,
            dims,
            starts,
            xyz,
            index,
            slack: 16.0 * f64::EPSILON * (extent + cell),
        })
    }

    /// The number of points.
    pub(crate) fn len(&self) -> usize {
        self.index.len()
    }

    /// Sorted point `k`.
    pub(crate) fn point(&self, k: usize) -> [f64; 3] {
        [self.xyz[0][k], self.xyz[1][k], self.xyz[2][k]]
    }

    /// The non-empty pencils, each as its range of sorted positions.
    pub(crate) fn pencils(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        self.starts
            .windows(2)
            .filter(|w| w[0] < w[1])
            .map(|w| w[0] as usize..w[1] as usize)
    }

    /// The pencils' cross-section (after any coarsening).
    pub(crate) fn cell(&self) -> f64 {
        self.cell
    }

    /// The pencils' axis, then the two grid axes.
    pub(crate) fn axes(&self) -> [usize; 3] {
        self.axes
    }

    /// Calls `visit(run)` with runs of sorted positions that together hold every point within
    /// `r` of `p` (and possibly more). `narrow(δ, h)` may narrow a pencil's run further: `δ` is
    /// the pencil's centre line minus `p` on the two grid axes, `h` bounds how far any of its
    /// points lies from that line (half the cross-section's diagonal plus rounding slack), and it
    /// returns the interval of `x_a − p_a` (`a` the pencils' axis) outside which none of the
    /// caller's points can lie, or `None` when the pencil holds none.
    pub(crate) fn query(
        &self,
        p: &[f64; 3],
        r: f64,
        mut narrow: impl FnMut([f64; 2], f64) -> Option<(f64, f64)>,
        mut visit: impl FnMut(Range<usize>),
    ) {
        let [a, b, c] = self.axes;
        let e = self.slack;
        let r2 = r * r;
        let h = self.cell * std::f64::consts::FRAC_1_SQRT_2 + e;
        let span = |q: f64, origin: f64, dim: usize| -> Option<(usize, usize)> {
            let lo = ((q - r - e - origin) / self.cell).floor();
            let hi = ((q + r + e - origin) / self.cell).floor();
            if hi < 0.0 || lo > (dim - 1) as f64 {
                return None;
            }
            Some((lo.max(0.0) as usize, (hi as usize).min(dim - 1)))
        };
        let Some((i0, i1)) = span(p[b], self.origin[0], self.dims[0]) else {
            return;
        };
        let Some((j0, j1)) = span(p[c], self.origin[1], self.dims[1]) else {
            return;
        };
        let along = &self.xyz[a];
        // Distance from q to the cell interval [lo, lo + cell], minus the slack.
        let gap = |q: f64, lo: f64| -> f64 { (lo - q).max(q - lo - self.cell).max(0.0) - e };
        for i in i0..=i1 {
            let lo_b = self.origin[0] + i as f64 * self.cell;
            let db = gap(p[b], lo_b).max(0.0);
            let row = i * self.dims[1];
            for j in j0..=j1 {
                let (s0, s1) = (
                    self.starts[row + j] as usize,
                    self.starts[row + j + 1] as usize,
                );
                if s0 == s1 {
                    continue;
                }
                let lo_c = self.origin[1] + j as f64 * self.cell;
                let dc = gap(p[c], lo_c).max(0.0);
                let rest = r2 - db * db - dc * dc;
                if rest < 0.0 {
                    continue;
                }
                let t = rest.sqrt() + e;
                let centre = [lo_b + 0.5 * self.cell - p[b], lo_c + 0.5 * self.cell - p[c]];
                let Some((u0, u1)) = narrow(centre, h) else {
                    continue;
                };
                let (u0, u1) = (u0.max(-t), u1.min(t));
                if u0 > u1 {
                    continue;
                }
                let (x0, x1) = (p[a] + u0 - e, p[a] + u1 + e);
                let run = &along[s0..s1];
                let k0 = run.partition_point(|&v| v < x0);
                let k1 = k0 + run[k0..].partition_point(|&v| v <= x1);
                if k0 < k1 {
                    visit(s0 + k0..s0 + k1);
                }
            }
        }
    }
}

/// No narrowing: the ball alone.
pub(crate) fn ball(_: [f64; 2], _: f64) -> Option<(f64, f64)> {
    Some((f64::NEG_INFINITY, f64::INFINITY))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn runs_cover_every_ball_and_stay_near_it() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        // A plane, a line and a blob, with a far outlier that forces grid coarsening.
        let mut pts: Vec<[f64; 3]> = (0..3000)
            .map(|_| [rng.random_range(0.0..4.0), rng.random_range(0.0..1.0), 0.2])
            .collect();
        pts.extend((0..500).map(|i| [1.0, 0.5, f64::from(i) * 0.002]));
        pts.extend((0..500).map(|_| {
            [
                rng.random_range(2.0..2.3),
                rng.random_range(0.0..0.3),
                rng.random_range(0.0..0.3),
            ]
        }));
        pts.push([900.0, -400.0, 50.0]);
        for cell in [0.03, 0.1, 0.5] {
            let g = Pencils::new(&pts, cell).unwrap();
            assert_eq!(g.len(), pts.len());
            // The pencils partition the sorted positions, in order, each sorted along the axis.
            let mut next = 0;
            for run in g.pencils() {
                assert_eq!(run.start, next);
                assert!(run.start < run.end);
                let along = &g.xyz[g.axes()[0]][run.clone()];
                assert!(along.windows(2).all(|w| w[0] <= w[1]));
                next = run.end;
            }
            assert_eq!(next, g.len());
            for (qi, q) in pts.iter().enumerate().step_by(37) {
                let r = 0.12;
                let mut got = Vec::new();
                g.query(q, r, ball, |run| {
                    got.extend(run.map(|k| g.index[k] as usize));
                });
                got.sort_unstable();
                let before = got.len();
                got.dedup();
                assert_eq!(before, got.len(), "runs never overlap");
                let d2 = |x: &[f64; 3]| (0..3).map(|k| (x[k] - q[k]).powi(2)).sum::<f64>();
                let want: Vec<usize> = (0..pts.len()).filter(|&i| d2(&pts[i]) <= r * r).collect();
                let inside: Vec<usize> = got
                    .iter()
                    .copied()
                    .filter(|&i| d2(&pts[i]) <= r * r)
                    .collect();
                assert_eq!(inside, want, "cell {cell}, query {qi}");
                // Nothing far outside the ball rounded out to the grid (coarsened at most 2^k).
                let reach = r + 2.0 * g.cell;
                assert!(got.iter().all(|&i| d2(&pts[i]) <= reach * reach));
            }
        }
    }
}
