//! The `pso` stage end to end: bit-identical at -j 1 and -j 2, the `command` fitness protocol against programs
//! that time out, crash, print garbage and NaN, the `--allow-commands` gate, the memo across runs, and resuming a
//! run killed with SIGKILL.

mod common;

use common::{lfd, stderr};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// A scoring program: the sphere function of `x`, each request appended to `evals.log`; `SLEEP` seconds per answer.
const SPHERE: &str = r#"#!/bin/sh
while IFS= read -r line; do
  echo "$line" >> evals.log
  sleep "${SLEEP:-0}"
  echo "$line" | awk '{ id = $0; sub(/.*"id":/, "", id); sub(/,.*/, "", id);
    x = $0; sub(/.*"x":\[/, "", x); sub(/\].*/, "", x);
    n = split(x, a, ","); s = 0; for (i = 1; i <= n; i++) s += a[i] * a[i];
    printf "{\"id\":%s,\"fitness\":%.17g}\n", id, s }'
done
"#;

/// Misbehaves by particle: 1 never answers, 2 crashes, 3 prints garbage, 4 answers NaN; the others score.
const UNRULY: &str = r#"#!/bin/sh
while IFS= read -r line; do
  case "$line" in
    *'"particle":1,'*) sleep 30 ;;
    *'"particle":2,'*) echo "boom" >&2; exit 3 ;;
    *'"particle":3,'*) echo "hello" ;;
    *'"particle":4,'*) echo '{"fitness": NaN}' ;;
    *) echo "$line" | awk '{ x = $0; sub(/.*"x":\[/, "", x); sub(/\].*/, "", x);
         n = split(x, a, ","); s = 0; for (i = 1; i <= n; i++) s += a[i] * a[i]; printf "%.17g\n", s }' ;;
  esac
done
"#;

fn experiment(script: &str, particles: usize, iterations: usize, timeout: f64) -> String {
    format!(
        "name: swarm\nseed: 3\nstages:\n  pso:\n    kind: pso\n    params:\n      fitness: {{ command: [sh, {script}], files: [{script}], timeout_secs: {timeout} }}\n      dims: 3\n      lower: -2\n      upper: 2\n      particles: {particles}\n      iterations: {iterations}\n"
    )
}

fn project(script_name: &str, script: &str, yaml: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(".git"), "").unwrap();
    std::fs::write(dir.path().join(script_name), script).unwrap();
    std::fs::write(dir.path().join("exp.yaml"), yaml).unwrap();
    dir
}

fn result(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("artifacts/swarm/pso/result.json")).unwrap()).unwrap()
}

fn evals(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("evals.log")).map_or(0, |s| s.lines().count())
}

#[test]
fn a_command_fitness_needs_permission_and_is_identical_at_j1_and_j2() {
    let dir = project("score.sh", SPHERE, &experiment("score.sh", 6, 5, 60.0));
    let refused = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("this run does not allow programs"), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("--allow-commands"));
    assert_eq!(evals(dir.path()), 0, "nothing ran");
    let one = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands", "-j", "1"]);
    assert_eq!(one.status.code(), Some(0), "{}", stderr(&one));
    let a = result(dir.path());
    assert_eq!((a["evaluations"].as_u64(), a["failed"].as_u64()), (Some(30), Some(0)));
    assert_eq!(evals(dir.path()), 30);
    // From scratch at -j 2 (a fresh cache, so every candidate is scored again): the same bytes.
    std::fs::remove_dir_all(dir.path().join("artifacts")).unwrap();
    let two = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands", "-j", "2"]);
    assert_eq!(two.status.code(), Some(0), "{}", stderr(&two));
    assert_eq!(result(dir.path()), a);
    assert_eq!(evals(dir.path()), 60);
    // The best is the sphere's value at the best vector, as the program computed it.
    let best: Vec<f64> = a["best"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let f: f64 = best.iter().map(|x| x * x).sum();
    assert!((a["best_fitness"].as_f64().unwrap() - f).abs() < 1e-12);
    // More iterations reuse every earlier evaluation from the memo: only the new ones run.
    let more = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands", "--set", "pso.iterations=7"]);
    assert_eq!(more.status.code(), Some(0), "{}", stderr(&more));
    assert_eq!(evals(dir.path()), 60 + 12);
    // Editing the scoring program (one of its `files`) scores again.
    std::fs::write(dir.path().join("score.sh"), format!("{SPHERE}\n# edited\n")).unwrap();
    let edited = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands"]);
    assert_eq!(edited.status.code(), Some(0), "{}", stderr(&edited));
    assert_eq!(evals(dir.path()), 60 + 12 + 30);
}

#[test]
fn timeouts_crashes_garbage_and_nan_are_failed_evaluations_with_their_reasons() {
    let dir = project("unruly.sh", UNRULY, &experiment("unruly.sh", 6, 2, 0.5));
    let out = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands", "-j", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let r = result(dir.path());
    assert_eq!((r["evaluations"].as_u64(), r["failed"].as_u64()), (Some(12), Some(8)));
    let log = r["log"].as_array().unwrap();
    let reason = |particle: u64| {
        log.iter().find(|e| e["particle"] == particle).unwrap()["failure"].as_str().unwrap_or("").to_owned()
    };
    assert_eq!(reason(1), "no answer within 0.5 s");
    assert!(
        reason(2).starts_with("the fitness command exited with status 3 before answering")
            && reason(2).contains("boom"),
        "{}",
        reason(2)
    );
    assert_eq!(reason(3), "answer is not JSON: `hello`");
    assert_eq!(reason(4), "fitness is not finite: NaN");
    for p in [0, 5] {
        assert!(log.iter().filter(|e| e["particle"] == p).all(|e| e["fitness"].is_number()));
    }
    // A failure is never the best: the best is one of the scored candidates.
    let best = r["best_fitness"].as_f64().unwrap();
    assert!(log.iter().any(|e| e["fitness"].as_f64() == Some(best)));
    assert_eq!(r["trace"][0]["failed"].as_u64(), Some(4));
}

#[test]
fn a_fitness_that_always_fails_or_cannot_start_is_an_error() {
    let dir = project(
        "fail.sh",
        "#!/bin/sh\nwhile read -r line; do echo '{\"error\": \"fell over\"}'; done\n",
        &experiment("fail.sh", 3, 2, 5.0),
    );
    let out = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("every one of 6 evaluations failed; the first: the fitness command reported: fell over"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("artifacts/swarm/pso/result.json").exists());
    let yaml = experiment("fail.sh", 3, 2, 5.0).replace("[sh, fail.sh]", "[./no-such-program]");
    std::fs::write(dir.path().join("exp.yaml"), yaml).unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("cannot start the fitness command `./no-such-program`"), "{}", stderr(&out));
}

#[test]
fn a_run_killed_mid_swarm_resumes_and_ends_as_an_uninterrupted_one() {
    let yaml = experiment("score.sh", 4, 12, 60.0);
    let reference = project("score.sh", SPHERE, &yaml);
    let out = lfd(reference.path(), &["run", "exp.yaml", "--allow-commands", "-j", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let want = result(reference.path());
    let dir = project("score.sh", SPHERE, &yaml);
    let mut child = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["run", "exp.yaml", "--allow-commands", "-j", "1"])
        .current_dir(dir.path())
        .env("SLEEP", "0.05")
        .env_remove("LFD_ARTIFACTS")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill once a few iterations are done (4 evaluations each), well before the 48 of the whole run.
    let started = std::time::Instant::now();
    while evals(dir.path()) < 18 && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = evals(dir.path());
    assert!((18..48).contains(&before), "killed after {before} evaluations");
    let resumed = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands", "-j", "1"]);
    assert_eq!(resumed.status.code(), Some(0), "{}", stderr(&resumed));
    assert!(stderr(&resumed).contains("resuming from iteration"), "{}", stderr(&resumed));
    assert_eq!(result(dir.path()), want);
    // Finished iterations were not scored again: at most the interrupted one's 4 candidates are repeated.
    assert!(evals(dir.path()) <= 48 + 4, "{} evaluations", evals(dir.path()));
}

/// Scores the servo trajectory a candidate stands for: HeadYaw at t = 0, squared.
const HEAD: &str = r#"#!/bin/sh
while IFS= read -r line; do
  echo "$line" | awk '{ p = $0; sub(/.*"positions":\[\[/, "", p); split(p, a, /[],]/);
    printf "%.17g\n", a[1] * a[1] }'
done
"#;

#[test]
fn control_points_are_optimized_as_the_trajectories_they_stand_for() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(".git"), "").unwrap();
    std::fs::write(dir.path().join("head.sh"), HEAD).unwrap();
    std::fs::create_dir_all(dir.path().join("data")).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::copy(root.join("experiments/data/rollover/demo-01.csv"), dir.path().join("data/demo-01.csv")).unwrap();
    std::fs::copy(root.join("experiments/robots/nao.urdf"), dir.path().join("nao.urdf")).unwrap();
    let yaml = "name: swarm\nseed: 2\nstages:\n  robot:\n    kind: load_robot\n    params: { file: nao.urdf }\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  pca:\n    kind: pca\n    inputs: { demos: demos/demos }\n  points:\n    kind: control_points\n    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos, robot: robot/robot }\n  pso:\n    kind: pso\n    inputs: { start: points/points }\n    params: { fitness: { command: [sh, head.sh], files: [head.sh] }, particles: 4, iterations: 5 }\n  best:\n    kind: servo_trajectory\n    inputs: { points: points/points, best: pso/result }\n  demo_points:\n    kind: servo_trajectory\n    inputs: { points: points/points }\n";
    std::fs::write(dir.path().join("exp.yaml"), yaml).unwrap();
    let out = lfd(dir.path(), &["run", "exp.yaml", "--allow-commands"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let r = result(dir.path());
    let read = |p: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/swarm").join(p)).unwrap()).unwrap()
    };
    let head0 = |t: &serde_json::Value| t["positions"][0][0].as_f64().unwrap();
    // The start is the demo's own control points: its fitness is that trajectory's, as the program saw it.
    let demo = read("demo_points/trajectory.json");
    assert_eq!(demo["joint_names"][0], "HeadYaw");
    assert!((r["start_fitness"].as_f64().unwrap() - head0(&demo).powi(2)).abs() < 1e-12);
    // The best vector, rebuilt by `servo_trajectory`, is the trajectory that got the best fitness.
    let best = read("best/trajectory.json");
    assert!((r["best_fitness"].as_f64().unwrap() - head0(&best).powi(2)).abs() < 1e-12);
    assert!(r["best_fitness"].as_f64().unwrap() <= r["start_fitness"].as_f64().unwrap());
    assert_eq!((r["evaluations"].as_u64(), r["failed"].as_u64()), (Some(20), Some(0)));
    assert_eq!(best["positions"].as_array().unwrap().len(), demo["positions"].as_array().unwrap().len());
}

#[test]
fn a_benchmark_swarm_is_bit_identical_at_j1_and_j2_under_every_topology() {
    for topology in ["global", "ring"] {
        let yaml = format!(
            "name: swarm\nseed: 9\nstages:\n  pso:\n    kind: pso\n    params: {{ fitness: {{ benchmark: ackley }}, dims: 6, lower: -32.768, upper: 32.768, particles: 40, iterations: 30, topology: {topology} }}\n"
        );
        let dir = project("none.sh", "", &yaml);
        let one = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
        assert_eq!(one.status.code(), Some(0), "{}", stderr(&one));
        let a = std::fs::read(dir.path().join("artifacts/swarm/pso/result.json")).unwrap();
        std::fs::remove_dir_all(dir.path().join("artifacts")).unwrap();
        let two = lfd(dir.path(), &["run", "exp.yaml", "-j", "2"]);
        assert_eq!(two.status.code(), Some(0), "{}", stderr(&two));
        assert_eq!(std::fs::read(dir.path().join("artifacts/swarm/pso/result.json")).unwrap(), a, "{topology}");
    }
}
