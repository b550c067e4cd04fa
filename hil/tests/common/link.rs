//! Helpers of the drive-link tests (`drive_udp.rs`, `drive_ethercat.rs`): scenario copies
//! with a `[runtime.drive]` table, the run/sim comparison, two network namespaces joined by a
//! veth pair.

use std::path::{Path, PathBuf};

use runtime::ports::RunId;
use serde_json::Value;

use super::{read, replace_once, workspace, TempDir};

pub fn run_id(tag: &str) -> RunId {
    let id = format!("t-{tag}-{}", std::process::id());
    id.parse()
        .unwrap_or_else(|e| panic!("test run id `{id}`: {e}"))
}

pub fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

pub fn json(p: &Path) -> Value {
    let text = read(p);
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{}: not JSON ({e}):\n{text}", p.display()))
}

/// A copy of a shipped scenario with absolute plant/bank paths, `duration_s` replaced and
/// `extra` appended (e.g. a `[runtime.drive]` table).
pub fn scenario_copy(
    tmp: &TempDir,
    shipped: &str,
    duration: &str,
    extra: &str,
    name: &str,
) -> PathBuf {
    let cfg = workspace().join("config");
    let text = read(&cfg.join("scenarios").join(shipped));
    let dur_line = text
        .lines()
        .find(|l| l.starts_with("duration_s = "))
        .expect("duration_s in the scenario")
        .to_string();
    let text = replace_once(&text, &dur_line, &format!("duration_s = {duration}"));
    // A fault onset must lie inside the run: a shortened run gets its fault at half its length.
    let text = match text.lines().find(|l| l.starts_with("onset_s = ")) {
        Some(l) => {
            let onset: f64 = l["onset_s = ".len()..].trim().parse().expect("onset_s");
            let d: f64 = duration.parse().expect("duration");
            if onset >= d {
                replace_once(&text, l, &format!("onset_s = {}", d / 2.0))
            } else {
                text.clone()
            }
        }
        None => text.clone(),
    };
    let text = replace_once(
        &text,
        "plant = \"../plant.toml\"",
        &format!("plant = {:?}", path(&cfg.join("plant.toml"))),
    );
    let text = replace_once(
        &text,
        "bank = \"../bank.toml\"",
        &format!("bank = {:?}", path(&cfg.join("bank.toml"))),
    );
    let p = tmp.join(name);
    std::fs::write(&p, format!("{text}\n{extra}")).expect("write the scenario copy");
    p
}

/// (tick, controller, why) of every switch.
pub fn switches(summary: &Value) -> Vec<(u64, String, String)> {
    summary["switches"]
        .as_array()
        .expect("switches")
        .iter()
        .map(|s| {
            (
                s["tick"].as_u64().expect("tick"),
                s["controller"].to_string(),
                s["why"].as_str().expect("why").to_string(),
            )
        })
        .collect()
}

/// Asserts that the run in `d_run` has `hil sim`'s trajectory (byte for byte) and switching
/// sequence (in `d_sim`); returns both summaries.
pub fn same_run(tag: &str, d_run: &Path, d_sim: &Path) -> (Value, Value) {
    let (t_run, t_sim) = (
        read(&d_run.join("trajectory.csv")),
        read(&d_sim.join("trajectory.csv")),
    );
    if t_run != t_sim {
        let (i, (a, b)) = t_run
            .lines()
            .zip(t_sim.lines())
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .unwrap_or((0, ("(length differs)", "")));
        panic!(
            "{tag}: trajectory.csv differs between the run and hil sim ({} vs {} lines), first at line {}:\nrun: {a}\nsim: {b}",
            t_run.lines().count(),
            t_sim.lines().count(),
            i + 1
        );
    }
    let (s_run, s_sim) = (
        json(&d_run.join("summary.json")),
        json(&d_sim.join("summary.json")),
    );
    assert_eq!(
        switches(&s_run),
        switches(&s_sim),
        "{tag}: switching sequence"
    );
    (s_run, s_sim)
}
