//! Benchmark: the simulated Nao (`algo::sim`, 200 Hz): steps per second and the real-time factor on one core,
//! standing still and playing the roll-over demo, with multibody joints (what lfd uses) and with impulse joints
//! (for comparison: their speed, how far their joints open, how well they track); and the report's 30-simulation
//! PSO (`experiments/rollover-pso.yaml`) and a 12-particle swarm of the same search as the engine runs them at
//! -j 1 and -j 2 (three runs each: median and slowest, and the same results every time); and how the results and
//! the speed move with the step and the solver's substeps (the hand-set walk of `walk-baseline` and the roll-over
//! demo, against a 3,200 Hz reference). Run with `cargo bench --bench sim`; `cargo bench --bench sim -- pso` runs
//! only the PSO part.

use pipeline::Registry;
use pipeline::exec::{Outcome, Quiet, RunOptions, Workspace, execute};
use stages::algo::sim::{InitialPose, Joints, Settings, simulate};
use stages::types::ServoTrajectory;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// Runs of each PSO bench at each thread count.
const PSO_REPEATS: usize = 3;

fn median(mut xs: Vec<Duration>) -> Duration {
    xs.sort();
    xs[xs.len() / 2]
}

fn main() {
    let urdf = std::fs::read_to_string("experiments/robots/nao.urdf").expect("run from the project root");
    let standing = ServoTrajectory {
        time_secs: vec![0.0, 5.0],
        joint_names: vec!["HeadYaw".into()],
        positions: vec![vec![0.0], vec![0.0]],
    };
    let csv = std::fs::read_to_string("experiments/data/rollover/demo-01.csv").expect("the roll-over demo");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().expect("number")).collect()).collect();
    let rollover = ServoTrajectory {
        time_secs: rows.iter().map(|r| r[0]).collect(),
        joint_names: header[1..].iter().map(|h| h.trim_start_matches("j.").to_owned()).collect(),
        positions: rows.iter().map(|r| r[1..].to_vec()).collect(),
    };
    if std::env::args().skip(1).any(|a| a == "pso") {
        return pso();
    }
    for joints in [Joints::Multibody, Joints::Impulse] {
        let s = Settings { joints, ..Settings::default() };
        for (name, traj, initial) in [
            ("standing still", &standing, InitialPose::Standing),
            ("roll-over demo from the back", &rollover, InitialPose::Back),
        ] {
            let mut last = None;
            let times: Vec<Duration> = (0..5)
                .map(|_| {
                    let t = Instant::now();
                    last = Some(simulate(&urdf, traj, initial, &s).expect("simulates"));
                    t.elapsed()
                })
                .collect();
            let run = last.expect("ran");
            let secs = traj.time_secs.last().copied().unwrap_or(0.0) + s.settle_secs + s.hold_secs;
            let steps = secs * s.step_hz;
            let m = median(times).as_secs_f64();
            println!(
                "{joints:?}, {name}: {secs:.2} s simulated ({steps:.0} steps) in {:.1} ms: {:.0} steps/s, {:.1}x real \
                 time; joints open by up to {:.2} mm, tracking RMS {:.4} rad, head at {:.3} m at the end",
                m * 1e3,
                steps / m,
                secs / m,
                run.joint_gap_max * 1e3,
                run.tracking_rms,
                run.head_height.last().copied().unwrap_or(0.0)
            );
        }
    }
    steps_and_substeps(&urdf, &rollover);
    pso();
}

/// The report's 30-simulation PSO and a 12-particle swarm at -j 1 and -j 2.
fn pso() {
    let registry = Registry::new(stages::all());
    let dir = tempfile::tempdir().expect("temp dir");
    for (label, overrides) in [
        ("rollover-pso (30 simulations)", vec![]),
        (
            "rollover-pso with 12 particles x 3 iterations (36 simulations)",
            vec!["pso.particles=12".to_owned(), "pso.iterations=3".to_owned()],
        ),
    ] {
        let plan = pipeline::load(std::path::Path::new("experiments/rollover-pso.yaml"), &overrides, &registry)
            .expect("valid");
        // Each run in a fresh workspace (no cache), -j 1 and -j 2 taking turns so that a slow spell of the
        // machine falls on both.
        let pso = plan.order().into_iter().find(|&n| plan.graph[n].stage_id == "pso").expect("pso stage");
        let mut secs = [Vec::new(), Vec::new()];
        let mut first: Option<Vec<_>> = None;
        for repeat in 0..PSO_REPEATS {
            for (slot, jobs) in [1, 2].into_iter().enumerate() {
                let ws = Workspace::new(dir.path().join(format!("{}-j{jobs}-{repeat}", overrides.len())));
                let report = execute(&plan, &ws, &RunOptions::new(jobs, Arc::new(AtomicBool::new(false))), &Quiet);
                let Outcome::Done(d) = &report.outcomes[pso.index()] else {
                    panic!("{:?}", report.outcomes[pso.index()])
                };
                assert!(!d.hit, "{label}: a fresh workspace has no cache");
                secs[slot].push(d.duration);
                let hashes: Vec<_> = d.outputs.iter().map(|o| o.hash).collect();
                assert_eq!(
                    first.get_or_insert_with(|| hashes.clone()),
                    &hashes,
                    "{label}: -j {jobs} gave other results"
                );
                println!("{label} at -j {jobs}, run {}: pso stage {:.2} s", repeat + 1, d.duration.as_secs_f64());
            }
        }
        // (median, slowest) in seconds.
        let [one, two] = secs.map(|xs| {
            let slowest = xs.iter().max().copied().unwrap_or_default().as_secs_f64();
            (median(xs).as_secs_f64(), slowest)
        });
        println!(
            "{label}: median {:.2} s at -j 1 (slowest {:.2}), {:.2} s at -j 2 (slowest {:.2}) over {PSO_REPEATS} runs",
            one.0, one.1, two.0, two.1
        );
        println!(
            "{label}: -j 2 gives {:.2}x the throughput of -j 1 (medians), the same results in every run",
            one.0 / two.0
        );
    }
}

/// The torso's travel along +x from the trajectory's start to the end of the run (m).
fn forward_travel(run: &stages::algo::sim::Run) -> f64 {
    let torso = run.link_names.iter().position(|n| n == "torso").expect("a torso");
    let start = run.time_secs.iter().position(|t| *t >= 0.0).expect("a start");
    run.poses.last().expect("states")[torso][0] - run.poses[start][torso][0]
}

/// The largest distance between a link in `run` and the same link at the same recorded time in `reference` (m).
fn worst_link_gap(run: &stages::algo::sim::Run, reference: &stages::algo::sim::Run) -> f64 {
    run.poses
        .iter()
        .zip(&reference.poses)
        .flat_map(|(a, b)| a.iter().zip(b))
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

/// Step rate and substeps against speed and result: the hand-set walk from standing (forward travel, tracking
/// error) and the roll-over demo from the back (every link's largest distance from a 400 Hz x 8 reference run).
fn steps_and_substeps(urdf: &str, rollover: &ServoTrajectory) {
    use stages::algo::gait::{Legs, Walk, trajectory};
    let robot = stages::algo::robot::parse_urdf(urdf).expect("the Nao");
    let legs = Legs::of(&robot).expect("legs");
    let limits = |n: &str| robot.joint(n).map(|k| (robot.joints[k].lower(), robot.joints[k].upper()));
    let walk = trajectory(&Walk::default(), &legs, &limits).expect("the hand-set walk");
    let at = |step_hz: f64, substeps: usize| Settings { step_hz, substeps, ..Settings::default() };
    let reference_walk = simulate(urdf, &walk, InitialPose::Standing, &at(400.0, 8)).expect("simulates");
    let reference_roll = simulate(urdf, rollover, InitialPose::Back, &at(400.0, 8)).expect("simulates");
    println!(
        "steps and substeps (reference 400 Hz x 8 substeps: the walk travels {:.4} m, tracking RMS {:.4} rad):",
        forward_travel(&reference_walk),
        reference_walk.tracking_rms
    );
    for (step_hz, substeps) in [(200.0, 4), (400.0, 4), (200.0, 8), (200.0, 3), (200.0, 2), (100.0, 4), (200.0, 1)] {
        let s = at(step_hz, substeps);
        let t = Instant::now();
        let w = simulate(urdf, &walk, InitialPose::Standing, &s).expect("simulates");
        let secs = t.elapsed().as_secs_f64();
        let r = simulate(urdf, rollover, InitialPose::Back, &s).expect("simulates");
        let simulated = walk.time_secs.last().copied().unwrap_or(0.0) + s.settle_secs + s.hold_secs;
        println!(
            "  {step_hz:.0} Hz x {substeps} (substep 1/{:.0} s){}: walk {:.1}x real time, travels {:.4} m, tracking \
             RMS {:.4} rad; roll-over demo's links at most {:.1} mm from the reference",
            step_hz * substeps as f64,
            if (step_hz, substeps) == (200.0, stages::algo::sim::DEFAULT_SUBSTEPS) { " [default]" } else { "" },
            simulated / secs,
            forward_travel(&w),
            w.tracking_rms,
            worst_link_gap(&r, &reference_roll) * 1e3
        );
    }
}
