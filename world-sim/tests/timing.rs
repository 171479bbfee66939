//! Wall time of one `World::step` for 3 and 32 robots pushing the object (a measurement, not
//! a pass/fail check: run with `cargo test --release -p world-sim --test timing -- --ignored
//! --nocapture`).

mod common;

use std::time::Instant;

use caging_runtime::samples::WorldState;
use caging_runtime::scenario::Kinematics;
use common::{control, ring, scenario};
use world_sim::World;

fn measure(poses: &[[f64; 3]]) {
    let r = scenario(poses, |_| {});
    let mut world = World::new(&r).unwrap();
    let n = world.robot_count();
    let mut state = WorldState::ZERO;
    let mut samples = Vec::with_capacity(4000);
    for k in 0..6000u64 {
        world.fill_state(&mut state);
        for i in 0..n {
            let p = state.robots[i].pose;
            let (dx, dy) = (state.object_pose.x - p.x, state.object_pose.y - p.y);
            let sign = if (k / 500) % 2 == 0 { 1.0 } else { -0.5 };
            world.apply_command(
                i,
                &control(i as u32, Kinematics::Holonomic, sign * dx, sign * dy, 0.0),
            );
        }
        let t0 = Instant::now();
        world.step();
        if k >= 2000 {
            samples.push(t0.elapsed().as_nanos() as u64);
        }
    }
    samples.sort_unstable();
    let mean = samples.iter().sum::<u64>() as f64 / samples.len() as f64;
    let pct = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize] as f64 / 1e3;
    eprintln!(
        "{n} robots: step mean {:.1} µs, p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        mean / 1e3,
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
}

#[test]
#[ignore = "measurement; run in release with --ignored --nocapture"]
fn step_time_for_3_and_32_robots() {
    measure(&[[-0.6, 0.0, 0.0], [0.45, 0.45, -2.3], [0.45, -0.45, 2.3]]);
    measure(&ring(32, 1.0));
}
