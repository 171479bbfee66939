//! The process-group benchmarks (sense to actuate, agent loops), which run the real
//! `caging run`, and the controller's step cost.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context;
use caging_core::{
    ControlInput, Controller, ControllerConfig, ConvexPolygon, Kinematics, ObjectEstimate,
    RobotShape,
};
use caging_runtime::Scenario;
use caging_runtime::scenario::AgentTrigger;
use glam::DVec2;
use serde::Serialize;
use serde_json::Value;

/// The shipped scenarios for n = 3, 8 and 32, embedded so the bench runs from any directory.
const SCENARIOS: [(&str, &str); 3] = [
    ("default", include_str!("../../scenarios/default.toml")),
    (
        "hexagon-8-diffdrive",
        include_str!("../../scenarios/hexagon-8-diffdrive.toml"),
    ),
    ("large-32", include_str!("../../scenarios/large-32.toml")),
];

#[derive(Debug, Clone, Serialize)]
pub struct SenseResult {
    pub scenario: String,
    pub n: usize,
    /// `configured` (the shipped perception latency and camera rate) or `pipeline`
    /// (latency 0, camera rate = world rate: the transport and scheduling chain alone).
    pub variant: String,
    /// `agents.trigger`: `estimate` (event-driven) or `period`.
    pub trigger: String,
    /// `normal` or `fifo:<agents' priority>` (world-sim and vision-stub run above it).
    pub sched: String,
    /// Why the case did not run (SCHED_FIFO not permitted here).
    pub skipped: Option<String>,
    /// Worst agent's p99 of estimate publish → Control publish (µs), from its stats file.
    pub estimate_to_control_p99_us: Option<f64>,
    /// Worst agent's p99 of truth → Control publish less the modelled latency (µs): issue
    /// 18's truth → control figure (world-sim applies the command on its next tick).
    pub agent_pipeline_p99_us: Option<f64>,
    /// Each agent's figures, by robot index (the estimate → control queue shows here).
    pub per_agent: Vec<AgentSense>,
    /// Worst agent's p99 of its compute per cycle (µs).
    pub agent_compute_p99_us: Option<f64>,
    pub period_ms: f64,
    pub configured_latency_ms: f64,
    pub camera_rate_hz: f64,
    pub world_rate_hz: f64,
    /// The launcher's truth → Control figures: now − truth stamp when the *launcher* reads a
    /// Control. It reads only when world-sim wakes it (every `launcher_wake_every` ticks), so
    /// these include up to one launcher wake period of its own observation grid on top of
    /// the pipeline: an upper bound, not the pipeline's latency.
    pub samples: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub p99_minus_latency_us: f64,
    /// Goal: p99 within one agent period plus 200 µs (after the configured latency).
    pub goal_us: f64,
    /// Issue 18's goal for `estimate_to_control_p99_us` at n = 8 with event-driven agents:
    /// 100 µs plus the worst agent's compute p99.
    pub estimate_to_control_goal_us: Option<f64>,
    /// Issue 18's goal for `agent_pipeline_p99_us` at n = 8 with event-driven agents: one
    /// world tick (world-sim takes the command on its next tick) plus 200 µs.
    pub truth_to_control_goal_us: f64,
    pub run_dir: String,
    pub outcome: String,
    pub error: Option<String>,
}

/// One agent's p99s (µs) in a sense run, from its stats file.
#[derive(Debug, Clone, Default, Serialize)]
pub struct AgentSense {
    pub robot: usize,
    pub estimate_to_control_p99_us: Option<f64>,
    /// The parts of `estimate_to_control_p99_us` (each its own p99, so they need not add up).
    pub estimate_to_wake_p99_us: Option<f64>,
    pub wake_to_received_p99_us: Option<f64>,
    pub received_to_control_p99_us: Option<f64>,
    pub compute_p99_us: Option<f64>,
    pub pipeline_p99_us: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LoopResult {
    pub n: usize,
    /// `normal` or `fifo:<priority>`.
    pub sched: String,
    /// Simulated seconds the run lasted (it stops early at the goal).
    pub duration_s: f64,
    pub cycles: u64,
    pub overruns: u64,
    /// Worst agent's percentiles (µs).
    pub wake_late_p99_us: f64,
    pub wake_late_max_us: f64,
    pub compute_p99_us: f64,
    pub compute_max_us: f64,
    /// Per-agent (p99, max) wake lateness, for the plot.
    pub per_agent_wake_late_us: Vec<[f64; 2]>,
    pub run_dir: String,
    pub outcome: String,
    pub error: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ControlStepResult {
    pub m: usize,
    pub n: usize,
    pub median_ns: f64,
}

/// Runs `caging run` (this binary) on `scenario` and returns its report.json.
fn run_scenario(scenario: &Scenario, dir: &Path) -> anyhow::Result<Value> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let file = dir.join("bench-scenario.toml");
    std::fs::write(&file, scenario.to_toml())
        .with_context(|| format!("cannot write {}", file.display()))?;
    let exe = std::env::current_exe().context("cannot find the launcher's own executable")?;
    // A subprocess rather than caging::run::run: the run's signal handling, children and
    // cleanup stay exactly as a user gets them, and a crash there cannot take the bench down.
    let status = Command::new(exe)
        .arg("run")
        .arg(&file)
        .arg("--out")
        .arg(dir)
        .arg("--quiet")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .status()
        .context("cannot start caging run")?;
    let report = dir.join("report.json");
    let text = std::fs::read_to_string(&report).with_context(|| {
        format!(
            "caging run exited with {status} and wrote no {}",
            report.display()
        )
    })?;
    serde_json::from_str(&text).with_context(|| format!("cannot parse {}", report.display()))
}

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut v = v;
    for p in path {
        v = &v[*p];
    }
    v.as_f64().unwrap_or(0.0)
}

fn base(index: usize, time_limit_s: f64) -> anyhow::Result<Scenario> {
    let (name, text) = SCENARIOS[index];
    let mut s = Scenario::from_toml(text, name).with_context(|| format!("scenario {name}"))?;
    s.time_limit_s = time_limit_s;
    Ok(s)
}

/// Why a run's agents did not produce what was asked, from the report and the agents' logs.
fn run_error(report: &Value, dir: &Path) -> Option<String> {
    let outcome = report["outcome"].as_str().unwrap_or("");
    if outcome == "timeout" || outcome == "goal_reached" {
        return None;
    }
    let mut msg = format!(
        "{outcome}: {}",
        report["reason"].as_str().unwrap_or("no reason given")
    );
    // The first error line any agent logged (e.g. SCHED_FIFO refused).
    if let Ok(entries) = std::fs::read_dir(dir.join("logs")) {
        for e in entries.flatten() {
            if let Ok(text) = std::fs::read_to_string(e.path())
                && let Some(line) = text
                    .lines()
                    .find(|l| l.contains("ERROR") || l.contains("error"))
            {
                msg.push_str(&format!(" | {}: {line}", e.file_name().to_string_lossy()));
                break;
            }
        }
    }
    Some(msg)
}

/// Truth published by world-sim → estimate → the agent's control received by world-sim.
pub fn sense_to_actuate(quick: bool, out: &Path) -> anyhow::Result<Vec<SenseResult>> {
    let secs = if quick { 4.0 } else { 15.0 };
    let mut results = Vec::new();
    for index in 0..SCENARIOS.len() {
        for (variant, trigger) in [
            ("configured", AgentTrigger::Estimate),
            ("configured", AgentTrigger::Period),
            ("pipeline", AgentTrigger::Estimate),
            ("pipeline", AgentTrigger::Period),
        ] {
            results.push(sense_case(index, variant, trigger, None, secs, out)?);
        }
    }
    Ok(results)
}

/// The agents' SCHED_FIFO priority in the FIFO variant of `sense8` (world-sim and vision-stub
/// run above it).
const SENSE_FIFO_PRIORITY: i32 = 20;

/// The n = 8 figures of issue 18 alone (`--sections sense8`): hexagon-8-diffdrive with
/// event-driven agents, at the shipped perception model and with it removed, the latter again
/// with the pipeline at SCHED_FIFO (when this machine permits it), and the periodic agents
/// beside them. Longer runs than `sense` at one team size, so the p99s rest on more samples
/// and the section still ends in a couple of minutes.
pub fn sense_n8(quick: bool, out: &Path) -> anyhow::Result<Vec<SenseResult>> {
    let secs = if quick { 8.0 } else { 20.0 };
    let index = SCENARIOS
        .iter()
        .position(|(name, _)| *name == "hexagon-8-diffdrive")
        .expect("hexagon-8-diffdrive is embedded");
    let out = out.join("sense8");
    let mut results = Vec::new();
    for (variant, trigger, fifo) in [
        ("configured", AgentTrigger::Estimate, None),
        ("pipeline", AgentTrigger::Estimate, None),
        (
            "pipeline",
            AgentTrigger::Estimate,
            Some(SENSE_FIFO_PRIORITY),
        ),
        ("configured", AgentTrigger::Period, None),
    ] {
        results.push(sense_case(index, variant, trigger, fifo, secs, &out)?);
    }
    Ok(results)
}

/// Why a SCHED_FIFO request at `priority` would be refused here, if it would: neither
/// CAP_SYS_NICE nor an rtprio limit that high. (A refused request still runs, on the normal
/// scheduler, so it is checked up front and again in the run's logs.)
fn fifo_refusal(priority: i32) -> Option<String> {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let limits = std::fs::read_to_string("/proc/self/limits").unwrap_or_default();
    fifo_refusal_from(&status, &limits, priority)
}

/// [`fifo_refusal`] from the texts of /proc/self/status and /proc/self/limits.
fn fifo_refusal_from(status: &str, limits: &str, priority: i32) -> Option<String> {
    const CAP_SYS_NICE: u32 = 23;
    let cap_sys_nice = status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps & (1 << CAP_SYS_NICE) != 0);
    let rtprio = limits
        .lines()
        .find(|l| l.starts_with("Max realtime priority"))
        .and_then(|l| l.split_whitespace().nth(3))
        .map(|soft| match soft {
            "unlimited" => i64::MAX,
            v => v.parse().unwrap_or(0),
        })
        .unwrap_or(0);
    (!cap_sys_nice && rtprio < i64::from(priority)).then(|| {
        format!(
            "SCHED_FIFO {priority} not permitted: no CAP_SYS_NICE and the rtprio limit is {rtprio}"
        )
    })
}

/// The first line of a run's logs saying a SCHED_FIFO request was refused.
fn fifo_refused_in_logs(dir: &Path) -> Option<String> {
    let entries = std::fs::read_dir(dir.join("logs")).ok()?;
    entries.flatten().find_map(|e| {
        let text = std::fs::read_to_string(e.path()).ok()?;
        text.lines()
            .find(|l| l.contains("the loop runs on the normal scheduler"))
            .map(|l| format!("{}: {l}", e.file_name().to_string_lossy()))
    })
}

/// One sense-to-actuate run: `variant` is `configured` or `pipeline` (no modelled camera
/// delay, a frame every physics tick); `fifo` runs the agents at that SCHED_FIFO priority.
fn sense_case(
    index: usize,
    variant: &str,
    trigger: AgentTrigger,
    fifo: Option<i32>,
    secs: f64,
    out: &Path,
) -> anyhow::Result<SenseResult> {
    let mut s = base(index, secs)?;
    s.agents.trigger = trigger;
    s.agents.fifo_priority = fifo;
    let trigger_name = trigger_name(trigger);
    let sched = fifo.map_or("normal".to_string(), |p| format!("fifo:{p}"));
    if variant == "pipeline" {
        // No modelled camera delay, a frame every physics tick: what is left is the chain of
        // processes and their wake-ups.
        s.perception.latency_ms = 0.0;
        s.perception.rate_hz = s.world.rate_hz;
    }
    let resolved = s.resolve().context("resolving the bench scenario")?;
    let n = resolved.robot_count();
    let latency_ms = resolved.latency_ticks as f64 * 1e3 / s.world.rate_hz;
    let period_ms = resolved
        .agent_timing
        .iter()
        .map(|t| t.period_ms)
        .fold(0.0, f64::max);
    let world_tick_us = 1e6 / s.world.rate_hz;
    let dir = out.join(format!(
        "sense-{}-{variant}-{trigger_name}-{}",
        s.name,
        sched.replace(':', "")
    ));
    let mut r = SenseResult {
        scenario: s.name.clone(),
        n,
        variant: variant.into(),
        trigger: trigger_name.into(),
        sched,
        skipped: fifo.and_then(fifo_refusal),
        estimate_to_control_p99_us: None,
        agent_pipeline_p99_us: None,
        per_agent: Vec::new(),
        agent_compute_p99_us: None,
        period_ms,
        configured_latency_ms: latency_ms,
        camera_rate_hz: s.perception.rate_hz,
        world_rate_hz: s.world.rate_hz,
        samples: 0,
        p50_us: 0.0,
        p99_us: 0.0,
        max_us: 0.0,
        p99_minus_latency_us: 0.0,
        goal_us: period_ms * 1e3 + 200.0,
        estimate_to_control_goal_us: None,
        truth_to_control_goal_us: world_tick_us + 200.0,
        run_dir: dir.display().to_string(),
        outcome: String::new(),
        error: None,
    };
    if let Some(why) = &r.skipped {
        eprintln!(
            "  sense n = {n} {variant} trigger {trigger_name} {}: skipped, {why}",
            r.sched
        );
        return Ok(r);
    }
    eprintln!(
        "  sense n = {n} {variant} trigger {trigger_name} {} ({secs} s)",
        r.sched
    );
    match run_scenario(&s, &dir) {
        Ok(report) => {
            let lat = &report["latency"];
            r.samples = lat["samples"].as_u64().unwrap_or(0);
            r.p50_us = f(lat, &["truth_to_control_us", "p50"]);
            r.p99_us = f(lat, &["truth_to_control_us", "p99"]);
            r.max_us = f(lat, &["truth_to_control_us", "max"]);
            r.p99_minus_latency_us = r.p99_us - latency_ms * 1e3;
            r.outcome = report["outcome"].as_str().unwrap_or("").into();
            r.error = run_error(&report, &dir);
            if fifo.is_some()
                && let Some(line) = fifo_refused_in_logs(&dir)
            {
                // The run happened, but not at SCHED_FIFO: its figures are not this variant's.
                r.skipped = Some(format!("SCHED_FIFO refused at run time ({line})"));
            }
            let agents = agent_stats(&dir, n);
            r.estimate_to_control_p99_us = worst(&agents, &["estimate_to_control_us"]);
            r.agent_pipeline_p99_us = worst(&agents, &["pipeline_us"]);
            r.agent_compute_p99_us = worst(&agents, &["loop_summary", "compute_us"]);
            r.estimate_to_control_goal_us = r.agent_compute_p99_us.map(|c| c + 100.0);
            r.per_agent = agents.iter().map(agent_sense).collect();
        }
        Err(e) => r.error = Some(format!("{e:#}")),
    }
    Ok(r)
}

/// An agent's p99s from its stats file.
fn agent_sense(stats: &Value) -> AgentSense {
    let p99 = |path: &[&str]| path.iter().fold(stats, |v, p| &v[*p])["p99"].as_f64();
    AgentSense {
        robot: stats["name"]
            .as_str()
            .and_then(|n| n.strip_prefix("robot-"))
            .and_then(|i| i.parse().ok())
            .unwrap_or(usize::MAX),
        estimate_to_control_p99_us: p99(&["estimate_to_control_us"]),
        estimate_to_wake_p99_us: p99(&["estimate_to_wake_us"]),
        wake_to_received_p99_us: p99(&["wake_to_received_us"]),
        received_to_control_p99_us: p99(&["received_to_control_us"]),
        compute_p99_us: p99(&["loop_summary", "compute_us"]),
        pipeline_p99_us: p99(&["pipeline_us"]),
    }
}

fn trigger_name(trigger: AgentTrigger) -> &'static str {
    match trigger {
        AgentTrigger::Estimate => "estimate",
        AgentTrigger::Period => "period",
    }
}

/// The agents' stats files of a run (those that wrote one).
fn agent_stats(dir: &Path, n: usize) -> Vec<Value> {
    (0..n)
        .filter_map(|i| {
            let text = std::fs::read_to_string(dir.join(format!("agents/robot-{i}.json"))).ok()?;
            serde_json::from_str(&text).ok()
        })
        .collect()
}

/// The largest p99 of the percentiles at `path` over the agents that recorded them.
fn worst(agents: &[Value], path: &[&str]) -> Option<f64> {
    agents
        .iter()
        .filter_map(|a| {
            let field = path.iter().fold(a, |v, p| &v[*p]);
            field["p99"].as_f64()
        })
        .reduce(f64::max)
}

/// The whole group's CPU in realtime, one run per team size.
#[derive(Debug, Clone, Serialize)]
pub struct GroupResult {
    pub scenario: String,
    pub n: usize,
    pub trigger: String,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub time_to_goal_s: Option<f64>,
    /// Every process's user + system CPU (s), the launcher included.
    pub group_cpu_s: f64,
    /// `group_cpu_s` per simulated second: the cores the group kept busy on average.
    pub cores: f64,
    /// The largest consumers, process name and CPU seconds, largest first.
    pub top: Vec<(String, f64)>,
    /// Worst agent's wake-lateness p99 (µs).
    pub wake_late_p99_us: f64,
    pub run_dir: String,
    pub outcome: String,
    pub error: Option<String>,
}

/// The 64-robot scenario, embedded like the others; only the group section runs it.
const LARGE_64: &str = include_str!("../../scenarios/large-64.toml");

/// CPU per simulated second of the whole group at n = 3, 8, 32 and 64, realtime, for both agent
/// triggers at n = 32.
pub fn whole_group(quick: bool, out: &Path) -> anyhow::Result<Vec<GroupResult>> {
    let mut cases: Vec<(Scenario, AgentTrigger)> = Vec::new();
    for (name, text) in SCENARIOS {
        // The scenario's own time limit: the run should end at the goal, not before.
        let s = Scenario::from_toml(text, name).with_context(|| format!("scenario {name}"))?;
        cases.push((s.clone(), AgentTrigger::Estimate));
        if s.robots.count >= 32 {
            cases.push((s, AgentTrigger::Period));
        }
    }
    cases.push((
        Scenario::from_toml(LARGE_64, "large-64").context("scenario large-64")?,
        AgentTrigger::Estimate,
    ));
    let mut results = Vec::new();
    for (mut s, trigger) in cases {
        if quick {
            s.time_limit_s = s.time_limit_s.min(6.0);
        }
        s.agents.trigger = trigger;
        let trigger_name = trigger_name(trigger);
        let n = s.robots.count;
        let dir = out.join(format!("group-{}-{trigger_name}", s.name));
        eprintln!(
            "  group n = {n} trigger {trigger_name} (up to {} s)",
            s.time_limit_s
        );
        let mut r = GroupResult {
            scenario: s.name.clone(),
            n,
            trigger: trigger_name.into(),
            sim_time_s: 0.0,
            wall_time_s: 0.0,
            time_to_goal_s: None,
            group_cpu_s: 0.0,
            cores: 0.0,
            top: Vec::new(),
            wake_late_p99_us: 0.0,
            run_dir: dir.display().to_string(),
            outcome: String::new(),
            error: None,
        };
        match run_scenario(&s, &dir) {
            Ok(report) => {
                r.sim_time_s = f(&report, &["sim_time_s"]);
                r.wall_time_s = f(&report, &["wall_time_s"]);
                r.time_to_goal_s = report["time_to_goal_s"].as_f64();
                // The run's CPU table, beside its report.
                let cpu: Value = std::fs::read_to_string(dir.join("cpu.json"))
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok())
                    .unwrap_or(Value::Null);
                r.group_cpu_s = f(&cpu, &["group_total_s"]);
                r.cores = cpu["group_per_sim_s"].as_f64().unwrap_or(0.0);
                let mut top: Vec<(String, f64)> = cpu["processes"]
                    .as_array()
                    .map(|ps| {
                        ps.iter()
                            .map(|p| {
                                let name = p["name"].as_str().unwrap_or("?").to_string();
                                (name, f(p, &["user_s"]) + f(p, &["system_s"]))
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                top.sort_by(|a, b| b.1.total_cmp(&a.1));
                top.truncate(5);
                r.top = top;
                r.wake_late_p99_us = agent_stats(&dir, n)
                    .iter()
                    .map(|a| f(a, &["loop_summary", "wake_late_us", "p99"]))
                    .fold(0.0, f64::max);
                r.outcome = report["outcome"].as_str().unwrap_or("").into();
                r.error = run_error(&report, &dir);
            }
            Err(e) => r.error = Some(format!("{e:#}")),
        }
        results.push(r);
    }
    Ok(results)
}

/// 1 kHz agent loops with a 200 µs budget, with and without SCHED_FIFO.
pub fn agent_loops(quick: bool, out: &Path) -> anyhow::Result<Vec<LoopResult>> {
    const FIFO_PRIORITY: i32 = 50;
    let mut results = Vec::new();
    for index in 0..SCENARIOS.len() {
        for fifo in [None, Some(FIFO_PRIORITY)] {
            let mut s = base(index, 0.0)?;
            let n = s.robots.count as usize;
            // The goal is stated for n = 8 under SCHED_FIFO over 60 s.
            s.time_limit_s = match (quick, n, fifo) {
                (true, _, _) => 4.0,
                (false, 8, Some(_)) => 60.0,
                (false, _, _) => 20.0,
            };
            s.agents.period_ms = 1.0;
            s.agents.budget_ms = 0.2;
            s.agents.fifo_priority = fifo;
            s.agents.overrides.clear();
            let sched = fifo.map_or("normal".to_string(), |p| format!("fifo:{p}"));
            let dir = out.join(format!("loops-{}-{}", s.name, sched.replace(':', "")));
            eprintln!("  loops n = {n} {sched} ({} s)", s.time_limit_s);
            let mut r = LoopResult {
                n,
                sched,
                duration_s: s.time_limit_s,
                cycles: 0,
                overruns: 0,
                wake_late_p99_us: 0.0,
                wake_late_max_us: 0.0,
                compute_p99_us: 0.0,
                compute_max_us: 0.0,
                per_agent_wake_late_us: Vec::new(),
                run_dir: dir.display().to_string(),
                outcome: String::new(),
                error: None,
            };
            match run_scenario(&s, &dir) {
                Ok(report) => {
                    let agents = report["agents"].as_array().cloned().unwrap_or_default();
                    for a in &agents {
                        r.cycles += a["cycles"].as_u64().unwrap_or(0);
                        r.overruns += a["overruns"].as_u64().unwrap_or(0);
                        let late = [
                            f(a, &["wake_late_us", "p99"]),
                            f(a, &["wake_late_us", "max"]),
                        ];
                        r.wake_late_p99_us = r.wake_late_p99_us.max(late[0]);
                        r.wake_late_max_us = r.wake_late_max_us.max(late[1]);
                        r.compute_p99_us = r.compute_p99_us.max(f(a, &["compute_us", "p99"]));
                        r.compute_max_us = r.compute_max_us.max(f(a, &["compute_us", "max"]));
                        r.per_agent_wake_late_us.push(late);
                    }
                    r.outcome = report["outcome"].as_str().unwrap_or("").into();
                    // A run ends early when the goal is reached: report what actually ran.
                    r.duration_s = f(&report, &["sim_time_s"]);
                    r.error = run_error(&report, &dir);
                    if r.error.is_none() && agents.len() < n {
                        r.error = Some(format!("only {} of {n} agents reported", agents.len()));
                    }
                }
                Err(e) => r.error = Some(format!("{e:#}")),
            }
            results.push(r);
        }
    }
    Ok(results)
}

/// The same input as caging-core's criterion bench: n robots evenly on the slot circle.
fn input_for(n: usize, radius: f64) -> ControlInput {
    let object = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.2,
        delta: 0.05,
    };
    ControlInput::evenly_spaced(n, radius, object)
}

/// Median per-step time over batches (the median resists the noise of a shared machine).
fn time_step(m: usize, n: usize, batches: usize) -> f64 {
    const BATCH: u32 = 2_000;
    let object = ConvexPolygon::regular(m, 0.5).expect("a regular polygon");
    let mut ctl = Controller::new(
        ControllerConfig::default(),
        &object,
        RobotShape::Disc { radius: 0.05 },
        Kinematics::Holonomic,
    )
    .expect("a valid controller");
    let input = input_for(n, ctl.slot_radius(n));
    for _ in 0..BATCH {
        std::hint::black_box(ctl.step(std::hint::black_box(&input)));
    }
    let mut per_step: Vec<f64> = (0..batches)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..BATCH {
                std::hint::black_box(ctl.step(std::hint::black_box(&input)));
            }
            t.elapsed().as_nanos() as f64 / BATCH as f64
        })
        .collect();
    per_step.sort_by(f64::total_cmp);
    per_step[per_step.len() / 2]
}

pub fn control_step(quick: bool) -> Vec<ControlStepResult> {
    let batches = if quick { 15 } else { 101 };
    let mut out = Vec::new();
    for m in [3, 4, 8, 16, 32] {
        out.push(ControlStepResult {
            m,
            n: 8,
            median_ns: time_step(m, 8, batches),
        });
    }
    for n in [3, 16, 32, 64] {
        out.push(ControlStepResult {
            m: 8,
            n,
            median_ns: time_step(8, n, batches),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use caging_runtime::rt_loop::{LoopHistograms, LoopSummary, Percentiles};
    use caging_runtime::stats::AgentStats;

    fn p99(v: f64) -> Option<Percentiles> {
        Some(Percentiles {
            p50: v / 2.0,
            p99: v,
            max: v * 2.0,
        })
    }

    #[test]
    fn an_agents_stats_file_gives_every_figure_of_its_sense_row() {
        let stats = AgentStats {
            name: "robot-5".into(),
            loop_summary: LoopSummary {
                compute_us: Percentiles {
                    p50: 10.0,
                    p99: 31.0,
                    max: 40.0,
                },
                ..LoopSummary::default()
            },
            histograms: LoopHistograms::default(),
            rejected_estimates: 0,
            rejected_statuses: 0,
            gaps_noticed: 0,
            telemetry_overruns: 0,
            cpu: None,
            estimate_to_control_us: p99(150.0),
            pipeline_us: p99(400.0),
            estimate_to_wake_us: p99(110.0),
            wake_to_received_us: p99(4.0),
            received_to_control_us: p99(30.0),
        };
        let json = serde_json::to_value(&stats).unwrap();
        let row = agent_sense(&json);
        assert_eq!(row.robot, 5);
        assert_eq!(row.estimate_to_control_p99_us, Some(150.0));
        assert_eq!(row.pipeline_p99_us, Some(400.0));
        assert_eq!(row.estimate_to_wake_p99_us, Some(110.0));
        assert_eq!(row.wake_to_received_p99_us, Some(4.0));
        assert_eq!(row.received_to_control_p99_us, Some(30.0));
        assert_eq!(row.compute_p99_us, Some(31.0));
    }

    #[test]
    fn an_agent_that_measured_nothing_leaves_its_sense_row_empty() {
        let row = agent_sense(&serde_json::json!({ "name": "robot-0" }));
        assert_eq!(row.robot, 0);
        assert_eq!(row.estimate_to_control_p99_us, None);
        assert_eq!(row.estimate_to_wake_p99_us, None);
    }

    #[test]
    fn fifo_is_refused_without_cap_sys_nice_and_without_an_rtprio_limit_that_high() {
        let no_caps = "Name:\tcaging\nCapEff:\t0000000000000000\n";
        let sys_nice = "CapEff:\t0000000000800000\n";
        let limits = |soft: &str| {
            format!(
                "Limit                     Soft Limit           Hard Limit           Units\n\
                 Max realtime priority     {soft:<20} {soft:<20}\n"
            )
        };
        let refused = fifo_refusal_from(no_caps, &limits("0"), 20).expect("refused");
        assert!(refused.contains("SCHED_FIFO 20") && refused.contains("limit is 0"));
        assert_eq!(fifo_refusal_from(sys_nice, &limits("0"), 20), None);
        assert_eq!(fifo_refusal_from(no_caps, &limits("20"), 20), None);
        assert!(fifo_refusal_from(no_caps, &limits("19"), 20).is_some());
        assert_eq!(fifo_refusal_from(no_caps, &limits("unlimited"), 99), None);
    }
}
