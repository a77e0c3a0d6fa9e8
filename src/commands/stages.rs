//! `lfd stages`: the stage kinds with their ports and params.

use crate::cli::Code;
use pipeline::Registry;

pub fn run(registry: &Registry, only: Option<&str>, markdown: bool) -> anyhow::Result<Code> {
    if markdown {
        out_raw!("{}", pipeline::spec::stage_table(registry));
        return Ok(Code::Ok);
    }
    if let Some(kind) = only
        && registry.get(kind).is_none()
    {
        let hint = pipeline::diag::nearest(kind, registry.kinds())
            .map(|n| format!("; did you mean `{n}`?"))
            .unwrap_or_default();
        say!("error: unknown stage kind `{kind}`{hint}");
        return Ok(Code::Invalid);
    }
    for stage in registry.iter().filter(|s| only.is_none_or(|k| k == s.kind())) {
        out!("{} (v{}): {}", stage.kind(), stage.version(), stage.summary());
        if stage.check_policy() == pipeline::CheckPolicy::Trust {
            out!("  `lfd check` trusts a verified cache entry of it (policy `trust`)");
        }
        for p in stage.inputs() {
            let needs: Vec<&str> = p.requires.iter().map(|r| r.meaning).collect();
            let mut needs = if needs.is_empty() { String::new() } else { format!(" (must be {})", needs.join(", ")) };
            if p.optional {
                needs.push_str(" (optional)");
            }
            out!("  input  {:12} {:14} {}{needs}", p.name, p.ty, p.doc);
        }
        for p in stage.outputs() {
            out!("  output {:12} {:14} {}", p.name, p.ty, p.doc);
        }
        let schema = serde_json::to_value(stage.params_schema()).unwrap_or_default();
        if let Some(props) = schema.get("properties").and_then(|p| p.as_object()) {
            for (name, prop) in props {
                let doc = prop.get("description").and_then(|d| d.as_str()).unwrap_or("");
                out!("  param  {name:12} {}", doc.replace('\n', " "));
            }
        }
        if only.is_some()
            && let Some(example) = stages::example(stage.kind())
        {
            out!("  example:");
            for line in example.lines() {
                out!("    {line}");
            }
        }
        out!();
    }
    Ok(Code::Ok)
}
