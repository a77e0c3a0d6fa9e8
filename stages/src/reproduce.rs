//! `reproduce`: a trajectory for a new start and new (possibly moving) object positions, by the product of the
//! per-frame GMR Gaussians at every time step (Calinon, Guenter & Billard 2007). Pure.
//!
//! For frame h with new origin o_h(t) and rotation R_h(t) (2-D `angle`, identity otherwise), the frame's target is
//! N(o_h + R_h ŷ_h(t), R_h Σ̂_h(t) R_hᵀ). The product Σ = (Σ_h Σ_h⁻¹)⁻¹, x̂ = Σ Σ_h Σ_h⁻¹ x̂_h makes the tighter constraint
//! win at each time. With a task-parameterized model (`gmm` with `structure: task_parameterized`) the product is
//! taken per component before the regression on time instead (`algo::tpgmm`); the frames' own GMR still gives
//! the reach metrics. An object given as a list of moves jumps to each new pose at `at_secs`, and the trajectory adapts
//! from that step on (the file moved mid-motion, the bin moved at the last step).
//!
//! Metrics: for each frame, the time its constraint is tightest (smallest trace of Σ̂_h: when the demos agree the
//! object is reached) and, then, the distance from the reproduction to what the frame itself predicts,
//! o_h + R_h ŷ_h (`reach.NAME.distance`: the point of the object the demos pass, which need not be its origin),
//! and to the object's origin (`reach.NAME.to_origin`); path length; mean squared jerk.
//! With `reach_tolerance` the stage fails when any `reach.NAME.distance` is larger.
//!
//! ```yaml
//! reproduction:
//!   kind: reproduce
//!   inputs: { regression: gmr/regression }
//!   params:
//!     start: [0.1, 0.5]
//!     objects:
//!       file: [0.5, 0.2]
//!       bin: [{ at_secs: 0, position: [0.8, 0.8] }, { at_secs: 2.0, position: [0.9, 0.3] }]
//!     reach_tolerance: 0.02
//! ```

use crate::algo::frames::{Rotation, WorldFromObject};
use crate::algo::gmr::CovarianceConvention;
use crate::algo::reproduce::{Combined, FrameTrack, combine, place};
use crate::algo::smooth::segment_nearest;
use crate::typed::TypedStage;
use crate::types::{FramePath, GmrSet, Metrics, Reproduction, facts};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub struct Reproduce;

/// Params of `reproduce`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// New start position (required when the model has a `start` frame).
    #[serde(default)]
    pub start: Option<Vec<f64>>,
    /// New pose of every object frame: a position `[x, y]`, or a list of moves `{ at_secs, position, angle }`.
    pub objects: BTreeMap<String, ObjectSpec>,
    /// Largest allowed distance to an object at its reach time (default: no check).
    #[serde(default)]
    pub reach_tolerance: Option<f64>,
    /// Obstacles the trajectory must pass, by object name: a bar from the object's origin (its top) to a fixed
    /// point, `{ obstacle: { bar_to: [0.5, 0.0], width: 0.03 } }`. Each gives the metric `clearance.NAME`, the
    /// smallest distance from the trajectory to the bar's edge (negative when it crosses the bar). Default none.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub obstacles: BTreeMap<String, Bar>,
}

/// Where an object is during reproduction: `[x, y]`, `{ position: [x, y], angle: 0.3 }`, or a list of moves.
#[derive(Clone, Debug, PartialEq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum ObjectSpec {
    /// Fixed position.
    Position(Vec<f64>),
    /// Fixed pose: position and rotation for the whole motion.
    Pose(Pose),
    /// Poses taking effect at given times (the first applies from the start).
    Moves(Vec<Move>),
}

/// A fixed object pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub position: Vec<f64>,
    /// Rotation of the object in radians (2-D; default 0).
    #[serde(default)]
    pub angle: f64,
    /// Rotation of the object as a unit quaternion `[w, x, y, z]` (3-D; default none).
    #[serde(default)]
    pub quaternion: Option<[f64; 4]>,
}

/// The forms an object may be written in, for messages.
const OBJECT_FORMS: &str = "an object is a position `[0.5, 0.5]`, a pose `{ position: [0.5, 0.5], angle: 0.3 }` \
     (or `quaternion: [w, x, y, z]` in 3-D), or a list of moves `[{ at_secs: 0, position: [0.5, 0.5] }, { at_secs: 1.2, position: [0.4, 0.2] }]`";

impl<'de> Deserialize<'de> for ObjectSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = serde_json::Value::deserialize(d)?;
        let fail = |what: &str, e: Option<serde_json::Error>| {
            let why = e.map(|e| format!(" ({e})")).unwrap_or_default();
            D::Error::custom(format!("{what}{why}; {OBJECT_FORMS}"))
        };
        match &v {
            serde_json::Value::Array(items) if items.iter().all(serde_json::Value::is_number) => {
                serde_json::from_value(v).map(Self::Position).map_err(|e| fail("not a position", Some(e)))
            }
            serde_json::Value::Array(items) if items.iter().all(serde_json::Value::is_object) => {
                serde_json::from_value(v).map(Self::Moves).map_err(|e| fail("not a list of moves", Some(e)))
            }
            serde_json::Value::Array(_) => Err(fail("a list that mixes numbers and moves", None)),
            serde_json::Value::Object(_) => {
                serde_json::from_value(v).map(Self::Pose).map_err(|e| fail("not a pose", Some(e)))
            }
            _ => Err(fail("not an object position", None)),
        }
    }
}

/// A bar from an object's origin to a fixed point, `width` wide.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Bar {
    pub bar_to: Vec<f64>,
    /// Width of the bar (default 0: a segment).
    #[serde(default)]
    pub width: f64,
}

/// The field errors of `obstacles:` (here and in `smooth`): each bar's end 2 or 3 finite numbers, its width finite
/// and ≥ 0.
pub(crate) fn check_bars(obstacles: &BTreeMap<String, Bar>) -> Vec<ParamError> {
    let mut errors = Vec::new();
    for (name, b) in obstacles {
        if !(2..=3).contains(&b.bar_to.len()) || !b.bar_to.iter().all(|v| v.is_finite()) {
            errors.push(ParamError::new(&["obstacles", name, "bar_to"], format!("`obstacles.{name}.bar_to` must be 2 or 3 finite numbers")));
        }
        if !(b.width.is_finite() && b.width >= 0.0) {
            errors.push(ParamError::new(&["obstacles", name, "width"], format!("`obstacles.{name}.width` must be a finite number ≥ 0, got {}", b.width)));
        }
    }
    errors
}

/// An object pose from `at_secs` on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Move {
    /// Time the pose takes effect, seconds.
    pub at_secs: f64,
    pub position: Vec<f64>,
    /// Rotation of the object in radians (2-D; default 0).
    #[serde(default)]
    pub angle: f64,
    /// Rotation of the object as a unit quaternion `[w, x, y, z]` (3-D; default none).
    #[serde(default)]
    pub quaternion: Option<[f64; 4]>,
}

impl ObjectSpec {
    fn moves(&self) -> Vec<Move> {
        match self {
            Self::Position(p) => {
                vec![Move { at_secs: f64::NEG_INFINITY, position: p.clone(), angle: 0.0, quaternion: None }]
            }
            Self::Pose(p) => vec![Move {
                at_secs: f64::NEG_INFINITY,
                position: p.position.clone(),
                angle: p.angle,
                quaternion: p.quaternion,
            }],
            Self::Moves(m) => m.clone(),
        }
    }
}

impl TypedStage for Reproduce {
    type Params = Params;
    const KIND: &'static str = "reproduce";
    // 2: reach is measured against the frame's own prediction (`reach.NAME.to_origin` keeps the old measure).
    const VERSION: u32 = 2;
    const SUMMARY: &'static str =
        "Trajectory for new (and moving) object positions: product of the frames' GMR Gaussians";
    const INPUTS: &'static [Port] =
        &[Port::new::<GmrSet>("regression", "per frame GMR mean and covariance").requiring(&[facts::NEEDS_ON_TIME])];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<Reproduction>("trajectory", "mean and covariance per time step"),
        Port::new::<Metrics>("metrics", "reach distances, path length, smoothness"),
    ];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        if let Some(s) = &p.start
            && !s.iter().all(|v| v.is_finite())
        {
            errors.push(ParamError::new(&["start"], "`start` must be finite numbers"));
        }
        for (name, spec) in &p.objects {
            let moves = spec.moves();
            if moves.is_empty() {
                errors.push(ParamError::new(&["objects", name], format!("object `{name}` has an empty list of moves")));
            }
            for m in &moves {
                if !(m.position.iter().all(|v| v.is_finite()) && m.angle.is_finite() && !m.at_secs.is_nan()) {
                    errors.push(ParamError::new(&["objects", name], format!("object `{name}`: values must be finite")));
                }
            }
            for m in &moves {
                if let Some(q) = m.quaternion {
                    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if !((norm - 1.0).abs() < 1e-6) {
                        errors.push(ParamError::new(
                            &["objects", name],
                            format!("object `{name}`: `quaternion` must have norm 1, got {norm}"),
                        ));
                    }
                }
            }
            if moves.windows(2).any(|w| !(w[1].at_secs > w[0].at_secs)) {
                errors.push(ParamError::new(&["objects", name], format!("object `{name}`: `at_secs` must increase")));
            }
        }
        // Every position must have the workspace's dimension, known here already: 2 or 3, the same for all.
        let mut dims: Vec<(String, Vec<String>, usize)> = Vec::new();
        if let Some(s) = &p.start {
            dims.push(("`start`".into(), vec!["start".into()], s.len()));
        }
        for (name, spec) in &p.objects {
            for m in spec.moves() {
                dims.push((format!("object `{name}`"), vec!["objects".into(), name.clone()], m.position.len()));
            }
        }
        if let Some((what, path, n)) = dims.iter().find(|(_, _, n)| !(2..=3).contains(n)) {
            let path: Vec<&str> = path.iter().map(String::as_str).collect();
            errors.push(ParamError::new(&path, format!("{what} has {n} coordinates; positions are 2-D or 3-D")));
        } else if let Some((what, path, n)) = dims.iter().find(|(_, _, n)| *n != dims[0].2) {
            let path: Vec<&str> = path.iter().map(String::as_str).collect();
            errors.push(
                ParamError::new(&path, format!("{what} has {n} coordinates but {} has {}", dims[0].0, dims[0].2))
                    .with_hint("all positions of one reproduction live in the same 2-D or 3-D workspace"),
            );
        }
        errors.extend(check_bars(&p.obstacles));
        if let Some(t) = p.reach_tolerance
            && !(t.is_finite() && t > 0.0)
        {
            errors.push(ParamError::new(&["reach_tolerance"], format!("`reach_tolerance` must be > 0, got {t}")));
        }
        errors
    }

    /// When the regression's frames are known at load time, every object must be one of them and every frame
    /// must have a position: the mismatch is an error before anything runs.
    fn check_inputs(p: &Params, inputs: &[&pipeline::Facts]) -> Vec<ParamError> {
        let mut errors = Vec::new();
        // Positions must have the model's dimension when it is known (synthetic demos are 2-D).
        if let Some(dims) = inputs.first().and_then(|f| f.values(facts::DIMS)).and_then(|d| d.first()?.parse::<usize>().ok()) {
            let mut positions: Vec<(Vec<&str>, String, usize)> = Vec::new();
            if let Some(s) = &p.start {
                positions.push((vec!["start"], "`start`".into(), s.len()));
            }
            for (name, spec) in &p.objects {
                for m in spec.moves() {
                    positions.push((vec!["objects", name.as_str()], format!("object `{name}`"), m.position.len()));
                }
            }
            if let Some((path, what, n)) = positions.iter().find(|(_, _, n)| *n != dims) {
                errors.push(
                    ParamError::new(path, format!("{what} has {n} coordinates but the model is {dims}-D"))
                        .with_hint(format!("give {dims} numbers")),
                );
            }
        }
        let Some(frames) = inputs.first().and_then(|f| f.values(facts::FRAMES)) else { return errors };
        for name in p.objects.keys() {
            if !frames.contains(name) {
                errors.push(
                    ParamError::new(
                        &["objects", name],
                        format!("object `{name}` is not a frame of the model (frames: {})", frames.join(", ")),
                    )
                    .with_hint(match pipeline::diag::nearest(name, frames.iter().map(String::as_str)) {
                        Some(near) => format!("did you mean `{near}`?"),
                        None => "name the objects as `task_constraints` does".to_owned(),
                    }),
                );
            }
        }
        for f in frames {
            let missing = match f.as_str() {
                "world" => false,
                "start" => p.start.is_none(),
                other => !p.objects.contains_key(other),
            };
            if missing {
                let (path, hint) = if f == "start" {
                    (vec!["start"], "add `start: [x, y]`".to_owned())
                } else {
                    (vec!["objects"], format!("add `{f}: [x, y]` under `objects`"))
                };
                errors.push(
                    ParamError::new(&path, format!("the model has a frame `{f}` but no position is given for it"))
                        .with_hint(hint),
                );
            }
        }
        errors
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let set: GmrSet = ctx.input("regression")?;
        let (traj, metrics) = reproduce(&set, p)?;
        ctx.output("trajectory", &traj)?;
        ctx.output("metrics", &metrics)?;
        // A missed target fails the stage, but its trajectory is kept so that the figures show what went wrong.
        check_reach(&set, &metrics, p).map_err(StageError::with_outputs)
    }
}

/// Combines the frames at every time step and measures the result.
pub fn reproduce(set: &GmrSet, p: &Params) -> Result<(Reproduction, Metrics), StageError> {
    if set.inputs != [0] {
        return Err(StageError::invalid(format!("the regression conditions on dimensions {:?}, not on time", set.inputs))
            .with_hint("wire a `gmr` with the default `inputs: [0]`"));
    }
    let dims = set.frames.first().and_then(|f| f.means.first()).map_or(0, Vec::len);
    let n = set.time_secs.len();
    for f in &set.frames {
        if f.means.len() != n || f.covariances.len() != n {
            return Err(StageError::invalid(format!("frame `{}` has {} steps, the query has {n}", f.name, f.means.len())));
        }
        if f.means.iter().any(|m| m.len() != dims)
            || f.covariances.iter().any(|c| c.len() != dims || c.iter().any(|r| r.len() != dims))
        {
            return Err(StageError::invalid(format!(
                "frame `{}` is not {dims}-D like frame `{}`",
                f.name, set.frames[0].name
            )));
        }
    }
    for name in p.objects.keys() {
        if !set.frames.iter().any(|f| &f.name == name) {
            let known: Vec<&str> = set.frames.iter().map(|f| f.name.as_str()).collect();
            return Err(StageError::invalid(format!(
                "`objects.{name}`: the model has no frame `{name}` (frames: {})",
                known.join(", ")
            )));
        }
    }
    let mut paths = Vec::new();
    for f in &set.frames {
        let moves = if f.name == "world" && !p.objects.contains_key("world") {
            // The world frame's origin is the world's: no position to give.
            vec![Move { at_secs: f64::NEG_INFINITY, position: vec![0.0; dims], angle: 0.0, quaternion: None }]
        } else if f.name == "start" {
            match &p.start {
                Some(s) => vec![Move { at_secs: f64::NEG_INFINITY, position: s.clone(), angle: 0.0, quaternion: None }],
                None => {
                    return Err(StageError::invalid("the model has a `start` frame but `start` is not given")
                        .with_hint("add `start: [x, y]`"));
                }
            }
        } else {
            match p.objects.get(&f.name) {
                Some(spec) => spec.moves(),
                None => {
                    return Err(StageError::invalid(format!("no position for object `{}`", f.name))
                        .with_hint(format!("add `objects: {{ {}: [x, y] }}`", f.name)));
                }
            }
        };
        if moves.iter().any(|m| m.quaternion.is_some()) && dims != 3
            || moves.iter().any(|m| m.angle != 0.0) && dims != 2
        {
            return Err(StageError::invalid(format!(
                "frame `{}`: `angle` is for 2-D models and `quaternion` for 3-D; the model is {dims}-D",
                f.name
            )));
        }
        if let Some(m) = moves.iter().find(|m| m.position.len() != dims) {
            return Err(StageError::invalid(format!(
                "frame `{}`: position has {} numbers, the model is {dims}-D",
                f.name,
                m.position.len()
            )));
        }
        paths.push(moves);
    }
    let tracks: Vec<FrameTrack<'_>> =
        set.frames.iter().map(|f| FrameTrack { means: &f.means, covariances: &f.covariances }).collect();
    let pose = |h: usize, i: usize| world_from_object(pose_at(&paths[h], set.time_secs[i]));
    let singular = |i: usize, e: &dyn std::fmt::Display| {
        StageError::new(format!("at t = {:.3} s: {e}", set.time_secs[i]))
            .with_hint("a frame's covariance is singular; raise `reg_covar` in `gmm`")
    };
    let combined = match &set.coupled {
        // Task-parameterized: the product per component, then GMR on time; the frames' own GMR gives the targets.
        Some(model) => {
            let convention = match set.convention.as_str() {
                "calinon2007" => CovarianceConvention::Calinon2007,
                _ => CovarianceConvention::TotalCovariance,
            };
            let (mean, covariance) =
                crate::algo::tpgmm::reproduce(model, dims, set.frames.len(), &set.time_secs, &pose, convention)
                    .map_err(|(i, e)| singular(i, &e))?;
            Combined { mean, covariance, ..place(&tracks, n, &pose) }
        }
        None => combine(&tracks, n, dims, &pose).map_err(|(i, e)| singular(i, &e))?,
    };
    let traj = Reproduction {
        time_secs: set.time_secs.clone(),
        mean: combined.mean,
        covariance: combined.covariance,
        frames: set
            .frames
            .iter()
            .zip(combined.origins.into_iter().zip(combined.axes))
            .map(|(f, (origin, axes))| {
                // Axes are kept only for a frame that is turned at some step (unturned steps get e₁).
                let turned = axes.iter().any(Option::is_some);
                let e1 = |d: usize| (0..d).map(|i| if i == 0 { 1.0 } else { 0.0 }).collect::<Vec<f64>>();
                let axis = if turned { axes.into_iter().map(|a| a.unwrap_or_else(|| e1(dims))).collect() } else { Vec::new() };
                FramePath { name: f.name.clone(), origin, axis }
            })
            .collect(),
    };
    let mut metrics = measure(set, &traj, &combined.targets);
    for (name, bar) in &p.obstacles {
        let Some(frame) = traj.frames.iter().find(|f| &f.name == name) else {
            return Err(StageError::invalid(format!("`obstacles.{name}`: the model has no frame `{name}`")));
        };
        if bar.bar_to.len() != dims {
            return Err(StageError::invalid(format!("`obstacles.{name}.bar_to` has {} numbers, the model is {dims}-D", bar.bar_to.len())));
        }
        let clearance = traj
            .mean
            .iter()
            .zip(&frame.origin)
            .map(|(x, top)| segment_nearest(x, top, &bar.bar_to).0 - bar.width / 2.0)
            .fold(f64::INFINITY, f64::min);
        metrics.values.insert(format!("clearance.{name}"), clearance);
    }
    Ok((traj, metrics))
}

/// With `reach_tolerance`: fails naming the first frame the reproduction misses by more.
pub fn check_reach(set: &GmrSet, metrics: &Metrics, p: &Params) -> Result<(), StageError> {
    let Some(tol) = p.reach_tolerance else { return Ok(()) };
    for f in &set.frames {
        let d = metrics.values[&format!("reach.{}.distance", f.name)];
        if !(d <= tol) {
            let at = metrics.values[&format!("reach.{}.at_secs", f.name)];
            return Err(StageError::new(format!(
                "the reproduction misses `{}` by {d:.4} at t = {at:.2} s, more than `reach_tolerance` = {tol}",
                f.name
            ))
            .with_hint("the target may be outside what the demos cover; try fewer components or more demos"));
        }
    }
    Ok(())
}

fn pose_at(moves: &[Move], t: f64) -> &Move {
    moves.iter().rev().find(|m| m.at_secs <= t).unwrap_or(&moves[0])
}

/// The object's pose from a move: turned by a 3-D unit quaternion or a non-zero 2-D angle, else only placed.
fn world_from_object(m: &Move) -> WorldFromObject {
    let rotation = match m.quaternion {
        Some(q) => Rotation::Spatial(q),
        None if m.angle != 0.0 => Rotation::Planar(m.angle),
        None => Rotation::Identity,
    };
    WorldFromObject { origin: m.position.clone(), rotation }
}

/// Mean squared third difference of a path per unit time³ (0 for fewer than 4 steps); `smooth` reports the same.
pub fn mean_squared_jerk(x: &[Vec<f64>], dt: f64) -> f64 {
    let n = x.len();
    if n < 4 {
        return 0.0;
    }
    (0..n - 3)
        .map(|i| {
            (0..x[i].len())
                .map(|d| {
                    let j = (x[i + 3][d] - 3.0 * x[i + 2][d] + 3.0 * x[i + 1][d] - x[i][d]) / dt.powi(3);
                    j * j
                })
                .sum::<f64>()
        })
        .sum::<f64>()
        / (n - 3) as f64
}

/// Reach distances, path length and mean squared jerk of a reproduction.
/// `targets[h][i]` is frame h's own prediction in the world at step i, o_h + R_h ŷ_h.
pub fn measure(set: &GmrSet, traj: &Reproduction, targets: &[Vec<Vec<f64>>]) -> Metrics {
    let mut values = BTreeMap::new();
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt();
    for (h, f) in set.frames.iter().enumerate() {
        let trace = |i: usize| (0..f.covariances[i].len()).map(|a| f.covariances[i][a][a]).sum::<f64>();
        let i = (0..set.time_secs.len()).min_by(|&a, &b| trace(a).total_cmp(&trace(b)).then(a.cmp(&b))).unwrap_or(0);
        values.insert(format!("reach.{}.at_secs", f.name), set.time_secs[i]);
        // Against what the constraint itself predicts then (the point of the object the demos pass), not the
        // object's origin, which a task may never touch (a pen on a sheet).
        values.insert(format!("reach.{}.distance", f.name), dist(&traj.mean[i], &targets[h][i]));
        values.insert(format!("reach.{}.to_origin", f.name), dist(&traj.mean[i], &traj.frames[h].origin[i]));
    }
    let length: f64 = traj.mean.windows(2).map(|w| dist(&w[0], &w[1])).sum();
    values.insert("path_length".into(), length);
    let n = traj.mean.len();
    if n >= 4 {
        let dt = (traj.time_secs[n - 1] - traj.time_secs[0]) / (n - 1) as f64;
        values.insert("mean_squared_jerk".into(), mean_squared_jerk(&traj.mean, dt));
    }
    Metrics { values }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_segment() {
        assert_eq!(segment_nearest(&[0.0, 1.0], &[-1.0, 0.0], &[1.0, 0.0]).0, 1.0);
        assert_eq!(segment_nearest(&[4.0, 4.0], &[-1.0, 0.0], &[1.0, 0.0]).0, 5.0);
        assert_eq!(segment_nearest(&[3.0, 0.0], &[1.0, 0.0], &[1.0, 0.0]).0, 2.0);
    }
    use crate::types::FrameGmr;

    fn set() -> GmrSet {
        // Frame `a` is tight early, frame `b` tight late; both predict "at the object" (ŷ = 0).
        let var_a = [0.01, 1.0, 100.0];
        let var_b = [100.0, 1.0, 0.01];
        let frame = |name: &str, v: [f64; 3]| FrameGmr {
            name: name.into(),
            means: vec![vec![0.0, 0.0]; 3],
            covariances: v.iter().map(|s| vec![vec![*s, 0.0], vec![0.0, *s]]).collect(),
        };
        GmrSet {
            time_secs: vec![0.0, 1.0, 2.0],
            inputs: vec![0],
            queries: vec![vec![0.0], vec![1.0], vec![2.0]],
            convention: "total".into(),
            frames: vec![frame("a", var_a), frame("b", var_b)],
            coupled: None,
        }
    }

    fn params(b: ObjectSpec) -> Params {
        Params {
            start: None,
            objects: BTreeMap::from([("a".into(), ObjectSpec::Position(vec![0.0, 0.0])), ("b".into(), b)]),
            reach_tolerance: None,
            obstacles: BTreeMap::new(),
        }
    }

    #[test]
    fn product_weights_by_precision_at_each_step() {
        let (traj, metrics) = reproduce(&set(), &params(ObjectSpec::Position(vec![1.0, 0.0]))).unwrap();
        // Middle step: equal variances → halfway. First step: 0.01 vs 100 → 1/(1 + 1e4) of the way.
        assert!((traj.mean[1][0] - 0.5).abs() < 1e-12);
        assert!((traj.mean[0][0] - 0.01 / 100.01).abs() < 1e-12);
        assert!((traj.covariance[1][0][0] - 0.5).abs() < 1e-12);
        assert_eq!(metrics.values["reach.a.at_secs"], 0.0);
        assert_eq!(metrics.values["reach.b.at_secs"], 2.0);
        assert!(metrics.values["reach.b.distance"] < 1e-3);
    }

    #[test]
    fn moving_object_changes_the_trajectory_from_that_step() {
        let still = reproduce(&set(), &params(ObjectSpec::Position(vec![1.0, 0.0]))).unwrap().0;
        let moved = ObjectSpec::Moves(vec![
            Move { at_secs: 0.0, position: vec![1.0, 0.0], angle: 0.0, quaternion: None },
            Move { at_secs: 2.0, position: vec![1.0, 1.0], angle: 0.0, quaternion: None },
        ]);
        let (traj, _) = reproduce(&set(), &params(moved)).unwrap();
        assert_eq!(traj.mean[..2], still.mean[..2]);
        assert!((traj.mean[2][1] - 100.0 / 100.01).abs() < 1e-12);
    }

    #[test]
    fn missing_objects_and_tolerance() {
        let mut p = params(ObjectSpec::Position(vec![1.0, 0.0]));
        p.objects.remove("b");
        let e = reproduce(&set(), &p).unwrap_err();
        assert_eq!(e.message, "no position for object `b`");
        assert!(e.is_invalid(), "an input to fix: exit 2");
        let mut far = params(ObjectSpec::Position(vec![1.0, 0.0]));
        far.reach_tolerance = Some(1e-9);
        let (_, metrics) = reproduce(&set(), &far).unwrap();
        let e = check_reach(&set(), &metrics, &far).unwrap_err();
        assert!(e.message.starts_with("the reproduction misses"));
        assert!(!e.is_invalid(), "a failed computation: exit 1");
    }

    #[test]
    fn rotated_object_frames_map_constraints_back_to_the_world() {
        // One 3-D frame whose constraint says "1 along the object's x"; the object is turned 90° about z.
        let set = GmrSet {
            time_secs: vec![0.0],
            inputs: vec![0],
            queries: vec![vec![0.0]],
            convention: "total".into(),
            frames: vec![FrameGmr {
                name: "cup".into(),
                means: vec![vec![1.0, 0.0, 0.0]],
                covariances: vec![vec![vec![1.0, 0.0, 0.0], vec![0.0, 2.0, 0.0], vec![0.0, 0.0, 3.0]]],
            }],
            coupled: None,
        };
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let spec = ObjectSpec::Moves(vec![Move {
            at_secs: 0.0,
            position: vec![1.0, 1.0, 1.0],
            angle: 0.0,
            quaternion: Some([h, 0.0, 0.0, h]),
        }]);
        let p = Params {
            start: None,
            objects: BTreeMap::from([("cup".into(), spec)]),
            reach_tolerance: None,
            obstacles: BTreeMap::new(),
        };
        let (traj, _) = reproduce(&set, &p).unwrap();
        let expect = [1.0, 2.0, 1.0];
        assert!(traj.mean[0].iter().zip(expect).all(|(a, b)| (a - b).abs() < 1e-12), "{:?}", traj.mean[0]);
        // Variances along the object's x and y swap in the world.
        assert!((traj.covariance[0][0][0] - 2.0).abs() < 1e-12 && (traj.covariance[0][1][1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn objects_are_written_as_positions_poses_or_moves_and_bad_forms_say_which_are_accepted() {
        let pose: ObjectSpec =
            serde_json::from_value(serde_json::json!({ "position": [0.5, 0.5], "angle": 0.3 })).unwrap();
        let moves: ObjectSpec =
            serde_json::from_value(serde_json::json!([{ "at_secs": 0.0, "position": [0.5, 0.5], "angle": 0.3 }]))
                .unwrap();
        assert_eq!(pose.moves()[0].position, moves.moves()[0].position);
        assert_eq!(pose.moves()[0].angle, 0.3);
        // A pose applies from the start, as a plain position does.
        assert_eq!(pose.moves()[0].at_secs, f64::NEG_INFINITY);
        for bad in
            [serde_json::json!("left"), serde_json::json!([0.5, { "x": 1 }]), serde_json::json!({ "pos": [1, 2] })]
        {
            let e = serde_json::from_value::<ObjectSpec>(bad.clone()).unwrap_err().to_string();
            assert!(e.contains("a pose `{ position: [0.5, 0.5], angle: 0.3 }`"), "{bad}: {e}");
            assert!(!e.contains("untagged"), "{e}");
        }
    }

    #[test]
    fn reach_is_measured_against_what_the_frame_predicts_not_the_object_origin() {
        // One frame that says "0.3 to the right of the object" most tightly at t = 1 (a pen on a sheet).
        let f = FrameGmr {
            name: "sheet".into(),
            means: vec![vec![0.3, 0.0]; 3],
            covariances: [1.0, 0.01, 1.0].iter().map(|s| vec![vec![*s, 0.0], vec![0.0, *s]]).collect(),
        };
        let set = GmrSet {
            time_secs: vec![0.0, 1.0, 2.0],
            inputs: vec![0],
            queries: vec![vec![0.0], vec![1.0], vec![2.0]],
            convention: "total".into(),
            frames: vec![f],
            coupled: None,
        };
        let p = Params {
            start: None,
            objects: BTreeMap::from([("sheet".into(), ObjectSpec::Position(vec![1.0, 1.0]))]),
            reach_tolerance: Some(0.01),
            obstacles: BTreeMap::new(),
        };
        let (_, m) = reproduce(&set, &p).unwrap();
        assert_eq!(m.values["reach.sheet.at_secs"], 1.0);
        assert!(m.values["reach.sheet.distance"] < 1e-12, "{:?}", m.values);
        assert!((m.values["reach.sheet.to_origin"] - 0.3).abs() < 1e-12);
        assert!(check_reach(&set, &m, &p).is_ok(), "the check uses the predicted point");
    }

    #[test]
    fn positions_must_share_one_dimension() {
        let mut p = params(ObjectSpec::Position(vec![0.5]));
        assert!(Reproduce::validate(&p)[0].message.contains("has 1 coordinates"), "{:?}", Reproduce::validate(&p));
        p = params(ObjectSpec::Position(vec![0.5, 0.5, 0.5]));
        p.start = Some(vec![0.1, 0.2]);
        let e = &Reproduce::validate(&p)[0];
        assert!(e.message.contains("has 3 coordinates but `start` has 2"), "{}", e.message);
    }

    #[test]
    fn rejected_params() {
        let mut p = params(ObjectSpec::Moves(vec![]));
        assert_eq!(Reproduce::validate(&p)[0].path, ["objects", "b"]);
        p = params(ObjectSpec::Moves(vec![
            Move { at_secs: 1.0, position: vec![0.0, 0.0], angle: 0.0, quaternion: None },
            Move { at_secs: 0.5, position: vec![0.0, 0.0], angle: 0.0, quaternion: None },
        ]));
        assert_eq!(Reproduce::validate(&p)[0].path, ["objects", "b"]);
        p = params(ObjectSpec::Moves(vec![Move {
            at_secs: 0.0,
            position: vec![0.0, 0.0, 0.0],
            angle: 0.0,
            quaternion: Some([1.0, 1.0, 0.0, 0.0]),
        }]));
        assert_eq!(Reproduce::validate(&p)[0].path, ["objects", "b"]);
        p = params(ObjectSpec::Position(vec![f64::NAN, 0.0]));
        assert_eq!(Reproduce::validate(&p)[0].path, ["objects", "b"]);
        p = params(ObjectSpec::Position(vec![0.0, 0.0]));
        p.reach_tolerance = Some(0.0);
        assert_eq!(Reproduce::validate(&p)[0].path, ["reach_tolerance"]);
        p.start = Some(vec![f64::INFINITY]);
        assert_eq!(Reproduce::validate(&p)[0].path, ["start"]);
    }
}
