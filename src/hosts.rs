//! Robots on separate hosts (docs/architecture.md, section 1.1): the launcher of a host that is
//! not the run's main host. Which process runs where is [`crate::placement`]'s.
//!
//! One launcher runs per host, all given the same run id and the same placement. The host of
//! world-sim is the run's main host: its launcher monitors, records and reports as a
//! single-host launcher does. Every other host's launcher starts its own processes and its
//! bridge, and stops them when the main host ends the run (its bridge announces it), on
//! SIGTERM, or when they have all exited.
//!
//! The bridge is the separate executable `caging-bridge` beside `caging` (the only one that
//! links Zenoh): the children are started from `caging` itself, so `caging` must stay small.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::placement::HostRole;

/// Where a host that is not the main host writes what it ran.
pub fn host_summary_path(out: &Path, host: &str) -> PathBuf {
    out.join(format!("host-{host}.json"))
}

/// What a host that is not the main host ran, written at its end.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HostSummary {
    pub host: String,
    pub run_id: String,
    /// Why it stopped.
    pub reason: String,
    pub processes: Vec<crate::report::ProcessEntry>,
    /// Local processes that exited on their own, unsuccessfully, before the stop.
    pub failed: Vec<String>,
    /// Shared-memory files of the run left in this host's /dev/shm after cleanup.
    pub leftover_shm: Vec<String>,
}

/// Runs this host's part of a run whose main host is elsewhere; returns the exit code (0 when
/// nothing failed).
pub fn run_part(options: &crate::run::RunOptions, role: &HostRole) -> anyhow::Result<i32> {
    use caging_runtime::{RunNamespace, liveliness, shutdown};
    crate::run::preflight(options)?;
    let namespace = RunNamespace::new(&role.run_id)?;
    let _folder = crate::run::prepare_folder(&options.out, &options.resolved)?;
    let launcher = std::env::current_exe()?;
    let plan = crate::group::GroupPlan {
        launcher,
        out: &options.out,
        run_id: &role.run_id,
        robots: options.resolved.robot_count(),
        lockstep: false,
        step_deadline_ms: options.step_deadline_ms,
        gate_every: 1,
        log_filter: &options.log_filter,
        hosts: Some(role),
    };
    let mut supervisor = plan.start(&[])?;
    if !options.quiet {
        eprintln!(
            "caging: host {} of run {} started {} process(es) and its bridge",
            role.host,
            role.run_id,
            supervisor.children().len() - 1
        );
    }
    let mut failed = Vec::new();
    let reason = loop {
        std::thread::sleep(Duration::from_millis(10));
        for (name, status) in supervisor.reap_exited() {
            let _ = liveliness::clean_dead_nodes(&namespace);
            if !status.success() {
                tracing::warn!("{name} exited: {status}");
                failed.push(name);
            }
        }
        if shutdown::termination_requested() {
            break "terminated".to_string();
        }
        if supervisor.find("bridge").is_some_and(|c| !c.running()) {
            break "the bridge stopped (the main host ended the run)".to_string();
        }
        if supervisor.children().iter().all(|c| !c.running()) {
            break "every process exited".to_string();
        }
    };
    supervisor.stop_all(Duration::from_secs(3));
    let _ = liveliness::remove_run(&namespace);
    let summary = HostSummary {
        host: role.host.clone(),
        run_id: role.run_id.clone(),
        reason,
        processes: crate::run::process_entries(&supervisor),
        failed,
        leftover_shm: liveliness::shm_entries(&namespace)
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
    };
    std::fs::write(
        host_summary_path(&options.out, &role.host),
        serde_json::to_vec_pretty(&summary)?,
    )?;
    if !options.quiet {
        eprintln!("caging: host {} stopped: {}", role.host, summary.reason);
    }
    Ok(i32::from(
        !summary.failed.is_empty() || !summary.leftover_shm.is_empty(),
    ))
}
