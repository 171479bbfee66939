//! The `robot-agent` binary: logging, then [`robot_agent::cli::main`].

use std::process::ExitCode;

use clap::Parser;
use robot_agent::cli::Cli;

fn main() -> ExitCode {
    let cli = Cli::parse();
    caging_runtime::logging::init("warn");
    robot_agent::cli::main(cli)
}
