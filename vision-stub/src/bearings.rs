//! The object's pose from the whole team's bearings to its corners: nonlinear least squares
//! (Gauss-Newton) with the correct noise model.
//!
//! Observer `j` sits at its true position `p_j` but only knows its self-localised estimate
//! `p̂_j = p_j + e_j`, `e_j ~ N(0, σ_p² I)`. It measures the bearing `β_jm` to each corner `m`
//! it can see, `β_jm = atan2(c_m − p_j) + ε_jm`, `ε_jm ~ N(0, σ_b²)`. The unknown is the
//! object pose `q = (x, y, θ)` with corners `c_m(q) = (x, y) + R(θ) V_m`.
//!
//! Because one observer's position error moves all of its bearings together, its residuals
//! are correlated: linearised, `Cov(r_j) = σ_b² I + σ_p² B_j B_jᵀ` with `B_j = ∂h/∂p_j`. The
//! solver whitens each observer's block exactly with the Woodbury identity, so every
//! accumulation is a fixed-size 3×3, 3×2 or 2×2 matrix (no heap, no per-measurement storage
//! beyond the bearings themselves), and `(Jᵀ Σ⁻¹ J)⁻¹` is the honest covariance of the
//! estimate: robot position noise included, not just bearing noise.

use core::f64::consts::{PI, TAU};

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};

/// Bearing noise below this (rad) is treated as this when weighting, so a noise-free
/// configuration still has a well-posed (and exactly solved) least-squares problem.
const SIGMA_BEARING_FLOOR: f64 = 1.0e-7;
/// Gauss-Newton iterations per start.
const MAX_ITERATIONS: usize = 30;
/// A Gauss-Newton step below this (relative to the pose's magnitude) ends the iterations.
const STEP_TOLERANCE: f64 = 1.0e-12;
/// Orientation starts of a cold start (evenly spread on the circle).
const COLD_STARTS: usize = 8;

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// The result of a solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingSolution {
    /// (x, y, θ), θ wrapped to (−π, π].
    pub pose: Vector3<f64>,
    /// Covariance of `pose` (m², m·rad, rad²).
    pub covariance: Matrix3<f64>,
    /// Whitened residual sum of squares at the solution (χ² with `dof` degrees of freedom
    /// when the noise model holds).
    pub chi2: f64,
    /// Measurements used minus 3.
    pub dof: usize,
    /// Observers that contributed at least one bearing.
    pub observers: usize,
}

impl BearingSolution {
    /// Standard deviation of the orientation (rad).
    pub fn sigma_theta(&self) -> f64 {
        self.covariance[(2, 2)].max(0.0).sqrt()
    }

    /// RMS position standard deviation, sqrt(σ_x² + σ_y²) (m).
    pub fn sigma_position(&self) -> f64 {
        (self.covariance[(0, 0)] + self.covariance[(1, 1)])
            .max(0.0)
            .sqrt()
    }
}

/// Why a solve produced nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveFailure {
    /// Fewer than 3 bearings, or fewer than 2 observers: the pose is not observable.
    TooFewMeasurements,
    /// The normal equations were singular at every start (degenerate geometry).
    Degenerate,
    /// The best fit is inconsistent with the noise model (χ² beyond the gate).
    Inconsistent,
}

struct Normal {
    /// Information matrix scaled by σ_b² (that is, `σ_b² Jᵀ Σ⁻¹ J`).
    h: Matrix3<f64>,
    /// Gradient `σ_b² Jᵀ Σ⁻¹ r`.
    g: Vector3<f64>,
    /// `σ_b² rᵀ Σ⁻¹ r`.
    cost: f64,
}

/// A reusable solver for one object shape and up to `max_observers` observers. All storage is
/// allocated in [`BearingSolver::new`].
#[derive(Debug, Clone)]
pub struct BearingSolver {
    vertices: Vec<Vector2<f64>>,
    sigma_b2: f64,
    sigma_p2: f64,
    observer_position: Vec<Vector2<f64>>,
    observer_used: Vec<bool>,
    bearings: Vec<f64>,
    visible: Vec<bool>,
}

impl BearingSolver {
    /// `vertices`: the object's corners in its body frame; `bearing_std_rad` and
    /// `position_std_m` the noise model of the measurements that will be added.
    pub fn new(
        vertices: &[[f64; 2]],
        max_observers: usize,
        bearing_std_rad: f64,
        position_std_m: f64,
    ) -> Self {
        let m = vertices.len();
        let sigma_b = bearing_std_rad.max(SIGMA_BEARING_FLOOR);
        Self {
            vertices: vertices.iter().map(|v| Vector2::new(v[0], v[1])).collect(),
            sigma_b2: sigma_b * sigma_b,
            sigma_p2: position_std_m * position_std_m,
            observer_position: vec![Vector2::zeros(); max_observers],
            observer_used: vec![false; max_observers],
            bearings: vec![0.0; max_observers * m],
            visible: vec![false; max_observers * m],
        }
    }

    pub fn corner_count(&self) -> usize {
        self.vertices.len()
    }

    /// Corner `m` in the body frame.
    pub fn corner(&self, m: usize) -> Vector2<f64> {
        self.vertices[m]
    }

    /// Forgets every observer and bearing.
    pub fn clear(&mut self) {
        self.observer_used.fill(false);
        self.visible.fill(false);
    }

    /// Registers observer `j` at its (self-localised) position.
    pub fn set_observer(&mut self, j: usize, position: Vector2<f64>) {
        self.observer_used[j] = true;
        self.observer_position[j] = position;
    }

    /// Observer `j` measured `bearing` (rad, world frame) to corner `m`.
    pub fn set_bearing(&mut self, j: usize, m: usize, bearing: f64) {
        let k = j * self.vertices.len() + m;
        self.bearings[k] = bearing;
        self.visible[k] = true;
    }

    fn counts(&self) -> (usize, usize) {
        let m = self.vertices.len();
        let mut measurements = 0;
        let mut observers = 0;
        for j in 0..self.observer_used.len() {
            if !self.observer_used[j] {
                continue;
            }
            let seen = self.visible[j * m..(j + 1) * m]
                .iter()
                .filter(|v| **v)
                .count();
            if seen > 0 {
                observers += 1;
                measurements += seen;
            }
        }
        (measurements, observers)
    }

    /// Normal equations at `q`, each observer's correlated block whitened exactly.
    fn normal(&self, q: &Vector3<f64>) -> Normal {
        let m = self.vertices.len();
        let (s, c) = q.z.sin_cos();
        let centre = Vector2::new(q.x, q.y);
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut cost = 0.0;
        for j in 0..self.observer_used.len() {
            if !self.observer_used[j] {
                continue;
            }
            let p = self.observer_position[j];
            let mut a = Matrix3::<f64>::zeros();
            let mut cb = Matrix3x2::<f64>::zeros();
            let mut e = Matrix2::<f64>::zeros();
            let mut av = Vector3::<f64>::zeros();
            let mut bv = Vector2::<f64>::zeros();
            let mut rr = 0.0;
            let mut any = false;
            for (k, v) in self.vertices.iter().enumerate() {
                let idx = j * m + k;
                if !self.visible[idx] {
                    continue;
                }
                let rv = Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
                let d = centre + rv - p;
                let rho2 = d.norm_squared();
                if rho2 < 1.0e-12 {
                    continue;
                }
                any = true;
                let r = wrap_angle(self.bearings[idx] - d.y.atan2(d.x));
                // ∂h/∂c for h = atan2(d), d = c − p.
                let u = Vector2::new(-d.y / rho2, d.x / rho2);
                let jac = Vector3::new(u.x, u.y, -u.x * rv.y + u.y * rv.x);
                let b = -u;
                a += jac * jac.transpose();
                cb += jac * b.transpose();
                e += b * b.transpose();
                av += jac * r;
                bv += b * r;
                rr += r * r;
            }
            if !any {
                continue;
            }
            if self.sigma_p2 > 0.0 {
                let mm = Matrix2::identity() * self.sigma_b2 + e * self.sigma_p2;
                let Some(mi) = mm.try_inverse() else {
                    continue;
                };
                h += a - cb * mi * cb.transpose() * self.sigma_p2;
                g += av - cb * (mi * bv) * self.sigma_p2;
                cost += rr - (bv.transpose() * mi * bv)[(0, 0)] * self.sigma_p2;
            } else {
                h += a;
                g += av;
                cost += rr;
            }
        }
        Normal { h, g, cost }
    }

    /// Gauss-Newton from `start`, with step halving; `None` when the normal equations are
    /// singular.
    fn gauss_newton(&self, start: Vector3<f64>) -> Option<(Vector3<f64>, Normal)> {
        let mut q = start;
        let mut n = self.normal(&q);
        for _ in 0..MAX_ITERATIONS {
            let chol = n.h.cholesky()?;
            let delta = chol.solve(&n.g);
            if !delta.iter().all(|v| v.is_finite()) {
                return None;
            }
            if delta.norm() < STEP_TOLERANCE * (1.0 + q.norm()) {
                // Converged: the remaining step is below what the cost can resolve.
                q += delta;
                n = self.normal(&q);
                break;
            }
            let mut step = 1.0;
            let mut accepted = None;
            while step > 1.0e-4 {
                let candidate = q + delta * step;
                let cn = self.normal(&candidate);
                if cn.cost <= n.cost {
                    accepted = Some((candidate, cn));
                    break;
                }
                step *= 0.5;
            }
            let Some((candidate, cn)) = accepted else {
                break;
            };
            let improvement = n.cost - cn.cost;
            q = candidate;
            n = cn;
            if step == 1.0 && improvement <= 1.0e-10 * n.cost {
                // A full step that no longer lowers the cost: at the minimum.
                break;
            }
        }
        n.h.cholesky()?;
        Some((q, n))
    }

    /// The χ² beyond which a fit is inconsistent with the noise model (about 6σ above its mean).
    fn gate(dof: usize) -> f64 {
        let d = dof as f64;
        d + 6.0 * (2.0 * d).sqrt() + 25.0
    }

    /// A position guess without any orientation: the least-squares intersection of the lines
    /// from each observer along its mean bearing to the corners it sees.
    pub fn centroid_guess(&self) -> Vector2<f64> {
        let m = self.vertices.len();
        let mut lhs = Matrix2::<f64>::zeros();
        let mut rhs = Vector2::<f64>::zeros();
        let mut mean_position = Vector2::<f64>::zeros();
        let mut first_line = None;
        let mut count = 0.0;
        for j in 0..self.observer_used.len() {
            if !self.observer_used[j] {
                continue;
            }
            let mut dir = Vector2::<f64>::zeros();
            for k in 0..m {
                if self.visible[j * m + k] {
                    let (s, c) = self.bearings[j * m + k].sin_cos();
                    dir += Vector2::new(c, s);
                }
            }
            let norm = dir.norm();
            if norm < 1.0e-9 {
                continue;
            }
            let u = dir / norm;
            let p = self.observer_position[j];
            let proj = Matrix2::identity() - u * u.transpose();
            lhs += proj;
            rhs += proj * p;
            mean_position += p;
            count += 1.0;
            first_line.get_or_insert((p, u));
        }
        if let Some(x) = lhs.try_inverse().map(|inv| inv * rhs)
            && lhs.determinant() > 1.0e-6 * (1.0 + count)
        {
            return x;
        }
        // Parallel (or single) lines: a point one metre along the first line.
        match first_line {
            Some((p, u)) => p + u,
            None => mean_position,
        }
    }

    /// Solves for the object pose. `warm` is a previous estimate to start from; when absent or
    /// when the fit from it fails the χ² gate, the solver restarts from the centroid guess at
    /// several orientations and keeps the best.
    pub fn solve(&self, warm: Option<Vector3<f64>>) -> Result<BearingSolution, SolveFailure> {
        let (measurements, observers) = self.counts();
        if measurements < 3 || observers < 2 {
            return Err(SolveFailure::TooFewMeasurements);
        }
        let dof = measurements - 3;
        let gate = Self::gate(dof);
        let chi2 = |n: &Normal| n.cost / self.sigma_b2;

        let mut best: Option<(Vector3<f64>, Normal)> = None;
        if let Some(w) = warm
            && let Some(fit) = self.gauss_newton(w)
            && chi2(&fit.1) <= gate
        {
            best = Some(fit);
        }
        if best.is_none() {
            let c = self.centroid_guess();
            for k in 0..COLD_STARTS {
                let theta = -PI + TAU * k as f64 / COLD_STARTS as f64;
                if let Some(fit) = self.gauss_newton(Vector3::new(c.x, c.y, theta))
                    && best.as_ref().is_none_or(|b| fit.1.cost < b.1.cost)
                {
                    best = Some(fit);
                }
            }
        }
        let Some((q, n)) = best else {
            return Err(SolveFailure::Degenerate);
        };
        let chi2 = chi2(&n);
        if chi2 > gate {
            return Err(SolveFailure::Inconsistent);
        }
        let Some(inverse) = n.h.try_inverse() else {
            return Err(SolveFailure::Degenerate);
        };
        Ok(BearingSolution {
            pose: Vector3::new(q.x, q.y, wrap_angle(q.z)),
            covariance: inverse * self.sigma_b2,
            chi2,
            dof,
            observers,
        })
    }
}

/// Whether corner `m` of the counter-clockwise polygon `corners` (world frame) is visible from
/// `p`: at least one of its two edges faces `p` (a convex object hides its far side).
pub fn corner_visible(corners: &[Vector2<f64>], m: usize, p: Vector2<f64>) -> bool {
    let n = corners.len();
    let faces = |a: Vector2<f64>, b: Vector2<f64>| {
        let e = b - a;
        let w = p - a;
        // p strictly to the right of a counter-clockwise edge: outside, facing it.
        e.x * w.y - e.y * w.x < 0.0
    };
    let prev = corners[(m + n - 1) % n];
    let next = corners[(m + 1) % n];
    faces(prev, corners[m]) || faces(corners[m], next)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle() -> Vec<[f64; 2]> {
        (0..3)
            .map(|k| {
                let a = k as f64 * TAU / 3.0;
                [0.3 * a.cos(), 0.3 * a.sin()]
            })
            .collect()
    }

    fn observe(solver: &mut BearingSolver, truth: Vector3<f64>, observers: &[Vector2<f64>]) {
        solver.clear();
        let (s, c) = truth.z.sin_cos();
        let corners: Vec<_> = (0..solver.corner_count())
            .map(|m| {
                let v = solver.corner(m);
                Vector2::new(truth.x + c * v.x - s * v.y, truth.y + s * v.x + c * v.y)
            })
            .collect();
        for (j, p) in observers.iter().enumerate() {
            solver.set_observer(j, *p);
            for (m, corner) in corners.iter().enumerate() {
                if corner_visible(&corners, m, *p) {
                    let d = corner - p;
                    solver.set_bearing(j, m, d.y.atan2(d.x));
                }
            }
        }
    }

    #[test]
    fn noise_free_bearings_give_the_pose_from_a_cold_start() {
        let mut solver = BearingSolver::new(&triangle(), 4, 0.0, 0.0);
        let truth = Vector3::new(0.4, -0.2, 2.5);
        let observers = [
            Vector2::new(1.5, 0.0),
            Vector2::new(-0.8, 1.0),
            Vector2::new(-0.5, -1.3),
        ];
        observe(&mut solver, truth, &observers);
        let sol = solver.solve(None).unwrap();
        assert!((sol.pose - truth).norm() < 1e-10, "{:?}", sol.pose);
        assert!(sol.chi2 < 1e-6);
    }

    #[test]
    fn one_observer_is_not_enough() {
        let mut solver = BearingSolver::new(&triangle(), 4, 0.01, 0.0);
        observe(&mut solver, Vector3::zeros(), &[Vector2::new(1.0, 0.0)]);
        assert_eq!(solver.solve(None), Err(SolveFailure::TooFewMeasurements));
    }

    #[test]
    fn a_far_warm_start_falls_back_to_the_cold_start() {
        let mut solver = BearingSolver::new(&triangle(), 4, 0.001, 0.0);
        let truth = Vector3::new(0.0, 0.0, -1.0);
        let observers = [
            Vector2::new(1.0, 0.2),
            Vector2::new(-0.7, 0.9),
            Vector2::new(-0.6, -1.0),
        ];
        observe(&mut solver, truth, &observers);
        let sol = solver.solve(Some(Vector3::new(0.1, 0.1, 2.0))).unwrap();
        assert!((sol.pose - truth).norm() < 1e-9);
    }

    #[test]
    fn far_corners_are_hidden() {
        let corners = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(0.0, 1.0),
        ];
        let p = Vector2::new(0.5, -3.0);
        let seen: Vec<bool> = (0..4).map(|m| corner_visible(&corners, m, p)).collect();
        assert_eq!(seen, [true, true, false, false]);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        for a in [-10.0, -PI, 0.0, PI, 3.5, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9);
        }
    }
}
