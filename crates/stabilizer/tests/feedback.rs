//! The stabilizer's feedback laws on synthetic sensor readings (HRP-2 model, half-sitting).

use std::path::PathBuf;

use model::Model;
use model::urdf::RootJoint;
use nalgebra::{DVector, Rotation3, Vector2, Vector3};
use stabilizer::{SolePlan, Stabilizer, StabilizerInput, StabilizerParams, Support, Wrench};

struct Fixture {
    model: Model,
    q: DVector<f64>,
    soles: [SolePlan; 2],
    sensors: [model::Se3; 2],
    imu: model::Se3,
}

fn fixture() -> Fixture {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2");
    let model = Model::from_urdf_file(root.join("hrp2.urdf"), RootJoint::FreeFlyer).unwrap();
    let q = model::posture::Posture::from_file(root.join("half_sitting.toml"))
        .unwrap()
        .configuration(&model)
        .unwrap();
    let mut d = model::Data::new(&model);
    model::forward_kinematics(&model, &mut d, &q);
    let f = |n: &str| model::frame_placement(&model, &d, model.frame_id(n).unwrap());
    let (rs, ls) = (f("r_sole"), f("l_sole"));
    Fixture {
        soles: [
            SolePlan {
                position: rs.trans,
                yaw: 0.0,
            },
            SolePlan {
                position: ls.trans,
                yaw: 0.0,
            },
        ],
        sensors: [f("r_ankle_ft"), f("l_ankle_ft")],
        imu: f("imu"),
        q,
        model,
    }
}

/// F/T wrench (sensor frame) of a vertical force `fz` whose centre of pressure is `cop`.
fn wrench(sensor: &model::Se3, fz: f64, cop: Vector2<f64>) -> Wrench {
    let f = Vector3::new(0.0, 0.0, fz);
    let r = Vector3::new(cop.x, cop.y, 0.0) - sensor.trans;
    let t = r.cross(&f);
    Wrench {
        force: sensor.rot.transpose() * f,
        torque: sensor.rot.transpose() * t,
    }
}

fn input<'a>(fx: &'a Fixture, cop_shift: Vector2<f64>, imu_pitch: f64) -> StabilizerInput<'a> {
    let w = fx.model.total_mass() * 9.81 / 2.0;
    let zmp_ref = 0.5 * (fx.soles[0].position.xy() + fx.soles[1].position.xy());
    let r_imu = fx.imu.rot * Rotation3::from_euler_angles(0.0, imu_pitch, 0.0).matrix();
    StabilizerInput {
        q_plan: &fx.q,
        com: Vector3::new(zmp_ref.x, zmp_ref.y, 0.8),
        com_vel: Vector3::zeros(),
        zmp_ref,
        right: fx.soles[0],
        left: fx.soles[1],
        support: Support::Double,
        ft_right: wrench(&fx.sensors[0], w, fx.soles[0].position.xy() + cop_shift),
        ft_left: wrench(&fx.sensors[1], w, fx.soles[1].position.xy() + cop_shift),
        gyro: Vector3::zeros(),
        accel: r_imu.transpose() * Vector3::new(0.0, 0.0, 9.81),
    }
}

#[test]
fn bad_parameters_are_named() {
    let fx = fixture();
    let p = StabilizerParams {
        dcm_gain: 0.5,
        ..StabilizerParams::default()
    };
    let e = Stabilizer::new(&fx.model, &p).unwrap_err();
    assert!(e.to_string().contains("dcm_gain"), "{e}");
}

#[test]
fn no_error_no_correction() {
    let fx = fixture();
    let mut s = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
    let inp = input(&fx, Vector2::zeros(), 0.0);
    for _ in 0..200 {
        s.tick(&inp).unwrap();
    }
    let out = *s.output();
    assert!(
        (out.zmp_measured - inp.zmp_ref).norm() < 1e-9,
        "measured ZMP {:?}",
        out.zmp_measured
    );
    let q = s.tick(&inp).unwrap();
    let err = (q.rows(7, fx.model.nq - 7) - fx.q.rows(7, fx.model.nq - 7)).amax();
    assert!(err < 1e-6, "joint correction {err} rad without any error");
}

#[test]
fn forward_tilt_moves_the_desired_zmp_forward_and_rotates_the_waist_back() {
    let fx = fixture();
    let mut s = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
    s.tick(&input(&fx, Vector2::zeros(), 0.0)).unwrap();
    let inp = input(&fx, Vector2::zeros(), 0.05);
    for _ in 0..400 {
        s.tick(&inp).unwrap();
    }
    let out = s.output();
    assert!(out.tilt.y > 0.03, "tilt estimate {:?}", out.tilt);
    assert!(
        out.zmp_desired.x > inp.zmp_ref.x + 0.01,
        "desired ZMP {:?}",
        out.zmp_desired
    );
    assert!(
        out.attitude_correction.y < -0.01,
        "attitude correction {:?}",
        out.attitude_correction
    );
}

#[test]
fn zmp_ahead_of_desired_shifts_the_com_forward_and_lifts_the_toes() {
    let fx = fixture();
    let mut s = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
    let inp = input(&fx, Vector2::new(0.03, 0.0), 0.0);
    for _ in 0..40 {
        s.tick(&inp).unwrap();
    }
    let out = s.output();
    assert!((out.zmp_measured.x - inp.zmp_ref.x - 0.03).abs() < 1e-9);
    assert!(out.com_offset.x > 1e-4, "CoM offset {:?}", out.com_offset);
    assert!(
        out.ankle_right.y < 0.0 && out.ankle_left.y < 0.0,
        "ankle pitch {:?} {:?}",
        out.ankle_right,
        out.ankle_left
    );
}
