//! Benchmarks of the pattern generator on the HRP-2 model:
//! - `tick/two_stage`: one full streaming tick (reference, both preview controllers, the
//!   whole-body realisation (leg IK + CoM refinement) of both stages, both multi-body ZMPs);
//!   target <= 20 µs;
//! - `tick/one_stage`: the same without the second stage;
//! - `gains`: the Riccati solution and the 320 preview gains; target <= 5 ms;
//! - `batch/straight_10`: the whole default 10-step walk (14.4 s of motion) with
//!   [`walk::generate`]; target >= 200x faster than real time (<= 72 ms).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use walk::{CartTable, PlanFrame, PlanSpec, PreviewGains, StepSpec, WalkGenerator, WalkParams};

fn hrp2() -> (model::Model, nalgebra::DVector<f64>) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let m = model::Model::from_urdf_file(dir.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)
        .expect("hrp2.urdf");
    let q0 = model::posture::Posture::from_file(dir.join("half_sitting.toml"))
        .expect("posture")
        .configuration(&m)
        .expect("posture");
    (m, q0)
}

fn bench_tick(c: &mut Criterion, name: &str, two_stage: bool) {
    let (m, q0) = hrp2();
    let p = WalkParams {
        two_stage,
        step_capacity: 200_000,
        ..WalkParams::default()
    };
    let mut g = WalkGenerator::new(&m, &p, &PlanSpec::straight(4, 0.2, 0.21), &q0).unwrap();
    // walk on forever: keep appending steps well ahead of the preview window
    // (the plan ends with a left step, so the next foot is the right one)
    let ahead = [
        StepSpec::new(0.2, -0.21, 0.0),
        StepSpec::new(0.2, 0.21, 0.0),
    ];
    c.bench_function(name, |b| {
        b.iter(|| {
            if g.timeline().end_tick() < g.next_index() + g.lag() + 400 {
                g.append_steps(&ahead, PlanFrame::Relative).unwrap();
            }
            black_box(g.tick().unwrap().is_some())
        })
    });
}

fn benches(c: &mut Criterion) {
    bench_tick(c, "tick/two_stage", true);
    bench_tick(c, "tick/one_stage", false);
    c.bench_function("gains", |b| {
        b.iter(|| {
            PreviewGains::compute(
                CartTable::new(0.005, black_box(0.8078), 9.81),
                1.0,
                1e-6,
                320,
            )
            .unwrap()
        })
    });
    let (m, q0) = hrp2();
    let p = WalkParams::default();
    let plan = PlanSpec::straight(10, 0.2, 0.21);
    let mut group = c.benchmark_group("batch");
    group.sample_size(10);
    group.bench_function("straight_10", |b| {
        b.iter(|| {
            walk::generate(&m, &p, black_box(&plan), &q0)
                .unwrap()
                .samples
                .len()
        })
    });
    group.finish();
}

criterion_group!(walk_benches, benches);
criterion_main!(walk_benches);
