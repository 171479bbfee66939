//! `caging bench --sections cross_host`: the run's topics across hosts (issue 17). The
//! measuring is done by `caging-bridge bench` (bridge/src/bench.rs), the one executable that
//! links Zenoh; `caging` must not, so this section runs it beside the launcher's own
//! executable and reads back the JSON it writes (`cross-host.json` in the bench folder).
//!
//! It needs root (two network namespaces joined by a veth pair) and the `caging-bridge`
//! executable beside `caging` (`cargo build --release --workspace`); without either it says
//! why and skips.

use std::path::Path;
use std::process::Command;

use anyhow::Context;

/// The goals of issue 17 this section checks.
const CONTROL_P50_GOAL_US: f64 = 100.0;
const WORLD_STATE_DROP_GOAL_PERCENT: f64 = 1.0;

/// Runs `caging-bridge bench` and prints its figures; returns why it skipped, if it did.
pub fn run(quick: bool, out: &Path) -> anyhow::Result<Option<String>> {
    let bridge = std::env::current_exe()?.with_file_name("caging-bridge");
    if !bridge.is_file() {
        return Ok(Some(skip(format!(
            "{} is missing (cargo build --release --workspace builds it)",
            bridge.display()
        ))));
    }
    if !is_root() {
        return Ok(Some(skip(
            "not root: the section makes two network namespaces".to_string(),
        )));
    }
    let json = out.join("cross-host.json");
    let mut command = Command::new(&bridge);
    command
        .arg("bench")
        .args(["--samples", if quick { "1000" } else { "5000" }])
        .args(["--rate-hz", "1000"])
        .arg("--json")
        .arg(&json)
        .arg("--work-dir")
        .arg(out.join("cross-host-runs"));
    // Each host of the sense → actuate runs mounts a /tmp of its own and binds the folders it
    // needs back over it (bridge/src/private_host.rs), so the bench folder may lie under /tmp.
    if quick {
        command.arg("--no-runs");
    }
    let status = command
        .status()
        .with_context(|| format!("cannot start {}", bridge.display()))?;
    anyhow::ensure!(status.success(), "caging-bridge bench exited {status}");
    let text = std::fs::read_to_string(&json)
        .with_context(|| format!("cannot read {}", json.display()))?;
    let results: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", json.display()))?;
    print(&results);
    Ok(None)
}

fn skip(why: String) -> String {
    eprintln!("bench: cross_host skipped: {why}");
    why
}

/// The effective user is root (the second field of `/proc/self/status`'s `Uid:` line).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Uid:"))
                .and_then(|ids| ids.split_whitespace().nth(1).map(|e| e == "0"))
        })
        .unwrap_or(false)
}

fn number(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or(f64::NAN)
}

fn print(results: &serde_json::Value) {
    let empty = Vec::new();
    let cases = results["cases"].as_array().unwrap_or(&empty);
    println!(
        "\n== crossing hosts: one-way latency (µs), {} ==",
        results["transport"].as_str().unwrap_or("?")
    );
    println!(
        "{:<21} {:<12} {:>6} {:>9} {:>9} {:>9} {:>9}",
        "transport", "sample", "bytes", "p50", "p99", "max", "dropped"
    );
    for c in cases {
        println!(
            "{:<21} {:<12} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>8.2}%",
            c["transport"].as_str().unwrap_or("?"),
            c["sample"].as_str().unwrap_or("?"),
            c["bytes"].as_u64().unwrap_or(0),
            number(c, "p50_us"),
            number(c, "p99_us"),
            number(c, "max_us"),
            number(c, "dropped_percent")
        );
    }
    let find = |transport: &str, sample: &str| {
        cases
            .iter()
            .find(|c| c["transport"] == transport && c["sample"] == sample)
    };
    // The Zenoh configuration the bridges use (older results name it "zenoh").
    let bridges = results["bridge_case"]
        .as_str()
        .filter(|s| !s.is_empty())
        .unwrap_or("zenoh");
    for sample in ["control", "world_state"] {
        let Some(local) = find("iceoryx2", sample) else {
            continue;
        };
        for c in cases.iter().filter(|c| {
            c["sample"] == sample && c["transport"] != "iceoryx2" && c["transport"].is_string()
        }) {
            println!(
                "{sample}: {} / iceoryx2 p50 {:.1}×",
                c["transport"].as_str().unwrap_or("?"),
                number(c, "p50_us") / number(local, "p50_us")
            );
        }
    }
    if let Some(c) = find(bridges, "control") {
        let p50 = number(c, "p50_us");
        println!(
            "goal: Control cross-host p50 ≤ {CONTROL_P50_GOAL_US} µs ({bridges}, the bridges' \
             Zenoh): {p50:.1} µs ({})",
            verdict(p50 <= CONTROL_P50_GOAL_US)
        );
    }
    if let Some(c) = find("bridged", "control") {
        println!(
            "Control through both bridges (iceoryx2 → bridge → Zenoh → bridge → iceoryx2): \
             p50 {:.1} µs",
            number(c, "p50_us")
        );
    }
    // The drop goal is the whole path's: both bridges' queues as well as Zenoh.
    for way in [bridges, "bridged"] {
        if let Some(w) = find(way, "world_state") {
            let dropped = number(w, "dropped_percent");
            println!(
                "goal: ≤ {WORLD_STATE_DROP_GOAL_PERCENT} % WorldState dropped at 1 kHz ({way}): \
                 {dropped:.2} %, p50 {:.1} µs, p99 {:.1} µs ({})",
                number(w, "p50_us"),
                number(w, "p99_us"),
                verdict(dropped <= WORLD_STATE_DROP_GOAL_PERCENT)
            );
        }
    }
    for c in cases.iter().filter(|c| c["transport"] == "bridged") {
        let cpu = &c["bridge_cpu"];
        let at = |key: &str, i: usize| cpu[key][i].as_f64().unwrap_or(f64::NAN);
        let pair = |key: &str| (at(key, 0), at(key, 1));
        if cpu.is_object() {
            let (idle_a, idle_b) = pair("idle_cpu_ms_per_s");
            let (busy_a, busy_b) = pair("crossing_cpu_ms_per_s");
            println!(
                "bridge CPU ({}, sending / receiving bridge): idle {idle_a:.1} / {idle_b:.1} ms/s \
                 over {:.0} s; while 1 kHz crosses {busy_a:.1} / {busy_b:.1} ms/s over {:.1} s",
                c["sample"].as_str().unwrap_or("?"),
                number(cpu, "idle_window_s"),
                number(cpu, "crossing_window_s")
            );
        }
    }
    for r in results["runs"].as_array().unwrap_or(&empty) {
        println!(
            "sense → actuate, {:<26} agents' pipeline p50 {:>8.1} µs p99 {:>8.1} µs; launcher \
             truth → Control p50 {:>8.1} µs p99 {:>8.1} µs ({})",
            r["placement"].as_str().unwrap_or("?"),
            number(r, "agent_pipeline_p50_us"),
            number(r, "agent_pipeline_p99_us"),
            number(r, "launcher_truth_to_control_p50_us"),
            number(r, "launcher_truth_to_control_p99_us"),
            r["outcome"].as_str().unwrap_or("?")
        );
        if let Some(cpu) = r["main_bridge_cpu_s_per_sim_s"].as_f64() {
            println!(
                "  the main host's bridge: {:.1} ms of CPU per simulated second",
                1e3 * cpu
            );
        }
    }
}

fn verdict(met: bool) -> &'static str {
    if met { "met" } else { "NOT met" }
}
