//! The grasp controllers (issue 12, item 4) on the kinematic HRP-2 standing in the stack:
//! gaze, neck-limit chest task, approach, closing, success check and retry, with the ball
//! perceived through the tracker (synthetic stereo detections with noise and latency).
//! The finger's contact is a small plant: the finger is blocked by the ball at 0.4 rad
//! when the grasp point is within 1.5 cm of the ball, with 2 N m of torque.

mod common;

/// Damping of the least squares (the reaching arm and the gaze pass near singularities).
const DAMPING: f64 = 0.02;

use model::{Data, Model, frame_placement};
use nalgebra::{DVector, Matrix3, Vector2, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use sot::feature::BODY_TO_OPTICAL;
use sot::grasp::{GraspFailure, GraspPhase};
use sot::perception::{BallTracker, TrackerParams};
use sot::{Feature, Gain, GraspController, GraspInput, GraspParams, Stack, StackParams, Task};

/// Feet 6-D (0), CoM x/y (1), waist attitude and height (2), the grasp's tasks, posture
/// (10): the walking stack's tasks at standstill.
fn standing_stack(model: &Model, q0: &DVector<f64>) -> (Stack, Vec<sot::TaskId>) {
    let mut data = Data::new(model);
    model::jacobian_center_of_mass(model, &mut data, q0);
    let place = |n: &str| frame_placement(model, &data, model.frame_id(n).unwrap());
    let params = StackParams {
        solver: sot::SolverParams {
            damping: DAMPING,
            ..sot::SolverParams::default()
        },
        ..StackParams::default()
    };
    let mut stack = Stack::new(model, params).unwrap();
    let g = Gain::Constant(200.0);
    let mut ids = Vec::new();
    for f in ["l_sole", "r_sole"] {
        ids.push(
            stack
                .add_task(
                    Task::new(f, Feature::frame_pose(model, f, place(f)).unwrap(), g).unwrap(),
                    0,
                    true,
                )
                .unwrap(),
        );
    }
    ids.push(
        stack
            .add_task(
                Task::with_rows("com", Feature::com(model, data.com).unwrap(), g, &[0, 1]).unwrap(),
                1,
                true,
            )
            .unwrap(),
    );
    stack
        .add_task(
            Task::new(
                "waist",
                Feature::orientation(model, "BODY", place("BODY").rot).unwrap(),
                g,
            )
            .unwrap(),
            2,
            true,
        )
        .unwrap();
    stack
        .add_task(
            Task::with_rows(
                "waist height",
                Feature::position(model, "BODY", place("BODY").trans).unwrap(),
                g,
                &[2],
            )
            .unwrap(),
            2,
            true,
        )
        .unwrap();
    let names = common::joint_names(model);
    let upper: Vec<&str> = names
        .iter()
        .map(String::as_str)
        .filter(|n| !n.contains("LEG"))
        .collect();
    stack
        .add_task(
            Task::new(
                "posture",
                Feature::posture(model, &upper, q0).unwrap(),
                Gain::Constant(2.0),
            )
            .unwrap(),
            10,
            true,
        )
        .unwrap();
    (stack, ids)
}

struct Outcome {
    phases: Vec<(f64, GraspPhase)>,
    failures: Vec<GraspFailure>,
    feet: f64,
    com: f64,
    gaze_error: f64,
    chest_used: bool,
    /// Largest deflection of a chest joint from its start (rad).
    chest_moved: f64,
    head_yaw_max: f64,
    jump_at_switch: f64,
    /// Largest joint-velocity change between two ticks away from the switches.
    jump_elsewhere: f64,
    held_distance: Option<f64>,
    /// While the pre-grasp point moved in: the largest distance of the grasp point from
    /// the approach line through its grasp target (m).
    off_line_max: f64,
    /// The closest the grasp point came to the pre-grasp point before moving in (m).
    pre_grasp_min: f64,
    /// Fastest rate of the finger's target (rad/s) before and past `close.touch_angle`
    /// (past the open angle when there is none).
    finger_rate_before: f64,
    finger_rate_past: f64,
}

/// Run the controller for `duration` s with the ball at `ball(t)`; `blocks(attempt)` says
/// whether the finger meets the ball on that attempt.
fn run(ball: impl Fn(f64) -> Vector3<f64>, duration: f64, blocks: impl Fn(u32) -> bool) -> Outcome {
    run_with(GraspParams::default(), ball, duration, blocks)
}

/// [`run`] with the given parameters.
fn run_with(
    params: GraspParams,
    ball: impl Fn(f64) -> Vector3<f64>,
    duration: f64,
    blocks: impl Fn(u32) -> bool,
) -> Outcome {
    let (model, q0) = common::hrp2();
    let (mut stack, ids) = standing_stack(&model, &q0);
    let approach = params.approach;
    let touch = params.close.touch_angle.unwrap_or(params.close.finger_open);
    let mut ctrl = GraspController::new(&model, &mut stack, &q0, params).expect("grasp");
    let mut tracker = BallTracker::new(&model, "camera_left", TrackerParams::default()).unwrap();
    let mut rng = SmallRng::seed_from_u64(11);
    let (mut data, mut q, mut qn) = (Data::new(&model), q0.clone(), q0.clone());
    let cam = model.frame_id("camera_left").unwrap();
    let grip = model.frame_id("r_gripper").unwrap();
    let head = model.idx_q[model.joint_id("HEAD_JOINT0").unwrap()];
    let chest = ["CHEST_JOINT0", "CHEST_JOINT1"].map(|j| model.idx_q[model.joint_id(j).unwrap()]);
    let finger_q = ctrl.finger_q_index();
    model::jacobian_center_of_mass(&model, &mut data, &q0);
    let com0 = data.com;
    let feet0: Vec<_> = ["l_sole", "r_sole"]
        .iter()
        .map(|f| frame_placement(&model, &data, model.frame_id(f).unwrap()))
        .collect();
    let dt = 0.005;
    let mut out = Outcome {
        phases: vec![(0.0, GraspPhase::Searching)],
        failures: Vec::new(),
        feet: 0.0,
        com: 0.0,
        gaze_error: f64::INFINITY,
        chest_used: false,
        chest_moved: 0.0,
        head_yaw_max: 0.0,
        jump_at_switch: 0.0,
        jump_elsewhere: 0.0,
        held_distance: None,
        off_line_max: 0.0,
        pre_grasp_min: f64::INFINITY,
        finger_rate_before: 0.0,
        finger_rate_past: 0.0,
    };
    let mut finger_prev = ctrl.finger_target();
    let mut pending: Vec<(f64, Vector3<f64>)> = Vec::new();
    let mut v_prev: Option<DVector<f64>> = None;
    let mut attempts = 0u32;
    let n = (duration / dt) as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        tracker.record_state(t, &q).unwrap();
        // An image every 33 ms: the ball in the rectified left optical frame with 2 mm
        // noise, delivered 40 ms after its capture.
        if k % 7 == 0 {
            model::forward_kinematics(&model, &mut data, &q);
            let m = frame_placement(&model, &data, cam);
            let p = BODY_TO_OPTICAL * m.act_inv_point(&ball(t))
                + Vector3::from_fn(|_, _| 0.002 * rng.sample::<f64, _>(StandardNormal));
            pending.push((t, p));
        }
        while let Some(&(tc, p)) = pending.first() {
            if t - tc < 0.04 - 1e-9 {
                break;
            }
            if p.z > 0.1 {
                tracker
                    .on_detection(&model, 0, tc, &p, &Matrix3::from_diagonal_element(4e-6))
                    .unwrap();
            }
            pending.remove(0);
        }
        // The finger plant.
        model::forward_kinematics(&model, &mut data, &q);
        let g = frame_placement(&model, &data, grip).trans;
        let near = (g - ball(t)).norm() < 0.015;
        let target = ctrl.finger_target();
        let blocked = near && blocks(attempts) && target > 0.4;
        let (finger_angle, torque) = if blocked {
            (0.4, 2.0)
        } else {
            (q[finger_q], 0.0)
        };
        let input = GraspInput {
            time: t,
            dt,
            q: &q,
            ball: tracker.estimate(t),
            walk_velocity: Vector3::zeros(),
            finger_angle,
            finger_torque: torque,
            gripper_contact: blocked,
            gripper_measured: None,
        };
        let st = ctrl.tick(&model, &mut stack, &input).unwrap();
        let finger = ctrl.finger_target();
        let rate = (finger - finger_prev) / dt;
        if finger_prev >= touch + 1e-12 {
            out.finger_rate_past = out.finger_rate_past.max(rate);
        } else {
            out.finger_rate_before = out.finger_rate_before.max(rate);
        }
        finger_prev = finger;
        if st.changed {
            out.phases.push((t, st.phase));
            if st.phase == GraspPhase::Retreating {
                out.failures.push(st.last_failure.unwrap());
                attempts += 1;
            }
        }
        out.chest_used |= st.chest_active;
        let v = stack.tick(&model, &q, dt).unwrap().clone();
        tracker.command_sent(t, |_| {});
        if let Some(vp) = &v_prev
            && !st.changed
        {
            out.jump_elsewhere = out.jump_elsewhere.max((&v - vp).amax());
        }
        if let Some(vp) = &v_prev
            && st.changed
        {
            let jump = (&v - vp).amax();
            out.jump_at_switch = out.jump_at_switch.max(jump);
        }
        v_prev = Some(v.clone());
        model.integrate(&q, &v, dt, &mut qn);
        std::mem::swap(&mut q, &mut qn);
        model::jacobian_center_of_mass(&model, &mut data, &q);
        for (f, m0) in ["l_sole", "r_sole"].iter().zip(&feet0) {
            let m = frame_placement(&model, &data, model.frame_id(f).unwrap());
            out.feet = out.feet.max((m.trans - m0.trans).norm());
        }
        out.com = out.com.max((data.com.xy() - com0.xy()).norm());
        out.head_yaw_max = out.head_yaw_max.max(q[head].abs());
        for iq in chest {
            out.chest_moved = out.chest_moved.max((q[iq] - q0[iq]).abs());
        }
        let m = frame_placement(&model, &data, cam);
        let po = BODY_TO_OPTICAL * m.act_inv_point(&ball(t));
        out.gaze_error = Vector2::new(po.x / po.z, po.y / po.z).norm();
        if ctrl.phase() == GraspPhase::Approaching {
            // The approach line in the grasp frame's target orientation (the waist does
            // not turn here).
            let waist = model::free_flyer_placement(&q, 0);
            let rpy = approach.orientation_rpy.unwrap_or([0.0; 3]);
            let rot = waist.rot * nalgebra::Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
            let axis = rot * Vector3::from(approach.approach_axis).normalize();
            let goal = ball(t) - rot * Vector3::from(approach.grasp_offset);
            let g = frame_placement(&model, &data, grip).trans;
            if ctrl.standoff() >= approach.standoff {
                let pre = goal - axis * approach.standoff;
                out.pre_grasp_min = out.pre_grasp_min.min((g - pre).norm());
            } else {
                let d = g - goal;
                out.off_line_max = out.off_line_max.max((d - axis * d.dot(&axis)).norm());
            }
        }
        if ctrl.phase() == GraspPhase::Holding {
            let g = frame_placement(&model, &data, grip).trans;
            out.held_distance = Some((g - ball(t)).norm());
        }
    }
    let _ = ids;
    out
}

fn print(name: &str, o: &Outcome) {
    let phases: Vec<String> = o
        .phases
        .iter()
        .map(|(t, p)| format!("{p:?}@{t:.2}"))
        .collect();
    eprintln!(
        "{name}: {} ; failures {:?}; feet {:.2e} m, CoM {:.2e} m, final gaze error {:.4}, \
         chest used {}, |head yaw| max {:.3} rad, largest joint-velocity jump at a switch \
         {:.3} rad/s (elsewhere {:.3} rad/s), held at {:?} m, closest to the pre-grasp \
         point {:.4} m, off the approach line {:.4} m",
        phases.join(" -> "),
        o.failures,
        o.feet,
        o.com,
        o.gaze_error,
        o.chest_used,
        o.head_yaw_max,
        o.jump_at_switch,
        o.jump_elsewhere,
        o.held_distance,
        o.pre_grasp_min,
        o.off_line_max
    );
}

/// A ball about 1 m high, 0.35 m ahead of the right shoulder, moving sideways at 3 cm/s:
/// tracked, reached and grasped at the first attempt; the feet and the CoM do not move.
#[test]
fn a_slowly_moving_ball_is_tracked_reached_and_grasped() {
    let ball = |t: f64| Vector3::new(0.45, -0.22 + 0.03 * t.min(4.0), 1.05);
    let o = run(ball, 8.0, |_| true);
    print("moving ball", &o);
    let seq: Vec<GraspPhase> = o.phases.iter().map(|p| p.1).collect();
    assert_eq!(
        seq,
        [
            GraspPhase::Searching,
            GraspPhase::Tracking,
            GraspPhase::Approaching,
            GraspPhase::Closing,
            GraspPhase::Holding
        ]
    );
    assert!(o.failures.is_empty());
    assert!(o.feet < 1e-3, "feet moved {} m", o.feet);
    assert!(o.com < 2e-3, "CoM moved {} m", o.com);
    assert!(o.gaze_error < 0.02, "ball not centred: {}", o.gaze_error);
    assert!(o.held_distance.unwrap() < 0.02);
    // Smooth switching: a switch changes the joint velocities no more than the ticks
    // without a switch do. (Those are dominated by the left shoulder, which the CoM task
    // drives into its limit while the right arm reaches: the stack's limit locks then
    // alternate from tick to tick, 1.4 rad/s.)
    assert!(
        o.jump_at_switch <= o.jump_elsewhere,
        "jump {} rad/s at a switch vs {} elsewhere",
        o.jump_at_switch,
        o.jump_elsewhere
    );
}

/// The pre-grasp: the hand, pointing forward, first goes 8 cm behind its grasp target
/// along the approach axis, then moves in along that line (so that it does not sweep
/// into the ball on its way), and grasps.
#[test]
fn the_gripper_moves_in_along_the_approach_axis_from_its_pre_grasp_point() {
    let ball = |_t: f64| Vector3::new(0.45, -0.22, 1.05);
    let mut params = GraspParams::default();
    params.approach.orientation_rpy = Some([0.0, -std::f64::consts::FRAC_PI_2, 0.0]);
    params.approach.standoff = 0.08;
    params.approach.final_speed = 0.05;
    let tol = params.approach.align_tolerance;
    let o = run_with(params, ball, 10.0, |_| true);
    print("pre-grasp", &o);
    // Measured after each tick's step, the controller's test before it: 5 mm of margin.
    assert!(
        o.pre_grasp_min < tol + 0.005,
        "the hand came within {} m of its pre-grasp point",
        o.pre_grasp_min
    );
    assert!(
        o.off_line_max < tol + 0.01,
        "the hand strayed {} m from the approach line while moving in",
        o.off_line_max
    );
    let seq: Vec<GraspPhase> = o.phases.iter().map(|p| p.1).collect();
    assert!(
        seq.ends_with(&[GraspPhase::Closing, GraspPhase::Holding]),
        "{seq:?}"
    );
}

/// The finger closes fully on the first attempt (missed): the cause is reported, the
/// finger opens, the gripper retreats and the second attempt holds the ball.
#[test]
fn a_missed_grasp_is_detected_and_retried() {
    let ball = |_t: f64| Vector3::new(0.45, -0.22, 1.05);
    let o = run(ball, 12.0, |attempt| attempt >= 1);
    print("retry", &o);
    assert_eq!(o.failures, [GraspFailure::Missed]);
    let seq: Vec<GraspPhase> = o.phases.iter().map(|p| p.1).collect();
    assert!(
        seq.ends_with(&[GraspPhase::Closing, GraspPhase::Holding]),
        "{seq:?}"
    );
    assert!(seq.contains(&GraspPhase::Retreating));
    assert!(o.feet < 1e-3 && o.com < 2e-3);
}

/// With `close.miss_angle` a finger closing on nothing is judged `Missed` as it passes
/// that angle (not once it has closed), and with `close.retry_in_place` the gripper tasks
/// stay in: the pre-grasp point backs off, the finger opens and the approach moves in
/// again straight from `Retreating` (no `Searching` or `Tracking` between), so the retry
/// holds the ball sooner after the miss than the retreat's does. A miss angle outside
/// the finger's travel is refused.
#[test]
fn a_miss_is_judged_at_the_miss_angle_and_retried_in_place() {
    let ball = |_t: f64| Vector3::new(0.45, -0.22, 1.05);
    let plain = run(ball, 12.0, |attempt| attempt >= 1);
    let mut params = GraspParams::default();
    params.close.miss_angle = Some(0.5);
    params.close.retry_in_place = true;
    params.close.retreat_time = 0.2;
    let fast = run_with(params.clone(), ball, 12.0, |attempt| attempt >= 1);
    print("missed, judged at the miss angle, retried in place", &fast);
    assert_eq!(fast.failures, [GraspFailure::Missed]);
    let at = |o: &Outcome, phase: GraspPhase| {
        o.phases
            .iter()
            .find(|p| p.1 == phase)
            .map(|p| p.0)
            .unwrap_or_else(|| panic!("no {phase:?} in {:?}", o.phases))
    };
    let verdict = |o: &Outcome| at(o, GraspPhase::Retreating) - at(o, GraspPhase::Closing);
    assert!(
        verdict(&fast) + 0.1 < verdict(&plain),
        "judged {:.3} s into the closing, {:.3} s without a miss angle",
        verdict(&fast),
        verdict(&plain)
    );
    let seq: Vec<GraspPhase> = fast.phases.iter().map(|p| p.1).collect();
    let r = seq
        .iter()
        .position(|p| *p == GraspPhase::Retreating)
        .unwrap();
    assert_eq!(
        &seq[r..],
        &[
            GraspPhase::Retreating,
            GraspPhase::Approaching,
            GraspPhase::Closing,
            GraspPhase::Holding
        ],
        "{seq:?}"
    );
    let again = |o: &Outcome| at(o, GraspPhase::Holding) - at(o, GraspPhase::Retreating);
    assert!(
        again(&fast) < again(&plain),
        "held {:.3} s after the miss, {:.3} s with the retreat",
        again(&fast),
        again(&plain)
    );
    assert!(fast.feet < 1e-3 && fast.com < 2e-3);
    params.close.miss_angle = Some(-1.0);
    let e = params.validate().unwrap_err();
    assert!(e.to_string().contains("close.miss_angle"), "{e}");
}

/// A ball far to the left (about 75 degrees off the waist's axis) needs more than the
/// neck's 45 degrees: the chest task comes in, the head stays within its limits and the
/// ball is centred. It is out of reach of the right arm: no approach.
#[test]
fn the_chest_turns_when_the_neck_nears_its_limit() {
    let ball = |_t: f64| Vector3::new(0.3, 1.2, 1.3);
    let o = run(ball, 5.0, |_| true);
    print("neck limit", &o);
    assert!(o.chest_used, "the chest task never came in");
    assert!(
        o.head_yaw_max <= std::f64::consts::FRAC_PI_4 + 1e-9,
        "head yaw {}",
        o.head_yaw_max
    );
    assert!(o.gaze_error < 0.02, "ball not centred: {}", o.gaze_error);
    assert!(!o.phases.iter().any(|p| p.1 == GraspPhase::Approaching));
}

/// The gaze turns the head alone (the chest is the neck-limit controller's, so the gaze
/// never swings the shoulder and the reaching hand): a ball 25 degrees to the left is
/// centred with the chest still, unless `neck.gaze_moves_chest` lets the gaze use it.
#[test]
fn the_gaze_turns_the_head_and_leaves_the_chest_to_the_neck_controller() {
    let ball = |_t: f64| Vector3::new(1.5, 0.7, 1.2);
    let o = run(ball, 3.0, |_| true);
    print("gaze, head only", &o);
    assert!(!o.chest_used);
    assert!(o.gaze_error < 0.02, "ball not centred: {}", o.gaze_error);
    let mut params = GraspParams::default();
    params.neck.gaze_moves_chest = true;
    let with = run_with(params, ball, 3.0, |_| true);
    print("gaze, head and chest", &with);
    assert!(!with.chest_used && with.gaze_error < 0.02);
    eprintln!(
        "chest moved {:.2e} rad (head only), {:.2e} rad (head and chest)",
        o.chest_moved, with.chest_moved
    );
    assert!(with.chest_moved > 0.05, "{}", with.chest_moved);
    assert!(o.chest_moved < 1e-3, "{}", o.chest_moved);
}

/// A finger closing slowly meets the ball after `check_after`: judged at `check_after` the
/// attempt fails (`NoContact`, the finger opened on a ball between the jaws); with
/// `close.wait_for_finger` the verdict waits for the finger to stop, and the ball is held.
#[test]
fn the_verdict_waits_for_a_slow_finger_when_asked() {
    let ball = |t: f64| Vector3::new(0.45, -0.22 + 0.03 * t.min(4.0), 1.05);
    let mut params = GraspParams::default();
    // From 0.1 rad at 0.15 rad/s the finger's target passes the 0.4 rad where the plant's
    // finger meets the ball 2 s into the closing.
    params.close.touch_angle = Some(0.1);
    params.close.touch_speed = 0.15;
    let at_check = run_with(params.clone(), ball, 8.0, |_| true);
    print("slow finger, judged at check_after", &at_check);
    assert_eq!(
        at_check.failures.first(),
        Some(&GraspFailure::NoContact),
        "{:?}",
        at_check.phases
    );
    params.close.wait_for_finger = true;
    let waiting = run_with(params.clone(), ball, 8.0, |_| true);
    print("slow finger, waiting for it", &waiting);
    assert!(waiting.failures.is_empty(), "{:?}", waiting.failures);
    assert!(
        waiting.phases.iter().any(|p| p.1 == GraspPhase::Holding),
        "{:?}",
        waiting.phases
    );
    params.close.check_timeout = 0.0;
    let e = params.validate().unwrap_err();
    assert!(e.to_string().contains("close.check_timeout"), "{e}");
}

/// With a touch angle the closing finger's target slows to the touch speed before it and
/// stays at most that fast past it (give or take one tick's acceleration) (a heavy finger drive arriving fast would crush a light
/// ball); the grasp still succeeds. A touch angle outside the finger's travel is refused.
#[test]
fn the_closing_finger_slows_to_its_touch_speed_before_the_ball() {
    let ball = |t: f64| Vector3::new(0.45, -0.22 + 0.03 * t.min(4.0), 1.05);
    let mut params = GraspParams::default();
    params.close.touch_angle = Some(0.35);
    params.close.touch_speed = 0.2;
    let o = run_with(params.clone(), ball, 8.0, |_| true);
    print("touch speed", &o);
    assert!(
        o.phases.iter().any(|p| p.1 == GraspPhase::Holding),
        "{:?}",
        o.phases
    );
    assert!(
        o.finger_rate_past <= 0.2 + params.close.finger_acceleration * 0.005,
        "{} rad/s past the touch angle",
        o.finger_rate_past
    );
    assert!(
        o.finger_rate_before > 0.5,
        "the finger should close fast before the touch angle ({} rad/s)",
        o.finger_rate_before
    );
    params.close.touch_angle = Some(2.0);
    let e = params.validate().unwrap_err();
    assert!(e.to_string().contains("close.touch_angle"), "{e}");
}

/// `gains.max_acceleration` bounds the grasp joints' accelerations (the head's too, whose
/// armature alone would allow over 80 rad/s^2) and leaves the legs alone.
#[test]
fn the_grasp_joints_acceleration_bound_caps_light_joints() {
    let (model, q0) = common::hrp2();
    let (mut stack, _) = standing_stack(&model, &q0);
    let mut params = GraspParams::default();
    params.gains.acceleration_scale = Some(0.8);
    params.gains.max_acceleration = Some(20.0);
    GraspController::new(&model, &mut stack, &q0, params.clone()).unwrap();
    let acc = stack.acceleration_limits();
    let iv = |name: &str| model.idx_v[model.joint_id(name).unwrap()];
    for j in ["HEAD_JOINT0", "HEAD_JOINT1", "RARM_JOINT4", "RARM_JOINT6"] {
        assert!(acc[iv(j)] <= 20.0, "{j}: {}", acc[iv(j)]);
    }
    // The elbow's own bound (0.8 effort / armature) is below the cap and stays.
    let elbow = model.joint_id("RARM_JOINT3").unwrap();
    let own = 0.8 * model.effort_limit[model.idx_v[elbow]] / model.armature[model.idx_v[elbow]];
    assert!((acc[iv("RARM_JOINT3")] - own).abs() < 1e-12 && own < 20.0);
    assert!(
        acc[iv("RLEG_JOINT3")].is_infinite(),
        "the legs are not the grasp's"
    );
    params.gains.max_acceleration = Some(-1.0);
    let e = params.validate().unwrap_err();
    assert!(e.to_string().contains("gains.max_acceleration"), "{e}");
}

#[test]
fn grasp_parameters_load_from_toml_and_name_bad_keys() {
    let p = GraspParams::from_toml_str(
        "camera = \"camera_left\"\n[close]\ntorque_min = 0.5\nmax_attempts = 2\n[neck]\nenter = 0.9\n",
    )
    .unwrap();
    assert_eq!(p.close.torque_min, 0.5);
    assert_eq!(p.close.max_attempts, 2);
    assert_eq!(p.neck.enter, 0.9);
    assert_eq!(p.approach, GraspParams::default().approach);
    let e = GraspParams::from_toml_str("[close]\ntorque_mini = 0.5\n").unwrap_err();
    assert!(e.to_string().contains("torque_mini"), "{e}");
    let e = GraspParams::from_toml_str("[neck]\nenter = 0.5\nleave = 0.7\n").unwrap_err();
    assert!(e.to_string().contains("neck.leave"), "{e}");
    let e = GraspParams::from_toml_str("[gains]\ngaze = -1.0\n").unwrap_err();
    assert!(e.to_string().contains("gains.gaze"), "{e}");
    let (model, q0) = common::hrp2();
    let mut stack = Stack::new(&model, StackParams::default()).unwrap();
    let bad = GraspParams {
        finger_joint: "NO_SUCH_JOINT".into(),
        ..GraspParams::default()
    };
    let e = GraspController::new(&model, &mut stack, &q0, bad).unwrap_err();
    assert!(e.to_string().contains("NO_SUCH_JOINT"), "{e}");
}

/// The approach is abandoned only when the ball stays out of reach for
/// `approach.leave_after`: a ball seen far away for a moment does not switch the gripper
/// tasks out and in again, a ball that stays away does.
#[test]
fn a_moment_out_of_reach_does_not_abandon_the_approach() {
    let still = |_t: f64| Vector3::new(0.45, -0.22, 1.05);
    let o = run(still, 3.0, |_| true);
    let start = o
        .phases
        .iter()
        .find(|p| p.1 == GraspPhase::Approaching)
        .expect("approach")
        .0;
    let away = move |from: f64, len: f64| {
        move |t: f64| {
            if t >= from && t < from + len {
                Vector3::new(1.6, -0.22, 1.05)
            } else {
                still(t)
            }
        }
    };
    let seq = |o: &Outcome| o.phases.iter().map(|p| p.1).collect::<Vec<_>>();
    let abandoned = |o: &Outcome| {
        seq(o)
            .windows(2)
            .any(|w| w == [GraspPhase::Approaching, GraspPhase::Tracking])
    };
    // A quarter of a second away: the tracker loses the ball for about that long.
    let blip = run(away(start + 0.2, 0.25), 3.0, |_| true);
    print("blip", &blip);
    assert!(!abandoned(&blip), "{:?}", blip.phases);
    // Without the delay the same moment switches the gripper tasks out and in.
    let mut eager = GraspParams::default();
    eager.approach.leave_after = 0.0;
    let blip0 = run_with(eager, away(start + 0.2, 0.25), 3.0, |_| true);
    print("blip, no delay", &blip0);
    assert!(abandoned(&blip0), "{:?}", blip0.phases);
    let gone = run(away(start + 0.2, 2.0), 3.0, |_| true);
    print("gone", &gone);
    assert!(abandoned(&gone), "{:?}", gone.phases);
}
