//! One module per subcommand.
// Every command returns `anyhow::Result<Code>` so that the dispatcher in `cli.rs` is uniform.
#![allow(clippy::unnecessary_wraps)]

pub mod check;
pub mod clean;
pub mod dag;
pub mod diff;
pub mod gc;
pub mod generate;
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
use pipeline::{Plan, Registry};

/// Loads an experiment, printing every problem on stderr when it is invalid.
pub fn load<'r>(registry: &'r Registry, exp: &ExpArgs) -> Result<Plan<'r>, Code> {
    pipeline::load_with(&exp.experiment, &exp.set, registry, &exp.allow_read).map_err(|diags| {
        say!("{diags}");
        Code::Invalid
    })
}
