//! The per-tick port operations allocate nothing once connected: `Subscriber::try_recv`,
//! `latest` and `wait` (every strategy, with and without a timeout). `Publisher::send` makes at
//! most one allocation: iceoryx2 0.10's `Publisher::loan_uninit` allocates an `Rc` per sample.
//!
//! A counting global allocator counts only what the measuring thread allocates while armed.

use runtime::clock::monotonic_ns;
use runtime::ports::{Ports, RunId};
use runtime::wait::Wait;

mod common;
use common::{StateSample, TorqueSample};
use test_support::counted;

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

/// Removes the run's files even when the test panics.
struct Cleanup(RunId);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = Ports::cleanup_run(&self.0);
    }
}

#[test]
fn tick_operations_do_not_allocate() {
    let run = RunId::generate();
    let _cleanup = Cleanup(run.clone());
    {
        let a = Ports::open(&run, "plant").unwrap();
        let b = Ports::open(&run, "bank").unwrap();
        let mut s_sub = b.subscriber::<StateSample>().unwrap();
        let mut s_pub = a.publisher::<StateSample>().unwrap();
        let mut t_sub = a.subscriber::<TorqueSample>().unwrap();
        let mut t_pub = b.publisher::<TorqueSample>().unwrap();
        // Warm-up: the first send and receive establish the connections.
        s_pub.send(&StateSample::default()).unwrap();
        s_sub.wait(&Wait::Event, None).unwrap().unwrap();
        t_pub.send(&TorqueSample::default()).unwrap();
        t_sub.latest().unwrap().unwrap();

        let strategies = [
            Wait::Spin,
            Wait::Yield,
            Wait::Event,
            Wait::Hybrid { spin_ns: 1_000 },
            Wait::Window { lead_ns: 50_000 },
        ];
        let sends = 2_000u64;
        let mut send_allocs = 0;
        let mut other_allocs = 0;
        for k in 1..=sends / 2 {
            let w = &strategies[(k % strategies.len() as u64) as usize];
            // The window's sleep (here: already open, and a short one) allocates nothing.
            let (_, n) = counted(|| w.open_window(monotonic_ns() + 60_000));
            other_allocs += n;
            let s = StateSample {
                seq: k,
                ..Default::default()
            };
            send_allocs += counted(|| s_pub.send(&s).unwrap()).1;
            let (got, n) = counted(|| s_sub.wait(w, Some(monotonic_ns() + 1_000_000_000)).unwrap());
            other_allocs += n;
            assert_eq!(got.map(|s| s.seq), Some(k));
            let t = TorqueSample {
                seq: k,
                ..Default::default()
            };
            send_allocs += counted(|| t_pub.send(&t).unwrap()).1;
            let (got, n) = counted(|| t_sub.latest().unwrap());
            other_allocs += n;
            assert_eq!(got.map(|t| t.seq), Some(k));
            let (got, n) = counted(|| t_sub.try_recv().unwrap());
            other_allocs += n;
            assert_eq!(got, None);
            if k % 100 == 0 {
                let d = monotonic_ns() + 100_000;
                let (got, n) = counted(|| s_sub.wait(w, Some(d)).unwrap());
                other_allocs += n;
                assert_eq!(got, None);
            }
        }
        assert_eq!(
            other_allocs, 0,
            "receive/wait allocated {other_allocs} times"
        );
        assert!(
            send_allocs as u64 <= sends,
            "{send_allocs} allocations in {sends} sends"
        );
    }
    Ports::cleanup_run(&run).unwrap();
}
