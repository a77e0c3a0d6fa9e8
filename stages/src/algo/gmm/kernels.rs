//! The inner loops of EM on column-major data (`cols[j·n + i]`) and component-major responsibilities
//! (`resp[c·n + i]`), so that every loop runs over contiguous samples with no dependency between them and
//! vectorizes: the E-step's log terms, row maxima, exponentials and normalization, and the M-step's weighted sums,
//! which keep [`LANES`] partial sums per quantity (sample `i` goes to lane `i mod LANES`, lanes are added in a fixed
//! order at the end) so that no sum waits on the one before it. The order of every operation is fixed by the code,
//! not by the CPU, so a fit is bit-identical on every machine. Fixed-dimension versions for D ≤ 4 keep the Cholesky
//! factor in registers and are tested bitwise against the general path.

use super::em::Prepared;
use super::{COLLAPSE_FRACTION, EmState, GmmError, log_density_from_quad, quad_form_fixed, quad_form_lower};
use crate::algo::gaussian::EXP_FLUSH_BELOW;

/// Partial sums kept per accumulated quantity.
pub(super) const LANES: usize = 4;

const LOG2E: f64 = std::f64::consts::LOG2_E;
// fdlibm's split of ln 2: the high part has 32 trailing zero bits, so k·LN2_HI is exact for |k| < 2^20.
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
// 1.5·2^52: adding it rounds to an integer held in the low mantissa bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;
/// Taylor coefficients of `exp` to degree 13.
const EXP_TAYLOR: [f64; 14] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// `exp(x)` for `x ≤ 0` (or `-inf`), flushed to 0 below [`EXP_FLUSH_BELOW`]; `exp(0) = 1` exactly. Branch-free so
/// that a loop of it vectorizes: `x = k·ln 2 + r` with `k` rounded to nearest (`|r| ≤ ln 2 / 2`, Cody & Waite's
/// two-part `ln 2` keeps `r` exact), `exp(r)` by its Taylor polynomial of degree 13 (truncation below 5e-18), and
/// `2^k` built from its bits. Within 2 ulp of the correctly rounded value (tested against `f64::exp`).
#[inline(always)]
#[allow(clippy::inline_always)] // Must inline into the vectorized loops.
pub(super) fn exp_nonpositive(x: f64) -> f64 {
    let xc = if x < EXP_FLUSH_BELOW { EXP_FLUSH_BELOW } else { x };
    let shifted = xc * LOG2E + SHIFT;
    let kf = shifted - SHIFT;
    let r = (xc - kf * LN2_HI) - kf * LN2_LO;
    let mut p = EXP_TAYLOR[13];
    for c in EXP_TAYLOR[..13].iter().rev() {
        p = p * r + c;
    }
    // The low bits of `shifted` are k (two's complement); 2^k has exponent field k + 1023 (≥ 1 here).
    let k = shifted.to_bits().wrapping_sub(SHIFT.to_bits());
    let scale = f64::from_bits(k.wrapping_add(1023) << 52);
    if x < EXP_FLUSH_BELOW { 0.0 } else { p * scale }
}

/// Values per call of [`exp_nonpositive_lanes`] in the E-step: eight vectors of AVX2, four of AVX-512. A step of the
/// polynomial is a multiply then an add (6 cycles of latency on the machines measured, two of each per cycle), so
/// eight independent chains keep the units busy where four left them waiting; 32 was fastest of 16, 24, 32, 48 and
/// 64 on the obstacle fit (AVX2: 16 → 32 took 6 % off the fit).
pub(super) const EXP_WIDTH: usize = 32;

/// [`exp_nonpositive`] of `W` values with the same operations per value (the same bits, tested), each step done for
/// all values before the next: the polynomial is a chain of 13 dependent multiply-adds per value, and a loop over one
/// vector at a time waits on it, while here the vectors' chains run side by side. The coefficients are read through a
/// slice of unknown length, so that the compiler keeps the coefficient loop (whose body steps every value) instead
/// of unrolling it into one chain after the other.
#[inline(always)]
#[allow(clippy::inline_always)] // Must inline into the vectorized loops.
pub(super) fn exp_nonpositive_lanes<const W: usize>(x: &[f64; W]) -> [f64; W] {
    let mut shifted = [0.0; W];
    let mut r = [0.0; W];
    for l in 0..W {
        let xc = if x[l] < EXP_FLUSH_BELOW { EXP_FLUSH_BELOW } else { x[l] };
        shifted[l] = xc * LOG2E + SHIFT;
        let kf = shifted[l] - SHIFT;
        r[l] = (xc - kf * LN2_HI) - kf * LN2_LO;
    }
    let mut p = [EXP_TAYLOR[13]; W];
    let coefficients: &[f64] = std::hint::black_box(&EXP_TAYLOR[..13]);
    for c in coefficients.iter().rev() {
        for l in 0..W {
            p[l] = p[l] * r[l] + c;
        }
    }
    let mut out = [0.0; W];
    for l in 0..W {
        let k = shifted[l].to_bits().wrapping_sub(SHIFT.to_bits());
        let scale = f64::from_bits(k.wrapping_add(1023) << 52);
        out[l] = if x[l] < EXP_FLUSH_BELOW { 0.0 } else { p[l] * scale };
    }
    out
}

/// Sum of `f(i)` over `0..n` into [`LANES`] partial sums, added as `(l0 + l1) + (l2 + l3)`.
#[inline(always)]
#[allow(clippy::inline_always)]
fn lane_sum(n: usize, f: impl Fn(usize) -> f64) -> f64 {
    let mut acc = [0.0; LANES];
    let full = n - n % LANES;
    for i in (0..full).step_by(LANES) {
        for (l, a) in acc.iter_mut().enumerate() {
            *a += f(i + l);
        }
    }
    for (l, a) in acc.iter_mut().enumerate().take(n - full) {
        *a += f(full + l);
    }
    combine(&acc)
}

#[inline(always)]
#[allow(clippy::inline_always)]
fn combine(acc: &[f64; LANES]) -> f64 {
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// Log terms `ln π_c + ln N(x | μ_c, Σ_c)` of one sample written into `lp`; returns their maximum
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

/// `ln p(x)` of one sample by log-sum-exp over the component terms (the exponential of the E-step).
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
    let s: f64 = lp.iter().map(|&v| exp_nonpositive(v - max)).sum();
    max + s.ln()
}

/// Buffers of the E-step, one value per sample.
pub(super) struct EWork {
    max: Vec<f64>,
    sum: Vec<f64>,
    diff: Vec<f64>,
}

impl EWork {
    pub(super) fn new(n: usize, d: usize) -> Self {
        Self { max: vec![0.0; n], sum: vec![0.0; n], diff: vec![0.0; d] }
    }
}

/// E-step: responsibilities into `resp` (component-major `k × n`); returns the total log-likelihood, or `-inf`
/// when a sample has zero density under every component. Dimensions 1–4 compute the log terms with a kernel
/// specialised at compile time (same arithmetic, same order, hence bit-identical to the general path).
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
pub(super) fn e_step(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    prep: &Prepared,
    resp: &mut [f64],
    w: &mut EWork,
) -> f64 {
    for (c, out) in resp.chunks_exact_mut(n).enumerate().take(k) {
        match d {
            1 => log_terms_fixed::<1>(cols, n, c, prep, out),
            2 => log_terms_fixed::<2>(cols, n, c, prep, out),
            3 => log_terms_fixed::<3>(cols, n, c, prep, out),
            4 => log_terms_fixed::<4>(cols, n, c, prep, out),
            _ => log_terms_dyn(cols, n, d, c, prep, out, &mut w.diff),
        }
    }
    normalise(n, resp, w)
}

/// [`e_step`] with the general log terms whatever the dimension (tests compare the two bitwise).
#[cfg(test)]
pub(super) fn e_step_dyn(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    prep: &Prepared,
    resp: &mut [f64],
    w: &mut EWork,
) -> f64 {
    for (c, out) in resp.chunks_exact_mut(n).enumerate().take(k) {
        log_terms_dyn(cols, n, d, c, prep, out, &mut w.diff);
    }
    normalise(n, resp, w)
}

/// Log terms of component `c` for every sample, with the arithmetic of [`quad_form_lower`].
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
fn log_terms_dyn(cols: &[f64], n: usize, d: usize, c: usize, prep: &Prepared, out: &mut [f64], diff: &mut [f64]) {
    let dd = d * d;
    let (mu, linv, coef) = (&prep.means[c * d..(c + 1) * d], &prep.linv[c * dd..(c + 1) * dd], prep.log_coef[c]);
    for (i, o) in out.iter_mut().enumerate() {
        for (j, v) in diff.iter_mut().enumerate() {
            *v = cols[j * n + i] - mu[j];
        }
        *o = log_density_from_quad(coef, quad_form_lower(linv, diff, d));
    }
}

#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
fn log_terms_fixed<const D: usize>(cols: &[f64], n: usize, c: usize, prep: &Prepared, out: &mut [f64]) {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let mu: [f64; D] = std::array::from_fn(|j| prep.means[c * D + j]);
    let l: [[f64; D]; D] = std::array::from_fn(|a| std::array::from_fn(|b| prep.linv[c * D * D + a * D + b]));
    let coef = prep.log_coef[c];
    for (i, o) in out.iter_mut().enumerate() {
        let diff: [f64; D] = std::array::from_fn(|j| col[j][i] - mu[j]);
        *o = log_density_from_quad(coef, quad_form_fixed(&l, &diff));
    }
}

/// Turns log terms into responsibilities: per sample, the maximum over components, `exp(term − max)`, their sum
/// `s ≥ 1` (added in component order) and the division by it. Returns `Σ_i (max_i + ln s_i)`.
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
fn normalise(n: usize, resp: &mut [f64], w: &mut EWork) -> f64 {
    let (max, sum) = (&mut w.max[..n], &mut w.sum[..n]);
    let mut comps = resp.chunks_exact_mut(n);
    let Some(first) = comps.next() else { return f64::NEG_INFINITY };
    max.copy_from_slice(first);
    for r in resp.chunks_exact(n).skip(1) {
        for (m, &v) in max.iter_mut().zip(r) {
            *m = if v > *m { v } else { *m };
        }
    }
    if max.contains(&f64::NEG_INFINITY) {
        return f64::NEG_INFINITY;
    }
    sum.fill(0.0);
    // `EXP_WIDTH` samples at a time, so that their exponentials run side by side.
    for r in resp.chunks_exact_mut(n) {
        let (r_chunks, r_tail) = r.as_chunks_mut::<EXP_WIDTH>();
        let (m_chunks, m_tail) = max.as_chunks::<EXP_WIDTH>();
        let (s_chunks, s_tail) = sum.as_chunks_mut::<EXP_WIDTH>();
        for ((v, m), s) in r_chunks.iter_mut().zip(m_chunks).zip(s_chunks) {
            let mut x = [0.0; EXP_WIDTH];
            let mut flushed = true;
            for l in 0..EXP_WIDTH {
                x[l] = v[l] - m[l];
                flushed &= x[l] < EXP_FLUSH_BELOW;
            }
            // A component far from every sample of the chunk (a quarter of the chunks on the obstacle data) gives
            // exact zeros, which add nothing to the sums: the polynomial is skipped.
            if flushed {
                *v = [0.0; EXP_WIDTH];
                continue;
            }
            *v = exp_nonpositive_lanes(&x);
            for l in 0..EXP_WIDTH {
                s[l] += v[l];
            }
        }
        for ((v, &m), s) in r_tail.iter_mut().zip(m_tail).zip(s_tail.iter_mut()) {
            *v = exp_nonpositive(*v - m);
            *s += *v;
        }
    }
    // The log-likelihood before `sum` turns into reciprocals: Σ max_i in lanes, Σ ln s_i as one logarithm per batch
    // of factors in each lane.
    let max_sum = lane_sum(n, |i| max[i]);
    let log_sum = LogProducts::of(sum).total();
    for v in sum.iter_mut() {
        *v = 1.0 / *v;
    }
    for r in resp.chunks_exact_mut(n) {
        for (v, &inv) in r.iter_mut().zip(sum.iter()) {
            *v *= inv;
        }
    }
    max_sum + log_sum
}

/// `Σ ln s` over factors `s ∈ [1, K]`, with one logarithm per batch: factor `i` goes to lane `i mod LANES`, whose
/// product is multiplied on until it passes `1e280`, then taken as one logarithm and restarted at 1. The lanes
/// multiply side by side (a restart is rare), and the logarithms are added lane by lane in a fixed order.
struct LogProducts {
    log_sum: [f64; LANES],
    product: [f64; LANES],
}

impl LogProducts {
    const FLUSH_ABOVE: f64 = 1e280;

    #[inline(always)]
    #[allow(clippy::inline_always)]
    fn of(factors: &[f64]) -> Self {
        let mut acc = Self { log_sum: [0.0; LANES], product: [1.0; LANES] };
        let (chunks, tail) = factors.as_chunks::<LANES>();
        for s in chunks {
            for (p, &f) in acc.product.iter_mut().zip(s) {
                *p *= f;
            }
            if acc.product.iter().any(|&p| p > Self::FLUSH_ABOVE) {
                acc.flush();
            }
        }
        for (p, &s) in acc.product.iter_mut().zip(tail) {
            *p *= s;
        }
        acc.flush();
        acc
    }

    fn flush(&mut self) {
        for (sum, p) in self.log_sum.iter_mut().zip(&mut self.product) {
            if *p > Self::FLUSH_ABOVE {
                *sum += p.ln();
                *p = 1.0;
            }
        }
    }

    /// Per lane the logarithms so far plus that of the running product (`ln 1 = 0`), lanes added pairwise.
    fn total(&self) -> f64 {
        let lane = |l: usize| self.log_sum[l] + self.product[l].ln();
        (lane(0) + lane(1)) + (lane(2) + lane(3))
    }
}

/// M-step: weights, means and regularised covariances from responsibilities (component-major).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
pub(super) fn m_step(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    resp: &[f64],
    reg: f64,
    s: &mut EmState,
    nk: &mut [f64],
    iteration: usize,
) -> Result<(), GmmError> {
    for (a, r) in nk.iter_mut().zip(resp.chunks_exact(n)) {
        *a = lane_sum(n, |i| r[i]);
    }
    check_collapse(&nk[..k], n, iteration)?;
    match d {
        1 => scatter_fixed::<1>(cols, n, resp, nk, &mut s.means, &mut s.covs),
        2 => scatter_fixed::<2>(cols, n, resp, nk, &mut s.means, &mut s.covs),
        3 => scatter_fixed::<3>(cols, n, resp, nk, &mut s.means, &mut s.covs),
        4 => scatter_fixed::<4>(cols, n, resp, nk, &mut s.means, &mut s.covs),
        _ => scatter_dyn(cols, n, d, resp, nk, &mut s.means, &mut s.covs),
    }
    finish_covariances(d, nk, reg, s);
    Ok(())
}

/// The first component whose effective count `nk` fell below [`COLLAPSE_FRACTION`] of the `n` samples, as an error.
fn check_collapse(nk: &[f64], n: usize, iteration: usize) -> Result<(), GmmError> {
    let min_nk = COLLAPSE_FRACTION * n as f64;
    match nk.iter().position(|&w| !(w >= min_nk && w > 0.0)) {
        Some(c) => Err(GmmError::ComponentCollapsed { component: c, iteration, weight: nk[c] }),
        None => Ok(()),
    }
}

/// The end of an M-step: scatters (lower triangle) into symmetric covariances with `reg` on the diagonal, weights
/// from the effective counts `nk`.
#[inline(always)]
#[allow(clippy::inline_always)]
fn finish_covariances(d: usize, nk: &[f64], reg: f64, s: &mut EmState) {
    let dd = d * d;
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
}

/// [`m_step`] on hard assignments (`labels[i]`, the one-hot responsibilities of the initial M-step) without
/// building the `k × n` responsibilities: each sample is added to its own component's partial sums only. A weight of
/// 1 multiplies exactly, and a weight of 0 adds ±0, which leaves a partial sum unchanged (one that starts at +0 is
/// never −0), so the bits are those of [`m_step`] on the one-hot responsibilities (tested; for finite `x − μ`, as
/// every fit's are, since a zero weight times an infinite difference would be NaN there).
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
pub(super) fn m_step_labels(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &[usize],
    reg: f64,
    s: &mut EmState,
) -> Result<(), GmmError> {
    let mut nk = vec![0.0; k];
    for &c in &labels[..n] {
        nk[c] += 1.0;
    }
    check_collapse(&nk, n, 0)?;
    match d {
        1 => labelled_scatter_fixed::<1>(cols, n, k, labels, &nk, &mut s.means, &mut s.covs),
        2 => labelled_scatter_fixed::<2>(cols, n, k, labels, &nk, &mut s.means, &mut s.covs),
        3 => labelled_scatter_fixed::<3>(cols, n, k, labels, &nk, &mut s.means, &mut s.covs),
        4 => labelled_scatter_fixed::<4>(cols, n, k, labels, &nk, &mut s.means, &mut s.covs),
        _ => labelled_scatter_dyn(cols, n, d, k, labels, &nk, &mut s.means, &mut s.covs),
    }
    finish_covariances(d, &nk, reg, s);
    Ok(())
}

/// [`scatter_fixed`] for hard assignments: sample `i` goes to lane `i mod LANES` of its own component's sums.
#[inline(always)]
#[allow(clippy::inline_always)]
fn labelled_scatter_fixed<const D: usize>(
    cols: &[f64],
    n: usize,
    k: usize,
    labels: &[usize],
    nk: &[f64],
    means: &mut [f64],
    covs: &mut [f64],
) {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let mut sums = vec![[[0.0; LANES]; D]; k];
    for (i, &c) in labels[..n].iter().enumerate() {
        for j in 0..D {
            sums[c][j][i % LANES] += col[j][i];
        }
    }
    let mu: Vec<[f64; D]> = sums
        .iter()
        .zip(nk)
        .map(|(acc, &w_total)| {
            let inv = 1.0 / w_total;
            std::array::from_fn(|j| combine(&acc[j]) * inv)
        })
        .collect();
    let mut sc = vec![[[[0.0; LANES]; D]; D]; k];
    for (i, &c) in labels[..n].iter().enumerate() {
        let diff: [f64; D] = std::array::from_fn(|j| col[j][i] - mu[c][j]);
        for a in 0..D {
            for b in 0..=a {
                sc[c][a][b][i % LANES] += diff[a] * diff[b];
            }
        }
    }
    for c in 0..k {
        means[c * D..(c + 1) * D].copy_from_slice(&mu[c]);
        for a in 0..D {
            for b in 0..=a {
                covs[c * D * D + a * D + b] = combine(&sc[c][a][b]);
            }
        }
    }
}

/// [`labelled_scatter_fixed`] for a run-time dimension, with the arithmetic of [`scatter_dyn`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
#[allow(clippy::inline_always)]
fn labelled_scatter_dyn(
    cols: &[f64],
    n: usize,
    d: usize,
    k: usize,
    labels: &[usize],
    nk: &[f64],
    means: &mut [f64],
    covs: &mut [f64],
) {
    let dd = d * d;
    let mut sums = vec![[0.0; LANES]; k * d];
    for (i, &c) in labels[..n].iter().enumerate() {
        for j in 0..d {
            sums[c * d + j][i % LANES] += cols[j * n + i];
        }
    }
    for (c, &w_total) in nk.iter().enumerate().take(k) {
        let inv = 1.0 / w_total;
        for j in 0..d {
            means[c * d + j] = combine(&sums[c * d + j]) * inv;
        }
    }
    let mut sc = vec![[0.0; LANES]; k * dd];
    for (i, &c) in labels[..n].iter().enumerate() {
        let mu = &means[c * d..(c + 1) * d];
        for a in 0..d {
            let da = cols[a * n + i] - mu[a];
            for b in 0..=a {
                sc[c * dd + a * d + b][i % LANES] += da * (cols[b * n + i] - mu[b]);
            }
        }
    }
    for (cov, acc) in covs.iter_mut().zip(&sc) {
        *cov = combine(acc);
    }
}

/// Weighted means (normalised by `nk`) and un-normalised weighted scatter about them (lower triangle) for a
/// run-time dimension: one lane sum per quantity.
#[inline(always)]
#[allow(clippy::inline_always)] // Inlined into each instruction-set copy of an EM run (`em::run_start`).
pub(super) fn scatter_dyn(
    cols: &[f64],
    n: usize,
    d: usize,
    resp: &[f64],
    nk: &[f64],
    means: &mut [f64],
    covs: &mut [f64],
) {
    let dd = d * d;
    for (c, (r, &w_total)) in resp.chunks_exact(n).zip(nk).enumerate() {
        let inv = 1.0 / w_total;
        for j in 0..d {
            let x = &cols[j * n..(j + 1) * n];
            means[c * d + j] = lane_sum(n, |i| r[i] * x[i]) * inv;
        }
        let mu = &means[c * d..(c + 1) * d];
        for a in 0..d {
            let xa = &cols[a * n..(a + 1) * n];
            for b in 0..=a {
                let xb = &cols[b * n..(b + 1) * n];
                covs[c * dd + a * d + b] = lane_sum(n, |i| r[i] * (xa[i] - mu[a]) * (xb[i] - mu[b]));
            }
        }
    }
}

/// [`scatter_dyn`] for a compile-time dimension, every quantity of a component accumulated in one pass over the
/// samples; identical arithmetic and lane order.
#[inline(always)]
#[allow(clippy::inline_always)]
pub(super) fn scatter_fixed<const D: usize>(
    cols: &[f64],
    n: usize,
    resp: &[f64],
    nk: &[f64],
    means: &mut [f64],
    covs: &mut [f64],
) {
    let col: [&[f64]; D] = std::array::from_fn(|j| &cols[j * n..(j + 1) * n]);
    let chunks: [&[[f64; LANES]]; D] = std::array::from_fn(|j| col[j].as_chunks::<LANES>().0);
    let full = n - n % LANES;
    for (c, (r, &w_total)) in resp.chunks_exact(n).zip(nk).enumerate() {
        let (rc, _) = r.as_chunks::<LANES>();
        let mut acc = [[0.0; LANES]; D];
        for (ci, w) in rc.iter().enumerate() {
            for j in 0..D {
                let x = &chunks[j][ci];
                for l in 0..LANES {
                    acc[j][l] += w[l] * x[l];
                }
            }
        }
        for i in full..n {
            for j in 0..D {
                acc[j][i - full] += r[i] * col[j][i];
            }
        }
        let inv = 1.0 / w_total;
        let mu: [f64; D] = std::array::from_fn(|j| combine(&acc[j]) * inv);
        let mut sc = [[[0.0; LANES]; D]; D];
        if D < 4 {
            for (ci, w) in rc.iter().enumerate() {
                let diff: [[f64; LANES]; D] =
                    std::array::from_fn(|j| std::array::from_fn(|l| chunks[j][ci][l] - mu[j]));
                for a in 0..D {
                    let ra: [f64; LANES] = std::array::from_fn(|l| w[l] * diff[a][l]);
                    for b in 0..=a {
                        for l in 0..LANES {
                            sc[a][b][l] += ra[l] * diff[b][l];
                        }
                    }
                }
            }
        } else {
            // One pass per row of the scatter, so that at most D partial-sum vectors are live (all rows in one pass
            // spilled them to the stack for D = 4); each sum gets the same terms in the same order either way.
            for (a, row) in sc.iter_mut().enumerate() {
                for (ci, w) in rc.iter().enumerate() {
                    let ra: [f64; LANES] = std::array::from_fn(|l| w[l] * (chunks[a][ci][l] - mu[a]));
                    for (b, acc) in row.iter_mut().enumerate().take(a + 1) {
                        for l in 0..LANES {
                            acc[l] += ra[l] * (chunks[b][ci][l] - mu[b]);
                        }
                    }
                }
            }
        }
        for i in full..n {
            let diff: [f64; D] = std::array::from_fn(|j| col[j][i] - mu[j]);
            for a in 0..D {
                let ra = r[i] * diff[a];
                for b in 0..=a {
                    sc[a][b][i - full] += ra * diff[b];
                }
            }
        }
        means[c * D..(c + 1) * D].copy_from_slice(&mu);
        for a in 0..D {
            for b in 0..=a {
                covs[c * D * D + a * D + b] = combine(&sc[a][b]);
            }
        }
    }
}
