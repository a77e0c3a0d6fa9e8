//! k-means clustering: greedy k-means++ seeding followed by Lloyd iterations. Pure: no IO, no
//! threads, no hidden RNG — all randomness comes from the caller's generator, so a given
//! seed reproduces the result bit for bit.
//!
//! Ties are broken deterministically: a sample equidistant from several centres goes to
//! the lowest centre index, and an empty cluster is re-seeded with the sample farthest
//! from its centre (lowest sample index on ties).

use nalgebra::DMatrix;
use rand::{Rng, RngExt};
use thiserror::Error;

/// Default maximum number of Lloyd iterations.
pub const DEFAULT_MAX_ITER: usize = 300;
/// Default convergence tolerance (dimensionless, see [`KMeansParams::tol`]).
pub const DEFAULT_TOL: f64 = 1e-4;

/// Settings of [`kmeans`].
#[derive(Debug, Clone, PartialEq)]
pub struct KMeansParams {
    /// Number of clusters, `1 ≤ k ≤ N`.
    pub k: usize,
    /// Maximum number of Lloyd iterations (≥ 1, default [`DEFAULT_MAX_ITER`]).
    pub max_iter: usize,
    /// Convergence threshold (≥ 0, default [`DEFAULT_TOL`]): iterations stop once the
    /// summed squared movement of all centres is at most `tol` times the mean
    /// per-dimension variance of the data.
    pub tol: f64,
}

impl KMeansParams {
    /// `k` clusters with the default iteration limit and tolerance.
    pub fn new(k: usize) -> Self {
        Self { k, max_iter: DEFAULT_MAX_ITER, tol: DEFAULT_TOL }
    }
}

/// Output of [`kmeans`].
#[derive(Debug, Clone, PartialEq)]
pub struct KMeansResult {
    /// Cluster index of every sample (length `N`, values in `0..k`).
    pub labels: Vec<usize>,
    /// Cluster centres, one per row (`k × D`).
    pub centers: DMatrix<f64>,
    /// Sum of squared distances of samples to their assigned centre (data units²).
    pub inertia: f64,
    /// Number of Lloyd iterations performed.
    pub iterations: usize,
    /// Whether the tolerance was met before `max_iter`.
    pub converged: bool,
}

/// Errors of [`kmeans`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KMeansError {
    /// A setting is out of range.
    #[error("invalid k-means parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The data has no columns.
    #[error("data has no columns")]
    EmptyData,
    /// Fewer samples than clusters.
    #[error("{samples} samples are too few for {k} clusters")]
    TooFewSamples {
        /// Number of rows.
        samples: usize,
        /// Requested clusters.
        k: usize,
    },
    /// NaN or infinity in the data.
    #[error("non-finite value at row {row}, column {col}")]
    NonFiniteData {
        /// Row of the first offending entry.
        row: usize,
        /// Column of the first offending entry.
        col: usize,
    },
}

/// Clusters the rows of `data` (`N × D`, one sample per row) into `params.k` groups.
pub fn kmeans<R: Rng + ?Sized>(
    data: &DMatrix<f64>,
    params: &KMeansParams,
    rng: &mut R,
) -> Result<KMeansResult, KMeansError> {
    if params.k == 0 {
        return Err(KMeansError::InvalidParameter { name: "k", reason: "must be at least 1".into() });
    }
    if params.max_iter == 0 {
        return Err(KMeansError::InvalidParameter { name: "max_iter", reason: "must be at least 1".into() });
    }
    if !(params.tol.is_finite() && params.tol >= 0.0) {
        return Err(KMeansError::InvalidParameter {
            name: "tol",
            reason: format!("must be finite and non-negative, got {}", params.tol),
        });
    }
    let (n, d) = data.shape();
    if d == 0 {
        return Err(KMeansError::EmptyData);
    }
    if n < params.k {
        return Err(KMeansError::TooFewSamples { samples: n, k: params.k });
    }
    // The first non-finite entry in reading order (row by row).
    if let Some((row, col)) = (0..n).flat_map(|r| (0..d).map(move |c| (r, c))).find(|&(r, c)| !data[(r, c)].is_finite())
    {
        return Err(KMeansError::NonFiniteData { row, col });
    }
    // nalgebra stores a matrix by column: its slice is the column-major layout the kernels use.
    let out = kmeans_cols(data.as_slice(), n, d, params, rng);
    Ok(KMeansResult {
        labels: out.labels,
        centers: DMatrix::from_row_slice(params.k, d, &out.centers),
        inertia: out.inertia,
        iterations: out.iterations,
        converged: out.converged,
    })
}

// ---------------------------------------------------------------------------------------
// Crate-internal implementation on column-major storage (`cols[j·n + i]`, the layout of the EM kernels): every loop
// runs over contiguous samples, and every sum over samples is a fixed-order lane sum, so that the loops vectorize
// and the bits do not depend on the instruction set. The functions are inlined into the caller, so that each
// instruction-set copy of the GMM fit (`gmm::em`) carries its own copy of k-means.
// ---------------------------------------------------------------------------------------

/// Result of [`kmeans_cols`]; `centers` is row-major `k × d`.
#[derive(Debug, Clone)]
pub(crate) struct KMeansFit {
    pub(crate) labels: Vec<usize>,
    pub(crate) centers: Vec<f64>,
    pub(crate) inertia: f64,
    pub(crate) iterations: usize,
    pub(crate) converged: bool,
}

/// Partial sums of [`lane_sum`].
const LANES: usize = 8;
/// Samples per block of [`Blocks`].
const BLOCK: usize = 256;

/// Sum of `xs` into [`LANES`] partial sums, added pairwise in a fixed order.
#[inline(always)]
#[allow(clippy::inline_always)]
fn lane_sum(xs: &[f64]) -> f64 {
    let (chunks, tail) = xs.as_chunks::<LANES>();
    let mut acc = [0.0; LANES];
    for x in chunks {
        for l in 0..LANES {
            acc[l] += x[l];
        }
    }
    for (a, &x) in acc.iter_mut().zip(tail) {
        *a += x;
    }
    combine(&acc)
}

/// Sum of the `xs` whose label is `c`, in the partial sums of [`lane_sum`] (a sample of another cluster adds 0: its
/// bits are masked off, which the compiler keeps branch-free, unlike a select between a load and 0).
#[inline(always)]
#[allow(clippy::inline_always)]
fn masked_lane_sum(xs: &[f64], labels: &[usize], c: usize) -> f64 {
    let (chunks, tail) = xs.as_chunks::<LANES>();
    let (label_chunks, label_tail) = labels[..xs.len()].as_chunks::<LANES>();
    let mut acc = [0.0; LANES];
    for (x, l) in chunks.iter().zip(label_chunks) {
        for t in 0..LANES {
            acc[t] += keep_if(x[t], l[t] == c);
        }
    }
    for ((a, &x), &l) in acc.iter_mut().zip(tail).zip(label_tail) {
        *a += keep_if(x, l == c);
    }
    combine(&acc)
}

/// For every cluster `c` and dimension `j` (`sums[c·d + j]`), [`masked_lane_sum`] of column `j` over the samples
/// labelled `c`. For D ≤ 4 in one pass that adds each sample to its own cluster's lanes only: the masked sum adds the
/// same terms in the same lanes in the same order, and its other terms are +0, which leaves a partial sum unchanged
/// (a sum that starts at +0 is never −0), so both give the same bits.
#[inline(always)]
#[allow(clippy::inline_always)]
fn cluster_sums(cols: &[f64], n: usize, d: usize, k: usize, labels: &[usize]) -> Vec<f64> {
    match d {
        1 => cluster_sums_fixed::<1>(cols, n, k, labels),
        2 => cluster_sums_fixed::<2>(cols, n, k, labels),
        3 => cluster_sums_fixed::<3>(cols, n, k, labels),
        4 => cluster_sums_fixed::<4>(cols, n, k, labels),
        _ => (0..k).flat_map(|c| (0..d).map(move |j| masked_lane_sum(&cols[j * n..(j + 1) * n], labels, c))).collect(),
    }
}

#[inline(always)]
#[allow(clippy::inline_always)]
fn cluster_sums_fixed<const D: usize>(cols: &[f64], n: usize, k: usize, labels: &[usize]) -> Vec<f64> {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let mut acc = vec![[[0.0; LANES]; D]; k];
    for (i, &c) in labels[..n].iter().enumerate() {
        let lanes = &mut acc[c];
        for j in 0..D {
            lanes[j][i % LANES] += col[j][i];
        }
    }
    acc.iter().flat_map(|a| a.iter().map(combine)).collect()
}

/// `x` where `keep`, else +0.
#[inline(always)]
#[allow(clippy::inline_always)]
fn keep_if(x: f64, keep: bool) -> f64 {
    f64::from_bits(x.to_bits() & u64::from(keep).wrapping_neg())
}

#[inline(always)]
#[allow(clippy::inline_always)]
fn combine(acc: &[f64; LANES]) -> f64 {
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

/// k-means on validated column-major data: finite, `d ≥ 1`, `1 ≤ k ≤ n`, `max_iter ≥ 1`, finite non-negative `tol`.
#[inline(always)]
#[allow(clippy::inline_always)]
pub(crate) fn kmeans_cols<R: Rng + ?Sized>(
    cols: &[f64],
    n: usize,
    d: usize,
    params: &KMeansParams,
    rng: &mut R,
) -> KMeansFit {
    let k = params.k;
    let mut centers = seed_plus_plus(cols, n, d, k, rng);
    let tol_abs = params.tol * mean_variance(cols, n, d);
    let mut labels = vec![0usize; n];
    let mut dist = vec![0.0; n];
    let mut scratch = vec![0.0; n];
    let mut new_centers = vec![0.0; k * d];
    let mut counts = vec![0usize; k];
    let mut bounds = Bounds::new(n);
    let mut iterations = 0;
    let mut converged = false;
    while iterations < params.max_iter {
        iterations += 1;
        // Where the bounds prove a block's label unchanged it is not recomputed, and its `dist` is left stale; an
        // empty cluster, whose re-seeding reads every sample's distance, gets the full assignment first.
        let stale = assign_bounded(cols, n, d, &centers, k, &mut labels, &mut dist, &mut scratch, &mut bounds);
        count_labels(&labels, &mut counts);
        if counts.contains(&0) {
            if stale {
                assign(cols, n, d, &centers, k, &mut labels, &mut dist, &mut scratch);
            }
            bounds.forget();
        }
        update_centers(cols, n, d, k, &mut labels, &mut dist, &mut new_centers, &mut counts, &centers);
        let shift: f64 = centers.iter().zip(&new_centers).map(|(a, b)| (a - b) * (a - b)).sum();
        bounds.moved(&centers, &new_centers, d);
        std::mem::swap(&mut centers, &mut new_centers);
        if shift <= tol_abs {
            converged = true;
            break;
        }
    }
    let inertia = assign(cols, n, d, &centers, k, &mut labels, &mut dist, &mut scratch);
    KMeansFit { labels, centers, inertia, iterations, converged }
}

/// Greedy k-means++ seeding (Arthur & Vassilvitskii, 2007, §5): the first centre is a uniformly drawn sample; for
/// each further one, `2 + ⌊ln k⌋` candidates are drawn with probability proportional to their squared distance to
/// the nearest chosen centre, and the candidate that leaves the smallest total squared distance is kept (lowest draw
/// on ties). More candidates per centre make poor starts rarer than with one draw (scikit-learn seeds the same way).
/// Returns the centres row-major, `k × d`.
#[inline(always)]
#[allow(clippy::inline_always)]
fn seed_plus_plus<R: Rng + ?Sized>(cols: &[f64], n: usize, d: usize, k: usize, rng: &mut R) -> Vec<f64> {
    let sample = |i: usize| -> Vec<f64> { (0..d).map(|j| cols[j * n + i]).collect() };
    let mut centers = vec![0.0; k * d];
    let mut chosen = Vec::with_capacity(k);
    let first = rng.random_range(0..n);
    chosen.push(first);
    centers[..d].copy_from_slice(&sample(first));
    let mut dist = vec![0.0; n];
    sq_dists(cols, n, d, &centers[..d], &mut dist);
    // ⌊ln k⌋ for k ≥ 1 is small and non-negative.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let trials = 2 + (k as f64).ln().floor() as usize;
    let mut trial_dist = vec![0.0; n];
    let mut to_candidate = vec![0.0; n];
    let mut best_dist = vec![0.0; n];
    let mut blocks = Blocks::default();
    for c in 1..k {
        blocks.load(&dist);
        let total = blocks.total();
        let pick = if total > 0.0 {
            let mut best: Option<(usize, f64)> = None;
            for _ in 0..trials {
                let candidate = blocks.draw(&dist, rng.random::<f64>() * total);
                sq_dists(cols, n, d, &sample(candidate), &mut to_candidate);
                // Into another buffer: an in-place minimum compiles to a masked store, slow on some CPUs.
                for ((t, &v), &di) in trial_dist.iter_mut().zip(&to_candidate).zip(&dist) {
                    *t = if v < di { v } else { di };
                }
                let potential = lane_sum(&trial_dist);
                if best.is_none_or(|(_, p)| potential < p) {
                    best = Some((candidate, potential));
                    std::mem::swap(&mut best_dist, &mut trial_dist);
                }
            }
            let (pick, _) = best.unwrap_or((0, 0.0));
            std::mem::swap(&mut dist, &mut best_dist);
            pick
        } else {
            // Every sample coincides with a chosen centre: take the lowest unused index.
            (0..n).find(|i| !chosen.contains(i)).unwrap_or(0)
        };
        chosen.push(pick);
        centers[c * d..(c + 1) * d].copy_from_slice(&sample(pick));
    }
    centers
}

/// Weights summed in blocks of [`BLOCK`] samples, so that a draw proportional to the weights walks the blocks and
/// then one block, instead of adding every weight in sequence.
#[derive(Default)]
struct Blocks {
    sums: Vec<f64>,
}

impl Blocks {
    #[inline(always)]
    #[allow(clippy::inline_always)]
    fn load(&mut self, weights: &[f64]) {
        self.sums.clear();
        self.sums.extend(weights.chunks(BLOCK).map(lane_sum));
    }

    fn total(&self) -> f64 {
        self.sums.iter().sum()
    }

    /// The sample at which the running sum of the weights (block sums, then the weights within the block) first
    /// exceeds `u` (`0 ≤ u < Σ w`); rounding can leave the sum marginally below `u`, and then the last sample with
    /// positive weight is taken.
    fn draw(&self, weights: &[f64], u: f64) -> usize {
        let mut acc = 0.0;
        for (b, &s) in self.sums.iter().enumerate() {
            if acc + s > u {
                for (i, &w) in weights.iter().enumerate().skip(b * BLOCK).take(BLOCK) {
                    acc += w;
                    if w > 0.0 && acc > u {
                        return i;
                    }
                }
            } else {
                acc += s;
            }
        }
        weights.iter().rposition(|&w| w > 0.0).unwrap_or(0)
    }
}

/// Squared distances of every sample to `point` (`d` values), one dimension at a time: per sample the same
/// additions in the same order as a sum over its dimensions.
#[inline(always)]
#[allow(clippy::inline_always)]
fn sq_dists(cols: &[f64], n: usize, d: usize, point: &[f64], out: &mut [f64]) {
    let out = &mut out[..n];
    out.fill(0.0);
    for (j, &p) in point.iter().enumerate().take(d) {
        for (o, &x) in out.iter_mut().zip(&cols[j * n..(j + 1) * n]) {
            let t = x - p;
            *o += t * t;
        }
    }
}

/// Assigns every sample to its nearest centre (lowest index on ties); returns the inertia. `scratch` holds `n`
/// values for dimensions above 4.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
#[allow(clippy::inline_always)]
fn assign(
    cols: &[f64],
    n: usize,
    d: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
    scratch: &mut [f64],
) -> f64 {
    let (labels, dist) = (&mut labels[..n], &mut dist[..n]);
    dist.fill(f64::INFINITY);
    labels.fill(0);
    match d {
        1 => assign_fixed::<1>(cols, n, centers, k, labels, dist),
        2 => assign_fixed::<2>(cols, n, centers, k, labels, dist),
        3 => assign_fixed::<3>(cols, n, centers, k, labels, dist),
        4 => assign_fixed::<4>(cols, n, centers, k, labels, dist),
        _ => {
            for (c, center) in centers.chunks_exact(d).enumerate().take(k) {
                sq_dists(cols, n, d, center, scratch);
                keep_nearer(c, &scratch[..n], labels, dist);
            }
        }
    }
    lane_sum(dist)
}

/// Where `v` is below the best distance so far, centre `c` becomes the label. Selects, not a branch, so that the
/// loop vectorizes; a tie keeps the lower centre.
#[inline(always)]
#[allow(clippy::inline_always)]
fn keep_nearer(c: usize, v: &[f64], labels: &mut [usize], dist: &mut [f64]) {
    for ((label, best), &v) in labels.iter_mut().zip(dist.iter_mut()).zip(v) {
        let better = v < *best;
        *best = if better { v } else { *best };
        *label = if better { c } else { *label };
    }
}

/// [`assign`] for a compile-time dimension: per block of [`LANES`] samples, the distance to every centre with the
/// best so far kept in registers (one store per sample, not one masked store per centre), the same arithmetic in
/// the same order per sample as [`sq_dists`].
#[inline(always)]
#[allow(clippy::inline_always)]
fn assign_fixed<const D: usize>(
    cols: &[f64],
    n: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
) {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let (cs, _) = centers.as_chunks::<D>();
    let cs = &cs[..k];
    let (label_blocks, _) = labels[..n].as_chunks_mut::<LANES>();
    let (dist_blocks, _) = dist[..n].as_chunks_mut::<LANES>();
    for (b, (label, best)) in label_blocks.iter_mut().zip(dist_blocks.iter_mut()).enumerate() {
        (*best, *label, _) = block_nearest(&block_of(&col, b), cs);
    }
    assign_tail(&col, cs, labels, dist);
}

/// Block `b` of [`LANES`] samples, dimension by dimension.
#[inline(always)]
#[allow(clippy::inline_always)]
fn block_of<const D: usize>(col: &[&[f64]; D], b: usize) -> [[f64; LANES]; D] {
    std::array::from_fn(|j| std::array::from_fn(|l| col[j][b * LANES + l]))
}

/// The samples after the last whole block of [`LANES`]: nearest centre (lowest index on ties) and its squared
/// distance, with the arithmetic of [`block_nearest`] per sample.
#[inline(always)]
#[allow(clippy::inline_always)]
fn assign_tail<const D: usize>(col: &[&[f64]; D], cs: &[[f64; D]], labels: &mut [usize], dist: &mut [f64]) {
    let n = col.first().map_or(labels.len(), |c| c.len());
    for i in n - n % LANES..n {
        let (mut nearest, mut which) = (f64::INFINITY, 0);
        for (c, center) in cs.iter().enumerate() {
            let mut v = 0.0;
            for j in 0..D {
                let t = col[j][i] - center[j];
                v += t * t;
            }
            if v < nearest {
                (nearest, which) = (v, c);
            }
        }
        labels[i] = which;
        dist[i] = nearest;
    }
}

/// Samples per cluster. Four counters per cluster, sample i counting in counter i mod 4: consecutive samples (often
/// of one cluster) do not wait on each other's increment.
#[inline(always)]
#[allow(clippy::inline_always)]
fn count_labels(labels: &[usize], counts: &mut [usize]) {
    let mut lane_counts = vec![[0usize; 4]; counts.len()];
    let (label_blocks, label_tail) = labels.as_chunks::<4>();
    for block in label_blocks {
        for (l, &c) in block.iter().enumerate() {
            lane_counts[c][l] += 1;
        }
    }
    for &c in label_tail {
        lane_counts[c][0] += 1;
    }
    for (count, lanes) in counts.iter_mut().zip(&lane_counts) {
        *count = lanes.iter().sum();
    }
}

/// Relative slack of every bound of [`Bounds`]: far above the rounding of a squared distance (a few units of
/// 1e-16 relative, all its terms being non-negative) and of the bounds' own updates, so that a bound holds for the
/// exact distances and a strict gap between bounds implies the same order of the computed squared distances.
const BOUND_SLACK: f64 = 1e-9;

/// Label for a block whose samples do not share one cluster, or whose bounds are not known.
const NO_LABEL: usize = usize::MAX;

/// Hamerly's bounds (Hamerly 2010, "Making k-means even faster"), kept per block of [`LANES`] samples that share a
/// cluster (time-ordered data comes in runs of one cluster): `upper[b]` is at least the distance of each of the
/// block's samples to its centre, `lower[b]` at most its distance to any other centre. Where `upper` is below
/// `lower`, or below half the distance from the block's centre to the nearest other one, no sample of the block can
/// have changed cluster, and the block is not recomputed; every other block is assigned as [`assign_fixed`] does,
/// with the same arithmetic, so labels are those of the full assignment in every iteration.
struct Bounds {
    label: Vec<usize>,
    upper: Vec<f64>,
    lower: Vec<f64>,
    /// Half the distance from each centre to its nearest other centre (lower bound).
    half_gap: Vec<f64>,
}

impl Bounds {
    fn new(n: usize) -> Self {
        let blocks = n / LANES;
        Self { label: vec![NO_LABEL; blocks], upper: vec![0.0; blocks], lower: vec![0.0; blocks], half_gap: Vec::new() }
    }

    /// Every block is recomputed at the next assignment.
    fn forget(&mut self) {
        self.label.fill(NO_LABEL);
    }

    /// Loosens the bounds by how far the centres moved from `old` to `new` (row-major, `d` per centre), and sets
    /// the centres' half gaps for the next assignment.
    #[inline(always)]
    #[allow(clippy::inline_always)]
    fn moved(&mut self, old: &[f64], new: &[f64], d: usize) {
        let distance = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt();
        let moves: Vec<f64> =
            old.chunks_exact(d).zip(new.chunks_exact(d)).map(|(a, b)| distance(a, b) * (1.0 + BOUND_SLACK)).collect();
        let most = moves.iter().fold(0.0, |m: f64, &v| m.max(v));
        for ((label, upper), lower) in self.label.iter().zip(&mut self.upper).zip(&mut self.lower) {
            if *label != NO_LABEL {
                *upper = (*upper + moves[*label]) * (1.0 + BOUND_SLACK);
                *lower = (*lower - most) * (1.0 - BOUND_SLACK);
            }
        }
        let centres: Vec<&[f64]> = new.chunks_exact(d).collect();
        self.half_gap = (0..centres.len())
            .map(|a| {
                let nearest = (0..centres.len())
                    .filter(|&b| b != a)
                    .map(|b| distance(centres[a], centres[b]))
                    .fold(f64::INFINITY, f64::min);
                0.5 * nearest * (1.0 - BOUND_SLACK)
            })
            .collect();
    }

    /// Whether block `b`'s labels are proven unchanged.
    #[inline(always)]
    #[allow(clippy::inline_always)]
    fn holds(&self, b: usize) -> bool {
        let label = self.label[b];
        label != NO_LABEL && self.upper[b] < self.lower[b].max(self.half_gap[label])
    }
}

/// [`assign`] that skips the blocks [`Bounds`] prove unchanged (their `dist` stays as it was) and renews the
/// bounds of the others; returns whether any block was skipped. Dimensions above 4 take the full assignment.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
#[allow(clippy::inline_always)]
fn assign_bounded(
    cols: &[f64],
    n: usize,
    d: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
    scratch: &mut [f64],
    bounds: &mut Bounds,
) -> bool {
    match d {
        1 => assign_bounded_fixed::<1>(cols, n, centers, k, labels, dist, bounds),
        2 => assign_bounded_fixed::<2>(cols, n, centers, k, labels, dist, bounds),
        3 => assign_bounded_fixed::<3>(cols, n, centers, k, labels, dist, bounds),
        4 => assign_bounded_fixed::<4>(cols, n, centers, k, labels, dist, bounds),
        _ => {
            assign(cols, n, d, centers, k, labels, dist, scratch);
            false
        }
    }
}

/// Nearest centre of each of a block's samples (lowest index on ties), its squared distance, and the squared
/// distance to the second nearest: per sample the arithmetic of [`sq_dists`], in the same order (shared by
/// [`assign_fixed`] and [`assign_bounded_fixed`]).
#[inline(always)]
#[allow(clippy::inline_always)]
fn block_nearest<const D: usize>(
    x: &[[f64; LANES]; D],
    cs: &[[f64; D]],
) -> ([f64; LANES], [usize; LANES], [f64; LANES]) {
    let mut nearest = [f64::INFINITY; LANES];
    let mut second = [f64::INFINITY; LANES];
    let mut which = [0usize; LANES];
    for (c, center) in cs.iter().enumerate() {
        let mut v = [0.0; LANES];
        for j in 0..D {
            for l in 0..LANES {
                let t = x[j][l] - center[j];
                v[l] += t * t;
            }
        }
        for l in 0..LANES {
            let better = v[l] < nearest[l];
            let runner_up = if v[l] < second[l] { v[l] } else { second[l] };
            second[l] = if better { nearest[l] } else { runner_up };
            nearest[l] = if better { v[l] } else { nearest[l] };
            which[l] = if better { c } else { which[l] };
        }
    }
    (nearest, which, second)
}

#[inline(always)]
#[allow(clippy::inline_always)]
fn assign_bounded_fixed<const D: usize>(
    cols: &[f64],
    n: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
    bounds: &mut Bounds,
) -> bool {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let (cs, _) = centers.as_chunks::<D>();
    let cs = &cs[..k];
    let (label_blocks, _) = labels[..n].as_chunks_mut::<LANES>();
    let (dist_blocks, _) = dist[..n].as_chunks_mut::<LANES>();
    let mut skipped = false;
    for (b, (label, best)) in label_blocks.iter_mut().zip(dist_blocks.iter_mut()).enumerate() {
        if bounds.holds(b) {
            skipped = true;
            continue;
        }
        let (nearest, which, second) = block_nearest(&block_of(&col, b), cs);
        *label = which;
        *best = nearest;
        bounds.label[b] = if which.iter().all(|&c| c == which[0]) { which[0] } else { NO_LABEL };
        bounds.upper[b] = nearest.iter().fold(0.0, |m: f64, &v| m.max(v)).sqrt() * (1.0 + BOUND_SLACK);
        bounds.lower[b] = second.iter().fold(f64::INFINITY, |m: f64, &v| m.min(v)).sqrt() * (1.0 - BOUND_SLACK);
    }
    assign_tail(&col, cs, labels, dist);
    skipped
}

/// Recomputes centres as cluster means (each coordinate a lane sum over the cluster's samples), given the samples
/// per cluster ([`count_labels`]). An empty cluster takes the sample farthest from its current centre (that sample is
/// relabelled, and `dist` must be exact); if every distance is zero the cluster keeps its previous centre.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
#[allow(clippy::inline_always)]
fn update_centers(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
    out: &mut [f64],
    counts: &mut [usize],
    previous: &[f64],
) {
    for c in 0..k {
        if counts[c] > 0 {
            continue;
        }
        let mut far = None;
        let mut far_d = 0.0;
        for (i, &v) in dist.iter().enumerate() {
            if v > far_d && counts[labels[i]] > 1 {
                far_d = v;
                far = Some(i);
            }
        }
        if let Some(i) = far {
            counts[labels[i]] -= 1;
            labels[i] = c;
            dist[i] = 0.0;
            counts[c] = 1;
        }
    }
    let sums = cluster_sums(cols, n, d, k, labels);
    for c in 0..k {
        let dst = &mut out[c * d..(c + 1) * d];
        if counts[c] == 0 {
            dst.copy_from_slice(&previous[c * d..(c + 1) * d]);
            continue;
        }
        let inv = 1.0 / counts[c] as f64;
        for (v, s) in dst.iter_mut().zip(&sums[c * d..(c + 1) * d]) {
            *v = s * inv;
        }
    }
}

/// Mean over dimensions of the per-dimension (population) variance.
#[inline(always)]
#[allow(clippy::inline_always)]
fn mean_variance(cols: &[f64], n: usize, d: usize) -> f64 {
    let nf = n as f64;
    let mut total = 0.0;
    let mut centred = vec![0.0; n];
    for x in cols.chunks_exact(n).take(d) {
        let mean = lane_sum(x) / nf;
        for (e, &v) in centred.iter_mut().zip(x) {
            *e = (v - mean) * (v - mean);
        }
        total += lane_sum(&centred) / nf;
    }
    total / d as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn blobs() -> DMatrix<f64> {
        // Three tight, well-separated groups of four points.
        let pts = [
            (0.0, 0.0),
            (0.1, 0.0),
            (0.0, 0.1),
            (0.1, 0.1),
            (10.0, 0.0),
            (10.1, 0.0),
            (10.0, 0.1),
            (10.1, 0.1),
            (0.0, 10.0),
            (0.1, 10.0),
            (0.0, 10.1),
            (0.1, 10.1),
        ];
        DMatrix::from_fn(pts.len(), 2, |r, c| if c == 0 { pts[r].0 } else { pts[r].1 })
    }

    /// Points on a regular ring: many equally good partitions.
    fn ring(n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(n, 2, |r, c| {
            let a = std::f64::consts::TAU * r as f64 / n as f64;
            if c == 0 { a.cos() } else { a.sin() }
        })
    }

    fn run(data: &DMatrix<f64>, k: usize, seed: u64) -> KMeansResult {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        kmeans(data, &KMeansParams::new(k), &mut rng).unwrap()
    }

    fn bits(r: &KMeansResult) -> (Vec<usize>, Vec<u64>, u64) {
        (r.labels.clone(), r.centers.iter().map(|v| v.to_bits()).collect(), r.inertia.to_bits())
    }

    #[test]
    fn separates_blobs_and_reports_inertia() {
        let data = blobs();
        for seed in 0..10 {
            let r = run(&data, 3, seed);
            for g in 0..3 {
                let l = r.labels[4 * g];
                assert!((1..4).all(|j| r.labels[4 * g + j] == l), "seed {seed}");
            }
            assert!(r.labels[0] != r.labels[4] && r.labels[4] != r.labels[8]);
            // Each group of four has inertia 4 · (0.05² + 0.05²) = 0.02.
            assert!((r.inertia - 0.06).abs() < 1e-12, "seed {seed}: {}", r.inertia);
            assert!(r.converged);
            let recomputed: f64 =
                (0..data.nrows()).map(|i| (data.row(i) - r.centers.row(r.labels[i])).norm_squared()).sum();
            assert!((recomputed - r.inertia).abs() < 1e-12);
        }
    }

    #[test]
    fn bit_identical_for_same_seed() {
        let data = ring(50);
        for seed in [0, 7, 123_456] {
            assert_eq!(bits(&run(&data, 4, seed)), bits(&run(&data, 4, seed)));
        }
    }

    #[test]
    fn different_seeds_differ_on_ambiguous_data() {
        let data = ring(50);
        let base = bits(&run(&data, 4, 1));
        assert!((2..12).any(|s| bits(&run(&data, 4, s)) != base));
    }

    #[test]
    fn ties_go_to_lowest_centre() {
        // Sample at 0 is equidistant from centres at −1 and +1.
        let centers = [1.0, -1.0];
        for d in [1, 5] {
            // The same sample and centres in `d` dimensions (zeros beyond the first): the fixed-dimension and the
            // general loop.
            let cols = vec![0.0; d];
            let centers: Vec<f64> = centers.iter().flat_map(|&c| std::iter::once(c).chain(vec![0.0; d - 1])).collect();
            let (mut labels, mut dist, mut scratch) = ([9], [0.0], [0.0]);
            let inertia = assign(&cols, 1, d, &centers, 2, &mut labels, &mut dist, &mut scratch);
            assert_eq!(labels[0], 0, "d = {d}");
            assert!((inertia - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn duplicate_points_do_not_panic() {
        let data = DMatrix::from_row_slice(4, 1, &[1.0, 1.0, 1.0, 2.0]);
        let r = run(&data, 3, 5);
        assert_eq!(r.labels.len(), 4);
        assert!(r.inertia.is_finite());
    }

    #[test]
    fn error_invalid_parameter() {
        let data = blobs();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        for p in [
            KMeansParams::new(0),
            KMeansParams { max_iter: 0, ..KMeansParams::new(2) },
            KMeansParams { tol: f64::NAN, ..KMeansParams::new(2) },
        ] {
            let e = kmeans(&data, &p, &mut rng).unwrap_err();
            assert!(matches!(e, KMeansError::InvalidParameter { .. }), "{p:?}");
        }
    }

    #[test]
    fn error_empty_data() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let e = kmeans(&DMatrix::zeros(5, 0), &KMeansParams::new(2), &mut rng).unwrap_err();
        assert_eq!(e, KMeansError::EmptyData);
    }

    #[test]
    fn error_too_few_samples() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let e = kmeans(&DMatrix::zeros(2, 1), &KMeansParams::new(3), &mut rng).unwrap_err();
        assert_eq!(e, KMeansError::TooFewSamples { samples: 2, k: 3 });
    }

    #[test]
    fn error_non_finite_data() {
        let mut data = blobs();
        data[(5, 1)] = f64::INFINITY;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let e = kmeans(&data, &KMeansParams::new(2), &mut rng).unwrap_err();
        assert_eq!(e, KMeansError::NonFiniteData { row: 5, col: 1 });
    }

    /// Column-major samples with negative values, exact zeros of both signs and repeated points, `n` not a multiple
    /// of the lanes.
    fn awkward_cols(n: usize, d: usize) -> Vec<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        (0..n * d)
            .map(|i| match i % 7 {
                0 => 0.0,
                1 => -0.0,
                2 => 0.5,
                _ => rng.random::<f64>() * 2.0 - 1.0,
            })
            .collect()
    }

    #[test]
    fn fixed_dimension_assignment_matches_general_path_bitwise() {
        let (n, k) = (203, 5);
        for d in 1..=4 {
            let cols = awkward_cols(n, d);
            // Centres: samples (so that exact ties occur) and one point off the data.
            let mut centers: Vec<f64> =
                [0, 7, 7, 50].iter().flat_map(|&i| (0..d).map(move |j| (i, j))).map(|(i, j)| cols[j * n + i]).collect();
            centers.extend(std::iter::repeat_n(0.25, d));
            let (mut fixed_labels, mut fixed_dist) = (vec![0; n], vec![0.0; n]);
            let fixed = assign(&cols, n, d, &centers, k, &mut fixed_labels, &mut fixed_dist, &mut vec![0.0; n]);
            let (mut labels, mut dist, mut scratch) = (vec![0; n], vec![f64::INFINITY; n], vec![0.0; n]);
            for (c, center) in centers.chunks_exact(d).enumerate() {
                sq_dists(&cols, n, d, center, &mut scratch);
                keep_nearer(c, &scratch, &mut labels, &mut dist);
            }
            assert_eq!(fixed_labels, labels, "d = {d}");
            assert_eq!(
                fixed_dist.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                dist.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            assert_eq!(fixed.to_bits(), lane_sum(&dist).to_bits());
        }
    }

    #[test]
    fn one_pass_cluster_sums_match_masked_sums_bitwise() {
        let (n, k) = (203, 4);
        for d in 1..=4 {
            let cols = awkward_cols(n, d);
            // Runs of one cluster (as in time-ordered data), scattered labels, and an empty cluster 3.
            let labels: Vec<usize> = (0..n)
                .map(|i| {
                    if i < 60 {
                        0
                    } else if i % 3 == 0 {
                        1
                    } else {
                        2
                    }
                })
                .collect();
            let sums = cluster_sums(&cols, n, d, k, &labels);
            for c in 0..k {
                for j in 0..d {
                    let masked = masked_lane_sum(&cols[j * n..(j + 1) * n], &labels, c);
                    assert_eq!(sums[c * d + j].to_bits(), masked.to_bits(), "d = {d}, cluster {c}, dimension {j}");
                }
            }
        }
    }

    /// The Lloyd loop with the full assignment in every iteration: what [`kmeans_cols`] computes with its bounds.
    fn kmeans_cols_full<R: Rng + ?Sized>(
        cols: &[f64],
        n: usize,
        d: usize,
        params: &KMeansParams,
        rng: &mut R,
    ) -> KMeansFit {
        let k = params.k;
        let mut centers = seed_plus_plus(cols, n, d, k, rng);
        let tol_abs = params.tol * mean_variance(cols, n, d);
        let (mut labels, mut dist, mut scratch) = (vec![0usize; n], vec![0.0; n], vec![0.0; n]);
        let (mut new_centers, mut counts) = (vec![0.0; k * d], vec![0usize; k]);
        let (mut iterations, mut converged) = (0, false);
        while iterations < params.max_iter {
            iterations += 1;
            assign(cols, n, d, &centers, k, &mut labels, &mut dist, &mut scratch);
            count_labels(&labels, &mut counts);
            update_centers(cols, n, d, k, &mut labels, &mut dist, &mut new_centers, &mut counts, &centers);
            let shift: f64 = centers.iter().zip(&new_centers).map(|(a, b)| (a - b) * (a - b)).sum();
            std::mem::swap(&mut centers, &mut new_centers);
            if shift <= tol_abs {
                converged = true;
                break;
            }
        }
        let inertia = assign(cols, n, d, &centers, k, &mut labels, &mut dist, &mut scratch);
        KMeansFit { labels, centers, inertia, iterations, converged }
    }

    /// Time-ordered demos: `demos` runs of `steps` samples of (t, a smooth curve), column-major, as the GMM stage
    /// stacks them.
    fn runs(demos: usize, steps: usize, d: usize, seed: u64) -> Vec<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let n = demos * steps;
        let mut cols = vec![0.0; n * d];
        for demo in 0..demos {
            let phase: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
            for s in 0..steps {
                let i = demo * steps + s;
                let t = s as f64 / (steps - 1) as f64;
                cols[i] = t;
                for j in 1..d {
                    cols[j * n + i] = (3.0 * t + phase[j]).sin() * (1.0 + 0.1 * phase[j]) + 0.01 * rng.random::<f64>();
                }
            }
        }
        cols
    }

    #[test]
    fn bounded_assignment_gives_the_full_assignments_result_bitwise() {
        let mut cases: Vec<(String, Vec<f64>, usize, usize, usize)> = Vec::new();
        for d in 1..=5 {
            cases.push((format!("runs d = {d}"), runs(9, 203, d, 3), 9 * 203, d, 8));
            cases.push((format!("awkward d = {d}"), awkward_cols(203, d), 203, d, 5));
        }
        // Many duplicates: clusters empty out and are re-seeded.
        let dup: Vec<f64> = (0..300).map(|i: i32| if i % 150 < 140 { 0.0 } else { f64::from(i % 7) }).collect();
        cases.push(("duplicates".into(), dup, 150, 2, 6));
        cases.push(("one cluster".into(), runs(3, 50, 3, 1), 150, 3, 1));
        for (name, cols, n, d, k) in &cases {
            for seed in 0..12 {
                let params = KMeansParams::new(*k);
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
                let fast = kmeans_cols(cols, *n, *d, &params, &mut rng);
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
                let full = kmeans_cols_full(cols, *n, *d, &params, &mut rng);
                assert_eq!(fast.labels, full.labels, "{name}, seed {seed}");
                assert_eq!(
                    fast.centers.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    full.centers.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "{name}, seed {seed}"
                );
                assert_eq!(fast.inertia.to_bits(), full.inertia.to_bits(), "{name}, seed {seed}");
                assert_eq!((fast.iterations, fast.converged), (full.iterations, full.converged), "{name}, seed {seed}");
            }
        }
    }

    #[test]
    fn bounds_skip_most_blocks_once_time_ordered_clusters_settle() {
        let (n, d, k) = (9 * 203, 3, 8);
        let cols = runs(9, 203, d, 3);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let mut centers = seed_plus_plus(&cols, n, d, k, &mut rng);
        let (mut labels, mut dist, mut scratch) = (vec![0usize; n], vec![0.0; n], vec![0.0; n]);
        let (mut new_centers, mut counts) = (vec![0.0; k * d], vec![0usize; k]);
        let mut bounds = Bounds::new(n);
        let blocks = n / LANES;
        let mut recomputed = Vec::new();
        for _ in 0..30 {
            assign_bounded(&cols, n, d, &centers, k, &mut labels, &mut dist, &mut scratch, &mut bounds);
            count_labels(&labels, &mut counts);
            update_centers(&cols, n, d, k, &mut labels, &mut dist, &mut new_centers, &mut counts, &centers);
            bounds.moved(&centers, &new_centers, d);
            std::mem::swap(&mut centers, &mut new_centers);
            recomputed.push((0..blocks).filter(|&b| !bounds.holds(b)).count());
        }
        // The first assignment computes every block; once the centres settle, only the blocks that straddle two
        // clusters (or lie near the boundary) are computed again.
        let last = recomputed[recomputed.len() - 1];
        assert!(last < blocks / 4, "blocks recomputed per iteration: {recomputed:?} of {blocks}");
        assert!(recomputed[0] > last, "{recomputed:?}");
    }
}
