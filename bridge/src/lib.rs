//! The run's topics across hosts: each host's `caging-bridge` carries the fixed-layout samples
//! between its iceoryx2 namespace and Zenoh (docs/architecture.md, section 1.1). Only this crate
//! links Zenoh; the launcher starts the bridge as a separate executable.

pub mod bench;
pub mod bridge;
pub mod layout;
pub mod private_host;
pub mod wait;

pub use bridge::{BridgeConfig, BridgeError, BridgeReport, RouteReport, StatusChange, run};
