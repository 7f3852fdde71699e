//! The simulator's error type.

use thiserror::Error;

/// Everything that can go wrong when building or running a simulation.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    /// A file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
    /// A scene file is not valid TOML or has unknown keys / wrong types.
    #[error("scene {file}: {message}")]
    SceneParse {
        /// The file (or `<string>`).
        file: String,
        /// The parser's message (it names the key).
        message: String,
    },
    /// A scene value is impossible (negative size, NaN, mass <= 0, ...).
    #[error("scene: invalid value for `{key}`: {message}")]
    InvalidValue {
        /// The dotted key path, e.g. `object[2].mass`.
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// A data file (scene, URDF, posture, armature) was not found or could not be read;
    /// the error names it.
    #[error(transparent)]
    Asset(#[from] assets::AssetError),
    /// A robot file (URDF, posture, armature) is malformed.
    #[error("{file}: {source}")]
    RobotFile {
        /// The file.
        file: String,
        /// What is wrong with it.
        source: model::ModelError,
    },
    /// An error of the robot model (URDF, posture, armature).
    #[error("robot model: {0}")]
    Model(#[from] model::ModelError),
    /// The robot's joint-space inertia is singular, so its forward dynamics is undefined
    /// (e.g. a massless link without rotational inertia on a movable joint).
    #[error("robot model: link '{link}' (moved by joint '{joint}'): {message}")]
    SingularInertia {
        /// The link moved by the joint whose pivot vanishes.
        link: String,
        /// That joint.
        joint: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A name (joint, frame, link, object) was not found.
    #[error("unknown {what} '{name}'")]
    UnknownName {
        /// "joint", "frame", "link", "object", ...
        what: &'static str,
        /// The name asked for.
        name: String,
    },
    /// A vector passed in has the wrong size.
    #[error("{what}: expected length {expected}, got {got}")]
    Dimension {
        /// Which vector.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
}

/// Shorthand for an [`SimError::InvalidValue`].
pub(crate) fn invalid(key: impl Into<String>, message: impl Into<String>) -> SimError {
    SimError::InvalidValue {
        key: key.into(),
        message: message.into(),
    }
}
