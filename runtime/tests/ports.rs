//! Ports across nodes and threads of one process, and across a crashed child process.
//!
//! Every test has its own RunId and removes what it created: /dev/shm and the iceoryx2 root
//! hold no entry naming the run afterwards. Assertions are on accounting (sequence numbers,
//! counts), never on latency.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Barrier};

use runtime::clock::monotonic_ns;
use runtime::ports::{PortError, Ports, RunId, SUBSCRIBER_BUFFER};
use runtime::wait::Wait;

mod common;
use common::*;

const ICEORYX2_ROOT: &str = "/tmp/iceoryx2";
const CRASH_CHILD_ENV: &str = "RUNTIME_PORTS_TEST_CRASH_CHILD";

/// Every path under `dir` whose name contains `needle`.
fn entries_containing(dir: &Path, needle: &str, out: &mut Vec<String>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if e.file_name().to_string_lossy().contains(needle) {
            out.push(p.display().to_string());
        }
        if e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            entries_containing(&p, needle, out);
        }
    }
}

fn files_of(run: &RunId) -> Vec<String> {
    let mut v = Vec::new();
    entries_containing(Path::new("/dev/shm"), run.as_str(), &mut v);
    entries_containing(Path::new(ICEORYX2_ROOT), run.as_str(), &mut v);
    v
}

/// A run of one test: cleans up on drop (also when the test panics); `finish` asserts.
struct TestRun {
    id: RunId,
}

impl TestRun {
    fn new() -> Self {
        let id = RunId::generate();
        assert!(files_of(&id).is_empty(), "fresh run id already has files");
        TestRun { id }
    }

    /// Call after every Ports of the run is dropped.
    fn finish(self) {
        let report = Ports::cleanup_run(&self.id).expect("cleanup");
        let left = files_of(&self.id);
        assert!(left.is_empty(), "left after cleanup: {left:?} ({report:?})");
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        let _ = Ports::cleanup_run(&self.id);
    }
}

fn state(seq: u64) -> StateSample {
    StateSample {
        seq,
        t_pub_ns: monotonic_ns(),
        t_grid_ns: 0,
        x: [seq as f64, -1.0, 0.5, 1e-3],
        flags: 0,
        _pad: 0,
    }
}

fn torque(seq: u64) -> TorqueSample {
    let mut candidates = [0.0; MAX_CANDIDATES];
    candidates[0] = seq as f64;
    candidates[3] = -2.5;
    TorqueSample {
        seq,
        t_state_ns: 1,
        t_cmd_pub_ns: 2,
        t_cmd_recv_ns: 3,
        t_pub_ns: 4,
        torque: 0.25 * seq as f64,
        active: 3,
        n_candidates: 4,
        candidates,
        flags: FLAG_STALE_COMMAND | FLAG_DEGRADED,
        _pad: 0,
    }
}

#[test]
fn round_trip_of_each_sample_type_between_two_nodes() {
    let run = TestRun::new();
    {
        let plant = Ports::open(&run.id, "plant").unwrap();
        let sup = Ports::open(&run.id, "supervisor").unwrap();

        let mut s_sub = sup.subscriber::<StateSample>().unwrap();
        let mut s_pub = plant.publisher::<StateSample>().unwrap();
        assert_eq!(s_pub.subscriber_count(), 1);
        assert_eq!(s_sub.publisher_count(), 1);
        assert_eq!(s_sub.try_recv().unwrap(), None);
        let x = state(42);
        s_pub.send(&x).unwrap();
        assert_eq!(s_sub.try_recv().unwrap(), Some(x));
        assert_eq!(s_sub.try_recv().unwrap(), None);

        let mut c_sub = plant.subscriber::<Command>().unwrap();
        let mut c_pub = sup.publisher::<Command>().unwrap();
        let c = Command {
            seq: 42,
            t_state_ns: x.t_pub_ns,
            t_recv_ns: 5,
            t_pub_ns: 6,
            x: [0.0; 4],
            active: 2,
            event: EVENT_DETECTED | EVENT_SWITCHED,
            flags: 0,
            _pad: 0,
        };
        c_pub.send(&c).unwrap();
        assert_eq!(c_sub.wait(&Wait::Event, None).unwrap(), Some(c));

        let mut t_sub = plant.subscriber::<TorqueSample>().unwrap();
        let mut t_pub = sup.publisher::<TorqueSample>().unwrap();
        let t = torque(42);
        t_pub.send(&t).unwrap();
        assert_eq!(t_sub.wait(&Wait::Yield, None).unwrap(), Some(t));
        assert_eq!(t_pub.sent(), 1);
        assert_eq!(t_sub.received(), 1);
    }
    run.finish();
}

#[test]
fn wrong_layout_and_second_publisher_are_refused() {
    let run = TestRun::new();
    {
        let a = Ports::open(&run.id, "a").unwrap();
        assert_eq!(
            runtime::ports::service_name_of::<StateSample>(),
            "runtime-test::StateSample.v1"
        );
        let _p = a.publisher::<StateSample>().unwrap();
        // Another type claiming the same name (a stale build, a forgotten version bump) is
        // refused by iceoryx2's type check instead of reading garbage.
        let err = a.publisher::<Impostor>().unwrap_err();
        assert!(
            matches!(&err, PortError::Service { service, cause }
                if service == "runtime-test::StateSample.v1" && cause.contains("IncompatibleTypes")),
            "{err}"
        );
        let b = Ports::open(&run.id, "b").unwrap();
        let err = b.publisher::<StateSample>().unwrap_err();
        assert!(
            matches!(
                err,
                PortError::CreatePort {
                    port: "publisher",
                    ..
                }
            ),
            "{err}"
        );
        // While nodes are alive, cleanup refuses and removes nothing.
        let err = Ports::cleanup_run(&run.id).unwrap_err();
        assert!(
            matches!(err, PortError::RunInUse { alive_nodes: 2, .. }),
            "{err}"
        );
        assert!(!files_of(&run.id).is_empty());
    }
    run.finish();
}

#[test]
fn ten_thousand_samples_in_order_without_loss() {
    let run = TestRun::new();
    {
        let a = Ports::open(&run.id, "plant").unwrap();
        let b = Ports::open(&run.id, "bank").unwrap();
        let mut sub = b.subscriber::<StateSample>().unwrap();
        let mut publ = a.publisher::<StateSample>().unwrap();
        let n = 10_000u64;
        let mut next_sent = 0u64;
        let mut expected = 0u64;
        let mut burst = 1u64;
        while next_sent < n {
            // Bursts of 1..=SUBSCRIBER_BUFFER samples, then drain: never more than the buffer.
            let end = (next_sent + burst).min(n);
            while next_sent < end {
                publ.send(&state(next_sent)).unwrap();
                next_sent += 1;
            }
            while let Some(s) = sub.try_recv().unwrap() {
                assert_eq!(s.seq, expected);
                assert_eq!(s.x[0], expected as f64);
                expected += 1;
            }
            burst = burst % SUBSCRIBER_BUFFER as u64 + 1;
        }
        assert_eq!(expected, n);
        assert_eq!(sub.received(), n);
        assert_eq!(sub.skipped(), 0);
    }
    run.finish();
}

#[test]
fn latest_skips_and_counts() {
    let run = TestRun::new();
    {
        let a = Ports::open(&run.id, "plant").unwrap();
        let b = Ports::open(&run.id, "supervisor").unwrap();
        let mut sub = b.subscriber::<StateSample>().unwrap();
        let mut publ = a.publisher::<StateSample>().unwrap();
        assert_eq!(sub.latest().unwrap(), None);
        for k in 0..5 {
            publ.send(&state(k)).unwrap();
        }
        assert_eq!(sub.latest().unwrap().map(|s| s.seq), Some(4));
        assert_eq!(sub.skipped(), 4);
        assert_eq!(sub.latest().unwrap(), None);
        // Overflow: the buffer keeps the newest SUBSCRIBER_BUFFER samples, the publisher never
        // blocks.
        for k in 100..300 {
            publ.send(&state(k)).unwrap();
        }
        let first = sub.try_recv().unwrap().unwrap();
        assert_eq!(first.seq, 300 - SUBSCRIBER_BUFFER as u64);
        assert_eq!(sub.latest().unwrap().map(|s| s.seq), Some(299));
        assert_eq!(sub.skipped(), 4 + SUBSCRIBER_BUFFER as u64 - 2);
        // latest() drained the notifications too: an event wait now times out.
        let d = monotonic_ns() + 5_000_000;
        assert_eq!(sub.wait(&Wait::Event, Some(d)).unwrap(), None);
    }
    run.finish();
}

#[test]
fn runs_do_not_see_each_other() {
    let r1 = TestRun::new();
    let r2 = TestRun::new();
    {
        let a1 = Ports::open(&r1.id, "plant").unwrap();
        let a2 = Ports::open(&r2.id, "plant").unwrap();
        let mut sub1 = a1.subscriber::<StateSample>().unwrap();
        let mut sub2 = a2.subscriber::<StateSample>().unwrap();
        // One publisher per topic and run: both succeed, so the services are distinct.
        let mut pub1 = a1.publisher::<StateSample>().unwrap();
        let mut pub2 = a2.publisher::<StateSample>().unwrap();
        assert_eq!(pub1.subscriber_count(), 1);
        assert_eq!(pub2.subscriber_count(), 1);
        pub1.send(&state(1)).unwrap();
        pub2.send(&state(2)).unwrap();
        pub2.send(&state(3)).unwrap();
        assert_eq!(sub1.latest().unwrap().map(|s| s.seq), Some(1));
        assert_eq!(sub1.skipped(), 0);
        assert_eq!(sub2.try_recv().unwrap().map(|s| s.seq), Some(2));
        assert_eq!(sub2.try_recv().unwrap().map(|s| s.seq), Some(3));
        assert_eq!(sub2.try_recv().unwrap(), None);
        assert!(files_of(&r1.id).iter().all(|f| !f.contains(r2.id.as_str())));
    }
    r1.finish();
    r2.finish();
}

#[test]
fn wait_returns_none_after_the_deadline() {
    let run = TestRun::new();
    {
        let a = Ports::open(&run.id, "plant").unwrap();
        let b = Ports::open(&run.id, "bank").unwrap();
        let mut sub = b.subscriber::<TorqueSample>().unwrap();
        let mut publ = a.publisher::<TorqueSample>().unwrap();
        for w in [
            Wait::Event,
            Wait::Hybrid { spin_ns: 100_000 },
            Wait::Yield,
            Wait::Spin,
            Wait::Window { lead_ns: 200_000 },
        ] {
            let deadline = monotonic_ns() + 10_000_000;
            assert_eq!(sub.wait(&w, Some(deadline)).unwrap(), None, "{w}");
            assert!(
                monotonic_ns() >= deadline,
                "{w} returned before the deadline"
            );
            // A deadline already passed: a sample that is there is still returned.
            publ.send(&torque(7)).unwrap();
            let got = sub.wait(&w, Some(deadline)).unwrap();
            assert_eq!(got.map(|t| t.seq), Some(7), "{w}");
        }
        // A notification left pending by try_recv costs a poll, never a wrong answer.
        publ.send(&torque(8)).unwrap();
        assert_eq!(sub.try_recv().unwrap().map(|t| t.seq), Some(8));
        let deadline = monotonic_ns() + 5_000_000;
        assert_eq!(sub.wait(&Wait::Event, Some(deadline)).unwrap(), None);
    }
    run.finish();
}

/// Plant thread: publish state k, wait for torque k. Bank thread: wait for state, answer.
fn lockstep_between_threads(wait: Wait, n: u64) {
    let run = TestRun::new();
    let id = run.id.clone();
    let ready = Arc::new(Barrier::new(2));
    let bank = {
        let id = id.clone();
        let ready = ready.clone();
        std::thread::spawn(move || {
            let ports = Ports::open(&id, "bank").unwrap();
            let mut s_sub = ports.subscriber::<StateSample>().unwrap();
            let mut t_pub = ports.publisher::<TorqueSample>().unwrap();
            ready.wait();
            let mut answered = 0u64;
            loop {
                let deadline = monotonic_ns() + 10_000_000_000;
                let s = s_sub
                    .wait(&wait, Some(deadline))
                    .unwrap()
                    .expect("state timed out");
                assert_eq!(s.seq, answered);
                let mut t = torque(s.seq);
                t.t_state_ns = s.t_pub_ns;
                t.flags = s.flags & FLAG_LAST;
                t_pub.send(&t).unwrap();
                answered += 1;
                if s.flags & FLAG_LAST != 0 {
                    return answered;
                }
            }
        })
    };
    let plant_ports = Ports::open(&id, "plant").unwrap();
    let mut t_sub = plant_ports.subscriber::<TorqueSample>().unwrap();
    let mut s_pub = plant_ports.publisher::<StateSample>().unwrap();
    ready.wait();
    for k in 0..n {
        let mut s = state(k);
        if k + 1 == n {
            s.flags |= FLAG_LAST;
        }
        s_pub.send(&s).unwrap();
        let deadline = monotonic_ns() + 10_000_000_000;
        let t = t_sub
            .wait(&wait, Some(deadline))
            .unwrap()
            .expect("torque timed out");
        assert_eq!(t.seq, k);
        assert_eq!(t.t_state_ns, s.t_pub_ns);
        assert!(t.t_pub_ns > 0);
    }
    assert_eq!(bank.join().unwrap(), n);
    assert_eq!(t_sub.received(), n);
    assert_eq!(t_sub.try_recv().unwrap(), None);
    drop((t_sub, s_pub, plant_ports));
    run.finish();
}

#[test]
fn lockstep_between_threads_with_event_wait() {
    lockstep_between_threads(Wait::Event, 2_000);
}

#[test]
fn lockstep_between_threads_with_yield_wait() {
    lockstep_between_threads(Wait::Yield, 2_000);
}

#[test]
fn lockstep_between_threads_with_hybrid_wait() {
    lockstep_between_threads(Wait::Hybrid { spin_ns: 5_000 }, 1_000);
}

/// The child half of `cleanup_after_a_killed_process`: does nothing unless started by it.
#[test]
fn crash_child() {
    let Ok(id) = std::env::var(CRASH_CHILD_ENV) else {
        return;
    };
    let id: RunId = id.parse().unwrap();
    let ports = Ports::open(&id, "doomed").unwrap();
    let _sub = ports.subscriber::<TorqueSample>().unwrap();
    let mut publ = ports.publisher::<StateSample>().unwrap();
    publ.send(&state(0)).unwrap();
    println!("CHILD READY");
    loop {
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
}

#[test]
fn cleanup_after_a_killed_process() {
    let run = TestRun::new();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "crash_child", "--nocapture", "--test-threads=1"])
        .env(CRASH_CHILD_ENV, run.id.as_str())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let ready = BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.contains("CHILD READY"));
    child.kill().unwrap(); // SIGKILL: nothing of the child's is cleaned up.
    child.wait().unwrap();
    assert!(ready, "the child never got ready");
    assert!(!files_of(&run.id).is_empty());

    // The killed node's publisher slot is still taken until the run is cleaned up.
    {
        let p = Ports::open(&run.id, "survivor").unwrap();
        assert!(p.publisher::<StateSample>().is_err());
    }
    let report = Ports::cleanup_run(&run.id).unwrap();
    assert_eq!(report.dead_nodes, 1, "{report:?}");
    assert!(files_of(&run.id).is_empty(), "{:?}", files_of(&run.id));

    // The run id is usable again.
    {
        let p = Ports::open(&run.id, "again").unwrap();
        let mut sub = p.subscriber::<StateSample>().unwrap();
        let mut publ = p.publisher::<StateSample>().unwrap();
        publ.send(&state(5)).unwrap();
        assert_eq!(sub.try_recv().unwrap().map(|s| s.seq), Some(5));
    }
    run.finish();
}

/// The time-triggered window on a shared grid: the publisher sends sample k at grid instant
/// `t0 + k * period`; the subscriber sleeps to `grid_k - lead` (`open_window`), then polls
/// (`wait` with the window) until `grid_k + period / 2`. Accounting only: every sample arrives
/// once, in order, on its own tick; a window that slept never returned before it opened.
#[test]
fn window_wait_on_a_shared_grid() {
    let run = TestRun::new();
    let id = run.id.clone();
    let n = 200u64;
    let period = 1_000_000u64;
    let wait = Wait::Window { lead_ns: 200_000 };
    let ready = Arc::new(Barrier::new(2));
    let t0 = Arc::new(AtomicU64::new(0));
    let publisher = {
        let (id, ready, t0) = (id.clone(), ready.clone(), t0.clone());
        std::thread::spawn(move || {
            let ports = Ports::open(&id, "plant").unwrap();
            let mut p = ports.publisher::<StateSample>().unwrap();
            ready.wait();
            let start = monotonic_ns() + 5 * period;
            t0.store(start, Ordering::SeqCst);
            ready.wait();
            for k in 0..n {
                runtime::clock::sleep_until_ns(start + k * period);
                p.send(&state(k)).unwrap();
            }
            // Keep the publisher alive until the subscriber is done.
            ready.wait();
        })
    };
    let ports = Ports::open(&id, "bank").unwrap();
    let mut sub = ports.subscriber::<StateSample>().unwrap();
    ready.wait();
    ready.wait();
    let start = t0.load(Ordering::SeqCst);
    let (mut got, mut slept, mut on_own_tick) = (0u64, 0u64, 0u64);
    let mut next_seq = 0u64;
    for k in 0..n {
        let expected = start + k * period;
        let o = wait.open_window(expected);
        assert_eq!(o.open_ns, expected - 200_000);
        if o.slept {
            slept += 1;
            assert!(o.woke_ns >= o.open_ns);
        }
        // Drain whatever is due (a late window may find more than one sample).
        while let Some(s) = sub.wait(&wait, Some(expected + period / 2)).unwrap() {
            assert_eq!(s.seq, next_seq, "samples in order, none lost or repeated");
            if s.seq == k {
                on_own_tick += 1;
            }
            next_seq += 1;
            got += 1;
            if s.seq >= k {
                break;
            }
        }
    }
    // Whatever a very late window left behind is still there.
    while let Some(s) = sub.try_recv().unwrap() {
        assert_eq!(s.seq, next_seq);
        next_seq += 1;
        got += 1;
    }
    ready.wait();
    publisher.join().unwrap();
    assert_eq!(got, n);
    assert_eq!(sub.received(), n);
    // Windows open before the samples are due: most ticks slept and got their own sample
    // (counts, not times: a loaded machine may delay some).
    assert!(
        slept > 0 && on_own_tick > 0,
        "slept {slept}, own tick {on_own_tick}"
    );
    drop((sub, ports));
    run.finish();
}

/// Keyed services: one payload type, one stream per key, each with its own publisher; an
/// observer opens only an existing service and never creates one.
#[test]
fn keyed_streams_are_separate_and_observers_do_not_create_services() {
    let run = TestRun::new();
    {
        let a = Ports::open(&run.id, "a").unwrap();
        let b = Ports::open(&run.id, "b").unwrap();
        let watcher = Ports::open(&run.id, "watcher").unwrap();
        let err = watcher.observer::<StateSample>(Some("one")).unwrap_err();
        assert!(
            matches!(&err, PortError::Service { service, cause }
                if service == "runtime-test::StateSample.v1/one" && cause.contains("DoesNotExist")),
            "{err}"
        );
        for bad in ["", "event", "a/b", &"k".repeat(41)] {
            assert!(
                matches!(
                    a.keyed_publisher::<StateSample>(bad),
                    Err(PortError::InvalidKey(_))
                ),
                "{bad:?}"
            );
        }
        let mut one = a.keyed_publisher::<StateSample>("one").unwrap();
        let mut two = b.keyed_publisher::<StateSample>("two").unwrap();
        assert_eq!(one.service_name(), "runtime-test::StateSample.v1/one");
        let mut see_one = watcher.observer::<StateSample>(Some("one")).unwrap();
        let mut see_two = watcher.keyed_subscriber::<StateSample>("two").unwrap();
        one.send(&state(1)).unwrap();
        two.send(&state(2)).unwrap();
        assert_eq!(see_one.try_recv().unwrap().map(|s| s.seq), Some(1));
        assert_eq!(see_one.try_recv().unwrap(), None);
        assert_eq!(see_two.latest().unwrap().map(|s| s.seq), Some(2));
        // A second publisher on a key is refused like on any service.
        assert!(matches!(
            b.keyed_publisher::<StateSample>("one"),
            Err(PortError::CreatePort {
                port: "publisher",
                ..
            })
        ));
        let names = Ports::alive_nodes(&run.id).unwrap();
        assert_eq!(names, ["a", "b", "watcher"]);
        assert!(Ports::list_runs()
            .iter()
            .any(|(r, n)| r == &run.id && n.len() == 3));
    }
    assert!(!Ports::list_runs().iter().any(|(r, _)| r == &run.id));
    run.finish();
}

/// A subscriber that never reads (a stuck live view) cannot hold the publisher back: every
/// send returns at once (safe overflow drops the observer's oldest sample), and the observer
/// then finds exactly the newest SUBSCRIBER_BUFFER samples, in order.
#[test]
fn a_stuck_observer_does_not_stall_the_publisher() {
    const SENT: u64 = 50_000;
    let run = TestRun::new();
    {
        let watcher = Ports::open(&run.id, "watcher").unwrap();
        let (created_tx, created_rx) = std::sync::mpsc::channel();
        let (sent_tx, sent_rx) = std::sync::mpsc::channel();
        let read_done = Arc::new(Barrier::new(2));
        let publisher = {
            let id = run.id.clone();
            let read_done = read_done.clone();
            std::thread::spawn(move || {
                let ports = Ports::open(&id, "publisher").unwrap();
                let mut p = ports.keyed_publisher::<StateSample>("status").unwrap();
                created_tx.send(()).unwrap();
                // Wait for the observer to be attached before the stream starts.
                while p.subscriber_count() < 1 {
                    std::thread::yield_now();
                }
                for k in 0..SENT {
                    p.send(&state(k)).unwrap();
                }
                sent_tx.send(p.sent()).unwrap();
                read_done.wait();
            })
        };
        created_rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("publisher created");
        let mut stuck = watcher.observer::<StateSample>(Some("status")).unwrap();
        // The watchdog: a publisher blocked by the observer would never report.
        let sent = sent_rx
            .recv_timeout(std::time::Duration::from_secs(120))
            .expect("the publisher stalled behind a subscriber that does not read");
        assert_eq!(sent, SENT);
        let mut got = Vec::new();
        while let Some(s) = stuck.try_recv().unwrap() {
            got.push(s.seq);
        }
        let want: Vec<u64> = (SENT - SUBSCRIBER_BUFFER as u64..SENT).collect();
        assert_eq!(got, want, "the observer keeps the newest samples, in order");
        read_done.wait();
        publisher.join().unwrap();
    }
    run.finish();
}

/// A poll loop marks its last look at the clock, so a state's unseen wait is counted from the
/// later of its publication and that look (`offcpu::unseen_ns`); an event wait, or a loop that
/// shares its CPU, leaves nothing unseen.
#[test]
fn a_poll_loop_marks_where_it_looked() {
    use runtime::offcpu::{set_yields_hand_over, unseen_ns};
    let run = TestRun::new();
    {
        let a = Ports::open(&run.id, "plant").unwrap();
        let b = Ports::open(&run.id, "supervisor").unwrap();
        let mut sub = b.subscriber::<StateSample>().unwrap();
        let mut publ = a.publisher::<StateSample>().unwrap();
        set_yields_hand_over(false);
        let window = Wait::Window { lead_ns: 200_000 };
        for w in [window, Wait::Yield, Wait::Spin] {
            let deadline = monotonic_ns() + 2_000_000;
            assert_eq!(sub.wait(&w, Some(deadline)).unwrap(), None, "{w}");
            // Published "long ago" (before the loop's last look): counted from the look.
            let long_ago = deadline - 1_000_000;
            let now = monotonic_ns();
            let unseen = unseen_ns(long_ago, now);
            assert!(
                unseen <= now - deadline && unseen < now - long_ago,
                "{w}: {unseen} ns"
            );
            // Published after the look: counted from the publication.
            assert_eq!(unseen_ns(now - 10, now), 10, "{w}");
        }
        // There at once: it waited for this loop from its first look at most.
        publ.send(&state(1)).unwrap();
        let entered = monotonic_ns();
        assert!(sub.wait(&window, None).unwrap().is_some());
        let now = monotonic_ns();
        assert!(unseen_ns(0, now) <= now - entered);
        // An event wait: blocked, not polling.
        let deadline = monotonic_ns() + 1_000_000;
        assert_eq!(sub.wait(&Wait::Event, Some(deadline)).unwrap(), None);
        assert_eq!(unseen_ns(0, monotonic_ns()), 0);
        // Sharing its CPU, a gap is a sibling's turn.
        assert_eq!(
            sub.wait(&window, Some(monotonic_ns() + 100_000)).unwrap(),
            None
        );
        set_yields_hand_over(true);
        assert_eq!(unseen_ns(0, monotonic_ns()), 0);
    }
    run.finish();
}
