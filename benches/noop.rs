//! Benchmark: time of a no-op rerun (everything cached) for a 9-stage and a 90-stage experiment,
//! in process (load + plan + execute) and as a whole `lfd run` process. Run with `cargo bench --bench noop`.

use pipeline::exec::{Quiet, RunOptions, Workspace, execute};
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

fn experiment(stages: usize) -> String {
    let mut y = format!(
        "name: noop-{stages}\nseed: 1\nstages:\n  demos:\n    kind: load_demos\n    params: {{ files: data/*.csv }}\n"
    );
    for i in 1..stages {
        let input = if i == 1 { "demos/demos".to_owned() } else { format!("s{}/demos", i - 1) };
        let _ = writeln!(
            y,
            "  s{i}:\n    kind: align\n    inputs: {{ demos: {input} }}\n    params: {{ samples: 50, method: resample }}"
        );
    }
    y
}

fn median(mut xs: Vec<Duration>) -> Duration {
    xs.sort();
    xs[xs.len() / 2]
}

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::create_dir(dir.path().join("data")).expect("data dir");
    for entry in std::fs::read_dir("experiments/data/mouse-3").expect("shipped demos") {
        let p = entry.expect("entry").path();
        std::fs::copy(&p, dir.path().join("data").join(p.file_name().expect("name"))).expect("copy");
    }
    let registry = stages::registry();
    let ws = Workspace::new(dir.path().join("artifacts"));
    let options = RunOptions::new(2, Arc::new(AtomicBool::new(false)));
    println!("no-op rerun (all cache hits), median of 30:");
    let mut per_stage = Vec::new();
    for stages in [9, 90] {
        let file = dir.path().join(format!("noop-{stages}.yaml"));
        std::fs::write(&file, experiment(stages)).expect("write experiment");
        let plan = pipeline::load(&file, &[], &registry).expect("valid");
        assert!(execute(&plan, &ws, &options, &Quiet).succeeded());
        let in_process = median(
            (0..30)
                .map(|_| {
                    let t = Instant::now();
                    let plan = pipeline::load(&file, &[], &registry).expect("valid");
                    let report = execute(&plan, &ws, &options, &Quiet);
                    assert!(report.outcomes.iter().all(|o| matches!(o, pipeline::exec::Outcome::Done(d) if d.hit)));
                    t.elapsed()
                })
                .collect(),
        );
        let process = median((0..30).map(|_| time_process(dir.path(), &file)).collect());
        per_stage.push((stages, in_process, process));
        println!(
            "  {stages:>3} stages: in process {:>8.2} ms, `lfd run` process {:>8.2} ms",
            in_process.as_secs_f64() * 1e3,
            process.as_secs_f64() * 1e3
        );
    }
    let (a, b) = (per_stage[0], per_stage[1]);
    let extra = (b.2.as_secs_f64() - a.2.as_secs_f64()) / f64::from(u32::try_from(b.0 - a.0).unwrap_or(1)) * 1e3;
    println!("  per extra stage (process): {extra:.3} ms");
}

fn time_process(dir: &Path, file: &Path) -> Duration {
    let t = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["run", &file.to_string_lossy()])
        .current_dir(dir)
        .env_remove("LFD_ARTIFACTS")
        .output()
        .expect("run lfd");
    assert!(out.status.success());
    t.elapsed()
}
