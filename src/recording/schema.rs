//! What each channel's messages look like: the recorded types themselves where they can be
//! written as they are, small wrappers where a message adds to them, and Foxglove's pose
//! messages. Every schema is `schemars::schema_for!` of the type written.

use caging_runtime::{AgentStatus, Pose2};
use schemars::generate::SchemaSettings;
use schemars::transform::{Transform, transform_subschemas};
use schemars::{JsonSchema, Schema};
use serde::Serialize;

/// The JSON schema of `T`, titled `name` (the MCAP schema's name, which Foxglove matches on).
///
/// Lean: every byte of a schema is stored twice in the file, once uncompressed. So without
/// schemars' `format` keywords (`uint64`, `double`: not JSON Schema formats, and ignored by
/// Foxglove), the `$schema` line and the doc comments (`description`; the types' documentation
/// is in the source).
pub(super) fn schema_of<T: JsonSchema>(name: &str) -> anyhow::Result<Vec<u8>> {
    let settings = SchemaSettings::draft2020_12()
        .with(|s| s.meta_schema = None)
        .with_transform(Lean);
    let mut schema = settings.into_generator().into_root_schema_for::<T>();
    schema.insert("title".to_string(), name.into());
    Ok(serde_json::to_vec(&schema)?)
}

/// Drops every `format` and `description` keyword of a schema.
#[derive(Debug, Clone)]
struct Lean;

impl Transform for Lean {
    fn transform(&mut self, schema: &mut Schema) {
        schema.remove("format");
        schema.remove("description");
        transform_subschemas(self, schema);
    }
}

/// An agent's status as recorded: the sample's fields and its mode's name, for reading the
/// recording (the name is not read back: the reader takes the sample's fields only).
#[derive(Serialize, JsonSchema)]
pub(super) struct StatusMessage<'a> {
    #[serde(flatten)]
    pub status: &'a AgentStatus,
    pub mode_name: &'static str,
}

impl<'a> StatusMessage<'a> {
    pub fn new(status: &'a AgentStatus) -> Self {
        Self {
            status,
            mode_name: caging_core::Mode::from_u8(status.mode).map_or("unknown", |m| m.as_str()),
        }
    }
}

/// The frame Foxglove draws the poses in.
const FRAME: &str = "world";

/// `foxglove.Time`.
#[derive(Serialize, JsonSchema)]
pub(super) struct Time {
    sec: u64,
    nsec: u32,
}

impl Time {
    fn from_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `foxglove.Vector3`.
#[derive(Serialize, JsonSchema)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Serialize, JsonSchema)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

/// `foxglove.Pose`: a planar pose lifted to 3D (z = 0, turned about the z axis).
#[derive(Serialize, JsonSchema)]
pub(super) struct Pose {
    position: Vector3,
    orientation: Quaternion,
}

impl From<&Pose2> for Pose {
    fn from(p: &Pose2) -> Self {
        let half = p.theta / 2.0;
        Self {
            position: Vector3 {
                x: p.x,
                y: p.y,
                z: 0.0,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: half.sin(),
                w: half.cos(),
            },
        }
    }
}

/// `foxglove.PoseInFrame`: the object.
#[derive(Serialize, JsonSchema)]
pub(super) struct PoseInFrame {
    timestamp: Time,
    frame_id: &'static str,
    pose: Pose,
}

impl PoseInFrame {
    pub fn new(since_start_ns: u64, pose: &Pose2) -> Self {
        Self {
            timestamp: Time::from_ns(since_start_ns),
            frame_id: FRAME,
            pose: pose.into(),
        }
    }
}

/// `foxglove.PosesInFrame`: the robots.
#[derive(Serialize, JsonSchema)]
pub(super) struct PosesInFrame {
    timestamp: Time,
    frame_id: &'static str,
    poses: Vec<Pose>,
}

impl PosesInFrame {
    pub fn new<'a>(since_start_ns: u64, poses: impl Iterator<Item = &'a Pose2>) -> Self {
        Self {
            timestamp: Time::from_ns(since_start_ns),
            frame_id: FRAME,
            poses: poses.map(Pose::from).collect(),
        }
    }
}
