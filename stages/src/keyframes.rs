//! `keyframes`: the whole-body motion of a `pso` search over keyframe postures (`fitness.keyframes`): the robot
//! starts in the search's `rest` posture and moves into each keyframe the best candidate holds by a minimum-jerk
//! submovement of its duration, then holds the last (`algo::keyframes`), as a servo trajectory of the Nao's 25
//! motors within the robot's limits; the keyframes' angles and durations are the stage's metrics (in the report).
//! The settings come from the `pso` result itself, so the rebuilt motion is the one that was scored. Pure.
//!
//! ```yaml
//! roll:
//!   kind: keyframes
//!   inputs: { robot: robot/robot, best: pso/result }
//! ```

use crate::algo::keyframes::Keyframes;
use crate::typed::TypedStage;
use crate::types::{JointCsv, Metrics, PsoResult, RobotModel, ServoTrajectory};
use pipeline::{Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct KeyframesStage;

/// `keyframes` has no params: the search's settings travel with its result.
#[derive(Clone, Debug, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl TypedStage for KeyframesStage {
    type Params = Params;
    const KIND: &'static str = "keyframes";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "The whole-body motion through the keyframe postures that `pso` found";
    const INPUTS: &'static [Port] = &[
        Port::new::<RobotModel>("robot", "the robot (the Nao), for its joint limits"),
        Port::new::<PsoResult>("best", "a `pso` result of a keyframe search (`fitness.keyframes`)"),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "servo angles over time"),
        Port::new::<JointCsv>("csv", "the trajectory as CSV (`t`, `j.NAME` in rad)"),
        Port::new::<Metrics>("metrics", "each keyframe's duration and angles (`keyK.secs`, `keyK.JOINT`)"),
    ];

    fn compute(_: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let robot: RobotModel = ctx.input("robot")?;
        let best: PsoResult = ctx.input("best")?;
        let k = search(&best)?;
        if best.best.len() != k.dims() {
            return Err(StageError::invalid(format!(
                "the `pso` result has {} values, and {} keyframes of {} joints with their durations need {}",
                best.best.len(),
                k.keys,
                k.joints.len(),
                k.dims()
            )));
        }
        let t = k.trajectory(&best.best, &robot).map_err(|e| StageError::invalid(e).with_hint("a keyframe motion sets the Nao's motors"))?;
        ctx.output("metrics", &Metrics { values: k.named(&best.best).into_iter().collect() })?;
        ctx.output("csv", &JointCsv(crate::control_points::servo_csv(&t).into_bytes()))?;
        ctx.output("trajectory", &t)
    }
}

/// The keyframe settings a `pso` result was searched with.
fn search(best: &PsoResult) -> Result<Keyframes, StageError> {
    let Some(k) = best.fitness.get("keyframes") else {
        return Err(StageError::invalid("the `pso` result is not a search over keyframes (its fitness has no `keyframes`)")
            .with_hint("wire the `result` of a `pso` whose fitness has `keyframes: { joints: [...] }`"));
    };
    serde_json::from_value(k.clone()).map_err(|e| StageError::invalid(format!("the `pso` result's keyframes do not read: {e}")))
}
