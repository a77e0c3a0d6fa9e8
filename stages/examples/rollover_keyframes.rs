//! Is a roll-over within the simulated Nao's reach at all? A particle swarm over three keyframe postures of 14
//! joints (head yaw, shoulders, elbows, hips, knees) and the three moves' durations, not held to any
//! demonstration's subspace: the robot starts lying on its back in the roll-over demo's first posture, moves through
//! the three keyframes by minimum-jerk submovements (the roll-over generator's), holds the last, and is scored by
//! `rollover` ((1 − z of the torso's front axis) / 2, as `simulate` scores it). The best motion is then replayed
//! in 8 perturbed worlds (friction ±20 %, motor gains ±20 %, link masses ±10 %, drawn as `simulate`'s robustness
//! check draws them, but from SEED: other worlds than an experiment's) and counted a success at 0.9.
//!
//! `cargo run --release -p lfd-stages --example rollover_keyframes -- [PARTICLES [ITERATIONS [SEED [CSV]]]]`
//! (defaults 24, 25, 3): prints the swarm's best per iteration, the best keyframes and the scores in the perturbed
//! worlds; with CSV, writes the best motion there as a roll-over recording (`load_demos` reads it).
//! Deterministic: the same arguments give the same numbers at any thread count.

use stages::algo::pso::{Settings as SwarmSettings, Stop, Swarm};
use stages::algo::robot::{RobotModel, parse_urdf};
use stages::algo::sim::{InitialPose, Perturbation, Settings, simulate};
use stages::algo::synth::{MOTORS, RolloverParams, keyframe_demos, rollover_csv, rollover_demos};
use stages::types::ServoTrajectory;

const URDF: &str = include_str!("../../experiments/robots/nao.urdf");
/// The joints the keyframes set; the others keep the first posture.
const SEARCHED: [&str; 14] = [
    "HeadYaw",
    "LShoulderPitch",
    "LShoulderRoll",
    "RShoulderPitch",
    "RShoulderRoll",
    "LElbowRoll",
    "RElbowRoll",
    "LHipYawPitch",
    "LHipRoll",
    "LHipPitch",
    "LKneePitch",
    "RHipRoll",
    "RHipPitch",
    "RKneePitch",
];
const KEYS: usize = 3;
/// Each move lasts between these (s).
const DURATION: (f64, f64) = (0.2, 1.2);

/// Plain keyframes: no jitter, no noise, one move after the other.
fn exact() -> RolloverParams {
    RolloverParams { noise: 0.0, angle_jitter: 0.0, duration_jitter: 0.0, overlap: 0.0, ..RolloverParams::default() }
}

/// The motion a candidate stands for: the first posture, then the keyframes of `x` (KEYS × SEARCHED angles, then
/// KEYS durations).
fn motion(x: &[f64], first: &[f64; 25], robot: &RobotModel) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut keyframes = vec![(0.0, *first)];
    for k in 0..KEYS {
        let mut q = *first;
        for (j, name) in SEARCHED.iter().enumerate() {
            let i = MOTORS.iter().position(|m| m == name).expect("a motor");
            q[i] = x[k * SEARCHED.len() + j];
        }
        keyframes.push((x[KEYS * SEARCHED.len() + k], q));
    }
    let d = keyframe_demos(&exact(), &keyframes, "the keyframes", robot, 0).expect("valid keyframes").remove(0);
    (d.time_secs, d.joints)
}

fn trajectory(time_secs: Vec<f64>, positions: Vec<Vec<f64>>) -> ServoTrajectory {
    ServoTrajectory { time_secs, joint_names: MOTORS.iter().map(|m| (*m).to_owned()).collect(), positions }
}

/// The `rollover` score of playing `t` from the back in the world `s`; 0 when the simulation fails.
fn score(t: &ServoTrajectory, s: &Settings) -> f64 {
    simulate(URDF, t, InitialPose::Back, s).map_or(0.0, |run| (1.0 - run.front_z.last().copied().unwrap_or(1.0)) / 2.0)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number = |i: usize, default: u64| args.get(i).map_or(default, |a| a.parse().expect("a whole number"));
    let (particles, iterations, seed) = (number(0, 24) as usize, number(1, 25) as usize, number(2, 3));
    let robot = parse_urdf(URDF).expect("the Nao");
    let demo = rollover_demos(&exact(), &robot, 0).expect("the roll-over keyframes").remove(0);
    let mut first = [0.0; 25];
    first.copy_from_slice(&demo.joints[0]);
    let (mut lower, mut upper) = (Vec::new(), Vec::new());
    for _ in 0..KEYS {
        for name in SEARCHED {
            let j = &robot.joints[robot.joint(name).expect("a Nao joint")];
            lower.push(j.lower());
            upper.push(j.upper());
        }
    }
    lower.extend([DURATION.0; KEYS]);
    upper.extend([DURATION.1; KEYS]);
    let mut swarm = Swarm::new(SwarmSettings { particles, ..SwarmSettings::default() }, lower, upper, None, seed);
    let stop = Stop { max_evaluations: particles * iterations, patience: None, tol: 0.0, target: None };
    let nominal = Settings::default();
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    for iteration in 0..iterations {
        let xs = swarm.x.clone();
        // The swarm minimizes: it sees −rollover. Each candidate is one independent world, so the order of the
        // results, not the threads, fixes the bits.
        let values: Vec<f64> = std::thread::scope(|s| {
            let chunks: Vec<_> = xs
                .chunks(xs.len().div_ceil(threads))
                .map(|chunk| {
                    let (robot, nominal) = (&robot, &nominal);
                    s.spawn(move || {
                        chunk
                            .iter()
                            .map(|x| {
                                let (t, q) = motion(x, &first, robot);
                                -score(&trajectory(t, q), nominal)
                            })
                            .collect::<Vec<f64>>()
                    })
                })
                .collect();
            chunks.into_iter().flat_map(|h| h.join().expect("a simulation thread")).collect()
        });
        let done = swarm.observe(&values, &stop);
        println!("iteration {iteration}: best rollover {:.3}", -swarm.best().1);
        if done.is_some() {
            break;
        }
    }
    let (best, f) = swarm.best();
    println!("best rollover {:.4}", -f);
    for k in 0..KEYS {
        let angles: Vec<String> =
            SEARCHED.iter().enumerate().map(|(j, n)| format!("{n} {:.2}", best[k * SEARCHED.len() + j])).collect();
        println!("keyframe {} ({:.2} s): {}", k + 1, best[KEYS * SEARCHED.len() + k], angles.join(", "));
    }
    let (t, q) = motion(best, &first, &robot);
    let played = trajectory(t.clone(), q.clone());
    let by = Perturbation { friction: 0.2, gains: 0.2, masses: 0.1, slope_deg: 0.0 };
    let links = simulate(URDF, &played, InitialPose::Back, &nominal).expect("simulates").link_names.len();
    let worlds: Vec<f64> = (0..8).map(|w| score(&played, &nominal.perturbed(&by, links, seed, w))).collect();
    let ok = worlds.iter().filter(|s| **s >= 0.9).count();
    let shown: Vec<String> = worlds.iter().map(|s| format!("{s:.3}")).collect();
    println!("8 perturbed worlds: {} (rolled over in {ok} of 8)", shown.join(", "));
    if let Some(path) = args.get(3) {
        let csv = rollover_csv(&stages::algo::synth::RolloverDemo { time_secs: t, joints: q });
        std::fs::write(path, csv).expect("the CSV is written");
        println!("the best motion is in {path}");
    }
}
