//! Generated parts of the docs are current: the stage table of the README and ARCHITECTURE comes from the registry
//! (`lfd stages --markdown`). `LFD_UPDATE_DOCS=1 cargo test --test docs` rewrites them.

use pipeline::spec::{STAGE_TABLE_BEGIN, STAGE_TABLE_END, stage_table};

fn splice(text: &str, table: &str) -> Option<String> {
    let a = text.find(STAGE_TABLE_BEGIN)? + STAGE_TABLE_BEGIN.len();
    let b = text[a..].find(STAGE_TABLE_END)? + a;
    Some(format!("{}\n{table}{}", &text[..a], &text[b..]))
}

#[test]
fn stage_tables_are_generated_from_the_registry() {
    let table = stage_table(&stages::registry());
    for file in ["README.md", "ARCHITECTURE.md"] {
        let text = std::fs::read_to_string(file).unwrap();
        let want = splice(&text, &table).unwrap_or_else(|| panic!("{file} has no stage table markers"));
        if std::env::var_os("LFD_UPDATE_DOCS").is_some() {
            std::fs::write(file, &want).unwrap();
            continue;
        }
        assert!(
            text == want,
            "{file}: the stage table is stale; run `LFD_UPDATE_DOCS=1 cargo test --test docs` (or paste `lfd stages --markdown`)"
        );
    }
}

#[test]
fn every_kind_is_in_the_table_and_the_registry_is_sound() {
    let registry = stages::registry();
    assert_eq!(registry.self_test(), Vec::<String>::new());
    let table = stage_table(&registry);
    for kind in registry.kinds() {
        assert!(table.contains(&format!("| `{kind}` |")), "{kind}");
    }
}

/// Every stage kind documents a YAML example (shown by `lfd stages KIND`), and the example's params pass the kind's
/// own checks: a doc example cannot go stale unnoticed.
#[test]
fn every_stage_documents_a_valid_yaml_example() {
    let registry = stages::registry();
    let mut problems = Vec::new();
    for stage in registry.iter() {
        let kind = stage.kind();
        let Some(example) = stages::example(kind) else {
            problems.push(format!("`{kind}` has no ```yaml example in its doc comment"));
            continue;
        };
        let doc: std::collections::BTreeMap<String, serde_json::Value> = match serde_saphyr::from_str(&example) {
            Ok(d) => d,
            Err(e) => {
                problems.push(format!("`{kind}`: the example is not YAML: {e}"));
                continue;
            }
        };
        let [(_, node)] = doc.iter().collect::<Vec<_>>()[..] else {
            problems.push(format!("`{kind}`: the example should define one stage"));
            continue;
        };
        if node["kind"] != kind {
            problems.push(format!("`{kind}`: the example is of kind {}", node["kind"]));
        }
        let params = node.get("params").cloned().unwrap_or_else(|| serde_json::json!({}));
        if let Err(errors) = stage.check(params) {
            let msgs: Vec<String> = errors.iter().map(|e| format!("{}: {}", e.path.join("."), e.message)).collect();
            problems.push(format!("`{kind}`: the example's params are refused: {}", msgs.join("; ")));
        }
        for (name, wire) in node.get("inputs").and_then(|i| i.as_object()).into_iter().flatten() {
            if !stage.inputs().iter().any(|p| p.name == name) {
                problems.push(format!("`{kind}`: the example wires unknown input `{name}` ({wire})"));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
