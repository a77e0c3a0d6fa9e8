//! Benchmark: the particle swarm's own cost per evaluation, where a user feels it (the `pso` stage as the engine
//! runs it: params, the swarm, the trace and log of every evaluation, the figure, encoding and storing) and the
//! swarm loop alone, on the workload of `experiments/pso-benchmarks.yaml` (Rastrigin-10D, 30 particles × 200
//! iterations). Run with `cargo bench --bench pso`; `benches/peers.py` times pyswarms' `GlobalBestPSO` on it.

use pipeline::Registry;
use pipeline::exec::{Outcome, Quiet, RunOptions, Workspace, execute};
use stages::algo::pso::{Benchmark, Settings, Stop, Swarm};
use std::hint::black_box;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

const EXPERIMENT: &str = "\
name: pso-bench
stages:
  rastrigin:
    kind: pso
    params: { fitness: { benchmark: rastrigin }, dims: 10, lower: -5.12, upper: 5.12, particles: 30, iterations: 200 }
";

const EVALUATIONS: f64 = 6000.0;

fn median(mut xs: Vec<Duration>) -> Duration {
    xs.sort();
    xs[xs.len() / 2]
}

fn main() {
    let registry = Registry::new(stages::all());
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("bench.yaml");
    std::fs::write(&file, EXPERIMENT).expect("write");
    let plan = pipeline::load(&file, &[], &registry).expect("valid");
    let mut stage = Vec::new();
    for i in 0..21 {
        let ws = Workspace::new(dir.path().join(format!("a{i}")));
        let report = execute(&plan, &ws, &RunOptions::new(1, Arc::new(AtomicBool::new(false))), &Quiet);
        let Outcome::Done(d) = &report.outcomes[0] else { panic!("{:?}", report.outcomes[0]) };
        stage.push(d.duration);
        let _ = std::fs::remove_dir_all(dir.path().join(format!("a{i}")));
    }
    let mut swarm_only = Vec::new();
    for seed in 0..51 {
        let t = Instant::now();
        let mut s = Swarm::new(Settings::default(), vec![-5.12; 10], vec![5.12; 10], None, seed);
        let stop = Stop { max_evaluations: 6000, patience: None, tol: 0.0, target: None };
        loop {
            let values: Vec<f64> = s.x.iter().map(|x| Benchmark::Rastrigin.eval(black_box(x))).collect();
            if s.observe(&values, &stop).is_some() {
                break;
            }
        }
        black_box(s.best());
        swarm_only.push(t.elapsed());
    }
    let us = |d: Duration| d.as_secs_f64() / EVALUATIONS * 1e6;
    let (st, sw) = (median(stage), median(swarm_only));
    println!("pso Rastrigin-10D, 30 particles x 200 iterations (6,000 evaluations), -j 1:");
    println!(
        "  the stage as the engine runs it (median of 21): {:.2} ms, {:.3} us per evaluation",
        st.as_secs_f64() * 1e3,
        us(st)
    );
    println!(
        "  the swarm loop alone (median of 51):            {:.2} ms, {:.3} us per evaluation",
        sw.as_secs_f64() * 1e3,
        us(sw)
    );
}
