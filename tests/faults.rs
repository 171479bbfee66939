//! Fault injection with real processes: kill, stall and corrupt agents while the object stays
//! caged; kill world-sim, vision-stub and the launcher itself.
//!
//! Detection bounds (≤ 100 ms) are asserted only in lockstep runs, where they are simulated
//! time and so the same on a loaded machine; the realtime runs assert that each fault is
//! detected and what the team does about it, and the realtime bounds are the soak's and the
//! benchmark's to measure (docs/architecture.md, section 5).

mod common;

use std::time::{Duration, Instant};

use caging::report::{FaultRecord, Outcome, Report};
use common::*;

/// Runs `scenario_file` with extra launcher arguments; returns (exit code, report).
fn run_with(test: &str, scenario_file: &str, extra: &[&str]) -> (Option<i32>, Report) {
    let out = out_dir(test);
    let path = scenario(scenario_file);
    let mut args = vec![
        "run",
        path.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let output = run_caging(&args, Duration::from_secs(300));
    assert!(
        out.join("report.json").is_file(),
        "{test}: no report (exit {:?}); stderr:\n{}",
        output.status.code(),
        String::from_utf8_lossy(&output.stderr)
    );
    let report = run_report(&out);
    eprintln!(
        "{test}: outcome {:?} ({}), faults {:?}",
        report.outcome, report.reason, report.faults
    );
    (output.status.code(), report)
}

fn detected_ms(f: &FaultRecord) -> f64 {
    f.detected_after_ms
        .unwrap_or_else(|| panic!("fault never detected: {f:?}"))
}

#[test]
fn killing_one_of_five_mid_transport_still_reaches_the_goal_caged_throughout() {
    let _group = one_group_at_a_time();
    let (code, report) = run_with(
        "kill-one-of-five",
        "pentagon-5.toml",
        &["--kill", "robot-2@12"],
    );
    assert_eq!(report.outcome, Outcome::GoalReached, "{}", report.reason);
    assert_eq!(code, Some(0));
    let f = &report.faults[0];
    detected_ms(f);
    assert!(f.recaged_after_s.is_some(), "{f:?}");
    assert!(f.caged_throughout, "{f:?}");
    assert_clean_run(&report);
}

#[test]
fn killing_two_of_six_in_lockstep_is_detected_within_100_ms_and_the_team_stays_caged() {
    let _group = one_group_at_a_time();
    let (_code, report) = run_with(
        "kill-two-of-six",
        "hexagon-6.toml",
        &[
            "--mode",
            "lockstep",
            "--kill",
            "robot-1@10",
            "--kill",
            "robot-4@16",
        ],
    );
    assert_eq!(report.outcome, Outcome::GoalReached, "{}", report.reason);
    for k in 0..2 {
        let f = &report.faults[k];
        assert!(detected_ms(f) <= 100.0, "{f:?}");
        assert!(f.recaged_after_s.is_some(), "never re-caged: {f:?}");
        assert!(f.caged_throughout, "{f:?}");
        let moved = f.object_moved_before_recaged_m.unwrap();
        assert!(
            moved < 0.1,
            "the object moved {moved} m before it was re-caged: {f:?}"
        );
    }
    assert_clean_run(&report);
}

/// world-sim or vision-stub killed: every agent reaches SafeStop, the run is aborted naming
/// the dead process, and nothing is left behind. (Realtime only: in lockstep nothing moves
/// without ticks.)
fn infrastructure_death(target: &str) {
    let _group = one_group_at_a_time();
    let kill = format!("{target}@6");
    let (code, report) = run_with(
        &format!("kill-{target}"),
        "default.toml",
        &["--kill", &kill],
    );
    assert_eq!(code, Some(1));
    assert_eq!(report.outcome, Outcome::Aborted);
    assert!(report.reason.contains(target), "{}", report.reason);
    detected_ms(&report.faults[0]);
    assert_clean_run(&report);
}

#[test]
fn killing_world_sim_sends_every_agent_to_safe_stop_and_aborts_the_run() {
    infrastructure_death("world-sim");
}

#[test]
fn killing_vision_stub_sends_every_agent_to_safe_stop_and_aborts_the_run() {
    infrastructure_death("vision-stub");
}

#[test]
fn a_stalled_agent_is_dropped_then_rejoins_and_the_run_reaches_the_goal() {
    let _group = one_group_at_a_time();
    let (code, report) = run_with("stall", "pentagon-5.toml", &["--stall", "robot-1@10:1.5"]);
    assert_eq!(report.outcome, Outcome::GoalReached, "{}", report.reason);
    assert_eq!(code, Some(0));
    let f = &report.faults[0];
    detected_ms(f);
    assert!(
        f.recaged_after_s.is_some_and(|t| t >= 1.5),
        "the stalled agent never rejoined: {f:?}"
    );
    assert!(report.agents[1].cycles > 0);
    assert_clean_run(&report);
}

#[test]
fn corrupted_estimates_are_rejected_the_agent_stops_safely_within_100_ms_and_then_resumes() {
    let _group = one_group_at_a_time();
    let (code, report) = run_with(
        "corrupt",
        "square-4.toml",
        &["--mode", "lockstep", "--corrupt", "robot-0@8:1"],
    );
    assert_eq!(report.outcome, Outcome::GoalReached, "{}", report.reason);
    assert_eq!(code, Some(0));
    let f = &report.faults[0];
    assert!(
        detected_ms(f) <= 100.0,
        "robot-0 kept acting on corrupt input: {f:?}"
    );
    assert!(report.agents[0].rejected_samples > 0);
    // world-sim validates every Control: none carried a NaN or absurd value.
    let world_sim = report
        .world_sim
        .as_ref()
        .expect("world-sim wrote its stats");
    assert_eq!(world_sim.rejected_total, 0, "{world_sim:?}");
    assert_clean_run(&report);
}

/// The PIDs of `parent`'s children, from /proc.
fn children_of(parent: u32) -> Vec<i64> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()) {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i64>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // Fields after the parenthesised command name: state, ppid, ...
        let after = stat.rsplit_once(')').map(|(_, rest)| rest).unwrap_or("");
        let ppid = after
            .split_whitespace()
            .nth(1)
            .and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn a_sigkilled_launcher_leaves_no_child_and_the_next_run_starts_clean() {
    let _group = one_group_at_a_time();
    let out = out_dir("kill-launcher");
    let run = Watched::spawn(&["run", "--out", out.to_str().unwrap()]);
    // The run id is in the start line; mid-run is the first progress line.
    let mut run_id = None;
    run.wait_for("caging: t=", Duration::from_secs(60), |line| {
        if let Some(rest) = line.strip_prefix("caging: run ") {
            run_id = rest.split_whitespace().next().map(str::to_string);
        }
    });
    let run_id = run_id.expect("the launcher printed its run id");
    let children = children_of(run.child.id());
    assert!(
        children.len() >= 5,
        "expected world-sim, vision-stub and 3 agents: {children:?}"
    );

    // SIGKILL: no cleanup in the launcher.
    // SAFETY: kill with the PID of our own, unreaped child.
    unsafe { libc::kill(run.child.id() as i32, libc::SIGKILL) };
    run.finish(Duration::from_secs(10));
    let deadline = Instant::now() + Duration::from_secs(10);
    while children.iter().any(|&pid| process_exists(pid)) {
        assert!(
            Instant::now() < deadline,
            "children outlived the launcher: {children:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    // The next run removes what the killed one left.
    let next = out_dir("after-kill-launcher");
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("short.toml");
    let short = std::fs::read_to_string(scenario("default.toml"))
        .unwrap()
        .replace("time_limit_s = 90.0", "time_limit_s = 2.0");
    std::fs::write(&dir, short).unwrap();
    let output = run_caging(
        &[
            "run",
            dir.to_str().unwrap(),
            "--quiet",
            "--out",
            next.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(output.status.code(), Some(1)); // timeout, by design
    assert!(
        shm_of_run(&run_id).is_empty(),
        "stale shm of {run_id}: {:?}",
        shm_of_run(&run_id)
    );
    assert!(
        !std::path::Path::new("/tmp/caging-iox2")
            .join(&run_id)
            .exists()
    );
    assert_clean_run(&run_report(&next));
}
