//! The fixed-layout samples every process exchanges. Defined once, here.
//!
//! Every type is `#[repr(C)]`, holds no pointers, and spells out its padding as `_reserved`
//! fields so the layout is the same in every process (sizes are asserted in tests). Flags are
//! `u8` rather than `bool`: a byte read from shared memory may hold any value, and a `bool`
//! other than 0 or 1 would be undefined behaviour; validation rejects anything but 0 and 1.
//!
//! The samples also derive serde and a JSON schema: the recording writes them as they are
//! (docs/architecture.md, section 6). Padding is not written; the `MAX_ROBOTS` arrays are
//! written up to their last used slot ([`array_prefix`]).

use glam::DVec2;
use iceoryx2::prelude::ZeroCopySend;

pub use caging_core::MAX_ROBOTS;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A planar pose: position in metres, heading in radians.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("caging::Pose2")]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub const ZERO: Self = Self {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    pub fn position(&self) -> DVec2 {
        DVec2::new(self.x, self.y)
    }

    pub fn from_position(position: DVec2, theta: f64) -> Self {
        Self {
            x: position.x,
            y: position.y,
            theta,
        }
    }
}

/// A planar velocity: linear in m/s, angular in rad/s.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("caging::Twist2")]
pub struct Twist2 {
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
}

impl Twist2 {
    pub const ZERO: Self = Self {
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
    };

    pub fn linear(&self) -> DVec2 {
        DVec2::new(self.vx, self.vy)
    }
}

/// Ground truth for one robot.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("caging::RobotTruth")]
pub struct RobotTruth {
    pub pose: Pose2,
    pub twist: Twist2,
    /// 1 while the robot's motors are driven by a live agent, 0 once cut (dead or removed).
    pub alive: u8,
    /// 1 while the body is in the arena (a removed robot's body is gone).
    pub present: u8,
    #[serde(skip)]
    pub _reserved: [u8; 6],
}

impl RobotTruth {
    pub const ZERO: Self = Self {
        pose: Pose2::ZERO,
        twist: Twist2::ZERO,
        alive: 0,
        present: 0,
        _reserved: [0; 6],
    };
}

/// The simulator's ground truth, published every physics step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("caging::WorldState")]
pub struct WorldState {
    /// Physics step index, starting at 0; doubles as the sample's sequence number.
    pub tick: u64,
    /// Simulated time in nanoseconds since the start of the run.
    pub sim_time_ns: u64,
    /// CLOCK_MONOTONIC (ns) when this truth was published: the origin of every latency.
    pub truth_stamp_ns: u64,
    pub object_pose: Pose2,
    pub object_twist: Twist2,
    pub robot_count: u32,
    /// 1 when the object is within the goal tolerance.
    pub object_at_goal: u8,
    #[serde(skip)]
    pub _reserved: [u8; 3],
    #[serde(with = "array_prefix")]
    #[schemars(with = "array_prefix::ArrayPrefix<RobotTruth, MAX_ROBOTS>")]
    pub robots: [RobotTruth; MAX_ROBOTS],
}

impl WorldState {
    pub const ZERO: Self = Self {
        tick: 0,
        sim_time_ns: 0,
        truth_stamp_ns: 0,
        object_pose: Pose2::ZERO,
        object_twist: Twist2::ZERO,
        robot_count: 0,
        object_at_goal: 0,
        _reserved: [0; 3],
        robots: [RobotTruth::ZERO; MAX_ROBOTS],
    };

    /// The robots that exist in this run (`robot_count` clamped to the array).
    pub fn robots(&self) -> &[RobotTruth] {
        &self.robots[..(self.robot_count as usize).min(MAX_ROBOTS)]
    }
}

/// What robot `robot_id` believes, from cooperative perception.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("caging::Estimate")]
pub struct Estimate {
    /// Per-robot sequence number of this estimate, starting at 0.
    pub sequence: u64,
    /// The WorldState tick this estimate derives from.
    pub truth_tick: u64,
    /// The WorldState truth stamp this estimate derives from.
    pub truth_stamp_ns: u64,
    /// CLOCK_MONOTONIC (ns) when the estimate was published.
    pub publish_stamp_ns: u64,
    pub robot_id: u32,
    pub robot_count: u32,
    pub own_pose: Pose2,
    pub object_pose: Pose2,
    /// Bound (rad) on the object orientation error: the true orientation lies within
    /// `object_pose.theta ± object_theta_bound` with the configured confidence.
    pub object_theta_bound: f64,
    pub own_valid: u8,
    pub object_valid: u8,
    #[serde(skip)]
    pub _reserved: [u8; 6],
    /// Teammates' poses, indexed by robot id (the own entry mirrors `own_pose`).
    #[serde(with = "array_prefix")]
    #[schemars(with = "array_prefix::ArrayPrefix<Pose2, MAX_ROBOTS>")]
    pub teammates: [Pose2; MAX_ROBOTS],
    /// 1 where the teammate was seen in this frame; 0 (not seen, dropped out) leaves its pose
    /// meaningless rather than zero-filled truth.
    #[serde(with = "array_prefix")]
    #[schemars(with = "array_prefix::ArrayPrefix<u8, MAX_ROBOTS>")]
    pub teammate_valid: [u8; MAX_ROBOTS],
}

impl Estimate {
    pub const ZERO: Self = Self {
        sequence: 0,
        truth_tick: 0,
        truth_stamp_ns: 0,
        publish_stamp_ns: 0,
        robot_id: 0,
        robot_count: 0,
        own_pose: Pose2::ZERO,
        object_pose: Pose2::ZERO,
        object_theta_bound: 0.0,
        own_valid: 0,
        object_valid: 0,
        _reserved: [0; 6],
        teammates: [Pose2::ZERO; MAX_ROBOTS],
        teammate_valid: [0; MAX_ROBOTS],
    };
}

/// Robot `robot_id`'s velocity command, answering one Estimate.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("caging::Control")]
pub struct Control {
    pub sequence: u64,
    /// The Estimate sequence this command answers.
    pub estimate_sequence: u64,
    /// The truth stamp of that Estimate (end-to-end latency origin).
    pub truth_stamp_ns: u64,
    /// The WorldState tick of that Estimate (lockstep answers name the tick they answer).
    pub truth_tick: u64,
    /// CLOCK_MONOTONIC (ns) when the command was published.
    pub publish_stamp_ns: u64,
    pub robot_id: u32,
    /// `caging_core::Mode` as u8.
    pub mode: u8,
    /// [`caging_core::Kinematics`] as u8: how world-sim reads `command`.
    pub drive: u8,
    #[serde(skip)]
    pub _reserved: [u8; 2],
    pub command: Twist2,
}

impl Control {
    pub const ZERO: Self = Self {
        sequence: 0,
        estimate_sequence: 0,
        truth_stamp_ns: 0,
        truth_tick: 0,
        publish_stamp_ns: 0,
        robot_id: 0,
        mode: 0,
        drive: 0,
        _reserved: [0; 2],
        command: Twist2::ZERO,
    };
}

/// Loop statistics an agent reports with every status.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("caging::LoopStats")]
pub struct LoopStats {
    pub cycles: u64,
    pub overruns: u64,
    pub compute_ns_last: u64,
    pub compute_ns_max: u64,
    pub wake_late_ns_last: u64,
    pub wake_late_ns_max: u64,
    /// Samples this agent rejected on receipt (NaN, absurd values, wrong ids).
    pub rejected_samples: u64,
}

/// Robot `robot_id`'s mode, ring view and closure claim; also its heartbeat.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("caging::AgentStatus")]
pub struct AgentStatus {
    pub sequence: u64,
    /// CLOCK_MONOTONIC (ns) when published: teammates judge liveness by it.
    pub stamp_ns: u64,
    pub estimate_sequence: u64,
    pub truth_tick: u64,
    pub robot_id: u32,
    /// `caging_core::Mode` as u8.
    pub mode: u8,
    /// 1 when this agent's own closure test passes.
    pub closure_claimed: u8,
    /// 1 when this agent's inputs (estimate fresh and valid) were usable this cycle.
    pub inputs_valid: u8,
    #[serde(skip)]
    pub _reserved: u8,
    /// Ring neighbours by robot id, -1 when there is no ring (fewer than 3 alive).
    pub left_neighbour: i32,
    pub right_neighbour: i32,
    /// −G against each neighbour: positive means overlapping with that margin (m).
    pub margin_left: f64,
    pub margin_right: f64,
    /// Smallest angular slack (rad) of the local winding condition.
    pub winding_margin: f64,
    pub loop_stats: LoopStats,
    /// 1 for each teammate this agent counts as alive in its ring.
    #[serde(with = "array_prefix")]
    #[schemars(with = "array_prefix::ArrayPrefix<u8, MAX_ROBOTS>")]
    pub alive_view: [u8; MAX_ROBOTS],
}

impl AgentStatus {
    pub const ZERO: Self = Self {
        sequence: 0,
        stamp_ns: 0,
        estimate_sequence: 0,
        truth_tick: 0,
        robot_id: 0,
        mode: 0,
        closure_claimed: 0,
        inputs_valid: 0,
        _reserved: 0,
        left_neighbour: -1,
        right_neighbour: -1,
        margin_left: 0.0,
        margin_right: 0.0,
        winding_margin: 0.0,
        loop_stats: LoopStats {
            cycles: 0,
            overruns: 0,
            compute_ns_last: 0,
            compute_ns_max: 0,
            wake_late_ns_last: 0,
            wake_late_ns_max: 0,
            rejected_samples: 0,
        },
        alive_view: [0; MAX_ROBOTS],
    };
}

/// One step of the deterministic lockstep protocol is done (docs/architecture.md, section 3): vision-stub
/// has answered world tick `tick`, an agent has published its Control for it, world-sim has
/// reached the launcher's gate for it, or the launcher has finished monitoring it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("caging::StepAck")]
pub struct StepAck {
    pub tick: u64,
    /// Bit i: world-sim counts robot i lost (set in vision-stub's acks, from WorldState).
    pub lost_mask: u64,
    /// Robot index for agents; [`StepAck::VISION`], [`StepAck::WORLD`] or
    /// [`StepAck::LAUNCHER`] otherwise.
    pub source: u32,
    pub _reserved: [u8; 4],
}

impl StepAck {
    pub const VISION: u32 = u32::MAX;
    pub const WORLD: u32 = u32::MAX - 1;
    pub const LAUNCHER: u32 = u32::MAX - 2;
    /// `tick` of a participant that is up and waiting for the first tick.
    pub const READY: u64 = u64::MAX;

    pub const fn new(tick: u64, source: u32) -> Self {
        Self {
            tick,
            lost_mask: 0,
            source,
            _reserved: [0; 4],
        }
    }
}

/// Serde and JSON-schema support for the samples' fixed-size arrays (`[T; MAX_ROBOTS]`, longer
/// than the 32 elements serde handles itself): the array is written as its prefix up to the last
/// element that differs from `T::default()`, and read back by padding that prefix with defaults.
///
/// The slots a sample does not use are zeroed (every sample starts from its `ZERO`), so the
/// prefix drops nothing but zeros and the round trip is exact; a world of 5 robots records 5
/// entries, not 64. Use with `#[serde(with = "array_prefix")]` and
/// `#[schemars(with = "array_prefix::ArrayPrefix<T, N>")]`.
pub mod array_prefix {
    use std::borrow::Cow;
    use std::fmt;
    use std::marker::PhantomData;

    use schemars::{JsonSchema, Schema, SchemaGenerator, json_schema};
    use serde::de::{Error, IgnoredAny, SeqAccess, Visitor};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// Writes `array[..k]`, `k` one past the last element that is not `T::default()`.
    pub fn serialize<S, T, const N: usize>(array: &[T; N], serializer: S) -> Result<S::Ok, S::Error>
    where
        S: Serializer,
        T: Serialize + Default + PartialEq,
    {
        let unused = T::default();
        let used = array
            .iter()
            .rposition(|element| *element != unused)
            .map_or(0, |last| last + 1);
        serializer.collect_seq(&array[..used])
    }

    /// Reads at most `N` elements and fills the rest with `T::default()`.
    pub fn deserialize<'de, D, T, const N: usize>(deserializer: D) -> Result<[T; N], D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de> + Default + Copy,
    {
        deserializer.deserialize_seq(PrefixVisitor::<T, N>(PhantomData))
    }

    struct PrefixVisitor<T, const N: usize>(PhantomData<T>);

    impl<'de, T, const N: usize> Visitor<'de> for PrefixVisitor<T, N>
    where
        T: Deserialize<'de> + Default + Copy,
    {
        type Value = [T; N];

        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            write!(f, "an array of at most {N} elements")
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut array = [T::default(); N];
            for slot in &mut array {
                match seq.next_element()? {
                    Some(element) => *slot = element,
                    None => return Ok(array),
                }
            }
            if seq.next_element::<IgnoredAny>()?.is_some() {
                return Err(A::Error::invalid_length(N + 1, &self));
            }
            Ok(array)
        }
    }

    /// The schema of such an array: an array of `T` with at most `N` items.
    pub struct ArrayPrefix<T, const N: usize>(PhantomData<T>);

    impl<T: JsonSchema, const N: usize> JsonSchema for ArrayPrefix<T, N> {
        fn inline_schema() -> bool {
            true
        }

        fn schema_name() -> Cow<'static, str> {
            format!("ArrayPrefix_{}_{N}", T::schema_name()).into()
        }

        fn schema_id() -> Cow<'static, str> {
            format!("caging_runtime::ArrayPrefix<{}, {N}>", T::schema_id()).into()
        }

        fn json_schema(generator: &mut SchemaGenerator) -> Schema {
            json_schema!({
                "type": "array",
                "items": generator.subschema_for::<T>(),
                "maxItems": N,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    #[test]
    fn sample_layouts_are_fixed_and_padding_free() {
        assert_eq!(size_of::<Pose2>(), 24);
        assert_eq!(size_of::<Twist2>(), 24);
        assert_eq!(size_of::<RobotTruth>(), 56);
        assert_eq!(
            size_of::<WorldState>(),
            3 * 8 + 24 + 24 + 8 + 56 * MAX_ROBOTS
        );
        assert_eq!(
            size_of::<Estimate>(),
            4 * 8 + 8 + 24 + 24 + 8 + 8 + 25 * MAX_ROBOTS
        );
        assert_eq!(size_of::<Control>(), 5 * 8 + 8 + 24);
        assert_eq!(size_of::<LoopStats>(), 7 * 8);
        assert_eq!(size_of::<StepAck>(), 24);
        assert_eq!(
            size_of::<AgentStatus>(),
            4 * 8 + 8 + 8 + 3 * 8 + 56 + MAX_ROBOTS
        );
        for align in [
            align_of::<WorldState>(),
            align_of::<Estimate>(),
            align_of::<Control>(),
            align_of::<AgentStatus>(),
        ] {
            assert_eq!(align, 8);
        }
    }

    #[test]
    fn type_names_are_stable_across_processes() {
        use iceoryx2::prelude::ZeroCopySend;
        // SAFETY: type_name only returns the string given in the derive attribute.
        unsafe {
            assert_eq!(WorldState::type_name(), "caging::WorldState");
            assert_eq!(Estimate::type_name(), "caging::Estimate");
            assert_eq!(Control::type_name(), "caging::Control");
            assert_eq!(AgentStatus::type_name(), "caging::AgentStatus");
        }
    }

    /// Test carrier for the array helper: one array of each element kind the samples use.
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Arrays {
        #[serde(with = "array_prefix")]
        flags: [u8; MAX_ROBOTS],
        #[serde(with = "array_prefix")]
        poses: [Pose2; MAX_ROBOTS],
    }

    fn round_trip(arrays: &Arrays) -> (serde_json::Value, Arrays) {
        let json = serde_json::to_value(arrays).unwrap();
        let back = serde_json::from_value(json.clone()).unwrap();
        (json, back)
    }

    fn lengths(json: &serde_json::Value) -> (usize, usize) {
        let len = |key: &str| json[key].as_array().unwrap().len();
        (len("flags"), len("poses"))
    }

    #[test]
    fn a_full_array_is_written_whole_and_read_back_exactly() {
        let arrays = Arrays {
            flags: [1; MAX_ROBOTS],
            poses: core::array::from_fn(|i| Pose2::new(i as f64 + 0.1, -(i as f64), 1e-300)),
        };
        let (json, back) = round_trip(&arrays);
        assert_eq!(lengths(&json), (MAX_ROBOTS, MAX_ROBOTS));
        assert_eq!(back, arrays);
    }

    #[test]
    fn an_unused_array_is_written_empty_and_read_back_as_zeros() {
        let arrays = Arrays {
            flags: [0; MAX_ROBOTS],
            poses: [Pose2::ZERO; MAX_ROBOTS],
        };
        let (json, back) = round_trip(&arrays);
        assert_eq!(lengths(&json), (0, 0));
        assert_eq!(back, arrays);
    }

    #[test]
    fn zero_slots_between_used_ones_are_kept_and_trailing_ones_restored() {
        // Unused slots are zeroed, so cutting the array after its last used slot loses
        // nothing: padding with defaults gives back every byte.
        let mut arrays = Arrays {
            flags: [0; MAX_ROBOTS],
            poses: [Pose2::ZERO; MAX_ROBOTS],
        };
        arrays.flags[1] = 1;
        arrays.flags[4] = 1;
        arrays.poses[0] = Pose2::new(1.0, 2.0, 3.0);
        arrays.poses[6] = Pose2::new(0.0, 0.0, -0.5);
        let (json, back) = round_trip(&arrays);
        assert_eq!(lengths(&json), (5, 7));
        assert_eq!(json["flags"], serde_json::json!([0, 1, 0, 0, 1]));
        assert_eq!(back, arrays);
    }

    #[test]
    fn an_array_longer_than_max_robots_is_refused() {
        let json = serde_json::json!({ "flags": vec![1; MAX_ROBOTS + 1], "poses": [] });
        let error = serde_json::from_value::<Arrays>(json)
            .unwrap_err()
            .to_string();
        assert!(error.contains("at most 64 elements"), "{error}");
    }

    #[test]
    fn samples_read_back_from_json_exactly_and_without_their_padding() {
        let mut world = WorldState::ZERO;
        world.tick = 7;
        world.truth_stamp_ns = u64::MAX;
        world.object_pose = Pose2::new(0.1 + 0.2, -1.0 / 3.0, core::f64::consts::PI);
        world.robot_count = 3;
        for (i, r) in world.robots[..3].iter_mut().enumerate() {
            r.pose = Pose2::new(i as f64 / 7.0, 2.0, -0.0);
            r.alive = 1;
            r.present = u8::from(i != 1);
        }
        let json = serde_json::to_value(world).unwrap();
        assert!(json.get("_reserved").is_none());
        assert!(json["robots"][0].get("_reserved").is_none());
        assert_eq!(json["robots"].as_array().unwrap().len(), 3);
        let back: WorldState = serde_json::from_value(json).unwrap();
        assert_eq!(back, world);
        assert_eq!(back.robots[0].pose.theta.to_bits(), (-0.0f64).to_bits());

        let mut estimate = Estimate::ZERO;
        estimate.robot_count = 2;
        estimate.teammates[1] = Pose2::new(1.5, 2.5, 3.5);
        estimate.teammate_valid[1] = 1;
        estimate.object_theta_bound = 0.05;
        let back: Estimate =
            serde_json::from_str(&serde_json::to_string(&estimate).unwrap()).unwrap();
        assert_eq!(back, estimate);

        let mut status = AgentStatus::ZERO;
        status.alive_view[..4].copy_from_slice(&[1, 1, 0, 1]);
        status.margin_left = -0.012345678901234567;
        status.loop_stats.overruns = 3;
        let back: AgentStatus =
            serde_json::from_str(&serde_json::to_string(&status).unwrap()).unwrap();
        assert_eq!(back, status);

        let mut control = Control::ZERO;
        control.drive = 1;
        control.command = Twist2 {
            vx: 0.3,
            vy: 0.0,
            omega: -1.25,
        };
        let back: Control =
            serde_json::from_str(&serde_json::to_string(&control).unwrap()).unwrap();
        assert_eq!(back, control);
    }
}
