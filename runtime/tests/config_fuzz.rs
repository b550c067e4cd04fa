//! Fuzzing of `Source::line_of` / `Source::error` (the TOML line scanner) on stable, with
//! proptest: random mutations of the shipped configuration files and random key paths never
//! panic and never name a line past the end of the text; on the unmutated shipped files every
//! key that `toml` parses is found, at a line that holds its name.
//!
//! Bounded cases (CI runs them on every `cargo test`); more with `PROPTEST_CASES=100000 cargo
//! test -p runtime --test config_fuzz`.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use runtime::config::Source;

fn shipped() -> Vec<(PathBuf, String)> {
    fn walk(dir: &Path, out: &mut Vec<(PathBuf, String)>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                out.push((p, text));
            }
        }
    }
    let mut out = Vec::new();
    walk(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../config"),
        &mut out,
    );
    out.sort();
    assert!(!out.is_empty());
    out
}

/// Every key path of a parsed document, in `Source::line_of` syntax (`a.b[2].c`), with the
/// name the line must contain (the last key segment; for an array element of tables the
/// array's name).
fn key_paths(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>, last: &str) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let quoted = if k
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
                {
                    k.clone()
                } else {
                    format!("\"{k}\"")
                };
                let p = if prefix.is_empty() {
                    quoted
                } else {
                    format!("{prefix}.{quoted}")
                };
                out.push((p.clone(), k.clone()));
                key_paths(&p, v, out, k);
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                if v.is_table() {
                    let p = format!("{prefix}[{i}]");
                    out.push((p.clone(), last.to_string()));
                    key_paths(&p, v, out, last);
                }
            }
        }
        _ => {}
    }
}

#[test]
fn every_key_of_every_shipped_file_is_located() {
    let mut n = 0;
    for (path, text) in shipped() {
        let value: toml::Value =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let src = Source {
            path: path.clone(),
            text: text.clone(),
        };
        let lines: Vec<&str> = text.lines().collect();
        let mut keys = Vec::new();
        key_paths("", &value, &mut keys, "");
        for (key, name) in keys {
            let line = src
                .line_of(&key)
                .unwrap_or_else(|| panic!("{}: key `{key}` not located", path.display()));
            let l = lines[line - 1];
            assert!(
                l.contains(&name),
                "{}:{line}: key `{key}` located at a line without `{name}`: {l}",
                path.display()
            );
            n += 1;
        }
    }
    eprintln!("{n} keys located");
}

/// One mutation of a text: an edit at a position chosen by `at` (a fraction of the length).
#[derive(Debug, Clone)]
enum Mutation {
    Insert(f64, String),
    Delete(f64, usize),
    Truncate(f64),
    DuplicateLine(f64),
    SwapLines(f64, f64),
    ReplaceValue(f64, String),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let frac = 0.0f64..1.0;
    let junk = prop_oneof![
        Just("[".to_string()),
        Just("]]".to_string()),
        Just("\"".to_string()),
        Just("'''".to_string()),
        Just("\"\"\"".to_string()),
        Just("=".to_string()),
        Just("\n[x]\n".to_string()),
        Just("\n[[modes]]\n".to_string()),
        Just("{".to_string()),
        Just("#".to_string()),
        Just("\\".to_string()),
        Just("é".to_string()),
        "[\\[\\]{}=,.#\"' a-z0-9\n\\\\]{1,12}",
    ];
    let value = prop_oneof![
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("1e400".to_string()),
        Just("-0.0".to_string()),
        Just("99999999999999999999".to_string()),
        Just("\"text\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        Just("[1, [2, \"x\"]]".to_string()),
        Just("true".to_string()),
        Just("".to_string()),
    ];
    prop_oneof![
        (frac.clone(), junk).prop_map(|(a, s)| Mutation::Insert(a, s)),
        (frac.clone(), 1usize..40).prop_map(|(a, n)| Mutation::Delete(a, n)),
        frac.clone().prop_map(Mutation::Truncate),
        frac.clone().prop_map(Mutation::DuplicateLine),
        (frac.clone(), frac.clone()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (frac, value).prop_map(|(a, v)| Mutation::ReplaceValue(a, v)),
    ]
}

fn char_at(text: &str, at: f64) -> usize {
    let n = text.chars().count();
    let i = ((n as f64) * at) as usize;
    text.char_indices().nth(i).map_or(text.len(), |(b, _)| b)
}

fn apply(text: &str, m: &Mutation) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let line_at = |a: f64, n: usize| ((n as f64 * a) as usize).min(n.saturating_sub(1));
    match m {
        Mutation::Insert(a, s) => {
            let i = char_at(text, *a);
            format!("{}{s}{}", &text[..i], &text[i..])
        }
        Mutation::Delete(a, len) => {
            let i = char_at(text, *a);
            let rest = &text[i..];
            let j = rest.char_indices().nth(*len).map_or(rest.len(), |(b, _)| b);
            format!("{}{}", &text[..i], &rest[j..])
        }
        Mutation::Truncate(a) => text[..char_at(text, *a)].to_string(),
        Mutation::DuplicateLine(a) if !lines.is_empty() => {
            let i = line_at(*a, lines.len());
            let l = lines[i].clone();
            lines.insert(i, l);
            lines.join("\n")
        }
        Mutation::SwapLines(a, b) if !lines.is_empty() => {
            let (i, j) = (line_at(*a, lines.len()), line_at(*b, lines.len()));
            lines.swap(i, j);
            lines.join("\n")
        }
        Mutation::ReplaceValue(a, v) => {
            let candidates: Vec<usize> = (0..lines.len())
                .filter(|&i| lines[i].contains(" = "))
                .collect();
            if candidates.is_empty() {
                return text.to_string();
            }
            let i = candidates[line_at(*a, candidates.len())];
            let key = lines[i].split(" = ").next().unwrap_or("").to_string();
            lines[i] = format!("{key} = {v}");
            lines.join("\n")
        }
        _ => text.to_string(),
    }
}

fn key_path() -> impl Strategy<Value = String> {
    prop_oneof![
        "[a-z_]{1,12}(\\.[a-z_]{1,12}){0,3}",
        "[a-z_]{1,8}\\[[0-9]{1,2}\\](\\.[a-z_]{1,8}){0,2}",
        "[\\[\\].\"' a-z0-9]{0,20}",
        Just("modes[2].b".to_string()),
        Just("nominal.k".to_string()),
        Just("runtime.plant.core".to_string()),
        Just("controllers[0].h".to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn line_of_never_panics_on_mutated_shipped_files(
        file in 0usize..64,
        muts in proptest::collection::vec(mutation(), 1..4),
        keys in proptest::collection::vec(key_path(), 1..6),
    ) {
        let files = shipped();
        let (path, text) = &files[file % files.len()];
        let mut text = text.clone();
        for m in &muts {
            text = apply(&text, m);
        }
        let lines = text.lines().count().max(1);
        let src = Source { path: path.clone(), text: text.clone() };
        for key in &keys {
            if let Some(l) = src.line_of(key) {
                prop_assert!(l >= 1 && l <= lines + 1, "{key}: line {l} of {lines}");
            }
            let e = src.error(key, "x");
            prop_assert_eq!(&e.file, path);
            if let Some(l) = e.line {
                prop_assert!(l >= 1 && l <= lines + 1);
            }
            let _ = e.to_string();
        }
        // And the loader path: a syntax or schema error is located in the file.
        if let Err(e) = runtime::config::parse::<toml::Value>(path, &text) {
            prop_assert_eq!(&e.file, path);
            prop_assert!(e.line.is_some(), "unlocated: {e}");
            prop_assert!(e.line.unwrap() <= lines + 1, "{e}");
        }
    }
}
