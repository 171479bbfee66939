//! The `world-sim` binary: logging, then [`world_sim::cli::main`].

use std::process::ExitCode;

use clap::Parser;
use world_sim::cli::Cli;

fn main() -> ExitCode {
    let cli = Cli::parse();
    caging_runtime::logging::init("info");
    world_sim::cli::main(cli)
}
