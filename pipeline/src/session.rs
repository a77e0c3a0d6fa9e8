//! What a command does around running a plan, in one place for `run`, `check` and `gc`: tidy the temp files of
//! killed runs, execute, withdraw outputs of stages that did not finish, build the run record, write the lock
//! file, say which failures decide the exit code; and find what `gc` may delete.

use crate::exec::{Observer, Outcome, Report, RunOptions, Workspace, execute};
use crate::fsutil::{is_stale_temp, remove_stale_temps, sweep_stale_temps, write_atomic};
use crate::lock::{from_report, lock_path, to_text};
use crate::plan::Plan;
use crate::record::{RunRecord, build};
use crate::stage::StageError;
use std::collections::BTreeSet;
use std::io;
use std::path::{Path, PathBuf};

/// How a command ended, worst first: decides the exit code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Exit {
    /// The workspace or the experiment's files were refused (exit 2).
    Invalid,
    /// Reading or writing files failed (exit 3).
    Io,
    /// A stage failed (exit 1).
    Failed,
    /// Stopped by Ctrl-C (exit 130).
    Interrupted,
    Ok,
}

/// A stage that failed, with its label.
#[derive(Clone, Debug)]
pub struct Failure {
    pub label: String,
    pub error: StageError,
}

/// One executed plan: the outcomes and the record that describes them.
pub struct Run {
    pub report: Report,
    pub record: RunRecord,
}

impl Run {
    /// The failed stages, in plan order.
    pub fn failures(&self, plan: &Plan<'_>) -> Vec<Failure> {
        failures(plan, &self.report)
    }

    pub fn exit(&self) -> Exit {
        exit_of(&self.report)
    }
}

/// The failed stages of a report, in plan order.
pub fn failures(plan: &Plan<'_>, report: &Report) -> Vec<Failure> {
    plan.order()
        .into_iter()
        .filter_map(|node| match &report.outcomes[node.index()] {
            Outcome::Failed(e) | Outcome::CheckFailed(_, e) => {
                Some(Failure { label: plan.label(node), error: e.clone() })
            }
            _ => None,
        })
        .collect()
}

/// The worst way the report ended.
pub fn exit_of(report: &Report) -> Exit {
    let mut exit = if report.unsynced.is_some() {
        Exit::Io
    } else if report.cancelled() {
        Exit::Interrupted
    } else {
        Exit::Ok
    };
    for o in &report.outcomes {
        if let Outcome::Failed(e) | Outcome::CheckFailed(_, e) = o {
            let this = if e.is_invalid() {
                Exit::Invalid
            } else if e.is_io() {
                Exit::Io
            } else if e.is_cancelled() {
                Exit::Interrupted
            } else {
                Exit::Failed
            };
            exit = exit.min(this);
        }
    }
    exit
}

/// Runs a plan as `lfd run` and `lfd check` do: stale temp files of killed runs in this configuration's folders
/// go first; outputs of stages that did not finish are withdrawn after, so the browsable folder never mixes runs.
pub fn run(plan: &Plan<'_>, ws: &Workspace, options: &RunOptions, observer: &dyn Observer) -> Run {
    let started = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis());
    sweep_stale_temps(&ws.outputs_dir(&plan.output_name()));
    sweep_stale_temps(&ws.runs_dir(&plan.output_name()));
    let report = execute(plan, ws, options, observer);
    crate::exec::unpublish_unfinished(plan, ws, &report);
    let record = build(plan, &report, options.jobs, started);
    Run { report, record }
}

/// What became of the lock file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LockWrite {
    Unchanged,
    Written,
    Updated,
}

/// Writes the experiment's lock file from a successful run (beside the experiment; only a run without overrides
/// does this). A temp file left by a run killed while writing it is tidied first; the folder is the user's, so
/// only this lock file's temp files are touched.
pub fn write_lock(plan: &Plan<'_>, report: &Report, ws: &Workspace, experiment: &Path) -> io::Result<LockWrite> {
    let path = lock_path(experiment);
    if let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) {
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        remove_stale_temps(dir, |target| target == name);
    }
    let text = to_text(&from_report(plan, report, &ws.cache)).map_err(io::Error::other)?;
    let old = std::fs::read_to_string(&path).ok();
    if old.as_deref() == Some(text.as_str()) {
        return Ok(LockWrite::Unchanged);
    }
    write_atomic(&path, text.as_bytes())?;
    Ok(if old.is_some() { LockWrite::Updated } else { LockWrite::Written })
}

/// What `gc` may delete: cache entries, blobs, memo entries and checkpoints that no experiment's latest run uses
/// (memo entries and checkpoints are recomputable, so none is kept), and stale temp files of killed runs. Only
/// regular files that are cache-shaped by name, place and content are listed; everything else is counted.
#[derive(Debug, Default)]
pub struct Garbage {
    pub doomed: Vec<PathBuf>,
    pub bytes: u64,
    /// Files and links in the cache that lfd did not write: never deleted.
    pub foreign: usize,
}

/// Why `gc` could not decide.
#[derive(Debug, thiserror::Error)]
pub enum GcError {
    #[error("`{}` does not parse; keeping everything", path.display())]
    BadRecord { path: PathBuf },
    #[error("cannot scan the cache `{}`: {source}", path.display())]
    Scan { path: PathBuf, source: io::Error },
}

/// Finds the garbage of a workspace (deletes nothing).
pub fn garbage(ws: &Workspace) -> Result<Garbage, GcError> {
    let mut keys = BTreeSet::new();
    let mut blobs = BTreeSet::new();
    for exp in std::fs::read_dir(ws.root.join("runs")).into_iter().flatten().flatten() {
        let latest = exp.path().join("latest.json");
        let Ok(bytes) = std::fs::read(&latest) else { continue };
        let Ok(rec) = serde_json::from_slice::<RunRecord>(&bytes) else {
            return Err(GcError::BadRecord { path: latest });
        };
        for s in rec.stages {
            keys.extend(s.key.map(|k| k.to_string()));
            blobs.extend(s.outputs.iter().map(|o| o.hash.to_string()));
        }
    }
    let scan = ws.cache.scan().map_err(|source| GcError::Scan { path: ws.cache.root().to_path_buf(), source })?;
    let mut g = Garbage { doomed: temps_outside_cache(ws), ..Garbage::default() };
    g.doomed.extend(scan.temps.iter().filter(|p| is_stale_temp(p)).cloned());
    g.foreign = scan.foreign.len();
    let none = BTreeSet::new();
    for (items, live, is_entry) in
        [(&scan.entries, &keys, true), (&scan.objects, &blobs, false), (&scan.stored, &none, false)]
    {
        for item in items.iter().filter(|i| !live.contains(&i.hex)) {
            if ws.cache.is_cache_shaped(item, is_entry) {
                g.doomed.push(item.path.clone());
            } else {
                g.foreign += 1;
            }
        }
    }
    g.bytes = g.doomed.iter().map(|p| std::fs::symlink_metadata(p).map_or(0, |m| m.len())).sum();
    Ok(g)
}

/// Stale temp files of killed runs under the artifacts folder outside the cache (outputs, run records). Links are
/// not followed: the walk stays inside the artifacts folder.
fn temps_outside_cache(ws: &Workspace) -> Vec<PathBuf> {
    let mut temps = Vec::new();
    let mut stack = vec![ws.root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.starts_with(ws.cache.root()) {
                continue;
            }
            let Ok(kind) = e.file_type() else { continue };
            if kind.is_dir() {
                stack.push(p);
            } else if kind.is_file() && crate::fsutil::is_temp(&p) && is_stale_temp(&p) {
                temps.push(p);
            }
        }
    }
    temps.sort();
    temps
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn report(outcomes: Vec<Outcome>, unsynced: Option<&str>) -> Report {
        let labels = (0..outcomes.len()).map(|i| format!("s{i}")).collect();
        Report { outcomes, labels, wall: Duration::ZERO, unsynced: unsynced.map(str::to_owned) }
    }

    #[test]
    fn a_sync_the_disk_refused_is_an_io_exit_unless_something_worse_happened() {
        assert_eq!(exit_of(&report(vec![], None)), Exit::Ok);
        assert_eq!(exit_of(&report(vec![], Some("cannot sync `x`: EIO"))), Exit::Io);
        assert_eq!(exit_of(&report(vec![Outcome::Cancelled], Some("EIO"))), Exit::Io);
        let invalid = Outcome::Failed(StageError::invalid("bad"));
        assert_eq!(exit_of(&report(vec![invalid], Some("EIO"))), Exit::Invalid);
        assert_eq!(exit_of(&report(vec![Outcome::Failed(StageError::new("x"))], None)), Exit::Failed);
    }
}
