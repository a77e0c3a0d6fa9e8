//! `lfd cache push DIR` / `lfd cache pull DIR|URL`: copies the cache entries that verify (the entry and every blob
//! it names) between this project's cache and a mirror folder, verifying each again after the copy. What fails
//! either check is named and not taken, so a damaged or half-copied mirror never enters a cache. Memo entries and
//! checkpoints are not copied. A push also writes the mirror's `index.json` (its entry keys), so that the folder,
//! served over HTTP(S) as it is (a web server, an object store's public or CI-provided URL), can be pulled from.

use crate::cli::{CacheAction, Code};
use pipeline::cache::{Cache, Lookup, Transfer};
use pipeline::exec::Workspace;
use pipeline::fsutil::is_refusal;
use pipeline::hash::ContentHash;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A mirror's list of entry keys, written by `push` for pulls over HTTP (a static server cannot list folders).
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Index {
    lfd_mirror: u32,
    entries: Vec<ContentHash>,
}

/// Largest `index.json` or entry a pull reads (a blob is read up to the size its entry names).
const MAX_META: u64 = 64 << 20;

pub fn run(ws: &Workspace, action: &CacheAction) -> anyhow::Result<Code> {
    let (from, to, verb, index_at) = match action {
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
            let mirror = Cache::new(parent.join(name));
            (ws.cache.clone(), mirror.clone(), "pushed", Some(mirror))
        }
        CacheAction::Pull { dir } => {
            let text = dir.to_string_lossy();
            if text.starts_with("http://") || text.starts_with("https://") {
                return pull_url(ws, &text);
            }
            match dir.canonicalize() {
                Ok(real) if real.is_dir() => (Cache::new(real), ws.cache.clone(), "pulled", None),
                _ => {
                    say!("error: `{}` is not a folder", dir.display());
                    say!("  = hint: pull from a folder that `lfd cache push` wrote, or its http(s):// URL");
                    return Ok(Code::Invalid);
                }
            }
        }
    };
    let t = match to.copy_verified(&from) {
        Ok(t) => t,
        Err(e) => {
            say!("error: cannot copy from `{}` to `{}`: {e}", from.root().display(), to.root().display());
            return Ok(if is_refusal(&e) { Code::Invalid } else { Code::Io });
        }
    };
    if let Some(mirror) = index_at
        && let Err(e) = write_index(&mirror)
    {
        say!("error: cannot write `{}`: {e}", mirror.root().join("index.json").display());
        return Ok(if is_refusal(&e) { Code::Invalid } else { Code::Io });
    }
    Ok(summary(verb, to.root(), &t))
}

fn summary(verb: &str, to: &Path, t: &Transfer) -> Code {
    for why in &t.refused {
        say!("warning: not copied: {why}");
    }
    say!(
        "{verb} {} entries into `{}` ({} there already){}",
        t.copied,
        to.display(),
        t.present,
        if t.refused.is_empty() { String::new() } else { format!("; {} refused", t.refused.len()) }
    );
    if t.refused.is_empty() { Code::Ok } else { Code::Failed }
}

/// The mirror's entry keys that verify, sorted, as `index.json` (written atomically).
fn write_index(mirror: &Cache) -> std::io::Result<()> {
    let mut entries: Vec<ContentHash> = mirror
        .scan()?
        .entries
        .iter()
        .filter_map(|i| i.hex.parse().ok())
        .filter(|k| matches!(mirror.entry(k), Ok(Some(_))))
        .collect();
    entries.sort();
    let bytes = serde_json::to_vec_pretty(&Index { lfd_mirror: 1, entries })?;
    pipeline::fsutil::write_atomic_in(mirror.root(), &mirror.root().join("index.json"), &bytes)
}

/// Pulls from a mirror served over HTTP(S): reads its index, downloads each entry this cache lacks and its blobs
/// into a staging folder shaped like a cache, and takes from there what verifies, exactly as from a folder. An
/// entry is checked (checksum, key) before its blobs are fetched; blobs stream to disk, each cut off one byte past
/// the size its entry names.
fn pull_url(ws: &Workspace, url: &str) -> anyhow::Result<Code> {
    let base = url.trim_end_matches('/');
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_connect(Some(Duration::from_secs(30)))
        .timeout_recv_response(Some(Duration::from_secs(60)))
        .build()
        .into();
    let open = |path: &str| -> Result<ureq::http::Response<ureq::Body>, String> {
        let address = format!("{base}/{path}");
        agent.get(&address).call().map_err(|e| format!("GET {address}: {e}"))
    };
    let index: Index = match open("index.json")
        .and_then(|mut r| r.body_mut().with_config().limit(MAX_META).read_to_vec().map_err(|e| e.to_string()))
        .and_then(|b| {
            serde_json::from_slice::<Index>(&b).map_err(|e| format!("{base}/index.json is not a mirror index: {e}"))
        }) {
        Ok(i) if i.lfd_mirror == 1 => i,
        Ok(i) => {
            say!(
                "error: {base}/index.json is a mirror of another format (version {}); this lfd reads version 1",
                i.lfd_mirror
            );
            return Ok(Code::Invalid);
        }
        Err(e) => {
            say!("error: {e}");
            say!("  = hint: pull from the URL of a folder that `lfd cache push` wrote (it holds `index.json`)");
            return Ok(Code::Invalid);
        }
    };
    if let Err(e) = std::fs::create_dir_all(&ws.root) {
        say!("error: cannot make `{}`: {e}", ws.root.display());
        return Ok(Code::Io);
    }
    sweep_stale_staging(&ws.root);
    // Beside the cache, so that blobs move in by hard link; removed when done.
    let staging_dir = tempfile::Builder::new().prefix(".lfd-pull-").tempdir_in(&ws.root)?;
    let staging = Cache::new(staging_dir.path().join("cache"));
    let mut t = Transfer::default();
    let mut keys = index.entries;
    keys.sort();
    keys.dedup();
    for key in &keys {
        if matches!(ws.cache.get(key), Lookup::Hit(_)) {
            t.present += 1;
            continue;
        }
        let entry_file = staging.entry_path(key);
        let fetched = (|| -> Result<(), String> {
            let bytes = open(&format!("entries/{}/{key}.json", &key.to_string()[..2]))?
                .body_mut()
                .with_config()
                .limit(MAX_META)
                .read_to_vec()
                .map_err(|e| format!("entry {}: {e}", key.short()))?;
            place(&entry_file, &mut bytes.as_slice())?;
            let entry = match staging.entry(key) {
                Ok(Some(e)) => e,
                Ok(None) => return Err(format!("entry {} vanished from the staging folder", key.short())),
                Err(e) => return Err(e.to_string()),
            };
            for out in &entry.outputs {
                let target = staging.object_path(&out.hash);
                if target.exists() {
                    continue;
                }
                let hex = out.hash.to_string();
                let mut response = open(&format!("objects/{}/{hex}", &hex[..2]))?;
                let body = response.body_mut().with_config().limit(out.size.saturating_add(1)).reader();
                place(&target, &mut std::io::BufReader::new(body))?;
            }
            Ok(())
        })();
        if let Err(why) = fetched {
            // Named once: the staged entry goes, so the verified copy below does not refuse it again.
            let _ = std::fs::remove_file(&entry_file);
            t.refused.push(format!("entry {}: {why}", key.short()));
        }
    }
    // Everything downloaded is checked as a folder's would be: entry checksum, key, every blob's hash.
    match ws.cache.copy_verified(&staging) {
        Ok(from_staging) => {
            t.copied = from_staging.copied;
            t.refused.extend(from_staging.refused);
        }
        Err(e) => {
            say!("error: cannot copy into `{}`: {e}", ws.cache.root().display());
            return Ok(if is_refusal(&e) { Code::Invalid } else { Code::Io });
        }
    }
    Ok(summary("pulled", ws.cache.root(), &t))
}

/// Removes staging folders of pulls that were killed (older than an hour, so never a pull still running).
fn sweep_stale_staging(root: &Path) {
    let Ok(dir) = std::fs::read_dir(root) else { return };
    for entry in dir.flatten() {
        let stale = entry.file_name().to_string_lossy().starts_with(".lfd-pull-")
            && entry
                .metadata()
                .ok()
                .and_then(|m| m.modified().ok())
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age > Duration::from_secs(3600))
            && entry.file_type().is_ok_and(|t| t.is_dir());
        if stale {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

fn place(path: &Path, from: &mut dyn std::io::Read) -> Result<(), String> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot make `{}`: {e}", dir.display()))?;
    }
    let mut file = std::fs::File::create(path).map_err(|e| format!("cannot write `{}`: {e}", path.display()))?;
    std::io::copy(from, &mut file).map_err(|e| format!("cannot write `{}`: {e}", path.display()))?;
    Ok(())
}
