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
    let mut rows = vec![0.0; n * d];
    for r in 0..n {
        for c in 0..d {
            let v = data[(r, c)];
            if !v.is_finite() {
                return Err(KMeansError::NonFiniteData { row: r, col: c });
            }
            rows[r * d + c] = v;
        }
    }
    let out = kmeans_rows(&rows, n, d, params, rng);
    Ok(KMeansResult {
        labels: out.labels,
        centers: DMatrix::from_row_slice(params.k, d, &out.centers),
        inertia: out.inertia,
        iterations: out.iterations,
        converged: out.converged,
    })
}

// ---------------------------------------------------------------------------------------
// Crate-internal implementation on row-major storage.
// ---------------------------------------------------------------------------------------

/// Result of [`kmeans_rows`]; `centers` is row-major `k × d`.
#[derive(Debug, Clone)]
pub(crate) struct KMeansRows {
    pub(crate) labels: Vec<usize>,
    pub(crate) centers: Vec<f64>,
    pub(crate) inertia: f64,
    pub(crate) iterations: usize,
    pub(crate) converged: bool,
}

/// k-means on validated row-major data: finite, `d ≥ 1`, `1 ≤ k ≤ n`, `max_iter ≥ 1`,
/// finite non-negative `tol`.
pub(crate) fn kmeans_rows<R: Rng + ?Sized>(
    rows: &[f64],
    n: usize,
    d: usize,
    params: &KMeansParams,
    rng: &mut R,
) -> KMeansRows {
    let k = params.k;
    let mut centers = seed_plus_plus(rows, n, d, k, rng);
    let tol_abs = params.tol * mean_variance(rows, n, d);
    let mut labels = vec![0usize; n];
    let mut dist = vec![0.0; n];
    let mut new_centers = vec![0.0; k * d];
    let mut counts = vec![0usize; k];
    let mut iterations = 0;
    let mut converged = false;
    let cols = (1..=4).contains(&d).then(|| to_cols(rows, n, d));
    let assign = |centers: &[f64], labels: &mut [usize], dist: &mut [f64]| match &cols {
        Some(cols) => assign_cols(cols, n, d, centers, k, labels, dist),
        None => assign(rows, n, d, centers, k, labels, dist),
    };
    while iterations < params.max_iter {
        iterations += 1;
        assign(&centers, &mut labels, &mut dist);
        update_centers(rows, n, d, k, &mut labels, &mut dist, &mut new_centers, &mut counts, &centers);
        let shift: f64 = centers.iter().zip(&new_centers).map(|(a, b)| (a - b) * (a - b)).sum();
        std::mem::swap(&mut centers, &mut new_centers);
        if shift <= tol_abs {
            converged = true;
            break;
        }
    }
    let inertia = assign(&centers, &mut labels, &mut dist);
    KMeansRows { labels, centers, inertia, iterations, converged }
}

/// Greedy k-means++ seeding (Arthur & Vassilvitskii, 2007, §5): the first centre is a uniformly drawn sample; for
/// each further one, `2 + ⌊ln k⌋` candidates are drawn with probability proportional to their squared distance to
/// the nearest chosen centre, and the candidate that leaves the smallest total squared distance is kept (lowest draw
/// on ties). More candidates per centre make poor starts rarer than with one draw (scikit-learn seeds the same way).
fn seed_plus_plus<R: Rng + ?Sized>(rows: &[f64], n: usize, d: usize, k: usize, rng: &mut R) -> Vec<f64> {
    let mut centers = vec![0.0; k * d];
    let mut chosen = Vec::with_capacity(k);
    let first = rng.random_range(0..n);
    chosen.push(first);
    centers[..d].copy_from_slice(&rows[first * d..(first + 1) * d]);
    let mut dist: Vec<f64> = (0..n).map(|i| sq_dist(&rows[i * d..(i + 1) * d], &centers[..d])).collect();
    // ⌊ln k⌋ for k ≥ 1 is small and non-negative.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let trials = 2 + (k as f64).ln().floor() as usize;
    let mut trial_dist = vec![0.0; n];
    let mut best_dist = vec![0.0; n];
    for c in 1..k {
        let total: f64 = dist.iter().sum();
        let pick = if total > 0.0 {
            let mut best: Option<(usize, f64)> = None;
            for _ in 0..trials {
                let candidate = draw_proportional(&dist, rng.random::<f64>() * total);
                let src = &rows[candidate * d..(candidate + 1) * d];
                let mut potential = 0.0;
                for (i, (t, &di)) in trial_dist.iter_mut().zip(&dist).enumerate() {
                    let v = sq_dist(&rows[i * d..(i + 1) * d], src);
                    *t = if v < di { v } else { di };
                    potential += *t;
                }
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
        centers[c * d..(c + 1) * d].copy_from_slice(&rows[pick * d..(pick + 1) * d]);
    }
    centers
}

/// The sample at which the running sum of the weights first exceeds `u` (`0 ≤ u < Σ w`); rounding can leave the
/// sum marginally below `u`, and then the last sample with positive weight is taken.
fn draw_proportional(weights: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    let mut last_positive = 0;
    for (i, &w) in weights.iter().enumerate() {
        if w > 0.0 {
            last_positive = i;
            acc += w;
            if acc > u {
                return i;
            }
        }
    }
    last_positive
}

/// Assigns every sample to its nearest centre (lowest index on ties); returns inertia.
pub(crate) fn assign(
    rows: &[f64],
    n: usize,
    d: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
) -> f64 {
    if (1..=4).contains(&d) {
        return assign_cols(&to_cols(rows, n, d), n, d, centers, k, labels, dist);
    }
    let mut inertia = 0.0;
    for i in 0..n {
        let x = &rows[i * d..(i + 1) * d];
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for c in 0..k {
            let v = sq_dist(x, &centers[c * d..(c + 1) * d]);
            if v < best_d {
                best_d = v;
                best = c;
            }
        }
        labels[i] = best;
        dist[i] = best_d;
        inertia += best_d;
    }
    inertia
}

/// Row-major `n × d` samples as columns (`cols[j·n + i]`); the EM kernels use the same layout.
pub(crate) fn to_cols(rows: &[f64], n: usize, d: usize) -> Vec<f64> {
    let mut cols = vec![0.0; n * d];
    for (i, x) in rows.chunks_exact(d).enumerate() {
        for (j, v) in x.iter().enumerate() {
            cols[j * n + i] = *v;
        }
    }
    cols
}

/// [`assign`] on column-major data (`cols[j·n + i]`, `d` from 1 to 4).
fn assign_cols(
    cols: &[f64],
    n: usize,
    d: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
) -> f64 {
    match d {
        1 => assign_fixed::<1>(cols, n, centers, k, labels, dist),
        2 => assign_fixed::<2>(cols, n, centers, k, labels, dist),
        3 => assign_fixed::<3>(cols, n, centers, k, labels, dist),
        _ => assign_fixed::<4>(cols, n, centers, k, labels, dist),
    }
}

/// [`assign`] for a compile-time dimension on columns: the same arithmetic in the same order per sample (so the
/// same labels and distances, bit for bit), centre by centre over all samples so that the loop vectorizes.
fn assign_fixed<const D: usize>(
    cols: &[f64],
    n: usize,
    centers: &[f64],
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
) -> f64 {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let (cs, _) = centers.as_chunks::<D>();
    let (labels, dist) = (&mut labels[..n], &mut dist[..n]);
    dist.fill(f64::INFINITY);
    labels.fill(0);
    for (c, center) in cs.iter().enumerate().take(k) {
        for (i, (label, best)) in labels.iter_mut().zip(dist.iter_mut()).enumerate() {
            let mut v = 0.0;
            for j in 0..D {
                let t = col[j][i] - center[j];
                v += t * t;
            }
            // Selects, not a branch, so that the loop vectorizes.
            let better = v < *best;
            *best = if better { v } else { *best };
            *label = if better { c } else { *label };
        }
    }
    let mut inertia = 0.0;
    for &v in dist.iter() {
        inertia += v;
    }
    inertia
}

/// Recomputes centres as cluster means. An empty cluster takes the sample farthest
/// from its current centre (that sample is relabelled); if every distance is zero the
/// cluster keeps its previous centre.
#[allow(clippy::too_many_arguments)]
fn update_centers(
    rows: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &mut [usize],
    dist: &mut [f64],
    out: &mut [f64],
    counts: &mut [usize],
    previous: &[f64],
) {
    counts.fill(0);
    for &l in labels.iter() {
        counts[l] += 1;
    }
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
    out.fill(0.0);
    for i in 0..n {
        let l = labels[i];
        for (o, x) in out[l * d..(l + 1) * d].iter_mut().zip(&rows[i * d..(i + 1) * d]) {
            *o += x;
        }
    }
    for c in 0..k {
        let dst = &mut out[c * d..(c + 1) * d];
        if counts[c] == 0 {
            dst.copy_from_slice(&previous[c * d..(c + 1) * d]);
        } else {
            let inv = 1.0 / counts[c] as f64;
            for v in dst.iter_mut() {
                *v *= inv;
            }
        }
    }
}

/// Mean over dimensions of the per-dimension (population) variance.
fn mean_variance(rows: &[f64], n: usize, d: usize) -> f64 {
    let nf = n as f64;
    let mut total = 0.0;
    for c in 0..d {
        let mean = (0..n).map(|i| rows[i * d + c]).sum::<f64>() / nf;
        total += (0..n)
            .map(|i| {
                let e = rows[i * d + c] - mean;
                e * e
            })
            .sum::<f64>()
            / nf;
    }
    total / d as f64
}

#[inline]
fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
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
        let rows = [0.0];
        let centers = [1.0, -1.0];
        let mut labels = [9];
        let mut dist = [0.0];
        let inertia = assign(&rows, 1, 1, &centers, 2, &mut labels, &mut dist);
        assert_eq!(labels[0], 0);
        assert!((inertia - 1.0).abs() < 1e-15);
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
}
