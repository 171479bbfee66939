//! The lockstep driver: one cycle per world tick, at the tick's simulated time. A follower
//! answers the ticks its role is given; the leader publishes them.

use crate::lockstep::{Flow, Follower, Leader, POLL_SLICE};
use crate::rt_loop::RtLoop;
use crate::shutdown::termination_requested;
use crate::task::{CycleContext, Task, TaskPorts, Wired};
use crate::watch::PeerLiveness;

use super::{DriverError, Exit, LoopConfig};

/// Waits for each trigger, runs the cycle for its tick, then acknowledges it. Overruns are
/// counted, not acted on (acting would make the run depend on the machine's load).
pub(super) fn follow<T: Task, P: TaskPorts<T>>(
    wired: &mut Wired<T, P>,
    rt: &mut RtLoop,
    follower: &mut Follower,
) -> Result<Exit, DriverError> {
    while !termination_requested() {
        let Some(trigger) = follower.poll_with(POLL_SLICE, || wired.ports.next_trigger())? else {
            continue;
        };
        rt.begin_cycle();
        let cx = CycleContext {
            tick: Some(trigger.tick),
            loop_stats: rt.stats(),
            lost_mask: trigger.lost_mask,
            ..CycleContext::simulated(follower.now_ns(&trigger))
        };
        wired.step(&cx)?;
        follower.ack(&trigger).map_err(DriverError::Ack)?;
        rt.end_cycle();
    }
    Ok(Exit::Terminated)
}

/// Publishes tick k (the task's output), waits until every participant answered it (see
/// [`Leader::sync`]), then runs the cycle that makes tick k + 1.
pub(super) fn lead<T: Task, P: TaskPorts<T>>(
    wired: &mut Wired<T, P>,
    rt: &mut RtLoop,
    leader: &mut Leader,
    config: &LoopConfig,
    peers: &dyn PeerLiveness,
) -> Result<Exit, DriverError> {
    if leader.await_ready()? == Flow::Stop {
        return Ok(Exit::Terminated);
    }
    let at = |leader: &Leader, tick: u64| CycleContext {
        tick: Some(tick),
        lost_mask: leader.lost_mask(),
        ..CycleContext::simulated(leader.now_ns(tick))
    };
    // Tick 0 is published whether or not the task asks: followers wait for it.
    let _ = wired.task.first_output(&at(leader, 0), &mut wired.output);
    let mut tick = 0u64;
    loop {
        if termination_requested() {
            return Ok(Exit::Terminated);
        }
        if config.max_cycles.is_some_and(|m| tick >= m) {
            return Ok(Exit::Finished);
        }
        wired
            .send(&at(leader, tick))
            .map_err(|e| DriverError::Step(e.into()))?;
        if leader.sync(tick, || peers.dead_mask())? == Flow::Stop {
            return Ok(Exit::Terminated);
        }
        rt.begin_cycle();
        let cx = CycleContext {
            loop_stats: rt.stats(),
            ..at(leader, tick)
        };
        wired
            .advance(&cx)
            .map_err(|e| DriverError::Step(e.into()))?;
        rt.end_cycle();
        tick += 1;
    }
}
