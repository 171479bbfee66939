//! The deterministic lockstep protocol (docs/architecture.md, section 3 "Timing: one task, two
//! drivers"), shared by every process: wake-ups, the READY handshake, and the two roles,
//! [`Leader`] (world-sim) and [`Follower`] (vision-stub, each agent, the launcher's gate).
//! [`crate::driver`] runs a process's task on them.
//!
//! One world tick k goes: world-sim publishes `WorldState(k)` and wakes vision-stub;
//! vision-stub answers for k (its Estimates, if a frame is due, then a [`StepAck`] carrying
//! world-sim's lost-robot mask) and wakes the agents due at k; each of them publishes its
//! Control and Status for k, then its own ack, and wakes world-sim. On the launcher's monitor
//! ticks world-sim then stops at a gate until the launcher has looked at tick k (and injected
//! any fault due then, while nobody is computing). Then world-sim steps.
//!
//! Time is simulated: tick k is at `k / rate_hz` seconds, and every stamp is that time in
//! nanoseconds. Before tick 0, every participant repeats a READY ack until world-sim, having
//! heard from everyone, publishes tick 0: samples sent before a subscriber exists are lost.
//!
//! Samples travel on publish-subscribe services; the events below only wake a waiting
//! process up, so a lost or spurious wake-up costs at most one wait timeout, never a sample.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::FileDescriptorBased;
use iceoryx2::prelude::ipc;
use iceoryx2::service::port_factory::event::PortFactory;

use crate::namespace::RunNamespace;
use crate::ports::{IpcNode, OpenError};
use crate::samples::MAX_ROBOTS;
use crate::scenario::ResolvedScenario;

mod follower;
mod leader;

pub use follower::{Follower, PollError, Role, Trigger, lost_mask};
pub use leader::{Flow, LeadError, Leader, LeaderConfig};

/// How long a waiting process sleeps at most before it checks for termination again.
pub const POLL_SLICE: Duration = Duration::from_millis(20);

/// How long a waiting process polls before it blocks.
pub const SPIN: Duration = Duration::from_micros(50);

/// How often a participant repeats READY before tick 0.
pub const READY_REPEAT: Duration = Duration::from_millis(10);

/// How long world-sim waits at start for every participant's READY.
pub const STARTUP_DEADLINE: Duration = Duration::from_secs(30);

/// Default wall-clock time world-sim waits for a due agent's answer before counting it lost.
pub const DEFAULT_STEP_DEADLINE: Duration = Duration::from_millis(1000);

/// vision-stub's wake-up. world-sim notifies it after each WorldState it publishes, in both
/// modes: in realtime vision-stub's loop runs on it, so a frame goes out as soon as its truth is
/// there instead of on a grid of its own.
pub const VISION_PARTICIPANT: &str = "vision";

/// The launcher's wake-up. world-sim notifies it at each gate (lockstep) and, in realtime,
/// after publishing every [`launcher_wake_every`]-th WorldState: the launcher waits on it
/// instead of polling.
pub const LAUNCHER_PARTICIPANT: &str = "launcher";

/// Rate (Hz of world time) at which world-sim wakes the launcher in realtime: the launcher's
/// monitor rate (docs/architecture.md, section 7: the truth monitor checks every
/// `world.rate_hz`/100-th tick).
pub const LAUNCHER_WAKE_HZ: f64 = 100.0;

/// In realtime world-sim wakes the launcher after every this many ticks.
pub fn launcher_wake_every(rate_hz: f64) -> u64 {
    ((rate_hz / LAUNCHER_WAKE_HZ).round() as u64).max(1)
}

/// The wake-up vision-stub notifies (realtime) once it has published robot `i`'s estimate:
/// an agent triggered by its estimate waits on it.
pub fn estimate_participant(i: usize) -> String {
    format!("estimate-{i}")
}

/// The wake-up name of robot `i`'s agent.
pub fn agent_participant(i: usize) -> String {
    format!("robot-{i}")
}

/// Simulated time of `tick` in nanoseconds.
pub fn tick_ns(tick: u64, rate_hz: f64) -> u64 {
    (tick as f64 * 1e9 / rate_hz).round() as u64
}

/// The world ticks per agent period, when the period is a whole number of ticks (lockstep
/// runs agents on ticks `k` with `k % period_ticks == 0`).
pub fn period_ticks(period_ms: f64, rate_hz: f64) -> Option<u64> {
    let ticks = period_ms * 1e-3 * rate_hz;
    let rounded = ticks.round();
    ((ticks - rounded).abs() < 1e-6 && rounded >= 1.0).then_some(rounded as u64)
}

/// Is an agent with this period due at `tick`?
pub fn is_due(tick: u64, period_ticks: u64) -> bool {
    period_ticks > 0 && tick.is_multiple_of(period_ticks)
}

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error(
        "lockstep runs each agent on whole world ticks: robot {robot} has period_ms = {period_ms}, \
         not a multiple of the world's tick ({tick_ms} ms at world.rate_hz = {rate_hz})"
    )]
    PeriodNotWholeTicks {
        robot: usize,
        period_ms: f64,
        tick_ms: f64,
        rate_hz: f64,
    },
}

/// Every agent's period in world ticks, or which one is not a whole number of ticks.
pub fn agent_period_ticks(resolved: &ResolvedScenario) -> Result<Vec<u64>, LockstepError> {
    let rate_hz = resolved.scenario.world.rate_hz;
    resolved
        .agent_timing
        .iter()
        .enumerate()
        .map(|(robot, t)| {
            period_ticks(t.period_ms, rate_hz).ok_or(LockstepError::PeriodNotWholeTicks {
                robot,
                period_ms: t.period_ms,
                tick_ms: 1e3 / rate_hz,
                rate_hz,
            })
        })
        .collect()
}

fn wake_service(participant: &str) -> String {
    format!("caging/wake/{participant}")
}

fn open_event(
    node: &IpcNode,
    namespace: &RunNamespace,
    participant: &str,
) -> Result<PortFactory<ipc::Service>, OpenError> {
    let name = namespace.wake_service_name(participant)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(MAX_ROBOTS + 4)
        .max_listeners(2)
        .max_nodes(MAX_ROBOTS + 8)
        .open_or_create()
        .map_err(|source| OpenError::Event {
            service: wake_service(participant),
            source,
        })
}

/// Waiting for a wake-up failed (not a timeout, not a signal: the event service broke).
#[derive(Debug, thiserror::Error)]
#[error("waiting on {service:?} failed")]
pub struct WaitError {
    pub service: String,
    #[source]
    pub source: ListenerWaitError,
}

/// This process's wake-up: others notify it when a sample it waits for was published.
pub struct Wake {
    listener: Listener<ipc::Service>,
    service: String,
    _service: PortFactory<ipc::Service>,
}

impl Wake {
    pub fn create(
        node: &IpcNode,
        namespace: &RunNamespace,
        participant: &str,
    ) -> Result<Self, OpenError> {
        let service = open_event(node, namespace, participant)?;
        let listener =
            service
                .listener_builder()
                .create()
                .map_err(|source| OpenError::Listener {
                    service: wake_service(participant),
                    source,
                })?;
        Ok(Self {
            listener,
            service: wake_service(participant),
            _service: service,
        })
    }

    /// Sleeps until notified or `timeout` passes; consumes every pending notification.
    /// A signal (SIGTERM asking this process to stop) ends the wait early, without error.
    ///
    /// Polls for [`SPIN`] first: the answer usually comes within microseconds, and waking a
    /// blocked process on an idle virtual CPU costs far more than that.
    pub fn wait(&self, timeout: Duration) -> Result<(), WaitError> {
        self.wait_spinning(timeout, SPIN)
    }

    /// As [`Wake::wait`], polling for `spin` (at most `timeout`) before it blocks.
    pub fn wait_spinning(&self, timeout: Duration, spin: Duration) -> Result<(), WaitError> {
        let spin_until = Instant::now() + spin.min(timeout);
        loop {
            match self.listener.try_wait(|_| {}) {
                Ok(0) => {}
                Ok(_) => return Ok(()),
                Err(source) => return Err(self.error(source)),
            }
            if Instant::now() >= spin_until {
                break;
            }
            std::thread::yield_now();
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(source) => Err(self.error(source)),
        }
    }

    /// Sleeps until notified or until `deadline_ns` (CLOCK_MONOTONIC) and drains every pending
    /// notification; says whether one came. Blocks in `ppoll` on the listener's descriptor, to
    /// the nanosecond: the listener's own timed wait is a socket receive timeout, which Linux
    /// rounds up to scheduler ticks (4 ms here), far too coarse for a loop's deadline. A
    /// signal ends the wait early, without error.
    pub fn wait_until(&self, deadline_ns: u64) -> Result<bool, WaitError> {
        loop {
            match self.listener.try_wait(|_| {}) {
                Ok(0) => {}
                Ok(_) => return Ok(true),
                Err(source) => return Err(self.error(source)),
            }
            let left_ns = deadline_ns.saturating_sub(crate::clock::monotonic_ns());
            if left_ns == 0 {
                return Ok(false);
            }
            // SAFETY: the raw descriptor is only handed to ppoll, while our listener owns it;
            // nothing reads or closes it behind iceoryx2's back.
            let fd = unsafe { self.listener.file_descriptor().native_handle() };
            let mut fds = [crate::fd_wait::readable(fd)];
            // Timed out, or interrupted by a signal (asking us to stop: the caller checks the
            // flag), or a failed wait (the caller's next wait tries again). Otherwise the
            // listener is readable: drain it above.
            let left = Duration::from_nanos(left_ns);
            if !matches!(
                crate::fd_wait::wait(&mut fds, left),
                Ok(crate::fd_wait::Waited::Ready(_))
            ) {
                return Ok(false);
            }
        }
    }

    fn error(&self, source: ListenerWaitError) -> WaitError {
        WaitError {
            service: self.service.clone(),
            source,
        }
    }
}

/// Wakes one other participant.
pub struct Waker {
    notifier: Notifier<ipc::Service>,
    _service: PortFactory<ipc::Service>,
}

impl Waker {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        participant: &str,
    ) -> Result<Self, OpenError> {
        let service = open_event(node, namespace, participant)?;
        let notifier =
            service
                .notifier_builder()
                .create()
                .map_err(|source| OpenError::Notifier {
                    service: wake_service(participant),
                    source,
                })?;
        Ok(Self {
            notifier,
            _service: service,
        })
    }

    /// A failed notification is harmless (the waiter re-polls after [`POLL_SLICE`]), so it is
    /// only counted by the caller if it cares.
    pub fn wake(&self) -> bool {
        self.notifier.notify().is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_periods_map_to_whole_ticks_or_are_refused() {
        assert_eq!(period_ticks(5.0, 1000.0), Some(5));
        assert_eq!(period_ticks(10.0, 500.0), Some(5));
        assert_eq!(period_ticks(2.5, 1000.0), None);
        assert_eq!(period_ticks(0.5, 1000.0), None);
        assert!(is_due(0, 5) && is_due(10, 5) && !is_due(7, 5));
    }

    #[test]
    fn the_launcher_is_woken_at_the_monitor_rate_and_never_less_than_every_tick() {
        assert_eq!(launcher_wake_every(1000.0), 10);
        assert_eq!(launcher_wake_every(500.0), 5);
        assert_eq!(launcher_wake_every(60.0), 1);
    }

    #[test]
    fn tick_time_is_exact_at_round_rates() {
        assert_eq!(tick_ns(0, 1000.0), 0);
        assert_eq!(tick_ns(12_345, 1000.0), 12_345_000_000);
    }
}
