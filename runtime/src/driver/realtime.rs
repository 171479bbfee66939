//! The realtime driver: one cycle per period of the [`RtLoop`], at the monotonic clock; or,
//! triggered, one cycle per wake-up of a [`Wake`] (an agent's estimate arrived), with the
//! period as a deadline.

use crate::clock::monotonic_ns;
use crate::lockstep::Wake;
use crate::rt_loop::{Cycle, OverrunAction, RtLoop};
use crate::shutdown::termination_requested;
use crate::task::{CycleContext, Task, TaskPorts, Wired};
use crate::watch::PeerLiveness;

use super::{DriverError, Exit, LoopConfig};

pub(super) fn run<T: Task, P: TaskPorts<T>>(
    wired: &mut Wired<T, P>,
    rt: &mut RtLoop,
    config: &LoopConfig,
    peers: &dyn PeerLiveness,
) -> Result<Exit, DriverError> {
    cycles(wired, rt, config, peers, |rt| Ok(rt.wait_for_next_cycle()))
}

/// Cycles when `wake` is notified (its waiter drained on every wake-up), or, when nothing came
/// within a period of the last cycle, at that deadline: so a missing trigger leaves the task
/// running its own staleness rules on time, as on the periodic grid. Blocks without spinning:
/// the trigger comes at its publisher's rate, not within microseconds of the last cycle.
pub(super) fn run_triggered<T: Task, P: TaskPorts<T>>(
    wired: &mut Wired<T, P>,
    rt: &mut RtLoop,
    config: &LoopConfig,
    peers: &dyn PeerLiveness,
    wake: &Wake,
) -> Result<Exit, DriverError> {
    cycles(wired, rt, config, peers, |rt| {
        wake.wait_until(rt.next_deadline_ns())
            .map_err(DriverError::Wait)?;
        Ok(rt.begin_triggered_cycle())
    })
}

/// The one realtime loop: the task's first output, then a cycle after every `wait`. The two
/// drivers differ only in how they wait.
fn cycles<T: Task, P: TaskPorts<T>>(
    wired: &mut Wired<T, P>,
    rt: &mut RtLoop,
    config: &LoopConfig,
    peers: &dyn PeerLiveness,
    mut wait: impl FnMut(&mut RtLoop) -> Result<Cycle, DriverError>,
) -> Result<Exit, DriverError> {
    let mut first = CycleContext::wall(monotonic_ns());
    first.lost_mask = peers.dead_mask();
    if wired.task.first_output(&first, &mut wired.output) {
        wired
            .send(&first)
            .map_err(|e| DriverError::Step(e.into()))?;
    }
    let mut last_action = OverrunAction::None;
    loop {
        if termination_requested() {
            return Ok(Exit::Terminated);
        }
        if config.max_cycles.is_some_and(|m| rt.stats().cycles >= m) {
            return Ok(Exit::Finished);
        }
        let cycle = wait(rt)?;
        if termination_requested() {
            return Ok(Exit::Terminated);
        }
        let cx = CycleContext {
            wake_late_ns: cycle.wake_late_ns,
            overrun: last_action,
            loop_stats: rt.stats(),
            lost_mask: peers.dead_mask(),
            ..CycleContext::wall(monotonic_ns())
        };
        wired.step(&cx)?;
        last_action = rt.end_cycle();
        if last_action == OverrunAction::Abort {
            tracing::error!(node = config.name, "overrun policy `abort` ends the loop");
            return Ok(Exit::OverrunAbort);
        }
    }
}
