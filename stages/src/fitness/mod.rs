//! Fitness functions for `pso`, by name, behind one trait: the standard benchmarks, an external program
//! (`command`), and (with the simulator) scores from a physics simulation. A fitness scores one candidate; `pso`
//! decides the order, the threads and the memo.

mod command;
#[cfg(feature = "sim")]
mod sim;

pub(crate) use command::CommandFitness;
#[cfg(feature = "sim")]
pub(crate) use sim::{
    GaitSpace, KeyframeSpace, Score as SimScore, Scoring, SimFitness, WalkSearch, score as sim_score,
};

use crate::algo::pso::Benchmark;
use crate::types::ServoTrajectory;

/// One candidate to score.
#[derive(Clone, Copy)]
pub(crate) struct Candidate<'a> {
    /// Running number of the evaluation within the run (iteration × particles + particle).
    pub id: usize,
    pub iteration: usize,
    pub particle: usize,
    /// The vector being optimized.
    pub x: &'a [f64],
    /// For control points: the servo trajectory they rebuild.
    pub trajectory: Option<&'a ServoTrajectory>,
}

/// Why a candidate has no fitness.
#[derive(Debug)]
pub(crate) enum Failure {
    /// This candidate failed (a timeout, a crash, a malformed or non-finite answer): recorded, and the run goes on.
    Candidate(String),
    /// The fitness cannot work at all (its program does not start): the stage fails.
    Fatal(pipeline::StageError),
}

/// Scores candidates. Implementations must be pure functions of the candidate (so that evaluation order and
/// thread count do not matter) and must return promptly once `cancelled()` is true.
pub(crate) trait Fitness: Sync {
    fn evaluate(&self, c: &Candidate<'_>, cancelled: &(dyn Fn() -> bool + Sync)) -> Result<f64, Failure>;
    /// Worth keeping in the memo and checkpointing after every iteration (a program or a simulation; not a
    /// closed-form benchmark, which is faster to recompute than to store).
    fn expensive(&self) -> bool;
}

impl Fitness for Benchmark {
    fn evaluate(&self, c: &Candidate<'_>, _: &(dyn Fn() -> bool + Sync)) -> Result<f64, Failure> {
        Ok(self.eval(c.x))
    }
    fn expensive(&self) -> bool {
        false
    }
}
