//! A counting global allocator, so tests and tools can prove a code path allocates nothing and
//! measure how often tract allocates inside `run`.
//!
//! Install it in a binary or test crate with
//! `#[global_allocator] static A: dribble_onnx::CountingAllocator = dribble_onnx::CountingAllocator;`.
//! Counts are per thread (a thread-local counter with no destructor, safe to touch from inside
//! the allocator), so tests running in parallel do not disturb each other.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

thread_local! {
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Set once the counting allocator has served a request: until then counts are meaningless.
static ACTIVE: AtomicBool = AtomicBool::new(false);

/// The system allocator, counting every allocation and reallocation made by the calling thread.
pub struct CountingAllocator;

fn count_one() {
    // `try_with` never fails for a const-initialised Cell, but stays panic-free regardless.
    let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` unchanged; counting touches only a thread-local Cell.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        ACTIVE.store(true, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        ACTIVE.store(true, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations (and reallocations) made so far by the calling thread; 0 forever when the
/// counting allocator is not installed.
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// Whether [`CountingAllocator`] is the global allocator of this process (so that
/// [`thread_allocations`] means something).
pub fn counting_active() -> bool {
    if !ACTIVE.load(Ordering::Relaxed) {
        // Any program has allocated by the time it asks; one more probe settles it.
        drop(std::hint::black_box(Box::new(0u8)));
    }
    ACTIVE.load(Ordering::Relaxed)
}
