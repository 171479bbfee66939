//! The `vision-stub` binary: logging, then [`vision_stub::cli::main`].

use std::process::ExitCode;

use clap::Parser;
use vision_stub::cli::Cli;

fn main() -> ExitCode {
    let cli = Cli::parse();
    caging_runtime::logging::init("info");
    vision_stub::cli::main(cli)
}
