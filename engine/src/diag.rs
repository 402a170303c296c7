//! Diagnostics: errors in pipeline files with file, line, column, a source excerpt and a
//! one-line hint, rendered the same way everywhere.

use std::fmt;
use std::path::{Path, PathBuf};

/// A byte range in a pipeline file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Span {
    /// First byte.
    pub start: usize,
    /// One past the last byte.
    pub end: usize,
}

impl Span {
    /// A span from a byte range.
    pub fn new(start: usize, end: usize) -> Span {
        Span { start, end }
    }
}

impl From<std::ops::Range<usize>> for Span {
    fn from(r: std::ops::Range<usize>) -> Span {
        Span::new(r.start, r.end)
    }
}

/// The text of a pipeline file, with a line index for turning spans into positions.
///
/// Files the pipeline includes (`[pipeline] include`) are appended as parts: their spans
/// are shifted past this file's text, so one span type addresses every file and a
/// diagnostic names the file its span falls in.
#[derive(Clone, Debug)]
pub struct Source {
    /// The file (as given by the user).
    pub path: PathBuf,
    /// Its content.
    pub text: String,
    line_starts: Vec<usize>,
    /// Included files, each with the offset its spans are shifted by, in ascending order.
    parts: Vec<(usize, Source)>,
}

impl Source {
    /// Indexes `text` read from `path`.
    pub fn new(path: impl Into<PathBuf>, text: String) -> Source {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Source {
            path: path.into(),
            text,
            line_starts,
            parts: Vec::new(),
        }
    }

    /// Appends an included file; returns the offset its spans must be shifted by.
    pub fn include(&mut self, part: Source) -> usize {
        let offset = self.end();
        self.parts.push((offset, part));
        offset
    }

    /// One past the last byte any span of this source (with its parts) can address.
    fn end(&self) -> usize {
        match self.parts.last() {
            Some((o, p)) => o + p.text.len() + 1,
            None => self.text.len() + 1,
        }
    }

    /// The texts of this file and of the files it includes, in order (what a pipeline's
    /// hash covers).
    pub fn texts(&self) -> impl Iterator<Item = (&Path, &str)> {
        std::iter::once((self.path.as_path(), self.text.as_str())).chain(
            self.parts
                .iter()
                .map(|(_, p)| (p.path.as_path(), p.text.as_str())),
        )
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn position(&self, offset: usize) -> (usize, usize) {
        let mut offset = offset.min(self.text.len());
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let line = self.line_starts.partition_point(|&s| s <= offset).max(1) - 1;
        let start = self.line_starts[line];
        let col = self.text[start..offset].chars().count() + 1;
        (line + 1, col)
    }

    /// A diagnostic pointing at `span`.
    pub fn error(&self, span: Span, message: impl Into<String>) -> Diagnostic {
        if let Some((offset, part)) = self.parts.iter().rev().find(|(o, _)| span.start >= *o) {
            let local = Span::new(span.start - offset, span.end.saturating_sub(*offset));
            return part.error(local, message);
        }
        let (line, col) = self.position(span.start);
        let line_text = self
            .text
            .lines()
            .nth(line - 1)
            .unwrap_or_default()
            .to_string();
        // A parser's span may end (or even start) inside a multi-byte character: widen
        // it to whole characters before slicing.
        let mut start = span.start.min(self.text.len());
        while !self.text.is_char_boundary(start) {
            start -= 1;
        }
        let mut end = span.end.max(start + 1).min(self.text.len());
        while !self.text.is_char_boundary(end) {
            end += 1;
        }
        let width = if end > start {
            self.text[start..end]
                .lines()
                .next()
                .unwrap_or_default()
                .chars()
                .count()
                .max(1)
        } else {
            1
        };
        Diagnostic {
            file: self.path.clone(),
            line,
            col,
            message: message.into(),
            hint: None,
            excerpt: Some(Excerpt {
                text: line_text,
                col,
                width,
            }),
        }
    }
}

/// The source line shown under a diagnostic.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Excerpt {
    /// The line.
    pub text: String,
    /// 1-based column where the marker starts.
    pub col: usize,
    /// Marker width in characters.
    pub width: usize,
}

/// One error in a pipeline (or in a value given on the command line).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Diagnostic {
    /// The file the error is in (`<command line>` for `--set`).
    pub file: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub col: usize,
    /// What is wrong.
    pub message: String,
    /// How to fix it, in one line.
    pub hint: Option<String>,
    /// The offending line.
    pub excerpt: Option<Excerpt>,
}

impl Diagnostic {
    /// A diagnostic without a source position inside a file (e.g. a missing file).
    pub fn at_file(file: &Path, message: impl Into<String>) -> Diagnostic {
        Diagnostic {
            file: file.to_path_buf(),
            line: 0,
            col: 0,
            message: message.into(),
            hint: None,
            excerpt: None,
        }
    }

    /// Adds a hint.
    pub fn with_hint(mut self, hint: impl Into<String>) -> Diagnostic {
        self.hint = Some(hint.into());
        self
    }

    /// Adds a hint if there is one.
    pub fn with_hint_opt(mut self, hint: Option<String>) -> Diagnostic {
        if hint.is_some() {
            self.hint = hint;
        }
        self
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "error: {}", self.message)?;
        if self.line > 0 {
            writeln!(
                f,
                "  --> {}:{}:{}",
                self.file.display(),
                self.line,
                self.col
            )?;
        } else {
            writeln!(f, "  --> {}", self.file.display())?;
        }
        if let Some(ex) = &self.excerpt {
            let num = self.line.to_string();
            let pad = " ".repeat(num.len());
            writeln!(f, "{pad} |")?;
            writeln!(f, "{num} | {}", ex.text)?;
            writeln!(
                f,
                "{pad} | {}{}",
                " ".repeat(ex.col.saturating_sub(1)),
                "^".repeat(ex.width)
            )?;
        }
        if let Some(h) = &self.hint {
            let pad = " ".repeat(self.line.max(1).to_string().len());
            writeln!(f, "{pad} = hint: {h}")?;
        }
        Ok(())
    }
}

/// Suggests the closest candidate to `word` ("did you mean ...?"), if one is close.
pub fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    let mut best: Option<(f64, &str)> = None;
    for c in candidates {
        let score = strsim::jaro_winkler(word, c);
        if score > 0.75 && best.is_none_or(|(s, _)| score > s) {
            best = Some((score, c));
        }
    }
    best.map(|(_, c)| format!("did you mean `{c}`?"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_are_one_based_and_count_characters() {
        let s = Source::new("p.toml", "a = 1\nbé = \"x\"\n".to_string());
        assert_eq!(s.position(0), (1, 1));
        assert_eq!(s.position(6), (2, 1));
        let off = s.text.find('=').unwrap();
        assert_eq!(
            s.position(s.text[off + 1..].find('=').unwrap() + off + 1),
            (2, 4)
        );
    }

    #[test]
    fn rendering_shows_line_marker_and_hint() {
        let s = Source::new("p.toml", "[nodes.a]\nkind = \"exce\"\n".to_string());
        let start = s.text.find("\"exce\"").unwrap();
        let d = s
            .error(Span::new(start, start + 6), "unknown kind `exce`")
            .with_hint("did you mean `exec`?");
        let out = d.to_string();
        assert!(out.contains("--> p.toml:2:8"), "{out}");
        assert!(out.contains("2 | kind = \"exce\""), "{out}");
        assert!(out.contains("  |        ^^^^^^"), "{out}");
        assert!(out.contains("  = hint: did you mean `exec`?"), "{out}");
    }

    #[test]
    fn spans_inside_a_multibyte_character_are_widened_not_a_panic() {
        // Found by fuzzing the loader: TOML's parser reported a span ending inside `§`.
        let s = Source::new("p.toml", "# §2\nx = \"é\"\n".to_string());
        let inside = s.text.find('§').unwrap() + 1;
        let out = s.error(Span::new(inside - 1, inside), "bad").to_string();
        assert!(out.contains("--> p.toml:1:3"), "{out}");
        let out = s.error(Span::new(inside, inside + 1), "bad").to_string();
        assert!(out.contains("--> p.toml:1:3"), "{out}");
        assert_eq!(s.position(inside), (1, 3));
    }

    #[test]
    fn suggestions() {
        assert_eq!(
            did_you_mean("exce", ["exec", "files"]).as_deref(),
            Some("did you mean `exec`?")
        );
        assert_eq!(did_you_mean("zzzz", ["exec", "files"]), None);
    }
}
