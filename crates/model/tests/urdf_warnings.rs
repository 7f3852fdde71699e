//! URDF loading of what real files contain (issue 9: the causes that made 31 of the 69
//! files of a public collection fail): each case loads, with the exact warning naming the
//! link or joint, and is refused under strict loading when it is questionable.

use model::urdf::{LoadOptions, LoadWarning, RootJoint};
use model::{Data, JointKind, Model, ModelError};
use nalgebra::DVector;

const BOX_INERTIA: &str = r#"<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>"#;

fn link(name: &str) -> String {
    format!(r#"<link name="{name}"><inertial><mass value="1"/>{BOX_INERTIA}</inertial></link>"#)
}

fn link_with_inertia(name: &str, m: f64, i: [f64; 6]) -> String {
    format!(
        r#"<link name="{name}"><inertial><mass value="{m}"/><inertia ixx="{}" ixy="{}" ixz="{}" iyy="{}" iyz="{}" izz="{}"/></inertial></link>"#,
        i[0], i[1], i[2], i[3], i[4], i[5]
    )
}

fn revolute(name: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><origin xyz="0 0 -0.1"/><parent link="{parent}"/><child link="{child}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>"#
    )
}

fn robot(body: &str) -> String {
    format!(r#"<?xml version="1.0"?><robot name="r">{body}</robot>"#)
}

fn lenient(xml: &str) -> (Model, Vec<LoadWarning>) {
    Model::from_urdf_str_with_options(xml, &LoadOptions::new(RootJoint::FreeFlyer))
        .unwrap_or_else(|e| panic!("should load: {e}"))
}

fn strict(xml: &str) -> Result<(Model, Vec<LoadWarning>), ModelError> {
    Model::from_urdf_str_with_options(xml, &LoadOptions::new(RootJoint::FreeFlyer).strict(true))
}

/// The strict error's text, which must be the warning's with the strict note.
#[track_caller]
fn assert_strict_refuses(xml: &str, warning: &LoadWarning) {
    match strict(xml) {
        Err(e @ ModelError::Invalid { .. }) => assert_eq!(
            e.to_string(),
            format!(
                "invalid URDF: {}: {} (refused under strict loading)",
                warning.element, warning.message
            )
        ),
        Err(e) => panic!("expected ModelError::Invalid, got {e:?}"),
        Ok(_) => panic!("strict loading should refuse"),
    }
}

#[track_caller]
fn single_warning(w: &[LoadWarning]) -> &LoadWarning {
    assert_eq!(w.len(), 1, "expected one warning, got {w:?}");
    &w[0]
}

#[test]
fn point_mass_loads_without_warning_even_when_strict() {
    // A camera optical frame with a mass and no rotational inertia (Talos
    // rgbd_optical_frame): physically a point mass.
    let xml = robot(&format!(
        "{}{}{}",
        link("base"),
        link_with_inertia("rgbd_optical_frame", 0.2, [0.0; 6]),
        revolute("j", "base", "rgbd_optical_frame")
    ));
    let (m, w) = lenient(&xml);
    assert!(w.is_empty(), "{w:?}");
    let (_, w) = strict(&xml).unwrap();
    assert!(w.is_empty());
    assert!((m.total_mass() - 1.2).abs() < 1e-15);
    let j = m.joint_id("j").unwrap();
    assert_eq!(m.inertias[j].mass, 0.2);
}

#[test]
fn rounding_noise_in_a_principal_moment_is_a_zero() {
    // The principal moments of ixx = iyy = 1.5e-6, ixy = 1.5e-6, izz = 0 are (0, 0, 3e-6)
    // up to rounding (numerically about -2.2e-22): a valid rod-like tensor would be
    // (0, 3e-6, 3e-6); this one violates the triangle inequality, and only that is said.
    let xml = robot(&format!(
        "{}{}{}",
        link_with_inertia("base", 1.0, [1.5e-6, 1.5e-6, 0.0, 1.5e-6, 0.0, 0.0]),
        link("a"),
        revolute("j", "base", "a")
    ));
    let (_, w) = lenient(&xml);
    let w = single_warning(&w);
    assert_eq!(w.element, "link 'base'");
    assert!(
        w.message
            .starts_with("inertia tensor violates the triangle inequality: principal moments "),
        "{w}"
    );
    assert!(!w.message.contains("semi-definite"), "{w}");
    // A thin rod (0, I, I) with the same rounding is fine.
    let rod = robot(&format!(
        "{}{}{}",
        link("base"),
        link_with_inertia("rod", 1.0, [1.5e-6, -1.5e-6, 0.0, 1.5e-6, 0.0, 3e-6]),
        revolute("j", "base", "rod")
    ));
    let (_, w) = strict(&rod).unwrap();
    assert!(w.is_empty(), "{w:?}");
}

#[test]
fn tiny_negative_moment_from_rounding_is_accepted() {
    // Principal moments (-2.2e-22, 1e-6, 1e-6): the negative one is rounding of zero.
    let xml = robot(&format!(
        "{}{}{}",
        link("base"),
        link_with_inertia("l", 1.0, [-2.2e-22, 0.0, 0.0, 1e-6, 0.0, 1e-6]),
        revolute("j", "base", "l")
    ));
    let (_, w) = strict(&xml).unwrap();
    assert!(w.is_empty(), "{w:?}");
}

#[test]
fn indefinite_inertia_warns_naming_the_link_and_strict_refuses() {
    let xml = robot(&format!(
        "{}{}{}",
        link("base"),
        link_with_inertia(
            "base_antenna_left_link",
            0.1,
            [1e-8, 0.0, 0.0, -3.5e-8, 0.0, 9e-8]
        ),
        revolute("j", "base", "base_antenna_left_link")
    ));
    let (_, w) = lenient(&xml);
    let w0 = single_warning(&w);
    assert_eq!(w0.element, "link 'base_antenna_left_link'");
    assert_eq!(
        w0.message,
        "inertia tensor is not positive semi-definite (principal moments -3.500000e-8, \
         1.000000e-8, 9.000000e-8 kg m^2); used as written"
    );
    assert_strict_refuses(&xml, w0);
}

#[test]
fn triangle_inequality_violation_warns_and_strict_refuses() {
    let xml = robot(&format!(
        "{}{}{}",
        link("base"),
        link_with_inertia("RShoulderYawLink", 1.0, [0.1, 0.0, 0.0, 0.1, 0.0, 0.3]),
        revolute("RShoulderYaw", "base", "RShoulderYawLink")
    ));
    let (m, w) = lenient(&xml);
    let w0 = single_warning(&w);
    assert_eq!(w0.element, "link 'RShoulderYawLink'");
    assert_eq!(
        w0.message,
        "inertia tensor violates the triangle inequality: principal moments 1.000000e-1 + \
         1.000000e-1 < 3.000000e-1 kg m^2; used as written"
    );
    assert_eq!(w0.to_string(), format!("{}: {}", w0.element, w0.message));
    assert_strict_refuses(&xml, w0);
    // Used as written.
    let j = m.joint_id("RShoulderYaw").unwrap();
    assert!((m.inertias[j].inertia_com[(2, 2)] - 0.3).abs() < 1e-15);
    // The lenient API without warnings loads it too.
    Model::from_urdf_str(&xml, RootJoint::FreeFlyer).unwrap();
}

#[test]
fn texture_without_filename_is_ignored_with_a_warning() {
    // iCub: `<texture />` inside materials, robot-level and in a visual.
    let xml = r#"<?xml version="1.0"?><robot name="icub">
      <material name="LightGrey"><color rgba="0.7 0.7 0.7 1"/><texture /></material>
      <link name="base"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
        <visual><geometry><box size="1 1 1"/></geometry>
          <material name="metal"><color rgba="0.1 0.2 0.3 1"/><texture/></material></visual>
        <visual><geometry><box size="1 1 1"/></geometry>
          <material name="metal"><texture></texture></material></visual>
        <visual><geometry><box size="1 1 1"/></geometry>
          <material name="skin"><texture filename="package://skin.png"/></material></visual>
      </link></robot>"#;
    let (m, w) = lenient(xml);
    let pairs: Vec<(&str, &str)> = w
        .iter()
        .map(|w| (w.element.as_str(), w.message.as_str()))
        .collect();
    assert_eq!(
        pairs,
        vec![
            (
                "material 'LightGrey'",
                "<texture> without a filename (line 2) ignored"
            ),
            (
                "material 'metal'",
                "2 <texture> elements without a filename (the first at line 5) ignored"
            ),
        ]
    );
    // The colours survive; the texture with a file name is kept by urdf-rs (no warning).
    assert_eq!(m.geometries[0].rgba, Some([0.1, 0.2, 0.3, 1.0]));
    assert_eq!(m.geometries.len(), 3);
    assert_strict_refuses(xml, &w[0]);
}

#[test]
fn revolute_without_limit_is_unbounded_with_a_warning() {
    let xml = robot(&format!(
        r#"{}{}<joint name="joint1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="1 0 0"/></joint>"#,
        link("base"),
        link("a")
    ));
    let (m, w) = lenient(&xml);
    let w0 = single_warning(&w);
    assert_eq!(w0.element, "joint 'joint1'");
    assert_eq!(
        w0.message,
        "revolute joint has no <limit> (or an all-zero one): position, velocity and effort unbounded"
    );
    assert_strict_refuses(&xml, w0);
    let j = m.joint_id("joint1").unwrap();
    assert!(matches!(m.kinds[j], JointKind::Revolute { .. }));
    let (iq, iv) = (m.idx_q[j], m.idx_v[j]);
    assert_eq!(m.lower_position_limit[iq], f64::NEG_INFINITY);
    assert_eq!(m.upper_position_limit[iq], f64::INFINITY);
    assert_eq!(m.velocity_limit[iv], f64::INFINITY);
    assert_eq!(m.effort_limit[iv], f64::INFINITY);
}

#[test]
fn robot_without_name_is_named_after_its_root_link() {
    let xml = format!(
        r#"<robot>{}{}{}</robot>"#,
        link("base_link"),
        link("a"),
        revolute("j", "base_link", "a")
    );
    let (m, w) = lenient(&xml);
    let w0 = single_warning(&w);
    assert_eq!(w0.element, "robot (unnamed)");
    assert_eq!(
        w0.message,
        "has no name; the model is named after its root link 'base_link'"
    );
    assert_eq!(m.name, "base_link");
    assert_strict_refuses(&xml, w0);
    // An unnamed robot without links (ur3.urdf of the collection) is still refused.
    let e = Model::from_urdf_str("<robot></robot>", RootJoint::FreeFlyer).unwrap_err();
    assert_eq!(e.to_string(), "invalid URDF: robot (unnamed): has no links");
}

#[test]
fn mimic_joint_is_independent_with_a_warning() {
    let xml = robot(&format!(
        r#"{}{}{}{}<joint name="finger2" type="prismatic"><parent link="base"/><child link="b"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="finger1" multiplier="-1" offset="0.01"/></joint>"#,
        link("base"),
        link("a"),
        link("b"),
        revolute("finger1", "base", "a")
    ));
    let (m, w) = lenient(&xml);
    let w0 = single_warning(&w);
    assert_eq!(w0.element, "joint 'finger2'");
    assert_eq!(
        w0.message,
        "mimics joint 'finger1' (multiplier -1, offset 0.01); loaded as an independent joint"
    );
    assert_eq!(m.nv, 6 + 2);
    assert_strict_refuses(&xml, w0);
}

#[test]
fn package_meshes_transmissions_gazebo_and_xacro_elements_are_ignored() {
    let xml = format!(
        r#"<?xml version="1.0"?><robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">
        <xacro:property name="unused" value="1"/>
        <link name="base"><inertial><mass value="1"/>{BOX_INERTIA}</inertial>
          <visual><geometry><mesh filename="package://r_description/meshes/base.dae" scale="1 1 1"/></geometry></visual></link>
        <link name="a"/>
        <joint name="c" type="continuous"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint>
        <transmission name="t"><type>transmission_interface/SimpleTransmission</type>
          <joint name="c"><hardwareInterface>EffortJointInterface</hardwareInterface></joint></transmission>
        <gazebo reference="base"><material>Gazebo/Grey</material></gazebo>
        </robot>"#
    );
    let (m, w) = strict(&xml).unwrap();
    assert!(w.is_empty(), "{w:?}");
    assert_eq!(m.nv, 7);
    // The massless leaf "a" on a continuous joint: kinematics and inverse dynamics work.
    let mut data = Data::new(&m);
    let q = m.neutral();
    let v = DVector::zeros(m.nv);
    model::rnea(&m, &mut data, &q, &v, &v);
    assert!(data.tau.iter().all(|t| t.is_finite()));
}
