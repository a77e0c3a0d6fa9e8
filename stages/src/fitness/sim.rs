//! The `sim` fitness: each candidate's servo trajectory played on the simulated robot (`algo::sim`), scored by
//! `rollover`, `standup`, `walk_distance` or `walk_time` (formulas in the `simulate` stage's documentation). One world per evaluation, so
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
    /// From standing: the torso's forward travel less the drift and tilt penalties (m), 0 when it tilted more
    /// than 60° at any time (formula in the `simulate` stage's documentation).
    WalkDistance,
    /// From standing: (the set distance − the penalties when it was reached) / the time to reach it (m/s), 0 when
    /// the robot fell or never got there.
    WalkTime,
    /// −(the distance from `reach.link` to `reach.target` at the end) (m).
    Reach,
}

/// What the scores need besides the run: how walks are scored, and the point to reach.
#[derive(Clone, Copy)]
pub(crate) struct Scoring<'a> {
    pub walk: &'a crate::simulate::WalkScoring,
    pub reach: Option<&'a crate::simulate::ReachTarget>,
}

/// A walk searched by `pso`: the baseline gait and which of its parameters the candidate vector sets, in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WalkSearch {
    /// The hand-set gait (the `gait` stage's params; defaults where left out). It is the first particle.
    #[serde(default)]
    pub baseline: crate::algo::gait::Walk,
    /// The parameters searched, in the order of `lower` and `upper`.
    pub search: Vec<crate::algo::gait::WalkParam>,
    /// How the walk is scored (target distance, drift and tilt penalties; `simulate`'s `walk_score`).
    #[serde(default, skip_serializing_if = "crate::simulate::WalkScoring::is_default")]
    pub score: crate::simulate::WalkScoring,
}

impl WalkSearch {
    pub fn start(&self) -> Vec<f64> {
        self.baseline.values(&self.search)
    }
    pub fn walk(&self, x: &[f64]) -> crate::algo::gait::Walk {
        self.baseline.with(&self.search, x)
    }
}

/// The walk of a `pso` over gait parameters: the search, and the robot's legs and limits.
pub(crate) struct GaitSpace {
    pub search: WalkSearch,
    pub model: crate::algo::robot::RobotModel,
}

/// The motion of a `pso` over keyframe postures: the search, and the robot's joint limits.
pub(crate) struct KeyframeSpace {
    pub search: crate::algo::keyframes::Keyframes,
    pub model: crate::algo::robot::RobotModel,
}

pub(crate) struct SimFitness {
    pub urdf: String,
    pub robot: String,
    pub initial: InitialPose,
    pub score: Score,
    pub settings: Settings,
    /// When set, a candidate is a vector of walk parameters, not control points.
    pub gait: Option<GaitSpace>,
    /// When set, a candidate is a vector of keyframe angles and durations.
    pub keyframes: Option<KeyframeSpace>,
    /// The point to reach, for `reach`.
    pub reach: Option<crate::simulate::ReachTarget>,
}

impl SimFitness {
    /// The candidate's motion played in the world `settings` (the fitness's own, or a perturbed copy).
    pub(crate) fn run_in(&self, c: &Candidate<'_>, settings: &Settings) -> Result<crate::algo::sim::Run, Failure> {
        let walked;
        let t = match (&self.gait, &self.keyframes, c.trajectory) {
            (None, Some(k), _) => {
                walked = k.search.trajectory(c.x, &k.model).map_err(|e| Failure::Fatal(StageError::invalid(e)))?;
                &walked
            }
            (Some(g), _, _) => {
                let legs = crate::algo::gait::Legs::of(&g.model).map_err(|e| Failure::Fatal(StageError::invalid(e)))?;
                let model = &g.model;
                let limits = |n: &str| model.joint(n).map(|k| (model.joints[k].lower(), model.joints[k].upper()));
                walked = crate::algo::gait::trajectory(&g.search.walk(c.x), &legs, &limits)
                    .map_err(|e| Failure::Candidate(e.to_string()))?;
                &walked
            }
            (None, None, Some(t)) => t,
            (None, None, None) => {
                return Err(Failure::Fatal(
                    StageError::invalid(
                        "a `sim` fitness scores motions: `pso` needs control points, a `walk` or `keyframes`",
                    )
                    .with_hint("wire `inputs: { start: points/points }` from a `control_points` stage"),
                ));
            }
        };
        match simulate(&self.urdf, t, self.initial, settings) {
            Ok(run) => Ok(run),
            Err(e @ SimError::Unstable { .. }) => Err(Failure::Candidate(e.to_string())),
            Err(e) => Err(Failure::Fatal(crate::simulate::sim_error(&e, &self.robot))),
        }
    }

    /// A run's `s` score, with this fitness's walk scoring and point to reach.
    pub(crate) fn score_of(&self, s: Score, run: &crate::algo::sim::Run) -> Result<f64, StageError> {
        let walk = self.gait.as_ref().map(|g| g.search.score.clone()).unwrap_or_default();
        score(s, run, &Scoring { walk: &walk, reach: self.reach.as_ref() })
    }

    /// Whether a candidate is a vector alone (keyframes, a walk), not control points that need the search's start.
    pub(crate) fn self_contained(&self) -> bool {
        self.gait.is_some() || self.keyframes.is_some()
    }
}

impl Fitness for SimFitness {
    fn evaluate(&self, c: &Candidate<'_>, _: &(dyn Fn() -> bool + Sync)) -> Result<f64, Failure> {
        let run = self.run_in(c, &self.settings)?;
        self.score_of(self.score, &run).map_err(Failure::Fatal)
    }
    fn expensive(&self) -> bool {
        true
    }
}

/// A run's score.
pub(crate) fn score(s: Score, run: &crate::algo::sim::Run, scoring: &Scoring<'_>) -> Result<f64, StageError> {
    let walk = scoring.walk;
    Ok(match s {
        Score::Rollover => crate::simulate::rollover_score(run),
        Score::Standup => crate::simulate::standup_score(run),
        Score::WalkDistance => crate::simulate::walk(run, walk).map_or(0.0, |w| w.distance_score(walk)),
        Score::WalkTime => crate::simulate::walk(run, walk).map_or(0.0, |w| w.time_score(walk)),
        Score::Reach => {
            let target = scoring.reach.ok_or_else(|| {
                StageError::invalid("the `reach` score needs a point to reach")
                    .with_hint("add `reach: { link: r_gripper, target: [x, y, z] }`")
            })?;
            -target.distances(run)?.0
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::gait::WalkParam;

    #[test]
    fn a_walk_candidate_sets_the_searched_parameters_in_order() {
        let s = WalkSearch {
            baseline: crate::algo::gait::Walk::default(),
            search: vec![WalkParam::StepPeriod, WalkParam::Sway],
            score: crate::simulate::WalkScoring::default(),
        };
        assert_eq!(s.start(), vec![0.5, 0.01]);
        let w = s.walk(&[0.3, 0.02]);
        assert_eq!((w.step_period, w.sway, w.step_length), (0.3, 0.02, 0.04));
    }
}
