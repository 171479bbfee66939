mod common;

use caging_core::*;
use common::*;
use glam::DVec2;

struct Config {
    object: ConvexPolygon,
    pose: Pose,
    shape: RobotShape,
    robots: Vec<Pose>,
}

/// Robots roughly around the object near its boundary, so a good share is caged.
fn random_config(rng: &mut Rng) -> Config {
    let object = random_polygon(rng, 1.0);
    let pose = Pose::new(
        DVec2::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)),
        rng.uniform(-3.0, 3.0),
    );
    let shape = match rng.range(0, 4) {
        0 | 1 => RobotShape::Point,
        2 | 3 => RobotShape::Disc {
            radius: rng.uniform(0.03, 0.2),
        },
        _ => RobotShape::Polygon(
            ConvexPolygon::rectangle(rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2)).unwrap(),
        ),
    };
    let n = rng.range(3, 7);
    let world = object.transformed(pose.position, pose.theta);
    let base = rng.uniform(0.0, 6.3);
    let robots = (0..n)
        .map(|k| {
            let a = base + std::f64::consts::TAU * (k as f64 + rng.uniform(-0.35, 0.35)) / n as f64;
            let dir = DVec2::from_angle(a);
            // Boundary distance of the object along dir from its position.
            let rb = world
                .iter()
                .map(|v| (*v - pose.position).dot(dir))
                .fold(0.0, f64::max);
            Pose::new(
                pose.position + dir * (rb + rng.uniform(0.0, 0.5)),
                rng.uniform(-3.0, 3.0),
            )
        })
        .collect();
    Config {
        object,
        pose,
        shape,
        robots,
    }
}

fn claims(cfg: &Config, estimate: ObjectEstimate, delta1: f64) -> bool {
    let geo = CageGeometry::new(&cfg.object, cfg.shape.clone()).unwrap();
    let mut ring = Ring::new();
    let pos: Vec<DVec2> = cfg.robots.iter().map(|r| r.position).collect();
    ring.update(estimate.position, &pos, &vec![true; pos.len()]);
    let ordered: Vec<Pose> = ring.order().map(|i| cfg.robots[i]).collect();
    team_closure(&geo, estimate, &ordered, delta1, 0.0)
}

#[test]
fn closure_claims_are_never_escapable() {
    let mut rng = Rng::new(2024);
    let h = 0.02;
    let (mut claimed, mut caged, mut accepted, mut configs) = (0, 0, 0, 0);
    let delta1 = -0.04;
    for trial in 0..800 {
        let cfg = random_config(&mut rng);
        // Some trials with an orientation interval that contains the truth.
        let delta = if trial % 3 == 0 {
            rng.uniform(0.0, 0.15)
        } else {
            0.0
        };
        let est = ObjectEstimate {
            position: cfg.pose.position,
            theta: cfg.pose.theta + rng.uniform(-delta, delta),
            delta,
        };
        // The object must not overlap a robot in the truth.
        let cl = Clearance::new(&cfg.object, cfg.pose.theta, &cfg.shape);
        if cfg
            .robots
            .iter()
            .any(|&r| cl.clearance(cfg.pose.position, r) < 0.0)
        {
            continue;
        }
        configs += 1;
        let claim = claims(&cfg, est, delta1);
        // Conservative raster: only cells wholly inside an obstacle block; no escape ⇒ caged.
        let escapes = flood_escapes(&cfg.object, cfg.pose, &cfg.robots, &cfg.shape, h, true);
        if claim {
            claimed += 1;
            assert!(
                !escapes,
                "trial {trial}: closure claimed but the object escapes: {:?}",
                cfg.robots
            );
        }
        if !escapes {
            caged += 1;
            if claim {
                accepted += 1;
            }
        }
    }
    println!(
        "soundness: {configs} configs, {claimed} claimed closure, 0 escapes; \
         {caged} certainly caged, test accepted {accepted} ({:.1}%)",
        100.0 * accepted as f64 / caged.max(1) as f64
    );
    assert!(
        claimed > 50,
        "too few closure claims ({claimed}) to mean anything"
    );
}

#[test]
fn truth_agrees_with_flood_fill() {
    let mut rng = Rng::new(99);
    let h = 0.02;
    let (mut n, mut caged, mut ambiguous) = (0, 0, 0);
    for trial in 0..160 {
        let cfg = random_config(&mut rng);
        let cl = Clearance::new(&cfg.object, cfg.pose.theta, &cfg.shape);
        if cfg
            .robots
            .iter()
            .any(|&r| cl.clearance(cfg.pose.position, r) < 0.0)
        {
            continue;
        }
        n += 1;
        let rs: Vec<(RobotShape, Pose)> =
            cfg.robots.iter().map(|&p| (cfg.shape.clone(), p)).collect();
        let truth = truth::object_caged(&cfg.object, cfg.pose, &rs);
        // Conservative oracle caged ⇒ truly caged; truly caged ⇒ optimistic oracle caged.
        let cons_escape = flood_escapes(&cfg.object, cfg.pose, &cfg.robots, &cfg.shape, h, true);
        let opt_escape = flood_escapes(&cfg.object, cfg.pose, &cfg.robots, &cfg.shape, h, false);
        if !cons_escape {
            // Discs are inscribed 48-gons in truth: allow nothing else.
            assert!(truth, "trial {trial}: oracle says caged, truth says free");
        }
        if truth {
            caged += 1;
            assert!(
                !opt_escape,
                "trial {trial}: truth says caged, oracle finds an escape"
            );
        }
        if cons_escape != opt_escape {
            ambiguous += 1;
        }
    }
    println!("truth: {n} configs, {caged} caged, {ambiguous} within one grid cell of the boundary");
    assert!(caged > 12);
}
