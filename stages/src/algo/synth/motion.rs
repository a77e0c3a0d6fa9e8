//! Motion primitives shared by both tasks: the minimum-jerk profile, tapers, seeded noise and sampling.

use super::{PI, Rect, RngExt, Xoshiro256PlusPlus};

/// Nominal goal x of the obstacle task (workspace units).
pub(super) const GOAL_X: f64 = 1.0;
/// Smallest x gap between the bar top and the start / goal regions.
pub(super) const TOP_X_MARGIN: f64 = 0.05;
/// Rejection-sampling attempts for the file / bin pair before keeping the
/// best-separated candidate seen.
pub(super) const MAX_PLACEMENT_ATTEMPTS: usize = 1000;

/// Minimum-jerk position profile (Flash & Hogan 1985), `τ` clamped to [0, 1].
pub(super) fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// Smooth window `sin²(πτ)`: zero value and slope at `τ = 0` and `τ = 1`.
pub(super) fn taper(tau: f64) -> f64 {
    let s = (PI * tau.clamp(0.0, 1.0)).sin();
    s * s
}

/// One standard-normal draw by the Box–Muller transform.
pub(super) fn gaussian(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1], so the log is finite
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// Uniform draw in `[lo, hi]` (a single value when `lo == hi`).
pub(super) fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + rng.random::<f64>() * (hi - lo)
}

pub(super) fn uniform_in(rng: &mut Xoshiro256PlusPlus, r: &Rect) -> [f64; 2] {
    let x = uniform(rng, r.x_min, r.x_max);
    let y = uniform(rng, r.y_min, r.y_max);
    [x, y]
}

pub(super) fn random_sign(rng: &mut Xoshiro256PlusPlus) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}

pub(super) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Number of sample intervals covering `secs` (at least one).
pub(super) fn intervals(secs: f64, rate_hz: f64) -> usize {
    ((secs * rate_hz).round() as usize).max(1)
}

/// Duration scaled by a random factor in `[1 − jitter, 1 + jitter]`.
pub(super) fn jittered(rng: &mut Xoshiro256PlusPlus, secs: f64, jitter: f64) -> f64 {
    secs * uniform(rng, 1.0 - jitter, 1.0 + jitter)
}

/// `n` samples of unit-variance Gaussian noise low-pass filtered with a
/// Gaussian kernel of standard deviation `sigma_samples` (in samples). The
/// white sequence is padded so every output is a full convolution.
pub(super) fn smooth_noise(rng: &mut Xoshiro256PlusPlus, n: usize, sigma_samples: f64) -> Vec<f64> {
    let half = (3.0 * sigma_samples).ceil() as usize;
    let mut kernel: Vec<f64> = (0..=2 * half)
        .map(|j| {
            let d = j as f64 - half as f64;
            if sigma_samples > 0.0 {
                (-0.5 * d * d / (sigma_samples * sigma_samples)).exp()
            } else {
                f64::from(u8::from(j == half))
            }
        })
        .collect();
    // Normalise so the filtered unit-variance white noise keeps unit variance.
    let norm = kernel.iter().map(|w| w * w).sum::<f64>().sqrt();
    if norm > 0.0 {
        for w in &mut kernel {
            *w /= norm;
        }
    }
    let white: Vec<f64> = (0..n + 2 * half).map(|_| gaussian(rng)).collect();
    white.windows(kernel.len()).map(|win| win.iter().zip(&kernel).map(|(a, b)| a * b).sum()).collect()
}

/// Two independent smooth noise channels (x, y) of length `n`.
pub(super) fn smooth_noise_2d(
    rng: &mut Xoshiro256PlusPlus,
    n: usize,
    smoothing_secs: f64,
    rate_hz: f64,
) -> (Vec<f64>, Vec<f64>) {
    let sigma = smoothing_secs * rate_hz;
    let nx = smooth_noise(rng, n, sigma);
    let ny = smooth_noise(rng, n, sigma);
    (nx, ny)
}

/// Point at phase `tau` of a minimum-jerk move from `a` to `b` with a lateral
/// bump `bump · 4s(1 − s)` perpendicular to the line (`bump` in workspace
/// units, positive to the left of the travel direction).
pub(super) fn curved_segment(a: [f64; 2], b: [f64; 2], bump: f64, tau: f64) -> [f64; 2] {
    if tau >= 1.0 {
        return b;
    }
    let s = min_jerk(tau);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = dx.hypot(dy);
    let (nx, ny) = if len > 0.0 { (-dy / len, dx / len) } else { (0.0, 0.0) };
    let lateral = bump * 4.0 * s * (1.0 - s);
    [a[0] + s * dx + lateral * nx, a[1] + s * dy + lateral * ny]
}
