//! Every analytic Jacobian of the filter against central finite differences.

use camera::{Distortion, PinholeCamera};
use nalgebra::{DMatrix, SVector, Vector2, Vector3, Vector4};
use proptest::prelude::*;
use slam::{feature, motion, quat};

/// Central-difference Jacobian of `f` at `x`.
fn numeric(x: &[f64], f: impl Fn(&[f64]) -> Vec<f64>) -> DMatrix<f64> {
    let m = f(x).len();
    let mut j = DMatrix::zeros(m, x.len());
    let mut xp = x.to_vec();
    for c in 0..x.len() {
        let h = 1e-6 * (1.0 + x[c].abs());
        xp[c] = x[c] + h;
        let a = f(&xp);
        xp[c] = x[c] - h;
        let b = f(&xp);
        xp[c] = x[c];
        for r in 0..m {
            j[(r, c)] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    j
}

fn close(analytic: &DMatrix<f64>, num: &DMatrix<f64>, what: &str) -> Result<(), TestCaseError> {
    prop_assert_eq!(analytic.shape(), num.shape(), "{} shape", what);
    let scale = 1.0 + num.amax();
    let err = (analytic - num).amax();
    prop_assert!(
        err < 1e-5 * scale,
        "{}: max error {} (scale {})\nanalytic {}\nnumeric {}",
        what,
        err,
        scale,
        analytic,
        num
    );
    Ok(())
}

fn dm<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

fn unit_quat(a: [f64; 4]) -> Vector4<f64> {
    let q = Vector4::new(a[0] + 1.5, a[1], a[2], a[3]);
    q / q.norm()
}

fn lens_camera() -> PinholeCamera {
    PinholeCamera::new(320, 240, 195.0, 196.0, 161.0, 119.0)
        .expect("valid camera")
        .with_distortion(Distortion::PlumbBob {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: -0.002,
            k3: 0.0,
        })
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn rotation_jacobians(q in prop::array::uniform4(-1.0f64..1.0), v in prop::array::uniform3(-2.0f64..2.0)) {
        let q = Vector4::new(q[0] + 1.2, q[1], q[2], q[3]); // not unit: the polynomial form
        let v = v3(v);
        let num = numeric(q.as_slice(), |x| (quat::rot(&Vector4::from_column_slice(x)) * v).as_slice().to_vec());
        close(&dm(&quat::drot_dq(&q, &v)), &num, "dRv/dq")?;
        let num = numeric(q.as_slice(), |x| (quat::rot(&Vector4::from_column_slice(x)).transpose() * v).as_slice().to_vec());
        close(&dm(&quat::drot_t_dq(&q, &v)), &num, "dR^Tv/dq")?;
    }

    #[test]
    fn rotation_vector_jacobian(t in prop::array::uniform3(-1.5f64..1.5), small in any::<bool>()) {
        let t = if small { v3(t) * 1e-7 } else { v3(t) };
        let num = numeric(t.as_slice(), |x| quat::from_rotvec(&Vector3::from_column_slice(x)).as_slice().to_vec());
        close(&dm(&quat::drotvec(&t)), &num, "dq(theta)/dtheta")?;
        let back = quat::to_rotvec(&quat::from_rotvec(&t));
        prop_assert!((back - t).norm() < 1e-9);
    }

    #[test]
    fn motion_model_jacobians(
        r in prop::array::uniform3(-2.0f64..2.0),
        q in prop::array::uniform4(-1.0f64..1.0),
        v in prop::array::uniform3(-1.0f64..1.0),
        w in prop::array::uniform3(-2.0f64..2.0),
        n in prop::array::uniform6(-0.3f64..0.3),
        dt in 0.01f64..0.1,
    ) {
        let q = unit_quat(q);
        let mut xv = motion::CameraState::zeros();
        xv.fixed_rows_mut::<3>(0).copy_from(&v3(r));
        xv.fixed_rows_mut::<4>(3).copy_from(&q);
        xv.fixed_rows_mut::<3>(7).copy_from(&v3(v));
        xv.fixed_rows_mut::<3>(10).copy_from(&v3(w));
        let n = SVector::<f64, 6>::from_column_slice(&n);
        let (_, f, g) = motion::constant_velocity(&xv, &n, dt);
        let num = numeric(xv.as_slice(), |x| motion::constant_velocity(&motion::CameraState::from_column_slice(x), &n, dt).0.as_slice().to_vec());
        close(&dm(&f), &num, "dfv/dxv")?;
        let num = numeric(n.as_slice(), |x| motion::constant_velocity(&xv, &SVector::from_column_slice(x), dt).0.as_slice().to_vec());
        close(&dm(&g), &num, "dfv/dn")?;
        let u = n * 0.2;
        let (_, f, g) = motion::control(&xv, &u, dt);
        let num = numeric(xv.as_slice(), |x| motion::control(&motion::CameraState::from_column_slice(x), &u, dt).0.as_slice().to_vec());
        close(&dm(&f), &num, "dfc/dxv")?;
        let num = numeric(u.as_slice(), |x| motion::control(&xv, &SVector::from_column_slice(x), dt).0.as_slice().to_vec());
        close(&dm(&g), &num, "dfc/du")?;
        // Anchored to the plan: the control model pulled towards a planned position.
        let anchor = slam::PlanAnchor {
            position: v3(r) + v3(v) * dt,
            deviation_std: Vector3::new(0.005, 0.004, 0.0015),
            correlation_time: 0.3,
        };
        let (_, f, g, qw) = motion::anchored(&xv, &u, dt, &anchor);
        let num = numeric(xv.as_slice(), |x| motion::anchored(&motion::CameraState::from_column_slice(x), &u, dt, &anchor).0.as_slice().to_vec());
        close(&dm(&f), &num, "dfa/dxv")?;
        let num = numeric(u.as_slice(), |x| motion::anchored(&xv, &SVector::from_column_slice(x), dt, &anchor).0.as_slice().to_vec());
        close(&dm(&g), &num, "dfa/du")?;
        // The deviation noise enters the position and (divided by dt) the velocity, and is
        // positive semi-definite.
        prop_assert!(qw.symmetric_eigenvalues().iter().all(|e| *e > -1e-15));
    }

    #[test]
    fn measurement_jacobians(
        r in prop::array::uniform3(-0.3f64..0.3),
        q in prop::array::uniform4(-0.2f64..0.2),
        anchor in prop::array::uniform3(-0.3f64..0.3),
        ray in prop::array::uniform2(-0.4f64..0.4),
        rho in 0.2f64..2.0,
    ) {
        let cam = lens_camera();
        let q = unit_quat(q);
        let r = v3(r);
        // A ray in front of the camera: build the feature through `initialise` from a pixel.
        let px = cam.project(&Vector3::new(ray[0], ray[1], 1.0)).expect("in front");
        let a = v3(anchor);
        let (y, dyr, dyq, dypx) = feature::initialise(&cam, &a, &q, px, rho).expect("invertible");
        let num = numeric(a.as_slice(), |x| feature::initialise(&cam, &Vector3::from_column_slice(x), &q, px, rho).expect("ok").0.as_slice().to_vec());
        close(&dm(&dyr), &num, "dy/dr (init)")?;
        let num = numeric(q.as_slice(), |x| feature::initialise(&cam, &a, &Vector4::from_column_slice(x), px, rho).expect("ok").0.as_slice().to_vec());
        close(&dm(&dyq), &num, "dy/dq (init)")?;
        let num = numeric(px.as_slice(), |x| feature::initialise(&cam, &a, &q, Vector2::from_column_slice(x), rho).expect("ok").0.as_slice().to_vec());
        close(&dm(&dypx), &num, "dy/dpx (init)")?;

        let (pc, dr, dq, dy) = feature::camera_point_inverse_depth(&r, &q, &y);
        let f = |r: &Vector3<f64>, q: &Vector4<f64>, y: &feature::InverseDepth| feature::camera_point_inverse_depth(r, q, y).0.as_slice().to_vec();
        close(&dm(&dr), &numeric(r.as_slice(), |x| f(&Vector3::from_column_slice(x), &q, &y)), "dhc/dr")?;
        close(&dm(&dq), &numeric(q.as_slice(), |x| f(&r, &Vector4::from_column_slice(x), &y)), "dhc/dq")?;
        close(&dm(&dy), &numeric(y.as_slice(), |x| f(&r, &q, &feature::InverseDepth::from_column_slice(x))), "dhc/dy")?;

        let p = feature::inverse_depth_to_point(&y);
        let (_, dr, dq, dp) = feature::camera_point_xyz(&r, &q, &p);
        let g = |r: &Vector3<f64>, q: &Vector4<f64>, p: &Vector3<f64>| feature::camera_point_xyz(r, q, p).0.as_slice().to_vec();
        close(&dm(&dr), &numeric(r.as_slice(), |x| g(&Vector3::from_column_slice(x), &q, &p)), "dxyz/dr")?;
        close(&dm(&dq), &numeric(q.as_slice(), |x| g(&r, &Vector4::from_column_slice(x), &p)), "dxyz/dq")?;
        close(&dm(&dp), &numeric(p.as_slice(), |x| g(&r, &q, &Vector3::from_column_slice(x))), "dxyz/dp")?;

        if let Some((_, jp)) = feature::project(&cam, &pc) {
            let num = numeric(pc.as_slice(), |x| feature::project(&cam, &Vector3::from_column_slice(x)).expect("front").0.as_slice().to_vec());
            close(&dm(&jp), &num, "dpx/dpc (distorted)")?;
        }
        let (xyz, jx) = feature::to_xyz(&y);
        prop_assert!((xyz - p).norm() < 1e-12);
        let num = numeric(y.as_slice(), |x| feature::to_xyz(&feature::InverseDepth::from_column_slice(x)).0.as_slice().to_vec());
        close(&dm(&jx), &num, "d xyz / d inverse depth")?;
    }
}

/// The conversion threshold behaves as Civera's index: a far, unconstrained feature is
/// nonlinear; a close, well-measured one is linear.
#[test]
fn linearity_index_orders_features() {
    let y = feature::InverseDepth::from_column_slice(&[0.0, 0.0, 0.0, 0.3, 0.1, 0.5]);
    let r = Vector3::new(0.1, 0.0, 0.0);
    let uncertain = feature::linearity_index(&y, &r, 0.25);
    let certain = feature::linearity_index(&y, &r, 0.005);
    assert!(uncertain > 0.1, "{uncertain}");
    assert!(certain < 0.1, "{certain}");
    assert!((uncertain / certain - 50.0).abs() < 1e-9);
}
