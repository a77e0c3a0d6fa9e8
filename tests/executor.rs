//! `lfd run --executor slurm` against stand-ins for Slurm's commands (`tests/slurm/fake/`: every task of an array
//! starts at once in the background, as on an idle node), so that the driver and `lfd job` are tested on every
//! machine. `tests/slurm/run.sh` runs the same checks, and more, on a real one-node Slurm cluster.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A temp project with the Slurm tests' experiments, the mouse and roll-over demos and the robot.
fn project() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::write(root.join("lfd.toml"), "").unwrap();
    for name in ["sweep-8.yaml", "pso-4x3.yaml", "failing.yaml", "slow.yaml"] {
        std::fs::copy(Path::new("tests/slurm/project").join(name), root.join(name)).unwrap();
    }
    for (from, to) in [
        ("experiments/data/mouse-3", "data/mouse-3"),
        ("experiments/data/rollover", "data/rollover"),
        ("experiments/robots", "robots"),
    ] {
        std::fs::create_dir_all(root.join(to)).unwrap();
        for entry in std::fs::read_dir(from).unwrap() {
            let p = entry.unwrap().path();
            if p.is_file() {
                std::fs::copy(&p, root.join(to).join(p.file_name().unwrap())).unwrap();
            }
        }
    }
    std::fs::create_dir_all(root.join("bad")).unwrap();
    std::fs::write(root.join("bad/demo-01.csv"), "t,x,y\n0,0.1,0.2\n0.01,NaN,0.2\n0.02,0.1,0.2\n").unwrap();
    dir
}

/// `lfd ARGS` in `dir`; with `fake` the stand-in Slurm commands come first on the PATH.
fn lfd(dir: &Path, args: &[&str], fake: Option<&Path>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lfd"));
    cmd.args(args)
        .current_dir(dir)
        .env_remove("LFD_ARTIFACTS")
        .env("LFD_SLURM_POLL_MS", "100")
        .env("LFD_SLURM_BATCH_MS", "500");
    if let Some(state) = fake {
        let bin = std::fs::canonicalize("tests/slurm/fake").unwrap();
        let path = std::env::var_os("PATH").unwrap_or_default();
        let mut parts = vec![bin];
        parts.extend(std::env::split_paths(&path));
        cmd.env("PATH", std::env::join_paths(parts).unwrap()).env("FAKE_SLURM_DIR", state);
    }
    cmd.output().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Runs `exp` here and through the stand-in Slurm, each on a fresh cache; returns both lock files and the
/// Slurm run's output.
fn local_and_slurm(dir: &Path, exp: &str) -> (String, String, String) {
    let lock = dir.join(exp.replace(".yaml", ".lock"));
    let local = lfd(dir, &["run", exp, "--artifacts", "local", "-j", "2"], None);
    assert_eq!(local.status.code(), Some(0), "{}", text(&local));
    let local_lock = std::fs::read_to_string(&lock).unwrap();
    std::fs::remove_file(&lock).unwrap();
    let state = dir.join("fake-slurm");
    let slurm = lfd(dir, &["run", exp, "--artifacts", "cluster", "--executor", "slurm"], Some(&state));
    assert_eq!(slurm.status.code(), Some(0), "{}", text(&slurm));
    let slurm_lock = std::fs::read_to_string(&lock).unwrap();
    (local_lock, slurm_lock, text(&slurm))
}

fn job_files(dir: &Path, experiment: &str) -> Vec<PathBuf> {
    let root = dir.join("cluster/runs").join(experiment).join("slurm");
    let mut out = Vec::new();
    for run in std::fs::read_dir(root).unwrap() {
        for f in std::fs::read_dir(run.unwrap().path()).unwrap() {
            let p = f.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let json = p.extension().is_some_and(|e| e == "json");
            if name.starts_with("array-") && json && !name.contains("result") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn a_sweep_through_slurm_gives_the_local_lock_file_and_runs_variants_as_job_arrays() {
    let dir = project();
    let (local, slurm, out) = local_and_slurm(dir.path(), "sweep-8.yaml");
    assert_eq!(local, slurm, "the lock files differ");
    assert!(out.contains("slurm: 19 job(s)"), "3 shared stages and 8 variants of 2 stages are 19 jobs:\n{out}");
    // The 8 gmm variants become ready together (their one upstream finished): one array.
    let arrays: Vec<serde_json::Value> = job_files(dir.path(), "slurm-sweep-8")
        .iter()
        .map(|p| serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap())
        .collect();
    let gmm_tasks: Vec<usize> = arrays
        .iter()
        .filter(|a| a["tasks"][0]["stage_id"] == "gmm")
        .map(|a| a["tasks"].as_array().unwrap().len())
        .collect();
    assert_eq!(gmm_tasks, vec![8], "gmm arrays: {gmm_tasks:?}");
    // The gmm stage's `resources:` reached sbatch's job file.
    let gmm = arrays.iter().find(|a| a["tasks"][0]["stage_id"] == "gmm").unwrap();
    assert_eq!(gmm["tasks"][0]["resources"], serde_json::json!({"cores": 1, "memory_mb": 512, "time_minutes": 10}));
    // A rerun through Slurm is all cache hits and submits nothing.
    let again = lfd(
        dir.path(),
        &["run", "sweep-8.yaml", "--artifacts", "cluster", "--executor", "slurm"],
        Some(&dir.path().join("fake-slurm")),
    );
    assert_eq!(again.status.code(), Some(0), "{}", text(&again));
    assert!(text(&again).contains("0 ran, 19 cached"), "{}", text(&again));
    assert!(!text(&again).contains("slurm: "), "{}", text(&again));
}

#[test]
fn a_simulated_swarm_through_slurm_scores_each_iteration_as_a_job_array_and_agrees_bit_for_bit() {
    let dir = project();
    let (local, slurm, out) = local_and_slurm(dir.path(), "pso-4x3.yaml");
    assert_eq!(local, slurm, "the lock files differ");
    // robot, demos, pca, points as jobs, then 3 iterations of 4 candidates; the swarm itself runs in the driver.
    assert!(out.contains("slurm: 16 job(s)"), "{out}");
    let requests: Vec<usize> = job_files(dir.path(), "slurm-pso-4x3")
        .iter()
        .map(|p| serde_json::from_slice::<serde_json::Value>(&std::fs::read(p).unwrap()).unwrap())
        .filter(|a| a["tasks"][0]["request"].is_string())
        .map(|a| a["tasks"].as_array().unwrap().len())
        .collect();
    assert_eq!(requests, vec![4, 4, 4]);
}

#[test]
fn a_failing_job_names_its_stage_its_job_and_its_log() {
    let dir = project();
    let state = dir.path().join("fake-slurm");
    let out = lfd(dir.path(), &["run", "failing.yaml", "--artifacts", "cluster", "--executor", "slurm"], Some(&state));
    let t = text(&out);
    // The demo's NaN is an input to fix (exit 2), also when its job ran on the cluster.
    assert_eq!(out.status.code(), Some(2), "{t}");
    assert!(t.contains("error: stage `demos` failed: `bad/demo-01.csv` line 3, column `x`"), "{t}");
    let log = t.split("log ").nth(1).and_then(|r| r.split(')').next()).unwrap_or_default();
    assert!(Path::new(log).extension().is_some_and(|e| e == "log") && Path::new(log).is_file(), "no log in:\n{t}");
    assert!(t.contains("(Slurm job 100_0, log "), "{t}");
}

#[test]
fn without_slurm_the_executor_says_what_is_missing_and_local_stays_the_default() {
    let dir = project();
    let out = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["run", "sweep-8.yaml", "--executor", "slurm"])
        .current_dir(dir.path())
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("`--executor slurm` needs Slurm's `sbatch`"), "{}", text(&out));
    let out = lfd(dir.path(), &["run", "sweep-8.yaml", "--partition", "gpu"], None);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("`--partition` needs `--executor slurm`"), "{}", text(&out));
}

#[test]
fn a_job_refuses_an_instance_that_changed_since_it_was_submitted() {
    let dir = project();
    let state = dir.path().join("fake-slurm");
    let out = lfd(dir.path(), &["run", "sweep-8.yaml", "--artifacts", "cluster", "--executor", "slurm"], Some(&state));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    // Replay the first job (the demos) after a demo changed: its key no longer matches, and it says so.
    let first = job_files(dir.path(), "slurm-sweep-8").into_iter().find(|p| p.ends_with("array-0.json")).unwrap();
    std::fs::write(
        dir.path().join("data/mouse-3/demo-01.csv"),
        "t,x,y,bin.x,bin.y,file.x,file.y\n0,0,0,1,1,0.5,0.5\n0.01,0,0,1,1,0.5,0.5\n",
    )
    .unwrap();
    let replay = lfd(dir.path(), &["job", first.to_str().unwrap(), "0"], None);
    assert_eq!(replay.status.code(), Some(2), "{}", text(&replay));
    assert!(text(&replay).contains("is not the instance the run submitted"), "{}", text(&replay));
    let result: serde_json::Value =
        serde_json::from_slice(&std::fs::read(first.with_file_name("array-0.0.result.json")).unwrap()).unwrap();
    assert_eq!(result["status"], "failed");
    assert_eq!(result["kind"], "invalid");
}

/// The pids of the stand-in cluster's running tasks, once `count` of them run (or after 30 s).
fn running_tasks(state: &Path, count: usize) -> Vec<(String, u32)> {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let mut out = Vec::new();
        if let Ok(dir) = std::fs::read_dir(state.join("running")) {
            for f in dir.flatten() {
                let name = f.file_name().to_string_lossy().into_owned();
                if let Some(pid) = std::fs::read_to_string(f.path()).ok().and_then(|t| t.trim().parse().ok()) {
                    out.push((name, pid));
                }
            }
        }
        if out.len() >= count || std::time::Instant::now() > deadline {
            out.sort();
            return out;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

fn spawn_slow(dir: &Path, state: &Path, artifacts: &str) -> std::process::Child {
    let bin = std::fs::canonicalize("tests/slurm/fake").unwrap();
    let mut parts = vec![bin];
    parts.extend(std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()));
    Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["run", "slow.yaml", "--allow-commands", "--artifacts", artifacts, "--executor", "slurm"])
        .current_dir(dir)
        .env_remove("LFD_ARTIFACTS")
        .env("PATH", std::env::join_paths(parts).unwrap())
        .env("FAKE_SLURM_DIR", state)
        .env("LFD_SLURM_POLL_MS", "100")
        .env("LFD_SLURM_GRACE_MS", "1000")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

#[cfg(unix)]
#[test]
fn a_job_killed_without_a_word_is_reported_with_its_log_and_a_rerun_completes_like_a_local_run() {
    let dir = project();
    let local = lfd(dir.path(), &["run", "slow.yaml", "--allow-commands", "--artifacts", "local"], None);
    assert_eq!(local.status.code(), Some(0), "{}", text(&local));
    let lock = dir.path().join("slow.lock");
    let local_lock = std::fs::read_to_string(&lock).unwrap();
    std::fs::remove_file(&lock).unwrap();
    let state = dir.path().join("fake-slurm");
    let driver = spawn_slow(dir.path(), &state, "cluster");
    // Both candidates of the first iteration run; SIGKILL one (as the OOM killer would): it writes no result.
    let tasks = running_tasks(&state, 2);
    assert_eq!(tasks.len(), 2, "{tasks:?}");
    let (victim, pid) = &tasks[0];
    assert!(Command::new("kill").args(["-KILL", &pid.to_string()]).status().unwrap().success());
    let out = driver.wait_with_output().unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains(&format!("job {victim} ended without a result")), "{t}");
    assert!(t.contains(&format!("log: {}", dir.path().join("cluster").display())), "{t}");
    assert!(!lock.exists(), "a failed run wrote a lock file");
    // The stage failed fast: the rest of its array was cancelled, so the rerun scores both iterations again, and
    // agrees with the local run.
    let again = lfd(
        dir.path(),
        &["run", "slow.yaml", "--allow-commands", "--artifacts", "cluster", "--executor", "slurm"],
        Some(&state),
    );
    assert_eq!(again.status.code(), Some(0), "{}", text(&again));
    assert!(text(&again).contains("slurm: 4 job(s)"), "{}", text(&again));
    assert_eq!(std::fs::read_to_string(&lock).unwrap(), local_lock);
}

#[cfg(unix)]
#[test]
fn ctrl_c_cancels_every_job_the_run_submitted_and_exits_130() {
    let dir = project();
    let state = dir.path().join("fake-slurm");
    let driver = spawn_slow(dir.path(), &state, "cluster");
    assert_eq!(running_tasks(&state, 2).len(), 2);
    assert!(Command::new("kill").args(["-INT", &driver.id().to_string()]).status().unwrap().success());
    let out = driver.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", text(&out));
    // The stand-in cluster's tasks go once their jobs have stopped: well before their 3 s candidates would end on
    // their own.
    let deadline = std::time::Instant::now() + std::time::Duration::from_millis(1500);
    while !running_tasks(&state, 0).is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(running_tasks(&state, 0), vec![], "jobs left running after Ctrl-C");
    assert!(!dir.path().join("slow.lock").exists());
}

#[cfg(unix)]
#[test]
fn a_fitness_answer_given_after_its_job_was_told_to_stop_fails_the_run() {
    let dir = project();
    // Each candidate's program signals its `lfd job` (as scancel would) and answers at once, as a loop whose
    // `sleep` the same scancel killed goes on to print a value it never computed.
    let late = r"name: slurm-late
seed: 5
stages:
  search:
    kind: pso
    params:
      fitness: { command: [sh, -c, 'while read -r line; do kill -TERM $PPID; echo 0.5; done'], timeout_secs: 30 }
      goal: minimize
      dims: 2
      lower: -1
      upper: 1
      particles: 2
      iterations: 1
";
    std::fs::write(dir.path().join("late.yaml"), late).unwrap();
    let state = dir.path().join("fake-slurm");
    let args = ["run", "late.yaml", "--allow-commands", "--artifacts", "cluster", "--executor", "slurm"];
    let out = lfd(dir.path(), &args, Some(&state));
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("was cancelled outside this run"), "{t}");
    assert!(!dir.path().join("late.lock").exists(), "a cancelled run wrote a lock file");
}
