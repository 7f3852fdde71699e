//! ROS `camera_info` calibrations: read and written as the YAML of
//! `camera_calibration_parsers` (`image_width`, `camera_matrix: {rows, cols, data}`, ...),
//! also read with the lower-case field names of the ROS 2 message (`width`, `k`, `d`, `r`,
//! `p`) and from OpenCV `FileStorage` files that use the same keys.
//!
//! `K` is the intrinsic matrix of the raw (distorted) image, `D` the distortion, `R` the
//! rectifying rotation (rectified camera from raw camera) and `P` the 3x4 projection of
//! the rectified image; for the right camera of a rectified stereo pair
//! `P[0][3] = -fx' * baseline`.

use nalgebra::{Matrix3, Matrix3x4, Vector2, Vector3};

use crate::error::CameraError;
use crate::model::{Distortion, PinholeCamera};
use crate::yaml::{self, Node};

/// A camera calibration as ROS's `sensor_msgs/CameraInfo` holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    /// Camera name (`camera_name`).
    pub name: String,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Intrinsics of the raw image.
    pub k: Matrix3<f64>,
    /// Distortion model name (`plumb_bob`, `rational_polynomial`, `equidistant`, ...).
    pub distortion_model: String,
    /// Distortion coefficients, in the model's order.
    pub d: Vec<f64>,
    /// Rectification rotation.
    pub r: Matrix3<f64>,
    /// Projection of the rectified image.
    pub p: Matrix3x4<f64>,
}

fn field(field: &str, message: impl Into<String>) -> CameraError {
    CameraError::CalibrationField {
        field: field.to_string(),
        message: message.into(),
    }
}

fn number(node: &Node, name: &str) -> Result<f64, CameraError> {
    match node {
        Node::Scalar(s, line) => s
            .trim()
            .parse::<f64>()
            .map_err(|_| field(name, format!("line {line}: '{s}' is not a number"))),
        _ => Err(field(
            name,
            format!("line {}: expected a number", node.line()),
        )),
    }
}

fn first<'a>(root: &'a Node, keys: &[&str]) -> Option<(&'a Node, String)> {
    keys.iter()
        .find_map(|k| root.get(k).map(|n| (n, (*k).to_string())))
}

/// A matrix field: either `{rows, cols, data: [...]}` or a plain sequence.
fn matrix(
    root: &Node,
    keys: &[&str],
    rows: usize,
    cols: usize,
) -> Result<Option<Vec<f64>>, CameraError> {
    let Some((node, name)) = first(root, keys) else {
        return Ok(None);
    };
    let data = match node {
        Node::Map(..) => {
            if let Some(r) = node.get("rows") {
                let r = number(r, &format!("{name}.rows"))?;
                if r != rows as f64 && rows != 0 {
                    return Err(field(&name, format!("has {r} rows, expected {rows}")));
                }
            }
            if let Some(c) = node.get("cols") {
                let c = number(c, &format!("{name}.cols"))?;
                if c != cols as f64 && cols != 0 {
                    return Err(field(&name, format!("has {c} columns, expected {cols}")));
                }
            }
            node.get("data")
                .ok_or_else(|| field(&name, "has no 'data'"))?
        }
        other => other,
    };
    let Node::Seq(items, line) = data else {
        return Err(field(
            &name,
            format!("line {}: expected a list of numbers", data.line()),
        ));
    };
    let values = items
        .iter()
        .map(|n| number(n, &name))
        .collect::<Result<Vec<f64>, _>>()?;
    if rows * cols != 0 && values.len() != rows * cols {
        return Err(field(
            &name,
            format!(
                "line {line}: {} numbers, expected {}",
                values.len(),
                rows * cols
            ),
        ));
    }
    if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
        return Err(field(&name, format!("line {line}: non-finite value {bad}")));
    }
    Ok(Some(values))
}

fn size(root: &Node, keys: &[&str]) -> Result<usize, CameraError> {
    let (node, name) = first(root, keys).ok_or_else(|| field(keys[0], "missing"))?;
    let v = number(node, &name)?;
    if v < 1.0 || v.fract() != 0.0 || v > 1.0e6 {
        return Err(field(&name, format!("{v} is not a positive image size")));
    }
    Ok(v as usize)
}

impl CameraInfo {
    /// The calibration of an undistorted or distorted pinhole camera that needs no
    /// rectifying rotation: `R = I`, `P = [K | 0]`.
    pub fn from_camera(name: &str, cam: &PinholeCamera) -> Self {
        let k = Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0);
        let mut p = Matrix3x4::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&k);
        Self {
            name: name.to_string(),
            width: cam.width,
            height: cam.height,
            k,
            distortion_model: "plumb_bob".to_string(),
            d: cam.distortion.coefficients().to_vec(),
            r: Matrix3::identity(),
            p,
        }
    }

    /// Parse a `camera_info` YAML document.
    ///
    /// # Errors
    /// [`CameraError::CalibrationSyntax`] with the line for malformed YAML,
    /// [`CameraError::CalibrationField`] naming a missing or ill-shaped field.
    pub fn from_yaml(text: &str) -> Result<Self, CameraError> {
        let root = yaml::parse(text)?;
        if !matches!(root, Node::Map(..)) {
            return Err(CameraError::CalibrationSyntax {
                line: root.line(),
                message: "the document is not a mapping".into(),
            });
        }
        let width = size(&root, &["image_width", "width"])?;
        let height = size(&root, &["image_height", "height"])?;
        let k = matrix(&root, &["camera_matrix", "k", "K"], 3, 3)?
            .ok_or_else(|| field("camera_matrix", "missing"))?;
        let k = Matrix3::from_row_slice(&k);
        if !(k[(0, 0)] > 0.0 && k[(1, 1)] > 0.0) {
            return Err(field("camera_matrix", "focal lengths must be positive"));
        }
        let d = matrix(&root, &["distortion_coefficients", "d", "D"], 0, 0)?.unwrap_or_default();
        let distortion_model = first(&root, &["distortion_model"])
            .map(|(n, _)| match n {
                Node::Scalar(s, _) => s.clone(),
                _ => String::new(),
            })
            .unwrap_or_else(|| "plumb_bob".to_string());
        let r = matrix(&root, &["rectification_matrix", "r", "R"], 3, 3)?
            .map(|v| Matrix3::from_row_slice(&v))
            .unwrap_or_else(Matrix3::identity);
        let p = match matrix(&root, &["projection_matrix", "p", "P"], 3, 4)? {
            Some(v) => Matrix3x4::from_row_slice(&v),
            None => {
                let mut p = Matrix3x4::zeros();
                p.fixed_view_mut::<3, 3>(0, 0).copy_from(&k);
                p
            }
        };
        let name = first(&root, &["camera_name"])
            .and_then(|(n, _)| match n {
                Node::Scalar(s, _) => Some(s.clone()),
                _ => None,
            })
            .unwrap_or_default();
        Ok(Self {
            name,
            width,
            height,
            k,
            distortion_model,
            d,
            r,
            p,
        })
    }

    /// Write the YAML of `camera_calibration_parsers`.
    pub fn to_yaml(&self) -> String {
        fn list(v: impl IntoIterator<Item = f64>) -> String {
            let items: Vec<String> = v.into_iter().map(|x| format!("{x:?}")).collect();
            format!("[{}]", items.join(", "))
        }
        let rows3 = |m: &Matrix3<f64>| list((0..3).flat_map(|i| (0..3).map(move |j| m[(i, j)])));
        let p = &self.p;
        let prow = list((0..3).flat_map(|i| (0..4).map(move |j| p[(i, j)])));
        format!(
            "image_width: {}\nimage_height: {}\ncamera_name: {}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: {}\ndistortion_model: {}\ndistortion_coefficients:\n  rows: 1\n  cols: {}\n  data: {}\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: {}\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: {}\n",
            self.width,
            self.height,
            if self.name.is_empty() {
                "camera"
            } else {
                &self.name
            },
            rows3(&self.k),
            self.distortion_model,
            self.d.len(),
            list(self.d.iter().copied()),
            rows3(&self.r),
            prow,
        )
    }

    /// The raw camera (K and D).
    ///
    /// # Errors
    /// [`CameraError::Unsupported`] for a distortion model other than `plumb_bob` (or an
    /// empty/`none` model with zero coefficients); invalid intrinsics.
    pub fn camera(&self) -> Result<PinholeCamera, CameraError> {
        let zero = self.d.iter().all(|&x| x == 0.0);
        let model = self.distortion_model.to_ascii_lowercase();
        let distortion = match model.as_str() {
            "plumb_bob" | "radtan" | "radial-tangential" => {
                if self.d.len() > 5 && self.d[5..].iter().any(|&x| x != 0.0) {
                    return Err(CameraError::Unsupported(format!(
                        "plumb_bob with {} coefficients",
                        self.d.len()
                    )));
                }
                Distortion::from_coefficients(&self.d)
            }
            "rational_polynomial" if self.d.len() <= 5 || self.d[5..].iter().all(|&x| x == 0.0) => {
                Distortion::from_coefficients(&self.d)
            }
            "" | "none" if zero => Distortion::None,
            _ if zero => Distortion::None,
            other => {
                return Err(CameraError::Unsupported(format!(
                    "distortion model '{other}'"
                )));
            }
        };
        let cam = PinholeCamera {
            width: self.width,
            height: self.height,
            fx: self.k[(0, 0)],
            fy: self.k[(1, 1)],
            cx: self.k[(0, 2)],
            cy: self.k[(1, 2)],
            distortion,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// The rectified camera (from P; no distortion).
    ///
    /// # Errors
    /// Invalid intrinsics in P.
    pub fn rectified_camera(&self) -> Result<PinholeCamera, CameraError> {
        PinholeCamera::new(
            self.width,
            self.height,
            self.p[(0, 0)],
            self.p[(1, 1)],
            self.p[(0, 2)],
            self.p[(1, 2)],
        )
    }

    /// Where a point of the raw camera frame lands in the rectified image (through R and
    /// P's intrinsics, ignoring P's translation column); `None` behind the camera.
    pub fn project_rectified(&self, p_raw: &Vector3<f64>) -> Option<Vector2<f64>> {
        let q = self.r * p_raw;
        if q.z <= 0.0 {
            return None;
        }
        Some(Vector2::new(
            self.p[(0, 0)] * q.x / q.z + self.p[(0, 1)] * q.y / q.z + self.p[(0, 2)],
            self.p[(1, 1)] * q.y / q.z + self.p[(1, 2)],
        ))
    }
}

/// A stereo pair's calibration: the two `camera_info`s, whose projection matrices share
/// the rectified frame (the left camera's).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoCalibration {
    /// Left camera.
    pub left: CameraInfo,
    /// Right camera.
    pub right: CameraInfo,
}

impl StereoCalibration {
    /// A rectified pair from two cameras with parallel axes, the right one `baseline`
    /// metres along the left one's +x: both get `R = I`, the right `P[0][3] = -fx
    /// baseline`.
    ///
    /// # Errors
    /// [`CameraError::Parameter`] for a non-positive baseline.
    pub fn parallel(
        left: &PinholeCamera,
        right: &PinholeCamera,
        baseline: f64,
    ) -> Result<Self, CameraError> {
        if !(baseline.is_finite() && baseline > 0.0) {
            return Err(CameraError::Parameter {
                name: "baseline",
                value: baseline,
                reason: "must be finite and positive",
            });
        }
        let l = CameraInfo::from_camera("left", left);
        let mut r = CameraInfo::from_camera("right", right);
        // The rectified frame of a parallel pair is the left camera's intrinsics.
        r.p = l.p;
        r.p[(0, 3)] = -l.p[(0, 0)] * baseline;
        Ok(Self { left: l, right: r })
    }

    /// Check that the two calibrations form a rectified pair.
    ///
    /// # Errors
    /// [`CameraError::CalibrationField`] if the sizes or the rectified intrinsics differ,
    /// or the baseline is not positive.
    pub fn new(left: CameraInfo, right: CameraInfo) -> Result<Self, CameraError> {
        if left.width != right.width || left.height != right.height {
            return Err(CameraError::Mismatch {
                what: "stereo calibration image sizes".into(),
                a_width: left.width,
                a_height: left.height,
                b_width: right.width,
                b_height: right.height,
            });
        }
        let s = Self { left, right };
        let b = s.baseline();
        if !(b.is_finite() && b > 0.0) {
            return Err(field(
                "projection_matrix",
                format!("right camera's P[0][3] gives baseline {b} m; expected > 0"),
            ));
        }
        let (pl, pr) = (&s.left.p, &s.right.p);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(1.0);
        if !(close(pl[(0, 0)], pr[(0, 0)])
            && close(pl[(1, 1)], pr[(1, 1)])
            && close(pl[(1, 2)], pr[(1, 2)]))
        {
            return Err(field(
                "projection_matrix",
                "left and right rectified intrinsics (fx, fy, cy) differ",
            ));
        }
        Ok(s)
    }

    /// Baseline in metres, from the right projection matrix.
    pub fn baseline(&self) -> f64 {
        -self.right.p[(0, 3)] / self.right.p[(0, 0)]
    }

    /// Rectified focal length (pixels).
    pub fn focal(&self) -> f64 {
        self.left.p[(0, 0)]
    }

    /// Depth (m) of a rectified disparity (pixels): `z = f B / (d + (cx_r - cx_l))`.
    pub fn depth_from_disparity(&self, disparity: f64) -> f64 {
        let doffs = self.right.p[(0, 2)] - self.left.p[(0, 2)];
        self.focal() * self.baseline() / (disparity + doffs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROS1: &str = "image_width: 640
image_height: 480
camera_name: narrow_stereo/left
camera_matrix:
  rows: 3
  cols: 3
  data: [ 430.215550, 0.000000, 306.691343, 0.000000, 430.531693, 227.224800, 0.000000, 0.000000, 1.000000]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.337586, 0.111617, -0.000218, -0.000336, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.999812, 0.000000, -0.019367,
         0.000000, 1.000000, 0.000000,
         0.019367, 0.000000, 0.999812]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 393.4, 0.0, 329.7, 0.0, 0.0, 393.4, 234.4, 0.0, 0.0, 0.0, 1.0, 0.0]
";

    const ROS2: &str = "header:
  stamp:
    sec: 0
    nanosec: 0
  frame_id: camera
height: 240
width: 320
distortion_model: plumb_bob
d:
- 0.1
- -0.05
- 0.0
- 0.0
- 0.0
k:
- 200.0
- 0.0
- 160.0
- 0.0
- 200.0
- 120.0
- 0.0
- 0.0
- 1.0
r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
p: [200.0, 0.0, 160.0, 0.0, 0.0, 200.0, 120.0, 0.0, 0.0, 0.0, 1.0, 0.0]
";

    const OPENCV: &str = "%YAML:1.0
---
image_width: 752
image_height: 480
camera_name: cam0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 458.654, 0., 367.215, 0., 457.296, 248.375, 0., 0., 1. ]
distortion_model: plumb_bob
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05 ]
";

    #[test]
    fn reads_ros1_yaml() {
        let c = CameraInfo::from_yaml(ROS1).unwrap();
        assert_eq!((c.width, c.height), (640, 480));
        assert_eq!(c.name, "narrow_stereo/left");
        assert!((c.k[(0, 2)] - 306.691343).abs() < 1e-12);
        assert!((c.r[(2, 0)] - 0.019367).abs() < 1e-12);
        assert!((c.p[(1, 2)] - 234.4).abs() < 1e-12);
        let cam = c.camera().unwrap();
        assert!(
            matches!(cam.distortion, Distortion::PlumbBob { k1, .. } if (k1 + 0.337586).abs() < 1e-12)
        );
    }

    #[test]
    fn reads_ros2_message_fields_and_opencv_files() {
        let c = CameraInfo::from_yaml(ROS2).unwrap();
        assert_eq!((c.width, c.height), (320, 240));
        assert_eq!(c.d.len(), 5);
        assert_eq!(c.k[(1, 2)], 120.0);
        let c = CameraInfo::from_yaml(OPENCV).unwrap();
        assert_eq!(c.width, 752);
        assert_eq!(c.d.len(), 4);
        assert_eq!(c.p[(0, 0)], 458.654);
    }

    #[test]
    fn round_trips_through_yaml() {
        let cam = PinholeCamera::new(640, 480, 554.3, 554.25, 320.1, 239.9)
            .unwrap()
            .with_distortion(Distortion::from_coefficients(&[
                -0.2, 0.05, 1e-3, -2e-4, 0.0,
            ]));
        let s = StereoCalibration::parallel(&cam, &cam, 0.14).unwrap();
        for c in [&s.left, &s.right] {
            let back = CameraInfo::from_yaml(&c.to_yaml()).unwrap();
            assert_eq!(&back, c);
        }
        let back = StereoCalibration::new(
            CameraInfo::from_yaml(&s.left.to_yaml()).unwrap(),
            CameraInfo::from_yaml(&s.right.to_yaml()).unwrap(),
        )
        .unwrap();
        assert!((back.baseline() - 0.14).abs() < 1e-12);
        assert!((back.depth_from_disparity(554.3 * 0.14) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_files_name_the_field() {
        let e = CameraInfo::from_yaml("image_width: 640\nimage_height: 480\n").unwrap_err();
        assert!(e.to_string().contains("camera_matrix"), "{e}");
        let bad = ROS1.replace("0.000000, 0.000000, 1.000000]", "0.0, 1.0]");
        let e = CameraInfo::from_yaml(&bad).unwrap_err();
        assert!(
            e.to_string().contains("camera_matrix") && e.to_string().contains("expected 9"),
            "{e}"
        );
        let e = CameraInfo::from_yaml("image_width: -3\n").unwrap_err();
        assert!(e.to_string().contains("image_width"), "{e}");
        let e = CameraInfo::from_yaml(&ROS1.replace("430.215550", "abc")).unwrap_err();
        assert!(e.to_string().contains("'abc'"), "{e}");
        let e = StereoCalibration::new(
            CameraInfo::from_yaml(ROS1).unwrap(),
            CameraInfo::from_yaml(ROS1).unwrap(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("baseline"), "{e}");
    }
}
