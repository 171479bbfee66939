//! The two drivers that run a [`Task`] (docs/architecture.md, section 3 "Timing: one task, two
//! drivers"): [`Driver::Realtime`] wakes on the period of an [`RtLoop`] and applies its budget
//! and overrun policy; [`Driver::Follow`] and [`Driver::Lead`] run one cycle per world tick of
//! the lockstep protocol ([`crate::lockstep`]). Every driver sends each cycle's timing to one
//! telemetry thread that logs overruns off the loop, and ends with the loop's summary and
//! histograms.

mod lockstep;
mod realtime;

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};

use crate::lockstep::{Follower, LeadError, Leader, PollError, WaitError, Wake};
use crate::ports::PublishError;
use crate::rt_loop::{CycleRecord, LoopHistograms, LoopSummary, RtConfig, RtError, RtLoop};
use crate::task::{StepError, Task, TaskPorts, Wired};
use crate::watch::PeerLiveness;

/// How a process's loop is run.
pub enum Driver<'a> {
    /// On the clock: period, budget, wake slack and overrun policy of the loop's
    /// [`RtConfig`].
    Realtime,
    /// On the clock, but each cycle starts when the [`Wake`] is notified (an agent's estimate
    /// arrived), or at the latest one period after the last: the period is a deadline.
    Triggered(&'a Wake),
    /// Lockstep, answering each tick its [`Follower`] role is given.
    Follow(&'a mut Follower),
    /// Lockstep, leading the ticks (world-sim).
    Lead(&'a mut Leader),
}

/// What every driver needs besides the task.
#[derive(Debug, Clone)]
pub struct LoopConfig {
    /// Names the process in logs.
    pub name: String,
    /// Realtime: the loop's timing. Lockstep: compute is still measured against the budget.
    pub rt: RtConfig,
    /// Stop after this many cycles (world-sim's `--duration-s`); `None` runs until SIGTERM.
    pub max_cycles: Option<u64>,
}

/// Why a driver returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// SIGTERM/SIGINT (or [`crate::shutdown::request_termination`]).
    Terminated,
    /// `max_cycles` cycles ran.
    Finished,
    /// The overrun policy `abort` fired (realtime only).
    OverrunAbort,
}

/// The end of a run: why, and the loop's figures (computed off the loop).
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    pub exit: Exit,
    pub summary: LoopSummary,
    pub histograms: LoopHistograms,
    /// Overruns the telemetry thread saw.
    pub telemetry_overruns: u64,
}

/// A driver could not start or a cycle failed.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("cannot start the loop")]
    Rt(#[from] RtError),
    #[error("cannot spawn the telemetry thread")]
    Spawn(#[source] std::io::Error),
    #[error(transparent)]
    Step(#[from] StepError),
    #[error("lockstep: waiting for the next tick failed")]
    Poll(#[from] PollError),
    #[error("lockstep: cannot acknowledge the tick")]
    Ack(#[source] PublishError),
    #[error(transparent)]
    Lead(#[from] LeadError),
    #[error("waiting for the cycle's trigger failed")]
    Wait(#[source] WaitError),
}

impl Driver<'_> {
    /// The time a task starts at: the monotonic clock in realtime, tick 0 in lockstep.
    pub fn start_ns(&self) -> u64 {
        match self {
            Driver::Realtime | Driver::Triggered(_) => crate::clock::monotonic_ns(),
            Driver::Follow(_) | Driver::Lead(_) => 0,
        }
    }

    /// Runs `wired` until termination, `max_cycles`, or (realtime) an overrun abort. Create
    /// the driver's loop on the thread that calls this: its scheduling options apply to it.
    /// `peers` is the dead-node scan (realtime cycles and the leader's waits read it).
    pub fn run<T: Task, P: TaskPorts<T>>(
        self,
        wired: &mut Wired<T, P>,
        config: &LoopConfig,
        peers: &dyn PeerLiveness,
    ) -> Result<RunEnd, DriverError> {
        let telemetry = Telemetry::spawn(&config.name, config.rt.budget)?;
        let rt = RtLoop::new(config.rt.clone())?.with_telemetry(telemetry.sender.clone());
        let mut rt = Finish { rt, telemetry };
        let exit = match self {
            Driver::Realtime => realtime::run(wired, &mut rt.rt, config, peers)?,
            Driver::Triggered(wake) => {
                realtime::run_triggered(wired, &mut rt.rt, config, peers, wake)?
            }
            Driver::Follow(follower) => lockstep::follow(wired, &mut rt.rt, follower)?,
            Driver::Lead(leader) => lockstep::lead(wired, &mut rt.rt, leader, config, peers)?,
        };
        Ok(rt.finish(exit))
    }
}

/// The loop and its telemetry thread, ended together.
struct Finish {
    rt: RtLoop,
    telemetry: Telemetry,
}

impl Finish {
    fn finish(self, exit: Exit) -> RunEnd {
        let summary = self.rt.summary();
        let histograms = self.rt.histograms();
        drop(self.rt); // drops its sender
        let telemetry_overruns = self.telemetry.join();
        RunEnd {
            exit,
            summary,
            histograms,
            telemetry_overruns,
        }
    }
}

/// Logs overruns off the loop: the first few one by one, then at most one line a second.
struct Telemetry {
    sender: Sender<CycleRecord>,
    handle: JoinHandle<u64>,
}

/// Overruns logged one by one before the log switches to one line a second.
const OVERRUNS_LOGGED_EACH: u64 = 5;

impl Telemetry {
    fn spawn(name: &str, budget: Duration) -> Result<Self, DriverError> {
        let (sender, receiver) = crossbeam_channel::bounded::<CycleRecord>(4096);
        let name = name.to_string();
        let handle = std::thread::Builder::new()
            .name("telemetry".into())
            .spawn(move || log_overruns(&name, budget, receiver))
            .map_err(DriverError::Spawn)?;
        Ok(Self { sender, handle })
    }

    /// Ends the thread once every sender is gone; returns the overruns it saw.
    fn join(self) -> u64 {
        drop(self.sender);
        self.handle.join().unwrap_or(0)
    }
}

fn log_overruns(name: &str, budget: Duration, records: Receiver<CycleRecord>) -> u64 {
    let mut overruns = 0u64;
    let mut pending = 0u64;
    let mut worst_ns = 0u64;
    let mut last_log = Instant::now();
    let flush = |pending: &mut u64, worst_ns: &mut u64| {
        if *pending > 0 {
            tracing::warn!(
                node = name,
                "{pending} more overrun(s) (budget {budget:?}, worst {:.1} µs)",
                *worst_ns as f64 / 1e3
            );
        }
        *pending = 0;
        *worst_ns = 0;
    };
    // Only overruns arrive; waiting at most a second keeps the pending line at most a second
    // late after they stop. Ends when the loop drops its sender.
    loop {
        match records.recv_timeout(Duration::from_secs(1)) {
            Ok(record) => {
                overruns += 1;
                if overruns <= OVERRUNS_LOGGED_EACH {
                    tracing::warn!(
                        node = name,
                        cycle = record.cycle,
                        compute_us = record.compute_ns as f64 / 1e3,
                        wake_late_us = record.wake_late_ns as f64 / 1e3,
                        overruns,
                        "loop overrun"
                    );
                } else {
                    pending += 1;
                    worst_ns = worst_ns.max(record.compute_ns.max(record.wake_late_ns));
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if pending > 0 && last_log.elapsed() >= Duration::from_secs(1) {
            flush(&mut pending, &mut worst_ns);
            last_log = Instant::now();
        }
    }
    flush(&mut pending, &mut worst_ns);
    overruns
}
