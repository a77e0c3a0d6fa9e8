//! Diagnostics: a message tied to a place in a source, rendered with a snippet and a hint. No IO.

use std::fmt::{self, Write as _};

/// Where a value came from: a line and column in one of the sources of a [`Sources`] table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Span {
    /// Index into [`Sources`] (0 is the experiment file).
    pub source: u16,
    /// 1-based line.
    pub line: u32,
    /// 1-based column, counted in characters.
    pub column: u32,
    /// Length in characters (at least 1 when rendered).
    pub len: u32,
}

/// The texts that spans point into: the experiment file, and one entry per `--set` argument.
#[derive(Clone, Debug, Default)]
pub struct Sources {
    entries: Vec<(String, String)>,
}

impl Sources {
    /// Adds a source with a display name and its text; returns its index.
    pub fn add(&mut self, name: impl Into<String>, text: impl Into<String>) -> u16 {
        self.entries.push((name.into(), text.into()));
        u16::try_from(self.entries.len() - 1).unwrap_or(u16::MAX)
    }

    /// Display name of a source (a path, or `--set` for an override).
    pub fn name(&self, source: u16) -> &str {
        self.entries.get(usize::from(source)).map_or("<unknown>", |e| e.0.as_str())
    }

    fn line(&self, span: Span) -> Option<&str> {
        let text = &self.entries.get(usize::from(span.source))?.1;
        text.lines().nth(span.line.checked_sub(1)? as usize)
    }
}

/// One problem found in an experiment, with its place and an optional fix.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Diagnostic {
    pub span: Option<Span>,
    pub message: String,
    pub hint: Option<String>,
}

/// Most characters of a message (or hint) shown; longer ones are clipped in the middle.
pub const MAX_MESSAGE_CHARS: usize = 400;
/// Most characters of a source line shown in a snippet, around the caret.
pub const MAX_SNIPPET_CHARS: usize = 100;

/// `text` if it has at most `max` characters, else its start and end around `…(N characters)…`, so that one
/// huge value (a 50 MB scalar, a 100 MB line) never floods a terminal, a run record or a report.
pub fn clip(text: &str, max: usize) -> String {
    let count = text.chars().count();
    if count <= max {
        return text.to_owned();
    }
    let keep = max.saturating_sub(24) / 2;
    let head: String = text.chars().take(keep).collect();
    let tail: String = text.chars().skip(count - keep).collect();
    format!("{head}…({} characters)…{tail}", count - 2 * keep)
}

/// The part of `line` around 1-based `column` that fits a screen, and the caret's column within it.
fn window(line: &str, column: usize, len: usize) -> (String, usize, usize) {
    let count = line.chars().count();
    if count <= MAX_SNIPPET_CHARS {
        return (line.to_owned(), column, len);
    }
    let start = column.saturating_sub(1).saturating_sub(MAX_SNIPPET_CHARS / 3).min(count);
    let end = (start + MAX_SNIPPET_CHARS).min(count);
    let mut shown: String = line.chars().skip(start).take(end - start).collect();
    let mut caret = column - start;
    if start > 0 {
        shown.insert(0, '…');
        caret += 1;
    }
    if end < count {
        shown.push('…');
    }
    let width = len.min(end.saturating_sub(column - 1).max(1));
    (shown, caret, width)
}

impl Diagnostic {
    pub fn new(span: Option<Span>, message: impl Into<String>) -> Self {
        Self { span, message: clip(&message.into(), MAX_MESSAGE_CHARS), hint: None }
    }

    #[must_use]
    pub fn with_hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(clip(&hint.into(), MAX_MESSAGE_CHARS));
        self
    }

    /// Renders `error: …`, the `--> file:line:col` line, a snippet with a caret, and the hint.
    pub fn render(&self, sources: &Sources) -> String {
        let mut out = format!("error: {}\n", self.message);
        if let Some(span) = self.span {
            let _ = writeln!(out, "  --> {}:{}:{}", sources.name(span.source), span.line, span.column);
            if let Some(line) = sources.line(span) {
                let number = span.line.to_string();
                let pad = " ".repeat(number.len());
                let (line, column, width) = window(line, span.column.max(1) as usize, span.len.max(1) as usize);
                let caret_pad = " ".repeat(column.saturating_sub(1));
                let _ = writeln!(out, "{pad} |");
                let _ = writeln!(out, "{number} | {line}");
                let _ = writeln!(out, "{pad} | {caret_pad}{}", "^".repeat(width));
            }
        }
        if let Some(hint) = &self.hint {
            let _ = writeln!(out, "  = hint: {hint}");
        }
        out
    }
}

/// Every problem of one experiment, reported together.
#[derive(Debug)]
pub struct Diagnostics {
    pub sources: Sources,
    pub items: Vec<Diagnostic>,
}

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for item in &self.items {
            writeln!(f, "{}", item.render(&self.sources))?;
        }
        let n = self.items.len();
        write!(f, "error: experiment is invalid: {n} problem{}", if n == 1 { "" } else { "s" })
    }
}

impl std::error::Error for Diagnostics {}

impl Diagnostics {
    /// The problems alone, without the closing "experiment is invalid" line (for files other than experiments).
    pub fn render_items(&self) -> String {
        self.items.iter().map(|i| i.render(&self.sources)).collect::<String>().trim_end().to_owned()
    }
}

/// The closest candidate to `word` by edit distance, if it is close enough to be a likely typo.
pub fn nearest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    if word.len() > 200 {
        return None; // No name is that long; comparing would only cost time.
    }
    let limit = (word.chars().count() / 3).max(2);
    // Levenshtein distance over characters (strsim).
    candidates.into_iter().map(|c| (strsim::levenshtein(word, c), c)).filter(|(d, _)| *d <= limit).min().map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_snippet_with_caret_and_hint() {
        let mut sources = Sources::default();
        let s = sources.add("exp.yaml", "a: 1\nkind: algn\n");
        let d = Diagnostic::new(Some(Span { source: s, line: 2, column: 7, len: 4 }), "unknown stage kind `algn`")
            .with_hint("did you mean `align`?");
        assert_eq!(
            d.render(&sources),
            "error: unknown stage kind `algn`\n  --> exp.yaml:2:7\n  |\n2 | kind: algn\n  |       ^^^^\n  = hint: did you mean `align`?\n"
        );
    }

    #[test]
    fn long_lines_and_messages_are_clipped_to_a_screen() {
        let mut sources = Sources::default();
        let line = format!("stages: {{ {}: 1 }}", "x".repeat(5_000_000));
        let s = sources.add("exp.yaml", line.clone());
        let d = Diagnostic::new(Some(Span { source: s, line: 1, column: 4_000_000, len: 1_000_000 }), line.clone())
            .with_hint(line);
        let text = d.render(&sources);
        assert!(text.len() < 2_000, "{} bytes", text.len());
        assert!(text.contains("characters)…"), "{text}");
        let snippet: Vec<&str> = text.lines().filter(|l| l.starts_with("1 | ")).collect();
        assert_eq!(snippet.len(), 1);
        let caret = text.lines().find(|l| l.contains('^')).unwrap();
        assert!(caret.chars().count() <= MAX_SNIPPET_CHARS + 10, "{caret}");
        // A short line is shown whole, as before.
        assert_eq!(window("kind: algn", 7, 4), ("kind: algn".to_owned(), 7, 4));
        assert_eq!(clip("ab", 1000), "ab");
        assert_eq!(clip(&"é".repeat(2000), 100).chars().count(), 38 * 2 + "…(1924 characters)…".chars().count());
    }

    #[test]
    fn nearest_finds_typos_only() {
        let names = ["align", "load_demos", "gmm"];
        assert_eq!(nearest("algin", names), Some("align"));
        assert_eq!(nearest("load_demo", names), Some("load_demos"));
        assert_eq!(nearest("banana", names), None);
    }
}
