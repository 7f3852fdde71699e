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
//!   `q_stand` over another `settle_s`.
//! - **Footstep requests** ([`FootstepRequest`], world sole poses): while a walk is being
//!   generated they are appended ([`walk::WalkGenerator::append_steps`]); otherwise a new
//!   generator is built from the current planned standing configuration with the request
//!   as its plan (this one event allocates and runs the generator's priming, `2 N_L + 2`
//!   internal ticks). A request the generator refuses (infeasible step, too late to append,
//!   replace while walking) is dropped and counted ([`MotionEngine::requests_rejected`]).
//! - **Stop**: [`walk::WalkGenerator::request_stop`] (steps already in the preview window
//!   are still walked; the walk ends in double support).
//! - **Each tick** (the generator's period, 5 ms): the next planned sample; the stabilizer
//!   corrects it from the latest ankle F/T sensors and IMU (open loop when the readings are
//!   stale or the stabilizer is disabled); the command is the corrected actuated joints,
//!   with the planned joint rates (backward difference) as desired rates. Never allocates.

use model::Model;
use nalgebra::{DVector, Vector2, Vector3};
use serde::Deserialize;
use stabilizer::{SolePlan, Stabilizer, StabilizerInput, StabilizerParams, Wrench};
use walk::wholebody::WholeBody;
use walk::{PlanFrame, PlanSpec, StepSpec, WalkGenerator, WalkParams, WalkSample};

use super::motion::{EngineStatus, MotionEngine};
use crate::error::{Result, RuntimeError};
use crate::msg::{
    Foot, FootstepMode, FootstepRequest, JointCommand, MAX_FOOTSTEPS, RobotState, SensorReading,
    Support,
};

/// Configuration of [`WalkEngine`].
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields, default)]
pub struct WalkEngineConfig {
    /// Scene file whose robot (URDF, posture) is the model used (relative to the working
    /// directory); the same file as the robot's.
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
        }
    }
}

/// See the module documentation.
pub struct WalkEngine {
    cfg: WalkEngineConfig,
    model: Model,
    /// `idx_q` of the actuated joints, in command order.
    idx_q: Vec<usize>,
    pg: Option<WalkGenerator>,
    stab: Stabilizer,
    /// Latest measured configuration (nq), from the robot state.
    q_meas: DVector<f64>,
    /// Measured configuration at the last reset (settle blend start).
    q_settle: DVector<f64>,
    /// Both soles flat, CoM as measured (end of the first settle half).
    q_down: DVector<f64>,
    /// CoM minus the mid-sole point of the scene's initial posture, in the mid-sole yaw
    /// frame: where the standing CoM is put after a reset.
    com_offset: Vector2<f64>,
    settle_ticks: usize,
    settle_left: usize,
    /// Previous planned configuration (joint rates by backward difference).
    q_prev: DVector<f64>,
    have_prev: bool,
    specs: Vec<StepSpec>,
    plan: PlanSpec,
    /// The current generator has steps (a walk, not the standing placeholder).
    walking_gen: bool,
    /// Steps completed by previous generators since the reset.
    done_base: u32,
    /// Steps completed by the current generator.
    done_gen: u32,
    rejected: u64,
    stab_ticks: u64,
    fallen: bool,
}

impl std::fmt::Debug for WalkEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WalkEngine")
            .field("scene", &self.cfg.scene)
            .field("walking", &self.walking_gen)
            .field("steps_done", &(self.done_base + self.done_gen))
            .field("rejected", &self.rejected)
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

    fn new_generator(&self, plan: &PlanSpec, q0: &DVector<f64>) -> Result<WalkGenerator> {
        WalkGenerator::new(&self.model, &self.cfg.walk, plan, q0).map_err(engine_err)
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
            } else {
                break;
            }
        }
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
            what: cfg.scene.clone(),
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
        let model = robot.model.clone();
        let idx_q: Vec<usize> = robot.actuated.iter().map(|&j| model.idx_q[j]).collect();
        let q0 = robot.q.clone();
        let mut p = cfg.stabilizer.clone();
        p.dt = cfg.walk.dt;
        let stab = Stabilizer::new(&model, &p).map_err(engine_err)?;
        let settle_ticks = cfg.walk.ticks(cfg.settle_s);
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
            com_offset,
            model,
            idx_q,
            pg: None,
            stab,
            q_settle: q0.clone(),
            q_prev: q0.clone(),
            q_meas: q0,
            settle_ticks,
            settle_left: 0,
            have_prev: false,
            specs: Vec::with_capacity(MAX_FOOTSTEPS),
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

    fn summary(&self) -> serde_json::Value {
        let m = &self.q_meas;
        let (planned, steps_planned) = self.pg.as_ref().map_or(([0.0; 3], 0), |g| {
            let q = &g.last().q;
            ([q[0], q[1], q[2]], g.timeline().steps().len())
        });
        let off = [m[0] - planned[0], m[1] - planned[1], m[2] - planned[2]];
        serde_json::json!({
            "fell": self.fallen,
            "waist_measured": [m[0], m[1], m[2]],
            "waist_planned": planned,
            "waist_error_xy": off[0].hypot(off[1]),
            "steps_done": self.done_base + self.done_gen,
            "steps_in_last_plan": steps_planned,
            "requests_rejected": self.rejected,
            "stabilized_ticks": self.stab_ticks,
            "ik_failures": self.stab.output().ik_failures,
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
        self.plan.steps.clear();
        let g = self.new_generator(&self.plan, &q_stand)?;
        self.rebuild_stabilizer(g.com_height())?;
        self.pg = Some(g);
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
        for st in req.steps.iter().take(MAX_FOOTSTEPS) {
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
        let walking = self.walking_gen && !self.gen_finished();
        if walking {
            let ok = req.mode == FootstepMode::Append
                && self
                    .pg
                    .as_mut()
                    .is_some_and(|g| g.append_steps(&self.specs, PlanFrame::Absolute).is_ok());
            if !ok {
                self.rejected += 1;
            }
            return;
        }
        // Standing: a new walk from the planned standing configuration.
        let Some(g) = self.pg.as_ref() else {
            self.rejected += 1;
            return;
        };
        let q0 = g.last().q.clone();
        self.plan.steps.clear();
        self.plan.steps.extend_from_slice(&self.specs);
        self.plan.first_swing = self.specs[0].foot.unwrap_or(walk::Foot::Right);
        match self.new_generator(&self.plan, &q0) {
            Ok(g) => {
                if (g.com_height() - self.stab.params().com_height).abs() > 1e-9
                    && let Err(e) = self.rebuild_stabilizer(g.com_height())
                {
                    eprintln!("[walk engine] {e}");
                    self.rejected += 1;
                    return;
                }
                self.done_base += self.done_gen;
                self.done_gen = 0;
                self.pg = Some(g);
                self.walking_gen = true;
            }
            Err(e) => {
                eprintln!("[walk engine] footstep request refused: {e}");
                self.rejected += 1;
            }
        }
    }

    fn request_stop(&mut self) {
        if let Some(g) = self.pg.as_mut() {
            g.request_stop();
        }
    }

    fn step(
        &mut self,
        _dt_s: f64,
        sensors: Option<&SensorReading>,
        cmd: &mut JointCommand,
    ) -> Result<EngineStatus> {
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
        let remaining = if self.walking_gen {
            planned.saturating_sub(self.done_gen)
        } else {
            0
        };
        Ok(EngineStatus {
            walking: self.walking_gen,
            support,
            steps_done: done,
            steps_remaining: remaining,
        })
    }
}
