//! `lfd diff`: compares two runs, two lock files, or the lock at a git revision with the working tree:
//! metrics with deltas, changed params, artifacts that differ beyond tolerance; as a table, Markdown or JSON.

use crate::cli::Code;
use pipeline::Artifact as _;
use pipeline::Registry;
use pipeline::exec::Workspace;
use pipeline::lock::{self, Lock, StageDiff};
use pipeline::spec::ToleranceSpec;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Format {
    Table,
    Markdown,
    Json,
}

pub struct Options<'a> {
    pub a: &'a Path,
    pub b: Option<&'a Path>,
    pub rev: Option<&'a str>,
    pub format: Format,
    pub html: Option<&'a Path>,
}

/// What `diff` found, in every format.
#[derive(Serialize)]
pub struct DiffReport {
    pub old: String,
    pub new: String,
    pub metrics: Vec<MetricRow>,
    pub params: Vec<(String, String)>,
    pub artifacts: Vec<ArtifactRow>,
    pub differs: bool,
}

#[derive(Serialize)]
pub struct MetricRow {
    pub metric: String,
    pub old: Option<f64>,
    pub new: Option<f64>,
    pub delta: Option<f64>,
}

#[derive(Serialize)]
pub struct ArtifactRow {
    pub stage: String,
    pub output: String,
    pub status: String,
    pub detail: String,
}

pub fn run(registry: &Registry, ws: &Workspace, o: &Options<'_>) -> anyhow::Result<Code> {
    let resolved = match resolve(registry, ws, o) {
        Ok(r) => r,
        Err(message) => {
            let message = message.trim_end();
            if message.starts_with("error:") {
                say!("{message}");
            } else {
                say!("error: {message}");
            }
            return Ok(Code::Invalid);
        }
    };
    let (old_name, old, new_name, new, tolerances, order) = resolved;
    let blobs = |h: &pipeline::hash::ContentHash| ws.cache.object(h).ok().flatten();
    let diffs = lock::diff(&old, &new, &order, &tolerances, registry, &blobs, lock::Mode::Results);
    let report = build(old_name, &old, new_name, &new, &diffs, registry);
    match o.format {
        Format::Table => out_raw!("{}", table(&report)),
        Format::Markdown => out_raw!("{}", markdown(&report)),
        Format::Json => out!("{}", serde_json::to_string_pretty(&report)?),
    }
    if let Some(path) = o.html {
        let page = side_by_side(&report, &old, &new, ws);
        if let Err(e) = pipeline::fsutil::write_atomic(path, page.as_bytes()) {
            say!("error: cannot write `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
        say!("figures side by side: {}", path.display());
    }
    Ok(if report.differs { Code::Failed } else { Code::Ok })
}

type Resolved = (String, Lock, String, Lock, BTreeMap<String, ToleranceSpec>, Vec<String>);

fn resolve(registry: &Registry, ws: &Workspace, o: &Options<'_>) -> Result<Resolved, String> {
    let is_yaml = |p: &Path| p.extension().is_some_and(|e| e == "yaml" || e == "yml");
    // Tolerances and stage order come from the experiment file when one is named.
    let (tolerances, order) = match pipeline::load(o.a, &[], registry) {
        Ok(plan) if is_yaml(o.a) => {
            (plan.tolerances.clone(), plan.order().into_iter().map(|n| plan.label(n)).collect())
        }
        _ => (BTreeMap::new(), Vec::new()),
    };
    if let Some(rev) = o.rev {
        if o.b.is_some() {
            return Err("give either `--rev REV EXP` or two snapshots `A B`, not both".into());
        }
        let lock_file = if is_yaml(o.a) { lock::lock_path(o.a) } else { o.a.to_path_buf() };
        // `git show REV:./PATH` wants a path relative to the current folder.
        let lock_file = match std::env::current_dir() {
            Ok(cwd) if lock_file.is_absolute() => {
                lock_file.strip_prefix(&cwd).map(Path::to_path_buf).unwrap_or(lock_file)
            }
            _ => lock_file,
        };
        let shown = std::process::Command::new("git")
            .arg("show")
            .arg(format!("{rev}:./{}", lock_file.display()))
            .output()
            .map_err(|e| format!("cannot run git: {e}"))?;
        if !shown.status.success() {
            return Err(format!(
                "`{}` is not in revision `{rev}`: {}",
                lock_file.display(),
                String::from_utf8_lossy(&shown.stderr).trim()
            ));
        }
        let old_name = format!("{rev}:{}", lock_file.display());
        let old = lock::parse(&String::from_utf8_lossy(&shown.stdout), &old_name).map_err(|d| d.render_items());
        let new = lock::read(&lock_file).map_err(|d| d.render_items())?;
        return Ok((
            format!("{rev}:{}", lock_file.display()),
            old?,
            format!("{}", lock_file.display()),
            new,
            tolerances,
            order,
        ));
    }
    let Some(b) = o.b else {
        return Err("name two snapshots (`lfd diff A B`) or a revision (`lfd diff --rev main EXP`)".into());
    };
    let snapshot = |p: &Path| -> Result<Lock, String> {
        match p.extension().and_then(|e| e.to_str()) {
            Some("lock") => lock::read(p).map_err(|d| d.render_items()),
            Some("json") => {
                let bytes = std::fs::read(p).map_err(|e| format!("cannot read `{}`: {e}", p.display()))?;
                let rec: pipeline::record::RunRecord = serde_json::from_slice(&bytes)
                    .map_err(|e| format!("`{}` is not a run record: {e}", p.display()))?;
                Ok(lock::from_record(&rec, &ws.cache, registry))
            }
            Some("yaml" | "yml") => {
                let plan = pipeline::load(p, &[], registry).map_err(|d| d.to_string())?;
                let rec = pipeline::record::latest(ws, &plan.output_name())
                    .map_err(|e| e.to_string())?
                    .ok_or_else(|| format!("`{}` has not been run yet", plan.name))?;
                Ok(lock::from_record(&rec, &ws.cache, registry))
            }
            _ => Err(format!(
                "`{}`: expected a lock file (.lock), a run record (.json) or an experiment (.yaml)",
                p.display()
            )),
        }
    };
    Ok((o.a.display().to_string(), snapshot(o.a)?, b.display().to_string(), snapshot(b)?, tolerances, order))
}

fn build(
    old_name: String,
    old: &Lock,
    new_name: String,
    new: &Lock,
    diffs: &[StageDiff],
    registry: &Registry,
) -> DiffReport {
    let (ma, mb) = (lock::metrics(old, registry), lock::metrics(new, registry));
    let mut names: Vec<&String> = ma.keys().chain(mb.keys()).collect();
    names.sort();
    names.dedup();
    let metrics = names
        .into_iter()
        .map(|k| {
            let (a, b) = (ma.get(k).copied(), mb.get(k).copied());
            MetricRow { metric: k.clone(), old: a, new: b, delta: a.zip(b).map(|(a, b)| b - a) }
        })
        .collect();
    let params = diffs.iter().flat_map(|d| d.params.iter().map(move |p| (d.label.clone(), p.clone()))).collect();
    let mut artifacts = Vec::new();
    for d in diffs {
        if d.status == "added" || d.status == "removed" {
            artifacts.push(ArtifactRow {
                stage: d.label.clone(),
                output: String::new(),
                status: d.status.clone(),
                detail: String::new(),
            });
        }
        for f in &d.fields {
            artifacts.push(ArtifactRow {
                stage: d.label.clone(),
                output: String::new(),
                status: "differs".into(),
                detail: f.clone(),
            });
        }
        for o in &d.outputs {
            let detail =
                o.difference.as_ref().map_or_else(|| o.note.clone(), |x| format!("{}: {}", o.note, x.describe()));
            let status = if o.within_tolerance { "within" } else { "differs" };
            artifacts.push(ArtifactRow {
                stage: d.label.clone(),
                output: o.output.clone(),
                status: status.into(),
                detail,
            });
        }
    }
    let differs = artifacts.iter().any(|a| a.status != "within");
    DiffReport { old: old_name, new: new_name, metrics, params, artifacts, differs }
}

fn num(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |x| format!("{x:.6}"))
}

fn delta(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |x| if x == 0.0 { "0".into() } else { format!("{x:+.3e}") })
}

/// A terminal table.
pub fn table(r: &DiffReport) -> String {
    let mut s = format!("old: {}\nnew: {}\n", r.old, r.new);
    if !r.metrics.is_empty() {
        let w = r.metrics.iter().map(|m| m.metric.len()).max().unwrap_or(6).max(6);
        let _ = writeln!(s, "\n{:w$}  {:>14}  {:>14}  {:>11}", "metric", "old", "new", "delta");
        for m in &r.metrics {
            let _ = writeln!(s, "{:w$}  {:>14}  {:>14}  {:>11}", m.metric, num(m.old), num(m.new), delta(m.delta));
        }
    }
    if !r.params.is_empty() {
        s.push_str("\nparams changed:\n");
        for (stage, p) in &r.params {
            let _ = writeln!(s, "  {stage}: {p}");
        }
    }
    if r.artifacts.is_empty() {
        s.push_str("\nevery artifact is identical\n");
    } else {
        s.push_str("\nartifacts:\n");
        for a in &r.artifacts {
            let _ = writeln!(s, "  {:8} {}/{}: {}", a.status, a.stage, a.output, a.detail);
        }
    }
    s
}

/// Markdown for a pull-request comment.
pub fn markdown(r: &DiffReport) -> String {
    let mut s = format!(
        "### lfd diff\n\n`{}` → `{}`: {}\n",
        r.old,
        r.new,
        if r.differs { "**results changed**" } else { "results unchanged" }
    );
    if !r.metrics.is_empty() {
        s.push_str("\n| metric | old | new | Δ |\n|---|---:|---:|---:|\n");
        for m in &r.metrics {
            let _ = writeln!(s, "| `{}` | {} | {} | {} |", m.metric, num(m.old), num(m.new), delta(m.delta));
        }
    }
    if !r.params.is_empty() {
        s.push_str("\n| stage | param change |\n|---|---|\n");
        for (stage, p) in &r.params {
            let _ = writeln!(s, "| `{stage}` | `{p}` |");
        }
    }
    if !r.artifacts.is_empty() {
        s.push_str("\n| stage | output | status | detail |\n|---|---|---|---|\n");
        for a in &r.artifacts {
            let _ = writeln!(s, "| `{}` | `{}` | {} | {} |", a.stage, a.output, a.status, a.detail.replace('|', "\\|"));
        }
    }
    s
}

#[derive(serde::Serialize)]
struct Page {
    old: String,
    new: String,
    figures: Vec<SideBySide>,
}

#[derive(serde::Serialize)]
struct SideBySide {
    label: String,
    name: String,
    same: bool,
    left: Option<String>,
    left_missing: &'static str,
    right: Option<String>,
}

/// Every SVG figure of the new side beside the old one (`templates/diff.html`).
fn side_by_side(r: &DiffReport, old: &Lock, new: &Lock, ws: &Workspace) -> String {
    let fetch = |h: &pipeline::hash::ContentHash| {
        ws.cache.object(h).ok().flatten().map(|b| String::from_utf8_lossy(&b).into_owned())
    };
    let mut figures = Vec::new();
    for (label, s) in &new.stages {
        for (name, o) in s.outputs.iter().filter(|(_, o)| o.ty == stages::types::FigureSvg::TYPE) {
            let left = old.stages.get(label).and_then(|x| x.outputs.get(name));
            figures.push(SideBySide {
                label: label.clone(),
                name: name.clone(),
                same: left.is_some_and(|l| l.hash == o.hash),
                left: left.and_then(|l| fetch(&l.hash)),
                left_missing: if left.is_some() { "not in the local cache" } else { "absent" },
                right: fetch(&o.hash),
            });
        }
    }
    let page = Page { old: r.old.clone(), new: r.new.clone(), figures };
    super::html::render("diff.html", include_str!("../templates/diff.html"), &page)
}
