//! Margins derived from the geometry, the team size and the perception settings, instead of
//! hand-set metres of G (docs/architecture.md section 4, "Derived margins").
//!
//! The quantities, for an object O, robots of bounding radius r and D = O ⊕ (−O):
//!
//! - ε_pair, the worst-case error of a pair's G: both robots' position errors at
//!   `bound_sigma` (√2·k·σ for independent errors), the age of the teammate pose (v_max·age)
//!   and the relative motion over one control period (2·k1·T).
//! - G_touch = −min h_D, the largest G two touching robots can read: below it no pair ever
//!   gets, so a jamming threshold δ2 there could never fire.
//! - The admissible interval for the band: δ1 + hysteresis ≤ −ε_pair (a claimed pair truly
//!   overlaps) and δ2 − hysteresis ≥ G_touch + ε_pair (the jamming guard can fire).
//! - The clearance ring R_c = circumradius(O) + r + c (c = r): where the slots sit when the
//!   team is large enough. The G of neighbours on it, G_c = 2·R_c·sin(π/n) − min h_D − 2r_d
//!   (r_d the disc radius, 0 for polygons), an upper bound whatever the pair direction.
//! - G* = G_c clamped into the admissible interval shrunk by half the band width b; the band
//!   is [δ2, δ1] = [G* − b/2, −ε_pair − hysteresis]: δ1 at the top, so closure means every
//!   pair overlapping by more than its error whatever n (a team that loses robots can still
//!   close), δ2 below the overlap the slots give. The slot radius is the ring at which
//!   neighbours read G*, never inside R_c.
//!
//! Feasibility: [`crate::feasibility`], a necessary condition for a team to make the closure
//! claim at δ1 (a sound "infeasible"), worked out on first use and cached, never in
//! [`Margins::derive`] (every agent derives the margins at start).

use crate::closure::ClosureMode;
use crate::constraint::{CageGeometry, RobotShape, ShapeError};
use crate::controller::ControllerConfig;
pub use crate::feasibility::MIN_TEAM;
use crate::feasibility::{PairSet, Resolution, WindingProblem};
use crate::polygon::ConvexPolygon;
use std::f64::consts::PI;
use std::sync::OnceLock;

/// What the margins are derived from, besides the object and the footprint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MarginInputs {
    /// Team size n.
    pub robots: usize,
    /// Position noise standard deviation of a perceived pose (m).
    pub position_std: f64,
    /// How many standard deviations the margins cover (k).
    pub bound_sigma: f64,
    /// Age of a fresh teammate pose when the controller uses it (s): perception latency, one
    /// frame interval and one control period.
    pub pose_age_s: f64,
    /// Control period T (s).
    pub period_s: f64,
    /// Largest speed of a robot (m/s).
    pub max_speed: f64,
    /// Gain of the closure terms (m/s).
    pub k1: f64,
}

/// The derived margins (all lengths in metres of G or of the plane).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Margins {
    /// Team size they were derived for.
    pub robots: usize,
    /// Worst-case error of a pair's G (m).
    pub eps_pair: f64,
    /// The part of `eps_pair` from position noise alone (m).
    pub eps_noise: f64,
    /// G of two touching robots in the worst direction (m): −min h_D.
    pub g_touch: f64,
    /// Hysteresis on G (m).
    pub hysteresis: f64,
    /// Width b of the band's lower part: δ2 = G* − b/2 (m).
    pub band: f64,
    /// Target pair overlap G* (m), what the slot ring is sized for.
    pub g_star: f64,
    /// δ1 (m).
    pub delta1: f64,
    /// δ2 (m).
    pub delta2: f64,
    /// Clearance c of the slot ring beyond the object's circumradius and the robot (m).
    pub clearance: f64,
    /// Radius of the clearance ring R_c (m).
    pub clearance_radius: f64,
    /// G of evenly spaced neighbours on the clearance ring (m).
    pub g_clearance_ring: f64,
    /// Slot radius for the whole team (m).
    pub slot_radius: f64,
    /// Estimated penetration of the object that still counts as contact (m).
    pub contact_tolerance: f64,
    /// Distance to the slot at which Approach hands over (m).
    pub approach_tolerance: f64,
    /// G beyond which a robot far from its slot re-approaches (m).
    pub reapproach_gap: f64,
    /// Gap kept from a lost body while re-forming (m).
    pub separation: f64,
    /// Distance over which the re-forming velocity ramps to k1 (m).
    pub ramp: f64,
    /// Largest spacing of a pair's reference points at which G ≤ δ1 is possible in the most
    /// favourable direction (m).
    pub spacing_max: f64,
    /// The geometry of the feasibility test (none when deserialised: then nothing is ruled
    /// out).
    #[serde(skip)]
    pub winding: Option<WindingProblem>,
    /// The smallest team the feasibility test admits, once worked out.
    #[serde(skip)]
    smallest: OnceLock<Option<usize>>,
    /// The closure the feasibility test is for ([`Margins::with_closure`]).
    #[serde(default)]
    pub closure: ClosureMode,
}

/// Why the margins cannot be derived, or an override breaks their rules.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MarginError {
    /// A NaN, infinite or out-of-range input.
    #[error("margin input `{field}` = {value} must be finite and positive")]
    BadInput {
        /// The input.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The object is too thin for the perception error: no band fits between touching and
    /// the error bound.
    #[error(
        "no band fits: touching robots read G = {g_touch:.4} m and the pair error bound is \
         {eps_pair:.4} m, leaving {room:.4} m for a band that needs more than 2·hysteresis = \
         {need:.4} m"
    )]
    NoRoom {
        /// G_touch (m).
        g_touch: f64,
        /// ε_pair (m).
        eps_pair: f64,
        /// Room between the two rules (m).
        room: f64,
        /// What the band needs (m).
        need: f64,
    },
    /// A value (an override) breaks a rule of the derivation.
    #[error("`{field}` = {value}: {rule} (limit {limit:.4})")]
    Rule {
        /// The [`ControllerConfig`] field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        rule: &'static str,
        /// The limit.
        limit: f64,
    },
    /// The shapes cannot form a cage geometry.
    #[error(transparent)]
    Shape(#[from] ShapeError),
}

/// Whether a team can close a ring about the object at the band.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Feasibility {
    /// Team size tested.
    pub robots: usize,
    /// Smallest team that passes the test; `None` when no team of up to
    /// [`crate::MAX_ROBOTS`] does.
    pub min_robots: Option<usize>,
    /// n ≥ 3 and the test finds a chain of n robots that may close.
    pub feasible: bool,
}

fn positive(field: &'static str, value: f64) -> Result<f64, MarginError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(MarginError::BadInput { field, value })
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<f64, MarginError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(MarginError::BadInput { field, value })
    }
}

impl Margins {
    /// Derives every margin for `object`, robots of `shape` and `inputs`.
    pub fn derive(
        object: &ConvexPolygon,
        shape: &RobotShape,
        inputs: &MarginInputs,
    ) -> Result<Self, MarginError> {
        let geometry = CageGeometry::new(object, shape.clone())?;
        let sigma = non_negative("position_std", inputs.position_std)?;
        let k = positive("bound_sigma", inputs.bound_sigma)?;
        let age = non_negative("pose_age_s", inputs.pose_age_s)?;
        let period = positive("period_s", inputs.period_s)?;
        let v_max = positive("max_speed", inputs.max_speed)?;
        let k1 = positive("k1", inputs.k1)?;
        let n = inputs.robots.max(MIN_TEAM);

        let eps_noise = 2f64.sqrt() * k * sigma;
        let eps_pair = eps_noise + v_max * age + 2.0 * k1 * period;
        // A single frame's pair noise (1σ, √2·σ) must not flip a band coefficient or a claim:
        // twice that, but never below 5 mm (numerical jitter of the physics).
        let hysteresis = (2.0 * 2f64.sqrt() * sigma).max(0.005);

        let body = geometry.body();
        let h_min = body.min_offset();
        let h_max = body
            .vertices()
            .iter()
            .map(|v| v.length())
            .fold(0.0, f64::max);
        let r = geometry.robot_bounding_radius();
        let disc = match shape {
            RobotShape::Disc { radius } => *radius,
            _ => 0.0,
        };
        let rho = shape.inradius();
        let g_touch = -h_min;
        let top = -eps_pair - hysteresis;
        let bottom = g_touch + eps_pair + hysteresis;
        let room = top - bottom;
        if room <= 2.0 * hysteresis {
            return Err(MarginError::NoRoom {
                g_touch,
                eps_pair,
                room,
                need: 2.0 * hysteresis,
            });
        }

        let clearance = r;
        let clearance_radius = object.circumradius() + r + clearance;
        let chord = |radius: f64| 2.0 * radius * (PI / n as f64).sin();
        let g_clearance_ring = chord(clearance_radius) - h_min - 2.0 * disc;
        // Wide enough for the noise and the hysteresis on both ends, and a quarter of the
        // object's width or of the ring spacing (whichever is smaller) so the band is not a
        // knife edge for the geometry either; never more than the room.
        let band = (2.0 * eps_pair + 4.0 * hysteresis)
            .max(0.25 * h_min.min(chord(clearance_radius)))
            .min(room);
        // When the band fills the room both ends are the same number, up to rounding: the
        // upper end never drops below the lower (f64::clamp panics on that).
        let lowest = bottom + 0.5 * band;
        let g_star = g_clearance_ring.clamp(lowest, (top - 0.5 * band).max(lowest));
        // δ1 at the top of what the error bound allows: closure is every pair overlapping by
        // more than the error, whatever the team size, so a team that loses robots can still
        // claim it. The band reaches down to b/2 below G*, where the jamming guard starts.
        let (delta1, delta2) = (top, g_star - 0.5 * band);
        let cage_radius = (h_min + 2.0 * disc + g_star) / chord(1.0);
        let slot_radius = cage_radius.max(clearance_radius);
        let contact_tolerance = (k * sigma).max(0.005);
        let approach_tolerance = 0.5 * clearance.max(0.02);
        let winding = WindingProblem {
            object: object.clone(),
            bounding_radius: r,
            contact_radius: rho,
            pairs: PairSet::Bounded {
                reach: 2.0 * r + delta1,
            },
        };
        Ok(Self {
            robots: inputs.robots,
            eps_pair,
            eps_noise,
            g_touch,
            hysteresis,
            band,
            g_star,
            delta1,
            delta2,
            clearance,
            clearance_radius,
            g_clearance_ring,
            slot_radius,
            contact_tolerance,
            approach_tolerance,
            // A pair further apart than the ring's diameter beyond touching cages nothing.
            reapproach_gap: 2.0 * slot_radius,
            separation: 2.0 * contact_tolerance + eps_pair,
            ramp: clearance.max(0.02),
            spacing_max: h_max + 2.0 * r + delta1,
            winding: Some(winding),
            smallest: OnceLock::new(),
            closure: ClosureMode::Bounded,
        })
    }

    /// The smallest team the feasibility test admits (`None`: no team of up to
    /// [`crate::MAX_ROBOTS`]). Worked out on the first call (tens to hundreds of
    /// milliseconds) and kept.
    pub fn min_robots(&self) -> Option<usize> {
        *self.smallest.get_or_init(|| match &self.winding {
            Some(problem) => problem.smallest_team(Resolution::for_problem(problem)),
            None => Some(MIN_TEAM),
        })
    }

    /// Writes the derived values into `config` (the thresholds that are lengths).
    pub fn apply(&self, config: &mut ControllerConfig) {
        config.delta1 = self.delta1;
        config.delta2 = self.delta2;
        config.hysteresis = self.hysteresis;
        config.approach_radius_margin = self.clearance;
        config.approach_tolerance = self.approach_tolerance;
        config.reapproach_gap = self.reapproach_gap;
        config.contact_tolerance = self.contact_tolerance;
        config.reform_separation = self.separation;
        config.reform_ramp = self.ramp;
        config.target_overlap = Some(self.g_star);
    }

    /// Refuses a configuration (with overrides) whose band breaks the rules: δ1 + hysteresis
    /// ≤ −ε_pair, δ2 − hysteresis ≥ G_touch + ε_pair.
    pub fn check(&self, config: &ControllerConfig) -> Result<(), MarginError> {
        let top = -self.eps_pair - config.hysteresis;
        if config.delta1 > top + 1e-12 {
            return Err(MarginError::Rule {
                field: "delta1",
                value: config.delta1,
                rule: "delta1 + hysteresis must stay below minus the pair error bound eps_pair",
                limit: top,
            });
        }
        let bottom = self.g_touch + self.eps_pair + config.hysteresis;
        if config.delta2 < bottom - 1e-12 {
            return Err(MarginError::Rule {
                field: "delta2",
                value: config.delta2,
                rule: "delta2 - hysteresis must stay above the G of touching robots plus eps_pair, \
                       or the jamming guard can never fire",
                limit: bottom,
            });
        }
        Ok(())
    }

    /// The feasibility test for a team of `robots` at the band's δ1.
    pub fn feasibility(&self, robots: usize) -> Feasibility {
        let min_robots = self.min_robots();
        Feasibility {
            robots,
            min_robots,
            feasible: robots >= MIN_TEAM && min_robots.is_some_and(|m| robots >= m),
        }
    }

    /// The margins for agents testing closure in `mode`. In the full-rotation mode a pair
    /// claims only if its C-obstacles overlap at every orientation, which for disc robots is
    /// exactly |d| ≤ min h_D + 2r + δ1 (the intersection of all rotations of D ⊕ B_2r is the
    /// disc of radius min h_D + 2r), whatever the pair's direction: every chord of the ring
    /// gets the least support, so the longest ring is m·(min h_D + 2r + δ1), a bound that
    /// needs no assumption on how the chords turn. The slot ring is unchanged: it was already
    /// sized on the least support (G_c), which is the full-rotation G of its neighbours.
    pub fn with_closure(mut self, mode: ClosureMode) -> Self {
        self.closure = mode;
        self.update_pairs();
        self
    }

    /// With δ1 (for instance an override) in place of the derived one.
    pub fn with_delta1(mut self, delta1: f64) -> Self {
        if delta1 != self.delta1 {
            self.delta1 = delta1;
            self.update_pairs();
        }
        self
    }

    /// The feasibility test's pair set for the closure mode and δ1; forgets the cached verdict.
    fn update_pairs(&mut self) {
        let h_min = -self.g_touch;
        if let Some(problem) = &mut self.winding {
            let r2 = 2.0 * problem.bounding_radius;
            problem.pairs = match self.closure {
                ClosureMode::Bounded => PairSet::Bounded {
                    reach: r2 + self.delta1,
                },
                ClosureMode::FullRotation => PairSet::FullRotation {
                    radius: h_min + r2 + self.delta1,
                },
            };
            self.spacing_max = problem.spacing_max();
        }
        self.smallest = OnceLock::new();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(n: usize) -> MarginInputs {
        MarginInputs {
            robots: n,
            position_std: 0.003,
            bound_sigma: 3.0,
            pose_age_s: 0.025,
            period_s: 0.005,
            max_speed: 0.4,
            k1: 0.12,
        }
    }

    #[test]
    fn the_band_sits_inside_the_rules_for_every_team_size_object_and_footprint() {
        let objects = [
            ConvexPolygon::regular(3, 0.3).unwrap(),
            ConvexPolygon::rectangle(0.5, 0.5).unwrap(),
            ConvexPolygon::regular(12, 1.5).unwrap(),
            ConvexPolygon::regular(16, 1.6).unwrap(),
            ConvexPolygon::rectangle(1.0, 0.12).unwrap(),
        ];
        let shapes = [
            RobotShape::Disc { radius: 0.08 },
            RobotShape::Polygon(ConvexPolygon::rectangle(0.2, 0.14).unwrap()),
        ];
        for object in &objects {
            for shape in &shapes {
                for n in 3..=64 {
                    let m = Margins::derive(object, shape, &inputs(n)).unwrap();
                    assert!(m.delta1 + m.hysteresis <= -m.eps_pair + 1e-12, "{m:?}");
                    assert!(m.delta2 - m.hysteresis >= m.g_touch + m.eps_pair - 1e-12);
                    assert!(m.delta2 > m.g_touch, "δ2 must lie above touching: {m:?}");
                    assert!(m.delta1 - m.delta2 > 2.0 * m.hysteresis);
                    assert!(m.slot_radius >= m.clearance_radius);
                    let mut config = ControllerConfig::default();
                    m.apply(&mut config);
                    assert_eq!(config.validate(), Ok(()));
                    assert_eq!(m.check(&config), Ok(()));
                }
            }
        }
    }

    #[test]
    fn a_large_team_keeps_its_slot_ring_near_the_object() {
        let object = ConvexPolygon::regular(16, 1.6).unwrap();
        let m = Margins::derive(&object, &RobotShape::Disc { radius: 0.08 }, &inputs(48)).unwrap();
        assert!(m.slot_radius < 2.5, "slot radius {} m", m.slot_radius);
        assert!(m.delta2 > m.g_touch);
    }

    #[test]
    fn noisier_perception_widens_the_error_bound_the_hysteresis_and_the_band() {
        let object = ConvexPolygon::regular(6, 0.35).unwrap();
        let disc = RobotShape::Disc { radius: 0.08 };
        let quiet = Margins::derive(&object, &disc, &inputs(6)).unwrap();
        let noisy = Margins::derive(
            &object,
            &disc,
            &MarginInputs {
                position_std: 0.012,
                pose_age_s: 0.055,
                ..inputs(6)
            },
        )
        .unwrap();
        assert!(noisy.eps_pair > quiet.eps_pair + 0.04, "{noisy:?}");
        assert!(noisy.hysteresis > quiet.hysteresis);
        assert!(noisy.band > quiet.band);
        assert!(noisy.delta1 + noisy.hysteresis <= -noisy.eps_pair + 1e-12);
    }

    #[test]
    fn an_override_above_the_error_bound_is_refused_with_its_field() {
        let object = ConvexPolygon::regular(6, 0.35).unwrap();
        let m = Margins::derive(&object, &RobotShape::Disc { radius: 0.08 }, &inputs(6)).unwrap();
        let mut config = ControllerConfig::default();
        m.apply(&mut config);
        config.delta1 = -0.001;
        assert!(matches!(
            m.check(&config),
            Err(MarginError::Rule {
                field: "delta1",
                ..
            })
        ));
        m.apply(&mut config);
        config.delta2 = m.g_touch - 0.01;
        assert!(matches!(
            m.check(&config),
            Err(MarginError::Rule {
                field: "delta2",
                ..
            })
        ));
    }

    #[test]
    fn three_discs_may_cage_the_32gon_and_the_hexagon_and_four_the_square() {
        let disc = RobotShape::Disc { radius: 0.1 };
        for object in [
            ConvexPolygon::regular(32, 0.3).unwrap(),
            ConvexPolygon::regular(6, 0.3).unwrap(),
        ] {
            let m = Margins::derive(&object, &disc, &inputs(3)).unwrap();
            assert!(m.feasibility(3).feasible, "{:?}", m.feasibility(3));
            assert_eq!(m.feasibility(3).min_robots, Some(3));
        }
        let square = ConvexPolygon::rectangle(0.5, 0.5).unwrap();
        let m = Margins::derive(&square, &RobotShape::Disc { radius: 0.08 }, &inputs(4)).unwrap();
        assert!(m.feasibility(4).feasible, "{:?}", m.feasibility(4));
        assert!(!m.feasibility(2).feasible);
    }

    #[test]
    fn full_rotation_needs_a_larger_team_named_whatever_the_team_derived_for() {
        let rod = ConvexPolygon::rectangle(1.0, 0.12).unwrap();
        let disc = RobotShape::Disc { radius: 0.08 };
        let bounded = Margins::derive(&rod, &disc, &inputs(18)).unwrap();
        let full = bounded.clone().with_closure(ClosureMode::FullRotation);
        let min = full
            .min_robots()
            .expect("a ring of 64 discs closes about the rod");
        assert!(min > 3, "{min}");
        assert!(
            bounded.min_robots().unwrap() < min,
            "{:?}",
            bounded.min_robots()
        );
        assert!(!full.feasibility(min - 1).feasible && full.feasibility(min).feasible);
        assert!((full.spacing_max - (0.12 + 0.16 + full.delta1)).abs() < 1e-12);
        // Derived for a team of 3, the smallest team is still named.
        let three = Margins::derive(&rod, &disc, &inputs(3))
            .unwrap()
            .with_closure(ClosureMode::FullRotation);
        assert_eq!(three.feasibility(3).min_robots, Some(min));
        // The band and the slot ring do not change.
        assert_eq!(
            (full.delta1, full.delta2, full.slot_radius),
            (bounded.delta1, bounded.delta2, bounded.slot_radius)
        );
        // A deeper δ1 never makes a smaller team enough.
        let tighter = full.clone().with_delta1(full.delta1 - 0.02);
        assert!(tighter.min_robots().is_none_or(|m| m >= min));
    }

    #[test]
    fn when_no_team_of_sixty_four_can_the_verdict_says_none() {
        // Discs far smaller than the band's overlap: no pair ever reads G ≤ δ1.
        let object = ConvexPolygon::regular(8, 0.5).unwrap();
        let m = Margins::derive(&object, &RobotShape::Disc { radius: 0.08 }, &inputs(6))
            .unwrap()
            .with_closure(ClosureMode::FullRotation)
            .with_delta1(-2.0);
        let f = m.feasibility(64);
        assert_eq!((f.feasible, f.min_robots), (false, None), "{f:?}");
    }

    #[test]
    fn too_much_noise_for_a_thin_object_is_an_error() {
        let object = ConvexPolygon::rectangle(1.0, 0.05).unwrap();
        let err = Margins::derive(
            &object,
            &RobotShape::Disc { radius: 0.05 },
            &MarginInputs {
                position_std: 0.02,
                ..inputs(4)
            },
        );
        assert!(matches!(err, Err(MarginError::NoRoom { .. })), "{err:?}");
    }
}
