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
//! - [`walking`]: the pattern generator's motion as tasks (feet, CoM, waist).

#![warn(missing_docs)]

pub mod error;
pub mod feature;
pub mod lie;
pub mod solver;
pub mod stack;
pub mod task;
pub mod walking;

pub use error::SotError;
pub use feature::{Feature, FeatureKind};
pub use solver::{HierarchicalSolver, LevelReport, SolverParams};
pub use stack::{Stack, StackParams, TaskId, TickReport};
pub use task::{Gain, Task};
pub use walking::{WalkingParams, WalkingStack};
