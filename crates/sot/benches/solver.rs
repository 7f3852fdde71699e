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
    stack.tick(&model, &q0, dt).expect("tick");
    eprintln!("tick report at q0: {:?}", stack.last_report());
    c.bench_function("sot_tick_hrp2_6_tasks", |b| {
        b.iter(|| {
            let v = stack.tick(&model, black_box(&q0), dt).expect("tick");
            black_box(v[0]);
        })
    });
    // The hierarchy alone, on the Jacobians and references of that tick.
    let (_, ids) = common::six_task_stack(&model, &q0, sot::StackParams::default());
    let levels: Vec<_> = [
        ids.left,
        ids.right,
        ids.com,
        ids.waist,
        ids.gaze,
        ids.gripper,
        ids.posture,
    ]
    .iter()
    .map(|&id| {
        let t = stack.task(id).expect("task");
        (t.jacobian().clone(), t.reference().clone())
    })
    .collect();
    let mut solver =
        sot::HierarchicalSolver::new(model.nv, 30, sot::SolverParams::default()).expect("solver");
    c.bench_function("solver_only_hrp2_7_levels", |b| {
        b.iter(|| {
            solver.reset();
            for (j, r) in &levels {
                solver.add_level(j, r).expect("level");
            }
            black_box(solver.qdot()[0]);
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

/// The shortest of many single ticks: the execution time without preemption, which the
/// criterion means above include on a loaded machine.
fn minimum_of_single_ticks(_c: &mut Criterion) {
    let (model, q0) = common::hrp2();
    let (mut stack, _) = common::six_task_stack(&model, &q0, sot::StackParams::default());
    let mut best = f64::INFINITY;
    let mut times = Vec::with_capacity(20000);
    for _ in 0..20000 {
        let t = std::time::Instant::now();
        let v = stack.tick(&model, black_box(&q0), 0.005).expect("tick");
        black_box(v[0]);
        let e = t.elapsed().as_secs_f64();
        best = best.min(e);
        times.push(e);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "sot_tick_hrp2_6_tasks single ticks: min {:.1} us, 10th percentile {:.1} us, median {:.1} us",
        best * 1e6,
        times[times.len() / 10] * 1e6,
        times[times.len() / 2] * 1e6
    );
}

criterion_group!(benches, bench, minimum_of_single_ticks);
criterion_main!(benches);
