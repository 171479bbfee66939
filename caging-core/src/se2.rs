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
//! few slices costs a few unions; a free-spinning cage costs K, or K/s for an object with
//! s-fold rotational symmetry about its reference point (a regular s-gon, s = 2 for a
//! rectangle): turning such an object by 2π/s gives the same C-obstacles, so free space is
//! periodic in θ and the search runs on one period, its last slice linked to its first.
//!
//! Before the slices, a certificate that holds at every orientation at once (the tube, the
//! truth-side counterpart of the agents' full-rotation closure, [`caged_under_any_rotation`]):
//! if every pair of robots consecutive about the object is closer than the object's least
//! width, their C-obstacles overlap at every orientation, a loop through the overlaps lies in
//! the obstacles at every orientation, and an object the loop winds around at its true pose
//! can never cross it. It costs O(n·l) (l footprint vertices, GJK per pair) and no union.

use crate::c_space::{c_obstacle, footprint};
use crate::constraint::{Pose, RobotShape};
use crate::difference_body::DifferenceBody;
use crate::polygon::ConvexPolygon;
use geo::{
    BoundingRect, Contains, Coord, Intersects, LineString, Point, Polygon, Rect, unary_union,
};
use glam::DVec2;
use parry2d_f64::math::Pose as PPose;
use parry2d_f64::query::{self, ClosestPoints};
use parry2d_f64::shape::ConvexPolygon as PConvex;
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

/// The object's rotational symmetry for `slices` slices: the largest s dividing both its
/// vertex count and `slices` such that turning it by 2π/s about its reference point maps its
/// vertices onto its vertices, and how far (m) the turned vertices miss at most (rounding);
/// (1, 0) when there is none. The miss is added to the slice margin, so the period's slices
/// hold the turned object's obstacles too.
pub fn rotational_symmetry(object: &ConvexPolygon, slices: usize) -> (usize, f64) {
    let v = object.vertices();
    let tolerance = 1e-9 * object.circumradius().max(1e-300);
    let miss_at = |s: usize| -> Option<f64> {
        let turn = DVec2::from_angle(TAU / s as f64);
        let mut worst = 0.0f64;
        for p in v {
            let q = turn.rotate(*p);
            let nearest = v
                .iter()
                .map(|w| (*w - q).length())
                .fold(f64::INFINITY, f64::min);
            if nearest > tolerance {
                return None;
            }
            worst = worst.max(nearest);
        }
        Some(worst)
    };
    (2..=v.len())
        .rev()
        .filter(|&s| v.len().is_multiple_of(s) && slices.is_multiple_of(s))
        .find_map(|s| miss_at(s).map(|miss| (s, miss)))
        .unwrap_or((1, 0.0))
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

/// The closest point to `p` of the segment from `a` to `b`.
fn closest_on_segment(p: DVec2, a: DVec2, b: DVec2) -> DVec2 {
    let ab = b - a;
    let len2 = ab.length_squared();
    if len2 <= 0.0 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
}

/// Whether `p` lies in the convex polygon `poly` (closed, either orientation, ≥ 3 vertices).
fn in_convex(p: DVec2, poly: &[DVec2]) -> bool {
    if poly.len() < 3 {
        return false;
    }
    let (mut pos, mut neg) = (false, false);
    for (i, a) in poly.iter().enumerate() {
        let b = poly[(i + 1) % poly.len()];
        let c = (b - *a).perp_dot(p - *a);
        pos |= c > 0.0;
        neg |= c < 0.0;
    }
    !(pos && neg)
}

/// The edges of a vertex list as segments (one degenerate segment for a single point).
fn segments(poly: &[DVec2]) -> impl Iterator<Item = (DVec2, DVec2)> + '_ {
    let n = poly.len();
    (0..n).map(move |i| (poly[i], poly[(i + 1) % n]))
}

/// The intersection point of two segments, if they cross or touch (not collinear).
fn crossing(a: (DVec2, DVec2), b: (DVec2, DVec2)) -> Option<DVec2> {
    let (r, s) = (a.1 - a.0, b.1 - b.0);
    let den = r.perp_dot(s);
    if den.abs() <= 1e-300 {
        return None;
    }
    let t = (b.0 - a.0).perp_dot(s) / den;
    let u = (b.0 - a.0).perp_dot(r) / den;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then_some(a.0 + r * t)
}

/// A footprint as parry's convex polygon, for GJK; None when parry cannot take it (fewer than
/// three vertices, or a repeated one).
fn gjk_shape(footprint: &[DVec2]) -> Option<PConvex> {
    PConvex::from_convex_polyline_unmodified(footprint.to_vec())
}

/// A closest pair of points (a in `p`, b in `q`) of two convex footprints; one common point
/// twice when they meet. Apart (the usual case), GJK on their parry shapes: linear in the
/// vertices, where the exhaustive search is quadratic (at 48-gon discs and n = 32 it was the
/// launcher's largest cost, 23 % of its CPU). GJK's points are convex combinations of vertices, so they lie in
/// the footprints, which is all the tube's proof asks of them. Meeting (or without shapes),
/// the exhaustive search finds the common point.
fn closest_points(
    p: &[DVec2],
    p_shape: Option<&PConvex>,
    q: &[DVec2],
    q_shape: Option<&PConvex>,
) -> (DVec2, DVec2) {
    if let (Some(ps), Some(qs)) = (p_shape, q_shape)
        && let Ok(ClosestPoints::WithinMargin(a, b)) =
            query::closest_points(&PPose::IDENTITY, ps, &PPose::IDENTITY, qs, f64::MAX)
    {
        return (a, b);
    }
    closest_points_exhaustive(p, q)
}

/// [`closest_points`] by testing every vertex against every edge: exact, quadratic.
fn closest_points_exhaustive(p: &[DVec2], q: &[DVec2]) -> (DVec2, DVec2) {
    let common = p
        .iter()
        .copied()
        .find(|&v| in_convex(v, q))
        .or_else(|| q.iter().copied().find(|&v| in_convex(v, p)))
        .or_else(|| segments(p).find_map(|e| segments(q).find_map(|f| crossing(e, f))));
    if let Some(c) = common {
        return (c, c);
    }
    // Disjoint convex polygons: the closest pair joins a vertex of one to an edge of the other.
    let mut best = (f64::INFINITY, DVec2::ZERO, DVec2::ZERO);
    for &v in p {
        for (a, b) in segments(q) {
            let w = closest_on_segment(v, a, b);
            let d = (v - w).length_squared();
            if d < best.0 {
                best = (d, v, w);
            }
        }
    }
    for &v in q {
        for (a, b) in segments(p) {
            let w = closest_on_segment(v, a, b);
            let d = (v - w).length_squared();
            if d < best.0 {
                best = (d, w, v);
            }
        }
    }
    (best.1, best.2)
}

/// How many times the closed polygon `points` winds counter-clockwise around `q` (which it
/// must not pass through).
fn winding_number(points: &[DVec2], q: DVec2) -> i64 {
    let total: f64 = segments(points)
        .map(|(a, b)| {
            let (u, v) = (a - q, b - q);
            u.perp_dot(v).atan2(u.dot(v))
        })
        .sum();
    (total / TAU).round() as i64
}

/// The tube certificate: caged in SE(2) at every resolution, when it holds.
///
/// Order the robots by angle about the object and take each consecutive pair's closest points
/// a ∈ A_i, b ∈ A_k. If |a − b| is below the object's least width min h_D, then a − b lies
/// inside R(φ)D at every φ (the intersection of all rotations of D is the disc of radius
/// min h_D), so the two open C-obstacles overlap at every orientation: w(φ) = a − R(φ)u(φ),
/// u(φ) interior to O ∩ (R(−φ)(a − b) + O) (its centroid is continuous in φ), lies in both.
/// The loop s_1 → w_12 → s_2 → … (s_i = centre of A_i − R(φ)·centroid(O), interior to
/// C_i(φ)) then lies in the open obstacles at every orientation and varies continuously with
/// φ. Along any motion (x(t), φ(t)) in free space the loop's winding number about x(t) cannot
/// change (x(t) never meets the loop), and it is 0 far away: an object the loop winds around
/// at its true pose is caged under any rotation. The loop at the true orientation is built
/// here (the witness from [`DifferenceBody::split`], interior to both obstacles) and its
/// winding number counted exactly. Sound; not complete (a cage whose robots stand further
/// apart than the least width is left to the slices).
pub fn caged_under_any_rotation(
    object: &ConvexPolygon,
    object_pose: Pose,
    footprints: &[Vec<DVec2>],
) -> bool {
    let n = footprints.len();
    // Fewer than three convex robots never cage a convex object.
    if n < 3 || footprints.iter().any(Vec::is_empty) {
        return false;
    }
    let body = DifferenceBody::new(object);
    let h_min = body.min_offset();
    let q = object_pose.position;
    let centres: Vec<DVec2> = footprints
        .iter()
        .map(|f| f.iter().copied().sum::<DVec2>() / f.len() as f64)
        .collect();
    let bearing = |c: DVec2| (c - q).y.atan2((c - q).x);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &k| bearing(centres[i]).total_cmp(&bearing(centres[k])));
    let rot = DVec2::from_angle(object_pose.theta);
    let centroid = rot.rotate(body.object_centroid());
    let shapes: Vec<Option<PConvex>> = footprints.iter().map(|f| gjk_shape(f)).collect();
    let mut chain = Vec::with_capacity(2 * n);
    for (idx, &i) in order.iter().enumerate() {
        let k = order[(idx + 1) % n];
        let (a, b) = closest_points(
            &footprints[i],
            shapes[i].as_ref(),
            &footprints[k],
            shapes[k].as_ref(),
        );
        let d = a - b;
        // Strictly inside the disc of radius min h_D: interior of D at every orientation.
        let overlaps_at_every_orientation = d.length() < h_min * (1.0 - 1e-9);
        if !overlaps_at_every_orientation {
            return false;
        }
        let (u, _) = body.split(DVec2::from_angle(-object_pose.theta).rotate(d));
        chain.push(centres[i] - centroid);
        chain.push(a - rot.rotate(u));
    }
    // The object must be free at its true pose (in no obstacle's interior).
    let at = Point::new(q.x, q.y);
    if footprints
        .iter()
        .any(|f| c_obstacle(object, object_pose.theta, f).contains(&at))
    {
        return false;
    }
    winding_number(&chain, q) != 0
}

/// Is the object at `object_pose` caged in SE(2) by robots given as world-frame footprints,
/// at a resolution of `slices` orientation slices (at least [`MIN_SLICES`])? The tube
/// certificate first ([`caged_under_any_rotation`], `slices_built` 0), then the slices.
pub fn object_caged_se2_footprints(
    object: &ConvexPolygon,
    object_pose: Pose,
    footprints: &[Vec<DVec2>],
    slices: usize,
) -> Se2Verdict {
    if caged_under_any_rotation(object, object_pose, footprints) {
        return Se2Verdict {
            caged: true,
            slices_built: 0,
        };
    }
    sliced_se2_footprints(object, object_pose, footprints, slices)
}

/// The orientation-slice search alone (no tube certificate): for the tests and the bench.
/// An object with rotational symmetry is searched over one period ([`rotational_symmetry`]).
pub fn sliced_se2_footprints(
    object: &ConvexPolygon,
    object_pose: Pose,
    footprints: &[Vec<DVec2>],
    slices: usize,
) -> Se2Verdict {
    let k = slices.max(MIN_SLICES);
    sliced_over_period(
        object,
        object_pose,
        footprints,
        k,
        rotational_symmetry(object, k),
    )
}

/// The slice search over one period of `symmetry` = (s, miss) ([`rotational_symmetry`]):
/// slices 0..K/s, the last linked to the first; (1, 0) searches the whole circle (for the
/// tests and the bench, to compare).
pub fn sliced_over_period(
    object: &ConvexPolygon,
    object_pose: Pose,
    footprints: &[Vec<DVec2>],
    slices: usize,
    (symmetry, miss): (usize, f64),
) -> Se2Verdict {
    let not_caged = |built| Se2Verdict {
        caged: false,
        slices_built: built,
    };
    if footprints.len() < 2 {
        return not_caged(0);
    }
    let width = TAU / slices as f64;
    let k_count = slices / symmetry.max(1);
    let margin = slice_margin(object.circumradius(), slices) + miss;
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
        let robots = discs(&ring, 0.1);
        let pose = Pose::new(DVec2::ZERO, 0.0);
        let v = object_caged_se2(&object, pose, &robots, 90);
        assert!(v.caged);
        assert_eq!(
            v.slices_built, 0,
            "neighbours closer than the width: the tube holds"
        );
        let fps: Vec<Vec<DVec2>> = robots.iter().map(|(s, p)| footprint(s, *p)).collect();
        let sliced = sliced_se2_footprints(&object, pose, &fps, 90);
        assert!(sliced.caged);
        assert_eq!(
            sliced.slices_built, 15,
            "a spinning cage visits every slice of one period (6-fold: 90 is no multiple of 12)"
        );
        let whole = sliced_over_period(&object, pose, &fps, 90, (1, 0.0));
        assert_eq!((whole.caged, whole.slices_built), (true, 90));
    }

    #[test]
    fn regular_polygons_and_rectangles_have_their_symmetry_and_a_kite_has_none() {
        let regular = |n| ConvexPolygon::regular(n, 0.3).unwrap();
        assert_eq!(rotational_symmetry(&regular(6), 180).0, 6);
        assert_eq!(rotational_symmetry(&regular(3), 180).0, 3);
        assert_eq!(
            rotational_symmetry(&regular(8), 180).0,
            4,
            "180 is no multiple of 8"
        );
        assert_eq!(rotational_symmetry(&regular(7), 180).0, 1);
        let rod = ConvexPolygon::rectangle(1.0, 0.12).unwrap();
        let (s, miss) = rotational_symmetry(&rod, 180);
        assert_eq!(s, 2);
        assert!(miss < 1e-12);
        let kite = ConvexPolygon::new(vec![
            DVec2::new(0.3, 0.0),
            DVec2::new(0.0, 0.2),
            DVec2::new(-0.1, 0.0),
            DVec2::new(0.0, -0.2),
        ])
        .unwrap();
        assert_eq!(rotational_symmetry(&kite, 180), (1, 0.0));
        // Off-centre, a square turns about a point that is not its centre: no symmetry.
        let shifted = ConvexPolygon::new(
            regular(4)
                .vertices()
                .iter()
                .map(|v| *v + DVec2::new(0.05, 0.0))
                .collect(),
        )
        .unwrap();
        assert_eq!(rotational_symmetry(&shifted, 180).0, 1);
    }

    #[test]
    fn one_period_of_a_symmetric_object_decides_as_the_whole_circle_does() {
        // Rings with one disc pulled in or out by turns: spinning cages, blocked ones, escapes.
        let objects = [
            ConvexPolygon::regular(6, 0.25).unwrap(),
            ConvexPolygon::regular(3, 0.3).unwrap(),
            ConvexPolygon::rectangle(0.5, 0.2).unwrap(),
        ];
        let mut verdicts = [0usize; 2];
        for object in &objects {
            for (step, radius) in [0.33, 0.36, 0.4, 0.45].iter().enumerate() {
                for n in [5usize, 7] {
                    let ring: Vec<DVec2> = (0..n)
                        .map(|k| {
                            let pull = if k == 0 { 0.04 * step as f64 } else { 0.0 };
                            DVec2::from_angle(k as f64 * TAU / n as f64 + 0.2) * (radius + pull)
                        })
                        .collect();
                    let fps: Vec<Vec<DVec2>> = discs(&ring, 0.1)
                        .iter()
                        .map(|(s, p)| footprint(s, *p))
                        .collect();
                    let pose = Pose::new(DVec2::new(0.01, -0.02), 0.4);
                    let period = sliced_se2_footprints(object, pose, &fps, 36);
                    let whole = sliced_over_period(object, pose, &fps, 36, (1, 0.0));
                    assert_eq!(period.caged, whole.caged, "{object:?} r={radius} n={n}");
                    assert!(period.slices_built <= whole.slices_built);
                    verdicts[usize::from(whole.caged)] += 1;
                }
            }
        }
        assert!(
            verdicts[0] > 0 && verdicts[1] > 0,
            "both verdicts occur: {verdicts:?}"
        );
    }

    #[test]
    fn a_ring_with_one_gap_wider_than_the_object_is_not_a_tube() {
        // Seven of the eight discs: the missing one leaves a gap the thin object fits through.
        let object = ConvexPolygon::rectangle(0.3, 0.06).unwrap();
        let ring: Vec<DVec2> = (1..8)
            .map(|k| DVec2::from_angle(k as f64 * TAU / 8.0) * 0.3)
            .collect();
        let fps: Vec<Vec<DVec2>> = discs(&ring, 0.1)
            .iter()
            .map(|(s, p)| footprint(s, *p))
            .collect();
        assert!(!caged_under_any_rotation(
            &object,
            Pose::new(DVec2::ZERO, 0.0),
            &fps
        ));
    }

    /// [`closest_points`] as the tube calls it, with the footprints' GJK shapes.
    fn pair(p: &[DVec2], q: &[DVec2]) -> (DVec2, DVec2) {
        closest_points(p, gjk_shape(p).as_ref(), q, gjk_shape(q).as_ref())
    }

    #[test]
    fn closest_points_of_two_squares_and_of_overlapping_ones() {
        let square = |c: DVec2| -> Vec<DVec2> {
            [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
                .iter()
                .map(|&(x, y)| c + DVec2::new(x, y))
                .collect()
        };
        let (a, b) = pair(&square(DVec2::ZERO), &square(DVec2::new(2.0, 0.2)));
        assert!(((a - b).length() - 1.0).abs() < 1e-12, "{a} {b}");
        let (a, b) = pair(&square(DVec2::ZERO), &square(DVec2::new(0.7, 0.7)));
        assert_eq!(a, b);
        assert!(in_convex(a, &square(DVec2::ZERO)) && in_convex(a, &square(DVec2::new(0.7, 0.7))));
        // A point footprint against a square: no GJK shape, the exhaustive search.
        let (a, b) = pair(&[DVec2::new(0.0, 2.0)], &square(DVec2::ZERO));
        assert!((a - b - DVec2::new(0.0, 1.5)).length() < 1e-12);
    }

    proptest::proptest! {
        /// GJK's pair of two apart footprints (48-gon discs, rectangles at any heading) is as
        /// close as the exhaustive search's, and each point lies in its footprint.
        #[test]
        fn gjk_closest_points_agree_with_the_exhaustive_search(
            (x, y) in (-0.5f64..0.5, -0.5f64..0.5),
            (r1, r2) in (0.02f64..0.3, 0.02f64..0.3),
            (theta1, theta2) in (-3.2f64..3.2, -3.2f64..3.2),
            rect in proptest::bool::ANY,
        ) {
            let shape = |r: f64| if rect {
                RobotShape::Polygon(ConvexPolygon::rectangle(2.0 * r, r).unwrap())
            } else {
                RobotShape::Disc { radius: r }
            };
            let p = footprint(&shape(r1), Pose::new(DVec2::ZERO, theta1));
            let q = footprint(&shape(r2), Pose::new(DVec2::new(x, y), theta2));
            let (a, b) = pair(&p, &q);
            let (ea, eb) = closest_points_exhaustive(&p, &q);
            proptest::prop_assert!(
                ((a - b).length() - (ea - eb).length()).abs() < 1e-9,
                "GJK {} against exhaustive {}", (a - b).length(), (ea - eb).length()
            );
            // In the footprint up to rounding: at most 1e-12 outside any edge.
            let inside = |v: DVec2, poly: &[DVec2]| segments(poly).all(|(s, t)| {
                (t - s).normalize().perp_dot(v - s) >= -1e-12
            });
            proptest::prop_assert!(inside(a, &p) && inside(b, &q), "{a} {b}");
        }
    }

    #[test]
    fn the_winding_number_counts_turns_about_the_point() {
        let ring: Vec<DVec2> = (0..6).map(|k| DVec2::from_angle(k as f64)).collect();
        assert_eq!(winding_number(&ring, DVec2::ZERO), 1);
        let mut back = ring.clone();
        back.reverse();
        assert_eq!(winding_number(&back, DVec2::ZERO), -1);
        assert_eq!(winding_number(&ring, DVec2::new(3.0, 0.0)), 0);
    }

    #[test]
    fn an_object_beside_the_robots_is_not_caged() {
        let object = ConvexPolygon::regular(4, 0.2).unwrap();
        let robots = discs(&[DVec2::new(1.0, 0.0), DVec2::new(1.0, 0.5)], 0.1);
        assert!(!object_caged_se2(&object, Pose::new(DVec2::ZERO, 0.0), &robots, 36).caged);
    }
}
