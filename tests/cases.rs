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
