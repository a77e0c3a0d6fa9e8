//! The loader's main pass: the experiment file's top level, every stage's params, facts and tolerances.

use super::overrides::{combinations, has_reference, set_node, set_param};
use super::{
    BTreeMap, Checked, DiGraph, Diagnostic, ExperimentSpec, Facts, Identity, InputRef, Key, Loader, Node, NodeIndex,
    Path, Plan, PlanNode, RawStage, Span, Stage, ToleranceSpec, Value, Variant, compact, known_keys, nearest, rng_seed,
    valid_id, yaml,
};

impl<'r> Loader<'r> {
    pub(super) fn error(&mut self, span: Option<Span>, message: impl Into<String>, hint: Option<String>) {
        let mut d = Diagnostic::new(span, message);
        d.hint = hint;
        self.diags.insert(d);
    }

    pub(super) fn load(&mut self, file: &Path, text: &str, source: u16, overrides: &[String]) -> Option<Plan<'r>> {
        let root = match yaml::parse(text, source) {
            Ok(root) => root,
            Err(d) => {
                self.diags.insert(d);
                return None;
            }
        };
        let Value::Map(entries) = &root.value else {
            self.error(Some(root.span), format!("an experiment must be a map, found {}", root.type_name()), None);
            return None;
        };
        self.unknown_keys(entries, &known_keys::<ExperimentSpec>(), "experiment");

        let name =
            match root.get("name") {
                Some(n) => match n.as_str() {
                    Some(s) if valid_id(s) => s.to_owned(),
                    None if !matches!(n.value, Value::Map(_) | Value::Seq(_)) => {
                        self.error(
                        Some(n.span),
                        format!(
                            "`name` must be an id (letters, digits, `_`, `-`), and YAML read this one as {}",
                            n.type_name()
                        ),
                        Some("YAML reads some plain words and numbers (`y`, `no`, `on`, `null`, `1e3`) as booleans, \
                              numbers or null: quote the name, e.g. `name: \"y\"`"
                            .into()),
                    );
                        String::new()
                    }
                    _ => {
                        self.error(
                            Some(n.span),
                            "`name` must be an id (letters, digits, `_`, `-`)",
                            Some("e.g. `name: mouse-3-demos`".into()),
                        );
                        String::new()
                    }
                },
                None => {
                    let stem = file.file_stem().map(|s| s.to_string_lossy().replace('.', "-")).unwrap_or_default();
                    if !valid_id(&stem) {
                        self.error(
                            Some(root.span),
                            format!("the file name `{stem}` is not an id, so it cannot name the experiment"),
                            Some("add `name: …` (letters, digits, `_`, `-`)".into()),
                        );
                    }
                    stem
                }
            };
        if name == "runs" {
            self.error(
                root.get("name").map_or(Some(root.span), |n| Some(n.span)),
                "`runs` is reserved for run records",
                Some("choose another `name`".into()),
            );
        }
        let seed = match root.get("seed") {
            Some(Node { value: Value::Int(i), .. }) if *i >= 0 => *i as u64,
            Some(n) => {
                let got = match &n.value {
                    Value::Int(i) => i.to_string(),
                    _ => n.type_name().to_owned(),
                };
                self.error(Some(n.span), format!("`seed` must be a non-negative integer, got {got}"), None);
                0
            }
            None => 0,
        };
        if let Some(d) = root.get("description")
            && d.as_str().is_none()
        {
            self.error(Some(d.span), "`description` must be a string", None);
        }
        let tolerances = self.tolerances(root.get("tolerances"));

        // Shared params.
        let mut params: Vec<(Key, Node)> = match root.get("params") {
            Some(Node { value: Value::Map(m), .. }) => m.clone(),
            Some(Node { value: Value::Null, .. }) | None => Vec::new(),
            Some(n) => {
                self.error(Some(n.span), format!("`params` must be a map, found {}", n.type_name()), None);
                Vec::new()
            }
        };
        for (k, _) in &params {
            if !valid_id(&k.name) {
                self.error(
                    Some(k.span),
                    format!("param name `{}` is not an id", k.name),
                    Some("use letters, digits, `_` and `-`".into()),
                );
            }
        }

        // Stages as written.
        let stages_node = root.get("stages");
        let raw = match stages_node {
            Some(Node { value: Value::Map(m), .. }) if !m.is_empty() => self.raw_stages(m),
            Some(n) => {
                self.error(
                    Some(n.span),
                    "`stages` must be a non-empty map of stage ids to stages",
                    Some("e.g. `stages: { demos: { kind: load_demos, params: { files: \"data/*.csv\" } } }`".into()),
                );
                return None;
            }
            None => {
                self.error(Some(root.span), "the experiment has no `stages`", Some("add a `stages:` map".into()));
                return None;
            }
        };
        self.check_tolerance_keys(root.get("tolerances"), &raw);
        let Some(order) = self.wiring(&raw) else {
            // Still check params of every stage whose kind is known, so all problems show at once.
            for rs in &raw {
                let Some((kind, _)) = rs.kind else { continue };
                let Some(stage) = self.registry.get(kind) else { continue };
                let mut pnode = rs.params.clone();
                let before = self.diags.len();
                self.substitute(&mut pnode, &params);
                self.check_params_around_unresolved(rs, stage, pnode, self.diags.len() > before);
            }
            return None;
        };

        // Overrides from the command line.
        let mut sets = Vec::new();
        for arg in overrides {
            if let Some(a) = self.parse_set(arg) {
                sets.push(a);
            }
        }
        let matrix = self.matrix(root.get("matrix"));
        for a in &sets {
            if matrix.iter().any(|(m, _)| m.path == a.path) {
                self.error(
                    Some(a.span),
                    format!("`--set {}` also appears in `matrix`", a.path.join(".")),
                    Some("remove it from one of them".into()),
                );
            }
        }
        for a in sets.iter().chain(matrix.iter().map(|(a, _)| a)) {
            self.check_assignment_target(a, &params, &raw);
        }
        for a in sets.iter().filter(|a| a.path.len() > 1 && a.path[0] == "params") {
            set_param(&mut params, &a.path[1..], a.value.clone());
        }
        let mut plan = Plan {
            name,
            file: file.to_path_buf(),
            base_dir: file.parent().map(Path::to_path_buf).unwrap_or_default(),
            read_roots: self.read_roots.clone(),
            seed,
            overrides: overrides.to_vec(),
            variants: Vec::new(),
            graph: DiGraph::new(),
            tolerances,
            params: serde_json::Value::Null,
            description: root.get("description").and_then(Node::as_str).map(str::to_owned),
        };
        let mut interned: BTreeMap<Identity, NodeIndex> = BTreeMap::new();
        for (vi, values) in combinations(&matrix).into_iter().enumerate() {
            let mut vparams = params.clone();
            for a in values.iter().filter(|a| a.path.len() > 1 && a.path[0] == "params") {
                set_param(&mut vparams, &a.path[1..], a.value.clone());
            }
            if vi == 0 {
                plan.params = Node { value: Value::Map(vparams.clone()), span: root.span }.to_json();
            }
            let name = values
                .iter()
                .map(|a| format!("{}={}", a.path.join("."), compact(&a.value.to_json())))
                .collect::<Vec<_>>()
                .join(",");
            let mut variant = Variant {
                name,
                values: values.iter().map(|a| (a.path.join("."), a.value.to_json())).collect(),
                stages: BTreeMap::new(),
            };
            // `--set seed=N` or a `seed` matrix: this variant's randomness derives from that seed.
            let vseed = sets
                .iter()
                .chain(values.iter())
                .filter(|a| a.path == ["seed"])
                .filter_map(|a| match a.value.value {
                    Value::Int(i) if i >= 0 => Some(i as u64),
                    _ => None,
                })
                .next_back()
                .unwrap_or(seed);
            for &si in &order {
                let rs = &raw[si];
                let Some((kind, _)) = rs.kind else { continue };
                let stage = self.registry.get(kind)?;
                let mut pnode = rs.params.clone();
                let before = self.diags.len();
                self.substitute(&mut pnode, &vparams);
                if self.diags.len() > before {
                    // The failed reference is reported; the other params are still checked, so that every
                    // problem shows in one pass.
                    self.check_params_around_unresolved(rs, stage, pnode, true);
                    continue;
                }
                for a in sets.iter().chain(values.iter()).filter(|a| a.path.len() > 1 && a.path[0] == rs.id.name) {
                    set_node(&mut pnode, &a.path[1..], a.value.clone());
                }
                let Some(checked) = self.check_params(rs, stage, &pnode) else { continue };
                let mut inputs = Vec::new();
                let mut wires = Vec::new();
                for port in stage.inputs() {
                    let Some((_, wire)) = rs.inputs.iter().find(|(k, _)| k.name == port.name) else {
                        if port.optional {
                            inputs.push(None);
                            wires.push(rs.params.span);
                            continue;
                        }
                        break;
                    };
                    let Some(r) = wire.as_str().and_then(|w| w.parse::<InputRef>().ok()) else {
                        break;
                    };
                    let Some(&up) = variant.stages.get(&r.stage) else {
                        break;
                    };
                    let up_stage = plan.graph[up].stage;
                    let Some(out) = up_stage.outputs().iter().position(|o| o.name == r.output) else {
                        break;
                    };
                    inputs.push(Some((up, out)));
                    wires.push(wire.span);
                }
                if inputs.len() != stage.inputs().len() {
                    continue; // An upstream failed to check; its errors are reported.
                }
                if !self.check_facts(&plan, rs, stage, &checked, &inputs, &wires, &pnode) {
                    continue;
                }
                let facts = {
                    let none = Facts::new();
                    let up: Vec<&Facts> =
                        inputs.iter().map(|i| i.map_or(&none, |(u, o)| &plan.graph[u].facts[o])).collect();
                    stage.output_facts(&checked, &up)
                };
                // Randomized instances with different seeds are different instances; deterministic ones are shared.
                let randomized = stage.randomized(&checked);
                let resources = rs.resources.over(stage.resources(&checked));
                let seed_part = if randomized { Some(vseed) } else { None };
                let ident = (rs.id.name.clone(), checked.json.to_string(), inputs.clone(), seed_part);
                let index = match interned.get(&ident) {
                    Some(&i) => i,
                    None => {
                        let i = plan.graph.add_node(PlanNode {
                            stage_id: rs.id.name.clone(),
                            stage,
                            params: checked,
                            randomized,
                            check_policy: rs.check.unwrap_or_else(|| stage.check_policy()),
                            description: rs.description.clone(),
                            facts,
                            inputs: inputs.clone(),
                            rng_seed: rng_seed(vseed, &rs.id.name),
                            seed: vseed,
                            variants: Vec::new(),
                            resources,
                        });
                        for &(up, _) in inputs.iter().flatten() {
                            plan.graph.update_edge(up, i, ());
                        }
                        interned.insert(ident, i);
                        i
                    }
                };
                plan.graph[index].variants.push(vi);
                variant.stages.insert(rs.id.name.clone(), index);
            }
            plan.variants.push(variant);
        }
        Some(plan)
    }

    /// Checks what is known of each wired output against what the input needs (both ends named), then the
    /// stage's own checks of params against its inputs. False when something failed.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn check_facts(
        &mut self,
        plan: &Plan<'r>,
        rs: &RawStage,
        stage: &dyn Stage,
        checked: &Checked,
        inputs: &[Option<(NodeIndex, usize)>],
        wires: &[Span],
        pnode: &Node,
    ) -> bool {
        let before = self.diags.len();
        let none = Facts::new();
        let up: Vec<&Facts> = inputs.iter().map(|i| i.map_or(&none, |(u, o)| &plan.graph[u].facts[o])).collect();
        for ((port, facts), (input, span)) in stage.inputs().iter().zip(&up).zip(inputs.iter().zip(wires)) {
            let Some((u, o)) = *input else { continue };
            for r in port.requires.iter().filter(|r| !facts.has(r.fact)) {
                let from = &plan.graph[u];
                self.error(
                    Some(*span),
                    format!(
                        "stage `{}`: input `{}` needs a {} {}, but `{}/{}` (`{}`) gives one that is not",
                        rs.id.name,
                        port.name,
                        port.ty.name,
                        r.meaning,
                        from.stage_id,
                        from.stage.outputs()[o].name,
                        from.stage.kind()
                    ),
                    Some(r.hint.to_owned()),
                );
            }
        }
        if self.diags.len() == before {
            let errors = stage.check_inputs(checked, &up);
            self.param_errors(rs, pnode, errors);
        }
        self.diags.len() == before
    }

    /// Checks a stage's params; when some `${params.X}` failed to resolve, those params are left out (their
    /// problem is reported already) and errors about them are dropped, so the others are still checked.
    pub(super) fn check_params_around_unresolved(
        &mut self,
        rs: &RawStage,
        stage: &dyn Stage,
        mut pnode: Node,
        unresolved: bool,
    ) {
        if !unresolved {
            self.check_params(rs, stage, &pnode);
            return;
        }
        let Value::Map(entries) = &mut pnode.value else { return };
        let removed: Vec<String> =
            entries.iter().filter(|(_, v)| has_reference(v)).map(|(k, _)| k.name.clone()).collect();
        entries.retain(|(k, _)| !removed.contains(&k.name));
        if let Err(errors) = stage.check(pnode.to_json()) {
            let kept = errors.into_iter().filter(|e| {
                let about_removed = e.path.first().is_some_and(|p| removed.contains(p))
                    || removed.iter().any(|r| e.message.contains(&format!("`{r}`")));
                !about_removed
            });
            self.param_errors(rs, &pnode, kept);
        }
    }

    /// Turns a stage's param errors into diagnostics at the offending values (or keys).
    pub(super) fn param_errors(
        &mut self,
        rs: &RawStage,
        pnode: &Node,
        errors: impl IntoIterator<Item = crate::stage::ParamError>,
    ) {
        for e in errors {
            let span = if e.path.is_empty() || matches!(pnode.value, Value::Null) {
                rs.params.span
            } else if e.on_key {
                pnode.key_span_at(e.path.iter().map(String::as_str))
            } else {
                pnode.span_at(e.path.iter().map(String::as_str))
            };
            self.error(Some(span), format!("stage `{}`: {}", rs.id.name, e.message), e.hint);
        }
    }

    /// Runs the kind's params check and turns its errors into diagnostics at the offending values.
    pub(super) fn check_params(&mut self, rs: &RawStage, stage: &dyn Stage, pnode: &Node) -> Option<Checked> {
        match stage.check(pnode.to_json()) {
            Ok(v) => {
                for pattern in stage.file_patterns(&v) {
                    let pattern = pattern.strip_prefix('!').map_or(pattern.clone(), str::to_owned);
                    if let Err(message) = crate::paths::check_pattern(&pattern, &self.canonical_base, &self.read_roots)
                    {
                        let span = pnode.find_str(&pattern).unwrap_or(rs.params.span);
                        self.error(
                            Some(span),
                            format!("stage `{}`: {message}", rs.id.name),
                            Some("paths are relative to the experiment file and stay inside the project (the nearest folder with `.git` or `lfd.toml`); `--allow-read DIR` admits another folder".into()),
                        );
                    }
                }
                Some(v)
            }
            Err(errors) => {
                self.param_errors(rs, pnode, errors);
                None
            }
        }
    }

    pub(super) fn unknown_keys(&mut self, entries: &[(Key, Node)], known: &[String], what: &str) {
        for (k, _) in entries {
            if !known.contains(&k.name) {
                let hint = match nearest(&k.name, known.iter().map(String::as_str)) {
                    Some(n) => format!("did you mean `{n}`?"),
                    None => format!("{what} keys are: {}", known.join(", ")),
                };
                self.error(Some(k.span), format!("unknown {what} key `{}`", k.name), Some(hint));
            }
        }
    }

    pub(super) fn tolerances(&mut self, node: Option<&Node>) -> BTreeMap<String, ToleranceSpec> {
        let mut out = BTreeMap::new();
        let Some(node) = node else { return out };
        let Value::Map(entries) = &node.value else {
            self.error(
                Some(node.span),
                "`tolerances` must be a map of `STAGE` or `STAGE/OUTPUT` to `{ abs, rel }`",
                None,
            );
            return out;
        };
        for (k, v) in entries {
            match serde_json::from_value::<ToleranceSpec>(v.to_json()) {
                Ok(t) if t.abs >= 0.0 && t.rel >= 0.0 && t.abs.is_finite() && t.rel.is_finite() => {
                    out.insert(k.name.clone(), t);
                }
                Ok(_) => self.error(
                    Some(v.span),
                    format!("tolerance `{}`: `abs` and `rel` must be finite and non-negative", k.name),
                    None,
                ),
                Err(e) => self.error(
                    Some(v.span),
                    format!("tolerance `{}`: {e}", k.name),
                    Some("write `{ abs: 1e-9, rel: 1e-6 }`".into()),
                ),
            }
        }
        out
    }

    /// Tolerance keys must be `*`, a stage id, or `STAGE/OUTPUT` naming an output of that stage's kind.
    pub(super) fn check_tolerance_keys(&mut self, node: Option<&Node>, raw: &[RawStage]) {
        let Some(Node { value: Value::Map(entries), .. }) = node else { return };
        for (k, _) in entries {
            if k.name == "*" {
                continue;
            }
            let (stage, output) = match k.name.split_once('/') {
                Some((s, o)) => (s, Some(o)),
                None => (k.name.as_str(), None),
            };
            let Some(rs) = raw.iter().find(|r| r.id.name == stage) else {
                let hint = match nearest(stage, raw.iter().map(|r| r.id.name.as_str())) {
                    Some(n) => format!("did you mean `{n}`?"),
                    None => "keys are `*`, a stage id, or `STAGE/OUTPUT`".into(),
                };
                self.error(Some(k.span), format!("tolerance `{}`: no stage `{stage}`", k.name), Some(hint));
                continue;
            };
            if let (Some(output), Some((kind, _))) = (output, rs.kind) {
                let outs: Vec<&str> =
                    self.registry.get(kind).map(|s| s.outputs().iter().map(|o| o.name).collect()).unwrap_or_default();
                if !outs.contains(&output) {
                    let hint = match nearest(output, outs.iter().copied()) {
                        Some(n) => format!("did you mean `{stage}/{n}`?"),
                        None => format!("`{kind}` outputs are: {}", outs.join(", ")),
                    };
                    self.error(
                        Some(k.span),
                        format!("tolerance `{}`: `{kind}` has no output `{output}`", k.name),
                        Some(hint),
                    );
                }
            }
        }
    }
}
