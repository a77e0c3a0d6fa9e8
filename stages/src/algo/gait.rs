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
//! steps, so the walk starts and ends with the feet side by side. With a `step_turn` φ, the feet also turn about
//! the vertical: during a step the swing foot's yaw goes from −φ/2 to +φ/2 and the stance foot's from +φ/2 to −φ/2
//! (both along (1 − cos π s)/2, half of that in the first and last step), so the torso turns by φ over each
//! planted foot: φ > 0 turns left.
//!
//! **Leg inverse kinematics.** With HipYawPitch at 0 (straight walking) and the sole kept flat, the ankle's position
//! (x, y, z) from the hip joint gives: hip roll r = atan2(y, −z); in the rolled plane, with d = √(y² + z²) and
//! L² = x² + d², the knee k = acos((L² − a² − b²)/(2ab)) (a, b the thigh and tibia lengths), the hip pitch
//! hp = atan2(−x, d) − atan2(b sin k, a + b cos k), the ankle pitch −(hp + k) and the ankle roll −r. Signs are the
//! URDF's (pitch about +y, roll about +x); a test checks the foot against forward kinematics of the model.
//!
//! **Turning.** A turned foot needs HipYawPitch, whose axis is tilted 45° ((0, 1, −1)/√2 on the left,
//! (0, 1, 1)/√2 on the right) and which both legs share (RHipYawPitch mimics LHipYawPitch). For a foot flat at
//! yaw ψ, the closed form works up from the foot (after Graf et al., "A robust closed-loop gait for the standard
//! platform league humanoid", 2009): the hip seen from the ankle in foot axes, q = Rz(ψ)ᵀ(−p), gives the ankle roll
//! atan2(q_y, q_z), the knee from |q| and the ankle pitch from q's angle in the leg's plane; what is left,
//! M = Rz(ψ)·Rx(−ankle roll)·Ry(−(ankle pitch + knee)), is HipYawPitch·Rx(hip roll)·Ry(hip pitch), which a turn
//! of ±45° about x makes a z-x-y Euler decomposition. The left foot gets its scheduled yaw exactly; the right foot's
//! yaw is then the one (found by bisection, near the mirror of the left's) for which its own HipYawPitch equals the
//! left's, so both soles are flat and where scheduled, and only the right foot's yaw deviates from the schedule
//! (by at most 0.009 rad for a 0.2 rad step turn, checked by a test). Pure.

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
    /// Turn of the torso per step about the vertical (rad, default 0; positive turns left).
    #[serde(default, skip_serializing_if = "crate::algo::is_zero")]
    pub step_turn: f64,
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
            step_turn: 0.0,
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
    StepTurn,
}

impl WalkParam {
    pub const ALL: [Self; 8] = [
        Self::StepLength,
        Self::StepHeight,
        Self::StepPeriod,
        Self::StepTurn,
        Self::HipRoll,
        Self::TorsoOffset,
        Self::Sway,
        Self::HipHeight,
    ];

    /// The parameter's name in an experiment file (and as a metric).
    pub fn name(self) -> &'static str {
        match self {
            Self::StepLength => "step_length",
            Self::StepHeight => "step_height",
            Self::StepPeriod => "step_period",
            Self::StepTurn => "step_turn",
            Self::HipRoll => "hip_roll",
            Self::TorsoOffset => "torso_offset",
            Self::Sway => "sway",
            Self::HipHeight => "hip_height",
        }
    }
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
                WalkParam::StepTurn => w.step_turn,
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
                WalkParam::StepTurn => &mut w.step_turn,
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
    #[error(
        "at t = {time:.2} s no yaw of the right foot gives it the left leg's HipYawPitch of {angle:.3} rad (too sharp a turn)"
    )]
    Coupling { time: f64, angle: f64 },
}

fn rot_x(a: f64) -> nalgebra::Rotation3<f64> {
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), a)
}
fn rot_y(a: f64) -> nalgebra::Rotation3<f64> {
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), a)
}
fn rot_z(a: f64) -> nalgebra::Rotation3<f64> {
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), a)
}

/// The six angles of one leg (HipYawPitch, HipRoll, HipPitch, KneePitch, AnklePitch, AnkleRoll) that put its
/// ankle at `ankle` (from the hip joint, torso axes) with the sole flat and turned by `yaw` about the vertical;
/// `left` picks the HipYawPitch axis. Err: the ankle's distance from the hip and the leg's reach.
pub fn leg_angles_turned(legs: &Legs, ankle: [f64; 3], yaw: f64, left: bool) -> Result<[f64; 6], (f64, f64)> {
    let (a, b) = (legs.thigh, legs.tibia);
    let p = nalgebra::Vector3::from(ankle);
    let foot = rot_z(yaw);
    // The hip seen from the ankle, in foot axes.
    let q = foot.inverse() * -p;
    let length = q.norm();
    if length > a + b || length < (a - b).abs() {
        return Err((length, a + b));
    }
    let ankle_roll = q.y.atan2(q.z);
    let rho = q.y.hypot(q.z);
    let knee = ((length * length - a * a - b * b) / (2.0 * a * b)).clamp(-1.0, 1.0).acos();
    let ankle_pitch = (-a * knee.sin()).atan2(a * knee.cos() + b) - q.x.atan2(rho);
    let m = foot * rot_x(-ankle_roll) * rot_y(-(ankle_pitch + knee));
    // HipYawPitch·Rx(hip roll)·Ry(hip pitch) = m. The left axis is Rx(π/4)·(−z), the right one Rx(−π/4)·z.
    let quarter = std::f64::consts::FRAC_PI_4;
    let n = if left { rot_x(-quarter) * m } else { rot_x(quarter) * m };
    let n = n.matrix();
    let chi = n[(2, 1)].clamp(-1.0, 1.0).asin();
    let hip_pitch = (-n[(2, 0)]).atan2(n[(2, 2)]);
    let phi = (-n[(0, 1)]).atan2(n[(1, 1)]);
    let (yaw_pitch, hip_roll) = if left { (-phi, chi + quarter) } else { (phi, chi - quarter) };
    Ok([yaw_pitch, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll])
}

/// Both legs' angles for the left foot at `left` turned by `yaw`, the right foot at `right`, sharing one
/// HipYawPitch: the right foot's yaw is the one that gives its leg the left leg's HipYawPitch (bisection over
/// ±0.8 rad around the mirror of `yaw`). Returns both legs' angles and the right foot's yaw.
fn coupled_legs(
    legs: &Legs,
    left: [f64; 3],
    right: [f64; 3],
    yaw: f64,
    time: f64,
) -> Result<([f64; 6], [f64; 6], f64), GaitError> {
    let reach = |leg: &'static str| move |(distance, reach)| GaitError::Unreachable { time, leg, distance, reach };
    let l = leg_angles_turned(legs, left, yaw, true).map_err(reach("left"))?;
    let theta = l[0];
    let gap = |psi: f64| leg_angles_turned(legs, right, psi, false).map(|r| r[0] - theta).map_err(reach("right"));
    let (mut lo, mut hi) = (-yaw - 0.8, -yaw + 0.8);
    let (g_lo, g_hi) = (gap(lo)?, gap(hi)?);
    if g_lo.signum() == g_hi.signum() {
        return Err(GaitError::Coupling { time, angle: theta });
    }
    let rising = g_hi > g_lo;
    for _ in 0..80 {
        let mid = f64::midpoint(lo, hi);
        if (gap(mid)? > 0.0) == rising {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let psi = f64::midpoint(lo, hi);
    let mut r = leg_angles_turned(legs, right, psi, false).map_err(reach("right"))?;
    // The mimic joint follows the left one exactly; the bisection leaves r[0] within rounding of it.
    r[0] = theta;
    Ok((l, r, psi))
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

/// The yaw of the left foot at `t` (the right one's follows from the shared HipYawPitch).
fn left_yaw(w: &Walk, t: f64) -> f64 {
    let tw = t - w.crouch_secs;
    let steps = (w.walk_secs / w.step_period).floor().max(1.0) as usize;
    if tw < 0.0 || steps == 1 {
        return 0.0;
    }
    let k = (tw / w.step_period).floor() as usize;
    if k >= steps {
        return 0.0;
    }
    let s = tw / w.step_period - k as f64;
    let half = w.step_turn / 2.0;
    let (from, to) = if k == 0 {
        (0.0, half)
    } else if k == steps - 1 {
        (half, 0.0)
    } else {
        (half, half)
    };
    let sigma = (1.0 - (std::f64::consts::PI * s).cos()) / 2.0;
    // Left swings in even steps (−from → +to), stands in odd ones (+from → −to).
    if k.is_multiple_of(2) { -from + (from + to) * sigma } else { from - (from + to) * sigma }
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
        // Straight walking keeps HipYawPitch at 0 exactly (the flat closed form); turning couples the legs.
        let (la, ra) = if w.step_turn == 0.0 {
            (solve(l, "left")?, solve(r, "right")?)
        } else {
            let (la, ra, _) = coupled_legs(legs, l, r, left_yaw(w, t), t)?;
            (la, ra)
        };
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
    fn each_walk_parameter_is_named_as_the_experiment_file_names_it() {
        for p in WalkParam::ALL {
            assert_eq!(serde_json::to_value(p).unwrap(), serde_json::json!(p.name()));
        }
    }

    #[test]
    fn turned_feet_land_flat_at_their_yaw_with_hip_yaw_pitch_free() {
        // Forward kinematics of the full six-joint legs (HipYawPitch moving) against the closed form.
        let robot = parse_urdf(NAO).unwrap();
        // RHipYawPitch is a mimic joint, so the right chain has it locked at the angle the closed form chose.
        for (sole, hip_y, left) in [("l_sole", 0.05, true), ("r_sole", -0.05, false)] {
            for yaw in [-0.3, -0.05, 0.0, 0.2, 0.4] {
                for (x, y, z) in [(0.0, 0.0, -0.18), (0.03, -0.01, -0.17), (-0.04, 0.02, -0.19)] {
                    let q = leg_angles_turned(&Legs::NAO, [x, y, z], yaw, left).unwrap();
                    let pose = if left {
                        robot.chain("torso", sole, &[]).unwrap().pose(&q)
                    } else {
                        robot.chain("torso", sole, &[("RHipYawPitch", q[0])]).unwrap().pose(&q[1..])
                    };
                    let want = nalgebra::Vector3::new(x, hip_y + y, -0.085 + z - 0.04511);
                    assert!(
                        (pose.translation.vector - want).norm() < 1e-12,
                        "{sole} {yaw}: {}",
                        pose.translation.vector
                    );
                    let turn = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw);
                    assert!(
                        pose.rotation.angle_to(&turn) < 1e-12,
                        "{sole} {yaw}: off by {}",
                        pose.rotation.angle_to(&turn)
                    );
                }
            }
            // Unturned, it is the flat closed form with HipYawPitch at 0.
            let q = leg_angles_turned(&Legs::NAO, [0.02, 0.01, -0.18], 0.0, left).unwrap();
            let flat = leg_angles(&Legs::NAO, [0.02, 0.01, -0.18]).unwrap();
            for (a, b) in q.iter().zip(&flat) {
                assert!((a - b).abs() < 1e-12, "{q:?} vs {flat:?}");
            }
        }
    }

    #[test]
    fn a_turning_walk_shares_hip_yaw_pitch_and_turns_the_feet_apart() {
        let robot = parse_urdf(NAO).unwrap();
        let limits = |n: &str| robot.joint(n).map(|k| (robot.joints[k].lower(), robot.joints[k].upper()));
        let w = Walk { step_turn: 0.2, ..Walk::default() };
        let t = trajectory(&w, &Legs::NAO, &limits).unwrap();
        let left = robot.chain("torso", "l_sole", &[]).unwrap();
        let mut widest: f64 = 0.0;
        let mut worst_mirror: f64 = 0.0;
        for (time, row) in t.time_secs.iter().zip(&t.positions) {
            // The right leg's chain with its HipYawPitch at the left one's value: flat sole where scheduled.
            let right = robot.chain("torso", "r_sole", &[("RHipYawPitch", row[0])]).unwrap();
            let r = right.pose(&row[6..11]);
            let up = r.rotation * nalgebra::Vector3::z();
            assert!((up - nalgebra::Vector3::z()).norm() < 1e-9, "{time}: right sole tilted {up}");
            let l = left.pose(&row[0..6]);
            let (yl, yr) = (l.rotation.euler_angles().2, r.rotation.euler_angles().2);
            assert!((yl - left_yaw(&w, *time)).abs() < 1e-9, "{time}");
            widest = widest.max(yl - yr);
            worst_mirror = worst_mirror.max((yr + yl).abs());
        }
        // Mid-walk the feet open to about the step turn.
        assert!((widest - 0.2).abs() < 0.03, "{widest}");
        // The shared joint costs the right foot at most 0.009 rad (0.5°) of yaw against the mirror of the left's.
        assert!(worst_mirror < 0.01, "{worst_mirror}");
        // Straight walking leaves HipYawPitch at exactly 0.
        let t = trajectory(&Walk::default(), &Legs::NAO, &limits).unwrap();
        assert!(t.positions.iter().all(|r| r[0] == 0.0));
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
