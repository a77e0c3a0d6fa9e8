//! The Nao tasks: kinesthetic-like demonstrations of the right arm (reach an object, then carry it to a goal; pass
//! over an obstacle), generated in joint space. Pure: the robot model arrives as an argument.
//!
//! Each demo is a sequence of minimum-jerk moves in joint space (Flash & Hogan 1985) between via points that
//! inverse kinematics (`algo::ik`) finds for task-space targets, from a jittered rest posture, with jittered
//! durations and smooth joint noise tapered to zero at every via point (the grasp and the goal are exact). A move
//! may pass through an intermediate posture without stopping: q(τ) = q_a + s(τ)(q_b − q_a) + sin²(πτ)(q_via − (q_a +
//! q_b)/2), which is q_via at τ = ½ (the carry's lift over the table, the obstacle's apex). The hand pose is the
//! forward kinematics of the joints, as when the robot replays its recorded servo angles.

use super::motion::{intervals, jittered, min_jerk, smooth_noise, taper, uniform};
use super::{SynthError, Xoshiro256PlusPlus, invalid};
pub use crate::algo::frames::Aabb;
use crate::algo::ik::{Limits, Settings, track};
use crate::algo::robot::{Chain, RobotModel};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Draws a point uniformly in a box.
fn sample(b: &Aabb, rng: &mut Xoshiro256PlusPlus) -> Vector3<f64> {
    Vector3::from_fn(|i, _| uniform(rng, b.min[i], b.max[i]))
}

fn check_box(b: &Aabb, field: &str) -> Result<(), SynthError> {
    if b.is_valid() {
        Ok(())
    } else {
        Err(invalid(field, "a box with finite `min` ≤ `max` on every axis", &format!("{b:?}")))
    }
}

/// Settings of the `nao_reach` task: from rest, reach an object (from above), hold it, carry it to a goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NaoReachParams {
    /// Number of demonstrations (≥ 1). Default 6.
    pub demos: usize,
    /// Sample rate, Hz, in (0, 1000]. Default 50 (the Nao's servo loop logs at 50–100 Hz).
    pub sample_rate_hz: f64,
    /// Standard deviation of the smooth joint noise, rad, in [0, 0.1]. Default 0.01.
    pub noise: f64,
    /// Width of the noise's Gaussian low-pass kernel, s, in (0, 10]. Default 0.1.
    pub noise_smoothing_secs: f64,
    /// Rest posture of the right arm (RShoulderPitch, RShoulderRoll, RElbowYaw, RElbowRoll, RWristYaw), rad.
    /// Default [1.4, −0.2, 1.2, 0.5, 0.0]: the arm hanging forward.
    pub rest: [f64; 5],
    /// Each rest joint is jittered uniformly by up to this, rad, in [0, 0.5]. Default 0.1.
    pub rest_jitter: f64,
    /// Where the object is drawn (torso frame, m). Default x 0.16–0.19, y −0.13…−0.07, z 0.01–0.05.
    pub object_region: Aabb,
    /// Largest yaw of the object about z, rad, in [0, π]. Default 0.4.
    pub object_yaw: f64,
    /// Where the goal is drawn (torso frame, m). Default x 0.14–0.17, y −0.22…−0.18, z 0.06–0.10.
    pub goal_region: Aabb,
    /// The hand comes down on the object from this height above it, m, in [0, 0.1]. Default 0.03.
    pub approach_height: f64,
    /// The carry passes this high above the middle of object and goal, m, in [0, 0.1]. Default 0.04.
    pub lift: f64,
    /// Nominal durations: reach (to above the object, then down), hold, carry; s, each in (0, 60]. Defaults 1.5,
    /// 0.5, 1.5.
    pub reach_secs: f64,
    pub hold_secs: f64,
    pub carry_secs: f64,
    /// Relative jitter of each duration, in [0, 0.5). Default 0.2.
    pub duration_jitter: f64,
}

impl Default for NaoReachParams {
    fn default() -> Self {
        Self {
            demos: 6,
            sample_rate_hz: 50.0,
            noise: 0.01,
            noise_smoothing_secs: 0.1,
            rest: [1.4, -0.2, 1.2, 0.5, 0.0],
            rest_jitter: 0.1,
            object_region: Aabb { min: [0.16, -0.13, 0.01], max: [0.19, -0.07, 0.05] },
            object_yaw: 0.4,
            goal_region: Aabb { min: [0.14, -0.22, 0.06], max: [0.17, -0.18, 0.10] },
            approach_height: 0.03,
            lift: 0.04,
            reach_secs: 1.5,
            hold_secs: 0.5,
            carry_secs: 1.5,
            duration_jitter: 0.2,
        }
    }
}

/// Settings of the `nao_obstacle` task: from a start on the table, over a box-shaped obstacle, to a goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NaoObstacleParams {
    /// Number of demonstrations (≥ 1). Default 2.
    pub demos: usize,
    /// Height of the obstacle above the table, m, in (0, 0.2]. Default 0.08.
    pub height: f64,
    /// Several heights instead: `demos` demonstrations over each, in this order (default none: `height` only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub heights: Vec<f64>,
    /// Centre of the obstacle's footprint (x, y, torso frame, m). Default [0.17, −0.10].
    pub obstacle_xy: [f64; 2],
    /// Footprint size (x, y), m, each in (0, 0.2]. Default [0.04, 0.03].
    pub footprint: [f64; 2],
    /// Height of the table in the torso frame, m. Default 0.0.
    pub table_z: f64,
    /// Where the hand starts and where it ends (torso frame, m). Defaults: around (0.17, −0.03, 0.015) and
    /// (0.17, −0.18, 0.015).
    pub start_region: Aabb,
    pub goal_region: Aabb,
    /// The path's apex is this far above the obstacle top, plus up to `clearance_jitter`, m. Defaults 0.03, 0.02.
    pub clearance: f64,
    pub clearance_jitter: f64,
    /// Sample rate (Hz), noise (rad) and its smoothing (s), as for `nao_reach`. Defaults 50, 0.005, 0.1.
    pub sample_rate_hz: f64,
    pub noise: f64,
    pub noise_smoothing_secs: f64,
    /// Nominal duration, s, in (0, 60], and its relative jitter in [0, 0.5). Defaults 2.0, 0.15.
    pub duration_secs: f64,
    pub duration_jitter: f64,
}

impl Default for NaoObstacleParams {
    fn default() -> Self {
        Self {
            demos: 2,
            height: 0.08,
            heights: Vec::new(),
            obstacle_xy: [0.17, -0.10],
            footprint: [0.04, 0.03],
            table_z: 0.0,
            start_region: Aabb { min: [0.16, -0.04, 0.01], max: [0.18, -0.02, 0.02] },
            goal_region: Aabb { min: [0.16, -0.19, 0.01], max: [0.18, -0.17, 0.02] },
            clearance: 0.03,
            clearance_jitter: 0.02,
            sample_rate_hz: 50.0,
            noise: 0.005,
            noise_smoothing_secs: 0.1,
            duration_secs: 2.0,
            duration_jitter: 0.15,
        }
    }
}

fn range(field: &str, v: f64, what: &str, ok: impl Fn(f64) -> bool) -> Result<(), SynthError> {
    if v.is_finite() && ok(v) { Ok(()) } else { Err(invalid(field, what, &v)) }
}

fn check_demos(demos: usize, rate: f64, noise: f64, smoothing: f64, jitter: f64) -> Result<(), SynthError> {
    if !(1..=1000).contains(&demos) {
        return Err(invalid("demos", "in 1..=1000", &demos));
    }
    range("sample_rate_hz", rate, "in (0, 1000]", |v| v > 0.0 && v <= 1000.0)?;
    range("noise", noise, "in [0, 0.1] rad", |v| (0.0..=0.1).contains(&v))?;
    range("noise_smoothing_secs", smoothing, "in (0, 10]", |v| v > 0.0 && v <= 10.0)?;
    range("duration_jitter", jitter, "in [0, 0.5)", |v| (0.0..0.5).contains(&v))
}

impl NaoReachParams {
    pub fn check(&self) -> Result<(), SynthError> {
        check_demos(self.demos, self.sample_rate_hz, self.noise, self.noise_smoothing_secs, self.duration_jitter)?;
        if !self.rest.iter().all(|v| v.is_finite()) {
            return Err(invalid("rest", "5 finite angles", &format!("{:?}", self.rest)));
        }
        range("rest_jitter", self.rest_jitter, "in [0, 0.5]", |v| (0.0..=0.5).contains(&v))?;
        check_box(&self.object_region, "object_region")?;
        check_box(&self.goal_region, "goal_region")?;
        range("object_yaw", self.object_yaw, "in [0, π]", |v| (0.0..=std::f64::consts::PI).contains(&v))?;
        range("approach_height", self.approach_height, "in [0, 0.1]", |v| (0.0..=0.1).contains(&v))?;
        range("lift", self.lift, "in [0, 0.1]", |v| (0.0..=0.1).contains(&v))?;
        for (f, v) in [("reach_secs", self.reach_secs), ("hold_secs", self.hold_secs), ("carry_secs", self.carry_secs)]
        {
            range(f, v, "in (0, 60]", |v| v > 0.0 && v <= 60.0)?;
        }
        Ok(())
    }
}

impl NaoObstacleParams {
    pub fn check(&self) -> Result<(), SynthError> {
        check_demos(self.demos, self.sample_rate_hz, self.noise, self.noise_smoothing_secs, self.duration_jitter)?;
        range("height", self.height, "in (0, 0.2]", |v| v > 0.0 && v <= 0.2)?;
        for (i, h) in self.heights.iter().enumerate() {
            range(&format!("heights[{i}]"), *h, "in (0, 0.2]", |v| v > 0.0 && v <= 0.2)?;
        }
        if self.heights.len() > 20 {
            return Err(invalid("heights", "at most 20 heights", &self.heights.len()));
        }
        for (i, v) in self.footprint.iter().enumerate() {
            range(&format!("footprint[{i}]"), *v, "in (0, 0.2]", |v| v > 0.0 && v <= 0.2)?;
        }
        if !self.obstacle_xy.iter().chain([&self.table_z]).all(|v| v.is_finite()) {
            return Err(invalid("obstacle_xy", "finite", &format!("{:?}", self.obstacle_xy)));
        }
        check_box(&self.start_region, "start_region")?;
        check_box(&self.goal_region, "goal_region")?;
        range("clearance", self.clearance, "in (0, 0.1]", |v| v > 0.0 && v <= 0.1)?;
        range("clearance_jitter", self.clearance_jitter, "in [0, 0.1]", |v| (0.0..=0.1).contains(&v))?;
        range("duration_secs", self.duration_secs, "in (0, 60]", |v| v > 0.0 && v <= 60.0)
    }

    /// The obstacle as a box (torso frame).
    pub fn obstacle(&self) -> Aabb {
        let [x, y] = self.obstacle_xy;
        let [w, d] = self.footprint;
        Aabb {
            min: [x - w / 2.0, y - d / 2.0, self.table_z],
            max: [x + w / 2.0, y + d / 2.0, self.table_z + self.height],
        }
    }
}

/// One generated demonstration of the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct NaoDemo {
    pub time_secs: Vec<f64>,
    /// Per sample, one angle per arm joint (rad).
    pub joints: Vec<Vec<f64>>,
    /// Per sample, the gripper's position (m) and orientation `[w, x, y, z]` from forward kinematics.
    pub ee: Vec<[f64; 3]>,
    pub ee_quaternion: Vec<[f64; 4]>,
    /// Static objects, sorted by name: name, position (m), orientation `[w, x, y, z]`.
    pub objects: Vec<(String, [f64; 3], [f64; 4])>,
}

/// The right arm of a robot: the chain from `torso` to `r_gripper` with the hand joint locked, and its limits.
pub struct Arm {
    pub chain: Chain,
    pub limits: Limits,
}

impl Arm {
    pub fn right(robot: &RobotModel) -> Result<Self, SynthError> {
        let chain = robot.chain("torso", "r_gripper", &[("RHand", 0.0)]).map_err(SynthError::Geometry)?;
        if chain.len() != 5 {
            return Err(SynthError::Geometry(format!(
                "the right arm has {} joints; the Nao tasks need 5",
                chain.len()
            )));
        }
        let limits = Limits::of(robot, &chain);
        Ok(Self { chain, limits })
    }

    /// Joint angles that put the gripper at `target`, starting from `from`; `None` when it cannot get within 1 mm.
    fn solve(&self, from: &[f64], target: &Vector3<f64>) -> Option<Vec<f64>> {
        let settings = Settings { first_iterations: 300, ..Settings::default() };
        let tr = track(
            &self.chain,
            &Vector3::zeros(),
            &self.limits,
            from,
            from,
            &[0.0],
            &[*target],
            &[Matrix3::identity()],
            &settings,
        )
        .ok()?;
        (tr.residual[0] < 1e-3).then(|| tr.positions[0].clone())
    }
}

/// Attempts at drawing a reachable scene before giving up.
const ATTEMPTS: usize = 200;

/// Generates `nao_reach` demonstrations; objects `goal` and `object`.
pub fn nao_reach_demos(p: &NaoReachParams, arm: &Arm, seed: u64) -> Result<Vec<NaoDemo>, SynthError> {
    p.check()?;
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut out = Vec::with_capacity(p.demos);
    for d in 0..p.demos {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
        let rest: Vec<f64> = (0..5)
            .map(|i| {
                (p.rest[i] + uniform(&mut rng, -p.rest_jitter, p.rest_jitter))
                    .clamp(arm.limits.lower[i], arm.limits.upper[i])
            })
            .collect();
        let mut scene = None;
        for _ in 0..ATTEMPTS {
            let object = sample(&p.object_region, &mut rng);
            let goal = sample(&p.goal_region, &mut rng);
            let yaw = uniform(&mut rng, -p.object_yaw, p.object_yaw);
            let above = object + Vector3::new(0.0, 0.0, p.approach_height);
            let apex = 0.5 * (object + goal) + Vector3::new(0.0, 0.0, p.lift);
            let Some(q_above) = arm.solve(&rest, &above) else { continue };
            let Some(q_object) = arm.solve(&q_above, &object) else { continue };
            let Some(q_apex) = arm.solve(&q_object, &apex) else { continue };
            let Some(q_goal) = arm.solve(&q_apex, &goal) else { continue };
            scene = Some((object, goal, yaw, [q_above, q_object, q_apex, q_goal]));
            break;
        }
        let Some((object, goal, yaw, [q_above, q_object, q_apex, q_goal])) = scene else {
            return Err(SynthError::Geometry(format!(
                "demo {}: no reachable object and goal in {ATTEMPTS} draws; move `object_region` and `goal_region` within the arm's reach",
                d + 1
            )));
        };
        let j = p.duration_jitter;
        let reach = jittered(&mut rng, p.reach_secs, j);
        let moves = [
            Move { from: rest.clone(), to: q_above.clone(), via: None, secs: 0.7 * reach },
            Move { from: q_above, to: q_object.clone(), via: None, secs: 0.3 * reach },
            Move { from: q_object.clone(), to: q_object.clone(), via: None, secs: jittered(&mut rng, p.hold_secs, j) },
            Move { from: q_object, to: q_goal, via: Some(q_apex), secs: jittered(&mut rng, p.carry_secs, j) },
        ];
        let yaw_q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        let objects = vec![
            ("goal".to_string(), goal.into(), [1.0, 0.0, 0.0, 0.0]),
            ("object".to_string(), object.into(), quat(&yaw_q)),
        ];
        out.push(render(arm, &moves, p.sample_rate_hz, p.noise, p.noise_smoothing_secs, objects, &mut rng));
    }
    Ok(out)
}

/// Generates `nao_obstacle` demonstrations over an obstacle of `p.height` (or `p.demos` over each of `p.heights`,
/// each height from its own seed); objects `goal` and `obstacle` (the centre of the obstacle's top face).
pub fn nao_obstacle_demos(p: &NaoObstacleParams, arm: &Arm, seed: u64) -> Result<Vec<NaoDemo>, SynthError> {
    p.check()?;
    if !p.heights.is_empty() {
        let mut all = Vec::new();
        let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
        for &height in &p.heights {
            let one = NaoObstacleParams { height, heights: Vec::new(), ..p.clone() };
            all.extend(nao_obstacle_demos(&one, arm, master.random::<u64>())?);
        }
        return Ok(all);
    }
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    let obstacle = p.obstacle();
    let top = Vector3::new(p.obstacle_xy[0], p.obstacle_xy[1], p.table_z + p.height);
    let nominal = NaoReachParams::default().rest;
    let mut out = Vec::with_capacity(p.demos);
    for d in 0..p.demos {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
        let mut scene = None;
        for _ in 0..ATTEMPTS {
            let start = sample(&p.start_region, &mut rng);
            let goal = sample(&p.goal_region, &mut rng);
            let apex = top + Vector3::new(0.0, 0.0, p.clearance + uniform(&mut rng, 0.0, p.clearance_jitter));
            let Some(q_start) = arm.solve(&nominal, &start) else { continue };
            let Some(q_apex) = arm.solve(&q_start, &apex) else { continue };
            let Some(q_goal) = arm.solve(&q_apex, &goal) else { continue };
            scene = Some((goal, [q_start, q_apex, q_goal]));
            break;
        }
        let Some((goal, [q_start, q_apex, q_goal])) = scene else {
            return Err(SynthError::Geometry(format!(
                "demo {}: no reachable start, apex and goal in {ATTEMPTS} draws for an obstacle {} m high",
                d + 1,
                p.height
            )));
        };
        let secs = jittered(&mut rng, p.duration_secs, p.duration_jitter);
        let moves = [Move { from: q_start, to: q_goal, via: Some(q_apex), secs }];
        let objects = vec![
            ("goal".to_string(), goal.into(), [1.0, 0.0, 0.0, 0.0]),
            ("obstacle".to_string(), top.into(), [1.0, 0.0, 0.0, 0.0]),
        ];
        let demo = render(arm, &moves, p.sample_rate_hz, p.noise, p.noise_smoothing_secs, objects, &mut rng);
        let clearance = demo.ee.iter().map(|e| obstacle.distance(e)).fold(f64::INFINITY, f64::min);
        if !(clearance > 0.0) {
            return Err(SynthError::Geometry(format!(
                "demo {}: the joint-space motion touches the obstacle (clearance {clearance:.4} m); raise `clearance`",
                d + 1
            )));
        }
        out.push(demo);
    }
    Ok(out)
}

/// A minimum-jerk move in joint space, optionally through `via` at its middle.
struct Move {
    from: Vec<f64>,
    to: Vec<f64>,
    via: Option<Vec<f64>>,
    secs: f64,
}

fn quat(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

fn render(
    arm: &Arm,
    moves: &[Move],
    rate: f64,
    noise: f64,
    smoothing: f64,
    objects: Vec<(String, [f64; 3], [f64; 4])>,
    rng: &mut Xoshiro256PlusPlus,
) -> NaoDemo {
    let mut demo =
        NaoDemo { time_secs: Vec::new(), joints: Vec::new(), ee: Vec::new(), ee_quaternion: Vec::new(), objects };
    let mut t0 = 0.0;
    for (m, mv) in moves.iter().enumerate() {
        let n = intervals(mv.secs, rate);
        let channels: Vec<Vec<f64>> = (0..5).map(|_| smooth_noise(rng, n + 1, smoothing * rate)).collect();
        // Every move's first sample repeats the previous move's last: skip it after the first move.
        #[allow(clippy::needless_range_loop)] // `k` is the sample index of the time, the phase and the noise.
        for k in usize::from(m > 0)..=n {
            let tau = k as f64 / n as f64;
            let s = min_jerk(tau);
            let q: Vec<f64> = (0..5)
                .map(|i| {
                    let mut v = mv.from[i] + s * (mv.to[i] - mv.from[i]);
                    if let Some(via) = &mv.via {
                        v += taper(tau) * (via[i] - 0.5 * (mv.from[i] + mv.to[i]));
                    }
                    v += noise * taper(tau) * channels[i][k];
                    v.clamp(arm.limits.lower[i], arm.limits.upper[i])
                })
                .collect();
            let pose = arm.chain.pose(&q);
            demo.time_secs.push(t0 + k as f64 / rate);
            demo.ee.push(pose.translation.vector.into());
            demo.ee_quaternion.push(quat(&pose.rotation));
            demo.joints.push(q);
        }
        t0 += n as f64 / rate;
    }
    demo
}

/// Writes a demo as CSV in `load_demos`' convention: `t`, `j.JOINT`…, `x y z`, `qw qx qy qz`, then per object
/// `OBJ.x OBJ.y OBJ.z OBJ.qw OBJ.qx OBJ.qy OBJ.qz`.
pub fn nao_csv(demo: &NaoDemo, joint_names: &[String]) -> String {
    let mut out = String::from("t");
    for j in joint_names {
        let _ = write!(out, ",j.{j}");
    }
    out.push_str(",x,y,z,qw,qx,qy,qz");
    for (name, _, _) in &demo.objects {
        for c in ["x", "y", "z", "qw", "qx", "qy", "qz"] {
            let _ = write!(out, ",{name}.{c}");
        }
    }
    out.push('\n');
    for k in 0..demo.time_secs.len() {
        let _ = write!(out, "{}", demo.time_secs[k]);
        for v in demo.joints[k].iter().chain(&demo.ee[k]).chain(&demo.ee_quaternion[k]) {
            let _ = write!(out, ",{v}");
        }
        for (_, p, q) in &demo.objects {
            for v in p.iter().chain(q) {
                let _ = write!(out, ",{v}");
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> (RobotModel, Arm) {
        let r = crate::algo::robot::parse_urdf(include_str!("../../../../experiments/robots/nao.urdf")).unwrap();
        let a = Arm::right(&r).unwrap();
        (r, a)
    }

    fn within(a: &[f64; 3], b: &[f64; 3]) -> f64 {
        (Vector3::from(*a) - Vector3::from(*b)).norm()
    }

    #[test]
    fn reach_demos_grasp_the_object_end_at_the_goal_and_stay_in_the_limits() {
        let (_, arm) = arm();
        let p = NaoReachParams::default();
        let demos = nao_reach_demos(&p, &arm, 5).unwrap();
        assert_eq!(demos.len(), 6);
        assert_eq!(demos, nao_reach_demos(&p, &arm, 5).unwrap(), "the same seed gives the same demos");
        assert_ne!(demos, nao_reach_demos(&p, &arm, 6).unwrap());
        for d in &demos {
            let (goal, object) = (d.objects[0].1, d.objects[1].1);
            let closest = d.ee.iter().map(|e| within(e, &object)).fold(f64::INFINITY, f64::min);
            assert!(closest < 1e-3, "the hand reaches the object: {closest}");
            assert!(within(d.ee.last().unwrap(), &goal) < 1e-3);
            for q in &d.joints {
                for (i, &qi) in q.iter().enumerate() {
                    assert!(qi >= arm.limits.lower[i] && qi <= arm.limits.upper[i]);
                }
            }
            assert!(d.time_secs.windows(2).all(|w| w[1] > w[0]));
            // The forward kinematics of the recorded joints is the recorded hand pose.
            let k = d.time_secs.len() / 3;
            let pose = arm.chain.pose(&d.joints[k]);
            assert!(within(&pose.translation.vector.into(), &d.ee[k]) < 1e-15);
        }
    }

    #[test]
    fn obstacle_demos_clear_every_trained_height() {
        let (_, arm) = arm();
        for h in [0.05, 0.08, 0.12, 0.15] {
            let p = NaoObstacleParams { height: h, demos: 3, ..NaoObstacleParams::default() };
            let demos = nao_obstacle_demos(&p, &arm, 1).unwrap();
            let obstacle = p.obstacle();
            for d in &demos {
                let clearance = d.ee.iter().map(|e| obstacle.distance(e)).fold(f64::INFINITY, f64::min);
                assert!(clearance > 0.005, "height {h}: clearance {clearance}");
                let top = d.ee.iter().map(|e| e[2]).fold(f64::NEG_INFINITY, f64::max);
                assert!(top > h + p.clearance - 0.002, "height {h}: apex {top}");
            }
        }
    }

    #[test]
    fn several_heights_give_demos_over_each() {
        let (_, arm) = arm();
        let p = NaoObstacleParams { heights: vec![0.05, 0.15], demos: 2, ..NaoObstacleParams::default() };
        let demos = nao_obstacle_demos(&p, &arm, 3).unwrap();
        let tops: Vec<f64> = demos.iter().map(|d| d.objects[1].1[2]).collect();
        assert_eq!(tops, [0.05, 0.05, 0.15, 0.15]);
    }

    #[test]
    fn the_csv_is_read_back_by_load_demos_with_joints_pose_and_objects() {
        let (r, arm) = arm();
        let d = &nao_reach_demos(&NaoReachParams { demos: 1, ..NaoReachParams::default() }, &arm, 2).unwrap()[0];
        let csv = nao_csv(d, &arm.chain.joint_names);
        let demos = crate::load_demo_files(&[pipeline::FileInput::from_bytes("d.csv", csv.into_bytes())], 2).unwrap();
        assert_eq!((demos.dims, demos.orientation), (3, crate::types::Orientation::Quaternion));
        assert_eq!(demos.object_names, ["goal", "object"]);
        assert_eq!(demos.joint_names, arm.chain.joint_names);
        let back = &demos.demos[0];
        assert_eq!(&back.joints[10], d.joints[10].as_slice());
        assert_eq!(&back.ee_orientation[10], d.ee_quaternion[10].as_slice());
        assert_eq!(r.name, "nao");
    }

    #[test]
    fn rejected_settings() {
        let bad = |p: NaoReachParams, field: &str| match p.check() {
            Err(SynthError::InvalidParam { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{other:?}"),
        };
        bad(NaoReachParams { demos: 0, ..NaoReachParams::default() }, "demos");
        bad(NaoReachParams { noise: 0.5, ..NaoReachParams::default() }, "noise");
        bad(NaoReachParams { lift: -0.1, ..NaoReachParams::default() }, "lift");
        bad(
            NaoReachParams {
                object_region: Aabb { min: [0.2, 0.0, 0.0], max: [0.1, 0.0, 0.0] },
                ..NaoReachParams::default()
            },
            "object_region",
        );
        let far = NaoReachParams {
            object_region: Aabb { min: [0.6, 0.0, 0.0], max: [0.6, 0.0, 0.0] },
            demos: 1,
            ..NaoReachParams::default()
        };
        let (_, arm) = arm();
        assert!(
            matches!(nao_reach_demos(&far, &arm, 1), Err(SynthError::Geometry(m)) if m.contains("no reachable object"))
        );
        assert!(matches!(
            NaoObstacleParams { height: 0.0, ..NaoObstacleParams::default() }.check(),
            Err(SynthError::InvalidParam { .. })
        ));
    }
}
