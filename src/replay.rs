//! `caging report`: a run's report, trace and plots rebuilt from its recording, by feeding
//! the recorded observations through the same [`Monitor`] a live run feeds
//! (docs/architecture.md, section 6).

use std::path::{Path, PathBuf};

use anyhow::Context;
use caging_runtime::stats::{AgentStats, WorldSimStats};
use caging_runtime::{ResolvedScenario, Scenario};
use serde::de::DeserializeOwned;

use crate::monitor::Monitor;
use crate::outputs::write_outputs;
use crate::recording::Recording;
use crate::report::Report;

/// Why `caging report` could not rebuild a run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording is missing, damaged, or not a caging run's.
    #[error("{path} is not a readable caging recording")]
    Unreadable {
        path: PathBuf,
        #[source]
        source: anyhow::Error,
    },
    /// The folder to write into cannot be made.
    #[error("cannot create {path}")]
    OutputFolder {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Building or writing the report failed.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

/// Rebuilds report.json, trace.csv and the plots of the run recorded in `recording_path`
/// into `out`.
pub fn report_from_recording(recording_path: &Path, out: &Path) -> Result<Report, ReplayError> {
    let unreadable = |source| ReplayError::Unreadable {
        path: recording_path.to_path_buf(),
        source,
    };
    let recording = Recording::read(recording_path).map_err(unreadable)?;
    let resolved = recorded_scenario(&recording).map_err(unreadable)?;
    let faults = recording.faults().map_err(unreadable)?;
    let end = recording
        .end()
        .cloned()
        .context("the run's end was not recorded (the launcher was killed?)")
        .map_err(unreadable)?;
    let mut monitor = Monitor::new(&resolved, &faults, end.mode);
    for observation in &recording.observations {
        monitor.observe(observation);
    }
    let n = resolved.robot_count();
    let agents: Vec<Option<AgentStats>> = (0..n)
        .map(|i| attachment(&recording, &format!("agents/robot-{i}.json")))
        .collect();
    let world_sim: Option<WorldSimStats> = attachment(&recording, "world-sim.json");
    let report = monitor.report(&resolved, &end, &agents, world_sim)?;
    std::fs::create_dir_all(out).map_err(|source| ReplayError::OutputFolder {
        path: out.to_path_buf(),
        source,
    })?;
    write_outputs(out, &resolved, &report, monitor.trace())?;
    Ok(report)
}

fn recorded_scenario(recording: &Recording) -> anyhow::Result<ResolvedScenario> {
    let toml = recording
        .attachments
        .get("scenario.toml")
        .context("no scenario.toml attachment (not a caging recording?)")?;
    let toml = String::from_utf8_lossy(toml);
    Scenario::from_toml(&toml, "the recording's scenario.toml")
        .and_then(|s| s.resolve())
        .context("its scenario")
}

/// A stats file attached to the recording, if it is there and reads as `T`.
fn attachment<T: DeserializeOwned>(recording: &Recording, name: &str) -> Option<T> {
    recording
        .attachment(name)
        .inspect_err(|e| tracing::warn!("the recording's {name} is unreadable: {e:#}"))
        .ok()
        .flatten()
}
