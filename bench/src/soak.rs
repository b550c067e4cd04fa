//! `bench soak`: one long real-time run with fault injection, for leaks and drift (not in CI).
//!
//! ```text
//! bench soak [--minutes 10] [--rate 1000] [--restart-every 20] [--scenario FILE] [--out DIR]
//! ```
//!
//! Runs `hil run SCENARIO --keep-going` for the whole duration (default: bench-switching, whose
//! fault switches the controller twice in the first 0.55 s) and every `--restart-every` seconds
//! SIGKILLs the supervisor and starts a new one by hand (it re-attaches to the bank's active
//! controller). Samples VmRSS of every process from /proc/<pid>/status every 10 s; reports RSS
//! at start (after a 5 s warm-up) and end (a few seconds before the run ends), deadline misses
//! and every counter of every process, in `DIR/soak.md` and `DIR/soak.json`. Fails when the
//! RSS of the plant, the bank or the launcher grows by more than `RSS_TOLERANCE_KB` or when a
//! restarted supervisor did not re-attach.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

/// Growth of VmRSS (kB) over the run that still counts as "does not grow": page-granular noise
/// of the allocator and the kernel's accounting.
const RSS_TOLERANCE_KB: i64 = 512;

/// `bench soak`'s options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Length of the run [min].
    #[arg(long, default_value_t = 10.0, value_parser = positive)]
    minutes: f64,
    /// Loop rate [Hz].
    #[arg(long, default_value_t = 1000.0, value_parser = positive)]
    rate: f64,
    /// SIGKILL the supervisor and start a new one every this many seconds.
    #[arg(long, default_value_t = 20.0, value_parser = positive)]
    restart_every: f64,
    #[arg(long, default_value = "config/scenarios/bench-switching.toml")]
    scenario: PathBuf,
    #[arg(long, default_value = "target/bench/soak")]
    out: PathBuf,
}

fn positive(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x > 0.0)
        .ok_or(format!("not a positive number: `{s}`"))
}

/// `bench soak ARGS`.
pub fn main(o: Args) -> Result<(), String> {
    let bin = std::env::current_exe()
        .map_err(|e| e.to_string())?
        .parent()
        .map(Path::to_path_buf)
        .ok_or("no binary directory")?;
    for b in ["hil", "plant-emulator", "controller-bank", "supervisor"] {
        if !bin.join(b).is_file() {
            return Err(format!(
                "{} missing: build with `cargo build --release -p hil -p bench`",
                bin.join(b).display()
            ));
        }
    }
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let scenario =
        std::fs::canonicalize(&o.scenario).map_err(|e| format!("{}: {e}", o.scenario.display()))?;
    let duration_s = o.minutes * 60.0;
    let id = format!("soak-{}", std::process::id());
    let run_dir = o.out.join("run");
    let _ = std::fs::remove_dir_all(&run_dir);
    let log = std::fs::File::create(o.out.join("hil-run.log")).map_err(|e| e.to_string())?;
    let mut launcher = Command::new(bin.join("hil"))
        .arg("run")
        .arg(&scenario)
        .args(["--keep-going", "--run-id", &id])
        .args(["--rate", &o.rate.to_string()])
        .args(["--duration", &duration_s.to_string()])
        .arg("--out")
        .arg(&run_dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone().map_err(|e| e.to_string())?)
        .stderr(log)
        .spawn()
        .map_err(|e| format!("hil run: {e}"))?;
    let t0 = Instant::now();
    eprintln!(
        "soak: run {id}, {:.0} s at {} Hz, supervisor SIGKILL + restart every {} s -> {}",
        duration_s,
        o.rate,
        o.restart_every,
        o.out.display()
    );
    wait_for(&mut launcher, Duration::from_secs(60), || {
        std::fs::read_to_string(run_dir.join("trajectory.csv"))
            .map(|t| t.lines().count() > 10)
            .unwrap_or(false)
    })?;

    let warmup = Duration::from_secs(5);
    let end_margin = Duration::from_secs_f64((duration_s * 0.02).clamp(3.0, 10.0));
    let run_end = Duration::from_secs_f64(duration_s);
    let mut samples: Vec<Value> = Vec::new();
    let mut start_rss: Option<Value> = None;
    let mut end_rss: Option<Value> = None;
    let mut restarts: Vec<(Child, PathBuf, f64)> = Vec::new();
    // Watches the plant's state flags: a plant that latched its safe state (after a restart's
    // start-up burst starved it, say) is re-enabled by SIGUSR1 once torque flows again, so
    // the soak keeps controlling. Dropped before the end (the launcher's cleanup refuses
    // while a node of the run is alive).
    let run_id: runtime::ports::RunId = id.parse().map_err(|e| format!("{e}"))?;
    let mut observer = Some(SafeWatch::open(&run_id)?);
    let mut reenables = 0u64;
    let mut next_sample = warmup;
    let mut next_restart = Duration::from_secs_f64(o.restart_every);
    loop {
        if let Some(s) = launcher.try_wait().map_err(|e| e.to_string())? {
            eprintln!("soak: hil run ended: {s:?}");
            break;
        }
        let now = t0.elapsed();
        if now >= next_sample && now + end_margin < run_end {
            let rss = rss_of_run(&id);
            if start_rss.is_none() {
                start_rss = Some(rss.clone());
            }
            end_rss = Some(rss.clone());
            samples.push(json!({"t_s": now.as_secs_f64().round(), "rss_kb": rss}));
            next_sample += Duration::from_secs(10);
        }
        if now + end_margin < run_end {
            if let Some(w) = observer.as_mut() {
                if w.safe_with_torque()? {
                    if let Some((pid, _)) = processes_of(&id)
                        .into_iter()
                        .find(|(_, n)| n == "plant-emulator")
                    {
                        // SAFETY: a plain kill(2) of a process of this soak's run.
                        unsafe { libc::kill(pid, libc::SIGUSR1) };
                        reenables += 1;
                    }
                }
            }
        } else {
            observer = None;
        }
        if now >= next_restart && now + end_margin * 2 < run_end {
            match processes_of(&id)
                .into_iter()
                .find(|(_, n)| n == "supervisor")
            {
                Some((pid, _)) => {
                    kill9(pid);
                    let dir = o.out.join(format!("supervisor-{}", restarts.len() + 1));
                    let _ = std::fs::remove_dir_all(&dir);
                    let log = std::fs::File::create(
                        o.out.join(format!("supervisor-{}.log", restarts.len() + 1)),
                    )
                    .map_err(|e| e.to_string())?;
                    let child = Command::new(bin.join("supervisor"))
                        .args(["--run-id", &id])
                        .arg("--scenario")
                        .arg(&scenario)
                        .args(["--rate", &o.rate.to_string()])
                        .args(["--duration", &duration_s.to_string()])
                        .arg("--out")
                        .arg(&dir)
                        .stdin(Stdio::null())
                        .stdout(log.try_clone().map_err(|e| e.to_string())?)
                        .stderr(log)
                        .spawn()
                        .map_err(|e| format!("supervisor: {e}"))?;
                    restarts.push((child, dir, now.as_secs_f64()));
                    eprintln!(
                        "soak: {:>6.1} s: supervisor {pid} killed, restart {} started",
                        now.as_secs_f64(),
                        restarts.len()
                    );
                }
                None => eprintln!("soak: no supervisor to kill at {:.1} s", now.as_secs_f64()),
            }
            next_restart += Duration::from_secs_f64(o.restart_every);
        }
        if now > run_end + Duration::from_secs(120) {
            let _ = launcher.kill();
            return Err("hil run did not end 120 s after its duration".into());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(observer);
    let status = launcher.wait().map_err(|e| e.to_string())?;
    let mut sups = Vec::new();
    for (i, (mut child, dir, at)) in restarts.into_iter().enumerate() {
        let s = wait_child(&mut child, Duration::from_secs(30));
        let report = read_json(&dir.join("supervisor.json"));
        // A restarted supervisor killed by the next restart leaves no report: its log line.
        let log = std::fs::read_to_string(o.out.join(format!("supervisor-{}.log", i + 1)))
            .unwrap_or_default();
        let logged = log
            .lines()
            .find_map(|l| l.strip_prefix("supervisor: re-attached to controller "))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse::<u64>().ok());
        let reattached = report["counters"]["reattached_to"].as_u64().or(logged);
        sups.push(json!({
            "started_at_s": at,
            "exit": s,
            "killed_by_next_restart": report.is_null(),
            "reattached_to": reattached,
            "first_tick": report["counters"]["first_tick"],
            "ok": report["ok"],
            "counters": report["counters"],
        }));
    }
    let _ = runtime::ports::Ports::cleanup_run(&id.parse().map_err(|e| format!("{e}"))?);
    let left = runtime::ports::Ports::run_files(&id.parse().map_err(|e| format!("{e}"))?);

    let plant = read_json(&run_dir.join("plant-emulator.json"));
    let bank = read_json(&run_dir.join("controller-bank.json"));
    let first_sup = read_json(&run_dir.join("supervisor.json"));
    let summary = read_json(&run_dir.join("summary.json"));
    let start = start_rss.unwrap_or(Value::Null);
    let end = end_rss.unwrap_or(Value::Null);
    let mut failures = Vec::new();
    let mut rss_rows = Vec::new();
    for p in ["hil", "plant-emulator", "controller-bank", "supervisor"] {
        let (a, b) = (start[p].as_i64(), end[p].as_i64());
        let growth = match (a, b) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        };
        // The supervisor at the end is a restarted one: its start is its own, not comparable.
        if p != "supervisor" && growth.is_some_and(|g| g > RSS_TOLERANCE_KB) {
            failures.push(format!("{p}: RSS grew by {} kB", growth.unwrap()));
        }
        rss_rows.push((p, a, b, growth));
    }
    let not_reattached = sups
        .iter()
        .filter(|s| {
            s["reattached_to"].is_null()
                || (s["killed_by_next_restart"] == false && s["ok"] != true)
        })
        .count();
    if not_reattached > 0 {
        failures.push(format!(
            "{not_reattached} restarted supervisor(s) did not re-attach or failed"
        ));
    }
    if !left.is_empty() {
        failures.push(format!("{} run files left after cleanup", left.len()));
    }
    let c = |v: &Value, k: &str| v["counters"][k].clone();
    let report = json!({
        "run_id": id,
        "scenario": scenario,
        "minutes": o.minutes,
        "rate_hz": o.rate,
        "restart_every_s": o.restart_every,
        "hil_run_exit": status.code(),
        "rss_kb_start": start,
        "rss_kb_end": end,
        "rss_samples": samples,
        "deadline_misses": c(&plant, "deadline_misses"),
        "reenables_sent": reenables,
        "plant": plant["counters"],
        "controller_bank": bank["counters"],
        "first_supervisor": first_sup["counters"],
        "restarted_supervisors": sups,
        "verdict": summary["runtime"]["verdict"],
        "failures": failures,
    });
    let md = markdown(&report, &rss_rows);
    std::fs::write(o.out.join("soak.md"), &md).map_err(|e| e.to_string())?;
    std::fs::write(
        o.out.join("soak.json"),
        serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    println!("{md}");
    if failures.is_empty() {
        Ok(())
    } else {
        Err(failures.join("; "))
    }
}

/// One RSS table row: process, start, end and growth in kB.
type RssRow<'a> = (&'a str, Option<i64>, Option<i64>, Option<i64>);

fn markdown(r: &Value, rss: &[RssRow]) -> String {
    let mut s = String::new();
    let machine = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    s += &format!(
        "# bench soak\n\n{} min at {} Hz, supervisor SIGKILL + restart every {} s; run {}; machine: {} ({} cores)\n\n",
        r["minutes"],
        r["rate_hz"],
        r["restart_every_s"],
        r["run_id"],
        machine,
        runtime::rt::core_count()
    );
    s += "| process | VmRSS start [kB] | VmRSS end [kB] | growth [kB] |\n|---|---|---|---|\n";
    for (p, a, b, g) in rss {
        let f = |v: &Option<i64>| v.map_or("-".to_string(), |x| x.to_string());
        let note = if *p == "supervisor" {
            " (end: a restarted instance)"
        } else {
            ""
        };
        s += &format!("| {p}{note} | {} | {} | {} |\n", f(a), f(b), f(g));
    }
    let restarted = r["restarted_supervisors"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let reattached = restarted
        .iter()
        .filter(|x| !x["reattached_to"].is_null())
        .count();
    s += &format!(
        "\ndeadline misses: {}; SIGUSR1 re-enables sent by the soak: {}; supervisor restarts: {} ({} re-attached); bank degraded episodes: {}\n",
        r["deadline_misses"],
        r["reenables_sent"],
        restarted.len(),
        reattached,
        r["controller_bank"]["degraded_episodes"]
            .as_array()
            .map_or(0, |e| e.len())
    );
    for (name, key) in [
        ("plant", "plant"),
        ("controller bank", "controller_bank"),
        ("first supervisor (killed: no counters)", "first_supervisor"),
    ] {
        s += &format!("\n{name} counters: `{}`\n", compact(&r[key]));
    }
    for (i, x) in restarted.iter().enumerate() {
        s += &format!(
            "\nsupervisor restart {} at {:.0} s: reattached_to {}, first tick {}, counters `{}`\n",
            i + 1,
            x["started_at_s"].as_f64().unwrap_or(0.0),
            x["reattached_to"],
            x["first_tick"],
            compact(&x["counters"])
        );
    }
    s += &format!(
        "\nbudget verdict: `{}`\n",
        compact(&r["verdict"]["verdict"])
    );
    let failures = r["failures"].as_array().cloned().unwrap_or_default();
    s += &format!(
        "\nresult: {}\n",
        if failures.is_empty() {
            "PASS (RSS did not grow, every restart re-attached)".to_string()
        } else {
            format!("FAIL: {}", compact(&r["failures"]))
        }
    );
    s
}

fn compact(v: &Value) -> String {
    let mut v = v.clone();
    if let Value::Object(m) = &mut v {
        // Long lists stay in soak.json.
        for k in [
            "switch_ticks",
            "switch_to",
            "degraded_episodes",
            "reenabled_at",
        ] {
            if let Some(Value::Array(a)) = m.get(k) {
                let n = a.len();
                m.insert(k.to_string(), json!(format!("[{n} entries]")));
            }
        }
    }
    serde_json::to_string(&v).unwrap_or_default()
}

/// The run's state and torque topics, read from the soak: is the plant safe while torque
/// arrives (then a re-enable is accepted)?
struct SafeWatch {
    states: runtime::ports::Subscriber<protocol::samples::StateSample>,
    torques: runtime::ports::Subscriber<protocol::samples::TorqueSample>,
    _ports: runtime::ports::Ports,
    last_sent: Option<Instant>,
}

impl SafeWatch {
    fn open(id: &runtime::ports::RunId) -> Result<SafeWatch, String> {
        let ports = runtime::ports::Ports::open(id, "soak-watch").map_err(|e| e.to_string())?;
        let states = ports.subscriber().map_err(|e| e.to_string())?;
        let torques = ports.subscriber().map_err(|e| e.to_string())?;
        Ok(SafeWatch {
            states,
            torques,
            _ports: ports,
            last_sent: None,
        })
    }

    /// True (at most every 500 ms) when the newest state is flagged safe and the newest torque
    /// is at most 2 ticks older.
    fn safe_with_torque(&mut self) -> Result<bool, String> {
        let s = self.states.latest().map_err(|e| e.to_string())?;
        let t = self.torques.latest().map_err(|e| e.to_string())?;
        let recent = self
            .last_sent
            .is_some_and(|at| at.elapsed() < Duration::from_millis(500));
        let yes = match (s, t) {
            (Some(s), Some(t)) => {
                s.flags & protocol::samples::FLAG_SAFE_STATE != 0 && t.seq + 2 >= s.seq && !recent
            }
            _ => false,
        };
        if yes {
            self.last_sent = Some(Instant::now());
        }
        Ok(yes)
    }
}

fn read_json(p: &Path) -> Value {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

fn wait_for(
    child: &mut Child,
    limit: Duration,
    mut cond: impl FnMut() -> bool,
) -> Result<(), String> {
    let end = Instant::now() + limit;
    loop {
        if cond() {
            return Ok(());
        }
        if let Some(s) = child.try_wait().map_err(|e| e.to_string())? {
            return Err(format!("hil run ended early: {s:?}"));
        }
        if Instant::now() > end {
            return Err("the run shows no progress".into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_child(child: &mut Child, limit: Duration) -> Value {
    let end = Instant::now() + limit;
    loop {
        match child.try_wait() {
            Ok(Some(s)) => {
                return json!({"code": s.code(), "signal": std::os::unix::process::ExitStatusExt::signal(&s)})
            }
            Ok(None) if Instant::now() < end => std::thread::sleep(Duration::from_millis(20)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                return json!("killed: did not exit");
            }
        }
    }
}

/// Live processes with `id` among their arguments, with their executable's file name.
fn processes_of(id: &str) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        if !args.contains(&id.as_bytes()) || !alive(pid) {
            continue;
        }
        let exe = String::from_utf8_lossy(args[0]).into_owned();
        let name = Path::new(&exe)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        out.push((pid, name));
    }
    out
}

/// Not fully dead: a SIGKILLed process's leader is a zombie while its other threads, which
/// still hold its files (and its iceoryx2 node lock), exit.
fn alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        let zombie = s
            .rsplit_once(')')
            .is_some_and(|(_, r)| r.trim_start().starts_with(['Z', 'X']));
        let busy = |d: &str| {
            std::fs::read_dir(format!("/proc/{pid}/{d}"))
                .map(|e| e.count())
                .unwrap_or(0)
        };
        !zombie || busy("fd") > 0 || busy("task") > 1
    })
}

fn kill9(pid: i32) {
    // SAFETY: a plain kill(2) of a process of this soak's run.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let end = Instant::now() + Duration::from_secs(10);
    while alive(pid) && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn vm_rss_kb(pid: i32) -> Option<i64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// VmRSS (kB) of every process of the run, by executable name.
fn rss_of_run(id: &str) -> Value {
    let mut m = serde_json::Map::new();
    for (pid, name) in processes_of(id) {
        if let Some(kb) = vm_rss_kb(pid) {
            m.insert(name, json!(kb));
        }
    }
    Value::Object(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(s: &str) -> Result<Args, clap::Error> {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("soak").chain(s.split_whitespace())).map(|c| c.args)
    }

    #[test]
    fn options() {
        let o = parse("--minutes 0.5 --rate 2000 --restart-every 5").unwrap();
        assert_eq!((o.minutes, o.rate, o.restart_every), (0.5, 2000.0, 5.0));
        let o = parse("").unwrap();
        assert_eq!((o.minutes, o.rate), (10.0, 1000.0));
        assert!(parse("--minutes -1").is_err());
        assert!(parse("--rate").is_err());
        assert!(parse("--bogus").is_err());
        assert!(vm_rss_kb(std::process::id() as i32).is_some_and(|kb| kb > 0));
    }
}
