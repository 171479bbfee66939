//! `caging bench`: latency benchmarks of this runtime side by side with what users would pick
//! instead (issue 6). One run measures, on this machine and under the same load:
//!
//! 1. transport one-way latency, cross-process (the peer is this binary re-executed as the
//!    hidden `bench-peer` subcommand) for our typed ports, raw iceoryx2, Unix domain sockets,
//!    UDP on loopback, and an in-process crossbeam channel as the floor;
//! 2. sense to actuate inside the real process group (`caging run`) for n = 3, 8, 32;
//! 3. agent loop timing at 1 kHz / 200 µs budget with and without SCHED_FIFO;
//! 4. the controller's step cost against object edges m and team size n;
//! 5. the whole group's CPU per simulated second in realtime at n = 3, 8, 32 (and 64).
//!
//! Ratios measured in the same run are the headline, since absolute times move with the
//! machine and its load.
//!
//! The benchmarks re-execute the running binary (`std::env::current_exe`) as `caging run` and
//! `caging bench-peer`, so [`run`] and [`peer_main`] are meant to be called from the `caging`
//! launcher's main, which has both subcommands. This crate does not depend on the launcher
//! crate (`caging`): the launcher depends on it.

mod cross_host;
mod loops;
mod plots;
mod transport;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;

pub use loops::{AgentSense, ControlStepResult, GroupResult, LoopResult, SenseResult};
pub use plots::PALETTE;
pub use transport::{PeerArgs, TransportResult, peer_main};

/// The sections `--sections` can name, in the order they run.
pub const SECTIONS: [&str; 7] = [
    "transport",
    "step",
    "sense",
    "sense8",
    "loops",
    "group",
    "cross_host",
];

/// Arguments of `caging bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Fewer samples and shorter runs: finishes in a couple of minutes.
    #[arg(long)]
    pub quick: bool,
    /// Folder for bench.json and the SVG plots (default: runs/<timestamp>-bench).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Samples per transport case (overrides the --quick / full default). For tests.
    #[arg(long, hide = true)]
    pub samples: Option<u64>,
    /// Comma-separated sections to run (default: all). transport: one-way latency against raw
    /// iceoryx2, sockets and a channel; sense: sense to actuate at n = 3, 8, 32; sense8: n = 8
    /// against issue 18's goals; loops: 1 kHz agent loops; step: the controller's step cost;
    /// group: the whole group's CPU at n = 3, 8, 32, 64 in realtime; cross_host: Zenoh over veth
    /// against iceoryx2.
    #[arg(
        long,
        value_name = "SECTION,...",
        value_delimiter = ',',
        value_parser = clap::builder::PossibleValuesParser::new(SECTIONS)
    )]
    pub sections: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub nproc: usize,
    pub cpu_model: String,
    pub kernel: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    pub what: String,
    pub ratio: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub command: String,
    pub quick: bool,
    pub machine: Machine,
    pub wall_time_s: f64,
    pub transport: Vec<TransportResult>,
    /// p50 ratios at the pose and control sample sizes (ours / other; < 1 means ours is faster).
    pub ratios: Vec<Ratio>,
    pub sense_to_actuate: Vec<SenseResult>,
    /// Issue 18's n = 8 sense figures with event-driven agents, next to their goals.
    pub sense_n8: Vec<SenseResult>,
    pub loops: Vec<LoopResult>,
    pub control_step: Vec<ControlStepResult>,
    /// The whole group's CPU per simulated second (realtime).
    pub group: Vec<GroupResult>,
}

fn machine() -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu_model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .unwrap_or_default()
        .trim()
        .to_string();
    Machine {
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu_model,
        kernel,
    }
}

fn wants(args: &BenchArgs, section: &str) -> bool {
    args.sections.is_empty() || args.sections.iter().any(|s| s == section)
}

/// Runs the benchmarks and writes bench.json and the plots. Returns the process exit code.
pub fn run(args: BenchArgs) -> anyhow::Result<i32> {
    let started = Instant::now();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| caging_runtime::namespace::default_run_dir("bench"));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the bench folder {}", out.display()))?;
    caging_runtime::shutdown::install_termination_handler()
        .map_err(|e| anyhow::anyhow!("cannot install the signal handler: {e}"))?;

    let samples = args
        .samples
        .unwrap_or(if args.quick { 2_000 } else { 20_000 });
    let mut report = BenchReport {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        quick: args.quick,
        machine: machine(),
        wall_time_s: 0.0,
        transport: Vec::new(),
        ratios: Vec::new(),
        sense_to_actuate: Vec::new(),
        sense_n8: Vec::new(),
        loops: Vec::new(),
        control_step: Vec::new(),
        group: Vec::new(),
    };
    if wants(&args, "transport") {
        eprintln!("bench: transport ({samples} samples per case)");
        report.transport = transport::run_all(samples)?;
        report.ratios = transport::ratios(&report.transport);
    }
    if wants(&args, "step") {
        eprintln!("bench: control step");
        report.control_step = loops::control_step(args.quick);
    }
    if wants(&args, "sense") {
        eprintln!("bench: sense to actuate (real process group)");
        report.sense_to_actuate = loops::sense_to_actuate(args.quick, &out)?;
    }
    if wants(&args, "sense8") {
        eprintln!("bench: sense to actuate at n = 8, event-driven agents, against the goals");
        report.sense_n8 = loops::sense_n8(args.quick, &out)?;
    }
    if wants(&args, "loops") {
        eprintln!("bench: agent loops at 1 kHz, 200 µs budget");
        report.loops = loops::agent_loops(args.quick, &out)?;
    }
    if wants(&args, "group") {
        eprintln!("bench: whole group CPU (realtime)");
        report.group = loops::whole_group(args.quick, &out)?;
    }
    if wants(&args, "cross_host") {
        eprintln!("bench: crossing hosts (caging-bridge bench: Zenoh over veth against iceoryx2)");
        cross_host::run(args.quick, &out)?;
    }
    report.wall_time_s = started.elapsed().as_secs_f64();

    let json = out.join("bench.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", json.display()))?;
    let mut written = vec![json];
    written.extend(plots::write_all(&report, &out)?);
    print_table(&report);
    println!();
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(0)
}

fn print_table(r: &BenchReport) {
    println!(
        "\nmachine: {} CPUs, {}, kernel {}",
        r.machine.nproc, r.machine.cpu_model, r.machine.kernel
    );
    if !r.transport.is_empty() {
        println!("\n== transport, cross-process one-way latency (µs) ==");
        println!(
            "{:<10} {:<6} {:>12} {:>9} {:>9} {:>9} {:>9} {:>9} {:>5}",
            "transport", "mode", "payload", "bytes", "p50", "p99", "p99.9", "max", "lost"
        );
        for t in &r.transport {
            if let Some(note) = &t.skipped {
                println!(
                    "{:<10} {:<6} {:>12} {:>9}  skipped: {note}",
                    t.transport, t.mode, t.payload, t.bytes
                );
                continue;
            }
            println!(
                "{:<10} {:<6} {:>12} {:>9} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>5}",
                t.transport,
                t.mode,
                t.payload,
                t.bytes,
                t.p50_us,
                t.p99_us,
                t.p999_us,
                t.max_us,
                t.lost
            );
        }
        println!("\n== ratios (p50, ours / other) ==");
        for x in &r.ratios {
            println!("{:<48} {:>7.3}", x.what, x.ratio);
        }
    }
    if !r.control_step.is_empty() {
        println!("\n== control step (median ns per step) ==");
        for c in &r.control_step {
            println!("m = {:>2}, n = {:>2}: {:>8.0} ns", c.m, c.n, c.median_ns);
        }
    }
    if !r.sense_to_actuate.is_empty() {
        println!("\n== sense to actuate: truth published -> Control read by the launcher (µs) ==");
        println!(
            "{:<10} {:>3} {:<10} {:<8} {:>7} {:>9} {:>9} {:>9} {:>10} {:>10} {:>8} {:>9} {:>9}",
            "scenario",
            "n",
            "variant",
            "trigger",
            "period",
            "p50",
            "p99",
            "max",
            "cfg lat",
            "p99-lat",
            "samples",
            "est>ctl99",
            "agent-pipe99"
        );
        for s in &r.sense_to_actuate {
            let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
            println!(
                "{:<10} {:>3} {:<10} {:<8} {:>5.1}ms {:>9.0} {:>9.0} {:>9.0} {:>8.1}ms {:>10.0} {:>8} {:>9} {:>9}",
                s.scenario,
                s.n,
                s.variant,
                s.trigger,
                s.period_ms,
                s.p50_us,
                s.p99_us,
                s.max_us,
                s.configured_latency_ms,
                s.p99_minus_latency_us,
                s.samples,
                opt(s.estimate_to_control_p99_us),
                opt(s.agent_pipeline_p99_us)
            );
            if let Some(e) = &s.error {
                println!("    error: {e}");
            }
        }
    }
    if !r.sense_n8.is_empty() {
        print_sense_n8(&r.sense_n8);
    }
    if !r.loops.is_empty() {
        println!("\n== agent loops, 1 kHz, 200 µs budget (worst agent, µs) ==");
        println!(
            "{:>3} {:<6} {:>6} {:>9} {:>9} {:>10} {:>10} {:>10} {:>10}",
            "n",
            "sched",
            "secs",
            "cycles",
            "overruns",
            "late p99",
            "late max",
            "comp p99",
            "comp max"
        );
        for l in &r.loops {
            println!(
                "{:>3} {:<6} {:>6.0} {:>9} {:>9} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
                l.n,
                l.sched,
                l.duration_s,
                l.cycles,
                l.overruns,
                l.wake_late_p99_us,
                l.wake_late_max_us,
                l.compute_p99_us,
                l.compute_max_us
            );
            if let Some(e) = &l.error {
                println!("    note: {e}");
            }
        }
    }
    if !r.group.is_empty() {
        println!("\n== whole group, realtime: CPU per simulated second ==");
        println!(
            "{:<10} {:>3} {:<8} {:>7} {:>7} {:>7} {:>8} {:>6} {:>10}  top consumers (CPU s)",
            "scenario", "n", "trigger", "sim s", "wall s", "goal s", "CPU s", "cores", "late p99"
        );
        for g in &r.group {
            let top: Vec<String> = g.top.iter().map(|(n, s)| format!("{n} {s:.2}")).collect();
            println!(
                "{:<10} {:>3} {:<8} {:>7.1} {:>7.1} {:>7} {:>8.2} {:>6.2} {:>8.0}µs  {}",
                g.scenario,
                g.n,
                g.trigger,
                g.sim_time_s,
                g.wall_time_s,
                g.time_to_goal_s
                    .map_or("-".to_string(), |t| format!("{t:.1}")),
                g.group_cpu_s,
                g.cores,
                g.wake_late_p99_us,
                top.join(", ")
            );
            if let Some(e) = &g.error {
                println!("    note: {e}");
            }
        }
    }
    println!("\nwall time {:.0} s", r.wall_time_s);
}

/// The n = 8 figures, each beside its goal: estimate publish → Control publish (worst agent's
/// p99) against 100 µs plus the worst compute p99, and truth → Control *published* less the
/// modelled latency (worst agent's p99, the agents' own `pipeline_us`) against one world tick
/// plus 200 µs. The launcher's truth → Control figure is printed beside them but judged
/// against nothing: the launcher reads Controls only when world-sim wakes it (every
/// `launcher_wake_every` ticks), so it adds up to one launcher wake period of its own. The
/// goals are for the event-driven agents; the periodic run is there to compare.
fn print_sense_n8(results: &[SenseResult]) {
    println!("\n== sense to actuate at n = 8 against issue 18's goals (µs, p99, worst agent) ==");
    println!(
        "{:<10} {:<8} {:<7} {:>8} {:>8} {:>6} {:>4} {:>10} {:>6} {:>4} {:>9} {:>13}",
        "variant",
        "trigger",
        "sched",
        "est>ctl",
        "compute",
        "goal",
        "met",
        "truth>ctl",
        "goal",
        "met",
        "launcher",
        "est>ctl range"
    );
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
    let met = |value: Option<f64>, goal: Option<f64>| match (value, goal) {
        (Some(v), Some(g)) if v <= g => "yes",
        (Some(_), Some(_)) => "no",
        _ => "-",
    };
    for s in results {
        if let Some(why) = &s.skipped {
            println!(
                "{:<10} {:<8} {:<7}  skipped: {why}",
                s.variant, s.trigger, s.sched
            );
            continue;
        }
        let launcher = (s.samples > 0).then_some(s.p99_minus_latency_us);
        let by_agent: Vec<f64> = s
            .per_agent
            .iter()
            .filter_map(|a| a.estimate_to_control_p99_us)
            .collect();
        let range = match (
            by_agent.iter().copied().reduce(f64::min),
            by_agent.iter().copied().reduce(f64::max),
        ) {
            (Some(lo), Some(hi)) => format!("{lo:.0}..{hi:.0}"),
            _ => "-".into(),
        };
        println!(
            "{:<10} {:<8} {:<7} {:>8} {:>8} {:>6} {:>4} {:>10} {:>6.0} {:>4} {:>9} {:>13}",
            s.variant,
            s.trigger,
            s.sched,
            opt(s.estimate_to_control_p99_us),
            opt(s.agent_compute_p99_us),
            opt(s.estimate_to_control_goal_us),
            met(s.estimate_to_control_p99_us, s.estimate_to_control_goal_us),
            opt(s.agent_pipeline_p99_us),
            s.truth_to_control_goal_us,
            met(s.agent_pipeline_p99_us, Some(s.truth_to_control_goal_us)),
            opt(launcher),
            range
        );
        if let Some(e) = &s.error {
            println!("    error: {e}");
        }
    }
    println!(
        "truth>ctl: truth stamp -> Control published by the agent, less the modelled latency \
         (the goal's figure).\nlauncher: truth stamp -> Control read by the launcher, less the \
         modelled latency; it reads on world-sim's wake-up every few ticks, so this adds up to \
         one launcher wake period (no goal)."
    );
    for s in results.iter().filter(|s| s.skipped.is_none()) {
        if s.per_agent.is_empty() {
            continue;
        }
        println!(
            "\n{} {} {}: p99 by robot (est>ctl = est>wake + wake>recv + recv>ctl per cycle)",
            s.variant, s.trigger, s.sched
        );
        let row = |name: &str, pick: fn(&AgentSense) -> Option<f64>| {
            let cells: Vec<String> = s
                .per_agent
                .iter()
                .map(|a| format!("{:>6}", opt(pick(a))))
                .collect();
            println!("  {name:<9} {}", cells.join(" "));
        };
        let robots: Vec<String> = s
            .per_agent
            .iter()
            .map(|a| format!("{:>6}", a.robot))
            .collect();
        println!("  {:<9} {}", "robot", robots.join(" "));
        row("est>ctl", |a| a.estimate_to_control_p99_us);
        row("est>wake", |a| a.estimate_to_wake_p99_us);
        row("wake>recv", |a| a.wake_to_received_p99_us);
        row("recv>ctl", |a| a.received_to_control_p99_us);
        row("compute", |a| a.compute_p99_us);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(sections: &[&str]) -> BenchArgs {
        BenchArgs {
            quick: true,
            out: None,
            samples: None,
            sections: sections.iter().map(|s| s.to_string()).collect(),
        }
    }

    #[test]
    fn no_section_list_runs_every_section() {
        for section in SECTIONS {
            assert!(wants(&args(&[]), section));
        }
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        bench: BenchArgs,
    }

    #[test]
    fn the_help_lists_every_section_name() {
        use clap::CommandFactory;
        let help = Cli::command().render_long_help().to_string();
        assert!(help.contains("--sections"), "{help}");
        for section in SECTIONS {
            assert!(help.contains(section), "{section} missing from:\n{help}");
        }
    }

    #[test]
    fn sections_parse_comma_separated_and_an_unknown_name_is_refused() {
        use clap::Parser;
        let cli = Cli::try_parse_from(["bench", "--sections", "sense8,transport"]).unwrap();
        assert_eq!(cli.bench.sections, ["sense8", "transport"]);
        let err = Cli::try_parse_from(["bench", "--sections", "sense9"])
            .err()
            .expect("an unknown section is refused");
        assert!(err.to_string().contains("sense9"), "{err}");
    }

    #[test]
    fn a_section_list_runs_only_the_sections_it_names() {
        let a = args(&["transport", "step"]);
        assert!(wants(&a, "transport") && wants(&a, "step"));
        assert!(!wants(&a, "sense") && !wants(&a, "loops"));
    }
}
