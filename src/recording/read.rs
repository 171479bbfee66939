//! Reading `run.mcap` back: the observations in file order, for `caging report`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, bail};
use serde::de::DeserializeOwned;

use super::proto;
use super::schema::EndMessage;
use super::wire::decode;
use super::{CONTROL_PREFIX, END, ESTIMATE_PREFIX, LOOK, STATUS_PREFIX, WORLD};
use crate::faults::FaultSpec;
use crate::observation::{Observation, RunEnd};

/// The channels of the launcher's observations (the others are Foxglove views).
fn is_caging_channel(topic: &str) -> bool {
    [WORLD, LOOK, END].contains(&topic)
        || [ESTIMATE_PREFIX, CONTROL_PREFIX, STATUS_PREFIX]
            .iter()
            .any(|prefix| topic.starts_with(prefix))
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
    /// Everything the launcher observed, in the order it did (the Foxglove views, `/scene`,
    /// `/tf` and `/log`, are not observations and are left out).
    pub observations: Vec<Observation>,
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
        let summary = mcap::Summary::read(&bytes).with_context(|| bad("not an MCAP file"))?;
        let mut attachments = BTreeMap::new();
        let mut metadata = BTreeMap::new();
        if let Some(summary) = &summary {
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
        let mut observations = Vec::new();
        let mut channels: BTreeMap<String, ChannelStats> = BTreeMap::new();
        for message in mcap::MessageStream::new(&bytes).with_context(|| bad("not an MCAP file"))? {
            let message = message.with_context(|| bad("a damaged message"))?;
            let topic = message.channel.topic.as_str();
            let schema = message.channel.schema.as_ref();
            let stats = channels
                .entry(topic.to_string())
                .or_insert_with(|| ChannelStats {
                    schema_name: schema.map_or(String::new(), |s| s.name.clone()),
                    schema_encoding: schema.map_or(String::new(), |s| s.encoding.clone()),
                    message_encoding: message.channel.message_encoding.clone(),
                    first_log_ns: message.log_time,
                    monotonic: true,
                    ..ChannelStats::default()
                });
            stats.messages += 1;
            stats.monotonic &= message.log_time >= stats.last_log_ns;
            stats.last_log_ns = message.log_time;
            let data = &message.data;
            let bad_message = || format!("a bad message on {topic}");
            let protobuf = message.channel.message_encoding == "protobuf";
            if !protobuf && topic != END && is_caging_channel(topic) {
                bail!(
                    "{}: {topic} is encoded as {:?}; this version reads protobuf (the JSON \
                     recordings of earlier versions need the version that wrote them)",
                    path.display(),
                    message.channel.message_encoding
                );
            }
            let observation = if topic == WORLD {
                let w = decode::<proto::WorldState>(data).and_then(TryInto::try_into);
                Observation::World(Box::new(w.with_context(bad_message)?))
            } else if topic == LOOK {
                let look =
                    decode::<proto::LauncherLook>(data).and_then(proto::LauncherLook::into_look);
                let (now_ns, look) = look.with_context(bad_message)?;
                Observation::Look { now_ns, look }
            } else if topic == END {
                let EndMessage { now_ns, end } =
                    serde_json::from_slice(data).with_context(bad_message)?;
                Observation::End { now_ns, end }
            } else if topic.starts_with(ESTIMATE_PREFIX) {
                let e = decode::<proto::Estimate>(data).and_then(TryInto::try_into);
                Observation::Estimate(Box::new(e.with_context(bad_message)?))
            } else if topic.starts_with(CONTROL_PREFIX) {
                Observation::Control(
                    decode::<proto::Control>(data)
                        .map(Into::into)
                        .with_context(bad_message)?,
                )
            } else if topic.starts_with(STATUS_PREFIX) {
                let s = decode::<proto::AgentStatus>(data).and_then(TryInto::try_into);
                Observation::Status(s.with_context(bad_message)?)
            } else {
                continue; // the Foxglove views (scene, frames, log): nothing the report needs
            };
            observations.push(observation);
        }
        Ok(Self {
            observations,
            channels,
            attachments,
            metadata,
        })
    }

    /// How the run ended, if its end was recorded.
    pub fn end(&self) -> Option<&RunEnd> {
        self.observations.iter().rev().find_map(|o| match o {
            Observation::End { end, .. } => Some(end),
            _ => None,
        })
    }

    pub fn attachment_json(&self, name: &str) -> Option<serde_json::Value> {
        self.attachments
            .get(name)
            .and_then(|b| serde_json::from_slice(b).ok())
    }

    /// The attachment `name` read as a `T`, if the recording has it.
    pub fn attachment<T: DeserializeOwned>(&self, name: &str) -> anyhow::Result<Option<T>> {
        self.attachments
            .get(name)
            .map(|bytes| {
                serde_json::from_slice(bytes)
                    .with_context(|| format!("the recording's attachment {name}"))
            })
            .transpose()
    }

    pub fn faults(&self) -> anyhow::Result<Vec<FaultSpec>> {
        match self.attachment("faults.json")? {
            Some(faults) => Ok(faults),
            None => bail!("the recording has no faults.json attachment"),
        }
    }
}
