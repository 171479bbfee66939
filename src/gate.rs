//! The launcher's side of lockstep (docs/architecture.md, section 3): world-sim stops at the
//! gate of every monitor tick until the launcher has read it (and injected what is due), so
//! the trace sees every such tick and a fault lands on the same tick in every run.

use std::time::{Duration, Instant};

use caging_runtime::lockstep::{self, Wake, Waker};
use caging_runtime::{IpcNode, Limits, Publisher, RunNamespace, Stage, StepAck, Subscriber, Topic};

/// The launcher's lockstep ports.
pub struct GateSync {
    gates: Subscriber<StepAck>,
    acks: Publisher<StepAck>,
    wake: Wake,
    wake_world: Waker,
    opened: bool,
    last_ready: Instant,
}

impl GateSync {
    pub fn open(node: &IpcNode, namespace: &RunNamespace, limits: Limits) -> anyhow::Result<Self> {
        Ok(Self {
            gates: Subscriber::create(node, namespace, Topic::Lockstep(Stage::World), limits)?,
            acks: Publisher::create(node, namespace, Topic::Lockstep(Stage::Launcher))?,
            wake: Wake::create(node, namespace, "launcher")?,
            wake_world: Waker::open(node, namespace, "world")?,
            opened: false,
            last_ready: Instant::now() - lockstep::READY_REPEAT,
        })
    }

    /// Waits a little for world-sim to reach a gate; says READY until the first one. Returns
    /// the gate's tick.
    pub fn next_gate(&mut self) -> anyhow::Result<Option<u64>> {
        if !self.opened && self.last_ready.elapsed() >= lockstep::READY_REPEAT {
            self.acks
                .publish(&StepAck::new(StepAck::READY, StepAck::LAUNCHER))?;
            self.last_ready = Instant::now();
        }
        let mut gate = None;
        self.gates.for_each(|g| gate = Some(g.tick))?;
        if gate.is_none() {
            self.wake.wait(Duration::from_millis(2))?;
            self.gates.for_each(|g| gate = Some(g.tick))?;
        }
        self.opened |= gate.is_some();
        Ok(gate)
    }

    /// Lets world-sim go on past the gate of `tick`.
    pub fn release(&self, tick: u64) -> anyhow::Result<()> {
        self.acks.publish(&StepAck::new(tick, StepAck::LAUNCHER))?;
        self.wake_world.wake();
        Ok(())
    }
}
