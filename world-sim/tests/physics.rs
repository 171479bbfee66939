//! The World through the real engine: pushing, friction, contacts, limits, kinematics,
//! timeouts, dead robots, determinism.

mod common;

use caging_runtime::scenario::{
    DeadRobotPolicy, Kinematics, Scenario, ScenarioError, ShapeSpec, StartSpec, WallSpec,
};
use common::{PARKED, control, scenario, speed, state_bits};
use world_sim::{CommandOutcome, World, engine_penetration_tolerance};

const H: Kinematics = Kinematics::Holonomic;
const DD: Kinematics = Kinematics::DifferentialDrive;

/// Penetration allowed while contacts are being resolved: the engine's allowed linear error
/// plus solver slack at the contact speeds of these tests.
fn penetration_bound() -> f64 {
    2.0 * engine_penetration_tolerance()
}

#[test]
fn a_robot_pushes_the_object_which_then_stops_by_friction_in_finite_time() {
    // The triangle's flat left edge is at x = -0.15; the robot's front at x = -0.5. The robot
    // brakes at 20 m/s², faster than friction brakes the object (μ·g = 2.94 m/s²), so the
    // object comes free when the robot backs off and slides alone.
    let r = scenario(&[[-0.6, 0.0, 0.0], PARKED[0], PARKED[1]], |s| {
        s.robots.max_accel_mps2 = 20.0;
    });
    let mut world = World::new(&r).unwrap();
    let start = world.state().object_pose;
    let push = control(0, H, 0.25, 0.0, 0.0);
    let mut deepest: f64 = 0.0;
    for _ in 0..3000 {
        world.apply_command(0, &push);
        world.step();
        deepest = deepest.max(world.max_penetration());
    }
    let pushed = world.state();
    assert!(
        pushed.object_pose.x - start.x > 0.25,
        "object moved only {:.3} m",
        pushed.object_pose.x - start.x
    );
    assert!(speed(&pushed.object_twist) > 0.15, "object is being pushed");
    assert!(
        deepest <= penetration_bound(),
        "bodies interpenetrated by {deepest:.5} m (bound {:.5})",
        penetration_bound()
    );

    // Back off.
    let back = control(0, H, -0.3, 0.0, 0.0);
    let mu_g_dt = 0.3 * 9.81 * world.dt();
    let mut friction_steps = 0;
    let mut prev_speed = speed(&pushed.object_twist);
    let mut free_at = None;
    for k in 0..2000u64 {
        world.apply_command(0, &back);
        world.step();
        let s = world.state();
        let v = speed(&s.object_twist);
        if v > 0.0 && (prev_speed - v - mu_g_dt).abs() < 1e-5 {
            friction_steps += 1; // sliding free: exactly μ·g·dt less per step (up to f32)
        }
        prev_speed = v;
        if s.robots[0].twist.vx < -0.05 {
            free_at = Some(k);
            break;
        }
    }
    assert!(free_at.is_some(), "robot never backed off");
    assert!(
        friction_steps >= 10,
        "only {friction_steps} steps decelerated by μ·g·dt"
    );
    // From separation the object stops within v/(μg) (plus a few steps), exactly.
    let v0 = speed(&world.state().object_twist);
    let bound_ticks = (v0 / (0.3 * 9.81) / world.dt()).ceil() as u64 + 5;
    let mut stopped_at = None;
    for k in 0..=bound_ticks {
        let t = world.state().object_twist;
        if t.vx == 0.0 && t.vy == 0.0 && t.omega == 0.0 {
            stopped_at = Some(k);
            break;
        }
        world.apply_command(0, &back);
        world.step();
    }
    assert!(
        stopped_at.is_some(),
        "object still moving {bound_ticks} ticks after coming free: {:?}",
        world.state().object_twist
    );
    let rest = world.state().object_pose;
    for _ in 0..500 {
        world.apply_command(0, &back);
        world.step();
        let s = world.state();
        assert_eq!(s.object_twist.vx, 0.0);
        assert_eq!(s.object_twist.vy, 0.0);
        assert_eq!(s.object_twist.omega, 0.0);
    }
    assert_eq!(
        world.state().object_pose,
        rest,
        "a resting object stays put"
    );
}

#[test]
fn a_spinning_object_stops_turning_by_friction() {
    // Hit a vertex off-centre so the object spins, then leave it alone.
    let r = scenario(&[[-0.6, 0.2, 0.0], PARKED[0], PARKED[1]], |_| {});
    let mut world = World::new(&r).unwrap();
    let push = control(0, H, 0.3, 0.0, 0.0);
    let mut max_omega: f64 = 0.0;
    for _ in 0..2500 {
        world.apply_command(0, &push);
        world.step();
        max_omega = max_omega.max(world.state().object_twist.omega.abs());
    }
    assert!(max_omega > 0.05, "the off-centre push turned the object");
    let back = control(0, H, -0.3, 0.0, 0.0);
    let mut at_rest = false;
    for _ in 0..3000 {
        world.apply_command(0, &back);
        world.step();
        let t = world.state().object_twist;
        if t.vx == 0.0 && t.vy == 0.0 && t.omega == 0.0 {
            at_rest = true;
            break;
        }
    }
    assert!(
        at_rest,
        "object still moving: {:?}",
        world.state().object_twist
    );
}

#[test]
fn three_robots_squeezing_the_object_never_interpenetrate() {
    // Robots drive at the object from three sides at full speed and keep pushing.
    let poses = [[-0.6, 0.0, 0.0], [0.45, 0.45, -2.3], [0.45, -0.45, 2.3]];
    let r = scenario(&poses, |_| {});
    let mut world = World::new(&r).unwrap();
    let mut deepest: f64 = 0.0;
    for _ in 0..3000 {
        let s = world.state();
        for (i, truth) in s.robots().iter().enumerate() {
            let robot = truth.pose;
            let (dx, dy) = (s.object_pose.x - robot.x, s.object_pose.y - robot.y);
            let d = dx.hypot(dy).max(1e-9);
            world.apply_command(i, &control(i as u32, H, 0.3 * dx / d, 0.3 * dy / d, 0.0));
        }
        world.step();
        deepest = deepest.max(world.max_penetration());
    }
    eprintln!("squeeze: deepest interpenetration {deepest:.6} m");
    assert!(
        deepest <= penetration_bound(),
        "bodies interpenetrated by {deepest:.5} m (bound {:.5})",
        penetration_bound()
    );
}

#[test]
fn robots_do_not_pass_through_walls() {
    let r = scenario(&[[-0.6, 0.0, 0.0], PARKED[0], PARKED[1]], |s| {
        s.world.walls = vec![WallSpec {
            from: [-1.0, -1.0],
            to: [-1.0, 1.0],
        }];
    });
    let mut world = World::new(&r).unwrap();
    let mut deepest: f64 = 0.0;
    for _ in 0..3000 {
        world.apply_command(0, &control(0, H, -0.3, 0.0, 0.0));
        world.step();
        deepest = deepest.max(world.max_penetration());
    }
    eprintln!("wall: deepest interpenetration {deepest:.6} m");
    assert!(deepest <= penetration_bound(), "interpenetration {deepest}");
    let x = world.state().robots[0].pose.x;
    // Half the robot's length is 0.1: its centre cannot get closer to the wall than that.
    assert!(
        x > -1.0 + 0.1 - penetration_bound(),
        "robot went into the wall: x = {x}"
    );
}

#[test]
fn speed_acceleration_and_turn_rate_limits_hold() {
    let r = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |_| {});
    let (vmax, amax, wmax) = (
        r.scenario.robots.max_speed_mps,
        r.scenario.robots.max_accel_mps2,
        r.scenario.robots.max_turn_rate_rps,
    );
    let mut world = World::new(&r).unwrap();
    let dt = world.dt();
    let mut prev = world.state().robots[0].twist;
    let mut reached = false;
    for k in 0..1500 {
        // Absurdly large (but plausible to validation) commands, changing direction.
        let cmd = if k < 800 {
            control(0, H, 50.0, 20.0, 90.0)
        } else {
            control(0, H, -50.0, 0.0, -90.0)
        };
        world.apply_command(0, &cmd);
        world.step();
        let t = world.state().robots[0].twist;
        assert!(
            speed(&t) <= vmax * (1.0 + 1e-5),
            "speed {} > {vmax}",
            speed(&t)
        );
        assert!(
            t.omega.abs() <= wmax * (1.0 + 1e-5),
            "turn rate {}",
            t.omega
        );
        let dv = (t.vx - prev.vx).hypot(t.vy - prev.vy);
        assert!(
            dv <= amax * dt * (1.0 + 1e-4) + 1e-6,
            "step {k}: Δv = {dv} > a·dt = {}",
            amax * dt
        );
        reached |= (speed(&t) - vmax).abs() < 1e-4;
        prev = t;
    }
    assert!(reached, "the robot reaches its top speed");
}

#[test]
fn a_differential_drive_robot_cannot_move_sideways() {
    let r = scenario(&[[-1.0, -1.5, 0.3], PARKED[0], PARKED[1]], |s| {
        s.robots.kinematics = DD;
    });
    let mut world = World::new(&r).unwrap();
    let start = world.state().robots[0].pose;
    // Pure sideways command: vy is ignored, nothing moves.
    for _ in 0..500 {
        assert_eq!(
            world.apply_command(0, &control(0, DD, 0.0, 0.3, 0.0)),
            CommandOutcome::Accepted
        );
        world.step();
    }
    let p = world.state().robots[0].pose;
    assert!(
        (p.x - start.x).hypot(p.y - start.y) < 1e-6,
        "moved sideways: {p:?}"
    );

    // Driving and turning: the velocity stays along the heading.
    let mut turned = 0.0;
    for _ in 0..2000 {
        world.apply_command(0, &control(0, DD, 0.25, 0.0, 1.5));
        world.step();
        let rt = world.state().robots[0];
        let (c, s) = (rt.pose.theta.cos(), rt.pose.theta.sin());
        let lateral = -rt.twist.vx * s + rt.twist.vy * c;
        assert!(lateral.abs() < 1e-5, "lateral velocity {lateral}");
        turned += rt.twist.omega * world.dt();
    }
    assert!(turned > 1.0, "it turned");
}

#[test]
fn a_differential_drive_robot_pushing_at_an_angle_does_not_slide_sideways() {
    // Heading 30° into the object: the contact pushes it sideways, the wheels do not slip.
    let r = scenario(&[[-0.6, -0.1, 0.5], PARKED[0], PARKED[1]], |s| {
        s.robots.kinematics = DD;
    });
    let mut world = World::new(&r).unwrap();
    let mut touched = false;
    for _ in 0..3000 {
        world.apply_command(0, &control(0, DD, 0.3, 0.0, 0.0));
        world.step();
        let s = world.state();
        let rt = s.robots[0];
        let (c, sn) = (rt.pose.theta.cos(), rt.pose.theta.sin());
        let lateral = -rt.twist.vx * sn + rt.twist.vy * c;
        assert!(lateral.abs() < 1e-5, "lateral velocity {lateral}");
        touched |= speed(&s.object_twist) > 0.01;
    }
    assert!(touched, "the robot reached and pushed the object");
}

#[test]
fn a_robot_whose_commands_stop_brakes_to_zero_within_timeout_plus_v_over_a() {
    let r = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |s| {
        s.world.control_timeout_ms = 100.0;
    });
    let mut world = World::new(&r).unwrap();
    for _ in 0..1000 {
        world.apply_command(0, &control(0, H, 0.0, 0.3, 0.0));
        world.step();
    }
    let v = speed(&world.state().robots[0].twist);
    assert!((v - 0.3).abs() < 1e-4);
    let dt = world.dt();
    let timeout_ticks = (0.1 / dt).round() as u64;
    let brake_ticks = (v / r.scenario.robots.max_accel_mps2 / dt).ceil() as u64;
    // Commands stop now. Until the timeout it keeps going.
    for _ in 0..timeout_ticks - 1 {
        world.step();
    }
    assert!(
        (speed(&world.state().robots[0].twist) - v).abs() < 1e-4,
        "keeps its last command until the timeout"
    );
    for _ in 0..brake_ticks + 3 {
        world.step();
    }
    let t = world.state().robots[0].twist;
    assert!(speed(&t) < 1e-9, "still moving at {} m/s", speed(&t));
}

#[test]
fn a_robot_that_never_got_a_command_stays_still() {
    let r = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |_| {});
    let mut world = World::new(&r).unwrap();
    let start = world.state();
    for _ in 0..200 {
        world.step();
    }
    assert_eq!(world.state().robots[0].pose, start.robots[0].pose);
}

#[test]
fn a_passive_dead_robot_is_pushed_aside() {
    // Robot 1 dead in robot 0's path.
    let r = scenario(&[[-1.0, -1.5, 0.0], [-0.6, -1.5, 0.0], PARKED[1]], |s| {
        s.world.dead_robot = DeadRobotPolicy::Passive;
    });
    let mut world = World::new(&r).unwrap();
    world.set_dead(1);
    assert_eq!(
        world.apply_command(1, &control(1, H, 0.3, 0.0, 0.0)),
        CommandOutcome::IgnoredDead
    );
    let before = world.state().robots[1];
    assert_eq!((before.alive, before.present), (0, 1));
    let mut deepest: f64 = 0.0;
    for _ in 0..2500 {
        world.apply_command(0, &control(0, H, 0.3, 0.0, 0.0));
        world.step();
        deepest = deepest.max(world.max_penetration());
    }
    let after = world.state().robots[1];
    assert!(
        after.pose.x - before.pose.x > 0.2,
        "dead robot moved {:.3} m",
        after.pose.x - before.pose.x
    );
    assert!(deepest <= penetration_bound(), "interpenetration {deepest}");
    // Left alone it stops by friction.
    for _ in 0..2000 {
        world.apply_command(0, &control(0, H, -0.3, 0.0, 0.0));
        world.step();
    }
    let t = world.state().robots[1].twist;
    assert_eq!((t.vx, t.vy, t.omega), (0.0, 0.0, 0.0));
}

#[test]
fn a_removed_dead_robot_leaves_the_arena() {
    let r = scenario(&[[-1.0, -1.5, 0.0], [-0.6, -1.5, 0.0], PARKED[1]], |s| {
        s.world.dead_robot = DeadRobotPolicy::Remove;
    });
    let mut world = World::new(&r).unwrap();
    for _ in 0..10 {
        world.step();
    }
    world.set_dead(1);
    let frozen = world.state().robots[1];
    assert_eq!((frozen.alive, frozen.present), (0, 0));
    assert!(!world.robot_present(1));
    let mut min_speed = f64::INFINITY;
    for k in 0..2500 {
        world.apply_command(0, &control(0, H, 0.3, 0.0, 0.0));
        world.step();
        if k > 200 {
            min_speed = min_speed.min(speed(&world.state().robots[0].twist));
        }
    }
    let s = world.state();
    assert!(
        s.robots[0].pose.x > -0.6 + 0.3,
        "robot 0 drove through the removed robot's place"
    );
    assert!((min_speed - 0.3).abs() < 1e-4, "nothing was in its way");
    assert_eq!(s.robots[1].pose, frozen.pose, "pose frozen at removal");
}

#[test]
fn same_scenario_and_commands_give_bit_identical_states() {
    let poses = [[-0.6, 0.0, 0.0], [0.45, 0.45, -2.3], [0.45, -0.45, 2.3]];
    let r = scenario(&poses, |s| s.world.dead_robot = DeadRobotPolicy::Remove);
    let mut a = World::new(&r).unwrap();
    let mut b = World::new(&r).unwrap();
    let mut seed: u64 = 0x2545_F491_4F6C_DD1D;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for k in 0..2000 {
        let s = a.state();
        for i in 0..3 {
            if k % 7 == i {
                continue; // some cycles without a new command
            }
            let p = s.robots[i].pose;
            let (dx, dy) = (s.object_pose.x - p.x, s.object_pose.y - p.y);
            let cmd = control(
                i as u32,
                H,
                0.3 * dx + 0.1 + 0.1 * rnd(),
                0.3 * dy + 0.05 + 0.1 * rnd(),
                rnd(),
            );
            a.apply_command(i, &cmd);
            b.apply_command(i, &cmd);
        }
        if k == 1500 {
            a.set_dead(2);
            b.set_dead(2);
        }
        a.step();
        b.step();
        assert_eq!(state_bits(&a.state()), state_bits(&b.state()), "step {k}");
    }
    let end = a.state();
    assert!(
        end.object_pose.x.hypot(end.object_pose.y) > 1e-3,
        "the object was pushed"
    );
}

#[test]
fn ticks_and_sim_time_advance_by_one_dt() {
    let r = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |s| {
        s.world.rate_hz = 500.0;
    });
    let mut world = World::new(&r).unwrap();
    assert_eq!(world.state().tick, 0);
    for _ in 0..10 {
        world.step();
    }
    let s = world.state();
    assert_eq!(s.tick, 10);
    assert_eq!(s.sim_time_ns, 10 * 2_000_000);
    assert_eq!(s.robot_count, 3);
    assert_eq!(world.tick(), 10);
}

#[test]
fn object_at_goal_follows_the_tolerance() {
    let near = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |s| {
        s.goal.x = 0.05;
        s.goal.y = 0.0;
        s.goal.tolerance_m = 0.1;
    });
    assert_eq!(World::new(&near).unwrap().state().object_at_goal, 1);
    let far = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |_| {});
    assert_eq!(World::new(&far).unwrap().state().object_at_goal, 0);
}

#[test]
fn disc_robots_work_too() {
    let r = scenario(&[[-0.6, 0.0, 0.0], PARKED[0], PARKED[1]], |s| {
        s.robots.footprint = ShapeSpec::Disc { radius_m: 0.08 };
    });
    let mut world = World::new(&r).unwrap();
    let mut deepest: f64 = 0.0;
    for _ in 0..3000 {
        world.apply_command(0, &control(0, H, 0.3, 0.0, 0.0));
        world.step();
        deepest = deepest.max(world.max_penetration());
    }
    assert!(world.state().object_pose.x > 0.2);
    assert!(deepest <= penetration_bound(), "interpenetration {deepest}");
}

#[test]
fn overlapping_starts_are_a_bad_scenario() {
    // Refused when the scenario is resolved, before any World exists.
    let mut s = Scenario::builtin_default();
    s.robots.start = StartSpec::Poses {
        poses: vec![[0.0, 0.0, 0.0], PARKED[0], PARKED[1]],
    };
    assert!(matches!(
        s.resolve(),
        Err(ScenarioError::StartOverlap { .. })
    ));
}

#[test]
fn commands_with_the_wrong_drive_are_not_used() {
    let r = scenario(&[[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]], |_| {});
    let mut world = World::new(&r).unwrap();
    assert_eq!(
        world.apply_command(0, &control(0, DD, 0.3, 0.0, 0.0)),
        CommandOutcome::WrongDrive
    );
    assert_eq!(
        world.apply_command(7, &control(0, H, 0.3, 0.0, 0.0)),
        CommandOutcome::UnknownRobot
    );
}
