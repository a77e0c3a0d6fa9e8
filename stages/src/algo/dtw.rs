//! Time alignment: linear resampling onto a normalized time axis and dynamic time warping. Pure: no IO.

use crate::types::Rows;

/// Linearly resamples `values` (sample-major, any width), taken at `times`, to `n` samples evenly spaced from the
/// first to the last time. `times` must be strictly increasing and as long as `values`.
pub fn resample(times: &[f64], values: &Rows, n: usize) -> Rows {
    assert_eq!(times.len(), values.len(), "resample: one time per sample");
    assert!(times.len() >= 2 && n >= 2, "resample: need at least two samples in and out");
    let (t0, t1) = (times[0], times[times.len() - 1]);
    let mut out = Rows::new(values.width());
    let mut row = vec![0.0; values.width()];
    let mut j = 0;
    for k in 0..n {
        let t = if k == n - 1 { t1 } else { t0 + (t1 - t0) * k as f64 / (n - 1) as f64 };
        while j + 2 < times.len() && times[j + 1] <= t {
            j += 1;
        }
        let (ta, tb) = (times[j], times[j + 1]);
        let w = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
        for ((r, a), b) in row.iter_mut().zip(&values[j]).zip(&values[j + 1]) {
            *r = a + w * (b - a);
        }
        out.push(&row);
    }
    out
}

/// The result of aligning a sequence to a reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Warp {
    /// Matched (reference index, sequence index) pairs, from (0, 0) to the last pair, both monotone.
    pub path: Vec<(usize, usize)>,
    /// Sum of Euclidean distances along the path.
    pub cost: f64,
}

/// Dynamic time warping of `seq` against `reference` with Euclidean local cost
/// D(i,j) = ‖`r_i` − `s_j`‖ + min(D(i−1,j), D(i,j−1), D(i−1,j−1)), optionally inside the Sakoe–Chiba band |i − j| ≤ `band`
/// (the band is widened to the length difference so a path always exists). Ties prefer the diagonal, then the reference step.
pub fn dtw(reference: &Rows, seq: &Rows, band: Option<usize>) -> Warp {
    let (n, m) = (reference.len(), seq.len());
    assert!(n > 0 && m > 0, "dtw: empty sequence");
    let band = band.map_or(usize::MAX, |b| b.max(n.abs_diff(m)));
    let inf = f64::INFINITY;
    let mut d = vec![inf; n * m];
    for i in 0..n {
        let lo = i.saturating_sub(band);
        let hi = i.saturating_add(band).min(m - 1);
        for j in lo..=hi {
            let local = dist(&reference[i], &seq[j]);
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let diag = if i > 0 && j > 0 { d[(i - 1) * m + j - 1] } else { inf };
                let up = if i > 0 { d[(i - 1) * m + j] } else { inf };
                let left = if j > 0 { d[i * m + j - 1] } else { inf };
                diag.min(up).min(left)
            };
            d[i * m + j] = local + best;
        }
    }
    let cost = d[n * m - 1];
    let mut path = vec![(n - 1, m - 1)];
    let (mut i, mut j) = (n - 1, m - 1);
    while i > 0 || j > 0 {
        let diag = if i > 0 && j > 0 { d[(i - 1) * m + j - 1] } else { inf };
        let up = if i > 0 { d[(i - 1) * m + j] } else { inf };
        let left = if j > 0 { d[i * m + j - 1] } else { inf };
        if diag <= up && diag <= left {
            i -= 1;
            j -= 1;
        } else if up <= left {
            i -= 1;
        } else {
            j -= 1;
        }
        path.push((i, j));
    }
    path.reverse();
    Warp { path, cost }
}

/// For each reference index, the mean of the sequence samples matched to it: the sequence on the reference's clock.
pub fn warp_onto_reference(warp: &Warp, seq: &Rows, reference_len: usize) -> Rows {
    let width = seq.width();
    let mut sums = vec![vec![0.0; width]; reference_len];
    let mut counts = vec![0usize; reference_len];
    for &(i, j) in &warp.path {
        counts[i] += 1;
        for (s, v) in sums[i].iter_mut().zip(&seq[j]) {
            *s += v;
        }
    }
    for (s, c) in sums.iter_mut().zip(&counts) {
        let c = (*c).max(1) as f64;
        s.iter_mut().for_each(|x| *x /= c);
    }
    sums.iter().collect()
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn col(xs: &[f64]) -> Rows {
        xs.iter().map(|x| [*x]).collect()
    }

    #[test]
    fn resample_interpolates_linearly_and_keeps_ends() {
        let out = resample(&[0.0, 1.0, 3.0], &col(&[0.0, 10.0, 30.0]), 4);
        assert_eq!(out, col(&[0.0, 10.0, 20.0, 30.0]));
    }

    #[test]
    fn dtw_of_identical_sequences_is_diagonal_with_zero_cost() {
        let a = col(&[0.0, 1.0, 2.0, 3.0]);
        let w = dtw(&a, &a, None);
        assert_eq!(w.cost, 0.0);
        assert_eq!(w.path, vec![(0, 0), (1, 1), (2, 2), (3, 3)]);
    }

    #[test]
    fn dtw_matches_a_hand_computed_case() {
        // r = [0, 1, 2], s = [0, 0, 1, 2]: the repeated 0 maps onto r_0, total cost 0.
        let w = dtw(&col(&[0.0, 1.0, 2.0]), &col(&[0.0, 0.0, 1.0, 2.0]), None);
        assert_eq!(w.cost, 0.0);
        assert_eq!(w.path, vec![(0, 0), (0, 1), (1, 2), (2, 3)]);
        // r = [0, 2], s = [1]: both reference samples match s_0, cost |0-1| + |2-1| = 2.
        let w = dtw(&col(&[0.0, 2.0]), &col(&[1.0]), None);
        assert_eq!(w.cost, 2.0);
    }

    #[test]
    fn band_limits_the_warp_but_always_finds_a_path() {
        let r = col(&[0.0, 0.0, 0.0, 0.0, 5.0]);
        let s = col(&[0.0, 5.0, 5.0, 5.0, 5.0]);
        let free = dtw(&r, &s, None);
        let banded = dtw(&r, &s, Some(1));
        assert!(banded.cost >= free.cost);
        assert!(banded.path.iter().all(|(i, j)| i.abs_diff(*j) <= 1));
        let short = dtw(&col(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]), &col(&[0.0, 5.0]), Some(0));
        assert!(short.cost.is_finite());
    }

    #[test]
    fn warping_recovers_a_time_shifted_signal() {
        let r: Vec<f64> = (0..50).map(|k| (f64::from(k) / 49.0 * 3.0).sin()).collect();
        let s: Vec<f64> = (0..50).map(|k| ((f64::from(k) / 49.0).powf(1.5) * 3.0).sin()).collect();
        let w = dtw(&col(&r), &col(&s), None);
        let on_ref = warp_onto_reference(&w, &col(&s), r.len());
        let err: f64 = on_ref.iter().zip(&r).map(|(a, b)| (a[0] - b).abs()).fold(0.0, f64::max);
        let before: f64 = s.iter().zip(&r).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < before / 3.0, "after {err}, before {before}");
    }
}
