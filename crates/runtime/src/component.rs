//! The component life cycle: `new(config) -> start -> tick -> stop`.

use serde::de::DeserializeOwned;

use crate::error::Result;
use crate::topic::{Mailbox, Topic};

/// Static description of a component: what the runtime needs to schedule and wire it.
#[derive(Debug, Clone)]
pub struct ComponentSpec {
    /// Instance name, unique per robot (e.g. `"robot"`, `"motion_generator"`).
    pub name: String,
    /// Tick period (ns), e.g. 1_000_000 for 1 kHz.
    pub period_ns: u64,
    /// Topics whose messages are delivered to this component's inbox.
    pub subscribes: Vec<Topic>,
    /// Topics this component may publish from its outbox.
    pub publishes: Vec<Topic>,
}

/// What a component sees at each call: the node clock, its inbox (latest message per
/// subscribed topic) and its outbox (fill a slot with `msg_mut()`, then `send()`).
/// Both mailboxes are allocated once and reused every tick.
#[derive(Debug, Default)]
pub struct Io {
    /// Node time (ns): simulated time in-process, monotonic time since node start when
    /// distributed. Use it for timeouts and watchdogs.
    pub now_ns: u64,
    /// Received messages.
    pub inbox: Mailbox,
    /// Messages to publish after this tick.
    pub outbox: Mailbox,
    /// Names of the peer components currently alive (liveliness), sorted.
    pub peers: Vec<String>,
    /// Incremented whenever `peers` changes.
    pub peers_epoch: u64,
    /// True on the real clock (a Zenoh node), false on the in-process simulated clock.
    /// A component may then let background work finish late instead of waiting for it
    /// (in-process it must wait, so that runs stay deterministic).
    pub realtime: bool,
}

impl Io {
    /// Whether the peer component `name` is alive.
    pub fn peer_alive(&self, name: &str) -> bool {
        self.peers.iter().any(|p| p == name)
    }
}

/// A component: a library algorithm wrapped with the runtime's life cycle. Library crates
/// stay transport-free; a component only reads its inbox and writes its outbox.
pub trait Component: Send {
    /// Typed configuration, deserialised from the scenario/config TOML.
    type Config: DeserializeOwned;
    /// Builds the component (allocations happen here, never in `tick`).
    fn new(config: Self::Config) -> Result<Self>
    where
        Self: Sized;
    /// Name, period and wiring.
    fn spec(&self) -> ComponentSpec;
    /// Called once before the first tick.
    fn start(&mut self, io: &mut Io) -> Result<()>;
    /// Called every period; must not allocate.
    fn tick(&mut self, io: &mut Io) -> Result<()>;
    /// Called once at the end (may publish a last message).
    fn stop(&mut self, io: &mut Io) -> Result<()>;
    /// A one-line JSON summary for the run report (default: none).
    fn summary(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// Object-safe view of a [`Component`], what the schedulers hold.
pub trait Task: Send {
    /// See [`Component::spec`].
    fn spec(&self) -> ComponentSpec;
    /// See [`Component::start`].
    fn start(&mut self, io: &mut Io) -> Result<()>;
    /// See [`Component::tick`].
    fn tick(&mut self, io: &mut Io) -> Result<()>;
    /// See [`Component::stop`].
    fn stop(&mut self, io: &mut Io) -> Result<()>;
    /// See [`Component::summary`].
    fn summary(&self) -> serde_json::Value;
}

impl<C: Component> Task for C {
    fn spec(&self) -> ComponentSpec {
        Component::spec(self)
    }
    fn start(&mut self, io: &mut Io) -> Result<()> {
        Component::start(self, io)
    }
    fn tick(&mut self, io: &mut Io) -> Result<()> {
        Component::tick(self, io)
    }
    fn stop(&mut self, io: &mut Io) -> Result<()> {
        Component::stop(self, io)
    }
    fn summary(&self) -> serde_json::Value {
        Component::summary(self)
    }
}

/// Builds a boxed task from a TOML configuration table.
pub fn build<C: Component + 'static>(config: toml::Value) -> Result<Box<dyn Task>> {
    let cfg: C::Config =
        config
            .try_into()
            .map_err(|e: toml::de::Error| crate::error::RuntimeError::Config {
                what: std::any::type_name::<C>().to_owned(),
                reason: e.to_string(),
            })?;
    Ok(Box::new(C::new(cfg)?))
}
