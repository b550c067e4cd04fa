//! `hil run` with the plant behind the UDP drive protocol (`[runtime.drive] backend = "udp"`),
//! the drive emulator spawned by the launcher: over loopback, and across a veth pair between
//! two network namespaces the test creates (skipped with a message where `ip netns` or root is
//! missing). Lockstep must reproduce `hil sim` (the emulator backend's reference) bit for bit:
//! same trajectory, same switching sequence. A realtime run with injected link faults must
//! report exactly what the emulator injected. Accounting only, no latency bound.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use std::net::{SocketAddr, UdpSocket};

use common::link::{json, path, run_id, same_run, scenario_copy, switches};
use common::netns::Netns;
use common::{hil, ok, read, TempDir};
use drive::frame::{crc32, Auth, Frame, Kind, FRAME_LEN, KEY_LEN, MAGIC, MODE_CST};
use runtime::ports::Ports;
use serde_json::Value;

/// A UDP port free on 127.0.0.1 right now.
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Runs `hil run --mode lockstep` on `udp_scenario` (through `prefix`, e.g. `ip netns exec`)
/// and `hil sim` on `sim_scenario`; asserts the same trajectory and switching sequence, and a
/// clean link.
fn lockstep_udp_equals_sim(
    tag: &str,
    prefix: &[&str],
    udp_scenario: &Path,
    sim_scenario: &Path,
    must_switch: bool,
) {
    lockstep_udp_equals_sim_attacked(tag, prefix, udp_scenario, sim_scenario, must_switch, None)
}

/// Where the attacker sends from and to.
struct Attack {
    /// The network namespace the attacker's socket lives in (`None`: this one).
    netns: Option<String>,
    drive: SocketAddr,
    runtime: SocketAddr,
}

/// A version 1 setpoint (84 bytes, valid CRC-32), as the old protocol accepted it.
fn v1_setpoint(seq: u64, tick: u64, word: u16, torque: f64) -> Vec<u8> {
    let mut b = vec![0u8; 84];
    b[0..4].copy_from_slice(&MAGIC.to_le_bytes());
    b[4] = 1;
    b[5] = 1;
    b[6..8].copy_from_slice(&word.to_le_bytes());
    b[8..16].copy_from_slice(&seq.to_le_bytes());
    b[16..24].copy_from_slice(&tick.to_le_bytes());
    b[40] = 10;
    b[48..56].copy_from_slice(&torque.to_le_bytes());
    let crc = crc32(&b[..80]);
    b[80..].copy_from_slice(&crc.to_le_bytes());
    b
}

/// A version 2 frame under a key the attacker made up.
fn forged(kind: Kind, seq: u64, tick: u64, word: u16, payload: [f64; 4]) -> Vec<u8> {
    let mut f = Frame::setpoint(1, seq, tick, word, MODE_CST, payload[0]);
    f.kind = kind;
    f.payload = payload;
    let mut b = [0u8; FRAME_LEN];
    f.encode(&Auth::mac(&[0xA5; KEY_LEN]), &mut b);
    b.to_vec()
}

/// The attacks: (datagrams to the drive, datagrams to the runtime).
fn attack_frames(k: u64) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let to_drive = vec![
        v1_setpoint(k, k + 400, 0x000F, 1e6),
        v1_setpoint(k + 1, k + 1_000_000_000_000, 0x000F, 1.0),
        forged(
            Kind::Setpoint,
            k + 1,
            k + 1_000_000_000_000,
            0x000F,
            [1.0; 4],
        ),
        v1_setpoint(k + 2, k, 0x0000, 0.0),
        forged(Kind::Setpoint, k + 3, k + 50, 0x000F, [f64::NAN; 4]),
        forged(Kind::Hello, 0, 0, 0, [0.0; 4]),
        vec![0xFF; 7],
        vec![],
    ];
    let to_runtime = vec![
        forged(Kind::State, 1 << 63, k + 1, 0x0027, [1e3; 4]),
        forged(Kind::State, k, k, 0x0027, [21_465.0; 4]),
        v1_setpoint(k, k, 0x0027, 1.0),
        vec![1, 2, 3],
        vec![],
    ];
    (to_drive, to_runtime)
}

/// Starts the attacker: once the run has written `rows` trajectory rows (the session is open,
/// the run goes on), it sends `bursts` bursts of the attack frames and returns how many it sent
/// to the drive and to the runtime, and whether it saw an answer.
fn start_attacker(
    a: &Attack,
    run_dir: PathBuf,
    bursts: u64,
) -> std::thread::JoinHandle<(u64, u64, bool)> {
    let (netns, drive, runtime) = (a.netns.clone(), a.drive, a.runtime);
    std::thread::spawn(move || {
        if let Some(ns) = netns {
            let f = std::fs::File::open(format!("/var/run/netns/{ns}")).expect("netns file");
            // SAFETY: a valid fd; setns moves only this thread into the namespace.
            let r = unsafe { libc::setns(std::os::fd::AsRawFd::as_raw_fd(&f), libc::CLONE_NEWNET) };
            assert_eq!(r, 0, "setns: {}", std::io::Error::last_os_error());
        }
        let sock = UdpSocket::bind(SocketAddr::new(runtime.ip(), 0)).expect("attacker socket");
        let traj = run_dir.join("trajectory.csv");
        let t0 = std::time::Instant::now();
        while std::fs::metadata(&traj).map(|m| m.len()).unwrap_or(0) < 64 * 1024 {
            assert!(t0.elapsed().as_secs() < 60, "the run never started");
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let (mut nd, mut nr) = (0, 0);
        for b in 0..bursts {
            let (d, r) = attack_frames(1000 + 100 * b);
            for f in d {
                sock.send_to(&f, drive).expect("send to the drive");
                nd += 1;
            }
            for f in r {
                sock.send_to(&f, runtime).expect("send to the runtime");
                nr += 1;
            }
        }
        sock.set_read_timeout(Some(std::time::Duration::from_millis(200)))
            .unwrap();
        let mut buf = [0u8; 256];
        let answered = sock.recv_from(&mut buf).is_ok();
        (nd, nr, answered)
    })
}

fn lockstep_udp_equals_sim_attacked(
    tag: &str,
    prefix: &[&str],
    udp_scenario: &Path,
    sim_scenario: &Path,
    must_switch: bool,
    attack: Option<&Attack>,
) {
    let tmp = TempDir::new(tag);
    let (d_run, d_sim) = (tmp.join("run"), tmp.join("sim"));
    let id = run_id(tag);
    let attacker = attack.map(|a| start_attacker(a, d_run.clone(), 10));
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
    let sent = attacker.map(|a| a.join().expect("attacker thread"));

    let (s_run, s_sim) = same_run(tag, &d_run, &d_sim);
    if must_switch {
        let whys: Vec<String> = switches(&s_sim).into_iter().map(|(_, _, w)| w).collect();
        // Issue 12: with the regional bank and the fault-episode rule the demo prunes nothing
        // (Algorithm 2 equals Algorithm 1 on it; pruning is tested in supervisor/tests); it ends
        // on the last candidate, applied with no dwell limit.
        for why in ["detected", "dwell-expired", "accepted", "last-candidate"] {
            assert!(
                whys.iter().any(|w| w == why),
                "{tag}: no `{why}` switch: {whys:?}"
            );
        }
    }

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
    // Attacked: every foreign datagram counted exactly, on both sides, none answered; the
    // trajectory (checked above) is the unattacked one.
    let (to_drive, to_runtime, answered) = sent.unwrap_or((0, 0, false));
    assert!(!answered, "{tag}: the attacker got an answer");
    assert_eq!(
        c["dropped"]["foreign_source"].as_u64(),
        Some(to_drive),
        "{c}"
    );
    assert_eq!(
        d["dropped"]["foreign_source"].as_u64(),
        Some(to_runtime),
        "{d}"
    );
    for side in [&c["dropped"], &d["dropped"]] {
        let total: u64 = side
            .as_object()
            .expect("drops")
            .values()
            .map(|v| v.as_u64().expect("count"))
            .sum();
        assert_eq!(
            total,
            side["foreign_source"].as_u64().unwrap(),
            "{tag}: {side}"
        );
    }
    if sent.is_some() {
        assert!(to_drive > 0 && to_runtime > 0);
        eprintln!(
            "{tag}: attack counted: drive {}, runtime {}",
            c["dropped"], d["dropped"]
        );
    }
    for k in [
        "setpoints_saturated",
        "setpoints_non_finite",
        "commands_illegal",
    ] {
        assert_eq!(c[k].as_u64(), Some(0), "{k}: {c}");
    }
    assert_eq!(c["sessions_opened"].as_u64(), Some(1), "{c}");
    assert_eq!(c["setpoints_applied"].as_u64(), Some(ticks), "{c}");
    assert_eq!(c["ticks"].as_u64(), Some(ticks), "{c}");
    assert_eq!(c["ended_by"], "end frame", "{c}");
    for k in [
        "setpoints_corrupted",
        "setpoints_stale",
        "setpoints_lost",
        "watchdog_trips",
    ] {
        assert_eq!(c[k].as_u64(), Some(0), "{k}: {c}");
    }
    let procs = s_run["runtime"]["processes"].as_array().expect("processes");
    assert_eq!(
        procs.len(),
        4,
        "the drive emulator is one of the run's processes"
    );
    assert!(
        procs.iter().all(|p| p["ok"] == Value::Bool(true)),
        "{procs:?}"
    );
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
        "6.0",
        &udp_table(&format!("127.0.0.1:{port}"), "127.0.0.1:0", None),
        "udp.toml",
    );
    let sim = scenario_copy(&tmp, "paper-case1.toml", "6.0", "", "sim.toml");
    // The paper's case 1 is handled by the initial controller: the sequence is "no switch".
    lockstep_udp_equals_sim("udp-lo", &[], &udp, &sim, false);
}

#[test]
fn udp_loopback_lockstep_under_attack_equals_sim() {
    let tmp = TempDir::new("udp-lo-attack-scn");
    let (port, rport) = (free_port(), free_port());
    let (drive, runtime): (SocketAddr, SocketAddr) = (
        format!("127.0.0.1:{port}").parse().unwrap(),
        format!("127.0.0.1:{rport}").parse().unwrap(),
    );
    let udp = scenario_copy(
        &tmp,
        "paper-case1.toml",
        "20.0",
        &udp_table(&drive.to_string(), &runtime.to_string(), None),
        "udp.toml",
    );
    let sim = scenario_copy(&tmp, "paper-case1.toml", "20.0", "", "sim.toml");
    let attack = Attack {
        netns: None,
        drive,
        runtime,
    };
    lockstep_udp_equals_sim_attacked("udp-lo-attack", &[], &udp, &sim, false, Some(&attack));
}

/// Two network namespaces joined by a veth pair, removed on drop.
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
    for (shipped, tag, must_switch) in [
        ("paper-case1.toml", "udp-veth-paper", false),
        ("demo-case2-switching.toml", "udp-veth-demo", true),
    ] {
        let udp = scenario_copy(&tmp, shipped, "3.0", &table, &format!("{tag}-udp.toml"));
        let sim = scenario_copy(&tmp, shipped, "3.0", "", &format!("{tag}-sim.toml"));
        lockstep_udp_equals_sim(tag, &prefix, &udp, &sim, must_switch);
    }
    // Under attack from a third address on the runtime's side of the wire.
    let (drive, runtime): (SocketAddr, SocketAddr) = (
        format!("10.77.{}.2:9000", ns.subnet).parse().unwrap(),
        format!("10.77.{}.1:{}", ns.subnet, free_port())
            .parse()
            .unwrap(),
    );
    let table = udp_table(&drive.to_string(), &runtime.to_string(), Some(&ns.b));
    let udp = scenario_copy(&tmp, "paper-case1.toml", "20.0", &table, "attack-udp.toml");
    let sim = scenario_copy(&tmp, "paper-case1.toml", "20.0", "", "attack-sim.toml");
    let attack = Attack {
        netns: Some(ns.a.clone()),
        drive,
        runtime,
    };
    lockstep_udp_equals_sim_attacked("udp-veth-attack", &prefix, &udp, &sim, false, Some(&attack));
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
    let out = hil([
        "run",
        "--allow-fail",
        path(&scn),
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
    ]);
    let text = ok(&out);
    let s = json(&dir.join("summary.json"));
    let d = &s["runtime"]["plant"]["counters"]["drive"];
    let emu = &s["runtime"]["drive_emulator"]["counters"];
    let inj = &emu["injected"];
    let n = |v: &Value, k: &str| {
        v[k].as_u64()
            .unwrap_or_else(|| panic!("{k} missing in {v}"))
    };
    // The link's counters are printed at the end of the run, both ends, as recorded.
    let runtime_end = format!(
        "udp link, runtime end: frames sent {}, ok {}, lost {}, late {}, reordered {}, duplicated {}, corrupted {},",
        n(d, "frames_sent"),
        n(d, "frames_ok"),
        n(d, "frames_lost"),
        n(d, "frames_late"),
        n(d, "frames_reordered"),
        n(d, "frames_duplicated"),
        n(d, "frames_corrupted"),
    );
    assert!(
        text.contains(&runtime_end),
        "{runtime_end}\nnot in:\n{text}"
    );
    let drive_end = format!(
        "udp link, drive end: setpoints received {}, applied {}, lost {},",
        n(emu, "setpoints_received"),
        n(emu, "setpoints_applied"),
        n(emu, "setpoints_lost"),
    );
    assert!(text.contains(&drive_end), "{drive_end}\nnot in:\n{text}");
    if n(&emu["dropped"], "unauthenticated") > 0 {
        assert!(text.contains("unauthenticated "), "{text}");
    }
    assert!(
        n(inj, "dropped") + n(inj, "corrupted") + n(inj, "duplicated") > 0,
        "{inj}"
    );
    assert_eq!(
        n(d, "frames_lost"),
        n(inj, "dropped"),
        "runtime {d}\nemulator {emu}"
    );
    assert_eq!(
        n(d, "frames_corrupted"),
        n(inj, "corrupted"),
        "runtime {d}\nemulator {emu}"
    );
    assert_eq!(
        n(d, "frames_duplicated"),
        n(inj, "duplicated"),
        "runtime {d}\nemulator {emu}"
    );
    assert_eq!(
        n(emu, "setpoints_corrupted"),
        n(inj, "rx_corrupted"),
        "{emu}"
    );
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

#[test]
fn bad_drive_config_is_refused_at_its_key() {
    let tmp = TempDir::new("udp-bad");
    for (extra, key, what) in [
        ("[runtime.drive]\nbackend = \"udp\"\n", "runtime.drive.backend", "address"),
        ("[runtime.drive]\nbackend = \"can\"\n", "runtime.drive.backend", "unknown drive backend"),
        (
            "[runtime.drive]\nbackend = \"udp\"\naddress = \"10.77.0.2\"\n",
            "runtime.drive.address",
            "ip:port",
        ),
        ("[runtime.drive]\ntorque_limit = -1.0\n", "runtime.drive.torque_limit", "positive"),
        ("[runtime.drive]\nwatchdog_periods = 0\n", "runtime.drive.watchdog_periods", "at least"),
        (
            "[runtime.drive]\nbackend = \"udp\"\naddress = \"127.0.0.1:1\"\n[runtime.drive.faults]\ndrop = 1.5\n",
            "runtime.drive.faults.drop",
            "[0, 1]",
        ),
    ] {
        let scn = scenario_copy(&tmp, "paper-case1.toml", "1.0", extra, "bad.toml");
        let err = common::bad_input(&hil(["sim", path(&scn)]));
        assert!(
            err.contains(&format!("key `{key}`")) && err.contains(what) && err.contains("bad.toml:"),
            "{extra}: {err}"
        );
    }
}

#[test]
fn torque_limit_saturates_and_counts() {
    let tmp = TempDir::new("torque-limit");
    let scn = scenario_copy(
        &tmp,
        "paper-case1.toml",
        "1.0",
        "[runtime.drive]\ntorque_limit = 0.5\n",
        "limited.toml",
    );
    let dir = tmp.join("run");
    let id = run_id("torque-limit");
    ok(&hil([
        "run",
        path(&scn),
        "--mode",
        "lockstep",
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
    ]));
    let s = json(&dir.join("summary.json"));
    let c = &s["runtime"]["plant"]["counters"];
    assert_eq!(c["torques_applied"].as_u64(), Some(1000), "{c}");
    assert_eq!(c["torque_limit"].as_f64(), Some(0.5), "{c}");
    let sat = c["torques_saturated"].as_u64().expect("torques_saturated");
    assert!(sat > 0 && sat <= 1000, "{c}");
    // The bank's torques exceeded the limit (the first states are large).
    let traj = read(&dir.join("trajectory.csv"));
    assert!(traj.lines().count() > 1);
    assert!(Ports::run_files(&id).is_empty());
}

#[test]
fn udp_realtime_link_cut_trips_the_watchdog_and_the_runtime_reports_it() {
    let tmp = TempDir::new("udp-cut");
    let port = free_port();
    // The runtime's own safe state (consecutive misses) is kept out of the way: only the
    // drive's fault may stop the torque here.
    let table = "[runtime]\nsafe_state_after = 1000000\n\n".to_string()
        + &udp_table(&format!("127.0.0.1:{port}"), "127.0.0.1:0", None)
        + "watchdog_periods = 5\n\n[runtime.drive.faults]\ncut_after_tick = 500\ncut_ms = 50.0\n";
    let scn = scenario_copy(&tmp, "paper-case1.toml", "1.5", &table, "cut.toml");
    let dir = tmp.join("run");
    let id = run_id("udp-cut");
    ok(&hil([
        "run",
        "--allow-fail",
        path(&scn),
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
    ]));
    let s = json(&dir.join("summary.json"));
    let plant = &s["runtime"]["plant"]["counters"];
    let d = &plant["drive"];
    let emu = &s["runtime"]["drive_emulator"]["counters"];
    // The drive tripped (at the cut, or earlier if this machine stalled the loop for more than
    // 5 periods) and applied no setpoint after it.
    let trips = emu["watchdog_trip_ticks"].as_array().expect("trip ticks");
    assert!(!trips.is_empty(), "no watchdog trip: {emu}");
    let trip = trips[0].as_u64().unwrap();
    assert!(trip <= 501, "first trip at {trip}: {emu}");
    assert!(emu["setpoints_applied"].as_u64().unwrap() <= trip, "{emu}");
    assert_eq!(emu["power_state"], "fault", "{emu}");
    assert!(emu["injected"]["cut"].as_u64().unwrap() > 0, "{emu}");
    // The runtime saw the fault, went to its safe state and says so.
    assert!(d["fault_frames"].as_u64().unwrap() > 0, "{d}");
    assert_eq!(d["power_state"], "fault", "{d}");
    assert_eq!(d["error_code"].as_u64(), Some(0x8130), "{d}");
    let at = plant["drive_fault_at"].as_u64().expect("drive_fault_at");
    assert!(
        at >= trip,
        "runtime saw the fault at {at}, before the trip at {trip}"
    );
    assert!(
        plant["safe_state_at"].as_u64().is_some_and(|t| t <= at),
        "{plant}"
    );
    assert!(
        d["states_missed"].as_u64().unwrap() > 0,
        "the cut cost states: {d}"
    );
    assert!(Ports::run_files(&id).is_empty());
}

#[test]
fn a_busy_drive_port_fails_before_the_run_directory_exists() {
    let tmp = TempDir::new("udp-busy");
    let squatter = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let addr = squatter.local_addr().unwrap();
    let table = udp_table(&addr.to_string(), "127.0.0.1:0", None);
    let scn = scenario_copy(&tmp, "paper-case1.toml", "1.0", &table, "busy.toml");
    let dir = tmp.join("run");
    let out = hil(["run", path(&scn), "--mode", "lockstep", "--out", path(&dir)]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&addr.to_string()) && err.contains("in use"),
        "{err}"
    );
    assert!(!dir.exists(), "a run directory was left behind");
}

#[test]
fn a_lost_drive_is_named_with_its_address_and_last_frame() {
    // The drive emulator started by hand (no spawn_emulator), killed in the middle of a
    // lockstep run: the plant's error names the drive, its address and the last frame seen,
    // and the whole run ends within the launcher's grace period (the plant's telemetry kept).
    let tmp = TempDir::new("udp-lost");
    let port = free_port();
    let key = tmp.join("link.key");
    drive::session::write_key(&key).expect("key");
    let table = format!(
        "[runtime]\npeer_timeout_ms = 300.0\n\n[runtime.drive]\nbackend = \"udp\"\naddress = \"127.0.0.1:{port}\"\nlocal = \"127.0.0.1:0\"\nkey_file = {:?}\n",
        path(&key)
    );
    let scn = scenario_copy(&tmp, "paper-case1.toml", "600.0", &table, "lost.toml");
    let dir = tmp.join("run");
    let emu_dir = tmp.join("emu");
    let mut emu = Command::new(env!("CARGO_BIN_EXE_drive-emulator"))
        .args(["--scenario", path(&scn), "--out", path(&emu_dir)])
        .args(["--mode", "lockstep"])
        .spawn()
        .expect("start the drive emulator");
    let id = run_id("udp-lost");
    let run = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["run", path(&scn), "--mode", "lockstep"])
        .args(["--out", path(&dir), "--run-id", id.as_str()])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("hil runs");
    let traj = dir.join("trajectory.csv");
    let t0 = std::time::Instant::now();
    while std::fs::metadata(&traj).map(|m| m.len()).unwrap_or(0) < 64 * 1024 {
        assert!(t0.elapsed().as_secs() < 60, "the run never started");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    emu.kill().expect("kill the drive");
    let _ = emu.wait();
    let out = run.wait_with_output().expect("hil ends");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("the udp drive at 127.0.0.1:{port}"))
            && err.contains("last frame seen from it: State frame for tick"),
        "{err}"
    );
    // The plant ended by itself (its report exists): nobody was killed for overstaying.
    let plant = json(&dir.join("plant-emulator.json"));
    assert!(
        plant["error"]
            .as_str()
            .is_some_and(|e| e.contains("drive link lost")),
        "{plant}"
    );
    assert!(!err.contains("SIGKILL"), "{err}");
    assert!(Ports::run_files(&id).is_empty(), "run files left behind");
}

#[test]
fn plaintext_runs_only_when_asked_and_says_so() {
    let tmp = TempDir::new("udp-plain");
    let port = free_port();
    let table = udp_table(&format!("127.0.0.1:{port}"), "127.0.0.1:0", None) + "plaintext = true\n";
    let scn = scenario_copy(&tmp, "paper-case1.toml", "1.0", &table, "plain.toml");
    let dir = tmp.join("run");
    let id = run_id("udp-plain");
    let out = hil([
        "run",
        path(&scn),
        "--mode",
        "lockstep",
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
    ]);
    ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    // Both ends print the warning at start.
    assert_eq!(err.matches("PLAINTEXT mode (lab only)").count(), 2, "{err}");
    assert!(!dir.join("drive.key").exists());
    let s = json(&dir.join("summary.json"));
    assert_eq!(
        s["runtime"]["drive_emulator"]["counters"]["plaintext"],
        true
    );
    // With a key file too: refused at its key.
    let both = udp_table(&format!("127.0.0.1:{port}"), "127.0.0.1:0", None)
        + "plaintext = true\nkey_file = \"k\"\n";
    let scn = scenario_copy(&tmp, "paper-case1.toml", "1.0", &both, "both.toml");
    let err = common::bad_input(&hil(["run", path(&scn), "--out", path(&tmp.join("x"))]));
    assert!(err.contains("key `runtime.drive.plaintext`"), "{err}");
}
