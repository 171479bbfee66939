//! Exact translational caging at the true orientation, for the launcher's truth monitor: the
//! object is caged when its configuration lies in a bounded component of the free space, the
//! paper's closure configuration space C_cls (section 3.1, Fig. 3), with C-obstacles as in
//! eq. 1. Not a control-step path: it allocates.
//!
//! Each robot's C-obstacle A_k ⊕ (−O_θ) is the exact Minkowski sum of the two convex polygons
//! (edges merged by angle; the hull of all vertex differences for a point footprint). A disc
//! is replaced by an inscribed 48-gon, so obstacles are slightly smaller than the truth and
//! a "caged" answer is never optimistic (gaps narrower than ≈ 0.2% of r may be missed as
//! closed). The union is built with geo's cascaded `unary_union`; the object is caged iff its reference
//! point is strictly inside the outer ring of a union component and in no obstacle's interior,
//! i.e. in a bounded component (a hole) of the free space. Obstacles that only touch are
//! merged by the closed-set union (a measure-zero difference, documented). The SE(2) tube
//! certificate ([`crate::se2::caged_under_any_rotation`]) is tried before the union: it implies
//! a cage at every orientation, so at this one, and costs no boolean operation.

pub use crate::c_space::{c_obstacle, footprint, minkowski_sum};
use crate::constraint::{Pose, RobotShape};
use crate::polygon::ConvexPolygon;
use geo::{Contains, Point, Polygon, unary_union};
use glam::DVec2;

/// Whether the object at `object_pose` is caged (translations at its true orientation) by the
/// robots given as world-frame footprints.
pub fn object_caged_footprints(
    object: &ConvexPolygon,
    object_pose: Pose,
    footprints: &[Vec<DVec2>],
) -> bool {
    if footprints.len() < 2 {
        return false;
    }
    // The tube certificate implies the union's answer: a loop inside one chain of overlapping
    // obstacles winds around q, so q is in a hole of that chain's union component (the tube
    // also checks that q is in no obstacle). It only ever says "caged", so the union decides
    // every other case and the verdict is the union's. It costs linearly in the robots (GJK
    // per pair) and no boolean operation, and gives up at the first pair too far apart:
    // benches/se2.rs puts a caged ring's tube at a fifth of its union at n = 8.
    if crate::se2::caged_under_any_rotation(object, object_pose, footprints) {
        return true;
    }
    let obstacles: Vec<Polygon<f64>> = footprints
        .iter()
        .map(|f| c_obstacle(object, object_pose.theta, f))
        .collect();
    let q = Point::new(object_pose.position.x, object_pose.position.y);
    if obstacles.iter().any(|c| c.contains(&q)) {
        return false;
    }
    // One cascaded union of all obstacles, not n − 1 pairwise unions of a growing polygon.
    let union = unary_union(&obstacles);
    union.0.iter().any(|p| {
        let outer = Polygon::new(p.exterior().clone(), vec![]);
        outer.contains(&q)
    })
}

/// The closure region (the paper's C_cls, Fig. 3) at orientation `theta`: the bounded
/// components of the free translation space, i.e. the holes of the union of the robots'
/// C-obstacles, as rings of world-frame points. Empty when the robots enclose nothing.
pub fn closure_region(
    object: &ConvexPolygon,
    theta: f64,
    footprints: &[Vec<DVec2>],
) -> Vec<Vec<DVec2>> {
    let obstacles: Vec<Polygon<f64>> = footprints
        .iter()
        .map(|f| c_obstacle(object, theta, f))
        .collect();
    unary_union(&obstacles)
        .0
        .iter()
        .flat_map(|p| p.interiors().iter())
        .map(|ring| ring.points().map(|q| DVec2::new(q.x(), q.y())).collect())
        .collect()
}

/// `object_caged_footprints` for robots given as (shape, pose).
pub fn object_caged(
    object: &ConvexPolygon,
    object_pose: Pose,
    robots: &[(RobotShape, Pose)],
) -> bool {
    let fps: Vec<Vec<DVec2>> = robots.iter().map(|(s, p)| footprint(s, *p)).collect();
    object_caged_footprints(object, object_pose, &fps)
}

/// The footprint outline eroded by at least `by` on every side: scaled about its centroid by
/// 1 − by/h_min, which moves each edge (at distance h ≥ h_min) inward by (by/h_min)·h ≥ by.
pub fn eroded(outline: &[DVec2], by: f64) -> Vec<DVec2> {
    let centroid = outline.iter().copied().sum::<DVec2>() / outline.len() as f64;
    let h_min = (0..outline.len())
        .map(|k| {
            let (a, b) = (outline[k], outline[(k + 1) % outline.len()]);
            let edge = (b - a).normalize_or_zero();
            edge.perp_dot(centroid - a).abs()
        })
        .fold(f64::INFINITY, f64::min);
    let scale = (1.0 - by / h_min).max(0.5);
    outline
        .iter()
        .map(|v| centroid + (*v - centroid) * scale)
        .collect()
}

/// How deep two convex polygons overlap: the least distance one must move along an edge
/// normal of either to separate them (the separating axis theorem), 0 when they do not.
pub fn penetration_depth(a: &[DVec2], b: &[DVec2]) -> f64 {
    let support = |poly: &[DVec2], dir: DVec2| {
        poly.iter()
            .map(|v| v.dot(dir))
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let mut depth = f64::INFINITY;
    for poly in [a, b] {
        for k in 0..poly.len() {
            let edge = poly[(k + 1) % poly.len()] - poly[k];
            let normal = edge.perp().normalize_or_zero();
            if normal == DVec2::ZERO {
                continue;
            }
            // Overlap of the two shadows on this axis (either orientation of the normal).
            let overlap = support(a, normal) + support(b, -normal);
            let overlap = overlap.min(support(a, -normal) + support(b, normal));
            depth = depth.min(overlap);
            if depth <= 0.0 {
                return 0.0;
            }
        }
    }
    if depth.is_finite() { depth } else { 0.0 }
}

/// World-frame footprints as the truth checks take them: a body pressed into the object (a
/// physics engine's contacts, or a kinematic push, leave bodies overlapping it by up to a few
/// millimetres) is eroded by its depth, so the object touches it instead of lying inside its
/// C-obstacle, which would read "uncaged" however tightly the team holds it. Eroding only shrinks C-obstacles, so a "caged" verdict stays one the
/// full-size bodies would give at the nearest touching configuration (never optimistic).
pub fn in_contact(
    mut bodies: Vec<Vec<DVec2>>,
    object: &ConvexPolygon,
    pose: Pose,
) -> Vec<Vec<DVec2>> {
    let object_world = object.transformed(pose.position, pose.theta);
    let reach = object.circumradius();
    for body in &mut bodies {
        let centre = body.iter().copied().sum::<DVec2>() / body.len().max(1) as f64;
        let radius = body
            .iter()
            .map(|v| (*v - centre).length())
            .fold(0.0, f64::max);
        if (centre - pose.position).length() > reach + radius {
            continue; // the bounding circles are apart
        }
        let depth = penetration_depth(body, &object_world);
        if depth > 0.0 {
            // A hair more than the depth, so the two only touch.
            *body = eroded(body, depth * 1.01 + 1e-6);
        }
    }
    bodies
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::c_space::ring;

    #[test]
    fn a_large_ring_is_caged_through_the_tube_and_a_ring_with_a_gap_through_the_union() {
        let object = ConvexPolygon::regular(6, 0.3).unwrap();
        let disc = RobotShape::Disc { radius: 0.05 };
        let n = 20;
        // `missing` discs sent far off leave a gap wider than the hexagon's circumdiameter.
        let discs_at = |missing: usize| -> Vec<Vec<DVec2>> {
            (0..n)
                .map(|k| {
                    let dir = DVec2::from_angle(k as f64 * std::f64::consts::TAU / n as f64);
                    let at = if k < missing { 10.0 } else { 0.37 };
                    footprint(&disc, Pose::new(dir * at, 0.0))
                })
                .collect()
        };
        let pose = Pose::new(DVec2::ZERO, 0.2);
        let (closed, open) = (discs_at(0), discs_at(8));
        assert!(crate::se2::caged_under_any_rotation(&object, pose, &closed));
        assert!(object_caged_footprints(&object, pose, &closed));
        // The union alone agrees: the object's point lies in a hole of the closed ring's union.
        let q = Point::new(0.0, 0.0);
        assert!(
            closure_region(&object, pose.theta, &closed)
                .iter()
                .any(|hole| Polygon::new(ring(hole), vec![]).contains(&q))
        );
        assert!(!crate::se2::caged_under_any_rotation(&object, pose, &open));
        assert!(!object_caged_footprints(&object, pose, &open));
    }

    #[test]
    fn separated_polygons_have_no_penetration_and_overlapping_squares_the_overlap() {
        let square = |x: f64| {
            vec![
                DVec2::new(x, 0.0),
                DVec2::new(x + 1.0, 0.0),
                DVec2::new(x + 1.0, 1.0),
                DVec2::new(x, 1.0),
            ]
        };
        assert_eq!(penetration_depth(&square(0.0), &square(1.5)), 0.0);
        assert!((penetration_depth(&square(0.0), &square(0.9)) - 0.1).abs() < 1e-12);
        assert!((penetration_depth(&square(0.0), &square(-0.75)) - 0.25).abs() < 1e-12);
    }
}
