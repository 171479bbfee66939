//! `caging-bridge`: one host's bridge of a caging run (started by `caging run --hosts ...`),
//! and the cross-host benchmark.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use caging_bridge::bridge::{Tuning, parse_route};
use caging_runtime::{Topic, logging, shutdown};
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Carries a caging run's topics between this host's iceoryx2 namespace and Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Bridge one host of a run until SIGTERM (or the launcher's host ends the run).
    Run(RunArgs),
    /// Zenoh one-way latency against local iceoryx2 (see BENCHMARKS.md, "Crossing hosts").
    Bench(caging_bridge::bench::BenchArgs),
    #[command(hide = true, name = "bench-peer")]
    BenchPeer(caging_bridge::bench::PeerArgs),
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    #[arg(long)]
    run_id: String,
    /// This host's iceoryx2 namespace, when it is not the run id's (two bridges on one machine).
    #[arg(long)]
    local_run_id: Option<String>,
    /// This host's name.
    #[arg(long)]
    host: String,
    /// Robots in the run.
    #[arg(long)]
    robots: usize,
    /// A route published here and wanted elsewhere: world_state, estimate/<i>, control/<i>,
    /// status, deaths.
    #[arg(long = "out", value_name = "ROUTE", value_parser = parse_route)]
    outbound: Vec<Topic>,
    /// A route published elsewhere and wanted here.
    #[arg(long = "in", value_name = "ROUTE", value_parser = parse_route)]
    inbound: Vec<Topic>,
    /// A robot whose agent runs on this host (only their statuses go out).
    #[arg(long = "local-robot", value_name = "I")]
    local_robots: Vec<u32>,
    /// Zenoh endpoint to listen on, e.g. tcp/10.0.0.1:7447.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint of another host.
    #[arg(long)]
    connect: Vec<String>,
    /// How Zenoh sends: `lowlatency` writes each sample straight to the link from the thread
    /// that puts it; `queued` (Zenoh's default) goes through its batching pipeline with QoS
    /// priorities. Every host of a run must use the same (a mismatched pair does not connect).
    /// Default: $CAGING_BRIDGE_TUNING when set, else the shipped tuning (BENCHMARKS.md,
    /// "Crossing hosts", has both measured).
    #[arg(long, value_enum)]
    tuning: Option<Tuning>,
    /// Samples each direction's queue holds before dropping.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u64).range(1..=65_536))]
    queue: u64,
    /// Outbound pause (µs) between sweeps of the routes that come with no iceoryx2 event,
    /// while the run is busy (an idle bridge blocks on its events instead).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    poll_us: u64,
    /// Announce the end of the run to the other hosts when stopped (the launcher's host).
    #[arg(long)]
    announce_end: bool,
    /// Stop when another host announces the end of the run.
    #[arg(long)]
    exit_on_end: bool,
    /// Where to write the counters (JSON) at exit.
    #[arg(long)]
    stats_out: Option<PathBuf>,
}

fn main() -> ExitCode {
    logging::init_with(&logging::filter_from_env("warn"));
    match Cli::parse().command {
        Cmd::Run(args) => match bridge(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("caging-bridge: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::Bench(args) => match caging_bridge::bench::run(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("caging-bridge bench: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::BenchPeer(args) => match caging_bridge::bench::peer(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("caging-bridge bench-peer: {e:#}");
                ExitCode::FAILURE
            }
        },
    }
}

fn bridge(args: RunArgs) -> anyhow::Result<()> {
    shutdown::install_termination_handler()?;
    let stats_out = args.stats_out.clone();
    let report = caging_bridge::run(caging_bridge::BridgeConfig {
        local_run_id: args.local_run_id.unwrap_or_else(|| args.run_id.clone()),
        run_id: args.run_id,
        host: args.host,
        robots: args.robots,
        outbound: args.outbound,
        inbound: args.inbound,
        local_robots: args.local_robots,
        listen: args.listen,
        connect: args.connect,
        tuning: match args.tuning {
            Some(tuning) => tuning,
            None => caging_bridge::bridge::tuning_from_env()?,
        },
        queue: args.queue as usize,
        poll: Duration::from_micros(args.poll_us),
        announce_end: args.announce_end,
        exit_on_end: args.exit_on_end,
    })?;
    for r in &report.routes {
        tracing::info!(?r, "route");
    }
    if let Some(path) = stats_out {
        std::fs::write(&path, serde_json::to_vec_pretty(&report)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}
