//! The robot-agent process: its ports, and the driver that runs [`Agent`] on them.
//!
//! Data flow per cycle (docs/architecture.md, section 1 "Processes and data flow"): newest
//! `Estimate[i]` and teammates' `AgentStatus` in → [`Agent`]'s process step → `Control[i]` and
//! `AgentStatus[i]` out. The driver (section 3) decides when a cycle runs: on the agent's
//! period in realtime, on each due world tick in lockstep. In realtime the host's dead-node
//! watcher (world-sim's scanner, section 5) tells the agent which teammates died through its
//! deaths service; in lockstep world-sim does, through vision-stub's acks.

use std::path::PathBuf;

use caging_runtime::driver::{Driver, Exit, LoopConfig};
use caging_runtime::lockstep::{self, Follower, Role, Wake};
use caging_runtime::rt_loop::LatencyRecorder;
use caging_runtime::scenario::AgentTrigger;
use caging_runtime::stats::{AgentStats, ProcessCpu, write_stats};
use caging_runtime::task::TimeBase;
use caging_runtime::watch::{DeathNotices, NoPeers, PeerLiveness};
use caging_runtime::{
    AgentStatus, Control, CycleContext, Estimate, IpcNode, Limits, MAX_ROBOTS, OpenError,
    PublishError, Publisher, ReceiveError, ResolvedScenario, RunNamespace, Subscriber, TaskPorts,
    Topic, Wired, create_node,
};

use crate::{Agent, AgentInputs, CycleOutput};

pub fn node_name(robot: usize) -> String {
    lockstep::agent_participant(robot)
}

/// The agent's data ports, the same in both modes.
pub struct AgentPorts {
    estimates: Subscriber<Estimate>,
    statuses: Subscriber<AgentStatus>,
    controls: Publisher<Control>,
    status_out: Publisher<AgentStatus>,
    /// Estimates rejected by validation up to the last cycle.
    rejected_before: u64,
    /// Lockstep: statuses stamped at or after the cycle's tick, held for a later cycle.
    held: [Option<AgentStatus>; MAX_ROBOTS],
    /// The estimate that arrived for this cycle (realtime): its publish and truth stamps.
    fresh_estimate: Option<(u64, u64)>,
    /// Realtime: estimate publish → Control publish, for each cycle that had a new estimate.
    pub estimate_to_control: LatencyRecorder,
    /// Realtime: truth stamp → Control publish, less the modelled perception latency.
    pub pipeline: LatencyRecorder,
    /// `estimate_to_control` split at the cycle's start and at the end of its receive.
    pub estimate_to_wake: LatencyRecorder,
    pub wake_to_received: LatencyRecorder,
    pub received_to_control: LatencyRecorder,
    /// When this cycle's inputs were all received (monotonic ns; realtime, fresh estimate).
    received_ns: u64,
    /// The perception latency the scenario models (ns), taken off `pipeline`.
    modelled_latency_ns: u64,
}

impl AgentPorts {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        robot: usize,
        limits: Limits,
        modelled_latency_ns: u64,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            estimates: Subscriber::create(node, namespace, Topic::Estimate(robot as u32), limits)?,
            statuses: Subscriber::create(node, namespace, Topic::Status, limits)?,
            controls: Publisher::create(node, namespace, Topic::Control(robot as u32))?,
            status_out: Publisher::create(node, namespace, Topic::Status)?,
            rejected_before: 0,
            held: [None; MAX_ROBOTS],
            fresh_estimate: None,
            estimate_to_control: LatencyRecorder::default(),
            pipeline: LatencyRecorder::default(),
            estimate_to_wake: LatencyRecorder::default(),
            wake_to_received: LatencyRecorder::default(),
            received_to_control: LatencyRecorder::default(),
            received_ns: 0,
            modelled_latency_ns,
        })
    }
}

impl TaskPorts<Agent> for AgentPorts {
    /// In lockstep, teammates' statuses stamped at or after the tick are held for a later
    /// cycle: whether they arrived yet is a race, and acting on them would make runs differ.
    fn receive(&mut self, cx: &CycleContext, input: &mut AgentInputs) -> Result<(), ReceiveError> {
        input.clear();
        input.estimate = self.estimates.latest()?;
        self.fresh_estimate = input
            .estimate
            .map(|e| (e.publish_stamp_ns, e.truth_stamp_ns));
        if cx.tick.is_some() {
            let now = cx.now_ns;
            for slot in self.held.iter_mut() {
                if let Some(s) = slot.take_if(|s| s.stamp_ns < now) {
                    input.take_status(&s);
                }
            }
            let held = &mut self.held;
            self.statuses.for_each(|s| {
                if s.stamp_ns < now {
                    input.take_status(s);
                } else if let Some(slot) = held.get_mut(s.robot_id as usize) {
                    *slot = Some(*s);
                }
            })?;
        } else {
            self.statuses.for_each(|s| input.take_status(s))?;
        }
        let rejected = self.estimates.rejected();
        input.rejected_estimate = rejected > self.rejected_before;
        self.rejected_before = rejected;
        input.rejected_samples = rejected + self.statuses.rejected();
        if let (TimeBase::Wall, Some((published_ns, _))) = (cx.time_base, self.fresh_estimate) {
            self.received_ns = caging_runtime::clock::monotonic_ns();
            self.estimate_to_wake
                .record_ns(cx.now_ns.saturating_sub(published_ns));
            self.wake_to_received
                .record_ns(self.received_ns.saturating_sub(cx.now_ns));
        }
        Ok(())
    }

    fn send(&mut self, cx: &CycleContext, out: &mut CycleOutput) -> Result<(), PublishError> {
        self.controls.publish(&out.control)?;
        // In lockstep every stamp is the tick's time: nothing to measure.
        if let (TimeBase::Wall, Some((published_ns, truth_ns))) =
            (cx.time_base, self.fresh_estimate.take())
        {
            let sent_ns = caging_runtime::clock::monotonic_ns();
            self.estimate_to_control
                .record_ns(sent_ns.saturating_sub(published_ns));
            self.pipeline.record_ns(
                sent_ns
                    .saturating_sub(truth_ns)
                    .saturating_sub(self.modelled_latency_ns),
            );
            self.received_to_control
                .record_ns(sent_ns.saturating_sub(self.received_ns));
        }
        self.status_out.publish(&out.status)
    }
}

/// Runs agent `robot` until SIGTERM/SIGINT (or an overrun abort): open the ports, build the
/// task, run the driver.
pub fn run(
    resolved: &ResolvedScenario,
    namespace: &RunNamespace,
    robot: usize,
    stats_out: Option<PathBuf>,
    lockstep: bool,
) -> anyhow::Result<Exit> {
    let n = resolved.robot_count();
    let limits = Limits::for_robots(n as u32);
    let name = node_name(robot);
    let node = create_node(namespace, &name)?;
    let modelled_latency_ns =
        (resolved.latency_ticks as f64 * 1e9 / resolved.scenario.world.rate_hz).round() as u64;
    let ports = AgentPorts::open(&node, namespace, robot, limits, modelled_latency_ns)?;
    // Realtime, triggered by the estimate: vision-stub notifies this after publishing it.
    let trigger = match resolved.scenario.agents.trigger {
        AgentTrigger::Estimate if !lockstep => Some(Wake::create(
            &node,
            namespace,
            &lockstep::estimate_participant(robot),
        )?),
        AgentTrigger::Estimate | AgentTrigger::Period => None,
    };
    // In lockstep, world-sim alone decides who is lost (on a tick, the same in every run).
    let (mut follower, deaths) = if lockstep {
        let role = Role::Agent {
            robot,
            period_ticks: lockstep::agent_period_ticks(resolved)?[robot],
        };
        let rate_hz = resolved.scenario.world.rate_hz;
        let follower = Follower::open(&node, namespace, role, rate_hz, limits)?;
        (Some(follower), None)
    } else {
        (None, Some(DeathNotices::open(&node, namespace, limits)?))
    };
    let driver = match (&mut follower, &trigger) {
        (Some(follower), _) => Driver::Follow(follower),
        (None, Some(wake)) => Driver::Triggered(wake),
        (None, None) => Driver::Realtime,
    };
    let agent = Agent::new(resolved, robot, driver.start_ns())?;
    let mut wired = Wired::new(agent, ports, AgentInputs::default(), CycleOutput::NONE);

    let timing = resolved.agent_timing[robot];
    let config = LoopConfig {
        name: name.clone(),
        rt: timing.rt_config(&resolved.scenario.agents),
        max_cycles: None,
    };
    tracing::info!(agent = %name, period_ms = timing.period_ms, budget_ms = timing.budget_ms, lockstep, triggered = trigger.is_some(), "loop starting");
    let peers: &dyn PeerLiveness = match &deaths {
        Some(deaths) => deaths,
        None => &NoPeers,
    };
    let end = driver.run(&mut wired, &config, peers)?;
    let cpu = ProcessCpu::of_this_process();

    let summary = end.summary;
    tracing::info!(
        agent = %name,
        cycles = summary.cycles,
        overruns = summary.overruns,
        compute_p99_us = summary.compute_us.p99,
        wake_late_p99_us = summary.wake_late_us.p99,
        "loop finished"
    );
    if let Some(path) = stats_out {
        let report = AgentStats {
            name,
            loop_summary: summary,
            histograms: end.histograms,
            rejected_estimates: wired.ports.estimates.rejected(),
            rejected_statuses: wired.ports.statuses.rejected(),
            gaps_noticed: wired.task.gaps_noticed(),
            telemetry_overruns: end.telemetry_overruns,
            cpu: Some(cpu),
            estimate_to_control_us: wired.ports.estimate_to_control.percentiles_us(),
            pipeline_us: wired.ports.pipeline.percentiles_us(),
            estimate_to_wake_us: wired.ports.estimate_to_wake.percentiles_us(),
            wake_to_received_us: wired.ports.wake_to_received.percentiles_us(),
            received_to_control_us: wired.ports.received_to_control.percentiles_us(),
        };
        write_stats(&path, &report)?;
    }
    Ok(end.exit)
}
