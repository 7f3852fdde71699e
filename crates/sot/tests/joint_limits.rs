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

/// A joint whose acceleration is bounded, pulled fast at its position limit, is braked in
/// time: the velocity never changes by more than the bound allows in a tick (20 % more on
/// the tick it lands) and the joint stops at the limit (with only the limit's velocity damper, the damper's bound fell
/// below the velocity faster than the acceleration bound could follow and the elbow
/// stopped within a tick: 0.56-0.69 rad/s jumps in the grasp while walking).
#[test]
fn an_acceleration_bounded_joint_brakes_before_its_position_limit() {
    let (model, q0) = common::hrp2();
    let elbow = model.joint_id("RARM_JOINT3").unwrap();
    let (iq, iv) = (model.idx_q[elbow], model.idx_v[elbow]);
    let upper = model.upper_position_limit[iq];
    for accel in [1.4, 3.0, 8.0] {
        let mut stack = sot::Stack::new(&model, StackParams::default()).unwrap();
        let names = ["RARM_JOINT3"];
        let t = sot::Task::new(
            "elbow",
            sot::Feature::posture(&model, &names, &q0).unwrap(),
            sot::Gain::Constant(10.0),
        )
        .unwrap();
        let id = stack.add_task(t, 0, true).unwrap();
        let mut limits = DVector::from_element(model.nv, f64::INFINITY);
        limits[iv] = accel;
        stack.set_acceleration_limits(&limits).unwrap();
        let dt = 0.005;
        let (mut q, mut q_next) = (q0.clone(), q0.clone());
        // At rest first (the acceleration bound applies from the second tick on), then the
        // elbow pulled 0.5 rad beyond its upper limit (straight arm) with a high gain.
        stack.tick(&model, &q, dt).unwrap();
        if let FeatureKind::Posture { target, .. } =
            stack.task_mut(id).unwrap().feature_mut().kind_mut()
        {
            target[0] = upper + 0.5;
        }
        let (mut v_prev, mut v_max, mut worst_change): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for k in 0..800 {
            let v = stack.tick(&model, &q, dt).unwrap().clone();
            let change = (v[iv] - v_prev).abs();
            worst_change = worst_change.max(change);
            // Within the bound, but for the last tick of the approach (the discrete
            // braking curve lands on the limit within 20 % of the bound).
            assert!(
                change <= 1.2 * accel * dt + 1e-9,
                "a = {accel}: tick {k}: the elbow's velocity changed by {change} ({v_prev} -> {})",
                v[iv]
            );
            v_prev = v[iv];
            v_max = v_max.max(v[iv]);
            model.integrate(&q, &v, dt, &mut q_next);
            std::mem::swap(&mut q, &mut q_next);
            assert!(
                q[iq] <= upper + 1e-9,
                "a = {accel}: tick {k}: past the limit"
            );
        }
        eprintln!(
            "a = {accel} rad/s^2: peak {v_max:.3} rad/s, largest change {worst_change:.4} rad/s \
             per tick, {:.2e} rad from the limit at the end",
            upper - q[iq]
        );
        // It did move fast, and it ended at the limit.
        assert!(v_max > 0.5, "peak speed {v_max}");
        assert!(upper - q[iq] < 1e-3, "stopped {} rad short", upper - q[iq]);
    }
}
