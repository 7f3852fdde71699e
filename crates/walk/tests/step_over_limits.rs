//! Step-over beyond the paper (issue #5) on the HRP-2 model with its armature: the largest
//! obstacles the planner crosses and the constraints that stop it, and the swing-leg torque
//! check.
//!
//! Found by scanning the obstacle size (1 cm steps in width, 0.5 cm in height) with the
//! default parameters and the approach gap:
//! - width at 5 cm height: 20 cm crossed (the paper: 15 cm); 21 cm refused by the trailing
//!   leg's ankle roll limit (`LLEG_JOINT5`) during its swing;
//! - height at 10 cm width: 10 cm with the defaults (refused at 11 cm by the trailing
//!   knee's stretch at its lift-off); 11 cm with the trailing toe 3 cm (instead of 1 cm)
//!   before the enlarged box; 11.5 cm refused: lowering the CoM more, which the swing legs
//!   need, bends the trailing stance leg until its shin (`LLEG_LINK3`) comes within 3 cm of
//!   the obstacle's near edge during the double support between the crossing steps.

use model::posture::{Armature, Posture};
use walk::WalkParams;
use walk::step_over::{Obstacle, StepOverError, StepOverParams, plan_step_over};

fn hrp2() -> (model::Model, nalgebra::DVector<f64>) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let mut m =
        model::Model::from_urdf_file(dir.join("hrp2.urdf"), model::urdf::RootJoint::FreeFlyer)
            .expect("hrp2.urdf");
    Armature::from_file(dir.join("armature.toml"))
        .and_then(|a| a.apply(&mut m))
        .expect("armature");
    let q0 = Posture::from_file(dir.join("half_sitting.toml"))
        .and_then(|p| p.configuration(&m))
        .expect("posture");
    (m, q0)
}

fn plan(
    width: f64,
    height: f64,
    sp: &StepOverParams,
) -> Result<walk::step_over::StepOver, StepOverError> {
    let (m, q0) = hrp2();
    plan_step_over(
        &m,
        &WalkParams::default(),
        sp,
        &q0,
        &Obstacle::new(0.6, width, height),
    )
}

#[test]
fn widest_obstacle_at_5_cm_is_20_cm() {
    let sp = StepOverParams::default();
    let s = plan(0.20, 0.05, &sp).expect("20 x 5 cm");
    assert!(s.clearance.distance >= 0.03 && s.zmp_margin > 0.0);
    assert!(s.motion.swing_torque.ratio <= sp.max_swing_torque_ratio);
    let e = plan(0.21, 0.05, &sp).expect_err("21 x 5 cm");
    assert_eq!(e.constraint(), "joint limit", "{e}");
}

#[test]
fn highest_obstacle_at_10_cm_width() {
    let sp = StepOverParams::default();
    assert!(plan(0.10, 0.10, &sp).is_ok());
    let e = plan(0.10, 0.11, &sp).expect_err("11 cm with the defaults");
    assert_eq!(e.constraint(), "knee stretch", "{e}");
    let gap = StepOverParams {
        approach_gap: 0.03,
        ..StepOverParams::default()
    };
    let s = plan(0.10, 0.11, &gap).expect("11 cm, 3 cm approach gap");
    assert!(s.clearance.distance >= 0.03);
    let e = plan(0.10, 0.115, &gap).expect_err("11.5 cm");
    assert_eq!(e.constraint(), "collision", "{e}");
}

/// The torque check is a real constraint: the paper's 10 x 10 cm motion asks the swing
/// ankle for more than its effort limit for an instant (armature included), and a bound
/// below the figure of every candidate refuses the obstacle (the search is otherwise the
/// same, so the bound is what refuses it; the limiting constraint reported is the
/// candidate failure latest in the motion).
#[test]
fn swing_torque_bound_refuses() {
    let sp = StepOverParams::default();
    let s = plan(0.10, 0.10, &sp).expect("10 x 10 cm");
    let st = &s.motion.swing_torque;
    assert!(
        st.ratio > 1.0 && st.ratio <= sp.max_swing_torque_ratio,
        "{st:?}"
    );
    assert!(st.joint.starts_with("LLEG") || st.joint.starts_with("RLEG"));
    assert!((st.torque.abs() / st.limit - st.ratio).abs() < 1e-12);
    let tight = StepOverParams {
        max_swing_torque_ratio: 0.5,
        ..StepOverParams::default()
    };
    assert!(matches!(
        plan(0.10, 0.10, &tight),
        Err(StepOverError::Infeasible { .. })
    ));
}
