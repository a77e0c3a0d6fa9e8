//! `lfd validate`: checks an experiment without running it.

use crate::cli::{Code, ExpArgs};
use pipeline::Registry;

pub fn run(registry: &Registry, exp: &ExpArgs) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let variants =
        if plan.variants.len() > 1 { format!(" in {} variants", plan.variants.len()) } else { String::new() };
    out!("`{}` is valid: {} stage instances{variants}", plan.name, plan.graph.node_count());
    Ok(Code::Ok)
}
