//! Row-major image buffers.

use crate::error::CameraError;

/// A `width x height` image stored row by row (`data[v * width + u]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// 8-bit grey image.
pub type GrayImage = Image<u8>;
/// 8-bit RGB image.
pub type RgbImage = Image<[u8; 3]>;
/// Depth along the optical axis (z of the optical frame) in metres; `f32::INFINITY` where
/// nothing was hit, `NaN` nowhere in images this project produces.
pub type DepthImage = Image<f32>;
/// Object ids (0 = background / nothing).
pub type IdImage = Image<u32>;

impl<T: Clone> Image<T> {
    /// A `width x height` image filled with `value`.
    pub fn new(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// Fill every pixel with `value` (no allocation).
    pub fn fill(&mut self, value: T) {
        self.data.fill(value);
    }
}

impl<T> Image<T> {
    /// Wrap a row-major buffer.
    ///
    /// # Errors
    /// [`CameraError::Size`] if `data.len() != width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Result<Self, CameraError> {
        if data.len() != width * height {
            return Err(CameraError::Size {
                what: "image",
                width,
                height,
                expected: width * height,
                got: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// `(width, height)`.
    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The pixels, row-major.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The pixels, row-major, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// The buffer, consuming the image.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// Row `v`.
    ///
    /// # Panics
    /// If `v >= height` (an index error of the caller, not of input data).
    pub fn row(&self, v: usize) -> &[T] {
        &self.data[v * self.width..(v + 1) * self.width]
    }

    /// Row `v`, mutable.
    ///
    /// # Panics
    /// If `v >= height`.
    pub fn row_mut(&mut self, v: usize) -> &mut [T] {
        &mut self.data[v * self.width..(v + 1) * self.width]
    }

    /// The pixel at column `u`, row `v`, if inside.
    pub fn get(&self, u: usize, v: usize) -> Option<&T> {
        if u < self.width && v < self.height {
            self.data.get(v * self.width + u)
        } else {
            None
        }
    }

    /// The pixel at column `u`, row `v`, mutable, if inside.
    pub fn get_mut(&mut self, u: usize, v: usize) -> Option<&mut T> {
        if u < self.width && v < self.height {
            self.data.get_mut(v * self.width + u)
        } else {
            None
        }
    }

    /// A new image of the same size with `f` applied to every pixel.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Image<U> {
        Image {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(f).collect(),
        }
    }

    /// Whether `other` has the same size.
    pub fn same_size<U>(&self, other: &Image<U>) -> bool {
        self.width == other.width && self.height == other.height
    }
}

impl RgbImage {
    /// Luma (ITU-R BT.601: 0.299 R + 0.587 G + 0.114 B), rounded.
    pub fn to_gray(&self) -> GrayImage {
        self.map(|p| rgb_to_luma(*p))
    }
}

impl GrayImage {
    /// Grey to RGB (the three channels equal).
    pub fn to_rgb(&self) -> RgbImage {
        self.map(|&g| [g, g, g])
    }
}

/// ITU-R BT.601 luma of an RGB pixel, rounded, in fixed point.
pub fn rgb_to_luma(p: [u8; 3]) -> u8 {
    // 0.299, 0.587, 0.114 scaled by 2^16 (sum 65536).
    let y = 19595 * u32::from(p[0]) + 38470 * u32::from(p[1]) + 7471 * u32::from(p[2]);
    ((y + 32768) >> 16) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_vec_checks_the_size() {
        assert!(Image::from_vec(3, 2, vec![0u8; 6]).is_ok());
        let e = Image::from_vec(3, 2, vec![0u8; 5]).unwrap_err();
        assert!(e.to_string().contains("3x2 needs 6"), "{e}");
    }

    #[test]
    fn rows_and_pixels() {
        let mut im = Image::new(4, 3, 0u8);
        *im.get_mut(2, 1).unwrap() = 7;
        assert_eq!(im.row(1), &[0, 0, 7, 0]);
        assert_eq!(im.get(4, 0), None);
        assert_eq!(im.get(0, 3), None);
    }

    #[test]
    fn luma_of_primaries() {
        assert_eq!(rgb_to_luma([255, 255, 255]), 255);
        assert_eq!(rgb_to_luma([0, 0, 0]), 0);
        assert_eq!(rgb_to_luma([255, 0, 0]), 76);
        assert_eq!(rgb_to_luma([0, 255, 0]), 150);
        assert_eq!(rgb_to_luma([0, 0, 255]), 29);
    }
}
