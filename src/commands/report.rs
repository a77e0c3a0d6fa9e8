//! `lfd report`: one self-contained HTML page per run: figures (inline SVG), metrics, stage results, params and the experiment file.

use crate::cli::{Code, ExpArgs};
use pipeline::exec::Workspace;
use pipeline::record::RunRecord;
use pipeline::{Artifact as _, Plan, Registry, Role};
use stages::types::GmmSet;
use std::fmt::Write as _;
use std::path::PathBuf;

pub fn run(registry: &Registry, ws: &Workspace, exp: &ExpArgs) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let rec = match super::latest_run(ws, &plan, &exp.experiment) {
        Ok(r) => r,
        Err(code) => return Ok(code),
    };
    match write(ws, &plan, &rec) {
        Ok(path) => {
            out!("{}", path.display());
            Ok(Code::Ok)
        }
        Err(e) => {
            say!("error: cannot write the report: {e}");
            Ok(Code::Io)
        }
    }
}

/// Writes `artifacts/<experiment>/report.html` for a run record.
pub fn write(ws: &Workspace, plan: &Plan<'_>, rec: &RunRecord) -> std::io::Result<PathBuf> {
    let html = render(ws, plan, rec);
    let path = ws.outputs_dir(&plan.output_name()).join("report.html");
    pipeline::fsutil::write_atomic_in(&ws.root, &path, html.as_bytes())?;
    Ok(path)
}

/// A metric's unit, from its name (the demos' own length unit is called "units").
fn unit(name: &str) -> &'static str {
    if name.ends_with("_secs") {
        "s"
    } else if name.ends_with("mean_squared_jerk") {
        "units²/s⁶"
    } else if name.ends_with("distance") || name.ends_with("to_origin") || name.ends_with("path_length") {
        "units"
    } else if name.ends_with("log_likelihood") || name.ends_with("per_sample") {
        "nats"
    } else {
        ""
    }
}

/// Four significant digits, no `-0`.
fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return if x == 0.0 { "0".into() } else { x.to_string() };
    }
    let digits = (3 - x.abs().log10().floor() as i32).max(0) as usize;
    if x.abs() >= 1e6 || x.abs() < 1e-4 { format!("{x:.3e}") } else { format!("{x:.digits$}") }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn render(ws: &Workspace, plan: &Plan<'_>, rec: &RunRecord) -> String {
    let role = |ty: &str| plan.artifact(ty).map(|a| a.role);
    let is_svg_figure = |ty: &str| plan.artifact(ty).is_some_and(|a| a.role == Role::Figure && a.ext == "svg");
    let mut h = String::new();
    let title = format!("lfd report: {}", plan.name);
    let _ = write!(
        h,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>{}</title><style>\
body{{font-family:sans-serif;margin:2em auto;max-width:1100px;color:#222}}\
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:90%}}\
th{{background:#f3f3f3}}pre{{background:#f7f7f7;padding:1em;overflow:auto;font-size:85%}}\
figure{{margin:1em 0}}figure svg{{max-width:100%;height:auto;border:1px solid #eee}}figcaption{{color:#555}}\
.fail{{color:#b00}}</style></head><body>",
        esc(&title)
    );
    let _ = write!(h, "<h1>{}</h1>", esc(&title));
    if let Some(d) = &plan.description {
        let _ = write!(h, "<p>{}</p>", esc(d));
    }
    let _ = write!(
        h,
        "<p>status <b>{}</b> · seed {} · lfd {} · {} stage instances · wall {:.1} ms · overrides: {}</p>",
        esc(&rec.status),
        rec.seed,
        esc(&rec.lfd_version),
        rec.stages.len(),
        rec.wall_ms,
        if rec.overrides.is_empty() { "none".into() } else { esc(&rec.overrides.join(" ")) }
    );
    // A sweep first: one row per variant, its values and metrics, so that variants compare at a glance.
    if plan.variants.len() > 1 {
        let t = super::table::build(plan, rec, ws, &|ty| plan.artifact(ty).is_some_and(|a| a.role == Role::Metrics));
        let _ = write!(h, "<h2>Sweep: {} variants</h2><table><tr>", plan.variants.len());
        for c in t.params.iter().chain(&t.metrics) {
            let _ = write!(h, "<th>{}</th>", esc(c));
        }
        h.push_str("</tr>");
        for (cells, values) in &t.rows {
            h.push_str("<tr>");
            for c in cells {
                let _ = write!(h, "<td>{}</td>", esc(c));
            }
            for m in &t.metrics {
                let _ = write!(h, "<td>{}</td>", values.get(m).map(|x| format!("{x:.6}")).unwrap_or_default());
            }
            h.push_str("</tr>");
        }
        h.push_str("</table>");
    }
    // Model selection: the chosen number of components per frame, with every candidate's scores.
    for s in &rec.stages {
        for o in s.outputs.iter().filter(|o| o.ty == GmmSet::TYPE) {
            let Ok(Some(bytes)) = ws.cache.object(&o.hash) else { continue };
            let Some(Ok(v)) = plan.artifact(&o.ty).and_then(|a| a.raw_view(&bytes)) else { continue };
            let Some(frames) = v.get("frames").and_then(|f| f.as_array()) else { continue };
            let _ = write!(h, "<h2>Model selection: {}</h2>", esc(&s.label()));
            h.push_str("<table><tr><th>frame</th><th>K chosen</th><th>K</th><th>log-likelihood</th><th>BIC</th><th>AIC</th><th>held-out log-likelihood per sample</th></tr>");
            for f in frames {
                let name = f.get("name").and_then(|n| n.as_str()).unwrap_or("?");
                let chosen = f.pointer("/model/priors").and_then(|p| p.as_array()).map_or(0, Vec::len);
                for c in f.get("candidates").and_then(|c| c.as_array()).into_iter().flatten() {
                    let k = c.get("components").and_then(serde_json::Value::as_u64).unwrap_or(0);
                    let num = |key: &str| {
                        c.get(key).and_then(serde_json::Value::as_f64).map_or_else(|| "—".into(), |x| format!("{x:.4}"))
                    };
                    let mark = if k as usize == chosen { " style=\"font-weight:bold\"" } else { "" };
                    let _ = write!(
                        h,
                        "<tr{mark}><td>{}</td><td>{chosen}</td><td>{k}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                        esc(name),
                        num("log_likelihood"),
                        num("bic"),
                        num("aic"),
                        num("held_out_ll")
                    );
                }
            }
            h.push_str("</table>");
        }
    }
    // Metrics.
    let metrics: Vec<_> = rec
        .stages
        .iter()
        .flat_map(|s| s.outputs.iter().filter(|o| role(&o.ty) == Some(Role::Metrics)).map(move |o| (s, o)))
        .collect();
    if !metrics.is_empty() {
        h.push_str("<h2>Metrics</h2>");
        for (s, o) in metrics {
            let Ok(Some(bytes)) = ws.cache.object(&o.hash) else { continue };
            let Some(Ok(v)) = plan.artifact(&o.ty).and_then(|a| a.raw_view(&bytes)) else { continue };
            let _ = write!(h, "<h3>{}</h3><table><tr><th>metric</th><th>value</th><th>unit</th></tr>", esc(&s.label()));
            if let Some(values) = v.get("values").and_then(|x| x.as_object()) {
                for (k, x) in values {
                    let shown = x.as_f64().map_or_else(|| x.to_string(), significant);
                    let _ = write!(h, "<tr><td>{}</td><td>{}</td><td>{}</td></tr>", esc(k), esc(&shown), unit(k));
                }
            }
            h.push_str("</table>");
        }
    }
    // Figures.
    let figures: Vec<_> = rec
        .stages
        .iter()
        .flat_map(|s| s.outputs.iter().filter(|o| is_svg_figure(&o.ty)).map(move |o| (s, o)))
        .collect();
    if !figures.is_empty() {
        h.push_str("<h2>Figures</h2>");
        // In a sweep each variant's figures fold away under its name; the table above compares the variants.
        let sweep = plan.variants.len() > 1;
        let mut open: Option<String> = None;
        for (s, o) in figures {
            let Ok(Some(bytes)) = ws.cache.object(&o.hash) else { continue };
            if sweep && open.as_deref() != Some(&s.label()) {
                if open.is_some() {
                    h.push_str("</details>");
                }
                let _ = write!(h, "<details><summary>{}</summary>", esc(&s.label()));
                open = Some(s.label());
            }
            let svg = String::from_utf8_lossy(&bytes);
            let svg = svg.trim_start_matches(|c| c != '<');
            let _ = write!(h, "<figure>{svg}<figcaption>{} · {}</figcaption></figure>", esc(&s.label()), esc(&o.name));
        }
        if open.is_some() {
            h.push_str("</details>");
        }
    }
    // Stages.
    h.push_str(
        "<h2>Stages</h2><table><tr><th>stage</th><th>kind</th><th>result</th><th>ms</th><th>cache key</th></tr>",
    );
    for s in &rec.stages {
        let class = if s.result.starts_with("done") { "" } else { " class=\"fail\"" };
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td{class}>{}{}</td><td>{:.1}</td><td><code>{}</code></td></tr>",
            esc(&s.label()),
            esc(&s.kind),
            esc(&s.result),
            s.error.as_ref().map(|e| format!(": {}", esc(e))).unwrap_or_default(),
            s.duration_ms,
            s.key.map(|k| k.short()).unwrap_or_default()
        );
    }
    h.push_str("</table>");
    let _ =
        write!(h, "<h2>Params</h2><pre>{}</pre>", esc(&serde_json::to_string_pretty(&plan.params).unwrap_or_default()));
    for s in &rec.stages {
        let _ = write!(
            h,
            "<details><summary>{} params</summary><pre>{}</pre></details>",
            esc(&s.label()),
            esc(&serde_json::to_string_pretty(&s.params).unwrap_or_default())
        );
    }
    let text = std::fs::read_to_string(&plan.file).unwrap_or_default();
    let _ = writeln!(h, "<h2>Experiment file</h2><pre>{}</pre></body></html>", esc(&text));
    h
}

#[cfg(test)]
mod tests {
    use super::{significant, unit};

    #[test]
    fn metrics_show_four_significant_digits_and_their_unit() {
        assert_eq!(significant(0.008_738_8), "0.008739");
        assert_eq!(significant(60_534.82), "60535");
        assert_eq!(significant(1.120_185), "1.120");
        assert_eq!(significant(-0.0), "0");
        assert_eq!(significant(2.5e-7), "2.500e-7");
        assert_eq!(unit("reach.bin.at_secs"), "s");
        assert_eq!(unit("reach.bin.distance"), "units");
        assert_eq!(unit("file.log_likelihood"), "nats");
    }
}
