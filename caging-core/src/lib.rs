//! The mathematics of caging (Pereira, Kumar, Campos: decentralized multirobot manipulation
//! through object closure): object closure (the paper, sections 3.1-3.4) and the switched
//! controller (section 4), as a pure library with no I/O and no allocation per control step.
//! docs/architecture.md section 4 ("The mathematics") walks through it with the paper's
//! equation numbers.
//!
//! - [`polygon`]: the convex object O and polygonal robot footprints.
//! - [`difference_body`]: D = O ⊕ (−O), whose half-planes are the pair constraints g_j.
//! - [`constraint`]: the pair test G for point, disc and polygonal robots (virtual points,
//!   Proposition 3), robust to the object's orientation interval (the paper's J_i).
//! - [`closure`]: one robot's local object-closure test against its two ring neighbours
//!   (Propositions 1 and 2) plus a winding condition.
//! - [`controller`]: the switched controller of Fig. 8 (eqs. 3-6), whose MaintainClosure mode
//!   keeps closure (eq. 7, Proposition 4).
//! - [`margins`]: the band, slot radius and length thresholds derived from the geometry, the
//!   team size and the perception error.
//! - [`feasibility`]: whether a team can ever make the closure claim at the band (sound).
//! - [`ring`]: the counter-clockwise order of the living robots about the object.
//! - [`c_space`]: robot footprints and their C-obstacles, for the two checks below.
//! - [`truth`]: exact translational caging from true poses, for monitoring (allocates).
//! - [`se2`]: sound caging under rotation and translation from true poses, by orientation
//!   slices (allocates).
//!
//! One closure test and one controller step:
//!
//! ```
//! use caging_core::{
//!     CageGeometry, ClosureInput, ControlInput, Controller, ControllerConfig, ConvexPolygon,
//!     Kinematics, ObjectEstimate, Pose, RobotShape, closure_test,
//! };
//! use glam::DVec2;
//!
//! let object = ConvexPolygon::regular(3, 0.3)?;
//! let robot = RobotShape::Disc { radius: 0.1 };
//! // Three robots facing the object's edges, close enough that their C-obstacles overlap.
//! let poses: Vec<Pose> = [60.0f64, 180.0, 300.0]
//!     .iter()
//!     .map(|deg| Pose::new(DVec2::from_angle(deg.to_radians()) * 0.3, 0.0))
//!     .collect();
//! let estimate = ObjectEstimate::default();
//!
//! let geometry = CageGeometry::new(&object, robot.clone())?;
//! let report = closure_test(&ClosureInput {
//!     geometry: &geometry,
//!     object: estimate,
//!     own: poses[0],
//!     left: poses[2],
//!     right: poses[1],
//!     overlap_threshold: -0.03,
//!     angle_margin: 0.02,
//!     contact_tolerance: 0.01,
//! });
//! assert!(report.closed);
//!
//! let mut controller =
//!     Controller::new(ControllerConfig::default(), &object, robot, Kinematics::Holonomic)?;
//! let mut input = ControlInput {
//!     own_index: 0,
//!     own: poses[0],
//!     object: estimate,
//!     inputs_valid: true,
//!     ..ControlInput::default()
//! };
//! for (k, pose) in poses.iter().enumerate() {
//!     input.teammates[k] = *pose;
//!     input.valid[k] = true;
//! }
//! let output = controller.step(&input);
//! assert_eq!(output.neighbours, Some((2, 1)));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

/// Largest team size any sample or fixed array in the workspace holds.
pub const MAX_ROBOTS: usize = 64;

pub mod c_space;
pub mod closure;
pub mod constraint;
pub mod controller;
pub mod difference_body;
pub mod feasibility;
pub mod margins;
pub mod polygon;
pub mod ring;
pub mod se2;
pub mod truth;

pub use closure::{ClosureInput, ClosureMode, ClosureReport, closure_test, team_closure};
pub use constraint::{
    ActiveConstraint, ActiveKind, CageGeometry, ObjectEstimate, PairTest, Pose, RobotShape,
    ShapeError,
};
pub use controller::{
    Command, ConfigError, ControlInput, ControlOutput, Controller, ControllerConfig, Kinematics,
    Mode, UnknownKinematics,
};
pub use difference_body::{DifferenceBody, HalfPlane};
pub use margins::{Feasibility, MarginError, MarginInputs, Margins};
pub use polygon::{ConvexPolygon, PolygonError};
pub use ring::Ring;
pub use se2::{Se2Verdict, object_caged_se2, object_caged_se2_footprints};
