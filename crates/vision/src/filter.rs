//! Linear filters (separable Gaussian, box), Sobel gradients and Canny edges.
//!
//! Images are `f32` for the filters (grey levels 0..255 stay in their units); borders
//! replicate the edge pixel. Every function writes into caller-owned buffers and does not
//! allocate.

use crate::error::{VisionError, same_size};
use camera::{GrayImage, Image};

/// Grey `u8` image to `f32` (same units), into `out`.
///
/// # Errors
/// Size mismatch.
pub fn to_f32(src: &GrayImage, out: &mut Image<f32>) -> Result<(), VisionError> {
    same_size("to_f32 output", out.dims(), src.dims())?;
    for (o, &s) in out.data_mut().iter_mut().zip(src.data()) {
        *o = f32::from(s);
    }
    Ok(())
}

/// A normalised 1-D Gaussian kernel of radius `ceil(3 sigma)`.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianKernel {
    weights: Vec<f32>,
}

impl GaussianKernel {
    /// The kernel of standard deviation `sigma` pixels.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] unless `0 < sigma <= 50`.
    pub fn new(sigma: f32) -> Result<Self, VisionError> {
        if !(sigma.is_finite() && sigma > 0.0 && sigma <= 50.0) {
            return Err(VisionError::Parameter {
                name: "sigma",
                value: f64::from(sigma),
                reason: "must be in (0, 50] pixels",
            });
        }
        let r = (3.0 * sigma).ceil() as i32;
        let mut weights: Vec<f32> = (-r..=r)
            .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
            .collect();
        let s: f32 = weights.iter().sum();
        weights.iter_mut().for_each(|w| *w /= s);
        Ok(Self { weights })
    }

    /// Radius in pixels.
    pub fn radius(&self) -> usize {
        self.weights.len() / 2
    }

    /// The weights, `2 radius + 1` of them, summing to 1.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }
}

/// Separable convolution with the same symmetric 1-D kernel along rows then columns;
/// `tmp` holds the horizontal pass.
///
/// # Errors
/// Size mismatch between `src`, `tmp` and `dst`.
pub fn gaussian_blur(
    src: &Image<f32>,
    kernel: &GaussianKernel,
    tmp: &mut Image<f32>,
    dst: &mut Image<f32>,
) -> Result<(), VisionError> {
    same_size("gaussian_blur tmp", tmp.dims(), src.dims())?;
    same_size("gaussian_blur dst", dst.dims(), src.dims())?;
    let (w, h) = src.dims();
    let k = kernel.weights();
    let r = kernel.radius() as isize;
    for y in 0..h {
        let s = src.row(y);
        let t = tmp.row_mut(y);
        for (x, tv) in t.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, &kw) in k.iter().enumerate() {
                let xx = (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize;
                acc += kw * s[xx];
            }
            *tv = acc;
        }
    }
    let td = tmp.data();
    for y in 0..h {
        let d = dst.row_mut(y);
        d.fill(0.0);
        for (i, &kw) in k.iter().enumerate() {
            let yy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
            let row = &td[yy * w..(yy + 1) * w];
            for (dv, &tv) in d.iter_mut().zip(row) {
                *dv += kw * tv;
            }
        }
    }
    Ok(())
}

/// Mean over the `(2 radius + 1)^2` window (running sums, O(1) per pixel); `tmp` holds the
/// horizontal pass.
///
/// # Errors
/// Size mismatch.
pub fn box_filter(
    src: &Image<f32>,
    radius: usize,
    tmp: &mut Image<f32>,
    dst: &mut Image<f32>,
) -> Result<(), VisionError> {
    same_size("box_filter tmp", tmp.dims(), src.dims())?;
    same_size("box_filter dst", dst.dims(), src.dims())?;
    let (w, h) = src.dims();
    let n = (2 * radius + 1) as f32;
    let r = radius as isize;
    let at = |i: isize, len: usize| i.clamp(0, len as isize - 1) as usize;
    for y in 0..h {
        let s = src.row(y);
        let t = tmp.row_mut(y);
        let mut acc: f32 = (-r..=r).map(|i| s[at(i, w)]).sum();
        for (x, tv) in t.iter_mut().enumerate() {
            *tv = acc / n;
            let xi = x as isize;
            acc += s[at(xi + r + 1, w)] - s[at(xi - r, w)];
        }
    }
    for x in 0..w {
        let mut acc: f32 = (-r..=r).map(|i| tmp.data()[at(i, h) * w + x]).sum();
        for y in 0..h {
            dst.data_mut()[y * w + x] = acc / n;
            let yi = y as isize;
            acc += tmp.data()[at(yi + r + 1, h) * w + x] - tmp.data()[at(yi - r, h) * w + x];
        }
    }
    Ok(())
}

/// 3x3 Sobel derivatives `gx = d/du`, `gy = d/dv` (kernel `[1 2 1]^T [-1 0 1]`, not
/// normalised: a unit ramp along u gives `gx = 8`).
///
/// # Errors
/// Size mismatch.
pub fn sobel(
    src: &Image<f32>,
    gx: &mut Image<f32>,
    gy: &mut Image<f32>,
) -> Result<(), VisionError> {
    same_size("sobel gx", gx.dims(), src.dims())?;
    same_size("sobel gy", gy.dims(), src.dims())?;
    let (w, h) = src.dims();
    let s = src.data();
    let px = |x: isize, y: isize| {
        s[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
    };
    let (gxd, gyd) = (gx.data_mut(), gy.data_mut());
    for y in 0..h as isize {
        for x in 0..w as isize {
            let a = px(x - 1, y - 1);
            let b = px(x, y - 1);
            let c = px(x + 1, y - 1);
            let d = px(x - 1, y);
            let f = px(x + 1, y);
            let g = px(x - 1, y + 1);
            let hh = px(x, y + 1);
            let i = px(x + 1, y + 1);
            let k = y as usize * w + x as usize;
            gxd[k] = (c + 2.0 * f + i) - (a + 2.0 * d + g);
            gyd[k] = (g + 2.0 * hh + i) - (a + 2.0 * b + c);
        }
    }
    Ok(())
}

/// Gradient magnitude `sqrt(gx^2 + gy^2)` into `out`.
///
/// # Errors
/// Size mismatch.
pub fn magnitude(
    gx: &Image<f32>,
    gy: &Image<f32>,
    out: &mut Image<f32>,
) -> Result<(), VisionError> {
    same_size("magnitude gy", gy.dims(), gx.dims())?;
    same_size("magnitude out", out.dims(), gx.dims())?;
    for ((o, &a), &b) in out.data_mut().iter_mut().zip(gx.data()).zip(gy.data()) {
        *o = a.hypot(b);
    }
    Ok(())
}

/// Canny parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct CannyParams {
    /// Gaussian smoothing before the gradient (pixels).
    pub sigma: f32,
    /// Hysteresis low threshold on the Sobel magnitude.
    pub low: f32,
    /// Hysteresis high threshold on the Sobel magnitude.
    pub high: f32,
}

impl Default for CannyParams {
    fn default() -> Self {
        Self {
            sigma: 1.4,
            low: 40.0,
            high: 100.0,
        }
    }
}

/// Canny edge detector (Canny 1986): Gaussian smoothing, Sobel gradient, non-maximum
/// suppression along the gradient direction quantised to 0/45/90/135 degrees, hysteresis
/// (pixels above `high` seed edges that grow through 8-connected pixels above `low`).
#[derive(Debug)]
pub struct Canny {
    params: CannyParams,
    kernel: GaussianKernel,
    f: Image<f32>,
    tmp: Image<f32>,
    smooth: Image<f32>,
    gx: Image<f32>,
    gy: Image<f32>,
    mag: Image<f32>,
    stack: Vec<u32>,
}

impl Canny {
    /// A detector for `width x height` images.
    ///
    /// # Errors
    /// Bad sigma, or thresholds not `0 <= low <= high`.
    pub fn new(params: CannyParams, width: usize, height: usize) -> Result<Self, VisionError> {
        if !(params.low >= 0.0 && params.low <= params.high && params.high.is_finite()) {
            return Err(VisionError::Parameter {
                name: "canny thresholds",
                value: f64::from(params.low),
                reason: "need 0 <= low <= high < inf",
            });
        }
        let kernel = GaussianKernel::new(params.sigma)?;
        let im = || Image::new(width, height, 0.0f32);
        Ok(Self {
            params,
            kernel,
            f: im(),
            tmp: im(),
            smooth: im(),
            gx: im(),
            gy: im(),
            mag: im(),
            stack: Vec::with_capacity(width * height),
        })
    }

    /// The gradient magnitude of the last [`Canny::detect`] call.
    pub fn magnitude(&self) -> &Image<f32> {
        &self.mag
    }

    /// Edges of `src` into `edges` (255 = edge, 0 = not).
    ///
    /// # Errors
    /// Size mismatch with the workspace.
    pub fn detect(&mut self, src: &GrayImage, edges: &mut GrayImage) -> Result<(), VisionError> {
        same_size("canny input", src.dims(), self.f.dims())?;
        same_size("canny output", edges.dims(), self.f.dims())?;
        to_f32(src, &mut self.f)?;
        gaussian_blur(&self.f, &self.kernel, &mut self.tmp, &mut self.smooth)?;
        sobel(&self.smooth, &mut self.gx, &mut self.gy)?;
        magnitude(&self.gx, &self.gy, &mut self.mag)?;
        let (w, h) = src.dims();
        let (m, gx, gy) = (self.mag.data(), self.gx.data(), self.gy.data());
        let e = edges.data_mut();
        e.fill(0);
        // Non-maximum suppression: 1 = candidate (>= low), 2 = strong (>= high).
        let tan22 = 0.414_213_57_f32;
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let k = y * w + x;
                let v = m[k];
                if v < self.params.low || v == 0.0 {
                    continue;
                }
                let (ax, ay) = (gx[k].abs(), gy[k].abs());
                let (a, b) = if ay <= tan22 * ax {
                    (m[k - 1], m[k + 1])
                } else if ax <= tan22 * ay {
                    (m[k - w], m[k + w])
                } else if (gx[k] > 0.0) == (gy[k] > 0.0) {
                    (m[k - w - 1], m[k + w + 1])
                } else {
                    (m[k - w + 1], m[k + w - 1])
                };
                // Ties broken towards one side so a plateau gives one pixel.
                if v > a && v >= b {
                    e[k] = if v >= self.params.high { 2 } else { 1 };
                }
            }
        }
        self.stack.clear();
        for (k, &v) in e.iter().enumerate() {
            if v == 2 {
                self.stack.push(k as u32);
            }
        }
        for &k in &self.stack {
            e[k as usize] = 255;
        }
        while let Some(k) = self.stack.pop() {
            let k = k as usize;
            let (x, y) = (k % w, k / w);
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    let (xx, yy) = (x as i32 + dx, y as i32 + dy);
                    if xx < 0 || yy < 0 || xx >= w as i32 || yy >= h as i32 {
                        continue;
                    }
                    let q = yy as usize * w + xx as usize;
                    if e[q] == 1 {
                        e[q] = 255;
                        self.stack.push(q as u32);
                    }
                }
            }
        }
        for v in e.iter_mut() {
            if *v != 255 {
                *v = 0;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_kernel_sums_to_one_and_preserves_a_constant() {
        let k = GaussianKernel::new(1.5).unwrap();
        assert!((k.weights().iter().sum::<f32>() - 1.0).abs() < 1e-6);
        let src = Image::new(20, 10, 7.0f32);
        let (mut t, mut d) = (src.clone(), src.clone());
        gaussian_blur(&src, &k, &mut t, &mut d).unwrap();
        assert!(d.data().iter().all(|&v| (v - 7.0).abs() < 1e-4));
        assert!(GaussianKernel::new(0.0).is_err());
    }

    #[test]
    fn box_filter_is_the_window_mean() {
        let data: Vec<f32> = (0..100).map(|i| ((i * 37) % 11) as f32).collect();
        let src = Image::from_vec(10, 10, data).unwrap();
        let (mut t, mut d) = (src.clone(), src.clone());
        box_filter(&src, 1, &mut t, &mut d).unwrap();
        let mut mean = 0.0;
        for y in 3..6 {
            for x in 4..7 {
                mean += src.data()[y * 10 + x];
            }
        }
        assert!((d.data()[4 * 10 + 5] - mean / 9.0).abs() < 1e-4);
    }

    #[test]
    fn sobel_of_a_ramp() {
        let data: Vec<f32> = (0..64).map(|i| (i % 8) as f32 * 3.0).collect();
        let src = Image::from_vec(8, 8, data).unwrap();
        let (mut gx, mut gy) = (src.clone(), src.clone());
        sobel(&src, &mut gx, &mut gy).unwrap();
        assert_eq!(gx.data()[3 * 8 + 4], 24.0);
        assert_eq!(gy.data()[3 * 8 + 4], 0.0);
    }

    #[test]
    fn canny_finds_a_step_edge_one_pixel_wide() {
        let (w, h) = (40, 30);
        let mut im = GrayImage::new(w, h, 20);
        for y in 0..h {
            for x in 20..w {
                *im.get_mut(x, y).unwrap() = 200;
            }
        }
        let mut c = Canny::new(CannyParams::default(), w, h).unwrap();
        let mut e = GrayImage::new(w, h, 0);
        c.detect(&im, &mut e).unwrap();
        for y in 5..25 {
            let cols: Vec<usize> = (0..w).filter(|&x| e.data()[y * w + x] == 255).collect();
            assert_eq!(cols.len(), 1, "row {y}: {cols:?}");
            assert!((19..=20).contains(&cols[0]), "row {y}: {cols:?}");
        }
        // A flat image has no edges.
        let flat = GrayImage::new(w, h, 90);
        c.detect(&flat, &mut e).unwrap();
        assert!(e.data().iter().all(|&v| v == 0));
    }
}
