//! The leader side of lockstep: world-sim.

use std::time::{Duration, Instant};

use crate::namespace::{RunNamespace, Stage, Topic};
use crate::ports::{IpcNode, OpenError, Publisher, ReceiveError, Subscriber};
use crate::samples::StepAck;
use crate::shutdown;
use crate::validate::Limits;

use super::{POLL_SLICE, WaitError, Wake, Waker, is_due, tick_ns};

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
            wake_vision: Waker::open(node, namespace, super::VISION_PARTICIPANT)?,
            wake_launcher: Waker::open(node, namespace, super::LAUNCHER_PARTICIPANT)?,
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
