//! `lfd run --executor slurm`: the instances that miss the cache run as Slurm jobs, each an `lfd job` process
//! that rebuilds its instance from the experiment and the shared cache, computes it and stores it there.
//!
//! The driver waits on finished jobs itself rather than chaining them with `--dependency=afterok`: whether an
//! instance runs at all is decided by its cache key, which depends on its upstream outputs' hashes, known only once
//! they exist. Jobs submitted with dependencies would have to be submitted for every instance up front, cache hits
//! included, and could not skip the ones an upstream result turns into hits. Ready instances of one stage (the
//! variants of a sweep) that become ready together are submitted as one job array.
//!
//! A job reports how it ended in a result file written atomically beside its job file; the driver polls for it
//! and asks `squeue` (one call at a time, at most once per poll interval) whether the job is still alive, so a job
//! that was killed, or that Slurm will never start, is reported with its id and log instead of waited on forever.
//! `--max-jobs` bounds the tasks of a run that are queued or running at once, over all its arrays.

use crate::exec::{Remote, RemoteTask, TaskResult, TaskStatus};
use crate::hash::bytes_to_hex;
use crate::stage::{Farm, Reporter, Resources, StageError};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// What every job of a run needs to rebuild the plan: the experiment as the driver loaded it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobContext {
    /// Absolute paths: jobs may start in another folder.
    pub experiment: PathBuf,
    pub set: Vec<String>,
    pub allow_read: Vec<PathBuf>,
    pub artifacts: PathBuf,
    pub allow_commands: bool,
}

/// A job file: the context and the tasks of one job array, task `i` served by array index `i`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobFile {
    pub context: JobContext,
    pub tasks: Vec<RemoteTask>,
}

/// Where a job array's task `index` writes how it ended.
pub fn result_path(job_file: &Path, index: usize) -> PathBuf {
    let stem = job_file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    job_file.with_file_name(format!("{stem}.{index}.result.json"))
}

/// How the driver talks to the cluster.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// The `lfd` binary the jobs start (on a filesystem every node sees).
    pub program: PathBuf,
    pub context: JobContext,
    pub partition: Option<String>,
    /// At most this many tasks queued or running at once, over all arrays of the run.
    pub max_jobs: usize,
    /// The folder for job files, results and logs (shared with the nodes).
    pub dir: PathBuf,
    /// How often `squeue` is asked and results looked for.
    pub poll: Duration,
    /// How long a ready instance waits for others of its stage to join its job array (again while more join).
    pub batch_window: Duration,
    /// How long a task that left the queue may take to show its result (a network filesystem's caching).
    pub grace: Duration,
}

/// Slurm refuses arrays larger than its `MaxArraySize` (1001 by default).
const MAX_ARRAY: usize = 1000;

/// Job states after which a task runs no more.
const ENDED: &[&str] = &["CD", "F", "TO", "OOM", "CA", "NF", "PR", "BF", "DL"];

/// Reasons a pending job waits for something that will not come without a person changing the request.
const NEVER_STARTS: &[&str] = &[
    "PartitionTimeLimit",
    "PartitionNodeLimit",
    "PartitionConfig",
    "JobHeldAdmin",
    "QOSMaxWallDurationPerJobLimit",
    "AssocMaxWallDurationPerJobLimit",
    "QOSMaxCpuPerJobLimit",
    "QOSMaxMemoryPerJob",
    "InvalidQOS",
    "InvalidAccount",
    "BadConstraints",
    "DependencyNeverSatisfied",
];

/// The Slurm executor. One per run.
pub struct Slurm {
    options: SlurmOptions,
    cancel: Arc<AtomicBool>,
    /// The name every job of this run carries, so that Ctrl-C cancels exactly them (`scancel --name`).
    job_name: String,
    arrays: AtomicU64,
    tickets: AtomicU64,
    state: Mutex<State>,
    changed: Condvar,
    /// Free task slots of `--max-jobs`.
    slots: Mutex<usize>,
    slot_freed: Condvar,
    /// Job times measured by the driver, for the per-job overhead in `docs/slurm.md`.
    stats: Mutex<Vec<JobTiming>>,
}

/// How long one task took, seen from the driver and from the job.
#[derive(Clone, Debug, Serialize)]
pub struct JobTiming {
    pub job: String,
    pub label: String,
    /// From submission to the result file, as the driver saw it.
    pub wall_ms: f64,
    /// The stage's own time, as the job measured it.
    pub stage_ms: f64,
}

#[derive(Default)]
struct State {
    /// Instances waiting to be submitted, by ticket.
    pending: BTreeMap<u64, RemoteTask>,
    /// Submitted tasks: ticket → where to look.
    placed: BTreeMap<u64, Result<Placed, StageError>>,
    /// `squeue`'s last answer: task id (`JOB_INDEX`) → state letters and reason.
    queue: BTreeMap<String, (String, String)>,
    /// When the query behind `queue` started, and how many answers there have been.
    asked: Option<Instant>,
    answers: u64,
    /// A query is running (one at a time), and when the last one started.
    querying: bool,
    tried: Option<Instant>,
    squeue_failing_since: Option<Instant>,
    /// Arrays submitted and not known to be over.
    arrays: BTreeSet<String>,
}

#[derive(Clone, Debug)]
struct Placed {
    array: String,
    index: usize,
    result: PathBuf,
    log: PathBuf,
    submitted: Instant,
}

impl Placed {
    fn task_id(&self) -> String {
        format!("{}_{}", self.array, self.index)
    }
}

/// Gives back task slots when dropped.
struct Slots<'a> {
    slurm: &'a Slurm,
    n: usize,
}

impl Drop for Slots<'_> {
    fn drop(&mut self) {
        let mut free = self.slurm.slots.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *free += self.n;
        self.slurm.slot_freed.notify_all();
    }
}

impl Slurm {
    pub fn new(options: SlurmOptions, cancel: Arc<AtomicBool>) -> Self {
        let job_name = format!("lfd-{}-{}", crate::fsutil::host_token(), std::process::id());
        let slots = options.max_jobs.max(1);
        Self {
            options,
            cancel,
            job_name,
            arrays: AtomicU64::new(0),
            tickets: AtomicU64::new(0),
            state: Mutex::new(State::default()),
            changed: Condvar::new(),
            slots: Mutex::new(slots),
            slot_freed: Condvar::new(),
            stats: Mutex::new(Vec::new()),
        }
    }

    /// The folder of job files, results and logs.
    pub fn dir(&self) -> &Path {
        &self.options.dir
    }

    /// The Slurm job name of this run's jobs.
    pub fn job_name(&self) -> &str {
        &self.job_name
    }

    /// What each finished task took.
    pub fn timings(&self) -> Vec<JobTiming> {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Cancels every job of this run that is still queued or running.
    pub fn cancel_all(&self) {
        let _ = Command::new("scancel").arg(format!("--name={}", self.job_name)).output();
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Takes `n` task slots (at most `--max-jobs`), waiting for them; `None` when the run is cancelled meanwhile.
    fn take_slots(&self, n: usize) -> Option<Slots<'_>> {
        let n = n.min(self.options.max_jobs.max(1));
        let mut free = self.slots.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        while *free < n {
            if self.cancelled() {
                return None;
            }
            free = self
                .slot_freed
                .wait_timeout(free, Duration::from_millis(200))
                .map_or_else(|e| e.into_inner().0, |g| g.0);
        }
        *free -= n;
        Some(Slots { slurm: self, n })
    }

    /// Writes the job file and script of one array and submits it; returns the array's job id and job file.
    fn submit(&self, tasks: &[RemoteTask], resources: Resources, what: &str) -> Result<(String, PathBuf), StageError> {
        let n = self.arrays.fetch_add(1, Ordering::Relaxed);
        let dir = &self.options.dir;
        let logs = dir.join("logs");
        std::fs::create_dir_all(&logs)
            .map_err(|e| StageError::write(format!("cannot make `{}`: {e}", logs.display()), &e))?;
        let job_file = dir.join(format!("array-{n}.json"));
        let file = JobFile { context: self.options.context.clone(), tasks: tasks.to_vec() };
        let bytes =
            serde_json::to_vec_pretty(&file).map_err(|e| StageError::new(format!("cannot encode a job: {e}")))?;
        crate::fsutil::write_atomic(&job_file, &bytes)
            .map_err(|e| StageError::write(format!("cannot write `{}`: {e}", job_file.display()), &e))?;
        let script = dir.join(format!("array-{n}.sh"));
        let text = format!(
            "#!/bin/sh\n# {what}\nexec {} job {} \"$SLURM_ARRAY_TASK_ID\"\n",
            shell_quote(&self.options.program.to_string_lossy()),
            shell_quote(&job_file.to_string_lossy())
        );
        crate::fsutil::write_atomic(&script, text.as_bytes())
            .map_err(|e| StageError::write(format!("cannot write `{}`: {e}", script.display()), &e))?;
        // Slurm expands `%` in `--output`: a folder name holding one must say `%%`.
        let log_pattern = format!("{}/%A_%a.log", logs.to_string_lossy().replace('%', "%%"));
        let mut cmd = Command::new("sbatch");
        cmd.arg("--parsable")
            .arg(format!("--job-name={}", self.job_name))
            .arg(format!("--array=0-{}%{}", tasks.len() - 1, self.options.max_jobs.clamp(1, MAX_ARRAY)))
            .arg(format!("--cpus-per-task={}", resources.cores))
            .arg(format!("--mem={}M", resources.memory_mb))
            .arg(format!("--time={}", resources.time_minutes.max(1)))
            .arg(format!("--output={log_pattern}"))
            .arg("--open-mode=append");
        if let Ok(cwd) = std::env::current_dir() {
            cmd.arg(format!("--chdir={}", cwd.display()));
        }
        if let Some(p) = &self.options.partition {
            cmd.arg(format!("--partition={p}"));
        }
        cmd.arg(&script);
        let out = cmd.output().map_err(|e| {
            StageError::invalid(format!("cannot start `sbatch`: {e}"))
                .with_hint("`--executor slurm` needs Slurm's commands (sbatch, squeue, scancel) on the PATH")
        })?;
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr).trim().to_owned();
            return Err(StageError::invalid(format!("sbatch refused the job ({what}): {err}")).with_hint(
                "check `--partition` and the stage's `resources:` (cores, memory, time) against what the cluster offers",
            ));
        }
        // `--parsable` prints `JOBID` or `JOBID;CLUSTER`.
        let text = String::from_utf8_lossy(&out.stdout);
        let id = text.trim().split(';').next().unwrap_or_default().to_owned();
        if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
            return Err(StageError::new(format!("sbatch gave no job id (it said `{}`)", text.trim())));
        }
        self.lock().arrays.insert(id.clone());
        Ok((id, job_file))
    }

    /// Asks `squeue` about this run's arrays, unless a query is running or the last one is younger than the
    /// poll interval.
    fn refresh(&self) -> Result<(), StageError> {
        let (arrays, started) = {
            let mut st = self.lock();
            if st.querying || st.tried.is_some_and(|t| t.elapsed() < self.options.poll) || st.arrays.is_empty() {
                return Ok(());
            }
            st.querying = true;
            let now = Instant::now();
            st.tried = Some(now);
            (st.arrays.iter().cloned().collect::<Vec<_>>(), now)
        };
        let out = Command::new("squeue")
            .args(["-h", "-r", "-o", "%i %t %r"])
            .arg(format!("--jobs={}", arrays.join(",")))
            .output();
        let mut st = self.lock();
        st.querying = false;
        let answer = match out {
            Ok(o) if o.status.success() => Some(String::from_utf8_lossy(&o.stdout).into_owned()),
            // A job id Slurm has already forgotten makes squeue fail; that means none of them is alive.
            Ok(o) if String::from_utf8_lossy(&o.stderr).contains("Invalid job id") => Some(String::new()),
            _ => None,
        };
        let Some(text) = answer else {
            let since = *st.squeue_failing_since.get_or_insert(started);
            if since.elapsed() > Duration::from_secs(120) {
                return Err(StageError::io("`squeue` has failed for two minutes; cannot follow the jobs")
                    .with_hint("is the Slurm controller up? the jobs may still be running (`squeue`)"));
            }
            return Ok(());
        };
        st.squeue_failing_since = None;
        // Only the arrays asked about are known: one submitted while squeue ran is not in this answer.
        let asked: BTreeSet<&str> = arrays.iter().map(String::as_str).collect();
        st.queue.retain(|task, _| !asked.contains(task.split('_').next().unwrap_or_default()));
        let mut alive_arrays = BTreeSet::new();
        for line in text.lines() {
            let mut parts = line.split_whitespace();
            let (Some(id), Some(state)) = (parts.next(), parts.next()) else { continue };
            let reason = parts.collect::<Vec<_>>().join(" ");
            if !ENDED.contains(&state) {
                alive_arrays.insert(id.split('_').next().unwrap_or_default().to_owned());
            }
            st.queue.insert(id.to_owned(), (state.to_owned(), reason));
        }
        st.arrays.retain(|a| !asked.contains(a.as_str()) || alive_arrays.contains(a));
        st.asked = Some(started);
        st.answers += 1;
        self.changed.notify_all();
        Ok(())
    }

    /// Waits for one placed task to end: its result, or an error naming the job and its log.
    fn wait(&self, placed: &Placed, label: &str, reporter: Option<&dyn Reporter>) -> Result<TaskResult, StageError> {
        let mut shown_running = false;
        let mut seen = 0;
        // Since when the task has been out of the queue (or in an end state), and the last state seen.
        let mut gone: Option<(Instant, Option<String>)> = None;
        loop {
            if let Some(r) = read_result(&placed.result) {
                return self.finished(placed, label, r);
            }
            if self.cancelled() {
                let _ = Command::new("scancel").arg(placed.task_id()).output();
                return Ok(TaskResult::bare(TaskStatus::Cancelled));
            }
            self.refresh()?;
            let (entry, answers, fresh) = {
                let st = self.lock();
                (st.queue.get(&placed.task_id()).cloned(), st.answers, st.asked.is_some_and(|t| t > placed.submitted))
            };
            // Judge only answers to queries that started after the submission, each once.
            if fresh && answers != seen {
                seen = answers;
                match entry {
                    Some((state, reason)) if !ENDED.contains(&state.as_str()) => {
                        gone = None;
                        if state == "PD" && NEVER_STARTS.contains(&reason.as_str()) {
                            let _ = Command::new("scancel").arg(placed.task_id()).output();
                            return Err(StageError::invalid(format!(
                                "Slurm will not start job {}: {reason}",
                                placed.task_id()
                            ))
                            .with_hint("lower the stage's `resources:` or pick another `--partition`"));
                        }
                        if state == "R" && !shown_running {
                            shown_running = true;
                            if let Some(r) = reporter {
                                r.progress(0.0, &format!("running as job {}", placed.task_id()));
                            }
                        }
                    }
                    other => {
                        let state = other.map(|(s, _)| s);
                        match &mut gone {
                            Some((_, last)) => *last = state.or(last.take()),
                            None => gone = Some((Instant::now(), state)),
                        }
                    }
                }
            }
            if let Some((since, state)) = &gone
                && since.elapsed() >= self.options.grace
            {
                // Listing the folder makes a network filesystem look again.
                let _ = placed.result.parent().map(std::fs::read_dir);
                if let Some(r) = read_result(&placed.result) {
                    return self.finished(placed, label, r);
                }
                let why = match state.as_deref() {
                    Some("TO") => "it ran out of its time limit (raise the stage's `resources.time`)",
                    Some("OOM") => "it ran out of memory (raise the stage's `resources.memory`)",
                    Some("NF") => "its node failed",
                    Some("CA") => "it was cancelled",
                    Some("PR") => "it was preempted",
                    _ => "killed, or out of time or memory?",
                };
                return Err(StageError::new(format!(
                    "job {} ended without a result ({why}); log: {}{}",
                    placed.task_id(),
                    placed.log.display(),
                    log_tail(&placed.log)
                ))
                .with_hint("the log says why; what finished is in the cache, so a rerun redoes only the rest"));
            }
            let guard = self.lock();
            let _ = self.changed.wait_timeout(guard, self.options.poll / 2);
        }
    }

    /// A task's result as the stage sees it: failures name the job and its log; a cancel this run did not ask
    /// for is an error.
    fn finished(&self, placed: &Placed, label: &str, mut r: TaskResult) -> Result<TaskResult, StageError> {
        match r.status {
            TaskStatus::Cancelled if !self.cancelled() => {
                return Err(StageError::new(format!(
                    "Slurm job {} was cancelled outside this run (scancel, or preemption); log {}",
                    placed.task_id(),
                    placed.log.display()
                ))
                .with_hint("run again: what finished is in the cache"));
            }
            TaskStatus::Done | TaskStatus::Cancelled => {}
            TaskStatus::Failed | TaskStatus::CheckFailed | TaskStatus::TimedOut => {
                r.message = format!("{} (Slurm job {}, log {})", r.message, placed.task_id(), placed.log.display());
            }
        }
        if let Ok(mut s) = self.stats.lock() {
            s.push(JobTiming {
                job: placed.task_id(),
                label: label.to_owned(),
                wall_ms: placed.submitted.elapsed().as_secs_f64() * 1e3,
                stage_ms: r.duration_ms,
            });
        }
        Ok(r)
    }
}

fn read_result(path: &Path) -> Option<TaskResult> {
    let bytes = std::fs::read(path).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// The last lines of a job's log, indented, for an error message.
fn log_tail(log: &Path) -> String {
    let Ok(text) = std::fs::read_to_string(log) else { return String::new() };
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = &lines[lines.len().saturating_sub(5)..];
    if tail.is_empty() { String::new() } else { format!("\n    {}", tail.join("\n    ")) }
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

impl Remote for Slurm {
    fn compute(&self, task: &RemoteTask, reporter: &dyn Reporter) -> Result<TaskResult, StageError> {
        let Some(_slot) = self.take_slots(1) else { return Ok(TaskResult::bare(TaskStatus::Cancelled)) };
        let ticket = self.tickets.fetch_add(1, Ordering::Relaxed);
        let joins = |t: &RemoteTask| t.stage_id == task.stage_id && t.resources == task.resources;
        let mut waiting = {
            let mut st = self.lock();
            st.pending.insert(ticket, task.clone());
            st.pending.values().filter(|t| joins(t)).count()
        };
        // Let the other variants of this stage that are ready now join the same array: wait while more join.
        for _ in 0..10 {
            std::thread::sleep(self.options.batch_window);
            let now = self.lock().pending.values().filter(|t| joins(t)).count();
            if now == waiting {
                break;
            }
            waiting = now;
        }
        let batch: Vec<(u64, RemoteTask)> = {
            let mut st = self.lock();
            if st.pending.contains_key(&ticket) {
                // This ticket first: an array is at most MAX_ARRAY tasks, and the caller's own must be among them.
                let others = st.pending.iter().filter(|&(&k, t)| k != ticket && joins(t)).map(|(&k, _)| k);
                let mine: Vec<u64> = std::iter::once(ticket).chain(others).take(MAX_ARRAY).collect();
                let mut batch: Vec<(u64, RemoteTask)> =
                    mine.into_iter().filter_map(|k| st.pending.remove(&k).map(|t| (k, t))).collect();
                batch.sort_by_key(|(k, _)| *k);
                batch
            } else {
                Vec::new()
            }
        };
        if !batch.is_empty() {
            let tasks: Vec<RemoteTask> = batch.iter().map(|(_, t)| t.clone()).collect();
            let what = format!("stage `{}`, {} instance(s)", task.stage_id, tasks.len());
            let submitted = self.submit(&tasks, task.resources, &what);
            let at = Instant::now();
            let mut st = self.lock();
            for (index, (k, _)) in batch.iter().enumerate() {
                let placed = submitted.clone().map(|(array, job_file)| Placed {
                    log: self.options.dir.join("logs").join(format!("{array}_{index}.log")),
                    result: result_path(&job_file, index),
                    array,
                    index,
                    submitted: at,
                });
                st.placed.insert(*k, placed);
            }
            self.changed.notify_all();
        }
        // Wait until this ticket has been placed (by this thread or the one that took it into its array).
        let placed = {
            let mut st = self.lock();
            loop {
                if let Some(p) = st.placed.remove(&ticket) {
                    break p;
                }
                // Cancelled before any thread submitted it: it never will be.
                if self.cancelled() && st.pending.remove(&ticket).is_some() {
                    return Ok(TaskResult::bare(TaskStatus::Cancelled));
                }
                st = self
                    .changed
                    .wait_timeout(st, Duration::from_millis(100))
                    .map_or_else(|e| e.into_inner().0, |g| g.0);
            }
        }?;
        reporter.progress(0.0, &format!("queued as job {}", placed.task_id()));
        self.wait(&placed, &task.label, Some(reporter))
    }

    fn farm<'a>(&'a self, task: &RemoteTask) -> Box<dyn Farm + 'a> {
        Box::new(SlurmFarm { slurm: self, task: task.clone() })
    }

    fn grace(&self) -> Duration {
        self.options.grace
    }
}

/// One farming instance's requests as job arrays (of at most `--max-jobs` tasks each, one after the other).
struct SlurmFarm<'a> {
    slurm: &'a Slurm,
    task: RemoteTask,
}

impl Farm for SlurmFarm<'_> {
    fn run(&self, requests: &[Vec<u8>]) -> Result<Vec<Option<String>>, StageError> {
        let mut failures = Vec::with_capacity(requests.len());
        for chunk in requests.chunks(self.slurm.options.max_jobs.clamp(1, MAX_ARRAY)) {
            let Some(_slots) = self.slurm.take_slots(chunk.len()) else { return Err(StageError::cancelled()) };
            let tasks: Vec<RemoteTask> =
                chunk.iter().map(|r| RemoteTask { request: Some(bytes_to_hex(r)), ..self.task.clone() }).collect();
            let what = format!("stage `{}`, {} request(s)", self.task.stage_id, tasks.len());
            let (array, job_file) = self.slurm.submit(&tasks, self.task.resources, &what)?;
            let at = Instant::now();
            let waited = (0..tasks.len()).try_for_each(|index| {
                let placed = Placed {
                    log: self.slurm.options.dir.join("logs").join(format!("{array}_{index}.log")),
                    result: result_path(&job_file, index),
                    array: array.clone(),
                    index,
                    submitted: at,
                };
                let label = format!("{} (request {index})", self.task.label);
                // A candidate that failed in its job (the simulation or program said no) fails here the same
                // way; a job that did not finish fails the stage rather than move the work onto this machine.
                failures.push(match self.slurm.wait(&placed, &label, None)? {
                    r if r.status == TaskStatus::Done => None,
                    r if r.status == TaskStatus::Cancelled => return Err(StageError::cancelled()),
                    r if r.status == TaskStatus::Failed && r.kind == Some(crate::stage::ErrorKind::Compute) => {
                        Some(r.message)
                    }
                    r => return Err(r.error()),
                });
                Ok(())
            });
            if let Err(e) = waited {
                // Nobody waits for the rest of this array any more.
                let _ = Command::new("scancel").arg(&array).output();
                return Err(e);
            }
        }
        Ok(failures)
    }
}
