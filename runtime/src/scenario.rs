//! Scenario files: the one configuration of a run, read at start by every process.
//!
//! TOML, unknown keys rejected, every field documented in `docs/scenario.md` with its unit.
//! [`Scenario::resolve`] validates everything and derives the concrete values (polygons, start
//! poses, each agent's timing); a bad value gets an error naming the field, the value and the
//! limit.

use std::path::{Path, PathBuf};
use std::time::Duration;

/// `controller.closure`: which orientations the agents' closure test covers (`"bounded"` or
/// `"full_rotation"`).
pub use caging_core::ClosureMode;
/// `robots.kinematics`: the one kinematics type, caging-core's (`"holonomic"` or
/// `"differential_drive"` in a scenario file).
pub use caging_core::Kinematics;
use caging_core::{
    CageGeometry, ConfigError, ControllerConfig, ConvexPolygon, Feasibility, MAX_ROBOTS,
    MarginError, MarginInputs, Margins, RobotShape,
};
use glam::DVec2;
use parry2d_f64::math::Pose as ParryPose;
use parry2d_f64::query;
use parry2d_f64::shape::{Ball, ConvexPolygon as ParryPolygon, Segment, Shape};
use serde::{Deserialize, Serialize};

use crate::rt_loop::{OverrunPolicy, RtConfig};
use crate::samples::Pose2;

/// The built-in default: the paper's experiment (section 6), three rectangular robots carrying
/// a triangular box, starting spread out on one side so every mode runs.
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../../scenarios/default.toml");

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario {origin} is not valid TOML for a scenario: {message}")]
    Parse { origin: String, message: String },
    #[error("scenario field `{field}` = {value}: {reason}")]
    Invalid {
        field: String,
        value: String,
        reason: String,
    },
    /// The controller's configuration (caging-core's own validation) refuses a value.
    #[error("scenario field `{field}` = {value}: {source}")]
    Controller {
        field: String,
        value: String,
        #[source]
        source: ConfigError,
    },
    /// A value breaks the rules of the derived margins (an override of δ1 or δ2 that would
    /// make claims unsound or the jamming guard unreachable), or none can be derived.
    #[error("scenario field `{field}` = {value}: {source}")]
    Margins {
        field: String,
        value: String,
        #[source]
        source: MarginError,
    },
    /// Two bodies start inside one another deeper than the physics tolerates.
    #[error(
        "scenario field `{field}`: {a} and {b} overlap by {overlap_mm:.1} mm at the start, \
         more than the {tolerance_mm} mm tolerated; move the start poses apart"
    )]
    StartOverlap {
        /// The start pose that places the later of the two bodies (`robots.start`,
        /// `robots.start.poses[i]` or `object.start`).
        field: String,
        a: String,
        b: String,
        overlap_mm: f64,
        tolerance_mm: f64,
    },
}

impl ScenarioError {
    /// The scenario field the error is about, when it is about one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ScenarioError::Invalid { field, .. }
            | ScenarioError::Controller { field, .. }
            | ScenarioError::Margins { field, .. }
            | ScenarioError::StartOverlap { field, .. } => Some(field),
            ScenarioError::Io { .. } | ScenarioError::Parse { .. } => None,
        }
    }
}

/// Bodies (object, robots, walls) that start interpenetrating deeper than this (m) are a bad
/// scenario: the physics would push them apart violently on the first step.
pub const START_OVERLAP_TOLERANCE_M: f64 = 1.0e-3;

/// Walls shorter than this (m) are degenerate segments the physics cannot use.
pub const MIN_WALL_LENGTH_M: f64 = 1.0e-6;

/// The scenario key behind a field of caging-core's [`ControllerConfig`].
fn scenario_field(config_field: &str) -> &'static str {
    match config_field {
        "k1" => "controller.k1",
        "k2" => "controller.k2",
        "delta1" => "controller.delta1_m",
        "delta2" => "controller.delta2_m",
        "hysteresis" => "controller.hysteresis_m",
        "lookahead" => "controller.lookahead_m",
        "max_speed" => "robots.max_speed_mps",
        "max_turn_rate" => "robots.max_turn_rate_rps",
        "goal.x" => "goal.x",
        "goal.y" => "goal.y",
        "goal_tolerance" => "goal.tolerance_m",
        // The rest are caging-core defaults, not scenario keys.
        _ => "controller",
    }
}

fn invalid(
    field: impl Into<String>,
    value: impl ToString,
    reason: impl Into<String>,
) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

/// A convex shape in its body frame (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// Vertices counter-clockwise about the body origin.
    Polygon { vertices: Vec<[f64; 2]> },
    /// A regular polygon with `sides` vertices on a circle of `circumradius_m`.
    Regular { sides: usize, circumradius_m: f64 },
    /// Length along the body x axis, width along y, centred on the origin.
    Rectangle { length_m: f64, width_m: f64 },
    /// A disc (robots only).
    Disc { radius_m: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    #[serde(default)]
    pub x: f64,
    #[serde(default)]
    pub y: f64,
    /// Heading (rad).
    #[serde(default)]
    pub theta: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    pub shape: ShapeSpec,
    #[serde(default = "defaults::object_mass")]
    pub mass_kg: f64,
    /// Coulomb ground-friction coefficient (the object stops when nobody pushes it).
    #[serde(default = "defaults::friction")]
    pub friction: f64,
    #[serde(default)]
    pub start: PoseSpec,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalSpec {
    pub x: f64,
    pub y: f64,
    /// The object counts as at the goal within this distance (m).
    #[serde(default = "defaults::goal_tolerance")]
    pub tolerance_m: f64,
}

/// How the robots start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "pattern", rename_all = "snake_case", deny_unknown_fields)]
pub enum StartSpec {
    /// Evenly spread on an arc about the object's start, from `from_deg` to `to_deg`
    /// (counter-clockwise, degrees), at `radius_m`; headings face the object.
    Arc {
        radius_m: f64,
        from_deg: f64,
        to_deg: f64,
    },
    /// Evenly spaced on a full circle about the object's start, each angle and radius jittered
    /// by up to `jitter_m` (seeded by the scenario seed).
    Circle {
        radius_m: f64,
        #[serde(default)]
        jitter_m: f64,
    },
    /// Explicit poses `[x, y, theta]`, one per robot.
    Poses { poses: Vec<[f64; 3]> },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotsSpec {
    pub count: usize,
    pub footprint: ShapeSpec,
    #[serde(default)]
    pub kinematics: Kinematics,
    #[serde(default = "defaults::max_speed")]
    pub max_speed_mps: f64,
    #[serde(default = "defaults::max_accel")]
    pub max_accel_mps2: f64,
    #[serde(default = "defaults::max_turn_rate")]
    pub max_turn_rate_rps: f64,
    #[serde(default = "defaults::robot_mass")]
    pub mass_kg: f64,
    pub start: StartSpec,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Gain of the closure term (eqs. 3-4), m/s per unit gradient.
    #[serde(default = "defaults::k1")]
    pub k1: f64,
    /// Gain of the goal term u_T (eqs. 4, 6).
    #[serde(default = "defaults::k2")]
    pub k2: f64,
    /// δ1 < 0 (m): G above it means "too far" from a neighbour. Unset: derived (see
    /// caging-core's `margins`); set: an override `resolve` checks against the derivation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta1_m: Option<f64>,
    /// δ2 < δ1 (m): G below it means "too close" (jamming). Unset: derived.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta2_m: Option<f64>,
    /// Hysteresis on mode switches (m of G). Unset: derived from the position noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hysteresis_m: Option<f64>,
    /// Look-ahead distance of differential-drive tracking (m).
    #[serde(default = "defaults::lookahead")]
    pub lookahead_m: f64,
    /// Largest angular speed of the object the agents assume (rad/s), for the orientation
    /// interval Δ = ω_max·ΔT + estimate bound of the rotation-robust test.
    #[serde(default = "defaults::object_omega_max")]
    pub object_omega_max_rps: f64,
    /// `"bounded"` (default): the rotation-robust test over Δ = estimate bound + ω_max·ΔT.
    /// `"full_rotation"`: Δ = π, every pair's C-obstacles overlap at every orientation, so
    /// the cage holds under any rotation; needs a denser ring (the feasibility test says how
    /// many robots).
    #[serde(default)]
    pub closure: ClosureMode,
}

impl Default for ControllerSpec {
    fn default() -> Self {
        Self {
            k1: defaults::k1(),
            k2: defaults::k2(),
            delta1_m: None,
            delta2_m: None,
            hysteresis_m: None,
            lookahead_m: defaults::lookahead(),
            object_omega_max_rps: defaults::object_omega_max(),
            closure: ClosureMode::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentOverride {
    pub robot: usize,
    pub period_ms: Option<f64>,
    pub budget_ms: Option<f64>,
    pub overrun_policy: Option<OverrunPolicy>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentsSpec {
    /// Loop period of every agent (ms), unless overridden.
    #[serde(default = "defaults::period_ms")]
    pub period_ms: f64,
    /// Compute budget per cycle (ms), at most the period.
    #[serde(default = "defaults::budget_ms")]
    pub budget_ms: f64,
    #[serde(default)]
    pub overrun_policy: OverrunPolicy,
    /// An estimate older than this (ms, by its truth stamp) sends the agent to SafeStop.
    #[serde(default = "defaults::estimate_stale_ms")]
    pub estimate_stale_ms: f64,
    /// A teammate whose status is older than this (ms) is lost and dropped from the ring.
    #[serde(default = "defaults::heartbeat_stale_ms")]
    pub heartbeat_stale_ms: f64,
    /// SCHED_FIFO priority (1-99) for the agent loops; unset keeps the normal scheduler.
    #[serde(default)]
    pub fifo_priority: Option<i32>,
    /// mlockall the agent processes.
    #[serde(default)]
    pub lock_memory: bool,
    #[serde(default)]
    pub overrides: Vec<AgentOverride>,
    /// What starts an agent's cycle in realtime; lockstep always runs on its due ticks.
    #[serde(default)]
    pub trigger: AgentTrigger,
}

/// What starts an agent's realtime cycle (`agents.trigger`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AgentTrigger {
    /// Its estimate's arrival (vision-stub's wake-up), with the period as a deadline: a cycle
    /// runs anyway once a period has passed without one, and the agent's staleness rules
    /// apply as in `period` mode.
    #[default]
    Estimate,
    /// Every period on an absolute grid.
    Period,
}

impl Default for AgentsSpec {
    fn default() -> Self {
        Self {
            period_ms: defaults::period_ms(),
            budget_ms: defaults::budget_ms(),
            overrun_policy: OverrunPolicy::default(),
            estimate_stale_ms: defaults::estimate_stale_ms(),
            heartbeat_stale_ms: defaults::heartbeat_stale_ms(),
            fifo_priority: None,
            lock_memory: false,
            overrides: Vec::new(),
            trigger: AgentTrigger::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PerceptionMode {
    /// Bearings from each robot's omnidirectional camera, object pose by least squares over
    /// the whole team.
    #[default]
    Bearings,
    /// Plain Gaussian noise on the poses.
    Pose,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionSpec {
    /// Estimates per second per robot.
    #[serde(default = "defaults::camera_rate")]
    pub rate_hz: f64,
    /// Delay from truth to estimate (ms), rounded to whole simulator ticks.
    #[serde(default = "defaults::latency_ms")]
    pub latency_ms: f64,
    #[serde(default)]
    pub mode: PerceptionMode,
    /// Bearing noise standard deviation (rad), bearings mode.
    #[serde(default = "defaults::bearing_std")]
    pub bearing_std_rad: f64,
    /// Position noise standard deviation (m), pose mode and own-pose noise.
    #[serde(default = "defaults::position_std")]
    pub position_std_m: f64,
    /// Orientation noise standard deviation (rad), pose mode.
    #[serde(default = "defaults::orientation_std")]
    pub orientation_std_rad: f64,
    /// Probability a teammate or the object is not seen in a frame.
    #[serde(default)]
    pub dropout_probability: f64,
    /// The orientation bound carried by each estimate, in standard deviations.
    #[serde(default = "defaults::bound_sigma")]
    pub bound_sigma: f64,
}

impl Default for PerceptionSpec {
    fn default() -> Self {
        Self {
            rate_hz: defaults::camera_rate(),
            latency_ms: defaults::latency_ms(),
            mode: PerceptionMode::default(),
            bearing_std_rad: defaults::bearing_std(),
            position_std_m: defaults::position_std(),
            orientation_std_rad: defaults::orientation_std(),
            dropout_probability: 0.0,
            bound_sigma: defaults::bound_sigma(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DeadRobotPolicy {
    /// Motors cut: a passive body with ground friction the others can push aside.
    #[default]
    Passive,
    /// The body leaves the arena.
    Remove,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    pub from: [f64; 2],
    pub to: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// Physics steps per second.
    #[serde(default = "defaults::world_rate")]
    pub rate_hz: f64,
    /// A robot whose latest command is older than this (ms) brakes to a stop.
    #[serde(default = "defaults::control_timeout_ms")]
    pub control_timeout_ms: f64,
    #[serde(default)]
    pub dead_robot: DeadRobotPolicy,
    /// Static walls (segments, m).
    #[serde(default)]
    pub walls: Vec<WallSpec>,
}

impl Default for WorldSpec {
    fn default() -> Self {
        Self {
            rate_hz: defaults::world_rate(),
            control_timeout_ms: defaults::control_timeout_ms(),
            dead_robot: DeadRobotPolicy::default(),
            walls: Vec::new(),
        }
    }
}

/// A scenario as written in its file (defaults filled in).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Seeds perception noise, dropouts, start jitter and chaos faults.
    #[serde(default = "defaults::seed")]
    pub seed: u64,
    /// The run ends with outcome `timeout` after this long (s).
    #[serde(default = "defaults::time_limit")]
    pub time_limit_s: f64,
    pub object: ObjectSpec,
    pub goal: GoalSpec,
    pub robots: RobotsSpec,
    #[serde(default)]
    pub controller: ControllerSpec,
    #[serde(default)]
    pub agents: AgentsSpec,
    #[serde(default)]
    pub perception: PerceptionSpec,
    #[serde(default)]
    pub world: WorldSpec,
}

mod defaults {
    pub fn object_mass() -> f64 {
        1.0
    }
    pub fn friction() -> f64 {
        0.3
    }
    pub fn goal_tolerance() -> f64 {
        0.1
    }
    pub fn max_speed() -> f64 {
        0.4
    }
    pub fn max_accel() -> f64 {
        2.0
    }
    pub fn max_turn_rate() -> f64 {
        4.0
    }
    pub fn robot_mass() -> f64 {
        4.0
    }
    pub fn k1() -> f64 {
        0.12
    }
    pub fn k2() -> f64 {
        0.15
    }
    pub fn lookahead() -> f64 {
        0.1
    }
    pub fn object_omega_max() -> f64 {
        1.0
    }
    pub fn period_ms() -> f64 {
        5.0
    }
    pub fn budget_ms() -> f64 {
        1.0
    }
    pub fn estimate_stale_ms() -> f64 {
        50.0
    }
    pub fn heartbeat_stale_ms() -> f64 {
        50.0
    }
    pub fn camera_rate() -> f64 {
        100.0
    }
    pub fn latency_ms() -> f64 {
        10.0
    }
    pub fn bearing_std() -> f64 {
        0.002
    }
    pub fn position_std() -> f64 {
        0.003
    }
    pub fn orientation_std() -> f64 {
        0.01
    }
    pub fn bound_sigma() -> f64 {
        3.0
    }
    pub fn world_rate() -> f64 {
        1000.0
    }
    pub fn control_timeout_ms() -> f64 {
        100.0
    }
    pub fn seed() -> u64 {
        1
    }
    pub fn time_limit() -> f64 {
        90.0
    }
}

/// A robot's footprint, resolved.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Footprint {
    Polygon { vertices: Vec<[f64; 2]> },
    Disc { radius_m: f64 },
}

impl Footprint {
    /// Vertices in the body frame; a disc as a 32-gon inscribed in it (for drawing).
    pub fn outline(&self) -> Vec<[f64; 2]> {
        match self {
            Footprint::Polygon { vertices } => vertices.clone(),
            Footprint::Disc { radius_m } => (0..32)
                .map(|k| {
                    let a = k as f64 * core::f64::consts::TAU / 32.0;
                    [radius_m * a.cos(), radius_m * a.sin()]
                })
                .collect(),
        }
    }

    pub fn polygon(&self) -> Option<ConvexPolygon> {
        match self {
            Footprint::Polygon { vertices } => {
                ConvexPolygon::new(vertices.iter().map(|v| DVec2::new(v[0], v[1])).collect()).ok()
            }
            Footprint::Disc { .. } => None,
        }
    }

    /// Largest distance of the footprint from its origin (m).
    pub fn radius(&self) -> f64 {
        match self {
            Footprint::Polygon { vertices } => vertices
                .iter()
                .map(|v| v[0].hypot(v[1]))
                .fold(0.0, f64::max),
            Footprint::Disc { radius_m } => *radius_m,
        }
    }
}

/// A body at its start pose, for the start-overlap check.
struct StartBody<'a> {
    name: String,
    /// The scenario key that places it.
    field: String,
    pose: ParryPose,
    shape: &'a dyn Shape,
}

/// One agent's loop timing after overrides.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AgentTiming {
    pub period_ms: f64,
    pub budget_ms: f64,
    pub overrun_policy: OverrunPolicy,
}

impl AgentTiming {
    pub fn rt_config(&self, agents: &AgentsSpec) -> RtConfig {
        let mut config = RtConfig::new(
            Duration::from_secs_f64(self.period_ms / 1e3),
            Duration::from_secs_f64(self.budget_ms / 1e3),
        );
        config.overrun_policy = self.overrun_policy;
        config.fifo_priority = agents.fifo_priority;
        config.lock_memory = agents.lock_memory;
        config
    }
}

/// A validated scenario with every derived value a process needs.
#[derive(Debug, Clone, Serialize)]
pub struct ResolvedScenario {
    pub scenario: Scenario,
    /// Object vertices in its body frame (m), counter-clockwise.
    pub object_vertices: Vec<[f64; 2]>,
    pub robot_footprint: Footprint,
    /// Each robot's footprint vertices in its body frame (a disc as an inscribed 32-gon).
    pub robot_footprint_vertices: Vec<[f64; 2]>,
    pub robot_starts: Vec<[f64; 3]>,
    pub agent_timing: Vec<AgentTiming>,
    /// Perception latency in whole simulator ticks.
    pub latency_ticks: u64,
    /// The band, slot radius and length thresholds derived for this scenario (before the
    /// overrides of `[controller]`).
    pub margins: Margins,
    /// `margins` with the δ1 override of `[controller]`, if any: the feasibility test's, whose
    /// verdict is cached on first use (a winding search, too slow to repeat per team size).
    #[serde(skip)]
    feasibility_margins: Margins,
}

impl ResolvedScenario {
    pub fn object_polygon(&self) -> ConvexPolygon {
        ConvexPolygon::new(
            self.object_vertices
                .iter()
                .map(|v| DVec2::new(v[0], v[1]))
                .collect(),
        )
        .expect("validated at resolve")
    }

    pub fn robot_count(&self) -> usize {
        self.scenario.robots.count
    }

    /// The robots' footprint as caging-core's robot shape, as every agent's controller sees it.
    pub fn robot_shape(&self) -> RobotShape {
        match &self.robot_footprint {
            Footprint::Disc { radius_m } => RobotShape::Disc { radius: *radius_m },
            Footprint::Polygon { .. } => RobotShape::Polygon(
                self.robot_footprint
                    .polygon()
                    .expect("validated at resolve"),
            ),
        }
    }

    /// Refuses start poses whose bodies (object, robots, walls) interpenetrate deeper than
    /// [`START_OVERLAP_TOLERANCE_M`], measured as world-sim's engine measures it (parry
    /// contacts of the same shapes at the start poses; walls are fixed, so only moving bodies
    /// are tested against them).
    fn check_start_overlaps(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        let polygon = |vertices: &[[f64; 2]]| {
            let points = vertices.iter().map(|v| DVec2::new(v[0], v[1])).collect();
            ParryPolygon::from_convex_polyline_unmodified(points)
        };
        let (Some(object_shape), robot_polygon) = (
            polygon(&self.object_vertices),
            match &self.robot_footprint {
                Footprint::Polygon { vertices } => polygon(vertices),
                Footprint::Disc { .. } => None,
            },
        ) else {
            // Unreachable after ConvexPolygon's checks; then there is nothing to measure.
            return Ok(());
        };
        let robot_ball = match &self.robot_footprint {
            Footprint::Disc { radius_m } => Ball::new(*radius_m),
            Footprint::Polygon { .. } => Ball::new(0.0),
        };
        let robot_shape: &dyn Shape = match &robot_polygon {
            Some(p) => p,
            None => &robot_ball,
        };
        let o = &s.object.start;
        let mut bodies = vec![StartBody {
            name: "the object".to_string(),
            field: "object.start".to_string(),
            pose: ParryPose::new(DVec2::new(o.x, o.y), o.theta),
            shape: &object_shape,
        }];
        for (i, &[x, y, theta]) in self.robot_starts.iter().enumerate() {
            bodies.push(StartBody {
                name: format!("robot {i}"),
                field: match &s.robots.start {
                    StartSpec::Poses { .. } => format!("robots.start.poses[{i}]"),
                    _ => "robots.start".to_string(),
                },
                pose: ParryPose::new(DVec2::new(x, y), theta),
                shape: robot_shape,
            });
        }
        let walls: Vec<(String, Segment)> = s
            .world
            .walls
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let segment = Segment::new(
                    DVec2::new(w.from[0], w.from[1]),
                    DVec2::new(w.to[0], w.to[1]),
                );
                (format!("wall {k} (world.walls[{k}])"), segment)
            })
            .collect();
        let identity = ParryPose::new(DVec2::ZERO, 0.0);
        for (k, a) in bodies.iter().enumerate() {
            let others = bodies[k + 1..]
                .iter()
                .map(|b| (&b.name, &b.field, &b.pose, b.shape))
                .chain(
                    walls
                        .iter()
                        .map(|(name, w)| (name, &a.field, &identity, w as &dyn Shape)),
                );
            for (name, field, pose, shape) in others {
                let depth = match query::contact(&a.pose, a.shape, pose, shape, 0.0) {
                    Ok(Some(contact)) => (-contact.dist).max(0.0),
                    _ => 0.0,
                };
                if depth > START_OVERLAP_TOLERANCE_M {
                    return Err(ScenarioError::StartOverlap {
                        field: field.clone(),
                        a: a.name.clone(),
                        b: name.clone(),
                        overlap_mm: depth * 1e3,
                        tolerance_mm: START_OVERLAP_TOLERANCE_M * 1e3,
                    });
                }
            }
        }
        Ok(())
    }

    pub fn robot_start(&self, i: usize) -> Pose2 {
        let [x, y, theta] = self.robot_starts[i];
        Pose2::new(x, y, theta)
    }

    pub fn goal(&self) -> DVec2 {
        DVec2::new(self.scenario.goal.x, self.scenario.goal.y)
    }

    /// The switched controller's configuration (caging-core) this scenario asks for: the
    /// derived margins, then the scenario's overrides.
    pub fn controller_config(&self) -> ControllerConfig {
        let s = &self.scenario;
        let mut config = ControllerConfig {
            k1: s.controller.k1,
            k2: s.controller.k2,
            max_speed: s.robots.max_speed_mps,
            max_turn_rate: s.robots.max_turn_rate_rps,
            lookahead: s.controller.lookahead_m,
            goal: self.goal(),
            // The team aims for the middle of the goal region: stopping right at its edge on a
            // noisy estimate would leave the true object just outside it.
            goal_tolerance: 0.5 * s.goal.tolerance_m,
            ..ControllerConfig::default()
        };
        self.margins.apply(&mut config);
        // A claim rides out one perception frame of failed tests.
        let frame_ms = 1e3 / s.perception.rate_hz;
        config.claim_grace_steps = (frame_ms / s.agents.period_ms).ceil().clamp(1.0, 100.0) as u32;
        let c = &s.controller;
        config.delta1 = c.delta1_m.unwrap_or(config.delta1);
        config.delta2 = c.delta2_m.unwrap_or(config.delta2);
        config.hysteresis = c.hysteresis_m.unwrap_or(config.hysteresis);
        config
    }

    /// Whether `robots` living robots can cage the object at this scenario's band (one
    /// winding search, cached, serves every team size).
    pub fn feasibility(&self, robots: usize) -> Feasibility {
        self.feasibility_margins.feasibility(robots)
    }

    /// The sentence a run prints and reports when `robots` robots cannot cage the object.
    pub fn infeasible_reason(&self, robots: usize) -> Option<String> {
        let f = self.feasibility(robots);
        (!f.feasible).then(|| {
            format!(
                "infeasible: {robots} robots of footprint {} cannot cage the object ({}){}: \
                 no chain of {robots} robots about it has every neighbouring pair overlapping by \
                 delta1 = {:.3} m (the winding test); {}",
                self.robot_footprint.describe(),
                self.scenario.object.shape.describe(),
                match self.scenario.controller.closure {
                    ClosureMode::Bounded => "",
                    ClosureMode::FullRotation => " against full rotation (controller.closure)",
                },
                self.controller_config().delta1,
                match f.min_robots {
                    Some(m) => format!("at least {m} robots are needed"),
                    None => format!(
                        "no team of up to {} robots can (the team size limit)",
                        caging_core::MAX_ROBOTS
                    ),
                },
            )
        })
    }
}

/// What the margins are derived from in a scenario.
fn margin_inputs(s: &Scenario, agent_timing: &[AgentTiming]) -> MarginInputs {
    let period_ms = agent_timing.iter().map(|t| t.period_ms).fold(0.0, f64::max);
    let p = &s.perception;
    MarginInputs {
        robots: s.robots.count,
        position_std: p.position_std_m,
        bound_sigma: p.bound_sigma,
        pose_age_s: (p.latency_ms + 1e3 / p.rate_hz + period_ms) / 1e3,
        period_s: period_ms / 1e3,
        max_speed: s.robots.max_speed_mps,
        k1: s.controller.k1,
    }
}

impl ShapeSpec {
    /// A short description for messages.
    pub fn describe(&self) -> String {
        match self {
            ShapeSpec::Polygon { vertices } => format!("polygon of {} vertices", vertices.len()),
            ShapeSpec::Regular {
                sides,
                circumradius_m,
            } => format!("regular {sides}-gon of circumradius {circumradius_m} m"),
            ShapeSpec::Rectangle { length_m, width_m } => {
                format!("rectangle {length_m} x {width_m} m")
            }
            ShapeSpec::Disc { radius_m } => format!("disc of radius {radius_m} m"),
        }
    }
}

impl Footprint {
    /// A short description for messages.
    pub fn describe(&self) -> String {
        match self {
            Footprint::Disc { radius_m } => format!("disc r={radius_m} m"),
            Footprint::Polygon { vertices } => {
                format!(
                    "polygon of {} vertices, radius {:.3} m",
                    vertices.len(),
                    self.radius()
                )
            }
        }
    }
}

impl Scenario {
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })
    }

    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    pub fn builtin_default() -> Self {
        Self::from_toml(DEFAULT_SCENARIO_TOML, "built-in default")
            .expect("the shipped default parses")
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serialises")
    }

    /// Validates every field and derives the concrete values.
    pub fn resolve(&self) -> Result<ResolvedScenario, ScenarioError> {
        positive("time_limit_s", self.time_limit_s)?;
        let object = shape_polygon("object.shape", &self.object.shape)?;
        positive("object.mass_kg", self.object.mass_kg)?;
        non_negative("object.friction", self.object.friction)?;
        finite("object.start.x", self.object.start.x)?;
        finite("object.start.y", self.object.start.y)?;
        finite("object.start.theta", self.object.start.theta)?;
        finite("goal.x", self.goal.x)?;
        finite("goal.y", self.goal.y)?;
        positive("goal.tolerance_m", self.goal.tolerance_m)?;

        let robots = &self.robots;
        if robots.count < 3 {
            return Err(invalid(
                "robots.count",
                robots.count,
                "at least 3 robots are needed: fewer can never cage a convex object",
            ));
        }
        if robots.count > MAX_ROBOTS {
            return Err(invalid(
                "robots.count",
                robots.count,
                format!("at most {MAX_ROBOTS} robots are supported (MAX_ROBOTS)"),
            ));
        }
        let footprint = match &robots.footprint {
            ShapeSpec::Disc { radius_m } => {
                positive("robots.footprint.radius_m", *radius_m)?;
                Footprint::Disc {
                    radius_m: *radius_m,
                }
            }
            other => Footprint::Polygon {
                vertices: to_pairs(shape_polygon("robots.footprint", other)?.vertices()),
            },
        };
        positive("robots.max_speed_mps", robots.max_speed_mps)?;
        positive("robots.max_accel_mps2", robots.max_accel_mps2)?;
        positive("robots.max_turn_rate_rps", robots.max_turn_rate_rps)?;
        positive("robots.mass_kg", robots.mass_kg)?;
        let robot_starts = self.start_poses()?;

        let c = &self.controller;
        positive("controller.k1", c.k1)?;
        positive("controller.k2", c.k2)?;
        // δ1 and δ2 (the band δ2 < δ1 < 0) and the hysteresis against them are checked by
        // the controller's own configuration and the margins' rules, below: the rules live in
        // caging-core only.
        for (field, value) in [
            ("controller.delta1_m", c.delta1_m),
            ("controller.delta2_m", c.delta2_m),
        ] {
            if let Some(v) = value {
                finite(field, v)?;
            }
        }
        if let Some(h) = c.hysteresis_m {
            non_negative("controller.hysteresis_m", h)?;
        }
        positive("controller.lookahead_m", c.lookahead_m)?;
        // Δ = ω_max·ΔT: a zero bound would claim the object never turns.
        positive("controller.object_omega_max_rps", c.object_omega_max_rps)?;

        let a = &self.agents;
        let mut agent_timing = vec![
            AgentTiming {
                period_ms: a.period_ms,
                budget_ms: a.budget_ms,
                overrun_policy: a.overrun_policy,
            };
            robots.count
        ];
        for (k, o) in a.overrides.iter().enumerate() {
            if o.robot >= robots.count {
                return Err(invalid(
                    format!("agents.overrides[{k}].robot"),
                    o.robot,
                    format!("must name a robot below robots.count = {}", robots.count),
                ));
            }
            let t = &mut agent_timing[o.robot];
            t.period_ms = o.period_ms.unwrap_or(t.period_ms);
            t.budget_ms = o.budget_ms.unwrap_or(t.budget_ms);
            t.overrun_policy = o.overrun_policy.unwrap_or(t.overrun_policy);
        }
        for (i, t) in agent_timing.iter().enumerate() {
            let field = |f: &str| {
                if a.overrides.iter().any(|o| o.robot == i) {
                    format!("agents.overrides (robot {i}).{f}")
                } else {
                    format!("agents.{f}")
                }
            };
            positive(&field("period_ms"), t.period_ms)?;
            positive(&field("budget_ms"), t.budget_ms)?;
            if t.budget_ms > t.period_ms {
                return Err(invalid(
                    field("budget_ms"),
                    t.budget_ms,
                    format!("must not exceed the period {} ms", t.period_ms),
                ));
            }
        }
        positive("agents.estimate_stale_ms", a.estimate_stale_ms)?;
        positive("agents.heartbeat_stale_ms", a.heartbeat_stale_ms)?;
        if let Some(p) = a.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(invalid(
                "agents.fifo_priority",
                p,
                "SCHED_FIFO priorities are 1 to 99",
            ));
        }

        let p = &self.perception;
        positive("perception.rate_hz", p.rate_hz)?;
        non_negative("perception.latency_ms", p.latency_ms)?;
        non_negative("perception.bearing_std_rad", p.bearing_std_rad)?;
        non_negative("perception.position_std_m", p.position_std_m)?;
        non_negative("perception.orientation_std_rad", p.orientation_std_rad)?;
        if !(0.0..1.0).contains(&p.dropout_probability) {
            return Err(invalid(
                "perception.dropout_probability",
                p.dropout_probability,
                "must be in [0, 1)",
            ));
        }
        positive("perception.bound_sigma", p.bound_sigma)?;

        let w = &self.world;
        positive("world.rate_hz", w.rate_hz)?;
        if w.rate_hz > 10_000.0 {
            return Err(invalid(
                "world.rate_hz",
                w.rate_hz,
                "at most 10000 steps per second",
            ));
        }
        if p.rate_hz > w.rate_hz {
            return Err(invalid(
                "perception.rate_hz",
                p.rate_hz,
                format!("cannot exceed world.rate_hz = {}", w.rate_hz),
            ));
        }
        positive("world.control_timeout_ms", w.control_timeout_ms)?;
        for (k, wall) in w.walls.iter().enumerate() {
            for (name, v) in [("from", wall.from), ("to", wall.to)] {
                finite(&format!("world.walls[{k}].{name}[0]"), v[0])?;
                finite(&format!("world.walls[{k}].{name}[1]"), v[1])?;
            }
            let length = (wall.to[0] - wall.from[0]).hypot(wall.to[1] - wall.from[1]);
            if length < MIN_WALL_LENGTH_M {
                return Err(invalid(
                    format!("world.walls[{k}]"),
                    format!("{:?} to {:?}", wall.from, wall.to),
                    format!("a wall needs a length of at least {MIN_WALL_LENGTH_M} m"),
                ));
            }
        }
        let latency_ticks = (p.latency_ms * w.rate_hz / 1e3).round() as u64;

        let robot_shape = match &footprint {
            Footprint::Disc { radius_m } => RobotShape::Disc { radius: *radius_m },
            Footprint::Polygon { .. } => RobotShape::Polygon(
                footprint
                    .polygon()
                    .ok_or_else(|| invalid("robots.footprint", "polygon", "not convex"))?,
            ),
        };
        let margins = Margins::derive(&object, &robot_shape, &margin_inputs(self, &agent_timing))
            .map_err(|e| self.margin_error(e))?
            .with_closure(c.closure);
        let mut resolved = ResolvedScenario {
            scenario: self.clone(),
            object_vertices: to_pairs(object.vertices()),
            robot_footprint_vertices: footprint.outline(),
            robot_footprint: footprint,
            robot_starts,
            agent_timing,
            latency_ticks,
            feasibility_margins: margins.clone(),
            margins,
        };
        let delta1 = resolved.controller_config().delta1;
        if delta1 != resolved.margins.delta1 {
            resolved.feasibility_margins = resolved.margins.clone().with_delta1(delta1);
        }
        // The controller's own rules (the δ band, 2·k1 + k2 ≤ max speed for Proposition 4,
        // ...) and the geometry every agent builds are checked here, with the controller's
        // code, so `caging check` and the launcher catch them before anything starts.
        resolved
            .controller_config()
            .validate()
            .map_err(|e| self.controller_error(e))?;
        resolved
            .margins
            .check(&resolved.controller_config())
            .map_err(|e| self.margin_error(e))?;
        CageGeometry::new(&object, resolved.robot_shape()).map_err(|e| {
            invalid(
                "robots.footprint",
                format!("{:?}", robots.footprint),
                e.to_string(),
            )
        })?;
        // world-sim trusts a resolved scenario: bodies must not start inside one another.
        resolved.check_start_overlaps()?;
        Ok(resolved)
    }

    /// The scenario field behind a margins error, with its value.
    fn margin_error(&self, error: MarginError) -> ScenarioError {
        let (field, value) = match &error {
            MarginError::Rule { field, value, .. } => {
                (scenario_field(field).to_string(), value.to_string())
            }
            MarginError::NoRoom { .. } | MarginError::BadInput { .. } => (
                "perception.position_std_m".to_string(),
                self.perception.position_std_m.to_string(),
            ),
            MarginError::Shape(_) => (
                "robots.footprint".to_string(),
                format!("{:?}", self.robots.footprint),
            ),
        };
        ScenarioError::Margins {
            field,
            value,
            source: error,
        }
    }

    /// The scenario field behind a controller configuration error, with its value.
    fn controller_error(&self, error: ConfigError) -> ScenarioError {
        let (field, value) = match &error {
            ConfigError::NonFinite { field, value }
            | ConfigError::NotPositive { field, value }
            | ConfigError::Negative { field, value } => {
                (scenario_field(field).to_string(), value.to_string())
            }
            ConfigError::Thresholds { delta1, delta2 } => {
                // The one that breaks the band: δ1 must be negative, then δ2 below it.
                if *delta1 < 0.0 {
                    ("controller.delta2_m".to_string(), delta2.to_string())
                } else {
                    ("controller.delta1_m".to_string(), delta1.to_string())
                }
            }
            ConfigError::Hysteresis { hysteresis, .. } => (
                "controller.hysteresis_m".to_string(),
                hysteresis.to_string(),
            ),
            ConfigError::GainsExceedSpeed { sum, .. } => (
                "controller.k1 / controller.k2 / robots.max_speed_mps".to_string(),
                format!("2·k1 + k2 = {sum}"),
            ),
            // Not scenario keys: caging-core's defaults, so only a changed default gets here.
            ConfigError::AngleMargin { value } => ("controller".to_string(), value.to_string()),
            ConfigError::Shape(_) => (
                "robots.footprint".to_string(),
                format!("{:?}", self.robots.footprint),
            ),
        };
        ScenarioError::Controller {
            field,
            value,
            source: error,
        }
    }

    fn start_poses(&self) -> Result<Vec<[f64; 3]>, ScenarioError> {
        let n = self.robots.count;
        let centre = [self.object.start.x, self.object.start.y];
        let facing = |x: f64, y: f64| (centre[1] - y).atan2(centre[0] - x);
        match &self.robots.start {
            StartSpec::Arc {
                radius_m,
                from_deg,
                to_deg,
            } => {
                positive("robots.start.radius_m", *radius_m)?;
                finite("robots.start.from_deg", *from_deg)?;
                finite("robots.start.to_deg", *to_deg)?;
                Ok((0..n)
                    .map(|k| {
                        let t = k as f64 / (n - 1) as f64;
                        let a = (from_deg + t * (to_deg - from_deg)).to_radians();
                        let (x, y) = (
                            centre[0] + radius_m * a.cos(),
                            centre[1] + radius_m * a.sin(),
                        );
                        [x, y, facing(x, y)]
                    })
                    .collect())
            }
            StartSpec::Circle { radius_m, jitter_m } => {
                positive("robots.start.radius_m", *radius_m)?;
                non_negative("robots.start.jitter_m", *jitter_m)?;
                // A small deterministic generator: the start must not depend on a crate's
                // stream across versions.
                let mut state = self.seed ^ 0x9E37_79B9_7F4A_7C15;
                let mut unit = || {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
                };
                Ok((0..n)
                    .map(|k| {
                        let a = k as f64 * core::f64::consts::TAU / n as f64
                            + unit() * jitter_m / radius_m;
                        let r = radius_m + unit() * jitter_m;
                        let (x, y) = (centre[0] + r * a.cos(), centre[1] + r * a.sin());
                        [x, y, facing(x, y)]
                    })
                    .collect())
            }
            StartSpec::Poses { poses } => {
                if poses.len() != n {
                    return Err(invalid(
                        "robots.start.poses",
                        format!("{} poses", poses.len()),
                        format!("one pose per robot is needed (robots.count = {n})"),
                    ));
                }
                for (k, p) in poses.iter().enumerate() {
                    for (c, v) in p.iter().enumerate() {
                        finite(&format!("robots.start.poses[{k}][{c}]"), *v)?;
                    }
                }
                Ok(poses.clone())
            }
        }
    }
}

fn to_pairs(vertices: &[DVec2]) -> Vec<[f64; 2]> {
    vertices.iter().map(|v| [v.x, v.y]).collect()
}

fn shape_polygon(field: &str, shape: &ShapeSpec) -> Result<ConvexPolygon, ScenarioError> {
    let result = match shape {
        ShapeSpec::Polygon { vertices } => {
            for (k, v) in vertices.iter().enumerate() {
                finite(&format!("{field}.vertices[{k}][0]"), v[0])?;
                finite(&format!("{field}.vertices[{k}][1]"), v[1])?;
            }
            ConvexPolygon::new(vertices.iter().map(|v| DVec2::new(v[0], v[1])).collect())
        }
        ShapeSpec::Regular {
            sides,
            circumradius_m,
        } => {
            positive(&format!("{field}.circumradius_m"), *circumradius_m)?;
            if !(3..=64).contains(sides) {
                return Err(invalid(format!("{field}.sides"), sides, "must be 3 to 64"));
            }
            ConvexPolygon::regular(*sides, *circumradius_m)
        }
        ShapeSpec::Rectangle { length_m, width_m } => {
            positive(&format!("{field}.length_m"), *length_m)?;
            positive(&format!("{field}.width_m"), *width_m)?;
            ConvexPolygon::rectangle(*length_m, *width_m)
        }
        ShapeSpec::Disc { radius_m } => {
            return Err(invalid(
                format!("{field}.kind"),
                format!("disc (radius {radius_m})"),
                "the object must be a convex polygon (polygon, regular or rectangle)",
            ));
        }
    };
    result.map_err(|e| invalid(field, format!("{shape:?}"), e.to_string()))
}

fn finite(field: &str, value: f64) -> Result<(), ScenarioError> {
    if !value.is_finite() {
        return Err(invalid(field, value, "must be a finite number"));
    }
    Ok(())
}

fn positive(field: &str, value: f64) -> Result<(), ScenarioError> {
    finite(field, value)?;
    if value <= 0.0 {
        return Err(invalid(field, value, "must be positive"));
    }
    Ok(())
}

fn non_negative(field: &str, value: f64) -> Result<(), ScenarioError> {
    finite(field, value)?;
    if value < 0.0 {
        return Err(invalid(field, value, "must not be negative"));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
