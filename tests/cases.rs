//! Experiment files as data: every `tests/cases/valid-*.yaml` loads, every `invalid-*.yaml` fails with the snapshotted message.
//! A first-line comment `# args: …` gives `--set` overrides.

use std::path::Path;

fn overrides(text: &str) -> Vec<String> {
    let Some(args) = text.lines().next().and_then(|l| l.strip_prefix("# args:")) else { return Vec::new() };
    let words: Vec<&str> = args.split_whitespace().collect();
    words.chunks(2).filter(|c| c[0] == "--set").filter_map(|c| c.get(1).map(|s| (*s).to_owned())).collect()
}

#[test]
fn every_case_file() {
    let registry = stages::registry();
    let mut paths: Vec<_> = std::fs::read_dir("tests/cases").unwrap().map(|e| e.unwrap().path()).collect();
    paths.sort();
    assert!(paths.len() >= 20, "cases are missing");
    for path in paths {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let rel = Path::new("tests/cases").join(path.file_name().unwrap());
        let text = std::fs::read_to_string(&path).unwrap();
        let result = pipeline::load(&rel, &overrides(&text), &registry);
        if name.starts_with("valid-") {
            if let Err(d) = result {
                panic!("{name} should load:\n{d}");
            }
        } else {
            let Err(diags) = result else { panic!("{name} should be rejected") };
            insta::assert_snapshot!(name, diags.to_string());
        }
    }
}

#[test]
fn sweep_variants_share_upstream_stages() {
    let registry = stages::registry();
    let plan = pipeline::load(Path::new("tests/cases/valid-sweep.yaml"), &[], &registry).unwrap();
    assert_eq!(plan.variants.len(), 4);
    // One `demos` instance shared by every variant, four `aligned` instances.
    assert_eq!(plan.graph.node_count(), 5);
    let names: Vec<&str> = plan.variants.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "aligned.samples=20,aligned.method=dtw",
            "aligned.samples=20,aligned.method=resample",
            "aligned.samples=40,aligned.method=dtw",
            "aligned.samples=40,aligned.method=resample"
        ]
    );
}

#[test]
fn every_shipped_experiment_validates() {
    let registry = stages::registry();
    let mut count = 0;
    for entry in std::fs::read_dir("experiments").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            if let Err(d) = pipeline::load(&path, &[], &registry) {
                panic!("{}:\n{d}", path.display());
            }
            count += 1;
        }
    }
    assert!(count > 0);
}

#[test]
fn schema_file_is_current() {
    let registry = stages::registry();
    let now = serde_json::to_string_pretty(&pipeline::spec::experiment_schema(&registry)).unwrap() + "\n";
    let committed = std::fs::read_to_string("experiments/schema.json").unwrap_or_default();
    assert!(committed == now, "experiments/schema.json is stale: run `cargo run -- schema > experiments/schema.json`");
}

/// What the schema can see: structure, keys and types. (Wiring, cycles and value ranges are the loader's.)
const SCHEMA_REJECTS: &[&str] = &[
    "invalid-empty",
    "invalid-not-a-map",
    "invalid-no-stages",
    "invalid-unknown-keys",
    "invalid-unknown-kind",
    "invalid-unknown-param",
    "invalid-param-type",
    "invalid-empty-matrix",
];

#[test]
fn schema_is_valid_draft_2020_12_accepts_shipped_experiments_and_rejects_invalid_cases() {
    let schema: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("experiments/schema.json").unwrap()).unwrap();
    jsonschema::meta::validate(&schema).expect("the schema itself is valid against its meta-schema");
    let validator = jsonschema::draft202012::new(&schema).expect("every `$ref` resolves");
    let as_json = |path: &Path| -> serde_json::Value {
        let text = std::fs::read_to_string(path).unwrap();
        if text.trim().lines().all(|l| l.trim_start().starts_with('#') || l.trim().is_empty()) {
            return serde_json::Value::Null;
        }
        serde_saphyr::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    };
    let mut files: Vec<_> = std::fs::read_dir("experiments").unwrap().map(|e| e.unwrap().path()).collect();
    files.extend(std::fs::read_dir("tests/cases").unwrap().map(|e| e.unwrap().path()));
    files.retain(|p| p.extension().is_some_and(|e| e == "yaml"));
    files.sort();
    let mut checked = 0;
    for path in &files {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let invalid = name.starts_with("invalid-");
        if invalid && !SCHEMA_REJECTS.contains(&name.as_str()) {
            continue;
        }
        let value = as_json(path);
        let errors: Vec<String> =
            validator.iter_errors(&value).map(|e| format!("{e} at {}", e.instance_path)).collect();
        if invalid {
            assert!(!errors.is_empty(), "{}: the schema accepts an invalid experiment", path.display());
        } else {
            assert!(errors.is_empty(), "{}: {}", path.display(), errors.join("; "));
        }
        checked += 1;
    }
    assert!(checked >= 10, "{checked} files checked");
}

#[test]
fn shipped_experiments_name_their_schema_for_editors() {
    for entry in std::fs::read_dir("experiments").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(
                text.lines().any(|l| l == "# yaml-language-server: $schema=./schema.json"),
                "{} has no schema line",
                path.display()
            );
        }
    }
}
