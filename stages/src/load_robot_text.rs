//! `load_robot_text`: reads the robot's own text logs (`docs/robot-text-logs.md`): per demonstration a servo log
//! (`t` and one column per joint, radians) and, optionally, a pose log of the end effector (`t x y z roll pitch
//! yaw`). A file whose header is exactly the pose columns is a pose log; the others are servo logs. The n-th
//! servo log and the n-th pose log (in sorted path order) are one demo. With a pose log its times are the demo's
//! and the servo angles are interpolated to them (linearly, never extrapolated: pose samples outside the servo
//! log's span are dropped); without one the servo log's times are used.
//!
//! ```yaml
//! demos:
//!   kind: load_robot_text
//!   params:
//!     files: data/nao-logs/*.txt
//! ```

use crate::algo::robot_text::{self, POSE_COLUMNS, Table};
use crate::load_demos::Globs;
use crate::typed::TypedStage;
use crate::types::{Demo, Demos, Orientation, Rows};
use pipeline::{FileInput, ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct LoadRobotText;

/// Params of `load_robot_text`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Glob (or list of globs) of the servo and pose logs, relative to the experiment file.
    pub files: Globs,
    /// Keep the end effector's orientation (as a quaternion) (default false).
    #[serde(default)]
    pub orientation: bool,
    /// Fewest samples a demo may have (default 2).
    #[serde(default = "d_min")]
    pub min_samples: usize,
}

fn d_min() -> usize {
    2
}

impl TypedStage for LoadRobotText {
    type Params = Params;
    const KIND: &'static str = "load_robot_text";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads the robot's servo and end-effector pose text logs, one pair per demo";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Demos>("demos", "the demonstrations")];

    fn validate(p: &Params) -> Vec<ParamError> {
        if p.min_samples < 2 { vec![ParamError::new(&["min_samples"], "`min_samples` must be at least 2")] } else { Vec::new() }
    }

    fn files(p: &Params) -> Vec<String> {
        p.files.list()
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos = load(ctx.files, p)?;
        ctx.output("demos", &demos)
    }
}

/// Parses every file and pairs servo and pose logs into demos.
pub fn load(files: &[FileInput], p: &Params) -> Result<Demos, StageError> {
    let mut servo: Vec<(&FileInput, Table)> = Vec::new();
    let mut poses: Vec<(&FileInput, Table)> = Vec::new();
    for f in files {
        let bytes = f.read_all()?;
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| StageError::invalid(format!("`{}` is not a UTF-8 text log", f.path)))?;
        let table = robot_text::parse(text).map_err(|e| {
            StageError::invalid(format!("`{}` {e}", f.path)).with_hint("see docs/robot-text-logs.md for the layout")
        })?;
        let header: Vec<&str> = std::iter::once("t").chain(table.names.iter().map(String::as_str)).collect();
        if header == POSE_COLUMNS { poses.push((f, table)) } else { servo.push((f, table)) }
    }
    if servo.is_empty() {
        return Err(StageError::invalid("`files` matches no servo log (a header `t` and joint names)"));
    }
    if !poses.is_empty() && poses.len() != servo.len() {
        return Err(StageError::invalid(format!(
            "{} servo logs but {} pose logs: each demo needs one of each",
            servo.len(),
            poses.len()
        ))
        .with_hint("name the files so that they pair in sorted order, e.g. demo-01.servo.txt and demo-01.pose.txt"));
    }
    let names = servo[0].1.names.clone();
    if let Some((f, _)) = servo.iter().find(|(_, t)| t.names != names) {
        return Err(StageError::invalid(format!(
            "`{}` names other joints than `{}`",
            f.path, servo[0].0.path
        )));
    }
    let with_pose = !poses.is_empty();
    let orientation = if with_pose && p.orientation { Orientation::Quaternion } else { Orientation::None };
    let mut demos = Demos {
        dims: if with_pose { 3 } else { 0 },
        joint_names: names,
        object_names: Vec::new(),
        orientation,
        demos: Vec::new(),
    };
    for (k, (sf, s)) in servo.iter().enumerate() {
        let pose = poses.get(k).map(|(_, t)| t);
        let times: Vec<f64> = pose.map_or_else(|| s.time_secs.clone(), |t| t.time_secs.clone());
        let name = match poses.get(k) {
            Some((pf, _)) => format!("{} + {}", sf.path, pf.path),
            None => sf.path.clone(),
        };
        let mut demo = Demo {
            name,
            time_secs: Vec::new(),
            ee: Rows::new(demos.dims),
            ee_orientation: Rows::new(orientation.width()),
            joints: Rows::new(s.names.len()),
            objects: Vec::new(),
            object_orientations: Vec::new(),
        };
        for (i, &t) in times.iter().enumerate() {
            let Some(q) = interpolate(s, t) else { continue };
            demo.time_secs.push(t);
            demo.joints.push(&q);
            if let Some(pt) = pose {
                let r = &pt.rows[i];
                demo.ee.push(&r[..3]);
                if orientation == Orientation::Quaternion {
                    demo.ee_orientation.push(&robot_text::quaternion(r[3], r[4], r[5]));
                }
            } else {
                demo.ee.push(&[]);
            }
        }
        if demo.time_secs.len() < p.min_samples {
            return Err(StageError::invalid(format!(
                "demo `{}` has {} samples (where the servo and pose logs overlap), fewer than `min_samples` = {}",
                demo.name,
                demo.time_secs.len(),
                p.min_samples
            )));
        }
        demos.demos.push(demo);
    }
    Ok(demos)
}

/// The servo angles at `t` (linear between samples); `None` outside the log.
fn interpolate(s: &Table, t: f64) -> Option<Vec<f64>> {
    let ts = &s.time_secs;
    if ts.is_empty() || t < ts[0] || t > ts[ts.len() - 1] {
        return None;
    }
    let i = ts.partition_point(|&x| x <= t) - 1;
    if ts[i] == t {
        return Some(s.rows[i].clone());
    }
    let a = (t - ts[i]) / (ts[i + 1] - ts[i]);
    Some(s.rows[i].iter().zip(&s.rows[i + 1]).map(|(x, y)| x * (1.0 - a) + y * a).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(list: &[(&str, &str)]) -> Vec<FileInput> {
        list.iter().map(|(p, t)| FileInput::from_bytes(*p, t.as_bytes().to_vec())).collect()
    }

    fn params() -> Params {
        Params { files: Globs::One("*.txt".into()), orientation: true, min_samples: 2 }
    }

    #[test]
    fn servo_and_pose_logs_pair_into_demos_on_the_pose_times() {
        let f = files(&[
            ("d1.pose.txt", "# end effector\nt x y z roll pitch yaw\n0.05 0.1 0.2 0.3 0 0 1.0\n0.1 0.2 0.2 0.3 0 0 1.0\n0.5 9 9 9 0 0 0\n"),
            ("d1.servo.txt", "t HeadYaw RElbowRoll\n0 0 1\n0.2 0.4 1\n"),
        ]);
        let d = load(&f, &params()).unwrap();
        assert_eq!((d.dims, d.joint_names.clone(), d.orientation), (3, vec!["HeadYaw".into(), "RElbowRoll".into()], Orientation::Quaternion));
        let demo = &d.demos[0];
        assert_eq!(demo.name, "d1.servo.txt + d1.pose.txt");
        // The pose at 0.5 s is past the servo log: dropped, not extrapolated.
        assert_eq!(demo.time_secs, vec![0.05, 0.1]);
        assert!((demo.joints.get(0).unwrap()[0] - 0.1).abs() < 1e-15);
        assert!((demo.joints.get(1).unwrap()[0] - 0.2).abs() < 1e-15);
        assert_eq!(demo.ee.get(1).unwrap(), &[0.2, 0.2, 0.3]);
        assert!((demo.ee_orientation.get(0).unwrap()[3] - 0.5f64.sin()).abs() < 1e-15);
    }

    #[test]
    fn servo_logs_alone_are_joint_space_demos() {
        let f = files(&[("a.txt", "t j1\n0 0\n1 1\n"), ("b.txt", "t j1\n0 2\n1 3\n2 4\n")]);
        let d = load(&f, &params()).unwrap();
        assert_eq!((d.dims, d.demos.len(), d.demos[1].time_secs.len()), (0, 2, 3));
    }

    #[test]
    fn mismatches_are_named() {
        let e = load(&files(&[("a.txt", "t j1\n0 0\n1 1\n"), ("b.txt", "t j2\n0 0\n1 1\n")]), &params()).unwrap_err();
        assert_eq!(e.to_string(), "`b.txt` names other joints than `a.txt`");
        let e = load(&files(&[("a.txt", "t j1\n0 0\n1 x\n")]), &params()).unwrap_err();
        assert_eq!(e.to_string(), "`a.txt` line 3: column `j1`: `x` is not a number");
        let e = load(
            &files(&[("a.txt", "t j1\n0 0\n1 1\n"), ("b.txt", "t j1\n0 0\n1 1\n"), ("p.txt", "t x y z roll pitch yaw\n0 0 0 0 0 0 0\n")]),
            &params(),
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "2 servo logs but 1 pose logs: each demo needs one of each");
    }
}
