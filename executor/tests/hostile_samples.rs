//! Hostile samples into the bank and the supervisor cycles, driven in-process: the test plays
//! the plant (and the supervisor, or the bank) over real iceoryx2 ports of a run of its own,
//! `bank::run` / `supervise::run` run in a thread with their own `Ports` (Ports are not Send).
//!
//! Each kind (NaN, infinite, out of range, repeated or older sequence number, implausible jump,
//! clock going backwards) is rejected and counted per kind; a small gap is accepted and
//! counted; no torque is ever published for a rejected state and no published torque is NaN.
//!
//! Lockstep timing: the cycles wait for each sample (no wall-clock deadlines), and the test
//! synchronises on what the cycle publishes (a torque or a command for a good tick proves
//! every earlier sample was processed, in order). Nothing here sleeps to synchronise.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use executor::guard::{Guards, Rejections};
use executor::{bank, supervise};
use protocol::samples::*;
use protocol::timing::{Mode, Timing};
use runtime::clock::monotonic_ns;
use runtime::ports::{Ports, RunId, Subscriber};
use runtime::telemetry::{HlogWriter, LatencyHistogram};
use runtime::wait::Wait;
use supervisor::{Bank, Choice, Policy, Reference, SupervisorConfig};

const WATCHDOG: Duration = Duration::from_secs(20);

fn config(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(rel)
}

fn timing() -> Timing {
    Timing {
        mode: Mode::Lockstep,
        rate_hz: 1000.0,
        ticks: 1000,
        wait: Wait::Yield,
        clock_spin_ns: 0,
        torque_deadline_ns: 500_000,
        command_deadline_ns: 400_000,
        safe_state_after: 5,
        degraded_after: 3,
        peer_timeout_ns: 10_000_000_000,
        connect_timeout_ns: 10_000_000_000,
        lockstep_tick_ns: 0,
        first_tick_after_ns: 2_000_000,
        grid_phase_ns: 0,
    }
}

fn guards() -> Guards {
    Guards {
        state_bound: 100.0,
        max_gap: 50,
    }
}

/// A run of one test; what it left in /dev/shm is removed when dropped.
struct TestRun(RunId);

impl TestRun {
    fn new() -> TestRun {
        TestRun(RunId::generate())
    }
    fn hlog(&self, who: &str) -> PathBuf {
        std::env::temp_dir().join(format!("{}-{who}.hlog", self.0))
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        for who in ["bank", "supervisor"] {
            let _ = std::fs::remove_file(self.hlog(who));
        }
        let _ = Ports::cleanup_run(&self.0);
    }
}

fn recorders(path: &Path, streams: [&str; 3]) -> (HlogWriter, [LatencyHistogram; 3]) {
    let (w, r) = HlogWriter::start(path, &streams, monotonic_ns()).expect("hlog");
    let r: [LatencyHistogram; 3] = r.try_into().unwrap_or_else(|_| panic!("three recorders"));
    (w, r)
}

fn until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + WATCHDOG;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < end, "watchdog: {what}");
        std::thread::yield_now();
    }
}

fn state(seq: u64, t_pub_ns: u64, x: [f64; 4]) -> StateSample {
    StateSample {
        seq,
        t_pub_ns,
        t_grid_ns: 0,
        x: protocol::samples::padded(&x).0,
        flags: 0,
        dim: 4,
    }
}

fn good_x(seq: u64) -> [f64; 4] {
    let a = 0.01 * seq as f64;
    [1.0 - a, 0.4, 0.5 - a, 0.1]
}

/// One hostile sample and what the guard must count for it.
#[derive(Debug, Clone, Copy)]
enum Hostile {
    Nan,
    PlusInf,
    MinusInf,
    OutOfRange,
    Repeat,
    Older,
    TimeBackwards,
    Implausible,
}

/// The script both tests play: good ticks 0..N with hostile samples in between and one gap.
/// Returns (sample, good) pairs: `good` ticks must be answered.
fn script() -> (Vec<(StateSample, bool)>, Rejections) {
    let mut out = Vec::new();
    let mut t = monotonic_ns();
    let mut seq = 0u64;
    let tick = |seq: u64, out: &mut Vec<(StateSample, bool)>, t: &mut u64| {
        *t += 1_000_000;
        out.push((state(seq, *t, good_x(seq)), true));
    };
    for _ in 0..5 {
        tick(seq, &mut out, &mut t);
        seq += 1;
    }
    let kinds = [
        Hostile::Nan,
        Hostile::PlusInf,
        Hostile::MinusInf,
        Hostile::OutOfRange,
        Hostile::Repeat,
        Hostile::Older,
        Hostile::TimeBackwards,
        Hostile::Implausible,
    ];
    let mut want = Rejections::default();
    for kind in kinds {
        let last = seq - 1;
        let s = match kind {
            // Value kinds occupy a tick of their own (the header is sound).
            Hostile::Nan => {
                want.nan += 1;
                t += 1_000_000;
                let mut x = good_x(seq);
                x[2] = f64::NAN;
                seq += 1;
                state(seq - 1, t, x)
            }
            Hostile::PlusInf | Hostile::MinusInf => {
                want.infinite += 1;
                t += 1_000_000;
                let mut x = good_x(seq);
                x[1] = if matches!(kind, Hostile::PlusInf) {
                    f64::INFINITY
                } else {
                    f64::NEG_INFINITY
                };
                seq += 1;
                state(seq - 1, t, x)
            }
            Hostile::OutOfRange => {
                want.out_of_range += 1;
                t += 1_000_000;
                let mut x = good_x(seq);
                x[0] = -1e4;
                seq += 1;
                state(seq - 1, t, x)
            }
            Hostile::Repeat => {
                want.seq_repeats += 1;
                state(last, t + 10, good_x(last))
            }
            Hostile::Older => {
                want.seq_repeats += 1;
                state(last - 3, t + 20, good_x(last))
            }
            Hostile::TimeBackwards => {
                want.time_backwards += 1;
                state(seq, t - 5_000_000, good_x(seq))
            }
            Hostile::Implausible => {
                want.seq_implausible += 1;
                state(last + 1_000_000_000, t + 30, good_x(seq))
            }
        };
        out.push((s, false));
        tick(seq, &mut out, &mut t);
        seq += 1;
    }
    // A gap of 4 ticks (a clock overrun): accepted and counted.
    seq += 4;
    want.seq_jumps += 1;
    for _ in 0..3 {
        tick(seq, &mut out, &mut t);
        seq += 1;
    }
    (out, want)
}

#[test]
fn bank_rejects_each_kind_and_never_publishes_nan() {
    let run = TestRun::new();
    let id = run.0.clone();
    let hlog = run.hlog("bank");
    let bank_file = config("bank.toml");
    let worker = std::thread::spawn(move || {
        let bank = Bank::<4>::load(&bank_file).expect("bank.toml");
        let ports = Ports::open(&id, "bank").expect("bank ports");
        let (w, mut rec) = recorders(&hlog, bank::STREAMS);
        let status = protocol::status::StatusBoard::new();
        let r = bank::run(&timing(), &bank, 0, guards(), &ports, &mut rec, &status);
        let now = monotonic_ns();
        for r in rec {
            r.finish(now);
        }
        w.finish().expect("hlog");
        r.map_err(|e| e.to_string())
    });

    let ports = Ports::open(&run.0, "fake-plant").expect("ports");
    let mut states = ports.publisher::<StateSample>().unwrap();
    let mut commands = ports.publisher::<Command>().unwrap();
    // Two torque subscribers: the bank waits for the plant's and the supervisor's.
    let mut torques: Subscriber<TorqueSample> = ports.subscriber().unwrap();
    let _second: Subscriber<TorqueSample> = ports.subscriber().unwrap();
    // The bank's last port is its torque publisher: once it exists, its state and command
    // subscribers do too (a command sent before would be lost: no history).
    until("the bank connects", || {
        (states.subscriber_count() >= 1 && torques.publisher_count() >= 1).then_some(())
    });

    let (script, want) = script();
    let mut answered = Vec::new();
    let mut hostile_ticks = Vec::new();
    for (i, (s, good)) in script.iter().enumerate() {
        states.send(s).unwrap();
        if !good {
            if s.x.iter().any(|v| !v.is_finite() || v.abs() > 100.0) {
                hostile_ticks.push(s.seq);
            }
            continue;
        }
        // Every other good tick also gets a hostile command first: a stale one (older tick)
        // and, once, a controller the bank does not have.
        if i % 2 == 0 && s.seq > 0 {
            commands
                .send(&Command {
                    seq: s.seq - 1,
                    active: 1,
                    ..Default::default()
                })
                .unwrap();
        }
        let active = if s.seq == 13 { 99 } else { (s.seq % 2) as u32 };
        commands
            .send(&Command {
                seq: s.seq,
                t_state_ns: s.t_pub_ns,
                t_pub_ns: monotonic_ns(),
                dim: 4,
                active,
                ..Default::default()
            })
            .unwrap();
        let t = until("the torque of a good tick", || {
            torques
                .wait(&Wait::Yield, Some(monotonic_ns() + 1_000_000))
                .unwrap()
        });
        assert_eq!(t.seq, s.seq, "torques answer the good ticks in order");
        answered.push(t);
    }
    let mut last = state(10_000, monotonic_ns() + 1_000_000_000, [0.0; 4]);
    last.seq = script.last().unwrap().0.seq + 1;
    last.flags = FLAG_LAST;
    states.send(&last).unwrap();
    let report = worker.join().expect("bank thread").expect("bank run");

    // Nothing published for a hostile tick, nothing non-finite, nothing extra.
    assert!(torques.try_recv().unwrap().is_none(), "an extra torque");
    let good: Vec<u64> = script
        .iter()
        .filter(|(_, g)| *g)
        .map(|(s, _)| s.seq)
        .collect();
    assert_eq!(answered.iter().map(|t| t.seq).collect::<Vec<_>>(), good);
    for t in &answered {
        assert!(t.torque.is_finite(), "tick {}: torque {}", t.seq, t.torque);
        assert!(!hostile_ticks.contains(&t.seq));
        let n = t.n_candidates as usize;
        assert!(t.candidates[..n].iter().all(|u| u.is_finite()));
        assert_eq!(t.torque, t.candidates[t.active as usize]);
    }
    // The unknown controller: rejected, the last active one kept and flagged stale.
    let t13 = answered
        .iter()
        .find(|t| t.seq == 13)
        .expect("tick 13 is good");
    let t12 = answered
        .iter()
        .find(|t| t.seq == 12)
        .expect("tick 12 is good");
    assert_eq!(t13.active, t12.active);
    assert_ne!(t13.flags & FLAG_STALE_COMMAND, 0);

    assert_eq!(report.rejections, want, "{report:#?}");
    assert_eq!(report.states_rejected, want.rejected());
    assert_eq!(report.states_received, script.len() as u64 + 1);
    assert_eq!(report.torques_published, good.len() as u64);
    assert_eq!(report.torques_nonfinite, 0);
    assert_eq!(report.commands_rejected, 1);
    assert!(report.commands_stale > 0, "{report:#?}");
    assert!(report.saw_last);
    drop((states, commands, torques, _second, ports));
}

#[test]
fn supervisor_rejects_each_kind_and_steps_each_tick_once() {
    let run = TestRun::new();
    let id = run.0.clone();
    let hlog = run.hlog("supervisor");
    let (rows_tx, rows_rx) = runtime::spsc::channel::<supervise::Row>(4096);
    let worker = std::thread::spawn(move || {
        let plant = plant_emulator::config::PlantConfig::load(&config("plant.toml")).unwrap();
        let bank = Bank::<4>::load(&config("bank.toml")).expect("bank.toml");
        let cfg = SupervisorConfig {
            algorithm: supervisor::Algorithm::One,
            policy: Policy::Pessimistic,
            rate_hz: 1000.0,
            reference: Reference::Activation,
            cost_input_weight: 0.1,
            initial: 0,
            keep_current: false,
            beta: None,
            quiet_s: 2.0,
        };
        let ports = Ports::open(&id, "supervisor").expect("supervisor ports");
        let (w, mut rec) = recorders(&hlog, supervise::STREAMS);
        let r = supervise::run(
            &timing(),
            &bank,
            0,
            |initial| {
                let mut cfg = cfg;
                cfg.initial = initial;
                let strategy = supervisor::Strategy::new(
                    Choice::Algorithm1,
                    &plant,
                    &bank,
                    cfg,
                    &supervisor::isolation::IsolationConfig::default(),
                )?;
                supervisor::node::SupervisorNode::new(strategy, &bank, &plant, None, f64::INFINITY)
            },
            guards(),
            &ports,
            &mut rec,
            &rows_tx,
            &protocol::status::StatusBoard::new(),
        );
        drop(rows_tx);
        let now = monotonic_ns();
        for r in rec {
            r.finish(now);
        }
        w.finish().expect("hlog");
        r.map_err(|e| e.to_string())
    });

    let ports = Ports::open(&run.0, "fake-plant-and-bank").expect("ports");
    let mut states = ports.publisher::<StateSample>().unwrap();
    let mut torques = ports.publisher::<TorqueSample>().unwrap();
    let mut commands: Subscriber<Command> = ports.subscriber().unwrap();
    until("the supervisor subscribes", || {
        (states.subscriber_count() >= 1 && torques.subscriber_count() >= 1).then_some(())
    });
    // The supervisor's re-attach probe (20 periods) finds no torque sample: a fresh start.
    // States sent meanwhile wait in its buffer.

    let (script, want) = script();
    let mut commanded = Vec::new();
    for (s, good) in &script {
        states.send(s).unwrap();
        // A value-rejected tick is still a tick: the supervisor answers it (never judged);
        // a rejected header gets no answer at all.
        let bad_values = !s.x.iter().all(|v| v.is_finite() && v.abs() <= 100.0);
        if !good && !bad_values {
            continue;
        }
        let c = until("the command of a tick", || {
            commands
                .wait(&Wait::Yield, Some(monotonic_ns() + 1_000_000))
                .unwrap()
        });
        assert_eq!(c.seq, s.seq, "commands answer the ticks in order");
        commanded.push(c.seq);
        let mut candidates = [0.0; MAX_CANDIDATES];
        candidates[..5].copy_from_slice(&[0.1, -0.2, 0.3, -0.4, 0.5]);
        torques
            .send(&TorqueSample {
                seq: s.seq,
                torque: candidates[c.active as usize],
                active: c.active,
                n_candidates: 5,
                candidates,
                ..Default::default()
            })
            .unwrap();
    }
    let mut last = state(
        script.last().unwrap().0.seq + 1,
        monotonic_ns() + 1_000_000_000,
        [0.0; 4],
    );
    last.flags = FLAG_LAST;
    states.send(&last).unwrap();
    let report = worker
        .join()
        .expect("supervisor thread")
        .expect("supervisor run");
    assert!(commands.try_recv().unwrap().is_none(), "an extra command");

    assert_eq!(report.rejections, want, "{report:#?}");
    assert_eq!(report.states_rejected, want.rejected());
    assert!(report.saw_last);
    // Every tick stepped exactly once: the rows are the ticks 0..=last, contiguous (the gap of
    // 4 filled, the repeats not stepped again), every state finite.
    let rows: Vec<supervise::Row> = rows_rx.iter_until_disconnected().collect();
    let ticks: Vec<u64> = rows.iter().map(|r| r.node.tick).collect();
    let last_tick = script.last().unwrap().0.seq;
    assert_eq!(ticks, (0..=last_tick).collect::<Vec<_>>());
    assert_eq!(report.ticks_filled, 4);
    for r in &rows {
        assert!(
            r.x.iter().all(|v| v.is_finite()),
            "tick {}: {:?}",
            r.node.tick,
            r.x
        );
    }
    assert_eq!(report.commands_published, commanded.len() as u64);
    drop((states, torques, commands, ports));
}
