//! `lfd table`: a sweep as a table, one row per variant, its matrix values and the metrics of its latest run
//! (like `dvc exp show`), in the terminal, as Markdown or as CSV.

use crate::cli::{Code, ExpArgs};
use pipeline::exec::Workspace;
use pipeline::{Registry, record};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Format {
    Table,
    Markdown,
    Csv,
}

/// A sweep's rows: the parameter columns, the metric columns and one row of cells per variant.
pub struct Table {
    pub params: Vec<String>,
    pub metrics: Vec<String>,
    pub rows: Vec<(Vec<String>, BTreeMap<String, f64>)>,
}

pub fn run(registry: &Registry, ws: &Workspace, exp: &ExpArgs, format: Format) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let rec = match super::latest_run(ws, &plan, &exp.experiment) {
        Ok(r) => r,
        Err(code) => return Ok(code),
    };
    let table = build(&plan, &rec, ws, &|ty| registry.inline_in_lock(ty));
    out_raw!("{}", render(&table, format));
    Ok(Code::Ok)
}

/// Rows from a run record: a variant's metrics are those of the metric-typed outputs of its instances.
pub fn build(
    plan: &pipeline::Plan<'_>,
    rec: &record::RunRecord,
    ws: &Workspace,
    is_metric: &dyn Fn(&str) -> bool,
) -> Table {
    let params: Vec<String> =
        plan.variants.first().map(|v| v.values.iter().map(|(k, _)| k.clone()).collect()).unwrap_or_default();
    let mut metrics = BTreeSet::new();
    let mut rows = Vec::new();
    for v in &plan.variants {
        let cells: Vec<String> = v.values.iter().map(|(_, x)| x.to_string()).collect();
        let mut values = BTreeMap::new();
        for s in rec.stages.iter().filter(|s| s.variants.contains(&v.name)) {
            for o in s.outputs.iter().filter(|o| is_metric(&o.ty)) {
                if let Some(json) =
                    ws.cache.object(&o.hash).ok().flatten().and_then(|b| serde_json::from_slice(&b).ok())
                {
                    pipeline::lock::flatten(&json, &format!("{}/{}", s.stage, o.name), &mut values);
                }
            }
        }
        metrics.extend(values.keys().cloned());
        rows.push((cells, values));
    }
    Table { params, metrics: metrics.into_iter().collect(), rows }
}

fn number(x: Option<f64>) -> String {
    x.map_or_else(String::new, |x| {
        let s = if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) { format!("{x:.4e}") } else { format!("{x:.6}") };
        // No "-0.000000": a zero is a zero.
        if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
            s.trim_start_matches('-').to_owned()
        } else {
            s
        }
    })
}

/// The table as text, Markdown or CSV.
pub fn render(t: &Table, format: Format) -> String {
    let header: Vec<String> = t.params.iter().chain(&t.metrics).cloned().collect();
    let body: Vec<Vec<String>> = t
        .rows
        .iter()
        .map(|(cells, values)| {
            cells.iter().cloned().chain(t.metrics.iter().map(|m| number(values.get(m).copied()))).collect()
        })
        .collect();
    let mut s = String::new();
    match format {
        Format::Csv => {
            let quote = |c: &str| {
                if c.contains([',', '"', '\n']) { format!("\"{}\"", c.replace('"', "\"\"")) } else { c.to_owned() }
            };
            let _ = writeln!(s, "{}", header.iter().map(|h| quote(h)).collect::<Vec<_>>().join(","));
            for row in &body {
                let _ = writeln!(s, "{}", row.iter().map(|c| quote(c)).collect::<Vec<_>>().join(","));
            }
        }
        Format::Markdown => {
            let _ = writeln!(s, "| {} |", header.join(" | "));
            let _ = writeln!(
                s,
                "|{}",
                header
                    .iter()
                    .enumerate()
                    .map(|(i, _)| if i < t.params.len() { "---|" } else { "---:|" })
                    .collect::<String>()
            );
            for row in &body {
                let _ = writeln!(s, "| {} |", row.join(" | "));
            }
        }
        Format::Table => {
            let widths: Vec<usize> = (0..header.len())
                .map(|i| {
                    body.iter().map(|r| r[i].chars().count()).chain([header[i].chars().count()]).max().unwrap_or(0)
                })
                .collect();
            let line = |cells: &[String]| {
                cells
                    .iter()
                    .zip(&widths)
                    .enumerate()
                    .map(|(i, (c, w))| if i < t.params.len() { format!("{c:<w$}") } else { format!("{c:>w$}") })
                    .collect::<Vec<_>>()
                    .join("  ")
            };
            let _ = writeln!(s, "{}", line(&header));
            for row in &body {
                let _ = writeln!(s, "{}", line(row));
            }
        }
    }
    s
}
