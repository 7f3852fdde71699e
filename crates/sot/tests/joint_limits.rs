//! Joint limits are never crossed: a long run with targets that pull the arms, the head and
//! the legs beyond their ranges, and joint velocities within their limits.

mod common;

use model::Se3;
use nalgebra::{DVector, Vector2, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use sot::{FeatureKind, StackParams};

#[test]
fn joint_limits_never_crossed_over_a_long_random_run() {
    let (model, q0) = common::hrp2();
    let params = StackParams {
        velocity_scale: 0.5,
        ..StackParams::default()
    };
    let (mut stack, ids) = common::six_task_stack(&model, &q0, params);
    let mut rng = SmallRng::seed_from_u64(12);
    let mut q = q0.clone();
    let mut q_next = q.clone();
    let dt = 0.005;
    let mut locked_ticks = 0;
    let mut worst = f64::INFINITY;
    for k in 0..3000 {
        if k % 100 == 0 {
            // New far-away targets: the gripper up to 1.5 m away, the gaze point anywhere
            // ahead, the CoM up to 10 cm off, the posture at random angles beyond the range.
            let t = stack.task_mut(ids.gripper).unwrap();
            if let FeatureKind::FramePose { target, .. } = t.feature_mut().kind_mut() {
                *target = Se3::new(
                    *nalgebra::Rotation3::from_scaled_axis(Vector3::new(
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                    ))
                    .matrix(),
                    Vector3::new(
                        rng.random_range(-0.5..1.5),
                        rng.random_range(-1.5..0.5),
                        rng.random_range(-0.5..2.0),
                    ),
                );
            }
            let t = stack.task_mut(ids.gaze).unwrap();
            if let FeatureKind::VisualPoint { target, .. } = t.feature_mut().kind_mut() {
                *target = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            }
            let t = stack.task_mut(ids.com).unwrap();
            if let FeatureKind::Com { target } = t.feature_mut().kind_mut() {
                target.x = rng.random_range(-0.1..0.1);
                target.y = rng.random_range(-0.1..0.1);
            }
            let t = stack.task_mut(ids.posture).unwrap();
            if let FeatureKind::Posture { target, .. } = t.feature_mut().kind_mut() {
                for x in target.iter_mut() {
                    *x = rng.random_range(-3.0..3.0);
                }
            }
        }
        let v = match stack.tick(&model, &q, dt) {
            Ok(v) => v.clone(),
            // The gaze point may pass behind the camera: drop that task then.
            Err(sot::SotError::PointBehindCamera { .. }) => {
                stack.remove(ids.gaze).unwrap();
                stack.tick(&model, &q, dt).unwrap().clone()
            }
            Err(e) => panic!("{e}"),
        };
        if stack.last_report().locked > 0 {
            locked_ticks += 1;
        }
        model.integrate(&q, &v, dt, &mut q_next);
        std::mem::swap(&mut q, &mut q_next);
        for j in 1..model.njoints {
            if !matches!(model.kinds[j], model::JointKind::Revolute { .. }) {
                continue;
            }
            let (iq, iv) = (model.idx_q[j], model.idx_v[j]);
            let (lo, hi) = (
                model.lower_position_limit[iq],
                model.upper_position_limit[iq],
            );
            assert!(
                q[iq] >= lo - 1e-9 && q[iq] <= hi + 1e-9,
                "tick {k}: {} = {} outside [{lo}, {hi}]",
                model.names[j],
                q[iq]
            );
            assert!(
                v[iv].abs() <= 0.5 * model.velocity_limit[iv] + 1e-9,
                "tick {k}: {} too fast",
                model.names[j]
            );
            worst = worst.min(q[iq] - lo).min(hi - q[iq]);
        }
    }
    // The run really pushed joints onto their limits.
    assert!(
        locked_ticks > 100,
        "only {locked_ticks} ticks with a locked joint"
    );
    assert!(worst < 1e-6, "no joint reached a limit (closest {worst})");
    let _ = DVector::<f64>::zeros(0);
}

/// With the limits far away the locks never engage and the top tasks are met exactly.
#[test]
fn limits_inactive_at_half_sitting() {
    let (model, q0) = common::hrp2();
    let (mut stack, ids) = common::six_task_stack(&model, &q0, StackParams::default());
    let v = stack.tick(&model, &q0, 0.005).unwrap().clone();
    assert_eq!(stack.last_report().locked, 0);
    assert_eq!(stack.last_report().solves, 1);
    let feet = stack.task(ids.left).unwrap();
    assert!((feet.jacobian() * &v - feet.reference()).amax() < 1e-10);
}
