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

mod motion;
mod mouse;
mod nao;
mod obstacle;
mod rollover;
mod standup;
mod timid_roll;

use motion::{
    GOAL_X, MAX_PLACEMENT_ATTEMPTS, TOP_X_MARGIN, curved_segment, dist, intervals, jittered, min_jerk, random_sign,
    smooth_noise_2d, taper, uniform, uniform_in,
};
use mouse::{plan_mouse, render_mouse};
use obstacle::{plan_obstacle, render_obstacle};

pub use nao::{Aabb, Arm, NaoDemo, NaoObstacleParams, NaoReachParams, nao_csv, nao_obstacle_demos, nao_reach_demos};
pub use rollover::{MOTORS, RolloverDemo, RolloverParams, keyframe_demos, rollover_csv, rollover_demos};
pub use standup::standup_demos;
pub use timid_roll::{SHARE as TIMID_SHARE, timid_keyframes, timid_rollover_demos};

/// The shipped Nao, for the whole-body tasks' tests.
#[cfg(test)]
fn test_nao() -> crate::algo::robot::RobotModel {
    crate::algo::robot::parse_urdf(include_str!("../../../../experiments/robots/nao.urdf")).unwrap()
}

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
    /// Several bar lengths instead: `demos` demonstrations over each, in this
    /// order, each length from its own seed (default none: `height` only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub heights: Vec<f64>,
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
            heights: Vec::new(),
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
        if self.heights.len() > 20 {
            return Err(invalid("heights", "at most 20 lengths", &self.heights.len()));
        }
        for (i, &h) in self.heights.iter().enumerate() {
            check_range(&format!("heights[{i}]"), h, "in (0, 2]", |v| v > 0.0 && v <= 2.0)?;
            Self { height: h, heights: Vec::new(), ..self.clone() }.check()?;
        }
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
    if !params.heights.is_empty() {
        let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
        return params
            .heights
            .iter()
            .flat_map(|&height| {
                let one = ObstacleParams { height, heights: Vec::new(), ..params.clone() };
                obstacle_demos(&one, master.random::<u64>())
            })
            .collect();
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

pub(super) fn invalid(field: &str, requirement: impl Into<String>, got: &dyn std::fmt::Display) -> SynthError {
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

#[cfg(test)]
mod tests;
