//! `LegIk::solve` does not allocate on success (counting global allocator).
#![allow(unsafe_code)]
#![allow(clippy::needless_range_loop)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;

use model::ik::{LegIk, LegIkMethod};
use model::urdf::RootJoint;
use model::{Model, Se3};
use nalgebra::{Matrix3, Rotation3, Vector3};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts calls on the current thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCS.with(|c| c.get())
}

fn load(rel: &str) -> Model {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel);
    Model::from_urdf_file(&p, RootJoint::FreeFlyer).expect("model")
}

#[test]
fn solve_does_not_allocate() {
    // Analytical (HRP-2) and least-squares (humanoid_b, 5 DOF) legs.
    let hrp2 = load("../../robots/hrp2/hrp2.urdf");
    let ik = LegIk::new(&hrp2, "RLEG_JOINT0", "r_sole").unwrap();
    assert_eq!(ik.method(), LegIkMethod::Analytical);
    let b = load("tests/fixtures/humanoid_b.urdf");
    let ik_b = LegIk::new(&b, "l_hip_pitch", "left_sole").unwrap();
    assert_eq!(ik_b.method(), LegIkMethod::DampedLeastSquares);

    let waist = Se3::new(
        *Rotation3::from_euler_angles(0.05, -0.1, 0.3).matrix(),
        Vector3::new(0.2, -0.1, 0.65),
    );
    let mut targets = Vec::new();
    let mut targets_b = Vec::new();
    for i in 0..50 {
        let s = i as f64 / 50.0;
        let q = [
            0.2 * s - 0.1,
            0.1 * s,
            -0.45 - 0.3 * s,
            0.87 + 0.4 * s,
            -0.42,
            0.05 * s,
        ];
        targets.push(waist.mul(&ik.foot_in_waist(&q)));
        let qb = [-0.4 - 0.2 * s, 0.1 * s, 0.1 - 0.2 * s, 0.8 + 0.3 * s, -0.4];
        targets_b.push((qb, waist.mul(&ik_b.foot_in_waist(&qb))));
    }
    let mut q = [0.0; 6];
    let before = allocations();
    let mut solved = 0;
    for t in &targets {
        ik.solve(&waist, t, &mut q).unwrap();
        solved += 1;
    }
    for (qb, t) in &targets_b {
        let mut g = [0.0; 5];
        for k in 0..5 {
            g[k] = qb[k] + 0.1;
        }
        ik_b.solve(&waist, t, &mut g).unwrap();
        solved += 1;
    }
    let after = allocations();
    assert_eq!(solved, 100);
    assert_eq!(
        after - before,
        0,
        "solve allocated {} times",
        after - before
    );
    // The counter works.
    let v = std::hint::black_box(vec![Matrix3::<f64>::identity(); 3]);
    assert!(allocations() > after, "{}", v.len());
}
