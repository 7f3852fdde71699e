//! Property tests of the rigid-body algorithms on the HRP-2 model and two other humanoids
//! (different trees, fixed and continuous joints, mesh references): Jacobians against
//! finite differences, CRBA against RNEA, ABA against RNEA, CoM Jacobian, ZMP, centroidal
//! dynamics.

mod common;

use model::*;
use nalgebra::{DVector, Matrix6xX, Vector3};
use proptest::prelude::*;

fn rel_err(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).amax() / (1.0 + b.amax())
}

fn models() -> &'static Vec<(&'static str, Model)> {
    static M: std::sync::OnceLock<Vec<(&'static str, Model)>> = std::sync::OnceLock::new();
    M.get_or_init(common::all_models)
}

/// Orientation difference `log(R1 R0^T)` as a world-frame rotation vector.
fn rot_log(r1: &nalgebra::Matrix3<f64>, r0: &nalgebra::Matrix3<f64>) -> Vector3<f64> {
    // vee of the skew part: sin(theta) axis, accurate for the tiny angles of finite
    // differences (acos-based logs lose half the digits there).
    let r = r1 * r0.transpose();
    Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5
}

fn check_frame_jacobians(m: &Model, seed: u64) {
    let (q, v, _) = common::random_state(m, seed);
    let mut d = Data::new(m);
    compute_joint_jacobians(m, &mut d, &q);
    update_frame_placements(m, &mut d);
    let mut jl = Matrix6xX::zeros(m.nv);
    let mut jw = Matrix6xX::zeros(m.nv);
    let mut jloc = Matrix6xX::zeros(m.nv);
    let eps = 1e-6;
    let mut dq = DVector::zeros(m.nv);
    let mut qp = q.clone();
    let mut qm = q.clone();
    let mut dp = Data::new(m);
    let mut dm = Data::new(m);
    // compute_frame_jacobian updates only the frame's chain: start it from the placements
    // of another configuration, so that a joint it missed would show.
    let mut dc = Data::new(m);
    let (q_other, _, _) = common::random_state(m, seed.wrapping_add(1));
    forward_kinematics(m, &mut dc, &q_other);
    let mut jc = Matrix6xX::zeros(m.nv);
    for f in 0..m.frames.len() {
        frame_jacobian(m, &d, f, ReferenceFrame::LocalWorldAligned, &mut jl);
        frame_jacobian(m, &d, f, ReferenceFrame::World, &mut jw);
        frame_jacobian(m, &d, f, ReferenceFrame::Local, &mut jloc);
        for (rf, full) in [
            (ReferenceFrame::LocalWorldAligned, &jl),
            (ReferenceFrame::World, &jw),
            (ReferenceFrame::Local, &jloc),
        ] {
            jc.fill(f64::NAN);
            compute_frame_jacobian(m, &mut dc, &q, f, rf, &mut jc);
            let err = (&jc - full).amax();
            assert!(
                err < 1e-12,
                "{}: frame '{}' {rf:?}: chain-only Jacobian differs by {err:e}",
                m.name,
                m.frames[f].name
            );
        }
        for k in 0..m.nv {
            dq.fill(0.0);
            dq[k] = 1.0;
            m.integrate(&q, &dq, eps, &mut qp);
            m.integrate(&q, &dq, -eps, &mut qm);
            forward_kinematics(m, &mut dp, &qp);
            forward_kinematics(m, &mut dm, &qm);
            let pp = frame_placement(m, &dp, f);
            let pm = frame_placement(m, &dm, f);
            let lin = (pp.trans - pm.trans) / (2.0 * eps);
            let ang = rot_log(&pp.rot, &pm.rot) / (2.0 * eps);
            let col = jl.column(k);
            let err = (Vector3::new(col[0], col[1], col[2]) - lin)
                .norm()
                .max((Vector3::new(col[3], col[4], col[5]) - ang).norm());
            assert!(
                err < 1e-6,
                "{}: frame '{}' dof {k}: |J - FD| = {err:e}",
                m.name,
                m.frames[f].name
            );
            // World and Local columns are the same motion in other coordinates.
            let omf = d.omf[f];
            let mw = Motion::from_vector(&jw.column(k).into_owned());
            let ml = Motion::from_vector(&jloc.column(k).into_owned());
            let back = omf.act_inv_motion(&mw);
            assert!((back.to_vector() - ml.to_vector()).amax() < 1e-10);
        }
        // frame_velocity agrees with J v.
        forward_kinematics_v(m, &mut dp, &q, &v);
        let fv = frame_velocity(m, &dp, f, ReferenceFrame::LocalWorldAligned).to_vector();
        let jv = &jl * &v;
        assert!(
            (fv - jv).amax() < 1e-10,
            "frame velocity of '{}'",
            m.frames[f].name
        );
    }
}

fn check_crba_rnea_aba(m: &Model, seed: u64) {
    let (q, v, a) = common::random_state(m, seed);
    let mut d = Data::new(m);
    let tau = rnea(m, &mut d, &q, &v, &a).clone();
    let nle = nonlinear_effects(m, &mut d, &q, &v).clone();
    let mm = crba(m, &mut d, &q).clone();
    let lhs = &mm * &a + &nle;
    assert!(
        rel_err(&lhs, &tau) < 1e-9,
        "{}: CRBA a + b vs RNEA: {:e}",
        m.name,
        rel_err(&lhs, &tau)
    );
    assert!((&mm - mm.transpose()).amax() < 1e-12);
    let ddq = aba(m, &mut d, &q, &v, &tau, None).clone();
    assert!(
        rel_err(&ddq, &a) < 1e-9,
        "{}: ABA(RNEA(a)) vs a: {:e}",
        m.name,
        rel_err(&ddq, &a)
    );
    // Gravity torques = RNEA at rest.
    let g = gravity_torques(m, &mut d, &q).clone();
    let z = DVector::zeros(m.nv);
    let g2 = rnea(m, &mut d, &q, &z, &z).clone();
    assert!(rel_err(&g, &g2) < 1e-12);
    // With external forces: ABA(RNEA_ext(a)) = a.
    let mut fext = vec![Force::zero(); m.njoints];
    for (j, f) in fext.iter_mut().enumerate().skip(1) {
        let s = (j as f64 + seed as f64).sin();
        *f = Force::new(Vector3::new(s, 2.0 * s, -3.0), Vector3::new(0.1, -s, 0.3));
    }
    let tau_e = rnea_ext(m, &mut d, &q, &v, &a, &fext).clone();
    let ddq_e = aba(m, &mut d, &q, &v, &tau_e, Some(&fext)).clone();
    assert!(
        rel_err(&ddq_e, &a) < 1e-9,
        "{}: ABA with fext: {:e}",
        m.name,
        rel_err(&ddq_e, &a)
    );
}

fn check_com_and_centroidal(m: &Model, seed: u64) {
    let (q, v, a) = common::random_state(m, seed);
    let mut d = Data::new(m);
    let jc = jacobian_center_of_mass(m, &mut d, &q).clone();
    center_of_mass_v(m, &mut d, &q, &v);
    let jv = &jc * &v;
    assert!((jv - d.vcom).amax() < 1e-10, "{}: J_com v != vcom", m.name);
    // CoM velocity by finite differences.
    let c0 = center_of_mass(m, &mut d, &q);
    let mut q1 = q.clone();
    m.integrate(&q, &v, 1e-7, &mut q1);
    let c1 = center_of_mass(m, &mut d, &q1);
    center_of_mass_v(m, &mut d, &q, &v);
    assert!(((c1 - c0) / 1e-7 - d.vcom).amax() < 1e-5);
    // Static ZMP = ground projection of the CoM.
    let z = DVector::zeros(m.nv);
    let c = center_of_mass(m, &mut d, &q);
    let p = multibody_zmp(m, &mut d, &q, &z, &z, 0.0).unwrap();
    assert!(
        (p.x - c.x).abs() < 1e-9 && (p.y - c.y).abs() < 1e-9,
        "{}: static ZMP",
        m.name
    );
    let p2 = multibody_zmp(m, &mut d, &q, &z, &z, 0.37).unwrap();
    assert!((p2.x - c.x).abs() < 1e-9 && (p2.y - c.y).abs() < 1e-9);
    // Centroidal momentum: A_g v = h_g, and the rate equals the total external wrench.
    let ag = ccrba(m, &mut d, &q).clone();
    let h = centroidal_momentum(m, &mut d, &q, &v);
    assert!(
        (&ag * &v - h.to_vector()).amax() < 1e-10,
        "{}: A_g v",
        m.name
    );
    let dh = centroidal_momentum_rate(m, &mut d, &q, &v, &a);
    let com = d.com;
    let mass = m.total_mass();
    let w = required_external_wrench(m, &mut d, &q, &v, &a);
    let total_lin = w.lin + m.gravity * mass;
    let total_ang_g = w.ang - com.cross(&w.lin);
    assert!((dh.lin - total_lin).amax() < 1e-9 * (1.0 + total_lin.amax()));
    assert!((dh.ang - total_ang_g).amax() < 1e-9 * (1.0 + total_ang_g.amax()));
    // Centroidal momentum rate by finite differences of h along (v, a).
    let eps = 1e-6;
    let mut qp = q.clone();
    m.integrate(&q, &v, eps, &mut qp);
    let vp = &v + &a * eps;
    let mut qm = q.clone();
    m.integrate(&q, &v, -eps, &mut qm);
    let vm = &v - &a * eps;
    let hp = centroidal_momentum(m, &mut d, &qp, &vp).to_vector();
    let hm = centroidal_momentum(m, &mut d, &qm, &vm).to_vector();
    let fd = (hp - hm) / (2.0 * eps);
    assert!(
        (fd - dh.to_vector()).amax() < 1e-5 * (1.0 + dh.to_vector().amax()),
        "{}: dh_g vs finite differences",
        m.name
    );
}

fn check_energy(m: &Model, seed: u64) {
    let mut m = m.clone();
    m.armature.fill(0.0);
    let (q, v, _) = common::random_state(&m, seed);
    let mut d = Data::new(&m);
    let mm = crba(&m, &mut d, &q).clone();
    forward_kinematics_v(&m, &mut d, &q, &v);
    let ke = kinetic_energy(&m, &d);
    let ke2 = 0.5 * v.dot(&(&mm * &v));
    assert!((ke - ke2).abs() < 1e-10 * (1.0 + ke));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, ..ProptestConfig::default() })]

    #[test]
    fn frame_jacobians_equal_finite_differences(seed in 0u64..1_000_000) {
        for (_, m) in models() {
            check_frame_jacobians(m, seed);
        }
    }

    #[test]
    fn crba_rnea_aba_agree(seed in 0u64..1_000_000) {
        for (_, m) in models() {
            check_crba_rnea_aba(m, seed);
        }
    }

    #[test]
    fn com_zmp_and_centroidal_dynamics(seed in 0u64..1_000_000) {
        for (_, m) in models() {
            check_com_and_centroidal(m, seed);
        }
    }

    #[test]
    fn kinetic_energy_matches_mass_matrix(seed in 0u64..1_000_000) {
        for (_, m) in models() {
            check_energy(m, seed);
        }
    }
}

#[test]
fn integrate_and_difference_are_inverse() {
    for (_, m) in models() {
        let (q, v, _) = common::random_state(m, 7);
        let mut q1 = q.clone();
        m.integrate(&q, &v, 0.3, &mut q1);
        let mut dv = DVector::zeros(m.nv);
        m.difference(&q, &q1, &mut dv);
        assert!((dv - &v * 0.3).amax() < 1e-9);
    }
}
