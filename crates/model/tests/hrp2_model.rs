//! Golden figures of the HRP-2-class model at half-sitting (from the robot's public
//! software, see shared/reference/hrp2.md).

mod common;

use model::*;

fn half_sitting() -> (Model, nalgebra::DVector<f64>) {
    let m = common::hrp2(true);
    let p = model::posture::Posture::from_file(
        common::workspace().join("robots/hrp2/half_sitting.toml"),
    )
    .unwrap();
    let q = p.configuration(&m).unwrap();
    (m, q)
}

#[test]
fn joint_order_is_the_robots() {
    let m = common::hrp2(false);
    let names: Vec<&str> = m.actuated_joint_names().collect();
    let mut expected = Vec::new();
    for (p, n) in [
        ("RLEG", 6),
        ("LLEG", 6),
        ("CHEST", 2),
        ("HEAD", 2),
        ("RARM", 7),
        ("LARM", 7),
    ] {
        for k in 0..n {
            expected.push(format!("{p}_JOINT{k}"));
        }
    }
    assert_eq!(names, expected);
    assert_eq!(m.nq, 37);
    assert_eq!(m.nv, 36);
}

#[test]
fn half_sitting_geometry_matches_the_robot() {
    let (m, q) = half_sitting();
    let mut d = Data::new(&m);
    forward_kinematics(&m, &mut d, &q);
    update_frame_placements(&m, &mut d);
    let waist = d.omi[1];
    for sole in ["r_sole", "l_sole"] {
        let s = d.omf[m.frame_id(sole).unwrap()];
        let h = waist.trans.z - s.trans.z;
        assert!((h - 0.6487019).abs() < 1e-6, "{sole}: waist height {h}");
        let exact = 0.3 * 0.453786f64.cos() + 0.3 * (0.872665f64 - 0.453786).cos() + 0.105;
        assert!((h - exact).abs() < 1e-9, "{sole}: {h} vs {exact}");
    }
    // Ankle ahead of the hip.
    for (hip, ankle) in [
        ("RLEG_JOINT2", "RLEG_JOINT4"),
        ("LLEG_JOINT2", "LLEG_JOINT4"),
    ] {
        let h = d.omi[m.joint_id(hip).unwrap()].trans;
        let a = d.omi[m.joint_id(ankle).unwrap()].trans;
        let exact = 0.3 * 0.453786f64.sin() - 0.3 * (0.872665f64 - 0.453786).sin();
        assert!(
            (a.x - h.x - exact).abs() < 1e-9,
            "ankle ahead {}",
            a.x - h.x
        );
        assert!((a.x - h.x - 0.0094904).abs() < 1e-6);
    }
}

#[test]
fn mass_and_com_at_half_sitting() {
    let (m, q) = half_sitting();
    assert!(
        (m.total_mass() - 58.0).abs() < 0.5,
        "mass {}",
        m.total_mass()
    );
    let mut d = Data::new(&m);
    let c = center_of_mass(&m, &mut d, &q);
    update_frame_placements(&m, &mut d);
    let rs = d.omf[m.frame_id("r_sole").unwrap()].trans;
    let ls = d.omf[m.frame_id("l_sole").unwrap()].trans;
    let h = c.z - rs.z;
    assert!((0.80..=0.814).contains(&h), "CoM height {h}");
    let ra = d.omi[m.joint_id("RLEG_JOINT5").unwrap()].trans;
    let la = d.omi[m.joint_id("LLEG_JOINT5").unwrap()].trans;
    let mid = (ra + la) / 2.0;
    assert!(
        (c.x - mid.x).abs() < 0.01 && (c.y - mid.y).abs() < 1e-9,
        "CoM {c:?} ankles {mid:?}"
    );
    assert!((rs.z - ls.z).abs() < 1e-12);
}
