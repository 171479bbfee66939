//! The agent's process step allocates nothing once warm: N cycles of taking in an estimate and
//! every teammate's status, then deciding, count 0 allocations.
//!
//! This file holds a single test so nothing else runs in the process while it counts; the
//! counter is per thread as well, so the harness's own threads cannot be miscounted.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::*;

struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATED_BYTES: Cell<u64> = const { Cell::new(0) };
}

fn note(size: usize) {
    // try_with: the thread-locals may be gone while a thread is torn down.
    let _ = COUNTING.try_with(|counting| {
        if counting.get() {
            let _ = ALLOCATED_BYTES.try_with(|b| b.set(b.get() + size as u64 + 1));
        }
    });
}

// SAFETY: every call forwards to the system allocator unchanged; the bookkeeping touches only
// const-initialised thread-locals, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Bytes allocated by this thread during `f` (each allocation counts at least one).
fn bytes_allocated_during(f: impl FnOnce()) -> u64 {
    ALLOCATED_BYTES.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATED_BYTES.with(|a| a.get())
}

#[test]
fn the_agents_process_step_allocates_nothing_after_warm_up() {
    // The counter itself must see allocations, or a zero below proves nothing.
    assert!(bytes_allocated_during(|| drop(std::hint::black_box(vec![1u8; 16]))) > 0);

    for scenario in ["pentagon-5", "hexagon-8-diffdrive", "default"] {
        let resolved = shipped(scenario);
        let mut rig = Rig::new(&resolved, 0.8);
        rig.run(200);
        let mut cycles = 0;
        let bytes = bytes_allocated_during(|| {
            for k in 0..2000 {
                // Teammate 1 falls silent half way: the ring re-forms inside the window.
                rig.talking[1] = k < 1000;
                rig.cycle();
                cycles += 1;
            }
        });
        assert_eq!(cycles, 2000);
        assert_eq!(
            bytes, 0,
            "{scenario}: {bytes} bytes allocated in {cycles} cycles"
        );
    }
}
