//! `run.mcap`: every observation of the launcher (docs/architecture.md, section 6), written
//! through the Foxglove SDK, so that Foxglove and the other MCAP tools display it, the same
//! channels can be served live (`caging run --live`), and `caging report` rebuilds the report
//! from the file.
//!
//! The caging channels' types are in [`proto`]: they derive the SDK's `Encode`, so their
//! protobuf schemas come from the types, and read back with [`wire`].
//!
//! Log times are on the wall clock (ns since the Unix epoch): in realtime the wall time of the
//! message's own stamp, in lockstep the wall time the launcher observed it (the simulated time
//! is in the messages). Channels:
//! - `/world_state` (protobuf, `worldstate.WorldState`): ground truth, every tick received;
//! - `/estimate/robot-<i>`, `/control/robot-<i>`, `/status/robot-<i>` (protobuf; a status
//!   carries the agent's mode, its closure claim and its loop statistics);
//! - `/launcher/look` (protobuf): when the launcher looked, what it injected, which agents ran;
//! - `/launcher/end` (JSON, `caging.RunEnd`, once): how the run ended;
//! - `/scene` (`foxglove.SceneUpdate`, protobuf, 10 Hz of world time): the object and the
//!   robots (coloured by mode) locked to their frames, each robot's C-obstacle, the closure
//!   region, the goal;
//! - `/tf` (`foxglove.FrameTransforms`, protobuf, 50 Hz of world time): frames `object` and
//!   `robot-<i>` in `world`;
//! - `/log` (`foxglove.Log`, protobuf): the launcher's log lines, injected faults, mode
//!   changes, the end.
//!
//! Attachments: `scenario.toml` (the resolved scenario), `faults.json`, `world-sim.json` and
//! `agents/robot-<i>.json` (what the processes wrote at exit). Metadata `caging`: the run's
//! id, scenario, seed and mode, its start time (`start_time_utc`, `start_time_unix_ns`).

mod live;
mod proto;
mod read;
mod scene;
mod schema;
mod wire;
mod write;

pub use read::{ChannelStats, Recording};
pub use write::{Recorder, RecordingSetup};

const WORLD: &str = "/world_state";
const LOOK: &str = "/launcher/look";
const END: &str = "/launcher/end";
pub const SCENE: &str = "/scene";
pub const TF: &str = "/tf";
pub const LOG: &str = "/log";
const ESTIMATE_PREFIX: &str = "/estimate/";
const CONTROL_PREFIX: &str = "/control/";
const STATUS_PREFIX: &str = "/status/";
/// The name of the recording's metadata record.
pub const METADATA_NAME: &str = "caging";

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
