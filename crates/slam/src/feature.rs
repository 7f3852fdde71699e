//! Feature parametrisations and the measurement model `h` with its analytic Jacobians.
//!
//! - **Inverse depth** (Civera, Davison, Montiel 2008), 6 parameters
//!   `y = (x0, y0, z0, theta, phi, rho)`: the camera position when the feature was first
//!   seen (the anchor), the azimuth `theta` about world z and elevation `phi` above the
//!   world x-y plane of the ray, and the inverse depth `rho` along it:
//!   `p^W = anchor + m(theta, phi) / rho`, `m = (cos phi cos theta, cos phi sin theta, sin phi)`
//!   (singular only for rays straight up or down, which a walking robot's camera does not
//!   look along).
//! - **XYZ**, 3 parameters, the world point, after the conversion.
//!
//! The camera sees the point at `h^C = R(q)^T (rho (anchor - r) + m)` (inverse depth, a
//! scaled but equivalent direction) or `R(q)^T (p - r)` (XYZ), and the pixel is
//! [`camera::PinholeCamera::project`] of it (distortion included).

use camera::PinholeCamera;
use nalgebra::{
    Matrix2, Matrix2x3, Matrix3, Matrix3x4, SMatrix, SVector, Vector2, Vector3, Vector4,
};

use crate::quat;

/// Inverse-depth parameter vector.
pub type InverseDepth = SVector<f64, 6>;

/// The unit direction `m(theta, phi)` and its derivatives with respect to `theta`, `phi`.
pub fn direction(theta: f64, phi: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    (
        Vector3::new(cp * ct, cp * st, sp),
        Vector3::new(-cp * st, cp * ct, 0.0),
        Vector3::new(-sp * ct, -sp * st, cp),
    )
}

/// The world point of an inverse-depth feature (`anchor + m / rho`).
pub fn inverse_depth_to_point(y: &InverseDepth) -> Vector3<f64> {
    let (m, _, _) = direction(y[3], y[4]);
    Vector3::new(y[0], y[1], y[2]) + m / y[5]
}

/// The conversion to XYZ with its Jacobian (3x6).
pub fn to_xyz(y: &InverseDepth) -> (Vector3<f64>, SMatrix<f64, 3, 6>) {
    let (m, mt, mp) = direction(y[3], y[4]);
    let rho = y[5];
    let mut j = SMatrix::<f64, 3, 6>::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    j.set_column(3, &(mt / rho));
    j.set_column(4, &(mp / rho));
    j.set_column(5, &(-m / (rho * rho)));
    (Vector3::new(y[0], y[1], y[2]) + m / rho, j)
}

/// Civera's linearity index of an inverse-depth feature seen from `r`:
/// `L_d = 4 sigma_rho / (rho^2 d) |cos alpha|`, with `d` the distance from the camera to the
/// point and `alpha` the angle between the ray from the anchor and the ray from the camera.
/// Below 0.1 the XYZ form is accurately Gaussian and the feature is converted.
pub fn linearity_index(y: &InverseDepth, r: &Vector3<f64>, sigma_rho: f64) -> f64 {
    let (m, _, _) = direction(y[3], y[4]);
    let p = inverse_depth_to_point(y);
    let h = p - r;
    let d = h.norm();
    if d.is_nan() || d <= 0.0 {
        return f64::INFINITY;
    }
    let cos_a = m.dot(&h) / d;
    4.0 * sigma_rho / (y[5] * y[5] * d) * cos_a.abs()
}

/// An inverse-depth point in the camera frame (scaled by `rho`) with its Jacobians with
/// respect to `r` (3x3), `q` (3x4) and the feature (3x6).
pub fn camera_point_inverse_depth(
    r: &Vector3<f64>,
    q: &Vector4<f64>,
    y: &InverseDepth,
) -> (
    Vector3<f64>,
    Matrix3<f64>,
    Matrix3x4<f64>,
    SMatrix<f64, 3, 6>,
) {
    let (m, mt, mp) = direction(y[3], y[4]);
    let rho = y[5];
    let a = Vector3::new(y[0], y[1], y[2]);
    let wvec = rho * (a - r) + m;
    let rt = quat::rot(q).transpose();
    let pc = rt * wvec;
    let dr = -rho * rt;
    let dq = quat::drot_t_dq(q, &wvec);
    let mut dy = SMatrix::<f64, 3, 6>::zeros();
    dy.fixed_view_mut::<3, 3>(0, 0).copy_from(&(rho * rt));
    dy.set_column(3, &(rt * mt));
    dy.set_column(4, &(rt * mp));
    dy.set_column(5, &(rt * (a - r)));
    (pc, dr, dq, dy)
}

/// A world point in the camera frame with its Jacobians with respect to `r`, `q` and `p`.
pub fn camera_point_xyz(
    r: &Vector3<f64>,
    q: &Vector4<f64>,
    p: &Vector3<f64>,
) -> (Vector3<f64>, Matrix3<f64>, Matrix3x4<f64>, Matrix3<f64>) {
    let rt = quat::rot(q).transpose();
    let d = p - r;
    (rt * d, -rt, quat::drot_t_dq(q, &d), rt)
}

/// The (distorted) pixel of a camera-frame point and `d pixel / d point` (2x3); `None`
/// behind the camera.
pub fn project(cam: &PinholeCamera, pc: &Vector3<f64>) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
    if pc.z.is_nan() || pc.z <= 1e-9 || !pc.iter().all(|x| x.is_finite()) {
        return None;
    }
    let iz = 1.0 / pc.z;
    let n = Vector2::new(pc.x * iz, pc.y * iz);
    let px = cam.normalised_to_pixel(cam.distortion.apply(n));
    let dn = Matrix2x3::new(iz, 0.0, -pc.x * iz * iz, 0.0, iz, -pc.y * iz * iz);
    let k = Matrix2::new(cam.fx, 0.0, 0.0, cam.fy);
    Some((px, k * cam.distortion.jacobian(n) * dn))
}

/// A new inverse-depth feature from a pixel seen by the camera at `(r, q)`, with initial
/// inverse depth `rho0`, and the Jacobians of the 6 parameters with respect to `r` (6x3),
/// `q` (6x4) and the pixel (6x2). `None` where the distortion cannot be inverted.
#[allow(clippy::type_complexity)]
pub fn initialise(
    cam: &PinholeCamera,
    r: &Vector3<f64>,
    q: &Vector4<f64>,
    px: Vector2<f64>,
    rho0: f64,
) -> Option<(
    InverseDepth,
    SMatrix<f64, 6, 3>,
    SMatrix<f64, 6, 4>,
    SMatrix<f64, 6, 2>,
)> {
    let n = cam.undistort(px)?;
    let dn_dpx = cam.distortion.jacobian(n).try_inverse()?
        * Matrix2::new(1.0 / cam.fx, 0.0, 0.0, 1.0 / cam.fy);
    let hc = Vector3::new(n.x, n.y, 1.0);
    let rq = quat::rot(q);
    let hw = rq * hc;
    let rxy2 = hw.x * hw.x + hw.y * hw.y;
    let rxy = rxy2.sqrt();
    let h2 = rxy2 + hw.z * hw.z;
    if rxy < 1e-9 {
        return None;
    }
    let theta = hw.y.atan2(hw.x);
    let phi = hw.z.atan2(rxy);
    let mut dang = SMatrix::<f64, 2, 3>::zeros();
    dang[(0, 0)] = -hw.y / rxy2;
    dang[(0, 1)] = hw.x / rxy2;
    dang[(1, 0)] = -hw.z * hw.x / (rxy * h2);
    dang[(1, 1)] = -hw.z * hw.y / (rxy * h2);
    dang[(1, 2)] = rxy / h2;
    let y = InverseDepth::from_column_slice(&[r.x, r.y, r.z, theta, phi, rho0]);
    let mut dr = SMatrix::<f64, 6, 3>::zeros();
    dr.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    let mut dq = SMatrix::<f64, 6, 4>::zeros();
    dq.fixed_view_mut::<2, 4>(3, 0)
        .copy_from(&(dang * quat::drot_dq(q, &hc)));
    let mut dpx = SMatrix::<f64, 6, 2>::zeros();
    let dhc = rq.fixed_view::<3, 2>(0, 0) * dn_dpx;
    dpx.fixed_view_mut::<2, 2>(3, 0).copy_from(&(dang * dhc));
    Some((y, dr, dq, dpx))
}
