//! What each JSON channel's messages look like: the recorded types themselves where they can be
//! written as they are, small wrappers where a message adds to them. Every schema is
//! `schemars::schema_for!` of the type written (the Foxglove channels carry the SDK's own
//! protobuf messages and schemas).

use caging_runtime::AgentStatus;
use schemars::generate::SchemaSettings;
use schemars::transform::{Transform, transform_subschemas};
use schemars::{JsonSchema, Schema};
use serde::{Deserialize, Serialize};

use crate::observation::{Look, RunEnd};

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

/// A launcher's look as recorded: the look and its time on the run's clock (log times are on
/// the wall clock, so the run's own time travels in the message).
#[derive(Serialize, Deserialize, JsonSchema)]
pub(super) struct LookMessage {
    pub now_ns: u64,
    pub look: Look,
}

/// The run's end as recorded, with its time on the run's clock.
#[derive(Serialize, Deserialize, JsonSchema)]
pub(super) struct EndMessage {
    pub now_ns: u64,
    pub end: RunEnd,
}
