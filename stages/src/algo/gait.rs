//! An open-loop walk for the Nao's legs, from a handful of walk parameters (the ones the report proposes to
//! optimize: step length, step height, step period, hip roll compensation, a torso forward offset standing in for
//! the ZMP-forward offset, lateral sway), mapped to joint angles by closed-form leg inverse kinematics.
//!
//! **Motion (torso frame).** After `crouch_secs` of bending from straight legs to `hip_height`, the walk
//! alternates steps of `step_period` s, the left foot swinging first. During a step the stance foot slides back
//! from +L/2 to −L/2 at constant speed (the torso moving forward over it) while the swing foot goes from −L/2 to
//! +L/2 along (1 − cos π s)/2 and lifts by `step_height`·sin π s (s the step's phase in [0, 1]); both feet sit
//! `torso_offset` behind the hips. The torso sways toward the stance foot by `sway`·sin π s, and the stance
//! hip's roll gains `hip_roll`·sin π s (compensation for the swing leg's weight). The first and last step are half
//! steps, so the walk starts and ends with the feet side by side.
//!
//! **Leg inverse kinematics.** With HipYawPitch at 0 (straight walking) and the sole kept flat, the ankle's position
//! (x, y, z) from the hip joint gives: hip roll r = atan2(y, −z); in the rolled plane, with d = √(y² + z²) and
//! L² = x² + d², the knee k = acos((L² − a² − b²)/(2ab)) (a, b the thigh and tibia lengths), the hip pitch
//! hp = atan2(−x, d) − atan2(b sin k, a + b cos k), the ankle pitch −(hp + k) and the ankle roll −r. Signs are the
//! URDF's (pitch about +y, roll about +x); a test checks the foot against forward kinematics of the model.
//! Pure.

use crate::types::ServoTrajectory;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The walk parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Walk {
    /// Forward distance a foot moves relative to the torso per step (m, default 0.04).
    #[serde(default = "d_length")]
    pub step_length: f64,
    /// Swing foot lift (m, default 0.015).
    #[serde(default = "d_height")]
    pub step_height: f64,
    /// Duration of one step (s, default 0.5).
    #[serde(default = "d_period")]
    pub step_period: f64,
    /// Extra roll of the stance hip at mid-step (rad, default 0).
    #[serde(default)]
    pub hip_roll: f64,
    /// How far the feet sit behind the hips (m, default 0): the torso leans its weight forward.
    #[serde(default)]
    pub torso_offset: f64,
    /// Lateral sway of the torso toward the stance foot at mid-step (m, default 0.01).
    #[serde(default = "d_sway")]
    pub sway: f64,
    /// Height of the hip joints above the ankles while walking (m, default 0.18; straight legs are 0.2029).
    #[serde(default = "d_hip_height")]
    pub hip_height: f64,
    /// Time to bend from straight legs into the walking height (s, default 1).
    #[serde(default = "d_crouch")]
    pub crouch_secs: f64,
    /// Walking time after the crouch (s, default 10).
    #[serde(default = "d_walk")]
    pub walk_secs: f64,
    /// Samples per second of the trajectory (default 50).
    #[serde(default = "d_rate")]
    pub rate_hz: f64,
    /// With a `pso` result as the `gait` stage's `best` input: the parameters its best vector sets, in order (the
    /// `walk.search` of that `pso`) (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub from_pso: Vec<WalkParam>,
}

fn d_length() -> f64 {
    0.04
}
fn d_height() -> f64 {
    0.015
}
fn d_period() -> f64 {
    0.5
}
fn d_sway() -> f64 {
    0.01
}
fn d_hip_height() -> f64 {
    0.18
}
fn d_crouch() -> f64 {
    1.0
}
fn d_walk() -> f64 {
    10.0
}
fn d_rate() -> f64 {
    50.0
}

impl Default for Walk {
    fn default() -> Self {
        Self {
            step_length: d_length(),
            step_height: d_height(),
            step_period: d_period(),
            hip_roll: 0.0,
            torso_offset: 0.0,
            sway: d_sway(),
            hip_height: d_hip_height(),
            crouch_secs: d_crouch(),
            walk_secs: d_walk(),
            rate_hz: d_rate(),
            from_pso: Vec::new(),
        }
    }
}

/// A walk parameter `pso` may set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum WalkParam {
    StepLength,
    StepHeight,
    StepPeriod,
    HipRoll,
    TorsoOffset,
    Sway,
    HipHeight,
}

impl Walk {
    /// The values of parameters `names`.
    pub fn values(&self, names: &[WalkParam]) -> Vec<f64> {
        let w = self;
        names
            .iter()
            .map(|p| match p {
                WalkParam::StepLength => w.step_length,
                WalkParam::StepHeight => w.step_height,
                WalkParam::StepPeriod => w.step_period,
                WalkParam::HipRoll => w.hip_roll,
                WalkParam::TorsoOffset => w.torso_offset,
                WalkParam::Sway => w.sway,
                WalkParam::HipHeight => w.hip_height,
            })
            .collect()
    }

    /// This walk with parameters `names` set to `x`.
    #[must_use]
    pub fn with(&self, names: &[WalkParam], x: &[f64]) -> Self {
        let mut w = self.clone();
        for (p, v) in names.iter().zip(x) {
            let slot = match p {
                WalkParam::StepLength => &mut w.step_length,
                WalkParam::StepHeight => &mut w.step_height,
                WalkParam::StepPeriod => &mut w.step_period,
                WalkParam::HipRoll => &mut w.hip_roll,
                WalkParam::TorsoOffset => &mut w.torso_offset,
                WalkParam::Sway => &mut w.sway,
                WalkParam::HipHeight => &mut w.hip_height,
            };
            *slot = *v;
        }
        w
    }
}

/// The leg's geometry: the hip joints' offset from the torso (y = ±`hip_y`, z = `hip_z`), thigh and tibia lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Legs {
    pub hip_y: f64,
    pub hip_z: f64,
    pub thigh: f64,
    pub tibia: f64,
}

impl Legs {
    /// The Nao's (nao.md): hips at (0, ±0.05, −0.085), thigh 0.1 m, tibia 0.1029 m.
    pub const NAO: Self = Self { hip_y: 0.05, hip_z: -0.085, thigh: 0.1, tibia: 0.1029 };
}

impl Legs {
    /// The left leg's geometry read from a robot model: the hip joint's offset (`LHipYawPitch`'s origin) and the
    /// lengths down to the knee (`LKneePitch`) and the ankle (`LAnklePitch`); the right leg is its mirror image.
    pub fn of(robot: &crate::algo::robot::RobotModel) -> Result<Self, String> {
        let origin = |name: &str| {
            robot
                .joint(name)
                .map(|k| robot.joints[k].origin_xyz)
                .ok_or_else(|| format!("the robot has no joint `{name}`; the walk is for the Nao's legs"))
        };
        let hip = origin("LHipYawPitch")?;
        Ok(Self { hip_y: hip[1], hip_z: hip[2], thigh: -origin("LKneePitch")?[2], tibia: -origin("LAnklePitch")?[2] })
    }
}

/// Why a walk has no joint trajectory.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GaitError {
    #[error(
        "at t = {time:.2} s the {leg} ankle would be {distance:.4} m from its hip, beyond the leg's reach of {reach:.4} m"
    )]
    Unreachable { time: f64, leg: &'static str, distance: f64, reach: f64 },
    #[error("at t = {time:.2} s `{joint}` would be at {angle:.3} rad, outside its limits [{lower:.3}, {upper:.3}]")]
    Limit { time: f64, joint: String, angle: f64, lower: f64, upper: f64 },
}

/// The six angles of one leg (HipYawPitch, HipRoll, HipPitch, KneePitch, AnklePitch, AnkleRoll) that put its
/// ankle at `ankle` (from the hip joint, torso axes) with the sole flat.
pub fn leg_angles(legs: &Legs, ankle: [f64; 3]) -> Result<[f64; 6], (f64, f64)> {
    let [x, y, z] = ankle;
    let (a, b) = (legs.thigh, legs.tibia);
    let roll = y.atan2(-z);
    let d = (y * y + z * z).sqrt();
    let l2 = x * x + d * d;
    let reach = a + b;
    if l2.sqrt() > reach || l2.sqrt() < (a - b).abs() {
        return Err((l2.sqrt(), reach));
    }
    let knee = ((l2 - a * a - b * b) / (2.0 * a * b)).clamp(-1.0, 1.0).acos();
    let hip_pitch = (-x).atan2(d) - (b * knee.sin()).atan2(a + b * knee.cos());
    Ok([0.0, roll, hip_pitch, knee, -(hip_pitch + knee), -roll])
}

/// The leg joints, left then right, in `leg_angles`' order (without RHipYawPitch, which mimics LHipYawPitch).
pub const JOINTS: [&str; 11] = [
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "LAnklePitch",
    "LAnkleRoll",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
    "RAnklePitch",
    "RAnkleRoll",
];

/// The arms held down along the body while walking.
pub const ARMS: [(&str, f64); 4] =
    [("LShoulderPitch", 1.4), ("RShoulderPitch", 1.4), ("LShoulderRoll", 0.15), ("RShoulderRoll", -0.15)];

/// Where both ankles are at time `t` (from their hip joints, torso axes).
fn feet(w: &Walk, legs: &Legs, t: f64) -> [[f64; 3]; 2] {
    let straight = legs.thigh + legs.tibia;
    if t < w.crouch_secs {
        let s = (1.0 - (std::f64::consts::PI * t / w.crouch_secs).cos()) / 2.0;
        let z = -(straight - 1e-4) + s * (straight - 1e-4 - w.hip_height);
        let x = -s * w.torso_offset;
        return [[x, 0.0, z], [x, 0.0, z]];
    }
    let z = -w.hip_height;
    let tw = t - w.crouch_secs;
    let steps = (w.walk_secs / w.step_period).floor().max(1.0) as usize;
    let k = ((tw / w.step_period).floor() as usize).min(steps);
    if k >= steps {
        return [[-w.torso_offset, 0.0, z], [-w.torso_offset, 0.0, z]];
    }
    let s = tw / w.step_period - k as f64;
    let pi = std::f64::consts::PI;
    // Half steps at the start and end: the feet start and finish side by side.
    let (from, to) = if steps == 1 {
        (0.0, 0.0)
    } else if k == 0 {
        (0.0, w.step_length / 2.0)
    } else if k == steps - 1 {
        (w.step_length / 2.0, 0.0)
    } else {
        (w.step_length / 2.0, w.step_length / 2.0)
    };
    let swing_x = -from + (from + to) * (1.0 - (pi * s).cos()) / 2.0;
    let stance_x = from - (from + to) * s;
    let lift = w.step_height * (pi * s).sin();
    let sway = w.sway * (pi * s).sin();
    // Step k swings the left foot when k is even; the torso sways toward the stance foot, so in the torso's frame
    // both feet move the other way.
    let left_swings = k.is_multiple_of(2);
    let shift = if left_swings { sway } else { -sway };
    let (l, r) = if left_swings {
        ([swing_x, shift, z + lift], [stance_x, shift, z])
    } else {
        ([stance_x, shift, z], [swing_x, shift, z + lift])
    };
    [[l[0] - w.torso_offset, l[1], l[2]], [r[0] - w.torso_offset, r[1], r[2]]]
}

/// The extra stance-hip roll at `t` (left, right).
fn hip_compensation(w: &Walk, t: f64) -> (f64, f64) {
    let tw = t - w.crouch_secs;
    if tw < 0.0 || tw >= w.walk_secs {
        return (0.0, 0.0);
    }
    let steps = (w.walk_secs / w.step_period).floor().max(1.0) as usize;
    let k = (tw / w.step_period).floor() as usize;
    if k >= steps {
        return (0.0, 0.0);
    }
    let s = tw / w.step_period - k as f64;
    let c = w.hip_roll * (std::f64::consts::PI * s).sin();
    // The right leg stands while the left swings: its roll pushes outward (negative for the right hip).
    if k.is_multiple_of(2) { (0.0, -c) } else { (c, 0.0) }
}

/// The walk as a servo trajectory of the leg joints (and the arms held down), within `limits` (joint name →
/// lower, upper).
pub fn trajectory(
    w: &Walk,
    legs: &Legs,
    limits: &dyn Fn(&str) -> Option<(f64, f64)>,
) -> Result<ServoTrajectory, GaitError> {
    let total = w.crouch_secs + w.walk_secs + 0.5;
    let n = (total * w.rate_hz).round() as usize + 1;
    let mut out = ServoTrajectory {
        time_secs: Vec::with_capacity(n),
        joint_names: JOINTS.iter().chain(ARMS.iter().map(|(j, _)| j)).map(|s| (*s).to_owned()).collect(),
        positions: Vec::with_capacity(n),
    };
    for i in 0..n {
        let t = i as f64 / w.rate_hz;
        let [l, r] = feet(w, legs, t);
        let (cl, cr) = hip_compensation(w, t);
        let solve = |ankle: [f64; 3], leg: &'static str| {
            leg_angles(legs, ankle).map_err(|(distance, reach)| GaitError::Unreachable {
                time: t,
                leg,
                distance,
                reach,
            })
        };
        let la = solve(l, "left")?;
        let ra = solve(r, "right")?;
        let mut row: Vec<f64> = Vec::with_capacity(out.joint_names.len());
        row.extend_from_slice(&la);
        row[1] += cl;
        row.extend_from_slice(&ra[1..]);
        row[6] += cr;
        row.extend(ARMS.iter().map(|(_, v)| *v));
        for (name, v) in out.joint_names.iter().zip(&row) {
            if let Some((lo, hi)) = limits(name)
                && !(lo..=hi).contains(v)
            {
                return Err(GaitError::Limit { time: t, joint: name.clone(), angle: *v, lower: lo, upper: hi });
            }
        }
        out.time_secs.push(t);
        out.positions.push(row);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::robot::parse_urdf;

    const NAO: &str = include_str!("../../../experiments/robots/nao.urdf");

    #[test]
    fn the_leg_angles_put_the_sole_where_asked_and_keep_it_flat() {
        // Forward kinematics of the URDF model (torso → l_sole / r_sole, HipYawPitch locked at 0) against the
        // closed form, over a grid of ankle targets.
        let robot = parse_urdf(NAO).unwrap();
        for (sole, hip_y, lock) in [("l_sole", 0.05, "LHipYawPitch"), ("r_sole", -0.05, "RHipYawPitch")] {
            let chain = robot.chain("torso", sole, &[(lock, 0.0)]).unwrap();
            assert_eq!(chain.len(), 5);
            for x in [-0.05, 0.0, 0.04] {
                for y in [-0.02, 0.0, 0.03] {
                    for z in [-0.19, -0.17, -0.15] {
                        let q = leg_angles(&Legs::NAO, [x, y, z]).unwrap();
                        let pose = chain.pose(&q[1..]);
                        let want = nalgebra::Vector3::new(x, hip_y + y, -0.085 + z - 0.04511);
                        assert!(
                            (pose.translation.vector - want).norm() < 1e-12,
                            "{sole} {x} {y} {z}: {}",
                            pose.translation.vector
                        );
                        assert!(pose.rotation.angle() < 1e-12, "not flat: {}", pose.rotation.angle());
                    }
                }
            }
        }
        assert!(leg_angles(&Legs::NAO, [0.0, 0.0, -0.25]).is_err());
    }

    #[test]
    fn the_default_walk_stays_within_the_joint_limits_and_alternates_feet() {
        let robot = parse_urdf(NAO).unwrap();
        let limits = |n: &str| robot.joint(n).map(|k| (robot.joints[k].lower(), robot.joints[k].upper()));
        let w = Walk::default();
        let t = trajectory(&w, &Legs::NAO, &limits).unwrap();
        assert_eq!(t.time_secs.len(), 576);
        // Mid-step 1 (left swings): the left knee bends more than the right (the foot lifts).
        let i = ((w.crouch_secs + 0.25) * w.rate_hz) as usize;
        assert!(t.positions[i][3] > t.positions[i][8] + 0.05, "{:?}", t.positions[i]);
        let i = ((w.crouch_secs + 0.75) * w.rate_hz) as usize;
        assert!(t.positions[i][8] > t.positions[i][3] + 0.05);
        // Too long a step cannot be reached.
        let far = Walk { step_length: 0.4, ..Walk::default() };
        assert!(matches!(trajectory(&far, &Legs::NAO, &limits), Err(GaitError::Unreachable { .. })));
        // A crouch deeper than the knees allow is a limit error naming the joint.
        let deep = Walk { hip_height: 0.1, ..Walk::default() };
        assert!(matches!(
            trajectory(&deep, &Legs::NAO, &limits),
            Err(GaitError::Limit { .. } | GaitError::Unreachable { .. })
        ));
    }
}
