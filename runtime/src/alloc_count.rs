//! Counting the heap allocations a piece of code makes: the proof that the real-time loops
//! allocate nothing once warm (docs/architecture.md, section 3 "Timing: one task, two
//! drivers": a cycle must not allocate, lock, sleep or do I/O).
//!
//! Every crate's no-allocation test uses this one counter. A test binary installs it as its
//! global allocator and counts the code under test on the thread that runs it:
//!
//! ```rust,standalone_crate
//! use caging_runtime::alloc_count::{
//!     Allocations, CountingAllocator, allocations_during, assert_counter_sees_allocations,
//! };
//!
//! #[global_allocator]
//! static GLOBAL: CountingAllocator = CountingAllocator;
//!
//! // The counter itself must see allocations, or a zero below proves nothing.
//! assert_counter_sees_allocations();
//!
//! let mut buffer = [0u8; 64];
//! let ((), counted) = allocations_during(|| buffer.fill(7));
//! assert_eq!(counted, Allocations::NONE);
//! ```
//!
//! Counting is per thread: only allocations made by the thread that switched counting on, while
//! it is on, are counted, so the test harness's and other threads' allocations cannot be
//! miscounted. Code that runs on other threads is not counted; measure it on its own thread.
//! Keep a counting test alone in its test file (its own process) all the same.
//!
//! Without `#[global_allocator]` installed nothing is counted and every window reads
//! [`Allocations::NONE`]; hence each test first calls [`assert_counter_sees_allocations`].

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::marker::PhantomData;

/// A global allocator that forwards every call to [`System`] and counts, on the current thread
/// while counting is switched on ([`allocations_during`], [`Window`]), the allocations made and
/// the bytes asked for. Install it in a test binary:
///
/// ```rust,ignore
/// #[global_allocator]
/// static GLOBAL: CountingAllocator = CountingAllocator;
/// ```
///
/// An allocation is a call to `alloc`, `alloc_zeroed` or `realloc` (a `realloc` counts its new
/// size); `dealloc` is not counted.
pub struct CountingAllocator;

/// Allocations made, and bytes asked for, by one thread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Allocations {
    /// Calls of `alloc`, `alloc_zeroed` and `realloc`.
    pub count: u64,
    /// Bytes those calls asked for (a `realloc`'s new size).
    pub bytes: u64,
}

impl Allocations {
    /// No allocation at all.
    pub const NONE: Self = Self { count: 0, bytes: 0 };

    /// What was counted since `earlier`, a reading of the same thread's totals.
    fn since(self, earlier: Self) -> Self {
        Self {
            count: self.count.wrapping_sub(earlier.count),
            bytes: self.bytes.wrapping_sub(earlier.bytes),
        }
    }
}

/// One thread's counter. `Cell`s of plain integers without a destructor: const-initialised,
/// they never allocate, and the allocator may touch them at any time.
struct Counter {
    on: Cell<bool>,
    count: Cell<u64>,
    bytes: Cell<u64>,
}

thread_local! {
    static COUNTER: Counter = const {
        Counter {
            on: Cell::new(false),
            count: Cell::new(0),
            bytes: Cell::new(0),
        }
    };
}

/// Counts one allocation of `size` bytes if counting is on for this thread. Never panics:
/// `try_with` because the thread-local may be gone while a thread is torn down, and the totals
/// wrap rather than overflow.
fn note(size: usize) {
    let _ = COUNTER.try_with(|c| {
        if c.on.get() {
            c.count.set(c.count.get().wrapping_add(1));
            c.bytes.set(c.bytes.get().wrapping_add(size as u64));
        }
    });
}

/// This thread's totals so far (counted while on), or none if its counter is gone.
fn totals() -> Allocations {
    COUNTER
        .try_with(|c| Allocations {
            count: c.count.get(),
            bytes: c.bytes.get(),
        })
        .unwrap_or_default()
}

/// Switches counting on this thread on or off; returns whether it was on.
fn switch(on: bool) -> bool {
    COUNTER.try_with(|c| c.on.replace(on)).unwrap_or(false)
}

/// Whether counting is on for the current thread (inside [`allocations_during`] or an open
/// [`Window`]).
pub fn is_counting() -> bool {
    COUNTER.try_with(|c| c.on.get()).unwrap_or(false)
}

// SAFETY: every method forwards its arguments unchanged to `System`, which upholds the
// `GlobalAlloc` contract; the counting beside it touches only a const-initialised thread-local
// of `Cell`s without a destructor, so it neither allocates (no recursion into the allocator)
// nor unwinds.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract for `alloc` (a non-zero-size layout) is `System`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract for `alloc_zeroed` is `System`'s.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: `ptr` was allocated by this allocator, that is by `System`, with `layout`;
        // the caller guarantees the rest of `realloc`'s contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by this allocator, that is by `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Runs `f` with counting on for the current thread and returns its result with the
/// allocations it made on this thread. Windows nest: an outer one counts an inner one's too.
pub fn allocations_during<R>(f: impl FnOnce() -> R) -> (R, Allocations) {
    let window = Window::open();
    let result = f();
    (result, window.close())
}

/// Panics unless the counter sees a deliberate allocation (a 16-byte `Vec`) on this thread:
/// [`CountingAllocator`] must be the binary's `#[global_allocator]`, or every count reads zero
/// and proves nothing. Call it first in every test that counts.
#[track_caller]
pub fn assert_counter_sees_allocations() {
    let ((), seen) = allocations_during(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(
        seen.count > 0 && seen.bytes >= 16,
        "the counter did not see a 16-byte allocation ({seen:?}): is CountingAllocator this \
         binary's #[global_allocator]?"
    );
}

/// Counting on the current thread from [`Window::open`] to [`Window::close`], for a window
/// that a closure cannot frame (opened in one call of a task, closed in a later one). Bound to
/// the thread that opened it (not `Send`). Close windows in the reverse order of opening, as
/// nested scopes; dropping one unclosed switches counting back as it was, too.
#[must_use = "counting stays on until the window is closed or dropped"]
pub struct Window {
    start: Allocations,
    was_on: bool,
    _this_thread: PhantomData<*const ()>,
}

impl Window {
    /// Switches counting on for the current thread.
    pub fn open() -> Self {
        let was_on = switch(true);
        Self {
            start: totals(),
            was_on,
            _this_thread: PhantomData,
        }
    }

    /// The allocations counted since the window opened.
    pub fn so_far(&self) -> Allocations {
        totals().since(self.start)
    }

    /// Switches counting back as it was before [`Window::open`]; returns what the window
    /// counted.
    pub fn close(self) -> Allocations {
        self.so_far()
        // Drop switches counting back.
    }
}

impl Drop for Window {
    fn drop(&mut self) {
        switch(self.was_on);
    }
}
