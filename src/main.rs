//! `caging`: run, check and inspect caging scenarios.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use caging::exit_code::{HELP, INTERNAL, SUCCESS, USAGE};
use caging::faults::{FaultKind, FaultSpec, parse_chaos, parse_kill, parse_timed};
use caging::placement::{HostRole, Placement, Process};
use caging::replay::ReplayError;
use caging::report::RunMode;
use caging::run::{RunError, RunOptions, run};
use caging_runtime::namespace::default_run_dir;
use caging_runtime::{ResolvedScenario, Scenario, logging, shutdown};
use clap::{Parser, Subcommand};

/// Decentralized multi-robot caging on a zero-copy shared-memory runtime.
#[derive(Parser, Debug)]
#[command(version, about, after_help = HELP)]
struct Cli {
    /// Log filter for the launcher and every child (default: RUST_LOG, else warn), e.g. info or
    /// warn,robot_agent=debug.
    #[arg(long, global = true, value_name = "FILTER", value_parser = logging::parse_filter)]
    log_level: Option<String>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a scenario as one process group (the built-in default when none is given).
    #[command(after_help = HELP)]
    // Boxed: the run's arguments (placement included) dwarf every other command's.
    Run(Box<RunArgs>),
    /// Validate a scenario and print its resolved values.
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
    },
    /// Rebuild report.json, trace.csv and the plots of a run from its recording (run.mcap),
    /// and print its outcome and summary as `caging run` does.
    #[command(after_help = HELP)]
    Report {
        /// A run folder (its run.mcap is read) or an .mcap file.
        recording: PathBuf,
        /// Where to write them (default: the folder the recording is in).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run many seeded `--chaos` trials and print the success rate, the worst detection time
    /// and any leftovers (a soak: not part of the test suite).
    Soak(caging::soak::SoakArgs),
    /// Draw N scenarios from a documented, seeded distribution, run each in lockstep, and
    /// print and write the success rate, the failures by cause and a plot of success against
    /// team size and noise (not part of the test suite).
    Campaign(caging::campaign::CampaignArgs),
    // The run's processes: the launcher starts its children as `caging world-sim ...` etc.,
    // so one binary built by `cargo run` is all a run needs. The same code is also built as
    // the standalone `world-sim`, `vision-stub` and `robot-agent` binaries.
    #[command(hide = true, name = "world-sim")]
    WorldSim(world_sim::cli::Cli),
    #[command(hide = true, name = "vision-stub")]
    VisionStub(vision_stub::cli::Cli),
    #[command(hide = true, name = "robot-agent")]
    RobotAgent(robot_agent::cli::Cli),
    /// Latency benchmarks: transports, sense to actuate, agent loops, control step.
    Bench(caging_bench::BenchArgs),
    // The echoing side of one transport case of `caging bench`.
    #[command(hide = true, name = "bench-peer")]
    BenchPeer(caging_bench::PeerArgs),
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Scenario file (TOML); without it, the built-in default (scenarios/default.toml).
    scenario: Option<PathBuf>,
    /// Run folder for report.json, trace.csv, plots and logs (default: runs/<timestamp>-<name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the scenario's seed (noise, dropouts, start jitter, chaos).
    #[arg(long)]
    seed: Option<u64>,
    /// SIGKILL a process at T seconds: NAME@T, NAME = robot-<i>, world-sim or vision-stub.
    #[arg(long, value_name = "NAME@T")]
    kill: Vec<String>,
    /// SIGSTOP a process at T and SIGCONT it at T + D: NAME@T:D.
    #[arg(long, value_name = "NAME@T:D")]
    stall: Vec<String>,
    /// Make robot i's estimates carry NaN/absurd values from T for D seconds: robot-<i>@T:D.
    #[arg(long, value_name = "robot-<i>@T:D")]
    corrupt: Vec<String>,
    /// Kill K (default 1) random agents at seeded random times between 3 and 15 s, never below 3
    /// alive: SEED[:K].
    #[arg(long, value_name = "SEED[:K]")]
    chaos: Option<String>,
    /// Print only the final summary.
    #[arg(long)]
    quiet: bool,
    /// realtime: every process on the wall clock. lockstep: deterministic (same scenario and
    /// seed, bit-identical trace.csv) and as fast as the CPU allows; times are simulated.
    #[arg(long, value_enum, default_value_t = RunMode::Realtime)]
    mode: RunMode,
    /// Lockstep: wall-clock milliseconds world-sim waits for a due agent before counting it
    /// lost.
    #[arg(long, value_name = "MS", default_value_t = 1000,
          value_parser = clap::value_parser!(u64).range(1..=600_000))]
    step_deadline_ms: u64,
    /// Robots on separate hosts: which process runs where, e.g.
    /// "A=world-sim,vision-stub;B=robot-0..2;C=robot-3..5". Start one launcher per host with
    /// the same --hosts and --run-id; world-sim's host monitors and reports (README, "Robots on
    /// separate hosts").
    #[arg(long, value_name = "PLACEMENT", requires_all = ["host", "run_id"])]
    hosts: Option<String>,
    /// This launcher's host, one of --hosts.
    #[arg(long, requires = "hosts")]
    host: Option<String>,
    /// The run id every host's launcher shares ([A-Za-z0-9_-], at most 40).
    #[arg(long, requires = "hosts")]
    run_id: Option<String>,
    /// A Zenoh endpoint this host's bridge listens on, e.g. tcp/10.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT", requires = "hosts")]
    zenoh_listen: Vec<String>,
    /// A Zenoh endpoint of another host's bridge.
    #[arg(long, value_name = "ENDPOINT", requires = "hosts")]
    zenoh_connect: Vec<String>,
    /// Serve the run live to Foxglove (Foxglove WebSocket protocol) on ADDR:PORT while it goes
    /// on; port 0 picks a free one (the address is printed).
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1,
          default_missing_value = "127.0.0.1:8765")]
    live: Option<std::net::SocketAddr>,
}

fn load(path: Option<&PathBuf>, seed: Option<u64>) -> Result<ResolvedScenario, String> {
    let mut scenario = match path {
        Some(p) => Scenario::from_file(p).map_err(|e| e.to_string())?,
        None => Scenario::builtin_default(),
    };
    if let Some(seed) = seed {
        scenario.seed = seed;
    }
    scenario.resolve().map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    // Clap's own usage errors exit 2 (USAGE), before anything is set up.
    let cli = Cli::parse();
    let log_filter = cli
        .log_level
        .clone()
        .unwrap_or_else(|| logging::filter_from_env("warn"));
    logging::init_with(&log_filter);
    match cli.command {
        Cmd::Soak(args) => match caging::soak::run(args) {
            Ok(code) => ExitCode::from(code as u8),
            Err(e) => {
                eprintln!("caging soak: {e:#}");
                ExitCode::from(USAGE)
            }
        },
        Cmd::Campaign(args) => ExitCode::from(caging::campaign::main(args)),
        Cmd::Report { recording, out } => ExitCode::from(report(&recording, out)),
        Cmd::WorldSim(args) => world_sim::cli::main(args),
        Cmd::VisionStub(args) => vision_stub::cli::main(args),
        Cmd::RobotAgent(args) => robot_agent::cli::main(args),
        Cmd::BenchPeer(args) => caging_bench::peer_main(args),
        Cmd::Bench(args) => match caging_bench::run(args) {
            Ok(code) => ExitCode::from(code as u8),
            Err(e) => {
                eprintln!("caging bench: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::Check { scenario } => ExitCode::from(check(&scenario)),
        Cmd::Run(args) => ExitCode::from(run_command(*args, log_filter)),
    }
}

fn check(scenario: &Path) -> u8 {
    let resolved = match load(Some(&scenario.to_path_buf()), None) {
        Ok(resolved) => resolved,
        Err(e) => {
            eprintln!("caging check: {e}");
            return USAGE;
        }
    };
    println!("{} is valid. Resolved values:\n", scenario.display());
    println!("{}", resolved.scenario.to_toml());
    println!("# derived");
    println!("object_vertices_m = {:?}", resolved.object_vertices);
    println!(
        "robot_footprint_vertices_m = {:?}",
        resolved.robot_footprint_vertices
    );
    println!("robot_starts = {:?}", resolved.robot_starts);
    println!("perception_latency_ticks = {}", resolved.latency_ticks);
    print_margins(&resolved);
    for (i, t) in resolved.agent_timing.iter().enumerate() {
        println!(
            "agent robot-{i}: period {} ms, budget {} ms, overrun policy {:?}",
            t.period_ms, t.budget_ms, t.overrun_policy
        );
    }
    SUCCESS
}

/// The derived margins, the values in force (with overrides) and the feasibility test.
fn print_margins(resolved: &caging_runtime::ResolvedScenario) {
    let m = &resolved.margins;
    let c = resolved.controller_config();
    let o = &resolved.scenario.controller;
    let tag = |set: bool| if set { "  (override)" } else { "" };
    println!(
        "\n# margins (derived from the object, footprints, n = {} and perception)",
        m.robots
    );
    println!(
        "eps_pair_m = {:.4}    # pair error bound (noise part {:.4})",
        m.eps_pair, m.eps_noise
    );
    println!("g_touch_m = {:.4}     # G of touching robots", m.g_touch);
    println!("g_star_m = {:.4}      # target pair overlap", m.g_star);
    println!("delta1_m = {:.4}{}", c.delta1, tag(o.delta1_m.is_some()));
    println!("delta2_m = {:.4}{}", c.delta2, tag(o.delta2_m.is_some()));
    println!(
        "hysteresis_m = {:.4}{}",
        c.hysteresis,
        tag(o.hysteresis_m.is_some())
    );
    println!(
        "slot_radius_m = {:.4}  # clearance ring {:.4}",
        m.slot_radius, m.clearance_radius
    );
    println!("contact_tolerance_m = {:.4}", c.contact_tolerance);
    println!("approach_tolerance_m = {:.4}", c.approach_tolerance);
    println!("reapproach_gap_m = {:.4}", c.reapproach_gap);
    let f = resolved.feasibility(resolved.robot_count());
    println!(
        "feasible = {}        # smallest team the winding test admits: {}",
        f.feasible,
        f.min_robots
            .map_or_else(|| "none up to 64".to_string(), |m| m.to_string())
    );
    if let Some(reason) = resolved.infeasible_reason(resolved.robot_count()) {
        println!("# {reason}");
    }
}

/// `caging report`: 0 when rebuilt, 2 for an unreadable recording (or output folder), 70
/// when rebuilding failed.
fn report(recording: &Path, out: Option<PathBuf>) -> u8 {
    let file = if recording.is_dir() {
        recording.join("run.mcap")
    } else {
        recording.to_path_buf()
    };
    if !file.is_file() {
        eprintln!(
            "caging report: {} is not a recording (give a run folder with run.mcap, or an .mcap file)",
            recording.display()
        );
        return USAGE;
    }
    let out = out.unwrap_or_else(|| {
        file.parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
    });
    match caging::replay::report_from_recording(&file, &out) {
        Ok(report) => {
            eprintln!("caging: rebuilt from {}", file.display());
            caging::outputs::print_summary(&report, &out);
            SUCCESS
        }
        Err(e) => {
            let code = match e {
                ReplayError::Unreadable { .. } | ReplayError::OutputFolder { .. } => USAGE,
                ReplayError::Internal(_) => INTERNAL,
            };
            eprintln!("caging report: {:#}", anyhow::Error::new(e));
            code
        }
    }
}

/// The faults the options ask for, checked against a run of `robots` robots.
fn faults(args: &RunArgs, resolved: &ResolvedScenario) -> Result<Vec<FaultSpec>, String> {
    let n = resolved.robot_count();
    let mut faults = args
        .kill
        .iter()
        .map(|v| parse_kill(v, n))
        .chain(
            args.stall
                .iter()
                .map(|v| parse_timed("--stall", FaultKind::Stall, v, n)),
        )
        .chain(
            args.corrupt
                .iter()
                .map(|v| parse_timed("--corrupt", FaultKind::Corrupt, v, n)),
        )
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    if let Some(chaos) = &args.chaos {
        let killed = faults
            .iter()
            .filter(|f| f.kind == FaultKind::Kill && f.target.starts_with("robot-"))
            .count();
        let more = parse_chaos(chaos, n, resolved.scenario.time_limit_s, killed)
            .map_err(|e| e.to_string())?;
        faults.extend(more);
    }
    Ok(faults)
}

/// This launcher's part in a run over several hosts, checked against the scenario and the
/// faults (which can only target this host's processes).
fn host_role(
    args: &RunArgs,
    resolved: &ResolvedScenario,
    faults: &[FaultSpec],
) -> Result<Option<HostRole>, String> {
    let (Some(spec), Some(host), Some(run_id)) = (&args.hosts, &args.host, &args.run_id) else {
        return Ok(None);
    };
    if args.mode == RunMode::Lockstep {
        return Err("--hosts runs in realtime only: lockstep does not cross hosts".to_string());
    }
    let placement = Placement::parse(spec, resolved.robot_count()).map_err(|e| e.to_string())?;
    placement.check_host(host).map_err(|e| e.to_string())?;
    caging_runtime::RunNamespace::new(run_id).map_err(|e| format!("--run-id: {e}"))?;
    let role = HostRole {
        placement,
        host: host.clone(),
        run_id: run_id.clone(),
        listen: args.zenoh_listen.clone(),
        connect: args.zenoh_connect.clone(),
    };
    let here = |target: &str| {
        [Process::WorldSim, Process::VisionStub]
            .into_iter()
            .chain((0..resolved.robot_count()).map(Process::Robot))
            .any(|p| p.to_string() == target && role.runs_here(p))
    };
    if let Some(f) = faults.iter().find(|f| !here(&f.target)) {
        return Err(format!(
            "a fault on {} cannot be injected from host {host}: give it to the launcher of \
             the host {} runs on",
            f.target, f.target
        ));
    }
    if !role.is_main() && !faults.is_empty() {
        return Err(format!(
            "faults are injected by the main host's launcher ({}), not by {host}'s",
            role.placement.main_host()
        ));
    }
    Ok(Some(role))
}

fn run_command(args: RunArgs, log_filter: String) -> u8 {
    let resolved = match load(args.scenario.as_ref(), args.seed) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("caging run: {e}");
            return USAGE;
        }
    };
    if args.mode == RunMode::Lockstep
        && let Err(e) = caging_runtime::lockstep::agent_period_ticks(&resolved)
    {
        eprintln!("caging run --mode lockstep: {e}");
        return USAGE;
    }
    let faults = match faults(&args, &resolved) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("caging run: {e}");
            return USAGE;
        }
    };
    let hosts = match host_role(&args, &resolved, &faults) {
        Ok(role) => role,
        Err(e) => {
            eprintln!("caging run: {e}");
            return USAGE;
        }
    };
    if let Err(e) = shutdown::install_termination_handler() {
        eprintln!("caging run: cannot install the signal handler: {e}");
        return INTERNAL;
    }
    let out = args
        .out
        .unwrap_or_else(|| default_run_dir(&resolved.scenario.name));
    let part = hosts.clone().filter(|role| !role.is_main());
    let options = RunOptions {
        resolved,
        out,
        faults,
        quiet: args.quiet,
        mode: args.mode,
        step_deadline_ms: args.step_deadline_ms,
        log_filter,
        hosts,
        live: args.live,
    };
    let result = match part {
        // A folder refused on this host is a usage error here too, not the launcher's failure.
        Some(role) => caging::hosts::run_part(&options, &role)
            .map_err(|e| e.downcast::<RunError>().unwrap_or_else(RunError::from)),
        None => run(options),
    };
    match result {
        Ok(code) => code as u8,
        Err(e) => {
            let code = match e {
                RunError::RunFolder { .. } | RunError::FolderInUse(_) => USAGE,
                RunError::Internal(_) => INTERNAL,
            };
            eprintln!("caging run: {:#}", anyhow::Error::new(e));
            code
        }
    }
}
