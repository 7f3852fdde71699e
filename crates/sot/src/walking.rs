//! Walking inside the stack: the pattern generator's motion as tasks.
//!
//! From each [`walk::WalkSample`] of the generator (Stasse et al. 2008, sec. 7: "walking
//! first, then a CoM task"), in decreasing priority:
//!
//! 1. the two soles, 6-D ([`crate::FeatureKind::FramePose`], targets
//!    [`walk::wholebody::sole_placement`] of the sample's feet);
//! 2. the CoM x/y (target `sample.com`, feed-forward `sample.com_vel`);
//! 3. the waist attitude (orientation of the root link, target the generator's waist
//!    orientation) and the waist height;
//! 4. the posture of the upper body (every joint outside the legs) at its initial angles.
//!
//! The feet's and the waist's feed-forward terms are the velocities of their targets over
//! the tick, `log6(M*_k^{-1} M*_{k+1}) / dt` (so the caller passes the next sample too: run
//! the generator one tick ahead). The joint velocities are integrated over `dt` (200 Hz)
//! into the joint command `q_{k+1}` ([`WalkingStack::q`]). Lower-priority tasks (gaze,
//! gripper) can be added to [`WalkingStack::stack_mut`] with priorities between
//! [`WalkingStack::WALK_PRIORITY`] and [`WalkingStack::POSTURE_PRIORITY`] (below the walk,
//! above the upper-body posture, which would otherwise take every direction left). The
//! stabilizer and the simulator are not in this loop yet.

use model::{Model, Se3, jacobian_center_of_mass};
use nalgebra::{DVector, Vector3};
use walk::WalkSample;
use walk::wholebody::sole_placement;

use crate::error::SotError;
use crate::feature::{Feature, FeatureKind};
use crate::lie::{log3, log6};
use crate::stack::{Stack, StackParams, TaskId};
use crate::task::{Gain, Task};

/// Gains of the walking tasks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkingParams {
    /// Gain of the feet, CoM and waist tasks (1/s). Default 200, i.e. `1/dt` at 200 Hz:
    /// the error left at a tick is corrected in the next one, on top of the feed-forward
    /// (100 /s doubles the tracking errors and the ZMP deviation, `tests/walk_in_stack.rs`).
    pub gain: f64,
    /// Gain of the upper-body posture (1/s). Default 10.
    pub posture_gain: f64,
    /// Largest joint rate of the upper-body posture's feedback (rad/s; see
    /// [`Task::set_max_rate`]): an arm released by a grasp task comes back at this rate
    /// instead of `posture_gain` times its deflection. Default 0.5.
    pub posture_max_rate: Option<f64>,
    /// The stack's parameters.
    pub stack: StackParams,
}

impl Default for WalkingParams {
    fn default() -> Self {
        Self {
            gain: 200.0,
            posture_gain: 10.0,
            posture_max_rate: Some(0.5),
            stack: StackParams::default(),
        }
    }
}

/// The walking tasks in a [`Stack`], and the integrated joint command.
#[derive(Clone, Debug)]
pub struct WalkingStack {
    stack: Stack,
    left: TaskId,
    right: TaskId,
    com: TaskId,
    waist: TaskId,
    waist_z: TaskId,
    posture: TaskId,
    q: DVector<f64>,
    q_next: DVector<f64>,
    ff6: [f64; 6],
}

fn leg_joint(name: &str) -> bool {
    name.starts_with("RLEG")
        || name.starts_with("LLEG")
        || name.contains("leg")
        || name.contains("LEG")
}

impl WalkingStack {
    /// Priority of the last walking task (waist attitude and height): tasks with a larger
    /// priority value come below the walk.
    pub const WALK_PRIORITY: i32 = 2;
    /// Priority of the upper-body posture, the last task.
    pub const POSTURE_PRIORITY: i32 = 10;

    /// The tasks at the configuration `q0` (the generator's first sample).
    ///
    /// # Errors
    /// A model without the frames `l_sole`, `r_sole` and a root link, sizes, bad gains.
    pub fn new(model: &Model, q0: &DVector<f64>, params: WalkingParams) -> Result<Self, SotError> {
        if q0.len() != model.nq {
            return Err(SotError::SizeMismatch {
                name: "q0",
                got: q0.len(),
                expected: model.nq,
            });
        }
        crate::error::check_finite("q0", q0.as_slice())?;
        let mut data = model::Data::new(model);
        jacobian_center_of_mass(model, &mut data, q0);
        let root = model
            .body_names
            .get(1)
            .cloned()
            .ok_or_else(|| SotError::UnknownFrameName("root link".into()))?;
        let place = |name: &str| -> Result<Se3, SotError> {
            let f = model
                .frame_id(name)
                .ok_or_else(|| SotError::UnknownFrameName(name.to_string()))?;
            Ok(model::frame_placement(model, &data, f))
        };
        let g = Gain::Constant(params.gain);
        let mut stack = Stack::new(model, params.stack)?;
        let left = stack.add_task(
            Task::new(
                "left sole",
                Feature::frame_pose(model, "l_sole", place("l_sole")?)?,
                g,
            )?,
            0,
            true,
        )?;
        let right = stack.add_task(
            Task::new(
                "right sole",
                Feature::frame_pose(model, "r_sole", place("r_sole")?)?,
                g,
            )?,
            0,
            true,
        )?;
        let com = stack.add_task(
            Task::with_rows("com", Feature::com(model, data.com)?, g, &[0, 1])?,
            1,
            true,
        )?;
        let w = place(&root)?;
        let waist = stack.add_task(
            Task::new(
                "waist attitude",
                Feature::orientation(model, &root, w.rot)?,
                g,
            )?,
            Self::WALK_PRIORITY,
            true,
        )?;
        let waist_z = stack.add_task(
            Task::with_rows(
                "waist height",
                Feature::position(model, &root, w.trans)?,
                g,
                &[2],
            )?,
            Self::WALK_PRIORITY,
            true,
        )?;
        let upper: Vec<&str> = model
            .actuated_joint_names()
            .filter(|n| !leg_joint(n))
            .collect();
        let mut posture_task = Task::new(
            "upper body",
            Feature::posture(model, &upper, q0)?,
            Gain::Constant(params.posture_gain),
        )?;
        posture_task.set_max_rate(params.posture_max_rate)?;
        let posture = stack.add_task(posture_task, Self::POSTURE_PRIORITY, true)?;
        Ok(Self {
            stack,
            left,
            right,
            com,
            waist,
            waist_z,
            posture,
            q: q0.clone(),
            q_next: q0.clone(),
            ff6: [0.0; 6],
        })
    }

    /// The joint command (configuration) after the last step.
    pub fn q(&self) -> &DVector<f64> {
        &self.q
    }

    /// The stack (task errors, reports).
    pub fn stack(&self) -> &Stack {
        &self.stack
    }

    /// The stack, to add or switch lower-priority tasks.
    pub fn stack_mut(&mut self) -> &mut Stack {
        &mut self.stack
    }

    /// The ids of the walking tasks: left sole, right sole, CoM, waist attitude, waist
    /// height, upper-body posture.
    pub fn task_ids(&self) -> [TaskId; 6] {
        [
            self.left,
            self.right,
            self.com,
            self.waist,
            self.waist_z,
            self.posture,
        ]
    }

    /// One control tick: targets from `sample` (tick `k`), feed-forward from `sample` to
    /// `next` (tick `k + 1`; `None` at the end of the walk: no feed-forward), solve at the
    /// current command and integrate over `dt`. Returns the new command `q_{k+1}`.
    /// Never allocates.
    ///
    /// # Errors
    /// Those of [`Stack::tick`].
    pub fn step(
        &mut self,
        model: &Model,
        sample: &WalkSample,
        next: Option<&WalkSample>,
        dt: f64,
    ) -> Result<&DVector<f64>, SotError> {
        let base = |q: &DVector<f64>| model::free_flyer_placement(q, 0);
        for (id, foot, foot_next) in [
            (self.left, &sample.left, next.map(|n| &n.left)),
            (self.right, &sample.right, next.map(|n| &n.right)),
        ] {
            let target = sole_placement(foot);
            let ff = foot_next.map(|f| {
                let (rho, phi) = log6(&target.inverse().mul(&sole_placement(f)));
                [rho.x, rho.y, rho.z, phi.x, phi.y, phi.z]
            });
            self.ff6 = ff.map_or([0.0; 6], |f| f.map(|x| x / dt));
            let t = self.stack.task_mut(id)?;
            if let FeatureKind::FramePose { target: tg, .. } = t.feature_mut().kind_mut() {
                *tg = target;
            }
            t.set_feed_forward(&self.ff6)?;
        }
        {
            let t = self.stack.task_mut(self.com)?;
            if let FeatureKind::Com { target } = t.feature_mut().kind_mut() {
                *target = sample.com;
            }
            t.set_feed_forward(&[sample.com_vel.x, sample.com_vel.y])?;
        }
        let w = base(&sample.q);
        let w_next = next.map(|n| base(&n.q));
        {
            let t = self.stack.task_mut(self.waist)?;
            if let FeatureKind::Orientation { target, .. } = t.feature_mut().kind_mut() {
                *target = w.rot;
            }
            let omega = w_next.map_or(Vector3::zeros(), |n| {
                log3(&(w.rot.transpose() * n.rot)) / dt
            });
            t.set_feed_forward(omega.as_slice())?;
        }
        {
            let t = self.stack.task_mut(self.waist_z)?;
            if let FeatureKind::Position { target, .. } = t.feature_mut().kind_mut() {
                *target = w.trans;
            }
            let vz = w_next.map_or(0.0, |n| (n.trans.z - w.trans.z) / dt);
            t.set_feed_forward(&[vz])?;
        }
        let v = self.stack.tick(model, &self.q, dt)?;
        model.integrate(&self.q, v, dt, &mut self.q_next);
        std::mem::swap(&mut self.q, &mut self.q_next);
        Ok(&self.q)
    }
}
