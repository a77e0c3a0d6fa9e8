//! `lfd check`: re-derives an experiment from scratch (empty temporary cache) and compares every artifact with its lock file.

use crate::cli::{Code, ExpArgs};
use crate::ui::Progress;
use pipeline::exec::{RunOptions, Workspace};
use pipeline::lock::{self, StageDiff};
use pipeline::session;
use pipeline::{Plan, Registry};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

pub struct Options<'a> {
    pub jobs: Option<usize>,
    /// Keep the temporary outputs here instead of deleting them.
    pub keep: Option<&'a Path>,
    /// Stages may start external programs.
    pub allow_commands: bool,
}

pub fn run(registry: &Registry, ws: &Workspace, exp: &ExpArgs, o: &Options<'_>) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let lock_file = lock::lock_path(&exp.experiment);
    let old = match lock::read(&lock_file) {
        Ok(l) => l,
        Err(d) => {
            say!("{}", d.render_items());
            return Ok(Code::Invalid);
        }
    };
    if !exp.set.is_empty() {
        say!("error: `check` compares with the lock file, which `run` writes without `--set`; drop the overrides");
        return Ok(Code::Invalid);
    }
    let jobs = match o.jobs {
        Some(0) => {
            say!("error: `-j` must be at least 1");
            return Ok(Code::Invalid);
        }
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
    };
    let temp = match o.keep {
        Some(dir) => {
            if std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some()) {
                say!("error: `--keep {}` is not empty; name a new or empty folder", dir.display());
                return Ok(Code::Invalid);
            }
            dir.to_path_buf()
        }
        None => scratch_dir(),
    };
    let scratch = Workspace::new(&temp);
    say!("checking `{}` against {} from scratch (-j {jobs})", plan.name, lock_file.display());
    let options = RunOptions {
        trusted: Some(ws.cache.clone()),
        allow_commands: o.allow_commands,
        ..RunOptions::new(jobs, Arc::new(AtomicBool::new(false)))
    };
    let report = session::run(&plan, &scratch, &options, &Progress::new()).report;
    // The scratch workspace is removed at the end (kept only with `--keep`): its durability decides no result.
    if let Some(e) = &report.unsynced {
        say!("warning: the disk did not confirm that this check's results are stored ({e})");
    }
    if !report.succeeded() {
        super::print_failures(&session::failures(&plan, &report));
        cleanup(o.keep, &temp);
        let report = pipeline::exec::Report { unsynced: None, ..report };
        return Ok(match session::exit_of(&report) {
            session::Exit::Ok => Code::Failed,
            exit => Code::from(exit),
        });
    }
    let new = lock::from_report(&plan, &report, &scratch.cache);
    let order: Vec<String> = plan.order().into_iter().map(|n| plan.label(n)).collect();
    let blobs = |h: &pipeline::hash::ContentHash| {
        scratch.cache.object(h).ok().flatten().or_else(|| ws.cache.object(h).ok().flatten())
    };
    let diffs = lock::diff(&old, &new, &order, &plan.tolerances, registry, &blobs, lock::Mode::Strict);
    policies(&plan, &report);
    let code = print(&plan, &diffs);
    if let Some(dir) = o.keep {
        say!("outputs kept in {}", dir.display());
    } else {
        cleanup(None, &temp);
    }
    Ok(code)
}

/// Says how each stage was checked: recomputed, or (policy `trust`) taken from a verified cache entry whose key
/// follows from the same inputs, or recomputed because no such entry was at hand.
fn policies(plan: &Plan<'_>, report: &pipeline::exec::Report) {
    let mut recomputed = 0;
    for node in plan.order() {
        let n = &plan.graph[node];
        let trusted = matches!(&report.outcomes[node.index()], pipeline::exec::Outcome::Done(d) if d.trusted);
        match (n.check_policy, trusted) {
            (pipeline::CheckPolicy::Trust, true) => {
                out!("trusted  {}: a verified cache entry for the same inputs; not recomputed", plan.label(node));
            }
            (pipeline::CheckPolicy::Trust, false) => {
                recomputed += 1;
                out!("trust    {}: no verified cache entry for these inputs, so it was recomputed", plan.label(node));
            }
            (pipeline::CheckPolicy::Recompute, _) => recomputed += 1,
        }
    }
    out!("{recomputed} of {} stages recomputed from scratch", plan.graph.node_count());
}

fn print(plan: &Plan<'_>, diffs: &[StageDiff]) -> Code {
    let failing: Vec<&StageDiff> = diffs.iter().filter(|d| d.status != "same").collect();
    for d in diffs.iter().filter(|d| d.status == "same" && d.outputs.iter().any(|o| o.difference.is_some())) {
        for o in &d.outputs {
            out!("ok       {}/{}: {}", d.label, o.output, o.note);
        }
    }
    if failing.is_empty() {
        out!("`{}`: all {} stages match the lock file", plan.name, diffs.len());
        return Code::Ok;
    }
    out!("`{}`: first divergence at stage `{}`", plan.name, failing[0].label);
    for d in failing {
        if d.status == "differs" {
            out!("differs  {}", d.label);
        } else {
            out!("{:8} {}", d.status, d.label);
        }
        for f in &d.fields {
            out!("           {f}");
        }
        for o in d.outputs.iter().filter(|o| !o.within_tolerance) {
            let how = o.difference.as_ref().map_or_else(|| o.note.clone(), |x| format!("{}: {}", o.note, x.describe()));
            out!("           {} ({}): {how}", o.output, o.ty);
        }
    }
    Code::Failed
}

fn scratch_dir() -> PathBuf {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    std::env::temp_dir().join(format!("lfd-check-{}-{nanos}", std::process::id()))
}

fn cleanup(keep: Option<&Path>, dir: &Path) {
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(dir);
    }
}
