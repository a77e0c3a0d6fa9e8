//! The `sim` fitness: each candidate's servo trajectory played on the simulated robot (`algo::sim`), scored by
//! `rollover` or `standup` (formulas in the `simulate` stage's documentation). One world per evaluation, so
//! evaluations run in parallel and never share state.

use super::{Candidate, Failure, Fitness};
use crate::algo::sim::{InitialPose, Settings, SimError, simulate};
use pipeline::StageError;
use serde::{Deserialize, Serialize};

/// What a simulated candidate is scored by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Score {
    /// (1 − z of the torso's front axis at the end) / 2: 0 on the back, ½ on a side, 1 on the front.
    Rollover,
    /// The head height at the end (m), 0 when the torso ends tilted more than 60°.
    Standup,
}

pub(crate) struct SimFitness {
    pub urdf: String,
    pub robot: String,
    pub initial: InitialPose,
    pub score: Score,
    pub settings: Settings,
}

impl Fitness for SimFitness {
    fn evaluate(&self, c: &Candidate<'_>, _: &(dyn Fn() -> bool + Sync)) -> Result<f64, Failure> {
        let Some(t) = c.trajectory else {
            return Err(Failure::Fatal(
                StageError::invalid("a `sim` fitness scores motions: `pso` needs control points")
                    .with_hint("wire `inputs: { start: points/points }` from a `control_points` stage"),
            ));
        };
        match simulate(&self.urdf, t, self.initial, &self.settings) {
            Ok(run) => Ok(match self.score {
                Score::Rollover => crate::simulate::rollover_score(&run),
                Score::Standup => crate::simulate::standup_score(&run),
            }),
            Err(e @ SimError::Unstable { .. }) => Err(Failure::Candidate(e.to_string())),
            Err(e) => Err(Failure::Fatal(crate::simulate::sim_error(&e, &self.robot))),
        }
    }
    fn expensive(&self) -> bool {
        true
    }
}
