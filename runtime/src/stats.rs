//! What each process writes with `--stats-out` when it ends, read back by the launcher into
//! the report: one definition for the writer and every reader.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::rt_loop::{LoopHistograms, LoopSummary, Percentiles};

/// A robot agent's figures at exit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentStats {
    /// The agent's node name (`robot-<i>`).
    pub name: String,
    pub loop_summary: LoopSummary,
    pub histograms: LoopHistograms,
    /// Estimates dropped by validation on receipt.
    pub rejected_estimates: u64,
    /// Teammates' statuses dropped by validation on receipt.
    pub rejected_statuses: u64,
    /// Times the agent noticed it had been stalled (a wake-up gap beyond the heartbeat bound).
    pub gaps_noticed: u64,
    /// Overruns the telemetry thread counted.
    pub telemetry_overruns: u64,
    /// CPU time at exit (absent in files written before it was recorded).
    #[serde(default)]
    pub cpu: Option<ProcessCpu>,
    /// Realtime: estimate publish → Control publish, over cycles that had a new estimate.
    #[serde(default)]
    pub estimate_to_control_us: Option<Percentiles>,
    /// Realtime: truth stamp → Control publish less the modelled perception latency, over
    /// the same cycles (world-sim applies the command on its next tick).
    #[serde(default)]
    pub pipeline_us: Option<Percentiles>,
    /// Where `estimate_to_control_us` goes, over the same cycles; the three add up to it per
    /// cycle. Estimate publish → the cycle's start (the wake-up: notify, scheduling, and the
    /// queue of processes ahead on the cores).
    #[serde(default)]
    pub estimate_to_wake_us: Option<Percentiles>,
    /// The cycle's start → its inputs received (estimate, teammates' statuses).
    #[serde(default)]
    pub wake_to_received_us: Option<Percentiles>,
    /// Inputs received → Control published (the task's step and the publish).
    #[serde(default)]
    pub received_to_control_us: Option<Percentiles>,
}

/// world-sim's figures at exit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldSimStats {
    pub ticks: u64,
    pub sim_time_s: f64,
    #[serde(rename = "loop")]
    pub loop_summary: LoopSummary,
    /// Control samples dropped by validation, per robot.
    pub rejected: Vec<u64>,
    pub rejected_total: u64,
    /// Valid Controls that were not used: wrong `robot_id` for the topic or wrong `drive`.
    pub misaddressed: Vec<u64>,
    /// Commands accepted, per robot.
    pub accepted_commands: Vec<u64>,
    /// Robots found dead, by index.
    pub dead_robots: Vec<usize>,
    pub publish_errors: u64,
    pub receive_errors: u64,
    /// CPU time at exit (absent in files written before it was recorded).
    #[serde(default)]
    pub cpu: Option<ProcessCpu>,
}

impl WorldSimStats {
    /// All counters at zero for a world of `robot_count` robots.
    pub fn new(robot_count: usize) -> Self {
        Self {
            ticks: 0,
            sim_time_s: 0.0,
            loop_summary: LoopSummary::default(),
            rejected: Vec::new(),
            rejected_total: 0,
            misaddressed: vec![0; robot_count],
            accepted_commands: vec![0; robot_count],
            dead_robots: Vec::with_capacity(robot_count),
            publish_errors: 0,
            receive_errors: 0,
            cpu: None,
        }
    }
}

/// Why a stats file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum StatsFileError {
    #[error("cannot write {path}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot read {path}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a valid stats file")]
    Parse {
        path: String,
        #[source]
        source: serde_json::Error,
    },
}

/// Writes `stats` as pretty JSON.
pub fn write_stats<T: Serialize>(path: &Path, stats: &T) -> Result<(), StatsFileError> {
    let json = serde_json::to_string_pretty(stats).map_err(|source| StatsFileError::Parse {
        path: path.display().to_string(),
        source,
    })?;
    std::fs::write(path, json).map_err(|source| StatsFileError::Write {
        path: path.display().to_string(),
        source,
    })
}

/// Reads a stats file written by [`write_stats`].
pub fn read_stats<T: DeserializeOwned>(path: &Path) -> Result<T, StatsFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| StatsFileError::Read {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| StatsFileError::Parse {
        path: path.display().to_string(),
        source,
    })
}

/// CPU time one thread has used so far (user + system), from `/proc/self/task/<tid>/stat`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThreadCpu {
    /// The thread's name (`comm`), e.g. the process's main thread, `telemetry`.
    pub name: String,
    pub user_s: f64,
    pub system_s: f64,
}

/// CPU time a process has used so far: the total from `getrusage(RUSAGE_SELF)` (every thread,
/// ended ones included) and the threads still running, each on its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessCpu {
    pub user_s: f64,
    pub system_s: f64,
    /// Threads alive when it was measured (ended threads count only in the total).
    pub threads: Vec<ThreadCpu>,
}

impl ProcessCpu {
    /// This process's CPU time now. File-system reads: call it at exit, off any loop. A thread
    /// whose stat cannot be read (it just ended) is left out of `threads`.
    pub fn of_this_process() -> Self {
        let (user_s, system_s) = rusage_self();
        Self {
            user_s,
            system_s,
            threads: threads_cpu(),
        }
    }

    pub fn total_s(&self) -> f64 {
        self.user_s + self.system_s
    }
}

fn rusage_self() -> (f64, f64) {
    // SAFETY: getrusage writes into the zeroed struct we own; RUSAGE_SELF is always valid.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut usage) != 0 {
            return (0.0, 0.0);
        }
        usage
    };
    (timeval_s(usage.ru_utime), timeval_s(usage.ru_stime))
}

/// Seconds in a `timeval`.
pub fn timeval_s(t: libc::timeval) -> f64 {
    t.tv_sec as f64 + t.tv_usec as f64 * 1e-6
}

fn threads_cpu() -> Vec<ThreadCpu> {
    // SAFETY: sysconf has no preconditions.
    let ticks_per_s = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    let ticks_per_s = if ticks_per_s > 0 {
        ticks_per_s as f64
    } else {
        100.0
    };
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return Vec::new();
    };
    let mut threads: Vec<ThreadCpu> = dir
        .filter_map(|e| e.ok())
        .filter_map(|e| std::fs::read_to_string(e.path().join("stat")).ok())
        .filter_map(|stat| parse_thread_stat(&stat, ticks_per_s))
        .collect();
    threads.sort_by(|a, b| (b.user_s + b.system_s).total_cmp(&(a.user_s + a.system_s)));
    threads
}

/// `comm`, `utime` and `stime` of a `/proc/<pid>/task/<tid>/stat` line (proc(5): the name is
/// in parentheses and may itself hold spaces or parentheses, so split after the last `)`).
fn parse_thread_stat(stat: &str, ticks_per_s: f64) -> Option<ThreadCpu> {
    let open = stat.find('(')?;
    let close = stat.rfind(')')?;
    let name = stat.get(open + 1..close)?.to_string();
    // After `) ` come fields 3 (state) onwards; utime and stime are fields 14 and 15.
    let mut rest = stat.get(close + 1..)?.split_whitespace().skip(11);
    let utime: f64 = rest.next()?.parse().ok()?;
    let stime: f64 = rest.next()?.parse().ok()?;
    Some(ThreadCpu {
        name,
        user_s: utime / ticks_per_s,
        system_s: stime / ticks_per_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_stat_line_gives_its_name_and_cpu_ticks() {
        let line = "4242 (dead (node) scan) S 1 2 3 4 5 6 7 8 9 10 250 75 0 0 20 0 1 0 100";
        let t = parse_thread_stat(line, 100.0).unwrap();
        assert_eq!(t.name, "dead (node) scan");
        assert_eq!(t.user_s, 2.5);
        assert_eq!(t.system_s, 0.75);
        assert!(parse_thread_stat("garbage", 100.0).is_none());
    }

    #[test]
    fn this_process_reports_the_cpu_its_busy_thread_used() {
        let spin = std::thread::Builder::new()
            .name("cpu-test-spin".into())
            .spawn(|| {
                let start = std::time::Instant::now();
                let mut x = 0u64;
                while start.elapsed() < std::time::Duration::from_millis(60) {
                    x = std::hint::black_box(x.wrapping_add(1));
                }
                x
            })
            .unwrap();
        let _ = spin.join();
        let cpu = ProcessCpu::of_this_process();
        assert!(cpu.total_s() > 0.0, "{cpu:?}");
        assert!(!cpu.threads.is_empty(), "the calling thread is listed");
    }
}
