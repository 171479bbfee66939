//! Typed publish-subscribe ports over iceoryx2 with the run's QoS, and validation on receipt.

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::{NodeBuilder, NodeName, SignalHandlingMode, ZeroCopySend, ipc};

use crate::namespace::{NamespaceError, RunNamespace, Stage, Topic};
use crate::samples::{AgentStatus, Control, Estimate, MAX_ROBOTS, StepAck, WorldState};
use crate::validate::{Limits, Rejection, Validate};

mod world_view;
pub use world_view::{ObjectTruth, WorldStateView};

pub type IpcNode = Node<ipc::Service>;

/// Creating this process's iceoryx2 node failed.
#[derive(Debug, thiserror::Error)]
pub enum NodeCreateError {
    /// iceoryx2 refused the node name (too long or with characters it does not allow).
    #[error("{name:?} is not a valid iceoryx2 node name")]
    InvalidName {
        name: String,
        #[source]
        source: iceoryx2::prelude::SemanticStringError,
    },
    /// iceoryx2 could not create the node (permissions, or the run's directory).
    #[error("cannot create iceoryx2 node {name:?}")]
    Create {
        name: String,
        #[source]
        source: iceoryx2::node::NodeCreationFailure,
    },
}

/// Opening a service, or creating a port on it, failed. Each variant names the service.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The run's namespace could not derive the service's name.
    #[error(transparent)]
    Namespace(#[from] NamespaceError),
    /// The publish-subscribe service exists with other settings, or could not be created.
    #[error("cannot open service {service:?}")]
    Service {
        service: String,
        #[source]
        source: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
    },
    /// The event (wake-up) service exists with other settings, or could not be created.
    #[error("cannot open event service {service:?}")]
    Event {
        service: String,
        #[source]
        source: iceoryx2::service::builder::event::EventOpenOrCreateError,
    },
    /// No more publishers allowed on the service, or out of shared memory.
    #[error("cannot create a publisher on {service:?}")]
    Publisher {
        service: String,
        #[source]
        source: iceoryx2::port::publisher::PublisherCreateError,
    },
    /// No more subscribers allowed on the service, or a buffer larger than it allows.
    #[error("cannot create a subscriber on {service:?}")]
    Subscriber {
        service: String,
        #[source]
        source: iceoryx2::port::subscriber::SubscriberCreateError,
    },
    /// No more listeners allowed on the event service.
    #[error("cannot create a listener on {service:?}")]
    Listener {
        service: String,
        #[source]
        source: iceoryx2::port::listener::ListenerCreateError,
    },
    /// No more notifiers allowed on the event service.
    #[error("cannot create a notifier on {service:?}")]
    Notifier {
        service: String,
        #[source]
        source: iceoryx2::port::notifier::NotifierCreateError,
    },
}

/// Publishing one sample failed. The topic is kept (not its name) so the error costs no
/// allocation on the loop; the name is built when the error is shown.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// No shared-memory sample could be loaned: every one is still held by subscribers.
    #[error("cannot loan a sample on {}", .topic.service_name())]
    Loan {
        topic: Topic,
        #[source]
        source: iceoryx2::port::LoanError,
    },
    /// The loaned sample could not be delivered.
    #[error("cannot send on {}", .topic.service_name())]
    Send {
        topic: Topic,
        #[source]
        source: iceoryx2::port::SendError,
    },
}

/// Receiving from a subscriber failed (a broken connection to a publisher).
#[derive(Debug, thiserror::Error)]
#[error("cannot receive on {}", .topic.service_name())]
pub struct ReceiveError {
    pub topic: Topic,
    #[source]
    pub source: iceoryx2::port::ReceiveError,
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
        // One watcher publishes, every agent (plus launcher and tools) reads the newest.
        Topic::Deaths => Qos {
            max_publishers: 2,
            max_subscribers: MAX_ROBOTS + 6,
            max_nodes: MAX_ROBOTS + 8,
            buffer: 4,
            max_buffer: 16,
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

/// A sample type for which all-zero bytes are a valid value, so a loan can be zeroed and then
/// handed out as `&mut T` to be filled in place ([`Publisher::publish_with`]).
///
/// # Safety
/// Implement only for `#[repr(C)]` types made of integers, floats, `u8` flags and arrays of
/// them (no `bool`, no enum, no reference or pointer): every bit pattern, zero included, is a
/// valid value of such a type.
pub unsafe trait ZeroValid: Sample {}
// SAFETY: each is #[repr(C)] of integers, floats, u8 flags and arrays of those
// (runtime/src/samples.rs; docs/architecture.md, section 2).
unsafe impl ZeroValid for WorldState {}
// SAFETY: as above.
unsafe impl ZeroValid for Estimate {}
// SAFETY: as above.
unsafe impl ZeroValid for Control {}
// SAFETY: as above.
unsafe impl ZeroValid for AgentStatus {}
// SAFETY: as above.
unsafe impl ZeroValid for StepAck {}
impl Sample for WorldState {}
impl Sample for Estimate {}
impl Sample for Control {}
impl Sample for AgentStatus {}
impl Sample for StepAck {}

/// Creates this process's node in the run's namespace. Node names (`world-sim`, `robot-3`, ...)
/// are how dead-node scans tell who died.
pub fn create_node(namespace: &RunNamespace, name: &str) -> Result<IpcNode, NodeCreateError> {
    let node_name = NodeName::new(name).map_err(|source| NodeCreateError::InvalidName {
        name: name.to_string(),
        source,
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(namespace.config())
        // Our own handler (crate::shutdown) owns SIGTERM/SIGINT so loops end cleanly.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|source| NodeCreateError::Create {
            name: name.to_string(),
            source,
        })
}

fn open_service<T: Sample>(
    node: &IpcNode,
    namespace: &RunNamespace,
    topic: Topic,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    OpenError,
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
        .map_err(|source| OpenError::Service {
            service: topic.service_name(),
            source,
        })
}

/// Publishes samples of one topic.
pub struct Publisher<T: Sample> {
    inner: IoxPublisher<ipc::Service, T, ()>,
    topic: Topic,
    // The service must outlive its ports.
    _service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
}

impl<T: Sample> Publisher<T> {
    pub fn create(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
    ) -> Result<Self, OpenError> {
        let service = open_service::<T>(node, namespace, topic)?;
        let inner =
            service
                .publisher_builder()
                .create()
                .map_err(|source| OpenError::Publisher {
                    service: topic.service_name(),
                    source,
                })?;
        Ok(Self {
            inner,
            topic,
            _service: service,
        })
    }

    /// Writes `value` straight into a loaned shared-memory sample and sends it.
    pub fn publish(&self, value: &T) -> Result<(), PublishError> {
        let topic = self.topic;
        let sample = self
            .inner
            .loan_uninit()
            .map_err(|source| PublishError::Loan { topic, source })?;
        let sample = sample.write_payload(*value);
        sample
            .send()
            .map_err(|source| PublishError::Send { topic, source })?;
        Ok(())
    }

    /// The topic this publisher sends on.
    pub fn topic(&self) -> Topic {
        self.topic
    }
}

impl<T: ZeroValid> Publisher<T> {
    /// Publishes in place: loans a sample, zeroes it, lets `fill` write the fields where they
    /// lie in shared memory, and sends it. Nothing is built elsewhere and copied in, as
    /// [`Publisher::publish`] copies its value; fields `fill` leaves alone are 0.
    pub fn publish_with(&self, fill: impl FnOnce(&mut T)) -> Result<(), PublishError> {
        let topic = self.topic;
        let mut sample = self
            .inner
            .loan_uninit()
            .map_err(|source| PublishError::Loan { topic, source })?;
        // SAFETY: the pointer is to the loaned payload, valid for one T and ours alone until
        // send; zero bytes are a valid T (ZeroValid), so the payload is initialised after it.
        let mut sample = unsafe {
            sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
            sample.assume_init()
        };
        fill(sample.payload_mut());
        sample
            .send()
            .map_err(|source| PublishError::Send { topic, source })?;
        Ok(())
    }
}

/// Receives samples of one topic; invalid samples are counted and never returned.
pub struct Subscriber<T: Sample> {
    inner: IoxSubscriber<ipc::Service, T, ()>,
    topic: Topic,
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
    ) -> Result<Self, OpenError> {
        Self::with_buffer(node, namespace, topic, limits, qos(topic).buffer)
    }

    /// A subscriber that records: the longest buffer the topic allows.
    pub fn create_recording(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
        limits: Limits,
    ) -> Result<Self, OpenError> {
        Self::with_buffer(node, namespace, topic, limits, qos(topic).max_buffer)
    }

    fn with_buffer(
        node: &IpcNode,
        namespace: &RunNamespace,
        topic: Topic,
        limits: Limits,
        buffer: usize,
    ) -> Result<Self, OpenError> {
        let service = open_service::<T>(node, namespace, topic)?;
        let inner = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|source| OpenError::Subscriber {
                service: topic.service_name(),
                source,
            })?;
        Ok(Self {
            inner,
            topic,
            _service: service,
            limits,
            accepted: 0,
            rejected: 0,
            last_rejection: None,
        })
    }

    /// Drains everything received and calls `f` on each valid sample, oldest first.
    /// Returns how many valid samples were seen.
    pub fn for_each(&mut self, mut f: impl FnMut(&T)) -> Result<usize, ReceiveError> {
        let mut seen = 0;
        while let Some(value) = self.next()? {
            seen += 1;
            f(&value);
        }
        Ok(seen)
    }

    /// The oldest valid sample not yet taken, if any (invalid ones before it are counted and
    /// skipped).
    #[allow(clippy::should_implement_trait)] // fallible: not an Iterator
    pub fn next(&mut self) -> Result<Option<T>, ReceiveError> {
        let topic = self.topic;
        while let Some(sample) = self
            .inner
            .receive()
            .map_err(|source| ReceiveError { topic, source })?
        {
            // Copy out of shared memory first, so what is validated is what is used.
            let value: T = *sample;
            drop(sample);
            if self.check(&value) {
                return Ok(Some(value));
            }
        }
        Ok(None)
    }

    /// Copies the oldest valid sample not yet taken into `slot`, where the consumer keeps it,
    /// and validates it there: one copy, and what was checked is what is used whatever the
    /// publisher does. True when `slot` holds a valid sample; false when none is left (a
    /// rejected sample may then have been left in `slot`, counted, never to be used).
    pub fn next_into(&mut self, slot: &mut T) -> Result<bool, ReceiveError> {
        let topic = self.topic;
        while let Some(sample) = self
            .inner
            .receive()
            .map_err(|source| ReceiveError { topic, source })?
        {
            *slot = *sample;
            drop(sample);
            if self.check(slot) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Counts a sample as accepted or rejected; true when it may be handed out.
    fn check(&mut self, value: &T) -> bool {
        match value.validate(&self.limits) {
            Ok(()) => {
                self.accepted += 1;
                true
            }
            Err(rejection) => {
                self.rejected += 1;
                self.last_rejection = Some(rejection);
                false
            }
        }
    }

    /// Zero-copy: the oldest valid sample not yet taken, validated where it lies in shared
    /// memory and lent as a [`Received`] view (invalid ones before it are counted and
    /// released). Nothing is copied: the consumer reads the fields it needs through the view.
    /// The view borrows the subscriber, so a loop cannot hoard samples past its cycle; the
    /// sample goes back to the publisher when the view is dropped.
    ///
    /// What is validated is what the view reads as long as nobody writes the sample after it
    /// was sent (see [`Received`] for why safe Rust cannot, and what a process that writes
    /// the segment by other means can still do).
    pub fn next_in_place(&mut self) -> Result<Option<Received<'_, T>>, ReceiveError> {
        let topic = self.topic;
        while let Some(sample) = self
            .inner
            .receive()
            .map_err(|source| ReceiveError { topic, source })?
        {
            if self.check(sample.payload()) {
                return Ok(Some(Received {
                    sample,
                    _subscriber: core::marker::PhantomData,
                }));
            }
        }
        Ok(None)
    }

    /// Zero-copy: drains everything received, validates each sample in place, and lends the
    /// newest valid one as a [`Received`] view (older ones are released at once).
    pub fn latest_in_place(&mut self) -> Result<Option<Received<'_, T>>, ReceiveError> {
        let topic = self.topic;
        let mut newest = None;
        while let Some(sample) = self
            .inner
            .receive()
            .map_err(|source| ReceiveError { topic, source })?
        {
            if self.check(sample.payload()) {
                newest = Some(sample);
            }
        }
        Ok(newest.map(|sample| Received {
            sample,
            _subscriber: core::marker::PhantomData,
        }))
    }

    /// Zero-copy: calls `f` on the newest valid sample where it lies ([`Self::latest_in_place`]).
    /// Returns what `f` returned, or `None` when nothing valid arrived. `f` should read only
    /// what it needs: that is the copy this saves over [`Subscriber::latest`].
    pub fn latest_with<R>(&mut self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, ReceiveError> {
        Ok(self.latest_in_place()?.map(|view| f(&view)))
    }

    /// The topic this subscriber receives.
    pub fn topic(&self) -> Topic {
        self.topic
    }

    /// The newest valid sample received since the last call, if any, copied out of shared
    /// memory and checked as a copy, so what is checked is what is used whatever the
    /// publisher does. Older samples are validated where they lie (to be counted, and to keep
    /// the newest valid one as a fallback) and released uncopied; the newest is copied first
    /// and validated once, as the copy. Only when the newest fails is the fallback copied, and
    /// its copy checked again.
    pub fn latest(&mut self) -> Result<Option<T>, ReceiveError> {
        let topic = self.topic;
        // The newest sample before the last one that passed in place.
        let mut fallback = None;
        while let Some(sample) = self
            .inner
            .receive()
            .map_err(|source| ReceiveError { topic, source })?
        {
            // A connection that cannot be updated counts as "more to come": the sample is
            // checked in place and the next `receive` reports the failure.
            if self.inner.has_samples().unwrap_or(true) {
                if self.check(sample.payload()) {
                    fallback = Some(sample);
                }
                continue;
            }
            let value: T = *sample;
            drop(sample);
            if self.check(&value) {
                return Ok(Some(value));
            }
        }
        let Some(sample) = fallback else {
            return Ok(None);
        };
        let value: T = *sample;
        drop(sample);
        match value.validate(&self.limits) {
            Ok(()) => Ok(Some(value)),
            Err(rejection) => {
                // Written after it was checked in place: it was never valid to use.
                self.accepted -= 1;
                self.rejected += 1;
                self.last_rejection = Some(rejection);
                Ok(None)
            }
        }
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

/// A valid sample lent in place from shared memory by [`Subscriber::next_in_place`] or
/// [`Subscriber::latest_in_place`]: it derefs to the sample, and releases it to the publisher
/// when dropped.
///
/// # A publisher that keeps writing after `send`
/// The copying receive ([`Subscriber::next`], [`Subscriber::latest`]) copies a sample before
/// checking it, so what was checked is what is used whatever the publisher does. A view reads
/// shared memory after the check. That is the same only while nobody writes the sample after
/// sending it: iceoryx2's `send` consumes the publisher's only handle to the loan, so safe
/// Rust cannot, and the subscriber maps the data segment read-only. A process that writes the
/// segment by other means (unsafe code, another mapping) can change a field between the check
/// and the read. The samples hold only integers, floats and `u8` flags (no invalid bit
/// pattern) and readers index with checked access, so what it can cause is a wrong or torn
/// value, never an invalid one or a panic. A consumer that must not see even that uses the
/// copying receive.
pub struct Received<'a, T: Sample> {
    sample: iceoryx2::sample::Sample<ipc::Service, T, ()>,
    // Lent by the subscriber: it cannot receive (or be dropped) while the view is held.
    _subscriber: core::marker::PhantomData<&'a mut Subscriber<T>>,
}

impl<T: Sample> core::ops::Deref for Received<'_, T> {
    type Target = T;

    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Sample> Debug for Received<'_, T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_tuple("Received")
            .field(self.sample.payload())
            .finish()
    }
}
