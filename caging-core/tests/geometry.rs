mod common;

use caging_core::*;
use common::{Rng, random_polygon};
use glam::DVec2;
use parry2d_f64::math::Pose as PPose;
use parry2d_f64::query;
use parry2d_f64::shape::ConvexPolygon as PConvex;
use proptest::prelude::*;

fn polygon_from_seed(seed: u64) -> ConvexPolygon {
    random_polygon(&mut Rng::new(seed), 1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// D equals the convex hull of all pairwise vertex differences (hull by geo, whose robust
    /// predicates keep nearly collinear points that parry's hull tolerance drops).
    #[test]
    fn difference_body_is_hull_of_differences(seed in any::<u64>()) {
        let o = polygon_from_seed(seed);
        let d = DifferenceBody::new(&o);
        let diffs: Vec<DVec2> = o.vertices().iter()
            .flat_map(|a| o.vertices().iter().map(move |b| *a - *b)).collect();
        use geo::ConvexHull;
        let points: Vec<geo::Point<f64>> = diffs.iter().map(|p| geo::Point::new(p.x, p.y)).collect();
        let hull = geo::MultiPoint::from(points).convex_hull();
        let mut hv: Vec<DVec2> = hull.exterior().points().map(|p| DVec2::new(p.x(), p.y())).collect();
        hv.pop(); // the closing point repeats the first
        let hv = &hv;
        // D ⊆ hull: every vertex of D lies inside parry's hull. (Side counts are not compared:
        // parry drops nearly collinear hull points by its own tolerance, D merges only exactly
        // parallel edges within its own, and both are right.)
        for v in d.vertices() {
            for k in 0..hv.len() {
                let (a, b) = (hv[k], hv[(k + 1) % hv.len()]);
                let side = (b - a).normalize().perp_dot(*v - a);
                prop_assert!(side >= -1e-9, "D vertex {} outside the hull by {}", v, -side);
            }
        }
        // hull ⊆ D, and D's offsets are the hull's support values.
        for h in d.halfplanes() {
            let s = hv.iter().map(|v| v.dot(h.normal)).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!((s - h.offset).abs() < 1e-9, "support {} vs h {}", s, h.offset);
        }
        for v in hv {
            prop_assert!(d.max_g(*v).0 <= 1e-9);
        }
    }

    /// g-test ⇔ the C-obstacles p_i ⊕ (−O_θ), p_k ⊕ (−O_θ) intersect (parry intersection test).
    #[test]
    fn overlap_matches_parry(seed in any::<u64>(), theta in -3.2f64..3.2,
                             dx in -2.5f64..2.5, dy in -2.5f64..2.5) {
        let o = polygon_from_seed(seed);
        let d = DifferenceBody::new(&o);
        let neg: Vec<DVec2> = o.transformed(DVec2::ZERO, theta).iter().map(|v| -*v).rev().collect();
        let c = PConvex::from_convex_polyline_unmodified(neg).unwrap();
        let (pi, pk) = (DVec2::new(dx, dy), DVec2::new(0.1, -0.2));
        let g = d.overlap(pi - pk, theta).value;
        prop_assume!(g.abs() > 1e-7);
        let hit = query::intersection_test(&PPose::new(pi, 0.0), &c, &PPose::new(pk, 0.0), &c).unwrap().intersecting;
        prop_assert_eq!(g <= 0.0, hit, "G = {}", g);
    }

    /// Disc robots: G ≤ 0 ⇔ the two inflated C-obstacles intersect (parry distance ≤ 2r).
    #[test]
    fn disc_overlap_matches_parry(seed in any::<u64>(), theta in -3.2f64..3.2, r in 0.01f64..0.3,
                                  dx in -2.5f64..2.5, dy in -2.5f64..2.5) {
        let o = polygon_from_seed(seed);
        let d = DifferenceBody::new(&o).with_robot_radius(r);
        let neg: Vec<DVec2> = o.transformed(DVec2::ZERO, theta).iter().map(|v| -*v).rev().collect();
        let c = PConvex::from_convex_polyline_unmodified(neg).unwrap();
        let pi = DVec2::new(dx, dy);
        let g = d.overlap(pi, theta).value;
        let dist = query::distance(&PPose::new(pi, 0.0), &c, &PPose::new(DVec2::ZERO, 0.0), &c).unwrap().distance;
        prop_assert!((g - (dist - 2.0 * r)).abs() < 1e-9 || (g < 0.0 && dist == 0.0), "G {} dist {}", g, dist);
    }
}

/// Brute-force J: dense sampling of φ, value and gradient by finite differences.
fn sampled(d: &DifferenceBody, x: DVec2, th: f64, delta: f64, samples: usize) -> f64 {
    (0..=samples)
        .map(|s| th - delta + 2.0 * delta * s as f64 / samples as f64)
        .map(|phi| d.overlap(x, phi).value)
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn robust_overlap_matches_dense_sampling() {
    let mut rng = Rng::new(7);
    let mut worst_grad: f64 = 0.0;
    for trial in 0..300 {
        let o = random_polygon(&mut rng, 1.0);
        let r = if trial % 2 == 0 {
            0.0
        } else {
            rng.uniform(0.02, 0.2)
        };
        let d = DifferenceBody::new(&o).with_robot_radius(r);
        let x = DVec2::new(rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0));
        let th = rng.uniform(-3.0, 3.0);
        let delta = if trial % 25 == 0 {
            3.5
        } else {
            rng.uniform(0.0, 0.6)
        };
        let exact = d.robust_overlap(x, th, delta);
        let n = 4000;
        let s = sampled(&d, x, th, delta.min(std::f64::consts::PI), n);
        // Sampling under-estimates a maximum by at most |x|·(step)²/2 on arcs, by O(step) at kinks.
        let tol = (x.length() + 1.0) * (2.0 * delta / n as f64) * 2.0 + 1e-9;
        assert!(
            exact.value >= s - 1e-9,
            "trial {trial}: exact {} < sampled {}",
            exact.value,
            s
        );
        assert!(
            exact.value <= s + tol,
            "trial {trial}: exact {} > sampled {} + {tol}",
            exact.value,
            s
        );
        // Gradient against central differences of the sampled function.
        let h = 1e-4;
        let gx = (sampled(
            &d,
            x + DVec2::X * h,
            th,
            delta.min(std::f64::consts::PI),
            600,
        ) - sampled(
            &d,
            x - DVec2::X * h,
            th,
            delta.min(std::f64::consts::PI),
            600,
        )) / (2.0 * h);
        let gy = (sampled(
            &d,
            x + DVec2::Y * h,
            th,
            delta.min(std::f64::consts::PI),
            600,
        ) - sampled(
            &d,
            x - DVec2::Y * h,
            th,
            delta.min(std::f64::consts::PI),
            600,
        )) / (2.0 * h);
        let fd = DVec2::new(gx, gy);
        assert!((exact.gradient.length() - 1.0).abs() < 1e-9);
        // Near a kink (two constraints tied) the finite difference is not unit: skip those.
        if (fd.length() - 1.0).abs() < 0.05 {
            worst_grad = worst_grad.max((fd - exact.gradient).length());
        }
    }
    println!("worst gradient mismatch away from kinks: {worst_grad:.3e}");
    assert!(worst_grad < 0.2, "gradient mismatch {worst_grad}");
}

#[test]
fn robust_zero_vector_and_full_circle() {
    let o = ConvexPolygon::rectangle(2.0, 1.0).unwrap();
    let d = DifferenceBody::new(&o);
    let a = d.robust_overlap(DVec2::ZERO, 0.3, 0.2);
    assert!((a.value + 1.0).abs() < 1e-12 && (a.gradient.length() - 1.0).abs() < 1e-12);
    let full = d.robust_overlap(DVec2::new(0.6, 0.0), 0.0, 4.0);
    assert!((full.value - (0.6 - 1.0)).abs() < 1e-12);
    assert_eq!(full.kind, ActiveKind::Arc);
}

#[test]
fn pair_gradients_are_opposite() {
    // eq. 7: ∂G/∂p_k = −∂G/∂p_i, and both robots of a pair see the same G.
    let mut rng = Rng::new(3);
    for _ in 0..200 {
        let o = random_polygon(&mut rng, 1.0);
        let d = DifferenceBody::new(&o).with_robot_radius(rng.uniform(0.0, 0.1));
        let x = DVec2::new(rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0));
        let (th, dl) = (rng.uniform(-3.0, 3.0), rng.uniform(0.0, 0.4));
        let (a, b) = (d.robust_overlap(x, th, dl), d.robust_overlap(-x, th, dl));
        assert!((a.value - b.value).abs() < 1e-9);
        assert!((a.gradient + b.gradient).length() < 1e-6, "{:?} {:?}", a, b);
    }
}

#[test]
fn bad_inputs_give_typed_errors() {
    let p =
        |v: &[(f64, f64)]| ConvexPolygon::new(v.iter().map(|&(x, y)| DVec2::new(x, y)).collect());
    assert_eq!(
        p(&[(0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)]),
        Err(PolygonError::Clockwise)
    );
    assert!(matches!(
        p(&[(0.0, 0.0), (2.0, 0.0), (1.0, 0.3), (2.0, 2.0), (0.0, 2.0)]),
        Err(PolygonError::NotConvex { index: 2 })
    ));
    assert_eq!(
        p(&[(0.0, f64::NAN), (1.0, 0.0), (0.0, 1.0)]),
        Err(PolygonError::NonFinite { index: 0 })
    );
    let cfg = ControllerConfig {
        delta1: -0.1,
        delta2: -0.05,
        ..Default::default()
    };
    let err = cfg.validate().unwrap_err();
    assert_eq!(
        err,
        ConfigError::Thresholds {
            delta1: -0.1,
            delta2: -0.05
        }
    );
    assert!(err.to_string().contains("-0.05"));
    let cfg = ControllerConfig {
        delta1: 0.01,
        ..Default::default()
    };
    assert!(matches!(
        cfg.validate(),
        Err(ConfigError::Thresholds { .. })
    ));
    let cfg = ControllerConfig {
        k1: f64::NAN,
        ..Default::default()
    };
    assert!(matches!(
        cfg.validate(),
        Err(ConfigError::NonFinite { field: "k1", .. })
    ));
    let tri = ConvexPolygon::regular(3, 1.0).unwrap();
    let off = ConvexPolygon::new(vec![
        DVec2::new(1.0, 1.0),
        DVec2::new(2.0, 1.0),
        DVec2::new(1.0, 2.0),
    ])
    .unwrap();
    let e = Controller::new(
        ControllerConfig::default(),
        &tri,
        RobotShape::Polygon(off),
        Kinematics::Holonomic,
    );
    assert!(matches!(
        e,
        Err(ConfigError::Shape(
            ShapeError::OriginOutsideFootprint { .. }
        ))
    ));
    let e = Controller::new(
        ControllerConfig::default(),
        &tri,
        RobotShape::Disc { radius: -1.0 },
        Kinematics::Holonomic,
    );
    assert!(matches!(
        e,
        Err(ConfigError::Shape(ShapeError::BadRadius { radius: -1.0 }))
    ));
    assert_eq!(Mode::from_u8(Mode::GoToGoal as u8), Some(Mode::GoToGoal));
    assert_eq!(Mode::MaintainClosure.as_str(), "MaintainClosure");
    assert_eq!(Mode::from_u8(9), None);
}
