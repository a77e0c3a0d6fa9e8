//! Gaussian Mixture Regression: the conditional mean and covariance of chosen output
//! dimensions of a GMM given values of its input dimensions. Pure numerics: no IO, no
//! global state, no randomness.
//!
//! Following Calinon, Guenter & Billard (2007), "On learning, representing and
//! generalizing a task in a humanoid robot" (IEEE Trans. SMC-B 37(2)), each component
//! `k` is conditioned on the input, `μ̂_k = μ_O,k + Σ_OI,k Σ_II,k⁻¹ (x − μ_I,k)` and
//! `Σ̂_k = Σ_OO,k − Σ_OI,k Σ_II,k⁻¹ Σ_IO,k`, and the component predictions are blended
//! with `β_k ∝ π_k N(x | μ_I,k, Σ_II,k)`, computed in log space. The per-component
//! regression matrices and Cholesky factors are built once in a [`GmrRegressor`], so
//! each further query costs only small dense products and no allocation.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::algo::gaussian::{
    conditioning_parts, dot, exp_or_zero, log_density_from_quad, quad_form_fixed, quad_form_lower, validate_indices,
};
use crate::algo::gmm::{GmmError, GmmModel};

/// How the component predictions' covariances are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CovarianceConvention {
    /// Law of total covariance of the conditional mixture:
    /// `Σ_k β_k (Σ̂_k + μ̂_k μ̂_kᵀ) − μ̂ μ̂ᵀ` — within-component spread plus the spread of
    /// the component means.
    TotalCovariance,
    /// `Σ_k β_k² Σ̂_k`, the convention of Calinon, Guenter & Billard (2007): the
    /// covariance of the β-weighted sum of independent component estimates.
    Calinon2007,
}

/// Errors of Gaussian Mixture Regression.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GmrError {
    /// The model is invalid (see [`GmmModel::validate`]).
    #[error(transparent)]
    Model(#[from] GmmError),
    /// Input/output dimension sets are empty, out of range, repeated or overlapping.
    #[error("invalid regression dimensions: {0}")]
    InvalidDims(String),
    /// A query has the wrong number of input values.
    #[error("query has {found} input values, expected {expected}")]
    InputLength {
        /// Number of input dimensions.
        expected: usize,
        /// Values supplied.
        found: usize,
    },
    /// An output buffer has the wrong length.
    #[error("output buffer has length {found}, expected {expected}")]
    OutputLength {
        /// Required length.
        expected: usize,
        /// Supplied length.
        found: usize,
    },
    /// A query contains NaN or an infinity.
    #[error("query {query} contains a non-finite value")]
    NonFiniteInput {
        /// Index of the query (0 for single queries).
        query: usize,
    },
    /// The query is so far from every component that all input densities underflow.
    #[error("query {query} has zero density under every component")]
    ZeroDensity {
        /// Index of the query (0 for single queries).
        query: usize,
    },
}

/// Conditional mean and covariance of `output_dims` given `x_in` at `input_dims`.
///
/// `x_in[j]` is the value of model dimension `input_dims[j]`; the result follows the
/// order of `output_dims`. Builds a [`GmrRegressor`] for one query; use
/// [`gmr_batch`] or a regressor directly for many.
pub fn gmr(
    model: &GmmModel,
    input_dims: &[usize],
    output_dims: &[usize],
    x_in: &DVector<f64>,
    convention: CovarianceConvention,
) -> Result<(DVector<f64>, DMatrix<f64>), GmrError> {
    GmrRegressor::new(model, input_dims, output_dims)?.predict(x_in, convention)
}

/// GMR at every row of `queries` (`n × |input_dims|`), sharing the per-component
/// precomputation across queries.
pub fn gmr_batch(
    model: &GmmModel,
    input_dims: &[usize],
    output_dims: &[usize],
    queries: &DMatrix<f64>,
    convention: CovarianceConvention,
) -> Result<GmrBatch, GmrError> {
    GmrRegressor::new(model, input_dims, output_dims)?.predict_batch(queries, convention)
}

/// Results of a batch regression, stored flat: query `i` has mean
/// `means[i·m .. (i+1)·m]` and row-major covariance `covariances[i·m² .. (i+1)·m²]`,
/// with `m` the output dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct GmrBatch {
    output_dim: usize,
    means: Vec<f64>,
    covariances: Vec<f64>,
}

impl GmrBatch {
    /// Number of queries.
    pub fn len(&self) -> usize {
        self.means.len().checked_div(self.output_dim).unwrap_or(0)
    }

    /// `true` when there are no queries.
    pub fn is_empty(&self) -> bool {
        self.means.is_empty()
    }

    /// Number of output dimensions `m`.
    pub fn output_dim(&self) -> usize {
        self.output_dim
    }

    /// Conditional mean of query `i`. Panics if `i ≥ len()`.
    pub fn mean(&self, i: usize) -> DVector<f64> {
        DVector::from_column_slice(self.mean_slice(i))
    }

    /// Conditional covariance of query `i`. Panics if `i ≥ len()`.
    pub fn covariance(&self, i: usize) -> DMatrix<f64> {
        let m = self.output_dim;
        DMatrix::from_row_slice(m, m, &self.covariances[i * m * m..(i + 1) * m * m])
    }

    /// Conditional mean of query `i` as a slice. Panics if `i ≥ len()`.
    pub fn mean_slice(&self, i: usize) -> &[f64] {
        &self.means[i * self.output_dim..(i + 1) * self.output_dim]
    }

    /// Means and covariances as nested rows (`len()` means of `m` numbers, `len()` row-major `m × m` matrices),
    /// the layout of the `GmrSet` and `Reproduction` artifacts.
    pub fn to_rows(&self) -> (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>) {
        let m = self.output_dim;
        let means = (0..self.len()).map(|i| self.mean_slice(i).to_vec()).collect();
        let covs = (0..self.len())
            .map(|i| {
                let c = &self.covariances[i * m * m..(i + 1) * m * m];
                c.chunks(m).map(<[f64]>::to_vec).collect()
            })
            .collect();
        (means, covs)
    }

    /// All means, query-major (`len() × m`).
    pub fn means_flat(&self) -> &[f64] {
        &self.means
    }

    /// All covariances, query-major, each row-major `m × m`.
    pub fn covariances_flat(&self) -> &[f64] {
        &self.covariances
    }
}

/// A GMM prepared for regression between fixed input and output dimensions.
///
/// Per-component quantities are stored flat (component-major) so that the query loop
/// streams through contiguous memory. Input/output sizes up to 3 run a kernel
/// specialised at compile time; larger ones a general kernel with the same arithmetic.
#[derive(Debug, Clone)]
pub struct GmrRegressor {
    n_in: usize,
    n_out: usize,
    /// `ln π_k − (|I|/2) ln 2π − ½ ln |Σ_II,k|`.
    log_coef: Vec<f64>,
    /// `μ_I,k` (`K × |I|`).
    mean_in: Vec<f64>,
    /// Inverse Cholesky factor of `Σ_II,k` (`K × |I| × |I|`, row-major lower).
    linv_in: Vec<f64>,
    /// `μ_O,k` (`K × |O|`).
    mean_out: Vec<f64>,
    /// Gain `Σ_OI,k Σ_II,k⁻¹` (`K × |O| × |I|`).
    gain: Vec<f64>,
    /// `Σ̂_k` (`K × |O| × |O|`).
    cond_cov: Vec<f64>,
}

/// Scratch buffers for [`GmrRegressor::predict_into`]; after a call, [`weights`]
/// holds the responsibilities `β_k` of that query.
///
/// [`weights`]: GmrWorkspace::weights
#[derive(Debug, Clone, Default)]
pub struct GmrWorkspace {
    weights: Vec<f64>,
    diff: Vec<f64>,
    mu: Vec<f64>,
    center: Vec<f64>,
}

impl GmrWorkspace {
    /// Responsibilities `β_k` of the most recent query (sum to 1).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    fn ensure(&mut self, k: usize, n_in: usize, n_out: usize) {
        self.weights.resize(k, 0.0);
        self.diff.resize(n_in, 0.0);
        self.mu.resize(n_out, 0.0);
        self.center.resize(n_out, 0.0);
    }
}

impl GmrRegressor {
    /// Validates `model` and the dimension sets, and precomputes for every component
    /// the Cholesky factor of `Σ_II`, the gain `Σ_OI Σ_II⁻¹` and `Σ̂_k`.
    pub fn new(model: &GmmModel, input_dims: &[usize], output_dims: &[usize]) -> Result<Self, GmrError> {
        model.validate()?;
        let d = model.dim();
        validate_indices(d, input_dims, output_dims).map_err(|e| GmrError::InvalidDims(e.to_string()))?;
        let k = model.n_components();
        let (ni, no) = (input_dims.len(), output_dims.len());
        let mut r = Self {
            n_in: ni,
            n_out: no,
            log_coef: vec![0.0; k],
            mean_in: vec![0.0; k * ni],
            linv_in: vec![0.0; k * ni * ni],
            mean_out: vec![0.0; k * no],
            gain: vec![0.0; k * no * ni],
            cond_cov: vec![0.0; k * no * no],
        };
        let mut scratch = Vec::new();
        for (c, ((mean, cov), prior)) in model.means.iter().zip(&model.covariances).zip(&model.priors).enumerate() {
            let log_norm = conditioning_parts(
                |i, j| cov[i][j],
                input_dims,
                output_dims,
                &mut scratch,
                &mut r.linv_in[c * ni * ni..(c + 1) * ni * ni],
                &mut r.gain[c * no * ni..(c + 1) * no * ni],
                &mut r.cond_cov[c * no * no..(c + 1) * no * no],
            )
            .ok_or_else(|| {
                GmmError::InvalidModel(format!("component {c}: input block of the covariance is not positive definite"))
            })?;
            r.log_coef[c] = prior.ln() + log_norm;
            for (dst, &i) in r.mean_in[c * ni..(c + 1) * ni].iter_mut().zip(input_dims) {
                *dst = mean[i];
            }
            for (dst, &i) in r.mean_out[c * no..(c + 1) * no].iter_mut().zip(output_dims) {
                *dst = mean[i];
            }
        }
        Ok(r)
    }

    /// Number of input dimensions.
    pub fn input_dim(&self) -> usize {
        self.n_in
    }

    /// Number of output dimensions.
    pub fn output_dim(&self) -> usize {
        self.n_out
    }

    /// Number of mixture components.
    pub fn n_components(&self) -> usize {
        self.log_coef.len()
    }

    /// A workspace sized for this regressor.
    pub fn workspace(&self) -> GmrWorkspace {
        let mut ws = GmrWorkspace::default();
        ws.ensure(self.n_components(), self.n_in, self.n_out);
        ws
    }

    /// One query, allocating the result.
    pub fn predict(
        &self,
        x_in: &DVector<f64>,
        convention: CovarianceConvention,
    ) -> Result<(DVector<f64>, DMatrix<f64>), GmrError> {
        let mut ws = self.workspace();
        let mut mean = vec![0.0; self.n_out];
        let mut cov = vec![0.0; self.n_out * self.n_out];
        self.predict_into(x_in.as_slice(), convention, &mut ws, &mut mean, &mut cov)?;
        Ok((DVector::from_vec(mean), DMatrix::from_row_slice(self.n_out, self.n_out, &cov)))
    }

    /// One query without allocation (once `ws` is sized): writes the conditional mean
    /// (length `m`) and row-major covariance (length `m²`).
    pub fn predict_into(
        &self,
        x_in: &[f64],
        convention: CovarianceConvention,
        ws: &mut GmrWorkspace,
        mean_out: &mut [f64],
        cov_out: &mut [f64],
    ) -> Result<(), GmrError> {
        if x_in.len() != self.n_in {
            return Err(GmrError::InputLength { expected: self.n_in, found: x_in.len() });
        }
        for (len, expected) in [(mean_out.len(), self.n_out), (cov_out.len(), self.n_out * self.n_out)] {
            if len != expected {
                return Err(GmrError::OutputLength { expected, found: len });
            }
        }
        if !x_in.iter().all(|v| v.is_finite()) {
            return Err(GmrError::NonFiniteInput { query: 0 });
        }
        ws.ensure(self.n_components(), self.n_in, self.n_out);
        if self.predict_unchecked(x_in, convention, ws, mean_out, cov_out) {
            Ok(())
        } else {
            Err(GmrError::ZeroDensity { query: 0 })
        }
    }

    /// Every row of `queries` (`n × input_dim`).
    pub fn predict_batch(
        &self,
        queries: &DMatrix<f64>,
        convention: CovarianceConvention,
    ) -> Result<GmrBatch, GmrError> {
        if queries.ncols() != self.n_in {
            return Err(GmrError::InputLength { expected: self.n_in, found: queries.ncols() });
        }
        let n = queries.nrows();
        let m = self.n_out;
        let mut means = vec![0.0; n * m];
        let mut covariances = vec![0.0; n * m * m];
        let mut ws = self.workspace();
        let mut x = vec![0.0; self.n_in];
        for (q, (mo, co)) in means.chunks_exact_mut(m).zip(covariances.chunks_exact_mut(m * m)).enumerate() {
            for (j, v) in x.iter_mut().enumerate() {
                *v = queries[(q, j)];
            }
            if !x.iter().all(|v| v.is_finite()) {
                return Err(GmrError::NonFiniteInput { query: q });
            }
            if !self.predict_unchecked(&x, convention, &mut ws, mo, co) {
                return Err(GmrError::ZeroDensity { query: q });
            }
        }
        Ok(GmrBatch { output_dim: m, means, covariances })
    }

    /// Regression for a finite query of the right length with a sized workspace;
    /// `false` when every component's input density underflows.
    fn predict_unchecked(
        &self,
        x: &[f64],
        conv: CovarianceConvention,
        ws: &mut GmrWorkspace,
        mean_out: &mut [f64],
        cov_out: &mut [f64],
    ) -> bool {
        let w = &mut ws.weights;
        match (self.n_in, self.n_out) {
            (1, 1) => self.predict_fixed::<1, 1>(x, conv, w, mean_out, cov_out),
            (1, 2) => self.predict_fixed::<1, 2>(x, conv, w, mean_out, cov_out),
            (1, 3) => self.predict_fixed::<1, 3>(x, conv, w, mean_out, cov_out),
            (2, 1) => self.predict_fixed::<2, 1>(x, conv, w, mean_out, cov_out),
            (2, 2) => self.predict_fixed::<2, 2>(x, conv, w, mean_out, cov_out),
            (2, 3) => self.predict_fixed::<2, 3>(x, conv, w, mean_out, cov_out),
            (3, 1) => self.predict_fixed::<3, 1>(x, conv, w, mean_out, cov_out),
            (3, 2) => self.predict_fixed::<3, 2>(x, conv, w, mean_out, cov_out),
            (3, 3) => self.predict_fixed::<3, 3>(x, conv, w, mean_out, cov_out),
            _ => self.predict_dyn(x, conv, ws, mean_out, cov_out),
        }
    }

    /// General kernel for run-time sizes.
    fn predict_dyn(
        &self,
        x: &[f64],
        conv: CovarianceConvention,
        ws: &mut GmrWorkspace,
        mean_out: &mut [f64],
        cov_out: &mut [f64],
    ) -> bool {
        let (ni, m) = (self.n_in, self.n_out);
        let diff_into = |k: usize, diff: &mut [f64]| {
            for ((d, xi), mu) in diff.iter_mut().zip(x).zip(&self.mean_in[k * ni..(k + 1) * ni]) {
                *d = xi - mu;
            }
        };
        let cond_mean = |k: usize, diff: &[f64], out: &mut [f64]| {
            for (o, v) in out.iter_mut().enumerate() {
                let g = &self.gain[(k * m + o) * ni..(k * m + o + 1) * ni];
                *v = self.mean_out[k * m + o] + dot(g, diff);
            }
        };
        let mut max = f64::NEG_INFINITY;
        let mut best = 0;
        for k in 0..self.n_components() {
            diff_into(k, &mut ws.diff);
            let q = quad_form_lower(&self.linv_in[k * ni * ni..(k + 1) * ni * ni], &ws.diff, ni);
            let v = log_density_from_quad(self.log_coef[k], q);
            ws.weights[k] = v;
            if v > max {
                max = v;
                best = k;
            }
        }
        if max == f64::NEG_INFINITY {
            return false;
        }
        softmax_in_place(&mut ws.weights, max);
        diff_into(best, &mut ws.diff);
        cond_mean(best, &ws.diff, &mut ws.center);
        mean_out.fill(0.0);
        cov_out.fill(0.0);
        for (k, &beta) in ws.weights.iter().enumerate() {
            if beta == 0.0 {
                continue;
            }
            diff_into(k, &mut ws.diff);
            cond_mean(k, &ws.diff, &mut ws.mu);
            for (o, mu) in mean_out.iter_mut().zip(&ws.mu) {
                *o += beta * mu;
            }
            let s_hat = &self.cond_cov[k * m * m..(k + 1) * m * m];
            match conv {
                CovarianceConvention::TotalCovariance => {
                    for i in 0..m {
                        let ei = beta * (ws.mu[i] - ws.center[i]);
                        for j in 0..m {
                            cov_out[i * m + j] += beta * s_hat[i * m + j] + ei * (ws.mu[j] - ws.center[j]);
                        }
                    }
                }
                CovarianceConvention::Calinon2007 => {
                    let b2 = beta * beta;
                    for (dst, s) in cov_out.iter_mut().zip(s_hat) {
                        *dst += b2 * s;
                    }
                }
            }
        }
        if conv == CovarianceConvention::TotalCovariance {
            for i in 0..m {
                let ei = mean_out[i] - ws.center[i];
                for j in 0..m {
                    cov_out[i * m + j] -= ei * (mean_out[j] - ws.center[j]);
                }
            }
        }
        true
    }

    /// [`Self::predict_dyn`] for compile-time sizes `I = |I|`, `O = |O|`; identical
    /// arithmetic and order.
    ///
    /// The total covariance is accumulated about the dominant component's prediction
    /// `c`, using `Σ_k β_k (μ̂_k − c)(μ̂_k − c)ᵀ − (μ̂ − c)(μ̂ − c)ᵀ = Σ_k β_k μ̂_k μ̂_kᵀ − μ̂ μ̂ᵀ`
    /// (valid because `Σ_k β_k = 1`), which avoids cancellation when outputs are far
    /// from the origin.
    fn predict_fixed<const I: usize, const O: usize>(
        &self,
        x: &[f64],
        conv: CovarianceConvention,
        weights: &mut [f64],
        mean_out: &mut [f64],
        cov_out: &mut [f64],
    ) -> bool {
        let xv: [f64; I] = std::array::from_fn(|j| x[j]);
        let (mi, _) = self.mean_in.as_chunks::<I>();
        let (lrows, _) = self.linv_in.as_chunks::<I>();
        let (li, _) = lrows.as_chunks::<I>();
        let (mo, _) = self.mean_out.as_chunks::<O>();
        let (grows, _) = self.gain.as_chunks::<I>();
        let (g, _) = grows.as_chunks::<O>();
        let (crows, _) = self.cond_cov.as_chunks::<O>();
        let (cc, _) = crows.as_chunks::<O>();
        let cond_mean = |k: usize| -> [f64; O] {
            let diff: [f64; I] = std::array::from_fn(|j| xv[j] - mi[k][j]);
            std::array::from_fn(|o| {
                let mut s = 0.0;
                for j in 0..I {
                    s += g[k][o][j] * diff[j];
                }
                mo[k][o] + s
            })
        };

        let mut max = f64::NEG_INFINITY;
        let mut best = 0;
        for (k, (((m, l), coef), w)) in mi.iter().zip(li).zip(&self.log_coef).zip(weights.iter_mut()).enumerate() {
            let diff: [f64; I] = std::array::from_fn(|j| xv[j] - m[j]);
            let v = log_density_from_quad(*coef, quad_form_fixed(l, &diff));
            *w = v;
            if v > max {
                max = v;
                best = k;
            }
        }
        if max == f64::NEG_INFINITY {
            return false;
        }
        softmax_in_place(weights, max);
        let center = cond_mean(best);
        let mut mean = [0.0; O];
        let mut cov = [[0.0; O]; O];
        for (k, &beta) in weights.iter().enumerate() {
            if beta == 0.0 {
                continue;
            }
            let mu = cond_mean(k);
            for o in 0..O {
                mean[o] += beta * mu[o];
            }
            match conv {
                CovarianceConvention::TotalCovariance => {
                    for i in 0..O {
                        let ei = beta * (mu[i] - center[i]);
                        for j in 0..O {
                            cov[i][j] += beta * cc[k][i][j] + ei * (mu[j] - center[j]);
                        }
                    }
                }
                CovarianceConvention::Calinon2007 => {
                    let b2 = beta * beta;
                    for i in 0..O {
                        for j in 0..O {
                            cov[i][j] += b2 * cc[k][i][j];
                        }
                    }
                }
            }
        }
        if conv == CovarianceConvention::TotalCovariance {
            for i in 0..O {
                let ei = mean[i] - center[i];
                for j in 0..O {
                    cov[i][j] -= ei * (mean[j] - center[j]);
                }
            }
        }
        mean_out.copy_from_slice(&mean);
        for (dst, row) in cov_out.chunks_exact_mut(O).zip(&cov) {
            dst.copy_from_slice(row);
        }
        true
    }
}

/// `w_k ← exp(w_k − max) / Σ_j exp(w_j − max)`; the sum is at least 1.
fn softmax_in_place(w: &mut [f64], max: f64) {
    let mut s = 0.0;
    for v in w.iter_mut() {
        *v = exp_or_zero(*v - max);
        s += *v;
    }
    let inv = 1.0 / s;
    for v in w.iter_mut() {
        *v *= inv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::gaussian;
    use std::f64::consts::PI;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    fn two_component() -> GmmModel {
        GmmModel::from_parts(
            vec![0.4, 0.6],
            &[DVector::from_vec(vec![0.0, 0.0]), DVector::from_vec(vec![3.0, 4.0])],
            &[
                DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 2.0]),
                DMatrix::from_row_slice(2, 2, &[2.0, -0.4, -0.4, 1.0]),
            ],
        )
        .unwrap()
    }

    fn three_d() -> GmmModel {
        GmmModel::from_parts(
            vec![0.2, 0.5, 0.3],
            &[
                DVector::from_vec(vec![0.0, 1.0, -1.0]),
                DVector::from_vec(vec![0.5, 0.0, 0.5]),
                DVector::from_vec(vec![1.0, -1.0, 2.0]),
            ],
            &[
                DMatrix::from_row_slice(3, 3, &[0.02, 0.01, 0.0, 0.01, 0.5, 0.1, 0.0, 0.1, 0.3]),
                DMatrix::from_row_slice(3, 3, &[0.03, -0.01, 0.005, -0.01, 0.4, 0.0, 0.005, 0.0, 0.2]),
                DMatrix::from_row_slice(3, 3, &[0.02, 0.0, 0.01, 0.0, 0.6, -0.2, 0.01, -0.2, 0.5]),
            ],
        )
        .unwrap()
    }

    #[test]
    fn single_component_equals_closed_form_conditioning() {
        // μ = (1, 2), Σ = [[4, 1.2], [1.2, 1]], x = 2.5:
        // μ_{2|1} = 2 + (1.2/4)(2.5 − 1) = 2.45, σ² = 1 − 1.2²/4 = 0.64.
        let model = GmmModel::from_parts(
            vec![1.0],
            &[DVector::from_vec(vec![1.0, 2.0])],
            &[DMatrix::from_row_slice(2, 2, &[4.0, 1.2, 1.2, 1.0])],
        )
        .unwrap();
        let x = DVector::from_vec(vec![2.5]);
        for conv in [CovarianceConvention::TotalCovariance, CovarianceConvention::Calinon2007] {
            let (m, s) = gmr(&model, &[0], &[1], &x, conv).unwrap();
            assert!(close(m[0], 2.45, 1e-14), "{conv:?}: {}", m[0]);
            assert!(close(s[(0, 0)], 0.64, 1e-14), "{conv:?}: {}", s[(0, 0)]);
        }
    }

    #[test]
    fn two_components_match_hand_computation() {
        let x: f64 = 1.2;
        let pdf = |x: f64, m: f64, v: f64| (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * PI * v).sqrt();
        let w1 = 0.4 * pdf(x, 0.0, 1.0);
        let w2 = 0.6 * pdf(x, 3.0, 2.0);
        let (b1, b2) = (w1 / (w1 + w2), w2 / (w1 + w2));
        let m1 = 0.0 + 0.5 / 1.0 * (x - 0.0);
        let v1 = 2.0 - 0.5 * 0.5 / 1.0;
        let m2 = 4.0 + (-0.4 / 2.0) * (x - 3.0);
        let v2 = 1.0 - 0.4 * 0.4 / 2.0;
        let mean = b1 * m1 + b2 * m2;
        let total = b1 * (v1 + m1 * m1) + b2 * (v2 + m2 * m2) - mean * mean;
        let calinon = b1 * b1 * v1 + b2 * b2 * v2;

        let model = two_component();
        let xv = DVector::from_vec(vec![x]);
        let (m, s) = gmr(&model, &[0], &[1], &xv, CovarianceConvention::TotalCovariance).unwrap();
        assert!(close(m[0], mean, 1e-13), "{} vs {mean}", m[0]);
        assert!(close(s[(0, 0)], total, 1e-12), "{} vs {total}", s[(0, 0)]);
        let (m, s) = gmr(&model, &[0], &[1], &xv, CovarianceConvention::Calinon2007).unwrap();
        assert!(close(m[0], mean, 1e-13));
        assert!(close(s[(0, 0)], calinon, 1e-12), "{} vs {calinon}", s[(0, 0)]);

        let reg = GmrRegressor::new(&model, &[0], &[1]).unwrap();
        let mut ws = reg.workspace();
        let (mut mo, mut co) = ([0.0], [0.0]);
        reg.predict_into(&[x], CovarianceConvention::Calinon2007, &mut ws, &mut mo, &mut co).unwrap();
        assert!(close(ws.weights()[0], b1, 1e-13) && close(ws.weights()[1], b2, 1e-13));
    }

    #[test]
    fn single_component_3d_matches_gaussian_conditioning() {
        let mean = DVector::from_vec(vec![0.5, -1.0, 2.0]);
        let cov = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, 0.4, 0.3, 1.5, -0.2, 0.4, -0.2, 1.0]);
        let model = GmmModel::from_parts(vec![1.0], std::slice::from_ref(&mean), std::slice::from_ref(&cov)).unwrap();
        let x = DVector::from_vec(vec![0.7]);
        let (em, es) = gaussian::condition(&mean, &cov, &[0], &[2, 1], &x).unwrap();
        let (m, s) = gmr(&model, &[0], &[2, 1], &x, CovarianceConvention::TotalCovariance).unwrap();
        assert!((m - em).amax() < 1e-14);
        assert!((s - es).amax() < 1e-14);
    }

    #[test]
    fn batch_matches_single_queries() {
        let model = three_d();
        let n = 200;
        let queries = DMatrix::from_fn(n, 1, |r, _| r as f64 / (n - 1) as f64);
        for conv in [CovarianceConvention::TotalCovariance, CovarianceConvention::Calinon2007] {
            let batch = gmr_batch(&model, &[0], &[1, 2], &queries, conv).unwrap();
            assert_eq!(batch.len(), n);
            assert_eq!(batch.output_dim(), 2);
            for q in [0, 17, 100, 199] {
                let x = DVector::from_vec(vec![queries[(q, 0)]]);
                let (m, s) = gmr(&model, &[0], &[1, 2], &x, conv).unwrap();
                assert_eq!(batch.mean(q), m);
                assert_eq!(batch.covariance(q), s);
                assert_eq!(s[(0, 1)].to_bits(), s[(1, 0)].to_bits());
                assert!(s[(0, 0)] > 0.0 && s[(1, 1)] > 0.0);
            }
        }
    }

    #[test]
    fn total_covariance_matches_uncentred_formula() {
        let model = three_d();
        let reg = GmrRegressor::new(&model, &[0], &[1, 2]).unwrap();
        let mut ws = reg.workspace();
        let (mut m, mut s) = ([0.0; 2], [0.0; 4]);
        reg.predict_into(&[0.25], CovarianceConvention::TotalCovariance, &mut ws, &mut m, &mut s).unwrap();
        let beta = ws.weights().to_vec();
        assert!((beta.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        // Σ_k β_k (Σ̂_k + μ̂_k μ̂_kᵀ) − μ̂ μ̂ᵀ from per-component conditioning.
        let mut acc = DMatrix::zeros(2, 2);
        let mut mu = DVector::zeros(2);
        for (k, b) in beta.iter().enumerate() {
            let (mk, sk) = gaussian::condition(
                &model.mean(k),
                &model.covariance(k),
                &[0],
                &[1, 2],
                &DVector::from_vec(vec![0.25]),
            )
            .unwrap();
            acc += (sk + &mk * mk.transpose()) * *b;
            mu += mk * *b;
        }
        acc -= &mu * mu.transpose();
        for i in 0..2 {
            assert!((m[i] - mu[i]).abs() < 1e-13);
            for j in 0..2 {
                assert!((s[i * 2 + j] - acc[(i, j)]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn far_query_stays_finite() {
        let model = two_component();
        let (m, s) =
            gmr(&model, &[0], &[1], &DVector::from_vec(vec![500.0]), CovarianceConvention::TotalCovariance).unwrap();
        assert!(m[0].is_finite() && s[(0, 0)].is_finite() && s[(0, 0)] > 0.0);
    }

    #[test]
    fn error_model() {
        let mut model = two_component();
        model.priors = vec![0.4, 0.7];
        let e = GmrRegressor::new(&model, &[0], &[1]).unwrap_err();
        assert!(matches!(e, GmrError::Model(GmmError::InvalidModel(_))), "{e}");
    }

    #[test]
    fn error_invalid_dims() {
        let model = two_component();
        for (i, o) in [(&[0usize][..], &[0usize][..]), (&[0], &[2]), (&[], &[1]), (&[0, 0], &[1])] {
            let e = GmrRegressor::new(&model, i, o).unwrap_err();
            assert!(matches!(e, GmrError::InvalidDims(_)), "{i:?} {o:?}: {e}");
        }
    }

    #[test]
    fn error_input_length() {
        let model = two_component();
        let e = gmr(&model, &[0], &[1], &DVector::zeros(2), CovarianceConvention::Calinon2007).unwrap_err();
        assert_eq!(e, GmrError::InputLength { expected: 1, found: 2 });
        let e = gmr_batch(&model, &[0], &[1], &DMatrix::zeros(4, 2), CovarianceConvention::Calinon2007).unwrap_err();
        assert_eq!(e, GmrError::InputLength { expected: 1, found: 2 });
    }

    #[test]
    fn error_output_length() {
        let reg = GmrRegressor::new(&two_component(), &[0], &[1]).unwrap();
        let mut ws = reg.workspace();
        let (mut m, mut s) = ([0.0; 2], [0.0; 1]);
        let e = reg.predict_into(&[0.0], CovarianceConvention::Calinon2007, &mut ws, &mut m, &mut s).unwrap_err();
        assert_eq!(e, GmrError::OutputLength { expected: 1, found: 2 });
    }

    #[test]
    fn error_non_finite_input() {
        let model = two_component();
        let e = gmr(&model, &[0], &[1], &DVector::from_vec(vec![f64::NAN]), CovarianceConvention::TotalCovariance)
            .unwrap_err();
        assert_eq!(e, GmrError::NonFiniteInput { query: 0 });
        let mut q = DMatrix::zeros(5, 1);
        q[(3, 0)] = f64::INFINITY;
        let e = gmr_batch(&model, &[0], &[1], &q, CovarianceConvention::TotalCovariance).unwrap_err();
        assert_eq!(e, GmrError::NonFiniteInput { query: 3 });
    }

    #[test]
    fn error_zero_density() {
        let model = two_component();
        let e = gmr(&model, &[0], &[1], &DVector::from_vec(vec![1e200]), CovarianceConvention::TotalCovariance)
            .unwrap_err();
        assert_eq!(e, GmrError::ZeroDensity { query: 0 });
    }

    #[test]
    fn fixed_size_kernel_matches_general_path() {
        let model = three_d();
        let reg = GmrRegressor::new(&model, &[0], &[1, 2]).unwrap();
        let mut ws = reg.workspace();
        for conv in [CovarianceConvention::TotalCovariance, CovarianceConvention::Calinon2007] {
            for x in [-0.3, 0.0, 0.37, 0.8, 1.4] {
                let (mut m1, mut c1) = ([0.0; 2], [0.0; 4]);
                let (mut m2, mut c2) = ([0.0; 2], [0.0; 4]);
                let mut w1 = vec![0.0; 3];
                assert!(reg.predict_fixed::<1, 2>(&[x], conv, &mut w1, &mut m1, &mut c1));
                assert!(reg.predict_dyn(&[x], conv, &mut ws, &mut m2, &mut c2));
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&m1), bits(&m2));
                assert_eq!(bits(&c1), bits(&c2));
                assert_eq!(w1.as_slice(), ws.weights());
            }
        }
    }

    #[test]
    fn general_path_matches_gaussian_conditioning() {
        // Four outputs select the run-time-size kernel.
        let a = DMatrix::from_fn(5, 5, |i, j| ((i * 5 + j) % 7) as f64 * 0.1);
        let cov = &a * a.transpose() + DMatrix::identity(5, 5);
        let mean = DVector::from_vec(vec![0.1, 0.2, -0.3, 0.4, 1.0]);
        let model = GmmModel::from_parts(vec![1.0], std::slice::from_ref(&mean), std::slice::from_ref(&cov)).unwrap();
        let x = DVector::from_vec(vec![0.5]);
        let out = [4usize, 1, 2, 3];
        let (em, es) = gaussian::condition(&mean, &cov, &[0], &out, &x).unwrap();
        let (m, s) = gmr(&model, &[0], &out, &x, CovarianceConvention::TotalCovariance).unwrap();
        assert!((m - em).amax() < 1e-13);
        assert!((s - es).amax() < 1e-13);
    }
}
