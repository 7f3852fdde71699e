//! URDF loading: one test per malformed case (each checks the error variant and that the
//! message names the culprit element), and positive tests of the loader's semantics
//! (extensions ignored, meshes not opened, fixed-joint merging, frames, inertial origins).
//!
//! Kinematics here are computed by a small forward-kinematics helper of this file, not by
//! the crate's algorithms, so that the loader is checked independently.

use std::path::PathBuf;

use model::posture::{Posture, load_robot};
use model::urdf::{LoadOptions, RootJoint};
use model::{FrameKind, GeometryRole, JointKind, Model, ModelError, Se3, Shape};
use nalgebra::{DVector, Matrix3, Rotation3, Unit, Vector3};

const BOX_INERTIA: &str = r#"<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>"#;

/// A link with mass `m` at `com` and a valid inertia.
fn link(name: &str, m: f64, com: &str) -> String {
    format!(
        r#"<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{m}"/>{BOX_INERTIA}</inertial></link>"#
    )
}

fn revolute(name: &str, parent: &str, child: &str, xyz: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><origin xyz="{xyz}"/><parent link="{parent}"/><child link="{child}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>"#
    )
}

fn robot(body: &str) -> String {
    format!(r#"<?xml version="1.0"?><robot name="r">{body}</robot>"#)
}

fn load(body: &str) -> Result<Model, ModelError> {
    Model::from_urdf_str(&robot(body), RootJoint::FreeFlyer)
}

/// Assert an `Invalid` error whose element contains every string of `element` and whose
/// message contains `message`.
#[track_caller]
fn assert_invalid(r: Result<Model, ModelError>, element: &[&str], message: &str) {
    match r {
        Err(ModelError::Invalid {
            element: el,
            message: msg,
        }) => {
            for e in element {
                assert!(
                    el.contains(e),
                    "element {el:?} should name {e:?} (message {msg:?})"
                );
            }
            assert!(
                msg.contains(message),
                "message {msg:?} should contain {message:?}"
            );
        }
        Err(e) => panic!("expected ModelError::Invalid, got {e:?}"),
        Ok(_) => panic!("expected an error, the URDF loaded"),
    }
}

// ----------------------------------------------------------------------------------------
// Malformed URDFs
// ----------------------------------------------------------------------------------------

#[test]
fn bad_xml_is_a_parse_error() {
    let r = Model::from_urdf_str(
        r#"<robot name="r"><link name="a"></robot>"#,
        RootJoint::Fixed,
    );
    assert!(matches!(r, Err(ModelError::Parse(_))), "{r:?}");
    let r = Model::from_urdf_str("", RootJoint::Fixed);
    assert!(matches!(r, Err(ModelError::Parse(_))), "{r:?}");
    // Not a number where a number is required.
    let r = load(
        r#"<link name="a"><inertial><mass value="heavy"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>"#,
    );
    assert!(matches!(r, Err(ModelError::Parse(_))), "{r:?}");
}

#[test]
fn empty_robot() {
    assert_invalid(load(""), &["robot 'r'"], "no links");
}

#[test]
fn joint_with_missing_parent_link() {
    let body = format!(
        "{}{}",
        link("a", 1.0, "0 0 0"),
        revolute("j1", "ghost", "a", "0 0 0")
    );
    assert_invalid(load(&body), &["joint 'j1'"], "parent link 'ghost'");
}

#[test]
fn joint_with_missing_child_link() {
    let body = format!(
        "{}{}",
        link("a", 1.0, "0 0 0"),
        revolute("j1", "a", "ghost", "0 0 0")
    );
    assert_invalid(load(&body), &["joint 'j1'"], "child link 'ghost'");
}

#[test]
fn cycle_beside_a_root() {
    // a is the root; b and c form a loop b -> c -> b unreachable from it.
    let body = [
        link("a", 1.0, "0 0 0"),
        link("b", 1.0, "0 0 0"),
        link("c", 1.0, "0 0 0"),
        revolute("jbc", "b", "c", "0 0 0.1"),
        revolute("jcb", "c", "b", "0 0 0.1"),
    ]
    .concat();
    assert_invalid(load(&body), &["'b'", "'c'"], "cycle");
    let r = load(&body);
    let msg = r.unwrap_err().to_string();
    assert!(msg.contains("jbc") && msg.contains("jcb"), "{msg}");
}

#[test]
fn cycle_without_root() {
    let body = [
        link("a", 1.0, "0 0 0"),
        link("b", 1.0, "0 0 0"),
        revolute("jab", "a", "b", "0 0 0.1"),
        revolute("jba", "b", "a", "0 0 0.1"),
    ]
    .concat();
    assert_invalid(load(&body), &["'a'", "'b'"], "cycle");
}

#[test]
fn self_loop_is_a_cycle() {
    let body = [
        link("a", 1.0, "0 0 0"),
        link("b", 1.0, "0 0 0"),
        revolute("jbb", "b", "b", "0 0 0.1"),
    ]
    .concat();
    assert_invalid(load(&body), &["'b'"], "jbb");
}

#[test]
fn two_roots_are_both_named() {
    let body = [
        link("base", 1.0, "0 0 0"),
        link("arm", 1.0, "0 0 0"),
        link("stray", 1.0, "0 0 0"),
        revolute("j1", "base", "arm", "0 0 0.1"),
    ]
    .concat();
    assert_invalid(load(&body), &["'base'", "'stray'"], "root");
}

#[test]
fn link_child_of_two_joints() {
    let body = [
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0"),
        link("b", 1.0, "0 0 0"),
        revolute("j1", "base", "a", "0 0 0.1"),
        revolute("j2", "base", "b", "0 0 0.1"),
        revolute("j3", "a", "b", "0 0 0.1"),
    ]
    .concat();
    assert_invalid(load(&body), &["link 'b'"], "two joints, 'j2' and 'j3'");
}

#[test]
fn negative_mass() {
    let body = format!(
        r#"{}<link name="bad"><inertial><mass value="-1"/>{BOX_INERTIA}</inertial></link>{}"#,
        link("base", 1.0, "0 0 0"),
        revolute("j1", "base", "bad", "0 0 0")
    );
    assert_invalid(load(&body), &["link 'bad'"], "negative mass");
}

fn load_strict(body: &str) -> Result<Model, ModelError> {
    Model::from_urdf_str_with_options(
        &robot(body),
        &LoadOptions::new(RootJoint::FreeFlyer).strict(true),
    )
    .map(|(m, _)| m)
}

#[test]
fn inertia_not_positive_semi_definite_is_refused_when_strict() {
    let body = format!(
        r#"{}<link name="bad"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="-0.1" iyz="0" izz="0.1"/></inertial></link>{}"#,
        link("base", 1.0, "0 0 0"),
        revolute("j1", "base", "bad", "0 0 0")
    );
    assert_invalid(
        load_strict(&body),
        &["link 'bad'"],
        "not positive semi-definite",
    );
    load(&body).unwrap();
    // Off-diagonal terms make a tensor with positive diagonal indefinite.
    let body = format!(
        r#"{}<link name="skew"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0.5" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>{}"#,
        link("base", 1.0, "0 0 0"),
        revolute("j1", "base", "skew", "0 0 0")
    );
    assert_invalid(
        load_strict(&body),
        &["link 'skew'"],
        "not positive semi-definite",
    );
}

#[test]
fn inertia_violating_triangle_inequality_is_refused_when_strict() {
    let body = format!(
        r#"{}<link name="bad"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.3"/></inertial></link>{}"#,
        link("base", 1.0, "0 0 0"),
        revolute("j1", "base", "bad", "0 0 0")
    );
    assert_invalid(load_strict(&body), &["link 'bad'"], "triangle inequality");
}

#[test]
fn thin_disk_satisfies_triangle_inequality_with_equality() {
    // Ix = Iy = m r^2 / 4, Iz = m r^2 / 2: Ix + Iy = Iz exactly.
    let body = format!(
        r#"{}<link name="disk"><inertial><mass value="4"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/></inertial></link>{}"#,
        link("base", 1.0, "0 0 0"),
        revolute("j1", "base", "disk", "0 0 0")
    );
    load(&body).unwrap();
}

#[test]
fn duplicate_link_name() {
    let body = [
        link("base", 1.0, "0 0 0"),
        link("twin", 1.0, "0 0 0"),
        link("twin", 2.0, "0 0 0"),
        revolute("j1", "base", "twin", "0 0 0"),
    ]
    .concat();
    assert_invalid(load(&body), &["link 'twin'"], "duplicate");
}

#[test]
fn duplicate_joint_name() {
    let body = [
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0"),
        link("b", 1.0, "0 0 0"),
        revolute("j1", "base", "a", "0 0 0"),
        revolute("j1", "a", "b", "0 0 0"),
    ]
    .concat();
    assert_invalid(load(&body), &["joint 'j1'"], "duplicate");
}

#[test]
fn lower_limit_above_upper() {
    let body = format!(
        r#"{}{}<joint name="jl" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/></joint>"#,
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0")
    );
    assert_invalid(
        load(&body),
        &["joint 'jl'"],
        "lower limit 1 is greater than upper limit -1",
    );
}

#[test]
fn revolute_without_limit_is_refused_when_strict() {
    let body = format!(
        r#"{}{}<joint name="jn" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint>"#,
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0")
    );
    assert_invalid(load_strict(&body), &["joint 'jn'"], "no <limit>");
}

#[test]
fn zero_axis() {
    let body = format!(
        r#"{}{}<joint name="jz" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#,
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0")
    );
    assert_invalid(load(&body), &["joint 'jz'"], "axis is zero");
}

#[test]
fn floating_and_planar_joints_are_unsupported() {
    for t in ["floating", "planar"] {
        let body = format!(
            r#"{}{}<joint name="jf" type="{t}"><parent link="base"/><child link="a"/></joint>"#,
            link("base", 1.0, "0 0 0"),
            link("a", 1.0, "0 0 0")
        );
        assert_invalid(
            load(&body),
            &["joint 'jf'"],
            &format!("unsupported joint type {t}"),
        );
    }
}

#[test]
fn nan_and_infinite_numbers_are_rejected() {
    // In a joint origin.
    let body = [
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0"),
        revolute("jnan", "base", "a", "0 NaN 0"),
    ]
    .concat();
    assert_invalid(load(&body), &["joint 'jnan'"], "non-finite");
    // In an inertial origin.
    let body = [link("base", 1.0, "0 0 inf")].concat();
    assert_invalid(load(&body), &["link 'base'"], "non-finite");
    // In a mass.
    let body =
        format!(r#"<link name="m"><inertial><mass value="nan"/>{BOX_INERTIA}</inertial></link>"#);
    assert_invalid(load(&body), &["link 'm'"], "non-finite");
    // In an inertia.
    let body = r#"<link name="i"><inertial><mass value="1"/><inertia ixx="inf" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>"#;
    assert_invalid(load(body), &["link 'i'"], "non-finite");
    // In an axis.
    let body = format!(
        r#"{}{}<joint name="jax" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 nan 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#,
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0")
    );
    assert_invalid(load(&body), &["joint 'jax'"], "non-finite");
    // In a limit.
    let body = format!(
        r#"{}{}<joint name="jlim" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="NaN" velocity="1"/></joint>"#,
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0")
    );
    assert_invalid(load(&body), &["joint 'jlim'"], "NaN");
    // In a geometry.
    let body =
        r#"<link name="g"><visual><geometry><sphere radius="nan"/></geometry></visual></link>"#;
    assert_invalid(load(body), &["link 'g'"], "non-finite");
    // In a visual origin.
    let body = r#"<link name="v"><visual><origin xyz="0 0 0" rpy="inf 0 0"/><geometry><sphere radius="0.1"/></geometry></visual></link>"#;
    assert_invalid(load(body), &["link 'v'"], "non-finite");
}

#[test]
fn negative_velocity_limit() {
    let body = format!(
        r#"{}{}<joint name="jv" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="-3"/></joint>"#,
        link("base", 1.0, "0 0 0"),
        link("a", 1.0, "0 0 0")
    );
    assert_invalid(load(&body), &["joint 'jv'"], "negative velocity");
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let r = Model::from_urdf_file("/nonexistent/robot.urdf", RootJoint::FreeFlyer);
    match r {
        Err(ModelError::Io { path, .. }) => assert!(path.contains("/nonexistent/robot.urdf")),
        other => panic!("{other:?}"),
    }
}

// ----------------------------------------------------------------------------------------
// Loader semantics
// ----------------------------------------------------------------------------------------

/// Rotation of a one-DOF joint at position `qj`.
fn joint_motion(kind: &JointKind, qj: f64) -> Se3 {
    match kind {
        JointKind::Revolute { axis } => Se3::new(
            *Rotation3::from_axis_angle(&Unit::new_normalize(*axis), qj).matrix(),
            Vector3::zeros(),
        ),
        JointKind::Prismatic { axis } => Se3::new(Matrix3::identity(), axis * qj),
        _ => Se3::identity(),
    }
}

/// World placements of every joint frame at `q` (independent of the crate's algorithms).
fn fk(m: &Model, q: &DVector<f64>) -> Vec<Se3> {
    let mut o = vec![Se3::identity(); m.njoints];
    for j in 1..m.njoints {
        let iq = m.idx_q[j];
        let motion = match m.kinds[j] {
            JointKind::FreeFlyer => model::free_flyer_placement(q, iq),
            ref k => joint_motion(k, q[iq]),
        };
        o[j] = o[m.parents[j]].mul(&m.placements[j]).mul(&motion);
    }
    o
}

fn com(m: &Model, q: &DVector<f64>) -> (f64, Vector3<f64>) {
    let o = fk(m, q);
    let mut mass = 0.0;
    let mut c = Vector3::zeros();
    for (i, oj) in m.inertias.iter().zip(&o) {
        mass += i.mass;
        c += i.mass * oj.act_point(&i.lever);
    }
    (mass, c / mass)
}

fn frame_world(m: &Model, o: &[Se3], name: &str) -> Se3 {
    let f = &m.frames[m
        .frame_id(name)
        .unwrap_or_else(|| panic!("no frame {name}"))];
    o[f.parent_joint].mul(&f.placement)
}

#[test]
fn extensions_and_package_meshes_are_ignored() {
    let xml = r#"<?xml version="1.0"?>
    <robot name="ext" xmlns:xacro="http://www.ros.org/wiki/xacro">
      <material name="blue"><color rgba="0 0 0.8 1"/></material>
      <gazebo reference="base"><material>Gazebo/Blue</material><mu1>0.9</mu1></gazebo>
      <link name="base">
        <inertial><mass value="2"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
        <visual><geometry><mesh filename="package://nowhere/meshes/base.dae" scale="0.001 0.001 0.001"/></geometry><material name="blue"/></visual>
        <collision><geometry><box size="0.1 0.2 0.3"/></geometry></collision>
      </link>
      <link name="wheel"/>
      <joint name="spin" type="continuous"><parent link="base"/><child link="wheel"/><axis xyz="0 0 2"/>
        <dynamics damping="0.1" friction="0.0"/></joint>
      <transmission name="t1"><type>transmission_interface/SimpleTransmission</type>
        <joint name="spin"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
        <actuator name="m1"><mechanicalReduction>50</mechanicalReduction></actuator></transmission>
      <ros2_control name="sys" type="system"><hardware><plugin>mock</plugin></hardware>
        <joint name="spin"><command_interface name="effort"/></joint></ros2_control>
    </robot>"#;
    let m = Model::from_urdf_str(xml, RootJoint::FreeFlyer).unwrap();
    assert_eq!((m.nq, m.nv, m.njoints), (8, 7, 3));
    assert_eq!(m.names, ["universe", "root_joint", "spin"]);
    // Continuous: infinite position, velocity and effort limits; axis normalised.
    assert_eq!(m.kinds[2], JointKind::Revolute { axis: Vector3::z() });
    assert_eq!(m.lower_position_limit[7], f64::NEG_INFINITY);
    assert_eq!(m.upper_position_limit[7], f64::INFINITY);
    assert_eq!(m.velocity_limit[6], f64::INFINITY);
    assert_eq!(m.effort_limit[6], f64::INFINITY);
    // Massless link without <inertial>.
    assert_eq!(m.inertias[2].mass, 0.0);
    // The mesh is kept by name, with its scale and the robot-level colour.
    let vis = m
        .geometries
        .iter()
        .find(|g| g.role == GeometryRole::Visual)
        .unwrap();
    assert_eq!(vis.name, "base_visual_0");
    assert_eq!(vis.link, "base");
    assert_eq!(vis.rgba, Some([0.0, 0.0, 0.8, 1.0]));
    match &vis.shape {
        Shape::Mesh { filename, scale } => {
            assert_eq!(filename, "package://nowhere/meshes/base.dae");
            assert_eq!(*scale, Vector3::repeat(0.001));
        }
        s => panic!("{s:?}"),
    }
    let col = m
        .geometries
        .iter()
        .find(|g| g.role == GeometryRole::Collision)
        .unwrap();
    assert_eq!(
        col.shape,
        Shape::Box {
            size: Vector3::new(0.1, 0.2, 0.3)
        }
    );
    assert_eq!(col.parent_joint, 1);
}

/// A chain with fixed joints in the middle and at the leaves (rotated origins everywhere).
const MERGE: &str = r#"<robot name="merge">
  <link name="pelvis"><inertial><origin xyz="0.01 0 0.02"/><mass value="5"/>
    <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.03"/></inertial></link>
  <link name="torso"><inertial><origin xyz="0 0 0.2" rpy="0.1 0.2 0.3"/><mass value="10"/>
    <inertia ixx="0.3" ixy="0.01" ixz="0" iyy="0.25" iyz="0" izz="0.2"/></inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><box size="0.2 0.3 0.4"/></geometry>
      <material name="red"><color rgba="1 0 0 1"/></material></visual></link>
  <link name="arm"><inertial><origin xyz="0 0 -0.1"/><mass value="2"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.005"/></inertial></link>
  <link name="hand"><inertial><origin xyz="0 0 -0.05" rpy="0 1.0 0"/><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial></link>
  <link name="tool"/>
  <link name="leg"><inertial><origin xyz="0 0 -0.2"/><mass value="4"/>
    <inertia ixx="0.04" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.01"/></inertial></link>
  <joint name="torso_fixed" type="fixed"><origin xyz="0 0 0.1" rpy="0 0 0.5"/>
    <parent link="pelvis"/><child link="torso"/></joint>
  <joint name="shoulder" type="revolute"><origin xyz="0 0.2 0.3" rpy="0.3 0 0"/>
    <parent link="torso"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/></joint>
  <joint name="wrist_fixed" type="fixed"><origin xyz="0 0 -0.25" rpy="0 0.4 0"/>
    <parent link="arm"/><child link="hand"/></joint>
  <joint name="tool_fixed" type="fixed"><origin xyz="0.02 0 -0.1" rpy="0.2 0 0"/>
    <parent link="hand"/><child link="tool"/></joint>
  <joint name="hip" type="prismatic"><origin xyz="0 -0.1 -0.05"/>
    <parent link="pelvis"/><child link="leg"/><axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="1"/></joint>
</robot>"#;

/// Link placements in the pelvis frame at q = 0, by hand from `MERGE`.
fn merge_link_world() -> Vec<(&'static str, f64, Se3, Se3)> {
    // (link, mass, link placement at q = 0, inertial origin)
    let torso = Se3::from_rpy_xyz([0.0, 0.0, 0.5], [0.0, 0.0, 0.1]);
    let arm = torso.mul(&Se3::from_rpy_xyz([0.3, 0.0, 0.0], [0.0, 0.2, 0.3]));
    let hand = arm.mul(&Se3::from_rpy_xyz([0.0, 0.4, 0.0], [0.0, 0.0, -0.25]));
    let leg = Se3::from_rpy_xyz([0.0; 3], [0.0, -0.1, -0.05]);
    vec![
        (
            "pelvis",
            5.0,
            Se3::identity(),
            Se3::from_rpy_xyz([0.0; 3], [0.01, 0.0, 0.02]),
        ),
        (
            "torso",
            10.0,
            torso,
            Se3::from_rpy_xyz([0.1, 0.2, 0.3], [0.0, 0.0, 0.2]),
        ),
        (
            "arm",
            2.0,
            arm,
            Se3::from_rpy_xyz([0.0; 3], [0.0, 0.0, -0.1]),
        ),
        (
            "hand",
            0.5,
            hand,
            Se3::from_rpy_xyz([0.0, 1.0, 0.0], [0.0, 0.0, -0.05]),
        ),
        (
            "leg",
            4.0,
            leg,
            Se3::from_rpy_xyz([0.0; 3], [0.0, 0.0, -0.2]),
        ),
    ]
}

#[test]
fn fixed_joints_merge_preserving_mass_com_and_frames() {
    let m = Model::from_urdf_str(MERGE, RootJoint::FreeFlyer).unwrap();
    assert_eq!(m.names, ["universe", "root_joint", "shoulder", "hip"]);
    assert_eq!(m.body_names, ["universe", "pelvis", "arm", "leg"]);
    assert_eq!((m.nq, m.nv), (9, 8));
    // Masses: pelvis + torso on the root body, arm + hand on the shoulder body.
    assert!((m.inertias[1].mass - 15.0).abs() < 1e-12);
    assert!((m.inertias[2].mass - 2.5).abs() < 1e-12);
    assert!((m.inertias[3].mass - 4.0).abs() < 1e-12);
    let links = merge_link_world();
    let total: f64 = links.iter().map(|l| l.1).sum();
    assert!((m.total_mass() - total).abs() < 1e-12);
    // CoM by summing the URDF links' masses, against the merged model's.
    let c_expected = links
        .iter()
        .map(|(_, mass, place, inertial)| *mass * place.act_point(&inertial.trans))
        .sum::<Vector3<f64>>()
        / total;
    let q0 = m.neutral();
    let (mass, c) = com(&m, &q0);
    assert!((mass - total).abs() < 1e-12);
    assert!((c - c_expected).norm() < 1e-12, "{c} vs {c_expected}");
    // The same at a bent posture: the merged hand follows the shoulder.
    let mut q = q0.clone();
    q[7] = 0.8;
    q[8] = 0.05;
    let o = fk(&m, &q);
    let (_, c_bent) = com(&m, &q);
    let mut c_sum = Vector3::zeros();
    for (name, mass, _, inertial) in &links {
        let place = frame_world(&m, &o, name);
        c_sum += *mass * place.act_point(&inertial.trans);
    }
    assert!((c_bent - c_sum / total).norm() < 1e-12);
    // Rotational inertia about the CoM is preserved too (parallel-axis sum by hand, q0).
    let o0 = fk(&m, &q0);
    let mut i_expected = Matrix3::zeros();
    let mut i_model = Matrix3::zeros();
    let par =
        |mass: f64, d: Vector3<f64>| mass * (Matrix3::identity() * d.dot(&d) - d * d.transpose());
    let urdf_tensor = |name: &str| -> Matrix3<f64> {
        match name {
            "pelvis" => Matrix3::from_diagonal(&Vector3::new(0.05, 0.04, 0.03)),
            "torso" => Matrix3::new(0.3, 0.01, 0.0, 0.01, 0.25, 0.0, 0.0, 0.0, 0.2),
            "arm" => Matrix3::from_diagonal(&Vector3::new(0.02, 0.02, 0.005)),
            "hand" => Matrix3::from_diagonal(&Vector3::new(0.001, 0.002, 0.002)),
            _ => Matrix3::from_diagonal(&Vector3::new(0.04, 0.04, 0.01)),
        }
    };
    for (name, mass, place, inertial) in &links {
        let w = place.mul(inertial);
        i_expected +=
            w.rot * urdf_tensor(name) * w.rot.transpose() + par(*mass, w.trans - c_expected);
    }
    for (i, oj) in m.inertias.iter().zip(&o0).skip(1) {
        let r = oj.rot;
        i_model +=
            r * i.inertia_com * r.transpose() + par(i.mass, oj.act_point(&i.lever) - c_expected);
    }
    assert!(
        (i_model - i_expected).norm() < 1e-12,
        "{i_model} vs {i_expected}"
    );

    // Frames: every link a Body frame, every joint a Joint/FixedJoint frame.
    for (name, kind) in [
        ("pelvis", FrameKind::Body),
        ("torso", FrameKind::Body),
        ("arm", FrameKind::Body),
        ("hand", FrameKind::Body),
        ("tool", FrameKind::Body),
        ("leg", FrameKind::Body),
        ("root_joint", FrameKind::Joint),
        ("shoulder", FrameKind::Joint),
        ("hip", FrameKind::Joint),
        ("torso_fixed", FrameKind::FixedJoint),
        ("wrist_fixed", FrameKind::FixedJoint),
        ("tool_fixed", FrameKind::FixedJoint),
    ] {
        let f = m
            .frames
            .iter()
            .find(|f| f.name == name && f.kind == kind)
            .unwrap_or_else(|| panic!("no {kind:?} frame {name}"));
        // Fixed-joint frames coincide with their child link frames.
        if kind == FrameKind::FixedJoint {
            let child = match name {
                "torso_fixed" => "torso",
                "wrist_fixed" => "hand",
                _ => "tool",
            };
            let c = &m.frames[m.frame_id(child).unwrap()];
            assert_eq!((f.parent_joint, f.placement), (c.parent_joint, c.placement));
        }
    }
    // Composed placements at q0 match the hand computation.
    for (name, _, place, _) in &links {
        let p = frame_world(&m, &o0, name);
        assert!(
            (p.trans - place.trans).norm() < 1e-12 && (p.rot - place.rot).norm() < 1e-12,
            "{name}"
        );
    }
    let tool = frame_world(&m, &o0, "tool");
    let tool_expected = links[3]
        .2
        .mul(&Se3::from_rpy_xyz([0.2, 0.0, 0.0], [0.02, 0.0, -0.1]));
    assert!((tool.trans - tool_expected.trans).norm() < 1e-12);
    assert_eq!(m.frames[m.frame_id("tool").unwrap()].parent_joint, 2);
    // The merged torso's box rides on the root body with the composed placement.
    let g = m.geometries.iter().find(|g| g.link == "torso").unwrap();
    assert_eq!(g.parent_joint, 1);
    assert_eq!(g.rgba, Some([1.0, 0.0, 0.0, 1.0]));
    let expected = links[1]
        .2
        .mul(&Se3::from_rpy_xyz([0.0; 3], [0.0, 0.0, 0.2]));
    assert!((g.placement.trans - expected.trans).norm() < 1e-12);
    // Limits.
    assert_eq!(
        (m.lower_position_limit[7], m.upper_position_limit[7]),
        (-2.0, 2.0)
    );
    assert_eq!((m.velocity_limit[6], m.effort_limit[6]), (3.0, 50.0));
    assert_eq!(m.kinds[3], JointKind::Prismatic { axis: Vector3::z() });
}

#[test]
fn inertial_origin_rotates_the_tensor() {
    // A yaw of 90 degrees swaps the x and y principal moments.
    let xml = robot(
        r#"<link name="b"><inertial><origin xyz="0.1 0.2 0.3" rpy="0 0 1.5707963267948966"/><mass value="3"/>
        <inertia ixx="1" ixy="0" ixz="0" iyy="2" iyz="0" izz="2.5"/></inertial></link>"#,
    );
    let m = Model::from_urdf_str(&xml, RootJoint::FreeFlyer).unwrap();
    let i = &m.inertias[1];
    assert_eq!(i.mass, 3.0);
    assert!((i.lever - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-15);
    let expected = Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 2.5));
    assert!(
        (i.inertia_com - expected).norm() < 1e-12,
        "{}",
        i.inertia_com
    );
}

#[test]
fn fixed_root_welds_the_root_link_to_the_universe() {
    let m = Model::from_urdf_str(MERGE, RootJoint::Fixed).unwrap();
    assert_eq!(m.names, ["universe", "shoulder", "hip"]);
    assert_eq!((m.nq, m.nv), (2, 2));
    assert!(!m.has_free_flyer());
    assert!((m.inertias[0].mass - 15.0).abs() < 1e-12);
    assert_eq!(m.parents, [0, 0, 0]);
    let f = &m.frames[m.frame_id("pelvis").unwrap()];
    assert_eq!(f.parent_joint, 0);
    assert_eq!(m.frames[m.frame_id("torso").unwrap()].parent_joint, 0);
    // Same CoM as the free-flyer model at the neutral pose.
    let ff = Model::from_urdf_str(MERGE, RootJoint::FreeFlyer).unwrap();
    let (_, c_ff) = com(&ff, &ff.neutral());
    let (_, c_fix) = com(&m, &m.neutral());
    assert!((c_ff - c_fix).norm() < 1e-12);
}

#[test]
fn joints_are_depth_first_with_children_in_file_order() {
    let body = [
        link("base", 1.0, "0 0 0"),
        link("a1", 1.0, "0 0 0"),
        link("a2", 1.0, "0 0 0"),
        link("b1", 1.0, "0 0 0"),
        link("b2", 1.0, "0 0 0"),
        // Joints out of tree order in the file: a2's joint before a1's.
        revolute("z_b1", "base", "b1", "0 0 0"),
        revolute("a2j", "a1", "a2", "0 0 0"),
        revolute("y_a1", "base", "a1", "0 0 0"),
        revolute("b2j", "b1", "b2", "0 0 0"),
    ]
    .concat();
    let m = load(&body).unwrap();
    assert_eq!(
        m.names,
        ["universe", "root_joint", "z_b1", "b2j", "y_a1", "a2j"]
    );
    assert_eq!(m.parents, [0, 0, 1, 2, 1, 4]);
    assert_eq!(m.subtree_last, [5, 5, 3, 3, 5, 5]);
    assert_eq!(m.idx_q, [0, 0, 7, 8, 9, 10]);
}

// ----------------------------------------------------------------------------------------
// The project's robot files
// ----------------------------------------------------------------------------------------

fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

/// Independent mass and link count straight from urdf-rs.
fn urdf_mass_and_links(path: &PathBuf) -> (f64, usize) {
    let r = urdf_rs::read_file(path).unwrap();
    (
        r.links.iter().map(|l| l.inertial.mass.value).sum(),
        r.links.len(),
    )
}

fn check_loads(rel: &str) -> Option<Model> {
    let path = repo_path(rel);
    if !path.exists() {
        eprintln!("skipping {rel}: not present");
        return None;
    }
    let m = Model::from_urdf_file(&path, RootJoint::FreeFlyer).unwrap();
    let (mass, nlinks) = urdf_mass_and_links(&path);
    assert!(
        (m.total_mass() - mass).abs() < 1e-9,
        "{rel}: {} vs {mass}",
        m.total_mass()
    );
    let body_frames = m
        .frames
        .iter()
        .filter(|f| f.kind == FrameKind::Body)
        .count();
    assert_eq!(
        body_frames,
        nlinks + 1,
        "{rel}: one body frame per link plus the universe"
    );
    Some(m)
}

#[test]
fn hrp2_loads_with_half_sitting_and_armature() {
    let Some(m) = check_loads("robots/hrp2/hrp2.urdf") else {
        return;
    };
    assert_eq!((m.nq, m.nv), (37, 36));
    assert_eq!(m.actuated_joint_names().count(), 30);
    let first: Vec<&str> = m.actuated_joint_names().take(3).collect();
    assert_eq!(first, ["RLEG_JOINT0", "RLEG_JOINT1", "RLEG_JOINT2"]);
    assert!((m.total_mass() - 58.0).abs() < 1e-9);
    let (m, posture) = load_robot(&repo_path("robots/hrp2/hrp2.urdf")).unwrap();
    // Armature from armature.toml: knee N^2 I = 200^2 * 1.34e-4.
    let knee = m.joint_id("RLEG_JOINT3").unwrap();
    assert!((m.armature[m.idx_v[knee]] - 5.36).abs() < 1e-9);
    let posture: Posture = posture.expect("half_sitting.toml beside hrp2.urdf");
    let q = posture.configuration(&m).unwrap();
    let o = fk(&m, &q);
    // Published figure: the soles are on z = 0 with the waist 0.6487019 m above them.
    for sole in ["r_sole", "l_sole"] {
        let s = frame_world(&m, &o, sole);
        assert!(s.trans.z.abs() < 1e-6, "{sole} at {}", s.trans);
        assert!(
            (s.rot - Matrix3::identity()).norm() < 1e-5,
            "{sole} is not flat"
        );
    }
    let ankle = frame_world(&m, &o, "RLEG_LINK5");
    let hip = frame_world(&m, &o, "RLEG_LINK2");
    assert!((ankle.trans.x - hip.trans.x - 0.0094904).abs() < 1e-6);
}

#[test]
fn fixtures_load() {
    if let Some(m) = check_loads("crates/model/tests/fixtures/humanoid_b.urdf") {
        // 22 movable joints, two continuous wrist rolls (one coordinate each here).
        assert_eq!(m.actuated_joint_names().count(), 22);
        assert_eq!((m.nq, m.nv), (29, 28));
        assert!((m.total_mass() - 44.25).abs() < 1e-9);
        let wrist = m.joint_id("l_wrist_roll").unwrap();
        assert_eq!(m.upper_position_limit[m.idx_q[wrist]], f64::INFINITY);
        let finger = m.joint_id("r_finger").unwrap();
        assert!(matches!(m.kinds[finger], JointKind::Prismatic { .. }));
        let o = fk(&m, &m.neutral());
        for (sole, y) in [("left_sole", 0.09), ("right_sole", -0.09)] {
            let s = frame_world(&m, &o, sole);
            assert!(
                (s.trans - Vector3::new(0.03, y, -0.74)).norm() < 1e-9,
                "{sole}: {}",
                s.trans
            );
        }
        assert!(m.frame_id("camera_optical").is_some());
    }
    if let Some(m) = check_loads("crates/model/tests/fixtures/humanoid_c.urdf") {
        assert_eq!(m.actuated_joint_names().count(), 21);
    }
}
