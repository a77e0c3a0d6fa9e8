//! Multivariate Gaussian primitives: Cholesky log-density, log-sum-exp, products and
//! conditioning of Gaussians. Pure numerics: no IO, no global state, no randomness.
//!
//! Public functions take nalgebra `DVector<f64>` / `DMatrix<f64>`. The crate-internal
//! building blocks (`PreparedGaussian`, `conditioning_parts` and the flat Cholesky helpers)
//! work on row-major `f64` slices so that the EM and GMR inner loops run without
//! allocating.
//!
//! Formulas for the product of Gaussians and for conditioning follow Calinon, Guenter &
//! Billard (2007), "On learning, representing and generalizing a task in a humanoid
//! robot", IEEE Trans. Systems, Man, and Cybernetics, Part B 37(2).

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Relative pivot threshold of the positive-definiteness test (dimensionless).
///
/// During the Cholesky factorisation the `j`-th pivot (the variance of coordinate `j`
/// left unexplained by the coordinates before it) must exceed this fraction of the
/// diagonal entry `A_jj`; otherwise the matrix is treated as numerically singular.
pub const PD_RELATIVE_TOLERANCE: f64 = 1e-13;

/// Relative symmetry tolerance (dimensionless): `|A_ij - A_ji|` may be at most this
/// fraction of `sqrt(|A_ii| * |A_jj|)`.
pub const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// Errors of the Gaussian primitives.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum GaussianError {
    /// A vector or matrix has the wrong size.
    #[error("{what}: expected dimension {expected}, found {found}")]
    DimensionMismatch {
        /// Which argument is affected.
        what: String,
        /// Expected length / side.
        expected: usize,
        /// Actual length / side.
        found: usize,
    },
    /// A covariance matrix is not symmetric within [`SYMMETRY_TOLERANCE`].
    #[error("{what} is not symmetric")]
    NotSymmetric {
        /// Which matrix is affected.
        what: String,
    },
    /// A covariance (or precision) matrix is not numerically positive definite.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix is affected.
        what: String,
    },
    /// An argument contains NaN or an infinity.
    #[error("{what} contains a non-finite value")]
    NonFinite {
        /// Which argument is affected.
        what: String,
    },
    /// Input/output index sets are empty, out of range, repeated or overlapping.
    #[error("invalid index sets: {0}")]
    InvalidIndices(String),
    /// [`product_of_gaussians`] was called with no factors.
    #[error("the product of an empty set of Gaussians is undefined")]
    EmptyProduct,
}

/// Log-density `ln N(x | mean, cov)` evaluated through a Cholesky factor of `cov`.
///
/// `cov` must be symmetric positive definite; all arguments must be finite and of
/// matching dimension. The result is in natural-log units of the data's density.
pub fn log_density(x: &DVector<f64>, mean: &DVector<f64>, cov: &DMatrix<f64>) -> Result<f64, GaussianError> {
    let d = mean.len();
    check_len("x", d, x.len())?;
    check_finite_slice("x", x.as_slice())?;
    check_finite_slice("mean", mean.as_slice())?;
    let flat = checked_covariance("covariance", cov, d)?;
    let g = PreparedGaussian::new(mean.as_slice().to_vec(), &flat)
        .ok_or_else(|| GaussianError::NotPositiveDefinite { what: "covariance".into() })?;
    Ok(g.log_density(x.as_slice()))
}

/// Numerically stable `ln Σ_i exp(values_i)`.
///
/// Returns `-inf` for an empty slice or when every value is `-inf`, `+inf` when any
/// value is `+inf`, and NaN only when an input is NaN.
pub fn log_sum_exp(values: &[f64]) -> f64 {
    let mut max = f64::NEG_INFINITY;
    for &v in values {
        if v.is_nan() {
            return f64::NAN;
        }
        if v > max {
            max = v;
        }
    }
    if !max.is_finite() {
        // Either all values are -inf (or the slice is empty), or one is +inf.
        return max;
    }
    let sum: f64 = values.iter().map(|&v| exp_or_zero(v - max)).sum();
    max + sum.ln()
}

/// Product of Gaussian factors `Π_h N(μ_h, Σ_h)`, renormalised to a Gaussian.
///
/// Returns `(μ, Σ)` with `Σ = (Σ_h Σ_h⁻¹)⁻¹` and `μ = Σ Σ_h Σ_h⁻¹ μ_h`, the
/// precision-weighted fusion used in Calinon, Guenter & Billard (2007) to combine
/// constraints expressed in several frames. Every `Σ_h` must be symmetric positive
/// definite and all factors must share one dimension.
pub fn product_of_gaussians(
    factors: &[(DVector<f64>, DMatrix<f64>)],
) -> Result<(DVector<f64>, DMatrix<f64>), GaussianError> {
    let Some((first_mean, _)) = factors.first() else {
        return Err(GaussianError::EmptyProduct);
    };
    let d = first_mean.len();
    let mut precision = vec![0.0; d * d];
    let mut eta = vec![0.0; d];
    let mut factor_precision = vec![0.0; d * d];
    let mut l = vec![0.0; d * d];
    let mut linv = vec![0.0; d * d];
    for (h, (mean, cov)) in factors.iter().enumerate() {
        check_len(&format!("factor {h} mean"), d, mean.len())?;
        check_finite_slice(&format!("factor {h} mean"), mean.as_slice())?;
        let flat = checked_covariance(&format!("factor {h} covariance"), cov, d)?;
        if !cholesky_lower(&flat, d, &mut l) {
            return Err(GaussianError::NotPositiveDefinite { what: format!("factor {h} covariance") });
        }
        invert_lower(&l, d, &mut linv);
        inverse_from_lower_inverse(&linv, d, &mut factor_precision);
        for i in 0..d {
            let row = &factor_precision[i * d..(i + 1) * d];
            eta[i] += dot(row, mean.as_slice());
            for (acc, &p) in precision[i * d..(i + 1) * d].iter_mut().zip(row) {
                *acc += p;
            }
        }
    }
    if !cholesky_lower(&precision, d, &mut l) {
        return Err(GaussianError::NotPositiveDefinite { what: "sum of precisions".into() });
    }
    invert_lower(&l, d, &mut linv);
    let mut cov = vec![0.0; d * d];
    inverse_from_lower_inverse(&linv, d, &mut cov);
    let mean: Vec<f64> = (0..d).map(|i| dot(&cov[i * d..(i + 1) * d], &eta)).collect();
    Ok((DVector::from_vec(mean), DMatrix::from_row_slice(d, d, &cov)))
}

/// Conditional distribution of the `output` coordinates given the `input` coordinates.
///
/// With the joint Gaussian `N(mean, cov)` partitioned into blocks `I = input` and
/// `O = output`, returns `μ_O + Σ_OI Σ_II⁻¹ (x_in − μ_I)` and
/// `Σ_OO − Σ_OI Σ_II⁻¹ Σ_IO`, the per-component regression step of Gaussian Mixture
/// Regression (Calinon, Guenter & Billard, 2007). `x_in[j]` is the value of coordinate
/// `input[j]`; the result follows the order of `output`. The index sets must be
/// non-empty, in range and disjoint, without repeats.
pub fn condition(
    mean: &DVector<f64>,
    cov: &DMatrix<f64>,
    input: &[usize],
    output: &[usize],
    x_in: &DVector<f64>,
) -> Result<(DVector<f64>, DMatrix<f64>), GaussianError> {
    let d = mean.len();
    check_finite_slice("mean", mean.as_slice())?;
    let flat = checked_covariance("covariance", cov, d)?;
    validate_indices(d, input, output)?;
    check_len("x_in", input.len(), x_in.len())?;
    check_finite_slice("x_in", x_in.as_slice())?;
    let (ni, no) = (input.len(), output.len());
    let mut linv = vec![0.0; ni * ni];
    let mut gain = vec![0.0; no * ni];
    let mut cond_cov = vec![0.0; no * no];
    let mut scratch = Vec::new();
    conditioning_parts(|i, j| flat[i * d + j], input, output, &mut scratch, &mut linv, &mut gain, &mut cond_cov)
        .ok_or_else(|| GaussianError::NotPositiveDefinite { what: "input block of the covariance".into() })?;
    let diff: Vec<f64> = input.iter().zip(x_in.iter()).map(|(&i, x)| x - mean[i]).collect();
    let out: Vec<f64> =
        output.iter().enumerate().map(|(o, &io)| mean[io] + dot(&gain[o * ni..(o + 1) * ni], &diff)).collect();
    Ok((DVector::from_vec(out), DMatrix::from_row_slice(no, no, &cond_cov)))
}

// ---------------------------------------------------------------------------------------
// Crate-internal building blocks (row-major flat storage).
// ---------------------------------------------------------------------------------------

/// A Gaussian with a precomputed inverse Cholesky factor, for repeated evaluation.
#[derive(Debug, Clone)]
pub(crate) struct PreparedGaussian {
    dim: usize,
    mean: Vec<f64>,
    /// `L⁻¹` (row-major, lower triangular) where `L Lᵀ = Σ`.
    linv: Vec<f64>,
    /// `−(d/2) ln 2π − Σ_i ln L_ii`.
    log_norm: f64,
}

impl PreparedGaussian {
    /// Builds from a mean and a row-major covariance (lower triangle read). `None` if
    /// the covariance is not numerically positive definite.
    pub(crate) fn new(mean: Vec<f64>, cov: &[f64]) -> Option<Self> {
        let d = mean.len();
        let mut l = vec![0.0; d * d];
        if !cholesky_lower(cov, d, &mut l) {
            return None;
        }
        let mut linv = vec![0.0; d * d];
        invert_lower(&l, d, &mut linv);
        Some(Self { dim: d, mean, log_norm: log_normaliser(&l, d), linv })
    }

    /// `ln N(x | μ, Σ)`; `x.len()` must equal the dimension. `-inf` if the squared
    /// Mahalanobis distance overflows; never NaN for finite `x`.
    pub(crate) fn log_density(&self, x: &[f64]) -> f64 {
        let d = self.dim;
        let mut q = 0.0;
        for i in 0..d {
            let row = &self.linv[i * d..=i * d + i];
            let z: f64 = row.iter().zip(x).zip(&self.mean).map(|((a, xi), mi)| a * (xi - mi)).sum();
            q += z * z;
        }
        log_density_from_quad(self.log_norm, q)
    }
}

/// Conditioning quantities of one joint Gaussian for fixed index sets `I`, `O`.
///
/// `cov(i, j)` reads entry `(i, j)` of the joint covariance. Writes the row-major
/// lower-triangular inverse Cholesky factor of `Σ_II` into `linv_in` (`|I|²`), the gain
/// `Σ_OI Σ_II⁻¹` into `gain` (`|O| × |I|`) and the Schur complement
/// `Σ_OO − Σ_OI Σ_II⁻¹ Σ_IO` into `cond_cov` (`|O|²`, exactly symmetric). Returns the
/// marginal log-normaliser `−(|I|/2) ln 2π − ½ ln |Σ_II|`, or `None` when `Σ_II` is
/// not positive definite. Indices must already be validated by [`validate_indices`];
/// `scratch` is resized as needed and can be reused across calls.
pub(crate) fn conditioning_parts<F: Fn(usize, usize) -> f64>(
    cov: F,
    input: &[usize],
    output: &[usize],
    scratch: &mut Vec<f64>,
    linv_in: &mut [f64],
    gain: &mut [f64],
    cond_cov: &mut [f64],
) -> Option<f64> {
    let ni = input.len();
    let no = output.len();
    scratch.resize(2 * ni * ni + no * ni, 0.0);
    let (s_ii, rest) = scratch.split_at_mut(ni * ni);
    let (l, b) = rest.split_at_mut(ni * ni);
    for (a, &ia) in input.iter().enumerate() {
        for (c, &ic) in input.iter().enumerate() {
            s_ii[a * ni + c] = cov(ia, ic);
        }
    }
    if !cholesky_lower(s_ii, ni, l) {
        return None;
    }
    invert_lower(l, ni, linv_in);
    // B = Σ_OI L⁻ᵀ, i.e. B[o][i] = Σ_{j ≤ i} Σ_{O_o, I_j} L⁻¹[i][j].
    for (o, &io) in output.iter().enumerate() {
        for i in 0..ni {
            let mut s = 0.0;
            for (j, &ij) in input.iter().enumerate().take(i + 1) {
                s += cov(io, ij) * linv_in[i * ni + j];
            }
            b[o * ni + i] = s;
        }
    }
    // Gain A = B L⁻¹, i.e. A[o][m] = Σ_{i ≥ m} B[o][i] L⁻¹[i][m].
    for o in 0..no {
        for m in 0..ni {
            let mut s = 0.0;
            for i in m..ni {
                s += b[o * ni + i] * linv_in[i * ni + m];
            }
            gain[o * ni + m] = s;
        }
    }
    // Schur complement Σ_OO − B Bᵀ, computed on the lower triangle and mirrored.
    for (o, &io) in output.iter().enumerate() {
        for (p, &ip) in output.iter().enumerate().take(o + 1) {
            let v = cov(io, ip) - dot(&b[o * ni..(o + 1) * ni], &b[p * ni..(p + 1) * ni]);
            cond_cov[o * no + p] = v;
            cond_cov[p * no + o] = v;
        }
    }
    Some(log_normaliser(l, ni))
}

/// Checks that `input` and `output` are non-empty, within `0..d`, and free of repeats
/// and overlap.
pub(crate) fn validate_indices(d: usize, input: &[usize], output: &[usize]) -> Result<(), GaussianError> {
    if input.is_empty() || output.is_empty() {
        return Err(GaussianError::InvalidIndices("input and output index sets must both be non-empty".into()));
    }
    let mut seen = vec![false; d];
    for (set, name) in [(input, "input"), (output, "output")] {
        for &i in set {
            if i >= d {
                return Err(GaussianError::InvalidIndices(format!(
                    "{name} index {i} is out of range for dimension {d}"
                )));
            }
            if seen[i] {
                return Err(GaussianError::InvalidIndices(format!("index {i} appears more than once")));
            }
            seen[i] = true;
        }
    }
    Ok(())
}

/// Cholesky factorisation `A = L Lᵀ` of a symmetric `d × d` row-major matrix (only the
/// lower triangle of `a` is read). Writes the lower-triangular `L` into `l` and returns
/// `false` when a pivot is non-finite, non-positive, below `f64::MIN_POSITIVE`, or below
/// [`PD_RELATIVE_TOLERANCE`] times its diagonal entry.
pub(crate) fn cholesky_lower(a: &[f64], d: usize, l: &mut [f64]) -> bool {
    l[..d * d].fill(0.0);
    for j in 0..d {
        let ajj = a[j * d + j];
        let mut s = ajj;
        for k in 0..j {
            s -= l[j * d + k] * l[j * d + k];
        }
        if !(s.is_finite() && s >= f64::MIN_POSITIVE && s > PD_RELATIVE_TOLERANCE * ajj.abs()) {
            return false;
        }
        let ljj = s.sqrt();
        l[j * d + j] = ljj;
        for i in (j + 1)..d {
            let mut t = a[i * d + j];
            for k in 0..j {
                t -= l[i * d + k] * l[j * d + k];
            }
            l[i * d + j] = t / ljj;
        }
    }
    // Every sub-diagonal entry L_ij enters pivot i, so a non-finite one was caught above.
    true
}

/// Inverse of a lower-triangular `d × d` row-major matrix with a positive diagonal.
pub(crate) fn invert_lower(l: &[f64], d: usize, linv: &mut [f64]) {
    linv[..d * d].fill(0.0);
    for j in 0..d {
        linv[j * d + j] = 1.0 / l[j * d + j];
        for i in (j + 1)..d {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i * d + k] * linv[k * d + j];
            }
            linv[i * d + j] = s / l[i * d + i];
        }
    }
}

/// `A⁻¹ = L⁻ᵀ L⁻¹` from `L⁻¹` (row-major); the result is exactly symmetric.
pub(crate) fn inverse_from_lower_inverse(linv: &[f64], d: usize, out: &mut [f64]) {
    for i in 0..d {
        for j in 0..=i {
            let mut s = 0.0;
            for k in i..d {
                s += linv[k * d + i] * linv[k * d + j];
            }
            out[i * d + j] = s;
            out[j * d + i] = s;
        }
    }
}

/// `−(d/2) ln 2π − Σ_i ln L_ii` for a Cholesky factor `L`.
pub(crate) fn log_normaliser(l: &[f64], d: usize) -> f64 {
    let log_det_half: f64 = (0..d).map(|i| l[i * d + i].ln()).sum();
    -0.5 * (d as f64) * (2.0 * std::f64::consts::PI).ln() - log_det_half
}

/// `‖L⁻¹ diff‖²` for a row-major lower-triangular `L⁻¹`.
#[inline]
pub(crate) fn quad_form_lower(linv: &[f64], diff: &[f64], d: usize) -> f64 {
    let mut q = 0.0;
    for i in 0..d {
        let z = dot(&linv[i * d..=i * d + i], diff);
        q += z * z;
    }
    q
}

/// [`quad_form_lower`] for a compile-time dimension; identical arithmetic and order.
#[inline]
pub(crate) fn quad_form_fixed<const D: usize>(linv: &[[f64; D]; D], diff: &[f64; D]) -> f64 {
    let mut q = 0.0;
    for (i, row) in linv.iter().enumerate() {
        let mut z = 0.0;
        for (a, b) in row.iter().zip(diff).take(i + 1) {
            z += a * b;
        }
        q += z * z;
    }
    q
}

/// Arguments below this give `exp` results under `f64::MIN_POSITIVE`; they are
/// flushed to zero, which also avoids the slow underflow path of `exp`.
pub(crate) const EXP_FLUSH_BELOW: f64 = -708.0;

/// `exp(v)`, flushed to `0` for `v < EXP_FLUSH_BELOW` (and for NaN). `exp(0) = 1` is
/// returned without calling `exp`: in a shifted log-sum-exp the maximal term always
/// hits this case.
#[inline]
pub(crate) fn exp_or_zero(v: f64) -> f64 {
    if v == 0.0 {
        1.0
    } else if v >= EXP_FLUSH_BELOW {
        v.exp()
    } else {
        0.0
    }
}

/// `log_norm − q/2`, mapping an overflowed (non-finite) quadratic form to `-inf`.
#[inline]
pub(crate) fn log_density_from_quad(log_norm: f64, q: f64) -> f64 {
    if q < f64::INFINITY { log_norm - 0.5 * q } else { f64::NEG_INFINITY }
}

/// Sequential dot product over the shorter of the two slices.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `true` when `|a_ij − a_ji| ≤ SYMMETRY_TOLERANCE · sqrt(|a_ii a_jj|)` for all pairs
/// (row-major `d × d`). NaN entries fail.
pub(crate) fn is_symmetric(a: &[f64], d: usize) -> bool {
    for i in 0..d {
        for j in 0..i {
            let scale = (a[i * d + i].abs() * a[j * d + j].abs()).sqrt();
            // Written as a positive test so that NaN entries fail it.
            let close = (a[i * d + j] - a[j * d + i]).abs() <= SYMMETRY_TOLERANCE * scale;
            if !close {
                return false;
            }
        }
    }
    true
}

fn check_len(what: &str, expected: usize, found: usize) -> Result<(), GaussianError> {
    if expected == found {
        Ok(())
    } else {
        Err(GaussianError::DimensionMismatch { what: what.to_string(), expected, found })
    }
}

fn check_finite_slice(what: &str, v: &[f64]) -> Result<(), GaussianError> {
    if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(GaussianError::NonFinite { what: what.to_string() }) }
}

/// Checks shape, finiteness and symmetry; returns the matrix row-major.
fn checked_covariance(what: &str, cov: &DMatrix<f64>, d: usize) -> Result<Vec<f64>, GaussianError> {
    check_len(&format!("{what} rows"), d, cov.nrows())?;
    check_len(&format!("{what} columns"), d, cov.ncols())?;
    let mut flat = vec![0.0; d * d];
    for i in 0..d {
        for j in 0..d {
            flat[i * d + j] = cov[(i, j)];
        }
    }
    check_finite_slice(what, &flat)?;
    if !is_symmetric(&flat, d) {
        return Err(GaussianError::NotSymmetric { what: what.to_string() });
    }
    Ok(flat)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn log_density_1d_matches_hand_computation() {
        // x = 1, μ = 0, σ² = 4: −½ ln(2π·4) − ½·1/4.
        let v = log_density(
            &DVector::from_vec(vec![1.0]),
            &DVector::from_vec(vec![0.0]),
            &DMatrix::from_row_slice(1, 1, &[4.0]),
        )
        .unwrap();
        let expected = -0.5 * (2.0 * PI * 4.0).ln() - 0.125;
        assert!(close(v, expected, 1e-14), "{v} vs {expected}");
    }

    #[test]
    fn log_density_2d_matches_hand_computation() {
        // Σ = [[2, .5], [.5, 1]], det = 1.75, Σ⁻¹ = [[1, −.5], [−.5, 2]] / 1.75.
        // x − μ = (1, −1): q = (1 + 2·0.5 + 2) / 1.75 = 4 / 1.75.
        let v = log_density(
            &DVector::from_vec(vec![2.0, 0.0]),
            &DVector::from_vec(vec![1.0, 1.0]),
            &DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
        )
        .unwrap();
        let expected = -(2.0 * PI).ln() - 0.5 * 1.75_f64.ln() - 0.5 * (4.0 / 1.75);
        assert!(close(v, expected, 1e-14), "{v} vs {expected}");
    }

    #[test]
    fn log_sum_exp_cases() {
        let v = log_sum_exp(&[1.0_f64.ln(), 2.0_f64.ln(), 3.0_f64.ln()]);
        assert!(close(v, 6.0_f64.ln(), 1e-15));
        let big = log_sum_exp(&[1000.0, 1000.0]);
        assert!(close(big, 1000.0 + 2.0_f64.ln(), 1e-15));
        let small = log_sum_exp(&[-1000.0, f64::NEG_INFINITY]);
        assert!(close(small, -1000.0, 1e-15));
        let neg_inf = f64::NEG_INFINITY.to_bits();
        assert_eq!(log_sum_exp(&[]).to_bits(), neg_inf);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY; 3]).to_bits(), neg_inf);
        assert_eq!(log_sum_exp(&[0.0, f64::INFINITY]).to_bits(), f64::INFINITY.to_bits());
        assert!(log_sum_exp(&[0.0, f64::NAN]).is_nan());
    }

    #[test]
    fn product_1d_is_precision_weighted() {
        // N(1, 2) · N(3, 4): σ² = 1/(1/2 + 1/4) = 4/3, μ = σ² (1/2 + 3/4) = 5/3.
        let (m, s) = product_of_gaussians(&[
            (DVector::from_vec(vec![1.0]), DMatrix::from_row_slice(1, 1, &[2.0])),
            (DVector::from_vec(vec![3.0]), DMatrix::from_row_slice(1, 1, &[4.0])),
        ])
        .unwrap();
        assert!(close(s[(0, 0)], 4.0 / 3.0, 1e-14));
        assert!(close(m[0], 5.0 / 3.0, 1e-14));
    }

    #[test]
    fn product_2d_matches_closed_form() {
        // Σ1 = [[2, .5], [.5, 1]], μ1 = (1, 0); Σ2 = [[1, 0], [0, 3]], μ2 = (0, 1).
        let inv2 = |a: f64, b: f64, c: f64| {
            // inverse of [[a, b], [b, c]]
            let det = a * c - b * b;
            (c / det, -b / det, a / det)
        };
        let (p1a, p1b, p1c) = inv2(2.0, 0.5, 1.0);
        let (p2a, p2b, p2c) = inv2(1.0, 0.0, 3.0);
        let (la, lb, lc) = (p1a + p2a, p1b + p2b, p1c + p2c);
        // η = Λ1 μ1 + Λ2 μ2
        let eta0 = p1a * 1.0 + p1b * 0.0 + p2a * 0.0 + p2b * 1.0;
        let eta1 = p1b * 1.0 + p1c * 0.0 + p2b * 0.0 + p2c * 1.0;
        let (sa, sb, sc) = inv2(la, lb, lc);
        let mu0 = sa * eta0 + sb * eta1;
        let mu1 = sb * eta0 + sc * eta1;

        let (m, s) = product_of_gaussians(&[
            (DVector::from_vec(vec![1.0, 0.0]), DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0])),
            (DVector::from_vec(vec![0.0, 1.0]), DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 3.0])),
        ])
        .unwrap();
        assert!(close(m[0], mu0, 1e-13) && close(m[1], mu1, 1e-13));
        assert!(close(s[(0, 0)], sa, 1e-13));
        assert!(close(s[(0, 1)], sb, 1e-13) && close(s[(1, 0)], sb, 1e-13));
        assert!(close(s[(1, 1)], sc, 1e-13));
    }

    #[test]
    fn product_of_one_factor_is_identity() {
        let mean = DVector::from_vec(vec![0.3, -2.0, 5.0]);
        let cov = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, 0.1, 0.3, 1.0, -0.2, 0.1, -0.2, 0.5]);
        let (m, s) = product_of_gaussians(&[(mean.clone(), cov.clone())]).unwrap();
        assert!((m - mean).amax() < 1e-12);
        assert!((s - cov).amax() < 1e-12);
    }

    #[test]
    fn conditioning_2d_matches_closed_form() {
        // μ = (1, 2), Σ = [[4, 1.2], [1.2, 1]], x1 = 2.5:
        // μ_{2|1} = 2 + 1.2/4 · 1.5, σ²_{2|1} = 1 − 1.2²/4.
        let mean = DVector::from_vec(vec![1.0, 2.0]);
        let cov = DMatrix::from_row_slice(2, 2, &[4.0, 1.2, 1.2, 1.0]);
        let (m, s) = condition(&mean, &cov, &[0], &[1], &DVector::from_vec(vec![2.5])).unwrap();
        assert!(close(m[0], 2.0 + 0.3 * 1.5, 1e-14));
        assert!(close(s[(0, 0)], 1.0 - 1.44 / 4.0, 1e-14));
        // And the other direction: μ_{1|2} = 1 + 1.2 (x2 − 2), σ² = 4 − 1.44.
        let (m, s) = condition(&mean, &cov, &[1], &[0], &DVector::from_vec(vec![3.0])).unwrap();
        assert!(close(m[0], 2.2, 1e-14));
        assert!(close(s[(0, 0)], 4.0 - 1.44, 1e-14));
    }

    #[test]
    fn conditioning_3d_matches_explicit_inverse() {
        let mean = DVector::from_vec(vec![0.5, -1.0, 2.0]);
        let cov = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, 0.4, 0.3, 1.5, -0.2, 0.4, -0.2, 1.0]);
        let input = [2usize, 0];
        let output = [1usize];
        let x = DVector::from_vec(vec![1.0, 0.0]);
        let (m, s) = condition(&mean, &cov, &input, &output, &x).unwrap();
        // Independent route through nalgebra's general inverse.
        let s_ii = DMatrix::from_fn(2, 2, |a, b| cov[(input[a], input[b])]);
        let s_oi = DMatrix::from_fn(1, 2, |_, b| cov[(1, input[b])]);
        let inv = s_ii.try_inverse().unwrap();
        let dx = DVector::from_fn(2, |a, _| x[a] - mean[input[a]]);
        let em = mean[1] + (&s_oi * &inv * dx)[0];
        let es = cov[(1, 1)] - (&s_oi * &inv * s_oi.transpose())[(0, 0)];
        assert!(close(m[0], em, 1e-13), "{} vs {em}", m[0]);
        assert!(close(s[(0, 0)], es, 1e-13));
    }

    #[test]
    fn error_not_positive_definite() {
        let e = log_density(
            &DVector::from_vec(vec![0.0, 0.0]),
            &DVector::from_vec(vec![0.0, 0.0]),
            &DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]),
        )
        .unwrap_err();
        assert!(matches!(e, GaussianError::NotPositiveDefinite { .. }));
    }

    #[test]
    fn error_not_symmetric() {
        let e = log_density(
            &DVector::from_vec(vec![0.0, 0.0]),
            &DVector::from_vec(vec![0.0, 0.0]),
            &DMatrix::from_row_slice(2, 2, &[1.0, 0.2, 0.0, 1.0]),
        )
        .unwrap_err();
        assert!(matches!(e, GaussianError::NotSymmetric { .. }));
    }

    #[test]
    fn error_dimension_mismatch() {
        let e =
            log_density(&DVector::from_vec(vec![0.0]), &DVector::from_vec(vec![0.0, 0.0]), &DMatrix::identity(2, 2))
                .unwrap_err();
        assert!(matches!(e, GaussianError::DimensionMismatch { .. }));
    }

    #[test]
    fn error_non_finite() {
        let e =
            log_density(&DVector::from_vec(vec![f64::NAN]), &DVector::from_vec(vec![0.0]), &DMatrix::identity(1, 1))
                .unwrap_err();
        assert!(matches!(e, GaussianError::NonFinite { .. }));
    }

    #[test]
    fn error_invalid_indices() {
        let mean = DVector::from_vec(vec![0.0, 0.0]);
        let cov = DMatrix::identity(2, 2);
        let x = DVector::from_vec(vec![0.0]);
        for (i, o) in [(&[0usize][..], &[0usize][..]), (&[0], &[2]), (&[], &[1])] {
            let e = condition(&mean, &cov, i, o, &x).unwrap_err();
            assert!(matches!(e, GaussianError::InvalidIndices(_)), "{i:?} {o:?}");
        }
    }

    #[test]
    fn error_empty_product() {
        assert_eq!(product_of_gaussians(&[]).unwrap_err(), GaussianError::EmptyProduct);
    }

    #[test]
    fn far_point_gives_negative_infinity_not_nan() {
        let g = PreparedGaussian::new(vec![0.0], &[1e-300]).unwrap();
        let v = g.log_density(&[1e200]);
        assert_eq!(v.to_bits(), f64::NEG_INFINITY.to_bits());
    }
}
