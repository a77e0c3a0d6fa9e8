//! `lfd run`: executes an experiment and writes its run record.

use crate::cli::{Code, ExpArgs};
use crate::ui::{Progress, format_duration};
use pipeline::exec::{Outcome, RunOptions, Workspace};
use pipeline::{Registry, record, session};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub fn run(
    registry: &Registry,
    ws: &Workspace,
    exp: &ExpArgs,
    jobs: Option<usize>,
    allow_commands: bool,
) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let jobs = match jobs {
        Some(0) => {
            say!("error: `-j` must be at least 1");
            return Ok(Code::Invalid);
        }
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
    };
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let cancel = Arc::clone(&cancel);
        // A second Ctrl-C exits at once; writes are atomic, so nothing is left half-written.
        let _ = ctrlc::set_handler(move || {
            if cancel.swap(true, Ordering::SeqCst) {
                std::process::exit(Code::Interrupted as i32);
            }
            say!("stopping after the running stages finish (Ctrl-C again to stop now)");
        });
    }
    let variants = if plan.variants.len() > 1 { format!(", {} variants", plan.variants.len()) } else { String::new() };
    say!("running `{}` ({} stages{variants}, -j {jobs})", plan.name, plan.graph.node_count());
    // Outputs live under the experiment's `name:`: say so when another file with the same name wrote them.
    if let Ok(Some(prev)) = record::latest(ws, &plan.output_name())
        && let (Ok(a), Ok(b)) = (std::fs::canonicalize(&prev.file), std::fs::canonicalize(&exp.experiment))
        && a != b
    {
        say!(
            "warning: `{}` holds the results of `{}`, another experiment file with the same `name:`; this run replaces them",
            ws.outputs_dir(&plan.output_name()).display(),
            prev.file
        );
    }
    let progress = Progress::new();
    let session::Run { report, record: mut rec } = session::run(
        &plan,
        ws,
        &RunOptions { allow_commands, ..RunOptions::new(jobs, Arc::clone(&cancel)) },
        &progress,
    );
    rec.git_commit = git_head(&exp.experiment);
    let saved = record::save(ws, &plan.output_name(), &rec);
    super::print_failures(&session::failures(&plan, &report));
    let hits = report.outcomes.iter().filter(|o| matches!(o, Outcome::Done(d) if d.hit)).count();
    let ran = report.outcomes.iter().filter(|o| matches!(o, Outcome::Done(d) if !d.hit)).count();
    say!(
        "{} in {}: {ran} ran, {hits} cached; outputs in {}",
        if report.succeeded() { "done" } else { "stopped" },
        format_duration(report.wall),
        ws.outputs_dir(&plan.output_name()).display()
    );
    if report.succeeded() && exp.set.is_empty() {
        let lock_path = pipeline::lock::lock_path(&exp.experiment);
        match session::write_lock(&plan, &report, ws, &exp.experiment) {
            Ok(session::LockWrite::Unchanged) => {}
            Ok(w) => say!(
                "lock file {} {}",
                lock_path.display(),
                if w == session::LockWrite::Updated { "updated" } else { "written" }
            ),
            Err(e) => {
                say!("error: cannot write the lock file `{}`: {e}", lock_path.display());
                return Ok(if pipeline::fsutil::is_refusal(&e) { Code::Invalid } else { Code::Io });
            }
        }
    }
    let page = if saved.is_ok() { super::report::write(ws, &plan, &rec).map(Some) } else { Ok(None) };
    if let Err(e) = &page {
        say!("error: cannot write the report: {e}");
        return Ok(if pipeline::fsutil::is_refusal(e) { Code::Invalid } else { Code::Io });
    }
    if let Err(e) = saved {
        say!("error: cannot write the run record under `{}`: {e}", ws.runs_dir(&plan.output_name()).display());
        return Ok(if pipeline::fsutil::is_refusal(&e) { Code::Invalid } else { Code::Io });
    }
    Ok(Code::from(session::exit_of(&report)))
}

/// The commit checked out in the experiment's git work tree, if it is in one (for the run history). Read from
/// `.git` directly (`HEAD`, the ref it names, or `packed-refs`): no process is started on the no-op path.
fn git_head(experiment: &std::path::Path) -> Option<String> {
    let dir = experiment.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or_else(|| std::path::Path::new("."));
    let dir = dir.canonicalize().ok()?;
    let dot_git = dir.ancestors().map(|d| d.join(".git")).find(|g| g.exists())?;
    // A worktree or submodule has a `.git` file naming the real folder.
    let git_dir = if dot_git.is_file() {
        let text = std::fs::read_to_string(&dot_git).ok()?;
        let target = std::path::PathBuf::from(text.trim().strip_prefix("gitdir:")?.trim());
        if target.is_absolute() { target } else { dot_git.parent()?.join(target) }
    } else {
        dot_git
    };
    let head = std::fs::read_to_string(git_dir.join("HEAD")).ok()?;
    let head = head.trim();
    let commit = match head.strip_prefix("ref:") {
        None => head.to_owned(),
        Some(name) => {
            let name = name.trim();
            // A linked worktree keeps its refs in the common folder.
            let common = std::fs::read_to_string(git_dir.join("commondir"))
                .map_or_else(|_| git_dir.clone(), |c| git_dir.join(c.trim()));
            match std::fs::read_to_string(common.join(name)) {
                Ok(c) => c.trim().to_owned(),
                Err(_) => {
                    let packed = std::fs::read_to_string(common.join("packed-refs")).ok()?;
                    packed.lines().find_map(|l| l.strip_suffix(name).map(|c| c.trim().to_owned()))?
                }
            }
        }
    };
    (commit.len() >= 40 && commit.bytes().all(|b| b.is_ascii_hexdigit())).then_some(commit)
}
