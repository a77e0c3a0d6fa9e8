//! The contract between the engine and a stage kind: ports, params checking, and a pure `run`. No algorithm here.

use crate::artifact::{Artifact, ArtifactType, Facts, Requirement};
use crate::hash::ContentHash;
use schemars::Schema;
use serde::de::DeserializeOwned;
use std::any::Any;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// A named, typed input or output of a stage kind, built from an [`Artifact`] type: `Port::new::<Demos>("demos", "…")`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Port {
    pub name: &'static str,
    pub ty: ArtifactType,
    pub doc: &'static str,
    /// Facts the wired output must carry (inputs only): checked at load time, with both ends named.
    pub requires: &'static [Requirement],
    /// An input that may be left unwired (the stage does without it; `ctx.input_opt`).
    pub optional: bool,
}

impl Port {
    pub const fn new<T: Artifact>(name: &'static str, doc: &'static str) -> Self {
        Self { name, ty: ArtifactType::of::<T>(), doc, requires: &[], optional: false }
    }

    /// This input may be left unwired.
    #[must_use]
    pub const fn optional(mut self) -> Self {
        self.optional = true;
        self
    }

    /// This input needs the wired output to carry these facts.
    #[must_use]
    pub const fn requiring(mut self, requires: &'static [Requirement]) -> Self {
        self.requires = requires;
        self
    }

    /// The published file name (`model.json`).
    pub fn file_name(&self) -> String {
        format!("{}.{}", self.name, self.ty.ext)
    }
}

/// A stage's params after [`Stage::check`]: the canonical JSON (hashed into the cache key, written in lock files)
/// and the checked, typed value the run receives, so params are decoded and validated once.
#[derive(Clone)]
pub struct Checked {
    pub json: serde_json::Value,
    typed: Arc<dyn Any + Send + Sync>,
}

impl Checked {
    pub fn new<P: Any + Send + Sync>(json: serde_json::Value, typed: P) -> Self {
        Self { json, typed: Arc::new(typed) }
    }

    /// The typed params, if they are of type `P`.
    pub fn get<P: Any>(&self) -> Option<&P> {
        self.typed.downcast_ref::<P>()
    }
}

impl std::fmt::Debug for Checked {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Checked({})", self.json)
    }
}

/// How `lfd check` verifies a stage: recompute it, or trust a verified cache entry whose key follows from the
/// lock file's fields (for expensive stages; recomputed anyway when no such entry exists).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CheckPolicy {
    #[default]
    Recompute,
    Trust,
}

impl CheckPolicy {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Recompute => "recompute",
            Self::Trust => "trust",
        }
    }
}

/// A problem with one param value, at a path inside the stage's `params` map.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParamError {
    /// Keys (and list indices) from the `params` map down to the offending value; empty for the map itself.
    pub path: Vec<String>,
    pub message: String,
    pub hint: Option<String>,
    /// The problem is the key itself (an unknown name), not its value.
    pub on_key: bool,
}

impl ParamError {
    pub fn new(path: &[&str], message: impl Into<String>) -> Self {
        Self {
            path: path.iter().map(|s| (*s).to_owned()).collect(),
            message: message.into(),
            hint: None,
            on_key: false,
        }
    }

    #[must_use]
    pub fn with_hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(hint.into());
        self
    }
}

/// Why a stage's run failed. The message names the file and line where it applies.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct StageError {
    pub message: String,
    pub hint: Option<String>,
    pub kind: ErrorKind,
    /// The stage wrote all its outputs before a check on them failed (a reproduction that misses its target): they
    /// are published and passed downstream, so what can be drawn is drawn, but never cached and the run still fails.
    pub outputs_kept: bool,
}

/// What kind of failure a [`StageError`] is; it decides the exit code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ErrorKind {
    /// The computation failed (exit code 1).
    Compute,
    /// Reading or writing files failed (exit code 3).
    Io,
    /// The workspace or the experiment's files are not acceptable (exit code 2): a path leaving the project,
    /// a planted or dangling link, a pattern no file matches, a demo, log, model or robot file that does not read
    /// (a bad header, a value that is not a number, a NaN), params that contradict the inputs (a joint the robot
    /// lacks). The user fixes a file; a computation that fails on acceptable inputs is `Compute`.
    Invalid,
    /// The stage stopped because the user asked it to (Ctrl-C, exit code 130).
    Cancelled,
}

impl StageError {
    pub fn is_io(&self) -> bool {
        self.kind == ErrorKind::Io
    }
    pub fn is_invalid(&self) -> bool {
        self.kind == ErrorKind::Invalid
    }
    pub fn is_cancelled(&self) -> bool {
        self.kind == ErrorKind::Cancelled
    }
}

impl StageError {
    pub fn new(message: impl Into<String>) -> Self {
        let message = crate::diag::clip(&message.into(), crate::diag::MAX_MESSAGE_CHARS);
        Self { message, hint: None, kind: ErrorKind::Compute, outputs_kept: false }
    }

    /// The stage's outputs are written and complete but failed a check: keep them for downstream stages and the
    /// report.
    #[must_use]
    pub fn with_outputs(mut self) -> Self {
        self.outputs_kept = true;
        self
    }

    /// The stage stopped early because the run was cancelled.
    pub fn cancelled() -> Self {
        Self { kind: ErrorKind::Cancelled, ..Self::new("cancelled") }
    }

    /// An input the user must fix (exit code 2): a path or link the engine refuses to follow, a file that does not
    /// read, a name the inputs lack ([`ErrorKind::Invalid`]).
    pub fn invalid(message: impl Into<String>) -> Self {
        Self { kind: ErrorKind::Invalid, ..Self::new(message) }
    }

    /// A failed write: a refusal to go through a link is `invalid`, anything else `io`.
    pub fn write(message: impl Into<String>, e: &std::io::Error) -> Self {
        if crate::fsutil::is_refusal(e) { Self::invalid(message) } else { Self::io(message) }
    }

    /// A failure to read or write files.
    pub fn io(message: impl Into<String>) -> Self {
        Self { kind: ErrorKind::Io, ..Self::new(message) }
    }

    #[must_use]
    pub fn with_hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(crate::diag::clip(&hint.into(), crate::diag::MAX_MESSAGE_CHARS));
        self
    }
}

/// A file a stage asked for (by a glob in its params). The engine found it, checked where it leads and hashed it
/// (streaming); the stage reads it through [`FileInput::open`] in pieces, so a file larger than memory never has
/// to be held whole. A reader that reaches the end checks that the bytes still hash as they did for the cache key.
#[derive(Clone, Debug)]
pub struct FileInput {
    /// Path as written relative to the experiment's folder, with `/` separators.
    pub path: String,
    /// Content hash, part of the stage's cache key.
    pub hash: ContentHash,
    source: Source,
}

#[derive(Clone, Debug)]
enum Source {
    /// A file on disk (resolved path), read when the stage asks.
    Disk(std::path::PathBuf),
    /// Bytes in memory (tests, and callers without a filesystem).
    Memory(std::sync::Arc<[u8]>),
}

impl FileInput {
    /// A file held in memory.
    pub fn from_bytes(path: impl Into<String>, bytes: impl Into<Vec<u8>>) -> Self {
        let bytes: Vec<u8> = bytes.into();
        Self { path: path.into(), hash: ContentHash::of(&bytes), source: Source::Memory(bytes.into()) }
    }

    /// A file on disk whose bytes hashed to `hash` (the engine's constructor).
    pub fn on_disk(path: impl Into<String>, real: std::path::PathBuf, hash: ContentHash) -> Self {
        Self { path: path.into(), hash, source: Source::Disk(real) }
    }

    /// A reader over the file's bytes. Reading to the end fails if the bytes no longer hash to [`Self::hash`]
    /// (the file changed after the engine hashed it).
    pub fn open(&self) -> Result<Box<dyn std::io::Read + '_>, StageError> {
        match &self.source {
            Source::Memory(b) => Ok(Box::new(&b[..])),
            Source::Disk(real) => {
                let f = std::fs::File::open(real)
                    .map_err(|e| StageError::io(format!("cannot read `{}`: {e}", self.path)))?;
                Ok(Box::new(Verified {
                    inner: std::io::BufReader::with_capacity(1 << 16, f),
                    hasher: blake3::Hasher::new(),
                    want: self.hash,
                    path: &self.path,
                }))
            }
        }
    }

    /// The whole file in memory (for small files such as a model).
    pub fn read_all(&self) -> Result<Vec<u8>, StageError> {
        let mut out = Vec::new();
        std::io::Read::read_to_end(&mut self.open()?, &mut out)
            .map_err(|e| StageError::io(format!("cannot read `{}`: {e}", self.path)))?;
        Ok(out)
    }
}

/// A reader that hashes what passes through and fails at the end if the hash is not the expected one.
struct Verified<'a, R> {
    inner: R,
    hasher: blake3::Hasher,
    want: ContentHash,
    path: &'a str,
}

impl<R: std::io::Read> std::io::Read for Verified<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n == 0 && buf.is_empty() {
            return Ok(0);
        }
        if n == 0 {
            if ContentHash(*self.hasher.finalize().as_bytes()) != self.want {
                return Err(std::io::Error::other(format!(
                    "`{}` changed while lfd was reading it; run again",
                    self.path
                )));
            }
            return Ok(0);
        }
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
}

/// Where stage outputs are stored and inputs read back: the engine hashes the bytes while they are written (to the
/// cache's blob store, or to memory in tests) and keeps only the hash.
pub trait BlobStore: Sync {
    /// Runs `write` against a fresh blob and stores it under its hash.
    fn write(&self, write: &mut dyn FnMut(&mut dyn std::io::Write) -> Result<(), String>) -> Result<Blob, String>;
    /// The bytes of a stored blob, verified against its hash.
    fn read(&self, hash: &ContentHash) -> Result<Vec<u8>, String>;
}

/// A stored blob: its hash and size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blob {
    pub hash: ContentHash,
    pub size: u64,
}

/// A keyed store of verified bytes that outlives one run: memo entries (shared by every instance of a stage
/// kind and version) and an instance's checkpoint. The engine owns the bytes and checks them on the way back;
/// it knows nothing of what they mean.
pub trait Store: Sync {
    fn get(&self, key: &ContentHash) -> Option<Vec<u8>>;
    fn put(&self, key: &ContentHash, bytes: &[u8]) -> Result<(), String>;
    fn remove(&self, key: &ContentHash);
}

/// Receives what a running stage says: progress with a message, and warnings.
pub trait Reporter: Sync {
    fn progress(&self, fraction: f64, message: &str);
    fn warn(&self, message: &str);
}

/// Everything a stage run may look at, and where it writes. The engine fills it; the stage never touches the
/// filesystem, and draws randomness, threads, memo entries and checkpoints only through it.
pub struct StageContext<'a> {
    pub stage_id: &'a str,
    kind: &'static str,
    version: u32,
    params: &'a Checked,
    input_ports: &'static [Port],
    inputs: Vec<Option<Input>>,
    output_ports: &'static [Port],
    /// Files matched by [`Stage::file_patterns`], sorted by path.
    pub files: &'a [FileInput],
    /// The stage's base seed; `None` for a stage that does not declare randomness.
    seed: Option<u64>,
    /// The instance's cache key, naming its checkpoint.
    key: ContentHash,
    reporter: &'a dyn Reporter,
    cancel: &'a AtomicBool,
    sink: &'a dyn BlobStore,
    store: Option<&'a dyn Store>,
    workdir: &'a std::path::Path,
    allow_commands: bool,
    farm: Option<&'a dyn Farm>,
    produced: Mutex<Vec<Option<Blob>>>,
    warnings: Mutex<Vec<String>>,
}

/// An input as the engine hands it over: a stored blob, read when the stage asks for it.
#[derive(Clone, Copy, Debug)]
pub struct Input {
    pub blob: Blob,
}

/// What the engine passes to [`StageContext::new`].
pub struct ContextParts<'a> {
    pub stage_id: &'a str,
    pub stage: &'a dyn Stage,
    pub params: &'a Checked,
    /// Per input port; `None` for an optional input left unwired.
    pub inputs: Vec<Option<Input>>,
    pub files: &'a [FileInput],
    pub seed: Option<u64>,
    pub key: ContentHash,
    pub reporter: &'a dyn Reporter,
    pub cancel: &'a AtomicBool,
    pub sink: &'a dyn BlobStore,
    pub store: Option<&'a dyn Store>,
    /// The experiment's folder: where an external program the stage runs starts.
    pub workdir: &'a std::path::Path,
    /// Whether the run allows stages to start external programs (`--allow-commands`).
    pub allow_commands: bool,
    /// Where [`StageContext::farm_out`] sends work: a cluster's job array; `None` runs everything here.
    pub farm: Option<&'a dyn Farm>,
}

/// Runs requests of one stage instance elsewhere (a Slurm job array), each by [`Stage::serve`] in another lfd
/// process that rebuilds the same instance. What a request computes comes back through the shared store (memo
/// entries), never as a return value, so the stage reads it exactly as it would read its own.
pub trait Farm: Sync {
    /// Serves every request, one job each; returns when all have ended, with why each request failed (`None`
    /// for one that succeeded). A request that failed is not an error here: the stage computes it itself.
    fn run(&self, requests: &[Vec<u8>]) -> Result<Vec<Option<String>>, StageError>;
}

/// What one instance asks of a cluster: cores, memory and wall time. Chosen by the stage kind from its params
/// ([`Stage::resources`]) and overridable per stage in the experiment (`resources:`). Never part of a cache key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Resources {
    pub cores: u32,
    pub memory_mb: u64,
    pub time_minutes: u64,
}

impl Default for Resources {
    fn default() -> Self {
        Self { cores: 1, memory_mb: 1024, time_minutes: 30 }
    }
}

impl<'a> StageContext<'a> {
    pub fn new(p: ContextParts<'a>) -> Self {
        let outputs = p.stage.outputs();
        Self {
            stage_id: p.stage_id,
            kind: p.stage.kind(),
            version: p.stage.version(),
            params: p.params,
            input_ports: p.stage.inputs(),
            inputs: p.inputs,
            output_ports: outputs,
            files: p.files,
            seed: p.seed,
            key: p.key,
            reporter: p.reporter,
            cancel: p.cancel,
            sink: p.sink,
            store: p.store,
            workdir: p.workdir,
            allow_commands: p.allow_commands,
            farm: p.farm,
            produced: Mutex::new(vec![None; outputs.len()]),
            warnings: Mutex::new(Vec::new()),
        }
    }

    /// The checked params, as [`Stage::check`] produced them.
    pub fn params<P: Any>(&self) -> Result<&P, StageError> {
        self.params
            .get::<P>()
            .ok_or_else(|| StageError::new(format!("internal error: `{}` received params of another type", self.kind)))
    }

    fn input_port(&self, name: &str) -> Result<(usize, &Port), StageError> {
        self.input_ports
            .iter()
            .enumerate()
            .find(|(_, p)| p.name == name)
            .ok_or_else(|| StageError::new(format!("internal error: `{}` has no input `{name}`", self.kind)))
    }

    /// Reads and decodes input `name`. The type must be the port's.
    pub fn input<T: Artifact>(&self, name: &str) -> Result<T, StageError> {
        let (i, port) = self.input_port(name)?;
        if port.ty.name != T::TYPE {
            return Err(StageError::new(format!(
                "internal error: `{}` reads input `{name}` as {}, the port is {}",
                self.kind,
                T::TYPE,
                port.ty.name
            )));
        }
        let bytes = self.input_bytes_at(i)?;
        T::decode(&bytes).map_err(|e| StageError::new(format!("input `{name}` ({}) does not decode: {e}", T::TYPE)))
    }

    /// Reads an optional input: `None` when it is not wired.
    pub fn input_opt<T: Artifact>(&self, name: &str) -> Result<Option<T>, StageError> {
        let (i, _) = self.input_port(name)?;
        if self.inputs.get(i).is_some_and(Option::is_none) {
            return Ok(None);
        }
        self.input(name).map(Some)
    }

    /// The stored bytes of input `name`, read now (inputs are loaded only when asked for).
    pub fn input_bytes(&self, name: &str) -> Result<Vec<u8>, StageError> {
        let (i, _) = self.input_port(name)?;
        self.input_bytes_at(i)
    }

    fn input_bytes_at(&self, i: usize) -> Result<Vec<u8>, StageError> {
        let input = self
            .inputs
            .get(i)
            .copied()
            .flatten()
            .ok_or_else(|| StageError::new(format!("internal error: input {i} of `{}` is not wired", self.kind)))?;
        self.sink.read(&input.blob.hash).map_err(StageError::io)
    }

    /// Encodes `value` as output `name` and stores it, hashing as it is written. Every declared output is
    /// written exactly once.
    pub fn output<T: Artifact>(&self, name: &str, value: &T) -> Result<(), StageError> {
        let Some((i, port)) = self.output_ports.iter().enumerate().find(|(_, p)| p.name == name) else {
            return Err(StageError::new(format!("internal error: `{}` has no output `{name}`", self.kind)));
        };
        if port.ty.name != T::TYPE {
            return Err(StageError::new(format!(
                "internal error: `{}` writes output `{name}` as {}, the port is {}",
                self.kind,
                T::TYPE,
                port.ty.name
            )));
        }
        let blob = self
            .sink
            .write(&mut |w| value.encode(w))
            .map_err(|e| StageError::io(format!("cannot store output `{name}`: {e}")))?;
        let mut produced = self.produced.lock().map_err(|_| StageError::new("internal error: poisoned outputs"))?;
        if produced[i].replace(blob).is_some() {
            return Err(StageError::new(format!("internal error: `{}` wrote output `{name}` twice", self.kind)));
        }
        Ok(())
    }

    /// The outputs written so far, by port index.
    pub fn produced(&self) -> Vec<Option<Blob>> {
        self.produced.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }

    /// The stage's main random stream (Xoshiro256++ seeded from the stage seed). Only for stages that declare
    /// randomness ([`Stage::randomized`]), whose seed is then part of the cache key.
    pub fn rng(&self) -> Result<rand_xoshiro::Xoshiro256PlusPlus, StageError> {
        use rand_xoshiro::rand_core::SeedableRng;
        Ok(rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(self.seed()?))
    }

    /// An independent random stream for one purpose (`"frame 2/held-out 0"`): seeded from the stage seed and
    /// the label, so distinct labels never share a stream.
    pub fn rng_for(&self, label: &str) -> Result<rand_xoshiro::Xoshiro256PlusPlus, StageError> {
        use rand_xoshiro::rand_core::SeedableRng;
        Ok(rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(self.seed_for(label)?))
    }

    /// The stage seed itself, for algorithms that take a seed.
    pub fn seed(&self) -> Result<u64, StageError> {
        self.seed.ok_or_else(|| {
            StageError::new(format!(
                "internal error: `{}` draws random numbers but does not declare itself randomized",
                self.kind
            ))
        })
    }

    /// The seed of the stream labelled `label` (see [`Self::rng_for`]).
    pub fn seed_for(&self, label: &str) -> Result<u64, StageError> {
        Ok(crate::plan::derive_seed(b"lfd-rng-label-v1\0", self.seed()?, label))
    }

    /// Reports progress in [0, 1] with a short message (`restart 2 of 5`).
    pub fn progress(&self, fraction: f64, message: &str) {
        self.reporter.progress(fraction.clamp(0.0, 1.0), message);
    }

    /// A warning for the user: shown while running, kept in the run record and the report.
    pub fn warn(&self, message: impl Into<String>) {
        let message = crate::diag::clip(&message.into(), crate::diag::MAX_MESSAGE_CHARS);
        self.reporter.warn(&message);
        if let Ok(mut w) = self.warnings.lock() {
            w.push(message);
        }
    }

    /// Warnings given so far.
    pub fn warnings(&self) -> Vec<String> {
        self.warnings.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }

    /// True once the user asked to stop (Ctrl-C).
    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// `Err(cancelled)` once the user asked to stop: call it in every long loop (`ctx.check_cancel()?`).
    pub fn check_cancel(&self) -> Result<(), StageError> {
        if self.cancelled() { Err(StageError::cancelled()) } else { Ok(()) }
    }

    /// Threads this stage may use: the engine's pool (`-j`), shared with the stages running beside it.
    pub fn threads(&self) -> usize {
        rayon::current_num_threads()
    }

    /// Maps `f` over `items` on the engine's pool, results in item order. The pool has `-j` threads in all, so a
    /// stage that maps in parallel never oversubscribes the machine, and the result does not depend on how many
    /// threads ran it (as long as `f` is a pure function of its item).
    pub fn par_map<T: Sync, R: Send>(&self, items: &[T], f: impl Fn(&T) -> R + Sync + Send) -> Vec<R> {
        use rayon::prelude::*;
        items.par_iter().map(f).collect()
    }

    /// Rounds of parallel work in which each round's items come from the last round's answers, on this stage's
    /// threads, with a thread that runs out of items lent to a guess at the next round's ([`crate::rounds`]): `next`
    /// gets each round's items and answers in order and gives the next round (and what a guess needs to know of it),
    /// or `None` to stop. The answers are those of running the rounds one after another whatever the threads, the
    /// timing and the guesses, as long as an answer is a function of its item's key. Returns early, with some
    /// rounds not run, when the run is cancelled.
    pub fn rounds<R: crate::rounds::Rounds, E: Send>(
        &self,
        work: &R,
        first: (Vec<R::Item>, R::Guesser),
        next: impl FnMut(Vec<R::Item>, Vec<R::Answer>) -> Result<Option<(Vec<R::Item>, R::Guesser)>, E> + Send,
    ) -> Result<(), E> {
        crate::rounds::run(self.threads(), work, first, next, &|| self.cancelled())
    }

    /// Whether [`Self::farm_out`] sends work to a cluster in this run (`lfd run --executor slurm`).
    pub fn farmed(&self) -> bool {
        self.farm.is_some()
    }

    /// Sends `requests` to the cluster, each served by [`Stage::serve`] of this instance in its own job, and
    /// waits for them; without a cluster it does nothing. The stage then reads what they stored (memo entries).
    /// Returns why each request failed (`None` for one that was served, and for every one without a cluster).
    pub fn farm_out(&self, requests: &[Vec<u8>]) -> Result<Vec<Option<String>>, StageError> {
        match self.farm {
            Some(f) if !requests.is_empty() => f.run(requests),
            _ => Ok(vec![None; requests.len()]),
        }
    }

    fn memo_key(&self, key: &[u8]) -> ContentHash {
        let mut h = blake3::Hasher::new();
        h.update(b"lfd-memo-v1\0");
        h.update(self.kind.as_bytes());
        h.update(&self.version.to_le_bytes());
        h.update(key);
        ContentHash(*h.finalize().as_bytes())
    }

    /// A value computed once per stage kind, version and `key` (the full description of the computation), kept
    /// across runs: `compute` runs on a miss and its bytes are stored. Without a store, `compute` always runs.
    pub fn memo(
        &self,
        key: &[u8],
        compute: impl FnOnce() -> Result<Vec<u8>, StageError>,
    ) -> Result<Vec<u8>, StageError> {
        let k = self.memo_key(key);
        if let Some(bytes) = self.store.and_then(|s| s.get(&k)) {
            return Ok(bytes);
        }
        let bytes = compute()?;
        if let Some(s) = self.store {
            s.put(&k, &bytes).map_err(|e| StageError::io(format!("cannot store a memo entry: {e}")))?;
        }
        Ok(bytes)
    }

    /// A memo entry stored by [`Self::memo_put`] (in this or an earlier run), verified; `None` without one.
    pub fn memo_get(&self, key: &[u8]) -> Option<Vec<u8>> {
        self.store.and_then(|s| s.get(&self.memo_key(key)))
    }

    /// Stores a memo entry under `key` (the full description of what was computed), for [`Self::memo_get`].
    pub fn memo_put(&self, key: &[u8], bytes: &[u8]) -> Result<(), StageError> {
        match self.store {
            Some(s) => {
                s.put(&self.memo_key(key), bytes).map_err(|e| StageError::io(format!("cannot store a memo entry: {e}")))
            }
            None => Ok(()),
        }
    }

    /// The folder an external program started by this stage runs in: the experiment's own.
    pub fn workdir(&self) -> &std::path::Path {
        // An experiment named without a folder (`lfd run exp.yaml`) lives in the current one.
        if self.workdir.as_os_str().is_empty() { std::path::Path::new(".") } else { self.workdir }
    }

    /// Whether this run lets stages start external programs (the user passed `--allow-commands`): an experiment
    /// from someone else's branch runs nothing but lfd unless the user says so.
    pub fn commands_allowed(&self) -> bool {
        self.allow_commands
    }

    fn checkpoint_key(&self) -> ContentHash {
        let mut h = blake3::Hasher::new();
        h.update(b"lfd-checkpoint-v1\0");
        h.update(&self.key.0);
        ContentHash(*h.finalize().as_bytes())
    }

    /// The checkpoint this instance (same cache key) saved in an earlier, interrupted run, verified.
    pub fn checkpoint(&self) -> Option<Vec<u8>> {
        self.store.and_then(|s| s.get(&self.checkpoint_key()))
    }

    /// Saves a checkpoint atomically (a kill leaves the previous one or this one). The engine removes it when
    /// the stage finishes.
    pub fn save_checkpoint(&self, bytes: &[u8]) -> Result<(), StageError> {
        match self.store {
            Some(s) => s
                .put(&self.checkpoint_key(), bytes)
                .map_err(|e| StageError::io(format!("cannot save a checkpoint: {e}"))),
            None => Ok(()),
        }
    }

    /// Removes the checkpoint (the engine calls it once the outputs are stored).
    pub fn clear_checkpoint(&self) {
        if let Some(s) = self.store {
            s.remove(&self.checkpoint_key());
        }
    }
}

/// A stage kind. Implementations live in the `stages` crate; the engine only calls this trait.
pub trait Stage: Send + Sync {
    /// The `kind:` name in experiment YAML.
    fn kind(&self) -> &'static str;
    /// Bumped when the implementation changes its outputs; part of the cache key.
    fn version(&self) -> u32;
    /// One line for `--help` and the schema.
    fn summary(&self) -> &'static str;
    fn inputs(&self) -> &'static [Port];
    fn outputs(&self) -> &'static [Port];
    /// Whether the stage draws random numbers with these params (then its seed enters the cache key).
    fn randomized(&self, _params: &Checked) -> bool {
        false
    }
    /// How `lfd check` verifies this stage unless the experiment says otherwise.
    fn check_policy(&self) -> CheckPolicy {
        CheckPolicy::Recompute
    }
    /// JSON Schema of the `params` map.
    fn params_schema(&self) -> Schema;
    /// Checks params (defaults filled in): the canonical form and the typed value, or every problem found.
    fn check(&self, params: serde_json::Value) -> Result<Checked, Vec<ParamError>>;
    /// Globs, relative to the experiment's folder, of files the stage reads (from checked params); a glob that
    /// starts with `!` excludes files the others match.
    fn file_patterns(&self, _params: &Checked) -> Vec<String> {
        Vec::new()
    }
    /// What is known of each output at load time, from the params and what is known of the inputs.
    fn output_facts(&self, _params: &Checked, _inputs: &[&Facts]) -> Vec<Facts> {
        vec![Facts::new(); self.outputs().len()]
    }
    /// Load-time checks of params against what is known of the inputs (an object that no frame has).
    fn check_inputs(&self, _params: &Checked, _inputs: &[&Facts]) -> Vec<ParamError> {
        Vec::new()
    }
    /// Computes the outputs from the inputs, writing each with [`StageContext::output`].
    fn run(&self, ctx: &StageContext<'_>) -> Result<(), StageError>;
    /// What one instance asks of a cluster (`--executor slurm`), from its params.
    fn resources(&self, _params: &Checked) -> Resources {
        Resources::default()
    }
    /// Whether the instance sends its expensive parts to the cluster itself ([`StageContext::farm_out`]) rather
    /// than running as one job: then the driver runs it and the cluster runs its requests.
    fn farms(&self, _params: &Checked) -> bool {
        false
    }
    /// Serves one request of [`StageContext::farm_out`] in a cluster job: the context is the instance's own
    /// (same params, inputs and files); what it computes goes to the memo store.
    fn serve(&self, _ctx: &StageContext<'_>, _request: &[u8]) -> Result<(), StageError> {
        Err(StageError::new(format!("internal error: `{}` serves no requests", self.kind())))
    }
}

/// The set of stage kinds an engine knows, in one list.
pub struct Registry {
    stages: Vec<Box<dyn Stage>>,
}

impl Registry {
    pub fn new(stages: Vec<Box<dyn Stage>>) -> Self {
        let mut stages = stages;
        stages.sort_by_key(|s| s.kind());
        Self { stages }
    }

    /// The artifact type of that name, as some port declares it.
    pub fn artifact(&self, ty: &str) -> Option<ArtifactType> {
        self.stages.iter().flat_map(|s| s.inputs().iter().chain(s.outputs())).find(|p| p.ty.name == ty).map(|p| p.ty)
    }

    /// Puts a JSON view of an artifact of type `ty` into canonical order for comparison.
    pub fn canonicalize(&self, ty: &str, value: &mut serde_json::Value) {
        if let Some(a) = self.artifact(ty) {
            a.canonicalize(value);
        }
    }

    /// Artifacts small enough to keep in lock files (metrics).
    pub fn inline_in_lock(&self, ty: &str) -> bool {
        self.artifact(ty).is_some_and(|a| a.role == crate::artifact::Role::Metrics)
    }

    pub fn get(&self, kind: &str) -> Option<&dyn Stage> {
        self.stages.iter().find(|s| s.kind() == kind).map(AsRef::as_ref)
    }

    pub fn kinds(&self) -> impl Iterator<Item = &str> {
        self.stages.iter().map(|s| s.kind())
    }

    pub fn iter(&self) -> impl Iterator<Item = &dyn Stage> {
        self.stages.iter().map(AsRef::as_ref)
    }

    /// Problems with the set of kinds: duplicate kinds or port names, an input type nothing produces, one type
    /// name with two extensions or codecs. Empty for a sound registry (tested).
    pub fn self_test(&self) -> Vec<String> {
        let mut problems = Vec::new();
        let mut kinds: Vec<&str> = self.kinds().collect();
        kinds.dedup();
        if kinds.len() != self.stages.len() {
            problems.push("two stage kinds share a name".to_owned());
        }
        let mut types: Vec<ArtifactType> = Vec::new();
        for s in &self.stages {
            for ports in [s.inputs(), s.outputs()] {
                let mut names: Vec<&str> = ports.iter().map(|p| p.name).collect();
                names.sort_unstable();
                names.dedup();
                if names.len() != ports.len() {
                    problems.push(format!("`{}` has two ports of one name", s.kind()));
                }
            }
            for p in s.inputs().iter().chain(s.outputs()) {
                match types.iter().find(|t| t.name == p.ty.name) {
                    Some(t) if t.ext != p.ty.ext || t.codec != p.ty.codec || t.role != p.ty.role => problems
                        .push(format!("type {} is declared twice with different extensions, codecs or roles", t.name)),
                    Some(_) => {}
                    None => types.push(p.ty),
                }
            }
            for p in s.inputs() {
                if !self.stages.iter().any(|o| o.outputs().iter().any(|q| q.ty == p.ty)) {
                    problems.push(format!(
                        "input `{}` of `{}` is a {} that no stage produces",
                        p.name,
                        s.kind(),
                        p.ty.name
                    ));
                }
            }
        }
        problems
    }
}

/// Decodes a params map into `P`, reporting every unknown key (with the nearest known one) before type errors.
/// Known keys are read from `P`'s JSON Schema, so the list cannot drift from the type.
pub fn decode_params<P: DeserializeOwned + schemars::JsonSchema>(
    value: serde_json::Value,
) -> Result<P, Vec<ParamError>> {
    let value = if value.is_null() { serde_json::Value::Object(serde_json::Map::new()) } else { value };
    let schema = schemars::schema_for!(P);
    let known: Vec<String> =
        schema.get("properties").and_then(|p| p.as_object()).map(|p| p.keys().cloned().collect()).unwrap_or_default();
    let Some(map) = value.as_object() else {
        return Err(vec![ParamError::new(&[], "`params` must be a map of names to values")]);
    };
    let unknown: Vec<ParamError> = map
        .keys()
        .filter(|k| !known.contains(k))
        .map(|k| {
            let err = ParamError { on_key: true, ..ParamError::new(&[k.as_str()], format!("unknown param `{k}`")) };
            match crate::diag::nearest(k, known.iter().map(String::as_str)) {
                Some(near) => err.with_hint(format!("did you mean `{near}`?")),
                None => err.with_hint(format!("known params: {}", known.join(", "))),
            }
        })
        .collect();
    if !unknown.is_empty() {
        return Err(unknown);
    }
    serde_path_to_error::deserialize::<_, P>(value).map_err(|e| {
        let path: Vec<String> = e
            .path()
            .iter()
            .filter_map(|seg| match seg {
                serde_path_to_error::Segment::Map { key } => Some(key.clone()),
                serde_path_to_error::Segment::Seq { index } => Some(index.to_string()),
                _ => None,
            })
            .collect();
        let inner = e.into_inner().to_string();
        let message = match path.last() {
            Some(last) => format!("param `{}`: {}", path.join("."), humanize(&inner, last)),
            None => humanize(&inner, ""),
        };
        vec![ParamError { path, message, hint: None, on_key: false }]
    })
}

/// Rewords serde's messages a little for people writing YAML.
fn humanize(message: &str, _field: &str) -> String {
    let message = message.split(" at line ").next().unwrap_or(message);
    if let Some(rest) = message.strip_prefix("missing field ") {
        return format!("missing param {rest}");
    }
    let mut message = message.to_owned();
    for (rust, person) in [
        ("expected usize", "expected a non-negative integer"),
        ("expected u64", "expected a non-negative integer"),
        ("expected u32", "expected a non-negative integer"),
        ("expected i64", "expected an integer"),
        ("expected f64", "expected a number"),
    ] {
        message = message.replace(rust, person);
    }
    message
}

/// Serializes a checked params struct into canonical JSON.
pub fn canonical<P: serde::Serialize>(params: &P) -> Result<serde_json::Value, Vec<ParamError>> {
    serde_json::to_value(params).map_err(|e| vec![ParamError::new(&[], format!("params do not serialize: {e}"))])
}
