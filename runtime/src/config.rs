//! Loading TOML configuration with errors that name the file, the line and the key.
//!
//! [`load`] / [`parse`] deserialize a `#[serde(deny_unknown_fields)]` schema and keep the
//! [`Source`] text, so that later semantic checks can report at the offending key with
//! [`Source::error`]. Line numbers come from a small structural scanner of the TOML text
//! (table headers, arrays of tables, `key = value` lines, dotted and inline keys); it is best
//! effort and never fails, it only returns `None` for keys it cannot find.
//!
//! Before any parsing, the nesting of arrays and inline tables is checked against
//! [`MAX_NESTING`] (a recursive parser would overflow the stack on a file nested 20 000 deep).

use std::collections::HashMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// The text of a configuration file and where it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Source {
    /// The path the text was read from (or named after, for [`parse`]).
    pub path: PathBuf,
    /// The whole file.
    pub text: String,
}

/// A configuration error located in a file, and where known at a line and a key.
///
/// Displays as ``<file>:<line>: key `<key>`: <message>``, omitting the parts that are `None`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// The offending file.
    pub file: PathBuf,
    /// 1-based line, where known.
    pub line: Option<usize>,
    /// The offending key: a bare key for syntax/schema errors (`bb`), the dotted path given to
    /// [`Source::error`] for semantic ones (`modes[2].b`).
    pub key: Option<String>,
    /// What is wrong and, where possible, the fix.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": key `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

/// Reads and deserializes the TOML file at `path`.
///
/// A missing or unreadable file gives an error naming the file; a syntax or schema error gives
/// the line and, where the message or the position names one, the key.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<(T, Source), ConfigError> {
    if let Ok(m) = std::fs::metadata(path) {
        if m.len() > MAX_FILE_BYTES {
            return Err(ConfigError {
                file: path.to_path_buf(),
                line: None,
                key: None,
                message: format!(
                    "{} bytes; a configuration file may have at most {MAX_FILE_BYTES}",
                    m.len()
                ),
            });
        }
    }
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        message: format!("cannot read the file: {e}"),
    })?;
    parse(path, &text)
}

/// Deserializes `text` as if read from `path` (for tests and embedded defaults).
pub fn parse<T: DeserializeOwned>(path: &Path, text: &str) -> Result<(T, Source), ConfigError> {
    if let Err((line, key, depth)) = check_nesting(text) {
        return Err(ConfigError {
            file: path.to_path_buf(),
            line: Some(line),
            key,
            message: format!(
                "arrays and inline tables nested {depth} deep; at most {MAX_NESTING} levels are accepted"
            ),
        });
    }
    let source = Source {
        path: path.to_path_buf(),
        text: text.to_owned(),
    };
    match toml::from_str::<T>(text) {
        Ok(value) => Ok((value, source)),
        Err(e) => Err(source.toml_error(&e)),
    }
}

impl Source {
    /// Error for a semantic check on a key, located at the key's line.
    ///
    /// `key` is a dotted path: `"nominal.k"`, `"fault.b"`, `"modes[2].b"` (the index counts
    /// `[[modes]]` entries or inline array elements, 0-based). A key absent from the text
    /// (e.g. an optional key left out) is located at its nearest present ancestor.
    pub fn error(&self, key: &str, message: impl Into<String>) -> ConfigError {
        let path = parse_key_path(key);
        let line = (0..=path.len())
            .rev()
            .find_map(|n| Scanner::find_line(&self.text, &path[..n]).filter(|_| n > 0));
        ConfigError {
            file: self.path.clone(),
            line,
            key: Some(key.to_owned()),
            message: message.into(),
        }
    }

    /// 1-based line where `key` (a dotted path, see [`Source::error`]) is defined, if found.
    pub fn line_of(&self, key: &str) -> Option<usize> {
        let path = parse_key_path(key);
        if path.is_empty() {
            return None;
        }
        Scanner::find_line(&self.text, &path)
    }

    /// `relative` resolved against the directory of this file (absolute paths are kept).
    pub fn resolve(&self, relative: &str) -> PathBuf {
        let rel = Path::new(relative);
        match self.path.parent() {
            Some(dir) if !rel.is_absolute() => dir.join(rel),
            _ => rel.to_path_buf(),
        }
    }

    fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        let message = e.message().lines().next().unwrap_or("").trim().to_owned();
        let span = e.span();
        let mut line = span.as_ref().map(|s| line_at(&self.text, s.start));
        let key = match (key_in_message(&message), &span) {
            (Some(k), Some(s)) if !message.starts_with("missing") => {
                // The span may be the table's header: point at the key's own line in that table.
                line = Scanner::child_line(&self.text, s.start, &k).or(line);
                Some(k)
            }
            (Some(k), _) => Some(k),
            (None, s) => s
                .as_ref()
                .and_then(|s| Scanner::key_at(&self.text, s.start)),
        };
        ConfigError {
            file: self.path.clone(),
            line,
            key,
            message,
        }
    }
}

/// The largest configuration file read (the shipped ones are a few kB).
pub const MAX_FILE_BYTES: u64 = 4 << 20;

/// The deepest nesting of arrays and inline tables a configuration file may have.
pub const MAX_NESTING: usize = 32;

/// Checks the nesting depth of `[`/`{` in values without recursion (strings and comments
/// skipped; a `[table]` header line counts as nothing). On excess: the line, the key of the
/// line's `key = ...` if any, and the depth reached.
fn check_nesting(text: &str) -> Result<(), (usize, Option<String>, usize)> {
    let b = text.as_bytes();
    let (mut i, mut line, mut depth) = (0usize, 1usize, 0usize);
    let mut line_start = 0usize;
    let mut key_line = (1usize, 0usize);
    while i < b.len() {
        let c = b[i];
        match c {
            b'\n' => {
                line += 1;
                line_start = i + 1;
                if depth == 0 {
                    key_line = (line, line_start);
                }
            }
            b'#' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'"' | b'\'' => {
                let triple = b[i..].starts_with(&[c, c, c]);
                i += if triple { 3 } else { 1 };
                while i < b.len() {
                    if b[i] == b'\\' && c == b'"' {
                        i += 2;
                        continue;
                    }
                    if b[i] == b'\n' {
                        line += 1;
                        if !triple {
                            break;
                        }
                    }
                    if triple && b[i..].starts_with(&[c, c, c]) {
                        i += 3;
                        break;
                    }
                    if !triple && b[i] == c {
                        i += 1;
                        break;
                    }
                    i += 1;
                }
                continue;
            }
            b'[' | b'{' => {
                let header = depth == 0
                    && c == b'['
                    && b[line_start..i].iter().all(|x| x.is_ascii_whitespace());
                if header {
                    // `[table]` / `[[array]]`: skip to the end of the line.
                    while i < b.len() && b[i] != b'\n' {
                        i += 1;
                    }
                    continue;
                }
                depth += 1;
                if depth > MAX_NESTING {
                    let (kl, ks) = key_line;
                    let head = &text[ks..text[ks..].find('=').map_or(ks, |e| ks + e)];
                    let key = head.trim();
                    let key = (!key.is_empty() && !key.contains(['[', '{', '\n']))
                        .then(|| key.trim_matches('"').to_owned());
                    return Err((kl, key, depth));
                }
            }
            b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
        i += 1;
    }
    Ok(())
}

/// 1-based line of byte `offset`.
fn line_at(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    1 + text.as_bytes()[..end]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
}

/// The backticked key of messages such as "unknown field `bb`, expected ...".
fn key_in_message(message: &str) -> Option<String> {
    const NAMING: [&str; 5] = [
        "unknown field",
        "missing field",
        "duplicate field",
        "duplicate key",
        "unknown variant",
    ];
    // "unknown variant `x`" names a value, not a key: let the position find the key.
    let prefix = NAMING[..4].iter().find(|p| message.starts_with(**p))?;
    let rest = &message[prefix.len()..];
    let start = rest.find('`')? + 1;
    let len = rest[start..].find('`')?;
    Some(rest[start..start + len].to_owned())
}

/// One step of a dotted key path.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Seg {
    Key(String),
    Index(usize),
}

/// Parses `a.b[2].c` (quoted segments allowed: `a."x.y"`) into segments.
fn parse_key_path(key: &str) -> Vec<Seg> {
    let mut out = Vec::new();
    let mut chars = key.chars().peekable();
    let mut cur = String::new();
    let mut have = false;
    while let Some(c) = chars.next() {
        match c {
            '"' | '\'' => {
                for q in chars.by_ref() {
                    if q == c {
                        break;
                    }
                    cur.push(q);
                }
                have = true;
            }
            '.' => {
                if have {
                    out.push(Seg::Key(std::mem::take(&mut cur)));
                }
                have = false;
            }
            '[' => {
                if have {
                    out.push(Seg::Key(std::mem::take(&mut cur)));
                    have = false;
                }
                let mut digits = String::new();
                for d in chars.by_ref() {
                    if d == ']' {
                        break;
                    }
                    digits.push(d);
                }
                if let Ok(i) = digits.trim().parse() {
                    out.push(Seg::Index(i));
                }
            }
            c if c.is_whitespace() => {}
            c => {
                cur.push(c);
                have = true;
            }
        }
    }
    if have {
        out.push(Seg::Key(cur));
    }
    out
}

/// A key or array element found in the text: its path, the line of its key (or of the element)
/// and the byte range of its value.
struct Entry {
    path: Vec<Seg>,
    line: usize,
    value: Range<usize>,
}

/// Structural TOML scanner: finds where keys and array elements are, skips everything else.
struct Scanner<'a> {
    b: &'a [u8],
    pos: usize,
    line: usize,
    entries: Vec<Entry>,
    arrays: HashMap<Vec<Seg>, usize>,
}

impl<'a> Scanner<'a> {
    fn scan(text: &'a str) -> Vec<Entry> {
        let mut s = Scanner {
            b: text.as_bytes(),
            pos: 0,
            line: 1,
            entries: Vec::new(),
            arrays: HashMap::new(),
        };
        s.document();
        s.entries
    }

    fn find_line(text: &'a str, path: &[Seg]) -> Option<usize> {
        Self::scan(text)
            .into_iter()
            .find(|e| e.path == path)
            .map(|e| e.line)
    }

    /// Line of `key` directly inside the innermost table whose header or value covers `offset`.
    fn child_line(text: &'a str, offset: usize, key: &str) -> Option<usize> {
        let entries = Self::scan(text);
        let table = Self::innermost(&entries, offset)?;
        let mut path = table.path.clone();
        path.push(Seg::Key(key.to_owned()));
        entries.iter().find(|e| e.path == path).map(|e| e.line)
    }

    fn innermost(entries: &[Entry], offset: usize) -> Option<&Entry> {
        entries
            .iter()
            .filter(|e| e.value.start <= offset && offset < e.value.end.max(e.value.start + 1))
            .min_by_key(|e| e.value.end - e.value.start)
    }

    /// The last key segment of the innermost entry whose value covers `offset`.
    fn key_at(text: &'a str, offset: usize) -> Option<String> {
        let entries = Self::scan(text);
        Self::innermost(&entries, offset).and_then(|e| {
            e.path.iter().rev().find_map(|s| match s {
                Seg::Key(k) => Some(k.clone()),
                Seg::Index(_) => None,
            })
        })
    }

    fn peek(&self) -> Option<u8> {
        self.b.get(self.pos).copied()
    }

    fn starts_with(&self, s: &[u8]) -> bool {
        self.b[self.pos..].starts_with(s)
    }

    fn bump(&mut self) {
        match self.peek() {
            Some(b'\n') => self.line += 1,
            None => return,
            _ => {}
        }
        self.pos += 1;
    }

    /// Skips spaces and tabs, and with `newlines` also line breaks and comments.
    fn skip_ws(&mut self, newlines: bool) {
        while let Some(c) = self.peek() {
            match c {
                b' ' | b'\t' | b'\r' => self.bump(),
                b'\n' if newlines => self.bump(),
                b'#' if newlines => self.skip_line(),
                _ => break,
            }
        }
    }

    fn skip_line(&mut self) {
        while let Some(c) = self.peek() {
            if c == b'\n' {
                break;
            }
            self.bump();
        }
    }

    fn document(&mut self) {
        let mut table: Vec<Seg> = Vec::new();
        loop {
            self.skip_ws(true);
            let Some(c) = self.peek() else { break };
            let start = self.pos;
            if c == b'[' {
                self.header(&mut table);
            } else {
                self.key_value(&table);
            }
            if self.pos == start {
                self.skip_line(); // unparseable: move on
            }
        }
    }

    fn header(&mut self, table: &mut Vec<Seg>) {
        let line = self.line;
        let start = self.pos;
        let array = self.starts_with(b"[[");
        self.bump();
        if array {
            self.bump();
        }
        self.skip_ws(false);
        let keys = self.dotted_key();
        let mut path = Vec::new();
        for k in keys {
            path.push(Seg::Key(k));
            if let Some(&n) = self.arrays.get(&path) {
                path.push(Seg::Index(n.saturating_sub(1)));
            }
        }
        for n in 1..path.len() {
            if !matches!(path[n], Seg::Index(_)) {
                self.implicit(&path[..n], line);
            }
        }
        if array {
            // The last segment names the array itself: drop a resolved index, append a new one.
            if matches!(path.last(), Some(Seg::Index(_))) {
                path.pop();
            }
            self.implicit(&path, line);
            let n = self.arrays.entry(path.clone()).or_insert(0);
            path.push(Seg::Index(*n));
            *n += 1;
        }
        self.skip_line();
        self.entries.push(Entry {
            path: path.clone(),
            line,
            value: start..self.pos,
        });
        *table = path;
    }

    /// Records an implicitly defined table at `line` unless it is already known.
    fn implicit(&mut self, path: &[Seg], line: usize) {
        if !self.entries.iter().any(|e| e.path == path) {
            let at = self.pos;
            self.entries.push(Entry {
                path: path.to_vec(),
                line,
                value: at..at,
            });
        }
    }

    fn key_value(&mut self, table: &[Seg]) {
        let line = self.line;
        let keys = self.dotted_key();
        if keys.is_empty() {
            return;
        }
        self.skip_ws(false);
        if self.peek() != Some(b'=') {
            return;
        }
        self.bump();
        self.skip_ws(false);
        let mut path = table.to_vec();
        for k in keys {
            // Implicit tables of a dotted key (`a.b` in `a.b.c = 1`) are found at its line.
            if path.len() > table.len() {
                self.implicit(&path, line);
            }
            path.push(Seg::Key(k));
        }
        self.value(path, line);
        self.skip_ws(false);
        if self.peek() == Some(b'#') {
            self.skip_line();
        }
    }

    /// `a . "b" . c` up to (not including) `=`, `]` or anything else.
    fn dotted_key(&mut self) -> Vec<String> {
        let mut keys = Vec::new();
        loop {
            self.skip_ws(false);
            match self.peek() {
                Some(q @ (b'"' | b'\'')) => {
                    self.bump();
                    let s = self.pos;
                    while let Some(c) = self.peek() {
                        if c == q || c == b'\n' {
                            break;
                        }
                        if c == b'\\' && q == b'"' {
                            self.bump();
                        }
                        self.bump();
                    }
                    keys.push(String::from_utf8_lossy(&self.b[s..self.pos]).into_owned());
                    self.bump();
                }
                Some(c) if c.is_ascii_alphanumeric() || c == b'_' || c == b'-' => {
                    let s = self.pos;
                    while matches!(self.peek(), Some(c) if c.is_ascii_alphanumeric() || c == b'_' || c == b'-')
                    {
                        self.bump();
                    }
                    keys.push(String::from_utf8_lossy(&self.b[s..self.pos]).into_owned());
                }
                _ => break,
            }
            self.skip_ws(false);
            if self.peek() == Some(b'.') {
                self.bump();
            } else {
                break;
            }
        }
        keys
    }

    /// Records `path` at `line` and skips its value, descending into inline tables and arrays.
    fn value(&mut self, path: Vec<Seg>, line: usize) {
        let start = self.pos;
        let index = self.entries.len();
        self.entries.push(Entry {
            path: path.clone(),
            line,
            value: start..start,
        });
        match self.peek() {
            Some(b'{') => {
                self.bump();
                loop {
                    self.skip_ws(true); // TOML 1.1 allows newlines in inline tables
                    match self.peek() {
                        Some(b'}') => {
                            self.bump();
                            break;
                        }
                        Some(b',') => self.bump(),
                        None => break,
                        _ => {
                            let before = self.pos;
                            self.key_value(&path);
                            if self.pos == before {
                                break;
                            }
                        }
                    }
                }
            }
            Some(b'[') => {
                self.bump();
                let mut i = 0;
                loop {
                    self.skip_ws(true);
                    match self.peek() {
                        Some(b']') => {
                            self.bump();
                            break;
                        }
                        Some(b',') => self.bump(),
                        None => break,
                        _ => {
                            let before = self.pos;
                            let mut p = path.clone();
                            p.push(Seg::Index(i));
                            i += 1;
                            let l = self.line;
                            self.value(p, l);
                            if self.pos == before {
                                break;
                            }
                        }
                    }
                }
            }
            Some(q @ (b'"' | b'\'')) => self.string(q),
            _ => {
                while let Some(c) = self.peek() {
                    if matches!(c, b',' | b']' | b'}' | b'\n' | b'#') {
                        break;
                    }
                    self.bump();
                }
            }
        }
        let mut end = self.pos;
        while end > start && self.b[end - 1].is_ascii_whitespace() {
            end -= 1;
        }
        self.entries[index].value = start..end;
    }

    fn string(&mut self, q: u8) {
        let triple = [q, q, q];
        if self.starts_with(&triple) {
            (0..3).for_each(|_| self.bump());
            while self.peek().is_some() && !self.starts_with(&triple) {
                if q == b'"' && self.peek() == Some(b'\\') {
                    self.bump();
                }
                self.bump();
            }
            (0..3).for_each(|_| self.bump());
            // Up to two more quotes may close a multi-line string (`""""` ends with a quote).
            while self.peek() == Some(q) {
                self.bump();
            }
            return;
        }
        self.bump();
        while let Some(c) = self.peek() {
            if c == b'\n' {
                return;
            }
            self.bump();
            if c == q {
                return;
            }
            if c == b'\\' && q == b'"' {
                self.bump();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        a: f64,
        #[serde(default)]
        bb: Option<f64>,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Doc {
        name: String,
        inner: Inner,
        #[serde(default)]
        modes: Vec<Inner>,
    }

    const GOOD: &str = "\
# a comment
name = \"x\"

[inner]
a = 1.0
bb = 2.0

[[modes]]
a = 1.0

[[modes]]
a = 2.0   # second
bb = 3.0
";

    fn p() -> &'static Path {
        Path::new("dir/doc.toml")
    }

    #[test]
    fn good_file_parses() {
        let (doc, src): (Doc, _) = parse(p(), GOOD).unwrap();
        assert_eq!(doc.modes.len(), 2);
        assert_eq!(src.path, p());
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let text = GOOD.replace("bb = 2.0", "bc = 2.0");
        let err = parse::<Doc>(p(), &text).unwrap_err();
        assert_eq!(err.key.as_deref(), Some("bc"), "{err}");
        assert_eq!(err.line, Some(6), "{err}");
        assert!(err.message.starts_with("unknown field `bc`"), "{err}");
        assert!(!err.message.contains('\n'));
    }

    #[test]
    fn unknown_key_in_array_of_tables() {
        let text = GOOD.replace("bb = 3.0", "zz = 3.0");
        let err = parse::<Doc>(p(), &text).unwrap_err();
        assert_eq!(err.key.as_deref(), Some("zz"), "{err}");
        assert_eq!(err.line, Some(13), "{err}");
    }

    #[test]
    fn wrong_type_names_key_and_line() {
        let text = GOOD.replace("a = 2.0   # second", "a = \"two\"   # second");
        let err = parse::<Doc>(p(), &text).unwrap_err();
        assert_eq!(err.key.as_deref(), Some("a"), "{err}");
        assert_eq!(err.line, Some(12), "{err}");
        assert!(err.message.contains("invalid type"), "{err}");
        let text = GOOD.replace("name = \"x\"", "name = 3");
        let err = parse::<Doc>(p(), &text).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("name"), Some(2)),
            "{err}"
        );
    }

    #[derive(Debug, Deserialize)]
    #[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
    #[allow(dead_code)]
    enum Tagged {
        Gain { gain: f64 },
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct WithTagged {
        t: Tagged,
    }

    #[test]
    fn unknown_key_in_a_tagged_table_points_at_the_key() {
        // serde reports this one with a span over the whole table.
        let text = "[t]\nkind = \"gain\"\ngain = 1.0\nextra = 2\n";
        let err = parse::<WithTagged>(p(), text).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("extra"), Some(4)),
            "{err}"
        );
        let text = "t = { kind = \"gain\", gain = 1.0,\n  extra = 2 }\n";
        let err = parse::<WithTagged>(p(), text).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("extra"), Some(2)),
            "{err}"
        );
    }

    #[test]
    fn missing_key_names_key() {
        let text = GOOD.replace("a = 1.0\nbb = 2.0", "bb = 2.0");
        let err = parse::<Doc>(p(), &text).unwrap_err();
        assert_eq!(err.key.as_deref(), Some("a"), "{err}");
        assert!(err.line.is_some(), "{err}");
    }

    #[test]
    fn syntax_error_has_line() {
        let text = GOOD.replace("bb = 3.0", "bb = = 3.0");
        let err = parse::<Doc>(p(), &text).unwrap_err();
        assert_eq!(err.line, Some(13), "{err}");
    }

    #[test]
    fn deep_nesting_is_refused_before_parsing() {
        for open in ["[", "{ a = "] {
            let text = format!("name = \"x\"\ndeep = {}1\n", open.repeat(100_000));
            let err = parse::<Doc>(p(), &text).unwrap_err();
            assert_eq!(err.line, Some(2), "{err}");
            assert_eq!(err.key.as_deref(), Some("deep"), "{err}");
            assert!(err.message.contains("nested"), "{err}");
        }
        // Within the limit, and brackets in strings and comments, are not nesting.
        let text = format!(
            "name = \"{}\"\n# {}\n[inner]\na = 1.0\nbb = {}2.0{}\n",
            "[".repeat(100),
            "{".repeat(100),
            "[".repeat(0),
            ""
        );
        parse::<Doc>(p(), &text).unwrap();
        let ok = format!(
            "x = {}1{}\n",
            "[".repeat(MAX_NESTING),
            "]".repeat(MAX_NESTING)
        );
        assert!(check_nesting(&ok).is_ok());
        let bad = format!(
            "x = {}1{}\n",
            "[".repeat(MAX_NESTING + 1),
            "]".repeat(MAX_NESTING + 1)
        );
        assert!(check_nesting(&bad).is_err());
    }

    #[test]
    fn missing_file_names_file() {
        let path = Path::new("/nonexistent/dir/nothing.toml");
        let err = load::<Doc>(path).unwrap_err();
        assert_eq!(err.file, path);
        assert_eq!(err.line, None);
        let shown = err.to_string();
        assert!(
            shown.starts_with("/nonexistent/dir/nothing.toml: cannot read"),
            "{shown}"
        );
    }

    #[test]
    fn display_omits_absent_parts() {
        let mut e = ConfigError {
            file: "f.toml".into(),
            line: Some(3),
            key: Some("a.b".into()),
            message: "bad".into(),
        };
        assert_eq!(e.to_string(), "f.toml:3: key `a.b`: bad");
        e.line = None;
        assert_eq!(e.to_string(), "f.toml: key `a.b`: bad");
        e.key = None;
        assert_eq!(e.to_string(), "f.toml: bad");
        e.line = Some(7);
        assert_eq!(e.to_string(), "f.toml:7: bad");
    }

    #[test]
    fn line_of_tables_and_arrays_of_tables() {
        let (_, src): (Doc, _) = parse(p(), GOOD).unwrap();
        assert_eq!(src.line_of("name"), Some(2));
        assert_eq!(src.line_of("inner"), Some(4));
        assert_eq!(src.line_of("inner.a"), Some(5));
        assert_eq!(src.line_of("inner.bb"), Some(6));
        assert_eq!(src.line_of("modes"), Some(8));
        assert_eq!(src.line_of("modes[0]"), Some(8));
        assert_eq!(src.line_of("modes[0].a"), Some(9));
        assert_eq!(src.line_of("modes[1]"), Some(11));
        assert_eq!(src.line_of("modes[1].a"), Some(12));
        assert_eq!(src.line_of("modes[1].bb"), Some(13));
        assert_eq!(src.line_of("modes[0].bb"), None);
        assert_eq!(src.line_of("modes[2]"), None);
        assert_eq!(src.line_of("nothing"), None);
        assert_eq!(src.line_of(""), None);
    }

    #[test]
    fn line_of_nested_dotted_inline_and_multiline() {
        let text = "\
a.b.c = 1
[x.y]
z = { p = 1, q = { r = 2 } }
arr = [
  [1, 2],   # not a header
  \"[fake]\",
]
s = \"\"\"
[not.a.header]
k = 1
\"\"\"
w = 5
[[x.list]]
v = 1
[[x.list]]
v = 2
[x.list.sub]
deep = 3
inl = [ { n = 1 },
        { n = 2 } ]
";
        let src = Source {
            path: "t.toml".into(),
            text: text.into(),
        };
        assert_eq!(src.line_of("a.b.c"), Some(1));
        assert_eq!(src.line_of("a.b"), Some(1));
        assert_eq!(src.line_of("x.y"), Some(2));
        assert_eq!(src.line_of("x.y.z.q.r"), Some(3));
        assert_eq!(src.line_of("x.y.arr[0]"), Some(5));
        assert_eq!(src.line_of("x.y.arr[1]"), Some(6));
        assert_eq!(src.line_of("x.y.w"), Some(12));
        assert_eq!(src.line_of("not.a.header"), None);
        assert_eq!(src.line_of("x.y.k"), None);
        assert_eq!(src.line_of("x.list[0].v"), Some(14));
        assert_eq!(src.line_of("x.list[1].v"), Some(16));
        assert_eq!(src.line_of("x.list[1].sub.deep"), Some(18));
        assert_eq!(src.line_of("x.list[1].sub.inl[1].n"), Some(20));
    }

    #[test]
    fn error_locates_key_or_nearest_ancestor() {
        let (_, src): (Doc, _) = parse(p(), GOOD).unwrap();
        let e = src.error("modes[1].bb", "too big");
        assert_eq!(e.to_string(), "dir/doc.toml:13: key `modes[1].bb`: too big");
        // modes[0] has no `bb`: the error points at its table header.
        let e = src.error("modes[0].bb", "required here");
        assert_eq!(e.line, Some(8));
        assert_eq!(src.error("absent", "x").line, None);
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn scanner_never_panics(text in "[\\[\\]{}=,.#\"' a-c0-9\n]{0,80}") {
                let src = Source { path: "f.toml".into(), text };
                let _ = src.line_of("a.b[0].c");
                let _ = src.error("a[1]", "x");
                let _ = parse::<Doc>(Path::new("f.toml"), &src.text);
            }

            #[test]
            fn line_of_finds_every_generated_key(
                keys in proptest::collection::vec("[a-z]{1,6}", 1..8),
                tables in 1usize..4,
            ) {
                let mut text = String::new();
                let mut want = Vec::new();
                for t in 0..tables {
                    text.push_str("[[tab]]\n");
                    for (i, k) in keys.iter().enumerate() {
                        let k = format!("{k}{i}");
                        text.push_str(&format!("{k} = [1,\n  2]  # c\n"));
                        want.push((format!("tab[{t}].{k}"), text.lines().count() - 1));
                    }
                }
                let src = Source { path: "f.toml".into(), text };
                for (key, line) in want {
                    prop_assert_eq!(src.line_of(&key), Some(line), "{}", key);
                }
            }
        }
    }

    #[test]
    fn resolve_is_relative_to_the_file() {
        let src = Source {
            path: "config/scenarios/a.toml".into(),
            text: String::new(),
        };
        assert_eq!(
            src.resolve("../plant.toml"),
            Path::new("config/scenarios/../plant.toml")
        );
        assert_eq!(src.resolve("/abs/x.toml"), Path::new("/abs/x.toml"));
        let bare = Source {
            path: "a.toml".into(),
            text: String::new(),
        };
        assert_eq!(bare.resolve("b.toml"), Path::new("b.toml"));
    }
}
