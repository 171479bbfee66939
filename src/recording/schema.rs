//! The JSON channel's message (`/launcher/end`, once a run) and its schema,
//! `schemars::schema_for!` of the type written (the other channels are protobuf, see
//! [`super::proto`]).

use schemars::generate::SchemaSettings;
use schemars::transform::{Transform, transform_subschemas};
use schemars::{JsonSchema, Schema};
use serde::{Deserialize, Serialize};

use crate::observation::RunEnd;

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

/// The run's end as recorded, with its time on the run's clock.
#[derive(Serialize, Deserialize, JsonSchema)]
pub(super) struct EndMessage {
    pub now_ns: u64,
    pub end: RunEnd,
}
