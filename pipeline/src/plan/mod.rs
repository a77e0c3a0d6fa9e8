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
    /// Per input port, in the order of the kind's inputs: the upstream instance and its output index (`None` for
    /// an optional input left unwired).
    pub inputs: Vec<Option<(NodeIndex, usize)>>,
    pub rng_seed: u64,
    /// The experiment seed `rng_seed` derives from (the file's, or a `seed` override or matrix value).
    pub seed: u64,
    /// Indices into [`Plan::variants`] that use this instance.
    pub variants: Vec<usize>,
    /// What the instance asks of a cluster (the kind's default, then the stage's `resources:`).
    pub resources: crate::stage::Resources,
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
type Identity = (String, String, Vec<Option<(NodeIndex, usize)>>, Option<u64>);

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
    resources: ResourcesOverride,
}

/// The fields of a stage's `resources:` that the experiment sets.
#[derive(Clone, Copy, Debug, Default)]
struct ResourcesOverride {
    cores: Option<u32>,
    memory_mb: Option<u64>,
    time_minutes: Option<u64>,
}

impl ResourcesOverride {
    fn over(self, base: crate::stage::Resources) -> crate::stage::Resources {
        crate::stage::Resources {
            cores: self.cores.unwrap_or(base.cores),
            memory_mb: self.memory_mb.unwrap_or(base.memory_mb),
            time_minutes: self.time_minutes.unwrap_or(base.time_minutes),
        }
    }
}

/// A `--set` or matrix assignment: dotted path and value node.
struct Assignment {
    path: Vec<String>,
    span: Span,
    value: Node,
}

mod loader;
mod overrides;
mod wiring;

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
