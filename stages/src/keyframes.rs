//! `keyframes`: the whole-body motion of a `pso` search over keyframe postures (`fitness.keyframes`): the robot
//! starts in the `rest` posture and moves into each keyframe the best candidate holds by a minimum-jerk submovement
//! of its duration, then holds the last (`algo::keyframes`), as a servo trajectory of the Nao's 25 motors within
//! the robot's limits; the keyframes' angles and durations are the stage's metrics (in the report). Its params
//! are the search's, so that the rebuilt motion is the one that was scored. Pure.
//!
//! ```yaml
//! roll:
//!   kind: keyframes
//!   inputs: { robot: robot/robot, best: pso/result }
//!   params: { joints: [HeadYaw, LHipPitch, RHipPitch], keys: 3, durations: [0.2, 1.2] }
//! ```

use crate::algo::keyframes::Keyframes;
use crate::typed::TypedStage;
use crate::types::{JointCsv, Metrics, PsoResult, RobotModel, ServoTrajectory};
use pipeline::{ParamError, Port, StageContext, StageError};

pub struct KeyframesStage;

impl TypedStage for KeyframesStage {
    type Params = Keyframes;
    const KIND: &'static str = "keyframes";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "The whole-body motion through the keyframe postures that `pso` found";
    const INPUTS: &'static [Port] = &[
        Port::new::<RobotModel>("robot", "the robot (the Nao), for its joint limits"),
        Port::new::<PsoResult>("best", "a `pso` result over these keyframes (`fitness.keyframes` as in these params)"),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "servo angles over time"),
        Port::new::<JointCsv>("csv", "the trajectory as CSV (`t`, `j.NAME` in rad)"),
        Port::new::<Metrics>("metrics", "each keyframe's duration and angles (`keyK.secs`, `keyK.JOINT`)"),
    ];

    fn validate(k: &Keyframes) -> Vec<ParamError> {
        k.check()
            .into_iter()
            .map(|i| ParamError::new(&i.field.iter().map(String::as_str).collect::<Vec<_>>(), i.message))
            .collect()
    }

    fn compute(k: &Keyframes, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let robot: RobotModel = ctx.input("robot")?;
        let best: PsoResult = ctx.input("best")?;
        if best.best.len() != k.dims() {
            return Err(StageError::invalid(format!(
                "the `pso` result has {} values, and {} keyframes of {} joints with their durations need {}",
                best.best.len(),
                k.keys,
                k.joints.len(),
                k.dims()
            ))
            .with_hint("give this stage the `fitness.keyframes` of that `pso`"));
        }
        let t = k.trajectory(&best.best, &robot).map_err(|e| StageError::invalid(e).with_hint("a keyframe motion sets the Nao's motors"))?;
        ctx.output("metrics", &Metrics { values: k.named(&best.best).into_iter().collect() })?;
        ctx.output("csv", &JointCsv(crate::control_points::servo_csv(&t).into_bytes()))?;
        ctx.output("trajectory", &t)
    }
}
