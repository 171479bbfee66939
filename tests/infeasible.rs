//! A team reduced below what can cage the object ends with outcome `infeasible` and says why,
//! instead of waiting for the time limit (docs/architecture.md, section 4.9).

mod common;

use std::time::Duration;

use caging::report::Outcome;
use common::*;

#[test]
fn square_four_with_one_robot_killed_early_ends_infeasible_not_timeout() {
    let _group = one_group_at_a_time();
    let out = out_dir("infeasible-square-3");
    let path = scenario("square-4.toml");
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
    assert!(
        report
            .reason
            .starts_with("infeasible: 3 robots of footprint disc"),
        "{}",
        report.reason
    );
    assert!(
        report.sim_time_s < 10.0,
        "ended at t={} s, not soon after the kill",
        report.sim_time_s
    );
    // The progress names the reason as the loss happens.
    assert!(stderr.contains("infeasible: 3 robots"), "{stderr}");
    assert_eq!(output.status.code(), Some(1));
    assert_clean_run(&report);
}
