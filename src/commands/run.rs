//! `lfd run`: executes an experiment and writes its run record.

use crate::cli::{ClusterArgs, Code, Executor, ExpArgs};
use crate::ui::{Progress, format_duration};
use pipeline::exec::{Outcome, RunOptions, Workspace};
use pipeline::slurm::{JobContext, Slurm, SlurmOptions};
use pipeline::{Registry, record, session};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub fn run(
    registry: &Registry,
    ws: &Workspace,
    exp: &ExpArgs,
    jobs: Option<usize>,
    allow_commands: bool,
    cluster: &ClusterArgs,
) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let cancel = Arc::new(AtomicBool::new(false));
    let slurm = match cluster_executor(ws, &plan, exp, allow_commands, cluster, &cancel) {
        Ok(s) => s,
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
    // With Slurm, each waiting job holds a driver thread; the driver's own work is light.
    let max_jobs = cluster.max_jobs.unwrap_or(DEFAULT_MAX_JOBS);
    let jobs = if slurm.is_some() { jobs.max(max_jobs) } else { jobs };
    {
        let cancel = Arc::clone(&cancel);
        let slurm = slurm.clone();
        // A second Ctrl-C exits at once; writes are atomic, so nothing is left half-written.
        let _ = ctrlc::set_handler(move || {
            if cancel.swap(true, Ordering::SeqCst) {
                if let Some(s) = &slurm {
                    s.cancel_all();
                }
                std::process::exit(Code::Interrupted as i32);
            }
            match &slurm {
                Some(_) => say!("cancelling this run's Slurm jobs (scancel); Ctrl-C again to stop now"),
                None => say!("stopping after the running stages finish (Ctrl-C again to stop now)"),
            }
        });
    }
    let variants = if plan.variants.len() > 1 { format!(", {} variants", plan.variants.len()) } else { String::new() };
    let on = if slurm.is_some() { format!("on Slurm, at most {max_jobs} jobs") } else { format!("-j {jobs}") };
    say!("running `{}` ({} stages{variants}, {on})", plan.name, plan.graph.node_count());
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
        &RunOptions {
            allow_commands,
            remote: slurm.clone().map(|s| s as Arc<dyn pipeline::exec::Remote>),
            ..RunOptions::new(jobs, Arc::clone(&cancel))
        },
        &progress,
    );
    if let Some(s) = &slurm {
        // Whatever of this run is still queued or running has nobody waiting for it (Ctrl-C, a failed stage
        // that left the rest of its array): it goes.
        s.cancel_all();
        report_jobs(s);
    }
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
    if let Some(e) = &report.unsynced {
        say!(
            "error: the results are in place, but the disk did not confirm that they are stored ({e}); a power \
             failure could lose them. Hint: check the disk (free space, `dmesg`); a rerun recomputes only what is lost"
        );
    }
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

/// Slurm tasks of one run queued or running at once, unless `--max-jobs` says otherwise.
const DEFAULT_MAX_JOBS: usize = 64;

/// The folder of this run's Slurm job files, results and logs (under the run records, on the shared filesystem).
fn cluster_dir(ws: &Workspace, plan: &pipeline::Plan<'_>) -> std::path::PathBuf {
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    ws.runs_dir(&plan.output_name()).join("slurm").join(format!("{stamp}-{}", std::process::id()))
}

/// The Slurm executor when the user asked for one, checked: Slurm's commands present, paths made absolute.
fn cluster_executor(
    ws: &Workspace,
    plan: &pipeline::Plan<'_>,
    exp: &ExpArgs,
    allow_commands: bool,
    cluster: &ClusterArgs,
    cancel: &Arc<AtomicBool>,
) -> Result<Option<Arc<Slurm>>, Code> {
    if cluster.executor == Executor::Local {
        for (given, flag) in [(cluster.partition.is_some(), "--partition"), (cluster.max_jobs.is_some(), "--max-jobs")]
        {
            if given {
                say!("error: `{flag}` needs `--executor slurm`");
                return Err(Code::Invalid);
            }
        }
        return Ok(None);
    }
    let max_jobs = cluster.max_jobs.unwrap_or(DEFAULT_MAX_JOBS);
    if max_jobs == 0 {
        say!("error: `--max-jobs` must be at least 1");
        return Err(Code::Invalid);
    }
    if std::process::Command::new("sbatch").arg("--version").output().map_or(true, |o| !o.status.success()) {
        say!("error: `--executor slurm` needs Slurm's `sbatch`, and none runs here");
        say!("  = hint: run on a Slurm login node (or drop `--executor slurm` to run here)");
        return Err(Code::Invalid);
    }
    let absolute = |p: &std::path::Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    if let Err(e) = std::fs::create_dir_all(&ws.root) {
        say!("error: cannot make `{}`: {e}", ws.root.display());
        return Err(Code::Io);
    }
    let program = match std::env::current_exe() {
        Ok(p) => p,
        Err(e) => {
            say!("error: cannot tell where this lfd binary is (the jobs run it): {e}");
            return Err(Code::Io);
        }
    };
    let options = SlurmOptions {
        program,
        context: JobContext {
            experiment: absolute(&exp.experiment),
            set: exp.set.clone(),
            allow_read: exp.allow_read.iter().map(|p| absolute(p)).collect(),
            artifacts: absolute(&ws.root),
            allow_commands,
        },
        partition: cluster.partition.clone(),
        max_jobs,
        dir: absolute(&cluster_dir(ws, plan)),
        poll: std::time::Duration::from_millis(env_ms("LFD_SLURM_POLL_MS", 1000)),
        batch_window: std::time::Duration::from_millis(env_ms("LFD_SLURM_BATCH_MS", 300)),
        grace: std::time::Duration::from_millis(env_ms("LFD_SLURM_GRACE_MS", 60_000)),
    };
    // Killed as a job itself, or by a shutdown: cancel what was submitted, as on Ctrl-C.
    // A second SIGTERM ends the process at once (exit 1).
    let _ = signal_hook::flag::register_conditional_shutdown(signal_hook::consts::SIGTERM, 1, Arc::clone(cancel));
    let _ = signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(cancel));
    Ok(Some(Arc::new(Slurm::new(options, Arc::clone(cancel)))))
}

/// Milliseconds from an environment variable (tuning for tests and slow filesystems), else `default`.
fn env_ms(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Says how many jobs ran and what each cost beyond its stage's own time (queueing, start, loading the plan).
fn report_jobs(slurm: &Slurm) {
    let timings = slurm.timings();
    if timings.is_empty() {
        return;
    }
    let mut overhead: Vec<f64> = timings.iter().map(|t| (t.wall_ms - t.stage_ms).max(0.0) / 1e3).collect();
    overhead.sort_by(f64::total_cmp);
    let median = overhead[overhead.len() / 2];
    let worst = overhead[overhead.len() - 1];
    say!(
        "slurm: {} job(s) (job name `{}`); time beyond the stage's own per job: median {median:.2} s, worst {worst:.2} s; logs in {}",
        timings.len(),
        slurm.job_name(),
        slurm.dir().join("logs").display()
    );
    if let Ok(bytes) = serde_json::to_vec_pretty(&timings) {
        let _ = pipeline::fsutil::write_atomic(&slurm.dir().join("timings.json"), &bytes);
    }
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
