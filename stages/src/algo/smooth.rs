//! Smoothing a task-space trajectory as a quadratic program (linear-quadratic tracking with a control cost):
//! positions x_t (t = 0 … T−1, D dimensions each) minimize
//!
//! Σ_t (x_t − μ_t)ᵀ W_t (x_t − μ_t) + r · Δτ · Σ_k ‖u_k‖²,
//!
//! where μ_t is the trajectory to follow, W_t = Σ_t⁻¹ / w̄ its precision divided by the mean precision
//! w̄ = mean_t tr(Σ_t⁻¹) / D (tight parts of a reproduction stay tight; r does not depend on the data's units),
//! and u_k the control of an integrator chain in normalized time (the motion lasts 1, Δτ = 1 / (T − 1); r does not
//! depend on the motion's duration either), written as a finite difference of positions: acceleration
//! u_k = (x_{k+1} − 2x_k + x_{k−1}) / Δt² (a double integrator), or jerk u_k = (x_{k+2} − 3x_{k+1} + 3x_k − x_{k−1})
//! / Δt³ (a triple one). Hard constraints: a start position, rest at both ends (zero first difference), a goal
//! position, per-axis speed and acceleration bounds, a workspace box, and bars to keep out of. Without inequality
//! bounds this is the closed form x = (W + r Δt DᵀD)⁻¹ W μ (Calinon's LQT with the state expressed by positions);
//! with them it is solved by clarabel (an interior-point solver; the objective is ½xᵀPx + qᵀx with P's upper
//! triangle).
//!
//! A bar (a segment from its top to its base, inflated by a radius) is not convex to stay out of; each step gets one
//! half-space that lies outside it, found at the path of the previous round (sequential convex programming): the
//! tangent half-space at the point of the bar nearest to the step, or, for a step inside the inflated bar below its
//! top, the half-space beyond the top (the path goes over the bar, not through it). Every point of either half-space
//! is at least the radius from the segment (the segment lies on the far side of the plane through its nearest point,
//! normal to the direction to it), so each round's solution keeps out of every bar at every step; later rounds
//! re-linearize at it, until the path stops moving (at most [`KEEP_OUT_ROUNDS`]). The rule suits a bar standing
//! on the ground, which a path can only pass over: a step inside the inflated bar anywhere below its top, even near
//! its base, is sent over the top, so a way around a free-standing bar (in 3-D, or a hanging one) is not looked for.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DMatrix;
use std::collections::BTreeMap;

/// The control whose squared size is penalized.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Acceleration,
    Jerk,
}

impl Control {
    /// Finite-difference coefficients of the control over consecutive positions, and the power of Δt.
    fn stencil(self) -> (&'static [f64], i32) {
        match self {
            Self::Acceleration => (&[1.0, -2.0, 1.0], 2),
            Self::Jerk => (&[-1.0, 3.0, -3.0, 1.0], 3),
        }
    }
}

/// A smoothing problem. `target[t]` and `covariance[t]` (row-major `D × D`) are the trajectory to follow.
pub struct Problem<'a> {
    pub dt: f64,
    pub target: &'a [Vec<f64>],
    pub covariance: &'a [Vec<Vec<f64>>],
    /// r: weight of the control cost against the precision-weighted tracking cost.
    pub control_weight: f64,
    pub control: Control,
    pub start: Option<&'a [f64]>,
    pub goal: Option<&'a [f64]>,
    /// Zero velocity at both ends.
    pub rest: bool,
    /// Largest speed along each axis (units/s).
    pub max_speed: Option<f64>,
    /// Largest acceleration along each axis (units/s²).
    pub max_acceleration: Option<f64>,
    /// Per axis: lowest and highest position.
    pub workspace: Option<(&'a [f64], &'a [f64])>,
    /// Bars every step keeps out of.
    pub keep_out: &'a [KeepOut],
}

/// A bar to keep out of: the segment from `top[t]` (at step `t`: the bar may move) to `base`, inflated by `radius`.
#[derive(Clone, Debug, PartialEq)]
pub struct KeepOut {
    pub top: Vec<Vec<f64>>,
    pub base: Vec<f64>,
    pub radius: f64,
}

/// Most linearization rounds for [`Problem::keep_out`].
pub const KEEP_OUT_ROUNDS: usize = 8;

/// Distance from `x` to the segment from `a` to `b`, and the segment's point nearest to `x`.
pub fn segment_nearest(x: &[f64], a: &[f64], b: &[f64]) -> (f64, Vec<f64>) {
    let ab: Vec<f64> = a.iter().zip(b).map(|(a, b)| b - a).collect();
    let len2: f64 = ab.iter().map(|v| v * v).sum();
    let s = if len2 > 0.0 {
        (x.iter().zip(a).zip(&ab).map(|((x, a), d)| (x - a) * d).sum::<f64>() / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let dist = x.iter().zip(a).zip(&ab).map(|((x, a), d)| (x - a - s * d).powi(2)).sum::<f64>().sqrt();
    (dist, a.iter().zip(&ab).map(|(a, d)| a + s * d).collect())
}

impl KeepOut {
    /// The half-space `n·x ≥ b` step `t` keeps to, linearized at `at` (see the module notes).
    fn half_space(&self, t: usize, at: &[f64]) -> (Vec<f64>, f64) {
        let top = &self.top[t];
        let (dist, near) = segment_nearest(at, top, &self.base);
        let along: Vec<f64> = top.iter().zip(&self.base).map(|(t, b)| t - b).collect();
        let len = along.iter().map(|v| v * v).sum::<f64>().sqrt();
        let beyond_top = len > 0.0 && at.iter().zip(top).zip(&along).map(|((x, t), u)| (x - t) * u).sum::<f64>() > 0.0;
        // A step the last round left on the boundary may come back a solver tolerance inside it: it keeps its
        // tangent half-space rather than being sent over the top.
        let (normal, through) = if dist >= self.radius * (1.0 - 1e-6) && dist > 0.0 {
            (at.iter().zip(&near).map(|(x, c)| (x - c) / dist).collect::<Vec<f64>>(), near)
        } else if len > 0.0 && !beyond_top {
            (along.iter().map(|u| u / len).collect(), top.clone())
        } else if dist > 0.0 {
            (at.iter().zip(&near).map(|(x, c)| (x - c) / dist).collect(), near)
        } else {
            // On the segment of a bar of no length: any direction; the first axis.
            ((0..at.len()).map(|i| if i == 0 { 1.0 } else { 0.0 }).collect(), near)
        };
        let b = normal.iter().zip(&through).map(|(n, c)| n * c).sum::<f64>() + self.radius;
        (normal, b)
    }
}

/// Why a problem has no solution.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SmoothError {
    #[error("the trajectory is empty or its steps do not all have {0} dimensions")]
    Shape(usize),
    #[error("the covariance at step {0} is not positive definite")]
    Covariance(usize),
    #[error("keep-out bar {0} does not match the trajectory (one top per step of its dimensions, a finite radius ≥ 0)")]
    KeepOut(usize),
    #[error(
        "the bounds cannot all hold (start, goal, speed, acceleration, workspace and obstacles contradict each other)"
    )]
    Infeasible,
    #[error("the solver stopped without a solution: {0}")]
    Solver(String),
}

/// The smoothed positions, and how the solver did.
#[derive(Clone, Debug)]
pub struct Smoothed {
    pub position: Vec<Vec<f64>>,
    pub iterations: u32,
}

/// The QP data: ½xᵀPx + qᵀx subject to equality rows `eq` (A x = b) and inequality rows `ineq` (A x ≤ b).
pub struct Qp {
    /// Upper triangle of P, by (row, column).
    pub p: BTreeMap<(usize, usize), f64>,
    pub q: Vec<f64>,
    pub eq: Vec<(Vec<(usize, f64)>, f64)>,
    pub ineq: Vec<(Vec<(usize, f64)>, f64)>,
}

/// Builds the QP of a problem (public for tests that check the solution against the KKT conditions).
pub fn build(p: &Problem<'_>) -> Result<Qp, SmoothError> {
    let t_len = p.target.len();
    let d = p.target.first().map_or(0, Vec::len);
    if t_len < 2 || d == 0 || p.target.iter().any(|x| x.len() != d) || p.covariance.len() != t_len {
        return Err(SmoothError::Shape(d));
    }
    let at = |t: usize, k: usize| t * d + k;
    let mut pm: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    let mut add = |i: usize, j: usize, v: f64| {
        let key = if i <= j { (i, j) } else { (j, i) };
        // Off-diagonal entries of the symmetric P appear twice in xᵀPx; the upper triangle holds each once.
        *pm.entry(key).or_insert(0.0) += v;
    };
    let mut q = vec![0.0; t_len * d];
    let mut precisions = Vec::with_capacity(t_len);
    for t in 0..t_len {
        let s = &p.covariance[t];
        if s.len() != d || s.iter().any(|r| r.len() != d) {
            return Err(SmoothError::Shape(d));
        }
        let w = DMatrix::from_fn(d, d, |a, b| s[a][b]).try_inverse().ok_or(SmoothError::Covariance(t))?;
        let w = (&w + w.transpose()) * 0.5;
        if w.clone().cholesky().is_none() || !w.iter().all(|v| v.is_finite()) {
            return Err(SmoothError::Covariance(t));
        }
        precisions.push(w);
    }
    let mean_precision = precisions.iter().map(DMatrix::trace).sum::<f64>() / (t_len * d) as f64;
    for (t, w) in precisions.iter().enumerate() {
        let w = w / mean_precision;
        for a in 0..d {
            for b in a..d {
                // f = (x − μ)ᵀW(x − μ): P gets 2W (upper triangle), q gets −2Wμ.
                add(at(t, a), at(t, b), 2.0 * w[(a, b)]);
            }
            q[at(t, a)] -= 2.0 * (0..d).map(|b| w[(a, b)] * p.target[t][b]).sum::<f64>();
        }
    }
    let (stencil, power) = p.control.stencil();
    let dtau = 1.0 / (t_len - 1) as f64;
    let scale = 2.0 * p.control_weight * dtau / dtau.powi(2 * power);
    if t_len >= stencil.len() {
        for k in 0..=(t_len - stencil.len()) {
            for axis in 0..d {
                for (i, ci) in stencil.iter().enumerate() {
                    for (j, cj) in stencil.iter().enumerate().skip(i) {
                        add(at(k + i, axis), at(k + j, axis), scale * ci * cj);
                    }
                }
            }
        }
    }
    let mut eq = Vec::new();
    let mut ineq = Vec::new();
    let last = t_len - 1;
    for axis in 0..d {
        if let Some(s) = p.start {
            eq.push((vec![(at(0, axis), 1.0)], s[axis]));
        }
        if let Some(g) = p.goal {
            eq.push((vec![(at(last, axis), 1.0)], g[axis]));
        }
        if p.rest {
            eq.push((vec![(at(1, axis), 1.0), (at(0, axis), -1.0)], 0.0));
            eq.push((vec![(at(last, axis), 1.0), (at(last - 1, axis), -1.0)], 0.0));
        }
        if let Some(v) = p.max_speed {
            for t in 0..last {
                let row = vec![(at(t + 1, axis), 1.0), (at(t, axis), -1.0)];
                ineq.push((row.clone(), v * p.dt));
                ineq.push((row.into_iter().map(|(i, c)| (i, -c)).collect(), v * p.dt));
            }
        }
        if let Some(a) = p.max_acceleration {
            for t in 1..last {
                let row = vec![(at(t + 1, axis), 1.0), (at(t, axis), -2.0), (at(t - 1, axis), 1.0)];
                ineq.push((row.clone(), a * p.dt * p.dt));
                ineq.push((row.into_iter().map(|(i, c)| (i, -c)).collect(), a * p.dt * p.dt));
            }
        }
        if let Some((lo, hi)) = p.workspace {
            for t in 0..t_len {
                ineq.push((vec![(at(t, axis), 1.0)], hi[axis]));
                ineq.push((vec![(at(t, axis), -1.0)], -lo[axis]));
            }
        }
    }
    Ok(Qp { p: pm, q, eq, ineq })
}

/// The solution of a QP and its dual (per constraint row, equalities first).
pub struct Solution {
    pub x: Vec<f64>,
    pub z: Vec<f64>,
    pub iterations: u32,
}

/// Solves a QP with clarabel.
pub fn solve_qp(qp: &Qp, n: usize) -> Result<Solution, SmoothError> {
    let (rows, cols, vals): (Vec<usize>, Vec<usize>, Vec<f64>) =
        qp.p.iter().map(|(&(i, j), &v)| (i, j, v)).fold((Vec::new(), Vec::new(), Vec::new()), |mut acc, (i, j, v)| {
            acc.0.push(i);
            acc.1.push(j);
            acc.2.push(v);
            acc
        });
    let p = CscMatrix::new_from_triplets(n, n, rows, cols, vals);
    let m = qp.eq.len() + qp.ineq.len();
    let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::with_capacity(m);
    for (r, (row, rhs)) in qp.eq.iter().chain(&qp.ineq).enumerate() {
        for &(j, v) in row {
            ai.push(r);
            aj.push(j);
            av.push(v);
        }
        b.push(*rhs);
    }
    let a = CscMatrix::new_from_triplets(m, n, ai, aj, av);
    let mut cones = Vec::new();
    if !qp.eq.is_empty() {
        cones.push(SupportedConeT::ZeroConeT(qp.eq.len()));
    }
    if !qp.ineq.is_empty() {
        cones.push(SupportedConeT::NonnegativeConeT(qp.ineq.len()));
    }
    let settings =
        DefaultSettingsBuilder::default().verbose(false).build().map_err(|e| SmoothError::Solver(e.to_string()))?;
    let mut solver =
        DefaultSolver::new(&p, &qp.q, &a, &b, &cones, settings).map_err(|e| SmoothError::Solver(e.to_string()))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(Solution {
            x: solver.solution.x.clone(),
            z: solver.solution.z.clone(),
            iterations: solver.solution.iterations,
        }),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Err(SmoothError::Infeasible),
        other => Err(SmoothError::Solver(format!("{other:?}"))),
    }
}

/// Smooths a trajectory.
pub fn smooth(p: &Problem<'_>) -> Result<Smoothed, SmoothError> {
    let qp = build(p)?;
    let d = p.target[0].len();
    let n = p.target.len() * d;
    if let Some(bad) = p.keep_out.iter().position(|k| {
        k.top.len() != p.target.len()
            || k.base.len() != d
            || k.top.iter().any(|t| t.len() != d)
            || !(k.radius.is_finite() && k.radius >= 0.0)
    }) {
        return Err(SmoothError::KeepOut(bad));
    }
    if p.keep_out.is_empty() {
        let sol = solve_qp(&qp, n)?;
        return Ok(Smoothed { position: sol.x.chunks(d).map(<[f64]>::to_vec).collect(), iterations: sol.iterations });
    }
    let mut at: Vec<Vec<f64>> = p.target.to_vec();
    let mut iterations = 0;
    for _ in 0..KEEP_OUT_ROUNDS {
        let mut round = Qp { p: qp.p.clone(), q: qp.q.clone(), eq: qp.eq.clone(), ineq: qp.ineq.clone() };
        for k in p.keep_out {
            for (t, x) in at.iter().enumerate() {
                // n·x_t ≥ b, as −n·x_t ≤ −b.
                let (normal, b) = k.half_space(t, x);
                round.ineq.push((normal.iter().enumerate().map(|(a, v)| (t * d + a, -v)).collect(), -b));
            }
        }
        let sol = solve_qp(&round, n)?;
        iterations += sol.iterations;
        let next: Vec<Vec<f64>> = sol.x.chunks(d).map(<[f64]>::to_vec).collect();
        let moved = next.iter().flatten().zip(at.iter().flatten()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        at = next;
        if moved < 1e-6 {
            break;
        }
    }
    Ok(Smoothed { position: at, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    fn zigzag(t: usize) -> (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>) {
        let target: Vec<Vec<f64>> =
            (0..t).map(|i| vec![i as f64 / t as f64, if i % 2 == 0 { 0.0 } else { 0.05 }]).collect();
        let cov = (0..t)
            .map(|i| {
                let s = if i < t / 2 { 1e-3 } else { 4e-3 };
                vec![vec![s, 0.2 * s], vec![0.2 * s, s]]
            })
            .collect();
        (target, cov)
    }

    fn problem<'a>(target: &'a [Vec<f64>], cov: &'a [Vec<Vec<f64>>]) -> Problem<'a> {
        Problem {
            dt: 0.01,
            target,
            covariance: cov,
            control_weight: 1e-6,
            control: Control::Acceleration,
            start: None,
            goal: None,
            rest: false,
            max_speed: None,
            max_acceleration: None,
            workspace: None,
            keep_out: &[],
        }
    }

    fn dense(qp: &Qp, n: usize) -> DMatrix<f64> {
        let mut p = DMatrix::zeros(n, n);
        for (&(i, j), &v) in &qp.p {
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
        p
    }

    #[test]
    fn unconstrained_equals_the_closed_form() {
        for control in [Control::Acceleration, Control::Jerk] {
            let (target, cov) = zigzag(40);
            let p = Problem { control, ..problem(&target, &cov) };
            let qp = build(&p).unwrap();
            let n = 80;
            let x = DVector::from_vec(smooth(&p).unwrap().position.concat());
            let want = dense(&qp, n).lu().solve(&(-DVector::from_vec(qp.q.clone()))).unwrap();
            assert!((&x - &want).amax() < 1e-6, "{control:?}: {}", (&x - &want).amax());
        }
    }

    #[test]
    fn a_pinned_start_and_rest_solve_the_equality_kkt_system() {
        let (target, cov) = zigzag(30);
        let start = [0.1, 0.2];
        let p = Problem { start: Some(&start), rest: true, ..problem(&target, &cov) };
        let qp = build(&p).unwrap();
        let n = 60;
        let m = qp.eq.len();
        let mut k = DMatrix::zeros(n + m, n + m);
        k.view_mut((0, 0), (n, n)).copy_from(&dense(&qp, n));
        let mut rhs = DVector::zeros(n + m);
        rhs.rows_mut(0, n).copy_from(&(-DVector::from_vec(qp.q.clone())));
        for (r, (row, b)) in qp.eq.iter().enumerate() {
            for &(j, v) in row {
                k[(n + r, j)] = v;
                k[(j, n + r)] = v;
            }
            rhs[n + r] = *b;
        }
        let want = k.lu().solve(&rhs).unwrap();
        let got = smooth(&p).unwrap().position;
        assert_eq!(got[0].len(), 2);
        for (i, v) in got.concat().iter().enumerate() {
            assert!((v - want[i]).abs() < 1e-6, "x[{i}] {v} vs {}", want[i]);
        }
        assert!((got[0][0] - 0.1).abs() < 1e-8 && (got[1][1] - got[0][1]).abs() < 1e-8);
    }

    #[test]
    fn active_bounds_meet_the_kkt_conditions() {
        let (target, cov) = zigzag(40);
        let p =
            Problem { max_speed: Some(0.5), workspace: Some((&[0.0, 0.0], &[1.0, 0.02])), ..problem(&target, &cov) };
        let qp = build(&p).unwrap();
        let n = 80;
        let sol = solve_qp(&qp, n).unwrap();
        let x = DVector::from_vec(sol.x.clone());
        // Stationarity: P x + q + Aᵀ z = 0.
        let mut grad = dense(&qp, n) * &x + DVector::from_vec(qp.q.clone());
        let mut active = 0;
        for (r, (row, b)) in qp.eq.iter().chain(&qp.ineq).enumerate() {
            for &(j, v) in row {
                grad[j] += v * sol.z[r];
            }
            if r >= qp.eq.len() {
                let ax: f64 = row.iter().map(|&(j, v)| v * x[j]).sum();
                assert!(ax <= b + 1e-7, "row {r} violated: {ax} > {b}");
                assert!(sol.z[r] >= -1e-9, "dual {r} negative");
                // Complementary slackness.
                assert!((sol.z[r] * (b - ax)).abs() < 1e-5, "row {r}: z {} slack {}", sol.z[r], b - ax);
                if sol.z[r] > 1e-6 {
                    active += 1;
                }
            }
        }
        let scale = qp.q.iter().map(|v| v.abs()).fold(1.0, f64::max);
        assert!(grad.amax() / scale < 1e-6, "stationarity residual {}", grad.amax());
        assert!(active > 0, "the workspace bound is active on the zigzag's peaks");
        let y_max = sol.x.chunks(2).map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
        assert!(y_max <= 0.02 + 1e-7);
    }

    #[test]
    fn contradictory_bounds_are_infeasible_and_bad_covariances_named() {
        let (target, cov) = zigzag(20);
        let (s, g) = ([0.0, 0.0], [5.0, 0.0]);
        let p = Problem { start: Some(&s), goal: Some(&g), max_speed: Some(0.1), ..problem(&target, &cov) };
        assert_eq!(smooth(&p).unwrap_err(), SmoothError::Infeasible);
        let mut bad = cov.clone();
        bad[3] = vec![vec![1.0, 2.0], vec![2.0, 1.0]];
        assert_eq!(smooth(&problem(&target, &bad)).unwrap_err(), SmoothError::Covariance(3));
    }

    /// A straight path at height 0.1 from x = 0 to 1, through a bar standing at x = 0.5 from the ground to 0.3.
    type Path = Vec<Vec<f64>>;

    fn through_a_bar() -> (Path, Vec<Path>, KeepOut) {
        let t = 101;
        let target: Vec<Vec<f64>> = (0..t).map(|i| vec![i as f64 / (t - 1) as f64, 0.1]).collect();
        let cov = vec![vec![vec![1e-3, 0.0], vec![0.0, 1e-3]]; t];
        let bar = KeepOut { top: vec![vec![0.5, 0.3]; t], base: vec![0.5, 0.0], radius: 0.025 };
        (target, cov, bar)
    }

    #[test]
    fn a_path_through_a_bar_goes_over_it_and_keeps_the_radius_at_every_step() {
        let (target, cov, bar) = through_a_bar();
        let (s, g) = ([0.0, 0.1], [1.0, 0.1]);
        let keep_out = [bar.clone()];
        let p = Problem { start: Some(&s), goal: Some(&g), keep_out: &keep_out, ..problem(&target, &cov) };
        let out = smooth(&p).unwrap().position;
        let closest = out.iter().map(|x| segment_nearest(x, &bar.top[0], &bar.base).0).fold(f64::INFINITY, f64::min);
        assert!(closest >= bar.radius - 1e-7, "a step comes within {closest} of the bar");
        // Over the top, not through the bar: no segment between steps meets the bar's line from (0.5, 0) to (0.5, 0.3).
        let crossing = out.windows(2).find(|w| w[0][0] <= 0.5 && w[1][0] > 0.5).expect("the path crosses x = 0.5");
        let (a, b) = (&crossing[0], &crossing[1]);
        let y_at_bar = a[1] + (b[1] - a[1]) * (0.5 - a[0]) / (b[0] - a[0]);
        assert!(y_at_bar > 0.3, "{crossing:?}");
        // The ends stay where they were pinned.
        assert!((out[0][1] - 0.1).abs() < 1e-8 && (out[100][0] - 1.0).abs() < 1e-8);
    }

    #[test]
    fn a_bar_far_from_the_path_changes_nothing() {
        let (target, cov, mut bar) = through_a_bar();
        bar.top = vec![vec![0.5, -0.5]; target.len()];
        bar.base = vec![0.5, -1.0];
        let keep_out = [bar];
        let free = smooth(&problem(&target, &cov)).unwrap().position;
        let kept = smooth(&Problem { keep_out: &keep_out, ..problem(&target, &cov) }).unwrap().position;
        let diff = free.iter().flatten().zip(kept.iter().flatten()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn a_bar_that_does_not_fit_the_trajectory_is_named() {
        let (target, cov, bar) = through_a_bar();
        let short = KeepOut { top: bar.top[..3].to_vec(), ..bar.clone() };
        let nan = KeepOut { radius: f64::NAN, ..bar.clone() };
        for (keep_out, index) in [(vec![short], 0), (vec![bar, nan], 1)] {
            let p = Problem { keep_out: &keep_out, ..problem(&target, &cov) };
            assert_eq!(smooth(&p).unwrap_err(), SmoothError::KeepOut(index));
        }
    }

    #[test]
    fn the_nearest_point_of_a_segment() {
        assert_eq!(segment_nearest(&[0.0, 1.0], &[-1.0, 0.0], &[1.0, 0.0]), (1.0, vec![0.0, 0.0]));
        assert_eq!(segment_nearest(&[4.0, 4.0], &[-1.0, 0.0], &[1.0, 0.0]), (5.0, vec![1.0, 0.0]));
        assert_eq!(segment_nearest(&[3.0, 0.0], &[1.0, 0.0], &[1.0, 0.0]), (2.0, vec![1.0, 0.0]));
    }
}
