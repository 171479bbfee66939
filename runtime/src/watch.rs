//! Who among a run's agents has died: the dead-node scanner (docs/architecture.md, section 5
//! "Faults").
//!
//! The scanner lists the run's iceoryx2 nodes from a helper thread (file-system I/O, hence off
//! every loop) and raises bit i of an atomic mask once agent node `robot-<i>` is seen dead, or
//! is gone after having been seen alive. Bits are never lowered. Loops read the mask through
//! [`PeerLiveness`].
//!
//! One scanner runs per host (world-sim's): listing every node costs time linear in the run's
//! nodes, so a scan in each of n agents was O(n²) per period. That scanner publishes its mask
//! after every scan on [`Topic::Deaths`], and each agent reads it with [`DeathNotices`], a
//! plain subscriber on its loop.

use std::cell::{Cell, RefCell};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::lockstep::agent_participant;
use crate::namespace::{RunNamespace, Topic};
use crate::ports::{IpcNode, OpenError, Publisher, Subscriber, create_node};
use crate::samples::{MAX_ROBOTS, StepAck};
use crate::validate::Limits;
use crate::{liveliness, shutdown};

/// What a loop asks about its peers: bit i set means robot i's agent is dead.
pub trait PeerLiveness {
    fn dead_mask(&self) -> u64;
}

/// Nobody is ever reported dead (lockstep followers: world-sim alone decides who is lost).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoPeers;

impl PeerLiveness for NoPeers {
    fn dead_mask(&self) -> u64 {
        0
    }
}

/// The scanner thread; stops (and is joined) when dropped, or on termination.
pub struct DeadNodeScanner {
    dead: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl DeadNodeScanner {
    /// Scans the run's nodes every `period` for the agents of robots `0..robot_count`.
    pub fn spawn(
        namespace: RunNamespace,
        robot_count: usize,
        period: Duration,
    ) -> std::io::Result<Self> {
        Self::spawn_inner(namespace, robot_count, period, None)
    }

    /// As [`DeadNodeScanner::spawn`], and publishes the mask after every scan on
    /// [`Topic::Deaths`] from a node of its own named `node_name` (iceoryx2 ports stay on the
    /// thread that made them). If that node cannot be made, the scan goes on unpublished and
    /// says so: the agents still have their teammates' heartbeats.
    pub fn spawn_publishing(
        namespace: RunNamespace,
        robot_count: usize,
        period: Duration,
        node_name: &str,
    ) -> std::io::Result<Self> {
        Self::spawn_inner(namespace, robot_count, period, Some(node_name.to_string()))
    }

    fn spawn_inner(
        namespace: RunNamespace,
        robot_count: usize,
        period: Duration,
        publish_as: Option<String>,
    ) -> std::io::Result<Self> {
        let dead = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let handle = {
            let dead = Arc::clone(&dead);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("dead-node-scan".into())
                .spawn(move || {
                    let publisher = publish_as.and_then(|name| {
                        open_deaths_publisher(&namespace, &name)
                            .inspect_err(|e| {
                                tracing::error!(
                                    "cannot publish dead agents ({e}); scanning unpublished"
                                )
                            })
                            .ok()
                    });
                    scan(
                        &namespace,
                        robot_count.min(MAX_ROBOTS),
                        period,
                        &dead,
                        &stop,
                        publisher.as_ref().map(|(_, p)| p),
                    )
                })?
        };
        Ok(Self {
            dead,
            stop,
            handle: Some(handle),
        })
    }
}

impl PeerLiveness for DeadNodeScanner {
    fn dead_mask(&self) -> u64 {
        self.dead.load(Ordering::Relaxed)
    }
}

impl Drop for DeadNodeScanner {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}

/// An agent's view of the host watcher's [`Topic::Deaths`] notices: the union of every mask
/// received (a death is never revoked). Read on the loop: draining a subscriber, no I/O.
pub struct DeathNotices {
    subscriber: RefCell<Subscriber<StepAck>>,
    dead: Cell<u64>,
    /// The newest notice's scan number (0: none yet).
    last_scan: Cell<u64>,
}

impl DeathNotices {
    pub fn open(
        node: &IpcNode,
        namespace: &RunNamespace,
        limits: Limits,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            subscriber: RefCell::new(Subscriber::create(node, namespace, Topic::Deaths, limits)?),
            dead: Cell::new(0),
            last_scan: Cell::new(0),
        })
    }

    /// How many scans the watcher had completed at the newest notice read so far (updated by
    /// [`PeerLiveness::dead_mask`]).
    pub fn last_scan(&self) -> u64 {
        self.last_scan.get()
    }

    /// Notices dropped by validation.
    pub fn rejected(&self) -> u64 {
        self.subscriber.borrow().rejected()
    }
}

impl PeerLiveness for DeathNotices {
    fn dead_mask(&self) -> u64 {
        let mut dead = self.dead.get();
        let mut last_scan = self.last_scan.get();
        // The loop is the only caller, so the borrow is always free; a failed receive keeps
        // what is known (the next call tries again).
        if let Ok(mut subscriber) = self.subscriber.try_borrow_mut() {
            let _ = subscriber.for_each(|notice| {
                if notice.source == StepAck::WORLD {
                    dead |= notice.lost_mask;
                    last_scan = last_scan.max(notice.tick);
                }
            });
        }
        self.dead.set(dead);
        self.last_scan.set(last_scan);
        dead
    }
}

/// What one scan concluded about one agent, from its node entry (if listed).
fn judge(entry_alive: Option<bool>, seen_alive: &mut bool) -> bool {
    match entry_alive {
        Some(true) => {
            *seen_alive = true;
            false
        }
        Some(false) => true,
        None => *seen_alive,
    }
}

/// Why the watcher could not publish.
#[derive(Debug, thiserror::Error)]
enum WatchOpenError {
    #[error(transparent)]
    Node(#[from] crate::ports::NodeCreateError),
    #[error(transparent)]
    Open(#[from] OpenError),
}

fn open_deaths_publisher(
    namespace: &RunNamespace,
    node_name: &str,
) -> Result<(IpcNode, Publisher<StepAck>), WatchOpenError> {
    let node = create_node(namespace, node_name)?;
    let publisher = Publisher::create(&node, namespace, Topic::Deaths)?;
    Ok((node, publisher))
}

/// Once every agent is watched through its process descriptor, the node list is read this
/// seldom: only to catch what a descriptor cannot (a node gone while its process lives on, or a
/// PID reused between the listing and the opening of its descriptor).
const RELIST_EVERY: Duration = Duration::from_secs(1);

/// A descriptor that becomes readable when the process `pid` exits (`pidfd_open`, Linux 5.3),
/// or `None` when it cannot be had (too old a kernel, the process gone already).
fn process_exit_fd(pid: i32) -> Option<OwnedFd> {
    if pid <= 0 {
        return None;
    }
    // SAFETY: pidfd_open takes a PID and flags and returns a new descriptor or -1; it reads
    // and writes none of our memory.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
    // SAFETY: a non-negative return is a fresh descriptor nobody else owns.
    (fd >= 0).then(|| unsafe { OwnedFd::from_raw_fd(fd as RawFd) })
}

/// Sleeps up to `timeout`, waking at once when a watched process exits; returns the robots
/// whose process exited (their descriptors are closed). `fds` holds the pollfd set between
/// calls so the wait allocates nothing once it has grown.
fn wait_for_exits(
    watched: &mut [Option<OwnedFd>],
    fds: &mut Vec<libc::pollfd>,
    owners: &mut Vec<usize>,
    timeout: Duration,
) -> u64 {
    fds.clear();
    owners.clear();
    for (i, fd) in watched.iter().enumerate() {
        if let Some(fd) = fd {
            fds.push(crate::fd_wait::readable(fd.as_raw_fd()));
            owners.push(i);
        }
    }
    // Timed out, or a signal (termination: the caller checks the flag); an error leaves the
    // descriptors to the next wait, and the scan still finds the dead by their nodes.
    if !matches!(
        crate::fd_wait::wait(fds, timeout),
        Ok(crate::fd_wait::Waited::Ready(_))
    ) {
        return 0;
    }
    let mut exited = 0u64;
    for (pollfd, &i) in fds.iter().zip(owners.iter()) {
        if pollfd.revents != 0 {
            exited |= 1 << i;
            watched[i] = None;
        }
    }
    exited
}

fn scan(
    namespace: &RunNamespace,
    robot_count: usize,
    period: Duration,
    dead: &AtomicU64,
    stop: &AtomicBool,
    publisher: Option<&Publisher<StepAck>>,
) {
    let mut scans = 0u64;
    let names: Vec<String> = (0..robot_count).map(agent_participant).collect();
    let mut seen_alive = vec![false; robot_count];
    // Each agent seen alive is then watched by its process's exit descriptor: a death wakes
    // the watcher at once, and the node list (file-system work linear in the run's nodes) is
    // read only while some agent is not watched yet, and every RELIST_EVERY after.
    let mut watched: Vec<Option<OwnedFd>> = (0..robot_count).map(|_| None).collect();
    let mut pollfds = Vec::with_capacity(robot_count);
    let mut owners = Vec::with_capacity(robot_count);
    let mut last_list: Option<Instant> = None;
    let mut failures = 0u64;
    let mark_dead = |i: usize, how: &str| {
        let bit = 1u64 << i;
        if dead.fetch_or(bit, Ordering::Relaxed) & bit == 0 {
            tracing::warn!(robot = i, "agent node {} is dead or gone ({how})", names[i]);
        }
    };
    let mut next_scan = Instant::now();
    while !stop.load(Ordering::Relaxed) && !shutdown::termination_requested() {
        if Instant::now() >= next_scan {
            next_scan = Instant::now() + period;
            let known_dead = dead.load(Ordering::Relaxed);
            let unwatched =
                (0..robot_count).any(|i| watched[i].is_none() && known_dead >> i & 1 == 0);
            if unwatched || last_list.is_none_or(|t| t.elapsed() >= RELIST_EVERY) {
                last_list = Some(Instant::now());
                list_once(
                    namespace,
                    &names,
                    &mut seen_alive,
                    &mut watched,
                    &mut failures,
                    &mark_dead,
                );
            }
            scans += 1;
            if let Some(publisher) = publisher {
                // Every scan, changed or not: an agent that subscribed late learns the mask
                // within one period. A failed publish is superseded by the next.
                let notice = StepAck {
                    lost_mask: dead.load(Ordering::Relaxed),
                    ..StepAck::new(scans, StepAck::WORLD)
                };
                let _ = publisher.publish(&notice);
            }
        }
        // In slices, so a stop is seen soon whatever the period.
        let left = next_scan.saturating_duration_since(Instant::now());
        let exited = wait_for_exits(
            &mut watched,
            &mut pollfds,
            &mut owners,
            left.min(STOP_SLICE),
        );
        for i in (0..robot_count).filter(|i| exited >> i & 1 == 1) {
            mark_dead(i, "its process exited");
            // Tell the agents now, not at the next period.
            next_scan = Instant::now();
        }
    }
}

/// How long the watcher sleeps at most before it looks at its stop flag.
const STOP_SLICE: Duration = Duration::from_millis(50);

/// One listing of the run's nodes: judges every agent, and starts watching the process of each
/// agent seen alive and not watched yet.
fn list_once(
    namespace: &RunNamespace,
    names: &[String],
    seen_alive: &mut [bool],
    watched: &mut [Option<OwnedFd>],
    failures: &mut u64,
    mark_dead: &dyn Fn(usize, &str),
) {
    let nodes = match liveliness::list_nodes(namespace) {
        Ok(nodes) => nodes,
        Err(e) => {
            *failures += 1;
            if failures.is_power_of_two() {
                tracing::warn!("node scan failed ({failures} times so far): {e}");
            }
            return;
        }
    };
    for (i, name) in names.iter().enumerate() {
        // A live entry wins over a stale one of the same name.
        let entry = nodes
            .iter()
            .filter(|n| &n.name == name)
            .map(|n| n.alive)
            .reduce(|a, b| a || b);
        let was_seen = seen_alive[i];
        if judge(entry, &mut seen_alive[i]) {
            watched[i] = None;
            mark_dead(i, "node list");
            continue;
        }
        if !was_seen && seen_alive[i] {
            tracing::debug!(robot = i, "agent node {name} is alive");
        }
        if watched[i].is_none()
            && let Some(live) = nodes.iter().find(|n| &n.name == name && n.alive)
        {
            watched[i] = process_exit_fd(live.pid);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_is_dead_when_seen_dead_or_gone_after_being_alive() {
        let mut seen = false;
        assert!(!judge(None, &mut seen), "never seen: not yet started");
        assert!(!judge(Some(true), &mut seen));
        assert!(seen);
        assert!(judge(None, &mut seen), "gone after being alive");
        let mut fresh = false;
        assert!(judge(Some(false), &mut fresh), "a dead entry is dead");
    }
}
