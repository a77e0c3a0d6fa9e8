//! Benchmark: the simulated Nao (`algo::sim`, rapier3d multibody, 200 Hz): steps per second and the real-time
//! factor on one core, standing still and playing the roll-over demo; and the report's 30-simulation PSO
//! (`experiments/rollover-pso.yaml`) as the engine runs it at -j 1 and -j 2. Run with `cargo bench --bench sim`.

use pipeline::Registry;
use pipeline::exec::{Outcome, Quiet, RunOptions, Workspace, execute};
use stages::algo::sim::{InitialPose, Settings, simulate};
use stages::types::ServoTrajectory;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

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
    let s = Settings::default();
    for (name, traj, initial) in [
        ("standing still", &standing, InitialPose::Standing),
        ("roll-over demo from the back", &rollover, InitialPose::Back),
    ] {
        let times: Vec<Duration> = (0..5)
            .map(|_| {
                let t = Instant::now();
                simulate(&urdf, traj, initial, &s).expect("simulates");
                t.elapsed()
            })
            .collect();
        let secs = traj.time_secs.last().copied().unwrap_or(0.0) + s.settle_secs + s.hold_secs;
        let steps = secs * s.step_hz;
        let m = median(times).as_secs_f64();
        println!(
            "{name}: {secs:.2} s simulated ({steps:.0} steps) in {:.1} ms: {:.0} steps/s, {:.1}x real time",
            m * 1e3,
            steps / m,
            secs / m
        );
    }
    let registry = Registry::new(stages::all());
    let plan = pipeline::load(std::path::Path::new("experiments/rollover-pso.yaml"), &[], &registry).expect("valid");
    let dir = tempfile::tempdir().expect("temp dir");
    for jobs in [1, 2] {
        let ws = Workspace::new(dir.path().join(format!("j{jobs}")));
        let t = Instant::now();
        let report = execute(&plan, &ws, &RunOptions::new(jobs, Arc::new(AtomicBool::new(false))), &Quiet);
        let wall = t.elapsed();
        let pso = plan.order().into_iter().find(|&n| plan.graph[n].stage_id == "pso").expect("pso stage");
        let Outcome::Done(d) = &report.outcomes[pso.index()] else { panic!("{:?}", report.outcomes[pso.index()]) };
        println!(
            "rollover-pso (30 simulations) at -j {jobs}: pso stage {:.2} s, whole run {:.2} s",
            d.duration.as_secs_f64(),
            wall.as_secs_f64()
        );
    }
}
