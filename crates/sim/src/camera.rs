//! Cameras: specification and pose; the images are drawn by [`crate::render`].
//!
//! A [`CameraSpec`] (from the scene) names the robot frame carrying the camera, the
//! pinhole intrinsics (`fx, fy, cx, cy`, image `width x height`) and the frame rate. A
//! [`RobotCamera`] resolves the frame once and gives the camera's pose in the world at the
//! simulator's current time, in the URDF body convention (x along the optical axis, y
//! left, z up) and in the optical convention (z forward, x right, y down) that image
//! pipelines use.

use model::Se3;
use nalgebra::{Matrix3, Vector3};

use crate::error::SimError;
use crate::robot::Robot;
pub use crate::scene::CameraSpec;

/// A camera mounted on the robot.
pub trait Camera {
    /// The camera's specification.
    fn spec(&self) -> &CameraSpec;
    /// The pose of the camera (body convention) in the world for the robot's current
    /// state.
    fn pose_in_world(&self, robot: &Robot) -> Se3;
    /// Whether a frame is due at time `t` (s), i.e. `t` is the first simulation step at or
    /// after a multiple of `1 / rate` since the last capture.
    fn frame_due(&mut self, t: f64) -> bool;
}

/// The rotation from the optical frame (z forward, x right, y down) to the body-convention
/// camera frame (x forward, y left, z up).
pub fn body_from_optical() -> Matrix3<f64> {
    // Columns: optical x (right) = -y_body, optical y (down) = -z_body, optical z = x_body.
    Matrix3::from_columns(&[-Vector3::y(), -Vector3::z(), Vector3::x()])
}

/// A camera on a robot frame.
#[derive(Clone, Debug)]
pub struct RobotCamera {
    spec: CameraSpec,
    frame: usize,
    next_time: f64,
}

impl RobotCamera {
    /// Resolve the spec's frame in the robot model.
    ///
    /// # Errors
    /// [`SimError::UnknownName`] if the frame does not exist.
    pub fn new(spec: &CameraSpec, robot: &Robot) -> Result<Self, SimError> {
        let frame = robot
            .model
            .frame_id(&spec.frame)
            .ok_or_else(|| SimError::UnknownName {
                what: "camera frame",
                name: spec.frame.clone(),
            })?;
        Ok(Self {
            spec: spec.clone(),
            frame,
            next_time: 0.0,
        })
    }

    /// The pose in the optical convention (z forward, x right, y down).
    pub fn optical_pose_in_world(&self, robot: &Robot) -> Se3 {
        let m = self.pose_in_world(robot);
        Se3::new(m.rot * body_from_optical(), m.trans)
    }

    /// Project a world point to pixel coordinates (`None` behind the camera); for tests and
    /// for overlaying known geometry.
    pub fn project(&self, robot: &Robot, p_world: &Vector3<f64>) -> Option<(f64, f64)> {
        let m = self.optical_pose_in_world(robot);
        let pc = m.act_inv_point(p_world);
        if pc.z <= 1e-9 {
            return None;
        }
        Some((
            self.spec.fx * pc.x / pc.z + self.spec.cx,
            self.spec.fy * pc.y / pc.z + self.spec.cy,
        ))
    }
}

impl Camera for RobotCamera {
    fn spec(&self) -> &CameraSpec {
        &self.spec
    }
    fn pose_in_world(&self, robot: &Robot) -> Se3 {
        robot.frame_placement(self.frame)
    }
    fn frame_due(&mut self, t: f64) -> bool {
        if t + 1e-12 >= self.next_time {
            let period = 1.0 / self.spec.rate;
            while self.next_time <= t + 1e-12 {
                self.next_time += period;
            }
            true
        } else {
            false
        }
    }
}
