//! Tests of GMM fitting: recovery, monotone EM, determinism, closed forms, every error.

use super::em::{Start, run_em, run_start, run_start_body, state_from_labels, state_from_one_hot, time_bin_labels};
use super::kernels::{
    EWork, EXP_WIDTH, e_step, e_step_dyn, exp_nonpositive, exp_nonpositive_lanes, scatter_dyn, scatter_fixed,
};
use super::*;
use crate::algo::gaussian;
use rand::RngExt;

/// Standard normal draw by Box–Muller.
fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Samples from a 2-D mixture given weights, means and Cholesky factors [l11, l21, l22].
fn sample_mixture(
    n: usize,
    weights: &[f64],
    means: &[[f64; 2]],
    chol: &[[f64; 3]],
    seed: u64,
) -> (DMatrix<f64>, Vec<usize>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut data = DMatrix::zeros(n, 2);
    let mut labels = Vec::with_capacity(n);
    for i in 0..n {
        let u: f64 = rng.random();
        let mut c = 0;
        let mut acc = weights[0];
        while u >= acc && c + 1 < weights.len() {
            c += 1;
            acc += weights[c];
        }
        let (z1, z2) = (normal(&mut rng), normal(&mut rng));
        let l = chol[c];
        data[(i, 0)] = means[c][0] + l[0] * z1;
        data[(i, 1)] = means[c][1] + l[1] * z1 + l[2] * z2;
        labels.push(c);
    }
    (data, labels)
}

/// Demonstration-like (t, x, y) data: `demos` noisy copies of a smooth path.
fn trajectories(demos: usize, per_demo: usize, seed: u64) -> DMatrix<f64> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let n = demos * per_demo;
    let mut data = DMatrix::zeros(n, 3);
    for dmo in 0..demos {
        let offset = 0.05 * normal(&mut rng);
        for j in 0..per_demo {
            let t = j as f64 / (per_demo - 1) as f64;
            let r = dmo * per_demo + j;
            data[(r, 0)] = t;
            data[(r, 1)] = (std::f64::consts::TAU * t).sin() + offset + 0.02 * normal(&mut rng);
            data[(r, 2)] = (std::f64::consts::PI * t).cos() + 0.02 * normal(&mut rng);
        }
    }
    data
}

fn model_bits(m: &GmmModel) -> Vec<u64> {
    m.priors
        .iter()
        .chain(m.means.iter().flatten())
        .chain(m.covariances.iter().flatten().flatten())
        .map(|v| v.to_bits())
        .collect()
}

fn ring(n: usize, seed: u64) -> DMatrix<f64> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    DMatrix::from_fn(n, 2, |r, c| {
        let a = std::f64::consts::TAU * r as f64 / n as f64;
        let v = if c == 0 { a.cos() } else { a.sin() };
        v + 0.05 * normal(&mut rng)
    })
}

#[test]
fn recovers_well_separated_mixture() {
    let weights = [0.3, 0.7];
    let means = [[0.0, 0.0], [8.0, 4.0]];
    // Σ1 = [[1, .3], [.3, .5]], Σ2 = [[.6, −.2], [−.2, 1.2]] via Cholesky factors.
    let chol = |a: f64, b: f64, c: f64| {
        let l11 = a.sqrt();
        let l21 = b / l11;
        [l11, l21, (c - l21 * l21).sqrt()]
    };
    let chols = [chol(1.0, 0.3, 0.5), chol(0.6, -0.2, 1.2)];
    let (data, _) = sample_mixture(4000, &weights, &means, &chols, 42);
    let (model, report) = fit_gmm(&data, &GmmFitParams::new(2), 7).unwrap();
    assert!(report.converged);
    let (a, b) = if model.means[0][0] < model.means[1][0] { (0, 1) } else { (1, 0) };
    let truth_cov = [[1.0, 0.3, 0.5], [0.6, -0.2, 1.2]];
    for (fit, truth) in [(a, 0usize), (b, 1)] {
        assert!((model.priors[fit] - weights[truth]).abs() < 0.03);
        for (j, (m, t)) in model.means[fit].iter().zip(&means[truth]).enumerate() {
            assert!((m - t).abs() < 0.1, "mean {fit} {j}");
        }
        let c = &model.covariances[fit];
        let t = truth_cov[truth];
        assert!((c[0][0] - t[0]).abs() < 0.15);
        assert!((c[0][1] - t[1]).abs() < 0.15);
        assert!((c[1][1] - t[2]).abs() < 0.15);
    }
    model.validate().unwrap();
}

#[test]
fn em_never_lowers_log_likelihood() {
    let chols = [[0.5, 0.0, 0.5], [1.0, 0.5, 0.3], [0.3, -0.1, 0.8]];
    let mixtures = [
        sample_mixture(600, &[0.2, 0.5, 0.3], &[[0.0, 0.0], [2.0, 1.0], [1.0, 3.0]], &chols, 1),
        sample_mixture(300, &[0.5, 0.3, 0.2], &[[0.0, 0.0], [0.5, 0.5], [1.0, 0.0]], &chols, 2),
    ];
    let mut sets: Vec<DMatrix<f64>> = mixtures.into_iter().map(|(d, _)| d).collect();
    sets.push(trajectories(5, 120, 3));
    sets.push(ring(200, 4));
    for (si, data) in sets.iter().enumerate() {
        for (init, k) in [(GmmInit::KMeans, 3), (GmmInit::KMeans, 5), (GmmInit::TimeBins { dim: 0 }, 4)] {
            let mut p = GmmFitParams::new(k);
            p.init = init;
            // Exact EM: the ridge makes each M-step a slightly perturbed maximiser.
            p.reg_covar = 0.0;
            p.tol = 0.0;
            p.max_iter = 60;
            p.restarts = 1;
            let (_, report) = fit_gmm(data, &p, 11).unwrap();
            let h = &report.ll_history;
            assert_eq!(h.len(), report.iterations + 1);
            for w in h.windows(2) {
                assert!(w[1] >= w[0] - 1e-9 * w[0].abs(), "set {si} {init:?} k={k}: {} < {}", w[1], w[0]);
            }
        }
    }
}

#[test]
fn bit_identical_for_same_seed_and_different_across_seeds() {
    let data = ring(300, 9);
    let mut p = GmmFitParams::new(4);
    p.restarts = 1;
    let (m1, r1) = fit_gmm(&data, &p, 5).unwrap();
    let (m2, r2) = fit_gmm(&data, &p, 5).unwrap();
    assert_eq!(model_bits(&m1), model_bits(&m2));
    assert_eq!(r1.log_likelihood.to_bits(), r2.log_likelihood.to_bits());
    assert_eq!(r1.ll_history.len(), r2.ll_history.len());
    let base = model_bits(&m1);
    assert!((6..16).any(|s| model_bits(&fit_gmm(&data, &p, s).unwrap().0) != base));
    // Restarts are deterministic too.
    p.restarts = 3;
    let (a, _) = fit_gmm(&data, &p, 77).unwrap();
    let (b, _) = fit_gmm(&data, &p, 77).unwrap();
    assert_eq!(model_bits(&a), model_bits(&b));
}

#[test]
fn time_bins_init_on_trajectories() {
    let data = trajectories(7, 200, 21);
    let mut p = GmmFitParams::new(5);
    p.init = GmmInit::TimeBins { dim: 0 };
    let (model, report) = fit_gmm(&data, &p, 0).unwrap();
    model.validate().unwrap();
    assert!(report.converged);
    assert_eq!(report.ll_history.len(), report.iterations + 1);
    let mut t: Vec<f64> = model.means.iter().map(|m| m[0]).collect();
    t.sort_by(f64::total_cmp);
    assert!(t[0] < 0.25 && t[4] > 0.75);
}

#[test]
fn report_criteria_and_scores_agree() {
    let data = trajectories(4, 100, 8);
    let (model, report) = fit_gmm(&data, &GmmFitParams::new(3), 1).unwrap();
    let p = 3 * 6 + 3 * 3 + 2;
    assert_eq!(report.n_params, p);
    assert_eq!(n_free_parameters(3, 3), 29);
    let n = data.nrows() as f64;
    let ll = report.log_likelihood;
    assert!((report.bic - (-2.0 * ll + p as f64 * n.ln())).abs() < 1e-9);
    assert!((report.aic - (-2.0 * ll + 2.0 * p as f64)).abs() < 1e-9);
    let total = log_likelihood(&model, &data).unwrap();
    assert!((total - ll).abs() <= 1e-9 * ll.abs().max(1.0), "{total} vs {ll}");
    let per = score_samples(&model, &data).unwrap();
    assert_eq!(per.len(), data.nrows());
    assert!((per.iter().sum::<f64>() - total).abs() < 1e-12 * total.abs().max(1.0));
}

#[test]
fn single_component_scores_match_gaussian_density() {
    let mean = DVector::from_vec(vec![1.0, -1.0]);
    let cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.4, 0.4, 0.7]);
    let model = GmmModel::from_parts(vec![1.0], std::slice::from_ref(&mean), std::slice::from_ref(&cov)).unwrap();
    let data = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 1.0, -1.0, 3.0, 2.5]);
    let s = score_samples(&model, &data).unwrap();
    for (i, v) in s.iter().enumerate() {
        let x = DVector::from_vec(vec![data[(i, 0)], data[(i, 1)]]);
        let e = gaussian::log_density(&x, &mean, &cov).unwrap();
        assert!((v - e).abs() < 1e-12);
    }
}

#[test]
fn model_json_layout_round_trips_through_validate() {
    let model = GmmModel::from_parts(
        vec![0.25, 0.75],
        &[DVector::from_vec(vec![0.0, 1.0]), DVector::from_vec(vec![2.0, 3.0])],
        &[DMatrix::identity(2, 2), DMatrix::from_row_slice(2, 2, &[2.0, 0.1, 0.1, 1.0])],
    )
    .unwrap();
    assert_eq!(model.n_components(), 2);
    assert_eq!(model.dim(), 2);
    assert_eq!(model.mean(1)[1].to_bits(), 3.0_f64.to_bits());
    assert_eq!(model.covariance(1)[(1, 0)].to_bits(), 0.1_f64.to_bits());
    let json = serde_json::to_string(&model).unwrap();
    assert_eq!(
        json,
        r#"{"priors":[0.25,0.75],"means":[[0.0,1.0],[2.0,3.0]],"covariances":[[[1.0,0.0],[0.0,1.0]],[[2.0,0.1],[0.1,1.0]]]}"#
    );
    let back: GmmModel = serde_json::from_str(&json).unwrap();
    back.validate().unwrap();
    assert_eq!(back, model);
    // A fitted model survives the round trip bit for bit.
    let (fitted, report) = fit_gmm(&trajectories(3, 60, 5), &GmmFitParams::new(3), 2).unwrap();
    let back: GmmModel = serde_json::from_str(&serde_json::to_string(&fitted).unwrap()).unwrap();
    assert_eq!(model_bits(&back), model_bits(&fitted));
    let r: FitReport = serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
    assert_eq!(r, report);
    assert!(serde_json::from_str::<GmmModel>(r#"{"priors":[1],"means":[[0]],"covariances":[[[1]]],"x":1}"#).is_err());
}

#[test]
fn zero_variance_with_regularisation_is_a_warning() {
    let mut data = trajectories(3, 50, 2);
    data.column_mut(2).fill(1.0);
    let (model, report) = fit_gmm(&data, &GmmFitParams::new(2), 3).unwrap();
    model.validate().unwrap();
    assert!(report.warnings.iter().any(|w| w.contains("dimension 2")));
}

#[test]
fn error_invalid_parameter() {
    let data = trajectories(2, 50, 1);
    let base = GmmFitParams::new(2);
    let cases = [
        GmmFitParams { components: 0, ..base.clone() },
        GmmFitParams { reg_covar: -1.0, ..base.clone() },
        GmmFitParams { reg_covar: f64::NAN, ..base.clone() },
        GmmFitParams { tol: f64::INFINITY, ..base.clone() },
        GmmFitParams { max_iter: 0, ..base.clone() },
        GmmFitParams { restarts: 0, ..base.clone() },
        GmmFitParams { init: GmmInit::TimeBins { dim: 3 }, ..base.clone() },
    ];
    for p in cases {
        let e = fit_gmm(&data, &p, 0).unwrap_err();
        assert!(matches!(e, GmmError::InvalidParameter { .. }), "{p:?}: {e}");
    }
}

#[test]
fn error_empty_data() {
    let e = fit_gmm(&DMatrix::zeros(10, 0), &GmmFitParams::new(1), 0).unwrap_err();
    assert_eq!(e, GmmError::EmptyData);
}

#[test]
fn error_too_few_samples() {
    let e = fit_gmm(&DMatrix::zeros(2, 2), &GmmFitParams::new(3), 0).unwrap_err();
    assert_eq!(e, GmmError::TooFewSamples { samples: 2, components: 3 });
}

#[test]
fn error_non_finite_data() {
    let mut data = trajectories(2, 20, 1);
    data[(7, 1)] = f64::NAN;
    let e = fit_gmm(&data, &GmmFitParams::new(2), 0).unwrap_err();
    assert_eq!(e, GmmError::NonFiniteData { row: 7, col: 1 });
}

#[test]
fn error_zero_variance() {
    let mut data = trajectories(2, 20, 1);
    data.column_mut(1).fill(0.5);
    let mut p = GmmFitParams::new(2);
    p.reg_covar = 0.0;
    assert_eq!(fit_gmm(&data, &p, 0).unwrap_err(), GmmError::ZeroVariance { dim: 1 });
}

#[test]
fn error_component_collapsed() {
    // Bins of width 10/3: the middle bin receives no sample.
    let data = DMatrix::from_row_slice(4, 1, &[0.0, 0.1, 0.2, 10.0]);
    let mut p = GmmFitParams::new(3);
    p.init = GmmInit::TimeBins { dim: 0 };
    let e = fit_gmm(&data, &p, 0).unwrap_err();
    assert!(matches!(e, GmmError::ComponentCollapsed { component: 1, iteration: 0, .. }), "{e}");
}

#[test]
fn error_covariance_not_positive_definite() {
    // Collinear samples and no ridge: the covariance is exactly singular.
    let data = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0]);
    let mut p = GmmFitParams::new(1);
    p.reg_covar = 0.0;
    let e = fit_gmm(&data, &p, 0).unwrap_err();
    assert_eq!(e, GmmError::CovarianceNotPositiveDefinite { component: 0, iteration: 0 });
}

#[test]
fn error_numerical_failure() {
    // A variance of 1e-300 and a sample 1e200 away: the squared distance overflows.
    let rows = [0.0, 1e200];
    let state = EmState { weights: vec![1.0], means: vec![0.0], covs: vec![1e-300] };
    // With one column, rows and columns are the same buffer.
    let Err(e) = run_em(&rows, 2, 1, 1, &GmmFitParams::new(1), state) else {
        panic!("expected a numerical failure");
    };
    assert_eq!(e, GmmError::NumericalFailure { iteration: 0 });
}

#[test]
fn error_dimension_mismatch() {
    let model = GmmModel::from_parts(vec![1.0], &[DVector::zeros(2)], &[DMatrix::identity(2, 2)]).unwrap();
    let e = log_likelihood(&model, &DMatrix::zeros(3, 3)).unwrap_err();
    assert_eq!(e, GmmError::DimensionMismatch { expected: 2, found: 3 });
}

#[test]
fn error_invalid_model_names_component() {
    let good = GmmModel {
        priors: vec![0.5, 0.5],
        means: vec![vec![0.0, 0.0], vec![1.0, 1.0]],
        covariances: vec![vec![vec![1.0, 0.0], vec![0.0, 1.0]], vec![vec![1.0, 0.2], vec![0.2, 1.0]]],
    };
    good.validate().unwrap();
    let mut not_pd = good.clone();
    not_pd.covariances[1] = vec![vec![1.0, 2.0], vec![2.0, 1.0]];
    let mut asym = good.clone();
    asym.covariances[1][0][1] = 0.5;
    let mut sum = good.clone();
    sum.priors = vec![0.5, 0.6];
    let mut neg = good.clone();
    neg.priors = vec![1.5, -0.5];
    let mut shape = good.clone();
    shape.means[1] = vec![1.0];
    let mut nan = good.clone();
    nan.means[0][1] = f64::NAN;
    for (m, needle) in [
        (not_pd, "component 1: covariance is not positive definite"),
        (asym, "component 1: covariance is not symmetric"),
        (sum, "priors sum to"),
        (neg, "component 1: prior"),
        (shape, "component 1: mean has length 1"),
        (nan, "component 0: mean is not finite"),
    ] {
        match m.validate() {
            Err(GmmError::InvalidModel(msg)) => assert!(msg.contains(needle), "{msg}"),
            other => panic!("expected InvalidModel({needle}), got {other:?}"),
        }
    }
    // Scoring refuses an invalid model instead of producing NaN.
    let mut bad = good;
    bad.priors[0] = f64::NAN;
    assert!(matches!(score_samples(&bad, &DMatrix::zeros(1, 2)), Err(GmmError::InvalidModel(_))));
}

#[test]
fn initial_m_step_on_labels_is_the_one_hot_m_step_bitwise() {
    // Dimensions 1-6 (fixed and run-time kernels), sample counts with and without a tail of fewer than four, labels
    // scattered (not in runs) and negative coordinates (a weight of 0 times them is -0).
    for (d, n) in [(1, 9), (2, 80), (3, 243), (4, 101), (5, 62), (6, 45)] {
        let data = DMatrix::from_fn(n, d, |r, c| ((r * 7 + c * 3) as f64 * 0.37).sin() - 0.2 * c as f64);
        let cols = checked_cols(&data).unwrap().to_vec();
        let k = 3;
        let labels: Vec<usize> = (0..n).map(|i| (i * i + i / 5) % k).collect();
        let a = state_from_labels(&cols, n, d, k, &labels, 1e-6).unwrap();
        let b = state_from_one_hot(&cols, n, d, k, &labels, 1e-6).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.weights), bits(&b.weights), "d = {d}");
        assert_eq!(bits(&a.means), bits(&b.means), "d = {d}");
        assert_eq!(bits(&a.covs), bits(&b.covs), "d = {d}");
    }
    // An empty component is the same error either way.
    let data = DMatrix::from_fn(12, 2, |r, c| (r + c) as f64);
    let cols = checked_cols(&data).unwrap().to_vec();
    let labels = vec![0; 12];
    let e1 = state_from_labels(&cols, 12, 2, 2, &labels, 1e-6).unwrap_err();
    let e2 = state_from_one_hot(&cols, 12, 2, 2, &labels, 1e-6).unwrap_err();
    assert_eq!(e1.to_string(), e2.to_string());
    assert!(matches!(e1, GmmError::ComponentCollapsed { component: 1, iteration: 0, .. }), "{e1}");
}

#[test]
fn fixed_dimension_kernels_match_general_path_bitwise() {
    for (d, n) in [(1, 7), (2, 81), (3, 240), (4, 243)] {
        let data = DMatrix::from_fn(n, d, |r, c| ((r * 7 + c * 3) as f64 * 0.37).sin() + (r as f64) / n as f64);
        let k = 4;
        let rows = to_rows(&data).unwrap();
        let cols = checked_cols(&data).unwrap().to_vec();
        let labels = time_bin_labels(&cols, n, k, 0);
        let state = state_from_labels(&cols, n, d, k, &labels, 1e-6).unwrap();
        let mut prep = Prepared::new(k, d);
        let mut l = vec![0.0; d * d];
        prep.load(&state, k, d, &mut l).unwrap();
        let mut w = EWork::new(n, d);
        let (mut r1, mut r2) = (vec![0.0; n * k], vec![0.0; n * k]);
        let ll1 = e_step(&cols, n, d, k, &prep, &mut r1, &mut w);
        let ll2 = e_step_dyn(&cols, n, d, k, &prep, &mut r2, &mut w);
        assert_eq!(ll1.to_bits(), ll2.to_bits(), "d = {d}");
        assert!(r1.iter().zip(&r2).all(|(a, b)| a.to_bits() == b.to_bits()), "d = {d}");
        let nk: Vec<f64> = r1.chunks_exact(n).map(|r| r.iter().sum()).collect();
        let (mut m1, mut c1) = (vec![0.0; k * d], vec![0.0; k * d * d]);
        let (mut m2, mut c2) = (vec![0.0; k * d], vec![0.0; k * d * d]);
        match d {
            1 => scatter_fixed::<1>(&cols, n, &r1, &nk, &mut m1, &mut c1),
            2 => scatter_fixed::<2>(&cols, n, &r1, &nk, &mut m1, &mut c1),
            3 => scatter_fixed::<3>(&cols, n, &r1, &nk, &mut m1, &mut c1),
            _ => scatter_fixed::<4>(&cols, n, &r1, &nk, &mut m1, &mut c1),
        }
        scatter_dyn(&cols, n, d, &r1, &nk, &mut m2, &mut c2);
        assert!(m1.iter().zip(&m2).all(|(a, b)| a.to_bits() == b.to_bits()), "d = {d}");
        assert!(c1.iter().zip(&c2).all(|(a, b)| a.to_bits() == b.to_bits()), "d = {d}");
        // The lane sums are sums: the scatter agrees with a plain two-pass computation to rounding.
        for c in 0..k {
            let r = &r1[c * n..(c + 1) * n];
            for j in 0..d {
                let mean = (0..n).map(|i| r[i] * rows[i * d + j]).sum::<f64>() / nk[c];
                assert!((mean - m1[c * d + j]).abs() <= 1e-12 * (1.0 + mean.abs()), "d = {d}");
            }
        }
    }
}

#[test]
fn exp_kernel_is_within_two_ulp_of_libm() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let mut worst = 0.0_f64;
    let grid = (0..20_000).map(|i| -708.0 * f64::from(i) / 20_000.0);
    let random = (0..20_000).map(|_| -rng.random::<f64>() * 40.0);
    for x in grid.chain(random).chain([0.0, -1e-300, -0.5 * std::f64::consts::LN_2, -708.0]) {
        let (got, want) = (exp_nonpositive(x), x.exp());
        let ulp = f64::from_bits(want.to_bits() + 1) - want;
        worst = worst.max((got - want).abs() / ulp);
    }
    assert!(worst <= 2.0, "worst error {worst} ulp");
    assert_eq!(exp_nonpositive(0.0).to_bits(), 1.0_f64.to_bits());
    assert_eq!(exp_nonpositive(-708.5), 0.0);
    assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
}

#[test]
fn exp_kernel_side_by_side_gives_the_same_bits() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(6);
    let special = [0.0, -0.0, -1e-300, -0.5 * std::f64::consts::LN_2, -708.0, -708.5, -1e300, f64::NEG_INFINITY];
    let xs: Vec<f64> = special.into_iter().chain((0..20_000).map(|_| -rng.random::<f64>() * 750.0)).collect();
    for chunk in xs.chunks_exact(EXP_WIDTH) {
        let lanes = exp_nonpositive_lanes::<EXP_WIDTH>(chunk.try_into().unwrap());
        for (x, got) in chunk.iter().zip(lanes) {
            assert_eq!(got.to_bits(), exp_nonpositive(*x).to_bits(), "x = {x}");
        }
    }
}

#[test]
fn general_dimension_path_fits_and_is_monotone() {
    // D = 5 runs the run-time-dimension kernels.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
    let data = DMatrix::from_fn(400, 5, |r, c| {
        let centre = if r % 2 == 0 { 0.0 } else { 4.0 };
        centre + (c as f64) * 0.1 + normal(&mut rng)
    });
    let mut p = GmmFitParams::new(2);
    p.reg_covar = 0.0;
    p.tol = 0.0;
    p.max_iter = 40;
    let (model, report) = fit_gmm(&data, &p, 4).unwrap();
    model.validate().unwrap();
    for w in report.ll_history.windows(2) {
        assert!(w[1] >= w[0] - 1e-9 * w[0].abs());
    }
    let mut m0: Vec<f64> = model.means.iter().map(|m| m[0]).collect();
    m0.sort_by(f64::total_cmp);
    assert!(m0[0].abs() < 0.3 && (m0[1] - 4.0).abs() < 0.3, "{m0:?}");
}

#[test]
#[allow(unsafe_code)]
fn every_instruction_set_version_of_the_em_loop_gives_the_same_bits() {
    // `run_start` dispatches on the CPU; `run_start_body` is the baseline copy; each copy this CPU can run is
    // compared, from time-bin labels and from k-means (whose seeding, Lloyd iterations and centres are in the copy).
    for d in [2, 3, 5] {
        let data = DMatrix::from_fn(301, d, |r, c| ((r * 5 + c * 11) as f64 * 0.13).cos() + (r as f64) / 301.0);
        let (n, k) = (data.nrows(), 3);
        let cols = checked_cols(&data).unwrap().to_vec();
        let mut p = GmmFitParams::new(k);
        p.tol = 0.0;
        p.max_iter = 30;
        let bits = |o: &super::em::RunOutcome| {
            let s = &o.state;
            s.means.iter().chain(&s.covs).chain(&s.weights).chain([&o.ll]).map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        for start in [Start::Labels(time_bin_labels(&cols, n, k, 0)), Start::KMeans(11)] {
            let what = format!("d = {d}, {}", if matches!(start, Start::KMeans(_)) { "k-means" } else { "time bins" });
            let base = bits(&run_start_body(&cols, n, d, k, &p, start.clone()).unwrap());
            let same = |o: Result<super::em::RunOutcome, GmmError>, isa: &str| {
                assert_eq!(bits(&o.unwrap()), base, "{isa}, {what}");
            };
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2 (checked above).
                    same(unsafe { super::em::run_start_avx2(&cols, n, d, k, &p, start.clone()) }, "AVX2");
                }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F (checked above).
                    same(unsafe { super::em::run_start_avx512(&cols, n, d, k, &p, start.clone()) }, "AVX-512F");
                }
            }
            same(run_start(&cols, n, d, k, &p, start), "dispatched");
        }
    }
}
