//! Which process of a run runs on which host (`caging run --hosts`), what each host's bridge
//! carries (docs/architecture.md, section 1.1), and how the launcher starts that bridge.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A process of the run that has a place.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Process {
    WorldSim,
    VisionStub,
    Robot(usize),
}

impl std::fmt::Display for Process {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Process::WorldSim => f.write_str("world-sim"),
            Process::VisionStub => f.write_str("vision-stub"),
            Process::Robot(i) => write!(f, "robot-{i}"),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlacementError {
    #[error(
        "--hosts entry {entry:?} is not HOST=PROCESS,...: e.g. \
         A=world-sim,vision-stub;B=robot-0..2;C=robot-3..5"
    )]
    Entry { entry: String },
    #[error("host name {host:?} is invalid: use 1 to 16 characters from [A-Za-z0-9_-]")]
    HostName { host: String },
    #[error(
        "--hosts: {process:?} is not a process: use world-sim, vision-stub, robot-<i> or \
         robot-<i>..<j>"
    )]
    Process { process: String },
    #[error("--hosts: robot-{robot} is beyond the scenario's {robots} robots")]
    RobotOutOfRange { robot: usize, robots: usize },
    #[error("--hosts places {process} twice")]
    Twice { process: String },
    #[error("--hosts places host {host} twice")]
    HostTwice { host: String },
    #[error("--hosts does not place {process}")]
    Missing { process: String },
    #[error("--host {host} is not one of the hosts --hosts names ({known})")]
    UnknownHost { host: String, known: String },
}

/// Which process runs on which host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Placement {
    hosts: Vec<(String, BTreeSet<Process>)>,
    robots: usize,
}

impl Placement {
    /// Parses `A=world-sim,vision-stub;B=robot-0..2;C=robot-3..5` for a run of `robots`.
    pub fn parse(text: &str, robots: usize) -> Result<Self, PlacementError> {
        let mut hosts: Vec<(String, BTreeSet<Process>)> = Vec::new();
        let mut placed = BTreeSet::new();
        for entry in text.split(';').map(str::trim).filter(|e| !e.is_empty()) {
            let (host, processes) = entry.split_once('=').ok_or(PlacementError::Entry {
                entry: entry.to_string(),
            })?;
            let host = host.trim();
            let valid = !host.is_empty()
                && host.len() <= 16
                && host
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
            if !valid {
                return Err(PlacementError::HostName {
                    host: host.to_string(),
                });
            }
            if hosts.iter().any(|(h, _)| h == host) {
                return Err(PlacementError::HostTwice {
                    host: host.to_string(),
                });
            }
            let mut set = BTreeSet::new();
            for name in processes
                .split(',')
                .map(str::trim)
                .filter(|p| !p.is_empty())
            {
                for process in parse_processes(name, robots)? {
                    if !placed.insert(process) {
                        return Err(PlacementError::Twice {
                            process: process.to_string(),
                        });
                    }
                    set.insert(process);
                }
            }
            hosts.push((host.to_string(), set));
        }
        if hosts.is_empty() {
            return Err(PlacementError::Entry {
                entry: text.to_string(),
            });
        }
        let every = [Process::WorldSim, Process::VisionStub]
            .into_iter()
            .chain((0..robots).map(Process::Robot));
        for process in every {
            if !placed.contains(&process) {
                return Err(PlacementError::Missing {
                    process: process.to_string(),
                });
            }
        }
        Ok(Self { hosts, robots })
    }

    pub fn host_names(&self) -> impl Iterator<Item = &str> {
        self.hosts.iter().map(|(h, _)| h.as_str())
    }

    /// `host` if the placement names it.
    pub fn check_host(&self, host: &str) -> Result<(), PlacementError> {
        if self.hosts.iter().any(|(h, _)| h == host) {
            Ok(())
        } else {
            Err(PlacementError::UnknownHost {
                host: host.to_string(),
                known: self.host_names().collect::<Vec<_>>().join(", "),
            })
        }
    }

    pub fn host_of(&self, process: Process) -> &str {
        self.hosts
            .iter()
            .find(|(_, set)| set.contains(&process))
            .map_or("", |(h, _)| h.as_str())
    }

    /// The host of world-sim: its launcher monitors and reports the run.
    pub fn main_host(&self) -> &str {
        self.host_of(Process::WorldSim)
    }

    pub fn runs_on(&self, host: &str, process: Process) -> bool {
        self.host_of(process) == host
    }

    pub fn local_robots(&self, host: &str) -> Vec<usize> {
        (0..self.robots)
            .filter(|&i| self.runs_on(host, Process::Robot(i)))
            .collect()
    }

    /// The routes `host`'s bridge carries out (published here, consumed elsewhere) and in
    /// (published elsewhere, consumed here), by the bridge's route names. The main host
    /// consumes everything: its launcher monitors and records every topic.
    pub fn routes(&self, host: &str) -> (Vec<String>, Vec<String>) {
        let main = self.main_host();
        let world = self.host_of(Process::WorldSim);
        let vision = self.host_of(Process::VisionStub);
        let robot = |i| self.host_of(Process::Robot(i));
        // (route, publishing hosts, consuming hosts)
        let mut topics: Vec<(String, Vec<&str>, Vec<&str>)> =
            vec![("world_state".to_string(), vec![world], vec![vision, main])];
        for i in 0..self.robots {
            topics.push((format!("estimate/{i}"), vec![vision], vec![robot(i), main]));
            topics.push((format!("control/{i}"), vec![robot(i)], vec![world, main]));
        }
        let agents: Vec<&str> = (0..self.robots).map(robot).collect();
        let mut status_consumers = agents.clone();
        status_consumers.push(main);
        // world-sim's dead-node watcher sees only its own host's nodes: agents elsewhere learn
        // from it who died there, and judge other hosts' agents by their heartbeats.
        topics.push(("deaths".to_string(), vec![world], agents.clone()));
        topics.push(("status".to_string(), agents, status_consumers));
        let (mut out, mut inbound) = (Vec::new(), Vec::new());
        for (route, publishers, consumers) in topics {
            let here = publishers.contains(&host);
            if here && consumers.iter().any(|c| *c != host) {
                out.push(route.clone());
            }
            if consumers.contains(&host) && publishers.iter().any(|p| *p != host) {
                inbound.push(route);
            }
        }
        (out, inbound)
    }
}

fn parse_processes(name: &str, robots: usize) -> Result<Vec<Process>, PlacementError> {
    let bad = || PlacementError::Process {
        process: name.to_string(),
    };
    match name {
        "world-sim" => return Ok(vec![Process::WorldSim]),
        "vision-stub" => return Ok(vec![Process::VisionStub]),
        _ => {}
    }
    let spec = name.strip_prefix("robot-").ok_or_else(bad)?;
    let (first, last) = match spec.split_once("..") {
        Some((a, b)) => (a, b),
        None => (spec, spec),
    };
    let first: usize = first.parse().map_err(|_| bad())?;
    let last: usize = last.parse().map_err(|_| bad())?;
    if first > last {
        return Err(bad());
    }
    if last >= robots {
        return Err(PlacementError::RobotOutOfRange {
            robot: last,
            robots,
        });
    }
    Ok((first..=last).map(Process::Robot).collect())
}

/// This launcher's part in a run spread over hosts (`caging run --hosts ... --host ...`).
#[derive(Debug, Clone)]
pub struct HostRole {
    pub placement: Placement,
    pub host: String,
    /// Shared by every host's launcher.
    pub run_id: String,
    /// Zenoh endpoints this host's bridge listens on and connects to.
    pub listen: Vec<String>,
    pub connect: Vec<String>,
}

impl HostRole {
    pub fn is_main(&self) -> bool {
        self.placement.main_host() == self.host
    }

    pub fn runs_here(&self, process: Process) -> bool {
        self.placement.runs_on(&self.host, process)
    }

    /// The bridge's command line: its routes, endpoints and counters file.
    pub fn bridge_command(&self, bridge: &Path, out: &Path, robots: usize) -> Command {
        let mut c = Command::new(bridge);
        c.arg("run")
            .args(["--run-id", &self.run_id, "--host", &self.host])
            .args(["--robots", &robots.to_string()]);
        let (out_routes, in_routes) = self.placement.routes(&self.host);
        for r in out_routes {
            c.args(["--out", &r]);
        }
        for r in in_routes {
            c.args(["--in", &r]);
        }
        for i in self.placement.local_robots(&self.host) {
            c.args(["--local-robot", &i.to_string()]);
        }
        for e in &self.listen {
            c.args(["--listen", e]);
        }
        for e in &self.connect {
            c.args(["--connect", e]);
        }
        c.arg(if self.is_main() {
            "--announce-end"
        } else {
            "--exit-on-end"
        });
        c.arg("--stats-out").arg(bridge_stats_path(out, &self.host));
        c
    }
}

/// Where a host's bridge writes its counters.
pub fn bridge_stats_path(out: &Path, host: &str) -> PathBuf {
    out.join(format!("bridge-{host}.json"))
}

/// The bridge executable, beside `launcher` (as cargo builds and installs it).
pub fn bridge_executable(launcher: &Path) -> anyhow::Result<PathBuf> {
    let path = launcher.with_file_name("caging-bridge");
    anyhow::ensure!(
        path.is_file(),
        "the bridge executable {} is missing: a run over several hosts needs `caging-bridge` \
         beside `caging` (cargo build -p caging-bridge, or cargo install --path bridge)",
        path.display()
    );
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC: &str = "A=world-sim,vision-stub;B=robot-0..2;C=robot-3..5";

    #[test]
    fn a_placement_names_every_process_once() {
        let p = Placement::parse(SPEC, 6).unwrap();
        assert_eq!(p.main_host(), "A");
        assert_eq!(p.local_robots("B"), [0, 1, 2]);
        assert_eq!(p.host_of(Process::Robot(4)), "C");
        assert!(p.runs_on("A", Process::VisionStub));
    }

    #[test]
    fn bad_placements_are_refused_naming_what_is_wrong() {
        let cases = [
            (
                "A=world-sim,vision-stub;B=robot-0..2",
                6,
                "does not place robot-3",
            ),
            ("A=world-sim,vision-stub,robot-0;B=robot-0..5", 6, "twice"),
            ("A=world-sim,vision-stub;B=robot-0..6", 6, "beyond"),
            ("A=world-sim,vision-stub;B=robot-x", 6, "not a process"),
            ("A=world-sim,vision-stub;B robot-0", 1, "HOST=PROCESS"),
            ("A/1=world-sim,vision-stub,robot-0", 1, "host name"),
            ("A=world-sim;A=vision-stub,robot-0", 1, "host A twice"),
        ];
        for (spec, robots, expected) in cases {
            let err = Placement::parse(spec, robots).unwrap_err().to_string();
            assert!(err.contains(expected), "{spec}: {err}");
        }
        let p = Placement::parse(SPEC, 6).unwrap();
        assert!(
            p.check_host("D")
                .unwrap_err()
                .to_string()
                .contains("A, B, C")
        );
    }

    #[test]
    fn each_host_carries_what_it_publishes_for_others_and_what_it_needs() {
        let p = Placement::parse(SPEC, 6).unwrap();
        let (out, inbound) = p.routes("A");
        assert!(!out.contains(&"world_state".to_string()), "{out:?}");
        assert!(out.contains(&"estimate/0".to_string()) && out.contains(&"estimate/5".to_string()));
        assert!(out.contains(&"deaths".to_string()), "{out:?}");
        assert!(
            inbound.contains(&"control/3".to_string()) && inbound.contains(&"status".to_string())
        );
        assert!(!inbound.contains(&"deaths".to_string()), "{inbound:?}");
        let (out, inbound) = p.routes("B");
        assert_eq!(
            out,
            ["control/0", "control/1", "control/2", "status"].map(String::from)
        );
        assert_eq!(
            inbound,
            ["estimate/0", "estimate/1", "estimate/2", "deaths", "status"].map(String::from)
        );
    }

    #[test]
    fn the_world_state_crosses_when_vision_runs_elsewhere() {
        let p = Placement::parse("A=world-sim,robot-0;V=vision-stub", 1).unwrap();
        assert_eq!(p.routes("A").0, ["world_state".to_string()]);
        assert!(p.routes("V").1.contains(&"world_state".to_string()));
        assert!(p.routes("V").0.contains(&"estimate/0".to_string()));
    }

    #[test]
    fn the_bridge_is_told_its_routes_endpoints_and_role() {
        let role = HostRole {
            placement: Placement::parse(SPEC, 6).unwrap(),
            host: "C".into(),
            run_id: "hosts1".into(),
            listen: vec!["tcp/10.0.0.3:7447".into()],
            connect: vec!["tcp/10.0.0.1:7447".into()],
        };
        let c = role.bridge_command(Path::new("/bin/caging-bridge"), Path::new("/runs/c"), 6);
        let args: Vec<String> = c
            .get_args()
            .map(|a| a.to_string_lossy().to_string())
            .collect();
        let text = args.join(" ");
        assert!(
            text.starts_with("run --run-id hosts1 --host C --robots 6 --out control/3"),
            "{text}"
        );
        assert!(
            text.contains("--in estimate/5 --in deaths --in status --local-robot 3"),
            "{text}"
        );
        assert!(
            text.contains("--listen tcp/10.0.0.3:7447 --connect tcp/10.0.0.1:7447 --exit-on-end"),
            "{text}"
        );
        assert!(
            text.ends_with("--stats-out /runs/c/bridge-C.json"),
            "{text}"
        );
    }
}
