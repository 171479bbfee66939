//! The realtime driver runs a task allocating nothing of its own per cycle: counted on the
//! loop thread, from one process step to another 1000 cycles later, so wake-up, receive,
//! process, publish, loop timing and telemetry are all inside the window.
//!
//! A file of its own with a single test: nothing else runs in the process while it counts
//! ([`caging_runtime::alloc_count`], on the loop thread only).

use std::time::Duration;

use caging_runtime::alloc_count::{
    CountingAllocator, assert_counter_sees_allocations, is_counting,
};
use caging_runtime::driver::{Driver, Exit, LoopConfig};
use caging_runtime::watch::NoPeers;
use caging_runtime::{
    CycleContext, Limits, PublishError, Publisher, ReceiveError, RtConfig, RunNamespace,
    Subscriber, TaskPorts, Topic, Wired, WorldState, create_node, liveliness,
};

mod common;
use common::EchoTask;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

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
        if is_counting() {
            self.publishes_counted += 1;
        }
        self.publisher.publish(out)
    }
}

#[test]
fn the_realtime_driver_runs_a_task_allocating_nothing_of_its_own_per_cycle() {
    assert_counter_sees_allocations();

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
        let task = EchoTask::counting(50, 1050);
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
        let allocations = wired.task.counted.expect("the window closed").count;
        assert_eq!(
            allocations, publishes,
            "{allocations} allocations in 1000 driven cycles with {publishes} publishes"
        );
    }
    liveliness::remove_run(&namespace).unwrap();
}
