//! Step-over planning (issue #5): the paper's obstacles (Stasse et al. 2008, sec. 4:
//! 10 x 5, 15 x 5 and 10 x 10 cm, width x height, 3 cm safety margin) are crossed with the
//! legs at least 3 cm from the real obstacle, joints within their limits and the
//! multi-body ZMP inside the support polygon; an impossible obstacle is refused with its
//! reason; the lowered-waist walk of the paper's fig. 4 is compensated by the second stage.

mod common;

use nalgebra::Vector2;
use walk::WalkParams;
use walk::footsteps::PlanSpec;
use walk::step_over::motion::Checks;
use walk::step_over::{
    ComHeightProfile, LegCollision, Obstacle, Realiser, StepOverError, StepOverParams,
    plan_step_over,
};

fn check_crossing(width: f64, height: f64) {
    let (m, q0) = common::hrp2();
    let o = Obstacle::new(0.6, width, height);
    let sp = StepOverParams::default();
    let s = plan_step_over(&m, &WalkParams::default(), &sp, &q0, &o)
        .unwrap_or_else(|e| panic!("{width} x {height}: {e}"));
    eprintln!(
        "{width} x {height}: L {:.3} m, lowering {:.3} m, apex {:.3} m, pitch {:?}, {} candidates; min clearance {:.4} m ({} at {:.3} s); ZMP margin {:.4} m; max |zmp - ref| stage 1 {:.4} m, final {:.4} m",
        s.plan.step_length,
        s.plan.lowering,
        s.plan.apex,
        s.plan.pitch,
        s.plan.candidates,
        s.clearance.distance,
        s.clearance.link,
        s.clearance.t,
        s.zmp_margin,
        s.zmp_error_first,
        s.zmp_error
    );
    let samples = &s.motion.samples;
    // the crossing steps straddle the obstacle: lead foot lands past the enlarged box
    let e = o.enlarged();
    let [i1, i2] = s.plan.crossing;
    let steps = &s.motion.footsteps;
    for i in [i1, i2] {
        assert!(
            steps[i].from.x + 0.5 * 0.2172 <= o.x + e.near() + 1e-9,
            "step {i} starts before the box"
        );
        assert!(
            steps[i].pose.x - 0.5 * 0.2172 >= o.x + e.far() - 1e-9,
            "step {i} ends after the box"
        );
        assert!((steps[i].single_support - s.plan.single_support).abs() < 1e-12);
    }
    // the swing legs' torques fit their effort limits (retimed if needed)
    assert!(s.plan.single_support >= sp.crossing_single_support);
    let st = &s.motion.swing_torque;
    assert_eq!(st.per_joint.len(), 12);
    assert!(st.ratio <= sp.max_swing_torque_ratio, "{st:?}");
    let peak = st.per_joint.iter().map(|p| p.ratio).fold(0.0, f64::max);
    assert_eq!(peak, st.ratio);
    eprintln!(
        "{width} x {height}: single support {:.1} s, peak torque {:.3} x limit at {}",
        s.plan.single_support, st.ratio, st.joint
    );
    // clearance at every tick of the final motion, measured against the real box
    let min = samples
        .iter()
        .map(|k| k.clearance)
        .fold(f64::INFINITY, f64::min);
    assert!(min >= 0.03, "min clearance {min}");
    assert!((min - s.clearance.distance).abs() < 1e-15);
    // joints within limits
    for k in samples {
        for j in 7..m.nq {
            assert!(
                k.q[j] >= m.lower_position_limit[j] - 1e-9
                    && k.q[j] <= m.upper_position_limit[j] + 1e-9,
                "q[{j}] = {} at t = {}",
                k.q[j],
                k.t
            );
        }
    }
    // multi-body ZMP inside the support polygon, and the second stage improves on the first
    let margin = samples
        .iter()
        .map(|k| k.margin)
        .fold(f64::INFINITY, f64::min);
    assert!(margin > 0.0, "ZMP margin {margin}");
    assert!(s.zmp_error < 0.012, "final ZMP error {}", s.zmp_error);
    assert!(s.zmp_error < 0.5 * s.zmp_error_first);
    // the waist is lowered during the crossing and back at the end
    let z0 = samples[0].q[2];
    let zmin = samples.iter().map(|k| k.q[2]).fold(f64::INFINITY, f64::min);
    assert!((z0 - zmin - s.plan.lowering).abs() < 1e-9);
    assert!((samples.last().map(|k| k.q[2]).unwrap_or(0.0) - z0).abs() < 1e-12);
}

#[test]
fn crosses_10x5() {
    check_crossing(0.10, 0.05);
}

#[test]
fn crosses_15x5() {
    check_crossing(0.15, 0.05);
}

#[test]
fn crosses_10x10() {
    check_crossing(0.10, 0.10);
}

#[test]
fn impossible_obstacle_is_refused_with_its_reason() {
    let (m, q0) = common::hrp2();
    let o = Obstacle::new(0.6, 0.10, 0.60);
    let err = plan_step_over(
        &m,
        &WalkParams::default(),
        &StepOverParams::default(),
        &q0,
        &o,
    )
    .expect_err("a 60 cm obstacle must be refused");
    eprintln!("60 cm: {err}");
    match &err {
        StepOverError::Infeasible {
            candidates,
            limiting,
        } => {
            assert!(*candidates > 0);
            assert!(
                matches!(
                    **limiting,
                    StepOverError::Collision { .. }
                        | StepOverError::JointLimit { .. }
                        | StepOverError::LegReach { .. }
                        | StepOverError::KneeStretch { .. }
                ),
                "{limiting}"
            );
        }
        other => panic!("unexpected {other}"),
    }
    assert!(!err.constraint().is_empty());
    // a too-wide obstacle is refused by the reach bound without a search
    let wide = Obstacle::new(0.6, 0.5, 0.05);
    let e = plan_step_over(
        &m,
        &WalkParams::default(),
        &StepOverParams::default(),
        &q0,
        &wide,
    )
    .err();
    assert!(
        matches!(e, Some(StepOverError::StepTooLong { .. })),
        "{e:?}"
    );
    // an obstacle under the feet cannot be approached
    let near = Obstacle::new(0.05, 0.1, 0.05);
    let e = plan_step_over(
        &m,
        &WalkParams::default(),
        &StepOverParams::default(),
        &q0,
        &near,
    )
    .err();
    assert!(matches!(e, Some(StepOverError::TooClose { .. })), "{e:?}");
    let bad = Obstacle {
        width: f64::NAN,
        ..o
    };
    let e = plan_step_over(
        &m,
        &WalkParams::default(),
        &StepOverParams::default(),
        &q0,
        &bad,
    )
    .err();
    assert!(
        matches!(
            e,
            Some(StepOverError::InvalidObstacle { field: "width", .. })
        ),
        "{e:?}"
    );
}

#[test]
fn collision_distance_is_the_gap_to_the_sole() {
    // standing robot, a flat slab 5 cm ahead of the right toe: the nearest leg link is the
    // right sole box, at 5 cm
    let (m, q0) = common::hrp2();
    let col = LegCollision::new(&m, &["RLEG_JOINT0", "LLEG_JOINT0"]).unwrap();
    let mut d = model::Data::new(&m);
    model::forward_kinematics(&m, &mut d, &q0);
    model::update_frame_placements(&m, &mut d);
    let sole = d.omf[m.frame_id("r_sole").unwrap()].trans;
    let toe = sole.x + 0.5 * 0.2172;
    let slab = Obstacle {
        x: toe + 0.05 + 0.05,
        y: sole.y,
        yaw: 0.0,
        width: 0.1,
        height: 0.01,
        length: 0.1,
        margin: 0.03,
    };
    let c = col.min_distance(&d, &slab, sole.z);
    assert!(
        (c.distance - 0.05).abs() < 1e-6,
        "{} ({})",
        c.distance,
        col.link_name(c.geometry)
    );
    assert_eq!(col.link_name(c.geometry), "RLEG_LINK5");
    // a block beside the middle of the right shin (cylinder collision shape, radius 5 cm),
    // 4 cm from its surface (the shin is tilted, so slightly less than 4 cm)
    let knee = d.omi[m.joint_id("RLEG_JOINT3").unwrap()].trans;
    let ankle = d.omi[m.joint_id("RLEG_JOINT4").unwrap()].trans;
    let mid = 0.5 * (knee + ankle);
    let post = Obstacle {
        x: mid.x,
        y: mid.y - 0.05 - 0.04 - 0.01,
        yaw: 0.0,
        width: 0.02,
        height: 0.02,
        length: 0.02,
        margin: 0.0,
    };
    let c = col.min_distance(&d, &post, mid.z - 0.01);
    assert_eq!(col.link_name(c.geometry), "RLEG_LINK3");
    assert!(c.distance > 0.035 && c.distance < 0.045, "{}", c.distance);
}

/// The paper's fig. 4: the waist lowered by 0.15 m while walking, the preview stages keeping
/// the nominal cart-table height. Multi-body ZMP after stage 1 off by 2-3 cm, after stage 2
/// under 12 mm.
#[test]
fn lowered_waist_walk_is_compensated_by_the_second_stage() {
    let (m, q0) = common::hrp2();
    let wp = WalkParams::default();
    let mut rl = Realiser::new(&m, &wp, &q0).unwrap();
    let plan = PlanSpec::straight(8, 0.2, 0.19);
    let r = rl.reference(&plan).unwrap();
    let t_walk = r.swing_start(0, wp.dt);
    let end = r.swing_end(plan.steps.len() - 1, wp.dt);
    let h = ComHeightProfile::dip(rl.zc, 0.15, 0.5, t_walk - 0.5, end + 0.3, end + 1.5).unwrap();
    let none = Checks {
        obstacle: None,
        min_knee: None,
    };
    let walk = rl.run(&r, &h, &[], true, &none, None).unwrap();
    let err = |f: &dyn Fn(&walk::step_over::MotionSample) -> Vector2<f64>| {
        walk.samples
            .iter()
            .map(|k| (f(k) - k.zmp_ref).norm())
            .fold(0.0, f64::max)
    };
    let e1 = err(&|k| k.zmp_first);
    let e2 = err(&|k| k.zmp);
    let zmin = walk
        .samples
        .iter()
        .map(|k| k.q[2])
        .fold(f64::INFINITY, f64::min);
    eprintln!(
        "lowered waist 0.15 m: stage 1 max |p_mb - p_ref| {e1:.4} m, stage 2 {e2:.4} m (waist {:.4} -> {zmin:.4} m)",
        q0[2]
    );
    assert!((q0[2] - zmin - 0.15).abs() < 1e-9);
    assert!(e1 > 0.015, "stage 1 should be off by centimetres: {e1}");
    assert!(e2 < 0.012, "stage 2: {e2}");
    // the same walk at the nominal height, for the record (the model's heavy legs already
    // put stage 1 centimetres off)
    let flat = rl
        .run(
            &r,
            &ComHeightProfile::constant(rl.zc),
            &[],
            true,
            &none,
            None,
        )
        .unwrap();
    let e1_flat = flat
        .samples
        .iter()
        .map(|k| (k.zmp_first - k.zmp_ref).norm())
        .fold(0.0, f64::max);
    eprintln!("nominal height: stage 1 {e1_flat:.4} m");
}

#[test]
fn paper_scenarios_parse_and_place_the_obstacle() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    for (name, w, h) in [
        ("10x5", 0.10, 0.05),
        ("15x5", 0.15, 0.05),
        ("10x10", 0.10, 0.10),
        ("20x5", 0.20, 0.05),
        ("10x11", 0.10, 0.11),
    ] {
        let s = walk::step_over::StepOverScenario::from_file(
            &dir.join(format!("step_over_{name}.toml")),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            (s.obstacle.width, s.obstacle.height, s.obstacle.margin),
            (w, h, 0.03)
        );
        assert_eq!(s.step_over.crossing_single_support, 1.8);
        let l = walk::Pose2::new(0.0, 0.095, 0.0);
        let r = walk::Pose2::new(0.0, -0.095, 0.0);
        let o = s.obstacle(l, r, 0.2172);
        assert!((o.x - 0.5 * w - (0.1086 + s.distance)).abs() < 1e-12 && o.y.abs() < 1e-15);
    }
    let bad = walk::step_over::StepOverScenario::from_toml_str(
        "distance = 0.5\nheight = 1\n[obstacle]\nwidth = 0.1\nheight = 0.1\n",
        "t",
    );
    assert!(matches!(bad, Err(StepOverError::Scenario { .. })));
}

/// The same fig. 4 walk through the streaming generator from a plan file with per-step
/// `waist_height` (scenarios/walk_lowered_waist.toml): lowered by 0.15 m, stage 1 off by
/// centimetres, stage 2 under 12 mm, back to the nominal height at the end.
#[test]
fn per_step_waist_height_in_a_plan_lowers_the_waist_and_stage_two_compensates() {
    let (m, q0) = common::hrp2();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/walk_lowered_waist.toml"
    );
    let plan = PlanSpec::from_toml_file(std::path::Path::new(path)).unwrap();
    assert_eq!(plan.steps[0].waist_height, Some(-0.15));
    let walk = walk::generate(&m, &WalkParams::default(), &plan, &q0).unwrap();
    let zs: Vec<f64> = walk.samples.iter().map(|k| k.q[2]).collect();
    let zmin = zs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!((q0[2] - zmin - 0.15).abs() < 1e-6, "lowest waist {zmin}");
    assert!((zs.last().unwrap() - q0[2]).abs() < 1e-9);
    // smooth: no jump of the waist between ticks larger than the quintic's peak rate allows
    let ss = WalkParams::default().single_support;
    let vmax = 1.875 * 0.15 / ss;
    for w in zs.windows(2) {
        assert!((w[1] - w[0]).abs() <= vmax * 0.005 * 1.01);
    }
    let err = |f: &dyn Fn(&walk::WalkSample) -> Vector2<f64>| {
        walk.samples
            .iter()
            .map(|k| (f(k) - k.zmp_ref).norm())
            .fold(0.0, f64::max)
    };
    let (e1, e2) = (err(&|k| k.zmp_first), err(&|k| k.zmp));
    eprintln!("plan waist_height -0.15: stage 1 {e1:.4} m, stage 2 {e2:.4} m");
    assert!(e1 > 0.015, "stage 1 {e1}");
    assert!(e2 < 0.012, "stage 2 {e2}");
    // an out-of-range height is refused before anything moves, naming the step
    let mut bad = plan.clone();
    bad.steps[3].waist_height = Some(-0.5);
    let e = walk::generate(&m, &WalkParams::default(), &bad, &q0).unwrap_err();
    assert!(
        e.to_string().contains("footstep 3") && e.to_string().contains("waist_height"),
        "{e}"
    );
}
