//! `pick`: the most robust of a simulated `pso` search's best candidates. The best of one search is often a motion
//! that works only in the exact world it was scored in, while another particle's best, nearly as good there, holds
//! in perturbed ones. This stage takes each particle's best evaluation from the search's log, the `candidates`
//! best of them (by the search's fitness), replays each in `robustness.worlds` perturbed worlds (friction, motor
//! gains and link masses scaled as `simulate`'s `robustness` does, drawn from this stage's seed) and gives the
//! search's result back with `best` set to the candidate that succeeds in the most worlds (ties: the higher worst
//! score, then the higher median, then the better search fitness). Its worlds are drawn from its own seed, so a
//! `simulate` with `robustness` after it checks the pick on worlds it was not chosen on.
//!
//! Each candidate is first replayed in the search's own world, and its score must equal the one in the log bit for
//! bit: a `robot` other than the search's is an error, not a silent re-scoring of another robot. A search over
//! control points needs its `start` wired here too (the same `control_points` output the `pso` was given; its
//! values must be the search's start): a candidate's motion is rebuilt from it. A keyframe or walk search, whose
//! candidates are whole motions, is refused a `start`. When
//! `robustness.score` is the search's own score, a particle's best that does not reach `success` in the search's
//! world is no candidate; when none does, the search's result goes on unchanged. A world succeeds when the score
//! reaches `success` (every simulated score is higher-is-better), whatever the search's `goal`. Pure.
//!
//! ```yaml
//! pick:
//!   kind: pick
//!   inputs: { search: pso/result }   # and `start: points/points` for a control-point search
//!   params:
//!     robot: robots/nao.urdf
//!     candidates: 6
//!     robustness: { score: rollover, success: 0.9, worlds: 8 }
//! ```

use crate::fitness::{Candidate, Failure};
use crate::simulate::Robustness;
use crate::typed::TypedStage;
use crate::types::{ControlPoints, Metrics, PsoResult, ServoTrajectory};
use pipeline::{ParamError, Port, Resources, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

pub struct Pick;

/// Params of `pick`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The search's robot (its URDF, relative to the experiment): the one its `fitness.robot` names.
    pub robot: String,
    /// How many particles' bests are re-scored (1 to 100, default 6).
    #[serde(default = "d_candidates")]
    #[schemars(range(min = 1, max = 100))]
    pub candidates: usize,
    /// The perturbed worlds and what counts as a success in one (`simulate`'s `robustness`).
    pub robustness: Robustness,
}

fn d_candidates() -> usize {
    6
}

/// One re-scored candidate.
#[derive(Clone, Debug)]
struct Scored {
    /// Its place in the search's log.
    entry: usize,
    fitness: f64,
    successes: usize,
    worst: f64,
    median: f64,
}

impl TypedStage for Pick {
    type Params = Params;
    const KIND: &'static str = "pick";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "The candidate of a simulated `pso` search that holds in the most perturbed worlds";
    const INPUTS: &'static [Port] = &[
        Port::new::<PsoResult>("search", "the `result` of a `pso` with a `sim` fitness"),
        Port::new::<ControlPoints>("start", "the control points the search started from (a control-point search only)")
            .optional(),
    ];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<PsoResult>("result", "the search's result with `best` set to the pick"),
        Port::new::<Metrics>(
            "metrics",
            "the pick's rank, success rate, worst and median score, and each candidate's (`candK.*`)",
        ),
    ];

    /// The replays run in parallel: a core each, up to 8.
    fn resources(p: &Params) -> Resources {
        let runs = p.candidates * (p.robustness.worlds + 1);
        Resources { cores: u32::try_from(runs.clamp(1, 8)).unwrap_or(8), memory_mb: 2048, time_minutes: 60 }
    }

    fn files(p: &Params) -> Vec<String> {
        vec![p.robot.clone()]
    }

    fn randomized(_: &Params) -> bool {
        true
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = p.robustness.check(&["robustness"]);
        if !(1..=100).contains(&p.candidates) {
            e.push(ParamError::new(&["candidates"], format!("`candidates` must be in 1..=100, got {}", p.candidates)));
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let search: PsoResult = ctx.input("search")?;
        let spec: crate::pso::FitnessSpec = serde_json::from_value(search.fitness.clone())
            .map_err(|e| StageError::invalid(format!("the `pso` result's fitness does not read: {e}")))?;
        if spec.sim.is_none() {
            return Err(not_simulated());
        }
        if spec.robot.as_deref() != Some(p.robot.as_str()) {
            return Err(StageError::invalid(format!(
                "`robot` is `{}`, and the search was scored on `{}`",
                p.robot,
                spec.robot.as_deref().unwrap_or("no robot")
            ))
            .with_hint("give `pick` the URDF the `pso` fitness names"));
        }
        if p.robustness.score == crate::fitness::SimScore::Reach && spec.reach.is_none() {
            return Err(StageError::invalid("a `reach` robustness score needs the search's point to reach")
                .with_hint("the `pso` fitness has no `reach: { link, target }`: score the pick by what the search scored"));
        }
        let urdf = crate::simulate::urdf_text(ctx.files, &p.robot)?;
        let model = crate::algo::robot::parse_urdf(&urdf)
            .map_err(|e| StageError::invalid(format!("`{}`: {e}", p.robot)))?;
        let fitness = crate::pso::sim_fitness(&spec, p.robot.clone(), urdf, Some(model));
        let points = start_of(&search, ctx.input_opt("start")?, fitness.self_contained())?;
        let motion = Motion { fitness: &fitness, search: &search, points: points.as_ref() };
        let maximize = search.goal == "maximize";
        // Scored as the search was, a candidate that fails in the search's own world is not worth replaying in
        // others: only those that reach `success` there are candidates. None may: the search's best goes on.
        let floor = (p.robustness.score == fitness.score).then_some(p.robustness.success);
        let entries = candidates(&search, maximize, p.candidates, floor);
        if entries.is_empty() {
            if floor.is_none() || !search.best_fitness.is_finite() {
                return Err(StageError::new("the search has no successful evaluation to pick from"));
            }
            let values = [("candidates".to_owned(), 0.0), ("search.best_fitness".to_owned(), search.best_fitness)];
            ctx.output("metrics", &Metrics { values: values.into_iter().collect() })?;
            return ctx.output("result", &search);
        }
        let seed = ctx.seed()?;
        let by = p.robustness.perturbation();
        // In the search's own world first: the check that this is the search's robot, and the link count the
        // perturbed worlds scale.
        let nominal = ctx.par_map(&entries, |&i| replay(&motion, i, ctx));
        let nominal = nominal.into_iter().collect::<Result<Vec<_>, _>>()?;
        for (&i, (_, score)) in entries.iter().zip(&nominal) {
            let logged = search.log[i].fitness.unwrap_or(f64::NAN);
            if score.to_bits() != logged.to_bits() {
                return Err(StageError::new(format!(
                    "iteration {} particle {} scores {score} on `{}` in the search's world, and the search logged {logged}",
                    search.log[i].iteration, search.log[i].particle, p.robot
                ))
                .with_hint(mismatch_hint(points.is_some())));
            }
        }
        let links = nominal[0].0;
        let jobs: Vec<(usize, u64)> =
            entries.iter().flat_map(|&i| (0..p.robustness.worlds as u64).map(move |w| (i, w))).collect();
        let scores = ctx.par_map(&jobs, |&(i, w)| {
            if ctx.cancelled() {
                return Err(StageError::cancelled());
            }
            let settings = fitness.settings.perturbed(&by, links, seed, w);
            let run = motion.run(i, &settings, &format!("perturbed world {w}"))?;
            fitness.score_of(p.robustness.score, &run)
        });
        let scores = scores.into_iter().collect::<Result<Vec<_>, _>>()?;
        let worlds = p.robustness.worlds;
        let mut scored: Vec<Scored> = entries
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let s = &scores[k * worlds..(k + 1) * worlds];
                Scored {
                    entry: i,
                    fitness: search.log[i].fitness.unwrap_or(f64::NAN),
                    successes: s.iter().filter(|v| **v >= p.robustness.success).count(),
                    worst: s.iter().copied().fold(f64::INFINITY, f64::min),
                    median: crate::simulate::median(s),
                }
            })
            .collect();
        let chosen = (0..scored.len()).max_by(|&a, &b| better(&scored[a], &scored[b]).then(b.cmp(&a))).unwrap_or(0);
        let mut metrics = Metrics { values: std::collections::BTreeMap::new() };
        let put = |m: &mut Metrics, k: String, v: f64| {
            m.values.insert(k, v);
        };
        for (k, s) in scored.iter().enumerate() {
            put(&mut metrics, format!("cand{k}.fitness"), s.fitness);
            put(&mut metrics, format!("cand{k}.success_rate"), s.successes as f64 / worlds as f64);
            put(&mut metrics, format!("cand{k}.worst"), s.worst);
            put(&mut metrics, format!("cand{k}.median"), s.median);
        }
        let pick = scored.swap_remove(chosen);
        put(&mut metrics, "candidates".to_owned(), entries.len() as f64);
        put(&mut metrics, "pick.rank".to_owned(), chosen as f64);
        put(&mut metrics, "pick.fitness".to_owned(), pick.fitness);
        put(&mut metrics, "pick.success_rate".to_owned(), pick.successes as f64 / worlds as f64);
        put(&mut metrics, "pick.worst".to_owned(), pick.worst);
        put(&mut metrics, "pick.median".to_owned(), pick.median);
        put(&mut metrics, "search.best_fitness".to_owned(), search.best_fitness);
        let mut result = search.clone();
        result.best.clone_from(&search.log[pick.entry].x);
        result.best_fitness = pick.fitness;
        ctx.output("metrics", &metrics)?;
        ctx.output("result", &result)
    }
}

/// `a` against `b`: more successes, then a higher worst score, then a higher median (the search's order breaks the
/// remaining ties).
fn better(a: &Scored, b: &Scored) -> Ordering {
    a.successes.cmp(&b.successes).then(a.worst.total_cmp(&b.worst)).then(a.median.total_cmp(&b.median))
}

/// The log entries of the `n` best particles' bests that reach `floor` (when given), best first (ties: the earlier
/// evaluation).
fn candidates(search: &PsoResult, maximize: bool, n: usize, floor: Option<f64>) -> Vec<usize> {
    let mut best_of: std::collections::BTreeMap<usize, usize> = std::collections::BTreeMap::new();
    let sign = if maximize { 1.0 } else { -1.0 };
    for (i, e) in search.log.iter().enumerate() {
        let Some(f) = e.fitness.filter(|f| f.is_finite()) else { continue };
        let slot = best_of.entry(e.particle).or_insert(i);
        let held = search.log[*slot].fitness.unwrap_or(f64::NAN);
        if sign * f > sign * held {
            *slot = i;
        }
    }
    let reaches = |i: &usize| floor.is_none_or(|f| search.log[*i].fitness.is_some_and(|v| v >= f));
    let mut entries: Vec<usize> = best_of.into_values().filter(reaches).collect();
    entries.sort_by(|&a, &b| {
        let (fa, fb) = (search.log[a].fitness.unwrap_or(f64::NAN), search.log[b].fitness.unwrap_or(f64::NAN));
        (sign * fb).total_cmp(&(sign * fa)).then(a.cmp(&b))
    });
    entries.truncate(n);
    entries
}

/// The control points a search's candidates are rebuilt from: needed (and checked against the search's start) for
/// a control-point search, refused for one whose candidates are whole motions.
fn start_of(
    search: &PsoResult,
    points: Option<ControlPoints>,
    self_contained: bool,
) -> Result<Option<ControlPoints>, StageError> {
    match (points, self_contained) {
        (None, true) => Ok(None),
        (Some(_), true) => Err(StageError::invalid("`start` is wired, and the search's candidates are whole motions")
            .with_hint("a keyframe or walk search rebuilds its motions itself: drop `start` from `pick`'s inputs")),
        (None, false) => Err(StageError::invalid("the search is over control points, and `pick` has no `start`")
            .with_hint("wire the `pso`'s own start: `inputs: { search: pso/result, start: points/points }`")),
        (Some(cp), false) => {
            let values: Vec<f64> = cp.points.iter().flatten().copied().collect();
            let same = search.start.as_ref().is_some_and(|s| {
                s.len() == values.len() && s.iter().zip(&values).all(|(a, b)| a.to_bits() == b.to_bits())
            });
            if !same {
                return Err(StageError::invalid("`start` is not the control points the search started from")
                    .with_hint("wire the same `control_points` output that the `pso` takes as its `start`"));
            }
            Ok(Some(cp))
        }
    }
}

/// What to do about a candidate that does not replay to its logged score; with control points, they may be the cause.
fn mismatch_hint(control_points: bool) -> String {
    let build = "the search was scored by another build of the simulator or on another machine (its last bits can \
                 differ between CPUs): pick where the search ran, or search again with this build";
    if control_points {
        format!(
            "`start` may be other control points with the same values (another basis, times or joint limits): wire \
             the `pso`'s own `start`; otherwise {build}"
        )
    } else {
        build.to_owned()
    }
}

/// What a log entry's motion is made from: the fitness, the search, and its control points when it has them.
struct Motion<'a> {
    fitness: &'a crate::fitness::SimFitness,
    search: &'a PsoResult,
    points: Option<&'a ControlPoints>,
}

impl Motion<'_> {
    /// Log entry `i` played in the world `settings`; `world` names that world in an error.
    fn run(&self, i: usize, settings: &crate::algo::sim::Settings, world: &str) -> Result<crate::algo::sim::Run, StageError> {
        let e = &self.search.log[i];
        let trajectory: Option<ServoTrajectory> =
            self.points.map(|cp| crate::control_points::servo_of_vector(cp, &e.x));
        let c = Candidate { id: i, iteration: e.iteration, particle: e.particle, x: &e.x, trajectory: trajectory.as_ref() };
        self.fitness
            .run_in(&c, settings)
            .map_err(|f| failure(f, &format!("iteration {} particle {} in {world}", e.iteration, e.particle)))
    }
}

/// Entry `i` replayed in the search's world: the run's link count and the search's score of it.
fn replay(motion: &Motion<'_>, i: usize, ctx: &StageContext<'_>) -> Result<(usize, f64), StageError> {
    if ctx.cancelled() {
        return Err(StageError::cancelled());
    }
    let run = motion.run(i, &motion.fitness.settings, "the search's world")?;
    Ok((run.link_names.len(), motion.fitness.score_of(motion.fitness.score, &run)?))
}

/// A replay that has no result fails the pick, naming the candidate and the world: a ranking with a world left out
/// would compare the candidates on different worlds.
fn failure(f: Failure, which: &str) -> StageError {
    match f {
        Failure::Candidate(why) => StageError::new(format!("the replay of {which} failed: {why}"))
            .with_hint("an unstable world is the simulator's limit, not the candidate's: try fewer or smaller perturbations"),
        Failure::Fatal(e) => e,
    }
}

fn not_simulated() -> StageError {
    StageError::invalid("`pick` re-scores a search with a simulated fitness, and this `pso` result has no `sim`")
        .with_hint("wire the `result` of a `pso` whose fitness is `{ sim: rollover, robot: …, initial: … }`")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::PsoEvaluation;

    fn result(log: &[(usize, usize, Option<f64>)]) -> PsoResult {
        PsoResult {
            goal: "maximize".into(),
            fitness: serde_json::json!({}),
            lower: vec![0.0],
            upper: vec![1.0],
            start: None,
            start_fitness: None,
            best: vec![0.0],
            best_fitness: 0.0,
            stopped: "budget".into(),
            iterations: 1,
            evaluations: log.len(),
            failed: 0,
            trace: vec![],
            log: log
                .iter()
                .map(|&(iteration, particle, fitness)| PsoEvaluation {
                    iteration,
                    particle,
                    x: vec![fitness.unwrap_or(0.0)],
                    fitness,
                    failure: None,
                })
                .collect(),
        }
    }

    #[test]
    fn the_candidates_are_each_particles_best_best_first_and_failures_never_count() {
        // Particle 0's best is entry 2 (0.9), particle 1's entry 1 (0.7), particle 2 only failed.
        let r = result(&[(0, 0, Some(0.5)), (0, 1, Some(0.7)), (1, 0, Some(0.9)), (1, 1, Some(0.6)), (0, 2, None)]);
        assert_eq!(candidates(&r, true, 6, None), vec![2, 1]);
        assert_eq!(candidates(&r, true, 1, None), vec![2]);
        // Only those that reach the floor.
        assert_eq!(candidates(&r, true, 6, Some(0.8)), vec![2]);
        assert_eq!(candidates(&r, true, 6, Some(0.95)), Vec::<usize>::new());
        // Minimizing: particle 0's best is entry 0 (0.5), particle 1's entry 3 (0.6).
        assert_eq!(candidates(&r, false, 6, None), vec![0, 3]);
        // A tie goes to the earlier evaluation.
        let tie = result(&[(0, 0, Some(1.0)), (0, 1, Some(1.0))]);
        assert_eq!(candidates(&tie, true, 6, None), vec![0, 1]);
    }

    #[test]
    fn more_successes_win_then_the_worst_then_the_median() {
        let s = |successes, worst, median| Scored { entry: 0, fitness: 1.0, successes, worst, median };
        assert_eq!(better(&s(8, 0.1, 0.9), &s(7, 0.9, 1.0)), Ordering::Greater);
        assert_eq!(better(&s(7, 0.2, 0.5), &s(7, 0.1, 1.0)), Ordering::Greater);
        assert_eq!(better(&s(7, 0.2, 0.5), &s(7, 0.2, 0.6)), Ordering::Less);
        assert_eq!(better(&s(7, 0.2, 0.5), &s(7, 0.2, 0.5)), Ordering::Equal);
    }

    fn points(values: &[[f64; 2]]) -> ControlPoints {
        ControlPoints {
            basis: crate::types::PcaBasis {
                joint_names: vec!["HeadYaw".into()],
                mean: vec![0.0],
                components: vec![vec![1.0], vec![0.0]],
                variances: vec![1.0, 0.0],
                explained: vec![1.0, 0.0],
            },
            demo: "demo".into(),
            sample_times: vec![0.0, 1.0],
            indices: vec![0, 1],
            time_secs: vec![0.0, 1.0],
            points: values.iter().map(|v| v.to_vec()).collect(),
            lower: vec![],
            upper: vec![],
        }
    }

    #[test]
    fn a_control_point_search_needs_its_own_start_and_a_whole_motion_search_none() {
        let mut search = result(&[(0, 0, Some(0.5))]);
        search.start = Some(vec![0.1, 0.2, 0.3, 0.4]);
        let given = || Some(points(&[[0.1, 0.2], [0.3, 0.4]]));
        assert!(start_of(&search, given(), false).unwrap().is_some());
        // Missing, off by one bit, or of another length: refused, before any simulation, as invalid input.
        let off = Some(points(&[[0.1, 0.2], [0.3, f64::from_bits(0.4f64.to_bits() + 1)]]));
        let short = Some(points(&[[0.1, 0.2]]));
        for (wired, says) in [
            (None, "`pick` has no `start`"),
            (off, "is not the control points the search started from"),
            (short, "is not the control points the search started from"),
        ] {
            let e = start_of(&search, wired, false).unwrap_err();
            assert!(e.is_invalid() && e.message.contains(says), "{}", e.message);
        }
        // A keyframe or walk search rebuilds its own motions: no start, and one wired is refused.
        search.start = None;
        assert!(start_of(&search, None, true).unwrap().is_none());
        let e = start_of(&search, given(), true).unwrap_err();
        assert!(e.is_invalid() && e.message.contains("the search's candidates are whole motions"), "{}", e.message);
    }
}
