//! Small components for testing and benchmarking the runtime and its transports.

use serde::Deserialize;

use crate::component::{Component, ComponentSpec, Io};
use crate::error::Result;
use crate::topic::Topic;

/// Configuration of [`Counter`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct CounterConfig {
    /// Instance name.
    pub name: String,
    /// Tick rate (Hz).
    pub rate_hz: f64,
    /// Payload length (f64 values) of each ping.
    pub payload: usize,
}

impl Default for CounterConfig {
    fn default() -> Self {
        Self {
            name: "counter".into(),
            rate_hz: 100.0,
            payload: 0,
        }
    }
}

/// Publishes `ping` with an increasing count every tick; listens to `pong` and counts the
/// replies and their echo latency (in ticks).
#[derive(Debug)]
pub struct Counter {
    cfg: CounterConfig,
    period_ns: u64,
    count: u64,
    pongs: u64,
    last_pong: Option<u64>,
    out_of_order: u64,
}

impl Counter {
    /// Replies received.
    pub fn pongs(&self) -> u64 {
        self.pongs
    }
}

impl Component for Counter {
    type Config = CounterConfig;
    fn new(cfg: CounterConfig) -> Result<Self> {
        let period_ns = super::period_ns(&cfg.name, cfg.rate_hz)?;
        Ok(Self {
            cfg,
            period_ns,
            count: 0,
            pongs: 0,
            last_pong: None,
            out_of_order: 0,
        })
    }
    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::Pong],
            publishes: vec![Topic::Ping],
        }
    }
    fn start(&mut self, io: &mut Io) -> Result<()> {
        io.outbox.ping.msg_mut().data.resize(self.cfg.payload, 0.0);
        Ok(())
    }
    fn tick(&mut self, io: &mut Io) -> Result<()> {
        if let Some(p) = io.inbox.pong.take() {
            self.pongs += 1;
            if self.last_pong.is_some_and(|l| p.count <= l) {
                self.out_of_order += 1;
            }
            self.last_pong = Some(p.count);
        }
        let m = io.outbox.ping.msg_mut();
        m.count = self.count;
        for (i, x) in m.data.iter_mut().enumerate() {
            *x = (self.count + i as u64) as f64;
        }
        io.outbox.ping.send();
        self.count += 1;
        Ok(())
    }
    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }
    fn summary(&self) -> serde_json::Value {
        serde_json::json!({"sent": self.count, "pongs": self.pongs, "last_pong": self.last_pong,
            "out_of_order": self.out_of_order})
    }
}

/// Configuration of [`Echo`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct EchoConfig {
    /// Instance name.
    pub name: String,
    /// Tick rate (Hz).
    pub rate_hz: f64,
}

impl Default for EchoConfig {
    fn default() -> Self {
        Self {
            name: "echo".into(),
            rate_hz: 1000.0,
        }
    }
}

/// Replies to each `ping` with a `pong` carrying the same count and payload.
#[derive(Debug)]
pub struct Echo {
    cfg: EchoConfig,
    period_ns: u64,
    echoed: u64,
}

impl Component for Echo {
    type Config = EchoConfig;
    fn new(cfg: EchoConfig) -> Result<Self> {
        let period_ns = super::period_ns(&cfg.name, cfg.rate_hz)?;
        Ok(Self {
            cfg,
            period_ns,
            echoed: 0,
        })
    }
    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::Ping],
            publishes: vec![Topic::Pong],
        }
    }
    fn start(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }
    fn tick(&mut self, io: &mut Io) -> Result<()> {
        let Io { inbox, outbox, .. } = io;
        if let Some(p) = inbox.ping.take() {
            let out = outbox.pong.msg_mut();
            out.count = p.count;
            out.data.clone_from(&p.data);
            outbox.pong.send();
            self.echoed += 1;
        }
        Ok(())
    }
    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }
    fn summary(&self) -> serde_json::Value {
        serde_json::json!({"echoed": self.echoed})
    }
}
