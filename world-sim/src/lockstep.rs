//! world-sim's side of the lockstep protocol ([`caging_runtime::lockstep`]): publish tick k,
//! wait for vision-stub's answer and every due agent's Control (a wall-clock deadline, then
//! the agent is lost), stop at the launcher's gate on its monitor ticks, then step.
//!
//! A robot is lost here, and only here, so that the loss lands on the same tick in every run:
//! the dead-node watcher only cuts a wait short for an agent already overdue.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use caging_runtime::lockstep::{POLL_SLICE, Wake, Waker, agent_period_ticks, is_due, tick_ns};
use caging_runtime::samples::{StepAck, WorldState};
use caging_runtime::{
    Limits, Publisher, ResolvedScenario, RtConfig, RtLoop, RunNamespace, Stage, Subscriber, Topic,
    shutdown,
};

use crate::World;
use caging_runtime::stats::WorldSimStats;

use crate::run::{Ports, RunOptions, apply_controls, finish_stats};

/// How long world-sim waits at start for every participant's READY.
const STARTUP_DEADLINE: Duration = Duration::from_secs(30);

#[derive(Debug, Clone)]
pub struct LockstepOptions {
    /// Wall-clock wait for a due agent before it counts as lost.
    pub step_deadline: Duration,
    /// Stop at the launcher's gate on ticks that are multiples of this.
    pub gate_every: Option<u64>,
}

/// The lockstep ports of world-sim, beside the data ports of [`Ports`].
struct SyncPorts {
    vision_acks: Subscriber<StepAck>,
    agent_acks: Subscriber<StepAck>,
    launcher_acks: Subscriber<StepAck>,
    gate: Publisher<StepAck>,
    wake: Wake,
    wake_vision: Waker,
    wake_launcher: Waker,
}

impl SyncPorts {
    fn open(ports: &Ports, namespace: &RunNamespace, robot_count: usize) -> anyhow::Result<Self> {
        let node = &ports.node;
        let limits = Limits::for_robots(robot_count as u32);
        let sub = |stage| {
            Subscriber::create(node, namespace, Topic::Lockstep(stage), limits)
                .with_context(|| format!("subscribing to the {stage:?} acks"))
        };
        Ok(Self {
            vision_acks: sub(Stage::Vision)?,
            agent_acks: sub(Stage::Agents)?,
            launcher_acks: sub(Stage::Launcher)?,
            gate: Publisher::create(node, namespace, Topic::Lockstep(Stage::World))?,
            wake: Wake::create(node, namespace, "world")?,
            wake_vision: Waker::open(node, namespace, "vision")?,
            wake_launcher: Waker::open(node, namespace, "launcher")?,
        })
    }
}

/// Runs lockstep until the duration, termination, or a participant missing at start.
pub fn run_lockstep(
    world: &mut World,
    ports: &mut Ports,
    namespace: &RunNamespace,
    resolved: &ResolvedScenario,
    dead_flags: &[AtomicBool],
    options: &RunOptions,
    lockstep: &LockstepOptions,
) -> anyhow::Result<WorldSimStats> {
    let n = world.robot_count();
    let rate_hz = resolved.scenario.world.rate_hz;
    let periods = agent_period_ticks(resolved)?;
    anyhow::ensure!(n <= 64, "lockstep tracks at most 64 robots");
    let mut sync = SyncPorts::open(ports, namespace, n)?;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut rt = RtLoop::new(RtConfig::new(period, period / 2)).context("starting the loop")?;
    let max_ticks = options
        .duration_s
        .map(|s| (s * rate_hz).round().max(0.0) as u64);
    let mut stats = WorldSimStats::new(n);
    let mut lost = vec![false; n];

    // Everyone is subscribed once they say READY: only then is tick 0 worth publishing.
    let mut vision_ready = false;
    let mut launcher_ready = lockstep.gate_every.is_none();
    let mut agents_ready = vec![false; n];
    let started = Instant::now();
    loop {
        sync.vision_acks
            .for_each(|a| vision_ready |= a.tick == StepAck::READY)?;
        sync.launcher_acks
            .for_each(|a| launcher_ready |= a.tick == StepAck::READY)?;
        sync.agent_acks.for_each(|a| {
            if a.tick == StepAck::READY && (a.source as usize) < n {
                agents_ready[a.source as usize] = true;
            }
        })?;
        if vision_ready && launcher_ready && agents_ready.iter().all(|r| *r) {
            break;
        }
        if shutdown::termination_requested() {
            return Ok(finish_stats(stats, world, rt.summary(), ports));
        }
        if started.elapsed() > STARTUP_DEADLINE {
            if !vision_ready || !launcher_ready {
                bail!(
                    "lockstep: {} did not report ready within {STARTUP_DEADLINE:?}",
                    if vision_ready {
                        "the launcher"
                    } else {
                        "vision-stub"
                    }
                );
            }
            for i in (0..n).filter(|&i| !agents_ready[i]) {
                tracing::warn!(robot = i, "agent never reported ready: lost");
                lose(world, &mut stats, &mut lost, i);
            }
            break;
        }
        sync.wake.wait(POLL_SLICE)?;
    }
    tracing::info!(robots = n, rate_hz, "world-sim running in lockstep");

    let mut state = WorldState::ZERO;
    'ticks: loop {
        let tick = world.tick();
        if shutdown::termination_requested() || max_ticks.is_some_and(|m| tick >= m) {
            break;
        }
        world.fill_state(&mut state);
        state.truth_stamp_ns = tick_ns(tick, rate_hz);
        if ports.world_state.publish(&state).is_err() {
            stats.publish_errors += 1;
        }
        sync.wake_vision.wake();

        // vision-stub answers every tick; if it died, the launcher ends the run.
        let mut vision_done = false;
        while !vision_done {
            sync.vision_acks
                .for_each(|a| vision_done |= a.tick == tick)?;
            if !vision_done {
                if shutdown::termination_requested() {
                    break 'ticks;
                }
                sync.wake.wait(POLL_SLICE)?;
            }
        }

        let deadline = Instant::now() + lockstep.step_deadline;
        let mut waiting: u64 = 0; // bit i: due agent i has not answered yet
        for i in 0..n {
            if !lost[i] && is_due(tick, periods[i]) {
                waiting |= 1 << i;
            }
        }
        while waiting != 0 {
            sync.agent_acks.for_each(|a| {
                if a.tick == tick && (a.source as usize) < n {
                    waiting &= !(1u64 << a.source);
                }
            })?;
            if waiting == 0 {
                break;
            }
            let overdue = Instant::now() >= deadline;
            for (i, dead) in dead_flags.iter().enumerate() {
                if waiting & (1 << i) == 0 {
                    continue;
                }
                if overdue || dead.load(Ordering::Relaxed) {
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
                    lose(world, &mut stats, &mut lost, i);
                    waiting &= !(1u64 << i);
                }
            }
            if shutdown::termination_requested() {
                break 'ticks;
            }
            if waiting != 0 {
                let left = deadline.saturating_duration_since(Instant::now());
                sync.wake.wait(left.min(POLL_SLICE))?;
            }
        }

        if lockstep.gate_every.is_some_and(|g| is_due(tick, g)) {
            if sync
                .gate
                .publish(&StepAck::new(tick, StepAck::WORLD))
                .is_err()
            {
                stats.publish_errors += 1;
            }
            sync.wake_launcher.wake();
            let mut released = false;
            while !released {
                sync.launcher_acks
                    .for_each(|a| released |= a.tick == tick)?;
                if !released {
                    if shutdown::termination_requested() {
                        break 'ticks;
                    }
                    sync.wake.wait(POLL_SLICE)?;
                }
            }
        }

        rt.begin_cycle();
        apply_controls(world, ports, &mut stats);
        world.step();
        rt.end_cycle();
    }
    Ok(finish_stats(stats, world, rt.summary(), ports))
}

fn lose(world: &mut World, stats: &mut WorldSimStats, lost: &mut [bool], robot: usize) {
    lost[robot] = true;
    if world.robot_alive(robot) {
        world.set_dead(robot);
        stats.dead_robots.push(robot);
    }
}
