//! Whole-body motions of the Nao as keyframe postures, a search space for `pso` that no demonstration bounds: the
//! robot starts in a `rest` posture, moves into each keyframe in turn by one minimum-jerk submovement of that
//! keyframe's duration (the roll-over generator's motion model, without jitter, noise or overlap), and holds the
//! last. A candidate is the keyframes' angles of the searched joints, keyframe after keyframe, then the moves'
//! durations; its box is the joints' limits and `durations`. Pure: the robot model arrives as an argument.

use crate::algo::robot::RobotModel;
use crate::algo::synth::{MOTORS, RolloverDemo, RolloverParams, keyframe_demos};
use crate::types::ServoTrajectory;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Which joints the keyframes set, how many keyframes, and how long each move may take.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Keyframes {
    /// The posture the motion starts in and holds for the joints not searched, rad, by motor name; motors left out
    /// are at 0.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub rest: BTreeMap<String, f64>,
    /// The motors every keyframe sets, in the candidate's order (each of the Nao's 25 motors at most once).
    pub joints: Vec<String>,
    /// Number of keyframes after the rest posture (default 3, at most 20).
    #[serde(default = "default_keys")]
    pub keys: usize,
    /// Shortest and longest move into a keyframe, s (default [0.2, 1.2]).
    #[serde(default = "default_durations")]
    pub durations: [f64; 2],
}

fn default_keys() -> usize {
    3
}
fn default_durations() -> [f64; 2] {
    [0.2, 1.2]
}

/// A keyframe setting that cannot work: the field (below the keyframes' map) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub field: Vec<String>,
    pub message: String,
}

impl Keyframes {
    /// Every problem with the settings, by field.
    pub fn check(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        let mut bad = |field: Vec<String>, message: String| e.push(Invalid { field, message });
        let motor = |n: &str| MOTORS.contains(&n);
        for (n, v) in &self.rest {
            if !motor(n) {
                bad(vec!["rest".into(), n.clone()], format!("`{n}` is not one of the Nao's 25 motors"));
            } else if !v.is_finite() {
                bad(vec!["rest".into(), n.clone()], format!("the angle of `{n}` must be finite, got {v}"));
            }
        }
        if self.joints.is_empty() {
            bad(vec!["joints".into()], "`joints` names no motor to search".into());
        }
        for (i, n) in self.joints.iter().enumerate() {
            if !motor(n) {
                bad(vec!["joints".into(), i.to_string()], format!("`{n}` is not one of the Nao's 25 motors"));
            } else if self.joints[..i].contains(n) {
                bad(vec!["joints".into(), i.to_string()], format!("`{n}` is named twice"));
            }
        }
        if !(1..=20).contains(&self.keys) {
            bad(vec!["keys".into()], format!("`keys` must be in 1..=20, got {}", self.keys));
        }
        let [lo, hi] = self.durations;
        if !(lo >= 0.05 && lo < hi && hi <= 10.0) {
            bad(
                vec!["durations".into()],
                format!("`durations` must be [shortest, longest] within [0.05, 10] s, got [{lo}, {hi}]"),
            );
        }
        e
    }

    /// The candidate's length: the keyframes' angles, then their durations.
    pub fn dims(&self) -> usize {
        self.keys * (self.joints.len() + 1)
    }

    /// The box searched: each joint's limits on `robot`, then `durations` for every move.
    pub fn bounds(&self, robot: &RobotModel) -> Result<(Vec<f64>, Vec<f64>), String> {
        let (mut lower, mut upper) = (Vec::with_capacity(self.dims()), Vec::with_capacity(self.dims()));
        for _ in 0..self.keys {
            for n in &self.joints {
                let j = robot.joint(n).ok_or_else(|| format!("robot `{}` has no joint `{n}`", robot.name))?;
                let (lo, hi) = (robot.joints[j].lower(), robot.joints[j].upper());
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(format!(
                        "joint `{n}` of robot `{}` has no finite range to search ([{lo}, {hi}])",
                        robot.name
                    ));
                }
                lower.push(lo);
                upper.push(hi);
            }
        }
        lower.extend(std::iter::repeat_n(self.durations[0], self.keys));
        upper.extend(std::iter::repeat_n(self.durations[1], self.keys));
        Ok((lower, upper))
    }

    /// The motion `x` stands for, sampled at 25 Hz over the 25 motors, within `robot`'s limits.
    pub fn trajectory(&self, x: &[f64], robot: &RobotModel) -> Result<ServoTrajectory, String> {
        if x.len() != self.dims() {
            return Err(format!(
                "{} numbers do not make {} keyframes of {} joints and their durations ({} numbers)",
                x.len(),
                self.keys,
                self.joints.len(),
                self.dims()
            ));
        }
        let mut rest = [0.0; 25];
        for (n, v) in &self.rest {
            rest[motor_index(n)?] = *v;
        }
        let columns: Vec<usize> = self.joints.iter().map(|n| motor_index(n)).collect::<Result<_, _>>()?;
        let (angles, durations) = x.split_at(self.keys * self.joints.len());
        let mut keyframes = vec![(0.0, rest)];
        for (k, secs) in durations.iter().enumerate() {
            let mut q = rest;
            for (c, v) in columns.iter().zip(&angles[k * columns.len()..(k + 1) * columns.len()]) {
                q[*c] = *v;
            }
            keyframes.push((*secs, q));
        }
        let RolloverDemo { time_secs, joints } =
            keyframe_demos(&RolloverParams::clean(), &keyframes, "a keyframe motion", robot, 0)
                .map_err(|e| e.to_string())?
                .remove(0);
        Ok(ServoTrajectory {
            time_secs,
            joint_names: MOTORS.iter().map(|m| (*m).to_owned()).collect(),
            positions: joints,
        })
    }

    /// The keyframes of `x` by name (`keyK.secs`, `keyK.JOINT`, K from 1), as metrics.
    pub fn named(&self, x: &[f64]) -> Vec<(String, f64)> {
        let n = self.joints.len();
        (0..self.keys)
            .flat_map(|k| {
                std::iter::once((format!("key{}.secs", k + 1), x[self.keys * n + k])).chain(
                    self.joints.iter().enumerate().map(move |(j, name)| (format!("key{}.{name}", k + 1), x[k * n + j])),
                )
            })
            .collect()
    }
}

fn motor_index(name: &str) -> Result<usize, String> {
    MOTORS.iter().position(|m| *m == name).ok_or_else(|| format!("`{name}` is not one of the Nao's 25 motors"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::robot::parse_urdf;

    fn nao() -> RobotModel {
        parse_urdf(include_str!("../../../experiments/robots/nao.urdf")).unwrap()
    }

    fn search() -> Keyframes {
        Keyframes {
            rest: BTreeMap::from([("LShoulderPitch".to_owned(), 1.4)]),
            joints: vec!["HeadYaw".into(), "LHipPitch".into()],
            keys: 2,
            durations: [0.2, 1.2],
        }
    }

    #[test]
    fn the_box_is_the_joint_limits_keyframe_after_keyframe_then_the_durations() {
        let robot = nao();
        let (lo, hi) = search().bounds(&robot).unwrap();
        let limits = |n: &str| {
            let j = &robot.joints[robot.joint(n).unwrap()];
            (j.lower(), j.upper())
        };
        let ((h0, h1), (p0, p1)) = (limits("HeadYaw"), limits("LHipPitch"));
        assert_ne!(h0, p0, "the two joints' limits tell the layout apart");
        assert_eq!(lo, [h0, p0, h0, p0, 0.2, 0.2]);
        assert_eq!(hi, [h1, p1, h1, p1, 1.2, 1.2]);
    }

    #[test]
    fn the_motion_rests_then_reaches_each_keyframe_and_holds_the_last() {
        let s = search();
        // Keyframe 1: head 0.5, hip 0 in 0.44 s; keyframe 2: head -0.5, hip -1.0 in 0.84 s.
        let x = [0.5, 0.0, -0.5, -1.0, 0.44, 0.84];
        let t = s.trajectory(&x, &nao()).unwrap();
        let at = |secs: f64, joint: &str| {
            let k = t.time_secs.iter().position(|x| (x - secs).abs() < 1e-9).unwrap();
            t.positions[k][MOTORS.iter().position(|m| *m == joint).unwrap()]
        };
        // 0.5 s of rest, the first move ends at 0.94 s, the second at 1.78 s, then 0.5 s held. Halfway through a
        // minimum-jerk move a joint is halfway there. The shoulder is not searched: it keeps its rest angle.
        assert_eq!((at(0.0, "HeadYaw"), at(0.0, "LHipPitch"), at(0.0, "RShoulderPitch")), (0.0, 0.0, 0.0));
        assert!((at(0.72, "HeadYaw") - 0.25).abs() < 1e-9 && at(0.72, "LHipPitch").abs() < 1e-12);
        assert!((at(0.96, "HeadYaw") - 0.5).abs() < 1e-3);
        assert!(at(1.36, "HeadYaw").abs() < 1e-9 && (at(1.36, "LHipPitch") + 0.5).abs() < 1e-9);
        assert!((at(2.28, "HeadYaw") + 0.5).abs() < 1e-12 && (at(2.28, "LHipPitch") + 1.0).abs() < 1e-12);
        assert!([0.0, 0.72, 1.36, 2.28].iter().all(|&secs| at(secs, "LShoulderPitch") == 1.4));
        assert!((t.time_secs.last().unwrap() - 2.28).abs() < 1e-9);
        assert_eq!(
            s.named(&x),
            [
                ("key1.secs".to_owned(), 0.44),
                ("key1.HeadYaw".to_owned(), 0.5),
                ("key1.LHipPitch".to_owned(), 0.0),
                ("key2.secs".to_owned(), 0.84),
                ("key2.HeadYaw".to_owned(), -0.5),
                ("key2.LHipPitch".to_owned(), -1.0),
            ]
        );
    }

    #[test]
    fn unknown_or_repeated_motors_and_bad_durations_are_named() {
        let mut s = search();
        s.joints.push("HeadYaw".into());
        s.joints.push("Tail".into());
        s.rest.insert("Wing".into(), 0.1);
        s.durations = [1.0, 0.5];
        let fields: Vec<String> = s.check().iter().map(|e| e.field.join(".")).collect();
        assert_eq!(fields, ["rest.Wing", "joints.2", "joints.3", "durations"]);
        assert!(search().trajectory(&[0.0; 5], &nao()).unwrap_err().contains("5 numbers"));
    }
}
