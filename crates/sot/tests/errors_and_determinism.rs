//! Bad inputs give errors naming the culprit; the same inputs give bit-identical outputs;
//! the adaptive gain has the values and slope of its definition.

mod common;

use model::Se3;
use nalgebra::{DMatrix, DVector, Vector3};
use sot::{Feature, Gain, HierarchicalSolver, SolverParams, SotError, StackParams, Task};

#[test]
fn bad_inputs_are_named() {
    let (model, q0) = common::hrp2();
    let e = Feature::frame_pose(&model, "no_such_frame", Se3::identity()).unwrap_err();
    assert!(e.to_string().contains("no_such_frame"), "{e}");
    let e = Feature::posture(&model, &["RARM_JOINT0", "ELBOW_X"], &q0).unwrap_err();
    assert!(e.to_string().contains("ELBOW_X"), "{e}");
    let e = Feature::com(&model, Vector3::new(0.0, f64::NAN, 0.0)).unwrap_err();
    assert!(matches!(e, SotError::NonFinite { index: 1, .. }), "{e}");
    let f = Feature::com(&model, Vector3::zeros()).unwrap();
    let e = Task::with_rows("com", f.clone(), Gain::Constant(1.0), &[0, 3]).unwrap_err();
    assert!(e.to_string().contains("row 3"), "{e}");
    let e = Task::new("com", f.clone(), Gain::Constant(-1.0)).unwrap_err();
    assert!(e.to_string().contains("-1"), "{e}");
    let e = Task::new(
        "com",
        f,
        Gain::Adaptive {
            at_zero: 1.0,
            at_infinity: 2.0,
            slope_at_zero: 1.0,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("gain at zero"), "{e}");

    let (mut stack, _) = common::six_task_stack(&model, &q0, StackParams::default());
    let mut q = q0.clone();
    q[10] = f64::INFINITY;
    let e = stack.tick(&model, &q, 0.005).unwrap_err();
    assert!(
        matches!(
            e,
            SotError::NonFinite {
                name: "q",
                index: 10,
                ..
            }
        ),
        "{e}"
    );
    let e = stack.tick(&model, &DVector::zeros(3), 0.005).unwrap_err();
    assert!(e.to_string().contains("size 3"), "{e}");
    let e = stack.tick(&model, &q0, 0.0).unwrap_err();
    assert!(e.to_string().contains("dt"), "{e}");

    let mut s = HierarchicalSolver::new(4, 2, SolverParams::default()).unwrap();
    let e = s
        .add_level(&DMatrix::zeros(3, 4), &DVector::zeros(3))
        .unwrap_err();
    assert!(e.to_string().contains("level rows"), "{e}");
    let e = HierarchicalSolver::new(
        4,
        2,
        SolverParams {
            rank_threshold: 0.0,
            damping: 0.0,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("rank_threshold"), "{e}");
}

#[test]
fn same_inputs_same_bits() {
    let (model, q0) = common::hrp2();
    let run = || {
        let (mut stack, ids) = common::six_task_stack(&model, &q0, StackParams::default());
        let mut q = q0.clone();
        let mut qn = q0.clone();
        for k in 0..300 {
            if k == 100 {
                stack.remove(ids.gripper).unwrap();
            }
            let v = stack.tick(&model, &q, 0.005).unwrap();
            model.integrate(&q, v, 0.005, &mut qn);
            std::mem::swap(&mut q, &mut qn);
        }
        q
    };
    let a = run();
    let b = run();
    assert!(
        a.iter()
            .zip(b.iter())
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
}

#[test]
fn adaptive_gain_matches_its_definition() {
    let g = Gain::Adaptive {
        at_zero: 10.0,
        at_infinity: 1.0,
        slope_at_zero: 30.0,
    };
    assert!((g.value(0.0) - 10.0).abs() < 1e-12);
    assert!((g.value(1e3) - 1.0).abs() < 1e-12);
    let h = 1e-7;
    let slope = (g.value(h) - g.value(0.0)) / h;
    assert!((slope + 30.0).abs() < 1e-4, "slope {slope}");
    // Monotone decreasing.
    let mut last = f64::INFINITY;
    for i in 0..100 {
        let v = g.value(i as f64 * 0.01);
        assert!(v <= last);
        last = v;
    }
}
