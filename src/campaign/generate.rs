//! The campaign's scenario distribution: trial k of seed S is drawn from its own stream, so it
//! does not depend on how many trials the campaign has, and every draw is a [`Scenario`] that
//! resolves.

use std::f64::consts::{PI, TAU};
use std::ops::RangeInclusive;

use caging_core::{ConvexPolygon, Kinematics, RobotShape, truth};
use caging_runtime::scenario::{PerceptionMode, ShapeSpec, StartSpec};
use caging_runtime::{Scenario, ScenarioError};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Largest position noise σ (m) of the distribution.
pub const MAX_POSITION_STD_M: f64 = 0.01;
/// Largest orientation noise σ (rad), pose mode.
pub const MAX_ORIENTATION_STD_RAD: f64 = 0.05;
/// Largest bearing noise σ (rad), bearings mode: 1 cm at 1 m, as the position bound.
pub const MAX_BEARING_STD_RAD: f64 = 0.01;
/// Largest dropout probability.
pub const MAX_DROPOUT: f64 = 0.2;
/// Largest aspect (diameter over least width) of a thin object.
pub const MAX_ASPECT: f64 = 10.0;
/// Teams larger than this run their agents at 10 ms periods (2 ms budgets) instead of 5 ms.
pub const LARGE_TEAM: usize = 16;
/// Gap kept between the object and the witness ring of robots (m).
const WITNESS_STANDOFF_M: f64 = 0.05;
/// Object orientations (rad, about the start) at which the witness ring must cage it.
const WITNESS_THETAS: [f64; 3] = [-0.05, 0.0, 0.05];
/// Scale steps tried before an object is drawn again.
const MAX_ENLARGEMENTS: u32 = 16;
const MAX_OBJECT_DRAWS: u32 = 64;
const MAX_START_FIXES: u32 = 12;

/// The distribution, as `caging campaign --help` documents it.
pub const DISTRIBUTION_HELP: &str = "\
Distribution (trial k of seed S has its own random stream: the first trials of a larger
campaign with the same seed are the same scenarios):
  robots     n log-uniform in --robots (default 3..=64), holonomic or differential drive (1/2
             each); footprint a disc of radius 0.05-0.12 m or a rectangle 0.12-0.24 m long and
             0.5-1 times as wide (1/2 each)
  object     1/3 regular polygon (3-12 sides), 1/3 random convex polygon (3-12 vertices on an
             ellipse of aspect 1-3), 1/3 thin random convex polygon (aspect 3-10); its size is
             the smallest at which n robots fit around it 0.3-1 robot diameters apart, enlarged
             until n robots evenly spaced 5 cm off it cage it (caging-core's exact test, at
             its start orientation and +-0.05 rad), and further (x1.15 at a time) while the
             derived margins have no room for the perception noise; objects no scale makes
             cageable are drawn again; mass 4 kg/m^2 (0.5-10 kg)
  perception bearings or pose mode (1/2 each); noise level u uniform in [0, 1]: position
             sigma u*1 cm, orientation sigma u*0.05 rad (pose), bearing sigma u*0.01 rad
             (bearings); dropout probability uniform in [0, 0.2]
  starts     spread (a jittered circle about the object) or clustered (an arc of 60-150
             degrees on one side), 0.3-0.8 m beyond the object, widened until no two robots
             are closer than 0.1 m; a start that still overlaps is widened again (counted)
  goal       1-2.5 m away in a uniform direction, tolerance 0.1 m
  time limit 60 s + 20 s per metre to the goal + 5 s per metre of approach + two stuck
             windows (each 2 pi slot radius / k1), so `stuck` comes before the limit
             (or --time-limit)
  agents     5 ms periods; teams of more than 16 at 10 ms (2 ms budgets), as large-32.toml
  controller every key at its default (the margins are the controller's to derive)";

/// Stable across crate versions (the campaign's seeds must keep meaning the same scenarios):
/// SplitMix64, as small as the start jitter's generator in caging-runtime.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// The stream of trial `index` of campaign `seed`.
    pub fn for_trial(seed: u64, index: u64) -> Self {
        let mut rng = Self(seed);
        let mixed = rng.next_u64() ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
        Self(mixed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    pub fn log_uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.uniform(lo.ln(), hi.ln()).exp()
    }

    /// Uniform over the integers of `range`.
    pub fn integer(&mut self, range: RangeInclusive<usize>) -> usize {
        let span = (range.end() - range.start() + 1) as u64;
        range.start() + (self.next_u64() % span) as usize
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    Regular,
    Convex,
    Thin,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FootprintKind {
    Disc,
    Rectangle,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartKind {
    Spread,
    Clustered,
}

/// What had to be drawn again or fixed up to make the draw valid.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fixups {
    /// Scale steps (×1.15) until the team cages the object.
    pub object_enlarged: u32,
    /// Objects no scale made cageable, drawn again.
    pub object_redrawn: u32,
    /// Start radius widenings (×1.2) after `resolve` found bodies overlapping.
    pub starts_widened: u32,
    /// Scale steps (×1.15) after `resolve` found no room for the derived margins.
    #[serde(default)]
    pub object_enlarged_for_margins: u32,
}

impl Fixups {
    pub fn add(&mut self, other: &Fixups) {
        self.object_enlarged += other.object_enlarged;
        self.object_redrawn += other.object_redrawn;
        self.starts_widened += other.starts_widened;
        self.object_enlarged_for_margins += other.object_enlarged_for_margins;
    }
}

/// The drawn values of one trial, for campaign.json and the plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialParams {
    pub robots: usize,
    pub object: ObjectKind,
    pub object_vertices: usize,
    /// Diameter over least width.
    pub aspect: f64,
    pub object_circumradius_m: f64,
    pub object_min_width_m: f64,
    pub footprint: FootprintKind,
    /// Circumradius of the footprint (m).
    pub footprint_radius_m: f64,
    pub kinematics: Kinematics,
    pub perception: PerceptionMode,
    /// u in [0, 1]: every noise σ is u times its maximum.
    pub noise_level: f64,
    pub dropout_probability: f64,
    pub start: StartKind,
    pub goal_distance_m: f64,
    pub time_limit_s: f64,
    pub fixups: Fixups,
}

impl std::fmt::Display for TrialParams {
    /// One line for the campaign's progress and each trial's TOML header.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "n={} {:?}-{} (aspect {:.2}) {:?} {:?} {:?} u={:.2} drop={:.3} {:?} start",
            self.robots,
            self.object,
            self.object_vertices,
            self.aspect,
            self.footprint,
            self.kinematics,
            self.perception,
            self.noise_level,
            self.dropout_probability,
            self.start,
        )
    }
}

/// One generated trial.
#[derive(Debug, Clone)]
pub struct Draw {
    pub scenario: Scenario,
    pub params: TrialParams,
}

#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("trial {index}: no cageable object in {MAX_OBJECT_DRAWS} draws")]
    NoCageableObject { index: u64 },
    #[error("trial {index}: the generated scenario does not resolve")]
    Unresolvable {
        index: u64,
        #[source]
        source: ScenarioError,
    },
}

/// The parameters of the distribution a campaign may change.
#[derive(Debug, Clone)]
pub struct Distribution {
    pub robots: RangeInclusive<usize>,
    /// Replaces the derived time limit of every trial.
    pub time_limit_s: Option<f64>,
}

/// The template every draw starts from: keys the campaign does not draw keep their defaults
/// (and any key a later version adds gets its default too).
const BASE: &str = r#"
name = "campaign"
[object]
shape = { kind = "regular", sides = 4, circumradius_m = 0.3 }
[goal]
x = 1.0
y = 0.0
[robots]
count = 4
footprint = { kind = "disc", radius_m = 0.08 }
start = { pattern = "circle", radius_m = 1.0 }
"#;

/// Trial `index` of campaign `seed`.
pub fn draw(seed: u64, index: u64, dist: &Distribution) -> Result<Draw, GenerateError> {
    let mut rng = Rng::for_trial(seed, index);
    let mut fixups = Fixups::default();
    let (lo, hi) = (*dist.robots.start(), *dist.robots.end());
    let n = (rng.log_uniform(lo as f64, hi as f64 + 1.0).floor() as usize).clamp(lo, hi);

    let (footprint_kind, footprint, robot_shape, r_c) = if rng.chance(0.5) {
        let r = round_mm(rng.uniform(0.05, 0.12));
        (
            FootprintKind::Disc,
            ShapeSpec::Disc { radius_m: r },
            RobotShape::Disc { radius: r },
            r,
        )
    } else {
        let length = round_mm(rng.uniform(0.12, 0.24));
        let width = round_mm(length * rng.uniform(0.5, 1.0));
        let polygon = ConvexPolygon::rectangle(length, width).expect("positive sides");
        (
            FootprintKind::Rectangle,
            ShapeSpec::Rectangle {
                length_m: length,
                width_m: width,
            },
            RobotShape::Polygon(polygon),
            (0.5 * length).hypot(0.5 * width),
        )
    };
    let kinematics = if rng.chance(0.5) {
        Kinematics::Holonomic
    } else {
        Kinematics::DifferentialDrive
    };

    // The object: a unit shape, then the smallest scale that fits the team, enlarged until
    // the team can cage it.
    let spacing = rng.uniform(0.3, 1.0);
    let (object_kind, object, shape) = loop {
        let (kind, unit) = unit_object(&mut rng);
        let perimeter = perimeter(unit.vertices());
        let ring_needed = n as f64 * 2.0 * r_c * (1.0 + spacing);
        let ring_at_unit = TAU * (r_c + WITNESS_STANDOFF_M);
        let mut scale = ((ring_needed - ring_at_unit) / perimeter)
            .max((0.15_f64).max(1.5 * r_c) / unit.circumradius());
        let mut enlarged = 0;
        let found = loop {
            let (spec, polygon) = scaled(kind, &unit, scale);
            if cageable(&polygon, n, &robot_shape, r_c) {
                break Some((spec, polygon));
            }
            if enlarged == MAX_ENLARGEMENTS {
                break None;
            }
            enlarged += 1;
            scale *= 1.15;
        };
        fixups.object_enlarged += enlarged;
        if let Some((spec, polygon)) = found {
            break (kind, polygon, spec);
        }
        fixups.object_redrawn += 1;
        if fixups.object_redrawn >= MAX_OBJECT_DRAWS {
            return Err(GenerateError::NoCageableObject { index });
        }
    };

    let perception = if rng.chance(0.5) {
        PerceptionMode::Bearings
    } else {
        PerceptionMode::Pose
    };
    let noise_level = rng.unit();
    let dropout = round_to(rng.uniform(0.0, MAX_DROPOUT), 1e-3);

    let circumradius = object.circumradius();
    let start_kind = if rng.chance(0.5) {
        StartKind::Spread
    } else {
        StartKind::Clustered
    };
    let beyond = rng.uniform(0.3, 0.8);
    let start = match start_kind {
        StartKind::Spread => {
            // Neighbours on the circle at least 0.1 m apart, jitter included.
            let radius = (circumradius + r_c + beyond).max((r_c + 0.1) / (PI / n as f64).sin());
            let chord = 2.0 * radius * (PI / n as f64).sin();
            StartSpec::Circle {
                radius_m: round_mm(radius),
                jitter_m: round_mm(rng.uniform(0.0, 0.1).min(0.2 * (chord - 2.0 * r_c))),
            }
        }
        StartKind::Clustered => {
            let span = rng.uniform(60.0, 150.0);
            let from = rng.uniform(0.0, 360.0);
            let step = (span / (n - 1) as f64).to_radians();
            let radius = (circumradius + r_c + beyond).max((r_c + 0.05) / (0.5 * step).sin());
            StartSpec::Arc {
                radius_m: round_mm(radius),
                from_deg: round_to(from, 0.1),
                to_deg: round_to(from + span, 0.1),
            }
        }
    };
    let start_radius = start_radius(&start);

    let goal_angle = rng.uniform(0.0, TAU);
    let goal_distance = rng.uniform(1.0, 2.5);
    let time_limit = dist.time_limit_s.unwrap_or_else(|| {
        (60.0 + 20.0 * goal_distance + 5.0 * (start_radius - circumradius)).round()
    });

    let mut s = Scenario::from_toml(BASE, "the campaign's template").expect("the template parses");
    s.name = format!("campaign-{seed}-{index:03}");
    s.description = format!("caging campaign --seed {seed}, trial {index}");
    s.seed = rng.next_u64() >> 32;
    s.time_limit_s = time_limit;
    s.object.shape = shape;
    s.object.mass_kg = round_to((4.0 * object.area()).clamp(0.5, 10.0), 0.01);
    s.goal.x = round_mm(goal_distance * goal_angle.cos());
    s.goal.y = round_mm(goal_distance * goal_angle.sin());
    s.goal.tolerance_m = 0.1;
    s.robots.count = n;
    s.robots.footprint = footprint;
    s.robots.kinematics = kinematics;
    if n > LARGE_TEAM {
        // As scenarios/large-32.toml: big teams run their loops at half the rate, which
        // halves a lockstep trial's work.
        s.agents.period_ms = 10.0;
        s.agents.budget_ms = 2.0;
    }
    let p = &mut s.perception;
    p.mode = perception;
    p.position_std_m = round_to(noise_level * MAX_POSITION_STD_M, 1e-5);
    p.orientation_std_rad = round_to(noise_level * MAX_ORIENTATION_STD_RAD, 1e-5);
    p.bearing_std_rad = round_to(noise_level * MAX_BEARING_STD_RAD, 1e-5);
    p.dropout_probability = dropout;

    let min_width = min_width(object.vertices());
    let params = TrialParams {
        robots: n,
        object: object_kind,
        object_vertices: object.vertices().len(),
        aspect: diameter(object.vertices()) / min_width,
        object_circumradius_m: circumradius,
        object_min_width_m: min_width,
        footprint: footprint_kind,
        footprint_radius_m: r_c,
        kinematics,
        perception,
        noise_level,
        dropout_probability: dropout,
        start: start_kind,
        goal_distance_m: goal_distance,
        time_limit_s: time_limit,
        fixups,
    };
    // Starts that still overlap (a rectangle's corner, jitter) are widened.
    let mut d = widen_until_resolved(s, params, start, index)?;
    if dist.time_limit_s.is_none() {
        // A team that stops getting anywhere ends `stuck` one stuck window after its last
        // progress; two windows beyond approach and transport leave room for that verdict
        // instead of a plain timeout (a 42-disc team's window is over a minute).
        let resolved = d
            .scenario
            .resolve()
            .map_err(|source| GenerateError::Unresolvable { index, source })?;
        let window = crate::outcome::StuckWatch::for_scenario(&resolved).window_s();
        let limit = (d.scenario.time_limit_s + 2.0 * window).round();
        d.scenario.time_limit_s = limit;
        d.params.time_limit_s = limit;
    }
    Ok(d)
}

/// Widens the start until the scenario resolves (counted), or gives up.
fn widen_until_resolved(
    mut s: Scenario,
    mut params: TrialParams,
    mut start: StartSpec,
    index: u64,
) -> Result<Draw, GenerateError> {
    loop {
        s.robots.start = start.clone();
        match s.resolve() {
            Ok(_) => {
                return Ok(Draw {
                    scenario: s,
                    params,
                });
            }
            Err(ScenarioError::StartOverlap { .. })
                if params.fixups.starts_widened < MAX_START_FIXES =>
            {
                widen(&mut start);
                params.fixups.starts_widened += 1;
            }
            // The derived band has no room between the touching value and the pair's
            // error (a thin object under strong noise): a wider object gives it room.
            Err(ScenarioError::Margins { .. })
                if params.fixups.object_enlarged_for_margins < MAX_ENLARGEMENTS =>
            {
                enlarge(&mut s.object.shape, 1.15);
                params.fixups.object_enlarged_for_margins += 1;
            }
            Err(source) => return Err(GenerateError::Unresolvable { index, source }),
        }
    }
}

/// Scales an object's shape about its reference point (rounded as `scaled` writes it).
fn enlarge(shape: &mut ShapeSpec, factor: f64) {
    match shape {
        ShapeSpec::Regular { circumradius_m, .. } => {
            *circumradius_m = round_to(*circumradius_m * factor, 1e-4);
        }
        ShapeSpec::Polygon { vertices } => {
            for v in vertices {
                *v = [round_to(v[0] * factor, 1e-4), round_to(v[1] * factor, 1e-4)];
            }
        }
        ShapeSpec::Rectangle { length_m, width_m } => {
            *length_m = round_to(*length_m * factor, 1e-4);
            *width_m = round_to(*width_m * factor, 1e-4);
        }
        ShapeSpec::Disc { radius_m } => *radius_m = round_to(*radius_m * factor, 1e-4),
    }
}

fn widen(start: &mut StartSpec) {
    match start {
        StartSpec::Circle { radius_m, .. } | StartSpec::Arc { radius_m, .. } => {
            *radius_m = round_mm(*radius_m * 1.2);
        }
        StartSpec::Poses { .. } => {}
    }
}

fn start_radius(start: &StartSpec) -> f64 {
    match start {
        StartSpec::Circle { radius_m, .. } | StartSpec::Arc { radius_m, .. } => *radius_m,
        StartSpec::Poses { .. } => 0.0,
    }
}

/// `v` to the nearest multiple of `step` (a power of ten), as the shortest decimal: the TOML
/// then reads 0.1556, not 0.15560000000000002.
fn round_to(v: f64, step: f64) -> f64 {
    let places = (-step.log10()).round().max(0.0) as usize;
    format!("{v:.places$}").parse().unwrap_or(v)
}

fn round_mm(v: f64) -> f64 {
    round_to(v, 1e-3)
}

/// A shape of circumradius about 1 about its centroid.
fn unit_object(rng: &mut Rng) -> (ObjectKind, ConvexPolygon) {
    let kind = match rng.integer(0..=2) {
        0 => ObjectKind::Regular,
        1 => ObjectKind::Convex,
        _ => ObjectKind::Thin,
    };
    if kind == ObjectKind::Regular {
        let sides = rng.integer(3..=12);
        return (
            kind,
            ConvexPolygon::regular(sides, 1.0).expect("3 to 12 sides"),
        );
    }
    let draw_aspect = |rng: &mut Rng| match kind {
        ObjectKind::Thin => rng.log_uniform(3.0, MAX_ASPECT),
        _ => rng.log_uniform(1.0, 3.0),
    };
    let mut aspect = draw_aspect(rng);
    loop {
        let k = rng.integer(3..=12);
        let turn = rng.uniform(0.0, TAU);
        let step = TAU / k as f64;
        let points: Vec<DVec2> = (0..k)
            .map(|i| {
                // Jitter below half a step keeps the angles in order: a convex polygon.
                let a = i as f64 * step + rng.uniform(-0.35, 0.35) * step;
                DVec2::from_angle(turn).rotate(DVec2::new(a.cos(), a.sin() / aspect))
            })
            .collect();
        let Ok(polygon) = ConvexPolygon::new(points.clone()) else {
            continue;
        };
        // Vertices on an ellipse of axis ratio a make a polygon whose own aspect (diameter
        // over least width) can exceed a (13.7 in seed 2029's trial 24, drawn at a ≤ 10): a
        // thin one beyond MAX_ASPECT is drawn again, so the distribution keeps to its
        // documented range.
        let v = polygon.vertices();
        if kind == ObjectKind::Thin && diameter(v) / min_width(v) > MAX_ASPECT {
            aspect = draw_aspect(rng);
            continue;
        }
        // The reference point at the centroid, inside whatever the angles did.
        let c = polygon.centroid();
        if let Ok(centred) = ConvexPolygon::new(points.iter().map(|p| *p - c).collect()) {
            return (kind, centred);
        }
    }
}

/// The unit shape at `scale`, as the scenario writes it (rounded to 0.1 mm) and as resolved.
fn scaled(kind: ObjectKind, unit: &ConvexPolygon, scale: f64) -> (ShapeSpec, ConvexPolygon) {
    if kind == ObjectKind::Regular {
        let spec = ShapeSpec::Regular {
            sides: unit.vertices().len(),
            circumradius_m: round_to(scale, 1e-4),
        };
        let polygon = ConvexPolygon::regular(unit.vertices().len(), round_to(scale, 1e-4))
            .expect("positive circumradius");
        return (spec, polygon);
    }
    let vertices: Vec<[f64; 2]> = unit
        .vertices()
        .iter()
        .map(|v| [round_to(v.x * scale, 1e-4), round_to(v.y * scale, 1e-4)])
        .collect();
    let polygon = ConvexPolygon::new(vertices.iter().map(|v| DVec2::new(v[0], v[1])).collect())
        // Rounding 0.1 mm cannot make a polygon this size non-convex unless a corner is
        // within 0.1 mm of straight; then the unscaled one is used as is.
        .unwrap_or_else(|_| unit.clone());
    (ShapeSpec::Polygon { vertices }, polygon)
}

fn perimeter(v: &[DVec2]) -> f64 {
    (0..v.len())
        .map(|i| v[i].distance(v[(i + 1) % v.len()]))
        .sum()
}

fn diameter(v: &[DVec2]) -> f64 {
    v.iter()
        .flat_map(|a| v.iter().map(move |b| a.distance(*b)))
        .fold(0.0, f64::max)
}

/// Least width of a convex polygon: over its edges, the farthest vertex from the edge's line.
pub fn min_width(v: &[DVec2]) -> f64 {
    (0..v.len())
        .map(|i| {
            let a = v[i];
            let e = (v[(i + 1) % v.len()] - a).normalize();
            v.iter()
                .map(|p| (e.x * (p.y - a.y) - e.y * (p.x - a.x)).abs())
                .fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Points along the object's outline offset outwards by `d`, densely (edges and corner arcs).
fn offset_outline(v: &[DVec2], d: f64) -> Vec<DVec2> {
    let m = v.len();
    let normal = |i: usize| {
        let e = v[(i + 1) % m] - v[i];
        DVec2::new(e.y, -e.x).normalize()
    };
    let mut out = Vec::new();
    for i in 0..m {
        let n0 = normal((i + m - 1) % m);
        let n1 = normal(i);
        // The corner's arc from the previous edge's normal to this edge's.
        let (a0, mut a1) = (n0.y.atan2(n0.x), n1.y.atan2(n1.x));
        if a1 < a0 {
            a1 += TAU;
        }
        let steps = ((a1 - a0) / 0.05).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let a = a0 + (a1 - a0) * s as f64 / steps as f64;
            out.push(v[i] + DVec2::from_angle(a) * d);
        }
        // The edge, sampled so that arc-length placement is accurate.
        let (p, q) = (v[i] + n1 * d, v[(i + 1) % m] + n1 * d);
        let pieces = (p.distance(q) / 0.02).ceil().max(1.0) as usize;
        for s in 1..pieces {
            out.push(p.lerp(q, s as f64 / pieces as f64));
        }
    }
    out
}

/// `count` points evenly spaced by arc length along a closed polyline, the first `phase` (0-1)
/// of a spacing along.
fn evenly_spaced(outline: &[DVec2], count: usize, phase: f64) -> Vec<DVec2> {
    let m = outline.len();
    let mut cumulative = Vec::with_capacity(m + 1);
    cumulative.push(0.0);
    for i in 0..m {
        let l = cumulative[i] + outline[i].distance(outline[(i + 1) % m]);
        cumulative.push(l);
    }
    let total = cumulative[m];
    let mut segment = 0;
    (0..count)
        .map(|k| {
            let s = (k as f64 + phase) * total / count as f64;
            while segment + 1 < m && cumulative[segment + 1] < s {
                segment += 1;
            }
            let (a, b) = (outline[segment], outline[(segment + 1) % m]);
            let len = cumulative[segment + 1] - cumulative[segment];
            let t = if len > 0.0 {
                (s - cumulative[segment]) / len
            } else {
                0.0
            };
            a.lerp(b, t.clamp(0.0, 1.0))
        })
        .collect()
}

/// Whether `n` robots evenly spaced around the object, [`WITNESS_STANDOFF_M`] off it and clear
/// of each other, cage it (caging-core's exact test) at every orientation of
/// [`WITNESS_THETAS`], for some phase of the spacing: proof that the team can cage it.
pub fn cageable(object: &ConvexPolygon, n: usize, shape: &RobotShape, r_c: f64) -> bool {
    let outline = offset_outline(object.vertices(), r_c + WITNESS_STANDOFF_M);
    (0..8).any(|phase| {
        let centres = evenly_spaced(&outline, n, phase as f64 / 8.0);
        let clear = (0..n).all(|k| centres[k].distance(centres[(k + 1) % n]) > 2.0 * r_c + 1e-3);
        if !clear {
            return false;
        }
        let footprints: Vec<Vec<DVec2>> = centres
            .iter()
            .map(|c| {
                let facing = (-*c).y.atan2(-c.x);
                truth::footprint(shape, caging_core::Pose::new(*c, facing))
            })
            .collect();
        WITNESS_THETAS.iter().all(|&theta| {
            // The object at its start position, turned by θ from its start orientation.
            truth::object_caged_footprints(
                object,
                caging_core::Pose::new(DVec2::ZERO, theta),
                &footprints,
            )
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn full() -> Distribution {
        Distribution {
            robots: 3..=64,
            time_limit_s: None,
        }
    }

    #[test]
    fn thin_objects_keep_to_the_documented_aspect() {
        // Seed 2029's trial 24 and seed 2031's trial 69 drew thin objects of aspect 13.7 and
        // 12.6 before the redraw.
        let mut thin = vec![
            draw(2029, 24, &full()).unwrap(),
            draw(2031, 69, &full()).unwrap(),
        ];
        thin.extend((0..300).map(|k| draw(11, k, &full()).unwrap()));
        thin.retain(|d| d.params.object == ObjectKind::Thin);
        assert!(thin.len() > 50, "{} thin draws", thin.len());
        for d in &thin {
            // 0.1 % for the 0.1 mm rounding of the scenario's vertices.
            assert!(
                d.params.aspect <= MAX_ASPECT * 1.001,
                "aspect {}",
                d.params.aspect
            );
        }
        // A draw within the range is the one it always was (seed 2028's first trial).
        assert!((draw(2028, 0, &full()).unwrap().params.aspect - 7.136).abs() < 1e-3);
    }

    #[test]
    fn a_derived_time_limit_leaves_two_stuck_windows_beyond_approach_and_transport() {
        let mut largest_window: f64 = 0.0;
        for index in 0..40 {
            let d = draw(2026, index, &full()).expect("a draw");
            let resolved = d.scenario.resolve().expect("resolves");
            let window = crate::outcome::StuckWatch::for_scenario(&resolved).window_s();
            largest_window = largest_window.max(window);
            assert!(
                d.scenario.time_limit_s >= 60.0 + 2.0 * window - 0.5,
                "trial {index}: limit {} s, window {window} s",
                d.scenario.time_limit_s
            );
            assert_eq!(d.params.time_limit_s, d.scenario.time_limit_s);
        }
        // The distribution holds teams whose window alone is over a minute.
        assert!(largest_window > 60.0, "{largest_window}");
    }

    #[test]
    fn an_explicit_time_limit_is_kept_as_given() {
        let d = draw(
            2026,
            11,
            &Distribution {
                robots: 3..=64,
                time_limit_s: Some(25.0),
            },
        )
        .expect("a draw");
        assert_eq!(d.scenario.time_limit_s, 25.0);
    }

    #[test]
    fn every_generated_scenario_resolves_and_is_cageable_by_its_team() {
        for index in 0..40 {
            let d = draw(11, index, &full()).expect("a draw");
            let resolved = d.scenario.resolve().expect("resolves");
            assert_eq!(resolved.robot_count(), d.params.robots);
            assert!(
                cageable(
                    &resolved.object_polygon(),
                    d.params.robots,
                    &resolved.robot_shape(),
                    d.params.footprint_radius_m
                ),
                "trial {index}"
            );
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_scenarios_and_another_seed_others() {
        let a: Vec<Scenario> = (0..5)
            .map(|k| draw(7, k, &full()).unwrap().scenario)
            .collect();
        let b: Vec<Scenario> = (0..5)
            .map(|k| draw(7, k, &full()).unwrap().scenario)
            .collect();
        let c: Vec<Scenario> = (0..5)
            .map(|k| draw(8, k, &full()).unwrap().scenario)
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn the_distribution_covers_its_ranges() {
        let draws: Vec<Draw> = (0..150).map(|k| draw(3, k, &full()).unwrap()).collect();
        let p = |d: &Draw| d.params.clone();
        let ns: Vec<usize> = draws.iter().map(|d| p(d).robots).collect();
        assert!(ns.iter().all(|n| (3..=64).contains(n)));
        for d in &draws {
            let large = d.params.robots > LARGE_TEAM;
            assert_eq!(d.scenario.agents.period_ms, if large { 10.0 } else { 5.0 });
        }
        assert!(ns.iter().any(|&n| n <= 4), "small teams");
        assert!(ns.iter().any(|&n| n >= 40), "large teams");
        for kind in [ObjectKind::Regular, ObjectKind::Convex, ObjectKind::Thin] {
            assert!(draws.iter().any(|d| p(d).object == kind), "{kind:?}");
        }
        let aspect = draws.iter().map(|d| p(d).aspect).fold(0.0, f64::max);
        assert!(
            aspect > 6.0 && aspect <= MAX_ASPECT * 1.001,
            "aspect {aspect}"
        );
        for kind in [FootprintKind::Disc, FootprintKind::Rectangle] {
            assert!(draws.iter().any(|d| p(d).footprint == kind));
        }
        for k in [Kinematics::Holonomic, Kinematics::DifferentialDrive] {
            assert!(draws.iter().any(|d| p(d).kinematics == k));
        }
        for m in [PerceptionMode::Bearings, PerceptionMode::Pose] {
            assert!(draws.iter().any(|d| p(d).perception == m));
        }
        for s in [StartKind::Spread, StartKind::Clustered] {
            assert!(draws.iter().any(|d| p(d).start == s));
        }
        let position = draws
            .iter()
            .map(|d| d.scenario.perception.position_std_m)
            .fold(0.0, f64::max);
        let orientation = draws
            .iter()
            .map(|d| d.scenario.perception.orientation_std_rad)
            .fold(0.0, f64::max);
        let dropout = draws
            .iter()
            .map(|d| d.scenario.perception.dropout_probability)
            .fold(0.0, f64::max);
        assert!(position > 0.9 * MAX_POSITION_STD_M && position <= MAX_POSITION_STD_M);
        assert!(orientation > 0.9 * MAX_ORIENTATION_STD_RAD);
        assert!(orientation <= MAX_ORIENTATION_STD_RAD);
        assert!(dropout > 0.9 * MAX_DROPOUT && dropout <= MAX_DROPOUT);
    }

    #[test]
    fn the_controller_keys_are_left_at_their_defaults() {
        for k in 0..10 {
            let d = draw(5, k, &full()).unwrap();
            assert_eq!(d.scenario.controller, Default::default());
        }
    }

    #[test]
    fn the_robots_option_bounds_the_team_size() {
        let dist = Distribution {
            robots: 3..=5,
            time_limit_s: Some(20.0),
        };
        for k in 0..20 {
            let d = draw(1, k, &dist).unwrap();
            assert!((3..=5).contains(&d.params.robots));
            assert_eq!(d.scenario.time_limit_s, 20.0);
        }
    }

    #[test]
    fn a_square_is_caged_by_four_close_discs_but_not_by_three_far_apart() {
        let square = ConvexPolygon::rectangle(0.6, 0.6).unwrap();
        let disc = RobotShape::Disc { radius: 0.1 };
        assert!(cageable(&square, 8, &disc, 0.1));
        let tiny = ConvexPolygon::rectangle(0.05, 0.05).unwrap();
        assert!(!cageable(&tiny, 3, &disc, 0.1));
    }
}
