//! The SE(2) truth check off the launcher's turn, for realtime runs.
//!
//! A cage the tube certificate cannot certify costs the slice search (up to every slice:
//! seconds at n = 32), which on the launcher's thread would stall its realtime turn. The
//! worker takes the checks from a bounded queue on its own thread; when it falls behind, a
//! new check replaces the oldest waiting one (latest wins) and the replaced tick is counted as
//! skipped, so the report says which share was checked. Lockstep runs and `caging report` do
//! not use it: they check inline, every due tick, and stay deterministic.

use std::thread::JoinHandle;

use caging_core::Pose;
use caging_core::se2::Se2Verdict;
use crossbeam_channel::{Receiver, Sender, TrySendError};
use glam::DVec2;

/// Checks waiting at most: two 100 ms cadence steps behind, then the oldest is skipped.
pub const QUEUE: usize = 2;

/// What the monitor needs back to account for a check (fixed when the tick was monitored).
#[derive(Debug, Clone, Copy)]
pub struct Se2Due {
    /// Row of the tick in the trace.
    pub row: usize,
    /// Sim time (s).
    pub t: f64,
    /// Every running agent (at least 3) claimed closure.
    pub team_claims: bool,
    /// Between first closure and the goal.
    pub since_first: bool,
}

struct Job {
    due: Se2Due,
    pose: Pose,
    bodies: Vec<Vec<DVec2>>,
}

/// A running SE(2) worker thread.
pub struct Se2Worker {
    jobs: Option<Sender<Job>>,
    /// The queue's other end, to take back the oldest waiting job when it is full.
    oldest: Receiver<Job>,
    results: Receiver<(Se2Due, Se2Verdict)>,
    thread: Option<JoinHandle<()>>,
}

impl Se2Worker {
    /// A worker running `check` on each job, `queue` jobs deep.
    pub fn with_check(
        queue: usize,
        mut check: impl FnMut(Pose, &[Vec<DVec2>]) -> Se2Verdict + Send + 'static,
    ) -> std::io::Result<Self> {
        let (jobs, queue) = crossbeam_channel::bounded::<Job>(queue.max(1));
        let (done, results) = crossbeam_channel::unbounded();
        let inbox = queue.clone();
        let thread = std::thread::Builder::new()
            .name("se2-check".to_string())
            .spawn(move || {
                for job in inbox {
                    let verdict = check(job.pose, &job.bodies);
                    if done.send((job.due, verdict)).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Self {
            jobs: Some(jobs),
            oldest: queue,
            results,
            thread: Some(thread),
        })
    }

    /// Queues a check; returns the tick it pushed out of a full queue (skipped), if any.
    pub fn submit(&self, due: Se2Due, pose: Pose, bodies: Vec<Vec<DVec2>>) -> Option<Se2Due> {
        let jobs = self.jobs.as_ref()?;
        let mut job = Job { due, pose, bodies };
        let mut skipped = None;
        // The worker may take a job between the two tries: then the second send finds room.
        for _ in 0..2 {
            match jobs.try_send(job) {
                Ok(()) => return skipped,
                Err(TrySendError::Full(back)) => {
                    job = back;
                    if let Ok(old) = self.oldest.try_recv() {
                        skipped = Some(old.due);
                    }
                }
                Err(TrySendError::Disconnected(_)) => return skipped,
            }
        }
        // Unreachable with the monitor as the only producer (a job was just taken out);
        // never block the launcher on it.
        Some(job.due)
    }

    /// The checks finished so far, in tick order.
    pub fn ready(&self) -> impl Iterator<Item = (Se2Due, Se2Verdict)> + '_ {
        self.results.try_iter()
    }

    /// Waits for the queued checks and stops the thread; returns the remaining results.
    pub fn finish(&mut self) -> Vec<(Se2Due, Se2Verdict)> {
        self.jobs = None;
        if let Some(thread) = self.thread.take()
            && thread.join().is_err()
        {
            tracing::error!("the SE(2) check thread panicked; its pending checks are lost");
        }
        self.results.try_iter().collect()
    }
}

impl Drop for Se2Worker {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn due(row: usize) -> Se2Due {
        Se2Due {
            row,
            t: row as f64 * 0.1,
            team_claims: true,
            since_first: true,
        }
    }

    #[test]
    fn a_full_queue_gives_way_to_the_newest_check_and_names_the_one_it_skipped() {
        let (started_tx, started) = crossbeam_channel::bounded::<()>(1);
        let (release, gate) = crossbeam_channel::bounded::<()>(0);
        let mut first = true;
        let mut worker = Se2Worker::with_check(2, move |pose, _| {
            // The first check holds the worker until the test has filled the queue.
            if std::mem::take(&mut first) {
                started_tx.send(()).ok();
                gate.recv().ok();
            }
            Se2Verdict {
                caged: pose.position.x > 0.0,
                slices_built: 1,
            }
        })
        .unwrap();
        let pose = |x: f64| Pose::new(DVec2::new(x, 0.0), 0.0);
        assert!(worker.submit(due(0), pose(1.0), Vec::new()).is_none());
        started.recv().unwrap();
        assert!(worker.submit(due(1), pose(1.0), Vec::new()).is_none());
        assert!(worker.submit(due(2), pose(-1.0), Vec::new()).is_none());
        let skipped = worker.submit(due(3), pose(1.0), Vec::new());
        assert_eq!(skipped.map(|d| d.row), Some(1), "the oldest waiting check");
        release.send(()).unwrap();
        let done: Vec<(usize, bool)> = worker
            .finish()
            .into_iter()
            .map(|(d, v)| (d.row, v.caged))
            .collect();
        assert_eq!(done, [(0, true), (2, false), (3, true)]);
    }
}
