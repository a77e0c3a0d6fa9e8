//! `lfd dag`: the stage graph as text (with what each instance asks of a cluster), Mermaid or DOT.

use crate::cli::{Code, ExpArgs};
use petgraph::dot::{Config, Dot, RankDir};
use pipeline::Registry;
use pipeline::plan::NodeIndex;
use std::fmt::Write as _;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Format {
    Text,
    Mermaid,
    Dot,
}

pub fn run(registry: &Registry, exp: &ExpArgs, format: Format) -> anyhow::Result<Code> {
    let plan = match super::load(registry, exp) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    out_raw!("{}", render(&plan, format));
    Ok(Code::Ok)
}

/// One wire of the plan: upstream instance, its output, downstream instance, its input port and type.
struct Wire {
    from: NodeIndex,
    output: &'static str,
    to: NodeIndex,
    port: &'static str,
    ty: &'static str,
}

/// Every wire, downstream instances in topological order, ports in declaration order.
fn wires(plan: &pipeline::Plan<'_>) -> Vec<Wire> {
    plan.order()
        .into_iter()
        .flat_map(|to| {
            let n = &plan.graph[to];
            n.stage.inputs().iter().zip(&n.inputs).filter_map(move |(port, input)| {
                let (from, o) = (*input)?;
                Some(Wire {
                    from,
                    output: plan.graph[from].stage.outputs()[o].name,
                    to,
                    port: port.name,
                    ty: port.ty.name,
                })
            })
        })
        .collect()
}

/// The graph in the chosen format; nodes in topological order.
pub fn render(plan: &pipeline::Plan<'_>, format: Format) -> String {
    let mut out = String::new();
    let id = |n: NodeIndex| format!("n{}", n.index());
    let wires = wires(plan);
    match format {
        Format::Text => {
            for node in plan.order() {
                let r = plan.graph[node].resources;
                let _ = writeln!(
                    out,
                    "{} ({}) [{} {}, {} MB, {} min]",
                    plan.label(node),
                    plan.graph[node].stage.kind(),
                    r.cores,
                    if r.cores == 1 { "core" } else { "cores" },
                    r.memory_mb,
                    r.time_minutes
                );
                if let Some(d) = &plan.graph[node].description {
                    let _ = writeln!(out, "  # {d}");
                }
                for w in wires.iter().filter(|w| w.to == node) {
                    let _ = writeln!(out, "  {} <- {}/{} ({})", w.port, plan.label(w.from), w.output, w.ty);
                }
            }
        }
        Format::Mermaid => {
            out.push_str("flowchart LR\n");
            for node in plan.order() {
                let _ = writeln!(
                    out,
                    "  {}[\"{}<br/><i>{}</i>\"]",
                    id(node),
                    plan.label(node),
                    plan.graph[node].stage.kind()
                );
            }
            for w in &wires {
                let _ = writeln!(out, "  {} -->|{} → {}| {}", id(w.from), w.output, w.port, id(w.to));
            }
        }
        Format::Dot => {
            // petgraph writes (and escapes) the graph; node n is plan node n, so ids match the other formats.
            let mut g = petgraph::graph::DiGraph::<String, String>::new();
            for node in plan.order() {
                g.add_node(format!("{} ({})", plan.label(node), plan.graph[node].stage.kind()));
            }
            for w in &wires {
                g.add_edge(w.from, w.to, format!("{} → {}", w.output, w.port));
            }
            let config = [Config::RankDir(RankDir::LR)];
            let _ = write!(
                out,
                "{}",
                Dot::with_attr_getters(&g, &config, &|_, _| String::new(), &|_, _| "shape = box ".into())
            );
        }
    }
    out
}
