//! Exact translational caging at the true orientation, for the launcher's truth monitor: the
//! object is caged when its configuration lies in a bounded component of the free space, the
//! paper's closure configuration space C_cls (section 3.1, Fig. 3), with C-obstacles as in
//! eq. 1. Not a control-step path: it allocates.
//!
//! Each robot's C-obstacle A_k ⊕ (−O_θ) is the convex hull of all vertex differences. A disc
//! is replaced by an inscribed 48-gon, so obstacles are slightly smaller than the truth and
//! a "caged" answer is never optimistic (gaps narrower than ≈ 0.2% of r may be missed as
//! closed). The union is built with geo's BooleanOps; the object is caged iff its reference
//! point is strictly inside the outer ring of a union component and in no obstacle's interior,
//! i.e. in a bounded component (a hole) of the free space. Obstacles that only touch are
//! merged by the closed-set union (a measure-zero difference, documented).

use crate::constraint::{Pose, RobotShape};
use crate::polygon::ConvexPolygon;
use geo::{
    BooleanOps, Contains, ConvexHull, Coord, LineString, MultiPoint, MultiPolygon, Point, Polygon,
};
use glam::DVec2;

const DISC_SIDES: usize = 48;

/// World-frame footprint vertices of a robot (a disc as an inscribed polygon; a point as itself).
pub fn footprint(shape: &RobotShape, pose: Pose) -> Vec<DVec2> {
    match shape {
        RobotShape::Point => vec![pose.position],
        RobotShape::Disc { radius } => (0..DISC_SIDES)
            .map(|k| {
                pose.position
                    + DVec2::from_angle(k as f64 * std::f64::consts::TAU / DISC_SIDES as f64)
                        * *radius
            })
            .collect(),
        RobotShape::Polygon(p) => p.transformed(pose.position, pose.theta),
    }
}

/// C-obstacle A ⊕ (−O_θ) of one footprint (world vertices), as a geo polygon.
pub fn c_obstacle(object: &ConvexPolygon, theta: f64, footprint: &[DVec2]) -> Polygon<f64> {
    let o = object.transformed(DVec2::ZERO, theta);
    let pts: Vec<Point<f64>> = footprint
        .iter()
        .flat_map(|a| o.iter().map(move |v| Point::new(a.x - v.x, a.y - v.y)))
        .collect();
    MultiPoint::from(pts).convex_hull()
}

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
    let obstacles: Vec<Polygon<f64>> = footprints
        .iter()
        .map(|f| c_obstacle(object, object_pose.theta, f))
        .collect();
    let q = Point::new(object_pose.position.x, object_pose.position.y);
    if obstacles.iter().any(|c| c.contains(&q)) {
        return false;
    }
    let mut union = MultiPolygon::new(vec![obstacles[0].clone()]);
    for c in &obstacles[1..] {
        union = union.union(&MultiPolygon::new(vec![c.clone()]));
    }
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
    let Some((first, rest)) = footprints.split_first() else {
        return Vec::new();
    };
    let mut union = MultiPolygon::new(vec![c_obstacle(object, theta, first)]);
    for f in rest {
        union = union.union(&MultiPolygon::new(vec![c_obstacle(object, theta, f)]));
    }
    union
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

#[allow(dead_code)]
fn ring(v: &[DVec2]) -> LineString<f64> {
    LineString::new(v.iter().map(|p| Coord { x: p.x, y: p.y }).collect())
}
