//! `lfd generate`: writes synthetic demonstration CSVs (mouse task, obstacle task) from a seed, for shipping as data.

use crate::cli::Code;
use stages::algo::synth::{MouseParams, ObstacleParams, SynthDemo, mouse_demos, obstacle_demos, to_csv};
use std::path::Path;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Task {
    /// Pointer from a random start to the file, then carrying the file to the bin.
    Mouse,
    /// Passing over an obstacle of a given height and tilt on the way to a goal.
    Obstacle,
}

pub struct Options<'a> {
    pub task: Task,
    pub demos: usize,
    pub seed: u64,
    pub height: Option<f64>,
    pub tilt: Option<f64>,
    pub out: &'a Path,
}

pub fn run(o: &Options<'_>) -> anyhow::Result<Code> {
    let demos: Vec<SynthDemo> = match o.task {
        Task::Mouse => {
            let p = MouseParams { demos: o.demos, ..MouseParams::default() };
            if let Err(e) = p.check() {
                eprintln!("error: {e}");
                return Ok(Code::Invalid);
            }
            mouse_demos(&p, o.seed)
        }
        Task::Obstacle => {
            let d = ObstacleParams::default();
            let p = ObstacleParams {
                demos: o.demos,
                height: o.height.unwrap_or(d.height),
                tilt: o.tilt.unwrap_or(d.tilt),
                ..d
            };
            if let Err(e) = p.check() {
                eprintln!("error: {e}");
                return Ok(Code::Invalid);
            }
            obstacle_demos(&p, o.seed)
        }
    };
    for (i, demo) in demos.iter().enumerate() {
        let path = o.out.join(format!("demo-{:02}.csv", i + 1));
        pipeline::fsutil::write_atomic(&path, to_csv(demo).as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    Ok(Code::Ok)
}
