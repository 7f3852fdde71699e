//! A stack tick (six tasks on HRP-2, kinematics included), an insertion and a removal do
//! not allocate (counting global allocator).
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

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

#[test]
fn tick_insert_remove_do_not_allocate() {
    let (model, q0) = common::hrp2();
    let (mut stack, ids) = common::six_task_stack(&model, &q0, sot::StackParams::default());
    let mut q = q0.clone();
    let mut qn = q0.clone();
    let dt = 0.005;
    stack.tick(&model, &q, dt).unwrap();
    let before = allocations();
    for k in 0..200 {
        if k == 50 {
            stack.remove(ids.gripper).unwrap();
        }
        if k == 120 {
            stack.insert(ids.gripper).unwrap();
        }
        let v = stack.tick(&model, &q, dt).unwrap();
        model.integrate(&q, v, dt, &mut qn);
        std::mem::swap(&mut q, &mut qn);
    }
    assert_eq!(allocations() - before, 0, "the stack allocated per tick");
}

/// The ball tracker's per-tick calls (a state recorded, a detection mapped and fused, the
/// prediction, the latency report) do not allocate.
#[test]
fn ball_tracker_does_not_allocate() {
    use nalgebra::{Matrix3, Vector3};
    let (model, q0) = common::hrp2();
    let mut tracker =
        sot::perception::BallTracker::new(&model, "camera_left", Default::default()).unwrap();
    let cov = Matrix3::from_diagonal_element(1e-6);
    let p = Vector3::new(0.0, 0.1, 1.0);
    let mut q = q0.clone();
    for k in 0..10 {
        tracker.record_state(k as f64 * 0.005, &q).unwrap();
    }
    tracker.on_detection(&model, 0, 0.01, &p, &cov).unwrap();
    let mut sum = 0.0;
    let before = allocations();
    for k in 10..400 {
        let t = k as f64 * 0.005;
        q[7] = 0.01 * (t).sin();
        tracker.record_state(t, &q).unwrap();
        if k % 7 == 0 {
            tracker
                .on_detection(&model, k as u64, t - 0.03, &p, &cov)
                .unwrap();
        }
        sum += tracker.estimate(t).unwrap().position.x;
        tracker.command_sent(t + 0.001, |l| sum += l.latency());
    }
    assert_eq!(allocations() - before, 0, "the tracker allocated per tick");
    assert!(sum.is_finite());
}

/// A grasp controller's tick (gaze, neck, approach, finger) does not allocate.
#[test]
fn grasp_controller_does_not_allocate() {
    use nalgebra::{Matrix6, Vector3};
    let (model, q0) = common::hrp2();
    let (mut stack, _) = common::six_task_stack(&model, &q0, sot::StackParams::default());
    let mut ctrl =
        sot::GraspController::new(&model, &mut stack, &q0, sot::GraspParams::default()).unwrap();
    let mut q = q0.clone();
    let mut qn = q0.clone();
    let dt = 0.005;
    let mut tick = |k: usize, q: &nalgebra::DVector<f64>, stack: &mut sot::Stack| {
        let ball = sot::perception::BallEstimate {
            time: k as f64 * dt,
            position: Vector3::new(0.45, -0.22, 1.05),
            velocity: Vector3::new(0.0, 0.01, 0.0),
            covariance: Matrix6::identity() * 1e-6,
        };
        let input = sot::GraspInput {
            time: k as f64 * dt,
            dt,
            q,
            ball: Some(ball),
            walk_velocity: Vector3::zeros(),
            finger_angle: 0.4,
            finger_torque: 1.0,
            gripper_contact: k > 300,
            gripper_measured: None,
        };
        ctrl.tick(&model, stack, &input).unwrap().phase
    };
    tick(0, &q, &mut stack);
    let before = allocations();
    for k in 1..400 {
        tick(k, &q, &mut stack);
        let v = stack.tick(&model, &q, dt).unwrap();
        model.integrate(&q, v, dt, &mut qn);
        std::mem::swap(&mut q, &mut qn);
    }
    assert_eq!(
        allocations() - before,
        0,
        "the grasp controller allocated per tick"
    );
}
