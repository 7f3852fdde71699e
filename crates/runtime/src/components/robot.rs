//! The robot component: wraps a [`RobotBackend`] (the simulator today, a hardware driver
//! later) with the runtime's life cycle and its safety rules.
//!
//! Every tick (1 kHz by default) it applies the latest valid joint command, steps the
//! backend, and publishes `sensors` and `state` — whether or not anyone commands it.
//!
//! **Watchdog.** When no valid joint command arrived for `watchdog_ms` (50 ms), or none
//! ever arrived, the robot holds the posture it measured when the commands stopped, with
//! zero desired rates and the backend's holding damping. A new valid command resumes
//! command following at once (a restarted motion generator re-initialises itself from the
//! published measurements, so its first command continues from the held posture).
//!
//! Commands whose joint count differs from the robot's are rejected and counted here
//! (schema/NaN checks already happened in the transport).

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::msg::{RobotState, SceneCommand, SensorReading};
use crate::topic::Topic;

/// Joint-space target given to a backend each tick.
#[derive(Debug, Clone, Default)]
pub struct JointTarget {
    /// Desired positions.
    pub position: Vec<f64>,
    /// Desired rates.
    pub velocity: Vec<f64>,
    /// Feed-forward torques.
    pub torque: Vec<f64>,
    /// True when holding (watchdog): the backend uses its holding damping.
    pub hold: bool,
}

impl JointTarget {
    /// A zero target for `n` joints.
    pub fn zeros(n: usize) -> Self {
        Self {
            position: vec![0.0; n],
            velocity: vec![0.0; n],
            torque: vec![0.0; n],
            hold: true,
        }
    }
}

/// What the robot component drives: a simulator or a hardware driver.
pub trait RobotBackend: Send + 'static {
    /// Backend configuration.
    type Config: DeserializeOwned + Default + Clone + std::fmt::Debug + Send;
    /// Builds the backend; `seed` drives any randomness (sensor noise).
    fn new(config: Self::Config, seed: u64) -> Result<Self>
    where
        Self: Sized;
    /// Number of actuated joints.
    fn n_joints(&self) -> usize;
    /// Applies `target` for `dt_s` seconds (advances the simulation, or sends to hardware).
    fn step(&mut self, target: &JointTarget, dt_s: f64) -> Result<()>;
    /// Writes the current readings (body only; the runtime fills the header).
    fn sensors(&mut self, out: &mut SensorReading);
    /// Writes the current whole-body state (body only).
    fn state(&mut self, out: &mut RobotState);
    /// Applies an experimenter's action on the scene (simulation only; default: ignored,
    /// as a real robot does). Returns whether it was applied.
    fn scene_command(&mut self, _cmd: &SceneCommand) -> bool {
        false
    }
}

/// Configuration of [`Robot`].
#[derive(Deserialize, Clone, Debug)]
#[serde(
    deny_unknown_fields,
    default,
    bound(deserialize = "B: DeserializeOwned + Default")
)]
pub struct RobotConfig<B> {
    /// Instance name.
    pub name: String,
    /// Control rate (Hz), default 1000.
    pub rate_hz: f64,
    /// Watchdog timeout (ms), default 50.
    pub watchdog_ms: f64,
    /// Seed of the backend's randomness.
    pub seed: u64,
    /// Backend configuration.
    pub backend: B,
}

impl<B: Default> Default for RobotConfig<B> {
    fn default() -> Self {
        Self {
            name: "robot".into(),
            rate_hz: 1000.0,
            watchdog_ms: 50.0,
            seed: 0,
            backend: B::default(),
        }
    }
}

/// Command-following mode of the robot.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RobotMode {
    /// No command yet: holding the initial posture.
    Waiting,
    /// Following joint commands.
    Commanded,
    /// Watchdog tripped: holding the last measured posture with damping.
    Holding,
}

/// The robot component.
#[derive(Debug)]
pub struct Robot<B: RobotBackend> {
    cfg: RobotConfig<B::Config>,
    backend: B,
    period_ns: u64,
    target: JointTarget,
    mode: RobotMode,
    last_cmd_ns: Option<u64>,
    watchdog_trips: u64,
    commands_applied: u64,
    rejected_wrong_joints: u64,
    ticks: u64,
    last_q: Vec<f64>,
    scene_commands: u64,
}

impl<B: RobotBackend + std::fmt::Debug> Robot<B> {
    /// Current mode.
    pub fn mode(&self) -> RobotMode {
        self.mode
    }
    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }
}

impl<B: RobotBackend + std::fmt::Debug> Component for Robot<B> {
    type Config = RobotConfig<B::Config>;

    fn new(cfg: Self::Config) -> Result<Self> {
        let period_ns = super::period_ns(&cfg.name, cfg.rate_hz)?;
        if !(cfg.watchdog_ms.is_finite() && cfg.watchdog_ms > 0.0) {
            return Err(RuntimeError::Config {
                what: cfg.name.clone(),
                reason: format!("watchdog_ms {} must be > 0", cfg.watchdog_ms),
            });
        }
        let backend = B::new(cfg.backend.clone(), cfg.seed)?;
        let n = backend.n_joints();
        Ok(Self {
            cfg,
            backend,
            period_ns,
            target: JointTarget::zeros(n),
            mode: RobotMode::Waiting,
            last_cmd_ns: None,
            watchdog_trips: 0,
            commands_applied: 0,
            rejected_wrong_joints: 0,
            ticks: 0,
            last_q: Vec::new(),
            scene_commands: 0,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::JointCommand, Topic::SceneCommand],
            publishes: vec![Topic::Sensors, Topic::State],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let n = self.backend.n_joints();
        // Preallocate the outbox bodies, then hold the measured initial posture.
        io.outbox.sensors.msg_mut().joint_position.resize(n, 0.0);
        io.outbox.sensors.msg_mut().joint_velocity.resize(n, 0.0);
        self.backend.sensors(io.outbox.sensors.msg_mut());
        self.target
            .position
            .copy_from_slice(&io.outbox.sensors.msg().joint_position);
        self.target.hold = true;
        self.backend.state(io.outbox.state.msg_mut());
        self.last_q.clone_from(&io.outbox.state.msg().q);
        io.outbox.sensors.send();
        io.outbox.state.send();
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        let n = self.backend.n_joints();
        let now = io.now_ns;
        let Io { inbox, outbox, .. } = io;
        if let Some(c) = inbox.scene_command.take()
            && self.backend.scene_command(c)
        {
            self.scene_commands += 1;
        }
        if let Some(cmd) = inbox.joint_command.take() {
            if cmd.position.len() == n {
                self.target.position.copy_from_slice(&cmd.position);
                if cmd.velocity.len() == n {
                    self.target.velocity.copy_from_slice(&cmd.velocity);
                } else {
                    self.target.velocity.fill(0.0);
                }
                if cmd.torque.len() == n {
                    self.target.torque.copy_from_slice(&cmd.torque);
                } else {
                    self.target.torque.fill(0.0);
                }
                self.target.hold = false;
                self.last_cmd_ns = Some(now);
                self.mode = RobotMode::Commanded;
                self.commands_applied += 1;
            } else {
                self.rejected_wrong_joints += 1;
                if self.rejected_wrong_joints <= 20 {
                    eprintln!(
                        "[{}] rejected joint command with {} joints (robot has {n})",
                        self.cfg.name,
                        cmd.position.len()
                    );
                }
            }
        }
        let timeout_ns = (self.cfg.watchdog_ms * 1e6) as u64;
        if self.mode == RobotMode::Commanded
            && self
                .last_cmd_ns
                .is_some_and(|t| now.saturating_sub(t) > timeout_ns)
        {
            // Hold the posture measured now, with damping.
            self.mode = RobotMode::Holding;
            self.watchdog_trips += 1;
            self.target
                .position
                .copy_from_slice(&outbox.sensors.msg().joint_position);
            self.target.velocity.fill(0.0);
            self.target.torque.fill(0.0);
            self.target.hold = true;
            eprintln!(
                "[{}] watchdog: no joint command for {} ms, holding posture",
                self.cfg.name, self.cfg.watchdog_ms
            );
        }
        let dt = self.period_ns as f64 * 1e-9;
        self.backend.step(&self.target, dt)?;
        self.backend.sensors(outbox.sensors.msg_mut());
        self.backend.state(outbox.state.msg_mut());
        self.last_q.clone_from(&outbox.state.msg().q);
        outbox.sensors.send();
        outbox.state.send();
        self.ticks += 1;
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "mode": self.mode,
            "ticks": self.ticks,
            "commands_applied": self.commands_applied,
            "watchdog_trips": self.watchdog_trips,
            "rejected_wrong_joints": self.rejected_wrong_joints,
            "scene_commands_applied": self.scene_commands,
            "q": self.last_q,
        })
    }
}
