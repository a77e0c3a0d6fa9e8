//! Artifact types that flow between stages, each declared as an [`pipeline::Artifact`] (its type name, codec
//! and role), and the facts stages attach to them at load time. Plain data: no IO, no algorithm.

use serde::{Deserialize, Serialize};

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
    pub ee: Rows,
    /// End-effector orientation per sample (empty when the layout has none).
    pub ee_orientation: Rows,
    /// Joint angles in radians per sample (`joint_names.len()` numbers).
    pub joints: Rows,
    /// Per object (in `object_names` order): its position per sample.
    pub objects: Vec<Rows>,
    /// Per object: its orientation per sample (empty when the layout has none).
    pub object_orientations: Vec<Rows>,
}

/// Rows of equally many numbers, stored flat (one allocation, 8 bytes a number, so a 10⁷-sample log stays
/// small), indexed and iterated as slices, and written in JSON as a list of lists exactly as `Vec<Vec<f64>>` is.
#[derive(Clone, Debug, Default)]
pub struct Rows {
    width: usize,
    len: usize,
    data: Vec<f64>,
}

/// Equal rows are equal `Rows`: the width of no rows (which their JSON cannot carry) does not count.
impl PartialEq for Rows {
    fn eq(&self, other: &Self) -> bool {
        self.len == other.len && (self.len == 0 || self.width == other.width) && self.data == other.data
    }
}

impl Rows {
    /// No rows yet, each to hold `width` numbers.
    pub fn new(width: usize) -> Self {
        Self { width, len: 0, data: Vec::new() }
    }

    /// `len` rows of width 0 (a demo without joints still has one empty joint row per sample).
    pub fn empty_rows(len: usize) -> Self {
        Self { width: 0, len, data: Vec::new() }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Numbers per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Appends a row; its length must be the width (the first row sets the width of an empty `Rows`).
    pub fn push(&mut self, row: &[f64]) {
        if self.len == 0 && self.data.is_empty() {
            self.width = row.len();
        }
        assert_eq!(row.len(), self.width, "row of {} numbers in rows of width {}", row.len(), self.width);
        self.data.extend_from_slice(row);
        self.len += 1;
    }

    /// Removes the last row, if any.
    pub fn pop(&mut self) {
        if self.len > 0 {
            self.len -= 1;
            self.data.truncate(self.len * self.width);
        }
    }

    pub fn get(&self, i: usize) -> Option<&[f64]> {
        (i < self.len).then(|| &self.data[i * self.width..(i + 1) * self.width])
    }

    pub fn first(&self) -> Option<&[f64]> {
        self.get(0)
    }

    pub fn last(&self) -> Option<&[f64]> {
        self.len.checked_sub(1).and_then(|i| self.get(i))
    }

    pub fn iter(&self) -> RowIter<'_> {
        RowIter { rows: self, front: 0, back: self.len }
    }

    /// Applies `f` to every row in place.
    pub fn for_each_mut(&mut self, mut f: impl FnMut(&mut [f64])) {
        if self.width > 0 {
            self.data.chunks_exact_mut(self.width).for_each(&mut f);
        }
    }
}

/// The rows of a [`Rows`] as slices, in order.
#[derive(Clone, Debug)]
pub struct RowIter<'a> {
    rows: &'a Rows,
    front: usize,
    back: usize,
}

impl<'a> Iterator for RowIter<'a> {
    type Item = &'a [f64];
    fn next(&mut self) -> Option<&'a [f64]> {
        (self.front < self.back).then(|| {
            self.front += 1;
            &self.rows[self.front - 1]
        })
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.back - self.front, Some(self.back - self.front))
    }
}

impl ExactSizeIterator for RowIter<'_> {}

impl std::iter::FusedIterator for RowIter<'_> {}

impl DoubleEndedIterator for RowIter<'_> {
    fn next_back(&mut self) -> Option<Self::Item> {
        (self.front < self.back).then(|| {
            self.back -= 1;
            &self.rows[self.back]
        })
    }
}

impl<'a> IntoIterator for &'a Rows {
    type Item = &'a [f64];
    type IntoIter = RowIter<'a>;
    fn into_iter(self) -> RowIter<'a> {
        self.iter()
    }
}

/// Row by row against nested sequences (vectors or arrays of rows), so that a test can write the rows it expects.
impl<R: AsRef<[f64]>> PartialEq<[R]> for Rows {
    fn eq(&self, other: &[R]) -> bool {
        self.len == other.len() && self.iter().zip(other).all(|(a, b)| a == b.as_ref())
    }
}

impl<R: AsRef<[f64]>> PartialEq<Vec<R>> for Rows {
    fn eq(&self, other: &Vec<R>) -> bool {
        *self == other[..]
    }
}

impl<R: AsRef<[f64]>, const N: usize> PartialEq<[R; N]> for Rows {
    fn eq(&self, other: &[R; N]) -> bool {
        *self == other[..]
    }
}

impl std::ops::Index<usize> for Rows {
    type Output = [f64];
    fn index(&self, i: usize) -> &[f64] {
        assert!(i < self.len, "row {i} of {}", self.len);
        &self.data[i * self.width..(i + 1) * self.width]
    }
}

impl From<Vec<Vec<f64>>> for Rows {
    fn from(rows: Vec<Vec<f64>>) -> Self {
        rows.iter().collect()
    }
}

impl<R: AsRef<[f64]>> FromIterator<R> for Rows {
    fn from_iter<I: IntoIterator<Item = R>>(iter: I) -> Self {
        let mut rows = Rows::default();
        for r in iter {
            rows.push(r.as_ref());
        }
        rows
    }
}

impl Serialize for Rows {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.len))?;
        for row in self {
            seq.serialize_element(row)?;
        }
        seq.end()
    }
}

impl<'de> Deserialize<'de> for Rows {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Outer;
        impl<'de> serde::de::Visitor<'de> for Outer {
            type Value = Rows;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a list of equally long lists of numbers")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Rows, A::Error> {
                let mut rows = Rows::default();
                let mut width = None;
                while let Some(()) = seq.next_element_seed(Row { rows: &mut rows, width: &mut width })? {}
                Ok(rows)
            }
        }
        /// One inner list, appended straight into the flat storage.
        struct Row<'a> {
            rows: &'a mut Rows,
            width: &'a mut Option<usize>,
        }
        impl<'de> serde::de::DeserializeSeed<'de> for Row<'_> {
            type Value = ();
            fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
                d.deserialize_seq(self)
            }
        }
        impl<'de> serde::de::Visitor<'de> for Row<'_> {
            type Value = ();
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a list of numbers")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
                let before = self.rows.data.len();
                while let Some(v) = seq.next_element::<f64>()? {
                    self.rows.data.push(v);
                }
                let n = self.rows.data.len() - before;
                match *self.width {
                    None => *self.width = Some(n),
                    Some(w) if w == n => {}
                    Some(w) => {
                        return Err(serde::de::Error::custom(format!(
                            "row {} has {n} numbers, the rows before it {w}",
                            self.rows.len
                        )));
                    }
                }
                self.rows.width = n;
                self.rows.len += 1;
                Ok(())
            }
        }
        d.deserialize_seq(Outer)
    }
}

impl Demo {
    pub fn len(&self) -> usize {
        self.time_secs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_secs.is_empty()
    }

    /// Removes the last sample (every per-sample list shrinks by one).
    pub fn drop_last(&mut self) {
        self.time_secs.pop();
        self.ee.pop();
        self.ee_orientation.pop();
        self.joints.pop();
        self.objects.iter_mut().for_each(Rows::pop);
        self.object_orientations.iter_mut().for_each(Rows::pop);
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

/// Task-space constraints: the end effector relative to each frame (object), per aligned demo.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constraints {
    pub dims: usize,
    /// Common time of every demo's samples, seconds.
    pub time_secs: Vec<f64>,
    pub frames: Vec<FrameConstraint>,
    /// The demos' end-effector paths (world frame), for figures.
    pub demos_ee: Vec<Rows>,
}

/// One frame's constraint: y = Rᵀ(x − o), per demo and sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameConstraint {
    /// Object name, or `start` for the demo's first end-effector position.
    pub name: String,
    /// Per demo, per sample: the end effector in this frame (`dims` numbers).
    pub demos: Vec<Rows>,
    /// Per demo: the frame's origin (world) used for the constraint.
    pub origins: Vec<Vec<f64>>,
    /// Per demo: the frame's x axis in the world (a unit vector), when some demo's frame is turned; empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axes: Vec<Vec<f64>>,
}

/// One GMM per frame, over (time, constraint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GmmSet {
    /// Time range of the training data, seconds (used as the default GMR query range).
    pub time_range: Option<[f64; 2]>,
    pub frames: Vec<FrameModel>,
    /// With `structure: task_parameterized`: the one mixture over time and every frame's coordinates (time, then
    /// each frame's coordinates in `frames` order); each frame's `model` is then its marginal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupled: Option<crate::algo::gmm::GmmModel>,
}

/// A frame's model and how it was chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameModel {
    pub name: String,
    /// Dimension 0 is time; the rest is the constraint.
    pub model: crate::algo::gmm::GmmModel,
    /// The fit of the kept model (absent for loaded models).
    pub fit: Option<crate::algo::gmm::FitReport>,
    /// Every candidate number of components with its scores.
    pub candidates: Vec<Candidate>,
}

/// Scores of one candidate number of components.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    pub components: usize,
    pub log_likelihood: f64,
    pub bic: f64,
    pub aic: f64,
    /// Mean log-likelihood per sample of each left-out demo under a model fit on the others.
    pub held_out_ll: Option<f64>,
    /// With `select: reproduction`: the mean over left-out demos of the RMS distance between the demo and the
    /// reproduction for its own objects by models fit on the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_error: Option<f64>,
    /// With `select: reproduction`: that RMS distance for each left-out demo, in the demos' order (the
    /// leave-one-demo-out error table; `held_out_error` is its mean).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub held_out_errors: Vec<f64>,
}

/// GMR output per frame at common query times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GmrSet {
    /// First coordinate of each query (the time, when conditioning on time).
    pub time_secs: Vec<f64>,
    /// Model dimensions conditioned on (`[0]`: time).
    pub inputs: Vec<usize>,
    /// The query points, one value per input dimension.
    pub queries: Vec<Vec<f64>>,
    /// `total` (law of total covariance) or `calinon2007` (Σ β² Σ̂).
    pub convention: String,
    pub frames: Vec<FrameGmr>,
    /// The task-parameterized model, passed on from `gmm` when it is coupled: `reproduce` then takes the product of
    /// the frames per component before regressing on time (the frames' GMR above stays for the reach metrics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupled: Option<crate::algo::gmm::GmmModel>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameGmr {
    pub name: String,
    /// Per query time: the expected constraint.
    pub means: Vec<Vec<f64>>,
    /// Per query time: its covariance (row-major `dims × dims`).
    pub covariances: Vec<Vec<Vec<f64>>>,
}

/// A reproduced trajectory for new object positions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reproduction {
    pub time_secs: Vec<f64>,
    pub mean: Vec<Vec<f64>>,
    pub covariance: Vec<Vec<Vec<f64>>>,
    /// Per frame: its world origin at each time step (objects may move).
    pub frames: Vec<FramePath>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FramePath {
    pub name: String,
    pub origin: Vec<Vec<f64>>,
    /// Per time step: the frame's x axis in the world, when the object is turned at some step; empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axis: Vec<Vec<f64>>,
}

/// Scalar results of a stage, compared by `lfd check` and `lfd diff`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Metrics {
    pub values: std::collections::BTreeMap<String, f64>,
}

/// A joint trajectory of one kinematic chain (what `ik` computes, and what a robot replays).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointTrajectory {
    /// Robot and chain it belongs to.
    pub robot: String,
    pub base: String,
    pub tip: String,
    pub time_secs: Vec<f64>,
    /// The chain's moving joints, in chain order.
    pub joint_names: Vec<String>,
    /// Per time step: one angle (rad) or offset (m) per joint.
    pub positions: Vec<Vec<f64>>,
    /// Per joint: the limits the trajectory was held in (the robot's, shrunk by the margin), and the speed limit.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub max_speed: Vec<f64>,
    /// Per time step: the target and where forward kinematics puts the tool point (base frame, m).
    pub targets: Vec<Vec<f64>>,
    pub reached: Vec<Vec<f64>>,
}

/// A joint trajectory as CSV for a robot-side player: `t`, one `j.NAME` column per joint (rad), and the tool
/// point `x y z` (m) from forward kinematics; `load_demos` reads it back as a demo.
pub struct JointCsv(pub Vec<u8>);
pipeline::bytes_artifact!(JointCsv, "JointCsv", "csv", Data);

/// A PCA basis of joint space (`pca`): x = mean + Σ_k ξ_k · components\[k\].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PcaBasis {
    /// The joints, in the order of every vector here.
    pub joint_names: Vec<String>,
    /// Mean posture (rad per joint).
    pub mean: Vec<f64>,
    /// Kept components (unit vectors over the joints), by decreasing variance.
    pub components: Vec<Vec<f64>>,
    /// Every eigenvalue of the joint covariance (rad², descending), kept or not.
    pub variances: Vec<f64>,
    /// Fraction of the total variance each kept component explains.
    pub explained: Vec<f64>,
}

/// Latent trajectories (`pca`): each demo in the basis' coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Latent {
    pub demos: Vec<LatentDemo>,
}

/// One demo in latent coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentDemo {
    pub name: String,
    pub time_secs: Vec<f64>,
    /// Per sample: ξ (one number per kept component).
    pub points: Vec<Vec<f64>>,
}

/// Control points of one latent trajectory (`control_points`), with everything needed to turn them (or changed
/// values at the same times) back into servo angles: the basis, the sample times and the joint limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlPoints {
    pub basis: PcaBasis,
    /// The demo they summarize.
    pub demo: String,
    /// Times at which a trajectory is rebuilt (the demo's samples).
    pub sample_times: Vec<f64>,
    /// Sample index and time of each control point (the first and last sample included).
    pub indices: Vec<usize>,
    pub time_secs: Vec<f64>,
    /// Latent values at the control points (one row per point).
    pub points: Vec<Vec<f64>>,
    /// Joint limits (rad, in the basis' joint order) applied after the inverse map; empty without a robot.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// Servo angles of named joints over time: what a robot or a simulator plays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoTrajectory {
    pub time_secs: Vec<f64>,
    pub joint_names: Vec<String>,
    /// Per time: one angle (rad) per joint.
    pub positions: Vec<Vec<f64>>,
}

/// What `pso` found, and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PsoResult {
    /// `minimize` or `maximize`; every fitness here is in the user's sign.
    pub goal: String,
    /// The fitness function, as configured.
    pub fitness: serde_json::Value,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// The start (particle 0 of the first iteration) and its fitness (`None` when it failed or none was given).
    pub start: Option<Vec<f64>>,
    pub start_fitness: Option<f64>,
    pub best: Vec<f64>,
    pub best_fitness: f64,
    /// `budget`, `stall` or `target`.
    pub stopped: String,
    pub iterations: usize,
    pub evaluations: usize,
    pub failed: usize,
    /// Per iteration: the best so far, and the mean of its successful evaluations.
    pub trace: Vec<PsoIteration>,
    /// Every evaluation, in order.
    pub log: Vec<PsoEvaluation>,
}

/// One iteration of a swarm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PsoIteration {
    pub iteration: usize,
    pub best: Option<f64>,
    pub mean: Option<f64>,
    pub failed: usize,
}

/// One evaluation: the candidate and its fitness, or why it failed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PsoEvaluation {
    pub iteration: usize,
    pub particle: usize,
    pub x: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fitness: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

pipeline::json_artifact!(PcaBasis, "PcaBasis");
pipeline::json_artifact!(Latent, "Latent");
pipeline::json_artifact!(ControlPoints, "ControlPoints");
pipeline::json_artifact!(ServoTrajectory, "ServoTrajectory");
pipeline::json_artifact!(PsoResult, "PsoResult");
#[cfg(feature = "sim")]
pub use crate::algo::sim::Run as SimRun;
#[cfg(feature = "sim")]
pipeline::json_artifact!(SimRun, "SimRun");

pub use crate::algo::robot::RobotModel;
pipeline::json_artifact!(RobotModel, "Robot");
pipeline::json_artifact!(JointTrajectory, "JointTrajectory");
pipeline::json_artifact!(Demos, "Demos");
pipeline::json_artifact!(AlignReport, "AlignReport");
pipeline::json_artifact!(GmmSet, "GmmSet", Data, canonical_gmm_set);
pipeline::json_artifact!(GmrSet, "GmrSet");
pipeline::json_artifact!(Reproduction, "Reproduction");
pipeline::json_artifact!(Metrics, "Metrics", Metrics);

/// Constraints are the large numeric artifact of the task-space pipeline (every demo's samples in every frame):
/// stored in the binary codec (postcard), which decodes about ten times faster than JSON; `lfd show` and the lock
/// files see their JSON view. The wire form always carries `axes` (postcard has no optional fields).
impl pipeline::Artifact for Constraints {
    const TYPE: &'static str = "Constraints";
    const EXT: &'static str = "bin";
    const CODEC: pipeline::artifact::Codec = pipeline::artifact::Codec::Binary;
    const ROLE: pipeline::artifact::Role = pipeline::artifact::Role::Data;
    fn encode(&self, w: &mut dyn std::io::Write) -> Result<(), String> {
        let frames = self
            .frames
            .iter()
            .map(|f| FrameWireRef { name: &f.name, demos: &f.demos, origins: &f.origins, axes: &f.axes })
            .collect();
        let wire = ConstraintsWireRef { dims: self.dims, time_secs: &self.time_secs, frames, demos_ee: &self.demos_ee };
        pipeline::artifact::encode_binary(&wire, w)
    }
    fn decode(bytes: &[u8]) -> Result<Self, String> {
        let wire: ConstraintsWire = pipeline::artifact::decode_binary(bytes)?;
        Ok(Self {
            dims: wire.dims,
            time_secs: wire.time_secs,
            frames: wire
                .frames
                .into_iter()
                .map(|f| FrameConstraint { name: f.name, demos: f.demos, origins: f.origins, axes: f.axes })
                .collect(),
            demos_ee: wire.demos_ee,
        })
    }
    fn view(bytes: &[u8]) -> Option<Result<serde_json::Value, String>> {
        Some(Self::decode(bytes).and_then(|c| serde_json::to_value(&c).map_err(|e| e.to_string())))
    }
}

#[derive(Serialize)]
struct ConstraintsWireRef<'a> {
    dims: usize,
    time_secs: &'a [f64],
    frames: Vec<FrameWireRef<'a>>,
    demos_ee: &'a [Rows],
}

#[derive(Serialize)]
struct FrameWireRef<'a> {
    name: &'a str,
    demos: &'a [Rows],
    origins: &'a [Vec<f64>],
    axes: &'a [Vec<f64>],
}

#[derive(Deserialize)]
struct ConstraintsWire {
    dims: usize,
    time_secs: Vec<f64>,
    frames: Vec<FrameWire>,
    demos_ee: Vec<Rows>,
}

#[derive(Deserialize)]
struct FrameWire {
    name: String,
    demos: Vec<Rows>,
    origins: Vec<Vec<f64>>,
    axes: Vec<Vec<f64>>,
}

/// An SVG figure (the bytes of the file).
pub struct FigureSvg(pub Vec<u8>);
pipeline::bytes_artifact!(FigureSvg, "FigureSvg", "svg", Figure);

/// A self-contained HTML page (no network): a replay to open in a browser.
pub struct PageHtml(pub Vec<u8>);
pipeline::bytes_artifact!(PageHtml, "PageHtml", "html", Data);

/// An MCAP log of ROS 2 messages (CDR), for Foxglove and ROS 2 tools.
pub struct McapLog(pub Vec<u8>);
pipeline::bytes_artifact!(McapLog, "McapLog", "mcap", Data);

/// The robot's servo text log (`docs/robot-text-logs.md`).
pub struct ServoText(pub Vec<u8>);
pipeline::bytes_artifact!(ServoText, "ServoText", "txt", Data);

/// A PNG figure (the bytes of the file).
pub struct FigurePng(pub Vec<u8>);
pipeline::bytes_artifact!(FigurePng, "FigurePng", "png", Figure);

/// Facts stages attach to their outputs at load time (see [`pipeline::Facts`]).
pub mod facts {
    use pipeline::Requirement;

    /// Demos resampled to a common time base (every demo has the same samples).
    pub const ALIGNED: &str = "aligned";
    /// The frames (objects) of constraints, models and regressions, by name.
    pub const FRAMES: &str = "frames";
    /// A regression conditioned on time (dimension 0 of the model).
    pub const ON_TIME: &str = "conditioned_on_time";
    /// The number of workspace dimensions (2 or 3), when known before the data are read.
    pub const DIMS: &str = "dims";

    pub const NEEDS_ALIGNED: Requirement = Requirement {
        fact: ALIGNED,
        meaning: "aligned to a common time (equal lengths)",
        hint: "wire the demos through an `align` stage first",
    };
    pub const NEEDS_ON_TIME: Requirement = Requirement {
        fact: ON_TIME,
        meaning: "conditioned on time",
        hint: "leave `gmr`'s `inputs` at its default `[0]` (time) for a reproduction",
    };
}

/// Canonical form of a `GmmSet` for comparison: each frame's components sorted by mean (then prior), so a model whose
/// components come out in another order compares equal. Candidates and fit reports are left as they are.
pub fn canonical_gmm_set(value: &mut serde_json::Value) {
    if let Some(frames) = value.get_mut("frames").and_then(|f| f.as_array_mut()) {
        for frame in frames {
            if let Some(model) = frame.get_mut("model").and_then(|m| m.as_object_mut()) {
                canonical_model(model);
            }
        }
    }
    if let Some(model) = value.get_mut("coupled").and_then(|m| m.as_object_mut()) {
        canonical_model(model);
    }
}

/// One mixture's components sorted by mean, then prior.
fn canonical_model(model: &mut serde_json::Map<String, serde_json::Value>) {
    let take = |m: &mut serde_json::Map<String, serde_json::Value>, k: &str| match m.get_mut(k) {
        Some(serde_json::Value::Array(a)) => std::mem::take(a),
        _ => Vec::new(),
    };
    let priors = take(model, "priors");
    let means = take(model, "means");
    let covs = take(model, "covariances");
    if priors.len() != means.len() || means.len() != covs.len() {
        model.insert("priors".into(), priors.into());
        model.insert("means".into(), means.into());
        model.insert("covariances".into(), covs.into());
        return;
    }
    let key = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array().map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect()).unwrap_or_default()
    };
    let mut order: Vec<usize> = (0..priors.len()).collect();
    order.sort_by(|&a, &b| {
        let (ka, kb) = (key(&means[a]), key(&means[b]));
        ka.iter()
            .zip(&kb)
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
            .then_with(|| priors[a].as_f64().unwrap_or(0.0).total_cmp(&priors[b].as_f64().unwrap_or(0.0)))
    });
    let pick = |v: &[serde_json::Value]| serde_json::Value::Array(order.iter().map(|&i| v[i].clone()).collect());
    model.insert("priors".into(), pick(&priors));
    model.insert("means".into(), pick(&means));
    model.insert("covariances".into(), pick(&covs));
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipeline::compare::compare;
    use pipeline::spec::ToleranceSpec;
    use serde_json::json;

    #[test]
    fn permuted_gmm_compares_equal_after_canonical_ordering() {
        let a = json!({"time_range": [0.0, 1.0], "frames": [{"name": "f", "fit": null, "candidates": [], "model": {
            "priors": [0.3, 0.7], "means": [[0.8, 1.0], [0.2, 2.0]],
            "covariances": [[[1.0, 0.0], [0.0, 1.0]], [[2.0, 0.1], [0.1, 2.0]]]}}]});
        let mut b = json!({"time_range": [0.0, 1.0], "frames": [{"name": "f", "fit": null, "candidates": [], "model": {
            "priors": [0.7, 0.3], "means": [[0.2, 2.0], [0.8, 1.0]],
            "covariances": [[[2.0, 0.1], [0.1, 2.0]], [[1.0, 0.0], [0.0, 1.0]]]}}]});
        let mut a2 = a.clone();
        assert!(!compare(&a, &b, ToleranceSpec::default()).within());
        canonical_gmm_set(&mut a2);
        canonical_gmm_set(&mut b);
        assert!(compare(&a2, &b, ToleranceSpec::default()).within());
        assert_eq!(a2["frames"][0]["model"]["priors"], json!([0.7, 0.3]));
        // A real difference survives canonical ordering.
        b["frames"][0]["model"]["priors"] = json!([0.6, 0.4]);
        assert!(!compare(&a2, &b, ToleranceSpec::default()).within());
    }

    #[test]
    fn rows_iterate_both_ways_and_compare_by_their_rows() {
        let rows = Rows::from(vec![vec![1.0, 2.0], vec![3.0, 4.0], vec![5.0, 6.0]]);
        let mut it = rows.iter();
        assert_eq!(it.size_hint(), (3, Some(3)));
        assert_eq!(it.next(), Some(&[1.0, 2.0][..]));
        assert_eq!(it.next_back(), Some(&[5.0, 6.0][..]));
        assert_eq!(it.len(), 1);
        assert_eq!(it.next(), Some(&[3.0, 4.0][..]));
        assert_eq!((it.next(), it.next_back()), (None, None));
        assert_eq!(rows.iter().rev().map(|r| r[0]).collect::<Vec<_>>(), [5.0, 3.0, 1.0]);
        assert_eq!((&rows).into_iter().count(), 3);
        // Rows of width 0 still count, and yield empty slices.
        let empty = Rows::empty_rows(2);
        assert_eq!(empty.iter().collect::<Vec<_>>(), [&[] as &[f64], &[]]);
        // Equal to nested vectors and arrays row by row; no rows are equal whatever width they were made for,
        // as their JSON (`[]`) cannot tell.
        assert_eq!(rows, [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]);
        assert_ne!(rows, vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert_ne!(rows, [[1.0, 2.0], [3.0, 4.0], [5.0, 7.0]]);
        assert_eq!(Rows::new(3), Rows::new(0));
        assert_ne!(Rows::empty_rows(2), Rows::from(vec![vec![], vec![], vec![]]));
        let json = serde_json::to_string(&rows).unwrap();
        assert_eq!(json, "[[1.0,2.0],[3.0,4.0],[5.0,6.0]]");
        assert_eq!(serde_json::from_str::<Rows>(&json).unwrap(), rows);
    }
}
