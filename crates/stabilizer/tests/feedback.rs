//! The stabilizer's feedback laws on synthetic sensor readings (HRP-2 model, half-sitting).

use std::path::PathBuf;

use model::Model;
use model::urdf::RootJoint;
use nalgebra::{DVector, Rotation3, Vector2, Vector3};
use stabilizer::{
    SensorLoad, SolePlan, Stabilizer, StabilizerInput, StabilizerParams, Support, Wrench,
    zmp_from_wrenches,
};

struct Fixture {
    model: Model,
    q: DVector<f64>,
    soles: [SolePlan; 2],
    sensors: [Sensor; 2],
    imu: model::Se3,
}

/// An ankle F/T sensor: its pose and the foot below it.
struct Sensor {
    pose: model::Se3,
    load: SensorLoad,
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
        sensors: [
            Sensor {
                pose: f("r_ankle_ft"),
                load: SensorLoad::of_frame(&model, "r_ankle_ft").unwrap(),
            },
            Sensor {
                pose: f("l_ankle_ft"),
                load: SensorLoad::of_frame(&model, "l_ankle_ft").unwrap(),
            },
        ],
        imu: f("imu"),
        q,
        model,
    }
}

/// F/T reading (sensor frame) of a foot at rest on which the ground exerts a vertical force
/// `fz` with centre of pressure `cop`: that wrench plus the foot's own weight, which hangs
/// on the sensor.
fn wrench(sensor: &Sensor, fz: f64, cop: Vector2<f64>) -> Wrench {
    let s = &sensor.pose;
    let f = Vector3::new(0.0, 0.0, fz);
    let t = (Vector3::new(cop.x, cop.y, 0.0) - s.trans).cross(&f);
    let g = Vector3::new(0.0, 0.0, -9.81 * sensor.load.mass);
    let c = s.rot * sensor.load.com;
    Wrench {
        force: s.rot.transpose() * (f + g),
        torque: s.rot.transpose() * (t + c.cross(&g)),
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
        com_height: None,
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
    // 6 s: the accelerometer pulls the estimate with a 4 s time constant.
    for _ in 0..1200 {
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

/// The soles' heights (right, left) in the waist frame of the corrected configuration.
fn sole_heights_in_waist(fx: &Fixture, q: &DVector<f64>) -> (f64, f64) {
    let mut d = model::Data::new(&fx.model);
    model::forward_kinematics(&fx.model, &mut d, q);
    let f = |n: &str| model::frame_placement(&fx.model, &d, fx.model.frame_id(n).unwrap());
    let w = f("BODY").inverse();
    (w.mul(&f("r_sole")).trans.z, w.mul(&f("l_sole")).trans.z)
}

#[test]
fn force_difference_control_lifts_the_overloaded_foot() {
    let fx = fixture();
    let mut s = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
    let (r0, l0) = sole_heights_in_waist(&fx, &fx.q);
    // Double support, ZMP reference midway: the desired split is about even, but the left foot
    // carries 70 % of the weight.
    let w = fx.model.total_mass() * 9.81;
    let mut inp = input(&fx, Vector2::zeros(), 0.0);
    inp.ft_right = wrench(&fx.sensors[0], 0.3 * w, fx.soles[0].position.xy());
    inp.ft_left = wrench(&fx.sensors[1], 0.7 * w, fx.soles[1].position.xy());
    for _ in 0..20 {
        s.tick(&inp).unwrap();
    }
    let out = *s.output();
    // (the desired ZMP moves a little with the DCM and CoM feedback of the off-centre ZMP)
    assert!(
        out.desired_forces.y < 0.6 * w && out.desired_forces.x > 0.4 * w,
        "desired split {:?}",
        out.desired_forces
    );
    assert!(
        out.foot_height_difference > 1e-4,
        "Δz = {}",
        out.foot_height_difference
    );
    let q = s.tick(&inp).unwrap().clone();
    let (r1, l1) = sole_heights_in_waist(&fx, &q);
    assert!(
        (l1 - l0) > 4e-5 && (r1 - r0) < -4e-5,
        "left sole moved {} m, right {} m",
        l1 - l0,
        r1 - r0
    );
    // Single support on the right: the swing (left) foot touching the ground early (its
    // desired force is 0) is lifted as well.
    let mut s = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
    inp.support = Support::Right;
    inp.zmp_ref = fx.soles[0].position.xy();
    inp.ft_right = wrench(&fx.sensors[0], 0.8 * w, fx.soles[0].position.xy());
    inp.ft_left = wrench(&fx.sensors[1], 0.2 * w, fx.soles[1].position.xy());
    for _ in 0..20 {
        s.tick(&inp).unwrap();
    }
    let out = *s.output();
    assert!(
        out.desired_forces.y.abs() < 1e-9,
        "{:?}",
        out.desired_forces
    );
    assert!(
        out.foot_height_difference > 1e-4,
        "Δz = {}",
        out.foot_height_difference
    );
}

/// The foot below each ankle sensor is the 1.2 kg foot link, its centre of mass below the
/// sensor; a foot at rest reads the ground's wrench less its weight, and
/// [`SensorLoad::contact_wrench`] recovers the ground's centre of pressure exactly
/// (without it the ZMP is off by `m_f g |c_f - p| / f_z`, here several millimetres).
#[test]
fn foot_weight_is_compensated() {
    const G: Vector3<f64> = Vector3::new(0.0, 0.0, 9.81);
    let fx = fixture();
    for (k, s) in fx.sensors.iter().enumerate() {
        assert!(
            (s.load.mass - 1.2).abs() < 1e-9,
            "foot mass {}",
            s.load.mass
        );
        assert!(s.load.com.z < -0.05, "foot CoM {:?}", s.load.com);
        for (fz, dx, dy) in [(570.0, 0.08, -0.05), (130.0, -0.09, 0.06), (20.0, 0.0, 0.0)] {
            let cop = fx.soles[k].position.xy() + Vector2::new(dx, dy);
            let reading = wrench(s, fz, cop);
            assert!((reading.force.z - (fz - 1.2 * 9.81)).abs() < 1e-9);
            let raw = zmp_from_wrenches(&[s.pose], &[reading], 0.0, 0.0).unwrap();
            let w = s.load.contact_wrench(&s.pose, &reading, &G);
            let p = zmp_from_wrenches(&[s.pose], &[w], 0.0, 0.0).unwrap();
            assert!((p - cop).norm() < 1e-9, "compensated {p:?} vs {cop:?}");
            assert!((raw - cop).norm() > 1e-4, "the weight matters: {raw:?}");
        }
    }
    // A foot in the air reads (minus) its weight; left out of the ZMP, it does not move it.
    let air = fx.sensors[1].load.contact_wrench(
        &fx.sensors[1].pose,
        &wrench(&fx.sensors[1], 0.0, Vector2::zeros()),
        &G,
    );
    assert!(air.force.norm() < 1e-9 && air.torque.norm() < 1e-9);
    let cop = fx.soles[0].position.xy();
    let r = fx.sensors[0].load.contact_wrench(
        &fx.sensors[0].pose,
        &wrench(&fx.sensors[0], 570.0, cop),
        &G,
    );
    let p = zmp_from_wrenches(
        &[fx.sensors[0].pose, fx.sensors[1].pose],
        &[r, air],
        0.0,
        10.0,
    );
    assert!((p.unwrap() - cop).norm() < 1e-9);
    assert!(zmp_from_wrenches(&[fx.sensors[1].pose], &[air], 0.0, 10.0).is_none());
}

/// The planned CoM height is an input: a lower CoM (larger `ω`) weighs the DCM's velocity
/// term less and the tilt lever less; a bad height is an error naming it.
#[test]
fn planned_com_height_is_an_input() {
    let fx = fixture();
    let mut st = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
    let mut inp = input(&fx, Vector2::zeros(), 0.02);
    inp.com_height = Some(f64::NAN);
    let e = st.tick(&inp).unwrap_err();
    assert!(e.to_string().contains("com_height"), "{e}");
    inp.com_height = Some(-0.1);
    assert!(st.tick(&inp).is_err());
    // The same tilt: the CoM error estimate is `z_c θ`, proportional to the height.
    let dcm = |z: Option<f64>| {
        let mut st = Stabilizer::new(&fx.model, &StabilizerParams::default()).unwrap();
        let mut inp = input(&fx, Vector2::zeros(), 0.02);
        inp.com_height = z;
        st.tick(&inp).unwrap();
        st.output().dcm_error
    };
    let (nominal, default, low) = (dcm(Some(0.807)), dcm(None), dcm(Some(0.707)));
    assert!((nominal - default).norm() < 1e-12);
    assert!(nominal.x.abs() > 1e-7, "{nominal:?}");
    assert!(
        (low.x / nominal.x - 0.707 / 0.807).abs() < 1e-6,
        "{low:?} vs {nominal:?}"
    );
}

/// A foot accelerating in the air reads its inertia, `-m (a - g)` at its centre of mass;
/// given the specific force, the compensation returns a zero contact wrench.
#[test]
fn foot_inertia_is_compensated() {
    let fx = fixture();
    let s = &fx.sensors[0];
    let sf = Vector3::new(3.0, -2.0, 9.81 + 30.0);
    let fi = -sf * s.load.mass;
    let c = s.pose.rot * s.load.com;
    let reading = Wrench {
        force: s.pose.rot.transpose() * fi,
        torque: s.pose.rot.transpose() * c.cross(&fi),
    };
    let w = s.load.contact_wrench(&s.pose, &reading, &sf);
    assert!(w.force.norm() < 1e-9 && w.torque.norm() < 1e-9, "{w:?}");
    // Taken for a foot at rest it would read as a 36 N contact.
    let g = s
        .load
        .contact_wrench(&s.pose, &reading, &Vector3::new(0.0, 0.0, 9.81));
    assert!((g.force.z + 36.0).abs() < 0.1, "{g:?}");
}
