//! How the outbound side waits for something to forward, instead of sleeping a fixed pause.
//!
//! iceoryx2's publish-subscribe has no wake-up of its own: a sample only wakes a process when
//! its publisher also raises an event. Some of the outbound routes' publishers already do:
//! world-sim raises vision-stub's wake-up (`caging/wake/vision`) after every WorldState, and
//! vision-stub raises `caging/wake/estimate-<i>` after robot i's estimate when the agents run
//! on their estimates. The outbound thread listens on those events too, so such a sample is
//! swept as soon as it is published. The rest (Control, Status, the host's death notices,
//! estimates of timer-driven agents) come with no event; every route is therefore still
//! polled, but only while the run is busy: for [`HOT_WINDOW`] after any forwarded sample,
//! event or inbound sample (which on an agent's host is what its Control answers). A bridge
//! with nothing to carry blocks on its events, waking every [`IDLE_SLICE`] only to check
//! whether it must stop.

use std::os::fd::AsRawFd;
use std::os::unix::net::UnixDatagram;
use std::time::Duration;

use anyhow::Context;
use caging_runtime::fd_wait::{self, FdWaitError, Waited};
use caging_runtime::lockstep::{POLL_SLICE, VISION_PARTICIPANT, estimate_participant};
use caging_runtime::{IpcNode, MAX_ROBOTS, RunNamespace, Topic};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{FileDescriptorBased, ipc};
use iceoryx2::service::port_factory::event::PortFactory;

/// How long after the last sign of traffic the event-less routes are still polled.
pub const HOT_WINDOW: Duration = Duration::from_millis(100);

/// The longest an idle outbound thread blocks before it checks whether it must stop.
pub const IDLE_SLICE: Duration = POLL_SLICE;

/// The wake-up another process raises after publishing a sample of `topic`, if any.
pub fn wake_of(topic: Topic) -> Option<String> {
    match topic {
        Topic::WorldState => Some(VISION_PARTICIPANT.to_string()),
        Topic::Estimate(i) => Some(estimate_participant(i as usize)),
        _ => None,
    }
}

/// One event this bridge listens on. The listener is dropped before its service.
struct Heard {
    listener: Listener<ipc::Service>,
    _service: PortFactory<ipc::Service>,
}

/// Opens the runtime's wake-up event `caging/wake/<participant>` as a listener. The
/// attributes are those runtime/src/lockstep.rs creates it with: whoever comes first creates
/// it, and an event opened with other limits is refused (the unit test below opens one the
/// runtime's way and checks the bridge hears it).
fn listen(node: &IpcNode, namespace: &RunNamespace, participant: &str) -> anyhow::Result<Heard> {
    let name = namespace.wake_service_name(participant)?;
    let service = node
        .service_builder(&name)
        .event()
        .max_notifiers(MAX_ROBOTS + 4)
        .max_listeners(2)
        .max_nodes(MAX_ROBOTS + 8)
        .open_or_create()
        .with_context(|| format!("cannot open the wake-up {participant:?}"))?;
    let listener = service
        .listener_builder()
        .create()
        .with_context(|| format!("cannot listen on the wake-up {participant:?}"))?;
    Ok(Heard {
        listener,
        _service: service,
    })
}

/// The inbound side's handle: tells the outbound thread that a sample came in.
pub struct Nudge(UnixDatagram);

impl Nudge {
    /// Never blocks: with a nudge already pending, a full socket drops this one.
    pub fn nudge(&self) {
        let _ = self.0.send(&[1]);
    }
}

/// What the outbound thread waits on.
pub struct OutboundWait {
    heard: Vec<Heard>,
    nudged: UnixDatagram,
    poll: Duration,
    hot_until_ns: u64,
}

impl OutboundWait {
    /// The in-process half (for [`OutboundWait::open`]) and the inbound side's [`Nudge`].
    pub fn channel() -> std::io::Result<(UnixDatagram, Nudge)> {
        let (rx, tx) = UnixDatagram::pair()?;
        rx.set_nonblocking(true)?;
        tx.set_nonblocking(true)?;
        Ok((rx, Nudge(tx)))
    }

    /// Listens on the wake-ups of `routes`. One that cannot be opened (a third listener, say)
    /// is only polled.
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        routes: &[Topic],
        nudged: UnixDatagram,
        poll: Duration,
    ) -> Self {
        let heard = routes
            .iter()
            .filter_map(|&topic| wake_of(topic))
            .filter_map(|participant| {
                listen(node, namespace, &participant)
                    .inspect_err(|e| tracing::warn!("{e:#}; polling its route only"))
                    .ok()
            })
            .collect();
        Self {
            heard,
            nudged,
            poll,
            hot_until_ns: 0,
        }
    }

    /// Samples were forwarded just now: keep polling for a while.
    pub fn busy(&mut self, now_ns: u64) {
        self.hot_until_ns = now_ns + HOT_WINDOW.as_nanos() as u64;
    }

    /// Sleeps until an event or a nudge comes, or for one poll period while the run is busy,
    /// or for [`IDLE_SLICE`]; drains what woke it.
    pub fn wait(&mut self, now_ns: u64) -> Result<(), FdWaitError> {
        let timeout = if now_ns < self.hot_until_ns {
            self.poll
        } else {
            IDLE_SLICE
        };
        if self.block(timeout)? {
            self.busy(caging_runtime::clock::monotonic_ns());
        }
        Ok(())
    }

    /// Blocks on every event's descriptor and the nudge socket; says whether one was readable
    /// (then drained).
    fn block(&mut self, timeout: Duration) -> Result<bool, FdWaitError> {
        let mut fds = [fd_wait::readable(-1); MAX_FDS];
        let descriptors =
            std::iter::once(self.nudged.as_raw_fd()).chain(self.heard.iter().map(|h| {
                // SAFETY: the raw descriptor is only handed to ppoll below, while its listener
                // lives; nothing closes or reads it behind iceoryx2's back.
                unsafe { h.listener.file_descriptor().native_handle() }
            }));
        let mut count = 0;
        for (slot, fd) in fds.iter_mut().zip(descriptors) {
            slot.fd = fd;
            count += 1;
        }
        match fd_wait::wait(&mut fds[..count], timeout)? {
            // A signal (SIGTERM asking us to stop): the caller checks.
            Waited::TimedOut | Waited::Interrupted => return Ok(false),
            Waited::Ready(_) => {}
        }
        let mut byte = [0u8; 16];
        while self.nudged.recv(&mut byte).is_ok() {}
        for h in &self.heard {
            // A broken event only costs its wake-ups: the routes are still swept.
            let _ = h.listener.try_wait(|_| {});
        }
        Ok(true)
    }
}

/// The nudge socket and at most one event per robot's estimate and one for WorldState.
const MAX_FDS: usize = MAX_ROBOTS + 2;

#[cfg(test)]
mod tests {
    use super::*;
    use caging_runtime::create_node;
    use caging_runtime::lockstep::Waker;

    #[test]
    fn world_state_and_estimates_come_with_wake_ups_and_the_agents_samples_do_not() {
        assert_eq!(wake_of(Topic::WorldState).as_deref(), Some("vision"));
        assert_eq!(wake_of(Topic::Estimate(3)).as_deref(), Some("estimate-3"));
        assert_eq!(wake_of(Topic::Control(0)), None);
        assert_eq!(wake_of(Topic::Status), None);
    }

    #[test]
    fn the_outbound_side_hears_the_wake_ups_the_runtime_raises_and_the_inbound_nudge() {
        let namespace = RunNamespace::new(&format!("bw{}", std::process::id())).unwrap();
        let node = create_node(&namespace, "bridge-test").unwrap();
        // The runtime's own listener first (vision-stub's), so the bridge opens what the
        // runtime created: different limits would be refused here.
        let vision =
            caging_runtime::lockstep::Wake::create(&node, &namespace, VISION_PARTICIPANT).unwrap();
        let (rx, nudge) = OutboundWait::channel().unwrap();
        let mut wait = OutboundWait::open(
            &node,
            &namespace,
            &[Topic::WorldState, Topic::Estimate(0)],
            rx,
            Duration::from_micros(50),
        );
        assert_eq!(wait.heard.len(), 2, "both wake-ups are heard");
        let world = Waker::open(&node, &namespace, VISION_PARTICIPANT).unwrap();
        let estimate = Waker::open(&node, &namespace, &estimate_participant(0)).unwrap();
        // Nothing raised: a zero wait times out.
        assert!(!wait.block(Duration::ZERO).unwrap());
        let raised: [&dyn Fn(); 3] = [
            &|| assert!(world.wake()),
            &|| assert!(estimate.wake()),
            &|| nudge.nudge(),
        ];
        for raise in raised {
            raise();
            // Raised before the wait: readable at once (the timeout only bounds a failure).
            assert!(wait.block(Duration::from_secs(10)).unwrap());
            assert!(!wait.block(Duration::ZERO).unwrap(), "drained");
        }
        // vision-stub still gets its own wake-up.
        assert!(vision.wait_until(0).unwrap());
        drop((world, estimate, vision, wait, node));
        caging_runtime::liveliness::remove_run(&namespace).unwrap();
        assert!(caging_runtime::liveliness::shm_entries(&namespace).is_empty());
    }
}
