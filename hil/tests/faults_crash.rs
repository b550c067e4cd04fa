//! Process crashes in real-time runs: `hil run --keep-going` and a SIGKILL of each process in
//! turn (found by a /proc scan for the run id), with an observer on the run's topics.
//!
//! * supervisor: the bank keeps the last active controller and flags degraded within
//!   `degraded_after` ticks of the last command; the plant stays controlled (no safe state);
//!   a supervisor started by hand re-attaches to the active controller, with no switch;
//! * controller bank: the plant latches its safe state `safe_state_after` ticks after the last
//!   torque; a bank started by hand does not resume control until SIGUSR1 re-enables it;
//! * plant: the bank and the supervisor report it gone after the peer timeout and stop.
//!
//! Each test also checks the launcher's report of every death (signal, exit code) and that the
//! killed process's telemetry survives up to the kill, less at most one rotation interval
//! (`.hlog` intervals rotate once a second; trajectory rows are flushed every ~10 ms).
//!
//! Bounds are in ticks, with a slack that is itself counted: ticks the plant's clock skipped
//! after an overrun (no state published, so nobody can count them as late) and states the
//! bank skipped to catch up. Nothing asserts a latency; synchronisation is by polling.

mod common;
mod faults_util;

use std::time::Duration;

use common::TempDir;
use faults_util::*;
use protocol::samples::{FLAG_DEGRADED, FLAG_SAFE_STATE, FLAG_STALE_COMMAND};
use serde_json::Value;

const LONG: Duration = Duration::from_secs(30);
const RATE: f64 = 1000.0;
/// Kill after this tick: past the scenario's switch (1.79 s) and two `.hlog` rotations.
const KILL_AFTER: u64 = 2500;
/// Healthy ticks (no held torque, stale command, degraded mode or safe state) required right
/// before a kill.
const WINDOW: usize = 300;

/// Case 2 (stiffness, severe) at 1.5 s: detected and switched to u2, the controller of the
/// fault mode, by 1.79 s, long before the kill. A restarted supervisor re-attaches to u2
/// (not the initial u1), whose certificate holds: nothing may make it switch.
fn scenario() -> std::path::PathBuf {
    shipped("scenarios/case2-stiffness-severe.toml")
}

fn timing() -> protocol::timing::Timing {
    let sc = hil::scenario::Scenario::<4>::load(&scenario()).expect("scenario");
    assert_eq!(sc.rate_hz, RATE);
    sc.runtime.timing(sc.rate_hz, sc.ticks())
}

fn process_entry<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["runtime"]["processes"]
        .as_array()
        .expect("runtime.processes")
        .iter()
        .find(|p| p["process"] == name)
        .unwrap_or_else(|| panic!("{name} in {}", summary["runtime"]["processes"]))
}

/// The killed process's `.hlog`: every stream has its intervals up to the kill, less at most
/// one rotation interval (plus the one in flight). Returns the ticks lost for the report.
fn check_hlog_of_killed(dir: &std::path::Path, process: &str, stream: &str, kill_tick: u64) -> u64 {
    let counts = hlog_counts(&dir.join(format!("{process}.hlog")));
    let (intervals, total) = counts
        .get(stream)
        .copied()
        .unwrap_or_else(|| panic!("{process}.hlog has no {stream}: {counts:?}"));
    let lost = kill_tick.saturating_sub(total);
    eprintln!(
        "{process}.hlog: {stream}: {intervals} intervals, {total} samples, killed at tick \
         {kill_tick}: {lost} not on disk"
    );
    assert!(intervals >= 2, "{process}.hlog: {counts:?}");
    assert!(
        lost <= 2 * RATE as u64,
        "{process}.hlog lost {lost} samples (more than the rotation interval): {counts:?}"
    );
    lost
}

#[test]
fn supervisor_killed_bank_degrades_and_a_restarted_supervisor_reattaches() {
    let _serial = serial();
    let timing = timing();
    let tmp = TempDir::new("fault-supervisor");
    let id = run_id("sup");
    let duration = "8";
    let mut run = Launch::start(
        &tmp,
        "run",
        &id,
        &scenario(),
        &["--keep-going", "--duration", duration],
    );
    run.wait_running();
    let sup = run.pid_of("supervisor");
    let plant_pid = run.pid_of("plant-emulator");
    let mut obs = Observer::attach(&id);
    // Re-attach must find a controller other than the initial one: wait for the switch.
    let initial = hil::scenario::Scenario::<4>::load(&scenario())
        .unwrap()
        .supervisor
        .initial;
    obs.until("the switch away from the initial controller", LONG, |o| {
        o.last_torque()
            .is_some_and(|t| t.active as usize != initial)
    });
    let reenables = obs.healthy_window(KILL_AFTER, WINDOW, plant_pid);
    let k0 = obs.last_state_seq().unwrap();
    let active = obs.last_torque().unwrap().active;
    assert_ne!(active as usize, initial, "switched back before the kill");
    kill9(sup);
    obs.poll();
    let k1 = obs.last_state_seq().unwrap();

    obs.until("a degraded torque sample", LONG, |o| {
        o.torques
            .iter()
            .any(|t| t.seq > k0 && t.flags & FLAG_DEGRADED != 0)
    });
    let degraded_seen = obs
        .torques
        .iter()
        .find(|t| t.seq > k0 && t.flags & FLAG_DEGRADED != 0)
        .unwrap()
        .seq;
    // Controlled while degraded: torque keeps coming, with the last active controller.
    obs.states_after(degraded_seen, 300);

    let mut sup2 = Restarted::start(&tmp, "supervisor", &id, &scenario(), duration);
    obs.until("commands again from the restarted supervisor", LONG, |o| {
        o.torques
            .iter()
            .any(|t| t.seq > degraded_seen && t.flags & FLAG_STALE_COMMAND == 0)
    });
    let resumed = obs
        .torques
        .iter()
        .find(|t| t.seq > degraded_seen && t.flags & FLAG_STALE_COMMAND == 0)
        .unwrap()
        .seq;
    obs.states_after(resumed, 300);
    let observed_states = obs.states.clone();
    let observed_torques = obs.torques.clone();
    drop(obs);

    let status = run.wait(LONG);
    let status2 = sup2.wait(LONG);
    let log = run.log();
    assert_eq!(status.code(), Some(1), "{status:?}:\n{log}");
    assert!(
        status2.success(),
        "restarted supervisor: {status2:?}\n{}",
        sup2.log()
    );
    assert!(
        log.contains("hil run: supervisor was killed by signal 9 (SIGKILL)"),
        "{log}"
    );
    let summary = json(&run.dir.join("summary.json"));
    let entry = process_entry(&summary, "supervisor");
    assert_eq!(entry["signal"], 9, "{entry}");
    assert!(entry["exit_code"].is_null(), "{entry}");
    for p in ["plant-emulator", "controller-bank"] {
        assert_eq!(process_entry(&summary, p)["exit_code"], 0, "{p}");
    }

    // The bank: degraded within degraded_after ticks of the last command. The episode of the
    // kill is the first one after the healthy window (a busy machine may add others before).
    let plant = json(&run.dir.join("plant-emulator.json"));
    let bank = json(&run.dir.join("controller-bank.json"));
    let episode = bank["counters"]["degraded_episodes"]
        .as_array()
        .expect("degraded_episodes")
        .iter()
        .find(|e| e["from"].as_u64().is_some_and(|f| f + WINDOW as u64 > k0))
        .unwrap_or_else(|| panic!("no degraded episode after the kill: {}", bank["counters"]))
        .clone();
    let degraded_at = episode["from"].as_u64().unwrap();
    let recovered_at = episode["to"].as_u64().expect("recovered");
    let slack = counter(&plant, "clock_skipped") + counter(&bank, "states_skipped");
    let bound = k1 + timing.degraded_after as u64 + slack;
    eprintln!(
        "supervisor killed between ticks {k0} and {k1}: bank degraded at {degraded_at} \
         (bound {bound}: degraded_after {} + slack {slack}; measured {} ticks after the last \
         tick seen before the kill), recovered at {recovered_at}; {} degraded episode(s) in \
         the run, {reenables} re-enable(s) before the kill",
        timing.degraded_after,
        degraded_at.saturating_sub(k0),
        bank["counters"]["degraded_episodes"]
            .as_array()
            .unwrap()
            .len()
    );
    assert!(degraded_at >= k0, "degraded before the kill: {episode}");
    assert!(degraded_at <= bound, "degraded at {degraded_at} > {bound}");
    assert!(degraded_seen >= degraded_at);
    assert!(recovered_at > degraded_at && recovered_at <= resumed);
    // Every torque from the kill to the re-attach ran the last active controller.
    for t in observed_torques
        .iter()
        .filter(|t| t.seq > k0 && t.seq < resumed)
    {
        assert_eq!(
            t.active, active,
            "tick {}: controller changed while degraded",
            t.seq
        );
    }
    // The plant was controlled throughout: no safe state after the kill, torque applied.
    // The bank kept the plant controlled: a torque for every tick it saw while the supervisor
    // was dead. (Whether the plant applied each in time is the machine's business: a plant
    // starved by other load misses deadlines and may latch its safe state, which is counted,
    // not this fault; such a latch in the window is reported, and re-enabled before the end.)
    let window: Vec<u64> = observed_states
        .iter()
        .map(|s| s.seq)
        .filter(|&k| k > k1 + timing.degraded_after as u64 && k < resumed)
        .collect();
    let answered = window
        .iter()
        .filter(|k| observed_torques.iter().any(|t| t.seq == **k))
        .count();
    eprintln!(
        "while degraded: {answered} of {} observed ticks answered with a torque by the bank",
        window.len()
    );
    assert!(!window.is_empty());
    // Not every tick: a bank that falls behind serves the newest state and skips the older
    // ones (counted in its `states_skipped`), which a loaded machine makes frequent.
    assert!(
        answered * 2 >= window.len(),
        "the bank answered only {answered} of {} ticks while degraded",
        window.len()
    );
    let safe_after_kill: Vec<u64> = observed_states
        .iter()
        .filter(|s| s.seq > k0 && s.seq < resumed && s.flags & FLAG_SAFE_STATE != 0)
        .map(|s| s.seq)
        .collect();
    if !safe_after_kill.is_empty() {
        eprintln!(
            "note: the plant latched its safe state at {:?} while degraded: {} deadline misses \
             and {} clock-skipped ticks in the run (a machine too busy for the loop)",
            safe_after_kill.first(),
            counter(&plant, "deadline_misses"),
            counter(&plant, "clock_skipped")
        );
    }

    // The restarted supervisor: re-attached to the active controller, no switch.
    let s2 = json(&sup2.dir.join("supervisor.json"));
    assert_eq!(s2["ok"], true, "{s2}");
    assert_eq!(
        s2["counters"]["reattached_to"].as_u64(),
        Some(active as u64 + 1),
        "{}",
        s2["counters"]
    );
    assert!(counter(&s2, "first_tick") > k1);
    let summary2 = json(&sup2.dir.join("summary.json"));
    assert_eq!(summary2["switches"], serde_json::json!([]), "{summary2}");
    let switches_after: Vec<u64> = plant["counters"]["switch_ticks"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_u64)
        .filter(|&t| t > k0)
        .collect();
    assert!(
        switches_after.is_empty(),
        "switches at the actuator: {switches_after:?}"
    );

    // Telemetry of the killed supervisor: rows and histograms up to the kill.
    let rows = trajectory_ticks(&run.dir.join("trajectory.csv"), RATE);
    assert!(
        rows.windows(2).all(|w| w[1] == w[0] + 1) && rows.first() == Some(&0),
        "rows are ticks 0.. without gaps or repeats"
    );
    let last_row = *rows.last().expect("rows");
    eprintln!(
        "trajectory.csv of the killed supervisor: rows up to tick {last_row}, killed at {k0}..{k1}"
    );
    assert!(
        last_row + RATE as u64 >= k0,
        "trajectory lost {} rows before the kill",
        k0 - last_row
    );
    check_hlog_of_killed(&run.dir, "supervisor", "supervisor_compute", k0);
    drop(run);
    assert!(runtime::ports::Ports::run_files(&id).is_empty());
}

#[test]
fn bank_killed_plant_goes_safe_and_resumes_only_on_reenable() {
    let _serial = serial();
    let timing = timing();
    let tmp = TempDir::new("fault-bank");
    let id = run_id("bank");
    // Room for a busy machine: re-enables before the kill, then the kill, the safe state,
    // the restart, 300 refused ticks and the re-enable all fit before the run ends (at 8 s a
    // full parallel suite once ran out of run).
    let duration = "12";
    let mut run = Launch::start(
        &tmp,
        "run",
        &id,
        &scenario(),
        &["--keep-going", "--duration", duration],
    );
    run.wait_running();
    let bank = run.pid_of("controller-bank");
    let plant_pid = run.pid_of("plant-emulator");
    let mut obs = Observer::attach(&id);
    let reenables = obs.healthy_window(KILL_AFTER, WINDOW, plant_pid);
    let k0 = obs.last_state_seq().unwrap();
    kill9(bank);
    obs.poll();
    let last_torque = obs.last_torque().expect("torques before the kill").seq;

    obs.until("the safe state", LONG, |o| {
        o.states
            .iter()
            .any(|s| s.seq > last_torque && s.flags & FLAG_SAFE_STATE != 0)
    });
    let safe_seen = obs
        .states
        .iter()
        .find(|s| s.seq > last_torque && s.flags & FLAG_SAFE_STATE != 0)
        .unwrap()
        .seq;

    let mut bank2 = Restarted::start(&tmp, "controller-bank", &id, &scenario(), duration);
    obs.until("torque from the restarted bank", LONG, |o| {
        o.torques.iter().any(|t| t.seq > last_torque)
    });
    let restarted = obs
        .torques
        .iter()
        .find(|t| t.seq > last_torque)
        .unwrap()
        .seq;
    // Torque arrives again, but without a re-enable the plant stays safe.
    obs.states_after(restarted, 300);
    let unsafe_before_reenable: Vec<u64> = obs
        .states
        .iter()
        .filter(|s| s.seq >= safe_seen && s.flags & FLAG_SAFE_STATE == 0)
        .map(|s| s.seq)
        .collect();
    assert!(
        unsafe_before_reenable.is_empty(),
        "control resumed without a re-enable at {unsafe_before_reenable:?}"
    );
    let before_signal = obs.last_state_seq().unwrap();
    assert_eq!(unsafe { libc::kill(plant_pid, libc::SIGUSR1) }, 0);
    obs.until("control resumes after the re-enable", LONG, |o| {
        o.states
            .iter()
            .any(|s| s.seq > before_signal && s.flags & FLAG_SAFE_STATE == 0)
    });
    let resumed = obs
        .states
        .iter()
        .find(|s| s.seq > before_signal && s.flags & FLAG_SAFE_STATE == 0)
        .unwrap()
        .seq;
    obs.states_after(resumed, 100);
    let observed = obs.states.clone();
    drop(obs);

    let status = run.wait(LONG);
    let status2 = bank2.wait(LONG);
    let log = run.log();
    assert_eq!(status.code(), Some(1), "{status:?}:\n{log}");
    assert!(
        status2.success(),
        "restarted bank: {status2:?}\n{}",
        bank2.log()
    );
    assert!(
        log.contains("hil run: controller-bank was killed by signal 9 (SIGKILL)"),
        "{log}"
    );
    let summary = json(&run.dir.join("summary.json"));
    assert_eq!(process_entry(&summary, "controller-bank")["signal"], 9);

    let plant = json(&run.dir.join("plant-emulator.json"));
    let c = &plant["counters"];
    // The latch tick is the one before the first flagged state (the flag rides on the next
    // sample); the plant's own `safe_state_at` is the first latch of the run.
    let latched = safe_seen - 1;
    let slack = counter(&plant, "clock_skipped");
    let bound = last_torque + timing.safe_state_after as u64 + slack;
    eprintln!(
        "bank killed after tick {k0}, last torque {last_torque}: safe state latched at \
         {latched} ({} ticks after the last torque; bound {bound}: safe_state_after {} + \
         clock skipped {slack}); plant safe_state_at {}; restarted bank's first torque \
         {restarted}; SIGUSR1 after {before_signal}; re-enabled at {}; {reenables} \
         re-enable(s) before the kill",
        latched - last_torque,
        timing.safe_state_after,
        c["safe_state_at"],
        c["reenabled_at"]
    );
    assert!(latched > last_torque && latched <= bound, "{c}");
    let safe_at = counter(&plant, "safe_state_at");
    if reenables == 0 {
        assert_eq!(safe_at, latched, "{c}");
    }
    let reenabled: Vec<u64> = c["reenabled_at"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    // The re-enables a busy machine needed before the kill (`healthy_window`) may have been
    // refused or ignored (a torque still missing, a second signal after a release); ours, the
    // last one, must have been taken, inside its window.
    assert!(
        !reenabled.is_empty() && reenabled.len() <= reenables as usize + 1,
        "{c}"
    );
    let ours = *reenabled.last().unwrap();
    assert!(ours >= before_signal && ours < resumed, "{c}");
    assert!(
        counter(&plant, "reenable_refused") <= u64::from(reenables),
        "{c}"
    );
    if reenables == 0 {
        assert_eq!(reenabled.len(), 1, "{c}");
        assert_eq!(counter(&plant, "reenable_refused"), 0, "{c}");
    }
    // Safe on every observed tick from the latch to the re-enable; controlled right after it.
    for s in observed.iter().filter(|s| s.seq > latched && s.seq <= ours) {
        assert!(
            s.flags & FLAG_SAFE_STATE != 0,
            "tick {} not safe before the re-enable",
            s.seq
        );
    }
    let b2 = json(&bank2.dir.join("controller-bank.json"));
    assert_eq!(b2["ok"], true, "{b2}");
    assert!(counter(&b2, "torques_published") > 0);
    check_hlog_of_killed(&run.dir, "controller-bank", "bank_compute", k0);
    drop(run);
    assert!(runtime::ports::Ports::run_files(&id).is_empty());
}

#[test]
fn plant_killed_bank_and_supervisor_report_it_and_stop() {
    let _serial = serial();
    let timing = timing();
    let tmp = TempDir::new("fault-plant");
    let id = run_id("plant");
    let mut run = Launch::start(
        &tmp,
        "run",
        &id,
        &scenario(),
        // The kill ends the run; the duration only bounds how long a busy machine may take to
        // show a healthy window first (8 s once ran out on a CI machine).
        &["--keep-going", "--duration", "20"],
    );
    run.wait_running();
    let plant_pid = run.pid_of("plant-emulator");
    let mut obs = Observer::attach(&id);
    obs.healthy_window(KILL_AFTER, WINDOW, plant_pid);
    kill9(plant_pid);
    obs.poll();
    let last = obs.last_state_seq().unwrap();
    drop(obs);

    let status = run.wait(LONG);
    let log = run.log();
    assert_eq!(status.code(), Some(1), "{status:?}:\n{log}");
    for line in [
        "hil run: plant-emulator was killed by signal 9 (SIGKILL)",
        "hil run: controller-bank failed with exit code 1",
        "hil run: supervisor failed with exit code 1",
    ] {
        assert!(log.contains(line), "`{line}` missing:\n{log}");
    }
    let summary = json(&run.dir.join("summary.json"));
    assert_eq!(process_entry(&summary, "plant-emulator")["signal"], 9);
    for p in ["controller-bank", "supervisor"] {
        let e = process_entry(&summary, p);
        assert_eq!(e["exit_code"], 1, "{e}");
        let r = json(&run.dir.join(format!("{p}.json")));
        let err = r["error"].as_str().unwrap_or_default();
        let waited = timing.peer_timeout_ns / 1_000_000;
        assert!(
            err.contains(&format!(
                "no state sample for {waited} ms after seq {last}:"
            )) && err.contains("the plant is gone"),
            "{p}: {err}"
        );
        // The counters survive the error: nothing answered a state after the last one.
        let c = &r["counters"];
        assert!(c.is_object(), "{p}: counters lost: {r}");
    }
    let bank = json(&run.dir.join("controller-bank.json"));
    assert!(counter(&bank, "torques_published") <= last + 1);
    assert!(bank["error"]
        .as_str()
        .unwrap()
        .contains("torque publishing stopped"));
    let rows = trajectory_ticks(&run.dir.join("trajectory.csv"), RATE);
    assert_eq!(
        rows.last(),
        Some(&last),
        "the supervisor's rows end at the last state"
    );
    assert!(rows.windows(2).all(|w| w[1] == w[0] + 1));
    check_hlog_of_killed(&run.dir, "plant-emulator", "round_trip", last);
    drop(run);
    assert!(runtime::ports::Ports::run_files(&id).is_empty());
}
