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
