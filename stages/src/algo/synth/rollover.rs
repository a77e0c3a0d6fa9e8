//! The Nao's roll-over from lying on its back to lying on its front, as a full-body servo recording (the 25
//! motors; `RHipYawPitch` follows `LHipYawPitch`). Pure: the robot model (for the joint limits) arrives as an
//! argument.
//!
//! The motion goes through six keyframe postures written for this generator (lying on the back; arms raised over
//! the head, head turned to the right; the left arm and leg swung across the body; on the right side; pushing up
//! on both arms; lying on the front). Between keyframes the joints move by overlapping minimum-jerk submovements,
//! a standard model of human movement (Flash & Hogan 1985; superposition as in Flash & Henis 1991): q(t) = q₀ +
//! Σₖ (qₖ − qₖ₋₁) s((t − tₖ)/dₖ), s the minimum-jerk profile, each submovement starting `overlap` × its
//! predecessor's duration before that one ends. Each demo jitters every keyframe angle (uniform ± `angle_jitter`)
//! and every duration (± `duration_jitter`), and adds smooth joint noise; angles are clamped to the robot's limits.
//! The motion need not succeed physically: it is the demonstration that PSO improves.

use super::motion::{intervals, jittered, min_jerk, smooth_noise, uniform};
use super::{SynthError, Xoshiro256PlusPlus, invalid};
use crate::algo::robot::RobotModel;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Settings of the whole-body tasks (the roll-over, and the stand-up of `standup.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RolloverParams {
    /// Number of demonstrations (default 1).
    pub demos: usize,
    /// Servo sampling rate, Hz (default 25; the Nao's recordings run at 20–50 Hz).
    pub sample_rate_hz: f64,
    /// Standard deviation of the smooth joint noise, rad (default 0.01).
    pub noise: f64,
    /// Time scale of that noise, s (default 0.15).
    pub noise_smoothing_secs: f64,
    /// Largest change of a keyframe angle between demos, rad (default 0.05).
    pub angle_jitter: f64,
    /// Relative change of each submovement's duration (default 0.15).
    pub duration_jitter: f64,
    /// Fraction of a submovement's duration that the next one starts early (default 0.3, in [0, 0.9]).
    pub overlap: f64,
}

impl Default for RolloverParams {
    fn default() -> Self {
        Self {
            demos: 1,
            sample_rate_hz: 25.0,
            noise: 0.01,
            noise_smoothing_secs: 0.15,
            angle_jitter: 0.05,
            duration_jitter: 0.15,
            overlap: 0.3,
        }
    }
}

impl RolloverParams {
    /// One recording exactly through the keyframes: no jitter, no noise, no overlap between the moves.
    pub fn clean() -> Self {
        Self { noise: 0.0, angle_jitter: 0.0, duration_jitter: 0.0, overlap: 0.0, ..Self::default() }
    }

    pub fn check(&self) -> Result<(), SynthError> {
        let range = |field: &str, v: f64, req: &str, ok: bool| if ok { Ok(()) } else { Err(invalid(field, req, &v)) };
        if !(1..=100).contains(&self.demos) {
            return Err(invalid("demos", "in 1..=100", &self.demos));
        }
        range(
            "sample_rate_hz",
            self.sample_rate_hz,
            "in [20, 50] (the robot's servo rates)",
            (20.0..=50.0).contains(&self.sample_rate_hz),
        )?;
        range("noise", self.noise, "in [0, 0.1] rad", (0.0..=0.1).contains(&self.noise))?;
        range(
            "noise_smoothing_secs",
            self.noise_smoothing_secs,
            "in [0, 2] s",
            (0.0..=2.0).contains(&self.noise_smoothing_secs),
        )?;
        range("angle_jitter", self.angle_jitter, "in [0, 0.3] rad", (0.0..=0.3).contains(&self.angle_jitter))?;
        range("duration_jitter", self.duration_jitter, "in [0, 0.5)", (0.0..0.5).contains(&self.duration_jitter))?;
        range("overlap", self.overlap, "in [0, 0.9]", (0.0..=0.9).contains(&self.overlap))
    }
}

/// The 25 motors, in the URDF's order.
pub const MOTORS: [&str; 25] = [
    "HeadYaw",
    "HeadPitch",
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
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "LHand",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
    "RWristYaw",
    "RHand",
];

/// Keyframe postures, rad, in [`MOTORS`] order, and the duration (s) of the move into each from the one before.
#[rustfmt::skip]
pub(super) const KEYFRAMES: [(f64, [f64; 25]); 6] = [
    //        Head          LHipYP LHipR LHipP LKnee LAnkP LAnkR  RHipR RHipP RKnee RAnkP RAnkR  LShP  LShR  LElY  LElR  LWrY LHand  RShP  RShR  RElY  RElR  RWrY RHand
    // Lying on the back, arms along the body.
    (0.0, [0.0, 0.0,   0.0,  0.0,  0.0,  0.0,  0.0,  0.0,   0.0,  0.0,  0.0,  0.0,  0.0,   1.4,  0.2, -1.2, -0.4,  0.0, 0.3,   1.4, -0.2,  1.2,  0.4,  0.0, 0.3]),
    // Arms raised over the head, head turned to the right.
    (1.1, [-0.5, 0.1,  0.0,  0.0, -0.1,  0.1,  0.0,  0.0,   0.0, -0.1,  0.1,  0.0,  0.0,  -1.2,  0.3, -0.5, -0.1,  0.0, 0.5,  -1.2, -0.3,  0.5,  0.1,  0.0, 0.5]),
    // The left arm and the left leg swung across the body, hips twisted.
    (1.0, [-0.8, 0.3, -0.6, -0.3, -0.9,  1.0,  0.2,  0.1,  -0.1, -0.2,  0.3,  0.0,  0.0,   0.2, -0.3, -0.5, -1.0,  0.0, 0.5,  -1.0, -0.5,  0.5,  0.3,  0.0, 0.5]),
    // On the right side, the right arm out, the left leg over.
    (1.2, [-0.4, 0.2, -0.4,  0.1, -0.5,  0.6,  0.1,  0.0,  -0.2, -0.3,  0.4,  0.1,  0.0,   0.8, -0.2, -0.8, -0.6,  0.0, 0.5,  -0.3, -1.0,  0.8,  0.8,  0.0, 0.5]),
    // On the front, pushing on both arms.
    (1.1, [0.0, -0.3, -0.1,  0.0, -0.2,  0.3,  0.0,  0.0,   0.0, -0.2,  0.3,  0.0,  0.0,   1.0,  0.4, -1.0, -1.2,  0.0, 0.3,   1.0, -0.4,  1.0,  1.2,  0.0, 0.3]),
    // Lying on the front, arms along the body.
    (1.0, [0.0, 0.0,   0.0,  0.0,  0.0,  0.0,  0.0,  0.0,   0.0,  0.0,  0.0,  0.0,  0.0,   1.5,  0.15, -1.2, -0.3, 0.0, 0.3,   1.5, -0.15, 1.2,  0.3,  0.0, 0.3]),
];

/// Seconds of stillness before the first and after the last move.
const REST_SECS: f64 = 0.5;

/// One roll-over recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloverDemo {
    pub time_secs: Vec<f64>,
    /// Per sample: one angle per motor ([`MOTORS`] order), rad.
    pub joints: Vec<Vec<f64>>,
}

/// Generates `p.demos` roll-over recordings for `robot` (its limits clamp every angle).
pub fn rollover_demos(p: &RolloverParams, robot: &RobotModel, seed: u64) -> Result<Vec<RolloverDemo>, SynthError> {
    keyframe_demos(p, &KEYFRAMES, "the roll-over", robot, seed)
}

/// Recordings through `keyframes` (the first at rest for `REST_SECS`, then one submovement into each of the
/// others, the last held for `REST_SECS`), jittered and noisy as `p` says, within `robot`'s limits. `what` names
/// the motion in errors.
pub fn keyframe_demos(
    p: &RolloverParams,
    keyframes: &[(f64, [f64; 25])],
    what: &str,
    robot: &RobotModel,
    seed: u64,
) -> Result<Vec<RolloverDemo>, SynthError> {
    p.check()?;
    let mut lower = [0.0; 25];
    let mut upper = [0.0; 25];
    for (i, name) in MOTORS.iter().enumerate() {
        let j = robot.joint(name).ok_or_else(|| {
            SynthError::Geometry(format!(
                "robot `{}` has no joint `{name}` ({what} needs the Nao's 25 motors)",
                robot.name
            ))
        })?;
        lower[i] = robot.joints[j].lower();
        upper[i] = robot.joints[j].upper();
    }
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    Ok((0..p.demos)
        .map(|_| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
            one(p, keyframes, &lower, &upper, &mut rng)
        })
        .collect())
}

fn one(
    p: &RolloverParams,
    keyframes: &[(f64, [f64; 25])],
    lower: &[f64; 25],
    upper: &[f64; 25],
    rng: &mut Xoshiro256PlusPlus,
) -> RolloverDemo {
    let poses: Vec<[f64; 25]> = keyframes
        .iter()
        .map(|(_, q)| {
            let mut q = *q;
            for (i, v) in q.iter_mut().enumerate() {
                *v = (*v + uniform(rng, -p.angle_jitter, p.angle_jitter)).clamp(lower[i], upper[i]);
            }
            q
        })
        .collect();
    // Submovement k (into keyframe k) starts at `starts[k]` and lasts `durations[k]`.
    let mut starts = vec![0.0];
    let mut durations = vec![0.0];
    let mut t = REST_SECS;
    for (secs, _) in &keyframes[1..] {
        let d = jittered(rng, *secs, p.duration_jitter);
        starts.push(t);
        durations.push(d);
        t += d * (1.0 - p.overlap);
    }
    let end = starts[starts.len() - 1] + durations[durations.len() - 1] + REST_SECS;
    let n = intervals(end, p.sample_rate_hz) + 1;
    let sigma = p.noise_smoothing_secs * p.sample_rate_hz;
    let noise: Vec<Vec<f64>> = (0..25).map(|_| smooth_noise(rng, n, sigma)).collect();
    let time_secs: Vec<f64> = (0..n).map(|k| k as f64 / p.sample_rate_hz).collect();
    let joints = time_secs
        .iter()
        .enumerate()
        .map(|(k, &t)| {
            (0..25)
                .map(|i| {
                    let mut q = poses[0][i];
                    for m in 1..poses.len() {
                        q += (poses[m][i] - poses[m - 1][i]) * min_jerk((t - starts[m]) / durations[m]);
                    }
                    (q + p.noise * noise[i][k]).clamp(lower[i], upper[i])
                })
                .collect()
        })
        .collect();
    RolloverDemo { time_secs, joints }
}

/// Writes a recording as CSV: `t`, then `j.MOTOR` for the 25 motors (rad).
pub fn rollover_csv(d: &RolloverDemo) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("t");
    for m in MOTORS {
        let _ = write!(out, ",j.{m}");
    }
    out.push('\n');
    for (t, q) in d.time_secs.iter().zip(&d.joints) {
        let _ = write!(out, "{t}");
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

    use crate::algo::synth::test_nao as nao;

    #[test]
    fn a_recording_starts_on_the_back_ends_on_the_front_within_the_limits() {
        let robot = nao();
        let demos =
            rollover_demos(&RolloverParams { demos: 2, noise: 0.0, ..RolloverParams::default() }, &robot, 5).unwrap();
        assert_eq!(demos.len(), 2);
        for d in &demos {
            assert!(d.time_secs.len() > 100 && d.joints.iter().all(|q| q.len() == 25));
            assert!((d.time_secs[1] - 0.04).abs() < 1e-12);
            // The ends are within the angle jitter of the first and last keyframes (rest before and after).
            for (q, key) in [(&d.joints[0], &KEYFRAMES[0].1), (&d.joints[d.joints.len() - 1], &KEYFRAMES[5].1)] {
                for (a, b) in q.iter().zip(key) {
                    assert!((a - b).abs() <= 0.05 + 1e-9, "{a} vs {b}");
                }
            }
            for q in &d.joints {
                for (i, v) in q.iter().enumerate() {
                    let j = robot.joint(MOTORS[i]).unwrap();
                    assert!(*v >= robot.joints[j].lower() && *v <= robot.joints[j].upper(), "{} = {v}", MOTORS[i]);
                }
            }
            // Within every motor's speed limit, and well below it (a person moves the limbs, not the servos).
            for w in d.joints.windows(2) {
                for (i, (a, b)) in w[0].iter().zip(&w[1]).enumerate() {
                    let limit = robot.joints[robot.joint(MOTORS[i]).unwrap()].max_speed();
                    assert!((a - b).abs() * 25.0 < 0.75 * limit, "{}: {} rad/s", MOTORS[i], (a - b).abs() * 25.0);
                }
            }
        }
        assert_ne!(demos[0].joints, demos[1].joints);
        let again =
            rollover_demos(&RolloverParams { demos: 2, noise: 0.0, ..RolloverParams::default() }, &robot, 5).unwrap();
        assert_eq!(demos, again);
        let csv = rollover_csv(&demos[0]);
        assert!(csv.starts_with("t,j.HeadYaw,j.HeadPitch,j.LHipYawPitch,"));
        assert_eq!(csv.lines().count(), demos[0].time_secs.len() + 1);
    }

    #[test]
    fn out_of_range_settings_are_named() {
        let e = RolloverParams { sample_rate_hz: 100.0, ..RolloverParams::default() }.check().unwrap_err();
        assert!(e.to_string().starts_with("`sample_rate_hz` must be in [20, 50]"), "{e}");
        assert!(RolloverParams { overlap: 1.0, ..RolloverParams::default() }.check().is_err());
    }
}
