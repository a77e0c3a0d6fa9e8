//! The inner loops of EM: E-step responsibilities by log-sum-exp and M-step scatter, with fixed-dimension
//! versions for D ≤ 4 that keep the Cholesky factor and the row in registers. Hand-written because they are
//! measurably faster than the general path for the 2-D to 4-D task-space data lfd fits (`cargo bench --bench learn`),
//! and tested bitwise against it.

use super::em::Prepared;
use super::{
    COLLAPSE_FRACTION, EmState, GmmError, exp_or_zero, log_density_from_quad, quad_form_fixed, quad_form_lower,
};

/// Log terms `ln π_k + ln N(x | μ_k, Σ_k)` written into `lp`; returns their maximum
/// (`-inf` when every component gives zero density).
#[inline]
pub(super) fn log_terms(x: &[f64], prep: &Prepared, k: usize, d: usize, lp: &mut [f64], diff: &mut [f64]) -> f64 {
    let dd = d * d;
    let mut max = f64::NEG_INFINITY;
    for (c, out) in lp.iter_mut().enumerate().take(k) {
        for ((o, xi), mi) in diff.iter_mut().zip(x).zip(&prep.means[c * d..(c + 1) * d]) {
            *o = xi - mi;
        }
        let q = quad_form_lower(&prep.linv[c * dd..(c + 1) * dd], diff, d);
        let v = log_density_from_quad(prep.log_coef[c], q);
        *out = v;
        if v > max {
            max = v;
        }
    }
    max
}

/// `ln p(x)` by log-sum-exp over the component terms.
pub(super) fn row_log_likelihood(
    x: &[f64],
    prep: &Prepared,
    k: usize,
    d: usize,
    lp: &mut [f64],
    diff: &mut [f64],
) -> f64 {
    let max = log_terms(x, prep, k, d, lp, diff);
    if max == f64::NEG_INFINITY {
        return max;
    }
    let s: f64 = lp.iter().map(|&v| exp_or_zero(v - max)).sum();
    max + s.ln()
}

/// E-step: responsibilities into `resp` (row-major `n × k`); returns the total
/// log-likelihood, or `-inf` as soon as one sample has zero density everywhere.
/// Dimensions 1–4 run a kernel specialised at compile time (same arithmetic, same
/// order, hence bit-identical to the general path).
pub(super) fn e_step(
    rows: &[f64],
    n: usize,
    d: usize,
    k: usize,
    prep: &Prepared,
    resp: &mut [f64],
    diff: &mut [f64],
) -> f64 {
    match d {
        1 => e_step_fixed::<1>(rows, k, prep, resp),
        2 => e_step_fixed::<2>(rows, k, prep, resp),
        3 => e_step_fixed::<3>(rows, k, prep, resp),
        4 => e_step_fixed::<4>(rows, k, prep, resp),
        _ => e_step_dyn(rows, n, d, k, prep, resp, diff),
    }
}

pub(super) fn e_step_dyn(
    rows: &[f64],
    n: usize,
    d: usize,
    k: usize,
    prep: &Prepared,
    resp: &mut [f64],
    diff: &mut [f64],
) -> f64 {
    let mut acc = LogLikelihoodSum::default();
    for i in 0..n {
        let r = &mut resp[i * k..(i + 1) * k];
        let max = log_terms(&rows[i * d..(i + 1) * d], prep, k, d, r, diff);
        if max == f64::NEG_INFINITY {
            return f64::NEG_INFINITY;
        }
        acc.add(max, normalise_row(r, max));
    }
    acc.total()
}

pub(super) fn e_step_fixed<const D: usize>(rows: &[f64], k: usize, prep: &Prepared, resp: &mut [f64]) -> f64 {
    let n = rows.len() / D;
    // The data as columns, so that the per-component loop below runs over contiguous samples with no dependency
    // between them (it vectorizes). Each term is computed with exactly the arithmetic of `quad_form_fixed`.
    let mut cols = vec![0.0; n * D];
    for (i, x) in rows.chunks_exact(D).enumerate() {
        for (j, v) in x.iter().enumerate() {
            cols[j * n + i] = *v;
        }
    }
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let mut terms = vec![0.0; n];
    for c in 0..k {
        let mu: [f64; D] = std::array::from_fn(|j| prep.means[c * D + j]);
        let l: [[f64; D]; D] = std::array::from_fn(|a| std::array::from_fn(|b| prep.linv[c * D * D + a * D + b]));
        let coef = prep.log_coef[c];
        for (i, out) in terms.iter_mut().enumerate() {
            let diff: [f64; D] = std::array::from_fn(|j| col[j][i] - mu[j]);
            *out = log_density_from_quad(coef, quad_form_fixed(&l, &diff));
        }
        for (r, t) in resp.chunks_exact_mut(k).zip(&terms) {
            r[c] = *t;
        }
    }
    let mut acc = LogLikelihoodSum::default();
    for r in resp.chunks_exact_mut(k) {
        let max = r.iter().copied().fold(f64::NEG_INFINITY, |m, v| if v > m { v } else { m });
        if max == f64::NEG_INFINITY {
            return f64::NEG_INFINITY;
        }
        acc.add(max, normalise_row(r, max));
    }
    acc.total()
}

/// Accumulates `Σ_n (max_n + ln s_n)` with one logarithm per batch of rows: the
/// factors `s_n ∈ [1, K]` are multiplied until the product passes `1e280`.
#[derive(Default)]
pub(super) struct LogLikelihoodSum {
    pub(super) max_sum: f64,
    pub(super) log_sum: f64,
    pub(super) product: Option<f64>,
}

impl LogLikelihoodSum {
    #[inline]
    pub(super) fn add(&mut self, max: f64, s: f64) {
        self.max_sum += max;
        let p = self.product.map_or(s, |p| p * s);
        if p > 1e280 {
            self.log_sum += p.ln();
            self.product = None;
        } else {
            self.product = Some(p);
        }
    }

    pub(super) fn total(&self) -> f64 {
        self.max_sum + self.log_sum + self.product.map_or(0.0, f64::ln)
    }
}

/// Replaces log terms by `exp(v − max) / s` and returns `s = Σ exp(v − max)`, which is
/// at least 1 because the maximal term contributes exp(0).
#[inline]
pub(super) fn normalise_row(r: &mut [f64], max: f64) -> f64 {
    let mut s = 0.0;
    for v in r.iter_mut() {
        *v = exp_or_zero(*v - max);
        s += *v;
    }
    let inv = 1.0 / s;
    for v in r.iter_mut() {
        *v *= inv;
    }
    s
}

/// M-step: weights, means and regularised covariances from responsibilities.
#[allow(clippy::too_many_arguments)]
pub(super) fn m_step(
    rows: &[f64],
    n: usize,
    d: usize,
    k: usize,
    resp: &[f64],
    reg: f64,
    s: &mut EmState,
    nk: &mut [f64],
    diff: &mut [f64],
    iteration: usize,
) -> Result<(), GmmError> {
    let dd = d * d;
    nk.fill(0.0);
    for r in resp.chunks_exact(k) {
        for (a, &v) in nk.iter_mut().zip(r) {
            *a += v;
        }
    }
    let min_nk = COLLAPSE_FRACTION * n as f64;
    for (c, &w) in nk.iter().enumerate() {
        if !(w >= min_nk && w > 0.0) {
            return Err(GmmError::ComponentCollapsed { component: c, iteration, weight: w });
        }
    }
    s.means.fill(0.0);
    s.covs.fill(0.0);
    match d {
        1 => scatter_fixed::<1>(rows, k, resp, nk, &mut s.means, &mut s.covs),
        2 => scatter_fixed::<2>(rows, k, resp, nk, &mut s.means, &mut s.covs),
        3 => scatter_fixed::<3>(rows, k, resp, nk, &mut s.means, &mut s.covs),
        4 => scatter_fixed::<4>(rows, k, resp, nk, &mut s.means, &mut s.covs),
        _ => scatter_dyn(rows, n, d, k, resp, nk, &mut s.means, &mut s.covs, diff),
    }
    let total: f64 = nk.iter().sum();
    for ((cov, w), &n_c) in s.covs.chunks_exact_mut(dd).zip(&mut s.weights).zip(nk.iter()) {
        let inv = 1.0 / n_c;
        for a in 0..d {
            for b in 0..a {
                let v = cov[a * d + b] * inv;
                cov[a * d + b] = v;
                cov[b * d + a] = v;
            }
            cov[a * d + a] = cov[a * d + a] * inv + reg;
        }
        *w = n_c / total;
    }
    Ok(())
}

/// Weighted means (normalised by `nk`) and un-normalised weighted scatter about them
/// (lower triangle only) for a run-time dimension.
#[allow(clippy::too_many_arguments)]
pub(super) fn scatter_dyn(
    rows: &[f64],
    n: usize,
    d: usize,
    k: usize,
    resp: &[f64],
    nk: &[f64],
    means: &mut [f64],
    covs: &mut [f64],
    diff: &mut [f64],
) {
    let dd = d * d;
    for i in 0..n {
        let x = &rows[i * d..(i + 1) * d];
        for c in 0..k {
            let r = resp[i * k + c];
            for (m, xi) in means[c * d..(c + 1) * d].iter_mut().zip(x) {
                *m += r * xi;
            }
        }
    }
    for c in 0..k {
        let inv = 1.0 / nk[c];
        for m in &mut means[c * d..(c + 1) * d] {
            *m *= inv;
        }
    }
    for i in 0..n {
        let x = &rows[i * d..(i + 1) * d];
        for c in 0..k {
            let r = resp[i * k + c];
            for ((o, xi), mi) in diff.iter_mut().zip(x).zip(&means[c * d..(c + 1) * d]) {
                *o = xi - mi;
            }
            let cov = &mut covs[c * dd..(c + 1) * dd];
            for a in 0..d {
                let ra = r * diff[a];
                for (dst, db) in cov[a * d..=a * d + a].iter_mut().zip(diff.iter()) {
                    *dst += ra * db;
                }
            }
        }
    }
}

/// [`scatter_dyn`] for a compile-time dimension; identical arithmetic and order (every
/// accumulator sums over samples in ascending order), but component-major so that the
/// accumulators stay in registers.
pub(super) fn scatter_fixed<const D: usize>(
    rows: &[f64],
    k: usize,
    resp: &[f64],
    nk: &[f64],
    means: &mut [f64],
    covs: &mut [f64],
) {
    let (xs, _) = rows.as_chunks::<D>();
    let (mus, _) = means.as_chunks_mut::<D>();
    let (crows, _) = covs.as_chunks_mut::<D>();
    let (cs, _) = crows.as_chunks_mut::<D>();
    for (c, ((mu_out, cov_out), &w_total)) in mus.iter_mut().zip(cs.iter_mut()).zip(nk).enumerate() {
        let weights = resp.iter().skip(c).step_by(k);
        let mut mu = [0.0; D];
        for (x, &w) in xs.iter().zip(weights.clone()) {
            for j in 0..D {
                mu[j] += w * x[j];
            }
        }
        let inv = 1.0 / w_total;
        for v in &mut mu {
            *v *= inv;
        }
        let mut cov = [[0.0; D]; D];
        for (x, &w) in xs.iter().zip(weights) {
            let diff: [f64; D] = std::array::from_fn(|j| x[j] - mu[j]);
            for a in 0..D {
                let ra = w * diff[a];
                for b in 0..=a {
                    cov[a][b] += ra * diff[b];
                }
            }
        }
        *mu_out = mu;
        *cov_out = cov;
    }
}
