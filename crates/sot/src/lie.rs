//! SO(3)/SE(3) logarithms and the Jacobians of the logarithm.
//!
//! Twists are `[rho; phi]` (linear first, as everywhere in the project); the exponential is
//! the one of [`model::se3_exp`], so `log6(exp(rho, phi)) = (rho, phi)`.
//!
//! For a moving placement `D(t)` with body velocity `nu` (`D' = D nu^`), the logarithm
//! `e = log6(D)` moves as `e' = Jr6^{-1}(e) nu`, with the inverse *right* Jacobian of SE(3):
//!
//! ```text
//! Jr6^{-1}(rho, phi) = [[Jr3^{-1}(phi), -Jr3^{-1}(phi) Qr(rho, phi) Jr3^{-1}(phi)],
//!                       [0,              Jr3^{-1}(phi)]]
//! Jr3^{-1}(phi) = I + 1/2 [phi] + (1/t^2 - (1 + cos t) / (2 t sin t)) [phi]^2,  t = |phi|
//! Qr(rho, phi) = Ql(-rho, -phi)   (Barfoot and Furgale 2014, eq. 102, for Ql)
//! ```
//!
//! Likewise for a rotation `E = Rd^T R` with body angular velocity `w`: `log3(E)' =
//! Jr3^{-1}(log3 E) w`.

use model::Se3;
use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3};

/// The skew-symmetric matrix `[v]` with `[v] x = v x x`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Logarithm of a rotation matrix (rotation vector, `|phi| <= pi`).
#[inline]
pub fn log3(r: &Matrix3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)).scaled_axis()
}

/// Logarithm of a placement: the twist `(rho, phi)`.
#[inline]
pub fn log6(m: &Se3) -> (Vector3<f64>, Vector3<f64>) {
    model::se3_log(m)
}

/// Inverse right Jacobian of SO(3) at `phi`.
pub fn jr3_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t = phi.norm();
    let c = if t < 1e-4 {
        1.0 / 12.0 + t * t / 720.0
    } else {
        1.0 / (t * t) - (1.0 + t.cos()) / (2.0 * t * t.sin())
    };
    let px = skew(phi);
    Matrix3::identity() + px * 0.5 + px * px * c
}

/// The `Q` block of the left Jacobian of SE(3) at `(rho, phi)` (Barfoot and Furgale 2014).
fn q_left(rho: &Vector3<f64>, phi: &Vector3<f64>) -> Matrix3<f64> {
    let t = phi.norm();
    let t2 = t * t;
    let (a, b, c) = if t < 1e-3 {
        (
            1.0 / 6.0 - t2 / 120.0,
            1.0 / 24.0 - t2 / 720.0,
            1.0 / 120.0 - t2 / 2520.0,
        )
    } else {
        let (s, co) = t.sin_cos();
        (
            (t - s) / (t2 * t),
            (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2),
            (2.0 * t - 3.0 * s + t * co) / (2.0 * t2 * t2 * t),
        )
    };
    let px = skew(phi);
    let rx = skew(rho);
    let prp = px * rx * px;
    rx * 0.5
        + (px * rx + rx * px + prp) * a
        + (px * px * rx + rx * px * px - prp * 3.0) * b
        + (prp * px + px * prp) * c
}

/// Inverse right Jacobian of SE(3) at the twist `(rho, phi)` (`[linear; angular]`).
pub fn jr6_inv(rho: &Vector3<f64>, phi: &Vector3<f64>) -> Matrix6<f64> {
    let ji = jr3_inv(phi);
    let q = q_left(&-rho, &-phi);
    let top_right = -(ji * q * ji);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&ji);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&top_right);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&ji);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::se3_exp;

    fn se3(rho: Vector3<f64>, phi: Vector3<f64>) -> Se3 {
        let (r, p) = se3_exp(&rho, &phi);
        Se3::from_quat(&r, p)
    }

    /// `Jr6^{-1}` against central differences of `log6(D exp(h nu))`.
    #[test]
    fn jr6_inv_matches_finite_differences() {
        for (rho, phi) in [
            (Vector3::new(0.3, -0.2, 0.5), Vector3::new(0.4, 0.9, -0.7)),
            (
                Vector3::new(-0.1, 0.2, 0.05),
                Vector3::new(1e-4, -2e-4, 5e-5),
            ),
            (Vector3::new(1.0, 0.0, -0.3), Vector3::new(0.0, 2.5, 0.1)),
        ] {
            let d = se3(rho, phi);
            let j = jr6_inv(&rho, &phi);
            for k in 0..6 {
                let mut nu = [0.0; 6];
                let h = 1e-6;
                nu[k] = h;
                let plus = d.mul(&se3(
                    Vector3::new(nu[0], nu[1], nu[2]),
                    Vector3::new(nu[3], nu[4], nu[5]),
                ));
                let minus = d.mul(&se3(
                    -Vector3::new(nu[0], nu[1], nu[2]),
                    -Vector3::new(nu[3], nu[4], nu[5]),
                ));
                let (rp, pp) = log6(&plus);
                let (rm, pm) = log6(&minus);
                for i in 0..3 {
                    let fd_l = (rp[i] - rm[i]) / (2.0 * h);
                    let fd_a = (pp[i] - pm[i]) / (2.0 * h);
                    assert!(
                        (fd_l - j[(i, k)]).abs() < 1e-6,
                        "lin {i} {k}: {fd_l} vs {}",
                        j[(i, k)]
                    );
                    assert!((fd_a - j[(3 + i, k)]).abs() < 1e-6, "ang {i} {k}");
                }
            }
        }
    }
}
