//! Benchmarks of the pattern generator on the HRP-2 model:
//! - `tick/stages_S`, S = 1 ..= 4: one full streaming tick with S preview stages
//!   (reference, S preview controllers, the whole-body realisation (leg IK + CoM
//!   refinement) and the multi-body ZMP of every stage); target <= 20 µs for the default
//!   number of stages;
//! - `zmp_error/stages_S` (printed, not timed): the default walk's largest multi-body ZMP
//!   error against the reference, x and y, with S stages;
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

fn bench_tick(c: &mut Criterion, stages: usize) {
    let (m, q0) = hrp2();
    let name = format!("tick/stages_{stages}");
    let name = name.as_str();
    let p = WalkParams {
        stages,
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
    for stages in 1..=4 {
        bench_tick(c, stages);
    }
    // the accuracy each number of stages buys, on the default walk
    let (m, q0) = hrp2();
    for stages in 1..=4 {
        let p = WalkParams {
            stages,
            ..WalkParams::default()
        };
        let w = walk::generate(&m, &p, &PlanSpec::straight(10, 0.2, 0.21), &q0).unwrap();
        let (mut ex, mut ey) = (0.0f64, 0.0f64);
        for k in &w.samples {
            let e = k.zmp - k.zmp_ref;
            ex = ex.max(e.x.abs());
            ey = ey.max(e.y.abs());
        }
        println!(
            "zmp_error/stages_{stages}: max |multi-body ZMP - reference| x {:.2} mm, y {:.2} mm",
            ex * 1e3,
            ey * 1e3
        );
    }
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
