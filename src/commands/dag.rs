//! `lfd dag`: the stage graph as text, Mermaid or DOT.

use crate::cli::{Code, ExpArgs};
use pipeline::Registry;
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
    print!("{}", render(&plan, format));
    Ok(Code::Ok)
}

/// The graph in the chosen format; nodes in topological order.
pub fn render(plan: &pipeline::Plan<'_>, format: Format) -> String {
    let mut out = String::new();
    let id = |i: usize| format!("n{i}");
    match format {
        Format::Text => {
            for node in plan.order() {
                let n = &plan.graph[node];
                let _ = writeln!(out, "{} ({})", plan.label(node), n.stage.kind());
                for (port, (up, o)) in n.stage.inputs().iter().zip(&n.inputs) {
                    let u = &plan.graph[*up];
                    let _ = writeln!(
                        out,
                        "  {} <- {}/{} ({})",
                        port.name,
                        plan.label(*up),
                        u.stage.outputs()[*o].name,
                        port.ty
                    );
                }
            }
        }
        Format::Mermaid => {
            out.push_str("flowchart LR\n");
            for node in plan.order() {
                let _ = writeln!(
                    out,
                    "  {}[\"{}<br/><i>{}</i>\"]",
                    id(node.index()),
                    plan.label(node),
                    plan.graph[node].stage.kind()
                );
            }
            for node in plan.order() {
                let n = &plan.graph[node];
                for (port, (up, o)) in n.stage.inputs().iter().zip(&n.inputs) {
                    let name = plan.graph[*up].stage.outputs()[*o].name;
                    let _ = writeln!(out, "  {} -->|{name} → {}| {}", id(up.index()), port.name, id(node.index()));
                }
            }
        }
        Format::Dot => {
            out.push_str("digraph lfd {\n  rankdir=LR;\n  node [shape=box];\n");
            for node in plan.order() {
                let _ = writeln!(
                    out,
                    "  {} [label=\"{}\\n({})\"];",
                    id(node.index()),
                    plan.label(node),
                    plan.graph[node].stage.kind()
                );
            }
            for node in plan.order() {
                let n = &plan.graph[node];
                for (port, (up, o)) in n.stage.inputs().iter().zip(&n.inputs) {
                    let name = plan.graph[*up].stage.outputs()[*o].name;
                    let _ = writeln!(
                        out,
                        "  {} -> {} [label=\"{name} → {}\"];",
                        id(up.index()),
                        id(node.index()),
                        port.name
                    );
                }
            }
            out.push_str("}\n");
        }
    }
    out
}
