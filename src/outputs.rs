//! What a run leaves in its folder besides the logs and the recording: report.json, trace.csv
//! and the plots (docs/architecture.md, section 6), and the summary printed at the end. `caging
//! run` and `caging report` both write and print them through here, and the lock that keeps
//! two commands out of one output folder.

use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use caging_runtime::ResolvedScenario;

use crate::report::{ClosureStats, Report, TraceRow, write_trace};

/// The lock file in an output folder (hidden: it is not one of the run's outputs).
pub const LOCK_FILE: &str = ".caging-lock";

/// An output folder held by one command (`caging run`, `soak`, `campaign`) for as long as
/// this value lives: an exclusive lock on its [`LOCK_FILE`], which the kernel also drops when
/// the process dies, so a crashed command leaves no stale lock. Two commands given the same
/// folder would otherwise overwrite each other's files (a soak clears each trial's folder
/// before it runs), and a trial would fail for no reason of its own.
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

/// Why an output folder cannot be held.
#[derive(Debug, thiserror::Error)]
pub enum FolderLockError {
    /// The folder or its lock file cannot be made.
    #[error("cannot create the output folder {path}")]
    Create {
        /// The folder.
        path: PathBuf,
        /// What the file system said.
        #[source]
        source: std::io::Error,
    },
    /// Another command holds the folder.
    #[error(
        "the output folder {path} is in use by another caging command{holder}: wait for it to \
         end, or give another --out"
    )]
    InUse {
        /// The folder.
        path: PathBuf,
        /// " (pid N)" when the holder wrote its pid, else empty.
        holder: String,
    },
}

impl FolderLock {
    /// Makes `folder` if it is missing and takes its lock without waiting; refuses when
    /// another process holds it, naming that process.
    pub fn acquire(folder: &Path) -> Result<Self, FolderLockError> {
        let create = |source| FolderLockError::Create {
            path: folder.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(folder).map_err(create)?;
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(folder.join(LOCK_FILE))
            .map_err(create)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut pid = String::new();
                let _ = file.read_to_string(&mut pid);
                let pid = pid.trim();
                return Err(FolderLockError::InUse {
                    path: folder.to_path_buf(),
                    holder: if pid.is_empty() {
                        String::new()
                    } else {
                        format!(" (pid {pid})")
                    },
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(create(e)),
        }
        // Who holds it, for the message a second command prints.
        let _ = file.set_len(0);
        let _ = file.rewind();
        let _ = write!(file, "{}", std::process::id());
        Ok(Self { _file: file })
    }
}

/// Writes report.json, trace.csv and the plots into `out`.
pub fn write_outputs(
    out: &Path,
    resolved: &ResolvedScenario,
    report: &Report,
    trace: &[TraceRow],
) -> anyhow::Result<()> {
    report.write(&out.join("report.json"))?;
    write_trace(&out.join("trace.csv"), resolved.robot_count(), trace)?;
    let object = resolved.object_polygon();
    if let Err(e) =
        crate::plots::trajectory_svg(&out.join("trajectory.svg"), resolved, &object, trace)
    {
        tracing::warn!("cannot draw trajectory.svg: {e}");
    }
    if let Err(e) = crate::plots::loops_svg(&out.join("loops.svg"), &report.agents) {
        tracing::warn!("cannot draw loops.svg: {e}");
    }
    Ok(())
}

/// The outcome and summary of a run, on stdout, and where its outputs are in `out`.
pub fn print_summary(report: &Report, out: &Path) {
    println!("outcome: {} ({})", report.outcome.as_str(), report.reason);
    if let Some(t) = report.time_to_goal_s {
        println!("time to goal: {t:.2} s");
    }
    println!(
        "closure: first at {}, claimed {:.1}% of ticks, truly caged {:.1}% ({:.1}% since first closure), {} soundness violations",
        report
            .closure
            .first_established_s
            .map_or("never".to_string(), |t| format!("{t:.2} s")),
        100.0 * report.closure.claimed_fraction,
        100.0 * report.closure.true_fraction,
        100.0 * report.closure.true_fraction_since_first,
        report.closure.soundness_violations
    );
    println!(
        "SE(2) (rotation free, {} slices of {:.1}°, margin {:.1} mm, every {}th monitored tick): caged {:.1}% of checked ticks ({:.1}% since first closure)",
        report.closure.se2_resolution.slices,
        report.closure.se2_resolution.slice_width_deg,
        1e3 * report.closure.se2_resolution.margin_m,
        report.closure.se2_resolution.every_monitored_ticks,
        100.0 * report.closure.se2_true_fraction,
        100.0 * report.closure.se2_true_fraction_since_first
    );
    println!("{}", se2_checks_line(&report.closure));
    let b = &report.assumption_breaches;
    println!(
        "assumption breaches: {} ticks with |ω| > object_omega_max_rps = {} rad/s (max |ω| {:.3} rad/s){}",
        b.ticks,
        b.omega_max_rps,
        b.max_abs_omega_rps,
        b.first_times_s
            .first()
            .map_or(String::new(), |t| format!(", first at {t:.3} s"))
    );
    for a in &report.agents {
        println!(
            "  {}: {} cycles, {} overruns, compute p99 {:.1} µs, wake-late p99 {:.1} µs (budget {} ms)",
            a.name, a.cycles, a.overruns, a.compute_us.p99, a.wake_late_us.p99, a.budget_ms
        );
    }
    println!(
        "latency truth→control p50 {:.0} µs, p99 {:.0} µs",
        report.latency.truth_to_control_us.p50, report.latency.truth_to_control_us.p99
    );
    println!("report: {}", out.join("report.json").display());
    println!("trace:  {}", out.join("trace.csv").display());
    println!(
        "plots:  {} and {}",
        out.join("trajectory.svg").display(),
        out.join("loops.svg").display()
    );
}

/// The SE(2) check's count line: ticks checked (since first closure), skipped by a realtime
/// run's worker, and escapes while the team claimed closure.
fn se2_checks_line(c: &ClosureStats) -> String {
    format!(
        "SE(2) checks: {} ticks ({} since first closure, {} skipped), {} escapes while claimed{}",
        c.se2_checked_ticks,
        c.se2_checked_ticks_since_first,
        c.se2_skipped_ticks,
        c.se2_escapes_while_claimed,
        c.se2_escape_times_s
            .first()
            .map_or(String::new(), |t| format!(", first at {t:.2} s"))
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_folder_is_refused_with_its_holder_and_free_again_once_dropped() {
        let folder = std::env::temp_dir().join(format!("caging-lock-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&folder);
        let held = FolderLock::acquire(&folder).unwrap();
        // A second open file description conflicts with the first even in one process.
        let refused = FolderLock::acquire(&folder).unwrap_err();
        let message = refused.to_string();
        assert!(
            message.contains("is in use by another caging command")
                && message.contains(&format!("(pid {})", std::process::id())),
            "{message}"
        );
        drop(held);
        let again = FolderLock::acquire(&folder);
        assert!(again.is_ok(), "{again:?}");
        drop(again);
        std::fs::remove_dir_all(&folder).unwrap();
    }

    #[test]
    fn the_se2_line_counts_checked_skipped_and_escaped_ticks() {
        let c = ClosureStats {
            se2_checked_ticks: 170,
            se2_checked_ticks_since_first: 140,
            se2_skipped_ticks: 3,
            se2_escapes_while_claimed: 12,
            se2_escape_times_s: vec![4.25, 4.35],
            ..ClosureStats::default()
        };
        assert_eq!(
            se2_checks_line(&c),
            "SE(2) checks: 170 ticks (140 since first closure, 3 skipped), 12 escapes while claimed, first at 4.25 s"
        );
        assert!(!se2_checks_line(&ClosureStats::default()).contains("first at"));
    }
}
