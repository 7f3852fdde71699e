//! Leg IK benchmarks: the analytical HRP-2 solve (target < 1 us) and the damped
//! least-squares fallback on the 5-DOF legs of the humanoid_b fixture.

#![allow(clippy::needless_range_loop)]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use model::ik::LegIk;
use model::urdf::RootJoint;
use model::{Model, Se3};
use nalgebra::{Rotation3, Vector3};

fn load(rel: &str) -> Model {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel);
    Model::from_urdf_file(&p, RootJoint::FreeFlyer).expect("model")
}

fn bench_leg_ik(c: &mut Criterion) {
    let hrp2 = load("../../robots/hrp2/hrp2.urdf");
    let ik = LegIk::new(&hrp2, "RLEG_JOINT0", "r_sole").expect("leg");
    let waist = Se3::new(
        *Rotation3::from_euler_angles(0.02, -0.05, 0.1).matrix(),
        Vector3::new(0.1, -0.05, 0.64),
    );
    let q_ref = [0.1, -0.05, -0.5, 0.95, -0.45, 0.04];
    let sole = waist.mul(&ik.foot_in_waist(&q_ref));
    let mut q = [0.0; 6];
    c.bench_function("leg_ik_hrp2_analytical", |b| {
        b.iter(|| {
            ik.solve(black_box(&waist), black_box(&sole), &mut q)
                .expect("solve");
            black_box(&q);
        })
    });

    let hb = load("tests/fixtures/humanoid_b.urdf");
    let ik_b = LegIk::new(&hb, "r_hip_pitch", "right_sole").expect("leg");
    let qb_ref = [-0.5, 0.05, 0.1, 0.9, -0.4];
    let sole_b = waist.mul(&ik_b.foot_in_waist(&qb_ref));
    // Warm start 0.05 rad off, as when tracking a trajectory at 200 Hz.
    let guess = [-0.45, 0.0, 0.15, 0.85, -0.35];
    c.bench_function("leg_ik_5dof_least_squares_warm", |b| {
        b.iter(|| {
            let mut qb = guess;
            ik_b.solve(black_box(&waist), black_box(&sole_b), &mut qb)
                .expect("solve");
            black_box(&qb);
        })
    });
}

criterion_group!(benches, bench_leg_ik);
criterion_main!(benches);
