//! Cross-process one-way transport latency.
//!
//! Every case is a ping-pong: the bench (parent) stamps a ping with CLOCK_MONOTONIC and sends
//! it; the peer (a child process, this binary as `caging bench-peer`) takes its receive time
//! as soon as the whole payload is readable and sends it back in a small pong. One-way latency
//! is the peer's receive time minus the ping's stamp: CLOCK_MONOTONIC is system-wide, so the
//! two clocks are the same clock. Waiting for the pong before the next ping keeps queues empty,
//! so what is measured is the transport and the wake-up, not backlog.
//!
//! Fairness: at the sample sizes (WorldState, Control) both iceoryx2 variants write the ping in
//! place into the loaned shared-memory chunk (zero it, set the fields: ours through
//! `Publisher::publish_with`, raw through the same steps by hand) and the receiver reads it in
//! place. For the byte sweep the producer's data starts in its own memory for every transport:
//! iceoryx2 copies it once into the loan, sockets copy it into the kernel and out again.

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::net::UdpSocket;
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use caging_runtime::clock::monotonic_ns;
use caging_runtime::liveliness::remove_run;
use caging_runtime::{
    Control, IpcNode, Limits, MAX_ROBOTS, Pose2, Publisher, RunNamespace, Subscriber, Topic,
    Twist2, WorldState, ZeroValid, create_node,
};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::{ServiceName, ipc};
use serde::Serialize;

/// A pong that has not come back within this long counts as lost.
const PONG_TIMEOUT: Duration = Duration::from_secs(1);
/// The peer gives up when no ping arrives for this long (the bench died).
const PEER_IDLE: Duration = Duration::from_secs(20);
const STOP: u64 = u64::MAX;
/// Largest UDP payload on IPv4.
const UDP_MAX: usize = 65_507;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// This runtime's typed ports (`caging_runtime::{Publisher, Subscriber}`); the receiver
    /// reads in place and checks what it reads, as raw iceoryx2's reads the sequence number
    /// (WorldState: `Subscriber::next_view`, whose accessors check the fields they return;
    /// Control: `next_in_place`, which checks the sample's few fields up front).
    Ours,
    /// WorldState only: our ports with the receiver checking the whole sample in place before
    /// reading it (`Subscriber::next_in_place`): every robot slot's cache lines. Compare it
    /// with iceoryx2-read.
    OursWhole,
    /// Our ports with the copying receive the process loops use (`Subscriber::latest`: copy
    /// out of shared memory, then validate the copy).
    OursCopy,
    /// iceoryx2 used directly, with the same QoS.
    Iceoryx2,
    /// Raw iceoryx2 whose receiver also reads, in place and without checking them, the bytes
    /// our validation reads (WorldState: the header and the robots in use; Control: its id,
    /// drive and command). Between raw and ours: ours / this is the validation's own work,
    /// this / raw the cache lines it has to bring over.
    Iceoryx2Read,
    Uds,
    Udp,
    /// In-process crossbeam channel between two threads (the floor).
    Crossbeam,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Ours => "ours",
            Transport::OursWhole => "ours-whole",
            Transport::OursCopy => "ours-copy",
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Iceoryx2Read => "iceoryx2-read",
            Transport::Uds => "uds",
            Transport::Udp => "udp",
            Transport::Crossbeam => "crossbeam",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// The receiver spins on a non-blocking receive.
    Poll,
    /// The receiver sleeps until woken: iceoryx2 event service, blocking socket recv,
    /// blocking channel recv.
    Wait,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Poll => "poll",
            Mode::Wait => "wait",
        }
    }
}

/// What one ping carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Payload {
    /// A `WorldState` (the pose sample) as the typed sample.
    WorldState,
    /// A `Control` as the typed sample.
    Control,
    /// N opaque bytes (iceoryx2: a `[u8]` slice service).
    Bytes(usize),
}

impl Payload {
    fn parse(s: &str) -> anyhow::Result<Self> {
        Ok(match s {
            "world_state" => Payload::WorldState,
            "control" => Payload::Control,
            n => Payload::Bytes(n.parse().with_context(|| format!("bad payload {n:?}"))?),
        })
    }
    fn arg(self) -> String {
        match self {
            Payload::WorldState => "world_state".into(),
            Payload::Control => "control".into(),
            Payload::Bytes(n) => n.to_string(),
        }
    }
    fn bytes(self) -> usize {
        match self {
            Payload::WorldState => size_of::<WorldState>(),
            Payload::Control => size_of::<Control>(),
            Payload::Bytes(n) => n,
        }
    }
}

/// The hidden `caging bench-peer` subcommand: the echoing side of one case.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    #[arg(long, value_enum)]
    transport: Transport,
    #[arg(long, value_enum)]
    mode: Mode,
    /// `world_state`, `control` or a byte count.
    #[arg(long)]
    payload: String,
    /// iceoryx2 run id, UDS path or the bench's UDP port.
    #[arg(long)]
    endpoint: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct TransportResult {
    pub transport: String,
    pub mode: String,
    /// `world_state`, `control` or the byte count.
    pub payload: String,
    pub bytes: usize,
    pub samples: u64,
    pub lost: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
    /// Why the case was not measured (e.g. UDP above 64 KiB).
    pub skipped: Option<String>,
}

// ---------------------------------------------------------------------------------------------
// The two ends of a link.

/// The bench's end: sends pings, waits for pongs.
trait Pinger {
    fn ping(&mut self, seq: u64, stamp_ns: u64) -> anyhow::Result<()>;
    /// The peer's receive time for `seq`, or None when the pong did not come in time.
    fn pong(&mut self, seq: u64, timeout: Duration) -> anyhow::Result<Option<u64>>;
}

/// The peer's end: waits for a ping and answers it.
trait Echo {
    /// (seq, receive time) of the next ping, or None after `PEER_IDLE` without one.
    fn next_ping(&mut self) -> anyhow::Result<Option<(u64, u64)>>;
    fn pong(&mut self, seq: u64, recv_ns: u64) -> anyhow::Result<()>;
}

fn header(bytes: &[u8]) -> (u64, u64) {
    let seq = u64::from_ne_bytes(bytes[0..8].try_into().expect("8 bytes"));
    let stamp = u64::from_ne_bytes(bytes[8..16].try_into().expect("8 bytes"));
    (seq, stamp)
}

fn write_header(bytes: &mut [u8], seq: u64, stamp: u64) {
    bytes[0..8].copy_from_slice(&seq.to_ne_bytes());
    bytes[8..16].copy_from_slice(&stamp.to_ne_bytes());
}

/// Spins (poll) or sleeps (wait) on `try_once` until it yields or `timeout` passes.
fn spin_until<T>(
    timeout: Duration,
    mut try_once: impl FnMut() -> anyhow::Result<Option<T>>,
) -> anyhow::Result<Option<T>> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = try_once()? {
            return Ok(Some(v));
        }
        if Instant::now() >= deadline {
            return Ok(None);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// iceoryx2: our typed ports and raw iceoryx2.

fn service_name(name: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(name).map_err(|e| anyhow::anyhow!("bad service name {name:?}: {e:?}"))
}

/// The event pair that wakes a waiting side (mode wait); both variants use the same one.
struct Wake {
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    _services: [iceoryx2::service::port_factory::event::PortFactory<ipc::Service>; 2],
}

impl Wake {
    /// `notify_on` is the service this side notifies, `listen_on` the one it waits on.
    fn open(node: &IpcNode, notify_on: &str, listen_on: &str) -> anyhow::Result<Self> {
        let open = |name: &str| {
            node.service_builder(&service_name(name)?)
                .event()
                .max_notifiers(2)
                .max_listeners(2)
                .open_or_create()
                .map_err(|e| anyhow::anyhow!("event service {name}: {e:?}"))
        };
        let tx = open(notify_on)?;
        let rx = open(listen_on)?;
        let notifier = tx
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("notifier: {e:?}"))?;
        let listener = rx
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;
        Ok(Self {
            notifier,
            listener,
            _services: [tx, rx],
        })
    }

    fn notify(&self) -> anyhow::Result<()> {
        self.notifier
            .notify()
            .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        Ok(())
    }

    fn wait(&self, timeout: Duration) -> anyhow::Result<()> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(|e| anyhow::anyhow!("wait: {e:?}"))?;
        Ok(())
    }
}

/// Receives with `try_once`, spinning (poll) or sleeping on the wake event between tries.
fn iox_receive<T>(
    wake: Option<&Wake>,
    timeout: Duration,
    mut try_once: impl FnMut() -> anyhow::Result<Option<T>>,
) -> anyhow::Result<Option<T>> {
    match wake {
        None => spin_until(timeout, try_once),
        Some(wake) => {
            let deadline = Instant::now() + timeout;
            loop {
                if let Some(v) = try_once()? {
                    return Ok(Some(v));
                }
                let now = Instant::now();
                if now >= deadline {
                    return Ok(None);
                }
                wake.wait(deadline - now)?;
            }
        }
    }
}

/// The ping's fields, written into an already zeroed sample.
fn fill_world_state_ping(w: &mut WorldState, seq: u64, stamp: u64) {
    w.tick = seq;
    w.truth_stamp_ns = stamp;
    // Three robots so the sample passes validation like a real one.
    w.robot_count = 3;
}

fn fill_control_msg(c: &mut Control, seq: u64, stamp: u64) {
    c.sequence = seq;
    c.publish_stamp_ns = stamp;
}

fn control_msg(seq: u64, stamp: u64) -> Control {
    let mut c = Control::ZERO;
    fill_control_msg(&mut c, seq, stamp);
    c
}

/// Raw iceoryx2's in-place publish, the same steps as `Publisher::publish_with`: loan, zero,
/// write the fields, send.
fn write_in_place<T: ZeroValid>(
    publisher: &IoxPublisher<ipc::Service, T, ()>,
    fill: impl FnOnce(&mut T),
) -> anyhow::Result<()> {
    let mut sample = publisher.loan_uninit()?;
    // SAFETY: the loaned payload is valid for one T and ours until send; zero bytes are a
    // valid T (ZeroValid).
    let mut sample = unsafe {
        sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
        sample.assume_init()
    };
    fill(sample.payload_mut());
    sample.send()?;
    Ok(())
}

/// The typed ports of this runtime, as the processes use them. Pings are a WorldState (on
/// the WorldState topic) or a Control (on Control(0)); pongs are a Control on Control(1).
enum OursPing {
    World(Publisher<WorldState>),
    Control(Publisher<Control>),
}

enum OursSub {
    World(Subscriber<WorldState>),
    Control(Subscriber<Control>),
}

/// How the peer of our ports takes a ping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum OursReceive {
    /// In place, checking what it reads ([`Transport::Ours`]).
    Read,
    /// In place, the whole sample checked first ([`Transport::OursWhole`]).
    Whole,
    /// Copied out, the copy checked ([`Transport::OursCopy`]).
    Copy,
}

impl OursReceive {
    fn of(transport: Transport) -> Option<Self> {
        match transport {
            Transport::Ours => Some(Self::Read),
            Transport::OursWhole => Some(Self::Whole),
            Transport::OursCopy => Some(Self::Copy),
            _ => None,
        }
    }
}

struct OursEnd {
    _node: IpcNode,
    receive: OursReceive,
    ping_pub: Option<OursPing>,
    ping_sub: Option<OursSub>,
    pong_pub: Option<Publisher<Control>>,
    pong_sub: Option<Subscriber<Control>>,
    wake: Option<Wake>,
}

fn limits() -> Limits {
    Limits::for_robots(3)
}

impl OursEnd {
    fn open(
        ns: &RunNamespace,
        payload: Payload,
        mode: Mode,
        peer: bool,
        receive: OursReceive,
    ) -> anyhow::Result<Self> {
        let node = create_node(ns, if peer { "bench-peer" } else { "bench" })?;
        let ping_topic = match payload {
            Payload::WorldState => Topic::WorldState,
            _ => Topic::Control(0),
        };
        let pong_topic = Topic::Control(1);
        let mut end = OursEnd {
            receive,
            ping_pub: None,
            ping_sub: None,
            pong_pub: None,
            pong_sub: None,
            wake: None,
            _node: node,
        };
        let node = &end._node;
        if peer {
            end.ping_sub = Some(match payload {
                Payload::WorldState => {
                    OursSub::World(Subscriber::create(node, ns, ping_topic, limits())?)
                }
                _ => OursSub::Control(Subscriber::create(node, ns, ping_topic, limits())?),
            });
            end.pong_pub = Some(Publisher::create(node, ns, pong_topic)?);
        } else {
            end.ping_pub = Some(match payload {
                Payload::WorldState => OursPing::World(Publisher::create(node, ns, ping_topic)?),
                _ => OursPing::Control(Publisher::create(node, ns, ping_topic)?),
            });
            end.pong_sub = Some(Subscriber::create(node, ns, pong_topic, limits())?);
        }
        if mode == Mode::Wait {
            let (a, b) = ("bench/ping_evt", "bench/pong_evt");
            end.wake = Some(if peer {
                Wake::open(node, b, a)?
            } else {
                Wake::open(node, a, b)?
            });
        }
        Ok(end)
    }
}

impl Pinger for OursEnd {
    fn ping(&mut self, seq: u64, stamp_ns: u64) -> anyhow::Result<()> {
        // In place: the fields are written into the loan (`publish_with`), as raw iceoryx2's
        // ping writes them (`write_in_place`).
        match self.ping_pub.as_ref().expect("bench side") {
            OursPing::World(p) => p.publish_with(|w| fill_world_state_ping(w, seq, stamp_ns))?,
            OursPing::Control(p) => p.publish_with(|c| fill_control_msg(c, seq, stamp_ns))?,
        }
        if let Some(w) = &self.wake {
            w.notify()?;
        }
        Ok(())
    }

    fn pong(&mut self, seq: u64, timeout: Duration) -> anyhow::Result<Option<u64>> {
        let sub = self.pong_sub.as_mut().expect("bench side");
        iox_receive(self.wake.as_ref(), timeout, || {
            Ok(sub
                .latest()?
                .filter(|c| c.sequence == seq)
                .map(|c| c.publish_stamp_ns))
        })
    }
}

impl Echo for OursEnd {
    fn next_ping(&mut self) -> anyhow::Result<Option<(u64, u64)>> {
        let sub = self.ping_sub.as_mut().expect("peer side");
        let receive = self.receive;
        iox_receive(self.wake.as_ref(), PEER_IDLE, || {
            // The receive time is taken once the consumer holds the checked field, as raw
            // iceoryx2's is taken once it holds the sample: in place, while the view is held.
            Ok(match (&mut *sub, receive) {
                (OursSub::World(s), OursReceive::Read) => {
                    s.next_view()?.map(|w| (w.tick(), monotonic_ns()))
                }
                (OursSub::World(s), OursReceive::Whole) => {
                    s.next_in_place()?.map(|w| (w.tick, monotonic_ns()))
                }
                (OursSub::Control(s), OursReceive::Read | OursReceive::Whole) => {
                    s.next_in_place()?.map(|c| (c.sequence, monotonic_ns()))
                }
                (OursSub::World(s), OursReceive::Copy) => {
                    s.latest()?.map(|w| (w.tick, monotonic_ns()))
                }
                (OursSub::Control(s), OursReceive::Copy) => {
                    s.latest()?.map(|c| (c.sequence, monotonic_ns()))
                }
            })
        })
    }

    fn pong(&mut self, seq: u64, recv_ns: u64) -> anyhow::Result<()> {
        self.pong_pub
            .as_ref()
            .expect("peer side")
            .publish(&control_msg(seq, recv_ns))?;
        if let Some(w) = &self.wake {
            w.notify()?;
        }
        Ok(())
    }
}

fn pose_bits(p: &Pose2) -> u64 {
    p.x.to_bits() ^ p.y.to_bits() ^ p.theta.to_bits()
}

fn twist_bits(t: &Twist2) -> u64 {
    t.vx.to_bits() ^ t.vy.to_bits() ^ t.omega.to_bits()
}

/// Every field `WorldState`'s validation reads, folded without checking any: the same loads
/// (the same cache lines of the sample), none of the comparisons.
fn read_world_state_checked_bytes(w: &WorldState) -> u64 {
    let n = (w.robot_count as usize).min(MAX_ROBOTS);
    let mut acc = u64::from(w.robot_count)
        ^ pose_bits(&w.object_pose)
        ^ twist_bits(&w.object_twist)
        ^ u64::from(w.object_at_goal);
    for r in &w.robots[..n] {
        acc ^= pose_bits(&r.pose) ^ twist_bits(&r.twist) ^ u64::from(r.alive | r.present);
    }
    acc
}

/// Every field `Control`'s validation reads, folded without checking any.
fn read_control_checked_bytes(c: &Control) -> u64 {
    u64::from(c.robot_id) ^ u64::from(c.drive) ^ twist_bits(&c.command)
}

/// Opens a pub-sub service with the QoS our ports give the WorldState topic (buffer 4, safe
/// overflow, no history; see caging_runtime::ports::qos), so raw and ours differ only by the
/// wrapper. A macro because the payload is a sized type or the `[u8]` slice.
macro_rules! raw_service {
    ($node:expr, $ty:ty, $name:expr) => {
        $node
            .service_builder(&service_name($name)?)
            .publish_subscribe::<$ty>()
            .max_publishers(2)
            .max_subscribers(8)
            .max_nodes(16)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("service {}: {e:?}", $name))
    };
}

/// Raw iceoryx2 ping ports: typed (WorldState / Control) at the sample sizes, `[u8]` slices
/// for the sweep.
enum RawPingPub {
    World(IoxPublisher<ipc::Service, WorldState, ()>),
    Control(IoxPublisher<ipc::Service, Control, ()>),
    Bytes(IoxPublisher<ipc::Service, [u8], ()>, Vec<u8>),
}

enum RawPingSub {
    World(IoxSubscriber<ipc::Service, WorldState, ()>),
    Control(IoxSubscriber<ipc::Service, Control, ()>),
    Bytes(IoxSubscriber<ipc::Service, [u8], ()>),
}

struct RawEnd {
    _node: IpcNode,
    /// The peer reads what our validation reads ([`Transport::Iceoryx2Read`]).
    read: bool,
    ping_pub: Option<RawPingPub>,
    ping_sub: Option<RawPingSub>,
    pong_pub: Option<IoxPublisher<ipc::Service, Control, ()>>,
    pong_sub: Option<IoxSubscriber<ipc::Service, Control, ()>>,
    wake: Option<Wake>,
    // Services outlive their ports.
    _keep: Vec<Box<dyn std::any::Any>>,
}

fn port_err(what: &str) -> impl FnOnce(String) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("cannot create the {what}: {e}")
}

impl RawEnd {
    fn open(
        ns: &RunNamespace,
        payload: Payload,
        mode: Mode,
        peer: bool,
        read: bool,
    ) -> anyhow::Result<Self> {
        let node = create_node(ns, if peer { "bench-peer" } else { "bench" })?;
        let mut keep: Vec<Box<dyn std::any::Any>> = Vec::new();
        let (mut ping_pub, mut ping_sub) = (None, None);
        match payload {
            Payload::WorldState => {
                let s = raw_service!(node, WorldState, "bench/ping")?;
                if peer {
                    ping_sub = Some(RawPingSub::World(
                        s.subscriber_builder()
                            .create()
                            .map_err(|e| port_err("subscriber")(format!("{e:?}")))?,
                    ));
                } else {
                    ping_pub = Some(RawPingPub::World(
                        s.publisher_builder()
                            .create()
                            .map_err(|e| port_err("publisher")(format!("{e:?}")))?,
                    ));
                }
                keep.push(Box::new(s));
            }
            Payload::Control => {
                let s = raw_service!(node, Control, "bench/ping")?;
                if peer {
                    ping_sub = Some(RawPingSub::Control(
                        s.subscriber_builder()
                            .create()
                            .map_err(|e| port_err("subscriber")(format!("{e:?}")))?,
                    ));
                } else {
                    ping_pub = Some(RawPingPub::Control(
                        s.publisher_builder()
                            .create()
                            .map_err(|e| port_err("publisher")(format!("{e:?}")))?,
                    ));
                }
                keep.push(Box::new(s));
            }
            Payload::Bytes(n) => {
                let s = raw_service!(node, [u8], "bench/ping")?;
                if peer {
                    ping_sub = Some(RawPingSub::Bytes(
                        s.subscriber_builder()
                            .create()
                            .map_err(|e| port_err("subscriber")(format!("{e:?}")))?,
                    ));
                } else {
                    ping_pub = Some(RawPingPub::Bytes(
                        s.publisher_builder()
                            .initial_max_slice_len(n)
                            .create()
                            .map_err(|e| port_err("publisher")(format!("{e:?}")))?,
                        vec![0xA5; n],
                    ));
                }
                keep.push(Box::new(s));
            }
        }
        let pong = raw_service!(node, Control, "bench/pong")?;
        let (mut pong_pub, mut pong_sub) = (None, None);
        if peer {
            pong_pub = Some(
                pong.publisher_builder()
                    .create()
                    .map_err(|e| port_err("publisher")(format!("{e:?}")))?,
            );
        } else {
            pong_sub = Some(
                pong.subscriber_builder()
                    .create()
                    .map_err(|e| port_err("subscriber")(format!("{e:?}")))?,
            );
        }
        keep.push(Box::new(pong));
        let wake = if mode == Mode::Wait {
            let (a, b) = ("bench/ping_evt", "bench/pong_evt");
            Some(if peer {
                Wake::open(&node, b, a)?
            } else {
                Wake::open(&node, a, b)?
            })
        } else {
            None
        };
        Ok(Self {
            _node: node,
            read,
            ping_pub,
            ping_sub,
            pong_pub,
            pong_sub,
            wake,
            _keep: keep,
        })
    }
}

impl Pinger for RawEnd {
    fn ping(&mut self, seq: u64, stamp_ns: u64) -> anyhow::Result<()> {
        match self.ping_pub.as_mut().expect("bench side") {
            RawPingPub::World(p) => {
                write_in_place(p, |w| fill_world_state_ping(w, seq, stamp_ns))?;
            }
            RawPingPub::Control(p) => {
                write_in_place(p, |c| fill_control_msg(c, seq, stamp_ns))?;
            }
            RawPingPub::Bytes(p, data) => {
                write_header(data, seq, stamp_ns);
                p.loan_slice_uninit(data.len())?
                    .write_from_slice(data)
                    .send()?;
            }
        }
        if let Some(w) = &self.wake {
            w.notify()?;
        }
        Ok(())
    }

    fn pong(&mut self, seq: u64, timeout: Duration) -> anyhow::Result<Option<u64>> {
        let sub = self.pong_sub.as_ref().expect("bench side");
        iox_receive(self.wake.as_ref(), timeout, || {
            let mut found = None;
            while let Some(s) = sub.receive()? {
                if s.sequence == seq {
                    found = Some(s.publish_stamp_ns);
                }
            }
            Ok(found)
        })
    }
}

impl Echo for RawEnd {
    fn next_ping(&mut self) -> anyhow::Result<Option<(u64, u64)>> {
        let sub = self.ping_sub.as_ref().expect("peer side");
        let read = self.read;
        iox_receive(self.wake.as_ref(), PEER_IDLE, || {
            // The payload is readable in place the moment receive() returns: zero copy.
            Ok(match sub {
                RawPingSub::World(s) => s.receive()?.map(|w| {
                    if read {
                        std::hint::black_box(read_world_state_checked_bytes(&w));
                    }
                    (w.tick, monotonic_ns())
                }),
                RawPingSub::Control(s) => s.receive()?.map(|c| {
                    if read {
                        std::hint::black_box(read_control_checked_bytes(&c));
                    }
                    (c.sequence, monotonic_ns())
                }),
                RawPingSub::Bytes(s) => s.receive()?.map(|b| {
                    let t = monotonic_ns();
                    (header(b.payload()).0, t)
                }),
            })
        })
    }

    fn pong(&mut self, seq: u64, recv_ns: u64) -> anyhow::Result<()> {
        self.pong_pub
            .as_ref()
            .expect("peer side")
            .loan_uninit()?
            .write_payload(control_msg(seq, recv_ns))
            .send()?;
        if let Some(w) = &self.wake {
            w.notify()?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Sockets.

/// Reads exactly `buf.len()` bytes from a (possibly non-blocking) stream; spins on WouldBlock.
fn read_full(s: &mut UnixStream, buf: &mut [u8], deadline: Instant) -> anyhow::Result<bool> {
    let mut got = 0;
    while got < buf.len() {
        match s.read(&mut buf[got..]) {
            Ok(0) => bail!("the other side closed the socket"),
            Ok(k) => got += k,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if Instant::now() >= deadline {
                    if got == 0 {
                        return Ok(false);
                    }
                    bail!("timed out in the middle of a message");
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e).context("uds read"),
        }
    }
    Ok(true)
}

fn write_full(s: &mut UnixStream, buf: &[u8]) -> anyhow::Result<()> {
    let mut sent = 0;
    while sent < buf.len() {
        match s.write(&buf[sent..]) {
            Ok(k) => sent += k,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {}
            Err(e) => return Err(e).context("uds write"),
        }
    }
    Ok(())
}

struct UdsEnd {
    stream: UnixStream,
    buf: Vec<u8>,
    pong: [u8; 16],
}

impl UdsEnd {
    fn new(stream: UnixStream, bytes: usize, mode: Mode) -> anyhow::Result<Self> {
        match mode {
            Mode::Poll => stream.set_nonblocking(true)?,
            Mode::Wait => stream.set_read_timeout(Some(PONG_TIMEOUT))?,
        }
        Ok(Self {
            stream,
            buf: vec![0xA5; bytes],
            pong: [0; 16],
        })
    }
}

impl Pinger for UdsEnd {
    fn ping(&mut self, seq: u64, stamp_ns: u64) -> anyhow::Result<()> {
        write_header(&mut self.buf, seq, stamp_ns);
        write_full(&mut self.stream, &self.buf)
    }
    fn pong(&mut self, seq: u64, timeout: Duration) -> anyhow::Result<Option<u64>> {
        let deadline = Instant::now() + timeout;
        loop {
            if !read_full(&mut self.stream, &mut self.pong, deadline)? {
                return Ok(None);
            }
            let (s, t) = header(&self.pong);
            if s == seq {
                return Ok(Some(t));
            }
        }
    }
}

impl Echo for UdsEnd {
    fn next_ping(&mut self) -> anyhow::Result<Option<(u64, u64)>> {
        let deadline = Instant::now() + PEER_IDLE;
        if !read_full(&mut self.stream, &mut self.buf, deadline)? {
            return Ok(None);
        }
        let t = monotonic_ns();
        Ok(Some((header(&self.buf).0, t)))
    }
    fn pong(&mut self, seq: u64, recv_ns: u64) -> anyhow::Result<()> {
        write_header(&mut self.pong, seq, recv_ns);
        let pong = self.pong;
        write_full(&mut self.stream, &pong)
    }
}

struct UdpEnd {
    socket: UdpSocket,
    buf: Vec<u8>,
    mode: Mode,
}

impl UdpEnd {
    fn new(socket: UdpSocket, bytes: usize, mode: Mode) -> anyhow::Result<Self> {
        match mode {
            Mode::Poll => socket.set_nonblocking(true)?,
            Mode::Wait => socket.set_read_timeout(Some(PONG_TIMEOUT))?,
        }
        Ok(Self {
            socket,
            buf: vec![0xA5; bytes.max(16)],
            mode,
        })
    }

    /// One datagram into `buf`; None on timeout.
    fn recv(&mut self, timeout: Duration) -> anyhow::Result<Option<usize>> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.socket.recv(&mut self.buf) {
                Ok(k) => return Ok(Some(k)),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    if Instant::now() >= deadline {
                        return Ok(None);
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e).context("udp recv"),
            }
            if self.mode == Mode::Wait && Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

impl Pinger for UdpEnd {
    fn ping(&mut self, seq: u64, stamp_ns: u64) -> anyhow::Result<()> {
        write_header(&mut self.buf, seq, stamp_ns);
        self.socket.send(&self.buf).context("udp send")?;
        Ok(())
    }
    fn pong(&mut self, seq: u64, timeout: Duration) -> anyhow::Result<Option<u64>> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.recv(left)? {
                None => return Ok(None),
                Some(k) if k >= 16 => {
                    let (s, t) = header(&self.buf);
                    if s == seq {
                        return Ok(Some(t));
                    }
                }
                Some(_) => {}
            }
        }
    }
}

impl Echo for UdpEnd {
    fn next_ping(&mut self) -> anyhow::Result<Option<(u64, u64)>> {
        let deadline = Instant::now() + PEER_IDLE;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Some(k) = self.recv(left)? {
                let t = monotonic_ns();
                if k >= 16 {
                    return Ok(Some((header(&self.buf).0, t)));
                }
            }
        }
    }
    fn pong(&mut self, seq: u64, recv_ns: u64) -> anyhow::Result<()> {
        let mut pong = [0u8; 16];
        write_header(&mut pong, seq, recv_ns);
        self.socket.send(&pong).context("udp send")?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// The peer process.

fn serve(echo: &mut dyn Echo) -> anyhow::Result<()> {
    while let Some((seq, t)) = echo.next_ping()? {
        if seq == STOP {
            return Ok(());
        }
        echo.pong(seq, t)?;
    }
    bail!("no ping for {PEER_IDLE:?}: the bench is gone")
}

fn ready(extra: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "ready {extra}")?;
    out.flush()?;
    Ok(())
}

/// `caging bench-peer`: opens the peer end of one case, says `ready`, echoes until told to stop.
pub fn peer_main(args: PeerArgs) -> std::process::ExitCode {
    match peer(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("caging bench-peer: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn peer(args: &PeerArgs) -> anyhow::Result<()> {
    let payload = Payload::parse(&args.payload)?;
    match args.transport {
        Transport::Ours | Transport::OursWhole | Transport::OursCopy => {
            let ns = RunNamespace::new(&args.endpoint)?;
            let receive = OursReceive::of(args.transport).expect("one of ours");
            let mut end = OursEnd::open(&ns, payload, args.mode, true, receive)?;
            ready("")?;
            serve(&mut end)
        }
        Transport::Iceoryx2 | Transport::Iceoryx2Read => {
            let ns = RunNamespace::new(&args.endpoint)?;
            let read = args.transport == Transport::Iceoryx2Read;
            let mut end = RawEnd::open(&ns, payload, args.mode, true, read)?;
            ready("")?;
            serve(&mut end)
        }
        Transport::Uds => {
            let stream = UnixStream::connect(&args.endpoint)
                .with_context(|| format!("cannot connect to {}", args.endpoint))?;
            let mut end = UdsEnd::new(stream, payload.bytes(), args.mode)?;
            ready("")?;
            serve(&mut end)
        }
        Transport::Udp => {
            let socket = UdpSocket::bind("127.0.0.1:0").context("udp bind")?;
            socket
                .connect(format!("127.0.0.1:{}", args.endpoint))
                .context("udp connect")?;
            let port = socket.local_addr()?.port();
            let mut end = UdpEnd::new(socket, payload.bytes(), args.mode)?;
            ready(&port.to_string())?;
            serve(&mut end)
        }
        Transport::Crossbeam => bail!("crossbeam runs in-process"),
    }
}

/// A running peer; killed and reaped when dropped, so an error never leaves one behind.
struct Peer {
    child: Child,
    ready_extra: String,
}

impl Peer {
    fn spawn(
        transport: Transport,
        mode: Mode,
        payload: Payload,
        endpoint: &str,
    ) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("cannot find the launcher's own executable")?;
        let mut child = Command::new(exe)
            .args(["bench-peer", "--transport", transport.name(), "--mode"])
            .arg(mode.name())
            .args(["--payload", &payload.arg(), "--endpoint", endpoint])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .context("cannot start the bench peer")?;
        let stdout = child.stdout.take().expect("piped");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .context("reading the peer's ready line")?;
        let Some(extra) = line.trim().strip_prefix("ready") else {
            let _ = child.kill();
            let _ = child.wait();
            bail!("the bench peer failed to start (said {line:?})");
        };
        Ok(Self {
            ready_extra: extra.trim().to_string(),
            child,
        })
    }

    /// Waits for the peer to exit after the stop ping; kills it if it does not.
    fn finish(mut self) -> anyhow::Result<()> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(status) = self.child.try_wait()? {
                if !status.success() {
                    bail!("the bench peer exited with {status}");
                }
                return Ok(());
            }
            if Instant::now() >= deadline {
                bail!("the bench peer did not stop");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

// ---------------------------------------------------------------------------------------------
// The bench side.

struct Measured {
    hist: Histogram<u64>,
    lost: u64,
}

fn measure(p: &mut dyn Pinger, samples: u64) -> anyhow::Result<Measured> {
    // Warm-up: page faults, connection setup, caches; also waits out a peer whose subscriber
    // is not yet connected (a lost first ping just times out).
    let warmup = (samples / 10).clamp(10, 1_000);
    let mut hist = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    let mut lost = 0;
    for seq in 0..warmup + samples {
        let t0 = monotonic_ns();
        p.ping(seq, t0)?;
        match p.pong(seq, PONG_TIMEOUT)? {
            Some(t1) if seq >= warmup => hist.saturating_record(t1.saturating_sub(t0).max(1)),
            Some(_) => {}
            None if seq >= warmup => lost += 1,
            None => {}
        }
        if caging_runtime::shutdown::termination_requested() {
            bail!("stopped by a signal");
        }
    }
    p.ping(STOP, 0)?;
    Ok(Measured { hist, lost })
}

fn result(
    transport: Transport,
    mode: Mode,
    payload: Payload,
    m: Option<Measured>,
    skipped: Option<String>,
) -> TransportResult {
    let us = |ns: u64| ns as f64 / 1e3;
    let (samples, lost, p50, p99, p999, max, mean) = match &m {
        Some(m) => (
            m.hist.len(),
            m.lost,
            us(m.hist.value_at_quantile(0.5)),
            us(m.hist.value_at_quantile(0.99)),
            us(m.hist.value_at_quantile(0.999)),
            us(m.hist.max()),
            m.hist.mean() / 1e3,
        ),
        None => (0, 0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };
    TransportResult {
        transport: transport.name().into(),
        mode: mode.name().into(),
        payload: payload.arg(),
        bytes: payload.bytes(),
        samples,
        lost,
        p50_us: p50,
        p99_us: p99,
        p999_us: p999,
        max_us: max,
        mean_us: mean,
        skipped,
    }
}

fn run_iox(
    transport: Transport,
    mode: Mode,
    payload: Payload,
    samples: u64,
) -> anyhow::Result<Measured> {
    let ns = RunNamespace::new(&RunNamespace::generate_run_id())?;
    let outcome = (|| {
        // The bench side of iceoryx2-read is raw iceoryx2's: only the peer reads more.
        let mut end: Box<dyn Pinger> = match OursReceive::of(transport) {
            Some(receive) => Box::new(OursEnd::open(&ns, payload, mode, false, receive)?),
            None => Box::new(RawEnd::open(&ns, payload, mode, false, false)?),
        };
        let peer = Peer::spawn(transport, mode, payload, ns.run_id())?;
        let m = measure(end.as_mut(), samples)?;
        peer.finish()?;
        Ok(m)
    })();
    // Every port is closed and the peer reaped by now: nothing of the case may stay in
    // /dev/shm.
    remove_run(&ns).context("cleaning the bench's iceoryx2 resources")?;
    outcome
}

fn run_uds(mode: Mode, payload: Payload, samples: u64) -> anyhow::Result<Measured> {
    let path = std::env::temp_dir().join(format!(
        "caging-bench-{}.sock",
        RunNamespace::generate_run_id()
    ));
    let listener = UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
    let outcome = (|| {
        let peer = Peer::spawn(
            Transport::Uds,
            mode,
            payload,
            path.to_str().context("temp path is not UTF-8")?,
        )?;
        // The peer connected before saying ready, so accept does not block.
        let (stream, _) = listener.accept().context("uds accept")?;
        let mut end = UdsEnd::new(stream, payload.bytes(), mode)?;
        let m = measure(&mut end, samples)?;
        peer.finish()?;
        Ok(m)
    })();
    let _ = std::fs::remove_file(&path);
    outcome
}

fn run_udp(mode: Mode, payload: Payload, samples: u64) -> anyhow::Result<Measured> {
    let socket = UdpSocket::bind("127.0.0.1:0").context("udp bind")?;
    let port = socket.local_addr()?.port();
    let peer = Peer::spawn(Transport::Udp, mode, payload, &port.to_string())?;
    socket
        .connect(format!("127.0.0.1:{}", peer.ready_extra))
        .context("udp connect")?;
    let mut end = UdpEnd::new(socket, payload.bytes(), mode)?;
    let m = measure(&mut end, samples)?;
    peer.finish()?;
    Ok(m)
}

/// The floor: two threads and a channel pair. The buffer travels by pointer and comes back
/// with the pong, but the producer still copies its data into it once, as with iceoryx2.
fn run_crossbeam(mode: Mode, payload: Payload, samples: u64) -> anyhow::Result<Measured> {
    type Msg = (u64, u64, Box<[u8]>);
    let (ping_tx, ping_rx) = crossbeam_channel::bounded::<Msg>(1);
    let (pong_tx, pong_rx) = crossbeam_channel::bounded::<Msg>(1);
    let echo = std::thread::spawn(move || {
        loop {
            let got = match mode {
                Mode::Poll => loop {
                    match ping_rx.try_recv() {
                        Ok(m) => break Some(m),
                        Err(crossbeam_channel::TryRecvError::Empty) => {}
                        Err(_) => break None,
                    }
                },
                Mode::Wait => ping_rx.recv().ok(),
            };
            let t = monotonic_ns();
            let Some((seq, _, buf)) = got else { return };
            if seq == STOP || pong_tx.send((seq, t, buf)).is_err() {
                return;
            }
        }
    });
    struct Cb {
        tx: crossbeam_channel::Sender<Msg>,
        rx: crossbeam_channel::Receiver<Msg>,
        data: Vec<u8>,
        spare: Option<Box<[u8]>>,
        mode: Mode,
    }
    impl Pinger for Cb {
        fn ping(&mut self, seq: u64, stamp_ns: u64) -> anyhow::Result<()> {
            let mut buf = self
                .spare
                .take()
                .unwrap_or_else(|| vec![0; self.data.len()].into_boxed_slice());
            buf.copy_from_slice(&self.data);
            self.tx
                .send((seq, stamp_ns, buf))
                .map_err(|_| anyhow::anyhow!("echo thread gone"))
        }
        fn pong(&mut self, seq: u64, timeout: Duration) -> anyhow::Result<Option<u64>> {
            let got = match self.mode {
                Mode::Poll => spin_until(timeout, || match self.rx.try_recv() {
                    Ok(m) => Ok(Some(m)),
                    Err(crossbeam_channel::TryRecvError::Empty) => Ok(None),
                    Err(e) => Err(anyhow::anyhow!("echo thread gone: {e}")),
                })?,
                Mode::Wait => self.rx.recv_timeout(timeout).ok(),
            };
            Ok(got.and_then(|(s, t, buf)| {
                self.spare = Some(buf);
                (s == seq).then_some(t)
            }))
        }
    }
    let mut cb = Cb {
        tx: ping_tx,
        rx: pong_rx,
        data: vec![0xA5; payload.bytes()],
        spare: None,
        mode,
    };
    let m = measure(&mut cb, samples);
    drop(cb);
    echo.join()
        .map_err(|_| anyhow::anyhow!("echo thread panicked"))?;
    m
}

/// The cases the headline ratios compare at one sample size and mode run in this many rounds,
/// in turn, and each case's rounds are pooled: a load that changes during the bench then weighs
/// on all of them alike, instead of on whichever ran while it lasted.
const ROUNDS: u64 = 5;

/// Those cases: ours, ours-whole (WorldState only: for Control it is ours), ours-copy, raw
/// iceoryx2 and raw reading what ours-whole checks.
fn interleaved_cases(payload: Payload) -> Vec<Transport> {
    [
        Transport::Ours,
        Transport::OursWhole,
        Transport::OursCopy,
        Transport::Iceoryx2,
        Transport::Iceoryx2Read,
    ]
    .into_iter()
    .filter(|t| *t != Transport::OursWhole || payload == Payload::WorldState)
    .collect()
}

/// `cases` at `mode` and `payload`, run round by round in turn (the first of each round
/// rotates), `samples` in all for each; one result per case, in order.
fn run_iox_interleaved(
    cases: &[Transport],
    mode: Mode,
    payload: Payload,
    samples: u64,
) -> anyhow::Result<Vec<Measured>> {
    let per_round = (samples / ROUNDS).max(10);
    let mut pooled: Vec<Option<Measured>> = cases.iter().map(|_| None).collect();
    for round in 0..ROUNDS as usize {
        for k in 0..cases.len() {
            let i = (round + k) % cases.len();
            let m = run_iox(cases[i], mode, payload, per_round).with_context(|| {
                format!(
                    "bench {} {} {} (round {round})",
                    cases[i].name(),
                    mode.name(),
                    payload.arg()
                )
            })?;
            match &mut pooled[i] {
                Some(p) => {
                    p.hist.add(&m.hist)?;
                    p.lost += m.lost;
                }
                slot @ None => *slot = Some(m),
            }
        }
    }
    Ok(pooled
        .into_iter()
        .map(|m| m.expect("ROUNDS > 0 fills every case"))
        .collect())
}

/// Every case: both modes; ours at the two sample sizes; the others over the sweep too.
pub fn run_all(samples: u64) -> anyhow::Result<Vec<TransportResult>> {
    let mut interleaved = Vec::new();
    for mode in [Mode::Poll, Mode::Wait] {
        for payload in [Payload::Control, Payload::WorldState] {
            let cases = interleaved_cases(payload);
            let names: Vec<&str> = cases.iter().map(|t| t.name()).collect();
            eprintln!(
                "  {} {} {}: {ROUNDS} rounds in turn",
                names.join(", "),
                mode.name(),
                payload.arg()
            );
            let measured = run_iox_interleaved(&cases, mode, payload, samples)?;
            for (transport, m) in cases.into_iter().zip(measured) {
                interleaved.push((transport, mode, payload, Some(m)));
            }
        }
    }
    let mut sweep = vec![Payload::Control, Payload::WorldState];
    let mut bytes = 64;
    while bytes <= 1 << 20 {
        sweep.push(Payload::Bytes(bytes));
        bytes *= 4;
    }
    let mut out = Vec::new();
    for transport in [
        Transport::Ours,
        Transport::OursWhole,
        Transport::OursCopy,
        Transport::Iceoryx2,
        Transport::Iceoryx2Read,
        Transport::Uds,
        Transport::Udp,
        Transport::Crossbeam,
    ] {
        for mode in [Mode::Poll, Mode::Wait] {
            for &payload in &sweep {
                let typed_only = matches!(
                    transport,
                    Transport::Ours | Transport::OursCopy | Transport::Iceoryx2Read
                );
                if typed_only && matches!(payload, Payload::Bytes(_)) {
                    // Our ports carry only the fixed sample types (and iceoryx2-read reads
                    // their fields); the sweep is raw iceoryx2.
                    continue;
                }
                if transport == Transport::OursWhole && payload != Payload::WorldState {
                    continue;
                }
                // Big payloads cost 100s of µs per round trip; fewer samples keep the run short.
                let n = if payload.bytes() >= 256 * 1024 {
                    (samples / 4).max(10)
                } else {
                    samples
                };
                let pooled = interleaved
                    .iter_mut()
                    .find(|(t, m, p, _)| (*t, *m, *p) == (transport, mode, payload))
                    .and_then(|case| case.3.take());
                let measured = match transport {
                    _ if pooled.is_some() => Ok(pooled),
                    Transport::Ours
                    | Transport::OursWhole
                    | Transport::OursCopy
                    | Transport::Iceoryx2
                    | Transport::Iceoryx2Read => run_iox(transport, mode, payload, n).map(Some),
                    Transport::Uds => run_uds(mode, payload, n).map(Some),
                    Transport::Udp if payload.bytes() > UDP_MAX => Ok(None),
                    Transport::Udp => run_udp(mode, payload, n).map(Some),
                    Transport::Crossbeam => run_crossbeam(mode, payload, n).map(Some),
                }
                .with_context(|| {
                    format!(
                        "bench {} {} {}",
                        transport.name(),
                        mode.name(),
                        payload.arg()
                    )
                })?;
                let skipped = measured
                    .is_none()
                    .then(|| format!("UDP datagrams end at {UDP_MAX} B"));
                let r = result(transport, mode, payload, measured, skipped);
                eprintln!(
                    "  {:<10} {:<5} {:>12}: p50 {:>8.2} µs  p99 {:>8.2} µs",
                    r.transport, r.mode, r.payload, r.p50_us, r.p99_us
                );
                out.push(r);
            }
        }
    }
    Ok(out)
}

/// Headline ratios of p50 at the pose and control sizes: ours against each alternative.
pub fn ratios(results: &[TransportResult]) -> Vec<super::Ratio> {
    let find = |t: &str, m: &str, p: &str| {
        results
            .iter()
            .find(|r| r.transport == t && r.mode == m && r.payload == p && r.skipped.is_none())
            .map(|r| r.p50_us)
    };
    let mut out = Vec::new();
    for payload in ["world_state", "control"] {
        for mode in ["poll", "wait"] {
            let Some(ours) = find("ours", mode, payload) else {
                continue;
            };
            for other in ["iceoryx2", "uds", "udp", "crossbeam"] {
                if let Some(o) = find(other, mode, payload).filter(|o| *o > 0.0) {
                    out.push(super::Ratio {
                        what: format!("{payload} {mode}: ours / {other}"),
                        ratio: ours / o,
                    });
                }
            }
            // The receive that checks the whole sample (WorldState: ours-whole; Control: ours,
            // which reads its few fields whole) against raw, and against raw reading the lines
            // that check reads: the checks' own work; and that against raw: what reading those
            // lines costs.
            let (whole_name, whole) = match find("ours-whole", mode, payload) {
                Some(whole) => {
                    if let Some(raw) = find("iceoryx2", mode, payload).filter(|o| *o > 0.0) {
                        out.push(super::Ratio {
                            what: format!("{payload} {mode}: ours-whole / iceoryx2"),
                            ratio: whole / raw,
                        });
                    }
                    ("ours-whole", whole)
                }
                None => ("ours", ours),
            };
            if let Some(read) = find("iceoryx2-read", mode, payload).filter(|o| *o > 0.0) {
                out.push(super::Ratio {
                    what: format!("{payload} {mode}: {whole_name} / iceoryx2-read"),
                    ratio: whole / read,
                });
                if let Some(raw) = find("iceoryx2", mode, payload).filter(|o| *o > 0.0) {
                    out.push(super::Ratio {
                        what: format!("{payload} {mode}: iceoryx2-read / iceoryx2"),
                        ratio: read / raw,
                    });
                }
            }
            // The copying receive against raw, and against the in-place one: what the copy
            // costs.
            if let Some(copy) = find("ours-copy", mode, payload) {
                for (other, value) in [
                    ("iceoryx2", find("iceoryx2", mode, payload)),
                    ("ours", Some(ours)),
                ] {
                    if let Some(o) = value.filter(|o| *o > 0.0) {
                        out.push(super::Ratio {
                            what: format!("{payload} {mode}: ours-copy / {other}"),
                            ratio: copy / o,
                        });
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(transport: &str, mode: &str, payload: &str, p50_us: f64) -> TransportResult {
        TransportResult {
            transport: transport.into(),
            mode: mode.into(),
            payload: payload.into(),
            bytes: 0,
            samples: 10,
            lost: 0,
            p50_us,
            p99_us: p50_us,
            p999_us: p50_us,
            max_us: p50_us,
            mean_us: p50_us,
            skipped: None,
        }
    }

    #[test]
    fn ratios_compare_ours_with_each_measured_alternative_of_the_same_case() {
        let mut skipped = result("udp", "poll", "world_state", 1.0);
        skipped.skipped = Some("too large".into());
        let results = [
            result("ours", "poll", "world_state", 2.0),
            result("iceoryx2", "poll", "world_state", 1.0),
            result("uds", "poll", "world_state", 8.0),
            skipped,
            // Another payload's numbers never enter the world_state ratios.
            result("crossbeam", "poll", "control", 0.5),
        ];
        let ratios = ratios(&results);
        let got: Vec<(&str, f64)> = ratios.iter().map(|r| (r.what.as_str(), r.ratio)).collect();
        assert_eq!(
            got,
            [
                ("world_state poll: ours / iceoryx2", 2.0),
                ("world_state poll: ours / uds", 0.25),
            ]
        );
    }

    #[test]
    fn ratios_split_the_gap_to_raw_into_the_lines_read_and_the_validation_work() {
        let results = [
            result("ours", "poll", "world_state", 0.84),
            result("ours-whole", "poll", "world_state", 1.2),
            result("iceoryx2", "poll", "world_state", 0.8),
            result("iceoryx2-read", "poll", "world_state", 1.0),
            // Control has no ours-whole: ours checks its few fields whole.
            result("ours", "poll", "control", 0.9),
            result("iceoryx2-read", "poll", "control", 0.75),
        ];
        let ratios = ratios(&results);
        let got = |what: &str| {
            ratios
                .iter()
                .find(|r| r.what == what)
                .map(|r| (r.ratio * 1e6).round() / 1e6)
        };
        assert_eq!(got("world_state poll: ours / iceoryx2"), Some(1.05));
        assert_eq!(got("world_state poll: ours-whole / iceoryx2"), Some(1.5));
        assert_eq!(
            got("world_state poll: ours-whole / iceoryx2-read"),
            Some(1.2)
        );
        assert_eq!(got("world_state poll: ours / iceoryx2-read"), None);
        assert_eq!(
            got("world_state poll: iceoryx2-read / iceoryx2"),
            Some(1.25)
        );
        assert_eq!(got("control poll: ours / iceoryx2-read"), Some(1.2));
        // iceoryx2-read is a baseline split, never one of the alternatives ours is ranked on.
        assert_eq!(got("world_state poll: iceoryx2-read / ours"), None);
    }

    #[test]
    fn payloads_round_trip_through_the_peer_command_line() {
        for payload in [Payload::WorldState, Payload::Control, Payload::Bytes(4096)] {
            assert_eq!(Payload::parse(&payload.arg()).unwrap(), payload);
        }
        assert!(Payload::parse("lots").is_err());
    }
}
