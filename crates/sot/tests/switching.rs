//! Smooth insertion and removal: the largest joint-velocity change between two ticks at a
//! switch, with and without the Mansard-Chaumette blending, and the tasks above the
//! switched one undisturbed.

mod common;

use sot::{StackParams, TaskId};

struct Run {
    /// Largest `|v_k - v_{k-1}|_inf` over the ticks right after the two switches.
    switch_jump: f64,
    /// Largest change between two ticks away from the switches.
    steady_jump: f64,
    /// Largest feet error `|J v - e'*|` over the run.
    feet_residual: f64,
}

fn run(smoothing: Option<f64>) -> Run {
    let (model, q0) = common::hrp2();
    let params = StackParams {
        smoothing_rate: smoothing,
        ..StackParams::default()
    };
    let (mut stack, ids) = common::six_task_stack(&model, &q0, params);
    // The gripper task starts out of the stack.
    stack.remove(ids.gripper).unwrap();
    stack.reset_history();
    let (insert_at, remove_at) = (100, 300);
    let dt = 0.005;
    let mut q = q0.clone();
    let mut qn = q.clone();
    let mut prev: Option<nalgebra::DVector<f64>> = None;
    let mut out = Run {
        switch_jump: 0.0,
        steady_jump: 0.0,
        feet_residual: 0.0,
    };
    for k in 0..500 {
        if k == insert_at {
            stack.insert(ids.gripper).unwrap();
        }
        if k == remove_at {
            stack.remove(ids.gripper).unwrap();
        }
        let v = stack.tick(&model, &q, dt).unwrap().clone();
        for id in [ids.left, ids.right] {
            out.feet_residual = out.feet_residual.max(residual(&stack, id, &v));
        }
        if let Some(p) = &prev {
            let jump = (&v - p).amax();
            let near = |s: usize| k >= s && k < s + 3;
            if near(insert_at) || near(remove_at) {
                out.switch_jump = out.switch_jump.max(jump);
            } else if k > 20 {
                out.steady_jump = out.steady_jump.max(jump);
            }
        }
        prev = Some(v.clone());
        model.integrate(&q, &v, dt, &mut qn);
        std::mem::swap(&mut q, &mut qn);
    }
    out
}

fn residual(stack: &sot::Stack, id: TaskId, v: &nalgebra::DVector<f64>) -> f64 {
    let t = stack.task(id).unwrap();
    (t.jacobian() * v - t.reference()).amax()
}

#[test]
fn switching_is_smooth_and_keeps_the_feet() {
    let smooth = run(Some(10.0));
    let abrupt = run(None);
    eprintln!(
        "largest joint-velocity change at a switch: smoothed {:.3e} rad/s, abrupt {:.3e} rad/s \
         (away from switches: {:.3e} / {:.3e}); feet residual {:.1e} / {:.1e}",
        smooth.switch_jump,
        abrupt.switch_jump,
        smooth.steady_jump,
        abrupt.steady_jump,
        smooth.feet_residual,
        abrupt.feet_residual
    );
    assert!(
        abrupt.switch_jump > 0.05,
        "the abrupt switch must jump ({})",
        abrupt.switch_jump
    );
    assert!(
        smooth.switch_jump < 0.1 * abrupt.switch_jump,
        "smoothed {} vs abrupt {}",
        smooth.switch_jump,
        abrupt.switch_jump
    );
    // The smoothed switch is no rougher than the motion elsewhere (within a factor 2).
    assert!(smooth.switch_jump <= 2.0 * smooth.steady_jump.max(1e-4));
    // The feet (top priority) are met at every tick, blends included.
    assert!(
        smooth.feet_residual < 1e-9,
        "feet residual {}",
        smooth.feet_residual
    );
}
