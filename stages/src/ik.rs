//! `ik`: maps a 3-D task-space trajectory (a reproduction, smoothed or not) to the joint angles of a named chain of
//! a robot, one box-constrained QP per Gauss–Newton iteration (`algo::ik`, clarabel): the tool point's error
//! weighted by the reproduction's precision (so tight parts stay tight), a damping and a posture term, with the
//! joints' position limits (shrunk by `margin`) and speed limits (scaled by `speed_scale`) as hard constraints, so
//! the result never violates them. The trajectory is taken in the chain's base frame (the torso for the Nao).
//!
//! Optionally the tip keeps a fixed orientation (`orientation`), weighted against the position; and optionally the
//! joints follow a joint-space regression learned from the demos' joint angles (`joint_regression`, from
//! `joint_constraints` → `gmm` → `gmr`): the 2007 method's combination of joint-space and task-space constraints,
//! each weighted by its inverse covariance (here at the position level, with a diagonal joint covariance), which
//! decides how the arm uses its redundancy the way the demonstrator did.
//!
//! Outputs: the joint trajectory with the forward kinematics of the result, the same as CSV for a robot-side player
//! (`t`, `j.JOINT` per joint, `x y z`; `load_demos` reads it back), and metrics: task error (largest, mean), the
//! smallest margin to each joint's limits, the largest speed as a fraction of its limit, and the count of limit
//! violations (0 by construction; checked); the executed path's closest approach to each object of the trajectory
//! (`closest.NAME`) and its clearance from each box in `obstacles` (`clearance.NAME`). A target the arm cannot reach within `tolerance` fails the stage with
//! the step, the target and the residual, keeping the outputs for the figures.
//!
//! ```yaml
//! joints:
//!   kind: ik
//!   inputs: { robot: robot/robot, trajectory: smoothed/trajectory }
//!   params:
//!     base: torso
//!     tip: r_gripper
//!     locked: { RHand: 0.0 }
//!     initial: { RShoulderPitch: 1.2, RShoulderRoll: -0.2, RElbowYaw: 1.0, RElbowRoll: 0.6, RWristYaw: 0.0 }
//! ```

use crate::algo::ik::{Limits, Settings, track};
pub use crate::algo::frames::Aabb;
use crate::algo::robot::Chain;
use crate::typed::TypedStage;
use crate::types::{GmrSet, JointCsv, JointTrajectory, Metrics, Reproduction, RobotModel, facts};
use nalgebra::{Matrix3, Vector3};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

pub struct Ik;

/// Params of `ik`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The chain's first link; the trajectory is in its frame.
    pub base: String,
    /// The chain's last link, whose (tool) point follows the trajectory.
    pub tip: String,
    /// Joints on the chain held at a fixed position, rad (e.g. a hand joint that only opens the fingers).
    #[serde(default)]
    pub locked: BTreeMap<String, f64>,
    /// The followed point in the tip link's frame, m (default the link's origin).
    #[serde(default)]
    pub tool: Option<[f64; 3]>,
    /// Joint positions the motion starts from, rad (default: the posture). Joints not named take the posture's.
    #[serde(default)]
    pub initial: BTreeMap<String, f64>,
    /// The posture the redundancy is pulled towards, rad (default: the middle of each joint's range).
    #[serde(default)]
    pub posture: BTreeMap<String, f64>,
    /// `precision` (default): the error is weighted by the reproduction's Σ̂⁻¹ divided by its mean; `uniform`: I.
    #[serde(default)]
    pub weights: Weights,
    /// μ, the pull towards the posture per rad², against a task error measured in mm (default 1e-3).
    #[serde(default = "default_small")]
    pub posture_weight: f64,
    /// λ, the damping of each iteration per rad² (default 1e-3).
    #[serde(default = "default_small")]
    pub damping: f64,
    /// Gauss–Newton iterations per step (default 4).
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    /// Keep this far inside every position limit, rad (default 0).
    #[serde(default)]
    pub margin: f64,
    /// Fraction of each joint's speed limit the motion may use, in (0, 1] (default 1).
    #[serde(default = "one")]
    pub speed_scale: f64,
    /// Largest allowed distance between a target and the reached tool point, m (default 0.005).
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// A fixed orientation the tip link should keep (base frame), e.g. the hand level: `{ quaternion: [w, x, y, z],
    /// weight: 100 }`, the weight per rad² against the task error in mm (100: 0.1 rad costs as much as 1 mm).
    /// A 5-joint arm cannot meet every position and orientation at once; the orientation gives way where it must.
    /// Default none (position only); with one, the metrics add `orientation_error.max` and `.mean` (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<OrientationTarget>,
    /// Weight of the joint-space regression (`joint_regression` input) per rad², against the task error in mm: the
    /// joints are pulled to the learned angles θ̂_t with W_t = Σ̂_t⁻¹ divided by its mean, times this (default 1).
    #[serde(default = "one")]
    pub joint_weight: f64,
    /// Boxes the tool point must stay out of, by name (base frame, m): each gives the metric `clearance.NAME`, the
    /// smallest distance of the executed path to the box (negative inside). Default none.
    #[serde(default)]
    pub obstacles: BTreeMap<String, Aabb>,
}

/// A fixed orientation target for the tip.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OrientationTarget {
    /// Unit quaternion `[w, x, y, z]` of the tip link in the base frame (normalized when read).
    pub quaternion: [f64; 4],
    /// Weight per rad² (default 100).
    #[serde(default = "default_orientation_weight")]
    pub weight: f64,
}

fn default_orientation_weight() -> f64 {
    1e2
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Weights {
    #[default]
    Precision,
    Uniform,
}

fn default_small() -> f64 {
    1e-3
}
fn default_iterations() -> usize {
    4
}
fn one() -> f64 {
    1.0
}
fn default_tolerance() -> f64 {
    0.005
}

/// Slack allowed when checking the result against the limits it was held in.
const LIMIT_TOLERANCE: f64 = 1e-9;

impl TypedStage for Ik {
    type Params = Params;
    const KIND: &'static str = "ik";
    // 2: an iteration stops once it lowers the cost by less than a part in a million; the count of QPs with an
    //    active bound is reported.
    const VERSION: u32 = 2;
    const SUMMARY: &'static str =
        "Maps a 3-D trajectory to a chain's joint angles by one QP per step, within joint position and speed limits";
    const INPUTS: &'static [Port] = &[
        Port::new::<RobotModel>("robot", "the robot (from `load_robot`)"),
        Port::new::<Reproduction>("trajectory", "the 3-D trajectory to follow, in the base link's frame"),
        Port::new::<GmrSet>("joint_regression", "learned joint angles over time, one frame per chain joint (`joint_constraints` → `gmm` → `gmr`)")
            .requiring(&[facts::NEEDS_ON_TIME])
            .optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<JointTrajectory>("joints", "joint positions per step, with their limits and the reached points"),
        Port::new::<JointCsv>("csv", "the joint trajectory as CSV for a robot-side player"),
        Port::new::<Metrics>("metrics", "task error, limit margins, speeds and violations"),
    ];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = Vec::new();
        for (name, v) in [("posture_weight", p.posture_weight), ("damping", p.damping)] {
            if !(v.is_finite() && v >= 0.0) {
                e.push(ParamError::new(&[name], format!("`{name}` must be ≥ 0, got {v}")));
            }
        }
        if !(p.posture_weight + p.damping > 0.0) {
            e.push(ParamError::new(&["damping"], "`damping` and `posture_weight` must not both be 0 (a redundant arm's QP would be singular)"));
        }
        if !(1..=100).contains(&p.iterations) {
            e.push(ParamError::new(&["iterations"], format!("`iterations` must be in 1..=100, got {}", p.iterations)));
        }
        if !(p.margin.is_finite() && p.margin >= 0.0) {
            e.push(ParamError::new(&["margin"], format!("`margin` must be ≥ 0, got {}", p.margin)));
        }
        if !(p.speed_scale > 0.0 && p.speed_scale <= 1.0) {
            e.push(ParamError::new(&["speed_scale"], format!("`speed_scale` must be in (0, 1], got {}", p.speed_scale)));
        }
        if !(p.joint_weight.is_finite() && p.joint_weight > 0.0) {
            e.push(ParamError::new(&["joint_weight"], format!("`joint_weight` must be > 0, got {}", p.joint_weight)));
        }
        if !(p.tolerance.is_finite() && p.tolerance > 0.0) {
            e.push(ParamError::new(&["tolerance"], format!("`tolerance` must be > 0, got {}", p.tolerance)));
        }
        for (field, map) in [("locked", &p.locked), ("initial", &p.initial), ("posture", &p.posture)] {
            for (joint, v) in map {
                if !v.is_finite() {
                    e.push(ParamError::new(&[field, joint], format!("`{field}.{joint}` must be finite, got {v}")));
                }
            }
        }
        for (name, b) in &p.obstacles {
            if !b.is_valid() {
                e.push(ParamError::new(&["obstacles", name], format!("obstacle `{name}` must have finite `min` ≤ `max`")));
            }
        }
        if let Some(o) = &p.orientation {
            let norm = o.quaternion.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(norm.is_finite() && norm > 1e-9) {
                e.push(ParamError::new(&["orientation", "quaternion"], "`orientation.quaternion` must be 4 finite numbers, not all 0"));
            }
            if !(o.weight.is_finite() && o.weight > 0.0) {
                e.push(ParamError::new(&["orientation", "weight"], format!("`orientation.weight` must be > 0, got {}", o.weight)));
            }
        }
        if let Some(t) = p.tool
            && !t.iter().all(|x| x.is_finite())
        {
            e.push(ParamError::new(&["tool"], "`tool` must be 3 finite numbers"));
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let robot = ctx.input::<RobotModel>("robot")?;
        let trajectory = ctx.input::<Reproduction>("trajectory")?;
        let joint_regression = ctx.input_opt::<GmrSet>("joint_regression")?;
        let solved = solve_with(p, &robot, &trajectory, joint_regression.as_ref())?;
        ctx.output("joints", &solved.joints)?;
        ctx.output("csv", &JointCsv(to_csv(&solved.joints).into_bytes()))?;
        ctx.output("metrics", &solved.metrics)?;
        match solved.unreachable {
            Some(e) => Err(e.with_outputs()),
            None => Ok(()),
        }
    }
}

/// What `ik` computes, before it is written.
#[derive(Debug)]
pub struct Solved {
    pub joints: JointTrajectory,
    pub metrics: Metrics,
    /// The failure to report after writing the outputs, when a target is out of reach.
    pub unreachable: Option<StageError>,
}

/// Runs the IK of the stage on in-memory inputs (also for benchmarks).
pub fn solve(p: &Params, robot: &RobotModel, trajectory: &Reproduction) -> Result<Solved, StageError> {
    solve_with(p, robot, trajectory, None)
}

/// The joint-space targets from a regression with one 1-D frame per chain joint, at the trajectory's steps.
fn joint_targets(
    p: &Params,
    chain: &Chain,
    trajectory: &Reproduction,
    g: &GmrSet,
) -> Result<crate::algo::ik::JointTargets, StageError> {
    let steps = trajectory.mean.len();
    if g.time_secs.len() != steps
        || g.time_secs.iter().zip(&trajectory.time_secs).any(|(a, b)| (a - b).abs() > 1e-9 * (1.0 + b.abs()))
    {
        return Err(StageError::invalid(format!(
            "`joint_regression` has {} query times, the trajectory {steps}; they must be the same times",
            g.time_secs.len()
        ))
        .with_hint("give the joint `gmr` the same `samples` as the task-space one, from demos aligned alike"));
    }
    let mut columns = Vec::with_capacity(chain.len());
    for name in &chain.joint_names {
        let Some(f) = g.frames.iter().find(|f| &f.name == name) else {
            let have: Vec<&str> = g.frames.iter().map(|f| f.name.as_str()).collect();
            return Err(StageError::invalid(format!("`joint_regression` has no frame for joint `{name}` (frames: {})", have.join(", ")))
                .with_hint("make it with `joint_constraints` on demos that have every joint of the chain"));
        };
        if f.means.first().map_or(0, Vec::len) != 1 {
            return Err(StageError::invalid(format!("`joint_regression` frame `{name}` is not 1-D")));
        }
        columns.push(f);
    }
    let mut means = vec![vec![0.0; chain.len()]; steps];
    let mut weights = vec![vec![0.0; chain.len()]; steps];
    let mut total = 0.0;
    for (i, f) in columns.iter().enumerate() {
        for t in 0..steps {
            let var = f.covariances[t][0][0];
            if !(var.is_finite() && var > 0.0) {
                return Err(StageError::new(format!("joint `{}`: the learned variance at step {t} is {var}", f.name)));
            }
            means[t][i] = f.means[t][0];
            weights[t][i] = 1.0 / var;
            total += 1.0 / var;
        }
    }
    let mean = total / (steps * chain.len()) as f64;
    for w in weights.iter_mut().flatten() {
        *w *= p.joint_weight / mean;
    }
    Ok(crate::algo::ik::JointTargets { means, weights })
}

/// [`solve`] with the joint-space regression of the 2007 method.
pub fn solve_with(
    p: &Params,
    robot: &RobotModel,
    trajectory: &Reproduction,
    joint_regression: Option<&GmrSet>,
) -> Result<Solved, StageError> {
    let dims = trajectory.mean.first().map_or(0, Vec::len);
    if dims != 3 {
        return Err(StageError::invalid(format!("`ik` follows 3-D trajectories; this one has {dims} dimensions"))
            .with_hint("wire a reproduction of 3-D demos (x y z columns)"));
    }
    let locked: Vec<(&str, f64)> = p.locked.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let chain = robot.chain(&p.base, &p.tip, &locked).map_err(|e| {
        StageError::invalid(e).with_hint(format!("the robot `{}` has links {}", robot.name, some_names(robot.links.iter().map(|l| &l.name))))
    })?;
    if chain.is_empty() {
        return Err(StageError::invalid(format!("the chain from `{}` to `{}` has no moving joint", p.base, p.tip)));
    }
    let limits = limits(p, robot, &chain)?;
    let posture = joint_values(p, robot, &chain, "posture", &p.posture, |i| 0.5 * (limits.lower[i] + limits.upper[i]))?;
    let initial = joint_values(p, robot, &chain, "initial", &p.initial, |i| posture[i])?;
    let targets: Vec<Vector3<f64>> = trajectory.mean.iter().map(|m| Vector3::new(m[0], m[1], m[2])).collect();
    let weights = weights(p.weights, trajectory)?;
    let tool = p.tool.map_or_else(Vector3::zeros, Vector3::from);
    let orientation = p.orientation.as_ref().map(|o| {
        let [w, x, y, z] = o.quaternion;
        (nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)), o.weight)
    });
    let learned = joint_regression.map(|g| joint_targets(p, &chain, trajectory, g)).transpose()?.map(std::sync::Arc::new);
    let settings = Settings {
        damping: p.damping,
        posture_weight: p.posture_weight,
        iterations: p.iterations,
        orientation,
        joint_targets: learned.clone(),
        ..Settings::default()
    };
    let tr = track(&chain, &tool, &limits, &initial, &posture, &trajectory.time_secs, &targets, &weights, &settings)
        .map_err(|e| StageError::new(e.to_string()).with_hint("a QP with box constraints only should always solve; report this"))?;

    let joints = JointTrajectory {
        robot: robot.name.clone(),
        base: p.base.clone(),
        tip: p.tip.clone(),
        time_secs: trajectory.time_secs.clone(),
        joint_names: chain.joint_names.clone(),
        positions: tr.positions.clone(),
        lower: limits.lower.clone(),
        upper: limits.upper.clone(),
        max_speed: limits.max_speed.clone(),
        targets: targets.iter().map(|t| t.as_slice().to_vec()).collect(),
        reached: tr.reached.iter().map(|t| t.as_slice().to_vec()).collect(),
    };
    let mut metrics = metrics(&joints, &tr.residual, tr.solves);
    metrics.values.insert("qp_solves.bounded".into(), tr.bounded as f64);
    if let Some(j) = &learned {
        let errors: Vec<f64> =
            tr.positions.iter().zip(&j.means).flat_map(|(q, m)| q.iter().zip(m).map(|(a, b)| (a - b).abs())).collect();
        metrics.values.insert("joint_error.max".into(), errors.iter().copied().fold(0.0, f64::max));
        metrics.values.insert("joint_error.mean".into(), errors.iter().sum::<f64>() / errors.len().max(1) as f64);
    }
    if !tr.orientation_error.is_empty() {
        let e = &tr.orientation_error;
        metrics.values.insert("orientation_error.max".into(), e.iter().copied().fold(0.0, f64::max));
        metrics.values.insert("orientation_error.mean".into(), e.iter().sum::<f64>() / e.len() as f64);
    }
    // The executed path against the objects (closest approach) and the obstacles (clearance).
    for f in trajectory.frames.iter().filter(|f| f.name != "start" && f.origin.len() == joints.reached.len()) {
        let closest = joints.reached.iter().zip(&f.origin).map(|(x, o)| dist(x, o)).fold(f64::INFINITY, f64::min);
        metrics.values.insert(format!("closest.{}", f.name), closest);
    }
    for (name, b) in &p.obstacles {
        let clearance = joints.reached.iter().map(|x| b.signed_distance(x)).fold(f64::INFINITY, f64::min);
        metrics.values.insert(format!("clearance.{name}"), clearance);
    }
    if metrics.values["violations"] > 0.0 {
        return Err(StageError::new(format!(
            "the joint trajectory violates its limits at {} places; this is a bug",
            metrics.values["violations"]
        )));
    }
    let far: Vec<usize> = (0..tr.residual.len()).filter(|&t| !(tr.residual[t] <= p.tolerance)).collect();
    let unreachable = far.iter().max_by(|&&a, &&b| tr.residual[a].total_cmp(&tr.residual[b])).map(|&t| {
        let x = &targets[t];
        StageError::new(format!(
            "step {t} (t = {:.3} s): target [{:.4}, {:.4}, {:.4}] is out of reach of the chain `{}` → `{}`: the tool point gets to {:.4} m of it (tolerance {} m); {} of {} steps are out of reach",
            trajectory.time_secs[t], x.x, x.y, x.z, p.base, p.tip, tr.residual[t], p.tolerance, far.len(), targets.len()
        ))
        .with_hint("move the objects closer to the robot, check that the trajectory is in the base link's frame, or raise `tolerance`")
    });
    Ok(Solved { joints, metrics, unreachable })
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

fn some_names<'a>(names: impl Iterator<Item = &'a String>) -> String {
    let all: Vec<String> = names.map(|n| format!("`{n}`")).collect();
    if all.len() > 8 { format!("{}, …", all[..8].join(", ")) } else { all.join(", ") }
}

fn limits(p: &Params, robot: &RobotModel, chain: &Chain) -> Result<Limits, StageError> {
    let mut l = Limits::of(robot, chain);
    for (i, &k) in chain.joints.iter().enumerate() {
        let (lo, hi) = (l.lower[i] + p.margin, l.upper[i] - p.margin);
        if lo > hi {
            let j = &robot.joints[k];
            return Err(StageError::invalid(format!(
                "joint `{}` has range [{}, {}]: a margin of {} rad leaves nothing",
                j.name,
                j.lower(),
                j.upper(),
                p.margin
            ))
            .with_hint("lower `margin`"));
        }
        (l.lower[i], l.upper[i]) = (lo, hi);
        l.max_speed[i] *= p.speed_scale;
    }
    Ok(l)
}

/// Per chain joint: the value named in `given`, else `default(i)`; a name not on the chain is an error.
fn joint_values(
    p: &Params,
    robot: &RobotModel,
    chain: &Chain,
    field: &str,
    given: &BTreeMap<String, f64>,
    default: impl Fn(usize) -> f64,
) -> Result<Vec<f64>, StageError> {
    for name in given.keys() {
        if !chain.joint_names.contains(name) {
            let hint = match robot.joint(name) {
                Some(_) => format!("the chain from `{}` to `{}` moves {}", p.base, p.tip, some_names(chain.joint_names.iter())),
                None => match robot.nearest_joint(name) {
                    Some(n) => format!("did you mean `{n}`?"),
                    None => format!("the chain moves {}", some_names(chain.joint_names.iter())),
                },
            };
            return Err(StageError::invalid(format!("`{field}` names joint `{name}`, which the chain does not move")).with_hint(hint));
        }
    }
    Ok(chain.joint_names.iter().enumerate().map(|(i, n)| given.get(n).copied().unwrap_or_else(|| default(i))).collect())
}

/// W_t: the reproduction's precision divided by its mean over the trajectory (trace / 3), or I.
fn weights(kind: Weights, r: &Reproduction) -> Result<Vec<Matrix3<f64>>, StageError> {
    if kind == Weights::Uniform || r.covariance.is_empty() {
        return Ok(vec![Matrix3::identity(); r.mean.len()]);
    }
    let mut w = Vec::with_capacity(r.covariance.len());
    for (t, c) in r.covariance.iter().enumerate() {
        let m = Matrix3::from_fn(|i, j| c[i][j]);
        let inv = m.try_inverse().filter(|i| i.iter().all(|x| x.is_finite())).ok_or_else(|| {
            StageError::new(format!("the trajectory's covariance at step {t} is singular"))
                .with_hint("use `weights: uniform`, or smooth a reproduction whose covariances are positive definite")
        })?;
        w.push(inv);
    }
    let mean = w.iter().map(|m| m.trace() / 3.0).sum::<f64>() / w.len() as f64;
    Ok(w.into_iter().map(|m| m / mean).collect())
}

fn metrics(j: &JointTrajectory, residual: &[f64], solves: usize) -> Metrics {
    let mut v = BTreeMap::new();
    let n = residual.len().max(1) as f64;
    v.insert("task_error.max".into(), residual.iter().copied().fold(0.0, f64::max));
    v.insert("task_error.mean".into(), residual.iter().sum::<f64>() / n);
    let mut violations = 0.0;
    let mut smallest = f64::INFINITY;
    let mut speed_ratio = 0.0_f64;
    for (i, name) in j.joint_names.iter().enumerate() {
        let mut margin = f64::INFINITY;
        for (t, q) in j.positions.iter().enumerate() {
            let m = (q[i] - j.lower[i]).min(j.upper[i] - q[i]);
            margin = margin.min(m);
            if m < -LIMIT_TOLERANCE {
                violations += 1.0;
            }
            if t > 0 {
                let dt = j.time_secs[t] - j.time_secs[t - 1];
                let ratio = (q[i] - j.positions[t - 1][i]).abs() / dt / j.max_speed[i];
                speed_ratio = speed_ratio.max(ratio);
                if ratio > 1.0 + LIMIT_TOLERANCE {
                    violations += 1.0;
                }
            }
        }
        smallest = smallest.min(margin);
        v.insert(format!("margin.{name}"), margin);
    }
    v.insert("margin.smallest".into(), smallest);
    v.insert("speed.largest_fraction".into(), speed_ratio);
    v.insert("violations".into(), violations);
    v.insert("qp_solves".into(), solves as f64);
    Metrics { values: v }
}

/// `t`, `j.JOINT`…, `x y z` (the reached tool point), one row per step.
pub fn to_csv(j: &JointTrajectory) -> String {
    let mut out = String::from("t");
    for n in &j.joint_names {
        let _ = write!(out, ",j.{n}");
    }
    out.push_str(",x,y,z\n");
    for (t, q) in j.positions.iter().enumerate() {
        let _ = write!(out, "{}", j.time_secs[t]);
        for v in q {
            let _ = write!(out, ",{v}");
        }
        for v in &j.reached[t] {
            let _ = write!(out, ",{v}");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::FramePath;

    #[allow(clippy::needless_pass_by_value)] // Called with `json!` literals.
    fn params(extra: serde_json::Value) -> Params {
        let mut v = serde_json::json!({ "base": "torso", "tip": "r_gripper", "locked": { "RHand": 0.0 } });
        v.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        serde_json::from_value(v).unwrap()
    }

    fn nao() -> RobotModel {
        crate::load_robot::parse("nao.urdf", include_bytes!("../../experiments/robots/nao.urdf")).unwrap()
    }

    fn line(from: [f64; 3], to: [f64; 3], steps: usize) -> Reproduction {
        let time_secs: Vec<f64> = (0..steps).map(|i| i as f64 * 0.02).collect();
        let mean = (0..steps)
            .map(|i| {
                let s = i as f64 / (steps - 1) as f64;
                (0..3).map(|k| from[k] + s * (to[k] - from[k])).collect()
            })
            .collect();
        let cov = vec![vec![vec![1e-4, 0.0, 0.0], vec![0.0, 1e-4, 0.0], vec![0.0, 0.0, 1e-4]]; steps];
        Reproduction { time_secs, mean, covariance: cov, frames: vec![FramePath { name: "start".into(), origin: vec![], axis: vec![] }] }
    }

    #[test]
    fn follows_a_reachable_line_within_limits_and_writes_a_csv_load_demos_reads() {
        let r = nao();
        let p = params(serde_json::json!({ "initial": { "RShoulderPitch": 0.8, "RElbowRoll": 0.8 } }));
        // The Nao's hand reaches between about 0.155 m (elbow fully bent) and 0.22 m (stretched) from the shoulder.
        let s = solve(&p, &r, &line([0.17, -0.12, 0.04], [0.15, -0.18, 0.12], 100)).unwrap();
        assert!(s.unreachable.is_none(), "{:?} {:?}", s.unreachable, &s.joints.positions[..3]);
        let m = &s.metrics.values;
        assert!(m["task_error.max"] < 1e-3, "{m:?}");
        assert_eq!(m["violations"], 0.0);
        assert!(m["margin.smallest"] >= 0.0);
        let csv = to_csv(&s.joints);
        assert!(csv.starts_with("t,j.RShoulderPitch,j.RShoulderRoll,j.RElbowYaw,j.RElbowRoll,j.RWristYaw,x,y,z\n"));
        let demos = crate::load_demo_files(&[pipeline::FileInput::from_bytes("arm.csv", csv.into_bytes())], 2).unwrap();
        assert_eq!(demos.joint_names, s.joints.joint_names);
        assert_eq!(&demos.demos[0].joints[37], s.joints.positions[37].as_slice());
    }

    /// A task path from the FK of a known joint motion, and a joint regression of that motion.
    fn demonstrated(r: &RobotModel, steps: usize) -> (Reproduction, GmrSet) {
        let chain = r.chain("torso", "r_gripper", &[("RHand", 0.0)]).unwrap();
        let time_secs: Vec<f64> = (0..steps).map(|i| i as f64 * 0.02).collect();
        let joints = |t: f64| [1.0 - 0.3 * t, -0.4 + 0.1 * t, 0.6 + 0.5 * t, 0.9 - 0.2 * t, 0.3];
        let mean = time_secs.iter().map(|&t| chain.pose(&joints(t)).translation.vector.as_slice().to_vec()).collect();
        let cov = vec![vec![vec![1e-4, 0.0, 0.0], vec![0.0, 1e-4, 0.0], vec![0.0, 0.0, 1e-4]]; steps];
        let traj = Reproduction { time_secs: time_secs.clone(), mean, covariance: cov, frames: vec![] };
        let frames = chain
            .joint_names
            .iter()
            .enumerate()
            .map(|(i, name)| crate::types::FrameGmr {
                name: name.clone(),
                means: time_secs.iter().map(|&t| vec![joints(t)[i]]).collect(),
                covariances: vec![vec![vec![1e-3]]; steps],
            })
            .collect();
        let g = GmrSet {
            time_secs: time_secs.clone(),
            inputs: vec![0],
            queries: time_secs.iter().map(|&t| vec![t]).collect(),
            convention: "total".into(),
            frames,
            coupled: None,
        };
        (traj, g)
    }

    #[test]
    fn a_joint_regression_decides_the_redundancy_as_demonstrated() {
        let r = nao();
        let (traj, g) = demonstrated(&r, 80);
        // Start from the demonstrated posture; the default posture (mid-range) pulls the redundancy elsewhere.
        let p = params(serde_json::json!({ "initial": { "RShoulderPitch": 1.0, "RShoulderRoll": -0.4, "RElbowYaw": 0.6, "RElbowRoll": 0.9, "RWristYaw": 0.3 } }));
        let with = solve_with(&p, &r, &traj, Some(&g)).unwrap();
        let without = solve(&p, &r, &traj).unwrap();
        let m = &with.metrics.values;
        assert!(m["task_error.max"] < 1e-4 && m["joint_error.max"] < 0.01, "{m:?}");
        let drift = |s: &Solved| {
            s.joints.positions.iter().zip(&g.frames[2].means).map(|(q, m)| (q[2] - m[0]).abs()).fold(0.0, f64::max)
        };
        assert!(drift(&without) > 10.0 * drift(&with), "{} vs {}", drift(&without), drift(&with));
        // Wrong times and missing joints are refused.
        let mut short = g.clone();
        short.time_secs.pop();
        assert!(solve_with(&p, &r, &traj, Some(&short)).unwrap_err().message.contains("query times"));
        let mut missing = g.clone();
        missing.frames.remove(1);
        let e = solve_with(&p, &r, &traj, Some(&missing)).unwrap_err();
        assert!(e.is_invalid() && e.message.contains("no frame for joint `RShoulderRoll`"), "{}", e.message);
    }

    #[test]
    fn an_orientation_target_is_followed_and_reported() {
        let r = nao();
        let traj = line([0.17, -0.12, 0.04], [0.15, -0.18, 0.12], 60);
        let free = solve(&params(serde_json::json!({})), &r, &traj).unwrap();
        assert!(!free.metrics.values.contains_key("orientation_error.max"));
        // Keep the orientation the free solution ends with: the error over the path is then small but not 0.
        let chain = r.chain("torso", "r_gripper", &[("RHand", 0.0)]).unwrap();
        let end = chain.pose(free.joints.positions.last().unwrap()).rotation;
        let q = [end.w, end.i, end.j, end.k];
        let kept = solve(&params(serde_json::json!({ "orientation": { "quaternion": q } })), &r, &traj).unwrap();
        let m = &kept.metrics.values;
        assert!(m["orientation_error.max"] < 0.3 && m["task_error.max"] < 0.005, "{m:?}");
        assert!(m["orientation_error.mean"] < free_angle_mean(&free, &chain, &end), "{m:?}");
    }

    fn free_angle_mean(s: &Solved, chain: &Chain, r: &nalgebra::UnitQuaternion<f64>) -> f64 {
        let n = s.joints.positions.len() as f64;
        s.joints.positions.iter().map(|q| chain.pose(q).rotation.angle_to(r)).sum::<f64>() / n
    }

    #[test]
    fn an_unreachable_target_names_the_step_target_and_residual() {
        let r = nao();
        let s = solve(&params(serde_json::json!({})), &r, &line([0.15, -0.10, 0.05], [0.6, -0.10, 0.05], 50)).unwrap();
        let e = s.unreachable.expect("out of reach");
        assert!(e.message.starts_with("step 49 (t = 0.980 s): target [0.6000, -0.1000, 0.0500] is out of reach of the chain `torso` → `r_gripper`"), "{}", e.message);
        assert_eq!(s.metrics.values["violations"], 0.0);
    }

    #[test]
    fn names_that_are_not_on_the_chain_are_invalid_input_with_a_hint() {
        let r = nao();
        let traj = line([0.15, -0.10, 0.05], [0.12, -0.16, 0.10], 10);
        let e = solve(&params(serde_json::json!({ "initial": { "RElbowRol": 0.3 } })), &r, &traj).unwrap_err();
        assert!(e.is_invalid());
        assert_eq!(e.message, "`initial` names joint `RElbowRol`, which the chain does not move");
        assert_eq!(e.hint.as_deref(), Some("did you mean `RElbowRoll`?"));
        let e = solve(&params(serde_json::json!({ "posture": { "LElbowRoll": -0.3 } })), &r, &traj).unwrap_err();
        assert!(e.hint.unwrap().starts_with("the chain from `torso` to `r_gripper` moves `RShoulderPitch`"));
        let e = solve(&params(serde_json::json!({ "tip": "r_hand" })), &r, &traj).unwrap_err();
        assert!(e.is_invalid() && e.message.starts_with("tip link `r_hand` is not in robot `nao`"), "{}", e.message);
    }

    #[test]
    fn signed_distance_to_a_box() {
        let b = Aabb { min: [0.0, 0.0, 0.0], max: [1.0, 2.0, 3.0] };
        assert_eq!(b.signed_distance(&[2.0, 1.0, 1.0]), 1.0);
        assert_eq!(b.signed_distance(&[4.0, 6.0, 1.0]), 5.0);
        assert_eq!(b.signed_distance(&[0.5, 1.0, 2.75]), -0.25);
    }

    #[test]
    fn rejected_params() {
        let bad = |v: serde_json::Value, at: &str| {
            let e = Ik::validate(&params(v));
            assert!(e.iter().any(|e| e.path == [at]), "{e:?}");
        };
        bad(serde_json::json!({ "posture_weight": -1.0 }), "posture_weight");
        let mut nan = params(serde_json::json!({}));
        nan.damping = f64::NAN;
        assert!(Ik::validate(&nan).iter().any(|e| e.path == ["damping"]));
        bad(serde_json::json!({ "damping": 0.0, "posture_weight": 0.0 }), "damping");
        bad(serde_json::json!({ "iterations": 0 }), "iterations");
        bad(serde_json::json!({ "margin": -0.1 }), "margin");
        bad(serde_json::json!({ "speed_scale": 1.5 }), "speed_scale");
        bad(serde_json::json!({ "tolerance": 0.0 }), "tolerance");
        bad(serde_json::json!({ "joint_weight": 0.0 }), "joint_weight");
        let e = Ik::validate(&params(serde_json::json!({ "orientation": { "quaternion": [0.0, 0.0, 0.0, 0.0], "weight": -1.0 } })));
        assert!(e.iter().any(|e| e.path == ["orientation", "quaternion"]) && e.iter().any(|e| e.path == ["orientation", "weight"]));
        assert!(Ik::validate(&params(serde_json::json!({}))).is_empty());
    }
}
