//! Artifact types: what flows between stages. A type has a name (the port type shown to people and written in
//! lock files), a file extension, a codec, and a role that tells the CLI where it belongs (metrics in tables and
//! lock files, figures in the report). The engine knows no particular type; stage crates declare theirs with
//! [`json_artifact!`](crate::json_artifact), [`binary_artifact!`](crate::binary_artifact) or
//! [`bytes_artifact!`](crate::bytes_artifact), and ports are built from them ([`crate::Port::new`]).

use std::collections::BTreeMap;
use std::io::Write;

/// How an artifact is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Codec {
    /// Compact JSON (`serde_json`): readable, compared structurally.
    Json,
    /// postcard (little-endian, varint integers, 8 bytes an `f64`) for large numeric artifacts; compared and shown
    /// through its JSON view.
    Binary,
    /// Opaque bytes (SVG, PNG): compared by hash only.
    Bytes,
}

/// Where an artifact belongs besides the cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Data,
    /// A small map of named numbers: kept inline in lock files, shown in tables and the report.
    Metrics,
    /// A figure: shown in the report (SVG) or kept beside it (PNG).
    Figure,
}

/// A typed artifact. Implement it with one of the macros; `encode` must be deterministic (same value, same bytes).
pub trait Artifact: Sized + Send + Sync + 'static {
    const TYPE: &'static str;
    const EXT: &'static str;
    const CODEC: Codec;
    const ROLE: Role;
    fn encode(&self, w: &mut dyn Write) -> Result<(), String>;
    fn decode(bytes: &[u8]) -> Result<Self, String>;
    /// The JSON form used to compare and show the artifact; `None` for opaque bytes.
    fn view(bytes: &[u8]) -> Option<Result<serde_json::Value, String>>;
    /// Puts a JSON view into canonical order for comparison (e.g. mixture components sorted).
    fn canonicalize(_view: &mut serde_json::Value) {}
}

/// The run-time description of an artifact type, as ports and the registry carry it.
#[derive(Clone, Copy, Debug)]
pub struct ArtifactType {
    pub name: &'static str,
    pub ext: &'static str,
    pub codec: Codec,
    pub role: Role,
    view: fn(&[u8]) -> Option<Result<serde_json::Value, String>>,
    canonicalize: fn(&mut serde_json::Value),
}

impl std::fmt::Display for ArtifactType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name)
    }
}

impl PartialEq for ArtifactType {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
    }
}
impl Eq for ArtifactType {}

impl ArtifactType {
    pub const fn of<T: Artifact>() -> Self {
        Self {
            name: T::TYPE,
            ext: T::EXT,
            codec: T::CODEC,
            role: T::ROLE,
            view: T::view,
            canonicalize: T::canonicalize,
        }
    }

    /// The canonical JSON view of stored bytes, or `None` for opaque bytes.
    pub fn view(&self, bytes: &[u8]) -> Option<Result<serde_json::Value, String>> {
        (self.view)(bytes).map(|r| {
            r.map(|mut v| {
                (self.canonicalize)(&mut v);
                v
            })
        })
    }

    /// The JSON view as stored, without canonical ordering (lock files keep it so).
    pub fn raw_view(&self, bytes: &[u8]) -> Option<Result<serde_json::Value, String>> {
        (self.view)(bytes)
    }

    /// Canonical order of a view that came from elsewhere (a lock file's inline value).
    pub fn canonicalize(&self, value: &mut serde_json::Value) {
        (self.canonicalize)(value);
    }
}

/// Encodes a value as compact JSON, the form in which it is stored and hashed.
pub fn encode_json<T: serde::Serialize>(value: &T, w: &mut dyn Write) -> Result<(), String> {
    let mut buf = std::io::BufWriter::with_capacity(1 << 16, w);
    serde_json::to_writer(&mut buf, value).map_err(|e| e.to_string())?;
    buf.flush().map_err(|e| e.to_string())
}

pub fn decode_json<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    serde_json::from_slice(bytes).map_err(|e| e.to_string())
}

pub fn encode_binary<T: serde::Serialize>(value: &T, w: &mut dyn Write) -> Result<(), String> {
    let mut buf = std::io::BufWriter::with_capacity(1 << 16, w);
    postcard::to_io(value, &mut buf).map_err(|e| e.to_string())?;
    buf.flush().map_err(|e| e.to_string())
}

pub fn decode_binary<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    postcard::from_bytes(bytes).map_err(|e| e.to_string())
}

/// Declares a serde type as a JSON artifact: `json_artifact!(Demos, "Demos")`, optionally with a role and a
/// canonical-order function: `json_artifact!(Metrics, "Metrics", Metrics)`, `json_artifact!(GmmSet, "GmmSet", Data, f)`.
#[macro_export]
macro_rules! json_artifact {
    ($t:ty, $name:literal) => {
        $crate::json_artifact!($t, $name, Data);
    };
    ($t:ty, $name:literal, $role:ident) => {
        $crate::json_artifact!($t, $name, $role, |_: &mut serde_json::Value| {});
    };
    ($t:ty, $name:literal, $role:ident, $canon:expr) => {
        impl $crate::artifact::Artifact for $t {
            const TYPE: &'static str = $name;
            const EXT: &'static str = "json";
            const CODEC: $crate::artifact::Codec = $crate::artifact::Codec::Json;
            const ROLE: $crate::artifact::Role = $crate::artifact::Role::$role;
            fn encode(&self, w: &mut dyn std::io::Write) -> Result<(), String> {
                $crate::artifact::encode_json(self, w)
            }
            fn decode(bytes: &[u8]) -> Result<Self, String> {
                $crate::artifact::decode_json(bytes)
            }
            fn view(bytes: &[u8]) -> Option<Result<serde_json::Value, String>> {
                Some($crate::artifact::decode_json(bytes))
            }
            fn canonicalize(view: &mut serde_json::Value) {
                let f: fn(&mut serde_json::Value) = $canon;
                f(view);
            }
        }
    };
}

/// Declares a serde type as a binary (postcard) artifact with extension `bin`; its JSON view is the value's serde
/// form, so `lfd show`, `check` and `diff` treat it like JSON.
#[macro_export]
macro_rules! binary_artifact {
    ($t:ty, $name:literal) => {
        impl $crate::artifact::Artifact for $t {
            const TYPE: &'static str = $name;
            const EXT: &'static str = "bin";
            const CODEC: $crate::artifact::Codec = $crate::artifact::Codec::Binary;
            const ROLE: $crate::artifact::Role = $crate::artifact::Role::Data;
            fn encode(&self, w: &mut dyn std::io::Write) -> Result<(), String> {
                $crate::artifact::encode_binary(self, w)
            }
            fn decode(bytes: &[u8]) -> Result<Self, String> {
                $crate::artifact::decode_binary(bytes)
            }
            fn view(bytes: &[u8]) -> Option<Result<serde_json::Value, String>> {
                Some(
                    $crate::artifact::decode_binary::<Self>(bytes)
                        .and_then(|v| serde_json::to_value(&v).map_err(|e| e.to_string())),
                )
            }
        }
    };
}

/// Declares a newtype over `Vec<u8>` as an opaque artifact: `bytes_artifact!(FigureSvg, "FigureSvg", "svg", Figure)`.
#[macro_export]
macro_rules! bytes_artifact {
    ($t:ident, $name:literal, $ext:literal, $role:ident) => {
        impl $crate::artifact::Artifact for $t {
            const TYPE: &'static str = $name;
            const EXT: &'static str = $ext;
            const CODEC: $crate::artifact::Codec = $crate::artifact::Codec::Bytes;
            const ROLE: $crate::artifact::Role = $crate::artifact::Role::$role;
            fn encode(&self, w: &mut dyn std::io::Write) -> Result<(), String> {
                w.write_all(&self.0).map_err(|e| e.to_string())
            }
            fn decode(bytes: &[u8]) -> Result<Self, String> {
                Ok($t(bytes.to_vec()))
            }
            fn view(_: &[u8]) -> Option<Result<serde_json::Value, String>> {
                None
            }
        }
    };
}

/// What is known about an artifact at load time, before anything runs: facts a stage's output carries because of
/// its params (demos that are `aligned`, a regression `conditioned_on` time, the `frames` of a model). A fact has a
/// name and a list of values (empty for a plain property). Input ports may require facts; stages may check them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Facts(BTreeMap<&'static str, Vec<String>>);

impl Facts {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a plain property.
    #[must_use]
    pub fn with(mut self, fact: &'static str) -> Self {
        self.0.insert(fact, Vec::new());
        self
    }

    /// Adds a fact with values (e.g. `frames` = `[start, bin]`).
    #[must_use]
    pub fn with_values(mut self, fact: &'static str, values: impl IntoIterator<Item = impl Into<String>>) -> Self {
        self.0.insert(fact, values.into_iter().map(Into::into).collect());
        self
    }

    pub fn has(&self, fact: &str) -> bool {
        self.0.contains_key(fact)
    }

    pub fn values(&self, fact: &str) -> Option<&[String]> {
        self.0.get(fact).map(Vec::as_slice)
    }

    /// Copies one fact from another set, if present.
    #[must_use]
    pub fn with_from(mut self, other: &Self, fact: &'static str) -> Self {
        if let Some(v) = other.0.get(fact) {
            self.0.insert(fact, v.clone());
        }
        self
    }
}

/// A fact an input port needs, with the hint shown when the wired output lacks it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requirement {
    pub fact: &'static str,
    /// What the fact means, for the message (`aligned to a common time`).
    pub meaning: &'static str,
    pub hint: &'static str,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Series {
        values: Vec<f64>,
    }
    crate::binary_artifact!(Series, "Series");

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Doc {
        b: u32,
        a: Vec<f64>,
    }
    crate::json_artifact!(Doc, "Doc");

    #[test]
    fn binary_codec_round_trips_exactly_and_views_as_json() {
        let s = Series { values: vec![0.1, -2.5e-300, f64::MAX, 1.0 / 3.0] };
        let mut bytes = Vec::new();
        s.encode(&mut bytes).unwrap();
        // A length varint, then 8 bytes a number.
        assert_eq!(bytes.len(), 1 + 8 * 4);
        assert_eq!(Series::decode(&bytes).unwrap(), s);
        let view = ArtifactType::of::<Series>().view(&bytes).unwrap().unwrap();
        assert_eq!(view["values"][3].as_f64().unwrap().to_bits(), (1.0f64 / 3.0).to_bits());
        assert!(Series::decode(&bytes[..5]).is_err());
    }

    #[test]
    fn json_codec_is_compact_serde_json() {
        let d = Doc { b: 2, a: vec![0.5] };
        let mut bytes = Vec::new();
        d.encode(&mut bytes).unwrap();
        assert_eq!(bytes, serde_json::to_vec(&d).unwrap());
        assert_eq!(ArtifactType::of::<Doc>().ext, "json");
    }

    #[test]
    fn facts_hold_values() {
        let f = Facts::new().with("aligned").with_values("frames", ["start", "bin"]);
        assert!(f.has("aligned") && !f.has("conditioned_on"));
        assert_eq!(f.values("frames").unwrap(), ["start", "bin"]);
        let g = Facts::new().with_from(&f, "frames").with_from(&f, "absent");
        assert_eq!(g.values("frames").unwrap().len(), 2);
        assert!(!g.has("absent"));
    }
}
