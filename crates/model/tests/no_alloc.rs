//! The per-call algorithms do not allocate after `Data::new` (counting global allocator).
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use model::*;
use nalgebra::Matrix6xX;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn algorithms_do_not_allocate() {
    let m = common::hrp2(true);
    let (q, v, a) = common::random_state(&m, 3);
    let mut d = Data::new(&m);
    let tau = rnea(&m, &mut d, &q, &v, &a).clone();
    let fext = vec![Force::zero(); m.njoints];
    let mut jac = Matrix6xX::zeros(m.nv);
    let frame = m.frame_id("r_sole").unwrap();
    let mut q_out = q.clone();
    let before = ALLOCS.load(Ordering::SeqCst);
    forward_kinematics(&m, &mut d, &q);
    forward_kinematics_va(&m, &mut d, &q, &v, &a);
    update_frame_placements(&m, &mut d);
    compute_joint_jacobians(&m, &mut d, &q);
    frame_jacobian(&m, &d, frame, ReferenceFrame::Local, &mut jac);
    compute_frame_jacobian(
        &m,
        &mut d,
        &q,
        frame,
        ReferenceFrame::LocalWorldAligned,
        &mut jac,
    );
    center_of_mass_va(&m, &mut d, &q, &v, &a);
    jacobian_center_of_mass(&m, &mut d, &q);
    rnea(&m, &mut d, &q, &v, &a);
    rnea_ext(&m, &mut d, &q, &v, &a, &fext);
    nonlinear_effects(&m, &mut d, &q, &v);
    gravity_torques(&m, &mut d, &q);
    crba(&m, &mut d, &q);
    aba(&m, &mut d, &q, &v, &tau, Some(&fext));
    centroidal_momentum_rate(&m, &mut d, &q, &v, &a);
    ccrba(&m, &mut d, &q);
    let _ = multibody_zmp(&m, &mut d, &q, &v, &a, 0.0);
    m.integrate(&q, &v, 0.001, &mut q_out);
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "allocations in per-call algorithms");
}
