//! `joint_constraints`: the demos' joint angles over time as constraints, one frame per joint (named after it), for
//! the joint-space half of the 2007 method (Calinon, Guenter & Billard 2007): `gmm` and `gmr` learn each joint's
//! angle over time, and `ik` combines that regression with the task-space one (`joint_regression`). Pure.
//!
//! Each frame is 1-D: y_t = θ_t of its joint, so the learned joint covariance is diagonal (one variance per joint and
//! time; the 2007 report models the joints jointly). The frame names are the joint names, which is how `ik` matches
//! the regression to its chain.
//!
//! ```yaml
//! joint_constraints:
//!   kind: joint_constraints
//!   inputs: { demos: aligned/demos }
//!   params: { joints: [RShoulderPitch, RShoulderRoll, RElbowYaw, RElbowRoll, RWristYaw] }
//! ```

use crate::typed::TypedStage;
use crate::types::{Constraints, Demos, FrameConstraint, facts};
use pipeline::{ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct JointConstraints;

/// Params of `joint_constraints`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Joints to make frames of (default: every joint column of the demos, in column order).
    #[serde(default)]
    pub joints: Option<Vec<String>>,
}

impl TypedStage for JointConstraints {
    type Params = Params;
    const KIND: &'static str = "joint_constraints";
    // 2: constraints are stored in the binary codec.
    const VERSION: u32 = 2;
    const SUMMARY: &'static str = "The demos' joint angles over time, one 1-D frame per joint, for a joint-space GMM/GMR";
    const INPUTS: &'static [Port] =
        &[Port::new::<Demos>("demos", "aligned demonstrations with joint columns").requiring(&[facts::NEEDS_ALIGNED])];
    const OUTPUTS: &'static [Port] = &[Port::new::<Constraints>("constraints", "one frame per joint")];

    fn output_facts(p: &Params, _inputs: &[&pipeline::Facts]) -> Vec<pipeline::Facts> {
        let out = pipeline::Facts::new().with_values(facts::DIMS, ["1"]);
        match &p.joints {
            Some(j) => vec![out.with_values(facts::FRAMES, j.clone())],
            None => vec![out],
        }
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = Vec::new();
        if let Some(j) = &p.joints {
            if j.is_empty() {
                e.push(ParamError::new(&["joints"], "`joints` is empty").with_hint("name at least one joint, or leave `joints` out for all"));
            }
            for (i, name) in j.iter().enumerate() {
                if j[..i].contains(name) {
                    e.push(ParamError::new(&["joints"], format!("joint `{name}` is listed twice")));
                }
            }
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let demos: Demos = ctx.input("demos")?;
        ctx.output("constraints", &constraints(&demos, p)?)
    }
}

/// One frame per joint: its angle per demo and sample.
pub fn constraints(demos: &Demos, p: &Params) -> Result<Constraints, StageError> {
    let first = crate::task_constraints::first_of_aligned(demos, "joint_constraints")?;
    if demos.joint_names.is_empty() {
        return Err(StageError::invalid("the demos have no joint columns")
            .with_hint("joint angles are read from `j.NAME` columns (radians)"));
    }
    let names = p.joints.clone().unwrap_or_else(|| demos.joint_names.clone());
    let mut frames = Vec::with_capacity(names.len());
    for name in names {
        let Some(k) = demos.joint_names.iter().position(|n| *n == name) else {
            let hint = pipeline::diag::nearest(&name, demos.joint_names.iter().map(String::as_str))
                .map_or_else(|| format!("the demos have joints {}", demos.joint_names.join(", ")), |n| format!("did you mean `{n}`?"));
            return Err(StageError::invalid(format!("joint `{name}` is not in the demos")).with_hint(hint));
        };
        let per_demo = demos.demos.iter().map(|d| d.joints.iter().map(|q| [q[k]]).collect()).collect();
        let origins = demos.demos.iter().map(|_| vec![0.0]).collect();
        frames.push(FrameConstraint { name, demos: per_demo, origins, axes: Vec::new() });
    }
    Ok(Constraints {
        dims: 1,
        time_secs: first.time_secs.clone(),
        frames,
        demos_ee: demos.demos.iter().map(|d| d.ee.clone()).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{Demo, Orientation, Rows};

    fn demos() -> Demos {
        let demo = |a: f64| Demo {
            name: format!("d{a}"),
            time_secs: vec![0.0, 1.0, 2.0],
            ee: (0..3).map(|i| [f64::from(i), 0.0]).collect(),
            ee_orientation: Rows::default(),
            joints: (0..3).map(|i| [a * f64::from(i), -a]).collect(),
            objects: vec![],
            object_orientations: vec![],
        };
        Demos {
            dims: 2,
            joint_names: vec!["shoulder".into(), "elbow".into()],
            object_names: vec![],
            orientation: Orientation::None,
            demos: vec![demo(1.0), demo(2.0)],
        }
    }

    #[test]
    fn one_frame_per_joint_holds_its_angles() {
        let c = constraints(&demos(), &Params { joints: None }).unwrap();
        assert_eq!(c.dims, 1);
        assert_eq!(c.frames.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["shoulder", "elbow"]);
        assert_eq!(c.frames[0].demos[1], [[0.0], [2.0], [4.0]]);
        assert_eq!(c.frames[1].demos[0], [[-1.0], [-1.0], [-1.0]]);
        let only = constraints(&demos(), &Params { joints: Some(vec!["elbow".into()]) }).unwrap();
        assert_eq!(only.frames.len(), 1);
        let e = constraints(&demos(), &Params { joints: Some(vec!["elbo".into()]) }).unwrap_err();
        assert_eq!((e.message.as_str(), e.hint.as_deref()), ("joint `elbo` is not in the demos", Some("did you mean `elbow`?")));
        assert!(e.is_invalid());
        assert_eq!(JointConstraints::validate(&Params { joints: Some(vec![]) })[0].path, ["joints"]);
    }
}
