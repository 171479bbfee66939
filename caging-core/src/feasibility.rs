//! Whether a team of n robots can ever make the agents' closure claim at a band's δ1: a
//! necessary condition, so "infeasible" is a proof and "feasible" only a permission
//! (docs/architecture.md section 4.9).
//!
//! # The condition
//!
//! Take a configuration that claims: every robot passes [`crate::closure::closure_test`]
//! against its ring neighbours with threshold δ1 < 0 at the estimate (q, θ̂), and no robot
//! overlaps the object there (true bodies do not). Everything is equivariant under a rotation
//! about q, so let θ̂ = 0, and measure positions from q' = q + centroid(O), the object's
//! centroid. O' = O − centroid, r the footprint's bounding radius, ρ its inradius about the
//! reference point (the disc radius for discs).
//!
//! 1. **Pairs.** Neighbours i, i+1 read G ≤ δ1, so d = p_i − p_{i+1} lies in
//!    E = {d : sd_D(d) ≤ 2r + δ1} (D = O ⊕ (−O); exact for discs, where G = sd_D − 2r; for
//!    polygons G is evaluated between virtual points within r of each reference point, and
//!    sd_D is 1-Lipschitz). The test is robust to an orientation interval containing θ̂, so
//!    its G is at least the one at θ̂. Against full rotation the pair must overlap at every
//!    orientation, which forces |d| ≤ min h_D + 2r + δ1 (align the narrowest side of D with d).
//! 2. **The chain.** The claim's chain … → w_{i−1,i} → s_i → w_{i,i+1} → … winds about q
//!    with every step's angle in (0, π). Shifted by R(θ̂)·centroid it runs
//!    p_i → b_i → p_{i+1} about q', where b_i lies in both robots' C-obstacles, each a subset
//!    of p + K, K = −O' ⊕ B_r. The two steps of robot i's link p_i → b_i → p_{i+1} add up to
//!    φ_i ∈ (0, 2π), so φ_i is the counter-clockwise angle from p_i to p_{i+1}, and Σ φ_i is
//!    the chain's winding, 2πk with k ≥ 1: the steps that cross the ray θ = 0 are exactly the
//!    k "wrap" steps (a closed chain has at least one), the others go forward in angle.
//! 3. **Reach of one link.** The first step p_i → b_i stays in p_i + K, so it turns by at most
//!    A⁺(p_i), the largest counter-clockwise angle at which q' sees a point of p_i + K from
//!    p_i's direction; the second by at most A⁻(p_{i+1}), the clockwise one. A robot that does
//!    not overlap the object has sd_{O'}(p) ≥ ρ; for discs (ρ = r) q' is then outside the open
//!    set p + K, which q' sees within a half-turn, and A± come from the tangents to the discs
//!    B(p − o_j, r) about its corners. So φ_i ≤ A⁺(p_i) + A⁻(p_{i+1}); far out, where
//!    p + K ⊂ B(p, R_K) (R_K = max |o_j| + r), A± ≤ asin(R_K/|p|).
//!
//! # The relaxation
//!
//! The plane about q' is cut into cells: S sectors of angle w and rings, fine near the object,
//! growing outwards, and an unbounded outer ring from R_out = R_K / sin(π/64), where even 64
//! steps of at most 2·asin(R_K/R_out) cannot wind once. A cell of centre c and bounding radius
//! h stands for every point in it: it may hold a robot if sd_{O'}(c) + h ≥ ρ (sd is
//! 1-Lipschitz), two cells may hold neighbours if sd_D(c − c') ≤ 2r + δ1 + h + h' (outer cells:
//! if their points can be within the largest |d| of E), and A± of the cell bound A± of its
//! points (each tangent term widened by the angles h subtends; where a cell may hold a point
//! for which these angles wrap, or a polygon robot whose p + K may contain q', by π). A link
//! from sector a to a' is forward (a' ≥ a) with φ ≥ (a' − a − 1)·w, or wraps (a' ≤ a) with
//! φ ≥ 2π − (a − a' + 1)·w, and is an edge of the cell graph when that lower bound is within
//! A⁺ + A⁻. Every claiming chain of n robots is then a closed walk of n edges with at least
//! one wrap; the test asks for one. Each relaxation only adds edges, so the test never says
//! infeasible where a configuration claims; a closed walk of fewer steps is accepted for
//! larger teams too, which makes the verdict monotone in n and gives the smallest team from
//! one breadth-first search: from every head of a wrap edge at once (bit sets), a walk that
//! returns to its start through a wrap edge after k steps.
//!
//! Resolution: the cells near the object are a few millimetres to centimetres, which decides
//! cases like three discs against a square (every pair a box apart by |δ1| less than the
//! object's width, so the three robots fit in one corner's L and no wrap link reaches round).
//! It runs in the launcher and `caging check`, once per scenario, never in an agent.

use crate::MAX_ROBOTS;
use crate::difference_body::DifferenceBody;
use crate::polygon::ConvexPolygon;
use glam::DVec2;
use std::f64::consts::{PI, TAU};

/// Fewer robots than this never cage a convex object.
pub const MIN_TEAM: usize = 3;

/// Which pairs of reference points can read G ≤ δ1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PairSet {
    /// The closure at the estimated orientation (and any interval about it):
    /// sd_D(d) ≤ `reach` = 2r + δ1.
    Bounded {
        /// 2r + δ1 (m).
        reach: f64,
    },
    /// Overlap at every orientation: |d| ≤ `radius` = min h_D + 2r + δ1.
    FullRotation {
        /// min h_D + 2r + δ1 (m).
        radius: f64,
    },
}

/// The geometry the winding test is run on.
#[derive(Debug, Clone, PartialEq)]
pub struct WindingProblem {
    /// The object O in its body frame.
    pub object: ConvexPolygon,
    /// Bounding radius r of the footprint about its reference point (m).
    pub bounding_radius: f64,
    /// Radius ρ of the disc about the reference point inside the footprint (m).
    pub contact_radius: f64,
    /// The pair condition.
    pub pairs: PairSet,
}

/// How finely the plane is cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolution {
    /// Sectors S about the centroid.
    pub sectors: usize,
    /// Rings of equal width between the object and R_K + the longest pair spacing.
    pub near_rings: usize,
    /// Rings growing by this factor from there to R_out.
    pub growth: f64,
}

impl Resolution {
    /// The resolution the margins use. Against full rotation the pair set is a small disc, so
    /// each cell has few neighbours and a fine grid is cheap, and it needs one: its verdicts
    /// turn on the object's narrow width. At the estimated orientation pairs reach across the
    /// object, every cell has thousands of neighbours, and teams of 3 pass but for thin or
    /// pinched shapes, so a coarser grid keeps the cost near a tenth of a second.
    pub fn for_problem(problem: &WindingProblem) -> Self {
        // A polygon's p + K is bounded with its circumradius, which reaches round q' near the
        // object (A± = π there): fine cells would add cost and no verdict.
        let polygon = problem.contact_radius < problem.bounding_radius;
        match problem.pairs {
            PairSet::FullRotation { .. } if !polygon => Self {
                sectors: 256,
                near_rings: 24,
                growth: 1.2,
            },
            _ => Self {
                sectors: 96,
                near_rings: 10,
                growth: 1.3,
            },
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Cell {
    centre: DVec2,
    /// Bounding radius of the cell about its centre; infinite for the outer ring.
    h: f64,
    sector: usize,
    plus: f64,
    minus: f64,
    /// Index of the cell's support values in `supports`.
    support: usize,
}

/// Directions at which the cells' and D's support functions are tabulated: the separation of
/// two convex sets along any direction is at most their distance.
const AXES: usize = 128;

fn polygon_signed_distance(v: &[DVec2], x: DVec2) -> f64 {
    let n = v.len();
    let mut inside = f64::NEG_INFINITY;
    let mut outside = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (v[i], v[(i + 1) % n]);
        let e = b - a;
        let len = e.length();
        // CCW polygon: the outward normal is (e.y, −e.x).
        inside = inside.max(DVec2::new(e.y, -e.x).dot(x - a) / len);
        let s = ((x - a).dot(e) / (len * len)).clamp(0.0, 1.0);
        outside = outside.min((x - a - e * s).length());
    }
    if inside <= 0.0 { inside } else { outside }
}

impl WindingProblem {
    /// Largest spacing of two neighbours' reference points the pair set allows (m).
    pub fn spacing_max(&self) -> f64 {
        self.spacing(&DifferenceBody::new(&self.object))
    }

    /// Largest |d| in the pair set (m).
    fn spacing(&self, body: &DifferenceBody) -> f64 {
        match self.pairs {
            PairSet::Bounded { reach } => {
                body.vertices()
                    .iter()
                    .map(|v| v.length())
                    .fold(0.0, f64::max)
                    + reach
            }
            PairSet::FullRotation { radius } => radius,
        }
    }

    /// The smallest team (at least [`MIN_TEAM`]) whose chain the relaxation cannot rule out,
    /// or `None` when no team of up to [`MAX_ROBOTS`] can close.
    pub fn smallest_team(&self, resolution: Resolution) -> Option<usize> {
        let body = DifferenceBody::new(&self.object);
        let spacing = self.spacing(&body);
        if spacing <= 0.0 {
            return None;
        }
        match self.pairs {
            PairSet::Bounded { reach } if reach <= -body.min_offset() => return None,
            _ => {}
        }
        let centroid = self.object.centroid();
        let o: Vec<DVec2> = self
            .object
            .vertices()
            .iter()
            .map(|v| *v - centroid)
            .collect();
        let (r, rho) = (self.bounding_radius, self.contact_radius);
        let r_k = o.iter().map(|v| v.length()).fold(0.0, f64::max) + r;
        let inradius = self.object.inradius_about(centroid);
        let r_out = r_k / (PI / MAX_ROBOTS as f64).sin();
        // Bands of offset t = sd_{O'}(p) − ρ ≥ 0 (so every point of a cell may hold a robot):
        // thin against the object, where a cell's slack decides tight cases, growing by
        // `growth` up to the longest pair spacing, then by 1.3 until every point of the last
        // band, unbounded, is at least r_out from q' (|p| ≥ sd + inradius of O').
        let t_mid = spacing;
        let t_last = (r_out - rho - inradius).max(t_mid);
        let first = t_mid * (resolution.growth - 1.0)
            / (resolution.growth.powi(resolution.near_rings as i32) - 1.0);
        let mut bands = vec![0.0];
        let mut width = first;
        while let Some(&last) = bands.last()
            && last < t_last
        {
            let next = if last < t_mid {
                last + width
            } else {
                (last + rho + inradius) * 1.3 - rho - inradius
            };
            width *= resolution.growth;
            bands.push(next.min(t_last));
        }
        let r_outer = t_last + rho + inradius;
        let sectors = resolution.sectors;
        let w = TAU / sectors as f64;
        // Radius along direction `a` at which the offset is t (sd grows along rays from the
        // interior point q').
        let radius_at = |a: f64, t: f64| -> f64 {
            let u = DVec2::from_angle(a);
            let target = rho + t;
            let (mut lo, mut hi) = (0.0, r_k + target + 1.0);
            for _ in 0..48 {
                let mid = 0.5 * (lo + hi);
                if polygon_signed_distance(&o, u * mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            0.5 * (lo + hi)
        };
        // The radial function of O' ⊕ B_{ρ+t} (convex, holding the disc of radius
        // i = inradius + ρ + t about q') turns by at most R·√(R² − i²)/i per radian; it is
        // sampled at SUB points per sector, so every direction is within w/(2·SUB) of one.
        const SUB: usize = 4;
        let slack_at = |radius: f64, t: f64| {
            let i = inradius + rho + t;
            radius * (radius * radius - i * i).max(0.0).sqrt() / i.max(1e-9) * 0.5 * w / SUB as f64
        };
        let samples = sectors * SUB;
        let radial: Vec<Vec<f64>> = bands
            .iter()
            .map(|&t| {
                (0..=samples)
                    .map(|k| radius_at(k as f64 * w / SUB as f64, t))
                    .collect()
            })
            .collect();
        let far = |norm: f64| {
            if norm > r_k { (r_k / norm).asin() } else { PI }
        };
        let axes: Vec<DVec2> = (0..AXES)
            .map(|k| DVec2::from_angle(k as f64 * TAU / AXES as f64))
            .collect();
        // h_E(n) less the pair set's own radius: h_D for the bounded pair set, 0 for the disc.
        let (set_support, set_radius): (Vec<f64>, f64) = match self.pairs {
            PairSet::Bounded { reach } => (axes.iter().map(|&n| body.support(n)).collect(), reach),
            PairSet::FullRotation { radius } => (vec![0.0; AXES], radius),
        };
        let mut supports: Vec<f64> = Vec::new();
        let mut cells = Vec::new();
        for band in 0..bands.len() {
            let outer = band + 1 == bands.len();
            for sector in 0..sectors {
                let (a0, a1) = (sector as f64 * w, (sector + 1) as f64 * w);
                let mid = 0.5 * (a0 + a1);
                if outer {
                    let a = far(r_outer);
                    cells.push(Cell {
                        centre: DVec2::from_angle(mid) * r_outer,
                        h: f64::INFINITY,
                        sector,
                        plus: a,
                        minus: a,
                        support: usize::MAX,
                    });
                    continue;
                }
                let (t0, t1) = (bands[band], bands[band + 1]);
                let span = sector * SUB..=(sector + 1) * SUB;
                let lo = radial[band][span.clone()]
                    .iter()
                    .map(|&x| x - slack_at(x, t0))
                    .fold(f64::INFINITY, f64::min);
                let hi = radial[band + 1][span]
                    .iter()
                    .map(|&x| x + slack_at(x + slack_at(x, t1), t1))
                    .fold(0.0, f64::max);
                let r0 = lo.max(inradius + rho);
                let r1 = hi;
                let centre = DVec2::from_angle(mid) * (0.5 * (r0 + r1));
                let h = [(r0, a0), (r0, a1), (r1, a0), (r1, a1)]
                    .iter()
                    .map(|&(rr, aa)| (DVec2::from_angle(aa) * rr - centre).length())
                    .fold(0.0, f64::max);
                let sd = rho + 0.5 * (t0 + t1);
                let (plus, minus) = half_turns(&o, centre, h, r, rho, sd - 0.5 * (t1 - t0) + h);
                let limit = far(r0);
                // The cell lies in the polar box [r0, r1] × [a0, a1]: the hull of its corners
                // and, beyond the outer chord, r1·(1 − cos(w/2)).
                let corners = [(r0, a0), (r0, a1), (r1, a0), (r1, a1)]
                    .map(|(rr, aa)| DVec2::from_angle(aa) * rr);
                let bulge = r1 * (1.0 - (0.5 * w).cos());
                let support = supports.len();
                supports.extend(axes.iter().map(|&n| {
                    corners
                        .iter()
                        .map(|c| c.dot(n))
                        .fold(f64::NEG_INFINITY, f64::max)
                        + bulge
                }));
                cells.push(Cell {
                    centre,
                    h,
                    sector,
                    plus: plus.min(limit),
                    minus: minus.min(limit),
                    support,
                });
            }
        }
        let near = |u: &Cell, v: &Cell| -> bool {
            if u.h.is_infinite() && v.h.is_infinite() {
                let gap = sectors_apart(u.sector, v.sector, sectors).saturating_sub(1) as f64 * w;
                return gap < PI && 2.0 * r_outer * (0.5 * gap).sin() <= spacing;
            }
            if u.h.is_infinite() || v.h.is_infinite() {
                let inner = if u.h.is_infinite() { v } else { u };
                return inner.centre.length() + inner.h + spacing >= r_outer;
            }
            let d = u.centre - v.centre;
            let slack = u.h + v.h;
            // Two robots do not overlap: their reference points are at least 2ρ apart.
            if d.length() - slack > spacing || d.length() + slack < 2.0 * rho {
                return false;
            }
            let quick = match self.pairs {
                PairSet::Bounded { reach } => body.signed_distance(d).value <= reach + slack,
                PairSet::FullRotation { radius } => d.length() <= radius + slack,
            };
            if !quick {
                return false;
            }
            // d = p − p' ranges over Q = cell_u ⊕ (−cell_v), h_Q(m) = h_u(m) + h_v(−m); along n
            // it lies at least −h_Q(−n) − h_D(n) beyond D. Every such separation is at most the
            // distance from Q to D, which must be within the pair set's radius.
            let (su, sv) = (
                &supports[u.support..u.support + AXES],
                &supports[v.support..v.support + AXES],
            );
            (0..AXES).all(|k| {
                let opposite = (k + AXES / 2) % AXES;
                -su[opposite] - sv[k] - set_support[k] <= set_radius + 1e-12
            })
        };
        // Predecessor lists: forward links and wrap links.
        let n = cells.len();
        let mut forward: Vec<Vec<u32>> = vec![Vec::new(); n];
        let mut wraps: Vec<(u32, u32)> = Vec::new();
        for (ui, u) in cells.iter().enumerate() {
            for (vi, v) in cells.iter().enumerate() {
                let budget = u.plus + v.minus + 1e-12;
                let fwd = v.sector >= u.sector
                    && (v.sector - u.sector).saturating_sub(1) as f64 * w <= budget;
                let wrap =
                    v.sector <= u.sector && TAU - (u.sector - v.sector + 1) as f64 * w <= budget;
                if (fwd || wrap) && near(u, v) {
                    if fwd {
                        forward[vi].push(ui as u32);
                    }
                    if wrap {
                        wraps.push((ui as u32, vi as u32));
                    }
                }
            }
        }
        // Starts: the heads of wrap links (a closed walk can be turned to begin at one).
        let mut start_bit = vec![usize::MAX; n];
        let mut starts = 0;
        for &(_, v) in &wraps {
            if start_bit[v as usize] == usize::MAX {
                start_bit[v as usize] = starts;
                starts += 1;
            }
        }
        if starts == 0 {
            return None;
        }
        let words = starts.div_ceil(64);
        let mut reach = vec![0u64; n * words];
        for (v, &bit) in start_bit.iter().enumerate() {
            if bit != usize::MAX {
                reach[v * words + bit / 64] |= 1 << (bit % 64);
            }
        }
        let mut wraps_into: Vec<Vec<u32>> = vec![Vec::new(); n];
        for &(u, v) in &wraps {
            wraps_into[v as usize].push(u);
        }
        let mut next = vec![0u64; n * words];
        for steps in 1..=MAX_ROBOTS {
            // A walk of `steps − 1` links from s to u closes through the wrap link u → s.
            let closes = wraps.iter().any(|&(u, s)| {
                let bit = start_bit[s as usize];
                reach[u as usize * words + bit / 64] >> (bit % 64) & 1 == 1
            });
            if closes && steps >= MIN_TEAM {
                return Some(steps);
            }
            next.iter_mut().for_each(|x| *x = 0);
            for v in 0..n {
                let dst = &mut next[v * words..(v + 1) * words];
                for &u in forward[v].iter().chain(&wraps_into[v]) {
                    let src = &reach[u as usize * words..(u as usize + 1) * words];
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d |= *s;
                    }
                }
            }
            std::mem::swap(&mut reach, &mut next);
        }
        None
    }
}

fn sectors_apart(a: usize, b: usize, sectors: usize) -> usize {
    let d = a.abs_diff(b);
    d.min(sectors - d)
}

/// Bounds on A⁺ and A⁻ over a cell (centre c, bounding radius h) of the object's corners o_j.
fn half_turns(o: &[DVec2], c: DVec2, h: f64, r: f64, rho: f64, sd: f64) -> (f64, f64) {
    // A polygon robot's p + K (bounding radius) may hold q' though the robot is outside.
    if rho < r - 1e-12 && sd - h < r {
        return (PI, PI);
    }
    let norm = c.length();
    if norm <= h {
        return (PI, PI);
    }
    let own = (h / norm).min(1.0).asin();
    let (mut plus, mut minus) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for &oj in o {
        let y = c - oj;
        let len = y.length();
        if len <= h {
            return (PI, PI);
        }
        let slack = own + (h / len).min(1.0).asin();
        let rel = c.perp_dot(y).atan2(c.dot(y));
        if rel + slack >= PI || rel - slack <= -PI {
            return (PI, PI);
        }
        let tangent = if r > 0.0 {
            (r / (len - h).max(r)).asin()
        } else {
            0.0
        };
        plus = plus.max(rel + slack + tangent);
        minus = minus.max(-rel + slack + tangent);
    }
    (plus.min(PI), minus.min(PI))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(object: ConvexPolygon, pairs: PairSet) -> WindingProblem {
        WindingProblem {
            object,
            bounding_radius: 0.08,
            contact_radius: 0.08,
            pairs,
        }
    }

    #[test]
    fn a_looser_pair_set_never_needs_a_larger_team() {
        let rod = ConvexPolygon::rectangle(1.0, 0.12).unwrap();
        let at = |delta1: f64| {
            disc(
                rod.clone(),
                PairSet::FullRotation {
                    radius: 0.12 + 0.16 + delta1,
                },
            )
            .smallest_team(Resolution {
                sectors: 256,
                near_rings: 24,
                growth: 1.2,
            })
        };
        let (tight, loose) = (at(-0.06), at(-0.0324));
        assert!(loose.is_some() && tight.is_some(), "{loose:?} {tight:?}");
        assert!(loose <= tight, "{loose:?} {tight:?}");
    }

    #[test]
    fn a_pair_set_no_pair_can_reach_admits_no_team() {
        let square = ConvexPolygon::rectangle(0.5, 0.5).unwrap();
        let p = disc(square, PairSet::Bounded { reach: -0.6 });
        assert_eq!(p.smallest_team(Resolution::for_problem(&p)), None);
    }
}
