//! The content-addressed cache: verified blobs by hash, and stage entries by cache key. Crash-safe, shared by processes.

use crate::fsutil::{check_real_dir, parse_temp_name, remove_stale_temps, write_atomic_in};
use crate::hash::ContentHash;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io;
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

/// The answer to a lookup.
#[derive(Debug)]
pub enum Lookup {
    Hit(Entry, Vec<Vec<u8>>),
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

    fn entry_path(&self, key: &ContentHash) -> PathBuf {
        let hex = key.to_string();
        self.root.join("entries").join(&hex[..2]).join(format!("{hex}.json"))
    }

    fn object_path(&self, hash: &ContentHash) -> PathBuf {
        let hex = hash.to_string();
        self.root.join("objects").join(&hex[..2]).join(hex)
    }

    /// Reads and verifies the entry only (not its blobs).
    pub fn entry(&self, key: &ContentHash) -> Result<Option<Entry>, String> {
        let path = self.entry_path(key);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if absent(&e) => return Ok(None),
            Err(e) => return Err(format!("cannot read `{}`: {e}", path.display())),
        };
        let entry: Entry =
            serde_json::from_slice(&bytes).map_err(|e| format!("entry `{}` does not parse: {e}", path.display()))?;
        if entry.checksum != entry_checksum(&entry) {
            return Err(format!("entry `{}` fails its checksum", path.display()));
        }
        if entry.key != *key {
            return Err(format!("entry `{}` holds key {}", path.display(), entry.key.short()));
        }
        Ok(Some(entry))
    }

    /// Reads an entry and all its blobs, verifying every hash.
    pub fn get(&self, key: &ContentHash) -> Lookup {
        let entry = match self.entry(key) {
            Ok(Some(e)) => e,
            Ok(None) => return Lookup::Miss,
            Err(reason) => return Lookup::Corrupt(reason),
        };
        let mut blobs = Vec::with_capacity(entry.outputs.len());
        for out in &entry.outputs {
            match self.object(&out.hash) {
                Ok(Some(b)) => blobs.push(b),
                Ok(None) => {
                    return Lookup::Corrupt(format!("output `{}` ({}) is missing", out.name, out.hash.short()));
                }
                Err(reason) => return Lookup::Corrupt(reason),
            }
        }
        Lookup::Hit(entry, blobs)
    }

    /// Reads a blob and checks that its bytes hash to its name.
    pub fn object(&self, hash: &ContentHash) -> Result<Option<Vec<u8>>, String> {
        let path = self.object_path(hash);
        match fs::read(&path) {
            Ok(b) if ContentHash::of(&b) == *hash => Ok(Some(b)),
            Ok(_) => Err(format!("blob `{}` does not match its hash", path.display())),
            Err(e) if absent(&e) => Ok(None),
            Err(e) => Err(format!("cannot read `{}`: {e}", path.display())),
        }
    }

    /// Stores blobs first, then the entry that names them, so a reader never sees an entry without its blobs.
    pub fn put(&self, mut entry: Entry, blobs: &[&[u8]]) -> io::Result<Entry> {
        for (out, bytes) in entry.outputs.iter().zip(blobs) {
            let path = self.object_path(&out.hash);
            // Hashed in pieces: a large blob already present is not read into memory a second time.
            let ok = fs::File::open(&path).and_then(ContentHash::of_reader).is_ok_and(|h| h == out.hash);
            if !ok {
                write_atomic_in(&self.guard, &path, bytes)?;
                sweep_shard(&path);
            }
        }
        entry.checksum = entry_checksum(&entry);
        let json = serde_json::to_vec_pretty(&entry).map_err(io::Error::other)?;
        let path = self.entry_path(&entry.key);
        write_atomic_in(&self.guard, &path, &json)?;
        sweep_shard(&path);
        Ok(entry)
    }

    /// What is on disk, for `gc`: cache-shaped entries, blobs and stale temp files, and what is not cache-shaped.
    /// Links are never followed; a link at the cache folder or its `entries`/`objects` folder is an error.
    pub fn scan(&self) -> io::Result<Scan> {
        let mut scan = Scan::default();
        if !exists(&self.root)? {
            return Ok(scan);
        }
        check_real_dir(&self.root)?;
        for (sub, is_entry) in [("entries", true), ("objects", false)] {
            let dir = self.root.join(sub);
            if !exists(&dir)? {
                continue;
            }
            check_real_dir(&dir)?;
            for shard in sorted(&dir)? {
                let name = shard.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let meta = fs::symlink_metadata(&shard)?;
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
        if is_entry {
            serde_json::from_slice::<Entry>(&bytes).is_ok_and(|e| e.key.to_string() == item.hex)
        } else {
            ContentHash::of(&bytes).to_string() == item.hex
        }
    }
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

/// A run killed while writing leaves a temp file in the shard; the next writer there tidies up.
fn sweep_shard(path: &Path) {
    if let Some(dir) = path.parent() {
        remove_stale_temps(dir, |_| true);
    }
}

/// A read failed because the file (or a folder on its path) is not there: a miss, not corruption.
fn absent(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::NotFound | io::ErrorKind::NotADirectory)
}

/// The checksum of an entry: its JSON with the checksum field zeroed.
pub fn entry_checksum(entry: &Entry) -> ContentHash {
    let mut copy = entry.clone();
    copy.checksum = ContentHash([0; 32]);
    ContentHash::of(&serde_json::to_vec(&copy).unwrap_or_default())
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
        let Lookup::Hit(e, blobs) = cache.get(&key) else { panic!("hit") };
        assert_eq!(blobs, vec![b"data".to_vec()]);
        assert_eq!(e.checksum, entry_checksum(&e));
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
}
