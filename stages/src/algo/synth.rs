//! Seeded, deterministic generator of human-like 2-D demonstrations (a mouse
//! pick-and-place task and an obstacle-crossing task); pure computation that
//! must not do any IO, read clocks or use global randomness.
//!
//! Both tasks build their motion from the minimum-jerk position profile
//! `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` (Flash & Hogan 1985, "The coordination of arm
//! movements: an experimentally confirmed mathematical model", J. Neurosci.
//! 5(7)), which has zero velocity and acceleration at both ends. Human-like
//! variation comes from random positions, durations, a lateral bump on each
//! straight segment and low-pass filtered Gaussian noise that is tapered to
//! zero wherever the demonstration must hit a target exactly.
//!
//! The same parameters and seed always give bit-identical output. Demo `i`
//! draws from its own generator, seeded from a master generator, so asking for
//! more demos leaves the earlier ones unchanged.

use std::f64::consts::PI;
use std::fmt::Write as _;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// One synthetic demonstration, sampled at a constant rate.
///
/// All vectors have one entry per sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SynthDemo {
    /// Sample times in seconds, starting at 0 and spaced `1 / sample_rate_hz`.
    pub time_secs: Vec<f64>,
    /// End-effector (pointer) position per sample, in workspace units.
    pub ee: Vec<[f64; 2]>,
    /// Object name and its position per sample (workspace units), in the
    /// order fixed by the task (sorted by name).
    pub objects: Vec<(String, Vec<[f64; 2]>)>,
}

/// Axis-aligned rectangle used as a sampling region (workspace units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Rect {
    /// Smallest x, workspace units.
    pub x_min: f64,
    /// Largest x, workspace units (must be ≥ `x_min`).
    pub x_max: f64,
    /// Smallest y, workspace units.
    pub y_min: f64,
    /// Largest y, workspace units (must be ≥ `y_min`).
    pub y_max: f64,
}

impl Rect {
    /// Rectangle `[x_min, x_max] × [y_min, y_max]`.
    pub const fn new(x_min: f64, x_max: f64, y_min: f64, y_max: f64) -> Self {
        Self { x_min, x_max, y_min, y_max }
    }
}

/// Parameters of the mouse pick-and-place task.
///
/// A pointer starts in `start_region`, moves to the file (drawn in
/// `file_region`), pauses to grasp it, then carries it to the bin (drawn in
/// `bin_region`). Positions are in arbitrary workspace units (think metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MouseParams {
    /// Number of demonstrations to generate (count, ≥ 1). Default 10.
    pub demos: usize,
    /// Sample rate in hertz, in (0, 10000]. Default 100.
    pub sample_rate_hz: f64,
    /// Standard deviation of the smooth positional noise before tapering, in
    /// workspace units, in [0, 0.1]. Default 0.003.
    pub noise: f64,
    /// Width (standard deviation) of the Gaussian low-pass kernel applied to
    /// the noise, in seconds, in (0, 10]. Default 0.08.
    pub noise_smoothing_secs: f64,
    /// Region the pointer starts in (workspace units). Default [0, 0.3] × [0, 1].
    pub start_region: Rect,
    /// Region the file is drawn in (workspace units). Default [0.35, 0.65] × [0, 1].
    pub file_region: Rect,
    /// Region the bin is drawn in (workspace units). Default [0.7, 1] × [0, 1].
    pub bin_region: Rect,
    /// Smallest allowed distance between file and bin, in workspace units,
    /// ≥ 0; enforced by rejection sampling. Default 0.15.
    pub min_file_bin_distance: f64,
    /// Nominal duration of the start → file movement, seconds, in (0, 60].
    /// Default 1.0.
    pub reach_secs: f64,
    /// Nominal grasp pause at the file, seconds, in [0, 60]. Default 0.3.
    pub dwell_secs: f64,
    /// Nominal duration of the file → bin movement, seconds, in (0, 60].
    /// Default 1.2.
    pub carry_secs: f64,
    /// Relative jitter of each duration (dimensionless, in [0, 0.5)): every
    /// duration is scaled by a factor uniform in `[1 − j, 1 + j]`. Default 0.2.
    pub duration_jitter: f64,
    /// Largest lateral deviation of a segment from its straight line, as a
    /// fraction of the segment length (dimensionless, in [0, 0.5]); the actual
    /// deviation is uniform in `[0, curvature]` with random sign. Default 0.1.
    pub curvature: f64,
}

impl Default for MouseParams {
    fn default() -> Self {
        Self {
            demos: 10,
            sample_rate_hz: 100.0,
            noise: 0.003,
            noise_smoothing_secs: 0.08,
            start_region: Rect::new(0.0, 0.3, 0.0, 1.0),
            file_region: Rect::new(0.35, 0.65, 0.0, 1.0),
            bin_region: Rect::new(0.7, 1.0, 0.0, 1.0),
            min_file_bin_distance: 0.15,
            reach_secs: 1.0,
            dwell_secs: 0.3,
            carry_secs: 1.2,
            duration_jitter: 0.2,
            curvature: 0.1,
        }
    }
}

/// Parameters of the obstacle-crossing task.
///
/// A point moves from a start near `(0, 0)` to a goal near `(1, 0)` over a bar
/// standing on the ground line `y = 0` at `x = obstacle_x`. The bar has length
/// `height` and is rotated by `tilt` around its base, so its top is
/// `(obstacle_x − height·sin tilt, height·cos tilt)`. Workspace units are
/// arbitrary (think metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ObstacleParams {
    /// Number of demonstrations to generate (count, ≥ 1). Default 10.
    pub demos: usize,
    /// Length of the bar from base to top, workspace units, in (0, 2].
    /// Default 0.3.
    pub height: f64,
    /// Rotation of the bar around its base, radians, `|tilt| < π/3`;
    /// positive leans the top towards the start (−x). Default 0.
    pub tilt: f64,
    /// x of the bar base on the ground line, workspace units. Default 0.5.
    pub obstacle_x: f64,
    /// Sample rate in hertz, in (0, 10000]. Default 100.
    pub sample_rate_hz: f64,
    /// Standard deviation of the smooth positional noise before tapering, in
    /// workspace units, in [0, clearance / 4]. Default 0.003.
    pub noise: f64,
    /// Width (standard deviation) of the Gaussian low-pass kernel applied to
    /// the noise, in seconds, in (0, 10]. Default 0.08.
    pub noise_smoothing_secs: f64,
    /// Start variation, workspace units, in [0, 0.1]: x uniform in
    /// `[−j, j]`, y uniform in `[0, j]` (the start stays on or above ground).
    /// Default 0.03.
    pub start_jitter: f64,
    /// Goal variation around `(1, 0)`, workspace units, in [0, 0.1]: x uniform
    /// in `[1 − j, 1 + j]`, y uniform in `[0, j]`. Default 0.03.
    pub goal_jitter: f64,
    /// Minimum height of the path apex above the bar top, workspace units,
    /// in (0, 1]. Default 0.05.
    pub clearance: f64,
    /// Extra random clearance, uniform in `[0, clearance_jitter]`, workspace
    /// units, in [0, 1]. Default 0.05.
    pub clearance_jitter: f64,
    /// Nominal movement duration, seconds, in (0, 60]. Default 2.0.
    pub duration_secs: f64,
    /// Relative duration jitter (dimensionless, in [0, 0.5)): the duration is
    /// scaled by a factor uniform in `[1 − j, 1 + j]`. Default 0.15.
    pub duration_jitter: f64,
}

impl Default for ObstacleParams {
    fn default() -> Self {
        Self {
            demos: 10,
            height: 0.3,
            tilt: 0.0,
            obstacle_x: 0.5,
            sample_rate_hz: 100.0,
            noise: 0.003,
            noise_smoothing_secs: 0.08,
            start_jitter: 0.03,
            goal_jitter: 0.03,
            clearance: 0.05,
            clearance_jitter: 0.05,
            duration_secs: 2.0,
            duration_jitter: 0.15,
        }
    }
}

/// Why a parameter set was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    /// A single field is out of its documented range.
    #[error("`{field}` must be {requirement}, got {got}")]
    InvalidParam {
        /// Field name, dotted for nested fields (e.g. `file_region.x_min`).
        field: String,
        /// The range or rule the value breaks.
        requirement: String,
        /// The offending value as text.
        got: String,
    },
    /// The fields are individually valid but describe an impossible scene.
    #[error("{0}")]
    Geometry(String),
}

impl MouseParams {
    /// Validates every field against its documented range.
    pub fn check(&self) -> Result<(), SynthError> {
        check_common(self.demos, self.sample_rate_hz, self.noise, 0.1, self.noise_smoothing_secs)?;
        check_rect("start_region", &self.start_region)?;
        check_rect("file_region", &self.file_region)?;
        check_rect("bin_region", &self.bin_region)?;
        check_range("reach_secs", self.reach_secs, "in (0, 60]", |v| v > 0.0 && v <= 60.0)?;
        check_range("dwell_secs", self.dwell_secs, "in [0, 60]", |v| (0.0..=60.0).contains(&v))?;
        check_range("carry_secs", self.carry_secs, "in (0, 60]", |v| v > 0.0 && v <= 60.0)?;
        check_range("duration_jitter", self.duration_jitter, "in [0, 0.5)", |v| (0.0..0.5).contains(&v))?;
        check_range("curvature", self.curvature, "in [0, 0.5]", |v| (0.0..=0.5).contains(&v))?;
        let secs = (self.reach_secs + self.dwell_secs + self.carry_secs) * (1.0 + self.duration_jitter);
        check_budget(self.demos, self.sample_rate_hz, secs)?;
        let reach = max_separation(&self.file_region, &self.bin_region);
        let d = self.min_file_bin_distance;
        if !(d.is_finite() && d >= 0.0 && d < reach) {
            return Err(invalid(
                "min_file_bin_distance",
                format!("in [0, {reach}) (the largest file-bin separation the regions allow)"),
                &d,
            ));
        }
        Ok(())
    }
}

impl ObstacleParams {
    /// Validates every field against its documented range, and that the bar
    /// top lies strictly between the start and goal regions in x.
    pub fn check(&self) -> Result<(), SynthError> {
        check_common(self.demos, self.sample_rate_hz, self.noise, f64::INFINITY, self.noise_smoothing_secs)?;
        check_range("height", self.height, "in (0, 2]", |v| v > 0.0 && v <= 2.0)?;
        check_range("tilt", self.tilt, "in (-pi/3, pi/3) radians", |v| v.abs() < PI / 3.0)?;
        check_range("obstacle_x", self.obstacle_x, "finite", |_| true)?;
        check_range("start_jitter", self.start_jitter, "in [0, 0.1]", |v| (0.0..=0.1).contains(&v))?;
        check_range("goal_jitter", self.goal_jitter, "in [0, 0.1]", |v| (0.0..=0.1).contains(&v))?;
        check_range("clearance", self.clearance, "in (0, 1]", |v| v > 0.0 && v <= 1.0)?;
        check_range("clearance_jitter", self.clearance_jitter, "in [0, 1]", |v| (0.0..=1.0).contains(&v))?;
        check_range("duration_secs", self.duration_secs, "in (0, 60]", |v| v > 0.0 && v <= 60.0)?;
        check_range("duration_jitter", self.duration_jitter, "in [0, 0.5)", |v| (0.0..0.5).contains(&v))?;
        check_budget(self.demos, self.sample_rate_hz, self.duration_secs * (1.0 + self.duration_jitter))?;
        if self.noise > self.clearance / 4.0 {
            return Err(invalid("noise", format!("at most `clearance` / 4 = {}", self.clearance / 4.0), &self.noise));
        }
        let top_x = obstacle_top(self)[0];
        let lo = self.start_jitter + TOP_X_MARGIN;
        let hi = GOAL_X - self.goal_jitter - TOP_X_MARGIN;
        if !(top_x > lo && top_x < hi) {
            return Err(SynthError::Geometry(format!(
                "obstacle top x = {top_x} (from `obstacle_x`, `height` and `tilt`) \
                 must lie in ({lo}, {hi}), strictly between start and goal"
            )));
        }
        Ok(())
    }
}

/// Generates `params.demos` mouse pick-and-place demonstrations.
///
/// Objects per demo, in this order: `"bin"` (static) and `"file"` (static
/// until the pointer reaches it, then carried with the pointer). Returns an
/// empty vector if `params.check()` fails; call it first to learn why.
pub fn mouse_demos(params: &MouseParams, seed: u64) -> Vec<SynthDemo> {
    if params.check().is_err() {
        return Vec::new();
    }
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..params.demos)
        .map(|_| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
            let plan = plan_mouse(params, &mut rng);
            render_mouse(params, &plan, &mut rng)
        })
        .collect()
}

/// Generates `params.demos` obstacle-crossing demonstrations.
///
/// Objects per demo, in this order: `"goal"` (static goal position) and
/// `"obstacle"` (static position of the bar top). Returns an empty vector if
/// `params.check()` fails; call it first to learn why.
pub fn obstacle_demos(params: &ObstacleParams, seed: u64) -> Vec<SynthDemo> {
    if params.check().is_err() {
        return Vec::new();
    }
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..params.demos)
        .map(|_| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
            let plan = plan_obstacle(params, &mut rng);
            render_obstacle(params, &plan, &mut rng)
        })
        .collect()
}

/// Writes a demo as CSV: header `t,x,y,<obj>.x,<obj>.y,...` (objects in the
/// demo's order), then one row per sample; numbers use Rust's shortest
/// round-trip `f64` formatting. A missing object sample is left empty.
pub fn to_csv(demo: &SynthDemo) -> String {
    let mut out = String::from("t,x,y");
    for (name, _) in &demo.objects {
        let _ = write!(out, ",{name}.x,{name}.y");
    }
    out.push('\n');
    for (k, t) in demo.time_secs.iter().enumerate() {
        match demo.ee.get(k) {
            Some(p) => {
                let _ = write!(out, "{t},{},{}", p[0], p[1]);
            }
            None => {
                let _ = write!(out, "{t},,");
            }
        }
        for (_, track) in &demo.objects {
            match track.get(k) {
                Some(p) => {
                    let _ = write!(out, ",{},{}", p[0], p[1]);
                }
                None => out.push_str(",,"),
            }
        }
        out.push('\n');
    }
    out
}

// ---------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------

/// Nominal goal x of the obstacle task (workspace units).
const GOAL_X: f64 = 1.0;
/// Smallest x gap between the bar top and the start / goal regions.
const TOP_X_MARGIN: f64 = 0.05;
/// Rejection-sampling attempts for the file / bin pair before keeping the
/// best-separated candidate seen.
const MAX_PLACEMENT_ATTEMPTS: usize = 1000;

/// Minimum-jerk position profile (Flash & Hogan 1985), `τ` clamped to [0, 1].
fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// Smooth window `sin²(πτ)`: zero value and slope at `τ = 0` and `τ = 1`.
fn taper(tau: f64) -> f64 {
    let s = (PI * tau.clamp(0.0, 1.0)).sin();
    s * s
}

/// One standard-normal draw by the Box–Muller transform.
fn gaussian(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1], so the log is finite
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// Uniform draw in `[lo, hi]` (a single value when `lo == hi`).
fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + rng.random::<f64>() * (hi - lo)
}

fn uniform_in(rng: &mut Xoshiro256PlusPlus, r: &Rect) -> [f64; 2] {
    let x = uniform(rng, r.x_min, r.x_max);
    let y = uniform(rng, r.y_min, r.y_max);
    [x, y]
}

fn random_sign(rng: &mut Xoshiro256PlusPlus) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Number of sample intervals covering `secs` (at least one).
fn intervals(secs: f64, rate_hz: f64) -> usize {
    ((secs * rate_hz).round() as usize).max(1)
}

/// Duration scaled by a random factor in `[1 − jitter, 1 + jitter]`.
fn jittered(rng: &mut Xoshiro256PlusPlus, secs: f64, jitter: f64) -> f64 {
    secs * uniform(rng, 1.0 - jitter, 1.0 + jitter)
}

/// `n` samples of unit-variance Gaussian noise low-pass filtered with a
/// Gaussian kernel of standard deviation `sigma_samples` (in samples). The
/// white sequence is padded so every output is a full convolution.
fn smooth_noise(rng: &mut Xoshiro256PlusPlus, n: usize, sigma_samples: f64) -> Vec<f64> {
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
fn smooth_noise_2d(rng: &mut Xoshiro256PlusPlus, n: usize, smoothing_secs: f64, rate_hz: f64) -> (Vec<f64>, Vec<f64>) {
    let sigma = smoothing_secs * rate_hz;
    let nx = smooth_noise(rng, n, sigma);
    let ny = smooth_noise(rng, n, sigma);
    (nx, ny)
}

/// Point at phase `tau` of a minimum-jerk move from `a` to `b` with a lateral
/// bump `bump · 4s(1 − s)` perpendicular to the line (`bump` in workspace
/// units, positive to the left of the travel direction).
fn curved_segment(a: [f64; 2], b: [f64; 2], bump: f64, tau: f64) -> [f64; 2] {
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

fn invalid(field: &str, requirement: impl Into<String>, got: &dyn std::fmt::Display) -> SynthError {
    SynthError::InvalidParam { field: field.to_string(), requirement: requirement.into(), got: got.to_string() }
}

/// Fails unless `value` is finite and satisfies `ok`.
fn check_range(field: &str, value: f64, requirement: &str, ok: impl Fn(f64) -> bool) -> Result<(), SynthError> {
    if value.is_finite() && ok(value) { Ok(()) } else { Err(invalid(field, requirement, &value)) }
}

/// Most demos one set may have.
pub const MAX_DEMOS: usize = 1000;
/// Most samples a generated set may have in all (demos × rate × longest duration): about 0.5 GB as an artifact.
pub const MAX_TOTAL_SAMPLES: f64 = 1e6;

fn check_common(demos: usize, rate: f64, noise: f64, noise_max: f64, smoothing: f64) -> Result<(), SynthError> {
    if !(1..=MAX_DEMOS).contains(&demos) {
        return Err(invalid("demos", format!("in 1..={MAX_DEMOS}"), &demos));
    }
    check_range("sample_rate_hz", rate, "in (0, 10000]", |v| v > 0.0 && v <= 10_000.0)?;
    if noise_max.is_finite() {
        check_range("noise", noise, &format!("in [0, {noise_max}]"), |v| v >= 0.0 && v <= noise_max)?;
    } else {
        check_range("noise", noise, "at least 0", |v| v >= 0.0)?;
    }
    check_range("noise_smoothing_secs", smoothing, "in (0, 10]", |v| v > 0.0 && v <= 10.0)
}

/// Bounds the size of the generated set, so that every accepted input finishes in bounded memory and time.
fn check_budget(demos: usize, rate: f64, longest_secs: f64) -> Result<(), SynthError> {
    let total = demos as f64 * (rate * longest_secs + 1.0);
    if total > MAX_TOTAL_SAMPLES {
        return Err(invalid(
            "demos",
            format!(
                "small enough that demos × sample_rate_hz × duration stays within {MAX_TOTAL_SAMPLES:.0} samples \
                 (this set would have up to {total:.0})"
            ),
            &demos,
        ));
    }
    Ok(())
}

fn check_rect(name: &str, r: &Rect) -> Result<(), SynthError> {
    for (field, v) in [("x_min", r.x_min), ("x_max", r.x_max), ("y_min", r.y_min), ("y_max", r.y_max)] {
        check_range(&format!("{name}.{field}"), v, "finite", |_| true)?;
    }
    if r.x_min > r.x_max {
        return Err(invalid(&format!("{name}.x_max"), format!("at least `{name}.x_min` = {}", r.x_min), &r.x_max));
    }
    if r.y_min > r.y_max {
        return Err(invalid(&format!("{name}.y_max"), format!("at least `{name}.y_min` = {}", r.y_min), &r.y_max));
    }
    Ok(())
}

/// Largest distance between a point of `a` and a point of `b`.
fn max_separation(a: &Rect, b: &Rect) -> f64 {
    let dx = (a.x_max - b.x_min).abs().max((b.x_max - a.x_min).abs());
    let dy = (a.y_max - b.y_min).abs().max((b.y_max - a.y_min).abs());
    dx.hypot(dy)
}

/// Top point of the bar: base + height · (−sin tilt, cos tilt).
fn obstacle_top(p: &ObstacleParams) -> [f64; 2] {
    [p.obstacle_x - p.height * p.tilt.sin(), p.height * p.tilt.cos()]
}

/// Random quantities of one mouse demo; times are in sample intervals.
#[derive(Debug, Clone)]
struct MousePlan {
    start: [f64; 2],
    file: [f64; 2],
    bin: [f64; 2],
    /// Intervals of the reach; the grasp happens at sample `reach_n`.
    reach_n: usize,
    dwell_n: usize,
    carry_n: usize,
    /// Lateral bump amplitudes (workspace units) of reach and carry.
    reach_bump: f64,
    carry_bump: f64,
}

impl MousePlan {
    fn total_samples(&self) -> usize {
        self.reach_n + self.dwell_n + self.carry_n + 1
    }
}

fn plan_mouse(p: &MouseParams, rng: &mut Xoshiro256PlusPlus) -> MousePlan {
    let start = uniform_in(rng, &p.start_region);
    let (file, bin) = place_file_and_bin(p, rng);
    let rate = p.sample_rate_hz;
    let reach_n = intervals(jittered(rng, p.reach_secs, p.duration_jitter), rate);
    let dwell = jittered(rng, p.dwell_secs, p.duration_jitter);
    let dwell_n = (dwell * rate).round() as usize;
    let carry_n = intervals(jittered(rng, p.carry_secs, p.duration_jitter), rate);
    let reach_bump = random_sign(rng) * uniform(rng, 0.0, p.curvature) * dist(start, file);
    let carry_bump = random_sign(rng) * uniform(rng, 0.0, p.curvature) * dist(file, bin);
    MousePlan { start, file, bin, reach_n, dwell_n, carry_n, reach_bump, carry_bump }
}

/// Draws file and bin until they are at least `min_file_bin_distance` apart;
/// after `MAX_PLACEMENT_ATTEMPTS` keeps the best-separated pair seen.
fn place_file_and_bin(p: &MouseParams, rng: &mut Xoshiro256PlusPlus) -> ([f64; 2], [f64; 2]) {
    let mut best = (p.file_region_center(), p.bin_region_center());
    let mut best_d = f64::NEG_INFINITY;
    for _ in 0..MAX_PLACEMENT_ATTEMPTS {
        let file = uniform_in(rng, &p.file_region);
        let bin = uniform_in(rng, &p.bin_region);
        let d = dist(file, bin);
        if d >= p.min_file_bin_distance {
            return (file, bin);
        }
        if d > best_d {
            best_d = d;
            best = (file, bin);
        }
    }
    best
}

impl MouseParams {
    fn file_region_center(&self) -> [f64; 2] {
        rect_center(&self.file_region)
    }
    fn bin_region_center(&self) -> [f64; 2] {
        rect_center(&self.bin_region)
    }
}

fn rect_center(r: &Rect) -> [f64; 2] {
    [0.5 * (r.x_min + r.x_max), 0.5 * (r.y_min + r.y_max)]
}

/// Noise-free pointer position and noise weight at sample `k`.
fn mouse_nominal(plan: &MousePlan, k: usize) -> ([f64; 2], f64) {
    let carry_from = plan.reach_n + plan.dwell_n;
    if k <= plan.reach_n {
        let tau = k as f64 / plan.reach_n as f64;
        let pos = curved_segment(plan.start, plan.file, plan.reach_bump, tau);
        (pos, taper(tau))
    } else if k <= carry_from {
        (plan.file, 0.0)
    } else {
        let tau = (k - carry_from) as f64 / plan.carry_n as f64;
        let pos = curved_segment(plan.file, plan.bin, plan.carry_bump, tau);
        (pos, taper(tau))
    }
}

fn render_mouse(p: &MouseParams, plan: &MousePlan, rng: &mut Xoshiro256PlusPlus) -> SynthDemo {
    let n = plan.total_samples();
    let (nx, ny) = smooth_noise_2d(rng, n, p.noise_smoothing_secs, p.sample_rate_hz);
    let mut time_secs = Vec::with_capacity(n);
    let mut ee = Vec::with_capacity(n);
    let mut file = Vec::with_capacity(n);
    for k in 0..n {
        let (pos, w) = mouse_nominal(plan, k);
        let a = p.noise * w;
        let pt = [pos[0] + a * nx[k], pos[1] + a * ny[k]];
        time_secs.push(k as f64 / p.sample_rate_hz);
        ee.push(pt);
        file.push(if k < plan.reach_n { plan.file } else { pt });
    }
    SynthDemo { time_secs, ee, objects: vec![("bin".to_string(), vec![plan.bin; n]), ("file".to_string(), file)] }
}

/// Random quantities of one obstacle demo.
#[derive(Debug, Clone)]
struct ObstaclePlan {
    start: [f64; 2],
    goal: [f64; 2],
    top: [f64; 2],
    /// Height of the path apex (workspace units), reached above `top`.
    apex_y: f64,
    /// Sample intervals of the movement.
    n: usize,
    /// Movement duration, seconds.
    duration: f64,
    /// Time at which the path is above the bar top, seconds.
    apex_time: f64,
}

fn plan_obstacle(p: &ObstacleParams, rng: &mut Xoshiro256PlusPlus) -> ObstaclePlan {
    let sj = p.start_jitter;
    let gj = p.goal_jitter;
    let start = [uniform(rng, -sj, sj), uniform(rng, 0.0, sj)];
    let goal = [uniform(rng, GOAL_X - gj, GOAL_X + gj), uniform(rng, 0.0, gj)];
    let top = obstacle_top(p);
    let apex_y = top[1] + p.clearance + uniform(rng, 0.0, p.clearance_jitter);
    let n = intervals(jittered(rng, p.duration_secs, p.duration_jitter), p.sample_rate_hz);
    let duration = n as f64 / p.sample_rate_hz;
    // The x motion is one minimum-jerk move; find the phase where it passes
    // the bar top (s is strictly increasing on (0, 1), so bisection works).
    let target = (top[0] - start[0]) / (goal[0] - start[0]);
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if min_jerk(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    ObstaclePlan { start, goal, top, apex_y, n, duration, apex_time: 0.5 * (lo + hi) * duration }
}

/// Noise-free position at time `t`: x is one minimum-jerk move start → goal;
/// y rises with a minimum-jerk profile to the apex (reached when x is over the
/// bar top) and falls with another to the goal height.
fn obstacle_nominal(plan: &ObstaclePlan, t: f64) -> [f64; 2] {
    let x = plan.start[0] + min_jerk(t / plan.duration) * (plan.goal[0] - plan.start[0]);
    let y = if t <= plan.apex_time {
        plan.start[1] + min_jerk(t / plan.apex_time) * (plan.apex_y - plan.start[1])
    } else {
        let tau = (t - plan.apex_time) / (plan.duration - plan.apex_time);
        plan.apex_y + min_jerk(tau) * (plan.goal[1] - plan.apex_y)
    };
    [x, y]
}

fn render_obstacle(p: &ObstacleParams, plan: &ObstaclePlan, rng: &mut Xoshiro256PlusPlus) -> SynthDemo {
    let samples = plan.n + 1;
    let (nx, ny) = smooth_noise_2d(rng, samples, p.noise_smoothing_secs, p.sample_rate_hz);
    let mut time_secs = Vec::with_capacity(samples);
    let mut ee = Vec::with_capacity(samples);
    for k in 0..samples {
        let t = k as f64 / p.sample_rate_hz;
        let pt = if k == plan.n {
            plan.goal
        } else {
            let pos = obstacle_nominal(plan, t);
            let a = p.noise * taper(k as f64 / plan.n as f64);
            [pos[0] + a * nx[k], pos[1] + a * ny[k]]
        };
        time_secs.push(t);
        ee.push(pt);
    }
    SynthDemo {
        time_secs,
        ee,
        objects: vec![
            ("goal".to_string(), vec![plan.goal; samples]),
            ("obstacle".to_string(), vec![plan.top; samples]),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track<'a>(demo: &'a SynthDemo, name: &str) -> &'a [[f64; 2]] {
        demo.objects.iter().find(|(n, _)| n == name).map(|(_, t)| t.as_slice()).expect("object present")
    }

    /// Bit-identical points.
    fn same(a: [f64; 2], b: [f64; 2]) -> bool {
        a.map(f64::to_bits) == b.map(f64::to_bits)
    }

    fn speed(demo: &SynthDemo, k: usize) -> f64 {
        let dt = demo.time_secs[k + 1] - demo.time_secs[k];
        dist(demo.ee[k + 1], demo.ee[k]) / dt
    }

    /// Mouse plans and demos rebuilt with the same streams as `mouse_demos`.
    fn mouse_with_plans(p: &MouseParams, seed: u64) -> Vec<(MousePlan, SynthDemo)> {
        let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
        (0..p.demos)
            .map(|_| {
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
                let plan = plan_mouse(p, &mut rng);
                let demo = render_mouse(p, &plan, &mut rng);
                (plan, demo)
            })
            .collect()
    }

    #[test]
    fn defaults_are_valid() {
        assert_eq!(MouseParams::default().check(), Ok(()));
        assert_eq!(ObstacleParams::default().check(), Ok(()));
    }

    #[test]
    fn min_jerk_profile_endpoints() {
        assert!(min_jerk(0.0).abs() < 1e-15);
        assert!((min_jerk(1.0) - 1.0).abs() < 1e-15);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
        assert!(min_jerk(-1.0).abs() < 1e-15 && (min_jerk(2.0) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn smooth_noise_has_roughly_unit_variance() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let v = smooth_noise(&mut rng, 20_000, 8.0);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!((0.7..1.3).contains(&var), "variance {var}");
        // Low-pass: neighbouring samples are strongly correlated.
        let diff_var = v.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / v.len() as f64;
        assert!(diff_var < 0.05, "difference variance {diff_var}");
    }

    #[test]
    fn mouse_same_seed_is_bit_identical() {
        let p = MouseParams::default();
        let a = mouse_demos(&p, 42);
        let b = mouse_demos(&p, 42);
        assert_eq!(a.len(), 10);
        assert_eq!(to_csv(&a[3]), to_csv(&b[3]));
        assert_eq!(a, b);
    }

    #[test]
    fn mouse_different_seed_differs() {
        let p = MouseParams::default();
        assert_ne!(mouse_demos(&p, 1), mouse_demos(&p, 2));
    }

    #[test]
    fn obstacle_same_seed_is_bit_identical() {
        let p = ObstacleParams::default();
        let a = obstacle_demos(&p, 42);
        assert_eq!(a.len(), 10);
        assert_eq!(a, obstacle_demos(&p, 42));
    }

    #[test]
    fn obstacle_different_seed_differs() {
        let p = ObstacleParams::default();
        assert_ne!(obstacle_demos(&p, 1), obstacle_demos(&p, 2));
    }

    #[test]
    fn more_demos_keep_earlier_ones() {
        let few = MouseParams { demos: 3, ..MouseParams::default() };
        let many = MouseParams { demos: 8, ..MouseParams::default() };
        assert_eq!(mouse_demos(&few, 9)[..], mouse_demos(&many, 9)[..3]);
    }

    #[test]
    fn demos_within_a_set_differ() {
        let d = mouse_demos(&MouseParams::default(), 5);
        assert_ne!(d[0].ee, d[1].ee);
        let o = obstacle_demos(&ObstacleParams::default(), 5);
        assert_ne!(o[0].ee, o[1].ee);
    }

    #[test]
    fn mouse_object_order_and_lengths() {
        for d in mouse_demos(&MouseParams::default(), 3) {
            let names: Vec<&str> = d.objects.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["bin", "file"]);
            assert_eq!(d.ee.len(), d.time_secs.len());
            for (_, t) in &d.objects {
                assert_eq!(t.len(), d.time_secs.len());
            }
            assert!(d.time_secs[0].abs() < 1e-15);
            assert!(d.time_secs.windows(2).all(|w| (w[1] - w[0] - 0.01).abs() < 1e-9));
        }
    }

    #[test]
    fn mouse_reaches_file_at_grasp_and_ends_at_bin() {
        let p = MouseParams::default();
        for (plan, d) in mouse_with_plans(&p, 11) {
            let file0 = track(&d, "file")[0];
            assert!(dist(d.ee[plan.reach_n], file0) < 0.01);
            let bin = track(&d, "bin")[0];
            assert!(dist(*d.ee.last().expect("samples"), bin) < 0.01);
            // The public demo matches the plan-based reconstruction.
            assert!(dist(file0, plan.file) < 1e-12);
        }
        for d in mouse_demos(&p, 11) {
            let bin = track(&d, "bin")[0];
            assert!(dist(*d.ee.last().expect("samples"), bin) < 0.01);
        }
    }

    #[test]
    fn mouse_pointer_passes_through_file_in_public_output() {
        for d in mouse_demos(&MouseParams::default(), 12) {
            let file0 = track(&d, "file")[0];
            let closest = d.ee.iter().map(|&q| dist(q, file0)).fold(f64::INFINITY, f64::min);
            assert!(closest < 0.01, "closest approach {closest}");
        }
    }

    #[test]
    fn mouse_file_is_static_then_carried() {
        let p = MouseParams::default();
        for (plan, d) in mouse_with_plans(&p, 13) {
            let file = track(&d, "file");
            for (k, (f, e)) in file.iter().zip(&d.ee).enumerate() {
                if k < plan.reach_n {
                    assert!(same(*f, plan.file));
                } else {
                    assert!(same(*f, *e), "file not carried at sample {k}");
                }
            }
            // It actually travels to the bin.
            let bin = track(&d, "bin");
            assert!(dist(*file.last().expect("samples"), bin[0]) < 0.01);
            assert!(bin.iter().all(|b| same(*b, bin[0])));
        }
    }

    #[test]
    fn mouse_file_and_bin_are_separated() {
        let p = MouseParams::default();
        for d in mouse_demos(&p, 14) {
            let f = track(&d, "file")[0];
            let b = track(&d, "bin")[0];
            assert!(dist(f, b) >= p.min_file_bin_distance);
        }
    }

    #[test]
    fn mouse_velocity_starts_and_ends_near_zero() {
        for d in mouse_demos(&MouseParams::default(), 15) {
            let last = d.ee.len() - 2;
            let peak = (0..=last).map(|k| speed(&d, k)).fold(0.0, f64::max);
            assert!(peak > 0.2, "peak speed {peak}");
            assert!(speed(&d, 0) < 0.02, "start speed {}", speed(&d, 0));
            assert!(speed(&d, last) < 0.02, "end speed {}", speed(&d, last));
        }
    }

    #[test]
    fn mouse_noise_is_small() {
        let p = MouseParams::default();
        let quiet = MouseParams { noise: 0.0, ..p.clone() };
        for ((_, a), (_, b)) in mouse_with_plans(&p, 16).into_iter().zip(mouse_with_plans(&quiet, 16)) {
            let dev = a.ee.iter().zip(&b.ee).map(|(&x, &y)| dist(x, y)).fold(0.0, f64::max);
            assert!(dev > 0.0 && dev < 0.02, "noise deviation {dev}");
        }
    }

    fn assert_clears(p: &ObstacleParams, seed: u64) {
        let base = [p.obstacle_x, 0.0];
        for d in obstacle_demos(p, seed) {
            let top = track(&d, "obstacle")[0];
            assert!(dist(top, obstacle_top(p)) < 1e-12);
            // Over the top: the sample nearest in x is high enough.
            let k = (0..d.ee.len())
                .min_by(|&i, &j| (d.ee[i][0] - top[0]).abs().total_cmp(&(d.ee[j][0] - top[0]).abs()))
                .expect("samples");
            assert!(d.ee[k][1] > top[1] + 0.8 * p.clearance, "apex {:?} vs top {top:?}", d.ee[k]);
            // Everywhere above the bar: no sample lies under the bar line.
            let (lo, hi) = (base[0].min(top[0]), base[0].max(top[0]));
            for q in &d.ee {
                if q[0] >= lo && q[0] <= hi && hi > lo {
                    let frac = (q[0] - base[0]) / (top[0] - base[0]);
                    let bar_y = frac * top[1];
                    assert!(q[1] > bar_y + 0.01, "sample {q:?} under bar {bar_y}");
                }
            }
        }
    }

    #[test]
    fn obstacle_paths_clear_default_obstacle() {
        assert_clears(&ObstacleParams::default(), 21);
    }

    #[test]
    fn obstacle_paths_clear_obstacle_grid() {
        for &height in &[0.05, 0.2, 0.5, 1.0, 2.0] {
            for &tilt in &[-1.0, -0.6, -0.3, 0.0, 0.3, 0.6, 1.0] {
                let p = ObstacleParams { height, tilt, demos: 5, ..ObstacleParams::default() };
                if p.check().is_ok() {
                    assert_clears(&p, 22);
                }
            }
        }
    }

    #[test]
    fn obstacle_starts_near_origin_and_ends_at_goal() {
        let p = ObstacleParams::default();
        for d in obstacle_demos(&p, 23) {
            let names: Vec<&str> = d.objects.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["goal", "obstacle"]);
            assert!(dist(d.ee[0], [0.0, 0.0]) < 0.05);
            let goal = track(&d, "goal")[0];
            assert!(dist(goal, [1.0, 0.0]) < 0.05);
            assert!(dist(*d.ee.last().expect("samples"), goal) < 0.005);
        }
    }

    #[test]
    fn obstacle_velocity_starts_and_ends_near_zero() {
        for d in obstacle_demos(&ObstacleParams::default(), 24) {
            let last = d.ee.len() - 2;
            assert!(speed(&d, 0) < 0.02, "start speed {}", speed(&d, 0));
            assert!(speed(&d, last) < 0.02, "end speed {}", speed(&d, last));
        }
    }

    #[test]
    fn invalid_params_give_no_demos() {
        let m = MouseParams { demos: 0, ..MouseParams::default() };
        assert!(mouse_demos(&m, 1).is_empty());
        let o = ObstacleParams { height: -1.0, ..ObstacleParams::default() };
        assert!(obstacle_demos(&o, 1).is_empty());
    }

    #[test]
    fn set_size_is_bounded() {
        let too_many = MouseParams { demos: MAX_DEMOS + 1, ..MouseParams::default() };
        assert!(too_many.check().unwrap_err().to_string().contains("in 1..=1000"));
        // 1000 demos at 1 kHz for 2.5 s each is 2.5 million samples: over the budget.
        let too_long = MouseParams { demos: 1000, sample_rate_hz: 1000.0, ..MouseParams::default() };
        assert!(too_long.check().unwrap_err().to_string().contains("1000000 samples"), "{:?}", too_long.check());
        assert!(MouseParams { demos: 100, ..MouseParams::default() }.check().is_ok());
        let o = ObstacleParams { demos: 1000, sample_rate_hz: 10_000.0, ..ObstacleParams::default() };
        assert!(o.check().is_err());
    }

    #[test]
    fn error_message_names_field_and_value() {
        let p = ObstacleParams { height: -1.0, ..ObstacleParams::default() };
        let msg = p.check().expect_err("rejected").to_string();
        assert_eq!(msg, "`height` must be in (0, 2], got -1");
    }

    #[test]
    fn csv_header_and_rows() {
        let d = &mouse_demos(&MouseParams::default(), 31)[0];
        let csv = to_csv(d);
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("t,x,y,bin.x,bin.y,file.x,file.y"));
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len(), d.time_secs.len());
        assert!(rows.iter().all(|r| r.split(',').count() == 7));
        let first: Vec<f64> = rows[0].split(',').map(|v| v.parse().expect("number")).collect();
        assert_eq!(first[1].to_bits(), d.ee[0][0].to_bits());
        assert_eq!(first[4].to_bits(), track(d, "bin")[0][1].to_bits());
        let o = &obstacle_demos(&ObstacleParams::default(), 31)[0];
        let csv = to_csv(o);
        assert!(csv.starts_with("t,x,y,goal.x,goal.y,obstacle.x,obstacle.y\n"));
        assert_eq!(csv.lines().count(), o.time_secs.len() + 1);
    }

    /// One test per rejected value: `$name`, params type, field, bad value,
    /// and the field name the error must report.
    macro_rules! rejects {
        ($($name:ident: $ty:ident { $($field:ident).+ = $value:expr } => $reported:expr;)+) => {
            $(
                #[test]
                fn $name() {
                    let mut p = $ty::default();
                    p.$($field).+ = $value;
                    let err = p.check().expect_err("value must be rejected");
                    let msg = err.to_string();
                    assert!(msg.contains($reported), "{msg}");
                }
            )+
        };
    }

    rejects! {
        mouse_rejects_zero_demos: MouseParams { demos = 0 } => "`demos`";
        mouse_rejects_zero_rate: MouseParams { sample_rate_hz = 0.0 } => "`sample_rate_hz`";
        mouse_rejects_negative_rate: MouseParams { sample_rate_hz = -100.0 } => "`sample_rate_hz`";
        mouse_rejects_nan_rate: MouseParams { sample_rate_hz = f64::NAN } => "`sample_rate_hz`";
        mouse_rejects_infinite_rate: MouseParams { sample_rate_hz = f64::INFINITY } => "`sample_rate_hz`";
        mouse_rejects_huge_rate: MouseParams { sample_rate_hz = 1e6 } => "`sample_rate_hz`";
        mouse_rejects_negative_noise: MouseParams { noise = -0.001 } => "`noise`";
        mouse_rejects_nan_noise: MouseParams { noise = f64::NAN } => "`noise`";
        mouse_rejects_large_noise: MouseParams { noise = 0.5 } => "`noise`";
        mouse_rejects_zero_smoothing: MouseParams { noise_smoothing_secs = 0.0 } => "`noise_smoothing_secs`";
        mouse_rejects_nan_smoothing: MouseParams { noise_smoothing_secs = f64::NAN } => "`noise_smoothing_secs`";
        mouse_rejects_inverted_file_region: MouseParams { file_region.x_max = 0.1 } => "`file_region.x_max`";
        mouse_rejects_inverted_bin_region_y: MouseParams { bin_region.y_max = -1.0 } => "`bin_region.y_max`";
        mouse_rejects_nan_start_region: MouseParams { start_region.x_min = f64::NAN } => "`start_region.x_min`";
        mouse_rejects_infinite_start_region: MouseParams { start_region.y_max = f64::INFINITY } => "`start_region.y_max`";
        mouse_rejects_negative_min_distance: MouseParams { min_file_bin_distance = -0.1 } => "`min_file_bin_distance`";
        mouse_rejects_unreachable_min_distance: MouseParams { min_file_bin_distance = 5.0 } => "`min_file_bin_distance`";
        mouse_rejects_nan_min_distance: MouseParams { min_file_bin_distance = f64::NAN } => "`min_file_bin_distance`";
        mouse_rejects_zero_reach: MouseParams { reach_secs = 0.0 } => "`reach_secs`";
        mouse_rejects_long_reach: MouseParams { reach_secs = 100.0 } => "`reach_secs`";
        mouse_rejects_negative_dwell: MouseParams { dwell_secs = -0.1 } => "`dwell_secs`";
        mouse_rejects_nan_dwell: MouseParams { dwell_secs = f64::NAN } => "`dwell_secs`";
        mouse_rejects_zero_carry: MouseParams { carry_secs = 0.0 } => "`carry_secs`";
        mouse_rejects_nan_carry: MouseParams { carry_secs = f64::NAN } => "`carry_secs`";
        mouse_rejects_half_jitter: MouseParams { duration_jitter = 0.5 } => "`duration_jitter`";
        mouse_rejects_negative_jitter: MouseParams { duration_jitter = -0.1 } => "`duration_jitter`";
        mouse_rejects_negative_curvature: MouseParams { curvature = -0.1 } => "`curvature`";
        mouse_rejects_large_curvature: MouseParams { curvature = 0.6 } => "`curvature`";

        obstacle_rejects_zero_demos: ObstacleParams { demos = 0 } => "`demos`";
        obstacle_rejects_negative_height: ObstacleParams { height = -1.0 } => "`height`";
        obstacle_rejects_zero_height: ObstacleParams { height = 0.0 } => "`height`";
        obstacle_rejects_tall_height: ObstacleParams { height = 2.5 } => "`height`";
        obstacle_rejects_nan_height: ObstacleParams { height = f64::NAN } => "`height`";
        obstacle_rejects_tilt_at_limit: ObstacleParams { tilt = PI / 3.0 } => "`tilt`";
        obstacle_rejects_negative_tilt_at_limit: ObstacleParams { tilt = -PI / 3.0 } => "`tilt`";
        obstacle_rejects_nan_tilt: ObstacleParams { tilt = f64::NAN } => "`tilt`";
        obstacle_rejects_nan_obstacle_x: ObstacleParams { obstacle_x = f64::NAN } => "`obstacle_x`";
        obstacle_rejects_zero_rate: ObstacleParams { sample_rate_hz = 0.0 } => "`sample_rate_hz`";
        obstacle_rejects_nan_rate: ObstacleParams { sample_rate_hz = f64::NAN } => "`sample_rate_hz`";
        obstacle_rejects_infinite_rate: ObstacleParams { sample_rate_hz = f64::INFINITY } => "`sample_rate_hz`";
        obstacle_rejects_negative_noise: ObstacleParams { noise = -1.0 } => "`noise`";
        obstacle_rejects_nan_noise: ObstacleParams { noise = f64::NAN } => "`noise`";
        obstacle_rejects_noise_above_clearance: ObstacleParams { noise = 0.02 } => "`noise`";
        obstacle_rejects_zero_smoothing: ObstacleParams { noise_smoothing_secs = 0.0 } => "`noise_smoothing_secs`";
        obstacle_rejects_negative_start_jitter: ObstacleParams { start_jitter = -0.01 } => "`start_jitter`";
        obstacle_rejects_large_goal_jitter: ObstacleParams { goal_jitter = 0.2 } => "`goal_jitter`";
        obstacle_rejects_zero_clearance: ObstacleParams { clearance = 0.0 } => "`clearance`";
        obstacle_rejects_nan_clearance: ObstacleParams { clearance = f64::NAN } => "`clearance`";
        obstacle_rejects_negative_clearance_jitter: ObstacleParams { clearance_jitter = -0.1 } => "`clearance_jitter`";
        obstacle_rejects_zero_duration: ObstacleParams { duration_secs = 0.0 } => "`duration_secs`";
        obstacle_rejects_nan_duration: ObstacleParams { duration_secs = f64::NAN } => "`duration_secs`";
        obstacle_rejects_half_jitter: ObstacleParams { duration_jitter = 0.5 } => "`duration_jitter`";
        obstacle_rejects_top_behind_start: ObstacleParams { obstacle_x = -0.5 } => "obstacle top x";
        obstacle_rejects_top_past_goal: ObstacleParams { obstacle_x = 1.2 } => "obstacle top x";
    }

    #[test]
    fn obstacle_rejects_leaning_top_behind_start() {
        let p = ObstacleParams { height: 1.0, tilt: 0.8, ..ObstacleParams::default() };
        assert!(matches!(p.check(), Err(SynthError::Geometry(_))));
    }
}
