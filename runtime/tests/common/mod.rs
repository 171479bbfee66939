//! The task the drivers' allocation tests run: echoes the tick it received, and opens and closes
//! the allocation-counting window on the loop thread at two chosen cycles.

use caging_runtime::alloc_count::{Allocations, Window};
use caging_runtime::{CycleContext, Task, WorldState};

/// Turns counting on at cycle `count_from` and off at `count_to`, on the loop thread.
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
