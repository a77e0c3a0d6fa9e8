//! Crash-safe, link-safe file writes and deletes: temp file in the same folder, fsync, rename, fsync the folder;
//! never through a symbolic link lfd did not create, never deleting a file it cannot prove it made.
//!
//! Inside a [`DeferredSyncs`] scope (a run, a job) the fsyncs leave the writer's path: the rename still publishes
//! each file atomically (a killed process leaves the old file or the new one), and a background thread makes the
//! files and their folders durable while the run goes on; the scope's end waits for it. Until then a power failure
//! can lose a file that was already published, which the cache's verified reads catch (a lost or torn entry or blob
//! is a miss, recomputed), so the cache is never wrong, only shorter.

use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock, mpsc};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Open [`DeferredSyncs`] scopes in this process.
static DEFERRING: AtomicUsize = AtomicUsize::new(0);

/// Requests to the background syncer.
enum SyncMsg {
    /// Make this file or folder durable.
    Path(PathBuf),
    /// Answer once every path sent before is durable, with the first error since the last answer.
    Wait(mpsc::Sender<Option<String>>),
}

/// The syncer thread's queue (started on first use); `None` when the thread could not start.
fn syncer() -> Option<&'static Mutex<mpsc::Sender<SyncMsg>>> {
    static SYNCER: OnceLock<Option<Mutex<mpsc::Sender<SyncMsg>>>> = OnceLock::new();
    SYNCER
        .get_or_init(|| {
            let (tx, rx) = mpsc::channel();
            std::thread::Builder::new()
                .name("lfd-sync".into())
                .spawn(move || sync_loop(&rx))
                .ok()
                .map(|_| Mutex::new(tx))
        })
        .as_ref()
}

/// Takes every queued request, syncs each distinct path once (files before folders, so a folder's sync covers its
/// renames), then answers the waiters of the batch.
fn sync_loop(rx: &mpsc::Receiver<SyncMsg>) {
    let mut first_error: Option<String> = None;
    while let Ok(msg) = rx.recv() {
        let mut batch = vec![msg];
        batch.extend(rx.try_iter());
        let mut paths = std::collections::BTreeSet::new();
        let mut waiters = Vec::new();
        for m in batch {
            match m {
                SyncMsg::Path(p) => {
                    paths.insert(p);
                }
                SyncMsg::Wait(w) => waiters.push(w),
            }
        }
        let (dirs, files): (Vec<PathBuf>, Vec<PathBuf>) = paths.into_iter().partition(|p| p.is_dir());
        for p in files.iter().chain(&dirs) {
            match File::open(p).and_then(|f| f.sync_all()) {
                // Removed since (a temp file dropped, `gc`): nothing left to make durable.
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => {
                    first_error.get_or_insert_with(|| format!("cannot sync `{}`: {e}", p.display()));
                }
                Ok(()) => {}
            }
        }
        for w in waiters {
            let _ = w.send(first_error.take());
        }
    }
}

/// While alive, writes in this process defer their fsyncs to the background syncer; [`DeferredSyncs::finish`] (or
/// dropping it) waits until everything written so far is durable.
#[must_use = "the scope ends when this is dropped"]
pub struct DeferredSyncs {
    waited: bool,
}

impl DeferredSyncs {
    pub fn begin() -> Self {
        DEFERRING.fetch_add(1, Ordering::SeqCst);
        Self { waited: false }
    }

    /// Ends the scope once every file and folder written so far is on disk; the first failed sync, if any.
    pub fn finish(mut self) -> Result<(), String> {
        self.waited = true;
        DEFERRING.fetch_sub(1, Ordering::SeqCst);
        wait_for_syncs()
    }
}

impl Drop for DeferredSyncs {
    fn drop(&mut self) {
        if !self.waited {
            DEFERRING.fetch_sub(1, Ordering::SeqCst);
            let _ = wait_for_syncs();
        }
    }
}

/// Blocks until the syncer has made every path queued so far durable.
fn wait_for_syncs() -> Result<(), String> {
    let Some(tx) = syncer() else { return Ok(()) };
    let (wtx, wrx) = mpsc::channel();
    let sent =
        tx.lock().map_err(|_| "internal error: the syncer's queue is poisoned".to_owned())?.send(SyncMsg::Wait(wtx));
    if sent.is_err() {
        return Err("internal error: the syncer stopped".into());
    }
    match wrx.recv() {
        Ok(None) => Ok(()),
        Ok(Some(e)) => Err(e),
        Err(_) => Err("internal error: the syncer stopped".into()),
    }
}

/// Makes `path` (a file or a folder) durable: now, or through the syncer inside a [`DeferredSyncs`] scope.
pub fn sync_path(path: &Path) -> io::Result<()> {
    if DEFERRING.load(Ordering::SeqCst) > 0
        && let Some(tx) = syncer()
        && let Ok(tx) = tx.lock()
        && tx.send(SyncMsg::Path(path.to_path_buf())).is_ok()
    {
        return Ok(());
    }
    File::open(path)?.sync_all()
}

/// Whether fsyncs are deferred now (writers that hold an open file skip its sync and queue its final path).
pub fn deferring() -> bool {
    DEFERRING.load(Ordering::SeqCst) > 0 && syncer().is_some()
}

/// Prefix of temp files: `.lfd-tmp-HOST-PID-N-NAME`, where `HOST` names the machine (`h` and 8 hex digits of the
/// host name's hash), so that machines sharing a cache over a network filesystem tell their own temp files from
/// each other's, and `NAME` is the file being written. Names without `HOST` (`.lfd-tmp-PID-N-NAME`, written
/// before hosts were named) count as this machine's.
pub const TEMP_PREFIX: &str = ".lfd-tmp-";

/// This machine's token in temp names: from `LFD_HOST` when set, else the kernel's host name (else `localhost`), with
/// the PID namespace where there is one, so containers that share a host name but not their process tables differ.
pub fn host_token() -> &'static str {
    static TOKEN: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TOKEN.get_or_init(|| {
        let name = std::env::var("LFD_HOST")
            .ok()
            .filter(|h| !h.trim().is_empty())
            .or_else(|| fs::read_to_string("/proc/sys/kernel/hostname").ok())
            .or_else(|| fs::read_to_string("/etc/hostname").ok())
            .map(|h| h.trim().to_owned())
            .filter(|h| !h.is_empty())
            .unwrap_or_else(|| "localhost".to_owned());
        let pids = fs::read_link("/proc/self/ns/pid").map(|p| p.to_string_lossy().into_owned()).unwrap_or_default();
        format!("h{}", &blake3::hash(format!("{name}\n{pids}").as_bytes()).to_hex()[..8])
    })
}

/// A write or delete refused because a folder or file on its path is a symbolic link (or not a folder).
#[derive(Debug)]
pub struct Refused {
    pub path: PathBuf,
    pub why: &'static str,
}

impl fmt::Display for Refused {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}` {}; lfd does not write or delete through links it did not create",
            self.path.display(),
            self.why
        )
    }
}

impl std::error::Error for Refused {}

fn refused(path: &Path, why: &'static str) -> io::Error {
    io::Error::other(Refused { path: path.to_path_buf(), why })
}

/// Whether an I/O error is a refusal to go through a link (a problem of the workspace, exit 2), not a failing disk.
pub fn is_refusal(e: &io::Error) -> bool {
    e.get_ref().is_some_and(<dyn std::error::Error + Send + Sync>::is::<Refused>)
}

/// Makes sure `dir` is a real folder inside `root`, creating missing folders one at a time; refuses when `root`
/// or any folder between it and `dir` is a symbolic link (or a file). `root`'s own ancestors are the user's.
pub fn ensure_dir(root: &Path, dir: &Path) -> io::Result<()> {
    fs::create_dir_all(root)?;
    walk_real(root, dir, true)
}

/// Whether `dir` exists as a real folder inside `root` with no link from `root` down (nothing is created).
pub fn ensure_dir_exists_real(root: &Path, dir: &Path) -> io::Result<()> {
    walk_real(root, dir, false)
}

/// Checks every folder from `root` to `dir` is a real folder, creating missing ones when `create` is set.
fn walk_real(root: &Path, dir: &Path, create: bool) -> io::Result<()> {
    let rel = dir.strip_prefix(root).map_err(|_| refused(dir, "is not inside the folder lfd writes to"))?;
    check_real_dir(root)?;
    let mut cur = root.to_path_buf();
    for comp in rel.components() {
        match comp {
            Component::Normal(c) => cur.push(c),
            Component::CurDir => continue,
            _ => return Err(refused(dir, "leaves the folder lfd writes to")),
        }
        match fs::symlink_metadata(&cur) {
            Err(e) if create && e.kind() == io::ErrorKind::NotFound => match fs::create_dir(&cur) {
                Ok(()) => {}
                // Another process made it in between: it must still be a real folder.
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => check_real_dir(&cur)?,
                Err(e) => return Err(e),
            },
            Err(e) => return Err(e),
            Ok(_) => check_real_dir(&cur)?,
        }
    }
    Ok(())
}

/// `path` is a real folder: not a link (refused), not a file (`NotADirectory`).
pub fn check_real_dir(path: &Path) -> io::Result<()> {
    let meta = fs::symlink_metadata(path)?;
    if meta.file_type().is_symlink() {
        Err(refused(path, "is a symbolic link"))
    } else if !meta.is_dir() {
        Err(io::Error::new(io::ErrorKind::NotADirectory, format!("`{}` is not a folder", path.display())))
    } else {
        Ok(())
    }
}

/// Writes `bytes` to `path` (inside `root`) so that a reader, or a process killed at any moment, sees the old file
/// or the new one, never a part. No folder from `root` down may be a link; a link at `path` itself is replaced,
/// not followed.
pub fn write_atomic_in(root: &Path, path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = parent(path);
    // A concurrent `lfd clean` may remove a folder that has just been made and is still empty; make it again.
    let mut tries = 0;
    loop {
        match ensure_dir(root, &dir).and_then(|()| write_temp_and_rename(&dir, path, bytes)) {
            Err(e) if e.kind() == io::ErrorKind::NotFound && tries < 5 => tries += 1,
            other => return other,
        }
    }
}

/// Writes `bytes` to `path` atomically, in a folder the user named (the lock file beside the experiment,
/// `generate --out`, `diff --html`). The folder is created if missing; a link at `path` itself is replaced.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = parent(path);
    fs::create_dir_all(&dir)?;
    write_temp_and_rename(&dir, path, bytes)
}

fn parent(path: &Path) -> PathBuf {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or_else(|| Path::new(".")).to_path_buf()
}

fn write_temp_and_rename(dir: &Path, path: &Path, bytes: &[u8]) -> io::Result<()> {
    if fs::symlink_metadata(path).is_ok_and(|m| m.is_dir()) {
        return Err(io::Error::new(io::ErrorKind::IsADirectory, format!("`{}` is a folder", path.display())));
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(temp_name(std::process::id(), n, &name));
    let result = (|| {
        // `create_new` never opens an existing file or follows a link planted at the temp name.
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        let deferred = deferring();
        if !deferred {
            f.sync_all()?;
        }
        drop(f);
        fs::rename(&tmp, path)?;
        if deferred {
            sync_path(path)?;
        }
        sync_dir(dir)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// A new temp file in `dir` (inside `root`, no link on the way) for a file named `target`, opened with
/// `create_new` so that it never opens an existing file or follows a planted link. Fill it, then [`commit_temp`].
pub fn create_temp(root: &Path, dir: &Path, target: &str) -> io::Result<(PathBuf, File)> {
    ensure_dir(root, dir)?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(temp_name(std::process::id(), n, target));
    let f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
    Ok((tmp, f))
}

/// Moves a filled temp file (synced by the caller) to `path` inside `root`, creating its folder, and syncs the
/// folder. On failure the temp file is removed.
pub fn commit_temp(root: &Path, tmp: &Path, path: &Path) -> io::Result<()> {
    let dir = parent(path);
    let result = ensure_dir(root, &dir).and_then(|()| {
        if fs::symlink_metadata(path).is_ok_and(|m| m.is_dir()) {
            return Err(io::Error::new(io::ErrorKind::IsADirectory, format!("`{}` is a folder", path.display())));
        }
        fs::rename(tmp, path)?;
        sync_dir(&dir)
    });
    if result.is_err() {
        let _ = fs::remove_file(tmp);
    }
    result
}

/// Puts the file `src` at `dst` (inside `root`) atomically as a hard link when the filesystem allows, else as a
/// streamed copy. A link planted at `dst` is replaced, never followed.
pub fn link_or_copy_in(root: &Path, src: &Path, dst: &Path) -> io::Result<()> {
    // A concurrent `lfd clean` may remove a folder that has just been made and is still empty; make it again.
    let mut tries = 0;
    loop {
        match link_or_copy_once(root, src, dst) {
            Err(e) if e.kind() == io::ErrorKind::NotFound && tries < 5 && src.exists() => tries += 1,
            other => return other,
        }
    }
}

fn link_or_copy_once(root: &Path, src: &Path, dst: &Path) -> io::Result<()> {
    let dir = parent(dst);
    ensure_dir(root, &dir)?;
    let name = dst.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(temp_name(std::process::id(), n, &name));
    if fs::hard_link(src, &tmp).is_err() {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        let deferred = deferring();
        let copied = File::open(src)
            .and_then(|mut r| io::copy(&mut r, &mut f))
            .and_then(|_| if deferred { Ok(()) } else { f.sync_all() });
        if let Err(e) = copied {
            let _ = fs::remove_file(&tmp);
            return Err(e);
        }
        commit_temp(root, &tmp, dst)?;
        return if deferred { sync_path(dst) } else { Ok(()) };
    }
    commit_temp(root, &tmp, dst)
}

/// The temp file name that a writer on this machine with `pid` uses for its `n`-th write of `target`.
pub fn temp_name(pid: u32, n: u64, target: &str) -> String {
    format!("{TEMP_PREFIX}{}-{pid}-{n}-{target}", host_token())
}

/// Whether `path` is named like one of lfd's temp files.
pub fn is_temp(path: &Path) -> bool {
    path.file_name().and_then(|n| n.to_str()).and_then(parse_temp_name).is_some()
}

/// The file a temp file stands for, and its writer's PID, when `name` has lfd's temp pattern exactly.
pub fn parse_temp_name(name: &str) -> Option<(u32, &str)> {
    parse_temp(name).map(|(_, pid, target)| (pid, target))
}

/// A temp name's host token (`None` for the older names without one), writer's PID and target.
fn parse_temp(name: &str) -> Option<(Option<&str>, u32, &str)> {
    let rest = name.strip_prefix(TEMP_PREFIX)?;
    let (host, rest) = match rest.split_once('-') {
        Some((h, rest)) if h.len() == 9 && h.starts_with('h') && h[1..].bytes().all(|b| b.is_ascii_hexdigit()) => {
            (Some(h), rest)
        }
        _ => (None, rest),
    };
    let (pid, rest) = rest.split_once('-')?;
    let (n, target) = rest.split_once('-')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits(pid) || !digits(n) || target.is_empty() {
        return None;
    }
    Some((host, pid.parse().ok()?, target))
}

/// How long a temp file of another machine (or of any writer where there is no `/proc`) must sit unchanged before
/// it counts as left by a killed writer: no writer takes that long between its last write and the rename.
const FOREIGN_TEMP_AGE: std::time::Duration = std::time::Duration::from_secs(3600);

/// Whether a path is a temp file of a writer that is no longer running: a regular file (not a link) named like
/// lfd's temp files whose writer, on this machine, has no process in `/proc`; a temp file of another machine
/// sharing the folder, or any where there is no `/proc`, once it is older than an hour. Callers decide whether
/// the folder is lfd's own.
pub fn is_stale_temp(path: &Path) -> bool {
    is_stale_temp_at(path, std::time::SystemTime::now())
}

/// [`is_stale_temp`] as seen at the time `now`.
fn is_stale_temp_at(path: &Path, now: std::time::SystemTime) -> bool {
    let Some((host, pid, _)) = path.file_name().and_then(|n| n.to_str()).and_then(parse_temp) else {
        return false;
    };
    let Ok(meta) = fs::symlink_metadata(path) else { return false };
    if !meta.file_type().is_file() {
        return false;
    }
    let ours = host.is_none_or(|h| h == host_token());
    if ours && Path::new("/proc/self").exists() {
        !Path::new(&format!("/proc/{pid}")).exists()
    } else {
        age(&meta, now).is_some_and(|age| age > FOREIGN_TEMP_AGE)
    }
}

/// Time from a file's last change to `now`: of its content (mtime) or, on Unix, of its inode (ctime), since a temp
/// file made as a hard link to an old blob keeps the blob's mtime.
fn age(meta: &fs::Metadata, now: std::time::SystemTime) -> Option<std::time::Duration> {
    let modified = meta.modified().ok()?;
    #[cfg(unix)]
    let modified = {
        use std::os::unix::fs::MetadataExt;
        let secs = u64::try_from(meta.ctime()).unwrap_or(0);
        let nanos = u32::try_from(meta.ctime_nsec()).unwrap_or(0).min(999_999_999);
        modified.max(std::time::UNIX_EPOCH + std::time::Duration::new(secs, nanos))
    };
    now.duration_since(modified).ok()
}

/// Removes stale temp files directly inside `dir` (left by a killed process) whose target name passes `target`;
/// returns how many. `dir` must be a folder lfd owns, or `target` must name only lfd's own files there.
pub fn remove_stale_temps(dir: &Path, target: impl Fn(&str) -> bool) -> usize {
    if check_real_dir(dir).is_err() {
        return 0;
    }
    let mut removed = 0;
    for e in fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = e.path();
        let name = e.file_name();
        let Some((_, t)) = name.to_str().and_then(parse_temp_name) else { continue };
        if target(t) && is_stale_temp(&path) && fs::remove_file(&path).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Removes stale temp files anywhere under `root` (a folder lfd owns), without following links; returns how many.
pub fn sweep_stale_temps(root: &Path) -> usize {
    let mut removed = 0;
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        if check_real_dir(&dir).is_err() {
            continue;
        }
        removed += remove_stale_temps(&dir, |_| true);
        for e in fs::read_dir(&dir).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            }
        }
    }
    removed
}

/// Makes a rename in `dir` durable (deferred inside a [`DeferredSyncs`] scope).
fn sync_dir(dir: &Path) -> io::Result<()> {
    #[cfg(unix)]
    {
        sync_path(dir)
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_os = "linux")]
    fn stale_temps_are_those_of_dead_processes() {
        let dir = tempfile::tempdir().unwrap();
        let me = temp_name(std::process::id(), 0, "x.json");
        let dead = temp_name(u32::MAX, 0, "a.lock");
        fs::write(dir.path().join(&dead), b"half").unwrap();
        fs::write(dir.path().join(&me), b"live").unwrap();
        fs::write(dir.path().join(".tmp-999999-notes.txt"), b"user").unwrap();
        fs::write(dir.path().join(".lfd-tmp-999999-notes.txt"), b"user").unwrap();
        assert!(!is_stale_temp(&dir.path().join(&me)));
        assert!(is_stale_temp(&dir.path().join(&dead)));
        assert!(!is_stale_temp(&dir.path().join(".tmp-999999-notes.txt")));
        assert!(!is_stale_temp(&dir.path().join(".lfd-tmp-999999-notes.txt")));
        assert_eq!(remove_stale_temps(dir.path(), |t| t == "b.lock"), 0, "only the named target");
        assert_eq!(remove_stale_temps(dir.path(), |t| t == "a.lock"), 1);
        assert!(dir.path().join(&me).exists());
        assert!(dir.path().join(".tmp-999999-notes.txt").exists());
        assert!(dir.path().join(".lfd-tmp-999999-notes.txt").exists());
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn another_machines_temp_is_stale_only_once_it_is_an_hour_old() {
        let dir = tempfile::tempdir().unwrap();
        let other = if host_token() == "h00000000" { "h00000001" } else { "h00000000" };
        // A PID that no process here has: on its own machine the writer may well be running.
        let path = dir.path().join(format!("{TEMP_PREFIX}{other}-{}-0-x.json", u32::MAX));
        File::create(&path).unwrap();
        assert!(!is_stale_temp(&path), "a fresh temp of another machine is left alone");
        assert_eq!(remove_stale_temps(dir.path(), |_| true), 0);
        let later = std::time::SystemTime::now() + 2 * FOREIGN_TEMP_AGE;
        assert!(is_stale_temp_at(&path, later), "two hours on it is a killed writer's");
        // A hard link made now to an old file is as new as the link (ctime), whatever the old file's mtime.
        let old = dir.path().join("old-blob");
        File::create(&old).unwrap().set_modified(std::time::SystemTime::now() - 2 * FOREIGN_TEMP_AGE).unwrap();
        let linked = dir.path().join(format!("{TEMP_PREFIX}{other}-{}-1-y.json", u32::MAX));
        fs::hard_link(&old, &linked).unwrap();
        assert!(!is_stale_temp(&linked), "a temp just linked to an old blob is fresh");
        // This machine's own temp of a dead writer is stale at once, in the old and the new form.
        for name in [temp_name(u32::MAX, 0, "y.json"), format!("{TEMP_PREFIX}{}-0-y.json", u32::MAX)] {
            let path = dir.path().join(name);
            File::create(&path).unwrap();
            assert!(is_stale_temp(&path), "{}", path.display());
        }
    }

    #[test]
    fn temp_names_parse_strictly() {
        assert_eq!(parse_temp_name(&temp_name(12, 3, "a-b.json")), Some((12, "a-b.json")));
        assert_eq!(parse_temp_name(".lfd-tmp-h0123abcd-12-3-a-b.json"), Some((12, "a-b.json")));
        assert_eq!(parse_temp(".lfd-tmp-h0123abcd-12-3-a"), Some((Some("h0123abcd"), 12, "a")));
        assert_eq!(parse_temp(".lfd-tmp-12-3-a"), Some((None, 12, "a")));
        assert_eq!(parse_temp_name(".lfd-tmp-hxyz-12-3-a"), None);
        assert_eq!(parse_temp_name(".lfd-tmp-12-3-a-b.json"), Some((12, "a-b.json")));
        assert_eq!(parse_temp_name(".lfd-tmp-12-x-a.json"), None);
        assert_eq!(parse_temp_name(".lfd-tmp-12-3-"), None);
        assert_eq!(parse_temp_name(".tmp-12-3-a"), None);
    }

    #[test]
    fn writes_and_replaces_without_leftovers() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a/b.json");
        write_atomic_in(dir.path(), &p, b"one").unwrap();
        write_atomic_in(dir.path(), &p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = fs::read_dir(dir.path().join("a")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn deferred_syncs_publish_at_once_and_end_when_everything_is_synced() {
        let dir = tempfile::tempdir().unwrap();
        let scope = DeferredSyncs::begin();
        assert!(deferring());
        let paths: Vec<PathBuf> = (0..20).map(|i| dir.path().join(format!("s{}/f{i}.json", i % 3))).collect();
        for (i, p) in paths.iter().enumerate() {
            write_atomic_in(dir.path(), p, format!("{i}").as_bytes()).unwrap();
            // Published by the rename, before any fsync.
            assert_eq!(fs::read(p).unwrap(), format!("{i}").as_bytes());
        }
        // A file removed before its turn (a dropped temp, `gc`) has nothing left to sync and is no error.
        fs::remove_file(&paths[0]).unwrap();
        sync_path(&dir.path().join("gone")).unwrap();
        scope.finish().unwrap();
        let names: Vec<_> = fs::read_dir(dir.path().join("s1")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 7, "no temp file left: {names:?}");
        // Dropping a scope without `finish` waits too.
        let scope = DeferredSyncs::begin();
        write_atomic_in(dir.path(), &paths[1], b"again").unwrap();
        drop(scope);
        assert_eq!(fs::read(&paths[1]).unwrap(), b"again");
    }

    #[test]
    #[cfg(unix)]
    fn never_writes_through_a_planted_link() {
        let dir = tempfile::tempdir().unwrap();
        let outside = tempfile::tempdir().unwrap();
        let root = dir.path().join("artifacts");
        fs::create_dir_all(root.join("exp")).unwrap();
        std::os::unix::fs::symlink(outside.path(), root.join("exp/gmm")).unwrap();
        let err = write_atomic_in(&root, &root.join("exp/gmm/model.json"), b"x").unwrap_err();
        assert!(is_refusal(&err), "{err}");
        assert!(err.to_string().contains("exp/gmm"), "{err}");
        assert_eq!(fs::read_dir(outside.path()).unwrap().count(), 0);
        // The root itself a link: refused too.
        let linked = dir.path().join("linked");
        std::os::unix::fs::symlink(outside.path(), &linked).unwrap();
        assert!(is_refusal(&write_atomic_in(&linked, &linked.join("a.json"), b"x").unwrap_err()));
        assert_eq!(fs::read_dir(outside.path()).unwrap().count(), 0);
        // A link at the file itself is replaced, not written through.
        let target = outside.path().join("victim.txt");
        fs::write(&target, b"keep").unwrap();
        std::os::unix::fs::symlink(&target, root.join("exp/out.json")).unwrap();
        write_atomic_in(&root, &root.join("exp/out.json"), b"new").unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"keep");
        assert_eq!(fs::read(root.join("exp/out.json")).unwrap(), b"new");
    }
}
