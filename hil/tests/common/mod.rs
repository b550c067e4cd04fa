//! Helpers shared by the `hil` integration tests: running the binary, shipped file paths and
//! self-removing temporary directories (no `tempfile` crate in this workspace).
#![allow(dead_code)]

pub mod link;
pub mod netns;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

/// The workspace root (parent of `hil/`).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("hil/ has a parent")
        .to_path_buf()
}

/// A shipped file, e.g. `config("plant.toml")` or `config("scenarios/paper-case1.toml")`.
pub fn config(rel: &str) -> PathBuf {
    workspace().join("config").join(rel)
}

pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `hil` with the given arguments, run in `hil/` (the test's working directory).
pub fn hil<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    hil_in(Path::new(env!("CARGO_MANIFEST_DIR")), args)
}

/// `hil` with the given arguments, run in `dir`.
pub fn hil_in<I, S>(dir: &Path, args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("hil runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a successful run and returns its stdout.
pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "hil failed with {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        stdout(o),
        stderr(o)
    );
    stdout(o)
}

/// Asserts exit code 2 (bad input) and returns stderr.
pub fn bad_input(o: &Output) -> String {
    assert_eq!(
        o.status.code(),
        Some(2),
        "expected exit code 2 (bad input)\nstdout:\n{}\nstderr:\n{}",
        stdout(o),
        stderr(o)
    );
    let err = stderr(o);
    assert!(
        err.starts_with("error: "),
        "stderr should start with `error: `:\n{err}"
    );
    err
}

/// A directory under the system temp dir, removed when dropped.
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let dir =
            std::env::temp_dir().join(format!("hil-test-{tag}-{}-{n}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        TempDir(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn join(&self, rel: &str) -> PathBuf {
        self.0.join(rel)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `text` with the first occurrence of `from` replaced; panics if `from` is absent, so a
/// change to the shipped files cannot silently turn a test into a no-op.
pub fn replace_once(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "expected `{from}` in the shipped file");
    text.replacen(from, to, 1)
}

/// A shipped scenario's text (`rel` under config/) with its plant and bank as absolute paths,
/// so a copy of it runs from any directory.
pub fn shipped_scenario_text(rel: &str) -> String {
    let cfg = config("");
    let text = read(&config(rel));
    let text = replace_once(
        &text,
        "plant = \"../plant.toml\"",
        &format!("plant = {:?}", cfg.join("plant.toml").to_str().unwrap()),
    );
    replace_once(
        &text,
        "bank = \"../bank.toml\"",
        &format!("bank = {:?}", cfg.join("bank.toml").to_str().unwrap()),
    )
}

/// 1-based line of the first line of `text` that contains `needle`.
pub fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("`{needle}` not in text"))
        + 1
}

pub fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}
