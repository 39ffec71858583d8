//! Wait-free hand-over from a receive thread to the real-time loop.
//!
//! [`latest`] is a triple buffer: the writer always has a slot of its own to fill, the reader
//! always has a slot of its own to read, and the third is exchanged with one atomic swap. Neither
//! side ever waits for the other, nor spins, nor allocates; the reader sees the most recent
//! complete value. [`queue`] is a bounded single-producer single-consumer ring for values that
//! must all be delivered in order (ball detections); when it is full the newest value is dropped
//! and counted, so the producer never waits either.

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};

const INDEX_MASK: u8 = 0b011;
const FRESH: u8 = 0b100;

struct Triple<T> {
    slots: [UnsafeCell<T>; 3],
    /// The exchanged slot's index, with `FRESH` set when the writer put a new value there.
    middle: AtomicU8,
}

// SAFETY: each slot is accessed by exactly one side at a time: the writer owns `write_index`,
// the reader owns `read_index`, and ownership of the middle slot moves only through the atomic
// swap (AcqRel), which orders the writes to a slot before the reads of it.
unsafe impl<T: Send> Sync for Triple<T> {}

/// The writing half of a [`latest`] hand-over; owned by one thread.
pub struct LatestWriter<T> {
    shared: Arc<Triple<T>>,
    write_index: u8,
}

/// The reading half of a [`latest`] hand-over; owned by one thread.
pub struct LatestReader<T> {
    shared: Arc<Triple<T>>,
    read_index: u8,
}

/// A single-slot "latest value" hand-over, starting with `initial` in every slot.
pub fn latest<T: Copy + Send>(initial: T) -> (LatestWriter<T>, LatestReader<T>) {
    let shared = Arc::new(Triple {
        slots: [
            UnsafeCell::new(initial),
            UnsafeCell::new(initial),
            UnsafeCell::new(initial),
        ],
        middle: AtomicU8::new(1),
    });
    (
        LatestWriter {
            shared: Arc::clone(&shared),
            write_index: 0,
        },
        LatestReader {
            shared,
            read_index: 2,
        },
    )
}

impl<T: Copy + Send> LatestWriter<T> {
    /// Make `value` the latest one. Wait-free.
    pub fn publish(&mut self, value: T) {
        // SAFETY: `write_index` is owned by this writer (see `Triple`).
        unsafe { *self.shared.slots[usize::from(self.write_index)].get() = value };
        let previous = self
            .shared
            .middle
            .swap(self.write_index | FRESH, Ordering::AcqRel);
        self.write_index = previous & INDEX_MASK;
    }
}

impl<T: Copy + Send> LatestReader<T> {
    /// The most recent value and whether it is new since the previous call. Wait-free.
    pub fn read(&mut self) -> (T, bool) {
        let fresh = self.shared.middle.load(Ordering::Relaxed) & FRESH != 0;
        if fresh {
            let previous = self.shared.middle.swap(self.read_index, Ordering::AcqRel);
            self.read_index = previous & INDEX_MASK;
        }
        // SAFETY: `read_index` is owned by this reader (see `Triple`).
        (
            unsafe { *self.shared.slots[usize::from(self.read_index)].get() },
            fresh,
        )
    }
}

impl<T: Copy + Send> LatestReader<Option<T>> {
    /// The value published since the previous call, if any (a slot that starts empty and is
    /// filled by each publish: the remote's last input, a command to send). Wait-free.
    pub fn fresh(&mut self) -> Option<T> {
        match self.read() {
            (value, true) => value,
            (_, false) => None,
        }
    }
}

struct Ring<T, const N: usize> {
    slots: [UnsafeCell<T>; N],
    /// Next slot to write (producer-owned, read by the consumer).
    head: AtomicUsize,
    /// Next slot to read (consumer-owned, read by the producer).
    tail: AtomicUsize,
    dropped: AtomicU64,
}

// SAFETY: slots between tail and head belong to the consumer, the others to the producer;
// head/tail are published with Release and read with Acquire.
unsafe impl<T: Send, const N: usize> Sync for Ring<T, N> {}

/// The producing half of a [`queue`].
pub struct QueueProducer<T, const N: usize> {
    shared: Arc<Ring<T, N>>,
}

/// The consuming half of a [`queue`].
pub struct QueueConsumer<T, const N: usize> {
    shared: Arc<Ring<T, N>>,
}

/// A bounded single-producer single-consumer queue of `N − 1` values.
pub fn queue<T: Copy + Send, const N: usize>(
    filler: T,
) -> (QueueProducer<T, N>, QueueConsumer<T, N>) {
    let shared = Arc::new(Ring {
        slots: core::array::from_fn(|_| UnsafeCell::new(filler)),
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
        dropped: AtomicU64::new(0),
    });
    (
        QueueProducer {
            shared: Arc::clone(&shared),
        },
        QueueConsumer { shared },
    )
}

impl<T: Copy + Send, const N: usize> QueueProducer<T, N> {
    /// Append `value`; when the queue is full it is dropped, counted, and `false` returned.
    pub fn push(&mut self, value: T) -> bool {
        let head = self.shared.head.load(Ordering::Relaxed);
        let next = (head + 1) % N;
        if next == self.shared.tail.load(Ordering::Acquire) {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: slot `head` is not between tail and head, so the producer owns it.
        unsafe { *self.shared.slots[head].get() = value };
        self.shared.head.store(next, Ordering::Release);
        true
    }
}

impl<T: Copy + Send, const N: usize> QueueConsumer<T, N> {
    /// The oldest value, if any.
    pub fn pop(&mut self) -> Option<T> {
        let tail = self.shared.tail.load(Ordering::Relaxed);
        if tail == self.shared.head.load(Ordering::Acquire) {
            return None;
        }
        // SAFETY: slot `tail` is between tail and head, so the consumer owns it.
        let value = unsafe { *self.shared.slots[tail].get() };
        self.shared.tail.store((tail + 1) % N, Ordering::Release);
        Some(value)
    }

    /// Values dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}
