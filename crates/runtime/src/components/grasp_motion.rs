//! `GraspMotion` (kind `grasp-motion`): the motion generator of the paper's sec. 7 with
//! the stack of tasks, grasping a ball while walking (issue 12).
//!
//! At its set-up the component generates the walk of its footstep plan (the `walk`
//! pattern generator, from the scene's initial posture) and builds the
//! [`sot::WalkingStack`] (feet, CoM, waist, posture), the [`sot::GraspController`] (gaze,
//! chest, finger, gripper position and orientation; its parameters are the `grasp` table,
//! [`sot::GraspParams`]' TOML) and the [`sot::perception::BallTracker`]. Every control tick
//! (the walk's period, 200 Hz), in this order:
//!
//! 1. the measured configuration (the `state` topic: base pose and joints) is recorded in
//!    the tracker's history;
//! 2. a ball detection that arrived (`ball`, stamped with its capture time) is mapped into
//!    the world with the configuration of its capture and fused in the tracker's filter;
//! 3. the ball predicted to the tick is handed to the grasp controller relative to the
//!    measured waist, placed on the commanded waist (the stack works on the command,
//!    whose waist drifts from the measured one); likewise the measured grasp point
//!    (`gripper_measured`), so the closing is judged where the hand is;
//! 4. the finger's measured angle (`state`), torque (`sensors.joint_torque`) and the
//!    gripper's contact (`sensors.gripper_contact`) go to the controller, which switches
//!    tasks and advances its phase;
//! 5. the walking stack integrates the next command; the joint command (positions and the
//!    command's velocity as feed-forward) is published on `joint_command`, and a
//!    [`GraspStatus`](crate::msg::GraspStatus) on `grasp_status` (phase, active tasks, task
//!    errors, the latency of the detection used, the tick's joint-velocity change, the
//!    command's CoM and feet against the walk's reference).
//!
//! Once the walk's samples are used up the last one is held (standing). The summary
//! reports the phases with their times, the failures, the latencies and the plain walk's
//! largest joint-velocity change between two ticks (the walk through the same stack with
//! no other task, computed at set-up: the reference every switch is judged against).
//! `tick` allocates nothing.

use nalgebra::{DVector, Matrix3, Vector3};
use serde::Deserialize;
use sim::{Scene, Simulator};
use sot::grasp::GraspFailure;
use sot::perception::{BallTracker, TrackerParams};
use sot::{
    GraspController, GraspInput, GraspParams, GraspPhase, TaskId, WalkingParams, WalkingStack,
};
use walk::wholebody::sole_placement;
use walk::{PlanSpec, WalkParams, WalkSample};

use super::cfg_err;
use crate::component::{Component, ComponentSpec, Io};
use crate::error::{Result, RuntimeError};
use crate::msg::{GRASP_TASKS, Message, N_GRASP_TASKS};
use crate::topic::Topic;

/// A straight walk: `steps` steps of `length` (the last one brings the feet together),
/// the feet `width` apart.
#[derive(Deserialize, Clone, Copy, Debug)]
#[serde(deny_unknown_fields)]
pub struct StraightPlan {
    /// Number of steps.
    pub steps: usize,
    /// Step length (m).
    pub length: f64,
    /// Lateral distance of the feet (m).
    pub width: f64,
}

/// Configuration of [`GraspMotion`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct GraspMotionConfig {
    /// Component name.
    pub name: String,
    /// Scene file (as the `sim-robot`'s): the robot model and its initial posture.
    pub scene: String,
    /// Pattern generator parameters (its `dt` is the control period).
    pub walk: WalkParams,
    /// The footstep plan (`walk::PlanSpec`), or
    pub plan: Option<PlanSpec>,
    /// a straight walk instead (exactly one of `plan` and `straight`).
    pub straight: Option<StraightPlan>,
    /// Damping of the stack's least squares (the reaching arm and the gaze pass near
    /// singularities).
    pub damping: f64,
    /// The camera frame the ball detections are expressed in (the LLVS's left camera).
    pub camera_frame: String,
    /// The grasp controllers' parameters ([`sot::GraspParams`]' TOML table).
    pub grasp: toml::Value,
    /// Largest age (s) of the latest `state` for a tick to run; older: no command (the
    /// robot's watchdog then holds it).
    pub state_timeout_s: f64,
}

impl Default for GraspMotionConfig {
    fn default() -> Self {
        Self {
            name: "grasp_motion".into(),
            scene: "scenes/grasp_room.toml".into(),
            walk: WalkParams::default(),
            plan: None,
            straight: None,
            damping: 0.02,
            camera_frame: "camera_left".into(),
            grasp: toml::Value::Table(toml::map::Map::new()),
            state_timeout_s: 0.05,
        }
    }
}

/// Largest number of phase changes and failures kept for the summary.
const MAX_EVENTS: usize = 256;

/// The snake-case name of a phase (as in [`crate::msg::GraspStatus::phase`]).
pub fn phase_name(p: GraspPhase) -> &'static str {
    match p {
        GraspPhase::Searching => "searching",
        GraspPhase::Tracking => "tracking",
        GraspPhase::Approaching => "approaching",
        GraspPhase::Closing => "closing",
        GraspPhase::Holding => "holding",
        GraspPhase::Retreating => "retreating",
        GraspPhase::Failed => "failed",
    }
}

/// The snake-case name of a failure cause.
pub fn failure_name(f: GraspFailure) -> &'static str {
    match f {
        GraspFailure::Missed => "missed",
        GraspFailure::NoTorque => "no_torque",
        GraspFailure::NoContact => "no_contact",
        GraspFailure::Dropped => "dropped",
    }
}

/// The walk's velocity for the reach test and the held ball: the generator's CoM
/// displacement over the next second (200 ticks).
pub fn walk_velocity(samples: &[WalkSample], k: usize) -> Vector3<f64> {
    let a = &samples[k.min(samples.len() - 1)];
    let b = &samples[(k + 200).min(samples.len() - 1)];
    if b.t > a.t {
        (b.com - a.com) / (b.t - a.t)
    } else {
        Vector3::zeros()
    }
}

/// The joint velocities of the walk `samples` through a walking stack with no other task
/// and the least-squares `damping`, one per tick (the stack's velocity after stepping to
/// sample `k + 1`): the plain walk, against which a task switch is judged.
///
/// # Errors
/// Those of the stack.
pub fn plain_walk_velocities(
    model: &model::Model,
    samples: &[WalkSample],
    dt: f64,
    damping: f64,
) -> std::result::Result<Vec<DVector<f64>>, sot::SotError> {
    let mut params = WalkingParams::default();
    params.stack.solver.damping = damping;
    let mut ws = WalkingStack::new(model, &samples[0].q, params)?;
    let n = samples.len().saturating_sub(1);
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        ws.step(model, &samples[k], Some(&samples[k + 1]), dt)?;
        out.push(ws.stack().qdot().clone());
    }
    Ok(out)
}

/// The largest joint-velocity change between two ticks (any velocity component, rad/s or
/// m/s) of a velocity sequence (the plain walk's: [`plain_walk_velocities`]).
pub fn largest_change(velocities: &[DVector<f64>]) -> f64 {
    velocities
        .windows(2)
        .map(|w| (&w[1] - &w[0]).amax())
        .fold(0.0, f64::max)
}

/// The largest change of a velocity component between two ticks beyond the plain walk's
/// own change at that tick: `max_j |(v_j - v_prev_j) - (p_j - p_prev_j)|`.
pub fn change_beyond(
    v: &DVector<f64>,
    v_prev: &DVector<f64>,
    p: &DVector<f64>,
    p_prev: &DVector<f64>,
) -> f64 {
    let mut m: f64 = 0.0;
    for j in 0..v.len() {
        m = m.max(((v[j] - v_prev[j]) - (p[j] - p_prev[j])).abs());
    }
    m
}

/// The end of the last step: the last sample at which a foot's target moves (s from the
/// walk's start).
pub fn steps_end(samples: &[WalkSample]) -> f64 {
    samples
        .windows(2)
        .rposition(|w| {
            let moved = |a: &walk::FootPose, b: &walk::FootPose| {
                (a.x - b.x).abs() + (a.y - b.y).abs() + (a.z - b.z).abs() > 1e-9
            };
            moved(&w[1].left, &w[0].left) || moved(&w[1].right, &w[0].right)
        })
        .map_or(0.0, |i| samples[i + 1].t)
}

/// See the module documentation.
pub struct GraspMotion {
    cfg: GraspMotionConfig,
    period_ns: u64,
    dt: f64,
    model: model::Model,
    samples: Vec<WalkSample>,
    ws: WalkingStack,
    ctrl: GraspController,
    tracker: BallTracker,
    task_ids: [TaskId; N_GRASP_TASKS],
    idx_q: Vec<usize>,
    idx_v: Vec<usize>,
    /// Index of the finger joint among the actuated joints, and its `q` index.
    finger: (usize, usize),
    gripper_frame: model::FrameIndex,
    soles: [model::FrameIndex; 2],
    q_meas: DVector<f64>,
    q_prev: DVector<f64>,
    q_cmd: DVector<f64>,
    v_ref: DVector<f64>,
    v_prev: DVector<f64>,
    data: model::Data,
    data_meas: model::Data,
    /// Ticks of the walk done (the sample index).
    k: usize,
    started_ns: Option<u64>,
    frames: u64,
    detections_rejected: u64,
    last_capture: Option<f64>,
    phases: Vec<(f64, &'static str)>,
    failures: Vec<(f64, &'static str)>,
    grasped_at: Option<f64>,
    plain_jump: f64,
    /// The plain walk's joint velocities per tick ([`plain_walk_velocities`]).
    plain: Vec<DVector<f64>>,
    steps_end: f64,
    walk_end: f64,
    ticks: u64,
    single_views: u64,
}

impl std::fmt::Debug for GraspMotion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspMotion")
            .field("name", &self.cfg.name)
            .field("k", &self.k)
            .finish()
    }
}

impl GraspMotion {
    /// The grasp controller.
    pub fn controller(&self) -> &GraspController {
        &self.ctrl
    }
}

impl Component for GraspMotion {
    type Config = GraspMotionConfig;

    fn new(cfg: GraspMotionConfig) -> Result<Self> {
        let name = cfg.name.clone();
        let grasp_text =
            toml::to_string(&cfg.grasp).map_err(|e| cfg_err(format!("{name} [grasp]"), e))?;
        let params = GraspParams::from_toml_str(&grasp_text)
            .map_err(|e| cfg_err(format!("{name} [grasp]"), e))?;
        if !(cfg.damping.is_finite() && cfg.damping >= 0.0) {
            return Err(cfg_err(
                &name,
                format!("damping = {} must be >= 0", cfg.damping),
            ));
        }
        if !(cfg.state_timeout_s.is_finite() && cfg.state_timeout_s > 0.0) {
            return Err(cfg_err(
                &name,
                format!("state_timeout_s = {} must be > 0", cfg.state_timeout_s),
            ));
        }
        let plan = match (&cfg.plan, &cfg.straight) {
            (Some(p), None) => p.clone(),
            (None, Some(s)) => {
                if s.steps == 0 || !(s.length.is_finite() && s.width.is_finite() && s.width > 0.0) {
                    return Err(cfg_err(
                        &name,
                        format!("straight = {s:?}: steps >= 1, finite length, width > 0"),
                    ));
                }
                PlanSpec::straight(s.steps, s.length, s.width)
            }
            _ => {
                return Err(cfg_err(
                    &name,
                    "exactly one of `plan` and `straight` gives the footsteps",
                ));
            }
        };
        let scene = Scene::from_file(&cfg.scene)
            .map_err(|e| cfg_err(format!("{name} scene {}", cfg.scene), e))?;
        let sim = Simulator::new(&scene, 0).map_err(|e| cfg_err(&cfg.scene, e))?;
        let robot = sim
            .robot
            .as_ref()
            .ok_or_else(|| cfg_err(&cfg.scene, "the scene has no robot"))?;
        let model = robot.model.clone();
        let q0 = robot.q.clone();
        let idx_q: Vec<usize> = robot.actuated.iter().map(|&j| model.idx_q[j]).collect();
        let idx_v: Vec<usize> = robot.actuated.iter().map(|&j| model.idx_v[j]).collect();
        let walk = walk::generate(&model, &cfg.walk, &plan, &q0)
            .map_err(|e| cfg_err(format!("{name} walk"), e))?;
        let samples = walk.samples;
        if samples.len() < 2 {
            return Err(cfg_err(&name, "the walk has fewer than 2 samples"));
        }
        let dt = cfg.walk.dt;
        let period_ns = (dt * 1e9).round() as u64;
        if period_ns == 0 {
            return Err(cfg_err(&name, format!("walk.dt = {dt} s")));
        }
        let sot_cfg = |e: sot::SotError| cfg_err(&name, e);
        let plain = plain_walk_velocities(&model, &samples, dt, cfg.damping).map_err(sot_cfg)?;
        let plain_jump = largest_change(&plain);
        let mut wparams = WalkingParams::default();
        wparams.stack.solver.damping = cfg.damping;
        let mut ws = WalkingStack::new(&model, &samples[0].q, wparams).map_err(sot_cfg)?;
        let finger_name = params.finger_joint.clone();
        let gripper_name = params.gripper_frame.clone();
        let ctrl = GraspController::new(&model, ws.stack_mut(), &samples[0].q, params)
            .map_err(|e| cfg_err(format!("{name} [grasp]"), e))?;
        let tracker = BallTracker::new(&model, &cfg.camera_frame, TrackerParams::default())
            .map_err(|e| cfg_err(format!("{name} camera_frame"), e))?;
        let finger_j = model
            .joint_id(&finger_name)
            .ok_or_else(|| cfg_err(&name, format!("no joint {finger_name:?}")))?;
        let finger_k = robot
            .actuated
            .iter()
            .position(|&j| j == finger_j)
            .ok_or_else(|| cfg_err(&name, format!("joint {finger_name:?} is not actuated")))?;
        let frame = |n: &str| {
            model
                .frame_id(n)
                .ok_or_else(|| cfg_err(&name, format!("the model has no frame {n:?}")))
        };
        let gripper_frame = frame(&gripper_name)?;
        let soles = [frame("l_sole")?, frame("r_sole")?];
        let nv = model.nv;
        let steps_end = steps_end(&samples);
        let walk_end = samples.len() as f64 * dt;
        Ok(Self {
            period_ns,
            dt,
            task_ids: ctrl.task_ids(),
            finger: (finger_k, model.idx_q[finger_j]),
            gripper_frame,
            soles,
            q_meas: q0.clone(),
            q_prev: q0.clone(),
            q_cmd: q0.clone(),
            v_ref: DVector::zeros(nv),
            v_prev: DVector::zeros(nv),
            data: model::Data::new(&model),
            data_meas: model::Data::new(&model),
            k: 0,
            started_ns: None,
            frames: 0,
            detections_rejected: 0,
            last_capture: None,
            phases: Vec::with_capacity(MAX_EVENTS),
            failures: Vec::with_capacity(MAX_EVENTS),
            grasped_at: None,
            plain_jump,
            plain,
            steps_end,
            walk_end,
            ticks: 0,
            single_views: 0,
            model,
            samples,
            ws,
            ctrl,
            tracker,
            idx_q,
            idx_v,
            cfg,
        })
    }

    fn spec(&self) -> ComponentSpec {
        ComponentSpec {
            name: self.cfg.name.clone(),
            period_ns: self.period_ns,
            subscribes: vec![Topic::State, Topic::Sensors, Topic::Ball],
            publishes: vec![Topic::JointCommand, Topic::GraspStatus],
        }
    }

    fn start(&mut self, io: &mut Io) -> Result<()> {
        let n = self.idx_q.len();
        let c = io.outbox.joint_command.msg_mut();
        c.position.resize(n, 0.0);
        c.velocity.resize(n, 0.0);
        c.torque.clear();
        let s = io.outbox.grasp_status.msg_mut();
        s.phase.reserve(16);
        s.last_failure.reserve(16);
        Ok(())
    }

    fn tick(&mut self, io: &mut Io) -> Result<()> {
        let now = io.now_ns;
        let t = now as f64 * 1e-9;
        let Io { inbox, outbox, .. } = io;
        // 1. The measured configuration.
        let timeout_ns = (self.cfg.state_timeout_s * 1e9) as u64;
        let Some(state) = inbox.state.latest() else {
            return Ok(());
        };
        if inbox.state.age_ns(now).is_some_and(|a| a > timeout_ns)
            || state.q.len() != self.q_meas.len()
        {
            return Ok(());
        }
        self.q_meas.as_mut_slice().copy_from_slice(&state.q);
        if self.started_ns.is_none() {
            self.started_ns = Some(now);
        }
        let name = &self.cfg.name;
        let sot_err = |e: sot::SotError| RuntimeError::Component {
            component: name.clone(),
            reason: e.to_string(),
        };
        self.tracker
            .record_state(t, &self.q_meas)
            .map_err(sot_err)?;
        // 2. A detection, mapped with the configuration of its capture.
        if let Some(b) = inbox.ball.take() {
            b.check_body("ball")?;
            if b.found {
                self.frames += 1;
                self.single_views += u64::from(b.single_view);
                let capture = b.capture_ns as f64 * 1e-9;
                let p = Vector3::from(b.position);
                let c = Matrix3::from_row_slice(&b.covariance);
                match self
                    .tracker
                    .on_detection(&self.model, self.frames, capture, &p, &c)
                {
                    Ok(_) => self.last_capture = Some(capture),
                    Err(_) => self.detections_rejected += 1,
                }
            }
        }
        let est = self.tracker.estimate(t);
        // 3. The ball and the measured hand, relative to the measured waist, placed on the
        // commanded one.
        self.q_prev.copy_from(self.ws.q());
        let (m_meas, m_cmd) = (
            model::free_flyer_placement(&self.q_meas, 0),
            model::free_flyer_placement(&self.q_prev, 0),
        );
        let ball_cmd = est.map(|mut e| {
            e.position = m_cmd.act_point(&m_meas.act_inv_point(&e.position));
            e.velocity = m_cmd.rot * (m_meas.rot.transpose() * e.velocity);
            e
        });
        model::forward_kinematics(&self.model, &mut self.data_meas, &self.q_meas);
        let hand = model::frame_placement(&self.model, &self.data_meas, self.gripper_frame).trans;
        let gripper_measured = m_cmd.act_point(&m_meas.act_inv_point(&hand));
        // 4. The finger's readings, the controller.
        let (finger_torque, contact) = match inbox.sensors.latest() {
            Some(s) => (
                s.joint_torque.get(self.finger.0).copied().unwrap_or(0.0),
                s.gripper_contact,
            ),
            None => (0.0, false),
        };
        let k = self.k.min(self.samples.len() - 1);
        let input = GraspInput {
            time: t,
            dt: self.dt,
            q: &self.q_prev,
            ball: ball_cmd,
            walk_velocity: walk_velocity(&self.samples, k),
            finger_angle: self.q_meas[self.finger.1],
            finger_torque,
            gripper_contact: contact,
            gripper_measured: Some(gripper_measured),
        };
        let st = self
            .ctrl
            .tick(&self.model, self.ws.stack_mut(), &input)
            .map_err(sot_err)?;
        if st.changed {
            if self.phases.len() < MAX_EVENTS {
                self.phases.push((t, phase_name(st.phase)));
            }
            if st.phase == GraspPhase::Retreating
                && let Some(f) = st.last_failure
                && self.failures.len() < MAX_EVENTS
            {
                self.failures.push((t, failure_name(f)));
            }
            if st.phase == GraspPhase::Holding && self.grasped_at.is_none() {
                self.grasped_at = Some(t);
            }
        }
        // 5. The next command.
        let sample = &self.samples[k];
        let next = self.samples.get(self.k + 1);
        let q = self
            .ws
            .step(&self.model, sample, next, self.dt)
            .map_err(sot_err)?;
        self.q_cmd.copy_from(q);
        let q_cmd = &self.q_cmd;
        let mut latency = None;
        self.tracker.command_sent(t, |fl| {
            latency = Some(fl.latency());
        });
        self.model.difference(&self.q_prev, q_cmd, &mut self.v_ref);
        self.v_ref /= self.dt;
        let cmd = outbox.joint_command.msg_mut();
        for (i, (&iq, &iv)) in self.idx_q.iter().zip(&self.idx_v).enumerate() {
            cmd.position[i] = q_cmd[iq];
            cmd.velocity[i] = self.v_ref[iv];
        }
        outbox.joint_command.send();
        // The status: tasks, errors, the velocity change, the upper tasks' errors.
        let qdot = self.ws.stack().qdot();
        let mut change: f64 = 0.0;
        let mut beyond: f64 = 0.0;
        if self.ticks > 0 {
            for (a, b) in qdot.iter().zip(self.v_prev.iter()) {
                change = change.max((a - b).abs());
            }
            // The plain walk's velocities at this tick and the previous one (standing
            // still after the walk: no change).
            let last = self.plain.len().saturating_sub(1);
            let (p, p_prev) = (
                &self.plain[self.k.min(last)],
                &self.plain[self.k.saturating_sub(1).min(last)],
            );
            beyond = change_beyond(qdot, &self.v_prev, p, p_prev);
        }
        let norm = qdot.norm();
        self.v_prev.copy_from(qdot);
        let target = next.unwrap_or(sample);
        model::jacobian_center_of_mass(&self.model, &mut self.data, q_cmd);
        let com_error = (self.data.com.xy() - target.com.xy()).norm();
        let mut feet_error: f64 = 0.0;
        for (f, pose) in [
            (self.soles[0], &target.left),
            (self.soles[1], &target.right),
        ] {
            let d = (model::frame_placement(&self.model, &self.data, f).trans
                - sole_placement(pose).trans)
                .norm();
            feet_error = feet_error.max(d);
        }
        let s = outbox.grasp_status.msg_mut();
        s.time = t;
        s.phase.clear();
        s.phase.push_str(phase_name(st.phase));
        s.phase_changed = st.changed;
        for (i, &id) in self.task_ids.iter().enumerate() {
            let task = self.ws.stack().task(id).map_err(sot_err)?;
            s.active[i] = task.is_active();
            s.task_errors[i] = task.error().norm();
        }
        s.failed_attempts = st.failed_attempts;
        s.last_failure.clear();
        if let Some(f) = st.last_failure {
            s.last_failure.push_str(failure_name(f));
        }
        s.gripper_error = st.gripper_error;
        s.ball_tracked = est.is_some();
        s.ball_estimate = est.map_or([0.0; 3], |e| [e.position.x, e.position.y, e.position.z]);
        s.detection_age_s = self.last_capture.map(|c| t - c);
        s.latency_s = latency;
        s.velocity_change = change;
        s.switch_change = beyond;
        s.velocity_norm = norm;
        s.com_error = com_error;
        s.feet_error = feet_error;
        outbox.grasp_status.send();
        self.k += 1;
        self.ticks += 1;
        Ok(())
    }

    fn stop(&mut self, _io: &mut Io) -> Result<()> {
        Ok(())
    }

    fn summary(&self) -> serde_json::Value {
        let ls = self.tracker.latency_stats();
        serde_json::json!({
            "phase": phase_name(self.ctrl.phase()),
            "phases": self.phases.iter().map(|(t, p)| serde_json::json!({"t": t, "phase": p})).collect::<Vec<_>>(),
            "failures": self.failures.iter().map(|(t, f)| serde_json::json!({"t": t, "cause": f})).collect::<Vec<_>>(),
            "grasped_at_s": self.grasped_at,
            "ticks": self.ticks,
            "walk_start_s": self.started_ns.map(|n| n as f64 * 1e-9),
            "steps_end_s": self.steps_end,
            "walk_end_s": self.walk_end,
            "detections_used": self.frames,
            "single_view_detections": self.single_views,
            "detections_rejected": self.detections_rejected,
            "latency_s": {
                "n": ls.count,
                "mean": ls.mean(),
                "min": if ls.count > 0 { Some(ls.min) } else { None },
                "max": if ls.count > 0 { Some(ls.max) } else { None },
                "dropped": ls.dropped,
            },
            "plain_walk_jump": self.plain_jump,
            "tasks": GRASP_TASKS,
        })
    }
}
