//! `caging-bridge bench`: one-way latency of Control and WorldState samples over Zenoh between
//! two network namespaces joined by a veth pair (TCP), side by side with local iceoryx2
//! between two processes. Both ends run on one machine, so they share CLOCK_MONOTONIC and the
//! one-way latency is read directly: receive time minus the stamp the sender wrote.
//!
//! Then sense → actuate with the agents on another host: the same scenario run by `caging run`
//! once on one host and once with world-sim and vision-stub in one namespace and every agent
//! in the other (each with a private /dev/shm and /tmp), compared by the agents' own pipeline
//! figures (truth stamp → Control published, less the modelled perception latency) and the
//! launcher's truth → Control received.
//!
//! Needs root (it makes two network namespaces and removes them at the end).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use caging_runtime::lockstep::{VISION_PARTICIPANT, Waker};
use caging_runtime::{
    Control, Limits, Publisher, RunNamespace, Subscriber, Topic, WorldState, create_node,
};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::bridge::{BRIDGE_TUNING, Tuning, now_ns, tuning_from_env, zenoh_config_tuned};
use crate::layout::{Wire, decode, encode};
use crate::private_host::{KEEP_DIRS_VAR, PRIVATE_SHM_AND_TMP, kept_under_tmp};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Samples per case (after a one-second warm-up).
    #[arg(long, default_value_t = 5000)]
    pub samples: u64,
    /// Publication rate (Hz).
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    /// Write the results as JSON here.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
    /// The scenario of the sense → actuate runs.
    #[arg(long, default_value = "scenarios/default.toml")]
    pub scenario: PathBuf,
    /// Where the sense → actuate runs write their folders (each host binds it back over its
    /// private /tmp when it lies there).
    #[arg(long, default_value = "runs/bench-cross-host")]
    pub work_dir: PathBuf,
    /// Skip the sense → actuate runs (latency cases only).
    #[arg(long)]
    pub no_runs: bool,
}

#[derive(clap::Args, Debug)]
pub struct PeerArgs {
    /// send or receive.
    #[arg(long)]
    pub role: String,
    /// zenoh or iceoryx2.
    #[arg(long)]
    pub transport: String,
    /// control or world_state.
    #[arg(long)]
    pub sample: String,
    #[arg(long, default_value_t = 5000)]
    pub samples: u64,
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    #[arg(long)]
    pub listen: Vec<String>,
    #[arg(long)]
    pub connect: Vec<String>,
    /// iceoryx2 run id.
    #[arg(long, default_value = "bench")]
    pub run_id: String,
    /// Zenoh's transport tuning (the bridges' when not given).
    #[arg(long, value_enum)]
    pub tuning: Option<Tuning>,
}

/// One case's figures, as the receiving peer prints them.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CaseResult {
    pub transport: String,
    pub sample: String,
    pub bytes: usize,
    pub sent: u64,
    pub received: u64,
    pub dropped_percent: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// The bridged case: what the two bridges' processes used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge_cpu: Option<BridgeCpu>,
}

/// CPU time (utime + stime, from /proc/PID/stat) of the bridged case's two bridges, sending
/// host's first: while they wait with nothing to carry, and while the case's samples cross.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BridgeCpu {
    pub idle_window_s: f64,
    pub idle_cpu_ms_per_s: [f64; 2],
    pub crossing_window_s: f64,
    pub crossing_cpu_ms_per_s: [f64; 2],
}

/// One sense → actuate run's figures.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    pub placement: String,
    pub outcome: String,
    /// Over the agents: the median of their p50s and the largest p99 of truth stamp → Control
    /// published, less the modelled perception latency (robot-agent's `pipeline_us`).
    pub agent_pipeline_p50_us: f64,
    pub agent_pipeline_p99_us: f64,
    /// The launcher's truth stamp → Control received (polled every 2 ms: an upper bound).
    pub launcher_truth_to_control_p50_us: f64,
    pub launcher_truth_to_control_p99_us: f64,
    /// Agents on the other host: CPU seconds the main host's bridge used per simulated second
    /// (its launcher's `cpu.json` and `report.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub main_bridge_cpu_s_per_sim_s: Option<f64>,
}

/// Everything `caging-bridge bench` measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchResults {
    pub transport: String,
    /// The case whose Zenoh configuration the bridges use (the goal is checked on it).
    #[serde(default)]
    pub bridge_case: String,
    pub cases: Vec<CaseResult>,
    pub runs: Vec<RunResult>,
}

const WARMUP_S: f64 = 1.0;

/// The robots of the run the bench's samples belong to. Its bridges validate every sample
/// against the run's robot count, as any subscriber does, so the samples must agree with it:
/// a WorldState of another count is rejected before it leaves its host.
const BENCH_ROBOTS: u32 = 1;

/// How long the bridged case's bridges wait idle while their CPU is measured.
const IDLE_WINDOW: Duration = Duration::from_secs(3);

/// The samples the bench sends: all zeros but the robot count, valid for [`BENCH_ROBOTS`].
fn bench_world_state() -> WorldState {
    let mut world = zero::<WorldState>();
    world.robot_count = BENCH_ROBOTS;
    world
}

fn bench_control() -> Control {
    zero::<Control>()
}

fn bench_limits() -> Limits {
    Limits::for_robots(BENCH_ROBOTS)
}

/// CPU time a process has used so far (utime + stime in /proc/PID/stat), in seconds.
fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // The fields after the command name, which is in parentheses and may hold spaces.
    let rest = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest)
        .ok_or_else(|| anyhow::anyhow!("/proc/{pid}/stat has no command name"))?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the line; `rest` starts at field 3.
    let ticks = |i: usize| -> anyhow::Result<f64> {
        Ok(fields
            .get(i - 3)
            .ok_or_else(|| anyhow::anyhow!("/proc/{pid}/stat is short"))?
            .parse::<u64>()? as f64)
    };
    // SAFETY: sysconf only reads a configuration value.
    let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Ok((ticks(14)? + ticks(15)?) / per_second)
}

/// Two network namespaces with a veth pair between them, removed on drop.
struct VethPair {
    names: [String; 2],
}

fn ip(args: &[&str]) -> anyhow::Result<()> {
    let status = Command::new("ip").args(args).status()?;
    anyhow::ensure!(status.success(), "ip {} failed: {status}", args.join(" "));
    Ok(())
}

impl VethPair {
    fn create() -> anyhow::Result<Self> {
        let tag = format!("cgb{}", std::process::id());
        let pair = Self {
            names: [format!("{tag}a"), format!("{tag}b")],
        };
        let [a, b] = &pair.names;
        ip(&["netns", "add", a])?;
        ip(&["netns", "add", b])?;
        ip(&[
            "link", "add", "veth0", "netns", a, "type", "veth", "peer", "name", "veth0", "netns", b,
        ])?;
        for (ns, addr) in [(a, "10.78.0.1/24"), (b, "10.78.0.2/24")] {
            ip(&["-n", ns, "addr", "add", addr, "dev", "veth0"])?;
            ip(&["-n", ns, "link", "set", "veth0", "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(pair)
    }
}

impl Drop for VethPair {
    fn drop(&mut self) {
        for ns in &self.names {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// Runs every case and prints a table.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let exe = std::env::current_exe()?;
    let pair = VethPair::create()
        .map_err(|e| anyhow::anyhow!("cannot make the network namespaces (needs root): {e:#}"))?;
    let mut results = Vec::new();
    for sample in ["control", "world_state"] {
        for way in Way::ALL {
            let result = case(&exe, &pair, way, sample, &args)?;
            println!(
                "{:<21} {:<12} {:>5} B  p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>9.1} µs  received {}/{} ({:.2} % dropped)",
                result.transport,
                result.sample,
                result.bytes,
                result.p50_us,
                result.p99_us,
                result.max_us,
                result.received,
                result.sent,
                result.dropped_percent
            );
            results.push(result);
        }
    }
    let mut runs = Vec::new();
    if !args.no_runs {
        for cross_host in [false, true] {
            let run = sense_actuate(&exe, &pair, &args, cross_host)?;
            if let Some(cpu) = run.main_bridge_cpu_s_per_sim_s {
                println!(
                    "main host's bridge: {:.1} ms of CPU per simulated second",
                    1e3 * cpu
                );
            }
            println!(
                "sense → actuate, {:<26} agents' pipeline p50 {:>8.1} µs  p99 {:>8.1} µs; \
                 launcher truth → Control p50 {:>8.1} µs  p99 {:>8.1} µs ({})",
                run.placement,
                run.agent_pipeline_p50_us,
                run.agent_pipeline_p99_us,
                run.launcher_truth_to_control_p50_us,
                run.launcher_truth_to_control_p99_us,
                run.outcome
            );
            runs.push(run);
        }
    }
    drop(pair);
    if let Some(path) = args.json {
        let all = BenchResults {
            transport: "zenoh over TCP (veth)".to_string(),
            bridge_case: Way::Zenoh(tuning_from_env()?, None).name(),
            cases: results,
            runs,
        };
        std::fs::write(path, serde_json::to_vec_pretty(&all)?)?;
    }
    Ok(())
}

/// Runs the scenario on one host, or with its agents on the other side of the veth pair.
fn sense_actuate(
    exe: &Path,
    pair: &VethPair,
    args: &BenchArgs,
    cross_host: bool,
) -> anyhow::Result<RunResult> {
    let caging = exe.with_file_name("caging");
    anyhow::ensure!(
        caging.is_file(),
        "{} is missing: the sense → actuate runs need the launcher beside caging-bridge \
         (cargo build --release), or pass --no-runs",
        caging.display()
    );
    let robots = caging_runtime::Scenario::from_file(&args.scenario)?
        .resolve()?
        .robot_count();
    let placement = if cross_host {
        "agents on the other host"
    } else {
        "one host"
    };
    let work = args
        .work_dir
        .join(if cross_host { "two-hosts" } else { "one-host" });
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work)?;
    let work = std::fs::canonicalize(&work)?;
    let scenario = std::fs::canonicalize(&args.scenario)?;
    let (main_out, agents_out) = if cross_host {
        let spec = format!("A=world-sim,vision-stub;B=robot-0..{}", robots - 1);
        let run_id = format!("cgbench{}", std::process::id());
        let [a, b] = &pair.names;
        let host = |name: &str, ns: &str, listen: &str, connect: Option<&str>| {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns, "sh", "-c"])
                .arg(PRIVATE_SHM_AND_TMP)
                .arg(&caging)
                .arg("run")
                .arg(&scenario)
                .arg("--out")
                .arg(work.join(name))
                .args([
                    "--hosts", &spec, "--host", name, "--run-id", &run_id, "--quiet",
                ])
                .args(["--zenoh-listen", listen]);
            if let Some(peer) = connect {
                c.args(["--zenoh-connect", peer]);
            }
            // What the private /tmp would hide, where under /tmp (a fresh clone there): the
            // executables, the scenario, the run folders.
            let executables = caging.parent().unwrap_or(Path::new("/"));
            let scenarios = scenario.parent().unwrap_or(Path::new("/"));
            c.env(
                KEEP_DIRS_VAR,
                kept_under_tmp(&[executables, scenarios, &work]),
            )
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null());
            c
        };
        let mut agents = host("B", b, "tcp/10.78.0.2:7447", Some("tcp/10.78.0.1:7447")).spawn()?;
        let main = host("A", a, "tcp/10.78.0.1:7447", None).status();
        let agents = agents.wait()?;
        let main = main?;
        anyhow::ensure!(
            agents.success(),
            "the agents' host exited {agents} (see {})",
            work.join("B").display()
        );
        // Exit 1 is an outcome (timeout, infeasible): the figures still stand.
        anyhow::ensure!(
            main.code().is_some_and(|c| c <= 1),
            "the main host exited {main} (see {})",
            work.join("A").display()
        );
        (work.join("A"), work.join("B"))
    } else {
        let status = Command::new(&caging)
            .arg("run")
            .arg(&scenario)
            .arg("--out")
            .arg(work.join("run"))
            .arg("--quiet")
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .status()?;
        anyhow::ensure!(
            status.code().is_some_and(|c| c <= 1),
            "caging run exited {status}"
        );
        (work.join("run"), work.join("run"))
    };
    let read = |path: PathBuf| -> anyhow::Result<serde_json::Value> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
        Ok(serde_json::from_str(&text)?)
    };
    let report = read(main_out.join("report.json"))?;
    let mut p50s = Vec::new();
    let mut p99 = 0.0f64;
    for i in 0..robots {
        let stats = read(agents_out.join("agents").join(format!("robot-{i}.json")))?;
        let pipeline = &stats["pipeline_us"];
        if let (Some(p50), Some(q99)) = (pipeline["p50"].as_f64(), pipeline["p99"].as_f64()) {
            p50s.push(p50);
            p99 = p99.max(q99);
        }
    }
    anyhow::ensure!(!p50s.is_empty(), "no agent wrote its pipeline figures");
    p50s.sort_by(f64::total_cmp);
    let launcher = &report["latency"]["truth_to_control_us"];
    let main_bridge_cpu_s_per_sim_s = if cross_host {
        let cpu = read(main_out.join("cpu.json"))?;
        let bridge = cpu["processes"]
            .as_array()
            .and_then(|all| all.iter().find(|p| p["name"] == "bridge"))
            .ok_or_else(|| anyhow::anyhow!("the main host's cpu.json has no bridge"))?;
        let seconds = |key: &str| bridge[key].as_f64().unwrap_or(f64::NAN);
        let sim_s = report["sim_time_s"].as_f64().unwrap_or(f64::NAN);
        Some((seconds("user_s") + seconds("system_s")) / sim_s)
    } else {
        None
    };
    Ok(RunResult {
        main_bridge_cpu_s_per_sim_s,
        placement: placement.to_string(),
        outcome: report["outcome"].as_str().unwrap_or("?").to_string(),
        agent_pipeline_p50_us: p50s[p50s.len() / 2],
        agent_pipeline_p99_us: p99,
        launcher_truth_to_control_p50_us: launcher["p50"].as_f64().unwrap_or(f64::NAN),
        launcher_truth_to_control_p99_us: launcher["p99"].as_f64().unwrap_or(f64::NAN),
    })
}

/// How a case's samples travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Way {
    /// Two processes on one host's shared memory.
    Iceoryx2,
    /// Zenoh session to Zenoh session over the veth pair, with Zenoh's RX runtime given this
    /// many worker threads (its default is 2).
    Zenoh(Tuning, Option<usize>),
    /// iceoryx2 on one host, its bridge, Zenoh over the veth pair, the other host's bridge,
    /// iceoryx2 there: the whole path of a remote agent's Control.
    Bridged,
}

impl Way {
    const ALL: [Way; 5] = [
        Way::Iceoryx2,
        Way::Zenoh(Tuning::Queued, None),
        Way::Zenoh(Tuning::Lowlatency, None),
        Way::Zenoh(Tuning::Lowlatency, Some(1)),
        Way::Bridged,
    ];

    fn name(self) -> String {
        match self {
            Way::Iceoryx2 => "iceoryx2".to_string(),
            Way::Zenoh(tuning, None) => format!("zenoh-{}", tuning.name()),
            Way::Zenoh(tuning, Some(rx)) => format!("zenoh-{}-rx{rx}", tuning.name()),
            Way::Bridged => "bridged".to_string(),
        }
    }
}

/// A bridge of the bridged case: stopped with SIGTERM and reaped on drop.
struct BenchBridge(std::process::Child);

impl Drop for BenchBridge {
    fn drop(&mut self) {
        // SAFETY: kill with the PID of our own, unreaped child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(10);
        while !matches!(self.0.try_wait(), Ok(Some(_))) {
            if Instant::now() > deadline {
                let _ = self.0.kill();
                let _ = self.0.wait();
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Starts the two bridges of the bridged case and waits until both have made their local
/// ports (past opening their Zenoh sessions).
fn bridges(
    exe: &Path,
    pair: &VethPair,
    sample: &str,
    run_ids: [&str; 2],
) -> anyhow::Result<[BenchBridge; 2]> {
    let route = if sample == "control" {
        "control/0"
    } else {
        "world_state"
    };
    let [a, b] = &pair.names;
    let start = |ns: &str, host: &str, local: &str, args: &[&str]| -> anyhow::Result<_> {
        let child = Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(exe)
            .args(["run", "--run-id", run_ids[0], "--host", host, "--robots"])
            .arg(BENCH_ROBOTS.to_string())
            .args(["--local-run-id", local])
            .args(args)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .spawn()?;
        Ok(BenchBridge(child))
    };
    let sending = start(
        a,
        "A",
        run_ids[0],
        &["--out", route, "--listen", "tcp/10.78.0.1:7449"],
    )?;
    let receiving = start(
        b,
        "B",
        run_ids[1],
        &["--in", route, "--connect", "tcp/10.78.0.1:7449"],
    )?;
    let deadline = Instant::now() + Duration::from_secs(30);
    for (run_id, node) in [(run_ids[0], "bridge-A-out"), (run_ids[1], "bridge-B-in")] {
        let namespace = RunNamespace::new(run_id)?;
        while !caging_runtime::liveliness::list_nodes(&namespace)
            .unwrap_or_default()
            .iter()
            .any(|n| n.alive && n.name == node)
        {
            anyhow::ensure!(Instant::now() < deadline, "no {node} in 30 s");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    Ok([sending, receiving])
}

fn case(
    exe: &std::path::Path,
    pair: &VethPair,
    way: Way,
    sample: &str,
    args: &BenchArgs,
) -> anyhow::Result<CaseResult> {
    let transport = match way {
        Way::Zenoh(..) => "zenoh",
        Way::Iceoryx2 | Way::Bridged => "iceoryx2",
    };
    let run_id = format!("bench{}{}", std::process::id(), &sample[..1]);
    // The bridged case's two hosts share this machine's /dev/shm: a namespace each.
    let run_ids = match way {
        Way::Bridged => [format!("{run_id}a"), format!("{run_id}b")],
        _ => [run_id.clone(), run_id],
    };
    let bridges_running = match way {
        Way::Bridged => Some(bridges(
            exe,
            pair,
            sample,
            [run_ids[0].as_str(), run_ids[1].as_str()],
        )?),
        _ => None,
    };
    let peer = |role: &str, netns: Option<&str>, endpoint: &[&str]| {
        let mut c = match netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(exe);
                c
            }
            None => Command::new(exe),
        };
        c.args(["bench-peer", "--role", role, "--transport", transport])
            .args(["--sample", sample])
            .args(["--samples", &args.samples.to_string()])
            .args(["--rate-hz", &args.rate_hz.to_string()])
            .args(["--run-id", &run_ids[usize::from(role == "receive")]])
            .args(endpoint)
            .stdout(Stdio::piped());
        if let Way::Zenoh(tuning, rx) = way {
            c.args(["--tuning", tuning.name()]);
            if let Some(rx) = rx {
                c.env("ZENOH_RUNTIME", format!("(rx: (worker_threads: {rx}))"));
            }
        }
        c
    };
    let apart = way != Way::Iceoryx2;
    let [a, b] = &pair.names;
    let cpu_of = |bridges: &[BenchBridge; 2]| -> anyhow::Result<[f64; 2]> {
        Ok([
            cpu_seconds(bridges[0].0.id())?,
            cpu_seconds(bridges[1].0.id())?,
        ])
    };
    // Idle first: both bridges up, nothing published yet.
    let idle = match &bridges_running {
        Some(bridges) => {
            let before = cpu_of(bridges)?;
            std::thread::sleep(IDLE_WINDOW);
            let after = cpu_of(bridges)?;
            Some(per_second(before, after, IDLE_WINDOW.as_secs_f64()))
        }
        None => None,
    };
    let crossing_from = match &bridges_running {
        Some(bridges) => Some((cpu_of(bridges)?, Instant::now())),
        None => None,
    };
    let receiver = peer(
        "receive",
        apart.then_some(b.as_str()),
        &["--listen", "tcp/10.78.0.2:7448"],
    )
    .spawn()?;
    let mut sender = peer(
        "send",
        apart.then_some(a.as_str()),
        &["--connect", "tcp/10.78.0.2:7448"],
    )
    .spawn()?;
    let sent_ok = sender.wait()?.success();
    let output = receiver.wait_with_output()?;
    anyhow::ensure!(
        sent_ok && output.status.success(),
        "{} {sample}: a peer failed",
        way.name()
    );
    let mut result: CaseResult = serde_json::from_slice(&output.stdout)?;
    result.transport = way.name();
    if let (Some(bridges), Some((before, since)), Some(idle)) =
        (&bridges_running, crossing_from, idle)
    {
        let window = since.elapsed().as_secs_f64();
        result.bridge_cpu = Some(BridgeCpu {
            idle_window_s: IDLE_WINDOW.as_secs_f64(),
            idle_cpu_ms_per_s: idle,
            crossing_window_s: window,
            crossing_cpu_ms_per_s: per_second(before, cpu_of(bridges)?, window),
        });
    }
    // Only now is every process of the case gone (peers, then bridges): removing the run's
    // resources earlier pulls them from under a process that still uses them.
    drop(bridges_running);
    if transport == "iceoryx2" {
        let mut ids = run_ids.to_vec();
        ids.dedup();
        for run_id in &ids {
            caging_runtime::liveliness::remove_run(&RunNamespace::new(run_id)?)?;
        }
    }
    Ok(result)
}

/// CPU milliseconds per second of `window` between two readings of each bridge.
fn per_second(before: [f64; 2], after: [f64; 2], window: f64) -> [f64; 2] {
    [0, 1].map(|i| 1e3 * (after[i] - before[i]) / window)
}

/// One end of one case.
pub fn peer(args: PeerArgs) -> anyhow::Result<()> {
    match (args.sample.as_str(), args.role.as_str()) {
        ("control", "send") => send(&args, Topic::Control(0), bench_control(), |v, seq, now| {
            v.sequence = seq;
            v.publish_stamp_ns = now;
        }),
        ("world_state", "send") => send(
            &args,
            Topic::WorldState,
            bench_world_state(),
            |v, seq, now| {
                v.tick = seq;
                v.truth_stamp_ns = now;
            },
        ),
        ("control", "receive") => receive::<Control>(&args, Topic::Control(0), |v| {
            (v.sequence, v.publish_stamp_ns)
        }),
        ("world_state", "receive") => {
            receive::<WorldState>(&args, Topic::WorldState, |v| (v.tick, v.truth_stamp_ns))
        }
        (sample, role) => anyhow::bail!("unknown case {sample} {role}"),
    }
}

fn zero<T: Wire>() -> T {
    // SAFETY: `Wire` types are plain integers and floats: all-zero bytes are a valid value.
    unsafe { core::mem::zeroed() }
}

fn key(sample: &str) -> String {
    format!("caging/bench/{sample}")
}

fn send<T: Wire>(
    args: &PeerArgs,
    topic: Topic,
    mut value: T,
    stamp: impl Fn(&mut T, u64, u64),
) -> anyhow::Result<()> {
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let warmup = (WARMUP_S * args.rate_hz) as u64;
    let total = warmup + args.samples;
    let start = Instant::now();
    let pace = |i: u64| {
        let due = start + period.mul_f64(i as f64);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    };
    if args.transport == "zenoh" {
        let tuning = args.tuning.unwrap_or(BRIDGE_TUNING);
        let session = zenoh::open(zenoh_config_tuned(&args.listen, &args.connect, tuning)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let publisher = session
            .declare_publisher(key(&args.sample))
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // Start once the receiver is there: samples sent before would be lost, not late.
        let connected_by = Instant::now() + Duration::from_secs(30);
        while !publisher
            .matching_status()
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .matching()
        {
            anyhow::ensure!(
                Instant::now() < connected_by,
                "the receiver never subscribed in 30 s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let header = T::layout().header();
        let mut frame = Vec::new();
        let start = Instant::now();
        let pace = |i: u64| {
            let due = start + period.mul_f64(i as f64);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        };
        for i in 0..total {
            pace(i);
            stamp(&mut value, i, now_ns());
            encode(&value, &header, &mut frame);
            publisher
                .put(frame.clone())
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        // The end marker: a frame with sequence u64::MAX.
        std::thread::sleep(Duration::from_millis(200));
        stamp(&mut value, u64::MAX, now_ns());
        encode(&value, &header, &mut frame);
        publisher
            .put(frame)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        std::thread::sleep(Duration::from_millis(200));
        session.close().wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    } else {
        let namespace = RunNamespace::new(&args.run_id)?;
        let node = create_node(&namespace, "bench-send")?;
        let publisher = Publisher::<T>::create(&node, &namespace, topic)?;
        // As world-sim does after each WorldState: a bridge listens on it.
        let waker = (topic == Topic::WorldState)
            .then(|| Waker::open(&node, &namespace, VISION_PARTICIPANT))
            .transpose()?;
        let publish = |value: &T| -> anyhow::Result<()> {
            publisher.publish(value)?;
            if let Some(waker) = &waker {
                waker.wake();
            }
            Ok(())
        };
        for i in 0..total {
            pace(i);
            stamp(&mut value, i, now_ns());
            publish(&value)?;
        }
        for _ in 0..50 {
            std::thread::sleep(Duration::from_millis(10));
            stamp(&mut value, u64::MAX, now_ns());
            publish(&value)?;
        }
    }
    Ok(())
}

fn receive<T: Wire>(
    args: &PeerArgs,
    topic: Topic,
    read: impl Fn(&T) -> (u64, u64) + Send + Sync + 'static,
) -> anyhow::Result<()> {
    let warmup = (WARMUP_S * args.rate_hz) as u64;
    let latencies = Arc::new(Mutex::new(Vec::<u64>::with_capacity(args.samples as usize)));
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let note = {
        let latencies = Arc::clone(&latencies);
        let done = Arc::clone(&done);
        move |value: &T, now: u64| {
            let (seq, stamp) = read(value);
            if seq == u64::MAX {
                done.store(true, std::sync::atomic::Ordering::Relaxed);
            } else if seq >= warmup {
                latencies
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push(now.saturating_sub(stamp));
            }
        }
    };
    let deadline = Instant::now()
        + Duration::from_secs_f64(WARMUP_S + args.samples as f64 / args.rate_hz + 30.0);
    if args.transport == "zenoh" {
        let tuning = args.tuning.unwrap_or(BRIDGE_TUNING);
        let session = zenoh::open(zenoh_config_tuned(&args.listen, &args.connect, tuning)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let layout = T::layout();
        let header = layout.header();
        let _subscriber = session
            .declare_subscriber(key(&args.sample))
            .callback(move |sample| {
                let now = now_ns();
                if let Ok(value) = decode::<T>(&sample.payload().to_bytes(), &layout, &header) {
                    note(&value, now);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        while !done.load(std::sync::atomic::Ordering::Relaxed) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
    } else {
        let namespace = RunNamespace::new(&args.run_id)?;
        let node = create_node(&namespace, "bench-receive")?;
        let mut subscriber =
            Subscriber::<T>::create_recording(&node, &namespace, topic, bench_limits())?;
        while !done.load(std::sync::atomic::Ordering::Relaxed) && Instant::now() < deadline {
            match subscriber.next()? {
                Some(value) => note(&value, now_ns()),
                None => std::thread::yield_now(),
            }
        }
        // The case removes the run once every process of it is gone.
        drop(subscriber);
        drop(node);
    }
    let latencies = latencies.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let mut histogram = Histogram::<u64>::new(3)?;
    for ns in &latencies {
        histogram.record(*ns)?;
    }
    let received = latencies.len() as u64;
    let result = CaseResult {
        transport: args.transport.clone(),
        sample: args.sample.clone(),
        bytes: size_of::<T>(),
        sent: args.samples,
        received,
        dropped_percent: 100.0 * (args.samples.saturating_sub(received)) as f64
            / args.samples as f64,
        p50_us: histogram.value_at_quantile(0.5) as f64 / 1e3,
        p99_us: histogram.value_at_quantile(0.99) as f64 / 1e3,
        max_us: histogram.max() as f64 / 1e3,
        bridge_cpu: None,
    };
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use caging_runtime::Validate;

    #[test]
    fn the_bench_s_samples_pass_the_validation_its_bridges_apply() {
        // The bridges run with `--robots BENCH_ROBOTS` and drop what fails these checks.
        assert_eq!(bench_world_state().validate(&bench_limits()), Ok(()));
        assert_eq!(bench_control().validate(&bench_limits()), Ok(()));
        // What the bridged WorldState case once sent: no robots, so every one was dropped.
        assert!(zero::<WorldState>().validate(&bench_limits()).is_err());
    }

    #[test]
    fn a_process_s_cpu_time_is_read_from_its_stat_line() {
        // Spinning uses CPU: the reading must move on (by one clock tick at least).
        let before = cpu_seconds(std::process::id()).unwrap();
        let give_up = Instant::now() + Duration::from_secs(60);
        let mut spins = 0u64;
        let after = loop {
            spins = std::hint::black_box(spins + 1);
            if spins.is_multiple_of(100_000) {
                let now = cpu_seconds(std::process::id()).unwrap();
                if now > before {
                    break now;
                }
                assert!(Instant::now() < give_up, "CPU time stuck at {before} s");
            }
        };
        assert!(after - before < 60.0, "{before} → {after}");
    }
}
