//! Leg inverse kinematics against the model's own forward kinematics
//! (`forward_kinematics` + `update_frame_placements`).
//!
//! Models: a programmatic HRP-2-like leg pair (plus variants that stress the closed form
//! and force the least-squares fallback), `robots/hrp2/hrp2.urdf`, and the fixtures
//! `humanoid_c.urdf` (HRP-2-kind legs of other dimensions, rotated joint frames) and
//! `humanoid_b.urdf` (5-DOF legs).

#![allow(clippy::needless_range_loop)]

use std::path::PathBuf;

use model::ik::{LegIk, LegIkMethod, REACH_TOLERANCE};
use model::urdf::RootJoint;
use model::{
    Data, Frame, FrameKind, Inertia, JointKind, Model, ModelError, Se3, forward_kinematics,
    update_frame_placements,
};
use nalgebra::{DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Proptest configuration: `cases` random cases, no failure-persistence files.
fn config(cases: u32) -> Config {
    Config {
        failure_persistence: None,
        ..Config::with_cases(cases)
    }
}

fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn load(rel: &str) -> Model {
    let p = repo_path(rel);
    Model::from_urdf_file(&p, RootJoint::FreeFlyer)
        .unwrap_or_else(|e| panic!("cannot load {}: {e}", p.display()))
}

/// Geometry of a programmatic leg (all in the waist frame at q = 0 unless said otherwise).
struct LegSpec {
    /// Waist to hip-yaw joint.
    hip_yaw: Vector3<f64>,
    /// Hip yaw to hip roll.
    yaw_to_roll: Vector3<f64>,
    /// Hip roll to hip pitch.
    roll_to_pitch: Vector3<f64>,
    /// Hip pitch to knee.
    thigh: Vector3<f64>,
    /// Knee to ankle pitch.
    shank: Vector3<f64>,
    /// Ankle pitch to ankle roll.
    pitch_to_roll: Vector3<f64>,
    /// Ankle roll to sole.
    sole: Se3,
    /// Rotation of every joint frame relative to the waist (axes are expressed in it).
    frame_rot: [Matrix3<f64>; 6],
    /// Sign of each axis relative to the canonical z, x, y, y, y, x (in the waist frame).
    axis_sign: [f64; 6],
    limits: [(f64, f64); 6],
}

fn hrp2_spec(side: f64) -> LegSpec {
    // side = -1 for the right leg, +1 for the left.
    let roll = if side < 0.0 {
        (-20.0 * DEG, 35.0 * DEG)
    } else {
        (-35.0 * DEG, 20.0 * DEG)
    };
    let hip_roll = if side < 0.0 {
        (-35.0 * DEG, 28.0 * DEG)
    } else {
        (-28.0 * DEG, 35.0 * DEG)
    };
    let yaw = if side < 0.0 {
        (-45.0 * DEG, 30.0 * DEG)
    } else {
        (-30.0 * DEG, 45.0 * DEG)
    };
    LegSpec {
        hip_yaw: Vector3::new(0.0, side * 0.06, 0.0),
        yaw_to_roll: Vector3::new(0.0, side * 0.035, 0.0),
        roll_to_pitch: Vector3::zeros(),
        thigh: Vector3::new(0.0, 0.0, -0.3),
        shank: Vector3::new(0.0, 0.0, -0.3),
        pitch_to_roll: Vector3::zeros(),
        sole: Se3::new(
            Matrix3::identity(),
            Vector3::new(0.0153, side * 0.01, -0.105),
        ),
        frame_rot: [Matrix3::identity(); 6],
        axis_sign: [1.0; 6],
        limits: [
            yaw,
            hip_roll,
            (-125.0 * DEG, 42.0 * DEG),
            (-3.0 * DEG, 150.0 * DEG),
            (-75.0 * DEG, 42.0 * DEG),
            roll,
        ],
    }
}

/// Add a free-flyer waist and the given legs (prefix, spec) to a new model.
fn build(legs: &[(&str, &str, LegSpec)]) -> Model {
    let mut m = Model::new("programmatic");
    let inertia = Inertia::new(
        1.0,
        Vector3::new(0.0, 0.0, -0.05),
        Matrix3::identity() * 0.01,
    );
    let ff = m.add_joint(
        0,
        JointKind::FreeFlyer,
        "root_joint",
        "BODY",
        Se3::identity(),
        inertia,
        (0.0, 0.0),
        f64::INFINITY,
        f64::INFINITY,
    );
    let canon = [
        Vector3::z(),
        Vector3::x(),
        Vector3::y(),
        Vector3::y(),
        Vector3::y(),
        Vector3::x(),
    ];
    for (prefix, sole, spec) in legs {
        let offsets = [
            spec.hip_yaw,
            spec.yaw_to_roll,
            spec.roll_to_pitch,
            spec.thigh,
            spec.shank,
            spec.pitch_to_roll,
        ];
        let mut parent = ff;
        let mut parent_rot = Matrix3::identity();
        for k in 0..6 {
            let r = spec.frame_rot[k];
            // Placement in the parent frame: rotation parent^T r, offset in parent axes.
            let placement = Se3::new(
                parent_rot.transpose() * r,
                parent_rot.transpose() * offsets[k],
            );
            parent = m.add_joint(
                parent,
                JointKind::Revolute {
                    axis: r.transpose() * canon[k] * spec.axis_sign[k],
                },
                &format!("{prefix}{k}"),
                &format!("{prefix}LINK{k}"),
                placement,
                inertia,
                spec.limits[k],
                5.0,
                100.0,
            );
            parent_rot = r;
        }
        m.add_frame(Frame {
            name: sole.to_string(),
            parent_joint: parent,
            placement: Se3::new(
                parent_rot.transpose() * spec.sole.rot,
                parent_rot.transpose() * spec.sole.trans,
            ),
            kind: FrameKind::Body,
        });
    }
    m
}

fn hrp2_programmatic() -> Model {
    build(&[
        ("RLEG_JOINT", "r_sole", hrp2_spec(-1.0)),
        ("LLEG_JOINT", "l_sole", hrp2_spec(1.0)),
    ])
}

/// An HRP-2-kind leg with every offset the closed form tolerates: hip centre ahead of,
/// beside and below the yaw axis, knee ahead of the hip-ankle line, unequal links, a
/// rotated sole and rotated joint frames, and negative hip pitch and ankle roll axes.
fn stressed_programmatic() -> Model {
    let mut s = hrp2_spec(-1.0);
    s.hip_yaw = Vector3::new(0.01, -0.07, -0.03);
    s.yaw_to_roll = Vector3::new(0.02, -0.03, -0.04);
    s.roll_to_pitch = Vector3::new(-0.015, 0.0, 0.0);
    s.thigh = Vector3::new(0.02, 0.0, -0.32);
    s.shank = Vector3::new(-0.01, 0.0, -0.28);
    s.pitch_to_roll = Vector3::new(0.0, 0.0, 0.0);
    s.sole = Se3::new(
        *Rotation3::from_euler_angles(0.05, -0.1, 0.2).matrix(),
        Vector3::new(0.02, -0.01, -0.09),
    );
    s.frame_rot = [
        *Rotation3::from_euler_angles(0.0, 0.0, 0.3).matrix(),
        *Rotation3::from_euler_angles(0.0, 0.0, 0.3).matrix(),
        *Rotation3::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2).matrix(),
        *Rotation3::from_euler_angles(0.0, 0.0, std::f64::consts::PI).matrix(),
        Matrix3::identity(),
        *Rotation3::from_euler_angles(0.7, 0.0, 0.0).matrix(),
    ];
    s.axis_sign = [1.0, 1.0, -1.0, 1.0, 1.0, -1.0];
    s.limits[2] = (-42.0 * DEG, 125.0 * DEG);
    s.limits[5] = (-35.0 * DEG, 20.0 * DEG);
    build(&[("SLEG_JOINT", "s_sole", s)])
}

/// Not of the HRP-2 kind: the ankle roll axis is 2 cm below the ankle pitch axis and the
/// shank has a lateral offset, so the least-squares fallback is used.
fn generic_programmatic() -> Model {
    let mut s = hrp2_spec(-1.0);
    s.pitch_to_roll = Vector3::new(0.0, 0.0, -0.02);
    s.shank = Vector3::new(0.0, -0.01, -0.28);
    build(&[("GLEG_JOINT", "g_sole", s)])
}

/// The world placement of `frame` and of the waist of `ik` for `q`, by the model's FK.
fn model_fk(
    model: &Model,
    data: &mut Data,
    ik: &LegIk,
    q: &DVector<f64>,
    frame: &str,
) -> (Se3, Se3) {
    forward_kinematics(model, data, q);
    update_frame_placements(model, data);
    let fid = model.frame_id(frame).expect("frame");
    (data.omi[ik.waist_joint()], data.omf[fid])
}

fn pose_error(a: &Se3, b: &Se3) -> f64 {
    let dp = (a.trans - b.trans).norm();
    // Frobenius norm of the rotation difference (= 2 sqrt(2) sin(angle / 2)): accurate to
    // round-off, unlike an acos of the trace.
    let dr = (a.rot - b.rot).norm() / std::f64::consts::SQRT_2;
    dp.max(dr)
}

/// A random base placement and leg configuration (within limits, knee bent by more than
/// 0.05 rad) for the strategy's unit samples.
fn configure(
    model: &Model,
    ik: &LegIk,
    u: &[f64; 6],
    base: &([f64; 3], [f64; 3]),
    q: &mut DVector<f64>,
    q_leg: &mut [f64],
) {
    let (lo, hi) = ik.limits();
    for k in 0..ik.dof() {
        let (mut l, h) = (lo[k], hi[k]);
        if k == 3 {
            l = l.max(0.05);
        }
        // Stay a hair inside the limits so that round-off cannot cross them.
        let (l, h) = (l + 1e-6, h - 1e-6);
        q_leg[k] = l + (h - l) * u[k];
    }
    let rot = UnitQuaternion::from_scaled_axis(Vector3::from(base.1));
    let c = rot.quaternion();
    let iq = model.idx_q[1];
    q[iq] = base.0[0];
    q[iq + 1] = base.0[1];
    q[iq + 2] = base.0[2];
    q[iq + 3] = c.w;
    q[iq + 4] = c.i;
    q[iq + 5] = c.j;
    q[iq + 6] = c.k;
    ik.write_into(q_leg, q);
}

fn base_strategy() -> impl Strategy<Value = ([f64; 3], [f64; 3])> {
    (
        prop::array::uniform3(-1.0f64..1.0),
        prop::array::uniform3(-1.5f64..1.5),
    )
}

/// FK(IK(pose)) = pose to 1e-9 over the reachable workspace, joints recovered when the
/// solution is unique (the analytical method within these limits).
fn check_round_trip(model: &Model, hip: &str, foot: &str, method: LegIkMethod, cases: u32) {
    let ik = LegIk::new(model, hip, foot).unwrap();
    assert_eq!(ik.method(), method, "{hip} -> {foot}");
    let data = std::cell::RefCell::new(Data::new(model));
    let mut runner = TestRunner::new(config(cases));
    let strategy = (
        prop::array::uniform6(0.0f64..1.0),
        base_strategy(),
        prop::array::uniform6(-0.25f64..0.25),
    );
    runner
        .run(&strategy, |(u, base, noise)| {
            let mut q = model.neutral();
            let mut q_true = [0.0; 6];
            let n = ik.dof();
            configure(model, &ik, &u, &base, &mut q, &mut q_true[..n]);
            let (waist, target) = model_fk(model, &mut data.borrow_mut(), &ik, &q, foot);
            // Initial guess (used by the least-squares method only): the truth perturbed by
            // up to 0.1 rad, as when tracking a trajectory, with the knee kept on its side of
            // the straight-knee singularity (across it the mirrored branch is as close).
            let mut q_ik = [0.0; 6];
            for k in 0..n {
                q_ik[k] = q_true[k] + 0.4 * noise[k];
            }
            q_ik[3] = q_ik[3].max(0.02);
            let r = ik.solve(&waist, &target, &mut q_ik[..n]);
            prop_assert!(r.is_ok(), "q = {:?}: {:?}", &q_true[..n], r);
            let mut q2 = q.clone();
            ik.write_into(&q_ik[..n], &mut q2);
            let (_, reached) = model_fk(model, &mut data.borrow_mut(), &ik, &q2, foot);
            let err = pose_error(&reached, &target);
            prop_assert!(
                err < 1e-9,
                "pose error {err:e} for q = {:?} -> {:?}",
                &q_true[..n],
                &q_ik[..n]
            );
            if method == LegIkMethod::Analytical {
                // The true configuration is one of the branches within the limits, the
                // answer is the first of them, and each of them reaches the target.
                let mut sols = [[0.0; 6]; 8];
                let count = ik.solutions(&waist, &target, true, &mut sols);
                prop_assert!(count >= 1);
                prop_assert_eq!(sols[0], q_ik);
                let same = |a: &[f64; 6], b: &[f64; 6]| (0..6).all(|k| (a[k] - b[k]).abs() < 1e-8);
                prop_assert!(
                    sols[..count].iter().any(|s| same(s, &q_true)),
                    "{:?} not among {:?}",
                    q_true,
                    &sols[..count]
                );
                if count == 1 {
                    prop_assert!(same(&q_ik, &q_true), "unique: {q_ik:?} vs {q_true:?}");
                }
                for s in &sols[..count] {
                    let mut q3 = q.clone();
                    ik.write_into(s, &mut q3);
                    let (_, r3) = model_fk(model, &mut data.borrow_mut(), &ik, &q3, foot);
                    prop_assert!(pose_error(&r3, &target) < 1e-9, "branch {s:?}");
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn round_trip_programmatic_hrp2_both_legs() {
    let m = hrp2_programmatic();
    check_round_trip(&m, "RLEG_JOINT0", "r_sole", LegIkMethod::Analytical, 400);
    check_round_trip(&m, "LLEG_JOINT0", "l_sole", LegIkMethod::Analytical, 400);
}

#[test]
fn round_trip_programmatic_stressed_closed_form() {
    let m = stressed_programmatic();
    check_round_trip(&m, "SLEG_JOINT0", "s_sole", LegIkMethod::Analytical, 400);
}

#[test]
fn round_trip_programmatic_generic_leg_uses_least_squares() {
    let m = generic_programmatic();
    check_round_trip(
        &m,
        "GLEG_JOINT0",
        "g_sole",
        LegIkMethod::DampedLeastSquares,
        200,
    );
}

#[test]
fn round_trip_hrp2_urdf() {
    let m = load("../../robots/hrp2/hrp2.urdf");
    check_round_trip(&m, "RLEG_JOINT0", "r_sole", LegIkMethod::Analytical, 400);
    check_round_trip(&m, "LLEG_JOINT0", "l_sole", LegIkMethod::Analytical, 400);
}

#[test]
fn round_trip_humanoid_c_closed_form() {
    let m = load("tests/fixtures/humanoid_c.urdf");
    check_round_trip(&m, "r_hip_yaw", "r_sole", LegIkMethod::Analytical, 300);
    check_round_trip(&m, "l_hip_yaw", "l_sole", LegIkMethod::Analytical, 300);
}

#[test]
fn round_trip_humanoid_b_five_dof_least_squares() {
    let m = load("tests/fixtures/humanoid_b.urdf");
    let ik = LegIk::new(&m, "r_hip_pitch", "right_sole").unwrap();
    assert_eq!(ik.dof(), 5);
    check_round_trip(
        &m,
        "r_hip_pitch",
        "right_sole",
        LegIkMethod::DampedLeastSquares,
        150,
    );
    check_round_trip(
        &m,
        "l_hip_pitch",
        "left_sole",
        LegIkMethod::DampedLeastSquares,
        150,
    );
}

#[test]
fn humanoid_c_closed_form_also_solves_from_a_generic_start() {
    // The analytical method ignores the incoming values, even non-finite ones.
    let m = load("tests/fixtures/humanoid_c.urdf");
    let ik = LegIk::new(&m, "r_hip_yaw", "r_sole").unwrap();
    let q_true = [0.2, -0.1, -0.6, 1.1, -0.4, 0.1];
    let foot = ik.foot_in_waist(&q_true);
    let mut q = [f64::NAN; 6];
    ik.solve(&Se3::identity(), &foot, &mut q).unwrap();
    for k in 0..6 {
        assert!((q[k] - q_true[k]).abs() < 1e-9, "{q:?}");
    }
}

/// Golden figures of /work/shared/reference/hrp2.md: at half-sitting the waist is
/// 0.6487019 m above the sole and the ankle 0.0094904 m ahead of the hip.
#[test]
fn hrp2_half_sitting_golden() {
    let m = load("../../robots/hrp2/hrp2.urdf");
    let ik = LegIk::new(&m, "RLEG_JOINT0", "r_sole").unwrap();
    let waist = Se3::new(Matrix3::identity(), Vector3::new(0.3, -0.2, 0.6487019));
    let sole = Se3::new(
        Matrix3::identity(),
        Vector3::new(0.3 + 0.0094904 + 0.0153, -0.2 - 0.095 - 0.01, 0.0),
    );
    let mut q = [0.0; 6];
    ik.solve(&waist, &sole, &mut q).unwrap();
    let expected = [0.0, 0.0, -0.453786, 0.872665, -0.418879, 0.0];
    for k in 0..6 {
        assert!((q[k] - expected[k]).abs() < 2e-6, "{q:?}");
    }
}

#[test]
fn method_detection() {
    let m = load("tests/fixtures/humanoid_b.urdf");
    assert_eq!(
        LegIk::new(&m, "l_hip_pitch", "left_sole").unwrap().method(),
        LegIkMethod::DampedLeastSquares
    );
    let m = generic_programmatic();
    assert_eq!(
        LegIk::new(&m, "GLEG_JOINT0", "g_sole").unwrap().method(),
        LegIkMethod::DampedLeastSquares
    );
    let m = hrp2_programmatic();
    let ik = LegIk::new(&m, "RLEG_JOINT0", "r_sole").unwrap();
    assert_eq!(ik.method(), LegIkMethod::Analytical);
    assert!((ik.max_reach().unwrap() - 0.6).abs() < 1e-12);
    assert_eq!(ik.joint_names()[5], "RLEG_JOINT5");
    // Wrong names and a foot that is not below the hip.
    assert!(matches!(
        LegIk::new(&m, "NOPE", "r_sole"),
        Err(ModelError::UnknownName { what: "joint", .. })
    ));
    assert!(matches!(
        LegIk::new(&m, "RLEG_JOINT0", "nope"),
        Err(ModelError::UnknownName { what: "frame", .. })
    ));
    assert!(matches!(
        LegIk::new(&m, "RLEG_JOINT0", "l_sole"),
        Err(ModelError::Invalid { .. })
    ));
    let mut short = [0.0; 5];
    assert!(matches!(
        ik.solve(&Se3::identity(), &Se3::identity(), &mut short),
        Err(ModelError::Dimension {
            expected: 6,
            got: 5,
            ..
        })
    ));
}

/// The hip centre, the ankle centre and the ankle-to-sole transform at q = 0, from the
/// model's FK (for HRP-2 the roll/pitch joint origins coincide, as do the ankle ones).
fn hrp2_centres(model: &Model, ik: &LegIk, foot: &str) -> (Vector3<f64>, Se3) {
    let mut data = Data::new(model);
    let q = model.neutral();
    let (_, sole0) = model_fk(model, &mut data, ik, &q, foot);
    let ids = ik.joint_ids();
    let hip = data.omi[ids[1]].trans;
    let ankle = data.omi[ids[5]];
    (hip, ankle.inverse().mul(&sole0))
}

#[test]
fn unreachable_targets_report_the_shortfall() {
    for (m, hip_joint, foot) in [
        (hrp2_programmatic(), "RLEG_JOINT0", "r_sole"),
        (load("../../robots/hrp2/hrp2.urdf"), "LLEG_JOINT0", "l_sole"),
    ] {
        let ik = LegIk::new(&m, hip_joint, foot).unwrap();
        let (hip, ankle_sole) = hrp2_centres(&m, &ik, foot);
        let reach = ik.max_reach().unwrap();
        let mut runner = TestRunner::new(config(200));
        let strategy = (-0.6f64..0.6, -0.6f64..0.6, 1e-4f64..0.3, base_strategy());
        runner
            .run(&strategy, |(ax, ay, extra, base)| {
                // Foot flat and unyawed, ankle at distance reach + extra from the hip centre
                // in a downward direction: the hip yaw is 0 and the shortfall is `extra`.
                let dir = Vector3::new(ax, ay, -1.0).normalize();
                let ankle = Se3::new(Matrix3::identity(), hip + dir * (reach + extra));
                let foot_in_waist = ankle.mul(&ankle_sole);
                let waist = Se3::from_quat(
                    &UnitQuaternion::from_scaled_axis(Vector3::from(base.1)),
                    Vector3::from(base.0),
                );
                let mut q = [0.0; 6];
                match ik.solve(&waist, &waist.mul(&foot_in_waist), &mut q) {
                    Err(ModelError::Unreachable { leg, shortfall, .. }) => {
                        prop_assert_eq!(leg.as_str(), foot);
                        prop_assert!((shortfall - extra).abs() < 1e-9, "{shortfall} vs {extra}");
                    }
                    other => prop_assert!(false, "expected Unreachable, got {other:?}"),
                }
                Ok(())
            })
            .unwrap();
    }
}

#[test]
fn knee_stretch_tolerance() {
    let m = hrp2_programmatic();
    let ik = LegIk::new(&m, "RLEG_JOINT0", "r_sole").unwrap();
    let (hip, ankle_sole) = hrp2_centres(&m, &ik, "r_sole");
    let reach = ik.max_reach().unwrap();
    let dir = Vector3::new(0.1, -0.05, -1.0).normalize();
    // Exactly stretched, and just beyond within the tolerance: solved, knee straight.
    for extra in [0.0, 0.5 * REACH_TOLERANCE] {
        let target = Se3::new(Matrix3::identity(), hip + dir * (reach + extra)).mul(&ankle_sole);
        let mut q = [0.0; 6];
        ik.solve(&Se3::identity(), &target, &mut q).unwrap();
        assert!(q[3].abs() < 1e-12, "knee {q:?}");
        let err = pose_error(&ik.foot_in_waist(&q), &target);
        assert!(err <= extra + 1e-12, "{err}");
    }
    // Beyond the tolerance: unreachable.
    let target = Se3::new(
        Matrix3::identity(),
        hip + dir * (reach + 2.0 * REACH_TOLERANCE),
    )
    .mul(&ankle_sole);
    let mut q = [0.0; 6];
    let e = ik.solve(&Se3::identity(), &target, &mut q).unwrap_err();
    assert!(
        matches!(e, ModelError::Unreachable { shortfall, .. } if (shortfall - 2.0 * REACH_TOLERANCE).abs() < 1e-12),
        "{e}"
    );
}

#[test]
fn least_squares_unreachable_reports_the_residual() {
    let m = load("tests/fixtures/humanoid_b.urdf");
    let ik = LegIk::new(&m, "r_hip_pitch", "right_sole").unwrap();
    // A 5-DOF leg cannot roll its foot independently: a rolled foot under the hip.
    let q0 = [-0.4, 0.0, 0.0, 0.8, -0.4];
    let foot = ik.foot_in_waist(&q0);
    let rolled = Se3::new(
        *Rotation3::from_euler_angles(0.3, 0.0, 0.0).matrix() * foot.rot,
        foot.trans,
    );
    let mut q = q0;
    match ik.solve(&Se3::identity(), &rolled, &mut q) {
        Err(ModelError::Unreachable { shortfall, .. }) => assert!(shortfall > 1e-3, "{shortfall}"),
        other => panic!("expected Unreachable, got {other:?}"),
    }
    // Far away: unreachable too.
    let far = Se3::new(foot.rot, foot.trans + Vector3::new(0.0, 0.0, -0.5));
    let mut q = q0;
    assert!(matches!(
        ik.solve(&Se3::identity(), &far, &mut q),
        Err(ModelError::Unreachable { .. })
    ));
}

/// Poses produced by a configuration with exactly one joint beyond its limit (where no
/// other branch is within the limits) give JointLimit naming that joint.
fn check_limit_violations(model: &Model, hip: &str, foot: &str, cases: u32) {
    let ik = LegIk::new(model, hip, foot).unwrap();
    let n = ik.dof();
    let data = std::cell::RefCell::new(Data::new(model));
    let violations = std::cell::Cell::new(0u32);
    let (lo, hi) = ik.limits();
    let mut runner = TestRunner::new(config(cases));
    let strategy = (
        prop::array::uniform6(0.1f64..0.9),
        base_strategy(),
        0..n,
        any::<bool>(),
        0.01f64..0.15,
    );
    runner
        .run(&strategy, |(u, base, k, upper, excess)| {
            // The knee below its lower limit is the mirror of a valid knee: skip that side.
            let upper = upper || k == 3;
            let mut q = model.neutral();
            let mut q_true = [0.0; 6];
            configure(model, &ik, &u, &base, &mut q, &mut q_true[..n]);
            q_true[k] = if upper {
                hi[k] + excess
            } else {
                lo[k] - excess
            };
            ik.write_into(&q_true[..n], &mut q);
            let (waist, target) = model_fk(model, &mut data.borrow_mut(), &ik, &q, foot);
            // Every branch ignoring the limits reaches the target, the true configuration
            // is one of them; the error is due exactly when none is within the limits.
            let mut all = [[0.0; 6]; 8];
            let n_all = ik.solutions(&waist, &target, false, &mut all);
            let wrapped = |a: f64, b: f64| {
                let d = (a - b).rem_euclid(std::f64::consts::TAU);
                d.min(std::f64::consts::TAU - d) < 1e-8
            };
            prop_assert!(
                all[..n_all]
                    .iter()
                    .any(|s| (0..n).all(|j| wrapped(s[j], q_true[j]))),
                "{q_true:?} not among {:?}",
                &all[..n_all]
            );
            let within = all[..n_all]
                .iter()
                .filter(|s| (0..n).all(|j| s[j] >= lo[j] && s[j] <= hi[j]))
                .count();
            let mut q_ik = q_true;
            match ik.solve(&waist, &target, &mut q_ik[..n]) {
                Err(ModelError::JointLimit {
                    joint,
                    value,
                    lower,
                    upper,
                }) => {
                    prop_assert_eq!(within, 0);
                    let j = ik.joint_names().iter().position(|nm| *nm == joint);
                    prop_assert!(j.is_some(), "{joint}");
                    prop_assert!(
                        value < lower || value > upper,
                        "{value} in [{lower}, {upper}]"
                    );
                    prop_assert_eq!((lower, upper), (lo[j.unwrap()], hi[j.unwrap()]));
                    // The preferred branch is the sampled one: its violated joint is named.
                    if (0..n).all(|j| wrapped(all[0][j], q_true[j])) {
                        prop_assert_eq!(&joint, &ik.joint_names()[k]);
                        prop_assert!((value - q_true[k]).abs() < 1e-8, "{value} vs {}", q_true[k]);
                    }
                }
                Ok(()) => {
                    prop_assert!(
                        within > 0,
                        "solved {q_ik:?} although no branch is within limits"
                    );
                    let mut q2 = q.clone();
                    ik.write_into(&q_ik[..n], &mut q2);
                    let (_, r2) = model_fk(model, &mut data.borrow_mut(), &ik, &q2, foot);
                    prop_assert!(pose_error(&r2, &target) < 1e-9);
                }
                other => prop_assert!(
                    false,
                    "joint {k} at {}: expected JointLimit, got {other:?}",
                    q_true[k]
                ),
            }
            if within == 0 {
                violations.set(violations.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    // Most samples have no branch within the limits: the test does exercise JointLimit.
    assert!(
        violations.get() > cases / 2,
        "{} of {cases}",
        violations.get()
    );
}

#[test]
fn limit_violations_programmatic_hrp2() {
    let m = hrp2_programmatic();
    check_limit_violations(&m, "RLEG_JOINT0", "r_sole", 300);
}

#[test]
fn limit_violations_hrp2_urdf_and_humanoid_c() {
    let m = load("../../robots/hrp2/hrp2.urdf");
    check_limit_violations(&m, "LLEG_JOINT0", "l_sole", 200);
    let m = load("tests/fixtures/humanoid_c.urdf");
    check_limit_violations(&m, "r_hip_yaw", "r_sole", 200);
}

#[test]
fn write_into_and_read_from_use_idx_q() {
    let m = load("../../robots/hrp2/hrp2.urdf");
    let ik = LegIk::new(&m, "LLEG_JOINT0", "l_sole").unwrap();
    let mut q = m.neutral();
    let leg = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    ik.write_into(&leg, &mut q);
    for (k, name) in ik.joint_names().iter().enumerate() {
        let j = m.joint_id(name).unwrap();
        assert_eq!(q[m.idx_q[j]], leg[k]);
    }
    assert_eq!(q.iter().filter(|v| **v != 0.0).count(), 6 + 1);
    let mut back = [0.0; 6];
    ik.read_from(&q, &mut back);
    assert_eq!(back, leg);
}

#[test]
fn least_squares_reports_joint_limits() {
    let m = load("tests/fixtures/humanoid_b.urdf");
    let ik = LegIk::new(&m, "r_hip_pitch", "right_sole").unwrap();
    let (lo, hi) = ik.limits();
    // Hip yaw 0.1 rad beyond its upper limit, the rest well inside.
    let q_true = [-0.5, 0.1, hi[2] + 0.1, 0.9, -0.4];
    let foot = ik.foot_in_waist(&q_true);
    let mut q = q_true;
    match ik.solve(&Se3::identity(), &foot, &mut q) {
        Err(ModelError::JointLimit { joint, value, .. }) => {
            assert_eq!(joint, "r_hip_yaw");
            assert!((value - q_true[2]).abs() < 1e-8, "{value}");
        }
        other => panic!("expected JointLimit, got {other:?}"),
    }
    // Within the limits, from a start 0.3 rad off on every joint: solved.
    let q_ok = [-0.5, 0.1, lo[2] + 0.2, 0.9, -0.4];
    let foot = ik.foot_in_waist(&q_ok);
    let mut q = [-0.2, 0.4, lo[2] + 0.5, 0.6, -0.1];
    ik.solve(&Se3::identity(), &foot, &mut q).unwrap();
    assert!(pose_error(&ik.foot_in_waist(&q), &foot) < 1e-9);
}
