//! The runtime knows no application: it must never depend, directly or through any other
//! crate, on the control crates of this workspace or on nalgebra. ARCHITECTURE.md states it as
//! the runtime's invariant; this test makes it one.
//!
//! Two checks: every dependency table of `runtime/Cargo.toml` (normal, dev, build, per
//! target) names none of them, and the resolved graph in `Cargo.lock` (which cargo brings up to
//! date before it builds this test) reaches none of them from `runtime`, however indirectly.

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

/// Crates `runtime` must not depend on.
const FORBIDDEN: &[&str] = &[
    "plant-emulator",
    "supervisor",
    "executor",
    "hil",
    "protocol",
    "drive",
    "drive-emulator",
    "ethercat-emulator",
    "bench",
    "plot",
    "nalgebra",
];

fn read_toml(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.parse::<toml::Table>()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `(table, dependency name)` for every dependency table of a manifest.
fn manifest_deps(manifest: &toml::Table) -> Vec<(String, String)> {
    const TABLES: [&str; 3] = ["dependencies", "dev-dependencies", "build-dependencies"];
    let mut out = Vec::new();
    let mut collect = |prefix: &str, t: &toml::Table| {
        for table in TABLES {
            if let Some(deps) = t.get(table).and_then(|d| d.as_table()) {
                for (name, spec) in deps {
                    // `foo = { package = "bar" }` depends on `bar`.
                    let real = spec.get("package").and_then(|p| p.as_str()).unwrap_or(name);
                    out.push((format!("{prefix}{table}"), real.to_string()));
                }
            }
        }
    };
    collect("", manifest);
    if let Some(targets) = manifest.get("target").and_then(|t| t.as_table()) {
        for (cfg, t) in targets {
            if let Some(t) = t.as_table() {
                collect(&format!("target.{cfg}."), t);
            }
        }
    }
    out
}

#[test]
fn runtime_manifest_names_no_control_crate() {
    let manifest = read_toml(&Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"));
    let deps = manifest_deps(&manifest);
    assert!(
        deps.iter().any(|(_, d)| d == "iceoryx2"),
        "the scan found runtime's dependencies: {deps:?}"
    );
    let bad: Vec<_> = deps
        .iter()
        .filter(|(_, d)| FORBIDDEN.contains(&d.as_str()))
        .collect();
    assert!(
        bad.is_empty(),
        "runtime/Cargo.toml depends on application crates {bad:?}: the runtime must know no \
         plant, controller or protocol of this application (ARCHITECTURE.md, `runtime/`)"
    );
}

#[test]
fn runtime_reaches_no_control_crate_in_the_resolved_graph() {
    let lock = read_toml(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.lock"));
    let packages = lock
        .get("package")
        .and_then(|p| p.as_array())
        .expect("Cargo.lock has packages");
    // name -> dependency names (a lock entry is `name` or `name version [(source)]`).
    let mut graph: HashMap<String, Vec<String>> = HashMap::new();
    for p in packages {
        let name = p["name"].as_str().expect("package name").to_string();
        let deps: Vec<String> = p
            .get("dependencies")
            .and_then(|d| d.as_array())
            .map(|d| {
                d.iter()
                    .filter_map(|e| e.as_str())
                    .map(|e| e.split(' ').next().unwrap_or(e).to_string())
                    .collect()
            })
            .unwrap_or_default();
        graph.entry(name).or_default().extend(deps);
    }
    assert!(graph.contains_key("runtime"), "Cargo.lock has no `runtime`");
    // Everything reachable from runtime, with the path that reached it.
    let mut seen: BTreeSet<String> = BTreeSet::new();
    let mut stack = vec![vec!["runtime".to_string()]];
    let mut bad = Vec::new();
    while let Some(path) = stack.pop() {
        let last = path.last().expect("non-empty path").clone();
        if !seen.insert(last.clone()) {
            continue;
        }
        if path.len() > 1 && FORBIDDEN.contains(&last.as_str()) {
            bad.push(path.join(" -> "));
            continue;
        }
        for d in graph.get(&last).into_iter().flatten() {
            let mut next = path.clone();
            next.push(d.clone());
            stack.push(next);
        }
    }
    assert!(seen.contains("iceoryx2"), "the walk reached: {seen:?}");
    assert!(
        bad.is_empty(),
        "runtime reaches application crates or nalgebra: {bad:?} (ARCHITECTURE.md, `runtime/`)"
    );
}

#[test]
fn the_checks_would_see_a_forbidden_dependency() {
    let manifest: toml::Table = r#"
        [dependencies]
        serde = "1"
        proto = { package = "protocol", path = "../protocol" }
        [target.'cfg(unix)'.dev-dependencies]
        nalgebra = "0.35"
    "#
    .parse()
    .unwrap();
    let deps = manifest_deps(&manifest);
    let bad: Vec<_> = deps
        .iter()
        .filter(|(_, d)| FORBIDDEN.contains(&d.as_str()))
        .map(|(t, d)| format!("{t}: {d}"))
        .collect();
    assert_eq!(
        bad,
        [
            "dependencies: protocol",
            "target.cfg(unix).dev-dependencies: nalgebra"
        ]
    );
}
