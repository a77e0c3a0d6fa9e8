//! Particle swarm optimization (minimizing), as a resumable state machine: the caller evaluates each iteration's
//! positions however it likes (in parallel, from a memo, by an external program) and hands the values back. Pure:
//! no IO, no threads; the whole state serializes, so a checkpoint is the state's bytes.
//!
//! Update (Kennedy & Eberhart 1995; constants of SPSO-2011, Clerc 2012, "Standard Particle Swarm Optimisation"):
//! v ← w·v + c1·r1∘(p − x) + c2·r2∘(g − x), x ← x + v, with r1, r2 ~ U(0, 1) per particle and dimension, p the
//! particle's best position and g its guide: the swarm's best (global topology) or the best of itself and its two
//! neighbours (ring). Defaults w = 1/(2 ln 2) ≈ 0.7213, c1 = c2 = 0.5 + ln 2 ≈ 1.1931. Initialization as SPSO-2011:
//! x ~ U(lb, ub), v ~ U(lb − x, ub − x), except that a given start is particle 0's position.
//!
//! Every particle draws from its own random stream (the seed's stream advanced by `jump()` once per particle), and
//! the particles are updated in index order, so the result depends only on the seed and the values returned, not
//! on how many threads computed them.

use rand::RngExt;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// SPSO-2011 inertia weight 1/(2 ln 2).
pub const SPSO_INERTIA: f64 = 0.721_347_520_444_481_7;
/// SPSO-2011 acceleration coefficient 0.5 + ln 2 (cognitive and social alike).
pub const SPSO_ACCELERATION: f64 = 1.193_147_180_559_945_3;

/// Who guides a particle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum Topology {
    /// The best position any particle has found.
    #[default]
    Global,
    /// The best of the particle and its two neighbours by index (a ring; slower to converge, less often trapped).
    Ring,
}

/// What happens to a particle that leaves the box [lb, ub] in some dimension.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum Boundary {
    /// Position clamped to the wall, velocity reversed and halved in that dimension (v ← −0.5 v; SPSO-2011).
    #[default]
    ClampReflect,
    /// Position clamped, velocity kept (argmin's behaviour: particles pile up on the walls).
    Clamp,
    /// Position clamped, velocity set to zero in that dimension.
    ClampStop,
    /// Position mirrored back into the box at the wall, velocity reversed.
    Reflect,
    /// Position wrapped around to the other side (pyswarms' default; meaningful for angles only).
    Periodic,
    /// Position drawn anew, uniformly in that dimension's range; velocity kept.
    Random,
}

/// Swarm settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    pub particles: usize,
    pub inertia: f64,
    pub cognitive: f64,
    pub social: f64,
    pub topology: Topology,
    pub boundary: Boundary,
    /// Largest |v| per dimension as a fraction of that dimension's range (`None`: no clamp).
    pub velocity_clamp: Option<f64>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            particles: 30,
            inertia: SPSO_INERTIA,
            cognitive: SPSO_ACCELERATION,
            social: SPSO_ACCELERATION,
            topology: Topology::Global,
            boundary: Boundary::ClampReflect,
            velocity_clamp: None,
        }
    }
}

/// When to stop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stop {
    /// Largest number of evaluations, spent in whole iterations (the initial swarm is iteration 0).
    pub max_evaluations: usize,
    /// Stop when the best value has not improved by more than `tol` over this many iterations.
    pub patience: Option<usize>,
    pub tol: f64,
    /// Stop once the best value is at or below this.
    pub target: Option<f64>,
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    Budget,
    Stall,
    Target,
}

/// What one iteration left: the best so far and the mean and count of this iteration's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    pub iteration: usize,
    /// Best value found so far (+∞ while nothing has succeeded).
    pub best: f64,
    /// Mean of this iteration's finite values (`None` when every evaluation failed).
    pub mean: Option<f64>,
    pub failed: usize,
}

/// The swarm and its bookkeeping: everything a resumed run needs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Swarm {
    pub settings: Settings,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub x: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
    best_x: Vec<Vec<f64>>,
    best_f: Vec<f64>,
    rngs: Vec<Xoshiro256PlusPlus>,
    /// Iterations observed so far.
    pub iteration: usize,
    pub trace: Vec<IterationRecord>,
    /// Iterations since the best last improved by more than `tol`.
    stall: usize,
    stall_ref: f64,
}

impl Swarm {
    /// A swarm in the box [lower, upper], particle 0 at `start` when given (clamped into the box).
    pub fn new(settings: Settings, lower: Vec<f64>, upper: Vec<f64>, start: Option<&[f64]>, seed: u64) -> Self {
        assert_eq!(lower.len(), upper.len(), "one lower and one upper bound per dimension");
        assert!(settings.particles >= 1, "at least one particle");
        let mut stream = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut rngs = Vec::with_capacity(settings.particles);
        for _ in 0..settings.particles {
            rngs.push(stream.clone());
            stream.jump();
        }
        let dims = lower.len();
        let mut x = Vec::with_capacity(settings.particles);
        let mut v = Vec::with_capacity(settings.particles);
        for (i, rng) in rngs.iter_mut().enumerate() {
            let xi: Vec<f64> = match start {
                Some(s) if i == 0 => {
                    s.iter().zip(lower.iter().zip(&upper)).map(|(s, (l, u))| s.clamp(*l, *u)).collect()
                }
                _ => (0..dims).map(|d| uniform(rng, lower[d], upper[d])).collect(),
            };
            let vi: Vec<f64> = (0..dims).map(|d| uniform(rng, lower[d] - xi[d], upper[d] - xi[d])).collect();
            x.push(xi);
            v.push(vi);
        }
        let n = settings.particles;
        let mut swarm = Self {
            settings,
            lower,
            upper,
            best_x: x.clone(),
            x,
            v,
            best_f: vec![f64::INFINITY; n],
            rngs,
            iteration: 0,
            trace: Vec::new(),
            stall: 0,
            stall_ref: f64::INFINITY,
        };
        swarm.clamp_velocities();
        swarm
    }

    /// Dimensions of the search space.
    pub fn dims(&self) -> usize {
        self.lower.len()
    }

    /// The best position found and its value (+∞ before any success).
    pub fn best(&self) -> (&[f64], f64) {
        let i = argmin(&self.best_f, 0..self.best_f.len());
        (&self.best_x[i], self.best_f[i])
    }

    /// Takes the values of the current positions (+∞ or NaN for a failed evaluation, which never becomes a best),
    /// records the iteration and says whether to stop; otherwise moves the swarm to the next positions.
    pub fn observe(&mut self, values: &[f64], stop: &Stop) -> Option<StopReason> {
        assert_eq!(values.len(), self.x.len(), "one value per particle");
        let mut failed = 0;
        let (mut sum, mut count) = (0.0, 0usize);
        for (i, &f) in values.iter().enumerate() {
            if f.is_finite() {
                sum += f;
                count += 1;
                if f < self.best_f[i] {
                    self.best_f[i] = f;
                    self.best_x[i].clone_from(&self.x[i]);
                }
            } else {
                failed += 1;
            }
        }
        let best = self.best().1;
        self.trace.push(IterationRecord {
            iteration: self.iteration,
            best,
            mean: (count > 0).then(|| sum / count as f64),
            failed,
        });
        if self.stall_ref - best > stop.tol {
            self.stall_ref = best;
            self.stall = 0;
        } else {
            self.stall += 1;
        }
        self.iteration += 1;
        let reason = if stop.target.is_some_and(|t| best <= t) {
            Some(StopReason::Target)
        } else if stop.patience.is_some_and(|p| self.stall >= p) {
            Some(StopReason::Stall)
        } else if (self.iteration + 1) * self.settings.particles > stop.max_evaluations {
            Some(StopReason::Budget)
        } else {
            None
        };
        if reason.is_none() {
            self.advance();
        }
        reason
    }

    fn advance(&mut self) {
        let s = self.settings.clone();
        let n = self.x.len();
        let guides: Vec<usize> = (0..n)
            .map(|i| match s.topology {
                Topology::Global => argmin(&self.best_f, 0..n),
                Topology::Ring => {
                    let nb = [(i + n - 1) % n, i, (i + 1) % n];
                    nb.into_iter()
                        .min_by(|&a, &b| self.best_f[a].total_cmp(&self.best_f[b]).then(a.cmp(&b)))
                        .unwrap_or(i)
                }
            })
            .collect();
        for (i, &g) in guides.iter().enumerate() {
            let rng = &mut self.rngs[i];
            for d in 0..self.lower.len() {
                let (r1, r2): (f64, f64) = (rng.random(), rng.random());
                let x = self.x[i][d];
                self.v[i][d] = s.inertia * self.v[i][d]
                    + s.cognitive * r1 * (self.best_x[i][d] - x)
                    + s.social * r2 * (self.best_x[g][d] - x);
            }
        }
        self.clamp_velocities();
        for i in 0..n {
            for d in 0..self.lower.len() {
                let (lo, hi) = (self.lower[d], self.upper[d]);
                let mut x = self.x[i][d] + self.v[i][d];
                let mut v = self.v[i][d];
                if !(lo..=hi).contains(&x) {
                    match s.boundary {
                        Boundary::ClampReflect => {
                            x = x.clamp(lo, hi);
                            v *= -0.5;
                        }
                        Boundary::Clamp => x = x.clamp(lo, hi),
                        Boundary::ClampStop => {
                            x = x.clamp(lo, hi);
                            v = 0.0;
                        }
                        Boundary::Reflect => {
                            x = reflect(x, lo, hi);
                            v = -v;
                        }
                        Boundary::Periodic => x = wrap(x, lo, hi),
                        Boundary::Random => x = uniform(&mut self.rngs[i], lo, hi),
                    }
                }
                self.x[i][d] = x;
                self.v[i][d] = v;
            }
        }
    }

    fn clamp_velocities(&mut self) {
        let Some(f) = self.settings.velocity_clamp else { return };
        for v in &mut self.v {
            for (d, v) in v.iter_mut().enumerate() {
                let m = f * (self.upper[d] - self.lower[d]);
                *v = v.clamp(-m, m);
            }
        }
    }
}

fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    let r: f64 = rng.random();
    lo + r * (hi - lo)
}

/// Index of the smallest value (the lowest index on ties; NaN counts as largest).
fn argmin(f: &[f64], range: std::ops::Range<usize>) -> usize {
    let key = |v: f64| if v.is_nan() { f64::INFINITY } else { v };
    range.min_by(|&a, &b| key(f[a]).total_cmp(&key(f[b])).then(a.cmp(&b))).unwrap_or(0)
}

/// Mirrors `x` into [lo, hi] at the walls (repeatedly, for a step longer than the box).
fn reflect(x: f64, lo: f64, hi: f64) -> f64 {
    let w = hi - lo;
    if w <= 0.0 {
        return lo;
    }
    let m = (x - lo).rem_euclid(2.0 * w);
    if m <= w { lo + m } else { hi - (m - w) }
}

/// Wraps `x` into [lo, hi).
fn wrap(x: f64, lo: f64, hi: f64) -> f64 {
    let w = hi - lo;
    if w <= 0.0 { lo } else { lo + (x - lo).rem_euclid(w) }
}

/// Standard test functions (minimum 0), any dimension.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Benchmark {
    /// Σ x² (minimum at 0).
    Sphere,
    /// 10 n + Σ (x² − 10 cos 2πx) (minimum at 0; usual box ±5.12).
    Rastrigin,
    /// Σ 100 (x_{i+1} − x_i²)² + (1 − x_i)² (minimum at 1).
    Rosenbrock,
    /// −20 exp(−0.2 √(Σx²/n)) − exp(Σ cos 2πx / n) + 20 + e (minimum at 0; usual box ±32.768).
    Ackley,
}

impl Benchmark {
    pub fn eval(self, x: &[f64]) -> f64 {
        use std::f64::consts::{E, TAU};
        let n = x.len() as f64;
        match self {
            Self::Sphere => x.iter().map(|v| v * v).sum(),
            Self::Rastrigin => 10.0 * n + x.iter().map(|v| v * v - 10.0 * (TAU * v).cos()).sum::<f64>(),
            Self::Rosenbrock => x.windows(2).map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2)).sum(),
            Self::Ackley => {
                let s2 = x.iter().map(|v| v * v).sum::<f64>() / n;
                let sc = x.iter().map(|v| (TAU * v).cos()).sum::<f64>() / n;
                -20.0 * (-0.2 * s2.sqrt()).exp() - sc.exp() + 20.0 + E
            }
        }
    }

    /// Where the minimum 0 lies.
    pub fn minimizer(self, dims: usize) -> Vec<f64> {
        vec![if self == Self::Rosenbrock { 1.0 } else { 0.0 }; dims]
    }
}

#[cfg(test)]
mod tests;
