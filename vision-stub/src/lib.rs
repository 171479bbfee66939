//! vision-stub: the team's cooperative perception (paper section 6) as one process.
//!
//! It is a stub in that it reads ground truth from world-sim instead of images, and a real
//! estimator in what it does with it: every camera frame, each robot measures bearings to the
//! object's visible corners from where it really is, the team shares those bearings and its
//! noisy self-localisation, and the object's pose is solved by Gauss-Newton least squares over
//! the whole team, with the covariance giving the orientation bound Δ the agents' rotation-
//! robust closure test needs. Latency (a delay line indexed by tick), frame rate, seeded
//! noise and dropouts follow the scenario's `[perception]` section.
//!
//! - [`Estimator`]: pure, allocation-free after construction; feed it truth with
//!   [`Estimator::push_truth`], take frames with [`Estimator::poll_frame`].
//! - [`bearings`]: the least-squares solver.
//! - [`corrupt`]: `--corrupt` fault injection.
//! - [`app`]: the process loop (iceoryx2 ports on the real-time loop).

pub mod cli;

pub mod app;
pub mod bearings;
pub mod corrupt;
pub mod delay;
pub mod estimator;

pub use bearings::{BearingSolution, BearingSolver, SolveFailure, wrap_angle};
pub use corrupt::{CorruptionWindow, apply_corruption};
pub use delay::DelayLine;
pub use estimator::{Estimator, EstimatorStats, FrameInfo};
