//! The hard real-time loop: absolute-time periodic wake-ups on the monotonic clock, per-cycle
//! wake-lateness and compute-time histograms, overrun counting and policy.
//!
//! The hot path (`wait_for_next_cycle` / `end_cycle`) allocates nothing, takes no lock and does
//! no I/O: histograms are preallocated, an overrun's record leaves through a bounded channel
//! with `try_send` (dropped and counted when full, never blocking). A cycle within its budget
//! sends nothing: a send wakes the telemetry thread, and with many agents on few cores those
//! wake-ups compete with the loops themselves.

use std::time::Duration;

use crossbeam_channel::{Sender, TrySendError};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::samples::LoopStats;

/// What a loop does when a cycle overruns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Count it and report it off-loop; carry on.
    #[default]
    Warn,
    /// Count it and tell the caller to command a safe stop this cycle.
    SafeStop,
    /// Count it and tell the caller to end the process.
    Abort,
}

/// What the caller must do after a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverrunAction {
    None,
    Warn,
    SafeStop,
    Abort,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RtConfig {
    pub period: Duration,
    pub budget: Duration,
    /// Wake-up lateness beyond this counts as an overrun (default: period − budget, the time
    /// a cycle may lose before its compute can no longer fit in the period).
    pub wake_slack: Option<Duration>,
    pub overrun_policy: OverrunPolicy,
    /// SCHED_FIFO priority (1-99); `None` keeps the default scheduler.
    pub fifo_priority: Option<i32>,
    /// Pin the loop's thread to this CPU.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page faults from swapped-out pages.
    pub lock_memory: bool,
}

impl RtConfig {
    pub fn new(period: Duration, budget: Duration) -> Self {
        Self {
            period,
            budget,
            wake_slack: None,
            overrun_policy: OverrunPolicy::Warn,
            fifo_priority: None,
            cpu: None,
            lock_memory: false,
        }
    }

    /// The realtime group's pipeline under SCHED_FIFO: when the agents run at
    /// `agents_priority`, a stage runs `levels` from it (positive above, negative below).
    /// world-sim runs 2 above, so a burst of
    /// agent cycles never holds back the ticks; vision-stub 1 below, so each agent woken by its
    /// estimate answers before the rest of the frame is published. `None` (agents on the
    /// normal scheduler) leaves this loop on it too.
    pub fn with_fifo_relative_to_agents(
        mut self,
        agents_priority: Option<i32>,
        levels: i32,
    ) -> Self {
        self.fifo_priority = agents_priority.map(|p| (p + levels).clamp(1, 99));
        self
    }

    fn slack(&self) -> Duration {
        self.wake_slack
            .unwrap_or_else(|| self.period.saturating_sub(self.budget))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error("period must be positive (got {0:?})")]
    ZeroPeriod(Duration),
    #[error("budget {budget:?} exceeds the period {period:?}; a budget must fit in its period")]
    BudgetExceedsPeriod { budget: Duration, period: Duration },
    #[error(
        "SCHED_FIFO priority {priority} not permitted ({source}); run as root, grant CAP_SYS_NICE, or raise rtprio in /etc/security/limits.conf"
    )]
    FifoPriority {
        priority: i32,
        source: std::io::Error,
    },
    #[error("cannot pin the loop to CPU {cpu} ({source}); the machine has {available} CPUs")]
    Affinity {
        cpu: usize,
        available: usize,
        source: std::io::Error,
    },
    #[error("mlockall failed ({source}); raise RLIMIT_MEMLOCK (ulimit -l) or grant CAP_IPC_LOCK")]
    LockMemory { source: std::io::Error },
}

/// The time source of a loop. Production uses [`MonotonicClock`]; tests use a mock to step one
/// cycle at a time exactly.
pub trait Clock {
    fn now_ns(&self) -> u64;
    fn sleep_until_ns(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC with absolute `clock_nanosleep`.
#[derive(Debug, Default, Clone, Copy)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        crate::clock::monotonic_ns()
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        crate::clock::sleep_until_ns(deadline_ns)
    }
}

/// An overrun cycle's timing, sent to the telemetry thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleRecord {
    pub cycle: u64,
    pub wake_late_ns: u64,
    pub compute_ns: u64,
    pub overrun: bool,
}

/// The start of a cycle as [`RtLoop::wait_for_next_cycle`] reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cycle {
    pub index: u64,
    /// The absolute deadline this cycle was scheduled for.
    pub deadline_ns: u64,
    pub wake_late_ns: u64,
}

/// Percentiles of a loop's timings (µs), for reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LoopSummary {
    pub cycles: u64,
    pub overruns: u64,
    pub missed_deadlines: u64,
    pub telemetry_dropped: u64,
    pub compute_us: Percentiles,
    pub wake_late_us: Percentiles,
}

/// One bucket of a loop-time histogram: the count of cycles whose time was at most `upper_us`
/// (and above the previous bucket's bound).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bucket {
    pub upper_us: f64,
    pub count: u64,
}

/// Loop-time histograms in doubling buckets from 1 µs, for plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct LoopHistograms {
    pub compute: Vec<Bucket>,
    pub wake_late: Vec<Bucket>,
}

fn doubling_buckets(h: &Histogram<u64>) -> Vec<Bucket> {
    if h.is_empty() {
        return Vec::new();
    }
    h.iter_log(1_000, 2.0)
        .map(|v| Bucket {
            // value_iterated_to() is the last value inside the bucket: one below its bound.
            upper_us: (v.value_iterated_to() + 1) as f64 / 1e3,
            count: v.count_since_last_iteration(),
        })
        .collect()
}

/// Largest value the histograms track (10 s); anything above saturates.
const HISTOGRAM_MAX_NS: u64 = 10_000_000_000;

pub struct RtLoop<C: Clock = MonotonicClock> {
    config: RtConfig,
    clock: C,
    next_deadline_ns: u64,
    cycle: u64,
    wake_ns: u64,
    wake_late_ns: u64,
    compute: Histogram<u64>,
    wake_late: Histogram<u64>,
    stats: LoopStats,
    missed_deadlines: u64,
    telemetry: Option<Sender<CycleRecord>>,
    telemetry_dropped: u64,
}

impl RtLoop<MonotonicClock> {
    /// Validates the configuration and applies the scheduling options to the calling thread
    /// (create the loop on the thread that will run it).
    pub fn new(config: RtConfig) -> Result<Self, RtError> {
        let rt = Self::with_clock(config, MonotonicClock)?;
        apply_scheduling(&rt.config)?;
        Ok(rt)
    }
}

impl<C: Clock> RtLoop<C> {
    /// A loop on any clock; applies no scheduling options.
    pub fn with_clock(config: RtConfig, clock: C) -> Result<Self, RtError> {
        if config.period.is_zero() {
            return Err(RtError::ZeroPeriod(config.period));
        }
        if config.budget > config.period {
            return Err(RtError::BudgetExceedsPeriod {
                budget: config.budget,
                period: config.period,
            });
        }
        let histogram = || {
            let mut h = Histogram::<u64>::new_with_bounds(1, HISTOGRAM_MAX_NS, 3)
                .expect("static histogram bounds are valid");
            h.auto(false);
            h
        };
        Ok(Self {
            config,
            clock,
            next_deadline_ns: 0,
            cycle: 0,
            wake_ns: 0,
            wake_late_ns: 0,
            compute: histogram(),
            wake_late: histogram(),
            stats: LoopStats::default(),
            missed_deadlines: 0,
            telemetry: None,
            telemetry_dropped: 0,
        })
    }

    /// Sends every cycle's record to `sender` (use a bounded channel).
    pub fn with_telemetry(mut self, sender: Sender<CycleRecord>) -> Self {
        self.telemetry = Some(sender);
        self
    }

    pub fn config(&self) -> &RtConfig {
        &self.config
    }

    /// Sleeps until the next absolute deadline and records how late the wake-up was.
    pub fn wait_for_next_cycle(&mut self) -> Cycle {
        let period = self.config.period.as_nanos() as u64;
        if self.cycle == 0 && self.next_deadline_ns == 0 {
            self.next_deadline_ns = self.clock.now_ns() + period;
        }
        self.clock.sleep_until_ns(self.next_deadline_ns);
        self.wake_ns = self.clock.now_ns();
        self.wake_late_ns = self.wake_ns.saturating_sub(self.next_deadline_ns);
        Cycle {
            index: self.cycle,
            deadline_ns: self.next_deadline_ns,
            wake_late_ns: self.wake_late_ns,
        }
    }

    /// Begins a cycle now, without sleeping: for loops paced by their inputs (lockstep) rather
    /// than by the clock. Wake lateness is zero; [`RtLoop::end_cycle`] still measures compute
    /// against the budget, and counts a missed deadline when compute outlasts the period.
    pub fn begin_cycle(&mut self) -> Cycle {
        self.wake_ns = self.clock.now_ns();
        self.wake_late_ns = 0;
        self.next_deadline_ns = self.wake_ns;
        Cycle {
            index: self.cycle,
            deadline_ns: self.wake_ns,
            wake_late_ns: 0,
        }
    }

    /// The deadline the next cycle is due by (the first: one period from now).
    pub fn next_deadline_ns(&mut self) -> u64 {
        if self.cycle == 0 && self.next_deadline_ns == 0 {
            self.next_deadline_ns = self.clock.now_ns() + self.config.period.as_nanos() as u64;
        }
        self.next_deadline_ns
    }

    /// Begins a cycle now, woken by an event or by its deadline (an event-triggered loop,
    /// whose period is a deadline): wake lateness is how far past the deadline it woke (0 when
    /// an event came first), and the next deadline is one period after this wake-up.
    pub fn begin_triggered_cycle(&mut self) -> Cycle {
        let deadline_ns = self.next_deadline_ns();
        self.wake_ns = self.clock.now_ns();
        self.wake_late_ns = self.wake_ns.saturating_sub(deadline_ns);
        // end_cycle adds one period to this.
        self.next_deadline_ns = self.wake_ns;
        Cycle {
            index: self.cycle,
            deadline_ns,
            wake_late_ns: self.wake_late_ns,
        }
    }

    /// Ends the cycle begun by the last wake-up: records compute time, counts an overrun when
    /// compute exceeded the budget or the wake-up was later than the slack, and schedules the
    /// next deadline on the absolute grid (skipping deadlines already missed, counted).
    pub fn end_cycle(&mut self) -> OverrunAction {
        let now = self.clock.now_ns();
        let compute_ns = now.saturating_sub(self.wake_ns);
        let overrun = compute_ns > self.config.budget.as_nanos() as u64
            || self.wake_late_ns > self.config.slack().as_nanos() as u64;

        self.compute.saturating_record(compute_ns.max(1));
        self.wake_late.saturating_record(self.wake_late_ns.max(1));
        self.stats.cycles += 1;
        self.stats.compute_ns_last = compute_ns;
        self.stats.compute_ns_max = self.stats.compute_ns_max.max(compute_ns);
        self.stats.wake_late_ns_last = self.wake_late_ns;
        self.stats.wake_late_ns_max = self.stats.wake_late_ns_max.max(self.wake_late_ns);
        if overrun {
            self.stats.overruns += 1;
        }

        let period = self.config.period.as_nanos() as u64;
        self.next_deadline_ns += period;
        if now >= self.next_deadline_ns {
            // Stay on the grid: jump to the first deadline still ahead.
            let behind = (now - self.next_deadline_ns) / period + 1;
            self.missed_deadlines += behind;
            self.next_deadline_ns += behind * period;
        }

        if let (true, Some(sender)) = (overrun, &self.telemetry) {
            let record = CycleRecord {
                cycle: self.cycle,
                wake_late_ns: self.wake_late_ns,
                compute_ns,
                overrun,
            };
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
                sender.try_send(record)
            {
                self.telemetry_dropped += 1;
            }
        }
        self.cycle += 1;

        match (overrun, self.config.overrun_policy) {
            (false, _) => OverrunAction::None,
            (true, OverrunPolicy::Warn) => OverrunAction::Warn,
            (true, OverrunPolicy::SafeStop) => OverrunAction::SafeStop,
            (true, OverrunPolicy::Abort) => OverrunAction::Abort,
        }
    }

    /// Counters for the status sample (cheap: no percentile computation).
    pub fn stats(&self) -> LoopStats {
        self.stats
    }

    pub fn missed_deadlines(&self) -> u64 {
        self.missed_deadlines
    }

    pub fn telemetry_dropped(&self) -> u64 {
        self.telemetry_dropped
    }

    /// The histograms in doubling buckets. Allocates: call it off the hot path.
    pub fn histograms(&self) -> LoopHistograms {
        LoopHistograms {
            compute: doubling_buckets(&self.compute),
            wake_late: doubling_buckets(&self.wake_late),
        }
    }

    /// Percentiles from the histograms. Walks every bucket: call it off the hot path.
    pub fn summary(&self) -> LoopSummary {
        LoopSummary {
            cycles: self.stats.cycles,
            overruns: self.stats.overruns,
            missed_deadlines: self.missed_deadlines,
            telemetry_dropped: self.telemetry_dropped,
            compute_us: percentiles_us(&self.compute),
            wake_late_us: percentiles_us(&self.wake_late),
        }
    }
}

/// A latency histogram a loop records into without allocating (1 ns to 10 s, 3 significant
/// digits, never resized).
pub struct LatencyRecorder {
    histogram: Histogram<u64>,
}

impl Default for LatencyRecorder {
    fn default() -> Self {
        let mut histogram = Histogram::<u64>::new_with_bounds(1, HISTOGRAM_MAX_NS, 3)
            .expect("static histogram bounds are valid");
        histogram.auto(false);
        Self { histogram }
    }
}

impl LatencyRecorder {
    pub fn record_ns(&mut self, ns: u64) {
        self.histogram.saturating_record(ns.max(1));
    }

    pub fn count(&self) -> u64 {
        self.histogram.len()
    }

    /// `None` when nothing was recorded. Walks every bucket: call it off the hot path.
    pub fn percentiles_us(&self) -> Option<Percentiles> {
        (!self.histogram.is_empty()).then(|| percentiles_us(&self.histogram))
    }
}

/// p50, p99 and max of a nanosecond histogram, in µs (every loop and latency report uses it).
pub fn percentiles_us(h: &Histogram<u64>) -> Percentiles {
    if h.is_empty() {
        return Percentiles::default();
    }
    Percentiles {
        p50: h.value_at_quantile(0.5) as f64 / 1e3,
        p99: h.value_at_quantile(0.99) as f64 / 1e3,
        max: h.max() as f64 / 1e3,
    }
}

fn apply_scheduling(config: &RtConfig) -> Result<(), RtError> {
    if config.lock_memory {
        // SAFETY: mlockall takes only flags and affects this process's memory residency.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            return Err(RtError::LockMemory {
                source: std::io::Error::last_os_error(),
            });
        }
    }
    if let Some(cpu) = config.cpu {
        let available = std::thread::available_parallelism().map_or(1, |n| n.get());
        // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET only write inside it, and
        // sched_setaffinity(0, ..) applies it to the calling thread.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            if cpu < libc::CPU_SETSIZE as usize {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            return Err(RtError::Affinity {
                cpu,
                available,
                source: std::io::Error::last_os_error(),
            });
        }
    }
    if let Some(priority) = config.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: sched_setscheduler reads the sched_param we own; pid 0 is this thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            let source = std::io::Error::last_os_error();
            // Not permitted (no CAP_SYS_NICE, no rtprio limit): the loop still runs, on the
            // normal scheduler, and says so. Anything else (a bad priority) is an error.
            if source.raw_os_error() != Some(libc::EPERM) {
                return Err(RtError::FifoPriority { priority, source });
            }
            tracing::warn!(
                "{}; the loop runs on the normal scheduler",
                RtError::FifoPriority { priority, source }
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    /// A clock that jumps to each deadline plus a scripted lateness, and advances by a
    /// scripted compute time when the cycle ends.
    struct MockClock {
        now: Cell<u64>,
        lateness: Cell<u64>,
    }

    impl Clock for &MockClock {
        fn now_ns(&self) -> u64 {
            self.now.get()
        }
        fn sleep_until_ns(&self, deadline_ns: u64) {
            if deadline_ns > self.now.get() {
                self.now.set(deadline_ns + self.lateness.get());
            }
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn the_stages_run_relative_to_the_agents_only_when_the_agents_run_fifo() {
        let base = RtConfig::new(ms(1), Duration::from_micros(500));
        assert_eq!(
            base.clone()
                .with_fifo_relative_to_agents(None, 2)
                .fifo_priority,
            None
        );
        assert_eq!(
            base.clone()
                .with_fifo_relative_to_agents(Some(20), 2)
                .fifo_priority,
            Some(22)
        );
        assert_eq!(
            base.clone()
                .with_fifo_relative_to_agents(Some(98), 2)
                .fifo_priority,
            Some(99)
        );
        assert_eq!(
            base.clone()
                .with_fifo_relative_to_agents(Some(20), -1)
                .fifo_priority,
            Some(19)
        );
        assert_eq!(
            base.with_fifo_relative_to_agents(Some(1), -1).fifo_priority,
            Some(1),
            "never below SCHED_FIFO's lowest priority"
        );
    }

    #[test]
    fn a_triggered_cycle_is_late_only_past_its_deadline_one_period_after_the_last_wake() {
        let clock = MockClock {
            now: Cell::new(1_000_000),
            lateness: Cell::new(0),
        };
        let mut rt =
            RtLoop::with_clock(RtConfig::new(ms(5), Duration::from_micros(500)), &clock).unwrap();
        assert_eq!(rt.next_deadline_ns(), 6_000_000);
        // An event 1 ms in: on time, and the next deadline is a period after this wake-up.
        clock.now.set(2_000_000);
        assert_eq!(rt.begin_triggered_cycle().wake_late_ns, 0);
        clock.now.set(2_100_000);
        assert_eq!(rt.end_cycle(), OverrunAction::None);
        assert_eq!(rt.next_deadline_ns(), 7_000_000);
        // Stalled past the deadline (the process was stopped): 5 ms late, beyond the slack.
        clock.now.set(12_000_000);
        assert_eq!(rt.begin_triggered_cycle().wake_late_ns, 5_000_000);
        clock.now.set(12_100_000);
        assert_eq!(rt.end_cycle(), OverrunAction::Warn);
        assert_eq!(rt.next_deadline_ns(), 17_000_000);
        assert_eq!(rt.missed_deadlines(), 0);
    }

    #[test]
    fn input_paced_cycles_measure_compute_against_the_budget() {
        let clock = MockClock {
            now: Cell::new(5_000),
            lateness: Cell::new(0),
        };
        let mut rt =
            RtLoop::with_clock(RtConfig::new(ms(5), Duration::from_micros(500)), &clock).unwrap();
        let cycle = rt.begin_cycle();
        assert_eq!((cycle.index, cycle.wake_late_ns), (0, 0));
        clock.now.set(clock.now.get() + 100_000);
        assert_eq!(rt.end_cycle(), OverrunAction::None);
        // Much later (the inputs took their time): no lateness, but 600 µs of compute overruns.
        clock.now.set(clock.now.get() + 1_000_000_000);
        rt.begin_cycle();
        clock.now.set(clock.now.get() + 600_000);
        assert_eq!(rt.end_cycle(), OverrunAction::Warn);
        let stats = rt.stats();
        assert_eq!(
            (stats.cycles, stats.overruns, stats.wake_late_ns_max),
            (2, 1, 0)
        );
        assert_eq!(rt.missed_deadlines(), 0);
    }

    #[test]
    fn deadlines_stay_on_the_absolute_grid_whatever_the_jitter() {
        let clock = MockClock {
            now: Cell::new(1_000),
            lateness: Cell::new(0),
        };
        let mut rt =
            RtLoop::with_clock(RtConfig::new(ms(1), Duration::from_micros(200)), &clock).unwrap();
        let start = clock.now.get();
        for k in 0..10_000u64 {
            clock.lateness.set((k * 7919) % 50_000); // up to 50 µs of scripted lateness
            let cycle = rt.wait_for_next_cycle();
            assert_eq!(
                cycle.deadline_ns,
                start + (k + 1) * 1_000_000,
                "cycle {k} drifted"
            );
            clock.now.set(clock.now.get() + 100_000); // 100 µs of compute
            assert_eq!(rt.end_cycle(), OverrunAction::None);
        }
        let summary = rt.summary();
        assert_eq!(summary.cycles, 10_000);
        assert_eq!(summary.overruns, 0);
        assert!((summary.compute_us.p50 - 100.0).abs() < 1.0);
        let histograms = rt.histograms();
        assert_eq!(
            histograms.compute.iter().map(|b| b.count).sum::<u64>(),
            10_000
        );
        // Every compute time was 100 µs: all in the (64, 128] µs bucket.
        let full = histograms.compute.iter().find(|b| b.count > 0).unwrap();
        assert_eq!((full.upper_us, full.count), (128.0, 10_000));
    }

    #[test]
    fn a_slow_step_is_an_overrun_and_the_policy_fires() {
        for (policy, expected) in [
            (OverrunPolicy::Warn, OverrunAction::Warn),
            (OverrunPolicy::SafeStop, OverrunAction::SafeStop),
            (OverrunPolicy::Abort, OverrunAction::Abort),
        ] {
            let clock = MockClock {
                now: Cell::new(0),
                lateness: Cell::new(0),
            };
            let mut config = RtConfig::new(ms(1), Duration::from_micros(200));
            config.overrun_policy = policy;
            let mut rt = RtLoop::with_clock(config, &clock).unwrap();
            rt.wait_for_next_cycle();
            clock.now.set(clock.now.get() + 150_000);
            assert_eq!(rt.end_cycle(), OverrunAction::None);
            rt.wait_for_next_cycle();
            clock.now.set(clock.now.get() + 2_500_000); // 2.5 ms: over budget, misses 2 deadlines
            assert_eq!(rt.end_cycle(), expected);
            assert_eq!(rt.stats().overruns, 1);
            assert_eq!(rt.missed_deadlines(), 2);
            let next = rt.wait_for_next_cycle();
            assert_eq!(
                next.deadline_ns % 1_000_000,
                0,
                "stays on the grid after a miss"
            );
        }
    }

    #[test]
    fn late_wake_up_beyond_the_slack_is_an_overrun() {
        let clock = MockClock {
            now: Cell::new(0),
            lateness: Cell::new(900_000),
        };
        let mut rt =
            RtLoop::with_clock(RtConfig::new(ms(1), Duration::from_micros(200)), &clock).unwrap();
        rt.wait_for_next_cycle();
        clock.now.set(clock.now.get() + 10_000);
        assert_eq!(rt.end_cycle(), OverrunAction::Warn);
    }

    #[test]
    fn budget_above_period_is_refused() {
        let err = RtLoop::with_clock(RtConfig::new(ms(1), ms(2)), MonotonicClock).err();
        assert!(matches!(err, Some(RtError::BudgetExceedsPeriod { .. })));
    }

    #[test]
    fn full_telemetry_channel_drops_and_counts_without_blocking() {
        let clock = MockClock {
            now: Cell::new(0),
            lateness: Cell::new(0),
        };
        let (tx, rx) = crossbeam_channel::bounded(4);
        let mut rt = RtLoop::with_clock(RtConfig::new(ms(1), Duration::from_micros(200)), &clock)
            .unwrap()
            .with_telemetry(tx);
        for _ in 0..10 {
            rt.wait_for_next_cycle();
            clock.now.set(clock.now.get() + 300_000); // over the 200 µs budget
            rt.end_cycle();
        }
        assert_eq!(rx.len(), 4);
        assert_eq!(rt.telemetry_dropped(), 6);
    }

    #[test]
    fn a_cycle_within_its_budget_sends_the_telemetry_thread_nothing() {
        let clock = MockClock {
            now: Cell::new(0),
            lateness: Cell::new(0),
        };
        let (tx, rx) = crossbeam_channel::bounded(16);
        let mut rt = RtLoop::with_clock(RtConfig::new(ms(1), Duration::from_micros(200)), &clock)
            .unwrap()
            .with_telemetry(tx);
        for compute_ns in [100_000, 150_000, 300_000, 50_000] {
            rt.wait_for_next_cycle();
            clock.now.set(clock.now.get() + compute_ns);
            rt.end_cycle();
        }
        let sent: Vec<CycleRecord> = rx.try_iter().collect();
        assert_eq!(sent.len(), 1, "only the overrun: {sent:?}");
        assert!(sent[0].overrun);
        assert_eq!((sent[0].cycle, sent[0].compute_ns), (2, 300_000));
        assert_eq!(rt.stats().cycles, 4, "every cycle is still counted");
    }
}
