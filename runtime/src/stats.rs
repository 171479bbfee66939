//! What each process writes with `--stats-out` when it ends, read back by the launcher into
//! the report: one definition for the writer and every reader.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::rt_loop::{LoopHistograms, LoopSummary};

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
