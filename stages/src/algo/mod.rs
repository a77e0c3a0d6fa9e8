//! Numerical algorithms as free functions over explicit inputs. Pure: no IO, no params parsing.

pub mod control_points;
pub mod dtw;
pub mod frames;
pub mod gait;
pub mod gaussian;
pub mod gmm;
pub mod gmr;
pub mod ik;
pub mod keyframes;
pub mod kmeans;
pub mod pca;
pub mod pso;
pub mod reproduce;
pub mod robot;
pub mod robot_log;
pub mod robot_text;
pub mod ros;
pub mod ros_json;
pub mod select;
#[cfg(feature = "sim")]
pub mod sim;
pub mod smooth;
pub mod synth;
pub mod tpgmm;

/// Whether a number is exactly zero: serde's `skip_serializing_if` for fields that were added later with a zero
/// default, so artifacts written without them keep their bytes.
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
pub(crate) fn is_zero(v: &f64) -> bool {
    *v == 0.0
}
