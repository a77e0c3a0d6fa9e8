//! `lfd schema`: the JSON Schema of experiment files.

use crate::cli::Code;
use pipeline::Registry;

pub fn run(registry: &Registry) -> anyhow::Result<Code> {
    out!("{}", text(registry));
    Ok(Code::Ok)
}

/// The schema as pretty JSON (what `experiments/schema.json` holds).
pub fn text(registry: &Registry) -> String {
    serde_json::to_string_pretty(&pipeline::spec::experiment_schema(registry)).unwrap_or_default()
}
