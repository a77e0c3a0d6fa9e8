//! `lfd gc`: deletes cache entries and blobs that no experiment's latest run uses, memo entries and checkpoints,
//! and temp files of killed runs (`pipeline::session::garbage` decides).
//! It deletes only regular files that are cache-shaped by name and by content, and never follows a link.

use crate::cli::Code;
use pipeline::exec::Workspace;
use pipeline::fsutil::is_refusal;
use pipeline::session;

pub fn run(ws: &Workspace, dry_run: bool) -> anyhow::Result<Code> {
    if std::fs::symlink_metadata(&ws.root).is_ok_and(|m| m.file_type().is_symlink()) {
        say!("error: `{}` is a symbolic link; lfd does not delete through links it did not create", ws.root.display());
        say!("  = hint: pass the real folder with `--artifacts`");
        return Ok(Code::Invalid);
    }
    let garbage = match session::garbage(ws) {
        Ok(g) => g,
        Err(e @ session::GcError::BadRecord { .. }) => {
            say!("warning: {e}");
            return Ok(Code::Failed);
        }
        Err(session::GcError::Scan { path, source }) => {
            say!("error: cannot scan the cache `{}`: {source}", path.display());
            return Ok(if is_refusal(&source) { Code::Invalid } else { Code::Io });
        }
    };
    for path in &garbage.doomed {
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
        garbage.doomed.len(),
        garbage.bytes as f64 / 1024.0
    );
    if garbage.foreign > 0 {
        say!("left {} files or links in the cache that are not cache-shaped (lfd did not write them)", garbage.foreign);
    }
    Ok(Code::Ok)
}
