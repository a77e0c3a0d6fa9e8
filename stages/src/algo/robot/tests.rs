//! Tests of the URDF model and kinematics against hand-computed poses, finite differences and broken files.

use super::*;
use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

const NAO: &str = include_str!("../../../../experiments/robots/nao.urdf");

fn nao() -> RobotModel {
    parse_urdf(NAO).expect("the shipped Nao URDF parses")
}

fn at(robot: &RobotModel, set: &[(&str, f64)]) -> Vec<f64> {
    let mut q = vec![0.0; robot.joints.len()];
    for (name, v) in set {
        q[robot.joint(name).expect("joint exists")] = *v;
    }
    q
}

fn position(robot: &RobotModel, q: &[f64], link: &str) -> Vector3<f64> {
    robot.link_poses(q)[robot.link(link).expect("link exists")].translation.vector
}

fn close(a: &Vector3<f64>, b: [f64; 3], tol: f64) {
    assert!((a - Vector3::from(b)).norm() < tol, "{a:?} vs {b:?}");
}

#[test]
fn the_shipped_nao_has_every_published_joint_with_limits() {
    let r = nao();
    assert_eq!(r.name, "nao");
    let moving: Vec<_> = r.joints.iter().filter(|j| j.is_moving()).collect();
    assert_eq!(moving.len(), 26);
    assert!(moving.iter().all(|j| j.kind == JointKind::Revolute && j.lower() < j.upper() && j.velocity.is_some()));
    assert_eq!(r.links.len(), 29);
    assert_eq!(r.links[r.root].name, "torso");
    let mimic = r.joints[r.joint("RHipYawPitch").unwrap()].mimic.as_ref().expect("RHipYawPitch mimics");
    assert_eq!(r.joints[mimic.joint].name, "LHipYawPitch");
    // The 25 published links weigh 5.305 kg; the sole and gripper frames carry 1 g each.
    let mass: f64 = r.links.iter().map(|l| l.mass).sum();
    assert!((mass - 5.305 - 0.004).abs() < 5e-4, "{mass}");
    let elbow = &r.joints[r.joint("RElbowRoll").unwrap()];
    assert_eq!((elbow.lower, elbow.upper, elbow.velocity), (Some(0.034_906_6), Some(1.544_62), Some(7.194_07)));
}

#[test]
fn zero_pose_follows_from_the_published_offsets() {
    let r = nao();
    let q = vec![0.0; r.joints.len()];
    // Shoulder (0, −0.098, 0.1) + elbow (0.105, −0.015, 0) + wrist (0.05595, 0, 0) + hand (0.05775, 0, −0.01231).
    close(&position(&r, &q, "r_gripper"), [0.2187, -0.113, 0.08769], 1e-12);
    close(&position(&r, &q, "l_gripper"), [0.2187, 0.113, 0.08769], 1e-12);
    // Hip (0, 0.05, −0.085) − thigh 0.1 − tibia 0.1029 − ankle to sole 0.04511.
    close(&position(&r, &q, "l_sole"), [0.0, 0.05, -0.33301], 1e-12);
    close(&position(&r, &q, "Head"), [0.0, 0.0, 0.1265], 1e-12);
}

#[test]
fn hand_computed_arm_configurations() {
    let r = nao();
    // Shoulder pitch +π/2 about y turns the arm's x into −z: R_y(π/2)(0.2187, −0.015, −0.01231) = (−0.01231, −0.015, −0.2187).
    let q = at(&r, &[("RShoulderPitch", std::f64::consts::FRAC_PI_2)]);
    close(&position(&r, &q, "r_gripper"), [-0.01231, -0.113, 0.1 - 0.2187], 1e-12);
    // Elbow roll +π/2 about z turns the forearm and hand (0.1137, 0, −0.01231) into (0, 0.1137, −0.01231).
    let q = at(&r, &[("RElbowRoll", std::f64::consts::FRAC_PI_2)]);
    close(&position(&r, &q, "r_gripper"), [0.105, -0.113 + 0.1137, 0.1 - 0.01231], 1e-12);
    // Wrist yaw π about x flips the hand's z offset.
    let q = at(&r, &[("RWristYaw", std::f64::consts::PI)]);
    close(&position(&r, &q, "r_gripper"), [0.2187, -0.113, 0.1 + 0.01231], 1e-12);
    // The hand joint opens the fingers: it turns the gripper frame about x but does not move it.
    let q = at(&r, &[("RHand", 0.7)]);
    close(&position(&r, &q, "r_gripper"), [0.2187, -0.113, 0.08769], 1e-12);
    // A mimic joint follows its master.
    let q = at(&r, &[("LHipYawPitch", -0.5)]);
    let poses = r.link_poses(&q);
    let (l, rr) =
        (poses[r.link("l_sole").unwrap()].translation.vector, poses[r.link("r_sole").unwrap()].translation.vector);
    assert!((l.x - rr.x).abs() < 1e-12 && (l.y + rr.y).abs() < 1e-12 && (l.z - rr.z).abs() < 1e-12, "{l:?} {rr:?}");
}

#[test]
fn the_arm_chain_is_the_five_right_arm_joints_and_matches_link_poses() {
    let r = nao();
    let c = r.chain("torso", "r_gripper", &[("RHand", 0.0)]).unwrap();
    assert_eq!(c.joint_names, ["RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw"]);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    for _ in 0..20 {
        let qc: Vec<f64> =
            c.joints.iter().map(|&k| rng.random_range(r.joints[k].lower()..r.joints[k].upper())).collect();
        let mut q = vec![0.0; r.joints.len()];
        for (&k, &v) in c.joints.iter().zip(&qc) {
            q[k] = v;
        }
        let poses = r.link_poses(&q);
        let want = poses[r.link("r_gripper").unwrap()];
        let got = c.pose(&qc);
        assert!((got.translation.vector - want.translation.vector).norm() < 1e-14);
        assert!(got.rotation.angle_to(&want.rotation) < 1e-12);
    }
}

/// Central finite differences of the tool point (linear rows) and of the rotation (angular rows).
fn check_jacobian(c: &Chain, q: &[f64], tool: &Vector3<f64>) {
    let (_, j) = c.pose_and_jacobian(q, tool);
    let h = 1e-6;
    for i in 0..q.len() {
        let (mut a, mut b) = (q.to_vec(), q.to_vec());
        a[i] += h;
        b[i] -= h;
        let (ta, tb) = (c.pose(&a), c.pose(&b));
        let dv = ((ta * Point3::from(*tool)) - (tb * Point3::from(*tool))) / (2.0 * h);
        let dw = (ta.rotation * tb.rotation.inverse()).scaled_axis() / (2.0 * h);
        let col = j.column(i);
        for r in 0..3 {
            assert!((col[r] - dv[r]).abs() < 1e-8, "joint {i} linear row {r}: {} vs {}", col[r], dv[r]);
            assert!((col[r + 3] - dw[r]).abs() < 1e-8, "joint {i} angular row {r}: {} vs {}", col[r + 3], dw[r]);
        }
    }
}

#[test]
fn jacobian_matches_central_differences_at_random_configurations() {
    let r = nao();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    // Down the right arm, down a leg, and a chain that goes up one arm and down the other (joints passed upwards).
    let hip: &[(&str, f64)] = &[("RHipYawPitch", 0.2)];
    for (base, tip, locked) in [
        ("torso", "r_gripper", &[][..]),
        ("torso", "l_sole", &[]),
        ("l_gripper", "r_gripper", &[]),
        ("r_sole", "Head", hip),
    ] {
        let c = r.chain(base, tip, locked).unwrap();
        for _ in 0..10 {
            let q: Vec<f64> =
                c.joints.iter().map(|&k| rng.random_range(r.joints[k].lower()..r.joints[k].upper())).collect();
            let tool = Vector3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), 0.02);
            check_jacobian(&c, &q, &tool);
        }
    }
}

#[test]
fn a_chain_passed_upwards_is_the_inverse_of_the_chain_down() {
    let r = nao();
    let (down, up) = (
        r.chain("torso", "r_gripper", &[("RHand", 0.0)]).unwrap(),
        r.chain("r_gripper", "torso", &[("RHand", 0.0)]).unwrap(),
    );
    let up_names: Vec<_> = down.joint_names.iter().rev().cloned().collect();
    assert_eq!(up.joint_names, up_names);
    let q = [0.3, -0.4, 1.1, 0.7, -0.2];
    let q_rev: Vec<f64> = q.iter().rev().copied().collect();
    let product = down.pose(&q) * up.pose(&q_rev);
    assert!(product.translation.vector.norm() < 1e-14 && product.rotation.angle() < 1e-12);
}

#[test]
fn a_chain_through_a_mimic_joint_or_to_an_unknown_link_is_refused() {
    let r = nao();
    let e = r.chain("torso", "r_sole", &[]).unwrap_err();
    assert!(e.contains("mimic joint `RHipYawPitch`"), "{e}");
    let e = r.chain("torso", "r_griper", &[]).unwrap_err();
    assert_eq!(e, "tip link `r_griper` is not in robot `nao`; did you mean `r_gripper`?");
    let e = r.chain("torso", "r_gripper", &[("LHand", 0.0)]).unwrap_err();
    assert!(e.starts_with("locked joint `LHand` is not on the chain"), "{e}");
    // Locking the mimic joint makes the chain usable; a locked joint is a constant.
    let c = r.chain("torso", "r_sole", &[("RHipYawPitch", 0.0)]).unwrap();
    assert_eq!(c.len(), 5);
    let hand = r.chain("torso", "r_gripper", &[("RHand", 0.9)]).unwrap();
    let q = [0.3, -0.4, 1.1, 0.7, -0.2];
    let mut full = vec![0.0; r.joints.len()];
    for (&k, v) in hand.joints.iter().zip(q) {
        full[k] = v;
    }
    full[r.joint("RHand").unwrap()] = 0.9;
    let want = r.link_poses(&full)[r.link("r_gripper").unwrap()];
    assert!(hand.pose(&q).rotation.angle_to(&want.rotation) < 1e-12);
}

const SMALL: &str = r#"<robot name="arm">
  <link name="base"/>
  <link name="upper"/>
  <link name="lower"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="2" effort="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="lower"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2" velocity="2" effort="1"/>
  </joint>
</robot>
"#;

#[test]
fn a_planar_two_link_arm_matches_its_closed_form() {
    let r = parse_urdf(SMALL).unwrap();
    let c = r.chain("base", "lower", &[]).unwrap();
    // Rotation about +y by θ maps x to (cos θ, 0, −sin θ); the lower link's origin sits 0.2 along the upper link.
    let q = [0.4, 0.9];
    let p = c.pose(&q).translation.vector;
    close(&p, [0.2 * 0.4_f64.cos(), 0.0, 0.1 - 0.2 * 0.4_f64.sin()], 1e-15);
    let (_, j) = c.pose_and_jacobian(&q, &Vector3::new(0.1, 0.0, 0.0));
    // Tool at 0.1 along the lower link: d/dθ1 of (0.2cos θ1 + 0.1cos(θ1+θ2), −0.2 sin θ1 − 0.1 sin(θ1+θ2)).
    let (s1, c1, s12, c12) = (0.4_f64.sin(), 0.4_f64.cos(), 1.3_f64.sin(), 1.3_f64.cos());
    assert!((j[(0, 0)] - (-0.2 * s1 - 0.1 * s12)).abs() < 1e-15);
    assert!((j[(2, 0)] - (-0.2 * c1 - 0.1 * c12)).abs() < 1e-15);
    assert!((j[(0, 1)] - (-0.1 * s12)).abs() < 1e-15);
    assert!((j[(4, 0)] - 1.0).abs() < 1e-15 && (j[(4, 1)] - 1.0).abs() < 1e-15);
}

fn broken(from: &str, to: &str) -> RobotError {
    let text = SMALL.replacen(from, to, 1);
    assert_ne!(text, SMALL, "the replacement applies");
    parse_urdf(&text).unwrap_err()
}

#[test]
fn broken_urdfs_name_the_element_and_line() {
    let e = broken(r#"<parent link="upper"/>"#, r#"<parent link="uper"/>"#);
    assert_eq!((e.element.as_str(), e.line), ("joint `elbow`", Some(12)));
    assert_eq!(e.message, "joint `elbow`: parent link `uper` is not defined");
    assert_eq!(e.hint.as_deref(), Some("did you mean `upper`?"));

    let e = broken(r#"<limit lower="0" upper="2" velocity="2" effort="1"/>"#, r#"<limit velocity="2" effort="1"/>"#);
    assert_eq!(e.message, "joint `elbow` (revolute) has no `lower`/`upper` limit");
    assert_eq!(e.line, Some(12));

    let e = broken(r#"<origin xyz="0.2 0 0""#, r#"<origin xyz="0.2 NaN 0""#);
    assert_eq!(e.message, "joint `elbow` has a non-finite origin or axis");

    let e = broken(r#"<child link="lower"/>"#, r#"<child link="upper"/>"#);
    assert!(e.message.contains("link `upper` is the child of both `shoulder` and `elbow`"), "{}", e.message);

    // base → upper → base: no root is left.
    let text = SMALL.replacen(r#"<child link="lower"/>"#, r#"<child link="base"/>"#, 1);
    let e = parse_urdf(&text.replacen(r#"<link name="lower"/>"#, "", 1)).unwrap_err();
    assert!(e.message.contains("cycle"), "{}", e.message);

    let e = broken(r#"<link name="lower"/>"#, r#"<link name="lower"/><link name="loose"/>"#);
    assert!(e.message.contains("2 root links (`base`, `loose`)"), "{}", e.message);

    let e = broken("<robot", "<robbot");
    assert!(e.message.starts_with("not a readable URDF"), "{}", e.message);

    let e = broken(r#"<joint name="elbow""#, r#"<joint name="shoulder""#);
    assert!(e.message.contains("defined twice"), "{}", e.message);

    let e = broken(
        r#"type="revolute">
    <parent link="upper"/>"#,
        r#"type="floating">
    <parent link="upper"/>"#,
    );
    assert!(e.message.contains("does not model"), "{}", e.message);
}
