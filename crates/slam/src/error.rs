//! The crate's error type.

use thiserror::Error;

/// What can go wrong in the filter; every variant names the offending value.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SlamError {
    /// A parameter is out of its range.
    #[error("parameter `{name}` = {value} is invalid: {reason}")]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// The image does not have the calibrated size.
    #[error("image is {got_width}x{got_height} but the camera is calibrated for {width}x{height}")]
    ImageSize {
        /// Calibrated width.
        width: usize,
        /// Calibrated height.
        height: usize,
        /// Width of the image given.
        got_width: usize,
        /// Height of the image given.
        got_height: usize,
    },
    /// An input of a frame is NaN or infinite.
    #[error("input `{name}` is not finite")]
    NonFinite {
        /// Which input.
        name: &'static str,
    },
    /// A camera-model error.
    #[error("camera: {0}")]
    Camera(#[from] camera::CameraError),
}
