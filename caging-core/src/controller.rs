//! The switched controller of the paper's Fig. 8 (eqs. 3-6), plus an approach phase,
//! SafeStop/Done and differential-drive tracking. `Controller::step` does not allocate, so an
//! agent calls it from its real-time loop. Proposition 4 (closure, once reached, is kept) rests
//! on eq. 7 and on the gains never saturating (`2·k1 + k2 ≤ max_speed`, checked by
//! [`ControllerConfig::validate`]). See docs/architecture.md section 4.

use crate::MAX_ROBOTS;
use crate::closure::{ClosureInput, ClosureReport, closure_test};
use crate::constraint::{CageGeometry, ObjectEstimate, Pose, RobotShape, ShapeError};
use crate::polygon::ConvexPolygon;
use crate::ring::Ring;
use glam::DVec2;
use std::f64::consts::PI;

/// The controller's mode: the paper's three (Fig. 8) plus Approach, SafeStop and Done. The
/// `u8` discriminant is the `mode` byte of the agents' samples.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    /// Move to an evenly spaced slot about the object (a potential field, before Enclose).
    Approach = 0,
    /// Close the cage: eq. 3 drives both neighbour constraints into the band δ2 ≤ G ≤ δ1.
    Enclose = 1,
    /// Closure holds: eq. 4, the closure term plus the goal term once the team agrees.
    MaintainClosure = 2,
    /// Closure holds with neither constraint above the band (inside it, or packed below δ2) and
    /// the team agrees: eq. 6, the goal term alone.
    GoToGoal = 3,
    /// Stopped: inputs stale or missing, or fewer than three robots in the ring.
    SafeStop = 4,
    /// The object is at the goal with closure held.
    Done = 5,
}

impl Mode {
    /// Every mode, in discriminant order.
    pub const ALL: [Mode; 6] = [
        Mode::Approach,
        Mode::Enclose,
        Mode::MaintainClosure,
        Mode::GoToGoal,
        Mode::SafeStop,
        Mode::Done,
    ];

    /// The mode's name as logs and reports spell it.
    pub const fn as_str(self) -> &'static str {
        match self {
            Mode::Approach => "Approach",
            Mode::Enclose => "Enclose",
            Mode::MaintainClosure => "MaintainClosure",
            Mode::GoToGoal => "GoToGoal",
            Mode::SafeStop => "SafeStop",
            Mode::Done => "Done",
        }
    }

    /// The mode whose discriminant is `v` (a byte read from shared memory), or None.
    pub const fn from_u8(v: u8) -> Option<Mode> {
        match v {
            0 => Some(Mode::Approach),
            1 => Some(Mode::Enclose),
            2 => Some(Mode::MaintainClosure),
            3 => Some(Mode::GoToGoal),
            4 => Some(Mode::SafeStop),
            5 => Some(Mode::Done),
            _ => None,
        }
    }

    /// Whether the robot believes the object is caged in this mode.
    pub const fn claims_closure(self) -> bool {
        matches!(self, Mode::MaintainClosure | Mode::GoToGoal | Mode::Done)
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How a robot moves, and so which [`Command`] the controller emits for it. The one kinematics
/// type of the workspace: the scenario's `robots.kinematics` key (serde, snake_case:
/// `"holonomic"`, `"differential_drive"`) and, as its `u8` discriminant, the `drive` byte of a
/// `Control` sample in shared memory, which world-sim reads back with [`Kinematics::from_u8`].
///
/// ```
/// use caging_core::Kinematics;
///
/// assert_eq!(Kinematics::DifferentialDrive as u8, 1);
/// assert_eq!(Kinematics::try_from(0), Ok(Kinematics::Holonomic));
/// assert!(Kinematics::try_from(7).is_err());
/// ```
#[repr(u8)]
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Kinematics {
    /// Moves in any direction: the command is the world-frame velocity u_i itself
    /// ([`Command::Velocity`]); on the wire `command.vx, command.vy`, with `omega` turning the
    /// body.
    #[default]
    Holonomic = 0,
    /// A unicycle: the controller tracks u_i with a point [`ControllerConfig::lookahead`] ahead
    /// of the wheel axle and emits [`Command::Unicycle`]; on the wire `command.vx` is the
    /// forward speed along the heading, `omega` the turn rate and `vy` must be 0.
    DifferentialDrive = 1,
}

/// A `drive` byte that names no [`Kinematics`] (read from shared memory, so any value can
/// arrive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("drive kind {0} is neither holonomic (0) nor differential drive (1)")]
pub struct UnknownKinematics(pub u8);

impl Kinematics {
    /// The kinematics whose discriminant is `value`, or None for any other byte.
    pub const fn from_u8(value: u8) -> Option<Self> {
        match value {
            0 => Some(Self::Holonomic),
            1 => Some(Self::DifferentialDrive),
            _ => None,
        }
    }
}

impl TryFrom<u8> for Kinematics {
    type Error = UnknownKinematics;

    fn try_from(value: u8) -> Result<Self, Self::Error> {
        Self::from_u8(value).ok_or(UnknownKinematics(value))
    }
}

/// Gains, thresholds and limits of the controller; [`ControllerConfig::validate`] checks the
/// rules between them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControllerConfig {
    /// Gain of the closure terms (eqs. 3, 4), m/s.
    pub k1: f64,
    /// Gain of the goal term u_T (eqs. 4, 6), m/s.
    pub k2: f64,
    /// δ1 < 0: G ≥ δ1 means the neighbour is too far (a = 1).
    pub delta1: f64,
    /// δ2 < δ1: G ≤ δ2 means too close, jamming (a = −1).
    pub delta2: f64,
    /// Hysteresis on G (m): closure is left only above δ1 + hysteresis, a = ±1 is held
    /// until G is hysteresis inside the band.
    pub hysteresis: f64,
    /// Largest commanded speed (m/s): u_i is saturated to it.
    pub max_speed: f64,
    /// Differential drive only, rad/s.
    pub max_turn_rate: f64,
    /// Differential drive: distance L of the tracked point ahead of the wheel axle.
    pub lookahead: f64,
    /// Where the object is to go (m): the minimum of φ (eq. 5).
    pub goal: DVec2,
    /// The object is at the goal within this distance (m): Done.
    pub goal_tolerance: f64,
    /// φ is quadratic within this distance of the goal and conic beyond (eq. 5).
    pub goal_slowdown_radius: f64,
    /// Clearance added to the object's and robot's radii for the approach slots.
    pub approach_radius_margin: f64,
    /// Distance to the slot at which Approach hands over to Enclose.
    pub approach_tolerance: f64,
    /// Gain (1/s) of the approach field.
    pub approach_gain: f64,
    /// A robot in Enclose whose G exceeds this (and is far from its slot) re-approaches.
    pub reapproach_gap: f64,
    /// Angular margin (rad) of the winding condition.
    pub angle_margin: f64,
    /// Estimated penetration of the object that still counts as contact (m).
    pub contact_tolerance: f64,
    /// A robot in Enclose whose winding margin is below −this (rad), i.e. the team is
    /// clustered on one side, and that is far from its slot goes back to Approach.
    pub reapproach_winding: f64,
    /// Gap (m) a re-forming robot keeps from a lost body beyond both bounding radii.
    pub reform_separation: f64,
    /// Distance (m) over which the re-forming velocity ramps up to k1.
    pub reform_ramp: f64,
    /// The pair overlap G* the slot ring is sized for (m); None: the band's middle. The
    /// derived margins set it to the G of the clearance ring, kept inside [δ2, δ1].
    pub target_overlap: Option<f64>,
    /// Control steps a claim survives a failed closure test whose pairs still overlap by
    /// more than δ1 + 2·hysteresis with the winding intact: one noisy perception frame does
    /// not stop transport. 0 leaves at the first failure.
    pub claim_grace_steps: u32,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            k1: 0.2,
            k2: 0.1,
            delta1: -0.04,
            delta2: -0.2,
            hysteresis: 0.01,
            max_speed: 0.5,
            max_turn_rate: 2.0,
            lookahead: 0.1,
            goal: DVec2::ZERO,
            goal_tolerance: 0.1,
            goal_slowdown_radius: 0.5,
            approach_radius_margin: 0.1,
            approach_tolerance: 0.05,
            approach_gain: 1.0,
            reapproach_gap: 1.0,
            angle_margin: 0.02,
            contact_tolerance: 0.01,
            reapproach_winding: 0.5,
            reform_separation: 0.02,
            reform_ramp: 0.1,
            target_overlap: None,
            claim_grace_steps: 0,
        }
    }
}

/// Why [`ControllerConfig::validate`] (and so [`Controller::new`]) refuses a configuration.
/// The one place these rules live: scenario validation calls `validate` too.
#[derive(Debug, thiserror::Error, PartialEq, Clone)]
pub enum ConfigError {
    /// A NaN or infinite value.
    #[error("`{field}` must be finite, got {value}")]
    NonFinite {
        /// The [`ControllerConfig`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// Zero or negative where only a positive value makes sense (gains, limits, tolerances).
    #[error("`{field}` must be positive, got {value}")]
    NotPositive {
        /// The [`ControllerConfig`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// Negative where zero is the least meaningful value.
    #[error("`{field}` must not be negative, got {value}")]
    Negative {
        /// The [`ControllerConfig`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The band of section 4 needs δ2 < δ1 < 0: closure (G ≤ δ1) means overlap, and the
    /// jamming threshold δ2 lies deeper.
    #[error("thresholds need delta2 < delta1 < 0, got delta1 = {delta1}, delta2 = {delta2}")]
    Thresholds {
        /// δ1 (m).
        delta1: f64,
        /// δ2 (m).
        delta2: f64,
    },
    /// The hysteresis would push a threshold out of the band or make the band's two ends
    /// meet.
    #[error(
        "hysteresis {hysteresis} too large: need delta1 + hysteresis < 0 and \
         2*hysteresis < delta1 - delta2 (delta1 = {delta1}, delta2 = {delta2})"
    )]
    Hysteresis {
        /// The hysteresis (m of G).
        hysteresis: f64,
        /// δ1 (m).
        delta1: f64,
        /// δ2 (m).
        delta2: f64,
    },
    /// The closure and goal terms together could exceed the speed limit: saturation would
    /// break eq. 7's cancellation between neighbours that Proposition 4 needs.
    #[error(
        "2*k1 + k2 = {sum} exceeds max_speed {max_speed}; saturation would break the \
         cancellation in Proposition 4"
    )]
    GainsExceedSpeed {
        /// 2·k1 + k2 (m/s).
        sum: f64,
        /// The speed limit (m/s).
        max_speed: f64,
    },
    /// The winding condition's margin outside [0, π/2).
    #[error("angle_margin {value} must be in [0, pi/2)")]
    AngleMargin {
        /// The margin (rad).
        value: f64,
    },
    /// The object and robot shapes cannot form a cage geometry.
    #[error(transparent)]
    Shape(#[from] ShapeError),
}

impl ControllerConfig {
    /// Checks every value and the rules between them (the δ band, the hysteresis inside it,
    /// 2·k1 + k2 ≤ max_speed for Proposition 4, the winding margin).
    ///
    /// ```
    /// use caging_core::{ConfigError, ControllerConfig};
    ///
    /// assert_eq!(ControllerConfig::default().validate(), Ok(()));
    /// let inverted = ControllerConfig { delta1: -0.2, delta2: -0.04, ..Default::default() };
    /// assert!(matches!(inverted.validate(), Err(ConfigError::Thresholds { .. })));
    /// ```
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fields = [
            ("k1", self.k1),
            ("k2", self.k2),
            ("delta1", self.delta1),
            ("delta2", self.delta2),
            ("hysteresis", self.hysteresis),
            ("max_speed", self.max_speed),
            ("max_turn_rate", self.max_turn_rate),
            ("lookahead", self.lookahead),
            ("goal.x", self.goal.x),
            ("goal.y", self.goal.y),
            ("goal_tolerance", self.goal_tolerance),
            ("goal_slowdown_radius", self.goal_slowdown_radius),
            ("approach_radius_margin", self.approach_radius_margin),
            ("approach_tolerance", self.approach_tolerance),
            ("approach_gain", self.approach_gain),
            ("reapproach_gap", self.reapproach_gap),
            ("angle_margin", self.angle_margin),
            ("contact_tolerance", self.contact_tolerance),
            ("reapproach_winding", self.reapproach_winding),
            ("reform_separation", self.reform_separation),
            ("reform_ramp", self.reform_ramp),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(ConfigError::NonFinite { field, value });
            }
        }
        for (field, value) in [
            ("k1", self.k1),
            ("max_speed", self.max_speed),
            ("max_turn_rate", self.max_turn_rate),
            ("lookahead", self.lookahead),
            ("goal_tolerance", self.goal_tolerance),
            ("goal_slowdown_radius", self.goal_slowdown_radius),
            ("approach_tolerance", self.approach_tolerance),
            ("approach_gain", self.approach_gain),
            ("reapproach_gap", self.reapproach_gap),
            ("reform_ramp", self.reform_ramp),
        ] {
            if value <= 0.0 {
                return Err(ConfigError::NotPositive { field, value });
            }
        }
        for (field, value) in [
            ("k2", self.k2),
            ("hysteresis", self.hysteresis),
            ("approach_radius_margin", self.approach_radius_margin),
            ("contact_tolerance", self.contact_tolerance),
            ("reapproach_winding", self.reapproach_winding),
            ("reform_separation", self.reform_separation),
        ] {
            if value < 0.0 {
                return Err(ConfigError::Negative { field, value });
            }
        }
        let (delta1, delta2) = (self.delta1, self.delta2);
        if !(delta2 < delta1 && delta1 < 0.0) {
            return Err(ConfigError::Thresholds { delta1, delta2 });
        }
        if delta1 + self.hysteresis >= 0.0 || 2.0 * self.hysteresis >= delta1 - delta2 {
            return Err(ConfigError::Hysteresis {
                hysteresis: self.hysteresis,
                delta1,
                delta2,
            });
        }
        let sum = 2.0 * self.k1 + self.k2;
        if sum > self.max_speed * (1.0 + 1e-12) {
            return Err(ConfigError::GainsExceedSpeed {
                sum,
                max_speed: self.max_speed,
            });
        }
        if !(0.0..PI / 2.0).contains(&self.angle_margin) {
            return Err(ConfigError::AngleMargin {
                value: self.angle_margin,
            });
        }
        Ok(())
    }
}

/// Everything a robot knows at one control step. Fixed size, `Copy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    /// This robot's index in the team (and in `teammates`).
    pub own_index: usize,
    /// This robot's own pose.
    pub own: Pose,
    /// Teammates' poses by robot index (the own entry is replaced by `own`).
    pub teammates: [Pose; MAX_ROBOTS],
    /// Which entries of `teammates` are alive and fresh.
    pub valid: [bool; MAX_ROBOTS],
    /// The object estimate with its orientation interval.
    pub object: ObjectEstimate,
    /// False (stale or missing estimate) ⇒ SafeStop with zero command.
    pub inputs_valid: bool,
    /// Every alive teammate's status also claims closure: gates the goal term.
    pub team_closed: bool,
    /// The object is known to be at the goal (the world's own test), beyond this robot's
    /// estimate.
    pub object_at_goal: bool,
    /// Teammates lost since the team last closed whose bodies stay where they stopped (their
    /// perceived poses are in `teammates`). Until the living ring has closed, they are static
    /// members of a virtual ring whose pairs the living robots keep overlapping, so the cage
    /// they were part of holds while the living robots re-form (beyond the paper).
    pub lost: [bool; MAX_ROBOTS],
    /// Extra position uncertainty (m) of each teammate's pose beyond what the band's margins
    /// cover: a teammate not seen for a while is predicted where it was last seen, with an
    /// uncertainty growing at the speed limit. A pair's overlap threshold drops by it.
    pub pose_uncertainty: [f64; MAX_ROBOTS],
    /// Which teammates' latest status claims closure (the own entry is ignored).
    pub claims: [bool; MAX_ROBOTS],
}

impl Default for ControlInput {
    fn default() -> Self {
        Self {
            own_index: 0,
            own: Pose::default(),
            teammates: [Pose::default(); MAX_ROBOTS],
            valid: [false; MAX_ROBOTS],
            object: ObjectEstimate::default(),
            inputs_valid: false,
            team_closed: false,
            object_at_goal: false,
            lost: [false; MAX_ROBOTS],
            pose_uncertainty: [0.0; MAX_ROBOTS],
            claims: [false; MAX_ROBOTS],
        }
    }
}

impl ControlInput {
    /// A valid input whose first `n` robots stand evenly on a circle of `radius` about the
    /// origin (robot 0, this one, at angle 0) with the object at `object`: the standard input
    /// of the control-step benchmarks and examples.
    pub fn evenly_spaced(n: usize, radius: f64, object: ObjectEstimate) -> Self {
        let mut input = Self {
            object,
            inputs_valid: true,
            team_closed: true,
            ..Self::default()
        };
        for k in 0..n.min(MAX_ROBOTS) {
            let angle = k as f64 * std::f64::consts::TAU / n as f64;
            input.teammates[k] = Pose::new(DVec2::from_angle(angle) * radius, 0.0);
            input.valid[k] = true;
        }
        input.own = input.teammates[0];
        input
    }
}

/// Actuator command.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Command {
    /// World-frame velocity (vx, vy).
    Velocity(DVec2),
    /// Forward speed v and turn rate ω.
    Unicycle {
        /// Forward speed along the heading (m/s).
        v: f64,
        /// Turn rate (rad/s).
        omega: f64,
    },
}

impl Command {
    /// Whether the command stands the robot still.
    pub fn is_zero(&self) -> bool {
        match *self {
            Command::Velocity(v) => v == DVec2::ZERO,
            Command::Unicycle { v, omega } => v == 0.0 && omega == 0.0,
        }
    }
}

/// What one control step decided, with the closure test behind it (for status and logs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControlOutput {
    /// The mode after this step's transitions.
    pub mode: Mode,
    /// The actuator command (zero in SafeStop and Done).
    pub command: Command,
    /// u_i: the desired world-frame velocity of the robot (before differential-drive tracking).
    pub desired_velocity: DVec2,
    /// This robot's closure test against its ring neighbours.
    pub closure: ClosureReport,
    /// (left, right) ring neighbours; None without a ring of at least three.
    pub neighbours: Option<(usize, usize)>,
    /// Active G for the left and right neighbour (NaN without a ring).
    pub g_left: f64,
    /// Active G for the right neighbour (NaN without a ring).
    pub g_right: f64,
    /// The band coefficients b (left) and a (right) of eqs. 3-4.
    pub coeff_left: i8,
    /// The band coefficient a of the right neighbour.
    pub coeff_right: i8,
}

/// One robot's switched controller (Fig. 8): holds the mode, the ring and the band
/// coefficients between steps; built once per run, stepped once per control period.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    geometry: CageGeometry,
    kinematics: Kinematics,
    mode: Mode,
    /// The mode SafeStop interrupted: a robot stopped before it ever approached resumes in
    /// Approach (agents start in SafeStop until their first estimate), any other in Enclose.
    resume_mode: Mode,
    ring: Ring,
    /// The living robots plus lost teammates' bodies (see `ControlInput::lost`).
    virtual_ring: Ring,
    positions: [DVec2; MAX_ROBOTS],
    coeff_left: i8,
    coeff_right: i8,
    object_radius: f64,
    /// Consecutive failed closure tests a claim has survived (see `claim_grace_steps`).
    claim_misses: u32,
}

/// The band coefficient of eq. 3 with hysteresis: ±1 is held until G is `h` inside the band.
fn band(g: f64, prev: i8, c: &ControllerConfig) -> i8 {
    let h = c.hysteresis;
    if g >= c.delta1 || (prev == 1 && g > c.delta1 - h) {
        1
    } else if g <= c.delta2 || (prev == -1 && g < c.delta2 + h) {
        -1
    } else {
        0
    }
}

/// The two signed winding steps w_l → s → w_r of a closure test about `q` (rad).
fn winding_steps(q: DVec2, report: &ClosureReport) -> (f64, f64) {
    let (a, s, b) = (
        report.witness_left - q,
        report.chain_point - q,
        report.witness_right - q,
    );
    (a.perp_dot(s).atan2(a.dot(s)), s.perp_dot(b).atan2(s.dot(b)))
}

/// `u` with every component `blocked(G, rate)` forbids for one of `pairs` (G and its unit
/// gradient ∂G/∂p_i) projected out. Removing one pair's component can bring back another's, so
/// a few passes; if two pairs still block, zero: a robot standing still moves no pair.
fn keep_pairs(u: DVec2, pairs: &[(f64, DVec2)], blocked: impl Fn(f64, f64) -> bool) -> DVec2 {
    let mut u = u;
    for _ in 0..3 {
        for &(g, gradient) in pairs {
            let rate = u.dot(gradient);
            if blocked(g, rate) {
                u -= gradient * rate;
            }
        }
    }
    let still_blocked = pairs.iter().any(|&(g, gradient)| {
        let rate = u.dot(gradient);
        rate.abs() > 1e-12 && blocked(g, rate)
    });
    if still_blocked { DVec2::ZERO } else { u }
}

fn saturate(v: DVec2, max: f64) -> DVec2 {
    let l = v.length();
    if l > max { v * (max / l) } else { v }
}

impl Controller {
    /// A controller in Approach for robots of `shape` and `kinematics` caging `object`;
    /// refuses an invalid `config` or shape.
    pub fn new(
        config: ControllerConfig,
        object: &ConvexPolygon,
        shape: RobotShape,
        kinematics: Kinematics,
    ) -> Result<Self, ConfigError> {
        config.validate()?;
        let geometry = CageGeometry::new(object, shape)?;
        Ok(Self {
            config,
            object_radius: object.circumradius(),
            geometry,
            kinematics,
            mode: Mode::Approach,
            resume_mode: Mode::Approach,
            ring: Ring::new(),
            virtual_ring: Ring::new(),
            positions: [DVec2::ZERO; MAX_ROBOTS],
            coeff_left: 0,
            coeff_right: 0,
            claim_misses: 0,
        })
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// The configuration it was built with.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }
    /// The precomputed object and robot geometry.
    pub fn geometry(&self) -> &CageGeometry {
        &self.geometry
    }
    /// The ring of living robots as of the last step.
    pub fn ring(&self) -> &Ring {
        &self.ring
    }

    /// Slot radius for `n` evenly spaced robots: the largest ring whose neighbours overlap at
    /// G = (δ1 + δ2)/2 whatever the chord direction (|chord| ≤ min h_j + 2r + G_mid), but never
    /// closer than the object's circumradius + robot radius + margin.
    pub fn slot_radius(&self, n: usize) -> f64 {
        let c = &self.config;
        let r = self.geometry.robot_bounding_radius();
        let clear = self.object_radius + r + c.approach_radius_margin;
        self.cage_radius(n).max(clear)
    }

    /// Radius of the ring of `n` evenly spaced robots whose neighbours overlap at the target
    /// G (`target_overlap`, else (δ1 + δ2)/2) whatever the chord direction.
    fn cage_radius(&self, n: usize) -> f64 {
        let c = &self.config;
        let inflate = match self.geometry.shape() {
            RobotShape::Disc { radius } => 2.0 * radius,
            _ => 0.0,
        };
        let target = c
            .target_overlap
            .filter(|g| g.is_finite())
            .map_or(0.5 * (c.delta1 + c.delta2), |g| g.clamp(c.delta2, c.delta1));
        let reach = self.geometry.body().min_offset() + inflate + target;
        reach / (2.0 * (PI / n.max(3) as f64).sin())
    }

    /// The goal input u_T = −∇φ (eq. 5), |u_T| ≤ 1: quadratic well near the goal, cone beyond.
    fn goal_term(&self, q: DVec2) -> DVec2 {
        let e = q - self.config.goal;
        let d = e.length();
        let r0 = self.config.goal_slowdown_radius;
        if d <= r0 { -e / r0 } else { -e / d }
    }

    fn zero_command(&self) -> Command {
        match self.kinematics {
            Kinematics::Holonomic => Command::Velocity(DVec2::ZERO),
            Kinematics::DifferentialDrive => Command::Unicycle { v: 0.0, omega: 0.0 },
        }
    }

    /// Differential drive: steer the point L ahead of the axle with velocity u:
    /// v = u·h, ω = (u·h⊥)/L, both saturated. In transport (`transporting`) a robot heading
    /// more than 120° away from u steers the point L behind its axle instead, ω = −(u·h⊥)/L,
    /// and drives backwards: tracking the point ahead is unstable there, so the robot would
    /// turn through up to 180° and swing its axle up to 2L sideways out of the formation that
    /// eq. 6 moves in parallel (Proposition 4), opening its pairs. The switch at 120° repels
    /// under both laws, so it does not chatter.
    fn track(&self, u: DVec2, theta: f64, transporting: bool) -> Command {
        match self.kinematics {
            Kinematics::Holonomic => Command::Velocity(saturate(u, self.config.max_speed)),
            Kinematics::DifferentialDrive => {
                let h = DVec2::from_angle(theta);
                let c = &self.config;
                let v = u.dot(h).clamp(-c.max_speed, c.max_speed);
                let behind = transporting && u.dot(h) < -0.5 * u.length();
                let steer = if behind { -1.0 } else { 1.0 };
                let omega = (steer * u.dot(h.perp()) / c.lookahead)
                    .clamp(-c.max_turn_rate, c.max_turn_rate);
                Command::Unicycle { v, omega }
            }
        }
    }

    /// One control step: ring neighbours, closure test, mode transition (Fig. 8) and the
    /// control law of the mode (eq. 3 in Enclose, eq. 4 in MaintainClosure, eq. 6 in GoToGoal,
    /// with u_T of eq. 5). O(n) for the ring ordering, O(m + l) for the closure test and law;
    /// no allocation.
    pub fn step(&mut self, input: &ControlInput) -> ControlOutput {
        let c = self.config;
        let me = input.own_index.min(MAX_ROBOTS - 1);
        let mut valid = input.valid;
        valid[me] = true;
        for (p, t) in self.positions.iter_mut().zip(&input.teammates) {
            *p = t.position;
        }
        self.positions[me] = input.own.position;
        let finite = input.own.position.is_finite()
            && input.own.theta.is_finite()
            && input.object.position.is_finite()
            && input.object.theta.is_finite()
            && input.object.delta.is_finite();
        let neighbours = if input.inputs_valid && finite {
            self.ring
                .update(input.object.position, &self.positions, &valid);
            self.ring.neighbours(me)
        } else {
            None
        };
        // Lost bodies still in the cage make the virtual ring differ from the living one.
        let mut members = valid;
        let mut reforming = false;
        for (k, m) in members.iter_mut().enumerate() {
            if input.lost[k] && !valid[k] && self.positions[k].is_finite() {
                *m = true;
                reforming = true;
            }
        }
        let virtual_neighbours = if reforming && neighbours.is_some() {
            self.virtual_ring
                .update(input.object.position, &self.positions, &members);
            self.virtual_ring.neighbours(me)
        } else {
            None
        };
        let reforming = reforming && virtual_neighbours.is_some();
        let mut out = ControlOutput {
            mode: Mode::SafeStop,
            command: self.zero_command(),
            desired_velocity: DVec2::ZERO,
            closure: ClosureReport::default(),
            neighbours,
            g_left: f64::NAN,
            g_right: f64::NAN,
            coeff_left: 0,
            coeff_right: 0,
        };
        let Some((l, r)) = neighbours else {
            if self.mode != Mode::SafeStop {
                self.resume_mode = self.mode;
            }
            self.mode = Mode::SafeStop;
            self.coeff_left = 0;
            self.coeff_right = 0;
            return out;
        };
        let pose_of = |k: usize| {
            let t = input.teammates[k];
            if k == me { input.own } else { t }
        };
        let (left, right) = (pose_of(l), pose_of(r));
        let staying = self.mode.claims_closure();
        // A neighbour seen long ago may have moved: the pair must overlap by that much more.
        let uncertainty = |k: usize| {
            let u = input.pose_uncertainty[k];
            if k == me || !u.is_finite() {
                0.0
            } else {
                u.max(0.0)
            }
        };
        let widen = uncertainty(l).max(uncertainty(r));
        let report = closure_test(&ClosureInput {
            geometry: &self.geometry,
            object: input.object,
            own: input.own,
            left,
            right,
            overlap_threshold: if staying {
                c.delta1 + c.hysteresis
            } else {
                c.delta1
            } - widen,
            angle_margin: c.angle_margin,
            contact_tolerance: c.contact_tolerance,
        });
        let (gl, gr) = (report.left.value, report.right.value);
        let cl = band(gl, self.coeff_left, &c);
        let cr = band(gr, self.coeff_right, &c);
        self.coeff_left = cl;
        self.coeff_right = cr;
        // eq. 3: the closure term, unit gradients of the active constraints. Each term is
        // guarded against pushing into the object (see `contact_guard`).
        let (clearance, normal) = self.geometry.object_contact(input.own, &input.object);
        let term_r = -c.k1 * report.right.gradient * cr as f64;
        let term_l = -c.k1 * report.left.gradient * cl as f64;
        // Toward the right neighbour is counter-clockwise about the object.
        let ccw = {
            let d = input.own.position - input.object.position;
            d.perp().normalize_or_zero()
        };
        let u_close = self.contact_guard(term_r, clearance, normal, ccw * cr as f64)
            + self.contact_guard(term_l, clearance, normal, -ccw * cl as f64);
        let q = input.object.position;
        let at_goal = input.object_at_goal || (q - c.goal).length() <= c.goal_tolerance;
        let n = self.ring.len();
        let slot_radius = self.slot_radius(n);

        // Mode transitions (Fig. 8 plus Approach, SafeStop and Done).
        let mut mode = match self.mode {
            Mode::SafeStop if self.resume_mode == Mode::Approach => Mode::Approach,
            Mode::SafeStop => Mode::Enclose,
            m => m,
        };
        // Only Approach and Enclose's return test need the slot's bearing (O(n) to find).
        let slot = matches!(mode, Mode::Approach | Mode::Enclose)
            .then(|| self.slot_target(q, me, left.position, right.position, slot_radius));
        let near_slot =
            slot.is_some_and(|s| (s - input.own.position).length() <= c.approach_tolerance);
        // Approach hands over near the slot, or when the full local closure test (overlaps
        // and winding) is nearly satisfied; pairwise overlaps alone are not enough (robots
        // clustered on one side overlap pairwise but do not wind around the object).
        let winding_ok = report.winding_margin > c.angle_margin;
        // Only from inside the slot ring: the local test passes for the middle robots of a
        // cluster far out (their own steps wind), and a robot that stops approaching there
        // holds the ring out in a lobe it never leaves, since in the band nothing pulls it in.
        let outside_ring = (input.own.position - q).length() > slot_radius + c.approach_tolerance;
        let nearly_closed = gl <= c.delta1 && gr <= c.delta1 && winding_ok && !outside_ring;
        let far =
            slot.is_some_and(|s| (s - input.own.position).length() > 2.0 * c.approach_tolerance);
        // Clustered: the overlaps hold but the chain does not wind (the winding of pairs that
        // do not overlap is meaningless, their witnesses are not in both C-obstacles).
        let clustered =
            report.winding_margin < -c.reapproach_winding && gl.max(gr) <= c.delta1 + c.hysteresis;
        mode = match mode {
            Mode::Approach if near_slot || nearly_closed => Mode::Enclose,
            Mode::Enclose if report.closed => Mode::MaintainClosure,
            // Approach ignores the cage; while lost bodies hold it, the team re-forms instead.
            Mode::Enclose if far && !reforming && (clustered || gl.max(gr) > c.reapproach_gap) => {
                Mode::Approach
            }
            // Claim hysteresis: a mild failure (every pair still overlapping by the band's
            // margin, the chain still winding) is ridden out for a few steps.
            Mode::MaintainClosure | Mode::GoToGoal | Mode::Done
                if !report.closed
                    && self.claim_misses < c.claim_grace_steps
                    && gl.max(gr) <= c.delta1 + 2.0 * c.hysteresis - widen
                    && report.winding_margin > 0.0 =>
            {
                self.claim_misses += 1;
                mode
            }
            Mode::MaintainClosure | Mode::GoToGoal | Mode::Done if !report.closed => Mode::Enclose,
            m => m,
        };
        if report.closed || !mode.claims_closure() {
            self.claim_misses = 0;
        }
        if mode.claims_closure() {
            let leave_done = (q - c.goal).length() > c.goal_tolerance + c.hysteresis;
            // Done is entered within the goal tolerance and left only beyond it + hysteresis.
            let stay_done = mode == Mode::Done && !leave_done;
            mode = if at_goal || stay_done {
                Mode::Done
            } else if cl <= 0 && cr <= 0 && input.team_closed {
                // A pair packed below δ2 transports too: eq. 6 moves the formation in
                // parallel, so it squeezes nothing, while eq. 4's jamming terms would hold the
                // robots behind the object back as those ahead drive on, stretching the ring.
                Mode::GoToGoal
            } else {
                Mode::MaintainClosure
            };
        }
        self.mode = mode;

        let re_form = reforming
            && (mode == Mode::Enclose || (mode == Mode::MaintainClosure && !input.team_closed));
        let u = match mode {
            _ if re_form => {
                let (vl, vr) = virtual_neighbours.unwrap_or((l, r));
                let virt = |k: usize, living: usize| (k != living).then(|| pose_of(k));
                self.re_form_velocity(
                    input,
                    &report,
                    (left, right),
                    (virt(vl, l), virt(vr, r)),
                    (clearance, normal),
                )
            }
            Mode::Approach => slot.map_or(DVec2::ZERO, |s| {
                self.approach_velocity(q, input.own.position, s)
            }),
            // eq. 3, plus a tangential spreading term while the winding condition fails, so a
            // robot whose overlaps hold but that sits angularly on top of a neighbour's
            // witness (a = b = 0) does not stall.
            Mode::Enclose if !winding_ok => {
                u_close
                    + self.spread_velocity(q, input.own.position, &report) * c.k1
                    + self.pull_in_velocity(q, (left, input.own, right), slot_radius, &report)
            }
            Mode::Enclose => u_close,
            // eq. 4; the goal term pauses while the team has not confirmed closure.
            Mode::MaintainClosure if input.team_closed => u_close + self.goal_term(q) * c.k2,
            // Waiting for the team: make room for a neighbour that cannot claim (beyond the paper).
            Mode::MaintainClosure => {
                u_close
                    + self.make_room_velocity(
                        input,
                        (l, r),
                        (left.position, right.position),
                        &report,
                        (clearance, normal),
                    )
            }
            // eq. 6.
            Mode::GoToGoal => self.goal_term(q) * c.k2,
            Mode::SafeStop | Mode::Done => DVec2::ZERO,
        };
        out.mode = mode;
        out.desired_velocity = u;
        let transporting =
            mode == Mode::GoToGoal || (mode == Mode::MaintainClosure && input.team_closed);
        out.command = if u == DVec2::ZERO {
            self.zero_command()
        } else {
            self.track(u, input.own.theta, transporting)
        };
        if transporting {
            out.command = self.keep_pace_ahead(out.command, input.own, q, (clearance, normal));
        }
        out.command =
            self.turn_closing_pairs(out.command, mode, input, (left, right), (gl, gr), widen);
        out.closure = report;
        out.g_left = gl;
        out.g_right = gr;
        out.coeff_left = cl;
        out.coeff_right = cr;
        out
    }

    /// A polygonal unicycle in transport that the object presses from behind (in contact, on the
    /// object's goal side) drives fast enough to keep pace with the formation along u_T: its
    /// speed along its heading becomes k2·|u_T| / cos φ (φ its heading off u_T, capped at the
    /// speed limit) instead of tracking's k2·|u_T|·cos φ. Pinned at φ by the object against its
    /// side, it could not turn to u_T, and the object, pushed by the robots behind, moved no
    /// faster than it got out of the way: a team of 19 rectangles slowed its object from 0.13
    /// to 0.02 m/s while the robots ahead that were not touching drove on, and ran out of time
    /// (campaign seed 2031 trial 32). A disc turns whatever presses it, so it is left to
    /// tracking (docs/architecture.md §4.5).
    fn keep_pace_ahead(
        &self,
        command: Command,
        own: Pose,
        object_position: DVec2,
        (clearance, normal): (f64, DVec2),
    ) -> Command {
        let c = &self.config;
        let Command::Unicycle { v, omega } = command else {
            return command;
        };
        if !self.geometry.is_polygonal() {
            return command;
        }
        let u_t = self.goal_term(object_position);
        if clearance >= c.contact_tolerance || normal.dot(u_t) <= 0.0 || v <= 0.0 {
            return command;
        }
        let along = DVec2::from_angle(own.theta).dot(u_t.normalize_or_zero());
        if along <= 0.0 {
            return command;
        }
        let pace = (c.k2 * u_t.length() / along).min(c.max_speed);
        Command::Unicycle {
            v: v.max(pace),
            omega,
        }
    }

    /// Eq. 3 on the heading. A polygonal robot's C-obstacle turns with it, so its heading moves
    /// its pairs' G, though eq. 3's gradient is in the position only. For the pairs at δ1 less
    /// the neighbour's pose uncertainty or above (those eq. 3 pulls in), by the claim's mode:
    /// - claiming, the robot also turns the way that lowers their G: the point L ahead moves at
    ///   k1 times G's rate per metre of its arc (L·ω = −k1·(∂G/∂θ)/L), added to the tracking
    ///   law's turn. Without it a differential-drive team turning to the goal opened its pairs
    ///   from the claim's edge to the truth's in a few ticks (campaign seed 2029 trial 13);
    /// - enclosing, a turn that raises the G of such a pair while it still overlaps (G ≤ 0) is
    ///   held (ω = 0, driving on): a robot dropped back to Enclose about a stalled object turned
    ///   in place towards u and opened its pair from −0.021 m to 0 in ten steps. Adding the
    ///   closing turn here too, or holding claimed robots' turns, cost more campaign trials than
    ///   it saved (docs/architecture.md §4.5).
    fn turn_closing_pairs(
        &self,
        command: Command,
        mode: Mode,
        input: &ControlInput,
        (left, right): (Pose, Pose),
        (gl, gr): (f64, f64),
        widen: f64,
    ) -> Command {
        let Command::Unicycle { v, omega } = command else {
            return command;
        };
        let c = &self.config;
        let top = c.delta1 - widen;
        let acts = mode.claims_closure() || mode == Mode::Enclose;
        if !acts || !self.geometry.is_polygonal() || gl.max(gr) < top {
            return command;
        }
        // G's rate with the own heading, by a small trial turn.
        const TURN: f64 = 1e-3;
        let turned = Pose {
            theta: input.own.theta + TURN,
            ..input.own
        };
        let mut closing_turn = 0.0;
        let mut opens_overlap = false;
        for (g, other) in [(gl, left), (gr, right)] {
            if g >= top {
                let rate = (self
                    .geometry
                    .pair(turned, other, &input.object)
                    .constraint
                    .value
                    - g)
                    / TURN;
                closing_turn -= c.k1 * rate / (c.lookahead * c.lookahead);
                opens_overlap |= g <= 0.0 && rate * omega > 0.0;
            }
        }
        let omega = match mode {
            Mode::Enclose if opens_overlap => 0.0,
            Mode::Enclose => omega,
            _ => (omega + closing_turn).clamp(-c.max_turn_rate, c.max_turn_rate),
        };
        Command::Unicycle { v, omega }
    }

    /// The closure terms never push into the object (that would squeeze it between robots and
    /// jam; only the common goal term pushes). In contact, the blocked part of a closure term
    /// is redirected along the object's surface towards (`around`, unit tangent) the
    /// neighbour, so a pair blocked across the object wraps around it instead of deadlocking.
    /// A robot the estimate says penetrates the object backs off.
    fn contact_guard(&self, u: DVec2, clearance: f64, normal: DVec2, around: DVec2) -> DVec2 {
        let c = &self.config;
        let mut u = u;
        if clearance < 0.5 * c.contact_tolerance {
            let un = u.dot(normal);
            if un < 0.0 {
                let t = around - normal * around.dot(normal);
                let t = t.normalize_or_zero();
                u += -normal * un + t * (-un);
            }
        }
        if clearance < -0.5 * c.contact_tolerance && u != DVec2::ZERO {
            u += normal * (0.5 * c.k1);
        }
        u
    }

    /// Slot: at `radius` (the slot radius), at this robot's place in the evenly spaced ring
    /// (`even_slot_direction`), or angularly midway between its two ring neighbours if that is
    /// undefined.
    fn slot_target(&self, q: DVec2, me: usize, left: DVec2, right: DVec2, radius: f64) -> DVec2 {
        let direction = self.even_slot_direction(q, me).unwrap_or_else(|| {
            let bl = (left - q).to_angle();
            let gap = ((right - q).to_angle() - bl).rem_euclid(2.0 * PI);
            DVec2::from_angle(bl + 0.5 * if gap < 1e-9 { 2.0 * PI } else { gap })
        });
        q + direction * radius
    }

    /// Unit direction from `q` of this robot's slot in the evenly spaced ring nearest to where
    /// the ring's robots stand: rank k of n at φ + 2πk/n, φ the circular mean of θ_j − 2πk/n
    /// over the ring (θ_j the bearing of the robot of rank j). Every robot computes it from
    /// the same poses, so the slots agree up to noise, keep the ring's order, and spread a
    /// clustered arrival in one move (the neighbours' midpoint leaves the middle of a cluster
    /// where it is: only its ends spread). The mean is a sum of unit bearings rotated by
    /// e^{−i2πk/n}, the rotation advanced by one complex product per robot: one sin/cos per
    /// call, not one per robot. None if the mean is undefined.
    fn even_slot_direction(&self, q: DVec2, me: usize) -> Option<DVec2> {
        let n = self.ring.len();
        let me = self.ring.rank(me)?;
        if n < 3 {
            return None;
        }
        let (sin, cos) = (2.0 * PI / n as f64).sin_cos();
        let back_one_slot = DVec2::new(cos, -sin);
        let mut back = DVec2::X;
        let mut mine = DVec2::X;
        let mut sum = DVec2::ZERO;
        for (k, j) in self.ring.order().enumerate() {
            if k == me {
                mine = back;
            }
            sum += back.rotate((self.positions[j] - q).normalize_or_zero());
            back = back_one_slot.rotate(back);
        }
        // `mine` is e^{−i2πk/n} for this robot's rank k; its conjugate turns φ to the slot.
        (sum.length() > 1e-6 * n as f64)
            .then(|| DVec2::new(mine.x, -mine.y).rotate(sum.normalize()))
    }

    /// Re-forming around lost bodies. Each living robot slides about the object towards the
    /// angular midpoint of its living neighbours (cyclic averaging spreads the living ring
    /// evenly) without passing a lost body, and towards the radius at which the smaller ring
    /// overlaps. A safety filter (Proposition 4's argument, one pair at a time) removes any
    /// component that would open a pair that overlaps now, virtual pairs with lost bodies
    /// included: each robot of a living pair removes its own share, a lost body does not move,
    /// so no overlapping pair of the virtual ring opens and the cage it forms holds.
    fn re_form_velocity(
        &self,
        input: &ControlInput,
        report: &ClosureReport,
        (left, right): (Pose, Pose),
        (lost_left, lost_right): (Option<Pose>, Option<Pose>),
        (clearance, normal): (f64, DVec2),
    ) -> DVec2 {
        let c = &self.config;
        let q = input.object.position;
        let own = input.own.position;
        let ang = |p: DVec2| {
            let d = p - q;
            d.y.atan2(d.x)
        };
        let ccw = |from: f64, to: f64| (to - from).rem_euclid(2.0 * PI);
        // Angles as CCW offsets from the living left neighbour.
        let a_l = ang(left.position);
        let mut gap = ccw(a_l, ang(right.position));
        if gap < 1e-9 {
            gap = 2.0 * PI;
        }
        let o_own = ccw(a_l, ang(own));
        let o_lo = lost_left.map_or(0.0, |p| ccw(a_l, ang(p.position)).min(o_own));
        let o_hi = lost_right.map_or(gap, |p| ccw(a_l, ang(p.position)).max(o_own));
        let rho = (own - q).length().max(1e-9);
        // Keep clear of lost bodies: pushing one into the object would jam it.
        let sep = ((2.0 * self.geometry.robot_bounding_radius() + c.reform_separation) / rho)
            .min(0.5 * (o_hi - o_lo));
        let target = reform_target(gap, (o_lo, o_hi), sep);
        let dang = target - o_own;
        let er = (own - q) / rho;
        let et = er.perp();
        // The living pair across lost bodies spans their arc: while it does not overlap, hug
        // the object (the shortest chord); otherwise hold the smaller ring's radius.
        let open_across = (lost_left.is_some() && report.left.value > c.delta1)
            || (lost_right.is_some() && report.right.value > c.delta1);
        let rho_star = if open_across {
            0.0
        } else {
            self.cage_radius(self.ring.len())
        };
        let tangential = ((dang * rho) / c.reform_ramp).clamp(-1.0, 1.0);
        let radial = ((rho_star - rho) / c.reform_ramp).clamp(-1.0, 1.0);
        let u = et * tangential * c.k1 + er * radial * c.k1;
        // In contact, the blocked radial part slides along the surface only towards the target.
        let around = if tangential.abs() > 0.1 {
            et * tangential.signum()
        } else {
            DVec2::ZERO
        };
        let u = self.contact_guard(u, clearance, normal, around);

        // Pairs to keep: every pair that overlaps now (G ≤ 0), living or with a lost body.
        let mut pairs = [(0.0, DVec2::ZERO); 4];
        let mut count = 0;
        for pair in [report.left, report.right] {
            pairs[count] = (pair.value, pair.gradient);
            count += 1;
        }
        for body in [lost_left, lost_right].into_iter().flatten() {
            let pair = self
                .geometry
                .pair(input.own, body, &input.object)
                .constraint;
            pairs[count] = (pair.value, pair.gradient);
            count += 1;
        }
        let pairs = &pairs[..count];
        let hold = c.delta1 - c.hysteresis;
        // Near the hold threshold an overlapping pair may not open any further.
        let mut u = keep_pairs(u, pairs, |g, rate| {
            g <= 0.0 && g >= hold - c.hysteresis && rate > 0.0
        });
        // Pull back into any overlapping pair that drifted past the hold threshold.
        for &(g, grad) in pairs {
            if g <= 0.0 && g > hold {
                u -= grad * (c.k1 * ((g - hold) / c.hysteresis.max(1e-6)).min(1.0));
            }
        }
        self.not_into_object(u, clearance, normal)
    }

    /// `u` without its component into the object when in contact: a filter that projects out
    /// other components can bring it back after `contact_guard` removed it.
    fn not_into_object(&self, u: DVec2, clearance: f64, normal: DVec2) -> DVec2 {
        let un = u.dot(normal);
        if clearance < 0.5 * self.config.contact_tolerance && un < 0.0 {
            u - normal * un
        } else {
            u
        }
    }

    /// Unit-bounded tangential velocity that evens the two winding steps (w_l → s → w_r about
    /// the object): counter-clockwise when the step from the left witness is the smaller.
    fn spread_velocity(&self, q: DVec2, own: DVec2, report: &ClosureReport) -> DVec2 {
        let (s1, s2) = winding_steps(q, report);
        let dang = 0.5 * (s2 - s1);
        (own - q).perp().normalize_or_zero() * (dang / 0.2).clamp(-1.0, 1.0)
    }

    /// A claimed robot waiting for its team, next to a neighbour that does not claim, slides
    /// about the object away from that neighbour, towards the angular midpoint of its two
    /// neighbours (cyclic averaging). Robots claim where they stand, so a big
    /// team keeps the uneven spacing it closed with, and a robot that ends up between two
    /// neighbours standing close together has two short winding steps: it cannot claim while
    /// they wait for it, and the team never moves. Only what keeps both pairs in the band is
    /// kept: a component that would raise a pair's G near the band's top, or lower it near the
    /// bottom, is removed (`keep_pairs`), each robot removing its own share, so no claimed pair
    /// opens (Proposition 4's argument one pair at a time, as in `re_form_velocity`).
    fn make_room_velocity(
        &self,
        input: &ControlInput,
        (l, r): (usize, usize),
        (left, right): (DVec2, DVec2),
        report: &ClosureReport,
        (clearance, normal): (f64, DVec2),
    ) -> DVec2 {
        let c = &self.config;
        let q = input.object.position;
        let own = input.own.position;
        let ang = |p: DVec2| (p - q).to_angle();
        let gap = (ang(right) - ang(left)).rem_euclid(2.0 * PI);
        let rho = (own - q).length();
        if gap < 1e-9 || rho < 1e-9 {
            return DVec2::ZERO;
        }
        let offset = (ang(own) - ang(left)).rem_euclid(2.0 * PI);
        let arc = (0.5 * gap - offset) * rho;
        // Only away from a neighbour that does not claim: spacing a closed ring evenly about q
        // is no aim in itself (about a thin object the spacing that overlaps is not even).
        let away = (!input.claims[l] && arc > 0.0) || (!input.claims[r] && arc < 0.0);
        if !away {
            return DVec2::ZERO;
        }
        let et = (own - q).perp() / rho;
        let tangential = (arc / c.reform_ramp).clamp(-1.0, 1.0);
        let u = self.contact_guard(
            et * (tangential * c.k1),
            clearance,
            normal,
            et * tangential.signum(),
        );
        let (top, bottom) = (c.delta1 - c.hysteresis, c.delta2 + c.hysteresis);
        let pairs = [report.left, report.right].map(|pair| (pair.value, pair.gradient));
        // Near either edge of the band a pair may only move back into it.
        let u = keep_pairs(u, &pairs, |g, rate| {
            (g >= top && rate > 0.0) || (g <= bottom && rate < 0.0)
        });
        self.not_into_object(u, clearance, normal)
    }

    /// Radial velocity towards the slot ring for a robot standing further out than the ring
    /// and than both its neighbours whose two steps go forward but add up to too little to
    /// claim. Standing out draws both its witnesses towards its own bearing, so both steps are
    /// short and balanced: spreading, which evens them, leaves it at rest, eq. 3 is zero in
    /// the band, and its neighbours, which claim, wait for it. Moving in widens both steps.
    fn pull_in_velocity(
        &self,
        q: DVec2,
        (left, own, right): (Pose, Pose, Pose),
        ring: f64,
        report: &ClosureReport,
    ) -> DVec2 {
        let c = &self.config;
        let (s1, s2) = winding_steps(q, report);
        let radius = |p: Pose| (p.position - q).length();
        let rho = radius(own);
        let outermost = rho > ring.max(radius(left)).max(radius(right));
        if !(s1 > 0.0 && s2 > 0.0 && outermost) || rho < 1e-9 {
            return DVec2::ZERO;
        }
        let er = (own.position - q) / rho;
        // Full speed from two approach tolerances out, none at the ring.
        let ramp = ((rho - ring) / (2.0 * c.approach_tolerance)).clamp(0.0, 1.0);
        -er * (ramp * c.k1)
    }

    /// Polar approach field: radial to the slot radius, tangential along the circle, so the
    /// robot swings around the object instead of cutting through it.
    fn approach_velocity(&self, q: DVec2, own: DVec2, slot: DVec2) -> DVec2 {
        let c = &self.config;
        let d = own - q;
        let rho = d.length().max(1e-9);
        let er = d / rho;
        let et = er.perp();
        let s = slot - q;
        let rs = s.length();
        let dang = er.perp_dot(s).atan2(er.dot(s));
        let clear = self.object_radius + self.geometry.robot_bounding_radius();
        // Tangential motion only once outside the object's bounding circle.
        let w = ((rho - clear) / c.approach_radius_margin.max(1e-6)).clamp(0.0, 1.0);
        let u = er * (rs - rho) + et * (dang * rho.max(rs) * w);
        saturate(u * c.approach_gain, c.max_speed)
    }
}

/// The re-form slot's CCW offset from the living left neighbour: the middle of the living gap,
/// kept `sep` clear of the lost bodies at offsets `o_lo` and `o_hi`. When `sep` is half their
/// arc (the most it is) the two bounds meet, and rounding can leave the lower a hair above the
/// upper: the lower then wins, where `clamp` would panic.
fn reform_target(gap: f64, (o_lo, o_hi): (f64, f64), sep: f64) -> f64 {
    let lo = o_lo + sep;
    (0.5 * gap).clamp(lo, (o_hi - sep).max(lo))
}

#[cfg(test)]
mod tests {
    use super::reform_target;

    #[test]
    fn a_re_form_target_between_lost_bodies_half_an_arc_apart_survives_rounding() {
        // Offsets for which o_lo + sep rounds above o_hi − sep with sep = (o_hi − o_lo) / 2
        // (a 64-robot realtime run's agent panicked on such a pair).
        let (o_lo, o_hi) = (0.651592972722763, 5.106623491854247);
        let sep = 0.5 * (o_hi - o_lo);
        assert!(o_lo + sep > o_hi - sep, "the rounding this test is about");
        assert_eq!(reform_target(1.0, (o_lo, o_hi), sep), o_lo + sep);
        // Away from the edge it is the gap's middle, within the bounds.
        assert_eq!(reform_target(3.0, (0.5, 5.0), 0.2), 1.5);
        assert_eq!(reform_target(0.2, (0.5, 5.0), 0.2), 0.7);
    }
}
