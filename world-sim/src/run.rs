//! The world-sim process: [`WorldTask`] (one physics step per cycle) on its ports, run by the
//! realtime driver or, as the lockstep leader, by the lockstep driver.
//!
//! Per cycle: mark the robots whose agents are dead or lost, apply the newest valid Control of
//! every robot, step the physics by one dt; the ports then fill the WorldState in place, in
//! the shared-memory loan they publish, straight from the physics. The
//! step allocates nothing, locks nothing and does no I/O: the dead-node scan runs on its own
//! thread, cycle records go to the driver's telemetry thread.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use caging_runtime::driver::{Driver, LoopConfig};
use caging_runtime::lockstep::{self, Leader, Waker};
use caging_runtime::rt_loop::LoopSummary;
use caging_runtime::samples::{Control, WorldState};
use caging_runtime::stats::{ProcessCpu, WorldSimStats, write_stats};
use caging_runtime::watch::DeadNodeScanner;
use caging_runtime::{
    CycleContext, IpcNode, Limits, OpenError, PublishError, Publisher, ReceiveError,
    ResolvedScenario, RtConfig, RunNamespace, Subscriber, Task, TaskPorts, Topic, Wired,
    create_node,
};

use crate::lockstep::{LockstepOptions, leader_config};
use crate::{CommandOutcome, World};

/// The iceoryx2 node name of the simulator.
pub const NODE_NAME: &str = "world-sim";

/// The node world-sim's dead-node watcher publishes from.
pub const WATCH_NODE_NAME: &str = "world-sim-watch";

/// How often the dead-node scanner lists the run's nodes.
pub const DEATH_SCAN_PERIOD: Duration = Duration::from_millis(20);

/// The newest valid Control of each robot, if one arrived since the last cycle.
pub struct Controls {
    pub latest: Vec<Option<Control>>,
}

impl Controls {
    pub fn new(robot_count: usize) -> Self {
        Self {
            latest: vec![None; robot_count],
        }
    }
}

/// The physics step and what it counts.
pub struct WorldTask {
    pub world: World,
    /// Valid Controls not used, per robot: wrong `robot_id` for the topic or wrong `drive`.
    pub misaddressed: Vec<u64>,
    /// Commands accepted, per robot.
    pub accepted_commands: Vec<u64>,
    /// Robots found dead, in the order they were.
    pub dead_robots: Vec<usize>,
}

impl WorldTask {
    pub fn new(world: World) -> Self {
        let n = world.robot_count();
        Self {
            world,
            misaddressed: vec![0; n],
            accepted_commands: vec![0; n],
            // A robot dies at most once: this never grows.
            dead_robots: Vec::with_capacity(n),
        }
    }

    /// Stops every robot the cycle says is dead or lost (dead robots stay where they are).
    fn mark_lost(&mut self, cx: &CycleContext) {
        for i in 0..self.world.robot_count() {
            if cx.is_lost(i) && self.world.robot_alive(i) {
                self.world.set_dead(i);
                self.dead_robots.push(i);
            }
        }
    }
}

impl Task for WorldTask {
    type Input = Controls;
    type Output = WorldState;

    /// Steps the physics. The WorldState is not built here: [`WorldPorts`] fills it from the
    /// world in the loan it publishes ([`TaskPorts::send_from`]), so `_state` is unused.
    fn process(&mut self, cx: &CycleContext, input: &Controls, _state: &mut WorldState) {
        self.mark_lost(cx);
        for (i, cmd) in input.latest.iter().enumerate() {
            let Some(cmd) = cmd else { continue };
            if cmd.robot_id as usize != i {
                self.misaddressed[i] += 1;
                continue;
            }
            match self.world.apply_command(i, cmd) {
                CommandOutcome::Accepted => self.accepted_commands[i] += 1,
                CommandOutcome::IgnoredDead => {}
                CommandOutcome::WrongDrive | CommandOutcome::UnknownRobot => {
                    self.misaddressed[i] += 1
                }
            }
        }
        self.world.step();
    }

    /// Tick 0, the state before any step (filled in place by the ports, as every tick is).
    fn first_output(&mut self, cx: &CycleContext, _state: &mut WorldState) -> bool {
        self.mark_lost(cx);
        true
    }
}

/// The simulator's ports: every robot's Control in, WorldState out.
pub struct WorldPorts {
    pub world_state: Publisher<WorldState>,
    pub controls: Vec<Subscriber<Control>>,
    pub publish_errors: u64,
    pub receive_errors: u64,
    /// Realtime: who is woken once a WorldState is out (lockstep: the leader wakes them).
    pub wakes: Option<RealtimeWakes>,
}

/// Realtime: vision-stub is woken after every WorldState, the launcher after every
/// `launcher_every`-th, so neither polls (docs/architecture.md, section 3.2).
pub struct RealtimeWakes {
    pub vision: Waker,
    pub launcher: Waker,
    pub launcher_every: u64,
    /// Notifications that failed (the waiter then runs at its own deadline).
    pub errors: u64,
}

impl RealtimeWakes {
    pub fn open(node: &IpcNode, namespace: &RunNamespace, rate_hz: f64) -> Result<Self, OpenError> {
        Ok(Self {
            vision: Waker::open(node, namespace, lockstep::VISION_PARTICIPANT)?,
            launcher: Waker::open(node, namespace, lockstep::LAUNCHER_PARTICIPANT)?,
            launcher_every: lockstep::launcher_wake_every(rate_hz),
            errors: 0,
        })
    }

    fn published(&mut self, tick: u64) {
        if !self.vision.wake() {
            self.errors += 1;
        }
        if tick.is_multiple_of(self.launcher_every) && !self.launcher.wake() {
            self.errors += 1;
        }
    }
}

impl WorldPorts {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        robot_count: usize,
    ) -> Result<Self, OpenError> {
        let limits = Limits::for_robots(robot_count as u32);
        Ok(Self {
            world_state: Publisher::create(node, namespace, Topic::WorldState)?,
            controls: (0..robot_count)
                .map(|i| Subscriber::create(node, namespace, Topic::Control(i as u32), limits))
                .collect::<Result<Vec<_>, _>>()?,
            publish_errors: 0,
            receive_errors: 0,
            wakes: None,
        })
    }
}

impl WorldPorts {
    /// Counts a failed publish, or wakes who waits on a WorldState.
    fn count_publish(&mut self, outcome: Result<(), PublishError>, tick: u64) {
        if outcome.is_err() {
            self.publish_errors += 1;
        } else if let Some(wakes) = &mut self.wakes {
            wakes.published(tick);
        }
    }
}

impl TaskPorts<WorldTask> for WorldPorts {
    /// A broken Control connection is counted, not fatal: that robot just gets no command.
    fn receive(&mut self, _cx: &CycleContext, input: &mut Controls) -> Result<(), ReceiveError> {
        for (latest, controls) in input.latest.iter_mut().zip(&mut self.controls) {
            *latest = controls.latest().unwrap_or_else(|_| {
                self.receive_errors += 1;
                None
            });
        }
        Ok(())
    }

    /// Stamps a state built elsewhere (realtime: the clock now; lockstep: the tick's
    /// simulated time) and publishes a copy of it; a failed publish is counted, the next tick
    /// supersedes it. The drivers publish with [`TaskPorts::send_from`] instead.
    fn send(&mut self, cx: &CycleContext, state: &mut WorldState) -> Result<(), PublishError> {
        state.truth_stamp_ns = cx.stamp_ns();
        let published = self.world_state.publish(state);
        self.count_publish(published, state.tick);
        Ok(())
    }

    /// Publishes in place: the WorldState is filled from the physics where it lies in the
    /// loaned sample, then stamped, so the stamp is taken after the fill, just before `send`.
    fn send_from(
        &mut self,
        cx: &CycleContext,
        task: &WorldTask,
        _state: &mut WorldState,
    ) -> Result<(), PublishError> {
        let published = self.world_state.publish_with(|loan| {
            task.world.fill_state(loan);
            loan.truth_stamp_ns = cx.stamp_ns();
        });
        self.count_publish(published, task.world.tick());
        Ok(())
    }
}

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this much simulated (= wall, in realtime) time; `None` runs until
    /// SIGTERM/SIGINT.
    pub duration_s: Option<f64>,
    /// Write the run's statistics as JSON here at exit.
    pub stats_out: Option<PathBuf>,
    /// Lead the lockstep protocol instead of running on the clock.
    pub lockstep: Option<LockstepOptions>,
}

/// Gathers the run's figures at its end and logs them.
fn gather_stats(
    task: &WorldTask,
    ports: &WorldPorts,
    summary: LoopSummary,
    extra_publish_errors: u64,
) -> WorldSimStats {
    let world = &task.world;
    let rejected: Vec<u64> = ports.controls.iter().map(|s| s.rejected()).collect();
    let stats = WorldSimStats {
        ticks: world.tick(),
        sim_time_s: world.tick() as f64 * world.dt(),
        loop_summary: summary,
        rejected_total: rejected.iter().sum(),
        rejected,
        misaddressed: task.misaddressed.clone(),
        accepted_commands: task.accepted_commands.clone(),
        dead_robots: task.dead_robots.clone(),
        publish_errors: ports.publish_errors + extra_publish_errors,
        receive_errors: ports.receive_errors,
        cpu: None,
    };
    if let Some(wakes) = ports.wakes.as_ref().filter(|w| w.errors > 0) {
        tracing::warn!("{} wake-up notification(s) failed", wakes.errors);
    }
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

/// Runs the world until termination, the duration, or the overrun policy's abort: open the
/// ports, build the task, run the driver. Publishes tick 0 first.
pub fn run(
    world: World,
    namespace: &RunNamespace,
    resolved: &ResolvedScenario,
    options: &RunOptions,
) -> anyhow::Result<WorldSimStats> {
    let n = world.robot_count();
    let rate_hz = resolved.scenario.world.rate_hz;
    let node = create_node(namespace, NODE_NAME).context("creating the world-sim node")?;
    let mut ports = WorldPorts::open(&node, namespace, n).context("opening the world-sim ports")?;
    if options.lockstep.is_none() {
        ports.wakes = Some(
            RealtimeWakes::open(&node, namespace, rate_hz)
                .context("opening vision-stub's and the launcher's wake-ups")?,
        );
    }
    // The host's one dead-node watcher: it also tells every agent (realtime) who died.
    let scanner = DeadNodeScanner::spawn_publishing(
        namespace.clone(),
        n,
        DEATH_SCAN_PERIOD,
        WATCH_NODE_NAME,
    )?;
    let mut leader = match &options.lockstep {
        Some(lockstep) => {
            anyhow::ensure!(n <= 64, "lockstep tracks at most 64 robots");
            let config = leader_config(resolved, lockstep)?;
            let limits = Limits::for_robots(n as u32);
            Some(
                Leader::open(&node, namespace, config, rate_hz, limits)
                    .context("opening the lockstep ports")?,
            )
        }
        None => None,
    };
    let driver = match &mut leader {
        Some(leader) => Driver::Lead(leader),
        None => Driver::Realtime,
    };
    let mut wired = Wired::new(
        WorldTask::new(world),
        ports,
        Controls::new(n),
        WorldState::ZERO,
    );
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let config = LoopConfig {
        name: NODE_NAME.to_string(),
        rt: RtConfig::new(period, period / 2)
            .with_fifo_relative_to_agents(resolved.scenario.agents.fifo_priority, 2),
        max_cycles: options
            .duration_s
            .map(|s| (s * rate_hz).round().max(0.0) as u64),
    };
    tracing::info!(
        robots = n,
        rate_hz,
        lockstep = options.lockstep.is_some(),
        "world-sim running (period {period:?}, budget {:?})",
        config.rt.budget
    );
    let end = driver.run(&mut wired, &config, &scanner)?;
    // Before the helper threads end, so each still shows on its own.
    let cpu = ProcessCpu::of_this_process();
    drop(scanner);
    let gate_errors = leader.as_ref().map_or(0, Leader::publish_errors);
    let mut stats = gather_stats(&wired.task, &wired.ports, end.summary, gate_errors);
    stats.cpu = Some(cpu);
    if let Some(path) = &options.stats_out {
        write_stats(path, &stats)?;
    }
    Ok(stats)
}
