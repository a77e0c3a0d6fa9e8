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
