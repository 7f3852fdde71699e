//! The simulator refuses a model whose forward dynamics is undefined (a singular
//! joint-space inertia), naming the link, and accepts the same model once the link has an
//! inertia, an armature, or is welded.

use model::urdf::RootJoint;
use model::{Data, Model};
use sim::scene::RobotSpec;
use sim::{Robot, SimError, check_integrable};

fn arm(leaf: &str, leaf_joint: &str) -> String {
    format!(
        r#"<robot name="arm">
      <link name="base"><inertial><mass value="3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <link name="upper"><inertial><origin xyz="0 0 -0.2"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
      {leaf}
      <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/>
        <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
      <joint name="wrist" type="{leaf_joint}"><origin xyz="0 0 -0.4"/><parent link="upper"/><child link="tool"/><axis xyz="0 1 0"/>
        <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
    </robot>"#
    )
}

fn robot(xml: &str, root: RootJoint) -> Result<Robot, SimError> {
    let model = Model::from_urdf_str(xml, root).unwrap();
    Robot::new(model, &RobotSpec::default_servo(), &[], 0)
}

#[test]
fn massless_leaf_on_a_movable_joint_is_refused_naming_the_link() {
    for root in [RootJoint::FreeFlyer, RootJoint::Fixed] {
        for leaf in [
            r#"<link name="tool"/>"#,
            r#"<link name="tool"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>"#,
            // A point mass on the axis has no inertia about it either.
            r#"<link name="tool"><inertial><mass value="0.5"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>"#,
        ] {
            let xml = arm(leaf, "revolute");
            let Err(e) = robot(&xml, root) else {
                panic!("{leaf}: the simulator should refuse a singular model");
            };
            let text = e.to_string();
            assert!(
                text.starts_with("robot model: link 'tool' (moved by joint 'wrist'): the joint-space inertia is singular"),
                "{text}"
            );
            assert!(
                matches!(e, SimError::SingularInertia { ref link, ref joint, .. } if link == "tool" && joint == "wrist")
            );
        }
    }
}

#[test]
fn the_same_leaf_is_accepted_with_inertia_armature_or_welded() {
    let inertia = r#"<link name="tool"><inertial><mass value="0.5"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>"#;
    robot(&arm(inertia, "revolute"), RootJoint::FreeFlyer).unwrap();
    // Welded: the massless link rides on "upper".
    robot(
        &arm(r#"<link name="tool"/>"#, "fixed"),
        RootJoint::FreeFlyer,
    )
    .unwrap();
    // An armature on the joint makes the diagonal positive.
    let mut model =
        Model::from_urdf_str(&arm(r#"<link name="tool"/>"#, "revolute"), RootJoint::Fixed).unwrap();
    let j = model.joint_id("wrist").unwrap();
    let iv = model.idx_v[j];
    model.armature[iv] = 1e-3;
    let mut data = Data::new(&model);
    check_integrable(&model, &mut data).unwrap();
    Robot::new(model, &RobotSpec::default_servo(), &[], 0).unwrap();
}
