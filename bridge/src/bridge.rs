//! The bridge of one host: the run's topics between this host's iceoryx2 namespace and Zenoh.
//!
//! Outbound, a thread takes every valid sample of the routes published on this host (the
//! iceoryx2 subscribers validate them), frames it ([`crate::layout`]) and hands it to a
//! bounded queue that a sender thread empties into Zenoh. Between sweeps it waits on the
//! iceoryx2 events that come with the samples and on the inbound side's nudges
//! ([`crate::wait`]), polling the event-less routes only while the run is busy. Inbound, Zenoh's callbacks check
//! each frame's layout, validate the sample like any subscriber, and hand it to a bounded queue
//! that a publisher thread empties into iceoryx2. A full queue drops the sample and counts it:
//! nothing here ever waits on the network on behalf of an agent (the agents only ever touch
//! their own shared memory, whose services drop their oldest sample when full).
//!
//! An agent triggered by its estimate (`agents.trigger = "estimate"`) waits on the event
//! `caging/wake/estimate-<i>`, which vision-stub raises on its own host only. So the bridge
//! raises it here, right after it has published a forwarded estimate: a remote agent runs on
//! the estimate's arrival as a local one does, not one period late.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use caging_runtime::clock::monotonic_ns;
use caging_runtime::lockstep::{Waker, estimate_participant};
use caging_runtime::ports::Sample;
use caging_runtime::{
    AgentStatus, Control, Estimate, IpcNode, Limits, MAX_ROBOTS, Publisher, Rejection,
    RunNamespace, StepAck, Subscriber, Topic, WorldState, create_node, shutdown,
};
use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use serde::Serialize;
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::Locality;

use crate::layout::{FrameError, HEADER_LEN, Layout, Wire, decode, encode};
use crate::wait::{Nudge, OutboundWait};

/// A route's name on the command line: `world_state`, `estimate/<i>`, `control/<i>`, `status`,
/// `deaths`.
pub fn parse_route(text: &str) -> Result<Topic, RouteError> {
    let bad = || RouteError::Unknown {
        route: text.to_string(),
    };
    let index = |s: &str| s.parse::<u32>().map_err(|_| bad());
    match text.split_once('/') {
        None if text == "world_state" => Ok(Topic::WorldState),
        None if text == "status" => Ok(Topic::Status),
        None if text == "deaths" => Ok(Topic::Deaths),
        Some(("estimate", i)) => Ok(Topic::Estimate(index(i)?)),
        Some(("control", i)) => Ok(Topic::Control(index(i)?)),
        _ => Err(bad()),
    }
}

/// The route's name on the command line and in Zenoh keys.
pub fn route_name(topic: Topic) -> String {
    match topic {
        Topic::WorldState => "world_state".to_string(),
        Topic::Estimate(i) => format!("estimate/{i}"),
        Topic::Control(i) => format!("control/{i}"),
        Topic::Status => "status".to_string(),
        Topic::Lockstep(stage) => format!("lockstep/{stage:?}").to_lowercase(),
        Topic::Deaths => "deaths".to_string(),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RouteError {
    #[error(
        "{route:?} is not a route: use world_state, estimate/<i>, control/<i>, status or \
         deaths (lockstep does not cross hosts)"
    )]
    Unknown { route: String },
    #[error("route {route} names robot {robot}, but the run has {robots} robots")]
    RobotOutOfRange {
        route: String,
        robot: u32,
        robots: usize,
    },
}

/// What one host's bridge carries.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The run's id: it names the run's Zenoh keys.
    pub run_id: String,
    /// The run id of this host's iceoryx2 namespace: the run's id, except where two "hosts"
    /// share one machine's shared memory (the bridge's own tests).
    pub local_run_id: String,
    /// This host's name (node names, logs).
    pub host: String,
    pub robots: usize,
    /// Published on this host, wanted elsewhere: iceoryx2 → Zenoh.
    pub outbound: Vec<Topic>,
    /// Published elsewhere, wanted here: Zenoh → iceoryx2.
    pub inbound: Vec<Topic>,
    /// The robots whose agents run on this host: only their statuses go out.
    pub local_robots: Vec<u32>,
    /// Zenoh endpoints to listen on and to connect to (`tcp/10.0.0.1:7447`).
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// How Zenoh sends ([`BRIDGE_TUNING`] unless told): every host of a run must use the same.
    pub tuning: Tuning,
    /// Samples each direction's queue holds before it drops.
    pub queue: usize,
    /// Pause of the outbound thread between sweeps of the routes that come with no event,
    /// while the run is busy ([`crate::wait`]).
    pub poll: Duration,
    /// Tell the other hosts the run is over when this bridge stops (the launcher's host).
    pub announce_end: bool,
    /// Stop when another host announces the end of the run.
    pub exit_on_end: bool,
}

impl BridgeConfig {
    pub fn check(&self) -> Result<(), RouteError> {
        for &topic in self.outbound.iter().chain(&self.inbound) {
            if let Topic::Estimate(i) | Topic::Control(i) = topic
                && i as usize >= self.robots
            {
                return Err(RouteError::RobotOutOfRange {
                    route: route_name(topic),
                    robot: i,
                    robots: self.robots,
                });
            }
            if let Topic::Lockstep(_) = topic {
                return Err(RouteError::Unknown {
                    route: route_name(topic),
                });
            }
        }
        Ok(())
    }

    fn key(&self, suffix: &str) -> String {
        format!("caging/{}/{suffix}", self.run_id)
    }
}

/// Counters of one route in one direction.
#[derive(Debug, Default)]
pub struct RouteCounters {
    /// Samples handed on (to Zenoh outbound, to iceoryx2 inbound).
    pub forwarded: AtomicU64,
    /// Dropped because the direction's queue was full.
    pub queue_dropped: AtomicU64,
    /// Inbound frames refused for their layout (another build of the samples).
    pub refused: AtomicU64,
    /// Inbound samples that failed validation.
    pub rejected: AtomicU64,
    /// Zenoh or iceoryx2 refused to take a sample.
    pub send_failed: AtomicU64,
    /// Inbound estimates after which the agent's wake-up was raised.
    pub woken: AtomicU64,
    /// Outbound samples this host published that failed validation here, so never left it.
    pub local_rejected: AtomicU64,
}

/// One route's counters as written at exit.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct RouteReport {
    pub route: String,
    pub direction: String,
    pub forwarded: u64,
    pub queue_dropped: u64,
    pub refused: u64,
    pub rejected: u64,
    pub send_failed: u64,
    /// Inbound estimates after which the local agent's wake-up event was raised.
    pub woken: u64,
    /// Outbound samples published on this host that failed validation (wrong robot count,
    /// say): they never crossed. Counted so a route that carries nothing says why.
    #[serde(default)]
    pub local_rejected: u64,
}

/// A local agent's status changed: its mode, or whom it counts alive.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq)]
pub struct StatusChange {
    pub robot: u32,
    /// The status's own stamp (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
    pub mode: u8,
    /// Bit i: the agent counts robot i alive (robots below 64).
    pub alive_mask: u64,
}

/// What the bridge writes at exit (`--stats-out`).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct BridgeReport {
    pub host: String,
    pub run_id: String,
    pub routes: Vec<RouteReport>,
    /// The first layout refusal, verbatim.
    pub first_refusal: Option<String>,
    /// Mode and alive-view changes of this host's agents, in order (at most
    /// [`MAX_STATUS_CHANGES`]).
    pub status_changes: Vec<StatusChange>,
    /// The run's end was announced by another host.
    pub end_announced: bool,
}

pub const MAX_STATUS_CHANGES: usize = 4096;

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Route(#[from] RouteError),
    #[error(transparent)]
    Namespace(#[from] caging_runtime::namespace::NamespaceError),
    #[error("Zenoh configuration {key} = {value}")]
    Config {
        key: String,
        value: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("{TUNING_VAR}={value:?} is not a tuning: use queued or lowlatency")]
    Tuning { value: String },
    #[error("cannot open the Zenoh session")]
    Session(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error("cannot declare Zenoh {what} on {key}")]
    Declare {
        what: &'static str,
        key: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("the bridge's {side} thread failed")]
    Thread {
        side: &'static str,
        #[source]
        source: anyhow::Error,
    },
}

/// How soon a peer first retries an endpoint that refused it, and the longest it then waits.
pub const CONNECT_RETRY_INIT_MS: u64 = 50;
pub const CONNECT_RETRY_MAX_MS: u64 = 500;

/// A Zenoh configuration for one peer: TCP only, no multicast scouting (the peers are named),
/// a short lease so a dead link is closed within a second.
///
/// Peers start in any order, and links die and come back: every `connect` endpoint is tried
/// in the background until it answers (`connect/timeout_ms = -1`, no exit on failure), first
/// after [`CONNECT_RETRY_INIT_MS`], then backing off to [`CONNECT_RETRY_MAX_MS`]; Zenoh
/// retries the same way once an open link closes. (A timeout of 0 would mean one attempt
/// only: a bridge started before its peer would never connect.)
pub fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, BridgeError> {
    zenoh_config_tuned(listen, connect, BRIDGE_TUNING)
}

/// How a Zenoh session's unicast transport sends. Both peers of a link must use the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Tuning {
    /// Zenoh's default: a transmission pipeline with QoS priorities and batches (an express
    /// sample closes its batch at once), emptied by the session's TX task.
    Queued,
    /// `transport/unicast/lowlatency`: each message written straight to the link by the
    /// thread that puts it, no pipeline, no QoS (Zenoh refuses QoS with it).
    Lowlatency,
}

impl Tuning {
    pub fn name(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Lowlatency => "lowlatency",
        }
    }
}

/// The tuning the bridges use. Low latency, from the figures (BENCHMARKS.md, "Crossing
/// hosts", both side by side): Control p50 50 against 71 µs, WorldState p99 198 against
/// 1058 µs, none dropped either way at 1 kHz. What it gives up is Zenoh's QoS priorities and
/// batching, which a run does not use: every key is express, congestion drops, and the
/// bridge's own bounded queues decide what is lost. The three-host test (link cut mid-run,
/// restored, the bridges reconnect) passes with either; `caging-bridge run --tuning queued`
/// or `CAGING_BRIDGE_TUNING=queued` brings back Zenoh's default.
pub const BRIDGE_TUNING: Tuning = Tuning::Lowlatency;

/// The environment variable that picks the tuning where `--tuning` is not given, so a launcher
/// that does not pass the flag (`caging run --hosts`) can still choose it for all its hosts.
pub const TUNING_VAR: &str = "CAGING_BRIDGE_TUNING";

/// [`BRIDGE_TUNING`], or the one [`TUNING_VAR`] names.
pub fn tuning_from_env() -> Result<Tuning, BridgeError> {
    use clap::ValueEnum;
    match std::env::var(TUNING_VAR) {
        Ok(value) => Tuning::from_str(&value, true).map_err(|_| BridgeError::Tuning { value }),
        Err(_) => Ok(BRIDGE_TUNING),
    }
}

/// [`zenoh_config`] with the given transport tuning.
pub fn zenoh_config_tuned(
    listen: &[String],
    connect: &[String],
    tuning: Tuning,
) -> Result<zenoh::Config, BridgeError> {
    let mut config = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".to_string());
    let entries = [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
        ("connect/timeout_ms", "-1".to_string()),
        ("connect/exit_on_failure", "false".to_string()),
        (
            "connect/retry",
            format!(
                "{{ period_init_ms: {CONNECT_RETRY_INIT_MS}, period_max_ms: \
                 {CONNECT_RETRY_MAX_MS}, period_increase_factor: 2.0 }}"
            ),
        ),
        ("scouting/multicast/enabled", "false".to_string()),
        ("transport/link/tx/lease", "1000".to_string()),
    ];
    let low = tuning == Tuning::Lowlatency;
    let tuned = [
        ("transport/unicast/lowlatency", low.to_string()),
        ("transport/unicast/qos/enabled", (!low).to_string()),
    ];
    for (key, value) in entries.into_iter().chain(tuned) {
        config
            .insert_json5(key, &value)
            .map_err(|source| BridgeError::Config {
                key: key.to_string(),
                value: value.clone(),
                source,
            })?;
    }
    Ok(config)
}

/// A sample on its way from Zenoh to iceoryx2.
enum Inbound {
    World(Box<WorldState>),
    Estimate(Box<Estimate>),
    Control(Control),
    Status(AgentStatus),
    Deaths(StepAck),
}

struct Shared {
    config: BridgeConfig,
    stop: AtomicBool,
    /// Per outbound route, then per inbound route.
    out_counters: Vec<RouteCounters>,
    in_counters: Vec<RouteCounters>,
    first_refusal: std::sync::Mutex<Option<String>>,
    end_announced: AtomicBool,
}

impl Shared {
    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || shutdown::termination_requested()
    }

    fn refuse(&self, route: usize, error: &FrameError) {
        self.in_counters[route]
            .refused
            .fetch_add(1, Ordering::Relaxed);
        let mut first = self
            .first_refusal
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if first.is_none() {
            tracing::error!("{error}");
            *first = Some(error.to_string());
        }
    }
}

/// Runs the bridge until termination is requested (SIGTERM, SIGINT, or another host's end of
/// run with `exit_on_end`); returns its counters.
pub fn run(config: BridgeConfig) -> Result<BridgeReport, BridgeError> {
    config.check()?;
    let namespace = RunNamespace::new(&config.local_run_id)?;
    let session = zenoh::open(zenoh_config_tuned(
        &config.listen,
        &config.connect,
        config.tuning,
    )?)
    .wait()
    .map_err(BridgeError::Session)?;
    let shared = Arc::new(Shared {
        out_counters: config
            .outbound
            .iter()
            .map(|_| RouteCounters::default())
            .collect(),
        in_counters: config
            .inbound
            .iter()
            .map(|_| RouteCounters::default())
            .collect(),
        config,
        stop: AtomicBool::new(false),
        first_refusal: std::sync::Mutex::new(None),
        end_announced: AtomicBool::new(false),
    });
    let config = &shared.config;
    let end_key = config.key("end");

    // Outbound: one Zenoh publisher per key (statuses: one per local robot).
    let mut keys: Vec<(usize, Option<u32>, String)> = Vec::new();
    for (route, &topic) in config.outbound.iter().enumerate() {
        if topic == Topic::Status {
            for &robot in &config.local_robots {
                keys.push((route, Some(robot), config.key(&format!("status/{robot}"))));
            }
        } else {
            keys.push((route, None, config.key(&route_name(topic))));
        }
    }
    let mut publishers = Vec::with_capacity(keys.len());
    for (_, _, key) in &keys {
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|source| BridgeError::Declare {
                what: "publisher",
                key: key.clone(),
                source,
            })?;
        publishers.push(publisher);
    }
    let key_of = move |route: usize, robot: Option<u32>| {
        keys.iter()
            .position(|(r, id, _)| *r == route && (robot.is_none() || *id == robot))
    };

    let (out_tx, out_rx) = bounded::<(usize, usize, Vec<u8>)>(config.queue);
    let (in_tx, in_rx) = bounded::<(usize, Inbound)>(config.queue);

    // Inbound: Zenoh callbacks check, validate and queue.
    let limits = Limits::for_robots(config.robots as u32);
    let mut subscribers = Vec::new();
    for (route, &topic) in config.inbound.iter().enumerate() {
        let key = match topic {
            Topic::Status => config.key("status/*"),
            _ => config.key(&route_name(topic)),
        };
        let shared_cb = Arc::clone(&shared);
        let tx = in_tx.clone();
        let expected = match topic {
            Topic::WorldState => Expected::of::<WorldState>(),
            Topic::Estimate(_) => Expected::of::<Estimate>(),
            Topic::Control(_) => Expected::of::<Control>(),
            Topic::Status => Expected::of::<AgentStatus>(),
            Topic::Deaths | Topic::Lockstep(_) => Expected::of::<StepAck>(),
        };
        let callback = move |sample: zenoh::sample::Sample| {
            let bytes = sample.payload().to_bytes();
            let (s, e) = (&shared_cb, &expected);
            let inbound = match topic {
                Topic::WorldState => take::<WorldState>(s, route, &bytes, e, &limits)
                    .map(|v| Inbound::World(Box::new(v))),
                Topic::Estimate(_) => take::<Estimate>(s, route, &bytes, e, &limits)
                    .map(|v| Inbound::Estimate(Box::new(v))),
                Topic::Control(_) => {
                    take::<Control>(s, route, &bytes, e, &limits).map(Inbound::Control)
                }
                Topic::Status => take::<AgentStatus>(s, route, &bytes, e, &limits)
                    .filter(|v| !s.config.local_robots.contains(&v.robot_id))
                    .map(Inbound::Status),
                Topic::Deaths => take::<StepAck>(s, route, &bytes, e, &limits).map(Inbound::Deaths),
                Topic::Lockstep(_) => None,
            };
            if let Some(inbound) = inbound {
                queue(&tx, (route, inbound), &shared_cb.in_counters[route]);
            }
        };
        let subscriber = session
            .declare_subscriber(key.clone())
            .allowed_origin(Locality::Remote)
            .callback(callback)
            .wait()
            .map_err(|source| BridgeError::Declare {
                what: "subscriber",
                key: key.clone(),
                source,
            })?;
        subscribers.push(subscriber);
    }
    drop(in_tx);
    let _end_subscriber = if config.exit_on_end {
        let shared_cb = Arc::clone(&shared);
        Some(
            session
                .declare_subscriber(end_key.clone())
                .allowed_origin(Locality::Remote)
                .callback(move |_| {
                    tracing::info!("another host ended the run");
                    shared_cb.end_announced.store(true, Ordering::Relaxed);
                    shutdown::request_termination();
                })
                .wait()
                .map_err(|source| BridgeError::Declare {
                    what: "subscriber",
                    key: end_key.clone(),
                    source,
                })?,
        )
    } else {
        None
    };

    let (nudged, nudge) = OutboundWait::channel().map_err(|e| BridgeError::Thread {
        side: "outbound",
        source: e.into(),
    })?;
    let poller = {
        let shared = Arc::clone(&shared);
        let namespace = namespace.clone();
        std::thread::Builder::new()
            .name("bridge-out".into())
            .spawn(move || poll_outbound(&shared, &namespace, out_tx, nudged, key_of))
            .map_err(|e| BridgeError::Thread {
                side: "outbound",
                source: e.into(),
            })?
    };
    let local_publisher = {
        let shared = Arc::clone(&shared);
        let namespace = namespace.clone();
        std::thread::Builder::new()
            .name("bridge-in".into())
            .spawn(move || publish_inbound(&shared, &namespace, in_rx, nudge))
            .map_err(|e| BridgeError::Thread {
                side: "inbound",
                source: e.into(),
            })?
    };
    tracing::info!(
        host = %config.host,
        tuning = config.tuning.name(),
        outbound = ?config.outbound.iter().map(|t| route_name(*t)).collect::<Vec<_>>(),
        inbound = ?config.inbound.iter().map(|t| route_name(*t)).collect::<Vec<_>>(),
        "bridge running"
    );

    // This thread sends to Zenoh until the poller hangs up.
    while let Ok((route, key, frame)) = out_rx.recv() {
        let counters = &shared.out_counters[route];
        match publishers[key].put(frame).wait() {
            Ok(()) => counters.forwarded.fetch_add(1, Ordering::Relaxed),
            Err(e) => {
                if counters.send_failed.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!("cannot put on {}: {e}", publishers[key].key_expr());
                }
                0
            }
        };
    }
    shared.stop.store(true, Ordering::Relaxed);
    let status_changes = join(poller, "outbound")?;
    join(local_publisher, "inbound")?;
    drop(subscribers);
    if config.announce_end {
        if let Err(e) = session.put(end_key, "end").wait() {
            tracing::warn!("cannot announce the end of the run: {e}");
        }
        // Let the announcement leave before the session closes.
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(publishers);
    if let Err(e) = session.close().wait() {
        tracing::warn!("closing the Zenoh session: {e}");
    }
    Ok(report(&shared, status_changes))
}

fn join<T>(
    handle: std::thread::JoinHandle<anyhow::Result<T>>,
    side: &'static str,
) -> Result<T, BridgeError> {
    match handle.join() {
        Ok(result) => result.map_err(|source| BridgeError::Thread { side, source }),
        Err(_) => Err(BridgeError::Thread {
            side,
            source: anyhow::anyhow!("panicked"),
        }),
    }
}

fn report(shared: &Shared, status_changes: Vec<StatusChange>) -> BridgeReport {
    let config = &shared.config;
    let entry = |topic: &Topic, direction: &str, c: &RouteCounters| RouteReport {
        route: route_name(*topic),
        direction: direction.to_string(),
        forwarded: c.forwarded.load(Ordering::Relaxed),
        queue_dropped: c.queue_dropped.load(Ordering::Relaxed),
        refused: c.refused.load(Ordering::Relaxed),
        rejected: c.rejected.load(Ordering::Relaxed),
        send_failed: c.send_failed.load(Ordering::Relaxed),
        woken: c.woken.load(Ordering::Relaxed),
        local_rejected: c.local_rejected.load(Ordering::Relaxed),
    };
    let routes = config
        .outbound
        .iter()
        .zip(&shared.out_counters)
        .map(|(t, c)| entry(t, "out", c))
        .chain(
            config
                .inbound
                .iter()
                .zip(&shared.in_counters)
                .map(|(t, c)| entry(t, "in", c)),
        )
        .collect();
    BridgeReport {
        host: config.host.clone(),
        run_id: config.run_id.clone(),
        routes,
        first_refusal: shared
            .first_refusal
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone(),
        status_changes,
        end_announced: shared.end_announced.load(Ordering::Relaxed),
    }
}

/// A layout with the header its frames start with, made once per route.
struct Expected {
    layout: Layout,
    header: [u8; HEADER_LEN],
}

impl Expected {
    fn of<T: Wire>() -> Self {
        let layout = T::layout();
        let header = layout.header();
        Self { layout, header }
    }
}

/// An inbound frame's sample, if its layout matches and it validates.
fn take<T: Wire>(
    shared: &Shared,
    route: usize,
    frame: &[u8],
    expected: &Expected,
    limits: &Limits,
) -> Option<T> {
    match decode::<T>(frame, &expected.layout, &expected.header) {
        Err(e) => {
            shared.refuse(route, &e);
            None
        }
        Ok(value) => match value.validate(limits) {
            Ok(()) => Some(value),
            Err(rejection) => {
                if shared.in_counters[route]
                    .rejected
                    .fetch_add(1, Ordering::Relaxed)
                    == 0
                {
                    tracing::warn!(
                        "rejected a sample from another host on {}: {rejection}",
                        route_name(shared.config.inbound[route])
                    );
                }
                None
            }
        },
    }
}

fn queue<T>(tx: &Sender<T>, item: T, counters: &RouteCounters) {
    match tx.try_send(item) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
            counters.queue_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A local subscriber of one outbound route.
enum LocalIn {
    World(Subscriber<WorldState>),
    Estimate(Subscriber<Estimate>),
    Control(Subscriber<Control>),
    Status(Subscriber<AgentStatus>),
    Deaths(Subscriber<StepAck>),
}

impl LocalIn {
    /// Samples its subscriber has dropped by validation so far, and the last reason.
    fn rejected(&self) -> (u64, Option<Rejection>) {
        match self {
            LocalIn::World(s) => (s.rejected(), s.last_rejection()),
            LocalIn::Estimate(s) => (s.rejected(), s.last_rejection()),
            LocalIn::Control(s) => (s.rejected(), s.last_rejection()),
            LocalIn::Status(s) => (s.rejected(), s.last_rejection()),
            LocalIn::Deaths(s) => (s.rejected(), s.last_rejection()),
        }
    }
}

fn subscribe(
    node: &IpcNode,
    namespace: &RunNamespace,
    topic: Topic,
    limits: Limits,
) -> anyhow::Result<LocalIn> {
    // The longest buffer the topic allows: the poller must not lose samples between sweeps.
    Ok(match topic {
        Topic::WorldState => LocalIn::World(Subscriber::create_recording(
            node, namespace, topic, limits,
        )?),
        Topic::Estimate(_) => LocalIn::Estimate(Subscriber::create_recording(
            node, namespace, topic, limits,
        )?),
        Topic::Control(_) => LocalIn::Control(Subscriber::create_recording(
            node, namespace, topic, limits,
        )?),
        Topic::Status => LocalIn::Status(Subscriber::create_recording(
            node, namespace, topic, limits,
        )?),
        Topic::Deaths => LocalIn::Deaths(Subscriber::create_recording(
            node, namespace, topic, limits,
        )?),
        Topic::Lockstep(_) => anyhow::bail!("lockstep does not cross hosts"),
    })
}

/// Sweeps the outbound routes' local subscribers until told to stop, waiting between sweeps
/// ([`OutboundWait`]); returns the local agents' status changes.
fn poll_outbound(
    shared: &Shared,
    namespace: &RunNamespace,
    tx: Sender<(usize, usize, Vec<u8>)>,
    nudged: std::os::unix::net::UnixDatagram,
    key_of: impl Fn(usize, Option<u32>) -> Option<usize>,
) -> anyhow::Result<Vec<StatusChange>> {
    let config = &shared.config;
    let limits = Limits::for_robots(config.robots as u32);
    let node = create_node(namespace, &format!("bridge-{}-out", config.host))?;
    let mut locals = config
        .outbound
        .iter()
        .map(|&t| subscribe(&node, namespace, t, limits))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let headers = [
        WorldState::layout().header(),
        Estimate::layout().header(),
        Control::layout().header(),
        AgentStatus::layout().header(),
        StepAck::layout().header(),
    ];
    let mut changes: Vec<StatusChange> = Vec::new();
    let mut last: Vec<Option<(u8, u64)>> = vec![None; config.robots];
    // Listening from before the first sweep: an event raised after it is never missed.
    let mut wait = OutboundWait::open(&node, namespace, &config.outbound, nudged, config.poll);
    while !shared.stopping() {
        let mut seen = 0usize;
        for (route, local) in locals.iter_mut().enumerate() {
            let counters = &shared.out_counters[route];
            let send = |frame: Vec<u8>, robot: Option<u32>| {
                if let Some(key) = key_of(route, robot) {
                    queue(&tx, (route, key, frame), counters);
                }
            };
            match local {
                LocalIn::World(s) => seen += s.for_each(|v| send(frame(v, &headers[0]), None))?,
                LocalIn::Estimate(s) => {
                    seen += s.for_each(|v| send(frame(v, &headers[1]), None))?
                }
                LocalIn::Control(s) => seen += s.for_each(|v| send(frame(v, &headers[2]), None))?,
                LocalIn::Status(s) => {
                    seen += s.for_each(|v| {
                        if !config.local_robots.contains(&v.robot_id) {
                            return; // a remote agent's status this bridge published here
                        }
                        note_change(&mut changes, &mut last, v);
                        send(frame(v, &headers[3]), Some(v.robot_id));
                    })?
                }
                LocalIn::Deaths(s) => seen += s.for_each(|v| send(frame(v, &headers[4]), None))?,
            }
            // A sample that fails validation here is lost to every host: say so once.
            let (rejected, why) = local.rejected();
            if counters.local_rejected.swap(rejected, Ordering::Relaxed) == 0
                && rejected > 0
                && let Some(why) = why
            {
                tracing::warn!(
                    "rejected a sample published on this host on {}, which no other host gets: \
                     {why}",
                    route_name(config.outbound[route])
                );
            }
        }
        let now = monotonic_ns();
        if seen == 0 {
            wait.wait(now)?;
        } else {
            wait.busy(now);
        }
    }
    Ok(changes)
}

fn frame<T: Wire>(value: &T, header: &[u8; HEADER_LEN]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + size_of::<T>());
    encode(value, header, &mut out);
    out
}

fn note_change(changes: &mut Vec<StatusChange>, last: &mut [Option<(u8, u64)>], s: &AgentStatus) {
    let alive_mask = s
        .alive_view
        .iter()
        .take(MAX_ROBOTS.min(64))
        .enumerate()
        .filter(|(_, a)| **a != 0)
        .fold(0u64, |m, (i, _)| m | (1 << i));
    let Some(slot) = last.get_mut(s.robot_id as usize) else {
        return;
    };
    let now = (s.mode, alive_mask);
    if *slot != Some(now) && changes.len() < MAX_STATUS_CHANGES {
        changes.push(StatusChange {
            robot: s.robot_id,
            stamp_ns: s.stamp_ns,
            mode: s.mode,
            alive_mask,
        });
    }
    *slot = Some(now);
}

/// A local publisher of one inbound route.
enum LocalOut {
    World(Publisher<WorldState>),
    Estimate(Publisher<Estimate>),
    Control(Publisher<Control>),
    Status(Publisher<AgentStatus>),
    Deaths(Publisher<StepAck>),
}

fn advertise(node: &IpcNode, namespace: &RunNamespace, topic: Topic) -> anyhow::Result<LocalOut> {
    Ok(match topic {
        Topic::WorldState => LocalOut::World(Publisher::create(node, namespace, topic)?),
        Topic::Estimate(_) => LocalOut::Estimate(Publisher::create(node, namespace, topic)?),
        Topic::Control(_) => LocalOut::Control(Publisher::create(node, namespace, topic)?),
        Topic::Status => LocalOut::Status(Publisher::create(node, namespace, topic)?),
        Topic::Deaths => LocalOut::Deaths(Publisher::create(node, namespace, topic)?),
        Topic::Lockstep(_) => anyhow::bail!("lockstep does not cross hosts"),
    })
}

/// Publishes the inbound queue into iceoryx2 until every Zenoh callback is gone or the bridge
/// stops.
fn publish_inbound(
    shared: &Shared,
    namespace: &RunNamespace,
    rx: Receiver<(usize, Inbound)>,
    nudge: Nudge,
) -> anyhow::Result<()> {
    let config = &shared.config;
    let node = create_node(namespace, &format!("bridge-{}-in", config.host))?;
    let locals = config
        .inbound
        .iter()
        .map(|&t| advertise(&node, namespace, t))
        .collect::<anyhow::Result<Vec<_>>>()?;
    // Per inbound route: the wake-up of the agent that waits for it (estimates only).
    let wakers = config
        .inbound
        .iter()
        .map(|&t| match t {
            Topic::Estimate(i) => {
                Waker::open(&node, namespace, &estimate_participant(i as usize)).map(Some)
            }
            _ => Ok(None),
        })
        .collect::<Result<Vec<_>, _>>()?;
    while !shared.stopping() {
        let (route, inbound) = match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(item) => item,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => continue,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        };
        let result = match (&locals[route], &inbound) {
            (LocalOut::World(p), Inbound::World(v)) => publish(p, v),
            (LocalOut::Estimate(p), Inbound::Estimate(v)) => publish(p, v),
            (LocalOut::Control(p), Inbound::Control(v)) => publish(p, v),
            (LocalOut::Status(p), Inbound::Status(v)) => publish(p, v),
            (LocalOut::Deaths(p), Inbound::Deaths(v)) => publish(p, v),
            _ => Err(anyhow::anyhow!("inbound sample on the wrong route")),
        };
        let counters = &shared.in_counters[route];
        match result {
            Ok(()) => {
                counters.forwarded.fetch_add(1, Ordering::Relaxed);
                // What comes in is what this host's processes answer: the outbound side
                // polls the answers' event-less routes from now.
                nudge.nudge();
                // Published first, then woken: the agent finds the estimate when it wakes.
                if let Some(waker) = &wakers[route]
                    && waker.wake()
                {
                    counters.woken.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e) => {
                if counters.send_failed.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!("{e:#}");
                }
            }
        }
    }
    Ok(())
}

fn publish<T: Sample>(publisher: &Publisher<T>, value: &T) -> anyhow::Result<()> {
    Ok(publisher.publish(value)?)
}

/// Nanoseconds on the run's clock (CLOCK_MONOTONIC), for the benchmarks' stamps.
pub fn now_ns() -> u64 {
    monotonic_ns()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_read_back_as_they_are_written() {
        for topic in [
            Topic::WorldState,
            Topic::Status,
            Topic::Deaths,
            Topic::Estimate(4),
            Topic::Control(0),
        ] {
            assert_eq!(parse_route(&route_name(topic)).unwrap(), topic);
        }
        for bad in ["", "control", "control/x", "lockstep/agents", "estimate/-1"] {
            assert!(parse_route(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_route_beyond_the_run_s_robots_is_refused() {
        let config = BridgeConfig {
            run_id: "r".into(),
            local_run_id: "r".into(),
            host: "A".into(),
            robots: 3,
            outbound: vec![Topic::Control(3)],
            inbound: vec![],
            local_robots: vec![],
            listen: vec![],
            connect: vec![],
            tuning: BRIDGE_TUNING,
            queue: 8,
            poll: Duration::from_micros(50),
            announce_end: false,
            exit_on_end: false,
        };
        let err = config.check().unwrap_err().to_string();
        assert!(
            err.contains("control/3") && err.contains("3 robots"),
            "{err}"
        );
    }

    #[test]
    fn a_status_change_is_noted_once_until_the_mode_or_view_changes() {
        let mut changes = Vec::new();
        let mut last = vec![None; 3];
        let mut s = AgentStatus::ZERO;
        s.robot_id = 1;
        s.alive_view[0] = 1;
        s.alive_view[2] = 1;
        note_change(&mut changes, &mut last, &s);
        note_change(&mut changes, &mut last, &s);
        s.alive_view[2] = 0;
        s.stamp_ns = 5;
        note_change(&mut changes, &mut last, &s);
        assert_eq!(changes.len(), 2);
        assert_eq!(changes[0].alive_mask, 0b101);
        assert_eq!(changes[1].alive_mask, 0b001);
        assert_eq!(changes[1].stamp_ns, 5);
        s.robot_id = 7; // beyond the run: ignored, no panic
        note_change(&mut changes, &mut last, &s);
        assert_eq!(changes.len(), 2);
    }
}
