//! The live view of a running run (`hil top`): attach read-only to the status streams the
//! three processes publish (`hil::StatusSample.v1/<process>`, see `entry::status`), join them
//! into one [`View`], and say it as text ([`View::plain`]); the terminal UI is
//! `cmd/top.rs`.
//!
//! Read-only: [`Watch`] opens one iceoryx2 node with observers only ([`Ports::observer`]):
//! it never creates a service (watching a run that is not there leaves nothing behind), and it
//! cannot slow a publisher: the status services drop a slow observer's oldest sample (safe
//! overflow). Nothing of the cyclic streams (state, command, torque) is opened.

use std::collections::VecDeque;

use protocol::late::LateKind;
use protocol::status::{text_of, StatusSample, NONE_U32, NONE_U64, PHASE_FAILED};
use runtime::clock::monotonic_ns;
use runtime::ports::{Ports, RunId, Subscriber};

use crate::runconfig::Role;

/// V/threshold ratios kept for the sparkline (at 10 Hz: the last 24 s).
pub const HISTORY: usize = 240;

/// A process's status older than this is shown as not responding (ten status periods).
pub const STALE_NS: u64 = 1_000_000_000;

/// Attached to one run's status streams.
pub struct Watch {
    run: RunId,
    ports: Ports,
    observers: [Option<Subscriber<StatusSample>>; 3],
}

/// Why `hil top` cannot watch a run.
pub fn no_such_run(run: &RunId) -> String {
    let runs = Ports::list_runs();
    if runs.is_empty() {
        format!("no run `{run}` on this machine, and no other run is running")
    } else {
        let ids: Vec<String> = runs.iter().map(|(r, _)| r.to_string()).collect();
        format!(
            "no run `{run}` on this machine; runs I can see: {}",
            ids.join(", ")
        )
    }
}

/// The runs this user can watch, one line each: run id and live processes.
pub fn list() -> Vec<String> {
    Ports::list_runs()
        .into_iter()
        .map(|(run, nodes)| format!("{run}  ({})", nodes.join(", ")))
        .collect()
}

impl Watch {
    /// Attaches to `run` (which must have a live process). The streams of processes not yet
    /// publishing are opened later, by [`poll`](Self::poll).
    pub fn attach(run: &RunId) -> Result<Watch, String> {
        let alive = Ports::alive_nodes(run).map_err(|e| e.to_string())?;
        if alive.is_empty() {
            return Err(no_such_run(run));
        }
        let name = format!("hil-top-{}", std::process::id());
        let ports = Ports::open(run, &name).map_err(|e| e.to_string())?;
        Ok(Watch {
            run: run.clone(),
            ports,
            observers: [None, None, None],
        })
    }

    pub fn run(&self) -> &RunId {
        &self.run
    }

    /// Takes the newest status of every process into `view`; (re)opens the stream of a
    /// process that had none yet.
    pub fn poll(&mut self, view: &mut View) {
        for (i, role) in Role::ALL.iter().enumerate() {
            if self.observers[i].is_none() {
                self.observers[i] = self
                    .ports
                    .observer::<StatusSample>(Some(role.binary()))
                    .ok();
            }
            let Some(obs) = self.observers[i].as_mut() else {
                continue;
            };
            match obs.latest() {
                Ok(Some(s)) => view.take(i, s),
                Ok(None) => {}
                Err(_) => self.observers[i] = None,
            }
            view.gone[i] = view.last[i].is_some() && obs_gone(self.observers[i].as_ref());
        }
    }

    /// Whether any process of the run is alive (a node that is not a `hil top`'s): false once
    /// the run is over, even for processes that died without a last status.
    pub fn run_alive(&self) -> bool {
        Ports::alive_nodes(&self.run)
            .map(|n| n.iter().any(|n| !n.starts_with("hil-top-")))
            .unwrap_or(false)
    }

    /// Detaches; when the run is over and nothing else of it is alive, removes what it left
    /// in shared memory (the launcher gives up waiting for a stuck observer after a while).
    pub fn detach(self, run_over: bool) {
        let run = self.run.clone();
        drop(self);
        if run_over && Ports::alive_nodes(&run).is_ok_and(|n| n.is_empty()) {
            let _ = Ports::cleanup_run(&run);
        }
    }
}

fn obs_gone(obs: Option<&Subscriber<StatusSample>>) -> bool {
    obs.is_none_or(|o| o.publisher_count() == 0)
}

/// What `hil top` knows about a run: the newest status of each process (in [`Role::ALL`]
/// order), when it arrived, and the history of V/threshold.
#[derive(Debug, Clone, Default)]
pub struct View {
    pub last: [Option<StatusSample>; 3],
    /// The process's status stream has no publisher any more (after having had one).
    pub gone: [bool; 3],
    /// No process of the run is alive any more (set by the caller from [`Watch::run_alive`]).
    pub run_gone: bool,
    /// `V_active / threshold` per supervisor status sample (NaN: not judged yet).
    pub ratio: VecDeque<f64>,
    /// Every active controller the supervisor reported, in order, each change once.
    pub controllers: Vec<String>,
}

/// The verdict so far, from the status samples (the final one, after the run, is
/// `hil run`'s: it counts a tick late in two ways once and judges the whole run's p99.9).
#[derive(Debug, Clone, PartialEq)]
pub struct SoFar {
    /// `PASS so far`, `FAIL`, `AT RISK` or `n/a (lockstep)`.
    pub verdict: &'static str,
    pub reasons: Vec<String>,
}

impl View {
    fn take(&mut self, i: usize, s: StatusSample) {
        if i == Role::Supervisor as usize {
            let fresh = self.last[i].is_none_or(|p| p.seq != s.seq);
            if fresh && s.active != NONE_U32 {
                let r = s.v_active / s.threshold;
                if self.ratio.len() == HISTORY {
                    self.ratio.pop_front();
                }
                self.ratio.push_back(r);
                let name = controller_name(&s);
                if self.controllers.last() != Some(&name) {
                    self.controllers.push(name);
                }
            }
        }
        self.last[i] = Some(s);
    }

    pub fn plant(&self) -> Option<&StatusSample> {
        self.last[Role::Plant as usize].as_ref()
    }

    pub fn supervisor(&self) -> Option<&StatusSample> {
        self.last[Role::Supervisor as usize].as_ref()
    }

    /// Any sample, for the run's fixed facts (rate, ticks, mode).
    pub fn any(&self) -> Option<&StatusSample> {
        self.last.iter().flatten().next()
    }

    /// No process of the run is alive, or every process has ended (its last sample) or is
    /// gone and at least one was seen.
    pub fn run_over(&self) -> bool {
        self.run_gone
            || self.any().is_some()
                && self
                    .last
                    .iter()
                    .zip(self.gone)
                    .all(|(s, gone)| s.is_some_and(|s| s.ended()) || gone)
    }

    /// Late ticks of every process by kind, in [`LateKind::ALL`] order.
    pub fn late_by_kind(&self) -> [u64; 4] {
        let mut out = [0u64; 4];
        for s in self.last.iter().flatten() {
            for (o, l) in out.iter_mut().zip(s.late) {
                *o = o.saturating_add(l);
            }
        }
        out
    }

    /// The verdict so far (see [`SoFar`]).
    pub fn so_far(&self) -> SoFar {
        let mut reasons = Vec::new();
        let Some(any) = self.any() else {
            return SoFar {
                verdict: "waiting",
                reasons,
            };
        };
        let mut fail = false;
        let mut risk = false;
        let late = self.late_by_kind();
        let budget = any.max_late_ticks;
        // A tick late in two ways is one late tick: the distinct count lies between the
        // largest kind and the sum.
        let (lo, hi) = (
            late.iter().copied().max().unwrap_or(0),
            late.iter().sum::<u64>(),
        );
        if lo > budget {
            fail = true;
            reasons.push(format!("at least {lo} late ticks > budget {budget}"));
        } else if hi > budget {
            risk = true;
            reasons.push(format!(
                "{lo} to {hi} late ticks (budget {budget}): the run's end joins them"
            ));
        }
        if let Some(p) = self.plant() {
            if p.safe_state_at != NONE_U64 {
                fail = true;
                reasons.push(format!("safe state latched at tick {}", p.safe_state_at));
            }
            if p.drive_fault_at != NONE_U64 {
                fail = true;
                reasons.push(format!("drive fault at tick {}", p.drive_fault_at));
            }
            let rt = &p.latency[0];
            // Lockstep has no budget: its round trip waits for the peers by design.
            if p.realtime != 0 && rt.count > 0 && rt.p999_us > p.round_trip_p999_budget_us {
                risk = true;
                reasons.push(format!(
                    "round trip p99.9 of the last second {:.1} us > budget {:.0} us",
                    rt.p999_us, p.round_trip_p999_budget_us
                ));
            }
        }
        for (s, role) in self.last.iter().zip(Role::ALL) {
            if s.is_some_and(|s| s.phase == PHASE_FAILED) {
                fail = true;
                reasons.push(format!("{} failed", role.binary()));
            }
        }
        let verdict = if any.realtime == 0 {
            "n/a (lockstep)"
        } else if fail {
            "FAIL"
        } else if risk {
            "AT RISK"
        } else {
            "PASS so far"
        };
        SoFar { verdict, reasons }
    }

    /// One text snapshot of the view (`hil top --once`), `now_ns` on CLOCK_MONOTONIC.
    pub fn plain(&self, run: &RunId, now_ns: u64) -> String {
        let mut out = String::new();
        let Some(any) = self.any() else {
            return format!("run {run}: no status received yet\n");
        };
        out += &format!("run {run}: {}\n", header(any));
        if let Some(s) = self.supervisor() {
            out += &format!(
                "active controller {}  {}\n",
                controller_name(s),
                episode_text(s)
            );
            out += &format!(
                "V {}  threshold {}  ({})\n",
                num(s.v_active),
                num(s.threshold),
                ratio_text(s.v_active / s.threshold)
            );
        }
        if self.controllers.len() > 1 {
            out += &format!("controllers so far: {}\n", self.controllers.join(" -> "));
        }
        out += "latency of the last second (us):     p50      p99    p99.9      max    count\n";
        for (s, _) in self.rows() {
            for w in s.latency.iter().filter(|w| w.stream[0] != 0) {
                out += &format!(
                    "  {:<32} {}\n",
                    text_of(&w.stream),
                    window_cells(w.count, [w.p50_us, w.p99_us, w.p999_us, w.max_us])
                );
            }
        }
        let late = self.late_by_kind();
        let kinds: Vec<String> = LateKind::ALL
            .iter()
            .zip(late)
            .map(|(k, n)| format!("{} {n}", k.as_str()))
            .collect();
        out += &format!("late ticks: {}\n", kinds.join(", "));
        let v = self.so_far();
        out += &format!("verdict so far: {}\n", v.verdict);
        for r in &v.reasons {
            out += &format!("  - {r}\n");
        }
        for (i, role) in Role::ALL.iter().enumerate() {
            out += &format!("  {:<16} {}\n", role.binary(), self.liveness(i, now_ns));
        }
        out
    }

    /// The processes that have a status, with their role.
    pub fn rows(&self) -> impl Iterator<Item = (&StatusSample, Role)> {
        self.last
            .iter()
            .zip(Role::ALL)
            .filter_map(|(s, r)| s.as_ref().map(|s| (s, r)))
    }

    /// "running, last status 0.08 s ago", "ended", "no status yet", ...
    pub fn liveness(&self, i: usize, now_ns: u64) -> String {
        let Some(s) = &self.last[i] else {
            return "no status yet".into();
        };
        let age = now_ns.saturating_sub(s.t_pub_ns) as f64 / 1e9;
        let phase = match s.phase {
            protocol::status::PHASE_STARTING => "starting (waiting for peers)",
            protocol::status::PHASE_RUNNING if self.gone[i] => "gone (no last status)",
            protocol::status::PHASE_RUNNING if age * 1e9 > STALE_NS as f64 => "not responding",
            protocol::status::PHASE_RUNNING => "running",
            protocol::status::PHASE_ENDED => "ended",
            _ => "failed",
        };
        format!("{phase}, last status {age:.2} s ago, tick {}", s.tick)
    }
}

/// The run line: mode, rate, tick of total.
pub fn header(s: &StatusSample) -> String {
    let pct = if s.ticks_total > 0 {
        100.0 * s.tick as f64 / s.ticks_total as f64
    } else {
        0.0
    };
    format!(
        "{} {} Hz, tick {} of {} ({pct:.0} %)",
        if s.realtime != 0 {
            "realtime"
        } else {
            "lockstep"
        },
        s.rate_hz,
        s.tick,
        s.ticks_total
    )
}

/// The active controller's name (`u5`), or its 1-based number when the name is unknown.
pub fn controller_name(s: &StatusSample) -> String {
    match (s.active, text_of(&s.active_name)) {
        (NONE_U32, _) => "-".into(),
        (a, n) if n.is_empty() => format!("#{}", a + 1),
        (_, n) => n,
    }
}

pub fn episode_text(s: &StatusSample) -> String {
    match (s.episodes, s.in_episode != 0) {
        (0, _) => "no fault episode".into(),
        (n, true) => format!("fault episode {n} open"),
        (n, false) => format!("fault episode {n} closed"),
    }
}

pub fn ratio_text(r: f64) -> String {
    if r.is_finite() {
        format!("V at {:.0} % of the threshold", 100.0 * r)
    } else {
        "not judged yet".into()
    }
}

/// A float for the screen: shortest round trip, NaN as `-`.
pub fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.4e}")
    } else {
        "-".into()
    }
}

/// p50 / p99 / p99.9 / max and the count, aligned; `-` before the first interval.
pub fn window_cells(count: u64, p: [f64; 4]) -> String {
    if count == 0 {
        return format!("{:>8} {:>8} {:>8} {:>8} {:>8}", "-", "-", "-", "-", 0);
    }
    format!(
        "{:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8}",
        p[0], p[1], p[2], p[3], count
    )
}

/// Now on the clock the status samples use.
pub fn now_ns() -> u64 {
    monotonic_ns()
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::status::{fixed_str, PHASE_ENDED, PHASE_RUNNING};

    fn sample(role: Role, phase: u32) -> StatusSample {
        StatusSample {
            role: role as u32,
            phase,
            realtime: 1,
            max_late_ticks: 2,
            round_trip_p999_budget_us: 250.0,
            ..StatusSample::default()
        }
    }

    #[test]
    fn verdict_so_far_bounds_the_distinct_late_ticks() {
        let mut v = View::default();
        assert_eq!(v.so_far().verdict, "waiting");
        let mut p = sample(Role::Plant, PHASE_RUNNING);
        p.late = [2, 0, 0, 0];
        v.take(0, p);
        assert_eq!(v.so_far().verdict, "PASS so far");
        let mut s = sample(Role::Supervisor, PHASE_RUNNING);
        s.late = [0, 0, 0, 2];
        v.take(2, s);
        // 2 to 4 distinct late ticks against a budget of 2: not yet decided.
        assert_eq!(v.so_far().verdict, "AT RISK");
        s.late = [0, 0, 0, 3];
        s.seq = 1;
        v.take(2, s);
        assert_eq!(v.so_far().verdict, "FAIL");
        p.safe_state_at = 7;
        p.late = [0; 4];
        s.late = [0; 4];
        v.take(0, p);
        v.take(2, s);
        let f = v.so_far();
        assert_eq!(f.verdict, "FAIL");
        assert_eq!(f.reasons, ["safe state latched at tick 7"]);
    }

    #[test]
    fn controller_changes_and_the_end_of_the_run() {
        let mut v = View::default();
        let mut s = sample(Role::Supervisor, PHASE_RUNNING);
        for (seq, (a, name)) in [(4, "u5"), (4, "u5"), (0, "u1"), (2, "u3")]
            .into_iter()
            .enumerate()
        {
            s.seq = seq as u64;
            s.active = a;
            s.active_name = fixed_str(name);
            s.v_active = 1.0;
            s.threshold = 4.0;
            v.take(2, s);
        }
        assert_eq!(v.controllers, ["u5", "u1", "u3"]);
        assert_eq!(v.ratio.iter().copied().collect::<Vec<_>>(), [0.25; 4]);
        assert!(!v.run_over());
        s.phase = PHASE_ENDED;
        v.take(2, s);
        assert!(!v.run_over(), "the plant and the bank were never seen");
        v.gone = [true, true, false];
        assert!(v.run_over());
        let text = v.plain(&"r".parse().unwrap(), s.t_pub_ns);
        assert!(text.contains("active controller u3"), "{text}");
        assert!(
            text.contains("controllers so far: u5 -> u1 -> u3"),
            "{text}"
        );
    }
}
