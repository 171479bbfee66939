//! The vision-stub process: WorldState in, one Estimate per robot out, on the real-time loop
//! at the world's period so every tick reaches the delay line.

use std::time::Duration;

use anyhow::Context;
use caging_runtime::clock::monotonic_ns;
use caging_runtime::lockstep::{self, Wake, Waker};
use caging_runtime::shutdown::termination_requested;
use caging_runtime::{
    Estimate, IpcNode, Limits, Publisher, ResolvedScenario, RtConfig, RtLoop, RunNamespace, Stage,
    StepAck, Subscriber, Topic, WorldState, create_node,
};

use crate::corrupt::{CorruptionWindow, apply_corruption};
use crate::estimator::Estimator;

/// The iceoryx2 node name of this process.
pub const NODE_NAME: &str = "vision-stub";

/// Runs until SIGTERM/SIGINT (install [`caging_runtime::shutdown::install_termination_handler`]
/// first). Everything is allocated before the loop starts.
pub fn run(
    scenario: &ResolvedScenario,
    namespace: &RunNamespace,
    corruption: &[CorruptionWindow],
    lockstep: bool,
) -> anyhow::Result<()> {
    let n = scenario.robot_count();
    let node = create_node(namespace, NODE_NAME).context("creating the vision-stub node")?;
    let mut world = Subscriber::<WorldState>::create(
        &node,
        namespace,
        Topic::WorldState,
        Limits::for_robots(n as u32),
    )
    .context("subscribing to WorldState")?;
    let publishers = (0..n as u32)
        .map(|i| Publisher::<Estimate>::create(&node, namespace, Topic::Estimate(i)))
        .collect::<Result<Vec<_>, _>>()
        .context("creating the Estimate publishers")?;
    let mut estimator = Estimator::new(scenario);
    let mut out = vec![Estimate::ZERO; n];
    if lockstep {
        return run_lockstep(
            scenario,
            namespace,
            &node,
            &mut world,
            &publishers,
            &mut estimator,
            &mut out,
            corruption,
        );
    }

    let period = Duration::from_secs_f64(1.0 / scenario.scenario.world.rate_hz);
    // A cycle drains the ticks that arrived and, every few ticks, publishes one frame: half a
    // period of compute is plenty. Waking up late is harmless until the WorldState buffer
    // (4 samples) would overflow, so up to 3 periods of lateness are tolerated.
    let mut config = RtConfig::new(period, period / 2);
    config.wake_slack = Some(period * 3);
    let mut rt = RtLoop::new(config).context("starting the loop")?;
    let start_ns = monotonic_ns();
    let mut counts = FrameCounts::default();
    tracing::info!(
        run_id = namespace.run_id(),
        robots = n,
        mode = ?scenario.scenario.perception.mode,
        rate_hz = scenario.scenario.perception.rate_hz,
        latency_ticks = scenario.latency_ticks,
        corruption = corruption.len(),
        "vision-stub running"
    );

    while !termination_requested() {
        rt.wait_for_next_cycle();
        if termination_requested() {
            break;
        }
        world
            .for_each(|state| estimator.push_truth(state))
            .context("receiving WorldState")?;
        if estimator.poll_frame(&mut out).is_some() {
            let stamp = || {
                let now = monotonic_ns();
                (now, now.saturating_sub(start_ns) as f64 * 1e-9)
            };
            publish_frame(&mut out, &publishers, corruption, stamp, &mut counts);
        }
        rt.end_cycle();
    }

    let stats = estimator.stats();
    let summary = rt.summary();
    tracing::info!(
        truths = stats.truths_received,
        truths_rejected = world.rejected(),
        frames = stats.frames_published,
        frames_skipped = stats.frames_skipped,
        frames_inexact = stats.frames_inexact,
        frames_without_truth = stats.frames_without_truth,
        object_solve_failures = stats.object_solve_failures,
        corrupted = counts.corrupted,
        publish_errors = counts.publish_errors,
        cycles = summary.cycles,
        overruns = summary.overruns,
        missed_deadlines = summary.missed_deadlines,
        compute_p99_us = summary.compute_us.p99,
        "vision-stub stopped"
    );
    Ok(())
}

/// The lockstep side (see [`caging_runtime::lockstep`]): answer each world tick in order,
/// with the frame if one is due, then the ack that lets the due agents and world-sim go on.
/// Every stamp is simulated time, so corruption windows and staleness land on exact ticks.
#[allow(clippy::too_many_arguments)] // the ports and state `run` already built
fn run_lockstep(
    scenario: &ResolvedScenario,
    namespace: &RunNamespace,
    node: &IpcNode,
    world: &mut Subscriber<WorldState>,
    publishers: &[Publisher<Estimate>],
    estimator: &mut Estimator,
    out: &mut [Estimate],
    corruption: &[CorruptionWindow],
) -> anyhow::Result<()> {
    let n = scenario.robot_count();
    anyhow::ensure!(n <= 64, "lockstep tracks at most 64 robots");
    let rate_hz = scenario.scenario.world.rate_hz;
    let periods = lockstep::agent_period_ticks(scenario)?;
    let acks = Publisher::<StepAck>::create(node, namespace, Topic::Lockstep(Stage::Vision))
        .context("creating the lockstep ack publisher")?;
    let wake = Wake::create(node, namespace, "vision")?;
    let wake_world = Waker::open(node, namespace, "world")?;
    let wake_agents = (0..n)
        .map(|i| Waker::open(node, namespace, &lockstep::agent_participant(i)))
        .collect::<Result<Vec<_>, _>>()?;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut rt = RtLoop::new(RtConfig::new(period, period / 2)).context("starting the loop")?;
    let mut counts = FrameCounts::default();
    let mut started = false;
    let mut last_ready = std::time::Instant::now() - lockstep::READY_REPEAT;
    tracing::info!(
        run_id = namespace.run_id(),
        robots = n,
        "vision-stub running in lockstep"
    );

    while !termination_requested() {
        if !started && last_ready.elapsed() >= lockstep::READY_REPEAT {
            acks.publish(&StepAck::new(StepAck::READY, StepAck::VISION))?;
            last_ready = std::time::Instant::now();
        }
        wake.wait(lockstep::POLL_SLICE)?;
        world
            .for_each(|state| {
                started = true;
                rt.begin_cycle();
                estimator.push_truth(state);
                let now = lockstep::tick_ns(state.tick, rate_hz);
                if estimator.poll_frame(out).is_some() {
                    let stamp = || (now, now as f64 * 1e-9);
                    publish_frame(out, publishers, corruption, stamp, &mut counts);
                }
                let mut ack = StepAck::new(state.tick, StepAck::VISION);
                for (i, robot) in state.robots().iter().enumerate() {
                    if robot.alive == 0 {
                        ack.lost_mask |= 1 << i;
                    }
                }
                if acks.publish(&ack).is_err() {
                    counts.publish_errors += 1;
                }
                for (waker, period) in wake_agents.iter().zip(&periods) {
                    if lockstep::is_due(state.tick, *period) {
                        waker.wake();
                    }
                }
                wake_world.wake();
                rt.end_cycle();
            })
            .context("receiving WorldState")?;
    }
    let stats = estimator.stats();
    let summary = rt.summary();
    tracing::info!(
        truths = stats.truths_received,
        truths_rejected = world.rejected(),
        frames = stats.frames_published,
        corrupted = counts.corrupted,
        publish_errors = counts.publish_errors,
        compute_p99_us = summary.compute_us.p99,
        "vision-stub stopped"
    );
    Ok(())
}

#[derive(Debug, Default)]
struct FrameCounts {
    corrupted: u64,
    publish_errors: u64,
}

/// Stamps each robot's estimate of a frame with `stamp()` (publish time, seconds since start),
/// corrupts it when a window says so, and publishes it.
fn publish_frame(
    frame: &mut [Estimate],
    publishers: &[Publisher<Estimate>],
    corruption: &[CorruptionWindow],
    mut stamp: impl FnMut() -> (u64, f64),
    counts: &mut FrameCounts,
) {
    for (estimate, publisher) in frame.iter_mut().zip(publishers) {
        let (publish_ns, elapsed_s) = stamp();
        estimate.publish_stamp_ns = publish_ns;
        if apply_corruption(corruption, elapsed_s, estimate) {
            counts.corrupted += 1;
        }
        if publisher.publish(estimate).is_err() {
            counts.publish_errors += 1;
        }
    }
}
