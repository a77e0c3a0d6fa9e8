//! A roll-over demonstrated too timidly, as a full-body servo recording (the 25 motors). Pure: the robot model
//! (for the joint limits) arrives as an argument.
//!
//! The roll-over demo of `rollover.rs` does not tilt the simulated robot at all, and no search held to its
//! principal subspace rolls it over. This recording is a demonstration that comes close: a roll that does work in
//! simulation, `rollover-keyframes`' best (three keyframes of 14 joints found by `pso`, copied below from that
//! experiment's lock), with every joint's move away from the first posture cut to [`SHARE`] of its size. So the
//! demonstrator makes the right moves, each too small: played as recorded it tips the robot partway toward its
//! side and no further. Because the recording is the roll scaled toward its first posture, the full roll lies in the
//! recording's principal subspace, and the question the recording asks is whether PCA, control points and PSO
//! find it from there.
//!
//! Between keyframes the joints move by minimum-jerk submovements, as in the roll-over; with
//! [`RolloverParams::clean`] (what `lfd generate rollover-timid` uses, so its `--seed` changes nothing) the
//! recording is exactly the scaled roll: no jitter, no noise, no overlap, the moves one after another as the
//! search played them.

use super::rollover::{KEYFRAMES, MOTORS, keyframe_demos};
use super::{RolloverDemo, RolloverParams, SynthError};
use crate::algo::robot::RobotModel;

/// How much of each joint's move the timid demonstrator makes.
pub const SHARE: f64 = 0.7;

/// The searched roll's moves: their durations (s), then for each of its 14 joints the angle (rad) it holds in each
/// of the three keyframes. `experiments/rollover-keyframes.lock`, the `roll` stage's metrics (`keyK.secs`,
/// `keyK.JOINT`), digit for digit as written there. The other joints stay in the first posture.
#[allow(clippy::unreadable_literal)]
const ROLL_SECS: [f64; 3] = [1.1884256519056298, 0.6697644903896867, 0.76839140932548];
#[allow(clippy::unreadable_literal)]
#[rustfmt::skip]
const ROLL: [(&str, [f64; 3]); 14] = [
    ("HeadYaw",        [-0.719930381345271,    0.6323790358353673,   -1.1718849816745576]),
    ("LShoulderPitch", [0.3495247429142687,   -0.9553945218062024,    1.0320482605512826]),
    ("LShoulderRoll",  [0.014346260866228614, -0.01873096047969504,   1.1779849163211837]),
    ("RShoulderPitch", [-0.20476068808010833,  2.064502890543283,    -0.8282692636641956]),
    ("RShoulderRoll",  [0.30135729490788893,   0.27576597973447214,   0.005594905457186251]),
    ("LElbowRoll",     [-0.46771604119847854, -1.1181234288083581,   -0.22822296284860696]),
    ("RElbowRoll",     [1.4456592974368798,    0.8840014639503996,    0.6437560572881716]),
    ("LHipYawPitch",   [-0.15734207161335353, -0.40165524174716677,   0.022983416189864093]),
    ("LHipRoll",       [0.06788902382179328,   0.554422710628158,    -0.006619059572515729]),
    ("LHipPitch",      [-1.4159471546520188,   0.4832721660724782,   -0.790576855429234]),
    ("LKneePitch",     [1.4453788066048452,    1.0712918349346565,    1.5186579480797835]),
    ("RHipRoll",       [0.37924681316670567,   0.1274278082457407,    0.11336088221082644]),
    ("RHipPitch",      [-0.7922127435964772,  -1.2681364408045275,    0.4123818984398437]),
    ("RKneePitch",     [0.6525408963473528,    0.8061345297994831,    0.8152035972610953]),
];

/// The roll's keyframes with every move cut to `share`: the first posture (the roll-over demo's), then three.
pub fn timid_keyframes(share: f64) -> Vec<(f64, [f64; 25])> {
    let rest = KEYFRAMES[0].1;
    let mut keyframes = vec![(0.0, rest)];
    for (k, secs) in ROLL_SECS.iter().enumerate() {
        let mut q = rest;
        for (name, angles) in &ROLL {
            let i = MOTORS.iter().position(|m| m == name).expect("a roll joint is one of the 25 motors");
            q[i] = rest[i] + share * (angles[k] - rest[i]);
        }
        keyframes.push((*secs, q));
    }
    keyframes
}

/// Generates `p.demos` timid roll-over recordings for `robot` (its limits clamp every angle).
pub fn timid_rollover_demos(
    p: &RolloverParams,
    robot: &RobotModel,
    seed: u64,
) -> Result<Vec<RolloverDemo>, SynthError> {
    keyframe_demos(p, &timid_keyframes(SHARE), "the timid roll-over", robot, seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::synth::rollover_csv;

    use crate::algo::synth::test_nao as nao;

    #[test]
    fn the_recording_is_the_searched_roll_with_every_move_cut_to_its_share() {
        let robot = nao();
        let full = keyframe_demos(&RolloverParams::clean(), &timid_keyframes(1.0), "the roll", &robot, 0).unwrap();
        let timid = timid_rollover_demos(&RolloverParams::clean(), &robot, 0).unwrap();
        let (full, timid) = (&full[0], &timid[0]);
        assert_eq!(full.time_secs, timid.time_secs);
        // 0.5 s at rest, the three moves one after another, 0.5 s held.
        let end = 0.5 + ROLL_SECS.iter().sum::<f64>() + 0.5;
        assert!((timid.time_secs.last().unwrap() - end).abs() < 0.04, "{:?}", timid.time_secs.last());
        let rest = KEYFRAMES[0].1;
        let mut largest: f64 = 0.0;
        for (f, t) in full.joints.iter().zip(&timid.joints) {
            for i in 0..25 {
                let want = rest[i] + SHARE * (f[i] - rest[i]);
                assert!((t[i] - want).abs() < 1e-12, "{}: {} vs {want}", MOTORS[i], t[i]);
                largest = largest.max((f[i] - rest[i]).abs());
            }
        }
        // The roll moves (RShoulderPitch swings from 1.4 to 2.06 and back to -0.83 rad), and within every limit.
        assert!(largest > 2.0, "{largest}");
        for q in &timid.joints {
            for (i, v) in q.iter().enumerate() {
                let j = &robot.joints[robot.joint(MOTORS[i]).unwrap()];
                assert!(*v >= j.lower() && *v <= j.upper(), "{} = {v}", MOTORS[i]);
            }
        }
        // Untouched joints stay in the first posture throughout.
        let ankle = MOTORS.iter().position(|m| *m == "LAnklePitch").unwrap();
        assert!(timid.joints.iter().all(|q| q[ankle] == rest[ankle]));
    }

    #[test]
    fn the_shipped_timid_demo_is_this_generator_s_output() {
        // `lfd generate rollover-timid --seed 1`.
        let demo = &timid_rollover_demos(&RolloverParams::clean(), &nao(), 1).unwrap()[0];
        let shipped = include_str!("../../../../experiments/data/rollover-timid/demo-01.csv");
        assert!(rollover_csv(demo) == shipped, "timid roll-over demo differs");
    }
}
