//! Pair constraints g_j(p_i, p_k) = n_j(θ)·(p_i − p_k) − h_j (the paper, section 3.2: the
//! inequalities that delimit I_i), their rotation-robust form (the paper's J_i, section 3.3)
//! and the pair test for point, disc and polygonal robots (section 3.4, Proposition 3). Their
//! gradients satisfy ∂g_j/∂p_k = −∂g_j/∂p_i (the paper, eq. 7), which the controller's
//! Proposition 4 rests on. See docs/architecture.md section 4.

use crate::difference_body::{DifferenceBody, wrap_angle};
use crate::polygon::{ConvexPolygon, PolygonError};
use glam::DVec2;
use parry2d_f64::math::Pose as PPose;
use parry2d_f64::query::{self, ClosestPoints};
use parry2d_f64::shape::ConvexPolygon as PConvex;
use std::f64::consts::PI;

/// A planar pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// Position of the body's reference point, world frame (m).
    pub position: DVec2,
    /// Heading (rad).
    pub theta: f64,
}

impl Pose {
    /// A pose from its position and heading.
    pub const fn new(position: DVec2, theta: f64) -> Self {
        Self { position, theta }
    }
}

/// The estimated object pose and the half-width Δ of its orientation interval.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ObjectEstimate {
    /// Estimated position of the object's reference point q (m).
    pub position: DVec2,
    /// Estimated orientation θ̂ (rad).
    pub theta: f64,
    /// Δ ≥ 0: the true orientation lies in [θ̂ − Δ, θ̂ + Δ].
    pub delta: f64,
}

/// Which part of the constraint set is active.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum ActiveKind {
    /// A straight side g_j of D(φ).
    #[default]
    Edge,
    /// A circular arc of J (Fig. 6): the rotation that aligns n_j with d.
    Arc,
    /// A rounded corner of D ⊕ B_2r (disc robots).
    Corner,
}

/// The active (largest) constraint G = max_j g_j for one neighbour.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ActiveConstraint {
    /// G: ≤ 0 means the two C-obstacles overlap, more negative = deeper.
    pub value: f64,
    /// ∂G/∂p_i, unit; ∂G/∂p_k = −gradient (eq. 7).
    pub gradient: DVec2,
    /// Index of the active half-plane of D (nearest one for arcs and corners).
    pub index: usize,
    /// Which part of the constraint set is active.
    pub kind: ActiveKind,
}

/// Robot footprint. Polygons are in the robot's body frame and must contain its origin.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotShape {
    /// A point robot (the paper's starting case, section 3.2).
    Point,
    /// A disc of `radius` (m) about the reference point: D is inflated by 2·radius.
    Disc {
        /// Radius (m), finite and non-negative.
        radius: f64,
    },
    /// A convex polygon in the body frame, tested through virtual points (Proposition 3).
    Polygon(ConvexPolygon),
}

impl RobotShape {
    /// The radius of the largest disc about the reference point inside the footprint (0 for
    /// a point): how deep the footprint surely reaches at every heading.
    pub fn inradius(&self) -> f64 {
        match self {
            RobotShape::Point => 0.0,
            RobotShape::Disc { radius } => *radius,
            RobotShape::Polygon(p) => p.inradius_about(DVec2::ZERO),
        }
    }
}

/// Why [`CageGeometry::new`] refuses an object and robot shape.
#[derive(Debug, thiserror::Error, PartialEq, Clone)]
pub enum ShapeError {
    /// A disc radius that is negative, NaN or infinite.
    #[error("disc robot radius must be finite and non-negative, got {radius}")]
    BadRadius {
        /// The radius given (m).
        radius: f64,
    },
    #[error(
        "polygonal robot footprint must contain the robot's reference point (origin), \
         nearest vertex is {nearest:?}"
    )]
    /// A polygonal footprint that does not contain the robot's reference point: poses
    /// would not place the footprint over the robot.
    OriginOutsideFootprint {
        /// The footprint's vertex nearest to the origin (m, body frame).
        nearest: DVec2,
    },
    /// parry (the collision library) could not build its convex shape from the vertices.
    #[error("parry rejected the polygon with {vertices} vertices")]
    Parry {
        /// How many vertices the polygon has.
        vertices: usize,
    },
    /// The vertex list is not a valid convex polygon.
    #[error(transparent)]
    Polygon(#[from] PolygonError),
}

impl DifferenceBody {
    /// g_j at orientation θ for d = p_i − p_k.
    pub fn g(&self, j: usize, d: DVec2, theta: f64) -> f64 {
        self.rotated_normal(j, theta).dot(d) - self.halfplanes()[j].offset
    }

    /// G(d) at a known orientation θ. Without inflation this is max_j g_j; with a robot radius
    /// r it is the signed distance to D ⊕ B_2r, whose zero set is exact at the corners too.
    pub fn overlap(&self, d: DVec2, theta: f64) -> ActiveConstraint {
        let rot = DVec2::from_angle(theta);
        let x = DVec2::from_angle(-theta).rotate(d);
        if self.robot_radius() == 0.0 {
            let (value, index) = self.max_g(x);
            return ActiveConstraint {
                value,
                gradient: rot.rotate(self.halfplanes()[index].normal),
                index,
                kind: ActiveKind::Edge,
            };
        }
        let sd = self.signed_distance(x);
        let corner =
            sd.value > 0.0 && (sd.gradient - self.halfplanes()[sd.index].normal).length() > 1e-9;
        ActiveConstraint {
            value: sd.value - 2.0 * self.robot_radius(),
            gradient: rot.rotate(sd.gradient),
            index: sd.index,
            kind: if corner {
                ActiveKind::Corner
            } else {
                ActiveKind::Edge
            },
        }
    }

    /// The paper's J: G maximised over every orientation φ ∈ [θ̂ − Δ, θ̂ + Δ], exactly.
    /// Per side j: max_φ n_j(φ)·d = |d| when the interval contains the φ aligning n_j with d
    /// (an arc of Fig. 6, gradient d/|d|), else the larger endpoint value (gradient n_j(φ*)).
    pub fn robust_overlap(&self, d: DVec2, theta_hat: f64, delta: f64) -> ActiveConstraint {
        let delta = delta.max(0.0);
        if delta == 0.0 {
            return self.overlap(d, theta_hat);
        }
        if self.robot_radius() > 0.0 {
            return self.robust_inflated(d, theta_hat, delta);
        }
        let len = d.length();
        let full = delta >= PI;
        let (lo, hi) = (theta_hat - delta, theta_hat + delta);
        // Body-frame images of d at the two endpoint orientations.
        let x_lo = DVec2::from_angle(-lo).rotate(d);
        let x_hi = DVec2::from_angle(-hi).rotate(d);
        let psi = d.y.atan2(d.x);
        let mut best = ActiveConstraint {
            value: f64::NEG_INFINITY,
            ..Default::default()
        };
        for (j, h) in self.halfplanes().iter().enumerate() {
            let aligned = full || wrap_angle(psi - h.angle - theta_hat).abs() <= delta;
            let cand = if len == 0.0 {
                // All orientations give the same value; any normal is a valid subgradient.
                ActiveConstraint {
                    value: -h.offset,
                    gradient: self.rotated_normal(j, theta_hat),
                    index: j,
                    kind: ActiveKind::Edge,
                }
            } else if aligned {
                ActiveConstraint {
                    value: len - h.offset,
                    gradient: d / len,
                    index: j,
                    kind: ActiveKind::Arc,
                }
            } else {
                let (g_lo, g_hi) = (h.normal.dot(x_lo), h.normal.dot(x_hi));
                let phi = if g_lo >= g_hi { lo } else { hi };
                ActiveConstraint {
                    value: g_lo.max(g_hi) - h.offset,
                    gradient: self.rotated_normal(j, phi),
                    index: j,
                    kind: ActiveKind::Edge,
                }
            };
            if cand.value > best.value {
                best = cand;
            }
        }
        best
    }

    /// max over φ of sdist(R(−φ)d, D) − 2r. Writing sdist(x) = max_|u|=1 (u·x − h_D(u)) and
    /// swapping the maxima gives: the arc term |d| − min h_D over the directions that some φ
    /// aligns with d, or the signed distance at one of the two endpoint orientations.
    fn robust_inflated(&self, d: DVec2, theta_hat: f64, delta: f64) -> ActiveConstraint {
        let r2 = 2.0 * self.robot_radius();
        let a = self.overlap(d, theta_hat - delta);
        let b = self.overlap(d, theta_hat + delta);
        let mut best = if a.value >= b.value { a } else { b };
        let len = d.length();
        if len == 0.0 {
            return best;
        }
        let psi = d.y.atan2(d.x);
        // Body-frame directions u = R(−φ)·d/|d| for φ in the interval: centred on psi − θ̂.
        let centre = psi - theta_hat;
        let (min_h, index) = if delta >= PI {
            let (mut m, mut k) = (f64::INFINITY, 0);
            for (j, h) in self.halfplanes().iter().enumerate() {
                if h.offset < m {
                    m = h.offset;
                    k = j;
                }
            }
            (m, k)
        } else {
            // h_D is concave between consecutive normals, so its minimum over an interval of
            // directions is at an interval end or at a normal inside it.
            let e1 = self.support(DVec2::from_angle(centre - delta));
            let e2 = self.support(DVec2::from_angle(centre + delta));
            let (mut m, mut k) = (e1.min(e2), usize::MAX);
            for (j, h) in self.halfplanes().iter().enumerate() {
                if wrap_angle(h.angle - centre).abs() <= delta && h.offset < m {
                    m = h.offset;
                    k = j;
                }
            }
            (m, if k == usize::MAX { best.index } else { k })
        };
        let arc = len - min_h - r2;
        if arc > best.value {
            best = ActiveConstraint {
                value: arc,
                gradient: d / len,
                index,
                kind: ActiveKind::Arc,
            };
        }
        best
    }
}

/// Everything about the object and the robot shape that is fixed for a run, precomputed so the
/// per-step tests do not allocate.
#[derive(Debug, Clone)]
pub struct CageGeometry {
    object: ConvexPolygon,
    body: DifferenceBody,
    shape: RobotShape,
    footprint: Option<PConvex>,
    object_shape: PConvex,
    /// Object edges as (outward unit normal, offset) in its body frame, for clearance tests.
    object_halfplanes: Vec<(DVec2, f64)>,
    /// The object's inradius about its centroid plus the footprint's about its reference
    /// point: an object whose centroid is closer than this to a robot overlaps it, at every
    /// orientation of either (see `link`).
    overlap_radius: f64,
}

/// Result of one pair test between a robot and a ring neighbour.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PairTest {
    /// The active constraint G of the pair (robust to the orientation interval).
    pub constraint: ActiveConstraint,
    /// The (virtual, Proposition 3) point of the robot itself.
    pub own_point: DVec2,
    /// The (virtual) point of the neighbour.
    pub other_point: DVec2,
}

fn to_parry(poly: &ConvexPolygon) -> Result<PConvex, ShapeError> {
    PConvex::from_convex_polyline_unmodified(poly.vertices().to_vec()).ok_or(ShapeError::Parry {
        vertices: poly.vertices().len(),
    })
}

impl CageGeometry {
    /// Precomputes D, the footprint and the object's edges for `object` and robots of
    /// `shape`; refuses shapes the tests cannot use.
    pub fn new(object: &ConvexPolygon, shape: RobotShape) -> Result<Self, ShapeError> {
        let mut body = DifferenceBody::new(object);
        let mut footprint = None;
        match &shape {
            RobotShape::Point => {}
            RobotShape::Disc { radius } => {
                if !(radius.is_finite() && *radius >= 0.0) {
                    return Err(ShapeError::BadRadius { radius: *radius });
                }
                body = body.with_robot_radius(*radius);
            }
            RobotShape::Polygon(p) => {
                if !p.contains(DVec2::ZERO) {
                    let nearest = p
                        .vertices()
                        .iter()
                        .copied()
                        .min_by(|a, b| a.length().total_cmp(&b.length()))
                        .unwrap_or(DVec2::ZERO);
                    return Err(ShapeError::OriginOutsideFootprint { nearest });
                }
                footprint = Some(to_parry(p)?);
            }
        }
        let v = object.vertices();
        let n = v.len();
        let object_halfplanes = (0..n)
            .map(|i| {
                let e = v[(i + 1) % n] - v[i];
                let nrm = DVec2::new(e.y, -e.x).normalize();
                (nrm, nrm.dot(v[i]))
            })
            .collect();
        let overlap_radius = object.inradius_about(object.centroid()) + shape.inradius();
        Ok(Self {
            overlap_radius,
            object: object.clone(),
            body,
            shape,
            footprint,
            object_shape: to_parry(object)?,
            object_halfplanes,
        })
    }

    /// The object O in its body frame.
    pub fn object(&self) -> &ConvexPolygon {
        &self.object
    }
    /// The difference body D = O ⊕ (−O), inflated by 2r for disc robots.
    pub fn body(&self) -> &DifferenceBody {
        &self.body
    }
    /// The robots' footprint.
    pub fn shape(&self) -> &RobotShape {
        &self.shape
    }

    /// Radius of a disc bounding the robot footprint about its reference point.
    pub fn robot_bounding_radius(&self) -> f64 {
        match &self.shape {
            RobotShape::Point => 0.0,
            RobotShape::Disc { radius } => *radius,
            RobotShape::Polygon(p) => p.circumradius(),
        }
    }

    /// Virtual points for the pair (Proposition 3): the closest pair of points between the two
    /// footprints; a common point when they intersect (d = 0).
    pub fn virtual_points(&self, own: Pose, other: Pose) -> (DVec2, DVec2) {
        let Some(fp) = &self.footprint else {
            return (own.position, other.position);
        };
        let p1 = PPose::new(own.position, own.theta);
        let p2 = PPose::new(other.position, other.theta);
        match query::closest_points(&p1, fp, &p2, fp, f64::MAX) {
            Ok(ClosestPoints::WithinMargin(a, b)) => (a, b),
            _ => {
                // Intersecting: the midpoint of the deepest points lies in both convex
                // footprints, so it is a valid common point.
                let c = query::contact(&p1, fp, &p2, fp, 0.0).ok().flatten();
                let m = c.map_or((own.position + other.position) * 0.5, |c| {
                    (c.point1 + c.point2) * 0.5
                });
                (m, m)
            }
        }
    }

    /// Whether the robots are polygons (their C-obstacles turn with them), not points or discs.
    pub fn is_polygonal(&self) -> bool {
        self.footprint.is_some()
    }

    /// The pair test of robot `own` against neighbour `other` under the orientation interval.
    pub fn pair(&self, own: Pose, other: Pose, object: &ObjectEstimate) -> PairTest {
        let (a, b) = self.virtual_points(own, other);
        PairTest {
            constraint: self.body.robust_overlap(a - b, object.theta, object.delta),
            own_point: a,
            other_point: b,
        }
    }

    /// A point of the overlap of the two C-obstacles, a function of the ordered pair
    /// (left point, right point), so both robots of a pair compute the same point.
    pub fn witness(&self, left_point: DVec2, right_point: DVec2, theta: f64) -> DVec2 {
        let rot = DVec2::from_angle(theta);
        let x = DVec2::from_angle(-theta).rotate(left_point - right_point);
        // Disc robots: the part of x outside D is bridged by the two discs, half each.
        let xd = self.body.project(x);
        let e = x - xd;
        let (a, _) = self.body.split(xd);
        left_point - rot.rotate(a + e * 0.5)
    }

    /// The chain's link between ring neighbours `left` and `right`: a point of both their
    /// C-obstacles, a function of the ordered pair (`points` their pair test's points, left
    /// first), so both robots compute the same one. It is the pair's `witness` moved towards
    /// the midpoint m of the two chain points by at most the depth at which m lies in both
    /// C-obstacles: the object with its centroid at distance h from two robots overlaps both,
    /// at every orientation of the three, while h < `overlap_radius`, with depth
    /// `overlap_radius` − h. Witness and m then both lie in the convex overlap, and so does
    /// every point between them. The witness alone comes from the footprints' nearest points
    /// (Proposition 3), up to a footprint's radius round from the robots' bearings; in a big
    /// team, where neighbours stand a few footprints apart in bearing, that reverses winding
    /// steps which m, angularly between the two chain points, keeps forward. The move is the
    /// projection of m − witness onto the disc of radius depth, which is 1-Lipschitz, so a
    /// pose error of e moves the link by O(e), as it moves the witness.
    pub fn link(&self, left: Pose, right: Pose, points: (DVec2, DVec2), theta: f64) -> DVec2 {
        let witness = self.witness(points.0, points.1, theta);
        let depth = self.overlap_radius - 0.5 * (left.position - right.position).length();
        if depth <= 0.0 {
            return witness;
        }
        let midpoint = 0.5 * (self.chain_point(left, theta) + self.chain_point(right, theta));
        let to_midpoint = midpoint - witness;
        let distance = to_midpoint.length();
        if distance <= depth {
            midpoint
        } else {
            witness + to_midpoint * (depth / distance)
        }
    }

    /// A point of the robot's own C-obstacle: p − R(θ)·centroid(O), interior to C_obj,i
    /// even when the object's reference point is not inside O.
    pub fn chain_point(&self, own: Pose, theta: f64) -> DVec2 {
        own.position - DVec2::from_angle(theta).rotate(self.body.object_centroid())
    }

    /// Signed clearance (as `object_clearance`) and the outward unit normal of the object at
    /// the robot: the direction in which moving the robot increases the clearance.
    pub fn object_contact(&self, own: Pose, object: &ObjectEstimate) -> (f64, DVec2) {
        let rot = DVec2::from_angle(object.theta);
        let x = DVec2::from_angle(-object.theta).rotate(own.position - object.position);
        if let Some(fp) = &self.footprint {
            let p1 = PPose::new(own.position, own.theta);
            let p2 = PPose::new(object.position, object.theta);
            return query::contact(&p1, fp, &p2, &self.object_shape, f64::MAX)
                .ok()
                .flatten()
                .map_or((f64::INFINITY, DVec2::ZERO), |c| (c.dist, -c.normal1));
        }
        let r = match &self.shape {
            RobotShape::Disc { radius } => *radius,
            _ => 0.0,
        };
        let (mut g, mut nrm) = (f64::NEG_INFINITY, DVec2::X);
        for &(n, h) in &self.object_halfplanes {
            let v = n.dot(x) - h;
            if v > g {
                g = v;
                nrm = n;
            }
        }
        if g <= 0.0 {
            return (g - r, rot.rotate(nrm));
        }
        let v = self.object.vertices();
        let k = v.len();
        let (mut best, mut dir) = (f64::INFINITY, nrm);
        for i in 0..k {
            let (a, b) = (v[i], v[(i + 1) % k]);
            let ab = b - a;
            let s = ((x - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
            let e = x - a - ab * s;
            let l = e.length();
            if l < best {
                best = l;
                if l > 1e-12 {
                    dir = e / l;
                }
            }
        }
        (best - r, rot.rotate(dir))
    }

    /// Signed clearance between the robot and the object at the estimated pose (negative =
    /// penetration depth). Contact (0) is allowed: the C-obstacle is the open set of eq. 1.
    pub fn object_clearance(&self, own: Pose, object: &ObjectEstimate) -> f64 {
        let x = DVec2::from_angle(-object.theta).rotate(own.position - object.position);
        let point_sd = || {
            let mut g = f64::NEG_INFINITY;
            for &(n, h) in &self.object_halfplanes {
                g = g.max(n.dot(x) - h);
            }
            if g <= 0.0 {
                return g;
            }
            let v = self.object.vertices();
            let k = v.len();
            (0..k)
                .map(|i| {
                    let (a, b) = (v[i], v[(i + 1) % k]);
                    let ab = b - a;
                    let s = ((x - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                    (x - a - ab * s).length()
                })
                .fold(f64::INFINITY, f64::min)
        };
        match &self.shape {
            RobotShape::Point => point_sd(),
            RobotShape::Disc { radius } => point_sd() - radius,
            RobotShape::Polygon(_) => {
                let fp = self
                    .footprint
                    .as_ref()
                    .expect("polygon robots have a footprint");
                let p1 = PPose::new(own.position, own.theta);
                let p2 = PPose::new(object.position, object.theta);
                query::contact(&p1, fp, &p2, &self.object_shape, f64::MAX)
                    .ok()
                    .flatten()
                    .map_or(f64::INFINITY, |c| c.dist)
            }
        }
    }
}
