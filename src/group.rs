//! The run's children and their command lines (docs/architecture.md, sections 1 and 7):
//! world-sim, vision-stub and one robot-agent per robot, each started as
//! `caging <process> ...` from the launcher's own executable, logging to `logs/<name>.log`.
//! In a run over several hosts ([`crate::placement`]) only this host's processes are started, and
//! its bridge beside them.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::faults::{FaultKind, FaultSpec};
use crate::monitor::robot_index;
use crate::placement::{HostRole, Process, bridge_executable};
use crate::supervisor::Supervisor;

/// Where agent `i` writes its stats at exit.
pub fn agent_stats_path(out: &Path, i: usize) -> PathBuf {
    out.join("agents").join(format!("robot-{i}.json"))
}

/// Where world-sim writes its stats at exit.
pub fn world_sim_stats_path(out: &Path) -> PathBuf {
    out.join("world-sim.json")
}

/// Everything the children's command lines are made of.
pub struct GroupPlan<'a> {
    /// The executable the children are started from (the launcher's own).
    pub launcher: PathBuf,
    /// The run folder; the resolved scenario is in its `scenario.toml`.
    pub out: &'a Path,
    pub run_id: &'a str,
    pub robots: usize,
    pub lockstep: bool,
    /// Lockstep: world-sim's wait for a due agent (ms).
    pub step_deadline_ms: u64,
    /// Lockstep: world-sim stops at a gate for the launcher every this many ticks.
    pub gate_every: u64,
    /// The children's tracing filter (their RUST_LOG).
    pub log_filter: &'a str,
    /// A run over several hosts: this host's part (`None`: everything runs here).
    pub hosts: Option<&'a HostRole>,
}

impl GroupPlan<'_> {
    /// Starts world-sim, vision-stub and the agents, in that order (those placed on this
    /// host), then this host's bridge when the run spans hosts.
    pub fn start(&self, faults: &[FaultSpec]) -> anyhow::Result<Supervisor> {
        let here = |p: Process| self.hosts.is_none_or(|role| role.runs_here(p));
        let bridge = self
            .hosts
            .map(|role| {
                bridge_executable(&self.launcher)
                    .map(|exe| role.bridge_command(&exe, self.out, self.robots))
            })
            .transpose()?;
        let mut supervisor = Supervisor::new();
        if here(Process::WorldSim) {
            supervisor.spawn("world-sim", self.world_sim(), self.log_file("world-sim"))?;
        }
        if here(Process::VisionStub) {
            supervisor.spawn(
                "vision-stub",
                self.vision_stub(faults),
                self.log_file("vision-stub"),
            )?;
        }
        for i in (0..self.robots).filter(|&i| here(Process::Robot(i))) {
            let name = format!("robot-{i}");
            supervisor.spawn(&name, self.agent(i), self.log_file(&name))?;
        }
        if let Some(mut bridge) = bridge {
            bridge.env("RUST_LOG", self.log_filter);
            supervisor.spawn("bridge", bridge, self.log_file("bridge"))?;
        }
        Ok(supervisor)
    }

    fn log_file(&self, name: &str) -> Option<std::fs::File> {
        std::fs::File::create(self.out.join("logs").join(format!("{name}.log")))
            .inspect_err(|e| tracing::warn!("cannot create {name}'s log file: {e}"))
            .ok()
    }

    fn command(&self, process: &str) -> Command {
        let mut c = Command::new(&self.launcher);
        c.arg(process)
            .arg("--scenario")
            .arg(self.out.join("scenario.toml"))
            .arg("--run-id")
            .arg(self.run_id)
            .env("RUST_LOG", self.log_filter);
        if self.lockstep {
            c.arg("--lockstep");
        }
        c
    }

    pub fn world_sim(&self) -> Command {
        let mut c = self.command("world-sim");
        c.arg("--stats-out").arg(world_sim_stats_path(self.out));
        if self.lockstep {
            c.arg("--step-deadline-ms")
                .arg(self.step_deadline_ms.to_string())
                .arg("--gate-every")
                .arg(self.gate_every.to_string());
        }
        c
    }

    /// vision-stub, told of every corruption fault (it injects them itself).
    pub fn vision_stub(&self, faults: &[FaultSpec]) -> Command {
        let mut c = self.command("vision-stub");
        for f in faults.iter().filter(|f| f.kind == FaultKind::Corrupt) {
            let i = robot_index(&f.target).unwrap_or(0);
            c.arg("--corrupt")
                .arg(format!("{i}@{}:{}", f.at_s, f.duration_s.unwrap_or(1.0)));
        }
        c
    }

    pub fn agent(&self, i: usize) -> Command {
        let mut c = self.command("robot-agent");
        c.arg("--robot")
            .arg(i.to_string())
            .arg("--stats-out")
            .arg(agent_stats_path(self.out, i));
        c
    }
}

/// `[i]`: agent i's process is running and not stopped. An agent this launcher did not start
/// runs on another host: the launcher cannot see its process and counts it running (its
/// teammates judge it by its heartbeats, as they judge every agent).
pub fn running_agents(supervisor: &Supervisor, robots: usize) -> Vec<bool> {
    (0..robots)
        .map(|i| {
            supervisor
                .find(&format!("robot-{i}"))
                .is_none_or(|c| c.running() && !c.stalled)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(c: &Command) -> Vec<String> {
        c.get_args()
            .map(|a| a.to_string_lossy().to_string())
            .collect()
    }

    fn plan(out: &Path, lockstep: bool) -> GroupPlan<'_> {
        GroupPlan {
            launcher: PathBuf::from("/bin/caging"),
            out,
            run_id: "r1x2",
            robots: 3,
            lockstep,
            step_deadline_ms: 250,
            gate_every: 10,
            log_filter: "debug",
            hosts: None,
        }
    }

    #[test]
    fn every_child_gets_the_scenario_the_run_id_and_the_log_level() {
        let out = Path::new("/runs/a");
        let plan = plan(out, false);
        for c in [plan.world_sim(), plan.vision_stub(&[]), plan.agent(2)] {
            let a = args(&c);
            assert_eq!(
                &a[1..5],
                ["--scenario", "/runs/a/scenario.toml", "--run-id", "r1x2"]
            );
            assert!(!a.contains(&"--lockstep".to_string()), "{a:?}");
            let env: Vec<_> = c.get_envs().collect();
            assert_eq!(
                env,
                [(
                    std::ffi::OsStr::new("RUST_LOG"),
                    Some(std::ffi::OsStr::new("debug"))
                )]
            );
        }
        assert_eq!(
            args(&plan.agent(2))[5..],
            ["--robot", "2", "--stats-out", "/runs/a/agents/robot-2.json"]
        );
        assert_eq!(
            args(&plan.world_sim())[5..],
            ["--stats-out", "/runs/a/world-sim.json"]
        );
    }

    #[test]
    fn lockstep_children_get_the_flag_and_world_sim_its_deadline_and_gate() {
        let out = Path::new("/runs/a");
        let a = args(&plan(out, true).world_sim());
        assert_eq!(
            a[5..],
            [
                "--lockstep",
                "--stats-out",
                "/runs/a/world-sim.json",
                "--step-deadline-ms",
                "250",
                "--gate-every",
                "10"
            ]
        );
    }

    #[test]
    fn vision_stub_is_told_of_each_corruption_and_nothing_else() {
        let faults = [
            FaultSpec {
                kind: FaultKind::Corrupt,
                target: "robot-1".to_string(),
                at_s: 8.0,
                duration_s: Some(1.5),
            },
            FaultSpec {
                kind: FaultKind::Kill,
                target: "robot-0".to_string(),
                at_s: 3.0,
                duration_s: None,
            },
        ];
        let out = Path::new("/runs/a");
        let a = args(&plan(out, false).vision_stub(&faults));
        assert_eq!(a[5..], ["--corrupt", "1@8:1.5"]);
    }
}
