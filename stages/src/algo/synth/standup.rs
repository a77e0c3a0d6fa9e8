//! The Nao getting up from lying on its back to standing, as a full-body servo recording (the 25 motors; the
//! report's other whole-body example). Pure: the robot model (for the joint limits) arrives as an argument.
//!
//! The motion goes through five keyframe postures written for this generator: lying on the back; sitting up (the
//! hips bent, the head forward); the feet drawn in under the knees, the arms forward; the weight over the feet in
//! a squat; standing. Between keyframes the joints move as in the roll-over (overlapping minimum-jerk
//! submovements, jittered keyframes and durations, smooth joint noise; [`RolloverParams`] are its settings).
//! The motion need not succeed physically: it is the demonstration that PSO improves.

use super::rollover::keyframe_demos;
use super::{RolloverDemo, RolloverParams, SynthError};
use crate::algo::robot::RobotModel;

/// Keyframe postures, rad, in [`super::MOTORS`] order, and the duration (s) of the move into each from the one
/// before.
#[rustfmt::skip]
const KEYFRAMES: [(f64, [f64; 25]); 5] = [
    //        Head          LHipYP LHipR LHipP LKnee LAnkP LAnkR  RHipR RHipP RKnee RAnkP RAnkR  LShP  LShR  LElY  LElR  LWrY LHand  RShP  RShR  RElY  RElR  RWrY RHand
    // Lying on the back, arms along the body.
    (0.0, [0.0, 0.0,   0.0,  0.0,  0.0,  0.0,  0.0,  0.0,   0.0,  0.0,  0.0,  0.0,  0.0,   1.4,  0.2, -1.2, -0.4,  0.0, 0.3,   1.4, -0.2,  1.2,  0.4,  0.0, 0.3]),
    // Sitting up: the hips bent, the head forward.
    (0.9, [0.0, 0.4,   0.0,  0.0, -1.5,  0.0,  0.0,  0.0,   0.0, -1.5,  0.0,  0.0,  0.0,   1.4,  0.2, -1.2, -0.4,  0.0, 0.3,   1.4, -0.2,  1.2,  0.4,  0.0, 0.3]),
    // The feet drawn in under the knees, the arms forward.
    (1.0, [0.0, 0.4,   0.0,  0.0, -1.5,  2.0, -1.0,  0.0,   0.0, -1.5,  2.0, -1.0,  0.0,   0.3,  0.2, -1.2, -0.4,  0.0, 0.3,   0.3, -0.2,  1.2,  0.4,  0.0, 0.3]),
    // The weight over the feet, in a squat.
    (1.2, [0.0, 0.2,   0.0,  0.0, -1.0,  2.0, -1.0,  0.0,   0.0, -1.0,  2.0, -1.0,  0.0,   0.3,  0.2, -1.2, -0.4,  0.0, 0.3,   0.3, -0.2,  1.2,  0.4,  0.0, 0.3]),
    // Standing, arms along the body.
    (1.2, [0.0, 0.0,   0.0,  0.0,  0.0,  0.0,  0.0,  0.0,   0.0,  0.0,  0.0,  0.0,  0.0,   1.4,  0.2, -1.2, -0.4,  0.0, 0.3,   1.4, -0.2,  1.2,  0.4,  0.0, 0.3]),
];

/// Generates `p.demos` stand-up recordings for `robot` (its limits clamp every angle).
pub fn standup_demos(p: &RolloverParams, robot: &RobotModel, seed: u64) -> Result<Vec<RolloverDemo>, SynthError> {
    keyframe_demos(p, &KEYFRAMES, "the stand-up", robot, seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::synth::MOTORS;

    use crate::algo::synth::test_nao as nao;

    #[test]
    fn a_recording_starts_lying_ends_standing_within_the_limits_and_repeats() {
        let robot = nao();
        let p = RolloverParams { demos: 3, ..RolloverParams::default() };
        let demos = standup_demos(&p, &robot, 4).unwrap();
        assert_eq!(demos.len(), 3);
        let slack = p.angle_jitter + 5.0 * p.noise;
        for d in &demos {
            let (first, last) = (&d.joints[0], &d.joints[d.joints.len() - 1]);
            for i in 0..25 {
                assert!((first[i] - KEYFRAMES[0].1[i]).abs() <= slack, "{}: {}", MOTORS[i], first[i]);
                assert!((last[i] - KEYFRAMES[4].1[i]).abs() <= slack, "{}: {}", MOTORS[i], last[i]);
            }
            // Mid-motion the hips bend by more than 1.3 rad (sitting up) and every angle is within its limits.
            let hip = MOTORS.iter().position(|m| *m == "LHipPitch").unwrap();
            assert!(d.joints.iter().any(|q| q[hip] < -1.3));
            for q in &d.joints {
                for (i, v) in q.iter().enumerate() {
                    let j = &robot.joints[robot.joint(MOTORS[i]).unwrap()];
                    assert!((j.lower()..=j.upper()).contains(v), "{} = {v}", MOTORS[i]);
                }
            }
        }
        assert_eq!(standup_demos(&p, &robot, 4).unwrap(), demos);
        assert_ne!(standup_demos(&p, &robot, 5).unwrap(), demos);
    }

    #[test]
    fn the_shipped_demos_are_what_the_generator_writes() {
        // `lfd generate standup --demos 1 --seed 1` and `lfd generate rollover --demos 1 --seed 1`.
        let robot = nao();
        let p = RolloverParams::default();
        let standup = super::super::rollover_csv(&standup_demos(&p, &robot, 1).unwrap()[0]);
        assert!(standup == include_str!("../../../../experiments/data/standup/demo-01.csv"), "stand-up demo differs");
        let rollover = super::super::rollover_csv(&super::super::rollover_demos(&p, &robot, 1).unwrap()[0]);
        assert!(
            rollover == include_str!("../../../../experiments/data/rollover/demo-01.csv"),
            "roll-over demo differs"
        );
    }
}
