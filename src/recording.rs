//! `run.mcap`: every sample the launcher received, as JSON messages with JSON schemas that
//! Foxglove and the other MCAP tools display, plus Foxglove poses for the 3D panel, and the
//! launcher's own observations so that `caging report` can rebuild the report from the file.
//!
//! Channels (log time: the sample's own stamp, from the run's start; simulated time in
//! lockstep):
//! - `/world_state`: ground truth, every tick received;
//! - `/estimate/robot-<i>`, `/control/robot-<i>`, `/status/robot-<i>`;
//! - `/object_pose` (`foxglove.PoseInFrame`) and `/robot_poses` (`foxglove.PosesInFrame`) on
//!   the monitored ticks, in frame `world`;
//! - `/launcher/look`: when the launcher looked, what it injected, which agents ran;
//! - `/launcher/end`: how the run ended.
//!
//! Attachments: `scenario.toml` (the resolved scenario), `faults.json`, `world-sim.json` and
//! `agents/robot-<i>.json` (what the processes wrote at exit).

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use caging_runtime::{
    AgentStatus, Control, Estimate, LoopStats, MAX_ROBOTS, Pose2, RobotTruth, Twist2, WorldState,
};
use serde::{Deserialize, Serialize};

use crate::faults::FaultSpec;
use crate::observation::{Look, RunEnd};

#[derive(Debug, Clone, Serialize, Deserialize)]
struct WorldMsg {
    tick: u64,
    sim_time_ns: u64,
    truth_stamp_ns: u64,
    object_pose: Pose2,
    object_twist: Twist2,
    object_at_goal: u8,
    robots: Vec<RobotMsg>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct RobotMsg {
    pose: Pose2,
    twist: Twist2,
    alive: u8,
    present: u8,
}

impl From<&WorldState> for WorldMsg {
    fn from(w: &WorldState) -> Self {
        Self {
            tick: w.tick,
            sim_time_ns: w.sim_time_ns,
            truth_stamp_ns: w.truth_stamp_ns,
            object_pose: w.object_pose,
            object_twist: w.object_twist,
            object_at_goal: w.object_at_goal,
            robots: w
                .robots()
                .iter()
                .map(|r| RobotMsg {
                    pose: r.pose,
                    twist: r.twist,
                    alive: r.alive,
                    present: r.present,
                })
                .collect(),
        }
    }
}

impl WorldMsg {
    fn to_sample(&self) -> anyhow::Result<WorldState> {
        if self.robots.len() > MAX_ROBOTS {
            bail!(
                "a world state with {} robots (at most {MAX_ROBOTS})",
                self.robots.len()
            );
        }
        let mut w = WorldState::ZERO;
        w.tick = self.tick;
        w.sim_time_ns = self.sim_time_ns;
        w.truth_stamp_ns = self.truth_stamp_ns;
        w.object_pose = self.object_pose;
        w.object_twist = self.object_twist;
        w.object_at_goal = self.object_at_goal;
        w.robot_count = self.robots.len() as u32;
        for (slot, r) in w.robots.iter_mut().zip(&self.robots) {
            *slot = RobotTruth {
                pose: r.pose,
                twist: r.twist,
                alive: r.alive,
                present: r.present,
                ..RobotTruth::ZERO
            };
        }
        Ok(w)
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct EstimateMsg {
    sequence: u64,
    truth_tick: u64,
    truth_stamp_ns: u64,
    publish_stamp_ns: u64,
    robot_id: u32,
    own_pose: Pose2,
    own_valid: u8,
    object_pose: Pose2,
    object_valid: u8,
    object_theta_bound: f64,
    teammates: Vec<Pose2>,
    teammate_valid: Vec<u8>,
}

impl From<&Estimate> for EstimateMsg {
    fn from(e: &Estimate) -> Self {
        let n = (e.robot_count as usize).min(MAX_ROBOTS);
        Self {
            sequence: e.sequence,
            truth_tick: e.truth_tick,
            truth_stamp_ns: e.truth_stamp_ns,
            publish_stamp_ns: e.publish_stamp_ns,
            robot_id: e.robot_id,
            own_pose: e.own_pose,
            own_valid: e.own_valid,
            object_pose: e.object_pose,
            object_valid: e.object_valid,
            object_theta_bound: e.object_theta_bound,
            teammates: e.teammates[..n].to_vec(),
            teammate_valid: e.teammate_valid[..n].to_vec(),
        }
    }
}

/// Controls and statuses are recorded as they are (their fields are all plain numbers).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ControlMsg {
    sequence: u64,
    estimate_sequence: u64,
    truth_stamp_ns: u64,
    truth_tick: u64,
    publish_stamp_ns: u64,
    robot_id: u32,
    mode: u8,
    drive: u8,
    command: Twist2,
}

impl From<&Control> for ControlMsg {
    fn from(c: &Control) -> Self {
        Self {
            sequence: c.sequence,
            estimate_sequence: c.estimate_sequence,
            truth_stamp_ns: c.truth_stamp_ns,
            truth_tick: c.truth_tick,
            publish_stamp_ns: c.publish_stamp_ns,
            robot_id: c.robot_id,
            mode: c.mode,
            drive: c.drive,
            command: c.command,
        }
    }
}

impl ControlMsg {
    fn to_sample(&self) -> Control {
        Control {
            sequence: self.sequence,
            estimate_sequence: self.estimate_sequence,
            truth_stamp_ns: self.truth_stamp_ns,
            truth_tick: self.truth_tick,
            publish_stamp_ns: self.publish_stamp_ns,
            robot_id: self.robot_id,
            mode: self.mode,
            drive: self.drive,
            _reserved: [0; 2],
            command: self.command,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct StatusMsg {
    sequence: u64,
    stamp_ns: u64,
    estimate_sequence: u64,
    truth_tick: u64,
    robot_id: u32,
    mode: u8,
    /// The mode's name, for reading the recording.
    mode_name: String,
    closure_claimed: u8,
    inputs_valid: u8,
    left_neighbour: i32,
    right_neighbour: i32,
    margin_left: f64,
    margin_right: f64,
    winding_margin: f64,
    loop_stats: LoopStats,
    alive_view: Vec<u8>,
}

impl StatusMsg {
    fn new(s: &AgentStatus, robot_count: usize) -> Self {
        Self {
            sequence: s.sequence,
            stamp_ns: s.stamp_ns,
            estimate_sequence: s.estimate_sequence,
            truth_tick: s.truth_tick,
            robot_id: s.robot_id,
            mode: s.mode,
            mode_name: caging_core::Mode::from_u8(s.mode)
                .map_or("unknown", |m| m.as_str())
                .to_string(),
            closure_claimed: s.closure_claimed,
            inputs_valid: s.inputs_valid,
            left_neighbour: s.left_neighbour,
            right_neighbour: s.right_neighbour,
            margin_left: s.margin_left,
            margin_right: s.margin_right,
            winding_margin: s.winding_margin,
            loop_stats: s.loop_stats,
            alive_view: s.alive_view[..robot_count.min(MAX_ROBOTS)].to_vec(),
        }
    }

    fn to_sample(&self) -> anyhow::Result<AgentStatus> {
        if self.alive_view.len() > MAX_ROBOTS {
            bail!("a status with {} alive_view entries", self.alive_view.len());
        }
        let mut s = AgentStatus::ZERO;
        s.sequence = self.sequence;
        s.stamp_ns = self.stamp_ns;
        s.estimate_sequence = self.estimate_sequence;
        s.truth_tick = self.truth_tick;
        s.robot_id = self.robot_id;
        s.mode = self.mode;
        s.closure_claimed = self.closure_claimed;
        s.inputs_valid = self.inputs_valid;
        s.left_neighbour = self.left_neighbour;
        s.right_neighbour = self.right_neighbour;
        s.margin_left = self.margin_left;
        s.margin_right = self.margin_right;
        s.winding_margin = self.winding_margin;
        s.loop_stats = self.loop_stats;
        s.alive_view[..self.alive_view.len()].copy_from_slice(&self.alive_view);
        Ok(s)
    }
}

// JSON schemas (draft 2020-12 subset Foxglove reads) for the message types above.
const POSE_SCHEMA: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"theta":{"type":"number"}}}"#;
const TWIST_SCHEMA: &str = r#"{"type":"object","properties":{"vx":{"type":"number"},"vy":{"type":"number"},"omega":{"type":"number"}}}"#;

fn world_schema() -> String {
    format!(
        r#"{{"title":"caging.WorldState","type":"object","properties":{{"tick":{{"type":"integer"}},"sim_time_ns":{{"type":"integer"}},"truth_stamp_ns":{{"type":"integer"}},"object_pose":{POSE_SCHEMA},"object_twist":{TWIST_SCHEMA},"object_at_goal":{{"type":"integer"}},"robots":{{"type":"array","items":{{"type":"object","properties":{{"pose":{POSE_SCHEMA},"twist":{TWIST_SCHEMA},"alive":{{"type":"integer"}},"present":{{"type":"integer"}}}}}}}}}}}}"#
    )
}

fn estimate_schema() -> String {
    format!(
        r#"{{"title":"caging.Estimate","type":"object","properties":{{"sequence":{{"type":"integer"}},"truth_tick":{{"type":"integer"}},"truth_stamp_ns":{{"type":"integer"}},"publish_stamp_ns":{{"type":"integer"}},"robot_id":{{"type":"integer"}},"own_pose":{POSE_SCHEMA},"own_valid":{{"type":"integer"}},"object_pose":{POSE_SCHEMA},"object_valid":{{"type":"integer"}},"object_theta_bound":{{"type":"number"}},"teammates":{{"type":"array","items":{POSE_SCHEMA}}},"teammate_valid":{{"type":"array","items":{{"type":"integer"}}}}}}}}"#
    )
}

fn control_schema() -> String {
    format!(
        r#"{{"title":"caging.Control","type":"object","properties":{{"sequence":{{"type":"integer"}},"estimate_sequence":{{"type":"integer"}},"truth_stamp_ns":{{"type":"integer"}},"truth_tick":{{"type":"integer"}},"publish_stamp_ns":{{"type":"integer"}},"robot_id":{{"type":"integer"}},"mode":{{"type":"integer"}},"drive":{{"type":"integer"}},"command":{TWIST_SCHEMA}}}}}"#
    )
}

const STATUS_SCHEMA: &str = r#"{"title":"caging.AgentStatus","type":"object","properties":{"sequence":{"type":"integer"},"stamp_ns":{"type":"integer"},"estimate_sequence":{"type":"integer"},"truth_tick":{"type":"integer"},"robot_id":{"type":"integer"},"mode":{"type":"integer"},"mode_name":{"type":"string"},"closure_claimed":{"type":"integer"},"inputs_valid":{"type":"integer"},"left_neighbour":{"type":"integer"},"right_neighbour":{"type":"integer"},"margin_left":{"type":"number"},"margin_right":{"type":"number"},"winding_margin":{"type":"number"},"loop_stats":{"type":"object"},"alive_view":{"type":"array","items":{"type":"integer"}}}}"#;
const LOOK_SCHEMA: &str = r#"{"title":"caging.LauncherLook","type":"object","properties":{"kind":{"type":"string","enum":["begin","fault_injected","end"]},"now_ns":{"type":"integer"},"fault":{"type":"integer"},"target":{"type":"string"},"running":{"type":"array","items":{"type":"boolean"}}}}"#;
const END_SCHEMA: &str = r#"{"title":"caging.RunEnd","type":"object","properties":{"outcome":{"type":"string"},"reason":{"type":"string"},"run_id":{"type":"string"},"mode":{"type":"string"},"wall_time_s":{"type":"number"},"processes":{"type":"array"},"leftover_shm":{"type":"array"}}}"#;

// Foxglove's own schemas, JSON-encoded (https://docs.foxglove.dev/docs/visualization/message-schemas).
const FOXGLOVE_POSE: &str = r#"{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}"#;
const FOXGLOVE_TIME: &str =
    r#"{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}}"#;

fn pose_in_frame_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PoseInFrame","type":"object","properties":{{"timestamp":{FOXGLOVE_TIME},"frame_id":{{"type":"string"}},"pose":{FOXGLOVE_POSE}}}}}"#
    )
}

fn poses_in_frame_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PosesInFrame","type":"object","properties":{{"timestamp":{FOXGLOVE_TIME},"frame_id":{{"type":"string"}},"poses":{{"type":"array","items":{FOXGLOVE_POSE}}}}}}}"#
    )
}

fn foxglove_time(ns: u64) -> serde_json::Value {
    serde_json::json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn foxglove_pose(p: &Pose2) -> serde_json::Value {
    let half = p.theta / 2.0;
    serde_json::json!({
        "position": { "x": p.x, "y": p.y, "z": 0.0 },
        "orientation": { "x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos() },
    })
}

const WORLD: &str = "/world_state";
const LOOK: &str = "/launcher/look";
const END: &str = "/launcher/end";
const OBJECT_POSE: &str = "/object_pose";
const ROBOT_POSES: &str = "/robot_poses";

pub fn estimate_topic(i: usize) -> String {
    format!("/estimate/robot-{i}")
}
pub fn control_topic(i: usize) -> String {
    format!("/control/robot-{i}")
}
pub fn status_topic(i: usize) -> String {
    format!("/status/robot-{i}")
}

struct ChannelIds {
    world: u16,
    estimates: Vec<u16>,
    controls: Vec<u16>,
    statuses: Vec<u16>,
    look: u16,
    end: u16,
    object_pose: u16,
    robot_poses: u16,
}

/// The MCAP file itself, owned by the recorder's writer thread.
struct McapWriter {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    ids: ChannelIds,
    sequence: u32,
    /// Stamps are recorded relative to this (the run's start on the clock its stamps use).
    epoch_ns: u64,
    robot_count: usize,
    path: PathBuf,
    /// The last log time per channel: a stamp going backwards is recorded at the previous one,
    /// so every channel's log times are monotonic.
    last_log: BTreeMap<u16, u64>,
}

impl McapWriter {
    fn create(
        path: &Path,
        robot_count: usize,
        epoch_ns: u64,
        metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create the recording {}", path.display()))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("caging");
        let mut writer = options.create(BufWriter::new(file))?;
        let json_schema = |w: &mut mcap::Writer<_>, name: &str, schema: &str| {
            w.add_schema(name, "jsonschema", schema.as_bytes())
        };
        let no_meta = BTreeMap::new();
        let world_schema = json_schema(&mut writer, "caging.WorldState", &world_schema())?;
        let estimate_schema = json_schema(&mut writer, "caging.Estimate", &estimate_schema())?;
        let control_schema = json_schema(&mut writer, "caging.Control", &control_schema())?;
        let status_schema = json_schema(&mut writer, "caging.AgentStatus", STATUS_SCHEMA)?;
        let look_schema = json_schema(&mut writer, "caging.LauncherLook", LOOK_SCHEMA)?;
        let end_schema = json_schema(&mut writer, "caging.RunEnd", END_SCHEMA)?;
        let pose_schema =
            json_schema(&mut writer, "foxglove.PoseInFrame", &pose_in_frame_schema())?;
        let poses_schema = json_schema(
            &mut writer,
            "foxglove.PosesInFrame",
            &poses_in_frame_schema(),
        )?;
        let mut channel =
            |schema: u16, topic: &str| writer.add_channel(schema, topic, "json", &no_meta);
        let ids = ChannelIds {
            world: channel(world_schema, WORLD)?,
            estimates: (0..robot_count)
                .map(|i| channel(estimate_schema, &estimate_topic(i)))
                .collect::<Result<_, _>>()?,
            controls: (0..robot_count)
                .map(|i| channel(control_schema, &control_topic(i)))
                .collect::<Result<_, _>>()?,
            statuses: (0..robot_count)
                .map(|i| channel(status_schema, &status_topic(i)))
                .collect::<Result<_, _>>()?,
            look: channel(look_schema, LOOK)?,
            end: channel(end_schema, END)?,
            object_pose: channel(pose_schema, OBJECT_POSE)?,
            robot_poses: channel(poses_schema, ROBOT_POSES)?,
        };
        writer.write_metadata(&mcap::records::Metadata {
            name: "caging".to_string(),
            metadata,
        })?;
        Ok(Self {
            writer,
            ids,
            sequence: 0,
            epoch_ns,
            robot_count,
            path: path.to_path_buf(),
            last_log: BTreeMap::new(),
        })
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        stamp_ns: u64,
        value: &T,
    ) -> anyhow::Result<()> {
        let data = serde_json::to_vec(value)?;
        let since = stamp_ns.saturating_sub(self.epoch_ns);
        let last = self.last_log.entry(channel).or_insert(0);
        let log_time = since.max(*last);
        *last = log_time;
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time,
                publish_time: since,
            },
            &data,
        )?;
        Ok(())
    }

    /// A world state; on monitored ticks also the Foxglove poses.
    fn world(&mut self, w: &WorldState, monitored: bool) -> anyhow::Result<()> {
        self.write(self.ids.world, w.truth_stamp_ns, &WorldMsg::from(w))?;
        if monitored {
            let stamp = foxglove_time(w.truth_stamp_ns.saturating_sub(self.epoch_ns));
            let object = serde_json::json!({
                "timestamp": stamp, "frame_id": "world", "pose": foxglove_pose(&w.object_pose),
            });
            self.write(self.ids.object_pose, w.truth_stamp_ns, &object)?;
            let robots = serde_json::json!({
                "timestamp": stamp, "frame_id": "world",
                "poses": w.robots().iter().map(|r| foxglove_pose(&r.pose)).collect::<Vec<_>>(),
            });
            self.write(self.ids.robot_poses, w.truth_stamp_ns, &robots)?;
        }
        Ok(())
    }

    fn estimate(&mut self, e: &Estimate) -> anyhow::Result<()> {
        let Some(&channel) = self.ids.estimates.get(e.robot_id as usize) else {
            return Ok(());
        };
        self.write(channel, e.publish_stamp_ns, &EstimateMsg::from(e))
    }

    fn control(&mut self, c: &Control) -> anyhow::Result<()> {
        let Some(&channel) = self.ids.controls.get(c.robot_id as usize) else {
            return Ok(());
        };
        self.write(channel, c.publish_stamp_ns, &ControlMsg::from(c))
    }

    fn status(&mut self, s: &AgentStatus) -> anyhow::Result<()> {
        let Some(&channel) = self.ids.statuses.get(s.robot_id as usize) else {
            return Ok(());
        };
        let msg = StatusMsg::new(s, self.robot_count);
        self.write(channel, s.stamp_ns, &msg)
    }

    fn look(&mut self, now_ns: u64, look: &Look) -> anyhow::Result<()> {
        self.write(self.ids.look, now_ns, look)
    }

    fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> anyhow::Result<()> {
        self.writer.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: std::borrow::Cow::Borrowed(data),
        })?;
        Ok(())
    }

    /// Writes the end of the run and closes the file.
    fn finish(mut self, now_ns: u64, end: &RunEnd) -> anyhow::Result<PathBuf> {
        self.write(self.ids.end, now_ns, end)?;
        self.writer.finish()?;
        let mut inner = self.writer.into_inner();
        inner.flush()?;
        Ok(self.path)
    }
}

/// One thing to record, handed to the writer thread.
enum Entry {
    World(Box<WorldState>, bool),
    Estimate(Box<Estimate>),
    Control(Control),
    Status(Box<AgentStatus>),
    Look(u64, Look),
    Attach(String, String, Vec<u8>),
}

/// Writes `run.mcap` as the run goes, on a thread of its own so that encoding and compressing
/// never hold up the launcher's look (in lockstep the whole group waits for it). Messages are
/// written in the order the launcher saw them, which is the order `caging report` replays them
/// in; nothing is dropped (the hand-over blocks when the writer falls behind).
pub struct Recorder {
    tx: crossbeam_channel::Sender<Entry>,
    end_tx: crossbeam_channel::Sender<(u64, RunEnd)>,
    handle: std::thread::JoinHandle<anyhow::Result<PathBuf>>,
}

impl Recorder {
    pub fn create(
        path: &Path,
        robot_count: usize,
        epoch_ns: u64,
        metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let mut writer = McapWriter::create(path, robot_count, epoch_ns, metadata)?;
        let (tx, rx) = crossbeam_channel::bounded::<Entry>(4096);
        let (end_tx, end_rx) = crossbeam_channel::bounded::<(u64, RunEnd)>(1);
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                for entry in rx.iter() {
                    match entry {
                        Entry::World(w, monitored) => writer.world(&w, monitored)?,
                        Entry::Estimate(e) => writer.estimate(&e)?,
                        Entry::Control(c) => writer.control(&c)?,
                        Entry::Status(s) => writer.status(&s)?,
                        Entry::Look(now_ns, look) => writer.look(now_ns, &look)?,
                        Entry::Attach(name, media, data) => writer.attach(&name, &media, &data)?,
                    }
                }
                let (now_ns, end) = end_rx
                    .recv()
                    .context("the run ended without its end being recorded")?;
                writer.finish(now_ns, &end)
            })?;
        Ok(Self { tx, end_tx, handle })
    }

    fn send(&self, entry: Entry) -> anyhow::Result<()> {
        // A closed channel means the writer thread failed; `finish` reports why.
        self.tx
            .send(entry)
            .map_err(|_| anyhow::anyhow!("the recording's writer stopped (see the end of the run)"))
    }

    /// A world state; on monitored ticks also the Foxglove poses.
    pub fn world(&self, w: &WorldState, monitored: bool) -> anyhow::Result<()> {
        self.send(Entry::World(Box::new(*w), monitored))
    }

    pub fn estimate(&self, e: &Estimate) -> anyhow::Result<()> {
        self.send(Entry::Estimate(Box::new(*e)))
    }

    pub fn control(&self, c: &Control) -> anyhow::Result<()> {
        self.send(Entry::Control(*c))
    }

    pub fn status(&self, s: &AgentStatus) -> anyhow::Result<()> {
        self.send(Entry::Status(Box::new(*s)))
    }

    pub fn look(&self, now_ns: u64, look: &Look) -> anyhow::Result<()> {
        self.send(Entry::Look(now_ns, look.clone()))
    }

    pub fn attach(&self, name: &str, media_type: &str, data: &[u8]) -> anyhow::Result<()> {
        self.send(Entry::Attach(
            name.to_string(),
            media_type.to_string(),
            data.to_vec(),
        ))
    }

    /// Records the end of the run, waits for the writer and closes the file.
    pub fn finish(self, now_ns: u64, end: &RunEnd) -> anyhow::Result<PathBuf> {
        let _ = self.end_tx.send((now_ns, end.clone()));
        drop(self.tx);
        match self.handle.join() {
            Ok(result) => result,
            Err(_) => bail!("the recording's writer thread panicked"),
        }
    }
}

/// A message read back from a recording, in file order (those the report is built from).
pub enum Recorded {
    World(Box<WorldState>),
    Control(Control),
    Status(AgentStatus),
    Look(Look),
    End(RunEnd),
}

/// What one channel of a recording holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelStats {
    pub messages: u64,
    pub schema_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub first_log_ns: u64,
    pub last_log_ns: u64,
    /// Every message's log time at or after the one before it.
    pub monotonic: bool,
}

/// A whole recording read back.
pub struct Recording {
    pub messages: Vec<Recorded>,
    /// By topic.
    pub channels: BTreeMap<String, ChannelStats>,
    pub attachments: BTreeMap<String, Vec<u8>>,
    pub metadata: BTreeMap<String, String>,
}

impl Recording {
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("cannot read the recording {}", path.display()))?;
        let bad = |what: &str| format!("{}: {what}", path.display());
        let mut messages = Vec::new();
        let mut channels: BTreeMap<String, ChannelStats> = BTreeMap::new();
        for message in mcap::MessageStream::new(&bytes).with_context(|| bad("not an MCAP file"))? {
            let message = message.with_context(|| bad("a damaged message"))?;
            let topic = message.channel.topic.as_str();
            let stats = channels
                .entry(topic.to_string())
                .or_insert_with(|| ChannelStats {
                    schema_name: message
                        .channel
                        .schema
                        .as_ref()
                        .map_or(String::new(), |s| s.name.clone()),
                    schema_encoding: message
                        .channel
                        .schema
                        .as_ref()
                        .map_or(String::new(), |s| s.encoding.clone()),
                    message_encoding: message.channel.message_encoding.clone(),
                    first_log_ns: message.log_time,
                    monotonic: true,
                    ..ChannelStats::default()
                });
            stats.messages += 1;
            stats.monotonic &= message.log_time >= stats.last_log_ns;
            stats.last_log_ns = message.log_time;
            let data = &message.data;
            let parse_error = || bad(&format!("a bad message on {topic}"));
            let recorded = if topic == WORLD {
                let msg: WorldMsg = serde_json::from_slice(data).with_context(parse_error)?;
                Recorded::World(Box::new(msg.to_sample().with_context(parse_error)?))
            } else if topic == LOOK {
                Recorded::Look(serde_json::from_slice(data).with_context(parse_error)?)
            } else if topic == END {
                Recorded::End(serde_json::from_slice(data).with_context(parse_error)?)
            } else if topic.starts_with("/control/") {
                let msg: ControlMsg = serde_json::from_slice(data).with_context(parse_error)?;
                Recorded::Control(msg.to_sample())
            } else if topic.starts_with("/status/") {
                let msg: StatusMsg = serde_json::from_slice(data).with_context(parse_error)?;
                Recorded::Status(msg.to_sample().with_context(parse_error)?)
            } else {
                continue; // estimates and the Foxglove views: nothing the report needs
            };
            messages.push(recorded);
        }
        let summary = mcap::Summary::read(&bytes).with_context(|| bad("no summary"))?;
        let mut attachments = BTreeMap::new();
        let mut metadata = BTreeMap::new();
        if let Some(summary) = summary {
            for index in &summary.attachment_indexes {
                let attachment = mcap::read::attachment(&bytes, index)
                    .with_context(|| bad(&format!("attachment {}", index.name)))?;
                attachments.insert(attachment.name.clone(), attachment.data.into_owned());
            }
            for index in &summary.metadata_indexes {
                let m = mcap::read::metadata(&bytes, index).with_context(|| bad("metadata"))?;
                metadata.extend(m.metadata);
            }
        }
        Ok(Self {
            messages,
            channels,
            attachments,
            metadata,
        })
    }

    pub fn attachment_json(&self, name: &str) -> Option<serde_json::Value> {
        self.attachments
            .get(name)
            .and_then(|b| serde_json::from_slice(b).ok())
    }

    pub fn faults(&self) -> anyhow::Result<Vec<FaultSpec>> {
        match self.attachments.get("faults.json") {
            Some(bytes) => Ok(serde_json::from_slice(bytes)?),
            None => bail!("the recording has no faults.json attachment"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::Outcome;
    use crate::report::RunMode;

    /// `caging report` is only honest if every recorded number reads back bit for bit: a
    /// one-ulp change can move a distance across a threshold and change the report.
    #[test]
    fn recorded_numbers_read_back_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("caging-rec-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        // Values whose shortest decimal form has 17 digits: the hard case for a float parser.
        let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut awkward = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state as f64 / u64::MAX as f64) * 10.0 - 5.0
        };
        let recorder = Recorder::create(&path, 2, 0, BTreeMap::new()).unwrap();
        let mut worlds = Vec::new();
        let mut statuses = Vec::new();
        for tick in 0..200u64 {
            let mut w = WorldState::ZERO;
            w.tick = tick;
            w.sim_time_ns = tick * 1_000_000;
            w.object_pose = Pose2 {
                x: awkward(),
                y: awkward(),
                theta: awkward(),
            };
            w.robot_count = 2;
            for r in &mut w.robots[..2] {
                r.pose = Pose2 {
                    x: awkward(),
                    y: awkward(),
                    theta: awkward(),
                };
                r.twist = Twist2 {
                    vx: awkward(),
                    vy: awkward(),
                    omega: awkward(),
                };
                r.alive = 1;
                r.present = 1;
            }
            recorder.world(&w, tick % 10 == 0).unwrap();
            worlds.push(w);
            let mut s = AgentStatus::ZERO;
            s.sequence = tick;
            s.stamp_ns = tick * 1_000_000;
            s.margin_left = awkward();
            s.margin_right = awkward();
            s.winding_margin = awkward();
            recorder.status(&s).unwrap();
            statuses.push(s);
        }
        let end = RunEnd {
            outcome: Outcome::GoalReached,
            reason: "test".into(),
            run_id: "unit".into(),
            mode: RunMode::Realtime,
            wall_time_s: awkward().abs(),
            processes: Vec::new(),
            leftover_shm: Vec::new(),
        };
        recorder.finish(200_000_000, &end).unwrap();

        let recording = Recording::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let read_worlds: Vec<&WorldState> = recording
            .messages
            .iter()
            .filter_map(|m| match m {
                Recorded::World(w) => Some(w.as_ref()),
                _ => None,
            })
            .collect();
        let read_statuses: Vec<&AgentStatus> = recording
            .messages
            .iter()
            .filter_map(|m| match m {
                Recorded::Status(s) => Some(s),
                _ => None,
            })
            .collect();
        assert_eq!(read_worlds.len(), worlds.len());
        assert_eq!(read_statuses.len(), statuses.len());
        let bits = |p: &Pose2| [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()];
        for (read, written) in read_worlds.iter().zip(&worlds) {
            assert_eq!(bits(&read.object_pose), bits(&written.object_pose));
            for (a, b) in read.robots().iter().zip(written.robots()) {
                assert_eq!(bits(&a.pose), bits(&b.pose), "tick {}", written.tick);
                assert_eq!(a.twist.vx.to_bits(), b.twist.vx.to_bits());
                assert_eq!(a.twist.omega.to_bits(), b.twist.omega.to_bits());
            }
        }
        for (read, written) in read_statuses.iter().zip(&statuses) {
            assert_eq!(read.margin_left.to_bits(), written.margin_left.to_bits());
            assert_eq!(read.margin_right.to_bits(), written.margin_right.to_bits());
            assert_eq!(
                read.winding_margin.to_bits(),
                written.winding_margin.to_bits()
            );
        }
        let read_end = recording
            .messages
            .iter()
            .find_map(|m| match m {
                Recorded::End(e) => Some(e),
                _ => None,
            })
            .unwrap();
        assert_eq!(read_end.wall_time_s.to_bits(), end.wall_time_s.to_bits());
    }
}
