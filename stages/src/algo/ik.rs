//! Inverse kinematics of a chain along a task-space trajectory: one box-constrained QP per iteration (clarabel), with
//! joint position and speed limits as hard constraints. Pure.
//!
//! At step t, from the previous step's joints q_{t−1}, Gauss–Newton iterations on q solve
//!
//! min_δ ½‖J δ − e‖²_W / σ² + ½λ‖δ‖² + ½μ‖q + δ − q_posture‖²  subject to  lo_t ≤ q + δ ≤ hi_t,
//!
//! with e = x_t − FK(q) the position error of the tool point, J its Jacobian (linear rows), W the target's weight
//! (the reproduction's precision divided by its mean, or I), σ = 1 mm the unit errors are measured in, λ a damping
//! and μ a posture weight (both per rad²). The bounds lo_t = max(q_lower, q_{t−1} − v_max Δt) and
//! hi_t = min(q_upper, q_{t−1} + v_max Δt) make every step respect the position and speed limits; the solver's
//! answer is projected onto them (a change of at most its tolerance), so a result never violates a limit.
//! Step 0 places the arm: it iterates from the initial posture with the position limits only.

use crate::algo::robot::Chain;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

/// The unit task errors are measured in (1 mm): a 1 mm error costs as much as 1 rad² of posture weight 1.
const ERROR_UNIT_M: f64 = 1e-3;

/// Settings of the solve.
#[derive(Clone, Debug)]
pub struct Settings {
    /// λ: damping of each iteration's step, per rad² (default 1e-3).
    pub damping: f64,
    /// μ: pull towards the posture, per rad² (default 1e-3).
    pub posture_weight: f64,
    /// Gauss–Newton iterations per step (default 4) and for placing the arm at step 0 (default 100).
    pub iterations: usize,
    pub first_iterations: usize,
    /// Stop iterating when the largest joint change is below this, rad (default 1e-5: 2 µm at the 0.2 m arm).
    pub step_tolerance: f64,
    /// Largest change of a joint in one iteration, rad (default 0.2).
    pub trust_region: f64,
    /// A fixed orientation for the tip (base frame) and its weight per rad², against the task error in mm:
    /// adds ½ w ‖log(R_target R(q)ᵀ)‖² to the cost (default none: position only).
    pub orientation: Option<(UnitQuaternion<f64>, f64)>,
    /// Joint-space targets per step, with a weight per joint (per rad²): adds ½ Σ_i w_ti (q_i − θ̂_ti)² to the cost,
    /// the joint-space constraint of Calinon, Guenter & Billard (2007) (default none).
    pub joint_targets: Option<std::sync::Arc<JointTargets>>,
}

/// Per step: a target angle and a weight for every chain joint.
#[derive(Clone, Debug)]
pub struct JointTargets {
    pub means: Vec<Vec<f64>>,
    pub weights: Vec<Vec<f64>>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            damping: 1e-3,
            posture_weight: 1e-3,
            iterations: 4,
            first_iterations: 100,
            step_tolerance: 1e-5,
            trust_region: 0.2,
            orientation: None,
            joint_targets: None,
        }
    }
}

/// Per joint: position limits (already shrunk by any margin) and speed limit.
#[derive(Clone, Debug)]
pub struct Limits {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub max_speed: Vec<f64>,
}

impl Limits {
    /// The robot's own limits of a chain's joints, in chain order.
    pub fn of(robot: &crate::algo::robot::RobotModel, chain: &Chain) -> Self {
        let joints = || chain.joints.iter().map(|&k| &robot.joints[k]);
        Self {
            lower: joints().map(crate::algo::robot::JointModel::lower).collect(),
            upper: joints().map(crate::algo::robot::JointModel::upper).collect(),
            max_speed: joints().map(crate::algo::robot::JointModel::max_speed).collect(),
        }
    }
}

/// The joint trajectory and how well it reaches the targets.
#[derive(Clone, Debug)]
pub struct Track {
    pub positions: Vec<Vec<f64>>,
    /// Where forward kinematics puts the tool point at each step.
    pub reached: Vec<Vector3<f64>>,
    /// ‖target − reached‖ per step, m.
    pub residual: Vec<f64>,
    /// The angle between the tip's orientation and the target orientation per step, rad (empty without one).
    pub orientation_error: Vec<f64>,
    /// QPs solved in all, and how many of them had a bound active (solved by clarabel).
    pub solves: usize,
    pub bounded: usize,
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("the QP of step {step} could not be solved ({status})")]
    Solver { step: usize, status: String },
}

/// Follows `targets` (tool point in the chain's base frame, one per time) from the posture `initial`.
#[allow(clippy::too_many_arguments)]
pub fn track(
    chain: &Chain,
    tool: &Vector3<f64>,
    limits: &Limits,
    initial: &[f64],
    posture: &[f64],
    times: &[f64],
    targets: &[Vector3<f64>],
    weights: &[Matrix3<f64>],
    s: &Settings,
) -> Result<Track, IkError> {
    let n = chain.len();
    assert!(initial.len() == n && posture.len() == n && limits.lower.len() == n, "one value per chain joint");
    assert!(times.len() == targets.len() && weights.len() == targets.len(), "one weight and time per target");
    if let Some(j) = &s.joint_targets {
        assert!(j.means.len() == targets.len() && j.weights.len() == targets.len(), "one joint target per step");
    }
    let mut q: Vec<f64> = (0..n).map(|i| initial[i].clamp(limits.lower[i], limits.upper[i])).collect();
    let mut out = Track {
        positions: Vec::new(),
        reached: Vec::new(),
        residual: Vec::new(),
        orientation_error: Vec::new(),
        solves: 0,
        bounded: 0,
    };
    for (t, target) in targets.iter().enumerate() {
        let (lo, hi, iterations): (Vec<f64>, Vec<f64>, usize) = if t == 0 {
            (limits.lower.clone(), limits.upper.clone(), s.first_iterations)
        } else {
            let dt = times[t] - times[t - 1];
            let lo = (0..n).map(|i| limits.lower[i].max(q[i] - limits.max_speed[i] * dt)).collect();
            let hi = (0..n).map(|i| limits.upper[i].min(q[i] + limits.max_speed[i] * dt)).collect();
            (lo, hi, s.iterations)
        };
        // Levenberg–Marquardt: a step that does not lower the cost is refused and the damping raised, so the
        // iterations cannot cycle where the arm is stretched or near a singularity.
        let cost = |q: &[f64]| {
            let pose = chain.pose(q);
            let reached = pose * nalgebra::Point3::from(*tool);
            let e = (target - reached.coords) / ERROR_UNIT_M;
            let pull: f64 = (0..n).map(|i| (q[i] - posture[i]).powi(2)).sum();
            let turn =
                s.orientation.map_or(0.0, |(r, w)| w * (r * pose.rotation.inverse()).scaled_axis().norm_squared());
            0.5 * e.dot(&(weights[t] * e)) + 0.5 * s.posture_weight * pull + 0.5 * turn
        };
        let mut extra = 0.0_f64;
        let mut now = cost(&q);
        for _ in 0..iterations {
            let (pose, j) = chain.pose_and_jacobian(&q, tool);
            let reached = pose * nalgebra::Point3::from(*tool);
            let e = (target - reached.coords) / ERROR_UNIT_M;
            // The linear rows, from m/rad to error units per rad.
            let jv = j.fixed_rows::<3>(0) / ERROR_UNIT_M;
            let w = &weights[t];
            let mut p = jv.transpose() * w * &jv;
            for i in 0..n {
                p[(i, i)] += s.damping + s.posture_weight + extra;
            }
            let mut g: DVector<f64> = -(jv.transpose() * (w * e))
                - DVector::from_iterator(n, (0..n).map(|i| s.posture_weight * (posture[i] - q[i])));
            if let Some(j) = &s.joint_targets {
                for i in 0..n {
                    p[(i, i)] += j.weights[t][i];
                    g[i] += j.weights[t][i] * (q[i] - j.means[t][i]);
                }
            }
            if let Some((r, weight)) = s.orientation {
                // The angular error as a rotation vector, linearized by the angular rows of the Jacobian.
                let e_o = (r * pose.rotation.inverse()).scaled_axis();
                let jw = j.fixed_rows::<3>(3);
                p += jw.transpose() * jw * weight;
                g -= jw.transpose() * e_o * weight;
            }
            // A trust region keeps each Gauss–Newton step where the linearization holds.
            let lo_d: Vec<f64> = (0..n).map(|i| (lo[i] - q[i]).max(-s.trust_region)).collect();
            let hi_d: Vec<f64> = (0..n).map(|i| (hi[i] - q[i]).min(s.trust_region)).collect();
            let (delta, bounded) =
                solve_box_qp(&p, &g, &lo_d, &hi_d).map_err(|status| IkError::Solver { step: t, status })?;
            out.solves += 1;
            out.bounded += usize::from(bounded);
            let trial: Vec<f64> =
                (0..n).map(|i| (q[i] + delta[i].clamp(lo_d[i], hi_d[i])).clamp(lo[i], hi[i])).collect();
            let largest = (0..n).map(|i| (trial[i] - q[i]).abs()).fold(0.0, f64::max);
            let then = cost(&trial);
            if then <= now {
                q = trial;
                let gain = now - then;
                now = then;
                extra *= 0.1;
                // The step no longer lowers the cost by a part in a million: converged.
                if gain <= 1e-6 * now + 1e-12 {
                    break;
                }
            } else {
                extra = (extra * 10.0).max(1.0);
            }
            if largest < s.step_tolerance {
                break;
            }
        }
        let pose = chain.pose(&q);
        let reached = pose * nalgebra::Point3::from(*tool);
        out.residual.push((target - reached.coords).norm());
        if let Some((r, _)) = s.orientation {
            out.orientation_error.push(r.angle_to(&pose.rotation));
        }
        out.reached.push(reached.coords);
        out.positions.push(q.clone());
    }
    Ok(out)
}

/// min ½xᵀPx + gᵀx subject to lo ≤ x ≤ hi (P positive definite). When the unconstrained minimizer −P⁻¹g lies in
/// the box it is the QP's solution (no bound active; a Cholesky solve); otherwise clarabel solves the QP.
fn solve_box_qp(p: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Result<(Vec<f64>, bool), String> {
    let n = g.len();
    if let Some(chol) = p.clone().cholesky() {
        let x = -chol.solve(g);
        if (0..n).all(|i| x[i] >= lo[i] && x[i] <= hi[i]) {
            return Ok((x.as_slice().to_vec(), false));
        }
    }
    clarabel_box_qp(p, g, lo, hi).map(|x| (x, true))
}

fn clarabel_box_qp(p: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Result<Vec<f64>, String> {
    let n = g.len();
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for c in 0..n {
        for r in 0..=c {
            rows.push(r);
            cols.push(c);
            vals.push(p[(r, c)]);
        }
    }
    let pm = CscMatrix::new_from_triplets(n, n, rows, cols, vals);
    // x ≤ hi and −x ≤ −lo, as A x + s = b with s ≥ 0.
    let (mut ai, mut aj, mut av) = (Vec::with_capacity(2 * n), Vec::with_capacity(2 * n), Vec::with_capacity(2 * n));
    for i in 0..n {
        ai.extend([i, n + i]);
        aj.extend([i, i]);
        av.extend([1.0, -1.0]);
    }
    let a = CscMatrix::new_from_triplets(2 * n, n, ai, aj, av);
    let b: Vec<f64> = hi.iter().copied().chain(lo.iter().map(|l| -l)).collect();
    let cones = [SupportedConeT::NonnegativeConeT(2 * n)];
    let settings = DefaultSettingsBuilder::default().verbose(false).build().map_err(|e| e.to_string())?;
    let mut solver = DefaultSolver::new(&pm, g.as_slice(), &a, &b, &cones, settings).map_err(|e| e.to_string())?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x.clone()),
        other => Err(format!("{other:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::robot::parse_urdf;

    fn arm() -> (crate::algo::robot::RobotModel, Chain, Limits) {
        let r = parse_urdf(include_str!("../../../experiments/robots/nao.urdf")).unwrap();
        let c = r.chain("torso", "r_gripper", &[("RHand", 0.0)]).unwrap();
        let l = Limits::of(&r, &c);
        (r, c, l)
    }

    #[test]
    fn the_box_qp_meets_its_optimality_conditions_with_and_without_active_bounds() {
        let p = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let g = DVector::from_row_slice(&[-1.0, 2.0, -0.5]);
        // A wide box: the closed form, and clarabel agrees.
        let wide = [-10.0; 3];
        let (x, bounded) = solve_box_qp(&p, &g, &wide, &[10.0; 3]).unwrap();
        assert!(!bounded);
        let y = clarabel_box_qp(&p, &g, &wide, &[10.0; 3]).unwrap();
        assert!((0..3).all(|i| (x[i] - y[i]).abs() < 1e-7), "{x:?} {y:?}");
        assert!((&p * DVector::from_row_slice(&x) + &g).norm() < 1e-12);
        // A tight box: KKT, the gradient is 0 on free coordinates and points out of the box on active ones.
        let (lo, hi) = ([-0.05, -0.05, -0.05], [0.05, 0.05, 0.05]);
        let (x, bounded) = solve_box_qp(&p, &g, &lo, &hi).unwrap();
        assert!(bounded);
        let grad = &p * DVector::from_row_slice(&x) + &g;
        for i in 0..3 {
            if x[i] - lo[i] < 1e-7 {
                assert!(grad[i] > -1e-6, "{i}: {grad:?}");
            } else if hi[i] - x[i] < 1e-7 {
                assert!(grad[i] < 1e-6, "{i}: {grad:?}");
            } else {
                assert!(grad[i].abs() < 1e-6, "{i}: {grad:?}");
            }
        }
    }

    #[test]
    fn reaches_what_forward_kinematics_of_a_known_motion_gives() {
        let (_, c, l) = arm();
        // A smooth joint motion inside the limits; its FK is a reachable task-space path.
        let times: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.02).collect();
        let joints = |t: f64| [1.2 - 0.6 * t, -0.3 - 0.2 * t, 1.0, 0.5 + 0.3 * t, 0.1];
        let targets: Vec<Vector3<f64>> =
            times.iter().map(|&t| (c.pose(&joints(t)) * nalgebra::Point3::origin()).coords).collect();
        let w = vec![Matrix3::identity(); targets.len()];
        let posture = joints(0.0);
        let tr =
            track(&c, &Vector3::zeros(), &l, &posture, &posture, &times, &targets, &w, &Settings::default()).unwrap();
        let worst = tr.residual.iter().copied().fold(0.0, f64::max);
        assert!(worst < 1e-4, "worst residual {worst}");
    }

    #[test]
    fn an_orientation_target_is_met_when_the_arm_can_meet_it_with_the_position() {
        let (_, c, l) = arm();
        // Pose and orientation of a known configuration: both are reachable together.
        let q_goal = [0.6, -0.5, 1.0, 0.9, 0.4];
        let goal = c.pose(&q_goal);
        let q0 = [0.9, -0.3, 1.2, 0.6, -0.3];
        let target = [goal.translation.vector];
        let w = [Matrix3::identity()];
        let with = Settings { orientation: Some((goal.rotation, 1e4)), first_iterations: 500, ..Settings::default() };
        let tr = track(&c, &Vector3::zeros(), &l, &q0, &q0, &[0.0], &target, &w, &with).unwrap();
        assert!(
            tr.residual[0] < 1e-4 && tr.orientation_error[0] < 1e-3,
            "{:?} {:?}",
            tr.residual,
            tr.orientation_error
        );
        // Without it, the redundancy goes to the posture and the orientation is another.
        let tr = track(&c, &Vector3::zeros(), &l, &q0, &q0, &[0.0], &target, &w, &Settings::default()).unwrap();
        let angle = c.pose(&tr.positions[0]).rotation.angle_to(&goal.rotation);
        assert!(tr.residual[0] < 1e-4 && angle > 0.05, "{angle}");
    }

    #[test]
    fn limits_hold_even_for_a_target_out_of_reach_and_the_residual_says_so() {
        let (_, c, mut l) = arm();
        l.max_speed = vec![1.0; 5];
        let times: Vec<f64> = (0..50).map(|i| f64::from(i) * 0.01).collect();
        // From the zero pose's hand straight away to 1 m in front: beyond the 0.22 m arm.
        let start = (c.pose(&[0.0, -0.2, 0.0, 0.2, 0.0]) * nalgebra::Point3::origin()).coords;
        let targets: Vec<Vector3<f64>> =
            times.iter().map(|&t| start + Vector3::new(0.0, -1.0, -0.5) * (t / 0.49)).collect();
        let w = vec![Matrix3::identity(); targets.len()];
        let q0 = [0.0, -0.2, 0.0, 0.2, 0.0];
        let tr = track(&c, &Vector3::zeros(), &l, &q0, &q0, &times, &targets, &w, &Settings::default()).unwrap();
        for (t, q) in tr.positions.iter().enumerate() {
            for (i, &qi) in q.iter().enumerate() {
                assert!(qi >= l.lower[i] && qi <= l.upper[i], "step {t} joint {i}: {qi}");
                if t > 0 {
                    let dt = times[t] - times[t - 1];
                    let v = (qi - tr.positions[t - 1][i]).abs() / dt;
                    assert!(v <= l.max_speed[i] * (1.0 + 1e-12), "step {t} joint {i}: speed {v}");
                }
            }
        }
        assert!(tr.residual[49] > 0.5, "the far target is reported unreached: {}", tr.residual[49]);
        // Both kinds of limit were active: the elbow roll sits on its lower limit, and a joint moved at full speed.
        assert!(tr.positions[49][3] - l.lower[3] < 1e-9, "{:?}", tr.positions[49]);
        let moved = (0..5).map(|i| (tr.positions[49][i] - tr.positions[0][i]).abs()).fold(0.0, f64::max);
        assert!((moved - 0.49).abs() < 1e-6, "{moved}");
    }

    #[test]
    fn an_unreachable_target_ends_where_the_weighted_error_balances_the_posture() {
        let (_, c, l) = arm();
        let q0 = [0.2, -0.3, 0.8, 0.6, 0.0];
        let here = (c.pose(&q0) * nalgebra::Point3::origin()).coords;
        let far = here + Vector3::new(0.0, -0.05, 0.12);
        let settings = Settings { first_iterations: 5000, step_tolerance: 1e-12, ..Settings::default() };
        let mut ends = Vec::new();
        for w in [
            Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.01)),
            Matrix3::from_diagonal(&Vector3::new(1.0, 0.01, 1.0)),
        ] {
            let tr = track(&c, &Vector3::zeros(), &l, &q0, &q0, &[0.0], &[far], &[w], &settings).unwrap();
            let q = &tr.positions[0];
            let free: Vec<usize> = (0..5).filter(|&i| q[i] > l.lower[i] + 1e-6 && q[i] < l.upper[i] - 1e-6).collect();
            assert!(free.len() >= 3, "{q:?}");
            // Stationarity of ½‖e‖²_W/σ² + ½μ‖q − q_posture‖²: Jᵀ W e / σ² = μ (q − q_posture).
            let (pose, j) = c.pose_and_jacobian(q, &Vector3::zeros());
            let e = (far - pose.translation.vector) / ERROR_UNIT_M;
            let jv = j.fixed_rows::<3>(0) / ERROR_UNIT_M;
            let grad = jv.transpose() * (w * e);
            // Relative to the size of the terms that balance (‖J‖‖We‖ ≈ 10³–10⁴ here): Levenberg–Marquardt converges
            // slowly along the stretched arm's weak directions, so this is met to 10⁻³, not to rounding.
            let scale = jv.norm() * (w * e).norm();
            for &i in &free {
                let pull = settings.posture_weight * (q[i] - q0[i]);
                assert!((grad[i] - pull).abs() < 1e-3 * scale, "joint {i}: {} vs {pull} (scale {scale})", grad[i]);
            }
            ends.push(tr.reached[0]);
        }
        // The weight decides which axis gives way: z (lightly weighted first) is followed less than y.
        assert!((ends[0].z - far.z).abs() > (ends[1].z - far.z).abs(), "{ends:?}");
    }
}
