//! Who among a run's agents has died: the dead-node scanner (docs/architecture.md, section 5
//! "Faults").
//!
//! The scanner lists the run's iceoryx2 nodes from a helper thread (file-system I/O, hence off
//! every loop) and raises bit i of an atomic mask once agent node `robot-<i>` is seen dead, or
//! is gone after having been seen alive. Bits are never lowered. Loops read the mask through
//! [`PeerLiveness`], so another source (one watcher per host, say) can replace the scan without
//! touching them.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::lockstep::agent_participant;
use crate::namespace::RunNamespace;
use crate::samples::MAX_ROBOTS;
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
        let dead = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let handle = {
            let dead = Arc::clone(&dead);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("dead-node-scan".into())
                .spawn(move || {
                    scan(
                        &namespace,
                        robot_count.min(MAX_ROBOTS),
                        period,
                        &dead,
                        &stop,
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

fn scan(
    namespace: &RunNamespace,
    robot_count: usize,
    period: Duration,
    dead: &AtomicU64,
    stop: &AtomicBool,
) {
    let names: Vec<String> = (0..robot_count).map(agent_participant).collect();
    let mut seen_alive = vec![false; robot_count];
    let mut failures = 0u64;
    while !stop.load(Ordering::Relaxed) && !shutdown::termination_requested() {
        match liveliness::list_nodes(namespace) {
            Ok(nodes) => {
                for (i, name) in names.iter().enumerate() {
                    // A live entry wins over a stale one of the same name.
                    let entry = nodes
                        .iter()
                        .filter(|n| &n.name == name)
                        .map(|n| n.alive)
                        .reduce(|a, b| a || b);
                    let was_seen = seen_alive[i];
                    if judge(entry, &mut seen_alive[i]) {
                        let bit = 1u64 << i;
                        if dead.fetch_or(bit, Ordering::Relaxed) & bit == 0 {
                            tracing::warn!(robot = i, "agent node {name} is dead or gone");
                        }
                    } else if !was_seen && seen_alive[i] {
                        tracing::debug!(robot = i, "agent node {name} is alive");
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
        std::thread::sleep(period);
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
