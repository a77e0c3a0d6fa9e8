//! A robot's kinematic model read from URDF (urdf-rs): links, joints with limits, the chain between any two links,
//! forward kinematics and the geometric Jacobian. Pure: the URDF arrives as text, nothing is read from disk.
//!
//! Conventions (URDF): a joint's frame is its parent link's frame moved by the joint origin (xyz, then rpy as
//! `UnitQuaternion::from_euler_angles(r, p, y)`); the child link's frame is the joint frame rotated by q about the
//! joint axis (revolute, continuous) or moved by q along it (prismatic).
//!
//! A chain from `base` to `tip` goes up from `base` to the last common ancestor and down to `tip`; a joint passed
//! upwards contributes (origin · motion(q))⁻¹ = motion(−q) · origin⁻¹, so any two links can be related. The chain's
//! variables are its moving joints in path order. The geometric Jacobian J = [J_v; J_ω] (6 × n, base frame) has the
//! column [z × (p_tip − p_j); z] for a revolute joint with world axis z through p_j (with the sign of the pass)
//! and [z; 0] for a prismatic one.

use nalgebra::{Isometry3, Matrix6xX, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A robot's links and joints, checked: one root, a tree, finite numbers, limits on every limited joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotModel {
    pub name: String,
    pub links: Vec<LinkModel>,
    pub joints: Vec<JointModel>,
    /// Index of the root link (the one no joint has as child).
    pub root: usize,
    /// Joint indices ordered so that a joint's parent link is placed before it (root first).
    pub order: Vec<usize>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkModel {
    pub name: String,
    /// The joint whose child this link is (none for the root).
    pub parent_joint: Option<usize>,
    /// Mass in kg (0 when the URDF gives none).
    pub mass: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointModel {
    pub name: String,
    pub kind: JointKind,
    /// Parent and child link indices.
    pub parent: usize,
    pub child: usize,
    /// Joint origin in the parent link's frame: translation (m) and rotation as a unit quaternion `[w, x, y, z]`.
    pub origin_xyz: [f64; 3],
    pub origin_quaternion: [f64; 4],
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    /// Position limits (rad or m); none for continuous joints, 0 for fixed ones.
    pub lower: Option<f64>,
    pub upper: Option<f64>,
    /// Largest speed, rad/s or m/s (none when the URDF gives none, and for fixed joints).
    pub velocity: Option<f64>,
    /// Largest effort, N·m or N.
    pub effort: f64,
    /// `q = multiplier · q_master + offset`, when the joint mimics another.
    pub mimic: Option<Mimic>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mimic {
    pub joint: usize,
    pub multiplier: f64,
    pub offset: f64,
}

/// What is wrong with a URDF, and where.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct RobotError {
    /// The element, e.g. ``joint `RElbowRoll` `` (empty for a file that does not parse).
    pub element: String,
    /// 1-based line of the element in the URDF text, when found.
    pub line: Option<usize>,
    pub message: String,
    pub hint: Option<String>,
}

impl RobotError {
    fn new(element: String, line: Option<usize>, message: String, hint: Option<&str>) -> Self {
        Self { element, line, message, hint: hint.map(str::to_string) }
    }
}

impl JointModel {
    pub fn is_moving(&self) -> bool {
        self.kind != JointKind::Fixed
    }

    /// The lower position limit, −∞ when there is none.
    pub fn lower(&self) -> f64 {
        self.lower.unwrap_or(f64::NEG_INFINITY)
    }

    /// The upper position limit, +∞ when there is none.
    pub fn upper(&self) -> f64 {
        self.upper.unwrap_or(f64::INFINITY)
    }

    /// The speed limit, +∞ when there is none.
    pub fn max_speed(&self) -> f64 {
        self.velocity.unwrap_or(f64::INFINITY)
    }

    /// The joint origin as an isometry.
    pub fn origin(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.origin_quaternion;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.origin_xyz)),
            UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }

    /// The motion of the joint at position q (rotation about or translation along the axis).
    fn motion(&self, q: f64) -> Isometry3<f64> {
        motion(self.kind, &Vector3::from(self.axis), q)
    }
}

fn motion(kind: JointKind, axis: &Vector3<f64>, q: f64) -> Isometry3<f64> {
    match kind {
        JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Unit::new_unchecked(*axis), q),
        ),
        JointKind::Prismatic => Isometry3::from_parts(Translation3::from(axis * q), UnitQuaternion::identity()),
        JointKind::Fixed => Isometry3::identity(),
    }
}

/// Reads and checks a URDF.
pub fn parse_urdf(text: &str) -> Result<RobotModel, RobotError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| {
        RobotError::new(
            String::new(),
            None,
            format!("not a readable URDF: {e}"),
            Some("a URDF is XML: `<robot name=\"…\">` with `<link>` and `<joint>` elements"),
        )
    })?;
    let link_line = |name: &str| line_of(text, "link", name);
    let joint_line = |name: &str| line_of(text, "joint", name);
    let joint_err = |name: &str, message: String, hint: Option<&str>| {
        RobotError::new(format!("joint `{name}`"), joint_line(name), message, hint)
    };

    let mut links = Vec::with_capacity(robot.links.len());
    let mut link_index = std::collections::BTreeMap::new();
    for l in &robot.links {
        if link_index.insert(l.name.clone(), links.len()).is_some() {
            return Err(RobotError::new(
                format!("link `{}`", l.name),
                link_line(&l.name),
                format!("link `{}` is defined twice", l.name),
                Some("link names must be unique"),
            ));
        }
        let i = &l.inertial;
        let numbers =
            [i.mass.value, i.inertia.ixx, i.inertia.ixy, i.inertia.ixz, i.inertia.iyy, i.inertia.iyz, i.inertia.izz];
        if !numbers.iter().chain(&i.origin.xyz.0).chain(&i.origin.rpy.0).all(|x| x.is_finite()) || i.mass.value < 0.0 {
            return Err(RobotError::new(
                format!("link `{}`", l.name),
                link_line(&l.name),
                format!("link `{}` has a non-finite or negative mass, centre of mass or inertia", l.name),
                None,
            ));
        }
        links.push(LinkModel { name: l.name.clone(), parent_joint: None, mass: i.mass.value });
    }
    let mut joint_index = std::collections::BTreeMap::new();
    for (k, j) in robot.joints.iter().enumerate() {
        if joint_index.insert(j.name.clone(), k).is_some() {
            return Err(joint_err(
                &j.name,
                format!("joint `{}` is defined twice", j.name),
                Some("joint names must be unique"),
            ));
        }
    }
    let mut joints = Vec::with_capacity(robot.joints.len());
    for (k, j) in robot.joints.iter().enumerate() {
        let find = |role: &str, link: &str| {
            link_index.get(link).copied().ok_or_else(|| {
                let near = nearest(link, link_index.keys());
                joint_err(
                    &j.name,
                    format!("joint `{}`: {role} link `{link}` is not defined", j.name),
                    near.map(|n| format!("did you mean `{n}`?")).as_deref(),
                )
            })
        };
        let parent = find("parent", &j.parent.link)?;
        let child = find("child", &j.child.link)?;
        if let Some(other) = links[child].parent_joint {
            return Err(joint_err(
                &j.name,
                format!("link `{}` is the child of both `{}` and `{}`", j.child.link, robot.joints[other].name, j.name),
                Some("a URDF is a tree: every link has at most one parent joint"),
            ));
        }
        links[child].parent_joint = Some(k);
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            ref other => {
                return Err(joint_err(
                    &j.name,
                    format!("joint `{}` has type `{other:?}`, which lfd's kinematics does not model", j.name),
                    Some("use revolute, continuous, prismatic or fixed joints"),
                ));
            }
        };
        let numbers = j.origin.xyz.0.iter().chain(&j.origin.rpy.0).chain(&j.axis.xyz.0);
        if !numbers.clone().all(|x| x.is_finite()) {
            return Err(joint_err(&j.name, format!("joint `{}` has a non-finite origin or axis", j.name), None));
        }
        let axis = Vector3::from(j.axis.xyz.0);
        let axis = if kind == JointKind::Fixed {
            Vector3::x()
        } else if axis.norm() > 1e-9 {
            axis.normalize()
        } else {
            return Err(joint_err(
                &j.name,
                format!("joint `{}` has a zero axis", j.name),
                Some("write e.g. `<axis xyz=\"0 0 1\"/>`"),
            ));
        };
        let (lower, upper, velocity) = match kind {
            JointKind::Revolute | JointKind::Prismatic => {
                let written = element_text(text, "joint", &j.name);
                let has = |attr: &str| written.is_some_and(|w| w.contains("<limit") && w.contains(&format!("{attr}=")));
                if !(has("lower") && has("upper")) {
                    return Err(joint_err(
                        &j.name,
                        format!("joint `{}` ({}) has no `lower`/`upper` limit", j.name, kind_name(kind)),
                        Some(
                            "write `<limit lower=\"…\" upper=\"…\" velocity=\"…\" effort=\"…\"/>`, or make the joint `continuous`",
                        ),
                    ));
                }
                let l = &j.limit;
                if !(l.lower.is_finite() && l.upper.is_finite() && l.lower <= l.upper) {
                    return Err(joint_err(
                        &j.name,
                        format!(
                            "joint `{}` has limits [{}, {}]; they must be finite with lower ≤ upper",
                            j.name, l.lower, l.upper
                        ),
                        None,
                    ));
                }
                (l.lower, l.upper, l.velocity)
            }
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY, j.limit.velocity),
            JointKind::Fixed => (0.0, 0.0, f64::INFINITY),
        };
        let velocity = if velocity == 0.0 { f64::INFINITY } else { velocity };
        if !(velocity > 0.0) || !j.limit.effort.is_finite() {
            return Err(joint_err(
                &j.name,
                format!(
                    "joint `{}` has velocity limit {} and effort {}; they must be finite and > 0",
                    j.name, velocity, j.limit.effort
                ),
                None,
            ));
        }
        let q = UnitQuaternion::from_euler_angles(j.origin.rpy.0[0], j.origin.rpy.0[1], j.origin.rpy.0[2]);
        joints.push(JointModel {
            name: j.name.clone(),
            kind,
            parent,
            child,
            origin_xyz: j.origin.xyz.0,
            origin_quaternion: [q.w, q.i, q.j, q.k],
            axis: axis.into(),
            lower: lower.is_finite().then_some(lower),
            upper: upper.is_finite().then_some(upper),
            velocity: velocity.is_finite().then_some(velocity),
            effort: j.limit.effort,
            mimic: None,
        });
    }
    for (k, j) in robot.joints.iter().enumerate() {
        if let Some(m) = &j.mimic {
            let Some(&master) = joint_index.get(&m.joint) else {
                let near = nearest(&m.joint, joint_index.keys());
                return Err(joint_err(
                    &j.name,
                    format!("joint `{}` mimics `{}`, which is not defined", j.name, m.joint),
                    near.map(|n| format!("did you mean `{n}`?")).as_deref(),
                ));
            };
            let multiplier = m.multiplier.unwrap_or(1.0);
            let offset = m.offset.unwrap_or(0.0);
            if !(multiplier.is_finite() && offset.is_finite()) || robot.joints[master].mimic.is_some() {
                return Err(joint_err(
                    &j.name,
                    format!(
                        "joint `{}`: its mimic of `{}` must have finite numbers and a master that mimics nothing",
                        j.name, m.joint
                    ),
                    None,
                ));
            }
            joints[k].mimic = Some(Mimic { joint: master, multiplier, offset });
        }
    }
    let roots: Vec<usize> = (0..links.len()).filter(|&i| links[i].parent_joint.is_none()).collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => {
            let cycle = joints.first().map(|j| j.name.clone()).unwrap_or_default();
            return Err(joint_err(
                &cycle,
                "the joints form a cycle: no link is the root".to_string(),
                Some("a URDF is a tree with one root link"),
            ));
        }
        many => {
            let names: Vec<_> = many.iter().map(|&i| format!("`{}`", links[i].name)).collect();
            return Err(RobotError::new(
                format!("link `{}`", links[many[1]].name),
                link_line(&links[many[1]].name),
                format!("the URDF has {} root links ({}); the links must form one tree", many.len(), names.join(", ")),
                Some("connect every link to the rest by a joint (a `fixed` one if it does not move)"),
            ));
        }
    };
    // Breadth-first from the root: joints whose parent is placed come next. Links left unplaced sit on a cycle.
    let mut order = Vec::with_capacity(joints.len());
    let mut placed = vec![false; links.len()];
    placed[root] = true;
    let mut frontier = vec![root];
    while let Some(link) = frontier.pop() {
        for (k, j) in joints.iter().enumerate() {
            if j.parent == link && !placed[j.child] {
                placed[j.child] = true;
                order.push(k);
                frontier.push(j.child);
            }
        }
    }
    if let Some(k) = (0..joints.len()).find(|&k| !placed[joints[k].child]) {
        return Err(joint_err(
            &joints[k].name,
            format!(
                "joint `{}` is on a cycle of joints that does not reach the root `{}`",
                joints[k].name, links[root].name
            ),
            Some("a URDF is a tree: follow the parent links of this joint to find the loop"),
        ));
    }
    Ok(RobotModel { name: robot.name, links, joints, root, order })
}

fn kind_name(kind: JointKind) -> &'static str {
    match kind {
        JointKind::Revolute => "revolute",
        JointKind::Continuous => "continuous",
        JointKind::Prismatic => "prismatic",
        JointKind::Fixed => "fixed",
    }
}

impl RobotModel {
    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The nearest link name, for hints.
    pub fn nearest_link(&self, name: &str) -> Option<String> {
        nearest(name, self.links.iter().map(|l| &l.name))
    }

    /// The nearest joint name, for hints.
    pub fn nearest_joint(&self, name: &str) -> Option<String> {
        nearest(name, self.joints.iter().map(|j| &j.name))
    }

    /// Pose of every link in the root's frame, for joint positions `q` (one per joint; a mimic joint's entry is
    /// ignored and follows its master, a fixed joint's is ignored).
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        assert_eq!(q.len(), self.joints.len(), "one position per joint");
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for &k in &self.order {
            let j = &self.joints[k];
            poses[j.child] = poses[j.parent] * j.origin() * j.motion(self.position(q, k));
        }
        poses
    }

    /// The position of joint k, following its master when it mimics one.
    pub fn position(&self, q: &[f64], k: usize) -> f64 {
        match &self.joints[k].mimic {
            Some(m) => m.multiplier * q[m.joint] + m.offset,
            None => q[k],
        }
    }

    /// Joints from the root down to `link`, root first.
    fn path_from_root(&self, mut link: usize) -> Vec<usize> {
        let mut path = Vec::new();
        while let Some(k) = self.links[link].parent_joint {
            path.push(k);
            link = self.joints[k].parent;
        }
        path.reverse();
        path
    }

    /// The chain from link `base` to link `tip`; `locked` joints are held at the given positions (constants of
    /// the chain, not variables: e.g. a hand joint that only opens the fingers).
    pub fn chain(&self, base: &str, tip: &str, locked: &[(&str, f64)]) -> Result<Chain, String> {
        let find = |role: &str, name: &str| {
            self.link(name).ok_or_else(|| {
                let hint = self.nearest_link(name).map(|n| format!("; did you mean `{n}`?")).unwrap_or_default();
                format!("{role} link `{name}` is not in robot `{}`{hint}", self.name)
            })
        };
        let (b, t) = (find("base", base)?, find("tip", tip)?);
        let (up, down) = (self.path_from_root(b), self.path_from_root(t));
        let common = up.iter().zip(&down).take_while(|(a, b)| a == b).count();
        let path: Vec<usize> = up[common..].iter().rev().chain(&down[common..]).copied().collect();
        for (name, _) in locked {
            let on_path = self.joint(name).is_some_and(|k| path.contains(&k));
            if !on_path {
                let hint = self.nearest_joint(name).map(|n| format!("; did you mean `{n}`?")).unwrap_or_default();
                return Err(format!("locked joint `{name}` is not on the chain from `{base}` to `{tip}`{hint}"));
            }
        }
        let lock = |k: usize| locked.iter().find(|(n, _)| *n == self.joints[k].name).map(|(_, v)| *v);
        let mut chain = Chain::start(base, tip);
        for &k in up[common..].iter().rev() {
            let j = &self.joints[k];
            match lock(k) {
                Some(v) => chain.constant(j.motion(v).inverse()),
                None => chain.push(self, k, false)?,
            }
            chain.constant(j.origin().inverse());
        }
        for &k in &down[common..] {
            let j = &self.joints[k];
            chain.constant(j.origin());
            match lock(k) {
                Some(v) => chain.constant(j.motion(v)),
                None => chain.push(self, k, true)?,
            }
        }
        Ok(chain.finish())
    }
}

/// A serial chain between two links: T(q) = base · Π_i motion_i(s_i q_i) · after_i.
#[derive(Clone, Debug)]
pub struct Chain {
    pub base: String,
    pub tip: String,
    /// The moving joints, in path order (the chain's variables).
    pub joints: Vec<usize>,
    /// Names of those joints.
    pub joint_names: Vec<String>,
    first: Isometry3<f64>,
    steps: Vec<Step>,
    pending: Isometry3<f64>,
}

#[derive(Clone, Debug)]
struct Step {
    kind: JointKind,
    axis: Vector3<f64>,
    /// +1 when the joint is passed downwards (parent → child), −1 upwards.
    sign: f64,
    after: Isometry3<f64>,
}

impl Chain {
    fn start(base: &str, tip: &str) -> Self {
        Self {
            base: base.to_string(),
            tip: tip.to_string(),
            joints: Vec::new(),
            joint_names: Vec::new(),
            first: Isometry3::identity(),
            steps: Vec::new(),
            pending: Isometry3::identity(),
        }
    }

    fn constant(&mut self, c: Isometry3<f64>) {
        self.pending *= c;
    }

    fn push(&mut self, robot: &RobotModel, k: usize, down: bool) -> Result<(), String> {
        let j = &robot.joints[k];
        if !j.is_moving() {
            return Ok(());
        }
        if j.mimic.is_some() {
            return Err(format!(
                "the chain from `{}` to `{}` passes mimic joint `{}`; lock it or choose a chain without it",
                self.base, self.tip, j.name
            ));
        }
        let pending = std::mem::replace(&mut self.pending, Isometry3::identity());
        match self.steps.last_mut() {
            Some(last) => last.after = pending,
            None => self.first = pending,
        }
        self.steps.push(Step {
            kind: j.kind,
            axis: Vector3::from(j.axis),
            sign: if down { 1.0 } else { -1.0 },
            after: Isometry3::identity(),
        });
        self.joints.push(k);
        self.joint_names.push(j.name.clone());
        Ok(())
    }

    fn finish(mut self) -> Self {
        let pending = std::mem::replace(&mut self.pending, Isometry3::identity());
        match self.steps.last_mut() {
            Some(last) => last.after = pending,
            None => self.first = pending,
        }
        self
    }

    /// Number of variables.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Pose of the tip in the base's frame.
    pub fn pose(&self, q: &[f64]) -> Isometry3<f64> {
        assert_eq!(q.len(), self.steps.len(), "one position per chain joint");
        let mut t = self.first;
        for (s, &qi) in self.steps.iter().zip(q) {
            t = t * motion(s.kind, &s.axis, s.sign * qi) * s.after;
        }
        t
    }

    /// Pose of the tip and the geometric Jacobian of the point `tool` (in the tip's frame) in the base's frame:
    /// rows 0–2 linear velocity, 3–5 angular velocity.
    pub fn pose_and_jacobian(&self, q: &[f64], tool: &Vector3<f64>) -> (Isometry3<f64>, Matrix6xX<f64>) {
        assert_eq!(q.len(), self.steps.len(), "one position per chain joint");
        let n = self.steps.len();
        let mut frames = [(Vector3::zeros(), Vector3::zeros()); 16];
        let mut heap = Vec::new();
        let mut t = self.first;
        for (i, (s, &qi)) in self.steps.iter().zip(q).enumerate() {
            let z = t.rotation * s.axis * s.sign;
            let frame = (z, t.translation.vector);
            if i < frames.len() {
                frames[i] = frame;
            } else {
                heap.push(frame);
            }
            t = t * motion(s.kind, &s.axis, s.sign * qi) * s.after;
        }
        let p_tool = t * nalgebra::Point3::from(*tool);
        let mut j = Matrix6xX::zeros(n);
        for i in 0..n {
            let (z, p) = if i < frames.len() { frames[i] } else { heap[i - frames.len()] };
            let mut col = j.column_mut(i);
            match self.steps[i].kind {
                JointKind::Prismatic => col.fixed_rows_mut::<3>(0).copy_from(&z),
                _ => {
                    col.fixed_rows_mut::<3>(0).copy_from(&z.cross(&(p_tool.coords - p)));
                    col.fixed_rows_mut::<3>(3).copy_from(&z);
                }
            }
        }
        (t, j)
    }
}

/// The 1-based line of `<TAG name="NAME"` in a URDF text.
fn line_of(text: &str, tag: &str, name: &str) -> Option<usize> {
    let start = element_start(text, tag, name)?;
    Some(text[..start].bytes().filter(|&b| b == b'\n').count() + 1)
}

fn element_start(text: &str, tag: &str, name: &str) -> Option<usize> {
    [format!("<{tag} name=\"{name}\""), format!("<{tag} name='{name}'")].iter().find_map(|p| text.find(p.as_str()))
}

/// The text of an element from its start tag to its end (`</TAG>` or `/>`).
fn element_text<'a>(text: &'a str, tag: &str, name: &str) -> Option<&'a str> {
    let start = element_start(text, tag, name)?;
    let rest = &text[start..];
    let close = format!("</{tag}>");
    let end = rest.find(&close).map_or(rest.len(), |e| e + close.len());
    Some(&rest[..end])
}

fn nearest<'a>(name: &str, candidates: impl Iterator<Item = &'a String>) -> Option<String> {
    pipeline::diag::nearest(name, candidates.map(String::as_str)).map(str::to_string)
}

#[cfg(test)]
mod tests;
