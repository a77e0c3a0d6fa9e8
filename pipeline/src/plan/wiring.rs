//! Stages as written, their wires checked by port and type, and the topological order (or the cycle).

use super::{
    BTreeMap, BTreeSet, CheckPolicy, DiGraph, InputRef, Key, Loader, Node, NodeIndex, RawStage, ResourcesOverride,
    StageSpec, Value, known_keys, nearest, valid_id,
};
use crate::spec::{ResourcesSpec, parse_memory, parse_minutes};

/// Reads a `resources:` amount (memory in megabytes, time in minutes) from its text.
type ParseAmount = fn(&str) -> Result<u64, String>;

impl Loader<'_> {
    pub(super) fn raw_stages(&mut self, entries: &[(Key, Node)]) -> Vec<RawStage> {
        let known = known_keys::<StageSpec>();
        let mut out = Vec::new();
        for (id, body) in entries {
            if !valid_id(&id.name) {
                self.error(
                    Some(id.span),
                    format!("stage id `{}` is invalid", id.name),
                    Some(
                        "ids are letters, digits, `_` and `-`, starting with a letter; `/` and `.` are not allowed"
                            .into(),
                    ),
                );
            }
            let Value::Map(fields) = &body.value else {
                self.error(
                    Some(body.span),
                    format!("stage `{}` must be a map with `kind`, `inputs` and `params`", id.name),
                    None,
                );
                continue;
            };
            self.unknown_keys(fields, &known, "stage");
            let kind = match body.get("kind") {
                Some(k) => match k.as_str() {
                    Some(name) => match self.registry.iter().find(|s| s.kind() == name) {
                        Some(stage) => Some((stage.kind(), k.span)),
                        None => {
                            let hint = match nearest(name, self.registry.kinds()) {
                                Some(n) => format!("did you mean `{n}`?"),
                                None => {
                                    format!("known kinds: {}", self.registry.kinds().collect::<Vec<_>>().join(", "))
                                }
                            };
                            self.error(
                                Some(k.span),
                                format!("stage `{}`: unknown stage kind `{name}`", id.name),
                                Some(hint),
                            );
                            None
                        }
                    },
                    None => {
                        self.error(Some(k.span), format!("stage `{}`: `kind` must be a string", id.name), None);
                        None
                    }
                },
                None => {
                    self.error(
                        Some(id.span),
                        format!("stage `{}` has no `kind`", id.name),
                        Some("e.g. `kind: align` (see `lfd stages`)".into()),
                    );
                    None
                }
            };
            let inputs = match body.get("inputs") {
                Some(Node { value: Value::Map(m), .. }) => m.clone(),
                Some(Node { value: Value::Null, .. }) | None => Vec::new(),
                Some(n) => {
                    self.error(
                        Some(n.span),
                        format!("stage `{}`: `inputs` must be a map of port to `STAGE/OUTPUT`", id.name),
                        None,
                    );
                    Vec::new()
                }
            };
            if let Some(d) = body.get("description")
                && d.as_str().is_none()
            {
                self.error(Some(d.span), format!("stage `{}`: `description` must be a string", id.name), None);
            }
            let check = match body.get("check") {
                None => None,
                Some(c) => match c.as_str() {
                    Some("recompute") => Some(CheckPolicy::Recompute),
                    Some("trust") => Some(CheckPolicy::Trust),
                    _ => {
                        self.error(
                            Some(c.span),
                            format!("stage `{}`: `check` must be `recompute` or `trust`", id.name),
                            Some("`trust` lets `lfd check` take a verified cache entry instead of recomputing".into()),
                        );
                        None
                    }
                },
            };
            let resources = body.get("resources").map(|r| self.resources(&id.name, r)).unwrap_or_default();
            let params = body.get("params").cloned().unwrap_or(Node { value: Value::Null, span: id.span });
            if !matches!(params.value, Value::Map(_) | Value::Null) {
                self.error(Some(params.span), format!("stage `{}`: `params` must be a map", id.name), None);
            }
            let description = body.get("description").and_then(Node::as_str).map(str::to_owned);
            out.push(RawStage { id: id.clone(), kind, inputs, params, description, check, resources });
        }
        out
    }

    /// A stage's `resources:`: each field checked (a number in range, a memory or time with a unit).
    fn resources(&mut self, stage: &str, node: &Node) -> ResourcesOverride {
        let mut out = ResourcesOverride::default();
        let Value::Map(fields) = &node.value else {
            self.error(
                Some(node.span),
                format!("stage `{stage}`: `resources` must be a map"),
                Some("e.g. `resources: { cores: 4, memory: 8G, time: 2h }`".into()),
            );
            return out;
        };
        self.unknown_keys(fields, &known_keys::<ResourcesSpec>(), "resources");
        // A number, or text with a unit; both go through the same parser so `4` and `"4"` agree.
        let text = |n: &Node| match &n.value {
            Value::Int(i) => Some(i.to_string()),
            Value::Float(f) => Some(f.to_string()),
            Value::Str(s) => Some(s.clone()),
            _ => None,
        };
        if let Some(c) = node.get("cores") {
            match text(c).and_then(|t| t.trim().parse::<u32>().ok()) {
                Some(n) if (1..=4096).contains(&n) => out.cores = Some(n),
                _ => self.error(
                    Some(c.span),
                    format!("stage `{stage}`: `resources.cores` must be a whole number from 1 to 4096"),
                    None,
                ),
            }
        }
        let amounts: [(&str, ParseAmount, &str); 2] = [
            ("memory", parse_memory, "megabytes as a number, or with a unit: `512M`, `4G`"),
            ("time", parse_minutes, "minutes as a number, or `90m`, `2h`, `1d`, `H:MM:SS`"),
        ];
        for (field, parse, hint) in amounts {
            let Some(v) = node.get(field) else { continue };
            match text(v).ok_or_else(|| "must be a number or text".to_owned()).and_then(|t| parse(&t)) {
                Ok(n) if field == "memory" => out.memory_mb = Some(n),
                Ok(n) => out.time_minutes = Some(n),
                Err(e) => {
                    self.error(Some(v.span), format!("stage `{stage}`: `resources.{field}`: {e}"), Some(hint.into()));
                }
            }
        }
        out
    }

    /// Checks every wire and returns the stages in topological order (by position in `raw`).
    pub(super) fn wiring(&mut self, raw: &[RawStage]) -> Option<Vec<usize>> {
        let index: BTreeMap<&str, usize> = raw.iter().enumerate().map(|(i, s)| (s.id.name.as_str(), i)).collect();
        let mut graph = DiGraph::<usize, ()>::new();
        let nodes: Vec<NodeIndex> = (0..raw.len()).map(|i| graph.add_node(i)).collect();
        let mut wired_ok = true;
        for (si, s) in raw.iter().enumerate() {
            let Some((kind, kind_span)) = s.kind else {
                wired_ok = false;
                continue;
            };
            let Some(stage) = self.registry.get(kind) else {
                continue;
            };
            for (port, wire) in &s.inputs {
                let Some(want) = stage.inputs().iter().find(|p| p.name == port.name) else {
                    let names: Vec<&str> = stage.inputs().iter().map(|p| p.name).collect();
                    let hint = match nearest(&port.name, names.iter().copied()) {
                        Some(n) => format!("did you mean `{n}`?"),
                        None if names.is_empty() => format!("`{kind}` takes no inputs"),
                        None => format!("`{kind}` inputs are: {}", names.join(", ")),
                    };
                    self.error(
                        Some(port.span),
                        format!("stage `{}`: `{kind}` has no input `{}`", s.id.name, port.name),
                        Some(hint),
                    );
                    wired_ok = false;
                    continue;
                };
                let parsed = match wire.as_str().map(str::parse::<InputRef>) {
                    Some(Ok(r)) => r,
                    Some(Err(msg)) => {
                        self.error(
                            Some(wire.span),
                            format!("stage `{}`: input `{}`: {msg}", s.id.name, port.name),
                            Some("e.g. `demos: load/demos`".into()),
                        );
                        wired_ok = false;
                        continue;
                    }
                    None => {
                        self.error(
                            Some(wire.span),
                            format!("stage `{}`: input `{}` must be a string `STAGE/OUTPUT`", s.id.name, port.name),
                            None,
                        );
                        wired_ok = false;
                        continue;
                    }
                };
                let Some(&up) = index.get(parsed.stage.as_str()) else {
                    let hint = match nearest(&parsed.stage, index.keys().copied()) {
                        Some(n) => format!("did you mean `{n}/{}`?", parsed.output),
                        None => format!("stages are: {}", index.keys().copied().collect::<Vec<_>>().join(", ")),
                    };
                    self.error(
                        Some(wire.span),
                        format!(
                            "stage `{}`: input `{}` refers to unknown stage `{}`",
                            s.id.name, port.name, parsed.stage
                        ),
                        Some(hint),
                    );
                    wired_ok = false;
                    continue;
                };
                graph.update_edge(nodes[up], nodes[si], ());
                let Some((up_kind, _)) = raw[up].kind else {
                    continue;
                };
                let Some(up_stage) = self.registry.get(up_kind) else {
                    continue;
                };
                match up_stage.outputs().iter().find(|o| o.name == parsed.output) {
                    None => {
                        let outs: Vec<String> =
                            up_stage.outputs().iter().map(|o| format!("`{}` ({})", o.name, o.ty)).collect();
                        self.error(
                            Some(wire.span),
                            format!(
                                "stage `{}`: input `{}`: stage `{}` (`{up_kind}`) has no output `{}`",
                                s.id.name, port.name, parsed.stage, parsed.output
                            ),
                            Some(format!("its outputs are {}", outs.join(", "))),
                        );
                        wired_ok = false;
                    }
                    Some(got) if got.ty != want.ty => {
                        let hint = raw
                            .iter()
                            .find_map(|r| {
                                let st = self.registry.get(r.kind?.0)?;
                                let o = st.outputs().iter().find(|o| o.ty == want.ty)?;
                                Some(format!("stage `{}` has output `{}`", r.id.name, o.name))
                            })
                            .unwrap_or_else(|| format!("a `{}` comes from {}", want.ty, self.producers(want.ty.name)));
                        self.error(
                            Some(wire.span),
                            format!(
                                "stage `{}`: input `{}` wants `{}`, but `{parsed}` is `{}`",
                                s.id.name, port.name, want.ty, got.ty
                            ),
                            Some(hint),
                        );
                        wired_ok = false;
                    }
                    Some(_) => {}
                }
            }
            for want in stage.inputs().iter().filter(|p| !p.optional) {
                if !s.inputs.iter().any(|(k, _)| k.name == want.name) {
                    self.error(
                        Some(kind_span),
                        format!("stage `{}`: input `{}` ({}) is not wired", s.id.name, want.name, want.ty),
                        Some(format!(
                            "add `inputs: {{ {}: STAGE/OUTPUT }}`; {} produces a `{}`",
                            want.name,
                            self.producers(want.ty.name),
                            want.ty
                        )),
                    );
                    wired_ok = false;
                }
            }
        }
        // Cycles: report each strongly connected component as a loop.
        let mut acyclic = true;
        for scc in petgraph::algo::tarjan_scc(&graph) {
            let self_loop = scc.len() == 1 && graph.contains_edge(scc[0], scc[0]);
            if scc.len() > 1 || self_loop {
                acyclic = false;
                let mut ids: Vec<usize> = scc.iter().map(|n| graph[*n]).collect();
                ids.sort_unstable();
                let cycle = cycle_path(&graph, &nodes, &ids);
                let names: Vec<&str> = cycle.iter().map(|&i| raw[i].id.name.as_str()).collect();
                self.error(
                    Some(raw[ids[0]].id.span),
                    format!("stages form a cycle: {}", names.join(" -> ")),
                    Some("a stage cannot depend on its own output; remove one of these inputs".into()),
                );
            }
        }
        if !acyclic || !wired_ok || !self.diags.is_empty() {
            return None;
        }
        let sorted = petgraph::algo::toposort(&graph, None).ok()?;
        // Stable order: the toposort visiting order depends only on the graph, which depends only on the file.
        Some(sorted.into_iter().map(|n| graph[n]).collect())
    }

    /// A kind that produces `ty`, for a hint: the first by name, and a pointer to the full list (so that a new
    /// kind does not reword every message about an unwired input).
    pub(super) fn producers(&self, ty: &str) -> String {
        let mut names =
            self.registry.iter().filter(|s| s.outputs().iter().any(|o| o.ty.name == ty)).map(crate::stage::Stage::kind);
        match (names.next(), names.next()) {
            (None, _) => "no known stage".into(),
            (Some(one), None) => format!("`{one}`"),
            (Some(first), Some(_)) => format!("a stage such as `{first}` (`lfd stages` lists every kind)"),
        }
    }
}

/// The cycle through the given strongly connected node positions, starting at the smallest, ending where it began.
pub(super) fn cycle_path(graph: &DiGraph<usize, ()>, nodes: &[NodeIndex], members: &[usize]) -> Vec<usize> {
    let start = members[0];
    let mut path = vec![start];
    let mut seen = BTreeSet::from([start]);
    let mut current = start;
    loop {
        let mut next: Vec<usize> =
            graph.neighbors(nodes[current]).map(|n| graph[n]).filter(|i| members.contains(i)).collect();
        next.sort_unstable();
        if next.contains(&start) && (path.len() == members.len() || next.iter().all(|n| seen.contains(n))) {
            path.push(start);
            return path;
        }
        match next.into_iter().find(|n| !seen.contains(n)) {
            Some(n) => {
                seen.insert(n);
                path.push(n);
                current = n;
            }
            None => {
                path.push(start);
                return path;
            }
        }
    }
}
