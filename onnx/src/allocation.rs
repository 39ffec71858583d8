//! A counting global allocator, so tests and tools can prove a code path allocates nothing and
//! measure how often tract allocates inside `run`.
//!
//! Install it in a binary or test crate with
//! `#[global_allocator] static A: dribble_onnx::CountingAllocator = dribble_onnx::CountingAllocator;`.
//! Counts are per thread (a thread-local counter with no destructor, safe to touch from inside
//! the allocator), so tests running in parallel do not disturb each other.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};

thread_local! {
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Set once the counting allocator has served a request: until then counts are meaningless.
static ACTIVE: AtomicBool = AtomicBool::new(false);

/// Heap bytes held by the whole process (allocated minus freed).
static LIVE_BYTES: AtomicI64 = AtomicI64::new(0);

/// The system allocator, counting every allocation and reallocation made by the calling thread,
/// and the heap bytes the process holds.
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
        LIVE_BYTES.fetch_add(layout.size() as i64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        ACTIVE.store(true, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(layout.size() as i64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as i64, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        LIVE_BYTES.fetch_add(new_size as i64 - layout.size() as i64, Ordering::Relaxed);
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

/// Heap bytes the process holds now (allocated minus freed); 0 when the counting allocator is
/// not installed.
pub fn live_heap_bytes() -> i64 {
    LIVE_BYTES.load(Ordering::Relaxed)
}
