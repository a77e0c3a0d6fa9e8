//! `lfd clean`: removes an experiment's browsable outputs and run records; the shared cache stays.

use crate::cli::Code;
use pipeline::Registry;
use pipeline::exec::Workspace;
use std::path::Path;

pub fn run(registry: &Registry, ws: &Workspace, experiment: &Path) -> anyhow::Result<Code> {
    let plan = match pipeline::load(experiment, &[], registry) {
        Ok(p) => p,
        Err(d) => {
            eprintln!("{d}");
            return Ok(Code::Invalid);
        }
    };
    for dir in [ws.outputs_dir(&plan.name), ws.runs_dir(&plan.name)] {
        match std::fs::remove_dir_all(&dir) {
            Ok(()) => eprintln!("removed {}", dir.display()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                eprintln!("error: cannot remove `{}`: {e}", dir.display());
                return Ok(Code::Io);
            }
        }
    }
    Ok(Code::Ok)
}
