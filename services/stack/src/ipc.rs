//! The stack's iceoryx2 topics: one publish-subscribe service per payload, each paired with
//! an event service so subscribers sleep until data arrives (never busy polling).
//!
//! Every process opens the topics through [`Topic`], so each service is created with the same
//! limits whoever comes first. A deployment prefix (`[ipc] prefix`) keeps parallel stacks —
//! tests, two simulated vehicles on one host — apart.

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_schema::TopicPayload;
use std::fmt::Debug;
use std::marker::PhantomData;
use std::time::Duration;

/// Every process that may take part in one topic: the producer, the consumers of the chain,
/// the bridge, `profile`, `record` and a test probe, with room for a restarted process whose
/// dead predecessor is not yet cleaned up.
const MAX_PARTICIPANTS: usize = 12;
/// Publishers per topic: the producer, its restarted successor, and the bridge (remote
/// instructions) or a test's injector.
const MAX_PUBLISHERS: usize = 4;
/// Samples a subscriber holds before the oldest is overwritten (safe overflow): a slow
/// consumer reads the newest data, never a growing backlog.
const SUBSCRIBER_BUFFER: usize = 16;

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2 prefix {prefix:?} is not a valid file-name prefix: {detail}")]
    BadPrefix { prefix: String, detail: String },
    #[error("iceoryx2 root directory {dir}: {detail}")]
    BadRootDir {
        dir: std::path::PathBuf,
        detail: String,
    },
    #[error("creating iceoryx2 node {node}: {detail}")]
    Node { node: String, detail: String },
    #[error("opening topic {topic}: {detail}")]
    Open { topic: &'static str, detail: String },
    #[error("creating a {port} on topic {topic}: {detail}")]
    Port {
        topic: &'static str,
        port: &'static str,
        detail: String,
    },
    #[error("sending on topic {topic}: {detail}")]
    Send { topic: &'static str, detail: String },
    #[error("receiving on topic {topic}: {detail}")]
    Receive { topic: &'static str, detail: String },
    #[error("waiting on topic {topic}: {detail}")]
    Wait { topic: &'static str, detail: String },
}

/// A payload that travels through iceoryx2: its topic (from `ipc_schema::topics`, the one
/// table of topics) names the service.
pub trait Topic: TopicPayload + Debug + Copy + ZeroCopySend {
    /// The topic's name below the vehicle: `scene`, `verdict`, ...
    const NAME: &'static str = <Self as TopicPayload>::TOPIC.key();
}

impl<T: TopicPayload + Debug + Copy + ZeroCopySend> Topic for T {}

/// Where this process's topics live.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IpcSettings {
    /// iceoryx2 file prefix: processes see each other only under the same prefix.
    pub prefix: String,
    /// The vehicle the topics belong to (part of every service name).
    pub vehicle: String,
    /// Where iceoryx2 keeps its service and node files (`None`: its default, /tmp/iceoryx2/).
    pub root_dir: Option<std::path::PathBuf>,
}

/// One process's iceoryx2 node.
pub struct Ipc {
    node: Node<ipc::Service>,
    vehicle: String,
}

impl Ipc {
    /// The node `node_name` under `settings` (dead nodes of crashed processes are cleaned up
    /// here, so a restarted service rejoins its topics).
    pub fn open(node_name: &str, settings: &IpcSettings) -> Result<Self, IpcError> {
        set_log_level(LogLevel::Warn);
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(settings.prefix.as_bytes()).map_err(|e| IpcError::BadPrefix {
                prefix: settings.prefix.clone(),
                detail: format!("{e:?}"),
            })?;
        if let Some(dir) = &settings.root_dir {
            // iceoryx2 joins its directories to the root as text: it must end in '/'.
            let mut text = dir.display().to_string();
            if !text.ends_with('/') {
                text.push('/');
            }
            let root = Path::new(text.as_bytes()).map_err(|e| IpcError::BadRootDir {
                dir: dir.clone(),
                detail: format!("{e:?}"),
            })?;
            config.global.set_root_path(&root);
        }
        let node_error = |detail: String| IpcError::Node {
            node: node_name.to_string(),
            detail,
        };
        let name = NodeName::new(node_name).map_err(|e| node_error(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| node_error(e.to_string()))?;
        Ok(Self {
            node,
            vehicle: settings.vehicle.clone(),
        })
    }

    fn service_name<T: Topic>(&self, suffix: &str) -> Result<ServiceName, IpcError> {
        let text = format!("av/{}/{}{suffix}", self.vehicle, T::NAME);
        ServiceName::new(&text).map_err(|e| IpcError::Open {
            topic: T::NAME,
            detail: format!("service name {text:?}: {e:?}"),
        })
    }

    fn event_service(
        &self,
        topic: &'static str,
        name: &ServiceName,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        self.node
            .service_builder(name)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_PARTICIPANTS)
            .max_nodes(MAX_PARTICIPANTS + MAX_PUBLISHERS)
            .open_or_create()
            .map_err(|e| IpcError::Open {
                topic,
                detail: e.to_string(),
            })
    }

    fn pubsub<T: Topic>(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        self.node
            .service_builder(&self.service_name::<T>("")?)
            .publish_subscribe::<T>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_PARTICIPANTS)
            .max_nodes(MAX_PARTICIPANTS + MAX_PUBLISHERS)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .enable_safe_overflow(true)
            .history_size(1)
            .open_or_create()
            .map_err(|e| IpcError::Open {
                topic: T::NAME,
                detail: e.to_string(),
            })
    }

    /// A publisher of `T` that wakes the topic's subscribers on every send.
    pub fn publisher<T: Topic>(&self) -> Result<Outbox<T>, IpcError> {
        let port_error = |port, detail: String| IpcError::Port {
            topic: T::NAME,
            port,
            detail,
        };
        let publisher = self
            .pubsub::<T>()?
            .publisher_builder()
            .create()
            .map_err(|e| port_error("publisher", e.to_string()))?;
        let notifier = self
            .event_service(T::NAME, &self.service_name::<T>("/event")?)?
            .notifier_builder()
            .create()
            .map_err(|e| port_error("notifier", e.to_string()))?;
        Ok(Outbox {
            publisher,
            notifier,
            sequence: 0,
        })
    }

    /// A subscriber of `T` for reading without waking: it adds no listener, so publishers
    /// of `T` have one process fewer to notify.
    pub fn reader<T: Topic>(&self) -> Result<Reader<T>, IpcError> {
        let subscriber = self
            .pubsub::<T>()?
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port {
                topic: T::NAME,
                port: "subscriber",
                detail: e.to_string(),
            })?;
        Ok(Reader { subscriber })
    }

    /// A subscriber of `T` with the listener it sleeps on.
    pub fn subscriber<T: Topic>(&self) -> Result<Inbox<T>, IpcError> {
        let reader = self.reader::<T>()?;
        let listener = self
            .event_service(T::NAME, &self.service_name::<T>("/event")?)?
            .listener_builder()
            .create()
            .map_err(|e| IpcError::Port {
                topic: T::NAME,
                port: "listener",
                detail: e.to_string(),
            })?;
        Ok(Inbox {
            reader,
            listener,
            _payload: PhantomData,
        })
    }

    /// True once SIGTERM or SIGINT arrived (iceoryx2 catches them for every node).
    pub fn termination_requested(&self) -> bool {
        matches!(
            self.node.wait(Duration::ZERO),
            Err(NodeWaitFailure::TerminationRequest)
        )
    }

    /// Sleeps for `period` unless a termination request arrives first (then returns false).
    /// An interrupted sleep is not a request: Linux ends a sleep with EINTR when a stopped
    /// process is continued (SIGSTOP then SIGCONT, a debugger), and iceoryx2 reports that as
    /// an interrupt; the sleep goes on for the rest of `period`.
    pub fn sleep(&self, period: Duration) -> bool {
        let until = std::time::Instant::now() + period;
        loop {
            let left = until.saturating_duration_since(std::time::Instant::now());
            match self.node.wait(left) {
                Ok(()) => return true,
                Err(NodeWaitFailure::TerminationRequest) => return false,
                Err(NodeWaitFailure::Interrupt) => {
                    if self.termination_requested() {
                        return false;
                    }
                    if left.is_zero() {
                        return true;
                    }
                }
            }
        }
    }
}

/// The sending end of a topic. It numbers what it sends.
pub struct Outbox<T: Topic> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    sequence: u64,
}

impl<T: Topic> Outbox<T> {
    /// The sequence number the next message gets.
    pub fn next_sequence(&self) -> u64 {
        self.sequence + 1
    }

    /// Numbers `value`, writes it into a loaned shared-memory sample, sends it and wakes the
    /// subscribers.
    pub fn send(&mut self, value: T) -> Result<(), IpcError> {
        let send_error = |detail: String| IpcError::Send {
            topic: T::NAME,
            detail,
        };
        self.sequence += 1;
        let mut value = value;
        value.header_mut().sequence = self.sequence;
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| send_error(e.to_string()))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| send_error(e.to_string()))?;
        self.notifier
            .notify()
            .map_err(|e| send_error(format!("notify: {e}")))?;
        Ok(())
    }
}

/// The receiving end of a topic, read when the owner chooses.
pub struct Reader<T: Topic> {
    subscriber: Subscriber<ipc::Service, T, ()>,
}

impl<T: Topic> Reader<T> {
    /// Every received message, oldest first, handed to `each` as a copy.
    pub fn drain(&self, mut each: impl FnMut(T)) -> Result<usize, IpcError> {
        let mut count = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    count += 1;
                    each(*sample);
                }
                Ok(None) => return Ok(count),
                Err(e) => {
                    return Err(IpcError::Receive {
                        topic: T::NAME,
                        detail: e.to_string(),
                    });
                }
            }
        }
    }

    /// The newest received message (older ones are dropped).
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut newest = None;
        self.drain(|v| newest = Some(v))?;
        Ok(newest)
    }
}

/// The receiving end of a topic that its owner sleeps on.
pub struct Inbox<T: Topic> {
    reader: Reader<T>,
    listener: Listener<ipc::Service>,
    _payload: PhantomData<T>,
}

impl<T: Topic> Inbox<T> {
    /// Sleeps until a publisher signals new data or `timeout` passes; true when signalled.
    /// A signal (SIGTERM) ends the wait early with `false`: the caller's loop then sees the
    /// termination request.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(woken) => Ok(woken > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(IpcError::Wait {
                topic: T::NAME,
                detail: format!("{e:?}"),
            }),
        }
    }

    pub fn drain(&self, each: impl FnMut(T)) -> Result<usize, IpcError> {
        self.reader.drain(each)
    }

    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        self.reader.latest()
    }
}
