//! Configuration-space obstacles: robot footprints in the world frame and the C-obstacle
//! A ⊕ (−O_θ) of each (the paper, eq. 1), shared by the translational check ([`crate::truth`])
//! and the SE(2) check ([`crate::se2`]). Not a control-step path: it allocates.

use crate::constraint::{Pose, RobotShape};
use crate::polygon::ConvexPolygon;
use geo::{ConvexHull, Coord, LineString, MultiPoint, Point, Polygon};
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

pub(crate) fn ring(v: &[DVec2]) -> LineString<f64> {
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
