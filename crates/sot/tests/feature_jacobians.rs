//! Every feature's Jacobian against central differences of its error on HRP-2, at random
//! configurations around half-sitting, random velocity directions and random targets.

mod common;

use model::{Data, Model, Se3, jacobian_center_of_mass};
use nalgebra::{DMatrix, DVector, Rotation3, Vector2, Vector3};
use proptest::prelude::*;
use sot::Feature;

fn eval(
    f: &mut Feature,
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
) -> (DVector<f64>, DMatrix<f64>) {
    jacobian_center_of_mass(model, data, q);
    let mut e = DVector::zeros(f.dim());
    let mut j = DMatrix::zeros(f.dim(), model.nv);
    f.compute(model, data, q, "test", &mut e, &mut j).unwrap();
    (e, j)
}

fn check(
    f: &mut Feature,
    model: &Model,
    q: &DVector<f64>,
    v: &DVector<f64>,
) -> Result<(), TestCaseError> {
    let mut data = Data::new(model);
    let (_, j) = eval(f, model, &mut data, q);
    let h = 1e-6;
    let mut qp = q.clone();
    let mut qm = q.clone();
    model.integrate(q, v, h, &mut qp);
    model.integrate(q, v, -h, &mut qm);
    let (ep, _) = eval(f, model, &mut data, &qp);
    let (em, _) = eval(f, model, &mut data, &qm);
    let fd = (ep - em) / (2.0 * h);
    let an = &j * v;
    let err = (&fd - &an).amax();
    prop_assert!(
        err < 1e-6 * (1.0 + an.amax()),
        "J v = {an}, finite differences {fd}"
    );
    Ok(())
}

fn rot(a: &[f64]) -> nalgebra::Matrix3<f64> {
    *Rotation3::from_scaled_axis(Vector3::new(a[0], a[1], a[2])).matrix()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn feature_jacobians_match_finite_differences(
        dq in proptest::collection::vec(-0.3f64..0.3, 36),
        vel in proptest::collection::vec(-1.0f64..1.0, 36),
        t in proptest::collection::vec(-0.8f64..0.8, 9),
    ) {
        let (model, q0) = common::hrp2();
        let mut q = q0.clone();
        let mut dv = DVector::from_vec(dq);
        dv.rows_mut(0, 6).scale_mut(0.5);
        model.integrate(&q0, &dv, 1.0, &mut q);
        let v = DVector::from_vec(vel);
        let target = Se3::new(rot(&t[0..3]), Vector3::new(t[3], t[4], t[5] + 0.5));
        let mut feats = vec![
            Feature::frame_pose(&model, "r_gripper", target).unwrap(),
            Feature::frame_pose(&model, "l_sole", target).unwrap(),
            Feature::position(&model, "r_gripper", target.trans).unwrap(),
            Feature::orientation(&model, "BODY", target.rot).unwrap(),
            Feature::orientation(&model, "camera_left", target.rot).unwrap(),
            Feature::com(&model, target.trans).unwrap(),
            Feature::posture(&model, &["RARM_JOINT0", "LLEG_JOINT3", "HEAD_JOINT1"], &q0).unwrap(),
        ];
        // A point 1-2 m in front of the left camera, off-centre.
        let mut data = Data::new(&model);
        jacobian_center_of_mass(&model, &mut data, &q);
        let cam = model::frame_placement(&model, &data, model.frame_id("camera_left").unwrap());
        let p = cam.act_point(&Vector3::new(1.5 + t[6], 0.3 * t[7], 0.3 * t[8]));
        feats.push(Feature::visual_point(&model, "camera_left", p, Vector2::new(t[7], t[8])).unwrap());
        for f in &mut feats {
            check(f, &model, &q, &v)?;
        }
    }
}
