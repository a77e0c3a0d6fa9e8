//! `lfd gc`: deletes cache entries and blobs that no experiment's latest run uses, and temp files of killed runs.

use crate::cli::Code;
use pipeline::exec::Workspace;
use pipeline::fsutil::TEMP_PREFIX;
use pipeline::record::RunRecord;
use std::collections::BTreeSet;

pub fn run(ws: &Workspace, dry_run: bool) -> anyhow::Result<Code> {
    let mut keys = BTreeSet::new();
    let mut blobs = BTreeSet::new();
    let runs = ws.root.join("runs");
    for exp in std::fs::read_dir(&runs).into_iter().flatten().flatten() {
        let latest = exp.path().join("latest.json");
        let Ok(bytes) = std::fs::read(&latest) else {
            continue;
        };
        let Ok(rec) = serde_json::from_slice::<RunRecord>(&bytes) else {
            eprintln!("warning: `{}` does not parse; keeping everything", latest.display());
            return Ok(Code::Failed);
        };
        for s in rec.stages {
            if let Some(k) = s.key {
                keys.insert(k.to_string());
            }
            blobs.extend(s.outputs.iter().map(|o| o.hash.to_string()));
        }
    }
    let (entries, objects) = ws.cache.list();
    // Temp files of killed runs anywhere else under the artifacts folder (outputs, run records).
    let mut temps = Vec::new();
    let mut stack = vec![ws.root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.starts_with(ws.cache.root()) {
                continue;
            }
            // Links are not followed: the walk stays inside the artifacts folder.
            let Ok(kind) = e.file_type() else { continue };
            if kind.is_dir() {
                stack.push(p);
            } else if kind.is_file() && e.file_name().to_string_lossy().starts_with(TEMP_PREFIX) {
                temps.push(p);
            }
        }
    }
    temps.sort();
    let mut removed = 0u64;
    let mut bytes = 0u64;
    for path in temps.iter().filter(|p| pipeline::fsutil::is_stale_temp(p)) {
        removed += 1;
        bytes += std::fs::metadata(path).map_or(0, |m| m.len());
        if dry_run {
            println!("would remove {}", path.display());
        } else if let Err(e) = std::fs::remove_file(path) {
            eprintln!("error: cannot remove `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
    }
    for path in entries.iter().chain(&objects) {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let stem = name.trim_end_matches(".json");
        let is_entry = path.extension().is_some_and(|e| e == "json") && !name.starts_with(TEMP_PREFIX);
        let keep = if name.starts_with(TEMP_PREFIX) {
            !pipeline::fsutil::is_stale_temp(path)
        } else if is_entry {
            keys.contains(stem)
        } else {
            blobs.contains(stem)
        };
        if keep {
            continue;
        }
        bytes += std::fs::metadata(path).map_or(0, |m| m.len());
        removed += 1;
        if dry_run {
            println!("would remove {}", path.display());
        } else if let Err(e) = std::fs::remove_file(path) {
            eprintln!("error: cannot remove `{}`: {e}", path.display());
            return Ok(Code::Io);
        }
    }
    eprintln!(
        "{} {removed} files ({:.1} KiB)",
        if dry_run { "would remove" } else { "removed" },
        bytes as f64 / 1024.0
    );
    Ok(Code::Ok)
}
