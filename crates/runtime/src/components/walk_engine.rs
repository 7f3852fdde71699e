//! `WalkEngine`: the real motion engine — the `walk` crate's streaming two-stage preview
//! pattern generator ([`walk::WalkGenerator`]) followed by the `stabilizer` crate's
//! [`stabilizer::Stabilizer`], driven exactly like `stabilizer::closed_loop::run` but from
//! the runtime's messages.
//!
//! - **Reset** ([`MotionEngine::reset_from`]): from the measured robot state (base pose and
//!   encoders, [`RobotState::q`]). Both soles are put flat on the ground at the height of the
//!   lower one, under the measured CoM, by the generator's own whole-body layer (when the
//!   robot was stopped in single support this lowers the swing foot), then the CoM is moved to its nominal place between the
//!   soles (as in the scene's initial posture), which gives the standing configuration
//!   `q_stand`. A standing generator (empty plan) is built from it, and the command blends
//!   open loop from the measured joints to the feet-down posture over `settle_s`, then to
//!   `q_stand` over another `settle_s`. The standing generator is built on a background
//!   thread during the first blend (see *generator builds* below).
//! - **Footstep requests** ([`FootstepRequest`], world sole poses): while a walk is being
//!   generated they are appended ([`walk::WalkGenerator::append_steps`]); otherwise a new
//!   generator is built from the current planned standing configuration with the request
//!   as its plan. A request the generator refuses (infeasible step, too late to append,
//!   replace while walking) is dropped and counted ([`MotionEngine::requests_rejected`]).
//! - **Generator builds** never run on the control thread. Building a generator computes
//!   the preview gains and primes the preview stages (`S (N_L + 1)` internal ticks, 1284
//!   with the default 4 stages and 1.6 s preview: tens of ms, far more than a 5 ms period). The build runs
//!   on a background thread while the engine keeps commanding the current posture (the
//!   standing generator's output, or the first settle blend after a reset); the new
//!   generator takes over `start_delay_s` (0.1 s) after the request, or after the first
//!   settle blend after a reset. In-process (simulated clock) the engine waits for the
//!   build at that tick, so runs stay deterministic; on the real clock
//!   ([`MotionEngine::set_realtime`]) it keeps standing until the build is done and counts
//!   the late builds. A request during a reset's build replaces it by a walk build from the
//!   reset's standing posture (a walk starts with a long stand); appends during a walk's
//!   build are queued and appended when it completes; a replace restarts the build.
//! - **Step ids**: the engine keeps the id of every step of the current generator (and of
//!   the steps being built or queued), reports the latest completed one and the one in
//!   progress, and answers [`MotionEngine::stands_on`] from the measured robot state:
//!   the step's sole (x, y, yaw) is within `done_tolerance_m` / `done_tolerance_rad` of
//!   the measured sole of its foot (forward kinematics of [`RobotState::q`]).
//! - **Stop**: [`walk::WalkGenerator::request_stop`] (steps already in the preview window
//!   are still walked; the walk ends in double support).
//! - **Each tick** (the generator's period, 5 ms): the next planned sample; the stabilizer
//!   corrects it from the latest ankle F/T sensors and IMU (open loop when the readings are
//!   stale or the stabilizer is disabled); the command is the corrected actuated joints,
//!   with the planned joint rates (backward difference) as desired rates. Never allocates.
//! - **Errors** (a leg IK failure of the generator, the stabilizer or a reset) are returned
//!   to the [`super::motion::MotionGenerator`], which reports a fault and recovers from the
//!   measured state; they never end the process.

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use model::Model;
use nalgebra::{DVector, Vector2, Vector3};
use serde::Deserialize;
use stabilizer::{SolePlan, Stabilizer, StabilizerInput, StabilizerParams, Wrench};
use walk::wholebody::WholeBody;
use walk::{PlanFrame, PlanSpec, StepSpec, WalkGenerator, WalkParams, WalkSample};

use super::motion::{EngineStatus, MotionEngine};
use crate::error::{Result, RuntimeError};
use crate::msg::{
    Foot, Footstep, FootstepMode, FootstepRequest, JointCommand, MAX_FOOTSTEPS, RobotState,
    SensorReading, Support,
};

/// Configuration of [`WalkEngine`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct WalkEngineConfig {
    /// Scene file whose robot (URDF, posture) is the model used, found as
    /// [`sim::Scene::from_file`] finds it (in a scenario file, relative to the scenario
    /// file); the same file as the robot's.
    pub scene: String,
    /// Pattern-generator parameters. Default: [`WalkParams::default`] with a 1.4 s single
    /// support and a 0.1 s double support (the simulated HRP-2 falls at the default 0.78 s,
    /// see `walkvision sim --single-support`).
    pub walk: WalkParams,
    /// Stabilizer parameters (its period and CoM height are set from the generator).
    pub stabilizer: StabilizerParams,
    /// Close the loop with the stabilizer (default true); false = open loop.
    pub stabilize: bool,
    /// Duration of each of the two blends after a reset (s): measured posture to both feet
    /// down, then CoM to its nominal place. Default 1.0.
    pub settle_s: f64,
    /// Time between a footstep request that starts a walk and the new generator taking
    /// over (s): the budget of its background build. Default 0.1.
    pub start_delay_s: f64,
    /// A step counts as already walked when its target is within this distance of the
    /// measured sole of its foot (m). Default 0.03 (steps are 0.2 m; a sole put down
    /// early in a swing is farther; a landed one is within millimetres).
    pub done_tolerance_m: f64,
    /// ... and within this yaw (rad). Default 0.1.
    pub done_tolerance_rad: f64,
    /// Head scan added to the commands of the head joints (off by default).
    pub head: HeadScan,
}

/// A head scan: a sinusoidal pan sweep and a constant tilt added to the head joints'
/// commands, so the cameras look around while the legs stand or walk (the paper's robot
/// turns its head to see the room). Ramped in over the first `period_s / 4` after the
/// engine starts. Off (all zero) by default, which leaves every command unchanged.
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct HeadScan {
    /// Pan joint (yaw, rotation about z).
    pub pan_joint: String,
    /// Tilt joint (pitch; positive looks down on HRP-2).
    pub tilt_joint: String,
    /// Pan amplitude (rad); 0 = no pan.
    pub pan_amplitude: f64,
    /// Pan period (s).
    pub period_s: f64,
    /// Tilt added (rad).
    pub tilt: f64,
}

impl Default for HeadScan {
    fn default() -> Self {
        Self {
            pan_joint: "HEAD_JOINT0".into(),
            tilt_joint: "HEAD_JOINT1".into(),
            pan_amplitude: 0.0,
            period_s: 8.0,
            tilt: 0.0,
        }
    }
}

impl Default for WalkEngineConfig {
    fn default() -> Self {
        Self {
            scene: "scenes/empty_room.toml".into(),
            walk: WalkParams {
                single_support: 1.4,
                double_support: 0.1,
                ..WalkParams::default()
            },
            stabilizer: StabilizerParams::default(),
            stabilize: true,
            settle_s: 1.0,
            start_delay_s: 0.1,
            done_tolerance_m: 0.03,
            done_tolerance_rad: 0.1,
            head: HeadScan::default(),
        }
    }
}

/// The command indices of the head scan's joints, `None` when the scan is off.
fn head_indices(h: &HeadScan, model: &Model, actuated: &[usize]) -> Result<Option<(usize, usize)>> {
    let bad = |reason: String| RuntimeError::Config {
        what: "walk engine head".into(),
        reason,
    };
    for (name, v) in [("pan_amplitude", h.pan_amplitude), ("tilt", h.tilt)] {
        if !(v.is_finite() && v.abs() <= 1.0) {
            return Err(bad(format!("{name} {v} must be finite, |{name}| <= 1 rad")));
        }
    }
    if h.pan_amplitude == 0.0 && h.tilt == 0.0 {
        return Ok(None);
    }
    if !(h.period_s.is_finite() && h.period_s > 0.0) {
        return Err(bad(format!("period_s {} must be > 0", h.period_s)));
    }
    let index = |name: &str| -> Result<usize> {
        let j = model
            .joint_id(name)
            .ok_or_else(|| bad(format!("no joint {name:?} in the model")))?;
        actuated
            .iter()
            .position(|&a| a == j)
            .ok_or_else(|| bad(format!("joint {name:?} is not actuated")))
    };
    Ok(Some((index(&h.pan_joint)?, index(&h.tilt_joint)?)))
}

/// What a background generator build is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BuildKind {
    /// The standing generator after a reset.
    Reset,
    /// A walk from the standing posture.
    Walk,
}

type BuildResult = (
    std::result::Result<WalkGenerator, walk::WalkError>,
    Duration,
);

/// A generator being built off the control thread.
struct Build {
    handle: Option<JoinHandle<BuildResult>>,
    /// Result of a build that ran inline (the thread could not be spawned).
    ready: Option<BuildResult>,
    /// Engine tick from which the new generator takes over.
    due: u64,
    kind: BuildKind,
    /// Ids of the plan's steps.
    ids: Vec<u64>,
    /// Counted as late already.
    late: bool,
}

impl Build {
    fn finished(&self) -> bool {
        self.ready.is_some() || self.handle.as_ref().is_some_and(|h| h.is_finished())
    }
    /// Waits for the result.
    fn take(mut self) -> Result<BuildResult> {
        if let Some(r) = self.ready.take() {
            return Ok(r);
        }
        match self.handle.take() {
            Some(h) => h
                .join()
                .map_err(|_| engine_err("the generator build thread panicked")),
            None => Err(engine_err("generator build lost")),
        }
    }
}

/// See the module documentation.
pub struct WalkEngine {
    cfg: WalkEngineConfig,
    model: Arc<Model>,
    /// `idx_q` of the actuated joints, in command order.
    idx_q: Vec<usize>,
    /// Command indices of the head scan's pan and tilt joints (when the scan is on).
    head_idx: Option<(usize, usize)>,
    pg: Option<WalkGenerator>,
    stab: Stabilizer,
    /// Latest measured configuration (nq), from the robot state.
    q_meas: DVector<f64>,
    /// Measured configuration at the last reset (settle blend start).
    q_settle: DVector<f64>,
    /// Both soles flat, CoM as measured (end of the first settle half).
    q_down: DVector<f64>,
    /// The standing configuration after the last reset (end of the second settle half).
    q_stand: DVector<f64>,
    /// CoM minus the mid-sole point of the scene's initial posture, in the mid-sole yaw
    /// frame: where the standing CoM is put after a reset.
    com_offset: Vector2<f64>,
    settle_ticks: usize,
    settle_left: usize,
    /// Previous planned configuration (joint rates by backward difference).
    q_prev: DVector<f64>,
    have_prev: bool,
    specs: Vec<StepSpec>,
    /// Ids of `specs`.
    spec_ids: Vec<u64>,
    plan: PlanSpec,
    /// Ids of `plan.steps`.
    plan_ids: Vec<u64>,
    /// Ids of the current generator's timeline steps.
    gen_ids: Vec<u64>,
    /// Id of the latest step completed since the reset (0: none).
    last_done_id: u64,
    /// Forward kinematics of the measured state (for [`MotionEngine::stands_on`]).
    wb_meas: WholeBody,
    /// The current generator has steps (a walk, not the standing placeholder).
    walking_gen: bool,
    /// Steps completed by previous generators since the reset.
    done_base: u32,
    /// Steps completed by the current generator.
    done_gen: u32,
    rejected: u64,
    stab_ticks: u64,
    fallen: bool,
    /// Engine ticks run (calls of `step`).
    ticks: u64,
    /// Real clock: do not wait for background builds.
    realtime: bool,
    start_delay_ticks: u64,
    build: Option<Build>,
    /// Steps requested while a build was pending, applied when it completes.
    queued: Vec<StepSpec>,
    /// Ids of `queued`.
    queued_ids: Vec<u64>,
    builds: u64,
    late_builds: u64,
    build_max: Duration,
}

impl std::fmt::Debug for WalkEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WalkEngine")
            .field("scene", &self.cfg.scene)
            .field("walking", &self.walking_gen)
            .field("steps_done", &(self.done_base + self.done_gen))
            .field("rejected", &self.rejected)
            .field("building", &self.build.as_ref().map(|b| b.kind))
            .finish()
    }
}

fn engine_err(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Component {
        component: "walk engine".into(),
        reason: e.to_string(),
    }
}

fn sole(f: &walk::FootPose) -> SolePlan {
    SolePlan {
        position: Vector3::new(f.x, f.y, f.z),
        yaw: f.yaw,
    }
}

fn support_of(s: walk::Support) -> (stabilizer::Support, Support) {
    match s {
        walk::Support::Double => (stabilizer::Support::Double, Support::Double),
        walk::Support::Left => (stabilizer::Support::Left, Support::Left),
        walk::Support::Right => (stabilizer::Support::Right, Support::Right),
    }
}

fn v3(a: &[f64]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

impl WalkEngine {
    /// The model the engine plans for.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The current generator, if any.
    pub fn generator(&self) -> Option<&WalkGenerator> {
        self.pg.as_ref()
    }

    /// Ticks on which the stabilizer corrected the plan.
    pub fn stabilized_ticks(&self) -> u64 {
        self.stab_ticks
    }

    /// Starts building a generator for `plan` from `q0` on a background thread; it takes
    /// over at engine tick `due` (see the module documentation).
    fn spawn_build(&mut self, kind: BuildKind, q0: &DVector<f64>, due: u64) {
        let model = Arc::clone(&self.model);
        let params = self.cfg.walk.clone();
        let plan = self.plan.clone();
        let q_start = q0.clone();
        let job = move || {
            let t0 = Instant::now();
            let g = WalkGenerator::new(&model, &params, &plan, &q_start);
            (g, t0.elapsed())
        };
        let (handle, ready) = match std::thread::Builder::new()
            .name("walk-generator-build".into())
            .spawn(job)
        {
            Ok(h) => (Some(h), None),
            Err(e) => {
                eprintln!("[walk engine] cannot spawn a build thread ({e}); building inline");
                let t0 = Instant::now();
                let g = WalkGenerator::new(&self.model, &self.cfg.walk, &self.plan, q0);
                (None, Some((g, t0.elapsed())))
            }
        };
        self.builds += 1;
        self.build = Some(Build {
            handle,
            ready,
            due,
            kind,
            ids: self.plan_ids.clone(),
            late: false,
        });
    }

    /// Starts a walk on `self.plan` from the current standing generator's posture.
    fn start_walk(&mut self) {
        let Some(g) = self.pg.as_ref() else {
            self.rejected += 1;
            return;
        };
        let q0 = g.last().q.clone();
        let due = self.ticks + self.start_delay_ticks;
        self.spawn_build(BuildKind::Walk, &q0, due);
    }

    /// Adopts a finished build when it is due (waits for it on the simulated clock).
    fn poll_build(&mut self) -> Result<()> {
        let Some(b) = self.build.as_mut() else {
            return Ok(());
        };
        if self.ticks < b.due {
            return Ok(());
        }
        if self.realtime && !b.finished() {
            if !b.late {
                b.late = true;
                self.late_builds += 1;
            }
            return Ok(());
        }
        let Some(b) = self.build.take() else {
            return Ok(());
        };
        let kind = b.kind;
        let ids = b.ids.clone();
        let (res, took) = b.take()?;
        self.build_max = self.build_max.max(took);
        match (kind, res) {
            (BuildKind::Reset, Ok(g)) => {
                self.rebuild_stabilizer(g.com_height())?;
                self.pg = Some(g);
            }
            (BuildKind::Reset, Err(e)) => {
                self.queued.clear();
                self.queued_ids.clear();
                return Err(engine_err(format!("standing generator after a reset: {e}")));
            }
            (BuildKind::Walk, Ok(mut g)) => {
                if self.pg.is_none()
                    || (g.com_height() - self.stab.params().com_height).abs() > 1e-9
                {
                    self.rebuild_stabilizer(g.com_height())?;
                }
                self.gen_ids.clear();
                self.gen_ids.extend_from_slice(&ids);
                if !self.queued.is_empty() {
                    match g.append_steps(&self.queued, PlanFrame::Absolute) {
                        Ok(()) => self.gen_ids.extend_from_slice(&self.queued_ids),
                        Err(e) => {
                            eprintln!("[walk engine] queued footsteps refused: {e}");
                            self.rejected += 1;
                        }
                    }
                    self.queued.clear();
                    self.queued_ids.clear();
                }
                self.done_base += self.done_gen;
                self.done_gen = 0;
                self.pg = Some(g);
                self.walking_gen = true;
            }
            (BuildKind::Walk, Err(e)) => {
                eprintln!("[walk engine] footstep request refused: {e}");
                self.rejected += 1;
                self.queued.clear();
                self.queued_ids.clear();
                if self.pg.is_none() {
                    // The walk replaced a reset's standing generator: build that again.
                    self.plan.steps.clear();
                    self.plan_ids.clear();
                    let q0 = self.q_stand.clone();
                    let due = self.ticks;
                    self.spawn_build(BuildKind::Reset, &q0, due);
                }
            }
        }
        Ok(())
    }

    /// Queues `self.specs` behind a pending build (false when the queue is full).
    fn queue_specs(&mut self) -> bool {
        if self.queued.len() + self.specs.len() > MAX_FOOTSTEPS {
            return false;
        }
        self.queued.extend_from_slice(&self.specs);
        self.queued_ids.extend_from_slice(&self.spec_ids);
        true
    }

    /// The command while no generator exists yet (a reset's standing generator is being
    /// built): the first settle blend, then holding its end posture.
    fn settle_without_generator(&mut self, cmd: &mut JointCommand) -> EngineStatus {
        let n = self.settle_ticks;
        let i = 2 * n - self.settle_left;
        let (from, to, a) = if n > 0 && i < n {
            self.settle_left -= 1;
            let s = (i + 1) as f64 / n as f64;
            (&self.q_settle, &self.q_down, s * s * (3.0 - 2.0 * s))
        } else if n > 0 {
            (&self.q_down, &self.q_down, 0.0)
        } else {
            (&self.q_settle, &self.q_settle, 0.0)
        };
        for (k, &iq) in self.idx_q.iter().enumerate() {
            cmd.position[k] = from[iq] + a * (to[iq] - from[iq]);
            cmd.velocity[k] = 0.0;
        }
        cmd.torque.fill(0.0);
        self.have_prev = false;
        self.ticks += 1;
        // A walk requested during the settle is being built: report it (walking, its
        // steps and ids), or a client would see an idle robot and send the steps again.
        let starting = self
            .build
            .as_ref()
            .is_some_and(|b| b.kind == BuildKind::Walk);
        let (current_id, last_queued_id) = self.held_ids(starting);
        EngineStatus {
            walking: starting,
            support: Support::Double,
            steps_done: self.done_base + self.done_gen,
            steps_remaining: if starting {
                (self.plan.steps.len() + self.queued.len()) as u32
            } else {
                0
            },
            last_done_id: self.last_done_id,
            current_id,
            last_queued_id,
        }
    }

    fn rebuild_stabilizer(&mut self, com_height: f64) -> Result<()> {
        let mut p = self.cfg.stabilizer.clone();
        p.dt = self.cfg.walk.dt;
        p.com_height = com_height;
        self.stab = Stabilizer::new(&self.model, &p).map_err(engine_err)?;
        Ok(())
    }

    /// Steps of the current generator completed at its next output tick.
    fn count_done(&mut self) {
        let Some(g) = self.pg.as_ref() else { return };
        let tl = g.timeline();
        let n = tl.steps().len();
        let k = g.next_index();
        while (self.done_gen as usize) < n {
            let i = self.done_gen as usize;
            let end = if i + 1 < n {
                tl.step_start(i + 1)
            } else {
                tl.end_tick()
            };
            if k >= end {
                self.done_gen += 1;
                if let Some(&id) = self.gen_ids.get(i) {
                    self.last_done_id = id;
                }
            } else {
                break;
            }
        }
    }

    /// Sets the plan to `self.specs` (and its ids).
    fn set_plan(&mut self) {
        self.plan.steps.clear();
        self.plan.steps.extend_from_slice(&self.specs);
        self.plan_ids.clear();
        self.plan_ids.extend_from_slice(&self.spec_ids);
    }

    /// `(step in progress or next, largest id held)`, 0 for none.
    fn held_ids(&self, starting: bool) -> (u64, u64) {
        let last_queued = self.queued_ids.last().copied();
        if starting {
            let b = self.build.as_ref().map_or(&[][..], |b| &b.ids[..]);
            let first = b.first().copied().unwrap_or(0);
            let last = last_queued.or(b.last().copied()).unwrap_or(0);
            return (first, last);
        }
        if !self.walking_gen {
            return (0, 0);
        }
        let current = self
            .gen_ids
            .get(self.done_gen as usize)
            .copied()
            .unwrap_or(0);
        let last = last_queued
            .or(self.gen_ids.last().copied())
            .filter(|_| current != 0)
            .unwrap_or(0);
        (current, last)
    }

    fn gen_finished(&self) -> bool {
        self.pg
            .as_ref()
            .is_none_or(|g| g.next_index() >= g.total_ticks())
    }
}

impl MotionEngine for WalkEngine {
    type Config = WalkEngineConfig;

    fn new(cfg: WalkEngineConfig) -> Result<Self> {
        cfg.walk.validate().map_err(engine_err)?;
        cfg.stabilizer.validate().map_err(engine_err)?;
        if !(cfg.settle_s.is_finite() && cfg.settle_s >= 0.0) {
            return Err(RuntimeError::Config {
                what: "walk engine".into(),
                reason: format!("settle_s {} must be >= 0", cfg.settle_s),
            });
        }
        let scene = sim::Scene::from_file(&cfg.scene).map_err(|e| RuntimeError::Config {
            what: "walk engine scene".into(),
            reason: e.to_string(),
        })?;
        let sim = sim::Simulator::new(&scene, 0).map_err(|e| RuntimeError::Config {
            what: cfg.scene.clone(),
            reason: e.to_string(),
        })?;
        let robot = sim.robot.as_ref().ok_or_else(|| RuntimeError::Config {
            what: cfg.scene.clone(),
            reason: "the scene has no robot".into(),
        })?;
        let model = Arc::new(robot.model.clone());
        let idx_q: Vec<usize> = robot.actuated.iter().map(|&j| model.idx_q[j]).collect();
        let head_idx = head_indices(&cfg.head, &model, &robot.actuated)?;
        let q0 = robot.q.clone();
        let mut p = cfg.stabilizer.clone();
        p.dt = cfg.walk.dt;
        let stab = Stabilizer::new(&model, &p).map_err(engine_err)?;
        let settle_ticks = cfg.walk.ticks(cfg.settle_s);
        if !(cfg.start_delay_s.is_finite() && cfg.start_delay_s >= 0.0) {
            return Err(RuntimeError::Config {
                what: "walk engine".into(),
                reason: format!("start_delay_s {} must be >= 0", cfg.start_delay_s),
            });
        }
        let start_delay_ticks = cfg.walk.ticks(cfg.start_delay_s) as u64;
        for (name, v) in [
            ("done_tolerance_m", cfg.done_tolerance_m),
            ("done_tolerance_rad", cfg.done_tolerance_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(RuntimeError::Config {
                    what: "walk engine".into(),
                    reason: format!("{name} {v} must be > 0"),
                });
            }
        }
        let mut wb = WholeBody::new(&model, &q0, &cfg.walk).map_err(engine_err)?;
        let (l, r) = wb.soles(&model, &q0);
        let mut data = model::Data::new(&model);
        let c = model::center_of_mass(&model, &mut data, &q0);
        let yaw = walk::wholebody::mean_yaw(l.yaw, r.yaw);
        let d = Vector2::new(c.x - 0.5 * (l.x + r.x), c.y - 0.5 * (l.y + r.y));
        let (sn, cs) = yaw.sin_cos();
        let com_offset = Vector2::new(cs * d.x + sn * d.y, -sn * d.x + cs * d.y);
        Ok(Self {
            q_down: q0.clone(),
            q_stand: q0.clone(),
            com_offset,
            model,
            idx_q,
            head_idx,
            pg: None,
            stab,
            q_settle: q0.clone(),
            q_prev: q0.clone(),
            q_meas: q0,
            settle_ticks,
            settle_left: 0,
            have_prev: false,
            specs: Vec::with_capacity(MAX_FOOTSTEPS),
            spec_ids: Vec::with_capacity(MAX_FOOTSTEPS),
            plan_ids: Vec::with_capacity(MAX_FOOTSTEPS),
            gen_ids: Vec::with_capacity(4 * MAX_FOOTSTEPS),
            last_done_id: 0,
            wb_meas: wb,
            plan: PlanSpec {
                frame: PlanFrame::Absolute,
                first_swing: walk::Foot::Right,
                steps: Vec::with_capacity(MAX_FOOTSTEPS),
            },
            walking_gen: false,
            done_base: 0,
            done_gen: 0,
            rejected: 0,
            stab_ticks: 0,
            fallen: false,
            ticks: 0,
            realtime: false,
            start_delay_ticks,
            build: None,
            queued: Vec::with_capacity(MAX_FOOTSTEPS),
            queued_ids: Vec::with_capacity(MAX_FOOTSTEPS),
            builds: 0,
            late_builds: 0,
            build_max: Duration::ZERO,
            cfg,
        })
    }

    fn n_joints(&self) -> usize {
        self.idx_q.len()
    }

    fn needs_state(&self) -> bool {
        true
    }

    fn observe_state(&mut self, st: &RobotState) {
        if st.q.len() == self.q_meas.len() && st.q.iter().all(|x| x.is_finite()) {
            self.q_meas.as_mut_slice().copy_from_slice(&st.q);
        }
        self.fallen |= st.fallen;
    }

    fn requests_rejected(&self) -> u64 {
        self.rejected
    }

    fn set_realtime(&mut self, realtime: bool) {
        self.realtime = realtime;
    }

    fn planned(&self) -> Option<(&[f64], [f64; 3])> {
        self.pg.as_ref().map(|g| {
            let s = g.last();
            (s.q.as_slice(), [s.com.x, s.com.y, s.com.z])
        })
    }

    fn summary(&self) -> serde_json::Value {
        let m = &self.q_meas;
        let (planned, planned_quat) = self
            .planned()
            .map_or(([0.0; 3], [1.0, 0.0, 0.0, 0.0]), |(q, _)| {
                ([q[0], q[1], q[2]], [q[3], q[4], q[5], q[6]])
            });
        let steps_planned = self.pg.as_ref().map_or(0, |g| g.timeline().steps().len());
        let off = [m[0] - planned[0], m[1] - planned[1], m[2] - planned[2]];
        serde_json::json!({
            "fell": self.fallen,
            "waist_measured": [m[0], m[1], m[2]],
            "waist_planned": planned,
            "waist_planned_quat": planned_quat,
            "waist_error_xy": off[0].hypot(off[1]),
            "steps_done": self.done_base + self.done_gen,
            "steps_in_last_plan": steps_planned,
            "requests_rejected": self.rejected,
            "stabilized_ticks": self.stab_ticks,
            "ik_failures": self.stab.output().ik_failures,
            "generator_builds": self.builds,
            "late_builds": self.late_builds,
            "build_max_ms": self.build_max.as_secs_f64() * 1e3,
        })
    }

    fn reset_from(&mut self, s: &SensorReading) -> Result<()> {
        // The encoders are the freshest joint measurement; the base pose comes from the state.
        for (k, &iq) in self.idx_q.iter().enumerate() {
            self.q_meas[iq] = s.joint_position[k];
        }
        let q = self.q_meas.clone();
        // Both soles flat at the lower one's height, under the measured CoM.
        let mut wb = WholeBody::new(&self.model, &q, &self.cfg.walk).map_err(engine_err)?;
        let (mut l, mut r) = wb.soles(&self.model, &q);
        let z = l.z.min(r.z);
        l.z = z;
        r.z = z;
        let mut data = model::Data::new(&self.model);
        let com = model::center_of_mass(&self.model, &mut data, &q);
        // First settle half: lower the feet under the measured CoM (quasi-static).
        let mut offset = wb.offset0;
        self.q_down.copy_from(&q);
        wb.realise(
            &self.model,
            &Vector2::new(com.x, com.y),
            &l,
            &r,
            &mut offset,
            &mut self.q_down,
            0,
        )
        .map_err(engine_err)?;
        // Second half: the CoM to its nominal place between the soles.
        let yaw = walk::wholebody::mean_yaw(l.yaw, r.yaw);
        let (sn, cs) = yaw.sin_cos();
        let o = self.com_offset;
        let c_mid = Vector2::new(
            0.5 * (l.x + r.x) + cs * o.x - sn * o.y,
            0.5 * (l.y + r.y) + sn * o.x + cs * o.y,
        );
        let mut q_stand = self.q_down.clone();
        wb.realise(&self.model, &c_mid, &l, &r, &mut offset, &mut q_stand, 0)
            .map_err(engine_err)?;
        self.q_stand.copy_from(&q_stand);
        // The standing generator is built in the background during the first blend.
        self.build = None;
        self.queued.clear();
        self.queued_ids.clear();
        self.pg = None;
        self.plan.steps.clear();
        self.plan_ids.clear();
        self.gen_ids.clear();
        self.last_done_id = 0;
        let due = self.ticks + self.settle_ticks as u64;
        self.spawn_build(BuildKind::Reset, &q_stand, due);
        self.q_settle.copy_from(&q);
        self.settle_left = 2 * self.settle_ticks;
        self.have_prev = false;
        self.walking_gen = false;
        self.done_base = 0;
        self.done_gen = 0;
        Ok(())
    }

    fn request(&mut self, req: &FootstepRequest) {
        self.specs.clear();
        self.spec_ids.clear();
        for st in req.steps.iter().take(MAX_FOOTSTEPS) {
            self.spec_ids.push(st.id);
            let mut sp = StepSpec::new(st.x, st.y, st.yaw);
            sp.foot = Some(match st.foot {
                Foot::Left => walk::Foot::Left,
                Foot::Right => walk::Foot::Right,
            });
            self.specs.push(sp);
        }
        if self.specs.is_empty() {
            return;
        }
        if let Some(kind) = self.build.as_ref().map(|b| b.kind) {
            // A build is pending: queue (append) or restart it (replace).
            match (kind, req.mode) {
                (BuildKind::Walk, FootstepMode::Append) => {
                    if !self.queue_specs() {
                        self.rejected += 1;
                    }
                }
                (BuildKind::Reset, _) => {
                    // Walk from the reset's standing posture; the walk generator replaces
                    // the standing one being built (it starts with a long stand anyway).
                    let due = self.build.as_ref().map_or(0, |b| b.due);
                    self.build = None;
                    self.queued.clear();
                    self.queued_ids.clear();
                    self.set_plan();
                    self.plan.first_swing = self.specs[0].foot.unwrap_or(walk::Foot::Right);
                    let due = due.min(self.ticks + self.start_delay_ticks);
                    let q0 = self.q_stand.clone();
                    self.spawn_build(BuildKind::Walk, &q0, due);
                }
                (BuildKind::Walk, _) => {
                    self.build = None;
                    self.queued.clear();
                    self.queued_ids.clear();
                    self.set_plan();
                    self.plan.first_swing = self.specs[0].foot.unwrap_or(walk::Foot::Right);
                    self.start_walk();
                }
            }
            return;
        }
        let walking = self.walking_gen && !self.gen_finished();
        if walking {
            let ok = req.mode == FootstepMode::Append
                && self
                    .pg
                    .as_mut()
                    .is_some_and(|g| g.append_steps(&self.specs, PlanFrame::Absolute).is_ok());
            if ok {
                self.gen_ids.extend_from_slice(&self.spec_ids);
            } else {
                self.rejected += 1;
            }
            return;
        }
        // Standing: a new walk from the planned standing configuration, built in the
        // background; the standing generator keeps commanding meanwhile.
        self.set_plan();
        self.plan.first_swing = self.specs[0].foot.unwrap_or(walk::Foot::Right);
        self.start_walk();
    }

    fn request_stop(&mut self) {
        self.queued.clear();
        self.queued_ids.clear();
        if self
            .build
            .as_ref()
            .is_some_and(|b| b.kind == BuildKind::Walk)
        {
            // The walk has not started: cancel it (the thread's result is dropped).
            self.build = None;
            return;
        }
        if let Some(g) = self.pg.as_mut() {
            g.request_stop();
            if self.walking_gen {
                self.gen_ids.truncate(g.timeline().steps().len());
            }
        }
    }

    fn stands_on(&mut self, step: &Footstep) -> bool {
        let (l, r) = self.wb_meas.soles(&self.model, &self.q_meas);
        let sole = match step.foot {
            Foot::Left => l,
            Foot::Right => r,
        };
        let d = (sole.x - step.x).hypot(sole.y - step.y);
        let dyaw = walk::footsteps::wrap_angle(sole.yaw - step.yaw).abs();
        d <= self.cfg.done_tolerance_m && dyaw <= self.cfg.done_tolerance_rad
    }

    fn step(
        &mut self,
        _dt_s: f64,
        sensors: Option<&SensorReading>,
        cmd: &mut JointCommand,
    ) -> Result<EngineStatus> {
        self.poll_build()?;
        if self.pg.is_none() && self.build.is_some() {
            return Ok(self.settle_without_generator(cmd));
        }
        let dt = self.cfg.walk.dt;
        let pg = self.pg.as_mut().ok_or_else(|| engine_err("not reset"))?;
        let sample: &WalkSample = match pg.tick().map_err(engine_err)? {
            Some(s) => s,
            None => pg.last(),
        };
        let (stab_support, support) = support_of(sample.support);
        let settling = self.settle_left > 0;
        let q_cmd: &DVector<f64> = match sensors {
            Some(m) if self.cfg.stabilize && self.have_prev && !settling => {
                let w = |a: &[f64; 6]| Wrench {
                    force: v3(&a[..3]),
                    torque: v3(&a[3..]),
                };
                let input = StabilizerInput {
                    q_plan: &sample.q,
                    com: sample.com,
                    com_vel: sample.com_vel,
                    zmp_ref: sample.zmp_ref,
                    right: sole(&sample.right),
                    left: sole(&sample.left),
                    support: stab_support,
                    com_height: None,
                    ft_right: w(&m.right_foot_wrench),
                    ft_left: w(&m.left_foot_wrench),
                    gyro: v3(&m.imu_angular_velocity),
                    accel: v3(&m.imu_linear_acceleration),
                };
                self.stab_ticks += 1;
                self.stab.tick(&input).map_err(engine_err)?
            }
            _ => &sample.q,
        };
        if settling {
            // Smooth blends: measured -> feet down (CoM kept) -> CoM centred (the plan).
            let n = self.settle_ticks.max(1);
            let i = 2 * n - self.settle_left;
            let (from, to, s) = if i < n {
                (&self.q_settle, &self.q_down, (i + 1) as f64 / n as f64)
            } else {
                (&self.q_down, &sample.q, (i + 1 - n) as f64 / n as f64)
            };
            let a = s * s * (3.0 - 2.0 * s);
            for (k, &iq) in self.idx_q.iter().enumerate() {
                cmd.position[k] = from[iq] + a * (to[iq] - from[iq]);
                cmd.velocity[k] = 0.0;
            }
            self.settle_left -= 1;
        } else {
            for (k, &iq) in self.idx_q.iter().enumerate() {
                cmd.position[k] = q_cmd[iq];
                cmd.velocity[k] = if self.have_prev {
                    (sample.q[iq] - self.q_prev[iq]) / dt
                } else {
                    0.0
                };
            }
        }
        if let Some((pan, tilt)) = self.head_idx {
            let h = &self.cfg.head;
            let t = self.ticks as f64 * dt;
            let ramp = (t / (0.25 * h.period_s)).min(1.0);
            let phase = std::f64::consts::TAU * t / h.period_s;
            cmd.position[pan] += ramp * h.pan_amplitude * phase.sin();
            cmd.position[tilt] += ramp * h.tilt;
        }
        cmd.torque.fill(0.0);
        self.q_prev.copy_from(&sample.q);
        self.have_prev = true;
        self.count_done();
        let finished = self.gen_finished();
        if finished && self.walking_gen {
            self.walking_gen = false;
        }
        let planned = self
            .pg
            .as_ref()
            .map_or(0, |g| g.timeline().steps().len() as u32);
        let done = self.done_base + self.done_gen;
        let starting = self
            .build
            .as_ref()
            .is_some_and(|b| b.kind == BuildKind::Walk);
        let remaining = if starting {
            (self.plan.steps.len() + self.queued.len()) as u32
        } else if self.walking_gen {
            planned.saturating_sub(self.done_gen)
        } else {
            0
        };
        self.ticks += 1;
        let (current_id, last_queued_id) = self.held_ids(starting);
        Ok(EngineStatus {
            walking: self.walking_gen || starting,
            support,
            steps_done: done,
            steps_remaining: remaining,
            last_done_id: self.last_done_id,
            current_id,
            last_queued_id,
        })
    }
}
