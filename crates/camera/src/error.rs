//! The camera crate's error type.

use thiserror::Error;

/// Everything that can go wrong with images, camera models and their files.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CameraError {
    /// A buffer does not have `width * height` elements.
    #[error("{what}: {width}x{height} needs {expected} elements, got {got}")]
    Size {
        /// What was being built.
        what: &'static str,
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Expected element count.
        expected: usize,
        /// Element count given.
        got: usize,
    },
    /// Two images that must match do not.
    #[error("{what}: {a_width}x{a_height} and {b_width}x{b_height} differ")]
    Mismatch {
        /// What is compared.
        what: String,
        /// First width.
        a_width: usize,
        /// First height.
        a_height: usize,
        /// Second width.
        b_width: usize,
        /// Second height.
        b_height: usize,
    },
    /// A camera parameter is invalid (non-finite, non-positive focal length, ...).
    #[error("invalid camera parameter {name} = {value}: {reason}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// A calibration file is malformed; `line` is 1-based (0 when not known).
    #[error("camera_info line {line}: {message}")]
    CalibrationSyntax {
        /// Line of the culprit.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A calibration file lacks a field or has one of the wrong shape.
    #[error("camera_info: field '{field}': {message}")]
    CalibrationField {
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A PNG file could not be decoded or encoded.
    #[error("PNG: {0}")]
    Png(String),
    /// A PFM file is malformed.
    #[error("PFM: {0}")]
    Pfm(String),
    /// An image has a pixel layout the operation does not take.
    #[error("unsupported image: {0}")]
    Unsupported(String),
}
