//! A team reduced below what can cage the object ends with outcome `infeasible` and says why,
//! instead of waiting for the time limit (docs/architecture.md, section 4.9).

mod common;

use std::time::Duration;

use caging::report::Outcome;
use caging_runtime::Scenario;
use common::*;

#[test]
fn the_rod_against_full_rotation_losing_one_robot_of_its_smallest_team_ends_infeasible() {
    let _group = one_group_at_a_time();
    let out = out_dir("infeasible-rod");
    let folder = out_dir("infeasible-rod-scenario");
    std::fs::create_dir_all(&folder).unwrap();
    // The smallest team the winding test admits, so one loss leaves too few.
    let text = std::fs::read_to_string(scenario("rod-full-rotation.toml")).unwrap();
    let shipped = Scenario::from_toml(&text, "rod-full-rotation.toml").unwrap();
    let min = shipped
        .resolve()
        .unwrap()
        .feasibility(shipped.robots.count)
        .min_robots
        .expect("a team of up to 64 discs cages the rod against full rotation");
    assert!(min > 3 && min < shipped.robots.count, "{min}");
    let text = text.replace(
        &format!("count = {}", shipped.robots.count),
        &format!("count = {min}"),
    );
    let path = folder.join("rod-smallest-team.toml");
    std::fs::write(&path, text).unwrap();
    let output = run_caging(
        &[
            "run",
            path.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--kill",
            "robot-0@2",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    let report = run_report(&out);
    assert_eq!(report.outcome, Outcome::Infeasible, "{}", report.reason);
    let told = format!("infeasible: {} robots of footprint disc", min - 1);
    assert!(report.reason.starts_with(&told), "{}", report.reason);
    assert!(
        report.reason.contains(&format!("at least {min} robots")),
        "{}",
        report.reason
    );
    assert!(
        report.sim_time_s < 10.0,
        "ended at t={} s, not soon after the kill",
        report.sim_time_s
    );
    // The progress names the reason as the loss happens.
    assert!(stderr.contains(&told), "{stderr}");
    assert_eq!(output.status.code(), Some(1));
    assert_clean_run(&report);
    let _ = std::fs::remove_dir_all(&folder);
}
