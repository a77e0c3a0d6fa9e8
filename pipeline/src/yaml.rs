//! Parses YAML into a tree of nodes that remember their place. The only module that calls the YAML crate.

use crate::diag::{Diagnostic, Span};
use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_saphyr::Spanned;
use std::fmt;

/// A YAML value with the span it was written at.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub value: Value,
    pub span: Span,
}

/// A map key with its span.
#[derive(Clone, Debug, PartialEq)]
pub struct Key {
    pub name: String,
    pub span: Span,
}

/// The value of a node. Maps keep the order they were written in.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Seq(Vec<Node>),
    Map(Vec<(Key, Node)>),
}

impl Node {
    /// The entry of a map node named `key`.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k.name == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The key of a map node named `key` (for errors that point at the key).
    pub fn key(&self, key: &str) -> Option<&Key> {
        match &self.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k.name == key).map(|(k, _)| k),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match &self.value {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    /// What kind of value this is, for messages.
    pub fn type_name(&self) -> &'static str {
        match self.value {
            Value::Null => "null",
            Value::Bool(_) => "a boolean",
            Value::Int(_) => "an integer",
            Value::Float(_) => "a number",
            Value::Str(_) => "a string",
            Value::Seq(_) => "a list",
            Value::Map(_) => "a map",
        }
    }

    /// The node as JSON (spans dropped). Non-finite floats become strings so that checking reports them.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::Value as J;
        match &self.value {
            Value::Null => J::Null,
            Value::Bool(b) => J::Bool(*b),
            Value::Int(i) => J::from(*i),
            Value::Float(f) => serde_json::Number::from_f64(*f).map_or_else(|| J::String(f.to_string()), J::Number),
            Value::Str(s) => J::String(s.clone()),
            Value::Seq(items) => J::Array(items.iter().map(Node::to_json).collect()),
            Value::Map(entries) => J::Object(entries.iter().map(|(k, v)| (k.name.clone(), v.to_json())).collect()),
        }
    }

    /// The span of the node at a path of map keys and list indices, as deep as the path exists.
    pub fn span_at<'a>(&self, path: impl IntoIterator<Item = &'a str>) -> Span {
        let mut node = self;
        for segment in path {
            let next = match &node.value {
                Value::Map(entries) => entries.iter().find(|(k, _)| k.name == segment).map(|(_, v)| v),
                Value::Seq(items) => segment.parse::<usize>().ok().and_then(|i| items.get(i)),
                _ => None,
            };
            match next {
                Some(n) => node = n,
                None => break,
            }
        }
        node.span
    }
}

impl Node {
    /// The span of the first string scalar equal to `s`, depth first (to point at a value a check derived).
    pub fn find_str(&self, s: &str) -> Option<Span> {
        match &self.value {
            Value::Str(v) if v == s => Some(self.span),
            Value::Seq(items) => items.iter().find_map(|n| n.find_str(s)),
            Value::Map(entries) => entries.iter().find_map(|(_, n)| n.find_str(s)),
            _ => None,
        }
    }

    /// The span of the key that ends a path (for "unknown key" errors); falls back to the deepest value.
    pub fn key_span_at<'a>(&self, path: impl IntoIterator<Item = &'a str>) -> Span {
        let path: Vec<&str> = path.into_iter().collect();
        let Some((last, parents)) = path.split_last() else { return self.span };
        let mut node = self;
        for segment in parents {
            match node.get(segment) {
                Some(n) => node = n,
                None => return node.span,
            }
        }
        node.key(last).map_or_else(|| node.span_at([*last]), |k| k.span)
    }
}

/// Parses one YAML document. A syntax error becomes one diagnostic at its place.
pub fn parse(text: &str, source: u16) -> Result<Node, Diagnostic> {
    if text.trim().is_empty() {
        return Err(Diagnostic::new(Some(Span { source, line: 1, column: 1, len: 1 }), "the file is empty")
            .with_hint("an experiment needs at least `stages:`"));
    }
    // The default options reject duplicate keys and stop alias bombs with a budget.
    match serde_saphyr::from_str::<Spanned<Raw>>(text) {
        Ok(root) => Ok(convert(root, source)),
        Err(err) => {
            let span =
                err.location().map(|l| Span { source, line: l.line() as u32, column: l.column() as u32, len: 1 });
            let message = syntax_message(&err);
            let d = Diagnostic::new(span, message.clone());
            Err(if message.contains("duplicate mapping key") {
                d.with_hint("each key may appear once in a map; stage ids must be unique")
            } else {
                d
            })
        }
    }
}

/// The first line of the YAML crate's message without its own location prefix.
fn syntax_message(err: &serde_saphyr::Error) -> String {
    let text = err.to_string();
    let first = text.lines().next().unwrap_or("invalid YAML");
    let first = first.strip_prefix("error: ").unwrap_or(first);
    // Drop a leading "line L column C: " that the span already carries.
    let first = match first.find(": ") {
        Some(i) if first[..i].starts_with("line ") => &first[i + 2..],
        _ => first,
    };
    let first = first.split(", set DuplicateKeyPolicy").next().unwrap_or(first);
    format!("invalid YAML: {first}")
}

fn span_of(loc: &serde_saphyr::Location, source: u16, len: usize) -> Span {
    Span { source, line: loc.line() as u32, column: loc.column() as u32, len: len.max(1) as u32 }
}

fn convert(node: Spanned<Raw>, source: u16) -> Node {
    let scalar_len = match &node.value {
        Raw::Str(s) => s.chars().count(),
        Raw::Int(i) => i.to_string().len(),
        Raw::Float(f) => f.to_string().len(),
        Raw::Bool(b) => b.to_string().len(),
        _ => 1,
    };
    let span = span_of(&node.referenced, source, scalar_len);
    let value = match node.value {
        Raw::Null => Value::Null,
        Raw::Bool(b) => Value::Bool(b),
        Raw::Int(i) => Value::Int(i),
        Raw::Float(f) => Value::Float(f),
        Raw::Str(s) => Value::Str(s),
        Raw::Seq(items) => Value::Seq(items.into_iter().map(|n| convert(n, source)).collect()),
        Raw::Map(entries) => Value::Map(
            entries
                .into_iter()
                .map(|(k, v)| {
                    let key = Key { span: span_of(&k.referenced, source, k.value.chars().count()), name: k.value };
                    (key, convert(v, source))
                })
                .collect(),
        ),
    };
    Node { value, span }
}

/// What the YAML crate builds; converted to [`Node`] at once.
enum Raw {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Seq(Vec<Spanned<Raw>>),
    Map(Vec<(Spanned<String>, Spanned<Raw>)>),
}

impl<'de> Deserialize<'de> for Raw {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(RawVisitor)
    }
}

struct RawVisitor;

impl<'de> Visitor<'de> for RawVisitor {
    type Value = Raw;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any YAML value")
    }
    fn visit_unit<E>(self) -> Result<Raw, E> {
        Ok(Raw::Null)
    }
    fn visit_none<E>(self) -> Result<Raw, E> {
        Ok(Raw::Null)
    }
    fn visit_bool<E>(self, v: bool) -> Result<Raw, E> {
        Ok(Raw::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Raw, E> {
        Ok(Raw::Int(v))
    }
    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Raw, E> {
        i64::try_from(v).map(Raw::Int).map_err(|_| E::custom(format!("integer {v} is too large")))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Raw, E> {
        Ok(Raw::Float(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Raw, E> {
        Ok(Raw::Str(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Raw, E> {
        Ok(Raw::Str(v))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Raw, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element()? {
            items.push(item);
        }
        Ok(Raw::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Raw, A::Error> {
        let mut entries = Vec::new();
        while let Some(entry) = map.next_entry()? {
            entries.push(entry);
        }
        Ok(Raw::Map(entries))
    }
}

/// A value that cannot be written as YAML.
#[derive(Debug, thiserror::Error)]
#[error("cannot write YAML: {0}")]
pub struct WriteError(String);

/// Writes a value as YAML (lock files).
pub fn to_string<T: serde::Serialize>(value: &T) -> Result<String, WriteError> {
    serde_saphyr::to_string(value).map_err(|e| WriteError(e.to_string()))
}

/// Reads a typed value from YAML; an error carries its place (line, column) and the message.
pub fn from_str<T: serde::de::DeserializeOwned>(text: &str, source: u16) -> Result<T, Diagnostic> {
    serde_saphyr::from_str::<T>(text).map_err(|err| {
        let span = err.location().map(|l| Span { source, line: l.line() as u32, column: l.column() as u32, len: 1 });
        Diagnostic::new(span, syntax_message(&err).replacen("invalid YAML: ", "", 1))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_spans_and_order() {
        let root = parse("b: 1\na:\n  - x\n  - 2.5\n", 0).unwrap();
        let Value::Map(entries) = &root.value else { panic!("map") };
        assert_eq!(entries[0].0.name, "b");
        assert_eq!(entries[1].0.span.line, 2);
        let x = root.span_at(["a", "0"]);
        assert_eq!((x.line, x.column), (3, 5));
        assert_eq!(root.get("a").unwrap().to_json(), serde_json::json!(["x", 2.5]));
    }

    #[test]
    fn duplicate_key_is_an_error_at_its_line() {
        let err = parse("a: 1\na: 2\n", 0).unwrap_err();
        assert_eq!(err.span.unwrap().line, 2);
        assert!(err.message.contains("duplicate mapping key"), "{}", err.message);
    }

    #[test]
    fn syntax_error_has_a_place() {
        let err = parse("a: [1, 2\nb: 3\n", 0).unwrap_err();
        assert!(err.span.is_some());
        assert!(err.message.starts_with("invalid YAML"));
    }
}
