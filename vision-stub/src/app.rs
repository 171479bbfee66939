//! The vision-stub process: WorldState in, one Estimate per robot out. Its one loop body is
//! [`VisionTask::process`]; the realtime driver runs it whenever world-sim says a WorldState is
//! out (so every tick reaches the delay line, and a frame leaves as soon as it is due), the
//! lockstep driver once per world tick.

use std::time::Duration;

use anyhow::Context;
use caging_runtime::driver::{Driver, LoopConfig};
use caging_runtime::lockstep::{self, Follower, Role, Trigger, Wake, Waker};
use caging_runtime::scenario::AgentTrigger;
use caging_runtime::watch::NoPeers;
use caging_runtime::{
    CycleContext, Estimate, Limits, MAX_ROBOTS, PublishError, Publisher, ReceiveError,
    ResolvedScenario, RtConfig, RunNamespace, Subscriber, Task, TaskPorts, Topic, Wired,
    WorldState, create_node,
};

use crate::corrupt::{CorruptionWindow, apply_corruption};
use crate::estimator::Estimator;

/// The iceoryx2 node name of this process.
pub const NODE_NAME: &str = "vision-stub";

/// The most WorldStates one cycle takes in. The subscriber buffers 4; the rest of a longer
/// backlog waits in it for the next cycle.
pub const TRUTHS_PER_CYCLE: usize = 8;

/// The truths received since the last cycle, oldest first.
pub struct Truths {
    states: Box<[WorldState; TRUTHS_PER_CYCLE]>,
    len: usize,
}

impl Default for Truths {
    fn default() -> Self {
        Self {
            states: Box::new([WorldState::ZERO; TRUTHS_PER_CYCLE]),
            len: 0,
        }
    }
}

impl Truths {
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Receives the oldest valid WorldState straight into the next free slot (one copy out
    /// of shared memory); false when nothing valid is left or the slots are full.
    pub fn receive_from(
        &mut self,
        world: &mut Subscriber<WorldState>,
    ) -> Result<bool, ReceiveError> {
        let Some(slot) = self.states.get_mut(self.len) else {
            return Ok(false);
        };
        let taken = world.next_into(slot)?;
        self.len += usize::from(taken);
        Ok(taken)
    }

    /// Appends `state`; false (and nothing stored) when full.
    pub fn push(&mut self, state: &WorldState) -> bool {
        let Some(slot) = self.states.get_mut(self.len) else {
            return false;
        };
        *slot = *state;
        self.len += 1;
        true
    }

    pub fn is_full(&self) -> bool {
        self.len == TRUTHS_PER_CYCLE
    }

    pub fn as_slice(&self) -> &[WorldState] {
        &self.states[..self.len]
    }
}

/// One camera frame, if the cycle produced one: every robot's estimate.
pub struct Frame {
    pub estimates: Vec<Estimate>,
    pub ready: bool,
}

impl Frame {
    pub fn new(robot_count: usize) -> Self {
        Self {
            estimates: vec![Estimate::ZERO; robot_count.min(MAX_ROBOTS)],
            ready: false,
        }
    }
}

/// The perception step: push the truths into the estimator, take the frame that is due.
pub struct VisionTask {
    pub estimator: Estimator,
}

impl Task for VisionTask {
    type Input = Truths;
    type Output = Frame;

    fn process(&mut self, _cx: &CycleContext, input: &Truths, output: &mut Frame) {
        for state in input.as_slice() {
            self.estimator.push_truth(state);
        }
        output.ready = self.estimator.poll_frame(&mut output.estimates).is_some();
    }
}

/// Publish problems counted (never fatal: the next frame supersedes this one).
#[derive(Debug, Default, Clone, Copy)]
pub struct FrameCounts {
    pub corrupted: u64,
    pub publish_errors: u64,
    /// Agents' wake-ups that could not be notified.
    pub wake_errors: u64,
}

/// WorldState in, Estimates out, with `--corrupt` windows applied on the way out.
pub struct VisionPorts {
    pub world: Subscriber<WorldState>,
    pub estimates: Vec<Publisher<Estimate>>,
    pub corruption: Vec<CorruptionWindow>,
    /// Origin of the corruption windows' time: the run's start (0 in lockstep).
    pub start_ns: u64,
    pub counts: FrameCounts,
    /// Lockstep: the tick's WorldState, taken as the trigger, waiting for `receive`.
    pub pending: Option<WorldState>,
    /// Realtime, agents triggered by their estimate: robot i's wake-up, notified once its
    /// estimate is published (empty otherwise).
    pub wakers: Vec<Waker>,
}

impl TaskPorts<VisionTask> for VisionPorts {
    fn receive(&mut self, _cx: &CycleContext, input: &mut Truths) -> Result<(), ReceiveError> {
        input.clear();
        // Lockstep: exactly the tick being answered.
        if let Some(state) = self.pending.take() {
            input.push(&state);
            return Ok(());
        }
        while input.receive_from(&mut self.world)? {}
        Ok(())
    }

    /// Stamps each estimate when it is published (realtime: the clock then; lockstep: the
    /// tick's time), corrupts it when a window says so, and publishes it.
    fn send(&mut self, cx: &CycleContext, frame: &mut Frame) -> Result<(), PublishError> {
        if !frame.ready {
            return Ok(());
        }
        for (i, (estimate, publisher)) in
            frame.estimates.iter_mut().zip(&self.estimates).enumerate()
        {
            let publish_ns = cx.stamp_ns();
            estimate.publish_stamp_ns = publish_ns;
            let elapsed_s = publish_ns.saturating_sub(self.start_ns) as f64 * 1e-9;
            if apply_corruption(&self.corruption, elapsed_s, estimate) {
                self.counts.corrupted += 1;
            }
            if publisher.publish(estimate).is_err() {
                self.counts.publish_errors += 1;
            } else if let Some(waker) = self.wakers.get(i)
                && !waker.wake()
            {
                // The agent still reads the estimate at its deadline.
                self.counts.wake_errors += 1;
            }
        }
        Ok(())
    }

    fn next_trigger(&mut self) -> Result<Option<Trigger>, ReceiveError> {
        let Some(state) = self.world.next()? else {
            return Ok(None);
        };
        self.pending = Some(state);
        Ok(Some(Trigger {
            tick: state.tick,
            lost_mask: lockstep::lost_mask(&state),
        }))
    }
}

/// Runs until SIGTERM/SIGINT (install [`caging_runtime::shutdown::install_termination_handler`]
/// first). Everything is allocated before the loop starts.
pub fn run(
    scenario: &ResolvedScenario,
    namespace: &RunNamespace,
    corruption: &[CorruptionWindow],
    lockstep: bool,
) -> anyhow::Result<()> {
    let n = scenario.robot_count();
    let limits = Limits::for_robots(n as u32);
    let rate_hz = scenario.scenario.world.rate_hz;
    let node = create_node(namespace, NODE_NAME).context("creating the vision-stub node")?;
    let mut follower = if lockstep {
        anyhow::ensure!(n <= 64, "lockstep tracks at most 64 robots");
        let role = Role::Vision {
            agent_period_ticks: lockstep::agent_period_ticks(scenario)?,
        };
        Some(
            Follower::open(&node, namespace, role, rate_hz, limits)
                .context("opening the lockstep ports")?,
        )
    } else {
        None
    };
    // Realtime: woken by world-sim after each WorldState, so a due frame goes out as soon as
    // its truth is there, not on a 1 ms grid of our own (which added up to a tick).
    let world_published = if lockstep {
        None
    } else {
        Some(
            Wake::create(&node, namespace, lockstep::VISION_PARTICIPANT)
                .context("opening vision-stub's wake-up")?,
        )
    };
    let driver = match (&mut follower, &world_published) {
        (Some(follower), _) => Driver::Follow(follower),
        (None, Some(wake)) => Driver::Triggered(wake),
        (None, None) => Driver::Realtime,
    };
    let ports = VisionPorts {
        world: Subscriber::create(&node, namespace, Topic::WorldState, limits)
            .context("subscribing to WorldState")?,
        estimates: (0..n as u32)
            .map(|i| Publisher::create(&node, namespace, Topic::Estimate(i)))
            .collect::<Result<Vec<_>, _>>()
            .context("creating the Estimate publishers")?,
        corruption: corruption.to_vec(),
        start_ns: driver.start_ns(),
        counts: FrameCounts::default(),
        pending: None,
        wakers: if lockstep || scenario.scenario.agents.trigger != AgentTrigger::Estimate {
            Vec::new()
        } else {
            (0..n)
                .map(|i| Waker::open(&node, namespace, &lockstep::estimate_participant(i)))
                .collect::<Result<Vec<_>, _>>()
                .context("opening the agents' estimate wake-ups")?
        },
    };
    let task = VisionTask {
        estimator: Estimator::new(scenario),
    };
    let mut wired = Wired::new(task, ports, Truths::default(), Frame::new(n));

    let period = Duration::from_secs_f64(1.0 / rate_hz);
    // A cycle drains the ticks that arrived and, every few ticks, publishes one frame: half a
    // world period of compute is plenty. Realtime, the cycle runs when world-sim's wake-up
    // comes; the deadline (two world periods) only matters if one is lost or world-sim stops,
    // and is longer than a tick so it does not race the next wake-up. Waking up late is
    // harmless until the WorldState buffer (4 samples) would overflow, so up to 3 world
    // periods of lateness are tolerated.
    let mut rt = if lockstep {
        RtConfig::new(period, period / 2)
    } else {
        RtConfig::new(period * 2, period / 2)
    };
    if !lockstep {
        rt.wake_slack = Some(period * 3);
    }
    // When the agents run SCHED_FIFO, one level *below* them (world-sim is above both): an
    // agent woken by its estimate preempts the rest of the frame's publishing, so each agent
    // acts on its estimate at once instead of queueing behind the other agents' cycles
    // (estimate → control is then a wake-up and one compute; the frame's later estimates wait
    // for the agents ahead, which the truth → control budget has room for). Vision-stub still
    // runs above every process on the normal scheduler.
    let rt = rt.with_fifo_relative_to_agents(scenario.scenario.agents.fifo_priority, -1);
    let config = LoopConfig {
        name: NODE_NAME.to_string(),
        rt,
        max_cycles: None,
    };
    tracing::info!(
        run_id = namespace.run_id(),
        robots = n,
        mode = ?scenario.scenario.perception.mode,
        rate_hz = scenario.scenario.perception.rate_hz,
        latency_ticks = scenario.latency_ticks,
        corruption = corruption.len(),
        lockstep,
        "vision-stub running"
    );
    let end = driver.run(&mut wired, &config, &NoPeers)?;

    let stats = wired.task.estimator.stats();
    let counts = wired.ports.counts;
    tracing::info!(
        truths = stats.truths_received,
        truths_rejected = wired.ports.world.rejected(),
        frames = stats.frames_published,
        frames_skipped = stats.frames_skipped,
        frames_inexact = stats.frames_inexact,
        frames_without_truth = stats.frames_without_truth,
        object_solve_failures = stats.object_solve_failures,
        corrupted = counts.corrupted,
        publish_errors = counts.publish_errors,
        wake_errors = counts.wake_errors,
        cycles = end.summary.cycles,
        overruns = end.summary.overruns,
        missed_deadlines = end.summary.missed_deadlines,
        compute_p99_us = end.summary.compute_us.p99,
        "vision-stub stopped"
    );
    Ok(())
}
