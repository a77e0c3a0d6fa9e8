//! The contract between the engine and a stage kind: ports, params checking, and a pure `run`. No algorithm here.

use crate::hash::ContentHash;
use schemars::Schema;
use serde::de::DeserializeOwned;
use std::sync::atomic::{AtomicBool, Ordering};

/// A named, typed input or output of a stage kind. Types are names of artifact types (e.g. `Demos`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Port {
    pub name: &'static str,
    pub ty: &'static str,
    /// File extension of the stored artifact (`json`, `svg`, `png`, `html`).
    pub ext: &'static str,
    pub doc: &'static str,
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
    /// Reading or writing files failed (exit code 3), rather than the stage's computation.
    pub io: bool,
    /// The workspace or the experiment's files are not acceptable (exit code 2): a path leaving the project,
    /// a planted or dangling link.
    pub invalid: bool,
    /// Outputs the stage computed before a check on them failed (a reproduction that misses its target): they are
    /// published and passed downstream, so what can be drawn is drawn, but never cached and the run still fails.
    pub outputs: Option<Vec<Vec<u8>>>,
}

impl StageError {
    pub fn new(message: impl Into<String>) -> Self {
        let message = crate::diag::clip(&message.into(), crate::diag::MAX_MESSAGE_CHARS);
        Self { message, hint: None, io: false, invalid: false, outputs: None }
    }

    /// The stage's outputs are complete but failed a check: keep them for downstream stages and the report.
    #[must_use]
    pub fn with_outputs(mut self, outputs: Vec<Vec<u8>>) -> Self {
        self.outputs = Some(outputs);
        self
    }

    /// A path or link the engine refuses to follow.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self { invalid: true, ..Self::new(message) }
    }

    /// A failed write: a refusal to go through a link is `invalid`, anything else `io`.
    pub fn write(message: impl Into<String>, e: &std::io::Error) -> Self {
        if crate::fsutil::is_refusal(e) { Self::invalid(message) } else { Self::io(message) }
    }

    /// A failure to read or write files.
    pub fn io(message: impl Into<String>) -> Self {
        Self { io: true, ..Self::new(message) }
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

/// Everything a stage run may look at. The engine fills it; the stage never touches the filesystem.
pub struct StageContext<'a> {
    pub stage_id: &'a str,
    /// Checked params, canonical JSON (defaults filled in).
    pub params: &'a serde_json::Value,
    /// Inputs in the order of [`Stage::inputs`].
    pub inputs: Vec<&'a [u8]>,
    /// Files matched by [`Stage::file_patterns`], sorted by path.
    pub files: &'a [FileInput],
    /// Seed of this stage's RNG, mixed from the experiment seed and the stage id.
    pub rng_seed: u64,
    pub progress: &'a (dyn Fn(f64) + Sync),
    pub cancel: &'a AtomicBool,
}

impl StageContext<'_> {
    /// Decodes the checked params into the stage's params type.
    pub fn params<P: DeserializeOwned>(&self) -> Result<P, StageError> {
        serde_json::from_value(self.params.clone())
            .map_err(|e| StageError::new(format!("checked params no longer decode: {e}")))
    }

    /// Decodes input `index` as JSON of type `T`.
    pub fn input<T: DeserializeOwned>(&self, index: usize) -> Result<T, StageError> {
        let bytes = self.inputs.get(index).ok_or_else(|| StageError::new(format!("input {index} is missing")))?;
        serde_json::from_slice(bytes).map_err(|e| StageError::new(format!("input {index} does not decode: {e}")))
    }

    /// Reports progress in [0, 1] for long stages.
    pub fn report_progress(&self, fraction: f64) {
        (self.progress)(fraction.clamp(0.0, 1.0));
    }

    /// True once the user asked to stop (Ctrl-C); long stages should return early.
    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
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
    /// Whether the stage draws random numbers (then its RNG seed enters the cache key).
    fn randomized(&self) -> bool {
        false
    }
    /// JSON Schema of the `params` map.
    fn params_schema(&self) -> Schema;
    /// Checks params (defaults filled in) and returns them in canonical form, or every problem found.
    fn check(&self, params: serde_json::Value) -> Result<serde_json::Value, Vec<ParamError>>;
    /// Globs, relative to the experiment's folder, of files the stage reads (from checked params).
    fn file_patterns(&self, _params: &serde_json::Value) -> Vec<String> {
        Vec::new()
    }
    /// Computes the outputs (bytes, in the order of [`Stage::outputs`]) from the inputs.
    fn run(&self, ctx: &StageContext<'_>) -> Result<Vec<Vec<u8>>, StageError>;
}

/// The set of stage kinds an engine knows, in one list.
pub struct Registry {
    stages: Vec<Box<dyn Stage>>,
    canonical: Vec<(&'static str, Canonicalize)>,
    inline: Vec<&'static str>,
}

/// Puts an artifact of one type into a canonical form for comparison (e.g. mixture components sorted).
pub type Canonicalize = fn(&mut serde_json::Value);

impl Registry {
    pub fn new(stages: Vec<Box<dyn Stage>>) -> Self {
        let mut stages = stages;
        stages.sort_by_key(|s| s.kind());
        Self { stages, canonical: Vec::new(), inline: Vec::new() }
    }

    /// Registers the canonical form of an artifact type, used by `check` and `diff`.
    #[must_use]
    pub fn with_canonical(mut self, ty: &'static str, f: Canonicalize) -> Self {
        self.canonical.push((ty, f));
        self
    }

    /// Artifact types small enough to keep in lock files (metrics).
    #[must_use]
    pub fn with_inline(mut self, ty: &'static str) -> Self {
        self.inline.push(ty);
        self
    }

    pub fn canonicalize(&self, ty: &str, value: &mut serde_json::Value) {
        for (t, f) in &self.canonical {
            if *t == ty {
                f(value);
            }
        }
    }

    pub fn inline_in_lock(&self, ty: &str) -> bool {
        self.inline.contains(&ty)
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
