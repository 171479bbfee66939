//! One machine that behaves like three hosts: network namespaces A, B and C joined by veth
//! pairs to a bridge device in a fourth ("switch") namespace, each host's launcher in its own
//! mount namespace with a private /dev/shm and /tmp, so nothing can pass between hosts but
//! Zenoh over TCP. Host A runs world-sim, vision-stub and the main launcher; B and C the agents.
//!
//! Needs root (network namespaces); without it each test says so and skips. Every namespace is
//! removed by a guard, also when a test fails. Timing is read from the run's own files (the
//! bridges' status changes, stamped on the shared CLOCK_MONOTONIC) and printed; the ≤ 100 ms
//! bounds are realtime properties on a loaded machine, so they are reported, not asserted.

mod common;
// A host of its own (private /dev/shm and /tmp), shared with `caging-bridge bench`: that crate
// links Zenoh, which this package must not, so the file is included rather than depended on.
#[path = "../bridge/src/private_host.rs"]
mod private_host;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use caging::hosts::HostSummary;
use caging::report::{Outcome, Report};
use caging_runtime::clock::monotonic_ns;
use common::*;
use private_host::{KEEP_DIRS_VAR, PRIVATE_SHM_AND_TMP, kept_under_tmp};

const SAFE_STOP: u64 = 4;

/// The test's namespaces, removed on drop.
struct Net {
    tag: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {} failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

const HOSTS: [(&str, &str); 3] = [("a", "10.77.0.1"), ("b", "10.77.0.2"), ("c", "10.77.0.3")];

impl Net {
    /// Three hosts on one switch, or why not (then the test skips).
    fn create() -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root".to_string());
        }
        static COUNT: AtomicU32 = AtomicU32::new(0);
        let net = Self {
            tag: format!(
                "cgh{}x{}",
                std::process::id(),
                COUNT.fetch_add(1, Ordering::Relaxed)
            ),
        };
        let switch = net.ns("s");
        ip(&["netns", "add", &switch])?;
        ip(&["-n", &switch, "link", "add", "br0", "type", "bridge"])?;
        ip(&["-n", &switch, "link", "set", "br0", "up"])?;
        for (host, addr) in HOSTS {
            let ns = net.ns(host);
            let port = format!("p{host}");
            ip(&["netns", "add", &ns])?;
            ip(&[
                "link", "add", "eth0", "netns", &ns, "type", "veth", "peer", "name", &port,
                "netns", &switch,
            ])?;
            ip(&["-n", &switch, "link", "set", &port, "master", "br0"])?;
            ip(&["-n", &switch, "link", "set", &port, "up"])?;
            ip(&[
                "-n",
                &ns,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                "eth0",
            ])?;
            ip(&["-n", &ns, "link", "set", "eth0", "up"])?;
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        }
        Ok(net)
    }

    fn ns(&self, host: &str) -> String {
        format!("{}{host}", self.tag)
    }

    /// Cuts (or restores) `host`'s cable at the switch.
    fn set_link(&self, host: &str, up: bool) {
        ip(&[
            "-n",
            &self.ns("s"),
            "link",
            "set",
            &format!("p{host}"),
            if up { "up" } else { "down" },
        ])
        .unwrap();
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for host in ["a", "b", "c", "s"] {
            let _ = ip(&["netns", "del", &self.ns(host)]);
        }
    }
}

/// The test's hosts, or `None` after saying why they cannot be made here. Under CI
/// (`CI=true`) that is a failure, not a skip: CI here runs as root.
fn net_or_skip(test: &str) -> Option<Net> {
    match Net::create() {
        Ok(net) => Some(net),
        Err(why) => {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "{test}: cannot make network namespaces ({why}); CI must run it as root"
            );
            eprintln!("{test}: skipped: cannot make network namespaces ({why}); run as root");
            None
        }
    }
}

/// One host's launcher, killed (and with it, by PR_SET_PDEATHSIG, its children) on drop.
struct Launcher {
    host: &'static str,
    child: Option<Child>,
    out: PathBuf,
}

impl Launcher {
    fn wait(&mut self, limit: Duration) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + limit;
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                self.child = None;
                return Some(status);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn terminate(&mut self) -> ExitStatus {
        if let Some(child) = &self.child {
            // SAFETY: kill with the PID of our own, unreaped child.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        }
        self.wait(Duration::from_secs(30))
            .unwrap_or_else(|| panic!("host {} did not stop on SIGTERM", self.host))
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn bridge_binary() -> PathBuf {
    let path = Path::new(env!("CARGO_BIN_EXE_caging")).with_file_name("caging-bridge");
    assert!(
        path.is_file(),
        "{} is missing: build it first (cargo build -p caging-bridge; `cargo test` at the \
         workspace root builds it)",
        path.display()
    );
    path
}

/// The directories a host's launcher reads or writes that its private /tmp would hide: the
/// checkout (scenarios) and the target directory (executables, run folders), where under /tmp.
fn kept_dirs() -> String {
    let target = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("CARGO_TARGET_TMPDIR has a parent");
    kept_under_tmp(&[Path::new(env!("CARGO_MANIFEST_DIR")), target])
}

/// What the three hosts left.
struct Finished {
    report: Report,
    summaries: Vec<HostSummary>,
    /// Host name → its bridge's counters.
    bridges: Vec<(String, serde_json::Value)>,
}

impl Finished {
    fn bridge(&self, host: &str) -> &serde_json::Value {
        &self.bridges.iter().find(|(h, _)| h == host).unwrap().1
    }
}

/// Runs `scenario_file` with B's and C's agents given; `during` sees A's progress lines and
/// may act on the network while the run goes on.
fn run_on_three_hosts(
    net: &Net,
    test: &str,
    scenario_file: &str,
    on_b: &str,
    on_c: &str,
    mut during: impl FnMut(&str),
) -> Finished {
    bridge_binary();
    let root = out_dir(test);
    let run_id = format!("{}r", net.tag);
    let placement = format!("A=world-sim,vision-stub;B={on_b};C={on_c}");
    let scenario = scenario(scenario_file);
    let endpoint = |addr: &str| format!("tcp/{addr}:7447");
    let start = |host: &'static str, addr: &str, connect: &[&str], quiet: bool| {
        let out = root.join(host);
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &net.ns(&host.to_lowercase())])
            .args(["sh", "-c"])
            .arg(PRIVATE_SHM_AND_TMP)
            .arg(env!("CARGO_BIN_EXE_caging"))
            .arg("run")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .args(["--hosts", &placement, "--host", host, "--run-id", &run_id])
            .args(["--zenoh-listen", &endpoint(addr)]);
        for peer in connect {
            c.args(["--zenoh-connect", &endpoint(peer)]);
        }
        if quiet {
            c.arg("--quiet");
        }
        c.env(KEEP_DIRS_VAR, kept_dirs())
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let child = c.spawn().expect("start a host's launcher");
        Launcher {
            host,
            child: Some(child),
            out,
        }
    };
    let (a_ip, b_ip, c_ip) = (HOSTS[0].1, HOSTS[1].1, HOSTS[2].1);
    let mut b = start("B", b_ip, &[a_ip], true);
    let mut c = start("C", c_ip, &[a_ip, b_ip], true);
    let mut a = start("A", a_ip, &[], false);
    let stderr_of = |l: &mut Launcher| {
        let stderr = l.child.as_mut().unwrap().stderr.take().unwrap();
        let (tx, rx) = mpsc::channel::<String>();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        rx
    };
    let a_lines = stderr_of(&mut a);
    let b_lines = stderr_of(&mut b);
    let c_lines = stderr_of(&mut c);
    let deadline = Instant::now() + Duration::from_secs(300);
    let mut a_log = String::new();
    let a_status = loop {
        match a_lines.recv_timeout(Duration::from_millis(100)) {
            Ok(line) => {
                during(&line);
                a_log.push_str(&line);
                a_log.push('\n');
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                break a.wait(Duration::from_secs(30)).expect("host A exits");
            }
        }
        assert!(
            Instant::now() < deadline,
            "host A did not finish in 300 s:\n{a_log}"
        );
    };
    let drain = |rx: &mpsc::Receiver<String>| rx.try_iter().collect::<Vec<_>>().join("\n");
    // B and C stop when A's bridge announces the end; a host that never heard it is stopped.
    let mut exits = Vec::new();
    for l in [&mut b, &mut c] {
        let status = match l.wait(Duration::from_secs(20)) {
            Some(status) => status,
            None => {
                eprintln!(
                    "{test}: host {} missed the end of the run; stopping it",
                    l.host
                );
                l.terminate()
            }
        };
        exits.push((l.host, status));
    }
    let (b_log, c_log) = (drain(&b_lines), drain(&c_lines));
    assert!(
        root.join("A/report.json").is_file(),
        "{test}: no report (A exited {a_status}):\n{a_log}\nB:\n{b_log}\nC:\n{c_log}"
    );
    for (host, status) in exits {
        assert!(
            status.success(),
            "{test}: host {host} exited {status}\nB:\n{b_log}\nC:\n{c_log}"
        );
    }
    let report = run_report(&a.out);
    let summaries = [&b, &c]
        .iter()
        .map(|l| {
            let path = caging::hosts::host_summary_path(&l.out, l.host);
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
        })
        .collect();
    let bridges = [&a, &b, &c]
        .iter()
        .map(|l| {
            let path = caging::placement::bridge_stats_path(&l.out, l.host);
            let text = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            (l.host.to_string(), serde_json::from_str(&text).unwrap())
        })
        .collect();
    eprintln!(
        "{test}: outcome {:?} ({}), sim {:.1} s, truth→control (across hosts) p50 {:.0} µs p99 {:.0} µs",
        report.outcome,
        report.reason,
        report.sim_time_s,
        report.latency.truth_to_control_us.p50,
        report.latency.truth_to_control_us.p99
    );
    Finished {
        report,
        summaries,
        bridges,
    }
}

/// The team reached the goal, and every host cleaned up: every process reaped, nothing left in
/// any host's /dev/shm, nothing of the run ever in the machine's own /dev/shm.
fn assert_reached_the_goal_and_every_host_is_clean(f: &Finished) {
    assert_eq!(
        f.report.outcome,
        Outcome::GoalReached,
        "{}",
        f.report.reason
    );
    assert_eq!(f.report.exit_code, 0, "{}", f.report.reason);
    assert_clean_run(&f.report);
    for s in &f.summaries {
        assert!(
            s.failed.is_empty(),
            "host {}: {:?} failed",
            s.host,
            s.failed
        );
        assert!(
            s.leftover_shm.is_empty(),
            "host {}: {:?}",
            s.host,
            s.leftover_shm
        );
        for p in &s.processes {
            assert_ne!(p.exit, "unknown", "host {}: {} not reaped", s.host, p.name);
            assert!(!process_exists(i64::from(p.pid)), "{} still exists", p.name);
        }
    }
    for (host, bridge) in &f.bridges {
        for r in bridge["routes"].as_array().unwrap() {
            assert_eq!(r["refused"], 0, "host {host}: {r}");
            assert_eq!(r["rejected"], 0, "host {host}: {r}");
        }
    }
}

/// Sum of `field` over a bridge's routes in `direction`.
fn total(bridge: &serde_json::Value, direction: &str, field: &str) -> u64 {
    bridge["routes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["direction"] == direction)
        .map(|r| r[field].as_u64().unwrap())
        .sum()
}

fn reaches_the_goal(test: &str, scenario_file: &str, on_b: &str, on_c: &str) {
    let _group = one_group_at_a_time();
    let Some(net) = net_or_skip(test) else {
        return;
    };
    let f = run_on_three_hosts(&net, test, scenario_file, on_b, on_c, |_| {});
    assert_reached_the_goal_and_every_host_is_clean(&f);
    for host in ["A", "B", "C"] {
        let bridge = f.bridge(host);
        assert!(
            total(bridge, "out", "forwarded") > 0,
            "host {host}: {bridge}"
        );
        assert!(
            total(bridge, "in", "forwarded") > 0,
            "host {host}: {bridge}"
        );
        eprintln!(
            "{test}: host {host} bridge forwarded out {} in {}, dropped out {} in {}",
            total(bridge, "out", "forwarded"),
            total(bridge, "in", "forwarded"),
            total(bridge, "out", "queue_dropped"),
            total(bridge, "in", "queue_dropped")
        );
    }
}

#[test]
fn the_default_scenario_reaches_the_goal_with_its_agents_on_two_other_hosts() {
    reaches_the_goal("hosts-default", "default.toml", "robot-0..1", "robot-2");
}

#[test]
fn pentagon_5_reaches_the_goal_with_its_agents_on_two_other_hosts() {
    reaches_the_goal(
        "hosts-pentagon",
        "pentagon-5.toml",
        "robot-0..2",
        "robot-3..4",
    );
}

/// A progress line of host A: its simulated time and whether every robot is in `mode`.
fn progress(line: &str, mode: &str) -> Option<(f64, bool)> {
    let t = line.strip_prefix("caging: t=")?.trim_start();
    let t: f64 = t.split('s').next()?.trim().parse().ok()?;
    let modes: Vec<&str> = line
        .split_whitespace()
        .filter(|w| w.starts_with('r') && w.contains(':'))
        .collect();
    let all = !modes.is_empty() && modes.iter().all(|m| m.ends_with(&format!(":{mode}")));
    Some((t, all))
}

/// First stamp (ns) after `since` at which `robot`'s own status satisfies `what`.
fn first_change(
    bridge: &serde_json::Value,
    robot: u64,
    since: u64,
    what: impl Fn(&serde_json::Value) -> bool,
) -> Option<u64> {
    bridge["status_changes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["robot"] == robot && c["stamp_ns"].as_u64().unwrap() >= since)
        .find(|c| what(c))
        .map(|c| c["stamp_ns"].as_u64().unwrap())
}

#[test]
fn cutting_one_host_s_link_mid_transport_safe_stops_its_agents_and_the_rest_still_reach_the_goal() {
    let test = "hosts-link-cut";
    let _group = one_group_at_a_time();
    let Some(net) = net_or_skip(test) else {
        return;
    };
    // hexagon-6 cages with four: C holds two robots that are not ring neighbours.
    let mut cut_at: Option<(f64, u64)> = None;
    let mut restored: Option<u64> = None;
    let f = run_on_three_hosts(
        &net,
        test,
        "hexagon-6.toml",
        "robot-0,robot-2..3,robot-5",
        "robot-1,robot-4",
        |line| {
            let Some((t, transporting)) = progress(line, "GoToGoal") else {
                return;
            };
            match cut_at {
                None if transporting && t >= 6.0 => {
                    net.set_link("c", false);
                    cut_at = Some((t, monotonic_ns()));
                    eprintln!("{test}: cut host C's link at t={t:.1}s");
                }
                Some((t_cut, _)) if restored.is_none() && t >= t_cut + 5.0 => {
                    net.set_link("c", true);
                    restored = Some(monotonic_ns());
                    eprintln!("{test}: restored host C's link at t={t:.1}s");
                }
                _ => {}
            }
        },
    );
    let (_, cut_ns) = cut_at.expect("the team never transported, so the link was never cut");
    assert_reached_the_goal_and_every_host_is_clean(&f);
    assert_eq!(f.report.closure.soundness_violations, 0);
    let ms = |stamp: u64| (stamp - cut_ns) as f64 / 1e6;
    // C's agents lose the world (their estimates) and stop.
    let c = f.bridge("C");
    for robot in [1, 4] {
        let stopped = first_change(c, robot, cut_ns, |s| s["mode"] == SAFE_STOP)
            .unwrap_or_else(|| panic!("robot-{robot} on C never reached SafeStop: {c}"));
        eprintln!(
            "{test}: robot-{robot} (host C) SafeStop {:.1} ms after the cut",
            ms(stopped)
        );
    }
    // B's agents stop counting C's robots alive (heartbeats gone stale).
    let b = f.bridge("B");
    let c_bits = (1u64 << 1) | (1u64 << 4);
    for robot in [0, 2, 3, 5] {
        let detected = first_change(b, robot, cut_ns, |s| {
            s["alive_mask"].as_u64().unwrap() & c_bits == 0
        })
        .unwrap_or_else(|| panic!("robot-{robot} on B never saw C's robots go: {b}"));
        eprintln!(
            "{test}: robot-{robot} (host B) saw host C's robots lost {:.1} ms after the cut",
            ms(detected)
        );
    }
    // The link back: the bridges reconnect by themselves, and C's heartbeats reach B again.
    let restored_ns = restored.expect("the run ended before the link was restored");
    for robot in [0, 2, 3, 5] {
        let back = first_change(b, robot, restored_ns, |s| {
            s["alive_mask"].as_u64().unwrap() & c_bits == c_bits
        })
        .unwrap_or_else(|| {
            panic!(
                "robot-{robot} on B never saw C's robots again: the bridges did not reconnect: {b}"
            )
        });
        eprintln!(
            "{test}: robot-{robot} (host B) saw host C's robots again {:.1} ms after the link came back",
            (back - restored_ns) as f64 / 1e6
        );
    }
}
