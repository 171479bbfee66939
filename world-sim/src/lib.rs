//! world-sim
