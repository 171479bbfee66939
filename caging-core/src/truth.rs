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
//! merged by the closed-set union (a measure-zero difference, documented).

use crate::constraint::{Pose, RobotShape};
use crate::polygon::ConvexPolygon;
use geo::{Contains, ConvexHull, Coord, LineString, MultiPoint, Point, Polygon, unary_union};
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
    let reflected: Vec<DVec2> = object
        .transformed(DVec2::ZERO, theta)
        .into_iter()
        .map(|v| -v)
        .collect();
    match minkowski_sum(footprint, &reflected) {
        Some(sum) => Polygon::new(ring(&sum), vec![]),
        // A point or a segment footprint (or a degenerate one): the hull of all sums.
        None => {
            let pts: Vec<Point<f64>> = footprint
                .iter()
                .flat_map(|a| {
                    reflected
                        .iter()
                        .map(move |v| Point::new(a.x + v.x, a.y + v.y))
                })
                .collect();
            MultiPoint::from(pts).convex_hull()
        }
    }
}

/// `p` counter-clockwise from its lowest vertex (least y, then least x), or `None` for fewer
/// than 3 vertices or no area.
fn ccw_from_lowest(p: &[DVec2]) -> Option<Vec<DVec2>> {
    if p.len() < 3 {
        return None;
    }
    let area2: f64 = (0..p.len())
        .map(|i| p[i].perp_dot(p[(i + 1) % p.len()]))
        .sum();
    if area2.abs() <= 1e-300 {
        return None;
    }
    let mut v = p.to_vec();
    if area2 < 0.0 {
        v.reverse();
    }
    let lowest =
        (0..v.len()).min_by(|&i, &k| v[i].y.total_cmp(&v[k].y).then(v[i].x.total_cmp(&v[k].x)))?;
    v.rotate_left(lowest);
    Some(v)
}

/// The exact Minkowski sum of two convex polygons (either orientation), counter-clockwise:
/// their edges merged by angle, O(|p| + |q|), instead of the hull of all |p|·|q| vertex
/// sums. `None` when either has fewer than 3 vertices or no area.
pub fn minkowski_sum(p: &[DVec2], q: &[DVec2]) -> Option<Vec<DVec2>> {
    let (p, q) = (ccw_from_lowest(p)?, ccw_from_lowest(q)?);
    let (n, m) = (p.len(), q.len());
    let edge = |v: &[DVec2], i: usize| v[(i + 1) % v.len()] - v[i % v.len()];
    let mut out = Vec::with_capacity(n + m);
    let (mut i, mut j) = (0, 0);
    // Both start at their lowest vertex, whose sum is the sum's lowest; each step takes the
    // edge turning least (both when parallel).
    while i < n || j < m {
        out.push(p[i % n] + q[j % m]);
        let cross = if i == n {
            -1.0
        } else if j == m {
            1.0
        } else {
            edge(&p, i).perp_dot(edge(&q, j))
        };
        if cross >= 0.0 && i < n {
            i += 1;
        }
        if cross <= 0.0 && j < m {
            j += 1;
        }
    }
    Some(out)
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

fn ring(v: &[DVec2]) -> LineString<f64> {
    LineString::new(v.iter().map(|p| Coord { x: p.x, y: p.y }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use geo::Area;

    #[test]
    fn the_minkowski_sum_is_the_hull_of_all_vertex_sums() {
        let object = ConvexPolygon::regular(5, 0.3).unwrap();
        for (k, shape) in [
            RobotShape::Disc { radius: 0.08 },
            RobotShape::Polygon(ConvexPolygon::rectangle(0.2, 0.14).unwrap()),
        ]
        .iter()
        .enumerate()
        {
            for step in 0..12 {
                let theta = step as f64 * 0.55;
                let fp = footprint(shape, Pose::new(DVec2::new(0.4, -0.2 * k as f64), theta));
                let exact = c_obstacle(&object, theta, &fp);
                let o = object.transformed(DVec2::ZERO, theta);
                let hull = MultiPoint::from(
                    fp.iter()
                        .flat_map(|a| o.iter().map(move |v| Point::new(a.x - v.x, a.y - v.y)))
                        .collect::<Vec<_>>(),
                )
                .convex_hull();
                // Every vertex of the sum is a vertex sum, so the sum lies in the hull: equal
                // areas make them the same set.
                let (ea, ha) = (exact.unsigned_area(), hull.unsigned_area());
                assert!((ea - ha).abs() < 1e-12 * ha.max(1.0), "{ea} vs {ha}");
            }
        }
    }
}
