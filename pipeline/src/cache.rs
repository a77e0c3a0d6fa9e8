//! The content-addressed cache: verified blobs by hash, and stage entries by cache key. Crash-safe, shared by processes.

use crate::fsutil::{
    check_real_dir, commit_temp, create_temp, deferring, parse_temp_name, remove_stale_temps, sync_path,
    write_atomic_in,
};
use crate::hash::ContentHash;
use crate::stage::{Blob, BlobStore, Store};
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A cache folder (`artifacts/.cache`).
#[derive(Clone, Debug)]
pub struct Cache {
    root: PathBuf,
    /// The folder writes are confined to: no folder from it down may be a link.
    guard: PathBuf,
}

/// What a stage computed for one key: its outputs' hashes, and a checksum of the entry itself.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    pub key: ContentHash,
    pub kind: String,
    pub stage_id: String,
    pub outputs: Vec<OutputRef>,
    pub duration_ms: f64,
    pub lfd_version: String,
    /// Warnings the stage gave while computing these outputs.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Hash of this entry written with `checksum` set to all zeros.
    pub checksum: ContentHash,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct OutputRef {
    pub name: String,
    pub ty: String,
    pub hash: ContentHash,
    pub size: u64,
}

/// Why a cache file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    #[error("cannot read `{}`: {source}", path.display())]
    Read { path: PathBuf, source: io::Error },
    /// The file is there but is not what its name says (a flipped bit, a truncated write, an edit).
    #[error("`{}` {why}", path.display())]
    Corrupt { path: PathBuf, why: String },
}

/// The answer to a lookup.
#[derive(Debug)]
pub enum Lookup {
    /// The entry and every blob it names are present and verify.
    Hit(Entry),
    Miss,
    /// Present but unusable; the reason names what failed verification.
    Corrupt(String),
}

impl Cache {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        let root = root.into();
        let guard = root.parent().filter(|p| !p.as_os_str().is_empty()).map_or_else(|| root.clone(), Path::to_path_buf);
        Self { root, guard }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Where the entry of that key lives (it may be absent).
    pub fn entry_path(&self, key: &ContentHash) -> PathBuf {
        let hex = key.to_string();
        self.root.join("entries").join(&hex[..2]).join(format!("{hex}.json"))
    }

    /// Reads and verifies the entry only (not its blobs).
    pub fn entry(&self, key: &ContentHash) -> Result<Option<Entry>, CacheError> {
        let path = self.entry_path(key);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if absent(&e) => return Ok(None),
            Err(source) => return Err(CacheError::Read { path, source }),
        };
        let corrupt = |why: String| CacheError::Corrupt { path: path.clone(), why };
        let entry: Entry = serde_json::from_slice(&bytes).map_err(|e| corrupt(format!("does not parse: {e}")))?;
        if entry_checksum(&entry).map_err(|e| corrupt(e.to_string()))? != entry.checksum {
            return Err(corrupt("fails its checksum".into()));
        }
        if entry.key != *key {
            return Err(corrupt(format!("holds key {}", entry.key.short())));
        }
        Ok(Some(entry))
    }

    /// Looks an entry up and verifies it and every blob it names (hashed in pieces; nothing is kept in memory).
    pub fn get(&self, key: &ContentHash) -> Lookup {
        let entry = match self.entry(key) {
            Ok(Some(e)) => e,
            Ok(None) => return Lookup::Miss,
            Err(reason) => return Lookup::Corrupt(reason.to_string()),
        };
        for out in &entry.outputs {
            let path = self.object_path(&out.hash);
            match fs::File::open(&path).and_then(ContentHash::of_reader) {
                Ok(h) if h == out.hash => {}
                Ok(_) => return Lookup::Corrupt(format!("blob `{}` does not match its hash", path.display())),
                Err(e) if absent(&e) => {
                    return Lookup::Corrupt(format!("output `{}` ({}) is missing", out.name, out.hash.short()));
                }
                Err(e) => return Lookup::Corrupt(format!("cannot read `{}`: {e}", path.display())),
            }
        }
        Lookup::Hit(entry)
    }

    /// Where the blob of that hash lives (it may be absent).
    pub fn object_path(&self, hash: &ContentHash) -> PathBuf {
        let hex = hash.to_string();
        self.root.join("objects").join(&hex[..2]).join(hex)
    }

    /// Reads a blob and checks that its bytes hash to its name.
    pub fn object(&self, hash: &ContentHash) -> Result<Option<Vec<u8>>, CacheError> {
        let path = self.object_path(hash);
        match fs::read(&path) {
            Ok(b) if ContentHash::of(&b) == *hash => Ok(Some(b)),
            Ok(_) => Err(CacheError::Corrupt { path, why: "does not match its hash".into() }),
            Err(e) if absent(&e) => Ok(None),
            Err(source) => Err(CacheError::Read { path, source }),
        }
    }

    /// Streams a blob into the store: written to a temp file while hashed, synced, then renamed to its hash. A blob
    /// already present (and verifying) is kept and the temp file dropped.
    pub fn write_blob(&self, write: &mut dyn FnMut(&mut dyn Write) -> Result<(), String>) -> io::Result<Blob> {
        let dir = self.root.join("objects");
        let (tmp, file) = create_temp(&self.guard, &dir, "blob")?;
        let deferred = deferring();
        let mut w =
            Hashing { inner: io::BufWriter::with_capacity(1 << 16, file), hasher: blake3::Hasher::new(), size: 0 };
        let filled = write(&mut w).map_err(io::Error::other).and_then(|()| {
            let file = w.inner.into_inner().map_err(io::IntoInnerError::into_error)?;
            // Blobs are read-only: published outputs are hard links to them, and an edit in place of a published
            // file would otherwise change the cache (it is still caught, by the hash check on every lookup).
            let mut perms = file.metadata()?.permissions();
            perms.set_readonly(true);
            file.set_permissions(perms)?;
            if deferred { Ok(()) } else { file.sync_all() }
        });
        if let Err(e) = filled {
            let _ = fs::remove_file(&tmp);
            return Err(e);
        }
        let blob = Blob { hash: ContentHash(*w.hasher.finalize().as_bytes()), size: w.size };
        let path = self.object_path(&blob.hash);
        let present = fs::File::open(&path).and_then(ContentHash::of_reader).is_ok_and(|h| h == blob.hash);
        if present {
            let _ = fs::remove_file(&tmp);
        } else {
            commit_temp(&self.guard, &tmp, &path)?;
            if deferred {
                sync_path(&path)?;
            }
            sweep_shard(&path);
        }
        Ok(blob)
    }

    /// Writes bytes as a blob (tests, and callers holding bytes already).
    pub fn put_blob(&self, bytes: &[u8]) -> io::Result<Blob> {
        self.write_blob(&mut |w| w.write_all(bytes).map_err(|e| e.to_string()))
    }

    /// Stores the entry that names blobs already written, so a reader never sees an entry without its blobs.
    pub fn put_entry(&self, mut entry: Entry) -> io::Result<Entry> {
        entry.checksum = entry_checksum(&entry).map_err(io::Error::other)?;
        let json = serde_json::to_vec_pretty(&entry).map_err(io::Error::other)?;
        let path = self.entry_path(&entry.key);
        write_atomic_in(&self.guard, &path, &json)?;
        sweep_shard(&path);
        Ok(entry)
    }

    /// Stores blobs, then the entry that names them.
    pub fn put(&self, entry: Entry, blobs: &[&[u8]]) -> io::Result<Entry> {
        for bytes in blobs {
            self.put_blob(bytes)?;
        }
        self.put_entry(entry)
    }

    /// Takes a verified entry of another cache into this one: its blobs (hard-linked where possible), then the
    /// entry. Used by `check` for stages it trusts.
    pub fn adopt(&self, other: &Cache, entry: &Entry) -> io::Result<Entry> {
        for out in &entry.outputs {
            let path = self.object_path(&out.hash);
            // A blob already here is kept only if it verifies; a damaged one is replaced (atomically).
            let intact = fs::symlink_metadata(&path).is_ok_and(|m| m.is_file())
                && fs::File::open(&path).and_then(ContentHash::of_reader).is_ok_and(|h| h == out.hash);
            if !intact {
                crate::fsutil::link_or_copy_in(&self.guard, &other.object_path(&out.hash), &path)?;
            }
        }
        self.put_entry(Entry { checksum: ContentHash([0; 32]), ..entry.clone() })
    }

    /// Copies every entry of `from` that verifies (the entry and each blob it names) and that this cache lacks
    /// (blobs hard-linked where the filesystem allows, else copied), then verifies it again here: `lfd cache push`
    /// and `pull` to a mirror folder. An entry that fails either check is not taken (a bad copy is removed) and is
    /// named in [`Transfer::refused`]. Memo entries and checkpoints stay: they are recomputed where needed.
    pub fn copy_verified(&self, from: &Cache) -> io::Result<Transfer> {
        let mut t = Transfer::default();
        let mut errors = 0;
        for item in from.scan()?.entries {
            let Ok(key) = item.hex.parse::<ContentHash>() else { continue };
            if matches!(self.get(&key), Lookup::Hit(_)) {
                t.present += 1;
                continue;
            }
            match from.get(&key) {
                Lookup::Hit(entry) => {
                    if let Err(e) = self.adopt(from, &entry) {
                        // A blob gone from the source meanwhile (its own `gc`) or a failed write: this entry only.
                        t.refused.push(format!(
                            "entry {} (stage `{}`, {}): {e}",
                            key.short(),
                            entry.stage_id,
                            entry.kind
                        ));
                        errors += 1;
                        if errors > 3 {
                            return Err(e);
                        }
                        continue;
                    }
                    match self.get(&key) {
                        Lookup::Hit(_) => t.copied += 1,
                        Lookup::Miss => t.refused.push(format!("entry {} vanished while copied", key.short())),
                        Lookup::Corrupt(why) => {
                            let _ = fs::remove_file(self.entry_path(&key));
                            t.refused.push(format!("entry {} changed while copied: {why}", key.short()));
                        }
                    }
                }
                Lookup::Miss => {}
                Lookup::Corrupt(why) => {
                    t.refused.push(format!("entry {} ({}): {why}", key.short(), entry_stage(&item)));
                }
            }
        }
        Ok(t)
    }

    fn store_path(&self, key: &ContentHash) -> PathBuf {
        let hex = key.to_string();
        self.root.join("store").join(&hex[..2]).join(hex)
    }

    /// What is on disk, for `gc`: cache-shaped entries, blobs and stale temp files, and what is not cache-shaped.
    /// Links are never followed; a link at the cache folder or its `entries`/`objects` folder is an error.
    pub fn scan(&self) -> io::Result<Scan> {
        let mut scan = Scan::default();
        if !exists(&self.root)? {
            return Ok(scan);
        }
        check_real_dir(&self.root)?;
        for (sub, is_entry) in [("entries", true), ("objects", false), ("store", false)] {
            let dir = self.root.join(sub);
            if !exists(&dir)? {
                continue;
            }
            check_real_dir(&dir)?;
            for shard in sorted(&dir)? {
                let name = shard.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let meta = fs::symlink_metadata(&shard)?;
                if meta.file_type().is_file() && parse_temp_name(&name).is_some() {
                    // A blob is written under a temp name in `objects/` before its hash is known.
                    scan.temps.push(shard);
                    continue;
                }
                if meta.file_type().is_symlink() || !meta.is_dir() || !is_hex(&name, 2) {
                    scan.foreign.push(shard);
                    continue;
                }
                for file in sorted(&shard)? {
                    let fname = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                    let meta = fs::symlink_metadata(&file)?;
                    if !meta.file_type().is_file() {
                        scan.foreign.push(file);
                        continue;
                    }
                    if parse_temp_name(&fname).is_some() {
                        scan.temps.push(file);
                        continue;
                    }
                    let hex = if is_entry { fname.strip_suffix(".json") } else { Some(fname.as_str()) };
                    match hex {
                        Some(h) if is_hex(h, 64) && h.starts_with(&name) => {
                            let size = meta.len();
                            if is_entry {
                                scan.entries.push(Item { path: file, hex: h.to_owned(), size });
                            } else if sub == "store" {
                                scan.stored.push(Item { path: file, hex: h.to_owned(), size });
                            } else {
                                scan.objects.push(Item { path: file, hex: h.to_owned(), size });
                            }
                        }
                        _ => scan.foreign.push(file),
                    }
                }
            }
        }
        Ok(scan)
    }

    /// Whether a scanned file's contents are what its name says: an entry that parses and names its key, or a
    /// blob whose bytes hash to its name. `gc` deletes nothing else.
    pub fn is_cache_shaped(&self, item: &Item, is_entry: bool) -> bool {
        let Ok(bytes) = fs::read(&item.path) else { return false };
        if item.path.starts_with(self.root.join("store")) {
            return bytes.split_at_checked(32).is_some_and(|(sum, payload)| ContentHash::of(payload).0 == sum);
        }
        if is_entry {
            serde_json::from_slice::<Entry>(&bytes).is_ok_and(|e| e.key.to_string() == item.hex)
        } else {
            ContentHash::of(&bytes).to_string() == item.hex
        }
    }
}

/// A writer that hashes and counts what passes through.
struct Hashing<W> {
    inner: W,
    hasher: blake3::Hasher,
    size: u64,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.size += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl BlobStore for Cache {
    fn write(&self, write: &mut dyn FnMut(&mut dyn Write) -> Result<(), String>) -> Result<Blob, String> {
        self.write_blob(write).map_err(|e| format!("cannot write the cache `{}`: {e}", self.root.display()))
    }
    fn read(&self, hash: &ContentHash) -> Result<Vec<u8>, String> {
        self.object(hash)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("blob {} is missing from the cache", hash.short()))
    }
}

/// Memo entries and checkpoints: `store/HH/HEX`, the BLAKE3 hash of the payload followed by the payload. A file
/// that does not verify reads as absent.
impl Store for Cache {
    fn get(&self, key: &ContentHash) -> Option<Vec<u8>> {
        let bytes = fs::read(self.store_path(key)).ok()?;
        let (sum, payload) = bytes.split_at_checked(32)?;
        (ContentHash::of(payload).0 == sum).then(|| payload.to_vec())
    }
    fn put(&self, key: &ContentHash, bytes: &[u8]) -> Result<(), String> {
        let mut file = ContentHash::of(bytes).0.to_vec();
        file.extend_from_slice(bytes);
        let path = self.store_path(key);
        write_atomic_in(&self.guard, &path, &file).map_err(|e| format!("cannot write `{}`: {e}", path.display()))?;
        sweep_shard(&path);
        Ok(())
    }
    fn remove(&self, key: &ContentHash) {
        let path = self.store_path(key);
        if fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file()) {
            let _ = fs::remove_file(path);
        }
    }
}

/// What [`Cache::copy_verified`] did.
#[derive(Debug, Default)]
pub struct Transfer {
    /// Entries copied (and verified after the copy).
    pub copied: usize,
    /// Entries the destination already held, verified.
    pub present: usize,
    /// Entries not taken, each with the reason (more than three failed writes stop the transfer with the error).
    pub refused: Vec<String>,
}

/// The stage an entry file names, for messages about an entry that failed verification (`?` when it does not parse).
fn entry_stage(item: &Item) -> String {
    fs::read(&item.path)
        .ok()
        .and_then(|b| serde_json::from_slice::<Entry>(&b).ok())
        .map_or_else(|| "?".to_owned(), |e| format!("stage `{}`, {}", e.stage_id, e.kind))
}

/// A cache-shaped file found by [`Cache::scan`].
#[derive(Clone, Debug)]
pub struct Item {
    pub path: PathBuf,
    pub hex: String,
    pub size: u64,
}

/// The cache's files, by kind.
#[derive(Debug, Default)]
pub struct Scan {
    pub entries: Vec<Item>,
    pub objects: Vec<Item>,
    /// Memo entries and checkpoints (recomputable; `gc` removes those that verify).
    pub stored: Vec<Item>,
    /// lfd temp files in shard folders (stale or not; the caller checks).
    pub temps: Vec<PathBuf>,
    /// Files, folders and links that are not cache-shaped: never deleted.
    pub foreign: Vec<PathBuf>,
}

fn exists(path: &Path) -> io::Result<bool> {
    match fs::symlink_metadata(path) {
        Ok(_) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(e),
    }
}

fn sorted(dir: &Path) -> io::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = fs::read_dir(dir)?.map(|e| e.map(|e| e.path())).collect::<io::Result<_>>()?;
    out.sort();
    Ok(out)
}

fn is_hex(s: &str, len: usize) -> bool {
    s.len() == len && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// A run killed while writing leaves a temp file in the shard; the next process that writes there tidies up (once
/// per shard and process: listing a shard on every write would cost more the larger the cache grows).
fn sweep_shard(path: &Path) {
    static SWEPT: std::sync::Mutex<std::collections::BTreeSet<PathBuf>> =
        std::sync::Mutex::new(std::collections::BTreeSet::new());
    if let Some(dir) = path.parent() {
        let first = SWEPT.lock().map_or(true, |mut s| s.insert(dir.to_path_buf()));
        if first {
            remove_stale_temps(dir, |_| true);
        }
    }
}

/// A read failed because the file (or a folder on its path) is not there: a miss, not corruption.
fn absent(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::NotFound | io::ErrorKind::NotADirectory)
}

/// The checksum of an entry: its JSON with the checksum field zeroed.
pub fn entry_checksum(entry: &Entry) -> Result<ContentHash, serde_json::Error> {
    let mut copy = entry.clone();
    copy.checksum = ContentHash([0; 32]);
    Ok(ContentHash::of(&serde_json::to_vec(&copy)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(key: ContentHash, blob: &[u8]) -> Entry {
        Entry {
            key,
            kind: "k".into(),
            stage_id: "s".into(),
            outputs: vec![OutputRef {
                name: "o".into(),
                ty: "T".into(),
                hash: ContentHash::of(blob),
                size: blob.len() as u64,
            }],
            duration_ms: 1.0,
            lfd_version: "0".into(),
            warnings: Vec::new(),
            checksum: ContentHash([0; 32]),
        }
    }

    #[test]
    fn put_then_get_verifies() {
        let dir = tempfile::tempdir().unwrap();
        let cache = Cache::new(dir.path());
        let key = ContentHash::of(b"key");
        assert!(matches!(cache.get(&key), Lookup::Miss));
        cache.put(entry(key, b"data"), &[b"data"]).unwrap();
        let Lookup::Hit(e) = cache.get(&key) else { panic!("hit") };
        assert_eq!(cache.object(&e.outputs[0].hash).unwrap().unwrap(), b"data".to_vec());
        assert_eq!(e.checksum, entry_checksum(&e).unwrap());
    }

    #[test]
    fn corrupt_blob_and_entry_are_detected() {
        let dir = tempfile::tempdir().unwrap();
        let cache = Cache::new(dir.path());
        let key = ContentHash::of(b"key");
        cache.put(entry(key, b"data"), &[b"data"]).unwrap();
        let scan = cache.scan().unwrap();
        let (entries, objects): (Vec<_>, Vec<_>) = (
            scan.entries.iter().map(|i| i.path.clone()).collect(),
            scan.objects.iter().map(|i| i.path.clone()).collect(),
        );
        fs::write(&objects[0], b"dat4").unwrap();
        assert!(matches!(cache.get(&key), Lookup::Corrupt(r) if r.contains("does not match")));
        fs::write(&objects[0], b"data").unwrap();
        let text = fs::read_to_string(&entries[0]).unwrap().replace("\"duration_ms\": 1.0", "\"duration_ms\": 2.0");
        fs::write(&entries[0], text).unwrap();
        assert!(matches!(cache.get(&key), Lookup::Corrupt(r) if r.contains("checksum")));
        fs::write(&entries[0], b"{ trunc").unwrap();
        assert!(matches!(cache.get(&key), Lookup::Corrupt(r) if r.contains("does not parse")));
    }

    #[test]
    fn streamed_blob_is_named_by_its_hash_and_store_entries_verify() {
        let dir = tempfile::tempdir().unwrap();
        let cache = Cache::new(dir.path().join(".cache"));
        let blob = cache.write_blob(&mut |w| w.write_all(b"abc").map_err(|e| e.to_string())).unwrap();
        assert_eq!(blob, Blob { hash: ContentHash::of(b"abc"), size: 3 });
        assert_eq!(fs::read(cache.object_path(&blob.hash)).unwrap(), b"abc");
        // Writing the same bytes again keeps one file and leaves no temp file behind.
        cache.put_blob(b"abc").unwrap();
        let scan = cache.scan().unwrap();
        assert_eq!((scan.objects.len(), scan.temps.len()), (1, 0));
        // A failed write leaves nothing.
        assert!(cache.write_blob(&mut |_| Err("no".into())).is_err());
        assert_eq!(cache.scan().unwrap().temps.len(), 0);
        let key = ContentHash::of(b"k");
        assert_eq!(Store::get(&cache, &key), None);
        Store::put(&cache, &key, b"state").unwrap();
        assert_eq!(Store::get(&cache, &key).as_deref(), Some(&b"state"[..]));
        let path = cache.store_path(&key);
        let mut bytes = fs::read(&path).unwrap();
        *bytes.last_mut().unwrap() ^= 1;
        fs::write(&path, bytes).unwrap();
        assert_eq!(Store::get(&cache, &key), None, "a flipped bit reads as absent");
        Store::remove(&cache, &key);
        assert!(!path.exists());
    }
}
