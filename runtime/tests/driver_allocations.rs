//! The realtime driver runs a task allocating nothing of its own per cycle: counted on the
//! loop thread, from one process step to another 1000 cycles later, so wake-up, receive,
//! process, publish, loop timing and telemetry are all inside the window.
//!
//! A file of its own with a single test: nothing else runs in the process while it counts.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use caging_runtime::driver::{Driver, Exit, LoopConfig};
use caging_runtime::watch::NoPeers;
use caging_runtime::{
    CycleContext, Limits, PublishError, Publisher, ReceiveError, RtConfig, RunNamespace,
    Subscriber, Task, TaskPorts, Topic, Wired, WorldState, create_node, liveliness,
};

struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    // try_with: the thread-locals may be gone while a thread is torn down.
    let _ = COUNTING.try_with(|counting| {
        if counting.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator unchanged; only counts calls, in const-initialised
// thread-locals that never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Turns counting on at cycle `count_from` and off at `count_to`, on the loop thread.
struct EchoTask {
    cycle: u64,
    count_from: u64,
    count_to: u64,
}

impl Task for EchoTask {
    type Input = Option<WorldState>;
    type Output = WorldState;

    fn process(&mut self, _cx: &CycleContext, input: &Option<WorldState>, out: &mut WorldState) {
        if self.cycle == self.count_from {
            ALLOCATIONS.with(|a| a.set(0));
            COUNTING.with(|c| c.set(true));
        }
        if self.cycle == self.count_to {
            COUNTING.with(|c| c.set(false));
        }
        out.tick = self.cycle;
        if let Some(state) = input {
            out.sim_time_ns = state.tick;
        }
        self.cycle += 1;
    }
}

struct EchoPorts {
    publisher: Publisher<WorldState>,
    subscriber: Subscriber<WorldState>,
    publishes_counted: u64,
    received: u64,
}

impl TaskPorts<EchoTask> for EchoPorts {
    fn receive(
        &mut self,
        _cx: &CycleContext,
        input: &mut Option<WorldState>,
    ) -> Result<(), ReceiveError> {
        *input = self.subscriber.latest()?;
        self.received += u64::from(input.is_some());
        Ok(())
    }

    fn send(&mut self, cx: &CycleContext, out: &mut WorldState) -> Result<(), PublishError> {
        out.truth_stamp_ns = cx.stamp_ns();
        if COUNTING.with(|c| c.get()) {
            self.publishes_counted += 1;
        }
        self.publisher.publish(out)
    }
}

#[test]
fn the_realtime_driver_runs_a_task_allocating_nothing_of_its_own_per_cycle() {
    // The counter itself must see allocations, or a zero below proves nothing.
    COUNTING.with(|c| c.set(true));
    drop(std::hint::black_box(vec![1u8; 16]));
    COUNTING.with(|c| c.set(false));
    assert!(ALLOCATIONS.with(|a| a.get()) > 0);

    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let node = create_node(&namespace, "driver-alloc-test").unwrap();
        let limits = Limits::for_robots(3);
        let ports = EchoPorts {
            publisher: Publisher::create(&node, &namespace, Topic::WorldState).unwrap(),
            subscriber: Subscriber::create(&node, &namespace, Topic::WorldState, limits).unwrap(),
            publishes_counted: 0,
            received: 0,
        };
        let task = EchoTask {
            cycle: 0,
            count_from: 50,
            count_to: 1050,
        };
        let mut first = WorldState::ZERO;
        first.robot_count = 3; // valid for the subscriber's limits
        let mut wired = Wired::new(task, ports, None, first);
        let config = LoopConfig {
            name: "driver-alloc-test".into(),
            rt: RtConfig::new(Duration::from_micros(500), Duration::from_micros(400)),
            max_cycles: Some(1100),
        };
        let end = Driver::Realtime.run(&mut wired, &config, &NoPeers).unwrap();
        assert_eq!(end.exit, Exit::Finished);
        assert_eq!(end.summary.cycles, 1100);
        assert!(
            wired.ports.received > 1000,
            "the loop read its own samples back: {}",
            wired.ports.received
        );
        let publishes = wired.ports.publishes_counted;
        assert_eq!(publishes, 1000);
        // iceoryx2 0.10 heap-allocates one block per loaned sample (see loop_allocations.rs):
        // exactly one per publish is upstream's; anything more is ours.
        let allocations = ALLOCATIONS.with(|a| a.get());
        assert_eq!(
            allocations, publishes,
            "{allocations} allocations in 1000 driven cycles with {publishes} publishes"
        );
    }
    liveliness::remove_run(&namespace).unwrap();
}
