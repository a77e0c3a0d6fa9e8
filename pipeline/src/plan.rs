//! Turns experiment YAML into a checked plan: params substituted, overrides and sweeps applied, wiring typed, a DAG.
//! Collects every problem before failing. Never runs a stage.

use crate::artifact::Facts;
use crate::diag::{Diagnostic, Diagnostics, Sources, Span, nearest};
use crate::spec::{ExperimentSpec, StageSpec, ToleranceSpec, known_keys};
use crate::stage::{CheckPolicy, Checked, Registry, Stage};
use crate::yaml::{self, Key, Node, Value};
use petgraph::graph::DiGraph;
pub use petgraph::graph::NodeIndex;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// A checked, resolved experiment, ready to run. Only [`load`] makes one.
pub struct Plan<'r> {
    pub name: String,
    /// The experiment file and the folder its relative paths resolve against.
    pub file: PathBuf,
    pub base_dir: PathBuf,
    /// Folders files may be read from (canonical): the project root first, then folders allowed explicitly.
    pub read_roots: Vec<PathBuf>,
    pub seed: u64,
    /// The `--set` arguments as given.
    pub overrides: Vec<String>,
    pub variants: Vec<Variant>,
    /// Stage instances; an edge goes from an upstream instance to the one that reads it.
    pub graph: DiGraph<PlanNode<'r>, ()>,
    pub tolerances: BTreeMap<String, ToleranceSpec>,
    /// Experiment params after overrides (for reports).
    pub params: serde_json::Value,
    pub description: Option<String>,
}

/// One combination of matrix values (the only one when there is no matrix).
#[derive(Clone, Debug)]
pub struct Variant {
    /// `""` without a matrix, else `key=value,key=value`.
    pub name: String,
    pub values: Vec<(String, serde_json::Value)>,
    /// Stage id → instance.
    pub stages: BTreeMap<String, NodeIndex>,
}

/// One stage instance: a stage of the experiment with its params resolved for one or more variants.
pub struct PlanNode<'r> {
    pub stage_id: String,
    pub stage: &'r dyn Stage,
    /// Checked params: canonical JSON and the typed value the run receives.
    pub params: Checked,
    /// Whether the stage draws random numbers with these params (then `rng_seed` is in its key).
    pub randomized: bool,
    /// How `lfd check` verifies this instance (the kind's default, or the stage's `check:` in YAML).
    pub check_policy: CheckPolicy,
    /// The stage's `description:` from YAML, shown in `lfd dag` and the report.
    pub description: Option<String>,
    /// What is known of each output at load time.
    pub facts: Vec<Facts>,
    /// Per input port, in the order of the kind's inputs: the upstream instance and its output index.
    pub inputs: Vec<(NodeIndex, usize)>,
    pub rng_seed: u64,
    /// The experiment seed `rng_seed` derives from (the file's, or a `seed` override or matrix value).
    pub seed: u64,
    /// Indices into [`Plan::variants`] that use this instance.
    pub variants: Vec<usize>,
}

impl Plan<'_> {
    /// The artifact type of that name, as some port of the plan's stages declares it.
    pub fn artifact(&self, ty: &str) -> Option<crate::artifact::ArtifactType> {
        self.graph
            .node_weights()
            .flat_map(|n| n.stage.inputs().iter().chain(n.stage.outputs()))
            .find(|p| p.ty.name == ty)
            .map(|p| p.ty)
    }

    /// Instances in a deterministic topological order.
    pub fn order(&self) -> Vec<NodeIndex> {
        // Nodes are added in dependency order (upstream first), so index order is topological.
        self.graph.node_indices().collect()
    }

    /// The folder name of this configuration's outputs and run records: the experiment's name for the committed
    /// configuration, `NAME@OVERRIDES` for a run with `--set` (so that it never replaces or mixes with the
    /// committed results).
    pub fn output_name(&self) -> String {
        if self.overrides.is_empty() {
            self.name.clone()
        } else {
            format!("{}@{}", self.name, folder_name(&self.overrides.join(",")))
        }
    }

    /// Folders (relative to the experiment's output folder) where an instance's outputs are shown.
    pub fn output_dirs(&self, node: NodeIndex) -> Vec<PathBuf> {
        let n = &self.graph[node];
        if self.variants.len() == 1 || n.variants.len() == self.variants.len() {
            vec![PathBuf::from(&n.stage_id)]
        } else {
            n.variants.iter().map(|&v| Path::new(&folder_name(&self.variants[v].name)).join(&n.stage_id)).collect()
        }
    }

    /// A label for messages: `gmm` or `gmm [gmm.components=2]`.
    pub fn label(&self, node: NodeIndex) -> String {
        let n = &self.graph[node];
        if self.variants.len() == 1 || n.variants.len() == self.variants.len() {
            n.stage_id.clone()
        } else {
            let names: Vec<&str> = n.variants.iter().map(|&v| self.variants[v].name.as_str()).collect();
            format!("{} [{}]", n.stage_id, names.join("; "))
        }
    }
}

/// A wire `STAGE/OUTPUT`, parsed once.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct InputRef {
    pub stage: String,
    pub output: String,
}

impl FromStr for InputRef {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once('/') {
            Some((stage, output)) if valid_id(stage) && valid_id(output) => {
                Ok(Self { stage: stage.to_owned(), output: output.to_owned() })
            }
            _ => Err(format!("`{s}` is not a wire of the form `STAGE/OUTPUT`")),
        }
    }
}

impl fmt::Display for InputRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.stage, self.output)
    }
}

/// Ids are letters, digits, `_` and `-`, starting with a letter; `/` and `.` cannot appear.
pub fn valid_id(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && s.len() <= 64
}

/// Reads, checks and resolves an experiment file. `overrides` are `PATH=VALUE` strings from `--set`.
pub fn load<'r>(file: &Path, overrides: &[String], registry: &'r Registry) -> Result<Plan<'r>, Diagnostics> {
    load_with(file, overrides, registry, &[])
}

/// [`load`], also allowing files to be read from `allow_read` (folders outside the project root).
pub fn load_with<'r>(
    file: &Path,
    overrides: &[String],
    registry: &'r Registry,
    allow_read: &[PathBuf],
) -> Result<Plan<'r>, Diagnostics> {
    let mut sources = Sources::default();
    let display = file.display().to_string();
    let text = match std::fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) => {
            sources.add(&display, "");
            return Err(Diagnostics {
                sources,
                items: vec![
                    Diagnostic::new(None, format!("cannot read `{display}`: {e}"))
                        .with_hint("check the path; experiments usually live in `experiments/`"),
                ],
            });
        }
    };
    let source = sources.add(&display, text.clone());
    let mut read_roots: Vec<PathBuf> = crate::paths::project_root(file).into_iter().collect();
    read_roots.extend(allow_read.iter().filter_map(|d| d.canonicalize().ok()));
    let base = file.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or_else(|| Path::new("."));
    let canonical_base = base.canonicalize().unwrap_or_else(|_| base.to_path_buf());
    let mut cx = Loader { registry, diags: BTreeSet::new(), sources, read_roots, canonical_base };
    let result = cx.load(file, &text, source, overrides);
    match result {
        Some(plan) if cx.diags.is_empty() => Ok(plan),
        _ => Err(Diagnostics { sources: cx.sources, items: cx.diags.into_iter().collect() }),
    }
}

/// What makes two stage instances the same: stage id, checked params, and upstream instances.
type Identity = (String, String, Vec<(NodeIndex, usize)>, Option<u64>);

struct Loader<'r> {
    registry: &'r Registry,
    diags: BTreeSet<Diagnostic>,
    sources: Sources,
    read_roots: Vec<PathBuf>,
    canonical_base: PathBuf,
}

/// A stage as written, before params are checked.
struct RawStage {
    id: Key,
    kind: Option<(&'static str, Span)>,
    inputs: Vec<(Key, Node)>,
    params: Node,
    description: Option<String>,
    check: Option<CheckPolicy>,
}

/// A `--set` or matrix assignment: dotted path and value node.
struct Assignment {
    path: Vec<String>,
    span: Span,
    value: Node,
}

impl<'r> Loader<'r> {
    fn error(&mut self, span: Option<Span>, message: impl Into<String>, hint: Option<String>) {
        let mut d = Diagnostic::new(span, message);
        d.hint = hint;
        self.diags.insert(d);
    }

    fn load(&mut self, file: &Path, text: &str, source: u16, overrides: &[String]) -> Option<Plan<'r>> {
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

        let name = match root.get("name") {
            Some(n) => match n.as_str() {
                Some(s) if valid_id(s) => s.to_owned(),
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
                    inputs.push((up, out));
                    wires.push(wire.span);
                }
                if inputs.len() != stage.inputs().len() {
                    continue; // An upstream failed to check; its errors are reported.
                }
                if !self.check_facts(&plan, rs, stage, &checked, &inputs, &wires, &pnode) {
                    continue;
                }
                let facts = {
                    let up: Vec<&Facts> = inputs.iter().map(|&(u, o)| &plan.graph[u].facts[o]).collect();
                    stage.output_facts(&checked, &up)
                };
                // Randomized instances with different seeds are different instances; deterministic ones are shared.
                let randomized = stage.randomized(&checked);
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
                        });
                        for &(up, _) in &inputs {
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
    fn check_facts(
        &mut self,
        plan: &Plan<'r>,
        rs: &RawStage,
        stage: &dyn Stage,
        checked: &Checked,
        inputs: &[(NodeIndex, usize)],
        wires: &[Span],
        pnode: &Node,
    ) -> bool {
        let before = self.diags.len();
        let up: Vec<&Facts> = inputs.iter().map(|&(u, o)| &plan.graph[u].facts[o]).collect();
        for ((port, facts), (&(u, o), span)) in stage.inputs().iter().zip(&up).zip(inputs.iter().zip(wires)) {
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
    fn check_params_around_unresolved(&mut self, rs: &RawStage, stage: &dyn Stage, mut pnode: Node, unresolved: bool) {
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
    fn param_errors(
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
    fn check_params(&mut self, rs: &RawStage, stage: &dyn Stage, pnode: &Node) -> Option<Checked> {
        match stage.check(pnode.to_json()) {
            Ok(v) => {
                for pattern in stage.file_patterns(&v) {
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

    fn unknown_keys(&mut self, entries: &[(Key, Node)], known: &[String], what: &str) {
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

    fn tolerances(&mut self, node: Option<&Node>) -> BTreeMap<String, ToleranceSpec> {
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
    fn check_tolerance_keys(&mut self, node: Option<&Node>, raw: &[RawStage]) {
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

    fn raw_stages(&mut self, entries: &[(Key, Node)]) -> Vec<RawStage> {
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
            let params = body.get("params").cloned().unwrap_or(Node { value: Value::Null, span: id.span });
            if !matches!(params.value, Value::Map(_) | Value::Null) {
                self.error(Some(params.span), format!("stage `{}`: `params` must be a map", id.name), None);
            }
            let description = body.get("description").and_then(Node::as_str).map(str::to_owned);
            out.push(RawStage { id: id.clone(), kind, inputs, params, description, check });
        }
        out
    }

    /// Checks every wire and returns the stages in topological order (by position in `raw`).
    fn wiring(&mut self, raw: &[RawStage]) -> Option<Vec<usize>> {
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
                            .unwrap_or_else(|| {
                                format!("a `{}` comes from a stage such as {}", want.ty, self.producers(want.ty.name))
                            });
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
            for want in stage.inputs() {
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

    fn producers(&self, ty: &str) -> String {
        let names: Vec<String> = self
            .registry
            .iter()
            .filter(|s| s.outputs().iter().any(|o| o.ty.name == ty))
            .map(|s| format!("`{}`", s.kind()))
            .collect();
        if names.is_empty() { "no known stage".into() } else { names.join(" or ") }
    }

    fn parse_set(&mut self, arg: &str) -> Option<Assignment> {
        let source = self.sources.add("--set", arg);
        let whole = Span { source, line: 1, column: 1, len: arg.chars().count() as u32 };
        let Some((path, value)) = arg.split_once('=') else {
            self.error(
                Some(whole),
                format!("`--set {arg}` is not `PATH=VALUE`"),
                Some("e.g. `--set align.samples=200` or `--set params.k=3`".into()),
            );
            return None;
        };
        let path: Vec<String> = path.trim().split('.').map(str::to_owned).collect();
        let path_span = Span { len: path.join(".").chars().count().max(1) as u32, ..whole };
        if (path.len() < 2 && path != ["seed"]) || path.iter().any(String::is_empty) {
            self.error(
                Some(path_span),
                format!("`--set` path `{}` must be `STAGE.PARAM`, `params.NAME` or `seed`", path.join(".")),
                None,
            );
            return None;
        }
        let offset = arg.find('=').map_or(0, |i| i + 1) as u32;
        let value = if value.trim().is_empty() {
            Node { value: Value::Str(String::new()), span: Span { column: offset + 1, ..whole } }
        } else {
            match yaml::parse(value, source) {
                Ok(mut n) => {
                    shift(&mut n, offset);
                    n
                }
                Err(mut d) => {
                    d.message = format!("`--set` value: {}", d.message);
                    if let Some(s) = d.span.as_mut() {
                        s.column += offset;
                    }
                    self.diags.insert(d);
                    return None;
                }
            }
        };
        Some(Assignment { path, span: path_span, value })
    }

    fn matrix(&mut self, node: Option<&Node>) -> Vec<(Assignment, Vec<Node>)> {
        let mut out = Vec::new();
        let Some(node) = node else { return out };
        let Value::Map(entries) = &node.value else {
            self.error(
                Some(node.span),
                "`matrix` must be a map of `STAGE.PARAM` to a list of values",
                Some("e.g. `matrix: { gmm.components: [2, 3] }`".into()),
            );
            return out;
        };
        for (k, v) in entries {
            let path: Vec<String> = k.name.split('.').map(str::to_owned).collect();
            if (path.len() < 2 && path != ["seed"]) || path.iter().any(String::is_empty) {
                self.error(
                    Some(k.span),
                    format!("matrix key `{}` must be `STAGE.PARAM`, `params.NAME` or `seed`", k.name),
                    None,
                );
                continue;
            }
            match &v.value {
                Value::Seq(items) if !items.is_empty() => {
                    let a = Assignment { path, span: k.span, value: items[0].clone() };
                    out.push((a, items.clone()));
                }
                Value::Seq(_) => self.error(
                    Some(v.span),
                    format!("matrix `{}` is empty", k.name),
                    Some("give at least one value, e.g. `[2, 3]`".into()),
                ),
                _ => self.error(
                    Some(v.span),
                    format!("matrix `{}` must be a list of values", k.name),
                    Some(format!("e.g. `{}: [2, 3]`", k.name)),
                ),
            }
        }
        // Counted before anything is expanded, so that a huge product is refused in bounded time and memory.
        let count = out.iter().try_fold(1usize, |acc, (_, values)| acc.checked_mul(values.len()));
        if count.is_none_or(|c| c > MAX_VARIANTS) {
            let sizes = out.iter().map(|(_, v)| v.len().to_string()).collect::<Vec<_>>().join(" × ");
            let total = count.map_or_else(|| "more than 2^64".to_owned(), |c| c.to_string());
            self.error(
                Some(node.span),
                format!("`matrix` has {sizes} = {total} combinations; at most {MAX_VARIANTS} are allowed"),
                Some("split the sweep into several experiments, or sweep fewer values".into()),
            );
            return Vec::new();
        }
        out
    }

    fn check_assignment_target(&mut self, a: &Assignment, params: &[(Key, Node)], raw: &[RawStage]) {
        let head = a.path[0].as_str();
        if a.path == ["seed"] {
            if !matches!(a.value.value, Value::Int(i) if i >= 0) {
                self.error(
                    Some(a.value.span),
                    format!("`seed` must be a non-negative integer, got {}", a.value.type_name()),
                    Some("e.g. `--set seed=5` or `matrix: { seed: [1, 2, 3] }`".into()),
                );
            }
        } else if head == "params" {
            let name = &a.path[1];
            if !params.iter().any(|(k, _)| &k.name == name) {
                let hint = match nearest(name, params.iter().map(|(k, _)| k.name.as_str())) {
                    Some(n) => format!("did you mean `params.{n}`?"),
                    None => "shared params are declared in the top-level `params:` block".into(),
                };
                self.error(Some(a.span), format!("unknown param `params.{name}`"), Some(hint));
            }
        } else if !raw.iter().any(|s| s.id.name == head) {
            let names = raw.iter().map(|s| s.id.name.as_str()).chain(std::iter::once("params"));
            let hint = match nearest(head, names) {
                Some(n) => format!("did you mean `{n}`?"),
                None => format!(
                    "the path starts with a stage id ({}) or `params`",
                    raw.iter().map(|s| s.id.name.as_str()).collect::<Vec<_>>().join(", ")
                ),
            };
            self.error(Some(a.span), format!("`{}`: no stage `{head}`", a.path.join(".")), Some(hint));
        }
    }

    /// Replaces `${params.NAME}` in string scalars: a whole-string reference takes the param's value and type.
    fn substitute(&mut self, node: &mut Node, params: &[(Key, Node)]) {
        match &mut node.value {
            Value::Seq(items) => items.iter_mut().for_each(|n| self.substitute(n, params)),
            Value::Map(entries) => entries.iter_mut().for_each(|(_, n)| self.substitute(n, params)),
            Value::Str(s) if s.contains("${") => {
                let span = node.span;
                let text = s.clone();
                let trimmed = text.trim();
                if let Some(name) = trimmed.strip_prefix("${params.").and_then(|r| r.strip_suffix('}'))
                    && !name.contains('}')
                {
                    if let Some((_, v)) = params.iter().find(|(k, _)| k.name == name) {
                        *node = Node { value: v.value.clone(), span };
                    } else {
                        self.unknown_reference(name, span, params);
                    }
                    return;
                }
                let mut out = String::new();
                let mut rest = text.as_str();
                while let Some(start) = rest.find("${") {
                    out.push_str(&rest[..start]);
                    let after = &rest[start + 2..];
                    let Some(end) = after.find('}') else {
                        self.error(
                            Some(span),
                            format!("unclosed `${{` in `{text}`"),
                            Some("write `${params.NAME}`".into()),
                        );
                        return;
                    };
                    let reference = &after[..end];
                    match reference.strip_prefix("params.").and_then(|n| params.iter().find(|(k, _)| k.name == n)) {
                        Some((_, v)) => match &v.value {
                            Value::Str(s) => out.push_str(s),
                            Value::Int(i) => out.push_str(&i.to_string()),
                            Value::Float(f) => out.push_str(&f.to_string()),
                            Value::Bool(b) => out.push_str(&b.to_string()),
                            _ => self.error(
                                Some(span),
                                format!("`${{{reference}}}` is {} and cannot be part of a string", v.type_name()),
                                None,
                            ),
                        },
                        None => {
                            self.unknown_reference(
                                reference.strip_prefix("params.").unwrap_or(reference),
                                span,
                                params,
                            );
                        }
                    }
                    rest = &after[end + 1..];
                }
                out.push_str(rest);
                node.value = Value::Str(out);
            }
            _ => {}
        }
    }

    fn unknown_reference(&mut self, name: &str, span: Span, params: &[(Key, Node)]) {
        let hint = match nearest(name, params.iter().map(|(k, _)| k.name.as_str())) {
            Some(n) => format!("did you mean `${{params.{n}}}`?"),
            None => "declare it in the top-level `params:` block".into(),
        };
        self.error(Some(span), format!("`${{params.{name}}}` refers to an unknown param"), Some(hint));
    }
}

/// The cycle through the given strongly connected node positions, starting at the smallest, ending where it began.
fn cycle_path(graph: &DiGraph<usize, ()>, nodes: &[NodeIndex], members: &[usize]) -> Vec<usize> {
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

/// Whether a node still holds an unresolved `${…}` reference.
fn has_reference(node: &Node) -> bool {
    match &node.value {
        Value::Str(s) => s.contains("${"),
        Value::Seq(items) => items.iter().any(has_reference),
        Value::Map(entries) => entries.iter().any(|(_, v)| has_reference(v)),
        _ => false,
    }
}

/// Most variants one experiment's `matrix` may expand to.
pub const MAX_VARIANTS: usize = 10_000;

/// Every combination of matrix values, in key order then value order; one empty combination without a matrix.
fn combinations(matrix: &[(Assignment, Vec<Node>)]) -> Vec<Vec<Assignment>> {
    let mut out: Vec<Vec<Assignment>> = vec![Vec::new()];
    for (key, values) in matrix {
        let mut next = Vec::with_capacity(out.len() * values.len());
        for combo in &out {
            for value in values {
                let mut c: Vec<Assignment> = combo.iter().map(Assignment::duplicate).collect();
                c.push(Assignment { path: key.path.clone(), span: key.span, value: value.clone() });
                next.push(c);
            }
        }
        out = next;
    }
    out
}

impl Assignment {
    fn duplicate(&self) -> Self {
        Self { path: self.path.clone(), span: self.span, value: self.value.clone() }
    }
}

/// Sets `params[path]` (a shared param) to `value`.
fn set_param(params: &mut Vec<(Key, Node)>, path: &[String], value: Node) {
    let Some((first, rest)) = path.split_first() else {
        return;
    };
    match params.iter_mut().find(|(k, _)| &k.name == first) {
        Some((_, node)) => set_node(node, rest, value),
        None => {
            let span = value.span;
            let mut node = Node { value: Value::Null, span };
            set_node(&mut node, rest, value);
            params.push((Key { name: first.clone(), span }, node));
        }
    }
}

/// Sets the value at a path of map keys inside `node`, making maps on the way.
fn set_node(node: &mut Node, path: &[String], value: Node) {
    let Some((first, rest)) = path.split_first() else {
        *node = value;
        return;
    };
    if !matches!(node.value, Value::Map(_)) {
        node.value = Value::Map(Vec::new());
    }
    let Value::Map(entries) = &mut node.value else {
        return;
    };
    if let Some((_, child)) = entries.iter_mut().find(|(k, _)| &k.name == first) {
        set_node(child, rest, value);
    } else {
        let span = value.span;
        let mut child = Node { value: Value::Null, span };
        set_node(&mut child, rest, value);
        entries.push((Key { name: first.clone(), span }, child));
    }
}

/// Moves every span of a node parsed from a `--set` value right by `offset` columns.
fn shift(node: &mut Node, offset: u32) {
    node.span.column += offset;
    match &mut node.value {
        Value::Seq(items) => items.iter_mut().for_each(|n| shift(n, offset)),
        Value::Map(entries) => entries.iter_mut().for_each(|(k, n)| {
            k.span.column += offset;
            shift(n, offset);
        }),
        _ => {}
    }
}

/// A variant name made safe as one folder name: path separators, wildcards and other characters that are not
/// portable in file names become `_`, and a name of dots only cannot climb out of the experiment's folder.
pub fn folder_name(name: &str) -> String {
    let safe: String = name
        .chars()
        .map(|c| if c.is_alphanumeric() || matches!(c, '.' | '=' | ',' | '-' | '_' | '+') { c } else { '_' })
        .collect();
    let safe = if safe.chars().all(|c| c == '.') { safe.replace('.', "_") } else { safe.replace("..", "_.") };
    if safe == name {
        safe
    } else {
        // Different names can map to one safe name; a hash of the real name keeps their folders apart.
        format!("{safe}-{}", &blake3::hash(name.as_bytes()).to_hex()[..8])
    }
}

/// A JSON value written compactly for variant names (`2`, `kmeans`, `[1,2]`).
fn compact(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The seed of a stage's RNG: the experiment seed mixed with the stage id (BLAKE3, first 8 bytes).
pub fn rng_seed(seed: u64, stage_id: &str) -> u64 {
    derive_seed(b"lfd-rng-v1\0", seed, stage_id)
}

/// The one way seeds are mixed: the first 8 bytes of BLAKE3(domain, seed, label). Stage seeds use the stage id
/// as label; a stage's labelled streams ([`crate::StageContext::rng_for`]) use another domain and their label.
pub fn derive_seed(domain: &[u8], seed: u64, label: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(domain);
    h.update(&seed.to_le_bytes());
    h.update(label.as_bytes());
    let bytes = h.finalize();
    let mut first = [0u8; 8];
    first.copy_from_slice(&bytes.as_bytes()[..8]);
    u64::from_le_bytes(first)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variant_folder_names_are_single_safe_folders() {
        assert_eq!(folder_name("gmm.components=2,align.method=dtw"), "gmm.components=2,align.method=dtw");
        assert!(folder_name("demos.files=data/mouse-3/*.csv").starts_with("demos.files=data_mouse-3__.csv-"));
        assert!(folder_name("..").starts_with("__-"));
        assert!(!folder_name("x=../../etc").contains(".."));
        assert_ne!(folder_name("f=data/a/*.csv"), folder_name("f=data/a/?.csv"));
        assert_ne!(folder_name("f=a b"), folder_name("f=a_b"));
    }

    #[test]
    fn wires_round_trip() {
        let r: InputRef = "gmm/model".parse().unwrap();
        assert_eq!(r.to_string(), "gmm/model");
        assert!("gmm".parse::<InputRef>().is_err());
        assert!("gmm/a/b".parse::<InputRef>().is_err());
        assert!(valid_id("gmm-2_b") && !valid_id("2gmm") && !valid_id("a.b") && !valid_id(""));
    }
}
