//! The stack: tasks in priority order, joint limits, smooth insertion and removal, one
//! call per control tick.
//!
//! ## One tick ([`Stack::tick`])
//! 1. One pass of kinematics at `q` ([`model::jacobian_center_of_mass`]: placements,
//!    joint Jacobians, CoM and its Jacobian); every active task computes its error,
//!    Jacobian and reference `e'* = -lambda(e) e + e'_ff` (plus the insertion blend).
//! 2. The hierarchy is solved ([`crate::solver`]) under the **joint limits**, the top
//!    priority: each limited joint's velocity must stay in
//!    `[max((q_lo + margin - q)/h, -s v_max), min((q_hi - margin - q)/h, s v_max)]`
//!    (position limits as a velocity damper with horizon `h >= dt`
//!    ([`StackParams::limit_horizon`]): explicit integration `q + v dt` never crosses
//!    them and a joint slows down as it approaches one; and velocity limits). A joint whose velocity leaves its interval is **locked** at the violated
//!    bound (an equality above every task, removing its column from the hierarchy) and
//!    the hierarchy is solved again, up to [`StackParams::max_lock_iterations`] times
//!    (the active-set strategy of saturation in the null space). The tasks therefore keep
//!    their priorities with the limits on top; a final clamp to the intervals catches what
//!    the iterations have not resolved and the blends below, so integrating the output
//!    over `dt` never crosses a limit (`tests/joint_limits.rs`).
//! 3. **Smoothing** (Mansard and Chaumette 2009), with rate `mu`
//!    ([`StackParams::smoothing_rate`]), at the tick `t0` of a switch:
//!    - an inserted task's reference is blended from its velocity at the switch,
//!      `e'*(t) = e'*_nom(t) + exp(-mu (t - t0)) (J(t0) v(t0^-) - e'*_nom(t0))`, so it
//!      starts exactly at the velocity it had;
//!    - the jump that a switch causes in the lower levels is blended out in the joint
//!      space, `v(t) = v_stack(t) + exp(-mu (t - t0)) P (v(t0^-) - v_stack(t0))`, with `P`
//!      the projector on the null space of the tasks above the switched one (for an
//!      insertion, of the inserted task too): the tasks above are untouched.
//!
//!    The weight `exp(-mu (t - t0))` above is [`BlendProfile::Exponential`]; the default
//!    [`BlendProfile::CriticallyDamped`] uses `(1 + mu (t - t0)) exp(-mu (t - t0))`, which
//!    also leaves the velocity's rate of change continuous. Several switches at one tick,
//!    or one during another's blend, are blended in priority order, each from the
//!    difference left by the ones before, so no jump is counted twice. Without smoothing
//!    the output jumps at a switch by the task's share of the solution
//!    (`tests/switching.rs` compares them, on a standing and on a walking stack).
//!
//! Tasks are added once ([`Stack::add_task`], which allocates) and inserted or removed at
//! run time ([`Stack::insert`], [`Stack::remove`], which do not): the tick never allocates.

use model::{Data, JointKind, Model, jacobian_center_of_mass};
use nalgebra::DVector;

use crate::error::{SotError, check_finite};
use crate::solver::{HierarchicalSolver, LevelReport, SolverParams};
use crate::task::{Switch, Task};

/// Parameters of the stack.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StackParams {
    /// Solver parameters.
    pub solver: SolverParams,
    /// `mu` of the smooth switching (1/s); `None` switches abruptly. Default 10 /s (a
    /// time constant of 0.1 s: the blend then changes the velocity by at most `mu dt` = 5 %
    /// of the switch's jump per 5 ms tick).
    pub smoothing_rate: Option<f64>,
    /// How the blends of a switch fade (see [`BlendProfile`]). Default
    /// [`BlendProfile::CriticallyDamped`].
    pub blend_profile: BlendProfile,
    /// Whether joint limits are enforced. Default true.
    pub joint_limits: bool,
    /// Margin kept from each position limit (rad or m). Default 0.
    pub position_margin: f64,
    /// Fraction of the model's velocity limits allowed. Default 1.
    pub velocity_scale: f64,
    /// Largest number of re-solves with locked joints per tick. Default 6.
    pub max_lock_iterations: usize,
    /// Time over which a joint may close its distance to a position limit (s; at least
    /// one tick): the velocity towards a limit is bounded by `distance / limit_horizon`,
    /// so a joint slows down smoothly as it approaches its limit (a velocity damper)
    /// instead of stopping in one tick. Default 0.1 s; 0 gives the one-tick bound.
    pub limit_horizon: f64,
}

impl Default for StackParams {
    fn default() -> Self {
        Self {
            solver: SolverParams::default(),
            smoothing_rate: Some(10.0),
            blend_profile: BlendProfile::CriticallyDamped,
            joint_limits: true,
            position_margin: 0.0,
            velocity_scale: 1.0,
            max_lock_iterations: 6,
            limit_horizon: 0.1,
        }
    }
}

/// The weight `w(t - t0)` of a switch's blends (both start at 1 at the switch).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlendProfile {
    /// `exp(-mu (t - t0))` (Mansard and Chaumette 2009): continuous velocity, but the
    /// blend's rate is largest at the switch, where the velocity changes by `(1 -
    /// exp(-mu dt))` (5 % at `mu` = 10 /s, 200 Hz) of the switch's jump in one tick.
    Exponential,
    /// `(1 + mu (t - t0)) exp(-mu (t - t0))`, the response of a critically damped second
    /// order: the same time scale, but the weight leaves 1 with a zero slope, so the
    /// velocity is continuous *and* its rate of change starts at zero; the largest change
    /// in one tick is `mu dt / e` (1.8 %) of the jump, 2.7 times less.
    CriticallyDamped,
}

impl BlendProfile {
    /// The weight at `age = t - t0 >= 0`.
    pub fn weight(self, mu: f64, age: f64) -> f64 {
        let x = mu * age;
        match self {
            BlendProfile::Exponential => (-x).exp(),
            BlendProfile::CriticallyDamped => (1.0 + x) * (-x).exp(),
        }
    }
}

/// Identifier of a task in a [`Stack`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TaskId(usize);

/// What the last tick did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickReport {
    /// Solves done (1 + the re-solves for joint locks).
    pub solves: usize,
    /// Joints locked at a limit in the final solve.
    pub locked: usize,
    /// Joints clamped after the solve (unresolved locks or blends).
    pub clamped: usize,
}

/// The stack of tasks (see the module doc).
#[derive(Clone, Debug)]
pub struct Stack {
    nq: usize,
    nv: usize,
    params: StackParams,
    data: Data,
    tasks: Vec<Task>,
    priorities: Vec<i32>,
    /// Task indices in priority order (smallest priority value first = highest).
    order: Vec<usize>,
    solver: HierarchicalSolver,
    reports: Vec<LevelReport>,
    used_before: Vec<usize>,
    used_after: Vec<usize>,
    /// `(q index, v index)` of each limited joint.
    limited: Vec<(usize, usize)>,
    lo: DVector<f64>,
    hi: DVector<f64>,
    /// The intervals of the final clamp (see [`Stack::tick`]'s limits).
    final_lo: DVector<f64>,
    final_hi: DVector<f64>,
    locked: Vec<bool>,
    lock_value: DVector<f64>,
    /// Largest joint acceleration of each velocity component (rad/s^2; infinite: none).
    accel: DVector<f64>,
    qdot: DVector<f64>,
    qdot_prev: DVector<f64>,
    have_prev: bool,
    time: f64,
    last: TickReport,
}

impl Stack {
    /// An empty stack for `model`.
    ///
    /// # Errors
    /// Invalid parameters.
    pub fn new(model: &Model, params: StackParams) -> Result<Self, SotError> {
        if let Some(mu) = params.smoothing_rate
            && !(mu.is_finite() && mu > 0.0)
        {
            return Err(SotError::BadParameter {
                name: "smoothing_rate",
                value: mu,
                expected: "finite and > 0",
            });
        }
        if !(params.position_margin.is_finite() && params.position_margin >= 0.0) {
            return Err(SotError::BadParameter {
                name: "position_margin",
                value: params.position_margin,
                expected: "finite and >= 0",
            });
        }
        if !(params.limit_horizon.is_finite() && params.limit_horizon >= 0.0) {
            return Err(SotError::BadParameter {
                name: "limit_horizon",
                value: params.limit_horizon,
                expected: "finite and >= 0",
            });
        }
        if !(params.velocity_scale.is_finite() && params.velocity_scale > 0.0) {
            return Err(SotError::BadParameter {
                name: "velocity_scale",
                value: params.velocity_scale,
                expected: "finite and > 0",
            });
        }
        let nv = model.nv;
        let mut limited = Vec::new();
        for j in 1..model.njoints {
            if matches!(
                model.kinds[j],
                JointKind::Revolute { .. } | JointKind::Prismatic { .. }
            ) {
                let (iq, iv) = (model.idx_q[j], model.idx_v[j]);
                let finite = model.lower_position_limit[iq].is_finite()
                    || model.upper_position_limit[iq].is_finite()
                    || model.velocity_limit[iv].is_finite();
                if finite {
                    limited.push((iq, iv));
                }
            }
        }
        Ok(Self {
            nq: model.nq,
            nv,
            params,
            data: Data::new(model),
            tasks: Vec::new(),
            priorities: Vec::new(),
            order: Vec::new(),
            solver: HierarchicalSolver::new(nv, 6, params.solver)?,
            reports: Vec::new(),
            used_before: Vec::new(),
            used_after: Vec::new(),
            limited,
            lo: DVector::from_element(nv, f64::NEG_INFINITY),
            hi: DVector::from_element(nv, f64::INFINITY),
            final_lo: DVector::from_element(nv, f64::NEG_INFINITY),
            final_hi: DVector::from_element(nv, f64::INFINITY),
            locked: vec![false; nv],
            lock_value: DVector::zeros(nv),
            accel: DVector::from_element(nv, f64::INFINITY),
            qdot: DVector::zeros(nv),
            qdot_prev: DVector::zeros(nv),
            have_prev: false,
            time: 0.0,
            last: TickReport::default(),
        })
    }

    /// Add a task with a priority (smaller = more important; equal priorities keep the
    /// order of addition). `active` puts it in the stack at once, without blending;
    /// otherwise it waits for [`Stack::insert`]. Allocates (setup time).
    ///
    /// # Errors
    /// A task built for another model size.
    pub fn add_task(
        &mut self,
        task: Task,
        priority: i32,
        active: bool,
    ) -> Result<TaskId, SotError> {
        if task.jacobian().ncols() != self.nv {
            return Err(SotError::SizeMismatch {
                name: "task Jacobian columns",
                got: task.jacobian().ncols(),
                expected: self.nv,
            });
        }
        if task.rows() > self.solver.max_rows() {
            self.solver = HierarchicalSolver::new(self.nv, task.rows(), self.params.solver)?;
        }
        let id = self.tasks.len();
        let mut task = task;
        task.active = active;
        self.tasks.push(task);
        self.priorities.push(priority);
        let pos = self
            .order
            .iter()
            .position(|&i| self.priorities[i] > priority)
            .unwrap_or(self.order.len());
        self.order.insert(pos, id);
        self.reports.push(LevelReport::default());
        self.used_before.push(0);
        self.used_after.push(0);
        Ok(TaskId(id))
    }

    fn index(&self, id: TaskId) -> Result<usize, SotError> {
        if id.0 < self.tasks.len() {
            Ok(id.0)
        } else {
            Err(SotError::UnknownTask(id.0))
        }
    }

    /// Insert a task into the stack at the next tick, smoothly when smoothing is on. Does
    /// nothing if it is already in.
    ///
    /// # Errors
    /// Unknown id.
    pub fn insert(&mut self, id: TaskId) -> Result<(), SotError> {
        let i = self.index(id)?;
        let t = &mut self.tasks[i];
        if t.active {
            return Ok(());
        }
        t.active = true;
        if self.params.smoothing_rate.is_some() {
            t.ref_pending = true;
            t.q_pending = true;
            t.switch = Switch::Insert;
        }
        Ok(())
    }

    /// Remove a task from the stack at the next tick, smoothly when smoothing is on. Does
    /// nothing if it is not in.
    ///
    /// # Errors
    /// Unknown id.
    pub fn remove(&mut self, id: TaskId) -> Result<(), SotError> {
        let i = self.index(id)?;
        let t = &mut self.tasks[i];
        if !t.active {
            return Ok(());
        }
        t.active = false;
        t.ref_weight = 0.0;
        t.ref_pending = false;
        if self.params.smoothing_rate.is_some() {
            t.q_pending = true;
            t.switch = Switch::Remove;
        }
        Ok(())
    }

    /// Bound the acceleration of the limited joints (rad/s^2 per velocity component,
    /// `f64::INFINITY` for none): each tick's velocity stays within `a dt` of the last
    /// tick's, as a joint whose drive can deliver only so much torque (a heavy armature)
    /// can follow. The position and velocity limits win where the two conflict. Setup
    /// time.
    ///
    /// # Errors
    /// A vector of the wrong length, a bound that is not > 0 (NaN included).
    pub fn set_acceleration_limits(&mut self, accel: &DVector<f64>) -> Result<(), SotError> {
        if accel.len() != self.nv {
            return Err(SotError::SizeMismatch {
                name: "acceleration limits",
                got: accel.len(),
                expected: self.nv,
            });
        }
        if let Some(&a) = accel.iter().find(|a| a.is_nan() || **a <= 0.0) {
            return Err(SotError::BadParameter {
                name: "acceleration limit",
                value: a,
                expected: "> 0 (infinite for none)",
            });
        }
        self.accel.copy_from(accel);
        Ok(())
    }

    /// The acceleration limits (rad/s^2; infinite: none).
    pub fn acceleration_limits(&self) -> &DVector<f64> {
        &self.accel
    }

    /// A task.
    ///
    /// # Errors
    /// Unknown id.
    pub fn task(&self, id: TaskId) -> Result<&Task, SotError> {
        Ok(&self.tasks[self.index(id)?])
    }

    /// A task, to move its target or feed-forward.
    ///
    /// # Errors
    /// Unknown id.
    pub fn task_mut(&mut self, id: TaskId) -> Result<&mut Task, SotError> {
        let i = self.index(id)?;
        Ok(&mut self.tasks[i])
    }

    /// The solver's report for a task at the last tick (rank found, free directions).
    ///
    /// # Errors
    /// Unknown id.
    pub fn level_report(&self, id: TaskId) -> Result<LevelReport, SotError> {
        Ok(self.reports[self.index(id)?])
    }

    /// What the last tick did.
    pub fn last_report(&self) -> TickReport {
        self.last
    }

    /// Which velocity components the last tick locked at a bound of their interval
    /// (position, velocity or acceleration limit), indexed like `v`.
    pub fn locked(&self) -> &[bool] {
        &self.locked
    }

    /// The joint velocity of the last tick.
    pub fn qdot(&self) -> &DVector<f64> {
        &self.qdot
    }

    /// The model workspace (kinematics at the last tick's `q`).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Time since the first tick (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The parameters.
    pub fn params(&self) -> &StackParams {
        &self.params
    }

    /// Forget the previous velocity (the next tick starts without blending).
    pub fn reset_history(&mut self) {
        self.have_prev = false;
        for t in &mut self.tasks {
            t.ref_weight = 0.0;
            t.ref_pending = false;
            t.q_weight = 0.0;
            t.q_pending = false;
        }
    }

    /// One control tick at configuration `q` for a period `dt` (s): the joint velocity
    /// `v` (`nv`) to apply over the period (integrate it with [`Model::integrate`]).
    /// Never allocates.
    ///
    /// # Errors
    /// Wrong sizes, non-finite `q`, `dt <= 0`, a feature that cannot be evaluated
    /// (visual point behind the camera).
    pub fn tick(
        &mut self,
        model: &Model,
        q: &DVector<f64>,
        dt: f64,
    ) -> Result<&DVector<f64>, SotError> {
        if q.len() != self.nq || model.nv != self.nv {
            return Err(SotError::SizeMismatch {
                name: "q",
                got: q.len(),
                expected: self.nq,
            });
        }
        check_finite("q", q.as_slice())?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SotError::BadParameter {
                name: "dt",
                value: dt,
                expected: "finite and > 0",
            });
        }
        jacobian_center_of_mass(model, &mut self.data, q);
        for &i in &self.order {
            let t = &mut self.tasks[i];
            if !t.active {
                continue;
            }
            t.update(model, &self.data, q)?;
            if t.ref_pending {
                t.ref_pending = false;
                if self.have_prev {
                    // ref_blend = J v(t0^-) - e'*_nom(t0)
                    t.blend_reference_from(&self.qdot_prev);
                    t.ref_blend -= &t.reference;
                    t.ref_weight = 1.0;
                    t.ref_age = 0.0;
                }
            }
            if t.ref_weight > 0.0 {
                t.reference.axpy(t.ref_weight, &t.ref_blend, 1.0);
            }
        }
        // Velocity intervals of the limited joints.
        if self.params.joint_limits {
            let s = self.params.velocity_scale;
            let margin = self.params.position_margin;
            let horizon = self.params.limit_horizon.max(dt);
            for &(iq, iv) in &self.limited {
                let vmax = s * model.velocity_limit[iv];
                let (d_lo, d_hi) = (
                    model.lower_position_limit[iq] + margin - q[iq],
                    model.upper_position_limit[iq] - margin - q[iq],
                );
                let mut p_lo = d_lo / horizon;
                let mut p_hi = d_hi / horizon;
                // A joint whose acceleration is bounded approaches a position limit no
                // faster than it can stop before it, braking by `a dt` per tick: the
                // distance it covers then is `v^2 / (2 a) + v dt / 2`, so `v <= -a dt / 2 +
                // sqrt((a dt / 2)^2 + 2 a d)` (else the limit's damper brakes it within a
                // tick: seen as a 0.56-0.69 rad/s jump of the elbow reaching out).
                // That curve replaces the damper's `d / horizon` (whose exponential approach
                // decelerates by `v / horizon`, more than `a` near the limit), bounded by
                // `d / dt` (no tick steps past the limit).
                let a = self.accel[iv];
                if a.is_finite() {
                    let h = 0.5 * a * dt;
                    let stop = |d: f64| (-h + (h * h + 2.0 * a * d).sqrt()).min(d / dt);
                    if d_hi > 0.0 {
                        p_hi = stop(d_hi);
                    }
                    if d_lo < 0.0 {
                        p_lo = -stop(-d_lo);
                    }
                }
                let mut lo = p_lo.max(-vmax);
                let mut hi = p_hi.min(vmax);
                if lo > hi {
                    // Outside the limits already (or a margin wider than the range): move
                    // back as fast as allowed.
                    if p_hi < -vmax {
                        hi = -vmax;
                        lo = -vmax;
                    } else if p_lo > vmax {
                        lo = vmax;
                        hi = vmax;
                    } else {
                        let mid = 0.5 * (lo + hi);
                        lo = mid;
                        hi = mid;
                    }
                }
                // The final clamp (after the switches' blends) of an acceleration-bounded
                // joint: the acceleration bound and no step past the limit this tick,
                // rather than the braking curve (a blend carrying the joint beyond the curve
                // decays within a few ticks; snapping it back onto the curve was a jump).
                let mut hard = None;
                if self.have_prev && a.is_finite() {
                    let (alo, ahi) = (self.qdot_prev[iv] - a * dt, self.qdot_prev[iv] + a * dt);
                    if alo.max(lo) <= ahi.min(hi) {
                        lo = lo.max(alo);
                        hi = hi.min(ahi);
                    }
                    let (mut hlo, mut hhi) = ((d_lo / dt).max(-vmax), (d_hi / dt).min(vmax));
                    // Towards a limit no faster than the braking curve (`p_hi`, `p_lo`
                    // above), or, carried beyond it (a blend), braking at `a` from the last
                    // velocity: coasting on until `d / dt` binds stops the joint within a
                    // tick (0.4 rad/s at the head).
                    if d_hi > 0.0 {
                        hhi = hhi.min(p_hi.max(alo));
                    }
                    if d_lo < 0.0 {
                        hlo = hlo.max(p_lo.min(ahi));
                    }
                    if hlo <= hhi && alo.max(hlo) <= ahi.min(hhi) {
                        hard = Some((alo.max(hlo), ahi.min(hhi)));
                    }
                }
                self.lo[iv] = lo;
                self.hi[iv] = hi;
                (self.final_lo[iv], self.final_hi[iv]) = hard.unwrap_or((lo, hi));
            }
        }
        // Solve, locking the joints that leave their intervals.
        self.locked.fill(false);
        let mut report = TickReport::default();
        let iterations = if self.params.joint_limits {
            self.params.max_lock_iterations
        } else {
            0
        };
        for it in 0..=iterations {
            self.solver.reset_locked(&self.locked, &self.lock_value);
            for &i in &self.order {
                self.used_before[i] = self.solver.used();
                let t = &mut self.tasks[i];
                if t.active {
                    let eta = t.damping().unwrap_or(self.params.solver.damping);
                    let (j, target) = t.level(self.solver.qdot());
                    self.reports[i] = self.solver.add_level_damped(j, target, eta)?;
                } else {
                    self.reports[i] = LevelReport::default();
                }
                self.used_after[i] = self.solver.used();
            }
            report.solves = it + 1;
            if !self.params.joint_limits {
                break;
            }
            let v = self.solver.qdot();
            let mut new_lock = false;
            let tol = 1e-12;
            for &(_, iv) in &self.limited {
                if self.locked[iv] {
                    continue;
                }
                if v[iv] > self.hi[iv] + tol {
                    self.locked[iv] = true;
                    self.lock_value[iv] = self.hi[iv];
                    new_lock = true;
                } else if v[iv] < self.lo[iv] - tol {
                    self.locked[iv] = true;
                    self.lock_value[iv] = self.lo[iv];
                    new_lock = true;
                }
            }
            if !new_lock || it == iterations {
                break;
            }
        }
        report.locked = self.locked.iter().filter(|l| **l).count();
        self.qdot.copy_from(self.solver.qdot());
        // Joint-space blends of the switches: first the blends of earlier switches, then
        // those of this tick's switches in priority order, each from the difference between
        // the last output and the output so far (so that simultaneous or overlapping
        // switches do not count the same jump twice).
        let (mu, profile) = (self.params.smoothing_rate, self.params.blend_profile);
        let weight = |age: f64| mu.map_or(0.0, |mu| profile.weight(mu, age));
        for &i in &self.order {
            let t = &mut self.tasks[i];
            if t.q_weight > 0.0 && !t.q_pending {
                let start = match t.switch {
                    Switch::Insert => self.used_after[i],
                    Switch::Remove => self.used_before[i],
                };
                self.solver
                    .add_projected(start, &t.q_blend, t.q_weight, &mut self.qdot);
            }
        }
        for &i in &self.order {
            let t = &mut self.tasks[i];
            if t.q_pending {
                t.q_pending = false;
                if self.have_prev {
                    t.q_blend.copy_from(&self.qdot_prev);
                    t.q_blend -= &self.qdot;
                    t.q_weight = 1.0;
                    t.q_age = 0.0;
                    let start = match t.switch {
                        Switch::Insert => self.used_after[i],
                        Switch::Remove => self.used_before[i],
                    };
                    self.solver
                        .add_projected(start, &t.q_blend, 1.0, &mut self.qdot);
                }
            }
            if t.q_weight > 0.0 {
                t.q_age += dt;
                t.q_weight = weight(t.q_age);
                if t.q_weight < 1e-9 {
                    t.q_weight = 0.0;
                }
            }
            if t.ref_weight > 0.0 {
                t.ref_age += dt;
                t.ref_weight = weight(t.ref_age);
                if t.ref_weight < 1e-9 {
                    t.ref_weight = 0.0;
                }
            }
        }
        // Final clamp to the intervals.
        if self.params.joint_limits {
            for &(_, iv) in &self.limited {
                let v = self.qdot[iv];
                let c = v.clamp(self.final_lo[iv], self.final_hi[iv]);
                if c != v {
                    self.qdot[iv] = c;
                    report.clamped += 1;
                }
            }
        }
        self.qdot_prev.copy_from(&self.qdot);
        self.have_prev = true;
        self.time += dt;
        self.last = report;
        Ok(&self.qdot)
    }
}
