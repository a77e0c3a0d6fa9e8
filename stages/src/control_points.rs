//! `control_points`: the points where a demo's latent trajectory changes direction, and the servo trajectory they
//! give back (the report's Fig 3.2). Pure.
//!
//! A coordinate turns where its velocity changes sign and the turn is confirmed by a move of at least
//! `prominence` × its range (a zigzag filter, so noise makes no turns); so do the ends of the rests before and
//! after the motion (where a coordinate first leaves, or last returns to within that distance of, its end value).
//! Turns of every coordinate are merged, a
//! turn within `min_separation_secs` of the point before it (or of the end) is dropped, and the first and last
//! samples are always kept (`algo::control_points`). The way back interpolates each latent coordinate between the
//! control points with a monotone cubic (PCHIP, no overshoot between points), maps it through the inverse PCA and
//! clamps every joint to the robot's limits (`robot` input; without one, no clamp). Metrics: the error of that
//! rebuilt trajectory against the demo, per joint (RMS and worst, rad).
//!
//! ```yaml
//! points:
//!   kind: control_points
//!   inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos, robot: robot/robot }
//!   params: { prominence: 0.05, min_separation_secs: 0.1 }
//! ```

use crate::algo::control_points::{interpolate, select};
use crate::figures::{Figure, rasterize};
use crate::typed::TypedStage;
use crate::types::{ControlPoints, Demos, FigurePng, FigureSvg, JointCsv, Latent, Metrics, PcaBasis, RobotModel, ServoTrajectory};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

pub struct ControlPointsStage;

/// Params of `control_points`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The demo to summarize, by name (default: the first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demo: Option<String>,
    /// Smallest confirmed move after a turn, as a fraction of the coordinate's range (default 0.05).
    #[serde(default = "default_prominence")]
    pub prominence: f64,
    /// Smallest time between two control points, seconds (default 0.1).
    #[serde(default = "default_separation")]
    pub min_separation_secs: f64,
    /// Latent coordinates whose turns make control points: the first this many (default: every kept one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coordinates: Option<usize>,
    #[serde(default = "crate::pca::default_width")]
    pub panel_width: u32,
    #[serde(default = "crate::pca::default_height")]
    pub panel_height: u32,
    #[serde(default = "crate::pca::default_dpi")]
    pub dpi: u32,
}

fn default_prominence() -> f64 {
    0.05
}
fn default_separation() -> f64 {
    0.1
}

impl TypedStage for ControlPointsStage {
    type Params = Params;
    const KIND: &'static str = "control_points";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Control points where a latent trajectory turns, and the servo trajectory they rebuild";
    const INPUTS: &'static [Port] = &[
        Port::new::<PcaBasis>("basis", "the PCA basis (from `pca`)"),
        Port::new::<Latent>("latent", "the demos' latent trajectories (from `pca`)"),
        Port::new::<Demos>("demos", "the demos the basis was fitted to (for the reconstruction error)"),
        Port::new::<RobotModel>("robot", "the robot, whose joint limits clamp the rebuilt trajectory").optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<ControlPoints>("points", "the control points, with the basis and limits to rebuild servo angles"),
        Port::new::<ServoTrajectory>("trajectory", "the servo trajectory rebuilt from the control points"),
        Port::new::<JointCsv>("csv", "the rebuilt trajectory as CSV (`t`, `j.NAME` in rad)"),
        Port::new::<Metrics>("metrics", "control points and reconstruction error against the demo per joint (rad)"),
        Port::new::<FigureSvg>("figure", "the latent trajectory with its control points (the report's Fig 3.2)"),
        Port::new::<FigurePng>("figure_png", "the control points (PNG)"),
    ];

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = crate::figures::check_panels(p.panel_width, p.panel_height, p.dpi);
        if !(p.prominence > 0.0 && p.prominence < 1.0) {
            e.push(ParamError::new(&["prominence"], format!("`prominence` must be in (0, 1), got {}", p.prominence)));
        }
        if !(p.min_separation_secs >= 0.0 && p.min_separation_secs.is_finite()) {
            e.push(ParamError::new(
                &["min_separation_secs"],
                format!("`min_separation_secs` must be finite and ≥ 0, got {}", p.min_separation_secs),
            ));
        }
        if p.coordinates == Some(0) {
            e.push(ParamError::new(&["coordinates"], "`coordinates` must be at least 1"));
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let basis: PcaBasis = ctx.input("basis")?;
        let latent: Latent = ctx.input("latent")?;
        let demos: Demos = ctx.input("demos")?;
        let robot: Option<RobotModel> = ctx.input_opt("robot")?;
        let (points, trajectory, metrics) = summarize(&basis, &latent, &demos, robot.as_ref(), p)?;
        let marks: Vec<(f64, Vec<f64>)> = points.time_secs.iter().copied().zip(points.points.iter().cloned()).collect();
        let one = Latent { demos: latent.demos.iter().filter(|d| d.name == points.demo).cloned().collect() };
        let svg = crate::pca::latent_figure(&one, &basis, Some(&marks), (p.panel_width, p.panel_height)).svg()?;
        ctx.output("figure_png", &FigurePng(rasterize(&svg, p.dpi)?))?;
        ctx.output("figure", &FigureSvg(svg.into_bytes()))?;
        ctx.output("csv", &JointCsv(servo_csv(&trajectory).into_bytes()))?;
        ctx.output("points", &points)?;
        ctx.output("trajectory", &trajectory)?;
        ctx.output("metrics", &metrics)
    }
}

/// Picks the control points of one demo, rebuilds its trajectory from them and measures the error.
pub fn summarize(
    basis: &PcaBasis,
    latent: &Latent,
    demos: &Demos,
    robot: Option<&RobotModel>,
    p: &Params,
) -> Result<(ControlPoints, ServoTrajectory, Metrics), StageError> {
    let names: Vec<&str> = latent.demos.iter().map(|d| d.name.as_str()).collect();
    let index = match &p.demo {
        None => 0,
        Some(name) => names.iter().position(|n| n == name).ok_or_else(|| {
            let hint = pipeline::diag::nearest(name, names.iter().copied())
                .map_or_else(|| format!("the demos are {}", names.join(", ")), |n| format!("did you mean `{n}`?"));
            StageError::new(format!("demo `{name}` is not among the latent trajectories")).with_hint(hint)
        })?,
    };
    let lat = latent.demos.get(index).ok_or_else(|| StageError::new("no latent trajectories"))?;
    let demo = demos.demos.iter().find(|d| d.name == lat.name).ok_or_else(|| {
        StageError::new(format!("demo `{}` of the latent trajectories is not among the demos", lat.name))
            .with_hint("wire the demos the `pca` stage was fitted to")
    })?;
    let columns: Vec<usize> = basis
        .joint_names
        .iter()
        .map(|n| {
            demos.joint_names.iter().position(|m| m == n).ok_or_else(|| {
                StageError::new(format!("joint `{n}` of the basis is not in the demos")).with_hint("wire the demos the `pca` stage was fitted to")
            })
        })
        .collect::<Result<_, _>>()?;
    if demo.len() != lat.points.len() || lat.points.len() < 2 {
        return Err(StageError::new(format!("demo `{}` and its latent trajectory differ in length, or are too short", lat.name)));
    }
    let dims = p.coordinates.unwrap_or(basis.components.len()).min(basis.components.len());
    let scored: Vec<Vec<f64>> = lat.points.iter().map(|x| x[..dims].to_vec()).collect();
    let indices = select(&scored, &lat.time_secs, p.prominence, p.min_separation_secs);
    let (lower, upper) = match robot {
        None => (Vec::new(), Vec::new()),
        Some(r) => {
            let mut lo = Vec::new();
            let mut hi = Vec::new();
            for n in &basis.joint_names {
                let j = r.joint(n).ok_or_else(|| {
                    let hint = pipeline::diag::nearest(n, r.joints.iter().map(|j| j.name.as_str()))
                        .map_or_else(|| "the joint names of the demos and the robot must match".to_owned(), |m| format!("did you mean `{m}`?"));
                    StageError::invalid(format!("joint `{n}` is not in robot `{}`", r.name)).with_hint(hint)
                })?;
                lo.push(r.joints[j].lower());
                hi.push(r.joints[j].upper());
            }
            (lo, hi)
        }
    };
    let points = ControlPoints {
        basis: basis.clone(),
        demo: lat.name.clone(),
        sample_times: lat.time_secs.clone(),
        time_secs: indices.iter().map(|&i| lat.time_secs[i]).collect(),
        points: indices.iter().map(|&i| lat.points[i].clone()).collect(),
        indices,
        lower,
        upper,
    };
    let trajectory = servo(&points, &points.points);
    let mut values = BTreeMap::new();
    values.insert("control_points".to_owned(), points.indices.len() as f64);
    let (mut worst_rms, mut worst_abs) = (0.0f64, 0.0f64);
    for (j, name) in basis.joint_names.iter().enumerate() {
        let errs: Vec<f64> = trajectory.positions.iter().zip(demo.joints.iter()).map(|(a, q)| a[j] - q[columns[j]]).collect();
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        let max = errs.iter().map(|e| e.abs()).fold(0.0, f64::max);
        values.insert(format!("error_rms.{name}"), rms);
        worst_rms = worst_rms.max(rms);
        worst_abs = worst_abs.max(max);
    }
    values.insert("error_rms_worst".to_owned(), worst_rms);
    values.insert("error_max".to_owned(), worst_abs);
    Ok((points, trajectory, Metrics { values }))
}

/// The servo trajectory of a search vector `x`: the latent values of the control points one after the other (as
/// `pso` lays them out), played by [`servo`]. A basis has at least one component (`pca` keeps one or more); were it
/// empty, the vector would give no rows rather than a panic.
pub(crate) fn servo_of_vector(cp: &ControlPoints, x: &[f64]) -> ServoTrajectory {
    let rows: Vec<Vec<f64>> = x.chunks(cp.basis.components.len().max(1)).map(<[f64]>::to_vec).collect();
    servo(cp, &rows)
}

/// The servo trajectory of latent values `points` at the control points' times: PCHIP in latent space, inverse PCA,
/// each joint clamped to its limits.
pub(crate) fn servo(cp: &ControlPoints, points: &[Vec<f64>]) -> ServoTrajectory {
    let latent = interpolate(&cp.time_secs, points, &cp.sample_times);
    let positions = latent
        .iter()
        .map(|xi| {
            let mut x = cp.basis.mean.clone();
            for (c, z) in cp.basis.components.iter().zip(xi) {
                for (x, a) in x.iter_mut().zip(c) {
                    *x += a * z;
                }
            }
            if !cp.lower.is_empty() {
                for ((x, lo), hi) in x.iter_mut().zip(&cp.lower).zip(&cp.upper) {
                    *x = x.clamp(*lo, *hi);
                }
            }
            x
        })
        .collect();
    ServoTrajectory { time_secs: cp.sample_times.clone(), joint_names: cp.basis.joint_names.clone(), positions }
}

/// A servo trajectory as CSV: `t`, then `j.NAME` per joint (rad); `load_demos` reads it back.
pub(crate) fn servo_csv(t: &ServoTrajectory) -> String {
    let mut out = String::from("t");
    for n in &t.joint_names {
        let _ = write!(out, ",j.{n}");
    }
    out.push('\n');
    for (time, q) in t.time_secs.iter().zip(&t.positions) {
        let _ = write!(out, "{time}");
        for v in q {
            let _ = write!(out, ",{v}");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{Demo, LatentDemo, Orientation, Rows};

    /// Two joints driven by one latent sine with extrema at 0.25, 0.75 and 1.25 s.
    fn data() -> (PcaBasis, Latent, Demos) {
        let t: Vec<f64> = (0..=150).map(|i| f64::from(i) / 100.0).collect();
        let xi: Vec<f64> = t.iter().map(|t| (2.0 * std::f64::consts::PI * t).sin()).collect();
        let c = [0.6, 0.8];
        let demo = Demo {
            name: "roll".into(),
            time_secs: t.clone(),
            ee: Rows::empty_rows(t.len()),
            ee_orientation: Rows::default(),
            joints: xi.iter().map(|x| [0.1 + c[0] * x, -0.2 + c[1] * x]).collect(),
            objects: vec![],
            object_orientations: vec![],
        };
        let basis = PcaBasis {
            joint_names: vec!["A".into(), "B".into()],
            mean: vec![0.1, -0.2],
            components: vec![c.to_vec()],
            variances: vec![0.5, 0.0],
            explained: vec![1.0],
        };
        let latent = Latent { demos: vec![LatentDemo { name: "roll".into(), time_secs: t, points: xi.iter().map(|x| vec![*x]).collect() }] };
        let demos = Demos { dims: 0, joint_names: vec!["B".into(), "A".into()], object_names: vec![], orientation: Orientation::None, demos: vec![demo] };
        // The demos' columns are in another order than the basis: matched by name.
        let demos = Demos {
            demos: demos.demos.into_iter().map(|mut d| {
                d.joints = d.joints.iter().map(|q| [q[1], q[0]]).collect();
                d
            }).collect(),
            ..demos
        };
        (basis, latent, demos)
    }

    fn params() -> Params {
        Params { demo: None, prominence: 0.05, min_separation_secs: 0.1, coordinates: None, panel_width: 640, panel_height: 240, dpi: 96 }
    }

    #[test]
    fn turns_of_a_sine_rebuild_it_closely_and_the_control_points_exactly() {
        let (basis, latent, demos) = data();
        let (cp, traj, m) = summarize(&basis, &latent, &demos, None, &params()).unwrap();
        assert_eq!(cp.time_secs, [0.0, 0.25, 0.75, 1.25, 1.5]);
        assert_eq!(m.values["control_points"], 5.0);
        // A cubic through the extrema of a sine: within 0.06 rad of it everywhere (0.6 × the latent error).
        assert!(m.values["error_max"] < 0.06, "{m:?}");
        for &i in &cp.indices {
            assert!((traj.positions[i][0] - demos.demos[0].joints[i][1]).abs() < 1e-12);
        }
        let csv = servo_csv(&traj);
        assert!(csv.starts_with("t,j.A,j.B\n0,0.1,-0.2\n"), "{}", &csv[..40]);
    }

    #[test]
    fn robot_limits_clamp_the_rebuilt_joints() {
        let (basis, latent, demos) = data();
        let (mut cp, _, _) = summarize(&basis, &latent, &demos, None, &params()).unwrap();
        cp.lower = vec![-0.3, -0.5];
        cp.upper = vec![0.3, 0.5];
        let far: Vec<Vec<f64>> = cp.points.iter().map(|x| vec![x[0] * 10.0]).collect();
        let t = servo(&cp, &far);
        assert!(t.positions.iter().all(|q| (-0.3..=0.3).contains(&q[0]) && (-0.5..=0.5).contains(&q[1])));
        assert!(t.positions.iter().any(|q| q[0] == 0.3));
    }

    #[test]
    fn unknown_demo_and_bad_params_are_named() {
        let (basis, latent, demos) = data();
        let e = summarize(&basis, &latent, &demos, None, &Params { demo: Some("rol".into()), ..params() }).unwrap_err();
        assert_eq!(e.hint.as_deref(), Some("did you mean `roll`?"));
        for (p, path) in [
            (Params { prominence: 0.0, ..params() }, "prominence"),
            (Params { prominence: f64::NAN, ..params() }, "prominence"),
            (Params { min_separation_secs: -1.0, ..params() }, "min_separation_secs"),
            (Params { coordinates: Some(0), ..params() }, "coordinates"),
        ] {
            assert_eq!(ControlPointsStage::validate(&p)[0].path, [path]);
        }
    }
}
