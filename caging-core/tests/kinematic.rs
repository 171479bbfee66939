//! Pure kinematic simulation (q̇ = u) with quasi-static pushing of a translating object.
mod common;

use caging_core::*;
use common::*;
use glam::DVec2;

/// The agents' real configuration shape: only these fields are set, the rest is `Default`.
fn config(goal: DVec2) -> ControllerConfig {
    ControllerConfig {
        k1: 0.15,
        k2: 0.15,
        delta1: -0.03,
        delta2: -0.15,
        hysteresis: 0.01,
        max_speed: 0.5,
        goal,
        goal_tolerance: 0.1,
        ..Default::default()
    }
}

/// The shipped scenarios' controller section (scenarios/default.toml).
fn scenario_config(goal: DVec2) -> ControllerConfig {
    let d = ControllerConfig::default();
    ControllerConfig {
        k1: 0.12,
        k2: 0.15,
        delta1: -0.03,
        delta2: -0.15,
        hysteresis: 0.01,
        max_speed: 0.4,
        max_turn_rate: 4.0,
        lookahead: 0.1,
        goal,
        goal_tolerance: 0.1,
        ..d
    }
}

/// Max pair G over the ring (ring order about the object), at the true orientation.
fn worst_pair_g(geo: &CageGeometry, world: &World) -> f64 {
    pair_gs(geo, world, world.object_pose.theta)
        .into_iter()
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Every ring pair's G (ring order about the object) with the object at orientation `theta`.
fn pair_gs(geo: &CageGeometry, world: &World, theta: f64) -> Vec<f64> {
    let mut ring = Ring::new();
    let pos: Vec<DVec2> = world.robots.iter().map(|r| r.position).collect();
    ring.update(world.object_pose.position, &pos, &vec![true; pos.len()]);
    let order: Vec<usize> = ring.order().collect();
    let n = order.len();
    let est = ObjectEstimate {
        position: world.object_pose.position,
        theta,
        delta: 0.0,
    };
    (0..n)
        .map(|k| {
            geo.pair(
                world.robots[order[k]],
                world.robots[order[(k + 1) % n]],
                &est,
            )
            .constraint
            .value
        })
        .collect()
}

struct Outcome {
    reached: bool,
    closed_at: Option<usize>,
    cage_broken: bool,
    steps: usize,
    /// Step at which the living robots last re-closed after a loss.
    reclosed_at: Option<usize>,
}

#[allow(clippy::too_many_arguments)]
fn run(
    cfg: ControllerConfig,
    object: ConvexPolygon,
    shape: RobotShape,
    kin: Kinematics,
    starts: Vec<Pose>,
    goal: DVec2,
    max_steps: usize,
    dt: f64,
    on_step: impl FnMut(&World, bool),
) -> Outcome {
    let world = World::new(object, Pose::new(DVec2::ZERO, 0.0), shape, starts);
    run_with_kills(cfg, world, kin, goal, max_steps, dt, &[], on_step)
}

/// `run` in `world` (its robots at their starts), killing robot k at step s for every (s, k)
/// in `kills`: its body stays where it stopped and the living robots treat it as lost (as
/// robot-agent does) until they re-close.
#[allow(clippy::too_many_arguments)]
fn run_with_kills(
    cfg: ControllerConfig,
    mut world: World,
    kin: Kinematics,
    goal: DVec2,
    max_steps: usize,
    dt: f64,
    kills: &[(usize, usize)],
    mut on_step: impl FnMut(&World, bool),
) -> Outcome {
    let n = world.robots.len();
    let trace = std::env::var("CAGE_TRACE").is_ok();
    let mut ctls: Vec<Controller> = (0..n)
        .map(|_| Controller::new(cfg, &world.object, world.shape.clone(), kin).unwrap())
        .collect();
    let mut alive = vec![true; n];
    let mut lost = [false; MAX_ROBOTS];
    let mut lost_at = 0;
    // The agents' minimum hold (300 ms): closure claims older than the loss do not count.
    let hold = (0.3 / dt).ceil() as usize;
    let mut team_closed = false;
    // Each robot's claim as its teammates last saw it (the agents read their statuses).
    let mut claims = [false; MAX_ROBOTS];
    let mut delta = 0.0;
    let mut out = Outcome {
        reached: false,
        closed_at: None,
        cage_broken: false,
        steps: 0,
        reclosed_at: None,
    };
    for step in 0..max_steps {
        for &(s, k) in kills {
            if s == step {
                alive[k] = false;
                world.passive[k] = true;
                lost[k] = true;
                lost_at = step;
                team_closed = false;
            }
        }
        let mut cmds = Vec::with_capacity(n);
        let mut all_claim = true;
        let mut claimed = [false; MAX_ROBOTS];
        let mut line = String::new();
        for (k, ctl) in ctls.iter_mut().enumerate() {
            if !alive[k] {
                cmds.push(Command::Velocity(DVec2::ZERO));
                continue;
            }
            let mut input = world.input_for(k, &alive, team_closed, delta);
            input.lost = lost;
            input.claims = claims;
            let o = ctl.step(&input);
            claimed[k] = o.mode.claims_closure() && o.closure.closed;
            all_claim &= claimed[k];
            cmds.push(o.command);
            if trace && step % 25 == 0 {
                line += &format!(
                    " [{k} {} p=({:.2},{:.2}) th={:.2} om={:.2} u=({:.3},{:.3}) gl={:.3} gr={:.3} w={:.2} c={:.3}]",
                    &o.mode.as_str()[..3],
                    world.robots[k].position.x,
                    world.robots[k].position.y,
                    world.robots[k].theta,
                    match o.command {
                        Command::Unicycle { omega, .. } => omega,
                        _ => 0.0,
                    },
                    o.desired_velocity.x,
                    o.desired_velocity.y,
                    o.g_left,
                    o.g_right,
                    o.closure.winding_margin,
                    o.closure.object_clearance
                );
            }
        }
        if trace && step % 25 == 0 {
            println!(
                "{step} q=({:.2},{:.2}){line}",
                world.object_pose.position.x, world.object_pose.position.y
            );
        }
        claims = claimed;
        for (k, c) in cmds.iter().enumerate() {
            world.apply(k, c, dt);
        }
        let theta_before = world.object_pose.theta;
        world.push();
        // The agents' orientation interval: twice the turn just observed, covering the next
        // step's turn (as robot-agent widens Δ from its estimated ω).
        delta = 2.0 * (world.object_pose.theta - theta_before).abs();
        let any_lost = lost.iter().any(|&l| l);
        team_closed = all_claim && !(any_lost && step <= lost_at + hold);
        if any_lost && team_closed {
            lost = [false; MAX_ROBOTS];
            out.reclosed_at = Some(step);
        }
        if team_closed && out.closed_at.is_none() {
            out.closed_at = Some(step);
        }
        if out.closed_at.is_some() {
            let caged = world.caged();
            if !caged {
                if !out.cage_broken && std::env::var("CAGE_DEBUG").is_ok() {
                    let cl = Clearance::new(&world.object, world.object_pose.theta, &world.shape);
                    let cls: Vec<f64> = world
                        .robots
                        .iter()
                        .map(|r| cl.clearance(world.object_pose.position, *r))
                        .collect();
                    println!(
                        "broken at step {step}: object {:?} robots {:?} clearances {:?}",
                        world.object_pose,
                        world.robots.iter().map(|r| r.position).collect::<Vec<_>>(),
                        cls
                    );
                }
                out.cage_broken = true;
            }
            on_step(&world, caged);
        }
        out.steps = step;
        if (world.object_pose.position - goal).length() <= cfg.goal_tolerance
            && ctls
                .iter()
                .zip(&alive)
                .all(|(c, &a)| !a || c.mode() == Mode::Done)
        {
            out.reached = true;
            break;
        }
    }
    out
}

fn random_starts(rng: &mut Rng, object: &ConvexPolygon, n: usize, r: f64) -> Vec<Pose> {
    let mut v: Vec<Pose> = Vec::new();
    while v.len() < n {
        let p = DVec2::from_angle(rng.uniform(0.0, 6.3)) * rng.uniform(1.2, 2.5);
        let clear = object.circumradius() + r + 0.05;
        if p.length() > clear && v.iter().all(|q| (q.position - p).length() > 2.0 * r + 0.05) {
            v.push(Pose::new(p, rng.uniform(-3.0, 3.0)));
        }
    }
    v
}

/// All robots on one side: evenly on an arc of `radius` from `from` to `to` (radians).
fn arc_starts(n: usize, radius: f64, from: f64, to: f64, theta: f64) -> Vec<Pose> {
    (0..n)
        .map(|k| {
            let a = from + (to - from) * k as f64 / (n - 1).max(1) as f64;
            Pose::new(DVec2::from_angle(a) * radius, theta)
        })
        .collect()
}

fn rectangle_robot(length: f64, width: f64) -> RobotShape {
    RobotShape::Polygon(ConvexPolygon::rectangle(length, width).unwrap())
}

#[test]
fn proposition4_maintain_closure_keeps_constraints() {
    // Start in closure: 7 point robots on the caging ring of a hexagon.
    let object = ConvexPolygon::regular(6, 0.5).unwrap();
    let shape = RobotShape::Point;
    let goal = DVec2::new(2.0, 1.0);
    let probe =
        Controller::new(config(goal), &object, shape.clone(), Kinematics::Holonomic).unwrap();
    let n = 7;
    let r = probe.slot_radius(n);
    let starts: Vec<Pose> = (0..n)
        .map(|k| {
            Pose::new(
                DVec2::from_angle(0.3 + k as f64 * std::f64::consts::TAU / n as f64) * r,
                0.0,
            )
        })
        .collect();
    let geo = CageGeometry::new(&object, shape.clone()).unwrap();
    let dt = 0.01;
    let mut worst = f64::NEG_INFINITY;
    let mut moved = 0.0;
    // The object turns when pushed off its centre: Ġ = ∇G·ṗ_i + ∇G·ṗ_k + ∂G/∂θ·θ̇. The last
    // term is measured per step as G at the new orientation minus G at the previous one,
    // with the robots where they now are.
    let mut previous_theta: Option<f64> = None;
    let mut rotation_term = 0.0f64;
    let mut turned = 0.0f64;
    let out = run(
        config(goal),
        object,
        shape,
        Kinematics::Holonomic,
        starts,
        goal,
        3000,
        dt,
        |w, _| {
            worst = worst.max(worst_pair_g(&geo, w));
            moved = w.object_pose.position.length();
            if let Some(theta) = previous_theta {
                let now = pair_gs(&geo, w, w.object_pose.theta);
                let before = pair_gs(&geo, w, theta);
                for (g1, g0) in now.iter().zip(&before) {
                    rotation_term = rotation_term.max(g1 - g0);
                }
                turned = turned.max(w.object_pose.theta.abs());
            }
            previous_theta = Some(w.object_pose.theta);
        },
    );
    println!(
        "prop4: closed at {:?}, worst pair G = {worst:.4}, object moved {moved:.2} m, turned up to \
         {turned:.3} rad, largest ∂G/∂θ·θ̇·dt = {rotation_term:.5}",
        out.closed_at
    );
    assert!(out.closed_at.is_some());
    assert!(
        turned > 0.01,
        "the object never turned: the θ term is not exercised"
    );
    // Every g_j ≤ 0 up to O(step): one step moves a robot at most max_speed·dt, and turns
    // the object by at most what the θ term measured.
    assert!(
        worst <= 0.5 * dt * 2.0 + rotation_term,
        "pair constraint violated: {worst}"
    );
    assert!(
        moved > 1.0,
        "the team did not transport the object ({moved})"
    );
    assert!(!out.cage_broken);
}

fn trial(seed: u64, kin: Kinematics, spin: f64) -> (bool, String) {
    let mut rng = Rng::new(seed);
    let object = random_polygon(&mut rng, 0.5);
    let n = rng.range(3, 8);
    let shape = match rng.range(0, 2) {
        0 => RobotShape::Point,
        1 => RobotShape::Disc {
            radius: rng.uniform(0.03, 0.08),
        },
        _ => {
            let l = rng.uniform(0.1, 0.2);
            rectangle_robot(l, l * rng.uniform(0.5, 1.0))
        }
    };
    let r = match &shape {
        RobotShape::Disc { radius } => *radius,
        RobotShape::Polygon(p) => p.circumradius(),
        _ => 0.0,
    };
    // Every other trial starts clustered: all robots within a 120° arc, 1 m beyond the object.
    let clustered = seed % 2 == 1;
    let starts = if clustered {
        let a = rng.uniform(0.0, 6.3);
        let th = rng.uniform(-3.0, 3.0);
        arc_starts(
            n,
            object.circumradius() + r + 1.0,
            a,
            a + rng.uniform(0.5, 2.1),
            th,
        )
    } else {
        random_starts(&mut rng, &object, n, r)
    };
    let goal = DVec2::from_angle(rng.uniform(0.0, 6.3)) * rng.uniform(1.5, 2.5);
    let dt = 0.04;
    let mut world = World::new(object, Pose::new(DVec2::ZERO, 0.0), shape.clone(), starts);
    world.spin = spin;
    let out = run_with_kills(config(goal), world, kin, goal, 2500, dt, &[], |_, _| {});
    let ok = out.reached && !out.cage_broken;
    (
        ok,
        format!(
            "seed {seed} n={n} shape={} clustered={clustered} reached={} closed_at={:?} broken={} steps={}",
            match shape {
                RobotShape::Point => "point",
                RobotShape::Disc { .. } => "disc",
                RobotShape::Polygon(_) => "rect",
            },
            out.reached,
            out.closed_at,
            out.cage_broken,
            out.steps
        ),
    )
}

fn sweep(name: &str, seeds: std::ops::Range<u64>, kin: Kinematics, spin: f64) -> (usize, usize) {
    let only = std::env::var("CAGE_SEED")
        .ok()
        .and_then(|s| s.parse::<u64>().ok());
    let mut ok = 0;
    let mut trials = 0;
    for s in seeds {
        if only.is_some_and(|o| o != s) {
            continue;
        }
        trials += 1;
        let (success, msg) = trial(s, kin, spin);
        if success {
            ok += 1
        } else {
            println!("{name} failed: {msg}")
        }
    }
    println!(
        "{name}: {ok}/{trials} = {:.0}%",
        100.0 * ok as f64 / trials.max(1) as f64
    );
    (ok, trials)
}

#[test]
fn end_to_end_holonomic() {
    // The 90 % bar was set on a translating object (60/60 now); the turning world
    // (DEFAULT_SPIN, once 21/24, now 57/60) is held to the differential-drive bar. 60 seeds, not 24: a small window's rate
    // moves by a trial or two with any change to where a team closes.
    let (ok, trials) = sweep(
        "end-to-end holonomic",
        1000..1060,
        Kinematics::Holonomic,
        0.0,
    );
    assert!(ok * 10 >= trials * 9, "success {ok}/{trials}");
    let (ok, trials) = sweep(
        "end-to-end holonomic, object turning",
        1000..1060,
        Kinematics::Holonomic,
        DEFAULT_SPIN,
    );
    assert!(
        ok * 10 >= trials * 8,
        "turning-object success {ok}/{trials}"
    );
}

#[test]
fn end_to_end_differential_drive() {
    // 40 seeds: 35/40 (34/40 before unicycles drove backwards in transport, 30/40 while
    // `World::caged` counted a robot squeezing the object by a rounding error as a broken
    // cage); the first 10 alone once went 8/10 to 5/10. What still fails is mostly the cage
    // opening in transport: a unicycle's axle moves along its heading, not with u, so a pair
    // does not move quite in parallel as Proposition 4 assumes.
    let (ok, trials) = sweep(
        "end-to-end differential drive",
        5000..5040,
        Kinematics::DifferentialDrive,
        DEFAULT_SPIN,
    );
    assert!(
        ok * 10 >= trials * 7,
        "differential drive success {ok}/{trials}"
    );
}

/// The shipped scenarios from clustered starts: every robot on an arc of radius 1 m spanning
/// 120° (the default scenario is 120°..240°), here at four rotations of the arc.
#[test]
fn shipped_scenarios_from_clustered_starts() {
    let scenarios: Vec<(&str, ConvexPolygon, RobotShape, usize, DVec2)> = vec![
        (
            "triangle-3-rect",
            ConvexPolygon::regular(3, 0.3).unwrap(),
            rectangle_robot(0.2, 0.14),
            3,
            DVec2::new(1.5, 0.5),
        ),
        (
            "square-4-disc",
            ConvexPolygon::rectangle(0.5, 0.5).unwrap(),
            RobotShape::Disc { radius: 0.08 },
            4,
            DVec2::new(1.5, -0.5),
        ),
        (
            "pentagon-5-disc",
            ConvexPolygon::regular(5, 0.35).unwrap(),
            RobotShape::Disc { radius: 0.08 },
            5,
            DVec2::new(-1.2, 1.0),
        ),
    ];
    let dt = 0.04;
    let mut ok = 0;
    let mut trials = 0;
    for (name, object, shape, n, goal) in &scenarios {
        if std::env::var("CAGE_SCEN").is_ok_and(|v| v != *name) {
            continue;
        }
        for rot in [0.0f64, 90.0, 180.0, 270.0] {
            if std::env::var("CAGE_ROT").is_ok_and(|v| v.parse::<f64>().ok() != Some(rot)) {
                continue;
            }
            let (from, to) = ((120.0 + rot).to_radians(), (240.0 + rot).to_radians());
            let starts = arc_starts(*n, 1.0, from, to, 0.0);
            let out = run(
                scenario_config(*goal),
                object.clone(),
                shape.clone(),
                Kinematics::Holonomic,
                starts,
                *goal,
                // 90 s, the scenarios' time limit.
                2250,
                dt,
                |_, _| {},
            );
            trials += 1;
            let success = out.reached && !out.cage_broken;
            if success {
                ok += 1;
            }
            println!(
                "{name} arc +{rot}°: reached={} closed_at={:?} broken={} t={:.1} s",
                out.reached,
                out.closed_at.map(|s| s as f64 * dt),
                out.cage_broken,
                out.steps as f64 * dt
            );
        }
    }
    println!("shipped scenarios, clustered starts: {ok}/{trials}");
    assert!(ok * 10 >= trials * 9, "success {ok}/{trials}");
}

/// Runs `n` disc robots (radius 0.08) from a circle of radius 1 m around `object` with the
/// given kills; true if the team reached the goal, caged throughout since first closure (the
/// truth check counts dead bodies too, as the launcher's does) and re-closed after the last.
fn survives_kills(
    object: &ConvexPolygon,
    n: usize,
    goal: DVec2,
    kills: &[(f64, usize)],
    max_s: f64,
) -> bool {
    let dt = 0.04;
    let step = |t: f64| (t / dt) as usize;
    let kill_steps: Vec<(usize, usize)> = kills.iter().map(|&(t, k)| (step(t), k)).collect();
    let last = kill_steps.iter().map(|k| k.0).max().unwrap_or(0);
    let first = kill_steps.iter().map(|k| k.0).min().unwrap_or(0);
    let tau = std::f64::consts::TAU;
    let starts = arc_starts(n, 1.0, 0.3, 0.3 + tau * (n - 1) as f64 / n as f64, 0.0);
    let world = World::new(
        object.clone(),
        Pose::new(DVec2::ZERO, 0.0),
        RobotShape::Disc { radius: 0.08 },
        starts,
    );
    let out = run_with_kills(
        scenario_config(goal),
        world,
        Kinematics::Holonomic,
        goal,
        step(max_s),
        dt,
        &kill_steps,
        |_, _| {},
    );
    println!(
        "kills {kills:?}: reached={} closed_at={:?} reclosed={:?} broken={} t={:.1} s",
        out.reached,
        out.closed_at.map(|s| s as f64 * dt),
        out.reclosed_at.map(|s| s as f64 * dt),
        out.cage_broken,
        out.steps as f64 * dt
    );
    out.reached
        && !out.cage_broken
        && out.closed_at.is_some_and(|c| c < first)
        && out.reclosed_at.is_some_and(|r| r > last)
}

/// Beyond the paper: one of five disc robots dies mid-transport and its body stays where it
/// stopped (passive, pushed by the object). The four living robots re-form around it and
/// re-close without it; the object stays caged throughout and reaches the goal. Every victim,
/// at two points of the transport.
#[test]
fn losing_one_of_five_mid_transport_stays_caged_and_reaches_the_goal() {
    let object = ConvexPolygon::regular(5, 0.35).unwrap();
    let goal = DVec2::new(-1.2, 1.0);
    let mut failures = Vec::new();
    for victim in 0..5 {
        for kill_s in [6.0, 9.0] {
            if !survives_kills(&object, 5, goal, &[(kill_s, victim)], 120.0) {
                failures.push((victim, kill_s));
            }
        }
    }
    assert!(failures.is_empty(), "failed: {failures:?}");
}

/// Two of six lost one after the other, adjacent in the ring or not, the second while the
/// team may still be re-forming after the first.
#[test]
fn losing_two_of_six_one_after_the_other_stays_caged_and_reaches_the_goal() {
    let object = ConvexPolygon::regular(6, 0.35).unwrap();
    let goal = DVec2::new(1.6, 0.0);
    let mut failures = Vec::new();
    for (a, b) in [(1, 4), (2, 3), (0, 1), (5, 2)] {
        for (ta, tb) in [(6.0, 9.0), (6.0, 12.0)] {
            let kills = [(ta, a), (tb, b)];
            if !survives_kills(&object, 6, goal, &kills, 120.0) {
                failures.push(kills);
            }
        }
    }
    assert!(failures.is_empty(), "failed: {failures:?}");
}

/// An object that stops moving in transport (wedged, or too heavy to push): the robots behind
/// it push in vain while those ahead of it drive on with the goal term and open their pairs
/// (campaign seed 2028 trial 11, three unicycles about a 9-gon, its rear two jammed against
/// it). The team must hold the cage however long the object stays put.
#[test]
fn a_team_whose_object_stalls_in_transport_keeps_it_caged() {
    for kin in [Kinematics::Holonomic, Kinematics::DifferentialDrive] {
        let object = ConvexPolygon::regular(9, 0.23).unwrap();
        let shape = rectangle_robot(0.127, 0.101);
        let goal = DVec2::new(1.8, 0.9);
        let probe = Controller::new(scenario_config(goal), &object, shape.clone(), kin).unwrap();
        let n = 3;
        let tau = std::f64::consts::TAU;
        let starts = arc_starts(n, probe.slot_radius(n), 0.2, 0.2 + tau * 2.0 / 3.0, 0.4);
        let mut world = World::new(object, Pose::new(DVec2::ZERO, 0.0), shape, starts);
        world.pinned = true;
        let dt = 0.04;
        let geometry = probe.geometry().clone();
        let mut worst = f64::NEG_INFINITY;
        let out = run_with_kills(
            scenario_config(goal),
            world,
            kin,
            goal,
            (20.0 / dt) as usize,
            dt,
            &[],
            |w, _| worst = worst.max(worst_pair_g(&geometry, w)),
        );
        println!(
            "{kin:?}: closed at {:?} s, broken {}, widest pair since at G = {worst:.4} m",
            out.closed_at.map(|s| s as f64 * dt),
            out.cage_broken
        );
        assert!(out.closed_at.is_some(), "{kin:?}: the team never closed");
        assert!(
            !out.cage_broken,
            "{kin:?}: the cage opened while the object was stalled"
        );
    }
}

/// Robot 0's controller and input in a ring of six discs (radius 0.08 m) evenly spaced on its
/// slot circle about a hexagon of circumradius 0.3 m at the origin, every teammate claiming:
/// the ring reads G = −0.17 m, below the kinematic tests' δ2.
fn closed_hexagon_ring(config: ControllerConfig, kin: Kinematics) -> (Controller, ControlInput) {
    let object = ConvexPolygon::regular(6, 0.3).unwrap();
    let ctl = Controller::new(config, &object, RobotShape::Disc { radius: 0.08 }, kin).unwrap();
    let n = 6;
    let estimate = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.0,
        delta: 0.0,
    };
    let input = ControlInput::evenly_spaced(n, ctl.slot_radius(n), estimate);
    (ctl, input)
}

/// A closed team whose pairs overlap more deeply than δ2 (packed behind an object it pushes, or
/// about a small one) transports in parallel (eq. 6): holding such a robot in eq. 4, where its
/// jamming terms push it apart from its neighbours, slows the robots behind the object while those
/// ahead drive on, and the ring stretches into a lobe that cannot claim (campaign seed 2030
/// trial 36: the object never moved while the robots ahead of it drove on, 3.5 m away from it).
#[test]
fn a_closed_team_packed_below_delta2_transports_in_parallel() {
    let config = scenario_config(DVec2::new(2.0, 0.0));
    let (mut ctl, input) = closed_hexagon_ring(config, Kinematics::Holonomic);
    let mut out = ctl.step(&input);
    for _ in 0..10 {
        out = ctl.step(&input);
    }
    assert!(
        out.g_left < config.delta2 && out.g_right < config.delta2,
        "the ring must be packed below delta2 = {}: G = {}, {}",
        config.delta2,
        out.g_left,
        out.g_right
    );
    assert_eq!(
        out.mode,
        Mode::GoToGoal,
        "the closed team must be transporting"
    );
    // Eq. 6: every robot moves at k2·u_T, u_T the unit direction to the goal (beyond 0.5 m).
    let expected = DVec2::X * config.k2;
    assert!(
        (out.desired_velocity - expected).length() < 1e-12,
        "u = {} against k2 u_T = {expected}",
        out.desired_velocity
    );
}

/// In transport a unicycle heading against u drives backwards and turns back towards that
/// heading, instead of turning through 180° (tracking the point ahead is unstable backwards,
/// and the turn swings the axle up to 2L out of the formation: kinematic seed 5002 broke its
/// cage so). Ahead of the formation and outside transport it tracks the point ahead as before.
#[test]
fn a_unicycle_heading_against_the_goal_in_transport_drives_backwards_without_turning_round() {
    let config = scenario_config(DVec2::new(2.0, 0.0));
    let (mut ctl, mut input) = closed_hexagon_ring(config, Kinematics::DifferentialDrive);
    for _ in 0..10 {
        if ctl.step(&input).mode == Mode::GoToGoal {
            break;
        }
    }
    assert_eq!(
        ctl.mode(),
        Mode::GoToGoal,
        "the closed team must be transporting"
    );
    // The goal is along +x: u points at bearing 0.
    let command = |ctl: &mut Controller, input: &mut ControlInput, theta: f64| {
        input.own.theta = theta;
        input.teammates[0].theta = theta;
        let out = ctl.step(input);
        assert_eq!(out.mode, Mode::GoToGoal);
        match out.command {
            Command::Unicycle { v, omega } => (v, omega),
            other => panic!("a unicycle got {other:?}"),
        }
    };
    let (v, omega) = command(&mut ctl, &mut input, std::f64::consts::PI + 0.1);
    assert!(v < 0.0, "backwards: v = {v}");
    assert!(
        omega < 0.0,
        "turning back towards heading π, not away: ω = {omega}"
    );
    let (v, omega) = command(&mut ctl, &mut input, 0.1);
    assert!(
        v > 0.0 && omega < 0.0,
        "forwards towards heading 0: v = {v}, ω = {omega}"
    );
}

/// In transport a rectangle unicycle that the object presses from behind, pinned at a heading φ
/// off u_T, keeps pace with the formation along u_T (v·cos φ = k2) instead of tracking's
/// k2·cos φ: the object pushed into it moved no faster than it got out of the way (campaign seed
/// 2031 trial 32 slowed to 0.02 m/s and ran out of time). Out of contact it tracks as before.
#[test]
fn a_rectangle_unicycle_pressed_by_the_object_ahead_keeps_pace_with_the_formation() {
    let object = ConvexPolygon::regular(6, 0.3).unwrap();
    let config = scenario_config(DVec2::new(2.0, 0.0));
    let shape = rectangle_robot(0.2, 0.08);
    let mut ctl = Controller::new(config, &object, shape, Kinematics::DifferentialDrive).unwrap();
    let estimate = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.0,
        delta: 0.0,
    };
    let mut input = ControlInput::evenly_spaced(6, ctl.slot_radius(6), estimate);
    let geometry = ctl.geometry().clone();
    let heading = 1.0;
    let slot = input.own.position;
    let mut command_at = |ctl: &mut Controller, position: DVec2| {
        input.own = Pose::new(position, heading);
        input.teammates[0] = input.own;
        let mut out = ctl.step(&input);
        for _ in 0..10 {
            out = ctl.step(&input);
        }
        assert!(
            out.mode == Mode::GoToGoal || out.mode == Mode::MaintainClosure,
            "the closed team must be transporting, robot 0 is in {:?}",
            out.mode
        );
        match out.command {
            Command::Unicycle { v, .. } => (v, out.closure.object_clearance),
            other => panic!("a unicycle got {other:?}"),
        }
    };
    // Robot 0 sits on the goal side (bearing 0, the goal along +x): move it in along +x until
    // it touches the hexagon.
    let (mut outside, mut inside) = (slot.x, 0.0);
    for _ in 0..60 {
        let x = 0.5 * (outside + inside);
        let clearance =
            geometry.object_clearance(Pose::new(DVec2::new(x, 0.0), heading), &estimate);
        if clearance < 0.5 * config.contact_tolerance {
            inside = x;
        } else {
            outside = x;
        }
    }
    let (v, clearance) = command_at(&mut ctl, DVec2::new(outside, 0.0));
    assert!(
        clearance >= 0.0 && clearance < config.contact_tolerance,
        "robot 0 must touch the object: clearance {clearance}"
    );
    assert!(
        (v * heading.cos() - config.k2).abs() < 1e-9,
        "along u_T it moves at v·cos φ = {} against the formation's k2 = {}",
        v * heading.cos(),
        config.k2
    );
    let (v_free, clearance) = command_at(&mut ctl, slot);
    assert!(
        clearance > config.contact_tolerance,
        "at its slot robot 0 is clear of the object"
    );
    assert!(
        v_free * heading.cos() < config.k2 && v_free < v,
        "out of contact it tracks: v = {v_free} against {v} in contact"
    );
}

/// An enclosing rectangle unicycle does not turn in place to open a pair that still overlaps: with
/// the object stalled, a robot dropped back to Enclose turned towards u at 1.2 rad/s and its pair
/// went from G = −0.021 m to 0 in ten steps, the two robots unmoved (the stalled-object test
/// above, with eq. 3 on the heading alone). At every heading about its slot, the turn it is commanded
/// never raises G of its pair at δ1 or above, and at some headings that holds a turn tracking
/// would have made.
#[test]
fn an_enclosing_rectangle_unicycle_never_turns_to_open_an_overlapping_pair() {
    let object = ConvexPolygon::regular(6, 0.3).unwrap();
    let config = scenario_config(DVec2::new(2.0, 0.0));
    let kin = Kinematics::DifferentialDrive;
    let shape = rectangle_robot(0.2, 0.08);
    let n = 6;
    let estimate = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.0,
        delta: 0.0,
    };
    let bearing = DVec2::from_angle(std::f64::consts::TAU / n as f64);
    let mut enclosing = 0;
    let mut held = 0;
    for k in 0..72 {
        let mut ctl = Controller::new(config, &object, shape.clone(), kin).unwrap();
        let mut input = ControlInput::evenly_spaced(n, ctl.slot_radius(n), estimate);
        input.team_closed = false;
        input.own.theta = k as f64 * std::f64::consts::TAU / 72.0;
        let geometry = ctl.geometry().clone();
        let g_right = |input: &ControlInput, theta: f64| {
            let own = Pose::new(input.own.position, theta);
            geometry
                .pair(own, input.teammates[1], &input.object)
                .constraint
                .value
        };
        // The right pair between δ1 and 0: overlapping, but short of the claim.
        let target = 0.5 * config.delta1;
        let mut steps = 0;
        while g_right(&input, input.own.theta) < target && steps < 1000 {
            input.teammates[1].position += bearing * 1e-3;
            steps += 1;
        }
        let g = g_right(&input, input.own.theta);
        if !(config.delta1..=0.0).contains(&g) {
            continue;
        }
        let out = (0..3).map(|_| ctl.step(&input)).last().unwrap();
        if out.mode != Mode::Enclose {
            continue;
        }
        enclosing += 1;
        let Command::Unicycle { omega, .. } = out.command else {
            panic!("a unicycle got {:?}", out.command);
        };
        let rate = (g_right(&input, input.own.theta + 1e-3) - g) / 1e-3;
        assert!(
            omega * rate <= 0.0,
            "heading {:.2} rad: the turn ω = {omega} raises the pair's G = {g} at {rate} m/rad",
            input.own.theta
        );
        let u = out.desired_velocity;
        let off_heading = u.length() > 1e-6
            && u.normalize().dot(DVec2::from_angle(input.own.theta)) < 10f64.to_radians().cos();
        if omega == 0.0 && off_heading {
            held += 1;
        }
    }
    assert!(
        enclosing >= 36,
        "only {enclosing} of 72 headings left the robot enclosing with an overlapping pair"
    );
    assert!(
        held > 0,
        "no heading needed its turn held: the test shows nothing"
    );
}

/// A rectangle's C-obstacle turns with it, so a unicycle's heading moves its pairs' G although
/// eq. 3's gradient is in the position only (campaign seed 2029 trial 13: eight rectangle
/// unicycles turning in place to the goal opened a pair from the claim's edge to the truth's in
/// 0.1 s, the two robots' distance unchanged). Eq. 3 acts on the heading too: a claimed robot
/// whose pair reads G at δ1 or above turns, beyond what tracking u asks, the way that lowers it.
#[test]
fn a_claimed_rectangle_unicycle_turns_to_close_a_pair_at_the_claim_edge() {
    let object = ConvexPolygon::regular(6, 0.3).unwrap();
    let config = scenario_config(DVec2::new(2.0, 0.0));
    let kin = Kinematics::DifferentialDrive;
    let mut ctl = Controller::new(config, &object, rectangle_robot(0.2, 0.08), kin).unwrap();
    let n = 6;
    let estimate = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.0,
        delta: 0.0,
    };
    let mut input = ControlInput::evenly_spaced(n, ctl.slot_radius(n), estimate);
    input.claims[..n].fill(true);
    for _ in 0..10 {
        ctl.step(&input);
    }
    assert!(
        ctl.mode().claims_closure(),
        "the ring must claim: {:?}",
        ctl.mode()
    );
    // Move the right neighbour out until that pair reads G just past δ1, still claimed.
    let bearing = DVec2::from_angle(std::f64::consts::TAU / n as f64);
    let mut out = ctl.step(&input);
    while out.g_right < config.delta1 + 0.2 * config.hysteresis {
        input.teammates[1].position += bearing * 1e-3;
        out = ctl.step(&input);
        assert!(
            out.mode.claims_closure(),
            "claim lost at G = {}",
            out.g_right
        );
    }
    let Command::Unicycle { omega, .. } = out.command else {
        panic!("a unicycle got {:?}", out.command);
    };
    // What tracking u alone asks (the law of `track`, in transport).
    let (u, h) = (out.desired_velocity, DVec2::from_angle(input.own.theta));
    let steer = if u.dot(h) < -0.5 * u.length() {
        -1.0
    } else {
        1.0
    };
    let tracking = (steer * u.dot(h.perp()) / config.lookahead)
        .clamp(-config.max_turn_rate, config.max_turn_rate);
    let extra = omega - tracking;
    assert!(
        extra != 0.0,
        "no turn beyond tracking for a pair at G = {}",
        out.g_right
    );
    let turned = Pose::new(input.own.position, input.own.theta + 1e-3 * extra.signum());
    let after = ctl
        .geometry()
        .pair(turned, input.teammates[1], &input.object)
        .constraint
        .value;
    assert!(
        after < out.g_right,
        "the extra turn ({extra} rad/s) raises G {} to {after}",
        out.g_right
    );
}
