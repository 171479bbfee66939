//! Allocations of `World::step` in steady state, counted by a global allocator. World-sim
//! itself allocates nothing per step; rapier2d 0.36 does, a known constant few (see
//! [`rapier_allocations_per_step`]).
//!
//! This file holds a single test so nothing else runs in the process while it counts; the
//! counter ([`caging_runtime::alloc_count`]) is per thread as well, so the harness's own
//! threads cannot be miscounted.

mod common;

use caging_runtime::alloc_count::{
    Allocations, CountingAllocator, allocations_during, assert_counter_sees_allocations,
};
use caging_runtime::samples::WorldState;
use caging_runtime::scenario::Kinematics;
use common::{control, ring, scenario};
use world_sim::World;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Runs `steps` cycles of every robot pushing towards the object, backing off every 500
/// ticks so contacts come and go, and returns (allocations, bytes) made meanwhile by
/// `fill_state`, `apply_command` and `step`.
fn count(world: &mut World, steps: u64, state: &mut WorldState) -> (u64, u64) {
    let n = world.robot_count();
    let ((), Allocations { count, bytes }) = allocations_during(|| {
        for k in 0..steps {
            world.fill_state(state);
            for i in 0..n {
                let p = state.robots[i].pose;
                let (dx, dy) = (state.object_pose.x - p.x, state.object_pose.y - p.y);
                let sign = if (k / 500) % 2 == 0 { 1.0 } else { -0.5 };
                let cmd = control(i as u32, Kinematics::Holonomic, sign * dx, sign * dy, 0.0);
                world.apply_command(i, &cmd);
            }
            world.step();
        }
    });
    (count, bytes)
}

/// The allocations rapier2d 0.36.1 makes in every `PhysicsPipeline::step`, read from its
/// source and confirmed by this test (backtraces from this allocator):
///
/// 1. `StagedIslandSolver::init_and_solve` builds a fresh `StageSync::new(num_workers)` each
///    step: one `Vec` of padded cursors (64 B with one worker).
/// 2. `RigidBodySet::take_modified` moves the modified-bodies `Vec` out with `mem::take` and
///    drops it, so the next step's first `bodies[h]` (every velocity we set) starts from an
///    empty `Vec` again: it regrows 4, 8, 16, ... handles (8 B each) up to the bodies touched.
/// 3. Debug builds only: `NarrowPhase::debug_validate_body_qualify_info` clones a table every
///    step, and `debug_validate_solver_graph` allocates on steps with active contacts.
///
/// Measured with this test in release: 3 robots 2.04 allocations per step (2 known + contact
/// changes), 32 robots 6.05 per step (6 known), about 100 and 1060 bytes per step.
///
/// On top of these, steps where contacts change allocate a little: parry's EPA (penetrating
/// polygon pairs), new manifolds, island links, solver-graph entries. Measured: about 4% of
/// steps in this push/back-off pattern.
///
/// All are small (tens of bytes) and do not grow with time; none comes from world-sim's own
/// code. Avoiding them needs changes inside rapier (keep those `Vec`s across steps).
fn rapier_allocations_per_step(bodies_touched: usize) -> u64 {
    let mut regrowths = 1; // capacity 4
    let mut capacity = 4;
    while capacity < bodies_touched {
        capacity *= 2;
        regrowths += 1;
    }
    // Debug builds: the validators allocate twice, and more with many active contacts
    // (measured: 1.4 more per step with 3 robots, 4.5 with 32 robots in contact).
    let debug = if cfg!(debug_assertions) {
        2 + bodies_touched as u64 / 10
    } else {
        0
    };
    1 + regrowths + debug
}

fn check(poses: &[[f64; 3]]) {
    let r = scenario(poses, |_| {});
    let mut world = World::new(&r).unwrap();
    let n = world.robot_count();
    let mut state = WorldState::ZERO;
    // Warm-up: two full push/back-off cycles so every buffer has grown to its working size.
    let (warm_allocs, warm_bytes) = count(&mut world, 2000, &mut state);
    let steps = 2000;
    let (allocs, bytes) = count(&mut world, steps, &mut state);
    let per_step = rapier_allocations_per_step(n + 1);
    eprintln!(
        "{n} robots: warm-up {warm_allocs} allocations ({warm_bytes} B) in 2000 steps; \
         steady state {allocs} allocations ({bytes} B) in {steps} steps = {:.3}/step \
         (rapier's known per-step allocations: {per_step})",
        allocs as f64 / steps as f64
    );
    // A tight bound: rapier's known per-step allocations, plus 8% of steps for contact
    // changes. Anything growing with time, or world-sim's own code allocating per step
    // (one allocation per robot would add n per step), breaks it.
    let bound = per_step * steps + steps * 8 / 100;
    assert!(
        allocs <= bound,
        "{n} robots: {allocs} allocations in {steps} steps, bound {bound}"
    );
    // Bytes per step stay small and constant: the regrown handle `Vec` (at most 2·8 B per
    // body summed over its doublings), the solver's 64 B, some slack; debug validators more.
    let per_step_bytes = 64 + 16 * (n as u64 + 1) * 2 + 256;
    let per_step_bytes = per_step_bytes * if cfg!(debug_assertions) { 3 } else { 1 };
    assert!(
        bytes <= steps * per_step_bytes,
        "{n} robots: {bytes} B in {steps} steps"
    );
}

#[test]
fn world_step_allocations_are_rapiers_known_constant_few() {
    assert_counter_sees_allocations();

    check(&[[-0.6, 0.0, 0.0], [0.45, 0.45, -2.3], [0.45, -0.45, 2.3]]);
    // 32 robots on a circle of 1 m around the object, all pushing in.
    check(&ring(32, 1.0));
}
