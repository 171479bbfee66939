//! The robot-agent process: its ports, and the driver that runs [`Agent`] on them.
//!
//! Data flow per cycle (docs/architecture.md, section 1 "Processes and data flow"): newest
//! `Estimate[i]` and teammates' `AgentStatus` in → [`Agent`]'s process step → `Control[i]` and
//! `AgentStatus[i]` out. The driver (section 3) decides when a cycle runs: on the agent's
//! period in realtime, on each due world tick in lockstep. In realtime the dead-node scanner
//! (section 5) tells the agent which teammates died; in lockstep world-sim does, through
//! vision-stub's acks.

use std::path::PathBuf;
use std::time::Duration;

use caging_runtime::driver::{Driver, Exit, LoopConfig};
use caging_runtime::lockstep::{self, Follower, Role};
use caging_runtime::stats::{AgentStats, write_stats};
use caging_runtime::watch::{DeadNodeScanner, NoPeers, PeerLiveness};
use caging_runtime::{
    AgentStatus, Control, CycleContext, Estimate, IpcNode, Limits, MAX_ROBOTS, OpenError,
    PublishError, Publisher, ReceiveError, ResolvedScenario, RunNamespace, Subscriber, TaskPorts,
    Topic, Wired, create_node,
};

use crate::{Agent, AgentInputs, CycleOutput};

/// How often the realtime scanner lists the run's nodes for dead teammates.
const SCAN_PERIOD: Duration = Duration::from_millis(10);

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
}

impl AgentPorts {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        robot: usize,
        limits: Limits,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            estimates: Subscriber::create(node, namespace, Topic::Estimate(robot as u32), limits)?,
            statuses: Subscriber::create(node, namespace, Topic::Status, limits)?,
            controls: Publisher::create(node, namespace, Topic::Control(robot as u32))?,
            status_out: Publisher::create(node, namespace, Topic::Status)?,
            rejected_before: 0,
            held: [None; MAX_ROBOTS],
        })
    }
}

impl TaskPorts<Agent> for AgentPorts {
    /// In lockstep, teammates' statuses stamped at or after the tick are held for a later
    /// cycle: whether they arrived yet is a race, and acting on them would make runs differ.
    fn receive(&mut self, cx: &CycleContext, input: &mut AgentInputs) -> Result<(), ReceiveError> {
        input.clear();
        input.estimate = self.estimates.latest()?;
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
        Ok(())
    }

    fn send(&mut self, _cx: &CycleContext, out: &mut CycleOutput) -> Result<(), PublishError> {
        self.controls.publish(&out.control)?;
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
    let ports = AgentPorts::open(&node, namespace, robot, limits)?;
    // In lockstep, world-sim alone decides who is lost (on a tick, the same in every run).
    let (mut follower, scanner) = if lockstep {
        let role = Role::Agent {
            robot,
            period_ticks: lockstep::agent_period_ticks(resolved)?[robot],
        };
        let rate_hz = resolved.scenario.world.rate_hz;
        let follower = Follower::open(&node, namespace, role, rate_hz, limits)?;
        (Some(follower), None)
    } else {
        let scanner = DeadNodeScanner::spawn(namespace.clone(), n, SCAN_PERIOD)?;
        (None, Some(scanner))
    };
    let driver = match &mut follower {
        Some(follower) => Driver::Follow(follower),
        None => Driver::Realtime,
    };
    let agent = Agent::new(resolved, robot, driver.start_ns())?;
    let mut wired = Wired::new(agent, ports, AgentInputs::default(), CycleOutput::NONE);

    let timing = resolved.agent_timing[robot];
    let config = LoopConfig {
        name: name.clone(),
        rt: timing.rt_config(&resolved.scenario.agents),
        max_cycles: None,
    };
    tracing::info!(agent = %name, period_ms = timing.period_ms, budget_ms = timing.budget_ms, lockstep, "loop starting");
    let peers: &dyn PeerLiveness = match &scanner {
        Some(scanner) => scanner,
        None => &NoPeers,
    };
    let end = driver.run(&mut wired, &config, peers)?;
    drop(scanner);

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
        };
        write_stats(&path, &report)?;
    }
    Ok(end.exit)
}
