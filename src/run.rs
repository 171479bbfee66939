//! `caging run`: start the process group, supervise it, monitor truth, inject faults, record,
//! stop, clean up and report.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::Context;
use caging_core::Mode;
use caging_runtime::clock::monotonic_ns;
use caging_runtime::lockstep::{self, Wake, Waker};
use caging_runtime::{
    AgentStatus, Control, Estimate, IpcNode, Limits, Publisher, ResolvedScenario, RunNamespace,
    Scenario, Stage, StepAck, Subscriber, Topic, WorldState, create_node, liveliness, shutdown,
};

use crate::faults::{FaultKind, FaultSpec};
use crate::monitor::{Monitor, monitor_every, robot_index};
use crate::observation::{Look, Observation, RunEnd};
use crate::recording::{Recorder, Recording};
use crate::report::{Outcome, ProcessEntry, Report, RunMode, TraceRow, write_trace};
use crate::supervisor::Supervisor;

/// After first closure, the truth monitor finding the object uncaged this long ends the run.
const CLOSURE_LOST_AFTER_S: f64 = 5.0;
/// How long to watch the agents reach SafeStop after world-sim or vision-stub died.
const SAFE_STOP_WATCH: Duration = Duration::from_millis(1000);
/// Lockstep is given this many times the scenario's time limit in wall time (plus 30 s).
const LOCKSTEP_WALL_FACTOR: f64 = 4.0;

pub struct RunOptions {
    pub resolved: ResolvedScenario,
    pub out: PathBuf,
    pub faults: Vec<FaultSpec>,
    pub quiet: bool,
    pub mode: RunMode,
    /// Lockstep: wall-clock wait for a due agent's answer before world-sim counts it lost.
    pub step_deadline_ms: u64,
}

/// The launcher's lockstep ports: world-sim stops at the gate of every monitor tick until
/// the launcher has read it (and injected what is due), so the trace sees every such tick and
/// a fault lands on the same tick in every run.
struct GateSync {
    gates: Subscriber<StepAck>,
    acks: Publisher<StepAck>,
    wake: Wake,
    wake_world: Waker,
    opened: bool,
    last_ready: Instant,
}

impl GateSync {
    fn open(node: &IpcNode, namespace: &RunNamespace, limits: Limits) -> anyhow::Result<Self> {
        Ok(Self {
            gates: Subscriber::create(node, namespace, Topic::Lockstep(Stage::World), limits)?,
            acks: Publisher::create(node, namespace, Topic::Lockstep(Stage::Launcher))?,
            wake: Wake::create(node, namespace, "launcher")?,
            wake_world: Waker::open(node, namespace, "world")?,
            opened: false,
            last_ready: Instant::now() - lockstep::READY_REPEAT,
        })
    }

    /// Waits a little for world-sim to reach a gate; says READY until the first one.
    fn next_gate(&mut self) -> anyhow::Result<Option<u64>> {
        if !self.opened && self.last_ready.elapsed() >= lockstep::READY_REPEAT {
            self.acks
                .publish(&StepAck::new(StepAck::READY, StepAck::LAUNCHER))?;
            self.last_ready = Instant::now();
        }
        let mut gate = None;
        self.gates.for_each(|g| gate = Some(g.tick))?;
        if gate.is_none() {
            self.wake.wait(Duration::from_millis(2))?;
            self.gates.for_each(|g| gate = Some(g.tick))?;
        }
        self.opened |= gate.is_some();
        Ok(gate)
    }

    fn release(&self, tick: u64) -> anyhow::Result<()> {
        self.acks.publish(&StepAck::new(tick, StepAck::LAUNCHER))?;
        self.wake_world.wake();
        Ok(())
    }
}

/// Runs the group to its end; returns the process exit code (0, 1).
pub fn run(options: RunOptions) -> anyhow::Result<i32> {
    let RunOptions {
        resolved,
        out,
        faults,
        quiet,
        mode,
        step_deadline_ms,
    } = options;
    let lockstep_mode = mode == RunMode::Lockstep;
    if lockstep_mode {
        lockstep::agent_period_ticks(&resolved)?;
    }
    let n = resolved.robot_count();
    let scenario = &resolved.scenario;

    liveliness::clean_stale_runs();
    std::fs::create_dir_all(out.join("logs"))
        .and_then(|_| std::fs::create_dir_all(out.join("agents")))
        .map_err(|e| anyhow::anyhow!("cannot create the run folder {}: {e}", out.display()))?;
    let scenario_path = out.join("scenario.toml");
    std::fs::write(&scenario_path, scenario.to_toml())?;

    let launcher = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot find the launcher's own executable: {e}"))?;
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id())?;
    let run_id = namespace.run_id().to_string();
    let limits = Limits::for_robots(n as u32);

    let node = create_node(&namespace, "caging-launcher")?;
    let mut world_sub =
        Subscriber::<WorldState>::create_recording(&node, &namespace, Topic::WorldState, limits)?;
    let mut status_sub =
        Subscriber::<AgentStatus>::create_recording(&node, &namespace, Topic::Status, limits)?;
    let mut control_subs = (0..n)
        .map(|i| {
            Subscriber::<Control>::create_recording(
                &node,
                &namespace,
                Topic::Control(i as u32),
                limits,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut gate_sync = if lockstep_mode {
        Some(GateSync::open(&node, &namespace, limits)?)
    } else {
        None
    };
    let mut estimate_subs = (0..n)
        .map(|i| {
            Subscriber::<Estimate>::create_recording(
                &node,
                &namespace,
                Topic::Estimate(i as u32),
                limits,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let monitor_every = monitor_every(&resolved);

    let log_file =
        |name: &str| std::fs::File::create(out.join("logs").join(format!("{name}.log"))).ok();
    let mut supervisor = Supervisor::new();
    let common = |process: &str| {
        let mut c = Command::new(&launcher);
        c.arg(process)
            .arg("--scenario")
            .arg(&scenario_path)
            .arg("--run-id")
            .arg(&run_id);
        if lockstep_mode {
            c.arg("--lockstep");
        }
        c
    };
    let mut world_cmd = common("world-sim");
    world_cmd.arg("--stats-out").arg(out.join("world-sim.json"));
    if lockstep_mode {
        world_cmd
            .arg("--step-deadline-ms")
            .arg(step_deadline_ms.to_string())
            .arg("--gate-every")
            .arg(monitor_every.to_string());
    }
    supervisor.spawn("world-sim", world_cmd, log_file("world-sim"))?;
    let mut vision_cmd = common("vision-stub");
    for f in faults.iter().filter(|f| f.kind == FaultKind::Corrupt) {
        let i = robot_index(&f.target).unwrap_or(0);
        vision_cmd
            .arg("--corrupt")
            .arg(format!("{i}@{}:{}", f.at_s, f.duration_s.unwrap_or(1.0)));
    }
    supervisor.spawn("vision-stub", vision_cmd, log_file("vision-stub"))?;
    for i in 0..n {
        let mut agent_cmd = common("robot-agent");
        agent_cmd
            .arg("--robot")
            .arg(i.to_string())
            .arg("--stats-out")
            .arg(out.join("agents").join(format!("robot-{i}.json")));
        supervisor.spawn(
            &format!("robot-{i}"),
            agent_cmd,
            log_file(&format!("robot-{i}")),
        )?;
    }
    let start = Instant::now();
    // Lockstep stamps are simulated time from tick 0.
    let start_ns = if lockstep_mode { 0 } else { monotonic_ns() };
    if !quiet {
        eprintln!(
            "caging: run {run_id} started: {} ({n} robots), writing to {}",
            scenario.name,
            out.display()
        );
    }

    let recorder = {
        let mut metadata = std::collections::BTreeMap::new();
        metadata.insert("run_id".to_string(), run_id.clone());
        metadata.insert("scenario".to_string(), scenario.name.clone());
        metadata.insert("mode".to_string(), format!("{mode:?}").to_lowercase());
        let monitor_every = crate::monitor::monitor_every(&resolved);
        let r = Recorder::create(&out.join("run.mcap"), n, start_ns, monitor_every, metadata)?;
        r.attach(
            "scenario.toml",
            "application/toml",
            scenario.to_toml().as_bytes(),
        )?;
        r.attach(
            "faults.json",
            "application/json",
            &serde_json::to_vec_pretty(&faults)?,
        )?;
        r
    };
    let mut monitor = Monitor::new(&resolved, &faults, mode);
    let mut pending: VecDeque<(f64, usize, i32)> = VecDeque::new(); // (at_s, fault index, signal)
    for (k, f) in faults.iter().enumerate() {
        match f.kind {
            FaultKind::Kill => pending.push_back((f.at_s, k, libc::SIGKILL)),
            FaultKind::Stall => {
                pending.push_back((f.at_s, k, libc::SIGSTOP));
                pending.push_back((f.at_s + f.duration_s.unwrap_or(1.0), k, libc::SIGCONT));
            }
            // Injected by vision-stub itself; the launcher only watches.
            FaultKind::Corrupt => pending.push_back((f.at_s, k, 0)),
        }
    }
    pending
        .make_contiguous()
        .sort_by(|a, b| a.0.total_cmp(&b.0));

    let mut outcome: Option<(Outcome, String)> = None;
    let mut infra_dead: Option<(String, Instant)> = None;
    let mut killed_by_us: Vec<String> = Vec::new();
    let mut last_progress = Instant::now();
    let mut reaped_by_faults: Vec<(String, std::process::ExitStatus)> = Vec::new();
    let mut sim_elapsed = 0.0;
    let mut last_now_ns = start_ns;
    while outcome.is_none() {
        // Realtime: look every 2 ms. Lockstep: look when world-sim waits at a gate, and only
        // then (what arrives between gates belongs to a tick still in progress).
        let gate = match &mut gate_sync {
            None => {
                std::thread::sleep(Duration::from_millis(2));
                None
            }
            Some(sync) => sync.next_gate()?,
        };
        let look = gate_sync.is_none() || gate.is_some();
        let (now_ns, elapsed) = match gate {
            Some(tick) => {
                let ns = lockstep::tick_ns(tick, scenario.world.rate_hz);
                (ns, ns as f64 / 1e9)
            }
            None if lockstep_mode => (last_now_ns, sim_elapsed),
            None => (monotonic_ns(), start.elapsed().as_secs_f64()),
        };
        sim_elapsed = elapsed;
        last_now_ns = now_ns;

        if look {
            monitor.begin_look(now_ns);
            recorder.look(now_ns, &Look::Begin { now_ns })?;
            // Faults due now.
            while let Some(&(at, k, signal)) = pending.front() {
                if at > elapsed {
                    break;
                }
                pending.pop_front();
                let target = faults[k].target.clone();
                if signal != 0 {
                    if let Err(e) = supervisor.signal(&target, signal) {
                        tracing::warn!("fault on {target}: {e}");
                    }
                    if signal == libc::SIGKILL {
                        killed_by_us.push(target.clone());
                        // Lockstep: the victim is gone before the tick goes on, in every run.
                        if lockstep_mode
                            && let Some(status) =
                                supervisor.wait_exit(&target, Duration::from_secs(2))
                        {
                            reaped_by_faults.push((target.clone(), status));
                        }
                    }
                }
                if signal == libc::SIGCONT {
                    continue;
                }
                let running = running_agents(&supervisor, n);
                monitor.fault_injected(k, &running);
                recorder.look(
                    now_ns,
                    &Look::FaultInjected {
                        fault: k,
                        target: target.clone(),
                        running,
                    },
                )?;
                if !quiet {
                    eprintln!(
                        "caging: t={elapsed:.2}s injected {:?} on {target}",
                        faults[k].kind
                    );
                }
            }

            // Samples, in the order the monitor (and a replay of the recording) takes them.
            let mut record_error = None;
            world_sub.for_each(|w| {
                let monitored = monitor.monitors(w.tick);
                monitor.world(w);
                if let Err(e) = recorder.world(w, monitored) {
                    record_error.get_or_insert(e);
                }
            })?;
            for sub in &mut estimate_subs {
                sub.for_each(|e| {
                    if let Err(err) = recorder.estimate(e) {
                        record_error.get_or_insert(err);
                    }
                })?;
            }
            status_sub.for_each(|s| {
                monitor.status(s);
                if let Err(e) = recorder.status(s) {
                    record_error.get_or_insert(e);
                }
            })?;
            for sub in &mut control_subs {
                sub.for_each(|c| {
                    monitor.control(c);
                    if let Err(e) = recorder.control(c) {
                        record_error.get_or_insert(e);
                    }
                })?;
            }
            if let Some(e) = record_error {
                return Err(e.context("writing the recording"));
            }
        }

        let running = running_agents(&supervisor, n);
        if look {
            monitor.end_look(&running);
            recorder.look(
                now_ns,
                &Look::End {
                    running: running.clone(),
                },
            )?;
            if let Some(t) = monitor.goal_reached() {
                outcome.get_or_insert((
                    Outcome::GoalReached,
                    format!("object reached the goal at t={t:.2}s"),
                ));
            }
        }
        if let (Some(sync), Some(tick)) = (&gate_sync, gate) {
            sync.release(tick)?;
        }

        // Deaths.
        let mut exited = std::mem::take(&mut reaped_by_faults);
        exited.extend(supervisor.reap_exited());
        for (name, status) in exited {
            let expected = killed_by_us.contains(&name);
            let _ = liveliness::clean_dead_nodes(&namespace);
            if name == "world-sim" || name == "vision-stub" {
                infra_dead.get_or_insert((name.clone(), Instant::now()));
                if !quiet {
                    eprintln!(
                        "caging: {name} died ({status}); waiting for every agent to reach SafeStop"
                    );
                }
            } else if !expected {
                outcome.get_or_insert((
                    Outcome::Aborted,
                    format!("{name} died unexpectedly ({status})"),
                ));
            } else if !quiet {
                eprintln!(
                    "caging: t={elapsed:.2}s {name} was killed and reaped; its resources are cleaned"
                );
            }
        }
        if let Some((name, since)) = &infra_dead {
            let statuses = monitor.statuses();
            let all_safe = (0..n).filter(|&i| running[i]).all(|i| {
                statuses[i].is_some_and(|s| s.mode == Mode::SafeStop as u8 && s.stamp_ns > start_ns)
            });
            if (all_safe && monitor.all_detected(name)) || since.elapsed() > SAFE_STOP_WATCH {
                outcome.get_or_insert((
                    Outcome::Aborted,
                    format!("{name} died; every agent went to SafeStop"),
                ));
            }
        }
        if running.iter().filter(|r| **r).count() < 3 && pending.is_empty() && infra_dead.is_none()
        {
            let stalled = supervisor.children().iter().any(|c| c.stalled);
            if !stalled {
                outcome.get_or_insert((Outcome::Aborted, "fewer than 3 agents remain".to_string()));
            }
        }
        if let Some(since) = monitor.uncaged_since_s()
            && let Some(w) = monitor.latest_world()
            && w.sim_time_ns as f64 / 1e9 - since > CLOSURE_LOST_AFTER_S
        {
            outcome.get_or_insert((
                Outcome::ClosureLost,
                format!("the object was not caged for {CLOSURE_LOST_AFTER_S} s after closure was established"),
            ));
        }
        if shutdown::termination_requested() {
            outcome.get_or_insert((
                Outcome::Aborted,
                "stopped by a signal (Ctrl-C / SIGTERM)".to_string(),
            ));
        }
        if elapsed > scenario.time_limit_s {
            outcome.get_or_insert((
                Outcome::Timeout,
                format!("time limit {} s reached", scenario.time_limit_s),
            ));
        }
        // Lockstep never hangs: a group that stops answering is ended on the wall clock too.
        let wall_limit = LOCKSTEP_WALL_FACTOR * scenario.time_limit_s + 30.0;
        if lockstep_mode && start.elapsed().as_secs_f64() > wall_limit {
            outcome.get_or_insert((
                Outcome::Timeout,
                format!("lockstep made no progress to the time limit within {wall_limit:.0} s of wall time"),
            ));
        }

        if !quiet && last_progress.elapsed() > Duration::from_secs(1) {
            last_progress = Instant::now();
            if let Some(line) = monitor.progress_line(&running) {
                eprintln!("{line}");
            }
        }
    }
    let (outcome, reason) = outcome.expect("loop ends with an outcome");
    if !quiet {
        eprintln!("caging: stopping ({reason})");
    }

    // Stop and reap everything, then read what the children wrote.
    supervisor.stop_all(Duration::from_secs(3));
    drop(gate_sync);
    drop(estimate_subs);
    drop(control_subs);
    drop(status_sub);
    drop(world_sub);
    drop(node);
    let _ = liveliness::remove_run(&namespace);
    let leftover_shm: Vec<String> = liveliness::shm_entries(&namespace)
        .iter()
        .map(|p| p.display().to_string())
        .collect();

    let end = RunEnd {
        outcome,
        reason,
        run_id,
        mode,
        wall_time_s: start.elapsed().as_secs_f64(),
        processes: supervisor
            .children()
            .iter()
            .map(|c| ProcessEntry {
                name: c.name.clone(),
                pid: c.pid(),
                exit: c.exit.map_or("unknown".to_string(), |s| s.to_string()),
            })
            .collect(),
        leftover_shm,
    };
    let agent_file = |i: usize| out.join("agents").join(format!("robot-{i}.json"));
    let agent_files: Vec<Option<serde_json::Value>> =
        (0..n).map(|i| read_json(&agent_file(i))).collect();
    let world_sim = read_json(&out.join("world-sim.json"));
    for i in 0..n {
        if let Ok(bytes) = std::fs::read(agent_file(i)) {
            recorder.attach(
                &format!("agents/robot-{i}.json"),
                "application/json",
                &bytes,
            )?;
        }
    }
    if let Ok(bytes) = std::fs::read(out.join("world-sim.json")) {
        recorder.attach("world-sim.json", "application/json", &bytes)?;
    }
    recorder.observe(&Observation::End {
        now_ns: last_now_ns,
        end: end.clone(),
    })?;
    recorder.finish()?;

    let report = monitor.report(&resolved, &end, &agent_files, world_sim)?;
    write_outputs(&out, &resolved, &report, monitor.trace())?;
    if !quiet {
        print_summary(&report, &out);
    }
    Ok(report.exit_code)
}

/// `[i]`: agent i's process is running and not stopped.
fn running_agents(supervisor: &Supervisor, n: usize) -> Vec<bool> {
    (0..n)
        .map(|i| {
            supervisor
                .find(&format!("robot-{i}"))
                .is_some_and(|c| c.running() && !c.stalled)
        })
        .collect()
}

fn read_json(path: &Path) -> Option<serde_json::Value> {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
}

/// Writes report.json, trace.csv and the plots into `out`.
pub fn write_outputs(
    out: &Path,
    resolved: &ResolvedScenario,
    report: &Report,
    trace: &[TraceRow],
) -> anyhow::Result<()> {
    report.write(&out.join("report.json"))?;
    write_trace(&out.join("trace.csv"), resolved.robot_count(), trace)?;
    let object = resolved.object_polygon();
    if let Err(e) =
        crate::plots::trajectory_svg(&out.join("trajectory.svg"), resolved, &object, trace)
    {
        tracing::warn!("cannot draw trajectory.svg: {e}");
    }
    if let Err(e) = crate::plots::loops_svg(&out.join("loops.svg"), &report.agents) {
        tracing::warn!("cannot draw loops.svg: {e}");
    }
    Ok(())
}

/// `caging report`: rebuilds report.json, trace.csv and the plots of a run from its
/// recording, by feeding the launcher's observations back through the same monitor.
pub fn report_from_recording(recording_path: &Path, out: &Path) -> anyhow::Result<Report> {
    let recording = Recording::read(recording_path)?;
    let toml = recording
        .attachments
        .get("scenario.toml")
        .with_context(|| {
            format!(
                "{}: no scenario.toml attachment (not a caging recording?)",
                recording_path.display()
            )
        })?;
    let toml = String::from_utf8_lossy(toml);
    let resolved = Scenario::from_toml(&toml, "the recording's scenario.toml")
        .and_then(|s| s.resolve())
        .with_context(|| format!("{}: its scenario", recording_path.display()))?;
    let faults = recording.faults()?;
    let mut end = None;
    let mode = recording.end().map(|e| e.mode).with_context(|| {
        format!(
            "{}: the run's end was not recorded (the launcher was killed?)",
            recording_path.display()
        )
    })?;
    let mut monitor = Monitor::new(&resolved, &faults, mode);
    for observation in &recording.observations {
        match observation {
            Observation::Look {
                look: Look::Begin { now_ns },
                ..
            } => monitor.begin_look(*now_ns),
            Observation::Look {
                look: Look::FaultInjected { fault, running, .. },
                ..
            } => monitor.fault_injected(*fault, running),
            Observation::Look {
                look: Look::End { running },
                ..
            } => monitor.end_look(running),
            Observation::World(w) => monitor.world(w),
            Observation::Estimate(_) => {}
            Observation::Status(s) => monitor.status(s),
            Observation::Control(c) => monitor.control(c),
            Observation::End { end: e, .. } => end = Some(e.clone()),
        }
    }
    let end = end.expect("found above");
    let n = resolved.robot_count();
    let agent_files: Vec<Option<serde_json::Value>> = (0..n)
        .map(|i| recording.attachment_json(&format!("agents/robot-{i}.json")))
        .collect();
    let report = monitor.report(
        &resolved,
        &end,
        &agent_files,
        recording.attachment_json("world-sim.json"),
    )?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    write_outputs(out, &resolved, &report, monitor.trace())?;
    Ok(report)
}

fn print_summary(report: &Report, out: &Path) {
    let outcome = serde_json::to_value(report.outcome)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default();
    println!("outcome: {outcome} ({})", report.reason);
    if let Some(t) = report.time_to_goal_s {
        println!("time to goal: {t:.2} s");
    }
    println!(
        "closure: first at {}, claimed {:.1}% of ticks, truly caged {:.1}% ({:.1}% since first closure), {} soundness violations",
        report
            .closure
            .first_established_s
            .map_or("never".to_string(), |t| format!("{t:.2} s")),
        100.0 * report.closure.claimed_fraction,
        100.0 * report.closure.true_fraction,
        100.0 * report.closure.true_fraction_since_first,
        report.closure.soundness_violations
    );
    for a in &report.agents {
        println!(
            "  {}: {} cycles, {} overruns, compute p99 {:.1} µs, wake-late p99 {:.1} µs (budget {} ms)",
            a.name, a.cycles, a.overruns, a.compute_us.p99, a.wake_late_us.p99, a.budget_ms
        );
    }
    println!(
        "latency truth→control p50 {:.0} µs, p99 {:.0} µs",
        report.latency.truth_to_control_us.p50, report.latency.truth_to_control_us.p99
    );
    println!("report: {}", out.join("report.json").display());
    println!("trace:  {}", out.join("trace.csv").display());
    println!(
        "plots:  {} and {}",
        out.join("trajectory.svg").display(),
        out.join("loops.svg").display()
    );
}
