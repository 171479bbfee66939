//! Command line of the `vision-stub` process, shared by its binary and the `caging` launcher.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::CorruptionWindow;
use caging_runtime::{RunNamespace, Scenario};

/// Cooperative perception for the caging runtime: subscribes the run's WorldState and
/// publishes one Estimate per robot at the scenario's camera rate, with its latency, noise,
/// dropouts and orientation bound. Runs until SIGTERM or SIGINT.
#[derive(Debug, clap::Parser)]
#[command(name = "vision-stub", version)]
pub struct Cli {
    /// Scenario file (TOML); its [perception] section configures this process.
    #[arg(long, value_name = "FILE.toml")]
    pub scenario: PathBuf,
    /// Run id: selects the run's iceoryx2 namespace ([A-Za-z0-9_-], at most 40 characters).
    #[arg(long, value_name = "ID")]
    pub run_id: String,
    /// Corrupt robot I's estimates (NaN / absurd values) from T seconds after start for D
    /// seconds, to exercise the receivers' validation. Repeatable.
    #[arg(long, value_name = "I@T:D")]
    pub corrupt: Vec<CorruptionWindow>,
    /// Deterministic lockstep: answer every world tick, then acknowledge it (the launcher's
    /// `--mode lockstep`); corruption times are then simulated seconds.
    #[arg(long)]
    pub lockstep: bool,
}

/// The process's whole life for parsed arguments (the binary and `caging` share it).
pub fn main(cli: Cli) -> ExitCode {
    let scenario = match Scenario::from_file(&cli.scenario).and_then(|s| s.resolve()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("vision-stub: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(w) = cli
        .corrupt
        .iter()
        .find(|w| w.robot as usize >= scenario.robot_count())
    {
        eprintln!(
            "vision-stub: --corrupt {w}: robot {} does not exist (robots.count = {})",
            w.robot,
            scenario.robot_count()
        );
        return ExitCode::from(2);
    }
    let namespace = match RunNamespace::new(&cli.run_id) {
        Ok(ns) => ns,
        Err(e) => {
            eprintln!("vision-stub: --run-id: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = caging_runtime::shutdown::install_termination_handler() {
        eprintln!("vision-stub: cannot install the SIGTERM/SIGINT handler: {e}");
        return ExitCode::FAILURE;
    }
    match crate::app::run(&scenario, &namespace, &cli.corrupt, cli.lockstep) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vision-stub: {e:#}");
            ExitCode::FAILURE
        }
    }
}
