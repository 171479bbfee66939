//! The real-time hot path allocates nothing once running: the loop's timing and histograms,
//! telemetry and the newest-sample read allocate nothing; a publish allocates exactly what
//! iceoryx2 itself allocates per loan (one block), and nothing of ours.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use caging_runtime::liveliness;
use caging_runtime::{
    Limits, Publisher, RtConfig, RtLoop, RunNamespace, Subscriber, Topic, WorldState, create_node,
};

struct CountingAllocator;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static PUBLISH_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn loop_cycles_with_publish_and_receive_allocate_nothing() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let node = create_node(&namespace, "alloc-test").unwrap();
        let publisher =
            Publisher::<WorldState>::create(&node, &namespace, Topic::WorldState).unwrap();
        let mut subscriber = Subscriber::<WorldState>::create(
            &node,
            &namespace,
            Topic::WorldState,
            Limits::for_robots(3),
        )
        .unwrap();
        let (telemetry_tx, telemetry_rx) = crossbeam_channel::bounded(64);
        let mut rt = RtLoop::new(RtConfig::new(
            Duration::from_micros(500),
            Duration::from_micros(400),
        ))
        .unwrap()
        .with_telemetry(telemetry_tx);
        let mut state = WorldState::ZERO;
        state.robot_count = 3;

        let mut cycle = |rt: &mut RtLoop, tick: u64| -> Option<u64> {
            rt.wait_for_next_cycle();
            state.tick = tick;
            let before_publish = ALLOCATIONS.load(Ordering::Relaxed);
            publisher.publish(&state).unwrap();
            PUBLISH_ALLOCATIONS.fetch_add(
                ALLOCATIONS.load(Ordering::Relaxed) - before_publish,
                Ordering::Relaxed,
            );
            let newest = subscriber.latest().unwrap().map(|s| s.tick);
            rt.end_cycle();
            newest
        };
        // Warm-up: connections are established lazily on first use.
        for tick in 0..50 {
            cycle(&mut rt, tick);
        }
        while telemetry_rx.try_recv().is_ok() {}

        let before = ALLOCATIONS.load(Ordering::Relaxed);
        PUBLISH_ALLOCATIONS.store(0, Ordering::Relaxed);
        let mut received = 0;
        for tick in 50..1050 {
            if cycle(&mut rt, tick) == Some(tick) {
                received += 1;
            }
            if tick % 32 == 0 {
                // Draining in the test is the "telemetry thread"; it runs between cycles here.
                while telemetry_rx.try_recv().is_ok() {}
            }
        }
        let publish = PUBLISH_ALLOCATIONS.load(Ordering::Relaxed);
        let rest = ALLOCATIONS.load(Ordering::Relaxed) - before - publish;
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
    }
    liveliness::remove_run(&namespace).unwrap();
}
