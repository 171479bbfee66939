//! Test-only helpers: a seeded RNG, random convex polygons, the grid flood-fill oracle and a
//! kinematic world with quasi-static pushing.
#![allow(dead_code)]

use caging_core::*;
use glam::DVec2;
use parry2d_f64::math::Pose as PPose;
use parry2d_f64::query;
use parry2d_f64::shape::{Ball, ConvexPolygon as PConvex};
use std::collections::{BinaryHeap, HashSet, VecDeque};

pub struct Rng(u64);
impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    pub fn range(&mut self, lo: usize, hi_incl: usize) -> usize {
        lo + (self.next_u64() % (hi_incl - lo + 1) as u64) as usize
    }
}

/// Random convex polygon: points on a random ellipse, reference point near the centre.
pub fn random_polygon(rng: &mut Rng, scale: f64) -> ConvexPolygon {
    loop {
        let k = rng.range(3, 9);
        let mut angles: Vec<f64> = (0..k)
            .map(|_| rng.uniform(0.0, std::f64::consts::TAU))
            .collect();
        angles.sort_by(f64::total_cmp);
        let (a, b) = (scale * rng.uniform(0.5, 1.0), scale * rng.uniform(0.3, 1.0));
        let rot = DVec2::from_angle(rng.uniform(0.0, 6.3));
        let off = DVec2::new(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)) * scale;
        let v: Vec<DVec2> = angles
            .iter()
            .map(|&t| rot.rotate(DVec2::new(a * t.cos(), b * t.sin())) + off)
            .collect();
        if let Ok(p) = ConvexPolygon::new(v) {
            // Avoid slivers, which make every test degenerate.
            if p.area() > 0.15 * scale * scale && p.contains(DVec2::ZERO) {
                return p;
            }
        }
    }
}

pub fn parry_polygon(v: &[DVec2]) -> PConvex {
    PConvex::from_convex_polyline_unmodified(v.to_vec()).expect("convex")
}

/// Signed clearance between a robot and the object at `x` (negative = penetration).
pub struct Clearance {
    object: PConvex,
    robot: Option<PConvex>,
    radius: f64,
    theta: f64,
}

impl Clearance {
    pub fn new(object: &ConvexPolygon, theta: f64, shape: &RobotShape) -> Self {
        let (robot, radius) = match shape {
            RobotShape::Point => (None, 0.0),
            RobotShape::Disc { radius } => (None, *radius),
            RobotShape::Polygon(p) => (Some(parry_polygon(p.vertices())), 0.0),
        };
        Self {
            object: parry_polygon(object.vertices()),
            robot,
            radius,
            theta,
        }
    }

    pub fn clearance(&self, object_at: DVec2, robot: Pose) -> f64 {
        let po = PPose::new(object_at, self.theta);
        let pr = PPose::new(robot.position, robot.theta);
        let ball = Ball::new(self.radius.max(1e-12));
        let c = match &self.robot {
            Some(r) => query::contact(&pr, r, &po, &self.object, f64::MAX),
            None => query::contact(&pr, &ball, &po, &self.object, f64::MAX),
        };
        c.ok().flatten().map_or(f64::INFINITY, |c| c.dist)
    }

    /// Contact with normal: direction from robot to object, and signed distance.
    pub fn contact(&self, object_at: DVec2, robot: Pose) -> Option<(DVec2, f64)> {
        let po = PPose::new(object_at, self.theta);
        let pr = PPose::new(robot.position, robot.theta);
        let ball = Ball::new(self.radius.max(1e-12));
        let c = match &self.robot {
            Some(r) => query::contact(&pr, r, &po, &self.object, 0.0),
            None => query::contact(&pr, &ball, &po, &self.object, 0.0),
        };
        c.ok().flatten().map(|c| (c.normal1, c.dist))
    }
}

/// Grid flood fill of the object's free translations at its true orientation.
/// A cell is blocked iff some robot penetrates the object placed at the cell centre by more
/// than `inflate` (inflate = +h/√2: only cells wholly inside an obstacle block, so any true
/// escape is found; inflate = −h/√2: any cell touching an obstacle blocks, so a true cage is
/// never missed). Returns true if the object can escape beyond all obstacles.
/// How far from the object's position `q` a flood fill must reach to be beyond every robot:
/// the farthest robot, the object's and a robot's bounding radii, and two cells.
fn grid_reach(
    object: &ConvexPolygon,
    q: DVec2,
    robots: &[Pose],
    shape: &RobotShape,
    h: f64,
) -> f64 {
    let robot_radius = match shape {
        RobotShape::Point => 0.0,
        RobotShape::Disc { radius } => *radius,
        RobotShape::Polygon(p) => p.circumradius(),
    };
    robots
        .iter()
        .map(|r| (r.position - q).length())
        .fold(0.0, f64::max)
        + object.circumradius()
        + robot_radius
        + 2.0 * h
}

pub fn flood_escapes(
    object: &ConvexPolygon,
    object_pose: Pose,
    robots: &[Pose],
    shape: &RobotShape,
    h: f64,
    conservative: bool,
) -> bool {
    let cl = Clearance::new(object, object_pose.theta, shape);
    let q = object_pose.position;
    let reach = grid_reach(object, q, robots, shape, h);
    let half = (reach / h).ceil() as i64 + 1;
    let side = (2 * half + 1) as usize;
    let inflate = if conservative {
        h * std::f64::consts::FRAC_1_SQRT_2
    } else {
        -h * std::f64::consts::FRAC_1_SQRT_2
    };
    let mut seen = vec![false; side * side];
    let idx = |i: i64, j: i64| ((i + half) as usize) * side + (j + half) as usize;
    let blocked = |i: i64, j: i64| {
        let x = q + DVec2::new(i as f64, j as f64) * h;
        robots.iter().any(|&r| cl.clearance(x, r) < -inflate)
    };
    let mut queue = VecDeque::new();
    seen[idx(0, 0)] = true;
    queue.push_back((0i64, 0i64));
    while let Some((i, j)) = queue.pop_front() {
        if ((i * i + j * j) as f64).sqrt() * h > reach {
            return true;
        }
        for (di, dj) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let (a, b) = (i + di, j + dj);
            if a.abs() > half || b.abs() > half {
                return true;
            }
            let k = idx(a, b);
            if !seen[k] {
                seen[k] = true;
                if !blocked(a, b) {
                    queue.push_back((a, b));
                }
            }
        }
    }
    false
}

/// Signed clearance between a robot and the object at any pose (negative = penetration
/// depth), independent of caging_core's geometry (parry2d).
pub struct PoseClearance {
    object: PConvex,
    robot: Option<PConvex>,
    radius: f64,
}

impl PoseClearance {
    pub fn new(object: &ConvexPolygon, shape: &RobotShape) -> Self {
        let (robot, radius) = match shape {
            RobotShape::Point => (None, 1e-12),
            RobotShape::Disc { radius } => (None, *radius),
            RobotShape::Polygon(p) => (Some(parry_polygon(p.vertices())), 0.0),
        };
        Self {
            object: parry_polygon(object.vertices()),
            robot,
            radius,
        }
    }

    pub fn clearance(&self, object_at: Pose, robot: Pose) -> f64 {
        let po = PPose::new(object_at.position, object_at.theta);
        let pr = PPose::new(robot.position, robot.theta);
        let c = match &self.robot {
            Some(r) => query::contact(&pr, r, &po, &self.object, f64::MAX),
            None => query::contact(&pr, &Ball::new(self.radius), &po, &self.object, f64::MAX),
        };
        c.ok().flatten().map_or(f64::INFINITY, |c| c.dist)
    }

    /// Contact of the object at `object_at` with a robot, if within `prediction`: the unit
    /// normal from robot to object, the signed distance and the contact point on the object.
    pub fn contact(
        &self,
        object_at: Pose,
        robot: Pose,
        prediction: f64,
    ) -> Option<(DVec2, f64, DVec2)> {
        let po = PPose::new(object_at.position, object_at.theta);
        let pr = PPose::new(robot.position, robot.theta);
        let c = match &self.robot {
            Some(r) => query::contact(&pr, r, &po, &self.object, prediction),
            None => query::contact(&pr, &Ball::new(self.radius), &po, &self.object, prediction),
        };
        c.ok().flatten().map(|c| (c.normal1, c.dist, c.point2))
    }
}

/// Brute-force SE(2) reference: flood fill of a sampled (x, y, θ) grid (steps `h` metres and
/// 2π/`turns`), 26-connected, θ wrapping. Within a cell every body point is within
/// m = h/√2 + 2ρ·sin(hθ/4) of its place at the cell centre. A cell blocks when
/// the object at its centre penetrates a robot by more than m (`conservative`: every true
/// escape is found, so "no escape" certifies a cage), or comes closer than m (not
/// `conservative`: a path of free cells is a true escape, so "escape" certifies one).
/// Searches farthest-first so escapes are found without filling the plane. Returns whether
/// the object reaches beyond every robot.
pub fn flood_escapes_se2(
    object: &ConvexPolygon,
    object_pose: Pose,
    robots: &[Pose],
    shape: &RobotShape,
    h: f64,
    turns: usize,
    conservative: bool,
) -> bool {
    let q = object_pose.position;
    let rho = object.circumradius();
    let ht = std::f64::consts::TAU / turns as f64;
    let m = h * std::f64::consts::FRAC_1_SQRT_2 + 2.0 * rho * (ht / 4.0).sin();
    let reach = grid_reach(object, q, robots, shape, h);
    let cl = PoseClearance::new(object, shape);
    let blocked = |i: i64, j: i64, k: i64| {
        let at = Pose::new(
            q + DVec2::new(i as f64, j as f64) * h,
            object_pose.theta + k as f64 * ht,
        );
        robots.iter().any(|&r| {
            let c = cl.clearance(at, r);
            if conservative { c < -m } else { c < m }
        })
    };
    let wrap = |k: i64| k.rem_euclid(turns as i64);
    let mut seen: HashSet<(i64, i64, i64)> = HashSet::new();
    let mut heap = BinaryHeap::new();
    seen.insert((0, 0, 0));
    if blocked(0, 0, 0) && !conservative {
        return false;
    }
    heap.push((0i64, 0i64, 0i64, 0i64));
    while let Some((_, i, j, k)) = heap.pop() {
        if ((i * i + j * j) as f64).sqrt() * h > reach {
            return true;
        }
        for di in -1..=1 {
            for dj in -1..=1 {
                for dk in -1..=1 {
                    let cell = (i + di, j + dj, wrap(k + dk));
                    if seen.insert(cell) && !blocked(cell.0, cell.1, cell.2) {
                        heap.push((cell.0 * cell.0 + cell.1 * cell.1, cell.0, cell.1, cell.2));
                    }
                }
            }
        }
    }
    false
}

/// Kinematic world: holonomic or unicycle robots, an object pushed quasi-statically that
/// translates and turns.
pub struct World {
    pub object: ConvexPolygon,
    pub object_pose: Pose,
    pub shape: RobotShape,
    pub robots: Vec<Pose>,
    /// Passive bodies (dead robots): the object pushes them instead of being pushed.
    pub passive: Vec<bool>,
    /// Turn per unit of push: a push of depth d along n at lever arm a (contact point minus
    /// the object's reference point) turns the object by `spin`·(a × n)·d/ρ². 0: it only
    /// translates.
    pub spin: f64,
    /// The object does not move (wedged, or too heavy to push): robots pressing on it are
    /// pushed back out instead.
    pub pinned: bool,
    clearance: PoseClearance,
}

/// The kinematic world's default `spin`: a push at the object's rim turns it by about as
/// many radians as it moves it in circumradii.
pub const DEFAULT_SPIN: f64 = 1.0;

impl World {
    pub fn new(
        object: ConvexPolygon,
        object_pose: Pose,
        shape: RobotShape,
        robots: Vec<Pose>,
    ) -> Self {
        let clearance = PoseClearance::new(&object, &shape);
        let passive = vec![false; robots.len()];
        Self {
            passive,
            spin: DEFAULT_SPIN,
            pinned: false,
            object,
            object_pose,
            shape,
            robots,
            clearance,
        }
    }

    pub fn apply(&mut self, k: usize, cmd: &Command, dt: f64) {
        let r = &mut self.robots[k];
        match *cmd {
            Command::Velocity(v) => r.position += v * dt,
            Command::Unicycle { v, omega } => {
                r.position += DVec2::from_angle(r.theta) * v * dt;
                r.theta += omega * dt;
            }
        }
    }

    /// The object moves only when a robot overlaps it: by the smallest translation that
    /// removes the overlap, and, pushed off its reference point, by a turn that moves the
    /// contact point along the push too (a few Gauss-Seidel sweeps over the robots). A pinned
    /// object pushes every robot out instead, as it pushes passive bodies.
    pub fn push(&mut self) {
        let rho2 = self.object.circumradius().powi(2).max(1e-12);
        let sweeps = if self.pinned { 0 } else { 200 };
        for _ in 0..sweeps {
            let mut moved = false;
            for k in 0..self.robots.len() {
                if self.passive[k] {
                    continue;
                }
                if let Some((n, dist, at)) =
                    self.clearance
                        .contact(self.object_pose, self.robots[k], 0.0)
                    && dist < 0.0
                {
                    let depth = -dist + 1e-6;
                    let arm = at - self.object_pose.position;
                    self.object_pose.position += n * depth;
                    // The contact point turns at arm × n per radian: along n, away from the robot.
                    self.object_pose.theta += self.spin * arm.perp_dot(n) * depth / rho2;
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        for k in 0..self.robots.len() {
            if (self.passive[k] || self.pinned)
                && let Some((n, dist, _)) =
                    self.clearance
                        .contact(self.object_pose, self.robots[k], 0.0)
                && dist < 0.0
            {
                self.robots[k].position -= n * (-dist + 1e-6);
            }
        }
    }

    /// The truth, with bodies the push leaves overlapping the object (by a rounding error, or
    /// a robot squeezing it against another) taken as touching it: the object is eroded by the
    /// deepest overlap, which only shrinks C-obstacles (never optimistic) and, unlike eroding
    /// the bodies as the launcher's monitor does, works for point robots too.
    pub fn caged(&self) -> bool {
        let footprints: Vec<Vec<DVec2>> = self
            .robots
            .iter()
            .map(|&p| truth::footprint(&self.shape, p))
            .collect();
        let object_world = self
            .object
            .transformed(self.object_pose.position, self.object_pose.theta);
        let depth = footprints
            .iter()
            .map(|f| truth::penetration_depth(f, &object_world))
            .fold(0.0, f64::max);
        let eroded = (depth > 0.0)
            .then(|| ConvexPolygon::new(truth::eroded(self.object.vertices(), depth * 1.01 + 1e-9)))
            .and_then(Result::ok);
        let object = eroded.as_ref().unwrap_or(&self.object);
        truth::object_caged_footprints(object, self.object_pose, &footprints)
    }

    pub fn input_for(
        &self,
        k: usize,
        alive: &[bool],
        team_closed: bool,
        delta: f64,
    ) -> ControlInput {
        let mut input = ControlInput {
            own_index: k,
            own: self.robots[k],
            object: ObjectEstimate {
                position: self.object_pose.position,
                theta: self.object_pose.theta,
                delta,
            },
            inputs_valid: true,
            team_closed,
            ..Default::default()
        };
        for (j, r) in self.robots.iter().enumerate() {
            input.teammates[j] = *r;
            input.valid[j] = alive[j];
        }
        input
    }
}
