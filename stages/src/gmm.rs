//! `gmm`: one Gaussian mixture per frame over (time, constraint), fit by EM, with the number of components chosen
//! from a list by held-out-demo likelihood or BIC. Pure.
//!
//! EM runs in log space with full covariances (Dempster, Laird & Rubin 1977; as used by Calinon, Guenter & Billard 2007).
//! Initialization is by equal time bins (`time_bins`, default: the standard for trajectory data) or k-means++.
//! Stopping: the mean log-likelihood per sample changes by less than `tol`, or `max_iter` iterations.
//!
//! Choosing K: on trajectory data samples are strongly correlated in time, so BIC over demos × steps samples keeps
//! rewarding more components. The default, `select: held_out`, fits each K on all demos but one, scores the left-out
//! demo, averages over demos, and keeps the K with the best mean held-out log-likelihood per sample; `select: bic`
//! keeps the lowest BIC. The kept K is then refit on every demo.
//!
//! Structure: `per_frame` (default; Calinon, Guenter & Billard 2007) fits every frame alone, so K and the components
//! differ between frames; `task_parameterized` (Calinon 2016) fits one mixture over time and every frame's
//! coordinates at once (`algo::tpgmm`), so component k is one phase of the motion seen from every frame; the frames'
//! models are then its marginals, and `reproduce` takes the product per component before regressing on time.
//!
//! ```yaml
//! gmm:
//!   kind: gmm
//!   inputs: { constraints: constraints/constraints }
//!   params: { components: [2, 3, 4, 5], select: held_out }
//! ```

use crate::algo::gmm::{GmmFitParams, GmmInit, GmmModel};
use crate::algo::select::{Criterion, Env, FitJob, FrameData, JobResult, SelectError, Stop, select};
use crate::typed::TypedStage;
use crate::types::{Candidate, Constraints, FrameModel, GmmSet, Rows, facts};
use nalgebra::DMatrix;
use pipeline::{Facts, ParamError, Port, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub struct Gmm;

/// Params of `gmm`.
#[derive(Clone, Debug, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Number of components: one number, a list of candidates, or `{ min, max }` (default 3).
    #[serde(default = "default_components")]
    pub components: Components,
    /// How to choose among several candidates: `held_out` (default, leave one demo out) or `bic`.
    #[serde(default)]
    pub select: Select,
    /// Initialization: `time_bins` (default) or `kmeans` (k-means++ seeding).
    #[serde(default)]
    pub init: Init,
    /// Added to covariance diagonals, in squared data units (default 1e-6).
    #[serde(default = "default_reg")]
    pub reg_covar: f64,
    /// Convergence tolerance on the mean log-likelihood per sample, nats (default 1e-4).
    #[serde(default = "default_tol")]
    pub tol: f64,
    /// Most EM iterations per start (default 200).
    #[serde(default = "default_max_iter")]
    pub max_iter: usize,
    /// Starts per fit with k-means init; the best final log-likelihood is kept (default 3).
    #[serde(default = "default_restarts")]
    pub restarts: usize,
    /// `per_frame` (default: one mixture per frame, the 2007 structure) or `task_parameterized` (one mixture over
    /// every frame's coordinates, TP-GMM).
    #[serde(default, skip_serializing_if = "Structure::is_per_frame")]
    pub structure: Structure,
}

/// How the frames share a model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Structure {
    /// One GMM per frame, each with its own components (Calinon, Guenter & Billard 2007).
    #[default]
    PerFrame,
    /// One GMM over time and every frame's coordinates; the frames are coupled through shared components
    /// (task-parameterized GMM, Calinon 2016).
    TaskParameterized,
}

impl Structure {
    #[allow(clippy::trivially_copy_pass_by_ref)] // `skip_serializing_if` passes a reference.
    fn is_per_frame(&self) -> bool {
        *self == Self::PerFrame
    }
}

/// A number of components, a list of candidates, or an inclusive range `{ min: 2, max: 6 }`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Components {
    One(usize),
    Candidates(Vec<usize>),
    Range(ComponentRange),
}

impl<'de> Deserialize<'de> for Components {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        const FORMS: &str =
            "`components` is a number (`3`), a list of candidates (`[2, 3, 4]`) or a range (`{ min: 2, max: 6 }`)";
        let v = serde_json::Value::deserialize(d)?;
        let parsed = match &v {
            serde_json::Value::Number(_) => serde_json::from_value(v).map(Self::One),
            serde_json::Value::Array(_) => serde_json::from_value(v).map(Self::Candidates),
            serde_json::Value::Object(_) => serde_json::from_value(v).map(Self::Range),
            _ => return Err(D::Error::custom(format!("got {v}; {FORMS}"))),
        };
        parsed.map_err(|e| D::Error::custom(format!("{e}; {FORMS}")))
    }
}

/// An inclusive range of candidate numbers of components.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ComponentRange {
    pub min: usize,
    pub max: usize,
}

/// Most components a GMM may have.
const MAX_COMPONENTS: usize = 100;
/// Most EM iterations per start.
const MAX_ITER: usize = 10_000;
/// Most k-means starts per fit.
const MAX_RESTARTS: usize = 100;

impl Components {
    fn list(&self) -> Vec<usize> {
        match self {
            Self::One(k) => vec![*k],
            Self::Candidates(ks) => ks.clone(),
            // Bounded so that an absurd range cannot allocate: `validate` rejects it anyway.
            Self::Range(r) => (r.min..=r.max.min(r.min.saturating_add(MAX_COMPONENTS))).collect(),
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Select {
    #[default]
    HeldOut,
    Bic,
    /// The K (the same for every frame) whose reproductions of left-out demos, for their own objects, come closest.
    /// Every candidate records the error of each left-out demo (the leave-one-demo-out table, in the report); a
    /// list of one candidate, `components: [8]`, evaluates that K the same way.
    Reproduction,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    #[default]
    TimeBins,
    Kmeans,
}

fn default_components() -> Components {
    Components::One(3)
}
// One set of defaults: the algorithm's.
fn default_reg() -> f64 {
    crate::algo::gmm::DEFAULT_REG_COVAR
}
fn default_tol() -> f64 {
    crate::algo::gmm::DEFAULT_TOL
}
fn default_max_iter() -> usize {
    crate::algo::gmm::DEFAULT_MAX_ITER
}
fn default_restarts() -> usize {
    crate::algo::gmm::DEFAULT_RESTARTS
}

impl TypedStage for Gmm {
    type Params = Params;
    const KIND: &'static str = "gmm";
    // 2: with `select: reproduction`, each candidate records the error of every left-out demo.
    // 3: the vectorized EM kernels (lane sums, a polynomial exponential) change the last bits of every fit; k-means
    // init seeds by greedy k-means++.
    const VERSION: u32 = 3;
    const SUMMARY: &'static str =
        "Fits one GMM per frame over (time, constraint) by EM; K chosen by held-out demos or BIC";
    const INPUTS: &'static [Port] = &[Port::new::<Constraints>("constraints", "task-space constraints")];
    const OUTPUTS: &'static [Port] =
        &[Port::new::<GmmSet>("model", "one GMM per frame, with scores of every candidate K")];

    /// Only k-means initialization draws random numbers; equal time bins are deterministic.
    fn randomized(p: &Params) -> bool {
        p.init == Init::Kmeans
    }

    fn output_facts(_: &Params, inputs: &[&Facts]) -> Vec<Facts> {
        vec![inputs.first().map_or_else(Facts::new, |c| {
            Facts::new().with_from(c, facts::FRAMES).with_from(c, facts::DIMS)
        })]
    }

    fn validate(p: &Params) -> Vec<ParamError> {
        let mut errors = Vec::new();
        if let Components::Range(ComponentRange { min, max }) = p.components
            && !(1 <= min && min <= max && max <= MAX_COMPONENTS)
        {
            errors.push(ParamError::new(
                &["components"],
                format!("`components` range must satisfy 1 ≤ min ≤ max ≤ {MAX_COMPONENTS}, got {min}..={max}"),
            ));
            return errors;
        }
        let ks = p.components.list();
        if ks.is_empty() {
            errors
                .push(ParamError::new(&["components"], "`components` is an empty list").with_hint("e.g. `[2, 3, 4]`"));
        }
        if let Some(k) = ks.iter().find(|k| !(1..=MAX_COMPONENTS).contains(*k)) {
            errors.push(ParamError::new(
                &["components"],
                format!("`components` must be in 1..={MAX_COMPONENTS}, got {k}"),
            ));
        }
        // The EM settings are checked by the algorithm's own rules (one set of rules), the bounds here.
        if let Err((name, reason)) = fit_params(p, 1).check() {
            errors.push(ParamError::new(&[name], format!("`{name}` {reason}")));
        }
        if p.max_iter > MAX_ITER {
            errors.push(ParamError::new(
                &["max_iter"],
                format!("`max_iter` must be in 1..={MAX_ITER}, got {}", p.max_iter),
            ));
        }
        if p.restarts > MAX_RESTARTS {
            errors.push(ParamError::new(
                &["restarts"],
                format!("`restarts` must be in 1..={MAX_RESTARTS}, got {}", p.restarts),
            ));
        }
        errors
    }

    fn compute(p: &Params, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let c: Constraints = ctx.input("constraints")?;
        let set = fit_all(&c, p, &StageEnv { ctx, kmeans: p.init == Init::Kmeans })?;
        let ks = p.components.list();
        let (lo, hi) = (ks.iter().min().copied().unwrap_or(0), ks.iter().max().copied().unwrap_or(0));
        for f in &set.frames {
            for w in f.fit.iter().flat_map(|r| &r.warnings) {
                ctx.warn(format!("frame `{}`: {w}", f.name));
            }
            let k = f.model.priors.len();
            if ks.len() > 1 && (k == lo || k == hi) {
                ctx.warn(format!(
                    "frame `{}`: K = {k} is the {} candidate ({lo} to {hi}); the best K may lie outside the candidates",
                    f.name,
                    if k == lo { "smallest" } else { "largest" }
                ));
            }
        }
        ctx.output("model", &set)
    }
}

/// The engine's side of model selection: labelled seeds, the shared pool, progress and Ctrl-C.
struct StageEnv<'a, 'c> {
    ctx: &'a StageContext<'c>,
    kmeans: bool,
}

impl Env for StageEnv<'_, '_> {
    fn seed(&self, job: &FitJob) -> u64 {
        // Only k-means draws; the stage declares randomness exactly then, so the seed exists.
        if self.kmeans { self.ctx.seed_for(&job.label()).unwrap_or(0) } else { 0 }
    }
    fn map(
        &self,
        jobs: &[FitJob],
        f: &(dyn Fn(&FitJob) -> Option<Result<JobResult, SelectError>> + Sync),
    ) -> Vec<Option<Result<JobResult, SelectError>>> {
        self.ctx.par_map(jobs, f)
    }
    fn finished(&self, done: usize, total: usize) {
        self.ctx.progress(done as f64 / total.max(1) as f64, &format!("{done} of {total} fits"));
    }
    fn cancelled(&self) -> bool {
        self.ctx.cancelled()
    }
}

/// Fits every frame of the constraints, choosing K per frame.
pub fn fit_all(c: &Constraints, p: &Params, env: &dyn Env) -> Result<GmmSet, StageError> {
    let ks = p.components.list();
    let demos = c.frames.first().map_or(0, |f| f.demos.len());
    if ks.len() > 1 && p.select != Select::Bic && demos < 2 {
        return Err(StageError::new(format!("`select: held_out` needs at least 2 demos, got {demos}"))
            .with_hint("add demos, give one `components` value, or use `select: bic`"));
    }
    // A list of candidates, even of one, is evaluated by leave-one-demo-out reproduction.
    if p.select == Select::Reproduction && !matches!(p.components, Components::One(_)) {
        if demos < 2 {
            return Err(StageError::new(format!("`select: reproduction` needs at least 2 demos, got {demos}"))
                .with_hint("add demos, or give one `components` number"));
        }
        return select_by_reproduction(c, p, &ks, env);
    }
    if p.structure == Structure::TaskParameterized {
        return fit_coupled(c, p, &ks, env);
    }
    let data: Vec<FrameData<'_>> =
        c.frames.iter().map(|f| FrameData { time: &c.time_secs, demos: &f.demos }).collect();
    let criterion = match p.select {
        Select::HeldOut => Criterion::HeldOut,
        Select::Bic | Select::Reproduction => Criterion::Bic,
    };
    let selected = select(&data, &ks, criterion, &|k| fit_params(p, k), env).map_err(|stop| match stop {
        Stop::Cancelled => StageError::cancelled(),
        Stop::Fit(e) => fit_error(&c.frames[e.frame].name, e.k, &e.error),
    })?;
    let frames = c
        .frames
        .iter()
        .zip(selected)
        .map(|(f, s)| FrameModel {
            name: f.name.clone(),
            model: s.model,
            fit: Some(s.fit),
            candidates: s
                .candidates
                .into_iter()
                .map(|c| Candidate {
                    components: c.k,
                    log_likelihood: c.report.log_likelihood,
                    bic: c.report.bic,
                    aic: c.report.aic,
                    held_out_ll: c.held_out_ll,
                    held_out_error: None,
                    held_out_errors: Vec::new(),
                })
                .collect(),
        })
        .collect();
    Ok(GmmSet { time_range: time_range(c), frames, coupled: None })
}

/// `structure: task_parameterized`: one mixture over time and every frame's coordinates side by side, K chosen as for
/// one frame; each frame keeps the coupled model's marginal, with the coupled fit and candidates.
fn fit_coupled(c: &Constraints, p: &Params, ks: &[usize], env: &dyn Env) -> Result<GmmSet, StageError> {
    let (model, fit, candidates) = fit_coupled_once(c, None, p, ks, env)?;
    let frames = c
        .frames
        .iter()
        .enumerate()
        .map(|(h, f)| FrameModel {
            name: f.name.clone(),
            model: crate::algo::tpgmm::marginal(&model, h, c.dims),
            fit: Some(fit.clone()),
            candidates: candidates.clone(),
        })
        .collect();
    Ok(GmmSet { time_range: time_range(c), frames, coupled: Some(model) })
}

/// The coupled fit on every demo but `left_out`: the model, its fit report and the candidates' scores.
fn fit_coupled_once(
    c: &Constraints,
    left_out: Option<usize>,
    p: &Params,
    ks: &[usize],
    env: &dyn Env,
) -> Result<(crate::algo::gmm::GmmModel, crate::algo::gmm::FitReport, Vec<Candidate>), StageError> {
    let views: Vec<&[Rows]> = c.frames.iter().map(|f| f.demos.as_slice()).collect();
    let mut stacked = crate::algo::tpgmm::stack(&views);
    if let Some(left) = left_out {
        stacked.remove(left);
    }
    let data = [FrameData { time: &c.time_secs, demos: &stacked }];
    let criterion = match p.select {
        Select::HeldOut if ks.len() > 1 => Criterion::HeldOut,
        _ => Criterion::Bic,
    };
    let names: Vec<&str> = c.frames.iter().map(|f| f.name.as_str()).collect();
    let mut selected = select(&data, ks, criterion, &|k| fit_params(p, k), env).map_err(|stop| match stop {
        Stop::Cancelled => StageError::cancelled(),
        Stop::Fit(e) => fit_error(&format!("coupled ({})", names.join(", ")), e.k, &e.error),
    })?;
    let s = selected.remove(0);
    let candidates = s
        .candidates
        .into_iter()
        .map(|c| Candidate {
            components: c.k,
            log_likelihood: c.report.log_likelihood,
            bic: c.report.bic,
            aic: c.report.aic,
            held_out_ll: c.held_out_ll,
            held_out_error: None,
            held_out_errors: Vec::new(),
        })
        .collect();
    Ok((s.model, s.fit, candidates))
}

/// A fit of every frame on some demos: per frame its model and report, and the coupled model with
/// `structure: task_parameterized` (the frames' models are then its marginals).
struct Fitted {
    frames: Vec<(GmmModel, crate::algo::gmm::FitReport)>,
    coupled: Option<GmmModel>,
}

/// Fits K on every demo but `left_out`; `None` where K cannot be fit on those demos.
fn fit_k(c: &Constraints, p: &Params, k: usize, left_out: Option<usize>, env: &dyn Env) -> Result<Option<Fitted>, StageError> {
    if p.structure == Structure::TaskParameterized {
        return match fit_coupled_once(c, left_out, p, &[k], env) {
            Ok((model, fit, _)) => Ok(Some(Fitted {
                frames: (0..c.frames.len()).map(|h| (crate::algo::tpgmm::marginal(&model, h, c.dims), fit.clone())).collect(),
                coupled: Some(model),
            })),
            Err(e) if e.kind == pipeline::stage::ErrorKind::Cancelled => Err(e),
            Err(_) if left_out.is_some() => Ok(None),
            Err(e) => Err(e),
        };
    }
    let train: Vec<Vec<Rows>> = c
        .frames
        .iter()
        .map(|f| f.demos.iter().enumerate().filter(|(d, _)| Some(*d) != left_out).map(|(_, v)| v.clone()).collect())
        .collect();
    let data: Vec<FrameData<'_>> = train.iter().map(|d| FrameData { time: &c.time_secs, demos: d }).collect();
    match select(&data, &[k], Criterion::Bic, &|k| fit_params(p, k), env) {
        Ok(fits) => Ok(Some(Fitted { frames: fits.into_iter().map(|s| (s.model, s.fit)).collect(), coupled: None })),
        Err(Stop::Cancelled) => Err(StageError::cancelled()),
        Err(Stop::Fit(e)) if left_out.is_none() => Err(fit_error(&c.frames[e.frame].name, e.k, &e.error)),
        Err(Stop::Fit(_)) => Ok(None),
    }
}

/// The reproduction of demo `demo` for its own objects by `fitted`: the product of the frames' GMR Gaussians per step
/// (per frame), or GMR on the coupled model placed in the world (task-parameterized). `None` where it is undefined.
fn reproduce_demo(c: &Constraints, fitted: &Fitted, demo: usize, k: usize) -> Result<Option<Vec<Vec<f64>>>, StageError> {
    use crate::algo::frames::{Rotation, WorldFromObject};
    use crate::algo::gmr::{CovarianceConvention, GmrRegressor};
    use crate::algo::reproduce::{FrameTrack, combine};
    let n = c.time_secs.len();
    let queries = DMatrix::from_column_slice(n, 1, &c.time_secs);
    let outputs: Vec<usize> = (1..=c.dims).collect();
    let poses: Vec<WorldFromObject> = c
        .frames
        .iter()
        .map(|f| {
            // A turned 2-D frame's angle follows from its axis; 3-D frames are taken as placed only.
            let rotation = match f.axes.get(demo) {
                Some(a) if c.dims == 2 => Rotation::Planar(a[1].atan2(a[0])),
                _ => Rotation::Identity,
            };
            WorldFromObject { origin: f.origins[demo].clone(), rotation }
        })
        .collect();
    if let Some(coupled) = &fitted.coupled {
        let Ok(world) = crate::algo::tpgmm::world_model(coupled, c.dims, &poses) else { return Ok(None) };
        let batch = GmrRegressor::new(&world, &[0], &outputs)
            .and_then(|r| r.predict_batch(&queries, CovarianceConvention::TotalCovariance))
            .map_err(|e| StageError::new(format!("coupled model, K = {k}: {e}")))?;
        return Ok(Some(batch.to_rows().0));
    }
    let mut tracks = Vec::with_capacity(fitted.frames.len());
    for (f, (model, _)) in c.frames.iter().zip(&fitted.frames) {
        let batch = GmrRegressor::new(model, &[0], &outputs)
            .and_then(|r| r.predict_batch(&queries, CovarianceConvention::TotalCovariance))
            .map_err(|e| StageError::new(format!("frame `{}`, K = {k}: {e}", f.name)))?;
        tracks.push(batch.to_rows());
    }
    let frames: Vec<FrameTrack<'_>> = tracks.iter().map(|(m, s)| FrameTrack { means: m, covariances: s }).collect();
    Ok(combine(&frames, n, c.dims, &|h, _| poses[h].clone()).ok().map(|combined| combined.mean))
}

/// `select: reproduction`: for every candidate K, each demo in turn is left out, the model (every frame, or the
/// coupled one) is fit on the others and reproduced for the left-out demo's own objects; the K with the smallest mean
/// RMS distance to the left-out demos is kept (the first on ties).
fn select_by_reproduction(c: &Constraints, p: &Params, ks: &[usize], env: &dyn Env) -> Result<GmmSet, StageError> {
    let n = c.time_secs.len();
    let demos = c.frames.first().map_or(0, |f| f.demos.len());
    if c.demos_ee.len() != demos
        || c.demos_ee.iter().any(|d| d.len() != n)
        || c.frames.iter().any(|f| f.origins.len() != demos)
    {
        return Err(StageError::new(
            "`select: reproduction` needs every demo's end-effector path and object positions in the constraints",
        )
        .with_hint("use `task_constraints` output, or `select: held_out`"));
    }
    let mut per_k = Vec::with_capacity(ks.len());
    for &k in ks {
        let Some(all) = fit_k(c, p, k, None, env)? else { unreachable!("a fit on every demo fails with an error") };
        let mut errors = Vec::with_capacity(demos);
        // A K that cannot be fit or reproduced on a fold (too many components for the demos left) is out of the running.
        for left in 0..demos {
            let Some(fitted) = fit_k(c, p, k, Some(left), env)? else { break };
            let Some(mean) = reproduce_demo(c, &fitted, left, k)? else { break };
            let sq: f64 = mean
                .iter()
                .zip(&c.demos_ee[left])
                .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>())
                .sum();
            errors.push((sq / n as f64).sqrt());
        }
        let error = if errors.len() == demos { Some(errors.iter().sum::<f64>() / demos as f64) } else { None };
        if error.is_none() {
            errors.clear();
        }
        per_k.push((k, all, error, errors));
    }
    let score = |e: Option<f64>| e.unwrap_or(f64::INFINITY);
    let best = per_k.iter().enumerate().fold(0, |b, (i, x)| if score(x.2) < score(per_k[b].2) { i } else { b });
    if per_k[best].2.is_none() {
        return Err(StageError::new("no candidate K could be fit with one demo left out")
            .with_hint("give fewer components, or more demos"));
    }
    let frames = c
        .frames
        .iter()
        .enumerate()
        .map(|(fi, f)| FrameModel {
            name: f.name.clone(),
            model: per_k[best].1.frames[fi].0.clone(),
            fit: Some(per_k[best].1.frames[fi].1.clone()),
            candidates: per_k
                .iter()
                .map(|(k, all, err, errors)| {
                    let r = &all.frames[fi].1;
                    Candidate {
                        components: *k,
                        log_likelihood: r.log_likelihood,
                        bic: r.bic,
                        aic: r.aic,
                        held_out_ll: None,
                        held_out_error: *err,
                        held_out_errors: errors.clone(),
                    }
                })
                .collect(),
        })
        .collect();
    let coupled = per_k.swap_remove(best).1.coupled;
    Ok(GmmSet { time_range: time_range(c), frames, coupled })
}

/// The time range of the training data (the default GMR query range).
fn time_range(c: &Constraints) -> Option<[f64; 2]> {
    Some([*c.time_secs.first()?, *c.time_secs.last()?])
}

fn fit_params(p: &Params, k: usize) -> GmmFitParams {
    GmmFitParams {
        components: k,
        init: match p.init {
            Init::TimeBins => GmmInit::TimeBins { dim: 0 },
            Init::Kmeans => GmmInit::KMeans,
        },
        reg_covar: p.reg_covar,
        tol: p.tol,
        max_iter: p.max_iter,
        restarts: p.restarts,
    }
}

fn fit_error(frame: &str, k: usize, e: &crate::algo::gmm::GmmError) -> StageError {
    StageError::new(format!("frame `{frame}`, K = {k}: {e}"))
        .with_hint("try fewer components, a larger `reg_covar`, or more demos")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::select::Serial;
    use crate::types::FrameConstraint;

    fn base() -> Params {
        Params {
            components: Components::One(2),
            select: Select::HeldOut,
            init: Init::TimeBins,
            reg_covar: 1e-6,
            tol: 1e-4,
            max_iter: 200,
            restarts: 1,
            structure: Structure::PerFrame,
        }
    }

    fn line_constraints(demos: usize) -> Constraints {
        let time: Vec<f64> = (0..50).map(|i| f64::from(i) / 49.0).collect();
        let frame = FrameConstraint {
            name: "start".into(),
            demos: (0..demos)
                .map(|d| time.iter().map(|t| vec![t * (1.0 + 0.05 * d as f64), (3.0 * t).sin() * 0.1]).collect())
                .collect(),
            origins: vec![vec![0.0, 0.0]; demos],
            axes: Vec::new(),
        };
        Constraints { dims: 2, time_secs: time, frames: vec![frame], demos_ee: vec![] }
    }

    #[test]
    fn components_in_a_wrong_form_say_which_forms_are_accepted() {
        for bad in [serde_json::json!("abc"), serde_json::json!([2, "x"]), serde_json::json!({ "min": 2 })] {
            let e = serde_json::from_value::<Components>(bad.clone()).unwrap_err().to_string();
            assert!(e.contains("a range (`{ min: 2, max: 6 }`)"), "{bad}: {e}");
            assert!(!e.contains("untagged"), "{e}");
        }
        assert_eq!(serde_json::from_value::<Components>(serde_json::json!(3)).unwrap(), Components::One(3));
    }

    #[test]
    fn fits_each_frame_and_scores_every_candidate() {
        let p = Params { components: Components::Candidates(vec![1, 2, 3]), ..base() };
        let set = fit_all(&line_constraints(3), &p, &Serial { seed: 7 }).unwrap();
        let f = &set.frames[0];
        assert_eq!(f.candidates.len(), 3);
        assert!(f.candidates.iter().all(|c| c.held_out_ll.is_some_and(f64::is_finite)));
        let best = f.candidates.iter().max_by(|a, b| a.held_out_ll.partial_cmp(&b.held_out_ll).unwrap()).unwrap();
        assert_eq!(f.model.priors.len(), best.components);
        assert_eq!(set.time_range, Some([0.0, 1.0]));
        let again = fit_all(&line_constraints(3), &p, &Serial { seed: 7 }).unwrap();
        assert_eq!(serde_json::to_vec(&set).unwrap(), serde_json::to_vec(&again).unwrap());
    }

    /// Two frames seeing the same demos: the start frame and a `goal` frame at (1, 0.2) per demo.
    fn two_frame_constraints(demos: usize) -> Constraints {
        let mut c = line_constraints(demos);
        let start = c.frames[0].clone();
        let goal = FrameConstraint {
            name: "goal".into(),
            demos: start.demos.iter().map(|d| d.iter().map(|y| vec![y[0] - 1.0, y[1] - 0.2]).collect()).collect(),
            origins: vec![vec![1.0, 0.2]; demos],
            axes: Vec::new(),
        };
        c.demos_ee = start.demos.clone();
        c.frames.push(goal);
        c
    }

    #[test]
    fn task_parameterized_fits_one_mixture_whose_marginals_are_the_frames() {
        let p = Params { components: Components::One(3), structure: Structure::TaskParameterized, ..base() };
        let c = two_frame_constraints(3);
        let set = fit_all(&c, &p, &Serial { seed: 1 }).unwrap();
        let coupled = set.coupled.as_ref().expect("a coupled model");
        assert_eq!((coupled.dim(), coupled.n_components()), (5, 3));
        for (h, f) in set.frames.iter().enumerate() {
            assert_eq!(f.model, crate::algo::tpgmm::marginal(coupled, h, 2), "frame {h}");
        }
        // The goal frame sees the start frame's data shifted: the coupled components say so exactly.
        for m in &coupled.means {
            assert!((m[3] - (m[1] - 1.0)).abs() < 1e-9 && (m[4] - (m[2] - 0.2)).abs() < 1e-9, "{m:?}");
        }
        // The default structure leaves no coupled model (and no `coupled` key in the artifact).
        let plain = fit_all(&c, &Params { components: Components::One(3), ..base() }, &Serial { seed: 1 }).unwrap();
        assert!(plain.coupled.is_none() && !serde_json::to_string(&plain).unwrap().contains("coupled"));
        assert!(!serde_json::to_string(&base()).unwrap().contains("structure"));
    }

    fn reproduce_for(set: &GmmSet, objects: &serde_json::Value) -> crate::types::Reproduction {
        let gp: crate::gmr::Params = serde_json::from_value(serde_json::json!({ "samples": 50 })).unwrap();
        let rp: crate::reproduce::Params =
            serde_json::from_value(serde_json::json!({ "start": [0.3, -0.1], "objects": objects })).unwrap();
        crate::reproduce::reproduce(&crate::gmr::regress(set, &gp).unwrap(), &rp).unwrap().0
    }

    #[test]
    fn with_one_frame_both_structures_reproduce_the_same_path() {
        let c = line_constraints(3);
        let per = fit_all(&c, &Params { components: Components::One(3), ..base() }, &Serial { seed: 1 }).unwrap();
        let p = Params { components: Components::One(3), structure: Structure::TaskParameterized, ..base() };
        let tp = fit_all(&c, &p, &Serial { seed: 1 }).unwrap();
        assert_eq!(per.frames[0].model, tp.frames[0].model);
        let (a, b) = (reproduce_for(&per, &serde_json::json!({})), reproduce_for(&tp, &serde_json::json!({})));
        let diff = a.mean.iter().flatten().zip(b.mean.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-9, "largest difference {diff}");
        let diff = a.covariance.iter().flatten().flatten().zip(b.covariance.iter().flatten().flatten());
        assert!(diff.map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) < 1e-9);
    }

    #[test]
    fn a_moved_object_changes_the_coupled_reproduction_from_its_move_on() {
        let p = Params { components: Components::One(3), structure: Structure::TaskParameterized, ..base() };
        let set = fit_all(&two_frame_constraints(3), &p, &Serial { seed: 1 }).unwrap();
        let stay = reproduce_for(&set, &serde_json::json!({ "goal": [1.0, 0.2] }));
        let moved_from_start = reproduce_for(&set, &serde_json::json!({ "goal": [0.8, 0.5] }));
        let moves = serde_json::json!({ "goal": [{ "at_secs": 0.0, "position": [1.0, 0.2] }, { "at_secs": 0.5, "position": [0.8, 0.5] }] });
        let moved = reproduce_for(&set, &moves);
        let at = moved.time_secs.iter().position(|t| *t >= 0.5).unwrap();
        assert_eq!(moved.mean[..at], stay.mean[..at]);
        assert_eq!(moved.mean[at..], moved_from_start.mean[at..]);
        assert_ne!(stay.mean[at..], moved_from_start.mean[at..]);
    }

    #[test]
    fn task_parameterized_selection_by_reproduction_reports_every_fold() {
        let p = Params {
            components: Components::Candidates(vec![1, 2, 3]),
            select: Select::Reproduction,
            structure: Structure::TaskParameterized,
            ..base()
        };
        let set = fit_all(&two_frame_constraints(3), &p, &Serial { seed: 1 }).unwrap();
        let k = set.coupled.as_ref().unwrap().n_components();
        for f in &set.frames {
            assert_eq!(f.candidates.len(), 3);
            assert!(f.candidates.iter().all(|c| c.held_out_errors.len() == 3), "{:?}", f.candidates);
            let best = f.candidates.iter().min_by(|a, b| a.held_out_error.partial_cmp(&b.held_out_error).unwrap());
            assert_eq!(best.unwrap().components, k);
        }
    }

    #[test]
    fn degenerate_data_names_the_frame_and_k_and_never_gives_nan() {
        // Every sample identical and no regularization: the covariance cannot be positive definite.
        let mut c = line_constraints(2);
        for demo in &mut c.frames[0].demos {
            demo.for_each_mut(|y| y.copy_from_slice(&[0.5, 0.5]));
        }
        c.time_secs = vec![1.0; c.time_secs.len()];
        let p = Params { reg_covar: 0.0, ..base() };
        let e = fit_all(&c, &p, &Serial { seed: 0 }).unwrap_err();
        assert!(e.message.starts_with("frame `start`, K = 2: "), "{}", e.message);
        // With the default ridge the same data fits, with finite numbers throughout.
        let ok = fit_all(&c, &Params { components: Components::One(1), ..base() }, &Serial { seed: 0 }).unwrap();
        assert!(ok.frames[0].model.covariances[0].iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn a_range_of_components_reads_from_yaml_style_json() {
        let p: Params = serde_json::from_value(serde_json::json!({"components": {"min": 2, "max": 4}})).unwrap();
        assert_eq!(p.components.list(), vec![2, 3, 4]);
        assert!(
            serde_json::from_value::<Params>(serde_json::json!({"components": {"min": 2, "max": 4, "step": 2}}))
                .is_err()
        );
        let p: Params = serde_json::from_value(serde_json::json!({"components": [2, 5]})).unwrap();
        assert_eq!(p.components.list(), vec![2, 5]);
    }

    #[test]
    fn reproduction_selection_keeps_the_k_with_the_smallest_held_out_error() {
        let p = Params { components: Components::Candidates(vec![1, 2, 4]), select: Select::Reproduction, ..base() };
        let mut c = line_constraints(4);
        assert!(fit_all(&c, &p, &Serial { seed: 3 }).unwrap_err().message.contains("end-effector path"));
        c.demos_ee = c.frames[0].demos.clone();
        let set = fit_all(&c, &p, &Serial { seed: 3 }).unwrap();
        let f = &set.frames[0];
        let errors: Vec<f64> = f.candidates.iter().map(|c| c.held_out_error.unwrap()).collect();
        // Each candidate's error is the mean of its per-demo table.
        for c in &f.candidates {
            assert!(!c.held_out_errors.is_empty());
            let mean = c.held_out_errors.iter().sum::<f64>() / c.held_out_errors.len() as f64;
            assert!((mean - c.held_out_error.unwrap()).abs() < 1e-15);
        }
        assert!(errors.iter().all(|e| e.is_finite() && *e >= 0.0), "{errors:?}");
        let best = f.candidates.iter().min_by(|a, b| a.held_out_error.partial_cmp(&b.held_out_error).unwrap()).unwrap();
        assert_eq!(f.model.priors.len(), best.components);
        assert!(f.candidates.iter().all(|c| c.held_out_ll.is_none()));
        // One candidate in a list is evaluated the same way, with a table of one error per demo; a plain number is
        // a plain fit.
        let one = Params { components: Components::Candidates(vec![2]), ..p.clone() };
        let set = fit_all(&c, &one, &Serial { seed: 3 }).unwrap();
        assert_eq!(set.frames[0].candidates[0].held_out_errors.len(), 4);
        assert_eq!(set.frames[0].candidates[0].held_out_errors, f.candidates[1].held_out_errors);
        let plain = Params { components: Components::One(2), ..p };
        assert!(fit_all(&c, &plain, &Serial { seed: 3 }).unwrap().frames[0].candidates[0].held_out_errors.is_empty());
    }

    #[test]
    fn held_out_with_one_demo_is_an_error() {
        let p = Params { components: Components::Candidates(vec![1, 2]), ..base() };
        let e = fit_all(&line_constraints(1), &p, &Serial { seed: 0 }).unwrap_err();
        assert_eq!(e.message, "`select: held_out` needs at least 2 demos, got 1");
    }

    #[test]
    fn rejected_params() {
        let paths = |p: Params| Gmm::validate(&p).into_iter().map(|e| e.path[0].clone()).collect::<Vec<_>>();
        assert_eq!(paths(Params { components: Components::Candidates(vec![]), ..base() }), ["components"]);
        assert_eq!(paths(Params { components: Components::One(0), ..base() }), ["components"]);
        assert_eq!(
            paths(Params { components: Components::Range(ComponentRange { min: 5, max: 2 }), ..base() }),
            ["components"]
        );
        assert_eq!(
            paths(Params { components: Components::Range(ComponentRange { min: 0, max: 2 }), ..base() }),
            ["components"]
        );
        assert!(
            paths(Params { components: Components::Range(ComponentRange { min: 2, max: 4 }), ..base() }).is_empty()
        );
        let huge = Params { components: Components::Range(ComponentRange { min: 1, max: usize::MAX }), ..base() };
        assert_eq!(paths(huge), ["components"]);
        assert_eq!(paths(Params { components: Components::One(101), ..base() }), ["components"]);
        assert_eq!(paths(Params { reg_covar: -1.0, ..base() }), ["reg_covar"]);
        assert_eq!(paths(Params { reg_covar: f64::NAN, ..base() }), ["reg_covar"]);
        assert_eq!(paths(Params { tol: -1e-3, ..base() }), ["tol"]);
        assert!(paths(Params { tol: 0.0, ..base() }).is_empty(), "tol 0 runs every iteration, as the algorithm allows");
        assert_eq!(paths(Params { max_iter: 0, ..base() }), ["max_iter"]);
        assert_eq!(paths(Params { restarts: 0, ..base() }), ["restarts"]);
        assert_eq!(paths(Params { max_iter: MAX_ITER + 1, ..base() }), ["max_iter"]);
        assert_eq!(paths(Params { restarts: 1_000_000, ..base() }), ["restarts"]);
        assert!(paths(base()).is_empty());
    }
}
