//! Lockstep mode with the real processes: reproducible to the bit, never hung by a lost
//! agent. These runs do not depend on wall-clock timing, so they may share the machine and
//! run in parallel (no group lock).

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use caging::faults::FaultKind;
use caging::report::{Outcome, Report, RunMode};
use common::*;

/// Runs `caging run --mode lockstep` with `extra` arguments; returns the run folder.
fn lockstep_run(test: &str, extra: &[&str]) -> (PathBuf, Report, std::process::Output) {
    let out = out_dir(test);
    let out_arg = out.to_str().unwrap().to_string();
    let mut args = vec!["run", "--quiet", "--mode", "lockstep", "--out", &out_arg];
    args.extend_from_slice(extra);
    let output = run_caging(&args, Duration::from_secs(180));
    let report = run_report(&out);
    assert_eq!(report.mode, RunMode::Lockstep);
    assert_clean_run(&report);
    (out, report, output)
}

fn trace(out: &Path) -> Vec<u8> {
    std::fs::read(out.join("trace.csv")).expect("trace.csv written")
}

#[test]
fn the_same_seed_gives_a_bit_identical_trace_and_another_seed_does_not() {
    let (a, report_a, output) = lockstep_run("ls-seed-a", &["--seed", "11"]);
    assert_eq!(
        report_a.outcome,
        Outcome::GoalReached,
        "{}\n{}",
        report_a.reason,
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(report_a.closure.true_fraction_since_first, 1.0);
    let (b, report_b, _) = lockstep_run("ls-seed-b", &["--seed", "11"]);
    let (c, _, _) = lockstep_run("ls-seed-c", &["--seed", "12"]);
    let (trace_a, trace_b, trace_c) = (trace(&a), trace(&b), trace(&c));
    // A trace row every 10 ms of simulated time up to the goal.
    let rows = trace_a.iter().filter(|b| **b == b'\n').count();
    let goal_s = report_a.time_to_goal_s.unwrap();
    assert!(rows as f64 >= goal_s * 100.0, "{rows} rows for {goal_s} s");
    assert!(
        trace_a == trace_b,
        "same seed, different traces: {a:?} vs {b:?}"
    );
    assert_eq!(report_a.time_to_goal_s, report_b.time_to_goal_s);
    assert!(trace_a != trace_c, "seeds 11 and 12 gave the same trace");
}

#[test]
fn a_killed_agent_is_lost_on_its_deadline_and_the_run_completes_the_same_way_twice() {
    let pentagon = scenario("pentagon-5.toml");
    let args = [pentagon.to_str().unwrap(), "--chaos", "4:1"];
    let (a, report, output) = lockstep_run("ls-chaos-a", &args);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        report.outcome,
        Outcome::GoalReached,
        "{}\n{stderr}",
        report.reason
    );
    let faults = &report.faults;
    assert_eq!(faults.len(), 1, "{faults:?}");
    let fault = &faults[0];
    assert_eq!(fault.kind, FaultKind::Kill);
    let victim: usize = fault.target["robot-".len()..].parse().unwrap();
    // The loss reaches the neighbours through world-sim's lost mask within a few ticks of
    // simulated time.
    let detected = fault.detected_after_ms.expect("loss detected");
    assert!(detected <= 100.0, "detected after {detected} ms");
    let world_sim = report
        .world_sim
        .as_ref()
        .expect("world-sim wrote its stats");
    assert_eq!(world_sim.dead_robots, [victim]);
    let (b, _, _) = lockstep_run("ls-chaos-b", &args);
    assert!(
        trace(&a) == trace(&b),
        "chaos with one seed must replay exactly"
    );
}

#[test]
fn a_stalled_agent_misses_its_deadline_is_dropped_and_the_team_goes_on() {
    let pentagon = scenario("pentagon-5.toml");
    let (_, report, output) = lockstep_run(
        "ls-stall",
        &[
            pentagon.to_str().unwrap(),
            "--stall",
            "robot-1@8:2",
            "--step-deadline-ms",
            "300",
        ],
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        report.outcome,
        Outcome::GoalReached,
        "{}\n{stderr}",
        report.reason
    );
    let world_sim = report
        .world_sim
        .as_ref()
        .expect("world-sim wrote its stats");
    assert_eq!(world_sim.dead_robots, [1], "robot 1 is lost once stalled");
    assert!(report.faults[0].detected_after_ms.is_some());
}

#[test]
fn lockstep_refuses_agent_periods_that_are_not_whole_ticks() {
    let file = out_dir("ls-bad-period").with_extension("toml");
    let text = std::fs::read_to_string(scenario("default.toml")).unwrap();
    let text = text.replace("period_ms = 5.0", "period_ms = 2.5");
    assert!(
        text.contains("period_ms = 2.5"),
        "default.toml sets agents.period_ms"
    );
    std::fs::write(&file, text).unwrap();
    let out = out_dir("ls-bad-period-run");
    let output = run_caging(
        &[
            "run",
            "--mode",
            "lockstep",
            "--out",
            out.to_str().unwrap(),
            file.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("period_ms = 2.5") && stderr.contains("whole"),
        "{stderr}"
    );
    assert!(!out.join("report.json").exists(), "nothing may start");
}
