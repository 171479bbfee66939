//! The estimator's per-cycle work (push truth, poll a frame, corrupt, validate) allocates
//! nothing after construction, in both perception modes, with dropouts and solver failures.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use caging_runtime::scenario::PerceptionMode;
use caging_runtime::{Estimate, Limits, MAX_ROBOTS, Scenario, Validate};
use common::*;
use vision_stub::{CorruptionWindow, Estimator, apply_corruption};

/// Counts allocations made by the thread that enabled counting.
struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note_allocation() {
    // try_with: the thread-locals may be gone while a thread is torn down.
    let _ = COUNTING.try_with(|counting| {
        if counting.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

// SAFETY: every call forwards to the system allocator unchanged; the bookkeeping touches only
// const-initialised thread-locals, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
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

fn allocations_during(f: impl FnOnce()) -> u64 {
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(|a| a.get())
}

#[test]
fn the_estimator_step_does_not_allocate() {
    // The counter itself must see allocations, or a zero below proves nothing.
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) > 0);

    for mode in [PerceptionMode::Bearings, PerceptionMode::Pose] {
        let n = 8;
        let mut s = Scenario::builtin_default();
        s.robots.count = n;
        s.perception.mode = mode;
        s.perception.dropout_probability = 0.3;
        let r = resolve(&s);
        let limits = Limits::for_robots(n as u32);
        let windows: Vec<CorruptionWindow> = vec!["3@0.5:0.5".parse().unwrap()];
        let mut est = Estimator::new(&r);
        let mut out = vec![Estimate::ZERO; MAX_ROBOTS];
        let truths: Vec<_> = (0..3000).map(|t| truth_at(t, n)).collect();
        let mut frames = 0u64;
        let mut rejected = 0u64;
        let count = allocations_during(|| {
            for w in &truths {
                est.push_truth(w);
                if est.poll_frame(&mut out).is_some() {
                    frames += 1;
                    for e in &mut out[..n] {
                        apply_corruption(&windows, w.tick as f64 * 1e-3, e);
                        rejected += u64::from(e.validate(&limits).is_err());
                    }
                }
            }
        });
        assert!(frames > 250, "{frames}");
        assert!(rejected > 0);
        assert_eq!(count, 0, "{mode:?}: {count} allocations in {frames} frames");
    }
}
