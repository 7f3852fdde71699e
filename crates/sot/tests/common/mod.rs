//! Shared helpers: the HRP-2 model at half-sitting and the benchmark's six-task stack.
#![allow(dead_code)]

use std::path::PathBuf;

use model::{Model, Se3, frame_placement};
use nalgebra::{DVector, Vector2, Vector3};
use sot::{Feature, Gain, Stack, StackParams, Task, TaskId};

/// HRP-2 (`robots/hrp2/hrp2.urdf`, free-flyer) and its half-sitting configuration.
pub fn hrp2() -> (Model, DVector<f64>) {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../robots/hrp2/hrp2.urdf");
    let (model, posture) = model::posture::load_robot(&p).expect("HRP-2 model");
    let q0 = posture
        .expect("half-sitting posture")
        .configuration(&model)
        .expect("posture");
    (model, q0)
}

/// Names of the actuated joints.
pub fn joint_names(model: &Model) -> Vec<String> {
    model.actuated_joint_names().map(str::to_string).collect()
}

/// The ids of the six tasks of [`six_task_stack`].
pub struct SixTasks {
    pub left: TaskId,
    pub right: TaskId,
    pub com: TaskId,
    pub waist: TaskId,
    pub gaze: TaskId,
    pub gripper: TaskId,
    pub posture: TaskId,
}

/// Feet (2 x 6-D), CoM x/y, waist orientation, gaze (left camera on a point ahead),
/// right gripper 6-D (10 cm forward of where it is), posture of every joint: the stack of
/// the benchmark, all active, at `q0`.
pub fn six_task_stack(model: &Model, q0: &DVector<f64>, params: StackParams) -> (Stack, SixTasks) {
    let mut data = model::Data::new(model);
    model::jacobian_center_of_mass(model, &mut data, q0);
    let place = |name: &str| frame_placement(model, &data, model.frame_id(name).expect(name));
    let gain = Gain::Constant(20.0);
    let mut stack = Stack::new(model, params).expect("stack");
    let left = Task::new(
        "left foot",
        Feature::frame_pose(model, "l_sole", place("l_sole")).unwrap(),
        gain,
    )
    .unwrap();
    let right = Task::new(
        "right foot",
        Feature::frame_pose(model, "r_sole", place("r_sole")).unwrap(),
        gain,
    )
    .unwrap();
    let com = Task::with_rows(
        "com",
        Feature::com(model, data.com + Vector3::new(0.01, -0.005, 0.0)).unwrap(),
        Gain::Constant(5.0),
        &[0, 1],
    )
    .unwrap();
    let waist = Task::new(
        "waist",
        Feature::orientation(model, "BODY", place("BODY").rot).unwrap(),
        gain,
    )
    .unwrap();
    let cam = place("camera_left");
    let ball = cam.act_point(&Vector3::new(1.0, -0.1, -0.2));
    let gaze = Task::new(
        "gaze",
        Feature::visual_point(model, "camera_left", ball, Vector2::zeros()).unwrap(),
        Gain::Adaptive {
            at_zero: 20.0,
            at_infinity: 5.0,
            slope_at_zero: 50.0,
        },
    )
    .unwrap();
    let g = place("r_gripper");
    let gripper_target = Se3::new(g.rot, g.trans + Vector3::new(0.1, 0.0, 0.05));
    let gripper = Task::new(
        "gripper",
        Feature::frame_pose(model, "r_gripper", gripper_target).unwrap(),
        Gain::Constant(1.0),
    )
    .unwrap();
    let names = joint_names(model);
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let posture = Task::new(
        "posture",
        Feature::posture(model, &refs, q0).unwrap(),
        Gain::Constant(2.0),
    )
    .unwrap();
    let ids = SixTasks {
        left: stack.add_task(left, 0, true).unwrap(),
        right: stack.add_task(right, 0, true).unwrap(),
        com: stack.add_task(com, 1, true).unwrap(),
        waist: stack.add_task(waist, 2, true).unwrap(),
        gaze: stack.add_task(gaze, 3, true).unwrap(),
        gripper: stack.add_task(gripper, 4, true).unwrap(),
        posture: stack.add_task(posture, 5, true).unwrap(),
    };
    (stack, ids)
}
