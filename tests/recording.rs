//! run.mcap: every run records what the launcher received, in a form MCAP tools open, and
//! `caging report` rebuilds the run's report, trace and plots from it.

mod common;

use std::path::Path;
use std::time::Duration;

use caging::observation::Observation;
use caging::recording::{Recording, control_topic, estimate_topic, status_topic};
use caging::report::{Outcome, Report};
use caging_runtime::stats::WorldSimStats;
use common::*;

fn typed_report(out: &Path) -> Report {
    let path = out.join("report.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).expect("report.json is a Report")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Where two JSON documents differ, one line per differing leaf, so a failure names the field.
fn json_differences(path: &str, a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .flat_map(|k| {
                    let null = Value::Null;
                    json_differences(
                        &format!("{path}.{k}"),
                        x.get(k).unwrap_or(&null),
                        y.get(k).unwrap_or(&null),
                    )
                })
                .collect()
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .flat_map(|(i, (p, q))| json_differences(&format!("{path}[{i}]"), p, q))
            .collect(),
        _ if a == b => Vec::new(),
        _ => vec![format!("{path}: {a} vs {b}")],
    }
}

/// `caging report` on the recording gives back the run's report.json and trace.csv exactly.
fn assert_report_rebuilds(out: &Path, recording_arg: &Path) {
    let rebuilt = out.join("rebuilt");
    let output = run_caging(
        &[
            "report",
            recording_arg.to_str().unwrap(),
            "--out",
            rebuilt.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let differences = json_differences(
        "",
        &json(&out.join("report.json")),
        &json(&rebuilt.join("report.json")),
    );
    assert!(
        differences.is_empty(),
        "the rebuilt report.json differs (run, rebuilt):\n{}",
        differences.join("\n")
    );
    assert!(
        std::fs::read(out.join("trace.csv")).unwrap()
            == std::fs::read(rebuilt.join("trace.csv")).unwrap(),
        "the rebuilt trace differs"
    );
    for plot in ["trajectory.svg", "loops.svg"] {
        assert!(rebuilt.join(plot).is_file(), "{plot} not drawn");
    }
}

/// The reference MCAP reader (Python `mcap`, with `mcap-protobuf-support` and `jsonschema`)
/// opens the file: every channel has a schema, and every message decodes with its channel's
/// (tests/mcap_reader.py). Without Python or those packages it skips, except under CI.
fn assert_the_reference_reader_opens(recording: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_reader.py");
    let probe = std::process::Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf, jsonschema"])
        .output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        let why = "python3 with the mcap, mcap-protobuf-support and jsonschema packages is missing";
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "{why}; .ci/run installs them"
        );
        eprintln!("skipping the reference MCAP reader check: {why}");
        return;
    }
    let output = std::process::Command::new("python3")
        .arg(&script)
        .arg(recording)
        .output()
        .expect("run tests/mcap_reader.py");
    assert!(
        output.status.success(),
        "the reference reader failed:\n{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("the reader's summary is JSON");
    assert!(summary["scene_updates"].as_u64().unwrap() > 0, "{summary}");
    assert!(summary["world_states"].as_u64().unwrap() > 0, "{summary}");
    assert!(summary["channels"].as_u64().unwrap() >= 8, "{summary}");
}

#[test]
fn a_lockstep_recording_holds_every_tick_and_rebuilds_the_report() {
    let _group = one_group_at_a_time();
    let out = out_dir("rec-lockstep");
    let output = run_caging(
        &[
            "run",
            "--quiet",
            "--mode",
            "lockstep",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    assert_clean(&read_report(&out));
    let report = typed_report(&out);
    assert_eq!(
        report.outcome,
        Outcome::GoalReached,
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let recording = Recording::read(&out.join("run.mcap")).expect("run.mcap readable");
    let n = report.agents.len();

    // The caging channels: protobuf, schemas derived from their types (the run's end: JSON).
    let mut topics = vec![
        ("/world_state".to_string(), "worldstate.WorldState"),
        ("/launcher/look".to_string(), "launcherlook.LauncherLook"),
    ];
    for i in 0..n {
        topics.extend([
            (estimate_topic(i), "estimate.Estimate"),
            (control_topic(i), "control.Control"),
            (status_topic(i), "agentstatus.AgentStatus"),
        ]);
    }
    // The Foxglove views: the SDK's own messages.
    topics.extend([
        ("/scene".to_string(), "foxglove.SceneUpdate"),
        ("/tf".to_string(), "foxglove.FrameTransforms"),
        ("/log".to_string(), "foxglove.Log"),
    ]);
    for (topic, schema) in &topics {
        let channel = recording
            .channels
            .get(topic)
            .unwrap_or_else(|| panic!("no messages on {topic}"));
        assert!(channel.messages > 0, "{topic}");
        assert!(channel.monotonic, "{topic}: log times go backwards");
        assert_eq!(
            (
                channel.schema_name.as_str(),
                channel.schema_encoding.as_str(),
                channel.message_encoding.as_str()
            ),
            (*schema, "protobuf", "protobuf"),
            "{topic}"
        );
    }
    let end = &recording.channels["/launcher/end"];
    assert_eq!(
        (end.schema_encoding.as_str(), end.message_encoding.as_str()),
        ("jsonschema", "json")
    );
    for key in ["run_id", "scenario", "seed", "mode", "start_time_utc"] {
        assert!(recording.metadata.contains_key(key), "no {key} metadata");
    }
    assert_eq!(recording.metadata["seed"], "1");
    assert_the_reference_reader_opens(&out.join("run.mcap"));

    // Lockstep loses nothing: every world tick from 0 up to the last one the launcher saw.
    let ticks: Vec<u64> = recording
        .observations
        .iter()
        .filter_map(|o| match o {
            Observation::World(w) => Some(w.tick),
            _ => None,
        })
        .collect();
    let last = *ticks.last().unwrap();
    assert_eq!(ticks, (0..=last).collect::<Vec<_>>(), "world ticks missing");
    let world_sim: WorldSimStats = recording
        .attachment("world-sim.json")
        .unwrap()
        .expect("world-sim.json attached");
    let world_ticks = world_sim.ticks;
    let every = report.closure.monitor_every_ticks;
    assert!(
        last <= world_ticks && world_ticks <= last + every,
        "recorded up to tick {last}, world-sim stepped {world_ticks}"
    );
    // One control and one status per agent cycle (the last cycle or two after the launcher's
    // final look go unrecorded).
    for (i, agent) in report.agents.iter().enumerate() {
        let cycles = agent.cycles;
        for topic in [control_topic(i), status_topic(i)] {
            let recorded = recording.channels[&topic].messages;
            assert!(
                recorded <= cycles && recorded + 3 >= cycles,
                "{topic}: {recorded} messages for {cycles} cycles"
            );
        }
    }
    assert_eq!(recording.channels["/launcher/end"].messages, 1);
    assert_report_rebuilds(&out, &out.join("run.mcap"));
}

#[test]
fn a_realtime_recording_rebuilds_the_report_from_the_run_folder() {
    let _group = one_group_at_a_time();
    let out = out_dir("rec-realtime");
    // Pentagon-5: four survivors can still cage the object, so the kill is detected and
    // recovered from (square-4's three survivors would end the run `infeasible` at once).
    let pentagon = scenario("pentagon-5.toml");
    let output = run_caging(
        &[
            "run",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
            pentagon.to_str().unwrap(),
            "--kill",
            "robot-1@9",
        ],
        Duration::from_secs(240),
    );
    assert_clean(&read_report(&out));
    let report = typed_report(&out);
    assert!(
        report.faults[0].detected_after_ms.is_some(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_report_rebuilds(&out, &out);
}

#[test]
fn report_refuses_what_is_not_a_recording() {
    let dir = out_dir("rec-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let bogus = dir.join("not.mcap");
    std::fs::write(&bogus, b"hello").unwrap();
    for target in [bogus.as_path(), dir.as_path(), &dir.join("missing.mcap")] {
        let output = run_caging(
            &["report", target.to_str().unwrap()],
            Duration::from_secs(30),
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{target:?}: {stderr}");
        assert!(stderr.contains("caging report:"), "{stderr}");
    }
    assert!(!dir.join("report.json").exists());
}
