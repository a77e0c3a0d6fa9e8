//! The simulator end to end: a trajectory naming a joint the robot lacks is an exit-2 error naming it, and a swarm
//! scored by simulation is bit-identical at -j 1 and -j 2.

mod common;

use common::{lfd, stderr};
use std::path::Path;

fn project(yaml: &str, csv: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(".git"), "").unwrap();
    std::fs::create_dir_all(dir.path().join("data")).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::copy(root.join("experiments/robots/nao.urdf"), dir.path().join("nao.urdf")).unwrap();
    std::fs::write(dir.path().join("data/demo-01.csv"), csv).unwrap();
    std::fs::write(dir.path().join("exp.yaml"), yaml).unwrap();
    dir
}

#[test]
fn a_trajectory_for_a_joint_the_robot_lacks_is_invalid_and_named() {
    let yaml = "name: sim\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  replay:\n    kind: simulate\n    inputs: { demos: demos/demos }\n    params: { robot: nao.urdf, initial: back }\n";
    let dir = project(yaml, "t,j.HeadYaw,j.Tail\n0,0,0\n0.5,0.1,0.2\n");
    let out = lfd(dir.path(), &["run", "exp.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("joint `Tail` of the trajectory is not a moving joint of the robot"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("artifacts/sim/replay/run.json").exists());
}

#[test]
fn a_swarm_scored_by_simulation_is_identical_at_j1_and_j2() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let csv = std::fs::read_to_string(root.join("experiments/data/rollover/demo-01.csv")).unwrap();
    let yaml = "name: sim\nseed: 4\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  pca:\n    kind: pca\n    inputs: { demos: demos/demos }\n  points:\n    kind: control_points\n    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos }\n  pso:\n    kind: pso\n    inputs: { start: points/points }\n    params: { fitness: { sim: rollover, robot: nao.urdf, initial: back }, goal: maximize, particles: 2, iterations: 2, span: 0.5 }\n";
    let dir = project(yaml, &csv);
    let one = lfd(dir.path(), &["run", "exp.yaml", "-j", "1"]);
    assert_eq!(one.status.code(), Some(0), "{}", stderr(&one));
    let a = std::fs::read(dir.path().join("artifacts/sim/pso/result.json")).unwrap();
    std::fs::remove_dir_all(dir.path().join("artifacts")).unwrap();
    let two = lfd(dir.path(), &["run", "exp.yaml", "-j", "2"]);
    assert_eq!(two.status.code(), Some(0), "{}", stderr(&two));
    assert_eq!(std::fs::read(dir.path().join("artifacts/sim/pso/result.json")).unwrap(), a);
    let r: serde_json::Value = serde_json::from_slice(&a).unwrap();
    assert_eq!((r["evaluations"].as_u64(), r["failed"].as_u64()), (Some(4), Some(0)));
    let best = r["best_fitness"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&best), "{best}");
}
