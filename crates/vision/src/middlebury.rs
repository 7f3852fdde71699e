//! The Middlebury 2014 stereo `calib.txt` (`cam0=[f 0 cx; 0 f cy; 0 0 1]`, `cam1=...`,
//! `doffs`, `baseline` in mm, `width`, `height`, `ndisp`, `vmin`, `vmax`, ...), parsed
//! from text into a rectified [`StereoCalibration`].

use crate::error::VisionError;
use camera::{CameraInfo, StereoCalibration};
use nalgebra::{Matrix3, Matrix3x4};

/// A parsed `calib.txt`.
#[derive(Clone, Debug, PartialEq)]
pub struct MiddleburyCalib {
    /// Left intrinsics.
    pub cam0: Matrix3<f64>,
    /// Right intrinsics.
    pub cam1: Matrix3<f64>,
    /// `cx1 - cx0` (pixels).
    pub doffs: f64,
    /// Baseline (mm, as in the file).
    pub baseline_mm: f64,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Disparity range bound the dataset states.
    pub ndisp: Option<usize>,
}

fn calib_err(msg: String) -> VisionError {
    VisionError::Calibration(format!("Middlebury calib.txt: {msg}"))
}

fn matrix(key: &str, s: &str) -> Result<Matrix3<f64>, VisionError> {
    let inner = s
        .trim()
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .ok_or_else(|| calib_err(format!("{key}: expected [a b c; d e f; g h i], got '{s}'")))?;
    let vals: Vec<f64> = inner
        .split([';', ' ', '\t', ','])
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| calib_err(format!("{key}: bad number '{t}'")))
        })
        .collect::<Result<_, _>>()?;
    if vals.len() != 9 {
        return Err(calib_err(format!(
            "{key}: {} numbers, expected 9",
            vals.len()
        )));
    }
    Ok(Matrix3::from_row_slice(&vals))
}

impl MiddleburyCalib {
    /// Parse the file's text.
    ///
    /// # Errors
    /// [`VisionError::Calibration`] naming the missing or malformed key.
    pub fn parse(text: &str) -> Result<Self, VisionError> {
        let mut cam0 = None;
        let mut cam1 = None;
        let mut num = std::collections::BTreeMap::new();
        for line in text.lines() {
            let Some((k, v)) = line.split_once('=') else {
                continue;
            };
            let k = k.trim();
            match k {
                "cam0" => cam0 = Some(matrix(k, v)?),
                "cam1" => cam1 = Some(matrix(k, v)?),
                _ => {
                    let x: f64 = v
                        .trim()
                        .parse()
                        .map_err(|_| calib_err(format!("{k}: bad number '{}'", v.trim())))?;
                    num.insert(k.to_string(), x);
                }
            }
        }
        let cam0 = cam0.ok_or_else(|| calib_err("missing cam0".into()))?;
        let cam1 = cam1.ok_or_else(|| calib_err("missing cam1".into()))?;
        let get = |k: &str| {
            num.get(k)
                .copied()
                .ok_or_else(|| calib_err(format!("missing {k}")))
        };
        let size = |k: &str| -> Result<usize, VisionError> {
            let v = get(k)?;
            if v >= 1.0 && v.fract() == 0.0 && v < 1e6 {
                Ok(v as usize)
            } else {
                Err(calib_err(format!("{k} = {v} is not an image size")))
            }
        };
        let baseline_mm = get("baseline")?;
        if baseline_mm.is_nan() || baseline_mm <= 0.0 {
            return Err(calib_err(format!(
                "baseline = {baseline_mm} must be positive"
            )));
        }
        Ok(Self {
            doffs: num
                .get("doffs")
                .copied()
                .unwrap_or(cam1[(0, 2)] - cam0[(0, 2)]),
            baseline_mm,
            width: size("width")?,
            height: size("height")?,
            ndisp: num.get("ndisp").map(|&v| v.max(0.0) as usize),
            cam0,
            cam1,
        })
    }

    /// The rectified pair as ROS calibrations (`R = I`, `P = [K | 0]`, right `P[0][3] =
    /// -f B`).
    ///
    /// # Errors
    /// Inconsistent intrinsics.
    pub fn stereo(&self) -> Result<StereoCalibration, VisionError> {
        let info = |name: &str, k: &Matrix3<f64>, tx: f64| {
            let mut p = Matrix3x4::zeros();
            p.fixed_view_mut::<3, 3>(0, 0).copy_from(k);
            p[(0, 3)] = tx;
            CameraInfo {
                name: name.to_string(),
                width: self.width,
                height: self.height,
                k: *k,
                distortion_model: "plumb_bob".into(),
                d: vec![0.0; 5],
                r: Matrix3::identity(),
                p,
            }
        };
        let b = self.baseline_mm / 1000.0;
        Ok(StereoCalibration::new(
            info("cam0", &self.cam0, 0.0),
            info("cam1", &self.cam1, -self.cam1[(0, 0)] * b),
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ADIRONDACK: &str = "cam0=[4161.221 0 1445.577; 0 4161.221 984.686; 0 0 1]
cam1=[4161.221 0 1654.636; 0 4161.221 984.686; 0 0 1]
doffs=209.059
baseline=176.252
width=2880
height=1988
ndisp=280
isint=0
vmin=27
vmax=260
dyavg=0
dymax=0
";

    #[test]
    fn parses_a_middlebury_2014_calibration() {
        let c = MiddleburyCalib::parse(ADIRONDACK).unwrap();
        assert_eq!((c.width, c.height, c.ndisp), (2880, 1988, Some(280)));
        let s = c.stereo().unwrap();
        assert!((s.baseline() - 0.176252).abs() < 1e-9);
        // Middlebury: Z = baseline f / (d + doffs).
        let z = s.depth_from_disparity(100.0);
        assert!((z - 0.176252 * 4161.221 / 309.059).abs() < 1e-9);
    }

    #[test]
    fn malformed_files_name_the_key() {
        let e = MiddleburyCalib::parse("cam0=[1 2 3]\n").unwrap_err();
        assert!(e.to_string().contains("cam0"), "{e}");
        let e = MiddleburyCalib::parse(&ADIRONDACK.replace("baseline=176.252", "")).unwrap_err();
        assert!(e.to_string().contains("baseline"), "{e}");
        let e = MiddleburyCalib::parse(&ADIRONDACK.replace("width=2880", "width=x")).unwrap_err();
        assert!(e.to_string().contains("width"), "{e}");
    }
}
