//! `smooth`: turns a reproduction's jagged product of Gaussians into a trajectory a robot can follow, by
//! precision-weighted tracking with a control cost as a QP (`algo::smooth`, solved by clarabel): tight parts of the
//! reproduction stay tight, loose parts give way to smoothness. Hard constraints: the start (the given one, else
//! the start the reproduction was asked for, which its product of Gaussians may miss), rest at both ends, an optional goal, per-axis speed and acceleration bounds, an
//! optional workspace box, and obstacles to keep out of: bars from a frame's origin (its top, moving with the object)
//! to a fixed base, as `reproduce` measures them, each step at least `clearance` from the bar's edge (the path goes
//! over a bar it would cross). Works for 2-D and 3-D. Pure.
//!
//! Metrics: tracking error (largest distance, and the precision-weighted RMS), mean squared jerk and the largest
//! turn between consecutive steps before and after, the largest speed and acceleration, and whether every bound
//! holds (a bound that does not hold to 1e-6 fails the stage, keeping the outputs for the figures); per obstacle
//! `clearance.NAME`, the smallest distance from a step to the bar's edge, before (`before.clearance.NAME`) and after;
//! per frame `end.NAME.to_origin`, the distance from the last step to the frame's origin (the goal reached or not).
//!
//! ```yaml
//! smoothed:
//!   kind: smooth
//!   inputs: { trajectory: reproduction/trajectory }
//!   params: { control_weight: 1.0e-4, max_speed: 2.0, start: [0.0, 0.0] }
//! ```

use crate::algo::smooth::{Control, KeepOut, Problem, segment_nearest, smooth};
use crate::reproduce::{Bar, check_bars, mean_squared_jerk};
use crate::typed::TypedStage;
use crate::types::{Metrics, Reproduction};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub struct Smooth;

/// Params of `smooth`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The penalized control: `acceleration` (default, a double integrator) or `jerk` (a triple one).
    #[serde(default)]
    pub control: ControlParam,
    /// Weight r of the control cost r·Δτ·Σ‖u‖² (normalized time) against the tracking cost weighted by the
    /// reproduction's precisions divided by their mean (default 1e-4; larger is smoother).
    #[serde(default = "default_weight")]
    pub control_weight: f64,
    /// Where the motion starts (a hard constraint; default: the reproduction's `start`, else its first point).
    #[serde(default)]
    pub start: Option<Vec<f64>>,
    /// Where the motion must end (a hard constraint; default none).
    #[serde(default)]
    pub goal: Option<Vec<f64>>,
    /// Zero velocity at both ends (default true).
    #[serde(default = "yes")]
    pub rest: bool,
    /// Largest speed along each axis, units/s (default none).
    #[serde(default)]
    pub max_speed: Option<f64>,
    /// Largest acceleration along each axis, units/s² (default none).
    #[serde(default)]
    pub max_acceleration: Option<f64>,
    /// A box the whole motion stays in (default none).
    #[serde(default)]
    pub workspace: Option<Workspace>,
    /// Obstacles every step keeps out of, by frame name, as in `reproduce`: a bar from the frame's origin (its top)
    /// to a fixed point, `{ obstacle: { bar_to: [0.5, 0.0], width: 0.03 } }` (default none).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub obstacles: BTreeMap<String, Bar>,
    /// Smallest distance from every step to each obstacle's edge (default 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance: Option<f64>,
}

/// Clearance kept from obstacles when `clearance` is not given.
const DEFAULT_CLEARANCE: f64 = 0.01;

/// An axis-aligned box.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ControlParam {
    #[default]
    Acceleration,
    Jerk,
}

fn default_weight() -> f64 {
    1e-4
}
fn yes() -> bool {
    true
}

/// Most steps a smoothed trajectory may have (the QP has steps × dimensions variables).
const MAX_STEPS: usize = 20_000;
/// Slack allowed when checking that the solution meets its bounds.
const BOUND_TOLERANCE: f64 = 1e-6;

impl TypedStage for Smooth {
    type Params = Params;
    const KIND: &'static str = "smooth";
    // 2: the start defaults to the reproduction's `start` frame.
    // 3: the distance from the end to every frame's origin (`end.NAME.to_origin`); obstacles to keep out of.
    const VERSION: u32 = 3;
    const SUMMARY: &'static str =
        "Smooths a reproduction by precision-weighted tracking with a control cost, as a QP with hard bounds";
    const INPUTS: &'static [Port] = &[Port::new::<Reproduction>("trajectory", "the reproduction to follow")];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<Reproduction>("trajectory", "the smoothed trajectory (covariances are the followed ones)"),
        Port::new::<Metrics>("metrics", "tracking error, jerk and turns before and after, bounds"),
    ];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = Vec::new();
        if !(p.control_weight.is_finite() && p.control_weight > 0.0) {
            e.push(ParamError::new(
                &["control_weight"],
                format!("`control_weight` must be > 0, got {}", p.control_weight),
            ));
        }
        for (name, v) in [("max_speed", p.max_speed), ("max_acceleration", p.max_acceleration)] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                e.push(ParamError::new(&[name], format!("`{name}` must be > 0, got {v}")));
            }
        }
        for (name, v) in [("start", &p.start), ("goal", &p.goal)] {
            if let Some(v) = v
                && (!(2..=3).contains(&v.len()) || !v.iter().all(|x| x.is_finite()))
            {
                e.push(ParamError::new(&[name], format!("`{name}` must be 2 or 3 finite numbers")));
            }
        }
        if let Some(w) = &p.workspace
            && (w.min.len() != w.max.len()
                || !(2..=3).contains(&w.min.len())
                || w.min.iter().zip(&w.max).any(|(a, b)| !(a.is_finite() && b.is_finite() && a < b)))
        {
            e.push(
                ParamError::new(&["workspace"], "`workspace` needs `min` below `max` on 2 or 3 axes")
                    .with_hint("e.g. `{ min: [0, 0], max: [1, 1] }`"),
            );
        }
        e.extend(check_bars(&p.obstacles));
        if let Some(c) = p.clearance
            && !(c.is_finite() && c >= 0.0)
        {
            e.push(ParamError::new(&["clearance"], format!("`clearance` must be a finite number ≥ 0, got {c}")));
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let r: Reproduction = ctx.input("trajectory")?;
        let (smoothed, metrics, bounds_hold) = run(&r, p)?;
        ctx.output("trajectory", &smoothed)?;
        ctx.output("metrics", &metrics)?;
        if bounds_hold {
            Ok(())
        } else {
            Err(StageError::new("the smoothed trajectory does not meet its bounds to 1e-6")
                .with_hint("the solver stopped early; loosen the bounds or raise `control_weight`")
                .with_outputs())
        }
    }
}

/// Smooths a reproduction and measures before and after; the flag says whether every bound holds.
pub fn run(r: &Reproduction, p: &Params) -> Result<(Reproduction, Metrics, bool), StageError> {
    let n = r.time_secs.len();
    let dims = r.mean.first().map_or(0, Vec::len);
    if n < 4 {
        return Err(StageError::invalid(format!("the trajectory has {n} steps; smoothing needs at least 4")));
    }
    if n > MAX_STEPS {
        return Err(StageError::invalid(format!("the trajectory has {n} steps; at most {MAX_STEPS} are smoothed"))
            .with_hint("reproduce at fewer `gmr` samples"));
    }
    let dt = (r.time_secs[n - 1] - r.time_secs[0]) / (n - 1) as f64;
    if !(dt > 0.0) || r.time_secs.windows(2).any(|w| ((w[1] - w[0]) - dt).abs() > 1e-9 * dt.max(1.0)) {
        return Err(StageError::invalid("the trajectory's time steps are not evenly spaced"));
    }
    for (name, v) in [("start", &p.start), ("goal", &p.goal)] {
        if let Some(v) = v
            && v.len() != dims
        {
            return Err(StageError::invalid(format!("`{name}` has {} numbers, the trajectory is {dims}-D", v.len())));
        }
    }
    if let Some(w) = &p.workspace
        && w.min.len() != dims
    {
        return Err(StageError::invalid(format!("`workspace` has {} axes, the trajectory is {dims}-D", w.min.len())));
    }
    // The start asked of the reproduction (its `start` frame's origin) unless given here; the reproduction's
    // first point only when neither is known.
    let start = p.start.clone().unwrap_or_else(|| {
        r.frames
            .iter()
            .find(|f| f.name == "start")
            .and_then(|f| f.origin.first().cloned())
            .unwrap_or_else(|| r.mean[0].clone())
    });
    let mut keep_out = Vec::new();
    for (name, bar) in &p.obstacles {
        let Some(frame) = r.frames.iter().find(|f| &f.name == name) else {
            let known: Vec<&str> = r.frames.iter().map(|f| f.name.as_str()).collect();
            return Err(StageError::invalid(format!("`obstacles.{name}`: the trajectory has no frame `{name}`"))
                .with_hint(format!("its frames are {}", known.join(", "))));
        };
        if bar.bar_to.len() != dims {
            return Err(StageError::invalid(format!("`obstacles.{name}.bar_to` has {} numbers, the trajectory is {dims}-D", bar.bar_to.len())));
        }
        if frame.origin.len() != n || frame.origin.iter().any(|o| o.len() != dims) {
            return Err(StageError::invalid(format!(
                "the trajectory's frame `{name}` does not give one {dims}-D origin per step ({} origins for {n} steps)",
                frame.origin.len()
            )));
        }
        keep_out.push(KeepOut {
            top: frame.origin.clone(),
            base: bar.bar_to.clone(),
            radius: bar.width / 2.0 + p.clearance.unwrap_or(DEFAULT_CLEARANCE),
        });
    }
    let problem = Problem {
        dt,
        target: &r.mean,
        covariance: &r.covariance,
        control_weight: p.control_weight,
        control: match p.control {
            ControlParam::Acceleration => Control::Acceleration,
            ControlParam::Jerk => Control::Jerk,
        },
        start: Some(&start),
        goal: p.goal.as_deref(),
        rest: p.rest,
        max_speed: p.max_speed,
        max_acceleration: p.max_acceleration,
        workspace: p.workspace.as_ref().map(|w| (w.min.as_slice(), w.max.as_slice())),
        keep_out: &keep_out,
    };
    let s = smooth(&problem).map_err(|e| {
        StageError::new(format!("smoothing failed: {e}"))
            .with_hint("check that the start and goal can be joined within the speed and acceleration bounds, outside every obstacle")
    })?;
    let x = &s.position;
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| (u - v) * (u - v)).sum::<f64>().sqrt();
    let mut values = BTreeMap::new();
    let tracking = (0..n).map(|t| dist(&x[t], &r.mean[t])).fold(0.0, f64::max);
    values.insert("tracking.max_distance".to_owned(), tracking);
    let weighted: f64 = (0..n)
        .map(|t| {
            let s = nalgebra::DMatrix::from_fn(dims, dims, |a, b| r.covariance[t][a][b]);
            let e = nalgebra::DVector::from_iterator(dims, x[t].iter().zip(&r.mean[t]).map(|(u, v)| u - v));
            s.cholesky().map_or(f64::NAN, |c| e.dot(&c.solve(&e)))
        })
        .sum::<f64>()
        / n as f64;
    values.insert("tracking.weighted_rms".to_owned(), weighted.sqrt());
    values.insert("before.mean_squared_jerk".to_owned(), mean_squared_jerk(&r.mean, dt));
    values.insert("after.mean_squared_jerk".to_owned(), mean_squared_jerk(x, dt));
    values.insert("before.max_turn_deg".to_owned(), max_turn_deg(&r.mean));
    values.insert("after.max_turn_deg".to_owned(), max_turn_deg(x));
    let speed = (0..n - 1).flat_map(|t| (0..dims).map(move |d| (t, d))).map(|(t, d)| ((x[t + 1][d] - x[t][d]) / dt).abs());
    let max_speed = speed.fold(0.0, f64::max);
    let accel = (1..n - 1)
        .flat_map(|t| (0..dims).map(move |d| (t, d)))
        .map(|(t, d)| ((x[t + 1][d] - 2.0 * x[t][d] + x[t - 1][d]) / (dt * dt)).abs());
    let max_accel = accel.fold(0.0, f64::max);
    values.insert("max_speed".to_owned(), max_speed);
    values.insert("max_acceleration".to_owned(), max_accel);
    values.insert("start.distance".to_owned(), dist(&x[0], &start));
    values.insert("solver_iterations".to_owned(), f64::from(s.iterations));
    for f in &r.frames {
        if let Some(o) = f.origin.last() {
            values.insert(format!("end.{}.to_origin", f.name), dist(&x[n - 1], o));
        }
    }
    let mut clear = true;
    for ((name, bar), k) in p.obstacles.iter().zip(&keep_out) {
        let edge = |path: &[Vec<f64>]| {
            path.iter().zip(&k.top).map(|(x, top)| segment_nearest(x, top, &k.base).0 - bar.width / 2.0).fold(f64::INFINITY, f64::min)
        };
        let after = edge(x);
        clear &= after >= p.clearance.unwrap_or(DEFAULT_CLEARANCE) - BOUND_TOLERANCE;
        values.insert(format!("before.clearance.{name}"), edge(&r.mean));
        values.insert(format!("clearance.{name}"), after);
    }
    let within = |v: f64, bound: Option<f64>| bound.is_none_or(|b| v <= b * (1.0 + BOUND_TOLERANCE) + BOUND_TOLERANCE);
    let in_box = p.workspace.as_ref().is_none_or(|w| {
        x.iter().all(|q| {
            q.iter().zip(w.min.iter().zip(&w.max)).all(|(v, (lo, hi))| *v >= lo - BOUND_TOLERANCE && *v <= hi + BOUND_TOLERANCE)
        })
    });
    let goal_ok = p.goal.as_ref().is_none_or(|g| dist(&x[n - 1], g) <= BOUND_TOLERANCE);
    let hold = within(max_speed, p.max_speed)
        && within(max_accel, p.max_acceleration)
        && in_box
        && goal_ok
        && clear
        && dist(&x[0], &start) <= BOUND_TOLERANCE;
    values.insert("bounds_hold".to_owned(), if hold { 1.0 } else { 0.0 });
    let smoothed = Reproduction { mean: s.position, ..r.clone() };
    Ok((smoothed, Metrics { values }, hold))
}

/// The largest angle, in degrees, between consecutive steps of the path. Steps shorter than 1 % of the mean step
/// are skipped: near a standstill (the rest at both ends) their direction is noise.
fn max_turn_deg(x: &[Vec<f64>]) -> f64 {
    let len = |s: &[f64]| s.iter().map(|v| v * v).sum::<f64>().sqrt();
    let all: Vec<Vec<f64>> =
        x.windows(2).map(|w| w[1].iter().zip(&w[0]).map(|(a, b)| a - b).collect::<Vec<f64>>()).collect();
    let mean = all.iter().map(|s| len(s)).sum::<f64>() / all.len().max(1) as f64;
    let steps: Vec<Vec<f64>> = all.into_iter().filter(|s| len(s) > (0.01 * mean).max(1e-12)).collect();
    steps
        .windows(2)
        .map(|w| {
            let dot: f64 = w[0].iter().zip(&w[1]).map(|(a, b)| a * b).sum();
            let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
            (dot / (norm(&w[0]) * norm(&w[1]))).clamp(-1.0, 1.0).acos().to_degrees()
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::FramePath;

    fn jagged() -> Reproduction {
        let n = 60;
        let time_secs: Vec<f64> = (0..n).map(|i| f64::from(i) * 0.02).collect();
        let mean: Vec<Vec<f64>> =
            (0..n).map(|i| vec![f64::from(i) / f64::from(n), if i % 3 == 0 { 0.03 } else { 0.0 }]).collect();
        let covariance = (0..n).map(|_| vec![vec![1e-3, 0.0], vec![0.0, 1e-3]]).collect();
        Reproduction { time_secs, mean, covariance, frames: vec![FramePath { name: "start".into(), origin: vec![vec![0.0, 0.01]; 60], axis: vec![] }] }
    }

    fn params() -> Params {
        serde_json::from_value(serde_json::json!({})).unwrap()
    }

    #[test]
    fn smoothing_removes_the_jags_and_keeps_the_start() {
        let r = jagged();
        let (s, m, hold) = run(&r, &params()).unwrap();
        assert!(hold);
        let v = &m.values;
        assert!(v["after.mean_squared_jerk"] < 1e-3 * v["before.mean_squared_jerk"], "{v:?}");
        assert!(v["after.max_turn_deg"] < v["before.max_turn_deg"] / 3.0, "{v:?}");
        assert!(v["start.distance"] < 1e-8 && v["tracking.max_distance"] < 0.05);
        // Pinned to the start the reproduction was asked for, not to its first point.
        assert!((s.mean[0][1] - 0.01).abs() < 1e-9 && (r.mean[0][1] - 0.03).abs() < 1e-12);
        assert_eq!(s.time_secs, r.time_secs);
    }

    #[test]
    fn bounds_hold_on_the_result() {
        let r = jagged();
        let p = Params { max_speed: Some(1.5), goal: Some(vec![0.95, 0.0]), ..params() };
        let (s, m, hold) = run(&r, &p).unwrap();
        assert!(hold, "{:?}", m.values);
        assert!(m.values["max_speed"] <= 1.5 * (1.0 + 1e-6));
        let last = s.mean.last().unwrap();
        assert!((last[0] - 0.95).abs() < 1e-7 && last[1].abs() < 1e-7);
    }

    #[test]
    fn impossible_bounds_and_wrong_dimensions_are_errors() {
        let r = jagged();
        let e = run(&r, &Params { max_speed: Some(0.01), goal: Some(vec![5.0, 0.0]), ..params() }).unwrap_err();
        assert!(e.message.contains("the bounds cannot all hold"), "{}", e.message);
        // Bounds that cannot hold are a failed computation (exit 1); a param that does not fit the input is an
        // input to fix (exit 2).
        assert!(!e.is_invalid());
        let e = run(&r, &Params { start: Some(vec![0.0, 0.0, 0.0]), ..params() }).unwrap_err();
        assert!(e.message.contains("`start` has 3 numbers, the trajectory is 2-D"));
        assert!(e.is_invalid());
        let paths = |p: Params| Smooth::validate(&p).into_iter().map(|e| e.path.join(".")).collect::<Vec<_>>();
        assert_eq!(paths(Params { control_weight: 0.0, ..params() }), ["control_weight"]);
        assert_eq!(paths(Params { max_speed: Some(-1.0), ..params() }), ["max_speed"]);
        let bad = Workspace { min: vec![0.0, 1.0], max: vec![1.0, 0.5] };
        assert_eq!(paths(Params { workspace: Some(bad), ..params() }), ["workspace"]);
    }

    #[test]
    fn an_obstacle_is_kept_out_of_by_frame_name_and_measured() {
        let mut r = jagged();
        // A bar moving with a frame `post`: its top at (0.5, 0.05), its base on the ground below.
        r.frames.push(FramePath { name: "post".into(), origin: vec![vec![0.5, 0.05]; 60], axis: vec![] });
        let bar = Bar { bar_to: vec![0.5, -0.2], width: 0.02 };
        let p = Params { obstacles: BTreeMap::from([("post".to_owned(), bar.clone())]), clearance: Some(0.02), ..params() };
        let (s, m, hold) = run(&r, &p).unwrap();
        assert!(hold);
        assert!(m.values["before.clearance.post"] < 0.0, "{:?}", m.values);
        assert!((m.values["clearance.post"] - 0.02).abs() < 1e-6, "{:?}", m.values);
        let last = s.mean.last().unwrap();
        assert!((m.values["end.post.to_origin"] - ((last[0] - 0.5).powi(2) + (last[1] - 0.05).powi(2)).sqrt()).abs() < 1e-12);
        let p = Params { obstacles: BTreeMap::from([("nope".to_owned(), bar)]), ..params() };
        let e = run(&r, &p).unwrap_err();
        assert!(e.message.contains("the trajectory has no frame `nope`"), "{}", e.message);
        assert!(e.hint.as_deref().is_some_and(|h| h.contains("start, post")), "{:?}", e.hint);
        let bad = Bar { bar_to: vec![0.5], width: -1.0 };
        let p = Params { obstacles: BTreeMap::from([("post".to_owned(), bad)]), clearance: Some(f64::NAN), ..params() };
        let paths: Vec<String> = Smooth::validate(&p).into_iter().map(|e| e.path.join(".")).collect();
        assert_eq!(paths, ["obstacles.post.bar_to", "obstacles.post.width", "clearance"]);
    }

    #[test]
    fn turn_and_jerk_measures_by_hand() {
        let square = vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![1.0, 1.0]];
        assert!((max_turn_deg(&square) - 90.0).abs() < 1e-9);
        let line: Vec<Vec<f64>> = (0..6).map(|i| vec![f64::from(i), 0.0]).collect();
        assert_eq!(mean_squared_jerk(&line, 0.1), 0.0);
        // x = t³ with t = i·dt: the third difference is 6·dt³, so the jerk is 6.
        let cubic: Vec<Vec<f64>> = (0..6).map(|i| vec![(f64::from(i) * 0.1).powi(3)]).collect();
        assert!((mean_squared_jerk(&cubic, 0.1) - 36.0).abs() < 1e-6);
    }
}
