//! Artifact types that flow between stages, with their port type names. Plain data: no IO, no algorithm.

use serde::{Deserialize, Serialize};

/// Port type name of [`Demos`].
pub const DEMOS: &str = "Demos";
/// Port type name of [`AlignReport`].
pub const ALIGN_REPORT: &str = "AlignReport";

/// A set of demonstrations that share one column layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Demos {
    /// Spatial dimension of the end effector and the objects (2 or 3).
    pub dims: usize,
    /// Names of the joint columns (without the `j.` prefix), the same for every demo.
    pub joint_names: Vec<String>,
    /// Object names, the same for every demo, in column order.
    pub object_names: Vec<String>,
    /// Orientation columns present: `none`, `angle` (2-D, radians) or `quaternion` (3-D, w x y z).
    pub orientation: Orientation,
    pub demos: Vec<Demo>,
}

/// How orientation is written for the end effector and for objects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    #[default]
    None,
    /// One angle in radians per sample (2-D), columns `theta` and `<object>.theta`.
    Angle,
    /// A unit quaternion w, x, y, z per sample (3-D), columns `qw qx qy qz` and `<object>.qw …`.
    Quaternion,
}

impl Orientation {
    /// Numbers per sample.
    pub fn width(self) -> usize {
        match self {
            Self::None => 0,
            Self::Angle => 1,
            Self::Quaternion => 4,
        }
    }
}

/// One demonstration, sample-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Demo {
    /// Where it came from (file path relative to the experiment, or a generated name).
    pub name: String,
    /// Time of each sample in seconds, strictly increasing.
    pub time_secs: Vec<f64>,
    /// End-effector position per sample (`dims` numbers).
    pub ee: Vec<Vec<f64>>,
    /// End-effector orientation per sample (empty when the layout has none).
    pub ee_orientation: Vec<Vec<f64>>,
    /// Joint angles in radians per sample (`joint_names.len()` numbers).
    pub joints: Vec<Vec<f64>>,
    /// Per object (in `object_names` order): its position per sample.
    pub objects: Vec<Vec<Vec<f64>>>,
    /// Per object: its orientation per sample (empty when the layout has none).
    pub object_orientations: Vec<Vec<Vec<f64>>>,
}

impl Demo {
    pub fn len(&self) -> usize {
        self.time_secs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_secs.is_empty()
    }

    /// Duration in seconds.
    pub fn duration_secs(&self) -> f64 {
        match (self.time_secs.first(), self.time_secs.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }
}

/// What `align` did to each demo.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlignReport {
    pub method: String,
    /// Index of the reference demo (DTW) in the input order.
    pub reference: Option<usize>,
    pub samples: usize,
    /// Per demo: name, original sample count, DTW cost against the reference (0 for resampling).
    pub demos: Vec<AlignedDemo>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlignedDemo {
    pub name: String,
    pub original_samples: usize,
    pub duration_secs: f64,
    pub dtw_cost: f64,
}
