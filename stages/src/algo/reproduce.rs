//! Reproduction by combining task-space constraints (Calinon, Guenter & Billard 2007): at each step every frame's
//! regression, a Gaussian in the object's coordinates, is mapped to the world through the object's pose there,
//! and the frames are combined by the product of Gaussians, which weights each by its precision (inverse
//! covariance). Objects may move: the pose is asked per frame and step.

use crate::algo::frames::WorldFromObject;
use crate::algo::gaussian::{GaussianError, product_of_gaussians};
use nalgebra::{DMatrix, DVector};

/// One frame's regression at every step, in the object's coordinates.
pub struct FrameTrack<'a> {
    pub means: &'a [Vec<f64>],
    /// Per step: the covariance, row-major `dims × dims`.
    pub covariances: &'a [Vec<Vec<f64>>],
}

/// The combined trajectory and what each frame predicted.
#[derive(Clone, Debug, PartialEq)]
pub struct Combined {
    pub mean: Vec<Vec<f64>>,
    pub covariance: Vec<Vec<Vec<f64>>>,
    /// Per frame, per step: the frame's own prediction in the world, o + R ŷ.
    pub targets: Vec<Vec<Vec<f64>>>,
    /// Per frame, per step: the frame's origin in the world.
    pub origins: Vec<Vec<Vec<f64>>>,
    /// Per frame, per step: the frame's x axis in the world (`None` where it is not turned).
    pub axes: Vec<Vec<Option<Vec<f64>>>>,
}

/// Combines `frames` over `steps` steps; `pose(h, i)` is frame h's pose at step i. Fails at the first step where
/// the product is undefined (a singular covariance), naming the step.
pub fn combine(
    frames: &[FrameTrack<'_>],
    steps: usize,
    dims: usize,
    pose: &dyn Fn(usize, usize) -> WorldFromObject,
) -> Result<Combined, (usize, GaussianError)> {
    let mut out = place(frames, steps, pose);
    for i in 0..steps {
        let factors: Vec<(DVector<f64>, DMatrix<f64>)> = frames
            .iter()
            .enumerate()
            .map(|(h, f)| {
                let s = DMatrix::from_fn(dims, dims, |a, b| f.covariances[i][a][b]);
                (DVector::from_column_slice(&out.targets[h][i]), pose(h, i).covariance_to_world(&s))
            })
            .collect();
        let (mu, sigma) = product_of_gaussians(&factors).map_err(|e| (i, e))?;
        out.mean.push(mu.as_slice().to_vec());
        out.covariance.push((0..dims).map(|a| (0..dims).map(|b| sigma[(a, b)]).collect()).collect());
    }
    Ok(out)
}

/// What each frame predicts in the world at every step (o + R ŷ), with the frames' origins and axes; `mean` and
/// `covariance` are left empty for the caller's combination.
pub fn place(frames: &[FrameTrack<'_>], steps: usize, pose: &dyn Fn(usize, usize) -> WorldFromObject) -> Combined {
    let mut out = Combined {
        mean: Vec::with_capacity(steps),
        covariance: Vec::with_capacity(steps),
        targets: vec![Vec::with_capacity(steps); frames.len()],
        origins: vec![Vec::with_capacity(steps); frames.len()],
        axes: vec![Vec::with_capacity(steps); frames.len()],
    };
    for i in 0..steps {
        for (h, f) in frames.iter().enumerate() {
            let world_from_object = pose(h, i);
            let target = world_from_object.point_to_world(&DVector::from_column_slice(&f.means[i]));
            out.targets[h].push(target.as_slice().to_vec());
            out.axes[h].push(world_from_object.x_axis());
            out.origins[h].push(world_from_object.origin);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::frames::Rotation;

    #[test]
    fn two_frames_combine_by_precision() {
        // Frame 0 says "at its origin (0, 0)" with variance 1, frame 1 "at its origin (3, 0)" with variance 2:
        // the product's mean is the precision-weighted average, (1·0 + ½·3) / (1 + ½) = 1, variance 1 / 1.5.
        let means = vec![vec![0.0, 0.0]];
        let a = vec![vec![vec![1.0, 0.0], vec![0.0, 1.0]]];
        let b = vec![vec![vec![2.0, 0.0], vec![0.0, 2.0]]];
        let frames = [FrameTrack { means: &means, covariances: &a }, FrameTrack { means: &means, covariances: &b }];
        let origins = [vec![0.0, 0.0], vec![3.0, 0.0]];
        let c = combine(&frames, 1, 2, &|h, _| WorldFromObject {
            origin: origins[h].clone(),
            rotation: Rotation::Identity,
        })
        .unwrap();
        assert!((c.mean[0][0] - 1.0).abs() < 1e-12 && c.mean[0][1].abs() < 1e-12);
        assert!((c.covariance[0][0][0] - 1.0 / 1.5).abs() < 1e-12);
        assert_eq!(c.targets[1][0], vec![3.0, 0.0]);
    }

    #[test]
    fn a_singular_frame_names_the_step() {
        let means = vec![vec![0.0], vec![0.0]];
        let covs = vec![vec![vec![1.0]], vec![vec![0.0]]];
        let frames = [FrameTrack { means: &means, covariances: &covs }];
        let e = combine(&frames, 2, 1, &|_, _| WorldFromObject { origin: vec![0.0], rotation: Rotation::Identity });
        assert_eq!(e.unwrap_err().0, 1);
    }
}
