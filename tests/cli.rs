//! End-to-end tests of the `lfd` binary on temporary folders: stdout, stderr and exit codes, cache behaviour,
//! crash safety under SIGKILL, and concurrent runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const EXPERIMENT: &str = "\
name: demo
seed: 5
params:
  samples: 60
stages:
  demos:
    kind: load_demos
    params: { files: data/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: \"${params.samples}\", method: dtw, band: 20 }
  resampled:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: \"${params.samples}\", method: resample }
";

/// A temp folder with `exp.yaml`, `data/` (the shipped 3-demo mouse set) and room for `artifacts/`.
fn project() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.yaml"), EXPERIMENT).unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    for entry in std::fs::read_dir("experiments/data/mouse-3").unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, dir.path().join("data").join(p.file_name().unwrap())).unwrap();
    }
    dir
}

fn lfd(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lfd")).args(args).current_dir(dir).env_remove("LFD_ARTIFACTS").output().unwrap()
}

fn stderr(o: &Output) -> String {
    normalize(&String::from_utf8_lossy(&o.stderr))
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Replaces timings like `(12.3 ms)` and `in 4.5 ms` with `TIME` so output can be snapshotted.
fn normalize(text: &str) -> String {
    let mut out = String::new();
    for line in text.lines() {
        let mut l = line.to_owned();
        for unit in [" ms", " µs", " s"] {
            let mut from = 0;
            while let Some(found) = l[from..].find(unit) {
                let end = from + found;
                let after = l[end + unit.len()..].chars().next();
                if after.is_some_and(char::is_alphanumeric) {
                    from = end + unit.len();
                    continue;
                }
                let start = l[..end].rfind(|c: char| !(c.is_ascii_digit() || c == '.')).map_or(0, |i| i + 1);
                if start == end {
                    from = end + unit.len();
                    continue;
                }
                l.replace_range(start..end + unit.len(), "TIME");
                from = start + 4;
            }
        }
        out.push_str(&l);
        out.push('\n');
    }
    out
}

/// Every browsable stage output and its bytes, sorted (the per-run `report.html`, which shows timings, is left out).
fn outputs(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.join("artifacts/demo")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != "report.html") {
                files.push((p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn first_run_computes_second_is_all_hits_and_set_reruns_only_that_stage() {
    let dir = project();
    let first = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    assert_eq!(first.status.code(), Some(0), "{}", stderr(&first));
    insta::assert_snapshot!("first_run", stderr(&first));
    let second = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    insta::assert_snapshot!("second_run", stderr(&second));
    let set = lfd(dir.path(), &["run", "exp.yaml", "-j", "1", "--set", "aligned.samples=80"]);
    insta::assert_snapshot!("set_run", stderr(&set));
    let status = lfd(dir.path(), &["status", "exp.yaml", "--set", "aligned.samples=90"]);
    insta::assert_snapshot!("status_after_set", stdout(&status));
    assert!(dir.path().join("artifacts/demo/aligned/demos.json").is_file());
    assert!(dir.path().join("artifacts/runs/demo/latest.json").is_file());
}

#[test]
fn early_cutoff_skips_downstream_when_an_output_is_byte_identical() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    // Rewrite one CSV with the same numbers spelled differently: the file changes, the parsed demos do not.
    let path = dir.path().join("data/demo-01.csv");
    let text = std::fs::read_to_string(&path).unwrap().replace("\n0,", "\n0.0,");
    std::fs::write(&path, text).unwrap();
    let status = lfd(dir.path(), &["status", "exp.yaml"]);
    assert!(stdout(&status).contains("stale       demos: file `data/demo-01.csv` changed"), "{}", stdout(&status));
    let rerun = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    let err = stderr(&rerun);
    assert!(err.contains("ran     demos"), "{err}");
    assert!(err.contains("cached  aligned") && err.contains("cached  resampled"), "{err}");
}

#[test]
fn corrupted_cache_entries_are_reported_and_recomputed() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let reference = outputs(dir.path());
    // Flip a byte in every blob.
    let objects = dir.path().join("artifacts/.cache/objects");
    for shard in std::fs::read_dir(&objects).unwrap() {
        for f in std::fs::read_dir(shard.unwrap().path()).unwrap() {
            let p = f.unwrap().path();
            let mut b = std::fs::read(&p).unwrap();
            b[0] ^= 1;
            std::fs::write(&p, b).unwrap();
        }
    }
    let rerun = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    assert_eq!(rerun.status.code(), Some(0));
    let err = stderr(&rerun);
    assert_eq!(err.matches("is corrupt").count(), 3, "{err}");
    assert!(err.contains("does not match its hash"), "{err}");
    assert_eq!(outputs(dir.path()), reference);
    let clean = lfd(dir.path(), &["run", "exp.yaml"]);
    assert!(!stderr(&clean).contains("corrupt"));
}

#[test]
fn killed_runs_never_leave_a_broken_cache() {
    let dir = project();
    let reference_dir = project();
    assert_eq!(lfd(reference_dir.path(), &["run", "exp.yaml", "--set", "params.samples=400"]).status.code(), Some(0));
    let reference = outputs(reference_dir.path());
    // Deterministic pseudo-random kill delays (xorshift), spread over a run's length.
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    for round in 0..25 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let delay_ms = state % 400;
        if round % 5 == 0 {
            let _ = std::fs::remove_dir_all(dir.path().join("artifacts"));
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_lfd"))
            .args(["run", "exp.yaml", "--set", "params.samples=400"])
            .current_dir(dir.path())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL on Unix
        let _ = child.wait();
        let after = lfd(dir.path(), &["run", "exp.yaml", "--set", "params.samples=400"]);
        let err = stderr(&after);
        assert_eq!(after.status.code(), Some(0), "round {round} (killed after {delay_ms} ms): {err}");
        assert!(!err.contains("corrupt"), "round {round}: {err}");
        assert_eq!(outputs(dir.path()), reference, "round {round}");
    }
}

#[test]
fn concurrent_runs_agree() {
    let dir = project();
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_lfd"))
            .args(["run", "exp.yaml", "--set", "params.samples=300"])
            .current_dir(dir.path())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert_eq!(a.status.code(), Some(0), "{}", stderr(&a));
    assert_eq!(b.status.code(), Some(0), "{}", stderr(&b));
    let shared = outputs(dir.path());
    let other = project();
    assert_eq!(
        lfd(other.path(), &["run", "exp.yaml", "--set", "params.samples=300", "-j", "1"]).status.code(),
        Some(0)
    );
    assert_eq!(outputs(other.path()), shared);
}

#[test]
fn machines_sharing_a_cache_agree_and_leave_each_others_temp_files() {
    // Four writers at once on one project and cache, as if on four machines of a cluster (`LFD_HOST` names the
    // machine in temp names), while a fifth machine is half-way through writing a blob.
    let dir = project();
    let shard = dir.path().join("artifacts/.cache/objects/00");
    std::fs::create_dir_all(&shard).unwrap();
    let foreign = shard.join(format!(".lfd-tmp-h00000000-{}-0-blob", u32::MAX));
    std::fs::write(&foreign, "half a blob").unwrap();
    // A writer of this machine that was killed: its temp file goes.
    let dead = shard.join(pipeline::fsutil::temp_name(u32::MAX, 0, "blob"));
    std::fs::write(&dead, "killed").unwrap();
    let children: Vec<_> = ["node-a", "node-b", "node-c", "node-d"]
        .iter()
        .map(|host| {
            Command::new(env!("CARGO_BIN_EXE_lfd"))
                .args(["run", "exp.yaml", "--set", "params.samples=350"])
                .env("LFD_HOST", host)
                .current_dir(dir.path())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for child in children {
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        assert!(!stderr(&out).contains("corrupt"), "{}", stderr(&out));
    }
    let shared = outputs(dir.path());
    let other = project();
    assert_eq!(lfd(other.path(), &["run", "exp.yaml", "--set", "params.samples=350"]).status.code(), Some(0));
    assert_eq!(outputs(other.path()), shared);
    // `gc` on this machine removes its own dead writer's temp file, not the other machine's fresh one.
    let gc = lfd(dir.path(), &["gc"]);
    assert_eq!(gc.status.code(), Some(0), "{}", stderr(&gc));
    assert!(foreign.exists(), "another machine's temp file was removed");
    assert!(!dead.exists(), "this machine's dead writer's temp file was kept");
    // And every cache entry still verifies: a rerun is all cache hits.
    let again = lfd(dir.path(), &["run", "exp.yaml", "--set", "params.samples=350"]);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    assert!(!stderr(&again).contains("  ran "), "{}", stderr(&again));
}

#[test]
fn a_pushed_cache_pulled_elsewhere_makes_every_stage_a_hit_and_a_damaged_mirror_is_refused() {
    let a = project();
    assert_eq!(lfd(a.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let mirror = tempfile::tempdir().unwrap();
    let dir = mirror.path().join("lfd-cache");
    let push = lfd(a.path(), &["cache", "push", dir.to_str().unwrap()]);
    assert_eq!(push.status.code(), Some(0), "{}", stderr(&push));
    // The count on the summary line (`pushed N entries …`, `pulled N entries …`), after any warnings.
    let entries = |o: &Output| {
        let err = stderr(o);
        let line = err
            .lines()
            .find(|l| l.starts_with("pushed ") || l.starts_with("pulled "))
            .unwrap_or_else(|| panic!("{err}"));
        line.split_whitespace().nth(1).unwrap().parse::<usize>().unwrap()
    };
    let pushed = entries(&push);
    assert!(pushed >= 3, "{}", stderr(&push));
    // Pushing again copies nothing.
    let again = lfd(a.path(), &["cache", "push", dir.to_str().unwrap()]);
    assert!(
        stderr(&again).starts_with(&format!("pushed 0 entries into `{}` ({pushed} there already)", dir.display())),
        "{}",
        stderr(&again)
    );

    let b = project();
    let pull = lfd(b.path(), &["cache", "pull", dir.to_str().unwrap()]);
    assert_eq!(pull.status.code(), Some(0), "{}", stderr(&pull));
    assert_eq!(entries(&pull), pushed);
    let run = lfd(b.path(), &["run", "exp.yaml"]);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert!(!stderr(&run).contains("  ran "), "every stage comes from the pulled cache: {}", stderr(&run));
    assert_eq!(outputs(b.path()), outputs(a.path()));

    // One blob of the mirror damaged: its entry is refused and named, the rest arrive, and the run recomputes
    // only what is missing and agrees.
    flip_a_blob(&dir);
    let c = project();
    let pull = lfd(c.path(), &["cache", "pull", dir.to_str().unwrap()]);
    assert_eq!(pull.status.code(), Some(1), "{}", stderr(&pull));
    assert!(stderr(&pull).contains("warning: not copied: entry "), "{}", stderr(&pull));
    assert!(stderr(&pull).contains("does not match its hash"), "{}", stderr(&pull));
    let refused = stderr(&pull).lines().filter(|l| l.starts_with("warning: not copied: ")).count();
    assert!(refused >= 1);
    assert_eq!(entries(&pull) + refused, pushed, "{}", stderr(&pull));
    let run = lfd(c.path(), &["run", "exp.yaml"]);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert!(stderr(&run).contains("  ran "), "{}", stderr(&run));
    assert!(!stderr(&run).contains("corrupt"), "{}", stderr(&run));
    assert_eq!(outputs(c.path()), outputs(a.path()));
    assert_eq!(lfd(c.path(), &["cache", "pull", "no/such/folder"]).status.code(), Some(2));
}

#[test]
fn thread_count_does_not_change_outputs() {
    let (one, two) = (project(), project());
    assert_eq!(lfd(one.path(), &["run", "exp.yaml", "-j", "1"]).status.code(), Some(0));
    assert_eq!(lfd(two.path(), &["run", "exp.yaml", "-j", "2"]).status.code(), Some(0));
    assert_eq!(outputs(one.path()), outputs(two.path()));
}

#[test]
fn invalid_experiment_exits_2_with_every_problem() {
    let dir = project();
    std::fs::write(
        dir.path().join("bad.yaml"),
        "stages:\n  a:\n    kind: allign\n  b:\n    kind: load_demos\n    params: { file: x }\n",
    )
    .unwrap();
    let out = lfd(dir.path(), &["run", "bad.yaml"]);
    assert_eq!(out.status.code(), Some(2));
    insta::assert_snapshot!("invalid_run", stderr(&out));
    let missing = lfd(dir.path(), &["validate", "nope.yaml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(stderr(&missing).contains("cannot read `nope.yaml`"));
}

#[test]
fn a_stage_failing_on_a_bad_demo_exits_2_names_the_stage_and_stops_downstream() {
    let dir = project();
    std::fs::write(dir.path().join("data/demo-02.csv"), "t,x,y\n0,1,2\n1,NaN,3\n").unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    // A NaN in a demo is an input to fix: exit 2, as for a bad experiment.
    assert_eq!(out.status.code(), Some(2));
    insta::assert_snapshot!("failed_run", stderr(&out));
    assert!(!dir.path().join("artifacts/demo/aligned").exists());
}

#[test]
fn dag_show_and_usage() {
    let dir = project();
    insta::assert_snapshot!("dag_text", stdout(&lfd(dir.path(), &["dag", "exp.yaml"])));
    insta::assert_snapshot!("dag_mermaid", stdout(&lfd(dir.path(), &["dag", "exp.yaml", "--format", "mermaid"])));
    insta::assert_snapshot!("dag_dot", stdout(&lfd(dir.path(), &["dag", "exp.yaml", "--format", "dot"])));
    // A stage's `resources:` shows in the text graph over the kind's default.
    let asked = EXPERIMENT.replacen(
        "params: { samples: \"${params.samples}\", method: resample }",
        "params: { samples: \"${params.samples}\", method: resample }\n    resources: { cores: 2, memory: 512M, time: 10m }",
        1,
    );
    assert_ne!(asked, EXPERIMENT);
    std::fs::write(dir.path().join("asked.yaml"), asked).unwrap();
    let text = stdout(&lfd(dir.path(), &["dag", "asked.yaml"]));
    assert!(text.contains("resampled (align) [2 cores, 512 MB, 10 min]"), "{text}");
    assert!(text.contains("aligned (align) [1 core, 1024 MB, 30 min]"), "{text}");
    let not_run = lfd(dir.path(), &["show", "exp.yaml", "aligned/report"]);
    assert_eq!(not_run.status.code(), Some(1));
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let show = lfd(dir.path(), &["show", "exp.yaml", "aligned/report"]);
    assert_eq!(show.status.code(), Some(0));
    let report: serde_json::Value = serde_json::from_slice(&show.stdout).unwrap();
    assert_eq!(report["method"], "dtw");
    assert_eq!(report["samples"], 60);
    let summary = lfd(dir.path(), &["show", "exp.yaml", "aligned", "--summary"]);
    assert!(stdout(&summary).contains("demos[0].ee: numbers 60×2"), "{}", stdout(&summary));
    assert_eq!(lfd(dir.path(), &["run"]).status.code(), Some(2));
    assert_eq!(lfd(dir.path(), &["frobnicate"]).status.code(), Some(2));
    let help = lfd(dir.path(), &["run", "--help"]);
    assert!(stdout(&help).contains("Example:"));
}

#[test]
fn ctrl_c_stops_cleanly_and_the_next_run_completes() {
    let dir = project();
    let reference = project();
    assert_eq!(lfd(reference.path(), &["run", "exp.yaml", "--set", "params.samples=500"]).status.code(), Some(0));
    let child = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["run", "exp.yaml", "--set", "params.samples=500", "-j", "1"])
        .current_dir(dir.path())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(60));
    let _ = Command::new("kill").args(["-INT", &child.id().to_string()]).status();
    let out = child.wait_with_output().unwrap();
    // Stopped (130) when the signal arrived mid-run, or finished (0) when it came too late; never a crash.
    assert!(matches!(out.status.code(), Some(0 | 130)), "{:?}: {}", out.status, stderr(&out));
    let after = lfd(dir.path(), &["run", "exp.yaml", "--set", "params.samples=500"]);
    assert_eq!(after.status.code(), Some(0), "{}", stderr(&after));
    assert_eq!(outputs(dir.path()), outputs(reference.path()));
}

#[test]
fn gc_keeps_what_the_latest_run_uses_and_clean_removes_outputs() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml", "--set", "aligned.samples=70"]).status.code(), Some(0));
    // Each configuration keeps its latest run: nothing is garbage yet.
    let dry = lfd(dir.path(), &["gc", "--dry-run"]);
    assert_eq!(stdout(&dry).lines().count(), 0, "{}", stdout(&dry));
    assert_eq!(lfd(dir.path(), &["clean", "exp.yaml"]).status.code(), Some(0));
    assert!(!dir.path().join("artifacts/demo").exists() && !dir.path().join("artifacts/runs/demo").exists());
    assert!(dir.path().join("artifacts/demo@aligned.samples=70").exists(), "clean removes one configuration");
    assert!(dir.path().join("artifacts/.cache").exists(), "clean leaves the shared cache");
    let dry = lfd(dir.path(), &["gc", "--dry-run"]);
    assert_eq!(stdout(&dry).lines().count(), 3, "the 60-sample `aligned` entry and its two blobs: {}", stdout(&dry));
    assert_eq!(lfd(dir.path(), &["gc"]).status.code(), Some(0));
    let rerun = lfd(dir.path(), &["run", "exp.yaml", "--set", "aligned.samples=70", "-j", "1"]);
    assert!(!stderr(&rerun).contains("ran "), "everything the latest run used survives gc: {}", stderr(&rerun));
    let back = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    assert!(stderr(&back).contains("ran     aligned"), "{}", stderr(&back));
}

#[test]
fn unwritable_artifacts_exit_3() {
    let dir = project();
    std::fs::write(dir.path().join("blocked"), "a file where the artifacts folder should be").unwrap();
    let out = lfd(dir.path(), &["--artifacts", "blocked", "run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("cannot write"), "{}", stderr(&out));
}

#[test]
fn check_refuses_to_reuse_a_non_empty_keep_folder() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let out = lfd(dir.path(), &["check", "exp.yaml", "--keep", "data"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("`--keep data` is not empty"), "{}", stderr(&out));
    assert!(dir.path().join("data/demo-01.csv").exists());
    let kept = lfd(dir.path(), &["check", "exp.yaml", "--keep", "recheck", "-j", "1"]);
    assert_eq!(kept.status.code(), Some(0), "{}", stdout(&kept));
    assert!(dir.path().join("recheck/demo/aligned/demos.json").exists());
}

#[test]
fn diff_of_two_runs_shows_param_changes_and_differing_artifacts() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let first = dir.path().join("first.json");
    std::fs::copy(dir.path().join("artifacts/runs/demo/latest.json"), &first).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml", "--set", "aligned.band=10"]).status.code(), Some(0));
    // A run with overrides has its own record folder, named by them; the committed configuration's is untouched.
    assert_eq!(
        std::fs::read(dir.path().join("artifacts/runs/demo/latest.json")).unwrap(),
        std::fs::read(&first).unwrap()
    );
    let out = lfd(dir.path(), &["diff", "first.json", "artifacts/runs/demo@aligned.band=10/latest.json"]);
    assert_eq!(out.status.code(), Some(1));
    let table = stdout(&out);
    assert!(table.contains("aligned: band: 20 → 10"), "{table}");
    assert!(table.contains("differs  aligned/demos"), "{table}");
    assert!(!table.contains("resampled"), "unchanged stages are not listed: {table}");
    let same = lfd(dir.path(), &["diff", "first.json", "first.json"]);
    assert_eq!(same.status.code(), Some(0));
    let bad = lfd(dir.path(), &["diff", "first.json", "exp.yaml.bak"]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn a_failing_branch_stops_its_downstream_and_lets_the_other_branch_finish() {
    let dir = project();
    std::fs::create_dir(dir.path().join("broken")).unwrap();
    std::fs::write(dir.path().join("broken/demo.csv"), "t,x,y\n0,1,2\n1,2\n").unwrap();
    let exp = "\
stages:
  good:
    kind: load_demos
    params: { files: data/*.csv }
  good_aligned:
    kind: align
    inputs: { demos: good/demos }
    params: { samples: 30 }
  bad:
    kind: load_demos
    params: { files: broken/*.csv }
  bad_aligned:
    kind: align
    inputs: { demos: bad/demos }
";
    std::fs::write(dir.path().join("branches.yaml"), exp).unwrap();
    let out = lfd(dir.path(), &["run", "branches.yaml", "-j", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("error: stage `bad` failed: `broken/demo.csv` line 3: row has 2 fields, the header has 3"),
        "{err}"
    );
    assert!(err.contains("skipped bad_aligned"), "{err}");
    assert!(err.contains("ran     good_aligned"), "{err}");
    assert!(dir.path().join("artifacts/branches/good_aligned/demos.json").exists());
    assert!(!dir.path().join("branches.lock").exists(), "no lock file for a failed run");
}

#[test]
fn a_cache_that_cannot_be_written_is_an_io_failure() {
    let dir = project();
    std::fs::create_dir(dir.path().join("artifacts")).unwrap();
    std::fs::write(dir.path().join("artifacts/.cache"), "a file where the cache folder should be").unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("cannot write the cache"), "{}", stderr(&out));
}

#[test]
fn run_records_without_labels_still_diff_by_stage() {
    let dir = project();
    assert_eq!(lfd(dir.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let latest = dir.path().join("artifacts/runs/demo/latest.json");
    let mut rec: serde_json::Value = serde_json::from_slice(&std::fs::read(&latest).unwrap()).unwrap();
    for s in rec["stages"].as_array_mut().unwrap() {
        s.as_object_mut().unwrap().remove("label");
    }
    std::fs::write(dir.path().join("old.json"), serde_json::to_vec(&rec).unwrap()).unwrap();
    let out = lfd(dir.path(), &["diff", "old.json", "artifacts/runs/demo/latest.json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stdout(&out));
    assert!(stdout(&out).contains("every artifact is identical"), "{}", stdout(&out));
}

/// Flips the first byte of one blob of a mirror folder (the last by name). The mirror's blobs may be hard links to
/// the pushing project's: the file is replaced instead of written into.
fn flip_a_blob(mirror: &Path) {
    let blob = std::fs::read_dir(mirror.join("objects"))
        .unwrap()
        .flatten()
        .flat_map(|shard| std::fs::read_dir(shard.path()).unwrap().flatten())
        .map(|e| e.path())
        .max()
        .unwrap();
    let mut bytes = std::fs::read(&blob).unwrap();
    std::fs::remove_file(&blob).unwrap();
    bytes[0] ^= 1;
    std::fs::write(&blob, &bytes).unwrap();
}

/// Serves `root`'s files over HTTP on a free loopback port until the test ends (GET only; 404 for anything else).
fn serve(root: PathBuf) -> String {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let port = server.server_addr().to_ip().unwrap().port();
    std::thread::spawn(move || {
        for request in server.incoming_requests() {
            let rel = request.url().trim_start_matches('/').to_owned();
            let path = root.join(&rel);
            let inside = !rel.split('/').any(|c| c == "..");
            match std::fs::read(&path) {
                Ok(bytes) if inside && path.is_file() => {
                    let _ = request.respond(tiny_http::Response::from_data(bytes));
                }
                _ => {
                    let _ = request.respond(tiny_http::Response::empty(404));
                }
            }
        }
    });
    format!("http://127.0.0.1:{port}/")
}

#[test]
fn a_mirror_served_over_http_is_pulled_verified_and_a_tampered_blob_is_refused() {
    let a = project();
    assert_eq!(lfd(a.path(), &["run", "exp.yaml"]).status.code(), Some(0));
    let mirror = tempfile::tempdir().unwrap();
    let dir = mirror.path().join("lfd-cache");
    let push = lfd(a.path(), &["cache", "push", dir.to_str().unwrap()]);
    assert_eq!(push.status.code(), Some(0), "{}", stderr(&push));
    let index: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    let listed = index["entries"].as_array().unwrap().len();
    assert!(listed >= 3, "{index}");
    let url = serve(dir.clone());

    let b = project();
    let pull = lfd(b.path(), &["cache", "pull", &url]);
    assert_eq!(pull.status.code(), Some(0), "{}", stderr(&pull));
    assert!(stderr(&pull).starts_with(&format!("pulled {listed} entries into ")), "{}", stderr(&pull));
    let run = lfd(b.path(), &["run", "exp.yaml"]);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert!(!stderr(&run).contains("  ran "), "every stage comes from the pulled cache: {}", stderr(&run));
    assert_eq!(outputs(b.path()), outputs(a.path()));
    // Pulling again downloads nothing; no staging folder is left behind.
    let again = lfd(b.path(), &["cache", "pull", &url]);
    assert!(stderr(&again).starts_with("pulled 0 entries into "), "{}", stderr(&again));
    assert!(stderr(&again).contains(&format!("({listed} there already)")), "{}", stderr(&again));
    let leftovers: Vec<_> = std::fs::read_dir(b.path().join("artifacts"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(".lfd-pull-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // A blob changed on the server: its entry is refused and named; the rest arrive.
    flip_a_blob(&dir);
    let c = project();
    let pull = lfd(c.path(), &["cache", "pull", &url]);
    assert_eq!(pull.status.code(), Some(1), "{}", stderr(&pull));
    assert!(stderr(&pull).contains("does not match its hash"), "{}", stderr(&pull));
    // Not a mirror at all: a clear error, exit 2.
    let nothing = lfd(c.path(), &["cache", "pull", &format!("{url}nowhere/")]);
    assert_eq!(nothing.status.code(), Some(2), "{}", stderr(&nothing));
    assert!(stderr(&nothing).contains("index.json"), "{}", stderr(&nothing));
}
