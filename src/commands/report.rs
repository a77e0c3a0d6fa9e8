//! `lfd report`: one self-contained HTML page per run: figures (inline SVG), metrics, stage results, params and the experiment file.

use crate::cli::{Code, ExpArgs};
use pipeline::exec::Workspace;
use pipeline::record::RunRecord;
use pipeline::{Artifact as _, Plan, Registry, Role};
use serde::Serialize;
use stages::types::GmmSet;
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

/// The page's data; `templates/report.html` lays it out and escapes every value but the inline SVGs.
#[derive(Serialize)]
struct Page {
    title: String,
    description: Option<String>,
    status: String,
    seed: u64,
    version: String,
    instances: usize,
    wall: String,
    overrides: String,
    sweep: Option<Sweep>,
    selections: Vec<Selection>,
    warnings: Vec<Warning>,
    metrics: Vec<MetricGroup>,
    figure_groups: Vec<FigureGroup>,
    stages: Vec<StageRow>,
    params: String,
    experiment: String,
}

#[derive(Serialize)]
struct Sweep {
    variants: usize,
    columns: Vec<String>,
    rows: Vec<Vec<String>>,
}

#[derive(Serialize)]
struct Selection {
    label: String,
    rows: Vec<SelectionRow>,
    curves: Vec<Curve>,
    /// The leave-one-demo-out table (`select: reproduction`): one row per K, one column per left-out demo.
    loo: Option<LooTable>,
}

#[derive(Serialize)]
struct LooTable {
    demos: Vec<usize>,
    rows: Vec<LooRow>,
}

#[derive(Serialize)]
struct LooRow {
    k: usize,
    chosen: bool,
    mean: String,
    errors: Vec<String>,
}

/// A frame's selection curve: the score of each candidate K, drawn as an inline SVG by the template.
#[derive(Serialize)]
struct Curve {
    frame: String,
    score: &'static str,
    /// `x,y x,y …` in the 240 × 120 plot, candidates in K order.
    points: String,
    dots: Vec<Dot>,
    low: String,
    high: String,
}

#[derive(Serialize)]
struct Dot {
    x: String,
    y: String,
    k: usize,
    chosen: bool,
}

/// The selection curve of one frame, when there are at least two candidates: held-out log-likelihood per sample
/// where it was computed, −BIC otherwise (higher is better either way).
fn curve(f: &stages::types::FrameModel) -> Option<Curve> {
    let mut c: Vec<&stages::types::Candidate> = f.candidates.iter().collect();
    if c.len() < 2 {
        return None;
    }
    c.sort_by_key(|x| x.components);
    let held_out = c.iter().all(|x| x.held_out_ll.is_some());
    let score = |x: &stages::types::Candidate| if held_out { x.held_out_ll.unwrap_or(f64::NAN) } else { -x.bic };
    let (k0, k1) = (c[0].components as f64, c[c.len() - 1].components as f64);
    let (lo, hi) =
        c.iter().map(|x| score(x)).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(s), b.max(s)));
    if !(lo.is_finite() && hi.is_finite()) {
        return None;
    }
    let span = if hi > lo { hi - lo } else { 1.0 };
    let place = |x: &stages::types::Candidate| {
        (20.0 + 200.0 * (x.components as f64 - k0) / (k1 - k0).max(1.0), 100.0 - 80.0 * (score(x) - lo) / span)
    };
    let chosen = f.model.priors.len();
    let dots: Vec<Dot> = c
        .iter()
        .map(|x| {
            let (px, py) = place(x);
            Dot { x: format!("{px:.1}"), y: format!("{py:.1}"), k: x.components, chosen: x.components == chosen }
        })
        .collect();
    let points = dots.iter().map(|d| format!("{},{}", d.x, d.y)).collect::<Vec<_>>().join(" ");
    Some(Curve {
        frame: f.name.clone(),
        score: if held_out { "held-out log-likelihood per sample" } else { "−BIC" },
        points,
        dots,
        low: significant(lo),
        high: significant(hi),
    })
}

#[derive(Serialize)]
struct SelectionRow {
    frame: String,
    k_chosen: usize,
    k: usize,
    chosen: bool,
    ll: String,
    bic: String,
    aic: String,
    held_out: String,
}

#[derive(Serialize)]
struct Warning {
    label: String,
    message: String,
}

#[derive(Serialize)]
struct MetricGroup {
    label: String,
    values: Vec<MetricRow>,
}

#[derive(Serialize)]
struct MetricRow {
    name: String,
    value: String,
    unit: &'static str,
}

#[derive(Serialize)]
struct FigureGroup {
    label: String,
    /// In a sweep each variant's figures fold away under its name; the table above compares the variants.
    fold: bool,
    figures: Vec<Figure>,
}

#[derive(Serialize)]
struct Figure {
    name: String,
    svg: String,
}

#[derive(Serialize)]
struct StageRow {
    label: String,
    kind: String,
    description: String,
    failed: bool,
    result: String,
    error: Option<String>,
    ms: String,
    key: String,
    params: String,
}

const TEMPLATE: &str = include_str!("../templates/report.html");

fn render(ws: &Workspace, plan: &Plan<'_>, rec: &RunRecord) -> String {
    let role = |ty: &str| plan.artifact(ty).map(|a| a.role);
    let is_svg_figure = |ty: &str| plan.artifact(ty).is_some_and(|a| a.role == Role::Figure && a.ext == "svg");
    let view = |o: &pipeline::cache::OutputRef| {
        let bytes = ws.cache.object(&o.hash).ok().flatten()?;
        plan.artifact(&o.ty).and_then(|a| a.raw_view(&bytes)).and_then(Result::ok)
    };
    let pretty = |v: &serde_json::Value| serde_json::to_string_pretty(v).unwrap_or_else(|e| e.to_string());
    let sweep = (plan.variants.len() > 1).then(|| {
        let t = super::table::build(plan, rec, ws, &|ty| role(ty) == Some(Role::Metrics));
        Sweep {
            variants: plan.variants.len(),
            columns: t.params.iter().chain(&t.metrics).cloned().collect(),
            rows: t
                .rows
                .iter()
                .map(|(cells, values)| {
                    let metrics =
                        t.metrics.iter().map(|m| values.get(m).map(|x| format!("{x:.6}")).unwrap_or_default());
                    cells.iter().cloned().chain(metrics).collect()
                })
                .collect(),
        }
    });
    // Model selection: the chosen number of components per frame, with every candidate's scores.
    let mut selections = Vec::new();
    for s in &rec.stages {
        for o in s.outputs.iter().filter(|o| o.ty == GmmSet::TYPE) {
            let Some(set) = ws.cache.object(&o.hash).ok().flatten().and_then(|b| GmmSet::decode(&b).ok()) else {
                continue;
            };
            let num = |x: Option<f64>| x.map_or_else(|| "—".into(), |x| format!("{x:.4}"));
            let rows = set
                .frames
                .iter()
                .flat_map(|f| {
                    let chosen = f.model.priors.len();
                    f.candidates.iter().map(move |c| SelectionRow {
                        frame: f.name.clone(),
                        k_chosen: chosen,
                        k: c.components,
                        chosen: c.components == chosen,
                        ll: num(Some(c.log_likelihood)),
                        bic: num(Some(c.bic)),
                        aic: num(Some(c.aic)),
                        held_out: num(c.held_out_ll),
                    })
                })
                .collect();
            let curves = set.frames.iter().filter_map(curve).collect();
            // The reproduction errors are the same for every frame (one K for all): the first frame's table.
            let loo =
                set.frames.first().filter(|f| f.candidates.iter().any(|c| !c.held_out_errors.is_empty())).map(|f| {
                    let demos = f.candidates.iter().map(|c| c.held_out_errors.len()).max().unwrap_or(0);
                    LooTable {
                        demos: (1..=demos).collect(),
                        rows: f
                            .candidates
                            .iter()
                            .map(|c| LooRow {
                                k: c.components,
                                chosen: c.components == f.model.priors.len(),
                                mean: num(c.held_out_error),
                                errors: c.held_out_errors.iter().map(|e| format!("{e:.4}")).collect(),
                            })
                            .collect(),
                    }
                });
            selections.push(Selection { label: s.label(), rows, curves, loo });
        }
    }
    let warnings = rec
        .stages
        .iter()
        .flat_map(|s| s.warnings.iter().map(|w| Warning { label: s.label(), message: w.clone() }))
        .collect();
    let metrics = rec
        .stages
        .iter()
        .flat_map(|s| s.outputs.iter().filter(|o| role(&o.ty) == Some(Role::Metrics)).map(move |o| (s, o)))
        .filter_map(|(s, o)| {
            let v = view(o)?;
            let values = v.get("values").and_then(|x| x.as_object()).map_or_else(Vec::new, |values| {
                values
                    .iter()
                    .map(|(k, x)| MetricRow {
                        name: k.clone(),
                        value: x.as_f64().map_or_else(|| x.to_string(), significant),
                        unit: unit(k),
                    })
                    .collect()
            });
            Some(MetricGroup { label: s.label(), values })
        })
        .collect();
    let sweep_folds = plan.variants.len() > 1;
    let mut figure_groups: Vec<FigureGroup> = Vec::new();
    for s in &rec.stages {
        let figures: Vec<Figure> = s
            .outputs
            .iter()
            .filter(|o| is_svg_figure(&o.ty))
            .filter_map(|o| {
                let bytes = ws.cache.object(&o.hash).ok().flatten()?;
                let svg = String::from_utf8_lossy(&bytes);
                let svg = svg.trim_start_matches(|c| c != '<').to_owned();
                Some(Figure { name: o.name.clone(), svg })
            })
            .collect();
        if !figures.is_empty() {
            figure_groups.push(FigureGroup { label: s.label(), fold: sweep_folds, figures });
        }
    }
    let stages = rec
        .stages
        .iter()
        .map(|s| StageRow {
            label: s.label(),
            kind: s.kind.clone(),
            description: s.description.clone().unwrap_or_default(),
            failed: !s.result.starts_with("done"),
            result: s.result.clone(),
            error: s.error.clone(),
            ms: format!("{:.1}", s.duration_ms),
            key: s.key.map(|k| k.short()).unwrap_or_default(),
            params: pretty(&s.params),
        })
        .collect();
    let title = format!("lfd report: {}", plan.name);
    let page = Page {
        title,
        description: plan.description.clone(),
        status: rec.status.clone(),
        seed: rec.seed,
        version: rec.lfd_version.clone(),
        instances: rec.stages.len(),
        wall: format!("{:.1}", rec.wall_ms),
        overrides: if rec.overrides.is_empty() { "none".into() } else { rec.overrides.join(" ") },
        sweep,
        selections,
        warnings,
        metrics,
        figure_groups,
        stages,
        params: pretty(&plan.params),
        experiment: std::fs::read_to_string(&plan.file).unwrap_or_else(|e| format!("(cannot read the file: {e})")),
    };
    super::html::render("report.html", TEMPLATE, &page)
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
