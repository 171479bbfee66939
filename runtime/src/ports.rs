//! Typed publish-subscribe ports over iceoryx2 with the run's QoS, and validation on receipt.

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::{NodeBuilder, NodeName, SignalHandlingMode, ZeroCopySend, ipc};

use crate::namespace::{NamespaceError, RunNamespace, Stage, Topic};
use crate::samples::{AgentStatus, Control, Estimate, MAX_ROBOTS, StepAck, WorldState};
use crate::validate::{Limits, Rejection, Validate};

pub type IpcNode = Node<ipc::Service>;

/// Errors opening or using a port. Each names the service or node concerned.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    #[error(transparent)]
    Namespace(#[from] NamespaceError),
    #[error("cannot create iceoryx2 node {name:?}: {reason}")]
    Node { name: String, reason: String },
    #[error("cannot open service {service:?}: {reason}")]
    Service { service: String, reason: String },
    #[error("cannot create a {port} on {service:?}: {reason}")]
    Port {
        port: &'static str,
        service: String,
        reason: String,
    },
    #[error("waiting on {service:?} failed: {reason}")]
    Wait { service: String, reason: String },
    #[error("send failed: {0}")]
    Send(#[from] iceoryx2::port::SendError),
    #[error("loan failed: {0}")]
    Loan(#[from] iceoryx2::port::LoanError),
    #[error("receive failed: {0}")]
    Receive(#[from] iceoryx2::port::ReceiveError),
}

/// Quality of service of one topic, fixed here so every process opens it identically.
#[derive(Debug, Clone, Copy)]
struct Qos {
    max_publishers: usize,
    max_subscribers: usize,
    max_nodes: usize,
    /// What a loop's subscriber buffers: it reads the newest sample.
    buffer: usize,
    /// What a recording subscriber buffers (the service's maximum): it must miss nothing
    /// while it is busy writing.
    max_buffer: usize,
}

fn qos(topic: Topic) -> Qos {
    match topic {
        // Loops read the newest sample; a short buffer with safe overflow drops the oldest.
        Topic::WorldState => Qos {
            max_publishers: 2,
            max_subscribers: 8,
            max_nodes: 16,
            buffer: 4,
            max_buffer: 64,
        },
        Topic::Estimate(_) | Topic::Control(_) => Qos {
            max_publishers: 2,
            max_subscribers: 6,
            max_nodes: 12,
            buffer: 4,
            max_buffer: 16,
        },
        // Every agent publishes and every agent (plus launcher and tools) subscribes.
        Topic::Status => Qos {
            max_publishers: MAX_ROBOTS,
            max_subscribers: MAX_ROBOTS + 6,
            max_nodes: MAX_ROBOTS + 8,
            buffer: 4,
            max_buffer: 16,
        },
        // Lockstep: nothing may be dropped. The agents' service carries one ack per agent per
        // tick (plus their startup READYs); the others one per tick.
        Topic::Lockstep(Stage::Agents) => Qos {
            max_publishers: MAX_ROBOTS,
            max_subscribers: 4,
            max_nodes: MAX_ROBOTS + 8,
            buffer: 2 * MAX_ROBOTS,
            max_buffer: 2 * MAX_ROBOTS,
        },
        Topic::Lockstep(_) => Qos {
            max_publishers: 2,
            max_subscribers: MAX_ROBOTS + 4,
            max_nodes: MAX_ROBOTS + 8,
            buffer: 16,
            max_buffer: 16,
        },
    }
}

/// A sample type that travels on a topic.
pub trait Sample: ZeroCopySend + Validate + Copy + Debug + 'static {}
impl Sample for WorldState {}
impl Sample for Estimate {}
impl Sample for Control {}
impl Sample for AgentStatus {}
impl Sample for StepAck {}

/// Creates this process's node in the run's namespace. Node names (`world-sim`, `robot-3`, ...)
/// are how dead-node scans tell who died.
pub fn create_node(namespace: &RunNamespace, name: &str) -> Result<IpcNode, PortError> {
    let node_name = NodeName::new(name).map_err(|e| PortError::Node {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(namespace.config())
        // Our own handler (crate::shutdown) owns SIGTERM/SIGINT so loops end cleanly.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| PortError::Node {
            name: name.to_string(),
            reason: e.to_string(),
        })
}

fn open_service<T: Sample>(
    node: &IpcNode,
    namespace: &RunNamespace,
    topic: Topic,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    PortError,
> {
    let q = qos(topic);
    let name = namespace.service_name(topic)?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .subscriber_max_buffer_size(q.max_buffer)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| PortError::Service {
            service: topic.service_name(),
            reason: format!("{e:?}"),
        })
}

/// Publishes samples of one topic.
pub struct Publisher<T: Sample> {
    inner: IoxPublisher<ipc::Service, T, ()>,
    // The service must outlive its ports.
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
}

impl<T: Sample> Publisher<T> {
    pub fn create(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
    ) -> Result<Self, PortError> {
        let service = open_service::<T>(node, namespace, topic)?;
        let inner = service
            .publisher_builder()
            .create()
            .map_err(|e| PortError::Port {
                port: "publisher",
                service: topic.service_name(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            inner,
            _service: service,
        })
    }

    /// Writes `value` straight into a loaned shared-memory sample and sends it.
    pub fn publish(&self, value: &T) -> Result<(), PortError> {
        let sample = self.inner.loan_uninit()?;
        let sample = sample.write_payload(*value);
        sample.send()?;
        Ok(())
    }
}

/// Receives samples of one topic; invalid samples are counted and never returned.
pub struct Subscriber<T: Sample> {
    inner: IoxSubscriber<ipc::Service, T, ()>,
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    limits: Limits,
    accepted: u64,
    rejected: u64,
    last_rejection: Option<Rejection>,
}

impl<T: Sample> Subscriber<T> {
    /// A subscriber for a loop that reads the newest samples (a short buffer).
    pub fn create(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
        limits: Limits,
    ) -> Result<Self, PortError> {
        Self::with_buffer(node, namespace, topic, limits, qos(topic).buffer)
    }

    /// A subscriber that records: the longest buffer the topic allows.
    pub fn create_recording(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
        limits: Limits,
    ) -> Result<Self, PortError> {
        Self::with_buffer(node, namespace, topic, limits, qos(topic).max_buffer)
    }

    fn with_buffer(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
        limits: Limits,
        buffer: usize,
    ) -> Result<Self, PortError> {
        let service = open_service::<T>(node, namespace, topic)?;
        let inner = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| PortError::Port {
                port: "subscriber",
                service: topic.service_name(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            inner,
            _service: service,
            limits,
            accepted: 0,
            rejected: 0,
            last_rejection: None,
        })
    }

    /// Drains everything received and calls `f` on each valid sample, oldest first.
    /// Returns how many valid samples were seen.
    pub fn for_each(&mut self, mut f: impl FnMut(&T)) -> Result<usize, PortError> {
        let mut seen = 0;
        while let Some(sample) = self.inner.receive()? {
            // Copy out of shared memory first, so what is validated is what is used.
            let value: T = *sample;
            drop(sample);
            match value.validate(&self.limits) {
                Ok(()) => {
                    self.accepted += 1;
                    seen += 1;
                    f(&value);
                }
                Err(rejection) => {
                    self.rejected += 1;
                    self.last_rejection = Some(rejection);
                }
            }
        }
        Ok(seen)
    }

    /// The newest valid sample received since the last call, if any.
    pub fn latest(&mut self) -> Result<Option<T>, PortError> {
        let mut newest = None;
        self.for_each(|value| newest = Some(*value))?;
        Ok(newest)
    }

    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Samples dropped by validation so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    pub fn last_rejection(&self) -> Option<Rejection> {
        self.last_rejection
    }
}
