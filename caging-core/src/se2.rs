//! Caging in SE(2): may the object escape by rotating and translating together? For the
//! launcher's truth monitor (docs/architecture.md section 4, "The SE(2) certificate"). Not a
//! control-step path: it allocates.
//!
//! Orientation is split into K slices of width w = 2π/K, slice 0 centred at the true θ. Within
//! a slice every body point moves at most ε = 2ρ·sin(w/4) from its place at the slice centre
//! (ρ the object's circumradius about its reference point), so the C-obstacle at the centre
//! eroded by ε lies inside the C-obstacle at every orientation of the slice: each obstacle
//! A ⊕ (−O_θ) is convex, and a convex set whose ε-neighbourhood covers a point's ε-disc holds
//! the point. The complement of the eroded union therefore over-approximates the slice's
//! free space. A bounded free region (a hole of the union) of slice k is linked to every hole
//! of slices k ± 1 it touches, and to their unbounded outside unless a single union component
//! of that slice holds it strictly inside. A continuous escape crosses from slice to slice
//! at an orientation both share, in free space of both, so it would follow such links: if the
//! hole holding the true pose never reaches an outside, the object is caged in SE(2) (sound).
//! The converse holds only as w → 0 (gaps narrower than about 2ε are read as open).
//!
//! Slices are built only when the search reaches them: a cage that blocks rotation within a
//! few slices costs a few unions; a free-spinning cage costs K.

use crate::constraint::{Pose, RobotShape};
use crate::polygon::ConvexPolygon;
use crate::truth::{c_obstacle, footprint};
use geo::{
    BoundingRect, Contains, Coord, Intersects, LineString, Point, Polygon, Rect, unary_union,
};
use glam::DVec2;
use std::f64::consts::TAU;

/// The monitor's default orientation resolution: 180 slices of 2°.
pub const DEFAULT_SLICES: usize = 180;

/// Fewest slices the check accepts (the margin grows as 2ρ·sin(π/2K)).
pub const MIN_SLICES: usize = 8;

/// The erosion ε (m) that K slices imply for an object of circumradius `rho` about its
/// reference point: 2ρ·sin(w/4) with w = 2π/K.
pub fn slice_margin(rho: f64, slices: usize) -> f64 {
    2.0 * rho * (TAU / slices.max(1) as f64 / 4.0).sin()
}

/// What the SE(2) check found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Se2Verdict {
    /// The object cannot leave its cage by any rotation and translation (sound).
    pub caged: bool,
    /// Orientation slices built to decide (at most the resolution K).
    pub slices_built: usize,
}

/// The free-space over-approximation of one orientation slice.
struct Slice {
    /// Union components of the eroded C-obstacles, holes removed: "strictly inside one of
    /// these" is the test for not touching the slice's unbounded free region.
    filled: Vec<(Polygon<f64>, Rect<f64>)>,
    /// Bounded free regions: the holes of the union, as filled rings (any obstacle islands
    /// inside a hole are ignored, which only adds links: still sound).
    holes: Vec<(Polygon<f64>, Rect<f64>)>,
    /// The eroded obstacles themselves (for the start test).
    obstacles: Vec<Polygon<f64>>,
}

/// The convex polygon `p` (closed geo ring, any orientation) with every edge moved inward by
/// `by`: the intersection of its edges' inset half-planes, or `None` once nothing is left.
fn inset(p: &Polygon<f64>, by: f64) -> Option<Polygon<f64>> {
    let mut v: Vec<DVec2> = p
        .exterior()
        .coords()
        .map(|c| DVec2::new(c.x, c.y))
        .collect();
    v.pop(); // the closing repeat
    if v.len() < 3 {
        return None;
    }
    let area2: f64 = (0..v.len())
        .map(|i| v[i].perp_dot(v[(i + 1) % v.len()]))
        .sum();
    if area2 < 0.0 {
        v.reverse();
    }
    let edges: Vec<(DVec2, DVec2)> = (0..v.len())
        .map(|i| (v[i], v[(i + 1) % v.len()]))
        .filter(|(a, b)| (*b - *a).length() > 1e-12)
        .collect();
    let mut poly = v;
    let mut next = Vec::with_capacity(poly.len() + 1);
    for (a, b) in edges {
        let d = (b - a).normalize();
        // Inside: left of the edge by at least `by` (counter-clockwise order).
        let side = |x: DVec2| d.perp_dot(x - a) - by;
        next.clear();
        for i in 0..poly.len() {
            let (p0, p1) = (poly[i], poly[(i + 1) % poly.len()]);
            let (s0, s1) = (side(p0), side(p1));
            if s0 >= 0.0 {
                next.push(p0);
            }
            if (s0 >= 0.0) != (s1 >= 0.0) {
                next.push(p0 + (p1 - p0) * (s0 / (s0 - s1)));
            }
        }
        std::mem::swap(&mut poly, &mut next);
        if poly.len() < 3 {
            return None;
        }
    }
    Some(Polygon::new(
        LineString::new(poly.iter().map(|p| Coord { x: p.x, y: p.y }).collect()),
        vec![],
    ))
}

fn with_rect(p: Polygon<f64>) -> Option<(Polygon<f64>, Rect<f64>)> {
    let r = p.bounding_rect()?;
    Some((p, r))
}

fn rects_meet(a: &Rect<f64>, b: &Rect<f64>) -> bool {
    a.min().x <= b.max().x
        && b.min().x <= a.max().x
        && a.min().y <= b.max().y
        && b.min().y <= a.max().y
}

fn build_slice(
    object: &ConvexPolygon,
    theta: f64,
    footprints: &[Vec<DVec2>],
    margin: f64,
) -> Slice {
    let obstacles: Vec<Polygon<f64>> = footprints
        .iter()
        .filter_map(|f| inset(&c_obstacle(object, theta, f), margin))
        .collect();
    let union = unary_union(&obstacles);
    let mut filled = Vec::with_capacity(union.0.len());
    let mut holes = Vec::new();
    for component in union.0 {
        let (exterior, interiors) = component.into_inner();
        holes.extend(
            interiors
                .into_iter()
                .filter_map(|ring| with_rect(Polygon::new(ring, vec![]))),
        );
        filled.extend(with_rect(Polygon::new(exterior, vec![])));
    }
    Slice {
        filled,
        holes,
        obstacles,
    }
}

/// Whether free region `region` of one slice may meet the unbounded free region of `slice`:
/// yes unless one union component holds it with no boundary contact.
fn reaches_outside(region: &(Polygon<f64>, Rect<f64>), slice: &Slice) -> bool {
    !slice.filled.iter().any(|(f, fr)| {
        rects_meet(fr, &region.1)
            && f.contains(&region.0)
            && !region.0.exterior().intersects(f.exterior())
    })
}

/// Is the object at `object_pose` caged in SE(2) by robots given as world-frame footprints,
/// at a resolution of `slices` orientation slices (at least [`MIN_SLICES`])?
pub fn object_caged_se2_footprints(
    object: &ConvexPolygon,
    object_pose: Pose,
    footprints: &[Vec<DVec2>],
    slices: usize,
) -> Se2Verdict {
    let k_count = slices.max(MIN_SLICES);
    let not_caged = |built| Se2Verdict {
        caged: false,
        slices_built: built,
    };
    if footprints.len() < 2 {
        return not_caged(0);
    }
    let width = TAU / k_count as f64;
    let margin = slice_margin(object.circumradius(), k_count);
    let mut built: Vec<Option<Slice>> = (0..k_count).map(|_| None).collect();
    let mut count = 0;
    let mut slice = |k: usize, built: &mut Vec<Option<Slice>>| {
        if built[k].is_none() {
            count += 1;
            built[k] = Some(build_slice(
                object,
                object_pose.theta + k as f64 * width,
                footprints,
                margin,
            ));
        }
    };
    slice(0, &mut built);
    let q = Point::new(object_pose.position.x, object_pose.position.y);
    let first = built[0].as_ref().expect("slice 0 was just built");
    // In an eroded obstacle: the object overlaps a robot by more than ε, not a cage.
    if first.obstacles.iter().any(|o| o.contains(&q)) {
        return not_caged(1);
    }
    let Some(start) = first.holes.iter().position(|(h, _)| h.contains(&q)) else {
        return not_caged(1);
    };
    let mut seen: Vec<Vec<bool>> = vec![Vec::new(); k_count];
    seen[0] = vec![false; first.holes.len()];
    seen[0][start] = true;
    let mut stack = vec![(0usize, start)];
    while let Some((k, h)) = stack.pop() {
        for j in [(k + 1) % k_count, (k + k_count - 1) % k_count] {
            slice(j, &mut built);
            let here = &built[k].as_ref().expect("visited slices are built").holes[h];
            let there = built[j].as_ref().expect("just built");
            if reaches_outside(here, there) {
                return not_caged(count);
            }
            if seen[j].is_empty() {
                seen[j] = vec![false; there.holes.len()];
            }
            for (i, other) in there.holes.iter().enumerate() {
                if !seen[j][i] && rects_meet(&here.1, &other.1) && here.0.intersects(&other.0) {
                    seen[j][i] = true;
                    stack.push((j, i));
                }
            }
        }
    }
    Se2Verdict {
        caged: true,
        slices_built: count,
    }
}

/// [`object_caged_se2_footprints`] for robots given as (shape, pose).
pub fn object_caged_se2(
    object: &ConvexPolygon,
    object_pose: Pose,
    robots: &[(RobotShape, Pose)],
    slices: usize,
) -> Se2Verdict {
    let fps: Vec<Vec<DVec2>> = robots.iter().map(|(s, p)| footprint(s, *p)).collect();
    object_caged_se2_footprints(object, object_pose, &fps, slices)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn discs(centres: &[DVec2], r: f64) -> Vec<(RobotShape, Pose)> {
        centres
            .iter()
            .map(|c| (RobotShape::Disc { radius: r }, Pose::new(*c, 0.0)))
            .collect()
    }

    #[test]
    fn the_margin_shrinks_as_the_slices_narrow() {
        let coarse = slice_margin(0.5, 36);
        let fine = slice_margin(0.5, 360);
        assert!(fine < coarse);
        // ε ≈ ρ·w/2 for narrow slices.
        assert!((fine - 0.5 * TAU / 360.0 / 2.0).abs() < 1e-6);
    }

    #[test]
    fn inset_moves_every_edge_of_a_square_inward() {
        let sq = Polygon::new(
            LineString::from(vec![
                (0.0, 0.0),
                (1.0, 0.0),
                (1.0, 1.0),
                (0.0, 1.0),
                (0.0, 0.0),
            ]),
            vec![],
        );
        let r = inset(&sq, 0.1).unwrap().bounding_rect().unwrap();
        assert!((r.min().x - 0.1).abs() < 1e-12 && (r.max().y - 0.9).abs() < 1e-12);
        assert!(inset(&sq, 0.6).is_none());
    }

    #[test]
    fn a_disc_in_a_ring_of_discs_is_caged_in_se2() {
        // A near-round object spins freely yet cannot leave.
        let object = ConvexPolygon::regular(12, 0.2).unwrap();
        let ring: Vec<DVec2> = (0..8)
            .map(|k| DVec2::from_angle(k as f64 * TAU / 8.0) * 0.32)
            .collect();
        let v = object_caged_se2(&object, Pose::new(DVec2::ZERO, 0.0), &discs(&ring, 0.1), 90);
        assert!(v.caged);
        assert_eq!(v.slices_built, 90, "a spinning cage visits every slice");
    }

    #[test]
    fn an_object_beside_the_robots_is_not_caged() {
        let object = ConvexPolygon::regular(4, 0.2).unwrap();
        let robots = discs(&[DVec2::new(1.0, 0.0), DVec2::new(1.0, 0.5)], 0.1);
        assert!(!object_caged_se2(&object, Pose::new(DVec2::ZERO, 0.0), &robots, 36).caged);
    }
}
