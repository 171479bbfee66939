//! The mathematics of caging: object closure (paper sections 3.1-3.4) and the switched
//! controller (section 4), as a pure library with no I/O and no allocation per control step.

/// Largest team size any sample or fixed array in the workspace holds.
pub const MAX_ROBOTS: usize = 64;

pub mod constraint;
pub mod difference_body;
pub mod polygon;

pub use polygon::{ConvexPolygon, PolygonError};
