//! Runs a plan: topological order, independent stages in parallel, cache lookups by content, outputs published atomically.

use crate::cache::{Cache, Entry, Lookup, OutputRef};
use crate::fsutil::write_atomic_in;
use crate::hash::ContentHash;
use crate::plan::Plan;
use crate::stage::{FileInput, StageContext, StageError};
use petgraph::graph::NodeIndex;
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Condvar, Mutex};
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
}

/// Receives progress; the CLI draws it.
pub trait Observer: Sync {
    fn started(&self, _label: &str) {}
    fn progress(&self, _label: &str, _fraction: f64) {}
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
    pub duration: Duration,
    pub inputs: Vec<ContentHash>,
    pub files: Vec<(String, ContentHash)>,
    pub outputs: Vec<OutputRef>,
    pub blobs: Vec<Arc<Vec<u8>>>,
}

/// The outcome of every instance, indexed like the plan's graph.
pub struct Report {
    pub outcomes: Vec<Outcome>,
    pub wall: Duration,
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
    key_of(n.stage.kind(), n.stage.version(), &n.params, n.stage.randomized().then_some(n.rng_seed), inputs, files)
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
    let mut files = Vec::new();
    for pattern in n.stage.file_patterns(&n.params) {
        // The folder is literal text; only the pattern written in the experiment is a glob.
        let base = glob::Pattern::escape(&plan.base_dir.to_string_lossy());
        let full_text = if base.is_empty() { pattern.clone() } else { format!("{base}/{pattern}") };
        let paths =
            glob::glob(&full_text).map_err(|e| StageError::new(format!("bad file pattern `{pattern}`: {e}")))?;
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
            return Err(StageError::new(format!(
                "no file matches `{pattern}` (looked in `{}`)",
                display_dir(&plan.base_dir)
            ))
            .with_hint("paths are relative to the experiment file's folder"));
        }
        for path in matched {
            // Hashed in pieces: a file larger than memory is never held whole by the engine.
            let hash = std::fs::File::open(&path)
                .and_then(ContentHash::of_reader)
                .map_err(|e| StageError::io(format!("cannot read `{}`: {e}", path.display())))?;
            let rel = path.strip_prefix(&plan.base_dir).unwrap_or(&path).to_string_lossy().replace('\\', "/");
            files.push(FileInput::on_disk(rel, path, hash));
        }
    }
    Ok(files)
}

fn display_dir(p: &Path) -> String {
    if p.as_os_str().is_empty() { ".".into() } else { p.display().to_string() }
}

struct State {
    ready: BTreeSet<usize>,
    waiting_on: Vec<usize>,
    outcomes: Vec<Option<Outcome>>,
    running: usize,
    left: usize,
}

/// Runs every instance of the plan. Outputs of finished stages are published even when others fail.
pub fn execute(plan: &Plan<'_>, ws: &Workspace, options: &RunOptions, observer: &dyn Observer) -> Report {
    let start = Instant::now();
    let count = plan.graph.node_count();
    let waiting_on: Vec<usize> = plan
        .graph
        .node_indices()
        .map(|n| plan.graph[n].inputs.iter().map(|i| i.0).collect::<BTreeSet<_>>().len())
        .collect();
    let ready = (0..count).filter(|&i| waiting_on[i] == 0).collect();
    let state = Mutex::new(State { ready, waiting_on, outcomes: vec![None; count], running: 0, left: count });
    let wake = Condvar::new();
    let jobs = options.jobs.clamp(1, count.max(1));
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| worker(plan, ws, options, observer, &state, &wake));
        }
    });
    let outcomes = state.into_inner().map(|s| s.outcomes).unwrap_or_default();
    Report { outcomes: outcomes.into_iter().map(|o| o.unwrap_or(Outcome::Cancelled)).collect(), wall: start.elapsed() }
}

fn worker(
    plan: &Plan<'_>,
    ws: &Workspace,
    options: &RunOptions,
    observer: &dyn Observer,
    state: &Mutex<State>,
    wake: &Condvar,
) {
    let Ok(mut guard) = state.lock() else { return };
    loop {
        if guard.left == 0 {
            wake.notify_all();
            return;
        }
        let Some(i) = guard.ready.pop_first() else {
            guard = match wake.wait_timeout(guard, Duration::from_millis(50)) {
                Ok((g, _)) => g,
                Err(_) => return,
            };
            continue;
        };
        // Gather inputs from finished upstream instances.
        let node = NodeIndex::new(i);
        let n = &plan.graph[node];
        let mut upstream_failed = None;
        let mut inputs = Vec::with_capacity(n.inputs.len());
        for &(up, out) in &n.inputs {
            match &guard.outcomes[up.index()] {
                Some(Outcome::Done(d) | Outcome::CheckFailed(d, _)) => {
                    inputs.push((d.outputs[out].hash, Arc::clone(&d.blobs[out])));
                }
                _ => upstream_failed = Some(plan.label(up)),
            }
        }
        guard.running += 1;
        drop(guard);
        let label = plan.label(node);
        let outcome = match upstream_failed {
            Some(up) => {
                let o = Outcome::Skipped(up);
                observer.finished(&label, &o);
                o
            }
            None if options.cancel.load(std::sync::atomic::Ordering::Relaxed) => {
                observer.finished(&label, &Outcome::Cancelled);
                Outcome::Cancelled
            }
            None => {
                // A panic (in a stage, or in an observer writing to a closed pipe) must not leave the other
                // workers waiting for this instance forever: it becomes this instance's failure.
                let run = std::panic::AssertUnwindSafe(|| {
                    observer.started(&label);
                    let outcome = run_one(plan, ws, node, &inputs, options, observer, &label);
                    observer.finished(&label, &outcome);
                    outcome
                });
                std::panic::catch_unwind(run).unwrap_or_else(|payload| {
                    let what = payload
                        .downcast_ref::<&str>()
                        .map(|s| (*s).to_owned())
                        .or_else(|| payload.downcast_ref::<String>().cloned())
                        .unwrap_or_default();
                    Outcome::Failed(StageError::new(format!("internal error (a panic): {what}")))
                })
            }
        };
        guard = match state.lock() {
            Ok(g) => g,
            Err(_) => return,
        };
        guard.running -= 1;
        guard.left -= 1;
        guard.outcomes[i] = Some(outcome);
        let mut children: Vec<usize> = plan.graph.neighbors(node).map(NodeIndex::index).collect();
        children.sort_unstable();
        children.dedup();
        for c in children {
            if guard.outcomes[c].is_some() {
                continue;
            }
            guard.waiting_on[c] -= 1;
            if guard.waiting_on[c] == 0 {
                guard.ready.insert(c);
            }
        }
        wake.notify_all();
    }
}

fn run_one(
    plan: &Plan<'_>,
    ws: &Workspace,
    node: NodeIndex,
    inputs: &[(ContentHash, Arc<Vec<u8>>)],
    options: &RunOptions,
    observer: &dyn Observer,
    label: &str,
) -> Outcome {
    let started = Instant::now();
    let n = &plan.graph[node];
    let files = match read_files(plan, node) {
        Ok(f) => f,
        Err(e) => return Outcome::Failed(e),
    };
    let file_hashes: Vec<(String, ContentHash)> = files.iter().map(|f| (f.path.clone(), f.hash)).collect();
    let input_hashes: Vec<ContentHash> = inputs.iter().map(|i| i.0).collect();
    let key = cache_key(plan, node, &input_hashes, &file_hashes);
    match ws.cache.get(&key) {
        Lookup::Hit(entry, blobs) if entry.outputs.len() == n.stage.outputs().len() => {
            let done = Done {
                key,
                hit: true,
                duration: started.elapsed(),
                inputs: input_hashes,
                files: file_hashes,
                outputs: entry.outputs,
                blobs: blobs.into_iter().map(Arc::new).collect(),
            };
            return publish(plan, ws, node, done);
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
    let progress = |f: f64| observer.progress(label, f);
    let ctx = StageContext {
        stage_id: &n.stage_id,
        params: &n.params,
        inputs: inputs.iter().map(|i| i.1.as_slice()).collect(),
        files: &files,
        rng_seed: n.rng_seed,
        progress: &progress,
        cancel: &options.cancel,
    };
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| n.stage.run(&ctx)));
    let blobs = match result {
        Ok(Ok(b)) => b,
        Ok(Err(mut e)) => match e.outputs.take() {
            Some(blobs) if blobs.len() == n.stage.outputs().len() => {
                let done = Done {
                    key,
                    hit: false,
                    duration: started.elapsed(),
                    inputs: input_hashes,
                    files: file_hashes,
                    outputs: output_refs(n.stage.outputs(), &blobs),
                    blobs: blobs.into_iter().map(Arc::new).collect(),
                };
                return match publish(plan, ws, node, done) {
                    Outcome::Done(d) => Outcome::CheckFailed(d, e),
                    other => other,
                };
            }
            _ => return Outcome::Failed(e),
        },
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            return Outcome::Failed(
                StageError::new(format!("internal error in `{}`: {what}", n.stage.kind()))
                    .with_hint("this is a bug in lfd; please report it with the experiment file"),
            );
        }
    };
    // A stage that finished after Ctrl-C is kept: its result is complete and valid.
    if blobs.len() != n.stage.outputs().len() {
        return Outcome::Failed(StageError::new(format!(
            "internal error: `{}` gave {} outputs, declares {}",
            n.stage.kind(),
            blobs.len(),
            n.stage.outputs().len()
        )));
    }
    let outputs = output_refs(n.stage.outputs(), &blobs);
    let duration = started.elapsed();
    let entry = Entry {
        key,
        kind: n.stage.kind().to_owned(),
        stage_id: n.stage_id.clone(),
        outputs,
        duration_ms: duration.as_secs_f64() * 1e3,
        lfd_version: env!("CARGO_PKG_VERSION").to_owned(),
        checksum: ContentHash([0; 32]),
    };
    let refs: Vec<&[u8]> = blobs.iter().map(Vec::as_slice).collect();
    let entry = match ws.cache.put(entry, &refs) {
        Ok(e) => e,
        Err(e) => {
            return Outcome::Failed(StageError::write(
                format!("cannot write the cache in `{}`: {e}", ws.cache.root().display()),
                &e,
            ));
        }
    };
    let done = Done {
        key,
        hit: false,
        duration,
        inputs: input_hashes,
        files: file_hashes,
        outputs: entry.outputs,
        blobs: blobs.into_iter().map(Arc::new).collect(),
    };
    publish(plan, ws, node, done)
}

fn output_refs(ports: &[crate::stage::Port], blobs: &[Vec<u8>]) -> Vec<OutputRef> {
    ports
        .iter()
        .zip(blobs)
        .map(|(p, b)| OutputRef {
            name: p.name.to_owned(),
            ty: p.ty.to_owned(),
            hash: ContentHash::of(b),
            size: b.len() as u64,
        })
        .collect()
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
                let path = base.join(&dir).join(format!("{}.{}", port.name, port.ext));
                if std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file()) {
                    let _ = std::fs::remove_file(&path);
                }
            }
        }
    }
}

/// Copies outputs into the browsable folder (atomically, skipping files that already hold the same bytes).
fn publish(plan: &Plan<'_>, ws: &Workspace, node: NodeIndex, done: Done) -> Outcome {
    let n = &plan.graph[node];
    let base = ws.outputs_dir(&plan.output_name());
    for dir in plan.output_dirs(node) {
        for ((port, blob), out) in n.stage.outputs().iter().zip(&done.blobs).zip(&done.outputs) {
            let path = base.join(&dir).join(format!("{}.{}", port.name, port.ext));
            // Files that already hold these bytes are left alone (compared by size, then by hash in pieces).
            let same = std::fs::symlink_metadata(&path)
                .is_ok_and(|m| m.file_type().is_file() && m.len() == blob.len() as u64)
                && std::fs::File::open(&path).and_then(ContentHash::of_reader).is_ok_and(|h| h == out.hash);
            if same {
                continue;
            }
            if let Err(e) = write_atomic_in(&ws.root, &path, blob) {
                return Outcome::Failed(StageError::write(format!("cannot write `{}`: {e}", path.display()), &e));
            }
        }
    }
    Outcome::Done(done)
}
