//! Step-over beyond the paper (issue #5) on the HRP-2 model with its armature: the largest
//! obstacles the planner crosses and the constraints that stop it, and the swing-leg torque
//! check (issue 9: planned motions fit the effort limits, retimed if needed).
//!
//! Found with `cargo run --release -p walkvision-walk --example step_over_actuators`
//! (1 cm steps in width, 0.5 cm in height), default parameters (swing torques within the
//! effort limits) and the approach gap:
//! - width at 5 cm height: 16 cm crossed (the paper: 15 cm); 17 cm refused by the swinging
//!   leg's ankle pitch limit (`RLEG_JOINT4`). (With swing torques allowed up to 1.5 times
//!   the limits, 20 cm was crossed.)
//! - height at 10 cm width: 10 cm (crossing single support retimed from 1.8 to 2.2 s for
//!   the torques); refused at 10.5 cm by the trailing knee's stretch; 11 cm with the
//!   trailing toe 3 cm (instead of 1 cm) before the enlarged box; 11.5 cm refused: the bent
//!   stance leg's shin (`RLEG_LINK3`) comes within 3 cm of the obstacle's near edge.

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

/// The plan fits the actuators: every swing-leg joint's peak within its effort limit.
fn fits(s: &walk::step_over::StepOver, sp: &StepOverParams) {
    let st = &s.motion.swing_torque;
    assert!(st.ratio <= sp.max_swing_torque_ratio, "{st:?}");
    assert!(st.per_joint.iter().all(|p| p.ratio <= st.ratio));
}

#[test]
fn widest_obstacle_at_5_cm_is_16_cm() {
    let sp = StepOverParams::default();
    let s = plan(0.16, 0.05, &sp).expect("16 x 5 cm");
    assert!(s.clearance.distance >= 0.03 && s.zmp_margin > 0.0);
    fits(&s, &sp);
    let e = plan(0.17, 0.05, &sp).expect_err("17 x 5 cm");
    assert_eq!(e.constraint(), "joint limit", "{e}");
    assert!(e.to_string().contains("RLEG_JOINT4"), "{e}");
}

#[test]
fn highest_obstacle_at_10_cm_width() {
    // The timing the planner retimes 10 x 10 cm to (tests/step_over.rs), given directly.
    let slow = StepOverParams {
        crossing_single_support: 2.2,
        ..StepOverParams::default()
    };
    let s = plan(0.10, 0.10, &slow).expect("10 x 10 cm");
    fits(&s, &slow);
    let e = plan(0.10, 0.105, &StepOverParams::default()).expect_err("10.5 cm, defaults");
    assert_eq!(e.constraint(), "knee stretch", "{e}");
    let gap = StepOverParams {
        approach_gap: 0.03,
        ..slow.clone()
    };
    let s = plan(0.10, 0.11, &gap).expect("11 cm, 3 cm approach gap");
    assert!(s.clearance.distance >= 0.03);
    fits(&s, &gap);
    let e = plan(0.10, 0.115, &gap).expect_err("11.5 cm");
    assert_eq!(e.constraint(), "collision", "{e}");
}

/// The torque check is a real constraint: at the 1.8 s single support, without retiming,
/// the paper's 10 x 10 cm obstacle is refused by a swing-leg joint's torque, named in the
/// error; allowing 1.5 times the limits (the planner's earlier rule) plans it with a peak
/// above the limit, which is what the simulator's saturation had to absorb.
#[test]
fn swing_torque_bound_refuses_and_names_the_joint() {
    let strict = StepOverParams {
        retime_single_supports: vec![],
        ..StepOverParams::default()
    };
    let e = plan(0.10, 0.10, &strict).expect_err("10 x 10 cm at 1.8 s");
    assert_eq!(e.constraint(), "actuator torque", "{e}");
    let text = e.to_string();
    assert!(
        text.contains("LLEG_JOINT") || text.contains("RLEG_JOINT"),
        "{text}"
    );
    let loose = StepOverParams {
        max_swing_torque_ratio: 1.5,
        ..strict
    };
    let s = plan(0.10, 0.10, &loose).expect("10 x 10 cm, 1.5 x the limits");
    let st = &s.motion.swing_torque;
    assert!(st.ratio > 1.0 && st.ratio <= 1.5, "{st:?}");
    assert!((st.torque.abs() / st.limit - st.ratio).abs() < 1e-12);
    assert_eq!(s.plan.single_support, 1.8);
}
