//! The Foxglove views of a run, built from the observations: the scene (`foxglove.SceneUpdate`:
//! object and robot polygons, each robot's C-obstacle, the closure region, the goal), the bodies'
//! frames (`foxglove.FrameTransforms`) and the launcher's log (`foxglove.Log`).

use caging_core::truth::{c_obstacle, closure_region};
use caging_core::{ConvexPolygon, Mode};
use caging_runtime::{AgentStatus, Pose2, ResolvedScenario, WorldState};
use foxglove::messages::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, Quaternion, SceneEntity,
    SceneUpdate, TextPrimitive, Timestamp, TriangleListPrimitive, Vector3, line_primitive,
};
use glam::DVec2;

/// The frame the world-fixed entities are drawn in.
pub const WORLD_FRAME: &str = "world";
pub const OBJECT_FRAME: &str = "object";

pub fn robot_frame(i: usize) -> String {
    format!("robot-{i}")
}

/// A time for a Foxglove message: `ns` since the Unix epoch.
pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new(
        (ns / 1_000_000_000).min(u32::MAX as u64) as u32,
        (ns % 1_000_000_000) as u32,
    )
}

/// What the latest status of one agent says, for drawing it.
#[derive(Clone, Copy, Default)]
pub struct AgentView {
    pub mode: Option<Mode>,
    pub closure_claimed: bool,
}

impl AgentView {
    pub fn of(status: &AgentStatus) -> Self {
        Self {
            mode: Mode::from_u8(status.mode),
            closure_claimed: status.closure_claimed == 1,
        }
    }
}

/// The colour a robot and its C-obstacle are drawn in: by its mode.
pub fn mode_colour(mode: Option<Mode>) -> Color {
    let (r, g, b) = match mode {
        None => (0.6, 0.6, 0.6),
        Some(Mode::Approach) => (0.35, 0.55, 0.95),
        Some(Mode::Enclose) => (0.95, 0.6, 0.15),
        Some(Mode::MaintainClosure) => (0.75, 0.8, 0.2),
        Some(Mode::GoToGoal) => (0.2, 0.75, 0.35),
        Some(Mode::SafeStop) => (0.9, 0.2, 0.2),
        Some(Mode::Done) => (0.55, 0.3, 0.85),
    };
    Color { r, g, b, a: 1.0 }
}

fn with_alpha(c: Color, a: f64) -> Color {
    Color { a, ..c }
}

const OBJECT_COLOUR: Color = Color {
    r: 0.45,
    g: 0.3,
    b: 0.15,
    a: 0.9,
};
const CLOSURE_COLOUR: Color = Color {
    r: 0.1,
    g: 0.8,
    b: 0.3,
    a: 1.0,
};
const GOAL_COLOUR: Color = Color {
    r: 0.9,
    g: 0.1,
    b: 0.5,
    a: 1.0,
};
const GOAL_SIDES: usize = 32;

/// The scene's fixed geometry, from the scenario.
pub struct SceneGeometry {
    object: ConvexPolygon,
    /// The robots' footprint in their body frame.
    outline: Vec<DVec2>,
    goal: DVec2,
    goal_tolerance: f64,
}

fn point(v: DVec2) -> Point3 {
    Point3 {
        x: v.x,
        y: v.y,
        z: 0.0,
    }
}

/// A planar pose lifted to 3D: z = 0, turned about the z axis.
pub fn pose(p: &Pose2) -> Pose {
    let half = p.theta / 2.0;
    Pose {
        position: Some(Vector3 {
            x: p.x,
            y: p.y,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: half.sin(),
            w: half.cos(),
        }),
    }
}

fn identity() -> Pose {
    pose(&Pose2::ZERO)
}

/// A closed outline.
fn line_loop(points: &[DVec2], thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineLoop as i32,
        pose: Some(identity()),
        thickness,
        scale_invariant: false,
        points: points.iter().copied().map(point).collect(),
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// A convex polygon filled, as a fan of triangles.
fn filled(convex: &[DVec2], color: Color) -> TriangleListPrimitive {
    let points = (1..convex.len().saturating_sub(1))
        .flat_map(|k| [convex[0], convex[k], convex[k + 1]])
        .map(point)
        .collect();
    TriangleListPrimitive {
        pose: Some(identity()),
        points,
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(id: String, frame_id: String, stamp: Timestamp) -> SceneEntity {
    SceneEntity {
        timestamp: Some(stamp),
        frame_id,
        id,
        // A body's entity moves with its frame between two scene updates.
        frame_locked: true,
        ..SceneEntity::default()
    }
}

impl SceneGeometry {
    pub fn new(resolved: &ResolvedScenario) -> Self {
        Self {
            object: resolved.object_polygon(),
            outline: resolved
                .robot_footprint_vertices
                .iter()
                .map(|v| DVec2::new(v[0], v[1]))
                .collect(),
            goal: resolved.goal(),
            goal_tolerance: resolved.scenario.goal.tolerance_m,
        }
    }

    /// Every body's frame in the world frame.
    pub fn transforms(&self, w: &WorldState, stamp: Timestamp) -> FrameTransforms {
        let transform = |child: String, p: &Pose2| {
            let pose = pose(p);
            FrameTransform {
                timestamp: Some(stamp),
                parent_frame_id: WORLD_FRAME.to_string(),
                child_frame_id: child,
                translation: pose.position,
                rotation: pose.orientation,
            }
        };
        let mut transforms = vec![transform(OBJECT_FRAME.to_string(), &w.object_pose)];
        transforms.extend(
            w.robots()
                .iter()
                .enumerate()
                .map(|(i, r)| transform(robot_frame(i), &r.pose)),
        );
        FrameTransforms { transforms }
    }

    /// The whole scene at world state `w`, robots coloured by their agents' modes.
    pub fn scene(&self, w: &WorldState, agents: &[AgentView], stamp: Timestamp) -> SceneUpdate {
        let object_body = self.object.vertices();
        let mut object = entity("object".into(), OBJECT_FRAME.into(), stamp);
        object.triangles.push(filled(object_body, OBJECT_COLOUR));
        object.lines.push(line_loop(
            object_body,
            0.006,
            with_alpha(OBJECT_COLOUR, 1.0),
        ));
        let mut entities = vec![object];

        let mut footprints = Vec::new();
        for (i, r) in w.robots().iter().enumerate() {
            let view = agents.get(i).copied().unwrap_or_default();
            let colour = mode_colour(view.mode);
            let mut robot = entity(robot_frame(i), robot_frame(i), stamp);
            let mut obstacle = entity(format!("c_obstacle/robot-{i}"), WORLD_FRAME.into(), stamp);
            if r.present == 1 {
                robot.triangles.push(filled(&self.outline, colour));
                let mode = view.mode.map_or("no status", |m| m.as_str());
                let claim = if view.closure_claimed {
                    ", claims closure"
                } else {
                    ""
                };
                robot.texts.push(TextPrimitive {
                    pose: Some(pose(&Pose2::new(0.0, 0.0, 0.0))),
                    billboard: true,
                    font_size: 12.0,
                    scale_invariant: true,
                    color: Some(colour),
                    text: format!("robot-{i}: {mode}{claim}"),
                });
                let rot = DVec2::from_angle(r.pose.theta);
                let footprint: Vec<DVec2> = self
                    .outline
                    .iter()
                    .map(|v| r.pose.position() + rot.rotate(*v))
                    .collect();
                let hull = c_obstacle(&self.object, w.object_pose.theta, &footprint);
                let ring: Vec<DVec2> = hull
                    .exterior()
                    .points()
                    .map(|p| DVec2::new(p.x(), p.y()))
                    .collect();
                // The ring repeats its first point; a loop closes itself.
                let open = &ring[..ring.len().saturating_sub(1)];
                obstacle
                    .lines
                    .push(line_loop(open, 0.004, with_alpha(colour, 0.8)));
                footprints.push(footprint);
            }
            obstacle.frame_locked = false;
            entities.push(robot);
            entities.push(obstacle);
        }

        let mut closure = entity("closure_region".into(), WORLD_FRAME.into(), stamp);
        closure.frame_locked = false;
        for hole in closure_region(&self.object, w.object_pose.theta, &footprints) {
            let open = &hole[..hole.len().saturating_sub(1)];
            closure.lines.push(line_loop(open, 0.008, CLOSURE_COLOUR));
        }
        entities.push(closure);

        let mut goal = entity("goal".into(), WORLD_FRAME.into(), stamp);
        goal.frame_locked = false;
        let circle: Vec<DVec2> = (0..GOAL_SIDES)
            .map(|k| {
                self.goal
                    + DVec2::from_angle(k as f64 * std::f64::consts::TAU / GOAL_SIDES as f64)
                        * self.goal_tolerance
            })
            .collect();
        goal.lines.push(line_loop(&circle, 0.005, GOAL_COLOUR));
        entities.push(goal);

        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}
