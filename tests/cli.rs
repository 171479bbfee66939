//! `caging check` and usage errors: bad input gets exit 2, a message naming the field, and
//! nothing started.

mod common;

use std::time::Duration;

use common::*;

fn check(path: &std::path::Path) -> std::process::Output {
    run_caging(&["check", path.to_str().unwrap()], Duration::from_secs(30))
}

#[test]
fn every_shipped_scenario_passes_check() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let out = check(&path);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stdout).contains("robot_footprint_vertices_m"));
        count += 1;
    }
    assert!(
        count >= 5,
        "expected at least five shipped scenarios, found {count}"
    );
}

/// Writes the default scenario with one substitution and expects `run` to refuse it.
fn refused(test: &str, find: &str, replace: &str, field: &str) {
    let default = std::fs::read_to_string(scenario("default.toml")).unwrap();
    assert!(
        default.contains(find),
        "{find:?} not in the default scenario"
    );
    let dir = out_dir(test);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    std::fs::write(&file, default.replacen(find, replace, 1)).unwrap();
    let run_dir = dir.join("run");
    let out = run_caging(
        &[
            "run",
            file.to_str().unwrap(),
            "--out",
            run_dir.to_str().unwrap(),
        ],
        Duration::from_secs(30),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{test}: {stderr}");
    assert!(
        stderr.contains(field),
        "{test}: message does not name {field}: {stderr}"
    );
    assert!(!run_dir.exists(), "{test}: a run was started");
    assert_eq!(check(&file).status.code(), Some(2));
}

#[test]
fn a_non_convex_object_is_refused() {
    refused(
        "nonconvex",
        "shape = { kind = \"regular\", sides = 3, circumradius_m = 0.3 }",
        "shape = { kind = \"polygon\", vertices = [[0, 0], [1, 0], [0.2, 0.2], [0, 1]] }",
        "object.shape",
    );
}

#[test]
fn two_robots_are_refused() {
    refused("two-robots", "count = 3", "count = 2", "robots.count");
}

#[test]
fn delta2_not_below_delta1_is_refused() {
    refused(
        "deltas",
        "delta2_m = -0.15",
        "delta2_m = -0.01",
        "controller.delta2_m",
    );
}

#[test]
fn a_budget_above_the_period_is_refused() {
    refused(
        "budget",
        "budget_ms = 1.0",
        "budget_ms = 6.0",
        "agents.budget_ms",
    );
}

#[test]
fn nan_is_refused() {
    refused("nan", "mass_kg = 1.0", "mass_kg = nan", "object.mass_kg");
}

#[test]
fn an_unknown_key_is_refused() {
    refused(
        "unknown-key",
        "[goal]",
        "[goal]\ncolour = \"red\"",
        "colour",
    );
}

#[test]
fn a_missing_file_is_refused() {
    let out = run_caging(
        &["run", "/nonexistent/scenario.toml"],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/scenario.toml"));
}

#[test]
fn bad_fault_options_are_usage_errors() {
    for args in [
        ["run", "--kill", "robot-9@1"],
        ["run", "--stall", "robot-0@1"],
        ["run", "--chaos", "1:3"],
    ] {
        let out = run_caging(&args, Duration::from_secs(30));
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
