//! `caging campaign`: a tiny randomized campaign runs real lockstep groups, writes
//! campaign.json whose counts add up and a TOML per trial, and a trial's TOML reruns alone with
//! `caging run` to the same outcome.

mod common;

use std::path::Path;
use std::time::Duration;

use caging::campaign::CampaignSummary;
use common::*;

fn summary(dir: &Path) -> CampaignSummary {
    let text = std::fs::read_to_string(dir.join("campaign.json")).expect("campaign.json");
    serde_json::from_str(&text).expect("campaign.json parses")
}

#[test]
fn a_tiny_campaign_writes_counts_that_add_up_and_trials_that_rerun_alone() {
    let _group = one_group_at_a_time();
    let dir = out_dir("campaign-tiny");
    let out = run_caging(
        &[
            "campaign",
            "--random",
            "2",
            "--seed",
            "5",
            "--robots",
            "3..=4",
            "--time-limit",
            "40",
            "--require",
            "0",
            "--out",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(900),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "campaign failed: {stderr}");
    assert!(
        stderr.contains("campaign 2/2"),
        "progress on stderr: {stderr}"
    );
    let s = summary(&dir);
    assert_eq!((s.requested, s.completed), (2, 2));
    assert!(s.interrupted.is_empty());
    let failed: u64 = s.failures.values().map(|c| c.count).sum();
    assert_eq!(s.successes + failed, s.completed, "{:?}", s.failures);
    assert_eq!(
        s.trials.iter().filter(|t| t.success).count() as u64,
        s.successes
    );
    let binned: u64 = s.by_robots.iter().map(|b| b.trials).sum();
    assert_eq!(binned, s.completed);
    assert_eq!(
        s.by_noise.iter().map(|b| b.trials).sum::<u64>(),
        s.completed
    );
    assert_eq!(s.leftovers, 0);
    assert!(dir.join("success.svg").is_file() && dir.join("summary.txt").is_file());
    for t in &s.trials {
        assert!((3..=4).contains(&t.params.robots));
        let scenario = caging_runtime::Scenario::from_file(&dir.join(&t.scenario))
            .expect("the trial's TOML parses");
        scenario.resolve().expect("the trial's TOML resolves");
        assert_eq!(scenario.time_limit_s, 40.0);
        assert!(
            dir.join(&t.run_dir).join("report.json").is_file(),
            "{}",
            t.run_dir
        );
        assert_ne!(t.outcome, "no_report", "{}: {}", t.index, t.reason);
    }

    // The first trial alone, as its TOML's header says: the same outcome at the same time.
    let first = &s.trials[0];
    let rerun = dir.join("rerun");
    let out = run_caging(
        &[
            "run",
            dir.join(&first.scenario).to_str().unwrap(),
            "--mode",
            "lockstep",
            "--quiet",
            "--out",
            rerun.to_str().unwrap(),
        ],
        Duration::from_secs(400),
    );
    let report = run_report(&rerun);
    assert_eq!(report.outcome.as_str(), first.outcome);
    assert_eq!(Some(report.sim_time_s), first.sim_time_s);
    assert_eq!(out.status.success(), first.success);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_campaign_arguments_are_refused_with_the_rule_they_break() {
    let dir = out_dir("campaign-bad");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("something"), "").unwrap();
    let cases: [(&[&str], &str); 6] = [
        (&["--random", "0", "--seed", "1"], "--random"),
        (
            &[
                "--random",
                "2",
                "--seed",
                "1",
                "--scenarios-only",
                "--jobs",
                "2",
            ],
            "cannot be used with",
        ),
        (
            &["--random", "2", "--seed", "1", "--robots", "2..=5"],
            "3 <= MIN <= MAX <= 64",
        ),
        (&["--random", "2", "--seed", "1", "--jobs", "0"], "--jobs"),
        (
            &["--random", "2", "--seed", "1", "--require", "1.5"],
            "from 0 to 1",
        ),
        (
            &[
                "--random",
                "2",
                "--seed",
                "1",
                "--out",
                dir.to_str().unwrap(),
            ],
            "is not empty",
        ),
    ];
    for (args, needle) in cases {
        let out = run_caging(&[&["campaign"], args].concat(), Duration::from_secs(30));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scenarios_only_writes_every_trial_as_a_run_would_draw_it_and_starts_nothing() {
    let dir = out_dir("campaign-scenarios-only");
    let out = run_caging(
        &[
            "campaign",
            "--random",
            "4",
            "--seed",
            "11",
            "--robots",
            "3..=8",
            "--scenarios-only",
            "--out",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "campaign --scenarios-only failed: {stderr}"
    );
    assert!(stderr.contains("wrote 4 scenario(s)"), "{stderr}");
    let dist = caging::campaign::generate::Distribution {
        robots: 3..=8,
        time_limit_s: None,
    };
    for k in 0..4 {
        let path = dir.join("scenarios").join(format!("trial-{k:03}.toml"));
        let text = std::fs::read_to_string(&path).expect("every trial is written");
        let expected = caging::campaign::generate::draw(11, k, &dist).unwrap();
        let back = caging_runtime::Scenario::from_toml(&text, "test").unwrap();
        assert_eq!(back, expected.scenario, "trial {k}");
    }
    assert!(!dir.join("scenarios").join("trial-004.toml").exists());
    for ran in ["runs", "logs", "campaign.json"] {
        assert!(
            !dir.join(ran).exists(),
            "{ran} was made: nothing should run"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
