//! # walkvision-slam: MonoSLAM fed by the pattern generator (paper sec. 6)
//!
//! Davison's MonoSLAM: an extended Kalman filter over the camera state and a sparse map of
//! point features (eq. 5), with
//!
//! - the **camera state** `x_v` (13): position `r^W`, orientation quaternion `q^{WR}`
//!   `(w, x, y, z)` of the optical frame (z forward, x right, y down) in the world (z up),
//!   linear velocity `v^W`, angular velocity `omega^R` (camera frame);
//! - the **smooth-motion model** of eq. 6 ([`motion::constant_velocity`]) with impulses
//!   `V = a dt`, `Omega = alpha dt` from the linear/angular acceleration standard deviations;
//! - the **pattern generator's motion as a control input** ([`motion::control`],
//!   [`MotionIncrement`]): the camera's planned translation and rotation over the frame in
//!   the start-of-frame camera frame, with its own covariance; constant velocity when none
//!   is given. The metric scale comes from it: the filter starts at the origin with no
//!   landmark, and features are initialised only while the camera moves. Anchored to the
//!   plan ([`PlanAnchor`], [`motion::anchored`]), the true camera's deviation from the
//!   planned position is a bounded Gauss-Markov process (the stabilizer keeps the robot on
//!   the plan) instead of the increments' random walk;
//! - an optional **gyro** measurement of `omega^R`;
//! - **inverse-depth features** (Civera, Davison, Montiel 2008) initialised undelayed from
//!   one observation, converted to XYZ when their linearity index drops below 0.1
//!   ([`feature`]);
//! - **Shi-Tomasi** detection in grid cells where no feature is predicted, 11x11 patches, and
//!   **active search**: ZNCC matching inside the 3-sigma innovation ellipse of the most
//!   informative predicted features (largest `det S`), then one batch EKF update
//!   `P -= (P H^T) S^-1 (H P)` with `P H^T` built from the sparse rows of `H` and the dense
//!   rank-`2m` downdate written as contiguous column updates of the lower triangle;
//! - map management (features matched in fewer than half of their attempts deleted after
//!   10 attempts), quaternion normalisation with its covariance Jacobian, symmetric
//!   covariance.
//!
//! All buffers (state, covariance, patches, update workspace) are sized in [`Slam::new`] for
//! `max_features` features; [`Slam::step`] works inside them.
//!
//! [`eval`] aligns an estimated trajectory onto the ground truth (SE(3) or Sim(3)) and
//! gives the absolute trajectory error.
//!
//! Units: metres, radians, seconds, pixels.

#![warn(missing_docs)]

mod dense;
pub mod error;
pub mod eval;
pub mod feature;
pub mod filter;
pub mod motion;
pub mod quat;
pub mod vision;

pub use error::SlamError;
pub use filter::{FrameReport, Landmark, Observation, Slam, SlamParams, level_camera_orientation};
pub use motion::{MotionIncrement, PlanAnchor};
