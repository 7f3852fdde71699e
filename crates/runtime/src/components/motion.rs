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
//! - **Exactly-once steps.** Every footstep carries an id (> 0, increasing in execution
//!   order). The component keeps the id of the latest step completed (`last_step_done`,
//!   acknowledged in every walking status) across its re-initialisations, and drops from a
//!   request the steps already walked or already queued (a request resent after a lost
//!   status). Steps that a previous session may have walked without acknowledging them
//!   (those it held when it was interrupted; after a process restart, any leading step)
//!   are compared with the robot's measured feet while standing: a step whose foot already
//!   stands on its target is acknowledged as done and not walked again.
//! - It publishes a joint command and a walking status every tick (200 Hz by default).

use serde::{Deserialize, de::DeserializeOwned};

use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::msg::{
    Footstep, FootstepMode, FootstepRequest, JointCommand, MAX_FOOTSTEPS, RequestResult,
    RobotState, SensorReading, Support, WalkPhase,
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
    /// Id of the latest step completed since the last reset (0: none).
    pub last_done_id: u64,
    /// Id of the step in progress or next to start (0: none).
    pub current_id: u64,
    /// Largest step id the engine holds (queued, being built or in progress; 0: none).
    pub last_queued_id: u64,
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
    /// Whether the robot, as last measured, stands with `step.foot` on the step's target
    /// (within the engine's tolerance): a step walked by an earlier session whose
    /// completion was not acknowledged. Default: false (an engine without feet).
    fn stands_on(&mut self, _step: &Footstep) -> bool {
        false
    }
    /// Called at start: true on the real clock (a Zenoh node), false in-process. An engine
    /// that does work in the background may then use it late rather than wait for it.
    fn set_realtime(&mut self, _realtime: bool) {}
    /// Engine figures for the run report (default: none).
    fn summary(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// The planned configuration of the last step (`[x, y, z, qw, qx, qy, qz, joints...]`,
    /// before any stabilizer) and the planned CoM, when the engine plans one (default:
    /// none). Published on `planned_state`.
    fn planned(&self) -> Option<(&[f64], [f64; 3])> {
        None
    }
    /// (Re-)initialises from measured readings: standing, in double support, no steps.
    fn reset_from(&mut self, sensors: &SensorReading) -> Result<()>;
    /// Applies a footstep request (`append` or `replace`). Its steps have ids greater than
    /// every step the engine completed or holds (`replace`: than the step in progress);
    /// the engine reports them in [`EngineStatus`].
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
    /// Engine errors (reset or step failures) so far.
    engine_faults: u64,
    /// Set after an engine error: no engine step until a reset succeeds, tried from then on.
    engine_failed_until: Option<u64>,
    /// Acknowledged: id of the latest step completed in this process (0: none).
    done_id: u64,
    /// Ids in `(done_id, doubt_to]` may have been walked by an earlier session without
    /// acknowledgement: checked against the measured feet. `u64::MAX` in a fresh process.
    doubt_to: u64,
    /// Steps completed by the engine in this process (each id once).
    steps_walked: u64,
    /// Steps acknowledged from the measured feet (walked by an earlier session).
    steps_found_walked: u64,
    /// Steps dropped from requests as already walked or queued.
    steps_duplicate: u64,
    /// Latest request handled and how.
    request_id: u64,
    request_result: RequestResult,
    /// Engine refusals already reported.
    rejected_seen: u64,
    /// The request passed to the engine (filtered), preallocated.
    filtered: FootstepRequest,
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

    /// Id of the latest step acknowledged as done.
    pub fn last_step_done(&self) -> u64 {
        self.done_id
    }

    /// Records the engine's completions of this tick.
    fn note_done(&mut self, s: &EngineStatus) {
        if s.last_done_id > self.done_id {
            self.done_id = s.last_done_id;
        }
    }

    /// Copies the steps of `req` that are new into `self.filtered` (see the module doc):
    /// ids above the acknowledged one and, for `append`, above those the engine holds
    /// (`replace`: above the step in progress); then, while standing, drops the leading
    /// steps a previous session may have walked and whose foot stands on the target.
    fn filter_request(&mut self, req: &FootstepRequest) {
        let floor = self.done_id.max(match req.mode {
            FootstepMode::Replace => self.status.current_id,
            _ => self.status.last_queued_id,
        });
        let f = &mut self.filtered;
        f.id = req.id;
        f.mode = req.mode;
        f.steps.clear();
        for st in &req.steps {
            if st.id > floor {
                f.steps.push(*st);
            } else {
                self.steps_duplicate += 1;
            }
        }
        let standing = self.phase == WalkPhase::Standing
            && !self.status.walking
            && self.status.steps_remaining == 0;
        if !standing {
            return;
        }
        let mut skip = 0;
        while skip < self.filtered.steps.len() {
            let st = self.filtered.steps[skip];
            if st.id > self.doubt_to || !self.engine.stands_on(&st) {
                break;
            }
            self.done_id = st.id;
            self.steps_found_walked += 1;
            skip += 1;
        }
        if skip > 0 {
            eprintln!(
                "[{}] {skip} step(s) up to id {} found already walked (measured feet): \
                 acknowledged, not walked again",
                self.cfg.name, self.done_id
            );
            self.filtered.steps.drain(..skip);
        }
        // Whatever this session now walks, it knows: no more doubt until a reset.
        self.doubt_to = 0;
    }

    /// An engine error: report `fault`, stop commanding, retry a reset later.
    fn engine_fault(&mut self, now: u64, what: &str, e: &RuntimeError) {
        self.engine_faults += 1;
        self.phase = WalkPhase::Fault;
        if self.doubt_to != u64::MAX {
            self.doubt_to = self.doubt_to.max(self.status.last_queued_id);
        }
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
            engine_faults: 0,
            engine_failed_until: None,
            done_id: 0,
            doubt_to: u64::MAX,
            steps_walked: 0,
            steps_found_walked: 0,
            steps_duplicate: 0,
            request_id: 0,
            request_result: RequestResult::None,
            rejected_seen: 0,
            filtered: FootstepRequest {
                steps: Vec::with_capacity(MAX_FOOTSTEPS),
                ..FootstepRequest::default()
            },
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
            publishes: vec![Topic::JointCommand, Topic::WalkStatus, Topic::PlannedState],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let n = self.engine.n_joints();
        let c = io.outbox.joint_command.msg_mut();
        c.position.resize(n, 0.0);
        c.velocity.resize(n, 0.0);
        c.torque.resize(n, 0.0);
        // The planned configuration: free flyer (7) and the joints, filled per tick.
        io.outbox.planned_state.msg_mut().q.reserve(n + 7);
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
                    // The steps the interrupted session held may have been walked (or
                    // half walked) without acknowledgement: check them against the feet.
                    if self.doubt_to != u64::MAX {
                        self.doubt_to = self.doubt_to.max(self.status.last_queued_id);
                    }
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
            self.request_id = req.id;
            if !accept {
                self.requests_ignored += 1;
                self.request_result = RequestResult::Ignored;
            } else {
                match req.mode {
                    FootstepMode::Stop => {
                        self.requests_applied += 1;
                        self.request_result = RequestResult::Stopped;
                        self.engine.request_stop();
                        if self.phase == WalkPhase::Walking {
                            self.phase = WalkPhase::Stopping;
                        }
                    }
                    FootstepMode::Append | FootstepMode::Replace => {
                        self.filter_request(req);
                        if self.filtered.steps.is_empty() {
                            self.requests_applied += 1;
                            self.request_result = RequestResult::Duplicate;
                        } else {
                            let refused = self.engine.requests_rejected();
                            self.engine.request(&self.filtered);
                            if self.engine.requests_rejected() > refused {
                                self.requests_rejected += 1;
                                self.request_result = RequestResult::Rejected;
                                eprintln!(
                                    "[{}] footstep request {} refused",
                                    self.cfg.name, req.id
                                );
                            } else {
                                self.requests_applied += 1;
                                self.request_result = RequestResult::Accepted;
                                if self.phase == WalkPhase::Standing {
                                    self.phase = WalkPhase::Walking;
                                }
                            }
                            self.rejected_seen = self.engine.requests_rejected();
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
                Ok(s) => {
                    if s.steps_done > self.status.steps_done {
                        self.steps_walked += u64::from(s.steps_done - self.status.steps_done);
                    }
                    self.note_done(&s);
                    self.status = s;
                }
                Err(e) => self.engine_fault(now, "stepping", &e),
            }
            if let Some((q, com)) = self.engine.planned() {
                let m = outbox.planned_state.msg_mut();
                m.q.clear();
                m.q.extend_from_slice(q);
                m.v.clear();
                m.com = com;
                m.fallen = false;
                outbox.planned_state.send();
            }
            // A refusal found later (a background build that failed).
            let rejected = self.engine.requests_rejected();
            if rejected > self.rejected_seen {
                self.rejected_seen = rejected;
                if self.request_result == RequestResult::Accepted {
                    self.request_result = RequestResult::Rejected;
                    self.requests_applied = self.requests_applied.saturating_sub(1);
                    self.requests_rejected += 1;
                }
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
        st.request_id = self.request_id;
        st.request_result = self.request_result;
        st.last_step_done = self.done_id;
        st.current_step = self.status.current_id;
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
            "steps_done_total": self.steps_walked,
            "steps_found_walked": self.steps_found_walked,
            "steps_duplicate": self.steps_duplicate,
            "last_step_done": self.done_id,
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

    mod ids {
        use super::super::*;
        use crate::components::test_gait::{TestGait, TestGaitConfig};
        use crate::msg::{Foot, Footstep, WalkingStatus};
        use crate::topic::{Mailbox, Topic};

        fn step(id: u64) -> Footstep {
            Footstep {
                id,
                foot: if id % 2 == 1 { Foot::Right } else { Foot::Left },
                x: 0.2 * id as f64,
                y: 0.0,
                yaw: 0.0,
            }
        }

        struct Bench {
            mg: MotionGenerator<TestGait>,
            io: Io,
            src: Mailbox,
            t: u64,
        }

        impl Bench {
            fn new() -> Self {
                let cfg = MotionConfig {
                    engine: TestGaitConfig {
                        n_joints: 12,
                        single_support_s: 0.1,
                        double_support_s: 0.05,
                        ..TestGaitConfig::default()
                    },
                    ..MotionConfig::default()
                };
                let mut mg = MotionGenerator::<TestGait>::new(cfg).unwrap();
                let mut io = Io::default();
                mg.start(&mut io).unwrap();
                let mut src = Mailbox::default();
                src.sensors.msg_mut().joint_position = vec![0.0; 12];
                src.footsteps.msg_mut().steps.reserve(MAX_FOOTSTEPS);
                Self { mg, io, src, t: 0 }
            }
            /// `n` ticks of 5 ms with fresh sensors; a request `(id, steps)` on the first.
            fn run(&mut self, n: usize, req: Option<(u64, &[u64])>) -> WalkingStatus {
                if let Some((id, ids)) = req {
                    let m = self.src.footsteps.msg_mut();
                    m.id = id;
                    m.mode = FootstepMode::Append;
                    m.steps.clear();
                    m.steps.extend(ids.iter().map(|&i| step(i)));
                    self.src.footsteps.send();
                    self.io
                        .inbox
                        .deliver_from(&self.src, Topic::Footsteps, self.t);
                }
                for _ in 0..n {
                    self.src.sensors.send();
                    self.io.now_ns = self.t;
                    self.io
                        .inbox
                        .deliver_from(&self.src, Topic::Sensors, self.t);
                    self.mg.tick(&mut self.io).unwrap();
                    self.io.outbox.clear_fresh(Topic::JointCommand);
                    self.io.outbox.clear_fresh(Topic::WalkStatus);
                    self.t += 5_000_000;
                }
                self.io.outbox.walk_status.msg().clone()
            }
        }

        #[test]
        fn steps_are_acknowledged_by_id_and_a_resend_is_a_duplicate() {
            let mut b = Bench::new();
            let st = b.run(2, None);
            assert_eq!(st.phase, WalkPhase::Standing);
            let st = b.run(1, Some((7, &[1, 2, 3])));
            assert_eq!(
                (st.request_id, st.request_result),
                (7, RequestResult::Accepted)
            );
            assert_eq!((st.current_step, st.last_step_done), (1, 0));
            // 0.15 s (30 ticks) per step: after 65 ticks two are done, the third in progress.
            let st = b.run(64, None);
            assert_eq!((st.last_step_done, st.current_step), (2, 3), "{st:?}");
            // The same request again (its status lost): nothing new.
            let st = b.run(1, Some((7, &[1, 2, 3])));
            assert_eq!(st.request_result, RequestResult::Duplicate);
            assert_eq!(st.steps_remaining, 1);
            // Steps 2-5: 2 and 3 are walked or held, 4 and 5 are new.
            let st = b.run(1, Some((8, &[2, 3, 4, 5])));
            assert_eq!(st.request_result, RequestResult::Accepted);
            assert_eq!(st.steps_remaining, 3);
            let st = b.run(200, None);
            assert_eq!((st.last_step_done, st.steps_done), (5, 5));
            assert_eq!(b.mg.summary()["steps_duplicate"], 5);
            assert_eq!(b.mg.summary()["steps_done_total"], 5);
        }

        #[test]
        fn acknowledgements_survive_a_reset_and_resent_steps_are_skipped() {
            let mut b = Bench::new();
            b.run(2, None);
            b.run(1, Some((1, &[1, 2, 3, 4])));
            b.run(80, None);
            // Sensors stop: the step in progress is finished, then a fault.
            for _ in 0..40 {
                b.io.now_ns = b.t;
                b.mg.tick(&mut b.io).unwrap();
                b.t += 5_000_000;
            }
            let st = b.io.outbox.walk_status.msg().clone();
            assert_eq!(st.phase, WalkPhase::Fault, "{st:?}");
            let done = st.last_step_done;
            assert!((1..4).contains(&done), "{st:?}");
            // Back: a reset, the ack kept; the whole plan resent: only the rest walked.
            let st = b.run(2, None);
            assert_eq!(
                (st.phase, st.steps_done, st.last_step_done),
                (WalkPhase::Standing, 0, done)
            );
            b.run(1, Some((2, &[1, 2, 3, 4])));
            let st = b.run(200, None);
            assert_eq!(st.last_step_done, 4);
            assert_eq!(u64::from(st.steps_done), 4 - done);
            assert_eq!(b.mg.summary()["steps_done_total"], 4);
            assert_eq!(b.mg.summary()["resets"], 2);
        }
    }
}
