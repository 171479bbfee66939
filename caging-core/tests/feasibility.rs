//! The feasibility test is sound: every configuration that makes the agents' own closure
//! claim (caging_core::team_closure, at the margins' δ1) is declared feasible for its team
//! size (docs/architecture.md section 4.9).

use caging_core::closure::ClosureMode;
use caging_core::{
    CageGeometry, ConvexPolygon, MarginInputs, Margins, ObjectEstimate, Pose, RobotShape,
    team_closure,
};
use glam::DVec2;
use std::f64::consts::{PI, TAU};

fn inputs(n: usize) -> MarginInputs {
    MarginInputs {
        robots: n,
        position_std: 0.003,
        bound_sigma: 3.0,
        pose_age_s: 0.025,
        period_s: 0.005,
        max_speed: 0.4,
        k1: 0.12,
    }
}

/// A small deterministic generator, so a failure names a reproducible case.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn objects() -> Vec<(String, ConvexPolygon)> {
    let mut rng = Lcg(14);
    let mut out = Vec::new();
    for sides in [3, 4, 5, 6, 8, 12, 32] {
        let radius = rng.range(0.2, 0.6);
        out.push((
            format!("regular {sides}-gon r {radius:.2}"),
            ConvexPolygon::regular(sides, radius).unwrap(),
        ));
    }
    out.push((
        "32-gon r 0.30 (the issue's repro)".into(),
        ConvexPolygon::regular(32, 0.3).unwrap(),
    ));
    for aspect in [2.0, 5.0, 10.0] {
        let length = rng.range(0.5, 1.2);
        out.push((
            format!("rectangle {length:.2} x aspect {aspect}"),
            ConvexPolygon::rectangle(length, length / aspect).unwrap(),
        ));
    }
    // Random convex polygons: points at sorted random angles on a circle, stretched (an
    // affine map keeps them convex).
    let mut made = 0;
    while made < 4 {
        let count = 3 + (rng.next() * 6.0) as usize;
        let mut angles: Vec<f64> = (0..count).map(|_| rng.range(0.0, TAU)).collect();
        angles.sort_by(f64::total_cmp);
        let (radius, stretch) = (rng.range(0.2, 0.5), rng.range(1.0, 3.0));
        let vertices = angles
            .iter()
            .map(|&a| DVec2::new(a.cos() * stretch, a.sin()) * radius)
            .collect();
        if let Ok(p) = ConvexPolygon::new(vertices) {
            out.push((format!("random {count}-gon"), p));
            made += 1;
        }
    }
    out
}

/// Counts the configurations that claim and asserts each is declared feasible.
fn claims_are_feasible(mode: ClosureMode) -> usize {
    let mut shapes = vec![
        RobotShape::Disc { radius: 0.1 },
        RobotShape::Polygon(ConvexPolygon::rectangle(0.2, 0.14).unwrap()),
    ];
    // The fine grid against full rotation costs about a second an object: one disc size there.
    if mode == ClosureMode::Bounded {
        shapes.push(RobotShape::Disc { radius: 0.05 });
    }
    let mut claims = 0;
    for (name, object) in objects() {
        // Discs do not overlap the object at the centroid: the ring is centred there.
        let centroid = object.centroid();
        for shape in &shapes {
            let Ok(margins) = Margins::derive(&object, shape, &inputs(6)) else {
                continue;
            };
            let margins = margins.with_closure(mode);
            let geometry = CageGeometry::new(&object, shape.clone()).unwrap();
            let bounding = geometry.robot_bounding_radius();
            let delta = match mode {
                ClosureMode::Bounded => 0.0,
                ClosureMode::FullRotation => PI,
            };
            let estimate = ObjectEstimate {
                position: DVec2::ZERO,
                theta: 0.0,
                delta,
            };
            for n in 3..=12 {
                for step in 0..24 {
                    let radius = object.circumradius() * (0.5 + 0.06 * step as f64) + bounding;
                    for phase in [0.0, 0.5] {
                        let poses: Vec<Pose> = (0..n)
                            .map(|k| {
                                let a = TAU * (k as f64 + phase) / n as f64;
                                // Footprints face the object.
                                Pose::new(centroid + DVec2::from_angle(a) * radius, a)
                            })
                            .collect();
                        // True bodies: clear of the object and of each other.
                        let clear = poses
                            .iter()
                            .all(|p| geometry.object_clearance(*p, &estimate) >= 0.0);
                        let apart = 2.0 * radius * (PI / n as f64).sin() >= 2.0 * bounding;
                        if !(clear && apart) {
                            continue;
                        }
                        if team_closure(&geometry, estimate, &poses, margins.delta1, 0.02) {
                            claims += 1;
                            let f = margins.feasibility(n);
                            assert!(
                                f.feasible,
                                "{name}, {shape:?}, {mode:?}: {n} robots on a ring of radius \
                                 {radius:.3} claim closure at delta1 = {:.4}, but the test \
                                 says {f:?}",
                                margins.delta1
                            );
                        }
                    }
                }
            }
        }
    }
    claims
}

#[test]
fn every_ring_that_claims_closure_at_the_estimated_orientation_is_declared_feasible() {
    let claims = claims_are_feasible(ClosureMode::Bounded);
    eprintln!("{claims} claiming configurations");
    assert!(
        claims > 100,
        "only {claims} claiming configurations were built"
    );
}

#[test]
fn every_ring_that_claims_closure_against_full_rotation_is_declared_feasible() {
    let claims = claims_are_feasible(ClosureMode::FullRotation);
    eprintln!("{claims} claiming configurations");
    assert!(
        claims > 20,
        "only {claims} claiming configurations were built"
    );
}

#[test]
fn three_discs_may_cage_the_32gon_of_the_issue_as_an_equilateral_triangle_does() {
    let object = ConvexPolygon::regular(32, 0.3).unwrap();
    let disc = RobotShape::Disc { radius: 0.1 };
    let margins = Margins::derive(&object, &disc, &inputs(3)).unwrap();
    let geometry = CageGeometry::new(&object, disc).unwrap();
    let poses: Vec<Pose> = (0..3)
        .map(|k| Pose::new(DVec2::from_angle(TAU * k as f64 / 3.0) * 0.4, 0.0))
        .collect();
    assert!(team_closure(
        &geometry,
        ObjectEstimate::default(),
        &poses,
        margins.delta1,
        0.02
    ));
    assert!(
        margins.feasibility(3).feasible,
        "{:?}",
        margins.feasibility(3)
    );
}
