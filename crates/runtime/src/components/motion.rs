//! The motion generator component: wraps a [`MotionEngine`] (the `walk` pattern generator
//! plus the `stabilizer`) with the runtime's life cycle and its safety rules.
//!
//! - It starts (and restarts) from the **measured** state: it waits for the first sensor
//!   reading and initialises the engine from it, so a motion generator restarted mid-walk
//!   takes over from where the robot actually is.
//! - **Sensor timeout.** When no sensor reading arrived for `sensor_timeout_ms` (20 ms),
//!   it asks the engine to stop safely: finish the current step and end in double support,
//!   open loop; it ignores footstep requests and reports `fault` until readings come back,
//!   then re-initialises from them and reports `standing`.
//! - Footstep requests (`append`, `replace`, `stop`) go to the engine.
//! - It publishes a joint command and a walking status every tick (200 Hz by default).

use serde::{Deserialize, de::DeserializeOwned};

use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::msg::{
    FootstepMode, FootstepRequest, JointCommand, RobotState, SensorReading, Support, WalkPhase,
};
use crate::topic::Topic;

/// What the engine reports after each step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EngineStatus {
    /// True while a step is in progress or steps are queued.
    pub walking: bool,
    /// Current support.
    pub support: Support,
    /// Steps completed since the last reset.
    pub steps_done: u32,
    /// Steps queued or in progress.
    pub steps_remaining: u32,
}

/// A walking engine: footsteps in, joint commands out.
pub trait MotionEngine: Send + 'static {
    /// Engine configuration.
    type Config: DeserializeOwned + Default + Clone + std::fmt::Debug + Send;
    /// Builds the engine (allocations happen here).
    fn new(config: Self::Config) -> Result<Self>
    where
        Self: Sized;
    /// Number of actuated joints commanded.
    fn n_joints(&self) -> usize;
    /// Whether the engine needs the robot state (base pose) besides the sensor readings:
    /// the motion generator then subscribes to it and waits for it before resetting.
    fn needs_state(&self) -> bool {
        false
    }
    /// The latest robot state (called before `reset_from` and `step` whenever one arrived).
    fn observe_state(&mut self, _state: &RobotState) {}
    /// Footstep requests refused so far (infeasible steps, too late to append).
    fn requests_rejected(&self) -> u64 {
        0
    }
    /// Engine figures for the run report (default: none).
    fn summary(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// (Re-)initialises from measured readings: standing, in double support, no steps.
    fn reset_from(&mut self, sensors: &SensorReading) -> Result<()>;
    /// Applies a footstep request (`append` or `replace`).
    fn request(&mut self, req: &FootstepRequest);
    /// Drops the queue; finish the current step and stop in double support.
    fn request_stop(&mut self);
    /// Advances by `dt_s`; `sensors` is None when the readings are stale (open loop).
    /// Writes the command body (preallocated to `n_joints`).
    fn step(
        &mut self,
        dt_s: f64,
        sensors: Option<&SensorReading>,
        cmd: &mut JointCommand,
    ) -> Result<EngineStatus>;
}

/// Configuration of [`MotionGenerator`].
#[derive(Deserialize, Clone, Debug)]
#[serde(
    deny_unknown_fields,
    default,
    bound(deserialize = "E: DeserializeOwned + Default")
)]
pub struct MotionConfig<E> {
    /// Instance name.
    pub name: String,
    /// Rate (Hz), default 200.
    pub rate_hz: f64,
    /// Sensor timeout (ms), default 20.
    pub sensor_timeout_ms: f64,
    /// Engine configuration.
    pub engine: E,
}

impl<E: Default> Default for MotionConfig<E> {
    fn default() -> Self {
        Self {
            name: "motion_generator".into(),
            rate_hz: 200.0,
            sensor_timeout_ms: 20.0,
            engine: E::default(),
        }
    }
}

/// The motion generator component.
#[derive(Debug)]
pub struct MotionGenerator<E: MotionEngine> {
    cfg: MotionConfig<E::Config>,
    engine: E,
    period_ns: u64,
    phase: WalkPhase,
    last_sensor_ns: Option<u64>,
    state_seen: bool,
    status: EngineStatus,
    sensor_timeouts: u64,
    requests_ignored: u64,
    requests_applied: u64,
    requests_rejected: u64,
    resets: u64,
    /// Steps completed in the sessions before the current one (a session ends with a reset).
    steps_before_session: u64,
}

impl<E: MotionEngine + std::fmt::Debug> MotionGenerator<E> {
    /// Current phase.
    pub fn phase(&self) -> WalkPhase {
        self.phase
    }
}

impl<E: MotionEngine + std::fmt::Debug> Component for MotionGenerator<E> {
    type Config = MotionConfig<E::Config>;

    fn new(cfg: Self::Config) -> Result<Self> {
        let period_ns = super::period_ns(&cfg.name, cfg.rate_hz)?;
        if !(cfg.sensor_timeout_ms.is_finite() && cfg.sensor_timeout_ms > 0.0) {
            return Err(RuntimeError::Config {
                what: cfg.name.clone(),
                reason: format!("sensor_timeout_ms {} must be > 0", cfg.sensor_timeout_ms),
            });
        }
        let engine = E::new(cfg.engine.clone())?;
        Ok(Self {
            cfg,
            engine,
            period_ns,
            phase: WalkPhase::Idle,
            last_sensor_ns: None,
            state_seen: false,
            status: EngineStatus::default(),
            sensor_timeouts: 0,
            requests_ignored: 0,
            requests_applied: 0,
            requests_rejected: 0,
            resets: 0,
            steps_before_session: 0,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: if self.engine.needs_state() {
                vec![Topic::Sensors, Topic::State, Topic::Footsteps]
            } else {
                vec![Topic::Sensors, Topic::Footsteps]
            },
            publishes: vec![Topic::JointCommand, Topic::WalkStatus],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let n = self.engine.n_joints();
        let c = io.outbox.joint_command.msg_mut();
        c.position.resize(n, 0.0);
        c.velocity.resize(n, 0.0);
        c.torque.resize(n, 0.0);
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        let now = io.now_ns;
        let Io { inbox, outbox, .. } = io;
        if inbox.sensors.take().is_some() {
            self.last_sensor_ns = Some(now);
        }
        if let Some(st) = inbox.state.take() {
            self.engine.observe_state(st);
            self.state_seen = true;
        }
        let state_ok = self.state_seen || !self.engine.needs_state();
        let timeout_ns = (self.cfg.sensor_timeout_ms * 1e6) as u64;
        let sensors_ok = self
            .last_sensor_ns
            .is_some_and(|t| now.saturating_sub(t) <= timeout_ns);
        let n = self.engine.n_joints();
        let measured_ok = |s: &SensorReading| s.joint_position.len() == n;

        match self.phase {
            WalkPhase::Idle | WalkPhase::Fault if sensors_ok && state_ok => {
                if let Some(s) = inbox.sensors.latest().filter(|s| measured_ok(s)) {
                    self.engine.reset_from(s)?;
                    self.resets += 1;
                    self.steps_before_session += u64::from(self.status.steps_done);
                    self.status = EngineStatus::default();
                    self.phase = WalkPhase::Standing;
                } else if inbox.sensors.latest().is_some() {
                    return Err(RuntimeError::Component {
                        component: self.cfg.name.clone(),
                        reason: format!("robot reports a joint count other than {n}"),
                    });
                }
            }
            WalkPhase::Standing | WalkPhase::Walking if !sensors_ok => {
                self.sensor_timeouts += 1;
                eprintln!(
                    "[{}] no sensor data for {} ms: stopping in double support",
                    self.cfg.name, self.cfg.sensor_timeout_ms
                );
                self.engine.request_stop();
                self.phase = WalkPhase::Stopping;
            }
            _ => {}
        }
        if let Some(req) = inbox.footsteps.take() {
            let accept = sensors_ok
                && matches!(
                    self.phase,
                    WalkPhase::Standing | WalkPhase::Walking | WalkPhase::Stopping
                );
            if !accept {
                self.requests_ignored += 1;
            } else {
                self.requests_applied += 1;
                match req.mode {
                    FootstepMode::Stop => {
                        self.engine.request_stop();
                        if self.phase == WalkPhase::Walking {
                            self.phase = WalkPhase::Stopping;
                        }
                    }
                    FootstepMode::Append | FootstepMode::Replace => {
                        let refused = self.engine.requests_rejected();
                        self.engine.request(req);
                        if self.engine.requests_rejected() > refused {
                            self.requests_applied -= 1;
                            self.requests_rejected += 1;
                            eprintln!("[{}] footstep request refused", self.cfg.name);
                        } else if self.phase == WalkPhase::Standing {
                            self.phase = WalkPhase::Walking;
                        }
                    }
                }
            }
        }

        let st = outbox.walk_status.msg_mut();
        if self.phase != WalkPhase::Idle {
            let measured = if sensors_ok {
                inbox.sensors.latest()
            } else {
                None
            };
            self.status = self.engine.step(
                self.period_ns as f64 * 1e-9,
                measured,
                outbox.joint_command.msg_mut(),
            )?;
            if !self.status.walking {
                self.phase = match self.phase {
                    WalkPhase::Stopping if !sensors_ok => WalkPhase::Fault,
                    WalkPhase::Stopping | WalkPhase::Walking => WalkPhase::Standing,
                    p => p,
                };
            } else if self.phase == WalkPhase::Standing {
                self.phase = WalkPhase::Walking;
            }
            outbox.joint_command.send();
        }
        st.phase = self.phase;
        st.support = self.status.support;
        st.steps_done = self.status.steps_done;
        st.steps_remaining = self.status.steps_remaining;
        st.sensors_ok = sensors_ok;
        outbox.walk_status.send();
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "phase": self.phase,
            "steps_done": self.status.steps_done,
            "steps_done_total": self.steps_before_session + u64::from(self.status.steps_done),
            "steps_remaining": self.status.steps_remaining,
            "sensor_timeouts": self.sensor_timeouts,
            "requests_applied": self.requests_applied,
            "requests_ignored": self.requests_ignored,
            "requests_rejected": self.requests_rejected,
            "resets": self.resets,
            "engine": self.engine.summary(),
        })
    }
}
