//! The robot-agent process: ports, the off-loop helper threads, and the real-time loop.
//!
//! Data flow per cycle (DESIGN.md section 2): newest `Estimate[i]` and teammates'
//! `AgentStatus` in → [`Agent::cycle`] → `Control[i]` and `AgentStatus[i]` out. The dead-node
//! scanner and the telemetry logger run on their own threads; the loop talks to them only
//! through atomics and a bounded channel.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use caging_runtime::clock::monotonic_ns;
use caging_runtime::liveliness;
use caging_runtime::lockstep::{self, Wake, Waker};
use caging_runtime::rt_loop::CycleRecord;
use caging_runtime::stats::{AgentStats, write_stats};
use caging_runtime::{
    AgentStatus, Control, Estimate, IpcNode, Limits, MAX_ROBOTS, OverrunAction, Publisher,
    ResolvedScenario, RtLoop, RunNamespace, Stage, StepAck, Subscriber, Topic, create_node,
    shutdown,
};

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
    lockstep: bool,
) -> anyhow::Result<Exit> {
    let n = resolved.robot_count();
    let limits = Limits::for_robots(n as u32);
    let name = node_name(robot);
    let node = create_node(namespace, &name)?;
    let mut data = DataPorts {
        estimates: Subscriber::create(&node, namespace, Topic::Estimate(robot as u32), limits)?,
        statuses: Subscriber::create(&node, namespace, Topic::Status, limits)?,
        controls: Publisher::create(&node, namespace, Topic::Control(robot as u32))?,
        status_out: Publisher::create(&node, namespace, Topic::Status)?,
        rejected_before: 0,
    };

    let dead: Arc<Vec<AtomicBool>> = Arc::new((0..n).map(|_| AtomicBool::new(false)).collect());
    // In lockstep, world-sim alone decides who is lost (on a tick, the same in every run).
    let scanner = (!lockstep).then(|| spawn_dead_node_scanner(namespace.clone(), n, dead.clone()));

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
    let gaps_noticed;
    let mut rt =
        RtLoop::new(timing.rt_config(&resolved.scenario.agents))?.with_telemetry(telemetry_tx);
    tracing::info!(agent = %name, period_ms = timing.period_ms, budget_ms = timing.budget_ms, lockstep, "loop starting");

    let exit = if lockstep {
        let mut ports = LockstepPorts::open(&node, namespace, robot, limits)?;
        let mut agent = Agent::new(resolved, robot, 0)?;
        let period_ticks = caging_runtime::lockstep::agent_period_ticks(resolved)?[robot];
        let rate_hz = resolved.scenario.world.rate_hz;
        let exit = run_lockstep(
            &mut agent,
            &mut rt,
            &mut ports,
            &mut data,
            period_ticks,
            rate_hz,
        )?;
        gaps_noticed = agent.gaps_noticed();
        exit
    } else {
        let mut agent = Agent::new(resolved, robot, monotonic_ns())?;
        let exit = run_realtime(&mut agent, &mut rt, &mut data, &dead)?;
        gaps_noticed = agent.gaps_noticed();
        exit
    };

    // Off the loop from here on.
    shutdown::request_termination();
    let summary = rt.summary();
    let histograms = rt.histograms();
    drop(rt); // closes the telemetry channel
    let telemetry_overruns = telemetry.join().unwrap_or(0);
    if let Some(scanner) = scanner {
        let _ = scanner.join();
    }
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
            histograms,
            rejected_estimates: data.estimates.rejected(),
            rejected_statuses: data.statuses.rejected(),
            gaps_noticed,
            telemetry_overruns,
        };
        write_stats(&path, &report)?;
    }
    Ok(exit)
}

/// The real-time loop: wake on the period, act on the newest samples.
/// The agent's data ports, the same in both modes.
struct DataPorts {
    estimates: Subscriber<Estimate>,
    statuses: Subscriber<AgentStatus>,
    controls: Publisher<Control>,
    status_out: Publisher<AgentStatus>,
    /// Estimates rejected by validation up to the last cycle.
    rejected_before: u64,
}

impl DataPorts {
    /// Runs the agent's cycle at `now` on what it has taken in, and publishes its Control and
    /// Status.
    fn act(
        &mut self,
        agent: &mut Agent,
        rt: &RtLoop,
        now: u64,
        wake_late_ns: u64,
        last_action: OverrunAction,
    ) -> anyhow::Result<()> {
        let rejected_now = self.estimates.rejected();
        let mut loop_stats = rt.stats();
        loop_stats.rejected_samples = rejected_now + self.statuses.rejected();
        let out = agent.cycle(
            now,
            wake_late_ns,
            last_action,
            rejected_now > self.rejected_before,
            loop_stats,
        );
        self.rejected_before = rejected_now;
        self.controls.publish(&out.control)?;
        self.status_out.publish(&out.status)?;
        Ok(())
    }
}

fn run_realtime(
    agent: &mut Agent,
    rt: &mut RtLoop,
    data: &mut DataPorts,
    dead: &[AtomicBool],
) -> anyhow::Result<Exit> {
    let mut last_action = OverrunAction::None;
    let exit = loop {
        let cycle = rt.wait_for_next_cycle();
        if shutdown::termination_requested() {
            break Exit::Terminated;
        }
        let now = monotonic_ns();
        if let Some(estimate) = data.estimates.latest()? {
            agent.on_estimate(&estimate, now);
        }
        data.statuses.for_each(|s| agent.on_status(s))?;
        for (k, flag) in dead.iter().enumerate() {
            if flag.load(Ordering::Relaxed) {
                agent.on_teammate_dead(k);
            }
        }
        data.act(agent, rt, now, cycle.wake_late_ns, last_action)?;
        last_action = rt.end_cycle();
        if last_action == OverrunAction::Abort {
            break Exit::OverrunAbort;
        }
    };
    Ok(exit)
}

/// The lockstep ports of an agent.
struct LockstepPorts {
    vision_acks: Subscriber<StepAck>,
    acks: Publisher<StepAck>,
    wake: Wake,
    wake_world: Waker,
    robot: u32,
}

impl LockstepPorts {
    fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        robot: usize,
        limits: Limits,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            vision_acks: Subscriber::create(
                node,
                namespace,
                Topic::Lockstep(Stage::Vision),
                limits,
            )?,
            acks: Publisher::create(node, namespace, Topic::Lockstep(Stage::Agents))?,
            wake: Wake::create(node, namespace, &lockstep::agent_participant(robot))?,
            wake_world: Waker::open(node, namespace, "world")?,
            robot: robot as u32,
        })
    }
}

/// The lockstep loop (see [`caging_runtime::lockstep`]): on each due tick that vision-stub
/// has answered, act at that tick's simulated time, publish Control and Status, then the ack
/// world-sim waits for. Teammates' statuses stamped at or after the tick are held for the next
/// cycle: whether they arrived yet is a race, and acting on them would make runs differ.
/// Compute time is still measured against the budget; overruns are counted, not acted on
/// (acting would make the run depend on the machine's load).
fn run_lockstep(
    agent: &mut Agent,
    rt: &mut RtLoop,
    ports: &mut LockstepPorts,
    data: &mut DataPorts,
    period_ticks: u64,
    rate_hz: f64,
) -> anyhow::Result<Exit> {
    let mut held: [Option<AgentStatus>; MAX_ROBOTS] = [None; MAX_ROBOTS];
    let mut started = false;
    let mut last_ready = Instant::now() - lockstep::READY_REPEAT;
    let mut last_tick: Option<u64> = None;
    while !shutdown::termination_requested() {
        if !started && last_ready.elapsed() >= lockstep::READY_REPEAT {
            ports
                .acks
                .publish(&StepAck::new(StepAck::READY, ports.robot))?;
            last_ready = Instant::now();
        }
        let mut newest: Option<StepAck> = None;
        ports.vision_acks.for_each(|a| {
            if a.tick != StepAck::READY {
                newest = Some(*a);
            }
        })?;
        let Some(ack) = newest.filter(|a| {
            lockstep::is_due(a.tick, period_ticks) && last_tick.is_none_or(|t| a.tick > t)
        }) else {
            ports.wake.wait(lockstep::POLL_SLICE)?;
            continue;
        };
        started = true;
        last_tick = Some(ack.tick);
        rt.begin_cycle();
        let now = lockstep::tick_ns(ack.tick, rate_hz);
        if let Some(estimate) = data.estimates.latest()? {
            agent.on_estimate(&estimate, now);
        }
        for slot in held.iter_mut() {
            if let Some(s) = slot.take_if(|s| s.stamp_ns < now) {
                agent.on_status(&s);
            }
        }
        data.statuses.for_each(|s| {
            if s.stamp_ns < now {
                agent.on_status(s);
            } else if let Some(slot) = held.get_mut(s.robot_id as usize) {
                *slot = Some(*s);
            }
        })?;
        // The mask is one u64: lockstep runs at most 64 robots (MAX_ROBOTS).
        for k in (0..MAX_ROBOTS).filter(|k| (ack.lost_mask >> k) & 1 == 1) {
            agent.on_teammate_dead(k);
        }
        data.act(agent, rt, now, 0, OverrunAction::None)?;
        ports.acks.publish(&StepAck::new(ack.tick, ports.robot))?;
        ports.wake_world.wake();
        rt.end_cycle();
    }
    Ok(Exit::Terminated)
}
