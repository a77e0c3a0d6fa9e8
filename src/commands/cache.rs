//! `lfd cache push|pull DIR`: copies the cache entries that verify (the entry and every blob it names) between this
//! project's cache and a mirror folder, verifying each again after the copy. What fails either check is named and
//! not taken, so a damaged or half-copied mirror never enters a cache. Memo entries and checkpoints are not copied.

use crate::cli::{CacheAction, Code};
use pipeline::cache::Cache;
use pipeline::exec::Workspace;
use pipeline::fsutil::is_refusal;
use std::path::{Path, PathBuf};

pub fn run(ws: &Workspace, action: &CacheAction) -> anyhow::Result<Code> {
    let (from, to, verb) = match action {
        CacheAction::Push { dir } => {
            // The folder the user named may sit behind a link (a mount under the home folder): writes are confined
            // from its resolved parent down.
            let parent = dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            let Ok(parent) = parent.canonicalize() else {
                say!("error: `{}` does not exist", parent.display());
                say!("  = hint: push into a new or existing folder inside one that exists");
                return Ok(Code::Invalid);
            };
            let name = dir.file_name().map_or_else(|| dir.clone(), PathBuf::from);
            (ws.cache.clone(), Cache::new(parent.join(name)), "pushed")
        }
        CacheAction::Pull { dir } => match dir.canonicalize() {
            Ok(real) if real.is_dir() => (Cache::new(real), ws.cache.clone(), "pulled"),
            _ => {
                say!("error: `{}` is not a folder", dir.display());
                say!("  = hint: pull from a folder that `lfd cache push` wrote");
                return Ok(Code::Invalid);
            }
        },
    };
    let t = match to.copy_verified(&from) {
        Ok(t) => t,
        Err(e) => {
            say!("error: cannot copy from `{}` to `{}`: {e}", from.root().display(), to.root().display());
            return Ok(if is_refusal(&e) { Code::Invalid } else { Code::Io });
        }
    };
    for why in &t.refused {
        say!("warning: not copied: {why}");
    }
    say!(
        "{verb} {} entries into `{}` ({} there already){}",
        t.copied,
        to.root().display(),
        t.present,
        if t.refused.is_empty() { String::new() } else { format!("; {} refused", t.refused.len()) }
    );
    Ok(if t.refused.is_empty() { Code::Ok } else { Code::Failed })
}
