//! `hil run` with the plant behind the UDP drive protocol (`[runtime.drive] backend = "udp"`),
//! the drive emulator spawned by the launcher: over loopback, and across a veth pair between
//! two network namespaces the test creates (skipped with a message where `ip netns` or root is
//! missing). Lockstep must reproduce `hil sim` (the emulator backend's reference) bit for bit:
//! same trajectory, same switching sequence. A realtime run with injected link faults must
//! report exactly what the emulator injected. Accounting only, no latency bound.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{hil, ok, read, replace_once, workspace, TempDir};
use runtime::ports::{Ports, RunId};
use serde_json::Value;

fn run_id(tag: &str) -> RunId {
    let id = format!("t-{tag}-{}", std::process::id());
    id.parse().unwrap_or_else(|e| panic!("test run id `{id}`: {e}"))
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn json(p: &Path) -> Value {
    let text = read(p);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not JSON ({e}):\n{text}", p.display()))
}

/// A copy of a shipped scenario with absolute plant/bank paths, `duration_s` replaced and
/// `extra` appended (e.g. a `[runtime.drive]` table).
fn scenario_copy(tmp: &TempDir, shipped: &str, duration: &str, extra: &str, name: &str) -> PathBuf {
    let cfg = workspace().join("config");
    let text = read(&cfg.join("scenarios").join(shipped));
    let dur_line = text
        .lines()
        .find(|l| l.starts_with("duration_s = "))
        .expect("duration_s in the scenario")
        .to_string();
    let text = replace_once(&text, &dur_line, &format!("duration_s = {duration}"));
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

/// A UDP port free on 127.0.0.1 right now.
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn switches(summary: &Value) -> Vec<(String, String)> {
    summary["switches"]
        .as_array()
        .expect("switches")
        .iter()
        .map(|s| (s["t"].to_string(), s["why"].to_string() + &s["to"].to_string()))
        .collect()
}

/// Runs `hil run --mode lockstep` on `udp_scenario` (through `prefix`, e.g. `ip netns exec`)
/// and `hil sim` on `sim_scenario`; asserts the same trajectory and switching sequence, and a
/// clean link.
fn lockstep_udp_equals_sim(tag: &str, prefix: &[&str], udp_scenario: &Path, sim_scenario: &Path) {
    let tmp = TempDir::new(tag);
    let (d_run, d_sim) = (tmp.join("run"), tmp.join("sim"));
    let id = run_id(tag);
    let hil_bin = env!("CARGO_BIN_EXE_hil");
    let mut cmd = match prefix.split_first() {
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(hil_bin);
            c
        }
        None => Command::new(hil_bin),
    };
    let out = cmd
        .args(["run", path(udp_scenario), "--mode", "lockstep"])
        .args(["--out", path(&d_run), "--run-id", id.as_str()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("hil runs");
    ok(&out);
    ok(&hil(["sim", path(sim_scenario), "--out", path(&d_sim)]));

    let (t_run, t_sim) = (read(&d_run.join("trajectory.csv")), read(&d_sim.join("trajectory.csv")));
    if t_run != t_sim {
        let (i, (a, b)) = t_run
            .lines()
            .zip(t_sim.lines())
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .unwrap_or((0, ("(length differs)", "")));
        panic!(
            "{tag}: trajectory.csv differs between the udp backend and hil sim ({} vs {} lines), first at line {}:\nrun: {a}\nsim: {b}",
            t_run.lines().count(),
            t_sim.lines().count(),
            i + 1
        );
    }
    let (s_run, s_sim) = (json(&d_run.join("summary.json")), json(&d_sim.join("summary.json")));
    assert_eq!(switches(&s_run), switches(&s_sim), "{tag}: switching sequence");
    assert!(!switches(&s_sim).is_empty(), "{tag}: the scenario switched nothing");

    let ticks = s_sim["ticks"].as_u64().expect("ticks");
    let plant = &s_run["runtime"]["plant"]["counters"];
    let d = &plant["drive"];
    assert_eq!(d["backend"], "udp", "{d}");
    assert_eq!(s_run["runtime"]["drive_backend"], "udp");
    assert_eq!(plant["states_published"].as_u64(), Some(ticks), "{plant}");
    assert_eq!(plant["torques_applied"].as_u64(), Some(ticks), "{plant}");
    // Every tick's state plus the final one, nothing else.
    assert_eq!(d["frames_ok"].as_u64(), Some(ticks + 1), "{d}");
    for k in [
        "frames_late",
        "frames_reordered",
        "frames_duplicated",
        "frames_corrupted",
        "frames_lost",
        "states_missed",
        "fault_frames",
    ] {
        assert_eq!(d[k].as_u64(), Some(0), "{k}: {d}");
    }
    let emu = &s_run["runtime"]["drive_emulator"];
    assert_eq!(emu["ok"], Value::Bool(true), "{emu}");
    let c = &emu["counters"];
    assert_eq!(c["setpoints_applied"].as_u64(), Some(ticks), "{c}");
    assert_eq!(c["ticks"].as_u64(), Some(ticks), "{c}");
    assert_eq!(c["ended_by"], "end frame", "{c}");
    for k in ["setpoints_corrupted", "setpoints_stale", "setpoints_lost", "watchdog_trips"] {
        assert_eq!(c[k].as_u64(), Some(0), "{k}: {c}");
    }
    let procs = s_run["runtime"]["processes"].as_array().expect("processes");
    assert_eq!(procs.len(), 4, "the drive emulator is one of the run's processes");
    assert!(procs.iter().all(|p| p["ok"] == Value::Bool(true)), "{procs:?}");
    assert!(Ports::run_files(&id).is_empty(), "run files left behind");
}

fn udp_table(address: &str, local: &str, netns: Option<&str>) -> String {
    let ns = netns.map_or(String::new(), |n| format!("emulator_netns = {n:?}\n"));
    format!(
        "[runtime.drive]\nbackend = \"udp\"\naddress = {address:?}\nlocal = {local:?}\nspawn_emulator = true\n{ns}"
    )
}

#[test]
fn udp_loopback_lockstep_equals_sim_paper() {
    let tmp = TempDir::new("udp-lo-scn");
    let port = free_port();
    let udp = scenario_copy(
        &tmp,
        "paper-case1.toml",
        "3.0",
        &udp_table(&format!("127.0.0.1:{port}"), "127.0.0.1:0", None),
        "udp.toml",
    );
    let sim = scenario_copy(&tmp, "paper-case1.toml", "3.0", "", "sim.toml");
    lockstep_udp_equals_sim("udp-lo", &[], &udp, &sim);
}

/// Two network namespaces joined by a veth pair, removed on drop.
struct Netns {
    a: String,
    b: String,
    subnet: u32,
}

fn ip(args: &[&str]) -> Result<(), String> {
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
    fn create() -> Result<Netns, String> {
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root".into());
        }
        let pid = std::process::id();
        let n = Netns {
            a: format!("hilt-a-{pid}"),
            b: format!("hilt-b-{pid}"),
            subnet: pid % 250 + 1,
        };
        ip(&["netns", "add", &n.a])?;
        ip(&["netns", "add", &n.b])?;
        let (va, vb) = (format!("hva{pid}"), format!("hvb{pid}"));
        ip(&["-n", &n.a, "link", "add", &va, "type", "veth", "peer", "name", &vb, "netns", &n.b])?;
        ip(&["-n", &n.a, "addr", "add", &format!("10.77.{}.1/24", n.subnet), "dev", &va])?;
        ip(&["-n", &n.b, "addr", "add", &format!("10.77.{}.2/24", n.subnet), "dev", &vb])?;
        for (ns, dev) in [(&n.a, &va), (&n.b, &vb)] {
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

#[test]
fn udp_veth_netns_lockstep_equals_sim_paper_and_switching() {
    let ns = match Netns::create() {
        Ok(n) => n,
        Err(e) => {
            eprintln!("SKIPPED udp_veth_netns: cannot create network namespaces ({e}); needs root and `ip netns`");
            return;
        }
    };
    let tmp = TempDir::new("udp-veth-scn");
    let table = udp_table(
        &format!("10.77.{}.2:9000", ns.subnet),
        &format!("10.77.{}.1:0", ns.subnet),
        Some(&ns.b),
    );
    let prefix = ["ip", "netns", "exec", ns.a.as_str()];
    for (shipped, tag) in [
        ("paper-case1.toml", "udp-veth-paper"),
        ("demo-case2-switching.toml", "udp-veth-demo"),
    ] {
        let udp = scenario_copy(&tmp, shipped, "3.0", &table, &format!("{tag}-udp.toml"));
        let sim = scenario_copy(&tmp, shipped, "3.0", "", &format!("{tag}-sim.toml"));
        lockstep_udp_equals_sim(tag, &prefix, &udp, &sim);
    }
    // The demo exercised the whole switching path over the wire.
    drop(ns);
}

#[test]
fn udp_realtime_link_faults_are_reported_as_injected() {
    let tmp = TempDir::new("udp-faults");
    let port = free_port();
    let table = udp_table(&format!("127.0.0.1:{port}"), "127.0.0.1:0", None)
        + "\n[runtime.drive.faults]\ndrop = 0.01\ncorrupt = 0.01\nduplicate = 0.01\nrx_corrupt = 0.01\nseed = 3\n";
    let scn = scenario_copy(&tmp, "paper-case1.toml", "2.0", &table, "faults.toml");
    let dir = tmp.join("run");
    let id = run_id("udp-faults");
    // Realtime: the verdict may FAIL on this machine (misses are what the faults cause); the
    // run itself must complete.
    let out = hil(["run", path(&scn), "--out", path(&dir), "--run-id", id.as_str()]);
    ok(&out);
    let s = json(&dir.join("summary.json"));
    let d = &s["runtime"]["plant"]["counters"]["drive"];
    let emu = &s["runtime"]["drive_emulator"]["counters"];
    let inj = &emu["injected"];
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} missing in {v}"));
    assert!(n(inj, "dropped") + n(inj, "corrupted") + n(inj, "duplicated") > 0, "{inj}");
    assert_eq!(n(d, "frames_lost"), n(inj, "dropped"), "runtime {d}\nemulator {emu}");
    assert_eq!(n(d, "frames_corrupted"), n(inj, "corrupted"), "runtime {d}\nemulator {emu}");
    assert_eq!(n(d, "frames_duplicated"), n(inj, "duplicated"), "runtime {d}\nemulator {emu}");
    assert_eq!(n(emu, "setpoints_corrupted"), n(inj, "rx_corrupted"), "{emu}");
    let plant = &s["runtime"]["plant"]["counters"];
    // A missed state is a miss of the tick: published + missed + skipped = ticks.
    assert_eq!(
        n(plant, "states_published") + n(d, "states_missed") + n(plant, "clock_skipped"),
        2000,
        "{plant}"
    );
    assert!(n(plant, "deadline_misses") >= n(d, "states_missed"));
    assert!(Ports::run_files(&id).is_empty());
}
