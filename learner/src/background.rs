//! Background removal: the largest planes (floor, walls, table tops) by RANSAC, and an optional
//! range and axis-box crop.
//!
//! The plane search follows PCL's `SACSegmentation` with `SACMODEL_PLANE`, `SAC_RANSAC` and
//! `setOptimizeCoefficients(true)`, applied the way PCL's cluster-extraction tutorial does:
//! each plane is fitted to the points left after removing the previous planes. One plane is:
//! 1. RANSAC: `iterations` times, a plane through 3 distinct random points (collinear samples
//!    are redrawn); the plane with the most points at distance ≤ `threshold` wins (the first
//!    one found on ties). The samples are drawn in order from the seeded generator and scored
//!    in parallel; the result does not depend on the number of threads.
//! 2. Refinement, `refinements` times (PCL does it once): a least-squares fit (PCA) to the
//!    inliers, then the inliers re-selected against the refined plane. Further rounds stop early
//!    once the inlier set no longer changes.
//!
//! With [`PlaneParams::with_room_axes`], only the planes a room has are candidates (PCL's
//! `SACMODEL_PERPENDICULAR_PLANE`/`SACMODEL_PARALLEL_PLANE` with an axis and `setEpsAngle` do the
//! same for one axis): horizontal planes (normal within the tolerance of z: floor, ceiling) and
//! vertical ones (normal within the tolerance of horizontal: walls), and once a first wall is
//! removed, only walls parallel or perpendicular to it. A RANSAC sample whose plane is none of
//! these is skipped before its inliers are counted. Without it, a large box face near the
//! sensor (a 60 cm face at 1 m holds some 8000 points, more than a far wall) wins over a wall,
//! the wall stays and becomes a segment, and the box loses a face.
//!
//! Unlike PCL, RANSAC always runs all `iterations`: PCL stops as soon as its 99 % confidence
//! estimate is met, which makes its result depend more on the random stream. Running the full
//! count can only find a plane with as many inliers or more.

use nalgebra::{Matrix3, SymmetricEigen};
use rand::{Rng, RngExt};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::cloud::Cloud;

/// Errors of the background stage.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum BackgroundError {
    /// The distance threshold is not a positive finite number.
    #[error("plane distance threshold must be positive and finite, got {0}")]
    Threshold(f64),
    /// RANSAC needs at least one iteration.
    #[error("RANSAC needs at least one iteration")]
    Iterations,
    /// The room-axes tolerance is not an angle in (0°, 45°).
    #[error("room-axes tolerance must be in (0°, 45°), got {0}°")]
    AxisTolerance(f64),
    /// A crop range is negative, not finite, or its minimum exceeds its maximum.
    #[error("crop range [{min}, {max}]: {} (the range limits must be finite, with 0 <= min_range <= max_range)", range_problem(*min, *max))]
    Range {
        /// The minimum range.
        min: f64,
        /// The maximum range.
        max: f64,
    },
    /// A crop box has a minimum above its maximum on some axis, or a non-finite bound.
    #[error("crop box axis {axis} has min {min} > max {max} or a non-finite bound")]
    Box {
        /// The axis (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// Its minimum.
        min: f64,
        /// Its maximum.
        max: f64,
    },
}

/// What is wrong with the crop range `[min, max]`.
fn range_problem(min: f64, max: f64) -> String {
    if !min.is_finite() {
        format!("min_range {min} is not a finite number of metres")
    } else if !max.is_finite() {
        format!("max_range {max} is not a finite number of metres")
    } else if min < 0.0 {
        format!("min_range {min} is negative")
    } else {
        format!("min_range {min} is above max_range {max}")
    }
}

/// Validated plane-removal parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneParams {
    planes: usize,
    threshold: f64,
    iterations: usize,
    refinements: usize,
    min_inliers: usize,
    /// Room axes: the tolerance in degrees, when only horizontal and (mutually parallel or
    /// perpendicular) vertical planes may be removed.
    room_axes: Option<f64>,
}

impl PlaneParams {
    /// Remove up to `planes` planes; inliers lie within `threshold` metres; `iterations` RANSAC
    /// samples per plane. Refinement defaults to PCL's single round.
    pub fn new(planes: usize, threshold: f64, iterations: usize) -> Result<Self, BackgroundError> {
        if !(threshold.is_finite() && threshold > 0.0) {
            return Err(BackgroundError::Threshold(threshold));
        }
        if iterations == 0 {
            return Err(BackgroundError::Iterations);
        }
        Ok(Self {
            planes,
            threshold,
            iterations,
            refinements: 1,
            min_inliers: 3,
            room_axes: None,
        })
    }

    /// Removes only the planes a room has, within `tolerance_deg` degrees (see the module
    /// documentation): floor and ceiling (horizontal), and walls (vertical) parallel or
    /// perpendicular to the first wall removed. Points are in a frame with z up.
    pub fn with_room_axes(mut self, tolerance_deg: f64) -> Result<Self, BackgroundError> {
        if !(tolerance_deg > 0.0 && tolerance_deg < 45.0) {
            return Err(BackgroundError::AxisTolerance(tolerance_deg));
        }
        self.room_axes = Some(tolerance_deg);
        Ok(self)
    }

    /// Lifts the room-axes restriction: any plane may be removed (the default).
    pub fn without_room_axes(mut self) -> Self {
        self.room_axes = None;
        self
    }

    /// The room-axes tolerance in degrees, if planes are restricted to a room's.
    pub fn room_axes(&self) -> Option<f64> {
        self.room_axes
    }

    /// The number of refit-and-reselect rounds after RANSAC.
    pub fn refinements(&self) -> usize {
        self.refinements
    }

    /// The fewest inliers a removed plane has.
    pub fn min_inliers(&self) -> usize {
        self.min_inliers
    }

    /// Sets the number of refit-and-reselect rounds after RANSAC (0 keeps the raw RANSAC plane).
    pub fn with_refinements(mut self, refinements: usize) -> Self {
        self.refinements = refinements;
        self
    }

    /// Stops removing planes once the best plane has fewer inliers than this (default 3).
    pub fn with_min_inliers(mut self, min_inliers: usize) -> Self {
        self.min_inliers = min_inliers.max(3);
        self
    }

    /// The maximum number of planes removed.
    pub fn planes(&self) -> usize {
        self.planes
    }

    /// The inlier distance threshold in metres.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// RANSAC samples per plane.
    pub fn iterations(&self) -> usize {
        self.iterations
    }
}

/// A plane `normal · x + offset = 0` (unit normal) and how many points it removed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: [f64; 3],
    /// Offset: the plane holds the points `x` with `normal · x + offset = 0`.
    pub offset: f64,
    /// Number of points removed with this plane.
    pub inliers: usize,
}

impl Plane {
    fn distance(&self, p: &[f64; 3]) -> f64 {
        (dot(&self.normal, p) + self.offset).abs()
    }
}

/// What plane removal found.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneRemoval {
    /// The planes, in the order they were removed (largest first, as each was the largest left).
    pub planes: Vec<Plane>,
    /// For every input point, the index into `planes` of the plane that removed it.
    pub plane_of: Vec<Option<usize>>,
    /// Indices of the points no plane removed, ascending.
    pub remaining: Vec<usize>,
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The plane through three points, or `None` if they are (nearly) collinear.
fn plane_through(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> Option<Plane> {
    let u = sub(b, a);
    let v = sub(c, a);
    let n = cross(&u, &v);
    let len = dot(&n, &n).sqrt();
    let scale = (dot(&u, &u) * dot(&v, &v)).sqrt();
    // NaN lengths (from non-finite input) fail the comparison and are rejected too.
    if len.is_nan() || len <= 1e-12 * scale || len == 0.0 {
        return None;
    }
    let normal = [n[0] / len, n[1] / len, n[2] / len];
    Some(Plane {
        normal,
        offset: -dot(&normal, a),
        inliers: 0,
    })
}

/// The least-squares plane of some points (through their centroid, normal along the direction
/// of least variance), or `None` for fewer than 3 points.
fn fit_plane(points: &[[f64; 3]], indices: &[usize]) -> Option<Plane> {
    if indices.len() < 3 {
        return None;
    }
    let n = indices.len() as f64;
    let mut mean = [0.0; 3];
    for &i in indices {
        for k in 0..3 {
            mean[k] += points[i][k];
        }
    }
    mean = mean.map(|m| m / n);
    let mut cov = Matrix3::<f64>::zeros();
    for &i in indices {
        let d = sub(&points[i], &mean);
        for r in 0..3 {
            for c in 0..3 {
                cov[(r, c)] += d[r] * d[c];
            }
        }
    }
    let eig = SymmetricEigen::new(cov);
    let k = eig.eigenvalues.imin();
    let v = eig.eigenvectors.column(k);
    let normal = [v[0], v[1], v[2]];
    let len = dot(&normal, &normal).sqrt();
    if !(len.is_finite() && len > 0.0) {
        return None;
    }
    let normal = normal.map(|c| c / len);
    Some(Plane {
        normal,
        offset: -dot(&normal, &mean),
        inliers: 0,
    })
}

/// The candidate points in a bounding-volume tree, so that counting inliers (the whole cost of
/// RANSAC) skips the boxes the plane's slab misses, takes the boxes it holds whole by their
/// size, and tests only the points of the leaves it cuts, in a vectorisable pass over memory.
///
/// Each point's test is the `f64` arithmetic of [`Plane::distance`]; a box is skipped or taken
/// whole only when it lies beyond, or inside, the slab by more than a bound on the rounding, so
/// every count is the exact one.
struct Columns {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    /// The tree's nodes in pre-order (a node's first child follows it).
    nodes: Vec<Node>,
    /// Rounding slack of the box tests, from the largest coordinate.
    slack: f64,
}

/// A node of [`Columns`]'s tree: its points' bounding box, their range in the columns, and the
/// index of the next node that is not its descendant (the node after it, for a leaf).
#[derive(Debug, Clone, Copy)]
struct Node {
    centre: [f64; 3],
    half: [f64; 3],
    start: usize,
    end: usize,
    skip: usize,
}

/// The most points in a leaf of the tree.
const LEAF: usize = 32;

/// The bounding box of some finite points (`lo > hi` for none).
fn finite_box(pts: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    crate::cloud::bounding_box(pts).unwrap_or(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]))
}

/// Appends the subtree of `pts` (the columns' points `offset..offset + pts.len()`, finite) to
/// `nodes` in pre-order, reordering `pts` so that each node's points are contiguous, and
/// returns its points' bounding box. `region` holds the points; it is halved across its
/// longest axis until a half holds at most [`LEAF`] points (a half with none is passed over),
/// so the leaves follow the density. Each node keeps its points' own (tight) box.
fn build(
    pts: &mut [[f64; 3]],
    offset: usize,
    region: ([f64; 3], [f64; 3]),
    depth: usize,
    nodes: &mut Vec<Node>,
) -> ([f64; 3], [f64; 3]) {
    let me = nodes.len();
    nodes.push(Node {
        centre: [0.0; 3],
        half: [0.0; 3],
        start: offset,
        end: offset + pts.len(),
        skip: me + 1,
    });
    let (lo, hi) = split(pts, offset, region, depth, nodes);
    nodes[me].centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    nodes[me].half = [0, 1, 2].map(|k| 0.5 * (hi[k] - lo[k]));
    nodes[me].skip = nodes.len();
    (lo, hi)
}

/// The children of [`build`]'s node (none for a leaf), and the node's points' box.
fn split(
    pts: &mut [[f64; 3]],
    offset: usize,
    mut region: ([f64; 3], [f64; 3]),
    mut depth: usize,
    nodes: &mut Vec<Node>,
) -> ([f64; 3], [f64; 3]) {
    loop {
        if pts.len() <= LEAF || depth >= 64 {
            return finite_box(pts);
        }
        let (rlo, rhi) = region;
        let ext = [0, 1, 2].map(|k| rhi[k] - rlo[k]);
        let axis = (0..3)
            .max_by(|&i, &j| ext[i].total_cmp(&ext[j]))
            .unwrap_or(0);
        let mid = 0.5 * (rlo[axis] + rhi[axis]);
        // Hoare partition: points below the middle first.
        let (mut i, mut j) = (0, pts.len());
        while i < j {
            if pts[i][axis] < mid {
                i += 1;
            } else {
                j -= 1;
                pts.swap(i, j);
            }
        }
        let (mut left, mut right) = (region, region);
        left.1[axis] = mid;
        right.0[axis] = mid;
        depth += 1;
        if i == 0 {
            region = right;
        } else if i == pts.len() {
            region = left;
        } else {
            let (a, b) = pts.split_at_mut(i);
            let (alo, ahi) = build(a, offset, left, depth, nodes);
            let (blo, bhi) = build(b, offset + i, right, depth, nodes);
            return (
                [0, 1, 2].map(|k| alo[k].min(blo[k])),
                [0, 1, 2].map(|k| ahi[k].max(bhi[k])),
            );
        }
    }
}

impl Columns {
    /// Non-finite points are left out: no plane holds them (their distance is not ≤ anything).
    fn new(points: &[[f64; 3]], candidates: &[usize]) -> Self {
        let mut pts: Vec<[f64; 3]> = candidates
            .iter()
            .map(|&i| points[i])
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        let mut nodes = Vec::with_capacity(2 * pts.len() / LEAF + 1);
        let region = finite_box(&pts);
        build(&mut pts, 0, region, 0, &mut nodes);
        let extent = pts.iter().flatten().map(|v| v.abs()).fold(0.0f64, f64::max);
        Self {
            x: pts.iter().map(|p| p[0]).collect(),
            y: pts.iter().map(|p| p[1]).collect(),
            z: pts.iter().map(|p| p[2]).collect(),
            nodes,
            slack: 1e-12 * (1.0 + extent),
        }
    }

    fn len(&self) -> usize {
        self.x.len()
    }

    /// The exact number of points within `threshold` of `plane` (the `f64` test of
    /// [`Plane::distance`]), or `None` once it is certain to be below `beat`.
    ///
    /// A box's points have distances `n·x + d` within `n·c + d ± |n|·h` (c the box's centre, h
    /// its half-extents, |n| taken per component); `slack` covers the rounding of both sides
    /// (relative 1e-16 of the largest coordinate, times a few), so a box beyond the slab holds
    /// no inlier and one inside holds only inliers.
    fn count_inliers(&self, plane: &Plane, threshold: f64, beat: usize) -> Option<usize> {
        let [a, b, c] = plane.normal;
        let d = plane.offset;
        let n = self.len();
        let (outer, inner) = (threshold + self.slack, threshold - self.slack);
        let (mut count, mut seen) = (0, 0);
        let mut k = 0;
        while let Some(node) = self.nodes.get(k) {
            let (m, h) = (&node.centre, &node.half);
            let mid = (a * m[0] + b * m[1] + c * m[2] + d).abs();
            let reach = a.abs() * h[0] + b.abs() * h[1] + c.abs() * h[2];
            let leaf = node.skip == k + 1;
            if mid - reach > outer {
                // No inlier.
            } else if mid + reach < inner {
                count += node.end - node.start;
            } else if leaf {
                let r = node.start..node.end;
                count += self.x[r.clone()]
                    .iter()
                    .zip(&self.y[r.clone()])
                    .zip(&self.z[r])
                    .map(|((&x, &y), &z)| u32::from((a * x + b * y + c * z + d).abs() <= threshold))
                    .sum::<u32>() as usize;
            } else {
                k += 1;
                continue;
            }
            seen += node.end - node.start;
            if count + (n - seen) < beat {
                return None;
            }
            k = node.skip;
        }
        Some(count)
    }
}

fn select_inliers(
    points: &[[f64; 3]],
    candidates: &[usize],
    plane: &Plane,
    threshold: f64,
) -> Vec<usize> {
    candidates
        .iter()
        .copied()
        .filter(|&i| plane.distance(&points[i]) <= threshold)
        .collect()
}

/// Which plane orientations [`remove_planes`] may still remove under room axes.
#[derive(Debug, Clone, Copy)]
struct RoomAxes {
    /// cos and sin of the tolerance.
    cos: f64,
    sin: f64,
    /// The horizontal unit normal of the first wall removed.
    wall: Option<[f64; 2]>,
}

impl RoomAxes {
    fn new(tolerance_deg: f64) -> Self {
        let t = tolerance_deg.to_radians();
        Self {
            cos: t.cos(),
            sin: t.sin(),
            wall: None,
        }
    }

    /// The horizontal unit direction of a vertical plane's normal, or `None` if the plane is
    /// not vertical within the tolerance.
    fn wall_direction(&self, n: &[f64; 3]) -> Option<[f64; 2]> {
        if n[2].abs() > self.sin {
            return None;
        }
        let h = n[0].hypot(n[1]);
        (h > 0.0).then(|| [n[0] / h, n[1] / h])
    }

    /// Whether a plane of unit normal `n` is a floor, ceiling or wall of the room.
    fn admits(&self, n: &[f64; 3]) -> bool {
        if n[2].abs() >= self.cos {
            return true;
        }
        let Some(h) = self.wall_direction(n) else {
            return false;
        };
        match self.wall {
            None => true,
            Some(w) => {
                let c = (h[0] * w[0] + h[1] * w[1]).abs();
                c >= self.cos || c <= self.sin
            }
        }
    }

    /// Records a removed plane: the first wall fixes the room's horizontal axes.
    fn removed(&mut self, n: &[f64; 3]) {
        if self.wall.is_none() && n[2].abs() < self.cos {
            self.wall = self.wall_direction(n);
        }
    }
}

/// How many times a collinear or repeated sample is redrawn before the iteration is given up.
const MAX_REDRAWS: usize = 100;

/// The best RANSAC plane among `candidates`, with its inlier count.
///
/// The samples are drawn first, in order from `rng`; the hypotheses are then scored in
/// parallel. The winner is the one with the most inliers, the earliest on ties, exactly as a
/// sequential loop that keeps the first best, whatever the number of threads: a hypothesis
/// is discarded early only once its count is certain to be below one already counted, so it
/// could never have won.
fn ransac_plane(
    points: &[[f64; 3]],
    candidates: &[usize],
    params: &PlaneParams,
    axes: Option<&RoomAxes>,
    rng: &mut impl Rng,
) -> Option<(Plane, usize)> {
    let n = candidates.len();
    if n < 3 {
        return None;
    }
    let mut hypotheses = Vec::with_capacity(params.iterations);
    for _ in 0..params.iterations {
        let mut plane = None;
        for _ in 0..MAX_REDRAWS {
            let a = rng.random_range(0..n);
            let b = rng.random_range(0..n);
            let c = rng.random_range(0..n);
            if a == b || b == c || a == c {
                continue;
            }
            plane = plane_through(
                &points[candidates[a]],
                &points[candidates[b]],
                &points[candidates[c]],
            );
            if plane.is_some() {
                break;
            }
        }
        let Some(plane) = plane else { continue };
        if axes.is_some_and(|a| !a.admits(&plane.normal)) {
            continue;
        }
        hypotheses.push(plane);
    }
    let columns = Columns::new(points, candidates);
    let best = AtomicUsize::new(0);
    let counts: Vec<Option<usize>> = hypotheses
        .par_iter()
        .with_min_len(4)
        .map(|plane| {
            let beat = best.load(Ordering::Relaxed);
            let count = columns.count_inliers(plane, params.threshold, beat)?;
            best.fetch_max(count, Ordering::Relaxed);
            Some(count)
        })
        .collect();
    let mut winner: Option<(Plane, usize)> = None;
    for (plane, count) in hypotheses.iter().zip(counts) {
        let Some(count) = count else { continue };
        if winner.as_ref().is_none_or(|(_, c)| count > *c) {
            winner = Some((*plane, count));
        }
    }
    winner
}

/// Removes up to `params.planes()` planes from `points`, each fitted to what the previous left.
pub fn remove_planes(
    points: &[[f64; 3]],
    params: &PlaneParams,
    rng: &mut impl Rng,
) -> PlaneRemoval {
    let mut remaining: Vec<usize> = (0..points.len()).collect();
    let mut plane_of = vec![None; points.len()];
    let mut planes = Vec::new();
    let mut axes = params.room_axes.map(RoomAxes::new);
    for _ in 0..params.planes {
        let Some((mut plane, _)) = ransac_plane(points, &remaining, params, axes.as_ref(), rng)
        else {
            break;
        };
        let mut inliers = select_inliers(points, &remaining, &plane, params.threshold);
        for _ in 0..params.refinements {
            let Some(refined) = fit_plane(points, &inliers) else {
                break;
            };
            let reselected = select_inliers(points, &remaining, &refined, params.threshold);
            let unchanged = reselected == inliers;
            plane = refined;
            inliers = reselected;
            if unchanged {
                break;
            }
        }
        if inliers.len() < params.min_inliers {
            break;
        }
        if let Some(a) = axes.as_mut() {
            a.removed(&plane.normal);
        }
        plane.inliers = inliers.len();
        let index = planes.len();
        for &i in &inliers {
            plane_of[i] = Some(index);
        }
        planes.push(plane);
        remaining.retain(|&i| plane_of[i].is_none());
    }
    PlaneRemoval {
        planes,
        plane_of,
        remaining,
    }
}

/// A crop: keep points whose range from their sensor origin lies in `[min_range, max_range]`
/// and whose position lies in the axis-aligned box (bounds inclusive).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Crop {
    range: Option<(f64, f64)>,
    bounds: Option<([f64; 3], [f64; 3])>,
}

impl Crop {
    /// No cropping.
    pub fn none() -> Self {
        Self::default()
    }

    /// Keeps points with range from their origin in `[min, max]` metres.
    pub fn with_range(mut self, min: f64, max: f64) -> Result<Self, BackgroundError> {
        if !(min.is_finite() && max.is_finite() && min >= 0.0 && min <= max) {
            return Err(BackgroundError::Range { min, max });
        }
        self.range = Some((min, max));
        Ok(self)
    }

    /// Keeps points inside the box `[lo, hi]`.
    pub fn with_box(mut self, lo: [f64; 3], hi: [f64; 3]) -> Result<Self, BackgroundError> {
        for axis in 0..3 {
            if !(lo[axis].is_finite() && hi[axis].is_finite() && lo[axis] <= hi[axis]) {
                return Err(BackgroundError::Box {
                    axis,
                    min: lo[axis],
                    max: hi[axis],
                });
            }
        }
        self.bounds = Some((lo, hi));
        Ok(self)
    }

    /// The range limits `(min, max)` in metres, if the crop has them.
    pub fn range(&self) -> Option<(f64, f64)> {
        self.range
    }

    /// Whether point `i` of `cloud` survives the crop.
    pub fn keeps(&self, cloud: &Cloud, i: usize) -> bool {
        let p = cloud.positions()[i];
        if let Some((min, max)) = self.range {
            let d = sub(&p, &cloud.origin_of(i));
            let r = dot(&d, &d).sqrt();
            if r < min || r > max {
                return false;
            }
        }
        match self.bounds {
            Some((lo, hi)) => (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]),
            None => true,
        }
    }

    /// Indices of the points of `cloud` that survive the crop, ascending.
    pub fn apply(&self, cloud: &Cloud) -> Vec<usize> {
        (0..cloud.len()).filter(|&i| self.keeps(cloud, i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn rejects_bad_parameters() {
        assert_eq!(
            PlaneParams::new(1, 0.0, 10),
            Err(BackgroundError::Threshold(0.0))
        );
        assert!(PlaneParams::new(1, f64::NAN, 10).is_err());
        assert_eq!(
            PlaneParams::new(1, 0.1, 0),
            Err(BackgroundError::Iterations)
        );
        assert!(Crop::none().with_range(2.0, 1.0).is_err());
        // The message says the rule, not only that the range is invalid.
        let e = Crop::none().with_range(0.3, f64::INFINITY).unwrap_err();
        assert_eq!(
            e.to_string(),
            "crop range [0.3, inf]: max_range inf is not a finite number of metres (the range \
             limits must be finite, with 0 <= min_range <= max_range)"
        );
        let e = Crop::none().with_range(2.0, 1.0).unwrap_err().to_string();
        assert!(e.contains("min_range 2 is above max_range 1"), "{e}");
        let e = Crop::none().with_range(-1.0, 1.0).unwrap_err().to_string();
        assert!(e.contains("min_range -1 is negative"), "{e}");
        assert!(Crop::none().with_box([0.0; 3], [1.0, -1.0, 1.0]).is_err());
    }

    #[test]
    fn hand_computed_plane_through_three_points() {
        let p = plane_through(&[0.0, 0.0, 2.0], &[1.0, 0.0, 2.0], &[0.0, 1.0, 2.0]).unwrap();
        assert_eq!(p.normal, [0.0, 0.0, 1.0]);
        assert_eq!(p.offset, -2.0);
        assert!(plane_through(&[0.0; 3], &[1.0, 1.0, 1.0], &[2.0, 2.0, 2.0]).is_none());
    }

    #[test]
    fn removes_floor_then_wall_and_keeps_the_box() {
        // Floor z = 0 (400 points), wall x = 3 (200 points), a small blob in the air (20 points).
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                pts.push([f64::from(i) * 0.1, f64::from(j) * 0.1 - 1.0, 0.0]);
            }
        }
        for i in 0..10 {
            for j in 0..20 {
                pts.push([3.0, f64::from(j) * 0.1 - 1.0, 0.2 + f64::from(i) * 0.1]);
            }
        }
        for i in 0..20 {
            let t = f64::from(i);
            pts.push([
                1.0 + 0.01 * t,
                0.3 * (t * 0.7).sin(),
                0.5 + 0.02 * (t * 1.3).cos(),
            ]);
        }
        let params = PlaneParams::new(2, 0.01, 200).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let r = remove_planes(&pts, &params, &mut rng);
        assert_eq!(r.planes.len(), 2);
        assert_eq!(r.planes[0].inliers, 400);
        assert!(r.planes[0].normal[2].abs() > 0.999_999);
        assert_eq!(r.planes[1].inliers, 200);
        assert!(r.planes[1].normal[0].abs() > 0.999_999);
        assert_eq!(r.remaining, (600..620).collect::<Vec<_>>());
    }

    /// Floor z = 0 (600 points), a back wall x = 4 (400), a side wall y = 3 (300) and a rotated
    /// box face through (1, 0) with normal at 40° (350 points: more than the side wall, as a box
    /// face near the sensor has).
    fn room_with_rotated_face() -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..20 {
                pts.push([f64::from(i) * 0.13, f64::from(j) * 0.15 - 1.5, 0.0]);
            }
        }
        for i in 0..20 {
            for j in 0..20 {
                pts.push([4.0, f64::from(j) * 0.15 - 1.5, 0.1 + f64::from(i) * 0.1]);
            }
        }
        for i in 0..15 {
            for j in 0..20 {
                pts.push([1.5 + f64::from(j) * 0.12, 3.0, 0.1 + f64::from(i) * 0.13]);
            }
        }
        let (c, s) = (40f64.to_radians().cos(), 40f64.to_radians().sin());
        for i in 0..14 {
            for j in 0..25 {
                // Along the face: the direction (-s, c) perpendicular to its normal (c, s).
                let t = f64::from(j) * 0.024 - 0.3;
                pts.push([1.0 - s * t, c * t, 0.02 + f64::from(i) * 0.04]);
            }
        }
        pts
    }

    #[test]
    fn room_axes_skip_a_rotated_box_face_for_the_wall() {
        let pts = room_with_rotated_face();
        let params = PlaneParams::new(3, 0.01, 500).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let free = remove_planes(&pts, &params, &mut rng);
        // Any orientation: floor, back wall, then the box face (350 > 300), the side wall stays.
        assert_eq!(free.planes[2].inliers, 350);
        assert!(free.remaining.contains(&1000));

        let params = params.with_room_axes(10.0).unwrap();
        assert_eq!(params.room_axes(), Some(10.0));
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let room = remove_planes(&pts, &params, &mut rng);
        let inliers: Vec<usize> = room.planes.iter().map(|p| p.inliers).collect();
        assert_eq!(inliers, vec![600, 400, 300]);
        assert!(room.planes[2].normal[1].abs() > 0.999_999);
        assert_eq!(room.remaining, (1300..1650).collect::<Vec<_>>());
    }

    #[test]
    fn room_axes_admit_floor_walls_and_their_perpendiculars_only() {
        let mut axes = RoomAxes::new(10.0);
        let tilt = |deg: f64| [deg.to_radians().sin(), 0.0, deg.to_radians().cos()];
        assert!(axes.admits(&tilt(0.0)));
        assert!(axes.admits(&tilt(9.0)));
        assert!(!axes.admits(&tilt(11.0)));
        assert!(!axes.admits(&tilt(45.0)));
        assert!(!axes.admits(&tilt(79.0)));
        assert!(axes.admits(&tilt(81.0)));
        // Before any wall, every vertical direction is a wall; the first fixes the axes.
        let wall = |deg: f64| [deg.to_radians().cos(), deg.to_radians().sin(), 0.0];
        assert!(axes.admits(&wall(30.0)));
        axes.removed(&tilt(0.0));
        assert!(axes.wall.is_none());
        axes.removed(&wall(30.0));
        for (deg, ok) in [
            (30.0, true),
            (38.0, true),
            (45.0, false),
            (75.0, false),
            (115.0, true),
        ] {
            assert_eq!(axes.admits(&wall(deg)), ok, "{deg}°");
            assert_eq!(axes.admits(&wall(deg + 180.0)), ok, "{deg}° + 180°");
        }
        assert!(
            PlaneParams::new(1, 0.1, 10)
                .unwrap()
                .with_room_axes(0.0)
                .is_err()
        );
        assert!(
            PlaneParams::new(1, 0.1, 10)
                .unwrap()
                .with_room_axes(45.0)
                .is_err()
        );
        assert!(
            PlaneParams::new(1, 0.1, 10)
                .unwrap()
                .with_room_axes(f64::NAN)
                .is_err()
        );
    }

    /// The sequential loop the parallel search must equal: every hypothesis counted in `f64`,
    /// the first with the most inliers kept.
    fn ransac_sequential(
        points: &[[f64; 3]],
        params: &PlaneParams,
        rng: &mut impl Rng,
    ) -> Option<(Plane, usize)> {
        let n = points.len();
        let mut best: Option<(Plane, usize)> = None;
        for _ in 0..params.iterations {
            let mut plane = None;
            for _ in 0..MAX_REDRAWS {
                let (a, b, c) = (
                    rng.random_range(0..n),
                    rng.random_range(0..n),
                    rng.random_range(0..n),
                );
                if a == b || b == c || a == c {
                    continue;
                }
                plane = plane_through(&points[a], &points[b], &points[c]);
                if plane.is_some() {
                    break;
                }
            }
            let Some(plane) = plane else { continue };
            let count = points
                .iter()
                .filter(|p| plane.distance(p) <= params.threshold)
                .count();
            if best.as_ref().is_none_or(|(_, c)| count > *c) {
                best = Some((plane, count));
            }
        }
        best
    }

    #[test]
    fn parallel_ransac_equals_the_sequential_loop_for_any_thread_count() {
        use rand::RngExt;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        // Two noisy planes far from the origin (so the cells' rounding slack matters), with many points
        // within a hair of the threshold, and clutter; few points, so ties are common.
        let mut pts = Vec::new();
        for _ in 0..3000 {
            let (u, v) = (rng.random_range(0.0..5.0), rng.random_range(0.0..5.0));
            let e = if rng.random_range(0..4) == 0 {
                0.02 * (1.0 + rng.random_range(-1e-9..1e-9))
            } else {
                rng.random_range(-0.03..0.03)
            };
            pts.push([1000.0 + u, -500.0 + v, 20.0 + e]);
            pts.push([1000.0 + e + 0.3 * v, -500.0 + u, 20.0 + v]);
            pts.push([
                1000.0 + rng.random_range(0.0..5.0),
                -500.0 + rng.random_range(0.0..5.0),
                20.0 + rng.random_range(0.0..5.0),
            ]);
        }
        for (iterations, threshold, len) in [
            (300, 0.02, 9000),
            (300, 0.05, 9000),
            (200, 0.05, 40),
            (50, 0.5, 7),
        ] {
            let pts = &pts[..len];
            let params = PlaneParams::new(1, threshold, iterations).unwrap();
            let candidates: Vec<usize> = (0..len).collect();
            let want = ransac_sequential(pts, &params, &mut Xoshiro256PlusPlus::seed_from_u64(5));
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let got = pool.install(|| {
                    ransac_plane(
                        pts,
                        &candidates,
                        &params,
                        None,
                        &mut Xoshiro256PlusPlus::seed_from_u64(5),
                    )
                });
                assert_eq!(got, want, "{threads} threads, {len} points");
            }
            // The grid's counts are the brute-force ones.
            let columns = Columns::new(pts, &candidates);
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(6);
            for _ in 0..200 {
                let (a, b, c) = (
                    rng.random_range(0..len),
                    rng.random_range(0..len),
                    rng.random_range(0..len),
                );
                let Some(plane) = plane_through(&pts[a], &pts[b], &pts[c]) else {
                    continue;
                };
                let exact = columns.count_inliers(&plane, threshold, 0).unwrap();
                let brute = pts
                    .iter()
                    .filter(|p| plane.distance(p) <= threshold)
                    .count();
                assert_eq!(exact, brute);
            }
        }
    }

    #[test]
    fn crop_by_range_and_box() {
        let cloud = Cloud::new(
            vec![[0.5, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 5.0, 0.0]],
            [0.0; 3],
        )
        .unwrap();
        let crop = Crop::none().with_range(1.0, 10.0).unwrap();
        assert_eq!(crop.apply(&cloud), vec![1, 2]);
        let crop = crop.with_box([-1.0, -1.0, -1.0], [3.0, 1.0, 1.0]).unwrap();
        assert_eq!(crop.apply(&cloud), vec![1]);
    }
}
