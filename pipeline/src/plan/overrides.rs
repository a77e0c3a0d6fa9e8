//! `--set` overrides, `matrix` sweeps and `${params.NAME}` substitution, on the spanned YAML tree.

use super::{Assignment, Key, Loader, Node, RawStage, Span, Value, nearest, yaml};

impl Loader<'_> {
    pub(super) fn parse_set(&mut self, arg: &str) -> Option<Assignment> {
        let source = self.sources.add("--set", arg);
        let whole = Span { source, line: 1, column: 1, len: arg.chars().count() as u32 };
        let Some((path, value)) = arg.split_once('=') else {
            self.error(
                Some(whole),
                format!("`--set {arg}` is not `PATH=VALUE`"),
                Some("e.g. `--set align.samples=200` or `--set params.k=3`".into()),
            );
            return None;
        };
        let path: Vec<String> = path.trim().split('.').map(str::to_owned).collect();
        let path_span = Span { len: path.join(".").chars().count().max(1) as u32, ..whole };
        if (path.len() < 2 && path != ["seed"]) || path.iter().any(String::is_empty) {
            self.error(
                Some(path_span),
                format!("`--set` path `{}` must be `STAGE.PARAM`, `params.NAME` or `seed`", path.join(".")),
                None,
            );
            return None;
        }
        let offset = arg.find('=').map_or(0, |i| i + 1) as u32;
        let value = if value.trim().is_empty() {
            Node { value: Value::Str(String::new()), span: Span { column: offset + 1, ..whole } }
        } else {
            match yaml::parse(value, source) {
                Ok(mut n) => {
                    shift(&mut n, offset);
                    n
                }
                Err(mut d) => {
                    d.message = format!("`--set` value: {}", d.message);
                    if let Some(s) = d.span.as_mut() {
                        s.column += offset;
                    }
                    self.diags.insert(d);
                    return None;
                }
            }
        };
        Some(Assignment { path, span: path_span, value })
    }

    pub(super) fn matrix(&mut self, node: Option<&Node>) -> Vec<(Assignment, Vec<Node>)> {
        let mut out = Vec::new();
        let Some(node) = node else { return out };
        let Value::Map(entries) = &node.value else {
            self.error(
                Some(node.span),
                "`matrix` must be a map of `STAGE.PARAM` to a list of values",
                Some("e.g. `matrix: { gmm.components: [2, 3] }`".into()),
            );
            return out;
        };
        for (k, v) in entries {
            let path: Vec<String> = k.name.split('.').map(str::to_owned).collect();
            if (path.len() < 2 && path != ["seed"]) || path.iter().any(String::is_empty) {
                self.error(
                    Some(k.span),
                    format!("matrix key `{}` must be `STAGE.PARAM`, `params.NAME` or `seed`", k.name),
                    None,
                );
                continue;
            }
            match &v.value {
                Value::Seq(items) if !items.is_empty() => {
                    let a = Assignment { path, span: k.span, value: items[0].clone() };
                    out.push((a, items.clone()));
                }
                Value::Seq(_) => self.error(
                    Some(v.span),
                    format!("matrix `{}` is empty", k.name),
                    Some("give at least one value, e.g. `[2, 3]`".into()),
                ),
                _ => self.error(
                    Some(v.span),
                    format!("matrix `{}` must be a list of values", k.name),
                    Some(format!("e.g. `{}: [2, 3]`", k.name)),
                ),
            }
        }
        // Counted before anything is expanded, so that a huge product is refused in bounded time and memory.
        let count = out.iter().try_fold(1usize, |acc, (_, values)| acc.checked_mul(values.len()));
        if count.is_none_or(|c| c > MAX_VARIANTS) {
            let sizes = out.iter().map(|(_, v)| v.len().to_string()).collect::<Vec<_>>().join(" × ");
            let total = count.map_or_else(|| "more than 2^64".to_owned(), |c| c.to_string());
            self.error(
                Some(node.span),
                format!("`matrix` has {sizes} = {total} combinations; at most {MAX_VARIANTS} are allowed"),
                Some("split the sweep into several experiments, or sweep fewer values".into()),
            );
            return Vec::new();
        }
        out
    }

    pub(super) fn check_assignment_target(&mut self, a: &Assignment, params: &[(Key, Node)], raw: &[RawStage]) {
        let head = a.path[0].as_str();
        if a.path == ["seed"] {
            if !matches!(a.value.value, Value::Int(i) if i >= 0) {
                self.error(
                    Some(a.value.span),
                    format!("`seed` must be a non-negative integer, got {}", a.value.type_name()),
                    Some("e.g. `--set seed=5` or `matrix: { seed: [1, 2, 3] }`".into()),
                );
            }
        } else if head == "params" {
            let name = &a.path[1];
            if !params.iter().any(|(k, _)| &k.name == name) {
                let hint = match nearest(name, params.iter().map(|(k, _)| k.name.as_str())) {
                    Some(n) => format!("did you mean `params.{n}`?"),
                    None => "shared params are declared in the top-level `params:` block".into(),
                };
                self.error(Some(a.span), format!("unknown param `params.{name}`"), Some(hint));
            }
        } else if !raw.iter().any(|s| s.id.name == head) {
            let names = raw.iter().map(|s| s.id.name.as_str()).chain(std::iter::once("params"));
            let hint = match nearest(head, names) {
                Some(n) => format!("did you mean `{n}`?"),
                None => format!(
                    "the path starts with a stage id ({}) or `params`",
                    raw.iter().map(|s| s.id.name.as_str()).collect::<Vec<_>>().join(", ")
                ),
            };
            self.error(Some(a.span), format!("`{}`: no stage `{head}`", a.path.join(".")), Some(hint));
        }
    }

    /// Replaces `${params.NAME}` in string scalars: a whole-string reference takes the param's value and type.
    pub(super) fn substitute(&mut self, node: &mut Node, params: &[(Key, Node)]) {
        match &mut node.value {
            Value::Seq(items) => items.iter_mut().for_each(|n| self.substitute(n, params)),
            Value::Map(entries) => entries.iter_mut().for_each(|(_, n)| self.substitute(n, params)),
            Value::Str(s) if s.contains("${") => {
                let span = node.span;
                let text = s.clone();
                let trimmed = text.trim();
                if let Some(name) = trimmed.strip_prefix("${params.").and_then(|r| r.strip_suffix('}'))
                    && !name.contains('}')
                {
                    if let Some((_, v)) = params.iter().find(|(k, _)| k.name == name) {
                        *node = Node { value: v.value.clone(), span };
                    } else {
                        self.unknown_reference(name, span, params);
                    }
                    return;
                }
                let mut out = String::new();
                let mut rest = text.as_str();
                while let Some(start) = rest.find("${") {
                    out.push_str(&rest[..start]);
                    let after = &rest[start + 2..];
                    let Some(end) = after.find('}') else {
                        self.error(
                            Some(span),
                            format!("unclosed `${{` in `{text}`"),
                            Some("write `${params.NAME}`".into()),
                        );
                        return;
                    };
                    let reference = &after[..end];
                    match reference.strip_prefix("params.").and_then(|n| params.iter().find(|(k, _)| k.name == n)) {
                        Some((_, v)) => match &v.value {
                            Value::Str(s) => out.push_str(s),
                            Value::Int(i) => out.push_str(&i.to_string()),
                            Value::Float(f) => out.push_str(&f.to_string()),
                            Value::Bool(b) => out.push_str(&b.to_string()),
                            _ => self.error(
                                Some(span),
                                format!("`${{{reference}}}` is {} and cannot be part of a string", v.type_name()),
                                None,
                            ),
                        },
                        None => {
                            self.unknown_reference(
                                reference.strip_prefix("params.").unwrap_or(reference),
                                span,
                                params,
                            );
                        }
                    }
                    rest = &after[end + 1..];
                }
                out.push_str(rest);
                node.value = Value::Str(out);
            }
            _ => {}
        }
    }

    pub(super) fn unknown_reference(&mut self, name: &str, span: Span, params: &[(Key, Node)]) {
        let hint = match nearest(name, params.iter().map(|(k, _)| k.name.as_str())) {
            Some(n) => format!("did you mean `${{params.{n}}}`?"),
            None => "declare it in the top-level `params:` block".into(),
        };
        self.error(Some(span), format!("`${{params.{name}}}` refers to an unknown param"), Some(hint));
    }
}

/// Whether a node still holds an unresolved `${…}` reference.
pub(super) fn has_reference(node: &Node) -> bool {
    match &node.value {
        Value::Str(s) => s.contains("${"),
        Value::Seq(items) => items.iter().any(has_reference),
        Value::Map(entries) => entries.iter().any(|(_, v)| has_reference(v)),
        _ => false,
    }
}

/// Most variants one experiment's `matrix` may expand to.
pub const MAX_VARIANTS: usize = 10_000;

/// Every combination of matrix values, in key order then value order; one empty combination without a matrix.
pub(super) fn combinations(matrix: &[(Assignment, Vec<Node>)]) -> Vec<Vec<Assignment>> {
    let mut out: Vec<Vec<Assignment>> = vec![Vec::new()];
    for (key, values) in matrix {
        let mut next = Vec::with_capacity(out.len() * values.len());
        for combo in &out {
            for value in values {
                let mut c: Vec<Assignment> = combo.iter().map(Assignment::duplicate).collect();
                c.push(Assignment { path: key.path.clone(), span: key.span, value: value.clone() });
                next.push(c);
            }
        }
        out = next;
    }
    out
}

impl Assignment {
    pub(super) fn duplicate(&self) -> Self {
        Self { path: self.path.clone(), span: self.span, value: self.value.clone() }
    }
}

/// Sets `params[path]` (a shared param) to `value`.
pub(super) fn set_param(params: &mut Vec<(Key, Node)>, path: &[String], value: Node) {
    let Some((first, rest)) = path.split_first() else {
        return;
    };
    match params.iter_mut().find(|(k, _)| &k.name == first) {
        Some((_, node)) => set_node(node, rest, value),
        None => {
            let span = value.span;
            let mut node = Node { value: Value::Null, span };
            set_node(&mut node, rest, value);
            params.push((Key { name: first.clone(), span }, node));
        }
    }
}

/// Sets the value at a path of map keys inside `node`, making maps on the way.
pub(super) fn set_node(node: &mut Node, path: &[String], value: Node) {
    let Some((first, rest)) = path.split_first() else {
        *node = value;
        return;
    };
    if !matches!(node.value, Value::Map(_)) {
        node.value = Value::Map(Vec::new());
    }
    let Value::Map(entries) = &mut node.value else {
        return;
    };
    if let Some((_, child)) = entries.iter_mut().find(|(k, _)| &k.name == first) {
        set_node(child, rest, value);
    } else {
        let span = value.span;
        let mut child = Node { value: Value::Null, span };
        set_node(&mut child, rest, value);
        entries.push((Key { name: first.clone(), span }, child));
    }
}

/// Moves every span of a node parsed from a `--set` value right by `offset` columns.
pub(super) fn shift(node: &mut Node, offset: u32) {
    node.span.column += offset;
    match &mut node.value {
        Value::Seq(items) => items.iter_mut().for_each(|n| shift(n, offset)),
        Value::Map(entries) => entries.iter_mut().for_each(|(k, n)| {
            k.span.column += offset;
            shift(n, offset);
        }),
        _ => {}
    }
}
