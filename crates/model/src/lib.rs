//! # walkvision-model: rigid-body model of a humanoid
//!
//! A Pinocchio-style split between an immutable [`Model`] (kinematic tree, inertias, limits,
//! frames, geometry; loaded from URDF) and a mutable [`Data`] workspace sized once from the
//! model. Algorithms are free functions over `(&Model, &mut Data, q, v, a)` and never
//! allocate after [`Data::new`].
//!
//! ## Conventions
//! - Spatial vectors are `[linear; angular]`; a body's velocity `v_i` is expressed in its own
//!   joint frame at the frame origin (Featherstone's body coordinates).
//! - `q = [x y z qw qx qy qz, joints]` for a floating base; `v = [v_local, omega_local,
//!   joint rates]`. Quaternions are (w, x, y, z).
//! - Gravity `model.gravity = (0, 0, -9.81)` m/s^2 by default.
//!
//! ## Equations
//! - RNEA (Featherstone 2008, table 5.1): `v_i = iXp v_p + S_i qd_i`,
//!   `a_i = iXp a_p + S_i qdd_i + v_i x S_i qd_i`, `f_i = I_i a_i + v_i x* I_i v_i - f_ext_i`,
//!   `tau_i = S_i^T f_i`, `f_p += pXi* f_i`; gravity enters as `a_0 = -g`.
//! - CRBA (world frame): composite inertias `oYc_i` of every subtree about the world origin
//!   (mass, first moment, rotational inertia: they add without parallel-axis terms),
//!   world motion subspaces `S_j`, `M_ji = S_j^T oYc_i S_i` for `j` supporting `i`, plus
//!   the armature on the diagonal.
//! - ABA: articulated-body inertias `IA_i`, three passes, `O(n)`; `IA_i` is moved to the
//!   parent by 3x3 blocks (rotate, then shift by the translation's skew matrix).
//! - Frame Jacobian from `q` ([`compute_frame_jacobian`]): placements of the frame's
//!   supporting chain only.
//! - Multi-body ZMP on the plane `z = z0`, from the wrench `(f, n)` the environment must
//!   apply at the world origin for the motion (the root reaction of RNEA, gravity
//!   included): `p_x = (z0 f_x - n_y) / f_z`, `p_y = (n_x + z0 f_y) / f_z`; see
//!   [`multibody_zmp`].

#![warn(missing_docs)]

pub mod algorithms;
pub mod data;
pub mod error;
mod model;
pub mod spatial;

pub use algorithms::*;
pub use data::Data;
pub use error::ModelError;
pub use model::{
    Frame, FrameIndex, FrameKind, GeometryObject, GeometryRole, JointIndex, JointKind, Model,
    Shape, free_flyer_placement, se3_exp, se3_log,
};
pub use spatial::{Force, Inertia, Motion, Se3};
pub mod ik;
pub mod posture;
pub mod urdf;
pub use urdf::{LoadOptions, LoadWarning, RootJoint};
