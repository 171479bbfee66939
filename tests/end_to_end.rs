//! The main job, end to end: `caging run` launches the real world-sim, vision-stub and agent
//! processes, and the team cages the object and carries it to the goal.

mod common;

use std::time::Duration;

use caging::report::{Outcome, RunMode};
use common::*;

/// Runs a scenario to its end and asserts the mission's promises. Lockstep runs hold the
/// group lock too: a lockstep group running flat out would starve a realtime one beside it.
fn reaches_goal_with_closure_held(scenario_file: Option<&str>, test: &str, mode: RunMode) {
    let _group = one_group_at_a_time();
    let out = out_dir(test);
    let out_arg = out.to_str().unwrap().to_string();
    let mode_arg = serde_json::to_value(mode)
        .unwrap()
        .as_str()
        .unwrap()
        .to_string();
    let mut args = vec!["run", "--quiet", "--mode", &mode_arg, "--out", &out_arg];
    let path;
    if let Some(name) = scenario_file {
        path = scenario(name);
        args.push(path.to_str().unwrap());
    }
    let output = run_caging(&args, Duration::from_secs(240));
    let report = run_report(&out);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        report.outcome,
        Outcome::GoalReached,
        "reason: {}\nstderr: {stderr}",
        report.reason
    );
    assert_eq!(output.status.code(), Some(0), "stderr: {stderr}");
    let closure = &report.closure;
    assert!(closure.first_established_s.is_some());
    assert_eq!(closure.soundness_violations, 0, "{closure:?}");
    assert_eq!(
        closure.true_fraction_since_first, 1.0,
        "the truth monitor found the object uncaged after first closure: {closure:?}"
    );
    assert!(report.time_to_goal_s.unwrap() > 0.0);
    for agent in &report.agents {
        assert!(agent.cycles > 100, "{agent:?}");
        assert_eq!(agent.source, "stats_file", "{agent:?}");
    }
    for file in ["trace.csv", "trajectory.svg", "loops.svg", "scenario.toml"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    assert_eq!(report.mode, mode);
    assert_clean_run(&report);
}

#[test]
fn the_default_scenario_reaches_the_goal_with_the_object_caged_throughout() {
    reaches_goal_with_closure_held(None, "default", RunMode::Realtime);
}

#[test]
fn the_default_scenario_reaches_the_goal_in_lockstep_too() {
    reaches_goal_with_closure_held(None, "default-lockstep", RunMode::Lockstep);
}

#[test]
fn the_square_scenario_reaches_the_goal() {
    reaches_goal_with_closure_held(Some("square-4.toml"), "square", RunMode::Lockstep);
}

#[test]
fn the_pentagon_scenario_reaches_the_goal() {
    reaches_goal_with_closure_held(Some("pentagon-5.toml"), "pentagon", RunMode::Lockstep);
}

#[test]
fn the_differential_drive_hexagon_reaches_the_goal() {
    reaches_goal_with_closure_held(
        Some("hexagon-8-diffdrive.toml"),
        "hexagon-diffdrive",
        RunMode::Lockstep,
    );
}

#[test]
fn sigterm_mid_run_stops_the_group_cleanly_and_reports_aborted() {
    let _group = one_group_at_a_time();
    let out = out_dir("sigterm");
    let run = Watched::spawn(&["run", "--out", out.to_str().unwrap()]);
    // Mid-run means: the launcher has printed a progress line (it does so once the world is
    // stepping and the agents report).
    run.wait_for("caging: t=", Duration::from_secs(60), |_| {});
    // SAFETY: kill with the PID of our own, unreaped child.
    unsafe { libc::kill(run.child.id() as i32, libc::SIGTERM) };
    let output = run.finish(Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(1));
    let report = run_report(&out);
    assert_eq!(report.outcome, Outcome::Aborted, "{}", report.reason);
    assert!(report.reason.contains("signal"));
    assert!(out.join("trace.csv").is_file());
    assert_clean_run(&report);
}
