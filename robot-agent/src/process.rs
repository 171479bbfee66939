//! The robot-agent process: ports, the off-loop helper threads, and the real-time loop.
//!
//! Data flow per cycle (DESIGN.md section 2): newest `Estimate[i]` and teammates'
//! `AgentStatus` in → [`Agent::cycle`] → `Control[i]` and `AgentStatus[i]` out. The dead-node
//! scanner and the telemetry logger run on their own threads; the loop talks to them only
//! through atomics and a bounded channel.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use caging_runtime::clock::monotonic_ns;
use caging_runtime::liveliness;
use caging_runtime::rt_loop::{CycleRecord, LoopHistograms, LoopSummary};
use caging_runtime::{
    AgentStatus, Control, Estimate, Limits, OverrunAction, Publisher, ResolvedScenario, RtLoop,
    RunNamespace, Subscriber, Topic, create_node, shutdown,
};
use serde::Serialize;

use crate::Agent;

/// How often the helper thread scans the run's nodes for dead teammates.
const SCAN_PERIOD: Duration = Duration::from_millis(10);

/// Why the process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// SIGTERM/SIGINT: a clean stop.
    Terminated,
    /// The overrun policy `abort` fired.
    OverrunAbort,
}

/// What the agent writes with `--stats-out` when it ends.
#[derive(Debug, Serialize)]
pub struct AgentReport {
    pub name: String,
    pub loop_summary: LoopSummary,
    pub histograms: LoopHistograms,
    pub rejected_estimates: u64,
    pub rejected_statuses: u64,
    pub gaps_noticed: u64,
    pub telemetry_overruns: u64,
}

pub fn node_name(robot: usize) -> String {
    format!("robot-{robot}")
}

/// Spawns the scanner: marks teammate k dead once its node `robot-k`, seen alive before, is
/// dead or gone. File-system I/O, hence off the loop.
fn spawn_dead_node_scanner(
    namespace: RunNamespace,
    robot_count: usize,
    dead: Arc<Vec<AtomicBool>>,
) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("dead-node-scan".into())
        .spawn(move || {
            let mut seen_alive = vec![false; robot_count];
            let names: Vec<String> = (0..robot_count).map(node_name).collect();
            while !shutdown::termination_requested() {
                if let Ok(nodes) = liveliness::list_nodes(&namespace) {
                    for (k, name) in names.iter().enumerate() {
                        let entry = nodes.iter().find(|n| &n.name == name);
                        match entry {
                            Some(n) if n.alive => seen_alive[k] = true,
                            Some(_) => dead[k].store(true, Ordering::Relaxed),
                            None if seen_alive[k] => dead[k].store(true, Ordering::Relaxed),
                            None => {}
                        }
                    }
                }
                std::thread::sleep(SCAN_PERIOD);
            }
        })
        .expect("spawn the dead-node scanner thread")
}

/// Runs agent `robot` until SIGTERM/SIGINT (or an overrun abort).
pub fn run(
    resolved: &ResolvedScenario,
    namespace: &RunNamespace,
    robot: usize,
    stats_out: Option<PathBuf>,
) -> anyhow::Result<Exit> {
    let n = resolved.robot_count();
    let limits = Limits::for_robots(n as u32);
    let name = node_name(robot);
    let node = create_node(namespace, &name)?;
    let mut estimates =
        Subscriber::<Estimate>::create(&node, namespace, Topic::Estimate(robot as u32), limits)?;
    let controls = Publisher::<Control>::create(&node, namespace, Topic::Control(robot as u32))?;
    let status_out = Publisher::<AgentStatus>::create(&node, namespace, Topic::Status)?;
    let mut statuses = Subscriber::<AgentStatus>::create(&node, namespace, Topic::Status, limits)?;

    let dead: Arc<Vec<AtomicBool>> = Arc::new((0..n).map(|_| AtomicBool::new(false)).collect());
    let scanner = spawn_dead_node_scanner(namespace.clone(), n, dead.clone());

    let (telemetry_tx, telemetry_rx) = crossbeam_channel::bounded::<CycleRecord>(1024);
    let telemetry_name = name.clone();
    let telemetry = std::thread::Builder::new()
        .name("telemetry".into())
        .spawn(move || {
            let mut overruns = 0u64;
            for record in telemetry_rx.iter() {
                if record.overrun {
                    overruns += 1;
                    // Rate-limited: the first few, then every 100th.
                    if overruns <= 5 || overruns.is_multiple_of(100) {
                        tracing::warn!(
                            agent = %telemetry_name,
                            cycle = record.cycle,
                            compute_us = record.compute_ns as f64 / 1e3,
                            wake_late_us = record.wake_late_ns as f64 / 1e3,
                            overruns,
                            "loop overrun"
                        );
                    }
                }
            }
            overruns
        })?;

    let timing = resolved.agent_timing[robot];
    let mut rt =
        RtLoop::new(timing.rt_config(&resolved.scenario.agents))?.with_telemetry(telemetry_tx);
    let mut agent = Agent::new(resolved, robot, monotonic_ns())?;
    tracing::info!(agent = %name, period_ms = timing.period_ms, budget_ms = timing.budget_ms, "loop starting");

    let mut last_action = OverrunAction::None;
    let mut rejected_before = 0;
    let exit = loop {
        let cycle = rt.wait_for_next_cycle();
        if shutdown::termination_requested() {
            break Exit::Terminated;
        }
        let now = monotonic_ns();
        if let Some(estimate) = estimates.latest()? {
            agent.on_estimate(&estimate, now);
        }
        statuses.for_each(|s| agent.on_status(s))?;
        for (k, flag) in dead.iter().enumerate() {
            if flag.load(Ordering::Relaxed) {
                agent.on_teammate_dead(k);
            }
        }
        let rejected_now = estimates.rejected();
        let mut loop_stats = rt.stats();
        loop_stats.rejected_samples = rejected_now + statuses.rejected();
        let out = agent.cycle(
            now,
            cycle.wake_late_ns,
            last_action,
            rejected_now > rejected_before,
            loop_stats,
        );
        rejected_before = rejected_now;
        controls.publish(&out.control)?;
        status_out.publish(&out.status)?;
        last_action = rt.end_cycle();
        if last_action == OverrunAction::Abort {
            break Exit::OverrunAbort;
        }
    };

    // Off the loop from here on.
    shutdown::request_termination();
    let summary = rt.summary();
    let histograms = rt.histograms();
    drop(rt); // closes the telemetry channel
    let telemetry_overruns = telemetry.join().unwrap_or(0);
    let _ = scanner.join();
    tracing::info!(
        agent = %name,
        cycles = summary.cycles,
        overruns = summary.overruns,
        compute_p99_us = summary.compute_us.p99,
        wake_late_p99_us = summary.wake_late_us.p99,
        "loop finished"
    );
    if let Some(path) = stats_out {
        let report = AgentReport {
            name,
            loop_summary: summary,
            histograms,
            rejected_estimates: estimates.rejected(),
            rejected_statuses: statuses.rejected(),
            gaps_noticed: agent.gaps_noticed(),
            telemetry_overruns,
        };
        std::fs::write(&path, serde_json::to_string_pretty(&report)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    Ok(exit)
}
