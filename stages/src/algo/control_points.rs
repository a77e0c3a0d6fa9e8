//! Control points of a latent trajectory, where it changes direction, and the way back: a shape-preserving
//! interpolation between them. Pure: no IO.
//!
//! **Criterion.** Coordinate k turns at sample i when its velocity changes sign there *and* the turn is confirmed:
//! ξ_k moves at least h_k = `prominence` × (max ξ_k − min ξ_k) away from ξ_k(i) before it passes ξ_k(i) again (a
//! zigzag filter with threshold h_k, so measurement noise smaller than h_k makes no turns). The first turn must also
//! lie at least h_k from the first sample. Where the motion starts and stops also counts: the last sample before any
//! coordinate has moved more than h_k from its first value, and the first sample after which every coordinate stays
//! within h_k of its last value (the ends of a rest). The turns of every coordinate are merged in time order; a turn closer
//! than `min_separation_secs` to the point kept before it, or to the last sample, is dropped. The first and the
//! last sample are always control points.
//!
//! **Interpolation.** Each latent coordinate is interpolated between control points by a piecewise cubic Hermite
//! curve with Fritsch–Carlson slopes (PCHIP; Fritsch & Carlson 1980, "Monotone piecewise cubic interpolation",
//! SIAM J. Numer. Anal. 17(2); end slopes by the three-point shape-preserving rule). Between two control points
//! the curve is monotone and stays within their values: it never overshoots in latent space. Joint values come from
//! the inverse PCA map and are then clamped to the robot's limits, since a linear map of bounded latent values can
//! still leave a joint's range.

/// Indices (ascending) of the control points of `latent` (one row per sample, one column per coordinate) sampled at
/// `time_secs`.
pub fn select(latent: &[Vec<f64>], time_secs: &[f64], prominence: f64, min_separation_secs: f64) -> Vec<usize> {
    let n = latent.len();
    assert_eq!(n, time_secs.len(), "one time per latent sample");
    if n < 2 {
        return (0..n).collect();
    }
    let dims = latent[0].len();
    let mut turns: Vec<usize> = Vec::new();
    let last = n - 1;
    // The rests at either end: the last sample before any coordinate has left its start by more than h_k, and
    // the first after which every coordinate stays within h_k of its end.
    let (mut leave, mut arrive) = (last, 0);
    for k in 0..dims {
        let x: Vec<f64> = latent.iter().map(|r| r[k]).collect();
        let (lo, hi) = x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let h = prominence * (hi - lo);
        if h > 0.0 {
            turns.extend(zigzag(&x, h));
            if let Some(i) = x.iter().position(|v| (v - x[0]).abs() > h) {
                leave = leave.min(i.saturating_sub(1));
            }
            if let Some(i) = x.iter().rposition(|v| (v - x[last]).abs() > h) {
                arrive = arrive.max(i + 1);
            }
        }
    }
    turns.push(leave);
    turns.push(arrive);
    turns.sort_unstable();
    turns.dedup();
    let mut kept = vec![0];
    for i in turns {
        let prev = kept[kept.len() - 1];
        if i == 0 || i >= last {
            continue;
        }
        if time_secs[i] - time_secs[prev] >= min_separation_secs
            && time_secs[last] - time_secs[i] >= min_separation_secs
        {
            kept.push(i);
        }
    }
    kept.push(last);
    kept
}

/// The confirmed turning points of one signal with hysteresis `h` > 0.
pub fn zigzag(x: &[f64], h: f64) -> Vec<usize> {
    let mut out = Vec::new();
    let Some(&x0) = x.first() else { return out };
    // +1: rising, tracking the highest sample since the last turn; −1: falling; 0: not yet moved by h.
    let mut dir = 0i8;
    let mut ext = 0usize;
    for (i, &v) in x.iter().enumerate().skip(1) {
        match dir {
            0 => {
                if v - x0 >= h {
                    dir = 1;
                    ext = (0..=i).max_by(|&a, &b| x[a].total_cmp(&x[b]).then(b.cmp(&a))).unwrap_or(i);
                } else if x0 - v >= h {
                    dir = -1;
                    ext = (0..=i).min_by(|&a, &b| x[a].total_cmp(&x[b]).then(a.cmp(&b))).unwrap_or(i);
                }
            }
            1 => {
                if v > x[ext] {
                    ext = i;
                } else if x[ext] - v >= h {
                    out.push(ext);
                    dir = -1;
                    ext = i;
                }
            }
            _ => {
                if v < x[ext] {
                    ext = i;
                } else if v - x[ext] >= h {
                    out.push(ext);
                    dir = 1;
                    ext = i;
                }
            }
        }
    }
    out
}

/// A PCHIP curve through (t_i, y_i), t strictly increasing.
pub struct Pchip {
    t: Vec<f64>,
    y: Vec<f64>,
    slope: Vec<f64>,
}

impl Pchip {
    pub fn new(t: &[f64], y: &[f64]) -> Self {
        assert!(t.len() == y.len() && !t.is_empty(), "one value per knot, at least one knot");
        assert!(t.windows(2).all(|w| w[1] > w[0]), "knot times strictly increase");
        let n = t.len();
        if n == 1 {
            return Self { t: t.to_vec(), y: y.to_vec(), slope: vec![0.0] };
        }
        let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
        let mut m = vec![0.0; n];
        if n == 2 {
            m = vec![d[0], d[0]];
        } else {
            for i in 1..n - 1 {
                if d[i - 1] * d[i] > 0.0 {
                    let w1 = 2.0 * h[i] + h[i - 1];
                    let w2 = h[i] + 2.0 * h[i - 1];
                    m[i] = (w1 + w2) / (w1 / d[i - 1] + w2 / d[i]);
                }
            }
            m[0] = end_slope(h[0], h[1], d[0], d[1]);
            m[n - 1] = end_slope(h[n - 2], h[n - 3], d[n - 2], d[n - 3]);
        }
        Self { t: t.to_vec(), y: y.to_vec(), slope: m }
    }

    /// The curve at `t` (held at the end values outside the knots).
    pub fn at(&self, t: f64) -> f64 {
        let n = self.t.len();
        if n == 1 || t <= self.t[0] {
            return self.y[0];
        }
        if t >= self.t[n - 1] {
            return self.y[n - 1];
        }
        let i = self.t.partition_point(|&k| k <= t) - 1;
        let h = self.t[i + 1] - self.t[i];
        let s = (t - self.t[i]) / h;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        h00 * self.y[i] + h10 * h * self.slope[i] + h01 * self.y[i + 1] + h11 * h * self.slope[i + 1]
    }
}

/// The three-point end slope, kept from overshooting (as in Moler, "Numerical Computing with MATLAB", §3.6).
fn end_slope(h0: f64, h1: f64, d0: f64, d1: f64) -> f64 {
    let m = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if m.signum() != d0.signum() || d0 == 0.0 {
        0.0
    } else if d0.signum() != d1.signum() && m.abs() > 3.0 * d0.abs() {
        3.0 * d0
    } else {
        m
    }
}

/// Every latent coordinate interpolated at `times` from control points at `knot_times` with values `knots`
/// (one row per control point).
pub fn interpolate(knot_times: &[f64], knots: &[Vec<f64>], times: &[f64]) -> Vec<Vec<f64>> {
    let dims = knots.first().map_or(0, Vec::len);
    let curves: Vec<Pchip> =
        (0..dims).map(|k| Pchip::new(knot_times, &knots.iter().map(|r| r[k]).collect::<Vec<_>>())).collect();
    times.iter().map(|&t| curves.iter().map(|c| c.at(t)).collect()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;
    use std::f64::consts::PI;

    #[test]
    fn turning_points_of_a_noisy_sine_are_its_extrema() {
        // sin(2π t) over two periods: extrema at t = 0.25, 0.75, 1.25, 1.75. Noise of ±2 % makes many sign changes
        // of the raw velocity, none of them confirmed at a 10 % prominence.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let t: Vec<f64> = (0..=400).map(|i| f64::from(i) / 200.0).collect();
        let x: Vec<Vec<f64>> = t.iter().map(|&t| vec![(2.0 * PI * t).sin() + rng.random_range(-0.02..0.02)]).collect();
        let picked = select(&x, &t, 0.1, 0.05);
        assert_eq!(picked.len(), 6, "{picked:?}");
        assert_eq!((picked[0], picked[5]), (0, 400));
        for (i, want) in picked[1..5].iter().zip([0.25, 0.75, 1.25, 1.75]) {
            assert!((t[*i] - want).abs() < 0.03, "{} vs {want}", t[*i]);
        }
        // Without hysteresis, noise makes turns everywhere.
        assert!(zigzag(&x.iter().map(|r| r[0]).collect::<Vec<_>>(), 1e-9).len() > 50);
    }

    #[test]
    fn separation_merges_turns_and_coordinates_are_merged() {
        // Coordinate 0 turns at t = 1 (a peak), coordinate 1 at t = 1.05 and t = 2 (a trough then a peak).
        let t: Vec<f64> = (0..=300).map(|i| f64::from(i) / 100.0).collect();
        let x: Vec<Vec<f64>> = t.iter().map(|&t| vec![-(t - 1.0).powi(2), -((t - 1.05) * PI / 0.95).cos()]).collect();
        let picked: Vec<f64> = select(&x, &t, 0.05, 0.2).iter().map(|&i| t[i]).collect();
        assert_eq!(picked.len(), 4, "{picked:?}");
        assert!((picked[1] - 1.0).abs() < 0.011 && (picked[2] - 2.0).abs() < 0.011, "{picked:?}");
        // Closer points are kept: 0.1 (coordinate 0 leaves its start), 1.05 and 2.95 (coordinate 1 settles).
        let close: Vec<f64> = select(&x, &t, 0.05, 0.01).iter().map(|&i| t[i]).collect();
        assert_eq!(close, [0.0, 0.1, 1.0, 1.05, 2.0, 2.95, 3.0]);
        // A constant coordinate has no turns; a ramp has none either, only where it is h from its ends (5 % of 3).
        let flat: Vec<Vec<f64>> = t.iter().map(|&t| vec![1.0, t]).collect();
        assert_eq!(select(&flat, &t, 0.05, 0.1), [0, 15, 285, 300]);
        // Rests before and after a move: their ends are control points, so the rebuilt motion waits as the demo did.
        let rest: Vec<Vec<f64>> = t.iter().map(|&t| vec![min_jerk_like(((t - 1.0) / 1.0).clamp(0.0, 1.0))]).collect();
        let picked: Vec<f64> = select(&rest, &t, 0.05, 0.1).iter().map(|&i| t[i]).collect();
        assert_eq!(picked.len(), 4, "{picked:?}");
        assert!(picked[1] > 1.0 && picked[1] < 1.3 && picked[2] > 1.7 && picked[2] < 2.0, "{picked:?}");
        let back = interpolate(
            &picked,
            &picked.iter().map(|&t| vec![min_jerk_like(((t - 1.0) / 1.0).clamp(0.0, 1.0))]).collect::<Vec<_>>(),
            &t,
        );
        let worst = back.iter().zip(&rest).map(|(a, b)| (a[0] - b[0]).abs()).fold(0.0, f64::max);
        assert!(worst < 0.06, "{worst}");
    }

    fn min_jerk_like(s: f64) -> f64 {
        s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    }

    #[test]
    fn pchip_interpolates_preserves_shape_and_reproduces_lines() {
        let t = [0.0, 1.0, 1.5, 3.0, 4.0];
        let y = [0.0, 2.0, 2.1, -1.0, -1.0];
        let p = Pchip::new(&t, &y);
        for (a, b) in t.iter().zip(&y) {
            assert!((p.at(*a) - b).abs() < 1e-14);
        }
        // Between knots the curve stays within the knots' values and is monotone.
        for w in 0..4 {
            let (lo, hi) = (y[w].min(y[w + 1]), y[w].max(y[w + 1]));
            let mut prev = p.at(t[w]);
            for s in 1..=100 {
                let v = p.at(t[w] + (t[w + 1] - t[w]) * f64::from(s) / 100.0);
                assert!(v >= lo - 1e-12 && v <= hi + 1e-12, "segment {w}: {v} outside [{lo}, {hi}]");
                assert!((v - prev) * (y[w + 1] - y[w]) >= -1e-12, "segment {w} is not monotone");
                prev = v;
            }
        }
        // A line is reproduced exactly (all slopes equal the line's).
        let line = Pchip::new(&t, &t.map(|t| 3.0 * t - 1.0));
        for s in 0..=80 {
            let x = f64::from(s) / 20.0;
            assert!((line.at(x) - (3.0 * x - 1.0)).abs() < 1e-12);
        }
        // The derivative matches a central difference of the curve at a knot (C¹).
        let e = 1e-6;
        let left = (p.at(1.0) - p.at(1.0 - e)) / e;
        let right = (p.at(1.0 + e) - p.at(1.0)) / e;
        assert!((left - right).abs() < 1e-4, "{left} {right}");
    }
}
