//! The serde types that mirror experiment YAML; they define the JSON Schema and the known keys. Never used to run.

use schemars::JsonSchema;
use serde::Deserialize;
use std::collections::BTreeMap;

/// An experiment file.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// Name of the experiment; outputs go to `artifacts/<name>/` (default: the file name without `.yaml`).
    pub name: Option<String>,
    /// Free text shown in reports.
    pub description: Option<String>,
    /// Seed that every stage's randomness is derived from, together with the stage id (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Shared values that stages reference as `${params.NAME}`.
    #[serde(default)]
    pub params: BTreeMap<String, serde_json::Value>,
    /// Sweep: each key is a `--set` path (`STAGE.PARAM` or `params.NAME`), each value a non-empty list.
    /// Every combination becomes a variant that shares unchanged upstream stages through the cache.
    #[serde(default)]
    pub matrix: BTreeMap<String, Vec<serde_json::Value>>,
    /// Numeric tolerances used by `lfd check` and `lfd diff`, per stage or `STAGE/OUTPUT` (default exact).
    #[serde(default)]
    pub tolerances: BTreeMap<String, ToleranceSpec>,
    /// The stages, keyed by id (letters, digits, `_` and `-`).
    pub stages: BTreeMap<String, StageSpec>,
}

/// One stage of an experiment.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StageSpec {
    /// The stage kind, e.g. `load_demos` (see `lfd stages`).
    pub kind: String,
    /// Free text shown in `lfd dag` and reports.
    pub description: Option<String>,
    /// Input port → `STAGE_ID/OUTPUT`.
    #[serde(default)]
    pub inputs: BTreeMap<String, String>,
    /// The kind's params; unknown names are errors.
    #[serde(default)]
    pub params: serde_json::Value,
    /// How `lfd check` verifies this stage: `recompute`, or `trust` a verified cache entry (default: the kind's).
    pub check: Option<crate::stage::CheckPolicy>,
    /// What each instance asks of a cluster under `lfd run --executor slurm` (default: the kind's, from its params).
    /// Not part of any cache key: results do not depend on it.
    pub resources: Option<ResourcesSpec>,
}

/// A stage's cluster resources; each field left out keeps the kind's default.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ResourcesSpec {
    /// Cores (1 to 4096); the stage's own parallel work uses this many threads.
    pub cores: Option<Amount>,
    /// Memory: megabytes as a number, or with a unit (`512M`, `4G`).
    pub memory: Option<Amount>,
    /// Wall-time limit: minutes as a number, or `45s`, `90m`, `2h`, `1d`, `H:MM:SS`.
    pub time: Option<Amount>,
}

/// A number, or a number with a unit.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum Amount {
    Number(u64),
    Text(String),
}

/// Megabytes from `512`, `512M`, `4G`, `4GB`, `1T` (binary units; `K` rounds up to whole megabytes).
pub fn parse_memory(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let upper = t.to_ascii_uppercase();
    let body = upper.strip_suffix("IB").or_else(|| upper.strip_suffix('B')).unwrap_or(&upper);
    let (digits, scale_kb) = match body.chars().last() {
        Some('K') => (&body[..body.len() - 1], 1.0),
        Some('M') => (&body[..body.len() - 1], 1024.0),
        Some('G') => (&body[..body.len() - 1], 1024.0 * 1024.0),
        Some('T') => (&body[..body.len() - 1], 1024.0 * 1024.0 * 1024.0),
        _ => (body, 1024.0),
    };
    let value: f64 = digits.trim().parse().map_err(|_| format!("`{t}` is not an amount of memory"))?;
    if !value.is_finite() || value <= 0.0 {
        return Err(format!("memory must be more than 0, not `{t}`"));
    }
    Ok(((value * scale_kb) / 1024.0).ceil() as u64)
}

/// Minutes from `90`, `45s`, `90m`, `2h`, `1d` or `H:MM:SS` (seconds round up to a whole minute).
pub fn parse_minutes(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let bad = || format!("`{t}` is not a time (write minutes, `90m`, `2h`, `1d` or `H:MM:SS`)");
    let seconds: f64 = if t.contains(':') {
        let parts: Vec<&str> = t.split(':').collect();
        if parts.len() != 3 {
            return Err(bad());
        }
        let mut total = 0.0;
        for (p, scale) in parts.iter().zip([3600.0, 60.0, 1.0]) {
            let v: u64 = p.parse().map_err(|_| bad())?;
            total += v as f64 * scale;
        }
        total
    } else {
        let (digits, scale) = match t.chars().last() {
            Some('s') => (&t[..t.len() - 1], 1.0),
            Some('m') => (&t[..t.len() - 1], 60.0),
            Some('h') => (&t[..t.len() - 1], 3600.0),
            Some('d') => (&t[..t.len() - 1], 86400.0),
            _ => (t, 60.0),
        };
        let v: f64 = digits.trim().parse().map_err(|_| bad())?;
        if !v.is_finite() || v < 0.0 {
            return Err(bad());
        }
        v * scale
    };
    if seconds <= 0.0 {
        return Err(format!("the time must be more than 0, not `{t}`"));
    }
    Ok((seconds / 60.0).ceil() as u64)
}

/// Tolerances for numeric comparison: `|a − b| ≤ abs + rel·max(|a|, |b|)`.
#[derive(Clone, Copy, Debug, Default, Deserialize, JsonSchema, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ToleranceSpec {
    /// Absolute tolerance (default 0).
    #[serde(default)]
    pub abs: f64,
    /// Relative tolerance (default 0).
    #[serde(default)]
    pub rel: f64,
}

/// Property names of a type's JSON Schema: the keys a YAML map of that type may have.
pub fn known_keys<T: JsonSchema>() -> Vec<String> {
    let schema = schemars::schema_for!(T);
    schema.get("properties").and_then(|p| p.as_object()).map(|p| p.keys().cloned().collect()).unwrap_or_default()
}

/// The JSON Schema of experiment files, with each stage kind's params spelled out.
pub fn experiment_schema(registry: &crate::stage::Registry) -> serde_json::Value {
    let mut schema = serde_json::to_value(schemars::schema_for!(ExperimentSpec)).unwrap_or_default();
    let mut hoisted = serde_json::Map::new();
    let variants: Vec<serde_json::Value> = registry
        .iter()
        .map(|stage| {
            let inputs: serde_json::Map<String, serde_json::Value> = stage
                .inputs()
                .iter()
                .map(|p| {
                    (
                        p.name.to_owned(),
                        serde_json::json!({"type": "string", "description": format!(
                            "{} (`{}`{}), wired as STAGE/OUTPUT",
                            p.doc,
                            p.ty,
                            if p.optional { ", optional" } else { "" }
                        )}),
                    )
                })
                .collect();
            let mut params = serde_json::to_value(stage.params_schema()).unwrap_or_default();
            if let Some(obj) = params.as_object_mut() {
                obj.remove("$schema");
                // A stage's own definitions move to the root, named `KIND.NAME`, so that every `$ref` resolves
                // in a standard validator.
                if let Some(serde_json::Value::Object(defs)) = obj.remove("$defs") {
                    for (name, mut def) in defs {
                        retarget_refs(&mut def, stage.kind());
                        hoisted.insert(format!("{}.{name}", stage.kind()), def);
                    }
                }
            }
            retarget_refs(&mut params, stage.kind());
            allow_param_refs(&mut params);
            serde_json::json!({
                "type": "object",
                "description": stage.summary(),
                "additionalProperties": false,
                "required": ["kind"],
                "properties": {
                    "kind": {"const": stage.kind()},
                    "description": {"type": "string"},
                    "check": {"enum": ["recompute", "trust"], "description": "how `lfd check` verifies this stage"},
                    "resources": {"$ref": "#/$defs/ResourcesSpec"},
                    "inputs": {"type": "object", "additionalProperties": false, "properties": inputs},
                    "params": params,
                }
            })
        })
        .collect();
    if let Some(stages) = schema.pointer_mut("/properties/stages") {
        *stages = serde_json::json!({
            "type": "object",
            "description": "The stages, keyed by id (letters, digits, `_` and `-`).",
            "additionalProperties": {"oneOf": variants},
        });
    }
    if let Some(list) = schema.pointer_mut("/properties/matrix/additionalProperties").and_then(|l| l.as_object_mut()) {
        list.insert("minItems".into(), 1.into());
    }
    if let Some(defs) = schema.get_mut("$defs").and_then(|d| d.as_object_mut()) {
        defs.remove("StageSpec");
        for def in hoisted.values_mut() {
            allow_param_refs(def);
        }
        defs.extend(hoisted);
    }
    schema
}

/// A whole value written as `${params.NAME}`: the loader substitutes it before checking, so the schema accepts it
/// wherever a value of any type may stand.
fn param_ref_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "string",
        "pattern": "^\\s*\\$\\{params\\.[^}]+\\}\\s*$",
        "description": "a shared value, `${params.NAME}`"
    })
}

/// Rewrites `#/$defs/X` to `#/$defs/KIND.X` (the stage's definitions are hoisted to the root under that name).
fn retarget_refs(v: &mut serde_json::Value, kind: &str) {
    match v {
        serde_json::Value::Object(map) => {
            if let Some(serde_json::Value::String(r)) = map.get_mut("$ref")
                && let Some(name) = r.strip_prefix("#/$defs/")
            {
                *r = format!("#/$defs/{kind}.{name}");
            }
            map.values_mut().for_each(|x| retarget_refs(x, kind));
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(|x| retarget_refs(x, kind)),
        _ => {}
    }
}

/// Lets every property, list item and map value of a params schema also be a `${params.NAME}` reference.
fn allow_param_refs(v: &mut serde_json::Value) {
    let Some(map) = v.as_object_mut() else { return };
    let wrap = |s: &mut serde_json::Value| {
        allow_param_refs(s);
        if s.is_object() {
            let inner = std::mem::take(s);
            *s = serde_json::json!({ "anyOf": [inner, param_ref_schema()] });
        }
    };
    if let Some(serde_json::Value::Object(props)) = map.get_mut("properties") {
        props.values_mut().for_each(wrap);
    }
    for key in ["items", "additionalProperties"] {
        if let Some(s) = map.get_mut(key)
            && s.is_object()
        {
            wrap(s);
        }
    }
    for key in ["anyOf", "oneOf", "allOf"] {
        if let Some(serde_json::Value::Array(items)) = map.get_mut(key) {
            items.iter_mut().for_each(allow_param_refs);
        }
    }
}

/// The stage kinds as a Markdown table (kind, inputs, outputs, summary), generated from the registry for the README
/// and ARCHITECTURE (`lfd stages --markdown`; a test keeps both files current).
pub fn stage_table(registry: &crate::stage::Registry) -> String {
    use std::fmt::Write as _;
    let ports = |ps: &[crate::stage::Port]| {
        if ps.is_empty() {
            "—".to_owned()
        } else {
            ps.iter()
                .map(|p| {
                    let needs: Vec<&str> = p.requires.iter().map(|r| r.meaning).collect();
                    let opt = if p.optional { ", optional" } else { "" };
                    if needs.is_empty() && opt.is_empty() {
                        format!("`{}` {}", p.name, p.ty.name)
                    } else if needs.is_empty() {
                        format!("`{}` {} (optional)", p.name, p.ty.name)
                    } else {
                        format!("`{}` {} ({}{opt})", p.name, p.ty.name, needs.join(", "))
                    }
                })
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let mut out = String::from("| kind | inputs | outputs | does |\n|---|---|---|---|\n");
    for s in registry.iter() {
        let extra = if s.check_policy() == crate::stage::CheckPolicy::Trust { " (`check: trust`)" } else { "" };
        let _ = writeln!(
            out,
            "| `{}` | {} | {} | {}{extra} |",
            s.kind(),
            ports(s.inputs()),
            ports(s.outputs()),
            s.summary().replace('|', "\\|")
        );
    }
    out
}

/// The markers between which [`stage_table`] is kept in a Markdown file.
pub const STAGE_TABLE_BEGIN: &str = "<!-- stage table: generated by `lfd stages --markdown`; do not edit -->";
pub const STAGE_TABLE_END: &str = "<!-- end of stage table -->";

#[cfg(test)]
mod tests {
    use super::{parse_memory, parse_minutes};

    #[test]
    fn memory_reads_megabytes_and_binary_units() {
        assert_eq!(parse_memory("512"), Ok(512));
        assert_eq!(parse_memory("512M"), Ok(512));
        assert_eq!(parse_memory("4G"), Ok(4096));
        assert_eq!(parse_memory("4gb"), Ok(4096));
        assert_eq!(parse_memory("1.5GiB"), Ok(1536));
        assert_eq!(parse_memory("1T"), Ok(1_048_576));
        // Kilobytes round up to a whole megabyte.
        assert_eq!(parse_memory("1500K"), Ok(2));
        for bad in ["", "4Q", "-1G", "0", "G", "nan"] {
            assert!(parse_memory(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn time_reads_minutes_units_and_clock_form() {
        assert_eq!(parse_minutes("90"), Ok(90));
        assert_eq!(parse_minutes("90m"), Ok(90));
        assert_eq!(parse_minutes("2h"), Ok(120));
        assert_eq!(parse_minutes("1d"), Ok(1440));
        assert_eq!(parse_minutes("1:30:00"), Ok(90));
        // Seconds round up to a whole minute.
        assert_eq!(parse_minutes("45s"), Ok(1));
        assert_eq!(parse_minutes("0:01:01"), Ok(2));
        for bad in ["", "0", "0m", "soon", "1:30", "-5", "1:xx:00"] {
            assert!(parse_minutes(bad).is_err(), "{bad}");
        }
    }
}
