//! Robot i's local object-closure test (the paper, section 3.2, Propositions 1 and 2: its
//! C-obstacle must overlap both ring neighbours', g_j ≤ δ1 < 0) plus the winding condition that
//! rules out the pairwise test's false positives (docs/architecture.md section 4).
//!
//! Soundness argument. C_obj,i (eq. 1) is open and convex. For each ring pair the link
//! w_{l,i} ([`CageGeometry::link`]) is interior to C_obj,l ∩ C_obj,i when G ≤ δ1 < 0, and the
//! chain point s_i is interior to C_obj,i, so the closed chain … → w_{l,i} → s_i → w_{i,r} → …
//! lies in the union of the C-obstacles (each segment joins two points of one convex set). If
//! every angular step about q̂ is in (0, π) the chain winds k ≥ 1 times around q̂; if q̂ is
//! also outside every C-obstacle, the free component containing q̂ is bounded: the object is
//! caged at that orientation. Both robots of a pair compute the same link (it is a function of
//! the ordered pair), so the local tests compose into the global chain.
//!
//! The margin, against estimation error. Each segment of the chain is one robot's (its two
//! steps w_{l,i} → s_i → w_{i,r}), and for a closed chain whose steps stay inside (−π, π) the
//! signed steps add up to 2π times its winding number. So the true chain winds if every
//! robot's two true steps add up to more than 0, whatever the sign of each: with
//! `angle_margin` at least the error of one step, a robot whose estimated steps add up to
//! more than 2·angle_margin and each stay below π − angle_margin has that. The test asks this
//! of the pair of steps, not a margin of each step, so a robot standing angularly near one of
//! its links (one short step, as in big teams, where the mean step is π/n) still claims.
//! The argument is about the true chain, so it also holds when the two robots of a pair see
//! different poses of each other (pose perception) and compute slightly different links.
//! It would admit a backward step too; the test still asks for forward ones, which keep every
//! link of the estimated chain going forward in angle, as the feasibility proof
//! ([`crate::feasibility`]) needs.

use crate::constraint::{ActiveConstraint, CageGeometry, ObjectEstimate, Pose};
use glam::DVec2;
use std::f64::consts::PI;

/// Inputs of one robot's closure test.
#[derive(Debug, Clone, Copy)]
pub struct ClosureInput<'a> {
    /// The run's fixed object and robot shapes.
    pub geometry: &'a CageGeometry,
    /// The estimated object pose and its orientation interval (the paper's J_i, section 3.3).
    pub object: ObjectEstimate,
    /// The robot running the test.
    pub own: Pose,
    /// Previous robot counter-clockwise about the object.
    pub left: Pose,
    /// Next robot counter-clockwise.
    pub right: Pose,
    /// Both G must be ≤ this (δ1, or δ1 + hysteresis to stay closed). Must be < 0.
    pub overlap_threshold: f64,
    /// Both angular steps must be forward and below π − angle_margin, and add up to more
    /// than 2·angle_margin.
    pub angle_margin: f64,
    /// Penetration of the robot into the estimated object that still counts as contact.
    pub contact_tolerance: f64,
}

/// Outcome of the closure test; margins are positive when satisfied, so they can be logged.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ClosureReport {
    /// Both overlaps, the winding and the object clearance hold: this robot's share of
    /// object closure.
    pub closed: bool,
    /// −G_left.
    pub margin_left: f64,
    /// −G_right.
    pub margin_right: f64,
    /// For forward steps σ1, σ2 > 0 the least of (σ1 + σ2)/2, π − σ1 and π − σ2, else the
    /// backward step (radians); > angle_margin required.
    pub winding_margin: f64,
    /// Robot-object clearance at the estimated pose (≥ −contact_tolerance required).
    pub object_clearance: f64,
    /// The active constraint G against the left neighbour.
    pub left: ActiveConstraint,
    /// The active constraint G against the right neighbour.
    pub right: ActiveConstraint,
    /// A point in both this robot's and the left neighbour's C-obstacle (the same point the
    /// neighbour computes), a link of the closed chain around the object.
    pub witness_left: DVec2,
    /// The same for the right neighbour.
    pub witness_right: DVec2,
    /// A point of this robot's own C-obstacle, between the two witnesses in the chain.
    pub chain_point: DVec2,
}

fn angular_step(from: DVec2, to: DVec2) -> f64 {
    // Signed angle from `from` to `to`, in (−π, π].
    from.perp_dot(to).atan2(from.dot(to))
}

/// Robot i's test from its two ring neighbours (Proposition 2, with the pair constraints made
/// robust to the orientation interval as in section 3.3 and to polygonal robots through the
/// virtual points of Proposition 3). O(m + l): independent of the team size. Allocation-free,
/// so it runs inside a control step.
pub fn closure_test(input: &ClosureInput) -> ClosureReport {
    let geo = input.geometry;
    let obj = &input.object;
    let left = geo.pair(input.own, input.left, obj);
    let right = geo.pair(input.own, input.right, obj);
    // Links are functions of the ordered (left, right) pair: (left robot, me), (me, right).
    let witness_left = geo.link(
        input.left,
        input.own,
        (left.other_point, left.own_point),
        obj.theta,
    );
    let witness_right = geo.link(
        input.own,
        input.right,
        (right.own_point, right.other_point),
        obj.theta,
    );
    let chain_point = geo.chain_point(input.own, obj.theta);
    let q = obj.position;
    let (a, s, b) = (witness_left - q, chain_point - q, witness_right - q);
    let winding_margin = if a.length() < 1e-12 || s.length() < 1e-12 || b.length() < 1e-12 {
        -PI
    } else {
        let (s1, s2) = (angular_step(a, s), angular_step(s, b));
        if s1 <= 0.0 || s2 <= 0.0 {
            // Forward steps only: see the module comment.
            s1.min(s2)
        } else {
            (0.5 * (s1 + s2)).min(PI - s1).min(PI - s2)
        }
    };
    let object_clearance = geo.object_clearance(input.own, obj);
    let closed = left.constraint.value <= input.overlap_threshold
        && right.constraint.value <= input.overlap_threshold
        && input.overlap_threshold < 0.0
        && winding_margin > input.angle_margin
        && object_clearance >= -input.contact_tolerance;
    ClosureReport {
        closed,
        margin_left: -left.constraint.value,
        margin_right: -right.constraint.value,
        winding_margin,
        object_clearance,
        left: left.constraint,
        right: right.constraint,
        witness_left,
        witness_right,
        chain_point,
    }
}

/// Team-level closure for reporting: every robot's local test passes, with `poses` in CCW
/// ring order. Fewer than 3 robots never cage a convex object.
pub fn team_closure(
    geometry: &CageGeometry,
    object: ObjectEstimate,
    poses: &[Pose],
    overlap_threshold: f64,
    angle_margin: f64,
) -> bool {
    let n = poses.len();
    n >= 3
        && (0..n).all(|i| {
            closure_test(&ClosureInput {
                geometry,
                object,
                own: poses[i],
                left: poses[(i + n - 1) % n],
                right: poses[(i + 1) % n],
                overlap_threshold,
                angle_margin,
                contact_tolerance: 0.0,
            })
            .closed
        })
}

/// Which orientations the agents' closure test covers (`controller.closure`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClosureMode {
    /// The paper's J_i: Δ = the estimate's bound plus ω_max·ΔT. Sound while the object turns
    /// slower than ω_max; says nothing about turning further.
    #[default]
    Bounded,
    /// Δ = π: every pair's C-obstacles overlap at every orientation, so the cage holds under
    /// any rotation (docs/architecture.md section 4.11). Needs a denser ring: a pair of disc
    /// robots must be within the object's least width + 2r + δ1.
    FullRotation,
}

impl ClosureMode {
    /// The half-width of the orientation interval the agents test: `bounded` in the bounded
    /// mode (capped at π), π in the full-rotation mode.
    pub fn delta(self, bounded: f64) -> f64 {
        match self {
            ClosureMode::Bounded => bounded.min(PI),
            ClosureMode::FullRotation => PI,
        }
    }

    /// The scenario spelling.
    pub fn name(self) -> &'static str {
        match self {
            ClosureMode::Bounded => "bounded",
            ClosureMode::FullRotation => "full_rotation",
        }
    }
}
