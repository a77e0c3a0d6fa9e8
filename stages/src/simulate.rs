//! `simulate`: plays a servo trajectory on the robot in a physics simulation (rapier3d; `algo::sim` has the model:
//! one multibody from the URDF, ground with friction, gravity −Z, a position motor per joint within the URDF's
//! effort and speed limits, a fixed step, 200 Hz by default) from a named initial pose, and records every link's pose over time.
//! Pure: the URDF arrives as a file the engine read, the trajectory as an input.
//!
//! Metrics: the torso's front axis at the end (`front_z_end`: +1 lying on the back, −1 on the front), its up axis
//! (`up_z_end`), the head height at the end and its lowest and highest, `fell` (1 when the start was standing and
//! the torso ends tilted more than 60°), the joint tracking error (RMS and largest, rad), and the two scores that
//! `pso` maximizes with a `sim` fitness: `rollover` = (1 − front_z_end) / 2 (0 on the back, ½ on a side, 1 on the
//! front) and `standup` = the head height at the end, 0 when the torso ends tilted more than 60° (fallen). An
//! unstable simulation (a non-finite state, a link faster than 100 m/s) is a failure naming the time, never NaN in
//! an artifact. With `robustness`, the motion is replayed in perturbed worlds (friction ±20 %, motor gains ±20 %,
//! link masses ±10 % by default, drawn from the stage seed) and `robust.success_rate` says in how many it still
//! reaches the `success` score: a motion that works only in the one exact world is reported as fragile; with
//! `slope_deg` each world's ground also tilts (by ½ to 1 times that angle, in a direction drawn uniformly). The
//! scores' spread is given as `robust.worst`, `robust.p25`, `robust.median`, `robust.p75`, `robust.best`.
//!
//! **Walking** (from `standing`): `walk.distance` is the torso's forward travel (world x) from the trajectory's
//! start to the end, `walk.drift` its sideways travel |Δy|, `walk.tilt_max` its largest tilt from upright (rad),
//! `walk.fell` 1 when that tilt passed 60°; `walk.time_to_target` the time (s, from the start) when the forward
//! travel first reached `walk_score.target` (1 m by default; `walk.reached` says whether it did). With penalties
//! P(dy, tilt) = `drift_penalty`·|dy| + `tilt_penalty`·max(0, tilt − `tilt_free`) (defaults 0.5, 0, 0.35 rad):
//! `walk_distance` = distance − P(drift, tilt_max), and `walk_time` = (target − P at the target) / time_to_target,
//! the speed over the set distance less the penalties (m/s); both are 0 when the robot fell (`walk_time` also
//! when it never reached the target).
//!
//! **Reaching** (with `reach: { link: r_gripper, target: [x, y, z] }`, a point in the world): `reach.distance_end`
//! is the distance from the link's origin to the target at the end of the run, `reach.distance_min` the smallest
//! while the trajectory played, and the score `reach` = −`reach.distance_end` (m; 0 is a perfect reach), which
//! `pso` maximizes with `sim: reach`.
//!
//! ```yaml
//! replay:
//!   kind: simulate
//!   inputs: { trajectory: points/trajectory }
//!   params: { robot: robots/nao.urdf, initial: back }
//! ```

use crate::algo::sim::{InitialPose, Perturbation, Run, Settings, simulate};
use crate::charts::{Charts, Panel, Series};
use crate::figures::{Figure, PALETTE, rasterize};
use crate::typed::TypedStage;
use crate::types::{Demos, FigurePng, FigureSvg, Metrics, PageHtml, ServoTrajectory, SimRun};
use pipeline::{FileInput, ParamError, Port, Resources, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub struct Simulate;

/// Params of `simulate`. `step_hz` to `hold_secs` are the world it plays in ([`Physics`]); a `sim` fitness of
/// `pso` takes the same under `physics:`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The robot's URDF, relative to the experiment.
    pub robot: String,
    /// `back`, `front` or `standing`.
    pub initial: InitialPose,
    /// Physics steps per second (default 200).
    #[serde(default = "d_step")]
    pub step_hz: f64,
    /// Solver substeps per step (1 to 64, default 4). Coarser substeps are faster but move the results (the
    /// hand-set walk travels 9 % to 110 % farther than at the default): see the module notes of `algo::sim` and
    /// `cargo bench --bench sim`.
    #[serde(default = "d_substeps", skip_serializing_if = "is_default_substeps")]
    #[schemars(range(min = 1, max = 64))]
    pub substeps: usize,
    /// Motor stiffness and damping (rapier's acceleration-based model; defaults 1e5 and 1e3).
    #[serde(default = "d_stiffness")]
    pub stiffness: f64,
    #[serde(default = "d_damping")]
    pub damping: f64,
    /// `acceleration` (default: gains per unit of inertia, rapier's recommended model) or `force` (gains in
    /// N·m/rad and N·m·s/rad).
    #[serde(default, skip_serializing_if = "is_acceleration")]
    pub motor: MotorModelParam,
    /// Factor on every joint's URDF effort, the cap of its motor (default 1).
    #[serde(default = "d_one", skip_serializing_if = "is_one")]
    pub effort_scale: f64,
    /// Coulomb friction of every contact (default 0.8).
    #[serde(default = "d_friction")]
    pub friction: f64,
    /// Seconds at the first posture before the trajectory starts (default 0.5) and at the last after it (1.0).
    #[serde(default = "d_settle")]
    pub settle_secs: f64,
    #[serde(default = "d_hold")]
    pub hold_secs: f64,
    /// Re-run the motion in perturbed worlds and report how often it still succeeds (default: no check).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robustness: Option<Robustness>,
    /// How a walk is scored (target distance of `walk_time`, drift and tilt penalties).
    #[serde(default, skip_serializing_if = "WalkScoring::is_default")]
    pub walk_score: WalkScoring,
    /// A point for a link to reach (the `reach` score) (default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reach: Option<ReachTarget>,
    #[serde(default = "crate::pca::default_width")]
    pub panel_width: u32,
    #[serde(default = "crate::pca::default_height")]
    pub panel_height: u32,
    #[serde(default = "crate::pca::default_dpi")]
    pub dpi: u32,
}

/// A robustness check: `worlds` perturbed copies of the world, each with friction, motor gains (stiffness and
/// damping together) and every link's mass scaled by factors drawn uniformly in 1 ± the given fractions (from the
/// stage seed). A world succeeds when `score` reaches `success` in it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Robustness {
    /// `rollover`, `standup`, `walk_distance` or `walk_time`.
    pub score: crate::fitness::SimScore,
    /// The score a world must reach to count as a success.
    pub success: f64,
    /// Perturbed worlds (default 8).
    #[serde(default = "d_worlds")]
    pub worlds: usize,
    /// Largest relative change of friction (default 0.2), motor gains (0.2) and link masses (0.1).
    #[serde(default = "d_twenty")]
    pub friction: f64,
    #[serde(default = "d_twenty")]
    pub gains: f64,
    #[serde(default = "d_ten")]
    pub masses: f64,
    /// Largest slope of the ground (degrees, default 0: level): each world's ground rises by an angle drawn in
    /// [½, 1] × this, toward a direction drawn uniformly.
    #[serde(default, skip_serializing_if = "crate::algo::is_zero")]
    pub slope_deg: f64,
}

/// A link and the world point it should reach.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReachTarget {
    /// The link whose origin reaches (e.g. `r_gripper`).
    pub link: String,
    /// The point in the world (m; the robot stands at the origin, facing +x).
    pub target: [f64; 3],
}

impl ReachTarget {
    pub(crate) fn check(&self, at: &[&str]) -> Vec<ParamError> {
        let path: Vec<&str> = at.iter().copied().chain(["reach"]).collect();
        let mut e = Vec::new();
        if self.link.is_empty() {
            e.push(ParamError::new(&path, "`reach.link` names no link"));
        }
        if !self.target.iter().all(|v| v.is_finite() && v.abs() <= 100.0) {
            e.push(ParamError::new(&path, format!("`reach.target` must be finite and within 100 m, got {:?}", self.target)));
        }
        e
    }

    /// The distance from the link to the target at the end of `run` and the smallest from the trajectory's start
    /// on; an error naming the links there are when the run has no such link.
    pub(crate) fn distances(&self, run: &Run) -> Result<(f64, f64), StageError> {
        let Some(k) = run.link_names.iter().position(|n| *n == self.link) else {
            return Err(StageError::invalid(format!("the robot has no link `{}` to reach with", self.link))
                .with_hint(format!("its links are: {}", run.link_names.join(", "))));
        };
        let d = |i: usize| {
            let p = run.poses[i][k];
            ((p[0] - self.target[0]).powi(2) + (p[1] - self.target[1]).powi(2) + (p[2] - self.target[2]).powi(2)).sqrt()
        };
        let start = run.time_secs.iter().position(|t| *t >= 0.0).unwrap_or(0);
        let end = run.poses.len().saturating_sub(1);
        Ok((d(end), (start..run.poses.len()).map(d).fold(f64::INFINITY, f64::min)))
    }
}

/// How walks are scored: `walk_distance` = forward travel − P, `walk_time` = (target − P) / time to the
/// target, with the penalty P = `drift_penalty`·|sideways travel| + `tilt_penalty`·max(0, largest tilt −
/// `tilt_free`); both 0 after a fall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WalkScoring {
    /// The set distance `walk_time` times (m, default 1).
    #[serde(default = "d_target")]
    pub target: f64,
    /// Score lost per metre of sideways travel (default 0.5).
    #[serde(default = "d_drift")]
    pub drift_penalty: f64,
    /// Tilt from upright that costs nothing (rad, default 0.35, about 20°).
    #[serde(default = "d_tilt_free")]
    pub tilt_free: f64,
    /// Score lost per radian of largest tilt beyond `tilt_free` (default 0).
    #[serde(default)]
    pub tilt_penalty: f64,
}

fn d_target() -> f64 {
    1.0
}
fn d_drift() -> f64 {
    0.5
}
fn d_tilt_free() -> f64 {
    0.35
}

impl Default for WalkScoring {
    fn default() -> Self {
        Self { target: d_target(), drift_penalty: d_drift(), tilt_free: d_tilt_free(), tilt_penalty: 0.0 }
    }
}

impl WalkScoring {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    fn penalty(&self, drift: f64, tilt: f64) -> f64 {
        self.drift_penalty * drift + self.tilt_penalty * (tilt - self.tilt_free).max(0.0)
    }

    pub(crate) fn check(&self, at: &[&str]) -> Vec<ParamError> {
        let mut e = Vec::new();
        for (k, v, lo, hi) in [
            ("target", self.target, 1e-3, 1e3),
            ("drift_penalty", self.drift_penalty, 0.0, 1e3),
            ("tilt_free", self.tilt_free, 0.0, std::f64::consts::FRAC_PI_3),
            ("tilt_penalty", self.tilt_penalty, 0.0, 1e3),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                let path: Vec<&str> = at.iter().copied().chain([k]).collect();
                e.push(ParamError::new(&path, format!("`{k}` must be in [{lo}, {hi}], got {v}")));
            }
        }
        e
    }
}


fn d_worlds() -> usize {
    8
}
fn d_twenty() -> f64 {
    0.2
}
fn d_ten() -> f64 {
    0.1
}

/// Which rapier motor model drives the joints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MotorModelParam {
    #[default]
    Acceleration,
    Force,
}

#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_acceleration(m: &MotorModelParam) -> bool {
    *m == MotorModelParam::Acceleration
}
fn d_one() -> f64 {
    1.0
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_one(v: &f64) -> bool {
    *v == 1.0
}

fn d_step() -> f64 {
    200.0
}
fn d_substeps() -> usize {
    crate::algo::sim::DEFAULT_SUBSTEPS
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_default_substeps(v: &usize) -> bool {
    *v == crate::algo::sim::DEFAULT_SUBSTEPS
}
fn d_stiffness() -> f64 {
    1e5
}
fn d_damping() -> f64 {
    1e3
}
fn d_friction() -> f64 {
    0.8
}
fn d_settle() -> f64 {
    0.5
}
fn d_hold() -> f64 {
    1.0
}

/// The simulated world: the step, the motors, friction, and the still time before and after the motion.
/// `simulate` takes these as params of its own; a `sim` fitness of `pso` takes the same names under `physics:`,
/// with the same defaults, so that a search can score its candidates in the world that will replay them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Physics {
    /// Physics steps per second (default 200).
    #[serde(default = "d_step", skip_serializing_if = "is_d_step")]
    pub step_hz: f64,
    /// Solver substeps per step (1 to 64, default 4).
    #[serde(default = "d_substeps", skip_serializing_if = "is_default_substeps")]
    #[schemars(range(min = 1, max = 64))]
    pub substeps: usize,
    /// Motor stiffness and damping (defaults 1e5 and 1e3).
    #[serde(default = "d_stiffness", skip_serializing_if = "is_d_stiffness")]
    pub stiffness: f64,
    #[serde(default = "d_damping", skip_serializing_if = "is_d_damping")]
    pub damping: f64,
    /// `acceleration` (default) or `force`.
    #[serde(default, skip_serializing_if = "is_acceleration")]
    pub motor: MotorModelParam,
    /// Factor on every joint's URDF effort (default 1).
    #[serde(default = "d_one", skip_serializing_if = "is_one")]
    pub effort_scale: f64,
    /// Coulomb friction of every contact (default 0.8).
    #[serde(default = "d_friction", skip_serializing_if = "is_d_friction")]
    pub friction: f64,
    /// Seconds at the first posture before the motion (default 0.5) and at the last after it (1.0).
    #[serde(default = "d_settle", skip_serializing_if = "is_d_settle")]
    pub settle_secs: f64,
    #[serde(default = "d_hold", skip_serializing_if = "is_d_hold")]
    pub hold_secs: f64,
}

// A value at its default is left out of a `physics:` block's serialization, so that a field added later keeps the
// cache keys of experiments that set others.
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_d_step(v: &f64) -> bool {
    *v == d_step()
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_d_stiffness(v: &f64) -> bool {
    *v == d_stiffness()
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_d_damping(v: &f64) -> bool {
    *v == d_damping()
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_d_friction(v: &f64) -> bool {
    *v == d_friction()
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_d_settle(v: &f64) -> bool {
    *v == d_settle()
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_d_hold(v: &f64) -> bool {
    *v == d_hold()
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            step_hz: d_step(),
            substeps: d_substeps(),
            stiffness: d_stiffness(),
            damping: d_damping(),
            motor: MotorModelParam::Acceleration,
            effort_scale: d_one(),
            friction: d_friction(),
            settle_secs: d_settle(),
            hold_secs: d_hold(),
        }
    }
}

impl Physics {
    pub(crate) fn settings(&self) -> Settings {
        Settings {
            step_hz: self.step_hz,
            substeps: self.substeps,
            stiffness: self.stiffness,
            damping: self.damping,
            friction: self.friction,
            settle_secs: self.settle_secs,
            hold_secs: self.hold_secs,
            force_based: self.motor == MotorModelParam::Force,
            effort_scale: self.effort_scale,
            ..Settings::default()
        }
    }

    /// Each value out of its range, at `at` followed by its name.
    pub(crate) fn check(&self, at: &[&str]) -> Vec<ParamError> {
        let mut e = Vec::new();
        let path = |k: &'static str| -> Vec<&str> { at.iter().copied().chain([k]).collect() };
        for (k, v, lo, hi) in [
            ("step_hz", self.step_hz, 50.0, 2000.0),
            ("stiffness", self.stiffness, 0.0, 1e9),
            ("damping", self.damping, 0.0, 1e9),
            ("friction", self.friction, 0.0, 10.0),
            ("settle_secs", self.settle_secs, 0.0, 60.0),
            ("hold_secs", self.hold_secs, 0.0, 60.0),
            ("effort_scale", self.effort_scale, 0.01, 100.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                e.push(ParamError::new(&path(k), format!("`{k}` must be in [{lo}, {hi}], got {v}")));
            }
        }
        if !(1..=64).contains(&self.substeps) {
            e.push(ParamError::new(&path("substeps"), format!("`substeps` must be in 1..=64, got {}", self.substeps)));
        }
        e
    }
}

impl Params {
    /// The world this stage plays its motion in.
    pub(crate) fn physics(&self) -> Physics {
        Physics {
            step_hz: self.step_hz,
            substeps: self.substeps,
            stiffness: self.stiffness,
            damping: self.damping,
            motor: self.motor,
            effort_scale: self.effort_scale,
            friction: self.friction,
            settle_secs: self.settle_secs,
            hold_secs: self.hold_secs,
        }
    }

    pub(crate) fn settings(&self) -> Settings {
        self.physics().settings()
    }

    pub(crate) fn check(&self, at: &[&str]) -> Vec<ParamError> {
        let mut e = self.physics().check(at);
        let path = |k: &'static str| -> Vec<&str> { at.iter().copied().chain([k]).collect() };
        if let Some(r) = &self.robustness {
            e.extend(r.check(&path("robustness")));
        }
        let walk_at: Vec<&str> = at.iter().copied().chain(["walk_score"]).collect();
        e.extend(self.walk_score.check(&walk_at));
        if let Some(r) = &self.reach {
            e.extend(r.check(at));
        }
        if self.robustness.as_ref().is_some_and(|r| r.score == crate::fitness::SimScore::Reach) && self.reach.is_none() {
            e.push(ParamError::new(&path("robustness"), "a `reach` robustness score needs `reach: { link, target }`"));
        }
        if self.robot.is_empty() {
            e.push(ParamError::new(&path("robot"), "`robot` names no URDF file"));
        }
        e
    }
}

impl TypedStage for Simulate {
    type Params = Params;
    const KIND: &'static str = "simulate";
    const VERSION: u32 = 2;
    const SUMMARY: &'static str = "Plays a servo trajectory on the robot in a physics simulation (rapier3d)";
    const INPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "servo angles over time (from `control_points` or `servo_trajectory`)").optional(),
        Port::new::<Demos>("demos", "or recorded demos: the first one's joint columns are played").optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<SimRun>("run", "every link's pose over time, head height, torso axes, ground contacts"),
        Port::new::<Metrics>("metrics", "final torso orientation, head height, fell, tracking error, rollover and standup scores"),
        Port::new::<FigureSvg>("figure", "head height and torso axes over time"),
        Port::new::<FigurePng>("figure_png", "the same (PNG)"),
        Port::new::<FigureSvg>("filmstrip", "the robot's collision shapes from the side and from above at 8 instants"),
        Port::new::<FigurePng>("filmstrip_png", "the filmstrip (PNG)"),
        Port::new::<PageHtml>("replay", "a self-contained page that replays the run in 3-D with a time slider"),
    ];

    /// The perturbed worlds run in parallel: a core each, up to 8; a rapier world of the Nao needs well under 1 GiB.
    fn resources(p: &Params) -> Resources {
        let worlds = p.robustness.as_ref().map_or(1, |r| r.worlds);
        Resources { cores: u32::try_from(worlds.clamp(1, 8)).unwrap_or(8), memory_mb: 2048, time_minutes: 60 }
    }

    fn files(p: &Params) -> Vec<String> {
        vec![p.robot.clone()]
    }

    fn randomized(p: &Params) -> bool {
        p.robustness.is_some()
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = crate::figures::check_panels(p.panel_width, p.panel_height, p.dpi);
        e.extend(p.check(&[]));
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let trajectory = match (ctx.input_opt::<ServoTrajectory>("trajectory")?, ctx.input_opt::<Demos>("demos")?) {
            (Some(t), None) => t,
            (None, Some(d)) => first_demo(&d)?,
            _ => {
                return Err(StageError::invalid("`simulate` needs one trajectory")
                    .with_hint("wire `trajectory` (a servo trajectory) or `demos`, not both and not neither"));
            }
        };
        let urdf = urdf_text(ctx.files, &p.robot)?;
        let run = simulate(&urdf, &trajectory, p.initial, &p.settings()).map_err(|e| sim_error(&e, &p.robot))?;
        let mut metrics = metrics(&run, p.initial, &p.walk_score);
        if let Some(r) = &p.reach {
            let (end, min) = r.distances(&run)?;
            metrics.values.insert("reach.distance_end".to_owned(), end);
            metrics.values.insert("reach.distance_min".to_owned(), min);
            metrics.values.insert("reach".to_owned(), -end);
        }
        let scoring = crate::fitness::Scoring { walk: &p.walk_score, reach: p.reach.as_ref() };
        if let Some(r) = &p.robustness {
            let seed = ctx.seed()?;
            let worlds: Vec<u64> = (0..r.worlds as u64).collect();
            let links = run.link_names.len();
            let scores = ctx.par_map(&worlds, |&w| {
                if ctx.cancelled() {
                    return Err(StageError::cancelled());
                }
                let settings = p.settings().perturbed(&r.perturbation(), links, seed, w);
                let run = simulate(&urdf, &trajectory, p.initial, &settings).map_err(|e| sim_error(&e, &p.robot))?;
                crate::fitness::sim_score(r.score, &run, &scoring)
            });
            let scores: Vec<f64> = scores.into_iter().collect::<Result<_, _>>()?;
            let ok = scores.iter().filter(|s| **s >= r.success).count();
            metrics.values.insert("robust.success_rate".to_owned(), ok as f64 / scores.len() as f64);
            metrics.values.insert("robust.worst".to_owned(), scores.iter().copied().fold(f64::INFINITY, f64::min));
            metrics.values.insert("robust.p25".to_owned(), quantile(&scores, 0.25));
            metrics.values.insert("robust.median".to_owned(), median(&scores));
            metrics.values.insert("robust.p75".to_owned(), quantile(&scores, 0.75));
            metrics.values.insert("robust.best".to_owned(), scores.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        }
        let svg = figure(&run, (p.panel_width, p.panel_height)).svg()?;
        ctx.output("figure_png", &FigurePng(rasterize(&svg, p.dpi)?))?;
        ctx.output("figure", &FigureSvg(svg.into_bytes()))?;
        let strip = crate::filmstrip::Filmstrip { run: &run, frames: 8, size: (220, 220) }.svg()?;
        ctx.output("filmstrip_png", &FigurePng(rasterize(&strip, p.dpi)?))?;
        ctx.output("filmstrip", &FigureSvg(strip.into_bytes()))?;
        ctx.output("replay", &PageHtml(crate::filmstrip::replay_page(&run, ctx.stage_id).into_bytes()))?;
        ctx.output("metrics", &metrics)?;
        ctx.output("run", &run)
    }
}

impl Robustness {
    /// The range errors of its fields, at `at` (the `robustness` block's path).
    pub(crate) fn check(&self, at: &[&str]) -> Vec<ParamError> {
        let mut e = Vec::new();
        if !(1..=1000).contains(&self.worlds) {
            e.push(ParamError::new(at, format!("`robustness.worlds` must be in 1..=1000, got {}", self.worlds)));
        }
        for (k, v) in [("friction", self.friction), ("gains", self.gains), ("masses", self.masses)] {
            if !(v.is_finite() && (0.0..0.9).contains(&v)) {
                e.push(ParamError::new(at, format!("`robustness.{k}` must be a fraction in [0, 0.9), got {v}")));
            }
        }
        if !self.success.is_finite() {
            e.push(ParamError::new(at, "`robustness.success` must be finite"));
        }
        if !(self.slope_deg.is_finite() && (0.0..=30.0).contains(&self.slope_deg)) {
            e.push(ParamError::new(at, format!("`robustness.slope_deg` must be in [0, 30], got {}", self.slope_deg)));
        }
        e
    }

    /// How far the perturbed worlds stray from the nominal one.
    pub(crate) fn perturbation(&self) -> Perturbation {
        Perturbation { friction: self.friction, gains: self.gains, masses: self.masses, slope_deg: self.slope_deg }
    }
}

/// The `q` quantile of `v`, linear between order statistics (numpy's default).
fn quantile(v: &[f64], q: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return 0.0;
    }
    let h = (v.len() - 1) as f64 * q;
    let (i, f) = (h.floor() as usize, h - h.floor());
    if i + 1 < v.len() { v[i] + f * (v[i + 1] - v[i]) } else { v[i] }
}

pub(crate) fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        f64::midpoint(v[n / 2 - 1], v[n / 2])
    }
}

/// The URDF text among the files the engine read.
pub(crate) fn urdf_text(files: &[FileInput], robot: &str) -> Result<String, StageError> {
    let f = files.iter().find(|f| f.path == robot).or(files.first()).ok_or_else(|| StageError::invalid(format!("no file `{robot}`")))?;
    String::from_utf8(f.read_all()?).map_err(|_| StageError::invalid(format!("`{}` is not UTF-8 text", f.path)))
}

pub(crate) fn sim_error(e: &crate::algo::sim::SimError, robot: &str) -> StageError {
    use crate::algo::sim::SimError;
    match e {
        SimError::UnknownJoint(_) | SimError::NonFiniteTrajectory { .. } => StageError::invalid(e.to_string()).with_hint(format!("the trajectory's joints must be moving joints of `{robot}`")),
        SimError::Urdf(_) | SimError::MissingLink(..) => StageError::invalid(format!("`{robot}`: {e}")),
        SimError::Unstable { .. } => StageError::new(e.to_string()).with_hint("lower the motor `stiffness`, or raise `step_hz` or `substeps`"),
    }
}

/// The first demo's joint columns as a servo trajectory.
fn first_demo(d: &Demos) -> Result<ServoTrajectory, StageError> {
    let demo = d.demos.first().ok_or_else(|| StageError::new("no demos"))?;
    if d.joint_names.is_empty() {
        return Err(StageError::invalid("the demos have no joint columns").with_hint("servo angles are read from `j.NAME` columns"));
    }
    Ok(ServoTrajectory {
        time_secs: demo.time_secs.iter().map(|t| t - demo.time_secs[0]).collect(),
        joint_names: d.joint_names.clone(),
        positions: demo.joints.iter().map(<[f64]>::to_vec).collect(),
    })
}

/// The `rollover` score: (1 − z of the torso's front axis at the end) / 2.
pub(crate) fn rollover_score(run: &Run) -> f64 {
    (1.0 - run.front_z.last().copied().unwrap_or(1.0)) / 2.0
}

/// The `standup` score: the head height at the end, 0 when the torso ends tilted more than 60°.
pub(crate) fn standup_score(run: &Run) -> f64 {
    if run.up_z.last().copied().unwrap_or(0.0) > 0.5 { run.head_height.last().copied().unwrap_or(0.0) } else { 0.0 }
}

fn metrics(run: &Run, initial: InitialPose, scoring: &WalkScoring) -> Metrics {
    let last = |v: &[f64]| v.last().copied().unwrap_or(0.0);
    let mut values = BTreeMap::new();
    values.insert("front_z_end".to_owned(), last(&run.front_z));
    values.insert("up_z_end".to_owned(), last(&run.up_z));
    values.insert("head_height_end".to_owned(), last(&run.head_height));
    values.insert("head_height_min".to_owned(), run.head_height.iter().copied().fold(f64::INFINITY, f64::min));
    values.insert("head_height_max".to_owned(), run.head_height.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    let fell = initial == InitialPose::Standing && last(&run.up_z) < 0.5;
    values.insert("fell".to_owned(), f64::from(u8::from(fell)));
    values.insert("tracking_rms".to_owned(), run.tracking_rms);
    values.insert("tracking_max".to_owned(), run.tracking_max);
    values.insert("rollover".to_owned(), rollover_score(run));
    values.insert("standup".to_owned(), standup_score(run));
    if initial == InitialPose::Standing
        && let Some(w) = walk(run, scoring)
    {
        values.insert("walk.distance".to_owned(), w.distance);
        values.insert("walk.drift".to_owned(), w.drift);
        values.insert("walk.tilt_max".to_owned(), w.tilt_max);
        values.insert("walk.fell".to_owned(), f64::from(u8::from(w.fell)));
        values.insert("walk.heading".to_owned(), w.heading);
        values.insert("walk.reached".to_owned(), f64::from(u8::from(w.at_target.is_some())));
        if let Some(t) = w.at_target {
            values.insert("walk.time_to_target".to_owned(), t.time);
        }
        values.insert("walk_distance".to_owned(), w.distance_score(scoring));
        values.insert("walk_time".to_owned(), w.time_score(scoring));
    }
    Metrics { values }
}

/// How a run from standing walked: the torso's forward (world x) and sideways (|y|) travel from the trajectory's
/// start to the end, its largest tilt from upright (rad), whether it fell (tilted more than 60° at any time), and
/// when (if ever) the forward travel reached the scoring's target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkOutcome {
    pub distance: f64,
    pub drift: f64,
    pub tilt_max: f64,
    pub fell: bool,
    pub at_target: Option<AtTarget>,
    /// How far the torso turned about the vertical (rad, positive to the left), counted through full turns.
    pub heading: f64,
}

/// The walk when its forward travel first reached the target: the time (s, interpolated between recorded states),
/// the sideways travel then and the largest tilt so far.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AtTarget {
    pub time: f64,
    pub drift: f64,
    pub tilt_max: f64,
}

impl WalkOutcome {
    /// The `walk_distance` score: forward distance less the penalties, 0 when the robot fell.
    pub fn distance_score(&self, s: &WalkScoring) -> f64 {
        if self.fell { 0.0 } else { self.distance - s.penalty(self.drift, self.tilt_max) }
    }

    /// The `walk_time` score: (target − penalties at the target) / time to the target, 0 when the robot fell or
    /// never got there.
    pub fn time_score(&self, s: &WalkScoring) -> f64 {
        match self.at_target {
            Some(a) if !self.fell && a.time > 0.0 => (s.target - s.penalty(a.drift, a.tilt_max)) / a.time,
            _ => 0.0,
        }
    }
}

pub fn walk(run: &Run, s: &WalkScoring) -> Option<WalkOutcome> {
    let torso = run.link_names.iter().position(|n| n == "torso")?;
    let start = run.time_secs.iter().position(|t| *t >= 0.0)?;
    let (a, b) = (run.poses.get(start)?[torso], run.poses.last()?[torso]);
    let tilt = |i: usize| run.up_z[i].clamp(-1.0, 1.0).acos();
    let tilt_max = (start..run.up_z.len()).map(tilt).fold(0.0, f64::max);
    let mut at_target = None;
    let mut tilt_so_far: f64 = 0.0;
    for i in start..run.poses.len() {
        tilt_so_far = tilt_so_far.max(tilt(i));
        let x = run.poses[i][torso][0] - a[0];
        if x >= s.target {
            // Between the previous state (short of the target) and this one.
            let (t1, x1) = (run.time_secs[i], x);
            let (t0, x0) = if i > start { (run.time_secs[i - 1], run.poses[i - 1][torso][0] - a[0]) } else { (t1, x1) };
            let f = if x1 > x0 { (s.target - x0) / (x1 - x0) } else { 1.0 };
            let y = |k: usize| run.poses[k][torso][1] - a[1];
            let dy = if i > start { y(i - 1) + f * (y(i) - y(i - 1)) } else { y(i) };
            at_target = Some(AtTarget { time: t0 + f * (t1 - t0) - run.time_secs[start], drift: dy.abs(), tilt_max: tilt_so_far });
            break;
        }
    }
    // The torso's yaw, unwrapped over the recorded states.
    let yaw = |i: usize| {
        let [_, _, _, w, x, y, z] = run.poses[i][torso];
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    };
    let heading = (start + 1..run.poses.len())
        .map(|i| {
            let d = yaw(i) - yaw(i - 1);
            (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
        })
        .sum();
    Some(WalkOutcome {
        distance: b[0] - a[0],
        drift: (b[1] - a[1]).abs(),
        tilt_max,
        fell: tilt_max > std::f64::consts::FRAC_PI_3,
        at_target,
        heading,
    })
}

fn figure(run: &Run, size: (u32, u32)) -> Charts {
    let series = |v: &[f64]| run.time_secs.iter().copied().zip(v.iter().copied()).collect::<Vec<_>>();
    Charts {
        panels: vec![
            Panel {
                title: "head height".into(),
                x_desc: "t (s)".into(),
                y_desc: "m".into(),
                series: vec![Series::line("head", series(&run.head_height), PALETTE[0], 2)],
                log_y: false,
            },
            Panel {
                title: "torso axes, z component (front: +1 on the back, −1 on the front)".into(),
                x_desc: "t (s)".into(),
                y_desc: "z".into(),
                series: vec![
                    Series::line("front axis", series(&run.front_z), PALETTE[1], 2),
                    Series::line("up axis", series(&run.up_z), PALETTE[2], 2),
                ],
                log_y: false,
            },
        ],
        cols: 1,
        size,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_physics_of_simulate_carry_every_field_and_default_to_the_default_world() {
        assert_eq!(Physics::default().settings(), Settings::default());
        assert_eq!(serde_json::to_value(Physics::default()).unwrap(), serde_json::json!({}));
        let p: Params = serde_json::from_value(serde_json::json!({
            "robot": "nao.urdf", "initial": "back", "step_hz": 400.0, "substeps": 2, "stiffness": 5.0, "damping": 0.5,
            "motor": "force", "effort_scale": 3.0, "friction": 0.4, "settle_secs": 0.25, "hold_secs": 2.0
        }))
        .unwrap();
        let want = Physics {
            step_hz: 400.0,
            substeps: 2,
            stiffness: 5.0,
            damping: 0.5,
            motor: MotorModelParam::Force,
            effort_scale: 3.0,
            friction: 0.4,
            settle_secs: 0.25,
            hold_secs: 2.0,
        };
        assert_eq!(p.physics(), want);
        let s = p.settings();
        assert_eq!(
            (s.step_hz, s.substeps, s.stiffness, s.damping, s.force_based, s.effort_scale, s.friction, s.settle_secs, s.hold_secs),
            (400.0, 2, 5.0, 0.5, true, 3.0, 0.4, 0.25, 2.0)
        );
        // The same world read as a `physics:` block, as a `sim` fitness of `pso` takes it.
        let block: Physics = serde_json::from_value(serde_json::to_value(&want).unwrap()).unwrap();
        assert_eq!(block.settings(), s);
    }

    #[test]
    fn substeps_default_to_four_stay_out_of_the_params_hash_and_are_range_checked() {
        let p: Params = serde_json::from_value(serde_json::json!({ "robot": "nao.urdf", "initial": "back" })).unwrap();
        assert_eq!(p.settings().substeps, 4);
        assert!(p.check(&["replay"]).is_empty());
        // Left out when at the default, so that the cache keys of experiments that do not set it stay as they were.
        assert!(serde_json::to_value(&p).unwrap().get("substeps").is_none());
        let two = Params { substeps: 2, ..p.clone() };
        assert_eq!(serde_json::to_value(&two).unwrap()["substeps"], 2);
        assert_eq!(two.settings().substeps, 2);
        for bad in [0, 65] {
            let e = Params { substeps: bad, ..p.clone() }.check(&["replay"]);
            assert_eq!(e.len(), 1, "{e:?}");
            assert_eq!(e[0].path, ["replay", "substeps"]);
            assert!(e[0].message.contains(&format!("got {bad}")), "{}", e[0].message);
        }
    }

    #[test]
    fn perturbed_worlds_stay_within_their_bounds_differ_from_each_other_and_repeat() {
        let base = Settings::default();
        let r = Robustness {
            score: crate::fitness::SimScore::Rollover,
            success: 0.9,
            worlds: 8,
            friction: 0.2,
            gains: 0.2,
            masses: 0.1,
            slope_deg: 0.0,
        };
        let worlds: Vec<Settings> = (0..8).map(|w| base.perturbed(&r.perturbation(), 30, 7, w)).collect();
        for s in &worlds {
            assert!((s.friction / base.friction - 1.0).abs() <= 0.2);
            let g = s.stiffness / base.stiffness;
            assert!((g - 1.0).abs() <= 0.2);
            // Stiffness and damping scale together.
            assert!((s.damping / base.damping - g).abs() < 1e-12);
            assert_eq!(s.mass_scales.len(), 30);
            assert!(s.mass_scales.iter().all(|m| (m - 1.0).abs() <= 0.1));
        }
        assert!(worlds.windows(2).all(|w| w[0] != w[1]));
        assert_eq!(worlds[3], base.perturbed(&r.perturbation(), 30, 7, 3));
        assert_ne!(worlds[3], base.perturbed(&r.perturbation(), 30, 8, 3));
        assert!(worlds.iter().all(|w| w.slope == [0.0, 0.0]));
        // With a slope: the other factors are drawn as before, and the ground's slope lies in [1°, 2°].
        let sloped = Robustness { slope_deg: 2.0, ..r };
        for (w, level) in worlds.iter().enumerate() {
            let s = base.perturbed(&sloped.perturbation(), 30, 7, w as u64);
            assert_eq!((s.friction, &s.mass_scales), (level.friction, &level.mass_scales));
            let angle = s.slope[0].hypot(s.slope[1]).atan().to_degrees();
            assert!((1.0 - 1e-9..=2.0 + 1e-9).contains(&angle), "{angle}");
        }
    }

    /// A run whose torso moves at (0.2, 0.05) m/s for 10 s after 0.5 s of settling, tilted by `tilt(t)`.
    fn straight_run(tilt: impl Fn(f64) -> f64) -> Run {
        let times: Vec<f64> = (-25..=500).map(|i| f64::from(i) / 50.0).collect();
        let moved = |t: f64| t.max(0.0);
        Run {
            link_names: vec!["torso".into()],
            shapes: vec![Vec::new()],
            poses: times.iter().map(|&t| vec![[0.2 * moved(t), 0.05 * moved(t), 0.3, 1.0, 0.0, 0.0, 0.0]]).collect(),
            head_height: vec![0.5; times.len()],
            front_z: vec![0.0; times.len()],
            up_z: times.iter().map(|&t| tilt(t).cos()).collect(),
            ground_contacts: vec![2; times.len()],
            tracking_rms: 0.0,
            tracking_max: 0.0,
            tracking_worst: None,
            joint_gap_max: 0.0,
            time_secs: times,
        }
    }

    #[test]
    fn walk_scores_against_their_closed_forms() {
        let s = WalkScoring::default();
        let w = walk(&straight_run(|_| 0.1), &s).unwrap();
        assert!((w.distance - 2.0).abs() < 1e-12 && (w.drift - 0.5).abs() < 1e-12);
        // 1 m after 5 s, 0.25 m to the side by then.
        let at = w.at_target.unwrap();
        assert!((at.time - 5.0).abs() < 1e-9 && (at.drift - 0.25).abs() < 1e-9, "{at:?}");
        assert!((w.distance_score(&s) - (2.0 - 0.5 * 0.5)).abs() < 1e-12);
        assert!((w.time_score(&s) - (1.0 - 0.5 * 0.25) / 5.0).abs() < 1e-9);
        // A target beyond the walk is never reached: walk_time 0.
        let far = WalkScoring { target: 3.0, ..WalkScoring::default() };
        assert_eq!(walk(&straight_run(|_| 0.1), &far).unwrap().time_score(&far), 0.0);
        // The tilt penalty: 2 per rad beyond 0.35; the tilt rises to 0.55 rad at t = 7 s, after the target.
        let tilted = straight_run(|t| if t < 7.0 { 0.1 } else { 0.55 });
        let p = WalkScoring { tilt_penalty: 2.0, ..WalkScoring::default() };
        let w = walk(&tilted, &p).unwrap();
        assert!((w.distance_score(&p) - (2.0 - 0.25 - 2.0 * 0.2)).abs() < 1e-9, "{}", w.distance_score(&p));
        assert!((w.time_score(&p) - (1.0 - 0.125) / 5.0).abs() < 1e-9);
        assert_eq!(w.heading, 0.0);
        // A fall (70°) zeroes both.
        let fallen = walk(&straight_run(|t| if t < 9.0 { 0.1 } else { 1.22 }), &s).unwrap();
        assert!(fallen.fell);
        assert_eq!((fallen.distance_score(&s), fallen.time_score(&s)), (0.0, 0.0));
    }

    #[test]
    fn the_reach_score_agrees_with_the_arms_forward_kinematics() {
        // The standing Nao moves its right arm forward (shoulder pitch 0, i.e. horizontal); where the simulation puts
        // r_gripper at the end matches forward kinematics of the URDF on the torso's final pose within the motors'
        // tracking error, so a target there scores about 0 and one 0.1 m further about −0.1.
        const NAO: &str = include_str!("../../experiments/robots/nao.urdf");
        let names = ["RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw"];
        let q = [0.0, -0.1, 1.2, 0.3, 0.0];
        let t = ServoTrajectory {
            time_secs: vec![0.0, 1.0, 2.0],
            joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
            positions: vec![vec![1.4, -0.1, 1.2, 0.3, 0.0], q.to_vec(), q.to_vec()],
        };
        let run = simulate(NAO, &t, InitialPose::Standing, &Settings::default()).unwrap();
        let robot = crate::algo::robot::parse_urdf(NAO).unwrap();
        let chain = robot.chain("torso", "r_gripper", &[("RHand", 0.0)]).unwrap();
        let torso = run.link_names.iter().position(|n| n == "torso").unwrap();
        let p = run.poses.last().unwrap()[torso];
        let torso_pose = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(p[0], p[1], p[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(p[3], p[4], p[5], p[6])),
        );
        let hand = (torso_pose * chain.pose(&q)).translation.vector;
        let at = ReachTarget { link: "r_gripper".into(), target: [hand.x, hand.y, hand.z] };
        let (end, min) = at.distances(&run).unwrap();
        // Measured: 1.1 mm.
        assert!(end < 0.003 && min <= end, "end {end}, min {min}");
        let far = ReachTarget { target: [hand.x + 0.1, hand.y, hand.z], ..at.clone() };
        let walk = WalkScoring::default();
        let scoring = crate::fitness::Scoring { walk: &walk, reach: Some(&far) };
        let score = crate::fitness::sim_score(crate::fitness::SimScore::Reach, &run, &scoring).unwrap();
        assert!((score + 0.1).abs() < 0.01, "{score}");
        // A link the robot lacks names the ones it has.
        let e = ReachTarget { link: "r_hand".into(), ..at }.distances(&run).unwrap_err();
        assert_eq!(e.to_string(), "the robot has no link `r_hand` to reach with");
        assert!(e.hint.unwrap().contains("r_gripper"));
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!((quantile(&v, 0.0), quantile(&v, 0.25), quantile(&v, 0.5), quantile(&v, 1.0)), (1.0, 2.0, 3.0, 5.0));
        assert_eq!(quantile(&[1.0, 2.0], 0.25), 1.25);
    }

    #[test]
    fn the_median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }
}
