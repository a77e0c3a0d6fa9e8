//! Where an experiment may read: its project root (and folders the user allows explicitly), never through a link
//! that resolves elsewhere. Pure path logic plus `canonicalize`; no reading of file contents.

use std::path::{Component, Path, PathBuf};

/// Files that mark a project root (searched upwards from the experiment's folder): a git work tree or an
/// `lfd.toml` file. Without either, the experiment's own folder is the root.
pub const ROOT_MARKERS: &[&str] = &[".git", "lfd.toml"];

/// The project root of an experiment file: the nearest folder at or above the experiment's folder holding one of
/// [`ROOT_MARKERS`]; without one, the current folder when the experiment lies inside it, else the experiment's
/// folder. Canonical (links resolved); `None` when the folder does not exist.
pub fn project_root(experiment: &Path) -> Option<PathBuf> {
    let dir = experiment.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or_else(|| Path::new("."));
    let dir = dir.canonicalize().ok()?;
    if let Some(marked) = marked_ancestor(&dir) {
        return Some(marked);
    }
    let cwd = std::env::current_dir().ok().and_then(|c| c.canonicalize().ok());
    Some(cwd.filter(|c| dir.starts_with(c)).unwrap_or(dir))
}

/// The project root for a command without an experiment: the nearest marked folder at or above the current one,
/// else the current folder.
pub fn current_root() -> Option<PathBuf> {
    let cwd = std::env::current_dir().ok()?.canonicalize().ok()?;
    Some(marked_ancestor(&cwd).unwrap_or(cwd))
}

fn marked_ancestor(dir: &Path) -> Option<PathBuf> {
    dir.ancestors().find(|d| ROOT_MARKERS.iter().any(|m| d.join(m).exists())).map(Path::to_path_buf)
}

/// `path` relative to the current folder where it is inside it or above it (for messages and stable snapshots),
/// else `path` itself.
pub fn relative_to_cwd(path: &Path) -> PathBuf {
    let Some(cwd) = std::env::current_dir().ok().and_then(|c| c.canonicalize().ok()) else {
        return path.to_path_buf();
    };
    if let Ok(rel) = path.strip_prefix(&cwd) {
        return rel.to_path_buf();
    }
    if let Ok(up) = cwd.strip_prefix(path) {
        let mut rel = PathBuf::new();
        for _ in up.components() {
            rel.push("..");
        }
        return rel;
    }
    path.to_path_buf()
}

/// Why a file pattern written in an experiment is refused before anything is read, if it is.
/// `base` is the experiment's folder and `roots` the project root and any allowed folders, all canonical.
pub fn check_pattern(pattern: &str, base: &Path, roots: &[PathBuf]) -> Result<(), String> {
    let root = roots.first().map_or(base, PathBuf::as_path);
    let inside = |p: &Path| roots.iter().any(|r| p.starts_with(r));
    if pattern.trim().is_empty() {
        return Err("the file pattern is empty".into());
    }
    if Path::new(pattern).is_absolute() || pattern.starts_with('/') || pattern.starts_with('\\') {
        return Err(format!("`{pattern}` is an absolute path; paths are relative to the experiment file"));
    }
    if let Err(e) = glob::Pattern::new(pattern) {
        return Err(format!("`{pattern}` is not a valid glob: {} at character {}", e.msg, e.pos + 1));
    }
    // The literal folders before the first glob character must stay inside the project root.
    let mut at = base.to_path_buf();
    for comp in Path::new(pattern).components() {
        let text = comp.as_os_str().to_string_lossy();
        if text.contains(['*', '?', '[']) {
            break;
        }
        match comp {
            Component::ParentDir if !at.pop() => {
                return Err(format!("`{pattern}` leaves the project root `{}`", root.display()));
            }
            Component::Normal(c) => at.push(c),
            _ => {}
        }
    }
    if !inside(&at) {
        return Err(format!("`{pattern}` leaves the project root `{}`", root.display()));
    }
    Ok(())
}

/// Whether a matched file may be read: it must resolve (through any links) to a regular file inside one of `roots`.
/// The error says what is wrong with it: a dangling or looping link, or a target outside.
pub fn check_read(path: &Path, roots: &[PathBuf]) -> Result<PathBuf, String> {
    let real = path.canonicalize().map_err(|e| {
        if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
            format!("`{}` is a link that does not resolve ({e})", path.display())
        } else {
            format!("cannot resolve `{}`: {e}", path.display())
        }
    })?;
    if !roots.iter().any(|r| real.starts_with(r)) {
        return Err(format!(
            "`{}` resolves to `{}`, outside the project root `{}`",
            path.display(),
            real.display(),
            roots.first().map_or_else(String::new, |r| r.display().to_string())
        ));
    }
    Ok(real)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_stay_inside_the_root() {
        let root = &[PathBuf::from("/p")];
        let base = Path::new("/p/experiments");
        assert!(check_pattern("data/*.csv", base, root).is_ok());
        assert!(check_pattern("../data/*.csv", base, root).is_ok());
        assert!(check_pattern("data/../../p/x.csv", base, root).is_ok());
        assert!(check_pattern("../../outside/*.csv", base, root).unwrap_err().contains("leaves the project root"));
        assert!(check_pattern("../../../../etc/passwd", base, root).is_err());
        assert!(check_pattern("/etc/passwd", base, root).unwrap_err().contains("absolute"));
        assert!(check_pattern("data/[*.csv", base, root).unwrap_err().contains("not a valid glob"));
        assert!(check_pattern(" ", base, root).is_err());
        let allowed = &[PathBuf::from("/p"), PathBuf::from("/outside")];
        assert!(check_pattern("../../outside/*.csv", base, allowed).is_ok());
    }

    #[test]
    #[cfg(unix)]
    fn links_that_leave_are_refused() {
        let project = tempfile::tempdir().unwrap();
        let outside = tempfile::tempdir().unwrap();
        let root = project.path().canonicalize().unwrap();
        std::fs::write(outside.path().join("secret.csv"), b"t,x,y\n").unwrap();
        std::fs::write(root.join("own.csv"), b"t,x,y\n").unwrap();
        std::os::unix::fs::symlink(outside.path().join("secret.csv"), root.join("link.csv")).unwrap();
        std::os::unix::fs::symlink(root.join("own.csv"), root.join("inside.csv")).unwrap();
        std::os::unix::fs::symlink(root.join("missing.csv"), root.join("dangling.csv")).unwrap();
        std::os::unix::fs::symlink(root.join("self.csv"), root.join("self.csv")).unwrap();
        let roots = [root.clone()];
        assert!(check_read(&root.join("own.csv"), &roots).is_ok());
        assert!(check_read(&root.join("inside.csv"), &roots).is_ok());
        assert!(check_read(&root.join("link.csv"), &roots).unwrap_err().contains("outside the project root"));
        assert!(check_read(&root.join("dangling.csv"), &roots).unwrap_err().contains("does not resolve"));
        assert!(check_read(&root.join("self.csv"), &roots).unwrap_err().contains("does not resolve"));
        let allowed = [root, outside.path().canonicalize().unwrap()];
        assert!(check_read(&allowed[0].join("link.csv"), &allowed).is_ok());
    }
}
