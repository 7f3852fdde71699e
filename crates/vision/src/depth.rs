//! Disparity to depth and to a point cloud; PLY serialisation; colour maps for display.
//!
//! For a rectified pair with focal length `f` (pixels), baseline `B` (m) and principal
//! point offset `doffs = cx_r - cx_l`, a left pixel `(u, v)` of disparity `d` lies at depth
//! `z = f B / (d + doffs)`, `x = (u - cx) z / f`, `y = (v - cy) z / fy` in the left
//! rectified optical frame (x right, y down, z forward).

use crate::error::{VisionError, same_size};
use camera::{Image, RgbImage, StereoCalibration};
use std::io::Write;

/// The rectified geometry needed to triangulate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoGeometry {
    /// Rectified focal length along u (pixels).
    pub fx: f64,
    /// Rectified focal length along v (pixels).
    pub fy: f64,
    /// Left principal point u.
    pub cx: f64,
    /// Principal point v.
    pub cy: f64,
    /// Baseline (m).
    pub baseline: f64,
    /// `cx_right - cx_left` (pixels).
    pub doffs: f64,
}

impl StereoGeometry {
    /// From a calibration.
    pub fn from_calibration(c: &StereoCalibration) -> Self {
        Self {
            fx: c.left.p[(0, 0)],
            fy: c.left.p[(1, 1)],
            cx: c.left.p[(0, 2)],
            cy: c.left.p[(1, 2)],
            baseline: c.baseline(),
            doffs: c.right.p[(0, 2)] - c.left.p[(0, 2)],
        }
    }

    /// The 3-D point (left rectified optical frame, m) of pixel `(u, v)` at disparity
    /// `d`; `None` for a non-finite or non-positive effective disparity.
    pub fn point(&self, u: f64, v: f64, d: f64) -> Option<[f64; 3]> {
        let de = d + self.doffs;
        if !(de.is_finite() && de > 0.0) {
            return None;
        }
        let z = self.fx * self.baseline / de;
        Some([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z])
    }
}

/// Depth (m) of every pixel; `f32::INFINITY` where the disparity is invalid.
///
/// # Errors
/// Size mismatch.
pub fn disparity_to_depth(
    disp: &Image<f32>,
    geom: &StereoGeometry,
    out: &mut Image<f32>,
) -> Result<(), VisionError> {
    same_size("depth output", out.dims(), disp.dims())?;
    for (o, &d) in out.data_mut().iter_mut().zip(disp.data()) {
        let de = f64::from(d) + geom.doffs;
        *o = if d.is_finite() && de > 0.0 {
            (geom.fx * geom.baseline / de) as f32
        } else {
            f32::INFINITY
        };
    }
    Ok(())
}

/// One point of a cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloudPoint {
    /// Position (m), left rectified optical frame.
    pub xyz: [f32; 3],
    /// Colour.
    pub rgb: [u8; 3],
}

/// The point cloud of the valid disparities (with `colour` sampled at the same pixels),
/// appended to `out` after clearing it; points farther than `max_depth` are skipped.
///
/// # Errors
/// Size mismatch.
pub fn point_cloud(
    disp: &Image<f32>,
    colour: &RgbImage,
    geom: &StereoGeometry,
    max_depth: f64,
    out: &mut Vec<CloudPoint>,
) -> Result<(), VisionError> {
    same_size("point cloud colour", colour.dims(), disp.dims())?;
    out.clear();
    let w = disp.width();
    for (i, (&d, &c)) in disp.data().iter().zip(colour.data()).enumerate() {
        if let Some(p) = geom.point((i % w) as f64, (i / w) as f64, f64::from(d))
            && p[2] <= max_depth
        {
            out.push(CloudPoint {
                xyz: [p[0] as f32, p[1] as f32, p[2] as f32],
                rgb: c,
            });
        }
    }
    Ok(())
}

/// PLY encodings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyFormat {
    /// `format ascii 1.0`.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
}

/// Write a PLY file (`x y z` as float, `red green blue` as uchar) to `w`.
///
/// # Errors
/// The writer's I/O error.
pub fn write_ply(
    points: &[CloudPoint],
    format: PlyFormat,
    w: &mut impl Write,
) -> std::io::Result<()> {
    let fmt = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
    };
    write!(
        w,
        "ply\nformat {fmt} 1.0\ncomment walkvision disparity point cloud (left rectified optical frame, metres)\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    )?;
    for p in points {
        match format {
            PlyFormat::Ascii => writeln!(
                w,
                "{} {} {} {} {} {}",
                p.xyz[0], p.xyz[1], p.xyz[2], p.rgb[0], p.rgb[1], p.rgb[2]
            )?,
            PlyFormat::BinaryLittleEndian => {
                for c in p.xyz {
                    w.write_all(&c.to_le_bytes())?;
                }
                w.write_all(&p.rgb)?;
            }
        }
    }
    Ok(())
}

/// The turbo colour map (Mikhailov 2019, its published degree-5 polynomial fit) at
/// `t` in `[0, 1]` (clamped).
pub fn turbo(t: f32) -> [u8; 3] {
    let x = f64::from(t.clamp(0.0, 1.0));
    let poly = |c: [f64; 6]| c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
    let r = poly([
        0.135_721_38,
        4.615_392_60,
        -42.660_322_58,
        132.131_082_34,
        -152.942_393_96,
        59.286_379_43,
    ]);
    let g = poly([
        0.091_402_61,
        2.194_188_39,
        4.842_966_58,
        -14.185_033_33,
        4.277_298_57,
        2.829_566_04,
    ]);
    let b = poly([
        0.106_673_30,
        12.641_946_08,
        -60.582_048_36,
        110.362_767_71,
        -89.903_109_12,
        27.348_249_73,
    ]);
    let q = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

/// Colour-map a scalar image with turbo between `lo` and `hi`; non-finite values black.
pub fn colorize(values: &Image<f32>, lo: f32, hi: f32) -> RgbImage {
    let span = (hi - lo).max(f32::EPSILON);
    values.map(|&v| {
        if v.is_finite() {
            turbo((v - lo) / span)
        } else {
            [0, 0, 0]
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom() -> StereoGeometry {
        StereoGeometry {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            baseline: 0.12,
            doffs: 0.0,
        }
    }

    #[test]
    fn depth_is_f_b_over_d() {
        let disp = Image::from_vec(2, 1, vec![60.0f32, f32::INFINITY]).unwrap();
        let mut z = Image::new(2, 1, 0.0f32);
        disparity_to_depth(&disp, &geom(), &mut z).unwrap();
        assert!((z.data()[0] - 1.0).abs() < 1e-6);
        assert!(z.data()[1].is_infinite());
        let p = geom().point(420.0, 240.0, 60.0).unwrap();
        assert!((p[0] - 0.2).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 1.0).abs() < 1e-12);
        assert!(geom().point(0.0, 0.0, 0.0).is_none());
    }

    #[test]
    fn ply_headers_and_sizes() {
        let pts = vec![
            CloudPoint {
                xyz: [1.0, 2.0, 3.0],
                rgb: [4, 5, 6]
            };
            3
        ];
        let mut b = Vec::new();
        write_ply(&pts, PlyFormat::BinaryLittleEndian, &mut b).unwrap();
        let text = String::from_utf8_lossy(&b);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.contains("element vertex 3"));
        assert_eq!(b.len() - end, 3 * 15);
        assert_eq!(&b[end..end + 4], &1.0f32.to_le_bytes());
        let mut a = Vec::new();
        write_ply(&pts, PlyFormat::Ascii, &mut a).unwrap();
        assert!(String::from_utf8(a).unwrap().ends_with("1 2 3 4 5 6\n"));
    }

    #[test]
    fn turbo_runs_from_dark_through_green_to_red() {
        let lo = turbo(0.0);
        let mid = turbo(0.5);
        let hi = turbo(1.0);
        assert!(
            lo.iter().map(|&c| u32::from(c)).sum::<u32>() < 120,
            "{lo:?}"
        );
        assert!(mid[1] > mid[0] && mid[1] > mid[2], "{mid:?}");
        assert!(hi[0] > 100 && hi[0] > 4 * hi[2], "{hi:?}");
    }
}
