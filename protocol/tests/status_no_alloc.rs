//! The loop's hand-over to its status thread allocates nothing: `StatusBoard::publish`, every
//! tick, while a status thread reads snapshots beside it. And the reader only ever sees a
//! status published whole by one tick.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use protocol::status::{LoopStatus, StatusBoard};
use test_support::{counted, counter_sees_allocations};

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

/// Every field a function of the tick: a torn snapshot breaks the relation.
fn status_of(k: u64) -> LoopStatus {
    LoopStatus {
        tick: k,
        active: (k % 5) as u32,
        episodes: (k / 1000) as u32,
        in_episode: k % 2 == 1,
        flags: (k % 7) as u32,
        v_active: k as f64 * 0.5,
        threshold: -(k as f64),
        late: [k, 2 * k, 3 * k, 4 * k],
        safe_state_at: k + 1,
        drive_fault_at: k + 2,
    }
}

#[test]
fn the_loops_hand_over_does_not_allocate() {
    assert!(
        counter_sees_allocations(),
        "the counting allocator is armed"
    );
    const TICKS: u64 = 200_000;
    let board = Arc::new(StatusBoard::new());
    let done = Arc::new(AtomicBool::new(false));
    let saw_one = Arc::new(AtomicBool::new(false));
    let reader = {
        let (board, done, saw_one) = (board.clone(), done.clone(), saw_one.clone());
        std::thread::spawn(move || {
            let mut seen = 0u64;
            let mut last = 0u64;
            while !done.load(Ordering::Relaxed) {
                if let Some((n, s)) = board.snapshot() {
                    assert_eq!(s, status_of(s.tick), "torn snapshot after {n} writes");
                    assert!(s.tick >= last, "ticks go backwards");
                    last = s.tick;
                    seen += 1;
                    saw_one.store(true, Ordering::Relaxed);
                }
            }
            seen
        })
    };
    // At least TICKS ticks, and on until the reader ran beside them (a busy machine may not
    // schedule it within the first TICKS: then the writer yields to it between ticks).
    let (published, allocations) = counted(|| {
        let mut k = 0u64;
        while k < TICKS || !saw_one.load(Ordering::Relaxed) {
            board.publish(&status_of(k));
            k += 1;
            if k >= TICKS {
                std::thread::yield_now();
            }
        }
        k
    });
    done.store(true, Ordering::Relaxed);
    let seen = reader.join().unwrap();
    assert_eq!(allocations, 0, "the loop's hand-over allocated");
    assert!(seen > 0, "the reader saw no snapshot");
    assert_eq!(
        board.snapshot(),
        Some((published, status_of(published - 1)))
    );
}
