//! Rectification maps: for each rectified pixel, where to sample the raw image.
//!
//! For rectified pixel `(u, v)`: the ray `r = P_3x3^-1 [u v 1]^T` in the rectified frame,
//! rotated to the raw camera frame by `R^T` (ROS's `R` maps raw to rectified), normalised,
//! distorted with plumb_bob and mapped through `K`. The map is computed once; applying it
//! samples bilinearly and does not allocate. Pixels whose source lies outside the raw
//! image get `fill`.

use crate::error::{VisionError, same_size};
use camera::{CameraInfo, GrayImage, Image, RgbImage};
use nalgebra::{Matrix3, Vector2, Vector3};

/// A precomputed rectification map.
#[derive(Clone, Debug, PartialEq)]
pub struct RectifyMap {
    width: usize,
    height: usize,
    src_width: usize,
    src_height: usize,
    /// Source coordinates per rectified pixel (`NaN` = outside).
    map: Vec<[f32; 2]>,
}

impl RectifyMap {
    /// The map of one camera of a calibrated pair (rectified size = raw size).
    ///
    /// # Errors
    /// [`VisionError::Calibration`] for a singular `P` or an unsupported distortion.
    pub fn new(info: &CameraInfo) -> Result<Self, VisionError> {
        let raw = info.camera()?;
        let kp: Matrix3<f64> = info.p.fixed_view::<3, 3>(0, 0).into_owned();
        let kp_inv = kp
            .try_inverse()
            .ok_or_else(|| VisionError::Calibration(format!("{}: singular P", info.name)))?;
        let rt = info.r.transpose();
        let (w, h) = (info.width, info.height);
        let mut map = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let ray = rt * (kp_inv * Vector3::new(u as f64, v as f64, 1.0));
                let px = if ray.z > 0.0 {
                    let n = Vector2::new(ray.x / ray.z, ray.y / ray.z);
                    let d = raw.distortion.apply(n);
                    let p = raw.normalised_to_pixel(d);
                    if p.x >= -0.5 && p.y >= -0.5 && p.x <= w as f64 - 0.5 && p.y <= h as f64 - 0.5
                    {
                        [p.x as f32, p.y as f32]
                    } else {
                        [f32::NAN, f32::NAN]
                    }
                } else {
                    [f32::NAN, f32::NAN]
                };
                map.push(px);
            }
        }
        Ok(Self {
            width: w,
            height: h,
            src_width: w,
            src_height: h,
            map,
        })
    }

    /// Whether the map is the identity (to within `tol` pixels): nothing to rectify.
    pub fn is_identity(&self, tol: f32) -> bool {
        self.map.iter().enumerate().all(|(i, p)| {
            let (u, v) = ((i % self.width) as f32, (i / self.width) as f32);
            (p[0] - u).abs() <= tol && (p[1] - v).abs() <= tol
        })
    }

    /// Where rectified pixel `(u, v)` samples the raw image (`None` outside).
    pub fn source(&self, u: usize, v: usize) -> Option<[f32; 2]> {
        let p = *self.map.get(v * self.width + u)?;
        p[0].is_finite().then_some(p)
    }

    /// Rectify a grey image into `out`.
    ///
    /// # Errors
    /// Size mismatch with the calibration.
    pub fn apply_gray(
        &self,
        raw: &GrayImage,
        fill: u8,
        out: &mut GrayImage,
    ) -> Result<(), VisionError> {
        self.apply(raw, fill, out, |a, b, c, d, fx, fy| {
            let top = f32::from(a) + (f32::from(b) - f32::from(a)) * fx;
            let bot = f32::from(c) + (f32::from(d) - f32::from(c)) * fx;
            (top + (bot - top) * fy).round().clamp(0.0, 255.0) as u8
        })
    }

    /// Rectify an RGB image into `out`.
    ///
    /// # Errors
    /// Size mismatch with the calibration.
    pub fn apply_rgb(
        &self,
        raw: &RgbImage,
        fill: [u8; 3],
        out: &mut RgbImage,
    ) -> Result<(), VisionError> {
        self.apply(raw, fill, out, |a, b, c, d, fx, fy| {
            let mut o = [0u8; 3];
            for k in 0..3 {
                let top = f32::from(a[k]) + (f32::from(b[k]) - f32::from(a[k])) * fx;
                let bot = f32::from(c[k]) + (f32::from(d[k]) - f32::from(c[k])) * fx;
                o[k] = (top + (bot - top) * fy).round().clamp(0.0, 255.0) as u8;
            }
            o
        })
    }

    fn apply<T: Copy>(
        &self,
        raw: &Image<T>,
        fill: T,
        out: &mut Image<T>,
        lerp: impl Fn(T, T, T, T, f32, f32) -> T,
    ) -> Result<(), VisionError> {
        same_size(
            "rectify input",
            raw.dims(),
            (self.src_width, self.src_height),
        )?;
        same_size("rectify output", out.dims(), (self.width, self.height))?;
        let (w, h) = (self.src_width, self.src_height);
        let src = raw.data();
        for (o, p) in out.data_mut().iter_mut().zip(&self.map) {
            if !p[0].is_finite() {
                *o = fill;
                continue;
            }
            let x = p[0].clamp(0.0, (w - 1) as f32);
            let y = p[1].clamp(0.0, (h - 1) as f32);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = (x - x0 as f32, y - y0 as f32);
            *o = lerp(
                src[y0 * w + x0],
                src[y0 * w + x1],
                src[y1 * w + x0],
                src[y1 * w + x1],
                fx,
                fy,
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use camera::{Distortion, PinholeCamera};

    #[test]
    fn an_undistorted_unrotated_camera_maps_to_itself() {
        let cam = PinholeCamera::new(64, 48, 50.0, 50.0, 31.5, 23.5).unwrap();
        let info = CameraInfo::from_camera("c", &cam);
        let m = RectifyMap::new(&info).unwrap();
        assert!(m.is_identity(1e-4));
        let im =
            GrayImage::from_vec(64, 48, (0..64 * 48).map(|i| (i % 251) as u8).collect()).unwrap();
        let mut out = GrayImage::new(64, 48, 0);
        m.apply_gray(&im, 0, &mut out).unwrap();
        assert_eq!(out, im);
    }

    #[test]
    fn a_distorted_point_is_rectified_to_its_ideal_projection() {
        let cam = PinholeCamera::new(200, 150, 120.0, 120.0, 100.0, 75.0)
            .unwrap()
            .with_distortion(Distortion::from_coefficients(&[
                -0.2, 0.05, 0.001, -0.001, 0.0,
            ]));
        let info = CameraInfo::from_camera("c", &cam);
        let m = RectifyMap::new(&info).unwrap();
        let p = Vector3::new(0.3, -0.2, 1.5);
        let raw_px = cam.project(&p).unwrap();
        let ideal = cam.undistorted().project(&p).unwrap();
        let (u, v) = (ideal.x.round() as usize, ideal.y.round() as usize);
        // The map at the ideal pixel points to the distorted pixel (up to the rounding).
        let s = m.source(u, v).unwrap();
        let back = cam
            .project(&Vector3::new(
                (u as f64 - 100.0) / 120.0,
                (v as f64 - 75.0) / 120.0,
                1.0,
            ))
            .unwrap();
        assert!((f64::from(s[0]) - back.x).abs() < 1e-3 && (f64::from(s[1]) - back.y).abs() < 1e-3);
        assert!((raw_px - back).norm() < 2.0);
    }
}
