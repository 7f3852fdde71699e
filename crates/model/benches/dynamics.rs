//! Benchmarks of the per-call rigid-body algorithms on the HRP-2-class model
//! (`cargo bench -p walkvision-model --bench dynamics`).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use model::*;
use nalgebra::{DVector, Matrix6xX};

fn setup() -> (Model, DVector<f64>, DVector<f64>, DVector<f64>) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let mut m = Model::from_urdf_file(dir.join("hrp2.urdf"), RootJoint::FreeFlyer).unwrap();
    model::posture::Armature::from_file(dir.join("armature.toml"))
        .unwrap()
        .apply(&mut m)
        .unwrap();
    let q = model::posture::Posture::from_file(dir.join("half_sitting.toml"))
        .unwrap()
        .configuration(&m)
        .unwrap();
    let v = DVector::from_fn(m.nv, |i, _| 0.1 * ((i as f64) * 0.7).sin());
    let a = DVector::from_fn(m.nv, |i, _| 0.2 * ((i as f64) * 1.3).cos());
    (m, q, v, a)
}

fn bench(c: &mut Criterion) {
    let (m, q, v, a) = setup();
    let mut d = Data::new(&m);
    let tau = rnea(&m, &mut d, &q, &v, &a).clone();
    let frame = m.frame_id("r_sole").unwrap();
    let mut jac = Matrix6xX::zeros(m.nv);
    c.bench_function("forward_kinematics", |b| {
        b.iter(|| forward_kinematics(&m, &mut d, black_box(&q)))
    });
    c.bench_function("rnea", |b| {
        b.iter(|| {
            rnea(&m, &mut d, black_box(&q), &v, &a);
        })
    });
    c.bench_function("crba", |b| {
        b.iter(|| {
            crba(&m, &mut d, black_box(&q));
        })
    });
    c.bench_function("aba", |b| {
        b.iter(|| {
            aba(&m, &mut d, black_box(&q), &v, &tau, None);
        })
    });
    c.bench_function("com_and_com_jacobian", |b| {
        b.iter(|| {
            jacobian_center_of_mass(&m, &mut d, black_box(&q));
        })
    });
    c.bench_function("frame_jacobian_r_sole", |b| {
        b.iter(|| {
            compute_frame_jacobian(
                &m,
                &mut d,
                black_box(&q),
                frame,
                ReferenceFrame::LocalWorldAligned,
                &mut jac,
            )
        })
    });
    c.bench_function("multibody_zmp", |b| {
        b.iter(|| multibody_zmp(&m, &mut d, black_box(&q), &v, &a, 0.0))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
