//! The estimator's per-cycle work (push truth, poll a frame, corrupt, validate) allocates
//! nothing after construction, in both perception modes, with dropouts and solver failures.
//!
//! A single test in this file, counted per thread by [`caging_runtime::alloc_count`].

mod common;

use caging_runtime::alloc_count::{
    Allocations, CountingAllocator, allocations_during, assert_counter_sees_allocations,
};
use caging_runtime::scenario::PerceptionMode;
use caging_runtime::{Estimate, Limits, MAX_ROBOTS, Scenario, Validate};
use common::*;
use vision_stub::{CorruptionWindow, Estimator, apply_corruption};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn the_estimator_step_does_not_allocate() {
    assert_counter_sees_allocations();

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
        let ((), allocations) = allocations_during(|| {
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
        assert_eq!(
            allocations,
            Allocations::NONE,
            "{mode:?}: allocated in {frames} frames"
        );
    }
}
