//! The simulated world: a rapier2d rigid-body engine (f32 inside, f64 samples outside) with a
//! passive convex object that slides on the ground with Coulomb friction, robots driven to
//! their latest (limited) velocity command, optional static walls, and the goal test.
//!
//! [`World`] is the physics alone, with no I/O and no clock: the process loop around it is in
//! [`run`]. It is deterministic: the same scenario and the same command sequence give
//! bit-identical states (single-threaded rapier, bodies created and visited in a fixed order).
//!
//! # Model
//!
//! - The plane is seen from above: no gravity in the engine. Ground friction is applied by the
//!   world itself after every engine step (see [`World::step`]).
//! - **Ground friction (Coulomb)**: a sliding body decelerates at μ·g, so each step its
//!   centre-of-mass speed is reduced by μ·g·dt, capped at the current speed (so it stops in
//!   finite time with velocity exactly 0, and never reverses). Spinning is braked likewise
//!   with the angular deceleration of uniform-pressure Coulomb friction about the centre of
//!   mass, α = μ·g·r_f / k², where r_f is the mean distance of the footprint's area from its
//!   centroid (the torque arm) and k² the mean squared distance (I = m·k²). Translation and
//!   rotation are braked independently (the coupled law slows a body that both slides and
//!   spins a little less; the decoupled one is conservative and always stops).
//! - **Robots** are dynamic bodies with velocity-controlled, traction-limited motors. Each
//!   step, before the engine step, the commanded velocity is clamped to `max_speed_mps` /
//!   `max_turn_rate_rps`, and the motor setpoint moves towards it by at most
//!   `max_accel_mps2·dt` (linear) and `max_accel_mps2 / footprint radius · dt` (angular: the
//!   wheel acceleration limit at the rim). The wheels then bring the body's velocity towards
//!   the setpoint, by at most the traction limit per step (`μ_t·g·dt` with
//!   [`TRACTION_COEFFICIENT`], never less than `max_accel_mps2·dt`), and contacts are
//!   resolved by the engine: robots push the object and each other with at most their
//!   traction force `μ_t·m·g`, and never pass through anything. In free motion the body's
//!   velocity is the setpoint exactly, so the speed and acceleration limits hold; when
//!   blocked the body lags its setpoint, as a real velocity-controlled robot does.
//! - **Differential drive**: `command.vx` is the forward speed along the heading, `omega` the
//!   turn rate, `vy` is ignored. The wheels drive the forward setpoint along the current
//!   heading before the step, and after the step the velocity of the reference point is
//!   projected on the heading (wheels do not slide sideways: contact impulses cannot leave a
//!   lateral velocity).
//! - **Control timeout**: a robot whose last accepted command is older (in simulated time)
//!   than `world.control_timeout_ms`, or that never got one, is commanded to zero and so
//!   brakes at the acceleration limit.
//! - **Dead robots**: `alive = 0`. With `dead_robot = passive` the motors are cut: the body is
//!   no longer driven and slides with ground friction [`PASSIVE_ROBOT_FRICTION`]; with
//!   `remove` the body leaves the arena (`present = 0`, its last pose frozen).
//! - Poses and twists are of each body's reference point (its body-frame origin), not of the
//!   centre of mass; headings are wrapped to (−π, π].

pub mod cli;
pub mod lockstep;

pub mod run;

use caging_runtime::samples::{Control, MAX_ROBOTS, Pose2, RobotTruth, Twist2, WorldState};
use caging_runtime::scenario::{
    DeadRobotPolicy, Footprint, Kinematics, ResolvedScenario, START_OVERLAP_TOLERANCE_M,
};
use rapier2d::parry;
use rapier2d::prelude::*;

/// Standard gravity (m/s²) for ground friction.
pub const GRAVITY: f64 = 9.81;

/// Ground-friction coefficient of a dead robot whose motors are cut (`dead_robot = passive`):
/// its wheels roll with resistance, so it can be pushed aside but does not coast away.
pub const PASSIVE_ROBOT_FRICTION: f64 = 0.5;

/// Wheel-ground traction coefficient of a live robot: its motors push with at most
/// `TRACTION_COEFFICIENT · m · g`.
pub const TRACTION_COEFFICIENT: f64 = 0.8;

/// Friction coefficient of body-body contacts (robot-object, robot-robot, walls).
pub const CONTACT_FRICTION: f32 = 0.2;

/// Rapier's length unit (m): a typical body size. Its allowed penetration is 0.005 of it.
const LENGTH_UNIT: f32 = 0.2;

/// Rapier's allowed linear error (m) with our length unit: contacts may penetrate this much
/// (plus a little solver slack) while resolved.
pub fn engine_penetration_tolerance() -> f64 {
    (IntegrationParameters::default().normalized_allowed_linear_error * LENGTH_UNIT) as f64
}

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("{what} is not a usable convex polygon for the physics engine")]
    Shape { what: String },
    #[error("scenario has {count} robots; world-sim supports 1 to {MAX_ROBOTS}")]
    RobotCount { count: usize },
}

/// What [`World::apply_command`] did with a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    Accepted,
    /// The robot is dead: its motors are cut, commands are ignored.
    IgnoredDead,
    /// The command's `drive` does not match the robot's kinematics.
    WrongDrive,
    /// No such robot.
    UnknownRobot,
}

/// Ground friction of one body, as velocity decrements per step.
#[derive(Debug, Clone, Copy)]
struct GroundFriction {
    /// μ·g·dt (m/s per step).
    dv: f64,
    /// μ·g·r_f/k²·dt (rad/s per step).
    dw: f64,
}

impl GroundFriction {
    fn new(mu: f64, shape: &AreaMoments, dt: f64) -> Self {
        Self {
            dv: mu * GRAVITY * dt,
            dw: mu * GRAVITY * shape.mean_radius / shape.mean_radius_sq * dt,
        }
    }
}

/// Area moments of a uniform footprint about its centroid.
#[derive(Debug, Clone, Copy)]
struct AreaMoments {
    mean_radius: f64,
    mean_radius_sq: f64,
}

impl AreaMoments {
    fn disc(radius: f64) -> Self {
        Self {
            mean_radius: 2.0 * radius / 3.0,
            mean_radius_sq: radius * radius / 2.0,
        }
    }

    /// Numerical integration over a 200×200 grid of the polygon's bounding box.
    fn polygon(vertices: &[[f64; 2]]) -> Self {
        const N: usize = 200;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for v in vertices {
            for k in 0..2 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let inside = |p: [f64; 2]| {
            (0..vertices.len()).all(|k| {
                let a = vertices[k];
                let b = vertices[(k + 1) % vertices.len()];
                (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
            })
        };
        let cell = |k: usize, j: usize| lo[k] + (j as f64 + 0.5) * (hi[k] - lo[k]) / N as f64;
        let mut points = Vec::new();
        for i in 0..N {
            for j in 0..N {
                let p = [cell(0, i), cell(1, j)];
                if inside(p) {
                    points.push(p);
                }
            }
        }
        let count = points.len().max(1) as f64;
        let c = points
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        let c = [c[0] / count, c[1] / count];
        let (mut r, mut r2) = (0.0, 0.0);
        for p in &points {
            let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
            r += d2.sqrt();
            r2 += d2;
        }
        Self {
            mean_radius: r / count,
            mean_radius_sq: (r2 / count).max(f64::MIN_POSITIVE),
        }
    }
}

/// Per-robot motion limits, per step.
#[derive(Debug, Clone, Copy)]
struct DriveLimits {
    max_speed: f64,
    max_turn_rate: f64,
    /// Largest change of linear velocity in one step (m/s).
    dv: f64,
    /// Largest change of angular velocity in one step (rad/s).
    dw: f64,
    /// Largest change of the body's linear velocity the wheels can make in one step (m/s).
    traction_dv: f64,
    /// Likewise for the angular velocity (rad/s).
    traction_dw: f64,
}

#[derive(Debug, Clone)]
struct Robot {
    body: RigidBodyHandle,
    collider: ColliderHandle,
    command: Twist2,
    /// The motor setpoint after limits: world-frame (vx, vy) for holonomic robots, forward
    /// speed in `vx` for differential drive; `omega` the turn rate.
    setpoint: Twist2,
    /// Tick at which the last command was accepted.
    last_command_tick: Option<u64>,
    alive: bool,
    present: bool,
    /// The pose at removal (`present == false`).
    frozen_pose: Pose2,
}

/// The physics of one run.
pub struct World {
    physics: PhysicsWorld,
    object: RigidBodyHandle,
    object_collider: ColliderHandle,
    robots: Vec<Robot>,
    kinematics: Kinematics,
    dead_policy: DeadRobotPolicy,
    limits: DriveLimits,
    object_friction: GroundFriction,
    passive_robot_friction: GroundFriction,
    /// Commands older than this many ticks have timed out.
    timeout_ticks: f64,
    goal: [f64; 2],
    goal_tolerance: f64,
    dt: f64,
    dt_ns: u64,
    tick: u64,
}

fn v2(x: f64, y: f64) -> Vector {
    Vector::new(x as f32, y as f32)
}

fn clamp_norm(x: f64, y: f64, max: f64) -> (f64, f64) {
    let n = x.hypot(y);
    if n > max && n > 0.0 {
        (x * max / n, y * max / n)
    } else {
        (x, y)
    }
}

fn polygon_collider(vertices: &[[f64; 2]], what: &str) -> Result<ColliderBuilder, WorldError> {
    let points: Vec<Vector> = vertices.iter().map(|v| v2(v[0], v[1])).collect();
    ColliderBuilder::convex_polyline(points).ok_or_else(|| WorldError::Shape {
        what: what.to_string(),
    })
}

/// Velocity of the body's reference point (its translation) and its angular velocity.
fn reference_twist(body: &RigidBody) -> (f64, f64, f64) {
    let v = body.velocity_at_point(body.translation());
    (v.x as f64, v.y as f64, body.angvel() as f64)
}

/// Sets the body's velocity so that its reference point moves at (vx, vy) and it turns at w.
fn set_reference_twist(body: &mut RigidBody, vx: f64, vy: f64, w: f64) {
    let r = body.center_of_mass() - body.translation();
    let (rx, ry) = (r.x as f64, r.y as f64);
    // v_com = v_ref + ω × (com − ref)
    body.set_linvel(v2(vx - w * ry, vy + w * rx), true);
    body.set_angvel(w as f32, true);
}

fn body_pose(body: &RigidBody) -> Pose2 {
    let t = body.translation();
    Pose2::new(t.x as f64, t.y as f64, body.rotation().angle() as f64)
}

fn apply_ground_friction(body: &mut RigidBody, friction: &GroundFriction) {
    let v = body.linvel();
    let (vx, vy) = (v.x as f64, v.y as f64);
    let speed = vx.hypot(vy);
    let new_linvel = if speed <= friction.dv {
        Vector::ZERO
    } else {
        let k = (speed - friction.dv) / speed;
        v2(vx * k, vy * k)
    };
    let w = body.angvel() as f64;
    let new_angvel = if w.abs() <= friction.dw {
        0.0
    } else {
        w - friction.dw.copysign(w)
    };
    // No wake-up: a body at rest stays asleep-eligible; contacts wake it.
    body.set_linvel(new_linvel, false);
    body.set_angvel(new_angvel as f32, false);
}

impl World {
    pub fn new(scenario: &ResolvedScenario) -> Result<Self, WorldError> {
        let s = &scenario.scenario;
        let n = scenario.robot_count();
        if n == 0 || n > MAX_ROBOTS {
            return Err(WorldError::RobotCount { count: n });
        }
        let dt = 1.0 / s.world.rate_hz;
        let mut physics = PhysicsWorld {
            gravity: Vector::ZERO,
            ..PhysicsWorld::default()
        };
        physics.integration_parameters.dt = dt as f32;
        physics.integration_parameters.length_unit = LENGTH_UNIT;

        // The object: a passive dynamic body; mass from the scenario, inertia from the shape.
        let o = &s.object.start;
        let object = physics.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(v2(o.x, o.y))
                .rotation(o.theta as f32)
                .ccd_enabled(true)
                .can_sleep(false),
        );
        let object_collider = physics.insert_collider(
            polygon_collider(&scenario.object_vertices, "object.shape")?
                .mass(s.object.mass_kg as f32)
                .friction(CONTACT_FRICTION)
                .restitution(0.0),
            Some(object),
        );

        let footprint_moments = match &scenario.robot_footprint {
            Footprint::Disc { radius_m } => AreaMoments::disc(*radius_m),
            Footprint::Polygon { vertices } => AreaMoments::polygon(vertices),
        };
        let mut robots = Vec::with_capacity(n);
        for i in 0..n {
            let start = scenario.robot_start(i);
            let body = physics.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(v2(start.x, start.y))
                    .rotation(start.theta as f32)
                    .ccd_enabled(true)
                    .can_sleep(false),
            );
            let shape = match &scenario.robot_footprint {
                Footprint::Disc { radius_m } => ColliderBuilder::ball(*radius_m as f32),
                Footprint::Polygon { vertices } => polygon_collider(vertices, "robots.footprint")?,
            };
            let collider = physics.insert_collider(
                shape
                    .mass(s.robots.mass_kg as f32)
                    .friction(CONTACT_FRICTION)
                    .restitution(0.0),
                Some(body),
            );
            robots.push(Robot {
                body,
                collider,
                command: Twist2::ZERO,
                setpoint: Twist2::ZERO,
                last_command_tick: None,
                alive: true,
                present: true,
                frozen_pose: start,
            });
        }

        if !s.world.walls.is_empty() {
            let ground = physics.insert_body(RigidBodyBuilder::fixed());
            // Zero-length walls are refused by `Scenario::resolve`.
            for wall in &s.world.walls {
                let (a, b) = (wall.from, wall.to);
                physics.insert_collider(
                    ColliderBuilder::segment(v2(a[0], a[1]), v2(b[0], b[1]))
                        .friction(CONTACT_FRICTION)
                        .restitution(0.0),
                    Some(ground),
                );
            }
        }

        let radius = scenario.robot_footprint.radius();
        let r = &s.robots;
        let world = Self {
            physics,
            object,
            object_collider,
            robots,
            kinematics: r.kinematics,
            dead_policy: s.world.dead_robot,
            limits: DriveLimits {
                max_speed: r.max_speed_mps,
                max_turn_rate: r.max_turn_rate_rps,
                dv: r.max_accel_mps2 * dt,
                dw: r.max_accel_mps2 / radius * dt,
                traction_dv: (TRACTION_COEFFICIENT * GRAVITY).max(r.max_accel_mps2) * dt,
                traction_dw: (TRACTION_COEFFICIENT * GRAVITY).max(r.max_accel_mps2) / radius * dt,
            },
            object_friction: GroundFriction::new(
                s.object.friction,
                &AreaMoments::polygon(&scenario.object_vertices),
                dt,
            ),
            passive_robot_friction: GroundFriction::new(
                PASSIVE_ROBOT_FRICTION,
                &footprint_moments,
                dt,
            ),
            timeout_ticks: s.world.control_timeout_ms * 1e-3 / dt,
            goal: [s.goal.x, s.goal.y],
            goal_tolerance: s.goal.tolerance_m,
            dt,
            dt_ns: (dt * 1e9).round() as u64,
            tick: 0,
        };
        // `Scenario::resolve` refused start poses that overlap (the engine measures in f32:
        // a little slack on top of the tolerance).
        debug_assert!(
            world.max_penetration() <= START_OVERLAP_TOLERANCE_M + 1e-5,
            "bodies overlap at the start by {} m: the scenario was not resolved",
            world.max_penetration()
        );
        Ok(world)
    }

    /// How deep two colliders interpenetrate (m), 0 when apart.
    fn penetration_depth(&self, a: ColliderHandle, b: ColliderHandle) -> f64 {
        let (ca, cb) = (&self.physics.colliders[a], &self.physics.colliders[b]);
        match parry::query::contact(ca.position(), ca.shape(), cb.position(), cb.shape(), 0.0) {
            Ok(Some(contact)) => (-contact.dist).max(0.0) as f64,
            _ => 0.0,
        }
    }

    /// The deepest interpenetration (m) between any two present bodies (object, robots,
    /// walls) right now, measured with parry on the current poses. O(n²): for tests and
    /// diagnostics, not for the loop.
    pub fn max_penetration(&self) -> f64 {
        let mut handles = vec![self.object_collider];
        handles.extend(self.robots.iter().filter(|r| r.present).map(|r| r.collider));
        let walls: Vec<ColliderHandle> = self
            .physics
            .colliders
            .iter()
            .filter(|(_, c)| {
                c.parent()
                    .is_some_and(|p| self.physics.bodies[p].is_fixed())
            })
            .map(|(h, _)| h)
            .collect();
        let mut deepest: f64 = 0.0;
        for (k, a) in handles.iter().enumerate() {
            for b in handles[k + 1..].iter().chain(walls.iter()) {
                deepest = deepest.max(self.penetration_depth(*a, *b));
            }
        }
        deepest
    }

    pub fn robot_count(&self) -> usize {
        self.robots.len()
    }

    /// Steps taken so far.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The fixed physics step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn robot_alive(&self, robot: usize) -> bool {
        self.robots.get(robot).is_some_and(|r| r.alive)
    }

    pub fn robot_present(&self, robot: usize) -> bool {
        self.robots.get(robot).is_some_and(|r| r.present)
    }

    /// Takes `cmd.command` as robot `robot`'s velocity command from now on (until the next one
    /// or the control timeout). `mode` is not interpreted: a SafeStop is just a zero command.
    /// For a differential-drive robot `command.vy` is ignored.
    pub fn apply_command(&mut self, robot: usize, cmd: &Control) -> CommandOutcome {
        let tick = self.tick;
        let expected = self.kinematics as u8;
        let Some(r) = self.robots.get_mut(robot) else {
            return CommandOutcome::UnknownRobot;
        };
        if !r.alive {
            return CommandOutcome::IgnoredDead;
        }
        if cmd.drive != expected {
            return CommandOutcome::WrongDrive;
        }
        r.command = cmd.command;
        r.last_command_tick = Some(tick);
        CommandOutcome::Accepted
    }

    /// Marks robot `robot` dead (irreversible): motors cut, then passive or removed according
    /// to `world.dead_robot`.
    pub fn set_dead(&mut self, robot: usize) {
        let Some(r) = self.robots.get_mut(robot) else {
            return;
        };
        if !r.alive {
            return;
        }
        r.alive = false;
        r.command = Twist2::ZERO;
        if self.dead_policy == DeadRobotPolicy::Remove && r.present {
            r.frozen_pose = body_pose(&self.physics.bodies[r.body]);
            r.present = false;
            self.physics.remove_body_with_colliders(r.body, true);
        }
    }

    /// One fixed step of dt: drive the live robots to their limited commands, step the
    /// engine, apply ground friction to the object and the passive robots, and keep
    /// differential-drive robots from sliding sideways. Allocation-free on the world's side.
    pub fn step(&mut self) {
        for i in 0..self.robots.len() {
            self.drive(i);
        }
        self.physics.step();
        let object = &mut self.physics.bodies[self.object];
        apply_ground_friction(object, &self.object_friction);
        for r in &self.robots {
            if !r.present {
                continue;
            }
            let body = &mut self.physics.bodies[r.body];
            if !r.alive {
                apply_ground_friction(body, &self.passive_robot_friction);
            } else if self.kinematics == Kinematics::DifferentialDrive {
                let (vx, vy, w) = reference_twist(body);
                let theta = body.rotation().angle() as f64;
                let (c, s) = (theta.cos(), theta.sin());
                let forward = vx * c + vy * s;
                set_reference_twist(body, forward * c, forward * s, w);
            }
        }
        self.tick += 1;
    }

    fn drive(&mut self, i: usize) {
        let tick = self.tick;
        let l = self.limits;
        let timeout_ticks = self.timeout_ticks;
        let kinematics = self.kinematics;
        let r = &mut self.robots[i];
        if !r.alive || !r.present {
            return;
        }
        let timed_out = r
            .last_command_tick
            .is_none_or(|t| (tick - t) as f64 > timeout_ticks);
        let cmd = if timed_out { Twist2::ZERO } else { r.command };
        let sp = &mut r.setpoint;
        let body = &mut self.physics.bodies[r.body];
        let (tx, ty) = match kinematics {
            Kinematics::Holonomic => {
                let (tx, ty) = clamp_norm(cmd.vx, cmd.vy, l.max_speed);
                let (dx, dy) = clamp_norm(tx - sp.vx, ty - sp.vy, l.dv);
                sp.vx += dx;
                sp.vy += dy;
                (sp.vx, sp.vy)
            }
            Kinematics::DifferentialDrive => {
                let target = cmd.vx.clamp(-l.max_speed, l.max_speed);
                sp.vx += (target - sp.vx).clamp(-l.dv, l.dv);
                sp.vy = 0.0;
                let theta = body.rotation().angle() as f64;
                (sp.vx * theta.cos(), sp.vx * theta.sin())
            }
        };
        let tw = cmd.omega.clamp(-l.max_turn_rate, l.max_turn_rate);
        sp.omega += (tw - sp.omega).clamp(-l.dw, l.dw);
        // Traction: the wheels move the body's velocity towards the setpoint, boundedly.
        let (vx, vy, w) = reference_twist(body);
        let (dx, dy) = clamp_norm(tx - vx, ty - vy, l.traction_dv);
        let nw = w + (sp.omega - w).clamp(-l.traction_dw, l.traction_dw);
        set_reference_twist(body, vx + dx, vy + dy, nw);
    }

    /// Writes the current truth into `state` (everything but `truth_stamp_ns`, which the
    /// publisher stamps: the World has no clock, so states stay comparable bit for bit).
    pub fn fill_state(&self, state: &mut WorldState) {
        state.tick = self.tick;
        state.sim_time_ns = self.tick * self.dt_ns;
        let object = &self.physics.bodies[self.object];
        state.object_pose = body_pose(object);
        let (vx, vy, w) = reference_twist(object);
        state.object_twist = Twist2 { vx, vy, omega: w };
        state.robot_count = self.robots.len() as u32;
        let dx = state.object_pose.x - self.goal[0];
        let dy = state.object_pose.y - self.goal[1];
        state.object_at_goal = u8::from(dx.hypot(dy) <= self.goal_tolerance);
        for (r, truth) in self.robots.iter().zip(state.robots.iter_mut()) {
            *truth = if r.present {
                let body = &self.physics.bodies[r.body];
                let (vx, vy, w) = reference_twist(body);
                RobotTruth {
                    pose: body_pose(body),
                    twist: Twist2 { vx, vy, omega: w },
                    alive: u8::from(r.alive),
                    present: 1,
                    _reserved: [0; 6],
                }
            } else {
                RobotTruth {
                    pose: r.frozen_pose,
                    twist: Twist2::ZERO,
                    alive: 0,
                    present: 0,
                    _reserved: [0; 6],
                }
            };
        }
        for truth in &mut state.robots[self.robots.len()..] {
            *truth = RobotTruth::ZERO;
        }
    }

    /// The current truth (`truth_stamp_ns` = 0; see [`World::fill_state`]).
    pub fn state(&self) -> WorldState {
        let mut state = WorldState::ZERO;
        self.fill_state(&mut state);
        state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_and_polygon_moments_agree_for_a_fine_polygon() {
        let r = 0.1;
        let verts: Vec<[f64; 2]> = (0..64)
            .map(|k| {
                let a = k as f64 * core::f64::consts::TAU / 64.0;
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        let p = AreaMoments::polygon(&verts);
        let d = AreaMoments::disc(r);
        assert!((p.mean_radius - d.mean_radius).abs() < 0.01 * r);
        assert!((p.mean_radius_sq - d.mean_radius_sq).abs() < 0.02 * r * r);
    }

    #[test]
    fn square_moments_match_closed_form() {
        // Unit square: k² = 1/6, mean distance ≈ 0.3826.
        let p = AreaMoments::polygon(&[[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]);
        assert!((p.mean_radius_sq - 1.0 / 6.0).abs() < 1e-3);
        assert!((p.mean_radius - 0.3826).abs() < 1e-3);
    }
}
