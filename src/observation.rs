//! What the launcher observes during a run, as one stream: the only input of the truth monitor
//! and of the recorder. A live run feeds the stream from its subscribers and its own actions;
//! `caging report` feeds the same stream back from the run's recording, so both build the
//! report along the same code path.

use caging_runtime::{AgentStatus, Control, Estimate, WorldState};
use serde::{Deserialize, Serialize};

use crate::report::{Outcome, ProcessEntry, RunMode};

/// One observation, in the order the launcher made it.
#[derive(Debug, Clone, PartialEq)]
pub enum Observation {
    /// What the launcher did or saw outside the samples, at `now_ns` (the clock the run's
    /// stamps use: monotonic in realtime, simulated in lockstep).
    Look {
        now_ns: u64,
        look: Look,
    },
    /// A ground-truth state received from world-sim (boxed: 3.6 KiB).
    World(Box<WorldState>),
    /// An estimate vision-stub sent to one robot (boxed: 1.6 KiB).
    Estimate(Box<Estimate>),
    Status(AgentStatus),
    Control(Control),
    /// The run ended; nothing follows.
    End {
        now_ns: u64,
        end: RunEnd,
    },
}

/// What the launcher did or saw outside the samples, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Look {
    /// A look begins at `now_ns` (the clock the run's stamps use).
    Begin { now_ns: u64 },
    /// Fault number `fault` (in `faults.json`) was injected; `running[i]`: agent i's process
    /// was running and not stopped just after.
    FaultInjected {
        fault: usize,
        target: String,
        running: Vec<bool>,
    },
    /// The look ends; `running[i]`: agent i's process was running and not stopped.
    End { running: Vec<bool> },
}

/// How a run ended, as the launcher saw it: everything in the report the monitor cannot know.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RunEnd {
    pub outcome: Outcome,
    pub reason: String,
    pub run_id: String,
    pub mode: RunMode,
    pub wall_time_s: f64,
    pub processes: Vec<ProcessEntry>,
    pub leftover_shm: Vec<String>,
}
