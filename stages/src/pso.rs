//! `pso`: particle swarm optimization of a vector against a named fitness: a box given in params, a demo's
//! control points (`start` input, from `control_points`) within ± `span` of their values, as the report searched
//! "random perturbations of the control points" (its §3.3, Fig 3.4), or (with a `sim` fitness) walk parameters or
//! keyframe postures (`fitness.walk`, `fitness.keyframes`). Pure apart from the `command` fitness,
//! which runs a program in the experiment's folder when the run allows it (`--allow-commands`).
//!
//! The swarm is `algo::pso` (SPSO-2011 constants, global-best or ring topology, named boundary strategies,
//! optional velocity clamp). Each iteration's particles are scored concurrently on the stage's share of the run's
//! `-j` threads; the result is bit-identical for any thread count because every particle draws from its own
//! random stream. The run stops on its evaluation budget (`particles` × `iterations`, or `max_evaluations`, in
//! whole iterations), on stall (the best improved by no more than `tol` over `patience` iterations) or on reaching
//! `target`. `goal: minimize` (default) or `maximize`. A failed evaluation (a program's timeout, crash, garbage or
//! non-finite answer) is recorded with its reason and counts as the worst possible fitness: it never becomes a
//! particle's best. Expensive fitnesses (programs, simulations) are memoized by content: the same candidate with
//! the same fitness definition (and the content of its `files`) is scored once, across runs. A run that is killed
//! resumes from its last finished iteration (a checkpoint in the cache).
//!
//! ```yaml
//! pso:
//!   kind: pso
//!   params:
//!     fitness: { benchmark: rastrigin }
//!     dims: 10
//!     lower: -5.12
//!     upper: 5.12
//!     particles: 30
//!     iterations: 200
//! ```

use crate::algo::pso::{Benchmark, Boundary, SPSO_ACCELERATION, SPSO_INERTIA, Settings, Stop, StopReason, Swarm, Topology};
use crate::charts::{Charts, Panel, Series};
use crate::figures::{Figure, PALETTE, rasterize};
use crate::fitness::{Candidate, CommandFitness, Failure, Fitness};
use crate::typed::TypedStage;
use crate::types::{ControlPoints, FigurePng, FigureSvg, Metrics, PsoEvaluation, PsoIteration, PsoResult, ServoTrajectory};
use pipeline::{ParamError, Port, Resources, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

pub struct Pso;

/// Params of `pso`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// What scores a candidate: `{ benchmark: NAME }` or `{ command: [PROGRAM, ARGS…], timeout_secs, files }`.
    pub fitness: FitnessSpec,
    /// `minimize` (default) or `maximize` the fitness.
    #[serde(default)]
    pub goal: Goal,
    /// Swarm size (default 30).
    #[serde(default = "default_particles")]
    pub particles: usize,
    /// Iterations, the initial swarm included (default 100); the budget is `particles` × `iterations`.
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    /// A budget of evaluations instead (spent in whole iterations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_evaluations: Option<usize>,
    /// Inertia weight w (default 1/(2 ln 2) ≈ 0.7213, SPSO-2011).
    #[serde(default = "default_inertia")]
    pub inertia: f64,
    /// Cognitive and social coefficients c1, c2 (default 0.5 + ln 2 ≈ 1.1931 each, SPSO-2011).
    #[serde(default = "default_acceleration")]
    pub cognitive: f64,
    #[serde(default = "default_acceleration")]
    pub social: f64,
    /// `global` (default) or `ring`.
    #[serde(default)]
    pub topology: Topology,
    /// `clamp_reflect` (default, SPSO-2011: clamp, v ← −0.5 v), `clamp`, `clamp_stop`, `reflect`, `periodic`, `random`.
    #[serde(default)]
    pub boundary: Boundary,
    /// Largest speed per dimension as a fraction of its range (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_clamp: Option<f64>,
    /// Stop when the best has improved by no more than `tol` (default 0) over this many iterations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patience: Option<usize>,
    #[serde(default)]
    pub tol: f64,
    /// Stop once the best reaches this fitness (at or below when minimizing, at or above when maximizing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<f64>,
    /// The box searched without a `start`: its dimension and bounds (a number for every dimension, or a list).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dims: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<Bound>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<Bound>,
    /// With a `start`: the box is each control point's value ± `span` × the range of its latent coordinate over
    /// the control points (default 0.2).
    #[serde(default = "default_span")]
    pub span: f64,
    #[serde(default = "crate::pca::default_width")]
    pub panel_width: u32,
    #[serde(default = "crate::pca::default_height")]
    pub panel_height: u32,
    #[serde(default = "crate::pca::default_dpi")]
    pub dpi: u32,
}

/// A fitness function, by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitnessSpec {
    /// A standard test function: `sphere`, `rastrigin`, `rosenbrock` or `ackley` (minimum 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub benchmark: Option<Benchmark>,
    /// An external program and its arguments, started in the experiment's folder (protocol:
    /// `docs/fitness-command.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<Vec<String>>,
    /// A simulated score of the candidate's motion: `rollover`, `standup`, `walk_distance`, `walk_time` or `reach`
    /// (needs `robot` and `initial`, and control points, a `walk` or `keyframes` to optimize).
    #[cfg(feature = "sim")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim: Option<crate::fitness::SimScore>,
    /// The robot's URDF for `sim`, relative to the experiment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// With `sim: walk_distance` or `walk_time`: a walk whose parameters the candidates set (`baseline` gait, `search`ed names in
    /// the order of `lower` and `upper`) on the legs of `robot`.
    #[cfg(feature = "sim")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub walk: Option<crate::fitness::WalkSearch>,
    /// With `sim`: a whole-body motion as keyframe postures (`rest`, the `joints` each of `keys` keyframes sets, the
    /// moves' `durations`) whose angles and durations the candidates set; the box is the joints' limits on `robot`
    /// and `durations`, so the stage takes no `start`, `dims`, `lower` or `upper`.
    #[cfg(feature = "sim")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframes: Option<crate::algo::keyframes::Keyframes>,
    /// With `sim: reach`: the link and the world point it should reach.
    #[cfg(feature = "sim")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reach: Option<crate::simulate::ReachTarget>,
    /// Where a `sim` motion starts: `back`, `front` or `standing`.
    #[cfg(feature = "sim")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<crate::algo::sim::InitialPose>,
    /// With `sim`: the simulated world the candidates are scored in (`step_hz`, `substeps`, `stiffness`,
    /// `damping`, `motor`, `effort_scale`, `friction`, `settle_secs`, `hold_secs`; `simulate`'s names and
    /// defaults). Give the `simulate` that replays the result the same values, or it plays the best motion in
    /// another world than the one that scored it.
    #[cfg(feature = "sim")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physics: Option<crate::simulate::Physics>,
    /// Seconds a command may take per candidate (default 60).
    #[serde(default = "default_timeout", skip_serializing_if = "is_default_timeout")]
    pub timeout_secs: f64,
    /// Files (globs, relative to the experiment) the command reads: their content is part of the cache and memo
    /// keys, so editing the scoring script scores again.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub files: Vec<String>,
}

impl FitnessSpec {
    fn is_sim(&self) -> bool {
        #[cfg(feature = "sim")]
        return self.sim.is_some();
        #[cfg(not(feature = "sim"))]
        false
    }
    fn has_initial(&self) -> bool {
        #[cfg(feature = "sim")]
        return self.initial.is_some();
        #[cfg(not(feature = "sim"))]
        false
    }
}

/// A bound for every dimension, or one per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum Bound {
    All(f64),
    Each(Vec<f64>),
}

/// The box's dimension: `dims`, or the length of a bound given as a list.
fn box_dims(dims: Option<usize>, lo: &Bound, hi: &Bound) -> usize {
    dims.unwrap_or(match (lo, hi) {
        (Bound::Each(v), _) | (_, Bound::Each(v)) => v.len(),
        _ => 1,
    })
}

impl Bound {
    fn expand(&self, dims: usize) -> Vec<f64> {
        match self {
            Self::All(v) => vec![*v; dims],
            Self::Each(v) => v.clone(),
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    #[default]
    Minimize,
    Maximize,
}

impl Goal {
    /// The fitness as the swarm minimizes it.
    fn internal(self, f: f64) -> f64 {
        match self {
            Self::Minimize => f,
            Self::Maximize => -f,
        }
    }
}

fn default_particles() -> usize {
    30
}
fn default_iterations() -> usize {
    100
}
fn default_inertia() -> f64 {
    SPSO_INERTIA
}
fn default_acceleration() -> f64 {
    SPSO_ACCELERATION
}
fn default_span() -> f64 {
    0.2
}
fn default_timeout() -> f64 {
    60.0
}
#[allow(clippy::trivially_copy_pass_by_ref, reason = "serde's skip_serializing_if passes a reference")]
fn is_default_timeout(v: &f64) -> bool {
    *v == default_timeout()
}

/// Largest budget of evaluations (the trace and log stay in memory).
const MAX_EVALUATIONS: usize = 2_000_000;
/// Largest search dimension.
const MAX_DIMS: usize = 10_000;
/// How often a run with a cheap fitness saves its state (an expensive one saves after every iteration).
const CHECKPOINT_EVERY: Duration = Duration::from_secs(2);

impl TypedStage for Pso {
    type Params = Params;
    const KIND: &'static str = "pso";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Particle swarm optimization of a vector or of control points against a named fitness";
    const INPUTS: &'static [Port] =
        &[Port::new::<ControlPoints>("start", "control points to optimize (from `control_points`)").optional()];
    const OUTPUTS: &'static [Port] = &[
        Port::new::<PsoResult>("result", "best vector and fitness, the convergence trace and every evaluation"),
        Port::new::<Metrics>("metrics", "best and start fitness, evaluations, iterations, failures"),
        Port::new::<FigureSvg>("figure", "convergence; with control points, the demo's and the optimized ones"),
        Port::new::<FigurePng>("figure_png", "the convergence figure (PNG)"),
    ];

    fn randomized(_: &Params) -> bool {
        true
    }

    fn files(p: &Params) -> Vec<String> {
        p.fitness.files.iter().chain(&p.fitness.robot).cloned().collect()
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut e = crate::figures::check_panels(p.panel_width, p.panel_height, p.dpi);
        let f = &p.fitness;
        match usize::from(f.benchmark.is_some()) + usize::from(f.command.is_some()) + usize::from(f.is_sim()) {
            0 => e.push(
                ParamError::new(&["fitness"], "`fitness` names no function")
                    .with_hint("write `{ benchmark: rastrigin }`, `{ command: [python3, score.py] }` or `{ sim: rollover, robot: robots/nao.urdf, initial: back }`"),
            ),
            1 => {}
            _ => e.push(ParamError::new(&["fitness"], "`fitness` names more than one of `benchmark`, `command` and `sim`").with_hint("keep one")),
        }
        if f.is_sim() != f.robot.is_some() || f.is_sim() != f.has_initial() {
            e.push(ParamError::new(&["fitness"], "a `sim` fitness needs `robot` and `initial`, and only it takes them"));
        }
        #[cfg(feature = "sim")]
        if let Some(physics) = &f.physics {
            if !f.is_sim() {
                e.push(ParamError::new(&["fitness", "physics"], "`physics` is the world of a `sim` fitness").with_hint("add `sim: rollover` (or another simulated score), or drop `physics`"));
            }
            e.extend(physics.check(&["fitness", "physics"]));
        }
        #[cfg(feature = "sim")]
        if let Some(w) = &f.walk {
            e.extend(w.score.check(&["fitness", "walk", "score"]));
        }
        #[cfg(feature = "sim")]
        if let Some(k) = &f.keyframes {
            for i in k.check() {
                let path: Vec<&str> = ["fitness", "keyframes"].into_iter().chain(i.field.iter().map(String::as_str)).collect();
                e.push(ParamError::new(&path, i.message));
            }
            if f.walk.is_some() {
                e.push(ParamError::new(&["fitness", "keyframes"], "a search is over `walk` parameters or over `keyframes`, not both"));
            }
            if f.sim.is_none() {
                e.push(ParamError::new(&["fitness", "keyframes"], "`keyframes` are a motion for a `sim` fitness to score").with_hint("add `sim: rollover` (or another simulated score)"));
            }
            if let Some(key) = [("dims", p.dims.is_some()), ("lower", p.lower.is_some()), ("upper", p.upper.is_some())].iter().find(|(_, set)| *set).map(|(k, _)| *k) {
                e.push(
                    ParamError::new(&[key], "the box of a keyframe search is the joints' limits and `durations`")
                        .with_hint("drop `dims`, `lower` and `upper`"),
                );
            }
        }
        #[cfg(feature = "sim")]
        {
            if let Some(r) = &f.reach {
                e.extend(r.check(&["fitness"]));
            }
            if (f.sim == Some(crate::fitness::SimScore::Reach)) != f.reach.is_some() {
                e.push(ParamError::new(&["fitness"], "`sim: reach` needs `reach: { link, target }`, and only it takes one"));
            }
        }
        if f.command.as_ref().is_some_and(|c| c.is_empty() || c[0].is_empty()) {
            e.push(ParamError::new(&["fitness", "command"], "`command` needs a program").with_hint("`command: [python3, score.py]`"));
        }
        if f.command.is_none() && (!f.files.is_empty() || f.timeout_secs != default_timeout()) {
            e.push(ParamError::new(&["fitness"], "`timeout_secs` and `files` are for a `command` fitness"));
        }
        if !(f.timeout_secs > 0.0 && f.timeout_secs <= 86_400.0) {
            e.push(ParamError::new(&["fitness", "timeout_secs"], format!("`timeout_secs` must be in (0, 86400], got {}", f.timeout_secs)));
        }
        if !(1..=100_000).contains(&p.particles) {
            e.push(ParamError::new(&["particles"], format!("`particles` must be in 1..=100000, got {}", p.particles)));
        }
        if p.iterations == 0 {
            e.push(ParamError::new(&["iterations"], "`iterations` must be at least 1"));
        }
        let budget = p.max_evaluations.unwrap_or(p.particles.saturating_mul(p.iterations));
        if budget > MAX_EVALUATIONS {
            e.push(
                ParamError::new(&[if p.max_evaluations.is_some() { "max_evaluations" } else { "iterations" }], format!("the budget of {budget} evaluations exceeds {MAX_EVALUATIONS}"))
                    .with_hint("fewer particles or iterations"),
            );
        }
        if p.max_evaluations.is_some_and(|m| m < p.particles) {
            e.push(ParamError::new(&["max_evaluations"], "`max_evaluations` is smaller than one iteration of `particles`"));
        }
        for (name, v) in [("inertia", p.inertia), ("cognitive", p.cognitive), ("social", p.social)] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                e.push(ParamError::new(&[name], format!("`{name}` must be in [0, 10], got {v}")));
            }
        }
        if p.velocity_clamp.is_some_and(|v| !(v > 0.0 && v.is_finite())) {
            e.push(ParamError::new(&["velocity_clamp"], "`velocity_clamp` must be a positive fraction of the range"));
        }
        if p.patience == Some(0) {
            e.push(ParamError::new(&["patience"], "`patience` must be at least 1 iteration"));
        }
        if !(p.tol >= 0.0 && p.tol.is_finite()) {
            e.push(ParamError::new(&["tol"], format!("`tol` must be finite and ≥ 0, got {}", p.tol)));
        }
        if p.target.is_some_and(|t| !t.is_finite()) {
            e.push(ParamError::new(&["target"], "`target` must be finite"));
        }
        if !(p.span > 0.0 && p.span.is_finite()) {
            e.push(ParamError::new(&["span"], format!("`span` must be positive, got {}", p.span)));
        }
        if p.dims.is_some_and(|d| !(1..=MAX_DIMS).contains(&d)) {
            e.push(ParamError::new(&["dims"], format!("`dims` must be in 1..={MAX_DIMS}")));
        }
        if let (Some(lo), Some(hi)) = (&p.lower, &p.upper) {
            let dims = box_dims(p.dims, lo, hi);
            let (lo, hi) = (lo.expand(dims), hi.expand(dims));
            if lo.len() != dims || hi.len() != dims {
                e.push(ParamError::new(&["lower"], format!("`lower` and `upper` need {dims} numbers each (`dims`)")));
            } else if let Some(d) = (0..dims).find(|&d| !(lo[d].is_finite() && hi[d].is_finite() && lo[d] < hi[d])) {
                e.push(ParamError::new(&["upper"], format!("dimension {d}: bounds must be finite with lower < upper, got [{}, {}]", lo[d], hi[d])));
            }
        } else if p.lower.is_some() != p.upper.is_some() {
            e.push(ParamError::new(&[if p.lower.is_none() { "lower" } else { "upper" }], "`lower` and `upper` go together"));
        }
        e
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let (problem, fitness) = setup(p, ctx)?;
        let result = optimize(p, &problem, fitness.as_ref(), ctx)?;
        let svg = convergence_figure(&result, &problem, p).svg()?;
        ctx.output("figure_png", &FigurePng(rasterize(&svg, p.dpi)?))?;
        ctx.output("figure", &FigureSvg(svg.into_bytes()))?;
        ctx.output("metrics", &metrics(&result))?;
        ctx.output("result", &result)
    }

    /// A simulated or external fitness is worth a job per candidate; a closed-form benchmark is not.
    fn farms(p: &Params) -> bool {
        p.fitness.benchmark.is_none()
    }

    /// The swarm itself is light: it runs beside the driver while its candidates run as jobs.
    fn resources(p: &Params) -> Resources {
        let simulated = p.fitness.is_sim();
        Resources { cores: 1, memory_mb: if simulated { 2048 } else { 1024 }, time_minutes: if simulated { 60 } else { 30 } }
    }

    /// Scores one farmed candidate exactly as the swarm would have, into the memo the swarm reads.
    fn serve(p: &Params, ctx: &StageContext<'_>, request: &[u8]) -> Result<(), StageError> {
        let r: FarmRequest = serde_json::from_slice(request).map_err(|e| StageError::invalid(format!("not a pso request: {e}")))?;
        let (problem, fitness) = setup(p, ctx)?;
        let x: Vec<f64> = r.x.iter().map(|&b| f64::from_bits(b)).collect();
        if x.len() != problem.lower.len() {
            return Err(StageError::invalid(format!("a pso request has {} numbers, the search {}", x.len(), problem.lower.len())));
        }
        let prefix = memo_prefix(p, &problem, ctx);
        let cancelled = || ctx.cancelled();
        let scorer = Scorer { fitness: fitness.as_ref(), problem: &problem, prefix: &prefix, cancelled: &cancelled, ctx };
        let candidate = Candidate { id: r.iteration * p.particles + r.particle, iteration: r.iteration, particle: r.particle, x: &x, trajectory: None };
        match scorer.evaluate(candidate) {
            Ok(_) => Ok(()),
            Err(Failure::Candidate(why)) => Err(StageError::new(why)),
            Err(Failure::Fatal(e)) => Err(e),
        }
    }
}

/// One candidate sent to a cluster job: its place in the swarm and its position, as exact bits.
#[derive(Serialize, Deserialize)]
struct FarmRequest {
    iteration: usize,
    particle: usize,
    x: Vec<u64>,
}

/// What a run of the stage searches and scores against, from its params, inputs and files.
fn setup(p: &Params, ctx: &StageContext<'_>) -> Result<(Problem, Box<dyn Fitness>), StageError> {
        let start: Option<ControlPoints> = ctx.input_opt("start")?;
        #[cfg(feature = "sim")]
        let robot = match p.fitness.sim {
            Some(_) => {
                let name = p.fitness.robot.clone().unwrap_or_default();
                let urdf = crate::simulate::urdf_text(ctx.files, &name)?;
                let model = if p.fitness.walk.is_some() || p.fitness.keyframes.is_some() {
                    Some(crate::algo::robot::parse_urdf(&urdf).map_err(|e| StageError::invalid(format!("`{name}`: {e}")))?)
                } else {
                    None
                };
                Some(SimRobot { name, urdf, model })
            }
            None => None,
        };
        #[cfg(feature = "sim")]
        let keyframe_box = keyframe_box(p, robot.as_ref())?;
        #[cfg(not(feature = "sim"))]
        let (robot, keyframe_box): (Option<()>, _) = (None, None);
        let problem = Problem::new(p, start, keyframe_box)?;
        let fitness: Box<dyn Fitness> = match (&p.fitness.benchmark, &p.fitness.command, robot) {
            (Some(b), _, _) => Box::new(*b),
            (None, Some(argv), _) => {
                if !ctx.commands_allowed() {
                    return Err(StageError::invalid(format!(
                        "the fitness runs a program (`{}`), and this run does not allow programs",
                        argv.join(" ")
                    ))
                    .with_hint("run again with `--allow-commands` if you trust this experiment"));
                }
                Box::new(CommandFitness::new(argv.clone(), Duration::from_secs_f64(p.fitness.timeout_secs), ctx.workdir()))
            }
            #[cfg(feature = "sim")]
            (None, None, Some(SimRobot { name, urdf, model })) => Box::new(sim_fitness(&p.fitness, name, urdf, model)),
            (None, None, _) => return Err(StageError::invalid("`fitness` names no function")),
        };
    Ok((problem, fitness))
}

/// The simulated fitness of `spec` on the robot `name` (its URDF text, and for a walk or a keyframe search its parsed
/// model): what `pso` scores with, and what `pick` re-scores the same candidates with.
#[cfg(feature = "sim")]
pub(crate) fn sim_fitness(
    spec: &FitnessSpec,
    name: String,
    urdf: String,
    model: Option<crate::algo::robot::RobotModel>,
) -> crate::fitness::SimFitness {
    let gait = spec.walk.clone().zip(model.clone()).map(|(search, model)| crate::fitness::GaitSpace { search, model });
    let keyframes = spec.keyframes.clone().zip(model).map(|(search, model)| crate::fitness::KeyframeSpace { search, model });
    crate::fitness::SimFitness {
        robot: name,
        initial: spec.initial.unwrap_or(crate::algo::sim::InitialPose::Back),
        score: spec.sim.unwrap_or(crate::fitness::SimScore::Rollover),
        settings: spec.physics.as_ref().map_or_else(crate::algo::sim::Settings::default, crate::simulate::Physics::settings),
        gait,
        keyframes,
        reach: spec.reach.clone(),
        urdf,
    }
}

/// A simulated fitness's robot: its file as the experiment names it, the URDF's text, and for a walk or a keyframe
/// search the parsed model (read once for the box and the fitness).
#[cfg(feature = "sim")]
struct SimRobot {
    name: String,
    urdf: String,
    model: Option<crate::algo::robot::RobotModel>,
}

/// A box's lower and upper bounds.
type Bounds = (Vec<f64>, Vec<f64>);

/// A keyframe search's box: the searched joints' limits on the fitness's robot, and the moves' durations.
#[cfg(feature = "sim")]
fn keyframe_box(p: &Params, robot: Option<&SimRobot>) -> Result<Option<Bounds>, StageError> {
    let (Some(k), Some(SimRobot { name, model: Some(model), .. })) = (&p.fitness.keyframes, robot) else {
        return Ok(None);
    };
    k.bounds(model)
        .map(Some)
        .map_err(|e| StageError::invalid(format!("`{name}`: {e}")).with_hint("a keyframe search sets the Nao's motors"))
}

/// What is searched: a box, a keyframe search's box, or control points around their demo values.
struct Problem {
    lower: Vec<f64>,
    upper: Vec<f64>,
    start: Option<Vec<f64>>,
    points: Option<ControlPoints>,
}

impl Problem {
    /// `keyframe_box`: the box of a keyframe search, from the robot.
    fn new(p: &Params, start: Option<ControlPoints>, keyframe_box: Option<Bounds>) -> Result<Self, StageError> {
        match (start, keyframe_box) {
            (Some(cp), _) => {
                #[cfg(feature = "sim")]
                if p.fitness.keyframes.is_some() {
                    return Err(StageError::invalid("`pso` has a `start` and a keyframe search")
                        .with_hint("a keyframe search starts from no demo: drop `inputs: { start: … }`"));
                }
                if p.lower.is_some() || p.dims.is_some() {
                    return Err(StageError::invalid("`pso` has a `start` and a box (`dims`, `lower`, `upper`)")
                        .with_hint("with control points the box is ± `span` around them; drop `dims`, `lower` and `upper`"));
                }
                let k = cp.basis.components.len();
                let (mut lower, mut upper) = (Vec::new(), Vec::new());
                let range: Vec<f64> = (0..k)
                    .map(|d| {
                        let (lo, hi) = cp.points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| (a.min(r[d]), b.max(r[d])));
                        (hi - lo).max(1e-6)
                    })
                    .collect();
                for row in &cp.points {
                    for (d, v) in row.iter().enumerate() {
                        lower.push(v - p.span * range[d]);
                        upper.push(v + p.span * range[d]);
                    }
                }
                let start = cp.points.iter().flatten().copied().collect();
                Ok(Self { lower, upper, start: Some(start), points: Some(cp) })
            }
            (None, Some((lower, upper))) => Ok(Self { lower, upper, start: None, points: None }),
            (None, None) => {
                let (Some(lo), Some(hi)) = (&p.lower, &p.upper) else {
                    return Err(StageError::invalid("`pso` has nothing to search: no `start` input and no box")
                        .with_hint("wire `inputs: { start: points/points }`, or give `dims`, `lower` and `upper`"));
                };
                let dims = box_dims(p.dims, lo, hi);
                #[cfg(feature = "sim")]
                let start = p.fitness.walk.as_ref().map(crate::fitness::WalkSearch::start);
                #[cfg(not(feature = "sim"))]
                let start: Option<Vec<f64>> = None;
                if let Some(s) = &start
                    && s.len() != dims
                {
                    return Err(StageError::invalid(format!(
                        "the walk searches {} parameters but the box has {dims} dimensions",
                        s.len()
                    )));
                }
                Ok(Self { lower: lo.expand(dims), upper: hi.expand(dims), start, points: None })
            }
        }
    }

    /// The servo trajectory a candidate stands for (control points only).
    fn trajectory(&self, x: &[f64]) -> Option<ServoTrajectory> {
        Some(crate::control_points::servo_of_vector(self.points.as_ref()?, x))
    }
}

/// What a checkpoint holds: the swarm and everything recorded so far.
#[derive(Serialize, Deserialize)]
struct State {
    swarm: Swarm,
    log: Vec<PsoEvaluation>,
    start_fitness: Option<f64>,
    done: Option<StopReason>,
}

fn optimize(p: &Params, problem: &Problem, fitness: &dyn Fitness, ctx: &StageContext<'_>) -> Result<PsoResult, StageError> {
    let settings = Settings {
        particles: p.particles,
        inertia: p.inertia,
        cognitive: p.cognitive,
        social: p.social,
        topology: p.topology,
        boundary: p.boundary,
        velocity_clamp: p.velocity_clamp,
    };
    let stop = Stop {
        max_evaluations: p.max_evaluations.unwrap_or(p.particles * p.iterations),
        patience: p.patience,
        tol: p.tol,
        target: p.target.map(|t| p.goal.internal(t)),
    };
    let seed = ctx.seed()?;
    let mut state = match ctx.checkpoint().and_then(|b| serde_json::from_slice::<State>(&b).ok()) {
        Some(s) if s.swarm.settings == settings && s.swarm.lower == problem.lower => {
            ctx.warn(format!("resuming from iteration {} (a checkpoint of an interrupted run)", s.swarm.iteration));
            s
        }
        _ => State {
            swarm: Swarm::new(settings, problem.lower.clone(), problem.upper.clone(), problem.start.as_deref(), seed),
            log: Vec::new(),
            start_fitness: None,
            done: None,
        },
    };
    let memo_prefix = memo_prefix(p, problem, ctx);
    let total_iterations = stop.max_evaluations / p.particles;
    let mut saved = Instant::now();
    let cancelled = || ctx.cancelled();
    let scorer = Scorer { fitness, problem, prefix: &memo_prefix, cancelled: &cancelled, ctx };
    let recorder = Recorder { p, problem, stop: &stop, total_iterations, expensive: fitness.expensive(), ctx };
    let jobs_of = |swarm: &Swarm| -> Vec<Job> {
        let iteration = swarm.iteration;
        let job = |(particle, x): (usize, &Vec<f64>)| Job { id: iteration * p.particles + particle, iteration, particle, x: x.clone() };
        swarm.x.iter().enumerate().map(job).collect()
    };
    // A simulated fitness, scored here on more than one thread: an idle thread scores a guess at the next
    // iteration (`Lookahead`).
    if p.fitness.is_sim() && !ctx.farmed() && ctx.threads() > 1 && state.done.is_none() {
        let look = Lookahead { scorer: &scorer, p, stop: &stop };
        let first = (jobs_of(&state.swarm), Guesser::of(&state.swarm));
        ctx.rounds(&look, first, |jobs, answers| {
            ctx.check_cancel()?;
            recorder.record(&mut state, &mut saved, jobs, answers)?;
            Ok(state.done.is_none().then(|| (jobs_of(&state.swarm), Guesser::of(&state.swarm))))
        })?;
        ctx.check_cancel()?;
    }
    while state.done.is_none() {
        ctx.check_cancel()?;
        let jobs = jobs_of(&state.swarm);
        if ctx.farmed() && fitness.expensive() {
            farm_out(&jobs, state.swarm.iteration, &memo_prefix, ctx)?;
        }
        let answers = ctx.par_map(&jobs, |j| scorer.evaluate(j.candidate()));
        ctx.check_cancel()?;
        recorder.record(&mut state, &mut saved, jobs, answers)?;
    }
    let (best_x, best) = state.swarm.best();
    if !best.is_finite() {
        let first = state.log.iter().find_map(|e| e.failure.clone()).unwrap_or_default();
        return Err(StageError::new(format!("every one of {} evaluations failed; the first: {first}", state.log.len()))
            .with_hint("check the fitness on one candidate by hand (docs/fitness-command.md shows how)"));
    }
    let user = |v: f64| (v.is_finite()).then(|| p.goal.internal(v));
    Ok(PsoResult {
        goal: match p.goal {
            Goal::Minimize => "minimize".into(),
            Goal::Maximize => "maximize".into(),
        },
        fitness: serde_json::to_value(&p.fitness).unwrap_or_default(),
        lower: problem.lower.clone(),
        upper: problem.upper.clone(),
        start: problem.start.clone(),
        start_fitness: state.start_fitness,
        best: best_x.to_vec(),
        best_fitness: p.goal.internal(best),
        stopped: match state.done {
            Some(StopReason::Stall) => "stall".into(),
            Some(StopReason::Target) => "target".into(),
            _ => "budget".into(),
        },
        iterations: state.swarm.trace.len(),
        evaluations: state.log.len(),
        failed: state.log.iter().filter(|e| e.fitness.is_none()).count(),
        trace: state
            .swarm
            .trace
            .iter()
            .map(|t| PsoIteration { iteration: t.iteration, best: user(t.best), mean: t.mean.map(|m| p.goal.internal(m)), failed: t.failed })
            .collect(),
        log: state.log,
    })
}

/// One particle's candidate in one iteration.
#[derive(Clone)]
struct Job {
    /// The running number of the evaluation (iteration × particles + particle).
    id: usize,
    iteration: usize,
    particle: usize,
    x: Vec<f64>,
}

impl Job {
    fn candidate(&self) -> Candidate<'_> {
        Candidate { id: self.id, iteration: self.iteration, particle: self.particle, x: &self.x, trajectory: None }
    }
}

/// What taking an iteration's scores needs besides the state.
struct Recorder<'a> {
    p: &'a Params,
    problem: &'a Problem,
    stop: &'a Stop,
    total_iterations: usize,
    expensive: bool,
    ctx: &'a StageContext<'a>,
}

impl Recorder<'_> {
    /// Takes an iteration's scores: logs them, moves the swarm, shows progress and saves a checkpoint (`saved`: when
    /// the last one was saved).
    fn record(&self, state: &mut State, saved: &mut Instant, jobs: Vec<Job>, answers: Vec<Result<f64, Failure>>) -> Result<(), StageError> {
        let Self { p, problem, stop, total_iterations, expensive, ctx } = *self;
        let iteration = state.swarm.iteration;
        let mut values = Vec::with_capacity(answers.len());
        for (job, answer) in jobs.into_iter().zip(answers) {
            let (fitness, failure) = match answer {
                Ok(f) => (Some(f), None),
                Err(Failure::Candidate(why)) => (None, Some(why)),
                Err(Failure::Fatal(e)) => return Err(e),
            };
            values.push(fitness.map_or(f64::INFINITY, |f| p.goal.internal(f)));
            if iteration == 0 && job.particle == 0 && problem.start.is_some() {
                state.start_fitness = fitness;
            }
            state.log.push(PsoEvaluation { iteration, particle: job.particle, x: job.x, fitness, failure });
        }
        state.done = state.swarm.observe(&values, stop);
        let best = state.swarm.best().1;
        let shown = if best.is_finite() { format!("{:.6}", p.goal.internal(best)) } else { "none yet".into() };
        ctx.progress((iteration + 1) as f64 / total_iterations.max(1) as f64, &format!("iteration {} of {total_iterations}, best {shown}", iteration + 1));
        if state.done.is_none() && (expensive || saved.elapsed() >= CHECKPOINT_EVERY) {
            let bytes = serde_json::to_vec(&state).map_err(|e| StageError::new(format!("cannot encode the checkpoint: {e}")))?;
            ctx.save_checkpoint(&bytes)?;
            *saved = Instant::now();
        }
        Ok(())
    }
}

/// The iterations of a simulated fitness as rounds ([`StageContext::rounds`]): a thread left idle (3 particles
/// on 2 threads leave one idle every other simulation) scores a guess at the next iteration, the next position of a
/// particle whose score is in, as the swarm will move it if the scores still out do not change the best of any
/// particle's guide. The guess runs on while the next iteration starts; when it was right (most iterations), the
/// next iteration takes its score instead of simulating that candidate again. The result is the same either way:
/// a score is the fitness of the candidate's exact bytes (and is memoized as any other). Only a simulated fitness
/// guesses (pure, in process: a command's program is not run on candidates the swarm never asks for).
struct Lookahead<'a> {
    scorer: &'a Scorer<'a>,
    p: &'a Params,
    stop: &'a Stop,
}

/// An iteration's swarm, and which particles' next positions have been guessed.
struct Guesser {
    swarm: Swarm,
    taken: Vec<bool>,
}

impl Guesser {
    fn of(swarm: &Swarm) -> Self {
        Self { swarm: swarm.clone(), taken: vec![false; swarm.x.len()] }
    }
}

impl pipeline::rounds::Rounds for Lookahead<'_> {
    type Item = Job;
    type Answer = Result<f64, Failure>;
    type Guesser = Guesser;

    fn answer(&self, job: &Job) -> Result<f64, Failure> {
        self.scorer.evaluate(job.candidate())
    }

    fn key(&self, job: &Job) -> Vec<u8> {
        memo_key(self.scorer.prefix, &job.x)
    }

    fn guess(&self, g: &mut Guesser, known: &[Option<&Result<f64, Failure>>]) -> Option<Job> {
        let particle = (0..known.len()).find(|&i| known[i].is_some() && !g.taken[i])?;
        g.taken[particle] = true;
        // The scores as `observe` takes them; those still out as failures, which never become a best.
        let values: Vec<f64> = known
            .iter()
            .map(|a| match a {
                Some(Ok(f)) => self.p.goal.internal(*f),
                _ => f64::INFINITY,
            })
            .collect();
        let mut next = g.swarm.clone();
        if next.observe(&values, self.stop).is_some() {
            return None;
        }
        let iteration = next.iteration;
        Some(Job { id: iteration * self.p.particles + particle, iteration, particle, x: next.x[particle].clone() })
    }
}

/// Sends this iteration's candidates that the memo does not hold to the cluster, one job each; they leave their
/// fitness in the memo, where [`Scorer::evaluate`] finds it. A candidate whose job failed is scored here, so the outcome
/// (a fitness or the same failure) is what a local run gives.
fn farm_out(jobs: &[Job], iteration: usize, prefix: &[u8], ctx: &StageContext<'_>) -> Result<(), StageError> {
    let mut requests = Vec::new();
    let mut keys: Vec<Vec<u8>> = Vec::new();
    for Job { particle, x, .. } in jobs {
        let key = memo_key(prefix, x);
        // Two particles on the same spot (clamped to a corner) are one job.
        if keys.contains(&key) || ctx.memo_get(&key).is_some() {
            continue;
        }
        let r = FarmRequest { iteration, particle: *particle, x: x.iter().map(|v| v.to_bits()).collect() };
        requests.push(serde_json::to_vec(&r).map_err(|e| StageError::new(format!("cannot encode a pso request: {e}")))?);
        keys.push(key);
    }
    let failures = ctx.farm_out(&requests)?;
    let failed: Vec<&String> = failures.iter().flatten().collect();
    if let Some(first) = failed.first() {
        ctx.warn(format!("iteration {}: {} of {} candidate job(s) failed and are scored here; the first: {first}", iteration + 1, failed.len(), requests.len()));
    }
    // A job that succeeded left its fitness in the memo; one that is not there means this machine does not see
    // the cluster's cache, and the swarm would score everything here.
    let unseen = keys.iter().zip(&failures).filter(|(k, f)| f.is_none() && ctx.memo_get(k).is_none()).count();
    if unseen > 0 {
        ctx.warn(format!("iteration {}: {unseen} candidate(s) scored on the cluster are not in this machine's cache; scoring them here (is the cache folder shared?)", iteration + 1));
    }
    Ok(())
}

/// The memo key of a candidate: the shared prefix and the position's bytes.
fn memo_key(prefix: &[u8], x: &[f64]) -> Vec<u8> {
    let mut k = prefix.to_vec();
    for v in x {
        k.extend_from_slice(&v.to_le_bytes());
    }
    k
}

/// The part of a memo key every candidate shares: the stage version, the fitness definition, the content of its
/// files and, for control points, what turns a candidate into a trajectory.
fn memo_prefix(p: &Params, problem: &Problem, ctx: &StageContext<'_>) -> Vec<u8> {
    let mut key = b"lfd-pso-evaluation-v1\0".to_vec();
    key.extend_from_slice(&<Pso as TypedStage>::VERSION.to_le_bytes());
    key.extend_from_slice(serde_json::to_string(&p.fitness).unwrap_or_default().as_bytes());
    for f in ctx.files {
        key.extend_from_slice(f.path.as_bytes());
        key.extend_from_slice(&f.hash.0);
    }
    if let Some(cp) = &problem.points {
        key.extend_from_slice(serde_json::to_string(cp).unwrap_or_default().as_bytes());
    }
    pipeline::hash::ContentHash::of(&key).0.to_vec()
}

/// What scoring a candidate needs: the fitness, the search's problem, the memo's key prefix, the run's cancel flag.
struct Scorer<'a> {
    fitness: &'a dyn Fitness,
    problem: &'a Problem,
    prefix: &'a [u8],
    cancelled: &'a (dyn Fn() -> bool + Sync),
    ctx: &'a StageContext<'a>,
}

impl Scorer<'_> {
    /// Scores one candidate, from the memo when an expensive fitness has scored these bytes before. Failures are
    /// not memoized: a rerun tries again.
    fn evaluate(&self, candidate: Candidate<'_>) -> Result<f64, Failure> {
        let key = self.fitness.expensive().then(|| memo_key(self.prefix, candidate.x));
        if let Some(k) = &key
            && let Some(b) = self.ctx.memo_get(k)
            && let Ok(bytes) = <[u8; 8]>::try_from(b.as_slice())
        {
            return Ok(f64::from_le_bytes(bytes));
        }
        let trajectory = self.problem.trajectory(candidate.x);
        let f = self.fitness.evaluate(&Candidate { trajectory: trajectory.as_ref(), ..candidate }, self.cancelled)?;
        if let Some(k) = &key {
            self.ctx.memo_put(k, &f.to_le_bytes()).map_err(Failure::Fatal)?;
        }
        Ok(f)
    }
}

fn metrics(r: &PsoResult) -> Metrics {
    let mut values = BTreeMap::new();
    values.insert("best".to_owned(), r.best_fitness);
    if let Some(s) = r.start_fitness {
        values.insert("start".to_owned(), s);
    }
    values.insert("evaluations".to_owned(), r.evaluations as f64);
    values.insert("iterations".to_owned(), r.iterations as f64);
    values.insert("failed".to_owned(), r.failed as f64);
    Metrics { values }
}

/// Best and mean fitness per iteration; with control points, each latent coordinate's demo and optimized points.
fn convergence_figure(r: &PsoResult, problem: &Problem, p: &Params) -> Charts {
    let best: Vec<(f64, f64)> = r.trace.iter().filter_map(|t| t.best.map(|b| (t.iteration as f64, b))).collect();
    let mean: Vec<(f64, f64)> = r.trace.iter().filter_map(|t| t.mean.map(|m| (t.iteration as f64, m))).collect();
    let mut panels = vec![Panel {
        title: format!("convergence ({})", r.goal),
        x_desc: "iteration".into(),
        y_desc: "fitness".into(),
        series: vec![Series::line("best so far", best, PALETTE[0], 2), Series::line("iteration mean", mean, PALETTE[4], 1)],
        log_y: p.goal == Goal::Minimize,
    }];
    if let Some(cp) = &problem.points {
        let k = cp.basis.components.len();
        for d in 0..k.min(3) {
            let demo: Vec<(f64, f64)> = cp.time_secs.iter().zip(&cp.points).map(|(t, x)| (*t, x[d])).collect();
            let best: Vec<(f64, f64)> = cp.time_secs.iter().zip(r.best.chunks(k)).map(|(t, x)| (*t, x[d])).collect();
            let mut demo_line = Series::line("demo's control points", demo, PALETTE[3], 1);
            demo_line.marker = 4;
            let mut best_line = Series::line("optimized", best, PALETTE[1], 2);
            best_line.marker = 4;
            panels.push(Panel {
                title: format!("control points, ξ{}", d + 1),
                x_desc: "t (s)".into(),
                y_desc: format!("ξ{}", d + 1),
                series: vec![demo_line, best_line],
                log_y: false,
            });
        }
    }
    Charts { panels, cols: 1, size: (p.panel_width, p.panel_height) }
}

#[cfg(all(test, feature = "sim"))]
mod tests {
    use super::*;

    fn params(fitness: &serde_json::Value) -> Params {
        serde_json::from_value(serde_json::json!({ "fitness": fitness, "goal": "maximize" })).unwrap()
    }

    #[test]
    fn a_sim_fitness_without_physics_serializes_as_before_and_one_with_it_names_its_bad_values() {
        let plain = params(&serde_json::json!({ "sim": "rollover", "robot": "nao.urdf", "initial": "back" }));
        assert!(serde_json::to_value(&plain).unwrap()["fitness"].get("physics").is_none());
        assert!(Pso::validate(&plain).is_empty());
        let bad = params(&serde_json::json!({
            "sim": "rollover", "robot": "nao.urdf", "initial": "back", "physics": { "substeps": 0, "friction": -1.0 }
        }));
        let paths: Vec<Vec<String>> = Pso::validate(&bad).into_iter().map(|e| e.path).collect();
        assert_eq!(paths, [["fitness", "physics", "friction"], ["fitness", "physics", "substeps"]]);
        // Only the values set are written, so a field added later leaves these params' cache key alone.
        let set = params(&serde_json::json!({
            "sim": "rollover", "robot": "nao.urdf", "initial": "back", "physics": { "effort_scale": 2.0 }
        }));
        assert_eq!(serde_json::to_value(&set).unwrap()["fitness"]["physics"], serde_json::json!({ "effort_scale": 2.0 }));
        // Even a `physics: {}` says a world, and only a simulated fitness has one.
        let benchmark = params(&serde_json::json!({ "benchmark": "sphere", "physics": {} }));
        let e = Pso::validate(&benchmark);
        assert!(e.iter().any(|e| e.path == ["fitness", "physics"] && e.message.contains("world of a `sim` fitness")), "{e:?}");
    }
}
