//! Typed comparison of artifacts: JSON values compared structurally, numbers within `abs + rel·max(|a|, |b|)`.
//! Knows no artifact type: stage crates register canonical forms (e.g. sorting mixture components) in the registry.

use crate::spec::ToleranceSpec;
use serde::Serialize;
use std::fmt::Write as _;

/// How two artifacts differ.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Difference {
    /// Path of the first difference (`frames[0].model.means[2][1]`), empty when equal.
    pub first_path: String,
    /// What differs there (`1.5 vs 1.50001`, `length 3 vs 4`, `missing key`).
    pub first: String,
    /// Numbers compared and numbers outside the tolerance.
    pub numbers: usize,
    pub numbers_outside: usize,
    /// Largest absolute and relative difference over all numbers.
    pub max_abs: f64,
    pub max_rel: f64,
    /// Differences that are not numeric (types, lengths, keys, strings).
    pub structural: usize,
}

impl Difference {
    /// Equal within the tolerance.
    pub fn within(&self) -> bool {
        self.numbers_outside == 0 && self.structural == 0
    }

    /// One line for people.
    pub fn describe(&self) -> String {
        if self.structural > 0 {
            format!("differs in structure at `{}` ({})", self.first_path, self.first)
        } else if self.numbers_outside > 0 {
            format!(
                "{} of {} numbers differ beyond tolerance; first at `{}` ({}); max abs {:.3e}, max rel {:.3e}",
                self.numbers_outside, self.numbers, self.first_path, self.first, self.max_abs, self.max_rel
            )
        } else if self.max_abs > 0.0 {
            format!("within tolerance (max abs {:.3e}, max rel {:.3e})", self.max_abs, self.max_rel)
        } else {
            "equal".into()
        }
    }
}

/// Compares two JSON values. Numbers are compared with the tolerance; everything else exactly.
pub fn compare(a: &serde_json::Value, b: &serde_json::Value, tol: ToleranceSpec) -> Difference {
    let mut d = Difference::default();
    walk(a, b, &mut String::new(), tol, &mut d);
    d
}

fn note(d: &mut Difference, path: &str, what: String) {
    if d.first_path.is_empty() && d.first.is_empty() {
        d.first_path = if path.is_empty() { "(root)".into() } else { path.to_owned() };
        d.first = what;
    }
}

fn walk(a: &serde_json::Value, b: &serde_json::Value, path: &mut String, tol: ToleranceSpec, d: &mut Difference) {
    use serde_json::Value as J;
    match (a, b) {
        (J::Number(x), J::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
            d.numbers += 1;
            let abs = (x - y).abs();
            let scale = x.abs().max(y.abs());
            let rel = if scale > 0.0 { abs / scale } else { 0.0 };
            d.max_abs = d.max_abs.max(abs);
            d.max_rel = d.max_rel.max(rel);
            if !(abs <= tol.abs + tol.rel * scale) {
                d.numbers_outside += 1;
                note(d, path, format!("{x} vs {y}"));
            }
        }
        (J::Array(xs), J::Array(ys)) => {
            if xs.len() != ys.len() {
                d.structural += 1;
                note(d, path, format!("length {} vs {}", xs.len(), ys.len()));
            }
            for (i, (x, y)) in xs.iter().zip(ys).enumerate() {
                let len = path.len();
                let _ = write!(path, "[{i}]");
                walk(x, y, path, tol, d);
                path.truncate(len);
            }
        }
        (J::Object(xs), J::Object(ys)) => {
            for (k, x) in xs {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
                match ys.get(k) {
                    Some(y) => walk(x, y, path, tol, d),
                    None => {
                        d.structural += 1;
                        note(d, path, "missing on the right".into());
                    }
                }
                path.truncate(len);
            }
            for k in ys.keys().filter(|k| !xs.contains_key(*k)) {
                d.structural += 1;
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                note(d, &p, "missing on the left".into());
            }
        }
        (x, y) if x == y => {}
        (x, y) => {
            d.structural += 1;
            note(d, path, format!("{} vs {}", short(x), short(y)));
        }
    }
}

fn short(v: &serde_json::Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 { format!("{}…", s.chars().take(40).collect::<String>()) } else { s }
}

/// The tolerance for an output: `STAGE/OUTPUT`, then `STAGE`, then `*`, else exact.
pub fn tolerance_for(
    tolerances: &std::collections::BTreeMap<String, ToleranceSpec>,
    stage: &str,
    output: &str,
) -> Option<ToleranceSpec> {
    tolerances
        .get(&format!("{stage}/{output}"))
        .or_else(|| tolerances.get(stage))
        .or_else(|| tolerances.get("*"))
        .copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn numbers_within_and_beyond_tolerance() {
        let a = json!({"x": [1.0, 2.0], "name": "m"});
        let b = json!({"x": [1.0, 2.000_000_1], "name": "m"});
        let exact = compare(&a, &b, ToleranceSpec::default());
        assert!(!exact.within());
        assert_eq!(exact.first_path, "x[1]");
        assert!(compare(&a, &b, ToleranceSpec { abs: 1e-6, rel: 0.0 }).within());
        assert!(compare(&a, &b, ToleranceSpec { abs: 0.0, rel: 1e-6 }).within());
        assert!(compare(&a, &a, ToleranceSpec::default()).within());
    }

    #[test]
    fn structure_is_compared_exactly() {
        let d = compare(&json!({"x": [1, 2]}), &json!({"x": [1]}), ToleranceSpec { abs: 1.0, rel: 1.0 });
        assert_eq!((d.structural, d.first_path.as_str()), (1, "x"));
        let d = compare(&json!({"a": 1}), &json!({"b": 1}), ToleranceSpec::default());
        assert_eq!(d.structural, 2);
        let d = compare(&json!("dtw"), &json!("resample"), ToleranceSpec::default());
        assert_eq!(d.first, "\"dtw\" vs \"resample\"");
    }

    #[test]
    fn long_non_ascii_strings_are_shortened_on_character_boundaries() {
        // The JSON text is `"` + 38 ASCII letters + `é…`: byte 40 falls inside `é` (bytes 39 and 40).
        let a = json!(format!("{}é-one", "a".repeat(38)));
        let b = json!(format!("{}é-two", "a".repeat(38)));
        assert!(!a.to_string().is_char_boundary(40));
        let d = compare(&a, &b, ToleranceSpec::default());
        assert_eq!(d.structural, 1);
        assert!(d.first.contains('…'));
    }

    #[test]
    fn tolerance_lookup_prefers_the_most_specific() {
        let t = std::collections::BTreeMap::from([
            ("*".to_owned(), ToleranceSpec { abs: 3.0, rel: 0.0 }),
            ("gmm".to_owned(), ToleranceSpec { abs: 2.0, rel: 0.0 }),
            ("gmm/model".to_owned(), ToleranceSpec { abs: 1.0, rel: 0.0 }),
        ]);
        assert_eq!(tolerance_for(&t, "gmm", "model").unwrap().abs, 1.0);
        assert_eq!(tolerance_for(&t, "gmm", "other").unwrap().abs, 2.0);
        assert_eq!(tolerance_for(&t, "align", "demos").unwrap().abs, 3.0);
        assert!(tolerance_for(&std::collections::BTreeMap::new(), "a", "b").is_none());
    }
}
