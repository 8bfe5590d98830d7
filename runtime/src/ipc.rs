//! iceoryx2 transport: typed publishers and subscribers of [`Stamped`] messages on the stack's topics.
//!
//! Set-up (node, service, ports) allocates; publishing and receiving do not touch the heap on the
//! caller's side. [`IpcWake`] is an iceoryx2 event service for wake-ups: a process blocks in
//! [`IpcWake::wait`] (with a timeout) until another one calls [`IpcWake::notify`] after publishing,
//! instead of sleep-polling its subscribers.

use crate::message::{Payload, Stamped};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
// The trait behind `dynamic_config()` (the glob import of it is shadowed by the struct above).
use iceoryx2::service::port_factory::PortFactory as _;

/// A failed iceoryx2 operation.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("iceoryx2: {op} `{topic}` failed: {detail}")]
pub struct IpcError {
    /// What was attempted.
    pub op: &'static str,
    /// Topic (or node name).
    pub topic: String,
    /// iceoryx2's error, formatted.
    pub detail: String,
}

fn err(op: &'static str, topic: &str, e: impl core::fmt::Debug) -> IpcError {
    IpcError { op, topic: topic.to_owned(), detail: format!("{e:?}") }
}

/// An iceoryx2 node (one per process or per stage).
#[derive(Debug)]
pub struct IpcNode {
    node: Node<ipc::Service>,
}

impl IpcNode {
    /// Creates the node `name`.
    pub fn new(name: &str) -> Result<Self, IpcError> {
        let node_name = NodeName::new(name).map_err(|e| err("name node", name, e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .create::<ipc::Service>()
            .map_err(|e| err("create node", name, e))?;
        Ok(Self { node })
    }

    /// Sleeps for `d` (iceoryx2's node wait); `false` when SIGINT or SIGTERM arrived, so a node's
    /// loop can end cleanly and release its shared memory.
    pub fn wait(&self, d: core::time::Duration) -> bool {
        self.node.wait(d).is_ok()
    }

    fn service<T: Payload>(
        &self,
        topic: &str,
    ) -> Result<PortFactory<ipc::Service, Stamped<T>, ()>, IpcError> {
        let name = ServiceName::new(topic).map_err(|e| err("name service", topic, e))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<Stamped<T>>()
            .max_subscribers(TOPIC_MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(|e| err("open or create service", topic, e))
    }

    /// Both ends of the event service `name`: a notifier and a listener (see [`IpcWake`]).
    pub fn wake(&self, name: &str) -> Result<IpcWake, IpcError> {
        let sname = ServiceName::new(name).map_err(|e| err("name service", name, e))?;
        let service = self
            .node
            .service_builder(&sname)
            .event()
            .max_notifiers(WAKE_MAX_PORTS)
            .max_listeners(WAKE_MAX_PORTS)
            .max_nodes(WAKE_MAX_PORTS)
            .open_or_create()
            .map_err(|e| err("open or create event service", name, e))?;
        let notifier = service.notifier_builder().create().map_err(|e| err("create notifier", name, e))?;
        let listener = service.listener_builder().create().map_err(|e| err("create listener", name, e))?;
        Ok(IpcWake { notifier, listener, _service: service })
    }

    /// Whether SIGINT or SIGTERM has arrived (without waiting).
    pub fn interrupted(&self) -> bool {
        self.node.wait(core::time::Duration::ZERO).is_err()
    }

    /// Removes the shared-memory resources of dead iceoryx2 nodes (processes that were killed without
    /// releasing them); returns how many nodes were cleaned up and how many could not be.
    pub fn cleanup_dead_nodes(&self) -> (u64, u64) {
        let s = self.node.try_cleanup_dead_nodes();
        (s.cleanups, s.failed_cleanups)
    }

    /// A publisher of `Stamped<T>` on `topic`.
    pub fn publisher<T: Payload>(&self, topic: &str) -> Result<IpcPublisher<T>, IpcError> {
        let service = self.service::<T>(topic)?;
        let publisher =
            service.publisher_builder().create().map_err(|e| err("create publisher", topic, e))?;
        Ok(IpcPublisher { publisher, _service: service })
    }

    /// A subscriber of `Stamped<T>` on `topic`.
    pub fn subscriber<T: Payload>(&self, topic: &str) -> Result<IpcSubscriber<T>, IpcError> {
        let service = self.service::<T>(topic)?;
        let subscriber =
            service.subscriber_builder().create().map_err(|e| err("create subscriber", topic, e))?;
        Ok(IpcSubscriber { subscriber, _service: service })
    }
}

/// iceoryx2 nodes on this machine whose name starts with `prefix`, alive and dead (dead ones are
/// processes killed without releasing their shared memory): `(alive, dead)`. A run that cleaned up
/// after itself leaves none.
pub fn nodes_named(prefix: &str) -> Result<(usize, usize), IpcError> {
    use iceoryx2::node::{NodeState, NodeView};
    let (mut alive, mut dead) = (0, 0);
    let named = |d: &Option<iceoryx2::node::NodeDetails>| {
        d.as_ref().is_some_and(|d| d.name().as_str().starts_with(prefix))
    };
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        match &state {
            NodeState::Alive(v) if named(v.details()) => alive += 1,
            NodeState::Dead(v) if named(v.details()) => dead += 1,
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err("list nodes", prefix, e))?;
    Ok((alive, dead))
}

/// Most subscribers of one topic. iceoryx2's default is 8, and every node of a run reads the clock:
/// with camera people and the drives behind the shared-memory CAN bus that is nine nodes, and the
/// launcher's recorder reads every topic besides.
pub const TOPIC_MAX_SUBSCRIBERS: usize = 16;

/// Most notifiers, listeners and nodes on one wake-up event service.
pub const WAKE_MAX_PORTS: usize = 16;

/// How an [`IpcWake::wait`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woken {
    /// At least one notification arrived (all pending ones are consumed).
    Event,
    /// The timeout passed without one.
    Timeout,
    /// SIGINT or SIGTERM arrived: the caller should end cleanly.
    Interrupted,
}

/// A wake-up event service shared by every process of a run: each process notifies after it
/// publishes, and each blocks in [`IpcWake::wait`] until some notification arrives or its timeout
/// passes. A notification reaches every listener, so a process may wake for a message that is not
/// for it; it checks its subscribers and waits again. A notification sent between a process's check
/// of its subscribers and its wait is not lost: it stays pending in the listener and the wait returns
/// at once.
#[derive(Debug)]
pub struct IpcWake {
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    _service: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

impl IpcWake {
    /// Wakes every listener of the service (this process's own included).
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier.notify().map(|_| ()).map_err(|e| err("notify", "wake", e))
    }

    /// Blocks until a notification arrives or `timeout` passes, consuming every pending
    /// notification. A signal other than SIGINT/SIGTERM (e.g. SIGCONT after SIGSTOP) counts as a
    /// spurious wake-up ([`Woken::Event`]); SIGINT/SIGTERM give [`Woken::Interrupted`] when `node`
    /// saw them.
    pub fn wait(&self, node: &IpcNode, timeout: core::time::Duration) -> Result<Woken, IpcError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(0) => Ok(Woken::Timeout),
            Ok(_) => Ok(Woken::Event),
            Err(ListenerWaitError::InterruptSignal) => {
                Ok(if node.interrupted() { Woken::Interrupted } else { Woken::Event })
            }
            Err(e) => Err(err("wait", "wake", e)),
        }
    }
}

/// Publishes `Stamped<T>` into shared memory.
#[derive(Debug)]
pub struct IpcPublisher<T: Payload> {
    publisher: Publisher<ipc::Service, Stamped<T>, ()>,
    _service: PortFactory<ipc::Service, Stamped<T>, ()>,
}

impl<T: Payload> IpcPublisher<T> {
    /// Writes `msg` into a loaned shared-memory sample and sends it; returns the number of subscribers
    /// reached.
    pub fn send(&self, msg: &Stamped<T>) -> Result<usize, IpcError> {
        let sample = self.publisher.loan_uninit().map_err(|e| err("loan", "publisher", e))?;
        sample.write_payload(*msg).send().map_err(|e| err("send", "publisher", e))
    }

    /// Subscribers currently connected to this publisher's service.
    pub fn subscribers(&self) -> usize {
        self._service.dynamic_config().number_of_subscribers()
    }

    /// Loans a zeroed sample, lets `fill` write it in place (no copy of the payload), and sends it.
    pub fn send_with(&self, fill: impl FnOnce(&mut Stamped<T>)) -> Result<usize, IpcError> {
        let mut sample = self.publisher.loan().map_err(|e| err("loan", "publisher", e))?;
        fill(sample.payload_mut());
        sample.send().map_err(|e| err("send", "publisher", e))
    }
}

/// Receives `Stamped<T>` from shared memory.
#[derive(Debug)]
pub struct IpcSubscriber<T: Payload> {
    subscriber: Subscriber<ipc::Service, Stamped<T>, ()>,
    _service: PortFactory<ipc::Service, Stamped<T>, ()>,
}

impl<T: Payload> IpcSubscriber<T> {
    /// Copies the oldest pending message into `out`; `false` when none was pending.
    pub fn receive_into(&self, out: &mut Stamped<T>) -> Result<bool, IpcError> {
        match self.subscriber.receive().map_err(|e| err("receive", "subscriber", e))? {
            Some(sample) => {
                *out = *sample.payload();
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Copies the newest pending message into `out`, discarding older ones; returns how many were
    /// pending (0 = nothing new).
    pub fn receive_latest(&self, out: &mut Stamped<T>) -> Result<usize, IpcError> {
        let mut n = 0;
        while self.receive_into(out)? {
            n += 1;
        }
        Ok(n)
    }
}
