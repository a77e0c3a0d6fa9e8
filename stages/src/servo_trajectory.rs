//! `servo_trajectory`: the servo angles of control points, as `control_points` rebuilds them (PCHIP in latent
//! space, inverse PCA, joint limits), with the latent values replaced by the best that `pso` found: the optimized
//! motion, ready to replay or to save for the robot. Pure.
//!
//! ```yaml
//! optimized:
//!   kind: servo_trajectory
//!   inputs: { points: points/points, best: pso/result }
//! ```

use crate::typed::TypedStage;
use crate::types::{ControlPoints, JointCsv, PsoResult, ServoTrajectory};
use pipeline::{Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct ServoTrajectoryStage;

/// `servo_trajectory` has no params.
#[derive(Clone, Debug, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {}

impl TypedStage for ServoTrajectoryStage {
    type Params = Params;
    const KIND: &'static str = "servo_trajectory";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "The servo trajectory of control points, optionally with the values `pso` found";
    const INPUTS: &'static [Port] = &[
        Port::new::<ControlPoints>("points", "control points (from `control_points`)"),
        Port::new::<PsoResult>("best", "a `pso` result over these control points; its best replaces their values").optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "servo angles over time"),
        Port::new::<JointCsv>("csv", "the trajectory as CSV (`t`, `j.NAME` in rad)"),
    ];

    fn compute(_: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let cp: ControlPoints = ctx.input("points")?;
        let best: Option<PsoResult> = ctx.input_opt("best")?;
        let t = trajectory(&cp, best.as_ref())?;
        ctx.output("csv", &JointCsv(crate::control_points::servo_csv(&t).into_bytes()))?;
        ctx.output("trajectory", &t)
    }
}

/// The control points' trajectory, with `best`'s vector as their latent values when given.
pub fn trajectory(cp: &ControlPoints, best: Option<&PsoResult>) -> Result<ServoTrajectory, StageError> {
    let Some(r) = best else { return Ok(crate::control_points::servo(cp, &cp.points)) };
    let k = cp.basis.components.len();
    if k == 0 || r.best.len() != cp.points.len() * k {
        return Err(StageError::new(format!(
            "the `pso` result has {} numbers, and {} control points of {k} latent coordinates need {}",
            r.best.len(),
            cp.points.len(),
            cp.points.len() * k
        ))
        .with_hint("wire the `pso` stage whose `start` is these control points"));
    }
    Ok(crate::control_points::servo_of_vector(cp, &r.best))
}
