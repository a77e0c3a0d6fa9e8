//! The stage contract, tried with toy stage kinds defined here as a contributor would write them: a new kind is
//! one line in a registry; ports are typed and checked at load time; `ctx.par_map` shares the engine's `-j`
//! threads; memo entries and checkpoints survive SIGKILL; a 200 MB input runs in bounded memory. The toys touch
//! the filesystem only to tell the test what they did.

use pipeline::exec::{Outcome, RunOptions, Workspace, execute};
use pipeline::{Artifact, FileInput, ParamError, Port, Registry, StageContext, StageError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// A count and a sum: the toys' result.
#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct Count {
    n: u64,
    sum: u64,
}
pipeline::json_artifact!(Count, "Count", Metrics);

/// A file passed through unchanged, streamed from disk into the cache (never held whole).
struct Copied(FileInput);

impl Artifact for Copied {
    const TYPE: &'static str = "Copied";
    const EXT: &'static str = "txt";
    const CODEC: pipeline::Codec = pipeline::Codec::Bytes;
    const ROLE: pipeline::Role = pipeline::Role::Data;
    fn encode(&self, w: &mut dyn Write) -> Result<(), String> {
        let mut r = self.0.open().map_err(|e| e.message)?;
        std::io::copy(&mut r, w).map(|_| ()).map_err(|e| e.to_string())
    }
    fn decode(bytes: &[u8]) -> Result<Self, String> {
        Ok(Self(FileInput::from_bytes("copy", bytes)))
    }
    fn view(_: &[u8]) -> Option<Result<serde_json::Value, String>> {
        None
    }
}

#[derive(Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct FileParams {
    file: String,
}

/// Counts the lines of a file, streaming, and passes the file on.
struct CountLines;
impl stages::TypedStage for CountLines {
    type Params = FileParams;
    const KIND: &'static str = "count_lines";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Counts the lines of a file";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] =
        &[Port::new::<Count>("count", "lines and bytes"), Port::new::<Copied>("copy", "the file")];
    fn files(p: &FileParams) -> Vec<String> {
        vec![p.file.clone()]
    }
    fn compute(_: &FileParams, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let file = &ctx.files[0];
        let mut r = file.open()?;
        let mut buf = vec![0u8; 1 << 16];
        let (mut lines, mut bytes) = (0u64, 0u64);
        loop {
            let n = r.read(&mut buf).map_err(|e| StageError::io(e.to_string()))?;
            if n == 0 {
                break;
            }
            lines += buf[..n].split(|&b| b == b'\n').count() as u64 - 1;
            bytes += n as u64;
        }
        ctx.output("count", &Count { n: lines, sum: bytes })?;
        ctx.output("copy", &Copied(file.clone()))
    }
}

#[derive(Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct BusyParams {
    items: u64,
}

static BUSY: AtomicUsize = AtomicUsize::new(0);
static MOST_BUSY: AtomicUsize = AtomicUsize::new(0);

/// Squares numbers in parallel on the engine's pool, each taking a while, and counts busy threads.
struct Busy;
impl stages::TypedStage for Busy {
    type Params = BusyParams;
    const KIND: &'static str = "busy";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Sums squares in parallel";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Count>("sum", "sum of squares")];
    fn validate(p: &BusyParams) -> Vec<ParamError> {
        if p.items == 0 { vec![ParamError::new(&["items"], "`items` must be at least 1")] } else { Vec::new() }
    }
    fn compute(p: &BusyParams, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let items: Vec<u64> = (0..p.items).collect();
        let squares = ctx.par_map(&items, |&i| {
            let now = BUSY.fetch_add(1, Ordering::SeqCst) + 1;
            MOST_BUSY.fetch_max(now, Ordering::SeqCst);
            std::thread::sleep(Duration::from_millis(10));
            BUSY.fetch_sub(1, Ordering::SeqCst);
            i * i
        });
        ctx.output("sum", &Count { n: p.items, sum: squares.iter().sum() })
    }
}

/// Consumes a `Count` (to test wiring types).
struct Needs;
impl stages::TypedStage for Needs {
    type Params = FileParams;
    const KIND: &'static str = "needs_count";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads a count";
    const INPUTS: &'static [Port] = &[Port::new::<Count>("count", "a count")];
    const OUTPUTS: &'static [Port] = &[Port::new::<Count>("same", "the count again")];
    fn compute(_: &FileParams, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let c: Count = ctx.input("count")?;
        ctx.output("same", &c)
    }
}

#[derive(Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct StepParams {
    steps: u64,
    /// Only to make a second instance with the same memo keys.
    #[serde(default)]
    tag: u64,
}

/// Where the step toy tells the test what it did (`LFD_TOY_DIR`).
fn toy_log(line: &str) {
    if let Some(dir) = std::env::var_os("LFD_TOY_DIR") {
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(Path::new(&dir).join("log")).unwrap();
        writeln!(f, "{line}").unwrap();
    }
}

/// A long computation in steps: each step's value is memoized, and progress is checkpointed after each step.
struct Steps;
impl stages::TypedStage for Steps {
    type Params = StepParams;
    const KIND: &'static str = "steps";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Sums squares step by step, resumable";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Count>("sum", "sum of squares")];
    fn compute(p: &StepParams, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let (mut next, mut acc) = match ctx.checkpoint() {
            Some(b) if b.len() == 16 => {
                (u64::from_le_bytes(b[..8].try_into().unwrap()), u64::from_le_bytes(b[8..].try_into().unwrap()))
            }
            _ => (0, 0),
        };
        toy_log(&format!("resumed {next}"));
        while next < p.steps {
            ctx.check_cancel()?;
            let i = next;
            let v = ctx.memo(&i.to_le_bytes(), || {
                toy_log(&format!("computed {i}"));
                std::thread::sleep(Duration::from_millis(60));
                Ok((i * i).to_le_bytes().to_vec())
            })?;
            acc += u64::from_le_bytes(v[..8].try_into().unwrap());
            next += 1;
            let mut state = next.to_le_bytes().to_vec();
            state.extend_from_slice(&acc.to_le_bytes());
            ctx.save_checkpoint(&state)?;
            toy_log(&format!("step {next}"));
        }
        ctx.output("sum", &Count { n: p.steps, sum: acc })
    }
}

/// Reads its input as the wrong type.
struct Wrong;
impl stages::TypedStage for Wrong {
    type Params = FileParams;
    const KIND: &'static str = "wrong";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "Reads its input as the wrong type";
    const INPUTS: &'static [Port] = &[Port::new::<Count>("count", "a count")];
    const OUTPUTS: &'static [Port] = &[Port::new::<Count>("same", "never written")];
    fn compute(_: &FileParams, ctx: &StageContext<'_>) -> Result<(), StageError> {
        let _: Copied = ctx.input("count")?;
        Ok(())
    }
}

/// The shipped kinds plus the toys: each toy is one line here and nowhere else.
fn registry() -> Registry {
    let mut kinds = stages::all();
    kinds.push(stages::boxed::<CountLines>());
    kinds.push(stages::boxed::<Busy>());
    kinds.push(stages::boxed::<Needs>());
    kinds.push(stages::boxed::<Steps>());
    Registry::new(kinds)
}

fn write(dir: &Path, text: &str) -> std::path::PathBuf {
    let file = dir.join("exp.yaml");
    std::fs::write(&file, text).unwrap();
    file
}

fn run(registry: &Registry, file: &Path, artifacts: &Path, jobs: usize) -> pipeline::exec::Report {
    let plan = pipeline::load(file, &[], registry).unwrap_or_else(|d| panic!("{}", d.render_items()));
    let ws = Workspace::new(artifacts);
    execute(&plan, &ws, &RunOptions::new(jobs, Arc::new(AtomicBool::new(false))), &pipeline::exec::Quiet)
}

fn count(artifacts: &Path, report: &pipeline::exec::Report, stage: &str, output: usize) -> Count {
    let node = report.labels.iter().position(|l| l == stage).unwrap_or_else(|| panic!("no stage `{stage}`"));
    let Outcome::Done(d) = &report.outcomes[node] else { panic!("stage {stage}: {:?}", report.outcomes[node]) };
    let bytes = Workspace::new(artifacts).cache.object(&d.outputs[output].hash).unwrap().unwrap();
    Count::decode(&bytes).unwrap()
}

#[test]
fn a_new_stage_kind_is_one_line_and_its_ports_are_typed() {
    let registry = registry();
    assert_eq!(registry.self_test(), Vec::<String>::new());
    let schema = pipeline::spec::experiment_schema(&registry).to_string();
    assert!(schema.contains("count_lines") && schema.contains("Counts the lines of a file"));
    assert!(pipeline::spec::stage_table(&registry).contains("| `busy` | — | `sum` Count | Sums squares in parallel |"));
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a.txt"), "one\ntwo\n").unwrap();
    let file = write(
        dir.path(),
        "name: toy\nstages:\n  c:\n    kind: count_lines\n    params: { file: a.txt }\n  n:\n    kind: needs_count\n    inputs: { count: c/count }\n    params: { file: x }\n",
    );
    let report = run(&registry, &file, &dir.path().join("artifacts"), 2);
    assert_eq!(count(&dir.path().join("artifacts"), &report, "n", 0), Count { n: 2, sum: 8 });
    assert_eq!(std::fs::read(dir.path().join("artifacts/toy/c/copy.txt")).unwrap(), b"one\ntwo\n");
    // A wire of the wrong type is a load-time error naming both ends and both types.
    let file = write(
        dir.path(),
        "name: toy\nstages:\n  c:\n    kind: count_lines\n    params: { file: a.txt }\n  n:\n    kind: needs_count\n    inputs: { count: c/copy }\n    params: { file: x }\n",
    );
    let e = pipeline::load(&file, &[], &registry).err().unwrap().render_items();
    assert!(e.contains("input `count` wants `Count`, but `c/copy` is `Copied`"), "{e}");
    // A stage that reads an input as the wrong type fails, naming both types, instead of misreading bytes.
    let mut kinds = stages::all();
    kinds.extend([stages::boxed::<CountLines>(), stages::boxed::<Wrong>()]);
    let with_wrong = Registry::new(kinds);
    let file = write(
        dir.path(),
        "name: toy\nstages:\n  c:\n    kind: count_lines\n    params: { file: a.txt }\n  w:\n    kind: wrong\n    inputs: { count: c/count }\n    params: { file: x }\n",
    );
    let report = run(&with_wrong, &file, &dir.path().join("artifacts"), 1);
    let w = report.labels.iter().position(|l| l == "w").unwrap();
    let Outcome::Failed(e) = &report.outcomes[w] else { panic!("{:?}", report.outcomes[w]) };
    assert!(e.message.contains("reads input `count` as Copied, the port is Count"), "{}", e.message);
}

#[test]
fn parallel_work_inside_stages_shares_the_j_threads_and_gives_the_same_result() {
    let registry = registry();
    let dir = tempfile::tempdir().unwrap();
    let file = write(
        dir.path(),
        "name: busy\nstages:\n  a:\n    kind: busy\n    params: { items: 24 }\n  b:\n    kind: busy\n    params: { items: 25 }\n",
    );
    let want = |n: u64| Count { n, sum: (0..n).map(|i| i * i).sum() };
    for jobs in [2, 1, 4] {
        let artifacts = dir.path().join(format!("artifacts-{jobs}"));
        MOST_BUSY.store(0, Ordering::SeqCst);
        let report = run(&registry, &file, &artifacts, jobs);
        let most = MOST_BUSY.load(Ordering::SeqCst);
        assert!(most <= jobs, "-j {jobs}: {most} threads were busy at once");
        assert!(most >= jobs.min(2), "-j {jobs}: only {most} busy at once; the stages did not use their share");
        assert_eq!(count(&artifacts, &report, "a", 0), want(24), "-j {jobs}");
        assert_eq!(count(&artifacts, &report, "b", 0), want(25), "-j {jobs}");
    }
}

const STEPS: &str = "name: steps\nstages:\n  s:\n    kind: steps\n    params: { steps: 12 }\n";

/// Run by [`memo_and_checkpoint_survive_sigkill`] in a child process, which it kills.
#[test]
fn child_runs_the_steps_experiment() {
    let Some(dir) = std::env::var_os("LFD_TOY_DIR") else { return };
    let dir = Path::new(&dir);
    run(&registry(), &dir.join("exp.yaml"), &dir.join("artifacts"), 2);
}

fn log(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("log")).unwrap_or_default().lines().map(str::to_owned).collect()
}

#[test]
fn memo_and_checkpoint_survive_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), STEPS);
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["child_runs_the_steps_experiment", "--exact", "--nocapture", "--test-threads=1"])
        .env("LFD_TOY_DIR", dir.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !log(dir.path()).iter().any(|l| l == "step 5") {
        assert!(started.elapsed() < Duration::from_secs(60), "the child never reached step 5: {:?}", log(dir.path()));
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = log(dir.path());
    let done_steps = before.iter().filter(|l| l.starts_with("step ")).count() as u64;
    assert!((5..12).contains(&done_steps), "{before:?}");

    // The toy logs through `LFD_TOY_DIR`, which only child processes have: rerun in one.
    let rerun = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["child_runs_the_steps_experiment", "--exact", "--nocapture", "--test-threads=1"])
        .env("LFD_TOY_DIR", dir.path())
        .output()
        .unwrap();
    assert!(rerun.status.success(), "{}", String::from_utf8_lossy(&rerun.stderr));
    let after = log(dir.path());
    let new: Vec<&String> = after[before.len()..].iter().collect();
    // The rerun resumed from the last checkpoint (the kill may have come after a step's memo was stored and before
    // its checkpoint), and computed nothing that the killed run had finished.
    let resumed: u64 = new[0].strip_prefix("resumed ").unwrap().parse().unwrap();
    assert!(resumed + 1 >= done_steps && resumed > 0, "resumed at {resumed} after {done_steps} steps: {new:?}");
    for i in 0..resumed {
        assert!(!new.contains(&&format!("computed {i}")), "step {i} was recomputed: {new:?}");
    }
    assert_eq!(new.last().map(|l| l.as_str()), Some("step 12"));
    let report = run(&registry(), &file, &dir.path().join("artifacts"), 1);
    assert_eq!(
        count(&dir.path().join("artifacts"), &report, "s", 0),
        Count { n: 12, sum: (0..12u64).map(|i| i * i).sum() }
    );
    // The checkpoint is gone once the outputs are stored; the memo entries stay: another instance with the
    // same steps computes nothing.
    let stored = pipeline::cache::Cache::new(dir.path().join("artifacts/.cache")).scan().unwrap().stored.len();
    assert_eq!(stored, 12, "12 memo entries and no checkpoint");
    write(dir.path(), &STEPS.replace("steps: 12", "steps: 12, tag: 1"));
    let memo = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["child_runs_the_steps_experiment", "--exact", "--nocapture", "--test-threads=1"])
        .env("LFD_TOY_DIR", dir.path())
        .output()
        .unwrap();
    assert!(memo.status.success());
    let last = log(dir.path());
    assert_eq!(&last[after.len()..][..1], ["resumed 0"]);
    assert!(!last[after.len()..].iter().any(|l| l.starts_with("computed")), "{:?}", &last[after.len()..]);
    // Memo entries are recomputable: `gc` takes them (and only cache-shaped files).
    let garbage = pipeline::session::garbage(&Workspace::new(dir.path().join("artifacts"))).unwrap();
    let store = dir.path().join("artifacts/.cache/store");
    assert_eq!(garbage.doomed.iter().filter(|p| p.starts_with(&store)).count(), 12);
    assert_eq!(garbage.foreign, 0);
}

/// Run by [`a_200_mb_input_runs_in_bounded_memory`] in a fresh process: prints its peak resident memory.
#[test]
fn child_counts_a_big_file() {
    let Some(dir) = std::env::var_os("LFD_BIG_DIR") else { return };
    let dir = Path::new(&dir);
    let report = run(&registry(), &dir.join("exp.yaml"), &dir.join("artifacts"), 2);
    let c = count(&dir.join("artifacts"), &report, "c", 0);
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let peak = status.lines().find_map(|l| l.strip_prefix("VmHWM:")).unwrap().trim().to_owned();
    println!("lines={} bytes={} peak={peak}", c.n, c.sum);
}

#[test]
fn a_200_mb_input_runs_in_bounded_memory() {
    const LINE: &[u8] = b"0.1234567890,0.2345678901,0.3456789012,0.4567890123,0.5678901234,0.67890\n";
    const BYTES: usize = 200 << 20;
    let dir = tempfile::tempdir().unwrap();
    {
        let mut f = std::io::BufWriter::new(std::fs::File::create(dir.path().join("big.txt")).unwrap());
        let block: Vec<u8> = LINE.iter().copied().cycle().take(LINE.len() * 1024).collect();
        let mut written = 0;
        while written < BYTES {
            f.write_all(&block).unwrap();
            written += block.len();
        }
    }
    let size = std::fs::metadata(dir.path().join("big.txt")).unwrap().len();
    write(dir.path(), "name: big\nstages:\n  c:\n    kind: count_lines\n    params: { file: big.txt }\n");
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["child_counts_a_big_file", "--exact", "--nocapture", "--test-threads=1"])
        .env("LFD_BIG_DIR", dir.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let line = text.lines().find_map(|l| l.find("lines=").map(|i| &l[i..])).unwrap();
    assert!(line.contains(&format!("bytes={size} ")), "{line}");
    let peak_kib: u64 = line.split("peak=").nth(1).unwrap().trim_end_matches(" kB").trim().parse().unwrap();
    eprintln!("{} MB input: peak resident memory {} MiB", size >> 20, peak_kib >> 10);
    assert!(peak_kib < 64 << 10, "peak {peak_kib} KiB for a {size}-byte input: memory grows with the input");
    // The published copy is the cache's blob itself (a hard link), not a second copy.
    let published = std::fs::metadata(dir.path().join("artifacts/big/c/copy.txt")).unwrap();
    assert_eq!(published.len(), size);
    assert!(
        std::os::unix::fs::MetadataExt::nlink(&published) >= 2,
        "published outputs are hard links to the cache's blobs"
    );
}
