//! Leg inverse kinematics: the foot pose relative to the waist to the leg's joint angles.
//!
//! [`LegIk::new`] walks the kinematic chain from a leg's first joint (the hip yaw,
//! e.g. `"RLEG_JOINT0"`) down to its foot frame (e.g. `"r_sole"`), extracts the geometry
//! from the [`Model`] once, and picks a method ([`LegIkMethod`]):
//!
//! - **Analytical** (Kajita et al., *Introduction to Humanoid Robotics*, sec. 2.5,
//!   generalised) for a leg of the HRP-2 kind, and
//! - **damped least squares** (Levenberg–Marquardt) for any other chain of one to
//!   [`MAX_LEG_DOF`] revolute joints.
//!
//! [`LegIk::solve`] then takes `&self`, never allocates on success, and returns the joint
//! angles or a [`ModelError::Unreachable`] / [`ModelError::JointLimit`] naming the leg or
//! the joint.
//!
//! # Leg frame and geometry
//!
//! Everything is expressed in the *leg frame* `H`: the frame of the first joint at
//! `q = 0`, rotated so that its `z` axis is the hip-yaw axis and its `x` axis the hip-roll
//! axis. Joint `k` is described as in the product-of-exponentials formula: its unit axis
//! `w_k` and a point `o_k` on the axis, both in `H` at `q = 0`, so that the foot pose is
//! `H_T_foot(q) = exp(xi_0 q_0) ... exp(xi_5 q_5) H_T_foot(0)`. Fixed rotations of the
//! intermediate joint frames are therefore irrelevant; only the axes at `q = 0` matter.
//!
//! # The HRP-2 kind
//!
//! A six-joint leg is solved in closed form when, in `H` at `q = 0` (tolerance
//! [`STRUCTURE_TOLERANCE`]):
//! - the axes are `z, x, ±y, ±y, ±y, ±x` (hip yaw, hip roll, hip pitch, knee, ankle pitch,
//!   ankle roll; a negative axis only flips the sign of that joint);
//! - the hip roll and hip pitch axes intersect, at the *hip centre* `h0`;
//! - the ankle pitch and ankle roll axes intersect, at the *ankle centre*;
//! - the hip centre and the ankle centre have the same `y` (no lateral offset along the
//!   pitch axes between them, i.e. the knee and the links lie in the leg's sagittal plane).
//!
//! Tolerated, and handled exactly:
//! - **any offset of the hip centre from the hip-yaw axis**, `h0 = (hx, hy, hz)`, which the
//!   hip yaw rotates: HRP-2's lateral `(0, ∓0.035, 0)`, a forward offset, or one along the
//!   yaw axis;
//! - thigh and shank vectors anywhere in the sagittal `x-z` plane (e.g. a knee ahead of the
//!   hip-ankle line), of different lengths;
//! - any rigid ankle-centre-to-foot-frame transform (HRP-2's sole centre is 0.0153 m ahead,
//!   0.010 m outboard and 0.105 m below the ankle);
//! - any fixed rotation of the intermediate joint frames, and any orientation of the hip
//!   joint frame in the waist, as long as the axes satisfy the list above.
//!
//! Not tolerated (the damped least-squares fallback is used instead): non-intersecting
//! hip roll/pitch or ankle pitch/roll axes, non-orthogonal axes, a lateral offset between
//! hip and ankle centres, or a leg with other than six joints.
//!
//! # Closed form
//!
//! With `T_a = (R_a, p_a)` the target placement of the ankle centre (leg-frame orientation
//! at `q = 0`) in `H`, the chain reads
//! `R_a = Rz(q0) Rx(q1) Ry(q2 + q3 + q4) Rx(q5)` and
//! `p_a = Rz(q0) (h0 + Rx(q1) Ry(q2) (t + Ry(q3) s))` with `t`, `s` the thigh and shank
//! vectors. The pitch axis `y_L = Rz(q0) Rx(q1) e_y` is orthogonal to the hip roll axis
//! `Rz(q0) e_x`, to the ankle roll axis `u = R_a e_x` and to `p_a - Rz(q0) h0`; hence
//! `(Rz(q0) h0 - p_a) · (u × Rz(q0) e_x) = 0`, which is
//! `A cos q0 + B sin q0 + C = 0` with `w = p_a × u`, `A = -hz u_y - w_x`,
//! `B = hz u_x - w_y`, `C = hy u_z`: two roots for the hip yaw (for `h0 = 0` this is
//! Kajita's yaw). For each root, `r = Rz(-q0) p_a - h0` gives the hip roll
//! `q1 = atan2(r_y, -r_z)` (or the flipped branch), the knee from the law of cosines
//! `|t|² + |s|² + 2 |t||s| cos(q3 - φ) = |r|²`, the hip pitch from the angle of `r` in the
//! sagittal plane, and `Ry(q2 + q3 + q4) Rx(q5) = (Rz(q0) Rx(q1))ᵀ R_a` gives the ankle
//! pitch and roll. Of the (up to eight) branches, the first one within the joint limits
//! is returned, trying at each joint the candidate nearest the middle of its range first.
//!
//! Knee near stretch: the knee cosine is clamped to `[-1, 1]` when the hip-ankle distance
//! exceeds the reach by at most [`REACH_TOLERANCE`] (the pose error is then at most that);
//! beyond it the target is [`ModelError::Unreachable`], with shortfall
//! `|hip - ankle| - (|t| + |s|)` (or `||t| - |s|| - |hip - ankle|` when too close).

// Index loops over the parallel fixed-size per-joint arrays read better than zips here.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DVector, Matrix3, Matrix6, Rotation3, Vector3, Vector6};

use crate::error::ModelError;
use crate::model::{JointIndex, JointKind, Model};
use crate::spatial::{Se3, skew};

/// Largest number of joints in a leg chain.
pub const MAX_LEG_DOF: usize = 6;

/// How far (m) beyond full stretch (or inside full fold) a target may lie and still be
/// solved, with the knee clamped straight; the pose error is then at most this distance.
pub const REACH_TOLERANCE: f64 = 1e-6;

/// Tolerance on axis directions (unit vectors) and on offsets (m) when deciding whether a
/// leg is of the HRP-2 kind.
pub const STRUCTURE_TOLERANCE: f64 = 1e-9;

/// Slack (rad) on the joint limits: a solution this close outside a limit is clamped onto
/// it instead of being rejected.
pub const LIMIT_TOLERANCE: f64 = 1e-10;

/// The damped least-squares solution is accepted when the norm of the 6-D pose residual
/// `[position error (m); rotation error (rad)]` is below this.
pub const DLS_TOLERANCE: f64 = 1e-9;

/// Iteration cap of the damped least-squares solver.
const DLS_MAX_ITERATIONS: usize = 400;

/// How [`LegIk`] solves a leg.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum LegIkMethod {
    /// Closed form for a six-joint leg of the HRP-2 kind (see the module doc): exact, about
    /// a microsecond, independent of the initial guess.
    Analytical,
    /// Levenberg–Marquardt on the 6-D pose error `[position (m); rotation vector (rad)]`
    /// with the chain's own Jacobian (fixed-size 6x6 normal equations, Cholesky), each
    /// step projected onto the joint limits. Warm-started from the joint values passed in,
    /// retried from the middle of the joint ranges; when only an unconstrained run
    /// converges, the result is a [`ModelError::JointLimit`]. For any chain of one to
    /// [`MAX_LEG_DOF`] revolute joints; converges to the exact pose for reachable targets
    /// (including a five-joint leg's reachable poses, in the least-squares sense), and its
    /// answer depends on the initial guess when several solutions exist.
    DampedLeastSquares,
}

/// One revolute joint in the leg frame at `q = 0`.
#[derive(Clone, Copy, Debug)]
struct Axis {
    /// Unit axis.
    w: Vector3<f64>,
    /// A point on the axis.
    o: Vector3<f64>,
}

/// The geometry of a leg of the HRP-2 kind, in the leg frame.
#[derive(Clone, Copy, Debug)]
struct Closed {
    /// `q_k = sign[k] * theta_k` where `theta_k` is the rotation about the canonical axis.
    sign: [f64; 6],
    /// Hip centre (hip roll/pitch intersection) at `q = 0`.
    hip: Vector3<f64>,
    /// Hip centre to knee axis, `(x, z)`.
    thigh: [f64; 2],
    /// Knee axis to ankle centre, `(x, z)`.
    shank: [f64; 2],
    l_thigh: f64,
    l_shank: f64,
    /// Angle of the knee at which the leg is fully stretched.
    phi: f64,
    /// Placement of the ankle centre frame (leg-frame orientation at `q = 0`) in the foot
    /// frame.
    foot_ankle: Se3,
}

/// Why a branch of the solution failed (kept allocation-free until reported).
#[derive(Clone, Copy, Debug)]
enum Failure {
    Limit {
        k: usize,
        value: f64,
    },
    Reach {
        reason: &'static str,
        shortfall: f64,
    },
}

/// Inverse kinematics of one leg, from the waist placement and the foot placement to the
/// leg's joint angles. Built once from a [`Model`]; [`LegIk::solve`] takes `&self` and does
/// not allocate unless it returns an error.
#[derive(Clone, Debug)]
pub struct LegIk {
    leg: String,
    dof: usize,
    names: Vec<String>,
    joints: [JointIndex; MAX_LEG_DOF],
    idx_q: [usize; MAX_LEG_DOF],
    lower: [f64; MAX_LEG_DOF],
    upper: [f64; MAX_LEG_DOF],
    waist_joint: JointIndex,
    /// Placement of the leg frame `H` in the waist body frame.
    leg_in_waist: Se3,
    /// Joint axes in `H` at `q = 0`.
    axes: [Axis; MAX_LEG_DOF],
    /// Foot frame in `H` at `q = 0`.
    home: Se3,
    closed: Option<Closed>,
}

fn invalid(element: String, message: impl Into<String>) -> ModelError {
    ModelError::Invalid {
        element,
        message: message.into(),
    }
}

#[inline]
fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

#[inline]
fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Rotation of angle `a` about the unit axis `w` (Rodrigues).
#[inline]
fn rot_axis(w: &Vector3<f64>, a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    let k = skew(w);
    Matrix3::identity() + k * s + k * k * (1.0 - c)
}

/// Wrap an angle into `(-pi, pi]`.
#[inline]
fn wrap(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r > std::f64::consts::PI {
        r -= two_pi;
    } else if r <= -std::f64::consts::PI {
        r += two_pi;
    }
    r
}

/// Rotation error `log(R_target R^T)` as a rotation vector in the frame of both.
#[inline]
fn rotation_error(target: &Matrix3<f64>, current: &Matrix3<f64>) -> Vector3<f64> {
    log3(&(target * current.transpose()))
}

/// The rotation vector of `r`, accurate to round-off for small angles (where an `acos` of
/// the trace loses half the digits).
#[inline]
fn log3(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
    let s = v.norm();
    let c = 0.5 * (r.trace() - 1.0);
    if c < 0.0 && s < 1e-6 {
        // Near a half turn: the antisymmetric part vanishes.
        return Rotation3::from_matrix_unchecked(*r).scaled_axis();
    }
    if s < 1e-300 {
        return Vector3::zeros();
    }
    v * (s.atan2(c) / s)
}

impl LegIk {
    /// Build the IK of the leg that starts at joint `hip_joint` (the hip yaw, e.g.
    /// `"RLEG_JOINT0"`) and ends at frame `foot_frame` (e.g. `"r_sole"`).
    ///
    /// The *waist* is the body of the hip joint's parent joint (the root link for HRP-2);
    /// [`LegIk::solve`] takes its world placement.
    ///
    /// # Errors
    /// [`ModelError::UnknownName`] for an unknown joint or frame; [`ModelError::Invalid`]
    /// when the frame is not below the joint, when the chain has more than
    /// [`MAX_LEG_DOF`] joints, or when one of them is not revolute.
    pub fn new(model: &Model, hip_joint: &str, foot_frame: &str) -> Result<LegIk, ModelError> {
        let hip = model
            .joint_id(hip_joint)
            .ok_or_else(|| ModelError::UnknownName {
                what: "joint",
                name: hip_joint.to_string(),
            })?;
        let fid = model
            .frame_id(foot_frame)
            .ok_or_else(|| ModelError::UnknownName {
                what: "frame",
                name: foot_frame.to_string(),
            })?;
        let frame = &model.frames[fid];
        // Walk up from the foot to the hip.
        let mut chain_rev: Vec<JointIndex> = Vec::new();
        let mut j = frame.parent_joint;
        loop {
            chain_rev.push(j);
            if j == hip {
                break;
            }
            if j == 0 || chain_rev.len() > MAX_LEG_DOF {
                return Err(invalid(
                    format!("frame '{foot_frame}'"),
                    format!(
                        "is not at most {MAX_LEG_DOF} joints below joint '{hip_joint}' (leg IK)"
                    ),
                ));
            }
            j = model.parents[j];
        }
        chain_rev.reverse();
        let chain = chain_rev;
        let dof = chain.len();

        let mut joints = [0; MAX_LEG_DOF];
        let mut idx_q = [0; MAX_LEG_DOF];
        let mut lower = [f64::NEG_INFINITY; MAX_LEG_DOF];
        let mut upper = [f64::INFINITY; MAX_LEG_DOF];
        let mut local_axes = [Vector3::zeros(); MAX_LEG_DOF];
        let mut names = Vec::with_capacity(dof);
        for (k, &jk) in chain.iter().enumerate() {
            let axis = match model.kinds[jk] {
                JointKind::Revolute { axis } => axis.normalize(),
                _ => {
                    return Err(invalid(
                        format!("joint '{}'", model.names[jk]),
                        "leg IK supports revolute joints only",
                    ));
                }
            };
            joints[k] = jk;
            idx_q[k] = model.idx_q[jk];
            lower[k] = model.lower_position_limit[idx_q[k]];
            upper[k] = model.upper_position_limit[idx_q[k]];
            local_axes[k] = axis;
            names.push(model.names[jk].clone());
        }

        // Joint frames in the first joint's frame J0 at q = 0.
        let mut f = [Se3::identity(); MAX_LEG_DOF];
        for k in 1..dof {
            f[k] = f[k - 1].mul(&model.placements[chain[k]]);
        }
        let home_j0 = f[dof - 1].mul(&frame.placement);
        // Leg frame H: z = hip-yaw axis, x = the second axis when orthogonal to it.
        let w0 = local_axes[0];
        let mut rc = Matrix3::identity();
        if dof >= 2 {
            let w1 = f[1].rot * local_axes[1];
            if w0.dot(&w1).abs() < STRUCTURE_TOLERANCE {
                let y = w0.cross(&w1);
                rc = Matrix3::from_columns(&[w1, y, w0]);
            }
        }
        let to_h = Se3::new(rc, Vector3::zeros()).inverse();
        let mut axes = [Axis {
            w: Vector3::zeros(),
            o: Vector3::zeros(),
        }; MAX_LEG_DOF];
        for k in 0..dof {
            let fk = to_h.mul(&f[k]);
            axes[k] = Axis {
                w: fk.rot * local_axes[k],
                o: fk.trans,
            };
        }
        let home = to_h.mul(&home_j0);
        let leg_in_waist = model.placements[hip].mul(&Se3::new(rc, Vector3::zeros()));

        let mut ik = LegIk {
            leg: foot_frame.to_string(),
            dof,
            names,
            joints,
            idx_q,
            lower,
            upper,
            waist_joint: model.parents[hip],
            leg_in_waist,
            axes,
            home,
            closed: None,
        };
        ik.closed = ik.detect_closed_form();
        Ok(ik)
    }

    /// Decide whether the leg is of the HRP-2 kind and extract its closed-form geometry.
    fn detect_closed_form(&self) -> Option<Closed> {
        if self.dof != 6 {
            return None;
        }
        let tol = STRUCTURE_TOLERANCE;
        let (ex, ey, ez) = (Vector3::x(), Vector3::y(), Vector3::z());
        let expected = [ez, ex, ey, ey, ey, ex];
        let mut sign = [1.0; 6];
        for k in 0..6 {
            let d = self.axes[k].w.dot(&expected[k]);
            let s = if d >= 0.0 { 1.0 } else { -1.0 };
            if (self.axes[k].w - expected[k] * s).norm() > tol {
                return None;
            }
            sign[k] = s;
        }
        // The yaw axis passes through the origin of H by construction.
        let o = |k: usize| self.axes[k].o;
        // Hip roll (x through o1) and hip pitch (y through o2) intersect.
        if (o(2).z - o(1).z).abs() > tol {
            return None;
        }
        let hip = Vector3::new(o(2).x, o(1).y, o(1).z);
        // Ankle pitch (y through o4) and ankle roll (x through o5) intersect.
        if (o(5).z - o(4).z).abs() > tol {
            return None;
        }
        let ankle = Vector3::new(o(4).x, o(5).y, o(4).z);
        // No lateral offset between hip and ankle centres.
        if (ankle.y - hip.y).abs() > tol {
            return None;
        }
        let knee = o(3);
        let thigh = [knee.x - hip.x, knee.z - hip.z];
        let shank = [ankle.x - knee.x, ankle.z - knee.z];
        let l_thigh = thigh[0].hypot(thigh[1]);
        let l_shank = shank[0].hypot(shank[1]);
        if l_thigh < tol || l_shank < tol {
            return None;
        }
        let phi = (thigh[0] * shank[1] - thigh[1] * shank[0])
            .atan2(thigh[0] * shank[0] + thigh[1] * shank[1]);
        let foot_ankle = self
            .home
            .inverse()
            .mul(&Se3::new(Matrix3::identity(), ankle));
        Some(Closed {
            sign,
            hip,
            thigh,
            shank,
            l_thigh,
            l_shank,
            phi,
            foot_ankle,
        })
    }

    /// Number of joints of the leg.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The method [`LegIk::solve`] uses for this leg.
    pub fn method(&self) -> LegIkMethod {
        if self.closed.is_some() {
            LegIkMethod::Analytical
        } else {
            LegIkMethod::DampedLeastSquares
        }
    }

    /// The foot frame's name (used as the leg's name in errors).
    pub fn foot_frame(&self) -> &str {
        &self.leg
    }

    /// The leg's joint names, hip first.
    pub fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// The leg's joint indices in the model, hip first.
    pub fn joint_ids(&self) -> &[JointIndex] {
        &self.joints[..self.dof]
    }

    /// The joint whose body is the waist (the parent of the hip joint).
    pub fn waist_joint(&self) -> JointIndex {
        self.waist_joint
    }

    /// Lower and upper position limits of the leg's joints, hip first.
    pub fn limits(&self) -> (&[f64], &[f64]) {
        (&self.lower[..self.dof], &self.upper[..self.dof])
    }

    /// Hip-to-ankle reach `(|thigh| + |shank|)` of a leg of the HRP-2 kind (m), `None` for
    /// other legs.
    pub fn max_reach(&self) -> Option<f64> {
        self.closed.map(|c| c.l_thigh + c.l_shank)
    }

    /// Write the leg's joint values into a full configuration vector (at `model.idx_q`).
    ///
    /// # Panics
    /// If `q_leg` is shorter than [`LegIk::dof`] or `q_full` too short for the model.
    pub fn write_into(&self, q_leg: &[f64], q_full: &mut DVector<f64>) {
        for k in 0..self.dof {
            q_full[self.idx_q[k]] = q_leg[k];
        }
    }

    /// Read the leg's joint values from a full configuration vector.
    ///
    /// # Panics
    /// If `q_leg` is shorter than [`LegIk::dof`] or `q_full` too short for the model.
    pub fn read_from(&self, q_full: &DVector<f64>, q_leg: &mut [f64]) {
        for k in 0..self.dof {
            q_leg[k] = q_full[self.idx_q[k]];
        }
    }

    /// Placement of the foot frame in the waist body frame for the leg's joint values
    /// (forward kinematics of the chain alone).
    ///
    /// # Panics
    /// If `q_leg` is shorter than [`LegIk::dof`].
    pub fn foot_in_waist(&self, q_leg: &[f64]) -> Se3 {
        self.leg_in_waist.mul(&self.fk_leg(q_leg))
    }

    /// Foot frame in the leg frame `H`.
    fn fk_leg(&self, q: &[f64]) -> Se3 {
        let mut g = Se3::identity();
        for k in 0..self.dof {
            let ax = &self.axes[k];
            let r = rot_axis(&ax.w, q[k]);
            g = g.mul(&Se3::new(r, ax.o - r * ax.o));
        }
        g.mul(&self.home)
    }

    /// Solve the leg's joint angles that put the foot frame at `foot_world` when the waist
    /// (body of [`LegIk::waist_joint`]) is at `waist_world`, both world placements.
    ///
    /// `q_leg` (length [`LegIk::dof`], hip first) receives the solution. With
    /// [`LegIkMethod::DampedLeastSquares`] its incoming values are the initial guess (when
    /// finite, else the middle of the joint ranges); the analytical method ignores them.
    /// On error `q_leg` is left unchanged.
    ///
    /// The reach is checked before the limits: a target both too far and outside the
    /// limits is reported as unreachable. Does not allocate unless it returns an error.
    ///
    /// # Errors
    /// - [`ModelError::Dimension`] if `q_leg.len() != self.dof()`;
    /// - [`ModelError::Unreachable`] (leg named by its foot frame) when the foot is too far
    ///   from the hip (shortfall `|hip - ankle| - (|thigh| + |shank|)` in m), too close, in
    ///   an orientation the leg cannot take, or, for the least-squares method, when the
    ///   residual stays above [`DLS_TOLERANCE`] (shortfall = the residual norm);
    /// - [`ModelError::JointLimit`] naming the first joint whose required value is outside
    ///   its limits (on the preferred branch when no branch fits).
    pub fn solve(
        &self,
        waist_world: &Se3,
        foot_world: &Se3,
        q_leg: &mut [f64],
    ) -> Result<(), ModelError> {
        self.solve_in_waist(&waist_world.inverse().mul(foot_world), q_leg)
    }

    /// [`LegIk::solve`] with the foot placement given in the waist body frame.
    ///
    /// # Errors
    /// As [`LegIk::solve`].
    pub fn solve_in_waist(&self, foot_in_waist: &Se3, q_leg: &mut [f64]) -> Result<(), ModelError> {
        if q_leg.len() != self.dof {
            return Err(ModelError::Dimension {
                what: "leg joint vector",
                expected: self.dof,
                got: q_leg.len(),
            });
        }
        let target = self.leg_in_waist.inverse().mul(foot_in_waist);
        let r = match &self.closed {
            Some(c) => self.solve_closed(c, &target, q_leg),
            None => self.solve_dls(&target, q_leg),
        };
        r.map_err(|f| self.report(f))
    }

    fn report(&self, f: Failure) -> ModelError {
        match f {
            Failure::Limit { k, value } => ModelError::JointLimit {
                joint: self.names[k].clone(),
                value,
                lower: self.lower[k],
                upper: self.upper[k],
            },
            Failure::Reach { reason, shortfall } => ModelError::Unreachable {
                leg: self.leg.clone(),
                reason: reason.to_string(),
                shortfall,
            },
        }
    }

    /// The joint value `q = sign * theta` brought into the limits of joint `k` (modulo 2 pi
    /// and within [`LIMIT_TOLERANCE`]), or the failure.
    #[inline]
    fn fit(&self, k: usize, q: f64) -> Result<f64, Failure> {
        let (lo, hi) = (self.lower[k], self.upper[k]);
        let mut v = wrap(q);
        if v < lo - LIMIT_TOLERANCE && v + std::f64::consts::TAU <= hi + LIMIT_TOLERANCE {
            v += std::f64::consts::TAU;
        } else if v > hi + LIMIT_TOLERANCE && v - std::f64::consts::TAU >= lo - LIMIT_TOLERANCE {
            v -= std::f64::consts::TAU;
        }
        if v >= lo - LIMIT_TOLERANCE && v <= hi + LIMIT_TOLERANCE {
            Ok(v.clamp(lo, hi))
        } else {
            Err(Failure::Limit { k, value: v })
        }
    }

    /// Order two candidate values of joint `k`: the one nearest the middle of its range
    /// (or nearest zero for an unbounded joint) first.
    #[inline]
    fn order(&self, k: usize, sign: f64, a: f64, b: f64) -> [f64; 2] {
        let (lo, hi) = (self.lower[k], self.upper[k]);
        let mid = if lo.is_finite() && hi.is_finite() {
            0.5 * (lo + hi)
        } else {
            0.0
        };
        let da = wrap(sign * a - mid).abs();
        let db = wrap(sign * b - mid).abs();
        if da <= db { [a, b] } else { [b, a] }
    }

    /// Enumerate the closed-form branches for `target` (foot in `H`), preferred first,
    /// calling `visit` on each complete one (within the limits when `respect_limits`);
    /// `visit` returns `true` to stop. `Ok` when at least one branch was visited, else the
    /// failure of the preferred branch.
    fn closed_branches<F: FnMut(&[f64; 6]) -> bool>(
        &self,
        c: &Closed,
        target: &Se3,
        respect_limits: bool,
        mut visit: F,
    ) -> Result<(), Failure> {
        let ta = target.mul(&c.foot_ankle);
        let ra = ta.rot;
        let pa = ta.trans;
        let u = Vector3::new(ra[(0, 0)], ra[(1, 0)], ra[(2, 0)]);
        let w = pa.cross(&u);
        let h0 = c.hip;
        let a = -h0.z * u.y - w.x;
        let b = h0.z * u.x - w.y;
        let cc = h0.y * u.z;
        let rho = a.hypot(b);
        if rho < 1e-12 {
            return Err(Failure::Reach {
                reason: "singular pose: the hip yaw is undetermined",
                shortfall: 0.0,
            });
        }
        if cc.abs() > rho {
            return Err(Failure::Reach {
                reason: "foot orientation not reachable with this hip offset",
                shortfall: cc.abs() - rho,
            });
        }
        let beta = b.atan2(a);
        let delta = (-cc / rho).clamp(-1.0, 1.0).acos();
        let s = &c.sign;
        let mut first: Option<Failure> = None;
        let mut visited = false;
        let fit = |k: usize, v: f64| -> Result<f64, Failure> {
            if respect_limits {
                self.fit(k, v)
            } else {
                Ok(wrap(v))
            }
        };
        let mut note = |f: Failure| {
            if first.is_none() {
                first = Some(f);
            }
        };
        let mut q = [0.0; 6];
        let th0s = self.order(0, s[0], beta + delta, beta - delta);
        let n0 = if delta == 0.0 { 1 } else { 2 };
        let (lt, ls) = (c.l_thigh, c.l_shank);
        for &th0 in th0s.iter().take(n0) {
            q[0] = s[0] * th0;
            let rz = rot_z(th0);
            let r = rz.transpose() * pa - h0;
            let ryz = r.y.hypot(r.z);
            // Reach first: it does not depend on the hip-roll branch.
            let l2 = r.x * r.x + ryz * ryz;
            let l = l2.sqrt();
            let mut kappa = (l2 - lt * lt - ls * ls) / (2.0 * lt * ls);
            if kappa > 1.0 {
                let short = l - (lt + ls);
                if short > REACH_TOLERANCE {
                    let f = Failure::Reach {
                        reason: "foot too far from the hip",
                        shortfall: short,
                    };
                    note(f);
                    continue;
                }
                kappa = 1.0;
            } else if kappa < -1.0 {
                let short = (lt - ls).abs() - l;
                if short > REACH_TOLERANCE {
                    let f = Failure::Reach {
                        reason: "foot too close to the hip",
                        shortfall: short,
                    };
                    note(f);
                    continue;
                }
                kappa = -1.0;
            }
            let bend = kappa.acos();
            let q0 = match fit(0, q[0]) {
                Ok(v) => v,
                Err(f) => {
                    note(f);
                    continue;
                }
            };
            q[0] = q0;
            // The two hip-roll branches: thigh plane "down" (d_z < 0) or flipped.
            let down = r.y.atan2(-r.z);
            let th1s = self.order(1, s[1], down, down + std::f64::consts::PI);
            for &th1 in &th1s {
                q[1] = s[1] * th1;
                let q1 = match fit(1, q[1]) {
                    Ok(v) => v,
                    Err(f) => {
                        note(f);
                        continue;
                    }
                };
                q[1] = q1;
                let th1 = s[1] * q1;
                // Hip-to-ankle vector in the sagittal plane: (d_x, d_z).
                let dz = if wrap(th1 - down).abs() < 1.0 {
                    -ryz
                } else {
                    ryz
                };
                let dx = r.x;
                let n3 = if bend == 0.0 { 1 } else { 2 };
                let th3s = self.order(3, s[3], c.phi + bend, c.phi - bend);
                let r01 = rz * rot_x(th1);
                let m = r01.transpose() * ra;
                let theta_sum = (-m[(2, 0)]).atan2(m[(0, 0)]);
                let th5 = (-m[(1, 2)]).atan2(m[(1, 1)]);
                for &th3 in th3s.iter().take(n3) {
                    q[3] = s[3] * th3;
                    let q3 = match fit(3, q[3]) {
                        Ok(v) => v,
                        Err(f) => {
                            note(f);
                            continue;
                        }
                    };
                    q[3] = q3;
                    let th3 = s[3] * q3;
                    let (s3, c3) = th3.sin_cos();
                    let ex = c.thigh[0] + c.shank[0] * c3 + c.shank[1] * s3;
                    let ez = c.thigh[1] - c.shank[0] * s3 + c.shank[1] * c3;
                    let th2 = dx.atan2(dz) - ex.atan2(ez);
                    let th4 = theta_sum - th2 - th3;
                    q[2] = s[2] * th2;
                    q[4] = s[4] * th4;
                    q[5] = s[5] * th5;
                    let mut ok = true;
                    for k in [2, 4, 5] {
                        match fit(k, q[k]) {
                            Ok(v) => q[k] = v,
                            Err(f) => {
                                note(f);
                                ok = false;
                                break;
                            }
                        }
                    }
                    if ok {
                        visited = true;
                        if visit(&q) {
                            return Ok(());
                        }
                    }
                }
            }
        }
        if visited {
            return Ok(());
        }
        Err(first.unwrap_or(Failure::Reach {
            reason: "no solution branch",
            shortfall: 0.0,
        }))
    }

    fn solve_closed(&self, c: &Closed, target: &Se3, q_out: &mut [f64]) -> Result<(), Failure> {
        self.closed_branches(c, target, true, |q| {
            q_out.copy_from_slice(q);
            true
        })
    }

    /// All closed-form solutions (at most 8: two hip-yaw roots, two hip-roll branches, two
    /// knee branches) for a leg of the HRP-2 kind, in the order of preference of
    /// [`LegIk::solve`] (whose answer is the first one when `within_limits`). With
    /// `within_limits == false` the joint limits are ignored (angles wrapped into
    /// `(-pi, pi]`). Returns the number written into `out`; 0 for an unreachable target or a
    /// leg solved by least squares.
    pub fn solutions(
        &self,
        waist_world: &Se3,
        foot_world: &Se3,
        within_limits: bool,
        out: &mut [[f64; 6]; 8],
    ) -> usize {
        let Some(c) = &self.closed else {
            return 0;
        };
        let target = self
            .leg_in_waist
            .inverse()
            .mul(&waist_world.inverse().mul(foot_world));
        let mut n = 0;
        let _ = self.closed_branches(c, &target, within_limits, |q| {
            out[n] = *q;
            n += 1;
            n == out.len()
        });
        n
    }

    /// Pose residual `[p_target - p; log(R_target R^T)]` in `H`, and the current joint axes
    /// and points (for the Jacobian).
    fn residual(
        &self,
        q: &[f64; MAX_LEG_DOF],
        target: &Se3,
        axes_now: &mut [Axis; MAX_LEG_DOF],
    ) -> (Vector6<f64>, Vector3<f64>) {
        let mut g = Se3::identity();
        for k in 0..self.dof {
            let ax = &self.axes[k];
            axes_now[k] = Axis {
                w: g.rot * ax.w,
                o: g.act_point(&ax.o),
            };
            let r = rot_axis(&ax.w, q[k]);
            g = g.mul(&Se3::new(r, ax.o - r * ax.o));
        }
        let foot = g.mul(&self.home);
        let dp = target.trans - foot.trans;
        let dr = rotation_error(&target.rot, &foot.rot);
        (Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z), foot.trans)
    }

    /// Levenberg–Marquardt from `x` (projected onto the joint limits when `project`);
    /// returns the residual norm reached.
    fn lm(&self, target: &Se3, x: &mut [f64; MAX_LEG_DOF], project: bool) -> f64 {
        let n = self.dof;
        if project {
            for k in 0..n {
                x[k] = x[k].clamp(self.lower[k], self.upper[k]);
            }
        }
        let mut axes_now = self.axes;
        let (mut e, mut p) = self.residual(x, target, &mut axes_now);
        let mut en = e.norm();
        let mut lambda = 1e-3;
        for _ in 0..DLS_MAX_ITERATIONS {
            if en < 1e-14 {
                break;
            }
            let mut jac = Matrix6::<f64>::zeros();
            for k in 0..n {
                let ax = &axes_now[k];
                let lin = ax.w.cross(&(p - ax.o));
                jac.fixed_view_mut::<3, 1>(0, k).copy_from(&lin);
                jac.fixed_view_mut::<3, 1>(3, k).copy_from(&ax.w);
            }
            // Active set: a joint at a limit whose descent direction points outwards is
            // held there for this step (its column removed from the normal equations).
            let g_full = jac.transpose() * e;
            if project {
                for k in 0..n {
                    let out_low = x[k] <= self.lower[k] && g_full[k] < 0.0;
                    let out_high = x[k] >= self.upper[k] && g_full[k] > 0.0;
                    if out_low || out_high {
                        jac.fixed_view_mut::<6, 1>(0, k).fill(0.0);
                    }
                }
            }
            let jtj = jac.transpose() * jac;
            let g = jac.transpose() * e;
            if g.norm() < 1e-15 {
                break;
            }
            let mut accepted = false;
            for _ in 0..12 {
                let mut a = jtj;
                for k in 0..MAX_LEG_DOF {
                    // Unused and held joints get a unit diagonal (their step is then 0).
                    a[(k, k)] += if k < n && jtj[(k, k)] > 0.0 {
                        lambda
                    } else {
                        1.0
                    };
                }
                let Some(ch) = a.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let mut dx = ch.solve(&g);
                let step = dx.amax();
                if step > 0.5 {
                    dx *= 0.5 / step;
                }
                let mut xn = *x;
                for k in 0..n {
                    xn[k] += dx[k];
                    if project {
                        xn[k] = xn[k].clamp(self.lower[k], self.upper[k]);
                    }
                }
                let mut axes_try = self.axes;
                let (e2, p2) = self.residual(&xn, target, &mut axes_try);
                let en2 = e2.norm();
                if en2 < en {
                    *x = xn;
                    e = e2;
                    p = p2;
                    en = en2;
                    axes_now = axes_try;
                    lambda = (lambda * 0.1).max(1e-12);
                    accepted = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                break;
            }
        }
        en
    }

    fn solve_dls(&self, target: &Se3, q_out: &mut [f64]) -> Result<(), Failure> {
        let n = self.dof;
        let mid = |k: usize| {
            let (lo, hi) = (self.lower[k], self.upper[k]);
            if lo.is_finite() && hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                0.0f64.clamp(lo, hi)
            }
        };
        let mut x = [0.0; MAX_LEG_DOF];
        let warm = q_out.iter().all(|v| v.is_finite());
        for k in 0..n {
            x[k] = if warm { q_out[k] } else { mid(k) };
        }
        let mut centre = [0.0; MAX_LEG_DOF];
        for (k, v) in centre.iter_mut().enumerate().take(n) {
            *v = mid(k);
        }
        // Projected runs from the initial guess and from the middle of the ranges, then
        // unconstrained ones: a converged solution within the limits is returned; one
        // outside them only explains the failure.
        let mut best_res = f64::INFINITY;
        let mut limit_failure = None;
        for project in [true, false] {
            for start in [x, centre] {
                let mut y = start;
                let res = self.lm(target, &mut y, project);
                best_res = best_res.min(res);
                if res > DLS_TOLERANCE {
                    continue;
                }
                let mut q = [0.0; MAX_LEG_DOF];
                let mut failure = None;
                for k in 0..n {
                    match self.fit(k, y[k]) {
                        Ok(v) => q[k] = v,
                        Err(f) => {
                            failure = Some(f);
                            break;
                        }
                    }
                }
                match failure {
                    None => {
                        q_out.copy_from_slice(&q[..n]);
                        return Ok(());
                    }
                    Some(f) => {
                        limit_failure.get_or_insert(f);
                    }
                }
            }
        }
        Err(limit_failure.unwrap_or(Failure::Reach {
            reason: "least-squares residual above tolerance",
            shortfall: best_res,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Frame, FrameKind};
    use crate::spatial::Inertia;

    fn leg_model(hip_rot: Matrix3<f64>) -> Model {
        let mut m = Model::new("leg");
        let inertia = Inertia::new(1.0, Vector3::zeros(), Matrix3::identity() * 0.01);
        let ff = m.add_joint(
            0,
            JointKind::FreeFlyer,
            "root_joint",
            "BODY",
            Se3::identity(),
            inertia,
            (0.0, 0.0),
            f64::INFINITY,
            f64::INFINITY,
        );
        let d = std::f64::consts::PI / 180.0;
        // (axis in the joint frame, placement translation, limits)
        let rt = hip_rot.transpose();
        type Spec = (Vector3<f64>, Vector3<f64>, (f64, f64));
        let spec: [Spec; 6] = [
            (
                rt * Vector3::z(),
                Vector3::new(0.0, -0.06, 0.0),
                (-45.0 * d, 30.0 * d),
            ),
            (
                rt * Vector3::x(),
                rt * Vector3::new(0.0, -0.035, 0.0),
                (-35.0 * d, 28.0 * d),
            ),
            (rt * Vector3::y(), Vector3::zeros(), (-125.0 * d, 42.0 * d)),
            (
                rt * Vector3::y(),
                rt * Vector3::new(0.0, 0.0, -0.3),
                (-3.0 * d, 150.0 * d),
            ),
            (
                rt * Vector3::y(),
                rt * Vector3::new(0.0, 0.0, -0.3),
                (-75.0 * d, 42.0 * d),
            ),
            (rt * Vector3::x(), Vector3::zeros(), (-20.0 * d, 35.0 * d)),
        ];
        let mut parent = ff;
        for (k, (axis, t, lim)) in spec.iter().enumerate() {
            let rot = if k == 0 { hip_rot } else { Matrix3::identity() };
            parent = m.add_joint(
                parent,
                JointKind::Revolute { axis: *axis },
                &format!("RLEG_JOINT{k}"),
                &format!("RLEG_LINK{k}"),
                Se3::new(rot, *t),
                inertia,
                *lim,
                5.0,
                100.0,
            );
        }
        m.add_frame(Frame {
            name: "r_sole".into(),
            parent_joint: parent,
            placement: Se3::new(hip_rot.transpose(), Vector3::new(0.0153, -0.01, -0.105)),
            kind: FrameKind::Body,
        });
        m
    }

    fn close(a: &Se3, b: &Se3) -> f64 {
        (a.trans - b.trans).norm() + (a.rot - b.rot).norm()
    }

    #[test]
    fn analytical_matches_chain_fk_half_sitting() {
        for rot in [
            Matrix3::identity(),
            *Rotation3::from_euler_angles(0.3, -0.2, 1.1).matrix(),
        ] {
            let m = leg_model(rot);
            let ik = LegIk::new(&m, "RLEG_JOINT0", "r_sole").unwrap();
            assert_eq!(ik.method(), LegIkMethod::Analytical);
            let q = [0.1, -0.05, -0.453786, 0.872665, -0.418879, 0.02];
            let foot = ik.foot_in_waist(&q);
            let mut out = [0.0; 6];
            ik.solve_in_waist(&foot, &mut out).unwrap();
            for k in 0..6 {
                assert!((out[k] - q[k]).abs() < 1e-10, "{k}: {out:?} vs {q:?}");
            }
            assert!(close(&ik.foot_in_waist(&out), &foot) < 1e-12);
        }
    }

    #[test]
    fn log3_is_accurate_for_small_and_large_angles() {
        for (axis, angle) in [
            (Vector3::new(1.0, 2.0, -0.5), 3e-9),
            (Vector3::new(0.0, 0.0, 1.0), 1e-13),
            (Vector3::new(-1.0, 0.3, 0.2), 1.2),
            (Vector3::new(0.3, -1.0, 0.5), 3.1),
            (Vector3::new(0.0, 1.0, 0.0), std::f64::consts::PI - 1e-9),
        ] {
            let w = axis.normalize() * angle;
            let r = rot_axis(&axis.normalize(), angle);
            let got = log3(&r);
            assert!((got - w).norm() < 1e-15 + 1e-9 * angle, "{got:?} vs {w:?}");
        }
        assert_eq!(log3(&Matrix3::identity()), Vector3::zeros());
    }

    #[test]
    fn wrap_and_fit() {
        assert!((wrap(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap(-0.5) + 0.5).abs() < 1e-15);
    }
}
