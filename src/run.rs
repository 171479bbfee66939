//! `caging run`: start the process group, supervise it, monitor truth, inject faults, record,
//! stop, clean up and report.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use caging_core::{Mode, Pose};
use caging_runtime::clock::monotonic_ns;
use caging_runtime::rt_loop::{Percentiles, percentiles_us};
use caging_runtime::scenario::DeadRobotPolicy;
use caging_runtime::{
    AgentStatus, Control, Limits, ResolvedScenario, RunNamespace, Subscriber, Topic, WorldState,
    create_node, liveliness, shutdown,
};
use glam::DVec2;

use crate::faults::{FaultKind, FaultSpec};
use crate::report::{
    AgentEntry, ClosureStats, FaultRecord, LatencyStats, Outcome, ProcessEntry, Report, TraceRobot,
    TraceRow, write_trace,
};
use crate::supervisor::Supervisor;

/// Truth is monitored, and the trace written, on every this-many-th physics tick at most
/// (100 Hz at the default 1 kHz world).
const TRACE_HZ: f64 = 100.0;
/// After first closure, the truth monitor finding the object uncaged this long ends the run.
const CLOSURE_LOST_AFTER_S: f64 = 5.0;
/// How long to watch the agents reach SafeStop after world-sim or vision-stub died.
const SAFE_STOP_WATCH: Duration = Duration::from_millis(1000);

pub struct RunOptions {
    pub resolved: ResolvedScenario,
    pub out: PathBuf,
    pub faults: Vec<FaultSpec>,
    pub quiet: bool,
}

/// The default run folder: `runs/<UTC timestamp>-<scenario name>`.
pub fn default_out_dir(scenario_name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let safe: String = scenario_name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    PathBuf::from("runs").join(format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}-{safe}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    ))
}

/// Removes what earlier runs left when their launcher was killed: a run whose launcher PID
/// (encoded in its run id) is gone and which has no live node.
pub fn clean_stale_runs() {
    let Ok(dir) = std::fs::read_dir(caging_runtime::namespace::ROOT_BASE) else {
        return;
    };
    for entry in dir.filter_map(|e| e.ok()) {
        let run_id = entry.file_name().to_string_lossy().to_string();
        let Some(pid) = run_id
            .strip_prefix('r')
            .and_then(|r| r.split('x').next())
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let Ok(namespace) = RunNamespace::new(&run_id) else {
            continue;
        };
        // A node list that cannot be read (a process killed while it was creating its node
        // leaves a half-written entry) counts as nobody alive: with the launcher gone, its
        // children were killed with it (PR_SET_PDEATHSIG).
        let any_alive = match liveliness::list_nodes(&namespace) {
            Ok(nodes) => nodes.iter().any(|n| n.alive),
            Err(e) => {
                tracing::info!(
                    run_id,
                    "stale run's node list unreadable ({e}); removing it"
                );
                false
            }
        };
        if !any_alive {
            match liveliness::remove_run(&namespace) {
                Ok(_) => tracing::info!(run_id, "removed a stale run left by a killed launcher"),
                Err(e) => tracing::warn!(run_id, "cannot remove stale run: {e}"),
            }
        }
    }
}

/// Per fault, what the monitor learns as the run goes.
struct FaultState {
    spec: FaultSpec,
    injected_ns: Option<u64>,
    ended: bool,
    observers: Vec<usize>,
    detected_ns: Vec<Option<u64>>,
    recaged_ns: Option<u64>,
    caged_throughout: bool,
    object_at_injection: Option<DVec2>,
    max_moved: f64,
    truth_recaged: bool,
}

/// Agent i is running and not stopped.
fn running(supervisor: &Supervisor, i: usize) -> bool {
    supervisor
        .find(&format!("robot-{i}"))
        .is_some_and(|c| c.running() && !c.stalled)
}

fn robot_index(name: &str) -> Option<usize> {
    name.strip_prefix("robot-").and_then(|i| i.parse().ok())
}

/// Penetration the physics engine allows at a contact (world-sim measured < 1 mm when robots
/// squeeze the object). The truth monitor counts a robot touching the object as contact, not
/// as the object sitting inside that robot's C-obstacle.
const CONTACT_TOLERANCE_M: f64 = 0.003;

/// The footprint outline eroded by at least `by` on every side: scaled about its centroid by
/// 1 − by/h_min, which moves each edge (at distance h ≥ h_min) inward by (by/h_min)·h ≥ by.
fn eroded(outline: &[DVec2], by: f64) -> Vec<DVec2> {
    let centroid = outline.iter().copied().sum::<DVec2>() / outline.len() as f64;
    let h_min = (0..outline.len())
        .map(|k| {
            let (a, b) = (outline[k], outline[(k + 1) % outline.len()]);
            let edge = (b - a).normalize_or_zero();
            edge.perp_dot(centroid - a).abs()
        })
        .fold(f64::INFINITY, f64::min);
    let scale = (1.0 - by / h_min).max(0.5);
    outline
        .iter()
        .map(|v| centroid + (*v - centroid) * scale)
        .collect()
}

/// World-frame footprints of every robot body present, for the truth monitor.
fn footprints(world: &WorldState, outline: &[DVec2]) -> Vec<Vec<DVec2>> {
    world
        .robots()
        .iter()
        .filter(|r| r.present == 1)
        .map(|r| {
            let rot = DVec2::from_angle(r.pose.theta);
            outline
                .iter()
                .map(|v| r.pose.position() + rot.rotate(*v))
                .collect()
        })
        .collect()
}

/// Runs the group to its end; returns the process exit code (0, 1).
pub fn run(options: RunOptions) -> anyhow::Result<i32> {
    let RunOptions {
        resolved,
        out,
        faults,
        quiet,
    } = options;
    let n = resolved.robot_count();
    let scenario = &resolved.scenario;

    clean_stale_runs();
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
        Subscriber::<WorldState>::create(&node, &namespace, Topic::WorldState, limits)?;
    let mut status_sub =
        Subscriber::<AgentStatus>::create(&node, &namespace, Topic::Status, limits)?;
    let mut control_subs = (0..n)
        .map(|i| Subscriber::<Control>::create(&node, &namespace, Topic::Control(i as u32), limits))
        .collect::<Result<Vec<_>, _>>()?;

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
        c
    };
    let mut world_cmd = common("world-sim");
    world_cmd.arg("--stats-out").arg(out.join("world-sim.json"));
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
    let start_ns = monotonic_ns();
    if !quiet {
        eprintln!(
            "caging: run {run_id} started: {} ({n} robots), writing to {}",
            scenario.name,
            out.display()
        );
    }

    let object = resolved.object_polygon();
    let outline: Vec<DVec2> = eroded(
        &resolved
            .robot_footprint_vertices
            .iter()
            .map(|v| DVec2::new(v[0], v[1]))
            .collect::<Vec<_>>(),
        CONTACT_TOLERANCE_M,
    );
    let goal = resolved.goal();
    let monitor_every = ((scenario.world.rate_hz / TRACE_HZ).round() as u64).max(1);

    let mut statuses: Vec<Option<AgentStatus>> = vec![None; n];
    let mut latency = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    let mut trace: Vec<TraceRow> = Vec::new();
    let mut closure = ClosureStats {
        monitor_every_ticks: monitor_every,
        ..ClosureStats::default()
    };
    let mut claimed_ticks = 0u64;
    let mut caged_ticks = 0u64;
    let mut ticks_since_first = 0u64;
    let mut caged_since_first = 0u64;
    let mut unexcused_uncaged = 0u64;
    let mut uncaged_since_s: Option<f64> = None;
    let mut latest_world: Option<WorldState> = None;
    let mut time_to_goal: Option<f64> = None;
    let mut pending: VecDeque<(f64, usize, i32)> = VecDeque::new(); // (at_s, fault index, signal)
    let mut fault_states: Vec<FaultState> = faults
        .iter()
        .map(|f| FaultState {
            spec: f.clone(),
            injected_ns: None,
            ended: false,
            observers: Vec::new(),
            detected_ns: Vec::new(),
            recaged_ns: None,
            caged_throughout: true,
            object_at_injection: None,
            max_moved: 0.0,
            truth_recaged: false,
        })
        .collect();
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

    while outcome.is_none() {
        std::thread::sleep(Duration::from_millis(2));
        let now_ns = monotonic_ns();
        let elapsed = start.elapsed().as_secs_f64();

        // Faults due now.
        while let Some(&(at, k, signal)) = pending.front() {
            if at > elapsed {
                break;
            }
            pending.pop_front();
            let state = &mut fault_states[k];
            let target = state.spec.target.clone();
            if signal != 0 {
                if let Err(e) = supervisor.signal(&target, signal) {
                    tracing::warn!("fault on {target}: {e}");
                }
                if signal == libc::SIGKILL {
                    killed_by_us.push(target.clone());
                }
            }
            if signal == libc::SIGCONT {
                state.ended = true;
                continue;
            }
            state.injected_ns = Some(now_ns);
            state.object_at_injection = latest_world.map(|w| w.object_pose.position());
            state.observers = match robot_index(&target) {
                Some(victim) if state.spec.kind != FaultKind::Corrupt => {
                    let neighbours: Vec<usize> = statuses
                        .iter()
                        .flatten()
                        .filter(|s| {
                            s.left_neighbour == victim as i32 || s.right_neighbour == victim as i32
                        })
                        .map(|s| s.robot_id as usize)
                        // A dead teammate's last status still names its old neighbours.
                        .filter(|&i| i != victim && running(&supervisor, i))
                        .collect();
                    if neighbours.is_empty() {
                        (0..n)
                            .filter(|&i| i != victim && running(&supervisor, i))
                            .collect()
                    } else {
                        neighbours
                    }
                }
                Some(victim) => vec![victim],
                None => (0..n).collect(),
            };
            state.detected_ns = vec![None; state.observers.len()];
            if !quiet {
                eprintln!(
                    "caging: t={elapsed:.2}s injected {:?} on {target}",
                    state.spec.kind
                );
            }
        }

        // Truth.
        let mut worlds: Vec<WorldState> = Vec::new();
        world_sub.for_each(|w| {
            if w.tick % monitor_every == 0 {
                worlds.push(*w);
            }
            latest_world = Some(*w);
        })?;
        // Statuses and controls.
        status_sub.for_each(|s| {
            let i = s.robot_id as usize;
            if statuses[i].is_none_or(|old| old.stamp_ns <= s.stamp_ns) {
                statuses[i] = Some(*s);
            }
            for f in fault_states.iter_mut() {
                let Some(injected) = f.injected_ns else {
                    continue;
                };
                if s.stamp_ns < injected {
                    continue;
                }
                for (o, observer) in f.observers.iter().enumerate() {
                    if *observer != i || f.detected_ns[o].is_some() {
                        continue;
                    }
                    let shown = match (f.spec.kind, robot_index(&f.spec.target)) {
                        (FaultKind::Corrupt, _) => s.inputs_valid == 0,
                        (_, Some(victim)) => s.alive_view[victim] == 0,
                        (_, None) => s.mode == Mode::SafeStop as u8,
                    };
                    if shown {
                        f.detected_ns[o] = Some(s.stamp_ns);
                    }
                }
            }
        })?;
        for sub in &mut control_subs {
            sub.for_each(|c| {
                // A SafeStop command answers no fresh estimate: its age is not pipeline latency.
                if c.truth_stamp_ns != 0 && c.mode != Mode::SafeStop as u8 {
                    latency.saturating_record(now_ns.saturating_sub(c.truth_stamp_ns).max(1));
                }
            })?;
        }

        let running: Vec<bool> = (0..n).map(|i| running(&supervisor, i)).collect();
        for w in &worlds {
            let t = w.sim_time_ns as f64 / 1e9;
            let caged = caging_core::truth::object_caged_footprints(
                &object,
                Pose::new(w.object_pose.position(), w.object_pose.theta),
                &footprints(w, &outline),
            );
            let live: Vec<usize> = (0..n).filter(|&i| running[i]).collect();
            let team_claims = live.len() >= 3
                && live
                    .iter()
                    .all(|&i| statuses[i].is_some_and(|s| s.closure_claimed == 1));
            closure.monitored_ticks += 1;
            claimed_ticks += u64::from(team_claims);
            caged_ticks += u64::from(caged);
            if team_claims && closure.first_established_s.is_none() {
                closure.first_established_s = Some(t);
            }
            if team_claims && !caged {
                closure.soundness_violations += 1;
                if closure.violation_times_s.len() < 20 {
                    closure.violation_times_s.push(t);
                }
            }
            // With `dead_robot = "remove"` a killed robot's body leaves the cage: the object may
            // be uncaged until the survivors re-close (the report says how far it moved).
            let excused = fault_states.iter().any(|f| {
                f.injected_ns.is_some()
                    && !f.truth_recaged
                    && f.spec.kind == FaultKind::Kill
                    && scenario.world.dead_robot == DeadRobotPolicy::Remove
            });
            if closure.first_established_s.is_some() && time_to_goal.is_none() {
                ticks_since_first += 1;
                caged_since_first += u64::from(caged);
                if !caged && !excused {
                    unexcused_uncaged += 1;
                }
                if caged {
                    uncaged_since_s = None;
                } else if uncaged_since_s.is_none() {
                    uncaged_since_s = Some(t);
                }
            }
            for f in fault_states.iter_mut() {
                if f.injected_ns.is_none() {
                    continue;
                }
                if !caged {
                    f.caged_throughout = false;
                }
                if !f.truth_recaged {
                    if let Some(p0) = f.object_at_injection {
                        f.max_moved = f.max_moved.max((w.object_pose.position() - p0).length());
                    }
                    if caged && team_claims {
                        f.truth_recaged = true;
                    }
                }
                if f.recaged_ns.is_none() && team_claims {
                    let resumed = match f.spec.kind {
                        FaultKind::Kill => true,
                        _ => {
                            now_ns
                                >= f.injected_ns.unwrap_or(0)
                                    + (f.spec.duration_s.unwrap_or(0.0) * 1e9) as u64
                        }
                    };
                    let victim_back = match (f.spec.kind, robot_index(&f.spec.target)) {
                        (FaultKind::Kill, _) | (_, None) => true,
                        (_, Some(v)) => statuses[v].is_some_and(|s| {
                            s.closure_claimed == 1 && s.stamp_ns > f.injected_ns.unwrap_or(0)
                        }),
                    };
                    let all_detected = f.detected_ns.iter().all(|d| d.is_some());
                    if resumed && victim_back && all_detected {
                        f.recaged_ns = Some(now_ns);
                    }
                }
            }
            trace.push(TraceRow {
                t,
                object: [w.object_pose.x, w.object_pose.y, w.object_pose.theta],
                robots: (0..n)
                    .map(|i| {
                        let r = w.robots[i];
                        let s = statuses[i];
                        TraceRobot {
                            pose: [r.pose.x, r.pose.y, r.pose.theta],
                            alive: r.alive == 1,
                            mode: s
                                .and_then(|s| Mode::from_u8(s.mode))
                                .map_or("Approach", |m| m.as_str()),
                            closed: s.is_some_and(|s| s.closure_claimed == 1),
                        }
                    })
                    .collect(),
                caged,
            });
            if w.object_at_goal == 1 && time_to_goal.is_none() {
                time_to_goal = Some(t);
                outcome = Some((
                    Outcome::GoalReached,
                    format!("object reached the goal at t={t:.2}s"),
                ));
            }
        }

        // Deaths.
        for (name, status) in supervisor.reap_exited() {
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
            let all_safe = (0..n).filter(|&i| running[i]).all(|i| {
                statuses[i].is_some_and(|s| s.mode == Mode::SafeStop as u8 && s.stamp_ns > start_ns)
            });
            let all_detected = fault_states
                .iter()
                .filter(|f| &f.spec.target == name)
                .all(|f| f.detected_ns.iter().all(|d| d.is_some()));
            if (all_safe && all_detected) || since.elapsed() > SAFE_STOP_WATCH {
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
        if let Some(since) = uncaged_since_s
            && let Some(w) = latest_world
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

        if !quiet && last_progress.elapsed() > Duration::from_secs(1) {
            last_progress = Instant::now();
            if let Some(w) = latest_world {
                let modes: Vec<String> = (0..n)
                    .map(|i| {
                        let mode = statuses[i]
                            .and_then(|s| Mode::from_u8(s.mode))
                            .map_or("-", |m| m.as_str());
                        if running[i] {
                            format!("r{i}:{mode}")
                        } else {
                            format!("r{i}:dead")
                        }
                    })
                    .collect();
                eprintln!(
                    "caging: t={:5.1}s  goal {:.2} m  closure claimed {:>3.0}% true {:>3.0}%  {}",
                    w.sim_time_ns as f64 / 1e9,
                    (w.object_pose.position() - goal).length(),
                    100.0 * claimed_ticks as f64 / closure.monitored_ticks.max(1) as f64,
                    100.0 * caged_ticks as f64 / closure.monitored_ticks.max(1) as f64,
                    modes.join(" ")
                );
            }
        }
    }
    let (outcome, reason) = outcome.expect("loop ends with an outcome");
    if !quiet {
        eprintln!("caging: stopping ({reason})");
    }

    // Stop and reap everything, then read what the children wrote.
    supervisor.stop_all(Duration::from_secs(3));
    drop(control_subs);
    drop(status_sub);
    drop(world_sub);
    drop(node);
    let _ = liveliness::remove_run(&namespace);
    let leftover_shm: Vec<String> = liveliness::shm_entries(&namespace)
        .iter()
        .map(|p| p.display().to_string())
        .collect();

    closure.claimed_fraction = claimed_ticks as f64 / closure.monitored_ticks.max(1) as f64;
    closure.true_fraction = caged_ticks as f64 / closure.monitored_ticks.max(1) as f64;
    closure.true_fraction_since_first = if ticks_since_first > 0 {
        caged_since_first as f64 / ticks_since_first as f64
    } else {
        0.0
    };

    let read_json = |path: PathBuf| -> Option<serde_json::Value> {
        std::fs::read_to_string(path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
    };
    let agents: Vec<AgentEntry> = (0..n)
        .map(|i| {
            let timing = resolved.agent_timing[i];
            let file = read_json(out.join("agents").join(format!("robot-{i}.json")));
            let last = statuses[i];
            let mut entry = AgentEntry {
                name: format!("robot-{i}"),
                period_ms: timing.period_ms,
                budget_ms: timing.budget_ms,
                final_mode: last
                    .and_then(|s| Mode::from_u8(s.mode))
                    .map_or("-", |m| m.as_str())
                    .to_string(),
                ..AgentEntry::default()
            };
            if let Some(v) = file {
                let summary = &v["loop_summary"];
                let p = |key: &str| Percentiles {
                    p50: summary[key]["p50"].as_f64().unwrap_or(0.0),
                    p99: summary[key]["p99"].as_f64().unwrap_or(0.0),
                    max: summary[key]["max"].as_f64().unwrap_or(0.0),
                };
                entry.cycles = summary["cycles"].as_u64().unwrap_or(0);
                entry.overruns = summary["overruns"].as_u64().unwrap_or(0);
                entry.compute_us = p("compute_us");
                entry.wake_late_us = p("wake_late_us");
                entry.rejected_samples = v["rejected_estimates"].as_u64().unwrap_or(0)
                    + v["rejected_statuses"].as_u64().unwrap_or(0);
                entry.source = "stats_file".to_string();
                entry.histograms =
                    serde_json::from_value(v["histograms"].clone()).unwrap_or_default();
            } else if let Some(s) = last {
                entry.cycles = s.loop_stats.cycles;
                entry.overruns = s.loop_stats.overruns;
                entry.compute_us.max = s.loop_stats.compute_ns_max as f64 / 1e3;
                entry.wake_late_us.max = s.loop_stats.wake_late_ns_max as f64 / 1e3;
                entry.rejected_samples = s.loop_stats.rejected_samples;
                entry.source = "last_status".to_string();
            }
            entry
        })
        .collect();

    let fault_records: Vec<FaultRecord> = fault_states
        .iter()
        .map(|f| {
            let injected = f.injected_ns.unwrap_or(0);
            FaultRecord {
                kind: f.spec.kind,
                target: f.spec.target.clone(),
                at_s: f.spec.at_s,
                duration_s: f.spec.duration_s,
                detected_after_ms: if f.injected_ns.is_some()
                    && f.detected_ns.iter().all(|d| d.is_some())
                    && !f.detected_ns.is_empty()
                {
                    f.detected_ns
                        .iter()
                        .flatten()
                        .map(|d| d.saturating_sub(injected) as f64 / 1e6)
                        .reduce(f64::max)
                } else {
                    None
                },
                recaged_after_s: f
                    .recaged_ns
                    .map(|r| r.saturating_sub(injected) as f64 / 1e9),
                caged_throughout: f.injected_ns.is_some() && f.caged_throughout,
                object_moved_before_recaged_m: f.injected_ns.map(|_| f.max_moved),
            }
        })
        .collect();

    let processes: Vec<ProcessEntry> = supervisor
        .children()
        .iter()
        .map(|c| ProcessEntry {
            name: c.name.clone(),
            pid: c.pid(),
            exit: c.exit.map_or("unknown".to_string(), |s| s.to_string()),
        })
        .collect();
    let final_distance =
        latest_world.map_or(f64::NAN, |w| (w.object_pose.position() - goal).length());
    let closure_held = unexcused_uncaged == 0 && closure.soundness_violations == 0;
    let exit_code = if outcome == Outcome::GoalReached && closure_held {
        0
    } else {
        1
    };
    let report = Report {
        outcome,
        exit_code,
        reason: if outcome == Outcome::GoalReached && !closure_held {
            format!("{reason}, but closure was not held throughout ({unexcused_uncaged} uncaged ticks, {} soundness violations)", closure.soundness_violations)
        } else {
            reason
        },
        run_id,
        wall_time_s: start.elapsed().as_secs_f64(),
        sim_time_s: latest_world.map_or(0.0, |w| w.sim_time_ns as f64 / 1e9),
        time_to_goal_s: time_to_goal,
        final_distance_to_goal_m: final_distance,
        closure,
        agents,
        latency: LatencyStats {
            truth_to_control_us: percentiles_us(&latency),
            samples: latency.len(),
            measured_at: "the launcher's Control subscriber, polled every 2 ms (an upper bound on what world-sim sees); SafeStop commands excluded".to_string(),
        },
        faults: fault_records,
        processes,
        leftover_shm,
        world_sim: read_json(out.join("world-sim.json")),
        vision_stub: None,
        scenario: serde_json::to_value(&resolved)?,
    };
    report.write(&out.join("report.json"))?;
    write_trace(&out.join("trace.csv"), n, &trace)?;
    if let Err(e) =
        crate::plots::trajectory_svg(&out.join("trajectory.svg"), &resolved, &object, &trace)
    {
        tracing::warn!("cannot draw trajectory.svg: {e}");
    }
    if let Err(e) = crate::plots::loops_svg(&out.join("loops.svg"), &report.agents) {
        tracing::warn!("cannot draw loops.svg: {e}");
    }
    if !quiet {
        print_summary(&report, &out);
    }
    Ok(exit_code)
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
