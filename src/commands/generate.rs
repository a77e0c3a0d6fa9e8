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
    /// Replace files that already exist.
    pub force: bool,
}

pub fn run(o: &Options<'_>) -> anyhow::Result<Code> {
    let demos: Vec<SynthDemo> = match o.task {
        Task::Mouse => {
            let p = MouseParams { demos: o.demos, ..MouseParams::default() };
            if let Err(e) = p.check() {
                say!("error: {e}");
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
                say!("error: {e}");
                return Ok(Code::Invalid);
            }
            obstacle_demos(&p, o.seed)
        }
    };
    let paths: Vec<_> = (0..demos.len()).map(|i| o.out.join(format!("demo-{:02}.csv", i + 1))).collect();
    if !o.force
        && let Some(existing) = paths.iter().find(|p| std::fs::symlink_metadata(p).is_ok())
    {
        say!("error: `{}` exists; `generate` does not overwrite files", existing.display());
        say!("  = hint: pass `--force` to replace them, or choose another `--out`");
        return Ok(Code::Invalid);
    }
    for (demo, path) in demos.iter().zip(&paths) {
        if let Err(e) = pipeline::fsutil::write_atomic(path, to_csv(demo).as_bytes()) {
            say!("error: cannot write `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
        say!("wrote {}", path.display());
    }
    Ok(Code::Ok)
}
