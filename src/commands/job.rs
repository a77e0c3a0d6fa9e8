//! `lfd job FILE [INDEX]`: what a Slurm job of `lfd run --executor slurm` runs. Serves one task of a job file
//! (compute and store an instance, or serve one request of a farming stage) on the shared cache, and writes how
//! it ended beside the job file, atomically, for the driver.

use crate::cli::Code;
use pipeline::Registry;
use pipeline::exec::{RunOptions, TaskResult, TaskStatus, Workspace, serve_task};
use pipeline::slurm::{JobFile, result_path};
use pipeline::stage::{ErrorKind, Reporter, StageError};
use std::path::Path;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Progress lines in the job's log, at most one every few seconds.
struct LogLines {
    last: Mutex<Option<Instant>>,
}

impl Reporter for LogLines {
    fn progress(&self, fraction: f64, message: &str) {
        let Ok(mut last) = self.last.lock() else { return };
        if last.is_some_and(|t| t.elapsed() < Duration::from_secs(5)) {
            return;
        }
        *last = Some(Instant::now());
        out!("{:5.1} % {message}", fraction * 100.0);
    }
    fn warn(&self, message: &str) {
        out!("warning: {message}");
    }
}

pub fn run(registry: &Registry, file: &Path, index: Option<usize>) -> anyhow::Result<Code> {
    let started = Instant::now();
    let Some(index) = index.or_else(|| std::env::var("SLURM_ARRAY_TASK_ID").ok().and_then(|v| v.parse().ok())) else {
        say!("error: no task index (give one, or run inside a Slurm job array)");
        return Ok(Code::Invalid);
    };
    let job: JobFile = match std::fs::read(file)
        .map_err(|e| e.to_string())
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("not a job file: {e}")))
    {
        Ok(j) => j,
        Err(e) => {
            say!("error: `{}`: {e}", file.display());
            return Ok(Code::Invalid);
        }
    };
    let Some(task) = job.tasks.get(index) else {
        say!("error: `{}` has {} task(s), not {}", file.display(), job.tasks.len(), index + 1);
        return Ok(Code::Invalid);
    };
    // scancel and the time limit send SIGTERM to every process of the job, Ctrl-C (by hand) SIGINT: stop at the
    // stage's next check, and say so in the result.
    let cancel = Arc::new(AtomicBool::new(false));
    let _ = signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&cancel));
    let _ = signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&cancel));
    let result_file = result_path(file, index);
    let finish = |result: &TaskResult| -> anyhow::Result<Code> {
        pipeline::fsutil::write_atomic(&result_file, &serde_json::to_vec_pretty(result)?)?;
        let status = serde_json::to_value(result.status)?;
        let message = if result.message.is_empty() { String::new() } else { format!(": {}", result.message) };
        out!("{}: {}{message}", task.label, status.as_str().unwrap_or_default());
        Ok(match (result.status, result.kind) {
            (TaskStatus::Done, _) => Code::Ok,
            (TaskStatus::Cancelled, _) => Code::Interrupted,
            (_, Some(ErrorKind::Invalid)) => Code::Invalid,
            (_, Some(ErrorKind::Io)) => Code::Io,
            _ => Code::Failed,
        })
    };
    out!("lfd job: {} (task {index} of `{}`, key {})", task.label, file.display(), task.key.short());
    let plan = match pipeline::load_with(&job.context.experiment, &job.context.set, registry, &job.context.allow_read) {
        Ok(p) => p,
        Err(diags) => {
            return finish(&TaskResult::failed(&StageError::invalid(format!(
                "the experiment no longer loads:\n{diags}"
            ))));
        }
    };
    let ws = Workspace::new(&job.context.artifacts);
    let threads = std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(task.resources.cores as usize)
        .max(1);
    let options = RunOptions { allow_commands: job.context.allow_commands, ..RunOptions::new(threads, cancel) };
    let reporter = LogLines { last: Mutex::new(None) };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let mut result = pool.install(|| serve_task(&plan, &ws, &options, task, &reporter));
    // A task that heard the signal before its result was written reports the stop, whatever it came back with: a
    // job cancelled mid-run fails its run (what a done task stored is complete and stays in the cache). A fitness
    // program may die of the signal a moment before this process hears of it, so a failure waits a moment first.
    if !matches!(result.status, TaskStatus::Done | TaskStatus::Cancelled) {
        std::thread::sleep(Duration::from_millis(500));
    }
    if result.status != TaskStatus::Cancelled && options.cancel.load(Ordering::SeqCst) {
        result = TaskResult::bare(TaskStatus::Cancelled);
    }
    // Stopped at (about) the time limit: that is the limit, not a person.
    let limit = Duration::from_secs(task.resources.time_minutes.max(1) * 60);
    if result.status == TaskStatus::Cancelled && started.elapsed() + Duration::from_secs(15) >= limit {
        result = TaskResult::failed(
            &StageError::new(format!("stopped at its time limit of {} min", task.resources.time_minutes.max(1)))
                .with_hint("raise the stage's `resources: { time: … }`"),
        );
    }
    finish(&result)
}
