//! `lfd show`: an artifact of the latest run (or a file) as JSON on stdout, or a summary of its structure.

use crate::cli::Code;
use pipeline::Registry;
use pipeline::exec::Workspace;
use pipeline::record;
use std::fmt::Write as _;
use std::path::Path;

pub fn run(
    registry: &Registry,
    ws: &Workspace,
    target: &Path,
    artifact: Option<&str>,
    variant: Option<&str>,
    summary: bool,
) -> anyhow::Result<Code> {
    let is_experiment = target.extension().is_some_and(|e| e == "yaml" || e == "yml");
    if is_experiment && artifact.is_none() {
        return Ok(list(registry, ws, target));
    }
    let (bytes, ty) = if is_experiment {
        match from_run(registry, ws, target, artifact, variant) {
            Ok((b, ty)) => (b, Some(ty)),
            Err((code, message)) => {
                // Diagnostics arrive rendered (`error: …` with their places); other messages get the prefix here.
                if message.starts_with("error: ") {
                    say!("{message}");
                } else {
                    say!("error: {message}");
                }
                return Ok(code);
            }
        }
    } else {
        match std::fs::read(target) {
            Ok(b) => (b, None),
            Err(e) => {
                say!("error: cannot read `{}`: {e}", target.display());
                return Ok(Code::Io);
            }
        }
    };
    // Through the artifact type's codec (a binary artifact shows as JSON too); a file is read as JSON.
    let value = match ty.as_deref().and_then(|t| registry.artifact(t)) {
        Some(a) => a.raw_view(&bytes).and_then(Result::ok),
        None => serde_json::from_slice::<serde_json::Value>(&bytes).ok(),
    };
    let Some(value) = value else {
        // Opaque (a figure or a page): pass the bytes through.
        use std::io::Write as _;
        // A closed stdout (`| head`) only stops the output.
        let _ = std::io::stdout().write_all(&bytes);
        return Ok(Code::Ok);
    };
    if summary {
        if let Some(text) = selection(&value) {
            out_raw!("{text}");
        }
        out_raw!("{}", summarize(&value));
    } else {
        out!("{}", serde_json::to_string_pretty(&value)?);
    }
    Ok(Code::Ok)
}

fn from_run(
    registry: &Registry,
    ws: &Workspace,
    file: &Path,
    artifact: Option<&str>,
    variant: Option<&str>,
) -> Result<(Vec<u8>, String), (Code, String)> {
    let plan = pipeline::load(file, &[], registry).map_err(|d| (Code::Invalid, d.to_string()))?;
    let Some(artifact) = artifact else {
        return Err((Code::Invalid, "name the artifact: `lfd show EXP STAGE[/OUTPUT]`".into()));
    };
    let (stage, output) = artifact.split_once('/').map_or((artifact, None), |(s, o)| (s, Some(o)));
    let rec = record::latest(ws, &plan.output_name()).map_err(|e| (Code::Io, e.to_string()))?.ok_or_else(|| {
        (Code::Failed, format!("`{}` has not been run yet; run `lfd run {}` first", plan.name, file.display()))
    })?;
    let mut candidates = rec.stages.iter().filter(|s| s.stage == stage).peekable();
    if candidates.peek().is_none() {
        let names: Vec<&str> = rec.stages.iter().map(|s| s.stage.as_str()).collect();
        let hint = pipeline::diag::nearest(stage, names.iter().copied())
            .map(|n| format!("; did you mean `{n}`?"))
            .unwrap_or_default();
        return Err((Code::Invalid, format!("no stage `{stage}` in the latest run{hint}")));
    }
    let matching: Vec<_> = candidates.filter(|s| variant.is_none_or(|v| s.variants.iter().any(|x| x == v))).collect();
    let s = match matching.as_slice() {
        [one] => *one,
        [] => {
            return Err((Code::Invalid, format!("stage `{stage}` has no variant `{}`", variant.unwrap_or(""))));
        }
        many => {
            let names: Vec<String> = many.iter().flat_map(|s| s.variants.clone()).collect();
            return Err((
                Code::Invalid,
                format!("stage `{stage}` has several variants; pick one with `--variant` ({})", names.join(", ")),
            ));
        }
    };
    let out = match output {
        Some(o) => s.outputs.iter().find(|x| x.name == o).ok_or_else(|| {
            let names: Vec<&str> = s.outputs.iter().map(|x| x.name.as_str()).collect();
            (Code::Invalid, format!("stage `{stage}` has no output `{o}` (outputs: {})", names.join(", ")))
        })?,
        None => s.outputs.first().ok_or_else(|| {
            (Code::Failed, format!("stage `{stage}` has no outputs in the latest run ({})", s.result))
        })?,
    };
    let bytes = ws.cache.object(&out.hash).map_err(|e| (Code::Io, e.to_string()))?.ok_or_else(|| {
        (Code::Failed, format!("`{stage}/{}` is no longer in the cache; rerun the experiment", out.name))
    })?;
    Ok((bytes, out.ty.clone()))
}

/// Without an artifact: every stage instance of the latest run with its result and outputs.
fn list(registry: &Registry, ws: &Workspace, file: &Path) -> Code {
    let plan = match pipeline::load(file, &[], registry) {
        Ok(p) => p,
        Err(d) => {
            say!("{d}");
            return Code::Invalid;
        }
    };
    let rec = match super::latest_run(ws, &plan, file) {
        Ok(r) => r,
        Err(code) => return code,
    };
    for s in &rec.stages {
        out!("{} ({}, {})", s.label(), s.kind, s.result.replace("done-hit", "cached").replace("done-miss", "ran"));
        for o in &s.outputs {
            out!("  {:<32} {:<14} {:>10} bytes", format!("{}/{}", s.stage, o.name), o.ty, o.size);
        }
    }
    say!("show one with `lfd show {} STAGE/OUTPUT` (add `--summary` for its shape)", file.display());
    Code::Ok
}

/// For a set of GMMs (the `gmm` stage's model): the chosen number of components per frame and every candidate's
/// scores, the chosen one marked.
pub fn selection(value: &serde_json::Value) -> Option<String> {
    use std::fmt::Write as _;
    let frames = value.get("frames")?.as_array()?;
    let mut out = String::new();
    for f in frames {
        let name = f.get("name")?.as_str()?;
        let chosen = f.pointer("/model/priors")?.as_array()?.len();
        let _ = writeln!(out, "frame `{name}`: K = {chosen}");
        let candidates = f.get("candidates").and_then(|c| c.as_array()).filter(|c| !c.is_empty());
        if let Some(candidates) = candidates {
            let _ = writeln!(
                out,
                "     K  {:>14}  {:>12}  {:>12}  {:>14}",
                "log-likelihood", "BIC", "AIC", "held-out/sample"
            );
            for c in candidates {
                let num = |k: &str| {
                    c.get(k).and_then(serde_json::Value::as_f64).map_or_else(|| "—".to_owned(), |x| format!("{x:.4}"))
                };
                let k = c.get("components").and_then(serde_json::Value::as_u64).unwrap_or(0);
                let mark = if k as usize == chosen { "*" } else { " " };
                let _ = writeln!(
                    out,
                    "  {mark} {k:>3}  {:>14}  {:>12}  {:>12}  {:>14}",
                    num("log_likelihood"),
                    num("bic"),
                    num("aic"),
                    num("held_out_ll")
                );
            }
        }
    }
    out.push('\n');
    Some(out)
}

/// Keys, array shapes and number ranges of a JSON value.
pub fn summarize(value: &serde_json::Value) -> String {
    let mut out = String::new();
    walk(value, "", &mut out);
    out
}

fn walk(value: &serde_json::Value, path: &str, out: &mut String) {
    use serde_json::Value as J;
    match value {
        J::Object(map) => {
            for (k, v) in map {
                walk(v, &if path.is_empty() { k.clone() } else { format!("{path}.{k}") }, out);
            }
        }
        J::Array(items) => {
            let mut nums = Vec::new();
            collect_numbers(value, &mut nums);
            let shape = shape(value);
            if items.iter().any(J::is_object) {
                let _ = writeln!(out, "{path}: list of {} items", items.len());
                if let Some(first) = items.first() {
                    walk(first, &format!("{path}[0]"), out);
                }
            } else if nums.is_empty() {
                let _ = writeln!(out, "{path}: {}", serde_json::to_string(value).unwrap_or_default());
            } else {
                let min = nums.iter().copied().fold(f64::INFINITY, f64::min);
                let max = nums.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let _ = writeln!(out, "{path}: numbers {shape}, range [{min}, {max}]");
            }
        }
        other => {
            let _ = writeln!(out, "{path}: {other}");
        }
    }
}

fn shape(value: &serde_json::Value) -> String {
    let mut dims = Vec::new();
    let mut v = value;
    while let serde_json::Value::Array(items) = v {
        dims.push(items.len().to_string());
        match items.first() {
            Some(first) => v = first,
            None => break,
        }
    }
    dims.join("×")
}

fn collect_numbers(value: &serde_json::Value, out: &mut Vec<f64>) {
    match value {
        serde_json::Value::Number(n) => out.extend(n.as_f64()),
        serde_json::Value::Array(items) => items.iter().for_each(|i| collect_numbers(i, out)),
        _ => {}
    }
}
