//! Runs a plan: topological order, independent stages in parallel, cache lookups by content, outputs published atomically.

use crate::cache::{Cache, Entry, Lookup, OutputRef};
use crate::fsutil::link_or_copy_in;
use crate::hash::ContentHash;
use crate::plan::Plan;
use crate::stage::{
    Blob, CheckPolicy, ContextParts, ErrorKind, Farm, FileInput, Input, Reporter, Resources, StageContext, StageError,
};
use petgraph::graph::NodeIndex;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Where runs read and write: the cache, run records, and browsable outputs.
#[derive(Clone, Debug)]
pub struct Workspace {
    /// The artifacts folder (default `artifacts/`).
    pub root: PathBuf,
    pub cache: Cache,
}

impl Workspace {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        let root = root.into();
        let cache = Cache::new(root.join(".cache"));
        Self { root, cache }
    }

    /// Browsable outputs of an experiment.
    pub fn outputs_dir(&self, experiment: &str) -> PathBuf {
        self.root.join(experiment)
    }

    pub fn runs_dir(&self, experiment: &str) -> PathBuf {
        self.root.join("runs").join(experiment)
    }
}

/// How to run.
pub struct RunOptions {
    /// Worker threads (at least 1).
    pub jobs: usize,
    /// Set by Ctrl-C: no new stage starts, running ones are asked to stop.
    pub cancel: Arc<AtomicBool>,
    /// `check` only: a cache whose verified entries are taken for stages with the `trust` policy.
    pub trusted: Option<Cache>,
    /// Stages may start external programs (a `command` fitness); off unless the user asks (`--allow-commands`).
    pub allow_commands: bool,
    /// A cluster that computes the instances that miss the cache (`--executor slurm`); `None` computes them here.
    pub remote: Option<Arc<dyn Remote>>,
}

impl RunOptions {
    pub fn new(jobs: usize, cancel: Arc<AtomicBool>) -> Self {
        Self { jobs, cancel, trusted: None, allow_commands: false, remote: None }
    }
}

/// Receives progress; the CLI draws it.
pub trait Observer: Sync {
    fn started(&self, _label: &str) {}
    fn progress(&self, _label: &str, _fraction: f64, _message: &str) {}
    fn finished(&self, _label: &str, _outcome: &Outcome) {}
    fn warn(&self, _message: &str) {}
}

/// An observer that shows nothing.
pub struct Quiet;
impl Observer for Quiet {}

/// What became of one stage instance.
#[derive(Clone, Debug)]
pub enum Outcome {
    Done(Done),
    Failed(StageError),
    /// The stage computed its outputs but a check on them failed: they are published and feed downstream
    /// stages (figures of a missed reach), never cached; the run fails.
    CheckFailed(Done, StageError),
    /// An upstream stage failed (named).
    Skipped(String),
    Cancelled,
}

/// A computed or cached stage instance.
#[derive(Clone, Debug)]
pub struct Done {
    pub key: ContentHash,
    pub hit: bool,
    /// Taken from a trusted cache by `check` instead of recomputed.
    pub trusted: bool,
    pub duration: Duration,
    pub inputs: Vec<ContentHash>,
    pub files: Vec<(String, ContentHash)>,
    /// Hashes of the outputs; the bytes stay in the cache and are read when needed.
    pub outputs: Vec<OutputRef>,
    pub warnings: Vec<String>,
}

/// The outcome of every instance, indexed like the plan's graph.
pub struct Report {
    pub outcomes: Vec<Outcome>,
    /// The plan's label of each instance, in the same order.
    pub labels: Vec<String>,
    pub wall: Duration,
    /// Why the run's files could not be made durable (a failed fsync: the disk is failing or full), if they could
    /// not. They are published and readable; a power failure could still lose them.
    pub unsynced: Option<String>,
}

impl Report {
    pub fn succeeded(&self) -> bool {
        self.outcomes.iter().all(|o| matches!(o, Outcome::Done(_)))
    }
    pub fn cancelled(&self) -> bool {
        self.outcomes.iter().any(|o| matches!(o, Outcome::Cancelled))
    }
}

/// The fields hashed into a cache key, in a fixed order.
#[derive(Serialize)]
struct KeyMaterial<'a> {
    lfd_cache: u32,
    kind: &'a str,
    version: u32,
    params: &'a serde_json::Value,
    rng_seed: Option<u64>,
    inputs: &'a [ContentHash],
    files: &'a [(String, ContentHash)],
}

/// The cache key of an instance given its input and file hashes.
pub fn cache_key(
    plan: &Plan<'_>,
    node: NodeIndex,
    inputs: &[ContentHash],
    files: &[(String, ContentHash)],
) -> ContentHash {
    let n = &plan.graph[node];
    key_of(n.stage.kind(), n.stage.version(), &n.params.json, n.randomized.then_some(n.rng_seed), inputs, files)
}

/// The cache key from its material: kind, version, checked params, the RNG seed of a randomized stage, input
/// hashes in port order, and file hashes in path order. Lock files are checked against it.
pub fn key_of(
    kind: &str,
    version: u32,
    params: &serde_json::Value,
    rng_seed: Option<u64>,
    inputs: &[ContentHash],
    files: &[(String, ContentHash)],
) -> ContentHash {
    let material = KeyMaterial { lfd_cache: 1, kind, version, params, rng_seed, inputs, files };
    // Serializing plain strings, numbers and JSON values cannot fail.
    ContentHash::of(&serde_json::to_vec(&material).expect("key material serializes"))
}

/// Expands the instance's file globs against the experiment folder and reads the files, sorted by path.
pub fn read_files(plan: &Plan<'_>, node: NodeIndex) -> Result<Vec<FileInput>, StageError> {
    let n = &plan.graph[node];
    let mut files: Vec<FileInput> = Vec::new();
    // Patterns that start with `!` exclude what the others match (as in `.gitignore`).
    let (excludes, includes): (Vec<String>, Vec<String>) =
        n.stage.file_patterns(&n.params).into_iter().partition(|p| p.starts_with('!'));
    let excludes: Vec<glob::Pattern> = excludes
        .iter()
        .map(|p| glob::Pattern::new(&p[1..]).map_err(|e| StageError::invalid(format!("bad file pattern `{p}`: {e}"))))
        .collect::<Result<_, _>>()?;
    let excluded = |rel: &str| excludes.iter().any(|x| x.matches(rel));
    for pattern in includes {
        // The folder is literal text; only the pattern written in the experiment is a glob.
        let base = glob::Pattern::escape(&plan.base_dir.to_string_lossy());
        let full_text = if base.is_empty() { pattern.clone() } else { format!("{base}/{pattern}") };
        let paths =
            glob::glob(&full_text).map_err(|e| StageError::invalid(format!("bad file pattern `{pattern}`: {e}")))?;
        let mut matched = Vec::new();
        for entry in paths {
            let path =
                entry.map_err(|e| StageError::io(format!("cannot read `{}`: {}", e.path().display(), e.error())))?;
            let meta = std::fs::symlink_metadata(&path)
                .map_err(|e| StageError::io(format!("cannot read `{}`: {e}", path.display())))?;
            if meta.is_dir() {
                continue;
            }
            // Every match must resolve to a regular file inside the project (or an allowed folder): a link
            // that dangles, loops or leads elsewhere is refused, never skipped in silence.
            let real = crate::paths::check_read(&path, &plan.read_roots).map_err(|m| {
                StageError::invalid(m).with_hint(
                    "links in data folders must stay inside the project; `--allow-read DIR` admits another folder",
                )
            })?;
            if !real.is_file() {
                if real.is_dir() {
                    continue;
                }
                return Err(StageError::invalid(format!("`{}` is not a regular file", path.display())));
            }
            matched.push(path);
        }
        matched.sort();
        if matched.is_empty() {
            return Err(StageError::invalid(format!(
                "no file matches `{pattern}` (looked in `{}`)",
                display_dir(&plan.base_dir)
            ))
            .with_hint("paths are relative to the experiment file's folder"));
        }
        let before = files.len();
        for path in matched {
            let rel = path.strip_prefix(&plan.base_dir).unwrap_or(&path).to_string_lossy().replace('\\', "/");
            // A file two patterns match is read once.
            if excluded(&rel) || files.iter().any(|f| f.path == rel) {
                continue;
            }
            // Hashed in pieces: a file larger than memory is never held whole by the engine.
            let hash = std::fs::File::open(&path)
                .and_then(ContentHash::of_reader)
                .map_err(|e| StageError::io(format!("cannot read `{}`: {e}", path.display())))?;
            files.push(FileInput::on_disk(rel, path, hash));
        }
        if files.len() == before && !excludes.is_empty() {
            return Err(StageError::invalid(format!("every file that `{pattern}` matches is excluded"))
                .with_hint("check the exclusions (patterns starting with `!`)"));
        }
    }
    Ok(files)
}

fn display_dir(p: &Path) -> String {
    if p.as_os_str().is_empty() { ".".into() } else { p.display().to_string() }
}

/// Scheduling state shared by the pool's tasks.
struct Sched {
    waiting_on: Vec<usize>,
    outcomes: Vec<Option<Outcome>>,
}

struct Shared<'p, 'r> {
    plan: &'p Plan<'r>,
    ws: &'p Workspace,
    options: &'p RunOptions,
    observer: &'p dyn Observer,
    sched: Mutex<Sched>,
}

/// Runs every instance of the plan on one pool of `-j` threads (rayon), which stages share for their own
/// parallel work ([`StageContext::par_map`]): never more than `-j` busy threads. Outputs of finished stages are
/// published even when others fail.
pub fn execute(plan: &Plan<'_>, ws: &Workspace, options: &RunOptions, observer: &dyn Observer) -> Report {
    let start = Instant::now();
    // Stages publish their outputs atomically and go on; the fsyncs run beside them and the run waits for them at
    // its end (`fsutil::DeferredSyncs`).
    let syncs = crate::fsutil::DeferredSyncs::begin();
    let count = plan.graph.node_count();
    let waiting_on: Vec<usize> = plan
        .graph
        .node_indices()
        .map(|n| plan.graph[n].inputs.iter().flatten().map(|i| i.0).collect::<BTreeSet<_>>().len())
        .collect();
    let ready: Vec<usize> = (0..count).filter(|&i| waiting_on[i] == 0).collect();
    let shared =
        Shared { plan, ws, options, observer, sched: Mutex::new(Sched { waiting_on, outcomes: vec![None; count] }) };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.jobs.max(1))
        .thread_name(|i| format!("lfd-worker-{i}"))
        .build();
    match pool {
        Ok(pool) => pool.scope_fifo(|s| {
            for i in ready {
                launch(s, &shared, i);
            }
        }),
        Err(e) => {
            if let Ok(mut sched) = shared.sched.lock() {
                for o in &mut sched.outcomes {
                    *o = Some(Outcome::Failed(StageError::new(format!("cannot start worker threads: {e}"))));
                }
            }
        }
    }
    let outcomes = shared.sched.into_inner().map_or_else(|p| p.into_inner().outcomes, |s| s.outcomes);
    let unsynced = syncs.finish().err();
    Report {
        outcomes: outcomes.into_iter().map(|o| o.unwrap_or(Outcome::Cancelled)).collect(),
        labels: plan.graph.node_indices().map(|n| plan.label(n)).collect(),
        wall: start.elapsed(),
        unsynced,
    }
}

/// Runs instance `i` as a pool task; when it ends, launches the instances that were waiting only for it.
fn launch<'s>(scope: &rayon::ScopeFifo<'s>, shared: &'s Shared<'s, 's>, i: usize) {
    scope.spawn_fifo(move |scope| {
        let outcome =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_node(shared, i))).unwrap_or_else(|payload| {
                Outcome::Failed(StageError::new(format!("internal error (a panic): {}", panic_text(&*payload))))
            });
        let plan = shared.plan;
        let node = NodeIndex::new(i);
        let mut children: Vec<usize> = plan.graph.neighbors(node).map(NodeIndex::index).collect();
        children.sort_unstable();
        children.dedup();
        let ready: Vec<usize> = {
            let mut sched = match shared.sched.lock() {
                Ok(g) => g,
                Err(p) => p.into_inner(),
            };
            sched.outcomes[i] = Some(outcome);
            children
                .into_iter()
                .filter(|&c| {
                    sched.waiting_on[c] -= 1;
                    sched.waiting_on[c] == 0
                })
                .collect()
        };
        for c in ready {
            launch(scope, shared, c);
        }
    });
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_default()
}

/// Gathers an instance's inputs from finished upstream instances and runs it (or skips or cancels it).
fn run_node(shared: &Shared<'_, '_>, i: usize) -> Outcome {
    let plan = shared.plan;
    let node = NodeIndex::new(i);
    let n = &plan.graph[node];
    let mut upstream_failed = None;
    let mut inputs = Vec::with_capacity(n.inputs.len());
    {
        let sched = match shared.sched.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        for input in &n.inputs {
            let Some((up, out)) = *input else {
                inputs.push(None);
                continue;
            };
            match &sched.outcomes[up.index()] {
                Some(Outcome::Done(d) | Outcome::CheckFailed(d, _)) => {
                    inputs.push(Some(Input { blob: Blob { hash: d.outputs[out].hash, size: d.outputs[out].size } }));
                }
                _ => upstream_failed = Some(plan.label(up)),
            }
        }
    }
    let label = plan.label(node);
    let outcome = match upstream_failed {
        Some(up) => Outcome::Skipped(up),
        None if shared.options.cancel.load(std::sync::atomic::Ordering::Relaxed) => Outcome::Cancelled,
        None => {
            shared.observer.started(&label);
            run_one(shared, node, inputs, &label)
        }
    };
    shared.observer.finished(&label, &outcome);
    outcome
}

/// Passes a stage's progress and warnings to the observer, under the stage's label.
struct Relay<'a> {
    observer: &'a dyn Observer,
    label: &'a str,
}

impl Reporter for Relay<'_> {
    fn progress(&self, fraction: f64, message: &str) {
        self.observer.progress(self.label, fraction, message);
    }
    fn warn(&self, message: &str) {
        self.observer.warn(&format!("stage `{}`: {message}", self.label));
    }
}

fn run_one(shared: &Shared<'_, '_>, node: NodeIndex, inputs: Vec<Option<Input>>, label: &str) -> Outcome {
    let (plan, ws, observer) = (shared.plan, shared.ws, shared.observer);
    let started = Instant::now();
    let n = &plan.graph[node];
    let files = match read_files(plan, node) {
        Ok(f) => f,
        Err(e) => return Outcome::Failed(e),
    };
    let file_hashes: Vec<(String, ContentHash)> = files.iter().map(|f| (f.path.clone(), f.hash)).collect();
    let input_hashes: Vec<ContentHash> =
        inputs.iter().map(|i| i.map_or(ContentHash::ABSENT, |i| i.blob.hash)).collect();
    let key = cache_key(plan, node, &input_hashes, &file_hashes);
    let done = |entry: &Entry, hit: bool, trusted: bool, duration: Duration| Done {
        key,
        hit,
        trusted,
        duration,
        inputs: input_hashes.clone(),
        files: file_hashes.clone(),
        outputs: entry.outputs.clone(),
        warnings: entry.warnings.clone(),
    };
    let expected = n.stage.outputs().len();
    match ws.cache.get(&key) {
        Lookup::Hit(entry) if entry.outputs.len() == expected => {
            return publish(plan, ws, node, done(&entry, true, false, started.elapsed()));
        }
        Lookup::Hit(..) => observer.warn(&format!(
            "cache entry {} of stage `{label}` has the wrong number of outputs; recomputing",
            key.short()
        )),
        Lookup::Corrupt(reason) => {
            observer
                .warn(&format!("cache entry {} of stage `{label}` is corrupt ({reason}); recomputing", key.short()));
        }
        Lookup::Miss => {}
    }
    // `check` trusts a verified entry of the user's cache for stages whose policy says so.
    if let Some(trusted) = shared.options.trusted.as_ref().filter(|_| n.check_policy == CheckPolicy::Trust)
        && let Lookup::Hit(entry) = trusted.get(&key)
        && entry.outputs.len() == expected
    {
        return match ws.cache.adopt(trusted, &entry) {
            Ok(entry) => publish(plan, ws, node, done(&entry, true, true, started.elapsed())),
            Err(e) => Outcome::Failed(StageError::write(format!("cannot copy a trusted cache entry: {e}"), &e)),
        };
    }
    let task = RemoteTask {
        label: label.to_owned(),
        stage_id: n.stage_id.clone(),
        key,
        inputs: inputs.iter().map(|i| i.map(|i| (i.blob.hash, i.blob.size))).collect(),
        resources: n.resources,
        request: None,
    };
    let relay = Relay { observer, label };
    let computed = match shared.options.remote.as_deref() {
        // The cluster computes the instance in a job of its own and stores it in the shared cache.
        Some(remote) if !n.stage.farms(&n.params) => match remote.compute(&task, &relay) {
            Ok(result) => result.into_computed(ws, &key, expected, remote.grace()),
            Err(e) => Computed::Failed(e),
        },
        // This instance runs here and sends its expensive requests to the cluster.
        // Its own pool: the run's pool threads block on other instances' jobs, and a thread of this stage that
        // helped with the run's queue while waiting for its own parallel work could wait on one of them.
        Some(remote) => {
            let farm = remote.farm(&task);
            let threads = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
            match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                Ok(pool) => pool.install(|| {
                    compute(plan, ws, shared.options, &relay, node, inputs, &files, key, Some(farm.as_ref()))
                }),
                Err(e) => Computed::Failed(StageError::new(format!("cannot start worker threads: {e}"))),
            }
        }
        None => compute(plan, ws, shared.options, &relay, node, inputs, &files, key, None),
    };
    match computed {
        Computed::Stored(entry, duration) => publish(plan, ws, node, done(&entry, false, false, duration)),
        Computed::CheckFailed(outputs, e, duration) => {
            let d = Done {
                key,
                hit: false,
                trusted: false,
                duration,
                inputs: input_hashes.clone(),
                files: file_hashes.clone(),
                outputs,
                warnings: Vec::new(),
            };
            match publish(plan, ws, node, d) {
                Outcome::Done(d) => Outcome::CheckFailed(d, e),
                other => other,
            }
        }
        Computed::Failed(e) => Outcome::Failed(e),
        Computed::Cancelled => Outcome::Cancelled,
        Computed::Served(_) => Outcome::Failed(StageError::new("internal error: a request was served for an instance")),
    }
}

/// What computing one instance gave.
pub enum Computed {
    /// Stored in the cache.
    Stored(Entry, Duration),
    /// All outputs written (as blobs), then a check on them failed: never cached.
    CheckFailed(Vec<OutputRef>, StageError, Duration),
    Failed(StageError),
    Cancelled,
    /// A request of [`Stage::serve`](crate::stage::Stage::serve) was served (its results are in the memo store).
    Served(Duration),
}

/// Runs the stage of `node` on its inputs and files and stores the entry under `key`. Runs on the current rayon
/// pool, which the stage's own parallel work shares.
#[allow(clippy::too_many_arguments)]
fn compute(
    plan: &Plan<'_>,
    ws: &Workspace,
    options: &RunOptions,
    reporter: &dyn Reporter,
    node: NodeIndex,
    inputs: Vec<Option<Input>>,
    files: &[FileInput],
    key: ContentHash,
    farm: Option<&dyn Farm>,
) -> Computed {
    let started = Instant::now();
    let n = &plan.graph[node];
    let ctx = context(plan, ws, options, reporter, node, inputs, files, key, farm);
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| n.stage.run(&ctx)));
    let produced = ctx.produced();
    let complete: Option<Vec<Blob>> = produced.iter().copied().collect();
    let outputs = |blobs: &[Blob]| -> Vec<OutputRef> {
        n.stage
            .outputs()
            .iter()
            .zip(blobs)
            .map(|(p, b)| OutputRef { name: p.name.to_owned(), ty: p.ty.name.to_owned(), hash: b.hash, size: b.size })
            .collect()
    };
    match result {
        // A stage that finished after Ctrl-C is kept: its result is complete and valid.
        Ok(Ok(())) => {
            let Some(blobs) = complete else {
                let missing: Vec<&str> =
                    n.stage.outputs().iter().zip(&produced).filter(|(_, b)| b.is_none()).map(|(p, _)| p.name).collect();
                return Computed::Failed(StageError::new(format!(
                    "internal error: `{}` did not write output {}",
                    n.stage.kind(),
                    missing.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", ")
                )));
            };
            let duration = started.elapsed();
            let entry = Entry {
                key,
                kind: n.stage.kind().to_owned(),
                stage_id: n.stage_id.clone(),
                outputs: outputs(&blobs),
                duration_ms: duration.as_secs_f64() * 1e3,
                lfd_version: env!("CARGO_PKG_VERSION").to_owned(),
                warnings: ctx.warnings(),
                checksum: ContentHash([0; 32]),
            };
            match ws.cache.put_entry(entry) {
                Ok(stored) => {
                    ctx.clear_checkpoint();
                    Computed::Stored(stored, duration)
                }
                Err(e) => Computed::Failed(StageError::write(
                    format!("cannot write the cache in `{}`: {e}", ws.cache.root().display()),
                    &e,
                )),
            }
        }
        Ok(Err(e)) if e.is_cancelled() => Computed::Cancelled,
        Ok(Err(e)) if e.outputs_kept && complete.is_some() => {
            Computed::CheckFailed(outputs(&complete.unwrap_or_default()), e, started.elapsed())
        }
        Ok(Err(e)) => Computed::Failed(e),
        Err(panic) => Computed::Failed(
            StageError::new(format!("internal error in `{}`: {}", n.stage.kind(), panic_text(&*panic)))
                .with_hint("this is a bug in lfd; please report it with the experiment file"),
        ),
    }
}

/// The context an instance runs in: here, or in a job serving one of its requests.
#[allow(clippy::too_many_arguments)]
fn context<'a>(
    plan: &'a Plan<'_>,
    ws: &'a Workspace,
    options: &'a RunOptions,
    reporter: &'a dyn Reporter,
    node: NodeIndex,
    inputs: Vec<Option<Input>>,
    files: &'a [FileInput],
    key: ContentHash,
    farm: Option<&'a dyn Farm>,
) -> StageContext<'a> {
    let n = &plan.graph[node];
    StageContext::new(ContextParts {
        stage_id: &n.stage_id,
        stage: n.stage,
        params: &n.params,
        inputs,
        files,
        seed: n.randomized.then_some(n.rng_seed),
        key,
        reporter,
        cancel: &options.cancel,
        sink: &ws.cache,
        store: Some(&ws.cache),
        workdir: &plan.base_dir,
        allow_commands: options.allow_commands,
        farm,
    })
}

/// A cluster that computes instances in jobs of their own, over the same cache (`--executor slurm`).
pub trait Remote: Send + Sync {
    /// Computes the instance in a job and waits for it to end. `Err` when the job itself failed (did not start,
    /// was killed, ended without a result): the error names the job and its log.
    fn compute(&self, task: &RemoteTask, reporter: &dyn Reporter) -> Result<TaskResult, StageError>;
    /// Where a stage that farms out its own requests ([`Stage::farms`](crate::stage::Stage::farms)) sends them; it runs in this process.
    fn farm<'a>(&'a self, task: &RemoteTask) -> Box<dyn Farm + 'a>;
    /// How long another machine's new files may take to show here (a network filesystem's caching).
    fn grace(&self) -> Duration;
}

/// One instance (or one request of it) as a job receives it: enough to rebuild it from the experiment and
/// the shared cache, and to check it is the same instance (its key).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteTask {
    /// The plan's label of the instance (stage id and variants).
    pub label: String,
    pub stage_id: String,
    pub key: ContentHash,
    /// Per input port: the upstream output's hash and size, `None` for an optional input left unwired.
    pub inputs: Vec<Option<(ContentHash, u64)>>,
    pub resources: Resources,
    /// A request for [`Stage::serve`](crate::stage::Stage::serve) (hex), or `None` to compute the instance.
    #[serde(default)]
    pub request: Option<String>,
}

/// How a job's task ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskStatus {
    /// Computed and stored (or a request served).
    Done,
    /// All outputs written, then a check on them failed (the outputs are in the shared cache, not an entry).
    CheckFailed,
    Failed,
    /// Stopped by a signal (the driver's Ctrl-C, scancel).
    Cancelled,
    /// Stopped by Slurm at the job's time limit.
    TimedOut,
}

/// How a job ended, as it reports it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskResult {
    pub status: TaskStatus,
    #[serde(default)]
    pub message: String,
    #[serde(default)]
    pub hint: Option<String>,
    /// What kind of failure (it decides the exit code), for `failed` and `check_failed`.
    #[serde(default)]
    pub kind: Option<ErrorKind>,
    /// The outputs of a `check_failed` instance (blobs in the shared cache).
    #[serde(default)]
    pub outputs: Vec<OutputRef>,
    #[serde(default)]
    pub duration_ms: f64,
}

impl TaskResult {
    /// A task that ended with `status` and nothing else to say.
    pub fn bare(status: TaskStatus) -> Self {
        Self { status, message: String::new(), hint: None, kind: None, outputs: Vec::new(), duration_ms: 0.0 }
    }

    /// A task that failed with `e`.
    pub fn failed(e: &StageError) -> Self {
        Self {
            message: e.message.clone(),
            hint: e.hint.clone(),
            kind: Some(e.kind),
            ..Self::bare(if e.outputs_kept { TaskStatus::CheckFailed } else { TaskStatus::Failed })
        }
    }

    fn of(computed: &Computed) -> Self {
        match computed {
            Computed::Stored(_, d) | Computed::Served(d) => {
                Self { duration_ms: d.as_secs_f64() * 1e3, ..Self::bare(TaskStatus::Done) }
            }
            Computed::CheckFailed(outputs, e, d) => Self {
                outputs: outputs.clone(),
                duration_ms: d.as_secs_f64() * 1e3,
                status: TaskStatus::CheckFailed,
                ..Self::failed(e)
            },
            Computed::Failed(e) => Self { status: TaskStatus::Failed, ..Self::failed(e) },
            Computed::Cancelled => Self::bare(TaskStatus::Cancelled),
        }
    }

    /// The error a failed job reported.
    pub fn error(&self) -> StageError {
        StageError {
            message: self.message.clone(),
            hint: self.hint.clone(),
            kind: self.kind.unwrap_or(ErrorKind::Compute),
            outputs_kept: false,
        }
    }

    /// What the driver makes of a job's report: the entry it stored, read back from the shared cache and verified.
    /// A shared filesystem may show another machine's new files late: a missing entry is looked for a while.
    fn into_computed(self, ws: &Workspace, key: &ContentHash, expected: usize, grace: Duration) -> Computed {
        let duration = Duration::from_secs_f64(self.duration_ms.max(0.0) / 1e3);
        match self.status {
            TaskStatus::Done => {
                let since = Instant::now();
                loop {
                    match ws.cache.get(key) {
                        Lookup::Hit(entry) if entry.outputs.len() == expected => {
                            return Computed::Stored(entry, duration);
                        }
                        Lookup::Corrupt(why) if !why.ends_with("is missing") || since.elapsed() >= grace => {
                            return Computed::Failed(StageError::io(format!(
                                "the job's cache entry {} is corrupt ({why})",
                                key.short()
                            )));
                        }
                        // Not there yet, or a blob of it not yet (a blob may show later than its entry).
                        _ if since.elapsed() < grace => std::thread::sleep(Duration::from_millis(500)),
                        _ => {
                            return Computed::Failed(
                                StageError::io(format!(
                                    "the job reported success but its cache entry {} is not in `{}`",
                                    key.short(),
                                    ws.cache.root().display()
                                ))
                                .with_hint(
                                    "every node of the cluster must see the same cache folder (a shared filesystem)",
                                ),
                            );
                        }
                    }
                }
            }
            TaskStatus::CheckFailed if self.outputs.len() == expected => {
                let mut e = self.error();
                e.outputs_kept = true;
                Computed::CheckFailed(self.outputs, e, duration)
            }
            TaskStatus::Cancelled => Computed::Cancelled,
            TaskStatus::CheckFailed | TaskStatus::Failed | TaskStatus::TimedOut => Computed::Failed(self.error()),
        }
    }
}

/// Serves one task in a job: rebuilds the instance from the plan, checks it is the one the driver planned (same
/// key from the same inputs and files), then computes and stores it, or serves its request. Uses the current
/// rayon pool.
pub fn serve_task(
    plan: &Plan<'_>,
    ws: &Workspace,
    options: &RunOptions,
    task: &RemoteTask,
    reporter: &dyn Reporter,
) -> TaskResult {
    let syncs = crate::fsutil::DeferredSyncs::begin();
    let computed = serve_inner(plan, ws, options, task, reporter);
    // The driver reads the result from the shared cache once the job has ended: durable before that.
    match syncs.finish() {
        Ok(()) => TaskResult::of(&computed),
        Err(e) => {
            TaskResult::of(&Computed::Failed(StageError::io(format!("cannot make the job's results durable: {e}"))))
        }
    }
}

fn serve_inner(
    plan: &Plan<'_>,
    ws: &Workspace,
    options: &RunOptions,
    task: &RemoteTask,
    reporter: &dyn Reporter,
) -> Computed {
    let Some(node) = plan.graph.node_indices().find(|&i| plan.label(i) == task.label) else {
        return Computed::Failed(StageError::invalid(format!(
            "the experiment has no stage instance `{}` (it changed since the run was submitted)",
            task.label
        )));
    };
    let n = &plan.graph[node];
    if n.stage.inputs().len() != task.inputs.len() {
        return Computed::Failed(StageError::invalid(format!(
            "stage `{}` changed since the run was submitted",
            task.label
        )));
    }
    let files = match read_files(plan, node) {
        Ok(f) => f,
        Err(e) => return Computed::Failed(e),
    };
    let file_hashes: Vec<(String, ContentHash)> = files.iter().map(|f| (f.path.clone(), f.hash)).collect();
    let input_hashes: Vec<ContentHash> = task.inputs.iter().map(|i| i.map_or(ContentHash::ABSENT, |i| i.0)).collect();
    let key = cache_key(plan, node, &input_hashes, &file_hashes);
    if key != task.key {
        return Computed::Failed(
            StageError::invalid(format!(
                "stage `{}` is not the instance the run submitted (key {} here, {} there): the experiment, its files or lfd changed meanwhile",
                task.label,
                key.short(),
                task.key.short()
            ))
            .with_hint("every job must run the same lfd on the same project; run again"),
        );
    }
    let inputs: Vec<Option<Input>> =
        task.inputs.iter().map(|i| i.map(|(hash, size)| Input { blob: Blob { hash, size } })).collect();
    match &task.request {
        Some(hex) => {
            let Some(request) = crate::hash::bytes_from_hex(hex) else {
                return Computed::Failed(StageError::invalid("a job's request is not hex"));
            };
            let ctx = context(plan, ws, options, reporter, node, inputs, &files, key, None);
            let started = Instant::now();
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| n.stage.serve(&ctx, &request))) {
                Ok(Ok(())) => Computed::Served(started.elapsed()),
                Ok(Err(e)) if e.is_cancelled() => Computed::Cancelled,
                Ok(Err(e)) => Computed::Failed(e),
                Err(panic) => Computed::Failed(StageError::new(format!(
                    "internal error in `{}`: {}",
                    n.stage.kind(),
                    panic_text(&*panic)
                ))),
            }
        }
        None => {
            let expected = n.stage.outputs().len();
            // Another job (or a run beside this one) may have stored it meanwhile.
            if let Lookup::Hit(entry) = ws.cache.get(&key)
                && entry.outputs.len() == expected
            {
                return Computed::Stored(entry, Duration::ZERO);
            }
            compute(plan, ws, options, reporter, node, inputs, &files, key, None)
        }
    }
}

/// Removes the published outputs of instances that did not finish in this run (failed, skipped, cancelled), so
/// that the browsable folder never mixes this run's outputs with an older run's. Only lfd's own output files
/// (named by the ports) are removed, only regular files, and no link is followed.
pub fn unpublish_unfinished(plan: &Plan<'_>, ws: &Workspace, report: &Report) {
    let base = ws.outputs_dir(&plan.output_name());
    for node in plan.order() {
        if matches!(report.outcomes[node.index()], Outcome::Done(_) | Outcome::CheckFailed(..)) {
            continue;
        }
        for dir in plan.output_dirs(node) {
            if crate::fsutil::ensure_dir_exists_real(&ws.root, &base.join(&dir)).is_err() {
                continue;
            }
            for port in plan.graph[node].stage.outputs() {
                let path = base.join(&dir).join(port.file_name());
                if std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file()) {
                    let _ = std::fs::remove_file(&path);
                }
            }
        }
    }
}

/// Puts outputs into the browsable folder: hard links to the cache's blobs where the filesystem allows (else
/// copies), each placed atomically; a file that already is that blob, or holds the same bytes, is left alone.
fn publish(plan: &Plan<'_>, ws: &Workspace, node: NodeIndex, done: Done) -> Outcome {
    let n = &plan.graph[node];
    let base = ws.outputs_dir(&plan.output_name());
    for dir in plan.output_dirs(node) {
        for (port, out) in n.stage.outputs().iter().zip(&done.outputs) {
            let path = base.join(&dir).join(port.file_name());
            let blob = ws.cache.object_path(&out.hash);
            if same_file(&path, &blob, out) {
                continue;
            }
            if let Err(e) = link_or_copy_in(&ws.root, &blob, &path) {
                return Outcome::Failed(StageError::write(format!("cannot write `{}`: {e}", path.display()), &e));
            }
        }
    }
    Outcome::Done(done)
}

/// Whether `path` already holds the blob: the same file (a hard link, verified when it was looked up), or a
/// regular file with the same size and hash.
fn same_file(path: &Path, blob: &Path, out: &OutputRef) -> bool {
    let Ok(meta) = std::fs::symlink_metadata(path) else { return false };
    if !meta.file_type().is_file() || meta.len() != out.size {
        return false;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if std::fs::metadata(blob).is_ok_and(|b| b.dev() == meta.dev() && b.ino() == meta.ino()) {
            return true;
        }
    }
    std::fs::File::open(path).and_then(ContentHash::of_reader).is_ok_and(|h| h == out.hash)
}
