//! `run.mcap`: every observation of the launcher (docs/architecture.md, section 6), as JSON
//! messages whose JSON schemas are derived from the recorded types themselves, so that
//! Foxglove and the other MCAP tools display them and `caging report` rebuilds the report from
//! the file.
//!
//! Channels (log time: the observation's own stamp, from the run's start; simulated time in
//! lockstep):
//! - `/world_state`: ground truth, every tick received;
//! - `/estimate/robot-<i>`, `/control/robot-<i>`, `/status/robot-<i>`;
//! - `/object_pose` (`foxglove.PoseInFrame`) and `/robot_poses` (`foxglove.PosesInFrame`) on
//!   the monitored ticks, in frame `world`;
//! - `/launcher/look`: when the launcher looked, what it injected, which agents ran;
//! - `/launcher/end`: how the run ended.
//!
//! Attachments: `scenario.toml` (the resolved scenario), `faults.json`, `world-sim.json` and
//! `agents/robot-<i>.json` (what the processes wrote at exit). Metadata `caging`: the run's
//! id, scenario and mode, and `epoch_ns`, the stamp that log time 0 stands for.

mod read;
mod schema;
mod write;

pub use read::{ChannelStats, Recording};
pub use write::Recorder;

const WORLD: &str = "/world_state";
const LOOK: &str = "/launcher/look";
const END: &str = "/launcher/end";
const OBJECT_POSE: &str = "/object_pose";
const ROBOT_POSES: &str = "/robot_poses";
const ESTIMATE_PREFIX: &str = "/estimate/";
const CONTROL_PREFIX: &str = "/control/";
const STATUS_PREFIX: &str = "/status/";
/// The metadata key of the stamp that log time 0 stands for.
const EPOCH_KEY: &str = "epoch_ns";

pub fn estimate_topic(i: usize) -> String {
    format!("{ESTIMATE_PREFIX}robot-{i}")
}
pub fn control_topic(i: usize) -> String {
    format!("{CONTROL_PREFIX}robot-{i}")
}
pub fn status_topic(i: usize) -> String {
    format!("{STATUS_PREFIX}robot-{i}")
}

#[cfg(test)]
mod tests;
