//! `lfd clean`: removes an experiment's browsable outputs and run records; the shared cache stays.
//! It deletes only regular files lfd writes there (outputs named by the plan's ports, the report, run records,
//! stale temp files), never follows a link, and leaves anything else in place, saying so.

use crate::cli::Code;
use pipeline::Registry;
use pipeline::exec::Workspace;
use pipeline::fsutil::is_stale_temp;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

pub fn run(registry: &Registry, ws: &Workspace, experiment: &Path) -> anyhow::Result<Code> {
    let plan = match pipeline::load(experiment, &[], registry) {
        Ok(p) => p,
        Err(d) => {
            say!("{d}");
            return Ok(Code::Invalid);
        }
    };
    // Output file names lfd writes, relative to the experiment's output folder.
    let mut outputs: BTreeSet<PathBuf> = BTreeSet::from([PathBuf::from("report.html")]);
    for node in plan.order() {
        for dir in plan.output_dirs(node) {
            for port in plan.graph[node].stage.outputs() {
                outputs.insert(dir.join(port.file_name()));
            }
        }
    }
    let mut left = Vec::new();
    let out_dir = ws.outputs_dir(&plan.output_name());
    let runs_dir = ws.runs_dir(&plan.output_name());
    for (dir, ours) in [
        (&out_dir, &(|rel: &Path| outputs.contains(rel)) as &dyn Fn(&Path) -> bool),
        (&runs_dir, &|rel: &Path| is_record_name(rel)),
    ] {
        match remove_tree(dir, ours, &mut left) {
            Ok(true) => say!("removed {}", dir.display()),
            Ok(false) => {}
            Err(e) => {
                say!("error: cannot remove `{}`: {e}", dir.display());
                return Ok(if pipeline::fsutil::is_refusal(&e) { Code::Invalid } else { Code::Io });
            }
        }
    }
    if !left.is_empty() {
        say!("left {} files that lfd did not write, e.g. `{}`", left.len(), left[0].display());
    }
    Ok(Code::Ok)
}

/// `latest.json` or `<start>-<pid>.json`.
fn is_record_name(rel: &Path) -> bool {
    let Some(name) = rel.to_str() else { return false };
    name == "latest.json"
        || name.strip_suffix(".json").and_then(|s| s.split_once('-')).is_some_and(|(a, b)| {
            !a.is_empty() && !b.is_empty() && a.bytes().chain(b.bytes()).all(|c| c.is_ascii_digit())
        })
}

/// Removes lfd's files under `root` and then the folders left empty; returns whether `root` existed.
/// A link anywhere (the root included) is never followed; a link at the root is refused.
fn remove_tree(root: &Path, ours: &dyn Fn(&Path) -> bool, left: &mut Vec<PathBuf>) -> std::io::Result<bool> {
    let meta = match std::fs::symlink_metadata(root) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(e),
    };
    if meta.file_type().is_symlink() {
        return Err(std::io::Error::other(pipeline::fsutil::Refused {
            path: root.to_path_buf(),
            why: "is a symbolic link",
        }));
    }
    let mut dirs = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir)? {
            let e = e?;
            let p = e.path();
            let kind = e.file_type()?;
            let rel = p.strip_prefix(root).unwrap_or(&p);
            if kind.is_dir() {
                stack.push(p.clone());
            } else if kind.is_file() && (ours(rel) || (pipeline::fsutil::is_temp(&p) && is_stale_temp(&p))) {
                std::fs::remove_file(&p)?;
            } else {
                left.push(p.clone());
            }
        }
        dirs.push(dir);
    }
    // Deepest first; a folder that still holds something is kept.
    for dir in dirs.iter().rev() {
        let _ = std::fs::remove_dir(dir);
    }
    Ok(true)
}
