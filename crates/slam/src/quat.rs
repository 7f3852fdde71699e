//! Quaternions as plain `Vector4` `(w, x, y, z)` with the Jacobians the filter needs.
//!
//! The rotation matrix is the homogeneous polynomial form
//! `R(q) v = (w^2 - |u|^2) v + 2 u (u.v) + 2 w (u x v)` (with `u = (x, y, z)`), which equals
//! the rotation for a unit quaternion and is differentiable everywhere, as MonoSLAM uses it
//! between normalisations.

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Matrix4x3, Vector3, Vector4};

/// Hamilton product `a * b`.
pub fn mul(a: &Vector4<f64>, b: &Vector4<f64>) -> Vector4<f64> {
    left(a) * b
}

/// The matrix `L(a)` with `a * b = L(a) b`.
pub fn left(a: &Vector4<f64>) -> Matrix4<f64> {
    let (w, x, y, z) = (a[0], a[1], a[2], a[3]);
    Matrix4::new(w, -x, -y, -z, x, w, -z, y, y, z, w, -x, z, -y, x, w)
}

/// The matrix `R(b)` with `a * b = R(b) a`.
pub fn right(b: &Vector4<f64>) -> Matrix4<f64> {
    let (w, x, y, z) = (b[0], b[1], b[2], b[3]);
    Matrix4::new(w, -x, -y, -z, x, w, z, -y, y, -z, w, x, z, y, -x, w)
}

/// The conjugate `(w, -x, -y, -z)`.
pub fn conj(q: &Vector4<f64>) -> Vector4<f64> {
    Vector4::new(q[0], -q[1], -q[2], -q[3])
}

/// The rotation matrix (polynomial form, see the module docs).
pub fn rot(q: &Vector4<f64>) -> Matrix3<f64> {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    Matrix3::new(
        w * w + x * x - y * y - z * z,
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        w * w - x * x + y * y - z * z,
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        w * w - x * x - y * y + z * z,
    )
}

/// `d (R(q) v) / dq`, 3x4.
pub fn drot_dq(q: &Vector4<f64>, v: &Vector3<f64>) -> Matrix3x4<f64> {
    let w = q[0];
    let u = Vector3::new(q[1], q[2], q[3]);
    let dw = 2.0 * w * v + 2.0 * u.cross(v);
    let du =
        -2.0 * v * u.transpose() + 2.0 * u.dot(v) * Matrix3::identity() + 2.0 * u * v.transpose()
            - 2.0 * w * v.cross_matrix();
    let mut j = Matrix3x4::zeros();
    j.set_column(0, &dw);
    j.fixed_view_mut::<3, 3>(0, 1).copy_from(&du);
    j
}

/// `d (R(q)^T v) / dq`, 3x4 (the rotation from world to the quaternion's frame).
pub fn drot_t_dq(q: &Vector4<f64>, v: &Vector3<f64>) -> Matrix3x4<f64> {
    let mut j = drot_dq(&conj(q), v);
    for c in 1..4 {
        for r in 0..3 {
            j[(r, c)] = -j[(r, c)];
        }
    }
    j
}

/// The quaternion of a rotation vector `theta` (axis times angle).
pub fn from_rotvec(theta: &Vector3<f64>) -> Vector4<f64> {
    let a = theta.norm();
    let (c, s) = half_angle(a);
    Vector4::new(c, s * theta.x, s * theta.y, s * theta.z)
}

/// `cos(a/2)` and `sin(a/2)/a` (series near zero).
fn half_angle(a: f64) -> (f64, f64) {
    if a < 1e-6 {
        (1.0 - a * a / 8.0, 0.5 - a * a / 48.0)
    } else {
        ((0.5 * a).cos(), (0.5 * a).sin() / a)
    }
}

/// `d from_rotvec(theta) / d theta`, 4x3.
pub fn drotvec(theta: &Vector3<f64>) -> Matrix4x3<f64> {
    let a = theta.norm();
    let (_, s) = half_angle(a);
    // d s / d a divided by a, and d cos(a/2) / d theta = -(sin(a/2)/2) theta / a = -(s/2) theta.
    let ds_over_a = if a < 1e-4 {
        -1.0 / 24.0 + a * a / 960.0
    } else {
        (0.5 * (0.5 * a).cos() * a - (0.5 * a).sin()) / (a * a * a)
    };
    let mut j = Matrix4x3::zeros();
    let top = -0.5 * s * theta;
    j.fixed_view_mut::<1, 3>(0, 0).copy_from(&top.transpose());
    let block = s * Matrix3::identity() + ds_over_a * theta * theta.transpose();
    j.fixed_view_mut::<3, 3>(1, 0).copy_from(&block);
    j
}

/// The quaternion `(w, x, y, z)` of a rotation matrix (assumed orthonormal).
pub fn from_matrix(m: &Matrix3<f64>) -> Vector4<f64> {
    let r = nalgebra::Rotation3::from_matrix_unchecked(*m);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    Vector4::new(q.w, q.i, q.j, q.k)
}

/// The rotation vector of a unit quaternion (the inverse of [`from_rotvec`]).
pub fn to_rotvec(q: &Vector4<f64>) -> Vector3<f64> {
    let q = if q[0] < 0.0 { -q } else { *q };
    let u = Vector3::new(q[1], q[2], q[3]);
    let s = u.norm();
    if s < 1e-12 {
        return 2.0 * u;
    }
    let a = 2.0 * s.atan2(q[0]);
    u * (a / s)
}
