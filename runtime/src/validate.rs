//! Validation on receipt: a sample read from shared memory is untrusted until checked.
//!
//! A receiver never hands a sample with NaN, infinities, out-of-range ids, bad flags or absurd
//! magnitudes to its caller; it counts it instead (see [`crate::ports::Subscriber`]).

use crate::samples::{
    AgentStatus, Control, Estimate, MAX_ROBOTS, Pose2, StepAck, Twist2, WorldState,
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

fn robot_count(value: u32, limits: &Limits) -> Result<(), Rejection> {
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

impl Validate for WorldState {
    fn validate(&self, limits: &Limits) -> Result<(), Rejection> {
        robot_count(self.robot_count, limits)?;
        pose("object_pose", &self.object_pose, limits)?;
        twist("object_twist", &self.object_twist, limits)?;
        flag("object_at_goal", self.object_at_goal)?;
        for robot in self.robots() {
            pose("robots[].pose", &robot.pose, limits)?;
            twist("robots[].twist", &robot.twist, limits)?;
            flag("robots[].alive", robot.alive)?;
            flag("robots[].present", robot.present)?;
        }
        Ok(())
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
