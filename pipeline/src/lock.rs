//! Lock files (`<experiment>.lock` beside the experiment): per stage instance its cache key, params, file and input
//! hashes, and output hashes (plus values of small or tolerance-compared outputs). Comparison of two snapshots.

use crate::cache::Cache;
use crate::compare::{Difference, compare, tolerance_for};
use crate::diag::{Diagnostics, Sources};
use crate::exec::{Outcome, Report};
use crate::hash::ContentHash;
use crate::plan::Plan;
use crate::record::RunRecord;
use crate::spec::ToleranceSpec;
use crate::stage::Registry;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format version written in every lock file.
pub const LOCK_VERSION: u32 = 1;

/// A pinned result of an experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lock {
    /// Format version (1).
    pub lfd_lock: u32,
    pub experiment: String,
    pub seed: u64,
    /// Stage instances by label (`gmm`, or `gmm [gmm.components=2]` in a sweep), sorted.
    pub stages: BTreeMap<String, LockStage>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockStage {
    pub kind: String,
    pub version: u32,
    pub key: ContentHash,
    pub params: serde_json::Value,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub files: BTreeMap<String, ContentHash>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub inputs: BTreeMap<String, ContentHash>,
    pub outputs: BTreeMap<String, LockOutput>,
    /// The experiment seed of this instance where a `seed` override or matrix value changed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockOutput {
    #[serde(rename = "type")]
    pub ty: String,
    pub hash: ContentHash,
    /// The artifact itself, for metrics and for outputs compared with a tolerance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<serde_json::Value>,
}

/// The lock file of an experiment file: same folder, extension `.lock`.
pub fn lock_path(experiment: &Path) -> PathBuf {
    experiment.with_extension("lock")
}

/// Builds the lock of a successful run.
pub fn from_report(plan: &Plan<'_>, report: &Report, cache: &Cache) -> Lock {
    let mut stages = BTreeMap::new();
    for node in plan.order() {
        let n = &plan.graph[node];
        let Outcome::Done(d) = &report.outcomes[node.index()] else { continue };
        let mut outputs = BTreeMap::new();
        for (port, out) in n.stage.outputs().iter().zip(&d.outputs) {
            let keep = port.ty.role == crate::artifact::Role::Metrics
                || tolerance_for(&plan.tolerances, &n.stage_id, port.name).is_some();
            let value = if keep {
                cache.object(&out.hash).ok().flatten().and_then(|b| port.ty.raw_view(&b)).and_then(Result::ok)
            } else {
                None
            };
            outputs.insert(port.name.to_owned(), LockOutput { ty: port.ty.name.to_owned(), hash: out.hash, value });
        }
        // An optional input left unwired is not recorded (its key material is `ContentHash::ABSENT`).
        let inputs = n
            .stage
            .inputs()
            .iter()
            .zip(&d.inputs)
            .filter(|(_, h)| **h != ContentHash::ABSENT)
            .map(|(p, h)| (p.name.to_owned(), *h))
            .collect();
        stages.insert(
            plan.label(node),
            LockStage {
                kind: n.stage.kind().to_owned(),
                version: n.stage.version(),
                key: d.key,
                params: n.params.json.clone(),
                files: d.files.iter().cloned().collect(),
                inputs,
                outputs,
                seed: (n.seed != plan.seed).then_some(n.seed),
            },
        );
    }
    Lock { lfd_lock: LOCK_VERSION, experiment: plan.name.clone(), seed: plan.seed, stages }
}

/// A run record as a lock (values of inline types read from the cache), so runs and locks compare alike.
pub fn from_record(rec: &RunRecord, cache: &Cache, registry: &Registry) -> Lock {
    let mut stages = BTreeMap::new();
    for s in &rec.stages {
        let Some(key) = s.key else { continue };
        let label = s.label();
        let outputs = s
            .outputs
            .iter()
            .map(|o| {
                let value = if registry.inline_in_lock(&o.ty) {
                    cache.object(&o.hash).ok().flatten().and_then(|b| view_raw(registry, &o.ty, &b))
                } else {
                    None
                };
                (o.name.clone(), LockOutput { ty: o.ty.clone(), hash: o.hash, value })
            })
            .collect();
        stages.insert(
            label,
            LockStage {
                kind: s.kind.clone(),
                version: s.version,
                key,
                params: s.params.clone(),
                files: s.files.iter().cloned().collect(),
                inputs: s.inputs.iter().map(|i| (i.port.clone(), i.hash)).collect(),
                outputs,
                seed: s.seed,
            },
        );
    }
    Lock { lfd_lock: LOCK_VERSION, experiment: rec.experiment.clone(), seed: rec.seed, stages }
}

/// The lock as text: a header comment, then YAML with one block per stage.
pub fn to_text(lock: &Lock) -> Result<String, crate::yaml::WriteError> {
    let body = crate::yaml::to_string(lock)?;
    Ok(format!(
        "# lfd lock file: written by `lfd run`, verified by `lfd check`. Commit it to pin these results.\n{body}"
    ))
}

/// Reads a lock file; a malformed or hand-broken file is a diagnostic with its place.
pub fn read(path: &Path) -> Result<Lock, Diagnostics> {
    let display = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => parse(&text, &display),
        Err(e) => {
            let mut sources = Sources::default();
            sources.add(&display, "");
            let d = crate::diag::Diagnostic::new(None, format!("cannot read lock file `{display}`: {e}"))
                .with_hint("run the experiment once with `lfd run` to write it");
            Err(Diagnostics { sources, items: vec![d] })
        }
    }
}

/// Parses lock-file text; `display` names it in messages (a path, or `REV:path`).
pub fn parse(text: &str, display: &str) -> Result<Lock, Diagnostics> {
    let mut sources = Sources::default();
    let text = text.to_owned();
    let display = display.to_owned();
    let source = sources.add(&display, text.clone());
    match crate::yaml::from_str::<Lock>(&text, source) {
        Ok(lock) if lock.lfd_lock == LOCK_VERSION => Ok(lock),
        Ok(lock) => {
            let span = text.lines().position(|l| l.starts_with("lfd_lock:")).map(|i| crate::diag::Span {
                source,
                line: i as u32 + 1,
                column: 1,
                len: "lfd_lock".len() as u32,
            });
            let d = crate::diag::Diagnostic::new(
                span,
                format!("`{display}` has lock format {}, this lfd reads {LOCK_VERSION}", lock.lfd_lock),
            )
            .with_hint("rewrite it with this lfd: `lfd run EXP`");
            Err(Diagnostics { sources, items: vec![d] })
        }
        Err(d) => {
            let d = crate::diag::Diagnostic::new(d.span, format!("lock file is invalid: {}", d.message))
                .with_hint("lock files are written by `lfd run`; rerun it instead of editing the file");
            Err(Diagnostics { sources, items: vec![d] })
        }
    }
}

/// How one stage instance compares between an old and a new snapshot.
#[derive(Clone, Debug, Serialize)]
pub struct StageDiff {
    pub label: String,
    /// `same`, `differs`, `added`, `removed`.
    pub status: String,
    pub key_changed: bool,
    /// `name: old → new` for each changed param.
    pub params: Vec<String>,
    pub outputs: Vec<OutputDiff>,
    /// Recorded fields that contradict each other or (in a strict comparison) the other side, each naming the
    /// field: an edited key, param, file or input hash, or an inline value that is not its output's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fields: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct OutputDiff {
    pub output: String,
    pub ty: String,
    /// `None` when the old bytes are not available for a numeric comparison.
    pub difference: Option<Difference>,
    pub within_tolerance: bool,
    pub note: String,
}

/// Fetches an artifact's bytes by hash (from a cache), when available.
pub type Blobs<'a> = &'a dyn Fn(&ContentHash) -> Option<Vec<u8>>;

/// How two snapshots are compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Results: outputs beyond tolerance differ; param and data changes are listed. Each side is also checked
    /// for fields that contradict each other (`lfd diff`).
    Results,
    /// A lock against its recomputation: every recorded field must also agree (`lfd check`).
    Strict,
}

/// Compares every stage instance of `old` and `new`. `order` lists labels upstream first (for "first divergence").
pub fn diff(
    old: &Lock,
    new: &Lock,
    order: &[String],
    tolerances: &BTreeMap<String, ToleranceSpec>,
    registry: &Registry,
    blobs: Blobs<'_>,
    mode: Mode,
) -> Vec<StageDiff> {
    let (old_problems, new_problems) = (integrity(old, registry, blobs), integrity(new, registry, blobs));
    let mut labels: Vec<String> =
        order.iter().filter(|l| old.stages.contains_key(*l) || new.stages.contains_key(*l)).cloned().collect();
    for l in old.stages.keys().chain(new.stages.keys()) {
        if !labels.contains(l) {
            labels.push(l.clone());
        }
    }
    let mut out = Vec::new();
    for label in labels {
        let stage_id = label.split(" [").next().unwrap_or(&label).to_owned();
        match (old.stages.get(&label), new.stages.get(&label)) {
            (Some(a), Some(b)) => {
                let params = param_changes(&a.params, &b.params);
                let mut outputs = Vec::new();
                for (name, ob) in &b.outputs {
                    let Some(oa) = a.outputs.get(name) else {
                        outputs.push(OutputDiff {
                            output: name.clone(),
                            ty: ob.ty.clone(),
                            difference: None,
                            within_tolerance: false,
                            note: "new output".into(),
                        });
                        continue;
                    };
                    if oa.hash == ob.hash {
                        // Same bytes, so inline values must agree: one side was edited by hand.
                        if let (Some(va), Some(vb)) = (&oa.value, &ob.value)
                            && va != vb
                        {
                            outputs.push(OutputDiff {
                                output: name.clone(),
                                ty: ob.ty.clone(),
                                difference: None,
                                within_tolerance: false,
                                note: "same hash but a different inline `value` (edited?)".into(),
                            });
                        }
                        continue;
                    }
                    let tol = tolerance_for(tolerances, &stage_id, name);
                    let entry = |difference: Option<Difference>, within_tolerance: bool, note: String| OutputDiff {
                        output: name.clone(),
                        ty: ob.ty.clone(),
                        difference,
                        within_tolerance,
                        note,
                    };
                    let od = match (side(oa, registry, blobs), side(ob, registry, blobs)) {
                        (Side::Opaque, _) => {
                            entry(None, false, format!("bytes differ ({} → {})", oa.hash.short(), ob.hash.short()))
                        }
                        (Side::Json(mut va), Side::Json(mut vb)) => {
                            registry.canonicalize(&ob.ty, &mut va);
                            registry.canonicalize(&ob.ty, &mut vb);
                            let d = compare(&va, &vb, tol.unwrap_or_default());
                            let within = d.within();
                            let note = if d.max_abs == 0.0 && d.structural == 0 {
                                "equal after canonical ordering"
                            } else if within {
                                "within the declared tolerance"
                            } else if tol.is_none() {
                                "differs (no tolerance declared: exact)"
                            } else {
                                "differs beyond the declared tolerance"
                            };
                            entry(Some(d), within, note.into())
                        }
                        _ => entry(
                            None,
                            false,
                            format!(
                                "hash {} → {} (the old bytes are not available to compare numbers)",
                                oa.hash.short(),
                                ob.hash.short()
                            ),
                        ),
                    };
                    outputs.push(od);
                }
                for (name, oa) in a.outputs.iter().filter(|(n, _)| !b.outputs.contains_key(*n)) {
                    outputs.push(OutputDiff {
                        output: name.clone(),
                        ty: oa.ty.clone(),
                        difference: None,
                        within_tolerance: false,
                        note: "output removed".into(),
                    });
                }
                let mut fields: Vec<String> = [&old_problems, &new_problems]
                    .iter()
                    .zip(["old", "new"])
                    .flat_map(|(p, side)| p.get(&label).into_iter().flatten().map(move |m| format!("{side}: {m}")))
                    .collect();
                if mode == Mode::Strict {
                    fields.extend(strict_fields(a, b, &params, old, new));
                }
                let differs = outputs.iter().any(|o| !o.within_tolerance) || !fields.is_empty();
                out.push(StageDiff {
                    label,
                    status: if differs { "differs" } else { "same" }.into(),
                    key_changed: a.key != b.key,
                    params,
                    outputs,
                    fields,
                });
            }
            (Some(_), None) => out.push(StageDiff {
                label,
                status: "removed".into(),
                key_changed: true,
                params: vec![],
                outputs: vec![],
                fields: vec![],
            }),
            (None, Some(_)) => out.push(StageDiff {
                label,
                status: "added".into(),
                key_changed: true,
                params: vec![],
                outputs: vec![],
                fields: vec![],
            }),
            (None, None) => {}
        }
    }
    out
}

/// Fields of each stage instance that contradict each other: a key that does not follow from the recorded kind,
/// version, params, files and inputs (an edit by hand), or an inline value that is not its output's bytes (where
/// those bytes are at hand). Stage kinds this lfd does not know are not checked.
pub fn integrity(lock: &Lock, registry: &Registry, blobs: Blobs<'_>) -> BTreeMap<String, Vec<String>> {
    let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (label, s) in &lock.stages {
        let mut problems = Vec::new();
        if let Some(stage) = registry.get(&s.kind) {
            let stage_id = label.split(" [").next().unwrap_or(label);
            let inputs: Option<Vec<ContentHash>> = stage
                .inputs()
                .iter()
                .map(|p| s.inputs.get(p.name).copied().or(p.optional.then_some(ContentHash::ABSENT)))
                .collect();
            let known = s.inputs.keys().all(|k| stage.inputs().iter().any(|p| p.name == k));
            let files: Vec<(String, ContentHash)> = s.files.iter().map(|(k, v)| (k.clone(), *v)).collect();
            match inputs {
                Some(inputs) if known => {
                    let randomized = match stage.check(s.params.clone()) {
                        Ok(c) => stage.randomized(&c),
                        Err(errors) => {
                            problems.push(format!(
                                "`params` do not check: {}",
                                errors.first().map_or("", |e| e.message.as_str())
                            ));
                            false
                        }
                    };
                    let seed = randomized.then(|| crate::plan::rng_seed(s.seed.unwrap_or(lock.seed), stage_id));
                    let key = crate::exec::key_of(&s.kind, s.version, &s.params, seed, &inputs, &files);
                    if key != s.key {
                        problems.push(format!(
                            "`key` {} does not follow from the recorded kind, version, params, files and inputs (they give {}); the lock was edited",
                            s.key.short(),
                            key.short()
                        ));
                    }
                }
                _ => problems.push(format!(
                    "`inputs` [{}] are not the ports of `{}` [{}]",
                    s.inputs.keys().cloned().collect::<Vec<_>>().join(", "),
                    s.kind,
                    stage.inputs().iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
                )),
            }
        }
        for (name, o) in &s.outputs {
            let Some(value) = &o.value else { continue };
            let Some(bytes) = blobs(&o.hash) else { continue };
            if view_raw(registry, &o.ty, &bytes).as_ref() != Some(value) {
                problems
                    .push(format!("`outputs.{name}.value` is not the value of output {} (edited?)", o.hash.short()));
            }
        }
        if !problems.is_empty() {
            out.insert(label.clone(), problems);
        }
    }
    out
}

/// Fields that must agree between a lock and its recomputation: kind, version, params. An input hash may differ only where the same
/// upstream output changed (its own difference is judged, with its tolerance, at that stage).
fn strict_fields(a: &LockStage, b: &LockStage, params: &[String], old: &Lock, new: &Lock) -> Vec<String> {
    let mut out = Vec::new();
    if a.kind != b.kind {
        out.push(format!("`kind`: {} → {}", a.kind, b.kind));
    }
    if a.version != b.version {
        out.push(format!("`version`: {} → {}", a.version, b.version));
    }
    out.extend(params.iter().map(|p| format!("param {p}")));
    // Data files may change where the outputs stay within tolerance (a CRLF rewrite, a 1e-12 nudge): the outputs
    // are judged. A file hash edited in the lock is caught by `integrity`, since the key no longer follows.
    let producer = |lock: &Lock, h: &ContentHash| -> Option<(String, String)> {
        lock.stages
            .iter()
            .find_map(|(l, s)| s.outputs.iter().find(|(_, o)| o.hash == *h).map(|(n, _)| (l.clone(), n.clone())))
    };
    for port in a.inputs.keys().chain(b.inputs.keys().filter(|k| !a.inputs.contains_key(*k))) {
        match (a.inputs.get(port), b.inputs.get(port)) {
            (Some(x), Some(y)) if x == y => {}
            (Some(x), Some(y)) if producer(old, x).is_some() && producer(old, x) == producer(new, y) => {}
            (Some(x), Some(y)) => {
                out.push(format!("input `{port}`: {} → {}, not explained by an upstream output", x.short(), y.short()));
            }
            _ => out.push(format!("input `{port}` is not on both sides")),
        }
    }
    // Keys are not compared: `integrity` proves each side's key follows from its fields, so a different key
    // comes from a field judged above (or from a data file, judged through the outputs).
    out
}

/// One side of an output comparison: its JSON value (inline in the lock, or read once from the cache), bytes that
/// are not JSON (a figure), or nothing available.
enum Side {
    Json(serde_json::Value),
    Opaque,
    Missing,
}

fn side(o: &LockOutput, registry: &Registry, blobs: Blobs<'_>) -> Side {
    if let Some(v) = &o.value {
        return Side::Json(v.clone());
    }
    match blobs(&o.hash) {
        Some(bytes) => view_raw(registry, &o.ty, &bytes).map_or(Side::Opaque, Side::Json),
        None => Side::Missing,
    }
}

/// An artifact's JSON view through its type's codec (types this lfd does not know are read as JSON).
fn view_raw(registry: &Registry, ty: &str, bytes: &[u8]) -> Option<serde_json::Value> {
    match registry.artifact(ty) {
        Some(a) => a.raw_view(bytes).and_then(Result::ok),
        None => serde_json::from_slice(bytes).ok(),
    }
}

fn param_changes(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        if a != b {
            out.push(format!("params: {a} → {b}"));
        }
        return out;
    };
    for k in a.keys().chain(b.keys().filter(|k| !a.contains_key(*k))) {
        if a.get(k) != b.get(k) {
            let show = |v: Option<&serde_json::Value>| v.map_or_else(|| "(unset)".into(), ToString::to_string);
            out.push(format!("{k}: {} → {}", show(a.get(k)), show(b.get(k))));
        }
    }
    out
}

/// The numbers of metric-like outputs (types the registry keeps inline), keyed `LABEL/OUTPUT.path`, for tables
/// of deltas. Outputs kept inline only because a tolerance applies to them are not metrics and are left out.
pub fn metrics(lock: &Lock, registry: &Registry) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for (label, s) in &lock.stages {
        for (name, o) in s.outputs.iter().filter(|(_, o)| registry.inline_in_lock(&o.ty)) {
            if let Some(v) = &o.value {
                flatten(v, &format!("{label}/{name}"), &mut out);
            }
        }
    }
    out
}

/// Every number in `v`, keyed by its path under `path` (`a.b[2]`).
pub fn flatten(v: &serde_json::Value, path: &str, out: &mut BTreeMap<String, f64>) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.insert(path.to_owned(), x);
            }
        }
        serde_json::Value::Object(m) => {
            // A lone wrapper map (`{ "values": { … } }`) adds nothing to the names.
            if m.len() == 1
                && let Some((_, inner)) = m.iter().next()
                && inner.is_object()
            {
                return flatten(inner, path, out);
            }
            for (k, x) in m {
                flatten(x, &format!("{path}.{k}"), out);
            }
        }
        serde_json::Value::Array(items) => {
            for (i, x) in items.iter().enumerate() {
                flatten(x, &format!("{path}[{i}]"), out);
            }
        }
        _ => {}
    }
}
