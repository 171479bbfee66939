//! The world-sim process: ports, the dead-agent watcher, and the real-time loop around
//! [`World`].
//!
//! Per cycle (period 1/world.rate_hz, budget half of it): take the dead flags the watcher
//! raised, read the newest valid Control of every robot, step the physics by one dt, publish
//! the WorldState. The loop itself allocates nothing, locks nothing and does no I/O besides
//! iceoryx2's shared memory: node scans run on the watcher thread, cycle records go to a
//! telemetry thread through a bounded channel.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context;
use caging_runtime::rt_loop::{CycleRecord, LoopSummary};
use caging_runtime::samples::{Control, WorldState};
use caging_runtime::stats::WorldSimStats;
use caging_runtime::{
    IpcNode, Limits, OverrunAction, Publisher, RtConfig, RtLoop, RunNamespace, Subscriber, Topic,
    clock, create_node, liveliness, shutdown,
};

use crate::{CommandOutcome, World};

/// The iceoryx2 node name of the simulator.
pub const NODE_NAME: &str = "world-sim";

/// How often the watcher scans the run's nodes.
pub const DEATH_SCAN_PERIOD: Duration = Duration::from_millis(20);

/// The node name of robot `i`'s agent.
pub fn robot_node_name(i: usize) -> String {
    format!("robot-{i}")
}

/// The process's iceoryx2 ports. The node must outlive them: keep this struct whole.
pub struct Ports {
    pub world_state: Publisher<WorldState>,
    pub controls: Vec<Subscriber<Control>>,
    // Declared last: dropped after the ports.
    pub node: IpcNode,
}

impl Ports {
    pub fn open(namespace: &RunNamespace, robot_count: usize) -> anyhow::Result<Self> {
        let node = create_node(namespace, NODE_NAME).context("creating the world-sim node")?;
        let world_state = Publisher::create(&node, namespace, Topic::WorldState)
            .context("opening the WorldState publisher")?;
        let limits = Limits::for_robots(robot_count as u32);
        let controls = (0..robot_count)
            .map(|i| {
                Subscriber::create(&node, namespace, Topic::Control(i as u32), limits)
                    .with_context(|| format!("opening the Control subscriber of robot {i}"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Self {
            world_state,
            controls,
            node,
        })
    }
}

/// Watches the run's nodes from a background thread: a robot whose node `robot-<i>` was seen
/// alive and is now dead or gone gets its flag raised (never lowered).
pub struct DeathWatch {
    flags: Arc<[AtomicBool]>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl DeathWatch {
    pub fn spawn(namespace: RunNamespace, robot_count: usize) -> std::io::Result<Self> {
        let flags: Arc<[AtomicBool]> = (0..robot_count).map(|_| AtomicBool::new(false)).collect();
        let stop = Arc::new(AtomicBool::new(false));
        let handle = {
            let flags = Arc::clone(&flags);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("death-watch".into())
                .spawn(move || watch(&namespace, &flags, &stop))?
        };
        Ok(Self {
            flags,
            stop,
            handle: Some(handle),
        })
    }

    /// The per-robot dead flags (read with a Relaxed load).
    pub fn flags(&self) -> &Arc<[AtomicBool]> {
        &self.flags
    }
}

impl Drop for DeathWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}

fn parse_robot_node(name: &str, robot_count: usize) -> Option<usize> {
    let index: usize = name.strip_prefix("robot-")?.parse().ok()?;
    (index < robot_count).then_some(index)
}

fn watch(namespace: &RunNamespace, flags: &[AtomicBool], stop: &AtomicBool) {
    let n = flags.len();
    let mut seen_alive = vec![false; n];
    let mut alive_now = vec![false; n];
    let mut failures = 0u64;
    while !stop.load(Ordering::Relaxed) {
        match liveliness::list_nodes(namespace) {
            Ok(nodes) => {
                alive_now.iter_mut().for_each(|a| *a = false);
                for node in nodes.iter().filter(|node| node.alive) {
                    if let Some(i) = parse_robot_node(&node.name, n) {
                        alive_now[i] = true;
                    }
                }
                for i in 0..n {
                    if alive_now[i] {
                        if !seen_alive[i] {
                            tracing::debug!(robot = i, "agent node is alive");
                        }
                        seen_alive[i] = true;
                    } else if seen_alive[i] && !flags[i].swap(true, Ordering::Relaxed) {
                        tracing::warn!(robot = i, "agent node robot-{i} is dead or gone");
                    }
                }
            }
            Err(e) => {
                failures += 1;
                if failures.is_power_of_two() {
                    tracing::warn!("node scan failed ({failures} times so far): {e}");
                }
            }
        }
        std::thread::sleep(DEATH_SCAN_PERIOD);
    }
}

/// Logs overruns off the loop, at most one line per second.
fn spawn_telemetry(
    rx: crossbeam_channel::Receiver<CycleRecord>,
    budget: Duration,
) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("telemetry".into())
        .spawn(move || {
            let mut pending = 0u64;
            let mut worst = 0u64;
            let mut last_log = std::time::Instant::now();
            // Ends when the loop drops its sender.
            for record in rx.iter() {
                if record.overrun {
                    pending += 1;
                    worst = worst.max(record.compute_ns.max(record.wake_late_ns));
                }
                if pending > 0 && last_log.elapsed() >= Duration::from_secs(1) {
                    tracing::warn!(
                        "{pending} overrun(s) in the last second (budget {budget:?}, worst {:.1} µs)",
                        worst as f64 / 1e3
                    );
                    pending = 0;
                    worst = 0;
                    last_log = std::time::Instant::now();
                }
            }
        })
}

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this much simulated (= wall) time; `None` runs until SIGTERM/SIGINT.
    pub duration_s: Option<f64>,
    /// Write the run's statistics as JSON here at exit.
    pub stats_out: Option<PathBuf>,
}

/// Runs the loop until termination is requested, the duration has elapsed, or the overrun
/// policy says abort. Publishes the initial state (tick 0) first.
pub fn run_loop(
    world: &mut World,
    ports: &mut Ports,
    dead_flags: &[AtomicBool],
    rate_hz: f64,
    options: &RunOptions,
) -> anyhow::Result<WorldSimStats> {
    let n = world.robot_count();
    anyhow::ensure!(
        ports.controls.len() == n && dead_flags.len() == n,
        "ports and flags must cover every robot"
    );
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let budget = period / 2;
    let (tx, rx) = crossbeam_channel::bounded(4096);
    let telemetry = spawn_telemetry(rx, budget)?;
    let mut rt = RtLoop::new(RtConfig::new(period, budget))
        .context("starting the real-time loop")?
        .with_telemetry(tx);
    let max_ticks = options
        .duration_s
        .map(|s| (s * rate_hz).round().max(0.0) as u64);

    let mut stats = WorldSimStats::new(n);
    let mut state = WorldState::ZERO;

    world.fill_state(&mut state);
    state.truth_stamp_ns = clock::monotonic_ns();
    ports
        .world_state
        .publish(&state)
        .context("publishing the initial WorldState")?;
    tracing::info!(
        robots = n,
        rate_hz,
        "world-sim running (period {period:?}, budget {budget:?})"
    );

    loop {
        if shutdown::termination_requested() || max_ticks.is_some_and(|m| world.tick() >= m) {
            break;
        }
        rt.wait_for_next_cycle();
        for (i, dead) in dead_flags.iter().enumerate() {
            if dead.load(Ordering::Relaxed) && world.robot_alive(i) {
                world.set_dead(i);
                stats.dead_robots.push(i);
            }
        }
        apply_controls(world, ports, &mut stats);
        world.step();
        world.fill_state(&mut state);
        state.truth_stamp_ns = clock::monotonic_ns();
        if ports.world_state.publish(&state).is_err() {
            stats.publish_errors += 1;
        }
        if rt.end_cycle() == OverrunAction::Abort {
            tracing::error!("overrun policy says abort");
            break;
        }
    }

    let summary = rt.summary();
    drop(rt); // closes the telemetry channel
    let _ = telemetry.join();
    let stats = finish_stats(stats, world, summary, ports);
    if let Some(path) = &options.stats_out {
        caging_runtime::stats::write_stats(path, &stats)?;
    }
    Ok(stats)
}

/// Reads every robot's newest valid Control and applies it (dead robots ignore theirs).
pub(crate) fn apply_controls(world: &mut World, ports: &mut Ports, stats: &mut WorldSimStats) {
    for i in 0..world.robot_count() {
        match ports.controls[i].latest() {
            Ok(Some(cmd)) => {
                if cmd.robot_id as usize != i {
                    stats.misaddressed[i] += 1;
                } else {
                    match world.apply_command(i, &cmd) {
                        CommandOutcome::Accepted => stats.accepted_commands[i] += 1,
                        CommandOutcome::IgnoredDead => {}
                        CommandOutcome::WrongDrive | CommandOutcome::UnknownRobot => {
                            stats.misaddressed[i] += 1
                        }
                    }
                }
            }
            Ok(None) => {}
            Err(_) => stats.receive_errors += 1,
        }
    }
}

/// Completes the figures at the end of a run and logs them.
pub(crate) fn finish_stats(
    mut stats: WorldSimStats,
    world: &World,
    summary: LoopSummary,
    ports: &Ports,
) -> WorldSimStats {
    stats.ticks = world.tick();
    stats.sim_time_s = world.tick() as f64 * world.dt();
    stats.loop_summary = summary;
    stats.rejected = ports.controls.iter().map(|s| s.rejected()).collect();
    stats.rejected_total = stats.rejected.iter().sum();
    for (i, s) in ports.controls.iter().enumerate() {
        if let Some(r) = s.last_rejection() {
            tracing::warn!(
                robot = i,
                "{} Control sample(s) rejected; last: {r}",
                s.rejected()
            );
        }
    }
    tracing::info!(
        "world-sim done: {} ticks ({:.2} s), {} overruns, {} missed deadlines, compute p50/p99/max {:.1}/{:.1}/{:.1} µs, wake-late p99 {:.1} µs, {} Control(s) rejected",
        stats.ticks,
        stats.sim_time_s,
        summary.overruns,
        summary.missed_deadlines,
        summary.compute_us.p50,
        summary.compute_us.p99,
        summary.compute_us.max,
        summary.wake_late_us.p99,
        stats.rejected_total,
    );
    stats
}
