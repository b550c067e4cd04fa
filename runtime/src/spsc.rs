//! A bounded single-producer single-consumer ring whose producer never waits: the loop's
//! hand-over of records to a writer thread.
//!
//! Why not a `crossbeam_channel::bounded` (what the loops used until 2026-12-24): its
//! `try_send` is lock-free, not wait-free. When the ring is full and the reader has claimed the
//! slot the writer needs but not yet released it, the sender spins and then `sched_yield`s
//! until the reader finishes. A SCHED_FIFO sender and a SCHED_OTHER reader on the same CPU
//! then deadlock for as long as the reader is not moved to another CPU: measured at 10 kHz
//! beside two CPU hogs, the supervisor's loop spent 8-33 ms in a single span, on the CPU for
//! 98 % of it, its row queue full (`long_spans.csv`), every tick of it late. Here the producer
//! reads the consumer's index once: a slot not yet released counts as full, and the record is
//! dropped (the caller counts it), at once.
//!
//! Memory order: the producer writes a slot, then publishes `tail` (Release); the consumer
//! reads `tail` (Acquire), the slot, then publishes `head` (Release), which the producer reads
//! (Acquire) before reusing the slot. Each index has one writer.

use core::cell::UnsafeCell;
use core::marker::PhantomData;
use core::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

struct Ring<T> {
    /// A power of two: `index & mask` stays continuous where `usize` wraps.
    slots: Box<[UnsafeCell<MaybeUninit<T>>]>,
    mask: usize,
    /// Next slot the consumer reads (written by the consumer only).
    head: AtomicUsize,
    /// Next slot the producer writes (written by the producer only).
    tail: AtomicUsize,
    producer_gone: AtomicBool,
    consumer_gone: AtomicBool,
}

// SAFETY: a slot is accessed by one side at a time, handed over through `head` and `tail`
// with Release/Acquire; `T: Send` moves between the two threads.
unsafe impl<T: Send> Sync for Ring<T> {}

impl<T> Drop for Ring<T> {
    fn drop(&mut self) {
        let (head, tail) = (*self.head.get_mut(), *self.tail.get_mut());
        let mut i = head;
        while i != tail {
            // SAFETY: slots in head..tail were written and not read; both sides are gone.
            unsafe { (*self.slots[i & self.mask].get()).assume_init_drop() };
            i = i.wrapping_add(1);
        }
    }
}

/// The writing end (one thread: `Send`, not `Sync`).
pub struct Producer<T> {
    ring: Arc<Ring<T>>,
    _not_sync: PhantomData<core::cell::Cell<()>>,
}

/// The reading end (one thread: `Send`, not `Sync`).
pub struct Consumer<T> {
    ring: Arc<Ring<T>>,
    _not_sync: PhantomData<core::cell::Cell<()>>,
}

/// Why [`Consumer::try_pop`] returned nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TryPop {
    /// Nothing to read now.
    Empty,
    /// Nothing to read, ever: the producer is gone and everything it wrote was read.
    Disconnected,
}

/// A ring of at least `capacity` records (rounded up to a power of two), allocated now.
pub fn channel<T: Send>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    channel_from(capacity, 0)
}

/// [`channel`] with both indices starting at `start` (tests: the wrap of `usize`).
fn channel_from<T: Send>(capacity: usize, start: usize) -> (Producer<T>, Consumer<T>) {
    let capacity = capacity.max(1).next_power_of_two();
    let ring = Arc::new(Ring {
        slots: (0..capacity)
            .map(|_| UnsafeCell::new(MaybeUninit::uninit()))
            .collect(),
        mask: capacity - 1,
        head: AtomicUsize::new(start),
        tail: AtomicUsize::new(start),
        producer_gone: AtomicBool::new(false),
        consumer_gone: AtomicBool::new(false),
    });
    (
        Producer {
            ring: ring.clone(),
            _not_sync: PhantomData,
        },
        Consumer {
            ring,
            _not_sync: PhantomData,
        },
    )
}

impl<T> Producer<T> {
    /// Writes `value` if a slot is free, else gives it back at once: never waits, never
    /// allocates, takes no lock.
    #[inline]
    pub fn try_push(&self, value: T) -> Result<(), T> {
        let r = &*self.ring;
        let tail = r.tail.load(Ordering::Relaxed);
        let head = r.head.load(Ordering::Acquire);
        if tail.wrapping_sub(head) >= r.slots.len() || r.consumer_gone.load(Ordering::Relaxed) {
            return Err(value);
        }
        // SAFETY: the slot at `tail` is free (the consumer released it: `head` above) and only
        // this producer writes it until `tail` is published.
        unsafe { (*r.slots[tail & r.mask].get()).write(value) };
        r.tail.store(tail.wrapping_add(1), Ordering::Release);
        Ok(())
    }

    /// Writes `value`, waiting (sleeping 100 us at a time) while the ring is full: for a
    /// lockstep run, which must lose nothing. Gives it back if the consumer is gone.
    pub fn push_waiting(&self, mut value: T) -> Result<(), T> {
        loop {
            match self.try_push(value) {
                Ok(()) => return Ok(()),
                Err(v) if self.ring.consumer_gone.load(Ordering::Acquire) => return Err(v),
                Err(v) => {
                    value = v;
                    std::thread::sleep(std::time::Duration::from_micros(100));
                }
            }
        }
    }

    /// The ring's capacity (a power of two).
    pub fn capacity(&self) -> usize {
        self.ring.slots.len()
    }
}

impl<T> Drop for Producer<T> {
    fn drop(&mut self) {
        self.ring.producer_gone.store(true, Ordering::Release);
    }
}

impl<T> Consumer<T> {
    /// The oldest record, if any.
    #[inline]
    pub fn try_pop(&self) -> Result<T, TryPop> {
        let r = &*self.ring;
        // Read before the emptiness check: a producer gone after it cannot have written more.
        let gone = r.producer_gone.load(Ordering::Acquire);
        let head = r.head.load(Ordering::Relaxed);
        let tail = r.tail.load(Ordering::Acquire);
        if head == tail {
            return Err(if gone {
                TryPop::Disconnected
            } else {
                TryPop::Empty
            });
        }
        // SAFETY: the slot at `head` was written and published (`tail` above); only this
        // consumer reads it until `head` is published.
        let value = unsafe { (*r.slots[head & r.mask].get()).assume_init_read() };
        r.head.store(head.wrapping_add(1), Ordering::Release);
        Ok(value)
    }
}

impl<T> Consumer<T> {
    /// The records there now, oldest first.
    pub fn try_iter(&self) -> impl Iterator<Item = T> + '_ {
        std::iter::from_fn(|| self.try_pop().ok())
    }

    /// Every record until the producer is gone, sleeping 100 us while the ring is empty (a
    /// writer thread's or a test's loop).
    pub fn iter_until_disconnected(&self) -> impl Iterator<Item = T> + '_ {
        std::iter::from_fn(|| loop {
            match self.try_pop() {
                Ok(v) => return Some(v),
                Err(TryPop::Disconnected) => return None,
                Err(TryPop::Empty) => std::thread::sleep(std::time::Duration::from_micros(100)),
            }
        })
    }
}

impl<T> Drop for Consumer<T> {
    fn drop(&mut self) {
        self.ring.consumer_gone.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_gives_back_at_once_and_order_is_kept() {
        assert_eq!(
            channel::<u64>(3).0.capacity(),
            4,
            "rounded up to a power of two"
        );
        let (tx, rx) = channel::<u64>(2);
        tx.try_push(0).unwrap();
        tx.try_push(1).unwrap();
        assert_eq!(rx.try_pop(), Ok(0));
        tx.try_push(2).unwrap();
        assert_eq!(tx.try_push(3), Err(3), "full");
        assert_eq!(rx.try_pop(), Ok(1));
        tx.try_push(3).unwrap();
        assert_eq!(
            (0..2).map(|_| rx.try_pop().unwrap()).collect::<Vec<_>>(),
            [2, 3]
        );
        assert_eq!(rx.try_pop(), Err(TryPop::Empty));
        tx.try_push(4).unwrap();
        tx.try_push(5).unwrap();
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), [4, 5]);
        tx.try_push(6).unwrap();
        drop(tx);
        assert_eq!(rx.iter_until_disconnected().collect::<Vec<_>>(), [6]);
        assert_eq!(rx.try_pop(), Err(TryPop::Disconnected));
    }

    #[test]
    fn what_was_written_before_the_producer_left_is_read() {
        let (tx, rx) = channel::<String>(4);
        tx.try_push("a".into()).unwrap();
        tx.try_push("b".into()).unwrap();
        drop(tx);
        assert_eq!(rx.try_pop().as_deref(), Ok("a"));
        assert_eq!(rx.try_pop().as_deref(), Ok("b"));
        assert_eq!(rx.try_pop(), Err(TryPop::Disconnected));
        // Records left in the ring are dropped with it (no leak under Miri/ASan; here: no
        // double drop either).
        let (tx, rx) = channel::<String>(2);
        tx.try_push("left".into()).unwrap();
        drop((tx, rx));
    }

    /// Where `usize` wraps, the slots follow on: nothing overwritten, nothing read twice, and
    /// what is left in the ring is dropped once.
    #[test]
    fn the_indices_wrap_cleanly_and_leftovers_drop_once() {
        use std::rc::Rc;
        let (tx, rx) = channel_from::<u64>(3, usize::MAX - 5);
        let mut next = 0u64;
        for v in 0..20u64 {
            tx.try_push(v).unwrap();
            if v % 2 == 1 {
                assert_eq!(rx.try_pop(), Ok(next));
                next += 1;
            }
            while tx.capacity() as u64 <= v + 1 - next {
                assert_eq!(rx.try_pop(), Ok(next));
                next += 1;
            }
        }
        assert_eq!(
            rx.try_iter().collect::<Vec<_>>(),
            (next..20).collect::<Vec<_>>()
        );
        // Drops: an Rc per record, three left in the ring when it goes.
        struct Counted(#[allow(dead_code)] Rc<()>);
        unsafe impl Send for Counted {}
        let alive = Rc::new(());
        let (tx, rx) = channel_from::<Counted>(4, usize::MAX - 1);
        for _ in 0..4 {
            assert!(tx.try_push(Counted(alive.clone())).is_ok());
        }
        drop(rx.try_pop().unwrap());
        assert_eq!(Rc::strong_count(&alive), 4);
        drop((tx, rx));
        assert_eq!(
            Rc::strong_count(&alive),
            1,
            "left records dropped exactly once"
        );
    }

    #[test]
    fn a_gone_consumer_refuses_and_the_waiting_push_returns() {
        let (tx, rx) = channel::<u32>(1);
        tx.try_push(1).unwrap();
        drop(rx);
        assert_eq!(tx.try_push(2), Err(2));
        assert_eq!(tx.push_waiting(3), Err(3));
    }

    /// Two threads, a small ring: every record arrives once, in order, and the count of what
    /// was refused plus what arrived is what was offered.
    #[test]
    fn across_threads_nothing_is_lost_or_duplicated() {
        const N: u64 = 200_000;
        let (tx, rx) = channel::<u64>(16);
        let producer = std::thread::spawn(move || {
            let mut refused = 0u64;
            for v in 0..N {
                if tx.try_push(v).is_err() {
                    refused += 1;
                }
            }
            refused
        });
        let mut got = Vec::with_capacity(N as usize);
        loop {
            match rx.try_pop() {
                Ok(v) => got.push(v),
                Err(TryPop::Empty) => std::hint::spin_loop(),
                Err(TryPop::Disconnected) => break,
            }
        }
        let refused = producer.join().unwrap();
        assert!(got.windows(2).all(|w| w[0] < w[1]), "out of order or twice");
        assert_eq!(got.len() as u64 + refused, N);
        // The lockstep push loses nothing.
        let (tx, rx) = channel::<u64>(4);
        let producer = std::thread::spawn(move || {
            for v in 0..10_000 {
                tx.push_waiting(v).unwrap();
            }
        });
        let mut next = 0u64;
        loop {
            match rx.try_pop() {
                Ok(v) => {
                    assert_eq!(v, next);
                    next += 1;
                }
                Err(TryPop::Empty) => std::thread::yield_now(),
                Err(TryPop::Disconnected) => break,
            }
        }
        producer.join().unwrap();
        assert_eq!(next, 10_000);
    }
}
