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
//! - **Engine errors** (a leg IK failure in a reset, in the pattern generator or in the
//!   stabilizer) never end the process: the component reports `fault`, counts the error
//!   (`engine_faults`), stops publishing joint commands (the robot's watchdog then holds
//!   the posture) and, `fault_retry_ms` later, re-initialises from the measured state.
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
    /// Called at start: true on the real clock (a Zenoh node), false in-process. An engine
    /// that does work in the background may then use it late rather than wait for it.
    fn set_realtime(&mut self, _realtime: bool) {}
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
    /// Delay before re-initialising after an engine error (ms), default 1000.
    pub fault_retry_ms: f64,
    /// Engine configuration.
    pub engine: E,
}

impl<E: Default> Default for MotionConfig<E> {
    fn default() -> Self {
        Self {
            name: "motion_generator".into(),
            rate_hz: 200.0,
            sensor_timeout_ms: 20.0,
            fault_retry_ms: 1000.0,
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
    /// Engine errors (reset or step failures) so far.
    engine_faults: u64,
    /// Set after an engine error: no engine step until a reset succeeds, tried from then on.
    engine_failed_until: Option<u64>,
}

impl<E: MotionEngine + std::fmt::Debug> MotionGenerator<E> {
    /// Current phase.
    pub fn phase(&self) -> WalkPhase {
        self.phase
    }

    /// Engine errors (failed resets or steps) so far.
    pub fn engine_faults(&self) -> u64 {
        self.engine_faults
    }

    /// An engine error: report `fault`, stop commanding, retry a reset later.
    fn engine_fault(&mut self, now: u64, what: &str, e: &RuntimeError) {
        self.engine_faults += 1;
        self.phase = WalkPhase::Fault;
        self.status = EngineStatus::default();
        let retry_ns = (self.cfg.fault_retry_ms * 1e6) as u64;
        self.engine_failed_until = Some(now.saturating_add(retry_ns));
        if self.engine_faults <= 20 || self.engine_faults.is_multiple_of(1000) {
            eprintln!(
                "[{}] engine error #{} while {what}: {e}; fault, retrying from the measured \
                 state in {} ms",
                self.cfg.name, self.engine_faults, self.cfg.fault_retry_ms
            );
        }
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
        if !(cfg.fault_retry_ms.is_finite() && cfg.fault_retry_ms >= 0.0) {
            return Err(RuntimeError::Config {
                what: cfg.name.clone(),
                reason: format!("fault_retry_ms {} must be >= 0", cfg.fault_retry_ms),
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
            engine_faults: 0,
            engine_failed_until: None,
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
        self.engine.set_realtime(io.realtime);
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

        let retry_ok = self.engine_failed_until.is_none_or(|t| now >= t);
        match self.phase {
            WalkPhase::Idle | WalkPhase::Fault if sensors_ok && state_ok && retry_ok => {
                if let Some(s) = inbox.sensors.latest().filter(|s| measured_ok(s)) {
                    self.steps_before_session += u64::from(self.status.steps_done);
                    self.status = EngineStatus::default();
                    match self.engine.reset_from(s) {
                        Ok(()) => {
                            self.resets += 1;
                            self.engine_failed_until = None;
                            self.phase = WalkPhase::Standing;
                        }
                        Err(e) => self.engine_fault(now, "re-initialising", &e),
                    }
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

        if self.phase != WalkPhase::Idle && self.engine_failed_until.is_none() {
            let measured = if sensors_ok {
                inbox.sensors.latest()
            } else {
                None
            };
            match self.engine.step(
                self.period_ns as f64 * 1e-9,
                measured,
                outbox.joint_command.msg_mut(),
            ) {
                Ok(s) => self.status = s,
                Err(e) => self.engine_fault(now, "stepping", &e),
            }
        }
        let st = outbox.walk_status.msg_mut();
        if self.phase != WalkPhase::Idle && self.engine_failed_until.is_none() {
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
            "engine_faults": self.engine_faults,
            "engine": self.engine.summary(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::SensorReading;

    /// An engine whose resets fail the first `fail_resets` times and whose step fails on
    /// engine tick `fail_step` (as a leg IK failure would).
    #[derive(Debug, Default, Clone, Deserialize)]
    #[serde(default)]
    struct FlakyConfig {
        fail_resets: u32,
        fail_step: Option<u64>,
    }

    #[derive(Debug)]
    struct Flaky {
        cfg: FlakyConfig,
        resets_tried: u32,
        ticks: u64,
    }

    impl MotionEngine for Flaky {
        type Config = FlakyConfig;
        fn new(cfg: FlakyConfig) -> Result<Self> {
            Ok(Self {
                cfg,
                resets_tried: 0,
                ticks: 0,
            })
        }
        fn n_joints(&self) -> usize {
            2
        }
        fn reset_from(&mut self, _s: &SensorReading) -> Result<()> {
            self.resets_tried += 1;
            if self.resets_tried <= self.cfg.fail_resets {
                return Err(RuntimeError::Component {
                    component: "flaky".into(),
                    reason: "foot pose unreachable".into(),
                });
            }
            Ok(())
        }
        fn request(&mut self, _req: &FootstepRequest) {}
        fn request_stop(&mut self) {}
        fn step(
            &mut self,
            _dt_s: f64,
            _sensors: Option<&SensorReading>,
            cmd: &mut JointCommand,
        ) -> Result<EngineStatus> {
            self.ticks += 1;
            if self.cfg.fail_step == Some(self.ticks) {
                return Err(RuntimeError::Component {
                    component: "flaky".into(),
                    reason: "leg IK failed".into(),
                });
            }
            cmd.position.fill(0.1);
            Ok(EngineStatus::default())
        }
    }

    /// Runs `n` 5 ms ticks with fresh sensor readings; returns the joint commands sent.
    fn run(mg: &mut MotionGenerator<Flaky>, io: &mut Io, t: &mut u64, n: usize) -> usize {
        let mut src = crate::topic::Mailbox::default();
        src.sensors.msg_mut().joint_position = vec![0.0; 2];
        let mut sent = 0;
        for _ in 0..n {
            src.sensors.send();
            io.now_ns = *t;
            io.inbox.deliver_from(&src, Topic::Sensors, *t);
            mg.tick(io).unwrap();
            if io.outbox.joint_command.is_fresh() {
                sent += 1;
            }
            io.outbox.clear_fresh(Topic::JointCommand);
            io.outbox.clear_fresh(Topic::WalkStatus);
            *t += 5_000_000;
        }
        sent
    }

    #[test]
    fn failed_reset_is_a_counted_fault_retried_later() {
        let cfg = MotionConfig {
            fault_retry_ms: 100.0,
            engine: FlakyConfig {
                fail_resets: 2,
                fail_step: None,
            },
            ..MotionConfig::default()
        };
        let mut mg = MotionGenerator::<Flaky>::new(cfg).unwrap();
        let mut io = Io::default();
        mg.start(&mut io).unwrap();
        let mut t = 0;
        // First reset fails: fault, counted, no command for the retry delay (20 ticks).
        assert_eq!(run(&mut mg, &mut io, &mut t, 10), 0);
        assert_eq!(mg.phase(), WalkPhase::Fault);
        assert_eq!(mg.engine_faults(), 1);
        assert_eq!(io.outbox.walk_status.msg().phase, WalkPhase::Fault);
        // The second fails 100 ms later, the third succeeds 100 ms after that.
        assert_eq!(run(&mut mg, &mut io, &mut t, 20), 0);
        assert_eq!(mg.engine_faults(), 2);
        let sent = run(&mut mg, &mut io, &mut t, 30);
        assert!(sent > 0 && sent < 30, "{sent}");
        assert_eq!(mg.phase(), WalkPhase::Standing);
        assert_eq!(mg.engine_faults(), 2);
        assert_eq!(mg.summary()["resets"], 1);
    }

    #[test]
    fn failed_step_stops_commanding_then_recovers_from_the_measured_state() {
        let cfg = MotionConfig {
            fault_retry_ms: 50.0,
            engine: FlakyConfig {
                fail_resets: 0,
                fail_step: Some(5),
            },
            ..MotionConfig::default()
        };
        let mut mg = MotionGenerator::<Flaky>::new(cfg).unwrap();
        let mut io = Io::default();
        mg.start(&mut io).unwrap();
        let mut t = 0;
        assert_eq!(run(&mut mg, &mut io, &mut t, 4), 4);
        // Tick 5 fails: no command (the robot's watchdog holds), fault for 50 ms.
        assert_eq!(run(&mut mg, &mut io, &mut t, 1), 0);
        assert_eq!(mg.phase(), WalkPhase::Fault);
        assert_eq!(mg.engine_faults(), 1);
        assert_eq!(run(&mut mg, &mut io, &mut t, 9), 0);
        // Then a reset from the measured state, and commands again.
        assert_eq!(run(&mut mg, &mut io, &mut t, 10), 10);
        assert_eq!(mg.phase(), WalkPhase::Standing);
        assert_eq!(mg.summary()["resets"], 2);
    }
}
