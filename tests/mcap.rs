//! Robot logs end to end: `lfd convert` writes CSV demos as MCAP, `load_mcap` reads them into the same demos,
//! `export_mcap` writes a learned motion that `load_mcap` reads back to the same numbers, and a damaged log is an
//! exit-2 error naming the file.

mod common;

use common::{lfd, project, stderr};
use std::path::Path;

#[test]
fn converted_logs_load_to_the_same_demos_as_their_csv() {
    let dir = project();
    for chunks in ["zstd", "lz4", "uncompressed"] {
        let out = lfd(
            dir.path(),
            &[
                "convert",
                "data/demo-01.csv",
                "data/demo-02.csv",
                "data/demo-03.csv",
                "--out",
                chunks,
                "--chunks",
                chunks,
            ],
        );
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    }
    // Refuses to overwrite.
    let again = lfd(dir.path(), &["convert", "data/demo-01.csv", "--out", "zstd"]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("exists"), "{}", stderr(&again));
    let yaml = |files: &str| {
        format!(
            "name: m\nstages:\n  demos:\n    kind: load_mcap\n    params:\n      files: {files}\n      dims: 2\n      end_effector: {{ topic: /ee_pose }}\n      objects: {{ file: {{ topic: /objects/file }}, bin: {{ topic: /objects/bin }} }}\n"
        )
    };
    let csv = "name: c\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n";
    std::fs::write(dir.path().join("c.yaml"), csv).unwrap();
    assert_eq!(lfd(dir.path(), &["run", "c.yaml"]).status.code(), Some(0));
    let from_csv: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/c/demos/demos.json")).unwrap()).unwrap();
    for chunks in ["zstd", "lz4", "uncompressed"] {
        std::fs::write(dir.path().join(format!("{chunks}.yaml")), yaml(&format!("{chunks}/*.mcap"))).unwrap();
        let out = lfd(dir.path(), &["run", &format!("{chunks}.yaml")]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let mut from_log: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/m/demos/demos.json")).unwrap()).unwrap();
        // Everything but the names (the files) is equal, number for number.
        for (k, d) in from_log["demos"].as_array_mut().unwrap().iter_mut().enumerate() {
            assert_eq!(d["name"], format!("{chunks}/demo-0{}.mcap", k + 1));
            d["name"] = from_csv["demos"][k]["name"].clone();
        }
        assert_eq!(from_log, from_csv, "{chunks}");
    }
}

#[test]
fn an_exported_motion_reads_back_to_the_same_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::create_dir_all(dir.path().join("data")).unwrap();
    std::fs::copy(root.join("experiments/data/rollover/demo-01.csv"), dir.path().join("data/demo-01.csv")).unwrap();
    let yaml = "name: x\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  pca:\n    kind: pca\n    inputs: { demos: demos/demos }\n  points:\n    kind: control_points\n    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos }\n  servo:\n    kind: servo_trajectory\n    inputs: { points: points/points }\n  log:\n    kind: export_mcap\n    inputs: { trajectory: servo/trajectory }\n  text:\n    kind: export_servo_text\n    inputs: { trajectory: servo/trajectory }\n";
    std::fs::write(dir.path().join("x.yaml"), yaml).unwrap();
    let out = lfd(dir.path(), &["run", "x.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let log = dir.path().join("artifacts/x/log/log.mcap");
    assert!(std::fs::read(&log).unwrap().starts_with(b"\x89MCAP0\r\n"));
    std::fs::create_dir_all(dir.path().join("back")).unwrap();
    std::fs::copy(&log, dir.path().join("back/log.mcap")).unwrap();
    let back = "name: back\nstages:\n  demos:\n    kind: load_mcap\n    params: { files: back/*.mcap, joints: { topic: /joint_states } }\n";
    std::fs::write(dir.path().join("y.yaml"), back).unwrap();
    let out = lfd(dir.path(), &["run", "y.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let servo: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/x/servo/trajectory.json")).unwrap()).unwrap();
    let demos: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/back/demos/demos.json")).unwrap()).unwrap();
    assert_eq!(demos["joint_names"], servo["joint_names"]);
    let demo = &demos["demos"][0];
    // Angles bit for bit; times to the nanosecond (the resolution of ROS and MCAP time).
    assert_eq!(demo["joints"], servo["positions"]);
    let (a, b) = (demo["time_secs"].as_array().unwrap(), servo["time_secs"].as_array().unwrap());
    assert_eq!(a.len(), b.len());
    let t0 = b[0].as_f64().unwrap();
    for (x, y) in a.iter().zip(b) {
        assert!((x.as_f64().unwrap() - (y.as_f64().unwrap() - t0)).abs() <= 1e-9, "{x} vs {y}");
    }
    // The robot's servo text log reads back bit for bit, times included.
    std::fs::create_dir_all(dir.path().join("text")).unwrap();
    std::fs::copy(dir.path().join("artifacts/x/text/servo.txt"), dir.path().join("text/demo-01.txt")).unwrap();
    let text = "name: text\nstages:\n  demos:\n    kind: load_robot_text\n    params: { files: text/*.txt }\n";
    std::fs::write(dir.path().join("text.yaml"), text).unwrap();
    let out = lfd(dir.path(), &["run", "text.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let demos: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/text/demos/demos.json")).unwrap()).unwrap();
    assert_eq!(demos["joint_names"], servo["joint_names"]);
    assert_eq!(demos["demos"][0]["joints"], servo["positions"]);
    assert_eq!(demos["demos"][0]["time_secs"], servo["time_secs"]);
}

#[test]
fn a_simulated_run_exports_every_link_on_tf_and_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for d in ["data", "robots"] {
        std::fs::create_dir_all(dir.path().join(d)).unwrap();
    }
    std::fs::copy(root.join("experiments/data/rollover/demo-01.csv"), dir.path().join("data/demo-01.csv")).unwrap();
    std::fs::copy(root.join("experiments/robots/nao.urdf"), dir.path().join("robots/nao.urdf")).unwrap();
    let yaml = "name: s\nstages:\n  demos:\n    kind: load_demos\n    params: { files: data/*.csv }\n  sim:\n    kind: simulate\n    inputs: { demos: demos/demos }\n    params: { robot: robots/nao.urdf, initial: back, hold_secs: 0.1 }\n  log:\n    kind: export_mcap\n    inputs: { run: sim/run }\n";
    std::fs::write(dir.path().join("s.yaml"), yaml).unwrap();
    let out = lfd(dir.path(), &["run", "s.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    std::fs::create_dir_all(dir.path().join("back")).unwrap();
    std::fs::copy(dir.path().join("artifacts/s/log/log.mcap"), dir.path().join("back/run.mcap")).unwrap();
    // The torso and the head, each as the child of `world` in the TF tree.
    let back = "name: back\nstages:\n  demos:\n    kind: load_mcap\n    params: { files: back/*.mcap, end_effector: { parent: world, child: torso }, objects: { head: { parent: world, child: Head } }, orientation: true }\n";
    std::fs::write(dir.path().join("b.yaml"), back).unwrap();
    let out = lfd(dir.path(), &["run", "b.yaml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/s/sim/run.json")).unwrap()).unwrap();
    let demos: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("artifacts/back/demos/demos.json")).unwrap()).unwrap();
    let names: Vec<&str> = run["link_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    let (torso, head) =
        (names.iter().position(|n| *n == "torso").unwrap(), names.iter().position(|n| *n == "Head").unwrap());
    let demo = &demos["demos"][0];
    let poses = run["poses"].as_array().unwrap();
    assert_eq!(demo["ee"].as_array().unwrap().len(), poses.len());
    for (i, state) in poses.iter().enumerate() {
        let p = |link: usize, k: usize| state[link][k].as_f64().unwrap();
        let ee = &demo["ee"][i];
        let head_at = &demo["objects"][0][i];
        for k in 0..3 {
            // Bit for bit: composing with the identity changes no position.
            assert_eq!(ee[k].as_f64().unwrap(), p(torso, k), "state {i}");
            assert_eq!(head_at[k].as_f64().unwrap(), p(head, k), "state {i}");
        }
        // Orientations come back normalized: the simulator's f32 quaternions are unit only to about 10⁻⁶.
        for k in 0..4 {
            assert!((demo["ee_orientation"][i][k].as_f64().unwrap() - p(torso, 3 + k)).abs() < 1e-5, "state {i}");
        }
    }
}

#[test]
fn a_damaged_log_is_invalid_and_names_the_file() {
    let dir = project();
    let out = lfd(dir.path(), &["convert", "data/demo-01.csv", "--out", "logs"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let bytes = std::fs::read(dir.path().join("logs/demo-01.mcap")).unwrap();
    std::fs::write(dir.path().join("logs/demo-01.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let yaml = "name: m\nstages:\n  demos:\n    kind: load_mcap\n    params: { files: logs/*.mcap, dims: 2, end_effector: { topic: /ee_pose } }\n";
    std::fs::write(dir.path().join("m.yaml"), yaml).unwrap();
    let out = lfd(dir.path(), &["run", "m.yaml"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("`logs/demo-01.mcap`: the file is damaged or cut short"), "{}", stderr(&out));
    assert!(!dir.path().join("artifacts/m/demos/demos.json").exists());
}
