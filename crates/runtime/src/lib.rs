//! `runtime`: the component runtime of walkvision.
//!
//! The paper's system (Stasse et al. 2008, sec. 2) is a set of servers — low-level vision,
//! world model, visual attention, path planner, motion generator — spread over up to four
//! computers. walkvision keeps that shape with **components** that share one life cycle
//! ([`Component`]: `new(config) -> start -> tick -> stop`) and talk only through **typed
//! messages** ([`msg`]) on named topics ([`Topic`]). The same components run
//!
//! - **in-process** ([`InProcess`]): one process, a simulated clock, a fixed schedule
//!   (robot at 1 kHz, motion generator at 200 Hz) — deterministic, so the same scenario
//!   and seed give bit-identical logs; or
//! - **distributed** ([`node::run_node`]): one component per process, on the real clock,
//!   over Zenoh with key expressions `walkvision/<robot>/<topic>`, JSON payloads (see
//!   `docs/protocol.md`), liveliness tokens, optional user/password authentication.
//!
//! Every topic can be recorded to MCAP ([`record::Recorder`], JSON + jsonschema,
//! Foxglove-compatible). Safety rules live in the components: the robot's 50 ms command
//! watchdog ([`components::robot`]), the motion generator's sensor timeout
//! ([`components::motion`]), and validation of every received message (schema name and
//! version, robot name, finite numbers, array sizes) in the transport.
//!
//! Library crates (`walk`, `sim`, `stabilizer`) stay transport-free: a component wraps
//! them through a backend trait ([`components::robot::RobotBackend`],
//! [`components::motion::MotionEngine`]).

pub mod component;
pub mod components;
pub mod error;
pub mod inprocess;
pub mod msg;
pub mod node;
pub mod pendulum;
pub mod record;
pub mod room;
pub mod scenario;
pub mod topic;

pub use component::{Component, ComponentSpec, Io, Task};
pub use error::{Result, RuntimeError};
pub use inprocess::InProcess;
pub use msg::{Message, SCHEMA_VERSION};
pub use topic::{Mailbox, Slot, Topic};
