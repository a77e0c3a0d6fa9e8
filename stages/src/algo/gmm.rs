//! Fits Gaussian mixture models with full covariances by expectation–maximisation in log
//! space, and scores data under a fitted model. Pure numerics: no IO, no threads, no
//! hidden RNG — a given seed reproduces a fit bit for bit.
//!
//! Data are `N × D` matrices with one sample per row. Responsibilities are normalised
//! with log-sum-exp, densities use precomputed inverse Cholesky factors, and the EM loop
//! works on flat row-major buffers allocated once per run. Degenerate situations
//! (collapsed components, singular covariances, overflow) are reported as [`GmmError`]
//! instead of producing NaN.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::algo::gaussian::{
    cholesky_lower, exp_or_zero, invert_lower, is_symmetric, log_density_from_quad, log_normaliser, quad_form_fixed,
    quad_form_lower,
};
use crate::algo::kmeans::{KMeansParams, kmeans_rows};

/// Default ridge added to every covariance diagonal (data units²).
pub const DEFAULT_REG_COVAR: f64 = 1e-6;
/// Default convergence tolerance on the change of the mean per-sample log-likelihood
/// (nats per sample).
pub const DEFAULT_TOL: f64 = 1e-4;
/// Default maximum number of EM iterations per restart.
pub const DEFAULT_MAX_ITER: usize = 200;
/// Default number of restarts (independent initialisations).
pub const DEFAULT_RESTARTS: usize = 3;
/// A component whose effective sample count `N_k` falls below this fraction of `N`
/// is considered collapsed (dimensionless).
pub const COLLAPSE_FRACTION: f64 = 1e-10;
/// Tolerance on `|Σ_k π_k − 1|` accepted by [`GmmModel::validate`].
pub const PRIOR_SUM_TOLERANCE: f64 = 1e-9;
/// Lloyd iterations used by the k-means initialisation.
pub const KMEANS_INIT_MAX_ITER: usize = 100;

/// How the EM iterations are initialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GmmInit {
    /// Hard assignments from k-means (k-means++ seeding from the restart's seed).
    KMeans,
    /// Hard assignments from `K` equal-width bins of column `dim` (usually time, 0).
    /// Deterministic, so only one run is made whatever `restarts` says.
    TimeBins {
        /// Column that is split into bins (zero-based).
        dim: usize,
    },
}

/// Settings of [`fit_gmm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmFitParams {
    /// Number of mixture components `K` (≥ 1, ≤ number of samples).
    pub components: usize,
    /// Initialisation strategy.
    pub init: GmmInit,
    /// Ridge added to each covariance diagonal after every M-step (data units², finite,
    /// ≥ 0; default [`DEFAULT_REG_COVAR`]).
    pub reg_covar: f64,
    /// Stop when the mean per-sample log-likelihood changes by less than this (nats,
    /// finite, ≥ 0; default [`DEFAULT_TOL`]).
    pub tol: f64,
    /// Maximum EM iterations per restart (≥ 1; default [`DEFAULT_MAX_ITER`]).
    pub max_iter: usize,
    /// Number of independent k-means initialisations; the run with the highest final
    /// log-likelihood is kept (≥ 1; default [`DEFAULT_RESTARTS`]).
    pub restarts: usize,
}

impl GmmFitParams {
    /// `components` components, k-means initialisation and default settings.
    pub fn new(components: usize) -> Self {
        Self {
            components,
            init: GmmInit::KMeans,
            reg_covar: DEFAULT_REG_COVAR,
            tol: DEFAULT_TOL,
            max_iter: DEFAULT_MAX_ITER,
            restarts: DEFAULT_RESTARTS,
        }
    }
}

/// A Gaussian mixture with full covariances, stored in plain vectors for a stable JSON
/// layout: `priors[k]`, `means[k][i]`, `covariances[k][i][j]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GmmModel {
    /// Mixing weights `π_k` (positive, summing to 1).
    pub priors: Vec<f64>,
    /// Component means, each of length `D`.
    pub means: Vec<Vec<f64>>,
    /// Component covariances, each `D × D` (row-major, symmetric positive definite).
    pub covariances: Vec<Vec<Vec<f64>>>,
}

/// Diagnostics of a [`fit_gmm`] call.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Total log-likelihood of the data under the returned model (nats).
    pub log_likelihood: f64,
    /// Bayesian information criterion `−2 LL + p ln N`.
    pub bic: f64,
    /// Akaike information criterion `−2 LL + 2 p`.
    pub aic: f64,
    /// EM iterations (M-steps after initialisation) of the kept run.
    pub iterations: usize,
    /// Whether the kept run met `tol` before `max_iter`.
    pub converged: bool,
    /// Free parameters `p = K·D(D+1)/2 + K·D + K − 1`.
    pub n_params: usize,
    /// Total log-likelihood after initialisation and after every iteration of the kept
    /// run (length `iterations + 1`). Non-decreasing up to rounding when
    /// `reg_covar = 0` (the EM guarantee); the ridge perturbs each M-step, which can cost
    /// a tiny amount of likelihood, roughly `N · (reg_covar / σ²)²` nats for variances σ².
    pub ll_history: Vec<f64>,
    /// Index of the kept restart.
    pub best_restart: usize,
    /// Non-fatal issues (failed restarts, zero-variance dimensions, no convergence).
    pub warnings: Vec<String>,
}

/// Errors of GMM fitting, scoring and validation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GmmError {
    /// A fit setting is out of range.
    #[error("invalid GMM parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The data has no columns.
    #[error("data has no columns")]
    EmptyData,
    /// Fewer samples than components.
    #[error("{samples} samples are too few for {components} components")]
    TooFewSamples {
        /// Number of rows.
        samples: usize,
        /// Requested components.
        components: usize,
    },
    /// NaN or infinity in the data.
    #[error("non-finite value at row {row}, column {col}")]
    NonFiniteData {
        /// Row of the first offending entry.
        row: usize,
        /// Column of the first offending entry.
        col: usize,
    },
    /// A column is constant and `reg_covar` is zero, so no covariance can be PD.
    #[error("dimension {dim} has zero variance and reg_covar is 0")]
    ZeroVariance {
        /// The constant column.
        dim: usize,
    },
    /// A component's effective sample count fell below `COLLAPSE_FRACTION · N`.
    #[error("component {component} collapsed at iteration {iteration} (N_k = {weight:e})")]
    ComponentCollapsed {
        /// Component index.
        component: usize,
        /// EM iteration (0 = initialisation).
        iteration: usize,
        /// Effective sample count `N_k`.
        weight: f64,
    },
    /// A covariance is not positive definite even after regularisation.
    #[error("covariance of component {component} is not positive definite at iteration {iteration}")]
    CovarianceNotPositiveDefinite {
        /// Component index.
        component: usize,
        /// EM iteration (0 = initialisation).
        iteration: usize,
    },
    /// The log-likelihood overflowed (a sample has zero density under every component).
    #[error("log-likelihood is not finite at iteration {iteration}")]
    NumericalFailure {
        /// EM iteration (0 = initialisation).
        iteration: usize,
    },
    /// Data columns do not match the model dimension.
    #[error("data has {found} columns but the model has dimension {expected}")]
    DimensionMismatch {
        /// Model dimension.
        expected: usize,
        /// Data columns.
        found: usize,
    },
    /// A model fails [`GmmModel::validate`].
    #[error("invalid GMM: {0}")]
    InvalidModel(String),
}

impl GmmModel {
    /// Builds a model from nalgebra parts and validates it.
    pub fn from_parts(
        priors: Vec<f64>,
        means: &[DVector<f64>],
        covariances: &[DMatrix<f64>],
    ) -> Result<Self, GmmError> {
        let model = Self {
            priors,
            means: means.iter().map(|m| m.iter().copied().collect()).collect(),
            covariances: covariances
                .iter()
                .map(|c| (0..c.nrows()).map(|i| (0..c.ncols()).map(|j| c[(i, j)]).collect()).collect())
                .collect(),
        };
        model.validate()?;
        Ok(model)
    }

    /// Number of components `K`.
    pub fn n_components(&self) -> usize {
        self.priors.len()
    }

    /// Data dimension `D` (length of the first mean; 0 for an empty model).
    pub fn dim(&self) -> usize {
        self.means.first().map_or(0, Vec::len)
    }

    /// Mean of component `k`. Panics if `k ≥ K`.
    pub fn mean(&self, k: usize) -> DVector<f64> {
        DVector::from_column_slice(&self.means[k])
    }

    /// Covariance of component `k`. Panics if `k ≥ K` or the rows are ragged.
    pub fn covariance(&self, k: usize) -> DMatrix<f64> {
        let rows = &self.covariances[k];
        let d = rows.len();
        DMatrix::from_fn(d, d, |i, j| rows[i][j])
    }

    /// Checks shapes, finiteness, positive priors summing to 1 (± [`PRIOR_SUM_TOLERANCE`])
    /// and symmetric positive definite covariances. Errors name the offending component.
    pub fn validate(&self) -> Result<(), GmmError> {
        let k = self.priors.len();
        let bad = |msg: String| Err(GmmError::InvalidModel(msg));
        if k == 0 {
            return bad("model has no components".into());
        }
        if self.means.len() != k || self.covariances.len() != k {
            return bad(format!(
                "{} priors, {} means and {} covariances; counts must agree",
                k,
                self.means.len(),
                self.covariances.len()
            ));
        }
        let d = self.dim();
        if d == 0 {
            return bad("dimension is 0".into());
        }
        let mut l = vec![0.0; d * d];
        let mut flat: Vec<f64> = Vec::with_capacity(d * d);
        let mut sum = 0.0;
        for c in 0..k {
            let p = self.priors[c];
            if !(p.is_finite() && p > 0.0) {
                return bad(format!("component {c}: prior must be positive and finite, got {p}"));
            }
            sum += p;
            let m = &self.means[c];
            if m.len() != d {
                return bad(format!("component {c}: mean has length {}, expected {d}", m.len()));
            }
            if !m.iter().all(|v| v.is_finite()) {
                return bad(format!("component {c}: mean is not finite"));
            }
            let cov = &self.covariances[c];
            if cov.len() != d || cov.iter().any(|r| r.len() != d) {
                return bad(format!("component {c}: covariance is not {d}×{d}"));
            }
            flat.clear();
            flat.extend(cov.iter().flatten());
            if !flat.iter().all(|v| v.is_finite()) {
                return bad(format!("component {c}: covariance is not finite"));
            }
            if !is_symmetric(&flat, d) {
                return bad(format!("component {c}: covariance is not symmetric"));
            }
            if !cholesky_lower(&flat, d, &mut l) {
                return bad(format!("component {c}: covariance is not positive definite"));
            }
        }
        let normalised = (sum - 1.0).abs() <= PRIOR_SUM_TOLERANCE;
        if !normalised {
            return bad(format!("priors sum to {sum}, expected 1 ± {PRIOR_SUM_TOLERANCE}"));
        }
        Ok(())
    }
}

/// Number of free parameters of a `K`-component, `D`-dimensional full-covariance GMM:
/// `K·D(D+1)/2 + K·D + K − 1`.
pub fn n_free_parameters(components: usize, dim: usize) -> usize {
    components * dim * (dim + 1) / 2 + components * dim + components - 1
}

/// Seed of restart `restart` derived from the base `seed` (`SplitMix64` finaliser of
/// `seed ⊕ restart·φ`). Restart `r` seeds `Xoshiro256PlusPlus::seed_from_u64` with this.
pub fn restart_seed(seed: u64, restart: usize) -> u64 {
    splitmix64(seed ^ (restart as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Fits a GMM to the rows of `data` (`N × D`) by EM, keeping the best of
/// `params.restarts` runs.
///
/// `seed` is the base seed of the k-means++ initialisations (restart `r` uses
/// [`restart_seed`]`(seed, r)`; unused by [`GmmInit::TimeBins`]). The same inputs and
/// seed give a bit-identical model and report.
pub fn fit_gmm(data: &DMatrix<f64>, params: &GmmFitParams, seed: u64) -> Result<(GmmModel, FitReport), GmmError> {
    validate_params(params)?;
    let (n, d) = data.shape();
    if d == 0 {
        return Err(GmmError::EmptyData);
    }
    let k = params.components;
    if n < k {
        return Err(GmmError::TooFewSamples { samples: n, components: k });
    }
    if let GmmInit::TimeBins { dim } = params.init
        && dim >= d
    {
        return Err(GmmError::InvalidParameter {
            name: "init.dim",
            reason: format!("column {dim} does not exist in {d}-column data"),
        });
    }
    let rows = to_rows(data)?;
    let mut warnings = Vec::new();
    for (j, var) in column_variances(&rows, n, d).into_iter().enumerate() {
        let varies = var > 0.0;
        if !varies {
            if params.reg_covar > 0.0 {
                warnings.push(format!("dimension {j} has zero variance; its fitted variance is reg_covar"));
            } else {
                return Err(GmmError::ZeroVariance { dim: j });
            }
        }
    }

    let (best, best_restart) = best_of_restarts(&rows, n, d, params, seed, &mut warnings)?;
    if !best.converged {
        warnings.push(format!("EM did not converge within {} iterations (tol {})", params.max_iter, params.tol));
    }
    let p = n_free_parameters(k, d);
    let ll = best.ll;
    let report = FitReport {
        log_likelihood: ll,
        bic: -2.0 * ll + p as f64 * (n as f64).ln(),
        aic: -2.0 * ll + 2.0 * p as f64,
        iterations: best.iterations,
        converged: best.converged,
        n_params: p,
        ll_history: best.history,
        best_restart,
        warnings,
    };
    let s = best.state;
    let model = GmmModel {
        priors: s.weights,
        means: s.means.chunks(d).map(<[f64]>::to_vec).collect(),
        covariances: s.covs.chunks(d * d).map(|c| c.chunks(d).map(<[f64]>::to_vec).collect()).collect(),
    };
    Ok((model, report))
}

/// Per-sample log-likelihoods `ln p(x_n)` of the rows of `data` under `model`.
/// A sample with zero density (overflowed distance) scores `-inf`; never NaN.
pub fn score_samples(model: &GmmModel, data: &DMatrix<f64>) -> Result<Vec<f64>, GmmError> {
    model.validate()?;
    let d = model.dim();
    if data.ncols() != d {
        return Err(GmmError::DimensionMismatch { expected: d, found: data.ncols() });
    }
    let rows = to_rows(data)?;
    let k = model.n_components();
    let state = EmState {
        weights: model.priors.clone(),
        means: model.means.iter().flatten().copied().collect(),
        covs: model.covariances.iter().flatten().flatten().copied().collect(),
    };
    let mut prep = Prepared::new(k, d);
    let mut l = vec![0.0; d * d];
    // `validate` has established positive definiteness of every covariance.
    prep.load(&state, k, d, &mut l)
        .map_err(|c| GmmError::InvalidModel(format!("component {c}: covariance is not positive definite")))?;
    let mut lp = vec![0.0; k];
    let mut diff = vec![0.0; d];
    Ok((0..data.nrows())
        .map(|i| row_log_likelihood(&rows[i * d..(i + 1) * d], &prep, k, d, &mut lp, &mut diff))
        .collect())
}

/// Total log-likelihood `Σ_n ln p(x_n)` of the rows of `data` under `model` (nats).
pub fn log_likelihood(model: &GmmModel, data: &DMatrix<f64>) -> Result<f64, GmmError> {
    Ok(score_samples(model, data)?.iter().sum())
}

// ---------------------------------------------------------------------------------------
// EM implementation on flat row-major buffers.
// ---------------------------------------------------------------------------------------

/// Mixture parameters: `weights[k]`, `means[k·d + i]`, `covs[k·d·d + i·d + j]`.
#[derive(Debug, Clone)]
struct EmState {
    weights: Vec<f64>,
    means: Vec<f64>,
    covs: Vec<f64>,
}

/// Per-component quantities for fast density evaluation.
struct Prepared {
    /// `ln π_k − (d/2) ln 2π − ½ ln |Σ_k|`.
    log_coef: Vec<f64>,
    means: Vec<f64>,
    /// Row-major lower-triangular `L_k⁻¹`, `d × d` per component.
    linv: Vec<f64>,
}

impl Prepared {
    fn new(k: usize, d: usize) -> Self {
        Self { log_coef: vec![0.0; k], means: vec![0.0; k * d], linv: vec![0.0; k * d * d] }
    }

    /// Factorises every covariance; `Err(component)` if one is not PD.
    fn load(&mut self, s: &EmState, k: usize, d: usize, l: &mut [f64]) -> Result<(), usize> {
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

struct RunOutcome {
    state: EmState,
    ll: f64,
    history: Vec<f64>,
    iterations: usize,
    converged: bool,
}

/// Runs EM from every initialisation and keeps the highest final log-likelihood
/// (lowest restart index on ties). Failed restarts become warnings; if all fail, the
/// first error is returned.
fn best_of_restarts(
    rows: &[f64],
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
        let labels = match params.init {
            GmmInit::KMeans => {
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(restart_seed(seed, r));
                let kp = KMeansParams { k, max_iter: KMEANS_INIT_MAX_ITER, tol: crate::algo::kmeans::DEFAULT_TOL };
                kmeans_rows(rows, n, d, &kp, &mut rng).labels
            }
            GmmInit::TimeBins { dim } => time_bin_labels(rows, n, d, k, dim),
        };
        let outcome = state_from_labels(rows, n, d, k, &labels, params.reg_covar)
            .and_then(|state| run_em(rows, n, d, k, params, state));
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

fn validate_params(p: &GmmFitParams) -> Result<(), GmmError> {
    p.check().map_err(|(name, reason)| GmmError::InvalidParameter { name, reason })
}

impl GmmFitParams {
    /// The one set of rules for EM settings (the `gmm` stage checks its params with it): the offending field and
    /// why.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        check_fit_params(self)
    }
}

fn check_fit_params(p: &GmmFitParams) -> Result<(), (&'static str, String)> {
    let invalid = |name, reason: String| Err((name, reason));
    if p.components == 0 {
        return invalid("components", "must be at least 1".into());
    }
    if !(p.reg_covar.is_finite() && p.reg_covar >= 0.0) {
        return invalid("reg_covar", format!("must be finite and ≥ 0, got {}", p.reg_covar));
    }
    if !(p.tol.is_finite() && p.tol >= 0.0) {
        return invalid("tol", format!("must be finite and ≥ 0, got {}", p.tol));
    }
    if p.max_iter == 0 {
        return invalid("max_iter", "must be at least 1".into());
    }
    if p.restarts == 0 {
        return invalid("restarts", "must be at least 1".into());
    }
    Ok(())
}

/// Copies `data` into row-major storage, rejecting non-finite entries.
fn to_rows(data: &DMatrix<f64>) -> Result<Vec<f64>, GmmError> {
    let (n, d) = data.shape();
    let mut rows = vec![0.0; n * d];
    for r in 0..n {
        for c in 0..d {
            let v = data[(r, c)];
            if !v.is_finite() {
                return Err(GmmError::NonFiniteData { row: r, col: c });
            }
            rows[r * d + c] = v;
        }
    }
    Ok(rows)
}

/// Two-pass population variance of every column.
fn column_variances(rows: &[f64], n: usize, d: usize) -> Vec<f64> {
    let nf = n as f64;
    (0..d)
        .map(|c| {
            let mean = (0..n).map(|i| rows[i * d + c]).sum::<f64>() / nf;
            (0..n)
                .map(|i| {
                    let e = rows[i * d + c] - mean;
                    e * e
                })
                .sum::<f64>()
                / nf
        })
        .collect()
}

/// Labels from `k` equal-width bins of column `dim` (last bin closed on the right).
fn time_bin_labels(rows: &[f64], n: usize, d: usize, k: usize, dim: usize) -> Vec<usize> {
    let col = (0..n).map(|i| rows[i * d + dim]);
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

/// Initial parameters from hard assignments (one M-step on one-hot responsibilities).
fn state_from_labels(
    rows: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &[usize],
    reg: f64,
) -> Result<EmState, GmmError> {
    let mut resp = vec![0.0; n * k];
    for (i, &l) in labels.iter().enumerate() {
        resp[i * k + l] = 1.0;
    }
    let mut state = EmState { weights: vec![0.0; k], means: vec![0.0; k * d], covs: vec![0.0; k * d * d] };
    let mut nk = vec![0.0; k];
    let mut diff = vec![0.0; d];
    m_step(rows, n, d, k, &resp, reg, &mut state, &mut nk, &mut diff, 0)?;
    Ok(state)
}

/// EM iterations from `state` until the mean log-likelihood change drops below `tol`.
fn run_em(
    rows: &[f64],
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
    let mut diff = vec![0.0; d];
    let mut history = Vec::with_capacity(params.max_iter.min(1024) + 1);
    prep.load(&state, k, d, &mut l)
        .map_err(|c| GmmError::CovarianceNotPositiveDefinite { component: c, iteration: 0 })?;
    let mut ll = e_step(rows, n, d, k, &prep, &mut resp, &mut diff);
    if !ll.is_finite() {
        return Err(GmmError::NumericalFailure { iteration: 0 });
    }
    history.push(ll);
    let nf = n as f64;
    let mut iterations = 0;
    let mut converged = false;
    for it in 1..=params.max_iter {
        m_step(rows, n, d, k, &resp, params.reg_covar, &mut state, &mut nk, &mut diff, it)?;
        prep.load(&state, k, d, &mut l)
            .map_err(|c| GmmError::CovarianceNotPositiveDefinite { component: c, iteration: it })?;
        let new_ll = e_step(rows, n, d, k, &prep, &mut resp, &mut diff);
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

/// Log terms `ln π_k + ln N(x | μ_k, Σ_k)` written into `lp`; returns their maximum
/// (`-inf` when every component gives zero density).
#[inline]
fn log_terms(x: &[f64], prep: &Prepared, k: usize, d: usize, lp: &mut [f64], diff: &mut [f64]) -> f64 {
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
fn row_log_likelihood(x: &[f64], prep: &Prepared, k: usize, d: usize, lp: &mut [f64], diff: &mut [f64]) -> f64 {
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
fn e_step(rows: &[f64], n: usize, d: usize, k: usize, prep: &Prepared, resp: &mut [f64], diff: &mut [f64]) -> f64 {
    match d {
        1 => e_step_fixed::<1>(rows, k, prep, resp),
        2 => e_step_fixed::<2>(rows, k, prep, resp),
        3 => e_step_fixed::<3>(rows, k, prep, resp),
        4 => e_step_fixed::<4>(rows, k, prep, resp),
        _ => e_step_dyn(rows, n, d, k, prep, resp, diff),
    }
}

fn e_step_dyn(rows: &[f64], n: usize, d: usize, k: usize, prep: &Prepared, resp: &mut [f64], diff: &mut [f64]) -> f64 {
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

fn e_step_fixed<const D: usize>(rows: &[f64], k: usize, prep: &Prepared, resp: &mut [f64]) -> f64 {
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
struct LogLikelihoodSum {
    max_sum: f64,
    log_sum: f64,
    product: Option<f64>,
}

impl LogLikelihoodSum {
    #[inline]
    fn add(&mut self, max: f64, s: f64) {
        self.max_sum += max;
        let p = self.product.map_or(s, |p| p * s);
        if p > 1e280 {
            self.log_sum += p.ln();
            self.product = None;
        } else {
            self.product = Some(p);
        }
    }

    fn total(&self) -> f64 {
        self.max_sum + self.log_sum + self.product.map_or(0.0, f64::ln)
    }
}

/// Replaces log terms by `exp(v − max) / s` and returns `s = Σ exp(v − max)`, which is
/// at least 1 because the maximal term contributes exp(0).
#[inline]
fn normalise_row(r: &mut [f64], max: f64) -> f64 {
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
fn m_step(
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
fn scatter_dyn(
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
fn scatter_fixed<const D: usize>(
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

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::gaussian;
    use rand::RngExt;

    /// Standard normal draw by Box–Muller.
    fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Samples from a 2-D mixture given weights, means and Cholesky factors [l11, l21, l22].
    fn sample_mixture(
        n: usize,
        weights: &[f64],
        means: &[[f64; 2]],
        chol: &[[f64; 3]],
        seed: u64,
    ) -> (DMatrix<f64>, Vec<usize>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut data = DMatrix::zeros(n, 2);
        let mut labels = Vec::with_capacity(n);
        for i in 0..n {
            let u: f64 = rng.random();
            let mut c = 0;
            let mut acc = weights[0];
            while u >= acc && c + 1 < weights.len() {
                c += 1;
                acc += weights[c];
            }
            let (z1, z2) = (normal(&mut rng), normal(&mut rng));
            let l = chol[c];
            data[(i, 0)] = means[c][0] + l[0] * z1;
            data[(i, 1)] = means[c][1] + l[1] * z1 + l[2] * z2;
            labels.push(c);
        }
        (data, labels)
    }

    /// Demonstration-like (t, x, y) data: `demos` noisy copies of a smooth path.
    fn trajectories(demos: usize, per_demo: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let n = demos * per_demo;
        let mut data = DMatrix::zeros(n, 3);
        for dmo in 0..demos {
            let offset = 0.05 * normal(&mut rng);
            for j in 0..per_demo {
                let t = j as f64 / (per_demo - 1) as f64;
                let r = dmo * per_demo + j;
                data[(r, 0)] = t;
                data[(r, 1)] = (std::f64::consts::TAU * t).sin() + offset + 0.02 * normal(&mut rng);
                data[(r, 2)] = (std::f64::consts::PI * t).cos() + 0.02 * normal(&mut rng);
            }
        }
        data
    }

    fn model_bits(m: &GmmModel) -> Vec<u64> {
        m.priors
            .iter()
            .chain(m.means.iter().flatten())
            .chain(m.covariances.iter().flatten().flatten())
            .map(|v| v.to_bits())
            .collect()
    }

    fn ring(n: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        DMatrix::from_fn(n, 2, |r, c| {
            let a = std::f64::consts::TAU * r as f64 / n as f64;
            let v = if c == 0 { a.cos() } else { a.sin() };
            v + 0.05 * normal(&mut rng)
        })
    }

    #[test]
    fn recovers_well_separated_mixture() {
        let weights = [0.3, 0.7];
        let means = [[0.0, 0.0], [8.0, 4.0]];
        // Σ1 = [[1, .3], [.3, .5]], Σ2 = [[.6, −.2], [−.2, 1.2]] via Cholesky factors.
        let chol = |a: f64, b: f64, c: f64| {
            let l11 = a.sqrt();
            let l21 = b / l11;
            [l11, l21, (c - l21 * l21).sqrt()]
        };
        let chols = [chol(1.0, 0.3, 0.5), chol(0.6, -0.2, 1.2)];
        let (data, _) = sample_mixture(4000, &weights, &means, &chols, 42);
        let (model, report) = fit_gmm(&data, &GmmFitParams::new(2), 7).unwrap();
        assert!(report.converged);
        let (a, b) = if model.means[0][0] < model.means[1][0] { (0, 1) } else { (1, 0) };
        let truth_cov = [[1.0, 0.3, 0.5], [0.6, -0.2, 1.2]];
        for (fit, truth) in [(a, 0usize), (b, 1)] {
            assert!((model.priors[fit] - weights[truth]).abs() < 0.03);
            for (j, (m, t)) in model.means[fit].iter().zip(&means[truth]).enumerate() {
                assert!((m - t).abs() < 0.1, "mean {fit} {j}");
            }
            let c = &model.covariances[fit];
            let t = truth_cov[truth];
            assert!((c[0][0] - t[0]).abs() < 0.15);
            assert!((c[0][1] - t[1]).abs() < 0.15);
            assert!((c[1][1] - t[2]).abs() < 0.15);
        }
        model.validate().unwrap();
    }

    #[test]
    fn em_never_lowers_log_likelihood() {
        let chols = [[0.5, 0.0, 0.5], [1.0, 0.5, 0.3], [0.3, -0.1, 0.8]];
        let mixtures = [
            sample_mixture(600, &[0.2, 0.5, 0.3], &[[0.0, 0.0], [2.0, 1.0], [1.0, 3.0]], &chols, 1),
            sample_mixture(300, &[0.5, 0.3, 0.2], &[[0.0, 0.0], [0.5, 0.5], [1.0, 0.0]], &chols, 2),
        ];
        let mut sets: Vec<DMatrix<f64>> = mixtures.into_iter().map(|(d, _)| d).collect();
        sets.push(trajectories(5, 120, 3));
        sets.push(ring(200, 4));
        for (si, data) in sets.iter().enumerate() {
            for (init, k) in [(GmmInit::KMeans, 3), (GmmInit::KMeans, 5), (GmmInit::TimeBins { dim: 0 }, 4)] {
                let mut p = GmmFitParams::new(k);
                p.init = init;
                // Exact EM: the ridge makes each M-step a slightly perturbed maximiser.
                p.reg_covar = 0.0;
                p.tol = 0.0;
                p.max_iter = 60;
                p.restarts = 1;
                let (_, report) = fit_gmm(data, &p, 11).unwrap();
                let h = &report.ll_history;
                assert_eq!(h.len(), report.iterations + 1);
                for w in h.windows(2) {
                    assert!(w[1] >= w[0] - 1e-9 * w[0].abs(), "set {si} {init:?} k={k}: {} < {}", w[1], w[0]);
                }
            }
        }
    }

    #[test]
    fn bit_identical_for_same_seed_and_different_across_seeds() {
        let data = ring(300, 9);
        let mut p = GmmFitParams::new(4);
        p.restarts = 1;
        let (m1, r1) = fit_gmm(&data, &p, 5).unwrap();
        let (m2, r2) = fit_gmm(&data, &p, 5).unwrap();
        assert_eq!(model_bits(&m1), model_bits(&m2));
        assert_eq!(r1.log_likelihood.to_bits(), r2.log_likelihood.to_bits());
        assert_eq!(r1.ll_history.len(), r2.ll_history.len());
        let base = model_bits(&m1);
        assert!((6..16).any(|s| model_bits(&fit_gmm(&data, &p, s).unwrap().0) != base));
        // Restarts are deterministic too.
        p.restarts = 3;
        let (a, _) = fit_gmm(&data, &p, 77).unwrap();
        let (b, _) = fit_gmm(&data, &p, 77).unwrap();
        assert_eq!(model_bits(&a), model_bits(&b));
    }

    #[test]
    fn time_bins_init_on_trajectories() {
        let data = trajectories(7, 200, 21);
        let mut p = GmmFitParams::new(5);
        p.init = GmmInit::TimeBins { dim: 0 };
        let (model, report) = fit_gmm(&data, &p, 0).unwrap();
        model.validate().unwrap();
        assert!(report.converged);
        assert_eq!(report.ll_history.len(), report.iterations + 1);
        let mut t: Vec<f64> = model.means.iter().map(|m| m[0]).collect();
        t.sort_by(f64::total_cmp);
        assert!(t[0] < 0.25 && t[4] > 0.75);
    }

    #[test]
    fn report_criteria_and_scores_agree() {
        let data = trajectories(4, 100, 8);
        let (model, report) = fit_gmm(&data, &GmmFitParams::new(3), 1).unwrap();
        let p = 3 * 6 + 3 * 3 + 2;
        assert_eq!(report.n_params, p);
        assert_eq!(n_free_parameters(3, 3), 29);
        let n = data.nrows() as f64;
        let ll = report.log_likelihood;
        assert!((report.bic - (-2.0 * ll + p as f64 * n.ln())).abs() < 1e-9);
        assert!((report.aic - (-2.0 * ll + 2.0 * p as f64)).abs() < 1e-9);
        let total = log_likelihood(&model, &data).unwrap();
        assert!((total - ll).abs() <= 1e-9 * ll.abs().max(1.0), "{total} vs {ll}");
        let per = score_samples(&model, &data).unwrap();
        assert_eq!(per.len(), data.nrows());
        assert!((per.iter().sum::<f64>() - total).abs() < 1e-12 * total.abs().max(1.0));
    }

    #[test]
    fn single_component_scores_match_gaussian_density() {
        let mean = DVector::from_vec(vec![1.0, -1.0]);
        let cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.4, 0.4, 0.7]);
        let model = GmmModel::from_parts(vec![1.0], std::slice::from_ref(&mean), std::slice::from_ref(&cov)).unwrap();
        let data = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 1.0, -1.0, 3.0, 2.5]);
        let s = score_samples(&model, &data).unwrap();
        for (i, v) in s.iter().enumerate() {
            let x = DVector::from_vec(vec![data[(i, 0)], data[(i, 1)]]);
            let e = gaussian::log_density(&x, &mean, &cov).unwrap();
            assert!((v - e).abs() < 1e-12);
        }
    }

    #[test]
    fn model_json_layout_round_trips_through_validate() {
        let model = GmmModel::from_parts(
            vec![0.25, 0.75],
            &[DVector::from_vec(vec![0.0, 1.0]), DVector::from_vec(vec![2.0, 3.0])],
            &[DMatrix::identity(2, 2), DMatrix::from_row_slice(2, 2, &[2.0, 0.1, 0.1, 1.0])],
        )
        .unwrap();
        assert_eq!(model.n_components(), 2);
        assert_eq!(model.dim(), 2);
        assert_eq!(model.mean(1)[1].to_bits(), 3.0_f64.to_bits());
        assert_eq!(model.covariance(1)[(1, 0)].to_bits(), 0.1_f64.to_bits());
        let json = serde_json::to_string(&model).unwrap();
        assert_eq!(
            json,
            r#"{"priors":[0.25,0.75],"means":[[0.0,1.0],[2.0,3.0]],"covariances":[[[1.0,0.0],[0.0,1.0]],[[2.0,0.1],[0.1,1.0]]]}"#
        );
        let back: GmmModel = serde_json::from_str(&json).unwrap();
        back.validate().unwrap();
        assert_eq!(back, model);
        // A fitted model survives the round trip bit for bit.
        let (fitted, report) = fit_gmm(&trajectories(3, 60, 5), &GmmFitParams::new(3), 2).unwrap();
        let back: GmmModel = serde_json::from_str(&serde_json::to_string(&fitted).unwrap()).unwrap();
        assert_eq!(model_bits(&back), model_bits(&fitted));
        let r: FitReport = serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
        assert_eq!(r, report);
        assert!(
            serde_json::from_str::<GmmModel>(r#"{"priors":[1],"means":[[0]],"covariances":[[[1]]],"x":1}"#).is_err()
        );
    }

    #[test]
    fn zero_variance_with_regularisation_is_a_warning() {
        let mut data = trajectories(3, 50, 2);
        data.column_mut(2).fill(1.0);
        let (model, report) = fit_gmm(&data, &GmmFitParams::new(2), 3).unwrap();
        model.validate().unwrap();
        assert!(report.warnings.iter().any(|w| w.contains("dimension 2")));
    }

    #[test]
    fn error_invalid_parameter() {
        let data = trajectories(2, 50, 1);
        let base = GmmFitParams::new(2);
        let cases = [
            GmmFitParams { components: 0, ..base.clone() },
            GmmFitParams { reg_covar: -1.0, ..base.clone() },
            GmmFitParams { reg_covar: f64::NAN, ..base.clone() },
            GmmFitParams { tol: f64::INFINITY, ..base.clone() },
            GmmFitParams { max_iter: 0, ..base.clone() },
            GmmFitParams { restarts: 0, ..base.clone() },
            GmmFitParams { init: GmmInit::TimeBins { dim: 3 }, ..base.clone() },
        ];
        for p in cases {
            let e = fit_gmm(&data, &p, 0).unwrap_err();
            assert!(matches!(e, GmmError::InvalidParameter { .. }), "{p:?}: {e}");
        }
    }

    #[test]
    fn error_empty_data() {
        let e = fit_gmm(&DMatrix::zeros(10, 0), &GmmFitParams::new(1), 0).unwrap_err();
        assert_eq!(e, GmmError::EmptyData);
    }

    #[test]
    fn error_too_few_samples() {
        let e = fit_gmm(&DMatrix::zeros(2, 2), &GmmFitParams::new(3), 0).unwrap_err();
        assert_eq!(e, GmmError::TooFewSamples { samples: 2, components: 3 });
    }

    #[test]
    fn error_non_finite_data() {
        let mut data = trajectories(2, 20, 1);
        data[(7, 1)] = f64::NAN;
        let e = fit_gmm(&data, &GmmFitParams::new(2), 0).unwrap_err();
        assert_eq!(e, GmmError::NonFiniteData { row: 7, col: 1 });
    }

    #[test]
    fn error_zero_variance() {
        let mut data = trajectories(2, 20, 1);
        data.column_mut(1).fill(0.5);
        let mut p = GmmFitParams::new(2);
        p.reg_covar = 0.0;
        assert_eq!(fit_gmm(&data, &p, 0).unwrap_err(), GmmError::ZeroVariance { dim: 1 });
    }

    #[test]
    fn error_component_collapsed() {
        // Bins of width 10/3: the middle bin receives no sample.
        let data = DMatrix::from_row_slice(4, 1, &[0.0, 0.1, 0.2, 10.0]);
        let mut p = GmmFitParams::new(3);
        p.init = GmmInit::TimeBins { dim: 0 };
        let e = fit_gmm(&data, &p, 0).unwrap_err();
        assert!(matches!(e, GmmError::ComponentCollapsed { component: 1, iteration: 0, .. }), "{e}");
    }

    #[test]
    fn error_covariance_not_positive_definite() {
        // Collinear samples and no ridge: the covariance is exactly singular.
        let data = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0]);
        let mut p = GmmFitParams::new(1);
        p.reg_covar = 0.0;
        let e = fit_gmm(&data, &p, 0).unwrap_err();
        assert_eq!(e, GmmError::CovarianceNotPositiveDefinite { component: 0, iteration: 0 });
    }

    #[test]
    fn error_numerical_failure() {
        // A variance of 1e-300 and a sample 1e200 away: the squared distance overflows.
        let rows = [0.0, 1e200];
        let state = EmState { weights: vec![1.0], means: vec![0.0], covs: vec![1e-300] };
        let Err(e) = run_em(&rows, 2, 1, 1, &GmmFitParams::new(1), state) else {
            panic!("expected a numerical failure");
        };
        assert_eq!(e, GmmError::NumericalFailure { iteration: 0 });
    }

    #[test]
    fn error_dimension_mismatch() {
        let model = GmmModel::from_parts(vec![1.0], &[DVector::zeros(2)], &[DMatrix::identity(2, 2)]).unwrap();
        let e = log_likelihood(&model, &DMatrix::zeros(3, 3)).unwrap_err();
        assert_eq!(e, GmmError::DimensionMismatch { expected: 2, found: 3 });
    }

    #[test]
    fn error_invalid_model_names_component() {
        let good = GmmModel {
            priors: vec![0.5, 0.5],
            means: vec![vec![0.0, 0.0], vec![1.0, 1.0]],
            covariances: vec![vec![vec![1.0, 0.0], vec![0.0, 1.0]], vec![vec![1.0, 0.2], vec![0.2, 1.0]]],
        };
        good.validate().unwrap();
        let mut not_pd = good.clone();
        not_pd.covariances[1] = vec![vec![1.0, 2.0], vec![2.0, 1.0]];
        let mut asym = good.clone();
        asym.covariances[1][0][1] = 0.5;
        let mut sum = good.clone();
        sum.priors = vec![0.5, 0.6];
        let mut neg = good.clone();
        neg.priors = vec![1.5, -0.5];
        let mut shape = good.clone();
        shape.means[1] = vec![1.0];
        let mut nan = good.clone();
        nan.means[0][1] = f64::NAN;
        for (m, needle) in [
            (not_pd, "component 1: covariance is not positive definite"),
            (asym, "component 1: covariance is not symmetric"),
            (sum, "priors sum to"),
            (neg, "component 1: prior"),
            (shape, "component 1: mean has length 1"),
            (nan, "component 0: mean is not finite"),
        ] {
            match m.validate() {
                Err(GmmError::InvalidModel(msg)) => assert!(msg.contains(needle), "{msg}"),
                other => panic!("expected InvalidModel({needle}), got {other:?}"),
            }
        }
        // Scoring refuses an invalid model instead of producing NaN.
        let mut bad = good;
        bad.priors[0] = f64::NAN;
        assert!(matches!(score_samples(&bad, &DMatrix::zeros(1, 2)), Err(GmmError::InvalidModel(_))));
    }

    #[test]
    fn fixed_dimension_kernels_match_general_path_bitwise() {
        let data = trajectories(3, 80, 13);
        let (n, d, k) = (data.nrows(), 3, 4);
        let rows = to_rows(&data).unwrap();
        let labels = time_bin_labels(&rows, n, d, k, 0);
        let state = state_from_labels(&rows, n, d, k, &labels, 1e-6).unwrap();
        let mut prep = Prepared::new(k, d);
        let mut l = vec![0.0; d * d];
        prep.load(&state, k, d, &mut l).unwrap();
        let mut diff = vec![0.0; d];
        let (mut r1, mut r2) = (vec![0.0; n * k], vec![0.0; n * k]);
        let ll1 = e_step_fixed::<3>(&rows, k, &prep, &mut r1);
        let ll2 = e_step_dyn(&rows, n, d, k, &prep, &mut r2, &mut diff);
        assert_eq!(ll1.to_bits(), ll2.to_bits());
        assert!(r1.iter().zip(&r2).all(|(a, b)| a.to_bits() == b.to_bits()));
        let nk: Vec<f64> = (0..k).map(|c| r1.iter().skip(c).step_by(k).sum()).collect();
        let (mut m1, mut c1) = (vec![0.0; k * d], vec![0.0; k * d * d]);
        let (mut m2, mut c2) = (vec![0.0; k * d], vec![0.0; k * d * d]);
        scatter_fixed::<3>(&rows, k, &r1, &nk, &mut m1, &mut c1);
        scatter_dyn(&rows, n, d, k, &r1, &nk, &mut m2, &mut c2, &mut diff);
        assert!(m1.iter().zip(&m2).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(c1.iter().zip(&c2).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn general_dimension_path_fits_and_is_monotone() {
        // D = 5 runs the run-time-dimension kernels.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
        let data = DMatrix::from_fn(400, 5, |r, c| {
            let centre = if r % 2 == 0 { 0.0 } else { 4.0 };
            centre + (c as f64) * 0.1 + normal(&mut rng)
        });
        let mut p = GmmFitParams::new(2);
        p.reg_covar = 0.0;
        p.tol = 0.0;
        p.max_iter = 40;
        let (model, report) = fit_gmm(&data, &p, 4).unwrap();
        model.validate().unwrap();
        for w in report.ll_history.windows(2) {
            assert!(w[1] >= w[0] - 1e-9 * w[0].abs());
        }
        let mut m0: Vec<f64> = model.means.iter().map(|m| m[0]).collect();
        m0.sort_by(f64::total_cmp);
        assert!(m0[0].abs() < 0.3 && (m0[1] - 4.0).abs() < 0.3, "{m0:?}");
    }
}
