//! Camera motion models: the smooth (constant-velocity) model of eq. 6 and the control-input
//! variant fed by the pattern generator, each with its Jacobians.
//!
//! Camera state `x_v` (13): position `r^W` (0..3), orientation `q^{WR}` (3..7, `(w, x, y, z)`,
//! rotating vectors of the camera's optical frame into the world), linear velocity `v^W`
//! (7..10, world frame) and angular velocity `omega^R` (10..13, camera frame).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3, Vector4};

use crate::quat;

/// Size of the camera state.
pub const XV: usize = 13;
/// Offset of the position in the state.
pub const R: usize = 0;
/// Offset of the quaternion.
pub const Q: usize = 3;
/// Offset of the linear velocity.
pub const V: usize = 7;
/// Offset of the angular velocity.
pub const W: usize = 10;

/// Camera state vector.
pub type CameraState = SVector<f64, XV>;
/// Jacobian of the motion model with respect to the camera state.
pub type StateJacobian = SMatrix<f64, XV, XV>;
/// Jacobian of the motion model with respect to its 6 noise (or control) inputs.
pub type NoiseJacobian = SMatrix<f64, XV, 6>;

/// The camera's motion over one frame as planned by the pattern generator (through the
/// head kinematics), expressed in the camera's optical frame at the *start* of the frame:
/// the new pose is `r' = r + R(q) delta_position`, `q' = q * q(delta_rotation)`. Relative
/// increments in the camera frame are what odometry measures, so a heading error of the
/// generator does not bias them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionIncrement {
    /// Translation of the camera over the frame, metres, start-of-frame camera frame.
    pub delta_position: Vector3<f64>,
    /// Rotation vector (axis times angle, radians) of the camera over the frame, camera frame.
    pub delta_rotation: Vector3<f64>,
    /// Covariance of `[delta_position; delta_rotation]` (6x6, m^2 and rad^2).
    pub covariance: SMatrix<f64, 6, 6>,
    /// The planned absolute position and the model of the true motion's deviation from it
    /// ([`PlanAnchor`]); `None`: the increments alone (their errors add up as a random walk).
    pub anchor: Option<PlanAnchor>,
}

/// The generator's planned camera position at the end of the frame and the model of how the
/// true camera deviates from it.
///
/// A walking robot's stabilizer keeps it on the pattern generator's plan: the true camera
/// position minus the planned one is a bounded, mean-reverting process (the sway the
/// stabilizer corrects), not a random walk. It is modelled as a stationary first-order
/// Gauss-Markov process per world axis, `d' = a d + w` with `a = exp(-dt / tau)` and
/// `w ~ N(0, sigma^2 (1 - a^2))`, so that the predicted position is
/// `r' = p' + a (r + R(q) dp - p')` with `p'` the planned position: the increment's motion,
/// pulled back towards the plan with the correlation time `tau`. This model replaces the
/// increment's translation noise (`covariance`'s position block); the rotation keeps the
/// increment model. `tau -> infinity` is the increments alone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanAnchor {
    /// Planned position of the camera at the end of the frame, in the filter's world frame
    /// (m).
    pub position: Vector3<f64>,
    /// Stationary standard deviation of the true-minus-planned position per world axis (m).
    pub deviation_std: Vector3<f64>,
    /// Correlation time of the deviation (s).
    pub correlation_time: f64,
}

impl PlanAnchor {
    /// Whether every entry is finite and the standard deviations and correlation time
    /// positive.
    pub fn is_valid(&self) -> bool {
        self.position.iter().all(|x| x.is_finite())
            && self.deviation_std.iter().all(|x| x.is_finite() && *x > 0.0)
            && self.correlation_time.is_finite()
            && self.correlation_time > 0.0
    }
}

impl MotionIncrement {
    /// An increment with independent isotropic noise: `sigma_position` metres and
    /// `sigma_rotation` radians (standard deviations per axis over the frame).
    pub fn isotropic(
        delta_position: Vector3<f64>,
        delta_rotation: Vector3<f64>,
        sigma_position: f64,
        sigma_rotation: f64,
    ) -> Self {
        let mut covariance = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..3 {
            covariance[(i, i)] = sigma_position * sigma_position;
            covariance[(i + 3, i + 3)] = sigma_rotation * sigma_rotation;
        }
        Self {
            delta_position,
            delta_rotation,
            covariance,
            anchor: None,
        }
    }

    /// The same increment anchored to the plan ([`PlanAnchor`]).
    pub fn with_anchor(mut self, anchor: PlanAnchor) -> Self {
        self.anchor = Some(anchor);
        self
    }

    /// Whether every entry is finite (and the anchor, if any, valid).
    pub fn is_finite(&self) -> bool {
        self.delta_position.iter().all(|x| x.is_finite())
            && self.delta_rotation.iter().all(|x| x.is_finite())
            && self.covariance.iter().all(|x| x.is_finite())
            && self.anchor.is_none_or(|a| a.is_valid())
    }
}

/// Eq. 6 with the impulses `n = [V^W; Omega^R]` (velocity changes over the frame):
/// `r + (v + V) dt`, `q * q((omega + Omega) dt)`, `v + V`, `omega + Omega`.
/// Returns the new state, `d f_v / d x_v` and `d f_v / d n` (both at the given `n`).
pub fn constant_velocity(
    xv: &CameraState,
    n: &SVector<f64, 6>,
    dt: f64,
) -> (CameraState, StateJacobian, NoiseJacobian) {
    let q = xv.fixed_rows::<4>(Q).into_owned();
    let v = xv.fixed_rows::<3>(V) + n.fixed_rows::<3>(0);
    let w = xv.fixed_rows::<3>(W) + n.fixed_rows::<3>(3);
    let theta = w * dt;
    let qw = quat::from_rotvec(&theta);
    let mut out = *xv;
    out.fixed_rows_mut::<3>(R)
        .copy_from(&(xv.fixed_rows::<3>(R) + v * dt));
    out.fixed_rows_mut::<4>(Q).copy_from(&quat::mul(&q, &qw));
    out.fixed_rows_mut::<3>(V).copy_from(&v);
    out.fixed_rows_mut::<3>(W).copy_from(&w);

    let dq_dw = quat::left(&q) * quat::drotvec(&theta) * dt;
    let mut f = StateJacobian::identity();
    f.fixed_view_mut::<3, 3>(R, V)
        .copy_from(&(Matrix3::identity() * dt));
    f.fixed_view_mut::<4, 4>(Q, Q).copy_from(&quat::right(&qw));
    f.fixed_view_mut::<4, 3>(Q, W).copy_from(&dq_dw);
    let mut g = NoiseJacobian::zeros();
    g.fixed_view_mut::<3, 3>(R, 0)
        .copy_from(&(Matrix3::identity() * dt));
    g.fixed_view_mut::<4, 3>(Q, 3).copy_from(&dq_dw);
    g.fixed_view_mut::<3, 3>(V, 0)
        .copy_from(&Matrix3::identity());
    g.fixed_view_mut::<3, 3>(W, 3)
        .copy_from(&Matrix3::identity());
    (out, f, g)
}

/// The control-input model: `r + R(q) dp`, `q * q(dtheta)`, `v = R(q) dp / dt`,
/// `omega = dtheta / dt` with `u = [dp; dtheta]` (a [`MotionIncrement`]).
/// Returns the new state, `d f / d x_v` and `d f / d u`.
pub fn control(
    xv: &CameraState,
    u: &SVector<f64, 6>,
    dt: f64,
) -> (CameraState, StateJacobian, NoiseJacobian) {
    let q: Vector4<f64> = xv.fixed_rows::<4>(Q).into_owned();
    let dp: Vector3<f64> = u.fixed_rows::<3>(0).into_owned();
    let dth: Vector3<f64> = u.fixed_rows::<3>(3).into_owned();
    let rq = quat::rot(&q);
    let step = rq * dp;
    let qd = quat::from_rotvec(&dth);
    let mut out = *xv;
    out.fixed_rows_mut::<3>(R)
        .copy_from(&(xv.fixed_rows::<3>(R) + step));
    out.fixed_rows_mut::<4>(Q).copy_from(&quat::mul(&q, &qd));
    out.fixed_rows_mut::<3>(V).copy_from(&(step / dt));
    out.fixed_rows_mut::<3>(W).copy_from(&(dth / dt));

    let drdq = quat::drot_dq(&q, &dp);
    let dq_dth = quat::left(&q) * quat::drotvec(&dth);
    let mut f = StateJacobian::zeros();
    f.fixed_view_mut::<3, 3>(R, R)
        .copy_from(&Matrix3::identity());
    f.fixed_view_mut::<3, 4>(R, Q).copy_from(&drdq);
    f.fixed_view_mut::<4, 4>(Q, Q).copy_from(&quat::right(&qd));
    f.fixed_view_mut::<3, 4>(V, Q).copy_from(&(drdq / dt));
    let mut g = NoiseJacobian::zeros();
    g.fixed_view_mut::<3, 3>(R, 0).copy_from(&rq);
    g.fixed_view_mut::<4, 3>(Q, 3).copy_from(&dq_dth);
    g.fixed_view_mut::<3, 3>(V, 0).copy_from(&(rq / dt));
    g.fixed_view_mut::<3, 3>(W, 3)
        .copy_from(&(Matrix3::identity() / dt));
    (out, f, g)
}

/// The control-input model anchored to the plan ([`PlanAnchor`]): [`control`], then
/// `r' = p' + a (r_control - p')`, `v = (r' - r) / dt` with `a = exp(-dt / tau)`.
/// Returns the new state, `d f / d x_v`, `d f / d u` and the covariance of the deviation's
/// own noise `w` on `[r; v]` rows as a 13x13 matrix (to add to `G Q G^T`, whose position
/// block of `Q` the deviation model replaces).
pub fn anchored(
    xv: &CameraState,
    u: &SVector<f64, 6>,
    dt: f64,
    anchor: &PlanAnchor,
) -> (CameraState, StateJacobian, NoiseJacobian, StateJacobian) {
    let (mut out, mut f, mut g) = control(xv, u, dt);
    let a = (-dt / anchor.correlation_time).exp();
    let r0: Vector3<f64> = xv.fixed_rows::<3>(R).into_owned();
    let rc: Vector3<f64> = out.fixed_rows::<3>(R).into_owned();
    let r1 = anchor.position + (rc - anchor.position) * a;
    out.fixed_rows_mut::<3>(R).copy_from(&r1);
    out.fixed_rows_mut::<3>(V).copy_from(&((r1 - r0) / dt));
    // Position rows: a times the control model's. Velocity rows: (a r_c - r) / dt.
    for c in 0..XV {
        for k in 0..3 {
            f[(R + k, c)] *= a;
            f[(V + k, c)] = (f[(R + k, c)] - if c == R + k { 1.0 } else { 0.0 }) / dt;
        }
    }
    for c in 0..6 {
        for k in 0..3 {
            g[(R + k, c)] *= a;
            g[(V + k, c)] = g[(R + k, c)] / dt;
        }
    }
    let mut qw = StateJacobian::zeros();
    for k in 0..3 {
        let var = anchor.deviation_std[k].powi(2) * (1.0 - a * a);
        qw[(R + k, R + k)] = var;
        qw[(R + k, V + k)] = var / dt;
        qw[(V + k, R + k)] = var / dt;
        qw[(V + k, V + k)] = var / (dt * dt);
    }
    (out, f, g, qw)
}
