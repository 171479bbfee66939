//! Writing `run.mcap` as the run goes, through the Foxglove SDK: one [`foxglove::Context`] logs
//! every channel to the MCAP file and, with `--live`, to a Foxglove WebSocket server at once.

use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, bail};
use caging_runtime::{AgentStatus, ResolvedScenario, WorldState};
use foxglove::messages::{FrameTransforms, Log, SceneUpdate, log};
use foxglove::{Channel, PartialMetadata, RawChannel, Schema};
use schemars::JsonSchema;
use serde::Serialize;

use super::live::LiveServer;
use super::proto;
use super::scene::{AgentView, SceneGeometry, timestamp};
use super::schema::{EndMessage, schema_of};
use super::wire::proto3_schema;
use super::{
    END, LOG, LOOK, METADATA_NAME, SCENE, TF, WORLD, control_topic, estimate_topic, status_topic,
};
use crate::monitor::monitor_every;
use crate::observation::{Look, Observation};

/// zstd's default level: on the default lockstep run (BENCHMARKS.md §7) levels 6 and 9 made
/// the file 1 % smaller for 1.5x and 1.9x the recorder's CPU (side by side, protobuf channels).
const ZSTD_LEVEL: u32 = 3;

/// The scene is drawn this often (Hz of world time); the bodies' frames move `TF_HZ` times a
/// second in between, and the bodies' entities are locked to their frames.
const SCENE_HZ: f64 = 10.0;
/// Smooth enough to watch; every monitored tick (100 Hz) would cost 3 % of the file.
const TF_HZ: f64 = 50.0;

fn now_unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A channel's log times, kept monotonic: a time going backwards is logged at the last one.
#[derive(Default)]
struct Monotonic(u64);

impl Monotonic {
    fn next(&mut self, t: u64) -> u64 {
        self.0 = self.0.max(t);
        self.0
    }
}

/// One JSON channel (schema derived from its type) and its last log time.
struct JsonChannel {
    channel: Arc<RawChannel>,
    clock: Monotonic,
}

impl JsonChannel {
    fn new<T: JsonSchema>(
        ctx: &Arc<foxglove::Context>,
        topic: &str,
        schema_name: &str,
    ) -> anyhow::Result<Self> {
        let schema = Schema::new(schema_name, "jsonschema", schema_of::<T>(schema_name)?);
        let channel = ctx
            .channel_builder(topic)
            .message_encoding("json")
            .schema(schema)
            .build_raw()
            .with_context(|| format!("cannot open the channel {topic}"))?;
        Ok(Self {
            channel,
            clock: Monotonic::default(),
        })
    }
}

/// A typed (protobuf) channel and its last log time.
struct TypedChannel<T: foxglove::Encode> {
    channel: Channel<T>,
    clock: Monotonic,
}

impl<T: foxglove::Encode> TypedChannel<T> {
    /// One of the SDK's own message types, with its schema.
    fn new(ctx: &Arc<foxglove::Context>, topic: &str) -> Self {
        Self {
            channel: ctx.channel_builder(topic).build::<T>(),
            clock: Monotonic::default(),
        }
    }

    /// One of the recording's types (`Encode` derived), with its schema made standard
    /// ([`proto3_schema`]).
    fn derived(ctx: &Arc<foxglove::Context>, topic: &str) -> Self {
        Self {
            channel: ctx
                .channel_builder(topic)
                .schema(proto3_schema::<T>())
                .build::<T>(),
            clock: Monotonic::default(),
        }
    }

    /// One channel per robot, `topic(i)` each.
    fn per_robot(
        ctx: &Arc<foxglove::Context>,
        robots: usize,
        topic: fn(usize) -> String,
    ) -> Vec<Self> {
        (0..robots).map(|i| Self::derived(ctx, &topic(i))).collect()
    }

    fn log(&mut self, message: &T, log_time: u64) {
        let t = self.clock.next(log_time);
        self.channel.log_with_time(message, t);
    }
}

/// When a message is logged: the wall clock (ns since the Unix epoch).
#[derive(Clone, Copy)]
enum WallClock {
    /// Realtime: stamps are CLOCK_MONOTONIC; `wall_start_ns` is the wall time of `start_ns`.
    FromStamps { start_ns: u64, wall_start_ns: u64 },
    /// Lockstep: stamps are simulated time; a message is logged when the launcher saw it.
    Observed,
}

impl WallClock {
    fn of(self, stamp_ns: u64, observed_ns: u64) -> u64 {
        match self {
            Self::FromStamps {
                start_ns,
                wall_start_ns,
            } => wall_start_ns.saturating_add(stamp_ns.saturating_sub(start_ns)),
            Self::Observed => observed_ns,
        }
    }
}

/// The recording's channels and sinks, owned by the recorder's writer thread.
struct Writer {
    ctx: Arc<foxglove::Context>,
    mcap: foxglove::McapWriterHandle<std::io::BufWriter<std::fs::File>>,
    live: Option<LiveServer>,
    clock: WallClock,
    world: TypedChannel<proto::WorldState>,
    estimates: Vec<TypedChannel<proto::Estimate>>,
    controls: Vec<TypedChannel<proto::Control>>,
    statuses: Vec<TypedChannel<proto::AgentStatus>>,
    look: TypedChannel<proto::LauncherLook>,
    end: JsonChannel,
    scene: TypedChannel<SceneUpdate>,
    tf: TypedChannel<FrameTransforms>,
    log: TypedChannel<Log>,
    geometry: SceneGeometry,
    agents: Vec<AgentView>,
    /// The frames move on every `tf_every`-th tick, the scene is drawn on every
    /// `scene_every`-th (both monitored ticks).
    tf_every: u64,
    scene_every: u64,
    /// The encoding buffer of the JSON message (the run's end), reused.
    buffer: Vec<u8>,
    path: PathBuf,
    ended: bool,
}

/// What the launcher passes to its recording.
pub struct RecordingSetup<'a> {
    pub path: &'a Path,
    pub resolved: &'a ResolvedScenario,
    /// The stamp of the run's start on the clock its stamps use.
    pub start_ns: u64,
    pub lockstep: bool,
    /// Written as the file's `caging` metadata, with the run's start time.
    pub metadata: BTreeMap<String, String>,
    /// Serve the channels live on this address too.
    pub live: Option<SocketAddr>,
}

impl Writer {
    fn create(setup: RecordingSetup<'_>) -> anyhow::Result<Self> {
        let ctx = foxglove::Context::new();
        let path = setup.path;
        let options = foxglove::McapWriteOptions::new()
            .compression(Some(foxglove::McapCompression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .profile("caging");
        // Like `File::create`: a run folder's earlier recording is replaced.
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create the recording {}", path.display()))?;
        let mcap = ctx
            .mcap_writer_with_options(options)
            .create(std::io::BufWriter::new(file))
            .with_context(|| format!("cannot start the recording {}", path.display()))?;
        let wall_start_ns = now_unix_ns();
        let mut metadata = setup.metadata;
        metadata.insert("start_time_unix_ns".into(), wall_start_ns.to_string());
        metadata.insert("start_time_utc".into(), rfc3339_utc(wall_start_ns));
        metadata.insert(
            "log_time".into(),
            if setup.lockstep {
                "wall clock when the launcher observed the message; simulated time is in the messages"
            } else {
                "wall clock of the message's own stamp"
            }
            .into(),
        );
        mcap.write_metadata(METADATA_NAME, metadata)?;

        let resolved = setup.resolved;
        let n = resolved.robot_count();
        let world = TypedChannel::derived(&ctx, WORLD);
        let estimates = TypedChannel::per_robot(&ctx, n, estimate_topic);
        let controls = TypedChannel::per_robot(&ctx, n, control_topic);
        let statuses = TypedChannel::per_robot(&ctx, n, status_topic);
        let look = TypedChannel::derived(&ctx, LOOK);
        let end = JsonChannel::new::<EndMessage>(&ctx, END, "caging.RunEnd")?;
        let live = setup
            .live
            .map(|addr| LiveServer::start(&ctx, addr, &resolved.scenario.name))
            .transpose()?;
        let monitor_every = monitor_every(resolved);
        let every = |hz: f64| {
            ((resolved.scenario.world.rate_hz / hz).round() as u64)
                .max(1)
                .next_multiple_of(monitor_every)
        };
        let (tf_every, scene_every) = (every(TF_HZ), every(SCENE_HZ));
        Ok(Self {
            world,
            estimates,
            controls,
            statuses,
            look,
            end,
            scene: TypedChannel::new(&ctx, SCENE),
            tf: TypedChannel::new(&ctx, TF),
            log: TypedChannel::new(&ctx, LOG),
            ctx,
            mcap,
            live,
            clock: if setup.lockstep {
                WallClock::Observed
            } else {
                WallClock::FromStamps {
                    start_ns: setup.start_ns,
                    wall_start_ns,
                }
            },
            geometry: SceneGeometry::new(resolved),
            agents: vec![AgentView::default(); n],
            tf_every,
            scene_every,
            buffer: Vec::with_capacity(4096),
            path: path.to_path_buf(),
            ended: false,
        })
    }

    /// Writes `value` as JSON on `channel` at wall time `log_time`.
    fn json<T: Serialize>(
        buffer: &mut Vec<u8>,
        channel: &mut JsonChannel,
        log_time: u64,
        value: &T,
    ) -> anyhow::Result<()> {
        buffer.clear();
        serde_json::to_writer(&mut *buffer, value)?;
        let t = channel.clock.next(log_time);
        channel
            .channel
            .log_with_meta(buffer, PartialMetadata::with_log_time(t));
        Ok(())
    }

    fn log_line(&mut self, level: log::Level, log_time: u64, message: String) {
        let line = Log {
            timestamp: Some(timestamp(log_time)),
            level: level as i32,
            message,
            name: "caging".into(),
            file: String::new(),
            line: 0,
        };
        self.log.log(&line, log_time);
    }

    fn observe(&mut self, observation: Observation, observed_ns: u64) -> anyhow::Result<()> {
        let clock = self.clock;
        match observation {
            Observation::Look { now_ns, look } => {
                let t = clock.of(now_ns, observed_ns);
                if let Look::FaultInjected { fault, target, .. } = &look {
                    self.log_line(
                        log::Level::Warning,
                        t,
                        format!("fault {fault} injected into {target}"),
                    );
                }
                self.look.log(&proto::LauncherLook::new(now_ns, &look), t);
                Ok(())
            }
            Observation::World(w) => {
                self.world(&w, observed_ns);
                Ok(())
            }
            // Samples of a robot outside the run have no channel and are not recorded.
            Observation::Estimate(e) => {
                if let Some(channel) = self.estimates.get_mut(e.robot_id as usize) {
                    let t = clock.of(e.publish_stamp_ns, observed_ns);
                    channel.log(&proto::Estimate::from(&*e), t);
                }
                Ok(())
            }
            Observation::Control(c) => {
                if let Some(channel) = self.controls.get_mut(c.robot_id as usize) {
                    let t = clock.of(c.publish_stamp_ns, observed_ns);
                    channel.log(&proto::Control::from(&c), t);
                }
                Ok(())
            }
            Observation::Status(s) => {
                self.status(&s, observed_ns);
                Ok(())
            }
            Observation::End { now_ns, end } => {
                self.ended = true;
                let t = clock.of(now_ns, observed_ns);
                self.log_line(
                    log::Level::Info,
                    t,
                    format!(
                        "run {} ended: {} ({}) after {:.1} s",
                        end.run_id,
                        end.outcome.as_str(),
                        end.reason,
                        end.wall_time_s
                    ),
                );
                Self::json(
                    &mut self.buffer,
                    &mut self.end,
                    t,
                    &EndMessage { now_ns, end },
                )
            }
        }
    }

    /// A world state; now and then also the bodies' frames and the scene.
    fn world(&mut self, w: &WorldState, observed_ns: u64) {
        let t = self.clock.of(w.truth_stamp_ns, observed_ns);
        self.world.log(&proto::WorldState::from(w), t);
        if w.tick.is_multiple_of(self.tf_every) {
            let stamp = timestamp(t);
            self.tf.log(&self.geometry.transforms(w, stamp), t);
            if w.tick.is_multiple_of(self.scene_every) {
                self.scene
                    .log(&self.geometry.scene(w, &self.agents, stamp), t);
            }
        }
    }

    fn status(&mut self, s: &AgentStatus, observed_ns: u64) {
        let i = s.robot_id as usize;
        let Some(channel) = self.statuses.get_mut(i) else {
            return;
        };
        let t = self.clock.of(s.stamp_ns, observed_ns);
        channel.log(&proto::AgentStatus::from(s), t);
        let view = AgentView::of(s);
        let before = std::mem::replace(&mut self.agents[i], view);
        if before.mode != view.mode {
            let name = |v: AgentView| v.mode.map_or("none", |m| m.as_str());
            self.log_line(
                log::Level::Info,
                t,
                format!("robot-{i}: {} -> {}", name(before), name(view)),
            );
        }
    }

    fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> anyhow::Result<()> {
        self.mcap.attach(&foxglove::McapAttachment {
            log_time: 0,
            create_time: 0,
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: std::borrow::Cow::Borrowed(data),
        })?;
        Ok(())
    }

    /// Closes the file (its summary and index make it readable) and stops the live server,
    /// then reports a missing end.
    fn finish(self) -> anyhow::Result<PathBuf> {
        let mut file = self.mcap.close()?;
        file.flush()?;
        if let Some(live) = self.live {
            live.stop();
        }
        drop(self.ctx);
        if !self.ended {
            bail!(
                "{}: the run ended without its end being recorded",
                self.path.display()
            );
        }
        Ok(self.path)
    }
}

/// `ns` since the Unix epoch as an RFC 3339 UTC time, to the second.
pub(super) fn rfc3339_utc(ns: u64) -> String {
    let time = UNIX_EPOCH + std::time::Duration::from_nanos(ns);
    humantime::format_rfc3339_seconds(time).to_string()
}

/// One thing to record, handed to the writer thread (boxed: the hand-over queue holds
/// thousands, and a status is 200 bytes), with the wall time the launcher handed it over.
enum Entry {
    Observation(Box<Observation>, u64),
    Attach {
        name: String,
        media_type: String,
        data: Vec<u8>,
    },
    Log(String),
}

/// Writes `run.mcap` as the run goes (and serves it live with `--live`), on a thread of its
/// own so that encoding, drawing the scene and compressing never hold up the launcher's look (in
/// lockstep the whole group waits for it). Observations are written in the order the launcher
/// made them, which is the order `caging report` replays them in; nothing is dropped from the
/// file (the hand-over blocks when the writer falls behind; a slow live client loses messages
/// instead, in the SDK's per-client queue).
pub struct Recorder {
    tx: crossbeam_channel::Sender<Entry>,
    handle: std::thread::JoinHandle<anyhow::Result<PathBuf>>,
    live_port: Option<u16>,
}

impl Recorder {
    /// Starts recording (and serving, with `setup.live`) the run `setup` describes.
    pub fn create(setup: RecordingSetup<'_>) -> anyhow::Result<Self> {
        let mut writer = Writer::create(setup)?;
        let live_port = writer.live.as_ref().map(LiveServer::port);
        let (tx, rx) = crossbeam_channel::bounded::<Entry>(4096);
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                for entry in rx.iter() {
                    match entry {
                        Entry::Observation(observation, observed_ns) => {
                            writer.observe(*observation, observed_ns)?
                        }
                        Entry::Attach {
                            name,
                            media_type,
                            data,
                        } => writer.attach(&name, &media_type, &data)?,
                        Entry::Log(line) => writer.log_line(log::Level::Info, now_unix_ns(), line),
                    }
                }
                writer.finish()
            })?;
        Ok(Self {
            tx,
            handle,
            live_port,
        })
    }

    /// The port the live view is served on, if it is.
    pub fn live_port(&self) -> Option<u16> {
        self.live_port
    }

    fn send(&self, entry: Entry) -> anyhow::Result<()> {
        // A closed channel means the writer thread failed; `finish` reports why.
        self.tx
            .send(entry)
            .map_err(|_| anyhow::anyhow!("the recording's writer stopped (see the end of the run)"))
    }

    /// Records one observation on its channel: the recorder's only input of samples.
    pub fn observe(&self, observation: &Observation) -> anyhow::Result<()> {
        self.send(Entry::Observation(
            Box::new(observation.clone()),
            now_unix_ns(),
        ))
    }

    /// Records one of the launcher's log lines (`foxglove.Log`, level info).
    pub fn log(&self, line: impl Into<String>) -> anyhow::Result<()> {
        self.send(Entry::Log(line.into()))
    }

    /// Attaches a file (name, media type, contents) to the recording.
    pub fn attach(&self, name: &str, media_type: &str, data: &[u8]) -> anyhow::Result<()> {
        self.send(Entry::Attach {
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: data.to_vec(),
        })
    }

    /// Waits for the writer, closes the file and stops the live server. The run's end must
    /// have been observed ([`Observation::End`]); without it the file is closed all the same,
    /// and this fails.
    pub fn finish(self) -> anyhow::Result<PathBuf> {
        drop(self.tx);
        match self.handle.join() {
            Ok(result) => result,
            Err(_) => bail!("the recording's writer thread panicked"),
        }
    }
}
