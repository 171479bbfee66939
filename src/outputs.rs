//! What a run leaves in its folder besides the logs and the recording: report.json, trace.csv
//! and the plots (docs/architecture.md, section 6), and the summary printed at the end. `caging
//! run` and `caging report` both write and print them through here.

use std::path::Path;

use caging_runtime::ResolvedScenario;

use crate::report::{Report, TraceRow, write_trace};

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
