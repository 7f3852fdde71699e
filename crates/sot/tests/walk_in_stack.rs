//! Walking inside the stack (issue 12, item 2): the generator's feet, CoM and waist as
//! tasks, the joint velocities integrated at 200 Hz, against today's walk (the generator's
//! own whole-body motion): feet, CoM, joints and multi-body ZMP.

mod common;

use model::{Data, frame_placement, multibody_zmp};
use nalgebra::{DVector, Vector2};
use sot::{WalkingParams, WalkingStack};
use walk::footsteps::PlanSpec;
use walk::wholebody::sole_placement;
use walk::{WalkParams, generate};

#[test]
fn walk_through_the_stack_matches_todays_walk() {
    let (model, q0) = common::hrp2();
    let params = WalkParams::default();
    let walk = generate(&model, &params, &PlanSpec::straight(6, 0.2, 0.19), &q0).expect("walk");
    let s = &walk.samples;
    let dt = params.dt;
    let mut ws = WalkingStack::new(&model, &s[0].q, WalkingParams::default()).expect("stack");
    let mut qs: Vec<DVector<f64>> = Vec::with_capacity(s.len());
    qs.push(s[0].q.clone());
    for k in 0..s.len() - 1 {
        let q = ws.step(&model, &s[k], Some(&s[k + 1]), dt).expect("step");
        qs.push(q.clone());
    }
    let mut data = Data::new(&model);
    let (lf, rf) = (
        model.frame_id("l_sole").unwrap(),
        model.frame_id("r_sole").unwrap(),
    );
    let ground_z = 0.5 * (s[0].left.z + s[0].right.z);
    let (mut feet, mut com, mut joints, mut zmp_max, mut zmp_sq) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut gen_zmp_err = 0.0f64;
    let (mut dv0, mut dv1) = (DVector::zeros(model.nv), DVector::zeros(model.nv));
    let (mut v, mut a) = (DVector::zeros(model.nv), DVector::zeros(model.nv));
    let mut n = 0;
    for k in 1..s.len() - 1 {
        let q = &qs[k];
        model::forward_kinematics(&model, &mut data, q);
        for (f, pose) in [(lf, &s[k].left), (rf, &s[k].right)] {
            let m = frame_placement(&model, &data, f);
            let target = sole_placement(pose);
            feet = feet.max((m.trans - target.trans).norm());
        }
        let c = model::center_of_mass(&model, &mut data, q);
        com = com.max((Vector2::new(c.x, c.y) - s[k].com.xy()).norm());
        let mut d = DVector::zeros(model.nv);
        model.difference(&s[k].q, q, &mut d);
        joints = joints.max(d.rows(6, model.nv - 6).amax());
        // Multi-body ZMP of the stack's motion, as the generator computes its own.
        model.difference(&qs[k - 1], q, &mut dv0);
        model.difference(q, &qs[k + 1], &mut dv1);
        for j in 0..model.nv {
            v[j] = (dv0[j] + dv1[j]) / (2.0 * dt);
            a[j] = (dv1[j] - dv0[j]) / (dt * dt);
        }
        let p = multibody_zmp(&model, &mut data, q, &v, &a, ground_z).expect("zmp");
        let e = (p - s[k].zmp).norm();
        zmp_max = zmp_max.max(e);
        zmp_sq += e * e;
        gen_zmp_err = gen_zmp_err.max((s[k].zmp - s[k].zmp_ref).norm());
        n += 1;
    }
    let zmp_rms = (zmp_sq / n as f64).sqrt();
    eprintln!(
        "walk through the stack vs today's walk over {n} ticks: feet {feet:.2e} m, CoM {com:.2e} m, \
         joints {joints:.2e} rad, multi-body ZMP max {zmp_max:.2e} m rms {zmp_rms:.2e} m \
         (generator's own ZMP vs reference: max {gen_zmp_err:.2e} m)"
    );
    // Measured (6 steps of 0.2 m, 2234 ticks): feet 3.4e-5 m, CoM 1.7e-5 m, joints
    // 1.8e-4 rad, multi-body ZMP max 2.9e-3 m (at the first lift-off) and rms 0.36 mm,
    // against the generator's own ZMP tracking error of 4.6e-3 m.
    assert!(feet < 1e-4, "feet off by {feet} m");
    assert!(com < 1e-4, "CoM off by {com} m");
    assert!(joints < 1e-3, "joints off by {joints} rad");
    assert!(zmp_max < 4e-3, "multi-body ZMP off by {zmp_max} m");
    assert!(zmp_rms < 1e-3, "multi-body ZMP rms {zmp_rms} m");
}

/// A right-gripper position task inserted below the walk mid-walk and removed later (the
/// target 0.45 m ahead of the waist, 0.1 m above the gripper's start): the feet and the
/// CoM keep following the generator, and the joint-velocity change at each switch stays
/// below the largest change between two ticks of the plain walk through the stack.
#[test]
fn reaching_while_walking_leaves_the_walk_undisturbed() {
    let (model, q0) = common::hrp2();
    let params = WalkParams::default();
    let walk = generate(&model, &params, &PlanSpec::straight(6, 0.2, 0.19), &q0).expect("walk");
    let s = &walk.samples;
    let dt = params.dt;
    let (insert_at, remove_at) = (1100, 1700);
    let run = |reach: bool| {
        let mut ws = WalkingStack::new(&model, &s[0].q, WalkingParams::default()).expect("stack");
        let gripper = model.frame_id("r_gripper").unwrap();
        let mut data = Data::new(&model);
        model::forward_kinematics(&model, &mut data, &s[0].q);
        let g0 = frame_placement(&model, &data, gripper);
        let w0 = model::free_flyer_placement(&s[0].q, 0);
        let offset = w0.act_inv_point(&g0.trans) + nalgebra::Vector3::new(0.1, 0.0, 0.05);
        let task = sot::Task::new(
            "gripper",
            sot::Feature::position(&model, "r_gripper", g0.trans).unwrap(),
            sot::Gain::Constant(5.0),
        )
        .unwrap();
        let id = ws
            .stack_mut()
            .add_task(task, WalkingStack::WALK_PRIORITY + 1, false)
            .unwrap();
        let (lf, rf) = (
            model.frame_id("l_sole").unwrap(),
            model.frame_id("r_sole").unwrap(),
        );
        let mut prev: Option<DVector<f64>> = None;
        let (mut switch_jump, mut plain_jump, mut feet, mut com, mut reach_err) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for k in 0..s.len() - 1 {
            if reach && k == insert_at {
                ws.stack_mut().insert(id).unwrap();
            }
            if reach && k == remove_at {
                ws.stack_mut().remove(id).unwrap();
            }
            let w = model::free_flyer_placement(&s[k].q, 0);
            let w_next = model::free_flyer_placement(&s[k + 1].q, 0);
            let t = ws.stack_mut().task_mut(id).unwrap();
            if let sot::FeatureKind::Position { target, .. } = t.feature_mut().kind_mut() {
                *target = w.act_point(&offset);
            }
            // Feed-forward: the target's velocity over the tick.
            let ff = (w_next.act_point(&offset) - w.act_point(&offset)) / dt;
            t.set_feed_forward(ff.as_slice()).unwrap();
            ws.step(&model, &s[k], Some(&s[k + 1]), dt).expect("step");
            let v = ws.stack().qdot().clone();
            if let Some(p) = &prev {
                let jump = (&v - p).amax();
                if k > 700 {
                    plain_jump = plain_jump.max(jump);
                }
                if reach
                    && (k == insert_at
                        || k == remove_at
                        || k == insert_at + 1
                        || k == remove_at + 1)
                {
                    switch_jump = switch_jump.max(jump);
                }
            }
            prev = Some(v);
            let q = ws.q().clone();
            model::forward_kinematics(&model, &mut data, &q);
            for (f, pose) in [(lf, &s[k + 1].left), (rf, &s[k + 1].right)] {
                let m = frame_placement(&model, &data, f);
                feet = feet.max((m.trans - sole_placement(pose).trans).norm());
            }
            let c = model::center_of_mass(&model, &mut data, &q);
            com = com.max((Vector2::new(c.x, c.y) - s[k + 1].com.xy()).norm());
            if reach && k == remove_at - 1 {
                let m = frame_placement(&model, &data, gripper);
                reach_err = (m.trans - w.act_point(&offset)).norm();
            }
        }
        (switch_jump, plain_jump, feet, com, reach_err)
    };
    let (_, plain_jump, plain_feet, plain_com, _) = run(false);
    let (switch_jump, _, feet, com, reach_err) = run(true);
    eprintln!(
        "reaching while walking: largest joint-velocity change at a switch {switch_jump:.3e} rad/s \
         vs {plain_jump:.3e} rad/s in the plain walk; feet {feet:.2e} m (plain {plain_feet:.2e}), \
         CoM {com:.2e} m (plain {plain_com:.2e}), gripper error before removal {reach_err:.3} m"
    );
    assert!(
        switch_jump < plain_jump,
        "switch {switch_jump} vs plain walk {plain_jump}"
    );
    assert!(feet < 1e-3, "feet {feet} m while reaching");
    assert!(com < 2e-3, "CoM {com} m while reaching");
    assert!(
        reach_err < 5e-3,
        "the gripper did not reach ({reach_err} m)"
    );
}
