//! Test helpers shared by the workspace's tests (a dev-dependency only, never shipped).
//!
//! For: the no-allocation tests of the cyclic path (`runtime/tests/no_alloc.rs`,
//! `plant-emulator/tests/no_alloc.rs`, `supervisor/tests/{no_alloc,isolation}.rs`). Not for:
//! production code (nothing here is fast or general), or measuring how much is allocated (it
//! counts calls, not bytes).
//!
//! Main types: [`CountingAllocator`], installed by the test binary as its global allocator,
//! and [`counted`], which runs a closure with the calling thread's allocations counted (or
//! [`Section`], the same without a closure):
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;
//!
//! let (value, allocations) = test_support::counted(|| step());
//! assert_eq!(allocations, 0);
//! ```
//!
//! Only allocations made by the measuring thread while it is armed (inside [`counted`]) are
//! counted, so the test harness and the other tests of the binary, running in parallel,
//! cannot disturb a count. `alloc`, `alloc_zeroed` and `realloc` count; `dealloc` does not
//! (freeing is not allocating, and the cyclic path may drop what it was handed).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting the allocations of armed threads.
pub struct CountingAllocator;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: the slots may already be gone while a thread shuts down.
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to `System`; the bookkeeping touches only
// thread-local `Cell`s with const initializers, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Runs `f` with this thread's allocations counted; returns `f`'s result and how many
/// allocations (`alloc`, `alloc_zeroed`, `realloc` calls) it made. Nested calls count into
/// the outer one too. Counts nothing unless [`CountingAllocator`] is the binary's global
/// allocator: check that with [`counter_sees_allocations`].
pub fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCATIONS.with(Cell::get);
    let was_armed = ARMED.with(|a| a.replace(true));
    let r = f();
    ARMED.with(|a| a.set(was_armed));
    (r, ALLOCATIONS.with(Cell::get) - before)
}

/// A counting section without a closure (for a loop that borrows half the test): started by
/// [`Section::start`], ended by [`Section::stop`], which returns the count. Counts what
/// [`counted`] would.
#[must_use = "stop() returns the count"]
pub struct Section {
    before: usize,
    was_armed: bool,
}

impl Section {
    /// Arms this thread's counter.
    pub fn start() -> Section {
        Section {
            before: ALLOCATIONS.with(Cell::get),
            was_armed: ARMED.with(|a| a.replace(true)),
        }
    }

    /// Disarms it; the allocations this thread made since [`Section::start`].
    pub fn stop(self) -> usize {
        ARMED.with(|a| a.set(self.was_armed));
        ALLOCATIONS.with(Cell::get) - self.before
    }
}

/// Whether the counter works in this binary (a `Vec` allocation is seen): a no-allocation
/// test that forgot `#[global_allocator]` would otherwise pass on nothing.
pub fn counter_sees_allocations() -> bool {
    let (v, n) = counted(|| std::hint::black_box(vec![1u8; 64]));
    drop(v);
    n >= 1
}
