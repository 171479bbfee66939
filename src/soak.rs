//! `caging soak`: many seeded `--chaos` runs, one after another, each a real process group;
//! prints the success rate, the worst detection time and anything left behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::report::{Outcome, ProcessEntry, Report, RunMode};

#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// Scenario to soak (needs at least 3 + K robots).
    #[arg(long, default_value = "scenarios/pentagon-5.toml")]
    pub scenario: PathBuf,
    /// Number of trials; trial k uses chaos seed k.
    #[arg(long, default_value_t = 50)]
    pub trials: u64,
    /// Agents killed per trial.
    #[arg(long, default_value_t = 1)]
    pub kills: usize,
    /// Folder for the trials' run folders and soak.json.
    #[arg(long, default_value = "runs/soak")]
    pub out: PathBuf,
    /// Run the trials in realtime (kills land on the wall clock) or lockstep (each trial
    /// replays exactly; detection times are then simulated).
    #[arg(long, value_enum, default_value_t = RunMode::Realtime)]
    pub mode: RunMode,
}

#[derive(Debug, Serialize)]
struct Trial {
    seed: u64,
    exit_code: Option<i32>,
    /// The report's outcome, or "no report".
    outcome: String,
    #[serde(skip)]
    goal_reached: bool,
    caged_throughout: bool,
    worst_detection_ms: Option<f64>,
    hung: bool,
    leftover_shm: Vec<String>,
    leftover_processes: Vec<String>,
}

impl Trial {
    /// The goal was reached with the object caged throughout every fault.
    fn succeeded(&self) -> bool {
        self.goal_reached && self.caged_throughout
    }
}

#[derive(Debug, Serialize)]
struct Summary {
    mode: RunMode,
    scenario: String,
    trials: u64,
    kills_per_trial: usize,
    successes: u64,
    success_rate: f64,
    hangs: u64,
    worst_detection_ms: Option<f64>,
    leftovers: u64,
    runs: Vec<Trial>,
}

/// The outcome as report.json spells it.
fn outcome_name(outcome: Outcome) -> String {
    serde_json::to_value(outcome)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

pub(crate) fn process_alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "))
}

pub(crate) fn shm_with_prefix(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// What a finished run left behind: its shared-memory files and its still-living processes.
pub(crate) fn leftovers(run_id: &str, processes: &[ProcessEntry]) -> (Vec<String>, Vec<String>) {
    let shm = shm_with_prefix(&format!("cg_{run_id}_"));
    let alive = processes
        .iter()
        .filter(|p| process_alive(p.pid))
        .map(|p| p.name.clone())
        .collect();
    (shm, alive)
}

/// Lockstep runs this many times slower than real time at the most before the parent gives up
/// on its `caging run` child (see [`hang_limit`]).
const LOCKSTEP_BACKSTOP_SLOWDOWN: f64 = 100.0;

/// How long a `caging run` child may take before it counts as hung and is killed: a realtime
/// run ends by its time limit; a lockstep run ends itself when its simulated time stands still
/// (`outcome::LOCKSTEP_STALL_LIMIT`) and may otherwise run as slowly as the machine's load
/// makes it, so its limit is only a backstop against a launcher that itself hangs, at 100
/// times slower than real time.
pub(crate) fn hang_limit(time_limit_s: f64, mode: RunMode) -> Duration {
    let own_limit = match mode {
        RunMode::Realtime => time_limit_s,
        RunMode::Lockstep => {
            LOCKSTEP_BACKSTOP_SLOWDOWN * time_limit_s
                + crate::outcome::LOCKSTEP_STALL_LIMIT.as_secs_f64()
        }
    };
    Duration::from_secs_f64(own_limit + 60.0)
}

/// How a `caging run` child ended.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChildEnd {
    pub exit_code: Option<i32>,
    /// It outlived its hang limit and was killed.
    pub hung: bool,
    /// Wall time from start to end (s).
    pub wall_s: f64,
}

/// One `caging run` child process (a whole run: it starts and reaps its own group).
pub(crate) struct LauncherChild {
    child: Child,
    started: Instant,
    deadline: Instant,
}

impl LauncherChild {
    /// Starts `exe run <args>` with stdout and stderr to `log` (or nowhere).
    pub(crate) fn spawn<I, S>(
        exe: &Path,
        args: I,
        log: Option<std::fs::File>,
        hang_limit: Duration,
    ) -> std::io::Result<Self>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<std::ffi::OsStr>,
    {
        let (stdout, stderr) = match log {
            Some(file) => (Stdio::from(file.try_clone()?), Stdio::from(file)),
            None => (Stdio::null(), Stdio::null()),
        };
        let child = Command::new(exe)
            .arg("run")
            .args(args)
            .stdout(stdout)
            .stderr(stderr)
            .spawn()?;
        let started = Instant::now();
        Ok(Self {
            child,
            started,
            deadline: started + hang_limit,
        })
    }

    /// Its end, once it has ended; past the hang limit it is killed and reaped.
    pub(crate) fn poll(&mut self) -> std::io::Result<Option<ChildEnd>> {
        if let Some(status) = self.child.try_wait()? {
            return Ok(Some(self.end(status.code(), false)));
        }
        if Instant::now() > self.deadline {
            return Ok(Some(self.kill(true)));
        }
        Ok(None)
    }

    /// Waits for its end, polling as [`Self::poll`] does.
    pub(crate) fn wait(mut self) -> std::io::Result<ChildEnd> {
        loop {
            if let Some(end) = self.poll()? {
                return Ok(end);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Asks it to stop as Ctrl-C would (SIGTERM): it stops and reaps its group and writes its
    /// report.
    pub(crate) fn terminate(&self) {
        if let Ok(pid) = i32::try_from(self.child.id()) {
            // SAFETY: kill(2) on the PID of our own child, which is not yet reaped (so the PID
            // cannot have been reused); no memory is involved.
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
        }
    }

    /// SIGKILLs and reaps it.
    pub(crate) fn kill(&mut self, hung: bool) -> ChildEnd {
        let _ = self.child.kill();
        let code = self.child.wait().ok().and_then(|s| s.code());
        self.end(code, hung)
    }

    fn end(&self, exit_code: Option<i32>, hung: bool) -> ChildEnd {
        ChildEnd {
            exit_code: if hung { None } else { exit_code },
            hung,
            wall_s: self.started.elapsed().as_secs_f64(),
        }
    }
}

fn run_trial(exe: &Path, args: &SoakArgs, seed: u64, time_limit_s: f64) -> anyhow::Result<Trial> {
    let dir = args.out.join(format!("trial-{seed:03}"));
    let _ = std::fs::remove_dir_all(&dir);
    let run_args: Vec<std::ffi::OsString> = vec![
        args.scenario.clone().into(),
        "--quiet".into(),
        "--chaos".into(),
        format!("{seed}:{}", args.kills).into(),
        "--out".into(),
        dir.clone().into(),
        "--mode".into(),
        format!("{:?}", args.mode).to_lowercase().into(),
    ];
    // The launcher ends itself at the time limit; anything beyond it plus a margin is a hang.
    let end = LauncherChild::spawn(
        exe,
        run_args,
        None,
        Duration::from_secs_f64(time_limit_s + 60.0),
    )?
    .wait()?;
    // A report that is missing or does not parse leaves the trial failed ("no report").
    let report: Option<Report> = std::fs::read_to_string(dir.join("report.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let mut trial = Trial {
        seed,
        exit_code: end.exit_code,
        outcome: "no report".to_string(),
        goal_reached: false,
        caged_throughout: false,
        worst_detection_ms: None,
        hung: end.hung,
        leftover_shm: Vec::new(),
        leftover_processes: Vec::new(),
    };
    if let Some(r) = report {
        trial.outcome = outcome_name(r.outcome);
        trial.goal_reached = r.outcome == Outcome::GoalReached;
        trial.caged_throughout =
            r.faults.iter().all(|f| f.caged_throughout) && r.closure.soundness_violations == 0;
        trial.worst_detection_ms = r
            .faults
            .iter()
            .map(|f| f.detected_after_ms.unwrap_or(f64::INFINITY))
            .reduce(f64::max);
        (trial.leftover_shm, trial.leftover_processes) = leftovers(&r.run_id, &r.processes);
    }
    Ok(trial)
}

pub fn run(args: SoakArgs) -> anyhow::Result<i32> {
    let scenario = caging_runtime::Scenario::from_file(&args.scenario)?;
    let resolved = scenario.resolve()?;
    if resolved.robot_count() < 3 + args.kills {
        anyhow::bail!(
            "{} has {} robots: {} kills would leave fewer than 3",
            args.scenario.display(),
            resolved.robot_count(),
            args.kills
        );
    }
    let _folder = crate::outputs::FolderLock::acquire(&args.out)?;
    let exe = std::env::current_exe()?;
    let mut runs = Vec::new();
    for seed in 1..=args.trials {
        let trial = run_trial(&exe, &args, seed, resolved.scenario.time_limit_s)?;
        let ok = trial.succeeded();
        eprintln!(
            "soak {seed}/{}: {} caged_throughout={} detection={} ms{}{}",
            args.trials,
            trial.outcome,
            trial.caged_throughout,
            trial
                .worst_detection_ms
                .map_or("-".to_string(), |d| format!("{d:.1}")),
            if trial.hung { " HUNG" } else { "" },
            if ok { "" } else { "  <- failure" }
        );
        runs.push(trial);
    }
    let successes = runs.iter().filter(|t| t.succeeded()).count() as u64;
    let leftovers = runs
        .iter()
        .map(|t| (t.leftover_shm.len() + t.leftover_processes.len()) as u64)
        .sum();
    let summary = Summary {
        scenario: args.scenario.display().to_string(),
        mode: args.mode,
        trials: args.trials,
        kills_per_trial: args.kills,
        successes,
        success_rate: successes as f64 / args.trials.max(1) as f64,
        hangs: runs.iter().filter(|t| t.hung).count() as u64,
        worst_detection_ms: runs
            .iter()
            .filter_map(|t| t.worst_detection_ms)
            .reduce(f64::max),
        leftovers,
        runs,
    };
    std::fs::write(
        args.out.join("soak.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!(
        "soak: {}/{} succeeded ({:.0}%: goal reached, object caged throughout), {} hangs, worst detection {} ms, {} leftover processes or shared-memory files",
        summary.successes,
        summary.trials,
        100.0 * summary.success_rate,
        summary.hangs,
        summary
            .worst_detection_ms
            .map_or("-".to_string(), |d| format!("{d:.1}")),
        summary.leftovers
    );
    println!("details: {}", args.out.join("soak.json").display());
    Ok(
        if summary.success_rate >= 0.95 && summary.hangs == 0 && leftovers == 0 {
            0
        } else {
            1
        },
    )
}
