//! `caging-bridge bench`: one-way latency of Control and WorldState samples over Zenoh between
//! two network namespaces joined by a veth pair (TCP), side by side with local iceoryx2
//! between two processes. Both ends run on one machine, so they share CLOCK_MONOTONIC and the
//! one-way latency is read directly: receive time minus the stamp the sender wrote.
//!
//! Needs root (it makes two network namespaces and removes them at the end).

use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use caging_runtime::{
    Control, Limits, Publisher, RunNamespace, Subscriber, Topic, WorldState, create_node,
};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::bridge::{now_ns, zenoh_config};
use crate::layout::{Wire, decode, encode};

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
}

const WARMUP_S: f64 = 1.0;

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
        for transport in ["iceoryx2", "zenoh"] {
            let result = case(&exe, &pair, transport, sample, &args)?;
            println!(
                "{:<9} {:<12} {:>5} B  p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>9.1} µs  received {}/{} ({:.2} % dropped)",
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
    drop(pair);
    if let Some(path) = args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&results)?)?;
    }
    Ok(())
}

fn case(
    exe: &std::path::Path,
    pair: &VethPair,
    transport: &str,
    sample: &str,
    args: &BenchArgs,
) -> anyhow::Result<CaseResult> {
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
            .args([
                "--run-id",
                &format!("bench{}{}", std::process::id(), &sample[..1]),
            ])
            .args(endpoint)
            .stdout(Stdio::piped());
        c
    };
    let zenoh = transport == "zenoh";
    let [a, b] = &pair.names;
    let receiver = peer(
        "receive",
        zenoh.then_some(b.as_str()),
        &["--listen", "tcp/10.78.0.2:7448"],
    )
    .spawn()?;
    let mut sender = peer(
        "send",
        zenoh.then_some(a.as_str()),
        &["--connect", "tcp/10.78.0.2:7448"],
    )
    .spawn()?;
    let sent_ok = sender.wait()?.success();
    let output = receiver.wait_with_output()?;
    anyhow::ensure!(
        sent_ok && output.status.success(),
        "{transport} {sample}: a peer failed"
    );
    Ok(serde_json::from_slice(&output.stdout)?)
}

/// One end of one case.
pub fn peer(args: PeerArgs) -> anyhow::Result<()> {
    match (args.sample.as_str(), args.role.as_str()) {
        ("control", "send") => send::<Control>(&args, Topic::Control(0), |v, seq, now| {
            v.sequence = seq;
            v.publish_stamp_ns = now;
        }),
        ("world_state", "send") => send::<WorldState>(&args, Topic::WorldState, |v, seq, now| {
            v.tick = seq;
            v.truth_stamp_ns = now;
        }),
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
    stamp: impl Fn(&mut T, u64, u64),
) -> anyhow::Result<()> {
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let warmup = (WARMUP_S * args.rate_hz) as u64;
    let total = warmup + args.samples;
    let mut value = zero::<T>();
    let start = Instant::now();
    let pace = |i: u64| {
        let due = start + period.mul_f64(i as f64);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    };
    if args.transport == "zenoh" {
        let session = zenoh::open(zenoh_config(&args.listen, &args.connect)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let publisher = session
            .declare_publisher(key(&args.sample))
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let header = T::layout().header();
        let mut frame = Vec::new();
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
        for i in 0..total {
            pace(i);
            stamp(&mut value, i, now_ns());
            publisher.publish(&value)?;
        }
        for _ in 0..50 {
            std::thread::sleep(Duration::from_millis(10));
            stamp(&mut value, u64::MAX, now_ns());
            publisher.publish(&value)?;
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
        let session = zenoh::open(zenoh_config(&args.listen, &args.connect)?)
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
        let mut subscriber = Subscriber::<T>::create_recording(
            &node,
            &namespace,
            topic,
            Limits::for_robots(u32::from(topic != Topic::WorldState)),
        )?;
        while !done.load(std::sync::atomic::Ordering::Relaxed) && Instant::now() < deadline {
            match subscriber.next()? {
                Some(value) => note(&value, now_ns()),
                None => std::thread::yield_now(),
            }
        }
        drop(subscriber);
        drop(node);
        let _ = caging_runtime::liveliness::remove_run(&namespace);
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
    };
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}
