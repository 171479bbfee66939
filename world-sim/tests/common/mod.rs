//! Scenario helpers shared by the integration tests.
#![allow(dead_code)]

use caging_runtime::samples::{Control, Twist2, WorldState};
use caging_runtime::scenario::{Kinematics, ResolvedScenario, Scenario, StartSpec};

/// The built-in default with explicit robot start poses, then `edit` applied.
pub fn scenario(poses: &[[f64; 3]], edit: impl FnOnce(&mut Scenario)) -> ResolvedScenario {
    let mut s = Scenario::builtin_default();
    s.robots.count = poses.len();
    s.robots.start = StartSpec::Poses {
        poses: poses.to_vec(),
    };
    edit(&mut s);
    s.resolve().expect("test scenario resolves")
}

/// Robots 1 and 2 parked far from the action.
pub const PARKED: [[f64; 3]; 2] = [[3.0, 3.0, 0.0], [3.0, -3.0, 0.0]];

pub fn control(robot: u32, kinematics: Kinematics, vx: f64, vy: f64, omega: f64) -> Control {
    let mut c = Control::ZERO;
    c.robot_id = robot;
    c.drive = kinematics as u8;
    c.command = Twist2 { vx, vy, omega };
    c
}

pub fn speed(t: &Twist2) -> f64 {
    t.vx.hypot(t.vy)
}

/// Every number of a state as raw bits, for bit-identity checks.
pub fn state_bits(s: &WorldState) -> Vec<u64> {
    let mut bits = vec![
        s.tick,
        s.sim_time_ns,
        s.truth_stamp_ns,
        s.robot_count as u64,
        s.object_at_goal as u64,
    ];
    let mut push = |p: &[f64]| bits.extend(p.iter().map(|v| v.to_bits()));
    push(&[s.object_pose.x, s.object_pose.y, s.object_pose.theta]);
    push(&[s.object_twist.vx, s.object_twist.vy, s.object_twist.omega]);
    for r in s.robots() {
        push(&[r.pose.x, r.pose.y, r.pose.theta]);
        push(&[r.twist.vx, r.twist.vy, r.twist.omega]);
        push(&[r.alive as f64, r.present as f64]);
    }
    bits
}

/// `n` robots on a circle of `radius` about the origin, facing it.
pub fn ring(n: usize, radius: f64) -> Vec<[f64; 3]> {
    (0..n)
        .map(|k| {
            let a = k as f64 * core::f64::consts::TAU / n as f64;
            [
                radius * a.cos(),
                radius * a.sin(),
                a + core::f64::consts::PI,
            ]
        })
        .collect()
}
