//! The difference body D = O ⊕ (−O) (docs/architecture.md section 4), stored as half-planes
//! n_j·d ≤ h_j in the object's body frame, optionally inflated by a disc B_2r for disc robots
//! of radius r.
//!
//! Two point robots' C-obstacles (the paper, eq. 1) overlap exactly when their difference
//! p_i − p_k lies in D(θ): its half-planes are the paper's pair constraints g_j (section 3.2),
//! the 2m sides of I_i, and the gradients of g_j with respect to p_i and p_k are opposite
//! (eq. 7).

use crate::polygon::ConvexPolygon;
use glam::DVec2;
use std::f64::consts::{PI, TAU};

/// Normals closer than this (radians) are one edge of D: parallel object edges merge.
const MERGE_ANGLE: f64 = 1e-9;

/// One side of D: `normal·d ≤ offset`, `normal` unit in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    /// Outward unit normal n_j, body frame.
    pub normal: DVec2,
    /// h_j: the object's width across `normal`.
    pub offset: f64,
    /// Body-frame angle of `normal`, in [-π, π).
    pub angle: f64,
    /// Index of the half-plane with normal −n_j (D is centrally symmetric).
    pub twin: usize,
}

/// Signed distance of a body-frame point to D with its gradient and nearest half-plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignedDistance {
    /// Signed distance (m), negative inside D.
    pub value: f64,
    /// Unit gradient of the distance with respect to the point.
    pub gradient: DVec2,
    /// Index of the nearest half-plane.
    pub index: usize,
}

/// D = O ⊕ (−O) with the data to split any d ∈ D into d = a − b, a, b ∈ O (the witness).
#[derive(Debug, Clone, PartialEq)]
pub struct DifferenceBody {
    halfplanes: Vec<HalfPlane>,
    /// vertices[k] lies between half-planes k and k+1.
    vertices: Vec<DVec2>,
    /// (A_k, B_k): object vertices with vertices[k] = A_k − B_k.
    splits: Vec<(DVec2, DVec2)>,
    object_centroid: DVec2,
    robot_radius: f64,
}

/// Wraps an angle into [-π, π).
pub(crate) fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w >= PI { w - TAU } else { w }
}

impl DifferenceBody {
    /// D = O ⊕ (−O) of `object`, with parallel edges merged (D has at most 2m sides).
    pub fn new(object: &ConvexPolygon) -> Self {
        let v = object.vertices();
        let n = v.len();
        let mut normals: Vec<f64> = Vec::with_capacity(2 * n);
        for i in 0..n {
            let e = v[(i + 1) % n] - v[i];
            // Outward normal of a CCW edge.
            let nrm = DVec2::new(e.y, -e.x);
            let a = nrm.y.atan2(nrm.x);
            normals.push(wrap_angle(a));
            normals.push(wrap_angle(a + PI));
        }
        normals.sort_by(f64::total_cmp);
        let mut angles: Vec<f64> = Vec::with_capacity(normals.len());
        for a in normals {
            match angles.last() {
                Some(&last) if a - last < MERGE_ANGLE => {}
                _ => angles.push(a),
            }
        }
        if angles.len() > 1 && angles[0] + TAU - angles[angles.len() - 1] < MERGE_ANGLE {
            angles.pop();
        }
        let count = angles.len();
        debug_assert!(
            count.is_multiple_of(2),
            "difference body must be centrally symmetric"
        );
        let halfplanes: Vec<HalfPlane> = angles
            .iter()
            .enumerate()
            .map(|(j, &angle)| {
                let normal = DVec2::from_angle(angle);
                HalfPlane {
                    normal,
                    offset: object.support(normal) + object.support(-normal),
                    angle,
                    // Sorted by angle and symmetric: the opposite normal is half a turn away.
                    twin: (j + count / 2) % count,
                }
            })
            .collect();
        let argmax = |u: DVec2| {
            v.iter()
                .copied()
                .max_by(|a, b| a.dot(u).total_cmp(&b.dot(u)))
                .unwrap_or(DVec2::ZERO)
        };
        let mut vertices = Vec::with_capacity(count);
        let mut splits = Vec::with_capacity(count);
        for k in 0..count {
            let u = (halfplanes[k].normal + halfplanes[(k + 1) % count].normal).normalize();
            // Strictly between two consecutive normals the supports of O are single vertices.
            let (a, b) = (argmax(u), argmax(-u));
            vertices.push(a - b);
            splits.push((a, b));
        }
        Self {
            halfplanes,
            vertices,
            splits,
            object_centroid: object.centroid(),
            robot_radius: 0.0,
        }
    }

    /// D ⊕ B_2r: the exact pair test for two disc robots of radius `r`.
    pub fn with_robot_radius(mut self, r: f64) -> Self {
        self.robot_radius = r.max(0.0);
        self
    }

    /// The disc robots' radius r D is inflated by (0 for point and polygonal robots).
    pub fn robot_radius(&self) -> f64 {
        self.robot_radius
    }

    /// The sides n_j·d ≤ h_j of D, by increasing normal angle.
    pub fn halfplanes(&self) -> &[HalfPlane] {
        &self.halfplanes
    }

    /// Vertices of D (uninflated), CCW, in the body frame.
    pub fn vertices(&self) -> &[DVec2] {
        &self.vertices
    }

    /// The object's centroid in its body frame.
    pub fn object_centroid(&self) -> DVec2 {
        self.object_centroid
    }

    /// n_j(θ) = R(θ) n_j.
    pub fn rotated_normal(&self, j: usize, theta: f64) -> DVec2 {
        DVec2::from_angle(theta).rotate(self.halfplanes[j].normal)
    }

    /// Smallest h_j: the object's minimum width (inradius of D).
    pub fn min_offset(&self) -> f64 {
        self.halfplanes
            .iter()
            .map(|h| h.offset)
            .fold(f64::INFINITY, f64::min)
    }

    /// max_j (n_j·x − h_j) and its argmax, body frame (eq. of the pair constraints g_j).
    pub fn max_g(&self, x: DVec2) -> (f64, usize) {
        let mut best = (f64::NEG_INFINITY, 0);
        for (j, h) in self.halfplanes.iter().enumerate() {
            let g = h.normal.dot(x) - h.offset;
            if g > best.0 {
                best = (g, j);
            }
        }
        best
    }

    /// Support function h_D(u) for a unit body-frame direction.
    pub fn support(&self, u: DVec2) -> f64 {
        self.vertices
            .iter()
            .map(|v| v.dot(u))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Signed distance of body-frame `x` to D (uninflated); negative inside.
    pub fn signed_distance(&self, x: DVec2) -> SignedDistance {
        let (g, j) = self.max_g(x);
        if g <= 0.0 {
            // Inside a convex polygon the distance to the boundary is −max_j g_j.
            return SignedDistance {
                value: g,
                gradient: self.halfplanes[j].normal,
                index: j,
            };
        }
        let (c, j) = self.closest_boundary_point(x);
        let e = x - c;
        let len = e.length();
        let gradient = if len > 1e-15 {
            e / len
        } else {
            self.halfplanes[j].normal
        };
        SignedDistance {
            value: len,
            gradient,
            index: j,
        }
    }

    /// Nearest point of ∂D to `x` and the index of the edge it lies on.
    pub fn closest_boundary_point(&self, x: DVec2) -> (DVec2, usize) {
        let count = self.vertices.len();
        let mut best = (f64::INFINITY, DVec2::ZERO, 0);
        for j in 0..count {
            // Edge j runs from vertex j−1 to vertex j.
            let a = self.vertices[(j + count - 1) % count];
            let b = self.vertices[j];
            let ab = b - a;
            let s = ((x - a).dot(ab) / ab.length_squared().max(1e-300)).clamp(0.0, 1.0);
            let p = a + ab * s;
            let d2 = (x - p).length_squared();
            if d2 < best.0 {
                best = (d2, p, j);
            }
        }
        (best.1, best.2)
    }

    /// Nearest point of D (uninflated) to `x`: `x` itself when inside.
    pub fn project(&self, x: DVec2) -> DVec2 {
        if self.max_g(x).0 <= 0.0 {
            x
        } else {
            self.closest_boundary_point(x).0
        }
    }

    /// Splits body-frame `x ∈ D` into (a, b) with a, b ∈ O and a − b = x. With t the gauge of
    /// x, a = t·a* + (1−t)·c where a* − b* is the boundary point x/t and c the centroid, so both
    /// points are interior to O whenever x is interior to D (needed for the witness chain).
    pub fn split(&self, x: DVec2) -> (DVec2, DVec2) {
        let c = self.object_centroid;
        let mut t = 0.0;
        let mut jstar = 0;
        for (j, h) in self.halfplanes.iter().enumerate() {
            let s = h.normal.dot(x) / h.offset;
            if s > t {
                t = s;
                jstar = j;
            }
        }
        if t <= 1e-15 {
            return (c, c);
        }
        let count = self.vertices.len();
        let k0 = (jstar + count - 1) % count;
        let (v0, v1) = (self.vertices[k0], self.vertices[jstar]);
        let dstar = x / t;
        let e = v1 - v0;
        let s = ((dstar - v0).dot(e) / e.length_squared().max(1e-300)).clamp(0.0, 1.0);
        let (a0, b0) = self.splits[k0];
        let (a1, b1) = self.splits[jstar];
        let astar = a0 + (a1 - a0) * s;
        let bstar = b0 + (b1 - b0) * s;
        let t = t.min(1.0);
        (astar * t + c * (1.0 - t), bstar * t + c * (1.0 - t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_counts() {
        let rect = ConvexPolygon::rectangle(2.0, 1.0).unwrap();
        let d = DifferenceBody::new(&rect);
        assert_eq!(d.halfplanes().len(), 4);
        let tri = ConvexPolygon::regular(3, 1.0).unwrap();
        assert_eq!(DifferenceBody::new(&tri).halfplanes().len(), 6);
        let hex = ConvexPolygon::regular(6, 1.0).unwrap();
        assert_eq!(DifferenceBody::new(&hex).halfplanes().len(), 6);
        for (j, h) in d.halfplanes().iter().enumerate() {
            let t = d.halfplanes()[h.twin];
            assert!((t.normal + h.normal).length() < 1e-12, "twin of {j}");
            assert!((t.offset - h.offset).abs() < 1e-12);
        }
        let mut offs: Vec<f64> = d.halfplanes().iter().map(|h| h.offset).collect();
        offs.sort_by(f64::total_cmp);
        assert!((offs[0] - 1.0).abs() < 1e-12 && (offs[3] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn split_reconstructs() {
        let tri = ConvexPolygon::new(vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(0.3, 1.0),
        ])
        .unwrap();
        let d = DifferenceBody::new(&tri);
        for k in 0..200 {
            let x = DVec2::from_angle(k as f64 * 0.1) * (k as f64 * 0.013);
            if d.max_g(x).0 > 0.0 {
                continue;
            }
            let (a, b) = d.split(x);
            assert!((a - b - x).length() < 1e-9);
            assert!(tri.contains(a) && tri.contains(b));
        }
    }
}
