//! A team that stops getting anywhere ends with outcome `stuck` and says where it stands,
//! instead of waiting for the time limit (docs/architecture.md, section 4.9, "Stuck").

mod common;

use std::path::Path;
use std::time::Duration;

use caging::campaign::{self, generate};
use caging::outcome::StuckWatch;
use caging::report::{Outcome, Report};
use common::*;

fn run_lockstep(scenario: &Path, out: &Path) -> (Report, std::process::Output) {
    let output = run_caging(
        &[
            "run",
            scenario.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(900),
    );
    (run_report(out), output)
}

#[test]
fn a_closed_team_pushing_its_object_into_a_wall_ends_stuck_well_before_its_time_limit() {
    let _group = one_group_at_a_time();
    let out = out_dir("stuck-walled");
    std::fs::create_dir_all(&out).unwrap();
    // The default scenario with a long wall across the way to the goal, 1 m out from the
    // object's start (the goal is 1.58 m away): the team closes, carries the object to the
    // wall and can go no further.
    let default = std::fs::read_to_string(scenario("default.toml")).unwrap();
    let walled = format!(
        "{}walls = [{{ from = [1.581, -1.581], to = [0.316, 2.214] }}]\n",
        default.replace("name = \"default\"", "name = \"default-walled\"")
    );
    assert!(walled.trim_end().ends_with(']') && default.contains("[world]"));
    let path = out.with_extension("toml");
    std::fs::write(&path, walled).unwrap();
    let (report, output) = run_lockstep(&path, &out);
    assert_eq!(report.outcome, Outcome::Stuck, "{}", report.reason);
    // One window: 2π · 0.544 m slot radius / k1 = 0.12 m/s.
    assert!(
        report
            .reason
            .contains("28.5 s (the time a robot takes once around the 0.54 m slot"),
        "{}",
        report.reason
    );
    assert!(report.closure.first_established_s.is_some());
    assert!(
        report.sim_time_s < 90.0 - 10.0,
        "ended at t={} s",
        report.sim_time_s
    );
    // The wall really is in the way: the object stopped short of the goal.
    let last = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let row: Vec<f64> = last
        .lines()
        .last()
        .unwrap()
        .split(',')
        .take(3)
        .map(|v| v.parse().unwrap())
        .collect();
    let to_goal = (row[1] - 1.5).hypot(row[2] - 0.5);
    assert!(to_goal > 0.5, "the object got to {to_goal} m of the goal");
    assert_eq!(report.closure.soundness_violations, 0);
    assert_eq!(output.status.code(), Some(1));
    assert_clean_run(&report);
}

#[test]
fn four_rectangles_resting_with_one_pair_short_of_the_claim_end_stuck_naming_the_pair() {
    let _group = one_group_at_a_time();
    let out = out_dir("stuck-rectangles");
    std::fs::create_dir_all(&out).unwrap();
    // Campaign seed 2032, trial 38: four rectangular differential-drive robots about a thin
    // 10-gon (aspect 5.2), bearings mode. The feasibility test (a necessary condition) admits
    // four, but the robots come to rest about the object with one pair short of overlapping
    // enough. (Seed 2029 trial 40, three rectangles, showed this until robots pressed from
    // behind kept pace in transport: it now reaches the goal, its cage open from 39.6 s.)
    let dist = generate::Distribution {
        robots: 3..=64,
        time_limit_s: None,
    };
    let (seed, trial) = (2032, 38);
    let draw = generate::draw(seed, trial, &dist).unwrap();
    assert_eq!(draw.params.robots, 4);
    let path = out.with_extension("toml");
    std::fs::write(&path, campaign::scenario_toml(&draw, trial, seed)).unwrap();
    let resolved = draw.scenario.resolve().unwrap();
    let window = StuckWatch::for_scenario(&resolved).window_s();
    let delta1 = resolved.controller_config().delta1;
    let (report, output) = run_lockstep(&path, &out);
    assert_eq!(report.outcome, Outcome::Stuck, "{}", report.reason);
    let expected = format!("stuck: no progress for {window:.1} s");
    assert!(report.reason.starts_with(&expected), "{}", report.reason);
    let threshold = format!("above the claim threshold delta1 = {delta1:.3} m");
    assert!(report.reason.contains(&threshold), "{}", report.reason);
    assert!(report.sim_time_s < draw.scenario.time_limit_s);
    assert_eq!(report.closure.soundness_violations, 0);
    assert_eq!(output.status.code(), Some(1));
    assert_clean_run(&report);
}
