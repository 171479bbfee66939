//! Command line of the `robot-agent` process, shared by its binary and the `caging` launcher.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::process::run;
use caging_runtime::driver::Exit;
use caging_runtime::{RunNamespace, Scenario, shutdown};

/// One robot agent of a caging run (normally started by `caging run`).
#[derive(clap::Parser, Debug)]
#[command(name = "robot-agent", version, about)]
pub struct Cli {
    /// Scenario file (TOML); the launcher passes the run's resolved copy.
    #[arg(long)]
    pub scenario: PathBuf,
    /// The run's id: selects its iceoryx2 namespace.
    #[arg(long)]
    pub run_id: String,
    /// This agent's robot index, 0-based.
    #[arg(long)]
    pub robot: usize,
    /// Write loop statistics (JSON) here on exit.
    #[arg(long)]
    pub stats_out: Option<PathBuf>,
    /// Deterministic lockstep: act once per due world tick that vision-stub has answered, at
    /// that tick's simulated time (the launcher's `--mode lockstep`).
    #[arg(long)]
    pub lockstep: bool,
}

/// The process's whole life for parsed arguments (the binary and `caging` share it).
pub fn main(args: Cli) -> ExitCode {
    let resolved = match Scenario::from_file(&args.scenario).and_then(|s| s.resolve()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("robot-agent: {e}");
            return ExitCode::from(2);
        }
    };
    if args.robot >= resolved.robot_count() {
        eprintln!(
            "robot-agent: --robot {} is out of range: the scenario has {} robots (0 to {})",
            args.robot,
            resolved.robot_count(),
            resolved.robot_count() - 1
        );
        return ExitCode::from(2);
    }
    let namespace = match RunNamespace::new(&args.run_id) {
        Ok(ns) => ns,
        Err(e) => {
            eprintln!("robot-agent: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = shutdown::install_termination_handler() {
        eprintln!("robot-agent: cannot install the signal handler: {e}");
        return ExitCode::FAILURE;
    }
    if args.lockstep
        && let Err(e) = caging_runtime::lockstep::agent_period_ticks(&resolved)
    {
        eprintln!("robot-agent: {e}");
        return ExitCode::from(2);
    }
    match run(
        &resolved,
        &namespace,
        args.robot,
        args.stats_out,
        args.lockstep,
    ) {
        Ok(Exit::Terminated | Exit::Finished) => ExitCode::SUCCESS,
        Ok(Exit::OverrunAbort) => {
            eprintln!(
                "robot-agent {}: overrun policy `abort` ended the loop",
                args.robot
            );
            ExitCode::from(3)
        }
        Err(e) => {
            eprintln!("robot-agent {}: {e:#}", args.robot);
            ExitCode::FAILURE
        }
    }
}
