//! One task, two drivers (docs/architecture.md, section 3 "Timing: one task, two drivers").
//!
//! A process's work per cycle is one [`Task::process`] step: inputs in, outputs out, no I/O,
//! no allocation, no clock reading (the time is in the [`CycleContext`]). Its [`TaskPorts`]
//! take the inputs from iceoryx2 before the step and publish the outputs after it. A driver
//! ([`crate::driver`]) decides when a cycle happens and what time it is: the realtime driver
//! on the period of a hard real-time loop, the lockstep driver once per world tick at that
//! tick's simulated time. Both call the same step, so a process has one loop body, and tests
//! call it directly, one cycle at a time, on any clock they like.

use crate::clock::monotonic_ns;
use crate::lockstep::Trigger;
use crate::ports::{PublishError, ReceiveError};
use crate::rt_loop::OverrunAction;
use crate::samples::LoopStats;

/// Where a cycle's time comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeBase {
    /// CLOCK_MONOTONIC (realtime): a stamp is the clock when it is taken.
    Wall,
    /// Lockstep or a test: every stamp of the cycle is its simulated time.
    Simulated,
}

/// What the driver tells a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleContext {
    /// The cycle's time in ns: the monotonic clock at wake-up, or the tick's simulated time.
    pub now_ns: u64,
    /// The world tick being answered (lockstep); `None` in realtime.
    pub tick: Option<u64>,
    /// How late the cycle woke past its deadline (always 0 in lockstep).
    pub wake_late_ns: u64,
    /// The loop's verdict on the previous cycle under the overrun policy (always
    /// [`OverrunAction::None`] in lockstep: acting on it would make a run depend on load).
    pub overrun: OverrunAction,
    /// The loop's counters so far, for status samples.
    pub loop_stats: LoopStats,
    /// Bit i: robot i's agent is known dead or lost (the dead-node scan in realtime,
    /// world-sim's verdict in lockstep).
    pub lost_mask: u64,
    pub time_base: TimeBase,
}

impl CycleContext {
    /// A cycle at simulated time `now_ns` with nothing else to report (tests, lockstep).
    pub fn simulated(now_ns: u64) -> Self {
        Self {
            now_ns,
            tick: None,
            wake_late_ns: 0,
            overrun: OverrunAction::None,
            loop_stats: LoopStats::default(),
            lost_mask: 0,
            time_base: TimeBase::Simulated,
        }
    }

    /// A realtime cycle that woke at `now_ns` (monotonic).
    pub fn wall(now_ns: u64) -> Self {
        Self {
            time_base: TimeBase::Wall,
            ..Self::simulated(now_ns)
        }
    }

    /// A stamp for a sample published now: the monotonic clock (realtime) or the cycle's
    /// simulated time.
    pub fn stamp_ns(&self) -> u64 {
        match self.time_base {
            TimeBase::Wall => monotonic_ns(),
            TimeBase::Simulated => self.now_ns,
        }
    }

    /// Is robot `k` known dead or lost?
    pub fn is_lost(&self, k: usize) -> bool {
        k < 64 && (self.lost_mask >> k) & 1 == 1
    }
}

/// A process's per-cycle work, in the spirit of a copper-rs task.
pub trait Task {
    /// What the ports took in for this cycle.
    type Input;
    /// What the ports publish after it.
    type Output;

    /// One cycle. Must not allocate, lock, sleep or do I/O.
    fn process(&mut self, cx: &CycleContext, input: &Self::Input, output: &mut Self::Output);

    /// Fills `output` before the first cycle and says whether to publish it (world-sim's
    /// tick 0). Most tasks publish nothing before their first cycle.
    fn first_output(&mut self, _cx: &CycleContext, _output: &mut Self::Output) -> bool {
        false
    }
}

/// A task's I/O: reads its inputs before a cycle, publishes its outputs after.
pub trait TaskPorts<T: Task> {
    fn receive(&mut self, cx: &CycleContext, input: &mut T::Input) -> Result<(), ReceiveError>;
    /// May adjust the outputs on their way out (stamps, injected faults).
    fn send(&mut self, cx: &CycleContext, output: &mut T::Output) -> Result<(), PublishError>;

    /// What [`Wired`] calls to publish: by default [`TaskPorts::send`] of the output the task
    /// built. Ports that publish in place override it and write the sample into the
    /// shared-memory loan straight from the task's own state (world-sim fills its WorldState
    /// from the physics this way), so no value is built in the output first and copied in.
    fn send_from(
        &mut self,
        cx: &CycleContext,
        _task: &T,
        output: &mut T::Output,
    ) -> Result<(), PublishError> {
        self.send(cx, output)
    }

    /// For a lockstep follower whose trigger is its own input (vision-stub: the tick's
    /// WorldState): takes the next input, holds it for the next [`TaskPorts::receive`], and
    /// says which tick it is. Reading the trigger and the input from one subscriber is what
    /// keeps them the same sample.
    fn next_trigger(&mut self) -> Result<Option<Trigger>, ReceiveError> {
        Ok(None)
    }
}

/// Receiving or publishing failed during a cycle.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Publish(#[from] PublishError),
}

/// A task wired to its ports, with the buffers between them (allocated once, reused).
pub struct Wired<T: Task, P: TaskPorts<T>> {
    pub task: T,
    pub ports: P,
    pub input: T::Input,
    pub output: T::Output,
}

impl<T: Task, P: TaskPorts<T>> Wired<T, P> {
    pub fn new(task: T, ports: P, input: T::Input, output: T::Output) -> Self {
        Self {
            task,
            ports,
            input,
            output,
        }
    }

    /// Receive, process, publish: one whole cycle.
    pub fn step(&mut self, cx: &CycleContext) -> Result<(), StepError> {
        self.advance(cx)?;
        self.send(cx)?;
        Ok(())
    }

    /// Receive and process, without publishing (world-sim publishes at the top of a tick).
    pub fn advance(&mut self, cx: &CycleContext) -> Result<(), ReceiveError> {
        self.ports.receive(cx, &mut self.input)?;
        self.task.process(cx, &self.input, &mut self.output);
        Ok(())
    }

    /// Publishes the current output.
    pub fn send(&mut self, cx: &CycleContext) -> Result<(), PublishError> {
        self.ports.send_from(cx, &self.task, &mut self.output)
    }
}
