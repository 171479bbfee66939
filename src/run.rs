//! `caging run`: prepare the run folder, start the process group, loop (look, then decide the
//! outcome), stop and clean up, write the outputs (docs/architecture.md, section 7).

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use anyhow::Context;
use caging_core::Mode;
use caging_runtime::clock::monotonic_ns;
use caging_runtime::liveliness::{self, clean_stale_runs};
use caging_runtime::lockstep::{self, Follower, Role, Wake};
use caging_runtime::ports::Sample;
use caging_runtime::stats::{AgentStats, ProcessCpu, ThreadCpu, WorldSimStats, read_stats};
use caging_runtime::{
    AgentStatus, Control, Estimate, IpcNode, Limits, ResolvedScenario, RunNamespace, Subscriber,
    Topic, WorldState, create_node, shutdown,
};

use crate::faults::{FaultSchedule, FaultSpec, Injection};
use crate::group::{GroupPlan, agent_stats_path, running_agents, world_sim_stats_path};
use crate::monitor::{Monitor, monitor_every};
use crate::observation::{Look, Observation, RunEnd};
use crate::outcome::{InfraDeath, ProgressGuard, RunFacts, StuckWatch, decide};
use crate::outputs::{FolderLock, FolderLockError, print_summary, write_outputs};
use crate::placement::HostRole;
use crate::recording::{Recorder, RecordingSetup};
use crate::report::{CPU_FILE, CpuTable, Outcome, ProcessCpuRow, ProcessEntry, Report, RunMode};
use crate::supervisor::Supervisor;

/// The longest the launcher waits for a wake-up before it supervises, checks the outcome rules
/// and (lockstep) repeats READY anyway.
const SUPERVISE_EVERY: Duration = Duration::from_millis(20);

/// Lockstep: how long the launcher waits for a gate before it turns anyway.
const LOCKSTEP_POLL: Duration = Duration::from_millis(2);

pub struct RunOptions {
    pub resolved: ResolvedScenario,
    pub out: PathBuf,
    pub faults: Vec<FaultSpec>,
    pub quiet: bool,
    pub mode: RunMode,
    /// Lockstep: wall-clock wait for a due agent's answer before world-sim counts it lost.
    pub step_deadline_ms: u64,
    /// The children's tracing filter (their RUST_LOG).
    pub log_filter: String,
    /// A run over several hosts: this launcher's host (`None`: everything runs here).
    pub hosts: Option<HostRole>,
    /// Serve the run live over the Foxglove WebSocket protocol on this address (`--live`).
    pub live: Option<std::net::SocketAddr>,
}

/// Why `caging run` failed, by whose fault.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Nothing started: the run folder cannot be made or written.
    #[error("cannot create the run folder {path}")]
    RunFolder {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Nothing started: another command is writing into the run folder.
    #[error(transparent)]
    FolderInUse(#[from] crate::outputs::FolderLockError),
    /// The launcher itself failed.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

/// What every host's launcher does before it starts its part: refuse a scenario lockstep cannot
/// step, and remove what crashed runs left in /dev/shm.
pub fn preflight(options: &RunOptions) -> Result<(), RunError> {
    if options.mode == RunMode::Lockstep {
        lockstep::agent_period_ticks(&options.resolved).map_err(anyhow::Error::from)?;
    }
    clean_stale_runs();
    Ok(())
}

/// Runs the group on the main host (or the only one) to its end; returns the process exit code
/// (0, 1). Another host's part is [`crate::hosts::run_part`].
pub fn run(options: RunOptions) -> Result<i32, RunError> {
    preflight(&options)?;
    let _folder = prepare_folder(&options.out, &options.resolved)?;
    let mut live = Live::start(&options)?;
    let (outcome, reason) = loop {
        if let Some(end) = live.turn()? {
            break end;
        }
    };
    if !options.quiet {
        eprintln!("caging: stopping ({reason})");
    }
    let report = live.finish(outcome, reason)?;
    if !options.quiet {
        print_summary(&report, &options.out);
    }
    Ok(report.exit_code)
}

/// Makes the run folder with its `logs/` and `agents/` and writes the resolved scenario; the
/// folder is the run's while the returned lock lives.
pub(crate) fn prepare_folder(
    out: &Path,
    resolved: &ResolvedScenario,
) -> Result<FolderLock, RunError> {
    let folder_error = |source| RunError::RunFolder {
        path: out.to_path_buf(),
        source,
    };
    let lock = FolderLock::acquire(out).map_err(|e| match e {
        FolderLockError::Create { source, .. } => folder_error(source),
        in_use => RunError::FolderInUse(in_use),
    })?;
    std::fs::create_dir_all(out.join("logs")).map_err(folder_error)?;
    std::fs::create_dir_all(out.join("agents")).map_err(folder_error)?;
    std::fs::write(out.join("scenario.toml"), resolved.scenario.to_toml()).map_err(folder_error)?;
    Ok(lock)
}

/// The launcher's subscribers (fields drop in this order, the node last).
struct Ports {
    /// Lockstep: the launcher follows world-sim's gates (docs/architecture.md, section 3).
    gate: Option<Follower>,
    /// Realtime: world-sim notifies this after every monitored tick's WorldState.
    monitored_tick: Option<Wake>,
    estimates: Vec<Subscriber<Estimate>>,
    controls: Vec<Subscriber<Control>>,
    status: Subscriber<AgentStatus>,
    world: Subscriber<WorldState>,
    /// Owns the ports' shared memory: it goes last.
    _node: IpcNode,
}

impl Ports {
    fn open(
        namespace: &RunNamespace,
        robots: usize,
        lockstep: bool,
        rate_hz: f64,
    ) -> anyhow::Result<Self> {
        let limits = Limits::for_robots(robots as u32);
        let node = create_node(namespace, "caging-launcher")?;
        let world = Subscriber::create_recording(&node, namespace, Topic::WorldState, limits)?;
        let status = Subscriber::create_recording(&node, namespace, Topic::Status, limits)?;
        let controls = per_robot(&node, namespace, robots, limits, Topic::Control)?;
        let (gate, monitored_tick) = if lockstep {
            let gate = Follower::open(&node, namespace, Role::Launcher, rate_hz, limits)?;
            (Some(gate), None)
        } else {
            let wake = Wake::create(&node, namespace, lockstep::LAUNCHER_PARTICIPANT)?;
            (None, Some(wake))
        };
        let estimates = per_robot(&node, namespace, robots, limits, Topic::Estimate)?;
        Ok(Self {
            gate,
            monitored_tick,
            estimates,
            controls,
            status,
            world,
            _node: node,
        })
    }

    /// The samples received since the last call, in the order the monitor (and a replay of
    /// the recording) takes them: world states, estimates, statuses, controls.
    fn take_samples(&mut self, into: &mut Vec<Observation>) -> anyhow::Result<()> {
        self.world
            .for_each(|w| into.push(Observation::World(Box::new(*w))))?;
        for sub in &mut self.estimates {
            sub.for_each(|e| into.push(Observation::Estimate(Box::new(*e))))?;
        }
        self.status
            .for_each(|s| into.push(Observation::Status(*s)))?;
        for sub in &mut self.controls {
            sub.for_each(|c| into.push(Observation::Control(*c)))?;
        }
        Ok(())
    }
}

/// One recording subscriber per robot on `topic(i)`.
fn per_robot<T: Sample>(
    node: &IpcNode,
    namespace: &RunNamespace,
    robots: usize,
    limits: Limits,
    topic: fn(u32) -> Topic,
) -> anyhow::Result<Vec<Subscriber<T>>> {
    (0..robots as u32)
        .map(|i| {
            Ok(Subscriber::create_recording(
                node,
                namespace,
                topic(i),
                limits,
            )?)
        })
        .collect()
}

/// A running group and everything the launcher's loop keeps about it.
struct Live<'a> {
    options: &'a RunOptions,
    namespace: RunNamespace,
    ports: Ports,
    supervisor: Supervisor,
    monitor: Monitor,
    recorder: Recorder,
    schedule: FaultSchedule,
    start: Instant,
    /// Lockstep stamps are simulated time from tick 0.
    start_ns: u64,
    /// The run's clock at the last turn: stamp (ns) and seconds since the start.
    now_ns: u64,
    elapsed_s: f64,
    killed_by_us: Vec<String>,
    /// Lockstep: kill victims reaped at once, for the next turn's death handling.
    reaped_by_faults: Vec<(String, ExitStatus)>,
    /// world-sim or vision-stub died (the first of them), and when.
    infra_dead: Option<(String, Instant)>,
    last_progress: Instant,
    /// Lockstep: when simulated time last advanced.
    progress: ProgressGuard,
    /// The feasibility test's verdict by number of running agents (None: feasible), worked
    /// out once at the start; the last count it was printed for.
    infeasible: Vec<Option<String>>,
    feasibility_told: Option<usize>,
    /// Whether the team still gets anywhere (closing the cage or carrying the object).
    stuck: StuckWatch,
}

impl<'a> Live<'a> {
    fn start(options: &'a RunOptions) -> anyhow::Result<Self> {
        let resolved = &options.resolved;
        let lockstep = options.mode == RunMode::Lockstep;
        let run_id = match &options.hosts {
            Some(role) => role.run_id.clone(),
            None => RunNamespace::generate_run_id(),
        };
        let namespace = RunNamespace::new(&run_id)?;
        let run_id = namespace.run_id().to_string();
        let ports = Ports::open(
            &namespace,
            resolved.robot_count(),
            lockstep,
            resolved.scenario.world.rate_hz,
        )?;
        let supervisor = GroupPlan {
            launcher: std::env::current_exe()
                .context("cannot find the launcher's own executable")?,
            out: &options.out,
            run_id: &run_id,
            robots: resolved.robot_count(),
            lockstep,
            step_deadline_ms: options.step_deadline_ms,
            gate_every: monitor_every(resolved),
            log_filter: &options.log_filter,
            hosts: options.hosts.as_ref(),
        }
        .start(&options.faults)?;
        let start = Instant::now();
        let start_ns = if lockstep { 0 } else { monotonic_ns() };
        if !options.quiet {
            eprintln!(
                "caging: run {run_id} started: {} ({} robots), writing to {}",
                resolved.scenario.name,
                resolved.robot_count(),
                options.out.display()
            );
        }
        let recorder = open_recorder(options, &run_id, start_ns)?;
        Ok(Self {
            options,
            namespace,
            ports,
            supervisor,
            monitor: Monitor::new(resolved, &options.faults, options.mode).with_se2_worker(),
            recorder,
            schedule: FaultSchedule::new(&options.faults),
            start,
            start_ns,
            now_ns: start_ns,
            elapsed_s: 0.0,
            killed_by_us: Vec::new(),
            reaped_by_faults: Vec::new(),
            infra_dead: None,
            last_progress: Instant::now(),
            progress: ProgressGuard::new(Instant::now()),
            infeasible: (0..=resolved.robot_count())
                .map(|n| resolved.infeasible_reason(n))
                .collect(),
            feasibility_told: None,
            stuck: StuckWatch::for_scenario(resolved),
        })
    }

    fn lockstep(&self) -> bool {
        self.options.mode == RunMode::Lockstep
    }

    fn robots(&self) -> usize {
        self.options.resolved.robot_count()
    }

    /// One turn of the loop: look (realtime: when world-sim has published a monitored tick;
    /// lockstep: when world-sim waits at a gate, and only then, since what arrives between
    /// gates belongs to a tick still in progress), let world-sim go on, handle deaths, and
    /// decide. Without a wake-up a turn still comes every [`SUPERVISE_EVERY`] (world-sim
    /// stopped or died: the supervisor and the outcome rules go on); a signal ends the wait.
    fn turn(&mut self) -> anyhow::Result<Option<(Outcome, String)>> {
        let gate = match (&mut self.ports.gate, &self.ports.monitored_tick) {
            // Lockstep keeps its short slice: the gate's answer paces the whole group.
            (Some(follower), _) => follower.poll(LOCKSTEP_POLL)?,
            (None, Some(wake)) => {
                // A fault due before the next monitored tick ends the wait at its time.
                let elapsed_s = self.start.elapsed().as_secs_f64();
                let deadline =
                    self.schedule
                        .wait_deadline_ns(monotonic_ns(), elapsed_s, SUPERVISE_EVERY);
                wake.wait_until(deadline)?;
                None
            }
            (None, None) => {
                std::thread::sleep(SUPERVISE_EVERY);
                None
            }
        };
        let look = !self.lockstep() || gate.is_some();
        match (&self.ports.gate, &gate) {
            (Some(follower), Some(trigger)) => {
                self.now_ns = follower.now_ns(trigger);
                self.elapsed_s = self.now_ns as f64 / 1e9;
            }
            _ if self.lockstep() => {}
            _ => {
                self.now_ns = monotonic_ns();
                self.elapsed_s = self.start.elapsed().as_secs_f64();
            }
        }
        self.progress.note(self.elapsed_s, Instant::now());
        if look {
            self.look()?;
        }
        let running = running_agents(&self.supervisor, self.robots());
        if look {
            self.observe(&Observation::Look {
                now_ns: self.now_ns,
                look: Look::End {
                    running: running.clone(),
                },
            })?;
        }
        if let (Some(follower), Some(trigger)) = (&self.ports.gate, &gate) {
            follower.ack(trigger)?;
        }
        let unexpected_death = self.handle_exits();
        self.tell_feasibility(&running);
        self.watch_progress(&running);
        let outcome = decide(&self.facts(&running, unexpected_death)).map(|(outcome, reason)| {
            // A timeout says where the team stood, as `stuck` does.
            match (outcome, self.monitor.latest_world()) {
                (Outcome::Timeout, Some(w)) => {
                    let standing = self.stuck.standing(w.sim_time_ns as f64 / 1e9);
                    (outcome, format!("{reason}, {standing}"))
                }
                _ => (outcome, reason),
            }
        });
        self.print_progress(&running);
        Ok(outcome)
    }

    /// The first part of a look: its beginning, the faults due, the samples received.
    fn look(&mut self) -> anyhow::Result<()> {
        let now_ns = self.now_ns;
        self.observe(&Observation::Look {
            now_ns,
            look: Look::Begin { now_ns },
        })?;
        self.inject_due()?;
        let mut samples = Vec::new();
        self.ports.take_samples(&mut samples)?;
        for sample in &samples {
            self.observe(sample)?;
        }
        Ok(())
    }

    /// Hands one observation to the monitor and the recorder.
    fn observe(&mut self, observation: &Observation) -> anyhow::Result<()> {
        self.monitor.observe(observation);
        self.recorder
            .observe(observation)
            .context("writing the recording")
    }

    /// Injects the faults due by now.
    fn inject_due(&mut self) -> anyhow::Result<()> {
        let options = self.options;
        while let Some(due) = self.schedule.next_due(self.elapsed_s) {
            let target = &options.faults[due.fault].target;
            if let Some(signal) = due.injection.signal()
                && let Err(e) = self.supervisor.signal(target, signal)
            {
                tracing::warn!("fault on {target}: {e}");
            }
            if due.injection == Injection::Kill {
                self.killed_by_us.push(target.clone());
                // Lockstep: the victim is gone before the tick goes on, in every run.
                if self.lockstep()
                    && let Some(status) = self.supervisor.wait_exit(target, Duration::from_secs(2))
                {
                    self.reaped_by_faults.push((target.clone(), status));
                }
            }
            if !due.injection.starts_fault() {
                continue;
            }
            let running = running_agents(&self.supervisor, self.robots());
            self.observe(&Observation::Look {
                now_ns: self.now_ns,
                look: Look::FaultInjected {
                    fault: due.fault,
                    target: target.clone(),
                    running,
                },
            })?;
            if !options.quiet {
                eprintln!(
                    "caging: t={:.2}s injected {:?} on {target}",
                    self.elapsed_s, options.faults[due.fault].kind
                );
            }
        }
        Ok(())
    }

    /// Reaps the children that exited; returns the first agent that died unasked, with its
    /// exit status.
    fn handle_exits(&mut self) -> Option<(String, String)> {
        let mut exited = std::mem::take(&mut self.reaped_by_faults);
        exited.extend(self.supervisor.reap_exited());
        let mut unexpected = None;
        for (name, status) in exited {
            let _ = liveliness::clean_dead_nodes(&self.namespace);
            if name == "world-sim" || name == "vision-stub" {
                if !self.options.quiet {
                    eprintln!(
                        "caging: {name} died ({status}); waiting for every agent to reach SafeStop"
                    );
                }
                self.infra_dead.get_or_insert((name, Instant::now()));
            } else if !self.killed_by_us.contains(&name) {
                unexpected.get_or_insert((name, status.to_string()));
            } else if !self.options.quiet {
                eprintln!(
                    "caging: t={:.2}s {name} was killed and reaped; its resources are cleaned",
                    self.elapsed_s
                );
            }
        }
        unexpected
    }

    /// What the outcome rules look at, now. `running[i]`: agent i runs.
    fn facts(&self, running: &[bool], unexpected_death: Option<(String, String)>) -> RunFacts {
        let infra_death = self.infra_dead.as_ref().map(|(name, since)| {
            let statuses = self.monitor.statuses();
            let all_safe = (0..self.robots()).filter(|&i| running[i]).all(|i| {
                statuses[i]
                    .is_some_and(|s| s.mode == Mode::SafeStop as u8 && s.stamp_ns > self.start_ns)
            });
            InfraDeath {
                name: name.clone(),
                since: since.elapsed(),
                agents_safe: all_safe && self.monitor.all_detected(name),
            }
        });
        let uncaged_for_s = self
            .monitor
            .uncaged_since_s()
            .zip(self.monitor.latest_world())
            .map(|(since, w)| w.sim_time_ns as f64 / 1e9 - since);
        let agents_running = running.iter().filter(|r| **r).count();
        RunFacts {
            infeasible: self.infeasible.get(agents_running).cloned().flatten(),
            stuck: self
                .monitor
                .latest_world()
                .and_then(|w| self.stuck.stuck(w.sim_time_ns as f64 / 1e9)),
            goal_reached_s: self.monitor.goal_reached(),
            unexpected_death,
            infra_death,
            agents_running,
            faults_pending: !self.schedule.is_empty(),
            any_stalled: self.supervisor.children().iter().any(|c| c.stalled),
            uncaged_for_s,
            signalled: shutdown::termination_requested(),
            elapsed_s: self.elapsed_s,
            time_limit_s: self.options.resolved.scenario.time_limit_s,
            lockstep_stalled: self
                .lockstep()
                .then(|| self.progress.stalled(Instant::now())),
        }
    }

    /// Feeds the stuck watch what the monitor saw last (sim time, the object's distance to
    /// the goal, the agents' statuses).
    fn watch_progress(&mut self, running: &[bool]) {
        let Some(w) = self.monitor.latest_world() else {
            return;
        };
        let paused =
            self.infra_dead.is_some() || self.supervisor.children().iter().any(|c| c.stalled);
        let goal_m = (w.object_pose.position() - self.options.resolved.goal()).length();
        self.stuck.note(
            w.sim_time_ns as f64 / 1e9,
            goal_m,
            self.monitor.statuses(),
            running,
            paused,
        );
    }

    /// A progress line when a loss makes the team infeasible (at the start and after every
    /// loss the count changes).
    fn tell_feasibility(&mut self, running: &[bool]) {
        let n = running.iter().filter(|r| **r).count();
        if self.feasibility_told == Some(n) {
            return;
        }
        self.feasibility_told = Some(n);
        if let Some(Some(reason)) = self.infeasible.get(n)
            && !self.options.quiet
        {
            eprintln!("caging: t={:.2}s {reason}", self.elapsed_s);
        }
    }

    fn print_progress(&mut self, running: &[bool]) {
        if !self.options.quiet && self.last_progress.elapsed() > Duration::from_secs(1) {
            self.last_progress = Instant::now();
            if let Some(line) = self.monitor.progress_line(running) {
                eprintln!("{line}");
            }
        }
    }

    /// Stops and reaps the group, removes its shared memory, closes the recording and writes
    /// the outputs.
    fn finish(mut self, outcome: Outcome, reason: String) -> anyhow::Result<Report> {
        let options = self.options;
        // Each phase of the end is timed: the run's end is measured from the goal to exit.
        let ending = Instant::now();
        self.supervisor.stop_all(Duration::from_secs(3));
        let stopped = ending.elapsed();
        drop(self.ports);
        let _ = liveliness::remove_run(&self.namespace);
        let leftover_shm = liveliness::shm_entries(&self.namespace)
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let end = RunEnd {
            outcome,
            reason,
            run_id: self.namespace.run_id().to_string(),
            mode: options.mode,
            wall_time_s: self.start.elapsed().as_secs_f64(),
            processes: process_entries(&self.supervisor),
            leftover_shm,
        };
        let out = &options.out;
        let n = options.resolved.robot_count();
        let agents: Vec<Option<AgentStats>> = (0..n)
            .map(|i| stats_file(&agent_stats_path(out, i)))
            .collect();
        let world_sim: Option<WorldSimStats> = stats_file(&world_sim_stats_path(out));
        for i in 0..n {
            attach_file(
                &self.recorder,
                &agent_stats_path(out, i),
                &format!("agents/robot-{i}.json"),
            )?;
        }
        attach_file(&self.recorder, &world_sim_stats_path(out), "world-sim.json")?;
        let launcher_cpu = ProcessCpu::of_this_process();
        let cpu = cpu_table(&self.supervisor, &agents, world_sim.as_ref(), launcher_cpu);
        // Beside report.json, not in it: `caging report` rebuilds report.json from the
        // recording alone, so the table travels as an attachment of its own.
        cpu.write(&out.join(CPU_FILE))?;
        attach_file(&self.recorder, &out.join(CPU_FILE), CPU_FILE)?;
        let end_observation = Observation::End {
            now_ns: self.now_ns,
            end: end.clone(),
        };
        self.monitor.observe(&end_observation);
        self.recorder.observe(&end_observation)?;
        let gathered = ending.elapsed();
        self.recorder.finish()?;
        let recorded = ending.elapsed();
        let report = self
            .monitor
            .report(&options.resolved, &end, &agents, world_sim)?;
        let reported = ending.elapsed();
        write_outputs(out, &options.resolved, &report, self.monitor.trace())?;
        tracing::info!(
            stop_group_ms = stopped.as_millis() as u64,
            gather_stats_ms = (gathered - stopped).as_millis() as u64,
            close_recording_ms = (recorded - gathered).as_millis() as u64,
            report_ms = (reported - recorded).as_millis() as u64,
            write_outputs_ms = (ending.elapsed() - reported).as_millis() as u64,
            "the run's end"
        );
        Ok(report)
    }
}

/// The recording (served live too with `--live`), with the scenario and the fault list
/// attached.
fn open_recorder(options: &RunOptions, run_id: &str, start_ns: u64) -> anyhow::Result<Recorder> {
    let scenario = &options.resolved.scenario;
    let mode = format!("{:?}", options.mode).to_lowercase();
    let mut metadata = std::collections::BTreeMap::new();
    metadata.insert("run_id".to_string(), run_id.to_string());
    metadata.insert("scenario".to_string(), scenario.name.clone());
    metadata.insert("seed".to_string(), scenario.seed.to_string());
    metadata.insert("mode".to_string(), mode.clone());
    let path = options.out.join("run.mcap");
    let recorder = Recorder::create(RecordingSetup {
        path: &path,
        resolved: &options.resolved,
        start_ns,
        lockstep: options.mode == RunMode::Lockstep,
        metadata,
        live: options.live,
    })?;
    if let (Some(addr), Some(port)) = (options.live, recorder.live_port()) {
        // Printed even with --quiet: it is what the user asked for.
        eprintln!(
            "caging: live view on ws://{}:{port} (Foxglove: Open connection, Foxglove WebSocket)",
            addr.ip()
        );
    }
    recorder.log(format!(
        "run {run_id} started: {} ({} robots, seed {}, {mode})",
        scenario.name,
        options.resolved.robot_count(),
        scenario.seed
    ))?;
    recorder.attach(
        "scenario.toml",
        "application/toml",
        scenario.to_toml().as_bytes(),
    )?;
    recorder.attach(
        "faults.json",
        "application/json",
        &serde_json::to_vec_pretty(&options.faults)?,
    )?;
    Ok(recorder)
}

/// Each child's CPU time as `wait4` gave it when it was reaped, with its threads from its stats
/// file where it wrote one, and the launcher's own.
fn cpu_table(
    supervisor: &Supervisor,
    agents: &[Option<AgentStats>],
    world_sim: Option<&WorldSimStats>,
    launcher: ProcessCpu,
) -> CpuTable {
    let threads_of = |name: &str| -> Vec<ThreadCpu> {
        let reported = if name == "world-sim" {
            world_sim.and_then(|w| w.cpu.as_ref())
        } else {
            agents
                .iter()
                .flatten()
                .find(|a| a.name == name)
                .and_then(|a| a.cpu.as_ref())
        };
        reported.map(|c| c.threads.clone()).unwrap_or_default()
    };
    let mut processes: Vec<ProcessCpuRow> = supervisor
        .children()
        .iter()
        .filter_map(|c| {
            let (user_s, system_s) = c.cpu_s?;
            Some(ProcessCpuRow {
                name: c.name.clone(),
                user_s,
                system_s,
                threads: threads_of(&c.name),
            })
        })
        .collect();
    processes.push(ProcessCpuRow {
        name: "launcher".to_string(),
        user_s: launcher.user_s,
        system_s: launcher.system_s,
        threads: launcher.threads,
    });
    let group_total_s: f64 = processes.iter().map(|p| p.user_s + p.system_s).sum();
    let sim_time_s = world_sim.map_or(0.0, |w| w.sim_time_s);
    CpuTable {
        processes,
        group_total_s,
        group_per_sim_s: (sim_time_s > 0.0).then(|| group_total_s / sim_time_s),
    }
}

pub(crate) fn process_entries(supervisor: &Supervisor) -> Vec<ProcessEntry> {
    supervisor
        .children()
        .iter()
        .map(|c| ProcessEntry {
            name: c.name.clone(),
            pid: c.pid(),
            exit: c.exit.map_or("unknown".to_string(), |s| s.to_string()),
        })
        .collect()
}

/// A child's stats file; `None` when it wrote none (it was killed) or it does not read.
fn stats_file<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    if !path.exists() {
        return None;
    }
    match read_stats(path) {
        Ok(stats) => Some(stats),
        Err(e) => {
            tracing::warn!("{:#}", anyhow::Error::new(e));
            None
        }
    }
}

/// Attaches a child's stats file to the recording, if it wrote one.
fn attach_file(recorder: &Recorder, path: &Path, name: &str) -> anyhow::Result<()> {
    if let Ok(bytes) = std::fs::read(path) {
        recorder.attach(name, "application/json", &bytes)?;
    }
    Ok(())
}
