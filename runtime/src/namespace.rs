//! A run's iceoryx2 namespace: one run id gives one prefix and one root directory, and every
//! service name of the run is derived here, so two runs on one machine never see each other.

use std::path::PathBuf;

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, Path, SemanticString, ServiceName};

/// Where every run's iceoryx2 root directories live (node and service descriptors).
pub const ROOT_BASE: &str = "/tmp/caging-iox2";

const MAX_RUN_ID_LEN: usize = 40;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NamespaceError {
    #[error(
        "run id {run_id:?} is invalid: use 1 to {MAX_RUN_ID_LEN} characters from [A-Za-z0-9_-]"
    )]
    InvalidRunId { run_id: String },
    #[error("iceoryx2 rejected the derived {what} {value:?}")]
    Rejected { what: &'static str, value: String },
}

/// The topics of a run. Service names exist only here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// Ground truth from world-sim.
    WorldState,
    /// Robot i's estimate from vision-stub.
    Estimate(u32),
    /// Robot i's command to world-sim.
    Control(u32),
    /// Every agent's status; one service with one publisher per agent.
    Status,
    /// Lockstep acknowledgements ([`crate::samples::StepAck`]) of one stage.
    Lockstep(Stage),
    /// Who is dead: the host's one dead-node watcher (world-sim's scan thread) publishes a
    /// [`crate::samples::StepAck`] after every scan, `lost_mask` the agents found dead.
    Deaths,
}

/// Who acknowledges a lockstep tick, on a service of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Vision,
    Agents,
    /// world-sim waiting at the launcher's gate.
    World,
    Launcher,
}

impl Topic {
    pub fn service_name(&self) -> String {
        match self {
            Topic::WorldState => "caging/world_state".to_string(),
            Topic::Estimate(i) => format!("caging/estimate/{i}"),
            Topic::Control(i) => format!("caging/control/{i}"),
            Topic::Status => "caging/status".to_string(),
            Topic::Lockstep(stage) => format!("caging/lockstep/{stage:?}").to_lowercase(),
            Topic::Deaths => "caging/deaths".to_string(),
        }
    }
}

/// One run's isolated iceoryx2 world.
#[derive(Debug, Clone)]
pub struct RunNamespace {
    run_id: String,
    config: Config,
}

impl RunNamespace {
    pub fn new(run_id: &str) -> Result<Self, NamespaceError> {
        let valid = !run_id.is_empty()
            && run_id.len() <= MAX_RUN_ID_LEN
            && run_id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !valid {
            return Err(NamespaceError::InvalidRunId {
                run_id: run_id.to_string(),
            });
        }
        let mut config = Config::default();
        let prefix = Self::prefix_for(run_id);
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|_| NamespaceError::Rejected {
                what: "prefix",
                value: prefix.clone(),
            })?;
        let root = format!("{ROOT_BASE}/{run_id}/");
        let root_path = Path::new(root.as_bytes()).map_err(|_| NamespaceError::Rejected {
            what: "root path",
            value: root.clone(),
        })?;
        config.global.set_root_path(&root_path);
        Ok(Self {
            run_id: run_id.to_string(),
            config,
        })
    }

    /// A fresh run id, unique on this machine: pid plus monotonic nanoseconds.
    pub fn generate_run_id() -> String {
        format!("r{}x{:x}", std::process::id(), crate::clock::monotonic_ns())
    }

    /// The PID of the launcher that made `run_id` with [`RunNamespace::generate_run_id`], or
    /// `None` for a run id of another form.
    pub fn launcher_pid(run_id: &str) -> Option<u32> {
        run_id.strip_prefix('r')?.split('x').next()?.parse().ok()
    }

    fn prefix_for(run_id: &str) -> String {
        format!("cg_{run_id}_")
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The file-name prefix of every shared-memory object of this run (in `/dev/shm`).
    pub fn prefix(&self) -> String {
        Self::prefix_for(&self.run_id)
    }

    /// The directory iceoryx2 keeps this run's node and service descriptors in.
    pub fn root_dir(&self) -> PathBuf {
        PathBuf::from(format!("{ROOT_BASE}/{}", self.run_id))
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    pub fn service_name(&self, topic: Topic) -> Result<ServiceName, NamespaceError> {
        self.named_service(topic.service_name())
    }

    /// The event service that wakes `participant` (`world`, `vision`, `launcher`, `robot-<i>`).
    pub fn wake_service_name(&self, participant: &str) -> Result<ServiceName, NamespaceError> {
        self.named_service(format!("caging/wake/{participant}"))
    }

    fn named_service(&self, name: String) -> Result<ServiceName, NamespaceError> {
        ServiceName::new(&name).map_err(|_| NamespaceError::Rejected {
            what: "service name",
            value: name,
        })
    }
}

/// The default run folder: `runs/<UTC timestamp>-<scenario name>`.
pub fn default_run_dir(scenario_name: &str) -> PathBuf {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_with_path_characters_are_rejected() {
        for bad in ["", "a/b", "../x", "with space", &"x".repeat(41)] {
            assert!(matches!(
                RunNamespace::new(bad),
                Err(NamespaceError::InvalidRunId { .. })
            ));
        }
    }

    #[test]
    fn each_run_gets_its_own_prefix_and_root() {
        let a = RunNamespace::new("alpha").unwrap();
        let b = RunNamespace::new("beta").unwrap();
        assert_ne!(a.prefix(), b.prefix());
        assert_ne!(a.root_dir(), b.root_dir());
        assert_ne!(a.config().global.prefix, b.config().global.prefix);
    }

    #[test]
    fn generated_run_ids_are_valid_and_distinct() {
        let a = RunNamespace::generate_run_id();
        let b = RunNamespace::generate_run_id();
        assert_ne!(a, b);
        assert!(RunNamespace::new(&a).is_ok());
        assert_eq!(RunNamespace::launcher_pid(&a), Some(std::process::id()));
        assert_eq!(RunNamespace::launcher_pid("alpha"), None);
    }
}
