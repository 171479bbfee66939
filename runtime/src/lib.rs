//! The runtime every caging process uses: the fixed-layout samples, the run's iceoryx2
//! namespace and typed ports with validation on receipt, liveliness and cleanup, the scenario
//! model, the hard real-time loop, the task abstraction with its two drivers (realtime and
//! lockstep), the dead-node scanner, and the counting allocator that proves the loops allocate
//! nothing.

pub mod alloc_count;
pub mod clock;
pub mod driver;
pub mod fd_wait;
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
pub mod task;
pub mod validate;
pub mod watch;

pub use driver::{Driver, Exit, LoopConfig, RunEnd};
pub use namespace::{RunNamespace, Stage, Topic};
pub use ports::{
    IpcNode, NodeCreateError, ObjectTruth, OpenError, PublishError, Publisher, ReceiveError,
    Received, Subscriber, WorldStateView, ZeroValid, create_node,
};
pub use rt_loop::{OverrunAction, OverrunPolicy, RtConfig, RtLoop};
pub use samples::*;
pub use scenario::{ResolvedScenario, Scenario, ScenarioError};
pub use task::{CycleContext, Task, TaskPorts, Wired};
pub use validate::{Limits, Rejection, Validate};
