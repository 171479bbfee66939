//! What several of the runtime's tests share: a WorldState publisher and subscriber in a run of
//! their own ([`with_world_ports`]), and the task the drivers' allocation tests run
//! ([`EchoTask`]).
#![allow(dead_code)] // each test binary uses a different part

use caging_runtime::alloc_count::{Allocations, Window};
use caging_runtime::{
    CycleContext, Limits, Publisher, RunNamespace, Subscriber, Task, Topic, WorldState,
    create_node, liveliness,
};

/// Runs `body` with a publisher and a subscriber (limits for 3 robots) on WorldState, on a node
/// named `node` in a fresh run, then checks that the run leaves nothing in /dev/shm.
pub fn with_world_ports<R>(
    node: &str,
    body: impl FnOnce(&Publisher<WorldState>, &mut Subscriber<WorldState>) -> R,
) -> R {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    let result = {
        let node = create_node(&namespace, node).unwrap();
        let publisher =
            Publisher::<WorldState>::create(&node, &namespace, Topic::WorldState).unwrap();
        let mut subscriber = Subscriber::<WorldState>::create(
            &node,
            &namespace,
            Topic::WorldState,
            Limits::for_robots(3),
        )
        .unwrap();
        body(&publisher, &mut subscriber)
    };
    liveliness::remove_run(&namespace).unwrap();
    assert!(liveliness::shm_entries(&namespace).is_empty());
    result
}

/// The task the drivers' allocation tests run: echoes the tick it received, and turns
/// allocation counting on at cycle `count_from` and off at `count_to`, on the loop thread.
pub struct EchoTask {
    cycle: u64,
    count_from: u64,
    count_to: u64,
    window: Option<Window>,
    /// What the window counted, once cycle `count_to` has run.
    pub counted: Option<Allocations>,
}

impl EchoTask {
    pub fn counting(count_from: u64, count_to: u64) -> Self {
        Self {
            cycle: 0,
            count_from,
            count_to,
            window: None,
            counted: None,
        }
    }
}

impl Task for EchoTask {
    type Input = Option<WorldState>;
    type Output = WorldState;

    fn process(&mut self, _cx: &CycleContext, input: &Option<WorldState>, out: &mut WorldState) {
        if self.cycle == self.count_from {
            self.window = Some(Window::open());
        }
        if self.cycle == self.count_to {
            self.counted = self.window.take().map(Window::close);
        }
        out.tick = self.cycle;
        if let Some(state) = input {
            out.sim_time_ns = state.tick;
        }
        self.cycle += 1;
    }
}
