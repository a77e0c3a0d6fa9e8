//! Helpers shared by the end-to-end test files: a temp project with the shipped 3-demo mouse data, and running the binary.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// A small experiment over `data/*.csv`: load and align.
pub const EXPERIMENT: &str = "\
name: demo
seed: 5
stages:
  demos:
    kind: load_demos
    params: { files: data/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 40, method: resample }
";

/// Writes `exp.yaml` and `data/` (the shipped 3-demo mouse set) into `dir`.
pub fn project_in(dir: &Path) {
    std::fs::create_dir_all(dir.join("data")).unwrap();
    std::fs::write(dir.join("exp.yaml"), EXPERIMENT).unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/data/mouse-3");
    for entry in std::fs::read_dir(shipped).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, dir.join("data").join(p.file_name().unwrap())).unwrap();
    }
}

pub fn project() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    project_in(dir.path());
    dir
}

pub fn lfd(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lfd")).args(args).current_dir(dir).env_remove("LFD_ARTIFACTS").output().unwrap()
}

/// Copies the folder `from` and everything in it to `to`.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every file under `dir` (recursively, links not followed), sorted.
pub fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path());
            }
        }
    }
    out.sort();
    out
}
