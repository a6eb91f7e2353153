//! The process's iceoryx2 node, and typed ports opened with the QoS from `interfaces`.

use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;

use iceoryx2::prelude::*;
use voliro_interfaces::Topic;

use crate::args::ServiceArgs;
use crate::doorbell::{mechanism, Doorbell, Mechanism};
use crate::faults::FaultTable;
use crate::message::Message;
use crate::ports::{OutputGate, PortFaults, Publisher, Sleeper, Subscriber, Waker};

/// A failure of the middleware, with what we were doing when it happened.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// `iceoryx2.toml` could not be loaded.
    #[error("iceoryx2 config {path}: {reason}")]
    Config { path: String, reason: String },
    /// The node could not be created.
    #[error("cannot create the iceoryx2 node `{node}`: {reason}")]
    Node { node: String, reason: String },
    /// A service could not be opened or created (often: a process of another revision, or
    /// different QoS, holds it).
    #[error("cannot open service `{service}`: {reason}")]
    Service { service: String, reason: String },
    /// A port could not be created (the service's port limits are reached).
    #[error("cannot create a {port} on `{service}`: {reason}")]
    Port {
        service: String,
        port: &'static str,
        reason: String,
    },
    /// Sending, receiving or waiting failed.
    #[error("{operation} on `{service}` failed: {reason}")]
    Io {
        service: String,
        operation: &'static str,
        reason: String,
    },
}

/// One process's connection to the stack: its node, namespace and instance id, and the gate
/// of its outputs.
pub struct Bus {
    node: Node<ipc::Service>,
    namespace: String,
    instance_id: u32,
    process_name: String,
    gate: Rc<OutputGate>,
    faults: Rc<FaultTable>,
    /// Every topic this process has a port on, and which side.
    ports: Rc<RefCell<Vec<(String, PortSide)>>>,
    /// Lockstep: a sample a port does not deliver is replaced by the last one that passed.
    lockstep: bool,
    /// Lockstep: how long a stage waits for an input of its cycle (`ServiceArgs::lockstep_wait`).
    lockstep_wait: Option<std::time::Duration>,
}

/// Which side of a topic a port is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortSide {
    Publisher,
    Subscriber,
}

impl Bus {
    /// Creates the node of `process_name`'s instance, with the iceoryx2 settings in
    /// `<config_dir>/iceoryx2.toml`. Dead nodes a `kill -9` left behind are cleaned up first.
    pub fn open(process_name: &str, args: &ServiceArgs) -> Result<Self, BusError> {
        let config = load_iceoryx2_config(&args.config_dir.join("iceoryx2.toml"))?;
        let instance_id = args.instance_id.unwrap_or_else(std::process::id);
        // The namespace and the instance are part of the node's name, so that tools can tell
        // stacks, and the two instances of a hot-swap, apart.
        let full_name = node_name(process_name, instance_id, &args.namespace);
        let node_name = NodeName::new(&full_name).map_err(|e| BusError::Node {
            node: process_name.into(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| BusError::Node {
                node: process_name.into(),
                reason: format!("{e:?}"),
            })?;
        let cleanup = node.try_cleanup_dead_nodes();
        if cleanup.cleanups > 0 {
            tracing::warn!(
                cleaned = cleanup.cleanups,
                "removed dead iceoryx2 nodes left by crashed processes"
            );
        }
        if cleanup.failed_cleanups > 0 {
            // Usually a node another process is cleaning up at this very moment.
            tracing::debug!(
                failed = cleanup.failed_cleanups,
                "could not clean up dead nodes"
            );
        }
        Ok(Self {
            node,
            namespace: args.namespace.clone(),
            instance_id,
            process_name: process_name.into(),
            gate: Rc::new(OutputGate::new()),
            faults: Rc::new(FaultTable::new(args.faults.clone())),
            ports: Rc::default(),
            lockstep: args.lockstep,
            lockstep_wait: args.lockstep_wait(),
        })
    }

    /// Lockstep: how long a stage waits for an input of its cycle; None in real time.
    pub fn lockstep_wait(&self) -> Option<std::time::Duration> {
        self.lockstep_wait
    }

    /// The gate of every output publisher of this process (see [`OutputGate`]).
    pub fn output_gate(&self) -> &OutputGate {
        &self.gate
    }

    pub(crate) fn output_gate_handle(&self) -> Rc<OutputGate> {
        self.gate.clone()
    }

    /// The faults injected into this process (see `crate::faults`).
    pub fn fault_table(&self) -> Rc<FaultTable> {
        self.faults.clone()
    }

    pub(crate) fn port_registry(&self) -> Rc<RefCell<Vec<(String, PortSide)>>> {
        self.ports.clone()
    }

    fn register(&self, topic: &str, side: PortSide) {
        let mut ports = self.ports.borrow_mut();
        if !ports.iter().any(|(t, s)| t == topic && *s == side) {
            ports.push((topic.to_string(), side));
        }
    }

    /// Cleans up the iceoryx2 resources of nodes whose processes died. Returns how many.
    pub fn clean_up_dead_nodes(&self) -> usize {
        self.node.try_cleanup_dead_nodes().cleanups as usize
    }

    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    pub fn instance_id(&self) -> u32 {
        self.instance_id
    }

    pub fn process_name(&self) -> &str {
        &self.process_name
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// A publisher of one of this process's outputs on `topic`. Every send also notifies the
    /// topic's event service, so that subscribers sleeping on it wake up. It sends only while
    /// the process's [`OutputGate`] is open (a hot-swap's replacement in shadow holds back).
    pub fn publisher<T: Message>(&self, topic: Topic<T>) -> Result<Publisher<T>, BusError> {
        self.make_publisher(topic, true, Some(self.gate.clone()))
    }

    /// A publisher that sends whatever the process's role: health, handover messages,
    /// supervisor messages.
    pub fn status_publisher<T: Message>(&self, topic: Topic<T>) -> Result<Publisher<T>, BusError> {
        self.make_publisher(topic, true, None)
    }

    /// A publisher that wakes nobody (a topic that is read, never waited on) and sends
    /// whatever the process's role; the caller decides when to send.
    pub fn quiet_publisher<T: Message>(&self, topic: Topic<T>) -> Result<Publisher<T>, BusError> {
        self.make_publisher(topic, false, None)
    }

    fn make_publisher<T: Message>(
        &self,
        topic: Topic<T>,
        notify: bool,
        gate: Option<Rc<OutputGate>>,
    ) -> Result<Publisher<T>, BusError> {
        let name = topic.service_name(&self.namespace);
        let service = self.open_pubsub(&topic, &name)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| port_error(&name, "publisher", e))?;
        let notifier = match (notify, mechanism()) {
            (false, _) => None,
            (true, Mechanism::Futex) => Some(Waker::Bell(open_bell(&name)?)),
            (true, Mechanism::Iceoryx2Event | Mechanism::Iceoryx2Eager) => Some(Waker::Event(
                self.open_event(&topic, &name)?
                    .notifier_builder()
                    .create()
                    .map_err(|e| port_error(&name, "notifier", e))?,
            )),
        };
        self.register(topic.name, PortSide::Publisher);
        Ok(Publisher::new(
            name,
            publisher,
            notifier,
            gate,
            self.instance_id,
            PortFaults::new(topic.name, self.faults.clone(), self.lockstep),
        ))
    }

    /// A subscriber that is read when the task wants (no wake-up).
    pub fn subscriber<T: Message>(
        &self,
        topic: Topic<T>,
        buffer_size: usize,
    ) -> Result<Subscriber<T>, BusError> {
        let (name, subscriber) = self.create_subscriber(&topic, buffer_size)?;
        Ok(Subscriber::new(
            name,
            subscriber,
            None,
            topic.delivery,
            PortFaults::new(topic.name, self.faults.clone(), self.lockstep),
        ))
    }

    /// A subscriber that can also sleep until its topic is published: a trigger input, or an
    /// input that lockstep waits on. With the doorbell (the default) it costs a publisher
    /// nothing while it is not asleep.
    pub fn waking_subscriber<T: Message>(
        &self,
        topic: Topic<T>,
        buffer_size: usize,
    ) -> Result<Subscriber<T>, BusError> {
        let (name, subscriber) = self.create_subscriber(&topic, buffer_size)?;
        let sleeper = match mechanism() {
            Mechanism::Futex => {
                let bell = open_bell(&name)?;
                let seen = bell.seq();
                Sleeper::Bell { bell, seen }
            }
            Mechanism::Iceoryx2Event => Sleeper::Event {
                factory: self.open_event(&topic, &name)?,
                listener: None,
            },
            Mechanism::Iceoryx2Eager => {
                let factory = self.open_event(&topic, &name)?;
                let listener = factory
                    .listener_builder()
                    .create()
                    .map_err(|e| port_error(&name, "listener", e))?;
                Sleeper::Event {
                    factory,
                    listener: Some(listener),
                }
            }
        };
        Ok(Subscriber::new(
            name,
            subscriber,
            Some(sleeper),
            topic.delivery,
            PortFaults::new(topic.name, self.faults.clone(), self.lockstep),
        ))
    }

    fn create_subscriber<T: Message>(
        &self,
        topic: &Topic<T>,
        buffer_size: usize,
    ) -> Result<
        (
            String,
            iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
        ),
        BusError,
    > {
        let name = topic.service_name(&self.namespace);
        self.register(topic.name, PortSide::Subscriber);
        let subscriber = self
            .open_pubsub(topic, &name)?
            .subscriber_builder()
            .buffer_size(buffer_size)
            .create()
            .map_err(|e| port_error(&name, "subscriber", e))?;
        Ok((name, subscriber))
    }

    fn open_pubsub<T: Message>(
        &self,
        topic: &Topic<T>,
        name: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        BusError,
    > {
        let qos = topic.qos;
        self.node
            .service_builder(&service_name(name)?)
            .publish_subscribe::<T>()
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
            .history_size(qos.history_size)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: name.into(),
                reason: format!("{e:?}"),
            })
    }

    fn open_event<T>(
        &self,
        topic: &Topic<T>,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
        let qos = topic.qos;
        self.node
            .service_builder(&service_name(name)?)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| BusError::Service {
                service: format!("{name} (event)"),
                reason: format!("{e:?}"),
            })
    }
}

fn open_bell(name: &str) -> Result<Doorbell, BusError> {
    Doorbell::open(name).map_err(|e| BusError::Service {
        service: format!("{name} (doorbell)"),
        reason: e.to_string(),
    })
}

fn service_name(name: &str) -> Result<ServiceName, BusError> {
    ServiceName::new(name).map_err(|e| BusError::Service {
        service: name.into(),
        reason: format!("invalid service name: {e:?}"),
    })
}

fn port_error(service: &str, port: &'static str, e: impl core::fmt::Debug) -> BusError {
    BusError::Port {
        service: service.into(),
        port,
        reason: format!("{e:?}"),
    }
}

/// The iceoryx2 node name of instance `instance_id` of `process` in `namespace`:
/// `process#instance@namespace`.
pub fn node_name(process: &str, instance_id: u32, namespace: &str) -> String {
    format!("{process}#{instance_id}@{namespace}")
}

/// One iceoryx2 node on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// `process#instance@namespace`, or empty if the node's details are unreadable.
    pub name: String,
    pub pid: Option<u32>,
    pub state: NodeLiveness,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeLiveness {
    Alive,
    /// Its process died without removing it; the next node created cleans it up.
    Dead,
    /// Unreadable or inconsistent.
    Unknown,
}

/// Every iceoryx2 node under the settings of `<config_dir>/iceoryx2.toml`.
pub fn list_nodes(config_dir: &Path) -> Result<Vec<NodeInfo>, BusError> {
    let config = load_iceoryx2_config(&config_dir.join("iceoryx2.toml"))?;
    let mut nodes = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        use iceoryx2::node::NodeView;
        let (view_name, pid, liveness) = match &state {
            NodeState::Alive(view) => (
                view.details().as_ref().map(|d| d.name().to_string()),
                view.id().pid::<ipc::Service>().ok(),
                NodeLiveness::Alive,
            ),
            NodeState::Dead(view) => (
                view.details().as_ref().map(|d| d.name().to_string()),
                view.id().pid::<ipc::Service>().ok(),
                NodeLiveness::Dead,
            ),
            _ => (None, None, NodeLiveness::Unknown),
        };
        nodes.push(NodeInfo {
            name: view_name.unwrap_or_default(),
            pid: pid.map(|p| p.value() as u32),
            state: liveness,
        });
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::Node {
        node: "(listing)".into(),
        reason: format!("{e:?}"),
    })?;
    Ok(nodes)
}

/// Loads the stack's iceoryx2 settings. A missing file is an error: running on iceoryx2's
/// small defaults fails later, and less clearly (too few nodes for the whole stack).
pub fn load_iceoryx2_config(path: &Path) -> Result<Config, BusError> {
    let shown = path.display().to_string();
    if !path.is_file() {
        return Err(BusError::Config {
            path: shown,
            reason: "file not found".into(),
        });
    }
    let file_path = FilePath::new(shown.as_bytes()).map_err(|e| BusError::Config {
        path: shown.clone(),
        reason: format!("{e:?}"),
    })?;
    let config = Config::from_file(&file_path).map_err(|e| BusError::Config {
        path: shown,
        reason: format!("{e:?}"),
    })?;
    // Parts of iceoryx2 consult its process-wide config; make it this file too, or it goes
    // looking for one relative to the working directory and warns when there is none. An
    // earlier call in this process already set it, which is fine.
    let _ = Config::setup_global_config_from_file(&file_path);
    Ok(config)
}
