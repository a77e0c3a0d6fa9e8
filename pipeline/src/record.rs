//! Run records (`artifacts/runs/<experiment>/`) and `status`: what a run did, and why a stage is stale now.

use crate::cache::OutputRef;
use crate::exec::{Outcome, Report, Workspace, cache_key, read_files};
use crate::fsutil::write_atomic_in;
use crate::hash::ContentHash;
use crate::plan::Plan;
use petgraph::graph::NodeIndex;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What one `lfd run` did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunRecord {
    pub lfd_version: String,
    pub experiment: String,
    pub file: String,
    /// Milliseconds since the Unix epoch when the run started.
    pub started_unix_ms: u128,
    pub seed: u64,
    pub overrides: Vec<String>,
    pub jobs: usize,
    /// `ok`, `failed` or `cancelled`.
    pub status: String,
    pub wall_ms: f64,
    pub stages: Vec<StageRecord>,
    /// The git commit checked out where the experiment lives, when it is in a git work tree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub git_commit: Option<String>,
}

/// One stage instance in a run record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: String,
    /// The instance's name in messages and lock files: the stage id, with its variants when it is not shared by all.
    #[serde(default)]
    label: String,
    pub kind: String,
    pub version: u32,
    /// Variant names that use this instance (empty name without a matrix).
    pub variants: Vec<String>,
    pub params: serde_json::Value,
    /// `done-hit`, `done-miss`, `failed`, `check-failed` (outputs kept, not cached), `skipped`, `cancelled`.
    pub result: String,
    pub key: Option<ContentHash>,
    pub inputs: Vec<InputRecord>,
    pub files: Vec<(String, ContentHash)>,
    pub outputs: Vec<OutputRef>,
    /// Folders under `artifacts/<experiment>/` holding the outputs.
    pub output_dirs: Vec<String>,
    pub duration_ms: f64,
    pub error: Option<String>,
    /// The experiment seed of this instance where a `seed` override or matrix value changed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The stage's `description:` from the experiment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Warnings the stage gave when it computed these outputs (kept with the cache entry, so a hit has them too).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl StageRecord {
    /// The instance's label; records written before labels were stored get one rebuilt from their variants.
    pub fn label(&self) -> String {
        if !self.label.is_empty() {
            return self.label.clone();
        }
        let named: Vec<&str> = self.variants.iter().map(String::as_str).filter(|v| !v.is_empty()).collect();
        let shared = self.output_dirs.len() == 1 && !self.output_dirs[0].contains('/');
        if named.is_empty() || shared { self.stage.clone() } else { format!("{} [{}]", self.stage, named.join("; ")) }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct InputRecord {
    pub port: String,
    pub from: String,
    pub hash: ContentHash,
}

/// Builds the record of a finished run.
pub fn build(plan: &Plan<'_>, report: &Report, jobs: usize, started_unix_ms: u128) -> RunRecord {
    let stages = plan
        .order()
        .into_iter()
        .map(|node| {
            let n = &plan.graph[node];
            let mut rec = StageRecord {
                stage: n.stage_id.clone(),
                label: plan.label(node),
                kind: n.stage.kind().to_owned(),
                version: n.stage.version(),
                variants: n.variants.iter().map(|&v| plan.variants[v].name.clone()).collect(),
                params: n.params.json.clone(),
                result: String::new(),
                key: None,
                inputs: Vec::new(),
                files: Vec::new(),
                outputs: Vec::new(),
                output_dirs: plan.output_dirs(node).iter().map(|d| d.to_string_lossy().replace('\\', "/")).collect(),
                duration_ms: 0.0,
                error: None,
                seed: (n.seed != plan.seed).then_some(n.seed),
                description: n.description.clone(),
                warnings: Vec::new(),
            };
            match &report.outcomes[node.index()] {
                Outcome::Done(d) => {
                    rec.result = if d.hit { "done-hit" } else { "done-miss" }.into();
                    rec.key = Some(d.key);
                    rec.inputs = input_records(plan, node, &d.inputs);
                    rec.files.clone_from(&d.files);
                    rec.outputs.clone_from(&d.outputs);
                    rec.duration_ms = d.duration.as_secs_f64() * 1e3;
                    rec.warnings.clone_from(&d.warnings);
                }
                Outcome::Failed(e) => {
                    rec.result = "failed".into();
                    rec.error = Some(e.message.clone());
                }
                Outcome::CheckFailed(d, e) => {
                    // The outputs are recorded (the report draws them) but carry no cache key: nothing is cached.
                    rec.result = "check-failed".into();
                    rec.error = Some(e.message.clone());
                    rec.inputs = input_records(plan, node, &d.inputs);
                    rec.files.clone_from(&d.files);
                    rec.outputs.clone_from(&d.outputs);
                    rec.duration_ms = d.duration.as_secs_f64() * 1e3;
                    rec.warnings.clone_from(&d.warnings);
                }
                Outcome::Skipped(up) => {
                    rec.result = "skipped".into();
                    rec.error = Some(format!("upstream `{up}` failed or was stopped"));
                }
                Outcome::Cancelled => rec.result = "cancelled".into(),
            }
            rec
        })
        .collect();
    let status = if report.succeeded() {
        "ok"
    } else if report.cancelled() {
        "cancelled"
    } else {
        "failed"
    };
    RunRecord {
        lfd_version: env!("CARGO_PKG_VERSION").to_owned(),
        experiment: plan.name.clone(),
        file: plan.file.to_string_lossy().replace('\\', "/"),
        started_unix_ms,
        seed: plan.seed,
        overrides: plan.overrides.clone(),
        jobs,
        status: status.into(),
        wall_ms: report.wall.as_secs_f64() * 1e3,
        stages,
        git_commit: None,
    }
}

fn input_records(plan: &Plan<'_>, node: NodeIndex, hashes: &[ContentHash]) -> Vec<InputRecord> {
    let n = &plan.graph[node];
    n.stage
        .inputs()
        .iter()
        .zip(&n.inputs)
        .zip(hashes)
        .filter_map(|((port, input), hash)| {
            let (up, out) = (*input)?;
            let u = &plan.graph[up];
            Some(InputRecord {
                port: port.name.to_owned(),
                from: format!("{}/{}", u.stage_id, u.stage.outputs()[out].name),
                hash: *hash,
            })
        })
        .collect()
}

/// Writes the record as `runs/<folder>/<start>-<pid>.json` and `latest.json`, atomically; `folder` is the
/// configuration's [`Plan::output_name`].
pub fn save(ws: &Workspace, folder: &str, record: &RunRecord) -> std::io::Result<PathBuf> {
    let dir = ws.runs_dir(folder);
    let json = serde_json::to_vec_pretty(record).map_err(std::io::Error::other)?;
    let path = dir.join(format!("{}-{}.json", record.started_unix_ms, std::process::id()));
    write_atomic_in(&ws.root, &path, &json)?;
    write_atomic_in(&ws.root, &dir.join("latest.json"), &json)?;
    Ok(path)
}

/// Why a run record could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot read `{}`: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("`{}` does not parse: {source}", path.display())]
    Parse { path: PathBuf, source: serde_json::Error },
}

/// The latest run record of an experiment, if any.
pub fn latest(ws: &Workspace, experiment: &str) -> Result<Option<RunRecord>, RecordError> {
    let path = ws.runs_dir(experiment).join("latest.json");
    match std::fs::read(&path) {
        Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|source| RecordError::Parse { path, source }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(RecordError::Read { path, source }),
    }
}

/// Whether an instance's outputs are in the cache for its current inputs, and if not, why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StageStatus {
    pub label: String,
    pub up_to_date: bool,
    pub reasons: Vec<String>,
}

/// Works out, without running anything, which stages would be recomputed.
pub fn status(plan: &Plan<'_>, ws: &Workspace) -> Vec<StageStatus> {
    // A configuration never run with these overrides is compared with the committed configuration's latest run.
    let last = latest(ws, &plan.output_name()).ok().flatten().or_else(|| latest(ws, &plan.name).ok().flatten());
    let mut outputs: BTreeMap<usize, Vec<ContentHash>> = BTreeMap::new();
    let mut out = Vec::new();
    for node in plan.order() {
        let n = &plan.graph[node];
        let label = plan.label(node);
        let prev = last.as_ref().and_then(|r| {
            let names: Vec<String> = n.variants.iter().map(|&v| plan.variants[v].name.clone()).collect();
            r.stages.iter().find(|s| s.stage == n.stage_id && s.variants.iter().any(|v| names.contains(v)))
        });
        let mut reasons = Vec::new();
        let mut inputs = Vec::new();
        for (port, input) in n.stage.inputs().iter().zip(&n.inputs) {
            let Some((up, o)) = input else {
                inputs.push(ContentHash::ABSENT);
                continue;
            };
            match outputs.get(&up.index()) {
                Some(h) => inputs.push(h[*o]),
                None => {
                    reasons
                        .push(format!("input `{}` comes from stale stage `{}`", port.name, plan.graph[*up].stage_id));
                }
            }
        }
        let files = match read_files(plan, node) {
            Ok(f) => f.iter().map(|f| (f.path.clone(), f.hash)).collect::<Vec<_>>(),
            Err(e) => {
                reasons.push(e.message);
                Vec::new()
            }
        };
        if reasons.is_empty() {
            let key = cache_key(plan, node, &inputs, &files);
            match ws.cache.entry(&key) {
                Ok(Some(entry)) => {
                    outputs.insert(node.index(), entry.outputs.iter().map(|o| o.hash).collect());
                    out.push(StageStatus { label, up_to_date: true, reasons });
                    continue;
                }
                Ok(None) => {}
                Err(reason) => reasons.push(format!("cache entry is corrupt: {reason}")),
            }
            reasons.extend(explain(plan, node, prev, &inputs, &files));
            if reasons.is_empty() {
                reasons.push("not in the cache".into());
            }
        }
        out.push(StageStatus { label, up_to_date: false, reasons });
    }
    out
}

/// Differences between the instance now and its record in the last run.
fn explain(
    plan: &Plan<'_>,
    node: NodeIndex,
    prev: Option<&StageRecord>,
    inputs: &[ContentHash],
    files: &[(String, ContentHash)],
) -> Vec<String> {
    let n = &plan.graph[node];
    let Some(prev) = prev else {
        return vec!["never run".into()];
    };
    let mut reasons = Vec::new();
    if prev.version != n.stage.version() {
        reasons.push(format!(
            "`{}` implementation changed (version {} → {})",
            n.stage.kind(),
            prev.version,
            n.stage.version()
        ));
    }
    if prev.params != n.params.json {
        let (a, b) = (prev.params.as_object(), n.params.json.as_object());
        if let (Some(a), Some(b)) = (a, b) {
            for k in a.keys().chain(b.keys()).collect::<std::collections::BTreeSet<_>>() {
                if a.get(k) != b.get(k) {
                    let show = |v: Option<&serde_json::Value>| v.map_or_else(|| "(unset)".into(), ToString::to_string);
                    reasons.push(format!("param `{k}` changed: {} → {}", show(a.get(k)), show(b.get(k))));
                }
            }
        } else {
            reasons.push("params changed".into());
        }
    }
    for (rec, now) in prev.inputs.iter().zip(inputs) {
        if rec.hash != *now {
            reasons.push(format!("input `{}` changed ({} → {})", rec.port, rec.hash.short(), now.short()));
        }
    }
    let old: BTreeMap<&str, ContentHash> = prev.files.iter().map(|(p, h)| (p.as_str(), *h)).collect();
    let new: BTreeMap<&str, ContentHash> = files.iter().map(|(p, h)| (p.as_str(), *h)).collect();
    for (p, h) in &new {
        match old.get(p) {
            None => reasons.push(format!("file `{p}` is new")),
            Some(o) if o != h => reasons.push(format!("file `{p}` changed")),
            _ => {}
        }
    }
    for p in old.keys().filter(|p| !new.contains_key(*p)) {
        reasons.push(format!("file `{p}` is gone"));
    }
    if prev.result == "failed" {
        reasons.push("failed last time".into());
    }
    let _ = plan;
    reasons
}
