//! Writing `run.mcap` as the run goes.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use caging_runtime::{AgentStatus, Control, Estimate, WorldState};
use schemars::JsonSchema;
use serde::Serialize;

use super::schema::{PoseInFrame, PosesInFrame, StatusMessage, schema_of};
use super::{
    END, EPOCH_KEY, LOOK, OBJECT_POSE, ROBOT_POSES, WORLD, control_topic, estimate_topic,
    status_topic,
};
use crate::observation::{Look, Observation, RunEnd};

/// zstd level 5 rather than its default 3: the derived messages carry `robot_count` and
/// fuller schemas than the hand-written ones did (at level 3 the default run's file grew by
/// 0.2 %); level 5 makes it 4 % smaller than before, for a little more compression time on
/// the writer thread (a lockstep default run: 1.10 s of CPU instead of 1.02 s, all processes).
const ZSTD_LEVEL: u32 = 5;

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
    /// The Foxglove poses are written on every this-many-th tick (the monitored ones).
    monitor_every: u64,
    path: PathBuf,
    /// The last log time per channel: a stamp going backwards is recorded at the previous one,
    /// so every channel's log times are monotonic.
    last_log: BTreeMap<u16, u64>,
    /// The run's end was recorded.
    ended: bool,
}

impl McapWriter {
    fn create(
        path: &Path,
        robot_count: usize,
        epoch_ns: u64,
        monitor_every: u64,
        mut metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create the recording {}", path.display()))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .profile("caging");
        let mut writer = options.create(BufWriter::new(file))?;
        fn schema<T: JsonSchema>(
            writer: &mut mcap::Writer<BufWriter<std::fs::File>>,
            name: &str,
        ) -> anyhow::Result<u16> {
            Ok(writer.add_schema(name, "jsonschema", &schema_of::<T>(name)?)?)
        }
        let world_schema = schema::<WorldState>(&mut writer, "caging.WorldState")?;
        let estimate_schema = schema::<Estimate>(&mut writer, "caging.Estimate")?;
        let control_schema = schema::<Control>(&mut writer, "caging.Control")?;
        let status_schema = schema::<StatusMessage>(&mut writer, "caging.AgentStatus")?;
        let look_schema = schema::<Look>(&mut writer, "caging.LauncherLook")?;
        let end_schema = schema::<RunEnd>(&mut writer, "caging.RunEnd")?;
        let pose_schema = schema::<PoseInFrame>(&mut writer, "foxglove.PoseInFrame")?;
        let poses_schema = schema::<PosesInFrame>(&mut writer, "foxglove.PosesInFrame")?;
        let no_meta = BTreeMap::new();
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
        metadata.insert(EPOCH_KEY.to_string(), epoch_ns.to_string());
        writer.write_metadata(&mcap::records::Metadata {
            name: "caging".to_string(),
            metadata,
        })?;
        Ok(Self {
            writer,
            ids,
            sequence: 0,
            epoch_ns,
            monitor_every: monitor_every.max(1),
            path: path.to_path_buf(),
            last_log: BTreeMap::new(),
            ended: false,
        })
    }

    /// Writes `value` on `channel`, published at `stamp_ns` (recorded from the epoch).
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

    fn observe(&mut self, observation: &Observation) -> anyhow::Result<()> {
        match observation {
            // A look's and the end's stamps are never before the epoch (the run's start), so
            // their publish time gives `now_ns` back exactly.
            Observation::Look { now_ns, look } => self.write(self.ids.look, *now_ns, look),
            Observation::World(w) => self.world(w),
            Observation::Estimate(e) => self.estimate(e),
            Observation::Status(s) => self.status(s),
            Observation::Control(c) => self.control(c),
            Observation::End { now_ns, end } => {
                self.ended = true;
                self.write(self.ids.end, *now_ns, end)
            }
        }
    }

    /// A world state; on monitored ticks also the Foxglove poses.
    fn world(&mut self, w: &WorldState) -> anyhow::Result<()> {
        self.write(self.ids.world, w.truth_stamp_ns, w)?;
        if w.tick.is_multiple_of(self.monitor_every) {
            let since = w.truth_stamp_ns.saturating_sub(self.epoch_ns);
            let object = PoseInFrame::new(since, &w.object_pose);
            self.write(self.ids.object_pose, w.truth_stamp_ns, &object)?;
            let robots = PosesInFrame::new(since, w.robots().iter().map(|r| &r.pose));
            self.write(self.ids.robot_poses, w.truth_stamp_ns, &robots)?;
        }
        Ok(())
    }

    /// Samples of a robot outside the run have no channel and are not recorded.
    fn estimate(&mut self, e: &Estimate) -> anyhow::Result<()> {
        match self.ids.estimates.get(e.robot_id as usize) {
            Some(&channel) => self.write(channel, e.publish_stamp_ns, e),
            None => Ok(()),
        }
    }

    fn control(&mut self, c: &Control) -> anyhow::Result<()> {
        match self.ids.controls.get(c.robot_id as usize) {
            Some(&channel) => self.write(channel, c.publish_stamp_ns, c),
            None => Ok(()),
        }
    }

    fn status(&mut self, s: &AgentStatus) -> anyhow::Result<()> {
        match self.ids.statuses.get(s.robot_id as usize) {
            Some(&channel) => self.write(channel, s.stamp_ns, &StatusMessage::new(s)),
            None => Ok(()),
        }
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

    /// Closes the file (its summary and index make it readable), then reports a missing end.
    fn finish(mut self) -> anyhow::Result<PathBuf> {
        self.writer.finish()?;
        let mut inner = self.writer.into_inner();
        inner.flush()?;
        if !self.ended {
            bail!(
                "{}: the run ended without its end being recorded",
                self.path.display()
            );
        }
        Ok(self.path)
    }
}

/// One thing to record, handed to the writer thread (boxed: the hand-over queue holds
/// thousands, and a status is 200 bytes).
enum Entry {
    Observation(Box<Observation>),
    Attach {
        name: String,
        media_type: String,
        data: Vec<u8>,
    },
}

/// Writes `run.mcap` as the run goes, on a thread of its own so that encoding and compressing
/// never hold up the launcher's look (in lockstep the whole group waits for it). Observations
/// are written in the order the launcher made them, which is the order `caging report` replays
/// them in; nothing is dropped (the hand-over blocks when the writer falls behind).
pub struct Recorder {
    tx: crossbeam_channel::Sender<Entry>,
    handle: std::thread::JoinHandle<anyhow::Result<PathBuf>>,
}

impl Recorder {
    /// Starts recording to `path` for a run of `robot_count` robots whose stamps count from
    /// `epoch_ns`; the Foxglove poses are written on every `monitor_every`-th world tick (the
    /// ones the truth monitor checks). `metadata` is written as the file's `caging` metadata.
    pub fn create(
        path: &Path,
        robot_count: usize,
        epoch_ns: u64,
        monitor_every: u64,
        metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let mut writer = McapWriter::create(path, robot_count, epoch_ns, monitor_every, metadata)?;
        let (tx, rx) = crossbeam_channel::bounded::<Entry>(4096);
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                for entry in rx.iter() {
                    match entry {
                        Entry::Observation(observation) => writer.observe(&observation)?,
                        Entry::Attach {
                            name,
                            media_type,
                            data,
                        } => writer.attach(&name, &media_type, &data)?,
                    }
                }
                writer.finish()
            })?;
        Ok(Self { tx, handle })
    }

    fn send(&self, entry: Entry) -> anyhow::Result<()> {
        // A closed channel means the writer thread failed; `finish` reports why.
        self.tx
            .send(entry)
            .map_err(|_| anyhow::anyhow!("the recording's writer stopped (see the end of the run)"))
    }

    /// Records one observation on its channel: the recorder's only input of messages.
    pub fn observe(&self, observation: &Observation) -> anyhow::Result<()> {
        self.send(Entry::Observation(Box::new(observation.clone())))
    }

    /// Attaches a file (name, media type, contents) to the recording.
    pub fn attach(&self, name: &str, media_type: &str, data: &[u8]) -> anyhow::Result<()> {
        self.send(Entry::Attach {
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: data.to_vec(),
        })
    }

    /// Waits for the writer and closes the file. The run's end must have been observed
    /// ([`Observation::End`]); without it the file is closed all the same, and this fails.
    pub fn finish(self) -> anyhow::Result<PathBuf> {
        drop(self.tx);
        match self.handle.join() {
            Ok(result) => result,
            Err(_) => bail!("the recording's writer thread panicked"),
        }
    }
}
