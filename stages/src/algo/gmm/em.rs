//! The EM iterations on flat row-major buffers: initialization (time bins or k-means), restarts, stopping.

use super::kernels::{EWork, e_step, m_step, m_step_labels};
use super::{
    DMatrix, GmmError, GmmFitParams, GmmInit, KMEANS_INIT_MAX_ITER, KMeansParams, SeedableRng, Xoshiro256PlusPlus,
    cholesky_lower, invert_lower, kmeans_cols, log_normaliser, restart_seed,
};

/// Mixture parameters: `weights[k]`, `means[k·d + i]`, `covs[k·d·d + i·d + j]`.
#[derive(Debug, Clone)]
pub(super) struct EmState {
    pub(super) weights: Vec<f64>,
    pub(super) means: Vec<f64>,
    pub(super) covs: Vec<f64>,
}

/// Per-component quantities for fast density evaluation.
pub(super) struct Prepared {
    /// `ln π_k − (d/2) ln 2π − ½ ln |Σ_k|`.
    pub(super) log_coef: Vec<f64>,
    pub(super) means: Vec<f64>,
    /// Row-major lower-triangular `L_k⁻¹`, `d × d` per component.
    pub(super) linv: Vec<f64>,
}

impl Prepared {
    pub(super) fn new(k: usize, d: usize) -> Self {
        Self { log_coef: vec![0.0; k], means: vec![0.0; k * d], linv: vec![0.0; k * d * d] }
    }

    /// Factorises every covariance; `Err(component)` if one is not PD.
    pub(super) fn load(&mut self, s: &EmState, k: usize, d: usize, l: &mut [f64]) -> Result<(), usize> {
        self.means.copy_from_slice(&s.means);
        let dd = d * d;
        for c in 0..k {
            if !cholesky_lower(&s.covs[c * dd..(c + 1) * dd], d, l) {
                return Err(c);
            }
            invert_lower(l, d, &mut self.linv[c * dd..(c + 1) * dd]);
            self.log_coef[c] = s.weights[c].ln() + log_normaliser(l, d);
        }
        Ok(())
    }
}

pub(super) struct RunOutcome {
    pub(super) state: EmState,
    pub(super) ll: f64,
    pub(super) history: Vec<f64>,
    pub(super) iterations: usize,
    pub(super) converged: bool,
}

/// Runs EM from every initialisation and keeps the highest final log-likelihood
/// (lowest restart index on ties). Failed restarts become warnings; if all fail, the
/// first error is returned.
pub(super) fn best_of_restarts(
    cols: &[f64],
    n: usize,
    d: usize,
    params: &GmmFitParams,
    seed: u64,
    warnings: &mut Vec<String>,
) -> Result<(RunOutcome, usize), GmmError> {
    let k = params.components;
    let runs = match params.init {
        GmmInit::KMeans => params.restarts,
        GmmInit::TimeBins { .. } => 1,
    };
    let mut best: Option<(RunOutcome, usize)> = None;
    let mut first_error = None;
    for r in 0..runs {
        let start = match params.init {
            GmmInit::KMeans => Start::KMeans(restart_seed(seed, r)),
            GmmInit::TimeBins { dim } => Start::Labels(time_bin_labels(cols, n, k, dim)),
        };
        let outcome = run_start(cols, n, d, k, params, start);
        match outcome {
            Ok(o) => {
                let better = best.as_ref().is_none_or(|(b, _)| o.ll > b.ll);
                if better {
                    best = Some((o, r));
                }
            }
            Err(e) => {
                warnings.push(format!("restart {r} failed: {e}"));
                first_error.get_or_insert(e);
            }
        }
    }
    // `runs ≥ 1`, so without a successful run there is a first error.
    best.ok_or_else(|| {
        first_error.unwrap_or(GmmError::InvalidParameter { name: "restarts", reason: "no run was made".into() })
    })
}

/// The samples of `data` by column (`cols[j·n + i]`: nalgebra's own storage, the layout of the EM kernels), or the
/// first non-finite entry in reading order (row by row).
pub(super) fn checked_cols(data: &DMatrix<f64>) -> Result<&[f64], GmmError> {
    let (n, d) = data.shape();
    match (0..n).flat_map(|r| (0..d).map(move |c| (r, c))).find(|&(r, c)| !data[(r, c)].is_finite()) {
        Some((row, col)) => Err(GmmError::NonFiniteData { row, col }),
        None => Ok(data.as_slice()),
    }
}

/// Copies `data` into row-major storage, rejecting non-finite entries.
pub(super) fn to_rows(data: &DMatrix<f64>) -> Result<Vec<f64>, GmmError> {
    checked_cols(data)?;
    let (n, d) = data.shape();
    Ok((0..n).flat_map(|r| (0..d).map(move |c| data[(r, c)])).collect())
}

/// Two-pass population variance of every column of column-major samples.
pub(super) fn column_variances(cols: &[f64], n: usize, d: usize) -> Vec<f64> {
    let nf = n as f64;
    cols.chunks_exact(n)
        .take(d)
        .map(|x| {
            let mean = x.iter().sum::<f64>() / nf;
            x.iter()
                .map(|v| {
                    let e = v - mean;
                    e * e
                })
                .sum::<f64>()
                / nf
        })
        .collect()
}

/// Labels from `k` equal-width bins of column `dim` of column-major samples (last bin closed on the right).
pub(super) fn time_bin_labels(cols: &[f64], n: usize, k: usize, dim: usize) -> Vec<usize> {
    let col = cols[dim * n..(dim + 1) * n].iter().copied();
    let lo = col.clone().fold(f64::INFINITY, f64::min);
    let hi = col.clone().fold(f64::NEG_INFINITY, f64::max);
    let width = (hi - lo) / k as f64;
    col.map(|t| {
        if width > 0.0 {
            // (t − lo)/width lies in [0, k] for t in [lo, hi], so the cast is exact
            // truncation of a small non-negative number.
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let b = ((t - lo) / width).floor() as usize;
            b.min(k - 1)
        } else {
            0
        }
    })
    .collect()
}

/// Initial parameters from hard assignments (one M-step on one-hot responsibilities, [`m_step_labels`]); `cols`
/// column-major.
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of [`run_start`].
pub(super) fn state_from_labels(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &[usize],
    reg: f64,
) -> Result<EmState, GmmError> {
    let mut state = EmState { weights: vec![0.0; k], means: vec![0.0; k * d], covs: vec![0.0; k * d * d] };
    m_step_labels(cols, n, d, k, labels, reg, &mut state)?;
    Ok(state)
}

/// [`state_from_labels`] by the general M-step on one-hot responsibilities (tests compare the two bitwise).
#[cfg(test)]
pub(super) fn state_from_one_hot(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &[usize],
    reg: f64,
) -> Result<EmState, GmmError> {
    let mut resp = vec![0.0; n * k];
    for (i, &l) in labels.iter().enumerate() {
        resp[l * n + i] = 1.0;
    }
    let mut state = EmState { weights: vec![0.0; k], means: vec![0.0; k * d], covs: vec![0.0; k * d * d] };
    let mut nk = vec![0.0; k];
    m_step(cols, n, d, k, &resp, reg, &mut state, &mut nk, 0)?;
    Ok(state)
}

/// How one EM run starts: from given labels (time bins), or from k-means seeded with a number.
#[derive(Clone, Debug)]
pub(super) enum Start {
    Labels(Vec<usize>),
    KMeans(u64),
}

/// One EM run: the initial labels (k-means for [`Start::KMeans`]), one M-step on them, then EM iterations until the
/// mean log-likelihood change drops below `tol`; `cols` column-major.
///
/// On x86-64 CPUs with AVX-512F or AVX2 the run (k-means included) is a copy compiled for it (8 or 4 lanes instead
/// of SSE2's 2). Every copy runs the same IEEE operations in the same order (no fused multiply-add), so the results
/// are bit-identical whichever runs; a test checks each copy the CPU can run.
#[allow(unsafe_code)]
pub(super) fn run_start(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    params: &GmmFitParams,
    start: Start,
) -> Result<RunOutcome, GmmError> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked on the line above; that is the only requirement of
        // `run_start_avx512`.
        return unsafe { run_start_avx512(cols, n, d, k, params, start) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked on the line above; that is the only requirement of `run_start_avx2`.
        return unsafe { run_start_avx2(cols, n, d, k, params, start) };
    }
    run_start_body(cols, n, d, k, params, start)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(super) fn run_start_avx512(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    params: &GmmFitParams,
    start: Start,
) -> Result<RunOutcome, GmmError> {
    run_start_body(cols, n, d, k, params, start)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) fn run_start_avx2(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    params: &GmmFitParams,
    start: Start,
) -> Result<RunOutcome, GmmError> {
    run_start_body(cols, n, d, k, params, start)
}

/// [`run_start`] on the baseline instruction set (tests compare it with the dispatched one).
#[inline(always)]
#[allow(clippy::inline_always)] // Compiled once per instruction set.
pub(super) fn run_start_body(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    params: &GmmFitParams,
    start: Start,
) -> Result<RunOutcome, GmmError> {
    let labels = match start {
        Start::Labels(labels) => labels,
        Start::KMeans(seed) => {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let kp = KMeansParams { k, max_iter: KMEANS_INIT_MAX_ITER, tol: crate::algo::kmeans::DEFAULT_TOL };
            kmeans_cols(cols, n, d, &kp, &mut rng).labels
        }
    };
    let state = state_from_labels(cols, n, d, k, &labels, params.reg_covar)?;
    run_em(cols, n, d, k, params, state)
}

/// EM iterations from `state` until the mean log-likelihood change drops below `tol`; `cols` column-major.
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of [`run_start`].
pub(super) fn run_em(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    params: &GmmFitParams,
    mut state: EmState,
) -> Result<RunOutcome, GmmError> {
    let mut prep = Prepared::new(k, d);
    let mut l = vec![0.0; d * d];
    let mut resp = vec![0.0; n * k];
    let mut nk = vec![0.0; k];
    let mut work = EWork::new(n, d);
    let mut history = Vec::with_capacity(params.max_iter.min(1024) + 1);
    prep.load(&state, k, d, &mut l)
        .map_err(|c| GmmError::CovarianceNotPositiveDefinite { component: c, iteration: 0 })?;
    let mut ll = e_step(cols, n, d, k, &prep, &mut resp, &mut work);
    if !ll.is_finite() {
        return Err(GmmError::NumericalFailure { iteration: 0 });
    }
    history.push(ll);
    let nf = n as f64;
    let mut iterations = 0;
    let mut converged = false;
    for it in 1..=params.max_iter {
        m_step(cols, n, d, k, &resp, params.reg_covar, &mut state, &mut nk, it)?;
        prep.load(&state, k, d, &mut l)
            .map_err(|c| GmmError::CovarianceNotPositiveDefinite { component: c, iteration: it })?;
        let new_ll = e_step(cols, n, d, k, &prep, &mut resp, &mut work);
        if !new_ll.is_finite() {
            return Err(GmmError::NumericalFailure { iteration: it });
        }
        history.push(new_ll);
        iterations = it;
        let change = (new_ll - ll) / nf;
        ll = new_ll;
        if change.abs() < params.tol {
            converged = true;
            break;
        }
    }
    Ok(RunOutcome { state, ll, history, iterations, converged })
}

pub(super) fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
