//! The real-time hot path allocates nothing once running: the loop's timing and histograms,
//! telemetry and the newest-sample read allocate nothing; a publish allocates exactly what
//! iceoryx2 itself allocates per loan (one block), and nothing of ours.
//!
//! A file of its own with a single test, counted by [`caging_runtime::alloc_count`] on the test
//! thread, which runs the loop.

use std::time::Duration;

use caging_runtime::alloc_count::{
    CountingAllocator, allocations_during, assert_counter_sees_allocations,
};
use caging_runtime::{RtConfig, RtLoop, WorldState};

mod common;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn loop_cycles_with_publish_and_receive_allocate_nothing() {
    assert_counter_sees_allocations();

    common::with_world_ports("alloc-test", |publisher, subscriber| {
        let (telemetry_tx, telemetry_rx) = crossbeam_channel::bounded(64);
        let mut rt = RtLoop::new(RtConfig::new(
            Duration::from_micros(500),
            Duration::from_micros(400),
        ))
        .unwrap()
        .with_telemetry(telemetry_tx);
        let mut state = WorldState::ZERO;
        state.robot_count = 3;

        // Allocations inside `publish`, counted apart from the rest of the cycle.
        let mut publish = 0u64;
        let mut cycle = |rt: &mut RtLoop, tick: u64, publish: &mut u64| -> Option<u64> {
            rt.wait_for_next_cycle();
            state.tick = tick;
            let ((), published) = allocations_during(|| publisher.publish(&state).unwrap());
            *publish += published.count;
            let newest = subscriber.latest().unwrap().map(|s| s.tick);
            rt.end_cycle();
            newest
        };
        // Warm-up: connections are established lazily on first use.
        for tick in 0..50 {
            cycle(&mut rt, tick, &mut publish);
        }
        while telemetry_rx.try_recv().is_ok() {}

        publish = 0;
        let mut received = 0;
        // The loop runs on this thread, and nothing of ours runs on another: counting this
        // thread sees every allocation of the cycles.
        let ((), all) = allocations_during(|| {
            for tick in 50..1050 {
                if cycle(&mut rt, tick, &mut publish) == Some(tick) {
                    received += 1;
                }
                if tick % 32 == 0 {
                    // Draining in the test is the "telemetry thread"; it runs between cycles
                    // here.
                    while telemetry_rx.try_recv().is_ok() {}
                }
            }
        });
        let rest = all.count - publish;
        assert_eq!(rest, 0, "{rest} allocations in 1000 cycles outside publish");
        // iceoryx2 0.10 heap-allocates one small reference-counted block per loaned sample
        // (ChunkMutSharedState::new in src/port/details/chunk_mut_shared_state.rs). That is
        // upstream and bounded; pin it at exactly one so any further allocation fails here.
        assert_eq!(
            publish, 1000,
            "publish allocated {publish} times in 1000 cycles"
        );
        assert_eq!(received, 1000);
        assert_eq!(rt.stats().cycles, 1050);
    });
}
