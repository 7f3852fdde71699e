//! The vision crate's error type.

use thiserror::Error;

/// Everything that can go wrong in the vision algorithms.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum VisionError {
    /// Two images (or an image and a workspace) that must have the same size do not.
    #[error("{what}: {a_width}x{a_height} and {b_width}x{b_height} differ")]
    SizeMismatch {
        /// What was compared.
        what: &'static str,
        /// First width.
        a_width: usize,
        /// First height.
        a_height: usize,
        /// Second width.
        b_width: usize,
        /// Second height.
        b_height: usize,
    },
    /// A parameter is out of its range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// A named colour preset is unknown.
    #[error("unknown colour '{0}' (known: pink, red, orange, yellow, green, blue)")]
    UnknownColor(String),
    /// A calibration is unusable for the operation.
    #[error("calibration: {0}")]
    Calibration(String),
    /// An error of the camera crate (models, formats).
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
}

/// Check that two sizes agree.
pub(crate) fn same_size(
    what: &'static str,
    a: (usize, usize),
    b: (usize, usize),
) -> Result<(), VisionError> {
    if a == b {
        Ok(())
    } else {
        Err(VisionError::SizeMismatch {
            what,
            a_width: a.0,
            a_height: a.1,
            b_width: b.0,
            b_height: b.1,
        })
    }
}
