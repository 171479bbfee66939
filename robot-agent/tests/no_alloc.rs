//! The agent's process step allocates nothing once warm: N cycles of taking in an estimate and
//! every teammate's status, then deciding, count 0 allocations.
//!
//! This file holds a single test so nothing else runs in the process while it counts; the
//! counter ([`caging_runtime::alloc_count`]) is per thread as well, so the harness's own
//! threads cannot be miscounted.

mod common;

use caging_runtime::alloc_count::{
    Allocations, CountingAllocator, allocations_during, assert_counter_sees_allocations,
};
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
}
