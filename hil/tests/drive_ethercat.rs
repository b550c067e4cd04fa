//! `hil run` with the plant as an EtherCAT MainDevice (`[runtime.drive] backend =
//! "ethercat"`) and the launcher's `ethercat-emulator` as the SubDevice, across a veth pair
//! between two network namespaces the test creates (skipped with a message where `ip netns` or
//! root is missing, or the emulator binary is not built). Lockstep must reproduce `hil sim`
//! bit for bit on the shipped EtherCAT scenarios; injected link faults are counted exactly on
//! both sides; a foreign SubDevice is refused; a dead MainDevice's torque is removed by the
//! SubDevice's sync-manager watchdog. Accounting only, no latency bound.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::link::{json, path, run_id, same_run, scenario_copy};
use common::netns::Netns;
use common::{hil, ok, read, replace_once, TempDir};
use runtime::ports::Ports;
use serde_json::Value;

/// The emulator binary, built beside `hil` (`cargo build -p hil`), if it is.
fn emulator_built() -> bool {
    Path::new(env!("CARGO_BIN_EXE_hil"))
        .with_file_name("ethercat-emulator")
        .is_file()
}

/// Two namespaces and the emulator, or why the test cannot run here.
fn setup(test: &str) -> Option<Netns> {
    if !emulator_built() {
        eprintln!("SKIPPED {test}: the ethercat-emulator binary is not built");
        return None;
    }
    match Netns::create() {
        Ok(n) => Some(n),
        Err(e) => {
            eprintln!(
                "SKIPPED {test}: cannot create network namespaces ({e}); needs root and `ip netns`"
            );
            None
        }
    }
}

/// A copy of a shipped EtherCAT scenario with the test's veth pair: the MainDevice on `va` (in
/// namespace `a`), the spawned emulator on `vb` in namespace `b`; `extra` appended to its
/// `[runtime.drive]` table.
fn ethercat_copy(
    tmp: &TempDir,
    ns: &Netns,
    shipped: &str,
    duration: &str,
    extra: &str,
    name: &str,
) -> PathBuf {
    let p = scenario_copy(tmp, shipped, duration, "", name);
    let text = read(&p);
    let text = replace_once(
        &text,
        "interface = \"hilecat0\"",
        &format!("interface = {:?}", ns.va),
    );
    let text = replace_once(
        &text,
        "emulator_interface = \"hilecat1\"",
        &format!(
            "emulator_interface = {:?}\nemulator_netns = {:?}\n{extra}",
            ns.vb, ns.b
        ),
    );
    std::fs::write(&p, text).expect("write the scenario copy");
    p
}

/// `hil run` inside namespace `a` (the MainDevice's side).
fn hil_run_in(
    ns: &Netns,
    scenario: &Path,
    mode: &str,
    out: &Path,
    id: &str,
) -> std::process::Output {
    Command::new("ip")
        .args(["netns", "exec", ns.a.as_str()])
        .arg(env!("CARGO_BIN_EXE_hil"))
        .args(["run", path(scenario), "--mode", mode])
        .args(["--out", path(out), "--run-id", id])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("hil runs")
}

fn n(v: &Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("`{k}` is not a count: {v}"))
}

#[test]
fn ethercat_veth_netns_lockstep_equals_sim_paper_and_switching() {
    let Some(ns) = setup("ethercat_veth_netns_lockstep") else {
        return;
    };
    let tmp = TempDir::new("ecat-veth");
    for (shipped, plain, tag) in [
        (
            "paper-case1-ethercat.toml",
            "paper-case1.toml",
            "ecat-paper",
        ),
        (
            "demo-case2-switching-ethercat.toml",
            "demo-case2-switching.toml",
            "ecat-demo",
        ),
    ] {
        let ecat = ethercat_copy(&tmp, &ns, shipped, "3.0", "", &format!("{tag}.toml"));
        let sim = scenario_copy(&tmp, plain, "3.0", "", &format!("{tag}-sim.toml"));
        let (d_run, d_sim) = (tmp.join(tag), tmp.join(&format!("{tag}-sim")));
        let id = run_id(tag);
        ok(&hil_run_in(&ns, &ecat, "lockstep", &d_run, id.as_str()));
        ok(&hil(["sim", path(&sim), "--out", path(&d_sim)]));
        let (s_run, s_sim) = same_run(tag, &d_run, &d_sim);
        let ticks = n(&s_sim, "ticks");
        let plant = &s_run["runtime"]["plant"]["counters"];
        let d = &plant["drive"];
        assert_eq!(d["backend"], "ethercat", "{d}");
        assert_eq!(s_run["runtime"]["drive_backend"], "ethercat");
        assert_eq!(n(plant, "states_published"), ticks, "{plant}");
        assert_eq!(n(plant, "torques_applied"), ticks, "{plant}");
        // Every tick's state plus the final one, nothing else.
        assert_eq!(n(d, "frames_ok"), ticks + 1, "{d}");
        for k in [
            "frames_lost",
            "frames_corrupted",
            "working_counter_errors",
            "subdevice_not_op",
            "states_missed",
            "states_out_of_bounds",
            "fault_frames",
        ] {
            assert_eq!(n(d, k), 0, "{k}: {d}");
        }
        let emu = &s_run["runtime"]["drive_emulator"];
        assert_eq!(emu["ok"], Value::Bool(true), "{emu}");
        let procs = s_run["runtime"]["processes"].as_array().expect("processes");
        assert_eq!(procs.len(), 4, "the emulator is one of the run's processes");
        assert!(
            procs.iter().all(|p| p["ok"] == Value::Bool(true)),
            "{procs:?}"
        );
        assert!(Ports::run_files(&id).is_empty(), "run files left behind");
        eprintln!("{tag}: drive {d}\nemulator {emu}");
    }
}

#[test]
fn a_foreign_subdevice_is_refused_before_it_is_configured() {
    let Some(ns) = setup("a_foreign_subdevice_is_refused") else {
        return;
    };
    let tmp = TempDir::new("ecat-foreign");
    // The emulator is vendor 0x0E7C product 1: a scenario expecting another drive.
    let scn = ethercat_copy(
        &tmp,
        &ns,
        "paper-case1-ethercat.toml",
        "1.0",
        "vendor_id = 0x00000002\nproduct_code = 0x044C2C52\n",
        "foreign.toml",
    );
    let out = hil_run_in(
        &ns,
        &scn,
        "lockstep",
        &tmp.join("run"),
        run_id("ecat-foreign").as_str(),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("vendor 0x00000E7C, product 0x00000001")
            && err.contains("not the drive configured")
            && err.contains("refusing"),
        "{err}"
    );
}

#[test]
fn bad_ethercat_config_is_refused_at_its_key() {
    let tmp = TempDir::new("ecat-bad");
    let base = "[runtime.drive]\nbackend = \"ethercat\"\n";
    for (extra, key, what) in [
        (base.to_string(), "runtime.drive.backend", "interface"),
        (
            format!("{base}interface = \"eth0/x\"\n"),
            "runtime.drive.interface",
            "not a network interface name",
        ),
        (
            format!("{base}interface = \"eth0\"\naddress = \"10.0.0.1:9000\"\n"),
            "runtime.drive.address",
            "only for backend = \"udp\"",
        ),
        (
            format!("{base}interface = \"eth0\"\nwatchdog_ms = 7000.0\n"),
            "runtime.drive.watchdog_ms",
            "6553.5",
        ),
        (
            format!("{base}interface = \"eth0\"\nobjects = \"float\"\n"),
            "runtime.drive.objects",
            "\"exact\" or \"integer\"",
        ),
        (
            format!("{base}interface = \"eth0\"\ncounts_per_rev = 4096.0\n"),
            "runtime.drive.counts_per_rev",
            "only with objects = \"integer\"",
        ),
        (
            format!("{base}interface = \"eth0\"\nspawn_emulator = true\n"),
            "runtime.drive.spawn_emulator",
            "emulator_interface",
        ),
        (
            format!("{base}interface = \"eth0\"\n[runtime.drive.faults]\nduplicate = 0.1\n"),
            "runtime.drive.faults.duplicate",
            "injects drop, delay, corrupt",
        ),
        (
            "[runtime.drive]\nbackend = \"udp\"\naddress = \"127.0.0.1:1\"\ninterface = \"eth0\"\n"
                .to_string(),
            "runtime.drive.interface",
            "only for backend = \"ethercat\"",
        ),
    ] {
        let scn = scenario_copy(&tmp, "paper-case1.toml", "1.0", &extra, "bad.toml");
        let err = common::bad_input(&hil(["sim", path(&scn)]));
        assert!(
            err.contains(&format!("key `{key}`"))
                && err.contains(what)
                && err.contains("bad.toml:"),
            "{extra}: {err}"
        );
    }
    // The integer objects read [theta_m, omega_m, theta_l, omega_l]: not a two-mass state.
    let cfg = common::workspace().join("config");
    let text = common::read(&cfg.join("scenarios/two-mass-shaft-stiffness.toml"))
        .replace("\"../two-mass/", &format!("\"{}/two-mass/", path(&cfg)));
    let scn = tmp.join("bad.toml");
    let extra = format!("{base}interface = \"eth0\"\nobjects = \"integer\"\n");
    std::fs::write(&scn, format!("{text}\n{extra}")).expect("write the scenario copy");
    let err = common::bad_input(&hil(["sim", path(&scn)]));
    assert!(
        err.contains("key `runtime.drive.objects`")
            && err.contains("[phi, omega_m, omega_l]")
            && err.contains("bad.toml:"),
        "{err}"
    );
}

#[test]
fn ethercat_realtime_link_faults_are_counted_exactly_as_injected() {
    let Some(ns) = setup("ethercat_realtime_link_faults") else {
        return;
    };
    let tmp = TempDir::new("ecat-faults");
    let scn = ethercat_copy(
        &tmp,
        &ns,
        "paper-case1-ethercat.toml",
        "3.0",
        "[runtime.drive.faults]\ndrop = 0.01\ncorrupt = 0.01\nrx_drop = 0.01\nrx_corrupt = 0.01\nseed = 5\n",
        "faults.toml",
    );
    let d_run = tmp.join("run");
    let id = run_id("ecat-faults");
    let out = hil_run_in(&ns, &scn, "realtime", &d_run, id.as_str());
    // A loaded machine may miss deadlines (the verdict): the accounting must hold anyway.
    let _ = out;
    let s = json(&d_run.join("summary.json"));
    let d = &s["runtime"]["plant"]["counters"]["drive"];
    let emu = &s["runtime"]["drive_emulator"]["counters"];
    let inj = &emu["injected"];
    eprintln!("drive {d}\ninjected {inj}");
    let (dropped, corrupted, rx_dropped, rx_corrupted) = (
        n(inj, "dropped"),
        n(inj, "corrupted"),
        n(inj, "rx_dropped"),
        n(inj, "rx_corrupted"),
    );
    assert!(
        dropped > 0 && corrupted > 0 && rx_dropped > 0 && rx_corrupted > 0,
        "{inj}"
    );
    // A frame that never came back (answer dropped, request dropped or failing the frame
    // check) is a lost frame; an answer with a working counter altered is a wrong one. In
    // realtime an exchange gives up after half a period: a reply later than that (a loaded
    // machine's scheduling) is lost to its exchange and counted late when it arrives, even
    // when its working counter was altered (ethercrab cannot match it to read it). A reply
    // to the last exchange may still be on its way when the run ends: that one is lost and
    // never counted late.
    let (lost, wkc, late) = (
        n(d, "frames_lost"),
        n(d, "working_counter_errors"),
        n(d, "frames_late"),
    );
    let never_back = dropped + rx_dropped + rx_corrupted;
    assert!(
        lost == never_back + late || lost == never_back + late + 1,
        "lost frames are the injected ones plus the late ones: {d}\n{inj}"
    );
    let tail = lost - never_back - late;
    assert!(
        wkc <= corrupted && corrupted - wkc <= late + tail,
        "each altered answer is a working counter error or came late: {d}\n{inj}"
    );
    assert_eq!(n(d, "frames_corrupted"), 0, "{d}");
    // No torque the MainDevice did not send was applied, none non-finite, no illegal command.
    let drv = &s["runtime"]["drive_emulator"]["drive"];
    for k in ["setpoints_non_finite", "commands_illegal", "tick_jumps"] {
        assert!(
            drv[k].is_u64(),
            "{k} missing from the emulator's report: {drv}"
        );
        assert_eq!(n(drv, k), 0, "{k}: {drv}");
    }
    assert!(Ports::run_files(&id).is_empty(), "run files left behind");
}

/// The integer CiA 402 objects (what a real drive maps: no tick, no REAL64 state) closing the
/// loop in realtime: every state the plant used came through 0x6064 / 0x606C / 0x60E4:01 /
/// 0x60E5:01 in encoder increments (so each is a whole number of increments), scaled back to
/// the model's units (the first one near x0), and the torque went out as 0x6071 per mille.
#[test]
fn ethercat_realtime_integer_objects_close_the_loop() {
    let Some(ns) = setup("ethercat_realtime_integer_objects") else {
        return;
    };
    let tmp = TempDir::new("ecat-integer");
    let scn = ethercat_copy(
        &tmp,
        &ns,
        "paper-case1-ethercat.toml",
        "2.0",
        "objects = \"integer\"\n",
        "integer.toml",
    );
    let d_run = tmp.join("run");
    let id = run_id("ecat-integer");
    // A loaded machine may miss deadlines (the verdict): the path must hold anyway.
    let _ = hil_run_in(&ns, &scn, "realtime", &d_run, id.as_str());
    let s = json(&d_run.join("summary.json"));
    let ticks = n(&s, "ticks");
    let d = &s["runtime"]["plant"]["counters"]["drive"];
    eprintln!("drive {d}");
    assert_eq!(d["backend"], "ethercat", "{d}");
    for k in [
        "subdevice_not_op",
        "states_out_of_bounds",
        "fault_frames",
        "frames_corrupted",
    ] {
        assert_eq!(n(d, k), 0, "{k}: {d}");
    }
    assert!(n(d, "frames_ok") >= ticks / 2, "{d}");
    let procs = s["runtime"]["processes"].as_array().expect("processes");
    assert!(
        procs.iter().all(|p| p["ok"] == Value::Bool(true)),
        "{procs:?}"
    );
    let drv = &s["runtime"]["drive_emulator"]["drive"];
    for k in ["setpoints_non_finite", "commands_illegal", "tick_jumps"] {
        assert!(
            drv[k].is_u64(),
            "{k} missing from the emulator's report: {drv}"
        );
        assert_eq!(n(drv, k), 0, "{k}: {drv}");
    }
    // One increment of the emulator's 2^22-count encoders (both sides: 0x608F), in rad.
    let q = std::f64::consts::TAU / 4_194_304.0;
    let csv = read(&d_run.join("trajectory.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let cols: Vec<usize> = ["theta_m", "omega_m", "theta_l", "omega_l"]
        .iter()
        .map(|c| {
            header
                .iter()
                .position(|h| h.starts_with(c))
                .unwrap_or_else(|| panic!("no column {c} in {header:?}"))
        })
        .collect();
    let mut rows = 0;
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let x: Vec<f64> = cols
            .iter()
            .map(|&c| f[c].parse().expect("a float"))
            .collect();
        if x.iter().any(|v| !v.is_finite()) {
            continue; // a late tick's gap
        }
        if i == 0 {
            // Near x0 = [1, 0.4, 0.5, 0.1]: the scaling back to rad and rad/s is right. The
            // SubDevice's plant ran from OP entry, some ms before tick 0, on zero torque, so
            // the fast motor velocity has moved (measured -0.16); a wrong scale would be off
            // by orders of magnitude.
            let tol = [0.05, 1.0, 0.05, 1.0];
            for ((v, x0), tol) in x.iter().zip([1.0, 0.4, 0.5, 0.1]).zip(tol) {
                assert!((v - x0).abs() < tol, "x(0) = {x:?}");
            }
        }
        for v in &x {
            let incr = v / q;
            assert!(
                (incr - incr.round()).abs() < 1e-6,
                "row {i}: {v} is not a whole number of increments ({x:?})"
            );
        }
        rows += 1;
    }
    assert!(rows as u64 >= ticks / 2, "{rows} rows of {ticks} ticks");
    assert!(Ports::run_files(&id).is_empty(), "run files left behind");
}

/// The pids of this run's processes named `binary` (their command line carries the run id).
fn pids_of(binary: &str, run_id: &str) -> Vec<i32> {
    let mut pids = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        let named = args.first().is_some_and(|a| a.ends_with(binary.as_bytes()));
        if named && args.contains(&run_id.as_bytes()) {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn the_watchdog_removes_torque_after_the_maindevice_is_killed() {
    let Some(ns) = setup("the_watchdog_removes_torque") else {
        return;
    };
    let tmp = TempDir::new("ecat-wd");
    // The emulator is started by hand (not by the launcher, which would stop it with the run).
    let p = scenario_copy(&tmp, "paper-case1-ethercat.toml", "30.0", "", "wd.toml");
    let text = read(&p);
    let text = replace_once(
        &text,
        "interface = \"hilecat0\"",
        &format!("interface = {:?}", ns.va),
    );
    let text = replace_once(&text, "spawn_emulator = true", "spawn_emulator = false");
    let text = replace_once(&text, "emulator_interface = \"hilecat1\"\n", "");
    let watchdog_ns = text
        .lines()
        .find_map(|l| l.strip_prefix("watchdog_ms = "))
        .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
        .map(|ms| (ms * 1e6) as u64)
        .expect("watchdog_ms in the scenario");
    std::fs::write(&p, text).unwrap();
    let d_emu = tmp.join("emu");
    let mut emulator = Command::new("ip")
        .args(["netns", "exec", ns.b.as_str()])
        .arg(Path::new(env!("CARGO_BIN_EXE_hil")).with_file_name("ethercat-emulator"))
        .args([
            "--scenario",
            path(&p),
            "--interface",
            &ns.vb,
            "--mode",
            "realtime",
        ])
        .args(["--out", path(&d_emu)])
        .spawn()
        .expect("the emulator starts");
    let id = run_id("ecat-wd");
    let mut run = Command::new("ip")
        .args(["netns", "exec", ns.a.as_str()])
        .arg(env!("CARGO_BIN_EXE_hil"))
        .args(["run", path(&p), "--mode", "realtime"])
        .args(["--out", path(&tmp.join("run")), "--run-id", id.as_str()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .spawn()
        .expect("hil runs");
    // Kill the MainDevice (the plant process) once it runs its cycle: trajectory rows on disk
    // (the supervisor's writer flushes every few kB), so the bus is in OP and the sync
    // manager's watchdog armed. The plant's .hlog only says the process started, before the
    // bus scan, which a slow machine may stretch past any fixed wait.
    let t0 = std::time::Instant::now();
    let traj = tmp.join("run").join("trajectory.csv");
    let plant = loop {
        let pids = pids_of("plant-emulator", id.as_str());
        let rows = std::fs::read_to_string(&traj)
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if let (Some(pid), true) = (pids.first(), rows > 10) {
            break *pid;
        }
        assert!(
            t0.elapsed().as_secs() < 25,
            "the loop never ran (plant pids {pids:?}, {rows} trajectory rows)"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    std::thread::sleep(std::time::Duration::from_millis(500));
    unsafe { libc::kill(plant, libc::SIGKILL) };
    let _ = run.wait();
    // Give the watchdog its time (50 ms) many times over, then end the emulator.
    std::thread::sleep(std::time::Duration::from_millis(1000));
    unsafe { libc::kill(emulator.id() as i32, libc::SIGTERM) };
    let _ = emulator.wait();
    let r = json(&d_emu.join("ethercat-emulator.json"));
    eprintln!("emulator: {r}");
    let drv = &r["drive"];
    assert_eq!(n(drv, "watchdog_trips"), 1, "{drv}");
    let c = &r["counters"];
    assert_eq!(c["al_status_code"].as_u64(), Some(0x001B), "{c}");
    assert_eq!(c["al_state"], "safe-op", "{c}");
    // The ESC's own measure: from the last complete process-data write to the trip, never
    // less than the watchdog's time; and no torque integrated after it. (How much longer is a
    // figure of the machine, printed, not asserted; `drive/tests/ethercat_watchdog.rs` checks
    // it on a synthetic clock.)
    let silence = drv["watchdog_trip_silence_ns"]
        .as_array()
        .expect("silence per trip");
    assert_eq!(silence.len(), 1, "{drv}");
    let silence_ns = silence[0].as_u64().unwrap();
    assert!(
        silence_ns >= watchdog_ns,
        "tripped after {silence_ns} ns: {drv}"
    );
    assert_eq!(n(drv, "torque_while_tripped"), 0, "{drv}");
    eprintln!(
        "watchdog: torque removed {:.3} ms after the last setpoint (watchdog {} ms)",
        silence_ns as f64 / 1e6,
        watchdog_ns as f64 / 1e6
    );
}
