//! Shared helpers of the integration tests: scenarios from the built-in default and
//! synthetic truth.
#![allow(dead_code)]

use caging_runtime::scenario::PerceptionMode;
use caging_runtime::{Pose2, ResolvedScenario, RobotTruth, Scenario, WorldState};

/// The built-in default with `robots` robots and every perception noise set to zero.
pub fn noise_free(robots: usize, mode: PerceptionMode) -> Scenario {
    let mut s = Scenario::builtin_default();
    s.robots.count = robots;
    let p = &mut s.perception;
    p.mode = mode;
    p.bearing_std_rad = 0.0;
    p.position_std_m = 0.0;
    p.orientation_std_rad = 0.0;
    p.dropout_probability = 0.0;
    s
}

pub fn resolve(s: &Scenario) -> ResolvedScenario {
    s.resolve().expect("test scenario resolves")
}

/// The object's pose at `tick` on a slow curve, turning all the way round.
pub fn object_at(tick: u64) -> Pose2 {
    let t = tick as f64;
    Pose2::new(0.3 * (t * 1e-3).sin(), 0.0004 * t, 0.004 * t - 3.0)
}

/// Truth at `tick`: the object at `object`, every robot alive and present on a ring of
/// `ring_m` about it (evenly spaced, offset by `phase`), facing it.
pub fn truth(tick: u64, robots: usize, object: Pose2, ring_m: f64, phase: f64) -> WorldState {
    let mut w = WorldState::ZERO;
    w.tick = tick;
    w.sim_time_ns = tick * 1_000_000;
    w.truth_stamp_ns = 1_000_000_000 + tick * 1_000_000 + 17;
    w.object_pose = object;
    w.robot_count = robots as u32;
    for (i, r) in w.robots[..robots].iter_mut().enumerate() {
        let a = phase + i as f64 * core::f64::consts::TAU / robots as f64;
        let (x, y) = (object.x + ring_m * a.cos(), object.y + ring_m * a.sin());
        *r = RobotTruth {
            pose: Pose2::new(x, y, a + core::f64::consts::PI),
            alive: 1,
            present: 1,
            ..RobotTruth::ZERO
        };
    }
    w
}

/// The default test truth at `tick` with `robots` robots.
pub fn truth_at(tick: u64, robots: usize) -> WorldState {
    truth(
        tick,
        robots,
        object_at(tick),
        1.0,
        0.3 + 0.001 * tick as f64,
    )
}

/// Smallest difference between two angles.
pub fn angle_diff(a: f64, b: f64) -> f64 {
    vision_stub::wrap_angle(a - b)
}

pub struct Moments {
    pub n: f64,
    pub sum: f64,
    pub sum2: f64,
}

impl Moments {
    pub fn new() -> Self {
        Self {
            n: 0.0,
            sum: 0.0,
            sum2: 0.0,
        }
    }
    pub fn add(&mut self, v: f64) {
        self.n += 1.0;
        self.sum += v;
        self.sum2 += v * v;
    }
    pub fn mean(&self) -> f64 {
        self.sum / self.n
    }
    pub fn std(&self) -> f64 {
        (self.sum2 / self.n - self.mean().powi(2)).max(0.0).sqrt()
    }
    pub fn rms(&self) -> f64 {
        (self.sum2 / self.n).sqrt()
    }
}
