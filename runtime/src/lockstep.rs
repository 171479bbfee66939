//! The deterministic lockstep protocol (docs/architecture.md, section 3 "Timing: one task, two
//! drivers"), shared by every process: wake-ups, the READY handshake, and the two roles,
//! [`Leader`] (world-sim) and [`Follower`] (vision-stub, each agent, the launcher's gate).
//! [`crate::driver`] runs a process's task on them.
//!
//! One world tick k goes: world-sim publishes `WorldState(k)` and wakes vision-stub;
//! vision-stub answers for k (its Estimates, if a frame is due, then a [`StepAck`] carrying
//! world-sim's lost-robot mask) and wakes the agents due at k; each of them publishes its
//! Control and Status for k, then its own ack, and wakes world-sim. On the launcher's monitor
//! ticks world-sim then stops at a gate until the launcher has looked at tick k (and injected
//! any fault due then, while nobody is computing). Then world-sim steps.
//!
//! Time is simulated: tick k is at `k / rate_hz` seconds, and every stamp is that time in
//! nanoseconds. Before tick 0, every participant repeats a READY ack until world-sim, having
//! heard from everyone, publishes tick 0: samples sent before a subscriber exists are lost.
//!
//! Samples travel on publish-subscribe services; the events below only wake a waiting
//! process up, so a lost or spurious wake-up costs at most one wait timeout, never a sample.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use iceoryx2::service::port_factory::event::PortFactory;

use crate::namespace::{RunNamespace, Stage, Topic};
use crate::ports::{IpcNode, OpenError, PublishError, Publisher, ReceiveError, Subscriber};
use crate::samples::{MAX_ROBOTS, StepAck, WorldState};
use crate::scenario::ResolvedScenario;
use crate::shutdown;
use crate::validate::Limits;

/// How long a waiting process sleeps at most before it checks for termination again.
pub const POLL_SLICE: Duration = Duration::from_millis(20);

/// How long a waiting process polls before it blocks.
pub const SPIN: Duration = Duration::from_micros(50);

/// How often a participant repeats READY before tick 0.
pub const READY_REPEAT: Duration = Duration::from_millis(10);

/// How long world-sim waits at start for every participant's READY.
pub const STARTUP_DEADLINE: Duration = Duration::from_secs(30);

/// Default wall-clock time world-sim waits for a due agent's answer before counting it lost.
pub const DEFAULT_STEP_DEADLINE: Duration = Duration::from_millis(1000);

/// The wake-up name of robot `i`'s agent.
pub fn agent_participant(i: usize) -> String {
    format!("robot-{i}")
}

/// Simulated time of `tick` in nanoseconds.
pub fn tick_ns(tick: u64, rate_hz: f64) -> u64 {
    (tick as f64 * 1e9 / rate_hz).round() as u64
}

/// The world ticks per agent period, when the period is a whole number of ticks (lockstep
/// runs agents on ticks `k` with `k % period_ticks == 0`).
pub fn period_ticks(period_ms: f64, rate_hz: f64) -> Option<u64> {
    let ticks = period_ms * 1e-3 * rate_hz;
    let rounded = ticks.round();
    ((ticks - rounded).abs() < 1e-6 && rounded >= 1.0).then_some(rounded as u64)
}

/// Is an agent with this period due at `tick`?
pub fn is_due(tick: u64, period_ticks: u64) -> bool {
    period_ticks > 0 && tick.is_multiple_of(period_ticks)
}

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error(
        "lockstep runs each agent on whole world ticks: robot {robot} has period_ms = {period_ms}, \
         not a multiple of the world's tick ({tick_ms} ms at world.rate_hz = {rate_hz})"
    )]
    PeriodNotWholeTicks {
        robot: usize,
        period_ms: f64,
        tick_ms: f64,
        rate_hz: f64,
    },
}

/// Every agent's period in world ticks, or which one is not a whole number of ticks.
pub fn agent_period_ticks(resolved: &ResolvedScenario) -> Result<Vec<u64>, LockstepError> {
    let rate_hz = resolved.scenario.world.rate_hz;
    resolved
        .agent_timing
        .iter()
        .enumerate()
        .map(|(robot, t)| {
            period_ticks(t.period_ms, rate_hz).ok_or(LockstepError::PeriodNotWholeTicks {
                robot,
                period_ms: t.period_ms,
                tick_ms: 1e3 / rate_hz,
                rate_hz,
            })
        })
        .collect()
}

fn wake_service(participant: &str) -> String {
    format!("caging/wake/{participant}")
}

fn open_event(
    node: &IpcNode,
    namespace: &RunNamespace,
    participant: &str,
) -> Result<PortFactory<ipc::Service>, OpenError> {
    let name = namespace.wake_service_name(participant)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(MAX_ROBOTS + 4)
        .max_listeners(2)
        .max_nodes(MAX_ROBOTS + 8)
        .open_or_create()
        .map_err(|source| OpenError::Event {
            service: wake_service(participant),
            source,
        })
}

/// Waiting for a wake-up failed (not a timeout, not a signal: the event service broke).
#[derive(Debug, thiserror::Error)]
#[error("waiting on {service:?} failed")]
pub struct WaitError {
    pub service: String,
    #[source]
    pub source: ListenerWaitError,
}

/// This process's wake-up: others notify it when a sample it waits for was published.
pub struct Wake {
    listener: Listener<ipc::Service>,
    service: String,
    _service: PortFactory<ipc::Service>,
}

impl Wake {
    pub fn create(
        node: &IpcNode,
        namespace: &RunNamespace,
        participant: &str,
    ) -> Result<Self, OpenError> {
        let service = open_event(node, namespace, participant)?;
        let listener =
            service
                .listener_builder()
                .create()
                .map_err(|source| OpenError::Listener {
                    service: wake_service(participant),
                    source,
                })?;
        Ok(Self {
            listener,
            service: wake_service(participant),
            _service: service,
        })
    }

    /// Sleeps until notified or `timeout` passes; consumes every pending notification.
    /// A signal (SIGTERM asking this process to stop) ends the wait early, without error.
    ///
    /// Polls for [`SPIN`] first: the answer usually comes within microseconds, and waking a
    /// blocked process on an idle virtual CPU costs far more than that.
    pub fn wait(&self, timeout: Duration) -> Result<(), WaitError> {
        let spin_until = Instant::now() + SPIN.min(timeout);
        loop {
            match self.listener.try_wait(|_| {}) {
                Ok(0) => {}
                Ok(_) => return Ok(()),
                Err(source) => return Err(self.error(source)),
            }
            if Instant::now() >= spin_until {
                break;
            }
            std::thread::yield_now();
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(source) => Err(self.error(source)),
        }
    }

    fn error(&self, source: ListenerWaitError) -> WaitError {
        WaitError {
            service: self.service.clone(),
            source,
        }
    }
}

/// Wakes one other participant.
pub struct Waker {
    notifier: Notifier<ipc::Service>,
    _service: PortFactory<ipc::Service>,
}

impl Waker {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        participant: &str,
    ) -> Result<Self, OpenError> {
        let service = open_event(node, namespace, participant)?;
        let notifier =
            service
                .notifier_builder()
                .create()
                .map_err(|source| OpenError::Notifier {
                    service: wake_service(participant),
                    source,
                })?;
        Ok(Self {
            notifier,
            _service: service,
        })
    }

    /// A failed notification is harmless (the waiter re-polls after [`POLL_SLICE`]), so it is
    /// only counted by the caller if it cares.
    pub fn wake(&self) -> bool {
        self.notifier.notify().is_ok()
    }
}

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
                "vision".to_string(),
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
                "launcher".to_string(),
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

/// How world-sim leads.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderConfig {
    /// Agent i is due on ticks that are multiples of `agent_period_ticks[i]`.
    pub agent_period_ticks: Vec<u64>,
    /// Wall-clock wait for a due agent before it counts as lost.
    pub step_deadline: Duration,
    /// Stop at the launcher's gate on ticks that are multiples of this.
    pub gate_every: Option<u64>,
    /// How long to wait at start for every participant's READY.
    pub startup_deadline: Duration,
}

/// Whether the leader goes on after a wait, or termination was requested during it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Go,
    Stop,
}

/// Leading a tick failed.
#[derive(Debug, thiserror::Error)]
pub enum LeadError {
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// vision-stub or the launcher never said READY: the run cannot start.
    #[error("lockstep: {who} did not report ready within {waited:?}")]
    NotReady { who: &'static str, waited: Duration },
}

/// The leader side of lockstep (world-sim): after it published tick k, [`Leader::sync`]
/// waits for vision-stub's ack, then for every due agent's (a due agent that does not answer
/// by the deadline, or whose node is dead, is lost: here and only here, so that the loss lands
/// on the same tick in every run), then at the launcher's gate. Then the world steps.
pub struct Leader {
    vision_acks: Subscriber<StepAck>,
    agent_acks: Subscriber<StepAck>,
    launcher_acks: Subscriber<StepAck>,
    gate: Publisher<StepAck>,
    wake: Wake,
    wake_vision: Waker,
    wake_launcher: Waker,
    config: LeaderConfig,
    rate_hz: f64,
    lost: u64,
    publish_errors: u64,
}

impl Leader {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        config: LeaderConfig,
        rate_hz: f64,
        limits: Limits,
    ) -> Result<Self, OpenError> {
        let acks_of = |stage| Subscriber::create(node, namespace, Topic::Lockstep(stage), limits);
        Ok(Self {
            vision_acks: acks_of(Stage::Vision)?,
            agent_acks: acks_of(Stage::Agents)?,
            launcher_acks: acks_of(Stage::Launcher)?,
            gate: Publisher::create(node, namespace, Topic::Lockstep(Stage::World))?,
            wake: Wake::create(node, namespace, "world")?,
            wake_vision: Waker::open(node, namespace, "vision")?,
            wake_launcher: Waker::open(node, namespace, "launcher")?,
            config,
            rate_hz,
            lost: 0,
            publish_errors: 0,
        })
    }

    fn robot_count(&self) -> usize {
        self.config.agent_period_ticks.len()
    }

    /// Bit i: robot i is lost (it never said READY, missed a deadline, or its node died).
    pub fn lost_mask(&self) -> u64 {
        self.lost
    }

    /// Gate samples that could not be published.
    pub fn publish_errors(&self) -> u64 {
        self.publish_errors
    }

    /// Simulated time of `tick`, in nanoseconds.
    pub fn now_ns(&self, tick: u64) -> u64 {
        tick_ns(tick, self.rate_hz)
    }

    /// Waits until every participant said READY: only then is tick 0 worth publishing. An
    /// agent still silent at the startup deadline is lost; vision-stub or the launcher silent
    /// then is an error.
    pub fn await_ready(&mut self) -> Result<Flow, LeadError> {
        let n = self.robot_count();
        let mut vision_ready = false;
        let mut launcher_ready = self.config.gate_every.is_none();
        let mut agents_ready = vec![false; n];
        let started = Instant::now();
        loop {
            self.vision_acks
                .for_each(|a| vision_ready |= a.tick == StepAck::READY)?;
            self.launcher_acks
                .for_each(|a| launcher_ready |= a.tick == StepAck::READY)?;
            self.agent_acks.for_each(|a| {
                if a.tick == StepAck::READY && (a.source as usize) < n {
                    agents_ready[a.source as usize] = true;
                }
            })?;
            if vision_ready && launcher_ready && agents_ready.iter().all(|r| *r) {
                return Ok(Flow::Go);
            }
            if shutdown::termination_requested() {
                return Ok(Flow::Stop);
            }
            if started.elapsed() > self.config.startup_deadline {
                if !vision_ready || !launcher_ready {
                    return Err(LeadError::NotReady {
                        who: if vision_ready {
                            "the launcher"
                        } else {
                            "vision-stub"
                        },
                        waited: self.config.startup_deadline,
                    });
                }
                for i in (0..n).filter(|&i| !agents_ready[i]) {
                    tracing::warn!(robot = i, "agent never reported ready: lost");
                    self.lost |= 1 << i;
                }
                return Ok(Flow::Go);
            }
            self.wake.wait(POLL_SLICE)?;
        }
    }

    /// Called once tick `tick`'s WorldState is published: wakes vision-stub and waits for
    /// vision-stub, the due agents and (on gate ticks) the launcher. `dead_mask()` is the
    /// dead-node scan: it cuts the wait for a due agent short.
    pub fn sync(&mut self, tick: u64, dead_mask: impl Fn() -> u64) -> Result<Flow, LeadError> {
        self.wake_vision.wake();

        // vision-stub answers every tick; if it died, the launcher ends the run.
        if self.await_ack(Ack::Vision, tick)? == Flow::Stop {
            return Ok(Flow::Stop);
        }

        let n = self.robot_count();
        let deadline = Instant::now() + self.config.step_deadline;
        let mut waiting: u64 = 0; // bit i: due agent i has not answered yet
        for (i, &period) in self.config.agent_period_ticks.iter().enumerate() {
            if self.lost & (1 << i) == 0 && is_due(tick, period) {
                waiting |= 1 << i;
            }
        }
        while waiting != 0 {
            self.agent_acks.for_each(|a| {
                if a.tick == tick && (a.source as usize) < n {
                    waiting &= !(1u64 << a.source);
                }
            })?;
            if waiting == 0 {
                break;
            }
            let overdue = Instant::now() >= deadline;
            let dead = dead_mask();
            for i in 0..n {
                if waiting & (1 << i) != 0 && (overdue || dead & (1 << i) != 0) {
                    tracing::warn!(
                        robot = i,
                        tick,
                        "agent did not answer tick {tick} ({}): lost",
                        if overdue {
                            "deadline passed"
                        } else {
                            "its node is dead"
                        }
                    );
                    self.lost |= 1 << i;
                    waiting &= !(1u64 << i);
                }
            }
            if shutdown::termination_requested() {
                return Ok(Flow::Stop);
            }
            if waiting != 0 {
                let left = deadline.saturating_duration_since(Instant::now());
                self.wake.wait(left.min(POLL_SLICE))?;
            }
        }

        if self.config.gate_every.is_some_and(|g| is_due(tick, g)) {
            if self
                .gate
                .publish(&StepAck::new(tick, StepAck::WORLD))
                .is_err()
            {
                self.publish_errors += 1;
            }
            self.wake_launcher.wake();
            return self.await_ack(Ack::Launcher, tick);
        }
        Ok(Flow::Go)
    }

    fn await_ack(&mut self, from: Ack, tick: u64) -> Result<Flow, LeadError> {
        loop {
            let acks = match from {
                Ack::Vision => &mut self.vision_acks,
                Ack::Launcher => &mut self.launcher_acks,
            };
            let mut done = false;
            acks.for_each(|a| done |= a.tick == tick)?;
            if done {
                return Ok(Flow::Go);
            }
            if shutdown::termination_requested() {
                return Ok(Flow::Stop);
            }
            self.wake.wait(POLL_SLICE)?;
        }
    }
}

#[derive(Clone, Copy)]
enum Ack {
    Vision,
    Launcher,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_periods_map_to_whole_ticks_or_are_refused() {
        assert_eq!(period_ticks(5.0, 1000.0), Some(5));
        assert_eq!(period_ticks(10.0, 500.0), Some(5));
        assert_eq!(period_ticks(2.5, 1000.0), None);
        assert_eq!(period_ticks(0.5, 1000.0), None);
        assert!(is_due(0, 5) && is_due(10, 5) && !is_due(7, 5));
    }

    #[test]
    fn tick_time_is_exact_at_round_rates() {
        assert_eq!(tick_ns(0, 1000.0), 0);
        assert_eq!(tick_ns(12_345, 1000.0), 12_345_000_000);
    }
}
