//! Validation on receipt: a sample read from shared memory is untrusted until checked.
//!
//! A receiver never hands a sample with NaN, infinities, out-of-range ids, bad flags or absurd
//! magnitudes to its caller; it counts it instead (see [`crate::ports::Subscriber`]).

use crate::samples::{
    AgentStatus, Control, Estimate, MAX_ROBOTS, Pose2, RobotTruth, StepAck, Twist2, WorldState,
};
use caging_core::Kinematics;

/// Bounds a plausible sample stays within. Magnitudes beyond them are physically absurd for a
/// planar robot team and are treated as corruption, not as data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Robots in this run; ids must be below it.
    pub robot_count: u32,
    /// Largest plausible |coordinate| (m).
    pub max_coordinate_m: f64,
    /// Largest plausible linear speed (m/s).
    pub max_speed_mps: f64,
    /// Largest plausible angular speed (rad/s).
    pub max_turn_rate_rps: f64,
}

impl Limits {
    pub fn for_robots(robot_count: u32) -> Self {
        Self {
            robot_count,
            max_coordinate_m: 1.0e4,
            max_speed_mps: 100.0,
            max_turn_rate_rps: 1.0e3,
        }
    }
}

/// Why a sample was rejected; the field is named so counters and logs can say what broke.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("{field} is not finite")]
    NonFinite { field: &'static str },
    #[error("{field} = {value} is beyond the plausible limit {limit}")]
    Absurd {
        field: &'static str,
        value: f64,
        limit: f64,
    },
    #[error("{field} = {value} is out of range (must be below {limit})")]
    OutOfRange {
        field: &'static str,
        value: u64,
        limit: u64,
    },
    #[error("flag {field} = {value} is neither 0 nor 1")]
    BadFlag { field: &'static str, value: u8 },
}

/// A sample type that can check itself against [`Limits`].
pub trait Validate {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection>;
}

fn finite_within(field: &'static str, value: f64, limit: f64) -> Result<(), Rejection> {
    if !value.is_finite() {
        return Err(Rejection::NonFinite { field });
    }
    if value.abs() > limit {
        return Err(Rejection::Absurd {
            field,
            value,
            limit,
        });
    }
    Ok(())
}

fn flag(field: &'static str, value: u8) -> Result<(), Rejection> {
    if value > 1 {
        return Err(Rejection::BadFlag { field, value });
    }
    Ok(())
}

fn id_below(field: &'static str, value: u64, limit: u64) -> Result<(), Rejection> {
    if value >= limit {
        return Err(Rejection::OutOfRange {
            field,
            value,
            limit,
        });
    }
    Ok(())
}

/// A sample's `robot_count`: the run's, and within the sample's capacity.
pub(crate) fn robot_count(value: u32, limits: &Limits) -> Result<(), Rejection> {
    if value != limits.robot_count || value as usize > MAX_ROBOTS {
        return Err(Rejection::OutOfRange {
            field: "robot_count",
            value: value as u64,
            limit: limits.robot_count as u64 + 1,
        });
    }
    Ok(())
}

fn pose(field: &'static str, pose: &Pose2, limits: &Limits) -> Result<(), Rejection> {
    finite_within(field, pose.x, limits.max_coordinate_m)?;
    finite_within(field, pose.y, limits.max_coordinate_m)?;
    // Headings are not wrapped by everyone; a few thousand turns is still plausible, 1e6 is not.
    finite_within(field, pose.theta, 1.0e6)
}

fn twist(field: &'static str, twist: &Twist2, limits: &Limits) -> Result<(), Rejection> {
    finite_within(field, twist.vx, limits.max_speed_mps)?;
    finite_within(field, twist.vy, limits.max_speed_mps)?;
    finite_within(field, twist.omega, limits.max_turn_rate_rps)
}

/// One comparison per float, true only when `value` is finite and `|value| ≤ limit`: `abs()` of a
/// NaN compares false, and an infinity exceeds any finite bound (`limit` is capped at
/// `f64::MAX` so an infinite limit still rejects infinities, as [`finite_within`] does).
#[inline(always)]
fn within(value: f64, limit: f64) -> bool {
    value.abs() <= limit.min(f64::MAX)
}

#[inline(always)]
fn pose_within(pose: &Pose2, limits: &Limits) -> bool {
    within(pose.x, limits.max_coordinate_m)
        & within(pose.y, limits.max_coordinate_m)
        & within(pose.theta, 1.0e6)
}

#[inline(always)]
fn twist_within(twist: &Twist2, limits: &Limits) -> bool {
    within(twist.vx, limits.max_speed_mps)
        & within(twist.vy, limits.max_speed_mps)
        & within(twist.omega, limits.max_turn_rate_rps)
}

impl WorldState {
    /// The same verdict as [`Validate::validate`] without the reason, in one pass with no
    /// early exit (`&`, not `&&`): every robot slot is a few comparisons the compiler can run
    /// side by side. The loops receive a WorldState every tick and nearly all of them pass, so
    /// the receive path asks this first and names the field only for a sample that fails.
    fn plausible(&self, limits: &Limits) -> bool {
        if self.robot_count != limits.robot_count || self.robot_count as usize > MAX_ROBOTS {
            return false;
        }
        let mut ok = pose_within(&self.object_pose, limits)
            & twist_within(&self.object_twist, limits)
            & (self.object_at_goal <= 1);
        for robot in self.robots() {
            ok &= pose_within(&robot.pose, limits)
                & twist_within(&robot.twist, limits)
                & ((robot.alive | robot.present) <= 1);
        }
        ok
    }

    /// The first check that fails, in the order the fields are laid out.
    fn first_rejection(&self, limits: &Limits) -> Result<(), Rejection> {
        robot_count(self.robot_count, limits)?;
        world_object(
            &self.object_pose,
            &self.object_twist,
            self.object_at_goal,
            limits,
        )?;
        for robot in self.robots() {
            robot_truth(robot, limits)?;
        }
        Ok(())
    }
}

/// A WorldState's object fields, checked as [`Validate`] checks them in the whole sample.
pub(crate) fn world_object(
    object_pose: &Pose2,
    object_twist: &Twist2,
    at_goal: u8,
    limits: &Limits,
) -> Result<(), Rejection> {
    pose("object_pose", object_pose, limits)?;
    twist("object_twist", object_twist, limits)?;
    flag("object_at_goal", at_goal)
}

/// One robot's slot of a WorldState, checked as [`Validate`] checks it in the whole sample.
pub(crate) fn robot_truth(robot: &RobotTruth, limits: &Limits) -> Result<(), Rejection> {
    pose("robots[].pose", &robot.pose, limits)?;
    twist("robots[].twist", &robot.twist, limits)?;
    flag("robots[].alive", robot.alive)?;
    flag("robots[].present", robot.present)
}

impl Validate for WorldState {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection> {
        if self.plausible(limits) {
            return Ok(());
        }
        self.first_rejection(limits)
    }
}

impl Validate for Estimate {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection> {
        robot_count(self.robot_count, limits)?;
        id_below("robot_id", self.robot_id as u64, limits.robot_count as u64)?;
        flag("own_valid", self.own_valid)?;
        flag("object_valid", self.object_valid)?;
        pose("own_pose", &self.own_pose, limits)?;
        pose("object_pose", &self.object_pose, limits)?;
        finite_within(
            "object_theta_bound",
            self.object_theta_bound,
            core::f64::consts::PI,
        )?;
        if self.object_theta_bound < 0.0 {
            return Err(Rejection::Absurd {
                field: "object_theta_bound",
                value: self.object_theta_bound,
                limit: 0.0,
            });
        }
        let n = self.robot_count as usize;
        for (valid, teammate) in self.teammate_valid[..n].iter().zip(&self.teammates[..n]) {
            flag("teammate_valid[]", *valid)?;
            if *valid == 1 {
                pose("teammates[]", teammate, limits)?;
            }
        }
        Ok(())
    }
}

impl Validate for Control {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection> {
        id_below("robot_id", self.robot_id as u64, limits.robot_count as u64)?;
        let Some(drive) = Kinematics::from_u8(self.drive) else {
            return Err(Rejection::OutOfRange {
                field: "drive",
                value: self.drive as u64,
                limit: 2,
            });
        };
        twist("command", &self.command, limits)?;
        if drive == Kinematics::DifferentialDrive && self.command.vy != 0.0 {
            return Err(Rejection::Absurd {
                field: "command.vy (differential drive)",
                value: self.command.vy,
                limit: 0.0,
            });
        }
        Ok(())
    }
}

impl Validate for StepAck {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection> {
        if self.source < StepAck::LAUNCHER {
            id_below("source", self.source as u64, limits.robot_count as u64)?;
        }
        Ok(())
    }
}

impl Validate for AgentStatus {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection> {
        id_below("robot_id", self.robot_id as u64, limits.robot_count as u64)?;
        flag("closure_claimed", self.closure_claimed)?;
        flag("inputs_valid", self.inputs_valid)?;
        for neighbour in [self.left_neighbour, self.right_neighbour] {
            if neighbour < -1 || neighbour >= limits.robot_count as i32 {
                return Err(Rejection::OutOfRange {
                    field: "neighbour",
                    value: neighbour as u64,
                    limit: limits.robot_count as u64,
                });
            }
        }
        for margin in [self.margin_left, self.margin_right, self.winding_margin] {
            // Margins may be large negative numbers when far apart, but never NaN.
            finite_within("margin", margin, limits.max_coordinate_m * 4.0)?;
        }
        for alive in &self.alive_view[..limits.robot_count as usize] {
            flag("alive_view[]", *alive)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(n: u32) -> WorldState {
        let mut w = WorldState::ZERO;
        w.robot_count = n;
        for r in &mut w.robots[..n as usize] {
            r.alive = 1;
            r.present = 1;
        }
        w
    }

    #[test]
    fn a_plausible_world_state_passes() {
        assert_eq!(world(3).validate(&Limits::for_robots(3)), Ok(()));
    }

    #[test]
    fn nan_infinite_and_absurd_values_are_rejected_with_the_field_named() {
        let limits = Limits::for_robots(3);
        let mut w = world(3);
        w.object_pose.x = f64::NAN;
        assert_eq!(
            w.validate(&limits),
            Err(Rejection::NonFinite {
                field: "object_pose"
            })
        );
        let mut w = world(3);
        w.robots[2].twist.vx = f64::INFINITY;
        assert_eq!(
            w.validate(&limits),
            Err(Rejection::NonFinite {
                field: "robots[].twist"
            })
        );
        let mut w = world(3);
        w.robots[1].pose.y = 1.0e9;
        assert!(matches!(w.validate(&limits), Err(Rejection::Absurd { .. })));
        let mut w = world(3);
        w.robots[0].alive = 7;
        assert!(matches!(
            w.validate(&limits),
            Err(Rejection::BadFlag { .. })
        ));
    }

    /// Sets float field `field` (0..6: the object's pose and twist; 6..: robot slots, six
    /// floats each) of `w` to `value`.
    fn set_float(w: &mut WorldState, field: usize, value: f64) {
        let (pose, twist) = if field < 6 {
            (&mut w.object_pose, &mut w.object_twist)
        } else {
            let robot = &mut w.robots[(field - 6) / 6];
            (&mut robot.pose, &mut robot.twist)
        };
        match field % 6 {
            0 => pose.x = value,
            1 => pose.y = value,
            2 => pose.theta = value,
            3 => twist.vx = value,
            4 => twist.vy = value,
            _ => twist.omega = value,
        }
    }

    #[test]
    fn the_quick_world_state_verdict_agrees_with_the_named_check_for_every_field_and_value() {
        let floats = [
            0.0,
            -1.0,
            100.0,
            100.5,
            1.0e3,
            1.0e3 + 0.5,
            1.0e4,
            -1.0e4 - 0.5,
            1.0e6,
            1.5e6,
            f64::MAX,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut boundless = Limits::for_robots(3);
        boundless.max_coordinate_m = f64::INFINITY;
        boundless.max_speed_mps = f64::NAN;
        let mut checked = 0;
        for limits in [Limits::for_robots(3), boundless] {
            let agree = |w: &WorldState| {
                assert_eq!(
                    w.plausible(&limits),
                    w.first_rejection(&limits).is_ok(),
                    "{limits:?}: {:?}",
                    w.first_rejection(&limits)
                );
            };
            // The header and robots 0..3 are checked; slot 5 lies beyond robot_count.
            for field in (0..6 + 3 * 6).chain(6 + 5 * 6..6 + 6 * 6) {
                for value in floats {
                    let mut w = world(3);
                    set_float(&mut w, field, value);
                    agree(&w);
                    checked += 1;
                }
            }
            for value in [0u8, 1, 2, 255] {
                for robot in [0, 2, 5] {
                    let mut w = world(3);
                    w.robots[robot].alive = value;
                    agree(&w);
                    let mut w = world(3);
                    w.robots[robot].present = value;
                    agree(&w);
                }
                let mut w = world(3);
                w.object_at_goal = value;
                agree(&w);
            }
            for count in [0, 2, 3, 4, 64, 65, u32::MAX] {
                let mut w = world(3);
                w.robot_count = count;
                agree(&w);
            }
        }
        assert_eq!(checked, 2 * 30 * floats.len());
        // The cases above include failures of every kind, not only passes.
        let mut w = world(3);
        set_float(&mut w, 6 + 2 * 6 + 4, f64::NAN);
        assert!(!w.plausible(&Limits::for_robots(3)));
    }

    #[test]
    fn out_of_range_ids_and_counts_are_rejected() {
        let limits = Limits::for_robots(3);
        let mut c = Control::ZERO;
        c.robot_id = 3;
        assert!(matches!(
            c.validate(&limits),
            Err(Rejection::OutOfRange {
                field: "robot_id",
                ..
            })
        ));
        let mut e = Estimate::ZERO;
        e.robot_count = 64;
        assert!(matches!(
            e.validate(&limits),
            Err(Rejection::OutOfRange { .. })
        ));
        let mut s = AgentStatus::ZERO;
        s.left_neighbour = 5;
        assert!(s.validate(&limits).is_err());
    }

    #[test]
    fn differential_drive_commands_cannot_move_sideways() {
        let limits = Limits::for_robots(3);
        let mut c = Control::ZERO;
        c.drive = Kinematics::DifferentialDrive as u8;
        c.command.vy = 0.1;
        assert!(c.validate(&limits).is_err());
        c.command.vy = 0.0;
        assert_eq!(c.validate(&limits), Ok(()));
    }
}
