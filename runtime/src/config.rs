//! Loading TOML configuration with errors that name the file, the line and the key.
//!
//! [`load`] / [`parse`] deserialize a `#[serde(deny_unknown_fields)]` schema and keep the
//! [`Source`] text, so that later semantic checks can report at the offending key with
//! [`Source::error`]. Line numbers are exact: they come from the spans the `toml` parser gives
//! every key, table header and array element (`toml::de::DeTable`, whose keys and values are
//! `serde_spanned::Spanned`), never from a guess over the text. A key that is not in the file
//! has no line (`None`).
//!
//! Before any parsing, the nesting of arrays and inline tables is checked against
//! [`MAX_NESTING`] (a recursive parser would overflow the stack on a file nested 20 000 deep).

use std::fmt;
use std::io::Read;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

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
    // Bounded: a device (`/dev/zero`) reports no length for the check above.
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_FILE_BYTES + 1).read_to_string(&mut text))
        .map_err(|e| ConfigError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message: format!("cannot read the file: {e}"),
        })?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(ConfigError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message: format!(
                "more than {MAX_FILE_BYTES} bytes; a configuration file may have at most that"
            ),
        });
    }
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
        let doc = document(&self.text);
        let line = (1..=path.len())
            .rev()
            .find_map(|n| span_of(doc.get_ref(), &path[..n]))
            .map(|span| line_at(&self.text, span.start));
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
        let doc = document(&self.text);
        span_of(doc.get_ref(), &path).map(|span| line_at(&self.text, span.start))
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
                line = child_key_span(&self.text, s.start, &k)
                    .map(|ks| line_at(&self.text, ks.start))
                    .or(line);
                Some(k)
            }
            (Some(k), _) => Some(k),
            (None, s) => s.as_ref().and_then(|s| key_at(&self.text, s.start)),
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

/// The document with the spans of every key, table header and array element. A file with a
/// syntax error still yields what the parser recovered before it.
fn document(text: &str) -> Spanned<DeTable<'_>> {
    DeTable::parse_recoverable(text).0
}

/// The span of `path` in `doc`: of the key for a key segment (`[inner]`'s `inner`, `a = 1`'s
/// `a`), of the element for an index (`[[modes]]`'s header, an inline element).
fn span_of(doc: &DeTable<'_>, path: &[Seg]) -> Option<Range<usize>> {
    let mut span = None;
    let mut table = Some(doc);
    let mut value: Option<&DeValue<'_>> = None;
    for seg in path {
        match seg {
            Seg::Key(k) => {
                let (key, v) = table?.get_key_value(k.as_str())?;
                span = Some(key.span());
                value = Some(v.get_ref());
            }
            Seg::Index(i) => {
                let DeValue::Array(items) = value? else {
                    return None;
                };
                let item = items.get(*i)?;
                span = Some(item.span());
                value = Some(item.get_ref());
            }
        }
        table = match value {
            Some(DeValue::Table(t)) => Some(t),
            _ => None,
        };
    }
    span
}

/// A table of the document, flattened: how deep it is, the byte range it and everything in it
/// cover, and its own keys with their key and value spans.
struct TableSpans<'a> {
    depth: usize,
    extent: Range<usize>,
    keys: Vec<(&'a str, Range<usize>, Range<usize>)>,
}

/// Every table of `table` (itself included, and tables inside arrays), deepest last.
fn tables<'a>(
    table: &'a DeTable<'a>,
    own: Range<usize>,
    depth: usize,
    out: &mut Vec<TableSpans<'a>>,
) -> Range<usize> {
    let me = out.len();
    out.push(TableSpans {
        depth,
        extent: own.clone(),
        keys: Vec::new(),
    });
    let mut extent = own;
    for (k, v) in table.iter() {
        let (ks, vs) = (k.span(), v.span());
        out[me]
            .keys
            .push((k.get_ref().as_ref(), ks.clone(), vs.clone()));
        widen(&ks, &mut extent);
        widen(&vs, &mut extent);
        let inner = values(v, depth, out);
        if let Some(r) = inner {
            widen(&r, &mut extent);
        }
    }
    out[me].extent = extent.clone();
    extent
}

/// Grows `extent` to cover `r` too.
fn widen(r: &Range<usize>, extent: &mut Range<usize>) {
    if extent.start == extent.end {
        *extent = r.clone();
    } else {
        extent.start = extent.start.min(r.start);
        extent.end = extent.end.max(r.end);
    }
}

fn values<'a>(
    v: &'a Spanned<DeValue<'a>>,
    depth: usize,
    out: &mut Vec<TableSpans<'a>>,
) -> Option<Range<usize>> {
    match v.get_ref() {
        DeValue::Table(t) => Some(tables(t, v.span(), depth + 1, out)),
        DeValue::Array(items) => {
            let mut extent: Option<Range<usize>> = None;
            for item in items.iter() {
                if let Some(r) = values(item, depth, out) {
                    extent = Some(match extent {
                        None => r,
                        Some(e) => e.start.min(r.start)..e.end.max(r.end),
                    });
                }
            }
            extent
        }
        _ => None,
    }
}

fn flatten<'a>(doc: &'a Spanned<DeTable<'a>>, len: usize) -> Vec<TableSpans<'a>> {
    let mut out = Vec::new();
    tables(doc.get_ref(), 0..len, 0, &mut out);
    out
}

fn covers(r: &Range<usize>, offset: usize) -> bool {
    r.start <= offset && (offset < r.end || r.is_empty())
}

/// The span of key `key` of the deepest table that covers `offset` and has such a key: where
/// an error the deserializer reported at a table (its header or its whole extent) names one
/// of the table's keys.
fn child_key_span(text: &str, offset: usize, key: &str) -> Option<Range<usize>> {
    let doc = document(text);
    let flat = flatten(&doc, text.len());
    flat.iter()
        .filter(|t| covers(&t.extent, offset))
        .filter_map(|t| {
            let (_, ks, _) = t.keys.iter().find(|(k, _, _)| *k == key)?;
            Some((t.depth, std::cmp::Reverse(t.extent.len()), ks.clone()))
        })
        .max_by_key(|(d, len, _)| (*d, *len))
        .map(|(_, _, ks)| ks)
}

/// The key whose key or value covers `offset`, the innermost one (the key of a value the
/// deserializer refused).
fn key_at(text: &str, offset: usize) -> Option<String> {
    let doc = document(text);
    let flat = flatten(&doc, text.len());
    flat.iter()
        .flat_map(|t| t.keys.iter().map(move |k| (t.depth, k)))
        .filter(|(_, (_, ks, vs))| covers(ks, offset) || covers(vs, offset))
        .max_by_key(|(d, (_, _, vs))| (*d, std::cmp::Reverse(vs.len())))
        .map(|(_, (k, _, _))| (*k).to_owned())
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
    fn a_device_without_a_length_is_read_bounded() {
        let err = load::<Doc>(Path::new("/dev/zero")).unwrap_err();
        assert_eq!(err.file, Path::new("/dev/zero"));
        assert!(err.message.starts_with("more than"), "{err}");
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
            fn locating_never_panics(text in "[\\[\\]{}=,.#\"' a-c0-9\n]{0,80}") {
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
