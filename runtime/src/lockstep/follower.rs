//! The follower side of lockstep: vision-stub, each agent, and the launcher's gate.

use std::time::{Duration, Instant};

use crate::namespace::{RunNamespace, Stage, Topic};
use crate::ports::{IpcNode, OpenError, PublishError, Publisher, ReceiveError, Subscriber};
use crate::samples::{StepAck, WorldState};
use crate::validate::Limits;

use super::{READY_REPEAT, WaitError, Wake, Waker, agent_participant, is_due, tick_ns};

/// Says READY on a participant's ack service every [`READY_REPEAT`] until the first tick
/// arrives: samples sent before a subscriber exists are lost, so one READY is not enough.
#[derive(Debug, Clone, Copy)]
struct ReadyRepeat {
    started: bool,
    last: Option<Instant>,
}

impl ReadyRepeat {
    fn new() -> Self {
        Self {
            started: false,
            last: None,
        }
    }

    fn due(&self) -> bool {
        !self.started && self.last.is_none_or(|t| t.elapsed() >= READY_REPEAT)
    }
}

/// What a follower is to answer: a tick, with world-sim's lost-robot mask as the trigger
/// carried it (bit i: robot i is lost).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Trigger {
    pub tick: u64,
    pub lost_mask: u64,
}

/// Who a follower is: what it answers, whom it wakes after its ack.
#[derive(Debug, Clone, PartialEq)]
pub enum Role {
    /// vision-stub: answers every WorldState in order; its ack forwards the lost-robot mask
    /// and it wakes the agents due at that tick (`agent_period_ticks[i]`: agent i's period).
    Vision { agent_period_ticks: Vec<u64> },
    /// Robot `robot`'s agent: answers vision-stub's ack of each tick it is due at.
    Agent { robot: usize, period_ticks: u64 },
    /// The launcher: answers world-sim's gates (it monitors the run while world-sim waits).
    Launcher,
}

enum TriggerPort {
    /// vision-stub's trigger is its input itself, the tick's WorldState: its task's ports
    /// take it and hold it for the cycle ([`crate::TaskPorts::next_trigger`]).
    Input,
    /// Newest ack on the service; with a period, only the ticks due at it, each once.
    Acks {
        acks: Subscriber<StepAck>,
        period_ticks: Option<u64>,
    },
}

/// Receiving, saying READY or waiting failed while a follower looked for its next tick.
#[derive(Debug, thiserror::Error)]
pub enum PollError {
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error("cannot say READY")]
    Ready(#[source] PublishError),
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// The follower side of lockstep: waits for its trigger, and after its cycle acknowledges the
/// tick and wakes who comes next (the due agents for vision-stub, then world-sim).
pub struct Follower {
    triggers: TriggerPort,
    acks: Publisher<StepAck>,
    source: u32,
    forward_lost_mask: bool,
    wake: Wake,
    downstream: Vec<(Waker, u64)>,
    leader: Waker,
    rate_hz: f64,
    ready: ReadyRepeat,
    last_tick: Option<u64>,
}

impl Follower {
    /// Opens the role's ports. `rate_hz` is the world's tick rate (simulated time).
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        role: Role,
        rate_hz: f64,
        limits: Limits,
    ) -> Result<Self, OpenError> {
        let acks_of = |stage| Subscriber::create(node, namespace, Topic::Lockstep(stage), limits);
        let (triggers, ack_stage, source, participant, downstream) = match role {
            Role::Vision { agent_period_ticks } => (
                TriggerPort::Input,
                Stage::Vision,
                StepAck::VISION,
                super::VISION_PARTICIPANT.to_string(),
                agent_period_ticks
                    .iter()
                    .enumerate()
                    .map(|(i, &p)| Ok((Waker::open(node, namespace, &agent_participant(i))?, p)))
                    .collect::<Result<Vec<_>, OpenError>>()?,
            ),
            Role::Agent {
                robot,
                period_ticks,
            } => (
                TriggerPort::Acks {
                    acks: acks_of(Stage::Vision)?,
                    period_ticks: Some(period_ticks),
                },
                Stage::Agents,
                robot as u32,
                agent_participant(robot),
                Vec::new(),
            ),
            Role::Launcher => (
                TriggerPort::Acks {
                    acks: acks_of(Stage::World)?,
                    period_ticks: None,
                },
                Stage::Launcher,
                StepAck::LAUNCHER,
                super::LAUNCHER_PARTICIPANT.to_string(),
                Vec::new(),
            ),
        };
        Ok(Self {
            forward_lost_mask: matches!(triggers, TriggerPort::Input),
            triggers,
            acks: Publisher::create(node, namespace, Topic::Lockstep(ack_stage))?,
            source,
            wake: Wake::create(node, namespace, &participant)?,
            downstream,
            leader: Waker::open(node, namespace, "world")?,
            rate_hz,
            ready: ReadyRepeat::new(),
            last_tick: None,
        })
    }

    /// The next tick to answer, if one arrives within about `timeout`. Says READY (repeated)
    /// until the first one. (The launcher's gate; a task's driver uses [`Follower::poll_with`].)
    pub fn poll(&mut self, timeout: Duration) -> Result<Option<Trigger>, PollError> {
        self.poll_with(timeout, || Ok(None))
    }

    /// [`Follower::poll`], where `from_input` is the task's own trigger source (used by the
    /// roles whose trigger is their input: vision-stub).
    pub fn poll_with(
        &mut self,
        timeout: Duration,
        mut from_input: impl FnMut() -> Result<Option<Trigger>, ReceiveError>,
    ) -> Result<Option<Trigger>, PollError> {
        if self.ready.due() {
            self.acks
                .publish(&StepAck::new(StepAck::READY, self.source))
                .map_err(PollError::Ready)?;
            self.ready.last = Some(Instant::now());
        }
        let mut trigger = self.take(&mut from_input)?;
        if trigger.is_none() {
            self.wake.wait(timeout)?;
            trigger = self.take(&mut from_input)?;
        }
        self.ready.started |= trigger.is_some();
        Ok(trigger)
    }

    fn take(
        &mut self,
        from_input: &mut impl FnMut() -> Result<Option<Trigger>, ReceiveError>,
    ) -> Result<Option<Trigger>, ReceiveError> {
        match &mut self.triggers {
            TriggerPort::Input => from_input(),
            TriggerPort::Acks { acks, period_ticks } => {
                let mut newest: Option<StepAck> = None;
                acks.for_each(|a| {
                    if a.tick != StepAck::READY {
                        newest = Some(*a);
                    }
                })?;
                let Some(ack) = newest else {
                    return Ok(None);
                };
                if let Some(period) = *period_ticks {
                    // Only due ticks, each once: a stale ack seen again must not re-run it.
                    if !is_due(ack.tick, period) || self.last_tick.is_some_and(|t| ack.tick <= t) {
                        return Ok(None);
                    }
                }
                self.last_tick = Some(ack.tick);
                Ok(Some(Trigger {
                    tick: ack.tick,
                    lost_mask: ack.lost_mask,
                }))
            }
        }
    }

    /// Simulated time of the trigger's tick, in nanoseconds.
    pub fn now_ns(&self, trigger: &Trigger) -> u64 {
        tick_ns(trigger.tick, self.rate_hz)
    }

    /// Acknowledges the trigger's tick (every output of the cycle is published), then wakes
    /// the agents due at it (vision-stub) and world-sim.
    pub fn ack(&self, trigger: &Trigger) -> Result<(), PublishError> {
        let mut ack = StepAck::new(trigger.tick, self.source);
        if self.forward_lost_mask {
            ack.lost_mask = trigger.lost_mask;
        }
        self.acks.publish(&ack)?;
        for (waker, period) in &self.downstream {
            if is_due(trigger.tick, *period) {
                waker.wake();
            }
        }
        self.leader.wake();
        Ok(())
    }
}

/// Bit i: robot i is not alive in this WorldState (world-sim lost it).
pub fn lost_mask(state: &WorldState) -> u64 {
    // The mask is one u64: lockstep runs at most 64 robots (MAX_ROBOTS).
    state
        .robots()
        .iter()
        .enumerate()
        .filter(|(_, robot)| robot.alive == 0)
        .fold(0, |mask, (i, _)| mask | 1 << i)
}
