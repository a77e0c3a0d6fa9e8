//! Benchmark: the `gmm` and `gmr` stages as a user runs them — the engine decodes the params and the input, fits or
//! regresses, encodes, hashes and stores the output, and the run waits for its writes to be durable — on three
//! differently shaped data sets from the synthetic tasks:
//!
//! | name | demos × samples | columns | K |
//! |---|---|---|---|
//! | `mouse` | 7 × 200 | (t, x, y) | 5 |
//! | `nao` | 6 × 200 (the Nao arm's gripper) | (t, x, y, z) | 6 |
//! | `obstacle` | 20 × 500 | (t, x, y) | 8 |
//!
//! Each data set is also written to `target/lfd-bench-gmm-NAME.csv` (and `mouse` to `target/lfd-bench-gmm.csv`, the
//! data of `cargo bench --bench learn`) for `benches/peers.py`, which times scikit-learn's `GaussianMixture.fit`
//! with the same settings. Run with `cargo bench --bench stages`. The EM kernel's rate is set beside the machine's
//! peak (the roofline: the data fit in the core's caches, so the bound is arithmetic, not memory).

use pipeline::exec::{Outcome, Quiet, RunOptions, Workspace, execute};
use pipeline::{Port, Registry, StageContext, StageError};
use stages::algo::dtw::resample;
use stages::algo::gmm::{GmmFitParams, GmmInit, fit_gmm};
use stages::algo::synth::{
    Arm, MouseParams, NaoReachParams, ObstacleParams, mouse_demos, nao_reach_demos, obstacle_demos,
};
use stages::types::{Constraints, FrameConstraint};
use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

// The allocator of the `lfd` binary, so that the stages allocate here as they do there.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

struct DataSet {
    name: &'static str,
    k: usize,
    constraints: Constraints,
}

/// Demos (time, positions) resampled to `steps` samples each, as constraints of one `world` frame over t ∈ [0, 1].
fn one_frame(dims: usize, demos: &[(Vec<f64>, Vec<Vec<f64>>)], steps: usize) -> Constraints {
    let per_demo: Vec<stages::types::Rows> = demos
        .iter()
        .map(|(t, ee)| {
            let mut rows = stages::types::Rows::new(dims);
            for p in ee {
                rows.push(p);
            }
            resample(t, &rows, steps).iter().map(|p| p[..dims].to_vec()).collect::<stages::types::Rows>()
        })
        .collect();
    let n = per_demo.len();
    Constraints {
        dims,
        time_secs: (0..steps).map(|k| k as f64 / (steps - 1) as f64).collect(),
        demos_ee: per_demo.clone(),
        frames: vec![FrameConstraint {
            name: "world".into(),
            demos: per_demo,
            origins: vec![vec![0.0; dims]; n],
            axes: vec![],
        }],
    }
}

fn data_sets() -> Vec<DataSet> {
    let mouse: Vec<_> = mouse_demos(&MouseParams { demos: 7, ..MouseParams::default() }, 42)
        .into_iter()
        .map(|d| (d.time_secs, d.ee.iter().map(|p| p.to_vec()).collect()))
        .collect();
    let robot = stages::algo::robot::parse_urdf(include_str!("../experiments/robots/nao.urdf")).expect("Nao URDF");
    let arm = Arm::right(&robot).expect("right arm");
    let nao: Vec<_> = nao_reach_demos(&NaoReachParams::default(), &arm, 42)
        .expect("reachable scenes")
        .into_iter()
        .map(|d| (d.time_secs, d.ee.iter().map(|p| p.to_vec()).collect()))
        .collect();
    let obstacle: Vec<_> = obstacle_demos(&ObstacleParams { demos: 20, ..ObstacleParams::default() }, 42)
        .into_iter()
        .map(|d| (d.time_secs, d.ee.iter().map(|p| p.to_vec()).collect()))
        .collect();
    vec![
        DataSet { name: "mouse", k: 5, constraints: one_frame(2, &mouse, 200) },
        DataSet { name: "nao", k: 6, constraints: one_frame(3, &nao, 200) },
        DataSet { name: "obstacle", k: 8, constraints: one_frame(2, &obstacle, 500) },
    ]
}

/// The samples the `gmm` stage fits: (t, constraint) of every demo, demo after demo.
fn samples(c: &Constraints) -> nalgebra::DMatrix<f64> {
    let f = &c.frames[0];
    stages::algo::select::rows(&c.time_secs, &f.demos, &(0..f.demos.len()).collect::<Vec<_>>())
}

fn write_csv(name: &str, x: &nalgebra::DMatrix<f64>) {
    let header = ["t", "x", "y", "z"][..x.ncols()].join(",");
    let mut csv = format!("{header}\n");
    for r in x.row_iter() {
        let cells: Vec<String> = r.iter().map(f64::to_string).collect();
        let _ = writeln!(csv, "{}", cells.join(","));
    }
    let _ = std::fs::create_dir_all("target");
    let _ = std::fs::write(format!("target/lfd-bench-gmm-{name}.csv"), &csv);
    if name == "mouse" {
        let _ = std::fs::write("target/lfd-bench-gmm.csv", &csv);
    }
}

#[derive(serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct Which {
    set: usize,
}

/// Hands one of the benchmark's data sets to the stages under test.
struct Fixed;
impl stages::TypedStage for Fixed {
    type Params = Which;
    const KIND: &'static str = "fixed_constraints";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "The benchmark's data";
    const INPUTS: &'static [Port] = &[];
    const OUTPUTS: &'static [Port] = &[Port::new::<Constraints>("constraints", "one data set")];
    fn compute(p: &Which, ctx: &StageContext<'_>) -> Result<(), StageError> {
        static SETS: std::sync::OnceLock<Vec<DataSet>> = std::sync::OnceLock::new();
        ctx.output("constraints", &SETS.get_or_init(data_sets)[p.set].constraints)
    }
}

fn experiment(set: usize, k: usize) -> String {
    format!(
        "name: stage-bench
stages:
  c:
    kind: fixed_constraints
    params: {{ set: {set} }}
  gmm:
    kind: gmm
    inputs: {{ constraints: c/constraints }}
    params: {{ components: {k}, init: kmeans, restarts: 1, tol: 1.0e-3, max_iter: 100 }}
  gmr:
    kind: gmr
    inputs: {{ model: gmm/model }}
    params: {{ samples: 200 }}
"
    )
}

fn median(mut xs: Vec<Duration>) -> Duration {
    xs.sort();
    xs[xs.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Floating-point operations of one EM iteration per (sample, component) in D dimensions, as the kernels count
/// them: E-step D² + 3D + 37 (differences, triangular solve, squares, log density, the exponential's reduction and
/// degree-13 polynomial, row maximum, sum and scaling), M-step D² + 5D + 1 (weight sum, weighted means, centred
/// products).
fn flops_per_sample_component(d: usize) -> f64 {
    (2 * d * d + 8 * d + 38) as f64
}

/// The CPU's clock (MHz) from `/proc/cpuinfo`, where there is one.
fn clock_mhz() -> Option<f64> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    info.lines().find(|l| l.starts_with("cpu MHz"))?.split(':').nth(1)?.trim().parse().ok()
}

/// Vector lanes (f64) of the EM loop's copy this CPU runs.
fn lanes() -> (usize, &'static str) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return (8, "AVX-512");
        }
        if std::is_x86_feature_detected!("avx2") {
            return (4, "AVX2");
        }
    }
    (2, "SSE2/NEON")
}

fn main() {
    let mut kinds = stages::all();
    kinds.push(stages::boxed::<Fixed>());
    let registry = Registry::new(kinds);
    let dir = tempfile::tempdir().expect("temp dir");
    println!("stages as the engine runs them (-j 1), medians of 31 fresh runs (nothing cached):");
    for (set, ds) in data_sets().iter().enumerate() {
        let x = samples(&ds.constraints);
        write_csv(ds.name, &x);
        let file = dir.path().join(format!("bench-{set}.yaml"));
        std::fs::write(&file, experiment(set, ds.k)).expect("write");
        let plan = pipeline::load(&file, &[], &registry).expect("valid");
        let (mut gmm, mut gmr, mut runs) = (Vec::new(), Vec::new(), Vec::new());
        let (mut ll, mut iterations) = (0.0, 0);
        for i in 0..31 {
            let ws = Workspace::new(dir.path().join(format!("a{i}")));
            let started = Instant::now();
            let report = execute(&plan, &ws, &RunOptions::new(1, Arc::new(AtomicBool::new(false))), &Quiet);
            runs.push(started.elapsed());
            for (label, o) in report.labels.iter().zip(&report.outcomes) {
                let Outcome::Done(d) = o else { panic!("{label}: {o:?}") };
                match label.as_str() {
                    "gmm" => {
                        gmm.push(d.duration);
                        let bytes = ws.cache.object(&d.outputs[0].hash).expect("read").expect("blob");
                        let set: stages::types::GmmSet = pipeline::Artifact::decode(&bytes).expect("decode");
                        let fit = set.frames[0].fit.as_ref().expect("fit report");
                        ll = fit.log_likelihood;
                        iterations = fit.iterations;
                    }
                    "gmr" => gmr.push(d.duration),
                    _ => {}
                }
            }
            let _ = std::fs::remove_dir_all(dir.path().join(format!("a{i}")));
        }
        // The fit alone, in process, with the stage's settings and seed-independent cost.
        let p = GmmFitParams {
            components: ds.k,
            init: GmmInit::KMeans,
            reg_covar: 1e-6,
            tol: 1e-3,
            max_iter: 100,
            restarts: 1,
        };
        let kernel = median(
            (0..31)
                .map(|_| {
                    let t = Instant::now();
                    std::hint::black_box(fit_gmm(&x, &p, 7).expect("fit"));
                    t.elapsed()
                })
                .collect(),
        );
        let (n, d) = x.shape();
        // The local optimum depends on the k-means++ draw: the log-likelihood per sample over seeds 0-39.
        let mut lls: Vec<f64> =
            (0..40).map(|seed| fit_gmm(&x, &p, seed).expect("fit").1.log_likelihood / n as f64).collect();
        lls.sort_by(f64::total_cmp);
        let flops = flops_per_sample_component(d) * (n * ds.k) as f64 * (iterations as f64 + 1.0);
        println!(
            "  {:<8} {n} × {d}, K = {}: gmm stage {:.2} ms ({iterations} EM iterations, log-likelihood {:.1}, {:.4} per sample); \
             fit alone {:.2} ms; gmr stage (200 query times) {:.3} ms; whole run of the three stages {:.2} ms",
            ds.name,
            ds.k,
            ms(median(gmm)),
            ll,
            ll / n as f64,
            ms(kernel),
            ms(median(gmr)),
            ms(median(runs)),
        );
        println!(
            "           fit over k-means seeds 0-39: log-likelihood per sample median {:.4}, worst {:.4}",
            f64::midpoint(lls[19], lls[20]),
            lls[0]
        );
        let (lanes, isa) = lanes();
        if let Some(mhz) = clock_mhz() {
            // Two multiply and two add pipes of full vector width: 4 operations per cycle per lane (no FMA is used).
            let peak = mhz * 1e6 * 4.0 * lanes as f64;
            let rate = flops / kernel.as_secs_f64();
            println!(
                "           roofline: EM ≈ {:.1} MFLOP in {:.2} ms (k-means init included) = {:.1} GFLOP/s, {:.0} % of the \
                 {:.0} GFLOP/s arithmetic peak ({isa}, {lanes} lanes × 4 add/mul per cycle at {:.0} MHz)",
                flops / 1e6,
                ms(kernel),
                rate / 1e9,
                100.0 * rate / peak,
                peak / 1e9,
                mhz
            );
        }
    }
}
