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

impl Config {
    /// The object overlaps a robot in the truth: not a configuration a run can reach.
    fn object_overlaps_a_robot(&self) -> bool {
        let cl = Clearance::new(&self.object, self.pose.theta, &self.shape);
        self.robots
            .iter()
            .any(|&r| cl.clearance(self.pose.position, r) < 0.0)
    }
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

/// Discs or points evenly around the object, a little beyond its circumcircle, so that it
/// often cannot leave even when free to turn.
fn random_ring(rng: &mut Rng) -> Config {
    let object = random_polygon(rng, 0.5);
    let pose = Pose::new(
        DVec2::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)),
        rng.uniform(-3.0, 3.0),
    );
    let r = if rng.range(0, 2) == 0 {
        0.0
    } else {
        rng.uniform(0.05, 0.15)
    };
    let shape = if r == 0.0 {
        RobotShape::Point
    } else {
        RobotShape::Disc { radius: r }
    };
    let n = rng.range(4, 9);
    let rho = object.circumradius();
    let base = rng.uniform(0.0, 6.3);
    let robots = (0..n)
        .map(|k| {
            let a = base + std::f64::consts::TAU * (k as f64 + rng.uniform(-0.2, 0.2)) / n as f64;
            Pose::new(
                pose.position + DVec2::from_angle(a) * (rho * rng.uniform(0.8, 1.15) + r),
                0.0,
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

/// `robots` as a robot sees them: each up to `error` off in a random direction.
fn seen_within(rng: &mut Rng, robots: &[Pose], error: f64) -> Vec<Pose> {
    robots
        .iter()
        .map(|p| {
            let off = DVec2::from_angle(rng.uniform(0.0, 6.3)) * rng.uniform(0.0, error);
            Pose::new(p.position + off, p.theta)
        })
        .collect()
}

/// Every robot's closure test against its ring neighbours (ring order about `est`), as an
/// agent seeing `poses` runs it, with the neighbours each test used.
fn ring_reports(
    geo: &CageGeometry,
    est: ObjectEstimate,
    poses: &[Pose],
    delta1: f64,
    angle_margin: f64,
) -> Vec<(ClosureReport, (usize, usize))> {
    let mut ring = Ring::new();
    let pos: Vec<DVec2> = poses.iter().map(|p| p.position).collect();
    ring.update(est.position, &pos, &vec![true; pos.len()]);
    (0..poses.len())
        .map(|i| {
            let (l, r) = ring.neighbours(i).unwrap();
            let report = closure_test(&ClosureInput {
                geometry: geo,
                object: est,
                own: poses[i],
                left: poses[l],
                right: poses[r],
                overlap_threshold: delta1,
                angle_margin,
                contact_tolerance: 0.0,
            });
            (report, (l, r))
        })
        .collect()
}

/// A ring as its agents see it (every robot up to `error` off, the object exactly), with each
/// robot's closure test and the neighbours it used.
struct SeenRing {
    truth: Config,
    seen: Vec<Pose>,
    est: ObjectEstimate,
    geo: CageGeometry,
    reports: Vec<(ClosureReport, (usize, usize))>,
}

impl SeenRing {
    /// `None` when the truth is not one a run can reach (the object overlaps a robot).
    fn draw(
        rng: &mut Rng,
        truth: Config,
        error: f64,
        delta1: f64,
        angle_margin: f64,
    ) -> Option<Self> {
        let seen = seen_within(rng, &truth.robots, error);
        if truth.object_overlaps_a_robot() {
            return None;
        }
        let est = ObjectEstimate {
            position: truth.pose.position,
            theta: truth.pose.theta,
            delta: 0.0,
        };
        let geo = CageGeometry::new(&truth.object, truth.shape.clone()).unwrap();
        let reports = ring_reports(&geo, est, &seen, delta1, angle_margin);
        Some(Self {
            truth,
            seen,
            est,
            geo,
            reports,
        })
    }

    fn all_claim(&self) -> bool {
        self.reports.iter().all(|(report, _)| report.closed)
    }

    /// The flood fill at resolution `h` finds no escape for the true object.
    fn assert_caged(&self, trial: usize, h: f64) {
        let t = &self.truth;
        assert!(
            !flood_escapes(&t.object, t.pose, &t.robots, &t.shape, h, true),
            "trial {trial}: closure claimed from poses {:?} but the object escapes from {:?}",
            self.seen,
            t.robots
        );
    }
}

/// Signed angle from `from` to `to` about the origin.
fn step(from: DVec2, to: DVec2) -> f64 {
    from.perp_dot(to).atan2(from.dot(to))
}

/// Whether robot `own`'s chain, with the pairs' witnesses alone as links (the links before
/// `CageGeometry::link`), has a step that is not forward.
fn witnesses_reverse_a_step(
    geo: &CageGeometry,
    est: ObjectEstimate,
    own: Pose,
    (left, right): (Pose, Pose),
) -> bool {
    let (pl, pr) = (geo.pair(own, left, &est), geo.pair(own, right, &est));
    let a = geo.witness(pl.other_point, pl.own_point, est.theta) - est.position;
    let b = geo.witness(pr.own_point, pr.other_point, est.theta) - est.position;
    let s = geo.chain_point(own, est.theta) - est.position;
    step(a, s).min(step(s, b)) <= 0.0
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
        if cfg.object_overlaps_a_robot() {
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
        if cfg.object_overlaps_a_robot() {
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

fn discs_at(centres: &[(f64, f64)]) -> Vec<Pose> {
    centres
        .iter()
        .map(|&(x, y)| Pose::new(DVec2::new(x, y), 0.0))
        .collect()
}

fn with_shape(shape: &RobotShape, robots: &[Pose]) -> Vec<(RobotShape, Pose)> {
    robots.iter().map(|&p| (shape.clone(), p)).collect()
}

/// The brute-force grid: 2 cm and 3°.
const GRID_H: f64 = 0.02;
const GRID_TURNS: usize = 120;

#[test]
fn a_rod_caged_against_translation_by_four_discs_escapes_by_rotating() {
    let rod = ConvexPolygon::rectangle(1.0, 0.12).unwrap();
    let disc = RobotShape::Disc { radius: 0.1 };
    // Two discs 5 cm beyond the ends, two beside the middle: the C-obstacles overlap at θ = 0,
    // but the diagonal gaps (≈ 0.5 m) let a turned rod through.
    let robots = discs_at(&[(0.65, 0.0), (0.0, 0.28), (-0.65, 0.0), (0.0, -0.28)]);
    let pose = Pose::new(DVec2::ZERO, 0.0);
    let rs = with_shape(&disc, &robots);
    assert!(truth::object_caged(&rod, pose, &rs), "caged at θ = 0");
    let se2 = se2::object_caged_se2(&rod, pose, &rs, se2::DEFAULT_SLICES);
    assert!(!se2.caged, "the SE(2) check must not certify it");
    // A certain escape: a path of cells each clear of every robot by the in-cell motion.
    assert!(flood_escapes_se2(
        &rod, pose, &robots, &disc, GRID_H, GRID_TURNS, false
    ));
}

#[test]
fn a_tightly_caged_square_is_caged_in_se2() {
    let square = ConvexPolygon::rectangle(0.4, 0.4).unwrap();
    let disc = RobotShape::Disc { radius: 0.1 };
    // 3 cm from each face: a quarter-turn is blocked and the gaps are narrower than the square.
    let robots = discs_at(&[(0.33, 0.0), (0.0, 0.33), (-0.33, 0.0), (0.0, -0.33)]);
    let pose = Pose::new(DVec2::new(0.01, -0.005), 0.05);
    let se2 = se2::object_caged_se2(
        &square,
        pose,
        &with_shape(&disc, &robots),
        se2::DEFAULT_SLICES,
    );
    assert!(se2.caged);
    assert!(
        se2.slices_built < se2::DEFAULT_SLICES,
        "rotation is blocked: the search stops early ({} slices)",
        se2.slices_built
    );
    // Every true escape would be found when only deep penetrations block.
    assert!(!flood_escapes_se2(
        &square, pose, &robots, &disc, GRID_H, GRID_TURNS, true
    ));
}

#[test]
fn a_hexagon_spinning_freely_in_a_ring_is_caged_in_se2() {
    let hexagon = ConvexPolygon::regular(6, 0.25).unwrap();
    let disc = RobotShape::Disc { radius: 0.1 };
    let robots: Vec<Pose> = (0..7)
        .map(|k| {
            Pose::new(
                DVec2::from_angle(k as f64 * std::f64::consts::TAU / 7.0) * 0.38,
                0.0,
            )
        })
        .collect();
    let pose = Pose::new(DVec2::ZERO, 0.3);
    let bodies = with_shape(&disc, &robots);
    let se2 = se2::object_caged_se2(&hexagon, pose, &bodies, 90);
    assert!(se2.caged);
    assert_eq!(
        se2.slices_built, 0,
        "neighbours closer than its width: the tube holds"
    );
    let footprints: Vec<Vec<DVec2>> = bodies
        .iter()
        .map(|(s, p)| truth::footprint(s, *p))
        .collect();
    let sliced = se2::sliced_se2_footprints(&hexagon, pose, &footprints, 90);
    assert!(sliced.caged);
    assert_eq!(
        sliced.slices_built, 15,
        "it spins: every slice of one period (a sixth of the turn) is needed"
    );
    assert!(!flood_escapes_se2(
        &hexagon, pose, &robots, &disc, GRID_H, GRID_TURNS, true
    ));
}

#[test]
fn se2_cages_are_never_escapable_by_the_brute_force_reference() {
    let mut rng = Rng::new(15);
    let slices = 72;
    let (mut configs, mut certified, mut translation_caged) = (0, 0, 0);
    let (mut reference_caged, mut agreed, mut tube) = (0, 0, 0);
    for trial in 0..400 {
        // Half the trials ring the object closely, where rotation often stays trapped.
        let cfg = if trial % 2 == 0 {
            random_config(&mut rng)
        } else {
            random_ring(&mut rng)
        };
        if cfg.object_overlaps_a_robot() {
            continue;
        }
        configs += 1;
        let rs = with_shape(&cfg.shape, &cfg.robots);
        let translation = truth::object_caged(&cfg.object, cfg.pose, &rs);
        let se2 = se2::object_caged_se2(&cfg.object, cfg.pose, &rs, slices);
        tube += usize::from(se2.caged && se2.slices_built == 0);
        translation_caged += usize::from(translation);
        // How often the check finds a cage the reference cannot break (it is conservative,
        // by ≈ 2ε at 72 slices, so this is a rate, not an assertion).
        if translation
            && !flood_escapes_se2(
                &cfg.object,
                cfg.pose,
                &cfg.robots,
                &cfg.shape,
                GRID_H,
                GRID_TURNS,
                true,
            )
        {
            reference_caged += 1;
            agreed += usize::from(se2.caged);
        }
        if se2.caged {
            certified += 1;
            // Caged under rotation implies caged at the fixed orientation.
            assert!(
                translation,
                "trial {trial}: SE(2)-caged but not translation-caged"
            );
            assert!(
                !flood_escapes_se2(
                    &cfg.object,
                    cfg.pose,
                    &cfg.robots,
                    &cfg.shape,
                    GRID_H,
                    GRID_TURNS,
                    false
                ),
                "trial {trial}: SE(2) check says caged, the reference finds an escape: {:?}",
                cfg.robots
            );
        }
    }
    println!(
        "se2: {configs} configs, {translation_caged} translation-caged, {certified} SE(2)-certified \
         ({tube} by the tube certificate), 0 escapes; the reference finds no escape in \
         {reference_caged}, the check certifies {agreed} of them"
    );
    assert!(tube > 5, "too few tube certificates ({tube}) to test it");
    assert!(
        certified > 30,
        "too few SE(2) cages ({certified}) to mean anything"
    );
}

/// Discs evenly around the object at `radius` about its position, `n` of them.
fn ring_about(pose: Pose, n: usize, radius: f64) -> Vec<Pose> {
    (0..n)
        .map(|k| {
            let a = 0.2 + std::f64::consts::TAU * k as f64 / n as f64;
            Pose::new(pose.position + DVec2::from_angle(a) * radius, 0.0)
        })
        .collect()
}

#[test]
fn full_rotation_claims_about_a_thin_rod_are_caged_in_se2() {
    // The agents' full-rotation closure (Δ = π) about the shipped scenario's rod, discs on
    // rings of several radii and team sizes: every claim must be a cage under rotation for the
    // brute-force reference.
    let rod = ConvexPolygon::rectangle(1.0, 0.12).unwrap();
    let disc = RobotShape::Disc { radius: 0.08 };
    let delta1 = -0.0325;
    let pose = Pose::new(DVec2::new(0.1, -0.2), 0.4);
    let estimate = |delta| ObjectEstimate {
        position: pose.position,
        theta: pose.theta,
        delta,
    };
    let mut full_claims = 0;
    for n in [8usize, 12, 16, 18] {
        for radius in [0.6, 0.66, 0.72] {
            let cfg = Config {
                object: rod.clone(),
                pose,
                shape: disc.clone(),
                robots: ring_about(pose, n, radius),
            };
            if cfg.object_overlaps_a_robot() {
                continue;
            }
            let full = claims(&cfg, estimate(std::f64::consts::PI), delta1);
            // Δ = π asks more of every pair than any smaller interval.
            assert!(
                !full || claims(&cfg, estimate(0.05), delta1),
                "n={n} r={radius}: a full-rotation claim without the bounded one"
            );
            if full {
                full_claims += 1;
                assert!(
                    !flood_escapes_se2(&rod, pose, &cfg.robots, &disc, GRID_H, GRID_TURNS, false),
                    "n={n} r={radius}: full-rotation claim, the rod turns out"
                );
            }
        }
    }
    assert!(full_claims >= 2, "only {full_claims} full-rotation claims");
    // And the mode matters: four discs claim bounded closure about the rod with its
    // orientation known exactly (it then turns out, see above), never full-rotation closure.
    let cfg = Config {
        object: rod.clone(),
        pose: Pose::new(DVec2::ZERO, 0.0),
        shape: RobotShape::Disc { radius: 0.1 },
        robots: discs_at(&[(0.65, 0.0), (0.0, 0.28), (-0.65, 0.0), (0.0, -0.28)]),
    };
    let at = |delta| ObjectEstimate {
        delta,
        ..ObjectEstimate::default()
    };
    assert!(claims(&cfg, at(0.0), delta1), "bounded claim");
    assert!(
        !claims(&cfg, at(std::f64::consts::PI), delta1),
        "no full claim"
    );
}

/// The winding condition bounds the sum of a robot's two steps by 2·angle_margin, not each
/// step by angle_margin (caging-core/src/closure.rs): with angle_margin at least the error of
/// one step, the true steps still add up to more than zero. Claims made from perturbed poses
/// (every robot seen up to 3 mm off, angle_margin 0.05 rad: chain points stand at least about
/// 0.3 m from the object, so a step errs by up to about 0.02 rad and the margin is a few times
/// that) where some robot has a step shorter than angle_margin must leave the true object
/// caged.
#[test]
fn claims_from_noisy_poses_with_a_short_step_are_never_escapable() {
    let mut rng = Rng::new(2028);
    let (h, delta1, error, angle_margin) = (0.02, -0.04, 0.003, 0.05);
    let (mut claimed, mut short) = (0, 0);
    for trial in 0..2500 {
        let object = random_polygon(&mut rng, 0.5);
        let pose = Pose::new(DVec2::ZERO, rng.uniform(-3.0, 3.0));
        let shape = RobotShape::Disc {
            radius: rng.uniform(0.05, 0.15),
        };
        let n = rng.range(5, 12);
        let rho = object.circumradius();
        let robots: Vec<Pose> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + rng.uniform(-0.45, 0.45)) / n as f64;
                Pose::new(DVec2::from_angle(a) * rho * rng.uniform(0.9, 1.6), 0.0)
            })
            .collect();
        let truth = Config {
            object,
            pose,
            shape,
            robots,
        };
        let Some(ring) = SeenRing::draw(&mut rng, truth, error, delta1, angle_margin) else {
            continue;
        };
        if !ring.all_claim() {
            continue;
        }
        claimed += 1;
        ring.assert_caged(trial, h);
        if ring.reports.iter().any(|(r, _)| {
            let (a, s, b) = (r.witness_left, r.chain_point, r.witness_right);
            step(a, s).min(step(s, b)) < angle_margin
        }) {
            short += 1;
        }
    }
    println!("{claimed} claims, {short} with a step shorter than angle_margin, 0 escapes");
    assert!(
        short >= 10,
        "only {short} of {claimed} claims had a short step: the test exercises nothing"
    );
}

/// Nineteen rectangles (0.156 × 0.118 m) about a 12-gon of circumradius 0.89 m, as campaign
/// seed 2031 trial 32 stood in transport: the robots ahead of the object in two layers, the
/// outer ones (robots 8, 10, 12, 14, 16, 18) 1.4-1.6 m out between inner neighbours 0.05-0.07
/// rad away in bearing. Every pair overlaps deeply (G about −1.2 to −1.4 m against δ1 = −0.031
/// m), but the footprints' nearest points, where the pair's witness comes from, stand up to a
/// footprint's radius round from the robots' bearings: robot 16's witness with robot 15 lies
/// ahead of robot 16's own chain point, so its steps reversed and the team never claimed at
/// once. The chain's links, drawn to the midpoint of the two chain points while it surely lies
/// in both C-obstacles, keep every robot's two steps forward, and the claim is sound: the
/// object cannot escape.
#[test]
fn a_ring_of_rectangles_in_two_layers_claims_with_every_step_forward() {
    let object = ConvexPolygon::regular(12, 0.8924).unwrap();
    let shape = RobotShape::Polygon(ConvexPolygon::rectangle(0.156, 0.118).unwrap());
    let robots: Vec<Pose> = [
        (1.100, -0.452, -2.247),
        (1.252, 0.024, 0.357),
        (0.713, 0.599, -0.873),
        (-0.228, 0.915, -1.259),
        (-0.705, 1.082, 2.626),
        (-0.730, -0.590, -0.906),
        (-0.476, -1.259, -0.914),
        (0.008, -1.120, -0.481),
        (0.232, -1.592, -0.482),
        (0.356, -1.069, -0.362),
        (0.633, -1.513, -0.416),
        (0.510, -1.008, 1.611),
        (0.958, -1.327, -0.185),
        (0.599, -0.742, 2.503),
        (1.025, -0.984, -2.135),
        (0.707, -0.609, -2.226),
        (1.291, -0.983, -1.299),
        (0.966, -0.607, -2.122),
        (1.424, -0.798, 2.164),
    ]
    .iter()
    // Rounded to the millimetre, the robots pushing the object overlap it by a fraction of
    // one: 2 mm further out they stand just clear of it, as in the run.
    .map(|&(x, y, theta)| {
        let p = DVec2::new(x, y);
        Pose::new(p + p.normalize() * 0.002, theta)
    })
    .collect();
    let estimate = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.0,
        delta: 0.05,
    };
    assert!(
        !(Config {
            object: object.clone(),
            pose: Pose::new(DVec2::ZERO, 0.0),
            shape: shape.clone(),
            robots: robots.clone(),
        })
        .object_overlaps_a_robot(),
        "the stance must be one a run can reach"
    );
    let (delta1, angle_margin) = (-0.031, 0.02);
    let geo = CageGeometry::new(&object, shape.clone()).unwrap();
    let mut reversed_by_witnesses = Vec::new();
    for (i, (report, (l, r))) in ring_reports(&geo, estimate, &robots, delta1, angle_margin)
        .into_iter()
        .enumerate()
    {
        assert!(
            report.closed,
            "robot {i} (neighbours {l}, {r}) does not claim: G = {:.3}, {:.3} m, winding margin \
             {:.4} rad",
            report.left.value, report.right.value, report.winding_margin
        );
        if witnesses_reverse_a_step(&geo, estimate, robots[i], (robots[l], robots[r])) {
            reversed_by_witnesses.push(i);
        }
    }
    assert!(
        reversed_by_witnesses.contains(&16),
        "the witnesses alone must reverse a step of robot 16 here, or this stance tests nothing \
         (reversed: {reversed_by_witnesses:?})"
    );
    let pose = Pose::new(estimate.position, estimate.theta);
    assert!(
        !flood_escapes(&object, pose, &robots, &shape, 0.02, true),
        "the ring claims, but the object escapes"
    );
}

/// Claims of dense rings of rectangles in two layers (every other robot further out, random
/// headings), seen up to 3 mm off, leave the true object caged. In such rings the chain's links
/// sit at the midpoints of the chain points where the footprints' witnesses would reverse a
/// step; the test counts the claims that needed that and asks for some.
#[test]
fn claims_of_two_layer_rings_of_rectangles_are_never_escapable() {
    let mut rng = Rng::new(2031);
    let (h, delta1, error, angle_margin) = (0.02, -0.04, 0.003, 0.05);
    let (mut claimed, mut needed_links) = (0, 0);
    for trial in 0..2000 {
        let object = random_polygon(&mut rng, 0.5);
        let pose = Pose::new(DVec2::ZERO, rng.uniform(-3.0, 3.0));
        let (length, width) = (rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.2));
        let shape = RobotShape::Polygon(ConvexPolygon::rectangle(length, width).unwrap());
        let r = 0.5 * length.hypot(width);
        let n = rng.range(8, 21);
        let rho = object.circumradius();
        let robots: Vec<Pose> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + rng.uniform(-0.3, 0.3)) / n as f64;
                let out = if k % 2 == 0 {
                    rng.uniform(0.9, 1.1)
                } else {
                    rng.uniform(1.2, 1.8)
                };
                Pose::new(
                    DVec2::from_angle(a) * (rho * out + r),
                    rng.uniform(-3.1, 3.1),
                )
            })
            .collect();
        let truth = Config {
            object,
            pose,
            shape,
            robots,
        };
        let Some(ring) = SeenRing::draw(&mut rng, truth, error, delta1, angle_margin) else {
            continue;
        };
        if !ring.all_claim() {
            continue;
        }
        claimed += 1;
        let seen = &ring.seen;
        if ring.reports.iter().enumerate().any(|(i, (_, (l, r)))| {
            witnesses_reverse_a_step(&ring.geo, ring.est, seen[i], (seen[*l], seen[*r]))
        }) {
            needed_links += 1;
        }
        ring.assert_caged(trial, h);
    }
    println!(
        "{claimed} claims, {needed_links} where the witnesses alone reverse a step, 0 escapes"
    );
    assert!(
        needed_links >= 10,
        "only {needed_links} of {claimed} claims needed the links: the test exercises nothing"
    );
}
