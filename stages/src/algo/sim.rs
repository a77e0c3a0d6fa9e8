//! Physics simulation of a robot from its URDF (rapier3d, through rapier3d-urdf): the links as one multibody on a
//! ground plane, gravity −Z, a position motor per joint, a servo trajectory played on it. Pure: the URDF text and
//! the trajectory arrive as arguments; no IO, no threads, no clock. Deterministic: one world per call, stepped
//! sequentially, so the same inputs give the same bits.
//!
//! **Model.** Multibody joints (reduced coordinates) by default: a multibody cannot violate its joints, which is what a
//! servo-driven robot does (rapier's docs recommend it for robotics). Impulse joints ([`Joints::Impulse`]) are there
//! to compare: on the Nao they were 7x faster, but opened by millimetres under load and let the standing robot fall
//! (`cargo bench --bench sim`). The links keep
//! the URDF's masses and inertias and its collision shapes; adjacent links do not collide, nor do pairs whose
//! shapes already touch in the zero pose (a shoulder inside the torso's box, the soles side by side); other pairs
//! of links do (the arms against the torso and the legs). A joint's motor drives it to its target with `stiffness` and `damping` (rapier's
//! acceleration-based model), its force capped at the URDF's `effort`; the target moves towards the trajectory's
//! value at no more than the URDF's `velocity`, so commanded motion respects both limits, and the joint's own
//! limits are hard limits of the multibody. `RHipYawPitch` follows `LHipYawPitch` (the Nao's one hip motor).
//! Contacts with the ground use Coulomb friction `friction`.
//!
//! **Timing.** A fixed step of 1/`step_hz` s (default 200 Hz: the Nao's servo loop is 100 Hz, and half of that step
//! keeps the 5 kg body's contacts stable), solved in `substeps` substeps (default 4: a substep of 1/800 s). The
//! hand-set walk's travel converges as the substep shrinks: at the default it is 14 % above a 1/3200 s reference
//! (the tracking error within 17 %), at 1/1600 s within 5 % at half the speed, at 1/400 s 50 % above
//! (`cargo bench --bench sim`). Most of a step's time is the multibody's mass matrix and its factorization, rebuilt
//! at every substep inside rapier. Before the trajectory the robot lies or stands still for `settle_secs` at the
//! trajectory's first posture; after its end the last posture is held for `hold_secs`. The robot's bodies never
//! sleep: rapier puts a body at rest to sleep and a new motor target does not wake a multibody, so a robot lying
//! still while settling would ignore its trajectory.

use crate::types::ServoTrajectory;
use rapier3d::math::{Pose, Vector};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLinkHandle, UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};
use serde::{Deserialize, Serialize};

/// How the robot starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum InitialPose {
    /// Lying on its back (the torso's front axis up).
    Back,
    /// Lying on its front.
    Front,
    /// Standing upright on its soles.
    Standing,
}

/// How the links are joined.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Joints {
    /// One multibody in reduced coordinates: the joints hold exactly (the default).
    #[default]
    Multibody,
    /// Free bodies held together by impulse constraints, which the solver meets only approximately (for comparison).
    Impulse,
}

/// Simulation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    pub step_hz: f64,
    /// Solver substeps per step ([`DEFAULT_SUBSTEPS`]): the multibody's mass matrix is rebuilt at each.
    pub substeps: usize,
    pub stiffness: f64,
    pub damping: f64,
    pub friction: f64,
    pub settle_secs: f64,
    pub hold_secs: f64,
    /// States recorded per second.
    pub record_hz: f64,
    /// Per link (in the loader's order), a factor on its mass and inertia (empty: as in the URDF), for
    /// robustness checks.
    pub mass_scales: Vec<f64>,
    /// Motor gains in N·m/rad and N·m·s/rad (rapier's force-based model) instead of per unit of inertia.
    pub force_based: bool,
    /// Contacts between non-adjacent links of the robot (an arm against the torso).
    pub self_contacts: bool,
    /// Factor on every joint's effort limit (1: the URDF's).
    pub effort_scale: f64,
    /// The ground's rise along world x and y (tangents of the slope angles; 0: level). The ground stays the plane
    /// z = 0 and gravity tilts instead, which is the same physics: with x > 0 walking along +x climbs.
    pub slope: [f64; 2],
    /// Multibody (default) or impulse joints.
    pub joints: Joints,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            step_hz: 200.0,
            substeps: DEFAULT_SUBSTEPS,
            stiffness: 1e5,
            damping: 1e3,
            friction: 0.8,
            settle_secs: 0.5,
            hold_secs: 1.0,
            record_hz: 50.0,
            mass_scales: Vec::new(),
            force_based: false,
            self_contacts: true,
            effort_scale: 1.0,
            slope: [0.0, 0.0],
            joints: Joints::Multibody,
        }
    }
}

/// How far a perturbed world may differ from the nominal one: the largest relative change of friction, of the
/// motor gains (stiffness and damping together) and of each link's mass, and the ground's largest slope (degrees;
/// 0: level).
#[derive(Clone, Debug, PartialEq)]
pub struct Perturbation {
    pub friction: f64,
    pub gains: f64,
    pub masses: f64,
    pub slope_deg: f64,
}

impl Settings {
    /// Perturbed world `w` of `by`: factors drawn uniformly in 1 ± the fractions of `by` (one mass factor for each
    /// of `links` links) from `seed` and `w`; a slope of [½, 1] × `by.slope_deg` toward a uniform direction.
    #[must_use]
    pub fn perturbed(&self, by: &Perturbation, links: usize, seed: u64, w: u64) -> Settings {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed ^ w.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let mut factor = |f: f64| 1.0 + f * (2.0 * rng.random::<f64>() - 1.0);
        let friction = factor(by.friction);
        let gains = factor(by.gains);
        let mass_scales = (0..links).map(|_| factor(by.masses)).collect();
        // Drawn after the others, and only when asked, so that worlds without a slope stay as they were.
        let slope = if by.slope_deg > 0.0 {
            let angle = by.slope_deg.to_radians() * (0.5 + 0.5 * rng.random::<f64>());
            let toward = std::f64::consts::TAU * rng.random::<f64>();
            [angle.tan() * toward.cos(), angle.tan() * toward.sin()]
        } else {
            self.slope
        };
        Settings {
            friction: self.friction * friction,
            stiffness: self.stiffness * gains,
            damping: self.damping * gains,
            mass_scales,
            slope,
            ..self.clone()
        }
    }
}

/// What a simulation gives back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
    /// Times of the recorded states (s; 0 is the trajectory's start, negative while settling).
    pub time_secs: Vec<f64>,
    pub link_names: Vec<String>,
    /// Per link: its collision shapes, each as points on its surface in the link's frame (m): box corners, points
    /// around spheres and capsule ends, cylinder rims. The convex hull of a shape's points, projected, draws it.
    pub shapes: Vec<Vec<Vec<[f64; 3]>>>,
    /// Per recorded time, per link: position x y z (m) and orientation w x y z.
    pub poses: Vec<Vec<[f64; 7]>>,
    /// Per recorded time: the height of the head link (m) and the torso's front (x) and up (z) axes' z component.
    pub head_height: Vec<f64>,
    pub front_z: Vec<f64>,
    pub up_z: Vec<f64>,
    /// Per recorded time: the number of links touching the ground.
    pub ground_contacts: Vec<usize>,
    /// RMS and largest difference between commanded and reached joint angles while the trajectory plays (rad).
    pub tracking_rms: f64,
    pub tracking_max: f64,
    /// The joint where the largest difference occurred, and when (s).
    pub tracking_worst: Option<(String, f64)>,
    /// Largest distance between the two sides of a joint's anchor over the run (m), the constraint error of impulse
    /// joints; 0 for a multibody, whose reduced coordinates cannot open a joint (not measured).
    #[serde(default, skip_serializing_if = "crate::algo::is_zero")]
    pub joint_gap_max: f64,
}

/// Why a simulation has no result.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("the URDF does not load into the simulator: {0}")]
    Urdf(String),
    #[error("joint `{0}` of the trajectory is not a moving joint of the robot")]
    UnknownJoint(String),
    #[error("the robot has no link `{0}` (needed for {1})")]
    MissingLink(String, &'static str),
    #[error("the trajectory's `{joint}` is not a finite angle at t = {time} s")]
    NonFiniteTrajectory { joint: String, time: f64 },
    #[error("the simulation became unstable at t = {time:.3} s: {what}")]
    Unstable { time: f64, what: String },
}

/// Gravity in the ground's frame for a ground that rises by `slope` (tangents along x and y): 9.81 m/s² along
/// −(rise_x, rise_y, 1), the downhill normal of the plane z = rise_x·x + rise_y·y turned onto z = 0.
fn gravity(slope: [f64; 2]) -> Vector {
    if slope == [0.0, 0.0] {
        return Vector::new(0.0, 0.0, -9.81);
    }
    let n = (slope[0] * slope[0] + slope[1] * slope[1] + 1.0).sqrt();
    Vector::new((-9.81 * slope[0] / n) as f32, (-9.81 * slope[1] / n) as f32, (-9.81 / n) as f32)
}

/// Solver substeps per step: with 200 Hz steps, a 1/800 s substep, where the results stop changing (module notes).
pub const DEFAULT_SUBSTEPS: usize = 4;

/// Fastest a link may move before the state counts as blown up (m/s).
const MAX_SPEED: f32 = 100.0;

/// Plays `trajectory` on the robot of `urdf` from `initial`.
pub fn simulate(urdf: &str, trajectory: &ServoTrajectory, initial: InitialPose, s: &Settings) -> Result<Run, SimError> {
    let (robot, description) = UrdfRobot::from_str(urdf, loader_options(Pose::IDENTITY, s), std::path::Path::new(""))
        .map_err(|e| SimError::Urdf(e.to_string()))?;
    let joint_names: Vec<String> =
        robot.joints.iter().map(|j| description.joints[j.urdf_joint_index].name.clone()).collect();
    let link_names: Vec<String> =
        robot.links.iter().map(|l| description.links[l.urdf_link_index].name.clone()).collect();
    // Which trajectory column drives each rapier joint (the mimic follows its master).
    let mut drive: Vec<Option<usize>> = vec![None; joint_names.len()];
    for (t, row) in trajectory.time_secs.iter().zip(&trajectory.positions) {
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(SimError::NonFiniteTrajectory { joint: trajectory.joint_names[j].clone(), time: *t });
        }
    }
    for name in &trajectory.joint_names {
        if !joint_names.iter().enumerate().any(|(i, n)| {
            n == name && description.joints[robot.joints[i].urdf_joint_index].joint_type != urdf_rs::JointType::Fixed
        }) {
            return Err(SimError::UnknownJoint(name.clone()));
        }
    }
    for (i, j) in robot.joints.iter().enumerate() {
        let uj = &description.joints[j.urdf_joint_index];
        let source = uj.mimic.as_ref().map_or(uj.name.as_str(), |m| m.joint.as_str());
        drive[i] = trajectory.joint_names.iter().position(|n| n == source);
    }
    let limits: Vec<(f32, f32)> = robot
        .joints
        .iter()
        .map(|j| {
            let l = &description.joints[j.urdf_joint_index].limit;
            (l.effort as f32, l.velocity as f32)
        })
        .collect();
    let torso = link_index(&link_names, "torso", "the torso's orientation")?;
    let head = link_index(&link_names, "Head", "the head height")?;

    // Place the robot: rotate into the initial pose, then lift it so its lowest point rests on the ground.
    let turn = match initial {
        InitialPose::Back => Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2),
        InitialPose::Front => Rotation::from_rotation_y(std::f32::consts::FRAC_PI_2),
        InitialPose::Standing => Rotation::IDENTITY,
    };
    let lowest = {
        let (probe, _) =
            UrdfRobot::from_str(urdf, loader_options(Pose::from_rotation(turn), s), std::path::Path::new(""))
                .map_err(|e| SimError::Urdf(e.to_string()))?;
        let mut world = PhysicsWorld::new();
        let h = probe.insert_using_multibody_joints(
            &mut world.bodies,
            &mut world.colliders,
            &mut world.multibody_joints,
            UrdfMultibodyOptions::empty(),
        );
        h.links
            .iter()
            .flat_map(|l| &l.colliders)
            .map(|c| world.colliders[c.handle].compute_aabb().mins.z)
            .fold(f32::INFINITY, f32::min)
    };
    let shift = Pose::from_parts(Vector::new(0.0, 0.0, 0.002 - lowest), turn);
    let (mut robot, _) = UrdfRobot::from_str(urdf, loader_options(shift, s), std::path::Path::new(""))
        .map_err(|e| SimError::Urdf(e.to_string()))?;
    for (link, scale) in robot.links.iter_mut().zip(&s.mass_scales) {
        if let Some(extra) = link.body.mass_properties().additional_local_mprops.as_deref()
            && let rapier3d::dynamics::RigidBodyAdditionalMassProps::MassProps(mp) = extra
        {
            let mut mp = *mp;
            mp.set_mass(mp.mass() * *scale as f32, true);
            link.body.set_additional_mass_properties(mp, false);
        }
    }
    let mut world = PhysicsWorld::new();
    world.gravity = gravity(s.slope);
    world.integration_parameters.dt = (1.0 / s.step_hz) as f32;
    world.integration_parameters.num_solver_iterations = s.substeps.max(1);
    let ground = world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.1)));
    world.insert_collider(ColliderBuilder::cuboid(20.0, 20.0, 0.1).friction(s.friction as f32), Some(ground));
    let (links, joints): (Vec<UrdfLinkHandle>, Vec<Joint>) = match s.joints {
        Joints::Multibody => {
            let h = robot.insert_using_multibody_joints(
                &mut world.bodies,
                &mut world.colliders,
                &mut world.multibody_joints,
                if s.self_contacts {
                    UrdfMultibodyOptions::empty()
                } else {
                    UrdfMultibodyOptions::DISABLE_SELF_CONTACTS
                },
            );
            (h.links, h.joints.iter().map(|j| Joint::Multibody(j.joint)).collect())
        }
        Joints::Impulse => {
            let h =
                robot.insert_using_impulse_joints(&mut world.bodies, &mut world.colliders, &mut world.impulse_joints);
            let joints = h.joints.iter().map(|j| Joint::Impulse(j.joint, j.link1, j.link2)).collect();
            (h.links, joints)
        }
    };
    for h in &links {
        // A servo-driven robot is never asleep: rapier puts bodies at rest to sleep, and a new motor target does not
        // wake a multibody, so a robot that lay still while settling would ignore its whole trajectory.
        *world.bodies[h.body].activation_mut() = RigidBodyActivation::cannot_sleep();
        for c in &h.colliders {
            if let Some(co) = world.colliders.get_mut(c.handle) {
                co.set_friction(s.friction as f32);
                co.set_active_hooks(ActiveHooks::FILTER_CONTACT_PAIRS);
            }
        }
    }
    let hooks = Overlapping::at_rest(&world, &links, &joints, s.self_contacts);

    let dt = 1.0 / s.step_hz;
    let start = -s.settle_secs;
    let end = trajectory.time_secs.last().copied().unwrap_or(0.0) + s.hold_secs;
    let steps = ((end - start) * s.step_hz).round() as usize;
    let record_every = ((s.step_hz / s.record_hz).round() as usize).max(1);
    let mut targets: Vec<f32> =
        (0..joints.len()).map(|i| drive[i].map_or(0.0, |c| sample(trajectory, c, 0.0) as f32)).collect();
    let shapes = links
        .iter()
        .map(|h| h.colliders.iter().filter_map(|c| world.colliders.get(c.handle).map(surface_points)).collect())
        .collect();
    let mut run = Run {
        time_secs: Vec::new(),
        link_names: link_names.clone(),
        shapes,
        poses: Vec::new(),
        head_height: Vec::new(),
        front_z: Vec::new(),
        up_z: Vec::new(),
        ground_contacts: Vec::new(),
        tracking_rms: 0.0,
        tracking_max: 0.0,
        tracking_worst: None,
        joint_gap_max: 0.0,
    };
    let (mut sq, mut count) = (0.0f64, 0usize);
    let mut applied: Vec<Option<f32>> = vec![None; joints.len()];
    for k in 0..=steps {
        let t = start + k as f64 * dt;
        // Command: each target moves towards the trajectory at no more than the joint's speed limit.
        for (i, joint) in joints.iter().enumerate() {
            let want = drive[i].map_or(targets[i], |c| sample(trajectory, c, t.max(0.0)) as f32);
            let (effort, speed) = limits[i];
            let step = speed * dt as f32;
            targets[i] += (want - targets[i]).clamp(-step, step);
            // An impulse joint's mutable access marks it modified (the solver rebuilds its joint graph): only
            // when its target moves.
            if matches!(joint, Joint::Impulse(..)) && applied[i] == Some(targets[i]) {
                continue;
            }
            applied[i] = Some(targets[i]);
            if let Some(data) = joint.data_mut(&mut world) {
                if s.force_based {
                    data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                }
                data.set_motor_position(JointAxis::AngX, targets[i], s.stiffness as f32, s.damping as f32);
                data.set_motor_max_force(JointAxis::AngX, effort * s.effort_scale as f32);
            }
        }
        if k % record_every == 0 {
            record(&mut run, &world, &links, t, torso, head, ground);
            if t >= 0.0 && t <= end - s.hold_secs {
                for (i, joint) in joints.iter().enumerate() {
                    let Some(c) = drive[i] else { continue };
                    let Some((q, gap)) = joint.angle_and_gap(&world) else { continue };
                    run.joint_gap_max = run.joint_gap_max.max(gap);
                    let e = (q - sample(trajectory, c, t)).abs();
                    sq += e * e;
                    count += 1;
                    if e > run.tracking_max {
                        run.tracking_max = e;
                        run.tracking_worst = Some((joint_names[i].clone(), t));
                    }
                }
            }
        }
        if k < steps {
            world.step_with_events(&hooks, &());
            if !world.quarantine().is_empty() {
                return Err(SimError::Unstable { time: t, what: "a body's state became non-finite".into() });
            }
            for h in &links {
                let b = &world.bodies[h.body];
                if !(b.linvel().length() < MAX_SPEED) {
                    return Err(SimError::Unstable {
                        time: t,
                        what: format!(
                            "link `{}` moves at {} m/s",
                            link_names[links.iter().position(|x| x.body == h.body).unwrap_or(0)],
                            b.linvel().length()
                        ),
                    });
                }
            }
        }
    }
    run.tracking_rms = if count > 0 { (sq / count as f64).sqrt() } else { 0.0 };
    Ok(run)
}

/// Pairs of the robot's colliders on different links that already touch in the robot's zero pose (a shoulder's
/// shape inside the torso's box, the two soles side by side): their contacts would fight the motors in every
/// pose, so they are left out; every other pair of non-adjacent links collides.
struct Overlapping(std::collections::BTreeSet<[(u32, u32); 2]>);

impl Overlapping {
    fn at_rest(world: &PhysicsWorld, links: &[UrdfLinkHandle], joints: &[Joint], self_contacts: bool) -> Self {
        let colliders: Vec<(usize, ColliderHandle)> =
            links.iter().enumerate().flat_map(|(l, h)| h.colliders.iter().map(move |c| (l, c.handle))).collect();
        // Impulse joints leave their links free bodies: the pairs a multibody skips (adjacent links, and every
        // pair without self-contacts) are filtered here instead.
        let link_of = |body: RigidBodyHandle| links.iter().position(|h| h.body == body);
        let adjacent: std::collections::BTreeSet<(usize, usize)> = joints
            .iter()
            .filter_map(|j| match j {
                Joint::Impulse(_, a, b) => Some((link_of(*a)?, link_of(*b)?)),
                Joint::Multibody(_) => None,
            })
            .flat_map(|(a, b)| [(a, b), (b, a)])
            .collect();
        let impulse = joints.iter().any(|j| matches!(j, Joint::Impulse(..)));
        let mut pairs = std::collections::BTreeSet::new();
        for (i, &(la, a)) in colliders.iter().enumerate() {
            for &(lb, b) in &colliders[i + 1..] {
                let (ca, cb) = (&world.colliders[a], &world.colliders[b]);
                let skip = impulse && (!self_contacts || adjacent.contains(&(la, lb)));
                if la != lb
                    && (skip
                        || rapier3d::parry::query::distance(ca.position(), ca.shape(), cb.position(), cb.shape())
                            .is_ok_and(|d| d.distance < 1e-3))
                {
                    pairs.insert(Self::key(a, b));
                }
            }
        }
        Self(pairs)
    }

    fn key(a: ColliderHandle, b: ColliderHandle) -> [(u32, u32); 2] {
        let (a, b) = (a.into_raw_parts(), b.into_raw_parts());
        if a <= b { [a, b] } else { [b, a] }
    }
}

impl PhysicsHooks for Overlapping {
    fn filter_contact_pair(&self, context: &PairFilterContext) -> Option<SolverFlags> {
        if self.0.contains(&Self::key(context.collider1, context.collider2)) {
            None
        } else {
            Some(SolverFlags::default())
        }
    }
}

/// A joint of the robot in the world, as it was inserted.
enum Joint {
    /// A multibody link's joint (`None` for a fixed joint the loader merged).
    Multibody(Option<MultibodyJointHandle>),
    /// An impulse joint and the bodies it joins.
    Impulse(ImpulseJointHandle, RigidBodyHandle, RigidBodyHandle),
}

impl Joint {
    fn data_mut<'w>(&self, world: &'w mut PhysicsWorld) -> Option<&'w mut GenericJoint> {
        match *self {
            Joint::Multibody(h) => {
                let (mb, link) = world.multibody_joints.get_mut(h?)?;
                Some(&mut mb.link_mut(link)?.joint.data)
            }
            Joint::Impulse(h, ..) => world.impulse_joints.get_mut(h, true).map(|j| &mut j.data),
        }
    }

    /// The joint's angle (rad) and the distance between its anchor as seen from either body (m).
    fn angle_and_gap(&self, world: &PhysicsWorld) -> Option<(f64, f64)> {
        match *self {
            Joint::Multibody(h) => {
                let (mb, link) = world.multibody_joints.get(h?)?;
                Some((f64::from(mb.link(link)?.joint.coords()[3]), 0.0))
            }
            Joint::Impulse(h, a, b) => {
                let j = world.impulse_joints.get(h)?;
                let f1 = *world.bodies[a].position() * j.data.local_frame1;
                let f2 = *world.bodies[b].position() * j.data.local_frame2;
                let rel = f1.inverse() * f2;
                // q and −q are one rotation: take w ≥ 0 so the angle falls in (−π, π].
                let (x, w) = if rel.rotation.w < 0.0 {
                    (-rel.rotation.x, -rel.rotation.w)
                } else {
                    (rel.rotation.x, rel.rotation.w)
                };
                let angle = 2.0 * f64::from(x).atan2(f64::from(w));
                let gap = f64::from((f1.translation - f2.translation).length());
                Some((angle, gap))
            }
        }
    }
}

/// Points on a collider's surface, in its parent body's frame.
fn surface_points(c: &Collider) -> Vec<[f64; 3]> {
    let around = |center: Vector, r: f32| -> Vec<Vector> {
        let d = r / 3f32.sqrt();
        let mut v: Vec<Vector> = [Vector::X, -Vector::X, Vector::Y, -Vector::Y, Vector::Z, -Vector::Z]
            .iter()
            .map(|a| center + *a * r)
            .collect();
        for sx in [-d, d] {
            for sy in [-d, d] {
                for sz in [-d, d] {
                    v.push(center + Vector::new(sx, sy, sz));
                }
            }
        }
        v
    };
    let shape = c.shape();
    let local: Vec<Vector> = if let Some(b) = shape.as_cuboid() {
        let h = b.half_extents;
        let mut v = Vec::new();
        for sx in [-h.x, h.x] {
            for sy in [-h.y, h.y] {
                for sz in [-h.z, h.z] {
                    v.push(Vector::new(sx, sy, sz));
                }
            }
        }
        v
    } else if let Some(b) = shape.as_ball() {
        around(Vector::ZERO, b.radius)
    } else if let Some(cap) = shape.as_capsule() {
        let mut v = around(cap.segment.a, cap.radius);
        v.extend(around(cap.segment.b, cap.radius));
        v
    } else if let Some(cy) = shape.as_cylinder() {
        (0..12)
            .flat_map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 12.0;
                let (x, z) = (cy.radius * a.cos(), cy.radius * a.sin());
                [Vector::new(x, cy.half_height, z), Vector::new(x, -cy.half_height, z)]
            })
            .collect()
    } else {
        let aabb = shape.compute_local_aabb();
        vec![aabb.mins, aabb.maxs]
    };
    let pose = c.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
    local
        .into_iter()
        .map(|p| {
            let w = pose * p;
            [f64::from(w.x), f64::from(w.y), f64::from(w.z)]
        })
        .collect()
}

fn loader_options(shift: Pose, s: &Settings) -> UrdfLoaderOptions {
    let _ = s;
    UrdfLoaderOptions { shift, enable_joint_collisions: false, ..UrdfLoaderOptions::default() }
}

fn link_index(names: &[String], name: &str, what: &'static str) -> Result<usize, SimError> {
    names.iter().position(|n| n == name).ok_or_else(|| SimError::MissingLink(name.to_owned(), what))
}

/// The trajectory's column `c` at time `t` (linear between samples, held outside).
fn sample(traj: &ServoTrajectory, c: usize, t: f64) -> f64 {
    let ts = &traj.time_secs;
    if ts.is_empty() {
        return 0.0;
    }
    if t <= ts[0] {
        return traj.positions[0][c];
    }
    let n = ts.len();
    if t >= ts[n - 1] {
        return traj.positions[n - 1][c];
    }
    let i = ts.partition_point(|&x| x <= t) - 1;
    let a = (t - ts[i]) / (ts[i + 1] - ts[i]);
    traj.positions[i][c] * (1.0 - a) + traj.positions[i + 1][c] * a
}

fn record(
    run: &mut Run,
    world: &PhysicsWorld,
    links: &[UrdfLinkHandle],
    t: f64,
    torso: usize,
    head: usize,
    ground: RigidBodyHandle,
) {
    let poses: Vec<[f64; 7]> = links
        .iter()
        .map(|h| {
            let p = world.bodies[h.body].position();
            let (v, q) = (p.translation, p.rotation);
            [
                f64::from(v.x),
                f64::from(v.y),
                f64::from(v.z),
                f64::from(q.w),
                f64::from(q.x),
                f64::from(q.y),
                f64::from(q.z),
            ]
        })
        .collect();
    let rot = world.bodies[links[torso].body].position().rotation;
    run.front_z.push(f64::from((rot * Vector::X).z));
    run.up_z.push(f64::from((rot * Vector::Z).z));
    run.head_height.push(poses[head][2]);
    let touching = links
        .iter()
        .filter(|h| {
            h.colliders.iter().any(|c| {
                world.narrow_phase.contact_pairs_with(c.handle).any(|pair| {
                    pair.has_any_active_contact()
                        && [pair.collider1, pair.collider2].iter().any(|o| {
                            world.colliders.get(*o).and_then(rapier3d::geometry::Collider::parent) == Some(ground)
                        })
                })
            })
        })
        .count();
    run.ground_contacts.push(touching);
    run.time_secs.push(t);
    run.poses.push(poses);
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAO: &str = include_str!("../../../experiments/robots/nao.urdf");

    fn hold(names: &[&str], value: f64, secs: f64) -> ServoTrajectory {
        ServoTrajectory {
            time_secs: vec![0.0, secs],
            joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
            positions: vec![vec![value; names.len()]; 2],
        }
    }

    #[test]
    fn a_free_falling_box_follows_the_closed_form() {
        // Gravity −Z, a fixed 200 Hz step: z(t) = z_0 − g t²/2 to first order in dt, for a second of fall.
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = 1.0 / 200.0;
        let b = world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 10.0)));
        world.insert_collider(ColliderBuilder::cuboid(0.1, 0.1, 0.1), Some(b));
        let dt = 1.0 / 200.0;
        for n in 1..=200u32 {
            world.step();
            let z = f64::from(world.bodies[b].translation().z);
            let n = f64::from(n);
            let t = n * dt;
            // A first-order integrator is within g·dt·t of the closed form (plus f32 rounding at 10 m).
            assert!((z - (10.0 - 9.81 * t * t / 2.0)).abs() <= 9.81 * dt * t + 1e-5, "step {n}: {z}");
        }
    }

    #[test]
    fn on_a_slope_a_box_holds_with_friction_and_slides_without() {
        // 10° rise along x: a box resting on the ground slides down at g (sin α − μ cos α) when μ < tan α (here
        // μ = 0) and stays when μ > tan α (μ = 0.8).
        let alpha = 10f64.to_radians();
        let g = gravity([alpha.tan(), 0.0]);
        assert!((f64::from(g.length()) - 9.81).abs() < 1e-5);
        for (mu, slides) in [(0.0, true), (0.8, false)] {
            let mut world = PhysicsWorld::new();
            world.gravity = g;
            world.integration_parameters.dt = 1.0 / 200.0;
            let ground = world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.1)));
            world.insert_collider(ColliderBuilder::cuboid(20.0, 20.0, 0.1).friction(mu), Some(ground));
            let b = world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 0.05)));
            world.insert_collider(ColliderBuilder::cuboid(0.05, 0.05, 0.05).friction(mu), Some(b));
            for _ in 0..200 {
                world.step();
            }
            let x = f64::from(world.bodies[b].translation().x);
            let want = if slides { -9.81 * alpha.sin() / 2.0 } else { 0.0 };
            // One second: x = −g sin α t²/2 when sliding; a first-order integrator is within g·dt of it.
            assert!((x - want).abs() < 9.81 * alpha.sin() / 200.0 + 2e-3, "mu {mu}: x {x}, want {want}");
        }
    }

    #[test]
    fn the_robot_holding_its_zero_pose_stands_for_five_seconds_and_repeats_bit_for_bit() {
        let t = hold(&["HeadYaw"], 0.0, 4.0);
        let a = simulate(NAO, &t, InitialPose::Standing, &Settings::default()).unwrap();
        let n = a.time_secs.len();
        assert!(a.time_secs[n - 1] - a.time_secs[0] >= 5.0);
        assert!(a.up_z.iter().all(|z| *z > 0.98), "tilted: {}", a.up_z.iter().copied().fold(1.0, f64::min));
        assert!(a.head_height[n - 1] > 0.95 * a.head_height[0], "{} -> {}", a.head_height[0], a.head_height[n - 1]);
        assert!(a.ground_contacts[n - 1] >= 2, "both feet on the ground");
        // Deterministic: the same bits again, and from another thread at the same time.
        let again = std::thread::scope(|s| {
            let h = s.spawn(|| simulate(NAO, &t, InitialPose::Standing, &Settings::default()).unwrap());
            let here = simulate(NAO, &t, InitialPose::Standing, &Settings::default()).unwrap();
            (here, h.join().unwrap())
        });
        assert_eq!(a, again.0);
        assert_eq!(a, again.1);
    }

    #[test]
    fn the_default_step_walks_close_to_a_step_twice_as_fine() {
        // The hand-set walk of `walk-baseline`: its forward travel and the motors' tracking error stay close when
        // the step is halved (`cargo bench --bench sim`: the default's travel is 14 % above a 1/3200 s reference and
        // 19 % above the 1/1600 s step; substeps of 1/400 s and coarser move it by 30 % to 110 %).
        use crate::algo::gait::{Legs, Walk, trajectory};
        let robot = crate::algo::robot::parse_urdf(NAO).unwrap();
        let legs = Legs::of(&robot).unwrap();
        let limits = |n: &str| robot.joint(n).map(|k| (robot.joints[k].lower(), robot.joints[k].upper()));
        let walk = trajectory(&Walk::default(), &legs, &limits).unwrap();
        let run = |step_hz| {
            simulate(NAO, &walk, InitialPose::Standing, &Settings { step_hz, ..Settings::default() }).unwrap()
        };
        let travel = |r: &Run| {
            let start = r.time_secs.iter().position(|t| *t >= 0.0).unwrap();
            r.poses.last().unwrap()[0][0] - r.poses[start][0][0]
        };
        let (default, finer) = (run(200.0), run(400.0));
        assert_eq!(default.link_names[0], "torso");
        // Both walk about 0.3 m in the 10 s; standing still would travel 0.
        let (d, f) = (travel(&default), travel(&finer));
        assert!((d - f).abs() < 0.25 * f, "{d} against {f}");
        assert!(d > 0.2 && f > 0.2, "{d} and {f}");
        let ratio = default.tracking_rms / finer.tracking_rms;
        assert!((0.85..1.15).contains(&ratio), "tracking RMS {} against {}", default.tracking_rms, finer.tracking_rms);
    }

    #[test]
    fn impulse_joints_open_under_load_where_a_multibody_holds() {
        // Knees and hips bent: the joints carry the body's weight.
        let names = ["LHipPitch", "RHipPitch", "LKneePitch", "RKneePitch", "LAnklePitch", "RAnklePitch"];
        let bent = |q: [f64; 6]| ServoTrajectory {
            time_secs: vec![0.0, 1.0, 2.0],
            joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
            positions: vec![vec![0.0; 6], q.to_vec(), q.to_vec()],
        };
        let t = bent([-0.4, -0.4, 0.8, 0.8, -0.4, -0.4]);
        let multibody = simulate(NAO, &t, InitialPose::Standing, &Settings::default()).unwrap();
        let impulse =
            simulate(NAO, &t, InitialPose::Standing, &Settings { joints: Joints::Impulse, ..Settings::default() })
                .unwrap();
        let lowest = |r: &Run| r.up_z.iter().copied().fold(1.0, f64::min);
        assert!(lowest(&multibody) > 0.95, "tilted: {}", lowest(&multibody));
        assert!(impulse.tracking_rms.is_finite() && lowest(&impulse).is_finite());
        assert_eq!(multibody.joint_gap_max, 0.0, "reduced coordinates: 0 by construction");
        assert!(impulse.joint_gap_max > 0.0 && impulse.joint_gap_max < 0.01, "gap {}", impulse.joint_gap_max);
        // Both repeat bit for bit.
        let again =
            simulate(NAO, &t, InitialPose::Standing, &Settings { joints: Joints::Impulse, ..Settings::default() })
                .unwrap();
        assert_eq!(impulse, again);
    }

    #[test]
    fn a_joint_commanded_past_its_limit_stays_within_it() {
        // HeadYaw's limit is ±2.0857 rad; command 3 rad and measure the head's yaw against the torso.
        let t = hold(&["HeadYaw"], 3.0, 2.0);
        let r = simulate(NAO, &t, InitialPose::Standing, &Settings::default()).unwrap();
        let torso = r.link_names.iter().position(|n| n == "torso").unwrap();
        let head = r.link_names.iter().position(|n| n == "Head").unwrap();
        let q =
            |p: &[f64; 7]| nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(p[3], p[4], p[5], p[6]));
        let mut largest: f64 = 0.0;
        for poses in &r.poses {
            largest = largest.max(q(&poses[torso]).angle_to(&q(&poses[head])));
        }
        assert!(largest > 2.0 && largest < 2.0857 + 0.01, "head yaw reached {largest}");
    }

    #[test]
    fn a_robot_that_lay_still_while_settling_still_plays_its_trajectory() {
        // Lying on the back, the arms along the body, still for the settle time: then both arms swing up over the
        // chest (free space, no load but the arm's weight) and the head turns. Every joint follows; a robot put to
        // sleep at rest would not move at all (tracking error = the whole swing, 1.4 rad).
        let names = ["LShoulderPitch", "RShoulderPitch", "HeadYaw"];
        let t = ServoTrajectory {
            time_secs: vec![0.0, 1.0, 2.0],
            joint_names: names.iter().map(|n| (*n).to_owned()).collect(),
            positions: vec![vec![1.4, 1.4, 0.0], vec![0.0, 0.0, 0.5], vec![0.0, 0.0, 0.5]],
        };
        let r = simulate(NAO, &t, InitialPose::Back, &Settings { settle_secs: 2.0, ..Settings::default() }).unwrap();
        assert!(r.tracking_max < 0.35, "worst {} rad at {:?}", r.tracking_max, r.tracking_worst);
        assert!(r.tracking_rms < 0.1, "rms {}", r.tracking_rms);
        let torso = r.link_names.iter().position(|n| n == "torso").unwrap();
        let hand = r.link_names.iter().position(|n| n == "l_wrist").unwrap();
        let (a, b) = (&r.poses[r.poses.len() - 1][hand], &r.poses[r.poses.len() - 1][torso]);
        // The arm points up from the chest at the end: the hand well above the torso's centre.
        assert!(a[2] - b[2] > 0.1, "hand {} m above the torso", a[2] - b[2]);
    }

    #[test]
    fn unknown_joints_and_non_finite_states_are_errors() {
        let e = simulate(NAO, &hold(&["Tail"], 0.0, 1.0), InitialPose::Back, &Settings::default()).unwrap_err();
        assert_eq!(e, SimError::UnknownJoint("Tail".into()));
        let e =
            simulate(NAO, &hold(&["HeadYaw", "LKneePitch"], f64::NAN, 1.0), InitialPose::Back, &Settings::default())
                .unwrap_err();
        assert_eq!(e, SimError::NonFiniteTrajectory { joint: "HeadYaw".into(), time: 0.0 });
        // Even motors far too stiff for the step stay finite (rapier's acceleration-based motors are implicit).
        let wild = Settings { stiffness: 1e12, damping: 0.0, step_hz: 50.0, ..Settings::default() };
        let r =
            simulate(NAO, &hold(&["LShoulderPitch", "LKneePitch"], 2.0, 1.0), InitialPose::Standing, &wild).unwrap();
        assert!(r.poses.iter().flatten().flatten().all(|v: &f64| v.is_finite()) && r.tracking_rms.is_finite());
    }
}
