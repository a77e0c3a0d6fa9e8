//! Object frames: where an object is and how it is turned, as the transform from the object's coordinates to the
//! world's, x_world = o + R x_object (and back, x_object = Rᵀ(x_world − o)). 2-D rotations are an angle
//! (counter-clockwise, radians), 3-D rotations a unit quaternion `[w, x, y, z]`. The names say which way a
//! transform maps (`world_from_object`), ready for kinematic chains.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Quaternion, UnitQuaternion, Vector2, Vector3};

/// How an object frame is turned relative to the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rotation {
    Identity,
    /// A 2-D rotation by this angle (radians, counter-clockwise).
    Planar(f64),
    /// A 3-D rotation by this unit quaternion `[w, x, y, z]`.
    Spatial([f64; 4]),
}

/// The pose of an object frame: maps object coordinates to world coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldFromObject {
    /// The frame's origin in the world.
    pub origin: Vec<f64>,
    pub rotation: Rotation,
}

impl WorldFromObject {
    /// The rotation as a `dims × dims` matrix (identity where the rotation does not apply to `dims`).
    pub fn rotation_matrix(&self, dims: usize) -> DMatrix<f64> {
        match (dims, self.rotation) {
            (3, Rotation::Spatial(q)) => {
                let r = rotation_3d(&q);
                DMatrix::from_fn(3, 3, |a, b| r[(a, b)])
            }
            (2, Rotation::Planar(angle)) => {
                let r = rotation_2d(angle);
                DMatrix::from_fn(2, 2, |a, b| r[(a, b)])
            }
            _ => DMatrix::identity(dims, dims),
        }
    }

    /// A point given in the object's frame, in the world: o + R y.
    pub fn point_to_world(&self, y: &DVector<f64>) -> DVector<f64> {
        let r = self.rotation_matrix(y.len());
        DVector::from_column_slice(&self.origin) + &r * y
    }

    /// A covariance given in the object's frame, in the world: R Σ Rᵀ.
    pub fn covariance_to_world(&self, s: &DMatrix<f64>) -> DMatrix<f64> {
        let r = self.rotation_matrix(s.nrows());
        &r * s * r.transpose()
    }

    /// The frame's x axis in the world (R e₁), or `None` when the frame is not turned.
    pub fn x_axis(&self) -> Option<Vec<f64>> {
        let turned = match self.rotation {
            Rotation::Identity => false,
            Rotation::Planar(angle) => angle != 0.0,
            Rotation::Spatial(q) => q != [1.0, 0.0, 0.0, 0.0],
        };
        if !turned {
            return None;
        }
        let dims = self.origin.len();
        let r = self.rotation_matrix(dims);
        Some((0..dims).map(|i| r[(i, 0)]).collect())
    }

    /// A world point in the object's frame: Rᵀ(x − o).
    pub fn point_to_object(&self, x: &[f64]) -> Vec<f64> {
        let diff: Vec<f64> = x.iter().zip(&self.origin).map(|(a, b)| a - b).collect();
        match self.rotation {
            Rotation::Planar(angle) if diff.len() >= 2 => {
                (rotation_2d(angle).transpose() * Vector2::new(diff[0], diff[1])).as_slice().to_vec()
            }
            Rotation::Spatial(q) if diff.len() >= 3 => {
                (rotation_3d(&q).transpose() * Vector3::new(diff[0], diff[1], diff[2])).as_slice().to_vec()
            }
            _ => diff,
        }
    }
}

/// Rotation by `angle` radians (counter-clockwise).
pub fn rotation_2d(angle: f64) -> Matrix2<f64> {
    let (s, c) = angle.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// Rotation of a unit quaternion (w, x, y, z).
pub fn rotation_3d(q: &[f64]) -> Matrix3<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix().into_inner()
}

/// An axis-aligned box (a sampling region, an obstacle), in a frame's coordinates.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Aabb {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Aabb {
    /// Finite corners with `min` ≤ `max` on every axis.
    pub fn is_valid(&self) -> bool {
        (0..3).all(|i| self.min[i].is_finite() && self.max[i].is_finite() && self.min[i] <= self.max[i])
    }

    /// Distance from `p` to the box; inside, minus the distance to the nearest face.
    pub fn signed_distance(&self, p: &[f64]) -> f64 {
        let outside: f64 = (0..3).map(|i| (self.min[i] - p[i]).max(p[i] - self.max[i]).max(0.0).powi(2)).sum();
        if outside > 0.0 {
            return outside.sqrt();
        }
        -(0..3).map(|i| (p[i] - self.min[i]).min(self.max[i] - p[i])).fold(f64::INFINITY, f64::min)
    }

    /// Distance from `p` to the box (0 inside).
    pub fn distance(&self, p: &[f64]) -> f64 {
        self.signed_distance(p).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn to_object_and_back_are_inverse_in_2d_and_3d() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for pose in [
            WorldFromObject { origin: vec![1.0, 2.0], rotation: Rotation::Planar(0.7) },
            WorldFromObject { origin: vec![1.0, 2.0, 3.0], rotation: Rotation::Spatial([h, 0.0, h, 0.0]) },
            WorldFromObject { origin: vec![1.0, 2.0], rotation: Rotation::Identity },
        ] {
            let x: Vec<f64> = (0..pose.origin.len()).map(|i| 0.3 * i as f64 - 0.5).collect();
            let y = pose.point_to_object(&x);
            let back = pose.point_to_world(&DVector::from_column_slice(&y));
            for (a, b) in back.iter().zip(&x) {
                assert!((a - b).abs() < 1e-12, "{back} vs {x:?}");
            }
        }
    }

    #[test]
    fn a_quarter_turn_by_hand() {
        // Object at (1, 1) turned 90°: its own x axis points along the world's y.
        let pose = WorldFromObject { origin: vec![1.0, 1.0], rotation: Rotation::Planar(std::f64::consts::FRAC_PI_2) };
        let w = pose.point_to_world(&DVector::from_vec(vec![1.0, 0.0]));
        assert!((w[0] - 1.0).abs() < 1e-15 && (w[1] - 2.0).abs() < 1e-15);
        let s = pose.covariance_to_world(&DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 1.0]));
        assert!((s[(0, 0)] - 1.0).abs() < 1e-12 && (s[(1, 1)] - 4.0).abs() < 1e-12);
        // A 2-D angle does not apply to 3-D data, nor a quaternion to 2-D.
        assert_eq!(pose.rotation_matrix(3), DMatrix::identity(3, 3));
    }
}
