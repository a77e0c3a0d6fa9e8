//! `task_constraints`: the end effector relative to each object over time, per aligned demo (Calinon, Guenter & Billard 2007). Pure.
//!
//! For object h with position o and rotation R (2-D angle or 3-D quaternion; identity without orientation), the
//! constraint is y_t = Rᵀ(x_t − o): the end effector expressed in the object's frame. By default the object's pose at the
//! start of the demo is used (`object_pose: initial`), which is what a new situation specifies; `tracked` uses the pose
//! at every sample instead. With `include_start` (default true) a frame `start` at the demo's first end-effector position
//! is added, so that reproduction begins at a new start position.
//!
//! ```yaml
//! constraints:
//!   kind: task_constraints
//!   inputs: { demos: aligned/demos }
//!   params: { objects: [file, bin] }
//! ```

use crate::typed::TypedStage;
use crate::types::{Constraints, Demo, Demos, FrameConstraint, Orientation, Rows, facts};
use crate::algo::frames::{Rotation, WorldFromObject};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct TaskConstraints;

/// Params of `task_constraints`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Objects to make frames of (default: every object of the demos, in column order).
    #[serde(default)]
    pub objects: Option<Vec<String>>,
    /// Add a frame at the first end-effector position of each demo (default true).
    #[serde(default = "yes")]
    pub include_start: bool,
    /// `initial` (default): the object's pose at the demo's first sample; `tracked`: its pose at every sample.
    #[serde(default)]
    pub object_pose: ObjectPose,
    /// Add a frame `world`: the end effector in world coordinates, y = x (default false). With `objects: []` and
    /// `include_start: false` it fits a mixture to plain demos, (t, x, y), without a fake object.
    #[serde(default, skip_serializing_if = "is_false")]
    pub include_world: bool,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // `skip_serializing_if` passes a reference.
fn is_false(b: &bool) -> bool {
    !*b
}

fn yes() -> bool {
    true
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObjectPose {
    #[default]
    Initial,
    Tracked,
}

impl TypedStage for TaskConstraints {
    type Params = Params;
    const KIND: &'static str = "task_constraints";
    // 2: constraints are stored in the binary codec.
    const VERSION: u32 = 2;
    const SUMMARY: &'static str = "End effector relative to each object (in its frame) over time, per aligned demo";
    const INPUTS: &'static [Port] =
        &[Port::new::<Demos>("demos", "aligned demonstrations (equal lengths)").requiring(&[facts::NEEDS_ALIGNED])];
    const OUTPUTS: &'static [Port] = &[Port::new::<Constraints>("constraints", "one constraint per frame and demo")];

    /// The frames are known at load time when `objects` names them.
    fn output_facts(p: &Params, inputs: &[&pipeline::Facts]) -> Vec<pipeline::Facts> {
        let out = inputs.first().map_or_else(pipeline::Facts::new, |d| pipeline::Facts::new().with_from(d, facts::DIMS));
        let Some(objects) = &p.objects else { return vec![out] };
        let mut frames: Vec<String> = Vec::new();
        if p.include_world {
            frames.push("world".into());
        }
        if p.include_start {
            frames.push("start".into());
        }
        frames.extend(objects.iter().cloned());
        vec![out.with_values(facts::FRAMES, frames)]
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        if let Some(objects) = &p.objects {
            if objects.is_empty() && !p.include_start && !p.include_world {
                errors.push(
                    ParamError::new(&["objects"], "no frames: `objects` is empty and `include_start` is false")
                        .with_hint("name at least one object, or set `include_world: true` for plain demos"),
                );
            }
            for (i, o) in objects.iter().enumerate() {
                if objects[..i].contains(o) {
                    errors.push(ParamError::new(&["objects"], format!("object `{o}` is listed twice")));
                }
                if o == "start" && p.include_start {
                    errors.push(
                        ParamError::new(&["objects"], "`start` is the name of the start frame")
                            .with_hint("rename the object, or set `include_start: false`"),
                    );
                }
                if o == "world" && p.include_world {
                    errors.push(
                        ParamError::new(&["objects"], "`world` is the name of the world frame")
                            .with_hint("rename the object, or set `include_world: false`"),
                    );
                }
            }
        }
        errors
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos: Demos = ctx.input("demos")?;
        if demos.dims == 0 {
            return Err(StageError::invalid("the demos have no end-effector columns (a joint-space recording)")
                .with_hint("task-space constraints need `x`, `y` [, `z`]; use `joint_constraints` or `pca` for joints"));
        }
        ctx.output("constraints", &constraints(&demos, p)?)
    }
}

/// The first demo, once every demo is known to have as many samples (what `align` guarantees).
pub(crate) fn first_of_aligned<'a>(demos: &'a Demos, stage: &str) -> Result<&'a Demo, StageError> {
    let first = demos.demos.first().ok_or_else(|| StageError::invalid("no demos"))?;
    if let Some(d) = demos.demos.iter().find(|d| d.len() != first.len()) {
        return Err(StageError::invalid(format!(
            "demo `{}` has {} samples but `{}` has {}",
            d.name,
            d.len(),
            first.name,
            first.len()
        ))
        .with_hint(format!("wire `{stage}` after `align` so that demos share one time base")));
    }
    Ok(first)
}

/// Builds every frame's constraint from aligned demos.
pub fn constraints(demos: &Demos, p: &Params) -> Result<Constraints, StageError> {
    let first = first_of_aligned(demos, "task_constraints")?;
    let names: Vec<String> = match &p.objects {
        Some(list) => {
            for o in list {
                if !demos.object_names.contains(o) {
                    let known =
                        if demos.object_names.is_empty() { "none".into() } else { demos.object_names.join(", ") };
                    return Err(StageError::invalid(format!("object `{o}` is not in the demos (objects: {known})")));
                }
            }
            list.clone()
        }
        None => demos.object_names.clone(),
    };
    // An object of the data may not take a frame name of its own (two frames would share it).
    for (reserved, on) in [("start", p.include_start), ("world", p.include_world)] {
        if on && names.iter().any(|n| n == reserved) {
            return Err(StageError::invalid(format!(
                "the demos have an object `{reserved}`, which is also the name of the {reserved} frame"
            ))
            .with_hint(format!("rename its columns (`load_demos` `columns`), or set `include_{reserved}: false`")));
        }
    }
    let mut frames = Vec::new();
    if p.include_world {
        let demos_y = demos.demos.iter().map(|d| d.ee.clone()).collect();
        let origins = demos.demos.iter().map(|_| vec![0.0; demos.dims]).collect();
        frames.push(FrameConstraint { name: "world".into(), demos: demos_y, origins, axes: Vec::new() });
    }
    if p.include_start {
        let demos_y = demos
            .demos
            .iter()
            .map(|d| d.ee.iter().map(|x| x.iter().zip(&d.ee[0]).map(|(a, b)| a - b).collect::<Vec<f64>>()).collect())
            .collect();
        let origins = demos.demos.iter().map(|d| d.ee[0].to_vec()).collect();
        frames.push(FrameConstraint { name: "start".into(), demos: demos_y, origins, axes: Vec::new() });
    }
    for name in names {
        let h = demos.object_names.iter().position(|n| *n == name).unwrap_or(0);
        let mut per_demo = Vec::new();
        let mut origins = Vec::new();
        let mut axes = Vec::new();
        for d in &demos.demos {
            let mut ys = Rows::new(demos.dims);
            for t in 0..d.len() {
                let at = if p.object_pose == ObjectPose::Initial { 0 } else { t };
                ys.push(&in_frame(demos, d, h, at, &d.ee[t]));
            }
            per_demo.push(ys);
            origins.push(d.objects[h][0].to_vec());
            axes.push(world_from_object(demos, d, h, 0).x_axis());
        }
        // Axes only where some demo's object is turned (unturned demos get e₁).
        let axes = if axes.iter().any(Option::is_some) {
            let e1: Vec<f64> = (0..demos.dims).map(|i| if i == 0 { 1.0 } else { 0.0 }).collect();
            axes.into_iter().map(|a| a.unwrap_or_else(|| e1.clone())).collect()
        } else {
            Vec::new()
        };
        frames.push(FrameConstraint { name, demos: per_demo, origins, axes });
    }
    Ok(Constraints {
        dims: demos.dims,
        time_secs: first.time_secs.clone(),
        frames,
        demos_ee: demos.demos.iter().map(|d| d.ee.clone()).collect(),
    })
}

/// Rᵀ(x − o) for object `h` of demo `d` at sample `at`.
fn in_frame(demos: &Demos, d: &Demo, h: usize, at: usize, x: &[f64]) -> Vec<f64> {
    world_from_object(demos, d, h, at).point_to_object(x)
}

/// Object `h`'s pose in demo `d` at sample `at`.
fn world_from_object(demos: &Demos, d: &Demo, h: usize, at: usize) -> WorldFromObject {
    let turned = d.object_orientations.get(h).is_some_and(|v| !v.is_empty());
    let rotation = match demos.orientation {
        Orientation::Angle if turned => Rotation::Planar(d.object_orientations[h][at][0]),
        Orientation::Quaternion if turned => {
            let q = &d.object_orientations[h][at];
            Rotation::Spatial([q[0], q[1], q[2], q[3]])
        }
        _ => Rotation::Identity,
    };
    WorldFromObject { origin: d.objects[h][at].to_vec(), rotation }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demos(orientation: Orientation, angle: f64) -> Demos {
        Demos {
            dims: 2,
            joint_names: vec![],
            object_names: vec!["box".into()],
            orientation,
            demos: vec![Demo {
                name: "d".into(),
                time_secs: vec![0.0, 1.0],
                ee: vec![vec![1.0, 1.0], vec![3.0, 1.0]].into(),
                ee_orientation: if orientation == Orientation::None { vec![] } else { vec![vec![0.0]; 2] }.into(),
                joints: vec![vec![]; 2].into(),
                objects: vec![vec![vec![1.0, 0.0], vec![5.0, 5.0]].into()],
                object_orientations: if orientation == Orientation::None {
                    vec![]
                } else {
                    vec![vec![vec![angle]; 2].into()]
                },
            }],
        }
    }

    #[test]
    fn a_world_frame_fits_plain_demos_and_frame_names_are_not_taken_twice() {
        let d = demos(Orientation::None, 0.0);
        let world = Params { objects: Some(vec![]), include_start: false, include_world: true, ..params() };
        assert!(TaskConstraints::validate(&world).is_empty());
        let c = constraints(&d, &world).unwrap();
        assert_eq!(c.frames.len(), 1);
        assert_eq!(c.frames[0].name, "world");
        assert_eq!(c.frames[0].demos[0], d.demos[0].ee, "world coordinates are the end effector itself");
        assert_eq!(c.frames[0].origins[0], vec![0.0, 0.0]);
        // An object of the data named like a frame is refused instead of making two frames of one name.
        let mut named = d.clone();
        named.object_names = vec!["start".into()];
        let e = constraints(&named, &params()).unwrap_err();
        assert!(e.message.contains("object `start`, which is also the name of the start frame"), "{}", e.message);
    }

    fn params() -> Params {
        Params { objects: None, include_start: true, object_pose: ObjectPose::Initial, include_world: false }
    }

    #[test]
    fn relative_positions_by_hand() {
        let c = constraints(&demos(Orientation::None, 0.0), &params()).unwrap();
        assert_eq!(c.frames[0].name, "start");
        assert_eq!(c.frames[0].demos[0], vec![vec![0.0, 0.0], vec![2.0, 0.0]]);
        // Initial pose of the box (1, 0), even though it moves later.
        assert_eq!(c.frames[1].demos[0], vec![vec![0.0, 1.0], vec![2.0, 1.0]]);
        let tracked =
            constraints(&demos(Orientation::None, 0.0), &Params { object_pose: ObjectPose::Tracked, ..params() })
                .unwrap();
        assert_eq!(tracked.frames[1].demos[0][1], vec![-2.0, -4.0]);
    }

    #[test]
    fn rotated_object_frame() {
        // Box turned by 90°: world +x is the box's −y, world +y is the box's +x.
        let c = constraints(&demos(Orientation::Angle, std::f64::consts::FRAC_PI_2), &params()).unwrap();
        let y = &c.frames[1].demos[0][1]; // world offset (2, 1)
        assert!((y[0] - 1.0).abs() < 1e-12 && (y[1] + 2.0).abs() < 1e-12, "{y:?}");
        let r = crate::algo::frames::rotation_3d(&[std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2]);
        let v = r.transpose() * nalgebra::Vector3::new(1.0, 0.0, 0.0);
        assert!((v - nalgebra::Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn unknown_object_and_unequal_lengths_are_errors() {
        let e = constraints(&demos(Orientation::None, 0.0), &Params { objects: Some(vec!["cup".into()]), ..params() });
        let e = e.unwrap_err();
        assert_eq!(e.message, "object `cup` is not in the demos (objects: box)");
        assert!(e.is_invalid());
        let mut d = demos(Orientation::None, 0.0);
        let mut other = d.demos[0].clone();
        other.time_secs.push(2.0);
        other.name = "e".into();
        d.demos.push(other);
        let e = constraints(&d, &params()).unwrap_err();
        assert!(e.message.starts_with("demo `e` has 3 samples"));
        assert!(e.is_invalid());
    }

    #[test]
    fn rejected_params() {
        let v = |objects: Option<Vec<&str>>, include_start| {
            TaskConstraints::validate(&Params {
                objects: objects.map(|o| o.into_iter().map(String::from).collect()),
                include_start,
                object_pose: ObjectPose::Initial,
                include_world: false,
            })
        };
        assert_eq!(v(Some(vec![]), false).len(), 1);
        assert_eq!(v(Some(vec!["a", "a"]), true).len(), 1);
        assert_eq!(v(Some(vec!["start"]), true).len(), 1);
        assert!(v(Some(vec!["a"]), false).is_empty());
    }
}
