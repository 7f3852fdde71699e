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

/// The largest joint-velocity change between two ticks of a walk through the stack
/// (`WalkingStack`, 6 steps), with a gripper position and orientation task (right arm
/// and chest only) inserted together at 1.5 s, a chest tilt inserted 50 ms later (during
/// their blend), the gripper tasks removed together at 3.5 s and the chest 25 ms later;
/// over the 40 ticks after each switch (`switches`) and over the whole run (`all`).
fn walk_with_switches(smoothing: Option<f64>, with_tasks: bool) -> (f64, f64) {
    use nalgebra::Vector3;
    use sot::{Feature, Gain, Task, WalkingParams, WalkingStack};
    use walk::{PlanSpec, WalkParams, generate};

    let (model, q0) = common::hrp2();
    let wp = WalkParams::default();
    let walk = generate(&model, &wp, &PlanSpec::straight(6, 0.15, 0.19), &q0).unwrap();
    let s = &walk.samples;
    let dt = wp.dt;
    let mut params = WalkingParams::default();
    params.stack.smoothing_rate = smoothing;
    let mut ws = WalkingStack::new(&model, &s[0].q, params).unwrap();
    let mut data = model::Data::new(&model);
    model::forward_kinematics(&model, &mut data, &s[0].q);
    let grip_frame = model.frame_id("r_gripper").unwrap();
    let g0 = model::frame_placement(&model, &data, grip_frame);
    // The right arm and chest.
    let mut mask = vec![false; model.nv];
    let mut j = model.frames[grip_frame].parent_joint;
    while j != 0 {
        if !matches!(model.kinds[j], model::JointKind::FreeFlyer) {
            mask[model.idx_v[j]] = true;
        }
        j = model.parents[j];
    }
    let stack = ws.stack_mut();
    let mut pos = Task::new(
        "gripper position",
        Feature::position(&model, "r_gripper", g0.trans).unwrap(),
        Gain::Constant(2.0),
    )
    .unwrap();
    pos.set_joint_mask(Some(&mask)).unwrap();
    pos.set_damping(Some(0.05)).unwrap();
    let mut ori = Task::new(
        "gripper orientation",
        Feature::orientation(&model, "r_gripper", g0.rot).unwrap(),
        Gain::Constant(1.0),
    )
    .unwrap();
    ori.set_joint_mask(Some(&mask)).unwrap();
    ori.set_damping(Some(0.05)).unwrap();
    let mut chest_target = s[0].q.clone();
    let chest_q = model.idx_q[model.joint_id("CHEST_JOINT1").unwrap()];
    chest_target[chest_q] += 0.15;
    let chest = Task::new(
        "chest",
        Feature::posture(&model, &["CHEST_JOINT0", "CHEST_JOINT1"], &chest_target).unwrap(),
        Gain::Constant(2.0),
    )
    .unwrap();
    let pos = stack.add_task(pos, 5, false).unwrap();
    let ori = stack.add_task(ori, 6, false).unwrap();
    let chest = stack.add_task(chest, 3, false).unwrap();
    let (on, chest_on, off, chest_off) = (300, 310, 700, 705);
    let mut prev: Option<nalgebra::DVector<f64>> = None;
    let (mut at_switch, mut all) = (0.0f64, 0.0f64);
    for k in 0..s.len() - 1 {
        let stack = ws.stack_mut();
        if with_tasks {
            // The hand 0.25 m forward of and 0.2 m above where it hangs, carried by the walk.
            let target = g0.trans + Vector3::new(0.25, 0.0, 0.2) + (s[k].com - s[0].com);
            let t = stack.task_mut(pos).unwrap();
            if let sot::FeatureKind::Position { target: tg, .. } = t.feature_mut().kind_mut() {
                *tg = target;
            }
            t.set_feed_forward(s[k].com_vel.as_slice()).unwrap();
            match k {
                _ if k == on => {
                    stack.insert(pos).unwrap();
                    stack.insert(ori).unwrap();
                }
                _ if k == chest_on => stack.insert(chest).unwrap(),
                _ if k == off => {
                    stack.remove(pos).unwrap();
                    stack.remove(ori).unwrap();
                }
                _ if k == chest_off => stack.remove(chest).unwrap(),
                _ => {}
            }
        }
        ws.step(&model, &s[k], Some(&s[k + 1]), dt).unwrap();
        let v = ws.stack().qdot().clone();
        if let Some(p) = &prev {
            let jump = (&v - p).amax();
            all = all.max(jump);
            if [on, chest_on, off, chest_off]
                .iter()
                .any(|&t| k >= t && k < t + 40)
            {
                at_switch = at_switch.max(jump);
            }
        }
        prev = Some(v);
    }
    (at_switch, all)
}

/// On a walking stack, inserting and removing tasks (two at once, and one during the
/// blend of others) changes the joint velocities by less per tick than the walk itself
/// does at its largest; the same switches without smoothing jump well above that.
#[test]
fn switching_on_a_walking_stack_stays_below_the_walks_own_jumps() {
    let (_, plain) = walk_with_switches(Some(10.0), false);
    let (smooth, smooth_all) = walk_with_switches(Some(10.0), true);
    let (abrupt, _) = walk_with_switches(None, true);
    eprintln!(
        "largest joint-velocity change per tick: plain walk {plain:.4} rad/s; at the switches \
         smoothed {smooth:.4} (whole run {smooth_all:.4}), abrupt {abrupt:.4}"
    );
    assert!(abrupt > 2.0 * plain, "abrupt {abrupt} vs plain {plain}");
    assert!(
        smooth < plain,
        "smoothed switches {smooth} rad/s per tick, plain walk {plain}"
    );
}
