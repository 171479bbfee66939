//! The runtime every caging process uses: the fixed-layout samples, the run's iceoryx2
//! namespace and typed ports with validation on receipt, liveliness and cleanup, the scenario
//! model, and the hard real-time loop.

pub mod clock;
pub mod liveliness;
pub mod lockstep;
pub mod logging;
pub mod namespace;
pub mod ports;
pub mod rt_loop;
pub mod samples;
pub mod scenario;
pub mod shutdown;
pub mod stats;
pub mod validate;

pub use namespace::{RunNamespace, Stage, Topic};
pub use ports::{IpcNode, PortError, Publisher, Subscriber, create_node};
pub use rt_loop::{OverrunAction, OverrunPolicy, RtConfig, RtLoop};
pub use samples::*;
pub use scenario::{ResolvedScenario, Scenario, ScenarioError};
pub use validate::{Limits, Rejection, Validate};
