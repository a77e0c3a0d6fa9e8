//! Principal component analysis of joint-space samples: centering, a symmetric eigendecomposition of the
//! covariance, deterministic signs, and the maps into and out of the latent space. Pure: no IO.
//!
//! For samples x_t ∈ ℝᴶ (t = 1…T) the covariance is C = 1/(T−1) Σ (x_t − μ)(x_t − μ)ᵀ. Its eigenvectors, sorted by
//! eigenvalue (descending), are the components; each is signed so that its entry of largest magnitude is positive
//! (the first such entry on a tie), which makes the basis a function of the data alone. A sample maps to
//! ξ = Aᵀ(x − μ) and back to x = μ + A ξ, where A holds the kept components as columns; with all J components the
//! round trip is exact up to rounding.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// How many components to keep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Keep {
    /// Exactly this many (1 ≤ n ≤ J).
    Count(usize),
    /// The fewest whose explained variance reaches this fraction of the total (0 < f ≤ 1).
    Fraction(f64),
}

/// A fitted basis.
#[derive(Clone, Debug, PartialEq)]
pub struct Basis {
    /// Mean sample μ (J numbers).
    pub mean: Vec<f64>,
    /// Kept components, each a unit vector of J numbers, by decreasing variance.
    pub components: Vec<Vec<f64>>,
    /// Every eigenvalue of the covariance (J numbers, descending, negatives from rounding set to 0).
    pub variances: Vec<f64>,
}

/// Why a PCA cannot be fitted.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum PcaError {
    #[error("PCA needs at least 2 samples, got {0}")]
    TooFewSamples(usize),
    #[error("sample {sample} has {found} numbers, expected {expected}")]
    Ragged { sample: usize, expected: usize, found: usize },
    #[error("sample {sample} holds a non-finite number")]
    NonFinite { sample: usize },
    #[error("cannot keep {keep} of {dims} components")]
    BadCount { keep: usize, dims: usize },
    #[error("the samples do not vary: every joint is constant")]
    NoVariance,
}

impl Basis {
    /// Fits a basis to `samples` (each J numbers) and keeps components as `keep` says.
    pub fn fit(samples: &[&[f64]], keep: Keep) -> Result<Self, PcaError> {
        let t = samples.len();
        if t < 2 {
            return Err(PcaError::TooFewSamples(t));
        }
        let j = samples[0].len();
        for (i, s) in samples.iter().enumerate() {
            if s.len() != j {
                return Err(PcaError::Ragged { sample: i, expected: j, found: s.len() });
            }
            if !s.iter().all(|v| v.is_finite()) {
                return Err(PcaError::NonFinite { sample: i });
            }
        }
        if let Keep::Count(n) = keep
            && !(1..=j).contains(&n)
        {
            return Err(PcaError::BadCount { keep: n, dims: j });
        }
        let n = t as f64;
        let mut mean = vec![0.0; j];
        for s in samples {
            for (m, v) in mean.iter_mut().zip(s.iter()) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut cov = DMatrix::<f64>::zeros(j, j);
        let mut d = DVector::<f64>::zeros(j);
        for s in samples {
            for k in 0..j {
                d[k] = s[k] - mean[k];
            }
            cov.syger(1.0, &d, &d, 1.0);
        }
        cov /= n - 1.0;
        let total: f64 = cov.diagonal().sum();
        if !(total > 0.0) {
            return Err(PcaError::NoVariance);
        }
        let eig = cov.symmetric_eigen();
        let mut order: Vec<usize> = (0..j).collect();
        // Descending eigenvalue; the index breaks ties so the order never depends on the sort.
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]).then(a.cmp(&b)));
        let variances: Vec<f64> = order.iter().map(|&k| eig.eigenvalues[k].max(0.0)).collect();
        let kept = match keep {
            Keep::Count(n) => n,
            Keep::Fraction(f) => {
                let sum: f64 = variances.iter().sum();
                let mut acc = 0.0;
                let mut n = 0;
                while n < j && acc < f * sum * (1.0 - 1e-12) {
                    acc += variances[n];
                    n += 1;
                }
                n.max(1)
            }
        };
        let components = order[..kept]
            .iter()
            .map(|&k| {
                let mut v: Vec<f64> = eig.eigenvectors.column(k).iter().copied().collect();
                let big = v.iter().map(|x| x.abs()).fold(0.0, f64::max);
                // The first entry within rounding of the largest magnitude decides the sign.
                let lead = v.iter().position(|x| x.abs() >= big * (1.0 - 1e-9)).unwrap_or(0);
                if v[lead] < 0.0 {
                    v.iter_mut().for_each(|x| *x = -*x);
                }
                v
            })
            .collect();
        Ok(Self { mean, components, variances })
    }

    /// Number of kept components k.
    pub fn kept(&self) -> usize {
        self.components.len()
    }

    /// Fraction of the total variance each kept component explains.
    pub fn explained(&self) -> Vec<f64> {
        let total: f64 = self.variances.iter().sum();
        self.variances[..self.kept()].iter().map(|v| v / total).collect()
    }

    /// ξ = Aᵀ(x − μ): the latent coordinates of one sample.
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        self.components.iter().map(|c| c.iter().zip(x).zip(&self.mean).map(|((a, x), m)| a * (x - m)).sum()).collect()
    }

    /// x = μ + A ξ: the sample of latent coordinates ξ.
    pub fn reconstruct(&self, xi: &[f64]) -> Vec<f64> {
        let mut x = self.mean.clone();
        for (c, z) in self.components.iter().zip(xi) {
            for (x, a) in x.iter_mut().zip(c) {
                *x += a * z;
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn rows(v: &[Vec<f64>]) -> Vec<&[f64]> {
        v.iter().map(Vec::as_slice).collect()
    }

    #[test]
    fn two_d_case_matches_the_closed_form() {
        // Points on a line through (1, 2) along (3, 4)/5 plus a smaller spread along (−4, 3)/5: the covariance is
        // known, and so are its eigenpairs.
        let u = [0.6, 0.8];
        let w = [-0.8, 0.6];
        let a = [-2.0, -1.0, 0.0, 1.0, 2.0];
        let b = [0.5, -0.5, 0.0, -0.5, 0.5];
        let pts: Vec<Vec<f64>> =
            a.iter().zip(&b).map(|(a, b)| vec![1.0 + a * u[0] + b * w[0], 2.0 + a * u[1] + b * w[1]]).collect();
        let basis = Basis::fit(&rows(&pts), Keep::Count(2)).unwrap();
        // Σa² / 4 = 2.5, Σb² / 4 = 0.25 (Σab = 0 and Σb = 0 by construction).
        assert!(
            (basis.variances[0] - 2.5).abs() < 1e-12 && (basis.variances[1] - 0.25).abs() < 1e-12,
            "{:?}",
            basis.variances
        );
        assert!((basis.mean[0] - 1.0).abs() < 1e-12 && (basis.mean[1] - 2.0).abs() < 1e-12);
        // Signs: the largest entry is positive, so the first is +u, the second +(0.8, −0.6) = −w.
        for (c, want) in basis.components.iter().zip([[0.6, 0.8], [0.8, -0.6]]) {
            assert!((c[0] - want[0]).abs() < 1e-12 && (c[1] - want[1]).abs() < 1e-12, "{c:?}");
        }
        let ex = basis.explained();
        assert!((ex[0] - 2.5 / 2.75).abs() < 1e-12);
        // One component keeps 91 %: a 0.9 fraction keeps one, a 0.95 fraction both.
        assert_eq!(Basis::fit(&rows(&pts), Keep::Fraction(0.9)).unwrap().kept(), 1);
        assert_eq!(Basis::fit(&rows(&pts), Keep::Fraction(0.95)).unwrap().kept(), 2);
        assert_eq!(Basis::fit(&rows(&pts), Keep::Fraction(1.0)).unwrap().kept(), 2);
        // Latent coordinates are the construction's (a, −b).
        let xi = basis.project(&pts[0]);
        assert!((xi[0] + 2.0).abs() < 1e-12 && (xi[1] + 0.5).abs() < 1e-12, "{xi:?}");
    }

    #[test]
    fn all_components_reconstruct_exactly_and_fewer_lose_the_dropped_variance() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let pts: Vec<Vec<f64>> = (0..200)
            .map(|_| {
                let a: f64 = rng.random_range(-1.0..1.0);
                let b: f64 = rng.random_range(-0.3..0.3);
                let c: f64 = rng.random_range(-0.05..0.05);
                vec![a + b, a - b + c, 2.0 * a + 0.1, b - c, c]
            })
            .collect();
        let all = Basis::fit(&rows(&pts), Keep::Count(5)).unwrap();
        for p in &pts {
            let back = all.reconstruct(&all.project(p));
            assert!(p.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-12), "{p:?} {back:?}");
        }
        // Components are orthonormal.
        for (i, a) in all.components.iter().enumerate() {
            for (k, b) in all.components.iter().enumerate() {
                let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
                assert!((dot - f64::from(u8::from(i == k))).abs() < 1e-12);
            }
        }
        // With k components the mean squared residual per sample is the sum of the dropped eigenvalues × (T−1)/T.
        let two = Basis::fit(&rows(&pts), Keep::Count(2)).unwrap();
        let sse: f64 = pts
            .iter()
            .map(|p| two.reconstruct(&two.project(p)).iter().zip(p).map(|(a, b)| (a - b).powi(2)).sum::<f64>())
            .sum();
        let dropped: f64 = all.variances[2..].iter().sum();
        assert!((sse / 199.0 - dropped).abs() < 1e-10 * dropped.max(1.0), "{} {dropped}", sse / 199.0);
    }

    #[test]
    fn bad_samples_are_errors() {
        assert_eq!(Basis::fit(&[&[1.0, 2.0]], Keep::Count(1)), Err(PcaError::TooFewSamples(1)));
        assert_eq!(
            Basis::fit(&[&[1.0, 2.0], &[1.0]], Keep::Count(1)),
            Err(PcaError::Ragged { sample: 1, expected: 2, found: 1 })
        );
        assert_eq!(
            Basis::fit(&[&[1.0, 2.0], &[f64::NAN, 0.0]], Keep::Count(1)),
            Err(PcaError::NonFinite { sample: 1 })
        );
        assert_eq!(Basis::fit(&[&[1.0, 2.0], &[1.0, 2.0]], Keep::Count(1)), Err(PcaError::NoVariance));
        assert_eq!(
            Basis::fit(&[&[1.0, 2.0], &[0.0, 2.0]], Keep::Count(3)),
            Err(PcaError::BadCount { keep: 3, dims: 2 })
        );
    }
}
