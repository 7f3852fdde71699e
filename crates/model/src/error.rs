//! The model crate's error type.

use thiserror::Error;

/// Everything that can go wrong when building or using a [`crate::Model`].
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
    /// The URDF is not well-formed XML or does not follow the URDF schema.
    #[error("malformed URDF: {0}")]
    Parse(String),
    /// The URDF is well-formed but describes an invalid model; `element` names the culprit
    /// (e.g. `joint 'RLEG_JOINT3'` or `link 'BODY'`).
    #[error("invalid URDF: {element}: {message}")]
    Invalid {
        /// The offending element.
        element: String,
        /// What is wrong with it.
        message: String,
    },
    /// A name was not found in the model.
    #[error("unknown {what} '{name}'")]
    UnknownName {
        /// "joint", "frame", ...
        what: &'static str,
        /// The name asked for.
        name: String,
    },
    /// A vector has the wrong size.
    #[error("{what}: expected length {expected}, got {got}")]
    Dimension {
        /// Which vector.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A posture or armature file is invalid.
    #[error("invalid {file}: {message}")]
    DataFile {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// The inverse kinematics could not reach the target.
    #[error("foot pose unreachable for leg '{leg}': {reason} (shortfall {shortfall:.6} m)")]
    Unreachable {
        /// The leg (its end frame name).
        leg: String,
        /// What limited it.
        reason: String,
        /// By how much the target is out of reach (m), or the residual error.
        shortfall: f64,
    },
    /// A joint limit prevents the IK solution.
    #[error(
        "joint '{joint}' would be at {value:.6} rad, outside its limits [{lower:.6}, {upper:.6}]"
    )]
    JointLimit {
        /// The joint name.
        joint: String,
        /// The required value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
}
