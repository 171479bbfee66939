use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use caging_runtime::{AgentStatus, Control, Estimate, MAX_ROBOTS, Pose2, Twist2, WorldState};
use serde_json::Value;

use foxglove::prost_types::field_descriptor_proto::{Label, Type};
use foxglove::prost_types::{DescriptorProto, FileDescriptorSet};
use prost::Message as _;

use super::schema::EndMessage;
use super::{END, LOG, Recorder, Recording, RecordingSetup, SCENE, TF, proto};
use crate::observation::{Look, Observation, RunEnd};
use crate::report::{Outcome, ProcessEntry, RunMode};

/// A folder of this test's own, removed when the test ends.
struct TempDir(PathBuf);

impl TempDir {
    fn new(test: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("caging-rec-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn file(&self) -> PathBuf {
        self.0.join("run.mcap")
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Values whose shortest decimal form has 17 digits: the hard case for a float parser.
struct Awkward(u64);

impl Awkward {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 as f64 / u64::MAX as f64) * 10.0 - 5.0
    }

    fn pose(&mut self) -> Pose2 {
        Pose2::new(self.next(), self.next(), self.next())
    }
}

fn end(wall_time_s: f64) -> RunEnd {
    RunEnd {
        outcome: Outcome::GoalReached,
        reason: "test".into(),
        run_id: "unit".into(),
        mode: RunMode::Realtime,
        wall_time_s,
        processes: vec![ProcessEntry {
            name: "world-sim".into(),
            pid: 42,
            exit: "exit status: 0".into(),
        }],
        leftover_shm: Vec::new(),
    }
}

const ROBOTS: usize = 3;
const MONITOR_EVERY: u64 = 10;

/// One look of a realtime run at `now_ns`: its begin, a fault at the first one, a world state,
/// one estimate, status and control per robot, its end.
fn one_look(now_ns: u64, tick: u64, values: &mut Awkward) -> Vec<Observation> {
    let mut observations = vec![Observation::Look {
        now_ns,
        look: Look::Begin { now_ns },
    }];
    if tick == 0 {
        observations.push(Observation::Look {
            now_ns,
            look: Look::FaultInjected {
                fault: 0,
                target: "robot-1".into(),
                running: vec![true, false, true],
            },
        });
    }
    let mut w = WorldState::ZERO;
    w.tick = tick;
    w.sim_time_ns = tick * 1_000_000;
    w.truth_stamp_ns = now_ns - 500;
    w.object_pose = values.pose();
    w.object_twist = Twist2 {
        vx: values.next(),
        vy: values.next(),
        omega: values.next(),
    };
    w.robot_count = ROBOTS as u32;
    for r in &mut w.robots[..ROBOTS] {
        r.pose = values.pose();
        r.twist.omega = values.next();
        r.alive = 1;
        r.present = 1;
    }
    observations.push(Observation::World(Box::new(w)));
    for i in 0..ROBOTS {
        let mut e = Estimate::ZERO;
        e.robot_id = i as u32;
        e.robot_count = ROBOTS as u32;
        e.sequence = tick;
        e.publish_stamp_ns = now_ns - 300;
        e.own_pose = values.pose();
        e.object_pose = values.pose();
        e.object_theta_bound = values.next().abs();
        e.teammates[..ROBOTS].fill_with(|| values.pose());
        e.teammate_valid[..ROBOTS].fill(1);
        observations.push(Observation::Estimate(Box::new(e)));
        let mut s = AgentStatus::ZERO;
        s.robot_id = i as u32;
        s.sequence = tick;
        s.stamp_ns = now_ns - 200;
        s.mode = 2;
        s.margin_left = values.next();
        s.margin_right = values.next();
        s.winding_margin = values.next();
        s.loop_stats.compute_ns_max = 12_345;
        s.alive_view[..ROBOTS].fill(1);
        observations.push(Observation::Status(s));
        let mut c = Control::ZERO;
        c.robot_id = i as u32;
        c.sequence = tick;
        c.publish_stamp_ns = now_ns - 100;
        c.command = Twist2 {
            vx: values.next(),
            vy: values.next(),
            omega: values.next(),
        };
        observations.push(Observation::Control(c));
    }
    observations.push(Observation::Look {
        now_ns,
        look: Look::End {
            running: vec![true, false, true],
        },
    });
    observations
}

/// The built-in scenario: three robots, a 1 kHz world, monitored every tenth tick.
fn scenario() -> caging_runtime::ResolvedScenario {
    let resolved = caging_runtime::Scenario::builtin_default()
        .resolve()
        .unwrap();
    assert_eq!(resolved.robot_count(), ROBOTS);
    assert_eq!(crate::monitor::monitor_every(&resolved), MONITOR_EVERY);
    resolved
}

fn recorder(path: &Path, start_ns: u64) -> Recorder {
    Recorder::create(RecordingSetup {
        path,
        resolved: &scenario(),
        start_ns,
        lockstep: false,
        metadata: BTreeMap::new(),
        live: None,
    })
    .unwrap()
}

/// A realtime-like run: stamps on a monotonic clock far from 0, the epoch its start.
fn record(path: &Path, looks: u64, values: &mut Awkward) -> Vec<Observation> {
    let epoch_ns = 7_000_000_000_123;
    let recorder = recorder(path, epoch_ns);
    let mut observations = Vec::new();
    for tick in 0..looks {
        let now_ns = epoch_ns + 1_000 + tick * 1_000_003;
        observations.extend(one_look(now_ns, tick, values));
    }
    observations.push(Observation::End {
        now_ns: epoch_ns + looks * 1_000_003 + 77,
        end: end(values.next().abs()),
    });
    for observation in &observations {
        recorder.observe(observation).unwrap();
    }
    recorder
        .attach("faults.json", "application/json", b"[]")
        .unwrap();
    recorder.finish().unwrap();
    observations
}

#[test]
fn every_observation_reads_back_as_it_was_observed_in_the_same_order() {
    let dir = TempDir::new("order");
    let written = record(&dir.file(), 25, &mut Awkward(0x1234_5678_9ABC_DEF1));
    let recording = Recording::read(&dir.file()).unwrap();
    assert_eq!(recording.observations.len(), written.len());
    for (k, (read, written)) in recording.observations.iter().zip(&written).enumerate() {
        assert_eq!(read, written, "observation {k}");
    }
    assert_eq!(recording.end(), Some(&end_of(&written)));
    assert_eq!(recording.faults().unwrap(), Vec::new());
}

fn end_of(observations: &[Observation]) -> RunEnd {
    match observations.last() {
        Some(Observation::End { end, .. }) => end.clone(),
        _ => panic!("no end"),
    }
}

/// `caging report` is only honest if every recorded number reads back bit for bit: a
/// one-ulp change can move a distance across a threshold and change the report.
#[test]
fn recorded_numbers_read_back_bit_for_bit() {
    let dir = TempDir::new("bits");
    let written = record(&dir.file(), 200, &mut Awkward(0x9E37_79B9_7F4A_7C15));
    let recording = Recording::read(&dir.file()).unwrap();
    let bits = |p: &Pose2| [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()];
    let mut compared = 0;
    for (read, written) in recording.observations.iter().zip(&written) {
        match (read, written) {
            (Observation::World(a), Observation::World(b)) => {
                assert_eq!(bits(&a.object_pose), bits(&b.object_pose));
                for (a, b) in a.robots.iter().zip(&b.robots) {
                    assert_eq!(bits(&a.pose), bits(&b.pose), "tick {}", b.pose.x);
                    assert_eq!(a.twist.omega.to_bits(), b.twist.omega.to_bits());
                }
                compared += 1;
            }
            (Observation::Estimate(a), Observation::Estimate(b)) => {
                for (a, b) in a.teammates.iter().zip(&b.teammates) {
                    assert_eq!(bits(a), bits(b));
                }
                assert_eq!(
                    a.object_theta_bound.to_bits(),
                    b.object_theta_bound.to_bits()
                );
                compared += 1;
            }
            (Observation::Status(a), Observation::Status(b)) => {
                assert_eq!(a.margin_left.to_bits(), b.margin_left.to_bits());
                assert_eq!(a.margin_right.to_bits(), b.margin_right.to_bits());
                assert_eq!(a.winding_margin.to_bits(), b.winding_margin.to_bits());
                compared += 1;
            }
            (Observation::Control(a), Observation::Control(b)) => {
                assert_eq!(a.command.vx.to_bits(), b.command.vx.to_bits());
                assert_eq!(a.command.omega.to_bits(), b.command.omega.to_bits());
                compared += 1;
            }
            (Observation::End { end: a, .. }, Observation::End { end: b, .. }) => {
                assert_eq!(a.wall_time_s.to_bits(), b.wall_time_s.to_bits());
                compared += 1;
            }
            (Observation::Look { .. }, Observation::Look { .. }) => {}
            (read, written) => panic!("read {read:?} where {written:?} was written"),
        }
    }
    assert_eq!(compared, 200 * (1 + 3 * ROBOTS) + 1);
}

/// The messages of one topic, decoded as the SDK's protobuf message `T`.
fn decoded<T: foxglove::Decode>(file: &Path, topic: &str) -> Vec<T> {
    let bytes = std::fs::read(file).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic)
        .map(|m| {
            let schema = m.channel.schema.as_ref().expect("a schema");
            assert_eq!(
                (
                    schema.encoding.as_str(),
                    m.channel.message_encoding.as_str()
                ),
                ("protobuf", "protobuf"),
                "{topic}"
            );
            T::decode(&m.data[..]).unwrap_or_else(|e| panic!("{topic}: {e}"))
        })
        .collect()
}

#[test]
fn the_frames_move_fifty_times_a_second_and_the_scene_is_drawn_ten_times() {
    use foxglove::messages::{FrameTransforms, SceneUpdate};
    let dir = TempDir::new("foxglove");
    let written = record(&dir.file(), 250, &mut Awkward(5));
    let recording = Recording::read(&dir.file()).unwrap();
    // A 1 kHz world: frames on ticks 0, 20, ..., 240; the scene on 0, 100 and 200.
    assert_eq!(recording.channels[TF].messages, 13);
    assert_eq!(
        recording.channels[TF].schema_name,
        "foxglove.FrameTransforms"
    );
    assert_eq!(recording.channels[SCENE].messages, 3);
    assert_eq!(
        recording.channels[SCENE].schema_name,
        "foxglove.SceneUpdate"
    );

    let first_world = written
        .iter()
        .find_map(|o| match o {
            Observation::World(w) => Some(w.clone()),
            _ => None,
        })
        .unwrap();
    let transforms: Vec<FrameTransforms> = decoded(&dir.file(), TF);
    let frames = &transforms[0].transforms;
    let children: Vec<&str> = frames.iter().map(|t| t.child_frame_id.as_str()).collect();
    assert_eq!(children, ["object", "robot-0", "robot-1", "robot-2"]);
    assert!(frames.iter().all(|t| t.parent_frame_id == "world"));
    let robot_1 = frames[2].translation.unwrap();
    assert_eq!(
        (robot_1.x, robot_1.y),
        (first_world.robots[1].pose.x, first_world.robots[1].pose.y)
    );
    let turn = frames[0].rotation.unwrap();
    let theta = 2.0 * turn.z.atan2(turn.w);
    assert!(
        (theta - first_world.object_pose.theta).rem_euclid(std::f64::consts::TAU) < 1e-9
            || (first_world.object_pose.theta - theta).rem_euclid(std::f64::consts::TAU) < 1e-9
    );

    let scenes: Vec<SceneUpdate> = decoded(&dir.file(), SCENE);
    let ids: Vec<&str> = scenes[0].entities.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(
        ids,
        [
            "object",
            "robot-0",
            "c_obstacle/robot-0",
            "robot-1",
            "c_obstacle/robot-1",
            "robot-2",
            "c_obstacle/robot-2",
            "closure_region",
            "goal"
        ]
    );
    let object = &scenes[0].entities[0];
    assert_eq!(object.frame_id, "object");
    assert!(object.frame_locked, "the object moves with its frame");
    assert_eq!(object.triangles[0].points.len(), 3, "the triangle, filled");
    // The statuses say MaintainClosure (mode 2): every robot is drawn in its colour.
    let colour = super::scene::mode_colour(Some(caging_core::Mode::MaintainClosure));
    let robot = &scenes[1].entities[1];
    assert_eq!(robot.triangles[0].color, Some(colour));
    assert!(
        robot.texts[0].text.contains("MaintainClosure"),
        "{:?}",
        robot.texts
    );
    // A C-obstacle of a rectangle and a triangle: the hull of 12 vertex differences.
    let obstacle = &scenes[1].entities[2];
    assert_eq!(obstacle.frame_id, "world");
    let corners = obstacle.lines[0].points.len();
    assert!((3..=7).contains(&corners), "{corners} corners");
}

#[test]
fn the_launchers_log_holds_the_faults_the_mode_changes_and_the_end() {
    use foxglove::messages::Log;
    let dir = TempDir::new("log");
    record(&dir.file(), 3, &mut Awkward(11));
    let lines: Vec<String> = decoded::<Log>(&dir.file(), LOG)
        .into_iter()
        .map(|l| l.message)
        .collect();
    assert_eq!(
        lines[..4],
        [
            "fault 0 injected into robot-1",
            "robot-0: none -> MaintainClosure",
            "robot-1: none -> MaintainClosure",
            "robot-2: none -> MaintainClosure",
        ]
    );
    assert!(
        lines[4].starts_with("run unit ended: goal_reached (test)"),
        "{lines:?}"
    );
    assert_eq!(lines.len(), 5);
}

#[test]
fn log_times_are_on_the_wall_clock() {
    let dir = TempDir::new("wall");
    let before = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    record(&dir.file(), 30, &mut Awkward(3));
    let recording = Recording::read(&dir.file()).unwrap();
    for (topic, channel) in &recording.channels {
        // The run's stamps span 30 ms from its start, which was after `before`.
        assert!(
            channel.first_log_ns >= before && channel.last_log_ns < before + 60_000_000_000,
            "{topic}: {} not near {before}",
            channel.first_log_ns
        );
        assert!(channel.monotonic, "{topic}");
    }
    assert!(recording.metadata.contains_key("start_time_utc"));
}

#[test]
fn start_times_read_as_utc_dates() {
    use super::write::rfc3339_utc;
    assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00Z");
    assert_eq!(
        rfc3339_utc((1_797_292_800 + 3_723) * 1_000_000_000 + 999),
        "2026-12-15T01:02:03Z"
    );
    assert_eq!(
        rfc3339_utc((951_782_400 + 86_399) * 1_000_000_000),
        "2000-02-29T23:59:59Z"
    );
}

#[test]
fn a_recording_finished_without_its_end_is_closed_readable_and_the_finish_fails() {
    let dir = TempDir::new("no-end");
    let recorder = recorder(&dir.file(), 0);
    for observation in one_look(1_000_000, 0, &mut Awkward(9)) {
        recorder.observe(&observation).unwrap();
    }
    let error = recorder.finish().unwrap_err().to_string();
    assert!(error.contains("without its end"), "{error}");
    let recording = Recording::read(&dir.file()).unwrap();
    assert!(recording.end().is_none());
    assert_eq!(recording.observations.len(), 2 + 1 + 3 * ROBOTS + 1);
}

/// What in `value` breaks `schema` (the JSON Schema subset schemars writes: `$ref` into
/// `$defs`, `type`, `properties`, `required`, `items`, `maxItems`, `minimum`, `maximum`,
/// `const`, `enum`, `oneOf`, `anyOf`). Stricter than JSON Schema in one point: an object may
/// hold no property its schema does not list, so a field missing from the schema shows up.
fn violations(root: &Value, schema: &Value, value: &Value, at: &str, out: &mut Vec<String>) {
    if schema == &Value::Bool(true) {
        return;
    }
    let Some(schema) = schema.as_object() else {
        out.push(format!("{at}: schema {schema} is not an object"));
        return;
    };
    if let Some(reference) = schema.get("$ref").and_then(Value::as_str) {
        let name = reference.strip_prefix("#/$defs/").unwrap_or(reference);
        match root.get("$defs").and_then(|d| d.get(name)) {
            Some(target) => violations(root, target, value, at, out),
            None => out.push(format!("{at}: unresolved {reference}")),
        }
    }
    if let Some(types) = schema.get("type") {
        let names: Vec<&str> = match types {
            Value::Array(list) => list.iter().filter_map(Value::as_str).collect(),
            other => other.as_str().into_iter().collect(),
        };
        let fits = names.iter().any(|name| match *name {
            "integer" => value.is_i64() || value.is_u64(),
            "number" => value.is_number(),
            "string" => value.is_string(),
            "boolean" => value.is_boolean(),
            "array" => value.is_array(),
            "object" => value.is_object(),
            "null" => value.is_null(),
            _ => false,
        });
        if !fits {
            out.push(format!("{at}: {value} is not of type {types}"));
        }
    }
    if let Some(constant) = schema.get("const")
        && constant != value
    {
        out.push(format!("{at}: {value} is not {constant}"));
    }
    if let Some(options) = schema.get("enum").and_then(Value::as_array)
        && !options.contains(value)
    {
        out.push(format!("{at}: {value} is not one of {options:?}"));
    }
    if let (Some(min), Some(v)) = (
        schema.get("minimum").and_then(Value::as_f64),
        value.as_f64(),
    ) && v < min
    {
        out.push(format!("{at}: {v} < minimum {min}"));
    }
    if let (Some(max), Some(v)) = (
        schema.get("maximum").and_then(Value::as_f64),
        value.as_f64(),
    ) && v > max
    {
        out.push(format!("{at}: {v} > maximum {max}"));
    }
    if let Some(array) = value.as_array() {
        if let Some(max) = schema.get("maxItems").and_then(Value::as_u64)
            && array.len() as u64 > max
        {
            out.push(format!("{at}: {} items, at most {max}", array.len()));
        }
        if let Some(items) = schema.get("items") {
            for (i, item) in array.iter().enumerate() {
                violations(root, items, item, &format!("{at}[{i}]"), out);
            }
        }
    }
    if let Some(object) = value.as_object() {
        if let Some(properties) = schema.get("properties").and_then(Value::as_object) {
            for (key, item) in object {
                match properties.get(key) {
                    Some(property) => violations(root, property, item, &format!("{at}.{key}"), out),
                    None => out.push(format!("{at}.{key}: not in the schema")),
                }
            }
        }
        for key in schema
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            if let Some(key) = key.as_str()
                && !object.contains_key(key)
            {
                out.push(format!("{at}.{key}: required, missing"));
            }
        }
    }
    for (keyword, exactly_one) in [("oneOf", true), ("anyOf", false)] {
        if let Some(branches) = schema.get(keyword).and_then(Value::as_array) {
            let fitting = branches
                .iter()
                .filter(|branch| {
                    let mut found = Vec::new();
                    violations(root, branch, value, at, &mut found);
                    found.is_empty()
                })
                .count();
            if fitting == 0 || (exactly_one && fitting > 1) {
                out.push(format!(
                    "{at}: {value} fits {fitting} branches of {keyword}"
                ));
            }
        }
    }
}

fn schema_violations(schema: &Value, value: &Value) -> Vec<String> {
    let mut out = Vec::new();
    violations(schema, schema, value, "", &mut out);
    out
}

/// What in protobuf message `bytes` does not fit the innermost message of `scope` (nested
/// types resolved from the inside out, as protobuf resolves relative names): a field number
/// the schema lacks, a wire type its type cannot have, an enum value it does not list.
fn proto_violations(scope: &[&DescriptorProto], mut bytes: &[u8], at: &str, out: &mut Vec<String>) {
    fn varint(b: &mut &[u8]) -> Option<u64> {
        let mut value = 0u64;
        for k in 0..10 {
            let (&byte, rest) = b.split_first()?;
            *b = rest;
            value |= u64::from(byte & 0x7f) << (7 * k);
            if byte & 0x80 == 0 {
                return Some(value);
            }
        }
        None
    }
    fn take<'a>(b: &mut &'a [u8], n: usize) -> Option<&'a [u8]> {
        let (head, rest) = (b.get(..n)?, b.get(n..)?);
        *b = rest;
        Some(head)
    }
    let message = scope.last().unwrap();
    while !bytes.is_empty() {
        let Some(key) = varint(&mut bytes) else {
            return out.push(format!("{at}: a damaged key"));
        };
        let (number, wire) = ((key >> 3) as i32, key & 7);
        let Some(field) = message.field.iter().find(|f| f.number() == number) else {
            return out.push(format!("{at}: field {number} is not in {}", message.name()));
        };
        let at = format!("{at}.{}", field.name());
        let expected = match field.r#type() {
            Type::Double | Type::Fixed64 | Type::Sfixed64 => 1,
            Type::Float | Type::Fixed32 | Type::Sfixed32 => 5,
            Type::String | Type::Bytes | Type::Message | Type::Group => 2,
            _ => 0,
        };
        let packed = wire == 2 && expected != 2 && field.label() == Label::Repeated;
        if wire != expected && !packed {
            return out.push(format!("{at}: wire type {wire}, its type has {expected}"));
        }
        let value = match wire {
            0 => varint(&mut bytes).map(|v| v.to_le_bytes().to_vec()),
            1 => take(&mut bytes, 8).map(<[u8]>::to_vec),
            5 => take(&mut bytes, 4).map(<[u8]>::to_vec),
            _ => varint(&mut bytes).and_then(|n| take(&mut bytes, n as usize).map(<[u8]>::to_vec)),
        };
        let Some(value) = value else {
            return out.push(format!("{at}: truncated"));
        };
        let name = field.type_name();
        match field.r#type() {
            Type::Message => {
                let nested = scope
                    .iter()
                    .rev()
                    .find_map(|m| m.nested_type.iter().find(|n| n.name() == name));
                match nested {
                    Some(nested) => {
                        let inner: Vec<&DescriptorProto> =
                            scope.iter().copied().chain([nested]).collect();
                        proto_violations(&inner, &value, &at, out);
                    }
                    None => out.push(format!("{at}: no message type {name}")),
                }
            }
            Type::Enum if !packed => {
                let values = scope
                    .iter()
                    .rev()
                    .find_map(|m| m.enum_type.iter().find(|e| e.name() == name));
                let v = u64::from_le_bytes(value.try_into().unwrap()) as i32;
                if !values.is_some_and(|e| e.value.iter().any(|x| x.number() == v)) {
                    out.push(format!("{at}: {v} is not a value of {name}"));
                }
            }
            _ => {}
        }
    }
}

/// The violations of `bytes` against a channel's protobuf schema (its top-level message).
fn schema_violations_proto(schema: &[u8], bytes: &[u8]) -> Vec<String> {
    let set = FileDescriptorSet::decode(schema).unwrap();
    let mut out = Vec::new();
    proto_violations(&[&set.file[0].message_type[0]], bytes, "", &mut out);
    out
}

#[test]
fn every_recorded_message_fits_its_channels_schema() {
    let dir = TempDir::new("schemas");
    record(&dir.file(), 12, &mut Awkward(77));
    let bytes = std::fs::read(dir.file()).unwrap();
    let mut checked: BTreeMap<String, u64> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let topic = &message.channel.topic;
        let schema = message
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        let found = if [SCENE, TF, LOG].contains(&topic.as_str()) {
            assert_eq!(schema.encoding, "protobuf", "{topic}");
            continue; // the SDK's own messages; decoded in the tests above
        } else if schema.encoding == "protobuf" {
            assert_eq!(message.channel.message_encoding, "protobuf", "{topic}");
            schema_violations_proto(&schema.data, &message.data)
        } else {
            assert_eq!(schema.encoding, "jsonschema", "{topic}");
            let schema: Value = serde_json::from_slice(&schema.data).unwrap();
            let value: Value = serde_json::from_slice(&message.data).unwrap();
            schema_violations(&schema, &value)
        };
        assert!(found.is_empty(), "{topic}:\n{}", found.join("\n"));
        *checked.entry(topic.clone()).or_default() += 1;
    }
    // Every caging channel was checked (three robots: three of each per-robot channel).
    assert_eq!(checked.len(), 3 + 3 * ROBOTS, "{checked:?}");
    assert_eq!(checked[END], 1);
}

#[test]
fn the_protobuf_schema_check_catches_a_message_that_breaks_it() {
    use foxglove::Encode;
    let schema = super::wire::proto3_schema::<proto::WorldState>();
    let mut w = WorldState::ZERO;
    w.robot_count = 2;
    w.robots[1].alive = 1;
    let mut good = Vec::new();
    proto::WorldState::from(&w).encode(&mut good).unwrap();
    assert_eq!(
        schema_violations_proto(&schema.data, &good),
        Vec::<String>::new()
    );
    // Field 40 does not exist; field 1 (tick) sent as a string; a robot (field 8) whose
    // `alive` (field 3) is a double.
    let unknown = [good.clone(), vec![0xc0, 0x02, 1]].concat();
    let wrong_wire = [good.clone(), vec![1 << 3 | 2, 1, b'x']].concat();
    let robot = [3 << 3 | 1, 0, 0, 0, 0, 0, 0, 0, 0];
    let nested = [good, vec![8 << 3 | 2, robot.len() as u8], robot.to_vec()].concat();
    for (broken, expected) in [
        (unknown, "field 40 is not in WorldState"),
        (wrong_wire, ".tick: wire type 2"),
        (nested, ".robots.alive: wire type 1"),
    ] {
        let found = schema_violations_proto(&schema.data, &broken).join("\n");
        assert!(found.contains(expected), "{expected:?} not in:\n{found}");
    }
}

#[test]
fn the_end_schema_catches_a_message_that_breaks_it() {
    let schema: Value =
        serde_json::from_slice(&super::schema::schema_of::<EndMessage>("caging.RunEnd").unwrap())
            .unwrap();
    let good = serde_json::to_value(EndMessage {
        now_ns: 5,
        end: end(1.5),
    })
    .unwrap();
    assert_eq!(schema_violations(&schema, &good), Vec::<String>::new());

    let mut wrong_type = good.clone();
    wrong_type["end"]["wall_time_s"] = "long".into();
    let mut missing = good.clone();
    missing.as_object_mut().unwrap().remove("now_ns");
    let mut unknown = good.clone();
    unknown["end"]["processes"][0]["colour"] = "red".into();
    let mut not_an_outcome = good;
    not_an_outcome["end"]["outcome"] = "won".into();
    for (broken, expected) in [
        (wrong_type, ".end.wall_time_s"),
        (missing, ".now_ns: required"),
        (unknown, ".end.processes[0].colour: not in the schema"),
        (not_an_outcome, ".end.outcome"),
    ] {
        let found = schema_violations(&schema, &broken).join("\n");
        assert!(found.contains(expected), "{expected:?} not in:\n{found}");
    }
}

#[test]
fn more_robots_than_a_sample_holds_are_refused_on_reading() {
    let mut w = proto::WorldState::from(&WorldState::ZERO);
    w.robots = vec![proto::RobotTruth::default(); MAX_ROBOTS + 1];
    let error = caging_runtime::WorldState::try_from(w).unwrap_err();
    assert_eq!(
        error.to_string(),
        format!(
            "robots: {} elements, at most {MAX_ROBOTS} fit",
            MAX_ROBOTS + 1
        )
    );
}

#[test]
fn a_recording_whose_world_states_are_json_is_refused_by_name() {
    let dir = TempDir::new("json");
    let file = std::fs::File::create(dir.file()).unwrap();
    let mut writer = mcap::Writer::new(std::io::BufWriter::new(file)).unwrap();
    let schema = writer
        .add_schema("caging.WorldState", "jsonschema", b"{}")
        .unwrap();
    let channel = writer
        .add_channel(schema, "/world_state", "json", &BTreeMap::new())
        .unwrap();
    let header = mcap::records::MessageHeader {
        channel_id: channel,
        sequence: 0,
        log_time: 1,
        publish_time: 1,
    };
    writer
        .write_to_known_channel(&header, b"{\"tick\":0}")
        .unwrap();
    writer.finish().unwrap();
    drop(writer);
    let error = Recording::read(&dir.file())
        .err()
        .expect("refused")
        .to_string();
    assert!(
        error.contains("/world_state is encoded as \"json\"; this version reads protobuf"),
        "{error}"
    );
}
