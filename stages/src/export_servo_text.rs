//! `export_servo_text`: writes a joint motion (`trajectory` from `servo_trajectory`, or `joints` from `ik`) as the
//! robot's servo text log (`docs/robot-text-logs.md`: a header `t` and the joint names, then one whitespace-separated
//! line per time), what the robot-side player reads. Numbers are written in their shortest round-trip form, so
//! `load_robot_text` reads back the same bits.
//!
//! ```yaml
//! servo:
//!   kind: export_servo_text
//!   inputs: { trajectory: optimized/trajectory }
//! ```

use crate::algo::robot_text;
use crate::typed::TypedStage;
use crate::types::{JointTrajectory, ServoText, ServoTrajectory};
use pipeline::{Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct ExportServoText;

/// Params of `export_servo_text` (none).
#[derive(Clone, Debug, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl TypedStage for ExportServoText {
    type Params = Params;
    const KIND: &'static str = "export_servo_text";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Writes a joint motion as the robot's servo text log";
    const INPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "a servo trajectory").optional(),
        Port::new::<JointTrajectory>("joints", "a chain's joint trajectory from `ik`").optional(),
    ];
    const OUTPUTS: &'static [Port] = &[Port::new::<ServoText>("servo", "the servo log")];

    fn compute(_: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let text = match (ctx.input_opt::<ServoTrajectory>("trajectory")?, ctx.input_opt::<JointTrajectory>("joints")?) {
            (Some(t), None) => {
                robot_text::write(&t.joint_names, &t.time_secs, &t.positions, "servo log written by lfd\nt in s, angles in rad")
            }
            (None, Some(t)) => robot_text::write(
                &t.joint_names,
                &t.time_secs,
                &t.positions,
                &format!("servo log written by lfd: {} chain {} -> {}\nt in s, angles in rad", t.robot, t.base, t.tip),
            ),
            _ => return Err(StageError::invalid("`export_servo_text` takes exactly one of `trajectory` and `joints`")),
        };
        ctx.output("servo", &ServoText(text.into_bytes()))
    }
}
