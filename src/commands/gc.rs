//! `lfd gc`: deletes cache entries and blobs that no experiment's latest run uses, and temp files of killed runs.
//! It deletes only regular files that are cache-shaped by name and by content, and never follows a link.

use crate::cli::Code;
use pipeline::exec::Workspace;
use pipeline::fsutil::{is_refusal, is_stale_temp};
use pipeline::record::RunRecord;
use std::collections::BTreeSet;
use std::path::PathBuf;

pub fn run(ws: &Workspace, dry_run: bool) -> anyhow::Result<Code> {
    if std::fs::symlink_metadata(&ws.root).is_ok_and(|m| m.file_type().is_symlink()) {
        say!("error: `{}` is a symbolic link; lfd does not delete through links it did not create", ws.root.display());
        say!("  = hint: pass the real folder with `--artifacts`");
        return Ok(Code::Invalid);
    }
    let mut keys = BTreeSet::new();
    let mut blobs = BTreeSet::new();
    let runs = ws.root.join("runs");
    for exp in std::fs::read_dir(&runs).into_iter().flatten().flatten() {
        let latest = exp.path().join("latest.json");
        let Ok(bytes) = std::fs::read(&latest) else {
            continue;
        };
        let Ok(rec) = serde_json::from_slice::<RunRecord>(&bytes) else {
            say!("warning: `{}` does not parse; keeping everything", latest.display());
            return Ok(Code::Failed);
        };
        for s in rec.stages {
            if let Some(k) = s.key {
                keys.insert(k.to_string());
            }
            blobs.extend(s.outputs.iter().map(|o| o.hash.to_string()));
        }
    }
    let scan = match ws.cache.scan() {
        Ok(s) => s,
        Err(e) => {
            say!("error: cannot scan the cache `{}`: {e}", ws.cache.root().display());
            return Ok(if is_refusal(&e) { Code::Invalid } else { Code::Io });
        }
    };
    let mut doomed: Vec<PathBuf> = outside_cache_temps(ws);
    doomed.extend(scan.temps.iter().filter(|p| is_stale_temp(p)).cloned());
    let mut foreign = scan.foreign.len();
    for (items, live, is_entry) in [(&scan.entries, &keys, true), (&scan.objects, &blobs, false)] {
        for item in items.iter().filter(|i| !live.contains(&i.hex)) {
            if ws.cache.is_cache_shaped(item, is_entry) {
                doomed.push(item.path.clone());
            } else {
                foreign += 1;
            }
        }
    }
    let mut bytes = 0u64;
    for path in &doomed {
        bytes += std::fs::symlink_metadata(path).map_or(0, |m| m.len());
        if dry_run {
            out!("would remove {}", path.display());
        } else if let Err(e) = std::fs::remove_file(path) {
            say!("error: cannot remove `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
    }
    say!(
        "{} {} files ({:.1} KiB)",
        if dry_run { "would remove" } else { "removed" },
        doomed.len(),
        bytes as f64 / 1024.0
    );
    if foreign > 0 {
        say!("left {foreign} files or links in the cache that are not cache-shaped (lfd did not write them)");
    }
    Ok(Code::Ok)
}

/// Stale temp files of killed runs under the artifacts folder outside the cache (outputs, run records).
/// Links are not followed: the walk stays inside the artifacts folder.
fn outside_cache_temps(ws: &Workspace) -> Vec<PathBuf> {
    let mut temps = Vec::new();
    let mut stack = vec![ws.root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.starts_with(ws.cache.root()) {
                continue;
            }
            let Ok(kind) = e.file_type() else { continue };
            if kind.is_dir() {
                stack.push(p);
            } else if kind.is_file() && pipeline::fsutil::is_temp(&p) && is_stale_temp(&p) {
                temps.push(p);
            }
        }
    }
    temps.sort();
    temps
}
