//! The stack of the performance goal: feet (2 x 6-D), CoM x/y, waist orientation,
//! gaze, right gripper 6-D and the posture of every joint on HRP-2 (36 DOF); one tick,
//! kinematics and Jacobians included.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

#[path = "../tests/common/mod.rs"]
mod common;

fn bench(c: &mut Criterion) {
    let (model, q0) = common::hrp2();
    let (mut stack, _) = common::six_task_stack(&model, &q0, sot::StackParams::default());
    let dt = 0.005;
    c.bench_function("sot_tick_hrp2_6_tasks", |b| {
        b.iter(|| {
            let v = stack.tick(&model, black_box(&q0), dt).expect("tick");
            black_box(v[0]);
        })
    });
    let mut data = model::Data::new(&model);
    c.bench_function("kinematics_only_hrp2", |b| {
        b.iter(|| {
            model::jacobian_center_of_mass(&model, &mut data, black_box(&q0));
            black_box(data.com.x);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
