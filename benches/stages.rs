//! Benchmark: the `gmm` and `gmr` stages as a user runs them — the engine decodes the params and the input,
//! fits or regresses, encodes, hashes and stores the output — on the data of `cargo bench --bench learn`
//! (7 mouse demos × 200 samples of (t, x, y)). Run with `cargo bench --bench stages`; `benches/peers.py` times
//! scikit-learn's `GaussianMixture.fit` and gmr's `predict` on the same data.

use pipeline::exec::{Outcome, Quiet, RunOptions, Workspace, execute};
use pipeline::{Port, Registry, StageContext, StageError};
use stages::algo::dtw::resample;
use stages::algo::synth::{MouseParams, mouse_demos};
use stages::types::{Constraints, FrameConstraint};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// The 7 demos as task-space constraints of one `world` frame, time normalized to [0, 1].
fn constraints() -> Constraints {
    let demos = mouse_demos(&MouseParams { demos: 7, ..MouseParams::default() }, 42);
    let per_demo: Vec<Vec<Vec<f64>>> = demos
        .iter()
        .map(|d| {
            let ee: stages::types::Rows = d.ee.iter().collect();
            resample(&d.time_secs, &ee, 200).iter().map(|p| vec![p[0], p[1]]).collect()
        })
        .collect();
    let n = per_demo.len();
    Constraints {
        dims: 2,
        time_secs: (0..200).map(|k| f64::from(k) / 199.0).collect(),
        demos_ee: per_demo.clone(),
        frames: vec![FrameConstraint {
            name: "world".into(),
            demos: per_demo,
            origins: vec![vec![0.0, 0.0]; n],
            axes: vec![],
        }],
    }
}

#[derive(serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
struct NoParams {}

/// Hands the benchmark's constraints to the stages under test.
struct Fixed;
impl stages::TypedStage for Fixed {
    type Params = NoParams;
    const KIND: &'static str = "fixed_constraints";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "The benchmark's data";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Constraints>("constraints", "7 demos × 200 samples")];
    fn compute(_: &NoParams, ctx: &StageContext<'_>) -> Result<(), StageError> {
        ctx.output("constraints", &constraints())
    }
}

const EXPERIMENT: &str = "\
name: stage-bench
stages:
  c:
    kind: fixed_constraints
  gmm:
    kind: gmm
    inputs: { constraints: c/constraints }
    params: { components: 5, init: kmeans, restarts: 1, tol: 1.0e-3, max_iter: 100 }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: 200 }
";

fn median(mut xs: Vec<Duration>) -> Duration {
    xs.sort();
    xs[xs.len() / 2]
}

fn main() {
    let mut kinds = stages::all();
    kinds.push(stages::boxed::<Fixed>());
    let registry = Registry::new(kinds);
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("bench.yaml");
    std::fs::write(&file, EXPERIMENT).expect("write");
    let plan = pipeline::load(&file, &[], &registry).expect("valid");
    let (mut gmm, mut gmr) = (Vec::new(), Vec::new());
    let mut ll = 0.0;
    for i in 0..31 {
        // A fresh workspace each time: every stage computes (nothing is a cache hit).
        let ws = Workspace::new(dir.path().join(format!("a{i}")));
        let report = execute(&plan, &ws, &RunOptions::new(1, Arc::new(AtomicBool::new(false))), &Quiet);
        for (label, o) in report.labels.iter().zip(&report.outcomes) {
            let Outcome::Done(d) = o else { panic!("{label}: {o:?}") };
            match label.as_str() {
                "gmm" => {
                    gmm.push(d.duration);
                    let bytes = ws.cache.object(&d.outputs[0].hash).expect("read").expect("blob");
                    let set: stages::types::GmmSet = pipeline::Artifact::decode(&bytes).expect("decode");
                    ll = set.frames[0].fit.as_ref().map_or(f64::NAN, |f| f.log_likelihood) / 1400.0;
                }
                "gmr" => gmr.push(d.duration),
                _ => {}
            }
        }
        let _ = std::fs::remove_dir_all(dir.path().join(format!("a{i}")));
    }
    println!("stages as the engine runs them (-j 1), median of 31, 1,400 × (t, x, y):");
    println!(
        "  gmm K = 5, k-means init, 1 start, tol 1e-3: {:.2} ms (log-likelihood per sample {ll:.4})",
        median(gmm).as_secs_f64() * 1e3
    );
    println!("  gmr 200 query times:                        {:.3} ms", median(gmr).as_secs_f64() * 1e3);
}
