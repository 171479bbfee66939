//! `robot-agent`: one robot's process. Reads only its own Estimate, runs the closure test and
//! the switched controller on a real-time loop, publishes its Control and AgentStatus.

use std::path::PathBuf;
use std::process::ExitCode;

use caging_runtime::{RunNamespace, Scenario, shutdown};
use clap::Parser;
use robot_agent::process::{Exit, run};

/// One robot agent of a caging run (normally started by `caging run`).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Scenario file (TOML); the launcher passes the run's resolved copy.
    #[arg(long)]
    scenario: PathBuf,
    /// The run's id: selects its iceoryx2 namespace.
    #[arg(long)]
    run_id: String,
    /// This agent's robot index, 0-based.
    #[arg(long)]
    robot: usize,
    /// Write loop statistics (JSON) here on exit.
    #[arg(long)]
    stats_out: Option<PathBuf>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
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
    match run(&resolved, &namespace, args.robot, args.stats_out) {
        Ok(Exit::Terminated) => ExitCode::SUCCESS,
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
