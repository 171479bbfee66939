//! The mathematics of caging: object closure (paper sections 3.1-3.4) and the switched
//! controller (section 4), as a pure library with no I/O and no allocation per control step.

/// Largest team size any sample or fixed array in the workspace holds.
pub const MAX_ROBOTS: usize = 64;

pub mod closure;
pub mod constraint;
pub mod controller;
pub mod difference_body;
pub mod polygon;
pub mod ring;
pub mod truth;

pub use closure::{ClosureInput, ClosureReport, closure_test, team_closure};
pub use constraint::{
    ActiveConstraint, ActiveKind, CageGeometry, ObjectEstimate, PairTest, Pose, RobotShape,
    ShapeError,
};
pub use controller::{
    Command, ConfigError, ControlInput, ControlOutput, Controller, ControllerConfig, Kinematics,
    Mode,
};
pub use difference_body::{DifferenceBody, HalfPlane};
pub use polygon::{ConvexPolygon, PolygonError};
pub use ring::Ring;
