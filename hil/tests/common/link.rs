//! Helpers of the drive-link tests (`drive_udp.rs`, `drive_ethercat.rs`): scenario copies
//! with a `[runtime.drive]` table, the run/sim comparison, two network namespaces joined by a
//! veth pair.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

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

/// Two network namespaces joined by a veth pair (`va` in `a`, `vb` in `b`), removed on drop.
pub struct Netns {
    pub a: String,
    pub b: String,
    pub va: String,
    pub vb: String,
    pub subnet: u32,
}

pub fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Netns {
    /// A fresh pair of namespaces (each call of a test binary gets its own names); needs root.
    pub fn create() -> Result<Netns, String> {
        static N: AtomicU32 = AtomicU32::new(0);
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root".into());
        }
        let pid = std::process::id();
        let i = N.fetch_add(1, Ordering::Relaxed);
        let n = Netns {
            a: format!("hilt-a-{pid}-{i}"),
            b: format!("hilt-b-{pid}-{i}"),
            va: format!("hva{pid}x{i}"),
            vb: format!("hvb{pid}x{i}"),
            subnet: (pid + 37 * i) % 250 + 1,
        };
        ip(&["netns", "add", &n.a])?;
        ip(&["netns", "add", &n.b])?;
        let (va, vb) = (&n.va, &n.vb);
        ip(&[
            "-n", &n.a, "link", "add", va, "type", "veth", "peer", "name", vb, "netns", &n.b,
        ])?;
        ip(&[
            "-n",
            &n.a,
            "addr",
            "add",
            &format!("10.77.{}.1/24", n.subnet),
            "dev",
            va,
        ])?;
        ip(&[
            "-n",
            &n.b,
            "addr",
            "add",
            &format!("10.77.{}.2/24", n.subnet),
            "dev",
            vb,
        ])?;
        for (ns, dev) in [(&n.a, va), (&n.b, vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(n)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and with it the pair.
        let _ = ip(&["netns", "delete", &self.a]);
        let _ = ip(&["netns", "delete", &self.b]);
    }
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
