//! The `robot-agent` binary: logging, then [`robot_agent::cli::main`].

use std::process::ExitCode;

use clap::Parser;
use robot_agent::cli::Cli;

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    robot_agent::cli::main(cli)
}
