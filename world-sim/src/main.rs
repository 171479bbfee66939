//! The `world-sim` binary: logging, then [`world_sim::cli::main`].

use std::process::ExitCode;

use clap::Parser;
use world_sim::cli::Cli;

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    world_sim::cli::main(cli)
}
