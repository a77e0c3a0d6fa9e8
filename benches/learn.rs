//! Benchmarks of the learning core against the Python peers' workloads: a GMM fit on 1,400 samples of (t, x, y)
//! with K = 5, and GMR at 200 query times. Run with `cargo bench --bench learn`; `benches/peers.py` times
//! scikit-learn and gmr on the same data (written to `target/lfd-bench-gmm.csv`).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector};
use stages::algo::dtw::resample;
use stages::algo::gmm::{GmmFitParams, GmmInit, fit_gmm};
use stages::algo::gmr::{CovarianceConvention, GmrRegressor};
use stages::algo::synth::{MouseParams, mouse_demos};
use std::fmt::Write as _;
use std::hint::black_box;

/// 7 mouse demos resampled to 200 samples each: 1,400 rows of (t, x, y), t normalized to [0, 1].
fn data() -> DMatrix<f64> {
    let demos = mouse_demos(&MouseParams { demos: 7, ..MouseParams::default() }, 42);
    let mut rows = Vec::new();
    for d in &demos {
        let ee: stages::types::Rows = d.ee.iter().collect();
        for (k, p) in resample(&d.time_secs, &ee, 200).iter().enumerate() {
            rows.push([k as f64 / 199.0, p[0], p[1]]);
        }
    }
    let m = DMatrix::from_fn(rows.len(), 3, |r, c| rows[r][c]);
    let mut csv = String::from("t,x,y\n");
    for r in &rows {
        let _ = writeln!(csv, "{},{},{}", r[0], r[1], r[2]);
    }
    let _ = std::fs::create_dir_all("target");
    let _ = std::fs::write("target/lfd-bench-gmm.csv", csv);
    m
}

fn benches(c: &mut Criterion) {
    let x = data();
    // scikit-learn's defaults: k-means init, one start, tol 1e-3 on the mean log-likelihood, 100 iterations, reg 1e-6.
    let sk_like =
        GmmFitParams { components: 5, init: GmmInit::KMeans, reg_covar: 1e-6, tol: 1e-3, max_iter: 100, restarts: 1 };
    c.bench_function("gmm fit 1400x3 K=5 (kmeans, 1 start, tol 1e-3)", |b| {
        b.iter(|| fit_gmm(black_box(&x), &sk_like, 7).expect("fit"));
    });
    let bins = GmmFitParams { init: GmmInit::TimeBins { dim: 0 }, ..sk_like.clone() };
    c.bench_function("gmm fit 1400x3 K=5 (time bins)", |b| b.iter(|| fit_gmm(black_box(&x), &bins, 7).expect("fit")));
    let (model, report) = fit_gmm(&x, &sk_like, 7).expect("fit");
    println!("lfd EM iterations (k-means init): {}, converged: {}", report.iterations, report.converged);
    let queries = DMatrix::from_fn(200, 1, |r, _| r as f64 / 199.0);
    c.bench_function("gmr 200 queries K=5 (build + predict)", |b| {
        b.iter(|| {
            let reg = GmrRegressor::new(black_box(&model), &[0], &[1, 2]).expect("regressor");
            reg.predict_batch(&queries, CovarianceConvention::TotalCovariance).expect("predict")
        });
    });
    let reg = GmrRegressor::new(&model, &[0], &[1, 2]).expect("regressor");
    c.bench_function("gmr 200 queries K=5 (predict only)", |b| {
        b.iter(|| reg.predict_batch(black_box(&queries), CovarianceConvention::TotalCovariance).expect("predict"));
    });
    c.bench_function("gmr 1 query K=5", |b| {
        let q = DVector::from_element(1, 0.5);
        b.iter(|| reg.predict(black_box(&q), CovarianceConvention::TotalCovariance).expect("predict"));
    });
}

/// The smoothing QP at the size of the Nao reach: 200 steps in 3-D (600 variables), speed bounds on every axis.
fn smoothing(c: &mut Criterion) {
    use stages::algo::smooth::{Control, Problem, smooth};
    let target: Vec<Vec<f64>> = (0..200)
        .map(|i| {
            let t = f64::from(i) / 199.0;
            vec![t, (3.0 * t).sin() * 0.2 + if i % 4 == 0 { 0.01 } else { 0.0 }, 0.1 * t * t]
        })
        .collect();
    let cov: Vec<Vec<Vec<f64>>> = (0..200)
        .map(|i| {
            (0..3)
                .map(|a| (0..3).map(|b| if a == b { 1e-4 * (1.0 + f64::from(i % 7)) } else { 0.0 }).collect())
                .collect()
        })
        .collect();
    let start = [0.0, 0.0, 0.0];
    let problem = |max_speed| Problem {
        dt: 0.01,
        target: &target,
        covariance: &cov,
        control_weight: 1e-4,
        control: Control::Acceleration,
        start: Some(&start),
        goal: None,
        rest: true,
        max_speed,
        max_acceleration: None,
        workspace: None,
        keep_out: &[],
    };
    let solved = smooth(&problem(Some(0.6))).expect("solve");
    eprintln!("smooth with speed bounds: {} interior-point iterations", solved.iterations);
    c.bench_function("smooth 200x3 build only (speed bounds)", |b| {
        b.iter(|| stages::algo::smooth::build(black_box(&problem(Some(0.6)))).expect("build"));
    });
    c.bench_function("smooth 200x3 (start, rest)", |b| b.iter(|| smooth(black_box(&problem(None))).expect("solve")));
    c.bench_function("smooth 200x3 (start, rest, speed bounds)", |b| {
        b.iter(|| smooth(black_box(&problem(Some(0.6)))).expect("solve"));
    });
}

/// Forward kinematics and the Jacobian of the Nao's right arm (5 joints), and the `ik` stage's solve of a
/// 200-step reach (one QP per Levenberg–Marquardt iteration, limits as hard constraints).
fn kinematics(c: &mut Criterion) {
    use nalgebra::Vector3;
    let text = std::fs::read_to_string("experiments/robots/nao.urdf").expect("run from the project root");
    let robot = stages::algo::robot::parse_urdf(&text).expect("the Nao parses");
    let arm = robot.chain("torso", "r_gripper", &[("RHand", 0.0)]).expect("the right arm");
    let q = [0.9, -0.4, 1.1, 0.8, 0.2];
    c.bench_function("fk 5-joint arm", |b| b.iter(|| arm.pose(black_box(&q))));
    c.bench_function("fk + jacobian 5-joint arm", |b| {
        b.iter(|| arm.pose_and_jacobian(black_box(&q), &Vector3::zeros()));
    });

    // A reach the arm can follow: the forward kinematics of a smooth joint motion, 200 steps over 4 s.
    let steps = 200;
    let times: Vec<f64> = (0..steps).map(|i| f64::from(i) * 0.02).collect();
    let joints = |t: f64| [1.2 - 0.2 * t, -0.3 - 0.05 * t, 1.0 + 0.1 * t, 0.5 + 0.1 * t, 0.1];
    let mean: Vec<Vec<f64>> =
        times.iter().map(|&t| arm.pose(&joints(t)).translation.vector.as_slice().to_vec()).collect();
    let cov = vec![vec![vec![1e-4, 0.0, 0.0], vec![0.0, 1e-4, 0.0], vec![0.0, 0.0, 1e-4]]; steps as usize];
    let trajectory = stages::types::Reproduction { time_secs: times, mean, covariance: cov, frames: vec![] };
    let q0 = joints(0.0);
    let params: stages::IkParams = serde_json::from_value(serde_json::json!({
        "base": "torso", "tip": "r_gripper", "locked": { "RHand": 0.0 },
        "initial": { "RShoulderPitch": q0[0], "RShoulderRoll": q0[1], "RElbowYaw": q0[2], "RElbowRoll": q0[3], "RWristYaw": q0[4] },
    }))
    .expect("params");
    let solved = stages::solve_ik(&params, &robot, &trajectory).expect("solves");
    let m = &solved.metrics.values;
    eprintln!(
        "ik 200 steps: {} QPs ({} with a bound active, by clarabel), largest task error {:.2e} m, {} limit violations",
        m["qp_solves"], m["qp_solves.bounded"], m["task_error.max"], m["violations"]
    );
    c.bench_function("ik 200 steps 5-joint arm", |b| {
        b.iter(|| stages::solve_ik(&params, &robot, black_box(&trajectory)));
    });
}

criterion_group!(learn, benches, smoothing, kinematics);
criterion_main!(learn);
