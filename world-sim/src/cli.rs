//! Command line of the `world-sim` process, shared by its binary and the `caging` launcher.

use std::path::PathBuf;
use std::process::ExitCode;

use std::time::Duration;

use crate::World;
use crate::lockstep::LockstepOptions;
use crate::run::RunOptions;
use caging_runtime::{ResolvedScenario, RunNamespace, Scenario, shutdown};

/// The caging runtime's simulated world: rapier2d physics of the object and the robots,
/// driven by each robot's Control samples, publishing ground-truth WorldState every step.
#[derive(Debug, clap::Parser)]
#[command(
    name = "world-sim",
    version,
    long_about = "The caging runtime's simulated world: rapier2d physics of the object and the \
robots, driven by each robot's latest Control sample, publishing the ground-truth WorldState \
every physics step (world.rate_hz) over iceoryx2 shared memory.\n\n\
Normally the `caging` launcher starts it. To run it alone against a scenario file:\n\n    \
world-sim --scenario scenarios/default.toml --run-id mytest\n\n\
then publish Control samples on the run's caging/control/<i> services (same --run-id) and \
subscribe to caging/world_state. Without --duration-s it runs until SIGTERM or SIGINT \
(Ctrl-C) and then removes its shared memory. A robot whose agent node `robot-<i>` was seen \
alive and then dies is stopped (world.dead_robot). Log level: RUST_LOG (default info).\n\n\
Exit status: 0 on a clean stop, 2 for a bad scenario or run id, 1 for any other failure."
)]
pub struct Cli {
    /// Scenario file (TOML).
    #[arg(long, value_name = "FILE.toml")]
    pub scenario: PathBuf,
    /// Run id: selects the run's iceoryx2 namespace ([A-Za-z0-9_-], up to 40 characters).
    #[arg(long, value_name = "ID")]
    pub run_id: String,
    /// Stop after this many seconds of simulated time (= wall time in real-time mode).
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    /// Write loop statistics and rejected-sample counts as JSON to this file at exit.
    #[arg(long, value_name = "FILE")]
    pub stats_out: Option<PathBuf>,
    /// Deterministic lockstep: step only when vision-stub and every due agent have answered
    /// the tick (see the caging runtime's lockstep module), as fast as they answer.
    #[arg(long)]
    pub lockstep: bool,
    /// Lockstep: wall-clock milliseconds to wait for a due agent before counting it lost.
    #[arg(long, value_name = "MS", default_value_t = 1000)]
    pub step_deadline_ms: u64,
    /// Lockstep: stop at the launcher's gate on every N-th tick (the launcher passes this).
    #[arg(long, value_name = "N")]
    pub gate_every: Option<u64>,
}

/// The process's whole life for parsed arguments (the binary and `caging` share it).
pub fn main(cli: Cli) -> ExitCode {
    let resolved = match Scenario::from_file(&cli.scenario).and_then(|s| s.resolve()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("world-sim: bad scenario: {e}");
            return ExitCode::from(2);
        }
    };
    let world = match World::new(&resolved) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("world-sim: bad scenario {}: {e}", cli.scenario.display());
            return ExitCode::from(2);
        }
    };
    if let Some(d) = cli.duration_s
        && !(d.is_finite() && d >= 0.0)
    {
        eprintln!("world-sim: --duration-s must be a non-negative number (got {d})");
        return ExitCode::from(2);
    }
    let namespace = match RunNamespace::new(&cli.run_id) {
        Ok(ns) => ns,
        Err(e) => {
            eprintln!("world-sim: {e}");
            return ExitCode::from(2);
        }
    };
    if cli.lockstep {
        if let Err(e) = caging_runtime::lockstep::agent_period_ticks(&resolved) {
            eprintln!("world-sim: {e}");
            return ExitCode::from(2);
        }
        if cli.step_deadline_ms == 0 || cli.gate_every == Some(0) {
            eprintln!("world-sim: --step-deadline-ms and --gate-every must be at least 1");
            return ExitCode::from(2);
        }
    }
    match run(&cli, &namespace, world, &resolved) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("world-sim: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(
    cli: &Cli,
    namespace: &RunNamespace,
    world: World,
    resolved: &ResolvedScenario,
) -> anyhow::Result<()> {
    shutdown::install_termination_handler()?;
    let options = RunOptions {
        duration_s: cli.duration_s,
        stats_out: cli.stats_out.clone(),
        lockstep: cli.lockstep.then(|| LockstepOptions {
            step_deadline: Duration::from_millis(cli.step_deadline_ms),
            gate_every: cli.gate_every,
        }),
    };
    crate::run::run(world, namespace, resolved, &options)?;
    Ok(())
}
