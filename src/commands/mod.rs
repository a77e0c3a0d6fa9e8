//! One module per subcommand.
// Every command returns `anyhow::Result<Code>` so that the dispatcher in `cli.rs` is uniform.
#![allow(clippy::unnecessary_wraps)]

pub mod cache;
pub mod check;
pub mod clean;
pub mod convert;
pub mod dag;
pub mod diff;
pub mod gc;
pub mod generate;
pub mod html;
pub mod job;
pub mod record;
pub mod report;
pub mod run;
pub mod runs;
pub mod schema;
pub mod show;
pub mod stages;
pub mod status;
pub mod table;
pub mod validate;

use crate::cli::{Code, ExpArgs};
use pipeline::exec::Workspace;
use pipeline::record::RunRecord;
use pipeline::{Plan, Registry};

/// Loads an experiment, printing every problem on stderr when it is invalid.
pub fn load<'r>(registry: &'r Registry, exp: &ExpArgs) -> Result<Plan<'r>, Code> {
    pipeline::load_with(&exp.experiment, &exp.set, registry, &exp.allow_read).map_err(|diags| {
        say!("{diags}");
        Code::Invalid
    })
}

/// The latest run record of the plan's configuration, or the exit code after saying why there is none.
pub fn latest_run(ws: &Workspace, plan: &Plan<'_>, file: &std::path::Path) -> Result<RunRecord, Code> {
    match pipeline::record::latest(ws, &plan.output_name()) {
        Ok(Some(r)) => Ok(r),
        Ok(None) => {
            say!("error: `{}` has not been run yet; run `lfd run {}` first", plan.name, file.display());
            Err(Code::Failed)
        }
        Err(e) => {
            say!("error: {e}");
            Err(Code::Io)
        }
    }
}

/// Prints each failed stage with its hint.
pub fn print_failures(failures: &[pipeline::session::Failure]) {
    for f in failures {
        say!("error: stage `{}` failed: {}", f.label, f.error.message);
        if let Some(h) = &f.error.hint {
            say!("  = hint: {h}");
        }
    }
}
