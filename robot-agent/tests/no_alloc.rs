//! The agent's process step allocates nothing once warm: N cycles of taking in an estimate and
//! every teammate's status, then deciding, count 0 allocations; nor does recording the
//! latencies its ports keep per fresh estimate.
//!
//! This file holds a single test so nothing else runs in the process while it counts; the
//! counter ([`caging_runtime::alloc_count`]) is per thread as well, so the harness's own
//! threads cannot be miscounted.

mod common;

use caging_runtime::alloc_count::{
    Allocations, CountingAllocator, allocations_during, assert_counter_sees_allocations,
};
use caging_runtime::rt_loop::LatencyRecorder;
use common::*;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn the_agents_process_step_allocates_nothing_after_warm_up() {
    assert_counter_sees_allocations();

    for scenario in ["pentagon-5", "hexagon-8-diffdrive", "default"] {
        let resolved = shipped(scenario);
        let mut rig = Rig::new(&resolved, 0.8);
        rig.run(200);
        let mut cycles = 0;
        let ((), allocations) = allocations_during(|| {
            for k in 0..2000 {
                // Teammate 1 falls silent half way: the ring re-forms inside the window.
                rig.talking[1] = k < 1000;
                rig.cycle();
                cycles += 1;
            }
        });
        assert_eq!(cycles, 2000);
        assert_eq!(
            allocations,
            Allocations::NONE,
            "{scenario}: allocated in {cycles} cycles"
        );
    }

    // The agent's ports record each fresh estimate's latencies (estimate → control, its split
    // at wake-up and receive, truth → control) into preallocated histograms: any value,
    // beyond their range too, must not grow them.
    let mut recorders: [LatencyRecorder; 5] = Default::default();
    let ((), allocations) = allocations_during(|| {
        for k in 0..10_000u64 {
            for (i, r) in recorders.iter_mut().enumerate() {
                r.record_ns(k.wrapping_mul(1_000_003).wrapping_shl(i as u32));
            }
        }
        recorders[0].record_ns(u64::MAX);
    });
    assert_eq!(
        allocations,
        Allocations::NONE,
        "the latency recorders allocated"
    );
    assert_eq!(recorders[0].count(), 10_001);
}
