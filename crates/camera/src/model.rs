//! The pinhole camera with `plumb_bob` distortion.
//!
//! A point `p = (x, y, z)` of the optical frame (`z > 0`) projects to the normalised point
//! `n = (x / z, y / z)`, is distorted (Brown-Conrady, ROS's `plumb_bob`, OpenCV's five
//! coefficients):
//!
//! ```text
//! r^2 = nx^2 + ny^2,  radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
//! dx = nx radial + 2 p1 nx ny + p2 (r^2 + 2 nx^2)
//! dy = ny radial + p1 (r^2 + 2 ny^2) + 2 p2 nx ny
//! ```
//!
//! and lands on pixel `(u, v) = (fx dx + cx, fy dy + cy)`. [`PinholeCamera::undistort`]
//! inverts the distortion by Newton's method on the 2x2 Jacobian.

use nalgebra::{Matrix2, Vector2, Vector3};

use crate::error::CameraError;

/// Lens distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distortion {
    /// An ideal pinhole.
    None,
    /// Brown-Conrady radial-tangential (`plumb_bob` in ROS): `[k1, k2, p1, p2, k3]`.
    PlumbBob {
        /// Radial r^2 coefficient.
        k1: f64,
        /// Radial r^4 coefficient.
        k2: f64,
        /// Tangential coefficient 1.
        p1: f64,
        /// Tangential coefficient 2.
        p2: f64,
        /// Radial r^6 coefficient.
        k3: f64,
    },
}

impl Distortion {
    /// The coefficients in ROS order `[k1, k2, p1, p2, k3]` (zeros for none).
    pub fn coefficients(&self) -> [f64; 5] {
        match *self {
            Distortion::None => [0.0; 5],
            Distortion::PlumbBob { k1, k2, p1, p2, k3 } => [k1, k2, p1, p2, k3],
        }
    }

    /// From ROS-ordered coefficients (1 to 5 of them, missing ones zero); all zero gives
    /// [`Distortion::None`].
    pub fn from_coefficients(d: &[f64]) -> Self {
        let c = |i: usize| d.get(i).copied().unwrap_or(0.0);
        let (k1, k2, p1, p2, k3) = (c(0), c(1), c(2), c(3), c(4));
        if [k1, k2, p1, p2, k3].iter().all(|&x| x == 0.0) {
            Distortion::None
        } else {
            Distortion::PlumbBob { k1, k2, p1, p2, k3 }
        }
    }

    /// Whether this is the identity.
    pub fn is_none(&self) -> bool {
        self.coefficients().iter().all(|&x| x == 0.0)
    }

    /// Distort a normalised point.
    pub fn apply(&self, n: Vector2<f64>) -> Vector2<f64> {
        match *self {
            Distortion::None => n,
            Distortion::PlumbBob { k1, k2, p1, p2, k3 } => {
                let (x, y) = (n.x, n.y);
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                Vector2::new(
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
        }
    }

    /// The Jacobian of [`Distortion::apply`] at `n`.
    pub fn jacobian(&self, n: Vector2<f64>) -> Matrix2<f64> {
        match *self {
            Distortion::None => Matrix2::identity(),
            Distortion::PlumbBob { k1, k2, p1, p2, k3 } => {
                let (x, y) = (n.x, n.y);
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                // d radial / d r2
                let dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
                let dxdx = radial + x * dr * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
                let dxdy = x * dr * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
                let dydx = y * dr * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
                let dydy = radial + y * dr * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
                Matrix2::new(dxdx, dxdy, dydx, dydy)
            }
        }
    }

    /// Invert the distortion: the normalised point `n` with `apply(n) = d`, by Newton's
    /// method from `n = d` (at most 20 iterations, stopping below 1e-14). Returns `None`
    /// when it does not converge (a point outside the region where the model is
    /// invertible).
    pub fn invert(&self, d: Vector2<f64>) -> Option<Vector2<f64>> {
        if self.is_none() {
            return Some(d);
        }
        let mut n = d;
        for _ in 0..20 {
            let r = self.apply(n) - d;
            if r.norm_squared() < 1e-28 {
                return Some(n);
            }
            let step = self.jacobian(n).try_inverse()? * r;
            n -= step;
            if !n.x.is_finite() || !n.y.is_finite() {
                return None;
            }
        }
        ((self.apply(n) - d).norm() < 1e-10).then_some(n)
    }
}

/// A pinhole camera: image size, focal lengths and principal point in pixels, distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl PinholeCamera {
    /// An ideal pinhole camera, validated.
    ///
    /// # Errors
    /// [`CameraError::Parameter`] for a zero size, a non-positive or non-finite focal
    /// length or a non-finite principal point.
    pub fn new(
        width: usize,
        height: usize,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
    ) -> Result<Self, CameraError> {
        let cam = Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: Distortion::None,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// The same camera with a distortion.
    pub fn with_distortion(mut self, distortion: Distortion) -> Self {
        self.distortion = distortion;
        self
    }

    /// Check the parameters.
    ///
    /// # Errors
    /// As [`PinholeCamera::new`], and non-finite distortion coefficients.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::Parameter {
                name: if self.width == 0 { "width" } else { "height" },
                value: 0.0,
                reason: "image size must be positive",
            });
        }
        for (name, value) in [("fx", self.fx), ("fy", self.fy)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::Parameter {
                    name,
                    value,
                    reason: "focal length must be finite and positive",
                });
            }
        }
        for (name, value) in [("cx", self.cx), ("cy", self.cy)] {
            if !value.is_finite() {
                return Err(CameraError::Parameter {
                    name,
                    value,
                    reason: "principal point must be finite",
                });
            }
        }
        let names = ["k1", "k2", "p1", "p2", "k3"];
        for (name, value) in names.into_iter().zip(self.distortion.coefficients()) {
            if !value.is_finite() {
                return Err(CameraError::Parameter {
                    name,
                    value,
                    reason: "distortion coefficient must be finite",
                });
            }
        }
        Ok(())
    }

    /// The same camera without distortion.
    pub fn undistorted(&self) -> Self {
        Self {
            distortion: Distortion::None,
            ..*self
        }
    }

    /// Normalised (undistorted) image point to pixel, without distortion.
    pub fn normalised_to_pixel(&self, n: Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy)
    }

    /// Pixel to normalised coordinates, without undistortion.
    pub fn pixel_to_normalised(&self, px: Vector2<f64>) -> Vector2<f64> {
        Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy)
    }

    /// Project a point of the optical frame to its (distorted) pixel; `None` if `z <= 0`.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 0.0 || !p.z.is_finite() {
            return None;
        }
        let n = Vector2::new(p.x / p.z, p.y / p.z);
        Some(self.normalised_to_pixel(self.distortion.apply(n)))
    }

    /// The normalised undistorted point `(x/z, y/z)` seen at a (distorted) pixel; `None`
    /// where the distortion cannot be inverted.
    pub fn undistort(&self, px: Vector2<f64>) -> Option<Vector2<f64>> {
        self.distortion.invert(self.pixel_to_normalised(px))
    }

    /// The ray through a pixel as the point at depth 1 (`(x, y, 1)` in the optical frame).
    pub fn ray(&self, px: Vector2<f64>) -> Option<Vector3<f64>> {
        self.undistort(px).map(|n| Vector3::new(n.x, n.y, 1.0))
    }

    /// Whether a pixel position lies inside the image (pixel centres at integers, so the
    /// image covers `[-0.5, width - 0.5) x [-0.5, height - 0.5)`).
    pub fn contains(&self, px: Vector2<f64>) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < self.width as f64 - 0.5
            && px.y < self.height as f64 - 0.5
    }

    /// Horizontal field of view of the undistorted model, radians.
    pub fn hfov(&self) -> f64 {
        2.0 * (self.width as f64 / (2.0 * self.fx)).atan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lens() -> Distortion {
        Distortion::PlumbBob {
            k1: -0.28,
            k2: 0.07,
            p1: 0.0012,
            p2: -0.0008,
            k3: 0.0,
        }
    }

    #[test]
    fn validation_names_the_parameter() {
        let e = PinholeCamera::new(640, 480, -1.0, 500.0, 320.0, 240.0).unwrap_err();
        assert!(e.to_string().contains("fx"), "{e}");
        let e = PinholeCamera::new(0, 480, 1.0, 500.0, 320.0, 240.0).unwrap_err();
        assert!(e.to_string().contains("width"), "{e}");
    }

    #[test]
    fn projection_of_the_axis_is_the_principal_point() {
        let cam = PinholeCamera::new(640, 480, 500.0, 501.0, 319.5, 239.5)
            .unwrap()
            .with_distortion(lens());
        let px = cam.project(&Vector3::new(0.0, 0.0, 2.0)).unwrap();
        assert!((px - Vector2::new(319.5, 239.5)).norm() < 1e-12);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    proptest! {
        #[test]
        fn undistort_inverts_distort(x in -0.6f64..0.6, y in -0.45f64..0.45) {
            let d = lens();
            let n = Vector2::new(x, y);
            let back = d.invert(d.apply(n)).unwrap();
            prop_assert!((back - n).norm() < 1e-10);
        }

        #[test]
        fn distortion_jacobian_matches_finite_differences(x in -0.6f64..0.6, y in -0.45f64..0.45) {
            let d = lens();
            let n = Vector2::new(x, y);
            let j = d.jacobian(n);
            let h = 1e-6;
            for k in 0..2 {
                let mut e = Vector2::zeros();
                e[k] = h;
                let fd = (d.apply(n + e) - d.apply(n - e)) / (2.0 * h);
                prop_assert!((fd - j.column(k)).norm() < 1e-7);
            }
        }

        #[test]
        fn ray_reprojects_to_its_pixel(u in 0.0f64..639.0, v in 0.0f64..479.0, z in 0.3f64..5.0) {
            let cam = PinholeCamera::new(640, 480, 520.0, 520.0, 320.0, 240.0)
                .unwrap()
                .with_distortion(lens());
            let r = cam.ray(Vector2::new(u, v)).unwrap();
            let px = cam.project(&(r * z)).unwrap();
            prop_assert!((px - Vector2::new(u, v)).norm() < 1e-8);
        }
    }
}
