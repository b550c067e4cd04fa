//! A single-writer sequence lock over `W` 64-bit words: how a cyclic loop hands a consistent
//! snapshot of its numbers to a non-real-time thread without blocking, allocating or locking.
//!
//! The writer (the loop) never waits: [`SeqLock::write`] is `W + 2` atomic stores and a fence.
//! A reader retries while a write is in progress or happened under it, so it only ever returns
//! a snapshot written whole by one `write` (never a mix of two ticks). The reader is the one
//! that may spin, and it gives up after [`READ_TRIES`] attempts (a writer preempted mid-write)
//! instead of spinning forever.
//!
//! Only one thread may write (the loop that owns the numbers); any number may read. The
//! orderings are the classic ones (Boehm, "Can seqlocks get along with programming language
//! memory models?", 2012): every word is an atomic, so a torn read is detected, never a data
//! race.
//!
//! ```
//! use runtime::seqlock::SeqLock;
//! let lock = SeqLock::<2>::new();
//! lock.write(&[7, 49]);
//! let (writes, words) = lock.read().unwrap();
//! assert_eq!((writes, words), (1, [7, 49]));
//! ```

use core::sync::atomic::{fence, AtomicU64, Ordering};

/// Attempts [`SeqLock::read`] makes before it gives up (the writer kept writing under it).
pub const READ_TRIES: usize = 10_000;

/// `W` words written by one thread, read whole by others. See the module doc.
#[derive(Debug)]
pub struct SeqLock<const W: usize> {
    /// Twice the number of completed writes; odd while a write is in progress.
    seq: AtomicU64,
    words: [AtomicU64; W],
}

impl<const W: usize> Default for SeqLock<W> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const W: usize> SeqLock<W> {
    /// All words zero, no write yet.
    pub const fn new() -> Self {
        SeqLock {
            seq: AtomicU64::new(0),
            words: [const { AtomicU64::new(0) }; W],
        }
    }

    /// Publishes `words` as one snapshot. Never blocks, allocates or locks. Single writer:
    /// two threads writing the same lock may leave readers a torn snapshot.
    #[inline]
    pub fn write(&self, words: &[u64; W]) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, &w) in self.words.iter().zip(words) {
            slot.store(w, Ordering::Relaxed);
        }
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The last snapshot written whole and how many writes there were so far (0: none yet,
    /// the words are all zero). `None` only if every one of [`READ_TRIES`] attempts raced a
    /// write.
    pub fn read(&self) -> Option<(u64, [u64; W])> {
        for attempt in 0..READ_TRIES {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 0 {
                let mut out = [0u64; W];
                for (o, slot) in out.iter_mut().zip(&self.words) {
                    *o = slot.load(Ordering::Relaxed);
                }
                fence(Ordering::Acquire);
                if self.seq.load(Ordering::Relaxed) == s1 {
                    return Some((s1 / 2, out));
                }
            }
            if attempt % 64 == 63 {
                std::thread::yield_now();
            } else {
                core::hint::spin_loop();
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_reader_never_sees_a_torn_snapshot() {
        // Every snapshot is (k, 2k, 3k, ...): a torn one breaks the relation.
        const W: usize = 6;
        let lock = Arc::new(SeqLock::<W>::new());
        let writer = {
            let lock = lock.clone();
            std::thread::spawn(move || {
                for k in 1..=200_000u64 {
                    lock.write(&core::array::from_fn(|i| k * (i as u64 + 1)));
                }
            })
        };
        let mut seen = 0u64;
        let mut last_writes = 0;
        while !writer.is_finished() || seen == 0 {
            let (writes, w) = lock.read().expect("the writer does not write forever");
            assert!(writes >= last_writes, "writes go backwards");
            last_writes = writes;
            for (i, v) in w.iter().enumerate() {
                assert_eq!(*v, w[0] * (i as u64 + 1), "torn snapshot {w:?}");
            }
            assert_eq!(w[0], writes, "the snapshot of write {writes}");
            seen += 1;
        }
        writer.join().unwrap();
        assert_eq!(lock.read().unwrap().0, 200_000);
    }
}
