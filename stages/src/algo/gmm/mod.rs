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
    cholesky_lower, invert_lower, is_symmetric, log_density_from_quad, log_normaliser, quad_form_fixed, quad_form_lower,
};
use crate::algo::kmeans::{KMeansParams, kmeans_cols};

mod em;
mod kernels;

use em::{EmState, Prepared, best_of_restarts, checked_cols, column_variances, splitmix64, to_rows};
use kernels::row_log_likelihood;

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
    let cols = checked_cols(data)?;
    let mut warnings = Vec::new();
    for (j, var) in column_variances(cols, n, d).into_iter().enumerate() {
        let varies = var > 0.0;
        if !varies {
            if params.reg_covar > 0.0 {
                warnings.push(format!("dimension {j} has zero variance; its fitted variance is reg_covar"));
            } else {
                return Err(GmmError::ZeroVariance { dim: j });
            }
        }
    }

    let (best, best_restart) = best_of_restarts(cols, n, d, params, seed, &mut warnings)?;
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

#[cfg(test)]
mod tests;
