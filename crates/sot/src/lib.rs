//! # walkvision-sot: the stack of tasks
//!
//! Prioritised whole-body inverse kinematics at the velocity level (Mansard, Stasse,
//! Evrard and Kheddar, *A versatile generalized inverted kinematics implementation for
//! collaborative working humanoid robots: the stack of tasks*, ICAR 2009), as used by
//! Stasse et al. (IJHR 2008, sec. 7) to embed walking, gaze and grasping in one motion.
//!
//! ## Model
//! A **feature** ([`feature`]) is a function `s(q)` with its Jacobian, `s' = J v`, and an
//! error `e = s - s*` to a target. A **task** ([`task`]) selects rows of the error and
//! asks for the reference velocity
//!
//! ```text
//! e'* = -lambda(e) e + e'_ff,      lambda constant or adaptive (see [`Gain`])
//! ```
//!
//! The **stack** ([`stack`]) orders the tasks by priority and solves, every tick, the
//! hierarchy `J_1 v = e'*_1  >>  J_2 v = e'*_2  >> ...` in the null-space-basis form
//! ([`solver`]): each level is solved in the least-squares sense within the null space of
//! the levels above it, by a rank-revealing Householder QR of its small projected
//! Jacobian. Joint position and velocity limits are the top priority; tasks can be
//! inserted and removed at run time with the smooth transition of Mansard and Chaumette.
//!
//! ## Conventions
//! `v` is the model's velocity (free-flyer `[v_local; omega_local]`, then the joint rates;
//! `nv` = 36 for HRP-2); twists are `[linear; angular]`; SI units; world z up. The output
//! of a tick is the velocity to hold over the period: `q(t + dt) = integrate(q, v dt)`.
//!
//! ## Modules
//! - [`lie`]: SO(3)/SE(3) logarithms and their Jacobians;
//! - [`feature`]: frame pose, position, orientation, CoM, visual point, posture;
//! - [`task`]: gains, row selection, feed-forward;
//! - [`solver`]: the hierarchical solver (allocation-free);
//! - [`stack`]: tasks, limits, switching, the per-tick call;
//! - [`walking`]: the pattern generator's motion as tasks (feet, CoM, waist);
//! - [`perception`]: the ball for control: state history at capture time, Kalman filter,
//!   latency;
//! - [`grasp`]: the high-level controllers (gaze, neck limits, approach, closing, success
//!   check and retry) as a data-driven state machine over tasks.

//! ## Example
//! ```no_run
//! use sot::{Feature, Gain, Stack, StackParams, Task};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let path = std::path::Path::new("robots/hrp2/hrp2.urdf");
//! let (model, posture) = model::posture::load_robot(path)?;
//! let mut q = posture.ok_or("no posture")?.configuration(&model)?;
//! let mut data = model::Data::new(&model);
//! model::jacobian_center_of_mass(&model, &mut data, &q);
//! let sole = model::frame_placement(&model, &data, model.frame_id("l_sole").ok_or("frame")?);
//! let mut stack = Stack::new(&model, StackParams::default())?;
//! let foot = Task::new("left foot", Feature::frame_pose(&model, "l_sole", sole)?, Gain::Constant(200.0))?;
//! stack.add_task(foot, 0, true)?;
//! let target = data.com + nalgebra::Vector3::new(0.02, 0.0, 0.0);
//! let com = Task::with_rows("com", Feature::com(&model, target)?, Gain::Constant(10.0), &[0, 1])?;
//! let com_id = stack.add_task(com, 1, false)?;
//! stack.insert(com_id)?; // smooth insertion
//! let mut q_next = q.clone();
//! for _ in 0..200 {
//!     let v = stack.tick(&model, &q, 0.005)?;
//!     model.integrate(&q, v, 0.005, &mut q_next);
//!     std::mem::swap(&mut q, &mut q_next);
//! }
//! # Ok(()) }
//! ```
//!
//! The issue asked for a truncated SVD per level; the solver uses the rank-revealing
//! (column-pivoted) Householder QR of the small projected Jacobian instead, with the same
//! rank threshold and optional damping, since a 36 x 36 SVD alone costs ~900 us.

#![warn(missing_docs)]

pub mod error;
pub mod feature;
pub mod grasp;
pub mod lie;
pub mod perception;
pub mod solver;
pub mod stack;
pub mod task;
pub mod walking;

pub use error::SotError;
pub use feature::{Feature, FeatureKind};
pub use grasp::{GraspController, GraspInput, GraspParams, GraspPhase, GraspStatus};
pub use solver::{HierarchicalSolver, LevelReport, SolverParams};
pub use stack::{BlendProfile, Stack, StackParams, TaskId, TickReport};
pub use task::{Gain, Task};
pub use walking::{WalkingParams, WalkingStack};
