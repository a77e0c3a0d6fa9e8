//! Task-parameterized GMM (Calinon 2016, "A tutorial on task-parameterized movement learning and retrieval",
//! Intelligent Service Robotics 9(1):1–29): one mixture over time and every frame's coordinates at once, so that
//! component k describes the same phase of the motion in every frame, and a reproduction that takes the product of
//! the frames **per component**, then regresses on time (the 2007 structure regresses each frame alone, then takes
//! the product per time step).
//!
//! Layout of the coupled model: dimension 0 is time, frame h's `d` coordinates are dimensions `1 + h·d ..
//! 1 + (h+1)·d`, frames in the constraints' order.
//!
//! Reproduction for new frame poses (o_h, R_h). Component k has the time marginal N(μ_t, σ_t²), shared by every
//! frame, and in frame h the conditional y_h | t = N(μ_h + g_h (t − μ_t), S_h) with g_h = Σ_ht / σ_t² and
//! S_h = Σ_hh − Σ_ht Σ_th / σ_t². In the world that is x | t = N(m_h + r_h (t − μ_t), C_h) with m_h = o_h + R_h μ_h,
//! r_h = R_h g_h, C_h = R_h S_h R_hᵀ. The product over frames is again linear in t:
//! x | t = N(μ_x + G (t − μ_t), Σ_x), Σ_x = (Σ_h C_h⁻¹)⁻¹, μ_x = Σ_x Σ_h C_h⁻¹ m_h, G = Σ_x Σ_h C_h⁻¹ r_h, so the
//! component in the world is the joint Gaussian over (t, x) with mean (μ_t, μ_x) and covariance
//! [[σ_t², σ_t² Gᵀ], [σ_t² G, Σ_x + σ_t² G Gᵀ]], and the reproduction is ordinary GMR on time over these K world
//! components with the priors π_k. Time enters once: taking the product of the full (t, y_h) Gaussians instead
//! would count each component's time marginal once per frame and narrow its activation by √(frames).
//! With one frame this is the 2007 reproduction exactly.

use crate::algo::frames::WorldFromObject;
use crate::algo::gaussian::product_of_gaussians;
use crate::algo::gmm::GmmModel;
use crate::algo::gmr::{CovarianceConvention, GmrRegressor};
use crate::types::Rows;
use nalgebra::{DMatrix, DVector};

/// Every frame's coordinates side by side, per demo and sample: `frames[h][demo][sample]` (each `d` numbers) into
/// `out[demo][sample]` (`frames.len() · d` numbers). The frames must have the same demos and samples.
pub fn stack(frames: &[&[Rows]]) -> Vec<Rows> {
    let Some(first) = frames.first() else { return Vec::new() };
    (0..first.len())
        .map(|d| {
            (0..first[d].len())
                .map(|s| frames.iter().flat_map(|f| f[d][s].iter().copied()).collect::<Vec<f64>>())
                .collect()
        })
        .collect()
}

/// Frame `h`'s marginal of the coupled model: a mixture over (time, that frame's `dims` coordinates), with the
/// same priors.
pub fn marginal(model: &GmmModel, h: usize, dims: usize) -> GmmModel {
    let idx: Vec<usize> = std::iter::once(0).chain((1 + h * dims)..=((h + 1) * dims)).collect();
    GmmModel {
        priors: model.priors.clone(),
        means: model.means.iter().map(|m| idx.iter().map(|&i| m[i]).collect()).collect(),
        covariances: model
            .covariances
            .iter()
            .map(|c| idx.iter().map(|&i| idx.iter().map(|&j| c[i][j]).collect()).collect())
            .collect(),
    }
}

/// The coupled model placed in the world for one set of frame poses (`poses[h]`, `dims`-D): K components over
/// (time, world position), ready for GMR on time. Fails, naming the component, where a product is undefined.
pub fn world_model(model: &GmmModel, dims: usize, poses: &[WorldFromObject]) -> Result<GmmModel, String> {
    let frames = poses.len();
    if model.dim() != 1 + frames * dims {
        return Err(format!(
            "the coupled model has {} dimensions; {frames} frames of {dims} coordinates and time need {}",
            model.dim(),
            1 + frames * dims
        ));
    }
    let mut means = Vec::with_capacity(model.n_components());
    let mut covariances = Vec::with_capacity(model.n_components());
    for k in 0..model.n_components() {
        let (mu, sigma) = (model.mean(k), model.covariance(k));
        let (mu_t, var_t) = (mu[0], sigma[(0, 0)]);
        if !(var_t > 0.0) {
            return Err(format!("component {k}: time variance {var_t} is not positive"));
        }
        let mut at_mean = Vec::with_capacity(frames);
        let mut slopes = Vec::with_capacity(frames);
        for (h, pose) in poses.iter().enumerate() {
            let i0 = 1 + h * dims;
            let cross = sigma.view((i0, 0), (dims, 1)).into_owned();
            let gain = &cross / var_t;
            let conditional = sigma.view((i0, i0), (dims, dims)) - &cross * cross.transpose() / var_t;
            let r = pose.rotation_matrix(dims);
            let c = &r * conditional * r.transpose();
            let y = DVector::from_iterator(dims, (0..dims).map(|i| mu[i0 + i]));
            at_mean.push((pose.point_to_world(&y), c.clone()));
            slopes.push((DVector::from_iterator(dims, (&r * gain).iter().copied()), c));
        }
        let (mu_x, sigma_x) = product_of_gaussians(&at_mean).map_err(|e| format!("component {k}: {e}"))?;
        // The same precision weights applied to the slopes: G = Σ_x Σ_h C_h⁻¹ r_h.
        let (g, _) = product_of_gaussians(&slopes).map_err(|e| format!("component {k}: {e}"))?;
        let mut mean = DVector::zeros(1 + dims);
        mean[0] = mu_t;
        mean.rows_mut(1, dims).copy_from(&mu_x);
        let mut cov = DMatrix::zeros(1 + dims, 1 + dims);
        cov[(0, 0)] = var_t;
        let tg = &g * var_t;
        cov.view_mut((1, 0), (dims, 1)).copy_from(&tg);
        cov.view_mut((0, 1), (1, dims)).copy_from(&tg.transpose());
        cov.view_mut((1, 1), (dims, dims)).copy_from(&(sigma_x + &tg * g.transpose()));
        means.push(mean);
        covariances.push(cov);
    }
    GmmModel::from_parts(model.priors.clone(), &means, &covariances).map_err(|e| e.to_string())
}

/// Per step a mean, and a covariance as rows.
pub type Path = (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>);

/// The reproduction at `times` for frame poses `pose(h, i)` (frame h at step i): GMR on time over the coupled model
/// placed in the world, rebuilt only where some pose changes (an object that moves). Per step the mean and the
/// covariance (row-major rows); fails naming the first step of a pose set whose product is undefined.
pub fn reproduce(
    model: &GmmModel,
    dims: usize,
    frames: usize,
    times: &[f64],
    pose: &dyn Fn(usize, usize) -> WorldFromObject,
    convention: CovarianceConvention,
) -> Result<Path, (usize, String)> {
    let outputs: Vec<usize> = (1..=dims).collect();
    let (mut means, mut covariances) = (Vec::with_capacity(times.len()), Vec::with_capacity(times.len()));
    let mut i = 0;
    while i < times.len() {
        let poses: Vec<WorldFromObject> = (0..frames).map(|h| pose(h, i)).collect();
        let mut end = i + 1;
        while end < times.len() && (0..frames).all(|h| pose(h, end) == poses[h]) {
            end += 1;
        }
        let world = world_model(model, dims, &poses).map_err(|e| (i, e))?;
        let queries = DMatrix::from_column_slice(end - i, 1, &times[i..end]);
        let batch = GmrRegressor::new(&world, &[0], &outputs)
            .and_then(|r| r.predict_batch(&queries, convention))
            .map_err(|e| (i, e.to_string()))?;
        let (m, c) = batch.to_rows();
        means.extend(m);
        covariances.extend(c);
        i = end;
    }
    Ok((means, covariances))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::frames::Rotation;
    use crate::algo::gaussian::condition;

    fn pose(o: [f64; 2], angle: f64) -> WorldFromObject {
        WorldFromObject { origin: o.to_vec(), rotation: Rotation::Planar(angle) }
    }

    /// A random symmetric positive definite matrix (A Aᵀ + n I) from a fixed pseudo-random sequence.
    fn spd(n: usize, seed: u64) -> DMatrix<f64> {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let a = DMatrix::from_fn(n, n, |_, _| next());
        &a * a.transpose() + DMatrix::identity(n, n) * 0.2
    }

    fn model(k: usize, dim: usize) -> GmmModel {
        let means: Vec<DVector<f64>> = (0..k)
            .map(|c| DVector::from_fn(dim, |i, _| if i == 0 { c as f64 } else { 0.1 * (i + c) as f64 }))
            .collect();
        let covs: Vec<DMatrix<f64>> = (0..k).map(|c| spd(dim, 7 + c as u64)).collect();
        GmmModel::from_parts(vec![1.0 / k as f64; k], &means, &covs).unwrap()
    }

    #[test]
    fn stacking_puts_frames_side_by_side() {
        let a = vec![Rows::from(vec![vec![1.0, 2.0], vec![3.0, 4.0]])];
        let b = vec![Rows::from(vec![vec![5.0, 6.0], vec![7.0, 8.0]])];
        assert_eq!(stack(&[&a, &b]), [[[1.0, 2.0, 5.0, 6.0], [3.0, 4.0, 7.0, 8.0]]]);
        let m = model(2, 5);
        let second = marginal(&m, 1, 2);
        assert_eq!(second.means[1], vec![m.means[1][0], m.means[1][3], m.means[1][4]]);
        assert_eq!(second.covariances[0][1][2], m.covariances[0][3][4]);
    }

    #[test]
    fn one_frame_is_the_frame_model_placed_in_the_world() {
        // With one frame the world model is the frame's joint Gaussian mapped by x = o + R y (time unchanged).
        let m = model(3, 3);
        let p = pose([0.4, -0.2], 0.7);
        let w = world_model(&m, 2, std::slice::from_ref(&p)).unwrap();
        let r = p.rotation_matrix(2);
        for k in 0..3 {
            let mut a = DMatrix::identity(3, 3);
            a.view_mut((1, 1), (2, 2)).copy_from(&r);
            let mut b = DVector::zeros(3);
            b.rows_mut(1, 2).copy_from(&DVector::from_column_slice(&p.origin));
            let mean = &a * m.mean(k) + b;
            let cov = &a * m.covariance(k) * a.transpose();
            assert!((w.mean(k) - mean).amax() < 1e-12, "component {k} mean");
            assert!((w.covariance(k) - cov).amax() < 1e-12, "component {k} covariance");
        }
    }

    #[test]
    fn each_component_is_the_product_of_the_frames_conditionals_at_every_time() {
        // Conditioning the world component on t must give, at any t, the product over frames of each frame's own
        // conditional y_h | t mapped to the world: checked at three times against `condition` and a direct product.
        let m = model(2, 5);
        let poses = [pose([0.1, 0.2], 0.3), pose([0.8, 0.5], -1.1)];
        let w = world_model(&m, 2, &poses).unwrap();
        for k in 0..2 {
            for t in [-0.5, 0.3, 1.7] {
                let tv = DVector::from_element(1, t);
                let (got_mean, got_cov) = condition(&w.mean(k), &w.covariance(k), &[0], &[1, 2], &tv).unwrap();
                let factors: Vec<(DVector<f64>, DMatrix<f64>)> = poses
                    .iter()
                    .enumerate()
                    .map(|(h, p)| {
                        let f = marginal(&m, h, 2);
                        let (y, s) = condition(&f.mean(k), &f.covariance(k), &[0], &[1, 2], &tv).unwrap();
                        (p.point_to_world(&y), p.covariance_to_world(&s))
                    })
                    .collect();
                let (want_mean, want_cov) = product_of_gaussians(&factors).unwrap();
                assert!((got_mean - want_mean).amax() < 1e-10, "k {k}, t {t}: mean");
                assert!((got_cov - want_cov).amax() < 1e-10, "k {k}, t {t}: covariance");
            }
        }
    }

    #[test]
    fn the_time_marginal_is_counted_once() {
        // GMR weights on time come from each component's own time marginal, not narrowed by the number of frames.
        let m = model(3, 7);
        let poses = [pose([0.0, 0.0], 0.0), pose([1.0, 0.0], 0.5), pose([0.0, 1.0], -0.5)];
        let w = world_model(&m, 2, &poses).unwrap();
        for k in 0..3 {
            assert_eq!(w.means[k][0], m.means[k][0]);
            assert_eq!(w.covariances[k][0][0], m.covariances[k][0][0]);
        }
        let reg = GmrRegressor::new(&w, &[0], &[1, 2]).unwrap();
        let (x, s) = reg.predict(&DVector::from_element(1, 1.0), CovarianceConvention::TotalCovariance).unwrap();
        assert!(x.iter().all(|v| v.is_finite()) && s.symmetric_eigenvalues().min() > 0.0);
    }

    #[test]
    fn a_model_of_the_wrong_size_is_refused() {
        let m = model(2, 5);
        let e = world_model(&m, 2, &[pose([0.0, 0.0], 0.0)]).unwrap_err();
        assert!(e.contains("5 dimensions") && e.contains("need 3"), "{e}");
    }
}
