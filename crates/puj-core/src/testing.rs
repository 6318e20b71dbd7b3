//! Helpers shared by the tests of puj (feature `test-util`, never in a shipped build).
//!
//! [`CountingAllocator`] is the global allocator of the tests that prove a path allocates
//! nothing: it forwards to the system allocator and counts, per thread, the allocations made
//! while the thread counts. A test crate installs it with
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: puj_core::testing::CountingAllocator = puj_core::testing::CountingAllocator;
//! ```
//!
//! and measures with [`allocations`] (or [`start_counting`], [`count_now`], [`stop_counting`]
//! around code that cannot be a closure). Counting is per thread, so tests may run in parallel
//! and other threads (a recorder, a sender) are not counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The counting global allocator (see the module documentation).
pub struct CountingAllocator;

thread_local! {
    /// `Some(count)` while this thread counts.
    static ALLOCATIONS: Cell<Option<usize>> = const { Cell::new(None) };
}

fn count_one() {
    // `try_with`: the thread-local may already be gone while a thread shuts down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get().map(|n| n + 1)));
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// This thread starts counting from zero.
pub fn start_counting() {
    ALLOCATIONS.with(|c| c.set(Some(0)));
}

/// This thread's allocations since [`start_counting`] (0 when it does not count).
pub fn count_now() -> usize {
    ALLOCATIONS.with(|c| c.get().unwrap_or(0))
}

/// This thread stops counting; returns its allocations since [`start_counting`].
pub fn stop_counting() -> usize {
    ALLOCATIONS.with(|c| c.replace(None)).unwrap_or(0)
}

/// Counts the allocations this thread makes in `f`. Only meaningful in a test binary whose
/// global allocator is [`CountingAllocator`].
pub fn allocations(f: impl FnOnce()) -> usize {
    start_counting();
    f();
    stop_counting()
}

/// A seeded generator, the same on every machine (what [`runner`] draws from).
pub fn rng(seed: u8) -> proptest::test_runner::TestRng {
    use proptest::test_runner::{RngAlgorithm, TestRng};
    TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32])
}

/// A proptest runner with `cases` cases and a fixed seed, no failure files.
pub fn runner(cases: u32, seed: u8) -> proptest::test_runner::TestRunner {
    use proptest::test_runner::{Config, TestRunner};
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        rng(seed),
    )
}
