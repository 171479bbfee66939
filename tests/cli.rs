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
fn a_delta2_override_not_below_the_derived_delta1_is_refused() {
    // The shipped scenarios set no band: δ1 is derived (about −0.03 m for the default).
    refused(
        "deltas",
        "[controller]\n",
        "[controller]\ndelta2_m = -0.01\n",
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

#[test]
fn help_lists_the_exit_codes_and_what_ctrl_c_does() {
    let out = run_caging(&["--help"], Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(0));
    let help = String::from_utf8_lossy(&out.stdout);
    for code in ["0 ", "1 ", "2 ", "70 "] {
        assert!(
            help.lines().any(|l| l.trim_start().starts_with(code)),
            "exit code {code}missing from --help:\n{help}"
        );
    }
    assert!(help.contains("Ctrl-C / SIGTERM"), "{help}");
    assert!(help.contains("--log-level"), "{help}");
}

#[test]
fn clap_usage_errors_exit_2() {
    for args in [
        &["run", "--no-such-option"][..],
        &["no-such-command"],
        &["run", "--mode", "sometimes"],
        &["run", "--log-level", "caging=loud"],
    ] {
        let out = run_caging(args, Duration::from_secs(30));
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// The default scenario cut to `seconds` of simulated time, written under the test's folder.
fn short_default(dir: &std::path::Path, seconds: f64) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let text = std::fs::read_to_string(scenario("default.toml")).unwrap();
    let short = text.replace(
        "time_limit_s = 90.0",
        &format!("time_limit_s = {seconds:?}"),
    );
    assert_ne!(short, text, "default.toml sets time_limit_s = 90.0");
    let file = dir.join("short.toml");
    std::fs::write(&file, short).unwrap();
    file
}

/// `caging run --mode lockstep` of `file` into `run_dir`, with `extra` arguments.
fn lockstep_run(
    file: &std::path::Path,
    run_dir: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "run",
        file.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--out",
        run_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run_caging(&args, Duration::from_secs(120))
}

#[test]
fn children_log_at_the_level_asked_for_without_terminal_colours() {
    let dir = out_dir("log-level");
    let file = short_default(&dir, 1.0);
    let run_dir = dir.join("run");
    // The test harness sets RUST_LOG=warn: --log-level wins over it.
    let out = lockstep_run(&file, &run_dir, &["--quiet", "--log-level", "info"]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "a 1 s run times out: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let agent_log = std::fs::read_to_string(run_dir.join("logs/robot-0.log")).unwrap();
    assert!(
        agent_log.contains("INFO") && agent_log.contains("loop starting"),
        "robot-0 did not log at info: {agent_log}"
    );
    for entry in std::fs::read_dir(run_dir.join("logs")).unwrap() {
        let path = entry.unwrap().path();
        let log = std::fs::read(&path).unwrap();
        assert!(
            !log.contains(&0x1b),
            "{} holds terminal escape codes",
            path.display()
        );
    }
    assert_clean_run(&run_report(&run_dir));
}

#[test]
fn caging_report_prints_the_outcome_and_summary_as_caging_run_did() {
    let dir = out_dir("report-summary");
    let file = short_default(&dir, 1.0);
    let run_dir = dir.join("run");
    let run = lockstep_run(&file, &run_dir, &[]);
    assert_eq!(run.status.code(), Some(1));
    let rebuilt_dir = dir.join("rebuilt");
    let rebuilt = run_caging(
        &[
            "report",
            run_dir.to_str().unwrap(),
            "--out",
            rebuilt_dir.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(
        rebuilt.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&rebuilt.stderr)
    );
    let run_out = String::from_utf8_lossy(&run.stdout).replace(run_dir.to_str().unwrap(), "DIR");
    let rebuilt_out =
        String::from_utf8_lossy(&rebuilt.stdout).replace(rebuilt_dir.to_str().unwrap(), "DIR");
    assert!(
        run_out.starts_with("outcome: timeout (time limit 1 s reached, still progressing"),
        "{run_out}"
    );
    assert_eq!(run_out, rebuilt_out);
}

#[test]
fn caging_report_of_a_damaged_recording_exits_2() {
    let dir = out_dir("report-damaged");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("run.mcap"), b"not an mcap file").unwrap();
    let out = run_caging(&["report", dir.to_str().unwrap()], Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("not a readable caging recording"),
        "{stderr}"
    );
}

#[test]
fn a_run_folder_that_cannot_be_made_is_a_usage_error_and_nothing_starts() {
    let out = run_caging(
        &["run", "--out", "/proc/caging-cannot-write-here"],
        Duration::from_secs(30),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("cannot create the run folder /proc/caging-cannot-write-here"),
        "{stderr}"
    );
    assert!(!stderr.contains("started"), "{stderr}");
}

#[test]
fn an_output_folder_in_use_is_refused_for_run_soak_and_campaign() {
    let dir = out_dir("folder-in-use");
    let held = caging::outputs::FolderLock::acquire(&dir).unwrap();
    let folder = dir.to_str().unwrap();
    let pentagon = scenario("pentagon-5.toml");
    let holder = format!(
        "the output folder {folder} is in use by another caging command (pid {})",
        std::process::id()
    );
    for args in [
        vec!["run", "--mode", "lockstep", "--out", folder],
        vec![
            "soak",
            "--scenario",
            pentagon.to_str().unwrap(),
            "--trials",
            "1",
            "--mode",
            "lockstep",
            "--out",
            folder,
        ],
        vec!["campaign", "--random", "1", "--seed", "1", "--out", folder],
    ] {
        let out = run_caging(&args, Duration::from_secs(30));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(&holder), "{args:?}: {stderr}");
    }
    // Nothing was written beside the lock: the holder's files are as it left them.
    let entries: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(entries, [caging::outputs::LOCK_FILE], "{entries:?}");
    drop(held);
    std::fs::remove_dir_all(&dir).unwrap();
}
