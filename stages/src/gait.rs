//! `gait`: an open-loop walk for the Nao from walk parameters (step length, height and period, hip roll
//! compensation, torso forward offset, lateral sway; see `algo::gait` for the motion and the leg inverse
//! kinematics), as a servo trajectory of the leg joints with the arms held down, within the robot's joint limits.
//! `simulate` with `initial: standing` plays it and measures how far the robot walked. With a `pso` result as
//! `best` (a search over walk parameters), the parameters named in `from_pso` take its best values: the optimized
//! walk, ready to replay; its parameters, as built, are the stage's metrics (in the report). Pure.
//!
//! ```yaml
//! walk:
//!   kind: gait
//!   inputs: { robot: robot/robot }
//!   params: { step_length: 0.04, step_height: 0.015, step_period: 0.5 }
//! ```

use crate::algo::gait::{Legs, Walk, trajectory};
use crate::typed::TypedStage;
use crate::algo::gait::WalkParam;
use crate::types::{JointCsv, Metrics, PsoResult, RobotModel, ServoTrajectory};
use pipeline::{ParamError, Port, StageContext, StageError};

pub struct Gait;

impl TypedStage for Gait {
    type Params = Walk;
    const KIND: &'static str = "gait";
    const VERSION: u32 = 2;
    const SUMMARY: &'static str = "An open-loop walk for the Nao's legs from walk parameters, by leg inverse kinematics";
    const INPUTS: &'static [Port] = &[
        Port::new::<RobotModel>("robot", "the robot (the Nao), for its legs and joint limits"),
        Port::new::<PsoResult>("best", "a `pso` result over walk parameters; its best sets `from_pso`").optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<ServoTrajectory>("trajectory", "servo angles over time"),
        Port::new::<JointCsv>("csv", "the trajectory as CSV (`t`, `j.NAME` in rad)"),
        Port::new::<Metrics>("metrics", "the walk parameters the trajectory was built from (after `best`)"),
    ];

    fn validate(w: &Walk) -> Vec<ParamError> {
        let mut e = Vec::new();
        for (k, v, lo, hi) in [
            ("step_length", w.step_length, -0.2, 0.2),
            ("step_height", w.step_height, 0.0, 0.1),
            ("step_period", w.step_period, 0.1, 5.0),
            ("hip_roll", w.hip_roll, -0.5, 0.5),
            ("torso_offset", w.torso_offset, -0.1, 0.1),
            ("sway", w.sway, -0.1, 0.1),
            ("step_turn", w.step_turn, -0.5, 0.5),
            ("hip_height", w.hip_height, 0.05, 0.2029),
            ("crouch_secs", w.crouch_secs, 0.1, 10.0),
            ("walk_secs", w.walk_secs, 0.1, 600.0),
            ("rate_hz", w.rate_hz, 1.0, 1000.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                e.push(ParamError::new(&[k], format!("`{k}` must be in [{lo}, {hi}], got {v}")));
            }
        }
        e
    }

    fn compute(w: &Walk, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let robot: RobotModel = ctx.input("robot")?;
        let best: Option<PsoResult> = ctx.input_opt("best")?;
        let tuned;
        let w = match best {
            Some(b) => {
                if b.best.len() != w.from_pso.len() {
                    return Err(StageError::invalid(format!(
                        "the `pso` result has {} values, but `from_pso` names {} parameters",
                        b.best.len(),
                        w.from_pso.len()
                    ))
                    .with_hint("set `from_pso` to that `pso`'s `walk.search`"));
                }
                tuned = w.with(&w.from_pso, &b.best);
                &tuned
            }
            None => w,
        };
        let legs = Legs::of(&robot).map_err(StageError::invalid)?;
        let limits = |n: &str| robot.joint(n).map(|k| (robot.joints[k].lower(), robot.joints[k].upper()));
        let t = trajectory(w, &legs, &limits).map_err(|e| {
            StageError::invalid(e.to_string()).with_hint("a shorter step, a lower step or a higher `hip_height` keeps the legs within reach and limits")
        })?;
        let values = w.values(&WalkParam::ALL);
        let metrics = Metrics { values: WalkParam::ALL.iter().map(|p| p.name().to_owned()).zip(values).collect() };
        ctx.output("metrics", &metrics)?;
        ctx.output("csv", &JointCsv(crate::control_points::servo_csv(&t).into_bytes()))?;
        ctx.output("trajectory", &t)
    }
}
